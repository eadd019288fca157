"""A local first guess after an obstacle move: the change solved in a ball of free space.

An obstacle that moves changes the operator at a few cells, and the warm start's residual
lives next to them (:meth:`planners.OnlinePlanner.update`). How far the map's change
reaches is again set by the geometry (see :mod:`planners._local_correction`): it dies out
exponentially along a corridor, algebraically in the open. A box around the cells is the
wrong shape in a maze: the change runs along the corridor, and a square box wide enough to
contain it there covers the parallel corridors too. On the 1024^2 serpentine (corridors 8
wide) a one-cell obstacle moving along its corridor left 2.9e-4 of the change on the sides
of a box of radius 32 (3 656 cells); the next box, radius 64, was over the size cap, and
the warm solve needed one CG iteration. The *ball* of the cells within graph distance R of
the changed ones, through free space only, follows the corridor: 1 019 cells reach R = 64
there, the change left on its last layer is 1e-11-2e-9 of its peak, and no CG iteration is
left. In the open the ball is a diamond of about the box's reach, and the change still
falls off algebraically: it saves what the box saved.

Unlike the plant's box, a ball is not kept: the operator changes with every obstacle move,
so its factor would be stale. An obstacle moving along a corridor changes no resistance, so
nothing behind it shifts; one moving across it does (mid-corridor it blocks more current
than beside a wall), and so does any move with the inflow everywhere (the current it meets
differs from cell to cell): the map behind shifts by a constant, the change stops dying out
along the corridor, and the ball alone left 3-4 CG iterations on the serpentine. There the
pieces of free space outside the ball take a constant change each, as outside the plant's
box (:mod:`planners._box_exits`), and no iteration is left. They cost a labelling of the
grid, so they are tried only where the change stops dying out *and* the ball's exits lie
apart, which a short search outward tells (:func:`exits_apart`): in the open the faces
meet within a step or two and no labelling is made.

:func:`grid_ball` and :func:`exits_apart` are compiled breadth-first searches; their slow
twins in the tests are scipy's unweighted shortest paths on the free cells' graph.
"""

import time
from collections import namedtuple

import numpy as np

from ._aggregation import find_root
from ._box_exits import BoxExits, add_guess, grown_enough, next_region_late
from ._buffers import SCRATCH
from ._jit import njit
from ._refresh import neighbour_index
from ._spd_factor import factor_spd

__all__ = ["BallGuess", "ball_correction", "grid_ball"]

#: :func:`ball_correction`'s result: cells solved (0: none), the ball's radius, the largest
#: change on its last layer over the largest change (``inf`` where none solved), the cells
#: outside the ball whose constant changed (0: none), and the measures of the ball half as
#: wide that decided it (its ``edge_ratio`` and pieces' residual; None where the ball
#: started at its radius with none given)
BallGuess = namedtuple("BallGuess",
                       "cells radius edge_ratio shifted previous previous_residual")


@njit
def _strides(shape):
    stride = np.ones(len(shape), dtype=np.int64)
    for a in range(len(shape) - 2, -1, -1):
        stride[a] = stride[a + 1] * shape[a + 1]
    return stride


@njit(inline="always")
def _neighbours(cell, shape, stride, periodic, out):
    """``out[2 a]``, ``out[2 a + 1]``: the flat index of ``cell``'s neighbour -1 and +1
    along axis ``a``, or -1 if none, with one division per axis for all of them. (Before,
    each neighbour was found apart, two divisions each, in a loop over a tuple of steps;
    the 512^2 serpentine's ball of 2 019 cells: the exits' search 0.65 -> 0.09 ms, the
    ball's 0.33 -> 0.06 ms.)"""
    rest = cell
    for a in range(len(shape) - 1, -1, -1):
        n, s = shape[a], stride[a]
        q = rest // n
        c = rest - q * n
        rest = q
        wraps = periodic[a] and n > 1
        out[2 * a] = cell - s if c > 0 else (cell + (n - 1) * s if wraps else -1)
        out[2 * a + 1] = cell + s if c < n - 1 else (cell - (n - 1) * s if wraps else -1)


@njit
def _ball_search(shape, periodic, unknown, seeds, radius, max_cells, seen):
    """Breadth-first search over the ``unknown`` cells of a grid from ``seeds``, to graph
    distance ``radius``. Returns (cells in order of distance, how many, where the last
    layer starts, whether that layer has an unknown neighbour outside the ball); ``count``
    is ``max_cells + 1`` if the ball holds more than ``max_cells`` cells. ``seen``: n
    zeros (uint8), left as they were."""
    stride = _strides(shape)
    nbs = np.empty(2 * len(shape), dtype=np.int64)
    queue = np.empty(max_cells, dtype=np.int64)
    count, start, end, full = _ball_layers(shape, stride, periodic, unknown, seeds, radius,
                                           max_cells, seen, queue)
    # the last layer's cells with a free neighbour outside: where the ball is open
    opens = False
    if not full:
        for q in range(start, end):
            _neighbours(queue[q], shape, stride, periodic, nbs)
            for nb in nbs:
                if nb >= 0 and unknown[nb] and not seen[nb]:
                    opens = True
    for q in range(count):
        seen[queue[q]] = 0
    if full:
        return queue, max_cells + 1, 0, False
    return queue, count, start, opens


@njit
def _ball_layers(shape, stride, periodic, unknown, seeds, radius, max_cells, seen, queue):
    """The layers of :func:`_ball_search` into ``queue``, marking ``seen``: (cells queued,
    start and end of the last layer, whether the ball has more than ``max_cells``)."""
    nbs = np.empty(2 * len(shape), dtype=np.int64)
    count = 0
    for s in seeds:
        if unknown[s] and not seen[s]:
            if count == max_cells:
                return count, 0, 0, True
            seen[s] = 1
            queue[count] = s
            count += 1
    start, end = 0, count  # the current layer
    for _ in range(radius):
        if start == end:
            break
        for q in range(start, end):
            _neighbours(queue[q], shape, stride, periodic, nbs)
            for nb in nbs:
                if nb >= 0 and unknown[nb] and not seen[nb]:
                    if count == max_cells:
                        return count, 0, 0, True
                    seen[nb] = 1
                    queue[count] = nb
                    count += 1
        start, end = end, count
    return count, start, end, False


@njit
def _exits_apart(shape, periodic, unknown, cells, depth, inside, group):
    """Whether the free cells just outside the ball ``cells`` fall into two or more groups
    that no path of at most ``depth`` steps outside the ball joins: a search outward from
    all of them at once, joining groups where they meet (union-find). ``inside`` (uint8)
    and ``group`` (int32): n zeros, left as they were."""
    stride = _strides(shape)
    for c in cells:
        inside[c] = 1
    cap = 8 * cells.size + 64
    queue = np.empty(cap, dtype=np.int64)
    apart, count = _exits_search(shape, stride, periodic, unknown, cells, depth, inside,
                                 group, queue)
    for q in range(count):
        group[queue[q]] = 0
    for c in cells:
        inside[c] = 0
    return apart


@njit
def _exits_search(shape, stride, periodic, unknown, cells, depth, inside, group, queue):
    """The search of :func:`_exits_apart` (``group``: 1 + the face group a reached outside
    cell joined, the cells in ``queue``): (whether apart, cells queued)."""
    cap = queue.size
    parent = np.arange(cap)
    nbs = np.empty(2 * len(shape), dtype=np.int64)
    count, groups = 0, 0
    for c in cells:  # every outside neighbour of the ball starts a group of its own
        _neighbours(c, shape, stride, periodic, nbs)
        for nb in nbs:
            if nb >= 0 and unknown[nb] and not inside[nb] and group[nb] == 0:
                if count == cap:
                    return True, count
                group[nb] = count + 1
                queue[count] = nb
                count += 1
                groups += 1
    start, end = 0, count
    for _ in range(depth + 1):  # the first pass joins neighbouring face cells
        if groups <= 1 or start == end:
            break
        for q in range(start, end):
            cell = queue[q]
            _neighbours(cell, shape, stride, periodic, nbs)
            for nb in nbs:
                if nb < 0 or not unknown[nb] or inside[nb]:
                    continue
                if group[nb] == 0:
                    if count == cap:
                        return groups > 1, count
                    group[nb] = group[cell]
                    queue[count] = nb
                    count += 1
                else:
                    g = find_root(parent, group[cell] - 1)
                    h = find_root(parent, group[nb] - 1)
                    if g != h:
                        parent[max(g, h)] = min(g, h)
                        groups -= 1
        start, end = end, count
    return groups > 1, count


def exits_apart(graph, unknown, cells, depth):
    """:func:`_exits_apart` on ``graph`` (a grid), with zeroed scratch arrays."""
    with SCRATCH.borrow(graph.n_nodes, np.uint8) as inside, \
            SCRATCH.borrow(graph.n_nodes, np.int32) as group:
        return bool(_exits_apart(np.asarray(graph.shape, dtype=np.int64),
                                 np.asarray(graph.periodic, dtype=np.bool_), unknown,
                                 np.asarray(cells, dtype=np.int64), int(depth), inside, group))


def grid_ball(graph, unknown, seeds, radius, max_cells):
    """The cells of ``graph`` (a grid) within graph distance ``radius`` of ``seeds``, through
    ``unknown`` cells only: (cells sorted, the last layer's cells sorted, whether that layer
    touches unknown cells outside), or None if there are more than ``max_cells``."""
    with SCRATCH.borrow(graph.n_nodes, np.uint8) as seen:
        queue, count, last, opens = _ball_search(
            np.asarray(graph.shape, dtype=np.int64), np.asarray(graph.periodic, dtype=np.bool_),
            unknown, np.asarray(seeds, dtype=np.int64), int(radius), int(max_cells), seen)
    if count > max_cells:
        return None
    return np.sort(queue[:count]), np.sort(queue[last:count]), bool(opens)


def _ball_system(graph, diagonal, cells):
    """The operator's rows and columns at the sorted ``cells``, couplings to cells outside
    dropped (their conductance stays in the diagonal: zero values outside), as CSC with
    sorted indices (symmetric: its arrays are its CSR arrays too). Compiled
    (:func:`_ball_rows`): scipy's assembly from coordinates took ~0.25 ms for a corridor's
    ball of 2 000 cells; :func:`_ball_system_reference` is the NumPy twin."""
    import scipy.sparse as sp

    m = cells.size
    shape = np.asarray(graph.shape, dtype=np.int64)
    indptr = np.empty(m + 1, dtype=np.int64)
    indices = np.empty(m * (2 * shape.size + 1), dtype=np.int64)
    data = np.empty(indices.size)
    with SCRATCH.borrow(graph.n_nodes, np.int32) as where:
        nnz = _ball_rows(np.asarray(cells, dtype=np.int64), shape, _strides(shape),
                         np.asarray(graph.periodic, dtype=np.bool_),
                         np.asarray(graph.axis_conductance, dtype=float), diagonal, where,
                         indptr, indices, data)
    matrix = sp.csc_matrix((data[:nnz], indices[:nnz], indptr), shape=(m, m))
    matrix.has_sorted_indices = True
    return matrix


@njit
def _ball_rows(cells, shape, stride, periodic, g, diagonal, where, indptr, indices, data):
    """The rows of :func:`_ball_system`: per cell its diagonal and -g to each neighbour in
    the ball, columns in order (a periodic axis has 3 cells at least, so the two
    neighbours along an axis differ); returns the entries written. ``where``: n zeros
    (int32), left as they were (1 + each cell's row while it runs: no bisection, which
    took ~30 ns a look-up)."""
    dim = shape.size
    nbs = np.empty(2 * dim, dtype=np.int64)
    cols = np.empty(2 * dim + 1, dtype=np.int64)
    vals = np.empty(2 * dim + 1)
    m = cells.size
    for i in range(m):
        where[cells[i]] = i + 1
    nnz = 0
    for i in range(m):
        cols[0], vals[0] = i, diagonal[cells[i]]
        k = 1
        _neighbours(cells[i], shape, stride, periodic, nbs)
        for side in range(2 * dim):
            nb = nbs[side]
            if nb >= 0 and where[nb] > 0:
                cols[k], vals[k] = where[nb] - 1, -g[side // 2]
                k += 1
        for p in range(1, k):  # insertion sort of the few columns
            c, v = cols[p], vals[p]
            q = p - 1
            while q >= 0 and cols[q] > c:
                cols[q + 1], vals[q + 1] = cols[q], vals[q]
                q -= 1
            cols[q + 1], vals[q + 1] = c, v
        indptr[i] = nnz
        indices[nnz:nnz + k] = cols[:k]
        data[nnz:nnz + k] = vals[:k]
        nnz += k
    indptr[m] = nnz
    for i in range(m):
        where[cells[i]] = 0
    return nnz


def _ball_system_reference(graph, diagonal, cells):
    """:func:`_ball_system` assembled from coordinates by scipy (the slow, obvious twin)."""
    import scipy.sparse as sp

    shape = tuple(graph.shape)
    m = cells.size
    coords = np.array(np.unravel_index(cells, shape))
    rows, cols, vals = [np.arange(m)], [np.arange(m)], [diagonal[cells]]
    for axis, g in enumerate(graph.axis_conductance):
        nb, exists = neighbour_index(coords, axis, 1, shape, graph.periodic)  # each edge once
        at = np.minimum(np.searchsorted(cells, nb), m - 1)
        inside = exists & (cells[at] == nb) & (nb != cells)  # a 1-cell periodic axis: no edge
        u, v = np.flatnonzero(inside), at[inside]
        rows += [u, v]
        cols += [v, u]
        vals += [np.full(u.size, -g)] * 2
    return sp.csc_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(m, m))


def ball_correction(graph, operator, x0, changed, delta_rhs, radius, max_cells, contained,
                    pieces=True, outside=None, previous=None, previous_residual=None,
                    deadline=None):
    """Add to ``x0`` (in place) the answer to ``delta_rhs`` at the node indices ``changed``
    (solved cells), solved exactly in the ball of free space around them with zero outside.

    The ball starts ``radius`` cells wide and doubles while the change on its last layer,
    relative to its peak, falls by more than ten times per doubling and is above
    ``contained`` (the rule of :func:`planners._local_correction.local_correction`), up to
    ``max_cells`` cells.

    Where the change stops dying out and the ball's exits lie apart (no short path outside
    joins them: a corridor's two ends), the pieces of free space outside take a constant
    change each (:class:`planners._box_exits.BoxExits`, if ``pieces``): an obstacle that
    narrows or widens a corridor shifts the map behind it. The ball then grows by the
    residual the guess leaves on its faces, relative to ``delta_rhs``, as the plant's box
    does: contained at ``contained``, doubling while it falls more than ten times.
    ``outside``: an :class:`~planners._box_exits.OutsidePieces` that keeps the pieces'
    labelling from one move to the next. ``previous``, ``previous_residual``: the measures
    of the ball half as wide as ``radius``, if known (from the last move), which the rule
    compares the first ball with. ``deadline``: a ``time.perf_counter()``; the ball does not
    grow into one that would end past it (:func:`~planners._box_exits.next_region_late`).

    Returns a :data:`BallGuess`.
    """
    unknown = operator.unknown
    changed = np.asarray(changed, dtype=np.int64)
    if not unknown[changed].all():
        raise ValueError("changed: every cell must be a solved cell (free, in the plant's "
                         "and goal's component)")
    scale = float(np.linalg.norm(delta_rhs))
    best, best_residual = None, np.inf  # (cells, delta, radius, ratio, exits, constants,
    # and the measures of the ball half as wide)
    shifting = False  # the change stopped dying out and the exits lie apart
    while True:
        began = time.perf_counter()
        ball = grid_ball(graph, unknown, changed, radius, max_cells)
        if ball is None:
            break
        cells, last, opens = ball
        matrix = _ball_system(graph, operator.diagonal, cells)
        leak = np.asarray(matrix.sum(axis=1)).ravel()  # to outside cells and clamps
        if not np.any(leak > 1e-12 * matrix.diagonal().max()):
            break  # the whole of a pure-Neumann component: singular
        factor = factor_spd(matrix)  # a corridor's ball: a narrow band
        rhs = np.zeros(cells.size)
        rhs[np.searchsorted(cells, changed)] = delta_rhs
        delta = factor.solve(rhs)
        peak = np.abs(delta).max()
        edge = np.abs(delta[np.searchsorted(cells, last)]).max() if opens else 0.0
        ratio = edge / peak if peak > 0 else 0.0
        stalled = previous is not None and ratio > 0.1 * previous
        if pieces and not shifting and ratio > contained and stalled:
            shifting = exits_apart(graph, unknown, cells, radius)
        residual, exits, constants = None, None, None
        if shifting:
            exits = BoxExits(graph, unknown, cells, factor, outside)
            guess = exits.guess(delta)
            delta, constants, residual = guess.delta, guess.constants, guess.residual / scale
        if residual is None or residual < best_residual:
            best = (cells, delta, radius, ratio, exits, constants, previous, previous_residual)
            best_residual = np.inf if residual is None else residual
        if grown_enough(ratio, previous, residual, previous_residual, contained):
            break
        if next_region_late(deadline, time.perf_counter() - began, graph.dim):
            break
        previous, previous_residual, radius = ratio, residual, 2 * radius
    if best is None:
        return BallGuess(0, radius, np.inf, 0, None, None)
    cells, delta, radius, ratio, exits, constants, previous, previous_residual = best
    shifted = add_guess(x0, cells, delta, exits, constants)
    return BallGuess(int(cells.size), radius, ratio, shifted, previous, previous_residual)
