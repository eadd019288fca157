"""Figures of the Section 3 reproduction; matplotlib is imported here only, and lazily.

Every function takes the result objects of :mod:`sim.experiments` and returns a
``matplotlib.figure.Figure``; :func:`save_figures` writes them as PNGs. The Agg backend is
chosen only when nobody chose a backend (CLI, tests, CI), and nothing here calls ``show``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = [
    "plot_arm_runs",
    "plot_bioreactor_controls",
    "plot_bioreactor_errors",
    "plot_bioreactor_open_loop",
    "plot_lambda_sweep",
    "plot_overview",
    "save_figures",
]

_JOINT_LABELS = ("θ1 (base)", "θ2 (upper arm)", "θ3 (forearm)")
_CASE_TITLES = {
    "ideal": "ideal Φ̂ (SDS)",
    "imperfect_feedback": "γ̂ = 1.1γ, SDS feedback",
    "imperfect_no_feedback": "γ̂ = 1.1γ, no feedback",
}


def _pyplot():
    import os
    import sys

    import matplotlib

    chosen = getattr(matplotlib.rcParams, "_get_backend_or_none", lambda: None)()
    if "MPLBACKEND" not in os.environ and "matplotlib.pyplot" not in sys.modules and not chosen:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# ---------------------------------------------------------------------------------------
# bioreactor


def plot_bioreactor_open_loop(experiment):
    """Fig. 4: the open-loop state (c2, c1) against time at the two constant controls."""
    from matplotlib.ticker import MaxNLocator

    plt = _pyplot()
    fig = plt.figure(figsize=(15, 4.8))
    for k, run in enumerate(experiment.open_loop):
        ax = fig.add_subplot(1, 3, k + 1, projection="3d")
        result = run.result
        ax.plot(result.state[:, 1], result.state[:, 0], result.t, lw=0.7)
        ax.scatter([run.equilibrium[1]], [run.equilibrium[0]], [0.0], color="k", s=12)
        # The stable focus spirals in a box ~1e-4 wide: matplotlib's default of up to ten
        # five-digit ticks runs them into one another along the foreshortened 3-D axes.
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_major_locator(MaxNLocator(nbins=4))
        ax.set_xlabel("c2 (substrate)", labelpad=8)
        ax.set_ylabel("c1 (cell mass)", labelpad=8)
        ax.set_zlabel("t (s)")
        kind = "stable focus" if np.max(run.eigenvalues.real) < 0 else "limit cycle"
        ax.set_title(f"(u, feed) = ({run.control[0]:.4f}, {run.control[1]:.4f}): {kind}\n"
                     f"Re λ = {np.max(run.eigenvalues.real):+.4f} 1/s, "
                     f"amplitude {run.initial_amplitude:.1e} → {run.final_amplitude:.1e}",
                     fontsize=9)
    ax = fig.add_subplot(1, 3, 3)
    scan = experiment.scan
    ax.plot(scan.controls, scan.amplitudes, "o-", label="cycle amplitude (RK4)")
    ax.axvline(experiment.hopf_u, color="k", ls="--", lw=0.8,
               label=f"Hopf point of the ODE, u = {experiment.hopf_u:.4f}")
    ax.axvline(experiment.euler_hopf_u, color="C3", ls=":", lw=0.8,
               label=f"Hopf point of Euler h = {experiment.protocol.step:g}, "
                     f"u = {experiment.euler_hopf_u:.4f}")
    ax.set_xlabel("flow rate u (feed = 0.0004)")
    ax.set_ylabel("max ‖c − c_eq‖ on the attractor")
    ax.set_title(f"supercritical Hopf: amplitude ∝ √(u − u_H) (fit: u_H = "
                 f"{scan.fitted_hopf_u:.4f})", fontsize=9)
    ax.legend(fontsize=7)
    # the 3-D axes' labels reach into their neighbour's space: widen the gaps
    fig.subplots_adjust(left=0.02, right=0.98, top=0.84, wspace=0.32)
    fig.suptitle(f"Fig. 4 — open-loop bioreactor (Hopf bifurcation at u = "
                 f"{experiment.hopf_u:.4f}; paper: 0.829)")
    return fig


def plot_bioreactor_errors(experiment):
    """Fig. 5: error percent e_i = 100 (c_i − c_i*)/c_i* against time, three cases."""
    plt = _pyplot()
    names = list(experiment.cases)
    fig, axes = plt.subplots(len(names), 1, figsize=(8, 2.4 * len(names)), sharex=True)
    for ax, name in zip(np.atleast_1d(axes), names, strict=True):
        case = experiment.cases[name]
        e = case.error_percent
        ax.plot(case.t, e[:, 0], label="e1 (cell mass)")
        ax.plot(case.t, e[:, 1], label="e2 (substrate)")
        for end in case.phase_end[:-1]:
            ax.axvline(end, color="0.6", lw=0.8, ls=":")
        ax.axhline(0.0, color="k", lw=0.5)
        final = case.final_error_percent()
        text = "; ".join(f"end of phase {k + 1}: ({f[0]:+.3g}, {f[1]:+.3g}) %"
                         for k, f in enumerate(final))
        ax.set_title(f"{_CASE_TITLES.get(name, name)} — {text}", fontsize=9)
        ax.set_ylabel("error (%)")
        ax.legend(fontsize=8, loc="upper right")
    np.atleast_1d(axes)[-1].set_xlabel("t (s)")
    fig.suptitle("Fig. 5 — bioreactor tracking error")
    fig.tight_layout()
    return fig


def plot_bioreactor_controls(experiment):
    """Fig. 6: the controls (u, feed) against the ideal equilibrium controls (u*, feed*)."""
    plt = _pyplot()
    names = list(experiment.cases)
    fig, axes = plt.subplots(len(names), 2, figsize=(10, 2.4 * len(names)), sharex=True,
                             squeeze=False)
    for row, name in zip(axes, names, strict=True):
        case = experiment.cases[name]
        starts = np.concatenate([[0.0], case.phase_end[:-1]])
        for j, label in enumerate(("u (flow)", "feed (substrate flow)")):
            ax = row[j]
            ax.step(case.t, case.control[:, j], where="post", lw=0.9, label=label)
            ideal_t = np.concatenate([[s, e] for s, e in zip(starts, case.phase_end,
                                                              strict=True)])
            ideal_v = np.repeat(case.equilibrium_control[:, j], 2)
            ax.plot(ideal_t, ideal_v, "k--", lw=0.9, label="ideal equilibrium")
            ax.set_title(f"{_CASE_TITLES.get(name, name)}: {label}", fontsize=9)
            ax.legend(fontsize=7, loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    fig.suptitle("Fig. 6 — bioreactor controls and the ideal equilibrium controls")
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------------------
# arm


def plot_arm_runs(experiment, controller: str = "sds", gains: str = "project"):
    """Figs. 7 (``"sds"``) and 8 (``"computed_torque"``): joint angles against time.

    Rows: control period 0.01 s, 0.05 s; columns: nominal, perturbed arm. Dashed: θd; the
    dotted vertical line is the first time the paper's stop criterion holds.
    """
    from sim.experiments._arm import ARM_TARGET, CONTROL_PERIODS

    plt = _pyplot()
    fig, axes = plt.subplots(len(CONTROL_PERIODS), 2, figsize=(10, 6.5), sharex=True,
                             squeeze=False)
    for i, period in enumerate(CONTROL_PERIODS):
        for j, arm in enumerate(("nominal", "perturbed")):
            ax = axes[i][j]
            run = experiment.find(controller, arm, period, gains)
            result = run.result
            for k in range(3):
                line, = ax.plot(result.t, result.state[:, k], label=_JOINT_LABELS[k])
                ax.axhline(ARM_TARGET[k], color=line.get_color(), ls="--", lw=0.7)
            if run.reached:
                ax.axvline(run.time_to_reach, color="k", ls=":", lw=0.8)
            reach = f"reached at {run.time_to_reach:.2f} s" if run.reached else "not reached"
            ax.set_title(f"{arm}, T = {period:g} s: {reach}, final error "
                         f"{run.final_error:.1e} rad", fontsize=9)
            ax.set_ylabel("angle (rad)")
            if i == len(CONTROL_PERIODS) - 1:
                ax.set_xlabel("t (s)")
    axes[0][0].legend(fontsize=7, loc="best")
    number = 7 if controller == "sds" else 8
    name = "SDS" if controller == "sds" else "computed torque"
    fig.suptitle(f"Fig. {number} — {name}, {gains} gains")
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------------------
# Λ sweep and overview


def plot_lambda_sweep(sweep):
    """Eventual tracking error against Λ on log-log axes, with the fitted line."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    ax.loglog(sweep.gains, sweep.rms_error, "o-", label="RMS error, last revolution")
    ax.loglog(sweep.gains, sweep.max_error, "s--", ms=4, label="max error, last revolution")
    fit = np.exp(sweep.intercept) * sweep.gains ** sweep.slope
    ax.loglog(sweep.gains, fit, "k:", label=f"fit: slope {sweep.slope:.3f}")
    from matplotlib.ticker import NullFormatter

    ax.set_xticks(sweep.gains, [f"{g:g}" for g in sweep.gains])
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("feedback gain Λ")
    ax.set_ylabel("‖(v(c) − ċ)/c*‖")
    ax.set_title("SDS eventual tracking error is O(1/Λ)\n(bioreactor, moving set point, "
                 "γ̂ = 1.1γ)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_overview(arm_experiment, bioreactor_experiment):
    """A small picture for the README: arm SDS vs computed torque, bioreactor error."""
    plt = _pyplot()
    from sim.experiments._arm import ARM_TARGET

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    ax = axes[0]
    for controller, style in (("sds", "-"), ("computed_torque", "--")):
        run = arm_experiment.find(controller, "nominal", 0.01, "project")
        for k, color in ((1, "C0"), (2, "C1")):
            ax.plot(run.result.t, run.result.state[:, k], style, color=color, lw=1.2,
                    label=f"{'SDS' if controller == 'sds' else 'computed torque'} "
                          f"θ{k + 1}")
    for k in (1, 2):
        ax.axhline(ARM_TARGET[k], color="0.5", lw=0.6, ls=":")
    ax.set_xlim(0, 8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("joint angle (rad)")
    ax.set_title("3-joint arm: SDS reaches θd, computed torque does not", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    ax = axes[1]
    for name, style, who in (("imperfect_feedback", "-", "SDS"),
                             ("imperfect_no_feedback", "--", "feed-forward only")):
        case = bioreactor_experiment.cases[name]
        for k, color in ((0, "C0"), (1, "C1")):
            ax.plot(case.t, case.error_percent[:, k], style, color=color, lw=1.1,
                    label=f"{who} e{k + 1}")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("error (%)")
    ax.set_title("bioreactor with a wrong model (γ̂ = 1.1γ), two set points", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    return fig


def save_figures(out_dir, *, bioreactor=None, arm=None, sweep=None, dpi: int = 110) -> list:
    """Write the figures of the given experiments into ``out_dir``; return the paths."""
    plt = _pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figures = []
    if bioreactor is not None:
        figures += [("fig4_bioreactor_open_loop.png", plot_bioreactor_open_loop(bioreactor)),
                    ("fig5_bioreactor_error.png", plot_bioreactor_errors(bioreactor)),
                    ("fig6_bioreactor_controls.png", plot_bioreactor_controls(bioreactor))]
    if arm is not None:
        gains_present = sorted({run.gains for run in arm.runs})
        for gains in gains_present:
            figures += [(f"fig7_arm_sds_{gains}.png", plot_arm_runs(arm, "sds", gains)),
                        (f"fig8_arm_computed_torque_{gains}.png",
                         plot_arm_runs(arm, "computed_torque", gains))]
    if sweep is not None:
        figures.append(("lambda_sweep.png", plot_lambda_sweep(sweep)))
    if bioreactor is not None and arm is not None:
        figures.append(("overview.png", plot_overview(arm, bioreactor)))
    paths = []
    for name, fig in figures:
        path = out / name
        fig.savefig(path, dpi=dpi)
        plt.close(fig)
        paths.append(path)
    return paths
