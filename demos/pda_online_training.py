"""On-line training of the PDA map while SDS controls the plant (Corollary 2.5).

Corollary 2.5: in the any-order SDS scheme Φ̂ may change in time - learned on-line by any
rule - without losing stability, as long as ``AᵀÂ(t)`` and ``Â(t)ᵀÂ(t)`` stay uniformly
positive definite over the domain. Here the PDA map keeps learning from the closed loop
itself: at every control tick the loop hands it ``(q, q̇_meas, u_held)`` and the map takes
one step of its local delta rule (:class:`pda_net.OnlinePDAMap`). The margins are recorded
over a sample of the domain around the task (a tube around the path).

* **Arm** (Theorem 2.4's scheme): the map was learned on the *nominal* arm and now drives
  the *perturbed* arm (masses doubled) back and forth between the start and θd. Three cases:
  frozen map; on-line learning; on-line learning with a small random dither added to the
  torque (excitation, so that the measured θ̈ covers every direction and not only the
  direction of the motion).
* **Bioreactor**: the map was learned on a reactor with γ = 1.1 × 0.48 and now controls the
  true reactor through the two set-point phases, frozen and learning, under the first-order
  scheme (Theorem 2.3: not covered by the corollary - there b̂ enters the error equation,
  Eq. 6, and on-line learning of b̂ integrates the same error as the SDS integrator w) and
  under the any-order scheme (Theorem 2.4: b̂ cancels, the corollary applies).

Printed: per movement / phase the final error, the median relative error of Φ̂ against the
true plant on the tube, and the smallest margins so far. ``--quick`` runs fewer movements.
"""

# %%
import argparse
import json
import os

import numpy as np

import sim
from pda_net import ARM_START, ARM_TARGET, BIOREACTOR_SET_POINTS, OnlinePDAMap
from pda_net._evaluation import PROJECT_ARM_GAINS, train_network
from pda_net._plotting_pda import plot_online_training

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true", help="fewer movements, smaller networks")
parser.add_argument("--out", default="out/pda_online_training", help="figure folder")
parser.add_argument("--json", default=None, help="write the numbers as JSON")
parser.add_argument("--seed", type=int, default=0)
args = parser.parse_args()
os.makedirs(args.out, exist_ok=True)
rng = np.random.default_rng(args.seed)
numbers = {}


def tube(points, n, radius, velocity_scale, rng):
    """Random states near the polyline through ``points`` and random velocities."""
    points = np.asarray(points)
    segment = rng.integers(0, len(points) - 1, n)
    lam = rng.random((n, 1))
    states = points[segment] + lam * (points[segment + 1] - points[segment])
    states = states + rng.normal(scale=radius, size=states.shape)
    return states, rng.normal(scale=velocity_scale, size=states.shape)


class DitheredArmSDS(sim.ArmSDS):
    """ArmSDS plus a uniform random torque dither (excitation for on-line learning)."""

    def __init__(self, *args, dither, rng, **kwargs):
        super().__init__(*args, **kwargs)
        self.dither = np.asarray(dither, dtype=float)
        self.rng = rng

    def _step_impl(self, x, q, qdot_measured):
        control, error = super()._step_impl(x, q, qdot_measured)
        return control + self.dither * (2.0 * self.rng.random(3) - 1.0), error


def history_of(online, period, run_t, run_error, label):
    h = online.history_
    return {"t": (np.asarray(h["domain_tick"]) * period).tolist(),
            "phi_relative_error_median": h["domain_error_median"],
            "lambda_min_cross": h["domain_cross_min"], "lambda_min_gram": h["domain_gram_min"],
            "run_t": run_t, "run_error": run_error, "run_error_label": label}


# %% Arm: a map of the nominal arm drives the perturbed arm, learning on-line
n_nodes, n_samples = (100, 25000) if args.quick else (150, 40000)
arm_net, _ = train_network("arm", n_nodes, n_samples, seed=args.seed)
perturbed = sim.ArmParams.perturbed()
states, accelerations = tube([ARM_START, ARM_TARGET], 300, 0.03, 3.0, rng)
moves = [ARM_TARGET, ARM_START] * (2 if args.quick else 4)
cases = {"frozen": (None, None), "on-line": (0.2, None),
         "on-line + dither": (0.2, np.array([40.0, 40.0, 20.0]))}
arm_history, arm_numbers = {}, {}
print(f"arm: map of the nominal arm ({n_nodes} nodes), perturbed arm, {len(moves)} moves")
for name, (rate, dither) in cases.items():
    online = OnlinePDAMap(
        arm_net.phi_hat, learning_rate=rate if rate is not None else 1.0,
        true_A=lambda q: sim.arm_inertia(q, perturbed),
        phi_true=lambda q, a: sim.arm_simplified_inverse_dynamics(q, a, perturbed),
        domain_states=states, domain_velocities=accelerations, record_every=20)
    model = online if rate is not None else arm_net.phi_hat
    x = np.concatenate([ARM_START, np.zeros(3)])
    t_all, e_all, rows, offset = [], [], [], 0.0
    dither_rng = np.random.default_rng(args.seed + 1)
    for k, target in enumerate(moves):
        if dither is None:
            controller = sim.ArmSDS(model, target, **PROJECT_ARM_GAINS)
        else:
            controller = DitheredArmSDS(model, target, dither=dither, rng=dither_rng,
                                        **PROJECT_ARM_GAINS)
        run = sim.simulate(sim.Arm(perturbed), controller, x, 5.0, step=0.01,
                           control_period=0.01, sensor="finite_difference")
        x = run.state[-1]
        err = np.abs(run.state[:, :3] - target).max(axis=1)
        t_all.extend((run.t + offset).tolist())
        e_all.extend(err.tolist())
        offset += run.t_final
        h = online.history_
        row = {"move": k, "status": run.status, "final_error": float(err[-1])}
        if rate is not None:
            row.update(phi_error_median=h["domain_error_median"][-1],
                       min_cross=min(h["domain_cross_min"]), min_gram=min(h["domain_gram_min"]))
        rows.append(row)
    arm_numbers[name] = rows
    if rate is not None:
        arm_history[name] = history_of(online, 0.01, t_all, e_all, "max |θ − θd| (rad)")
    print(f"  {name}:")
    for row in rows:
        extra = ("" if "phi_error_median" not in row else
                 f"  Φ̂ error {100 * row['phi_error_median']:5.1f} %  min λ(AᵀÂ) "
                 f"{row['min_cross']:+7.3f}  min λ(ÂᵀÂ) {row['min_gram']:+7.3f}")
        print(f"    move {row['move']}: {row['status']:9s} final error "
              f"{row['final_error']:.1e} rad{extra}")
numbers["arm"] = arm_numbers
plot_online_training(arm_history, os.path.join(args.out, "arm_online.png"),
                     title="perturbed arm, PDA map learning on-line under SDS")

# %% Bioreactor: a map of a reactor with γ = 1.1 γ controls the true reactor
n_nodes, n_samples = (60, 15000) if args.quick else (100, 30000)
wrong = sim.BioreactorParams().replace(gamma=1.1 * 0.48)
bio_net, _ = train_network("bioreactor", n_nodes, n_samples, seed=args.seed, params=wrong)
true = sim.BioreactorParams()
states, velocities = tube(BIOREACTOR_SET_POINTS, 300, 0.003, 0.02, rng)
bio_history, bio_numbers = {}, {}
print(f"\nbioreactor: map of the γ = 0.528 reactor ({n_nodes} nodes), true reactor")
bio_cases = {"first-order, frozen": (sim.FirstOrderSDS, None),
             "first-order, on-line": (sim.FirstOrderSDS, 0.5),
             "any-order, frozen": (sim.AnyOrderSDS, None),
             "any-order, on-line": (sim.AnyOrderSDS, 0.5)}
for name, (scheme, rate) in bio_cases.items():
    online = OnlinePDAMap(
        bio_net.phi_hat, learning_rate=rate if rate is not None else 1.0,
        true_A=lambda c: np.linalg.inv(sim.bioreactor_input_matrix(c, true)),
        phi_true=lambda c, cd: sim.bioreactor_inverse_dynamics(c, cd, true),
        domain_states=states, domain_velocities=velocities, record_every=5)
    model = online if rate is not None else bio_net.phi_hat
    c, integrator, offset = BIOREACTOR_SET_POINTS[0], None, 0.0
    t_all, e_all, rows = [], [], []
    for k, target in enumerate(BIOREACTOR_SET_POINTS[1:]):
        controller = scheme(model, sim.LinearSpeedField(target, 0.3), 1.0,
                            initial_integrator=integrator)
        run = sim.simulate(sim.Bioreactor(true), controller, c, 50.0, step=0.01,
                           control_period=0.5, sensor="finite_difference")
        c = run.state[-1]
        integrator = controller.w.copy()
        err = 100 * np.abs((run.state - target) / target).max(axis=1)
        t_all.extend((run.t + offset).tolist())
        e_all.extend(err.tolist())
        offset += run.t_final
        h = online.history_
        row = {"phase": k + 1, "status": run.status, "final_error_percent": float(err[-1]),
               "phi_error_median": h["domain_error_median"][-1]}
        if rate is not None:
            row.update(min_cross=min(h["domain_cross_min"]), min_gram=min(h["domain_gram_min"]))
        rows.append(row)
    bio_numbers[name] = rows
    if rate is not None:
        bio_history[name] = history_of(online, 0.5, t_all, e_all, "max |e_i| (%)")
    print(f"  {name}:")
    for row in rows:
        extra = ("" if "min_cross" not in row else
                 f"  min λ(AᵀÂ) {row['min_cross']:+7.3f}  min λ(ÂᵀÂ) {row['min_gram']:+7.3f}")
        print(f"    phase {row['phase']}: {row['status']:9s} final error "
              f"{row['final_error_percent']:.4f} %  Φ̂ error "
              f"{100 * row['phi_error_median']:5.2f} %{extra}")
numbers["bioreactor"] = bio_numbers
plot_online_training(bio_history, os.path.join(args.out, "bioreactor_online.png"),
                     title="bioreactor, PDA map learning on-line under SDS")

# %%
if args.json:
    with open(args.json, "w", encoding="utf-8") as handle:
        json.dump(numbers, handle, indent=2)
print(f"\nfigures in {args.out}")
