"""Planning on the learned graph: occupancy → activity spreading → interneurons → path.

:class:`NetworkPlanner` puts the plant (unit inflow), the goal (unit outflow) and obstacles
(blocked nodes) on the nodes of a trained :class:`~pda_net.GeometryLayer`, spreads activity
along the learned lateral connections with the equilibrium solvers of :mod:`planners`
(through one :class:`planners.OnlinePlanner`, re-solving from the previous map when something
moves; changing obstacles needs no retraining), and reads the speed field off the
interneurons.

:meth:`NetworkPlanner.follow` integrates that speed field from a continuous start. Why the path
is safe and why it arrives:

* Safety. Obstacles occupy every node whose Voronoi cell comes within ``clearance`` c > 0 of
  them (:func:`~pda_net.occupy_obstacle`), so every point of a free node's cell is at least c
  from every obstacle. Every vertex of the path is checked to lie in a free cell (its winner is
  free), and consecutive vertices are at most ``step`` h < 2c apart, so every point of every
  segment is within h/2 of a vertex: its distance to the obstacles is at least c − h/2 > 0.
* Arrival. The continuous integration is watched: when a step would leave the free cells, or
  the activity of the winner has not decreased for ``patience`` steps, the follower makes one
  certified discrete move (to the current winner's node, then along a lateral connection to a
  lower free neighbour, through points that all lie in free cells; a connection whose straight
  segment crosses another cell is routed through a point of the common Voronoi facet, found by
  a small linear programme). After ``max_fallbacks`` such moves it stays discrete. The
  equilibrium map has no local minimum off the goal (every free node except the goal nodes has
  a strictly lower neighbour), and a breadth-first route over the free graph finishes from a
  goal node other than the goal's winner, so the follower reaches the goal whenever the free
  graph connects the start's winner to the goal's winner.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from ._geometry import GeometryLayer, _check_points, _check_positive_float, _check_positive_int
from ._interneurons import Interneurons
from ._lateral import LateralConnections
from ._occupancy import _median_spacing, as_shape, occupy_obstacle

__all__ = ["FollowResult", "NetworkPlanner"]


@dataclass(eq=False)
class FollowResult:
    """A path integrated along the network's speed field.

    Attributes
    ----------
    path : ndarray of shape (n_points, dim)
        Polyline from the start; consecutive points at most ``step`` apart.
    status : str
        "reached", "unreachable" (the free graph does not connect start and goal),
        "blocked" (no certified move exists: the graph connects but every route leaves the free
        cells) or "max_steps".
    message : str
    n_steps : int
        Continuous integration steps taken.
    n_fallback_moves : int
        Certified discrete moves (node to node) taken.
    step : float
    """

    path: np.ndarray
    status: str
    message: str
    n_steps: int
    n_fallback_moves: int
    step: float
    winners: np.ndarray = field(repr=False, default=None)

    @property
    def reached(self):
        return self.status == "reached"

    @property
    def length(self):
        """Euclidean length of the polyline."""
        return float(np.linalg.norm(np.diff(self.path, axis=0), axis=1).sum())

    def plot(self, ax=None, **kwargs):
        from ._plotting_geometry import plot_path

        return plot_path(self, ax=ax, **kwargs)


class NetworkPlanner:
    """Plan by activity spreading on a learned graph and follow the interneurons' speed field.

    Parameters
    ----------
    layer : GeometryLayer (fitted)
    lateral_or_graph : LateralConnections, planners.Graph or ndarray of shape (m, 2)
        The learned lateral connections (or a graph over ``layer.nodes_``).
    plant_k, goal_k : int, default 3 and 1
        Nodes occupied by the plant and by the goal (coarse coding).
    width : float, optional
        Gaussian width of the coarse code (see :meth:`GeometryLayer.soft_assign`).
    clearance : float, optional
        Obstacles also occupy nodes whose cells come within this distance; default 0.15 of
        the median node spacing. Must be > 0 for the path-safety argument (module docstring).
    speed : float, default 1.0
        Magnitude of :meth:`speed_field` (away from the goal).
    slow_radius : float, optional
        Within this distance of the goal the speed falls linearly to 0 (for SDS arrival).
    method, rtol, boundary : passed to :func:`planners.solve_activity`.
    inflow : {"plant", "free"}, default "plant"
        Where the unit inflow enters: the plant's nodes (the paper), or spread over every free
        node (``planners.solve_activity(source="free")``, beyond the paper): one map for every
        start, which a plant move does not change, so :meth:`replan` needs only the goal and
        :meth:`follow` any free start.
    """

    def __init__(self, layer, lateral_or_graph, *, plant_k=3, goal_k=1, width=None,
                 clearance=None, speed=1.0, slow_radius=None, method="auto", rtol=1e-8,
                 boundary="neumann", inflow="plant"):
        import planners

        if not isinstance(layer, GeometryLayer):
            raise TypeError(f"layer must be a GeometryLayer, got {type(layer).__name__}")
        layer._check_fitted()
        self.layer = layer
        nodes = layer.nodes_
        if isinstance(lateral_or_graph, LateralConnections):
            graph = lateral_or_graph.to_graph(nodes)
        elif isinstance(lateral_or_graph, planners.Graph):
            graph = lateral_or_graph
            if graph.n_nodes != nodes.shape[0]:
                raise ValueError(f"graph has {graph.n_nodes} nodes, layer has {nodes.shape[0]}")
        else:
            graph = planners.Graph(nodes, lateral_or_graph)
        self.graph = graph
        self.plant_k = _check_positive_int(plant_k, "plant_k")
        self.goal_k = _check_positive_int(goal_k, "goal_k")
        self.width = None if width is None else _check_positive_float(width, "width")
        self.spacing = _median_spacing(nodes)
        self.clearance = (0.15 * self.spacing if clearance is None
                          else _check_positive_float(clearance, "clearance", allow_zero=True))
        self.speed = _check_positive_float(speed, "speed")
        self.slow_radius = (None if slow_radius is None
                            else _check_positive_float(slow_radius, "slow_radius"))
        self.method = method
        self.rtol = rtol
        self.boundary = boundary
        if inflow not in ("plant", "free"):
            raise ValueError(f"inflow must be 'plant' or 'free', got {inflow!r}")
        self.inflow = inflow
        self.interneurons = Interneurons(layer, graph.edges)
        self.blocked = np.zeros(nodes.shape[0], dtype=bool)
        self.obstacles = []
        self.plant = None
        self.goal = None
        self.result_ = None
        self._online = None
        self._facet_cache = {}

    # ------------------------------------------------------------------ occupancy
    def _point(self, x, name):
        return _check_points(np.asarray(x, dtype=float).reshape(1, -1), name,
                             dim=self.layer.n_features_in_)[0]

    def set_plant(self, x):
        """Put the plant at ``x`` (shape (dim,))."""
        self.plant = self._point(x, "plant")
        return self

    def set_goal(self, x):
        """Put the goal at ``x`` (shape (dim,))."""
        self.goal = self._point(x, "goal")
        return self

    def set_obstacles(self, shapes):
        """Replace the obstacles (Box, Ball, Region or tuples, see :func:`as_shape`)."""
        shapes = [as_shape(s) for s in shapes]
        mask = np.zeros(self.layer.nodes_.shape[0], dtype=bool)
        for s in shapes:
            mask |= occupy_obstacle(self.layer, s, clearance=self.clearance)
        self.obstacles = shapes
        self.blocked = mask
        self._facet_cache = {}
        return self

    def set_blocked(self, mask):
        """Block nodes directly (bool (n_nodes,)); forgets the obstacle shapes."""
        mask = np.asarray(mask)
        if mask.shape != (self.layer.nodes_.shape[0],) or mask.dtype != np.bool_:
            raise ValueError(f"mask must be bool of shape ({self.layer.nodes_.shape[0]},)")
        self.blocked = mask.copy()
        self.obstacles = []
        return self

    def _weights(self, x, k, name):
        idx, w = self.layer.soft_assign(x[None, :], k=min(k, self.layer.nodes_.shape[0]),
                                        width=self.width)
        idx, w = idx[0], w[0]
        if self.blocked[idx[0]]:
            raise ValueError(f"{name} at {x.tolist()} lies in the cell of an obstacle node")
        w = np.where(self.blocked[idx], 0.0, w)
        out = np.zeros(self.layer.nodes_.shape[0])
        np.add.at(out, idx, w)
        return out / out.sum()

    # ------------------------------------------------------------------ spreading
    def replan(self, max_cycles=None, time_budget=None):
        """Re-form the equilibrium activity map, warm-started from the last one.

        Uses one :class:`planners.OnlinePlanner` for the life of the planner, so the solver's
        set-up is reused while the obstacles stay put and only the plant or goal moves.

        Parameters
        ----------
        max_cycles : int, optional
            At most this many solver iterations (a partial update for on-line use: the next
            call continues from it).
        time_budget : float, optional
            Seconds for this update.

        Returns
        -------
        planners.ActivityResult
        """
        import planners

        if self.goal is None or (self.plant is None and self.inflow == "plant"):
            raise ValueError("set_plant and set_goal before replan")
        if self.inflow == "free":
            source = "free"  # every free node of this replan's obstacles
        else:
            source = self._weights(self.plant, self.plant_k, "plant")
        sink = self._weights(self.goal, self.goal_k, "goal")
        if self._online is None:
            self._online = planners.OnlinePlanner(self.graph, method=self.method,
                                                  rtol=self.rtol, boundary=self.boundary)
        self._online.set_source(source)
        self._online.set_sink(sink)
        self._online.set_blocked(self.blocked)
        self.result_ = self._online.update(max_cycles=max_cycles, time_budget=time_budget)
        self._free = self.result_.reached & ~self.result_.blocked
        return self.result_

    def _require_result(self):
        if self.result_ is None:
            self.replan()
        return self.result_

    def speed_field(self, q):
        """The network's speed field v(q) (interneurons of the nodes q occupies).

        Parameters
        ----------
        q : array-like of shape (dim,) or (N, dim)

        Returns
        -------
        ndarray of shape (dim,) or (N, dim)
            Length ``speed`` (tapered within ``slow_radius`` of the goal), 0 where all occupied
            interneurons are silent. Usable directly as an SDS speed field ``v(q)``.
        """
        res = self._require_result()
        v = self.interneurons.speed_at(q, res.activity, blocked=~self._free, k=self.plant_k,
                                       width=self.width, speed=self.speed)
        if self.slow_radius is not None:
            qq = np.atleast_2d(np.asarray(q, dtype=float))
            scale = np.minimum(1.0, np.linalg.norm(qq - self.goal, axis=1) / self.slow_radius)
            v = v * (scale[0] if np.ndim(q) == 1 else scale[:, None])
        return v

    # ------------------------------------------------------------------ following
    def _winner(self, q):
        return int(self.layer.nearest(q[None, :], 1)[0][0, 0])

    def _segment(self, a, b, h):
        """Points from a (excluded) to b (included), at most h apart."""
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / h)))
        t = np.arange(1, n + 1)[:, None] / n
        return a + t * (b - a)

    def _all_free(self, points):
        w = self.layer.predict(points)
        return bool(np.all(self._free[w]))

    def _facet_point(self, i, j):
        """A point on the common Voronoi facet of nodes i and j (inside both closed cells),
        maximising its slack to the other cells; None if the facet is empty."""
        key = (min(i, j), max(i, j))
        if key in self._facet_cache:
            return self._facet_cache[key]
        from scipy.optimize import linprog

        nodes = self.layer.nodes_
        ni, nj = nodes[i], nodes[j]
        mid = 0.5 * (ni + nj)
        length = float(np.linalg.norm(nj - ni))
        dim = nodes.shape[1]
        radius = (2.0 * np.sqrt(dim) + 1.0) * length
        others, _ = self.layer.nearest(mid[None, :], min(nodes.shape[0], 64))
        others = [k for k in others[0] if k not in (i, j)
                  and np.linalg.norm(nodes[k] - mid) <= radius]
        point = None
        if others:
            nk = nodes[others]
            diff = nk - ni
            a_ub = np.hstack([2.0 * diff, np.linalg.norm(diff, axis=1)[:, None]])
            b_ub = (nk**2).sum(axis=1) - (ni**2).sum()
            a_eq = np.hstack([2.0 * (nj - ni), [0.0]])[None, :]
            b_eq = [float((nj**2).sum() - (ni**2).sum())]
            bounds = [(m - length, m + length) for m in mid] + [(None, length)]
            c = np.zeros(dim + 1)
            c[-1] = -1.0
            sol = linprog(c, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq, bounds=bounds,
                          method="highs")
            if sol.status == 0 and sol.x[-1] > 0:
                point = sol.x[:dim]
        else:
            point = mid
        self._facet_cache[key] = point
        return point

    def _route(self, i, j, h):
        """Certified points from node i to node j (all in free cells), or None."""
        nodes = self.layer.nodes_
        pts = self._segment(nodes[i], nodes[j], h)
        if self._all_free(pts):
            return pts
        f = self._facet_point(i, j)
        if f is None:
            return None
        pts = np.vstack([self._segment(nodes[i], f, h), self._segment(f, nodes[j], h)])
        return pts if self._all_free(pts) else None

    def _neighbours(self, i):
        s = self.interneurons
        return s.dst[s.indptr[i]:s.indptr[i + 1]]

    def _descend(self, i, h):
        """(next node, points) of one certified move to a lower free neighbour, or None."""
        a = self.result_.activity
        nbrs = [j for j in self._neighbours(i) if self._free[j] and a[j] < a[i]]
        for j in sorted(nbrs, key=lambda j: (a[j], j)):
            pts = self._route(i, j, h)
            if pts is not None:
                return j, pts
        return None

    def _bfs_route(self, i, goal, h):
        """Certified points along a breadth-first route i → goal over the free graph."""
        bad = set()
        for _ in range(64):
            parent = {i: -1}
            queue = deque([i])
            while queue and goal not in parent:
                u = queue.popleft()
                for v in self._neighbours(u):
                    v = int(v)
                    if self._free[v] and v not in parent and (min(u, v), max(u, v)) not in bad:
                        parent[v] = u
                        queue.append(v)
            if goal not in parent:
                return None
            chain = [goal]
            while parent[chain[-1]] >= 0:
                chain.append(parent[chain[-1]])
            chain.reverse()
            pieces = []
            for u, v in zip(chain[:-1], chain[1:], strict=True):
                pts = self._route(u, v, h)
                if pts is None:
                    bad.add((min(u, v), max(u, v)))
                    break
                pieces.append(pts)
            else:
                return np.vstack(pieces) if pieces else np.zeros((0, self.graph.dim))
        return None

    def follow(self, x0=None, *, step=None, max_steps=None, patience=None, max_fallbacks=8):
        """Integrate the speed field from ``x0`` (default: the plant) to the goal.

        Parameters
        ----------
        x0 : array-like of shape (dim,), optional
        step : float, optional
            Integration step h; default ``min(0.25 * spacing, clearance)``: h < 2c is what the
            safety argument needs, and h = c keeps every path point at least c/2 from obstacles.
        max_steps : int, optional
            Cap on continuous steps; default ``50 * n_nodes``.
        patience : int, optional
            Continuous steps without a decrease of the winner's activity before a certified
            discrete move; default ``int(4 * spacing / step) + 4``.
        max_fallbacks : int, default 8
            After this many discrete moves the follower stays discrete (guaranteed progress).

        Returns
        -------
        FollowResult
        """
        res = self._require_result()
        if x0 is None and self.plant is None:
            raise ValueError("follow needs x0 or set_plant (inflow='free' plans without a plant)")
        q = self.plant.copy() if x0 is None else self._point(x0, "x0")
        h = step
        if h is None:
            h = 0.25 * self.spacing
            if self.clearance > 0:
                h = min(h, self.clearance)
        h = _check_positive_float(h, "step")
        max_steps = (50 * self.layer.nodes_.shape[0] if max_steps is None
                     else _check_positive_int(max_steps, "max_steps"))
        patience = (int(4 * self.spacing / h) + 4 if patience is None
                    else _check_positive_int(patience, "patience"))
        path = [q]

        def done(status, message, n_steps, n_moves):
            pts = np.vstack(path)
            return FollowResult(path=pts, status=status, message=message, n_steps=n_steps,
                                n_fallback_moves=n_moves, step=h,
                                winners=self.layer.predict(pts))

        w = self._winner(q)
        if not res.reachable:
            return done("unreachable", "the free graph does not connect plant and goal", 0, 0)
        if not self._free[w]:
            if self.inflow == "free" and not self.blocked[w]:  # the map covers the goal's part
                return done("unreachable", "the free graph does not connect start and goal", 0,
                            0)
            raise ValueError("x0 lies in the cell of an obstacle node or of a node cut off from "
                             "the goal")
        goal_node = self._winner(self.goal)
        a = res.activity
        best = a[w]
        stall = 0
        n_steps = 0
        n_moves = 0
        discrete = False
        while n_steps < max_steps:
            w = self._winner(q)
            if w == goal_node:
                # q and the goal share the (convex, free) cell of the goal's winner
                path.extend(self._segment(q, self.goal, h))
                return done("reached", "", n_steps, n_moves)
            if not discrete:
                v = self.interneurons.speed_at(q, a, blocked=~self._free, k=self.plant_k,
                                               width=self.width, speed=1.0)
                if np.any(v != 0):
                    q_new = q + h * v
                    w_new = self._winner(q_new)
                    if self._free[w_new]:
                        q = q_new
                        path.append(q)
                        n_steps += 1
                        if a[w_new] < best:
                            best, stall = a[w_new], 0
                        else:
                            stall += 1
                        if stall <= patience:
                            continue
            # one certified discrete move from the current winner's node
            n_moves += 1
            if n_moves >= max_fallbacks:
                discrete = True
            # to the winner's node, inside its convex (free) cell
            node = self.layer.nodes_[w]
            to_node = self._segment(q, node, h) if np.any(q != node) else np.zeros((0, q.size))
            move = self._descend(w, h)
            if move is None:
                pts = self._bfs_route(w, goal_node, h)
                if pts is None:
                    return done("blocked", "no certified route through free cells", n_steps,
                                n_moves)
                path.extend(to_node)
                path.extend(pts)
                q = path[-1]
                continue
            j, pts = move
            path.extend(to_node)
            path.extend(pts)
            q = path[-1]
            best, stall = min(best, a[j]), 0
        return done("max_steps", f"stopped after {max_steps} steps", n_steps, n_moves)
