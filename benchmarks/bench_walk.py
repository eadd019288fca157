"""A plant walking through the map: the cost of each on-line re-plan along the way.

``bench_planners.py`` times single one-cell moves back and forth. Here the plant walks
``--steps`` cells (default 80; ``--quick``: 24 on the small maps) one cell per update, from
the interior cell of each map of ``bench_planners.py`` along the longest straight free line
through it (in the serpentine maze: along its corridor, where each move shifts the whole
map behind the plant by one cell's drop). Every update runs to rtol 1e-8. Three planners:

* ``default``: ``OnlinePlanner`` as it is: the local first guess in a box around the move,
  with the constants of the pieces outside the box (``planners._box_exits``), the box's
  factor kept while the obstacles stay;
* ``box only``: the same without the pieces' constants (``planners._local_correction.PIECES``
  set to False for this run);
* ``no guess``: ``OnlinePlanner(local_correction=False)``, the warm start alone.

Columns: median, mean and largest update time, median and largest CG iterations, and the
median over a cold ``solve_activity`` of the first map (best of 3).

Run: ``python benchmarks/bench_walk.py [--quick] [--steps N] [--json FILE]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_planners import best_of, endpoints, interior_cell, make_cases  # noqa: E402

from planners import (  # noqa: E402
    GridGraph,
    OnlinePlanner,
    avoid_hugepage_stalls,
    solve_activity,
)
from planners import _local_correction as local_correction  # noqa: E402


def straight_walk(blocked, cell, steps):
    """The longest run of free cells from ``cell`` along one axis direction (at most
    ``steps`` moves), as a list of cells."""
    best = []
    for axis in range(blocked.ndim):
        for sign in (1, -1):
            run, c = [], np.array(cell)
            while (len(run) <= steps and 0 <= c[axis] < blocked.shape[axis]
                   and not blocked[tuple(c)]):
                run.append(tuple(int(v) for v in c))
                c = c.copy()
                c[axis] += sign
            if len(run) > len(best):
                best = run
    return best


class _BoxOnly:
    """Boxes without the pieces outside them (the ``box only`` planner)."""

    def __enter__(self):
        local_correction.PIECES = False

    def __exit__(self, *exc):
        local_correction.PIECES = True


def walk(graph, blocked, cells, goal, rtol, **options):
    """(seconds, iterations) of each update while the plant steps along ``cells``."""
    planner = OnlinePlanner(graph, rtol=rtol, **options)
    planner.set_blocked(blocked.reshape(-1))
    planner.set_sink(goal)
    planner.set_source(graph.index(np.array(cells[0])))
    planner.update()
    seconds, iterations = [], []
    for cell in cells[1:]:
        planner.set_source(graph.index(np.array(cell)))
        start = time.perf_counter()
        result = planner.update()
        seconds.append(time.perf_counter() - start)
        iterations.append(result.iterations)
        if result.status != "converged":
            raise RuntimeError(f"an update ended {result.status!r}")
    return np.array(seconds), np.array(iterations)


def run_case(name, blocked, steps, rtol):
    graph = GridGraph(blocked.shape)
    cells = straight_walk(blocked, interior_cell(blocked), steps)
    goal = graph.index(np.array(endpoints(blocked)[1]))
    flat = blocked.reshape(-1)
    first = graph.index(np.array(cells[0]))
    cold, _ = best_of(3, lambda: solve_activity(graph, first, goal, flat, rtol=rtol))
    rows = []
    for planner in ("default", "box only", "no guess"):
        options = {"local_correction": False} if planner == "no guess" else {}
        if planner == "box only":
            with _BoxOnly():
                seconds, iterations = walk(graph, blocked, cells, goal, rtol, **options)
        else:
            seconds, iterations = walk(graph, blocked, cells, goal, rtol, **options)
        rows.append({"case": name, "planner": planner, "steps": len(cells) - 1,
                     "axis_start": list(cells[0]), "median_s": float(np.median(seconds)),
                     "mean_s": float(seconds.mean()), "max_s": float(seconds.max()),
                     "median_it": float(np.median(iterations)),
                     "max_it": int(iterations.max()), "cold_s": cold})
    return rows


def print_table(rows):
    head = (f"{'case':18} {'planner':9} {'steps':>5} {'median ms':>9} {'mean ms':>8} "
            f"{'max ms':>8} {'it med':>6} {'it max':>6} {'med/cold':>8}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['case']:18} {r['planner']:9} {r['steps']:>5} {1e3 * r['median_s']:9.1f} "
              f"{1e3 * r['mean_s']:8.1f} {1e3 * r['max_s']:8.1f} {r['median_it']:6.0f} "
              f"{r['max_it']:>6} {r['median_s'] / r['cold_s']:8.3f}")
    print("one update per one-cell step of the plant, each to rtol 1e-8; cold: best of 3 "
          "solve_activity of the first map")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small maps, 24 steps")
    parser.add_argument("--steps", type=int, default=None, help="steps of the walk (80)")
    parser.add_argument("--rtol", type=float, default=1e-8)
    parser.add_argument("--json", help="also write the rows as JSON")
    args = parser.parse_args(argv)
    steps = args.steps if args.steps is not None else (24 if args.quick else 80)
    if steps < 1:
        parser.error("--steps must be at least 1")
    avoid_hugepage_stalls()
    warm_up = np.zeros((40, 40), dtype=bool)
    solve_activity(GridGraph(warm_up.shape), 0, warm_up.size - 1, warm_up)
    rows = []
    for name, blocked in make_cases(args.quick):
        rows += run_case(name, blocked, steps, args.rtol)
        print(f"done: {name}", flush=True)
    print()
    print_table(rows)
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(rows, handle, indent=1)


if __name__ == "__main__":
    main()
