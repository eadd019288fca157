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

from ._graph import check_blocked
from ._grid import GridGraph
from ._local_correction import local_correction as solve_local_change
from ._solve import (
    BOUNDARIES,
    FreeSpace,
    Problem,
    check_graph,
    resolve_method,
    run_solver,
    unreachable_result,
)
from ._sources import node_weights

__all__ = ["OnlinePlanner", "warm_start"]

#: largest general graph for which ``method="auto"`` re-plans with a reused factorisation
ONLINE_DIRECT_MAX_NODES = 300_000


def warm_start(graph, previous, previous_reached, unknown):
    """Initial guess for a new problem from the previous map, shape (n_nodes,).

    Nodes solved for before keep their activity; nodes that join the solved region (a freed
    obstacle cell, a newly connected pocket) start at the conductance-weighted mean of their
    previously solved neighbours (0 if none), not at the fill value they held.
    """
    if previous_reached is unknown:  # same solved region (the planner shares the array)
        return np.where(unknown, previous, 0.0)
    known = previous_reached & unknown
    x0 = np.where(known, previous, 0.0)
    new = unknown & ~known
    if new.any():
        weight = graph.adjacency_matvec(known.astype(float))
        total = graph.adjacency_matvec(x0)
        fill = np.divide(total, weight, out=np.zeros_like(total), where=weight > 0)
        x0 = np.where(new, fill, x0)
    return x0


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
        in corridors and corners, where that change dies out within a few dozen cells, the
        warm solve then starts almost converged; in open space it saves nothing. The result
        is the same either way (the solve still runs to ``rtol``).

    Attributes
    ----------
    result : ActivityResult or None
        The last update's result.
    setups : int
        How many times the solver was set up (obstacle changes force a new set-up; plant and
        goal moves do not, with Neumann walls).
    """

    def __init__(self, graph, *, method="auto", rtol=1e-8, boundary="neumann",
                 local_correction=True):
        self.graph = check_graph(graph)
        if isinstance(method, str) and method == "auto" and not isinstance(graph, GridGraph):
            # re-plans reuse the set-up: a factorisation re-solves in milliseconds (measured
            # on a 200k-node Delaunay graph: 77 ms per plant move against 0.57 s for amg)
            method = "direct" if graph.n_nodes <= ONLINE_DIRECT_MAX_NODES else "amg"
        self._solver_cls = resolve_method(method, graph)
        if not (np.isfinite(rtol) and 0 < rtol < 1):
            raise ValueError(f"rtol must be in (0, 1), got {rtol}")
        if boundary not in BOUNDARIES:
            raise ValueError(f"boundary must be one of {BOUNDARIES}, got {boundary!r}")
        self.rtol = float(rtol)
        self.boundary = boundary
        self.local_correction = bool(local_correction) and isinstance(graph, GridGraph)
        self._rhs = None  # the last update's right-hand side, its support and solver key
        self._local_hint = (None, None)  # (radius, ratio) the last local first guess ended with
        n = graph.n_nodes
        self._source = None
        self._sink = None
        self._source_idx = None  # sorted nodes of positive weight
        self._sink_idx = None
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

    # -- state ----------------------------------------------------------------------------
    def set_source(self, source):
        """Move the plant (same forms as ``solve_activity``'s ``source``)."""
        self._source = node_weights(source, self.graph.n_nodes, "source")
        self._source_idx = _support(source, self._source)

    def set_sink(self, sink):
        """Move the goal."""
        self._sink = node_weights(sink, self.graph.n_nodes, "sink")
        self._sink_idx = _support(sink, self._sink)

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
            Seconds; stop after the iteration that passes it.

        Returns
        -------
        ActivityResult
            ``status`` "converged", or "max_iter"/"time_budget" for a partial update (the next
            call continues from it), or "unreachable".
        """
        start = time.perf_counter()
        if self._source is None or self._sink is None:
            raise ValueError("set_source and set_sink must be called before update")
        if max_cycles is not None and (
            not isinstance(max_cycles, int | np.integer) or max_cycles < 1
        ):
            raise ValueError(f"max_cycles must be a positive int or None, got {max_cycles!r}")
        if time_budget is not None and not (np.isfinite(time_budget) and time_budget > 0):
            raise ValueError(f"time_budget must be positive seconds or None, got {time_budget!r}")
        blocked = self._blocked
        if not self._space_valid:
            if blocked.all():
                raise ValueError("blocked: no free nodes (every node is an obstacle)")
        for name, idx in (("source", self._source_idx), ("sink", self._sink_idx)):
            inside = idx[blocked[idx]]
            if inside.size:
                raise ValueError(f"{name} node {int(inside[0])} is blocked (inside an obstacle)")
        if not self._space_valid:
            self._space = FreeSpace(self.graph, blocked)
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
        )
        if not problem.reachable:
            self.result = unreachable_result(
                problem, self._solver_cls.name, time.perf_counter() - start
            )
            return self.result
        # same mask and same setup_key <=> same operator (see Problem.setup_key)
        key = (self._space_version, problem.setup_key)
        if self._solver is None or key != self._solver_key:
            self._solver = self._solver_cls(problem.operator)
            self._solver_key = key
            self.setups += 1
        x0 = None
        support = np.union1d(self._source_idx, self._sink_idx)
        local_cells = 0
        if self.result is not None and self.result.reachable:
            x0 = warm_start(
                self.graph, self.result.activity, self.result.reached, problem.operator.unknown
            )
            if self.local_correction and self.boundary == "neumann" and self._rhs is not None:
                local_cells = self._correct_locally(problem, x0, key, support)
        result = run_solver(self._solver, problem, x0, self.rtol, max_cycles, time_budget, start,
                            initial_ready=True)  # warm_start's array: fresh, zero outside
        result.info["setups"] = self.setups
        result.info["local_cells"] = local_cells
        self._rhs = (problem.rhs, support, key)
        self.result = result
        return result

    def _correct_locally(self, problem, x0, key, support):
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
        radius, previous = self._local_hint
        cells, radius, previous = solve_local_change(
            self.graph, problem.operator, x0, changed[moved], delta[moved], radius=radius,
            previous=previous)
        self._local_hint = (radius, previous) if cells else (None, None)  # none: start afresh
        return cells
