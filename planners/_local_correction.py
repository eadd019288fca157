"""A local first guess for a re-plan after the plant or the goal moved (Neumann grids).

A move changes only the right-hand side, at a few cells: the map's change ``delta`` solves
``A delta = b_new - b_old``. How far ``delta`` reaches depends on the geometry. In open space
a moved source is a dipole and ``delta`` falls off like 1/r (2-D; 1/r^2 in 3-D), so nothing
local captures it. In an open corner the walls' images cancel the dipole but leave a
quadrupole, still algebraic: measured on empty grids (plant moving off the corner, largest
|delta| on the side of a box of radius R), 512^2: 8.8e-3 at R = 8, 2.3e-3 at 16, 6.0e-4 at
32 (1/r^2); 96^3: 2.1e-3, 2.8e-4, 3.7e-5 (1/r^3), and the same 1/r^3 from the corner of the
benchmark's 128^3 random blocks (2.9e-4 at 16, 3.6e-5 at 32). Only where walls close the
plant in does ``delta`` die out exponentially: in a corridor the transverse modes decay
along it, and in a pocket the change stays inside. Measured on the 1024^2 serpentine
(corridors of 8): |delta| 4e-2 at 4 cells, 2e-4 at 16, 5e-7 at 32, 2e-12 at 64 (a plant in
a corridor moving across it; moving along it, the plant shifts the whole map behind it by
a constant, which :mod:`planners._box_exits` adds to the guess); from the corner (0, 0) of
the 1024^2 random-blocks map, which blocks close into a 5 x 12 pocket that opens into a
corridor two cells wide, 1.5e-3 at 8 cells, 7e-8 at 16, 1e-15 at 32. Without the local
guess the warm solve from the old map still needs 5 CG iterations there, because the
residual it starts from is as large as the right-hand side.

:func:`local_correction` solves ``A delta = b_new - b_old`` exactly in a box of ``radius``
cells around the changed cells, with ``delta = 0`` outside (a sparse LU of a few thousand
cells), and adds it to the warm start. It is only a first guess: the solve that follows
still runs to its tolerance, so where ``delta`` is not local (open space) it costs the
small factorisation and saves nothing.

The factorisation is what costs (a 129^2 box: ~15 ms, its solve ~1 ms), and a plant or goal
move leaves the operator as it is: boxes are centred on a lattice (:func:`box_bounds`) and a
re-planner keeps their factors (:class:`BoxFactors`) until the obstacles change. Measured
(``benchmarks/bench_planners.py``, best of 3, the plant moving back and forth mid-corridor
in the serpentine maze, no CG iteration needed), together with results that share the
unmoved goal's weights: an update took 24 -> 7 ms at 1024^2 and 14 -> 2 ms at 512^2.

After an obstacle move the operator changes and no factor can be kept, and the guess is
solved in a ball of free space instead of a box (:func:`obstacle_correction`,
:mod:`planners._local_ball`): it follows a maze's corridors.
"""

import time
from collections import OrderedDict, namedtuple

import numpy as np

from ._box_exits import BoxExits, OutsidePieces, add_guess, grown_enough, next_region_late
from ._local_ball import ball_correction
from ._spd_factor import factor_spd

__all__ = ["BoxFactors", "LocalGuess", "box_bounds", "local_correction", "local_limits",
           "local_residual", "obstacle_correction", "LOCAL_RADIUS", "LOCAL_MAX_CELLS"]

#: half-width of the first box, in cells, by grid dimension; it doubles while the change
#: it finds dies out quickly towards the box's sides (see :func:`local_correction`)
LOCAL_RADIUS = {1: 32, 2: 16, 3: 4}
#: larger boxes are not solved, by grid dimension (the factorisation would cost more than
#: it saves: a 129^2 box ~15 ms, a 17^3 box ~20 ms, a 33^3 box far more: 3-D fills in) ...
LOCAL_MAX_CELLS = {1: 17_000, 2: 17_000, 3: 6_000}
#: ... nor boxes of more than 1/LOCAL_SHARE of the solved cells: the sparse LU costs ~1 us per
#: box cell in 2-D (more in 3-D, where it fills in), one warm iteration ~25 ns per grid cell,
#: so a box this large must save a few iterations to pay
LOCAL_SHARE = {1: 8, 2: 8, 3: 32}
#: the change counts as contained when it is this small on the box's open sides (relative
#: to its largest value)
CONTAINED = 1e-10
#: whether a box whose change is not contained tries the pieces outside it
#: (:mod:`planners._box_exits`); False: the zero-outside box alone, for comparisons
PIECES = True


def _box_system(graph, unknown, diagonal, lo, hi):
    """(cells, A_box, on_open_side): the unknown cells of the box ``lo:hi`` (flat node
    indices), the operator's rows and columns there with couplings to cells outside the box
    dropped (their conductance stays in the diagonal: zero Dirichlet values outside), and
    which of the cells lie on a side of the box that is not the grid's border."""
    import scipy.sparse as sp

    shape = tuple(graph.shape)
    box = tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))
    # the box's flat node indices (not an n-long arange cut down: 2 ms at 1024^2)
    grid_index = np.ravel_multi_index(tuple(np.ogrid[box]), shape)
    inside = unknown.reshape(shape)[box]
    local = np.full(inside.shape, -1, dtype=np.int64)
    local[inside] = np.arange(int(inside.sum()))
    rows, cols, vals = [], [], []
    open_side = np.zeros(inside.shape, dtype=bool)
    for axis, g in enumerate(graph.axis_conductance):
        a = [slice(None)] * inside.ndim
        b = [slice(None)] * inside.ndim
        a[axis], b[axis] = slice(0, -1), slice(1, None)
        pair = inside[tuple(a)] & inside[tuple(b)]  # both ends in the box (wrap edges dropped)
        u, v = local[tuple(a)][pair], local[tuple(b)][pair]
        rows += [u, v]
        cols += [v, u]
        vals += [np.full(u.size, -g)] * 2
        side = [slice(None)] * inside.ndim
        if lo[axis] > 0:
            side[axis] = 0
            open_side[tuple(side)] = True
        if hi[axis] < shape[axis]:
            side[axis] = -1
            open_side[tuple(side)] = True
    cells = grid_index[inside]
    m = cells.size
    rows.append(np.arange(m))
    cols.append(np.arange(m))
    vals.append(diagonal[cells])
    matrix = sp.csc_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(m, m)
    )
    return cells, matrix, open_side[inside]


class BoxFactors:
    """The factorisations of the last few boxes, for one operator.

    A plant or goal move leaves the operator as it is, so the box around the next move can
    reuse the last one's factor: boxes are centred on a lattice (see :func:`box_bounds`),
    so a plant that moves by a cell at a time keeps its box for several moves, and one that
    moves back and forth keeps it for good. The factor is the costly part of a box solve
    (the sparse LU of a 129^2 box ~15 ms, its solve ~1 ms). :meth:`for_operator` forgets
    every factor when the operator changes (an obstacle move).

    Four are kept by default: a plant that hovers about a lattice line alternates between
    two boxes, and a moving goal has boxes of its own. A factor takes up to ~9 MB (SuperLU's
    L and U of the largest boxes solved: 692 050 entries for 129^2, 776 942 for 17^3); the
    pieces outside a box (made only where its change is not contained) add 8 bytes per cell
    of the pieces that get a constant and a box solve per piece.
    """

    def __init__(self, capacity=4):
        if not isinstance(capacity, int | np.integer) or capacity < 1:
            raise ValueError(f"capacity must be a positive int, got {capacity!r}")
        self.capacity = int(capacity)
        self._key = None
        self._boxes = OrderedDict()
        self.outside = OutsidePieces()  # the last box's outside, labelled (its pieces)
        self.hits = 0
        self.misses = 0

    def for_operator(self, key):
        """This cache, emptied first if ``key`` (what identifies the operator) changed."""
        if key != self._key:
            self._boxes.clear()
            self._key = key
        return self

    def get(self, box, build):
        """The factor of ``box`` (a hashable of its bounds), made by ``build()`` if not kept;
        the least recently used one is dropped beyond :attr:`capacity`."""
        if box in self._boxes:
            self._boxes.move_to_end(box)
            self.hits += 1
            value = self._boxes[box]
        else:
            self.misses += 1
            value = self._boxes[box] = build()
            if len(self._boxes) > self.capacity:
                self._boxes.popitem(last=False)
        return value


class _Box:
    """A box's solved cells, its factor, which cells lie on its open sides, and (made on
    first use, see :mod:`planners._box_exits`) the pieces of free space outside it."""

    def __init__(self, cells, factor, open_side):
        self.cells = cells
        self.factor = factor
        self.open_side = open_side
        self.uses = 0  # box solves with it (counted by _solve_box)
        self._exits = None

    @property
    def has_exits(self):
        return self._exits is not None

    def exits(self, graph, operator, outside=None):
        if self._exits is None:
            self._exits = BoxExits(graph, operator.unknown, self.cells, self.factor, outside)
        return self._exits


def _factor_box(graph, operator, lo, hi):
    """The :class:`_Box` of ``lo:hi``, or None where the box holds no solved cell or the
    whole solved region (a singular pure-Neumann problem)."""
    cells, matrix, open_side = _box_system(graph, operator.unknown, operator.diagonal, lo, hi)
    if cells.size == 0:
        return None
    # row sums: the conductance to cells outside the box (and to clamped ones)
    leak = np.asarray(matrix.sum(axis=1)).ravel()
    if not np.any(leak > 1e-12 * matrix.diagonal().max()):
        return None
    # symmetric positive definite: a band where it is narrow (a box on a corridor), else
    # SuperLU with symmetric mode, no pivoting, minimum degree on A + A^T (1.5x faster than
    # the default COLAMD with pivoting on 65^2 and 129^2 boxes)
    factor = factor_spd(matrix)
    return _Box(cells, factor, open_side)


def _solve_box(graph, operator, changed, delta_rhs, lo, hi, factors=None):
    """(cells, delta over them, largest |delta| on the open sides / largest |delta|, the
    :class:`_Box`), or None where the box holds the whole solved region (a singular
    pure-Neumann problem). ``factors``: a :class:`BoxFactors` for this operator, to reuse
    the box's factor."""
    if factors is None:
        box = _factor_box(graph, operator, lo, hi)
    else:
        box = factors.get((tuple(lo.tolist()), tuple(hi.tolist())),
                          lambda: _factor_box(graph, operator, lo, hi))
    if box is None:
        return None
    box.uses += 1
    cells = box.cells
    rhs = np.zeros(cells.size)
    position = np.searchsorted(cells, changed)
    found = (position < cells.size) & (cells[np.minimum(position, cells.size - 1)] == changed)
    rhs[position[found]] = delta_rhs[found]
    delta = box.factor.solve(rhs)
    peak = np.abs(delta).max()
    edge = np.abs(delta[box.open_side]).max() if box.open_side.any() else 0.0
    return cells, delta, (edge / peak if peak > 0 else 0.0), box


def box_bounds(coords, radius, shape):
    """(lo, hi) of the box around the cells ``coords`` (axis by cell) that reaches
    ``radius`` cells beyond them, less at most ``radius // 8``, clipped to the grid.

    Its centre is the cells' middle rounded to a multiple of ``radius // 4``: boxes are
    then the same for every move whose cells round to the same centre, which is what lets
    a move reuse the last one's factor (:class:`BoxFactors`), at the price of a margin
    ``radius // 8`` thinner on one side at worst. The box's size does not depend on where
    it lies (before clipping).
    """
    low, high = coords.min(axis=1), coords.max(axis=1)
    half = radius + (high - low + 1) // 2
    step = max(radius // 4, 1)
    centre = (low + high) // 2
    centre = ((centre + step // 2) // step) * step
    return np.maximum(centre - half, 0), np.minimum(centre + half + 1, shape)


#: what :func:`local_correction` did: the box's solved cells (0: none), its radius, the
#: measures of the box half as wide (for the next move's start), and the cells outside the
#: box whose constant changed (0: none)
LocalGuess = namedtuple("LocalGuess", "cells radius previous previous_residual shifted")


def local_limits(graph, operator, radius=None, max_cells=None):
    """(first radius, most cells) of a local solve, the defaults by the grid's dimension
    where None (:data:`LOCAL_RADIUS`, :data:`LOCAL_MAX_CELLS`, :data:`LOCAL_SHARE`)."""
    radius = LOCAL_RADIUS.get(graph.dim, 4) if radius is None else int(radius)
    if max_cells is None:
        n_solved = int(np.count_nonzero(operator.unknown))
        cap = LOCAL_MAX_CELLS.get(graph.dim, 6_000)
        max_cells = min(cap, n_solved // LOCAL_SHARE.get(graph.dim, 32))
    return radius, max_cells


def obstacle_correction(graph, operator, x0, changed, delta_rhs, last=None, outside=None,
                        deadline=None):
    """:func:`planners._local_ball.ball_correction` with this module's limits and
    :data:`CONTAINED`: the first guess after an obstacle move (a ball of free space
    follows a maze's corridors, where a box would cover the parallel ones too).

    ``last``: the last obstacle move's :data:`~planners._local_ball.BallGuess` (the
    geometry around a moving obstacle changes slowly). Where that ball was decided against
    the one half as wide, this one starts at its radius with those measures: one ball and
    factorisation instead of two (1024^2 serpentine, across or along a corridor). Else it
    starts from half of its radius, which lets it shrink again. ``outside``: an
    :class:`~planners._box_exits.OutsidePieces` kept from move to move. ``deadline``: a
    ``time.perf_counter()`` that the ball's growth must not pass."""
    radius, max_cells = local_limits(graph, operator)
    previous = previous_residual = None
    if last is not None and last.cells:
        if last.previous is not None:
            radius = max(radius, int(last.radius))
            previous, previous_residual = last.previous, last.previous_residual
        else:
            radius = max(radius, int(last.radius) // 2)
    return ball_correction(graph, operator, x0, changed, delta_rhs, radius, max_cells,
                           CONTAINED, outside=outside, previous=previous,
                           previous_residual=previous_residual, deadline=deadline)


def local_correction(graph, operator, x0, changed, delta_rhs, radius=None, max_cells=None,
                     previous=None, factors=None, previous_residual=None, deadline=None):
    """Add to ``x0`` (in place) the answer to the right-hand-side change ``delta_rhs`` at
    node indices ``changed``, solved exactly in a box around them with zero outside.

    The box starts ``radius`` cells wide around the changed cells (default
    :data:`LOCAL_RADIUS`; a re-planner passes the radius its last move ended with, since
    the geometry around a moving plant changes slowly) and doubles while the change on its
    open sides falls by more than ten times per doubling (exponential decay: a corridor, a
    pocket) and is still above :data:`CONTAINED`; it stops where it falls slower (algebraic
    decay: open space or an open corner, where no box captures it) or at ``max_cells`` (default
    :data:`LOCAL_MAX_CELLS`, and at most 1/:data:`LOCAL_SHARE` of the solved cells).
    ``previous``: that ratio for the box half as wide, if known (from the last move).

    ``factors``: a :class:`BoxFactors` of this operator (a plant or goal move, whose operator
    stays), which keeps the boxes' factors. Then, where the change is not contained, the
    pieces of free space that the box cuts off outside it may take a constant change each
    (a plant moving along a corridor shifts the map behind it; :mod:`planners._box_exits`),
    and what decides the box is the residual the guess leaves on the box's faces, relative
    to ``delta_rhs``: contained at :data:`CONTAINED`, doubling while it falls more than ten
    times (``previous_residual``: that of the box half as wide, from the last move); the box
    with the smallest residual is used. ``deadline``: a ``time.perf_counter()`` (an on-line
    update's time budget); the box does not grow into one that would end past it.

    Returns a :data:`LocalGuess`.
    """
    shape = np.array(graph.shape)
    radius, max_cells = local_limits(graph, operator, radius, max_cells)
    coords = np.array(np.unravel_index(changed, tuple(shape)))
    scale = float(np.linalg.norm(delta_rhs))
    best = None  # (cells, delta, constants, exits, radius, previous, previous_residual)
    best_residual = np.inf
    while True:
        lo, hi = box_bounds(coords, radius, shape)
        if np.prod(hi - lo) > max_cells:
            break
        began = time.perf_counter()
        solved = _solve_box(graph, operator, changed, delta_rhs, lo, hi, factors)
        if solved is None:
            break
        cells, delta, ratio, box = solved
        residual, constants, exits = None, None, None
        # not contained: the pieces outside the box, where they are made already, where
        # the box is kept for several moves of a walking plant (its lattice step is 2 or
        # more), or else once a second move uses it (a 3-D box of radius 4 changes at every
        # step: a pass over the grid each time would not pay in open space)
        if ratio > CONTAINED and factors is not None and PIECES and (
                box.has_exits or radius // 4 >= 2 or box.uses >= 2):
            exits = box.exits(graph, operator, factors.outside)
            pieces = exits.guess(delta)
            delta, constants, residual = pieces.delta, pieces.constants, pieces.residual / scale
        candidate = (cells, delta, constants, exits, radius, previous, previous_residual)
        if residual is None or residual < best_residual:
            best, best_residual = candidate, (np.inf if residual is None else residual)
        if np.all(lo == 0) and np.all(hi == shape):  # the whole grid
            break
        if grown_enough(ratio, previous, residual, previous_residual, CONTAINED):
            break
        if next_region_late(deadline, time.perf_counter() - began, graph.dim):
            break
        previous, previous_residual, radius = ratio, residual, 2 * radius
    if best is None:
        return LocalGuess(0, radius, None, None, 0)
    cells, delta, constants, exits, used, before, before_residual = best
    shifted = add_guess(x0, cells, delta, exits, constants)
    return LocalGuess(int(cells.size), used, before, before_residual, shifted)


def local_residual(graph, operator, x, rhs, cells):
    """``(rhs - A x)`` at the node indices ``cells`` of a grid (0 where a cell is not solved
    for), from the cells and their neighbours only."""
    from ._refresh import neighbour_index

    cells = np.asarray(cells, dtype=np.int64)
    shape = tuple(graph.shape)
    unknown = operator.unknown
    coords = np.array(np.unravel_index(cells, shape))
    out = rhs[cells] - operator.diagonal[cells] * x[cells]
    for axis, g in enumerate(graph.axis_conductance):
        for step in (-1, 1):
            nb, exists = neighbour_index(coords, axis, step, shape, graph.periodic)
            edge = exists & unknown[nb] & (nb != cells)  # a 1-cell periodic axis: no edge
            out += np.where(edge, g * x[nb], 0.0)
    return np.where(unknown[cells], out, 0.0)
