"""``pda-net reproduce``: rerun the experiments of Section 3 of the paper.

Targets: ``bioreactor`` (Figs. 4-6), ``arm`` (Figs. 7-8, paper and project gains),
``lambda-sweep`` (the O(1/Λ) bound) or ``all``. ``--out DIR`` receives the PNG figures,
``--json FILE`` the numbers, ``--quick`` runs the short CI version (same code path). The JSON
of one target is that experiment's ``to_json()``::

    bioreactor:   {"protocol": ..., "hopf": {...}, "cases": {"ideal": {...},
                   "imperfect_feedback": {...}, "imperfect_no_feedback": {...}}}
                  each case with "final_error_percent": [[e1, e2] per phase], ...
    arm:          {"gains": {...}, "protocol": {...}, "runs": [{"controller", "arm",
                   "control_period", "gains", "reached", "time_to_reach", "final_theta",
                   "final_error", ...}]}
    lambda-sweep: {"settings": ..., "feedback_gains": [...], "rms_error": [...],
                   "fitted_slope": float, ...}

and for ``all`` an object with the keys ``"bioreactor"``, ``"arm"``, ``"lambda_sweep"``.
Non-finite numbers are written as ``null``.
"""

from __future__ import annotations

import json
import math
import sys

TARGETS = ("bioreactor", "arm", "lambda-sweep", "all")


def add_arguments(parser):
    from pda_net.cli._paths import FILE_RULE, FOLDER_RULE

    parser.add_argument("target", choices=TARGETS, help="which experiments to run")
    parser.add_argument("--out", metavar="DIR", default="out",
                        help=f"directory of the PNG figures ({FOLDER_RULE}; default: out)")
    parser.add_argument("--no-figures", action="store_true", help="do not draw figures")
    parser.add_argument("--json", metavar="FILE",
                        help=f"write the numbers as JSON ('-': standard output; {FILE_RULE}, "
                             "or be --out)")
    parser.add_argument("--quick", action="store_true",
                        help="the short version (CI): same code path, shorter runs")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")


def _finite_or_none(value):
    """JSON has no infinity or NaN: write them as null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(v) for v in value]
    return value


def _print_bioreactor(experiment, out):
    print(f"bioreactor: Hopf bifurcation at u = {experiment.hopf_u:.5f} (paper 0.829)", file=out)
    for run in experiment.open_loop:
        print(f"  open loop (u, feed) = ({run.control[0]:.4f}, {run.control[1]:.4f}): "
              f"max Re λ = {run.eigenvalues.real.max():+.4f} 1/s, amplitude "
              f"{run.initial_amplitude:.1e} -> {run.final_amplitude:.2e}", file=out)
    for name, case in experiment.cases.items():
        phases = "; ".join(f"phase {k + 1}: e = ({e[0]:+.3g}, {e[1]:+.3g}) %"
                           for k, e in enumerate(case.final_error_percent()))
        print(f"  {name:22s} {phases}", file=out)


def _print_arm(experiment, out):
    print("arm: controller        arm        T     gains    reached  t_reach  final error "
          "(rad)", file=out)
    for run in experiment.runs:
        t = f"{run.time_to_reach:7.2f}" if run.reached else "      -"
        print(f"     {run.controller:16s} {run.arm:10s} {run.control_period:<5g} "
              f"{run.gains:8s} {str(run.reached):7s} {t}  {run.final_error:.3e}", file=out)


def _print_sweep(sweep, out):
    pairs = ", ".join(f"Λ={g:g}: {e:.3e}" for g, e in zip(sweep.gains, sweep.rms_error,
                                                          strict=True))
    print(f"lambda sweep: {pairs}; fitted slope {sweep.slope:.3f} (expected -1)", file=out)


def run(args) -> int:
    from pda_net.cli._paths import check_output_file, check_output_folder
    from sim.experiments import (
        run_arm_experiment,
        run_bioreactor_experiment,
        run_lambda_sweep,
        save_figures,
    )

    figure_folders = [] if args.no_figures else [args.out]
    if not args.no_figures:
        check_output_folder(args.out, "--out")
    if args.json:
        check_output_file(args.json, "--json", stdout=True, created_folders=figure_folders)
    # with --json - the JSON owns standard output; the human-readable report goes to stderr
    out = sys.stderr if args.json == "-" else sys.stdout
    progress = not args.no_progress and not args.quiet
    targets = ("bioreactor", "arm", "lambda-sweep") if args.target == "all" else (args.target,)
    results = {}
    if "bioreactor" in targets:
        results["bioreactor"] = run_bioreactor_experiment(quick=args.quick)
    if "arm" in targets:
        results["arm"] = run_arm_experiment(quick=args.quick)
    if "lambda-sweep" in targets:
        results["lambda_sweep"] = run_lambda_sweep(quick=args.quick, progress=progress)

    if not args.quiet:
        if "bioreactor" in results:
            _print_bioreactor(results["bioreactor"], out)
        if "arm" in results:
            _print_arm(results["arm"], out)
        if "lambda_sweep" in results:
            _print_sweep(results["lambda_sweep"], out)

    if not args.no_figures:
        paths = save_figures(args.out, bioreactor=results.get("bioreactor"),
                             arm=results.get("arm"), sweep=results.get("lambda_sweep"))
        if not args.quiet:
            plural = "" if len(paths) == 1 else "s"
            print(f"wrote {len(paths)} figure{plural} to {args.out}/", file=out)

    if args.json:
        payload = {key: value.to_json() for key, value in results.items()}
        if args.target != "all":
            payload = next(iter(payload.values()))
        text = json.dumps(_finite_or_none(payload), indent=2, allow_nan=False)
        if args.json == "-":  # as in `pda-net evaluate`: standard output
            sys.stdout.write(text + "\n")
        else:
            with open(args.json, "w") as handle:
                handle.write(text)
            if not args.quiet:
                print(f"wrote {args.json}", file=out)
    return 0
