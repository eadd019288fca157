"""Budgeted on-line re-plans: what a map after k cycles is worth, and what it costs.

Issue 3 asks for a warm re-plan within 1/10 of a cold solve. At its tolerance (relative
residual 1e-8) that is out of reach wherever the map's change is not local: the warm start's
residual after a plant move is the change of the right-hand side, as large as the
right-hand side itself, and in open space (or from an open corner) the change falls off
algebraically (:mod:`planners._local_correction`), so the warm solve needs about as many
orders of reduction as a cold one. A controller does not need 1e-8 at every tick, though:
it needs the direction of the field along its way. This script measures that for the
budgeted update ``OnlinePlanner.update(max_cycles=k)`` (the on-line mode of the issue) on the
maps of ``bench_planners.py``:

* moves: the plant by one cell at the map's corner and in its interior (``interior/a``:
  along axis a; in a corridor a move along it shifts the whole map behind the plant, a move
  across it changes the map only nearby), and a one-cell
  obstacle moved by one cell (``obstacle/a``: along axis a, plant at the corner; and, as
  ``obst/free``, along the last axis with the inflow spread over every free cell,
  ``source="free"``, whose map a plant move does not change);
  each sample starts from the map converged before the move;
* columns: the best time of the update, as a fraction of a cold ``solve_activity``; its
  relative residual; the angle between its node speed vectors (:func:`planners.node_velocity`)
  and those of the map converged after the same move: the median over all reached nodes, and
  the largest along the converged map's descent path from the plant; how far the update's own
  descent path strays from the converged one (Hausdorff distance in grid spacings, 0: the
  same nodes) and whether it reaches the goal.

A second table times ``update(time_budget=b)`` after the same moves against ``b``: the local
first guess yields to the budget, the set-up's update does not.

Run: ``python benchmarks/bench_online_budget.py [--quick] [--repeat N] [--cycles 1 2 4]
[--budgets 2 5 20] [--json FILE]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_planners import (  # noqa: E402  (the maps and moves of the main benchmark)
    axis_moves,
    best_of,
    endpoints,
    interior_cell,
    make_cases,
    moved,
    obstacle_masks,
)

from planners import (  # noqa: E402
    GridGraph,
    OnlinePlanner,
    avoid_hugepage_stalls,
    descent_path,
    node_velocity,
    solve_activity,
)


def angle_degrees(v, reference):
    """Angle between the rows of ``v`` and ``reference`` (degrees); NaN where either is zero.
    As 2 atan2(|u - w|, |u + w|) of the unit vectors u, w: exact near 0 and 180 degrees,
    where arccos of the cosine loses half the digits (1e-6 degrees for equal vectors)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        u = v / np.linalg.norm(v, axis=1, keepdims=True)
        w = reference / np.linalg.norm(reference, axis=1, keepdims=True)
    angle = 2.0 * np.arctan2(np.linalg.norm(u - w, axis=1), np.linalg.norm(u + w, axis=1))
    return np.degrees(angle)


def path_gap(graph, path, reference):
    """Hausdorff distance between two descent paths' nodes, in grid spacings: how far the
    one strays from the other (0 for the same nodes)."""
    from scipy.spatial import cKDTree

    a = graph.positions[path.nodes] / np.asarray(graph.spacing)
    b = graph.positions[reference.nodes] / np.asarray(graph.spacing)
    return float(max(cKDTree(b).query(a)[0].max(), cKDTree(a).query(b)[0].max()))


def compare(graph, budgeted, converged, start=None):
    """(median angle over reached nodes, largest angle along the converged descent path,
    Hausdorff distance between the two descent paths in spacings, whether the budgeted
    path reaches the goal). The paths start at ``start`` (default: the plant)."""
    angles = angle_degrees(node_velocity(graph, budgeted), node_velocity(graph, converged))
    reference_path = descent_path(graph, converged, start)
    path = descent_path(graph, budgeted, start)
    on_path = reference_path.nodes[:-1]  # the goal's own vector is not followed anywhere
    along = float(np.nanmax(angles[on_path])) if on_path.size else 0.0
    reached = np.asarray(converged.reached, dtype=bool)
    return (float(np.nanmedian(angles[reached])), along, path_gap(graph, path, reference_path),
            bool(path.reached))


def sample(planner, before, after, cycles=None, time_budget=None):
    """One budgeted update (``max_cycles=cycles`` or ``time_budget`` seconds) after the move
    ``before -> after`` (callables that set the planner's configuration), from the map
    converged before it: (seconds, its result, the result converged after the move)."""
    before(planner)
    planner.update()
    after(planner)
    begin = time.perf_counter()
    budgeted = planner.update(max_cycles=cycles, time_budget=time_budget)
    seconds = time.perf_counter() - begin
    budgeted = _snapshot(budgeted)
    converged = _snapshot(planner.update())
    return seconds, budgeted, converged


def _snapshot(result):
    """A copy of the parts of ``result`` that the comparison reads (the planner reuses its
    arrays on the next update)."""
    from copy import copy

    out = copy(result)
    out.activity = np.array(result.activity)
    out.reached = np.array(result.reached)
    return out


def moves(blocked, graph):
    """name -> (before, after, start of the compared paths) for the moves, and the goal
    node."""
    start, goal = endpoints(blocked)
    s = graph.index(np.array(start))
    s2 = graph.index(np.array(moved(blocked, start)))
    mid = interior_cell(blocked)
    m1 = graph.index(np.array(mid))
    flat = blocked.reshape(-1)

    def plant(node, mask=flat):
        def configure(planner):
            planner.set_blocked(mask)
            planner.set_source(node)
        return configure

    # the interior move along each axis: in a corridor, across it and along it differ most
    interior = {f"interior/{axis}": (plant(m1), plant(graph.index(np.array(cell))), None)
                for axis, cell in axis_moves(blocked, mid).items()}
    # the obstacle's move along each axis: in a corridor a move across it changes the
    # corridor's resistance (the map behind shifts), a move along it does not
    obstacle = {}
    for axis in range(blocked.ndim):
        _, masks = obstacle_masks(blocked, [start, goal], axis)
        obstacle[f"obstacle/{axis}"] = (plant(s, masks[0]), plant(s, masks[1]), None)
    return {
        "corner": (plant(s), plant(s2), None),
        **interior,
        **obstacle,
        # the inflow spread over every free cell: plant moves change nothing, obstacle moves
        # change every cell's share (the move along the last axis)
        "obst/free": (plant("free", masks[0]), plant("free", masks[1]), s),
    }, graph.index(np.array(goal))


def run_time_budgets(name, planner, configurations, budgets, repeat):
    """Rows of how long ``update(time_budget=b)`` takes against ``b`` (the median of
    ``repeat`` samples: a budget is about the usual tick, not the best one)."""
    rows = []
    for move, (before, after, _) in configurations.items():
        for budget in budgets:
            samples = [sample(planner, before, after, time_budget=budget)
                       for _ in range(repeat)]
            seconds = [t for t, _, _ in samples]
            k = int(np.argsort(seconds)[len(seconds) // 2])
            budgeted = samples[k][1]
            rows.append({"case": name, "move": move, "budget_s": budget,
                         "seconds": seconds[k], "max_s": max(seconds),
                         "ratio": seconds[k] / budget, "status": budgeted.status,
                         "iterations": budgeted.iterations, "residual": budgeted.residual,
                         "local_skipped": sum(r.info["local_skipped"] for _, r, _ in samples),
                         "samples": repeat})
    return rows


def run_case(name, blocked, cycles, repeat, rtol, budgets=()):
    graph = GridGraph(blocked.shape)
    configurations, t = moves(blocked, graph)
    start = graph.index(np.array(endpoints(blocked)[0]))
    flat = blocked.reshape(-1)
    cold, _ = best_of(repeat, lambda: solve_activity(graph, start, t, flat, rtol=rtol))
    planner = OnlinePlanner(graph, rtol=rtol)
    planner.set_sink(t)
    rows = []
    for move, (before, after, path_start) in configurations.items():
        sample(planner, before, after, 1)  # warm-up: new arrays, the first set-up updates
        for k in cycles:
            best = None
            for _ in range(repeat):
                seconds, budgeted, converged = sample(planner, before, after, k)
                if best is None or seconds < best[0]:
                    best = (seconds, budgeted, converged)
            seconds, budgeted, converged = best
            median, along, gap, reaches = compare(graph, budgeted, converged, path_start)
            rows.append({"case": name, "move": move, "cycles": k, "seconds": seconds,
                         "cold_s": cold, "fraction": seconds / cold,
                         "iterations": budgeted.iterations, "residual": budgeted.residual,
                         "status": budgeted.status, "median_deg": median, "path_max_deg": along,
                         "path_gap": gap, "reaches_goal": reaches})
    budget_rows = run_time_budgets(name, planner, configurations, budgets, repeat)
    return rows, budget_rows


def print_table(rows):
    head = (f"{'case':18} {'move':10} {'k':>2} {'it':>3} {'ms':>8} {'/cold':>6} {'residual':>9} "
            f"{'median°':>8} {'path max°':>9} {'path gap':>8} {'reaches':>7}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['case']:18} {r['move']:10} {r['cycles']:>2} {r['iterations']:>3} "
              f"{1e3 * r['seconds']:8.1f} {r['fraction']:6.3f} {r['residual']:9.1e} "
              f"{r['median_deg']:8.2g} {r['path_max_deg']:9.2g} {r['path_gap']:8.2g} "
              f"{str(r['reaches_goal']):>7}")
    print("k: the update's cycle budget; it: the CG iterations it used (fewer when it met the "
          "tolerance first); /cold: its best time over a cold solve_activity's; angles: its "
          "node speed vectors against those of the map converged after the same move; path gap: "
          "the Hausdorff distance between its descent path and the converged one (spacings)")


def print_budget_table(rows):
    head = (f"{'case':18} {'move':10} {'budget ms':>9} {'median ms':>9} {'max ms':>8} "
            f"{'/budget':>7} {'it':>3} {'residual':>9} {'status':>11} {'skipped':>7}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['case']:18} {r['move']:10} {1e3 * r['budget_s']:9.1f} "
              f"{1e3 * r['seconds']:9.1f} {1e3 * r['max_s']:8.1f} {r['ratio']:7.2f} "
              f"{r['iterations']:>3} {r['residual']:9.1e} {r['status']:>11} "
              f"{r['local_skipped']:>3}/{r['samples']}")
    print("update(time_budget=...): the median and largest time of the samples, the median over "
          "the budget, and the median sample's iterations, residual and status; skipped: in how "
          "many samples the local first guess did not fit the budget (the set-up's update and "
          "the first residual are always made)")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small grids (seconds)")
    parser.add_argument("--repeat", type=int, default=3, help="best of N timings (default 3)")
    parser.add_argument("--cycles", type=int, nargs="+", default=[1, 2, 4],
                        help="cycle budgets (default 1 2 4)")
    parser.add_argument("--rtol", type=float, default=1e-8)
    parser.add_argument("--budgets", type=float, nargs="*", default=[2.0, 5.0, 20.0],
                        help="time budgets in ms (default 2 5 20; none: skip that table)")
    parser.add_argument("--json", help="also write the rows as JSON")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error(f"--repeat must be at least 1, got {args.repeat}")
    if any(k < 1 for k in args.cycles):
        parser.error(f"--cycles must be positive, got {args.cycles}")
    if any(not (b > 0 and np.isfinite(b)) for b in args.budgets):
        parser.error(f"--budgets must be positive milliseconds, got {args.budgets}")
    avoid_hugepage_stalls()  # as bench_planners.py: fresh set-ups otherwise stall
    warm_up = np.zeros((40, 40), dtype=bool)
    solve_activity(GridGraph(warm_up.shape), 0, warm_up.size - 1, warm_up)
    rows, budget_rows = [], []
    budgets = [1e-3 * b for b in args.budgets]
    for name, blocked in make_cases(args.quick):
        cycle_rows, time_rows = run_case(name, blocked, args.cycles, args.repeat, args.rtol,
                                         budgets)
        rows += cycle_rows
        budget_rows += time_rows
        print(f"done: {name}", flush=True)
    print()
    print_table(rows)
    if budget_rows:
        print()
        print_budget_table(budget_rows)
    if args.json:
        with open(args.json, "w") as handle:
            json.dump({"cycles": rows, "time_budgets": budget_rows}, handle, indent=1)


if __name__ == "__main__":
    main()
