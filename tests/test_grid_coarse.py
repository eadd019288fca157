"""The structured first coarse level of grid multigrid in 2-D and 3-D (planners._grid_coarse):
the block grid, and the block grid with extra nodes for blocks that hold several pieces."""

import numpy as np
import pytest
import scipy.sparse as sp

from planners import GridGraph, random_blocks, serpentine_maze, solve_activity
from planners import _block_setup as bs
from planners import _grid_coarse as gc
from planners import _multigrid as mg
from planners import _solver_reference as ref
from planners._grid_coarse import PatchedGridLevel, coarsen_structured, structured_coarse_level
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


def build_block_grid(diag, excess, cond, active):
    """(level or None, cell_of, block_active) as the solver builds the structured level."""
    fine = mg.GridLevel(active.shape, diag, excess, cond)
    shape3 = (1,) * (3 - active.ndim) + active.shape
    c3 = [np.zeros(shape3)] * (3 - active.ndim) + [c.reshape(shape3) for c in cond]
    aggregate, n_agg, coords = bs.block_aggregate(active.reshape(shape3), *c3)
    built = structured_coarse_level(fine, aggregate, n_agg, coords)
    return (None, None, None) if built is None else built


def assembled(level):
    """The level's operator as a dense matrix, column by column from its matvec."""
    out = np.empty((level.n, level.n))
    e, col = np.zeros(level.n), np.empty(level.n)
    for k in range(level.n):
        e[k] = 1.0
        level.matvec(e, col)
        out[:, k] = col
        e[k] = 0.0
    return out


CASES = {
    "2d-even": ((12, 14), (False, False)),
    "2d-odd": ((13, 11), (False, False)),
    "2d-odd-periodic": ((11, 15), (True, True)),
    "2d-even-periodic": ((10, 12), (True, False)),
    "3d-even": ((6, 8, 10), (False, False, False)),
    "3d-odd": ((7, 5, 9), (False, False, False)),
    "3d-odd-periodic": ((7, 6, 9), (True, False, True)),
    "3d-even-periodic": ((6, 8, 6), (True, True, True)),
}


@pytest.mark.parametrize("dirichlet", [False, True], ids=["neumann", "dirichlet"])
@pytest.mark.parametrize("shape, periodic", CASES.values(), ids=CASES.keys())
def test_block_grid_is_the_galerkin_operator(shape, periodic, dirichlet):
    rng = np.random.default_rng(61)
    blocked = thick_obstacles(shape, rng)
    diag, excess, cond, active = level_arrays(blocked, periodic, rng, dirichlet)
    level, cell_of, block_active = build_block_grid(diag, excess, cond, active)
    assert isinstance(level, mg.GridLevel)  # no block holds two pieces
    assert level.shape == tuple((n + 1) // 2 for n in shape)
    if len(shape) == 3:
        assert level.mask.dtype == np.uint16  # edge counts, 3 bits per axis
    # faces crossed by several fine edges (in 3-D: counts above one)
    assert max(float(c.max()) for c in level.c) > max(float(c.max()) for c in cond)
    n_blocks = level.n
    # P^T A P with P: fine cell -> its block (inactive blocks get empty rows)
    expect = ref.galerkin_scipy(ref.stencil_csr(diag, cond), cell_of, n_blocks).toarray()
    got = ref.stencil_csr(level.diag, level.c).toarray()
    # sums of a few conductances in another order (in 3-D g * count): rounding only
    np.testing.assert_allclose(got, expect, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(
        level.excess.reshape(-1),
        np.bincount(cell_of[cell_of >= 0], excess.reshape(-1)[cell_of >= 0], n_blocks),
        rtol=1e-13,
    )
    np.testing.assert_array_equal(block_active.reshape(-1), np.isin(np.arange(n_blocks), cell_of))


def two_piece_maps():
    """Maps with a few blocks cut into two pieces: (blocked, number of such blocks)."""
    # free cells on one diagonal of a 2 x 2 block are two pieces
    flat = np.zeros((16, 16), dtype=bool)
    flat[2, 3] = flat[3, 2] = True  # block (1, 1) holds (2, 2) and (3, 3) apart
    # two boxes meeting at an edge (the free space stays connected above them)
    boxes = np.zeros((10, 10, 10), dtype=bool)
    boxes[:3, 3:, :4] = True
    boxes[3:, :3, :4] = True  # blocks (1, 1, 0..1) hold (2, 2, .) and (3, 3, .) apart
    return {"2d-diagonal": (flat, 1), "3d-boxes-meeting-at-an-edge": (boxes, 2)}


@pytest.mark.parametrize(
    "blocked, n_cut", two_piece_maps().values(), ids=two_piece_maps().keys()
)
def test_a_block_with_two_pieces_gets_an_extra_node(blocked, n_cut):
    rng = np.random.default_rng(62)
    diag, excess, cond, active = level_arrays(blocked, (False,) * blocked.ndim, rng, False)
    level, cell_of, _ = build_block_grid(diag, excess, cond, active)
    assert isinstance(level, PatchedGridLevel) and level.n == level.n_grid + n_cut
    # each extra node holds the cells of one piece
    assert all(np.count_nonzero(cell_of == level.n_grid + e) >= 1 for e in range(n_cut))
    h, _ = hierarchy(blocked, (False,) * blocked.ndim)
    assert h.first_csr == 2 and isinstance(h.levels[1], PatchedGridLevel)


def noisy_obstacles(shape, rng, density=0.4):
    """Single-cell obstacles: many blocks cut into several pieces."""
    return rng.random(shape) < density


PATCH_CASES = {
    "2d": ((12, 14), (False, False)),
    "2d-odd-periodic": ((11, 13), (True, True)),
    "3d": ((6, 8, 6), (False, False, False)),
    "3d-periodic": ((6, 7, 6), (True, True, False)),
}


@pytest.fixture
def any_number_of_extras(monkeypatch):
    # small noisy maps cut far more blocks than the solver accepts; the level is exact anyway
    monkeypatch.setattr(gc, "MAX_EXTRA", np.inf)


@pytest.mark.parametrize("dirichlet", [False, True], ids=["neumann", "dirichlet"])
@pytest.mark.parametrize("shape, periodic", PATCH_CASES.values(), ids=PATCH_CASES.keys())
def test_patched_level_is_the_galerkin_operator_of_the_pieces(
    shape, periodic, dirichlet, any_number_of_extras
):
    rng = np.random.default_rng(66)
    diag, excess, cond, active = level_arrays(noisy_obstacles(shape, rng), periodic, rng,
                                              dirichlet)
    level, cell_of, block_active = build_block_grid(diag, excess, cond, active)
    assert isinstance(level, PatchedGridLevel) and level.n - level.n_grid >= 2
    fine = ref.stencil_csr(diag, cond)
    expect = ref.galerkin_scipy(fine, cell_of, level.n).toarray()
    # sums of a few conductances in another order: rounding only
    np.testing.assert_allclose(assembled(level), expect, rtol=1e-12, atol=1e-12)
    # every fine cell of a piece maps to one node, every node is one connected piece
    assert np.array_equal(cell_of >= 0, active.reshape(-1))
    # the next coarsening and its Galerkin product
    agg, n_agg, keys = coarsen_structured(level, block_active)
    assert keys.shape == (n_agg, 3)
    got = level.galerkin(agg, n_agg).to_scipy().toarray()
    np.testing.assert_allclose(got, ref.galerkin_scipy(sp.csr_matrix(expect), agg, n_agg).toarray(),
                               rtol=1e-12, atol=1e-12)


def block_gauss_seidel(level, a, x, b, reverse):
    """NumPy twin of the patched level's smoother: the grid's red-black sweep with the extra
    nodes held (their couplings moved to the right-hand side), then Gauss-Seidel over the
    extra nodes; ``reverse``: extra nodes backwards first, then the adjoint grid sweep."""
    ng, grid = level.n_grid, level.grid
    x = x.copy()
    extras = range(ng, level.n)

    def extra_pass(order):
        for e in order:
            x[e] = (b[e] - a[e] @ x + a[e, e] * x[e]) / a[e, e]

    if reverse:
        extra_pass(reversed(extras))
    held = b[:ng] - a[:ng, ng:] @ x[ng:]
    x[:ng] = ref.red_black_numpy(x[:ng].reshape(grid.shape), held.reshape(grid.shape),
                                 grid.inv_diag, grid.c, reverse).reshape(-1)
    if not reverse:
        extra_pass(extras)
    return x


@pytest.mark.parametrize("shape, periodic", [PATCH_CASES["2d"], PATCH_CASES["3d"]],
                         ids=["2d", "3d"])
def test_patched_smoother_matches_numpy(shape, periodic, any_number_of_extras):
    rng = np.random.default_rng(67)
    diag, excess, cond, active = level_arrays(noisy_obstacles(shape, rng), periodic, rng, True)
    level, _, block_active = build_block_grid(diag, excess, cond, active)
    a = assembled(level)
    agg, n_agg, _ = coarsen_structured(level, block_active)
    p = sp.csr_matrix((np.ones(level.n), (np.arange(level.n), agg)), shape=(level.n, n_agg))
    used = np.diag(a) > 0
    x = rng.normal(size=level.n) * used
    b = rng.normal(size=level.n) * used
    b_before = b.copy()
    # pre-smoothing and restriction
    y, coarse = x.copy(), np.empty(n_agg)
    level.smooth_restrict(y, b, 1, agg, coarse)
    expect = block_gauss_seidel(level, a, x, b, False)
    np.testing.assert_allclose(y, expect, atol=1e-12)
    np.testing.assert_allclose(coarse, p.T @ (b - a @ expect), atol=1e-11)
    # from zero whatever x holds (the extra values too)
    y = np.full(level.n, 7.0)
    level.smooth_restrict(y, b, 1, agg, coarse, zero_start=True)
    expect = block_gauss_seidel(level, a, np.zeros(level.n), b, False)
    np.testing.assert_allclose(y, expect, atol=1e-12)
    np.testing.assert_allclose(coarse, p.T @ (b - a @ expect), atol=1e-11)
    # prolongation and post-smoothing (the adjoint)
    correction = rng.normal(size=n_agg)
    y = x.copy()
    level.prolong_smooth(y, b, 1, agg, correction, 1.9)
    expect = block_gauss_seidel(level, a, x + 1.9 * (p @ correction), b, True)
    np.testing.assert_allclose(y, expect, atol=1e-12)
    # the right-hand side (shifted by the held extra values during the grid sweeps) is
    # restored bit for bit
    np.testing.assert_array_equal(b, b_before)


def test_too_many_extra_pieces_keep_the_csr_level(monkeypatch):
    rng = np.random.default_rng(68)
    diag, excess, cond, active = level_arrays(noisy_obstacles((20, 20), rng, 0.35),
                                              (False, False), rng, False)
    bound = gc.MAX_EXTRA
    assert build_block_grid(diag, excess, cond, active)[0] is None
    # ... because of the extra pieces: built without the bound, the level has more
    monkeypatch.setattr(gc, "MAX_EXTRA", np.inf)
    level, cell_of, _ = build_block_grid(diag, excess, cond, active)
    grid_nodes = np.unique(cell_of[(cell_of >= 0) & (cell_of < level.n_grid)]).size
    assert level.n - level.n_grid > bound * grid_nodes


def hierarchy(blocked, periodic=(False, False)):
    g = GridGraph(blocked.shape, periodic=periodic)
    free = np.flatnonzero(~blocked.reshape(-1))
    graph, src, snk, bl = check_inputs(g, int(free[0]), int(free[-1]), blocked.reshape(-1),
                                       "neumann")
    problem = Problem(graph, src, snk, bl, "neumann")
    return mg.GridMultigridSolver(problem.operator).hierarchy, problem


SYMMETRY_CASES = {
    "2d-open": ((30, 34), (False, False), thick_obstacles),
    "2d-periodic": ((30, 34), (True, True), thick_obstacles),
    "3d-open": ((10, 12, 14), (False, False, False), thick_obstacles),
    "3d-periodic": ((10, 12, 14), (True, True, True), thick_obstacles),
    "2d-patched": ((30, 34), (False, False), noisy_obstacles),
    "3d-patched-periodic": ((10, 12, 14), (True, False, True), noisy_obstacles),
}


@pytest.mark.parametrize(
    "shape, periodic, obstacles", SYMMETRY_CASES.values(), ids=SYMMETRY_CASES.keys()
)
def test_preconditioner_with_a_grid_level_is_symmetric_positive(
    shape, periodic, obstacles, check_symmetric_positive, any_number_of_extras
):
    rng = np.random.default_rng(63)
    # noisy cells cut the free space apart above ~20 % (the plant must reach the goal)
    blocked = obstacles(shape, rng, 0.3 if obstacles is thick_obstacles else 0.15)
    blocked[(slice(0, 2),) * len(shape)] = False
    h, problem = hierarchy(blocked, periodic)
    kind = PatchedGridLevel if obstacles is noisy_obstacles else mg.GridLevel
    assert h.first_csr == 2 and type(h.levels[1]) is kind
    h.scale = mg.GridMultigridSolver.correction_scale
    check_symmetric_positive(h, problem.operator.unknown, rng)


def thick_boxes_3d(n, seed):
    """A 3-D map of 2-cell-aligned boxes (no block holds two pieces), open at both ends."""
    coarse = random_blocks((n // 2,) * 3, 0.2, block_size=(1, 3), seed=seed, margin=1,
                           keep_free=[(0, 0, 0), (n // 2 - 1,) * 3])
    return np.kron(coarse, np.ones((2, 2, 2), dtype=bool))


def cut_boxes_3d(n, seed):
    """Boxes anywhere: some meet at an edge and cut a block in two (a patched level)."""
    return random_blocks((n,) * 3, 0.2, block_size=(2, 6), seed=seed, margin=1,
                         keep_free=[(0, 0, 0), (n - 1,) * 3])


MAP_CASES = {
    "2d-serpentine": lambda: serpentine_maze(96, corridor=4, wall=2),
    "3d-aligned-boxes": lambda: thick_boxes_3d(24, 5),
    "3d-cut-boxes": lambda: cut_boxes_3d(24, 6),
}


@pytest.mark.parametrize("boundary", ["neumann", "dirichlet"])
@pytest.mark.parametrize("make_map", MAP_CASES.values(), ids=MAP_CASES.keys())
def test_grid_level_gives_the_same_map_as_the_csr_level(make_map, boundary, monkeypatch):
    # the same operator on both paths; the maps agree to what rtol 1e-10 leaves (each has
    # relative residual <= 1e-10; the map's error is bounded by cond(A) times that, but it
    # is the descent that matters: the same path)
    blocked = make_map()
    g = GridGraph(blocked.shape)
    free = np.flatnonzero(~blocked.reshape(-1))
    maps = {}
    for structured in (False, True):
        monkeypatch.setattr(mg.GridMultigridSolver, "structured_coarse", structured)
        r = solve_activity(g, free[0], free[-1], blocked.reshape(-1), rtol=1e-10,
                           boundary=boundary)
        assert r.status == "converged" and r.residual <= 1e-10
        assert r.method == "multigrid"
        maps[structured] = r.activity
    h, _ = hierarchy(blocked, (False,) * blocked.ndim)
    assert h.first_csr == 2
    if make_map is MAP_CASES["3d-cut-boxes"]:
        assert isinstance(h.levels[1], PatchedGridLevel)
    scale = np.abs(maps[False]).max()
    np.testing.assert_allclose(maps[True], maps[False], atol=1e-6 * scale)


def test_a_broken_preconditioner_ends_with_a_status_not_a_hang(monkeypatch):
    # without max_iter, pcg stops at its cap: with an indefinite "preconditioner" (half of
    # the cycle's output negated) CG does not converge, and the solve must still return
    from planners import _graph_solver as gs
    from planners import _pcg

    monkeypatch.setattr(_pcg, "PCG_ITERATION_CAP", 25)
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


@pytest.mark.slow  # compiles a float32 variant of every kernel (~45 s on a cold cache)
@pytest.mark.parametrize("make_map", [MAP_CASES["2d-serpentine"], MAP_CASES["3d-cut-boxes"]],
                         ids=["2d-grid-level", "3d-patched-level"])
def test_single_precision_cycle_on_structured_levels(make_map, monkeypatch):
    # the cycle may run in float32 (cycle_dtype): every level, structured ones included,
    # gets a float32 copy, and the flexible outer CG still reaches rtol 1e-8 in float64
    monkeypatch.setattr(mg.GridMultigridSolver, "cycle_dtype", np.float32)
    blocked = make_map()
    free = np.flatnonzero(~blocked.reshape(-1))
    h, _ = hierarchy(blocked, (False,) * blocked.ndim)
    level = h.cycle_levels[1]
    assert h.first_csr == 2 and getattr(level, "grid", level).inv_diag.dtype == np.float32
    r = solve_activity(GridGraph(blocked.shape), free[0], free[-1], blocked.reshape(-1),
                       rtol=1e-8)
    assert r.status == "converged" and r.residual <= 1e-8
