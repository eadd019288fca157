"""Reproduce Section 3 of Szepesvári & Lőrincz: the bioreactor and the 3-joint arm under SDS.

Runs the experiments of :mod:`sim.experiments` — the same functions as
``pda-net reproduce all`` — prints the numbers behind every figure and writes the figures
(Figs. 4-8 and the O(1/Λ) sweep) into ``out/`` (or ``--out DIR``). ``--quick`` is the short
CI version.

    python demos/reproduce_section3.py [--quick] [--out DIR]
"""

# %%
import argparse
import json
from pathlib import Path

import numpy as np

from sim.experiments import (
    GAINS,
    run_arm_experiment,
    run_bioreactor_experiment,
    run_lambda_sweep,
    save_figures,
)

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true", help="short CI version")
parser.add_argument("--out", default="out", help="output folder of the figures")
args = parser.parse_args()
out = Path(args.out)

# %% [markdown]
# ## Section 3.1: the bioreactor
# Open loop at the two constant controls of Fig. 4, the Hopf point, and the three cases of
# Fig. 5/6 (ideal Φ̂; γ̂ = 1.1γ with SDS feedback; γ̂ = 1.1γ feed-forward only).

# %%
bioreactor = run_bioreactor_experiment(quick=args.quick)
print(f"Hopf bifurcation of Eq. 9 at u = {bioreactor.hopf_u:.5f} (paper: 0.829); "
      f"the Euler map with h = {bioreactor.protocol.step} bifurcates at "
      f"u = {bioreactor.euler_hopf_u:.5f}")
print("limit-cycle amplitude (RK4) vs u: "
      + ", ".join(f"{u:.3f}: {a:.4f}" for u, a in zip(bioreactor.scan.controls,
                                                     bioreactor.scan.amplitudes, strict=True))
      + f"; amplitude² extrapolates to u_H = {bioreactor.scan.fitted_hopf_u:.4f}")
for run in bioreactor.open_loop:
    print(f"open loop at (u, feed) = {run.control.tolist()}: Re λ = "
          f"{run.eigenvalues.real.max():+.4f} 1/s, amplitude {run.initial_amplitude:.1e} -> "
          f"{run.final_amplitude:.2e}")
for name, case in bioreactor.cases.items():
    for k, errors in enumerate(case.final_error_percent()):
        print(f"{name:22s} end of phase {k + 1}: e1 = {errors[0]:+.4g} %, "
              f"e2 = {errors[1]:+.4g} %")

# %% [markdown]
# ## Section 3.2: the arm
# Eight runs with the project gains and the same eight with the paper's gains, on the
# physically consistent arm (the nominal model drives the perturbed arm).

# %%
arm = run_arm_experiment(quick=args.quick)
print("gains:", json.dumps(GAINS))
for run in arm.runs:
    reach = f"reached at {run.time_to_reach:5.2f} s" if run.reached else "not reached     "
    print(f"{run.label:40s} {reach}  final θ = {np.round(run.final_theta, 4)}  "
          f"max |θ − θd| = {run.final_error:.2e} rad")

# %% [markdown]
# ## The O(1/Λ) bound of the eventual tracking error

# %%
sweep = run_lambda_sweep(quick=args.quick, progress=True)
for gain, error in zip(sweep.gains, sweep.rms_error, strict=True):
    print(f"Λ = {gain:5g}: RMS tracking error {error:.3e}")
print(f"fitted log-log slope {sweep.slope:.3f} (theory: -1)")

# %% [markdown]
# ## Figures

# %%
paths = save_figures(out, bioreactor=bioreactor, arm=arm, sweep=sweep)
for path in paths:
    print("wrote", path)
