"""Equilibrium activity maps: fast solvers against the direct solve, physics invariants,
and every kernel against its NumPy twin."""

import numpy as np
import pytest
import scipy.ndimage as ndi
from _levels import counts_on, level_on
from hypothesis import given, settings
from hypothesis import strategies as st

from planners import Graph, GridGraph, solve_activity
from planners import _aggregation as agg
from planners import _block_setup as bs
from planners import _graph_solver as gs
from planners import _multigrid as mg
from planners import _solver_reference as ref
from planners._solve import Problem, check_inputs

FAST = ["multigrid", "amg"]


# ---------------------------------------------------------------------------------------
# maps
# ---------------------------------------------------------------------------------------
def serpentine(shape, corridor=2, wall=1):
    """Horizontal walls with a gap alternating left/right: one long corridor."""
    blocked = np.zeros(shape, dtype=bool)
    left = True
    for r in range(corridor, shape[0] - 1, corridor + wall):
        blocked[r : r + wall] = True
        gap = slice(0, corridor) if left else slice(-corridor, None)
        blocked[r : r + wall, gap] = False
        left = not left
    return blocked


def dfs_maze(cells, rng):
    """A perfect maze (one path between any two cells) on a (2k+1) x (2k+1) grid."""
    n = 2 * cells + 1
    blocked = np.ones((n, n), dtype=bool)
    seen = np.zeros((cells, cells), dtype=bool)
    stack = [(0, 0)]
    seen[0, 0] = True
    blocked[1, 1] = False
    while stack:
        i, j = stack[-1]
        options = [
            (i + di, j + dj)
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))
            if 0 <= i + di < cells and 0 <= j + dj < cells and not seen[i + di, j + dj]
        ]
        if not options:
            stack.pop()
            continue
        a, b = options[rng.integers(len(options))]
        seen[a, b] = True
        blocked[2 * a + 1, 2 * b + 1] = False
        blocked[i + a + 1, j + b + 1] = False
        stack.append((a, b))
    return blocked


def free_pair(blocked, rng):
    free = np.flatnonzero(~blocked.reshape(-1))
    a, b = rng.choice(free, size=2, replace=False)
    return int(a), int(b)


# ---------------------------------------------------------------------------------------
# oracles
# ---------------------------------------------------------------------------------------
def system_residual(result):
    """Relative residual of a map, recomputed from the graph's own Laplacian."""
    g = result.graph
    a = result.activity
    if result.boundary == "neumann":
        lap = g.laplacian(~result.reached)
        r = (result.source - result.sink - lap @ a)[result.reached]
        return np.linalg.norm(r) / np.linalg.norm((result.source - result.sink)[result.reached])
    unknown = result.reached & ~(result.sink > 0)
    lap = g.laplacian()
    r = (0.0 - lap @ a)[unknown]  # harmonic between the clamps
    rhs = g.adjacency_matvec(result.blocked.astype(float))
    norm = np.linalg.norm(rhs[unknown])
    return np.linalg.norm(r) / norm if norm > 0 else np.linalg.norm(r)  # no wall: flat map


def residual_rounding(result):
    """Size of the rounding in an evaluation of the relative residual ``|b - A a| / |b|``:
    each row of ``A a`` sums k + 1 products (k neighbours) and the map's normalising shift
    rounds every entry of ``a`` once more, k + 2 roundings of size eps |A| |a| per row. The
    worst case adds them up (k + 2); independent roundings add in quadrature (sqrt(k + 2)),
    which is what two evaluations in different orders differ by; twice that as a margin."""
    g = result.graph
    lap = abs(g.laplacian(~result.reached if result.boundary == "neumann" else None))
    k = int(np.diff(lap.tocsr().indptr).max())
    b = (result.source - result.sink)[result.reached]
    if result.boundary != "neumann":
        b = g.adjacency_matvec(result.blocked.astype(float))[result.reached]
    norm_b = np.linalg.norm(b)
    spread = np.linalg.norm((lap @ np.abs(result.activity))[result.reached])
    eps = np.finfo(float).eps
    return 2 * np.sqrt(k + 2) * eps * spread / norm_b if norm_b > 0 else 1e-14


def error_bound(result, other):
    """Bound on max |map - other| from both residuals: |e| <= ||r|| / lambda_min.

    lambda_min is the smallest non-zero eigenvalue of the system's operator (dense, so only
    for small problems); the factor 2 covers the renormalisation (min = 0) of both maps.
    """
    graph, src, snk, blocked = check_inputs(
        result.graph, result.source, result.sink, result.blocked, result.boundary
    )
    problem = Problem(graph, src, snk, blocked, result.boundary)
    a = problem.operator.csr().toarray()
    eig = np.linalg.eigvalsh(a)
    lam = eig[eig > 1e-9 * eig[-1]][0]
    rhs_norm = np.linalg.norm(problem.rhs)
    total = (result.residual + other.residual) * rhs_norm
    return 2 * total / lam + 1e-12 * max(1.0, np.ptp(other.activity))


def check_against_direct(graph, source, sink, blocked, method, boundary="neumann", rtol=1e-10):
    fast = solve_activity(graph, source, sink, blocked, method=method, boundary=boundary, rtol=rtol)
    exact = solve_activity(graph, source, sink, blocked, method="direct", boundary=boundary)
    assert fast.reachable == exact.reachable
    if not exact.reachable:
        assert fast.status == "unreachable"
        return fast, exact
    assert fast.status == "converged", fast
    assert fast.residual <= rtol
    # the reported residual is the true one (independently recomputed), to within what two
    # evaluations of b - A a can differ by in floating point (near the floor of a long maze,
    # whose map is large, that is more than 1e-3 of the residual itself)
    assert system_residual(fast) == pytest.approx(
        fast.residual, rel=1e-3, abs=residual_rounding(fast)
    )
    err = np.abs(fast.activity - exact.activity).max()
    assert err <= error_bound(fast, exact), (err, error_bound(fast, exact))
    return fast, exact


# ---------------------------------------------------------------------------------------
# fast solvers vs direct
# ---------------------------------------------------------------------------------------
@settings(max_examples=25, deadline=None)
@given(
    n0=st.integers(3, 22),
    n1=st.integers(3, 22),
    density=st.floats(0.0, 0.45),
    periodic_bits=st.integers(0, 3),
    boundary=st.sampled_from(["neumann", "dirichlet"]),
    method=st.sampled_from(FAST),
    seed=st.integers(0, 2**31),
)
def test_fast_matches_direct_on_random_obstacle_fields(
    n0, n1, density, periodic_bits, boundary, method, seed
):
    rng = np.random.default_rng(seed)
    g = GridGraph((n0, n1), periodic=(bool(periodic_bits & 1), bool(periodic_bits & 2)))
    blocked = rng.random(g.n_nodes) < density
    if blocked.sum() > g.n_nodes - 2:
        blocked[:2] = False
    s, t = free_pair(blocked, rng)
    check_against_direct(g, s, t, blocked, method, boundary)


def gaussian_weights(graph, centre, width, blocked):
    d2 = ((graph.positions - centre) ** 2).sum(axis=1)
    w = np.exp(-d2 / (2 * width**2))
    w[blocked | (w < 1e-3)] = 0.0
    return w


def _scenarios():
    rng = np.random.default_rng(11)
    out = {}
    b = dfs_maze(12, rng)
    out["dfs-maze"] = (GridGraph(b.shape), b.reshape(-1), "corner")
    b = serpentine((31, 37))
    out["serpentine"] = (GridGraph(b.shape), b.reshape(-1), "corner")
    g = GridGraph((9, 10, 11))
    out["3d-random"] = (g, rng.random(g.n_nodes) < 0.25, "random")
    g = GridGraph((8, 9, 7), periodic=True)
    out["3d-torus-odd"] = (g, rng.random(g.n_nodes) < 0.2, "random")
    g = GridGraph((5, 6, 4, 5), periodic=(False, True, False, False))
    out["4d"] = (g, rng.random(g.n_nodes) < 0.2, "random")
    g = GridGraph((12, 40), spacing=(0.5, 2.0))
    out["anisotropic"] = (g, rng.random(g.n_nodes) < 0.2, "random")
    g = GridGraph((30, 30))
    out["coarse-coded"] = (g, rng.random(g.n_nodes) < 0.15, "gaussian")
    return out


SCENARIOS = _scenarios()


@pytest.mark.parametrize("method", FAST)
@pytest.mark.parametrize("boundary", ["neumann", "dirichlet"])
@pytest.mark.parametrize("name", SCENARIOS.keys())
def test_fast_matches_direct_on_scenarios(name, boundary, method):
    g, blocked, placement = SCENARIOS[name]
    blocked = blocked.copy()
    rng = np.random.default_rng(5)
    if placement == "corner":
        s, t = 0, g.n_nodes - 1
        free = np.flatnonzero(~blocked)
        s, t = int(free[0]), int(free[-1])
    elif placement == "random":
        s, t = free_pair(blocked, rng)
    else:
        s = gaussian_weights(g, g.positions[95], 1.5, blocked)
        t = gaussian_weights(g, g.positions[800], 2.0, blocked)
    check_against_direct(g, s, t, blocked, method, boundary)


def delaunay_graph(n, rng):
    from scipy.spatial import Delaunay

    pts = rng.random((n, 2))
    tri = Delaunay(pts).simplices
    edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]])
    length = np.linalg.norm(pts[edges[:, 0]] - pts[edges[:, 1]], axis=1)
    return Graph(pts, edges, 1.0 / length)


@pytest.mark.parametrize("boundary", ["neumann", "dirichlet"])
@pytest.mark.parametrize("method", FAST)
def test_fast_matches_direct_on_a_learned_like_graph(method, boundary):
    rng = np.random.default_rng(2)
    g = delaunay_graph(700, rng)
    blocked = (np.abs(g.positions[:, 0] - 0.5) < 0.06) & (g.positions[:, 1] < 0.8)
    s = int(np.argmin(np.linalg.norm(g.positions - [0.1, 0.1], axis=1)))
    t = int(np.argmin(np.linalg.norm(g.positions - [0.9, 0.1], axis=1)))
    if method == "multigrid":
        with pytest.raises(ValueError, match="does not support"):
            solve_activity(g, s, t, blocked, method=method)
        return
    check_against_direct(g, s, t, blocked, method, boundary)


def test_large_maze_multigrid_converges_in_few_iterations():
    # the point of multigrid: iteration counts that do not explode on a long corridor
    # (a 128 x 128 serpentine with a path of ~5000 cells; plain CG needs thousands)
    b = serpentine((128, 128), corridor=3)
    g = GridGraph(b.shape)
    free = np.flatnonzero(~b.reshape(-1))
    r = solve_activity(g, int(free[0]), int(free[-1]), b, method="multigrid", rtol=1e-8)
    assert r.status == "converged" and r.residual <= 1e-8
    assert r.iterations <= 40
    assert system_residual(r) == pytest.approx(r.residual, rel=1e-3)


# ---------------------------------------------------------------------------------------
# physics of the map
# ---------------------------------------------------------------------------------------
def neighbour_extremes(graph, a, live):
    adj = graph.adjacency(~live).tocsr()
    lo = np.full(graph.n_nodes, np.inf)
    hi = np.full(graph.n_nodes, -np.inf)
    rows = np.repeat(np.arange(graph.n_nodes), np.diff(adj.indptr))
    np.minimum.at(lo, rows, a[adj.indices])
    np.maximum.at(hi, rows, a[adj.indices])
    return lo, hi


@settings(max_examples=25, deadline=None)
@given(
    n=st.integers(4, 20),
    density=st.floats(0.0, 0.4),
    seed=st.integers(0, 2**31),
    coarse=st.booleans(),
)
def test_maximum_principle_and_conservation(n, density, seed, coarse):
    rng = np.random.default_rng(seed)
    g = GridGraph((n, n + 3))
    blocked = rng.random(g.n_nodes) < density
    blocked[:2] = False
    s, t = free_pair(blocked, rng)
    if coarse:  # plant on several nodes with graded weights
        s = np.zeros(g.n_nodes)
        s[g.adjacency(blocked)[t].indices] = 1.0  # around the goal: a hard case
        s[t] = 0
        if not s.any():
            return
    r = solve_activity(g, s, t, blocked, method="multigrid", rtol=1e-11)
    if not r.reachable:
        return
    a = r.activity
    live = r.reached
    scale = np.ptp(a[live])
    tol = 1e-8 * max(scale, 1.0)  # residual 1e-11 over a map of this size
    # global: the max is attained at a plant node, the min at a goal node (a quiet node may
    # tie with them, e.g. one reachable only through plant nodes, but never exceed them)
    assert a[r.source > 0].max() >= a[live].max() - tol
    assert a[r.sink > 0].min() <= a[live].min() + tol
    assert a[live].min() == 0.0  # normalisation
    # local: a node without inflow/outflow lies between its neighbours (discrete harmonic)
    lo, hi = neighbour_extremes(g, a, live)
    quiet = live & (r.source == 0) & (r.sink == 0) & np.isfinite(lo)
    assert np.all(a[quiet] <= hi[quiet] + tol)
    assert np.all(a[quiet] >= lo[quiet] - tol)
    # conservation: the flux leaving the plant nodes is the inflow, Kirchhoff elsewhere
    flux = r.edge_flux()
    e = g.edges
    net = np.bincount(e[:, 0], weights=flux, minlength=g.n_nodes) - np.bincount(
        e[:, 1], weights=flux, minlength=g.n_nodes
    )
    np.testing.assert_allclose(net[live], (r.source - r.sink)[live], atol=1e-9)
    if not coarse:
        assert net[s] == pytest.approx(1.0, abs=1e-9)
    assert np.all(np.isfinite(a))
    assert np.all(a[~live] == a[live].max())  # blocked/unreached hold the high value


def test_unreachable_goal_gives_status_not_blowup():
    g = GridGraph((10, 10))
    blocked = np.zeros((10, 10), dtype=bool)
    blocked[:, 5] = True  # a wall across the grid
    for method in ["direct", *FAST]:
        r = solve_activity(g, g.index((2, 2)), g.index((7, 8)), blocked, method=method)
        assert not r.reachable and r.status == "unreachable"
        assert np.all(np.isfinite(r.activity)) and not r.reached.any()
        assert np.all(r.edge_flux() == 0)


def test_periodic_axis_reconnects_what_a_wall_separates():
    blocked = np.zeros((10, 10), dtype=bool)
    blocked[:, 5] = True
    g = GridGraph((10, 10), periodic=(False, True))  # around the back of the wall
    r = solve_activity(g, g.index((2, 2)), g.index((7, 8)), blocked, method="multigrid")
    assert r.reachable and r.status == "converged"


def test_weight_in_a_cut_off_component_is_dropped_and_reported():
    g = GridGraph((8, 8))
    blocked = np.zeros((8, 8), dtype=bool)
    blocked[:, 4] = True
    source = np.zeros(64)
    source[[g.index((1, 1)), g.index((1, 6))]] = [1.0, 3.0]  # one node on each side
    r = solve_activity(g, source, g.index((6, 1)), blocked, method="direct")
    assert r.reachable and "dropped" in r.message
    assert r.source.sum() == pytest.approx(1.0) and r.source[g.index((1, 6))] == 0


def test_dirichlet_clamps_obstacles_high_and_goal_low():
    rng = np.random.default_rng(8)
    g = GridGraph((20, 25))
    blocked = rng.random(g.n_nodes) < 0.2
    blocked[[0, g.n_nodes - 1]] = False
    r = solve_activity(g, 0, g.n_nodes - 1, blocked, method="multigrid", boundary="dirichlet")
    assert r.reachable
    assert np.all(r.activity[blocked] == 1.0) and r.activity[g.n_nodes - 1] == 0.0
    assert np.all(r.activity[r.reached] >= 0.0)  # minimum principle: nothing below the goal


def descent_path(graph, result, start, steps=10_000):
    path = [start]
    adj = graph.adjacency(~result.reached).tocsr()
    while result.sink[path[-1]] == 0 and len(path) < steps:
        i = path[-1]
        nb = adj.indices[adj.indptr[i] : adj.indptr[i + 1]]
        j = nb[np.argmin(result.activity[nb])]
        if result.activity[j] >= result.activity[i]:
            break
        path.append(int(j))
    return path


def test_neumann_paths_hug_walls_dirichlet_paths_keep_clearance():
    # a wall between plant and goal: Neumann descent rounds its end tightly, the Dirichlet
    # field (walls are level lines at the high value) pushes the path away from it
    g = GridGraph((41, 41))
    blocked = np.zeros((41, 41), dtype=bool)
    blocked[0:30, 19:22] = True
    s, t = g.index((5, 5)), g.index((5, 35))
    clearance = ndi.distance_transform_edt(~blocked).reshape(-1)
    closest = {}
    for boundary in ("neumann", "dirichlet"):
        r = solve_activity(g, s, t, blocked, boundary=boundary)
        path = descent_path(g, r, s)
        assert path[-1] == t  # descent reaches the goal in both
        closest[boundary] = clearance[path].min()
    assert closest["neumann"] < closest["dirichlet"]


def test_warm_initial_and_budgets():
    g = GridGraph((48, 48))
    rng = np.random.default_rng(0)
    blocked = rng.random(g.n_nodes) < 0.2
    blocked[[0, g.n_nodes - 1]] = False
    cold = solve_activity(g, 0, g.n_nodes - 1, blocked, method="multigrid")
    again = solve_activity(g, 0, g.n_nodes - 1, blocked, method="multigrid", initial=cold.activity)
    assert again.iterations == 0 and again.status == "converged"  # already a solution
    capped = solve_activity(g, 0, g.n_nodes - 1, blocked, method="multigrid", max_iter=2)
    assert capped.status == "max_iter" and capped.iterations == 2
    assert cold.residual < capped.residual < 1.0
    timed = solve_activity(g, 0, g.n_nodes - 1, blocked, method="multigrid", time_budget=1e-9)
    assert timed.status == "time_budget" and np.all(np.isfinite(timed.activity))


def test_direct_solver_on_one_node_component_with_plant_and_goal():
    g = GridGraph((3, 3))
    blocked = np.ones(9, dtype=bool)
    blocked[4] = False  # one isolated free node holding both
    r = solve_activity(g, 4, 4, blocked, method="direct")
    assert r.reachable and np.all(r.activity == 0) and r.residual == 0


# ---------------------------------------------------------------------------------------
# kernels vs their NumPy twins
# ---------------------------------------------------------------------------------------
def random_level(shape, periodic, rng, dirichlet=False):
    """A structured level: random conductances, some edges cut, consistent diagonal.

    2-D kernels take any conductance per edge; 3-D ones one per axis (a grid's
    ``axis_conductance``), so there the random value is drawn once per axis.
    """
    active = rng.random(shape) > 0.2
    return (active, *level_on(active, periodic, rng, 0.1, dirichlet, per_edge=len(shape) == 2))


def counts_level(shape, periodic, rng, dirichlet=False):
    """A 3-D block-grid level: 0-4 edges of one conductance per axis across each face
    (uint16 counts, 3 bits per axis), as :mod:`planners._grid_coarse` builds it."""
    active, _, excess, conds = random_level(shape, periodic, rng, dirichlet)
    diag, conds, edges = counts_on(active, excess, conds, rng)
    return active, diag, excess, conds, mg.GridLevel(shape, diag, excess, None, edges=edges)


LEVEL_CASES = {
    "2d": ((9, 12), (False, False), False),
    "2d-even-periodic": ((8, 10), (True, True), False),
    "3d": ((5, 6, 7), (False, False, False), False),
    "3d-even-periodic": ((4, 6, 8), (True, False, True), False),
    "3d-counts": ((5, 6, 7), (False, False, False), True),
    "3d-counts-even-periodic": ((4, 6, 8), (True, False, True), True),
}


@pytest.mark.parametrize("dirichlet", [False, True], ids=["neumann", "dirichlet"])
@pytest.mark.parametrize("shape, periodic, counts", LEVEL_CASES.values(), ids=LEVEL_CASES.keys())
def test_structured_kernels_match_numpy(shape, periodic, counts, dirichlet):
    rng = np.random.default_rng(21)
    if counts:
        active, diag, excess, conds, level = counts_level(shape, periodic, rng, dirichlet)
        assert level.mask.dtype == np.uint16 and np.any(level.mask >> 1 & 3)  # counts > 1
    else:
        active, diag, excess, conds = random_level(shape, periodic, rng, dirichlet)
        level = mg.GridLevel(shape, diag, excess, conds)
    a = ref.stencil_csr(diag, conds)
    x = rng.normal(size=level.n) * active.reshape(-1)
    b = rng.normal(size=level.n) * active.reshape(-1)
    out = np.empty(level.n)
    xax = level.matvec(x, out)
    np.testing.assert_allclose(out, a @ x, atol=1e-12)
    assert xax == pytest.approx(x @ (a @ x))
    level.residual(x, b, out)
    np.testing.assert_allclose(out, b - a @ x, atol=1e-12)
    # the residual with both norms from its one pass: the same residual, the same norms
    fused = np.full(level.n, np.nan)
    rr, bb = level.residual_norms(x, b, fused)
    np.testing.assert_array_equal(fused, out)
    assert rr == pytest.approx(out @ out, rel=1e-13) and bb == pytest.approx(b @ b, rel=1e-13)
    # smoothing: red-black Gauss-Seidel sweep and its adjoint
    for reverse in (False, True):
        y = x.copy()
        level.smooth(y, b, reverse)
        expect = ref.red_black_numpy(
            x.reshape(shape), b.reshape(shape), level.inv_diag, conds, reverse
        )
        np.testing.assert_allclose(y, expect.reshape(-1), atol=1e-12)
    # aggregation: connected pieces of 2x2(x2) blocks
    shape3 = (1,) * (3 - len(shape)) + tuple(shape)
    c3 = [np.zeros(shape3)] * (3 - len(shape)) + [c.reshape(shape3) for c in conds]
    aggregate, n_agg, coords = bs.block_aggregate(active.reshape(shape3), *c3)
    expect = ref.block_pieces_numpy(active, conds)
    np.testing.assert_array_equal(
        ref.canonical_partition(aggregate), ref.canonical_partition(expect)
    )
    assert n_agg == len(set(expect[expect >= 0]))
    # several sweeps are pipelined over the rows: exactly the sweeps one after another
    for reverse in (False, True):
        y = x.copy()
        level.smooth(y, b, reverse, 3)
        expect = x.reshape(shape)
        for _ in range(3):
            expect = ref.red_black_numpy(expect, b.reshape(shape), level.inv_diag, conds, reverse)
        np.testing.assert_allclose(y, expect.reshape(-1), atol=1e-12)
    # fused kernels: sweeps + residual restriction, prolongation + reverse sweeps
    for sweeps in (1, 2):
        y = x.copy()
        coarse = np.empty(n_agg)
        level.smooth_restrict(y, b, sweeps, aggregate, coarse)
        expect_x, expect_c = ref.smooth_restrict_numpy(
            x.reshape(shape), b.reshape(shape), diag, conds, sweeps, aggregate, n_agg
        )
        np.testing.assert_allclose(y, expect_x.reshape(-1), atol=1e-12)
        np.testing.assert_allclose(coarse, expect_c, atol=1e-12)
        # the cycle's first visit starts from zero whatever the vector holds (even NaN)
        y = np.full(level.n, np.nan)
        level.smooth_restrict(y, b, sweeps, aggregate, coarse, zero_start=True)
        expect_x, expect_c = ref.smooth_restrict_numpy(
            np.zeros(shape), b.reshape(shape), diag, conds, sweeps, aggregate, n_agg
        )
        np.testing.assert_allclose(y, expect_x.reshape(-1), atol=1e-12)
        np.testing.assert_allclose(coarse, expect_c, atol=1e-12)
        correction = rng.normal(size=n_agg)
        y = x.copy()
        level.prolong_smooth(y, b, sweeps, aggregate, correction, 1.9)
        expect_x = ref.prolong_smooth_numpy(
            x.reshape(shape), b.reshape(shape), diag, conds, sweeps, aggregate, correction, 1.9
        )
        np.testing.assert_allclose(y, expect_x.reshape(-1), atol=1e-12)
    # restriction of the residual and the Galerkin coarse operator
    coarse = np.empty(n_agg)
    level.residual_restrict(x, b, aggregate, coarse)
    np.testing.assert_allclose(
        coarse,
        np.bincount(
            aggregate[aggregate >= 0], weights=(b - a @ x)[aggregate >= 0], minlength=n_agg
        ),
        atol=1e-12,
    )
    galerkin = level.galerkin(aggregate, n_agg)
    np.testing.assert_allclose(
        galerkin.to_scipy().toarray(),
        ref.galerkin_scipy(a, aggregate, n_agg).toarray(),
        atol=1e-12,
    )
    np.testing.assert_allclose(
        galerkin.excess,
        np.bincount(
            aggregate[aggregate >= 0], weights=excess.reshape(-1)[aggregate >= 0], minlength=n_agg
        ),
        atol=1e-12,
    )


def test_3d_level_needs_one_conductance_per_axis():
    rng = np.random.default_rng(22)
    active, diag, excess, conds = random_level((4, 5, 6), (False,) * 3, rng)
    conds[1] = conds[1] * np.where(rng.random(conds[1].shape) < 0.5, 1.0, 2.0)
    with pytest.raises(ValueError, match=r"conductances\[1\] must take one non-zero value"):
        mg.GridLevel((4, 5, 6), diag, excess, conds)


@pytest.mark.parametrize(
    "shape, periodic",
    [((7, 9), (True, True)), ((6, 9), (False, True)), ((4, 5, 7), (False, True, True))],
    ids=["2d-odd-periodic", "2d-odd-seam-inner", "3d-odd-periodic"],
)
def test_zero_start_on_odd_periodic_grids(shape, periodic):
    # an odd periodic axis puts two wrap neighbours in one colour: the cheap first half-sweep
    # from zero is not valid there, and the level must fall back to zeroing x itself
    rng = np.random.default_rng(23)
    active, diag, excess, conds = random_level(shape, periodic, rng, False)
    level = mg.GridLevel(shape, diag, excess, conds)
    shape3 = (1,) * (3 - len(shape)) + tuple(shape)
    c3 = [np.zeros(shape3)] * (3 - len(shape)) + [c.reshape(shape3) for c in conds]
    aggregate, n_agg, _ = bs.block_aggregate(active.reshape(shape3), *c3)
    b = rng.normal(size=level.n) * active.reshape(-1)
    y, z = np.full(level.n, np.nan), np.zeros(level.n)
    cy, cz = np.empty(n_agg), np.empty(n_agg)
    level.smooth_restrict(y, b, 2, aggregate, cy, zero_start=True)
    level.smooth_restrict(z, b, 2, aggregate, cz)
    np.testing.assert_array_equal(y, z)
    np.testing.assert_array_equal(cy, cz)


def random_csr_level(n, rng):
    g = delaunay_graph(n, rng)
    lap = g.laplacian(rng.random(n) < 0.1)
    lap = lap + 0.1 * rng.random() * __import__("scipy").sparse.eye(n)  # some excess
    return g, lap.tocsr()


def test_csr_kernels_match_scipy():
    rng = np.random.default_rng(31)
    g, a = random_csr_level(300, rng)
    level = gs.CSRLevel.from_scipy(a)
    np.testing.assert_allclose(level.to_scipy().toarray(), a.toarray())
    x, b = rng.normal(size=300), rng.normal(size=300)
    out = np.empty(300)
    assert level.matvec(x, out) == pytest.approx(x @ (a @ x))
    np.testing.assert_allclose(out, a @ x, atol=1e-12)
    level.residual(x, b, out)
    np.testing.assert_allclose(out, b - a @ x, atol=1e-12)
    fused = np.full(300, np.nan)
    rr, bb = level.residual_norms(x, b, fused)
    np.testing.assert_array_equal(fused, out)
    assert rr == pytest.approx(out @ out, rel=1e-13) and bb == pytest.approx(b @ b, rel=1e-13)
    active = a.diagonal() > 0  # rows of blocked nodes are empty: GS leaves them at 0
    for reverse in (False, True):
        y = x * active
        level.smooth(y, b, reverse)
        sub = a[active][:, active]
        expect = ref.gauss_seidel_scipy(sub, (x * active)[active], b[active], reverse)
        np.testing.assert_allclose(y[active], expect, atol=1e-10)
    aggregate, n_agg = agg.csr_greedy_aggregate(level.indptr, level.indices, level.data)
    expect, n_expect = ref.greedy_aggregate_python(level.to_scipy())
    np.testing.assert_array_equal(aggregate, expect)
    assert n_agg == n_expect
    coarse = level.galerkin(aggregate, n_agg)
    np.testing.assert_allclose(
        coarse.to_scipy().toarray(),
        ref.galerkin_scipy(a, aggregate, n_agg).toarray(),
        atol=1e-12,
    )
    restricted = np.empty(n_agg)
    level.residual_restrict(x, b, aggregate, restricted)
    np.testing.assert_allclose(restricted, np.bincount(aggregate, weights=b - a @ x), atol=1e-12)


def test_aggregates_are_connected():
    # the property that makes aggregation robust in mazes: no aggregate straddles a wall
    rng = np.random.default_rng(41)
    b = dfs_maze(24, rng)
    g = GridGraph(b.shape)
    graph, src, snk, blocked = check_inputs(
        g, int(np.flatnonzero(~b)[0]), int(np.flatnonzero(~b)[-1]), b, "neumann"
    )
    problem = Problem(graph, src, snk, blocked, "neumann")
    for cls in (mg.GridMultigridSolver, gs.AMGSolver):
        solver = cls(problem.operator)
        h = solver.hierarchy
        assert h.n_levels >= 3
        for level, aggregate in zip(h.levels, h.aggregates, strict=False):
            a = (
                level.to_scipy()
                if isinstance(level, gs.CSRLevel)
                else ref.stencil_csr(level.diag, level.c)
            )
            for agg_id in np.unique(aggregate[aggregate >= 0]):
                members = np.flatnonzero(aggregate == agg_id)
                sub = a[members][:, members]
                n_comp, _ = __import__("scipy").sparse.csgraph.connected_components(sub)
                assert n_comp == 1


@pytest.mark.parametrize("method", FAST)
def test_preconditioner_is_symmetric_positive(method, check_symmetric_positive):
    rng = np.random.default_rng(51)
    g = GridGraph((33, 30))
    blocked = rng.random(g.n_nodes) < 0.2
    blocked[[0, 1]] = False
    graph, src, snk, blocked = check_inputs(g, 0, 1, blocked, "neumann")
    problem = Problem(graph, src, snk, blocked, "neumann")
    solver = (mg.GridMultigridSolver if method == "multigrid" else gs.AMGSolver)(problem.operator)
    h = solver.hierarchy
    h.scale = solver.correction_scale
    if h.cycle == "K":  # the K-cycle is nonlinear (flexible CG); check its linear W twin
        h.cycle = "W"
    n = h.levels[0].n
    mask = problem.operator.unknown if method == "multigrid" else np.ones(n, dtype=bool)
    check_symmetric_positive(h, mask, rng)


GRID_PRECONDITIONER_CASES = {
    "2d-odd-periodic": ((15, 17), (True, True)),
    "3d": ((9, 10, 12), (False, False, False)),
    "3d-odd-periodic": ((8, 7, 11), (False, True, True)),  # the sweeps' backward order
    "3d-seam-axis0": ((8, 6, 10), (True, False, False)),  # the unpipelined path
    "3d-odd-seam-axis0": ((9, 6, 10), (True, False, False)),  # unpipelined and backward
}


@pytest.mark.parametrize(
    "shape, periodic", GRID_PRECONDITIONER_CASES.values(), ids=GRID_PRECONDITIONER_CASES.keys()
)
def test_grid_preconditioner_is_symmetric_positive(shape, periodic, check_symmetric_positive):
    # CG needs B symmetric: the post-sweeps must be the exact adjoint of the pre-sweeps on
    # every path of the structured kernels (rounding only: rel 1e-10)
    rng = np.random.default_rng(52)
    g = GridGraph(shape, periodic=periodic)
    blocked = rng.random(g.n_nodes) < 0.15
    blocked[[0, 1]] = False
    graph, src, snk, blocked = check_inputs(g, 0, 1, blocked, "neumann")
    problem = Problem(graph, src, snk, blocked, "neumann")
    h = mg.GridMultigridSolver(problem.operator).hierarchy
    h.scale = mg.GridMultigridSolver.correction_scale
    check_symmetric_positive(h, problem.operator.unknown, rng)
