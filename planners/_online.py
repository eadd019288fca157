"""On-line re-planning: keep the activity map up to date while plant, goal and obstacles move.

The paper: "for continuous motion the changes of the equilibrium activity-map are differential
and thus the relaxation time of the spreading activation model is a differential quantity".
:class:`OnlinePlanner` keeps the last map and the solver's set-up work (multigrid hierarchy or
factorisation, which depend on the obstacles only), warm-starts every update from the last map
and can stop after a fixed number of cycles or seconds (so many cycles per control tick); an
unfinished update is simply continued by the next one.
"""

import time

import numpy as np

from ._blas import blas_on_one_thread
from ._box_exits import OutsidePieces
from ._buffers import POOL
from ._graph import check_blocked, check_real
from ._grid import GridGraph
from ._incremental import patch_components
from ._jit import njit
from ._local_correction import BoxFactors, local_residual, obstacle_correction
from ._local_correction import local_correction as solve_local_change
from ._refresh import changed_unknowns, dilate, neighbour_index
from ._solve import (
    BOUNDARIES,
    FreeSpace,
    Problem,
    check_graph,
    resolve_method,
    run_solver,
    unreachable_result,
)
from ._sources import FREE_SOURCE, free_source_info, node_weights, resolve_free

__all__ = ["OnlinePlanner", "warm_start"]

#: an obstacle move that changes more cells than this gets no local first guess (its box
#: would be larger than the local solve's cap anyway)
OBSTACLE_LOCAL_MAX_CHANGED = 4096

#: every this many obstacle moves, the ball starts from half the last one's radius even
#: where that one's radius was needed (see :func:`~planners._local_correction.
#: obstacle_correction`), so that it can shrink where the geometry became simpler
OBSTACLE_REPROBE = 8

#: under a time budget a local first guess is skipped when its last cost does not fit in what
#: is left of the budget; each skip lowers that cost by this factor, so that the guess is
#: tried again now and then (it costs less where the geometry became simpler)
LOCAL_COST_DECAY = 0.8

#: largest general graph for which ``method="auto"`` re-plans with a reused factorisation
ONLINE_DIRECT_MAX_NODES = 300_000


def warm_start(graph, previous, previous_reached, unknown):
    """Initial guess for a new problem from the previous map, shape (n_nodes,).

    Nodes solved for before keep their activity; nodes that join the solved region (a freed
    obstacle cell, a newly connected pocket) start at the conductance-weighted mean of their
    solved neighbours, filled in layers from the old region inwards (0 where a pocket has
    no such neighbour at all), not at the fill value they held. The layers matter where an
    obstacle moves by more than a cell: with one layer, half the cells the drifting sphere of
    the arm's configuration space frees (64^3) had no solved neighbour and started at 0,
    which put the start's residual at 14 times the right-hand side's.
    """
    # one pass into a reused buffer, not np.where and two masks (a random 1M mask: 3.1 ->
    # 0.7 ms; in a maze's obstacle move at 1024^2 the same within the noise of an update)
    x0 = POOL.empty(previous.size)
    n_new = _keep_known(previous, previous_reached, unknown, x0)
    if n_new == 0:  # same solved region, or one that only lost cells
        return x0
    known = previous_reached & unknown
    new = unknown & ~known
    if isinstance(graph, GridGraph):
        # on a grid from the new cells' neighbours only (two n-long products cost ~25 ms at
        # 1024^2, for the few cells an obstacle move frees)
        cells = np.flatnonzero(new)
        while cells.size:
            value, weight = _neighbour_mean(graph, x0, known, cells)
            filled = weight > 0
            if not filled.any():
                break
            x0[cells[filled]] = value[filled]
            known[cells[filled]] = True
            cells = cells[~filled]
    else:
        while new.any():
            weight = graph.adjacency_matvec(known.astype(float))
            total = graph.adjacency_matvec(x0)
            filled = new & (weight > 0)
            if not filled.any():
                break
            x0[filled] = total[filled] / weight[filled]
            known |= filled
            new &= ~filled
    return x0


@njit
def _keep_known(previous, reached, unknown, out):
    """``out = np.where(reached & unknown, previous, 0.0)``; returns how many ``unknown``
    nodes were not ``reached`` (the new ones)."""
    n_new = 0
    for i in range(out.size):
        keep = reached[i] and unknown[i]
        out[i] = previous[i] if keep else 0.0
        n_new += unknown[i] and not reached[i]
    return n_new


def _neighbour_mean(graph, x, known, cells):
    """(mean, weight): the conductance-weighted mean of ``x`` over the ``known`` grid
    neighbours of each of ``cells`` (0 where there is none) and the weight (conductance) it
    was taken over: ``adjacency_matvec`` at those cells only."""
    shape = tuple(graph.shape)
    coords = np.array(np.unravel_index(cells, shape))
    total = np.zeros(cells.size)
    weight = np.zeros(cells.size)
    for axis, g in enumerate(graph.axis_conductance):
        for step in (1, -1):
            nb, exists = neighbour_index(coords, axis, step, shape, graph.periodic)
            use = exists & known[nb] & (nb != cells)
            total += np.where(use, g * x[nb], 0.0)
            weight += np.where(use, g, 0.0)
    return np.divide(total, weight, out=np.zeros_like(total), where=weight > 0), weight


def _frozen(weights):
    """``weights`` (or their nodes) made read-only: results of several updates may share the
    array, and a problem keeps what it computed from them with the free space."""
    weights.setflags(write=False)
    return weights


def _exact_zeros(spec):
    """Whether weights made from ``spec`` are exactly +0.0 off their support: node indices
    or masks (a caller's float vector may hold -0.0)."""
    return np.asarray(spec).dtype.kind in "biu"


def _support(spec, weights):
    """Sorted nodes of positive weight, ``np.flatnonzero(weights)``, without the n-long scan
    when ``spec`` is given as node indices (each named node then has weight 1/k > 0)."""
    arr = np.asarray(spec)
    if arr.dtype.kind in "iu":
        return np.unique(arr.reshape(-1).astype(np.int64))
    return np.flatnonzero(weights)


class OnlinePlanner:
    """Stateful re-planner over one graph.

    Parameters
    ----------
    graph : Graph or GridGraph
    method : str or ActivitySolver subclass, default "auto"
        ``"auto"``: multigrid on grids; on other graphs the sparse factorisation (reused
        while the obstacles stay, so a plant or goal move costs one pair of triangular
        solves) up to ``ONLINE_DIRECT_MAX_NODES`` nodes, aggregation multigrid above.
    rtol : float, default 1e-8
        Target relative residual of each update.
    boundary : {"neumann", "dirichlet"}, default "neumann"
    local_correction : bool, default True
        On grids with Neumann walls, a plant or goal move first solves the map's change
        exactly in a small box around the moved cells (:mod:`planners._local_correction`):
        in corridors and pockets, where that change dies out within a few dozen cells, the
        warm solve then starts almost converged; in open space, open corners included
        (1/r^2 in 2-D, 1/r^3 in 3-D), it saves little. A plant moving along a corridor
        shifts the whole map behind it by a constant: where the box cuts free space outside
        it into pieces, each piece may take a constant change (:mod:`planners._box_exits`;
        ``result.info["local_shifted"]`` counts the cells shifted). The boxes' factors are
        kept while the obstacles stay (:class:`~planners._local_correction.BoxFactors`). The
        result
        is the same either way (the solve still runs to ``rtol``). After an obstacle move
        on a grid the same is done for the change the move makes: the warm start's residual
        around the cells that joined or left the solved region is solved in the ball of
        free space around them (:mod:`planners._local_ball`), which follows a maze's
        corridors, with the pieces outside it shifted where the move changes a corridor's
        resistance.
    rebuild_setup : bool, default True
        On grids (2-D, 3-D multigrid), an obstacle move that changes a few cells updates the
        multigrid set-up instead of making a new one: the finest level and the block grid
        are patched around the change and the smaller levels below are built again (on a
        maze, whose direct coarse level kept its pattern, that level is taken again without
        the levels below it: :class:`~planners._coarse_direct.KeptChoice`)
        (:meth:`GridMultigridSolver.rebuild`). The set-up, and so every map, is the same bit
        for bit as a new one, for 8-25 ms instead of ~50 ms at 1024^2 and ~21 instead of
        ~90 ms at 128^3 (the benchmark's maps). A new one is made where a 2 x 2 (x 2) block
        around the change is cut into pieces (or lies next to one that is) and where more
        than 1/16 of the cells changed.
    reuse_setup : bool, default False
        On grids (2-D, 3-D multigrid), an obstacle move that changes a few cells keeps the
        multigrid set-up: its finest level is patched to the new obstacles and its coarse
        levels stay (:meth:`GridMultigridSolver.refresh`). A converged map is the same, within
        ``rtol``; it saves even the exact update's rebuilding of the levels below the block
        grid (5-25 ms at 1024^2), at the price of a staler preconditioner. A new one (or an
        exact update) is still made when the
        2 x 2 (x 2) blocks around the change lose or gain cells entirely, split, or open or
        close a face to a neighbour block (the coarse levels would be wrong in which nodes
        touch), when more than ``GridMultigridSolver.refresh_max_cells`` cells changed since
        the last, or after a reused set-up took more than one iteration more than the last
        obstacle move with a new one. Off by default: even then the stale coarse levels
        precondition a little worse (``demos/replanning_animation.py``, 2 cycles per tick:
        worst residual per tick 7.9e-3 with it, 3.7e-3 without; without the block check it
        was 1.1e-1, a gate closing a corridor), and most moves of a box larger than a cell
        change the blocks' topology, so they make a new set-up anyway.

    Attributes
    ----------
    result : ActivityResult or None
        The last update's result. Its ``source`` and ``sink`` are read-only: the results of
        updates between which the plant (goal) did not move share that array.
    setups : int
        How many times the solver was set up anew (plant and goal moves need none with
        Neumann walls; an obstacle move needs one unless the set-up is updated or reused).
    refreshes : int
        How many obstacle moves reused the set-up instead (``reuse_setup``).
    rebuilds : int
        How many obstacle moves updated the set-up exactly instead (``rebuild_setup``).
    """

    def __init__(self, graph, *, method="auto", rtol=1e-8, boundary="neumann",
                 local_correction=True, rebuild_setup=True, reuse_setup=False):
        self.graph = check_graph(graph)
        if isinstance(method, str) and method == "auto" and not isinstance(graph, GridGraph):
            # re-plans reuse the set-up: a factorisation re-solves in milliseconds (measured
            # on a 200k-node Delaunay graph: 77 ms per plant move against 0.57 s for amg)
            method = "direct" if graph.n_nodes <= ONLINE_DIRECT_MAX_NODES else "amg"
        self._solver_cls = resolve_method(method, graph)
        rtol = check_real(rtol, "rtol")
        if not (np.isfinite(rtol) and 0 < rtol < 1):
            raise ValueError(f"rtol must be in (0, 1), got {rtol}")
        if boundary not in BOUNDARIES:
            raise ValueError(f"boundary must be one of {BOUNDARIES}, got {boundary!r}")
        self.rtol = float(rtol)
        self.boundary = boundary
        self.local_correction = bool(local_correction) and isinstance(graph, GridGraph)
        self.rebuild_setup = bool(rebuild_setup)
        self.reuse_setup = bool(reuse_setup)
        self._rhs = None  # the last update's right-hand side, its support and solver key
        # (radius, ratio, residual) the last local first guess ended with
        self._local_hint = (None, None, None)
        self._obstacle_ball = None  # the last obstacle move's ball (a BallGuess)
        self._obstacle_moves = 0  # obstacle moves with a ball so far
        self._local_seconds = {}  # "plant"/"obstacle": the last local guess's cost
        self._outside_pieces = OutsidePieces()  # the pieces outside that ball, kept
        self._box_factors = BoxFactors()  # its boxes' factors, while the operator stays
        self._local_shifted = 0  # cells outside the last box that the guess shifted
        n = graph.n_nodes
        self._source = None
        self._sink = None
        self._source_idx = None  # sorted nodes of positive weight
        self._sink_idx = None
        self._source_free = False  # source "free": resolved against each update's mask
        # the weights are +0.0 off their support (see Problem's own_weights); read-only, as
        # results share them
        self._source_own = self._sink_own = False
        self._blocked = np.zeros(n, dtype=bool)
        # obstacle-dependent parts of the last update's mask, valid while the mask is that
        # one. Its version (a counter, bumped per new mask) stands for the mask in the
        # solver's key, so a plant or goal move never hashes or compares n-long arrays.
        self._space = None
        self._space_valid = False
        self._space_version = 0
        self._versions = 0
        self._solver = None
        self._solver_key = None
        self.result = None
        self.setups = 0
        self.refreshes = 0
        self.rebuilds = 0
        self._stale = False  # the reused set-up cost iterations: make a new one next time
        self._fresh_iterations = None  # iterations of the last obstacle move with a new set-up

    # -- state ----------------------------------------------------------------------------
    def set_source(self, source):
        """Move the plant (same forms as ``solve_activity``'s ``source``). ``"free"`` spreads
        the inflow over every free node of the mask of each update, so obstacle moves need no
        new call; the map then does not depend on the plant."""
        self._source_free = isinstance(source, str) and source == FREE_SOURCE
        if self._source_free:
            self._source = self._source_idx = None  # resolved against each update's mask
            return
        self._source = _frozen(node_weights(resolve_free(source, None, "source"),
                                            self.graph.n_nodes, "source"))
        self._source_idx = _frozen(_support(source, self._source))  # (see Problem's kept part)
        self._source_own = _exact_zeros(source)

    def set_sink(self, sink):
        """Move the goal."""
        self._sink = _frozen(node_weights(resolve_free(sink, None, "sink"), self.graph.n_nodes,
                                          "sink"))
        self._sink_idx = _support(sink, self._sink)
        self._sink_own = _exact_zeros(sink)

    def set_blocked(self, blocked):
        """Replace the obstacle mask (bool of shape (n_nodes,) or the grid's shape).

        The mask is copied: changing the caller's array afterwards changes nothing until it
        is passed here again.
        """
        mask = check_blocked(blocked, self.graph.n_nodes, shape=getattr(self.graph, "shape", None))
        if np.array_equal(mask, self._blocked):
            return
        space = self._space
        if space is not None and np.array_equal(mask, space.blocked):
            self._blocked = space.blocked  # back to the mask the set-up was made for
            self._space_valid = True
        else:
            self._blocked = mask.copy()
            self._space_valid = False

    @property
    def activity(self):
        """The current map (ndarray of shape (n_nodes,)); None before the first update."""
        return None if self.result is None else self.result.activity

    # -- update ---------------------------------------------------------------------------
    def update(self, max_cycles=None, time_budget=None):
        """Re-solve, warm-started from the last map.

        Parameters
        ----------
        max_cycles : int, optional
            At most this many solver iterations (multigrid-preconditioned CG steps).
        time_budget : float, optional
            Seconds from the call. No iteration starts after it, and none whose cycle
            would end past it by the last cycle's time; each refusal lowers that estimate
            by a fifth, so a budget shorter than one cycle still gets a cycle every few
            updates (``max_cycles=1`` makes one in every update instead). The local first
            guess is made only while its last measured cost fits in what is left
            (``info["local_skipped"]`` says when it was not; the first guess of each kind is
            made to measure it); its box or ball does not grow into one whose estimated
            cost would end past the budget. What a changed map needs before any iteration
            (its free space, the set-up's update, a new set-up where the obstacles changed
            too much, the warm start's residual) is always done, so an update may take
            longer than a budget shorter than that.

        Returns
        -------
        ActivityResult
            ``status`` "converged", or "max_iter"/"time_budget" for a partial update (the next
            call continues from it), or "unreachable".
        """
        start = time.perf_counter()
        if (self._source is None and not self._source_free) or self._sink is None:
            raise ValueError("set_source and set_sink must be called before update")
        if max_cycles is not None and (
            not isinstance(max_cycles, int | np.integer) or max_cycles < 1
        ):
            raise ValueError(f"max_cycles must be a positive int or None, got {max_cycles!r}")
        if time_budget is not None and not (
            np.isfinite(check_real(time_budget, "time_budget")) and time_budget > 0
        ):
            raise ValueError(f"time_budget must be positive seconds or None, got {time_budget!r}")
        blocked = self._blocked
        if not self._space_valid:
            if blocked.all():
                raise ValueError("blocked: no free nodes (every node is an obstacle)")
        if self._source_free and (self._source is None or not self._space_valid):
            # resolved for the mask of the free space in use (valid: the last update's mask)
            free = ~blocked
            self._source_idx = _frozen(np.flatnonzero(free))
            self._source = _frozen(free / self._source_idx.size)
            self._source_own = True
        for name, idx in (("source", self._source_idx), ("sink", self._sink_idx)):
            inside = idx[blocked[idx]]
            if inside.size:
                raise ValueError(f"{name} node {int(inside[0])} is blocked (inside an obstacle)")
        if not self._space_valid:
            components, previous, old = None, None, self._space
            if old is not None and isinstance(self.graph, GridGraph):  # labels patched
                # in place: the last space is let go here (its labels are nobody else's)
                patch = patch_components(self.graph, old.blocked, (old.n_comp, old.labels),
                                         blocked, in_place=True)
                if patch is not None:
                    components, previous = patch[:2], (old, patch[2])
            self._space = FreeSpace(self.graph, blocked, components, previous)
            self._space_valid = True
            self._versions += 1
            self._space_version = self._versions
        problem = Problem(
            self.graph,
            self._source,
            self._sink,
            blocked,
            self.boundary,
            space=self._space,
            source_idx=self._source_idx,
            sink_idx=self._sink_idx,
            own_weights=self._source_own and self._sink_own,  # a result may share them
        )
        if not problem.reachable:
            self.result = unreachable_result(
                problem, self._solver_cls.name, time.perf_counter() - start
            )
            return self.result
        # same mask and same setup_key <=> same operator (see Problem.setup_key)
        key = (self._space_version, problem.setup_key)
        changed = None  # cells that joined or left the solved region (same grid)
        refreshed = False
        rebuilt = False
        if self._solver is None or key != self._solver_key:
            old = None if self._solver is None else self._solver.operator
            if self.reuse_setup and hasattr(self._solver, "refresh") and not self._stale:
                changed = self._solver.refresh(problem.operator)
                refreshed = changed is not None
            if not refreshed and self.rebuild_setup and hasattr(self._solver, "rebuild"):
                # the levels below the block grid only when a cycle needs them
                changed = self._solver.rebuild(problem.operator, defer=True)
                rebuilt = changed is not None
            if refreshed:
                self.refreshes += 1
            elif rebuilt:
                self.rebuilds += 1
            else:
                if isinstance(self.graph, GridGraph) and old is not None:
                    changed = changed_unknowns(old, problem.operator)
                self._solver = self._solver_cls(problem.operator)
                self.setups += 1
                self._stale = False
            self._solver_key = key
        x0 = None
        support = self._moving_support()
        local_cells = 0
        local_skipped = False
        self._local_shifted = 0
        deadline = None if time_budget is None else start + time_budget
        if self.result is not None and self.result.reachable:
            x0 = warm_start(
                self.graph, self.result.activity, self.result.reached, problem.operator.unknown
            )
            kind = None
            if self.local_correction and self._rhs is not None:
                if changed is not None and 0 < changed.size <= OBSTACLE_LOCAL_MAX_CHANGED:
                    kind = "obstacle"
                elif changed is None and self.boundary == "neumann":
                    kind = "plant"
            if kind is not None and not self._local_guess_fits(kind, deadline):
                local_skipped = True
            elif kind is not None:
                began = time.perf_counter()
                with blas_on_one_thread():  # small factors: see planners._blas
                    if kind == "obstacle":
                        local_cells = self._correct_obstacle_move(problem, x0, changed,
                                                                  deadline)
                    else:
                        local_cells = self._correct_locally(problem, x0, key, support, deadline)
                if local_cells:  # (a move that changed nothing here measures nothing)
                    self._local_seconds[kind] = time.perf_counter() - began
        result = run_solver(self._solver, problem, x0, self.rtol, max_cycles, time_budget, start,
                            initial_ready=True)  # warm_start's array: fresh, zero outside
        if result.status == "converged":  # (a budgeted update says nothing of the count)
            if not refreshed and changed is not None:
                self._fresh_iterations = result.iterations
            elif refreshed and self._fresh_iterations is not None:
                # a reused set-up that costs iterations is not reused again (see reuse_setup)
                self._stale = result.iterations > self._fresh_iterations + 1
        result.info["setups"] = self.setups
        result.info["refreshed"] = refreshed
        result.info["rebuilt"] = rebuilt
        result.info["local_cells"] = local_cells
        result.info["local_skipped"] = local_skipped
        result.info["local_shifted"] = self._local_shifted  # cells outside the box shifted
        result.info.update(free_source_info(FREE_SOURCE if self._source_free else None))
        self._rhs = (problem.rhs, support, key)
        self.result = result
        return result

    def _local_guess_fits(self, kind, deadline):
        """Whether the local first guess of ``kind`` fits before ``deadline`` (None: no
        budget), by its last measured cost; a skip lowers that cost (:data:`LOCAL_COST_DECAY`)."""
        cost = self._local_seconds.get(kind)
        if deadline is None or cost is None:
            return True
        if time.perf_counter() + cost <= deadline:
            return True
        self._local_seconds[kind] = cost * LOCAL_COST_DECAY
        return False

    def _moving_support(self):
        """The nodes where a plant or goal move changes the right-hand side: the plant's and
        the goal's. With the inflow everywhere only the goal's: the shares of the inflow are
        equal everywhere and change only with the mask, by the same tiny factor everywhere
        (left to the solve), so the local first guess still covers the cells an obstacle
        move changes, without scanning every free node."""
        if self._source_free:
            return self._sink_idx
        return np.union1d(self._source_idx, self._sink_idx)

    def _correct_locally(self, problem, x0, key, support, deadline=None):
        """Add the local answer to the right-hand side's change since the last update (same
        operator only: a plant or goal move); returns the cells solved."""
        old_rhs, old_support, old_key = self._rhs
        if old_key != key:
            return 0
        changed = np.union1d(old_support, support)
        delta = problem.rhs[changed] - old_rhs[changed]
        moved = delta != 0
        if not moved.any():
            return 0
        radius, previous, previous_residual = self._local_hint
        guess = solve_local_change(
            self.graph, problem.operator, x0, changed[moved], delta[moved], radius=radius,
            previous=previous, factors=self._box_factors.for_operator(key),
            previous_residual=previous_residual, deadline=deadline)
        # none solved: start afresh next time
        self._local_hint = guess[1:4] if guess.cells else (None, None, None)
        self._local_shifted = guess.shifted
        return guess.cells

    def _correct_obstacle_move(self, problem, x0, changed, deadline=None):
        """Add the local answer to the warm start's residual after an obstacle move on the
        same grid: it is non-zero only at and next to the cells that joined or left the
        solved region (and where the plant or goal moved), and it is solved in the ball of
        free space around them (:mod:`planners._local_ball`); returns the cells solved."""
        old_rhs, old_support, _ = self._rhs
        support = np.union1d(old_support, self._moving_support())
        moved = support[problem.rhs[support] != old_rhs[support]]  # a plant or goal move too
        cells = np.union1d(dilate(self.graph, changed), moved)
        residual = local_residual(self.graph, problem.operator, x0, problem.rhs, cells)
        nonzero = residual != 0.0
        if not nonzero.any():
            return 0
        last = self._obstacle_ball
        self._obstacle_moves += 1
        if last is not None and self._obstacle_moves % OBSTACLE_REPROBE == 0:
            # from half the last radius now and then, without its measures: it may shrink
            last = last._replace(previous=None, previous_residual=None)
        guess = obstacle_correction(self.graph, problem.operator, x0, cells[nonzero],
                                    residual[nonzero], last=last,
                                    outside=self._outside_pieces, deadline=deadline)
        self._obstacle_ball = guess if guess.cells else None
        self._local_shifted = guess.shifted
        return guess.cells
