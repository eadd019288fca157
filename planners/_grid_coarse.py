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
    # which blocks hold an active cell: one piece per block iff that many aggregates
    block_active = np.zeros((b0, b1), dtype=bool)
    for di in range(2):
        for dj in range(2):
            sub = active[di::2, dj::2]
            block_active[: sub.shape[0], : sub.shape[1]] |= sub
    if int(block_active.sum()) != int(n_aggregates):
        return None
    coarse = []
    for axis, c in enumerate(conductances):
        # the fine edges from block p to block p + 1 along ``axis`` leave the block's last
        # fine row (column) along that axis: row 2p + 1, or 2p in a partial last block
        n = shape[axis]
        last = np.minimum(2 * np.arange((n + 1) // 2) + 1, n - 1)
        edges = np.take(c, last, axis=axis)
        # sum over the (one or two) fine cells of the block across the other axis
        other = 1 - axis
        pairs = np.add.reduceat(edges, np.arange(0, shape[other], 2), axis=other)
        coarse.append(pairs)
    coarse_excess = np.add.reduceat(
        np.add.reduceat(np.where(active, excess, 0.0), np.arange(0, n0, 2), axis=0),
        np.arange(0, n1, 2),
        axis=1,
    )
    coarse_diag = coarse_excess.copy()
    for axis, c in enumerate(coarse):
        coarse_diag += c + np.roll(c, 1, axis=axis)
    coarse_diag = np.where(block_active, coarse_diag, 0.0)
    rows, cols = np.indices(shape)
    cell_of = np.where(active, (rows // 2) * b1 + cols // 2, -1).reshape(-1).astype(np.int64)
    return (b0, b1), coarse_diag, coarse_excess, coarse, block_active, cell_of
