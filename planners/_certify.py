"""Certificates for an activity map: the descent is complete and the map has no trap.

Two checks, each against an independent oracle or a theorem:

1. **Completeness.** The steepest descent from the plant reaches the goal exactly when a
   breadth-first search over free space (scipy.sparse.csgraph) says the goal is reachable.
2. **No local minimum in free space.** With unit inflow at the plant and unit outflow at the
   goal, the equilibrium map is discrete-harmonic at every other free node: its value is the
   conductance-weighted mean of its free neighbours'. Hence (the discrete maximum principle)
   every free node other than the goal either has a strictly lower neighbour or has all its
   neighbours at its own value. The second case is real: a dead-end pocket joined to the rest
   by a single cell carries no current, so the whole pocket sits at that cell's value (a
   *plateau*). A plateau is not a trap for the descent: it is only entered from a node at
   the same value, and the descent only takes strictly lower steps, so it never enters one.
   A *local minimum* is a node that is neither: some neighbour is higher, none is lower.
   A correct map has none; the certificate lists them if any (for the Dirichlet variant
   the clamped obstacles count as neighbours).

Values are compared with ``tol = tolerance * (max - min)`` over the live nodes. A node is
*descending* if some neighbour is lower by more than ``tol``. Otherwise it is a local minimum
if some neighbour is higher by more than ``2 K tol``, else flat (a plateau, or a region whose
current is below the map's resolution). ``K = max_i sum_j c_ij / min_j c_ij`` (4 on a uniform
2-D grid) comes from harmonicity: a node's largest fall is at least its largest rise / K, so
with round-off below ``tol / 2`` a harmonic node is never misreported as a minimum. Choose
``tolerance`` above the solve's relative error (1e-9 suits direct solves, 1e-6 a solve to
``rtol = 1e-8``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._baselines import bfs_reachable
from ._paths import descent_path, descent_successors
from ._sources import FREE_SOURCE

__all__ = ["MapCertificate", "certify_map"]


@dataclass(eq=False)
class MapCertificate:
    """What :func:`certify_map` found.

    Attributes
    ----------
    ok : bool
        Both checks passed.
    bfs_reachable : bool
        Breadth-first search: the goal can be reached from the plant in free space.
    descent_reached : bool
        The steepest descent from the plant ends at the goal (with ``source="free"``: from
        every reached node).
    every_start_reaches : bool
        The steepest descent from every reached node ends at the goal: the map leads any
        start there. With the inflow at the plant, dead ends (plateaus) usually make it
        False; with ``source="free"`` it is what ``descent_reached`` checks.
    local_minima : ndarray of int
        Free nodes (not goal) with a higher neighbour and no lower one.
    n_plateau : int
        Free nodes (not goal) flat to the tolerance (no current: dead-end plateaus).
    n_checked : int
        Live nodes examined.
    path_nodes : ndarray of int
        The descent path from the plant (empty with ``source="free"``).
    message : str
    """

    ok: bool
    bfs_reachable: bool
    descent_reached: bool
    every_start_reaches: bool
    local_minima: np.ndarray = field(repr=False)
    n_plateau: int
    n_checked: int
    path_nodes: np.ndarray = field(repr=False)
    message: str


def certify_map(graph, result, *, source=None, sink=None, tolerance=1e-9):
    """Check an :class:`~planners.ActivityResult` (see the module docstring).

    Parameters
    ----------
    graph : Graph or GridGraph
    result : ActivityResult
    source, sink : int, sequence of int or weights (the source also "free"), optional
        The plant and goal as requested (default: the result's weights). Pass them to check an
        "unreachable" verdict too: such a result carries no plant or goal weight.
    tolerance : float, default 1e-9
        Relative tolerance of value comparisons.

    Returns
    -------
    MapCertificate
    """
    if not hasattr(result, "activity") or not hasattr(result, "reached"):
        raise TypeError("result must be an ActivityResult")
    if not (np.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"tolerance must be >= 0, got {tolerance!r}")
    from ._sources import node_weights, resolve_free

    blocked = np.asarray(result.blocked, dtype=bool)
    if source is not None:
        source = node_weights(resolve_free(source, blocked, "source"), graph.n_nodes, "source")
    else:
        source = result.source
    sink = result.sink if sink is None else node_weights(sink, graph.n_nodes, "sink")
    source_nodes = np.flatnonzero(np.asarray(source) > 0)
    sink_nodes = np.flatnonzero(np.asarray(sink) > 0)
    plant = source_nodes if source_nodes.size else None
    reachable_bfs = False
    if plant is not None and sink_nodes.size:
        reachable_bfs = bfs_reachable(graph, plant, sink_nodes, blocked)
    if not result.reachable:
        messages = ["the solver reports plant and goal unreachable"]
        if reachable_bfs:
            messages.append("but breadth-first search finds a path")
        return MapCertificate(
            ok=not reachable_bfs,
            bfs_reachable=reachable_bfs,
            descent_reached=False,
            every_start_reaches=False,
            local_minima=np.zeros(0, dtype=np.int64),
            n_plateau=0,
            n_checked=0,
            path_nodes=np.zeros(0, dtype=np.int64),
            message="; ".join(messages),
        )
    activity = np.asarray(result.activity, dtype=float)
    live = np.asarray(result.reached, dtype=bool)
    goal_mask = (np.asarray(result.sink) > 0) & live
    span = float(np.ptp(activity[live]))
    tol = tolerance * span
    successors = descent_successors(graph, activity, live, goal_mask, tol)
    every_start = every_descent_reaches(successors, live, goal_mask)
    if getattr(result, "info", {}).get("source") == FREE_SOURCE:
        # no plant: every reached node is a start (a map for every start)
        descent_reached = every_start
        path_nodes = np.zeros(0, dtype=np.int64)
    else:
        path = descent_path(graph, result)  # the descent exactly as a user runs it
        descent_reached, path_nodes = path.reached, path.nodes

    # Largest rise to a neighbour; clamped Dirichlet obstacles count as neighbours too.
    edges = np.asarray(graph.edges)
    if result.boundary == "dirichlet":
        usable = (live[edges[:, 0]] | live[edges[:, 1]])
        usable &= ~(blocked[edges[:, 0]] & blocked[edges[:, 1]])
    else:
        usable = live[edges[:, 0]] & live[edges[:, 1]]
    i, j = edges[usable, 0], edges[usable, 1]
    rise = np.zeros(graph.n_nodes)
    np.maximum.at(rise, i, activity[j] - activity[i])
    np.maximum.at(rise, j, activity[i] - activity[j])
    # Harmonic node: sum_j c_ij (a_j - a_i) = 0, so its largest fall is at least its largest
    # rise / K with K = max_i sum_j c_ij / min_j c_ij. A rise above 2 K tol therefore forces a
    # fall above tol even with round-off up to tol / 2 in the values; below it the node is
    # flat to the resolution of the map.
    conductance = np.asarray(graph.conductance, dtype=float)[usable]
    total = np.bincount(i, conductance, graph.n_nodes) + np.bincount(j, conductance, graph.n_nodes)
    smallest = np.full(graph.n_nodes, np.inf)
    np.minimum.at(smallest, i, conductance)
    np.minimum.at(smallest, j, conductance)
    ratio = np.where(np.isfinite(smallest), total / np.where(np.isfinite(smallest), smallest, 1), 1)
    k_bound = float(ratio[live].max()) if live.any() else 1.0
    candidates = live & ~goal_mask & (successors < 0)
    local_minima = np.flatnonzero(candidates & (rise > 2.0 * k_bound * tol))
    n_plateau = int(np.count_nonzero(candidates & (rise <= 2.0 * k_bound * tol)))

    ok = (descent_reached == reachable_bfs) and local_minima.size == 0
    parts = []
    parts.append(
        f"descent {'reaches' if descent_reached else 'does not reach'} the goal; "
        f"BFS says {'reachable' if reachable_bfs else 'unreachable'}"
    )
    parts.append(f"{local_minima.size} local minima, {n_plateau} plateau nodes")
    return MapCertificate(
        ok=bool(ok),
        bfs_reachable=bool(reachable_bfs),
        descent_reached=bool(descent_reached),
        every_start_reaches=bool(every_start),
        local_minima=local_minima,
        n_plateau=n_plateau,
        n_checked=int(live.sum()),
        path_nodes=path_nodes,
        message="; ".join(parts),
    )


def every_descent_reaches(successors, live, goal_mask):
    """Whether the steepest descent (``successors``: :func:`~planners._paths.descent_successors`)
    from every live node ends at a goal node, by pointer doubling: goal nodes point at
    themselves, dead ends at -1; after ceil(log2 n) + 1 rounds every node points at where its
    walk ends (a walk has at most n steps: the activity falls strictly along it)."""
    n = successors.size
    target = np.where(goal_mask, np.arange(n), successors)
    for _ in range(int(np.ceil(np.log2(max(n, 2)))) + 1):
        going = target >= 0
        target[going] = target[target[going]]
    ends = target[live]
    return bool(np.all(ends >= 0) and goal_mask[ends].all())
