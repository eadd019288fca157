"""The structured first coarse level of grid multigrid in 2-D and 3-D (planners._grid_coarse)."""

import numpy as np
import pytest

from planners import GridGraph, random_blocks, serpentine_maze, solve_activity
from planners import _block_setup as bs
from planners import _multigrid as mg
from planners import _solver_reference as ref
from planners._grid3_kernels import edge_conductances, edge_mask
from planners._grid_coarse import block_grid_level, block_grid_level3
from planners._solve import Problem, check_inputs


def thick_obstacles(shape, rng, density=0.3):
    """Obstacles made of 2 x 2 (x 2) cubes on the even lattice: no block holds two pieces."""
    coarse = rng.random(tuple((n + 1) // 2 for n in shape)) < density
    cubes = np.kron(coarse, np.ones((2,) * len(shape), dtype=bool))
    return cubes[tuple(slice(0, n) for n in shape)]


def level_arrays(blocked, periodic, rng, dirichlet):
    """Fine diag, excess, conductances and active mask of a grid with random axis
    conductances (from random spacings; random excess as a Dirichlet-like clamp)."""
    shape = blocked.shape
    g = GridGraph(shape, spacing=rng.uniform(0.5, 2.0, len(shape)), periodic=periodic)
    active = ~blocked
    cond = mg.grid_conductances(g, active.reshape(-1))
    excess = np.where(active, rng.uniform(0, 1, shape), 0.0) if dirichlet else np.zeros(shape)
    diag = np.where(active, sum(c + np.roll(c, 1, axis=a) for a, c in enumerate(cond)), 0.0)
    return diag + excess, excess, cond, active


CASES = {
    "even": ((12, 14), (False, False)),
    "odd": ((13, 11), (False, False)),
    "odd-periodic": ((11, 15), (True, True)),
    "even-periodic": ((10, 12), (True, False)),
}


@pytest.mark.parametrize("dirichlet", [False, True], ids=["neumann", "dirichlet"])
@pytest.mark.parametrize("shape, periodic", CASES.values(), ids=CASES.keys())
def test_block_grid_is_the_galerkin_operator(shape, periodic, dirichlet):
    rng = np.random.default_rng(61)
    blocked = thick_obstacles(shape, rng)
    diag, excess, cond, active = level_arrays(blocked, periodic, rng, dirichlet)
    shape3 = (1, *shape)
    c3 = [np.zeros(shape3)] + [c.reshape(shape3) for c in cond]
    _, n_agg, _ = bs.block_aggregate(active.reshape(shape3), *c3)
    built = block_grid_level(shape, diag, excess, cond, active, n_agg)
    assert built is not None
    coarse_shape, c_diag, c_excess, c_cond, block_active, cell_of = built
    assert coarse_shape == ((shape[0] + 1) // 2, (shape[1] + 1) // 2)
    n_blocks = coarse_shape[0] * coarse_shape[1]
    # P^T A P with P: fine cell -> its block (inactive blocks get empty rows)
    expect = ref.galerkin_scipy(ref.stencil_csr(diag, cond), cell_of, n_blocks).toarray()
    got = ref.stencil_csr(c_diag, c_cond).toarray()
    # sums of a few conductances in another order: rounding only
    np.testing.assert_allclose(got, expect, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(
        c_excess.reshape(-1),
        np.bincount(cell_of[cell_of >= 0], excess.reshape(-1)[cell_of >= 0], n_blocks),
        rtol=1e-13,
    )
    np.testing.assert_array_equal(block_active.reshape(-1), np.isin(np.arange(n_blocks), cell_of))


def test_a_block_with_two_pieces_keeps_the_csr_level():
    # free cells on one diagonal of a 2 x 2 block are two pieces: no grid level
    blocked = np.zeros((8, 8), dtype=bool)
    blocked[2, 3] = blocked[3, 2] = True  # block (1, 1) holds (2, 2) and (3, 3) apart
    rng = np.random.default_rng(62)
    diag, excess, cond, active = level_arrays(blocked, (False, False), rng, False)
    shape3 = (1, 8, 8)
    c3 = [np.zeros(shape3)] + [c.reshape(shape3) for c in cond]
    _, n_agg, _ = bs.block_aggregate(active.reshape(shape3), *c3)
    assert block_grid_level((8, 8), diag, excess, cond, active, n_agg) is None
    g = GridGraph((8, 8))
    graph, src, snk, bl = check_inputs(g, 0, 63, blocked.reshape(-1), "neumann")
    h = mg.GridMultigridSolver(Problem(graph, src, snk, bl, "neumann").operator).hierarchy
    assert h.first_csr == 1


CASES3 = {
    "even": ((6, 8, 10), (False, False, False)),
    "odd": ((7, 5, 9), (False, False, False)),
    "odd-periodic": ((7, 6, 9), (True, False, True)),
    "even-periodic": ((6, 8, 6), (True, True, True)),
}


@pytest.mark.parametrize("dirichlet", [False, True], ids=["neumann", "dirichlet"])
@pytest.mark.parametrize("shape, periodic", CASES3.values(), ids=CASES3.keys())
def test_3d_block_grid_is_the_galerkin_operator(shape, periodic, dirichlet):
    rng = np.random.default_rng(64)
    blocked = thick_obstacles(shape, rng)
    diag, excess, cond, active = level_arrays(blocked, periodic, rng, dirichlet)
    mask, g = edge_mask(cond)
    _, n_agg, _ = bs.block_aggregate(active, *cond)
    built = block_grid_level3(shape, mask, g, excess, active, n_agg)
    assert built is not None
    coarse_shape, c_diag, c_excess, counts, block_active, cell_of = built
    assert coarse_shape == tuple((n + 1) // 2 for n in shape) and counts.dtype == np.uint16
    fields = [(counts >> 3 * a) & 7 for a in range(3)]
    assert max(int(f.max()) for f in fields) == 4  # some faces are crossed by four fine edges
    n_blocks = int(np.prod(coarse_shape))
    expect = ref.galerkin_scipy(ref.stencil_csr(diag, cond), cell_of, n_blocks).toarray()
    got = ref.stencil_csr(c_diag, edge_conductances(counts, g)).toarray()
    # g * count against a sum of count equal conductances, in another order: rounding only
    np.testing.assert_allclose(got, expect, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(
        c_excess.reshape(-1),
        np.bincount(cell_of[cell_of >= 0], excess.reshape(-1)[cell_of >= 0], n_blocks),
        rtol=1e-13,
    )
    np.testing.assert_array_equal(block_active.reshape(-1), np.isin(np.arange(n_blocks), cell_of))


def test_a_3d_block_cut_by_two_boxes_keeps_the_csr_level():
    # two boxes meeting at an edge leave the block's free cells in two pieces (the free
    # space stays connected above the boxes)
    blocked = np.zeros((6, 6, 6), dtype=bool)
    blocked[:3, 3:, :4] = True
    blocked[3:, :3, :4] = True  # block (1, 1, 0) holds (2, 2, .) and (3, 3, .) apart
    rng = np.random.default_rng(65)
    diag, excess, cond, active = level_arrays(blocked, (False,) * 3, rng, False)
    mask, g = edge_mask(cond)
    _, n_agg, _ = bs.block_aggregate(active, *cond)
    assert block_grid_level3(blocked.shape, mask, g, excess, active, n_agg) is None
    h, _ = hierarchy(blocked, (False,) * 3)
    assert h.first_csr == 1


def hierarchy(blocked, periodic=(False, False)):
    g = GridGraph(blocked.shape, periodic=periodic)
    free = np.flatnonzero(~blocked.reshape(-1))
    graph, src, snk, bl = check_inputs(g, int(free[0]), int(free[-1]), blocked.reshape(-1),
                                       "neumann")
    problem = Problem(graph, src, snk, bl, "neumann")
    return mg.GridMultigridSolver(problem.operator).hierarchy, problem


SYMMETRY_CASES = {
    "2d-open": ((30, 34), (False, False)),
    "2d-periodic": ((30, 34), (True, True)),
    "3d-open": ((10, 12, 14), (False, False, False)),
    "3d-periodic": ((10, 12, 14), (True, True, True)),
}


@pytest.mark.parametrize("shape, periodic", SYMMETRY_CASES.values(), ids=SYMMETRY_CASES.keys())
def test_preconditioner_with_a_grid_level_is_symmetric_positive(
    shape, periodic, check_symmetric_positive
):
    rng = np.random.default_rng(63)
    blocked = thick_obstacles(shape, rng)
    blocked[(slice(0, 2),) * len(shape)] = False
    h, problem = hierarchy(blocked, periodic)
    assert h.first_csr == 2 and isinstance(h.levels[1], mg.GridLevel)
    h.scale = mg.GridMultigridSolver.correction_scale
    check_symmetric_positive(h, problem.operator.unknown, rng)


def thick_boxes_3d(n, seed):
    """A 3-D map of 2-cell-aligned boxes (no block holds two pieces), open at both ends."""
    coarse = random_blocks((n // 2,) * 3, 0.2, block_size=(1, 3), seed=seed, margin=1,
                           keep_free=[(0, 0, 0), (n // 2 - 1,) * 3])
    return np.kron(coarse, np.ones((2, 2, 2), dtype=bool))


MAP_CASES = {
    "2d-serpentine": lambda: serpentine_maze(96, corridor=4, wall=2),
    "3d-boxes": lambda: thick_boxes_3d(24, 5),
}


@pytest.mark.parametrize("make_map", MAP_CASES.values(), ids=MAP_CASES.keys())
def test_grid_level_gives_the_same_map_as_the_csr_level(make_map, monkeypatch):
    # the same operator on both paths; the maps agree to what rtol 1e-10 leaves (each has
    # relative residual <= 1e-10; the map's error is bounded by cond(A) times that, but it
    # is the descent that matters: the same path)
    blocked = make_map()
    g = GridGraph(blocked.shape)
    free = np.flatnonzero(~blocked.reshape(-1))
    maps = {}
    for structured in (False, True):
        monkeypatch.setattr(mg.GridMultigridSolver, "structured_coarse", structured)
        r = solve_activity(g, free[0], free[-1], blocked.reshape(-1), rtol=1e-10)
        assert r.status == "converged" and r.residual <= 1e-10
        maps[structured] = r.activity
    h, _ = hierarchy(blocked, (False,) * blocked.ndim)
    assert h.first_csr == 2
    scale = np.abs(maps[False]).max()
    np.testing.assert_allclose(maps[True], maps[False], atol=1e-6 * scale)


def test_a_broken_preconditioner_ends_with_a_status_not_a_hang(monkeypatch):
    # without max_iter, pcg stops at its cap: with an indefinite "preconditioner" (half of
    # the cycle's output negated) CG does not converge, and the solve must still return
    from planners import _graph_solver as gs

    monkeypatch.setattr(gs, "PCG_ITERATION_CAP", 25)
    original = gs.AggregationHierarchy.precondition

    def indefinite(self, r, z):
        original(self, r, z)
        z[::2] *= -1.0

    monkeypatch.setattr(gs.AggregationHierarchy, "precondition", indefinite)
    blocked = serpentine_maze(32, corridor=2, wall=2)
    free = np.flatnonzero(~blocked.reshape(-1))
    r = solve_activity(GridGraph(blocked.shape), free[0], free[-1], blocked.reshape(-1),
                       method="multigrid")
    assert r.status == "max_iter" and r.iterations == 25
    assert np.isfinite(r.residual) and r.residual > 1e-8
