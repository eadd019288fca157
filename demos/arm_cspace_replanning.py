"""The arm reaches around moving obstacles: activity spreading in its configuration space,
tracked by SDS with the simplified inverse dynamics.

Section 4 plans for the arm in configuration space, not in its tangent bundle: the plant
and goal occupy cells of a grid over the joint angles (θ1, θ2, θ3), workspace obstacles
block the configurations in which a link would touch them, and the activity spread between
plant and goal gives the speed field s(θ) that the SDS controller of Section 3.2 tracks
(``a = kv (s(θ) − θ̇)``, ``u = λf M̂ (a − θ̈) + w``, project gains). Here a floor and a wall
stand between the start and the goal, and a ball moves into the way while the arm moves.

Four runs from the same start, all with the outflow at the goal; in the first three the
inflow is coarse coded on the cells around one point (``GridGraph.coarse_code``):

* **planned once**: the map of t = 0, inflow at the start. It leads behind the base, where
  the ball comes down: the arm hits it.
* **re-planned**: every ``--replan`` seconds the configuration-space occupancy is computed
  again with the ball where it is then and ``planners.OnlinePlanner`` updates the map (warm
  start, the multigrid set-up updated); the inflow stays at the start. A harmonic map has no
  local minimum, so its flux leads to the goal from wherever the arm is: the arm goes round
  the ball and reaches the goal.
* **re-planned, inflow at the arm**: the map re-formed as the plant moves, the paper's
  on-line reading, with the inflow at the arm's own cells. In this 3-D configuration space
  the interneurons at the plant then sense mostly the plant's own source and its image in
  the nearest wall (a joint limit, an obstacle), not the way to the goal: one cell below
  the θ2 limit the field points 139° away from the fixed-inflow field (98° five cells
  below), and the arm wanders between the limit and the floor without reaching the goal.
  (In 2-D, in the corridors of ``replanning_animation.py``, the walls on both sides cancel.)
* **re-planned, inflow everywhere** (beyond the paper): the inflow spread over every free
  cell (``source="free"``), re-planned as the ball moves. The map no longer depends on
  where the arm is, so the arm's own motion needs no re-plan and there is no image of a
  plant source; every free cell has a strictly lower neighbour (see ``planners._solve``).
  It reaches the goal sooner than the re-planned run (6.9 s at 32^3, 6.3 s at 48^3, against
  7.6 and 8.0 s), passing under the ball with the upper arm low instead of lifting it over
  the ball. Its map of t = 0 already leads that way (the ball is still high up then), so
  here it would also pass planned once (+11.1 and +18.0 cm, measured with a variant of this
  script): this run shows the map without the plant's own image, not re-planning at work.

The controller asks the field once per control tick; every k-th tick the re-planning field
first updates the map. The field has the ``"arrive"`` profile: within 0.4 rad of the goal it
slows down and blends into the paper's linear field λp (θd − θ) (``capture_radius``): inside
the goal's cells the map's flux runs through the coarse-coded sink, not into its centre.
The occupancy is checked at cell centres only, so the obstacles are inflated by a margin of
12 cm for planning; the clearance is measured against the links' own 4 cm radius. Within a
cell a link point moves by up to 17.5 cm at 32^3 and 11.7 cm at 48^3
(``planners._cspace.nominal_arm_cell_margin``): with that margin added to the links' radius
(``cover_cells=True``) the start and the goal would lie inside the inflated obstacles at
32^3, the quick mode, so the margin here is a planning choice, not a guarantee.

Prints per run: whether and when the arm reached the goal (the paper's Σ|θ − θd| + Σ|θ̇| <
0.05 with θ1 and θ3 taken modulo 2π), the smallest clearance between the links and the
obstacles over the run (the ball where it was at that time), and the plans (count, median
time of the occupancy map and of the update). Figures: joint angles and clearance over time,
and the re-planned run in the workspace.

Run: ``python demos/arm_cspace_replanning.py [--quick] [--out out] [--replan SECONDS]
[--json FILE]``
"""

# %% setup
import argparse
import json
import os
import time

import numpy as np

import planners
import sim
from pda_jit import CompileTimer
from planners import Box, Floor, Sphere, cspace_occupancy
from planners._cspace import arm_link_points
from sim.experiments import GAINS

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true", help="a 32^3 grid (seconds)")
parser.add_argument("--out", default="out", help="output folder for the figures")
parser.add_argument("--replan", type=float, default=0.2, help="seconds between re-plans")
parser.add_argument("--json", help="also write the numbers as JSON")
args = parser.parse_args()
if not args.replan > 0:
    parser.error(f"--replan must be positive seconds, got {args.replan}")
os.makedirs(args.out, exist_ok=True)
planners.avoid_hugepage_stalls()

cells = 32 if args.quick else 48
params = sim.ArmParams.nominal()
T = 0.01  # control period = integration step (s)
horizon = 12.0
theta_start = np.array([-1.2, 0.3, -0.4])
theta_goal = np.array([1.2, 0.3, -0.4])
link_radius = 0.04  # the links' thickness (m)
# obstacles are inflated by this for planning (m): the occupancy is checked at cell centres
# (see the docstring for what whole cells would need)
margin = 0.12
speed = 0.8  # rad/s along the map's field
gains = {k: v for k, v in GAINS["project"]["sds"].items() if k != "position_gain"}
# rad: within it the field slows down and blends into the linear field λp (θd − θ) with
# the project's λp (where it is as fast as the map's field)
slow = speed / GAINS["project"]["sds"]["position_gain"]

floor = Floor(-0.6)
wall = Box((0.45, -0.35, -1.0), (0.7, 0.35, 0.45))


def ball_at(t):
    """The moving obstacle: a ball of radius 0.2 m that comes down behind the base and stops
    at 0.7 m high after 1 s, in the way the arm would go."""
    return Sphere((-0.75, 0.0, max(0.7, 2.2 - 1.5 * t)), 0.2)


def obstacles_at(t):
    return [floor, wall, ball_at(t)]


def occupancy(t):
    return cspace_occupancy(obstacles_at(t), shape=cells, link_radius=margin,
                            conservative=True)


first_map = occupancy(0.0)
graph = first_map.grid_graph()
goal_weights = graph.coarse_code(theta_goal, first_map.occupied)


# %% the field the controller tracks
class PlannedField:
    """s(θ) from the activity map, re-planned every ``every`` calls (control ticks)."""

    def __init__(self, every, inflow):
        self.every = every  # None: plan once, at the first tick
        # "arm": the plant's cells at each re-plan; "start": fixed; "everywhere": all free
        self.inflow = inflow
        self.planner = planners.OnlinePlanner(graph)
        self.planner.set_sink(goal_weights)
        self.tick = 0
        self.field = None
        self.log = []  # (t, map seconds, update seconds, iterations, set-up updated)
        self.compile_seconds = 0.0  # numba compiling inside the updates (first run only)
        self.skipped = 0  # re-plans left out: the arm overlapped an inflated obstacle

    def __call__(self, theta):
        if self.field is None or (self.every and self.tick % self.every == 0):
            self.replan(theta, self.tick * T)
            if self.field is None:
                raise RuntimeError("no plan at t = 0: the start lies inside an (inflated) "
                                   "obstacle or the goal cannot be reached from it")
        self.tick += 1
        return self.field(theta)

    def replan(self, theta, t):
        start = time.perf_counter()
        cmap = first_map if t == 0.0 else occupancy(t)
        map_seconds = time.perf_counter() - start
        try:
            if self.inflow == "everywhere":
                source = "free"  # every free cell of the map of this re-plan
            else:
                source = graph.coarse_code(theta if self.inflow == "arm" else theta_start,
                                           cmap.occupied)
        except ValueError:  # every cell around the arm is blocked: keep the last field
            self.skipped += 1
            return
        rebuilds = self.planner.rebuilds
        self.planner.set_blocked(cmap.occupied)
        self.planner.set_source(source)
        start = time.perf_counter()
        with CompileTimer() as compiling:  # a first run compiles kernels: kept apart
            result = self.planner.update()
        self.compile_seconds += compiling.seconds
        update_seconds = time.perf_counter() - start - compiling.seconds
        if not result.reachable:
            self.skipped += 1
            return
        self.field = planners.speed_field(graph, result, profile="arrive", max_speed=speed,
                                          slow_radius=slow, capture_radius=slow)
        self.log.append((t, map_seconds, update_seconds, result.iterations,
                         self.planner.rebuilds > rebuilds))


def wrapped_error(theta):
    """Σ|θ − θd| with the periodic joints θ1, θ3 taken modulo 2π."""
    delta = theta - theta_goal
    delta[..., [0, 2]] = np.angle(np.exp(1j * delta[..., [0, 2]]))
    return np.abs(delta).sum(axis=-1)


def clearance(t, theta):
    """Smallest distance between the link axes and the obstacles at times t (m), minus
    the links' radius (< 0: a collision)."""
    points = arm_link_points(theta, lambda q: sim.arm_forward_kinematics(q, params), 32)
    out = np.empty(len(t))
    for k, (time_k, p) in enumerate(zip(t, points, strict=True)):
        out[k] = min(o.distance(p).min() for o in obstacles_at(time_k)) - link_radius
    return out


def run(every, inflow):
    field = PlannedField(every, inflow)
    hold = sim.arm_gravity(theta_start, params)  # the arm starts at rest, held
    controller = sim.ArmSDS(sim.ArmPhiHat(params), theta_goal, speed_field=field,
                            initial_integrator=hold, **gains)
    begin = time.perf_counter()
    result = sim.simulate(sim.Arm(params), controller, np.r_[theta_start, 0.0, 0.0, 0.0],
                          horizon, step=T, control_period=T, sensor="finite_difference",
                          initial_control=hold)
    seconds = time.perf_counter() - begin
    theta, omega = result.state[:, :3], result.state[:, 3:]
    reach = wrapped_error(theta) + np.abs(omega).sum(axis=1) < 0.05
    return {"result": result, "field": field, "seconds": seconds,
            "t_reach": float(result.t[np.argmax(reach)]) if reach.any() else None,
            "clearance": clearance(result.t, theta)}


# %% the four runs
every = max(1, round(args.replan / T))
runs = {"planned once": run(None, "start"), "re-planned": run(every, "start"),
        "re-planned, inflow at the arm": run(every, "arm"),
        "re-planned, inflow everywhere": run(every, "everywhere")}

# %% numbers
print(f"configuration space {cells}^3 ({first_map.free_fraction:.0%} free at t = 0), "
      f"horizon {horizon:.0f} s, control period {T} s")
for name, r in runs.items():
    log = np.array([row[:4] for row in r["field"].log])
    reached = f"at {r['t_reach']:.2f} s" if r["t_reach"] is not None else "no"
    worst = int(np.argmin(r["clearance"]))
    print(f"{name:>29}: status {r['result'].status}, reached the goal {reached}; "
          f"smallest clearance {r['clearance'][worst] * 100:+.1f} cm at "
          f"t = {r['result'].t[worst]:.2f} s; final error "
          f"{wrapped_error(r['result'].state[-1, :3]):.3f} rad")
    updated = sum(row[4] for row in r["field"].log)
    print(f"{'':>29}  {len(log)} plans ({updated} with the set-up updated, "
          f"{r['field'].skipped} skipped), median map {np.median(log[:, 1]) * 1e3:.0f} ms + "
          f"update {np.median(log[:, 2]) * 1e3:.0f} ms ({np.median(log[:, 3]):.0f} "
          f"iterations); the run took {r['seconds']:.1f} s")
    if r["field"].compile_seconds >= 0.05:
        print(f"{'':>29}  (the updates' times leave out {r['field'].compile_seconds:.1f} s of "
              "compiling numba kernels: a first run's cost, cached for the next)")

if args.json:
    numbers = {name: {"status": r["result"].status, "time_to_reach": r["t_reach"],
                      "min_clearance": float(r["clearance"].min()),
                      "final_error": float(wrapped_error(r["result"].state[-1, :3])),
                      "plans": len(r["field"].log), "skipped": r["field"].skipped,
                      "median_map_seconds": float(np.median([p[1] for p in r["field"].log])),
                      "median_update_seconds": float(np.median([p[2] for p in r["field"].log]))}
               for name, r in runs.items()}
    with open(args.json, "w") as handle:
        json.dump({"cells": cells, "runs": numbers}, handle, indent=1)

# %% figures
plt = planners._plotting._pyplot()
fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
for (name, r), style in zip(runs.items(), ("--", "-", ":", "-."), strict=True):
    t = r["result"].t
    for j in range(3):
        angle = np.unwrap(r["result"].state[:, j]) if j != 1 else r["result"].state[:, j]
        axes[0].plot(t, angle, style, color=f"C{j}", label=f"θ{j + 1} ({name})")
    axes[1].plot(t, r["clearance"] * 100, style, color="k", label=name)
for j in range(3):
    axes[0].axhline(theta_goal[j], color=f"C{j}", lw=0.5)
axes[0].set(xlabel="t (s)", ylabel="joint angle (rad, unwrapped)", title="joint angles")
axes[0].legend(fontsize=6, ncol=2)
axes[1].axhline(0.0, color="r", lw=0.8)
axes[1].set(xlabel="t (s)", ylabel="clearance (cm)",
            title="links to obstacles (< 0: collision)")
axes[1].legend(fontsize=8)
fig.tight_layout()
fig.savefig(os.path.join(args.out, "arm_cspace_angles.png"), dpi=120)

fig, axes = plt.subplots(1, 2, figsize=(11, 4.6))
r = runs["re-planned"]
times = np.arange(0.0, r["result"].t[-1] + 1e-9, 0.5)
index = np.searchsorted(r["result"].t, times)
elbow, hand = sim.arm_forward_kinematics(r["result"].state[index, :3], params)
shade = plt.cm.viridis(np.linspace(0, 1, len(times)))
once = runs["planned once"]
worst = int(np.argmin(once["clearance"]))
t_hit = float(once["result"].t[worst])
hit_elbow, hit_hand = sim.arm_forward_kinematics(once["result"].state[worst, :3], params)
for ax, (i, j), title in zip(axes, ((0, 1), (0, 2)), ("top view (x, y)", "side view (x, z)"),
                             strict=True):
    for k, colour in enumerate(shade):
        ax.plot([0, elbow[k, i], hand[k, i]], [0, elbow[k, j], hand[k, j]], "-o", ms=2,
                color=colour, lw=1.2)
        ball = ball_at(times[k])
        ax.add_patch(plt.Circle((ball.center[i], ball.center[j]), ball.radius, color=colour,
                                alpha=0.15))
    ax.add_patch(plt.Rectangle((wall.lower[i], wall.lower[j]), wall.upper[i] - wall.lower[i],
                               wall.upper[j] - wall.lower[j], color="0.5", alpha=0.6))
    if j == 2:
        ax.axhline(floor.height, color="0.3", lw=2)
    ax.plot([0, hit_elbow[i], hit_hand[i]], [0, hit_elbow[j], hit_hand[j]], "r--", lw=1.5,
            label=f"planned once, at t = {t_hit:.2f} s")
    ax.set(aspect="equal", xlim=(-1.6, 1.6), ylim=(-1.6, 1.6) if j == 1 else (-0.8, 1.6),
           xlabel="x (m)", ylabel="yz"[j - 1] + " (m)", title=title)
    ax.legend(fontsize=8, loc="lower left")
fig.suptitle("re-planned run: the arm and the ball every 0.5 s (dark to light), the wall grey")
fig.tight_layout()
fig.savefig(os.path.join(args.out, "arm_cspace_workspace.png"), dpi=120)
print(f"wrote {args.out}/arm_cspace_angles.png and {args.out}/arm_cspace_workspace.png")
