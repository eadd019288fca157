"""Paths from activity maps (descent, streamlines) and the shortest-path baselines."""

from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planners import (
    GridGraph,
    bfs_reachable,
    descent_path,
    dfs_maze,
    distance_map,
    load_map,
    path_length,
    random_blocks,
    serpentine_maze,
    shortest_path,
    solve_activity,
    speed_field,
    streamline,
)


def _plan(blocked, start, goal, **grid):
    graph = GridGraph(blocked.shape, **grid)
    s, t = graph.index(np.array(start)), graph.index(np.array(goal))
    return graph, s, t, solve_activity(graph, s, t, blocked, method="direct")


def _bfs_hops(blocked, start):
    """Plain breadth-first search on the 4-connected free cells: hop counts (oracle)."""
    hops = np.full(blocked.shape, -1)
    hops[start] = 0
    queue = deque([start])
    while queue:
        r, c = queue.popleft()
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            nr, nc = r + dr, c + dc
            inside = 0 <= nr < blocked.shape[0] and 0 <= nc < blocked.shape[1]
            if inside and not blocked[nr, nc] and hops[nr, nc] < 0:
                hops[nr, nc] = hops[r, c] + 1
                queue.append((nr, nc))
    return hops


MAPS = {
    "serpentine": (serpentine_maze(15, corridor=1), (0, 0), (14, 14)),
    "dfs-maze": (dfs_maze(17, seed=4), (1, 1), (15, 15)),
    "blocks": (random_blocks(18, 0.3, seed=2, keep_free=[(0, 0), (17, 17)]), (0, 0), (17, 17)),
}


@pytest.mark.parametrize("name", list(MAPS))
def test_descent_path_is_a_free_strictly_descending_walk_to_the_goal(name):
    blocked, start, goal = MAPS[name]
    graph, s, t, result = _plan(blocked, start, goal)
    path = descent_path(graph, result)
    assert path.reached, path.message
    assert path.nodes[0] == s and path.nodes[-1] == t
    assert not blocked.ravel()[path.nodes].any()
    steps = np.abs(np.diff(graph.cell(path.nodes), axis=0)).sum(axis=1)
    assert np.all(steps == 1)  # every step is one lateral connection
    assert np.all(np.diff(result.activity[path.nodes]) < 0)
    assert path.length == pytest.approx(len(path.nodes) - 1)


@pytest.mark.parametrize("name", list(MAPS))
def test_shortest_path_length_equals_bfs_hops_and_bounds_descent(name):
    blocked, start, goal = MAPS[name]
    graph, s, t, result = _plan(blocked, start, goal)
    best = shortest_path(graph, s, t, blocked)
    assert best.reachable
    assert best.length == _bfs_hops(blocked, start)[goal]  # unit spacing: length = hops
    assert best.nodes[0] == s and best.nodes[-1] == t
    assert path_length(graph, best.nodes) == pytest.approx(best.length)
    assert descent_path(graph, result).length >= best.length


@pytest.mark.parametrize("name", ["serpentine", "dfs-maze"])
def test_descent_in_a_perfect_maze_is_the_unique_path(name):
    # A perfect maze has one simple path between two cells, so descent = shortest.
    blocked, start, goal = MAPS[name]
    graph, s, t, result = _plan(blocked, start, goal)
    np.testing.assert_array_equal(descent_path(graph, result).nodes,
                                  shortest_path(graph, s, t, blocked).nodes)


def test_distance_map_matches_bfs():
    blocked, start, goal = MAPS["blocks"]
    graph = GridGraph(blocked.shape)
    distance = distance_map(graph, graph.index(np.array(goal)), blocked).reshape(blocked.shape)
    hops = _bfs_hops(blocked, goal).astype(float)
    hops[hops < 0] = np.inf
    np.testing.assert_array_equal(distance, hops)


def test_anisotropic_spacing_lengths_are_euclidean():
    blocked = np.zeros((4, 6), dtype=bool)
    graph = GridGraph(blocked.shape, spacing=(2.0, 0.5))
    best = shortest_path(graph, graph.index(np.array([0, 0])), graph.index(np.array([3, 5])))
    assert best.length == pytest.approx(3 * 2.0 + 5 * 0.5)


def test_periodic_seam_is_used_when_shorter():
    blocked = np.zeros((3, 12), dtype=bool)
    graph, s, t, result = _plan(blocked, (1, 1), (1, 10), periodic=(False, True))
    path = descent_path(graph, result)
    best = shortest_path(graph, s, t, blocked)
    assert best.length == 3.0  # 1 -> 0 -> 11 -> 10 across the seam
    assert path.reached and path.length == pytest.approx(3.0)


@pytest.mark.parametrize("turns", [0, -2, 1], ids=["in-range", "two-periods-below", "one-above"])
def test_periodic_streamline_positions_stay_in_the_grid(turns):
    blocked = np.zeros((10, 30), dtype=bool)
    graph, s, t, result = _plan(blocked, (5, 1), (5, 28), periodic=(False, True))
    start = graph.positions[s] + np.array([0.0, turns * 30.0])  # the same point, wrapped
    line = streamline(speed_field(graph, result), start, result=result)
    assert line.reached, line.message
    columns = line.positions[:, 1]
    assert np.all((columns >= -0.5) & (columns < 29.5))  # cell boxes of columns 0..29
    np.testing.assert_array_equal(line.positions[-1], graph.positions[t])
    # the short way round: 3 columns, each point within a step of the last one once the
    # seam is unwrapped; the steps sum to the length up to a few ulps of |q| <= 30 per point
    steps = np.diff(line.positions, axis=0)
    steps[:, 1] -= 30.0 * np.rint(steps[:, 1] / 30.0)
    lengths = np.linalg.norm(steps, axis=1)
    assert np.all(lengths <= 0.5 + 1e-12)  # a step of 0.25, the goal radius of 0.5
    assert np.sum(lengths) == pytest.approx(line.length, rel=0,
                                            abs=8 * len(lengths) * 30.0 * np.finfo(float).eps)
    assert 3.0 - 1e-12 <= line.length < 4.0  # 3 columns at least; the long way is 27


def test_unreachable_goal_everywhere_agrees():
    blocked = np.zeros((7, 9), dtype=bool)
    blocked[:, 4] = True
    graph, s, t, result = _plan(blocked, (3, 0), (3, 8))
    assert not result.reachable
    assert not bfs_reachable(graph, s, t, blocked)
    assert descent_path(graph, result).status == "unreachable"
    assert not shortest_path(graph, s, t, blocked).reachable
    assert streamline(speed_field(graph, result, goal=t), graph.positions[s],
                      result=result).status == "unreachable"


def test_straight_streamline_on_a_symmetry_axis():
    # Plant and goal on the mirror line of a room: the field has no row component there, so
    # the streamline is the straight segment (length = distance, up to round-off).
    blocked = np.zeros((21, 31), dtype=bool)
    graph, s, t, result = _plan(blocked, (10, 4), (10, 26))
    line = streamline(speed_field(graph, result), graph.positions[s], result=result)
    assert line.reached
    np.testing.assert_allclose(line.positions[:, 0], 10.0, atol=1e-9)
    assert line.length == pytest.approx(22.0, abs=1e-9)


@pytest.mark.parametrize("corridor", [1, 3], ids=["corridor1", "corridor3"])
def test_streamline_threads_a_serpentine_maze(corridor):
    blocked = serpentine_maze(9 * corridor, corridor=corridor, wall=corridor)
    free = np.argwhere(~blocked)
    graph, s, t, result = _plan(blocked, tuple(free[0]), tuple(free[-1]))
    line = streamline(speed_field(graph, result), graph.positions[s], result=result)
    assert line.reached, line.message
    cells = graph.locate(line.positions, clip=True)
    assert not blocked[cells[:, 0], cells[:, 1]].any()
    # A continuous path can cut corners but is never shorter than the straight distance and
    # never longer than the 4-connected unique corridor path.
    best = shortest_path(graph, s, t, blocked).length
    assert np.linalg.norm(graph.positions[t] - graph.positions[s]) <= line.length <= best


def test_streamline_stalls_in_a_flat_pocket():
    # A dead-end pocket carries no current: starting there, the field vanishes.
    blocked = np.ones((5, 12), dtype=bool)
    blocked[2, :] = False
    blocked[1:4, 8:11] = False
    blocked[2, 8] = False
    blocked[1:4, 7] = True
    blocked[2, 7] = False
    graph, s, t, result = _plan(blocked, (2, 0), (2, 6))
    field = speed_field(graph, result)
    line = streamline(field, graph.positions[graph.index(np.array([3, 10]))], result=result)
    assert line.status == "stalled"


def test_streamline_with_no_practical_length_limit_reaches_the_goal():
    # max_length 1e308: its step count (4 max_length / step) is past int64 and was an
    # OverflowError; the walk ends at the goal long before any such count
    blocked = np.zeros((6, 20), dtype=bool)
    graph, s, t, result = _plan(blocked, (2, 0), (3, 19))
    line = streamline(speed_field(graph, result), graph.positions[s], result=result,
                      max_length=1e308)
    assert line.status == "reached"
    assert line.length < 2 * 21


@pytest.mark.parametrize(
    ("call", "error", "fragment"),
    [
        (lambda g, r: descent_path(g, r, start=10_000), ValueError, "start must be in"),
        (lambda g, r: descent_path(g, r, start=1.5), TypeError, "start must be a node index"),
        (lambda g, r: descent_path(g, r, start=int(np.flatnonzero(r.blocked)[0])), ValueError,
         "obstacle"),
        (lambda g, r: descent_path(g, r.activity), ValueError, "goal is required"),
        (lambda g, r: shortest_path(g, int(np.flatnonzero(r.blocked)[0]), 0, r.blocked),
         ValueError, "obstacle"),
        (lambda g, r: shortest_path(g, [], 0), ValueError, "at least one node"),
        (lambda g, r: shortest_path(g, 0, g.n_nodes), ValueError, "out of range"),
        (lambda g, r: shortest_path(g, 0.0, 1), TypeError, "integers"),
        (lambda g, r: shortest_path(g, 0, 1, np.zeros(4, dtype=bool)), ValueError, "blocked"),
        (lambda g, r: streamline(speed_field(g, r), [0.0], result=r), ValueError, "start"),
        (lambda g, r: streamline(speed_field(g, r), g.positions[np.flatnonzero(r.blocked)[0]],
                                 result=r), ValueError, "obstacle"),
        (lambda g, r: streamline(speed_field(g, r), g.positions[0], step=-1.0, result=r),
         ValueError, "positive"),
    ],
    ids=["start-range", "start-type", "start-blocked", "bare-map-no-goal", "sp-blocked",
         "sp-empty", "sp-range", "sp-type", "sp-mask", "sl-shape", "sl-blocked", "sl-step"],
)
def test_path_functions_reject_bad_input(call, error, fragment):
    blocked, start, goal = MAPS["blocks"]
    graph, _, _, result = _plan(blocked, start, goal)
    with pytest.raises(error, match=fragment):
        call(graph, result)


@pytest.mark.parametrize("seed", range(6))
def test_streamline_reaches_the_goal_through_random_blocks_in_free_cells(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(12, 30))
    for _ in range(20):  # redraw until the corners are connected
        blocked = random_blocks(n, rng.uniform(0.1, 0.4), block_size=(1, 5), seed=rng,
                                keep_free=[(0, 0), (n - 1, n - 1)])
        graph, s, t, result = _plan(blocked, (0, 0), (n - 1, n - 1))
        if result.reachable:
            break
    line = streamline(speed_field(graph, result), graph.positions[s], result=result)
    assert line.reached, line.message
    cells = np.rint(line.positions).astype(int)
    assert np.all((cells >= 0) & (cells < n))
    assert not blocked[cells[:, 0], cells[:, 1]].any()


# -- maps ------------------------------------------------------------------------------------
def _free_edges(blocked):
    return int((~blocked[1:] & ~blocked[:-1]).sum() + (~blocked[:, 1:] & ~blocked[:, :-1]).sum())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dfs_maze_is_a_perfect_maze(seed):
    # A spanning tree of its free cells: connected, and one edge fewer than cells.
    blocked = dfs_maze(19, seed=seed)
    graph = GridGraph(blocked.shape)
    n_components, _ = graph.connected_components(blocked)
    assert n_components == 1
    assert _free_edges(blocked) == int((~blocked).sum()) - 1
    np.testing.assert_array_equal(blocked, dfs_maze(19, seed=seed))  # same seed, same maze
    assert not np.array_equal(blocked, dfs_maze(19, seed=seed + 10))


@settings(max_examples=40, deadline=None)
@given(rows=st.integers(3, 40), cols=st.integers(3, 40), seed=st.integers(0, 2**32 - 1))
def test_dfs_maze_search_matches_its_python_twin(rows, cols, seed):
    from planners import _maps

    n_r, n_c = (rows - 1) // 2, (cols - 1) // 2
    draws = _maps._maze_draws(seed, n_r, n_c)
    fast, slow = np.ones((rows, cols), dtype=bool), np.ones((rows, cols), dtype=bool)
    _maps._carve(fast, n_r, n_c, draws)
    _maps._carve_reference(slow, n_r, n_c, draws)
    np.testing.assert_array_equal(fast, slow)
    # a draw in [0, 12) modulo 1..4 options picks each option equally often
    assert all(np.all(np.bincount(np.arange(_maps.DRAW_RANGE) % m) == _maps.DRAW_RANGE // m)
               for m in range(1, 5))


def test_serpentine_maze_is_one_corridor():
    blocked = serpentine_maze((13, 10), corridor=1, wall=1)
    assert _free_edges(blocked) == int((~blocked).sum()) - 1
    assert GridGraph(blocked.shape).connected_components(blocked)[0] == 1


def test_random_blocks_density_and_kept_cells():
    blocked = random_blocks((30, 40), 0.3, seed=0, keep_free=[(0, 0), (29, 39)], margin=1)
    assert 0.3 <= blocked.mean() < 0.4  # stops at the first box that reaches the target
    assert not blocked[:2, :2].any() and not blocked[-2:, -2:].any()
    cube = random_blocks((8, 9, 10), 0.2, seed=1)
    assert cube.shape == (8, 9, 10) and cube.mean() >= 0.2


def test_load_map_reads_dark_as_obstacle(tmp_path):
    from PIL import Image

    rgba = np.zeros((4, 5, 4), dtype=np.uint8)
    rgba[..., 3] = 255
    rgba[0, :, :3] = 255  # white row: free
    rgba[1, :, :3] = 100  # dark grey: obstacle at threshold 0.5
    rgba[2, :, 3] = 0  # transparent: free
    rgba[3, :, :3] = 200  # light grey: free
    Image.fromarray(rgba, mode="RGBA").save(tmp_path / "m.png")
    blocked = load_map(tmp_path / "m.png")
    np.testing.assert_array_equal(blocked.any(axis=1), [False, True, False, False])
    assert load_map(tmp_path / "m.png", threshold=0.9)[3].all()


@pytest.mark.parametrize(
    ("dtype", "full", "suffix"),
    [(np.uint16, 65535, "png"), (">u2", 65535, "tif"), (np.int32, 65535, "tif"),
     (np.float32, 1.0, "tif")],
    ids=["I;16-png", "I;16B-tiff", "I-tiff", "F-tiff"],
)
def test_load_map_scales_wide_greyscale_by_its_full_range(tmp_path, dtype, full, suffix):
    from PIL import Image

    # rows at 0.3 and just under / over the threshold 0.5 of the full scale, and white; one
    # 16-bit step is 1.5e-5 of it, far from the 4e-3 margin either side
    levels = np.array([0.3, 0.496, 0.504, 1.0]) * full
    pixels = np.repeat(levels[:, None], 5, axis=1).astype(dtype)
    Image.fromarray(pixels).save(tmp_path / f"m.{suffix}")
    blocked = load_map(tmp_path / f"m.{suffix}")
    np.testing.assert_array_equal(blocked.all(axis=1), [True, True, False, False])
    np.testing.assert_array_equal(blocked.any(axis=1), [True, True, False, False])


def test_load_map_16bit_transparent_value_is_free(tmp_path):
    from PIL import Image

    pixels = np.full((3, 4), 65535, dtype=np.uint16)
    pixels[1] = 0
    pixels[2] = 1000
    Image.fromarray(pixels).save(tmp_path / "m.png", transparency=0)
    np.testing.assert_array_equal(load_map(tmp_path / "m.png").any(axis=1),
                                  [False, False, True])


def test_load_map_refuses_float_pixels_outside_unit_range(tmp_path):
    from PIL import Image

    Image.fromarray(np.full((2, 2), 255.0, dtype=np.float32)).save(tmp_path / "m.tif")
    with pytest.raises(ValueError, match=r"mode F pixel values must lie in \[0, 1\]"):
        load_map(tmp_path / "m.tif")


def test_load_map_reads_mode_i_as_16bit_and_refuses_wider_values(tmp_path):
    from PIL import Image

    # a 32-bit integer TIFF opens as mode I; 70000 is above the 16-bit range it is read in
    Image.fromarray(np.full((2, 2), 70000, dtype=np.int32)).save(tmp_path / "m.tif")
    with Image.open(tmp_path / "m.tif") as image:
        assert image.mode == "I"
    with pytest.raises(ValueError, match=r"\[0, 65535\].*mode I is read as 16-bit data"):
        load_map(tmp_path / "m.tif")


@pytest.mark.parametrize(
    ("call", "error", "fragment"),
    [
        (lambda: dfs_maze(2), ValueError, "at least 3"),
        (lambda: serpentine_maze(5, corridor=0), ValueError, "at least 1"),
        (lambda: random_blocks(10, 0.95), ValueError, "density"),
        (lambda: random_blocks(10, 0.2, block_size=(3, 2)), ValueError, "block_size"),
        (lambda: random_blocks(10, 0.2, keep_free=[(10, 0)]), ValueError, "outside the map"),
        (lambda: load_map("no/such.png"), FileNotFoundError, "not found"),
        (lambda: load_map("x.png", threshold=1.5), ValueError, "threshold"),
    ],
    ids=["maze-small", "corridor", "density", "block-size", "keep-free", "missing", "threshold"],
)
def test_map_generators_reject_bad_arguments(call, error, fragment):
    with pytest.raises(error, match=fragment):
        call()


@pytest.mark.parametrize("seed", range(4))
def test_streamline_reaches_the_goal_in_3d_obstacle_fields(seed):
    rng = np.random.default_rng(100 + seed)
    for _ in range(20):  # redraw until the corners are connected
        blocked = random_blocks((10, 11, 12), 0.25, block_size=(1, 4), seed=rng,
                                keep_free=[(0, 0, 0), (9, 10, 11)])
        graph, s, t, result = _plan(blocked, (0, 0, 0), (9, 10, 11))
        if result.reachable:
            break
    line = streamline(speed_field(graph, result), graph.positions[s], result=result)
    assert line.reached, line.message
    cells = graph.locate(line.positions, clip=True)
    assert not blocked[tuple(cells.T)].any()


@pytest.mark.parametrize("kwargs", [
    {"shape": (5, 7)},
    {"shape": (4, 6, 3), "spacing": (0.1, 0.3, 2.0), "periodic": (False, True, True),
     "origin": (0.1, -3.0, 7.0)},
    {"shape": (9,), "periodic": True},
])
def test_grid_edge_lengths_match_their_positions(kwargs):
    from planners import _baselines

    shape = kwargs.pop("shape")
    graph = GridGraph(shape, **kwargs)
    fast = _baselines.edge_lengths(graph)
    # the positions' differences round the spacing (0.1 * 3 - 0.1 * 2 is not 0.1)
    np.testing.assert_allclose(fast, _baselines._edge_lengths_from_positions(graph),
                               rtol=1e-14)
    assert fast.shape == (graph.n_edges,)
