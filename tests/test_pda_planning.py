"""Occupancy, interneurons and planning on a learned graph (with hypothesis property tests)."""

from collections import deque

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy import ndimage

from pda_net._geometry import GeometryLayer
from pda_net._interneurons import Interneurons, directed_connections, sense, speed_at
from pda_net._lateral import LateralConnections
from pda_net._occupancy import (
    Ball,
    Box,
    Region,
    _median_spacing,
    occupy_obstacle,
    occupy_point,
)
from pda_net._planning import NetworkPlanner

N_NODES = 300


@pytest.fixture(scope="module")
def learned():
    """A layer of 300 nodes and its lateral graph learned once on the unit square."""
    rng = np.random.default_rng(2024)
    layer = GeometryLayer(N_NODES, random_state=0)
    lateral = LateralConnections()
    layer.fit(rng.random((300 * N_NODES, 2)), lateral=lateral)
    dense = rng.random((200000, 2))
    # covering radius R of the nodes over the square: no point of it is farther from its
    # nearest node (estimated on dense samples, then padded by the sampling gap ~1/sqrt(2e5))
    covering = float(layer.nearest(dense, 1)[1].max()) + 2.0 / np.sqrt(len(dense))
    return layer, lateral, covering


def _on_shape_samples(shape, rng, n=20000):
    """Points of the (closed) shape: its boundary and interior."""
    lo, hi = shape.bounds()
    pts = rng.uniform(lo, hi, (20 * n, len(lo)))
    inside = pts[shape.contains(pts)][:n]
    if isinstance(shape, Box):
        # the boundary itself: random points with one coordinate on a face
        face = rng.uniform(lo, hi, (n, len(lo)))
        axis = rng.integers(0, len(lo), n)
        side = rng.integers(0, 2, n)
        face[np.arange(n), axis] = np.where(side == 0, lo[axis], hi[axis])
        return np.vstack([inside, face])
    if isinstance(shape, Ball):
        d = rng.standard_normal((n, len(lo)))
        return np.vstack([inside, shape.center + shape.radius * d / np.linalg.norm(
            d, axis=1, keepdims=True)])
    return inside


# ------------------------------------------------------------------ occupancy


THIN_SHAPES = {
    "thin-wall": Box([0.5, 0.1], [0.5004, 0.8]),
    "diagonal-thin-region": Region(lambda p: np.abs(p[:, 0] - p[:, 1]) < 0.003, [0.2, 0.2],
                                   [0.8, 0.8], 0.002),
    "disc": Ball([0.3, 0.6], 0.12),
    "tiny-disc": Ball([0.71, 0.33], 0.004),
    "point-box": Box([0.25, 0.25], [0.25, 0.25]),
}


@pytest.mark.parametrize("clearance", [0.0, 0.02], ids=["c0", "c0.02"])
@pytest.mark.parametrize("name", list(THIN_SHAPES))
def test_obstacle_occupies_every_cell_it_touches(learned, name, clearance):
    """The guarantee: every point of the obstacle (and, with a clearance c, every point within
    c of it) has an occupied nearest node, so no free cell meets the obstacle and a thin wall
    cannot be slipped through."""
    layer, _, _ = learned
    shape = THIN_SHAPES[name]
    rng = np.random.default_rng(1)
    mask = occupy_obstacle(layer, shape, clearance=clearance)
    pts = _on_shape_samples(shape, rng)
    if clearance > 0:
        d = rng.standard_normal(pts.shape)
        pts = pts + clearance * rng.random((len(pts), 1)) * d / np.linalg.norm(
            d, axis=1, keepdims=True)
        if isinstance(shape, Region):
            pts = pts[np.all((pts >= shape.lower) & (pts <= shape.upper), axis=1)]
    assert np.all(mask[layer.predict(pts)])


@pytest.mark.parametrize("name", ["thin-wall", "disc", "tiny-disc"])
def test_obstacle_occupancy_is_not_too_conservative(learned, name):
    """Only nodes near the obstacle are marked: a node marked through boundary sample p has
    |n_i - p| <= D(p) + 2ρ + 2c <= R + 2ρ + 2c (R the covering radius, ρ the sample spacing,
    default 0.1 · median spacing)."""
    layer, _, covering = learned
    shape = THIN_SHAPES[name]
    rho = 0.1 * _median_spacing(layer.nodes_)
    mask = occupy_obstacle(layer, shape)
    dist = shape.distance(layer.nodes_)
    assert np.all(dist[mask] <= covering + 2 * rho + 1e-12)
    # and every node inside is marked
    assert np.all(mask[shape.contains(layer.nodes_)])


def test_occupy_point_is_a_coarse_code(learned):
    layer, _, _ = learned
    x = np.array([0.37, 0.52])
    w = occupy_point(layer, x, k=4)
    assert w.shape == (N_NODES,)
    assert np.count_nonzero(w) <= 4
    assert w.sum() == pytest.approx(1.0)
    assert np.argmax(w) == layer.predict(x[None])[0]
    np.testing.assert_array_equal(occupy_point(layer.nodes_, x, k=4), w)
    hard = occupy_point(layer, x)
    assert hard[layer.predict(x[None])[0]] == 1.0


@pytest.mark.parametrize("shape", [Box([0.2, 0.3], [0.4, 0.35]), Ball([0.5, 0.5], 0.2)],
                         ids=["box", "ball"])
def test_shape_signed_distance_is_exact(shape):
    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.2, 1.2, (2000, 2))
    lo, hi = shape.bounds()
    boundary = _on_shape_samples(shape, rng, n=40000)
    boundary = boundary[np.isclose(np.abs(shape.distance(boundary)), 0, atol=1e-12)]
    outside = ~shape.contains(pts)
    from scipy.spatial import cKDTree

    brute, _ = cKDTree(boundary).query(pts)
    d = shape.distance(pts)
    # exact distance <= distance to any boundary sample; the 40 000 random boundary samples
    # leave gaps of at most ~1e-3 on these perimeters (< 1.3), so brute - |d| stays below 5e-3
    assert np.all(np.abs(d) <= brute + 1e-12)
    assert np.all(np.abs(d) >= brute - 5e-3)
    np.testing.assert_array_equal(d[outside] > 0, True)
    assert np.all(d[~outside] <= 0)


@pytest.mark.parametrize(
    ("call", "error", "fragment"),
    [
        (lambda L: occupy_obstacle(L, Box([0, 0, 0], [1, 1, 1])), ValueError, "dimension"),
        (lambda L: occupy_obstacle(L, "wall"), TypeError, "shape must be"),
        (lambda L: Box([0.5, 0.5], [0.4, 0.6]), ValueError, "lower <= upper"),
        (lambda L: Ball([0.5, 0.5], -1.0), ValueError, "radius"),
        (lambda L: Region(3, [0, 0], [1, 1], 0.1), TypeError, "callable"),
        (lambda L: occupy_point(L, [0.5, 0.5, 0.5]), ValueError, "features"),
        (lambda L: occupy_obstacle(L, Ball([0.5, 0.5], 0.1), clearance=-1), ValueError,
         "clearance"),
    ],
    ids=["dim", "type", "box-order", "radius", "region-callable", "point-dim", "clearance"],
)
def test_occupancy_invalid_input_raises(learned, call, error, fragment):
    layer, _, _ = learned
    with pytest.raises(error, match=fragment):
        call(layer)


# ------------------------------------------------------------------ interneurons


def test_directed_connections_order_and_directions(learned):
    layer, lateral, _ = learned
    src, dst, directions = directed_connections(layer.nodes_, lateral.edges_)
    assert src.size == dst.size == 2 * len(lateral.edges_)
    order = np.lexsort((dst, src))
    np.testing.assert_array_equal(order, np.arange(src.size))
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0, rtol=1e-12)
    delta = layer.nodes_[dst] - layer.nodes_[src]
    np.testing.assert_allclose(np.einsum("ij,ij->i", directions, delta),
                               np.linalg.norm(delta, axis=1), rtol=1e-12)
    # the same ordering as the PDA map's (the control layer indexes interneurons by it)
    from pda_net._pda_map import directed_connections_csr

    _, src2, dst2, dir2 = directed_connections_csr(layer.nodes_, lateral.edges_)
    np.testing.assert_array_equal(src, src2)
    np.testing.assert_array_equal(dst, dst2)
    np.testing.assert_allclose(directions, dir2, rtol=1e-12)


def test_sense_is_antisymmetric(learned):
    layer, lateral, _ = learned
    src, dst, _ = directed_connections(layer.nodes_, lateral.edges_)
    a = np.random.default_rng(4).random(N_NODES)
    s = sense(a, src, dst)
    key = {(int(i), int(j)): c for c, (i, j) in enumerate(zip(src, dst, strict=True))}
    reverse = np.array([key[(int(j), int(i))] for i, j in zip(src, dst, strict=True)])
    np.testing.assert_array_equal(s, -s[reverse])


def test_speed_at_a_node_is_the_sum_of_its_downhill_interneurons(learned):
    layer, lateral, _ = learned
    a = np.random.default_rng(5).random(N_NODES)
    i = 17
    q = layer.nodes_[i]
    expected = np.zeros(2)
    for e in lateral.edges_:
        if i in e:
            j = e[1] if e[0] == i else e[0]
            d = layer.nodes_[j] - q
            expected += max(a[i] - a[j], 0.0) * d / np.linalg.norm(d)
    got = speed_at(q, layer, lateral.edges_, a, k=1, speed=None)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-15)
    unit = speed_at(q, layer, lateral.edges_, a, k=1, speed=2.0)
    np.testing.assert_allclose(unit, 2.0 * expected / np.linalg.norm(expected), rtol=1e-12)
    # batched queries agree with single ones
    many = Interneurons(layer, lateral.edges_).speed_at(layer.nodes_[:5], a, k=3)
    for r in range(5):
        np.testing.assert_allclose(many[r], speed_at(layer.nodes_[r], layer, lateral.edges_, a,
                                                     k=3), rtol=1e-12)


# ------------------------------------------------------------------ planning


def _bfs_connected(n, edges, blocked, start, goal):
    """Independent breadth-first search on the learned graph minus blocked nodes."""
    adjacency = [[] for _ in range(n)]
    for i, j in edges:
        adjacency[i].append(j)
        adjacency[j].append(i)
    seen = {start}
    queue = deque([start])
    while queue:
        u = queue.popleft()
        if u == goal:
            return True
        for v in adjacency[u]:
            if not blocked[v] and v not in seen:
                seen.add(v)
                queue.append(v)
    return False


def _min_distance_along(path, shapes, h):
    """Smallest signed distance to the obstacles over the polyline, sampled at h/20."""
    pts = [path[:1]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        m = max(1, int(np.ceil(20 * np.linalg.norm(b - a) / h)))
        pts.append(a + (np.arange(1, m + 1)[:, None] / m) * (b - a))
    pts = np.vstack(pts)
    return min(float(s.distance(pts).min()) for s in shapes)


def test_wall_across_the_square_disconnects(learned):
    layer, lateral, _ = learned
    planner = NetworkPlanner(layer, lateral)
    wall = Box([0.5, -0.1], [0.5005, 1.1])
    planner.set_plant([0.2, 0.5]).set_goal([0.8, 0.5]).set_obstacles([wall])
    result = planner.replan()
    assert not result.reachable
    assert planner.follow().status == "unreachable"
    # a gap of three node spacings lets the plan through, with no retraining
    gap = 3 * planner.spacing
    planner.set_obstacles([Box([0.5, -0.1], [0.5005, 0.5 - gap / 2]),
                           Box([0.5, 0.5 + gap / 2], [0.5005, 1.1])])
    assert planner.replan().reachable
    follow = planner.follow()
    assert follow.reached
    np.testing.assert_allclose(follow.path[-1], [0.8, 0.5])


def test_free_inflow_plans_once_for_every_start(learned):
    # inflow spread over every free node (beyond the paper): the map needs only the goal, a
    # plant move changes nothing, and the speed field leads every free start to the goal
    layer, lateral, _ = learned
    obstacles = [Ball([0.5, 0.5], 0.15), Box([0.2, 0.7], [0.35, 0.75])]
    planner = NetworkPlanner(layer, lateral, inflow="free")
    planner.set_goal([0.9, 0.85]).set_obstacles(obstacles)
    result = planner.replan()
    assert result.status == "converged" and result.info["source"] == "free"
    planner.set_plant([0.1, 0.1])
    again = planner.replan()  # the same map, whatever the plant
    np.testing.assert_allclose(again.activity, result.activity, rtol=0, atol=1e-12)
    for start in ([0.1, 0.1], [0.1, 0.9], [0.7, 0.2], [0.15, 0.5]):
        follow = planner.follow(start)
        assert follow.reached, (start, follow.message)
        np.testing.assert_allclose(follow.path[-1], [0.9, 0.85])
        margin = planner.clearance - follow.step / 2
        assert _min_distance_along(follow.path, obstacles, follow.step) >= margin - 1e-12
    # a start that a closed wall cuts off from the goal is unreachable, not an error
    planner.set_obstacles([Box([0.5, -0.1], [0.5005, 1.1])]).replan()
    assert planner.follow([0.2, 0.5]).status == "unreachable"
    with pytest.raises(ValueError, match="inflow must be"):
        NetworkPlanner(layer, lateral, inflow="everywhere")
    with pytest.raises(ValueError, match="follow needs x0 or set_plant"):
        NetworkPlanner(layer, lateral, inflow="free").set_goal([0.9, 0.9]).follow()


def test_warm_replan_matches_cold(learned):
    layer, lateral, _ = learned
    planner = NetworkPlanner(layer, lateral)
    planner.set_plant([0.1, 0.1]).set_goal([0.9, 0.8]).set_obstacles([Ball([0.5, 0.5], 0.15)])
    planner.replan()
    planner.set_obstacles([Ball([0.52, 0.5], 0.15)])
    warm = planner.replan()
    cold = NetworkPlanner(layer, lateral).set_plant([0.1, 0.1]).set_goal([0.9, 0.8])
    cold.set_obstacles([Ball([0.52, 0.5], 0.15)])
    np.testing.assert_allclose(warm.activity, cold.replan().activity, atol=1e-6)


def test_speed_field_is_an_sds_speed_field(learned):
    layer, lateral, _ = learned
    planner = NetworkPlanner(layer, lateral, speed=0.5, slow_radius=0.1)
    planner.set_plant([0.1, 0.1]).set_goal([0.9, 0.9])
    v = planner.speed_field(np.array([0.3, 0.3]))
    assert v.shape == (2,)
    assert np.linalg.norm(v) == pytest.approx(0.5)
    # heading toward the goal in free space (diagonal of the square): positive component
    assert v @ np.array([1.0, 1.0]) > 0
    near = planner.speed_field(np.array([0.9, 0.86]))
    assert np.linalg.norm(near) <= 0.5 * 0.04 / 0.1 + 1e-12


_coord = st.floats(0.05, 0.95)
_box = st.builds(lambda cx, cy, hx, hy: Box([cx - hx, cy - hy], [cx + hx, cy + hy]),
                 _coord, _coord, st.floats(0.01, 0.2), st.floats(0.01, 0.2))
_ball = st.builds(lambda cx, cy, r: Ball([cx, cy], r), _coord, _coord, st.floats(0.02, 0.18))
# thin walls, some spanning the whole square (these can disconnect it)
_wall = st.builds(
    lambda x, y0, y1, vertical: (Box([x, min(y0, y1)], [x + 0.002, max(y0, y1)]) if vertical
                                 else Box([min(y0, y1), x], [max(y0, y1), x + 0.002])),
    _coord, st.floats(-0.1, 1.1), st.floats(-0.1, 1.1), st.booleans())


def _gap_wall(x, centre, gap, vertical):
    """Two thin walls across the whole square leaving a gap (width 0: a closed wall)."""
    lo, hi = centre - gap / 2, centre + gap / 2
    if vertical:
        return [Box([x, -0.1], [x + 0.002, lo]), Box([x, hi], [x + 0.002, 1.1])]
    return [Box([-0.1, x], [lo, x + 0.002]), Box([hi, x], [1.1, x + 0.002])]


_across = st.builds(_gap_wall, _coord, st.floats(0.15, 0.85),
                    st.one_of(st.just(0.0), st.floats(0.0, 0.3)), st.booleans())
_layout = st.builds(lambda a, b: a + [s for pair in b for s in pair],
                    st.lists(st.one_of(_box, _ball, _wall), min_size=0, max_size=4),
                    st.lists(_across, min_size=0, max_size=2)).filter(len)


@settings(max_examples=80, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(obstacles=_layout, plant=st.tuples(_coord, _coord), goal=st.tuples(_coord, _coord))
def test_following_reaches_goal_iff_free_space_connects(learned, obstacles, plant, goal):
    layer, lateral, covering = learned
    planner = NetworkPlanner(layer, lateral)
    planner.set_plant(plant).set_goal(goal).set_obstacles(obstacles)
    blocked = planner.blocked
    start, end = layer.predict(np.array([plant, goal]))
    assume(not blocked[start] and not blocked[end])
    result = planner.replan()
    connected = _bfs_connected(N_NODES, lateral.edges_, blocked, int(start), int(end))
    assert result.reachable == connected
    follow = planner.follow()
    if not connected:
        assert follow.status == "unreachable"
    else:
        assert follow.status == "reached", follow.message
        np.testing.assert_allclose(follow.path[-1], goal)
        # safety margin from the argument in pda_net._planning: every segment point is within
        # h/2 of a vertex lying in a free cell, which keeps the clearance c from obstacles
        margin = planner.clearance - follow.step / 2
        assert _min_distance_along(follow.path, obstacles, follow.step) >= margin - 1e-12
        # the premises of that argument: vertices in free cells, at most one step apart
        assert np.all(~blocked[layer.predict(follow.path)])
        assert np.linalg.norm(np.diff(follow.path, axis=0), axis=1).max() <= follow.step * (
            1 + 1e-12)

    # Continuous free space on a fine grid: where it connects plant and goal with room to
    # spare, the learned graph must connect them too. A grid point farther than
    # δ = 3R + 2ρ + 2c + g from every obstacle has a free winner (R: covering radius,
    # ρ: occupancy sample spacing, c: clearance, g: grid step; one extra R lets a route detour
    # around a sliver Delaunay edge that ageing dropped).
    g = 1 / 200
    axis = np.arange(g / 2, 1, g)
    grid = np.stack(np.meshgrid(axis, axis, indexing="ij"), axis=-1).reshape(-1, 2)
    dist = np.min([s.distance(grid) for s in obstacles], axis=0).reshape(len(axis), len(axis))
    rho = 0.1 * planner.spacing
    delta = 3 * covering + 2 * rho + 2 * planner.clearance + g
    labels, _ = ndimage.label(dist > delta)
    cell = np.clip((np.array([plant, goal]) / g).astype(int), 0, len(axis) - 1)
    lp, lg = labels[tuple(cell[0])], labels[tuple(cell[1])]
    if lp > 0 and lp == lg:
        assert connected


def test_figures_show_the_learned_graph_and_the_path(learned):
    from matplotlib.collections import LineCollection

    from pda_net._plotting_geometry import _pyplot, plot_planning

    layer, lateral, _ = learned
    planner = NetworkPlanner(layer, lateral)
    planner.set_plant([0.1, 0.1]).set_goal([0.9, 0.9]).set_obstacles([Ball([0.5, 0.5], 0.2)])
    follow = planner.follow()
    fig = plot_planning(planner, follow)
    try:
        axes = fig.axes
        graph_lines = [c for c in axes[0].collections if isinstance(c, LineCollection)]
        assert len(graph_lines[0].get_segments()) == len(lateral.edges_)
        quiver = [c for c in axes[2].collections if c.__class__.__name__ == "Quiver"][0]
        assert quiver.N == int((planner._free & (np.linalg.norm(
            planner.interneurons.node_vectors(planner.result_.activity, ~planner._free),
            axis=1) > 0)).sum())
        path_line = [ln for ln in axes[3].lines if len(ln.get_xdata()) == len(follow.path)][0]
        np.testing.assert_array_equal(path_line.get_xydata(), follow.path)
    finally:
        _pyplot().close(fig)


def test_following_in_3d_avoids_a_sphere_and_a_slab():
    """The same machinery in a 3-D configuration space (the arm's case)."""
    rng = np.random.default_rng(7)
    layer = GeometryLayer(600, random_state=0)
    lateral = LateralConnections()
    layer.fit(rng.random((180000, 3)), lateral=lateral)
    # the slab blocks the way except above y = 0.8; plant and goal are kept more than the
    # occupancy reach (covering radius ~0.15 plus margins) from the obstacles
    obstacles = [Ball([0.62, 0.5, 0.5], 0.2), Box([0.35, 0.0, 0.0], [0.4, 0.8, 1.0])]
    planner = NetworkPlanner(layer, lateral)
    planner.set_plant([0.08, 0.2, 0.5]).set_goal([0.92, 0.92, 0.92]).set_obstacles(obstacles)
    assert planner.replan().reachable
    follow = planner.follow()
    assert follow.reached
    margin = planner.clearance - follow.step / 2
    assert _min_distance_along(follow.path, obstacles, follow.step) >= margin - 1e-12


def test_interneurons_fire_at_every_free_node_but_the_goal(learned):
    """The equilibrium map has no local minimum off the goal (every free node except the goal
    nodes has a strictly lower neighbour), so at every such node some interneuron fires
    (a_i − a_j > 0) and the speed field at the node is non-zero."""
    layer, lateral, _ = learned
    planner = NetworkPlanner(layer, lateral, goal_k=1)
    planner.set_plant([0.15, 0.2]).set_goal([0.85, 0.75])
    planner.set_obstacles([Ball([0.5, 0.5], 0.18), Box([0.2, 0.6], [0.7, 0.63])])
    result = planner.replan()
    vectors = planner.interneurons.node_vectors(result.activity, blocked=~planner._free)
    goal_nodes = result.sink > 0
    check = planner._free & ~goal_nodes
    assert check.sum() > 200
    assert np.all(np.linalg.norm(vectors[check], axis=1) > 0)


@pytest.mark.parametrize(
    ("setup", "error", "fragment"),
    [
        (lambda p: p.replan(), ValueError, "set_plant and set_goal"),
        (lambda p: p.set_plant([0.5, 0.5]).set_goal([0.9, 0.9])
         .set_obstacles([Ball([0.5, 0.5], 0.1)]).replan(), ValueError, "plant at"),
        (lambda p: p.set_plant([0.1, 0.1]).set_goal([0.5, 0.5])
         .set_obstacles([Ball([0.5, 0.5], 0.1)]).replan(), ValueError, "goal at"),
        (lambda p: p.set_plant([0.1, 0.1, 0.1]), ValueError, "features"),
        (lambda p: p.set_blocked(np.zeros(3, dtype=bool)), ValueError, "mask"),
        (lambda p: p.set_obstacles(["wall"]), TypeError, "shape must be"),
        (lambda p: p.set_plant([0.1, 0.1]).set_goal([0.9, 0.9]).follow(step=-1.0), ValueError,
         "step"),
    ],
    ids=["no-plant", "plant-in-obstacle", "goal-in-obstacle", "plant-dim", "mask-shape",
         "bad-shape", "negative-step"],
)
def test_planner_invalid_input_raises(learned, setup, error, fragment):
    layer, lateral, _ = learned
    with pytest.raises(error, match=fragment):
        setup(NetworkPlanner(layer, lateral))


def test_planner_rejects_a_graph_of_another_size(learned):
    import planners

    layer, _, _ = learned
    with pytest.raises(ValueError, match="nodes"):
        NetworkPlanner(layer, planners.Graph(layer.nodes_[:10], [[0, 1]]))
    with pytest.raises(TypeError, match="GeometryLayer"):
        NetworkPlanner(layer.nodes_, [[0, 1]])


def test_facet_points_lie_on_the_common_voronoi_facet(learned):
    """The detour point of a certified move between connected nodes i, j is equidistant from
    both and no other node is closer to it: it lies on the facet Vor(i) ∩ Vor(j)."""
    layer, lateral, _ = learned
    planner = NetworkPlanner(layer, lateral)
    nodes = layer.nodes_
    for i, j in lateral.edges_[::25]:
        f = planner._facet_point(int(i), int(j))
        assert f is not None
        d = np.linalg.norm(nodes - f, axis=1)
        scale = np.linalg.norm(nodes[i] - nodes[j])
        assert abs(d[i] - d[j]) <= 1e-9 * scale
        assert d.min() >= d[i] - 1e-9 * scale


@pytest.mark.parametrize("patience", [1, 3], ids=["patience1", "patience3"])
def test_certified_discrete_moves_alone_reach_the_goal_safely(learned, patience):
    """With no patience the follower makes (almost) only certified node-to-node moves; they
    must be just as safe and still arrive."""
    layer, lateral, _ = learned
    obstacles = [Box([0.3, 0.0], [0.33, 0.7]), Box([0.62, 0.3], [0.65, 1.0])]
    planner = NetworkPlanner(layer, lateral)
    planner.set_plant([0.1, 0.1]).set_goal([0.9, 0.9]).set_obstacles(obstacles)
    follow = planner.follow(patience=patience, max_fallbacks=1)
    assert follow.reached
    assert follow.n_fallback_moves >= 1
    margin = planner.clearance - follow.step / 2
    assert _min_distance_along(follow.path, obstacles, follow.step) >= margin - 1e-12
    steps = np.linalg.norm(np.diff(follow.path, axis=0), axis=1)
    assert steps.max() <= follow.step * (1 + 1e-12)


def test_demo_runs_in_quick_mode(tmp_path):
    """The obstacle-avoidance demo (short mode): figures written, both layouts reached, the
    closed wall reported unreachable."""
    import pathlib
    import subprocess
    import sys

    demo = pathlib.Path(__file__).resolve().parents[1] / "demos" / "pda_obstacle_avoidance.py"
    out = subprocess.run([sys.executable, str(demo), "--quick", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=120, check=True).stdout
    for name in ("pda_geometry", "pda_planning_walls", "pda_planning_walls_moved"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
    assert out.count("path reached") == 2
    assert "[closed wall] reachable False, path unreachable" in out
