"""``pda-net plan``: the JSON it writes is a correct plan on the map it was given."""

import json
import re

import numpy as np
import pytest

from pda_net.cli import main
from planners import GridGraph, dfs_maze, random_blocks, shortest_path

KEYS = {"reachable", "path", "path_length", "shortest_length", "solve_seconds", "iterations",
        "residual", "compile_seconds"}


def _plan(tmp_path, *argv):
    out = tmp_path / "plan.json"
    code = main(["plan", *argv, "--json", str(out), "--quiet"])
    return code, json.loads(out.read_text())


def _check_plan(report, blocked, start, goal):
    assert set(report) == KEYS
    assert report["reachable"] is True
    path = np.array(report["path"])
    assert path.shape[1] == 2
    assert tuple(path[0]) == start and tuple(path[-1]) == goal
    assert not blocked[path[:, 0], path[:, 1]].any()
    assert np.all(np.abs(np.diff(path, axis=0)).sum(axis=1) == 1)  # 4-connected steps
    assert report["path_length"] == pytest.approx(len(path) - 1)
    graph = GridGraph(blocked.shape)
    best = shortest_path(graph, graph.index(np.array(start)), graph.index(np.array(goal)), blocked)
    assert report["shortest_length"] == pytest.approx(best.length)
    assert report["path_length"] >= report["shortest_length"]
    assert report["iterations"] >= 1 and report["solve_seconds"] >= 0
    assert isinstance(report["compile_seconds"], float)
    assert report["residual"] <= 1e-8  # the default --rtol


def test_maze_plan(tmp_path):
    code, report = _plan(tmp_path, "--maze", "21", "--seed", "7", "--start", "1", "1",
                         "--goal", "19", "19")
    assert code == 0
    _check_plan(report, dfs_maze(21, seed=7), (1, 1), (19, 19))


def test_plan_with_the_inflow_spread_over_free_space(tmp_path):
    # one map for every start (planners.solve_activity(source="free")): the descent from the
    # start is still a correct plan; in a perfect maze (a tree) it is the unique path
    code, report = _plan(tmp_path, "--maze", "21", "--seed", "7", "--start", "1", "1",
                         "--goal", "19", "19", "--inflow", "free")
    assert code == 0
    _check_plan(report, dfs_maze(21, seed=7), (1, 1), (19, 19))
    assert report["path_length"] == report["shortest_length"]
    figure = tmp_path / "free.png"
    code, report = _plan(tmp_path, "--random-blocks", "24", "--seed", "3", "--start", "0", "0",
                         "--goal", "23", "20", "--inflow", "free", "--out", str(figure))
    assert code == 0
    blocked = random_blocks(24, 0.25, seed=3, keep_free=[(0, 0), (23, 20)], margin=1)
    _check_plan(report, blocked, (0, 0), (23, 20))
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_random_blocks_plan_with_figure(tmp_path):
    figure = tmp_path / "plan.png"
    code, report = _plan(tmp_path, "--random-blocks", "24", "--seed", "3", "--start", "0", "0",
                         "--goal", "23", "20", "--out", str(figure))
    assert code == 0
    blocked = random_blocks(24, 0.25, seed=3, keep_free=[(0, 0), (23, 20)], margin=1)
    _check_plan(report, blocked, (0, 0), (23, 20))
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _write_png(path, blocked):
    from PIL import Image

    pixels = np.where(blocked, 0, 255).astype(np.uint8)
    Image.fromarray(pixels, mode="L").save(path)


def test_png_map_plan_goes_through_the_gap(tmp_path):
    blocked = np.zeros((12, 16), dtype=bool)
    blocked[:, 8] = True
    blocked[9, 8] = False  # the only way across
    image = tmp_path / "map.png"
    _write_png(image, blocked)
    code, report = _plan(tmp_path, "--map", str(image), "--start", "2", "2", "--goal", "2", "13")
    assert code == 0
    _check_plan(report, blocked, (2, 2), (2, 13))
    assert [9, 8] in report["path"]


def test_png_map_without_a_way_across_is_unreachable(tmp_path):
    blocked = np.zeros((8, 10), dtype=bool)
    blocked[:, 5] = True
    image = tmp_path / "wall.png"
    _write_png(image, blocked)
    code, report = _plan(tmp_path, "--map", str(image), "--start", "1", "1", "--goal", "6", "8")
    assert code == 0
    assert set(report) == KEYS
    assert report["reachable"] is False and report["path"] == []
    assert report["path_length"] is None and report["shortest_length"] is None


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--maze", "15", "--start", "0", "0"], "lies in an obstacle"),
        (["--maze", "15", "--goal", "15", "3"], "outside the map"),
        (["--maze", "15", "--start", "-1", "3"], "outside the map"),
        (["--map", "no/such/map.png"], "not found"),
        (["--maze", "15", "--start", "1", "1", "--goal", "1", "1"], "same cell"),
        (["--maze", "2"], "--maze SIZE must be at least 3"),
        (["--maze", "-5"], "--maze SIZE must be at least 3, got -5"),
        (["--random-blocks", "2"], "--random-blocks SIZE must be at least 3"),
        (["--maze", "15", "--seed", "-1"], "--seed must be >= 0, got -1"),
        (["--random-blocks", "32", "--density", "1.5"], "--density must be in [0, 0.9]"),
        (["--maze", "15", "--method", "foo"], "--method must be 'auto' or one of"),
        # options that have no effect on this map source or output
        (["--maze", "15", "--threshold", "0.3"], "--threshold is for --map only"),
        (["--maze", "15", "--density", "0.1"], "--density is for --random-blocks only"),
        (["--random-blocks", "15", "--maze-kind", "dfs"], "--maze-kind is for --maze only"),
        (["--random-blocks", "15", "--corridor", "2"], "--corridor is for --maze only"),
        (["--maze", "15", "--maze-kind", "serpentine", "--seed", "3"],
         "--seed has no effect on a serpentine maze"),
        (["--maze", "15", "--field", "streamplot"], "--field is for the --out figure only"),
        (["--maze", "15", "--out", "plan.txt"], "--out: the extension of plan.txt names no"),
        (["--maze", "15", "--rtol", "2"], "--rtol"),
        (["--maze", "15", "--json", "no/such/dir/x.json"], "does not exist"),
        # 10^10 cells: refused at once, before the maze generator would run for minutes
        (["--maze", "100000"], "more than this machine's memory"),
        (["--random-blocks", "100000"], "more than this machine's memory"),
    ],
    ids=["start-obstacle", "goal-range", "start-negative", "missing-file", "same-cell",
         "tiny-maze", "negative-maze", "tiny-blocks", "negative-seed", "density-range",
         "unknown-method", "threshold-without-map", "density-without-blocks",
         "maze-kind-with-blocks", "corridor-with-blocks", "seed-of-serpentine",
         "field-without-out", "out-extension", "bad-rtol", "bad-json-dir", "huge-maze",
         "huge-blocks"],
)
def test_plan_reports_clear_errors(capsys, monkeypatch, argv, fragment):
    import planners

    def solve(*args, **kwargs):
        raise AssertionError("solved before the options were checked")

    monkeypatch.setattr(planners, "solve_activity", solve)
    assert main(["plan", *argv]) == 2
    assert fragment in capsys.readouterr().err


def test_map_options_are_checked_for_a_png_map(tmp_path, capsys):
    image = tmp_path / "room.png"
    _write_png(image, np.zeros((8, 8), dtype=bool))
    cases = [
        (["--threshold", "2"], "--threshold must be in (0, 1), got 2.0"),
        (["--seed", "1"], "--seed has no effect on a --map image"),
    ]
    for argv, fragment in cases:
        assert main(["plan", "--map", str(image), *argv]) == 2
        assert fragment in capsys.readouterr().err


@pytest.mark.parametrize(
    ("start", "goal", "fragment"),
    [
        (None, None, "the map (1 x 1) has a single free cell, (0, 0): a plan needs two"),
        (None, (0, 0), "--goal 0 0 is the first free cell, the default of --start"),
        ((0, 0), None, "--start 0 0 is the last free cell, the default of --goal"),
    ],
    ids=["both-defaulted", "start-defaulted", "goal-defaulted"],
)
def test_a_map_with_one_free_cell_is_named_as_such(tmp_path, capsys, start, goal, fragment):
    image = tmp_path / "tiny.png"
    _write_png(image, np.zeros((1, 1), dtype=bool))
    argv = ["plan", "--map", str(image)]
    argv += ["--start", *map(str, start)] if start else []
    argv += ["--goal", *map(str, goal)] if goal else []
    assert main(argv) == 2
    assert fragment in capsys.readouterr().err


def test_json_dash_is_standard_output(tmp_path, capsys, monkeypatch):
    # as in pda-net reproduce and evaluate: stdout is exactly the JSON, the report goes to
    # stderr, and no file named "-" appears
    monkeypatch.chdir(tmp_path)
    assert main(["plan", "--maze", "21", "--seed", "7", "--start", "1", "1", "--goal", "19",
                 "19", "--json", "-", "--out", "plan.png"]) == 0
    captured = capsys.readouterr()
    _check_plan(json.loads(captured.out), dfs_maze(21, seed=7), (1, 1), (19, 19))
    assert "harmonic path length" in captured.err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.png"]


def test_a_stuck_descent_names_its_cell_once(tmp_path, capsys):
    # --boundary dirichlet in a serpentine: the map is flat to round-off far from the goal,
    # so the descent stops (exit 1, see the module docstring)
    from planners import serpentine_maze

    code, report = _plan(tmp_path, "--maze", "20", "--maze-kind", "serpentine", "--corridor",
                         "2", "--boundary", "dirichlet")
    assert code == 1 and report["reachable"] and report["path"] == []
    capsys.readouterr()
    assert main(["plan", "--maze", "20", "--maze-kind", "serpentine", "--corridor", "2",
                 "--boundary", "dirichlet"]) == 1
    captured = capsys.readouterr()
    text = captured.out + captured.err
    assert text.count("no strictly lower free neighbour") == 1
    assert "node" not in text
    match = re.search(r"stopped at cell \((\d+), (\d+)\)", captured.err)
    # the library's own descent stops at that cell (its flat index in row-major order)
    from planners import descent_path, solve_activity

    blocked = serpentine_maze(20, corridor=2, wall=2)
    free = np.argwhere(~blocked)
    graph = GridGraph(blocked.shape)
    start, goal = graph.index(free[0]), graph.index(free[-1])
    result = solve_activity(graph, start, goal, blocked, boundary="dirichlet", rtol=1e-8)
    path = descent_path(graph, result, start)
    assert path.status == "stuck"
    assert (int(match[1]), int(match[2])) == np.unravel_index(path.nodes[-1], blocked.shape)


def test_plan_reports_unreadable_and_empty_maps_clearly(tmp_path, capsys):
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    text = tmp_path / "notes.png"
    text.write_text("not an image")
    black = tmp_path / "black.png"
    _write_png(black, np.ones((6, 7), dtype=bool))
    cases = [
        (empty, "not an image Pillow can read"),
        (text, "not an image Pillow can read"),
        (tmp_path, "is a directory"),
        (black, "no free cell"),
    ]
    for path, fragment in cases:
        assert main(["plan", "--map", str(path)]) == 2, path
        err = capsys.readouterr().err
        assert fragment in err and "Traceback" not in err, err


def test_plan_memory_check_counts_the_widened_maze(capsys):
    # 2001^2 cells, each widened 100 times: 4 * 10^10 cells, refused before generating
    assert main(["plan", "--maze", "2001", "--corridor", "100"]) == 2
    assert "more than this machine's memory" in capsys.readouterr().err
    assert main(["plan", "--maze", "15", "--corridor", "0"]) == 2
    assert "--corridor must be at least 1" in capsys.readouterr().err


def test_plan_needs_exactly_one_map_source(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["plan", "--maze", "9", "--random-blocks", "9"])
    assert stop.value.code == 2
    with pytest.raises(SystemExit):
        main(["plan"])


def test_replanning_animation_writes_every_frame(tmp_path):
    from PIL import Image

    from planners import GridGraph as Grid
    from planners import animate_replanning, descent_path, solve_activity

    graph = Grid((6, 8))
    frames = []
    for k in range(3):
        blocked = np.zeros(graph.n_nodes, dtype=bool)
        blocked[graph.index(np.array([k + 1, 4]))] = True
        result = solve_activity(graph, 0, graph.n_nodes - 1, blocked, method="direct")
        frames.append({"activity": result.activity, "blocked": blocked,
                       "reached": result.reached, "path": descent_path(graph, result),
                       "plant": graph.positions[0], "goal": graph.positions[-1],
                       "text": f"frame {k}"})
    gif = animate_replanning(graph, frames, tmp_path / "a.gif", fps=5)
    with Image.open(gif) as image:
        assert image.format == "GIF" and image.n_frames == 3


def test_serpentine_plan_is_the_one_corridor(tmp_path):
    from planners import serpentine_maze

    code, report = _plan(tmp_path, "--maze", "15", "--maze-kind", "serpentine")
    blocked = serpentine_maze(15)
    free = np.argwhere(~blocked)
    _check_plan(report, blocked, tuple(free[0]), tuple(free[-1]))
    assert code == 0 and report["path_length"] == report["shortest_length"]


def test_long_paths_skip_the_streamline_in_the_figure(tmp_path, monkeypatch, capsys):
    # the figure leaves the streamline out of paths longer than STREAMLINE_MAX_CELLS (a
    # bound on the figure's time for huge maps) and says so; shorter ones get it
    from pda_net.cli import _plan

    monkeypatch.setattr(_plan, "STREAMLINE_MAX_CELLS", 10)
    fig = tmp_path / "plan.png"
    assert main(["plan", "--maze", "15", "--seed", "1", "--out", str(fig)]) == 0
    assert fig.stat().st_size > 0
    assert "no streamline for a path of" in capsys.readouterr().out
    monkeypatch.undo()
    assert main(["plan", "--maze", "15", "--seed", "1", "--out", str(fig)]) == 0
    assert "no streamline" not in capsys.readouterr().out
