"""Speed fields from activity maps: interneuron flux vectors, interpolation, profiles."""

import numpy as np
import pytest

from planners import Graph, GridGraph, random_blocks, solve_activity, speed_field
from planners._speed import _flux_velocity, _graph_velocity, _grid_velocity, node_velocity

# Direct solves on small grids are exact to round-off: the map's relative error is ~1e-13,
# so identities between two ways of computing the same vectors hold to ~1e-12 of their scale.
ROUNDOFF = 1e-10


def _solve(blocked, start, goal, **kwargs):
    graph = GridGraph(blocked.shape, **kwargs)
    result = solve_activity(graph, graph.index(np.array(start)), graph.index(np.array(goal)),
                            blocked, method="direct")
    return graph, result


@pytest.mark.parametrize("periodic", [False, (False, True)], ids=["bounded", "periodic-cols"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_grid_velocity_matches_edge_list_twin(seed, periodic):
    rng = np.random.default_rng(seed)
    blocked = random_blocks((13, 17), 0.3, seed=rng, keep_free=[(0, 0), (12, 16)])
    graph, result = _solve(blocked, (0, 0), (12, 16), spacing=(1.0, 0.5), periodic=periodic)
    fast = node_velocity(graph, result)
    from_flux = _flux_velocity(graph, result.edge_flux(), result.reached)
    bare = _graph_velocity(graph, result.activity, ~result.reached)
    scale = np.abs(fast).max()
    np.testing.assert_allclose(from_flux, fast, atol=ROUNDOFF * scale)
    np.testing.assert_allclose(bare, fast, atol=ROUNDOFF * scale)
    assert np.all(fast[~result.reached] == 0.0)


def test_general_graph_gives_the_grid_vectors():
    # The same lattice as a plain Graph: the edge-list path must reproduce the grid path.
    blocked = random_blocks((9, 11), 0.25, seed=3, keep_free=[(0, 0), (8, 10)])
    grid, result = _solve(blocked, (0, 0), (8, 10))
    graph = Graph(grid.positions, grid.edges, grid.conductance)
    general = solve_activity(graph, 0, graph.n_nodes - 1, blocked.ravel(), method="direct")
    np.testing.assert_allclose(node_velocity(graph, general), node_velocity(grid, result),
                               atol=ROUNDOFF * np.abs(node_velocity(grid, result)).max())


def test_interior_vector_is_the_centred_difference():
    # Away from walls V_i = c (a_{i-e} - a_{i+e}) per axis: the defining identity (c = 1 here).
    blocked = np.zeros((15, 15), dtype=bool)
    graph, result = _solve(blocked, (3, 4), (11, 10))
    a = result.activity_grid()
    v = node_velocity(graph, result).reshape(15, 15, 2)
    inner = (slice(1, -1), slice(1, -1))
    np.testing.assert_allclose(v[inner][..., 0], (a[:-2, 1:-1] - a[2:, 1:-1]), atol=1e-12)
    np.testing.assert_allclose(v[inner][..., 1], (a[1:-1, :-2] - a[1:-1, 2:]), atol=1e-12)


def test_vector_at_the_plant_is_net_outflow_towards_the_goal():
    # A room symmetric about row 10 with plant and goal on that row: by symmetry the row
    # component at the plant vanishes, and the net outflow points along +column, to the goal.
    blocked = np.zeros((21, 31), dtype=bool)
    graph, result = _solve(blocked, (10, 5), (10, 25))
    plant = graph.index(np.array([10, 5]))
    assert result.activity[plant] == result.activity.max()
    v = node_velocity(graph, result)[plant]
    assert abs(v[0]) <= ROUNDOFF * abs(v[1])
    assert v[1] > 0
    # The plant is the maximum, so every connection carries outflow.
    flux = result.edge_flux()
    edges = graph.edges
    at_plant = (edges[:, 0] == plant) | (edges[:, 1] == plant)
    outgoing = np.where(edges[at_plant, 0] == plant, flux[at_plant], -flux[at_plant])
    assert np.all(outgoing > 0)


def test_dead_end_plant_points_out_of_its_pocket():
    # Plant at the closed end of a one-cell corridor: one connection, all inflow leaves along it.
    blocked = np.ones((5, 9), dtype=bool)
    blocked[2, 1:8] = False
    graph, result = _solve(blocked, (2, 1), (2, 7))
    v = node_velocity(graph, result)[graph.index(np.array([2, 1]))]
    np.testing.assert_allclose(v, [0.0, 1.0], atol=ROUNDOFF)


@pytest.fixture(scope="module")
def room():
    blocked = random_blocks((16, 20), 0.2, seed=5, keep_free=[(1, 1), (14, 18)], margin=1)
    return _solve(blocked, (1, 1), (14, 18))


def test_field_at_nodes_equals_interpolation_at_nodes(room):
    graph, result = room
    field = speed_field(graph, result)
    free = np.flatnonzero(result.reached)
    np.testing.assert_allclose(field(graph.positions[free]), field.at_nodes()[free], atol=1e-12)


def test_multilinear_interpolation_is_exact_for_linear_data():
    from planners._speed import _multilinear

    graph = GridGraph((6, 7, 5), spacing=(0.5, 1.0, 2.0), origin=(1.0, -2.0, 0.0))
    coefficients = np.array([[1.5, -2.0], [0.25, 3.0], [-1.0, 0.5]])
    values = graph.positions @ coefficients + np.array([0.3, -0.7])
    rng = np.random.default_rng(0)
    low = graph.origin
    high = graph.origin + graph.spacing * (np.array(graph.shape) - 1)
    points = rng.uniform(low, high, size=(200, 3))
    np.testing.assert_allclose(_multilinear(graph, values, points),
                               points @ coefficients + np.array([0.3, -0.7]), atol=1e-12)


def test_periodic_axis_wraps_in_interpolation():
    blocked = np.zeros((8, 12), dtype=bool)
    graph, result = _solve(blocked, (2, 1), (6, 9), periodic=(False, True))
    field = speed_field(graph, result)
    q = np.array([[3.3, 11.6], [4.0, 0.25]])
    np.testing.assert_allclose(field(q), field(q + np.array([0.0, 12.0])), atol=1e-12)


def test_interpolated_normal_component_vanishes_on_a_wall_face():
    # Ghost values: half-way between the last free row and a straight wall the field has no
    # component into the wall, whatever the flow does (Neumann).
    blocked = np.zeros((10, 14), dtype=bool)
    blocked[6:, :] = True
    graph, result = _solve(blocked, (2, 1), (5, 12))
    field = speed_field(graph, result, interpolation="multilinear")
    cols = np.linspace(0.0, 13.0, 27)
    face = np.stack([np.full_like(cols, 5.5), cols], axis=1)
    raw = field.raw(face)
    assert np.abs(raw[:, 0]).max() <= ROUNDOFF * field.velocity_scale
    # and just beyond the face it points back out of the wall
    beyond = field.raw(face + np.array([0.2, 0.0]))
    inside = field.raw(face - np.array([0.2, 0.0]))
    assert np.all(beyond[:, 0] * inside[:, 0] <= 0)


def test_unit_profile_has_constant_speed_where_the_flow_is(room):
    graph, result = room
    field = speed_field(graph, result, profile="unit", max_speed=2.5)
    nodes = np.flatnonzero(result.reached & (np.linalg.norm(field.node_velocity, axis=1) >
                                             1e-3 * field.velocity_scale))
    speed = np.linalg.norm(field.at_nodes()[nodes], axis=1)
    # |V| / sqrt(|V|^2 + (eps Vmax)^2) differs from 1 by < eps^2 / 2 / 1e-6 = 5e-7 here.
    np.testing.assert_allclose(speed, 2.5, rtol=1e-6)


def test_arrive_profile_slows_to_rest_at_the_goal(room):
    graph, result = room
    field = speed_field(graph, result, profile="arrive", max_speed=1.0, slow_radius=4.0)
    goal = graph.positions[np.argmax(result.sink)]
    assert np.linalg.norm(field(goal)) == 0.0
    np.testing.assert_allclose(field.speed(goal - np.array([0.0, 2.0])), 0.5)
    np.testing.assert_allclose(field.speed(goal - np.array([6.0, 2.0])), 1.0)


def test_raw_profile_scales_the_largest_node_vector_to_max_speed(room):
    graph, result = room
    field = speed_field(graph, result, profile="raw", max_speed=3.0)
    np.testing.assert_allclose(np.linalg.norm(field.at_nodes(), axis=1).max(), 3.0)


def test_callable_profile(room):
    graph, result = room
    field = speed_field(graph, result, profile=lambda d: 0.1 * d)
    q = graph.positions[np.flatnonzero(result.reached)[5]]
    np.testing.assert_allclose(np.linalg.norm(field(q)), 0.1 * field.distance_to_goal(q),
                               rtol=1e-6)


def test_idw_on_a_graph_is_exact_at_nodes_and_k1_is_winner_takes_all():
    rng = np.random.default_rng(7)
    from scipy.spatial import Delaunay

    points = rng.uniform(0, 10, size=(60, 2))
    tri = Delaunay(points)
    edges = {tuple(sorted((s[a], s[b]))) for s in tri.simplices for a in range(3)
             for b in range(a + 1, 3)}
    graph = Graph(points, np.array(sorted(edges)))
    result = solve_activity(graph, 0, 1, method="direct")
    field = speed_field(graph, result, profile="raw")
    np.testing.assert_allclose(field.raw(points), field.node_velocity, atol=1e-12)
    winner = speed_field(graph, result, k_neighbors=1)
    q = rng.uniform(0, 10, size=(20, 2))
    nearest = np.argmin(np.linalg.norm(q[:, None] - points[None], axis=2), axis=1)
    np.testing.assert_allclose(winner.raw(q), winner.node_velocity[nearest])


def test_unreachable_map_gives_a_zero_field():
    blocked = np.zeros((6, 9), dtype=bool)
    blocked[:, 4] = True
    graph = GridGraph(blocked.shape)
    result = solve_activity(graph, 0, graph.n_nodes - 1, blocked, method="direct")
    assert not result.reachable
    field = speed_field(graph, result)
    assert np.all(field(graph.positions) == 0.0)


@pytest.mark.parametrize(
    ("kwargs", "error", "fragment"),
    [
        ({"profile": "fast"}, ValueError, "profile must be one of"),
        ({"max_speed": 0.0}, ValueError, "max_speed"),
        ({"max_speed": np.nan}, ValueError, "max_speed"),
        ({"slow_radius": -1.0}, ValueError, "slow_radius"),
        ({"interpolation": "cubic"}, ValueError, "interpolation"),
        ({"k_neighbors": 0}, ValueError, "k_neighbors"),
        ({"blocked": np.zeros(3, dtype=bool)}, ValueError, "blocked"),
        ({"blocked": np.zeros(16 * 20, dtype=float)}, TypeError, "blocked"),
    ],
    ids=lambda v: str(v) if not isinstance(v, dict) else "-".join(v),
)
def test_speed_field_rejects_bad_arguments(room, kwargs, error, fragment):
    graph, result = room
    with pytest.raises(error, match=fragment):
        speed_field(graph, result, **kwargs)


def test_bad_positions_and_maps_are_rejected(room):
    graph, result = room
    field = speed_field(graph, result)
    with pytest.raises(ValueError, match="q must have shape"):
        field(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        field(np.array([np.nan, 1.0]))
    with pytest.raises(ValueError, match="activity must have shape"):
        speed_field(graph, np.zeros(5), goal=0)
    general = Graph(graph.positions[:4], [[0, 1], [1, 2], [2, 3]])
    with pytest.raises(ValueError, match="needs a GridGraph"):
        speed_field(general, np.arange(4.0)[::-1], goal=3, interpolation="multilinear")


def test_grid_twin_handles_single_cell_axes():
    graph = GridGraph((1, 9))
    result = solve_activity(graph, 0, 8, method="direct")
    v = _grid_velocity(graph, result.activity, ~result.reached)
    assert np.all(v[:, 0] == 0.0) and np.all(v[:-1, 1] > 0)


@pytest.mark.parametrize("reflect", [False, True], ids=["held", "reflected"])
@pytest.mark.parametrize("periodic", [False, (True, False, True)], ids=["bounded", "periodic"])
def test_compiled_interpolation_matches_numpy_twin(periodic, reflect):
    from planners._speed import _multilinear, multilinear_kernel

    graph = GridGraph((5, 4, 6), spacing=(0.5, 1.0, 2.0), origin=(1.0, -2.0, 0.0),
                      periodic=periodic)
    rng = np.random.default_rng(1)
    values = rng.normal(size=(graph.n_nodes, 3))
    # points inside, outside (border values held or reflected) and across periodic seams
    points = rng.uniform(-3.0, 12.0, size=(300, 3))
    out = np.empty((300, 3))
    multilinear_kernel(values, np.array(graph.shape), graph.origin, graph.spacing,
                       np.array(graph.periodic), points, out, reflect)
    np.testing.assert_allclose(out, _multilinear(graph, values, points, reflect), atol=1e-12)


def test_the_grid_border_is_a_one_way_wall_for_the_interpolated_field():
    # beyond the last cell centre of a bounded axis an outward normal component runs from
    # the border value to its negation one cell out (zero on the border face), then holds;
    # an inward one and the tangential component hold the border value; a periodic axis
    # wraps instead
    from planners._speed import _multilinear

    graph = GridGraph((4, 5), spacing=(0.5, 2.0), origin=(1.0, -1.0), periodic=(False, True))
    values = np.zeros((graph.n_nodes, 2))
    top, bottom = graph.index((3, 2)), graph.index((0, 2))
    for outward in (True, False):
        values[top] = [0.8 if outward else -0.8, 0.3]
        values[bottom] = [-0.6 if outward else 0.6, -0.2]
        for cells_out, factor in ((0.0, 1.0), (0.25, 0.5), (0.5, 0.0), (1.0, -1.0), (3.0, -1.0)):
            factor = factor if outward else 1.0
            q = graph.positions[top] + np.array([cells_out * 0.5, 0.0])
            got = _multilinear(graph, values, q[None], reflect=True)[0]
            np.testing.assert_allclose(got, values[top] * [factor, 1.0], atol=1e-12)
            q = graph.positions[bottom] - np.array([cells_out * 0.5, 0.0])
            got = _multilinear(graph, values, q[None], reflect=True)[0]
            np.testing.assert_allclose(got, values[bottom] * [factor, 1.0], atol=1e-12)
    # the periodic axis: one cell past the last column is the first column
    q = graph.positions[graph.index((1, 4))] + np.array([0.0, 2.0])
    np.testing.assert_allclose(_multilinear(graph, values, q[None], reflect=True)[0],
                               values[graph.index((1, 0))], atol=1e-12)


def test_a_field_pushes_back_a_point_beyond_the_grid_border():
    # The goal stands on the top row of an open room: the flux runs into the border there
    # (outward at the border cells). Beyond the border face the field must point back in,
    # whatever it did at the border cell (the SDS arm overshot its joint limit with held
    # border values).
    graph = GridGraph((12, 12))
    result = solve_activity(graph, graph.index((4, 3)), graph.index((11, 9)))
    field = speed_field(graph, result)
    outward = 0
    for column in np.linspace(0.0, 11.0, 23):
        inside = field.raw(np.array([11.0, column]))
        for cells_out in (0.75, 1.0, 4.0):
            out = field.raw(np.array([11.0 + cells_out, column]))
            assert out[0] <= 0.0 and out[1] == pytest.approx(inside[1], abs=1e-12)
        outward += inside[0] > 0
    assert outward  # the case has outward flux at the border to turn back


@pytest.mark.parametrize("goal", [(30.0, 30.0), (30.4, 29.7), (25.5, 33.5)])
def test_arrive_ends_on_a_goal_between_cell_centres(goal):
    # The flux runs through the goal's (coarse-coded) cells, not into their centre: without
    # the capture radius, following "arrive" stops a fraction of a cell off; within it the
    # field blends into the linear field towards the goal, which converges there
    # exponentially (rate max_speed / slow_radius = 1/3: e^-60 over the last 180 time units)
    graph = GridGraph((40, 40))
    blocked = np.zeros((40, 40), bool)
    blocked[10:30, 18:21] = True
    goal = np.array(goal)
    result = solve_activity(graph, graph.coarse_code(np.array([5.0, 5.0]), blocked),
                            graph.coarse_code(goal, blocked), blocked)
    ends = []
    for capture in (None, 0.0):
        field = speed_field(graph, result, profile="arrive", slow_radius=3.0,
                            capture_radius=capture)
        q = np.array([5.0, 5.0])
        for _ in range(20_000):  # 200 time units at speed <= 1: the path is ~45 cells
            q = q + 0.01 * field(q)
        ends.append(np.linalg.norm(q - goal))
    assert ends[0] < 1e-6
    assert ends[1] > 1e-2  # the flux alone stops off the goal


def test_the_capture_blend_leaves_the_field_alone_outside_and_is_continuous():
    graph = GridGraph((30, 30), spacing=0.5)
    result = solve_activity(graph, graph.index((3, 3)), graph.index((20, 22)))
    captured = speed_field(graph, result, profile="arrive")  # capture: one spacing
    plain = speed_field(graph, result, profile="arrive", capture_radius=0.0)
    assert captured.capture_radius == 0.5
    goal = captured.goal_position
    rng = np.random.default_rng(2)
    angles = rng.uniform(0, 2 * np.pi, 50)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    far = goal + ring * rng.uniform(0.5, 5.0, (50, 1))
    np.testing.assert_array_equal(captured(far), plain(far))
    np.testing.assert_allclose(captured(goal + ring * (0.5 - 1e-9)), plain(goal + ring * 0.5),
                               atol=1e-7)
    near = goal + ring * rng.uniform(0.0, 0.5, (50, 1))
    towards = np.einsum("pd,pd->p", captured(near), goal - near)
    assert np.all(towards >= np.einsum("pd,pd->p", plain(near), goal - near) - 1e-12)
    np.testing.assert_allclose(captured.at_nodes(), captured(graph.positions), atol=1e-9)
    with pytest.raises(ValueError, match="capture_radius"):
        speed_field(graph, result, profile="arrive", slow_radius=1.0, capture_radius=2.0)
