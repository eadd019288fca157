"""The plotting helpers: what the figure shows must be readable and where it belongs."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from planners import (  # noqa: E402
    GridGraph,
    animate_replanning,
    descent_path,
    plot_path,
    plot_plan,
    plot_speed_field,
    solve_activity,
    speed_field,
    streamline,
)


def _wall_with_gap(rows, cols):
    blocked = np.zeros((rows, cols), dtype=bool)
    blocked[:, cols // 2 - 1 : cols // 2 + 2] = True  # three cells thick
    blocked[rows // 2, cols // 2 - 1 : cols // 2 + 2] = False
    return blocked


def _plan(blocked, start, goal):
    graph = GridGraph(blocked.shape)
    flat = blocked.reshape(-1)
    result = solve_activity(graph, graph.index(start), graph.index(goal), blocked=flat)
    return graph, result, speed_field(graph, result)


def _overlap(a, b):
    """Whether two display-space boxes share area (touching edges do not count)."""
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


@pytest.mark.parametrize("shape", [(40, 60), (60, 40), (30, 120)], ids=["wide", "tall", "strip"])
def test_plan_legend_clears_the_axis_label_the_colour_bar_and_the_map(shape):
    blocked = _wall_with_gap(*shape)
    start, goal = (2, 2), (shape[0] - 3, shape[1] - 3)
    graph, result, field = _plan(blocked, start, goal)
    line = streamline(field, graph.positions[graph.index(start)], result=result)
    paths = [descent_path(graph, result), line]
    labels = ["activity descent (104)", "streamline (80)"]
    fig = plot_plan(graph, result, field=field, paths=paths, labels=labels)
    try:
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        (legend,) = fig.legends
        box = legend.get_window_extent(renderer)
        map_ax, colour_ax = fig.axes  # the map, then the colour bar plot_activity adds
        assert not _overlap(box, map_ax.get_window_extent(renderer))
        assert not _overlap(box, map_ax.xaxis.label.get_window_extent(renderer))
        assert not _overlap(box, map_ax.xaxis.get_tightbbox(renderer))
        assert not _overlap(box, colour_ax.get_tightbbox(renderer))
        # and inside the figure: nothing of it is cut off when saved without a tight box
        frame = fig.bbox
        assert frame.x0 <= box.x0 and box.x1 <= frame.x1 and frame.y0 <= box.y0
        assert [t.get_text() for t in legend.get_texts()] == labels
    finally:
        plt.close(fig)


def test_plan_on_the_callers_axes_keeps_the_legend_there():
    blocked = _wall_with_gap(20, 30)
    graph, result, field = _plan(blocked, (2, 2), (17, 27))
    fig, (left, right) = plt.subplots(1, 2)
    try:
        plot_plan(graph, result, field=field, paths=[descent_path(graph, result)],
                  labels=["descent"], ax=right)
        assert not fig.legends and right.get_legend() is not None and left.get_legend() is None
    finally:
        plt.close(fig)


def test_streamplot_stays_out_of_obstacles():
    blocked = _wall_with_gap(24, 36)
    graph, result, field = _plan(blocked, (2, 2), (21, 33))
    fig, ax = plt.subplots()
    try:
        plot_speed_field(field, ax=ax, kind="streamplot")
        segments = np.concatenate([np.asarray(s) for c in ax.collections
                                   for s in c.get_segments()])
        assert len(segments) > 100  # the field is drawn, not an empty picture
        # (x, y) = (column, row); matplotlib interpolates bilinearly between node values and
        # stops where a corner is masked, so every vertex is within half a cell of a free node
        cells = np.rint(segments[:, ::-1]).astype(int)
        cells = np.clip(cells, 0, np.array(blocked.shape) - 1)
        assert not blocked[cells[:, 0], cells[:, 1]].any()
    finally:
        plt.close(fig)


def _frame(graph, result, blocked, text):
    return dict(activity=result.activity, blocked=blocked.reshape(-1), reached=result.reached,
                path=descent_path(graph, result) if result.reachable else None,
                plant=graph.positions[0], goal=graph.positions[-1], text=text)


@pytest.mark.parametrize("reachable", [(False,), (False, True, False)],
                         ids=["none-reached", "one-of-three"])
def test_animation_draws_frames_where_the_goal_is_cut_off(tmp_path, reachable):
    from PIL import Image

    open_wall, closed_wall = _wall_with_gap(10, 12), np.zeros((10, 12), dtype=bool)
    closed_wall[:, 5] = True
    graph = GridGraph((10, 12))
    frames = []
    for k, ok in enumerate(reachable):
        blocked = open_wall if ok else closed_wall
        result = solve_activity(graph, 0, graph.n_nodes - 1, blocked.reshape(-1))
        assert result.reachable == ok
        frames.append(_frame(graph, result, blocked, f"tick {k}"))
    written = animate_replanning(graph, frames, tmp_path / "run.gif", dpi=40)
    with Image.open(written) as gif:
        assert gif.n_frames == len(frames)


def test_activity_plot_of_an_unreachable_map_has_the_default_scale():
    blocked = np.zeros((10, 12), dtype=bool)
    blocked[:, 5] = True
    graph = GridGraph(blocked.shape)
    result = solve_activity(graph, 0, graph.n_nodes - 1, blocked.reshape(-1))
    fig, ax = plt.subplots()
    try:
        plot_plan(graph, result, ax=ax)
        assert ax.images[0].get_clim() == (0.0, 1.0)
        assert ax.images[0].get_array().mask.all()  # nothing reached, nothing coloured
    finally:
        plt.close(fig)


def test_path_across_a_periodic_seam_is_drawn_in_two_pieces():
    graph = GridGraph((10, 30), periodic=(False, True))
    result = solve_activity(graph, graph.index(np.array([5, 1])), graph.index(np.array([5, 28])))
    line = streamline(speed_field(graph, result), graph.positions[graph.index(np.array([5, 1]))],
                      result=result)
    fig, ax = plt.subplots()
    try:
        for path in (line, descent_path(graph, result)):
            (drawn, *_) = plot_path(path, graph=graph, ax=ax).lines[-3:]
            x = np.asarray(drawn.get_xdata(), dtype=float)  # columns
            assert np.isnan(x).sum() == 1  # one crossing, one break
            jumps = np.abs(np.diff(x))
            assert np.nanmax(jumps) <= 1.0  # no segment across the map
    finally:
        plt.close(fig)


def test_plotting_refuses_what_it_cannot_draw():
    blocked = _wall_with_gap(10, 12)
    _, _, field = _plan(blocked, (1, 1), (8, 10))
    with pytest.raises(ValueError, match="kind must be 'quiver' or 'streamplot'"):
        plot_speed_field(field, kind="arrows")
    cube = GridGraph((4, 4, 4))
    result = solve_activity(cube, 0, 63)
    with pytest.raises(ValueError, match="2-D GridGraph"):
        plot_plan(cube, result)
