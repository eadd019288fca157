"""Figures of the PDA map (matplotlib imported lazily; Agg when no backend is chosen)."""

from __future__ import annotations

import os

import numpy as np

__all__ = [
    "plot_A_hat_vs_true",
    "plot_learning_curves",
    "plot_online_training",
    "plot_protocol_runs",
]


def _pyplot():
    import sys

    import matplotlib

    # The non-interactive backend only when nobody chose one (no MPLBACKEND, pyplot not yet
    # imported, rcParams on automatic selection), as in sim's plotting.
    chosen = getattr(matplotlib.rcParams, "_get_backend_or_none", lambda: None)()
    if "MPLBACKEND" not in os.environ and "matplotlib.pyplot" not in sys.modules and not chosen:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path):
    plt = _pyplot()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_A_hat_vs_true(result, path, *, title=None):
    """Entries of the learned Â against the true A over held-out states, and the error map.

    Parameters
    ----------
    result : EvaluationResult
        With ``A_hat``, ``A_true``, ``states`` and ``relative_error``.
    path : str
        PNG to write.
    """
    plt = _pyplot()
    A_hat, A_true, states = result.A_hat, result.A_true, result.states
    m, n = A_true.shape[1:]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    ax = axes[0]
    for i in range(m):
        for j in range(n):
            ax.scatter(A_true[:, i, j], A_hat[:, i, j], s=3, alpha=0.5, label=f"A[{i},{j}]")
    lo = min(A_true.min(), A_hat.min())
    hi = max(A_true.max(), A_hat.max())
    ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
    ax.set_xlabel("true A(q)")
    ax.set_ylabel("learned Â(q)")
    ax.set_title("PDA map Â against the true A")
    ax.legend(markerscale=4, fontsize=7, ncol=2)
    ax = axes[1]
    rel = np.linalg.norm(A_hat - A_true, axis=(1, 2)) / np.linalg.norm(A_true, axis=(1, 2))
    sc = ax.scatter(states[:, 0], states[:, 1], c=100 * rel, s=6, cmap="viridis")
    fig.colorbar(sc, ax=ax, label="‖Â − A‖/‖A‖ (%)")
    ax.set_xlabel("q1")
    ax.set_ylabel("q2")
    ax.set_title("relative error of Â over the operating region")
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_learning_curves(curves, path, *, title=None):
    """Held-out relative error of Φ̂ against samples and against nodes (log axes)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, key, xlabel in ((axes[0], "samples", "exploration samples"),
                            (axes[1], "nodes", "nodes")):
        c = curves[key]
        keep = [i for i, v in enumerate(c["median"]) if v is not None]
        x = np.array(c["n"])[keep]
        ax.loglog(x, 100 * np.array(c["median"])[keep], "o-", label="median")
        ax.loglog(x, 100 * np.array(c["p90"])[keep], "s--", label="90th percentile")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("‖Φ̂ − Φ‖/‖Φ‖ (%)")
        fixed = (f"{c['n_nodes']} nodes" if key == "samples"
                 else f"{c['n_samples']} samples")
        ax.set_title(f"error vs {xlabel} ({fixed})")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_protocol_runs(runs, path, *, set_points=None, title=None, arm_target=None):
    """Trajectories of several protocol runs (a dict label -> ProtocolRun).

    Bioreactor runs (2 state components) are drawn as error percent against the phase's set
    point; arm runs (6) as joint angles with the target dashed.
    """
    plt = _pyplot()
    first = next(iter(runs.values()))
    if first.state.shape[1] == 2:
        fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        for label, run in runs.items():
            phase = np.searchsorted(np.cumsum([r.t_final for r in run.results]), run.t,
                                    side="left").clip(0, len(set_points) - 1)
            target = np.asarray(set_points)[phase]
            e = 100 * (run.state - target) / target
            for i, ax in enumerate(axes):
                ax.plot(run.t, e[:, i], label=label)
        for i, ax in enumerate(axes):
            ax.set_ylabel(f"e{i + 1} = 100 (c{i + 1} − c{i + 1}*)/c{i + 1}* (%)")
            ax.axhline(0.0, color="k", lw=0.5)
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=8)
        axes[-1].set_xlabel("t (s)")
    else:
        fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
        for label, run in runs.items():
            for i, ax in enumerate(axes):
                ax.plot(run.t, run.state[:, i], label=label)
        for i, ax in enumerate(axes):
            if arm_target is not None:
                ax.axhline(arm_target[i], color="k", ls="--", lw=0.8)
            ax.set_ylabel(f"θ{i + 1} (rad)")
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=8)
        axes[-1].set_xlabel("t (s)")
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_online_training(history, path, *, title=None):
    """Error and sign-properness margins of an on-line trained Φ̂ over time.

    Parameters
    ----------
    history : dict of label -> dict
        Per case: ``t``, ``phi_relative_error_median``, ``lambda_min_cross``,
        ``lambda_min_gram`` (over the record times) and ``run_t``, ``run_error`` (the closed
        loop's error); ``run_error_label`` names the latter (same for all cases).
    """
    plt = _pyplot()
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    label = next(iter(history.values())).get("run_error_label", "error")
    for name, h in history.items():
        axes[0].semilogy(h["run_t"], np.maximum(h["run_error"], 1e-12), label=name)
        axes[1].semilogy(h["t"], 100 * np.asarray(h["phi_relative_error_median"]), label=name)
        axes[2].plot(h["t"], h["lambda_min_cross"], label=name)
        axes[3].plot(h["t"], h["lambda_min_gram"], label=name)
    axes[0].set_ylabel(label)
    axes[0].legend(fontsize=8)
    axes[0].grid(alpha=0.3, which="both")
    axes[1].set_ylabel("median ‖Φ̂ − Φ‖/‖Φ‖ (%)")
    axes[1].grid(alpha=0.3, which="both")
    axes[2].set_ylabel("min_D λ_min(sym(AᵀÂ))")
    axes[3].set_ylabel("min_D λ_min(ÂᵀÂ)")
    for ax in axes[2:]:
        ax.axhline(0.0, color="k", lw=0.8)
        ax.grid(alpha=0.3)
    axes[3].set_xlabel("t (s)")
    if title:
        fig.suptitle(title)
    return _save(fig, path)
