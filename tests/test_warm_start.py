"""Warm starts that are never worse than a cold one: the start's best multiple in the energy
norm (``pcg``'s ``scale_start``) and freed cells filled in layers (``warm_start``)."""

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.ndimage import distance_transform_cdt

from planners import GridGraph, OnlinePlanner, _pcg, solve_activity
from planners import _graph_solver as gs
from planners._online import warm_start
from planners._solve import Problem, check_inputs


def laplacian_system(n, seed, excess_share):
    """(A as a CSR level, A as scipy, b): a random connected weighted graph Laplacian on n
    nodes, with conductance to ground at a share of the nodes (0: pure Neumann, singular)."""
    rng = np.random.default_rng(seed)
    rows = np.concatenate([np.arange(1, n), rng.integers(0, n, 2 * n)])
    cols = np.concatenate([rng.integers(0, np.arange(1, n)), rng.integers(0, n, 2 * n)])
    keep = rows != cols
    w = rng.uniform(0.1, 10.0, keep.sum())
    adj = sp.coo_matrix((w, (rows[keep], cols[keep])), shape=(n, n)).tocsr()
    adj = adj + adj.T
    excess = np.where(rng.random(n) < excess_share, rng.uniform(0.1, 1.0, n), 0.0)
    a = sp.diags(np.asarray(adj.sum(axis=1)).ravel() + excess) - adj
    b = np.zeros(n)
    b[0], b[n - 1] = 1.0, -1.0  # unit inflow and outflow: consistent when singular
    return gs.CSRLevel.from_scipy(sp.csr_matrix(a), excess), sp.csr_matrix(a), b


def energy_error(a, x, b):
    """|x* - x|_A^2 = x*.b - 2 x.b + x.A x, with x* the minimum-norm solution."""
    x_star = np.linalg.lstsq(a.toarray(), b, rcond=None)[0]
    e = x_star - x
    return float(e @ (a @ e)), float(x_star @ b)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(2, 40), seed=st.integers(0, 2**32 - 1), grounded=st.booleans(),
       scale=st.sampled_from([0.0, 1e-3, 1.0, 50.0, -3.0]), noise=st.floats(0.0, 2.0))
def test_scaled_start_is_never_worse_in_energy_than_the_start_or_zero(
        n, seed, grounded, scale, noise):
    level, a, b = laplacian_system(n, seed, 0.3 if grounded else 0.0)
    rng = np.random.default_rng(seed + 1)
    x_star = np.linalg.lstsq(a.toarray(), b, rcond=None)[0]
    x = scale * x_star + noise * rng.standard_normal(n)
    r = b - a @ x
    before, scale_of_energy = energy_error(a, x, b)
    rr = _pcg.scale_start(x, b, r, float(r @ r))
    after, _ = energy_error(a, x, b)
    # the energies are differences of O(|x|_A^2 + x*.b) terms: rounding of that size
    tol = 1e-9 * (scale_of_energy + before)
    assert after <= min(before, scale_of_energy) + tol  # E(0) = x*.A x* = x*.b
    np.testing.assert_allclose(r, b - a @ x, atol=1e-9 * (np.abs(b).max() + np.abs(a @ x).max()))
    assert rr == pytest.approx(float(r @ r), rel=1e-12, abs=1e-300)


def test_a_start_off_by_a_factor_converges_at_once():
    # a multiple of the solved map is its own best multiple: no CG iteration is left
    graph = GridGraph((48, 48))
    blocked = np.zeros((48, 48), bool)
    blocked[10:30, 20:24] = True
    g, src, snk, b = check_inputs(graph, 0, graph.n_nodes - 1, blocked.reshape(-1), "neumann")
    problem = Problem(g, src, snk, b, "neumann")
    op = problem.operator
    level = gs.CSRLevel.from_scipy(op.csr(), op.excess()[op.nodes])
    hierarchy = gs.AggregationHierarchy(level, rule="greedy")
    rhs = np.ascontiguousarray(problem.rhs[op.nodes])
    x = np.zeros(rhs.size)
    assert _pcg.pcg(level, hierarchy, rhs, x, 1e-12, None, None)[1] == "converged"
    for factor in (40.0, 0.02, -1.0):
        start = factor * x
        iterations, status, residual = _pcg.pcg(level, hierarchy, rhs, start, 1e-10, None, None)
        assert (iterations, status) == (0, "converged") and residual <= 1e-10


def test_freed_cells_are_filled_from_the_old_region_inwards():
    # an obstacle vanishes: the freed cells next to the old region take the mean of their
    # old neighbours, each inner ring the mean of its neighbours in the rings outside it
    # (the layer of a cell is its 4-neighbour distance from the old region)
    n = 30
    graph = GridGraph((n, n))
    blocked = np.zeros((n, n), bool)
    blocked[12:18, 11:18] = True
    blocked[5:8, 20:27] = True
    old = solve_activity(graph, 0, graph.n_nodes - 1, blocked.reshape(-1))
    start = warm_start(graph, old.activity, old.reached, np.ones(graph.n_nodes, bool))
    np.testing.assert_array_equal(start[~blocked.reshape(-1)], old.activity[old.reached])
    layer = distance_transform_cdt(blocked, metric="taxicab")
    assert layer.max() == 3
    start = start.reshape(n, n)
    for i, j in zip(*np.nonzero(blocked), strict=True):
        outer = [start[a, b] for a, b in ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1))
                 if 0 <= a < n and 0 <= b < n and layer[a, b] < layer[i, j]]
        assert start[i, j] == pytest.approx(np.mean(outer), rel=1e-12, abs=1e-300)
    free = old.activity[old.reached]
    assert np.all((start[blocked] >= free.min()) & (start[blocked] <= free.max()))


@pytest.mark.parametrize("shift", [4, 8, 16])
def test_a_re_plan_after_a_large_obstacle_move_is_no_slower_than_a_cold_solve(shift):
    # The 24 x 24 box jumps by `shift` cells: before the start was scaled and the freed
    # cells filled in layers, the cells it freed deep inside started at 0 and the warm
    # solve took 7 iterations against 6 cold. The scaled start's energy error is at most
    # the cold start's, so it must not take more iterations than the cold solve.
    n = 128
    graph = GridGraph((n, n))

    def box(column):
        mask = np.zeros((n, n), bool)
        mask[40:64, column:column + 24] = True
        return mask

    s, t = graph.index((5, 5)), graph.index((n - 6, n - 6))
    planner = OnlinePlanner(graph, method="multigrid")
    planner.set_source(s)
    planner.set_sink(t)
    planner.set_blocked(box(40))
    planner.update()
    planner.set_blocked(box(40 + shift))
    warm = planner.update()
    cold = solve_activity(graph, s, t, box(40 + shift).reshape(-1), method="multigrid")
    assert warm.status == cold.status == "converged"
    assert warm.iterations <= cold.iterations
    assert warm.residual <= 1e-8
