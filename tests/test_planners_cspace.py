"""Configuration-space obstacles of the 3-joint arm."""

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planners import Box, Floor, Sphere, cspace_occupancy, get_num_threads, set_num_threads

L1, L2 = 0.6, 0.8


def kinematics(theta):
    """The arm of Section 3.2 written out independently: θ3 is the absolute forearm elevation."""
    t1, t2, t3 = theta[..., 0], theta[..., 1], theta[..., 2]
    elbow = L1 * np.stack([np.cos(t2) * np.cos(t1), np.cos(t2) * np.sin(t1), np.sin(t2)], -1)
    hand = elbow + L2 * np.stack([np.cos(t3) * np.cos(t1), np.cos(t3) * np.sin(t1),
                                  np.sin(t3)], -1)
    return elbow, hand


OBSTACLES = [
    Floor(-0.05),
    Box((0.45, -0.25, -0.1), (0.9, 0.15, 0.5)),
    Sphere((-0.3, 0.6, 0.7), 0.25),
    Sphere((0.2, -0.9, 0.1), 0.3),
]


def _slow_point_check(m, obstacles, n, inflate=0.0, cells=None):
    """One configuration at a time, one point at a time, plain Python geometry (oracle)."""
    out = np.zeros(m.shape, dtype=bool)
    for cell in np.ndindex(*m.shape) if cells is None else map(tuple, cells):
        theta = m.origin + np.array(cell) * m.spacing
        elbow, hand = (np.asarray(p) for p in kinematics(theta))
        points = [k / n * elbow for k in range(1, n + 1)]
        points += [elbow + k / n * (hand - elbow) for k in range(1, n + 1)]
        for p in points:
            for o in obstacles:
                if isinstance(o, Floor):
                    hit = p[2] < o.height + inflate
                elif isinstance(o, Sphere):
                    hit = np.sqrt(np.sum((p - np.array(o.center)) ** 2)) <= o.radius + inflate
                else:
                    hit = all(lo - inflate <= x <= hi + inflate
                              for x, lo, hi in zip(p, o.lower, o.upper, strict=True))
                out[cell] |= hit
    return out


def _segment_hits(a, b, o):
    """Exact: does the segment a-b meet obstacle o? (distance / slab clipping)."""
    if isinstance(o, Floor):
        return min(a[2], b[2]) < o.height
    if isinstance(o, Sphere):
        d = b - a
        t = np.clip(np.dot(np.array(o.center) - a, d) / np.dot(d, d), 0.0, 1.0)
        return np.linalg.norm(a + t * d - np.array(o.center)) <= o.radius
    lo_t, hi_t = 0.0, 1.0
    for x0, dx, lo, hi in zip(a, b - a, o.lower, o.upper, strict=True):
        if abs(dx) < 1e-15:
            if not lo <= x0 <= hi:
                return False
            continue
        t0, t1 = sorted(((lo - x0) / dx, (hi - x0) / dx))
        lo_t, hi_t = max(lo_t, t0), min(hi_t, t1)
        if lo_t > hi_t:
            return False
    return True


def _exact(m, obstacles):
    out = np.zeros(m.shape, dtype=bool)
    for cell in np.ndindex(*m.shape):
        elbow, hand = kinematics(m.origin + np.array(cell) * m.spacing)
        out[cell] = any(_segment_hits(a, b, o) for a, b in ((np.zeros(3), elbow), (elbow, hand))
                        for o in obstacles)
    return out


@pytest.mark.parametrize("link_radius", [0.0, 0.05], ids=["thin", "capsule"])
def test_vectorised_occupancy_equals_per_configuration_check(link_radius):
    m = cspace_occupancy(OBSTACLES, (7, 6, 8), kinematics=kinematics, samples_per_link=5,
                         link_radius=link_radius, chunk_points=500)
    assert 0.05 < m.occupied.mean() < 0.95  # the scene exercises both outcomes
    np.testing.assert_array_equal(m.occupied, _slow_point_check(m, OBSTACLES, 5, link_radius))


def test_sampled_is_inside_exact_is_inside_conservative():
    shape = (9, 7, 9)
    sampled = cspace_occupancy(OBSTACLES, shape, kinematics=kinematics, samples_per_link=6)
    exact = _exact(sampled, OBSTACLES)
    conservative = cspace_occupancy(OBSTACLES, shape, kinematics=kinematics,
                                    samples_per_link=6, conservative=True)
    assert not np.any(sampled.occupied & ~exact)  # sample points lie on the links
    assert not np.any(exact & ~conservative.occupied)  # no colliding configuration missed
    assert np.any(conservative.occupied & ~exact)  # and the inflation is not vacuous


def test_floor_only_depends_on_elevations_not_on_base_rotation():
    m = cspace_occupancy([Floor(0.0)], (8, 9, 10), kinematics=kinematics)
    assert np.all(m.occupied == m.occupied[:1])
    theta2, theta3 = m.axes[1], m.axes[2]
    # Upper arm below the floor whenever θ2 < 0; with θ2, θ3 >= 0 every point is above it.
    assert m.occupied[0][theta2 < 0].all()
    assert not m.occupied[0][np.ix_(theta2 >= 0, theta3 >= 0)].any()


def test_rotating_an_obstacle_about_the_base_axis_shifts_theta1():
    shape = (12, 6, 8)
    ball = np.array([0.7, 0.2, 0.4])
    m = cspace_occupancy([Sphere(tuple(ball), 0.3)], shape, kinematics=kinematics)
    k = 3
    phi = k * m.spacing[0]
    rotation = np.array([[np.cos(phi), -np.sin(phi), 0], [np.sin(phi), np.cos(phi), 0], [0, 0, 1]])
    turned = cspace_occupancy([Sphere(tuple(rotation @ ball), 0.3)], shape, kinematics=kinematics)
    np.testing.assert_array_equal(turned.occupied, np.roll(m.occupied, k, axis=0))


def test_sphere_at_the_hand_blocks_that_configuration():
    m = cspace_occupancy([], 10, kinematics=kinematics)
    assert not m.occupied.any()
    cell = (3, 6, 2)
    _, hand = kinematics(m.angles(cell))
    hit = cspace_occupancy([Sphere(tuple(hand), 0.05)], 10, kinematics=kinematics)
    assert hit.occupied[cell]
    far = cspace_occupancy([Sphere((5.0, 5.0, 5.0), 1.0)], 10, kinematics=kinematics)
    assert not far.occupied.any()


def test_default_kinematics_is_the_nominal_sim_arm():
    m_default = cspace_occupancy(OBSTACLES, (6, 5, 6), samples_per_link=4)
    m_own = cspace_occupancy(OBSTACLES, (6, 5, 6), samples_per_link=4, kinematics=kinematics)
    np.testing.assert_array_equal(m_default.occupied, m_own.occupied)


def test_grid_geometry_and_graph():
    m = cspace_occupancy([Floor(0.0)], (16, 9, 12), kinematics=kinematics)
    assert m.periodic == (True, False, True)
    np.testing.assert_allclose(m.spacing, [2 * np.pi / 16, np.pi / 8, 2 * np.pi / 12])
    np.testing.assert_allclose(m.axes[1][[0, -1]], [-np.pi / 2, np.pi / 2])
    np.testing.assert_array_equal(m.cell(m.angles((15, 4, 0)) + [2 * np.pi, 0, 0]), [15, 4, 0])
    graph = m.grid_graph()
    assert graph.shape == m.shape and tuple(graph.periodic) == m.periodic


def test_importing_planners_does_not_import_sim():
    code = (
        "import planners, sys; "
        "assert 'sim' not in sys.modules; assert 'matplotlib' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize(
    ("kwargs", "error", "fragment"),
    [
        ({"obstacles": ["wall"]}, TypeError, "must be Box, Sphere or Floor"),
        ({"shape": (4, 4)}, ValueError, "shape"),
        ({"shape": 1}, ValueError, "shape"),
        ({"bounds": [(0, 1)] * 2}, ValueError, "bounds"),
        ({"bounds": [(1, 0)] * 3}, ValueError, "high > low"),
        ({"samples_per_link": 0}, ValueError, "samples_per_link"),
        ({"link_radius": -0.1}, ValueError, "link_radius"),
        ({"kinematics": 3}, TypeError, "callable"),
        ({"kinematics": lambda t: (t[..., :2], t)}, ValueError, "same shape"),
    ],
    ids=["type", "shape-2d", "shape-1", "bounds-shape", "bounds-order", "samples", "radius",
         "kin-type", "kin-shape"],
)
def test_cspace_rejects_bad_arguments(kwargs, error, fragment):
    arguments = {"obstacles": OBSTACLES, "shape": 4, "kinematics": kinematics, **kwargs}
    with pytest.raises(error, match=fragment):
        cspace_occupancy(**arguments)


@pytest.mark.parametrize(
    ("make", "fragment"),
    [
        (lambda: Box((0, 0, 0), (1, -1, 1)), "upper"),
        (lambda: Box((0, 0), (1, 1)), "3-vectors"),
        (lambda: Sphere((0, 0, 0), 0.0), "radius"),
        (lambda: Sphere((0, np.nan, 0), 1.0), "finite"),
        (lambda: Floor(np.inf), "finite"),
    ],
    ids=["box-order", "box-dim", "sphere-radius", "sphere-nan", "floor-inf"],
)
def test_obstacles_validate(make, fragment):
    with pytest.raises(ValueError, match=fragment):
        make()


def test_planning_in_configuration_space_avoids_the_obstacle():
    # The arm task of Section 3.2 with a ball between start and target hand positions: plan on
    # the periodic joint-angle grid; every configuration on the descent path is collision-free
    # by the independent per-configuration check.
    from planners import descent_path, solve_activity

    start = np.array([0.0332, 0.0125, 1.0529])
    target = np.array([0.1044, 1.1156, 0.6828])
    _, hand_start = kinematics(start)
    _, hand_target = kinematics(target)
    ball = Sphere(tuple(0.5 * (hand_start + hand_target)), 0.15)
    obstacles = [Floor(-0.02), ball]
    m = cspace_occupancy(obstacles, (20, 16, 20), kinematics=kinematics, samples_per_link=12)
    graph = m.grid_graph()
    s = graph.index(m.cell(start))
    t = graph.index(m.cell(target))
    assert not m.occupied.reshape(-1)[[s, t]].any()
    # the straight joint-space segment would collide: the obstacle matters
    line = start + np.linspace(0, 1, 50)[:, None] * (target - start)
    assert m.occupied[tuple(m.cell(line).T)].any()
    result = solve_activity(graph, s, t, m.occupied, method="direct")
    path = descent_path(graph, result)
    assert path.reached
    cells = graph.cell(path.nodes)
    check = _slow_point_check(m, obstacles, 12, cells=cells)
    assert not check.any()
    # and the continuous streamline of the speed field, across the periodic seams if need be
    from planners import speed_field, streamline

    line = streamline(speed_field(graph, result), graph.positions[s], result=result)
    assert line.reached, line.message
    visited = np.unique(m.cell(line.positions), axis=0)
    assert not m.occupied[tuple(visited.T)].any()


@pytest.mark.parametrize("obstacle", OBSTACLES + [Box((0.0, 0.0, 0.0), (0.0, 0.5, 0.2))],
                         ids=lambda o: type(o).__name__)
def test_signed_distance_agrees_with_inflated_containment(obstacle):
    # every point within ``inflate`` of the obstacle is inside it grown by ``inflate``; for a
    # ball and a floor that is all of it (a box grows as a box, by ``inflate`` along each
    # axis: a superset); the distance is 1-Lipschitz and a box's outside distance is the
    # distance to its nearest point (the clipped point)
    rng = np.random.default_rng(8)
    points = rng.uniform(-1.2, 1.2, size=(4000, 3))
    d = obstacle.distance(points)
    margin = 1e-12
    for inflate in (0.0, 0.05, 0.3):
        inside = obstacle.contains(points, inflate)
        assert np.all(d[~inside] >= inflate - margin)
        if not isinstance(obstacle, Box):
            assert np.all(d[inside] <= inflate + margin)
    moved = points + rng.normal(scale=0.01, size=points.shape)
    assert np.all(np.abs(obstacle.distance(moved) - d)
                  <= np.linalg.norm(moved - points, axis=1) + 1e-12)
    if isinstance(obstacle, Box):
        nearest = np.clip(points, obstacle.lower, obstacle.upper)
        outside = d > 0
        np.testing.assert_allclose(d[outside],
                                   np.linalg.norm(points - nearest, axis=1)[outside])


_vec = st.tuples(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2), st.floats(-1.2, 1.2))
_obstacle = st.one_of(
    st.builds(lambda c, h: Box(tuple(np.subtract(c, h)), tuple(np.add(c, h))), _vec,
              st.tuples(*[st.floats(0.0, 0.5)] * 3)),
    st.builds(Sphere, _vec, st.floats(0.01, 0.6)),
    st.builds(Floor, st.floats(-1.5, 0.5)),
)


@settings(max_examples=40, deadline=None)
@given(obstacles=st.lists(_obstacle, min_size=1, max_size=4), inflate=st.floats(0.0, 0.3),
       samples=st.integers(1, 9), seed=st.integers(0, 2**16))
def test_compiled_occupancy_equals_its_numpy_twin(obstacles, inflate, samples, seed):
    # the kernel stops at the first colliding point of a configuration; the vectorised twin
    # checks every point against every obstacle: the same answer bit for bit, on any number
    # of threads (the configurations are interleaved between them)
    from planners._cspace import _occupied_compiled, _occupied_numpy, pack_obstacles
    from planners._cspace_kernels import THREADED_CONFIGURATIONS

    theta = np.random.default_rng(seed).uniform(-np.pi, np.pi,
                                                (THREADED_CONFIGURATIONS + 77, 3))
    base = (0.0, 0.05, -0.1)
    expected = _occupied_numpy(theta, kinematics, samples, base, obstacles, inflate)
    packed = pack_obstacles(obstacles)
    before = get_num_threads()
    try:
        for threads in (1, 2, 3):
            set_num_threads(threads)
            got = _occupied_compiled(theta, kinematics, samples, base, packed, inflate)
            np.testing.assert_array_equal(got, expected)
    finally:
        set_num_threads(before)


# --- whole cells (cover_cells) ------------------------------------------------------------
SPEED = (L1 + L2, L1, L2)  # the nominal arm's bound on a link point's speed per joint


def _link_points(theta, n=40):
    elbow, hand = kinematics(theta)
    s = (np.arange(1, n + 1) / n)[:, None]
    return np.concatenate([s * elbow[..., None, :],
                           elbow[..., None, :] + s * (hand - elbow)[..., None, :]], axis=-2)


def test_point_speed_bounds_every_link_point_and_is_attained():
    # |p(θ + d e_k) - p(θ)| <= SPEED[k] |d| for every point of both links (the bound the
    # cell margin rests on), and it is tight: θ2 = θ3 = 0 moves the hand at L1 + L2 per
    # radian of θ1, the elbow at L1 per radian of θ2 (so does the translated forearm)
    rng = np.random.default_rng(3)
    theta = rng.uniform(-np.pi, np.pi, (2000, 3))
    theta[:50, 1:] = 0.0
    step = 1e-4
    for k, bound in enumerate(SPEED):
        moved = theta.copy()
        moved[:, k] += step
        speed = np.linalg.norm(_link_points(moved) - _link_points(theta), axis=-1) / step
        assert speed.max() <= bound * (1 + 1e-6)
        assert speed.max() >= bound * (1 - 1e-3)


def _random_configurations_in_free_cells(m, rng, n):
    free = np.argwhere(~m.occupied)
    cells = free[rng.integers(0, len(free), n)]
    return m.angles(cells) + rng.uniform(-0.5, 0.5, (n, 3)) * m.spacing


def _collides(theta, obstacles):
    elbow, hand = kinematics(theta)
    return any(_segment_hits(a, b, o) for a, b in ((np.zeros(3), elbow), (elbow, hand))
               for o in obstacles)


def test_cover_cells_nests_the_maps_and_records_the_inflation():
    from planners._cspace import cell_margin

    shape = (8, 6, 8)
    options = {"kinematics": kinematics, "samples_per_link": 6, "link_radius": 0.02}
    plain = cspace_occupancy(OBSTACLES, shape, **options)
    conservative = cspace_occupancy(OBSTACLES, shape, conservative=True, **options)
    covered = cspace_occupancy(OBSTACLES, shape, cover_cells=True, point_speed=SPEED, **options)
    both = cspace_occupancy(OBSTACLES, shape, conservative=True, cover_cells=True,
                            point_speed=SPEED, **options)
    margin = cell_margin(plain.spacing, SPEED)
    np.testing.assert_allclose(margin, 0.5 * np.dot(SPEED, plain.spacing))
    assert plain.inflation == 0.02
    np.testing.assert_allclose(covered.inflation, 0.02 + margin)
    np.testing.assert_allclose(both.inflation, conservative.inflation + margin)
    for small, large in ((plain, conservative), (plain, covered), (conservative, both),
                         (covered, both)):
        assert not np.any(small.occupied & ~large.occupied)
    assert np.any(covered.occupied & ~plain.occupied)
    # between the centres of the plain map's free cells some configurations do collide:
    # what cover_cells is for
    rng = np.random.default_rng(0)
    theta = _random_configurations_in_free_cells(plain, rng, 400)
    assert any(_collides(t, OBSTACLES) for t in theta)


@pytest.mark.parametrize(
    "margin",
    [{"kinematics": kinematics, "point_speed": SPEED},  # the sum bound of per-joint speeds
     {}],  # the default kinematics (the sim arm) with its quadrature margin
    ids=["point-speed-sum", "default-quadrature"],
)
@settings(max_examples=25, deadline=None)
@given(obstacles=st.lists(_obstacle, min_size=1, max_size=3), seed=st.integers(0, 2**16))
def test_no_configuration_of_a_covered_free_cell_collides(margin, obstacles, seed):
    # conservative + cover_cells: anywhere in a free cell (not only at its centre) both links
    # clear every obstacle, by the exact segment test of this file's independent kinematics
    m = cspace_occupancy(obstacles, (8, 6, 8), samples_per_link=6, conservative=True,
                         cover_cells=True, **margin)
    if m.occupied.all():
        return
    rng = np.random.default_rng(seed)
    for theta in _random_configurations_in_free_cells(m, rng, 60):
        assert not _collides(theta, obstacles), theta


@pytest.mark.parametrize("shape", [(8, 6, 8), (32, 32, 32), (48, 48, 48)])
def test_nominal_arm_margin_bounds_every_move_within_a_cell_and_is_tight(shape):
    # the quadrature bound of the nominal arm: no link point moves farther within a cell, and
    # the worst cell corners come within 2 % of it (θ2 = θ3 = 0, all three joints at once)
    from planners._cspace import _check_bounds, cell_margin, nominal_arm_cell_margin

    _, spacing, _, _ = _check_bounds(None, None, shape)
    margin = nominal_arm_cell_margin(spacing, L1, L2)
    assert margin < 0.72 * cell_margin(spacing, SPEED)
    rng = np.random.default_rng(5)
    centre = rng.uniform(-np.pi, np.pi, (20000, 3))
    centre[:2000, 1:] = rng.uniform(-0.05, 0.05, (2000, 2))
    corner = np.sign(rng.uniform(-1, 1, (20000, 3))) * 0.5 * spacing
    inside = rng.uniform(-0.5, 0.5, (20000, 3)) * spacing
    for offset in (corner, inside):
        moved = np.linalg.norm(_link_points(centre + offset) - _link_points(centre), axis=-1)
        assert moved.max() <= margin * (1 + 1e-9)
    worst = np.linalg.norm(_link_points(centre + corner) - _link_points(centre), axis=-1).max()
    assert worst >= 0.98 * margin


def test_cover_cells_default_margin_is_the_nominal_arms():
    from planners._cspace import nominal_arm_cell_margin

    shape = (6, 5, 6)
    default = cspace_occupancy(OBSTACLES, shape, samples_per_link=4, cover_cells=True)
    own = cspace_occupancy(OBSTACLES, shape, samples_per_link=4, cover_cells=True,
                           kinematics=kinematics, point_speed=SPEED)
    assert default.inflation == pytest.approx(nominal_arm_cell_margin(default.spacing, L1, L2))
    assert default.inflation < own.inflation  # tighter than the plain sum
    assert not np.any(default.occupied & ~own.occupied)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [({"cover_cells": True}, "cover_cells needs point_speed"),
     ({"point_speed": (1.0, -1.0, 1.0)}, "point_speed"),
     ({"point_speed": (1.0, np.nan, 1.0)}, "point_speed"),
     ({"point_speed": (1.0, 1.0)}, "point_speed")],
    ids=["missing", "negative", "nan", "length"],
)
def test_cover_cells_rejects_bad_point_speed(kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        cspace_occupancy(OBSTACLES, 4, kinematics=kinematics, **kwargs)
