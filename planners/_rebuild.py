"""An exact update of a grid multigrid set-up after an obstacle move.

:mod:`planners._refresh` keeps the coarse levels as they were, which costs accuracy where
the move changes what they are built from. Here nothing is stale: the finest level is
patched (:func:`~planners._refresh.refresh_finest`), the fine-to-block map and the block
grid (:mod:`planners._grid_coarse`) are patched in the blocks around the change, and the
levels below the block grid, which are 4x (8x in 3-D) smaller than it, are built again from
it. Every patched value is computed with a new set-up's sums in the same order, so the
hierarchy, and every map solved with it, equals a new set-up's bit for bit (the tests
compare them array by array). On the benchmark's maps (one obstacle cell moved by one
cell, min of 8) the update takes 13 ms against a new set-up's 53 ms on the 1024^2 random
blocks, 24 against 49 ms on the 1024^2 serpentine (whose first CSR level is factorised
again), 20 against 88 ms at 128^3; most of it is the levels below the block grid.

It applies where every 2 x 2 (x 2) block around the change holds at most one piece of the
solved region after the move, and no block within one block of those holds an extra piece
(the block grid's extra nodes, numbered over the whole grid, then stay as they are).
Otherwise, and where ``refresh_finest`` cannot follow (a periodic seam, a 3-D axis gaining
its first edge), the caller makes a new set-up.
"""

from functools import partial

import numpy as np

from ._block_aggregate import block_cells as cells_of_block
from ._grid_coarse import MAX_EXTRA, PatchedGridLevel, coarsen_structured
from ._jit import njit
from ._refresh import dilate, refresh_finest

__all__ = ["rebuild_structured"]

#: an exact update takes on changes of at most 1/REBUILD_MAX_SHARE of the cells (its patch
#: is O(changed cells); a new 128^2 box at 1024^2, 16 384 cells, took 22 ms against a new
#: set-up's 50 ms)
REBUILD_MAX_SHARE = 16


def rebuild_structured(solver, operator, changed, defer=False):
    """Update ``solver`` (a structured :class:`GridMultigridSolver`) to ``operator``, whose
    solved cells differ in ``changed``; False, changing nothing, where it cannot. With
    ``defer`` the levels below the block grid are made when a cycle first needs them
    (:meth:`~planners._graph_solver.AggregationHierarchy.defer_below_grid`)."""
    hierarchy = solver.hierarchy
    graph = operator.graph
    if hierarchy.first_csr != 2 or solver._block_active is None or changed.size == 0:
        return False
    if changed.size > graph.n_nodes // REBUILD_MAX_SHARE:
        return False
    finest, level = hierarchy.levels[0], hierarchy.levels[1]
    grid = level.grid if isinstance(level, PatchedGridLevel) else level
    shape3 = (1,) * (3 - graph.dim) + tuple(graph.shape)
    blocks3 = tuple((n + 1) // 2 for n in shape3)
    periodic3 = (False,) * (3 - graph.dim) + tuple(graph.periodic)
    cells = dilate(graph, changed)
    block = np.unique(np.ravel_multi_index(
        tuple(c // 2 for c in np.unravel_index(cells, shape3)), blocks3))
    unknown = operator.unknown
    s3, b3, p3 = np.array(shape3), np.array(blocks3), np.array(periodic3)
    g3 = np.array((0.0,) * (3 - graph.dim) + tuple(graph.axis_conductance))
    pieces = _block_pieces(unknown, s3, p3, g3, block, b3)
    if pieces.max() > 1:
        return False  # a block in two pieces: an extra node the block grid would number
    if isinstance(level, PatchedGridLevel):
        if _near(level.positions, block, blocks3, periodic3):
            return False
        if _at_seam(block, blocks3, periodic3):
            return False  # the block grid's flags could change (see below)
        # a new set-up builds the block grid only while the extra nodes stay few
        grid_nodes = int(solver._block_active.sum()) + int(
            np.count_nonzero(pieces) - np.count_nonzero(solver._block_active.reshape(-1)[block]))
        if level.n - level.n_grid > MAX_EXTRA * grid_nodes:
            return False
    if not refresh_finest(finest, graph, operator, cells):
        return False
    # --- from here on every step succeeds -----------------------------------------------
    _patch_node_of_cell(hierarchy.aggregates[0], finest, s3, block, b3, unknown)
    face = np.zeros((block.size, 3))
    node_excess = np.zeros(block.size)
    used = np.zeros(block.size, dtype=bool)
    _block_sums(unknown, s3, p3, g3, finest.excess.reshape(shape3), block, b3, face,
                node_excess, used)
    solver._block_active.reshape(-1)[block] = used
    if isinstance(level, PatchedGridLevel):
        level.grid_excess[block] = node_excess  # no extra node couples to these blocks
    _write_block_grid(grid, block, face, node_excess, graph.dim)
    _update_diagonal(grid, block, solver._block_active.reshape(-1))
    # The block grid's colour and wrap flags stay as they are. They depend on its faces
    # across a periodic seam, which sum the fine seam's edges between grid nodes: without
    # extra nodes those are all seam edges, whose existence refresh_finest keeps; with them
    # the update refused changes at the seam blocks.
    if defer:  # (what the hierarchy keeps holds no reference back to it: no cycle)
        hierarchy.defer_below_grid(partial(_levels_below, level, solver._block_active))
    else:
        _levels_below(level, solver._block_active, hierarchy)
    return True


def _levels_below(level, block_active, hierarchy):
    """Make ``hierarchy``'s levels below the block grid ``level`` again, from it and its
    active blocks as they are when this runs (both are patched in place)."""
    hierarchy.rebuild_below_grid(*coarsen_structured(level, block_active))


def _near(positions, block, blocks3, periodic3):
    """Whether any extra node (block coordinates ``positions``) lies within one block of
    ``block`` (flat block indices), wrapping on periodic axes."""
    if positions.size == 0:
        return False
    extra = np.ravel_multi_index(tuple(positions.T), blocks3)
    coords = np.array(np.unravel_index(block, blocks3))  # (3, m)
    for offset in np.ndindex(3, 3, 3):
        c = coords + (np.array(offset) - 1)[:, None]
        valid = np.ones(block.size, dtype=bool)
        for axis, n in enumerate(blocks3):
            if periodic3[axis]:
                c[axis] %= n
            else:
                valid &= (c[axis] >= 0) & (c[axis] < n)
        c = np.where(valid, c, 0)
        if np.isin(np.ravel_multi_index(tuple(c), blocks3)[valid], extra).any():
            return True
    return False


def _at_seam(block, blocks3, periodic3):
    """Whether any of ``block`` is in the last block slice along a periodic axis (where
    the block grid keeps its faces across the seam)."""
    coords = np.unravel_index(block, blocks3)
    return any(periodic3[a] and np.any(coords[a] == blocks3[a] - 1) for a in range(3))


@njit
def _block_cells(shape3, b, blocks3, out):
    """The fine cells of flat block ``b`` in C order into ``out``; returns how many."""
    bi, rest = divmod(b, blocks3[1] * blocks3[2])
    bj, bk = divmod(rest, blocks3[2])
    return cells_of_block(shape3[0], shape3[1], shape3[2], bi, bj, bk, out)


@njit
def _neighbour(shape3, periodic3, cell, axis):
    """The +1 neighbour of ``cell`` along ``axis`` (wrapping on a periodic axis), or -1."""
    n0, n1, n2 = shape3
    i, rest = divmod(cell, n1 * n2)
    j, k = divmod(rest, n2)
    c = (i, j, k)[axis]
    n = shape3[axis]
    if c == n - 1:
        if not periodic3[axis]:
            return -1
        step = -(n - 1)
    else:
        step = 1
    stride = n1 * n2 if axis == 0 else (n2 if axis == 1 else 1)
    return cell + step * stride


@njit
def _block_pieces(unknown, shape3, periodic3, g3, block, blocks3):
    """Connected pieces of the solved cells of each block (edges inside the block only)."""
    out = np.zeros(block.size, dtype=np.int64)
    cells = np.empty(8, dtype=np.int64)
    label = np.empty(8, dtype=np.int64)
    for m in range(block.size):
        count = _block_cells(shape3, block[m], blocks3, cells)
        for p in range(count):
            label[p] = p if unknown[cells[p]] else -1
        changed = True
        while changed:  # at most 8 cells: relax labels to the smallest reachable
            changed = False
            for p in range(count):
                if label[p] < 0:
                    continue
                for axis in range(3):
                    if g3[axis] == 0.0:
                        continue
                    nb = _neighbour(shape3, periodic3, cells[p], axis)
                    for q in range(count):
                        if cells[q] == nb and label[q] >= 0 and label[q] != label[p]:
                            low = min(label[p], label[q])
                            label[p] = label[q] = low
                            changed = True
        pieces = 0
        for p in range(count):
            if label[p] == p:
                pieces += 1
        out[m] = pieces
    return out


def _patch_node_of_cell(parent, finest, shape3, block, blocks3, unknown):
    """The fine-to-block-grid map of the cells of ``block``: their block's grid node where
    solved, else -1 (each such block holds at most one piece, its grid node); the finest
    level's int32 copy alike."""
    cached = finest._agg_kernel if finest._agg_source is parent else None
    _write_parent(parent, np.zeros(1, np.int32) if cached is None else cached.reshape(-1),
                  cached is not None, shape3, block, blocks3, unknown)


@njit
def _write_parent(parent, cached, has_cached, shape3, block, blocks3, unknown):
    cells = np.empty(8, dtype=np.int64)
    for m in range(block.size):
        count = _block_cells(shape3, block[m], blocks3, cells)
        for p in range(count):
            value = block[m] if unknown[cells[p]] else -1
            parent[cells[p]] = value
            if has_cached:
                cached[cells[p]] = value


@njit
def _block_sums(unknown, shape3, periodic3, g3, excess3, block, blocks3, face, node_excess,
                used):
    """Per block of ``block`` what ``_grid_coarse._patch_pass`` sums for a grid node: the
    excess of its cells, whether it holds one, and the conductance across its +1 faces, in
    the same order (its cells in C order, the conductance as ``grid_conductances`` gives
    it: the axis conductance where both cells are solved)."""
    cells = np.empty(8, dtype=np.int64)
    n1, n2 = shape3[1], shape3[2]
    for m in range(block.size):
        b = block[m]
        count = _block_cells(shape3, b, blocks3, cells)
        for p in range(count):
            cell = cells[p]
            if not unknown[cell]:
                continue
            i, rest = divmod(cell, n1 * n2)
            j, k = divmod(rest, n2)
            node_excess[m] += excess3[i, j, k]
            used[m] = True
            for axis in range(3):
                nb = _neighbour(shape3, periodic3, cell, axis)
                if nb < 0 or not unknown[nb] or g3[axis] == 0.0:
                    continue
                ni, rest = divmod(nb, n1 * n2)
                nj, nk = divmod(rest, n2)
                if ((ni // 2) * blocks3[1] + nj // 2) * blocks3[2] + nk // 2 != b:
                    face[m, axis] += g3[axis]


def _write_block_grid(grid, block, face, node_excess, dim):
    """The block grid's excess and stencil at ``block``, as ``structured_coarse_level``
    makes them from the face sums: 2-D float conductances, 3-D uint16 edge counts."""
    grid.excess.reshape(-1)[block] = node_excess
    if dim == 2:
        for axis in range(2):
            grid._c[axis].reshape(-1)[block] = face[:, axis + 1]
        return
    code = np.zeros(block.size, dtype=np.uint16)
    for axis, g in enumerate(grid.g):
        if g > 0:
            count = np.rint(face[:, axis] / g).astype(np.uint16)
            code |= count << np.uint16(3 * axis)
    grid.mask.reshape(-1)[block] = code


def _stencil_at(grid, axis, index):
    """The block grid's conductance along ``axis`` at flat ``index``, as the set-up has it
    (3-D: the axis conductance times the edge count)."""
    if not grid.three:
        return grid._c[axis].reshape(-1)[index]
    count = (grid.mask.reshape(-1)[index] >> np.uint16(3 * axis)) & np.uint16(7)
    return grid.g[axis] * count


def _update_diagonal(grid, block, active):
    """diag and 1/d of ``block``, term by term in ``structured_coarse_level``'s order. Only
    these change: a face conductance changes with an edge at a changed cell, and both ends
    of such an edge lie in the dilated cells whose blocks ``block`` holds."""
    from ._multigrid import inverse_or_zero

    shape = grid.shape
    coords = np.array(np.unravel_index(block, shape))
    d = grid.excess.reshape(-1)[block].copy()
    for axis in range(len(shape)):
        below = coords.copy()
        below[axis] = (below[axis] - 1) % shape[axis]  # np.roll wraps on every axis
        d += _stencil_at(grid, axis, block) + _stencil_at(
            grid, axis, np.ravel_multi_index(tuple(below), shape))
    d = np.where(active[block], d, 0.0)
    grid.diag.reshape(-1)[block] = d
    grid.inv_diag.reshape(-1)[block] = inverse_or_zero(d)
