"""Occupancy: the plant, the goal and obstacles mapped onto the nodes of the geometry layer.

* A point object (plant, goal) occupies one node or several with graded weights (coarse coding,
  Section 4: "more than one discretization point might be occupied by an object ... smoother
  control signals"): :func:`occupy_point`.
* An obstacle occupies every node whose Voronoi cell it touches: :func:`occupy_obstacle`.
  Then no free node's cell meets the obstacle, so no path through free cells can cross it, and
  a thin wall cannot be slipped through between two nodes.

The guarantee of :func:`occupy_obstacle` (no false negatives) and how it is obtained
---------------------------------------------------------------------------------------
Let S be the obstacle, Vor(i) the Voronoi cell of node i and D(y) = min_j |y - n_j| the
distance to the nearest node (1-Lipschitz). If Vor(i) meets S then either n_i ∈ S (tested
exactly with ``shape.contains``) or, Vor(i) being convex and so connected, Vor(i) meets the
boundary ∂S. The boundary is sampled by points P with covering radius ρ (every point of ∂S is
within ρ of a sample; ρ is exact for the face grids used for boxes and, through the
non-expansive radial projection of the cube's faces, for balls). If y ∈ ∂S ∩ Vor(i) and
|p - y| ≤ ρ then |n_i - p| ≤ D(y) + ρ ≤ D(p) + 2ρ. Marking every node with
|n_i - p| ≤ D(p) + 2ρ + 2c for some sample p therefore marks every node whose cell meets S,
and, with the clearance ``c >= 0``, every node whose cell comes within c of S: every point of
a free node's cell is then at distance >= c from S (the same argument with |y - z| < c).
The test is conservative: it may also mark nodes whose cells pass within about 2ρ + 2c of S.

For a :class:`Region` given by a ``contains(points)`` callable, the shape is known only
through a grid of spacing h over its bounding box: the guarantee holds for the pixelated set
S_h (the union of grid cells whose centre is inside), with ρ the half-diagonal of a cell.
Features of S thinner than h may be missed; choose ``resolution`` accordingly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._geometry import GeometryLayer, _check_points, _check_positive_float

__all__ = ["Ball", "Box", "Region", "as_shape", "occupy_obstacle", "occupy_obstacles",
           "occupy_point"]


def _vector(value, name, dim=None):
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{name} must be a 1-D vector, got shape {arr.shape}")
    if dim is not None and arr.size != dim:
        raise ValueError(f"{name} must have {dim} entries, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def _face_grid(lower, upper, spacing):
    """Points on the boundary of the box [lower, upper] with covering radius <= spacing.

    Each face gets a grid with at most ``spacing * 2 / sqrt(dim - 1)`` between neighbours
    (endpoints included), so every face point is within ``spacing`` of a sample.
    """
    dim = lower.size
    if dim == 1:
        return np.array([[lower[0]], [upper[0]]])
    step = 2.0 * spacing / np.sqrt(dim - 1)
    axes = [np.linspace(lower[a], upper[a], max(2, int(np.ceil((upper[a] - lower[a]) / step))
                                                + 1)) for a in range(dim)]
    faces = []
    for a in range(dim):
        others = [axes[b] for b in range(dim) if b != a]
        mesh = np.stack(np.meshgrid(*others, indexing="ij"), axis=-1).reshape(-1, dim - 1)
        for value in (lower[a], upper[a]):
            pts = np.insert(mesh, a, value, axis=1)
            faces.append(pts)
    return np.unique(np.concatenate(faces), axis=0)


@dataclass(frozen=True, eq=False)
class Box:
    """Axis-aligned box obstacle ``lower <= x <= upper`` (closed)."""

    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self):
        lower = _vector(self.lower, "lower")
        upper = _vector(self.upper, "upper", lower.size)
        if np.any(upper < lower):
            raise ValueError("Box needs lower <= upper on every axis")
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)

    @property
    def dim(self):
        return self.lower.size

    def contains(self, points):
        """Bool array of shape (N,): the points (N, dim) inside the closed box."""
        p = np.atleast_2d(points)
        return np.all((p >= self.lower) & (p <= self.upper), axis=1)

    def distance(self, points):
        """Exact signed distance (N,): positive outside, negative inside."""
        p = np.atleast_2d(points)
        below = self.lower - p
        above = p - self.upper
        outside = np.linalg.norm(np.maximum(np.maximum(below, above), 0.0), axis=1)
        inside = np.minimum(np.max(np.maximum(below, above), axis=1), 0.0)
        return outside + inside

    def boundary_samples(self, spacing):
        """(points on ∂S, covering radius ρ <= spacing)."""
        return _face_grid(self.lower, self.upper, spacing), float(spacing)

    def bounds(self):
        return self.lower.copy(), self.upper.copy()


@dataclass(frozen=True, eq=False)
class Ball:
    """Closed ball (a disc in 2-D, a sphere in 3-D) obstacle ``|x - center| <= radius``."""

    center: np.ndarray
    radius: float

    def __post_init__(self):
        center = _vector(self.center, "center")
        radius = _check_positive_float(self.radius, "radius", allow_zero=True)
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "radius", radius)

    @property
    def dim(self):
        return self.center.size

    def contains(self, points):
        p = np.atleast_2d(points)
        return np.linalg.norm(p - self.center, axis=1) <= self.radius

    def distance(self, points):
        """Exact signed distance (N,): positive outside, negative inside."""
        p = np.atleast_2d(points)
        return np.linalg.norm(p - self.center, axis=1) - self.radius

    def boundary_samples(self, spacing):
        """Radial projection of the faces of the enclosing cube onto the sphere.

        The projection of points outside the ball onto it is the metric projection onto a
        convex set, hence non-expansive: the covering radius of the sphere is at most that of
        the cube's face grid.
        """
        if self.radius == 0:
            return self.center[None, :].copy(), 0.0
        r = self.radius
        cube = _face_grid(self.center - r, self.center + r, spacing)
        d = cube - self.center
        return self.center + r * d / np.linalg.norm(d, axis=1, keepdims=True), float(spacing)

    def bounds(self):
        return self.center - self.radius, self.center + self.radius


@dataclass(frozen=True, eq=False)
class Region:
    """An obstacle known through ``contains(points) -> bool (N,)`` inside ``[lower, upper]``.

    ``resolution`` is the grid spacing h at which it is sampled (see the module docstring for
    the guarantee: exact for the pixelated set, thin features below h may be missed).
    """

    contains_function: object
    lower: np.ndarray
    upper: np.ndarray
    resolution: float

    def __post_init__(self):
        if not callable(self.contains_function):
            raise TypeError("Region needs a callable contains(points)")
        lower = _vector(self.lower, "lower")
        upper = _vector(self.upper, "upper", lower.size)
        if np.any(upper <= lower):
            raise ValueError("Region needs lower < upper on every axis")
        h = _check_positive_float(self.resolution, "resolution")
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)
        object.__setattr__(self, "resolution", h)

    @property
    def dim(self):
        return self.lower.size

    def _grid(self):
        h = self.resolution
        axes = [np.arange(lo + h / 2, hi, h) for lo, hi in zip(self.lower, self.upper,
                                                               strict=True)]
        n = int(np.prod([a.size for a in axes]))
        if n > 20_000_000:
            raise ValueError(f"Region grid of {n} points is too large; raise resolution")
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, self.dim)

    def contains(self, points):
        p = np.atleast_2d(np.asarray(points, dtype=float))
        inside = np.asarray(self.contains_function(p), dtype=bool).reshape(-1)
        if inside.shape != (p.shape[0],):
            raise ValueError("contains(points) must return one bool per point")
        box = np.all((p >= self.lower) & (p <= self.upper), axis=1)
        return inside & box

    def boundary_samples(self, spacing=None):
        """All grid centres inside (covering the pixelated set), ρ = half-diagonal of a cell."""
        g = self._grid()
        return g[self.contains(g)], 0.5 * self.resolution * np.sqrt(self.dim)

    def bounds(self):
        return self.lower.copy(), self.upper.copy()


def as_shape(shape):
    """Accept a shape object, or a ``("box", lower, upper)`` / ``("ball", center, radius)``
    tuple; return the shape object."""
    if isinstance(shape, (Box, Ball, Region)):
        return shape
    if isinstance(shape, tuple) and shape and isinstance(shape[0], str):
        kind = shape[0].lower()
        if kind == "box" and len(shape) == 3:
            return Box(shape[1], shape[2])
        if kind in ("ball", "disc", "disk", "sphere") and len(shape) == 3:
            return Ball(shape[1], shape[2])
    if all(hasattr(shape, a) for a in ("contains", "boundary_samples", "dim")):
        return shape  # a user's own shape class
    raise TypeError("shape must be a Box, Ball, Region (or ('box', lower, upper) / "
                    f"('ball', center, radius)), got {type(shape).__name__}")


def _nodes_of(layer_or_nodes):
    if isinstance(layer_or_nodes, GeometryLayer):
        layer_or_nodes._check_fitted()
        return layer_or_nodes.nodes_
    return _check_points(layer_or_nodes, "nodes")


def occupy_point(layer_or_nodes, x, k=1, width=None):
    """Occupancy of the nodes by a point object at ``x`` (coarse coding).

    Parameters
    ----------
    layer_or_nodes : GeometryLayer or ndarray of shape (n_nodes, dim)
    x : array-like of shape (dim,)
    k : int, default 1
        Number of nodes the object occupies (1: only the winner).
    width : float, optional
        Gaussian width of the coarse code; see :meth:`GeometryLayer.soft_assign` (weights are
        continuous in ``x``).

    Returns
    -------
    ndarray of shape (n_nodes,)
        Non-negative weights summing to 1, non-zero on at most ``k`` nodes.
    """
    if isinstance(layer_or_nodes, GeometryLayer):
        layer = layer_or_nodes
    else:
        nodes = _nodes_of(layer_or_nodes)
        layer = _FrozenLayer(nodes)
    dim = layer.nodes_.shape[1]
    x = _check_points(np.asarray(x, dtype=float).reshape(1, -1) if np.ndim(x) == 1 else x,
                      "x", dim=dim)
    if x.shape[0] != 1:
        raise ValueError(f"x must be one point of shape ({dim},), got {x.shape}")
    idx, w = layer.soft_assign(x, k=k, width=width)
    out = np.zeros(layer.nodes_.shape[0])
    np.add.at(out, idx[0], w[0])
    return out


class _FrozenLayer(GeometryLayer):
    """A GeometryLayer view of fixed nodes (for queries on a plain node array)."""

    def __init__(self, nodes):
        super().__init__(n_nodes=nodes.shape[0])
        self.nodes_ = np.ascontiguousarray(nodes, dtype=np.float64)
        self.n_features_in_ = nodes.shape[1]
        self._grid = None


def occupy_obstacle(nodes, shape, *, clearance=0.0, spacing=None):
    """Nodes occupied by an obstacle: every node whose Voronoi cell the obstacle touches.

    Parameters
    ----------
    nodes : ndarray of shape (n_nodes, dim) or GeometryLayer
    shape : Box, Ball, Region, or a tuple ``("box", lower, upper)`` / ``("ball", c, r)``
    clearance : float, default 0
        Also occupy nodes whose cells come within this distance of the obstacle (so every
        point of a free node's cell keeps at least this distance from it).
    spacing : float, optional
        Covering radius ρ of the boundary samples; default a tenth of the median distance
        between neighbouring nodes (ρ only affects how many extra nodes are marked, never
        the guarantee).

    Returns
    -------
    ndarray of bool, shape (n_nodes,)
        ``True`` for occupied nodes. Guarantee (module docstring): every node whose cell
        meets the obstacle (within ``clearance``) is marked; some nodes whose cells pass within
        about 2ρ + 2·clearance of it may be marked too.
    """
    from scipy.spatial import cKDTree

    nodes = _nodes_of(nodes)
    shape = as_shape(shape)
    if shape.dim != nodes.shape[1]:
        raise ValueError(f"shape has dimension {shape.dim} but nodes have {nodes.shape[1]}")
    clearance = _check_positive_float(clearance, "clearance", allow_zero=True)
    tree = cKDTree(nodes)
    if spacing is None:
        spacing = 0.1 * _median_spacing(nodes, tree)
    else:
        spacing = _check_positive_float(spacing, "spacing")
    mask = np.asarray(shape.contains(nodes), dtype=bool).copy()
    samples, rho = shape.boundary_samples(spacing)
    if len(samples) == 0:
        return mask
    nearest, _ = tree.query(samples, k=1)
    radii = nearest + 2.0 * rho + 2.0 * clearance
    # a tiny relative slack so that exact ties (a sample on a Voronoi facet) are kept
    radii = radii * (1.0 + 1e-12) + 1e-15
    hits = tree.query_ball_point(samples, r=radii, return_sorted=False)
    flat = np.fromiter((j for h in hits for j in h), dtype=np.int64)
    mask[flat] = True
    return mask


def _median_spacing(nodes, tree=None):
    """Median distance from a node to its nearest other node."""
    if nodes.shape[0] < 2:
        return 1.0
    if tree is None:
        from scipy.spatial import cKDTree

        tree = cKDTree(nodes)
    d, _ = tree.query(nodes, k=2)
    s = float(np.median(d[:, 1]))
    return s if s > 0 else float(np.max(d[:, 1])) or 1.0


def occupy_obstacles(nodes, shapes, *, clearance=0.0, spacing=None):
    """Union of :func:`occupy_obstacle` over several shapes, bool (n_nodes,)."""
    nodes = _nodes_of(nodes)
    mask = np.zeros(nodes.shape[0], dtype=bool)
    for s in shapes:
        mask |= occupy_obstacle(nodes, s, clearance=clearance, spacing=spacing)
    return mask

