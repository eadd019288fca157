"""The per-solve work outside the multigrid cycle: CG vector kernels against NumPy twins, the
fused activity normalisation, and results that own their memory."""

import math

import numpy as np
import pytest

from planners import GridGraph, random_blocks
from planners import _graph_solver as gs
from planners._solve import Problem, check_inputs

EPS = np.finfo(float).eps
SIZES = [0, 1, 5, 63, 64, 65, 130, 1000, 4099]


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
    """NumPy emulation of the kernels' documented order: lane k adds terms i = k (mod LANES)
    in increasing i, then the lanes are added pairwise (k with k + w, w = LANES/2, ..., 1)."""
    lanes = gs.LANES
    acc = np.zeros(lanes)
    for start in range(0, terms.size, lanes):
        chunk = terms[start : start + lanes]
        acc[: chunk.size] += chunk  # element-wise: one rounding per lane, in order
    w = lanes
    while w > 1:
        w //= 2
        acc[:w] += acc[w : 2 * w]
    return acc[0]


# ---------------------------------------------------------------------------------------
# vector kernels
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("n", SIZES, ids=lambda n: f"n={n}")
def test_dot_matches_exact_sum_within_rounding_and_follows_the_lane_order(n):
    rng = np.random.default_rng(n)
    x, y = vectors(n, 2, rng)
    terms = x * y
    value = gs.dot(x, y)
    # the exactly rounded sum of the products (math.fsum) is the twin; the kernel may differ
    # by the rounding of a sum of n terms
    assert abs(value - math.fsum(terms)) <= rounding_bound(terms)
    # deterministic: exactly the documented order, whatever the machine's SIMD width
    assert value == lane_order_sum(terms)
    assert gs.dot(x, y) == value


def test_dot_of_single_precision_vectors_accumulates_in_double():
    # the K-cycle may run in float32: products round to float32 (eps32/2 each), the sum is
    # accumulated in float64 (n eps64 on top)
    rng = np.random.default_rng(7)
    x, y = (v.astype(np.float32) for v in vectors(3000, 2, rng))
    terms = (x * y).astype(np.float64)  # the float32 products, exactly
    assert gs.dot(x, y) == lane_order_sum(terms)
    exact = math.fsum(x.astype(np.float64) * y.astype(np.float64))  # float32 products exact
    tol = np.finfo(np.float32).eps / 2 * np.abs(terms).sum() + rounding_bound(terms)
    assert abs(gs.dot(x, y) - exact) <= tol


@pytest.mark.parametrize("n", SIZES, ids=lambda n: f"n={n}")
def test_dot2_equals_two_dots_bit_for_bit(n):
    rng = np.random.default_rng(100 + n)
    z, r, s = vectors(n, 3, rng)
    assert gs.dot2(z, r, s) == (gs.dot(r, z), gs.dot(z, s))


@pytest.mark.parametrize("keep", [False, True], ids=["cg_step", "cg_step_keep"])
@pytest.mark.parametrize("n", SIZES, ids=lambda n: f"n={n}")
def test_cg_step_matches_numpy(n, keep):
    rng = np.random.default_rng(200 + n)
    x, r, p, q = vectors(n, 4, rng)
    alpha = 0.37
    x_new = x + alpha * p  # element-wise: the kernel must give these exact numbers
    r_new = r - alpha * q
    x_k, r_k, r_old = x.copy(), r.copy(), np.full(n, np.nan)
    if keep:
        rr = gs.cg_step_keep(x_k, r_k, p, q, alpha, r_old)
        np.testing.assert_array_equal(r_old, r)
    else:
        rr = gs.cg_step(x_k, r_k, p, q, alpha)
    np.testing.assert_array_equal(x_k, x_new)
    np.testing.assert_array_equal(r_k, r_new)
    terms = r_new * r_new
    assert abs(rr - math.fsum(terms)) <= rounding_bound(terms)
    assert rr == gs.dot(r_new, r_new)  # the same lanes as every other reduction


def test_cg_direction_matches_numpy():
    rng = np.random.default_rng(3)
    p, z = vectors(1001, 2, rng)
    expected = z + 0.8 * p
    gs.cg_direction(p, z, 0.8)
    np.testing.assert_array_equal(p, expected)


# ---------------------------------------------------------------------------------------
# pcg reports the true residual of the x it returns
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


@pytest.mark.parametrize(
    "cycle, max_iter, status",
    [("W", None, "converged"), ("W", 2, "max_iter"), ("K", None, "converged")],
    ids=["cg-converged", "cg-max-iter", "flexible-converged"],
)
def test_pcg_residual_is_the_true_residual_of_the_returned_x(cycle, max_iter, status):
    level, hierarchy, b = small_system(cycle)
    assert hierarchy.flexible == (cycle == "K")
    x = np.zeros(b.size)
    iterations, got, residual = gs.pcg(level, hierarchy, b, x, 1e-10, max_iter, None)
    assert got == status and iterations >= 1
    r = np.empty_like(b)
    level.residual(x, b, r)  # recomputed from scratch for the x handed back
    assert residual == np.sqrt(gs.dot(r, r)) / np.sqrt(gs.dot(b, b))
    if status == "converged":
        assert residual <= 1e-10
