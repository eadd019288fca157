"""Configuration-space obstacles of the 3-joint arm.

Workspace obstacles (axis-aligned boxes, spheres, a floor ``z < z0``) are mapped to an
occupancy grid over the joint angles (θ1, θ2, θ3): a configuration is occupied when a point
sampled along either link, placed by the forward kinematics, lies inside an obstacle
(optionally inflated by the link radius). The grid is what the planner's geometry layer
discretises for the arm (Section 4: with the simplified inverse dynamics only the
configuration space, not its tangent bundle, is discretised).

The forward kinematics is a parameter, a vectorised callable ``theta (..., 3) -> (elbow (..., 3),
hand (..., 3))``; the default lazily uses ``sim.arm_forward_kinematics`` with
``sim.ArmParams.nominal()`` (base at the origin, z up, θ1 about z, θ2 the upper-arm elevation,
θ3 the *absolute* forearm elevation), so importing :mod:`planners` never imports :mod:`sim`.

Sampling points is exact for the sampled points only: between two samples a thin obstacle can
slip through. ``conservative=True`` inflates every obstacle by half the largest gap between
samples, which makes the result a superset of the exact (segment-swept) occupancy: any point
of a link lies within half a gap of a sample.

Each cell is checked at its centre only, so a configuration between centres can collide in
a cell marked free. ``cover_cells=True`` inflates by how far a link point can move within a
cell as well. With ``point_speed[k]`` a bound on any link point's speed per radian of joint
k, a configuration at most ``h_k`` (half a spacing) from the centre along each axis has every
link point within ``sum_k point_speed[k] h_k`` of its place at the centre (the mean value
theorem along the straight line between them; :func:`cell_margin`). For the nominal arm
(the default kinematics) the margin is tighter, :func:`nominal_arm_cell_margin`: θ1 turns
every point about the vertical at a radius of at most L1 + L2, perpendicular to the arm's
vertical plane, while θ2 and θ3 move points within that plane (θ2 moves the upper arm at
most L1 per radian and, θ3 being absolute, translates the forearm with the elbow; θ3 turns
the forearm about the elbow). The two parts are orthogonal at every configuration, so they
add in quadrature: ``hypot((L1 + L2) h1, L1 h2 + L2 h3)``, 0.71 of the plain sum on these
grids and attained to within 2 % at the worst cell corners (tested). With ``conservative``
as well, every configuration of a free cell keeps both links (segments) clear of the
obstacles inflated by ``link_radius``; the tests check it against an exact segment test at
random configurations. The margin is 0.175 m at 32^3, 0.117 m at 48^3 and 0.088 m at 64^3:
the arm demo's start and goal then lie inside the inflated obstacles at 32^3 (its quick
mode), not at 48^3 or 64^3, which is why that demo inflates by its own 12 cm instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._cspace_kernels import BALL, BOX, FLOOR, occupied_configurations

__all__ = ["Box", "Sphere", "Floor", "CSpaceMap", "cspace_occupancy", "arm_link_points",
           "cell_margin", "nominal_arm_cell_margin"]


@dataclass(frozen=True)
class Box:
    """Axis-aligned box ``lower <= p <= upper`` (metres)."""

    lower: tuple
    upper: tuple

    def __post_init__(self):
        lower = np.asarray(self.lower, dtype=float)
        upper = np.asarray(self.upper, dtype=float)
        if lower.shape != (3,) or upper.shape != (3,):
            raise ValueError("Box lower and upper must be 3-vectors")
        if not (np.isfinite(lower).all() and np.isfinite(upper).all()):
            raise ValueError("Box corners must be finite")
        if np.any(upper < lower):
            raise ValueError(f"Box upper {upper} must be >= lower {lower} on every axis")

    def contains(self, points, inflate=0.0):
        """Boolean mask of shape ``points.shape[:-1]``: inside the box grown by ``inflate``."""
        lower = np.asarray(self.lower, dtype=float) - inflate
        upper = np.asarray(self.upper, dtype=float) + inflate
        return np.all((points >= lower) & (points <= upper), axis=-1)

    def distance(self, points):
        """Signed Euclidean distance of ``points`` (..., 3) to the box: > 0 outside, the
        depth below the nearest face (<= 0) inside."""
        points = np.asarray(points, dtype=float)
        lower = np.asarray(self.lower, dtype=float)
        upper = np.asarray(self.upper, dtype=float)
        gap = np.maximum(lower - points, points - upper)  # per axis, > 0 outside that slab
        outside = np.linalg.norm(np.maximum(gap, 0.0), axis=-1)
        return outside + np.minimum(gap.max(axis=-1), 0.0)


@dataclass(frozen=True)
class Sphere:
    """Ball ``|p - center| <= radius`` (metres)."""

    center: tuple
    radius: float

    def __post_init__(self):
        center = np.asarray(self.center, dtype=float)
        if center.shape != (3,) or not np.isfinite(center).all():
            raise ValueError("Sphere center must be a finite 3-vector")
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"Sphere radius must be positive, got {self.radius!r}")

    def contains(self, points, inflate=0.0):
        delta = points - np.asarray(self.center, dtype=float)
        return np.einsum("...i,...i->...", delta, delta) <= (self.radius + inflate) ** 2

    def distance(self, points):
        """Signed distance of ``points`` (..., 3) to the ball (< 0 inside)."""
        delta = np.asarray(points, dtype=float) - np.asarray(self.center, dtype=float)
        return np.linalg.norm(delta, axis=-1) - self.radius


@dataclass(frozen=True)
class Floor:
    """Half-space below a horizontal plane: ``z < height`` is an obstacle."""

    height: float = 0.0

    def __post_init__(self):
        if not np.isfinite(self.height):
            raise ValueError("Floor height must be finite")

    def contains(self, points, inflate=0.0):
        return points[..., 2] < self.height + inflate

    def distance(self, points):
        """Signed height of ``points`` (..., 3) above the floor (< 0 below it)."""
        return np.asarray(points, dtype=float)[..., 2] - self.height


_OBSTACLE_TYPES = (Box, Sphere, Floor)


def pack_obstacles(obstacles):
    """(kinds, values) of Box, Sphere and Floor objects for the compiled check
    (:mod:`planners._cspace_kernels`): one kind code and one row of 6 numbers each."""
    kinds = np.empty(len(obstacles), dtype=np.int64)
    values = np.zeros((len(obstacles), 6))
    for k, obstacle in enumerate(obstacles):
        if isinstance(obstacle, Box):
            kinds[k] = BOX
            values[k, :3], values[k, 3:] = obstacle.lower, obstacle.upper
        elif isinstance(obstacle, Sphere):
            kinds[k] = BALL
            values[k, :3], values[k, 3] = obstacle.center, obstacle.radius
        elif isinstance(obstacle, Floor):
            kinds[k] = FLOOR
            values[k, 0] = obstacle.height
        else:
            raise TypeError(f"obstacles[{k}]: {type(obstacle).__name__} has no kernel")
    return kinds, values


@dataclass
class CSpaceMap:
    """Occupancy grid over the joint angles.

    Attributes
    ----------
    occupied : ndarray of bool, shape (n1, n2, n3)
        ``occupied[i, j, k]`` is True when configuration ``origin + (i, j, k) * spacing`` collides.
    origin, spacing : ndarray of shape (3,)
        Angle of cell (0, 0, 0) and the angle step along each axis (radians).
    periodic : tuple of bool
        Axes that wrap around (full turns); their last cell neighbours the first.
    seconds : float
        Wall time of the computation.
    inflation : float
        How far every obstacle was grown (metres): the link radius, plus half the gap between
        samples (``conservative``), plus the cell margin (``cover_cells``).
    """

    occupied: np.ndarray = field(repr=False)
    origin: np.ndarray
    spacing: np.ndarray
    periodic: tuple
    seconds: float = 0.0
    inflation: float = 0.0

    @property
    def shape(self):
        return self.occupied.shape

    @property
    def axes(self):
        """Joint angles of the cells along each axis: tuple of three 1-D arrays."""
        return tuple(
            o + s * np.arange(n)
            for o, s, n in zip(self.origin, self.spacing, self.shape, strict=True)
        )

    @property
    def free_fraction(self):
        return float(1.0 - self.occupied.mean())

    def angles(self, cells):
        """Joint angles (..., 3) of integer cells (..., 3)."""
        return self.origin + np.asarray(cells, dtype=float) * self.spacing

    def cell(self, theta):
        """Nearest cell (..., 3) of joint angles (..., 3); periodic axes wrap, others clip."""
        theta = np.asarray(theta, dtype=float)
        index = np.rint((theta - self.origin) / self.spacing).astype(np.int64)
        shape = np.asarray(self.shape)
        periodic = np.asarray(self.periodic)
        return np.where(periodic, np.mod(index, shape), np.clip(index, 0, shape - 1))

    def grid_graph(self):
        """A :class:`planners.GridGraph` over the same cells (with the same periodic axes)."""
        from planners import GridGraph

        return GridGraph(
            self.shape,
            spacing=tuple(self.spacing),
            origin=tuple(self.origin),
            periodic=tuple(self.periodic),
        )


def _default_kinematics():
    """(kinematics, its cell margin: spacing -> metres) of the nominal arm."""
    import sim  # lazily: planners must not import sim at import time

    params = sim.ArmParams.nominal()

    def kinematics(theta):
        return sim.arm_forward_kinematics(theta, params)

    return kinematics, lambda spacing: nominal_arm_cell_margin(spacing, params.L1, params.L2)


def nominal_arm_cell_margin(spacing, l1, l2):
    """How far any link point of the nominal arm (links ``l1``, ``l2``) can move between a
    cell's centre and any configuration of the cell: ``hypot((l1 + l2) h1, l1 h2 + l2 h3)``
    with ``h = spacing / 2`` (see the module docstring)."""
    h = 0.5 * np.asarray(spacing, dtype=float)
    return float(np.hypot((l1 + l2) * h[0], l1 * h[1] + l2 * h[2]))


def _check_point_speed(point_speed):
    speed = np.asarray(point_speed, dtype=float)
    if speed.shape != (3,) or not np.all(np.isfinite(speed)) or np.any(speed < 0):
        raise ValueError(
            f"point_speed must be three finite numbers >= 0 (m/rad), got {point_speed!r}")
    return speed


def cell_margin(spacing, point_speed):
    """How far any link point can move between a cell's centre and any configuration of the
    cell (within half a spacing along each axis): ``sum_k point_speed[k] spacing[k] / 2``."""
    return float(np.dot(_check_point_speed(point_speed), 0.5 * np.asarray(spacing, dtype=float)))


def _elbow_and_hand(theta, kinematics):
    """``kinematics(theta)`` as float arrays, checked to have the shape of ``theta``."""
    elbow, hand = kinematics(theta)
    elbow, hand = np.asarray(elbow, dtype=float), np.asarray(hand, dtype=float)
    if elbow.shape != theta.shape or hand.shape != theta.shape:
        raise ValueError(
            f"kinematics must map theta {theta.shape} to (elbow, hand) of the same shape, "
            f"got {elbow.shape} and {hand.shape}"
        )
    return elbow, hand


def arm_link_points(theta, kinematics, samples_per_link=16, base=(0.0, 0.0, 0.0)):
    """Points along both links: ndarray of shape (..., 2 * samples_per_link, 3).

    The upper arm is sampled at fractions ``1/n, 2/n, ..., 1`` from the base to the elbow (the
    base point itself never moves, so it is left out), the forearm at ``1/n, ..., 1`` from the
    elbow to the hand.
    """
    theta = np.asarray(theta, dtype=float)
    elbow, hand = _elbow_and_hand(theta, kinematics)
    base = np.asarray(base, dtype=float)
    s = (np.arange(1, samples_per_link + 1) / samples_per_link)[:, None]
    upper = base + s * (elbow[..., None, :] - base)
    fore = elbow[..., None, :] + s * (hand - elbow)[..., None, :]
    return np.concatenate([upper, fore], axis=-2)


def _check_bounds(bounds, periodic, shape):
    if bounds is None:
        bounds = ((-np.pi, np.pi), (-np.pi / 2, np.pi / 2), (-np.pi, np.pi))
    bounds = np.asarray(bounds, dtype=float)
    if bounds.shape != (3, 2) or not np.isfinite(bounds).all():
        raise ValueError(f"bounds must be three finite (low, high) pairs, got {bounds.tolist()}")
    if np.any(bounds[:, 1] <= bounds[:, 0]):
        raise ValueError("bounds must have high > low on every axis")
    if periodic is None:
        periodic = tuple(bool(np.isclose(hi - lo, 2 * np.pi)) for lo, hi in bounds)
    periodic = tuple(bool(p) for p in np.broadcast_to(np.asarray(periodic, dtype=bool), (3,)))
    if np.isscalar(shape):
        shape = (int(shape),) * 3
    shape = tuple(int(n) for n in shape)
    if len(shape) != 3 or any(n < 2 for n in shape):
        raise ValueError(f"shape must be three sizes >= 2, got {shape}")
    # Periodic axes: n cells tile the full turn (the last cell neighbours the first);
    # bounded axes: the n cells include both ends.
    spacing = np.array(
        [
            (hi - lo) / (n if p else n - 1)
            for (lo, hi), n, p in zip(bounds, shape, periodic, strict=True)
        ]
    )
    return bounds[:, 0].copy(), spacing, periodic, shape


def cspace_occupancy(
    obstacles,
    shape=64,
    bounds=None,
    *,
    periodic=None,
    kinematics=None,
    samples_per_link=16,
    link_radius=0.0,
    conservative=False,
    cover_cells=False,
    point_speed=None,
    base=(0.0, 0.0, 0.0),
    chunk_points=2_000_000,
    progress=None,
):
    """Occupancy grid of the arm's configuration space.

    Parameters
    ----------
    obstacles : sequence of Box, Sphere, Floor
        Workspace obstacles (metres, base frame, z up).
    shape : int or (int, int, int), default 64
        Cells along (θ1, θ2, θ3).
    bounds : array-like of shape (3, 2), optional
        Angle range per joint. Default: θ1 in [-π, π) (periodic), θ2 in [-π/2, π/2],
        θ3 in [-π, π) (periodic).
    periodic : bool or sequence of 3 bool, optional
        Default: an axis is periodic when its range is a full turn.
    kinematics : callable, optional
        ``theta (..., 3) -> (elbow (..., 3), hand (..., 3))``, vectorised. Default: the nominal
        arm of :mod:`sim` (imported only here).
    samples_per_link : int, default 16
        Points checked per link.
    link_radius : float, default 0.0
        Links are capsules of this radius: every obstacle is inflated by it (boxes grow on every
        side, which slightly over-approximates the rounded Minkowski sum at the corners).
    conservative : bool, default False
        Also inflate by half the largest gap between samples, so no colliding configuration is
        missed (see the module docstring).
    cover_cells : bool, default False
        Also inflate by how far a link point can move within a cell, so that a cell is marked
        occupied when any configuration within it collides, not only its centre (with
        ``conservative``, no configuration of a free cell collides; see the module docstring).
        The margin is :func:`nominal_arm_cell_margin` for the default kinematics, else
        :func:`cell_margin` of ``point_speed``.
    point_speed : 3 floats, optional
        Bound on how far any link point moves per radian of each joint (m/rad), for
        ``cover_cells``: required with your own ``kinematics`` (for the nominal arm
        ``(L1 + L2, L1, L2)``, whose plain sum is looser than the default margin).
    base : 3-vector, default origin
        Position of the shoulder (the fixed end of the upper arm).
    chunk_points : int
        Link points per batch of θ1 slices (bounds the memory of the kinematics' arrays).
    progress : bool, optional
        Show a tqdm bar over the θ1 slices; default: only when stderr is a terminal.

    Returns
    -------
    CSpaceMap
    """
    import time

    obstacles = list(obstacles)
    for k, obstacle in enumerate(obstacles):
        if not isinstance(obstacle, _OBSTACLE_TYPES):
            raise TypeError(
                f"obstacles[{k}] must be Box, Sphere or Floor, got {type(obstacle).__name__}"
            )
    samples_per_link = int(samples_per_link)
    if samples_per_link < 1:
        raise ValueError("samples_per_link must be at least 1")
    if not (np.isfinite(link_radius) and link_radius >= 0):
        raise ValueError(f"link_radius must be a finite number >= 0, got {link_radius!r}")
    default_margin = None
    if kinematics is None:
        kinematics, default_margin = _default_kinematics()
    if not callable(kinematics):
        raise TypeError("kinematics must be callable")
    if point_speed is not None:
        point_speed = _check_point_speed(point_speed)
    elif cover_cells and default_margin is None:
        raise ValueError("cover_cells needs point_speed (m/rad per joint) with your own "
                         "kinematics")
    origin, spacing, periodic, shape = _check_bounds(bounds, periodic, shape)

    start = time.perf_counter()
    axes = [o + s * np.arange(n) for o, s, n in zip(origin, spacing, shape, strict=True)]
    inflate = float(link_radius)
    if conservative:
        coarse = [a[:: max(1, len(a) // 8)] for a in axes]
        probe = np.stack(np.meshgrid(*coarse, indexing="ij"), axis=-1)
        points = arm_link_points(probe.reshape(-1, 3), kinematics, samples_per_link, base)
        gap = np.linalg.norm(np.diff(points, axis=-2), axis=-1).max()
        first = np.linalg.norm(points[:, 0] - np.asarray(base, dtype=float), axis=-1).max()
        inflate += 0.5 * max(gap, first)
    if cover_cells:
        inflate += (cell_margin(spacing, point_speed) if point_speed is not None
                    else default_margin(spacing))

    packed = pack_obstacles(obstacles)
    occupied = np.zeros(shape, dtype=bool)
    per_slice = shape[1] * shape[2] * 2 * samples_per_link
    slices_per_batch = max(1, chunk_points // per_slice)
    grid23 = np.stack(np.meshgrid(axes[1], axes[2], indexing="ij"), axis=-1)  # (n2, n3, 2)
    from tqdm.auto import tqdm

    if progress is None:
        import sys

        progress = sys.stderr.isatty()
    batches = tqdm(range(0, shape[0], slices_per_batch), desc="c-space", unit="batch",
                   disable=not progress, leave=False)
    for first_slice in batches:
        theta1 = axes[0][first_slice : first_slice + slices_per_batch]
        theta = np.empty((len(theta1), shape[1], shape[2], 3))
        theta[..., 0] = theta1[:, None, None]
        theta[..., 1:] = grid23
        occupied[first_slice : first_slice + len(theta1)] = _occupied_compiled(
            theta, kinematics, samples_per_link, base, packed, inflate)
    seconds = time.perf_counter() - start
    return CSpaceMap(occupied, origin, spacing, periodic, seconds, inflation=inflate)


def _occupied_numpy(theta, kinematics, samples_per_link, base, obstacles, inflate):
    """Which configurations ``theta`` (..., 3) collide: every link point against every
    obstacle, vectorised (the reference of :func:`_occupied_compiled`)."""
    points = arm_link_points(theta, kinematics, samples_per_link, base)
    hit = np.zeros(points.shape[:-1], dtype=bool)
    for obstacle in obstacles:
        hit |= obstacle.contains(points, inflate)
    return hit.any(axis=-1)


def _occupied_compiled(theta, kinematics, samples_per_link, base, packed, inflate):
    """:func:`_occupied_numpy` by the compiled kernel, one configuration at a time, stopping
    at its first colliding point (``packed``: :func:`pack_obstacles`); the same answer, ~8x
    faster on the demo's scene at 48^3 (2 threads)."""
    elbow, hand = _elbow_and_hand(theta, kinematics)
    out = np.empty(theta.shape[:-1], dtype=bool)
    occupied_configurations(np.ascontiguousarray(elbow.reshape(-1, 3)),
                            np.ascontiguousarray(hand.reshape(-1, 3)),
                            np.asarray(base, dtype=float), samples_per_link, *packed,
                            float(inflate), out.reshape(-1))
    return out
