"""The compiled streamline integrator against its Python twin.

``planners.streamline`` runs on grids as one call of
:func:`planners._streamline_kernels.streamline_kernel`; ``_streamline_reference`` runs the
same algorithm one Python step at a time. Both evaluate the same IEEE operations in the same
order (norms summed in axis order in both, the interpolation repeated operation for operation,
no ``fastmath``, so LLVM neither reassociates nor fuses multiply-adds), and every operation is
correctly rounded, so the points are compared for *exact* equality: a difference in the last
bit would mean the two walk different algorithms, and could flip a wall test or a slide choice
and send the paths apart.
"""

import subprocess
import sys
import textwrap
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

import planners._paths as paths_module
from planners import (
    GridGraph,
    dfs_maze,
    random_blocks,
    serpentine_maze,
    solve_activity,
    speed_field,
    streamline,
)
from planners._paths import _streamline_reference, _wrapped
from planners._streamline_kernels import _wrapped as _wrapped_compiled

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _plan(blocked, start, goal, boundary="neumann", **grid):
    graph = GridGraph(blocked.shape, **grid)
    s, t = graph.index(np.array(start)), graph.index(np.array(goal))
    result = solve_activity(graph, s, t, blocked, method="direct", boundary=boundary)
    return graph, s, t, result


def _both(field, start, **options):
    """(reference, compiled) streamlines, checking that they are the same path."""
    reference = _streamline_reference(field, start, **options)
    compiled = streamline(field, start, **options)
    assert compiled.status == reference.status
    assert compiled.message == reference.message
    assert compiled.info == reference.info
    assert compiled.positions.shape == reference.positions.shape
    # exact: the same correctly rounded operations in the same order (module docstring)
    np.testing.assert_array_equal(compiled.positions, reference.positions)
    assert compiled.length == reference.length
    return reference, compiled


def _ends(blocked):
    free = np.argwhere(~blocked)
    return tuple(free[0]), tuple(free[-1])


def _room_3d():
    blocked = np.zeros((6, 7, 8), dtype=bool)
    blocked[2:4, :5, 3] = True  # a plate with a gap to go round
    return blocked


CASES = {
    "room-2d": (np.zeros((9, 15), dtype=bool), ((4, 1), (4, 13)), {}),
    "room-2d-off-axis": (np.zeros((9, 15), dtype=bool), ((1, 1), (7, 12)), {}),
    "serpentine-corridor1": (serpentine_maze(11, corridor=1), None, {}),
    "serpentine-corridor3": (serpentine_maze(18, corridor=3, wall=3), None, {}),
    "dfs-maze": (dfs_maze(15, seed=4), ((1, 1), (13, 13)), {}),
    "blocks": (random_blocks(18, 0.3, seed=2, keep_free=[(0, 0), (17, 17)]),
               ((0, 0), (17, 17)), {}),
    "room-dirichlet": (np.pad(np.ones((3, 3), dtype=bool), ((3, 3), (6, 6))),
                       ((1, 1), (7, 13)), {"boundary": "dirichlet"}),
    "anisotropic-shifted": (dfs_maze(11, seed=1), ((1, 1), (9, 9)),
                            {"spacing": (0.5, 2.0), "origin": (3.0, -7.0)}),
    "periodic-seam": (np.zeros((3, 12), dtype=bool), ((1, 1), (1, 10)),
                      {"periodic": (False, True)}),
    "periodic-both-blocks": (random_blocks((9, 10), 0.25, seed=5, keep_free=[(0, 0), (4, 5)]),
                             ((0, 0), (4, 5)), {"periodic": (True, True)}),
    "room-3d": (_room_3d(), ((0, 0, 0), (5, 0, 7)), {}),
    "blocks-3d-periodic": (random_blocks((6, 7, 8), 0.2, block_size=(1, 3), seed=3,
                                         keep_free=[(0, 0, 0), (3, 6, 4)]),
                           ((0, 0, 0), (3, 6, 4)), {"periodic": (True, False, True)}),
}


@pytest.mark.parametrize("name", list(CASES))
def test_kernel_walks_the_reference_path_from_the_plant(name):
    blocked, ends, grid = CASES[name]
    start, goal = ends or _ends(blocked)
    grid = dict(grid)
    boundary = grid.pop("boundary", "neumann")
    graph, s, _, result = _plan(blocked, start, goal, boundary, **grid)
    assert result.reachable
    reference, _ = _both(speed_field(graph, result), graph.positions[s], result=result)
    if boundary == "neumann":
        # (a Neumann map's flow leads to the goal; a Dirichlet one runs into the clamped
        # obstacles, where the streamline pins: compared, but it need not arrive)
        assert reference.reached, reference.message


@pytest.mark.parametrize("name", ["periodic-seam", "periodic-both-blocks", "blocks-3d-periodic"])
def test_both_keep_positions_in_the_periodic_range(name):
    blocked, (start, goal), grid = CASES[name]
    graph, s, _, result = _plan(blocked, start, goal, **grid)
    low = graph.origin - 0.5 * graph.spacing
    period = graph.spacing * np.asarray(graph.shape)
    periodic = np.asarray(graph.periodic)
    # from the plant, and from the same point given a period too high on every periodic axis
    for q in (graph.positions[s], graph.positions[s] + np.where(periodic, period, 0.0)):
        for line in _both(speed_field(graph, result), q, result=result):
            assert line.reached, line.message
            inside = (line.positions >= low) & (line.positions < low + period)
            assert inside[:, periodic].all()


def _old_wrap(x, low, period):
    """The wrap of 48b1b24 (a period added or subtracted at a time) and its count of steps."""
    top, steps = low + period, 0
    while x < low:
        x, steps = x + period, steps + 1
    while x >= top:
        x, steps = x - period, steps + 1
    return x, steps


@settings(max_examples=300, deadline=None)
@given(
    low=st.floats(-1e3, 1e3),
    period=st.floats(0.5, 100.0),
    x=st.one_of(st.floats(-3.0, 3.0), st.floats(-1e25, 1e25), st.floats(-1e300, 1e300)),
    scaled=st.booleans(),
)
def test_wrap_is_congruent_in_range_and_equal_in_both(low, period, x, scaled):
    # x in periods from low (-3..3) or absolute and far out (to 1e300, where the old loop of
    # additions never ended: 1e20 - 30 == 1e20)
    x = low + x * period if scaled else x
    assume(np.isfinite(x))
    wrapped = _wrapped(x, low, period)
    assert wrapped == _wrapped_compiled(x, low, period)  # bit for bit (== on floats)
    assert low <= wrapped < low + period
    # congruent to x modulo the period (exact rationals), up to the rounding of a difference
    # below two periods and of low + r
    turns = (Fraction(x) - Fraction(wrapped)) / Fraction(period)
    error = abs(turns - round(turns)) * Fraction(period)
    assert error <= 4 * np.finfo(float).eps * (abs(low) + 2 * period)
    if low - 2 * period <= x < low + 3 * period:
        old, steps = _old_wrap(x, low, period)
        if steps <= 1 and low <= old < low + period:  # in range or one step away: as before
            assert wrapped == old


_FAR = textwrap.dedent("""
    import numpy as np
    from planners import GridGraph, solve_activity, speed_field, streamline
    from planners._paths import _streamline_reference

    blocked = np.zeros((10, 30), dtype=bool)
    graph = GridGraph(blocked.shape, periodic=(False, True))
    s, t = graph.index(np.array([5, 1])), graph.index(np.array([5, 28]))
    result = solve_activity(graph, s, t, blocked, method="direct")
    field = speed_field(graph, result)
    runs = {"far-start": ((5.0, 1e20), {}),
            "huge-step": (graph.positions[s], {"step": 1e20, "goal_radius": 0.5})}
    for name, (start, options) in runs.items():
        lines = [f(field, start, result=result, **options)
                 for f in (_streamline_reference, streamline)]
        for line in lines:
            columns = line.positions[:, 1]
            assert np.all((columns >= -0.5) & (columns < 29.5)), (name, columns)
        assert lines[0].status == lines[1].status and lines[0].length == lines[1].length
        np.testing.assert_array_equal(lines[0].positions, lines[1].positions)
        print(name, lines[0].status, lines[0].positions[0].tolist(), lines[0].length)
""")


def test_far_start_and_huge_step_finish_in_both():
    # in a child process with a time limit: the old wrap looped for ever on these (and in the
    # compiled kernel no signal can stop it); the limit guards against a hang, it times nothing.
    # Warnings are errors: NumPy's cast of a cell index >= 2**63 warns.
    run = subprocess.run([sys.executable, "-W", "error::RuntimeWarning", "-c", _FAR],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    lines = dict(line.split(" ", 1) for line in run.stdout.splitlines())
    # 1e20 is 10 modulo 30: the start is wrapped to column 10 exactly, and the goal reached
    assert lines["far-start"].startswith("reached [5.0, 10.0]")
    assert lines["huge-step"].startswith("max_length [5.0, 1.0]")  # one move ends the length


def test_kernel_grows_its_point_buffer():
    # the buffer starts at 4096 rows and doubles: a path of more points than that (469 cells
    # of corridor at a tenth of a cell per step)
    blocked = serpentine_maze(31, corridor=1)
    graph, s, _, result = _plan(blocked, *_ends(blocked))
    reference, _ = _both(speed_field(graph, result), graph.positions[s], result=result,
                         step=0.1)
    assert reference.reached and len(reference.positions) > 4096


def _many_starts(graph, result, rng, with_result):
    """Both integrators from an off-node start in every live cell; the counters summed."""
    field = speed_field(graph, result)
    totals = {"slides": 0, "descent_hops": 0}
    statuses = set()
    for node in np.flatnonzero(result.reached):
        q = graph.positions[node] + rng.uniform(-0.45, 0.45, graph.dim) * graph.spacing
        # max_length: over twice the longest descent path of the map (23), which keeps the
        # streamlines that circle without arriving (no hops without a result) short
        reference, _ = _both(field, q, result=result if with_result else None,
                             max_length=60.0)
        statuses.add(reference.message.split(" at")[0].split(" after")[0])
        for key in totals:
            totals[key] += reference.info[key]
    return totals, statuses


def _corner_map():
    """A 12^2 field of blocks with many convex corners (plant and goal at opposite corners)."""
    blocked = random_blocks(12, 0.35, block_size=(1, 3), seed=np.random.default_rng(7),
                            keep_free=[(0, 0), (11, 11)])
    graph, _, _, result = _plan(blocked, (0, 0), (11, 11))
    assert result.reachable
    return graph, result


def test_slides_and_descent_hops_happen_and_agree():
    # Off-node starts next to convex corners pin the streamline: slides and hops both occur,
    # so the comparison covers them.
    graph, result = _corner_map()
    totals, _ = _many_starts(graph, result, np.random.default_rng(1), with_result=True)
    assert totals["slides"] > 0 and totals["descent_hops"] > 0


def test_without_a_result_pinned_streamlines_stop_at_walls_alike():
    # No result: no descent successors, so a pinned streamline stops ("pushes into a wall").
    graph, result = _corner_map()
    totals, statuses = _many_starts(graph, result, np.random.default_rng(2), with_result=False)
    assert totals["descent_hops"] == 0
    assert "the field pushes into a wall" in statuses and "reached the goal" in statuses


def test_a_hop_into_a_wall_is_a_collision_in_both(monkeypatch):
    # Between a node and its axis neighbour a hop stays in two free cells, so a collision
    # needs a successor that is not a neighbour: every node's successor is set to the far
    # corner (11, 0), and from some pinned starts the straight hop runs into a block.
    graph, result = _corner_map()
    corner = graph.index(np.array([11, 0]))
    monkeypatch.setattr(paths_module, "descent_successors",
                        lambda graph, *args: np.full(graph.n_nodes, corner, dtype=np.int64))
    _, statuses = _many_starts(graph, result, np.random.default_rng(3), with_result=True)
    assert "a descent hop would enter a wall" in statuses


def _pocket():
    blocked = np.ones((5, 12), dtype=bool)
    blocked[2, :] = False
    blocked[1:4, 8:11] = False
    blocked[1:4, 7] = True
    blocked[2, 7] = False
    return blocked


@pytest.mark.parametrize(
    ("blocked", "ends", "start", "options", "status", "fragment"),
    [
        (np.c_[np.zeros((7, 4), bool), np.ones((7, 1), bool), np.zeros((7, 4), bool)],
         ((3, 0), (3, 8)), (3, 0), {}, "unreachable", "different components"),
        (_pocket(), ((2, 0), (2, 6)), (3, 10), {}, "stalled", "the field vanishes"),
        (np.zeros((9, 15), bool), ((4, 1), (4, 13)), (4, 1), {"stall_tolerance": 2.0},
         "stalled", "the field vanishes"),
        (serpentine_maze(11, corridor=1), None, None, {"max_length": 12.3}, "max_length",
         "no goal within arc length 12.3"),
        # on the symmetry axis the steps of 0.7 pass within half a step of the goal
        (np.zeros((9, 15), bool), ((4, 1), (4, 13)), (4, 1),
         {"step": 0.7, "goal_radius": 0.35}, "reached", "reached the goal"),
    ],
    ids=["unreachable", "stalled-pocket", "stalled-tolerance", "max-length", "coarse-step"],
)
def test_stops_agree(blocked, ends, start, options, status, fragment):
    start_cell, goal_cell = ends or _ends(blocked)
    graph, s, t, result = _plan(blocked, start_cell, goal_cell)
    q = graph.positions[s if start is None else graph.index(np.array(start))]
    field = speed_field(graph, result, goal=None if result.reachable else t)
    reference, _ = _both(field, q, result=result, **options)
    assert reference.status == status and fragment in reference.message


def test_explicit_goal_and_no_result():
    blocked = dfs_maze(11, seed=3)
    graph, s, t, result = _plan(blocked, (1, 1), (9, 9))
    field = speed_field(graph, result)
    reference, _ = _both(field, graph.positions[s], goal=[t])
    assert reference.reached


def test_grids_dispatch_to_the_kernel_and_idw_fields_to_python(monkeypatch):
    calls = []
    compiled, python = paths_module._integrate_compiled, paths_module._integrate_python
    monkeypatch.setattr(paths_module, "_integrate_compiled",
                        lambda problem: calls.append("compiled") or compiled(problem))
    monkeypatch.setattr(paths_module, "_integrate_python",
                        lambda problem: calls.append("python") or python(problem))
    blocked = np.zeros((5, 9), dtype=bool)
    graph, s, _, result = _plan(blocked, (2, 0), (2, 8))
    for interpolation in ("multilinear", "idw"):
        field = speed_field(graph, result, interpolation=interpolation)
        assert streamline(field, graph.positions[s], result=result).reached
    assert calls == ["compiled", "python"]


@st.composite
def obstacle_problems(draw):
    dim = draw(st.sampled_from([2, 2, 3]))
    sizes = st.integers(3, 10) if dim == 2 else st.integers(3, 5)
    shape = tuple(draw(sizes) for _ in range(dim))
    periodic = tuple(draw(st.booleans()) for _ in range(dim))
    spacing = tuple(draw(st.sampled_from([0.5, 1.0, 1.5])) for _ in range(dim))
    blocked = random_blocks(shape, draw(st.floats(0.0, 0.5)), block_size=(1, 3),
                            seed=draw(st.integers(0, 2**32 - 1)))
    free = np.argwhere(~blocked)
    assume(len(free) >= 2)
    ends = draw(st.lists(st.integers(0, len(free) - 1), min_size=2, max_size=2, unique=True))
    offset = np.array(draw(st.lists(st.floats(-0.45, 0.45), min_size=dim, max_size=dim)))
    with_result = draw(st.booleans())
    return blocked, free[ends[0]], free[ends[1]], periodic, spacing, offset, with_result


@SETTINGS
@given(obstacle_problems())
def test_kernel_equals_reference_on_random_obstacle_fields(problem):
    blocked, start, goal, periodic, spacing, offset, with_result = problem
    graph, s, _, result = _plan(blocked, start, goal, periodic=periodic, spacing=spacing)
    assume(result.reachable)
    q = graph.positions[s] + offset * graph.spacing
    reference, _ = _both(speed_field(graph, result), q, result=result if with_result else None)
    event(f"{graph.dim}-D {reference.status}")  # --hypothesis-show-statistics: the coverage
    event(f"slides {reference.info['slides'] > 0}, hops {reference.info['descent_hops'] > 0}")
