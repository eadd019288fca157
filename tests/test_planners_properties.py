"""Property tests: on random mazes and obstacle fields the activity map is a correct planner.

For every generated map and every start/goal pair in free space:
* the descent from the plant reaches the goal exactly when breadth-first search says it can;
* no free node is a local minimum (the discrete maximum principle; plateaus in dead ends,
  which carry no current, are allowed and counted);
* the descent is a free, strictly descending walk no shorter than Dijkstra's shortest path;
* the plant holds the maximum and the goal the minimum of the map.
"""

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planners import (
    GridGraph,
    bfs_reachable,
    certify_map,
    descent_path,
    dfs_maze,
    random_blocks,
    shortest_path,
    solve_activity,
)

SETTINGS = settings(max_examples=100, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


@st.composite
def mazes(draw):
    size = 2 * draw(st.integers(2, 8)) + 1
    blocked = dfs_maze(size, seed=draw(st.integers(0, 2**32 - 1)))
    # knock a few extra holes so that mazes with loops appear too
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    holes = rng.integers(0, size, size=(draw(st.integers(0, 4)), 2))
    blocked[holes[:, 0], holes[:, 1]] = False
    return blocked


@st.composite
def obstacle_fields(draw):
    shape = (draw(st.integers(3, 14)), draw(st.integers(3, 14)))
    density = draw(st.floats(0.0, 0.6))
    return random_blocks(shape, density, block_size=(1, 3),
                         seed=draw(st.integers(0, 2**32 - 1)))


def _pick_pair(draw, blocked):
    free = np.argwhere(~blocked)
    if len(free) < 2:
        return None
    i = draw(st.integers(0, len(free) - 1))
    j = draw(st.integers(0, len(free) - 2))
    j += j >= i
    return tuple(free[i]), tuple(free[j])


@st.composite
def problems(draw):
    blocked = draw(st.one_of(mazes(), obstacle_fields()))
    pair = _pick_pair(draw, blocked)
    if pair is None:
        blocked[0, 0] = blocked[-1, -1] = False
        pair = ((0, 0), (blocked.shape[0] - 1, blocked.shape[1] - 1))
    return blocked, pair[0], pair[1]


def _solve(blocked, start, goal, method="direct"):
    graph = GridGraph(blocked.shape)
    s, t = graph.index(np.array(start)), graph.index(np.array(goal))
    # rtol 1e-12 (direct solves reach ~1e-15): round-off stays far below the certificate's
    # comparison tolerance of 1e-9 of the map's range.
    return graph, s, t, solve_activity(graph, s, t, blocked, method=method, rtol=1e-12)


@SETTINGS
@given(problems())
def test_certificate_holds_on_random_maps(problem):
    blocked, start, goal = problem
    graph, s, t, result = _solve(blocked, start, goal)
    certificate = certify_map(graph, result, source=s, sink=t)
    assert certificate.ok, certificate.message
    assert certificate.bfs_reachable == bfs_reachable(graph, s, t, blocked)
    assert certificate.bfs_reachable == result.reachable
    assert certificate.descent_reached == certificate.bfs_reachable
    assert certificate.local_minima.size == 0


@SETTINGS
@given(problems())
def test_descent_is_a_valid_walk_no_shorter_than_dijkstra(problem):
    blocked, start, goal = problem
    graph, s, t, result = _solve(blocked, start, goal)
    path = descent_path(graph, result)
    best = shortest_path(graph, s, t, blocked)
    assert path.reached == best.reachable
    if not path.reached:
        return
    assert path.nodes[0] == s and path.nodes[-1] == t
    assert not blocked.ravel()[path.nodes].any()
    assert np.all(np.abs(np.diff(graph.cell(path.nodes), axis=0)).sum(axis=1) == 1)
    assert np.all(np.diff(result.activity[path.nodes]) < 0)
    assert path.length >= best.length


@SETTINGS
@given(problems())
def test_maximum_principle(problem):
    blocked, start, goal = problem
    graph, s, t, result = _solve(blocked, start, goal)
    if not result.reachable:
        return
    live = result.activity[result.reached]
    # Dead ends hanging off the plant or the goal node sit at exactly its value (plateaus),
    # so the extremes are shared there up to the solve's round-off (~1e-15 of the range).
    roundoff = 1e-12 * np.ptp(live)
    assert result.activity[s] >= live.max() - roundoff
    assert result.activity[t] <= live.min() + roundoff
    assert result.activity[s] > result.activity[t]


@pytest.mark.parametrize("seed", range(4))
def test_certificate_holds_for_the_default_solver(seed):
    # The fast (iterative) solver at its default tolerance: same answers on 33x33 maps.
    rng = np.random.default_rng(seed)
    blocked = dfs_maze(33, seed=rng) if seed % 2 else random_blocks(33, 0.3, seed=rng)
    free = np.argwhere(~blocked)
    start, goal = tuple(free[0]), tuple(free[-1])
    graph = GridGraph(blocked.shape)
    s, t = graph.index(np.array(start)), graph.index(np.array(goal))
    result = solve_activity(graph, s, t, blocked, rtol=1e-10)
    assert certify_map(graph, result, tolerance=1e-7).ok


def test_certificate_detects_a_trap():
    # The certificate is not vacuous: dent the map at one free node and it must be found.
    blocked = np.zeros((9, 9), dtype=bool)
    graph, s, t, result = _solve(blocked, (1, 1), (7, 7))
    trap = graph.index(np.array([4, 2]))
    activity = result.activity.copy()
    activity[trap] = activity[t] + 0.5 * (np.sort(activity)[1] - activity[t])
    dented = dataclasses.replace(result, activity=activity)
    certificate = certify_map(graph, dented)
    assert not certificate.ok
    assert trap in certificate.local_minima


def test_certificate_detects_a_wrong_unreachable_verdict():
    blocked = np.zeros((5, 5), dtype=bool)
    graph, s, t, result = _solve(blocked, (0, 0), (4, 4))
    n = graph.n_nodes
    lying = dataclasses.replace(result, reachable=False, source=np.zeros(n), sink=np.zeros(n))
    certificate = certify_map(graph, lying, source=s, sink=t)
    assert certificate.bfs_reachable and not certificate.ok


def test_dead_end_plateaus_are_counted_not_flagged():
    # A perfect maze: every dead end off the plant-goal path is a plateau at equal value.
    blocked = dfs_maze(15, seed=11)
    graph, s, t, result = _solve(blocked, (1, 1), (13, 13))
    certificate = certify_map(graph, result)
    path_nodes = set(certificate.path_nodes.tolist())
    off_path = int(result.reached.sum()) - len(path_nodes)
    assert certificate.ok
    assert 0 < certificate.n_plateau <= off_path
