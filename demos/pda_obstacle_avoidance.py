"""Obstacle avoidance with the self-organising network of Section 4 (Fig. 9).

A geometry-discretising layer learns the unit square from uniform sensory samples by
winner-takes-all competition while its lateral connections are learned by competitive Hebbian
learning (winner and runner-up, with ageing). Plant, goal and obstacles then occupy nodes; the
activity spread on the learned graph (unit inflow at the plant, unit outflow at the goal,
obstacles blocking their nodes) is read by the interneurons, whose speed field is followed
from the plant to the goal. Then the obstacles move and the plan is re-formed with no
retraining.

Prints: nodes, edges, quantisation error, Delaunay agreement, whether the path reached the
goal, its length and its minimum clearance from the obstacles.

Run: ``python demos/pda_obstacle_avoidance.py [--quick] [--out out] [--seed N]``
"""

# %% setup
import argparse
import os

import numpy as np

from pda_net._delaunay import delaunay_agreement
from pda_net._geometry import GeometryLayer
from pda_net._lateral import LateralConnections
from pda_net._occupancy import Ball, Box
from pda_net._planning import NetworkPlanner
from pda_net._plotting_geometry import _pyplot, plot_geometry, plot_planning

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true", help="fewer nodes and samples (seconds)")
parser.add_argument("--out", default="out", help="output folder for the figures")
parser.add_argument("--seed", type=int, default=0)
args = parser.parse_args()
os.makedirs(args.out, exist_ok=True)
rng = np.random.default_rng(args.seed)
n_nodes = 300 if args.quick else 1500
# what the sensors report: a position in the unit square (dimensionless), which is all the
# network ever sees of the space it plans in
axis_labels = ("x1 (position, unit square)", "x2 (position, unit square)")

# %% learn the geometry and the lateral connections from sensory samples
samples = rng.random((200 * n_nodes, 2))
layer = GeometryLayer(n_nodes, random_state=args.seed)
lateral = LateralConnections(max_age=50)
layer.fit(samples, lateral=lateral, progress=True)
held_out = rng.random((200 * n_nodes, 2))
agreement = delaunay_agreement(layer.nodes_, lateral.edges_, held_out)
print(f"nodes {n_nodes}, edges {len(lateral.edges_)}, "
      f"quantisation error {layer.quantization_error(held_out):.4f}, "
      f"coverage {layer.coverage(held_out):.3f}")
print(f"Delaunay agreement (Jaccard) {agreement.agreement:.3f}: precision "
      f"{agreement.precision:.3f}, recall {agreement.recall:.3f} "
      f"({agreement.n_shared} of {agreement.n_learned} learned, {agreement.n_reference} induced)")
plt = _pyplot()
ax = plot_geometry(layer, lateral, data=samples, axis_labels=axis_labels)
ax.figure.savefig(os.path.join(args.out, "pda_geometry.png"), dpi=120)
plt.close(ax.figure)

# %% plan around obstacles and follow the interneurons' speed field
layouts = {
    "walls": [Box([0.3, 0.0], [0.33, 0.7]), Box([0.62, 0.3], [0.65, 1.0]),
              Ball([0.82, 0.25], 0.08)],
    # the same walls moved: re-planned on the same network, no retraining
    "walls_moved": [Box([0.25, 0.3], [0.28, 1.0]), Box([0.55, 0.0], [0.58, 0.7]),
                    Ball([0.45, 0.85], 0.08)],
}
planner = NetworkPlanner(layer, lateral, plant_k=3, goal_k=1)
planner.set_plant([0.08, 0.1]).set_goal([0.92, 0.9])
for name, obstacles in layouts.items():
    planner.set_obstacles(obstacles)
    result = planner.replan()
    follow = planner.follow()
    clearance = min(float(s.distance(follow.path).min()) for s in obstacles)
    print(f"[{name}] blocked nodes {int(planner.blocked.sum())}, solve {result.method} "
          f"{result.seconds * 1e3:.1f} ms (residual {result.residual:.1e}); path {follow.status}"
          f", length {follow.length:.3f}, {follow.n_steps} steps, {follow.n_fallback_moves} "
          f"certified discrete moves, min clearance {clearance:.4f} "
          f"(guaranteed >= {planner.clearance - follow.step / 2:.4f})")
    fig = plot_planning(planner, follow, data=samples, axis_labels=axis_labels)
    fig.savefig(os.path.join(args.out, f"pda_planning_{name}.png"), dpi=110)
    plt.close(fig)

# %% a wall with no gap: the network reports that the goal cannot be reached
planner.set_obstacles([Box([0.5, -0.1], [0.502, 1.1])])
print(f"[closed wall] reachable {planner.replan().reachable}, path {planner.follow().status}")
print(f"figures written to {args.out}/")
