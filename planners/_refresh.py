"""Reusing a grid multigrid set-up after the obstacles moved a little.

An obstacle move changes the operator only at the cells that joined or left the solved
region and at their neighbours. A new set-up (block aggregation, Galerkin products, the
coarse levels) costs ~50-60 ms at 1024^2 and ~0.1 s at 128^3, as much as half a cold solve;
the exact update of :mod:`planners._rebuild` (the default on-line) 5-25 ms. Cheaper still,
and opt-in, :meth:`GridMultigridSolver.refresh` patches the finest level in place over the box
around those cells (conductances, 1/d, row sums, the aggregate map) and keeps the coarse
levels as they were. The finest level, which is the operator CG iterates with, is then
exactly the new one; the cycle built on the old coarse levels stays symmetric positive
definite (the coarse correction ``s P A_c^-1 P^T`` is positive semi-definite for any SPD
``A_c``, and the smoother is a Gauss-Seidel sweep of the new operator), so CG still converges
to the new map, only the preconditioner is a little worse. Cells that left the solved
region leave their aggregate; a cell that joined it enters the aggregate of a solved
neighbour in its 2 x 2 (x 2) block, if any (else only the smoother sees it).

Stale coarse levels can be a poor preconditioner, though, where the change alters what they
are built from: a gate closing a corridor leaves coarse couplings through it, and the cycle
keeps pushing corrections across (the re-planning demo's worst residual after 2 cycles per
tick went from 3.7e-3 to 1.1e-1). :func:`block_topology_kept` refuses those changes: every
block around the change must stay solved in one piece or not at all, with the same faces to
its neighbour blocks crossed by an edge. Then the coarse operators are off only in the
size of a few couplings (worst residual 7.9e-3).

The values written are computed the way a fresh set-up computes them (same sums in the
same order), so a refreshed finest level equals a new one bit for bit; the tests check this.
"""

import numpy as np

from ._jit import njit

__all__ = [
    "block_topology_kept",
    "box_degree",
    "box_stencil",
    "changed_unknowns",
    "dilate",
    "neighbour_index",
    "neighbour_index_reference",
    "refresh_aggregate",
    "refresh_finest",
]


def changed_unknowns(old, new):
    """Flat indices of the cells solved for in exactly one of two operators."""
    return np.flatnonzero(old.unknown != new.unknown)


def neighbour_index(coords, axis, step, shape, periodic):
    """Flat index of each cell's neighbour ``step`` along ``axis`` and whether it exists
    (where not: the index with that coordinate clipped to the grid), for ``coords`` of shape
    (dim, m). Compiled: the NumPy form (:func:`neighbour_index_reference`) took 8 us a call
    on 5 cells and 16 us on 2 000 (against 2 and 5 us), and an obstacle move makes ~22."""
    coords = np.asarray(coords, dtype=np.int64)
    index = np.empty(coords.shape[1], dtype=np.int64)
    valid = np.empty(coords.shape[1], dtype=bool)
    _neighbour_index(coords, int(axis), int(step), np.asarray(shape, dtype=np.int64),
                     np.asarray(periodic, dtype=np.bool_), index, valid)
    return index, valid


@njit
def _neighbour_index(coords, axis, step, shape, periodic, index, valid):
    dim, m = coords.shape
    n = shape[axis]
    for k in range(m):
        flat = 0
        ok = True
        for a in range(dim):
            c = coords[a, k]
            if a == axis:
                c += step
                if periodic[a]:
                    c %= n  # (Python's modulo: non-negative)
                elif c < 0 or c >= n:
                    ok = False
                    c = min(max(c, 0), n - 1)
            flat = flat * shape[a] + c
        index[k] = flat
        valid[k] = ok


def neighbour_index_reference(coords, axis, step, shape, periodic):
    """:func:`neighbour_index` in NumPy (the slow, obvious twin)."""
    c = coords.copy()
    c[axis] += step
    if periodic[axis]:
        c[axis] %= shape[axis]
        valid = np.ones(c.shape[1], dtype=bool)
    else:
        valid = (c[axis] >= 0) & (c[axis] < shape[axis])
        c[axis] = np.clip(c[axis], 0, shape[axis] - 1)
    return np.ravel_multi_index(tuple(c), shape), valid


def dilate(graph, cells):
    """``cells`` (flat indices) and their grid neighbours (wrapping on periodic axes),
    sorted, unique."""
    cells = np.asarray(cells, dtype=np.int64)
    shape = tuple(graph.shape)
    coords = np.array(np.unravel_index(cells, shape))
    out = [cells]
    for axis in range(len(shape)):
        for step in (-1, 1):
            index, valid = neighbour_index(coords, axis, step, shape, graph.periodic)
            out.append(index[valid])
    return np.unique(np.concatenate(out))


def block_topology_kept(graph, old_unknown, new_unknown, changed):
    """Whether the 2 x 2 (x 2) blocks that hold ``changed`` cells keep what the coarse levels
    are built from: each block solved in one piece (or not at all) before and after, and
    the same faces to its neighbour blocks crossed by at least one edge. Then the coarse
    operators are off only in the size of a few couplings, never in which nodes exist or
    touch (a gate closing a corridor changes which blocks touch: stale coarse levels then
    keep pushing corrections through it)."""
    from scipy.ndimage import label

    shape = np.array(graph.shape)
    dim = shape.size
    old = old_unknown.reshape(tuple(shape))
    new = new_unknown.reshape(tuple(shape))
    blocks = np.unique(np.array(np.unravel_index(changed, tuple(shape))).T // 2, axis=0)
    for block in blocks:
        lo = 2 * block
        hi = np.minimum(lo + 2, shape)
        inside = tuple(slice(int(a), int(b)) for a, b in zip(lo, hi, strict=True))
        for grid in (old, new):
            if label(grid[inside])[1] > 1:
                return False  # a block of two pieces: the aggregation would differ
        if old[inside].any() != new[inside].any():
            return False
        for axis in range(dim):
            for side in (0, 1):
                # this block's cells on that face and the neighbour block's across it
                index = hi[axis] if side else lo[axis] - 1
                if not graph.periodic[axis] and not 0 <= index < shape[axis]:
                    continue
                index %= shape[axis]
                layer = hi[axis] - 1 if side else lo[axis]
                mine = list(inside)
                theirs = list(inside)
                mine[axis], theirs[axis] = layer, index
                if (old[tuple(mine)] & old[tuple(theirs)]).any() != (
                    new[tuple(mine)] & new[tuple(theirs)]
                ).any():
                    return False
    return True


def _box(graph, cells):
    """(lo, hi): the bounding box of ``cells`` (flat indices)."""
    coords = np.array(np.unravel_index(cells, tuple(graph.shape)))
    return coords.min(axis=1), coords.max(axis=1) + 1


def _box_with_halo(graph, unknown, lo, hi):
    """``unknown`` over the box ``lo:hi`` grown by one cell on every side (wrapped on periodic
    axes, False beyond a border)."""
    shape = tuple(graph.shape)
    index, valid = [], []
    for axis, n in enumerate(shape):
        i = np.arange(lo[axis] - 1, hi[axis] + 1)
        if graph.periodic[axis]:
            valid.append(np.ones(i.size, dtype=bool))
            i = i % n
        else:
            valid.append((i >= 0) & (i < n))
            i = np.clip(i, 0, n - 1)
        index.append(i)
    u = unknown.reshape(shape)[np.ix_(*index)]
    for axis, v in enumerate(valid):
        view = [None] * len(shape)
        view[axis] = slice(None)
        u = u & v[tuple(view)]
    return u


def box_stencil(graph, operator, lo, hi):
    """The finest level's arrays over the box ``lo:hi`` for ``operator``, computed as a
    fresh set-up computes them: (per-axis conductances, row sums, 1/d), each of the box's
    shape."""
    from ._multigrid import inverse_or_zero

    shape = tuple(graph.shape)
    dim = len(shape)
    u = _box_with_halo(graph, operator.unknown, lo, hi)
    edges = _box_edges(u)
    conductances = []
    for axis, (fwd, _) in enumerate(edges):
        g = graph.axis_conductance[axis]
        c = np.zeros(fwd.shape)  # grid_conductances' arithmetic: 0/1, then times g
        c[...] = fwd
        c *= g
        conductances.append(c)
    degree = _edge_degree(graph, edges)
    diag = np.ascontiguousarray(operator.diagonal.reshape(shape)[_slices(lo, hi)])
    if operator.singular:
        excess = np.zeros(diag.shape)
    else:
        excess = np.where(u[(slice(1, -1),) * dim], diag - degree, 0.0)
    return conductances, excess, inverse_or_zero(diag)


def _box_edges(u):
    """Per axis, whether each cell of the box has its forward and its backward edge, from
    ``u`` over the box with a halo (:func:`_box_with_halo`): the edge (cell, cell + e_axis)
    joins two solved cells (False beyond a border: no edge there)."""
    dim = u.ndim
    out = []
    for axis in range(dim):
        a = [slice(None)] * dim
        b = [slice(None)] * dim
        a[axis], b[axis] = slice(0, -1), slice(1, None)
        forward = u[tuple(a)] & u[tuple(b)]
        fwd = [slice(1, -1)] * dim
        bwd = [slice(1, -1)] * dim
        fwd[axis], bwd[axis] = slice(1, None), slice(0, -1)
        out.append((forward[tuple(fwd)], forward[tuple(bwd)]))
    return out


def _edge_degree(graph, edges):
    """GridGraph.degree's sum over a box from its :func:`_box_edges`, term by term in its
    order: the forward then the backward edge of each axis, in axis order (bit-identical)."""
    degree = np.zeros(edges[0][0].shape)
    for axis, (fwd, bwd) in enumerate(edges):
        g = graph.axis_conductance[axis]
        degree += g * fwd
        degree += g * bwd
    return degree


def box_degree(graph, unknown, lo, hi):
    """``graph.degree(~unknown)`` over the box ``lo:hi`` only (of the box's shape), bit for
    bit (tested): what an obstacle move changes of the operator's diagonal."""
    return _edge_degree(graph, _box_edges(_box_with_halo(graph, unknown, lo, hi)))


def _slices(lo, hi):
    return tuple(slice(int(a), int(b)) for a, b in zip(lo, hi, strict=True))


def _seam_edges(level, axis):
    """Which cells of the last slice along a periodic ``axis`` have an edge across the seam."""
    if level.three:
        return (np.take(level.mask, -1, axis) & np.uint8(1 << axis)) != 0
    return np.take(level._c[axis], -1, axis) != 0


def refresh_finest(level, graph, operator, cells):
    """Patch a structured finest ``GridLevel`` in place to ``operator`` over the box around
    ``cells`` (the cells whose solved status changed, dilated by one). Returns False and
    changes nothing where the level cannot follow: an axis of a 3-D level that had no edge
    gains one (the level keeps one conductance per axis), or edges across a periodic seam
    appear or all vanish (which colours touch, and whether rows wrap, would change)."""
    from ._grid3_kernels import edge_mask

    lo, hi = _box(graph, cells)
    conductances, excess, inv_diag = box_stencil(graph, operator, lo, hi)
    shape = tuple(graph.shape)
    box = _slices(lo, hi)
    for axis, c in enumerate(conductances):
        if graph.periodic[axis] and hi[axis] == shape[axis]:
            before = _seam_edges(level, axis)
            after = before.copy()
            after[box[:axis] + box[axis + 1 :]] = np.take(c, -1, axis) != 0
            if before.any() != after.any():
                return False
    if level.three:
        mask, _ = edge_mask(tuple(np.ascontiguousarray(c) for c in conductances))
        if any(level.g[a] == 0.0 and np.any(mask & np.uint8(1 << a)) for a in range(3)):
            return False
        level.mask[box] = mask
    else:
        for axis, c in enumerate(conductances):
            level._c[axis][box] = c
    level.excess[box] = excess
    level.inv_diag[box] = inv_diag
    level.diag = np.ascontiguousarray(operator.diagonal.reshape(shape), dtype=float)
    return True


def refresh_aggregate(aggregate, cached, shape, unknown, cells):
    """Fix the finest level's aggregate map after the cells ``cells`` changed their solved
    status: a cell no longer solved leaves its aggregate (-1); a cell newly solved joins the
    aggregate of a solved edge neighbour inside its 2 x 2 (x 2) block, if there is one.
    ``cached``: the level's int32 copy of the map (or None), patched alike."""
    _fix_aggregate(
        aggregate,
        np.zeros((1, 1), np.int32) if cached is None else cached.reshape(1, -1),
        cached is not None,
        np.array(shape, dtype=np.int64),
        unknown,
        np.asarray(cells, dtype=np.int64),
    )


@njit
def _fix_aggregate(aggregate, cached, has_cached, shape, unknown, cells):
    dim = shape.size
    coord = np.zeros(dim, dtype=np.int64)
    for c in cells:
        value = -1
        if unknown[c]:
            rest = c
            for a in range(dim - 1, -1, -1):
                coord[a] = rest % shape[a]
                rest //= shape[a]
            stride = 1
            for a in range(dim - 1, -1, -1):
                # the neighbour along axis a inside the same block (blocks start at even cells)
                step = 1 if coord[a] % 2 == 0 else -1
                if 0 <= coord[a] + step < shape[a]:
                    nb = c + step * stride
                    if unknown[nb] and aggregate[nb] >= 0 and value < 0:
                        value = aggregate[nb]
                stride *= shape[a]
        aggregate[c] = value
        if has_cached:
            cached[0, c] = value
