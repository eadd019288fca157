"""The sparse direct solve of a coarse level (planners._coarse_direct): the envelope factor
and its solve against scipy/NumPy twins, grounding of singular components, the cost model's
bookkeeping, and the solver's maps with the direct level on and off."""

import functools

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spl
from hypothesis import given, settings
from hypothesis import strategies as st

from planners import GridGraph, random_blocks, serpentine_maze, solve_activity
from planners import _coarse_direct as cd
from planners import _graph_solver as gs
from planners import _multigrid as mg
from planners._solve import Problem, check_inputs

EPS = np.finfo(float).eps


# ---------------------------------------------------------------------------------------
# random levels
# ---------------------------------------------------------------------------------------
def random_level(rng, sizes, dirichlet, density=0.15):
    """A CSR level: one random connected-ish Laplacian block per entry of ``sizes`` (each
    block its own component or several), conductances in [0.5, 2]; block ``c`` gets a random
    excess (a Dirichlet clamp) where ``dirichlet[c]``."""
    blocks, excess = [], []
    for size, clamp in zip(sizes, dirichlet, strict=True):
        # a path keeps the block connected; random chords make it a general graph
        rows = list(range(size - 1))
        cols = list(range(1, size))
        extra = rng.random((size, size)) < density
        r, c = np.nonzero(np.triu(extra, 1))
        w = sp.coo_matrix(
            (rng.uniform(0.5, 2.0, len(rows) + r.size), (rows + list(r), cols + list(c))),
            shape=(size, size),
        ).tocsr()
        w = w + w.T
        lap = sp.diags(np.asarray(w.sum(axis=1)).ravel()) - w
        e = rng.uniform(0.0, 1.0, size) * (rng.random(size) < 0.3) if clamp else np.zeros(size)
        if clamp:
            e[rng.integers(size)] = 0.5  # at least one clamped node
        blocks.append(lap + sp.diags(e))
        excess.append(e)
    a = sp.block_diag(blocks, format="csr")
    return gs.CSRLevel.from_scipy(a, np.concatenate(excess))


def consistent_rhs(level, ground, rng):
    """A right-hand side that sums to zero on every pure-Neumann (grounded) component."""
    from scipy.sparse import csgraph

    b = rng.normal(size=level.n)
    _, labels = csgraph.connected_components(level.to_scipy(), directed=False)
    for comp in np.unique(labels[ground]):
        members = labels == comp
        b[members] -= b[members].mean()
    return b


LEVEL_CASES = {
    "one-neumann": ([30], [False]),
    "one-dirichlet": ([30], [True]),
    "three-neumann": ([12, 1, 20], [False, False, False]),  # a single node is its own piece
    "neumann-and-dirichlet": ([15, 25, 9], [False, True, False]),
}


@pytest.mark.parametrize("sizes, dirichlet", LEVEL_CASES.values(), ids=LEVEL_CASES.keys())
def test_ground_nodes_pick_one_node_per_singular_component(sizes, dirichlet):
    level = random_level(np.random.default_rng(1), sizes, dirichlet)
    ground = cd.ground_nodes(level)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    assert np.array_equal(np.flatnonzero(ground), starts[~np.asarray(dirichlet)])


@pytest.mark.parametrize("sizes, dirichlet", LEVEL_CASES.values(), ids=LEVEL_CASES.keys())
def test_envelope_factor_matches_dense_ldl(sizes, dirichlet):
    # NumPy twin of envelope_first and envelope_ldl: the dense Cholesky C of the permuted
    # grounded matrix gives L = C / diag(C), D = diag(C)^2; its nonzeros lie in the envelope
    level = random_level(np.random.default_rng(2), sizes, dirichlet)
    plan = cd.EnvelopePlan(level)
    factor = cd.SparseCoarsest(level, plan)
    a = cd.grounded_matrix(level.to_scipy(), plan.ground).toarray()
    pa = a[np.ix_(plan.order, plan.order)]
    n = level.n
    first = np.array([np.flatnonzero(pa[i, : i + 1])[0] for i in range(n)])
    assert np.array_equal(plan.first, first)
    c = np.linalg.cholesky(pa)
    d = np.diag(c) ** 2
    lower = c / np.diag(c)
    dense_env = np.zeros((n, n))
    for i in range(n):
        dense_env[i, first[i] : i] = factor.envelope[plan.ptr[i] : plan.ptr[i + 1]]
    # both are backward-stable factorisations of the same SPD matrix with O(1) entries and
    # a condition number below 1e4: entries agree to ~ n eps cond
    tol = n * EPS * np.linalg.cond(pa)
    np.testing.assert_allclose(dense_env, np.tril(lower, -1), atol=tol)
    np.testing.assert_allclose(1.0 / factor.inv_diag, d, rtol=tol)
    outside = np.tril(np.ones((n, n), dtype=bool), -1) & (np.arange(n)[None, :] < first[:, None])
    assert np.all(lower[outside] == 0.0)
    widths = np.arange(n) - first
    assert plan.size == widths.sum() + n and plan.flops == np.sum(widths**2)


def test_a_plan_is_reused_only_for_the_same_pattern_and_grounding():
    # the plan (ordering, envelope, grounded nodes) depends on the pattern and on which
    # components are pure Neumann, never on the conductances' values
    rng = np.random.default_rng(7)
    level = random_level(rng, [20, 14], [False, False])
    plan = cd.EnvelopePlan(level)
    a = level.to_scipy()
    scaled = gs.CSRLevel.from_scipy(a * 1.7, level.excess * 1.7)  # values only
    assert plan.reusable_for(scaled)
    fresh = cd.EnvelopePlan(scaled)
    for name in ("order", "first", "ptr", "ground"):
        np.testing.assert_array_equal(getattr(plan, name), getattr(fresh, name))
    clamp = level.excess.copy()
    clamp[25] = 0.5  # the second component clamped: it is no longer grounded
    clamped = gs.CSRLevel.from_scipy(a + sp.diags(clamp - level.excess), clamp)
    assert not plan.reusable_for(clamped)
    assert not plan.reusable_for(random_level(np.random.default_rng(8), [20, 14],
                                              [False, False]))  # another pattern
    assert not plan.reusable_for(random_level(rng, [20, 15], [False, False]))  # another n


@pytest.mark.parametrize("sizes, dirichlet", LEVEL_CASES.values(), ids=LEVEL_CASES.keys())
def test_compiled_solve_matches_splu_and_dense_grounded_solve(sizes, dirichlet):
    rng = np.random.default_rng(3)
    level = random_level(rng, sizes, dirichlet)
    factor = cd.SparseCoarsest(level)
    ground = factor.plan.ground
    b = consistent_rhs(level, ground, rng)
    x = np.empty(level.n)
    factor.solve(b, x)
    a = cd.grounded_matrix(level.to_scipy(), ground)
    cond = np.linalg.cond(a.toarray())
    # two backward-stable solves of one system differ by ~ cond eps |x|; 100 x as margin
    tol = 100 * cond * EPS * np.abs(x).max()
    b_grounded = np.where(ground, 0.0, b)
    np.testing.assert_allclose(x, spl.splu(a.tocsc()).solve(b_grounded), atol=tol)
    dense = np.empty(level.n)
    gs.DenseCoarsest(level).solve(b, dense)  # grounds the same nodes: the same answer
    np.testing.assert_allclose(x, dense, atol=tol)
    # a consistent right-hand side is solved exactly by the grounded solve
    residual = b - level.to_scipy() @ x
    assert np.abs(residual).max() <= tol * np.abs(level.to_scipy()).sum(axis=1).max()
    assert np.all(x[ground] == 0.0)


@settings(max_examples=40, deadline=None)
@given(
    sizes=st.lists(st.integers(1, 25), min_size=1, max_size=4),
    clamps=st.lists(st.booleans(), min_size=4, max_size=4),
    density=st.floats(0.0, 0.5),
    seed=st.integers(0, 2**31),
)
def test_solve_is_the_dense_grounded_solve_on_random_graphs(sizes, clamps, density, seed):
    rng = np.random.default_rng(seed)
    level = random_level(rng, sizes, clamps[: len(sizes)], density)
    factor = cd.SparseCoarsest(level)
    b = consistent_rhs(level, factor.plan.ground, rng)
    x, dense = np.empty(level.n), np.empty(level.n)
    factor.solve(b, x)
    gs.DenseCoarsest(level).solve(b, dense)
    cond = np.linalg.cond(cd.grounded_matrix(level.to_scipy(), factor.plan.ground).toarray())
    np.testing.assert_allclose(x, dense, atol=100 * cond * EPS * max(np.abs(x).max(), 1.0))


def test_solve_is_symmetric():
    # u . S v = v . S u up to rounding: the backward pass is the forward pass transposed,
    # each entry rounded ~once per pass (relative ~ n eps cond of the bilinear form)
    rng = np.random.default_rng(4)
    level = random_level(rng, [40, 30], [False, True])
    factor = cd.SparseCoarsest(level)
    u = consistent_rhs(level, factor.plan.ground, rng)
    v = consistent_rhs(level, factor.plan.ground, rng)
    su, sv = np.empty(level.n), np.empty(level.n)
    factor.solve(u, su)
    factor.solve(v, sv)
    assert u @ sv == pytest.approx(v @ su, rel=1e-12)


# ---------------------------------------------------------------------------------------
# the hierarchy with a direct level
# ---------------------------------------------------------------------------------------
def problem_of(blocked, boundary="neumann", ends=None):
    """The system of a grid map, plant and goal on ``ends`` (cells; default the first and
    the last free cell)."""
    g = GridGraph(blocked.shape)
    free = np.flatnonzero(~blocked.reshape(-1))
    source, sink = (int(free[0]), int(free[-1])) if ends is None else ends
    graph, src, snk, blk = check_inputs(g, source, sink, blocked.reshape(-1), boundary)
    return Problem(graph, src, snk, blk, boundary)


def operator_of(blocked, boundary="neumann", ends=None):
    return problem_of(blocked, boundary, ends).operator


def hierarchy_of(operator, monkeypatch, direct_level):
    """The grid solver's hierarchy on ``operator`` with the direct level forced at
    ``direct_level`` (an int; "first" or "coarsest" for the first CSR level or the coarsest
    level of the hierarchy without one; None for the cost model, False for none)."""
    monkeypatch.setattr(gs.AggregationHierarchy, "direct_coarse", direct_level is not False)
    monkeypatch.setattr(gs.AggregationHierarchy, "direct_level", None)
    if direct_level in ("first", "coarsest"):
        monkeypatch.setattr(gs.AggregationHierarchy, "direct_coarse", False)
        probe = mg.GridMultigridSolver(operator).hierarchy
        direct_level = probe.first_csr if direct_level == "first" else len(probe.levels) - 1
        monkeypatch.setattr(gs.AggregationHierarchy, "direct_coarse", True)
    if direct_level is not False:
        monkeypatch.setattr(gs.AggregationHierarchy, "direct_level", direct_level)
    solver = mg.GridMultigridSolver(operator)
    solver.hierarchy.scale = solver.correction_scale
    return solver.hierarchy


def small_serpentine():
    return serpentine_maze(64, corridor=4, wall=2)


def test_cost_model_picks_a_level_on_a_maze_and_none_on_a_3d_box_map(monkeypatch):
    # the model's purpose: a factor on the quasi-one-dimensional levels of a maze (their
    # envelope is ~n), the dense coarsest solve where the envelope grows like n^1.5 or more
    h = hierarchy_of(operator_of(serpentine_maze(256, corridor=8, wall=2)), monkeypatch, None)
    assert h.direct["level"] is not None and isinstance(h.coarsest, cd.SparseCoarsest)
    gains = {k: c[3] for k, c in h.direct["candidates"].items()}
    assert h.direct["level"] == max(gains, key=gains.get)
    assert len(h.levels) == h.direct["level"] + 1
    box = random_blocks((32,) * 3, 0.15, block_size=(2, 6), seed=0, margin=2,
                        keep_free=[(0, 0, 0), (31, 31, 31)])
    h = hierarchy_of(operator_of(box), monkeypatch, None)
    assert h.direct["level"] is None and isinstance(h.coarsest, gs.DenseCoarsest)


def test_switched_off_keeps_the_dense_coarsest(monkeypatch):
    h = hierarchy_of(operator_of(small_serpentine()), monkeypatch, False)
    assert h.direct is None and isinstance(h.coarsest, gs.DenseCoarsest)
    assert h.levels[-1].n <= gs.AggregationHierarchy.coarsest_size


def test_level_visits_count_the_cycle(monkeypatch):
    # level_visits against a count of the Python cycle's visits (the compiled path off)
    h = hierarchy_of(operator_of(small_serpentine()), monkeypatch, 3)
    h._packed = None
    counts = np.zeros(len(h.levels), dtype=int)
    for j, level in enumerate(h.levels[:-1]):
        original = level.smooth_restrict

        def counted(*args, _j=j, _f=original, **kw):
            counts[_j] += 1
            return _f(*args, **kw)

        monkeypatch.setattr(level, "smooth_restrict", counted, raising=False)
    original_solve = h.coarsest.solve

    def counted_solve(b, out):
        counts[-1] += 1
        original_solve(b, out)

    monkeypatch.setattr(h.coarsest, "solve", counted_solve)
    n = h.levels[0].n
    h.precondition(np.random.default_rng(5).normal(size=n), np.empty(n))
    visits = cd.level_visits(h)
    k = len(h.levels) - 1
    assert np.array_equal(counts[:k], visits[:k]) and counts[k] == visits[k - 1]


@pytest.mark.parametrize("boundary", ["neumann", "dirichlet"])
def test_compiled_cycle_equals_the_python_cycle(monkeypatch, boundary):
    # the factor's arrays reach the compiled recursive cycle intact: bit for bit the same
    # correction as the Python cycle over the same levels and kernels
    h = hierarchy_of(operator_of(small_serpentine(), boundary), monkeypatch, 3)
    f = h.first_csr
    x, b = h.work[f]
    rhs = np.random.default_rng(6).normal(size=b.size)
    b[:] = rhs
    x[:] = 0.0
    h._cycle(f, x, b)
    compiled = x.copy()
    packed, h._packed = h._packed, None
    b[:] = rhs
    x[:] = 0.0
    h._cycle(f, x, b)
    h._packed = packed
    np.testing.assert_array_equal(compiled, x)


PRECONDITIONER_MAPS = {
    "random-33x30": lambda rng: rng.random((33, 30)) < 0.2,
    "serpentine": lambda rng: small_serpentine(),
    "3d-random": lambda rng: rng.random((9, 10, 12)) < 0.15,
}


@pytest.mark.parametrize("level", ["first", "coarsest", None])
@pytest.mark.parametrize("name", PRECONDITIONER_MAPS.keys())
def test_preconditioner_with_a_direct_level_is_symmetric_positive(
    name, level, monkeypatch, check_symmetric_positive
):
    # CG needs B symmetric positive definite: the factor's solve is symmetric up to
    # rounding, like the dense coarsest solve it replaces (the fixture's rel 1e-10)
    rng = np.random.default_rng(7)
    blocked = PRECONDITIONER_MAPS[name](rng)
    blocked.reshape(-1)[[0, 1]] = False
    operator = operator_of(blocked, ends=(0, 1))
    h = hierarchy_of(operator, monkeypatch, level)
    if level is not None:
        assert isinstance(h.coarsest, cd.SparseCoarsest)
    check_symmetric_positive(h, operator.unknown, rng)


def lambda_min(a):
    """Smallest non-zero eigenvalue of the symmetric semi-definite ``a`` (the two eigenvalues
    nearest a small negative shift: the null space's zero, if any, and the one we want)."""
    vals = np.sort(spl.eigsh(a.tocsc(), k=2, sigma=-1e-6, which="LM", return_eigenvectors=False))
    return vals[vals > 1e-9 * np.abs(a).sum(axis=1).max()][0]


def solve(blocked, boundary, rtol):
    g = GridGraph(blocked.shape)
    free = np.flatnonzero(~blocked.reshape(-1))
    return solve_activity(g, int(free[0]), int(free[-1]), blocked, boundary=boundary, rtol=rtol)


def box_map(n):
    return random_blocks((n,) * 3, 0.15, block_size=(2, 6), seed=0, margin=2,
                         keep_free=[(0, 0, 0), (n - 1,) * 3])


MAPS = {
    "serpentine-128": lambda: serpentine_maze(128, corridor=8, wall=2),
    "blocks-128": lambda: random_blocks(128, 0.2, block_size=(2, 16), seed=0, margin=2,
                                        keep_free=[(0, 0), (127, 127)]),
    "boxes-24": lambda: box_map(24),
    "serpentine-256": lambda: serpentine_maze(256, corridor=8, wall=2),
    "blocks-256": lambda: random_blocks(256, 0.2, block_size=(2, 32), seed=0, margin=2,
                                        keep_free=[(0, 0), (255, 255)]),
}
SLOW_MAPS = {"serpentine-256", "blocks-256"}  # lambda_min takes ~0.6 s each there


@functools.cache
def map_and_lambda(name, boundary):
    """(blocked, |rhs|, lambda_min) of a map's system, computed once per map."""
    blocked = MAPS[name]()
    problem = problem_of(blocked, boundary)
    return blocked, np.linalg.norm(problem.rhs), lambda_min(problem.operator.csr())


@pytest.mark.parametrize("level", ["first", None], ids=["first-csr", "model"])
@pytest.mark.parametrize("boundary", ["neumann", "dirichlet"])
@pytest.mark.parametrize(
    "name",
    [pytest.param(n, marks=[pytest.mark.slow] if n in SLOW_MAPS else []) for n in MAPS],
)
def test_maps_equal_with_and_without_the_direct_level(name, boundary, level, monkeypatch):
    rtol = 1e-8
    blocked, rhs_norm, lam = map_and_lambda(name, boundary)
    monkeypatch.setattr(gs.AggregationHierarchy, "direct_coarse", False)
    first = mg.GridMultigridSolver(operator_of(blocked, boundary)).hierarchy.first_csr
    off = solve(blocked, boundary, rtol)
    monkeypatch.setattr(gs.AggregationHierarchy, "direct_coarse", True)
    monkeypatch.setattr(gs.AggregationHierarchy, "direct_level", first if level else None)
    on = solve(blocked, boundary, rtol)
    # (iteration counts are the benchmark's business: an exact solve under the 1.9-scaled
    # correction is not always better than the W-cycle tail, 8 -> 9 on one of these maps)
    assert on.status == off.status == "converged"
    # both maps solve the system to rtol, so each is within |r| / lambda_min of the exact
    # map; the factor 2 covers the renormalisation (min = 0) of both maps
    bound = 2 * (on.residual + off.residual) * rhs_norm / lam
    assert np.abs(on.activity - off.activity).max() <= bound + 1e-12 * np.ptp(off.activity)
