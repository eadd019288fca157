"""The measurement of benchmarks/bench_online_budget.py on a small map."""

import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
import bench_online_budget as bench  # noqa: E402

from planners import GridGraph, random_blocks, solve_activity  # noqa: E402


def test_angle_degrees_of_known_vectors():
    v = np.array([[1.0, 0.0], [1.0, 1.0], [0.0, 2.0], [0.0, 0.0]])
    reference = np.array([[1.0, 0.0], [1.0, 0.0], [-3.0, 0.0], [1.0, 0.0]])
    angles = bench.angle_degrees(v, reference)
    np.testing.assert_allclose(angles[:3], [0.0, 45.0, 90.0], atol=1e-12)
    assert np.isnan(angles[3])  # a zero vector has no direction


def test_budgeted_updates_are_compared_with_the_converged_map():
    blocked = random_blocks(40, 0.2, block_size=(2, 5), seed=3, keep_free=[(0, 0), (39, 39)],
                            margin=2)
    graph = GridGraph(blocked.shape)
    converged = solve_activity(graph, 0, blocked.size - 1, blocked.reshape(-1), rtol=1e-10)
    median, along, gap, reaches = bench.compare(graph, converged, converged)
    assert median == 0.0 and along == 0.0 and gap == 0.0 and reaches
    rows, budget_rows = bench.run_case("blocks 40²", blocked, cycles=(1, 8), repeat=1,
                                       rtol=1e-8, budgets=(1e-9, 60.0))
    assert [(r["move"], r["cycles"]) for r in rows] == [
        (m, k) for m in ("corner", "interior/0", "interior/1", "obstacle/0", "obstacle/1",
                         "obst/free")
        for k in (1, 8)]
    for r in rows:
        assert r["iterations"] <= r["cycles"] and r["seconds"] > 0 and r["reaches_goal"]
        if r["cycles"] == 8:  # enough to converge: the converged map itself
            assert r["status"] == "converged" and r["residual"] <= 1e-8
            assert r["path_max_deg"] < 1e-3 and r["path_gap"] == 0.0
    # one cycle after an interior move leaves the map short of the tolerance
    interior = next(r for r in rows if r["move"] == "interior/0" and r["cycles"] == 1)
    assert interior["residual"] > 1e-8 and interior["median_deg"] > 0
    # the time budgets: every move at each budget; a minute is enough to converge, a
    # nanosecond is over before the first iteration
    assert [(r["move"], r["budget_s"]) for r in budget_rows] == [
        (m, b) for m in ("corner", "interior/0", "interior/1", "obstacle/0", "obstacle/1",
                         "obst/free")
        for b in (1e-9, 60.0)]
    for r in budget_rows:
        assert r["seconds"] > 0 and r["ratio"] == r["seconds"] / r["budget_s"]
        if r["budget_s"] == 60.0:
            assert r["status"] == "converged" and r["residual"] <= 1e-8
        else:
            assert r["iterations"] == 0 and r["status"] in ("time_budget", "converged")


def test_path_gap_is_the_hausdorff_distance_in_spacings():
    from types import SimpleNamespace

    graph = GridGraph((5, 6), spacing=(0.5, 2.0))
    along_row = SimpleNamespace(nodes=graph.index(np.array([(0, j) for j in range(6)])))
    detour = SimpleNamespace(nodes=graph.index(np.array([(0, 0), (1, 0), (2, 0), (2, 1),
                                                         (2, 2), (1, 2), (0, 2), (0, 3),
                                                         (0, 4), (0, 5)])))
    assert bench.path_gap(graph, along_row, along_row) == 0.0
    assert bench.path_gap(graph, detour, along_row) == 2.0  # (2, 0) and (2, 2): two rows off
    assert bench.path_gap(graph, along_row, detour) == 2.0  # symmetric
