"""The first guess after an obstacle move (planners._local_ball): the compiled ball search
and exits check against scipy's shortest paths, the ball's system against the Laplacian
restricted to it, and the corridor physics that makes a ball pay where a box did not."""

import functools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import shortest_path

from planners import GridGraph, OnlinePlanner, serpentine_maze, solve_activity
from planners import _local_ball as lb
from planners import _local_correction as lc
from planners._baselines import free_adjacency
from planners._refresh import dilate


def graph_distance(graph, blocked, seeds):
    """The slow twin: hops from the nearest seed through free cells (inf: not reached)."""
    adjacency = free_adjacency(graph, blocked)
    return shortest_path(adjacency, unweighted=True, indices=seeds).min(axis=0)


@settings(max_examples=60, deadline=None)
@given(shape=st.sampled_from([(9, 11), (1, 13), (6, 5, 7), (2, 9, 3)]),
       periodic=st.lists(st.booleans(), min_size=3, max_size=3),
       density=st.sampled_from([0.0, 0.2, 0.4]), seed=st.integers(0, 10_000),
       n_seeds=st.integers(1, 3), radius=st.integers(0, 7))
def test_the_ball_is_the_free_cells_within_graph_distance(shape, periodic, density, seed,
                                                          n_seeds, radius):
    rng = np.random.default_rng(seed)
    # (a periodic axis needs 3 cells or more)
    periodic = [p and n >= 3 for p, n in zip(periodic[: len(shape)], shape, strict=True)]
    graph = GridGraph(shape, periodic=periodic)
    blocked = rng.random(graph.n_nodes) < density
    free = np.flatnonzero(~blocked)
    if free.size == 0:
        return
    seeds = rng.choice(free, min(n_seeds, free.size), replace=False)
    distance = graph_distance(graph, blocked, seeds)
    cells, last, opens = lb.grid_ball(graph, ~blocked, seeds, radius, graph.n_nodes)
    np.testing.assert_array_equal(cells, np.flatnonzero(distance <= radius))
    np.testing.assert_array_equal(last, np.flatnonzero(distance == radius))
    assert opens == bool(np.any(distance == radius + 1))
    too_many = np.count_nonzero(distance <= radius) - 1
    if too_many >= 1:
        assert lb.grid_ball(graph, ~blocked, seeds, radius, too_many) is None


@settings(max_examples=80, deadline=None)
@given(shape=st.lists(st.integers(1, 9), min_size=1, max_size=3), seed=st.integers(0, 2**31),
       radius=st.integers(0, 5), data=st.data())
def test_the_compiled_ball_system_is_its_scipy_twin(shape, seed, radius, data):
    shape = tuple(shape)
    periodic = tuple(data.draw(st.booleans()) and n >= 3 for n in shape)  # (3 at least)
    rng = np.random.default_rng(seed)
    graph = GridGraph(shape, spacing=rng.uniform(0.5, 2.0, len(shape)), periodic=periodic)
    blocked = rng.random(graph.n_nodes) < 0.25
    free = np.flatnonzero(~blocked)
    if free.size == 0:
        return
    cells, _, _ = lb.grid_ball(graph, ~blocked, free[[0]], radius, graph.n_nodes)
    degree = graph.degree(blocked)
    got = lb._ball_system(graph, degree, cells)
    want = lb._ball_system_reference(graph, degree, cells)
    np.testing.assert_array_equal(got.toarray(), want.toarray())
    checked = got.copy()
    checked.has_sorted_indices = False
    checked.sort_indices()  # what the flag claims: the columns are in order already
    np.testing.assert_array_equal(checked.indices, got.indices)


@pytest.mark.parametrize("periodic", [False, True])
def test_the_ball_system_is_the_laplacian_restricted_to_the_ball(periodic):
    rng = np.random.default_rng(3)
    graph = GridGraph((30, 26), spacing=(1.0, 1.6), periodic=periodic)
    blocked = rng.random(graph.n_nodes) < 0.2
    free = np.flatnonzero(~blocked)
    cells, _, _ = lb.grid_ball(graph, ~blocked, free[[0, -1]], 6, graph.n_nodes)
    degree = graph.degree(blocked)  # the Neumann diagonal: conductance to free neighbours
    got = lb._ball_system(graph, degree, cells).toarray()
    laplacian = graph.laplacian(blocked).tocsr()
    np.testing.assert_allclose(got, laplacian[cells][:, cells].toarray(), rtol=1e-15)


def corridor_obstacle_planner(n=200, local=True):
    """A planner on a serpentine maze (corridors of 8, walls of 2) converged with a one-cell
    obstacle mid-corridor, the mask with that obstacle one cell further along it, and the
    two cells (before, after)."""
    maze = serpentine_maze(n, corridor=8, wall=2)
    graph = GridGraph(maze.shape)
    free = np.flatnonzero(~maze.reshape(-1))
    row = int(np.flatnonzero(~maze[:, n // 2])[n // 20 * 4 + 3])  # a corridor's row
    cells = [graph.index(np.array([row, column])) for column in (n // 2, n // 2 + 1)]
    masks = []
    for cell in cells:
        mask = maze.reshape(-1).copy()
        mask[cell] = True
        masks.append(mask)
    planner = OnlinePlanner(graph, method="multigrid", rtol=1e-9, local_correction=local)
    planner.set_blocked(masks[0])
    planner.set_source(int(free[0]))
    planner.set_sink(int(free[-1]))
    planner.update()
    return graph, planner, masks[1], cells


def test_an_obstacle_moving_along_a_corridor_needs_no_iteration():
    # along the corridor the change dies out like its slowest transverse mode,
    # exp(-pi r / w) for a width w: the ball follows the corridor and contains it
    results = {}
    for local in (True, False):
        graph, planner, moved, _ = corridor_obstacle_planner(local=local)
        planner.set_blocked(moved)
        results[local] = planner.update()
    fast, slow = results[True], results[False]
    assert fast.iterations == 0 < slow.iterations
    # a ball of radius R in a corridor of 8 holds about 8 (2 R + 1) cells; the square box
    # reaching as far held the parallel corridors too (3 656 cells at radius 32)
    assert 0 < fast.info["local_cells"] <= 8 * (2 * 128 + 1)
    cold = solve_activity(graph, planner._source_idx, planner._sink_idx, moved,
                          method="direct")
    np.testing.assert_allclose(fast.activity, cold.activity, atol=1e-7 * np.ptp(cold.activity))


def test_the_change_left_on_the_ball_falls_like_the_corridors_slowest_mode():
    graph, planner, moved, (freed, taken) = corridor_obstacle_planner()
    old = planner.result.activity
    planner.set_blocked(moved)
    planner.update()
    operator = planner._solver.operator
    # the warm start: the old map, zero on the new obstacle cell, its neighbours' mean on the
    # freed one; its residual lives next to the two cells
    x = old.copy()
    x[taken] = 0.0
    around = dilate(graph, [freed])
    x[freed] = old[around[~moved[around] & (around != freed)]].mean()
    near = dilate(graph, [freed, taken])
    rhs = np.zeros(graph.n_nodes)
    rhs[planner._source_idx], rhs[planner._sink_idx] = 1.0, -1.0
    residual = lc.local_residual(graph, operator, x, rhs, near)
    nonzero = residual != 0
    width = 8
    for radius in (16, 32, 64):
        guess = lb.ball_correction(graph, operator, x.copy(), near[nonzero], residual[nonzero],
                                   radius, 17_000, np.inf)  # the first ball: no doubling
        assert guess.cells > 0 and guess.radius == radius
        # cells of the last layer lie at least R - w along the corridor
        assert guess.edge_ratio <= 10 * np.exp(-np.pi * (radius - width) / width)


def test_a_ball_holding_the_whole_pure_neumann_region_is_not_solved():
    graph = GridGraph((10, 10))
    free = np.zeros(graph.n_nodes, dtype=bool)
    planner = OnlinePlanner(graph, method="multigrid")
    planner.set_blocked(free)
    planner.set_source(0)
    planner.set_sink(99)
    planner.update()
    operator = planner._solver.operator
    x = np.zeros(graph.n_nodes)
    guess = lb.ball_correction(graph, operator, x, np.array([44, 45]), np.array([1.0, -1.0]),
                               32, 1000, 1e-10)
    assert guess.cells == 0 and not x.any()


def test_in_open_space_the_obstacle_guess_gives_the_same_map():
    graph = GridGraph((96, 96))
    runs = []
    for local in (True, False):
        planner = OnlinePlanner(graph, method="multigrid", rtol=1e-10, local_correction=local)
        mask = np.zeros(graph.n_nodes, dtype=bool)
        mask[graph.index(np.array([48, 40]))] = True
        planner.set_blocked(mask)
        planner.set_source(graph.index(np.array([10, 10])))
        planner.set_sink(graph.index(np.array([85, 85])))
        planner.update()
        mask = np.zeros(graph.n_nodes, dtype=bool)
        mask[graph.index(np.array([48, 41]))] = True
        planner.set_blocked(mask)
        runs.append(planner.update())
    assert runs[0].info["local_cells"] > 0 and runs[1].info["local_cells"] == 0
    assert runs[0].iterations <= runs[1].iterations
    np.testing.assert_allclose(runs[0].activity, runs[1].activity,
                               atol=1e-8 * np.ptp(runs[1].activity))


def test_a_moving_obstacle_starts_where_its_last_ball_ended(monkeypatch):
    # the geometry around a moving obstacle changes slowly: where the last ball was decided
    # against the one half as wide, the next starts at its radius with those measures (one
    # ball, not two), and every OBSTACLE_REPROBE moves from half of it, so that it may shrink
    from planners._online import OBSTACLE_REPROBE

    graph, planner, moved, (freed, taken) = corridor_obstacle_planner()
    radii = []
    search = lb.grid_ball

    def spy(graph, unknown, seeds, radius, max_cells):
        radii[-1].append(radius)
        return search(graph, unknown, seeds, radius, max_cells)

    monkeypatch.setattr(lb, "grid_ball", spy)
    back = planner._blocked.copy()
    for k in range(OBSTACLE_REPROBE + 2):
        radii.append([])
        planner.set_blocked(moved if k % 2 == 0 else back)
        result = planner.update()
        assert result.iterations == 0
    first = lc.LOCAL_RADIUS[2]
    assert radii[0][0] == first and len(radii[0]) >= 2  # doubled until contained
    final = radii[0][-1]
    for move, now in enumerate(radii[1:], start=2):
        assert now == ([final // 2, final] if move % OBSTACLE_REPROBE == 0 else [final])


def test_a_changed_cell_outside_the_solved_region_is_an_error():
    graph = GridGraph((10, 10))
    blocked = np.zeros(graph.n_nodes, dtype=bool)
    blocked[44] = True
    planner = OnlinePlanner(graph, method="multigrid")
    planner.set_blocked(blocked)
    planner.set_source(0)
    planner.set_sink(99)
    planner.update()
    with pytest.raises(ValueError, match="changed: every cell must be a solved cell"):
        lb.ball_correction(graph, planner._solver.operator, np.zeros(graph.n_nodes),
                           np.array([44, 45]), np.array([1.0, -1.0]), 4, 1000, 1e-10)


def exits_apart_reference(graph, blocked, cells, depth):
    """Slow twin of _exits_apart: the free cells outside the ball within depth + 1 hops of
    its outside neighbours (the faces), joined by the edges the search looks along (one
    end within depth hops); apart when the faces lie in two components or more."""
    from scipy.sparse.csgraph import connected_components

    outside = ~blocked
    outside[cells] = False
    free_edges = free_adjacency(graph, blocked).tocsr()
    faces = np.unique(free_edges[cells].indices)
    faces = faces[outside[faces]]  # the free neighbours of the ball outside it
    adjacency = free_adjacency(graph, ~outside).tocsr()  # paths outside the ball
    if faces.size <= 1:
        return False
    hops = shortest_path(adjacency, unweighted=True, indices=faces).min(axis=0)
    coo = adjacency.tocoo()
    near = np.minimum(hops[coo.row], hops[coo.col]) <= depth
    keep = near & (np.maximum(hops[coo.row], hops[coo.col]) <= depth + 1)
    joined = adjacency.copy().tocoo()
    joined.data = np.where(keep, 1.0, 0.0)
    joined.eliminate_zeros()
    _, labels = connected_components(joined.tocsr(), directed=False)
    return np.unique(labels[faces]).size >= 2


@settings(max_examples=60, deadline=None)
@given(shape=st.sampled_from([(14, 16), (7, 6, 8)]), density=st.sampled_from([0.0, 0.3, 0.5]),
       seed=st.integers(0, 10_000), radius=st.integers(1, 4), depth=st.integers(0, 3),
       periodic=st.booleans())
def test_exits_apart_is_whether_a_short_path_outside_joins_the_faces(shape, density, seed,
                                                                     radius, depth, periodic):
    rng = np.random.default_rng(seed)
    graph = GridGraph(shape, periodic=[periodic] + [False] * (len(shape) - 1))
    blocked = rng.random(graph.n_nodes) < density
    free = np.flatnonzero(~blocked)
    if free.size == 0:
        return
    cells, _, _ = lb.grid_ball(graph, ~blocked, free[[free.size // 2]], radius, graph.n_nodes)
    got = lb.exits_apart(graph, ~blocked, cells, depth)
    assert bool(got) == exits_apart_reference(graph, blocked, cells, depth)


def test_an_obstacle_moving_across_a_corridor_shifts_the_map_behind_it(monkeypatch):
    # across the corridor the obstacle changes its resistance (mid-corridor it blocks more
    # current than beside a wall), so the map behind it shifts by a constant: the pieces
    # outside the ball take it (planners._box_exits) and no iteration is left; without
    # them CG needs several
    n = 200
    maze = serpentine_maze(n, corridor=8, wall=2)
    graph = GridGraph(maze.shape)
    free = np.flatnonzero(~maze.reshape(-1))
    column = n // 2
    rows = np.flatnonzero(~maze[:, column])
    corridor = rows[(rows >= rows[40]) & (rows < rows[40] + 8)]  # one corridor's 8 rows
    masks = []
    for row in corridor[[3, 1]]:  # from the middle towards the wall
        mask = maze.copy()
        mask[row, column] = True
        masks.append(mask.reshape(-1))
    results = {}
    for pieces in (True, False):
        planner = OnlinePlanner(graph, method="multigrid", rtol=1e-9)
        planner.set_blocked(masks[0])
        planner.set_source(int(free[0]))
        planner.set_sink(int(free[-1]))
        planner.update()
        planner.set_blocked(masks[1])
        monkeypatch.setattr(lc, "ball_correction",
                            functools.partial(lb.ball_correction, pieces=pieces))
        results[pieces] = planner.update()
    fast, slow = results[True], results[False]
    assert fast.iterations == 0 < slow.iterations
    assert fast.info["local_shifted"] > 0 and slow.info["local_shifted"] == 0
    cold = solve_activity(graph, int(free[0]), int(free[-1]), masks[1], method="direct")
    np.testing.assert_allclose(fast.activity, cold.activity, atol=1e-7 * np.ptp(cold.activity))


def test_in_the_open_the_exits_meet_and_no_pieces_are_made(monkeypatch):
    made = []
    real = lb.BoxExits
    monkeypatch.setattr(lb, "BoxExits", lambda *a: made.append(1) or real(*a))
    graph = GridGraph((96, 96))
    planner = OnlinePlanner(graph, method="multigrid", rtol=1e-9)
    for column in (40, 41, 42):
        mask = np.zeros(graph.n_nodes, dtype=bool)
        mask[graph.index(np.array([48, column]))] = True
        planner.set_blocked(mask)
        planner.set_source(graph.index(np.array([10, 10])))
        planner.set_sink(graph.index(np.array([85, 85])))
        result = planner.update()
        assert result.status == "converged"
    assert result.info["local_cells"] > 0 and not made


def test_the_searches_leave_their_scratch_arrays_zero():
    # grid_ball, exits_apart and the ball's system borrow n-long arrays of zeros and must
    # set back every entry they marked, also when the ball is over its cap
    # (planners._buffers.SCRATCH)
    from planners._buffers import SCRATCH

    rng = np.random.default_rng(4)
    for shape in ((30, 40), (9, 10, 11)):
        graph = GridGraph(shape, periodic=[True] + [False] * (len(shape) - 1))
        blocked = rng.random(graph.n_nodes) < 0.3
        free = np.flatnonzero(~blocked)
        for radius, cap in ((3, graph.n_nodes), (6, 40), (50, graph.n_nodes)):
            ball = lb.grid_ball(graph, ~blocked, free[[0, free.size // 2]], radius, cap)
            if ball is not None:
                lb.exits_apart(graph, ~blocked, ball[0], radius)
                lb._ball_system(graph, graph.degree(blocked), ball[0])
        arrays = SCRATCH._local.arrays
        assert {(graph.n_nodes, np.dtype(np.uint8).str),
                (graph.n_nodes, np.dtype(np.int32).str)} <= set(arrays)
        for array in arrays.values():
            assert not array.any()
