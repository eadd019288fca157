"""Random sequences of plant, goal and obstacle moves through one OnlinePlanner, each update
against a cold solve of the same state: the paths an on-line planner takes (patched labels,
an updated or reused set-up, local first guesses, unreachable states and back) must all
give the cold map, within what the tolerance allows."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from planners import GridGraph, OnlinePlanner, solve_activity

GRIDS = [((24, 20), False), ((21, 18), (True, False)), ((10, 9, 8), (False, True, False))]
RTOL = 1e-10

step = st.tuples(st.sampled_from(["plant", "goal", "toggle", "wall"]),
                 st.integers(0, 2**31), st.integers(1, 6))


def apply(kind, seed, count, graph, blocked, plant, goal):
    """The state after one random step (plant and goal stay on free cells)."""
    rng = np.random.default_rng(seed)
    blocked = blocked.copy()
    free = np.flatnonzero(~blocked)
    if kind == "plant":
        return blocked, int(rng.choice(free)), goal
    if kind == "goal":
        return blocked, plant, int(rng.choice(free))
    shape = np.array(graph.shape)
    if kind == "toggle":  # a few cells near a random cell join or leave the obstacles
        centre = rng.integers(0, shape)
        cells = np.clip(centre + rng.integers(-2, 3, size=(count, shape.size)), 0, shape - 1)
        flat = np.ravel_multi_index(tuple(cells.T), graph.shape)
        blocked[flat] = ~blocked[flat]
    else:  # a wall across axis 0 appears, or the walls there open again
        grid = blocked.reshape(graph.shape)
        row = count % graph.shape[0]
        grid[row] = not grid[row].all()
    blocked[[plant, goal]] = False
    return blocked, plant, goal


@settings(max_examples=40, deadline=None)
@given(grid=st.sampled_from(range(len(GRIDS))), boundary=st.sampled_from(["neumann",
                                                                          "dirichlet"]),
       reuse=st.booleans(), seed=st.integers(0, 2**31), steps=st.lists(step, max_size=8))
def test_online_updates_match_cold_solves(grid, boundary, reuse, seed, steps):
    shape, periodic = GRIDS[grid]
    rng = np.random.default_rng(seed)
    graph = GridGraph(shape, spacing=rng.uniform(0.7, 1.5, len(shape)), periodic=periodic)
    blocked = rng.random(graph.n_nodes) < 0.15
    plant, goal = 0, graph.n_nodes - 1
    blocked[[plant, goal]] = False
    planner = OnlinePlanner(graph, rtol=RTOL, boundary=boundary, reuse_setup=reuse)
    for kind, step_seed, count in [("plant", seed, 1), *steps]:
        blocked, plant, goal = apply(kind, step_seed, count, graph, blocked, plant, goal)
        planner.set_blocked(blocked)
        planner.set_source(plant)
        planner.set_sink(goal)
        got = planner.update()
        cold = solve_activity(graph, plant, goal, blocked, boundary=boundary, rtol=RTOL)
        assert got.status == cold.status, (kind, got.message, cold.message)
        np.testing.assert_array_equal(got.reached, cold.reached)
        if cold.reachable:
            # both within rtol of the exact map, |a - a*| <= |r| / lambda_min: the smallest
            # non-zero eigenvalue of these operators was >= 1.9e-3 (eigvalsh, 40 random
            # states), ||rhs|| is sqrt(2) (Neumann) or <= ~15 x the map's range (Dirichlet),
            # so the maps differ by < 2e-6 of the range (measured: <= 5e-10)
            np.testing.assert_allclose(got.activity, cold.activity,
                                       atol=1e-5 * max(np.ptp(cold.activity), 1e-300))
