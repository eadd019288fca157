"""A structured first coarse level for 2-D grids.

When no 2 x 2 block of the grid holds two separate pieces of free space (walls at least two
cells thick, as in most maps), the first coarse level of the aggregation hierarchy is itself
a grid: one cell per block, coupled to the four neighbouring blocks by the sum of the fine
conductances across their common face. That is exactly the Galerkin operator ``P^T A P`` of
the piecewise-constant blocks (a 5-point stencil: diagonal blocks share no fine edge), so it
runs on the same red-black kernels as the finest level (:mod:`planners._grid2_kernels`,
which take any conductance per edge) instead of a CSR Gauss-Seidel with index loads. The
W-cycle visits this level twice per iteration and it is the largest coarse level.
"""

import numpy as np

from ._jit import njit

__all__ = ["block_grid_level"]


def block_grid_level(shape, diag, excess, conductances, active, n_aggregates):
    """The block grid of a 2-D level, or None if some block holds several pieces.

    Parameters
    ----------
    shape : (n0, n1)
    diag, excess : ndarray of float, ``shape``
        Fine diagonal and row sums (conductance to clamped nodes).
    conductances : two ndarrays of float, ``shape``
        ``c_a[cell]`` couples the cell with its +1 neighbour along axis ``a`` (wrapped).
    active : ndarray of bool, ``shape``
        The unknowns.
    n_aggregates : int
        Number of connected block pieces (from ``block_aggregate``).

    Returns
    -------
    None, or (coarse_shape, coarse_diag, coarse_excess, coarse_conductances, block_active,
    cell_of): the block grid's arrays (``coarse_shape = ((n0 + 1) // 2, (n1 + 1) // 2)``),
    which blocks hold unknowns and, per fine cell, the flat index of its block (-1 where the
    cell is not active), i.e. the aggregate map onto the block grid.
    """
    n0, n1 = shape
    b0, b1 = (n0 + 1) // 2, (n1 + 1) // 2
    block_active = np.zeros((b0, b1), dtype=bool)
    coarse = [np.zeros((b0, b1)), np.zeros((b0, b1))]
    coarse_excess = np.zeros((b0, b1))
    cell_of = np.empty(n0 * n1, dtype=np.int64)
    _blocks(active, excess, *conductances, block_active, *coarse, coarse_excess, cell_of)
    # one piece per block iff as many aggregates as blocks holding an unknown
    if int(block_active.sum()) != int(n_aggregates):
        return None
    coarse_diag = coarse_excess.copy()
    for axis, c in enumerate(coarse):
        coarse_diag += c + np.roll(c, 1, axis=axis)
    coarse_diag = np.where(block_active, coarse_diag, 0.0)
    return (b0, b1), coarse_diag, coarse_excess, coarse, block_active, cell_of


@njit
def _blocks(active, excess, c0, c1, block_active, cc0, cc1, c_excess, cell_of):
    """One pass over the fine grid: which blocks hold unknowns, their summed excess, the
    block of every fine cell, and the conductances across block faces (the fine edges that
    leave a block's last row or column: 2p + 1, or 2p in a partial last block)."""
    n0, n1 = active.shape
    b1 = (n1 + 1) // 2
    for i in range(n0):
        last_row = i % 2 == 1 or i == n0 - 1
        for j in range(n1):
            bi, bj = i // 2, j // 2
            if active[i, j]:
                block_active[bi, bj] = True
                c_excess[bi, bj] += excess[i, j]
                cell_of[i * n1 + j] = bi * b1 + bj
            else:
                cell_of[i * n1 + j] = -1
            if last_row:
                cc0[bi, bj] += c0[i, j]
            if j % 2 == 1 or j == n1 - 1:
                cc1[bi, bj] += c1[i, j]
