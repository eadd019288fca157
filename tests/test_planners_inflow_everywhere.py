"""Inflow spread over all of free space (``source=~blocked``): a map for every start.

With a positive inflow at every free node and the outflow at the goal, ``(L a)_i = s_i > 0``
at every other reached node, so ``a_i`` exceeds the conductance-weighted mean of its
neighbours by exactly ``s_i / d_i`` (the discrete minimum principle with a margin): the
descent reaches the goal from *every* node of its component, there are no plateaus, and by
superposition the map is the mean of the point-source maps.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_planners_properties import mazes, obstacle_fields

from planners import (
    GridGraph,
    OnlinePlanner,
    bfs_reachable,
    certify_map,
    descent_path,
    node_velocity,
    solve_activity,
)

SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


def _neighbour_stats(graph, activity, live):
    """(conductance-weighted mean, minimum, degree) over each node's live neighbours."""
    edges = np.asarray(graph.edges)
    c = np.asarray(graph.conductance, dtype=float)
    use = live[edges[:, 0]] & live[edges[:, 1]]
    i, j, c = edges[use, 0], edges[use, 1], c[use]
    n = graph.n_nodes
    degree = np.bincount(i, c, n) + np.bincount(j, c, n)
    total = np.bincount(i, c * activity[j], n) + np.bincount(j, c * activity[i], n)
    lowest = np.full(n, np.inf)
    np.minimum.at(lowest, i, activity[j])
    np.minimum.at(lowest, j, activity[i])
    with np.errstate(invalid="ignore", divide="ignore"):
        return total / degree, lowest, degree


@st.composite
def goal_problems(draw):
    blocked = draw(st.one_of(mazes(), obstacle_fields()))
    free = np.argwhere(~blocked)
    if len(free) == 0:
        blocked[0, 0] = False
        free = np.argwhere(~blocked)
    goal = tuple(free[draw(st.integers(0, len(free) - 1))])
    return blocked, goal


@SETTINGS
@given(goal_problems(), st.integers(0, 2**16))
def test_every_free_node_descends_to_the_goal_by_the_margin(problem, seed):
    blocked, goal = problem
    graph = GridGraph(blocked.shape)
    t = graph.index(np.array(goal))
    flat = blocked.reshape(-1)
    result = solve_activity(graph, ~flat, t, flat, method="direct", rtol=1e-12)
    assert result.reachable  # the goal's own cell carries inflow
    live = result.reached
    # the reached region is the goal's component: breadth-first search agrees
    rng = np.random.default_rng(seed)
    others = np.flatnonzero(~flat & ~live)
    if others.size:
        assert not bfs_reachable(graph, int(rng.choice(others)), t, flat)
    s = result.source  # equal weights on the goal's component, 0 elsewhere
    assert np.allclose(s[live], 1.0 / live.sum()) and not s[~live].any()
    mean, lowest, degree = _neighbour_stats(graph, result.activity, live)
    others = live & (np.arange(graph.n_nodes) != t) & (degree > 0)
    margin = s[others] / degree[others]
    span = np.ptp(result.activity[live])
    np.testing.assert_allclose(result.activity[others] - mean[others], margin,
                               rtol=1e-6, atol=1e-9 * span)
    assert np.all(result.activity[others] - lowest[others] >= margin * (1 - 1e-6))
    certificate = certify_map(graph, result, source=~flat, sink=t)
    assert certificate.ok and certificate.n_plateau == 0, certificate.message
    for start in rng.choice(np.flatnonzero(live), size=min(8, int(live.sum()))):
        path = descent_path(graph, result, start=int(start))
        assert path.reached and path.nodes[-1] == t


def test_the_map_is_the_mean_of_the_point_source_maps():
    blocked = np.zeros((9, 11), dtype=bool)
    blocked[2:7, 4] = blocked[6, 4:9] = True
    graph = GridGraph(blocked.shape)
    flat = blocked.reshape(-1)
    t = graph.index(np.array((8, 10)))
    uniform = solve_activity(graph, ~flat, t, flat, method="direct", rtol=1e-13)
    free = np.flatnonzero(~flat)
    total = np.zeros(graph.n_nodes)
    for i in free[free != t]:  # the goal's own share of the inflow cancels on the spot
        total += solve_activity(graph, int(i), t, flat, method="direct",
                                rtol=1e-13).activity
    np.testing.assert_allclose(uniform.activity[free], total[free] / free.size, atol=1e-10)


def test_a_dead_end_drains_instead_of_holding_a_plateau():
    # a pocket joined to the corridor by one cell carries no current from a point source
    # (a plateau: no direction there); with inflow everywhere it drains towards its exit
    blocked = np.ones((7, 12), dtype=bool)
    blocked[3, :] = False  # the corridor
    blocked[4, 5] = False  # the pocket's neck
    blocked[5, 3:8] = False  # the pocket
    graph = GridGraph(blocked.shape)
    flat = blocked.reshape(-1)
    s, t = graph.index(np.array((3, 0))), graph.index(np.array((3, 11)))
    pocket = graph.index(np.argwhere(blocked == 0)[np.argwhere(blocked == 0)[:, 0] == 5])
    point = solve_activity(graph, s, t, flat, method="direct", rtol=1e-13)
    certificate = certify_map(graph, point)
    assert certificate.n_plateau >= pocket.size
    # the plant's own descent is fine, but one from inside the pocket has nowhere to go
    assert certificate.ok and certificate.descent_reached
    assert not certificate.every_start_reaches
    assert np.allclose(node_velocity(graph, point)[pocket], 0.0, atol=1e-12)
    uniform = solve_activity(graph, ~flat, t, flat, method="direct", rtol=1e-13)
    certificate = certify_map(graph, uniform, source=~flat, sink=t)
    assert certificate.n_plateau == 0 and certificate.every_start_reaches
    v = node_velocity(graph, uniform)[pocket]
    cols = graph.cell(pocket)[:, 1]
    # along the pocket the flow runs towards its neck at column 5 (velocity along axis 1)
    assert np.all(v[cols < 5, 1] > 0) and np.all(v[cols > 5, 1] < 0)
    path = descent_path(graph, uniform, start=int(pocket[0]))
    assert path.reached and graph.index(np.array((4, 5))) in path.nodes


def test_source_free_is_the_mask_of_free_nodes():
    blocked = np.zeros((10, 12), dtype=bool)
    blocked[3:8, 5] = True
    blocked[0, 6:] = True
    graph = GridGraph(blocked.shape)
    t = graph.index(np.array((9, 11)))
    by_name = solve_activity(graph, "free", t, blocked, method="direct", rtol=1e-12)
    by_mask = solve_activity(graph, ~blocked.reshape(-1), t, blocked, method="direct",
                             rtol=1e-12)
    np.testing.assert_array_equal(by_name.activity, by_mask.activity)
    np.testing.assert_array_equal(by_name.source, by_mask.source)
    assert certify_map(graph, by_name, source="free", sink=t).ok


def test_online_source_free_follows_the_obstacles():
    # set once, "free" is resolved against each update's mask: an obstacle that moves needs
    # no new set_source, and every update is the cold map of its mask
    shape = (24, 30)
    graph = GridGraph(shape)
    t = graph.index(np.array((23, 29)))
    planner = OnlinePlanner(graph)
    planner.set_source("free")
    planner.set_sink(t)
    for step in (0, 3, 6, 3):
        blocked = np.zeros(shape, dtype=bool)
        blocked[5:15, 8 + step : 11 + step] = True
        planner.set_blocked(blocked)
        result = planner.update()
        cold = solve_activity(graph, "free", t, blocked, rtol=1e-10)
        assert result.status == "converged"
        np.testing.assert_array_equal(result.source, cold.source)
        span = np.ptp(cold.activity[cold.reached])
        np.testing.assert_allclose(result.activity, cold.activity, atol=1e-6 * span)
    assert planner.rebuilds + planner.setups + planner.refreshes >= 3  # the set-up followed


@pytest.mark.parametrize(
    ("call", "fragment"),
    [(lambda g: solve_activity(g, 0, "free"), "sink must be a node index"),
     (lambda g: OnlinePlanner(g).set_sink("free"), "sink must be a node index"),
     (lambda g: solve_activity(g, "everywhere", 3), "or 'free', got 'everywhere'")],
    ids=["sink", "online-sink", "other-word"],
)
def test_free_is_only_a_source(call, fragment):
    with pytest.raises(TypeError, match=fragment):
        call(GridGraph((5, 5)))


def test_descent_from_a_free_inflow_map_needs_a_start():
    from planners import relax

    graph = GridGraph((6, 7))
    results = [solve_activity(graph, "free", 5, rtol=1e-10),
               relax(graph, "free", 5, steps=5000, rtol=1e-9)]
    planner = OnlinePlanner(graph)
    planner.set_source("free")
    planner.set_sink(5)
    results.append(planner.update())
    for result in results:
        assert result.info["source"] == "free"
        with pytest.raises(ValueError, match="start is required: the inflow is spread"):
            descent_path(graph, result)
        assert descent_path(graph, result, start=41).reached


def test_every_descent_reaches_follows_each_walk_to_its_end():
    from planners._certify import every_descent_reaches

    # 0 -> 1 -> 2 (goal), 3 -> 4 -> 5 -> 2, 6 -> 7 (a dead end, not a goal)
    successors = np.array([1, 2, -1, 4, 5, 2, 7, -1])
    goal = np.zeros(8, dtype=bool)
    goal[2] = True
    live = np.ones(8, dtype=bool)
    assert not every_descent_reaches(successors, live, goal)
    live[[6, 7]] = False
    assert every_descent_reaches(successors, live, goal)
    # a long chain (n - 1 steps) needs all the rounds
    n = 1000
    chain = np.arange(1, n + 1)
    chain[-1] = -1
    end = np.zeros(n, dtype=bool)
    end[-1] = True
    assert every_descent_reaches(chain, np.ones(n, dtype=bool), end)
    chain[n // 2] = -1
    assert not every_descent_reaches(chain, np.ones(n, dtype=bool), end)
