"""Figures of the geometry side of the network: learned nodes and lateral graph, the activity
map on the graph, the interneurons' speed field and paths. matplotlib is imported lazily, here
only; algorithms never plot."""

from __future__ import annotations

import os
import sys

import numpy as np

__all__ = ["STATE_AXIS_LABELS", "plot_activity", "plot_geometry", "plot_obstacles", "plot_path",
           "plot_planning", "plot_speed_field"]

# The coordinates of the plants' spaces the network learns (what ``axis_labels`` may name):
# the bioreactor's state c = (c1, c2), dimensionless concentrations, and the arm's joint
# angles θ (the exploration's ``q``, see :func:`pda_net._exploration.default_region`).
STATE_AXIS_LABELS = {
    "bioreactor": ("c1 (cell mass)", "c2 (substrate)"),
    "arm": ("θ1 (rad)", "θ2 (rad)", "θ3 (rad)"),
}


def _pyplot():
    import matplotlib

    # the non-interactive backend only when nobody chose one (tests, CLI, CI)
    chosen = getattr(matplotlib.rcParams, "_get_backend_or_none", lambda: None)()
    if "MPLBACKEND" not in os.environ and "matplotlib.pyplot" not in sys.modules and not chosen:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _axes(ax, three_d=False):
    if ax is not None:
        return ax
    plt = _pyplot()
    fig = plt.figure(figsize=(5.5, 5))
    return fig.add_subplot(projection="3d" if three_d else None)


def _axis_names(axis_labels, n_axes):
    """The names of the ``n_axes`` plotted coordinates, checked before anything is drawn:
    ``axis_labels`` (a sequence of names or a key of :data:`STATE_AXIS_LABELS`), or None for
    the default q1, q2 (, q3)."""
    if axis_labels is None:
        return None
    if isinstance(axis_labels, str):
        if axis_labels not in STATE_AXIS_LABELS:
            raise ValueError(f"axis_labels must be a sequence of names or one of "
                             f"{sorted(STATE_AXIS_LABELS)}, got {axis_labels!r}")
        axis_labels = STATE_AXIS_LABELS[axis_labels]
    names = list(axis_labels)
    if len(names) < n_axes or not all(isinstance(n, str) for n in names):
        raise ValueError(f"axis_labels must name the {n_axes} plotted coordinates, got "
                         f"{axis_labels!r}")
    return names[:n_axes]


def _label_axes(ax, n_axes, names):
    """Name the plotted coordinates on ``ax``; the default names (``names`` None) only go
    where the axes has no label yet, so a caller's own labels survive drawing into it."""
    axes = [ax.xaxis, ax.yaxis] + ([ax.zaxis] if n_axes == 3 else [])
    default = names is None
    names = [f"q{i + 1}" for i in range(n_axes)] if default else names
    for axis, name in zip(axes, names, strict=True):
        if not (default and axis.label.get_text()):
            axis.set_label_text(name)
    return ax


def _nodes_edges(layer, lateral):
    nodes = layer.nodes_ if hasattr(layer, "nodes_") else np.asarray(layer, dtype=float)
    if lateral is None:
        edges = np.zeros((0, 2), dtype=np.int64)
    elif hasattr(lateral, "edges_"):
        edges = lateral.edges_
    elif hasattr(lateral, "edges"):
        edges = lateral.edges
    else:
        edges = np.asarray(lateral, dtype=np.int64).reshape(-1, 2)
    return nodes, edges


def _draw_edges(ax, nodes, edges, **style):
    if len(edges) == 0:
        return None
    segments = nodes[edges]
    if nodes.shape[1] == 3:
        from mpl_toolkits.mplot3d.art3d import Line3DCollection

        collection = Line3DCollection(segments, **style)
        ax.add_collection3d(collection)
    else:
        from matplotlib.collections import LineCollection

        collection = LineCollection(segments[:, :, :2], **style)
        ax.add_collection(collection)
    return collection


def plot_geometry(layer, lateral=None, *, data=None, ax=None, title=None, axis_labels=None):
    """Learned nodes (the geometry layer) and lateral graph over the space (2-D or 3-D).

    Parameters
    ----------
    layer : GeometryLayer or ndarray of shape (n_nodes, dim)
    lateral : LateralConnections, planners.Graph or edge array, optional
    data : ndarray of shape (n_samples, dim), optional
        Samples drawn faintly underneath.
    ax : matplotlib Axes, optional
    title : str, optional
    axis_labels : sequence of str or {"bioreactor", "arm"}, optional
        Names of the plotted coordinates (x, y and in 3-D z), or the plant whose state they
        are (:data:`STATE_AXIS_LABELS`); default q1, q2 (, q3) where ``ax`` has no label.

    Returns
    -------
    matplotlib Axes
    """
    nodes, edges = _nodes_edges(layer, lateral)
    three_d = nodes.shape[1] == 3
    names = _axis_names(axis_labels, 3 if three_d else 2)
    ax = _axes(ax, three_d)
    if data is not None:
        d = np.asarray(data)[:5000]
        ax.scatter(*d.T[: 3 if three_d else 2], s=1, c="0.8", lw=0, label="samples")
    _draw_edges(ax, nodes, edges, colors="tab:blue", linewidths=0.6, alpha=0.7)
    ax.scatter(*nodes.T[: 3 if three_d else 2], s=8, c="k", zorder=3, label="nodes")
    if not three_d:
        ax.set_aspect("equal")
        ax.autoscale_view()
    ax.set_title(title or f"{nodes.shape[0]} nodes, {len(edges)} lateral connections")
    return _label_axes(ax, 3 if three_d else 2, names)


def plot_obstacles(shapes, ax, **style):
    """Draw Box / Ball obstacles (2-D) as patches; Regions as a contour of their mask."""
    from matplotlib.patches import Circle, Rectangle

    from ._occupancy import Ball, Box, Region

    style = {"facecolor": "0.35", "edgecolor": "k", "alpha": 0.8, "zorder": 4, **style}
    for s in shapes:
        if isinstance(s, Box):
            ax.add_patch(Rectangle(s.lower[:2], *(s.upper - s.lower)[:2], **style))
        elif isinstance(s, Ball):
            ax.add_patch(Circle(s.center[:2], s.radius, **style))
        elif isinstance(s, Region):
            g = s._grid()
            inside = s.contains(g)
            ax.scatter(*g[inside].T[:2], s=1, c=style["facecolor"], zorder=4)
    return ax


def plot_activity(planner, *, ax=None, obstacles=True, colorbar=True, axis_labels=None):
    """The equilibrium activity map on the learned graph (2-D): node colours, blocked nodes
    as crosses, plant (max) and goal (min) marked. ``axis_labels`` as in
    :func:`plot_geometry`."""
    res = planner._require_result()
    nodes = planner.layer.nodes_
    names = _axis_names(axis_labels, 2)
    ax = _axes(ax)
    _draw_edges(ax, nodes, planner.graph.edges, colors="0.75", linewidths=0.4)
    free = planner._free
    sc = ax.scatter(*nodes[free].T[:2], c=res.activity[free], s=14, cmap="viridis", zorder=3)
    ax.scatter(*nodes[res.blocked].T[:2], marker="x", c="tab:red", s=10, zorder=3,
               label="occupied by obstacles")
    if obstacles:
        plot_obstacles(planner.obstacles, ax, alpha=0.35)
    ax.plot(*planner.plant[:2], "o", c="white", mec="k", ms=8, zorder=5, label="plant")
    ax.plot(*planner.goal[:2], "*", c="gold", mec="k", ms=12, zorder=5, label="goal")
    if colorbar:
        ax.figure.colorbar(sc, ax=ax, shrink=0.8, label="activity")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_title(f"activity map ({res.method}, residual {res.residual:.1e})")
    return _label_axes(ax, 2, names)


def plot_speed_field(planner, *, ax=None, obstacles=True, axis_labels=None):
    """The interneurons' speed field: at every free node, the direction of the sum of its
    downhill interneurons (unit arrows). ``axis_labels`` as in :func:`plot_geometry`."""
    res = planner._require_result()
    nodes = planner.layer.nodes_
    names = _axis_names(axis_labels, 2)
    ax = _axes(ax)
    vec = planner.interneurons.node_vectors(res.activity, blocked=~planner._free)
    norm = np.linalg.norm(vec, axis=1)
    ok = planner._free & (norm > 0)
    unit = vec[ok] / norm[ok, None]
    ax.quiver(*nodes[ok].T[:2], *unit.T[:2], angles="xy", scale_units="xy",
              scale=1.0 / (0.8 * planner.spacing), width=0.0035, color="tab:blue", zorder=3)
    if obstacles:
        plot_obstacles(planner.obstacles, ax, alpha=0.5)
    ax.plot(*planner.goal[:2], "*", c="gold", mec="k", ms=12, zorder=5)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_title("speed field (interneurons)")
    return _label_axes(ax, 2, names)


def plot_path(follow, *, ax=None, obstacles=None, axis_labels=None, **style):
    """A followed path (FollowResult or an array of points); ``axis_labels`` as in
    :func:`plot_geometry`."""
    path = follow.path if hasattr(follow, "path") else np.asarray(follow)
    names = _axis_names(axis_labels, 2)
    ax = _axes(ax)
    style = {"color": "tab:orange", "lw": 2.0, "zorder": 6, **style}
    ax.plot(*path.T[:2], **style)
    ax.plot(*path[0, :2], "o", c="white", mec="k", ms=7, zorder=7)
    if obstacles:
        plot_obstacles(obstacles, ax)
    if hasattr(follow, "status"):
        ax.set_title(f"path: {follow.status}, length {follow.length:.3f}")
    ax.set_aspect("equal")
    return _label_axes(ax, 2, names)


def plot_planning(planner, follow=None, *, data=None, axis_labels=None):
    """Four panels: learned geometry, activity map, speed field, path. Returns the Figure.

    ``axis_labels`` names the coordinates on every panel, as in :func:`plot_geometry`.
    """
    _axis_names(axis_labels, 2)
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 10))
    plot_geometry(planner.layer, planner.graph, data=data, ax=axes[0, 0],
                  axis_labels=axis_labels)
    plot_obstacles(planner.obstacles, axes[0, 0], alpha=0.3)
    plot_activity(planner, ax=axes[0, 1], axis_labels=axis_labels)
    plot_speed_field(planner, ax=axes[1, 0], axis_labels=axis_labels)
    if follow is not None:
        plot_path(follow, ax=axes[1, 1], obstacles=planner.obstacles, axis_labels=axis_labels)
        plot_geometry(planner.layer, planner.graph, ax=axes[1, 1],
                      title=axes[1, 1].get_title(), axis_labels=axis_labels)
    fig.tight_layout()
    return fig
