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

Unlike the plant's box, a ball is not kept (the operator changes with every obstacle move,
so its factor would be stale) and the pieces of free space outside it get no constants (an
obstacle moving along a corridor changes no resistance, so nothing upstream shifts; one
that narrows the corridor shifts the map behind it, and CG takes that).

:func:`grid_ball` is the compiled breadth-first search; its slow twin in the tests is
scipy's unweighted shortest paths on the free cells' graph.
"""

from collections import namedtuple

import numpy as np

from ._jit import njit
from ._refresh import neighbour_index

__all__ = ["BallGuess", "ball_correction", "grid_ball"]

#: :func:`ball_correction`'s result: cells solved (0: none), the ball's radius, the largest
#: change on its last layer over the largest change (``inf`` where none solved), and that
#: ratio for the ball half as wide (None if not solved; the next move's ``previous``)
BallGuess = namedtuple("BallGuess", "cells radius edge_ratio previous")


@njit
def _ball_search(shape, periodic, unknown, seeds, radius, max_cells):
    """Breadth-first search over the ``unknown`` cells of a grid from ``seeds``, to graph
    distance ``radius``. Returns (cells in order of distance, how many, where the last
    layer starts, whether that layer has an unknown neighbour outside the ball); ``count``
    is ``max_cells + 1`` if the ball holds more than ``max_cells`` cells."""
    ndim = len(shape)
    n = 1
    for a in range(ndim):
        n *= shape[a]
    stride = np.ones(ndim, dtype=np.int64)
    for a in range(ndim - 2, -1, -1):
        stride[a] = stride[a + 1] * shape[a + 1]
    seen = np.zeros(n, dtype=np.uint8)
    queue = np.empty(max_cells, dtype=np.int64)
    count = 0
    for s in seeds:
        if unknown[s] and not seen[s]:
            if count == max_cells:
                return queue, max_cells + 1, 0, False
            seen[s] = 1
            queue[count] = s
            count += 1
    start, end = 0, count  # the current layer
    for _ in range(radius):
        if start == end:
            break
        for q in range(start, end):
            cell = queue[q]
            for a in range(ndim):
                c = (cell // stride[a]) % shape[a]
                for step in (-1, 1):
                    if 0 <= c + step < shape[a]:
                        nb = cell + step * stride[a]
                    elif periodic[a] and shape[a] > 1:
                        nb = cell - step * (shape[a] - 1) * stride[a]
                    else:
                        continue
                    if unknown[nb] and not seen[nb]:
                        if count == max_cells:
                            return queue, max_cells + 1, 0, False
                        seen[nb] = 1
                        queue[count] = nb
                        count += 1
        start, end = end, count
    # the last layer's cells with a free neighbour outside: where the ball is open
    opens = False
    for q in range(start, end):
        cell = queue[q]
        for a in range(ndim):
            c = (cell // stride[a]) % shape[a]
            for step in (-1, 1):
                if 0 <= c + step < shape[a]:
                    nb = cell + step * stride[a]
                elif periodic[a] and shape[a] > 1:
                    nb = cell - step * (shape[a] - 1) * stride[a]
                else:
                    continue
                if unknown[nb] and not seen[nb]:
                    opens = True
    return queue, count, start, opens


def grid_ball(graph, unknown, seeds, radius, max_cells):
    """The cells of ``graph`` (a grid) within graph distance ``radius`` of ``seeds``, through
    ``unknown`` cells only: (cells sorted, the last layer's cells sorted, whether that layer
    touches unknown cells outside), or None if there are more than ``max_cells``."""
    queue, count, last, opens = _ball_search(
        np.asarray(graph.shape, dtype=np.int64), np.asarray(graph.periodic, dtype=np.bool_),
        unknown, np.asarray(seeds, dtype=np.int64), int(radius), int(max_cells))
    if count > max_cells:
        return None
    return np.sort(queue[:count]), np.sort(queue[last:count]), bool(opens)


def _ball_system(graph, diagonal, cells):
    """The operator's rows and columns at the sorted ``cells``, couplings to cells outside
    dropped (their conductance stays in the diagonal: zero values outside), as CSC."""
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
                    previous=None):
    """Add to ``x0`` (in place) the answer to ``delta_rhs`` at the node indices ``changed``
    (solved cells), solved exactly in the ball of free space around them with zero outside.

    The ball starts ``radius`` cells wide and doubles while the change on its last layer,
    relative to its peak, falls by more than ten times per doubling and is above
    ``contained`` (the rule of :func:`planners._local_correction.local_correction`), up to
    ``max_cells`` cells. ``previous``: that ratio for the ball half as wide, if known (a
    re-planner passes the last move's, and starts from its radius: the geometry around a
    moving obstacle changes slowly). Returns a :data:`BallGuess`.
    """
    from scipy.sparse.linalg import splu

    unknown = operator.unknown
    changed = np.asarray(changed, dtype=np.int64)
    if not unknown[changed].all():
        raise ValueError("changed: every cell must be a solved cell (free, in the plant's "
                         "and goal's component)")
    best = None  # (cells, delta, radius, ratio, previous)
    while True:
        ball = grid_ball(graph, unknown, changed, radius, max_cells)
        if ball is None:
            break
        cells, last, opens = ball
        matrix = _ball_system(graph, operator.diagonal, cells)
        leak = np.asarray(matrix.sum(axis=1)).ravel()  # to outside cells and clamps
        if not np.any(leak > 1e-12 * matrix.diagonal().max()):
            break  # the whole of a pure-Neumann component: singular
        factor = splu(matrix, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                      options={"SymmetricMode": True})
        rhs = np.zeros(cells.size)
        rhs[np.searchsorted(cells, changed)] = delta_rhs
        delta = factor.solve(rhs)
        peak = np.abs(delta).max()
        edge = np.abs(delta[np.searchsorted(cells, last)]).max() if opens else 0.0
        ratio = edge / peak if peak > 0 else 0.0
        best = (cells, delta, radius, ratio, previous)
        if ratio <= contained or (previous is not None and ratio > 0.1 * previous):
            break
        previous, radius = ratio, 2 * radius
    if best is None:
        return BallGuess(0, radius, np.inf, None)
    cells, delta, radius, ratio, previous = best
    x0[cells] += delta
    return BallGuess(int(cells.size), radius, ratio, previous)
