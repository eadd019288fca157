"""Plots of closed-loop results; matplotlib is imported here only, and lazily."""

from __future__ import annotations

__all__ = ["plot_result"]


def _pyplot():
    import os
    import sys

    import matplotlib

    # Pick the non-interactive backend only when nobody chose one (tests, CLI, CI): no
    # MPLBACKEND, pyplot not yet imported, and rcParams still on automatic selection.
    chosen = getattr(matplotlib.rcParams, "_get_backend_or_none", lambda: None)()
    if "MPLBACKEND" not in os.environ and "matplotlib.pyplot" not in sys.modules and not chosen:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_result(result, *, state_labels=None, control_labels=None, title=None, axes=None):
    """State, control and tracking error of a :class:`~sim._result.SimulationResult` vs time.

    Parameters
    ----------
    result : SimulationResult
    state_labels, control_labels : list of str, optional
    title : str, optional
    axes : sequence of 3 matplotlib Axes, optional
        Draw into these instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = _pyplot()
    if axes is None:
        fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 7))
    else:
        fig = axes[0].figure
    panels = (
        (result.state, state_labels, "state"),
        (result.control, control_labels, "control"),
        (result.tracking_error, None, "tracking error"),
    )
    for ax, (data, labels, ylabel) in zip(axes, panels, strict=True):
        for j in range(data.shape[1]):
            label = labels[j] if labels is not None else f"{ylabel} {j + 1}"
            ax.plot(result.t, data[:, j], label=label)
        ax.set_ylabel(ylabel)
        if data.shape[1]:
            ax.legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(title or f"{result.status} at t = {result.t_final:.3g} s")
    return fig
