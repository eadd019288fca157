"""Learned versus analytic Φ̂ under SDS: the PDA map of the network replaces the model.

For each plant a network is trained in free space from exploration (random actions around
the hold-still action from random positions of the operating region), then its PDA map -
Φ̂(q, q̇) = Â(q) q̇ + b̂(q) - drives the experiments of Section 3 in place of the analytic
inverse dynamics:

* bioreactor: first-order SDS over the two set-point phases (start (0.1237, 0.8760), targets
  (0.1287, 0.8688) and (0.1737, 0.7978), λ = 0.3, Λ = 1, Euler 0.01 s, hold 0.5 s), and
  feed-forward alone, each with the learned Φ̂, the ideal analytic Φ̂ and the paper's
  imperfect γ̂ = 1.1 γ model;
* arm: SDS with the simplified inverse dynamics Ψ̂0 (project gains λp = 2, kv = 8, λf = 0.5,
  Λ = 20) on the nominal and the perturbed arm, learned (on the nominal arm) against the
  analytic nominal model; and feed-forward alone.

Run ``python demos/pda_learned_vs_analytic.py [--quick] [--out DIR] [--json FILE]``.
"""

# %%
import argparse
import json
import os
import time

import numpy as np

import sim
from pda_net import evaluate_network, run_arm_protocol, run_bioreactor_protocol
from pda_net._evaluation import PROJECT_ARM_GAINS, learning_curves, train_network
from pda_net._exploration import ARM_TARGET, BIOREACTOR_SET_POINTS
from pda_net._plotting_pda import plot_A_hat_vs_true, plot_learning_curves, plot_protocol_runs

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true", help="smaller networks, no curves")
parser.add_argument("--out", default="out/pda_learned_vs_analytic", help="figure folder")
parser.add_argument("--json", default=None, help="write the numbers as JSON")
parser.add_argument("--seed", type=int, default=0)
args = parser.parse_args()
os.makedirs(args.out, exist_ok=True)
SIZES = {"bioreactor": (60, 15000) if args.quick else (100, 30000),
         "arm": (100, 25000) if args.quick else (150, 40000)}
numbers = {"sizes": SIZES, "seed": args.seed, "arm_gains": PROJECT_ARM_GAINS}

# %% Bioreactor: train, evaluate against the analytic model
n_nodes, n_samples = SIZES["bioreactor"]
start = time.perf_counter()
bio_net, _ = train_network("bioreactor", n_nodes, n_samples, seed=args.seed)
bio_eval = evaluate_network(bio_net, "bioreactor")
print(f"bioreactor network: {n_nodes} nodes, {n_samples} samples, trained in "
      f"{time.perf_counter() - start:.1f} s")
print("  evaluation:", json.dumps(bio_eval.to_json()))
numbers["bioreactor_evaluation"] = bio_eval.to_json()
plot_A_hat_vs_true(bio_eval, os.path.join(args.out, "bioreactor_A_hat.png"),
                   title="bioreactor: learned Â vs B(c)⁻¹")

# %% Bioreactor: the protocol with learned and analytic models
models = {
    "learned": bio_net.phi_hat,
    "analytic ideal": sim.BioreactorPhiHat(),
    "analytic γ̂=1.1γ": sim.BioreactorPhiHat(sim.BioreactorParams().replace(gamma=0.528)),
}
bio_runs = {}
for name, model in models.items():
    for feedback in (True, False):
        label = f"{'SDS' if feedback else 'feed-forward'} / {name}"
        bio_runs[label] = run_bioreactor_protocol(model, feedback=feedback)
print("\nbioreactor, final error % [e1, e2] at the end of phase 1 | phase 2:")
for label, run in bio_runs.items():
    p1, p2 = run.final_error_percent + [[np.nan, np.nan]] * (2 - len(run.final_error_percent))
    print(f"  {label:32s} {p1[0]:+9.4f} {p1[1]:+9.4f} | {p2[0]:+9.4f} {p2[1]:+9.4f}  "
          f"{run.status}")
numbers["bioreactor_runs"] = {k: r.summary() for k, r in bio_runs.items()}
plot_protocol_runs({k: v for k, v in bio_runs.items() if "γ̂" not in k},
                   os.path.join(args.out, "bioreactor_runs.png"),
                   set_points=BIOREACTOR_SET_POINTS[1:],
                   title="bioreactor: SDS and feed-forward with learned / analytic Φ̂")

# %% Arm: train on the nominal arm, evaluate
n_nodes, n_samples = SIZES["arm"]
start = time.perf_counter()
arm_net, _ = train_network("arm", n_nodes, n_samples, seed=args.seed)
arm_eval = evaluate_network(arm_net, "arm")
print(f"\narm network: {n_nodes} nodes, {n_samples} samples, trained in "
      f"{time.perf_counter() - start:.1f} s")
print("  evaluation:", json.dumps(arm_eval.to_json()))
numbers["arm_evaluation"] = arm_eval.to_json()
plot_A_hat_vs_true(arm_eval, os.path.join(args.out, "arm_A_hat.png"),
                   title="arm: learned M̂ vs M(θ)")

# %% Arm: SDS and feed-forward with learned and analytic Ψ̂0
arm_models = {"learned": arm_net.phi_hat, "analytic": sim.ArmPhiHat(sim.ArmParams.nominal())}
arm_runs = {}
for name, model in arm_models.items():
    for arm in ("nominal", "perturbed"):
        for feedback in (True, False):
            label = f"{'SDS' if feedback else 'feed-forward'} / {name} / {arm}"
            arm_runs[label] = run_arm_protocol(model, arm=arm, feedback=feedback)
print("\narm (T = 0.01 s), time to reach and final max|θ − θd| (rad) after 20 s:")
for label, run in arm_runs.items():
    reach = "never" if run.time_to_reach is None else f"{run.time_to_reach:5.2f} s"
    print(f"  {label:38s} reach {reach:>8s}  final error {run.final_error:.2e}")
numbers["arm_runs"] = {k: r.summary() for k, r in arm_runs.items()}
plot_protocol_runs({k: v for k, v in arm_runs.items() if "perturbed" in k},
                   os.path.join(args.out, "arm_runs_perturbed.png"), arm_target=ARM_TARGET,
                   title="perturbed arm: SDS and feed-forward with learned / analytic Ψ̂0")

# %% Learning curves (full mode only: they retrain networks)
if not args.quick:
    for plant in ("bioreactor", "arm"):
        n_nodes, n_samples = SIZES[plant]
        development = 60 * n_nodes
        curves = learning_curves(
            plant, n_nodes=n_nodes, n_samples=n_samples, seed=args.seed,
            sample_counts=[development + int(f * (n_samples - development))
                           for f in (0.125, 0.25, 0.5, 1.0)],
            node_counts=[n_nodes // 4, n_nodes // 2, n_nodes])
        numbers[f"{plant}_learning_curves"] = curves
        plot_learning_curves(curves, os.path.join(args.out, f"{plant}_learning_curves.png"),
                             title=f"{plant}: held-out error of the learned Φ̂")
        print(f"\n{plant} learning curves (median relative error):")
        print("  samples", curves["samples"]["n"], "->",
              [None if v is None else round(v, 5) for v in curves["samples"]["median"]])
        print("  nodes  ", curves["nodes"]["n"], "->",
              [None if v is None else round(v, 5) for v in curves["nodes"]["median"]])

# %%
if args.json:
    with open(args.json, "w", encoding="utf-8") as handle:
        json.dump(numbers, handle, indent=2)
print(f"\nfigures in {args.out}")
