"""A time-budgeted on-line update: the optional work (the local first guess) yields to the
budget, what the map needs does not, and the map it leaves is the cold solve's in the end."""

import numpy as np
import pytest

import planners._local_ball as lb
import planners._local_correction as lc
import planners._online as online
from planners import GridGraph, OnlinePlanner, solve_activity


def _open_planner(n=96, **options):
    graph = GridGraph((n, n))
    planner = OnlinePlanner(graph, method="multigrid", **options)
    blocked = np.zeros(graph.n_nodes, dtype=bool)
    blocked[graph.index(np.array([n // 2, n // 3]))] = True  # a one-cell obstacle
    planner.set_blocked(blocked)
    planner.set_source(graph.index(np.array([n // 2, n // 2])))
    planner.set_sink(graph.index(np.array([n - 3, n - 3])))
    assert planner.update().status == "converged"
    return graph, planner, blocked


def _move_obstacle(graph, planner, blocked, k):
    n = graph.shape[0]
    moved = np.zeros_like(blocked)
    moved[graph.index(np.array([n // 2, n // 3 + k]))] = True
    planner.set_blocked(moved)
    return moved


def _matches_cold(graph, planner, blocked):
    cold = solve_activity(graph, planner._source_idx, planner._sink_idx, blocked=blocked,
                          rtol=1e-10)
    # both meet rtol 1e-8 or better; the map's error is a condition-number multiple of that
    # (~n^2 / pi^2 ~ 4e3 at 200^2), far below 1e-4 of its range
    assert np.abs(planner.activity - cold.activity).max() <= 1e-4 * np.ptp(cold.activity)


@pytest.mark.parametrize("what", ["obstacle", "plant"])
def test_a_local_guess_that_does_not_fit_the_budget_is_skipped(what):
    # 200^2: the plant's first box (radius 16, 33^2 cells) is within 1/32 of the free cells
    graph, planner, blocked = _open_planner(200)
    n = graph.shape[0]

    def move(k):
        if what == "obstacle":
            return _move_obstacle(graph, planner, blocked, k)
        planner.set_source(graph.index(np.array([n // 2, n // 2 + k])))
        return blocked

    # the first guess of its kind is made, budget or not: that measures its cost
    mask = move(1)
    r = planner.update(time_budget=1e-9)
    assert r.info["local_cells"] > 0 and not r.info["local_skipped"]
    cost = planner._local_seconds[what]
    assert cost > 0
    planner.update()  # (finish the move)
    # then a budget shorter than that cost skips it, and lowers the cost for the next time
    mask = move(2)
    r = planner.update(time_budget=1e-9)
    assert r.status == "time_budget" and np.isfinite(r.activity).all()
    assert r.info["local_cells"] == 0 and r.info["local_skipped"]
    assert planner._local_seconds[what] == pytest.approx(cost * online.LOCAL_COST_DECAY)
    # nothing is lost: the next update continues to the cold solve's map
    r = planner.update()
    assert r.status == "converged"
    _matches_cold(graph, planner, mask)
    # with time to spare the guess is made again
    mask = move(3)
    r = planner.update(time_budget=60.0)
    assert r.status == "converged" and r.info["local_cells"] > 0
    assert not r.info["local_skipped"]
    _matches_cold(graph, planner, mask)


def test_without_a_budget_the_guess_is_always_made():
    graph, planner, blocked = _open_planner()
    for k in (1, 2, 3):
        _move_obstacle(graph, planner, blocked, k)
        r = planner.update()
        assert r.info["local_cells"] > 0 and not r.info["local_skipped"]


def _open_problem(n):
    graph, planner, _ = _open_planner(n, local_correction=False)
    return graph, planner._solver.operator


def test_a_passed_deadline_stops_the_box_and_the_ball_growing():
    # 512^2 open: the box may reach 8 192 cells, so radius 16 (33^2 cells) doubles once in
    # the open, where the change falls off algebraically and no box contains it
    graph, operator = _open_problem(512)
    cell = np.array([graph.index(np.array([256, 256])), graph.index(np.array([256, 257]))])
    delta = np.array([1.0, -1.0])
    radii = {}
    import time

    far = time.perf_counter() + 600.0  # a minute's growth fits many times over
    for deadline in (None, far, 0.0):  # 0.0: long past (perf_counter counts up from boot)
        x = np.zeros(graph.n_nodes)
        box = lc.local_correction(graph, operator, x, cell, delta, radius=16,
                                  deadline=deadline)
        x = np.zeros(graph.n_nodes)
        ball = lb.ball_correction(graph, operator, x, cell, delta, 16, 8192, lc.CONTAINED,
                                  deadline=deadline)
        assert box.cells > 0 and ball.cells > 0 and x.any()
        radii[deadline] = (box.radius, ball.radius)
    assert radii[0.0] == (16, 16)  # the first region is solved and used, none larger
    assert radii[None][0] > 16 and radii[None][1] > 16
    assert radii[far] == radii[None]


def test_a_budget_already_spent_applies_no_preconditioner(monkeypatch):
    from planners import _graph_solver as gs

    graph, planner, blocked = _open_planner(64)
    calls = []
    original = gs.AggregationHierarchy.precondition

    def counting(self, r, z):
        calls.append(r.size)
        return original(self, r, z)

    monkeypatch.setattr(gs.AggregationHierarchy, "precondition", counting)
    _move_obstacle(graph, planner, blocked, 1)
    r = planner.update(time_budget=1e-9)
    # the warm start's residual is measured and reported, no direction is made for it
    assert r.status == "time_budget" and r.iterations == 0 and not calls
    assert r.residual > planner.rtol
    r = planner.update()
    assert r.status == "converged" and calls


def test_no_cycle_starts_that_the_last_one_says_would_end_past_the_budget():
    graph, planner, blocked = _open_planner(64)
    hierarchy = planner._solver.hierarchy
    assert hierarchy.cycle_seconds > 0  # measured by the set-up's solves
    _move_obstacle(graph, planner, blocked, 1)
    hierarchy.cycle_seconds = 100.0  # as if the last cycle had taken 100 s
    statuses = []
    for _ in range(6):
        r = planner.update(time_budget=60.0)
        statuses.append((r.status, r.iterations))
        if r.status == "converged":
            break
    # refused while the lowered estimate exceeds the minute: 100, 80, 64 s; then 51.2 s
    # fits, a real cycle is timed, and the update converges
    assert statuses[:3] == [("time_budget", 0)] * 3
    assert statuses[3][0] == "converged" and statuses[3][1] > 0
    assert 0 < hierarchy.cycle_seconds < 60.0
    _matches_cold(graph, planner, planner._blocked)


def test_a_cycle_that_ends_past_the_budget_is_still_used(monkeypatch):
    # A budget shorter than one cycle: the estimate lets the cycle start, the cycle overruns
    # the deadline. Its direction must still be stepped along; dropping it would leave such
    # a budget with no progress at all, update after update.
    import time

    from planners import _graph_solver as gs

    graph, planner, blocked = _open_planner(64)
    original = gs.AggregationHierarchy.precondition
    budget = 0.05

    def overrunning(self, r, z):
        original(self, r, z)  # (times the cycle itself: the estimate stays that short)
        time.sleep(2 * budget)

    _move_obstacle(graph, planner, blocked, 1)
    warm = planner.update(time_budget=1e-9)  # the warm start's residual, no direction made
    assert warm.status == "time_budget" and warm.iterations == 0
    monkeypatch.setattr(gs.AggregationHierarchy, "precondition", overrunning)
    residuals = [warm.residual]
    for _ in range(30):
        r = planner.update(time_budget=budget)
        # the first cycle ends past the deadline, so no second one starts
        assert r.iterations == 1
        residuals.append(r.residual)
        if r.status == "converged":
            break
    assert r.status == "converged"
    # each step is a CG step from the last map: its energy error falls, and with it (a
    # hierarchy gains ~8x per cycle) the residual, well before 30 steps
    assert residuals[-1] < residuals[0] * 1e-3
    _matches_cold(graph, planner, planner._blocked)
