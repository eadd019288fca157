"""Relaxation dynamics reach the solver's map; on-line re-planning re-uses work."""

import numpy as np
import pytest

from planners import Graph, GridGraph, OnlinePlanner, relax, solve_activity
from planners._online import warm_start
from planners._solve import Problem, check_inputs


def spectrum(graph, source, sink, blocked, boundary):
    """(smallest non-zero eigenvalue, max diagonal, ||rhs||) of the system."""
    graph, src, snk, blocked = check_inputs(graph, source, sink, blocked, boundary)
    problem = Problem(graph, src, snk, blocked, boundary)
    a = problem.operator.csr().toarray()
    eig = np.linalg.eigvalsh(a)
    return eig[eig > 1e-9 * eig[-1]][0], a.diagonal().max(), np.linalg.norm(problem.rhs)


def _relax_cases():
    rng = np.random.default_rng(1)
    out = {}
    g = GridGraph((12, 14))
    b = rng.random(g.n_nodes) < 0.2
    b[[0, g.n_nodes - 1]] = False
    out["grid-obstacles"] = (g, 0, g.n_nodes - 1, b, "neumann")
    g = GridGraph((10, 10), periodic=True)  # even torus: the checkerboard mode (see rate)
    out["even-torus"] = (g, 0, 55, None, "neumann")
    g = GridGraph((6, 5, 7))
    out["3d"] = (g, 0, g.n_nodes - 1, rng.random(g.n_nodes) < 0.1, "neumann")
    g = GridGraph((12, 14))
    out["dirichlet"] = (g, 0, g.n_nodes - 1, b, "dirichlet")
    pts = rng.random((80, 2))
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    i, j = np.nonzero((d < 0.25) & (np.arange(80)[:, None] < np.arange(80)[None]))
    out["graph"] = (Graph(pts, np.stack([i, j], 1), 1 / d[i, j]), 3, 7, None, "neumann")
    for k in ("grid-obstacles", "3d", "dirichlet"):
        g, s, t, b, bd = out[k]
        if b is not None:
            b[[s, t]] = False
    return out


RELAX_CASES = _relax_cases()


@pytest.mark.parametrize("name", RELAX_CASES.keys())
def test_relaxation_converges_to_the_equilibrium_map(name):
    graph, s, t, blocked, boundary = RELAX_CASES[name]
    exact = solve_activity(graph, s, t, blocked, method="direct", boundary=boundary)
    lam, d_max, rhs = spectrum(graph, s, t, blocked, boundary)
    rtol = 1e-9
    # explicit Euler contracts the slowest mode by (1 - rate * lam) per step
    steps = int(np.log(1e3 / rtol) / (0.95 / d_max * lam)) + 100
    r = relax(graph, s, t, blocked, steps=steps, rtol=rtol, boundary=boundary)
    assert r.status == "converged", r
    hist = np.array(r.info["residual_history"])
    # I - rate*A is symmetric with spectrum in (-1, 1): the residual never grows
    assert np.all(np.diff(hist) <= 1e-15)
    bound = 2 * (r.residual + exact.residual) * rhs / lam  # |e| <= ||r|| / lambda_min
    assert np.abs(r.activity - exact.activity).max() <= bound + 1e-12


def test_relaxation_rate_default_is_stable_on_a_bipartite_regular_graph():
    # on an even torus lambda_max = 2 max(D) exactly: at rate = 1/max(D) the checkerboard
    # mode would oscillate forever; the default (0.95/max(D)) must still converge
    g = GridGraph((8, 8), periodic=True)
    r = relax(g, 0, 9, steps=20_000, rtol=1e-8)
    assert r.status == "converged"
    assert r.info["rate"] < 1 / 4.0


def corridor_world(n, rng):
    blocked = rng.random((n, n)) < 0.15
    blocked[:3, :3] = False
    blocked[-3:, -3:] = False
    return blocked


def initial_residual(graph, source, sink, blocked, previous):
    """Relative residual of the planner's warm start from ``previous`` for the new problem."""
    graph, src, snk, b = check_inputs(graph, source, sink, blocked, "neumann")
    p = Problem(graph, src, snk, b, "neumann")
    start = warm_start(graph, previous.activity, previous.reached, p.operator.unknown)
    nodes = p.operator.nodes
    r = p.rhs[nodes] - p.operator.csr() @ start[nodes]
    return np.linalg.norm(r) / np.linalg.norm(p.rhs[nodes])


def test_warm_start_needs_cycles_in_proportion_to_the_digits_still_missing():
    # Multigrid-preconditioned CG reduces the residual by a roughly constant factor per
    # iteration whatever the start, so a re-plan from the previous map needs
    #   cold_iterations * log(r_warm / rtol) / log(1 / rtol)
    # iterations: after a one-cell obstacle move the old map is already a good start.
    rng = np.random.default_rng(3)
    n = 96
    g = GridGraph((n, n))
    blocked = corridor_world(n, rng)
    s, t = g.index((1, 1)), g.index((n - 2, n - 2))
    rtol = 1e-8
    planner = OnlinePlanner(g, method="multigrid", rtol=rtol)
    planner.set_blocked(blocked)
    planner.set_source(s)
    planner.set_sink(t)
    cold = planner.update()
    assert cold.status == "converged"
    # move one obstacle cell by one cell, in the middle of the map
    ii, jj = np.nonzero(blocked[n // 3 : 2 * n // 3, n // 3 : 2 * n // 3])
    i, j = ii[0] + n // 3, jj[0] + n // 3
    moved = blocked.copy()
    moved[i, j] = False
    moved[i, j + 1] = True if (i, j + 1) not in {(1, 1), (n - 2, n - 2)} else moved[i, j + 1]
    r_warm = initial_residual(g, s, t, moved, planner.result)
    assert r_warm < 0.1  # the old map nearly solves the new problem
    planner.set_blocked(moved)
    warm = planner.update()
    assert warm.status == "converged" and warm.residual <= rtol
    expected = cold.iterations * np.log(r_warm / rtol) / np.log(1 / rtol)
    assert warm.iterations <= np.ceil(expected) + 2
    assert warm.iterations < cold.iterations
    # the map is the same as a cold solve of the new problem
    fresh = solve_activity(g, s, t, moved, method="direct")
    assert np.abs(warm.activity - fresh.activity).max() < 1e-5 * np.ptp(fresh.activity)


@pytest.mark.parametrize("what", ["plant", "goal"])
def test_plant_and_goal_moves_reuse_the_hierarchy(what):
    rng = np.random.default_rng(4)
    n = 64
    g = GridGraph((n, n))
    blocked = corridor_world(n, rng)
    planner = OnlinePlanner(g, method="multigrid")
    planner.set_blocked(blocked)
    planner.set_source(g.index((1, 1)))
    planner.set_sink(g.index((n - 2, n - 2)))
    cold = planner.update()
    if what == "plant":
        planner.set_source(g.index((2, 1)))
    else:
        planner.set_sink(g.index((n - 3, n - 2)))
    warm = planner.update()
    assert planner.setups == 1  # Neumann operator depends on the obstacles only
    assert warm.status == "converged"
    # a point source that moves is a new point source: the residual of the old map is of the
    # order of ||s||, so the count cannot drop much below a cold solve -- but never above it
    assert warm.iterations <= cold.iterations


@pytest.mark.parametrize(
    "reuse, rebuild, after_door, after_wider",
    [(False, False, (2, 0, 0), (3, 0, 0)),
     (True, False, (2, 0, 0), (2, 1, 0)),
     (False, True, (1, 0, 1), (1, 0, 2)),
     (True, True, (1, 0, 1), (1, 1, 1))],
    ids=["new-setup", "reused-setup", "rebuilt-setup", "reused-or-rebuilt"])
def test_obstacle_change_and_unreachable_recovers(reuse, rebuild, after_door, after_wider):
    g = GridGraph((20, 20))
    planner = OnlinePlanner(g, method="multigrid", reuse_setup=reuse, rebuild_setup=rebuild)
    planner.set_source(g.index((2, 2)))
    planner.set_sink(g.index((2, 17)))
    assert planner.update().status == "converged"
    wall = np.zeros((20, 20), dtype=bool)
    wall[:, 10] = True
    planner.set_blocked(wall)
    r = planner.update()
    assert r.status == "unreachable" and not r.reachable
    wall[19, 10] = False  # open a door
    planner.set_blocked(wall)
    r = planner.update()
    assert r.status == "converged"
    # 19 cells left the solved region: more than a reused set-up takes (refresh_max_cells),
    # few enough for an exact update (every block around them stays in one piece)
    assert (planner.setups, planner.refreshes, planner.rebuilds) == after_door
    assert r.info["rebuilt"] == rebuild
    wall[18, 10] = False  # a wider door: two cells join, the set-up is kept if allowed
    planner.set_blocked(wall)
    r = planner.update()
    assert r.status == "converged" and r.info["refreshed"] == reuse
    assert (planner.setups, planner.refreshes, planner.rebuilds) == after_wider


def test_budgeted_updates_continue_where_they_stopped():
    rng = np.random.default_rng(5)
    n = 80
    g = GridGraph((n, n))
    blocked = corridor_world(n, rng)
    planner = OnlinePlanner(g, method="multigrid", rtol=1e-10)
    planner.set_blocked(blocked)
    planner.set_source(g.index((1, 1)))
    planner.set_sink(g.index((n - 2, n - 2)))
    residuals = []
    for _ in range(60):
        r = planner.update(max_cycles=1)
        residuals.append(r.residual)
        if r.status == "converged":
            break
        assert r.status == "max_iter" and r.iterations == 1
    assert r.status == "converged"
    # each tick's single cycle makes progress (a restarted CG step is a descent step)
    assert np.all(np.diff(residuals) < 0)
    full = solve_activity(g, g.index((1, 1)), g.index((n - 2, n - 2)), blocked, rtol=1e-10)
    assert np.abs(r.activity - full.activity).max() < 1e-6 * np.ptp(full.activity)


def test_time_budgeted_update_returns_a_usable_map():
    g = GridGraph((64, 64))
    planner = OnlinePlanner(g, method="multigrid")
    planner.set_source(0)
    planner.set_sink(g.n_nodes - 1)
    r = planner.update(time_budget=1e-9)
    assert r.status == "time_budget" and np.all(np.isfinite(r.activity))
    r = planner.update()
    assert r.status == "converged"


@pytest.mark.parametrize("method", ["direct", "amg"])
def test_graph_planner_reuses_setup_and_matches_fresh_solves(method):
    rng = np.random.default_rng(6)
    pts = rng.random((300, 2))
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    i, j = np.nonzero((d < 0.12) & (np.arange(300)[:, None] < np.arange(300)[None]))
    g = Graph(pts, np.stack([i, j], 1), 1 / d[i, j])
    n_comp, labels = g.connected_components()
    big = np.flatnonzero(labels == np.bincount(labels).argmax())
    planner = OnlinePlanner(g, method=method, rtol=1e-10)
    planner.set_sink(int(big[0]))
    for k in range(1, 6):  # the plant wanders; factorisation / hierarchy stay
        planner.set_source(int(big[k]))
        r = planner.update()
        fresh = solve_activity(g, int(big[k]), int(big[0]), method="direct")
        assert np.abs(r.activity - fresh.activity).max() < 1e-6 * np.ptp(fresh.activity)
    assert planner.setups == 1


def test_in_place_change_of_the_callers_mask_rebuilds_the_setup():
    # the planner copies the mask: editing the caller's array in place and passing the same
    # object again is an obstacle change (new set-up, new map), passing it unchanged is not
    rng = np.random.default_rng(7)
    n = 48
    g = GridGraph((n, n))
    blocked = corridor_world(n, rng)
    s, t = g.index((1, 1)), g.index((n - 2, n - 2))
    planner = OnlinePlanner(g, method="multigrid", rtol=1e-10)
    planner.set_blocked(blocked)
    planner.set_source(s)
    planner.set_sink(t)
    planner.update()
    planner.set_blocked(blocked)  # same content: nothing to redo
    planner.set_source(g.index((2, 1)))
    planner.update()
    assert planner.setups == 1
    other = blocked.copy()
    other[n // 2, n // 2] = not other[n // 2, n // 2]
    planner.set_blocked(other)  # changed and changed back before any update: still valid
    planner.set_blocked(blocked)
    planner.update()
    assert planner.setups == 1
    blocked[n // 2, :] = True  # a wall with one door, written into the caller's array
    blocked[n // 2, n // 3] = False
    planner.set_blocked(blocked)
    r = planner.update()
    assert planner.setups == 2
    assert r.blocked[n // 2 * n + n // 2]
    fresh = solve_activity(g, g.index((2, 1)), t, blocked, method="direct")
    # both solves reach rtol 1e-10; the maps agree far below the map's range
    assert np.abs(r.activity - fresh.activity).max() < 1e-6 * np.ptp(fresh.activity)
    blocked[n // 2, n // 3] = True  # close the door: plant and goal are cut apart
    planner.set_blocked(blocked)
    assert planner.update().status == "unreachable"


@pytest.mark.parametrize("boundary", ["neumann", "dirichlet"])
def test_reused_setup_gives_the_same_maps_and_counts_as_fresh_planners(boundary):
    # re-planning reuses the obstacle-dependent parts; a new planner per step recomputes
    # them all. Both must produce bit-identical maps and iteration counts, also when the
    # plant's component changes and when the obstacles move and then move back.
    rng = np.random.default_rng(8)
    n = 40
    g = GridGraph((n, n))
    blocked = corridor_world(n, rng)
    blocked[0, :] = blocked[-1, :] = True  # walls for the Dirichlet field
    blocked[:, n // 2] = True  # two halves ...
    blocked[n // 3, n // 2] = False  # ... joined by a door
    free = np.flatnonzero(~blocked.reshape(-1))
    closed = blocked.copy()
    closed[n // 3, n // 2] = True
    steps = [(blocked, free[k], free[-1 - k]) for k in range(3)]
    steps += [(closed, free[3], free[-4]), (blocked, free[4], free[-5])]
    steps += [(blocked, free[5], free[6])]  # the goal moves into the plant's half
    # the cached obstacle-dependent parts only: a set-up reused across an obstacle move and
    # the local first guesses change the iterates (tests/test_refresh.py covers those)
    planner = OnlinePlanner(g, method="multigrid", boundary=boundary, reuse_setup=False,
                            local_correction=False)
    previous = None
    for mask, s, t in steps:
        planner.set_blocked(mask)
        planner.set_source(int(s))
        # a two-node goal where possible (t + 1 exists: the last row is blocked)
        planner.set_sink([int(t), int(t) + 1] if not mask.reshape(-1)[t + 1] else int(t))
        r = planner.update(max_cycles=3)
        ref = OnlinePlanner(g, method="multigrid", boundary=boundary)
        ref.set_blocked(mask)
        ref.set_source(int(s))
        ref.set_sink(planner._sink)
        if previous is not None:
            ref.result = previous  # the same warm start
        expect = ref.update(max_cycles=3)
        assert r.status == expect.status
        assert r.iterations == expect.iterations
        assert np.array_equal(r.activity, expect.activity)
        assert np.array_equal(r.reached, expect.reached)
        previous = r
