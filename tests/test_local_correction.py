"""The local first guess of a re-plan after a plant or goal move (planners._local_correction):
the box solve against the full Laplacian, the same maps with and without it, and the
corridor physics that makes it pay."""


import numpy as np
import pytest
import scipy.sparse.linalg as spla

from planners import GridGraph, OnlinePlanner, random_blocks, serpentine_maze, solve_activity
from planners import _local_correction as lc


def planner_for(blocked, source, sink, local=True, rtol=1e-10, periodic=False):
    graph = GridGraph(blocked.shape, periodic=periodic)
    planner = OnlinePlanner(graph, method="multigrid", rtol=rtol, local_correction=local)
    planner.set_blocked(blocked)
    planner.set_source(graph.index(source))
    planner.set_sink(graph.index(sink))
    planner.update()
    return graph, planner


def plant_move(blocked, plant, step, goal, rtol=1e-8):
    """A planner converged with the plant at ``plant`` (rtol), the nodes (s, s2, t), the
    moved cells sorted with their right-hand-side change, and the right-hand side after."""
    graph, planner = planner_for(blocked, plant, goal, rtol=rtol)
    s, s2, t = (graph.index(np.array(c)) for c in (plant, step, goal))
    changed = np.sort(np.array([s, s2]))
    rhs = np.zeros(graph.n_nodes)
    rhs[s2], rhs[t] = 1.0, -1.0
    return graph, planner, (s, s2, t), changed, np.where(changed == s2, 1.0, -1.0), rhs


def corridor_case(n=200):
    """A serpentine maze (corridors of 8 between walls of 2) and a plant mid-corridor."""
    blocked = serpentine_maze(n, corridor=8, wall=2)
    free = np.argwhere(~blocked)
    plant = tuple(free[np.argmin(np.linalg.norm(free - [n // 2, 60], axis=1))])
    step = (plant[0] + 1, plant[1]) if not blocked[plant[0] + 1, plant[1]] else (plant[0] - 1,
                                                                                 plant[1])
    return blocked, plant, step, tuple(free[-1])


@pytest.mark.parametrize("radius", [3, 8])
def test_box_solve_equals_the_full_laplacian_restricted_to_the_box(radius):
    rng = np.random.default_rng(1)
    blocked = random_blocks(48, 0.2, block_size=(2, 5), seed=2, keep_free=[(0, 0), (47, 47)],
                            margin=2)
    graph, planner = planner_for(blocked, (0, 0), (47, 47))
    problem_op = planner._solver.operator
    free = np.flatnonzero(problem_op.unknown)
    changed = np.sort(rng.choice(free, 2, replace=False))
    delta = np.array([1.0, -1.0])
    coords = np.array(np.unravel_index(changed, blocked.shape))
    lo = np.maximum(coords.min(axis=1) - radius, 0)
    hi = np.minimum(coords.max(axis=1) + radius + 1, blocked.shape)
    cells, got, *_ = lc._solve_box(graph, problem_op, changed, delta, lo, hi)
    # the slow twin: the Neumann Laplacian of the free cells, rows and columns of the box's
    # free cells (zero outside the box), the right-hand side at the changed cells
    laplacian = graph.laplacian(~problem_op.unknown).tocsr()
    box = np.zeros(blocked.shape, dtype=bool)
    box[lo[0]:hi[0], lo[1]:hi[1]] = True
    expect_cells = np.flatnonzero(box.reshape(-1) & problem_op.unknown)
    rhs = np.zeros(graph.n_nodes)
    rhs[changed] = delta
    a = laplacian[expect_cells][:, expect_cells].tocsc()
    expect = spla.spsolve(a, rhs[expect_cells])
    np.testing.assert_array_equal(cells, expect_cells)
    np.testing.assert_allclose(got, expect, rtol=1e-10, atol=1e-12 * np.abs(expect).max())


@pytest.mark.parametrize("what", ["plant", "goal"])
def test_a_corridor_move_is_captured_by_the_box(what):
    """Along a corridor the map's change dies out exponentially (transverse modes), so the
    box solve leaves almost nothing for the global solve: it must save at least two of the
    warm solve's iterations, and the map must be the same."""
    blocked, here, step, far = corridor_case()
    # the mover (plant or goal) starts mid-corridor at ``here``; the other end is far away
    source, sink = (here, far) if what == "plant" else (far, here)
    runs = {}
    for local in (False, True):
        graph, planner = planner_for(blocked, source, sink, local=local)
        if what == "plant":
            planner.set_source(graph.index(step))
        else:
            planner.set_sink(graph.index(step))
        runs[local] = planner.update()
    assert runs[True].info["local_cells"] > 0 and runs[False].info["local_cells"] == 0
    assert runs[True].iterations <= runs[False].iterations - 2
    source, sink = (step, far) if what == "plant" else (far, step)
    graph = GridGraph(blocked.shape)
    fresh = solve_activity(graph, graph.index(source), graph.index(sink), blocked,
                           method="direct")
    for result in runs.values():
        assert result.status == "converged"
        assert np.abs(result.activity - fresh.activity).max() < 1e-6 * np.ptp(fresh.activity)


def test_open_space_move_gives_the_same_map():
    """In open space the change falls off like 1/r and no box captures it; the correction is
    then a near-field guess, and the solve that follows still reaches the same map."""
    blocked = np.zeros((120, 120), dtype=bool)
    results = []
    for local in (False, True):
        graph, planner = planner_for(blocked, (60, 40), (100, 100), local=local)
        planner.set_source(graph.index((61, 40)))
        results.append(planner.update())
    assert results[1].info["local_cells"] > 0
    assert results[0].status == results[1].status == "converged"
    scale = np.ptp(results[0].activity)
    assert np.abs(results[0].activity - results[1].activity).max() < 1e-7 * scale


def test_an_obstacle_change_with_a_plant_move_is_guessed_at_both_and_dirichlet_walls_not():
    # the operator changes (a wall cell between two dead-end corridors opens) while the
    # plant moves across its corridor, ~100 cells away: the obstacle move's guess is solved
    # in the balls of free space around both places (planners._local_ball), where a box
    # around both would be far over its size cap; both changes die out within their
    # corridors, so no iteration is left, and the map is a direct solve's
    blocked, plant, step, goal = corridor_case()
    graph, planner = planner_for(blocked, plant, goal)
    moved = blocked.copy()
    moved[tuple(np.argwhere(blocked)[0])] = False
    planner.set_blocked(moved)
    planner.set_source(graph.index(step))
    result = planner.update()
    assert result.info["local_cells"] > 0 and result.iterations == 0
    fresh = solve_activity(graph, graph.index(step), graph.index(goal), moved, method="direct")
    assert np.abs(result.activity - fresh.activity).max() < 1e-7 * np.ptp(fresh.activity)
    dirichlet = OnlinePlanner(graph, method="multigrid", boundary="dirichlet")
    dirichlet.set_blocked(blocked)
    dirichlet.set_source(graph.index(plant))
    dirichlet.set_sink(graph.index(goal))
    dirichlet.update()
    dirichlet.set_source(graph.index(step))
    assert dirichlet.update().info["local_cells"] == 0


def test_a_box_holding_the_whole_region_is_not_solved():
    """There the local problem is the whole pure-Neumann one: singular, so it is skipped."""
    blocked = np.zeros((12, 12), dtype=bool)
    graph, planner = planner_for(blocked, (5, 5), (11, 11))
    planner.set_source(graph.index((6, 5)))
    result = planner.update()
    assert result.info["local_cells"] == 0 and result.status == "converged"


def test_periodic_axes_and_3d_give_the_same_map():
    """Edges that wrap around are left out of the box (a first guess only): the map is still
    the cold solve's."""
    rng = np.random.default_rng(5)
    for shape, periodic in (((64, 64), (False, True)), ((24, 24, 24), False)):
        blocked = rng.random(shape) < 0.15
        free = np.argwhere(~blocked)
        plant, goal = tuple(free[len(free) // 2]), tuple(free[-1])
        graph, planner = planner_for(blocked, plant, goal, periodic=periodic)
        step = list(plant)
        step[1] = (step[1] + 1) % shape[1]
        if blocked[tuple(step)]:
            continue
        planner.set_source(graph.index(tuple(step)))
        result = planner.update()
        fresh = solve_activity(graph, graph.index(tuple(step)), graph.index(goal), blocked,
                               method="direct")
        assert result.status == "converged"
        reached = fresh.reached
        diff = result.activity[reached] - fresh.activity[reached]
        assert np.ptp(diff) < 1e-6 * np.ptp(fresh.activity[reached])


def test_the_next_move_starts_from_the_box_the_last_one_ended_with(monkeypatch):
    """The geometry around a moving plant changes slowly: after the first move has grown its
    box, the next moves solve one box each (in a corridor and in open space alike), and a
    plant moving back and forth factors no box again (the factors are kept)."""
    solved, factored = [], []
    real_solve, real_factor = lc._solve_box, lc._factor_box
    monkeypatch.setattr(lc, "_solve_box",
                        lambda *a: solved.append(a[5] - a[4]) or real_solve(*a))
    monkeypatch.setattr(lc, "_factor_box",
                        lambda *a: factored.append(a[3] - a[2]) or real_factor(*a))
    cases = {"corridor": corridor_case(320),  # large enough for a box to grow past 16 cells
             "open": (np.zeros((160, 160), bool), (80, 50), (81, 50), (150, 150))}
    for name, (blocked, plant, step, goal) in cases.items():
        graph, planner = planner_for(blocked, plant, goal)
        for k in range(4):
            solved.clear()
            factored.clear()
            planner.set_source(graph.index(step if k % 2 == 0 else plant))
            result = planner.update()
            assert result.status == "converged" and result.info["local_cells"] > 0
            if k > 0:
                assert len(solved) == 1, f"{name}: move {k} solved {len(solved)} boxes"
            if k > 1:  # the box of move 1 (back to the plant's cell) is the box of move 0
                assert not factored, f"{name}: move {k} factored {len(factored)} boxes"
        if name == "corridor":
            assert planner._local_hint[0] > lc.LOCAL_RADIUS[2]  # the box did grow on move 0


def test_a_cached_factor_gives_the_same_first_guess_and_an_obstacle_move_drops_it():
    blocked, plant, step, goal = corridor_case()
    graph, planner = planner_for(blocked, plant, goal)
    op = planner._solver.operator
    changed = np.array(sorted([graph.index(plant), graph.index(step)]))
    delta = np.array([1.0, -1.0]) if changed[0] == graph.index(step) else np.array([-1.0, 1.0])
    factors = lc.BoxFactors().for_operator("op")
    guesses = []
    for cache in (None, factors, factors):
        x0 = np.zeros(graph.n_nodes)
        lc.local_correction(graph, op, x0, changed, delta, radius=8, factors=cache)
        guesses.append(x0)
    assert factors.hits >= 1 and factors.misses >= 1
    np.testing.assert_array_equal(guesses[1], guesses[0])
    np.testing.assert_array_equal(guesses[2], guesses[0])
    # in the planner: an obstacle move is a new operator, whose boxes are factored afresh
    planner.set_source(graph.index(step))
    planner.update()
    misses = planner._box_factors.misses
    moved = blocked.copy()
    moved[tuple(np.argwhere(blocked)[0])] = False
    planner.set_blocked(moved)
    planner.update()
    planner.set_source(graph.index(plant))
    result = planner.update()
    assert result.info["local_cells"] > 0 and planner._box_factors.misses > misses
    fresh = solve_activity(graph, graph.index(plant), graph.index(goal), moved, method="direct")
    assert np.abs(result.activity - fresh.activity).max() < 1e-6 * np.ptp(fresh.activity)


def test_box_factors_keep_the_most_recent_boxes_of_one_operator():
    factors = lc.BoxFactors(capacity=2).for_operator(1)
    built = []
    for box in ("a", "b", "a", "c", "b"):
        factors.get(box, lambda box=box: built.append(box) or box.upper())
    assert built == ["a", "b", "c", "b"]  # "a" was used last before "c": "b" went first
    assert factors.get("c", lambda: "new") == "C" and factors.hits == 2
    assert factors.for_operator(2).get("c", lambda: "new") == "new"  # another operator
    for bad in (0, 1.5, None):
        with pytest.raises(ValueError, match="capacity"):
            lc.BoxFactors(capacity=bad)


@pytest.mark.parametrize("radius", [1, 4, 16, 64])
def test_box_bounds_reach_past_the_cells_and_repeat_along_a_path(radius):
    shape = np.array([4000, 3000])
    rng = np.random.default_rng(radius)
    sizes = set()
    for _ in range(200):
        a = rng.integers(200, 2800, size=2)
        coords = np.stack([a, a + rng.integers(-1, 2, size=2)], axis=1)
        lo, hi = lc.box_bounds(coords, radius, shape)
        margin = radius - radius // 8
        assert np.all(lo <= coords.min(axis=1) - margin)
        assert np.all(hi >= coords.max(axis=1) + margin + 1)
        sizes.add(tuple(hi - lo) if np.all(coords[:, 0] == coords[:, 1]) else None)
    assert len(sizes - {None}) == 1  # one size, wherever the box lies
    # a plant stepping along an axis keeps its box for about radius // 4 moves
    path = [np.array([[1000 + k, 1001 + k], [500, 500]]) for k in range(64)]
    boxes = {tuple(map(tuple, lc.box_bounds(c, radius, shape))) for c in path}
    assert len(boxes) <= 64 // max(radius // 4, 1) + 1
    # clipped to the grid
    lo, hi = lc.box_bounds(np.array([[0], [2999]]), radius, shape)
    assert lo[0] == 0 and hi[1] == 3000


def corridor_walk_case(n=420):
    """The corridor case with the plant stepping along the corridor (axis 1) instead."""
    blocked, plant, _, goal = corridor_case(n)
    step = (plant[0], plant[1] + 1)
    assert not blocked[step]
    return blocked, plant, step, goal


def test_a_move_along_a_corridor_shifts_the_map_behind_the_plant_by_one_cells_drop():
    """Along a corridor w cells wide a one-cell plant move shifts everything behind the plant
    by the potential drop of one cell of corridor, 1 / (g w) (the unit current no longer
    crosses it), and leaves the rest as it was. The zero-outside box cannot hold the shift
    (it leaves a residual ~ 1 / L on its faces); the pieces' constants must be exactly that
    drop or 0, after which the residual left is what the corridor's transverse modes leave
    at the box's faces, exp(-pi R / w) ~ 1e-10 at R ~ 56."""
    blocked, plant, step, goal = corridor_walk_case()
    width = 8  # corridor_case's serpentine_maze(corridor=8); conductance 1
    graph, planner, (s, s2, t), changed, delta, rhs = plant_move(blocked, plant, step, goal)
    old = solve_activity(graph, s, t, blocked, method="direct", rtol=1e-13)
    op = planner._solver.operator
    laplacian = graph.laplacian(~op.unknown).tocsr()  # the slow twin of the residual
    guesses, relative = {}, {}
    for kept in (False, True):
        factors = lc.BoxFactors().for_operator("op") if kept else None
        x = old.activity.copy()
        guess = lc.local_correction(graph, op, x, changed, delta, radius=64, factors=factors)
        assert guess.cells > 0 and (guess.shifted > 0) == kept
        guesses[kept] = x
        relative[kept] = np.linalg.norm(np.where(op.unknown, rhs - laplacian @ x, 0.0)) / np.sqrt(2)
    assert relative[False] > 1e-4 and relative[True] < 1e-8, relative
    inside = np.zeros(graph.n_nodes, dtype=bool)
    inside[box_cells(graph, op, changed, 64)] = True
    change = guesses[True] - guesses[False]
    values = np.unique(np.round(change[op.unknown & ~inside], 9))
    assert set(np.abs(values)) <= {0.0, 1.0 / width} and values.size >= 2, values
    # in the planner: the move needs no CG iteration, and the map is the cold solve's
    planner.set_source(s2)
    result = planner.update()
    assert result.info["local_shifted"] > 0 and result.iterations == 0
    fresh = solve_activity(graph, s2, t, blocked, method="direct")
    assert np.abs(result.activity - fresh.activity).max() < 1e-6 * np.ptp(fresh.activity)


def box_cells(graph, operator, changed, radius):
    coords = np.array(np.unravel_index(changed, graph.shape))
    lo, hi = lc.box_bounds(coords, radius, np.array(graph.shape))
    box = np.zeros(graph.shape, dtype=bool)
    box[tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))] = True
    return np.flatnonzero(box.reshape(-1) & operator.unknown)


@pytest.mark.parametrize("case", ["maze", "blocks"])
def test_the_pieces_residual_is_the_whole_residual_and_never_worse(case):
    """Both guesses leave a residual only on the outside cells next to the box: the norm
    BoxExits computes from the box's faces is the full residual's (slow twin: the grid
    Laplacian), the guess it returns is never worse than the zero-outside one, and the
    pieces' system (a Schur complement of a symmetric operator) is symmetric."""
    from planners._box_exits import BoxExits

    if case == "maze":
        blocked, plant, step, goal = corridor_walk_case()
        radius = 24
    else:
        blocked = random_blocks(160, 0.3, block_size=(3, 12), seed=4,
                                keep_free=[(80, 80), (80, 81), (159, 159)], margin=2)
        plant, step, goal = (80, 80), (80, 81), (159, 159)
        radius = 16
    graph, planner, (s, s2, t), changed, delta_rhs, rhs = plant_move(blocked, plant, step,
                                                                     goal)
    old = solve_activity(graph, s, t, blocked, method="direct", rtol=1e-13)
    op = planner._solver.operator
    laplacian = graph.laplacian(~op.unknown).tocsr()
    coords = np.array(np.unravel_index(changed, blocked.shape))
    lo, hi = lc.box_bounds(coords, radius, np.array(blocked.shape))
    cells, delta, _, box = lc._solve_box(graph, op, changed, delta_rhs, lo, hi)
    exits = BoxExits(graph, op.unknown, cells, box.factor)
    assert exits.n_pieces >= 1
    improved, constants, left, _ = exits.guess(delta)

    def full_residual(box_change, constants):
        x = old.activity.copy()
        x[cells] += box_change
        if constants is not None:
            exits.apply(x, constants)
        return np.linalg.norm(np.where(op.unknown, rhs - laplacian @ x, 0.0))

    zero_outside = full_residual(delta, None)
    assert abs(full_residual(improved, constants) - left) <= 1e-9 * max(left, 1.0)
    assert left <= zero_outside * (1 + 1e-12)
    if exits.n_shifted:
        system = exits._system
        np.testing.assert_allclose(system, system.T, atol=1e-12 * np.abs(system).max())
    if case == "maze":
        # the corridor's pieces are shifted; what is left comes from the lowest transverse
        # mode of the corridor (width 8, Neumann walls: decay rate pi / 8) at the faces,
        # at least radius - radius // 8 cells from the plant
        assert constants is not None and left < 0.01 * zero_outside
        assert left / np.sqrt(2) < 10 * np.exp(-np.pi * (radius - radius // 8) / 8)


def test_small_boxes_get_their_pieces_on_their_second_use_only(monkeypatch):
    """A 3-D box (radius 4, lattice step 1) changes at every step of a walking plant, and
    labelling the grid for its pieces each time would not pay in open space: pieces are made
    for such a box once a second move uses it (a plant moving back and forth). In 2-D the
    boxes (radius 16 and more) stay put for several moves: pieces at once."""
    made = []
    real = lc.BoxExits

    def counting(*args):
        made.append(1)
        return real(*args)
    monkeypatch.setattr(lc, "BoxExits", counting)
    blocked = np.zeros((40, 40, 40), dtype=bool)
    blocked[20, :30, :] = True  # a wall with a gap
    graph, planner = planner_for(blocked, (10, 20, 20), (39, 39, 39))
    path = [(10 + k, 20, 20) for k in range(1, 9)]
    for cell in path:
        planner.set_source(graph.index(cell))
        assert planner.update().status == "converged"
    assert planner._box_factors.misses >= len(path) and not made  # a new box every step
    for cell in [path[-2], path[-1], path[-2]]:  # back and forth: the boxes come again
        planner.set_source(graph.index(cell))
        assert planner.update().status == "converged"
    assert made
    blocked, plant, step, goal = corridor_walk_case()
    made.clear()
    graph, planner = planner_for(blocked, plant, goal)
    planner.set_source(graph.index(step))
    result = planner.update()
    assert made and result.info["local_shifted"] > 0


def test_a_box_with_too_many_pieces_outside_keeps_the_zero_outside_answer(monkeypatch):
    from planners import _box_exits

    blocked, plant, step, goal = corridor_walk_case()
    graph, planner, _, changed, delta_rhs, _ = plant_move(blocked, plant, step, goal)
    op = planner._solver.operator
    lo, hi = lc.box_bounds(np.array(np.unravel_index(changed, blocked.shape)), 64,
                           np.array(blocked.shape))
    cells, delta, _, box = lc._solve_box(graph, op, changed, delta_rhs, lo, hi)
    pieces = _box_exits.BoxExits(graph, op.unknown, cells, box.factor)
    assert 2 < pieces.n_pieces and pieces.n_shifted > 0
    monkeypatch.setattr(_box_exits, "MAX_PIECES", pieces.n_pieces - 2)
    capped = _box_exits.BoxExits(graph, op.unknown, cells, box.factor)
    assert capped.n_pieces == pieces.n_pieces and capped.n_shifted == 0
    guess = capped.guess(delta)
    assert guess.constants is None and guess.residual == guess.baseline > 0


def test_the_pieces_members_and_constants_match_numpy():
    # NumPy twins of the compiled passes of BoxExits: the cells of the pieces that take a
    # constant, which constant, and adding the constants to the map
    from planners import _box_exits as bx

    rng = np.random.default_rng(5)
    labels = rng.integers(0, 6, size=5000).astype(np.int32)  # 0: not outside
    for part in (labels, labels[:4999], np.sort(labels)):  # a tail; long runs of one label
        np.testing.assert_array_equal(bx.label_sizes(part, 7), np.bincount(part, minlength=8))
    index = np.array([-1, 0, -1, 1, 2, -1], dtype=np.int32)  # pieces 1, 3, 4 take one
    sizes = bx.label_sizes(labels, 5)
    for wide, count in ((False, None), (True, None), (False, int(sizes[[1, 3, 4]].sum()))):
        members, piece = bx.piece_members(labels, index, wide, count)
        expect = np.flatnonzero(index[labels] >= 0)
        np.testing.assert_array_equal(members, expect)
        np.testing.assert_array_equal(piece, index[labels[expect]])
        assert members.dtype == (np.int64 if wide else np.int32)
    x = rng.normal(size=labels.size)
    want = x.copy()
    constants = np.array([0.5, -2.0, 3.25])
    want[members] += constants[piece]
    bx.add_constants(x, members, piece, constants)
    np.testing.assert_array_equal(x, want)


@pytest.mark.parametrize("periodic", [(False, False), (True, False), (False, False, True)])
def test_outside_labels_are_the_free_cells_components(periodic):
    from planners import _box_exits as bx

    rng = np.random.default_rng(6)
    shape = (17, 13) if len(periodic) == 2 else (9, 8, 7)
    graph = GridGraph(shape, periodic=periodic)
    outside = rng.random(graph.n_nodes) < 0.5
    labels, count = bx.outside_labels(graph, outside)
    n_comp, reference = graph.connected_components(~outside)  # the slow twin: -1 blocked
    assert count == n_comp and labels.dtype == np.int32
    np.testing.assert_array_equal(labels == 0, ~outside)
    pairs = np.unique(np.stack([labels[outside], reference[outside]]), axis=1)
    assert pairs.shape[1] == count  # the same partition, numbered from 1
