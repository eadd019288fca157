"""Benchmark of the equilibrium activity solver against the usual alternatives, in one table.

For each map (random blocks and a serpentine maze at 512² and 1024², random blocks at 128³;
``--quick``: 128², 256², 32³) the same problem (plant at one corner, goal at the opposite one,
Neumann obstacles, relative residual 1e-8) is solved by

* ``planners.solve_activity`` cold (``method="auto"``: the grid multigrid), on the threads of
  ``--threads`` (default: ``planners.get_num_threads()``) and, for comparison, on one thread,
* a warm re-plan after the plant moves by one cell: ``planners.OnlinePlanner.update`` (previous
  map as the start, solver set-up kept), and for reference ``solve_activity(initial=...)``;
  and after a one-cell obstacle moves by one cell along each axis (the slowest counts),
  the set-up updated exactly, made anew, or reused,
* pyamg (smoothed aggregation and Ruge-Stuben, each preconditioning CG; setup + solve, the
  faster of the two is reported) on the same grounded Laplacian,
* scipy's sparse direct solve (SuperLU, COLAMD ordering; 2-D only: 3-D fill-in is hopeless),
* scipy's Dijkstra: the full distance map from the goal on the same 4/6-connected graph,

and the times are converted to sweep-equivalents: time divided by the time of one 5-point
(7-point in 3-D) Jacobi sweep over the grid, both the nominal ``cells / 1.7e9 s`` of one core
and a numba sweep measured here. Targets (issue 3): ≥ 25× faster than pyamg at 1024², within
2× of Dijkstra, 128³ in ≤ 1 s, warm re-plan ≤ 1/10 of cold.

Every other column runs on ``--threads`` threads; pyamg, SuperLU and Dijkstra use one core.

Run: ``python benchmarks/bench_planners.py [--quick] [--repeat N] [--threads N] [--json FILE]
[--streamline] [--cspace]``
(pyamg: ``pip install -e .[bench]``).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from planners import (
    GridGraph,
    OnlinePlanner,
    avoid_hugepage_stalls,
    descent_path,
    get_num_threads,
    random_blocks,
    serpentine_maze,
    set_num_threads,
    solve_activity,
)
from planners._baselines import free_adjacency
from planners._jit import njit

NOMINAL_CELLS_PER_SECOND = 1.7e9


# %% the reference sweep --------------------------------------------------------------------
@njit
def jacobi_sweep_2d(a, free, out):
    """One masked 5-point Jacobi sweep (the unit of work of any stencil solver)."""
    n0, n1 = a.shape
    for i in range(n0):
        for j in range(n1):
            s = 0.0
            if i > 0:
                s += a[i - 1, j]
            if i < n0 - 1:
                s += a[i + 1, j]
            if j > 0:
                s += a[i, j - 1]
            if j < n1 - 1:
                s += a[i, j + 1]
            out[i, j] = 0.25 * s if free[i, j] else 0.0


@njit
def jacobi_sweep_3d(a, free, out):
    n0, n1, n2 = a.shape
    for i in range(n0):
        for j in range(n1):
            for k in range(n2):
                s = 0.0
                if i > 0:
                    s += a[i - 1, j, k]
                if i < n0 - 1:
                    s += a[i + 1, j, k]
                if j > 0:
                    s += a[i, j - 1, k]
                if j < n1 - 1:
                    s += a[i, j + 1, k]
                if k > 0:
                    s += a[i, j, k - 1]
                if k < n2 - 1:
                    s += a[i, j, k + 1]
                out[i, j, k] = s / 6.0 if free[i, j, k] else 0.0


def _numpy_sweep(a, free):
    """The NumPy twin of the sweep kernels (checked once per run)."""
    padded = np.pad(a, 1)
    total = np.zeros_like(a)
    for axis in range(a.ndim):
        for step in (0, 2):
            index = [slice(1, -1)] * a.ndim
            index[axis] = slice(step, step + a.shape[axis])
            total += padded[tuple(index)]
    return np.where(free, total / (2 * a.ndim), 0.0)


def measured_sweep_seconds(free, repeat=25):
    """Best of ``repeat`` numba 5-point (7-point) sweeps: the unit of "sweep-equivalents".
    Many repeats because one sweep is short (~0.6 ms at 1024^2) and a single interruption
    by the other core's work would otherwise inflate it (seen: 1.43 ms once with 5)."""
    a = np.random.default_rng(0).random(free.shape)
    out = np.empty_like(a)
    kernel = jacobi_sweep_2d if free.ndim == 2 else jacobi_sweep_3d
    kernel(a, free, out)
    np.testing.assert_allclose(out, _numpy_sweep(a, free), rtol=1e-12)
    best = np.inf
    for _ in range(repeat):
        start = time.perf_counter()
        kernel(a, free, out)
        best = min(best, time.perf_counter() - start)
    return best


# %% maps -----------------------------------------------------------------------------------
def make_cases(quick):
    sizes = (128, 256) if quick else (512, 1024)
    cube = 32 if quick else 128
    cases = []
    for n in sizes:
        corners = [(0, 0), (n - 1, n - 1)]
        cases.append((f"blocks {n}²", random_blocks(n, 0.2, block_size=(2, n // 32), seed=0,
                                                    keep_free=corners, margin=2)))
        # corridors of 8 cells between walls of 2: n/10 switchbacks
        cases.append((f"serpentine {n}²", serpentine_maze(n, corridor=8, wall=2)))
    corners = [(0, 0, 0), (cube - 1,) * 3]
    cases.append((f"blocks {cube}³", random_blocks((cube,) * 3, 0.15, block_size=(2, cube // 12),
                                                   seed=0, keep_free=corners, margin=2)))
    return cases


def endpoints(blocked):
    free = np.argwhere(~blocked)
    return tuple(free[0]), tuple(free[-1])


def moved(blocked, cell, axes=None):
    """A free neighbour of ``cell`` (the plant's one-cell move), the first along ``axes``
    (default: every axis in order), +1 before -1."""
    for axis in range(blocked.ndim) if axes is None else axes:
        for step in (1, -1):
            c = list(cell)
            c[axis] += step
            if 0 <= c[axis] < blocked.shape[axis] and not blocked[tuple(c)]:
                return tuple(c)
    raise ValueError("the plant has no free neighbour")


def axis_moves(blocked, cell):
    """axis -> a free neighbour of ``cell`` along that axis (axes without one left out).
    A move's cost depends on its direction: in a corridor a move across it changes the map
    only nearby, a move along it shifts the whole map behind the plant."""
    out = {}
    for axis in range(blocked.ndim):
        try:
            out[axis] = moved(blocked, cell, axes=(axis,))
        except ValueError:
            continue
    return out


def interior_cell(blocked):
    """The free cell nearest 0.4 of the way along every axis (a plant away from the walls)."""
    free = np.argwhere(~blocked)
    return tuple(free[np.argmin(np.linalg.norm(free - 0.4 * np.array(blocked.shape), axis=1))])


def obstacle_masks(blocked, avoid, axis=None):
    """Two obstacle masks: ``blocked`` plus one obstacle cell in free space near 0.4 of the
    way along every axis, and the same cell moved one further along ``axis`` (default the
    last; the obstacle's one-cell move; both cells free before, neither the plant's nor the
    goal's)."""
    free = np.argwhere(~blocked)
    order = np.argsort(np.linalg.norm(free - 0.4 * np.array(blocked.shape), axis=1))
    last = blocked.ndim - 1 if axis is None else axis
    for cell in free[order]:
        step = cell.copy()
        step[last] += 1
        cells = [tuple(int(c) for c in cell), tuple(int(c) for c in step)]
        if step[last] >= blocked.shape[last] or blocked[cells[1]] or any(
            tuple(a) in cells for a in avoid
        ):
            continue
        masks = []
        for where in cells:
            mask = blocked.copy()
            mask[where] = True
            masks.append(mask.reshape(-1))
        return cells[0], masks
    raise ValueError("no two free neighbouring cells for the moving obstacle")


def time_obstacle_moves(online, masks, repeat):
    """(mean and best seconds, last result, new set-ups, reused set-ups, updated set-ups) of
    updates after the obstacle moves back and forth by one cell; the mean includes the new
    set-ups the planner makes."""
    for mask in (masks[0], masks[1], masks[0]):  # warm-up: the first calls load kernels
        online.set_blocked(mask)
        online.update()
    counts = (online.setups, online.refreshes, online.rebuilds)
    times, result = [], None
    for k in range(max(repeat, 8)):
        online.set_blocked(masks[(k + 1) % 2])
        begin = time.perf_counter()
        result = online.update()
        times.append(time.perf_counter() - begin)
    after = (online.setups, online.refreshes, online.rebuilds)
    return (float(np.mean(times)), min(times), result,
            *(b - a for a, b in zip(counts, after, strict=True)))


def time_axis_moves(online, graph, blocked, cell, repeat):
    """(seconds, result, per-axis list) for one-cell plant moves from ``cell`` along each
    axis (:func:`axis_moves`): the slowest axis's best time and result, and for every axis
    ``{"axis", "s", "it", "local_cells"}``."""
    a = graph.index(np.array(cell))
    per_axis, worst = [], None
    for axis, neighbour in axis_moves(blocked, cell).items():
        seconds, result = time_moves(online, a, graph.index(np.array(neighbour)), repeat)
        per_axis.append({"axis": axis, "s": seconds, "it": result.iterations,
                         "local_cells": result.info["local_cells"]})
        if worst is None or seconds > worst[0]:
            worst = (seconds, result)
    return (*worst, per_axis)


def time_moves(online, a, b, repeat):
    """(best seconds, its result) of on-line updates after one-cell plant moves a <-> b."""
    online.set_source(a)
    online.update()
    best, best_result = np.inf, None
    for k in range(max(repeat, 5)):  # the first updates also pay page faults of new arrays
        online.set_source(b if k % 2 == 0 else a)
        begin = time.perf_counter()
        result = online.update()
        elapsed = time.perf_counter() - begin
        if elapsed < best:
            best, best_result = elapsed, result
    return best, best_result


# %% competitors ----------------------------------------------------------------------------
def grounded_system(graph, blocked, s, t, reached):
    """The Neumann system on the plant-goal component, grounded at the goal (non-singular)."""
    laplacian = graph.laplacian(~reached)
    keep = np.flatnonzero(reached & (np.arange(graph.n_nodes) != t))
    matrix = laplacian[keep][:, keep].tocsr()
    rhs = np.zeros(graph.n_nodes)
    rhs[s] = 1.0
    return matrix, rhs[keep]


def time_pyamg(matrix, rhs, rtol):
    try:
        import pyamg
    except ImportError:
        return None, "pyamg not installed"
    best, label = np.inf, ""
    builders = (("SA", pyamg.smoothed_aggregation_solver), ("RS", pyamg.ruge_stuben_solver))
    for name, build in builders:
        start = time.perf_counter()
        ml = build(matrix)
        residuals = []
        x = ml.solve(rhs, tol=rtol, accel="cg", residuals=residuals, maxiter=500)
        seconds = time.perf_counter() - start
        relative = np.linalg.norm(rhs - matrix @ x) / np.linalg.norm(rhs)
        if relative > 10 * rtol:
            continue
        if seconds < best:
            best, label = seconds, f"{name}, {len(residuals) - 1} it"
    return (best if np.isfinite(best) else None), label


def time_direct(matrix, rhs):
    from scipy.sparse.linalg import spsolve

    start = time.perf_counter()
    spsolve(matrix.tocsc(), rhs, permc_spec="COLAMD")
    return time.perf_counter() - start


def time_dijkstra(graph, blocked, t):
    from scipy.sparse.csgraph import dijkstra

    adjacency = free_adjacency(graph, blocked)
    start = time.perf_counter()
    dijkstra(adjacency, indices=t)
    return time.perf_counter() - start


def best_of(repeat, function):
    best, value = np.inf, None
    for _ in range(repeat):
        start = time.perf_counter()
        value = function()
        best = min(best, time.perf_counter() - start)
    return best, value


# %% the run --------------------------------------------------------------------------------
def run_case(name, blocked, *, repeat, rtol, with_direct, with_pyamg):
    graph = GridGraph(blocked.shape)
    start_cell, goal_cell = endpoints(blocked)
    s, t = graph.index(np.array(start_cell)), graph.index(np.array(goal_cell))
    flat = blocked.reshape(-1)
    cold_seconds, cold = best_of(repeat, lambda: solve_activity(graph, s, t, flat, rtol=rtol))
    threads = get_num_threads()
    set_num_threads(1)
    one_thread_seconds, one_thread = best_of(
        repeat, lambda: solve_activity(graph, s, t, flat, rtol=rtol))
    set_num_threads(threads)
    if not np.array_equal(one_thread.activity, cold.activity):
        raise RuntimeError(f"{name}: the map on one thread differs from the map on {threads}")
    s2 = graph.index(np.array(moved(blocked, start_cell)))
    # Warm re-plan as on-line use does it: an OnlinePlanner keeps the map and the solver's
    # set-up (the obstacles do not change); each timed update follows a one-cell plant move
    # (back and forth between two neighbouring cells). The plant starts in the map's corner,
    # where the local first guess captures the change, and for comparison in the interior.
    online = OnlinePlanner(graph, rtol=rtol)
    online.set_blocked(flat)
    online.set_sink(t)
    # Each move is timed along every axis and the slowest counts.
    warm_seconds, warm, warm_axes = time_axis_moves(online, graph, blocked, start_cell, repeat)
    mid_cell = interior_cell(blocked)
    mid_seconds, mid, mid_axes = time_axis_moves(online, graph, blocked, mid_cell, repeat)
    online.set_source(s)
    online.update()
    # An obstacle moving by one cell (one cell in free space, back and forth), all with the
    # local first guess: the default planner (the set-up updated exactly), the baseline of
    # a new set-up per move (rebuild_setup=False), and reuse_setup=True (the coarse levels
    # kept as they were)
    # The default is timed for a move along every axis (in a corridor a move across it
    # changes the corridor's resistance, a move along it does not), the slowest counts, and
    # the other two modes are timed on that axis.
    def timed(masks, options):
        planner = OnlinePlanner(graph, rtol=rtol, **options)
        planner.set_source(s)
        planner.set_sink(t)
        return time_obstacle_moves(planner, masks, repeat)

    obstacle, obstacle_axes, slowest = {}, [], None
    for axis in range(blocked.ndim):
        corner, masks = obstacle_masks(blocked, [start_cell, goal_cell], axis)
        default = timed(masks, {})
        obstacle_axes.append({"axis": axis, "cell": [int(c) for c in corner],
                              "s": default[0], "it": default[2].iterations})
        if slowest is None or default[0] > obstacle["default"][0]:
            obstacle["default"], slowest = default, (corner, masks)
    box_corner, masks = slowest
    for mode, options in {"new": {"rebuild_setup": False},
                          "reuse": {"reuse_setup": True}}.items():
        obstacle[mode] = timed(masks, options)
    # The on-line mode: a fixed budget of cycles per control tick after the move, each time
    # from a converged map (best of ``repeat``: a single sample caught host stalls).
    budget_seconds, budget = np.inf, None
    for _ in range(max(repeat, 5)):
        online.set_source(s2 if online.result.source[s] > 0 else s)
        begin = time.perf_counter()
        result = online.update(max_cycles=2)
        elapsed = time.perf_counter() - begin
        if elapsed < budget_seconds:
            budget_seconds, budget = elapsed, result
        online.update()  # converge again before the next sample
    budget_path = descent_path(graph, budget)
    warm_start_seconds, warm_start = best_of(
        repeat, lambda: solve_activity(graph, s2, t, flat, rtol=rtol, initial=cold.activity)
    )
    row = {
        "case": name,
        "cells": graph.n_nodes,
        "free": int((~flat).sum()),
        "method": cold.method,
        "cold_s": cold_seconds,
        "threads": threads,
        "cold_one_thread_s": one_thread_seconds,
        "cold_it": cold.iterations,
        "cold_residual": cold.residual,
        "warm_s": warm_seconds,
        "warm_it": warm.iterations,
        "warm_residual": warm.residual,
        "warm_local_cells": warm.info["local_cells"],
        "warm_axes": warm_axes,
        "mid_cell": [int(c) for c in mid_cell],
        "mid_s": mid_seconds,
        "mid_it": mid.iterations,
        "mid_local_cells": mid.info["local_cells"],
        "mid_axes": mid_axes,
        "budget2_s": budget_seconds,
        "budget2_residual": budget.residual,
        "budget2_descent_reaches_goal": bool(budget_path.reached),
        "obstacle_corner": [int(c) for c in box_corner],
        "obstacle_axes": obstacle_axes,
        **{f"obstacle_{mode}_{key}": value
           for mode, (mean, best, last, setups, reuses, updates) in obstacle.items()
           for key, value in (("s", mean), ("best_s", best), ("it", last.iterations),
                              ("setups", setups), ("reuses", reuses), ("updates", updates))},
        "initial_only_s": warm_start_seconds,
        "initial_only_it": warm_start.iterations,
        "sweep_nominal_s": graph.n_nodes / NOMINAL_CELLS_PER_SECOND,
        "sweep_measured_s": measured_sweep_seconds(~blocked),
    }
    matrix, rhs = grounded_system(graph, flat, s, t, cold.reached)
    row["pyamg_s"], row["pyamg_note"] = None, "skipped"
    if with_pyamg:  # best of two runs (each is set-up + solve)
        runs = [time_pyamg(matrix, rhs, rtol) for _ in range(min(repeat, 2))]
        row["pyamg_s"], row["pyamg_note"] = min(runs, key=lambda r: np.inf if r[0] is None
                                                else r[0])
    row["direct_s"] = time_direct(matrix, rhs) if (with_direct and blocked.ndim == 2) else None
    row["dijkstra_s"] = min(time_dijkstra(graph, flat, t) for _ in range(repeat))
    return row


def _fmt(seconds):
    return "—" if seconds is None else f"{seconds:8.3f}"


def _ratio(other, ours):
    return "—" if other is None else f"{other / ours:6.1f}×"


def _axes(per_axis):
    """'axis 0 7.1 ms 0 it (13545 cells), axis 1 ...' of :func:`time_axis_moves`."""
    return ", ".join(f"axis {m['axis']} {1e3 * m['s']:.1f} ms {m['it']} it"
                     f" ({m['local_cells']} cells)" for m in per_axis)


def print_table(rows):
    header = (f"{'case':<17} {'cells':>9} {'cold s':>8} {'1 thr s':>8} {'it':>3} {'sweeps':>11} "
              f"{'warm s':>8} {'it':>3} {'warm/cold':>9} {'mid s':>7} {'it':>3} {'mid/cold':>8} "
              f"{'obst s':>7} {'obst/cold':>9} {'new-setup s':>11} {'reuse s':>8} "
              f"{'pyamg s':>8} {'pyamg/us':>8} "
              f"{'direct s':>8} {'dir/us':>7} {'dijkstra':>8} {'us/dijk':>7}")
    print(header)
    print("-" * len(header))
    for r in rows:
        measured = r["cold_s"] / r["sweep_measured_s"]
        sweeps = f"{measured:4.0f}/{r['cold_s'] / r['sweep_nominal_s']:<5.0f}"
        print(f"{r['case']:<17} {r['cells']:>9} {r['cold_s']:8.3f} {r['cold_one_thread_s']:8.3f} "
              f"{r['cold_it']:>3} {sweeps:>11} "
              f"{r['warm_s']:8.3f} {r['warm_it']:>3} {r['warm_s'] / r['cold_s']:9.3f} "
              f"{r['mid_s']:7.3f} {r['mid_it']:>3} {r['mid_s'] / r['cold_s']:8.3f} "
              f"{r['obstacle_default_s']:7.3f} {r['obstacle_default_s'] / r['cold_s']:9.3f} "
              f"{r['obstacle_new_s']:11.3f} {r['obstacle_reuse_s']:8.3f} "
              f"{_fmt(r['pyamg_s'])} {_ratio(r['pyamg_s'], r['cold_s']):>8} "
              f"{_fmt(r['direct_s'])} {_ratio(r['direct_s'], r['cold_s']):>7} "
              f"{r['dijkstra_s']:8.3f} {r['cold_s'] / r['dijkstra_s']:6.2f}×")
    print(f"threads: {rows[0]['threads']} (1 thr s: the same cold solve on one thread, same map "
          "bit for bit); sweeps = cold time / one single-thread sweep, measured numba / nominal "
          "1.7 Gcell/s; warm: the plant moves by one cell in the map's corner, mid: in its "
          "interior (each along every axis, the slowest shown); obst: a one-cell obstacle "
          "moves by one cell, mean of 8 updates (the set-up updated exactly, the default; "
          "along every axis, the slowest shown), new-setup: a new set-up each "
          "(rebuild_setup=False), reuse: with reuse_setup=True (including the new set-ups "
          "it makes; both on the slowest axis); pyamg = best of SA and RS with CG, setup + "
          "solve")
    for r in rows:
        print(f"  {r['case']}: solver {r['method']}, residual {r['cold_residual']:.1e} "
              f"(warm {r['warm_residual']:.1e}; local first guess over {r['warm_local_cells']} "
              f"cells, {r['mid_local_cells']} mid at {tuple(r['mid_cell'])}; by axis, corner "
              f"{_axes(r['warm_axes'])}, mid {_axes(r['mid_axes'])}), "
              f"pyamg {r['pyamg_note']}, one measured sweep "
              f"{1e3 * r['sweep_measured_s']:.2f} ms; solve_activity(initial=previous map) "
              f"without set-up reuse {r['initial_only_s']:.3f} s, {r['initial_only_it']} it; "
              f"on-line update with 2 cycles {1e3 * r['budget2_s']:.1f} ms, residual "
              f"{r['budget2_residual']:.1e}, descent "
              f"{'reaches' if r['budget2_descent_reaches_goal'] else 'MISSES'} the goal; "
              f"obstacle at {tuple(r['obstacle_corner'])} (by axis: "
              + ", ".join(f"axis {a['axis']} {1e3 * a['s']:.1f} ms {a['it']} it"
                          for a in r["obstacle_axes"]) + "): "
              + "; ".join(
                  f"{mode} best {1e3 * r[f'obstacle_{mode}_best_s']:.1f} ms, last "
                  f"{r[f'obstacle_{mode}_it']} it, set-ups {r[f'obstacle_{mode}_setups']} new "
                  f"/ {r[f'obstacle_{mode}_updates']} updated / "
                  f"{r[f'obstacle_{mode}_reuses']} reused"
                  for mode in ("default", "new", "reuse")))


def print_targets(rows, quick):
    big = max(r["cells"] for r in rows if r["case"].endswith("²"))
    checks = []
    for r in rows:
        if r["case"].endswith("²") and r["cells"] == big and r["pyamg_s"] is not None:
            checks.append((f"{r['case']}: ≥ 25× pyamg", r["pyamg_s"] / r["cold_s"] >= 25,
                           f"{r['pyamg_s'] / r['cold_s']:.1f}×"))
        checks.append((f"{r['case']}: within 2× of Dijkstra", r["cold_s"] <= 2 * r["dijkstra_s"],
                       f"{r['cold_s'] / r['dijkstra_s']:.2f}×"))
        checks.append((f"{r['case']}: warm ≤ 1/10 cold (corner move)",
                       r["warm_s"] <= 0.1 * r["cold_s"], f"{r['warm_s'] / r['cold_s']:.3f}"))
        checks.append((f"{r['case']}: warm ≤ 1/10 cold (interior move)",
                       r["mid_s"] <= 0.1 * r["cold_s"], f"{r['mid_s'] / r['cold_s']:.3f}"))
        checks.append((f"{r['case']}: warm ≤ 1/10 cold (obstacle move)",
                       r["obstacle_default_s"] <= 0.1 * r["cold_s"],
                       f"{r['obstacle_default_s'] / r['cold_s']:.3f}"))
        if r["case"].endswith("³") and not quick:
            checks.append((f"{r['case']}: ≤ 1 s", r["cold_s"] <= 1.0, f"{r['cold_s']:.3f} s"))
    print("\ntargets:")
    for label, ok, value in checks:
        print(f"  [{'met' if ok else 'MISSED'}] {label}: {value}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small grids (seconds)")
    parser.add_argument("--repeat", type=int, default=3, help="best of N timings (default 3)")
    parser.add_argument("--rtol", type=float, default=1e-8)
    parser.add_argument("--no-direct", action="store_true", help="skip the sparse direct solve")
    parser.add_argument("--no-pyamg", action="store_true", help="skip pyamg")
    parser.add_argument("--threads", type=int, default=None,
                        help="threads of the planners' kernels (default: the cores available)")
    parser.add_argument("--json", help="also write the rows as JSON")
    parser.add_argument("--streamline", action="store_true",
                        help="also time planners.streamline, Python loop vs compiled (own table)")
    parser.add_argument("--cspace", action="store_true",
                        help="also re-plan in the arm's configuration space while a sphere "
                             "drifts, on-line update vs cold solve (own table)")
    args = parser.parse_args(argv)
    if args.threads is not None:
        set_num_threads(args.threads)
    # As the README asks of scripts (and pda-net does): where huge-page faults compact
    # memory synchronously, NumPy's huge-page advice stalls every fresh set-up (all the
    # solvers here, the baselines too, run in this one process)
    hugepage_advice_off = avoid_hugepage_stalls()

    # Compile the numba kernels outside the timings.
    warm_up = np.zeros((40, 40), dtype=bool)
    solve_activity(GridGraph(warm_up.shape), 0, warm_up.size - 1, warm_up)
    solve_activity(GridGraph((12, 12, 12)), 0, 12**3 - 1)
    rows = []
    for name, blocked in make_cases(args.quick):
        rows.append(run_case(name, blocked, repeat=args.repeat, rtol=args.rtol,
                             with_direct=not args.no_direct, with_pyamg=not args.no_pyamg))
        print(f"done: {name}", flush=True)
    print()
    print(f"NumPy huge-page advice turned off: {hugepage_advice_off} "
          "(planners.avoid_hugepage_stalls)")
    print_table(rows)
    print_targets(rows, args.quick)
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(rows, handle, indent=1)
    if args.streamline:
        print_streamline_table(bench_streamline(args.quick, args.repeat))
    if args.cspace:
        print_cspace_table(bench_cspace_drift(args.quick, args.rtol))


# %% streamline: the Python reference loop against the compiled kernel (--streamline) --------
def bench_streamline(quick, repeat):
    """Time ``planners.streamline`` on a serpentine maze, Python loop vs compiled kernel.

    The maze is ``serpentine_maze(n, corridor=8, wall=8)`` (n = 512; ``quick``: 128), plant
    and goal at its two ends, the figure's settings of ``pda-net plan`` (``max_length`` four
    descent lengths). Both times include the shared set-up (descent successors); best of
    ``repeat``.
    """
    from planners import speed_field, streamline
    from planners._paths import _streamline_reference

    size = 128 if quick else 512
    blocked = serpentine_maze(size, corridor=8, wall=8)
    free = np.argwhere(~blocked)
    graph = GridGraph(blocked.shape)
    start, goal = graph.index(free[0]), graph.index(free[-1])
    result = solve_activity(graph, start, goal, blocked)
    path = descent_path(graph, result, start)
    field = speed_field(graph, result)
    options = {"result": result, "max_length": 4.0 * max(path.length, 1.0)}
    q = graph.positions[start]
    streamline(field, q, **options)  # compile outside the timings
    times = {}
    lines = {}
    for name, integrate in (("reference", _streamline_reference), ("compiled", streamline)):
        best = np.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            lines[name] = integrate(field, q, **options)
            best = min(best, time.perf_counter() - t0)
        times[name] = best
    same = np.array_equal(lines["reference"].positions, lines["compiled"].positions)
    return {"case": f"serpentine {size}², corridor 8", "cells": len(path.nodes),
            "points": len(lines["compiled"].positions), "status": lines["compiled"].status,
            "reference_s": times["reference"], "compiled_s": times["compiled"],
            "identical": bool(same)}


def print_streamline_table(row):
    header = (f"{'streamline':<26} {'path cells':>10} {'points':>8} {'python s':>9} "
              f"{'compiled s':>10} {'ratio':>7} {'same points':>11}")
    print("\n" + header)
    print("-" * len(header))
    print(f"{row['case']:<26} {row['cells']:>10} {row['points']:>8} {row['reference_s']:9.3f} "
          f"{row['compiled_s']:10.3f} {row['reference_s'] / row['compiled_s']:6.0f}× "
          f"{'yes' if row['identical'] else 'NO':>11}")
    print(f"status {row['status']}; both include the shared set-up (descent successors)")


# %% the arm's configuration space with a moving obstacle (--cspace) -------------------------
def bench_cspace_drift(quick, rtol, steps=8):
    """Re-plan in the arm's configuration space while a sphere drifts past it.

    A floor and a sphere of radius 0.12 m whose centre moves from x = -0.4 to 0.4 m (y 0.45,
    z 0.3) in ``steps`` steps, mapped to a 64^3 occupancy grid (``quick``: 32^3) of the
    nominal arm's (θ1, θ2, θ3); plant and goal at fixed configurations. Each step: the
    ``OnlinePlanner`` update after ``set_blocked`` (warm start from the last map, set-up
    updated), against a cold ``solve_activity`` of the same map. The occupancy grids are
    computed before the timings.
    """
    from planners import Floor, Sphere, cspace_occupancy

    n = 32 if quick else 64
    maps = [cspace_occupancy([Floor(-0.3), Sphere((x, 0.45, 0.3), 0.12)], shape=n)
            for x in np.linspace(-0.4, 0.4, steps)]
    graph = maps[0].grid_graph()
    source = graph.index(maps[0].cell([0.0, 0.3, 0.0]))
    sink = graph.index(maps[0].cell([2.5, 0.3, -0.5]))
    planner = OnlinePlanner(graph, rtol=rtol)
    planner.set_source(source)
    planner.set_sink(sink)
    rows = []
    for k, cmap in enumerate(maps):
        blocked = cmap.occupied.reshape(-1)
        changed = 0 if k == 0 else int(np.count_nonzero(maps[k - 1].occupied != cmap.occupied))
        setups, rebuilds = planner.setups, planner.rebuilds
        planner.set_blocked(blocked)
        t0 = time.perf_counter()
        update = planner.update()
        update_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        cold = solve_activity(graph, source, sink, blocked, rtol=rtol)
        cold_s = time.perf_counter() - t0
        how = ("new" if planner.setups > setups else
               "updated" if planner.rebuilds > rebuilds else "kept")
        rows.append({"step": k, "changed": changed, "update_s": update_s,
                     "update_it": update.iterations, "setup": how, "cold_s": cold_s,
                     "cold_it": cold.iterations, "status": (update.status, cold.status)})
    return {"case": f"arm c-space {n}³, drifting sphere", "cells": graph.n_nodes,
            "rows": rows}


def print_cspace_table(bench):
    header = (f"{'step':>4} {'changed':>8} {'update ms':>10} {'it':>3} {'set-up':>8} "
              f"{'cold ms':>8} {'it':>3} {'update/cold':>11}")
    print(f"\n{bench['case']} ({bench['cells']} cells)")
    print(header)
    print("-" * len(header))
    for r in bench["rows"]:
        print(f"{r['step']:>4} {r['changed']:>8} {1e3 * r['update_s']:10.1f} {r['update_it']:>3} "
              f"{r['setup']:>8} {1e3 * r['cold_s']:8.1f} {r['cold_it']:>3} "
              f"{r['update_s'] / r['cold_s']:11.2f}")
    moves = bench["rows"][1:]
    ratio = np.median([r["update_s"] / r["cold_s"] for r in moves])
    print(f"median update/cold over the {len(moves)} moves: {ratio:.2f}; statuses "
          f"{sorted({s for r in bench['rows'] for s in r['status']})}; step 0 is the first "
          "solve (a set-up; its cold solve has the set-up's numba kernels loaded)")


if __name__ == "__main__":
    main()
