"""Plotting helpers for 2-D grid plans: activity heat map, speed field, paths, re-planning GIF.

Matplotlib is imported only inside these functions; when no backend has been chosen (no
``MPLBACKEND`` and pyplot not yet imported) the non-interactive Agg backend is selected, so the
helpers work on headless machines. Nothing here shows a window.

Conventions: a :class:`~planners.GridGraph` of shape (rows, cols) has node positions
``(row, col) * spacing + origin``; plots put columns on the x axis and rows on the y axis,
downwards (``imshow(origin="upper")``), so a map image and its plan look alike.
"""

from __future__ import annotations

import os
import sys

import numpy as np

from ._grid import cell_box

__all__ = ["plot_activity", "plot_speed_field", "plot_path", "plot_plan", "animate_replanning"]


def _pyplot():
    import matplotlib

    if "matplotlib.pyplot" not in sys.modules and not os.environ.get("MPLBACKEND"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _check_grid2d(graph):
    if not (hasattr(graph, "shape") and len(graph.shape) == 2):
        raise ValueError("plotting needs a 2-D GridGraph")


def _extent(graph):
    (r0, c0), (hr, hc) = graph.origin, graph.spacing
    rows, cols = graph.shape
    return (c0 - hc / 2, c0 + (cols - 0.5) * hc, r0 + (rows - 0.5) * hr, r0 - hr / 2)


def _colour_range(values):
    """(vmin, vmax) of the heat map of live activity values (any shape): the point source
    makes the map logarithmically peaked at the plant, so the scale runs from the minimum to
    the 99.5th percentile; (0, 1) when no value is finite (nothing reached)."""
    values = np.asarray(values, dtype=float).reshape(-1)
    values = values[np.isfinite(values)]
    if not values.size:
        return 0.0, 1.0
    vmin, vmax = float(values.min()), float(np.percentile(values, 99.5))
    return vmin, max(vmax, vmin + 1e-12)


#: how map images are resampled: cells stay sharp squares where a cell covers 3 or more
#: pixels, and a map with more cells than pixels is filtered in colour (a 1-cell maze at
#: 1001^2 drew as a moire checkerboard with nearest-neighbour sampling). The map is one RGBA
#: image (:func:`_map_colours`): two filtered layers, heat map and walls, each partly
#: transparent where they meet, would let the white background through.
_IMAGE_SAMPLING = {"interpolation": "antialiased", "interpolation_stage": "rgba"}


def _map_colours(activity, live, blocked, cmap, vmin, vmax, obstacle_color):
    """RGBA (rows, cols, 4) of a map: live cells by ``cmap`` over (vmin, vmax), walls in
    ``obstacle_color``, other cells (free, not reached) transparent."""
    from matplotlib import colormaps
    from matplotlib.colors import Normalize, to_rgba

    rgba = np.zeros((*activity.shape, 4))
    cmap = colormaps[cmap] if isinstance(cmap, str) else cmap
    rgba[live] = cmap(Normalize(vmin, vmax)(activity[live]))
    rgba[blocked] = to_rgba(obstacle_color)
    return rgba


def _map_image(ax, graph, rgba, cmap, vmin, vmax):
    """``imshow`` of a map's RGBA that carries the heat map's scale (for a colour bar)."""
    image = ax.imshow(rgba, extent=_extent(graph), origin="upper", **_IMAGE_SAMPLING)
    image.set_cmap(cmap)  # (the pixels are RGBA already: these only serve the colour bar)
    image.set_clim(vmin, vmax)
    return image


def _integer_ticks(ax, graph):
    """Whole-number ticks where cell positions are whole numbers (2.5 and 7.5 are no cell)."""
    from matplotlib.ticker import MaxNLocator

    whole = [float(v).is_integer() for v in (*graph.origin, *graph.spacing)]
    if all(whole):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))


def _path_width(graph):
    """Line width of paths: 2 points up to 200 cells across, thinner on larger maps so that
    the corridors stay visible under the lines (0.6 points from ~670 cells)."""
    return float(np.clip(400.0 / max(graph.shape), 0.6, 2.0))


def _axes(ax):
    if ax is None:
        plt = _pyplot()
        _, ax = plt.subplots(figsize=(6, 6))
    return ax


def plot_activity(graph, result, blocked=None, *, ax=None, cmap="viridis", colorbar=True,
                  obstacle_color="0.15"):
    """Heat map of an activity map on a 2-D grid, obstacles drawn solid.

    Parameters
    ----------
    graph : GridGraph (2-D)
    result : ActivityResult or ndarray of shape (n_nodes,)
    blocked : ndarray of bool, optional
        Default: the result's.
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib Axes
    """
    _check_grid2d(graph)
    ax = _axes(ax)
    activity = np.asarray(getattr(result, "activity", result), dtype=float).reshape(graph.shape)
    if blocked is None:
        blocked = getattr(result, "blocked", np.zeros(graph.n_nodes, dtype=bool))
    blocked = np.asarray(blocked, dtype=bool).reshape(graph.shape)
    live = np.asarray(getattr(result, "reached", ~blocked.reshape(-1))).reshape(graph.shape)
    vmin, vmax = _colour_range(activity[live])
    rgba = _map_colours(activity, live, blocked, cmap, vmin, vmax, obstacle_color)
    image = _map_image(ax, graph, rgba, cmap, vmin, vmax)
    _integer_ticks(ax, graph)
    if colorbar:
        ax.figure.colorbar(image, ax=ax, shrink=0.8, label="activity")
    ax.set_xlabel("column")
    ax.set_ylabel("row")
    return ax


def plot_speed_field(field, *, ax=None, kind="quiver", stride=None, color="white", density=1.2):
    """Speed-field directions: arrows at (a subsample of) the nodes, or streamlines.

    Parameters
    ----------
    field : SpeedField on a 2-D GridGraph
    kind : {"quiver", "streamplot"}
    stride : int, optional
        Draw every ``stride``-th node per axis (quiver); default about 32 arrows per axis.
    """
    graph = field.graph
    _check_grid2d(graph)
    if kind not in ("quiver", "streamplot"):
        raise ValueError(f"kind must be 'quiver' or 'streamplot', got {kind!r}")
    ax = _axes(ax)
    rows, cols = graph.shape
    direction = field._normalise(field.node_velocity).reshape(rows, cols, 2)
    live = np.linalg.norm(direction, axis=-1) > 0
    r = graph.origin[0] + graph.spacing[0] * np.arange(rows)
    c = graph.origin[1] + graph.spacing[1] * np.arange(cols)
    if kind == "quiver":
        stride = stride or max(1, int(np.ceil(max(rows, cols) / 32)))
        sl = (slice(stride // 2, None, stride), slice(stride // 2, None, stride))
        cc, rr = np.meshgrid(c[sl[1]], r[sl[0]])
        d = direction[sl]
        keep = live[sl]
        ax.quiver(cc[keep], rr[keep], d[..., 1][keep], d[..., 0][keep], color=color,
                  angles="xy", scale_units="xy", scale=1.0 / (0.8 * stride * graph.spacing[1]),
                  width=0.004, headwidth=3.5)
    else:
        u = np.ma.masked_where(~live, direction[..., 1])
        v = np.ma.masked_where(~live, direction[..., 0])
        ax.streamplot(c, r, u, v, color=color, density=density, linewidth=0.6, arrowsize=0.7)
    return ax


def _break_at_seams(positions, graph):
    """Positions (n, dim) with a NaN row between two points more than half a period apart
    along a periodic axis of ``graph`` (where a wrapped path crosses the seam), so the line
    is not drawn across the whole map; unchanged without a periodic grid."""
    if graph is None or not np.any(getattr(graph, "periodic", False)) or len(positions) < 2:
        return positions
    period = cell_box(graph)[2]
    across = np.abs(np.diff(positions, axis=0)) > 0.5 * period
    seams = np.flatnonzero(np.any(across & np.asarray(graph.periodic, dtype=bool), axis=1))
    return np.insert(positions, seams + 1, np.nan, axis=0)


def plot_path(path, *, graph=None, ax=None, color="tab:red", label=None, linewidth=2.0,
              markers=True):
    """Draw a :class:`~planners.Path` (columns on x, rows on y), with start and end markers.

    ``graph``: the grid of the path; on its periodic axes the line is broken where the path
    crosses the seam (its positions are wrapped into the grid) instead of crossing the map.
    """
    ax = _axes(ax)
    p = np.asarray(path.positions, dtype=float)
    if p.shape[1] != 2:
        raise ValueError("plot_path draws 2-D paths")
    drawn = _break_at_seams(p, graph)
    ax.plot(drawn[:, 1], drawn[:, 0], color=color, linewidth=linewidth, label=label)
    if markers and len(p):
        ax.plot(p[0, 1], p[0, 0], "o", color=color, markersize=7, markeredgecolor="k")
        ax.plot(p[-1, 1], p[-1, 0], "*", color=color, markersize=12, markeredgecolor="k")
    return ax


def plot_plan(graph, result, *, field=None, paths=(), labels=(), title=None, ax=None,
              kind="quiver"):
    """The whole plan on one axes: activity heat map, speed field, paths.

    Returns
    -------
    matplotlib Figure
    """
    own_figure = ax is None
    if own_figure:  # the figure follows the map's aspect: no band of white above and below
        rows, cols = graph.shape[:2]
        height = float(np.clip(5.0 * rows / cols + 1.4, 3.0, 8.0))
        ax = _pyplot().subplots(figsize=(6.4, height), layout="constrained")[1]
    plot_activity(graph, result, ax=ax)
    if field is not None:
        plot_speed_field(field, ax=ax, kind=kind)
    colors = ["tab:red", "tab:orange", "magenta", "cyan"]
    labels = list(labels) + [None] * (len(paths) - len(labels))
    for k, (path, label) in enumerate(zip(paths, labels, strict=True)):
        plot_path(path, graph=graph, ax=ax, color=colors[k % len(colors)], label=label,
                  linewidth=_path_width(graph))
    if any(labels):
        handles, names = ax.get_legend_handles_labels()
        if own_figure:
            # below the axis label and the colour bar (constrained layout makes room): inside
            # the map the legend hides the goal corner; one row while the labels fit in it
            ncol = len(names) if sum(len(n) for n in names) <= 75 else 1
            ax.figure.legend(handles, names, loc="outside lower center", ncol=ncol,
                             fontsize=8, frameon=False)
        else:  # the caller's figure may hold other axes: the legend stays on this one
            ax.legend(handles, names, loc="best", fontsize=8)
    if title:
        ax.set_title(title)
    return ax.figure


def animate_replanning(graph, frames, filename, *, fps=8, dpi=80):
    """Write a GIF of a re-planning run (matplotlib's PillowWriter).

    Parameters
    ----------
    graph : GridGraph (2-D)
    frames : sequence of dict
        One per control tick, with keys ``"activity"`` (n_nodes,), ``"blocked"`` (n_nodes,)
        bool, ``"reached"`` (n_nodes,) bool, ``"path"`` (a :class:`~planners.Path`, or None),
        ``"plant"`` and ``"goal"`` (positions (2,)) and ``"text"`` (a caption). A frame
        with nothing reached (goal cut off) shows only the walls, plant, goal and caption.
    filename : str or os.PathLike
        Output ``.gif``.

    Returns
    -------
    str
        The file written.
    """
    _check_grid2d(graph)
    if not frames:
        raise ValueError("frames must not be empty")
    plt = _pyplot()
    from matplotlib.animation import FuncAnimation, PillowWriter

    fig, ax = plt.subplots(figsize=(6, 4.2))
    # frames where nothing is reached add no value; with none at all the scale is (0, 1)
    vmin, vmax = _colour_range(np.concatenate(
        [np.asarray(f["activity"], dtype=float)[np.asarray(f["reached"], dtype=bool)]
         for f in frames]))
    first = frames[0]
    image = _map_image(ax, graph, np.zeros((*graph.shape, 4)), "viridis", vmin, vmax)
    _integer_ticks(ax, graph)
    (line,) = ax.plot([], [], color="tab:red", linewidth=_path_width(graph))
    (plant,) = ax.plot([], [], "o", color="tab:red", markeredgecolor="k", markersize=8)
    (goal,) = ax.plot([], [], "*", color="gold", markeredgecolor="k", markersize=14)
    caption = ax.set_title(first.get("text", ""), fontsize=11)  # (80 dpi: 9 pt was tiny)
    ax.set_xlabel("column")
    ax.set_ylabel("row")

    def draw(k):
        frame = frames[k]
        reached = np.asarray(frame["reached"]).reshape(graph.shape)
        blocked = np.asarray(frame["blocked"]).reshape(graph.shape)
        activity = np.asarray(frame["activity"]).reshape(graph.shape)
        image.set_data(_map_colours(activity, reached, blocked, "viridis", vmin, vmax, "0.15"))
        path = frame.get("path")
        if path is not None and len(path.positions):
            drawn = _break_at_seams(np.asarray(path.positions, dtype=float), graph)
            line.set_data(drawn[:, 1], drawn[:, 0])
        else:
            line.set_data([], [])
        plant.set_data([frame["plant"][1]], [frame["plant"][0]])
        goal.set_data([frame["goal"][1]], [frame["goal"][0]])
        caption.set_text(frame.get("text", ""))
        return image, line, plant, goal, caption

    animation = FuncAnimation(fig, draw, frames=len(frames), blit=False)
    filename = os.fspath(filename)
    animation.save(filename, writer=PillowWriter(fps=fps), dpi=dpi)
    plt.close(fig)
    return filename
