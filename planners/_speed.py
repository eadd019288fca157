"""The speed field ``v(q)`` read off an equilibrium activity map.

Interneurons sit on the lateral connections and sense activity differences (Section 4). The
one on the connection from node i to node j carries the outgoing flux
``f_ij = c_ij (a_i - a_j)``; the speed at node i is the sum of the interneurons' flux vectors,

    V_i = sum_j f_ij (x_j - x_i) / |x_j - x_i|,

i.e. each outgoing flux pointing along its connection. At the plant, where the map has its
maximum, every flux is outgoing and ``V`` is the net outflow direction (well defined and
non-zero unless the geometry is exactly symmetric about the plant), where a gradient taken
from a smooth interpolant of the map would vanish. Away from the plant, on a uniform grid
with spacing h and conductance c, ``V_i = -2 c h ∇a + O(h^3)`` (the centred difference).
No flux crosses a wall (a blocked neighbour has no connection: the Neumann condition), so
next to an obstacle ``V`` is made of the remaining connections only and never points into it
through the missing one.

Between nodes the field is interpolated:

* on a :class:`~planners.GridGraph`, multilinearly from the 2^d surrounding cells; periodic
  axes wrap. Blocked cells next to free ones
  carry *ghost* values, the standard finite-volume treatment of a Neumann wall: the mirror
  image of the free neighbour's vector, with the component normal to the wall reversed
  (averaged over the free axis neighbours; zero with none). The interpolated normal component
  then vanishes exactly on the wall face, half-way between a free and a blocked cell centre,
  and points back out beyond it, so streamlines cannot cross a straight wall. The grid's
  border (a joint limit in configuration space) is a one-way wall: beyond the last cell
  centre of a non-periodic axis an outward normal component runs linearly to its negation
  one cell out (zero on the border face, half a cell out) and holds it, an inward one and
  the tangential ones hold the border value. So the field never pushes a point that
  overshot the border further out (with every border value held, the SDS arm of the
  configuration-space demo drifted 0.28 rad past its θ2 limit and swung round out there);
* on a general :class:`~planners.Graph`, by inverse-distance weighting of the ``k`` nearest
  nodes (``k = dim + 1`` by default; ``k = 1`` is the winner-takes-all readout of the
  discretising layer, piecewise constant).

The raw vector then passes through a speed profile: ``"unit"`` (constant speed
``max_speed`` along the field's direction), ``"arrive"`` (constant, then slowing linearly to
zero within ``slow_radius`` of the goal, so that tracking ends at rest on the goal; within
``capture_radius`` of it, by default one grid spacing, the field blends linearly into the
linear field towards the goal's weighted centre, because the flux runs *through* the goal's
cells, not into their centre: without it, following the field of a goal between cell
centres ended 0.086-0.13 cells off in 2-D, and the configuration-space arm 0.15 rad off) or
``"raw"`` (the flux vector itself, scaled so that its largest node value is ``max_speed``), or
any callable ``profile(distance_to_goal) -> speed``. Normalising uses
``V / sqrt(|V|^2 + (eps V_max)^2)``, which is smooth where ``V`` vanishes.
"""

from __future__ import annotations

import numpy as np

from ._baselines import _wrap_delta, as_node_mask, edge_lengths
from ._graph import check_real
from ._jit import njit

__all__ = ["SpeedField", "speed_field", "node_velocity", "SPEED_PROFILES"]


def _unit(distance, max_speed, slow_radius):
    return np.full_like(distance, max_speed)


def _arrive(distance, max_speed, slow_radius):
    return max_speed * np.minimum(1.0, distance / slow_radius)


#: Speed profiles by name: ``f(distance_to_goal, max_speed, slow_radius) -> speed``.
SPEED_PROFILES = {"unit": _unit, "arrive": _arrive}


def node_velocity(graph, result, blocked=None):
    """Interneuron speed vectors ``V_i = sum_j f_ij u_ij`` at every node.

    Parameters
    ----------
    graph : Graph or GridGraph
    result : ActivityResult or ndarray of shape (n_nodes,)
        With a solver result, the fluxes are its :meth:`~planners.ActivityResult.edge_flux`
        (so the Dirichlet variant's flux off clamped obstacles is included) and nodes outside
        ``result.reached`` get ``V = 0``. A bare activity map is read with the Neumann rule:
        edges touching a blocked node carry nothing.
    blocked : ndarray of bool, shape (n_nodes,) or the grid's shape, optional
        Only for a bare activity map.

    Returns
    -------
    ndarray of shape (n_nodes, dim)
        Zero at blocked nodes and nodes cut off from the plant and goal.
    """
    is_grid = hasattr(graph, "shape") and hasattr(graph, "axis_conductance")
    if hasattr(result, "activity"):
        activity = np.asarray(result.activity, dtype=float)
        live = np.asarray(result.reached, dtype=bool)
        if not result.reachable:
            return np.zeros((graph.n_nodes, graph.dim))
        if is_grid and result.boundary == "neumann":
            return _grid_velocity(graph, activity, ~live)
        return _flux_velocity(graph, result.edge_flux(), live)
    blocked = as_node_mask(graph, blocked)
    activity = np.asarray(result, dtype=float).reshape(-1)
    if activity.shape != (graph.n_nodes,):
        raise ValueError(f"activity must have shape ({graph.n_nodes},), got {activity.shape}")
    absent = blocked | ~np.isfinite(activity)
    if is_grid:
        return _grid_velocity(graph, activity, absent)
    return _graph_velocity(graph, activity, absent)


def _graph_velocity(graph, activity, absent):
    """Edge-list version for a bare map (Neumann rule); the NumPy twin of the grid version."""
    edges = np.asarray(graph.edges)
    a = np.where(absent, 0.0, activity)
    flux = np.asarray(graph.conductance, dtype=float) * (a[edges[:, 0]] - a[edges[:, 1]])
    flux[absent[edges[:, 0]] | absent[edges[:, 1]]] = 0.0
    return _flux_velocity(graph, flux, ~absent)


def _flux_velocity(graph, flux, live):
    """Sum of edge flux vectors at both ends of every edge; zero at nodes not ``live``."""
    edges = np.asarray(graph.edges)
    i, j = edges[:, 0], edges[:, 1]
    positions = np.asarray(graph.positions, dtype=float)
    delta = _wrap_delta(graph, positions[j] - positions[i])
    unit = delta / np.linalg.norm(delta, axis=1, keepdims=True)
    velocity = np.zeros((graph.n_nodes, graph.dim))
    for axis in range(graph.dim):
        # f_ij u_ij at i, and f_ji u_ji = (-f_ij)(-u_ij) = f_ij u_ij at j.
        contribution = flux * unit[:, axis]
        velocity[:, axis] = np.bincount(i, contribution, graph.n_nodes) + np.bincount(
            j, contribution, graph.n_nodes
        )
    velocity[~live] = 0.0
    return velocity


def _grid_velocity(graph, activity, absent):
    """Structured version on a grid: shifts along each axis instead of an edge list."""
    shape = tuple(graph.shape)
    a = np.where(absent, 0.0, activity).reshape(shape)
    present = ~absent.reshape(shape)
    velocity = np.zeros(shape + (len(shape),))
    for axis, (c, periodic) in enumerate(zip(graph.axis_conductance, graph.periodic, strict=True)):
        if shape[axis] == 1:
            continue
        if periodic:
            a_next, p_next = np.roll(a, -1, axis), np.roll(present, -1, axis)
            a_prev, p_prev = np.roll(a, 1, axis), np.roll(present, 1, axis)
        else:
            a_next, p_next = _shift(a, -1, axis, 0.0), _shift(present, -1, axis, False)
            a_prev, p_prev = _shift(a, 1, axis, 0.0), _shift(present, 1, axis, False)
        forward = np.where(present & p_next, c * (a - a_next), 0.0)  # flux towards +axis
        backward = np.where(present & p_prev, c * (a - a_prev), 0.0)  # flux towards -axis
        velocity[..., axis] = forward - backward
    return velocity.reshape(-1, len(shape))


def _shift(array, step, axis, fill):
    """``np.roll`` without wrap-around: entries shifted in from the border are ``fill``."""
    out = np.full_like(array, fill)
    source = [slice(None)] * array.ndim
    target = [slice(None)] * array.ndim
    if step > 0:
        source[axis], target[axis] = slice(0, -step), slice(step, None)
    else:
        source[axis], target[axis] = slice(-step, None), slice(0, step)
    out[tuple(target)] = array[tuple(source)]
    return out


def ghost_velocity(graph, velocity, absent):
    """Node vectors with Neumann ghost values in absent cells next to present ones (grids).

    Component by component: a wall cell with a present neighbour along axis k is a wall
    normal to k for component k, whose ghost is the *negated* mean of those neighbours'
    component k (it vanishes on the face between them); without one, component k is
    tangential there and copies the mean over the present neighbours along the other axes.

    Parameters
    ----------
    graph : GridGraph
    velocity : ndarray of shape (n_nodes, dim)
    absent : ndarray of bool, shape (n_nodes,)
        Cells that are walls (blocked, or cut off from the plant and the goal).

    Returns
    -------
    ndarray of shape (n_nodes, dim)
        ``velocity`` at present cells, ghosts at absent cells next to present ones, zero at
        the others.
    """
    shape = tuple(graph.shape)
    dim = len(shape)
    v = np.where(absent[:, None], 0.0, velocity).reshape(shape + (dim,))
    present = ~absent.reshape(shape)
    # Per axis: the sum of the present neighbours' vectors and their count.
    sums, counts = [], []
    for axis, periodic in enumerate(graph.periodic):
        total = np.zeros_like(v)
        count = np.zeros(shape)
        if shape[axis] > 1:
            for step in (-1, 1):
                if periodic:
                    m, p = np.roll(v, step, axis), np.roll(present, step, axis)
                else:
                    m, p = _shift(v, step, axis, 0.0), _shift(present, step, axis, False)
                total += m
                count += p
        sums.append(total)
        counts.append(count)
    out = v.copy()
    for k in range(dim):
        normal = ~present & (counts[k] > 0)
        out[..., k][normal] = -sums[k][..., k][normal] / counts[k][normal]
        others = [a for a in range(dim) if a != k]
        other_sum = sum((sums[a][..., k] for a in others), np.zeros(shape))
        other_count = sum((counts[a] for a in others), np.zeros(shape))
        tangential = ~present & (counts[k] == 0) & (other_count > 0)
        out[..., k][tangential] = other_sum[tangential] / other_count[tangential]
    return out.reshape(-1, dim)


class SpeedField:
    """A speed field ``v(q)`` over a graph, callable at any continuous position.

    Build it with :func:`speed_field`. See the module docstring for the definition.

    Attributes
    ----------
    graph : Graph or GridGraph
    node_velocity : ndarray of shape (n_nodes, dim)
        Raw interneuron flux vectors ``V_i``.
    blocked : ndarray of bool, shape (n_nodes,)
    live : ndarray of bool, shape (n_nodes,)
        Nodes that take part in spreading (the result's ``reached``; else the free nodes).
    goal_position : ndarray of shape (dim,)
        Weighted centre of the goal nodes (for the speed profile).
    profile, max_speed, slow_radius, capture_radius, eps, interpolation, k_neighbors
        The settings.
    """

    def __init__(
        self,
        graph,
        node_velocity,
        blocked,
        goal_position,
        *,
        profile="unit",
        max_speed=1.0,
        slow_radius=None,
        eps=1e-6,
        interpolation="auto",
        k_neighbors=None,
        live=None,
        capture_radius=0.0,
    ):
        self.graph = graph
        self.node_velocity = node_velocity
        self.blocked = blocked
        self.goal_position = goal_position
        self.profile = profile
        self.max_speed = float(max_speed)
        self.slow_radius = float(slow_radius)
        self.capture_radius = float(capture_radius)
        self.eps = float(eps)
        self.interpolation = interpolation
        self.k_neighbors = k_neighbors
        norms = np.linalg.norm(node_velocity, axis=1)
        self.velocity_scale = float(norms.max()) if norms.size else 0.0
        self._tree = None
        self._interpolated = node_velocity
        self.live = ~blocked if live is None else live
        if interpolation == "multilinear":
            self._interpolated = np.ascontiguousarray(
                ghost_velocity(graph, node_velocity, ~self.live)
            )
            self._grid_arrays = (
                np.asarray(graph.shape, dtype=np.int64),
                np.asarray(graph.origin, dtype=float),
                np.asarray(graph.spacing, dtype=float),
                np.asarray(graph.periodic, dtype=np.bool_),
            )

    # -- raw field ---------------------------------------------------------------------------
    def raw(self, q):
        """Interpolated raw flux vector at positions ``q`` (..., dim) -> (..., dim)."""
        q = self._check_points(q)
        return self._raw_points(q.reshape(-1, self.graph.dim)).reshape(q.shape)

    def direction(self, q):
        """Unit direction of the field (smoothly zero where the raw field vanishes)."""
        raw = self.raw(q)
        return self._normalise(raw)

    def __call__(self, q):
        """Speed vector ``v(q)``, ndarray of shape (..., dim), for positions (..., dim)."""
        raw = self.raw(q)
        if self.profile == "raw":
            if self.velocity_scale == 0.0:
                return np.zeros_like(raw)
            return raw * (self.max_speed / self.velocity_scale)
        q = np.asarray(q, dtype=float)
        return self._captured(q, self._normalise(raw) * self.speed(q)[..., None])

    def speed(self, q):
        """Speed magnitude the profile prescribes at positions (..., dim) -> (...)."""
        distance = self.distance_to_goal(q)
        if callable(self.profile):
            return np.asarray(self.profile(distance), dtype=float) * np.ones_like(distance)
        if self.profile == "raw":
            return np.linalg.norm(self(q), axis=-1)
        return SPEED_PROFILES[self.profile](distance, self.max_speed, self.slow_radius)

    def distance_to_goal(self, q):
        q = np.asarray(q, dtype=float)
        flat = q.reshape(-1, self.graph.dim)
        delta = _wrap_delta(self.graph, flat - self.goal_position)
        distance = np.linalg.norm(delta, axis=1).reshape(q.shape[:-1])
        return np.nan_to_num(distance, nan=np.inf)  # no goal (unreachable map): far away

    def at_nodes(self):
        """``v`` at the node positions, ndarray of shape (n_nodes, dim) (no interpolation)."""
        raw = self.node_velocity
        if self.profile == "raw":
            scale = self.max_speed / self.velocity_scale if self.velocity_scale else 0.0
            return raw * scale
        positions = np.asarray(self.graph.positions, dtype=float)
        return self._captured(positions, self._normalise(raw) * self.speed(positions)[:, None])

    def plot(self, ax=None, **kwargs):
        """Quiver plot of the field (see :func:`planners.plot_speed_field`)."""
        from ._plotting import plot_speed_field

        return plot_speed_field(self, ax=ax, **kwargs)

    # -- helpers -----------------------------------------------------------------------------
    def _captured(self, q, v):
        """``v`` blended, within ``capture_radius`` of the goal ("arrive" only), into the
        linear field ``speed(c) / c * (goal - q)`` (c the radius: the two agree in size at c),
        with the weight of ``v`` falling linearly to 0 at the goal."""
        c = self.capture_radius
        if self.profile != "arrive" or not c > 0:
            return v
        flat = q.reshape(-1, self.graph.dim)
        delta = -_wrap_delta(self.graph, flat - self.goal_position).reshape(q.shape)
        distance = np.linalg.norm(delta, axis=-1)
        inside = distance < c
        if not np.any(inside):
            return v
        gain = SPEED_PROFILES["arrive"](np.float64(c), self.max_speed, self.slow_radius) / c
        w = np.where(inside, distance / c, 1.0)[..., None]
        return w * v + (1.0 - w) * gain * delta

    def _normalise(self, raw):
        # The floor keeps the division finite where the raw field is exactly zero.
        floor = max((self.eps * self.velocity_scale) ** 2, np.finfo(float).tiny)
        norm = np.sqrt(np.einsum("...i,...i->...", raw, raw) + floor)
        return raw / norm[..., None]

    def _raw_points(self, flat):
        """Trusting :meth:`raw` for finite points (p, dim): the streamline inner loop."""
        if self.interpolation == "multilinear":
            out = np.empty((flat.shape[0], self.graph.dim))
            multilinear_kernel(self._interpolated, *self._grid_arrays, flat, out, True)
            return out
        return self._idw(flat)

    def _check_points(self, q):
        q = np.asarray(q, dtype=float)
        if q.ndim < 1 or q.shape[-1] != self.graph.dim:
            raise ValueError(f"q must have shape (..., {self.graph.dim}), got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError("q must be finite")
        return q

    def node_tree(self):
        """A k-d tree (``scipy.spatial.cKDTree``) of the graph's node positions, made once:
        the interpolation's and a streamline's nearest-node queries share it."""
        if self._tree is None:
            from scipy.spatial import cKDTree

            self._tree = cKDTree(np.asarray(self.graph.positions, dtype=float))
        return self._tree

    def _idw(self, points):
        k = min(self.k_neighbors or self.graph.dim + 1, self.graph.n_nodes)
        distance, index = self.node_tree().query(points, k=k)
        if k == 1:
            return self.node_velocity[index]
        # Inverse-distance weights; a point on a node takes that node's value exactly.
        weight = 1.0 / np.maximum(distance, 1e-12) ** 2
        weight /= weight.sum(axis=1, keepdims=True)
        return np.einsum("pk,pkd->pd", weight, self.node_velocity[index])


@njit(inline="always")
def multilinear_point(values, shape, origin, spacing, periodic, strides, q, lower, frac, out,
                      reflect):
    """Multilinear interpolation of ``values`` (n_nodes, m) at one point ``q`` (dim,); writes
    ``out`` (m,). ``strides`` are the C-order node strides; ``lower`` (int64) and ``frac``
    (float) are (dim,) scratch. Shared by :func:`multilinear_kernel` and the compiled
    streamline, which must interpolate operation for operation alike.

    ``reflect`` (vector values, m = dim): beyond the last cell centre of a non-periodic axis
    k the grid's border is a one-way wall. Where component k points out, it goes linearly
    to its negation one cell out (and holds that), so it vanishes on the border face, half a
    cell out, and points back in beyond it; where it points in, and for the other
    components, the border value is held. Without it every component holds the border
    value.
    """
    dim = q.shape[0]
    m = values.shape[1]
    for axis in range(dim):
        n = shape[axis]
        t = (q[axis] - origin[axis]) / spacing[axis]
        if periodic[axis]:
            base = np.floor(t)
            frac[axis] = t - base
            # fmod (exact) first: int() of |base| >= 2**63 (a probe a huge step out) is
            # undefined; the same cell as int(base) % n below that
            lower[axis] = int(np.fmod(base, n)) % n
        else:
            t = min(max(t, 0.0), n - 1.0)
            low = min(int(np.floor(t)), max(n - 2, 0))
            lower[axis] = low
            frac[axis] = t - low
    for j in range(m):
        out[j] = 0.0
    for corner in range(2**dim):
        weight = 1.0
        index = 0
        for axis in range(dim):
            bit = (corner >> axis) & 1
            cell = lower[axis] + bit
            if periodic[axis]:
                cell %= shape[axis]
            elif cell > shape[axis] - 1:
                cell = shape[axis] - 1
            weight *= frac[axis] if bit else 1.0 - frac[axis]
            index += cell * strides[axis]
        if weight != 0.0:
            for j in range(m):
                out[j] += weight * values[index, j]
    if reflect:
        for axis in range(min(dim, m)):
            if not periodic[axis]:
                t = (q[axis] - origin[axis]) / spacing[axis]
                if (t < 0.0 and out[axis] < 0.0) or (t > shape[axis] - 1.0 and out[axis] > 0.0):
                    beyond = max(-t, t - (shape[axis] - 1.0))
                    out[axis] *= 1.0 - 2.0 * min(beyond, 1.0)


@njit
def multilinear_kernel(values, shape, origin, spacing, periodic, points, out, reflect=False):
    """Multilinear interpolation on a C-order grid (the compiled twin of :func:`_multilinear`).

    ``values`` (n_nodes, m), ``shape``/``origin``/``spacing`` (dim,), ``periodic`` (dim,) bool,
    ``points`` (p, dim); writes ``out`` (p, m); ``reflect``: see :func:`multilinear_point`.
    Trusting: no checks.
    """
    dim = shape.shape[0]
    lower = np.empty(dim, dtype=np.int64)
    frac = np.empty(dim)
    strides = np.empty(dim, dtype=np.int64)
    stride = 1
    for axis in range(dim - 1, -1, -1):
        strides[axis] = stride
        stride *= shape[axis]
    for p in range(points.shape[0]):
        multilinear_point(values, shape, origin, spacing, periodic, strides, points[p], lower,
                          frac, out[p], reflect)


def _multilinear(graph, values, points, reflect=False):
    """Multilinear interpolation of node values (n_nodes, m) on a grid at points (p, dim).

    The NumPy twin of :func:`multilinear_kernel` (vectorised over points); ``reflect``: see
    :func:`multilinear_point`.
    """
    shape = np.asarray(graph.shape)
    dim = len(shape)
    t = (points - graph.origin) / graph.spacing
    periodic = np.asarray(graph.periodic, dtype=bool)
    lower = np.empty(t.shape, dtype=np.int64)
    frac = np.empty(t.shape)
    for axis in range(dim):
        n = int(shape[axis])
        if periodic[axis]:
            base = np.floor(t[:, axis])
            frac[:, axis] = t[:, axis] - base
            lower[:, axis] = np.mod(np.fmod(base, n).astype(np.int64), n)  # as the kernel
        else:
            # Outside the grid the border value is held.
            clipped = np.clip(t[:, axis], 0.0, n - 1.0)
            lower[:, axis] = np.minimum(np.floor(clipped), max(n - 2, 0)).astype(np.int64)
            frac[:, axis] = clipped - lower[:, axis]
    strides = np.array([int(np.prod(shape[axis + 1 :])) for axis in range(dim)])
    out = np.zeros((points.shape[0],) + values.shape[1:])
    for corner in range(2**dim):
        bits = [(corner >> axis) & 1 for axis in range(dim)]
        weight = np.ones(points.shape[0])
        index = np.zeros(points.shape[0], dtype=np.int64)
        for axis, bit in enumerate(bits):
            cell = lower[:, axis] + bit
            if periodic[axis]:
                cell %= shape[axis]
            else:
                cell = np.minimum(cell, shape[axis] - 1)
            weight *= frac[:, axis] if bit else 1.0 - frac[:, axis]
            index += cell * strides[axis]
        out += weight.reshape((-1,) + (1,) * (values.ndim - 1)) * values[index]
    if reflect:
        for axis in range(min(dim, out.shape[1])):
            if not periodic[axis]:
                ta, v = t[:, axis], out[:, axis]
                outward = ((ta < 0.0) & (v < 0.0)) | ((ta > shape[axis] - 1.0) & (v > 0.0))
                beyond = np.maximum(-ta, ta - (shape[axis] - 1.0))
                out[:, axis] = np.where(outward, v * (1.0 - 2.0 * np.minimum(beyond, 1.0)), v)
    return out


def _goal_weights(graph, goal, result):
    """Goal (sink) weights of unit total from an explicit spec or the solver's result."""
    from ._sources import node_weights

    if goal is None:
        goal = getattr(result, "sink", None)
        if goal is None:
            raise ValueError("goal is required (the result does not record its sink)")
        if not np.any(np.asarray(goal) > 0):  # an unreachable result has no goal weight
            return np.zeros(graph.n_nodes)
    return node_weights(goal, graph.n_nodes, "goal")


def speed_field(
    graph,
    result,
    *,
    goal=None,
    blocked=None,
    profile="unit",
    max_speed=1.0,
    slow_radius=None,
    capture_radius=None,
    interpolation="auto",
    k_neighbors=None,
    eps=1e-6,
):
    """The speed field of an equilibrium activity map.

    Parameters
    ----------
    graph : Graph or GridGraph
        The graph the map was computed on.
    result : ActivityResult or ndarray of shape (n_nodes,)
        The solver's result (its ``activity``, ``blocked`` and ``sink`` are used) or an
        activity map.
    goal : int, sequence of int or weights of shape (n_nodes,), optional
        The goal (sink) nodes; default: the result's sink.
    blocked : ndarray of bool, optional
        Obstacle mask; default: the result's.
    profile : {"unit", "arrive", "raw"} or callable, default "unit"
        Speed profile (module docstring); a callable maps distance to goal (...,) to speed.
    max_speed : float, default 1.0
        Cruise speed (units of position per unit time).
    slow_radius : float, optional
        Radius of the slow-down of ``"arrive"``; default 5 grid spacings (or 5 median edge
        lengths on a graph).
    capture_radius : float, optional
        Within this distance of the goal ``"arrive"`` blends into the linear field towards
        the goal's weighted centre (module docstring); default one grid spacing (one median
        edge length), at most ``slow_radius``; 0 turns it off.
    interpolation : {"auto", "multilinear", "idw"}, default "auto"
        ``"multilinear"`` needs a grid; ``"auto"`` picks it on grids and ``"idw"`` otherwise.
    k_neighbors : int, optional
        Nodes used by ``"idw"`` (default dim + 1; 1 is winner-takes-all).
    eps : float, default 1e-6
        Relative regularisation of the normalisation, finite and >= 0.

    Returns
    -------
    SpeedField
    """
    activity = getattr(result, "activity", result)
    activity = np.asarray(activity, dtype=float).reshape(-1)
    if activity.shape != (graph.n_nodes,):
        raise ValueError(f"activity must have shape ({graph.n_nodes},), got {activity.shape}")
    if blocked is None:
        blocked = getattr(result, "blocked", None)
    blocked = as_node_mask(graph, blocked)
    if not (callable(profile) or profile == "raw" or profile in SPEED_PROFILES):
        names = sorted([*SPEED_PROFILES, "raw"])
        raise ValueError(f"profile must be one of {names} or a callable, got {profile!r}")
    max_speed = check_real(max_speed, "max_speed")
    if not (np.isfinite(max_speed) and max_speed > 0):
        raise ValueError(f"max_speed must be positive, got {max_speed!r}")
    eps = check_real(eps, "eps")
    if not (np.isfinite(eps) and eps >= 0):
        raise ValueError(f"eps must be finite and >= 0, got {eps!r}")
    is_grid = hasattr(graph, "shape") and hasattr(graph, "axis_conductance")
    if interpolation == "auto":
        interpolation = "multilinear" if is_grid else "idw"
    if interpolation not in ("multilinear", "idw"):
        raise ValueError(
            f"interpolation must be 'auto', 'multilinear' or 'idw', got {interpolation!r}"
        )
    if interpolation == "multilinear" and not is_grid:
        raise ValueError("interpolation='multilinear' needs a GridGraph")
    if k_neighbors is not None and int(k_neighbors) < 1:
        raise ValueError(f"k_neighbors must be >= 1, got {k_neighbors!r}")
    if is_grid:
        step = float(np.min(graph.spacing))
    else:
        step = float(np.median(edge_lengths(graph))) if graph.n_edges else 1.0
    if slow_radius is None:
        slow_radius = 5.0 * step
    if not (np.isfinite(slow_radius) and slow_radius > 0):
        raise ValueError(f"slow_radius must be positive, got {slow_radius!r}")
    if capture_radius is None:
        capture_radius = min(step, slow_radius)
    if not (np.isfinite(capture_radius) and 0 <= capture_radius <= slow_radius):
        raise ValueError(
            f"capture_radius must be in [0, slow_radius = {slow_radius}], got {capture_radius!r}"
        )
    weights = _goal_weights(graph, goal, result)
    goal_position = _weighted_centre(graph, weights)
    velocity = node_velocity(graph, result if hasattr(result, "activity") else activity, blocked)
    return SpeedField(
        graph,
        velocity,
        blocked,
        goal_position,
        profile=profile,
        max_speed=max_speed,
        slow_radius=slow_radius,
        capture_radius=capture_radius,
        eps=eps,
        interpolation=interpolation,
        k_neighbors=k_neighbors,
        live=np.asarray(result.reached, dtype=bool) if hasattr(result, "reached") else None,
    )


def _weighted_centre(graph, weights):
    nodes = np.flatnonzero(weights)
    if nodes.size == 0:
        return np.full(graph.dim, np.nan)
    positions = np.asarray(graph.positions, dtype=float)[nodes]
    # Wrap around periodic seams relative to the heaviest node before averaging.
    anchor = positions[np.argmax(weights[nodes])]
    delta = _wrap_delta(graph, positions - anchor)
    return anchor + weights[nodes] @ delta / weights[nodes].sum()
