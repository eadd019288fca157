"""A structured first coarse level for 2-D and 3-D grids.

When no 2 x 2 block of the grid holds two separate pieces of free space (walls at least two
cells thick, as in most maps), the first coarse level of the aggregation hierarchy is itself
a grid: one cell per block, coupled to the four neighbouring blocks by the sum of the fine
conductances across their common face. That is exactly the Galerkin operator ``P^T A P`` of
the piecewise-constant blocks (a 5-point stencil: diagonal blocks share no fine edge), so it
runs on the same red-black kernels as the finest level (:mod:`planners._grid2_kernels`,
which take any conductance per edge) instead of a CSR Gauss-Seidel with index loads. The
W-cycle visits this level twice per iteration and it is the largest coarse level.

In 3-D the fine kernels take a one-byte edge mask and one conductance per axis
(:mod:`planners._grid3_kernels`); across a block face 0-4 fine edges of one axis meet, so the
block grid stores the count of each axis in a 3-bit field of a uint16 (conductance
``g_a * count``) and runs on the same kernels, compiled for that dtype.
"""

import numpy as np

from ._jit import njit

__all__ = ["block_grid_level", "block_grid_level3"]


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


def block_grid_level3(shape, mask, g, excess, active, n_aggregates):
    """The block grid of a 3-D level on an edge mask, or None if some block holds several
    pieces.

    Parameters
    ----------
    shape : (n0, n1, n2)
    mask : ndarray of uint8, ``shape``
        Bit ``a``: the cell is joined to its +1 neighbour along axis ``a`` (wrapped).
    g : three floats
        The conductance of an edge along each axis.
    excess : ndarray of float, ``shape``
    active : ndarray of bool, ``shape``
    n_aggregates : int
        Number of connected block pieces (from ``block_aggregate``).

    Returns
    -------
    None, or (coarse_shape, coarse_diag, coarse_excess, counts, block_active, cell_of):
    ``counts`` (uint16, ``coarse_shape``) holds in bits ``3a .. 3a + 2`` how many fine edges
    join the block to its +1 neighbour block along axis ``a``; the rest as in
    :func:`block_grid_level`.

    Notes
    -----
    Only exact: two boxes meeting at an edge cut a 2 x 2 x 2 block into two pieces, and every
    way tried of keeping the block grid there cost iterations. On the 128^3 benchmark map
    (28 such blocks of 238 341, two cells in each piece; CSR level 8 iterations to rtol 1e-8):
    the second piece merged into its block 10, left out of the coarse space (zero rows of
    the interpolation, its edges lumped into the block's excess) 11, merged into the
    neighbouring block it shares most edges with (the couplings that leave the stencil
    lumped, which keeps the coarse operator above the Galerkin one) 10. Maps that qualify
    gain: 128^3 of 2-cell-aligned boxes, 0.87 -> 0.64 s at 7 iterations both.
    """
    coarse_shape = tuple((n + 1) // 2 for n in shape)
    block_active = np.zeros(coarse_shape, dtype=bool)
    counts = np.zeros((3, *coarse_shape), dtype=np.uint16)
    coarse_excess = np.zeros(coarse_shape)
    cell_of = np.empty(int(np.prod(shape)), dtype=np.int64)
    _blocks3(active, excess, mask, block_active, counts, coarse_excess, cell_of)
    if int(block_active.sum()) != int(n_aggregates):
        return None
    coarse_diag = coarse_excess.copy()
    for axis in range(3):
        c = g[axis] * counts[axis]
        coarse_diag += c + np.roll(c, 1, axis=axis)
    coarse_diag = np.where(block_active, coarse_diag, 0.0)
    packed = counts[0] | (counts[1] << 3) | (counts[2] << 6)
    return coarse_shape, coarse_diag, coarse_excess, packed, block_active, cell_of


@njit
def _blocks3(active, excess, mask, block_active, counts, c_excess, cell_of):
    """One pass over the fine grid (see :func:`_blocks`): the edges that leave a block
    across its last face along each axis are counted."""
    n0, n1, n2 = active.shape
    b1, b2 = (n1 + 1) // 2, (n2 + 1) // 2
    for i in range(n0):
        last0 = i % 2 == 1 or i == n0 - 1
        for j in range(n1):
            last1 = j % 2 == 1 or j == n1 - 1
            for k in range(n2):
                bi, bj, bk = i // 2, j // 2, k // 2
                flat = (i * n1 + j) * n2 + k
                if active[i, j, k]:
                    block_active[bi, bj, bk] = True
                    c_excess[bi, bj, bk] += excess[i, j, k]
                    cell_of[flat] = (bi * b1 + bj) * b2 + bk
                else:
                    cell_of[flat] = -1
                m = mask[i, j, k]
                if last0 and m & 1:
                    counts[0, bi, bj, bk] += 1
                if last1 and m & 2:
                    counts[1, bi, bj, bk] += 1
                if (k % 2 == 1 or k == n2 - 1) and m & 4:
                    counts[2, bi, bj, bk] += 1
