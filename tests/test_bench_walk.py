"""benchmarks/bench_walk.py on small maps: the walk it takes and the rows it reports."""

import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
import bench_walk as bench  # noqa: E402

from planners import serpentine_maze  # noqa: E402


def test_the_walk_is_the_longest_straight_free_run():
    blocked = np.ones((7, 9), dtype=bool)
    blocked[3, 1:8] = False  # a row of 7 free cells
    blocked[1:6, 4] = False  # a column of 5 through (3, 4)
    run = bench.straight_walk(blocked, (3, 4), steps=10)
    assert run[0] == (3, 4) and len(run) == 4  # to (3, 7) or (3, 1): 3 moves either way
    assert all(not blocked[c] for c in run)
    steps = zip(run[:-1], run[1:], strict=True)
    assert all(abs(a[1] - b[1]) == 1 and a[0] == b[0] for a, b in steps)
    assert len(bench.straight_walk(blocked, (3, 4), steps=2)) == 3  # capped at the steps


def test_a_walk_along_a_corridor_needs_fewer_iterations_with_the_pieces():
    # 160^2: boxes of up to 1/8 of the free cells (radius 24), which the pieces' constants
    # turn from a residual ~ 1/L into one ~ exp(-pi 21 / 8): a few iterations fewer
    blocked = serpentine_maze(160, corridor=8, wall=2)
    rows = {r["planner"]: r for r in bench.run_case("serpentine 160²", blocked, 6, 1e-8)}
    assert set(rows) == {"default", "box only", "no guess"}
    for r in rows.values():
        assert r["steps"] == 6 and 0 < r["median_s"] <= r["max_s"] and r["cold_s"] > 0
    assert rows["default"]["max_it"] < rows["box only"]["max_it"] <= rows["no guess"]["max_it"]
