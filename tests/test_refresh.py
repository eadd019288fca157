"""Reusing a grid multigrid set-up after an obstacle move (planners._refresh,
GridMultigridSolver.refresh) and the on-line planner's obstacle-move path: the patched
finest level against a new one, the maps against the exact operator, the cases that must
ask for a new set-up, and the local helpers against their slow twins."""

import time

import numpy as np
import pytest
from _problems import assert_same_grid_level, problem
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from planners import GridGraph, OnlinePlanner, _multigrid, serpentine_maze
from planners._local_correction import local_residual
from planners._multigrid import GridMultigridSolver
from planners._online import warm_start
from planners._refresh import block_topology_kept, dilate, refresh_aggregate
from planners._solve import run_solver
from planners._solver_base import relative_residual

GRIDS = {
    "2d": ((40, 36), False),
    "2d-periodic-odd": ((41, 36), (True, False)),
    "3d": ((14, 12, 10), False),
    "3d-periodic": ((15, 12, 10), (True, True, False)),
}


def random_world(shape, rng, density=0.15):
    blocked = (rng.random(shape) < density).reshape(-1)
    free = np.flatnonzero(~blocked)
    return blocked, int(free[0]), int(free[-1])


def grid_world(grid, seed):
    """(graph, blocked, plant, goal, rng) on one of :data:`GRIDS`."""
    shape, periodic = GRIDS[grid]
    rng = np.random.default_rng(seed)
    graph = GridGraph(shape, periodic=periodic)
    return (graph, *random_world(shape, rng), rng)


def toggled(blocked, rng, count, keep):
    out = blocked.copy()
    cells = rng.choice(out.size, count, replace=False)
    out[cells] = ~out[cells]
    out[keep] = False
    return out


@settings(max_examples=25, deadline=None)
@given(grid=st.sampled_from(sorted(GRIDS)), boundary=st.sampled_from(["neumann", "dirichlet"]),
       seed=st.integers(0, 10_000), count=st.integers(1, 4))
def test_a_refreshed_finest_level_equals_a_new_one(grid, boundary, seed, count):
    # the patch recomputes the box around the changed cells the way a set-up computes the
    # whole grid (same sums in the same order): equal bit for bit, periodic seams included
    graph, blocked, s, t, rng = grid_world(grid, seed)
    first = problem(graph, blocked, boundary, s, t)
    assume(first.reachable)
    solver = GridMultigridSolver(first.operator)
    second = problem(graph, toggled(blocked, rng, count, [s, t]), boundary, s, t)
    assume(second.reachable)
    changed = solver.refresh(second.operator)
    if changed is None:  # refused (a seam's edges appeared or vanished): nothing changed
        assert solver.operator is first.operator
        return
    np.testing.assert_array_equal(changed, np.flatnonzero(first.operator.unknown
                                                          != second.operator.unknown))
    assert_same_grid_level(solver._finest, GridMultigridSolver(second.operator)._finest)


@pytest.mark.parametrize("grid", sorted(GRIDS))
@pytest.mark.parametrize("boundary", ["neumann", "dirichlet"])
def test_a_refreshed_solver_solves_the_new_operator(grid, boundary, monkeypatch):
    # CG iterates with the patched finest level, so its residual is the new operator's;
    # the slow exact CSR residual checks it, and the map is the fresh solver's within what
    # rtol allows (|dx| <= |r| / lambda_min; the smallest non-zero eigenvalue of these
    # operators is 3.6e-3 to 0.58). The map is right whatever the coarse levels hold, so
    # the topology guard (which only protects the iteration count) is bypassed here.
    monkeypatch.setattr(_multigrid, "block_topology_kept", lambda *args: True)
    graph, blocked, s, t, rng = grid_world(grid, 3)
    solver = GridMultigridSolver(problem(graph, blocked, boundary, s, t).operator)
    moved = problem(graph, toggled(blocked, rng, 3, [s, t]), boundary, s, t)
    assert solver.refresh(moved.operator) is not None
    start = time.perf_counter()
    got = run_solver(solver, moved, None, 1e-10, None, None, start)
    fresh = run_solver(GridMultigridSolver(moved.operator), moved, None, 1e-10, None, None, start)
    assert got.status == "converged"
    # (a Neumann map is shifted to a minimum of 0: a constant, in A's null space)
    x = np.where(moved.operator.unknown, got.activity, 0.0)
    assert relative_residual(moved.operator, x, moved.rhs) <= 1e-10 * 1.01
    np.testing.assert_allclose(got.activity, fresh.activity, atol=1e-6 * np.ptp(fresh.activity))
    # a few stale coarse nodes cost at most a few iterations on these grids
    assert got.iterations <= fresh.iterations + 3


def test_refresh_asks_for_a_new_setup_and_changes_nothing():
    rng = np.random.default_rng(4)
    graph = GridGraph((30, 30))
    blocked, s, t = random_world((30, 30), rng)
    base = problem(graph, blocked, "neumann", s, t)
    solver = GridMultigridSolver(base.operator)
    before = [a.copy() for a in (solver._finest.excess, solver._finest.inv_diag,
                                 *solver._finest._c, solver.hierarchy.aggregates[0])]
    line = GridGraph((900,), periodic=True)  # a ring: one blocked cell cuts nothing
    freed = blocked.copy()  # freeing obstacle cells never cuts the plant from the goal
    freed[np.flatnonzero(blocked)[: GridMultigridSolver.refresh_max_cells + 1]] = False
    cases = {
        "another graph": problem(GridGraph((30, 30)), blocked, "neumann", s, t).operator,
        "another boundary": problem(graph, blocked, "dirichlet", s, t).operator,
        "too many cells": problem(graph, freed, "neumann", s, t).operator,
    }
    for name, operator in cases.items():
        assert solver.refresh(operator) is None, name
        assert solver.operator is base.operator
    after = [solver._finest.excess, solver._finest.inv_diag, *solver._finest._c,
             solver.hierarchy.aggregates[0]]
    for a, b in zip(before, after, strict=True):
        np.testing.assert_array_equal(a, b)
    one_d = GridMultigridSolver(problem(line, np.zeros(900, bool), "neumann", 0, 899).operator)
    moved = problem(line, np.eye(1, 900, 400, dtype=bool).ravel(), "neumann", 0, 899)
    assert one_d.refresh(moved.operator) is None  # (1, n) levels: a new set-up is cheap


def test_refresh_counts_changes_until_its_limit():
    graph = GridGraph((32, 32))
    blocked = np.zeros(32 * 32, dtype=bool)
    solver = GridMultigridSolver(problem(graph, blocked, "neumann", 0, 1023).operator)
    cells = [graph.index((10, c)) for c in range(2, 32, 2)]
    for k, cell in enumerate(cells):
        blocked = blocked.copy()
        blocked[cell] = True
        changed = solver.refresh(problem(graph, blocked, "neumann", 0, 1023).operator)
        if k < GridMultigridSolver.refresh_max_cells:
            np.testing.assert_array_equal(changed, [cell])
        else:
            assert changed is None
            break
    else:
        pytest.fail("the limit was never reached")


def test_a_seam_that_loses_its_last_edge_asks_for_a_new_setup():
    # an odd periodic axis: whether cells of one colour touch depends on the seam's edges;
    # the level cannot change that in place
    graph = GridGraph((9, 8), periodic=(True, False))
    blocked = np.zeros((9, 8), dtype=bool)
    blocked[0, 1:] = True  # the seam (row 8 -> row 0) keeps one edge, at column 0
    s, t = graph.index((4, 0)), graph.index((4, 7))
    solver = GridMultigridSolver(problem(graph, blocked.reshape(-1), "neumann", s, t).operator)
    assert not solver._finest.independent_colours
    closed = blocked.copy()
    closed[8, 0] = True  # ... and loses it
    moved = problem(graph, closed.reshape(-1), "neumann", s, t)
    assert GridMultigridSolver(moved.operator)._finest.independent_colours
    assert solver.refresh(moved.operator) is None


@pytest.mark.parametrize(
    "change, kept",
    [
        ("one cell of an open block", True),
        ("a block emptied", False),
        ("a block cut into two pieces", False),
        ("the last edges across a face", False),
        ("a cell outside the solved region", True),
    ],
)
def test_block_topology_guard(change, kept):
    # what decides whether stale coarse levels are only off in the size of couplings
    # (kept) or in which nodes exist and touch (a new set-up is needed)
    graph = GridGraph((8, 8))
    old = np.ones((8, 8), dtype=bool)
    old[0, :] = False  # an unsolved row, to change "outside"
    old[4:6, 4] = False  # block (2, 2) is solved only in its right column
    new = old.copy()
    if change == "one cell of an open block":
        new[2, 2] = False
    elif change == "a block emptied":
        new[2:4, 2:4] = False
    elif change == "a block cut into two pieces":
        new[6, 6] = new[7, 7] = False  # the two cells left are diagonal
    elif change == "the last edges across a face":
        new[4:6, 6] = False  # block (2, 3) keeps its right column: no edge between the two
    else:
        new[0, 3] = True
    changed = np.flatnonzero(old.reshape(-1) != new.reshape(-1))
    assert block_topology_kept(graph, old.reshape(-1), new.reshape(-1), changed) == kept


def test_refresh_aggregate_moves_cells_in_and_out_of_their_blocks():
    shape = (4, 4)
    aggregate = np.array([[0, 0, 1, 1], [0, 0, 1, 1], [-1, -1, 2, -1], [-1, -1, 2, -1]])
    aggregate = aggregate.reshape(-1)
    cached = aggregate.astype(np.int32).reshape(shape)
    unknown = np.ones(16, dtype=bool)
    unknown[[0, 8, 9, 12, 13]] = False  # 0 leaves; block (1, 0) stays empty
    changed = np.array([0, 11, 15])  # 11 and 15 join, beside 10 and 14 (aggregate 2)
    unknown[[11, 15]] = True
    refresh_aggregate(aggregate, cached, shape, unknown, changed)
    expect = np.array([[-1, 0, 1, 1], [0, 0, 1, 1], [-1, -1, 2, 2], [-1, -1, 2, 2]])
    np.testing.assert_array_equal(aggregate.reshape(shape), expect)
    np.testing.assert_array_equal(cached, expect)
    alone = np.full(16, -1)
    refresh_aggregate(alone, None, shape, unknown, np.array([5]))
    assert alone[5] == -1  # no solved neighbour with an aggregate in its block


@pytest.mark.parametrize("grid", sorted(GRIDS))
@pytest.mark.parametrize("boundary", ["neumann", "dirichlet"])
def test_local_residual_equals_the_csr_residual(grid, boundary):
    graph, blocked, s, t, rng = grid_world(grid, 6)
    p = problem(graph, blocked, boundary, s, t)
    x = np.where(p.operator.unknown, rng.random(graph.n_nodes), 0.0)
    cells = np.sort(rng.choice(graph.n_nodes, 40, replace=False))
    full = np.zeros(graph.n_nodes)
    nodes = p.operator.nodes
    full[nodes] = p.rhs[nodes] - p.operator.csr() @ x[nodes]
    np.testing.assert_allclose(local_residual(graph, p.operator, x, p.rhs, cells), full[cells],
                               rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("grid", sorted(GRIDS))
def test_dilate_and_warm_start_match_their_slow_twins(grid):
    shape, periodic = GRIDS[grid]
    rng = np.random.default_rng(7)
    graph = GridGraph(shape, periodic=periodic)
    cells = np.sort(rng.choice(graph.n_nodes, 10, replace=False))
    expect = np.unique(np.concatenate([cells] + [graph.neighbors(int(c)) for c in cells]))
    np.testing.assert_array_equal(dilate(graph, cells), expect)
    # warm start: freed cells take the conductance-weighted mean of solved neighbours,
    # layer by layer from the old region inwards, computed here with n-long adjacency
    # products. 30% solved before, half the cells freed: freed cells next to each other,
    # cells with no solved neighbour (filled in a later layer), isolated pockets (left at 0)
    previous_reached = rng.random(graph.n_nodes) < 0.3
    unknown = previous_reached.copy()
    unknown[rng.choice(graph.n_nodes, graph.n_nodes // 2, replace=False)] = True
    unknown[rng.choice(graph.n_nodes, 10, replace=False)] = False
    previous = rng.random(graph.n_nodes)
    got = warm_start(graph, previous, previous_reached, unknown)
    known = previous_reached & unknown
    x0 = np.where(known, previous, 0.0)
    layers = 0
    while True:
        weight = graph.adjacency_matvec(known.astype(float))
        total = graph.adjacency_matvec(x0)
        layer = unknown & ~known & (weight > 0)
        if not layer.any():
            break
        x0[layer] = total[layer] / weight[layer]
        known |= layer
        layers += 1
    assert layers >= 2  # the case exercises the inner layers
    np.testing.assert_allclose(got, x0, rtol=1e-13)


def moving_box_planner(reuse, local, blocked, box, source, sink):
    graph = GridGraph(blocked.shape)
    planner = OnlinePlanner(graph, method="multigrid", rtol=1e-10, reuse_setup=reuse,
                            local_correction=local)
    planner.set_blocked(box(0))
    planner.set_source(graph.index(source))
    planner.set_sink(graph.index(sink))
    planner.update()
    return planner


def corridor_obstacle(n, near):
    """A serpentine maze, its free cells, and masks with one obstacle cell k cells along the
    corridor from the free cell nearest ``near``."""
    blocked = serpentine_maze(n, corridor=8, wall=2)
    free = np.argwhere(~blocked)
    row, col = free[np.argmin(np.linalg.norm(free - near, axis=1))]

    def box(k):
        out = blocked.copy()
        out[row, col + k] = True
        return out

    return blocked, free, box


@pytest.mark.parametrize("reuse", [False, True], ids=["new-setup", "reused-setup"])
def test_an_obstacle_moving_in_a_corridor_replans_to_the_same_map_faster(reuse):
    # a one-cell obstacle steps along a corridor of the serpentine: the warm start is wrong
    # only around it and the change dies out along the corridor, so the local guess
    # leaves fewer iterations; maps agree with a cold solve within the tolerance (a cell
    # leaves the blocks it crosses in one piece and their faces open: the set-up is kept)
    blocked, free, box = corridor_obstacle(120, [60, 40])
    source, sink = tuple(free[0]), tuple(free[-1])
    with_guess = moving_box_planner(reuse, True, blocked, box, source, sink)
    without = moving_box_planner(reuse, False, blocked, box, source, sink)
    for k in (1, 2, 1):
        results = []
        for planner in (with_guess, without):
            planner.set_blocked(box(k))
            results.append(planner.update())
        fast, slow = results
        assert fast.status == slow.status == "converged"
        assert fast.info["local_cells"] > 0 and slow.info["local_cells"] == 0
        assert fast.info["refreshed"] == reuse
        assert fast.iterations < slow.iterations
        cold = OnlinePlanner(GridGraph(blocked.shape), method="multigrid", rtol=1e-10)
        cold.set_blocked(box(k))
        cold.set_source(cold.graph.index(source))
        cold.set_sink(cold.graph.index(sink))
        np.testing.assert_allclose(fast.activity, cold.update().activity,
                                   atol=1e-6 * np.ptp(fast.activity))
    assert with_guess.refreshes == (3 if reuse else 0)


def test_a_reused_setup_that_cost_iterations_is_not_reused_again():
    blocked, free, box = corridor_obstacle(80, [40, 30])
    planner = moving_box_planner(True, True, blocked, box, tuple(free[0]), tuple(free[-1]))
    planner.set_blocked(box(1))
    planner.update()
    assert (planner.setups, planner.refreshes) == (1, 1)
    # pretend the last move with a new set-up had converged in no iterations: the refresh
    # just made then counts as costly, and the next obstacle move makes a new set-up
    planner._fresh_iterations = -2
    planner.set_blocked(box(2))
    assert planner.update().info["refreshed"]
    planner.set_blocked(box(3))
    r = planner.update()
    assert not r.info["refreshed"] and planner.setups == 2


@settings(max_examples=80, deadline=None)
@given(shape=st.lists(st.integers(1, 7), min_size=1, max_size=3), seed=st.integers(0, 2**31),
       data=st.data())
def test_neighbour_index_is_its_numpy_twin(shape, seed, data):
    from planners._refresh import neighbour_index, neighbour_index_reference

    shape = tuple(shape)
    periodic = tuple(data.draw(st.booleans()) for _ in shape)
    rng = np.random.default_rng(seed)
    cells = rng.integers(0, int(np.prod(shape)), size=rng.integers(0, 30))
    coords = np.array(np.unravel_index(cells, shape)).reshape(len(shape), -1)
    for axis in range(len(shape)):
        for step in (-1, 1):
            got = neighbour_index(coords, axis, step, shape, periodic)
            want = neighbour_index_reference(coords, axis, step, shape, periodic)
            np.testing.assert_array_equal(got[0], want[0])
            np.testing.assert_array_equal(got[1], want[1])
