"""The per-solve work outside the multigrid cycle: CG vector kernels against NumPy twins, the
fused activity normalisation, and results that own their memory."""

import math

import numpy as np
import pytest

from planners import (
    GridGraph,
    OnlinePlanner,
    _pcg,
    _threads,
    random_blocks,
    set_num_threads,
    solve_activity,
)
from planners import _cg_vectors as cv
from planners import _graph_solver as gs
from planners._solve import (
    SOLVERS,
    Problem,
    check_inputs,
    check_inputs_support,
    run_solver,
    shift_single_component,
)

EPS = np.finfo(float).eps
SEG = cv.SEGMENT
SIZES = [0, 1, 5, 63, 64, 65, 130, 1000, 4099, SEG, SEG + 1, 2 * SEG + 65, 4 * SEG + 3]


def vectors(n, k, rng):
    """``k`` vectors of length ``n`` with mixed signs and magnitudes (cancellation)."""
    return [rng.standard_normal(n) * np.exp(rng.uniform(-3, 3, n)) for _ in range(k)]


def rounding_bound(terms):
    """Error bound of any summation order of the (rounded) ``terms``: n eps sum |t_i|
    (gamma_n of the standard analysis, plus eps/2 per product rounding; n eps covers both
    for n >= 1), with a floor for the empty sum."""
    n = max(terms.size, 1)
    return n * EPS * np.abs(terms).sum() + 1e-300


def lane_order_sum(terms):
    """NumPy emulation of the kernels' documented order: within each segment of SEGMENT
    terms, lane k adds terms i = k (mod LANES) in increasing i, then the lanes are added
    pairwise (k with k + w, w = LANES/2, ..., 1); the segments' totals from the left."""
    lanes = cv.LANES
    total = 0.0
    for first in range(0, max(terms.size, 1), cv.SEGMENT):
        segment = terms[first : first + cv.SEGMENT]
        acc = np.zeros(lanes)
        for start in range(0, segment.size, lanes):
            chunk = segment[start : start + lanes]
            acc[: chunk.size] += chunk  # element-wise: one rounding per lane, in order
        w = lanes
        while w > 1:
            w //= 2
            acc[:w] += acc[w : 2 * w]
        total += acc[0]
    return total


# ---------------------------------------------------------------------------------------
# vector kernels
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("n", SIZES, ids=lambda n: f"n={n}")
def test_dot_matches_exact_sum_within_rounding_and_follows_the_lane_order(n):
    rng = np.random.default_rng(n)
    x, y = vectors(n, 2, rng)
    terms = x * y
    value = cv.dot(x, y)
    # the exactly rounded sum of the products (math.fsum) is the twin; the kernel may differ
    # by the rounding of a sum of n terms
    assert abs(value - math.fsum(terms)) <= rounding_bound(terms)
    # deterministic: exactly the documented order, whatever the machine's SIMD width
    assert value == lane_order_sum(terms)
    assert cv.dot(x, y) == value


def test_dot_of_single_precision_vectors_accumulates_in_double():
    # the K-cycle may run in float32: products round to float32 (eps32/2 each), the sum is
    # accumulated in float64 (n eps64 on top)
    rng = np.random.default_rng(7)
    x, y = (v.astype(np.float32) for v in vectors(3000, 2, rng))
    terms = (x * y).astype(np.float64)  # the float32 products, exactly
    assert cv.dot(x, y) == lane_order_sum(terms)
    exact = math.fsum(x.astype(np.float64) * y.astype(np.float64))  # float32 products exact
    tol = np.finfo(np.float32).eps / 2 * np.abs(terms).sum() + rounding_bound(terms)
    assert abs(cv.dot(x, y) - exact) <= tol


@pytest.mark.parametrize("n", SIZES, ids=lambda n: f"n={n}")
def test_dot2_equals_two_dots_bit_for_bit(n):
    rng = np.random.default_rng(100 + n)
    z, r, s = vectors(n, 3, rng)
    assert cv.dot2(z, r, s) == (cv.dot(r, z), cv.dot(z, s))


@pytest.mark.parametrize("keep", [False, True], ids=["residual_step", "residual_step_keep"])
@pytest.mark.parametrize("n", SIZES, ids=lambda n: f"n={n}")
def test_residual_step_matches_numpy(n, keep):
    rng = np.random.default_rng(200 + n)
    r, q = vectors(n, 2, rng)
    alpha = 0.37
    r_new = r - alpha * q  # element-wise: the kernel must give these exact numbers
    r_k, r_old = r.copy(), np.full(n, np.nan)
    if keep:
        rr = cv.residual_step_keep(r_k, q, alpha, r_old)
        np.testing.assert_array_equal(r_old, r)
    else:
        rr = cv.residual_step(r_k, q, alpha)
    np.testing.assert_array_equal(r_k, r_new)
    terms = r_new * r_new
    assert abs(rr - math.fsum(terms)) <= rounding_bound(terms)
    assert rr == cv.dot(r_new, r_new)  # the same lanes as every other reduction


@pytest.mark.parametrize("n", SIZES, ids=lambda n: f"n={n}")
def test_scale_step_matches_numpy(n):
    rng = np.random.default_rng(300 + n)
    x, r, b = vectors(n, 3, rng)
    a = 0.0137
    x_new, r_new = x * a, a * r + (1.0 - a) * b  # element-wise: the same exact numbers
    rr = cv.scale_step(x, r, b, a)
    np.testing.assert_array_equal(x, x_new)
    np.testing.assert_array_equal(r, r_new)
    assert rr == cv.dot(r_new, r_new)


@pytest.mark.parametrize("n", [1001, cv.THREADED_SIZE + 77], ids=["short", "threaded"])
def test_cg_update_and_axpy_match_numpy(n):
    rng = np.random.default_rng(3)
    x, p, z = vectors(n, 3, rng)
    x_new, p_new = x + 0.4 * p, z + 0.8 * p
    cv.cg_update(x, p, z, 0.4, 0.8)
    np.testing.assert_array_equal(x, x_new)
    np.testing.assert_array_equal(p, p_new)
    cv.axpy(x, p, -1.5)
    np.testing.assert_array_equal(x, x_new + -1.5 * p_new)


def test_vector_kernels_give_the_same_numbers_on_any_number_of_threads():
    """Threads take whole segments, whose totals are added in the same order: bit for bit."""
    before = _threads.get_num_threads()
    rng = np.random.default_rng(11)
    n = 5 * cv.SEGMENT + 17
    assert n >= cv.THREADED_SIZE
    z, r, s, q = vectors(n, 4, rng)
    results = []
    try:
        for threads in (1, 2, 3):
            set_num_threads(threads)
            r1, r2, r_old = r.copy(), r.copy(), np.empty(n)
            x3, r3 = z.copy(), r.copy()
            results.append((cv.dot(z, r), cv.dot2(z, r, s), cv.residual_step(r1, q, 0.3),
                            cv.residual_step_keep(r2, q, 0.3, r_old),
                            cv.scale_step(x3, r3, s, 0.7), r1, r2, r_old, x3, r3))
    finally:
        set_num_threads(before)
    for other in results[1:]:
        assert other[:5] == results[0][:5]
        assert all(np.array_equal(a, b) for a, b in zip(other[5:], results[0][5:], strict=True))
    assert results[0][0] == lane_order_sum(z * r)


# ---------------------------------------------------------------------------------------
# problem assembly and normalisation
# ---------------------------------------------------------------------------------------
def shift_twin(x, reached):
    y = x[reached]
    return np.where(reached, x - y.min(), y.max() - y.min())


@pytest.mark.parametrize("n", [2, 63, 64, 65, 1000, 4099], ids=lambda n: f"n={n}")
@pytest.mark.parametrize("density", [1.0, 0.5, 0.02], ids=lambda d: f"reached={d}")
def test_single_component_shift_matches_numpy_bit_for_bit(n, density):
    rng = np.random.default_rng(n)
    x = rng.standard_normal(n) * 1e3
    reached = rng.random(n) < density
    reached[[0, n - 1]] = True  # plant and goal are always reached
    out = np.empty(n)
    shift_single_component(x, reached, out)
    np.testing.assert_array_equal(out, shift_twin(x, reached))
    assert out[reached].min() == 0.0 and np.all(out[~reached] == out[reached].max())


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_single_component_shift_on_threads_matches_numpy_bit_for_bit(threads):
    from planners import _threads

    n = 5 * cv.SEGMENT + 77  # long enough for bands of segments
    rng = np.random.default_rng(threads)
    x = rng.standard_normal(n) * 1e3
    reached = rng.random(n) < 0.9
    before = _threads.get_num_threads()
    try:
        _threads.set_num_threads(threads)
        assert threads == 1 or cv.segment_bands(n) is not None
        out = np.empty(n)
        shift_single_component(x, reached, out)
    finally:
        _threads.set_num_threads(before)
    np.testing.assert_array_equal(out, shift_twin(x, reached))


@pytest.mark.parametrize(
    "special, where",
    [(np.nan, "reached"), (np.nan, "unreached"), (np.inf, "reached"), (-np.inf, "reached")],
    ids=["nan", "nan-outside", "inf", "-inf"],
)
def test_single_component_shift_treats_non_finite_values_as_numpy(special, where):
    n = 300
    x = np.linspace(-1.0, 2.0, n)
    reached = np.ones(n, dtype=bool)
    reached[100:120] = False
    x[110 if where == "unreached" else 200] = special
    out = np.empty(n)
    with np.errstate(invalid="ignore"):
        shift_single_component(x, reached, out)
        expected = shift_twin(x, reached)
    np.testing.assert_array_equal(out, expected)  # NaNs in the same places


def supports_cases(n):
    weights = np.zeros(n)
    weights[[3, 17]] = [0.25, 2.0]
    mask = np.zeros(n, dtype=bool)
    mask[[5, 6, 40]] = True
    return {
        "int": (7, np.array([7])),
        "list-with-repeats": ([9, 2, 9, 30], np.array([2, 9, 30])),
        "mask": (mask, np.array([5, 6, 40])),
        "weights": (weights, np.array([3, 17])),
    }


@pytest.mark.parametrize("form", list(supports_cases(64)), ids=str)
def test_supports_are_the_nonzero_weights(form):
    g = GridGraph((8, 8))
    spec, expected = supports_cases(g.n_nodes)[form]
    _, src, snk, _, src_idx, snk_idx = check_inputs_support(g, spec, spec, None, "neumann")
    np.testing.assert_array_equal(src_idx, expected)
    np.testing.assert_array_equal(src_idx, np.flatnonzero(src))
    np.testing.assert_array_equal(snk_idx, np.flatnonzero(snk))


def problems():
    """(graph, source, sink, blocked, boundary): one and several live components, cut-off
    weight, graded weights, Dirichlet walls."""
    g = GridGraph((12, 10))
    walls = np.zeros((12, 10), dtype=bool)
    walls[:, 5] = True  # two halves
    rng = np.random.default_rng(5)
    graded = np.zeros(120)
    graded[[g.index((1, 1)), g.index((2, 1)), g.index((1, 7))]] = [1.0, 2.0, 3.0]
    graded[g.index((3, 3))] = -0.0  # a caller's zero may be negative: not the result's
    single = np.zeros(120)
    single[0], single[5] = 2.0, -0.0
    mask = np.zeros(120, dtype=bool)
    mask[[g.index((0, 0)), g.index((0, 1))]] = True
    blocks = rng.random((12, 10)) < 0.2
    blocks[0, 0] = blocks[11, 9] = False
    return {
        "one-component": (g, 0, 119, blocks, "neumann"),
        "two-components": (g, [0, 9], [110, 119], walls, "neumann"),
        "cut-off-weight": (g, graded, g.index((10, 1)), walls, "neumann"),
        "mask-and-float": (g, mask, graded[::-1].copy(), None, "neumann"),
        "three-goals": (g, 0, [100, 110, 119], blocks, "neumann"),
        "float-with-negative-zero": (g, single, 119, blocks, "neumann"),
        "dirichlet": (g, 0, 119, blocks, "dirichlet"),
    }


@pytest.mark.parametrize("name", list(problems()), ids=str)
def test_lazy_labels_equal_the_eager_construction(name):
    graph, source, sink, blocked, boundary = problems()[name]
    g, src, snk, b = check_inputs(graph, source, sink, blocked, boundary)
    problem = Problem(g, src, snk, b, boundary)
    n_comp, free_labels = g.connected_components(b)
    live = np.unique(free_labels[np.flatnonzero(problem.source)])
    expected = np.full(g.n_nodes, -1)
    for new, old in enumerate(live):
        expected[free_labels == old] = new
    np.testing.assert_array_equal(problem.labels, expected)
    op = problem.operator
    unknown_labels = np.where(op.unknown, expected, -1)
    np.testing.assert_array_equal(op.labels, unknown_labels)
    assert op.n_components == unknown_labels.max() + 1 == problem.n_components


# every problem with the two general solvers; the grid multigrid on the Neumann ones only
# (its Dirichlet path compiles read-only-array variants of every kernel: seconds, no news)
FRONT_DOOR_CASES = [
    pytest.param(name, method, id=f"{name}-{method}")
    for name in problems()
    for method in ("amg", "direct", "multigrid")
    if not (method == "multigrid" and problems()[name][4] == "dirichlet")
]


@pytest.mark.parametrize("name, method", FRONT_DOOR_CASES)
def test_front_door_equals_the_general_problem_path(name, method):
    # solve_activity hands Problem the supports it found while validating; the general path
    # (Problem scanning the weight vectors itself) must give the very same result
    graph, source, sink, blocked, boundary = problems()[name]
    fast = solve_activity(graph, source, sink, blocked, boundary=boundary, method=method)
    g, src, snk, b = check_inputs(graph, source, sink, blocked, boundary)
    problem = Problem(g, src, snk, b, boundary)
    solver = SOLVERS[method](problem.operator)
    slow = run_solver(solver, problem, None, 1e-8, None, None, 0.0)
    for field in ("activity", "reached", "source", "sink"):
        a, b = getattr(fast, field), getattr(slow, field)
        np.testing.assert_array_equal(a, b, err_msg=field)
        np.testing.assert_array_equal(np.signbit(a), np.signbit(b), err_msg=field)
    for field in ("status", "message", "residual", "iterations"):
        assert getattr(fast, field) == getattr(slow, field), field


def test_activity_overwrites_the_solution_only_when_asked():
    graph, source, sink, blocked, boundary = problems()["one-component"]
    g, src, snk, b = check_inputs(graph, source, sink, blocked, boundary)
    problem = Problem(g, src, snk, b, boundary)
    x = np.random.default_rng(0).random(g.n_nodes)
    kept = x.copy()
    a = problem.activity(x)
    np.testing.assert_array_equal(x, kept)  # default: x untouched
    assert not np.shares_memory(a, x)
    b_map = problem.activity(x, overwrite=True)
    assert b_map is x
    np.testing.assert_array_equal(b_map, a)


def test_results_own_their_arrays_across_solves():
    # solver work vectors are reused between solves; a result must not share memory with
    # them or with the next result, and must not change when the next solve runs
    n = 48
    g = GridGraph((n, n))
    blocked = random_blocks(n, 0.2, block_size=(2, 6), seed=2, keep_free=[(0, 0), (n - 1, n - 1)])
    first = solve_activity(g, 0, g.n_nodes - 1, blocked)
    kept = first.activity.copy()
    second = solve_activity(g, 1, g.n_nodes - 2, blocked)
    np.testing.assert_array_equal(first.activity, kept)
    assert not np.array_equal(first.activity, second.activity)
    planner = OnlinePlanner(g)
    planner.set_blocked(blocked)
    planner.set_source(0)
    planner.set_sink(g.n_nodes - 1)
    a = planner.update()
    kept_a = a.activity.copy()
    planner.set_source(1)
    b = planner.update()
    np.testing.assert_array_equal(a.activity, kept_a)
    for one, other in ((first, second), (a, b), (first, a)):
        assert not np.shares_memory(one.activity, other.activity)
        for field in ("source", "sink"):
            # an on-line planner's results share the weights of a plant or goal that did
            # not move; the array is read-only then, so neither result can change
            mine, theirs = getattr(one, field), getattr(other, field)
            if np.shares_memory(mine, theirs):
                assert not (mine.flags.writeable or theirs.flags.writeable), field
    assert np.shares_memory(a.sink, b.sink) and not np.shares_memory(a.source, b.source)
    with pytest.raises(ValueError, match="read-only"):
        b.sink[0] = 1.0


def test_a_callers_initial_guess_is_never_changed():
    """solve_activity(initial=...) and ActivitySolver.solve copy the caller's start; only an
    array handed over with overwrite_x0 becomes the solver's own vector."""
    n = 48
    g = GridGraph((n, n))
    blocked = random_blocks(n, 0.2, block_size=(2, 6), seed=2, keep_free=[(0, 0), (n - 1, n - 1)])
    first = solve_activity(g, 0, g.n_nodes - 1, blocked)
    initial = first.activity.copy()
    kept = initial.copy()
    solve_activity(g, 1, g.n_nodes - 1, blocked, initial=initial)
    np.testing.assert_array_equal(initial, kept)
    problem = Problem(g, *check_inputs(g, 1, g.n_nodes - 1, blocked, "neumann")[1:], "neumann")
    solver = SOLVERS["multigrid"](problem.operator)
    x0 = np.where(problem.operator.unknown, kept, 0.0)
    x0_kept = x0.copy()
    x, *_ = solver.solve(problem.rhs, x0)
    np.testing.assert_array_equal(x0, x0_kept)
    assert not np.shares_memory(x, x0)
    y, *_ = solver.solve(problem.rhs, x0, overwrite_x0=True)
    assert np.shares_memory(y, x0)  # handed over: no copy
    np.testing.assert_allclose(y, x, atol=1e-6 * np.ptp(x))


# ---------------------------------------------------------------------------------------
# pcg against a textbook twin
# ---------------------------------------------------------------------------------------
def small_system(cycle):
    """(finest level, hierarchy, b) of a 40 x 40 grid with obstacles, CSR levels."""
    graph = GridGraph((40, 40))
    blocked = random_blocks(40, 0.2, block_size=(2, 4), seed=1, keep_free=[(0, 0), (39, 39)])
    g, src, snk, b = check_inputs(graph, 0, graph.n_nodes - 1, blocked.reshape(-1), "neumann")
    problem = Problem(g, src, snk, b, "neumann")
    op = problem.operator
    nodes = op.nodes
    level = gs.CSRLevel.from_scipy(op.csr(), op.excess()[nodes])
    hierarchy = gs.AggregationHierarchy(level, rule="greedy", cycle=cycle)
    return level, hierarchy, np.ascontiguousarray(problem.rhs[nodes])


def pcg_twin(level, hierarchy, b, x, rtol, max_iter, restarts=3):
    """Textbook (flexible) PCG with true-residual restarts, in NumPy, in place on ``x``.

    It uses the kernels' own ``dot`` (the twin checks the algorithm and the order of the
    updates, not the sums, which the tests above check) and writes the updates the obvious
    way, so pcg's deferred ``x += alpha p`` and fused passes must give the same bits.
    """
    dot = cv.dot
    r, q, z = (np.empty_like(b) for _ in range(3))
    bnorm = np.sqrt(dot(b, b))
    target = (rtol * bnorm) ** 2
    iterations, previous, status = 0, np.inf, "converged"
    for restart in range(restarts + 1):
        status = "converged"
        level.residual(x, b, r)
        rr = dot(r, r)
        xax = dot(x, b) - dot(x, r)  # x . A x
        if restart == 0 and rr > target and xax > 0:  # the start's best multiple
            a = dot(x, b) / xax
            x *= a
            r[:] = a * r + (1.0 - a) * b
            rr = dot(r, r)
        if rr <= target or rr > 0.25 * previous:
            break
        previous = rr
        hierarchy.precondition(r, z)
        p = z.copy()
        rz = dot(r, z)
        while True:
            if max_iter is not None and iterations >= max_iter:
                status = "max_iter"
                break
            pq = level.matvec(p, q)
            if pq <= 0.0:
                break
            alpha = rz / pq
            r_old = r.copy()
            x += alpha * p
            r -= alpha * q
            rr = dot(r, r)
            iterations += 1
            if rr <= target:
                break
            hierarchy.precondition(r, z)
            rz_new = dot(r, z)
            beta = (rz_new - dot(z, r_old)) / rz if hierarchy.flexible else rz_new / rz
            p = z + beta * p
            rz = rz_new
        if status != "converged":
            break
    level.residual(x, b, r)
    residual = float(np.sqrt(dot(r, r)) / bnorm)
    if status == "converged" and residual > rtol:
        status = "stagnated"
    return iterations, status, residual


@pytest.mark.parametrize(
    "cycle, max_iter, start, status",
    [
        ("W", None, "zero", "converged"),
        ("W", 2, "zero", "max_iter"),
        ("W", None, "warm", "converged"),
        ("K", None, "zero", "converged"),
        ("K", None, "warm", "converged"),
    ],
    ids=["cg-converged", "cg-max-iter", "cg-warm", "flexible-converged", "flexible-warm"],
)
def test_pcg_equals_its_textbook_twin_and_reports_the_true_residual(
    cycle, max_iter, start, status
):
    level, hierarchy, b = small_system(cycle)
    assert hierarchy.flexible == (cycle == "K")
    # zero: pcg copies b as the first residual instead of computing b - A 0; warm: a start
    # with a zero first entry (blocked-like) so the zero test must look further
    x0 = np.zeros(b.size)
    if start == "warm":
        x0[1:] = np.random.default_rng(4).standard_normal(b.size - 1)
    x = x0.copy()
    got = _pcg.pcg(level, hierarchy, b, x, 1e-10, max_iter, None)
    x_twin = x0.copy()
    expected = pcg_twin(level, hierarchy, b, x_twin, 1e-10, max_iter)
    assert got == expected and got[1] == status and got[0] >= 1
    np.testing.assert_array_equal(x, x_twin)
    # the reported residual belongs to the x handed back (pcg reuses its last check)
    r = np.empty_like(b)
    level.residual(x, b, r)
    assert got[2] == np.sqrt(cv.dot(r, r)) / np.sqrt(cv.dot(b, b))


@pytest.mark.parametrize("name", [n for n in problems() if problems()[n][3] is not None],
                         ids=str)
def test_a_kept_source_part_gives_a_fresh_problems_numbers(name):
    # a re-planner's problems share what they compute from the plant's (read-only) weights
    # with the free space; goal moves then reuse it, and every array is a fresh problem's
    from planners._solve import FreeSpace

    graph, source, sink, blocked, boundary = problems()[name]
    g, src, snk, b = check_inputs(graph, source, sink, blocked, boundary)
    src = src.copy()
    src.setflags(write=False)
    src_idx = np.flatnonzero(src)
    src_idx.setflags(write=False)
    space = FreeSpace(g, b)
    free = np.flatnonzero(~b)
    sinks = [snk, *(np.eye(g.n_nodes)[node] for node in free[-3:])]  # the goal moves
    parts = set()
    for w in sinks:
        shared = Problem(g, src, w, b, boundary, space=space, source_idx=src_idx)
        fresh = Problem(g, src, w, b, boundary)
        assert shared.reachable == fresh.reachable
        for field in ("rhs", "source", "sink"):
            np.testing.assert_array_equal(getattr(shared, field), getattr(fresh, field),
                                          err_msg=field)
            np.testing.assert_array_equal(np.signbit(getattr(shared, field)),
                                          np.signbit(getattr(fresh, field)), err_msg=field)
        assert shared.message == fresh.message
        parts.add(id(space._source[2]))
        if shared.reachable and shared.source is not src:
            assert not shared.source.flags.writeable  # shared by the problems of the space
    assert len(parts) == 1  # made once, for every goal
    writable = src.copy()  # a caller's own array: nothing is kept
    space_of_writable = FreeSpace(g, b)
    Problem(g, writable, snk, b, boundary, space=space_of_writable)
    assert space_of_writable._source is None


def test_the_source_sums_equal_bincount_bit_for_bit():
    # the compiled sums of a problem's source part are np.bincount's, in its order
    from planners._solve import live_inflow, weighted_counts

    rng = np.random.default_rng(3)
    n, n_comp = 5000, 4
    weights = rng.random(n) / 7.0
    nodes = np.sort(rng.choice(n, size=3000, replace=False))
    labels = rng.integers(0, n_comp, size=nodes.size)
    np.testing.assert_array_equal(
        weighted_counts(labels, weights, nodes, n_comp),
        np.bincount(labels, weights=weights[nodes], minlength=n_comp))
    keep = rng.random(nodes.size) < 0.8
    new_of = np.array([1, -1, 0, 2])  # component 1 is not live
    keep &= new_of[labels] >= 0
    w = weights[nodes][keep]
    np.testing.assert_array_equal(
        live_inflow(new_of, labels, keep, w, 3),
        np.bincount(new_of[labels[keep]], weights=w, minlength=3))
