"""On-line re-planning while a gate moves across a corridor (Section 4, Fig. 9).

A room with two corridors round a central wall; the plant starts on the left, the goal is on
the right. A gate (a moving obstacle) slides across the upper corridor, closes it for a while
and opens again. At every control tick the :class:`planners.OnlinePlanner` receives the new
obstacles and the plant's position (coarse coded: bilinear weights on the surrounding nodes),
runs a fixed small number of warm-started solver cycles, and the plant moves along the speed
field ``v(q)`` read at its position. The paper's point is that the changes of the map are
differential, so relaxation from the last map is fast: the demo prints how many cycles each
tick used against a cold solve of the same state, and writes the animation as a GIF.

Run: ``python demos/replanning_animation.py [--quick] [--out out]``
"""

# %% setup
import argparse
import os
import time

import numpy as np

import planners

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true", help="small room, few ticks")
parser.add_argument("--out", default="out", help="output folder")
parser.add_argument("--cycles", type=int, default=2, help="solver cycles per control tick")
args = parser.parse_args()
os.makedirs(args.out, exist_ok=True)

scale = 1 if args.quick else 2
rows, cols = 20 * scale, 32 * scale
blocked_static = np.zeros((rows, cols), dtype=bool)
wall_top, wall_bottom = 6 * scale, 14 * scale  # central wall rows [wall_top, wall_bottom)
blocked_static[wall_top:wall_bottom, 10 * scale : 22 * scale] = True
gate_cols = slice(15 * scale, 17 * scale)  # the gate slides up from the wall into the corridor
graph = planners.GridGraph((rows, cols))
plant = np.array([10.0 * scale, 2.0 * scale])
goal_cell = np.array([10 * scale, 30 * scale])
goal = graph.index(goal_cell)
speed = 0.5  # cells per tick
n_ticks = 70 if args.quick else 150
close_at, open_at = 4, (40 if args.quick else 90)


def gate_rows(tick):
    """Rows the gate covers at a tick: it rises one row per tick, later sinks back."""
    height = min(max(tick - close_at, 0), wall_top)
    if tick >= open_at:
        height = max(wall_top - (tick - open_at), 0)
    return slice(wall_top - height, wall_top)


# %% the control loop
online = planners.OnlinePlanner(graph, rtol=1e-8)
online.set_sink(goal)
frames, log = [], []
for tick in range(n_ticks):
    blocked = blocked_static.copy()
    blocked[gate_rows(tick), gate_cols] = True
    blocked = blocked.reshape(-1)
    if blocked[graph.index(graph.locate(plant, clip=True))]:
        blocked[gate_rows(tick), gate_cols] = False  # the gate stops short of the plant
    online.set_blocked(blocked)
    source = graph.coarse_code(plant, blocked)  # bilinear weights on the free cells
    online.set_source(source)
    start = time.perf_counter()
    result = online.update(max_cycles=args.cycles)
    seconds = time.perf_counter() - start
    cold = planners.solve_activity(graph, source, goal, blocked, rtol=1e-8)
    field = planners.speed_field(graph, result, profile="arrive", max_speed=speed,
                                 slow_radius=3.0)
    path = planners.descent_path(graph, result, int(np.argmax(source)))
    log.append((tick, result.iterations, result.residual, cold.iterations, seconds, cold.seconds,
                path.status))
    frames.append({
        "activity": result.activity, "blocked": blocked, "reached": result.reached,
        "path": path, "plant": plant.copy(), "goal": graph.positions[goal],
        "text": f"tick {tick}: {result.iterations} warm cycles (cold: {cold.iterations}), "
                f"residual {result.residual:.1e}",
    })
    step = field(plant)
    candidate = plant + step
    if not blocked[graph.index(graph.locate(candidate, clip=True))]:
        plant = candidate
    if np.linalg.norm(plant - graph.positions[goal]) < 0.5:
        break

# %% numbers
log_array = np.array([row[:6] for row in log], dtype=float)
print(f"{len(log)} ticks on a {rows}x{cols} room, {args.cycles} warm cycles per tick")
print(f"  warm residual per tick: median {np.median(log_array[:, 2]):.1e}, "
      f"max {log_array[:, 2].max():.1e}")
warm_ms, cold_ms = 1e3 * np.median(log_array[:, 4]), 1e3 * np.median(log_array[:, 5])
print(f"  cold solve of the same state: median {np.median(log_array[:, 3]):.0f} cycles, "
      f"{cold_ms:.1f} ms; warm update {warm_ms:.1f} ms")
changes = online.setups - 1 + online.refreshes + online.rebuilds
print(f"  obstacle changes: {changes}, of which {online.rebuilds} updated the solver's set-up, "
      f"{online.refreshes} kept it and {online.setups - 1} made a new one")
print(f"  descent from the plant reached the goal on {sum(r[6] == 'reached' for r in log)} "
      f"of {len(log)} ticks; final distance to goal "
      f"{np.linalg.norm(plant - graph.positions[goal]):.2f} cells")
via_lower = any(f["plant"][0] >= wall_bottom for f in frames)
print(f"  the plant went {'round the lower corridor' if via_lower else 'through the upper one'}")

# %% figures
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

gif = planners.animate_replanning(graph, frames[:: 1 if args.quick else 2],
                                  os.path.join(args.out, "replanning.gif"), fps=10)
fig, ax = plt.subplots(figsize=(6, 3))
ax.semilogy(log_array[:, 0], log_array[:, 2], label=f"warm, {args.cycles} cycles/tick")
ax.axhline(1e-8, color="k", linestyle=":", label="cold target rtol")
ax.set_xlabel("tick")
ax.set_ylabel("relative residual")
ax.legend(fontsize=8)
fig.savefig(os.path.join(args.out, "replanning_residual.png"), dpi=110, bbox_inches="tight")
plt.close(fig)
print(f"wrote {gif} and {args.out}/replanning_residual.png")
