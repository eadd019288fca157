"""The equilibrium activity map: front door, problem assembly and the solver registry.

Spreading (Section 4): unit inflow at the plant, unit outflow at the goal, diffusion along the
lateral connections, obstacles blocking it. At equilibrium ``L a = s`` with ``s = inflow -
outflow``. With ``L = D - W`` positive semi-definite the activity is highest at the plant and
lowest at the goal, so following its descent leads from the plant to the goal.

Boundary conditions at obstacles
--------------------------------
``"neumann"`` (the paper): edges to obstacle nodes are removed, no activity crosses them. The
operator is singular (a constant per component); the map is fixed by grounding (see the
solvers) and then shifted so that its minimum on each reached component is 0. Away from the
plant and goal the field is harmonic with zero normal derivative at walls: its level lines
meet walls at right angles, so descent paths run *along* walls and round corners tightly
(they hug obstacles, like a shortest path but smoother).

``"dirichlet"`` (harmonic-function planning, Connolly, Burns & Weiss 1990): obstacle nodes
are clamped to the high value 1, goal nodes to 0, and the field is harmonic in between. The
operator is non-singular. Walls are level lines at the top value, so the descent is pushed
*away* from walls and keeps clearance (a safer, longer path); far from walls the field becomes
very flat, the known weakness of that method (with no obstacle touching free space it is
identically 0 and gives no direction: block the border of a grid to avoid that). The plant
only selects the component (reachability): a unit inflow at the plant cannot be added to
this variant, because the activity it raises around the plant exceeds the wall value and
the walls would then drain it (the descent would run into the nearest wall). Only blocked
nodes are walls: the border of a grid is Neumann unless you block it.
"""

import time

import numpy as np

from ._graph import Graph, check_blocked
from ._grid import GridGraph, available_memory_bytes
from ._result import ActivityResult
from ._solver_base import ActivitySolver, Operator
from ._solver_direct import DirectSolver
from ._sources import node_weights

__all__ = ["solve_activity", "SOLVERS", "register_solver", "Problem"]

#: name -> solver class. ``method`` also accepts an :class:`ActivitySolver` subclass.
SOLVERS = {"direct": DirectSolver}

BOUNDARIES = ("neumann", "dirichlet")
DIRICHLET_HIGH = 1.0


def register_solver(cls):
    """Add an :class:`ActivitySolver` subclass to :data:`SOLVERS` under ``cls.name``."""
    SOLVERS[cls.name] = cls
    return cls


def _auto_method(graph):
    if (
        isinstance(graph, GridGraph)
        and "multigrid" in SOLVERS
        and SOLVERS["multigrid"].supports(graph)
    ):
        return SOLVERS["multigrid"]
    if graph.n_nodes > 20_000 and "amg" in SOLVERS:
        return SOLVERS["amg"]
    return SOLVERS["direct"]


def resolve_method(method, graph):
    """Solver class for ``method`` (a registered name, ``"auto"`` or a subclass)."""
    if isinstance(method, type) and issubclass(method, ActivitySolver):
        cls = method
    elif isinstance(method, str):
        if method == "auto":
            return _auto_method(graph)
        if method not in SOLVERS:
            raise ValueError(f"method must be 'auto' or one of {sorted(SOLVERS)}, got {method!r}")
        cls = SOLVERS[method]
    else:
        raise TypeError(f"method must be a name or an ActivitySolver subclass, got {method!r}")
    if not cls.supports(graph):
        raise ValueError(f"method {cls.name!r} does not support {type(graph).__name__} {graph!r}")
    return cls


def check_graph(graph):
    if not isinstance(graph, Graph):
        raise TypeError(f"graph must be a Graph or GridGraph, got {type(graph).__name__}")
    if isinstance(graph, GridGraph):
        # working set of the grid solvers: ~ (dim + 12) float arrays plus the hierarchy
        need = graph.n_nodes * (8 * (graph.dim + 12) * 1.5 + 16)
        if need > available_memory_bytes():
            raise MemoryError(
                f"graph: a grid of shape {graph.shape} needs about {need / 2**30:.1f} GiB to "
                "solve, more than this machine's memory"
            )
    return graph


class Problem:
    """One planning problem: graph, plant/goal weights, obstacles, boundary condition.

    Assembles the :class:`Operator` and the right-hand side; turns a solution of the system
    into the normalised map. Front doors validate; this class trusts its input.
    """

    def __init__(self, graph, source_w, sink_w, blocked, boundary, labels=None, n_comp=None):
        self.graph = graph
        self.blocked = blocked
        self.boundary = boundary
        n = graph.n_nodes
        if labels is None:
            n_comp, labels = graph.connected_components(blocked)
        self.free_labels = labels
        # plant and goal occupy few nodes: work on their indices, not on n-long masks
        src_idx = np.flatnonzero(source_w)
        snk_idx = np.flatnonzero(sink_w)
        src_lab, snk_lab = labels[src_idx], labels[snk_idx]  # never -1: checked free
        src_mass = np.bincount(src_lab, weights=source_w[src_idx], minlength=n_comp)
        snk_mass = np.bincount(snk_lab, weights=sink_w[snk_idx], minlength=n_comp)
        live = (src_mass > 0) & (snk_mass > 0)
        live_ids = np.flatnonzero(live)
        self.reachable = bool(live_ids.size)
        self.n_components = int(live_ids.size)
        messages = []
        dropped = src_mass[~live].sum() + snk_mass[~live].sum()
        if self.reachable and dropped > 0:
            messages.append(
                f"weight {dropped:.3g} of plant/goal lies in components without the other; dropped"
            )
        if live_ids.size == 1:  # the usual case: one component, no table look-ups
            reached = labels == live_ids[0]
            self.labels = np.where(reached, 0, -1)
        else:
            new_id = np.full(n_comp + 1, -1, dtype=np.int64)  # index -1 -> trailing -1
            new_id[live_ids] = np.arange(live_ids.size)
            self.labels = new_id[labels]
            reached = self.labels >= 0
        self.reached = reached
        new_of = np.full(n_comp, -1, dtype=np.int64)
        new_of[live_ids] = np.arange(live_ids.size)
        keep_src = live[src_lab]
        keep_snk = live[snk_lab]
        source = np.zeros(n)
        sink = np.zeros(n)
        if self.reachable:
            w_src = source_w[src_idx][keep_src]
            w_src = w_src / w_src.sum()
            source[src_idx[keep_src]] = w_src
            # per live component the outflow must balance its inflow (solvability)
            inflow = np.bincount(new_of[src_lab[keep_src]], weights=w_src, minlength=live_ids.size)
            lab_snk = new_of[snk_lab[keep_snk]]
            w_snk = sink_w[snk_idx][keep_snk]
            outflow = np.bincount(lab_snk, weights=w_snk, minlength=live_ids.size)
            sink[snk_idx[keep_snk]] = w_snk * (inflow / outflow)[lab_snk]
        self.source = source
        self.sink = sink
        self.message = "; ".join(messages)
        if not self.reachable:
            self.operator = None
            self.rhs = np.zeros(n)
            return
        if boundary == "neumann":
            unknown = reached
            diagonal = graph.degree(~reached)
            rhs = source - sink
            singular = True
            labels_unknown = self.labels
        else:
            unknown = reached.copy()
            unknown[snk_idx[keep_snk]] = False
            diagonal = np.where(unknown, graph.degree(None), 0.0)
            # clamped obstacle neighbours move to the right-hand side; goal (0) adds nothing
            to_obstacle = graph.adjacency_matvec(blocked.astype(float))
            rhs = np.where(unknown, DIRICHLET_HIGH * to_obstacle, 0.0)
            singular = False
            if not rhs.any():
                messages.append("Dirichlet field is flat: no obstacle touches the reached space")
                self.message = "; ".join(messages)
            labels_unknown = np.where(unknown, self.labels, -1)
        # Neumann: degree(~reached) is already 0 outside the reached nodes
        self.operator = Operator(graph, unknown, diagonal, labels_unknown, singular)
        self.rhs = rhs

    def activity(self, x):
        """Normalised map from a solution ``x`` over the unknowns (see ActivityResult)."""
        n = self.graph.n_nodes
        if not self.reachable:
            return np.zeros(n)
        reached = self.reached
        if self.boundary == "neumann":
            if self.n_components == 1:
                low = x[reached].min()
                a = np.where(reached, x - low, 0.0)
                a[~reached] = a.max()
                return a
            a = np.zeros(n)
            a[reached] = x[reached]
            lab = self.labels[reached]
            low = np.full(self.n_components, np.inf)
            np.minimum.at(low, lab, a[reached])
            a[reached] -= low[lab]
            a[~reached] = a[reached].max()
            return a
        unknown = self.operator.unknown
        a = np.where(unknown, x, DIRICHLET_HIGH)
        a[reached & ~unknown] = 0.0
        return a


def check_inputs(graph, source, sink, blocked, boundary):
    """Validate the arguments shared by the front doors; returns clean arrays."""
    graph = check_graph(graph)
    n = graph.n_nodes
    blocked = check_blocked(blocked, n, shape=getattr(graph, "shape", None))
    if boundary not in BOUNDARIES:
        raise ValueError(f"boundary must be one of {BOUNDARIES}, got {boundary!r}")
    source_w = node_weights(source, n, "source")
    sink_w = node_weights(sink, n, "sink")
    if blocked.all():
        raise ValueError("blocked: no free nodes (every node is an obstacle)")
    for name, w in (("source", source_w), ("sink", sink_w)):
        inside = np.flatnonzero((w > 0) & blocked)
        if inside.size:
            raise ValueError(f"{name} node {int(inside[0])} is blocked (inside an obstacle)")
    return graph, source_w, sink_w, blocked


def _check_options(rtol, max_iter, time_budget, initial, n):
    if not (np.isfinite(rtol) and 0 < rtol < 1):
        raise ValueError(f"rtol must be in (0, 1), got {rtol}")
    if max_iter is not None and (not isinstance(max_iter, int | np.integer) or max_iter < 1):
        raise ValueError(f"max_iter must be a positive int or None, got {max_iter!r}")
    if time_budget is not None and not (np.isfinite(time_budget) and time_budget > 0):
        raise ValueError(f"time_budget must be positive seconds or None, got {time_budget!r}")
    if initial is not None:
        initial = np.asarray(initial, dtype=float).reshape(-1) if np.ndim(initial) else None
        if initial is None or initial.shape != (n,):
            raise ValueError(f"initial must have shape ({n},)")
        if not np.all(np.isfinite(initial)):
            raise ValueError("initial must be finite")
    return initial


def unreachable_result(problem, method_name, seconds):
    n = problem.graph.n_nodes
    msg = "plant and goal are in different connected components of free space"
    return ActivityResult(
        activity=np.zeros(n),
        reached=problem.reached,
        reachable=False,
        status="unreachable",
        message=msg,
        residual=0.0,
        iterations=0,
        seconds=seconds,
        method=method_name,
        blocked=problem.blocked,
        boundary=problem.boundary,
        source=problem.source,
        sink=problem.sink,
        graph=problem.graph,
    )


def run_solver(solver, problem, initial, rtol, max_iter, time_budget, start):
    """Solve ``problem`` with a set-up ``solver`` and wrap the result."""
    deadline = None if time_budget is None else start + time_budget
    x0 = None
    if initial is not None and solver.warm_startable:
        x0 = np.where(problem.operator.unknown, initial, 0.0)
    x, iterations, status, residual, info = solver.solve(problem.rhs, x0, rtol, max_iter, deadline)
    seconds = time.perf_counter() - start
    return ActivityResult(
        activity=problem.activity(x),
        reached=problem.reached,
        reachable=True,
        status=status,
        message=problem.message,
        residual=residual,
        iterations=iterations,
        seconds=seconds,
        method=solver.name,
        blocked=problem.blocked,
        boundary=problem.boundary,
        source=problem.source,
        sink=problem.sink,
        graph=problem.graph,
        info=info,
    )


def solve_activity(
    graph,
    source,
    sink,
    blocked=None,
    *,
    method="auto",
    boundary="neumann",
    initial=None,
    rtol=1e-8,
    max_iter=None,
    time_budget=None,
):
    """Equilibrium activity map of spreading with inflow at the plant, outflow at the goal.

    Parameters
    ----------
    graph : Graph or GridGraph
    source : int, sequence of int, or ndarray of shape (n_nodes,)
        The plant: unit inflow, on one node, equally on several, or with graded non-negative
        weights (coarse coding; normalised to unit total).
    sink : same forms as ``source``
        The goal: unit outflow.
    blocked : ndarray of bool, shape (n_nodes,) (or the grid's shape), optional
        Obstacle nodes. They take no part in spreading.
    method : str or ActivitySolver subclass, default "auto"
        ``"direct"`` (sparse LU), ``"multigrid"`` (grids), ``"amg"`` (graphs), or ``"auto"``.
    boundary : {"neumann", "dirichlet"}, default "neumann"
        Obstacle boundary condition (see the module notes: hugging walls vs keeping clearance).
    initial : ndarray of shape (n_nodes,), optional
        Warm start (a previous map); used by the iterative methods.
    rtol : float, default 1e-8
        Target relative residual ``||s - L a|| / ||s||``.
    max_iter : int, optional
        Iteration cap of iterative methods.
    time_budget : float, optional
        Seconds; an iterative method stops after the iteration that passes it.

    Returns
    -------
    ActivityResult
        ``status`` is "converged", "unreachable" (plant and goal in different components; the
        map is then all zeros and ``reached`` all False), "max_iter", "time_budget" or
        "stagnated" (residual stalled above ``rtol`` at the floating-point floor).

    Raises
    ------
    TypeError, ValueError
        Malformed arguments; plant or goal inside an obstacle; no free node.
    MemoryError
        A grid too large for this machine's memory.
    """
    start = time.perf_counter()
    graph, source_w, sink_w, blocked = check_inputs(graph, source, sink, blocked, boundary)
    initial = _check_options(rtol, max_iter, time_budget, initial, graph.n_nodes)
    cls = resolve_method(method, graph)
    problem = Problem(graph, source_w, sink_w, blocked, boundary)
    if not problem.reachable:
        return unreachable_result(problem, cls.name, time.perf_counter() - start)
    solver = cls(problem.operator)
    return run_solver(solver, problem, initial, rtol, max_iter, time_budget, start)


def _register_builtin():
    from ._graph_solver import AMGSolver
    from ._multigrid import GridMultigridSolver

    register_solver(AMGSolver)
    register_solver(GridMultigridSolver)


_register_builtin()
