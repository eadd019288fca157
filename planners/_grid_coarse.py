"""A structured first coarse level for 2-D and 3-D grids: the block grid, with a patch.

The first coarse level of the aggregation hierarchy has one node per connected piece of
each 2 x 2 (x 2) block of cells (:mod:`planners._block_setup`). Where a block holds one
piece, that node is a cell of a grid of blocks, coupled to the 2d neighbouring blocks by the
sum of the fine conductances across their common face: the Galerkin operator ``P^T A P`` of
the piecewise-constant blocks is a (2d+1)-point stencil (diagonal blocks share no fine
edge). It runs on the red-black kernels of the finest level instead of a CSR Gauss-Seidel
with index loads; the W-cycle visits this level twice per iteration and it is the largest
coarse level. In 3-D the fine kernels take a one-byte edge mask and one conductance per axis
(:mod:`planners._grid3_kernels`); across a block face 0-4 fine edges of one axis meet, so the
block grid stores the count of each axis in a 3-bit field of a uint16 (conductance
``g_a * count``) and runs on the same kernels, compiled for that dtype.

A block that holds several pieces (a wall cutting it diagonally, two boxes meeting at an
edge) keeps its largest piece on the grid; the others become *extra* nodes
(:class:`PatchedGridLevel`), coupled to whatever grid cells or extra nodes their fine edges
reach. The level is still exactly the Galerkin operator of the pieces, so the hierarchy
converges as on the CSR level. Ways that keep a pure grid cost iterations instead (128^3
benchmark map, 28 two-piece blocks of 238 341; 8 iterations with the pieces kept apart):
a block's second piece merged into it 10, left out of the coarse space 11, merged into the
neighbouring block it shares most edges with (couplings that leave the stencil lumped) 10.
The smoother of the patched level is a block Gauss-Seidel: the grid's red-black sweeps
with the extra nodes held (their couplings moved into the grid's right-hand side), then
one Gauss-Seidel pass over the extra nodes; the post-smoother is its exact adjoint (extra
nodes backwards, then the grid's adjoint sweeps), so the cycle stays symmetric.
"""

import numpy as np
import scipy.sparse as sp

from ._block_setup import block_aggregate, block_galerkin, missing_axes
from ._buffers import POOL
from ._graph_solver import CSRLevel
from ._jit import njit

__all__ = ["PatchedGridLevel", "coarsen_structured", "structured_coarse_level"]

#: most extra nodes, as a fraction of the blocks that hold free space, for which the
#: structured level is built (chosen, not tuned: the benchmark maps have 0 to 0.012 %; a level
#: with many extra nodes is an irregular graph, which the CSR level handles as well)
MAX_EXTRA = 0.05


def structured_coarse_level(fine, aggregate, n_aggregates, coords):
    """The structured first coarse level of a grid level, or None.

    Parameters
    ----------
    fine : GridLevel
        The finest level (2-D or 3-D), before its set-up arrays are released.
    aggregate : ndarray of int64, (fine.n,)
        The connected block pieces of the fine cells (from ``block_aggregate``; -1 inactive).
    n_aggregates : int
    coords : ndarray of int64, (n_aggregates, 3)
        Block coordinates of each piece (2-D as (0, i, j)).

    Returns
    -------
    None (more than :data:`MAX_EXTRA` extra pieces), or (level, cell_of, block_active):
    a ``GridLevel`` (every block one piece) or :class:`PatchedGridLevel`, the level node of
    every fine cell (-1 inactive), and which blocks hold a grid node.
    """
    from ._multigrid import GridLevel  # the grid kernels' level (imports this module)

    shape3 = (1,) * (3 - len(fine.shape)) + fine.shape
    blocks3 = tuple((n + 1) // 2 for n in shape3)
    n_grid = int(np.prod(blocks3))
    aggregate = np.asarray(aggregate).reshape(-1)
    block_of_piece = np.ravel_multi_index(tuple(coords.T), blocks3).astype(np.int64)
    size = _piece_sizes(aggregate, n_aggregates)
    node_of_piece = np.empty(n_aggregates, dtype=np.int64)
    n_extra = _number_pieces(block_of_piece, size, n_grid, node_of_piece)
    if n_extra > MAX_EXTRA * (n_aggregates - n_extra):
        return None
    parent = _node_of_cell(aggregate, node_of_piece)
    c3 = missing_axes(fine.shape) + tuple(c.reshape(shape3) for c in fine.c)
    face = POOL.zeros((3, *blocks3))
    node_excess = POOL.zeros(n_grid + n_extra)
    used = np.zeros(n_grid, dtype=bool)
    capacity = 6 * int(np.count_nonzero(parent >= n_grid)) + 1
    pairs = np.empty((capacity, 2), dtype=np.int64)
    pair_c = np.empty(capacity)
    n_pairs = _patch_pass(parent, n_grid, fine.excess.reshape(shape3), c3, face, node_excess,
                          used, pairs, pair_c)
    block_shape = blocks3[3 - len(fine.shape):]
    if fine.three:
        g = fine.g
        counts = [np.rint(face[a] / g[a]).astype(np.uint16) if g[a] > 0
                  else np.zeros(blocks3, np.uint16) for a in range(3)]
        stencil = [g[a] * counts[a] for a in range(3)]
        edges = (counts[0] | (counts[1] << 3) | (counts[2] << 6), g)
    else:
        stencil = [face[1].reshape(block_shape), face[2].reshape(block_shape)]
        edges = None
    u, v, c = _sum_pairs(pairs[:n_pairs], pair_c[:n_pairs], n_grid + n_extra)
    grid_excess = node_excess[:n_grid].copy()
    # an extra node's coupling to a grid cell is, for the grid's own sweep, conductance to a
    # held value: it goes into the grid's excess (and diagonal)
    to_grid = u < n_grid
    np.add.at(grid_excess, u[to_grid], c[to_grid])
    diag = grid_excess.reshape(block_shape).copy()
    for axis, s in enumerate(stencil):
        diag += s + np.roll(s, 1, axis=axis)
    diag = np.where(used.reshape(block_shape), diag, 0.0)
    grid = GridLevel(block_shape, diag, grid_excess.reshape(block_shape), stencil, edges=edges)
    if n_extra == 0:
        return grid, parent, used.reshape(block_shape)
    extra_pieces = np.flatnonzero(node_of_piece >= n_grid)
    level = PatchedGridLevel(
        grid, node_excess[:n_grid], node_excess[n_grid:], coords[extra_pieces], (u, v, c)
    )
    return level, parent, used.reshape(block_shape)


def coarsen_structured(level, block_active):
    """(aggregate, n_aggregates, keys) of a structured level's next coarsening: the
    connected pieces of its blocks; an extra node of a patched level is an aggregate of its
    own (keys: block coordinates, as :func:`planners._block_setup.block_aggregate` gives)."""
    grid = level.grid if isinstance(level, PatchedGridLevel) else level
    shape3 = (1,) * (3 - len(grid.shape)) + grid.shape
    zeros = missing_axes(grid.shape)
    agg, n, keys = block_aggregate(
        block_active.reshape(shape3), *zeros, *(c.reshape(shape3) for c in grid.c)
    )
    if grid is level:
        return agg, n, keys
    n_extra = level.n - level.n_grid
    aggregate = np.concatenate([agg, n + np.arange(n_extra, dtype=np.int64)])
    return aggregate, n + n_extra, np.vstack([keys, level.positions // 2])


class PatchedGridLevel:
    """A block grid (``grid``, a ``GridLevel``) plus extra nodes ``n_grid .. n - 1``.

    Parameters
    ----------
    grid : GridLevel
        The block grid; its excess holds, besides the true excess, each cell's couplings to
        extra nodes.
    grid_excess : ndarray of float, (grid.n,)
        The true excess of the grid cells (conductance to clamped nodes).
    extra_excess : ndarray of float, (n_extra,)
    positions : ndarray of int64, (n_extra, 3)
        Block coordinates of the extra nodes (2-D as (0, i, j)).
    couplings : (u, v, c)
        Level nodes ``u < v`` (``v`` extra) and their conductance ``c > 0``, each pair once.
    """

    def __init__(self, grid, grid_excess, extra_excess, positions, couplings):
        self.grid = grid
        self.n_grid = grid.n
        n_extra = extra_excess.size
        self.n = self.n_grid + n_extra
        self.grid_excess = np.ascontiguousarray(grid_excess, dtype=float)
        self.positions = np.asarray(positions, dtype=np.int64)
        u, v, c = (np.asarray(a) for a in couplings)
        # the extra rows (both ends of every pair that is extra)
        rows = np.concatenate([v, u[u >= self.n_grid]]) - self.n_grid
        cols = np.concatenate([u, v[u >= self.n_grid]])
        vals = np.concatenate([c, c[u >= self.n_grid]])
        order = np.lexsort((cols, rows))
        rows, self.cols, self.vals = rows[order], cols[order].astype(np.int64), vals[order]
        self.indptr = np.searchsorted(rows, np.arange(n_extra + 1)).astype(np.int64)
        self.extra_excess = np.ascontiguousarray(extra_excess, dtype=float)
        self.extra_diag = self.extra_excess + np.bincount(rows, self.vals, minlength=n_extra)
        pos = self.extra_diag > 0  # an isolated piece (no coupling, no excess) stays put
        self.extra_inv_diag = np.where(pos, 1.0 / np.where(pos, self.extra_diag, 1.0), 0.0)
        # the grid's side of the couplings: held extra values move into its right-hand side
        to_grid = u < self.n_grid
        self.g_node = u[to_grid].astype(np.int64)
        self.g_extra = (v[to_grid] - self.n_grid).astype(np.int64)
        self.g_c = np.ascontiguousarray(c[to_grid], dtype=float)
        self.touched = np.unique(self.g_node)
        self._saved = np.empty(self.touched.size)
        self._old = np.empty(n_extra)
        self._agg_source = self._agg_grid = None
        self.three = grid.three

    def _grid_aggregate(self, aggregate):
        """The grid part of ``aggregate``, one view per aggregate array (the grid level
        caches its int32 copy by identity)."""
        if aggregate is not self._agg_source:
            self._agg_source = aggregate
            self._agg_grid = aggregate[: self.n_grid]
        return self._agg_grid

    def _shift(self, b, x):
        _shift_rhs(b, x, self.n_grid, self.g_node, self.g_extra, self.g_c, self.touched,
                   self._saved)

    def _restore(self, b):
        b[self.touched] = self._saved

    def smooth_restrict(self, x, b, sweeps, aggregate, coarse, zero_start=False):
        """``sweeps`` grid sweeps (extra nodes held), one forward pass over the extra
        nodes, then coarse = P^T (b - A x)."""
        ng = self.n_grid
        xg, bg = x[:ng], b[:ng]
        if zero_start:
            x[ng:] = 0.0  # the grid's right-hand side then needs no shift
        else:
            self._shift(bg, x)
        self.grid.smooth_restrict(xg, bg, sweeps, self._grid_aggregate(aggregate), coarse,
                                  zero_start)
        if not zero_start:
            self._restore(bg)
        self._old[:] = x[ng:]
        _extra_sweep(x, b, ng, self.indptr, self.cols, self.vals, self.extra_inv_diag, False,
                     aggregate, coarse, 0.0, False)
        _extra_restrict(x, b, self._old, ng, self.indptr, self.cols, self.vals,
                        self.extra_excess, aggregate, coarse, self.g_node, self.g_extra,
                        self.g_c)

    def prolong_smooth(self, x, b, sweeps, aggregate, coarse, scale):
        """x += scale P coarse, one backward pass over the extra nodes, then ``sweeps``
        adjoint grid sweeps (extra nodes held): the adjoint of :meth:`smooth_restrict`."""
        ng = self.n_grid
        x[ng:] += scale * coarse[aggregate[ng:]]
        # the grid's correction is applied by its kernel below; the extra pass reads the
        # corrected grid values (x + scale * coarse) directly
        _extra_sweep(x, b, ng, self.indptr, self.cols, self.vals, self.extra_inv_diag, True,
                     aggregate, coarse, scale, True)
        bg = b[:ng]
        self._shift(bg, x)
        self.grid.prolong_smooth(x[:ng], bg, sweeps, self._grid_aggregate(aggregate), coarse,
                                 scale)
        self._restore(bg)

    def matvec(self, x, out):
        """out = A x; returns x . A x."""
        ng = self.n_grid
        self.grid.matvec(x[:ng], out[:ng])
        _coupled_matvec(x, out, ng, self.indptr, self.cols, self.vals, self.extra_excess,
                        self.g_node, self.g_extra, self.g_c)
        return float(x @ out)

    def residual(self, x, b, out):
        self.matvec(x, out)
        np.subtract(b, out, out=out)

    def release_setup_arrays(self):
        self.grid.release_setup_arrays()

    def astype(self, dtype):
        """A copy whose values are stored in ``dtype`` (for the mixed-precision cycle)."""
        out = object.__new__(PatchedGridLevel)
        out.__dict__.update(self.__dict__)
        out.grid = self.grid.astype(dtype)
        for name in ("vals", "extra_excess", "extra_inv_diag", "g_c"):
            setattr(out, name, getattr(self, name).astype(dtype))
        out._saved = np.empty(self.touched.size, dtype)
        out._old = np.empty(self.n - self.n_grid, dtype)
        out._agg_source = out._agg_grid = None
        return out

    def galerkin(self, aggregate, n_aggregates):
        """P^T A P for an aggregate from :func:`coarsen_structured` (the grid's block pieces
        first, then one aggregate per extra node)."""
        grid, ng = self.grid, self.n_grid
        agg_grid = np.ascontiguousarray(aggregate[:ng], dtype=np.int64)
        n_grid_agg = int(agg_grid.max()) + 1
        shape3 = (1,) * (3 - len(grid.shape)) + grid.shape
        zeros = missing_axes(grid.shape)
        # the grid's own operator (true excess, no extra couplings) ...
        c3 = zeros + tuple(c.reshape(shape3) for c in grid.c)
        true_diag = self.grid_excess.reshape(shape3) + sum(
            c + np.roll(c, 1, axis=a) for a, c in enumerate(c3)
        )
        true_diag = np.where(grid.diag.reshape(shape3) > 0, true_diag, 0.0)
        gal = CSRLevel(*block_galerkin(np.array(shape3, dtype=np.int64), true_diag,
                                       self.grid_excess.reshape(shape3), *c3, agg_grid,
                                       n_grid_agg))
        matrix = sp.block_diag(
            [gal.to_scipy(), sp.csr_matrix((n_aggregates - n_grid_agg,) * 2)], format="csr"
        )
        # ... plus every coupling that involves an extra node, and the extra excess
        ext = np.arange(self.n - ng).repeat(np.diff(self.indptr))
        u = aggregate[ng + ext]
        v = aggregate[self.cols]
        keep = ext + ng < self.cols  # each extra-extra pair once; extra-grid pairs once
        keep |= self.cols < ng
        u, v, c = u[keep], v[keep], self.vals[keep]
        lap = sp.coo_matrix(
            (np.concatenate([-c, -c, c, c]),
             (np.concatenate([u, v, u, v]), np.concatenate([v, u, u, v]))),
            shape=(n_aggregates,) * 2,
        )
        ae = aggregate[ng:]
        lap = lap + sp.coo_matrix((self.extra_excess, (ae, ae)), shape=(n_aggregates,) * 2)
        excess = np.zeros(n_aggregates)
        excess[:n_grid_agg] = gal.excess
        np.add.at(excess, ae, self.extra_excess)
        return CSRLevel.from_scipy((matrix + lap).tocsr(), excess)


@njit
def _piece_sizes(aggregate, n_aggregates):
    """Cells per piece (``np.bincount`` of the non-negative entries, in one pass: 14 -> ~2 ms
    at 128^3)."""
    size = np.zeros(n_aggregates, dtype=np.int64)
    for a in aggregate:
        if a >= 0:
            size[a] += 1
    return size


@njit
def _node_of_cell(aggregate, node_of_piece):
    """The level node of every fine cell, -1 where the cell is in no piece."""
    out = np.empty(aggregate.size, dtype=np.int64)
    for k in range(aggregate.size):
        a = aggregate[k]
        out[k] = node_of_piece[a] if a >= 0 else -1
    return out


@njit
def _number_pieces(block_of_piece, size, n_grid, node_of_piece):
    """Level node of every block piece: the largest piece of a block (the first of equals)
    is its grid cell, the others extra nodes n_grid, n_grid + 1, ... in piece order. The
    pieces of a block are numbered consecutively. Returns the number of extra nodes."""
    n = block_of_piece.size
    n_extra = 0
    start = 0
    while start < n:
        block = block_of_piece[start]
        stop = start
        best = start
        while stop < n and block_of_piece[stop] == block:
            if size[stop] > size[best]:
                best = stop
            stop += 1
        for p in range(start, stop):
            if p == best:
                node_of_piece[p] = block
            else:
                node_of_piece[p] = n_grid + n_extra
                n_extra += 1
        start = stop
    return n_extra


@njit
def _patch_pass(parent, n_grid, excess, c3, face, node_excess, used, pairs, pair_c):
    """One pass over the fine cells and their +1 edges: each node's excess, which blocks
    hold a grid node, the conductance across each block's last face between grid nodes, and
    every other coupling between different nodes as a pair (returns how many)."""
    n0, n1, n2 = excess.shape
    count = 0
    for i in range(n0):
        for j in range(n1):
            for k in range(n2):
                pu = parent[(i * n1 + j) * n2 + k]
                if pu < 0:
                    continue
                node_excess[pu] += excess[i, j, k]
                if pu < n_grid:
                    used[pu] = True
                for axis in range(3):
                    c = c3[axis][i, j, k]
                    if c == 0.0:
                        continue
                    ni = (i + 1) % n0 if axis == 0 else i
                    nj = (j + 1) % n1 if axis == 1 else j
                    nk = (k + 1) % n2 if axis == 2 else k
                    pv = parent[(ni * n1 + nj) * n2 + nk]
                    if pv == pu:
                        continue
                    if pu < n_grid and pv < n_grid:
                        # grid cells of two blocks: the edge leaves u's block by its +1 face
                        face[axis, i // 2, j // 2, k // 2] += c
                    else:
                        pairs[count, 0] = min(pu, pv)
                        pairs[count, 1] = max(pu, pv)
                        pair_c[count] = c
                        count += 1
    return count


def _sum_pairs(pairs, c, n_nodes):
    """(u, v, c) with the conductances of equal pairs summed, sorted by (u, v)."""
    key = pairs[:, 0] * n_nodes + pairs[:, 1]
    unique, inverse = np.unique(key, return_inverse=True)
    return unique // n_nodes, unique % n_nodes, np.bincount(inverse, c, minlength=unique.size)


@njit
def _shift_rhs(b, x, n_grid, g_node, g_extra, g_c, touched, saved):
    """Save the touched grid right-hand sides, then b_g += c x_e over the couplings (the
    held extra values as conductance to fixed nodes)."""
    for t in range(touched.size):
        saved[t] = b[touched[t]]
    for k in range(g_node.size):
        b[g_node[k]] += g_c[k] * x[n_grid + g_extra[k]]


@njit
def _extra_sweep(x, b, n_grid, indptr, cols, vals, inv_diag, reverse, aggregate, coarse,
                 scale, corrected):
    """One Gauss-Seidel pass over the extra nodes (``reverse``: backwards, the adjoint);
    with ``corrected`` a grid neighbour reads x + scale * coarse[aggregate] (the correction
    its kernel applies next)."""
    n_extra = indptr.size - 1
    for ee in range(n_extra):
        e = n_extra - 1 - ee if reverse else ee
        s = b[n_grid + e]
        for k in range(indptr[e], indptr[e + 1]):
            j = cols[k]
            value = x[j]
            if corrected and j < n_grid and aggregate[j] >= 0:
                value = value + scale * coarse[aggregate[j]]
            s += vals[k] * value
        x[n_grid + e] = s * inv_diag[e]


@njit
def _extra_restrict(x, b, old, n_grid, indptr, cols, vals, extra_excess, aggregate, coarse,
                    g_node, g_extra, g_c):
    """coarse += the extra rows' residuals, and the change of the grid rows' residuals since
    their sweep saw the extra values ``old``."""
    for e in range(indptr.size - 1):
        xe = x[n_grid + e]
        s = b[n_grid + e] - extra_excess[e] * xe
        for k in range(indptr[e], indptr[e + 1]):
            s += vals[k] * (x[cols[k]] - xe)
        coarse[aggregate[n_grid + e]] += s
    for k in range(g_node.size):
        a = aggregate[g_node[k]]
        if a >= 0:
            e = g_extra[k]
            coarse[a] += g_c[k] * (x[n_grid + e] - old[e])


@njit
def _coupled_matvec(x, out, n_grid, indptr, cols, vals, extra_excess, g_node, g_extra, g_c):
    """Complete out = A x after the grid's matvec: its rows' couplings to extra nodes (the
    grid's excess already holds their diagonal part), and the extra rows."""
    for k in range(g_node.size):
        out[g_node[k]] -= g_c[k] * x[n_grid + g_extra[k]]
    for e in range(indptr.size - 1):
        xe = x[n_grid + e]
        s = extra_excess[e] * xe
        for k in range(indptr[e], indptr[e + 1]):
            s += vals[k] * (xe - x[cols[k]])
        out[n_grid + e] = s
