"""Planning by activity spreading on a maze and an obstacle field (Section 4).

Unit inflow at the plant, unit outflow at the goal, spreading along the 4-neighbour lateral
connections of a grid, obstacles blocking it: the equilibrium activity map has its maximum
at the plant and its minimum at the goal, and following its descent leads around the
obstacles. The demo solves the map, certifies it (descent complete, no local minimum), reads
off the speed field and two paths (discrete descent and a continuous streamline), compares them
with Dijkstra's shortest path, and contrasts the Neumann obstacles of the paper with the
Dirichlet obstacles of harmonic-function planning (clearance from walls), and the inflow at
the plant with the inflow spread over every free cell (beyond the paper: no plateaus in the
dead ends, a map for every start).

Run: ``python demos/plan_maze.py [--quick] [--out out]``
"""

# %% setup
import argparse
import os

import numpy as np
from scipy import ndimage

import planners

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true", help="small maps (a few seconds)")
parser.add_argument("--out", default="out", help="output folder for the figures")
parser.add_argument("--seed", type=int, default=1)
args = parser.parse_args()
os.makedirs(args.out, exist_ok=True)
rng = np.random.default_rng(args.seed)

maze = planners.dfs_maze(15 if args.quick else 25, seed=rng, corridor=3)
field_size = 48 if args.quick else 128
blocks = planners.random_blocks(field_size, 0.22, block_size=(2, field_size // 10), seed=rng,
                                keep_free=[(2, 2), (field_size - 3, field_size - 3)], margin=2)
maps = {
    "maze": (maze, (4, 4), (maze.shape[0] - 5, maze.shape[1] - 5)),
    "blocks": (blocks, (2, 2), (field_size - 3, field_size - 3)),
}


def clearance(blocked, path):
    """Distance (cells) from each path point to the nearest obstacle cell centre."""
    distance = ndimage.distance_transform_edt(~blocked)
    cells = np.rint(path.positions).astype(int)
    return distance[cells[:, 0], cells[:, 1]]


# %% solve, certify, extract paths
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

results = {}
for name, (blocked, start, goal) in maps.items():
    graph = planners.GridGraph(blocked.shape)
    s, t = graph.index(np.array(start)), graph.index(np.array(goal))
    result = planners.solve_activity(graph, s, t, blocked)
    certificate = planners.certify_map(graph, result, tolerance=1e-7)
    descent = planners.descent_path(graph, result)
    field = planners.speed_field(graph, result, profile="arrive", slow_radius=4.0)
    line = planners.streamline(field, graph.positions[s], result=result)
    best = planners.shortest_path(graph, s, t, blocked)
    results[name] = (graph, result, field, descent, line, best)
    print(f"[{name}] {blocked.shape[0]}x{blocked.shape[1]} grid, {int(blocked.sum())} obstacle "
          f"cells, plant {start}, goal {goal}")
    print(f"  solve: {result.method}, {result.status}, {result.iterations} iterations, "
          f"residual {result.residual:.1e}, {result.seconds * 1e3:.1f} ms")
    print(f"  certificate: {'ok' if certificate.ok else 'FAILED'} ({certificate.message})")
    print(f"  descent {descent.status}, length {descent.length:.1f}; streamline {line.status}, "
          f"length {line.length:.1f}; Dijkstra {best.length:.1f} "
          f"(descent/shortest = {descent.length / best.length:.3f})")

    fig, ax = plt.subplots(figsize=(6.5, 6))
    planners.plot_plan(graph, result, field=field, paths=[descent, line],
                       labels=[f"descent ({descent.length:.0f})",
                               f"streamline ({line.length:.0f})"],
                       title=f"{name}: equilibrium activity and speed field", ax=ax)
    fig.savefig(os.path.join(args.out, f"plan_{name}.png"), dpi=110, bbox_inches="tight")
    plt.close(fig)

# %% the speed profile along the streamline: constant cruise, slowing to rest at the goal
graph, result, field, descent, line, best = results["blocks"]
speed = np.linalg.norm(field(line.positions), axis=1)
arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line.positions, axis=0), axis=1))])
print(f"[profile] speed along the streamline: start {speed[0]:.2f}, median {np.median(speed):.2f},"
      f" last {speed[-1]:.2f} (arrive profile, slow radius 4 cells)")
fig, ax = plt.subplots(figsize=(6, 2.5))
ax.plot(arc, speed)
ax.set_xlabel("arc length (cells)")
ax.set_ylabel("|v(q)|")
ax.set_title("speed profile 'arrive' along the streamline")
fig.savefig(os.path.join(args.out, "plan_speed_profile.png"), dpi=110, bbox_inches="tight")
plt.close(fig)

# %% Neumann (the paper) vs Dirichlet obstacles: hugging walls vs keeping clearance
# A room with a few boxes (the border stays Neumann in both variants: only blocked cells are
# clamped in the Dirichlet one).
room = np.zeros((40, 64), dtype=bool)
room[12:30, 24:36] = True
room[0:6, 44:48] = True
room[34:40, 14:18] = True
room_graph = planners.GridGraph(room.shape)
s, t = room_graph.index(np.array([22, 3])), room_graph.index(np.array([18, 60]))
fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
for ax, boundary in zip(axes, ("neumann", "dirichlet"), strict=True):
    result = planners.solve_activity(room_graph, s, t, room, boundary=boundary)
    certificate = planners.certify_map(room_graph, result, tolerance=1e-7)
    field = planners.speed_field(room_graph, result)
    line = planners.streamline(field, room_graph.positions[s], result=result, max_length=400.0)
    c = clearance(room, line)
    print(f"[room, {boundary}] certificate {'ok' if certificate.ok else 'FAILED'}; streamline "
          f"{line.status}, length {line.length:.1f}, clearance mean {c.mean():.2f}, "
          f"min {c.min():.2f} cells")
    planners.plot_plan(room_graph, result, field=field, paths=[line],
                       labels=[f"streamline, {boundary}"], title=f"{boundary} obstacles", ax=ax)
fig.savefig(os.path.join(args.out, "plan_boundaries.png"), dpi=110, bbox_inches="tight")
plt.close(fig)

# %% inflow at the plant (the paper) vs inflow everywhere (source="free", beyond the paper)
# A maze's dead ends carry no current from a point source at the plant: their cells are a
# plateau of the map, with no direction. Spread over every free cell, the inflow drains each
# dead end towards its exit, and the descent from every free cell reaches the goal.
blocked, start, goal = maps["maze"]
graph = planners.GridGraph(blocked.shape)
s, t = graph.index(np.array(start)), graph.index(np.array(goal))
fig, axes = plt.subplots(1, 2, figsize=(12, 5.6))
for ax, (label, source) in zip(axes, (("inflow at the plant", s), ("inflow everywhere", "free")),
                               strict=True):
    result = planners.solve_activity(graph, source, t, blocked)
    certificate = planners.certify_map(graph, result, tolerance=1e-7)
    every = certificate.every_start_reaches
    descent = planners.descent_path(graph, result, start=s)
    print(f"[maze, {label}] certificate {'ok' if certificate.ok else 'FAILED'}: "
          f"{certificate.n_plateau} plateau cells (no current); the descent from every free "
          f"cell reaches the goal: {every}; from the plant: length {descent.length:.0f}")
    planners.plot_plan(graph, result, field=planners.speed_field(graph, result),
                       paths=[descent], labels=[f"descent ({descent.length:.0f})"],
                       title=f"maze, {label}", ax=ax)
fig.savefig(os.path.join(args.out, "plan_inflow.png"), dpi=110, bbox_inches="tight")
plt.close(fig)

# The Dirichlet variant's known weakness: among many clamped obstacles the map decays so fast
# away from the goal that it is flat to round-off near the plant.
blocked, start, goal = maps["blocks"]
graph = planners.GridGraph(blocked.shape)
s, t = graph.index(np.array(start)), graph.index(np.array(goal))
result = planners.solve_activity(graph, s, t, blocked, boundary="dirichlet")
certificate = planners.certify_map(graph, result, tolerance=1e-7)
print(f"[blocks, dirichlet] certificate {'ok' if certificate.ok else 'FAILED'} "
      f"({certificate.message})")
print(f"figures written to {args.out}/plan_*.png")
