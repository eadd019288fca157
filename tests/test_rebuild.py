"""The exact set-up update after an obstacle move (planners._rebuild,
GridMultigridSolver.rebuild): the updated hierarchy against a new set-up array by array and
the maps bit for bit, the refusals, and the on-line planner taking it by default."""

import time

import numpy as np
import pytest
from _problems import assert_same_grid_level, problem
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from planners import GridGraph, OnlinePlanner, serpentine_maze
from planners._coarse_direct import SparseCoarsest
from planners._graph_solver import CSRLevel
from planners._grid_coarse import PatchedGridLevel
from planners._multigrid import GridLevel, GridMultigridSolver
from planners._solve import run_solver

GRIDS = {
    "2d": ((40, 36), False),
    "2d-odd-periodic": ((41, 35), (True, True)),
    "3d": ((14, 12, 10), False),
    "3d-odd-periodic": ((15, 12, 11), (True, False, True)),
}


def nearby_toggle(graph, blocked, rng, count, keep):
    """``blocked`` with ``count`` cells toggled within two cells of a random cell."""
    shape = np.array(graph.shape)
    centre = rng.integers(0, shape)
    cells = np.clip(centre + rng.integers(-2, 3, size=(count, shape.size)), 0, shape - 1)
    flat = np.ravel_multi_index(tuple(cells.T), graph.shape)
    out = blocked.copy()
    out[flat] = ~out[flat]
    out[keep] = False
    return out


def assert_same_level(a, b):
    assert type(a) is type(b)
    if isinstance(a, GridLevel):
        assert_same_grid_level(a, b)
    elif isinstance(a, PatchedGridLevel):
        assert_same_grid_level(a.grid, b.grid)
        for name in ("grid_excess", "positions", "cols", "vals", "indptr", "extra_excess",
                     "g_node", "g_extra", "g_c"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    else:
        assert isinstance(a, CSRLevel)
        for name in ("indptr", "indices", "data", "inv_diag", "excess"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def assert_same_hierarchy(a, b):
    assert len(a.levels) == len(b.levels) and a.first_csr == b.first_csr
    for la, lb in zip(a.levels, b.levels, strict=True):
        assert_same_level(la, lb)
    assert len(a.aggregates) == len(b.aggregates)
    for ga, gb in zip(a.aggregates, b.aggregates, strict=True):
        np.testing.assert_array_equal(ga, gb)
    assert type(a.coarsest) is type(b.coarsest)
    if isinstance(a.coarsest, SparseCoarsest):  # the direct level's factor (a maze)
        for name in ("order", "position", "first", "ptr", "ground"):
            np.testing.assert_array_equal(getattr(a.coarsest.plan, name),
                                          getattr(b.coarsest.plan, name), err_msg=name)
        np.testing.assert_array_equal(a.coarsest.envelope, b.coarsest.envelope)
        np.testing.assert_array_equal(a.coarsest.inv_diag, b.coarsest.inv_diag)


def world(grid, seed, density=0.15):
    shape, periodic = GRIDS[grid]
    rng = np.random.default_rng(seed)
    # uneven spacing: conductances that are not integers, so sums in another order round
    # differently
    graph = GridGraph(shape, spacing=rng.uniform(0.6, 1.7, len(shape)), periodic=periodic)
    blocked = rng.random(graph.n_nodes) < density
    free = np.flatnonzero(~blocked)
    return graph, blocked, int(free[0]), int(free[-1]), rng


@settings(max_examples=40, deadline=None)
@given(grid=st.sampled_from(sorted(GRIDS)), boundary=st.sampled_from(["neumann", "dirichlet"]),
       seed=st.integers(0, 10_000), count=st.integers(1, 4), density=st.sampled_from([0.0, 0.15]))
def test_a_rebuilt_setup_equals_a_new_one(grid, boundary, seed, count, density):
    graph, blocked, s, t, rng = world(grid, seed, density)
    first = problem(graph, blocked, boundary, s, t)
    assume(first.reachable)
    solver = GridMultigridSolver(first.operator)
    start = time.perf_counter()
    run_solver(solver, first, None, 1e-6, None, None, start)  # fills the kernels' caches
    second = problem(graph, nearby_toggle(graph, blocked, rng, count, [s, t]), boundary, s, t)
    assume(second.reachable)
    changed = solver.rebuild(second.operator)
    if changed is None:  # refused: nothing changed
        assert solver.operator is first.operator
        assert_same_hierarchy(solver.hierarchy, GridMultigridSolver(first.operator).hierarchy)
        return
    np.testing.assert_array_equal(
        changed, np.flatnonzero(first.operator.unknown != second.operator.unknown))
    fresh = GridMultigridSolver(second.operator)
    assert_same_hierarchy(solver.hierarchy, fresh.hierarchy)
    got = run_solver(solver, second, None, 1e-9, None, None, start)
    want = run_solver(fresh, second, None, 1e-9, None, None, start)
    np.testing.assert_array_equal(got.activity, want.activity)
    assert got.iterations == want.iterations


def box_masks(shape, corner, size, steps):
    """Masks of a ``size`` box moving one cell along the last axis ``steps`` times."""
    for k in range(steps):
        mask = np.zeros(shape, dtype=bool)
        lo = np.array(corner)
        lo[-1] += k
        mask[tuple(slice(a, a + size) for a in lo)] = True
        yield mask.reshape(-1)


@pytest.mark.parametrize("shape, size", [((64, 64), 1), ((64, 64), 2), ((20, 18, 16), 2)],
                         ids=["one cell", "2x2 box", "2x2x2 box"])
def test_rebuild_takes_moving_obstacles_and_chains(shape, size):
    # the common case must take the fast path, also several times in a row; a box of two
    # cells a side empties and refills whole blocks as it moves
    graph = GridGraph(shape, spacing=np.linspace(0.8, 1.3, len(shape)))
    corner = [n // 2 - 1 for n in shape]
    solver = None
    for k, mask in enumerate(box_masks(shape, corner, size, 6)):
        op = problem(graph, mask, "dirichlet", 0, graph.n_nodes - 1).operator
        if solver is None:
            solver = GridMultigridSolver(op)
            continue
        assert solver.rebuild(op) is not None, k
        assert_same_hierarchy(solver.hierarchy, GridMultigridSolver(op).hierarchy)
        np.testing.assert_array_equal(solver._block_active,
                                      GridMultigridSolver(op)._block_active)


def test_rebuild_refuses_and_changes_nothing():
    graph = GridGraph((32, 32))
    blocked = np.zeros(graph.n_nodes, dtype=bool)
    base = problem(graph, blocked, "neumann", 0, graph.n_nodes - 1)
    split = blocked.copy()  # a 2 x 2 block with its two diagonal cells blocked: two pieces
    split[graph.index(np.array([[10, 10], [11, 11]]))] = True
    many = blocked.copy().reshape(32, 32)
    many[4:28, 4:28] = True  # 576 cells, more than 1/REBUILD_MAX_SHARE of them
    many = many.reshape(-1)
    cases = {
        "another graph": problem(GridGraph((32, 32)), blocked, "neumann", 0, 1023).operator,
        "another boundary": problem(graph, blocked, "dirichlet", 0, 1023).operator,
        "a block in two pieces": problem(graph, split, "neumann", 0, 1023).operator,
        "too many cells": problem(graph, many, "neumann", 0, 1023).operator,
    }
    for name, operator in cases.items():
        solver = GridMultigridSolver(base.operator)
        assert solver.rebuild(operator) is None, name
        assert solver.operator is base.operator
        assert_same_hierarchy(solver.hierarchy, GridMultigridSolver(base.operator).hierarchy)


def test_rebuild_refuses_after_a_stale_refresh():
    graph = GridGraph((32, 32))
    blocked = np.zeros(graph.n_nodes, dtype=bool)
    solver = GridMultigridSolver(problem(graph, blocked, "neumann", 0, 1023).operator)
    one, two = blocked.copy(), blocked.copy()
    one[graph.index(np.array([10, 10]))] = True
    two[graph.index(np.array([10, 11]))] = True
    assert solver.refresh(problem(graph, one, "neumann", 0, 1023).operator) is not None
    assert solver.rebuild(problem(graph, two, "neumann", 0, 1023).operator) is None


@pytest.mark.parametrize("boundary", ["neumann", "dirichlet"])
def test_online_obstacle_moves_rebuild_by_default(boundary):
    graph = GridGraph((48, 48))
    blocked = np.zeros(graph.n_nodes, dtype=bool)
    planner = OnlinePlanner(graph, boundary=boundary)
    planner.set_source(graph.index(np.array([3, 3])))
    planner.set_sink(graph.index(np.array([44, 44])))
    for column in range(18, 24):
        mask = blocked.copy()
        mask[graph.index(np.array([24, column]))] = True
        planner.set_blocked(mask)
        result = planner.update()
        cold = run_solver(
            GridMultigridSolver(problem(graph, mask, boundary, planner._source_idx,
                                        planner._sink_idx).operator),
            problem(graph, mask, boundary, planner._source_idx, planner._sink_idx),
            None, planner.rtol, None, None, time.perf_counter())
        np.testing.assert_allclose(result.activity, cold.activity,
                                   atol=1e-6 * np.ptp(cold.activity))
    assert planner.setups == 1 and planner.rebuilds == 5
    assert result.info["rebuilt"]


@pytest.mark.parametrize("shape, periodic", [((40, 44), (True, False)),
                                             ((24, 20, 22), (True, False, True))],
                         ids=["2d", "3d"])
def test_rebuild_beside_extra_block_pieces(shape, periodic):
    # sparse obstacles leave a few blocks in two pieces (extra nodes of the block grid):
    # changes away from them are updated exactly, also across the periodic seams
    applied = 0
    for seed in range(12):
        rng = np.random.default_rng(seed)
        graph = GridGraph(shape, spacing=rng.uniform(0.6, 1.7, len(shape)), periodic=periodic)
        blocked = rng.random(graph.n_nodes) < 0.04
        free = np.flatnonzero(~blocked)
        s, t = int(free[0]), int(free[-1])
        solver = GridMultigridSolver(problem(graph, blocked, "dirichlet", s, t).operator)
        if not isinstance(solver.hierarchy.levels[1], PatchedGridLevel):
            continue
        moved = problem(graph, nearby_toggle(graph, blocked, rng, 3, [s, t]), "dirichlet", s, t)
        if not moved.reachable or solver.rebuild(moved.operator) is None:
            continue
        applied += 1
        assert_same_hierarchy(solver.hierarchy, GridMultigridSolver(moved.operator).hierarchy)
    assert applied >= 3


def test_rebuild_takes_a_large_new_obstacle():
    graph = GridGraph((64, 64), spacing=(1.0, 1.4))
    blocked = np.zeros((64, 64), dtype=bool)
    solver = GridMultigridSolver(problem(graph, blocked.reshape(-1), "neumann", 0, 4095).operator)
    blocked[20:32, 30:42] = True  # 144 cells join the obstacles at once
    op = problem(graph, blocked.reshape(-1), "neumann", 0, 4095).operator
    assert solver.rebuild(op) is not None
    assert_same_hierarchy(solver.hierarchy, GridMultigridSolver(op).hierarchy)


@pytest.mark.parametrize("extra", [False, True], ids=["no extra piece", "an extra piece"])
def test_rebuild_at_a_periodic_seam(extra):
    # the block grid's faces across the seam (and its colour flags) sum only edges between
    # grid nodes: with an extra piece anywhere, a change at the seam blocks is refused
    graph = GridGraph((20, 18), periodic=(False, True))  # 9 block columns: odd
    blocked = np.zeros((20, 18), dtype=bool)
    if extra:
        blocked[8, 8] = blocked[9, 9] = True  # the block (4, 4) in two pieces
    before = problem(graph, blocked.reshape(-1), "neumann", 0, 359)
    solver = GridMultigridSolver(before.operator)
    assert isinstance(solver.hierarchy.levels[1], PatchedGridLevel) == extra
    blocked[5, 17] = True  # a cell of the last block column, beside the seam
    after = problem(graph, blocked.reshape(-1), "neumann", 0, 359)
    changed = solver.rebuild(after.operator)
    assert (changed is None) == extra
    if changed is not None:
        assert_same_hierarchy(solver.hierarchy, GridMultigridSolver(after.operator).hierarchy)


@pytest.mark.parametrize("boundary", ["neumann", "dirichlet"])
def test_rebuild_in_a_maze_takes_its_direct_level_again(boundary):
    # an obstacle moving along a corridor changes a few conductances of every coarse level
    # but not their patterns: with pure Neumann levels the last choice of the direct level
    # is taken again without building the levels below it (planners._coarse_direct.
    # KeptChoice), with Dirichlet walls (excess: the grounding reads values) the levels
    # are built and only the orderings are reused; either way the set-up, the direct
    # level's factor included, is still a new one's bit for bit
    maze = serpentine_maze(192, corridor=8, wall=2)
    graph = GridGraph(maze.shape)
    free = np.flatnonzero(~maze.reshape(-1))
    s, t = int(free[0]), int(free[-1])
    row = int(np.flatnonzero(~maze[:, 96])[40])  # a corridor's row, away from its turns
    solver = kept = None
    for column in range(90, 95):
        mask = maze.copy()
        mask[row, column] = True
        op = problem(graph, mask.reshape(-1), boundary, s, t).operator
        if solver is None:
            solver = GridMultigridSolver(op)
            assert isinstance(solver.hierarchy.coarsest, SparseCoarsest)
            kept = solver.hierarchy.direct["kept"]
            assert (kept is None) == (boundary == "dirichlet")
            continue
        assert solver.rebuild(op) is not None
        direct = solver.hierarchy.direct
        assert direct["plans_reused"] == len(direct["plans"]) >= 1
        assert direct["kept"] is kept  # taken again (neumann), or never kept (dirichlet)
        assert_same_hierarchy(solver.hierarchy, GridMultigridSolver(op).hierarchy)
    # a 4 x 4 obstacle fills whole blocks: the coarse levels' patterns change, the choice is
    # made afresh, and the set-up is still a new one's
    mask = maze.copy()
    mask[row - 1:row + 3, 60:64] = True
    op = problem(graph, mask.reshape(-1), boundary, s, t).operator
    assert solver.rebuild(op) is not None
    assert solver.hierarchy.direct["kept"] is not kept or kept is None
    assert_same_hierarchy(solver.hierarchy, GridMultigridSolver(op).hierarchy)


@pytest.mark.parametrize("shape, size", [((64, 64), 1), ((20, 18, 16), 2)],
                         ids=["one cell", "2x2x2 box"])
def test_deferred_rebuilds_settle_to_a_new_setup(shape, size):
    # several obstacle moves with the levels below the block grid deferred: nothing is made
    # until a cycle needs it, and then the hierarchy is a new set-up's, bit for bit
    graph = GridGraph(shape, spacing=np.linspace(0.8, 1.3, len(shape)))
    corner = [n // 2 - 1 for n in shape]
    masks = list(box_masks(shape, corner, size, 5))
    solver = GridMultigridSolver(problem(graph, masks[0], "neumann", 0, graph.n_nodes - 1).operator)
    below = solver.hierarchy.levels[2:]
    for mask in masks[1:]:
        op = problem(graph, mask, "neumann", 0, graph.n_nodes - 1).operator
        assert solver.rebuild(op, defer=True) is not None
        assert not solver.hierarchy.settled
        assert all(a is b for a, b in zip(solver.hierarchy.levels[2:], below, strict=True))
    last = problem(graph, masks[-1], "neumann", 0, graph.n_nodes - 1)
    got = run_solver(solver, last, None, 1e-9, None, None, time.perf_counter())
    assert solver.hierarchy.settled and got.iterations > 0
    fresh = GridMultigridSolver(last.operator)
    assert_same_hierarchy(solver.hierarchy, fresh.hierarchy)
    want = run_solver(fresh, last, None, 1e-9, None, None, time.perf_counter())
    np.testing.assert_array_equal(got.activity, want.activity)


def test_a_solve_that_needs_no_cycle_leaves_the_levels_deferred():
    graph = GridGraph((48, 48))
    masks = list(box_masks((48, 48), (20, 20), 1, 2))
    first = problem(graph, masks[0], "neumann", 0, graph.n_nodes - 1)
    solver = GridMultigridSolver(first.operator)
    converged = run_solver(solver, first, None, 1e-10, None, None, time.perf_counter())
    second = problem(graph, masks[1], "neumann", 0, graph.n_nodes - 1)
    assert solver.rebuild(second.operator, defer=True) is not None
    # a start that already meets the tolerance (the solution itself): no cycle
    exact = run_solver(GridMultigridSolver(second.operator), second, None, 1e-12, None, None,
                       time.perf_counter())
    again = run_solver(solver, second, exact.activity, 1e-9, None, None, time.perf_counter())
    assert again.iterations == 0 and not solver.hierarchy.settled
    assert "levels" not in again.info  # not made for the record
    assert converged.info["levels"] >= 3
    solver.refresh(second.operator)  # a refresh takes a complete set-up
    assert solver.hierarchy.settled


def test_online_obstacle_moves_in_a_maze_defer_the_coarse_levels():
    blocked = serpentine_maze(128, corridor=8, wall=2)
    graph = GridGraph(blocked.shape)
    planner = OnlinePlanner(graph)
    planner.set_source(graph.index(np.array([0, 0])))
    planner.set_sink(graph.index(np.array([127, 127])))
    results = []
    for column in (60, 61, 60, 61):
        mask = blocked.copy()
        mask[44, column] = True  # a cell stepping along a corridor
        planner.set_blocked(mask.reshape(-1))
        results.append(planner.update())
    assert planner.setups == 1 and planner.rebuilds == 3
    assert results[-1].iterations == 0 and not planner._solver.hierarchy.settled
    fresh = GridMultigridSolver(planner._solver.operator)
    planner._solver.hierarchy.settle()
    assert_same_hierarchy(planner._solver.hierarchy, fresh.hierarchy)
