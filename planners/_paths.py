"""Paths from an activity map: discrete steepest descent and continuous streamlines.

* :func:`descent_path` walks the node graph: from each node to the free neighbour with the
  steepest drop ``(a_i - a_j) / |x_i - x_j|``, as long as the drop exceeds a tolerance, until
  a goal node. The activity strictly decreases along the walk, so it cannot cycle; by the
  discrete maximum principle every free node entered from above has a strictly lower
  neighbour, so from the plant the walk reaches the goal whenever the goal is reachable (this
  is what :func:`planners.certify_map` checks).
* :func:`streamline` integrates ``dq/ds = v(q) / |v(q)|`` (arc length ``s``) with classical
  fixed-step RK4 on the interpolated :class:`~planners.SpeedField`, from a continuous start,
  until it comes within ``goal_radius`` of a goal node. A cell is a box of one spacing around
  its node; the interpolated field has no normal component on straight walls (ghost values),
  but at a convex obstacle corner linear interpolation mixes in the flow that passes the
  corner and would cut up to half a cell into the corner box. There the step *slides*: the
  components that would enter the box are dropped, as a wall constraint would do (the count
  is ``info["slides"]``). If less than a quarter step is left (a corner pins the
  streamline, or the directions within one step oppose each other where flow meets a wall),
  the streamline goes straight to the node the discrete descent takes from the nearest node
  and resumes the field there (``info["descent_hops"]``). The border of a grid is a wall too.
  A general :class:`~planners.Graph` has no cells and no border; there a position is free
  when its nearest node is free and it lies within that node's *reach*, the largest span of
  the node's connections (:func:`streamline`), so the region beyond the outermost nodes and
  a hole without nodes are walls. A hop there goes to the nearest node first and then along
  connections; if the field has carried the streamline back to no lower than where the last
  hop ended, the hop follows the rest of the discrete descent to the goal. So hops cannot go
  round in circles, and a streamline that gets pinned again and again ends on the descent.

Both return a :class:`Path` with a status: ``"reached"``, ``"unreachable"`` (the map says
plant and goal are disconnected), ``"stuck"`` (a node without a strictly lower neighbour: a
local minimum, which a correct map never has), ``"collision"`` (a streamline entered a cell
that is blocked or cut off), ``"stalled"`` (the field vanished, e.g. in a dead-end pocket with
no flow, or it pushes straight into a wall) or ``"max_length"``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._baselines import _wrap_delta, edge_lengths, path_length
from ._graph import check_real
from ._grid import cell_box
from ._sources import FREE_SOURCE, node_weights

__all__ = ["Path", "descent_path", "descent_successors", "streamline"]


@dataclass(eq=False)
class Path:
    """A path on a graph.

    Attributes
    ----------
    positions : ndarray of shape (n_points, dim)
        The points of the path, start first. On a periodic axis of a grid they lie in the
        grid's range (cell boxes from ``origin - spacing / 2``, one period long), so where
        the path crosses the seam two consecutive points are about a period apart
        (:func:`planners.plot_path` breaks the line there when given the grid).
    nodes : ndarray of int, shape (n_points,) or None
        Node indices of a discrete path (None for a streamline).
    status : str
        See the module docstring.
    message : str
    length : float
        Euclidean length (seams of periodic axes wrapped).
    method : str
        ``"descent"`` or ``"streamline"``.
    """

    positions: np.ndarray = field(repr=False)
    nodes: np.ndarray | None = field(repr=False)
    status: str
    message: str
    length: float
    method: str
    info: dict = field(default_factory=dict)

    @property
    def reached(self):
        """True when the path ends at the goal."""
        return self.status == "reached"

    @property
    def n_steps(self):
        return max(len(self.positions) - 1, 0)

    def cells(self, graph):
        """Grid cells (n_points, dim) of a discrete path on a :class:`~planners.GridGraph`."""
        if self.nodes is None:
            return graph.locate(self.positions, clip=True)
        return graph.cell(self.nodes) if self.nodes.size else np.zeros((0, graph.dim), np.int64)

    def plot(self, ax=None, **kwargs):
        """Draw the path (see :func:`planners.plot_path`)."""
        from ._plotting import plot_path

        return plot_path(self, ax=ax, **kwargs)


def _map_parts(graph, result, goal):
    """Activity, live mask and goal mask of a result (or a bare map with explicit goal)."""
    if hasattr(result, "activity"):
        activity = np.asarray(result.activity, dtype=float)
        live = np.asarray(result.reached, dtype=bool)
        reachable = bool(result.reachable)
        sink = np.asarray(result.sink) if goal is None else None
    else:
        activity = np.asarray(result, dtype=float).reshape(-1)
        live = np.isfinite(activity)
        reachable = True
        sink = None
    if activity.shape != (graph.n_nodes,):
        raise ValueError(f"activity must have shape ({graph.n_nodes},), got {activity.shape}")
    if sink is None:
        if goal is None:
            raise ValueError("goal is required with a bare activity map")
        sink = node_weights(goal, graph.n_nodes, "goal")
    goal_mask = (sink > 0) & live
    return activity, live, goal_mask, reachable


def descent_successors(graph, activity, live, goal_mask, tolerance):
    """Steepest-descent successor of every node, ndarray of int64 (n_nodes,); -1 for none.

    A trusting kernel: ``activity`` (n_nodes,), masks (n_nodes,) bool, ``tolerance`` an
    absolute activity drop. Goal nodes and nodes without a live neighbour lower by more than
    ``tolerance`` get -1. Ties go to the lower node index.
    """
    edges = np.asarray(graph.edges)
    lengths = edge_lengths(graph)
    both = live[edges[:, 0]] & live[edges[:, 1]]
    i, j, length = edges[both, 0], edges[both, 1], lengths[both]
    drop = activity[i] - activity[j]
    tail = np.concatenate([i, j])
    head = np.concatenate([j, i])
    drop = np.concatenate([drop, -drop])
    slope = drop / np.concatenate([length, length])
    ok = (drop > tolerance) & ~goal_mask[tail]
    tail, head, slope = tail[ok], head[ok], slope[ok]
    order = np.lexsort((head, -slope, tail))
    tail, head = tail[order], head[order]
    first = np.ones(tail.size, dtype=bool)
    first[1:] = tail[1:] != tail[:-1]
    successor = np.full(graph.n_nodes, -1, dtype=np.int64)
    successor[tail[first]] = head[first]
    return successor


def _start_node(graph, result, start, live):
    if start is None:
        source = getattr(result, "source", None)
        if source is None or not np.any(np.asarray(source) > 0):
            raise ValueError("start is required (the result does not record a plant)")
        if getattr(result, "info", {}).get("source") == FREE_SOURCE:
            raise ValueError("start is required: the inflow is spread over every free node "
                             "(source='free'), so there is no plant to start from")
        return int(np.argmax(source))
    if isinstance(start, bool | np.bool_) or not isinstance(start, int | np.integer):
        raise TypeError(f"start must be a node index (int), got {type(start).__name__}")
    if not 0 <= int(start) < graph.n_nodes:
        raise ValueError(f"start must be in [0, {graph.n_nodes}), got {int(start)}")
    blocked = getattr(result, "blocked", None)
    if blocked is not None and blocked[int(start)]:
        raise ValueError(f"start node {int(start)} lies in an obstacle")
    return int(start)


def descent_path(graph, result, start=None, *, goal=None, tolerance=0.0, successors=None):
    """Discrete steepest descent on the node graph.

    Parameters
    ----------
    graph : Graph or GridGraph
    result : ActivityResult or ndarray of shape (n_nodes,)
        The map. With a bare array, ``goal`` must be given and every finite node counts as free.
    start : int, optional
        Start node; default the plant node of largest weight.
    goal : int, sequence of int or weights, optional
        Goal nodes; default the result's sink.
    tolerance : float, default 0.0
        A neighbour counts as lower when its activity is lower by more than
        ``tolerance * (max - min)`` of the map on live nodes, ``0 <= tolerance < 1``. The
        steepest step is taken, so round-off in current-free plateaus does not divert the
        walk; 0 is the natural choice.
    successors : ndarray of int64, optional
        Precomputed :func:`descent_successors` (reuse for many starts).

    Returns
    -------
    Path
    """
    tolerance = check_real(tolerance, "tolerance")
    if not 0.0 <= tolerance < 1.0:  # NaN fails too
        raise ValueError(f"tolerance must be in [0, 1), got {tolerance!r}")
    activity, live, goal_mask, reachable = _map_parts(graph, result, goal)
    positions = np.asarray(graph.positions, dtype=float)
    if not reachable:
        # An unreachable result carries no plant weight: the path is empty without a start.
        nodes = np.zeros(0, dtype=np.int64)
        if start is not None:
            nodes = np.array([_start_node(graph, result, start, live)])
        return Path(positions[nodes], nodes, "unreachable",
                    "plant and goal are in different components of free space", np.inf, "descent")
    start = _start_node(graph, result, start, live)
    if not live[start]:
        return Path(positions[[start]], np.array([start]), "unreachable",
                    "start is cut off from the goal", np.inf, "descent")
    if successors is None:
        span = float(np.ptp(activity[live])) if live.any() else 0.0
        successors = descent_successors(graph, activity, live, goal_mask, tolerance * span)
    nodes = [start]
    node = start
    for _ in range(graph.n_nodes):
        if goal_mask[node]:
            break
        node = int(successors[node])
        if node < 0:
            break
        nodes.append(node)
    nodes = np.asarray(nodes, dtype=np.int64)
    end = int(nodes[-1])
    if goal_mask[end]:
        status, message = "reached", f"reached goal node {end} in {len(nodes) - 1} steps"
    else:
        status, message = "stuck", f"node {end} has no strictly lower free neighbour"
    return Path(positions[nodes], nodes, status, message, path_length(graph, nodes), "descent")


def _sum_of_squares(vector):
    """``|v|^2`` of a small vector, the squares summed in axis order from 0.0.

    Not ``np.linalg.norm`` or ``einsum``: they sum in an order (and with fused multiply-adds)
    that depends on the machine, and the compiled integrator must repeat the reference exactly.
    """
    total = 0.0
    for x in vector.tolist():
        total += x * x
    return total


def _norm(vector):
    return math.sqrt(_sum_of_squares(vector))


def _slide(move, is_free):
    """The move with some components zeroed, largest first, that ``is_free`` accepts."""
    dim = move.size
    options = []
    for mask in range(1, 2**dim):
        keep = np.array([(mask >> k) & 1 for k in range(dim)], dtype=bool)
        options.append(np.where(keep, move, 0.0))
    options.sort(key=lambda m: -_norm(m))  # stable: ties stay in mask order
    for option in options:
        if is_free(option):
            return option
    return np.zeros_like(move)


def _nearest_node(graph):
    """Nearest node of a grid: positions (k, dim) -> node indices (k,)."""
    shape = np.asarray(graph.shape, dtype=np.int64)
    origin, spacing = np.asarray(graph.origin), np.asarray(graph.spacing)
    periodic = np.asarray(graph.periodic, dtype=bool)
    strides = _strides(shape)

    def nearest(q):  # GridGraph.locate(clip=True) + index, without the checks
        t = np.rint((q - origin) / spacing)
        # reduced (fmod: exact) or clipped before the cast, which is undefined at |t| >= 2**63
        # (a probe a huge step away): the kernel's _nearest
        cell = np.where(periodic, np.fmod(t, shape), np.clip(t, 0, shape - 1)).astype(np.int64)
        return np.where(periodic, np.mod(cell, shape), cell) @ strides

    return nearest


def _node_reach(graph, tree=None):
    """Reach of every node of a general graph: how far its part of the domain extends.

    A connection counts with its *span* ``min(|x_i - x_j|, 2 d_ij)``, ``d_ij`` the distance
    from its midpoint to the nearest node: its full length when no other node lies in the
    ball on it as diameter (a Gabriel edge, whose points are all nearest to one of its two
    ends), less when it passes close to another node. A node's reach is the largest span of
    its connections (0 without any).

    Parameters
    ----------
    graph : Graph
    tree : scipy.spatial.cKDTree, optional
        A k-d tree of ``graph.positions`` (built when not given).

    Returns
    -------
    ndarray of shape (n_nodes,)
    """
    positions = np.asarray(graph.positions, dtype=float)
    if tree is None:
        from scipy.spatial import cKDTree

        tree = cKDTree(positions)
    edges = np.asarray(graph.edges)
    reach = np.zeros(graph.n_nodes)
    if edges.size == 0:
        return reach
    midpoints = 0.5 * (positions[edges[:, 0]] + positions[edges[:, 1]])
    span = np.minimum(edge_lengths(graph), 2.0 * tree.query(midpoints)[0])
    np.maximum.at(reach, edges[:, 0], span)
    np.maximum.at(reach, edges[:, 1], span)
    return reach


def _graph_domain(graph, free, tree):
    """Nearest-node function and free test of a general graph (see :func:`streamline`);
    ``tree``: a k-d tree of its node positions (the speed field's).

    Why this reach: half the longest connection would leave holes inside the graph (the
    corners of a square lattice's cells lie 0.71 spacings from their nodes; of random
    Delaunay graphs in the unit square 3-4 % would be outside), the longest connection
    itself lets the domain bulge out along the long slivers of a convex hull (0.3 and more
    beyond the square); the span keeps the length of connections that own the space around
    them and drops the slivers (a random Delaunay graph: 0.1 % of the inside is left out,
    the domain reaches on average 1.5 median edges beyond the outermost nodes).
    """
    reach = _node_reach(graph, tree)

    def nearest(q):
        return tree.query(q)[1]

    def is_free(q):
        distance, node = tree.query(q)
        return bool(free[node]) and distance <= reach[node]

    return nearest, is_free


def _wrapped(x, low, period):
    """One coordinate ``x`` into ``[low, low + period)`` in O(1): the compiled kernel's
    ``_wrapped``, operation for operation (``np.fmod`` is exact in both)."""
    top = low + period
    if low <= x < top:
        return x
    shifted = x + period if x < low else x - period  # one period out: as it always was
    if low <= shifted < top:
        return shifted
    # farther out: by fmod, not a loop of additions (1e20 - 30 == 1e20)
    r = np.fmod(np.fmod(x, period) - np.fmod(low, period), period)
    if r < 0.0:
        r += period
    x = low + r
    return low if x >= top else x  # rounded up onto the seam, which is low


def _wrap_position(q, periodic, low, period):
    """A position into ``[low, low + period)`` on the periodic axes, in place: the
    compiled kernel's ``_wrap_position``."""
    for i in np.flatnonzero(periodic):
        q[i] = _wrapped(float(q[i]), float(low[i]), float(period[i]))


def _strides(shape):
    return np.array([int(np.prod(shape[k + 1 :])) for k in range(len(shape))], dtype=np.int64)


@dataclass(eq=False)
class _Streamline:
    """A checked streamline problem: what both integrators start from."""

    field: object
    start: np.ndarray
    free: np.ndarray  # (n_nodes,) bool: cells a streamline may enter
    step: float
    goal_radius: float
    max_length: float
    max_steps: int
    stall_speed: float  # stop when |raw field| <= this
    goal_positions: np.ndarray  # (n_goals, dim)
    successors: np.ndarray | None  # descent successors (n_nodes,), None without a result
    is_free: object  # position (dim,) -> bool
    nearest: object  # positions (k, dim) -> nodes (k,)
    wrap: object  # position (dim,) -> None: into the periodic range in place (grids)
    activity: np.ndarray | None = None  # the map (n_nodes,), None without a result
    graph_hops: bool = False  # general graph: hops go by the nearest node, along connections


def streamline(
    field,
    start,
    *,
    result=None,
    goal=None,
    step=None,
    goal_radius=None,
    max_length=None,
    stall_tolerance=None,
):
    """Integrate a streamline of a speed field from a continuous start to the goal.

    Parameters
    ----------
    field : SpeedField
    start : array_like of shape (dim,)
        Start position (e.g. the plant's node position), finite; on a periodic axis of a grid
        it is wrapped into the grid however far out it is.
    result : ActivityResult, optional
        The map the field came from; its ``reached`` mask tells which cells are free (default:
        the field's non-blocked nodes) and its sink the goal nodes.
    goal : int or sequence of int, optional
        Goal nodes (default: the result's sink; without a result the node nearest the field's
        goal position).
    step : float, optional
        Arc-length step of RK4; default a quarter of the grid spacing (or of the median edge).
        At most ``sqrt(max float / (36 dim))`` (2.2e153 in 2-D), where a move's squared length
        would overflow.
    goal_radius : float, optional
        Stop when this close to a goal node; default two steps.
    max_length : float, optional
        Give up after this arc length; default twice the number of free nodes times the
        spacing (longer than any path that visits each node once).
    stall_tolerance : float, optional
        Stop as "stalled" when the raw field is below this fraction of its largest node value;
        default the field's ``eps``.

    Returns
    -------
    Path
        ``info`` counts the wall ``"slides"`` and the ``"descent_hops"``.

    Notes
    -----
    On a grid (multilinear interpolation) the whole integration is one compiled call
    (:func:`planners._streamline_kernels.streamline_kernel`), bit-identical to the Python
    loop that integrates on general graphs (inverse-distance interpolation).

    The domain of a general :class:`~planners.Graph` (a learned one, with nodes anywhere):
    a position ``q`` is free when its nearest node ``i`` is free and
    ``|q - x_i| <= reach_i``. The reach of a node is the largest *span* of its connections,
    ``min(|x_i - x_j|, 2 d_ij)`` with ``d_ij`` the distance from the connection's midpoint to
    the nearest node: the full length of a connection that no other node comes closer to
    than its ends do (all its points are then nearest to one of its ends), less for one that
    passes close by another node, like the long slivers along the convex hull of a
    Delaunay triangulation. The domain thus covers the inside of the graph and reaches
    beyond its outermost nodes by their reach (1.5 median connections on average on random
    Delaunay graphs); it does not bridge a hole wider than the reach of the nodes round it,
    unless connections span the hole. Positions beyond the
    reach are walls, handled by slides and descent hops as on a grid; a descent hop runs
    along connections between free nodes, which count as free too. ``start`` must be free.
    """
    problem = _prepare_streamline(field, start, result, goal, step, goal_radius, max_length,
                                  stall_tolerance)
    if isinstance(problem, Path):
        return problem
    if field.interpolation == "multilinear":
        return _integrate_compiled(problem)
    return _integrate_python(problem)


def _streamline_reference(
    field,
    start,
    *,
    result=None,
    goal=None,
    step=None,
    goal_radius=None,
    max_length=None,
    stall_tolerance=None,
):
    """:func:`streamline` with the Python loop on every graph: the compiled kernel's twin."""
    problem = _prepare_streamline(field, start, result, goal, step, goal_radius, max_length,
                                  stall_tolerance)
    return problem if isinstance(problem, Path) else _integrate_python(problem)


def _prepare_streamline(field, start, result, goal, step, goal_radius, max_length,
                        stall_tolerance):
    """Check the arguments, fill in the defaults; a :class:`Path` when there is nothing to do."""
    graph = field.graph
    start = np.array(start, dtype=float).reshape(-1)  # a copy: wrapped in place below
    if start.shape != (graph.dim,) or not np.isfinite(start).all():
        raise ValueError(f"start must be a finite position of shape ({graph.dim},)")
    if result is not None and not result.reachable:
        return Path(start[None], None, "unreachable",
                    "plant and goal are in different components of free space", np.inf,
                    "streamline")
    free = field.live if result is None else np.asarray(result.reached, dtype=bool)
    is_grid = hasattr(graph, "shape") and hasattr(graph, "axis_conductance")
    spacing = float(np.min(graph.spacing)) if is_grid else float(np.median(edge_lengths(graph)))
    step = 0.25 * spacing if step is None else check_real(step, "step")
    goal_radius = 2.0 * step if goal_radius is None else check_real(goal_radius, "goal_radius")
    if max_length is None:
        max_length = 2.0 * spacing * max(int(free.sum()), 1)
    max_length = check_real(max_length, "max_length")
    stall = field.eps if stall_tolerance is None else check_real(stall_tolerance,
                                                                 "stall_tolerance")
    if not all(np.isfinite(x) and x > 0 for x in (step, goal_radius, max_length)):
        raise ValueError("step, goal_radius and max_length must be finite and positive, got "
                         f"{step!r}, {goal_radius!r}, {max_length!r}")
    if not (np.isfinite(stall) and stall >= 0):
        raise ValueError(f"stall_tolerance must be finite and >= 0, got {stall!r}")
    # a move's length is summed from its squares, and RK4 scales a sum of up to 6 unit
    # vectors by the step: beyond this both could overflow (inf lengths, positions, cells)
    largest = math.sqrt(np.finfo(float).max / (36.0 * graph.dim))
    if step > largest:
        raise ValueError(f"step must be at most {largest:.3g} (the squared length of a move "
                         f"must be finite), got {step!r}")
    if goal is not None:
        goal = np.flatnonzero(node_weights(goal, graph.n_nodes, "goal"))
    elif result is not None:
        goal = np.flatnonzero(np.asarray(result.sink) > 0)
    if is_grid:
        nearest = _nearest_node(graph)
        low, high, period = cell_box(graph)  # the kernel's too (_integrate_compiled)
        bounded = ~np.asarray(graph.periodic, dtype=bool)

        def is_free(q):
            if np.any(bounded & ((q < low) | (q > high))):
                return False
            return bool(free[int(nearest(q[None])[0])])

        def wrap(q):
            _wrap_position(q, ~bounded, low, period)

        wrap(start)
    else:
        nearest, is_free = _graph_domain(graph, free, field.node_tree())

        def wrap(q):
            pass
    if goal is None:
        goal = np.atleast_1d(nearest(field.goal_position[None]))
    goal_positions = np.asarray(graph.positions, dtype=float)[np.atleast_1d(goal)]
    if not is_free(start):
        raise ValueError("start lies in an obstacle (or in a cell cut off from the goal, or "
                         "beyond the reach of its nearest node of a general graph)")
    successors = None
    if result is not None:
        goal_mask = np.zeros(graph.n_nodes, dtype=bool)
        goal_mask[np.atleast_1d(goal)] = True
        successors = descent_successors(graph, np.asarray(result.activity, dtype=float), free,
                                        goal_mask, 0.0)
    return _Streamline(
        field=field,
        start=start,
        free=free,
        step=step,
        goal_radius=goal_radius,
        max_length=max_length,
        # moves can be shorter than a step; capped where the count passes int64 (it then
        # never binds: the walk ends at the goal, a stall or max_length first)
        max_steps=int(min(4.0 * max_length / step, 2.0**62)) + 10,
        stall_speed=stall * field.velocity_scale,
        goal_positions=goal_positions,
        successors=successors,
        is_free=is_free,
        nearest=nearest,
        wrap=wrap,
        activity=None if result is None else np.asarray(result.activity, dtype=float),
        graph_hops=not is_grid,
    )


def _streamline_path(points, code, q, length, problem, slides, hops):
    """The :class:`Path` of an integration that ended with status ``code`` at ``q``."""
    from . import _streamline_kernels as k

    where = np.round(q, 3).tolist()
    message = {
        k.REACHED: f"reached the goal after arc length {length:.4g}",
        k.MAX_LENGTH: f"no goal within arc length {problem.max_length:g}",
        k.STALLED_FIELD: f"the field vanishes at {where}",
        k.STALLED_WALL: f"the field pushes into a wall at {where}",
        k.COLLISION: f"a descent hop would enter a wall at {where}",
    }[code]
    return Path(np.asarray(points), None, k.STATUS[code], message, length, "streamline",
                {"slides": int(slides), "descent_hops": int(hops)})


def _normalisation_floor(field):
    # SpeedField._normalise: V / sqrt(|V|^2 + (eps V_max)^2), kept finite where V = 0
    return max((field.eps * field.velocity_scale) ** 2, np.finfo(float).tiny)


def _integrate_python(problem):
    """RK4 with slides and descent hops, one Python step at a time (any graph)."""
    from . import _streamline_kernels as k

    field = problem.field
    graph = field.graph
    step, is_free, nearest = problem.step, problem.is_free, problem.nearest
    successors = problem.successors
    goal_positions = problem.goal_positions
    floor = _normalisation_floor(field)

    def raw(q):
        return field._raw_points(q[None])[0]

    def direction(q):
        # SpeedField._normalise, with |V|^2 summed in axis order (see _sum_of_squares)
        v = raw(q)
        return v / math.sqrt(_sum_of_squares(v) + floor)

    points = [problem.start.copy()]
    q = problem.start.copy()
    length = 0.0
    code = k.MAX_LENGTH
    slides = hops = steps_taken = 0
    hop_route = []  # nodes a committed hop still has to visit, in order
    along = False  # the hop's current leg runs along a connection (general graphs)
    hop_floor = math.inf  # activity of the node the last hop ended on (general graphs)
    positions = np.asarray(graph.positions, dtype=float)
    while length < problem.max_length:
        delta = _wrap_delta(graph, goal_positions - q)
        squares = 0.0 + delta[:, 0] * delta[:, 0]  # axis order, as _norm
        for axis in range(1, graph.dim):
            squares = squares + delta[:, axis] * delta[:, axis]
        gap = np.sqrt(squares)
        if gap.min() <= problem.goal_radius:
            points.append(goal_positions[np.argmin(gap)].copy())
            length += float(gap.min())
            code = k.REACHED
            break
        if _norm(raw(q)) <= problem.stall_speed:
            code = k.STALLED_FIELD
            break
        if hop_route:
            # Finish a committed hop to a descent node before trusting the field again.
            toward = _wrap_delta(graph, (positions[hop_route[0]] - q)[None])[0]
            distance = _norm(toward)
            move = toward if distance <= step else step * toward / distance
            checked = not along  # a connection between free nodes is free
            if distance <= step:
                hop_route.pop(0)
                along = problem.graph_hops  # the next leg joins a node to the next
            if checked and not is_free(q + move):  # cannot happen on a grid; be safe
                code = k.COLLISION
                break
            q = q + move
            problem.wrap(q)
            length += _norm(move)
            points.append(q.copy())
            steps_taken += 1
            if steps_taken > problem.max_steps:
                break
            continue
        k1 = direction(q)
        k2 = direction(q + 0.5 * step * k1)
        k3 = direction(q + 0.5 * step * k2)
        k4 = direction(q + step * k3)
        move = step * (k1 + 2 * k2 + 2 * k3 + k4) / 6.0
        if not is_free(q + move):
            # Slide: keep the largest part of the move (some components dropped) that stays
            # in free cells.
            move = _slide(move, lambda m, q=q: is_free(q + m))
            slides += 1
        checked = True
        if _norm(move) < 0.25 * step and successors is not None:
            # Pinned: a wall took most of the move, or the interpolated directions oppose each
            # other within one step (flow meeting a wall face). Head for the node the discrete
            # descent takes from the nearest node (the interneurons' own choice); on a general
            # graph by way of the nearest node itself (_graph_hop).
            node = int(nearest(q[None])[0])
            if problem.graph_hops:
                route, along, hop_floor = _graph_hop(problem, q, node, hop_floor)
            else:
                route = [int(successors[node] if successors[node] >= 0 else node)]
            toward = _wrap_delta(graph, (positions[route[0]] - q)[None])[0]
            distance = _norm(toward)
            if distance > 1e-3 * step:
                move = min(step, distance) * toward / distance
                hops += 1
                checked = not along
                hop_route = route if distance > step else route[1:]
                if distance <= step:
                    along = problem.graph_hops
        if _norm(move) < 1e-3 * step or (checked and not is_free(q + move)):
            code = k.STALLED_WALL
            break
        steps_taken += 1
        if steps_taken > problem.max_steps:
            break
        q = q + move
        problem.wrap(q)
        length += _norm(move)
        points.append(q.copy())
    return _streamline_path(points, code, q, length, problem, slides, hops)


def _graph_hop(problem, q, node, floor):
    """Route of a descent hop on a general graph that is pinned at ``q`` near ``node``.

    Returns the nodes to visit, whether the first leg already runs along a connection, and
    the activity of the route's last node (the next hop's ``floor``). The route goes first to
    the nearest node: the segment from ``q`` to it lies in the node's (convex) Voronoi cell
    and its reach, so it is free; then along the connection to the node's descent successor.
    When that successor is no lower than where the last hop ended (the field has carried the
    streamline back uphill, or round in a circle), the route is the rest of the discrete
    descent from the nearest node instead. Each hop thus ends lower than the one before or
    on the goal (or a node without a lower neighbour), so pinned streamlines cannot cycle.
    """
    successors, activity = problem.successors, problem.activity
    target = int(successors[node]) if successors[node] >= 0 else node
    if activity[target] < floor:
        route = [node, target] if target != node else [node]
    else:
        route = [node]
        for _ in range(len(successors)):
            if successors[route[-1]] < 0:
                break
            route.append(int(successors[route[-1]]))
    positions = problem.field.graph.positions
    along = len(route) > 1 and _norm(positions[node] - q) <= 1e-3 * problem.step
    if along:
        route = route[1:]  # already on the node: start on the connection
    return route, along, float(activity[route[-1]])


def _integrate_compiled(problem):
    """The same integration in one call of the compiled kernel (grids, multilinear field)."""
    from ._streamline_kernels import streamline_kernel

    field = problem.field
    graph = field.graph
    shape, origin, spacing, periodic = field._grid_arrays
    low, high, period = cell_box(graph)  # period: also that of _wrap_delta
    grid = (shape, origin, spacing, periodic, _strides(shape), low, high, period)
    hops = problem.successors is not None
    successors = problem.successors if hops else np.full(graph.n_nodes, -1, dtype=np.int64)
    descent = (
        np.ascontiguousarray(problem.free, dtype=np.bool_),
        np.ascontiguousarray(successors, dtype=np.int64),
        np.ascontiguousarray(graph.positions, dtype=float),
    )
    settings = (
        problem.step,
        problem.goal_radius,
        problem.max_length,
        _normalisation_floor(field),
        problem.stall_speed,
        problem.max_steps,
        min(problem.max_steps + 3, 4096),  # first buffer rows; it doubles when full
        hops,
    )
    points, code, slides, n_hops, length, q = streamline_kernel(
        problem.start.copy(), grid, field._interpolated,
        np.ascontiguousarray(problem.goal_positions), descent, settings)
    return _streamline_path(points, code, q, length, problem, slides, n_hops)
