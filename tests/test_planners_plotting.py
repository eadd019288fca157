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
    plot_activity,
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
        rgba = ax.images[0].get_array()  # nothing reached, nothing coloured: only walls
        assert np.all(rgba[..., 3][~blocked] == 0) and np.all(rgba[..., 3][blocked] == 1)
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


def _map_luminance(graph, blocked, inches):
    """Mean luminance of the map area of ``plot_activity`` drawn ``inches`` wide at 100 dpi,
    and the standard deviation of its column means."""
    fig, ax = plt.subplots(figsize=(inches, inches), dpi=100)
    plot_activity(graph, np.arange(graph.n_nodes, dtype=float), blocked.ravel(), ax=ax,
                  colorbar=False)
    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(float) / 255
    box = ax.get_window_extent()
    height = rgb.shape[0]
    crop = rgb[height - int(box.y1) + 3:height - int(box.y0) - 3, int(box.x0) + 3:int(box.x1) - 3]
    plt.close(fig)
    return float(crop.mean()), float(crop.mean(axis=(0, 2)).std())


def test_a_map_with_more_cells_than_pixels_is_drawn_as_its_mean_colour():
    # one-cell stripes of wall and corridor, 200 cells across ~100 pixels: nearest-neighbour
    # sampling gives each pixel column the colour of one cell, wall or corridor (stripes and
    # beats that are not in the map: moire); filtered, each column is the mean of the cells
    # it covers. At 6 pixels a cell the same map is drawn exactly: its column deviation is
    # half the stripes' contrast.
    n = 200
    graph = GridGraph((n, n))
    blocked = np.zeros((n, n), dtype=bool)
    blocked[:, ::2] = True
    exact_mean, stripes = _map_luminance(graph, blocked, 14.0)
    mean, deviation = _map_luminance(graph, blocked, 1.5)
    assert abs(mean - exact_mean) < 0.05 * exact_mean
    assert deviation < 0.25 * stripes


def test_small_maps_get_whole_cell_ticks_and_large_maps_thin_paths():
    graph = GridGraph((11, 11))
    result = solve_activity(graph, 0, graph.n_nodes - 1, np.zeros(graph.n_nodes, dtype=bool))
    path = descent_path(graph, result, 0)
    fig = plot_plan(graph, result, paths=[path], labels=["descent"])
    ax = fig.axes[0]
    for ticks in (ax.get_xticks(), ax.get_yticks()):
        assert np.all(ticks == np.round(ticks))  # no tick at 2.5: no such cell
    assert ax.lines[0].get_linewidth() == 2.0
    plt.close(fig)
    big = GridGraph((800, 800))
    result = solve_activity(big, 0, big.n_nodes - 1, np.zeros(big.n_nodes, dtype=bool))
    fig = plot_plan(big, result, paths=[descent_path(big, result, 0)], labels=["descent"])
    assert fig.axes[0].lines[0].get_linewidth() < 1.0  # the corridors stay visible
    plt.close(fig)
