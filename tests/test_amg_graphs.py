"""Aggregation multigrid on general graphs whose node positions need not follow the edges.

The ``"blocks"`` rule groups nodes by position cells; where positions do not follow the edges
(a chain placed at random) one connected piece of a block became the whole graph and CG
stalled. Oversized aggregates are now split by pairwise aggregation: the kernel against its
slow twin, the split's invariants, convergence against the direct solve (with an error bound
that follows from the residual and the graph), Delaunay graphs as before, and the message of
a solve that stops short.
"""

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import csgraph
from scipy.spatial import Delaunay, cKDTree

from planners import Graph, GridGraph, relax, solve_activity
from planners import _aggregation as agg
from planners import _graph_solver as gs
from planners import _solver_reference as ref
from planners._solve import Problem, check_inputs


# ---------------------------------------------------------------------------------------
# graphs
# ---------------------------------------------------------------------------------------
def chain(n, rng):
    return Graph(rng.random((n, 2)), np.c_[np.arange(n - 1), np.arange(1, n)])


def random_tree(n, rng, dim=2):
    """Random recursive tree: each node hangs from a uniformly drawn earlier one."""
    parent = np.floor(rng.random(n - 1) * np.arange(1, n)).astype(np.int64)
    return Graph(rng.random((n, dim)), np.c_[parent, np.arange(1, n)])


def sparse_random(n, rng):
    """A random Hamiltonian path (connected) plus n/2 random edges."""
    perm = rng.permutation(n)
    a, b = rng.integers(0, n, n // 2), rng.integers(0, n, n // 2)
    extra = np.c_[a, b][a != b]
    return Graph(rng.random((n, 2)), np.concatenate([np.c_[perm[:-1], perm[1:]], extra]))


def delaunay(n, rng):
    pts = rng.random((n, 2))
    tri = Delaunay(pts).simplices
    edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]])
    length = np.linalg.norm(pts[edges[:, 0]] - pts[edges[:, 1]], axis=1)
    return Graph(pts, edges, 1.0 / length)


def mesh_with_chain(n, rng):
    """A Delaunay mesh (2/3 of the nodes) with a randomly placed chain hanging off it: the
    cells hold the mesh's aggregates and would merge the chain into a few giant ones."""
    m = 2 * n // 3
    mesh = delaunay(m, rng)
    tail = np.arange(m, n)
    edges = np.concatenate([mesh.edges, np.c_[tail[:-1], tail[1:]], [[0, m]]])
    conductance = np.concatenate([mesh.conductance, np.ones(n - m)])
    return Graph(np.concatenate([mesh.positions, rng.random((n - m, 2))]), edges, conductance)


def laplacian_csr(matrix):
    """A level's CSR arrays (int64 pointers, int32 indices: CSRLevel's) of ``-W``."""
    level = gs.CSRLevel.from_scipy(sp.csr_matrix(matrix))
    return level.indptr, level.indices, level.data


# ---------------------------------------------------------------------------------------
# the pairwise kernel against its slow twin
# ---------------------------------------------------------------------------------------
def weighted_graph_matrix(n, edges, weights):
    """Symmetric ``-W`` (duplicates summed) with the degrees on the diagonal."""
    w = sp.coo_matrix((weights, (edges[:, 0], edges[:, 1])), shape=(n, n))
    w = (w + w.T).tocsr()
    w.setdiag(0.0)
    w.eliminate_zeros()
    return (sp.diags(np.asarray(w.sum(axis=1)).ravel()) - w).tocsr()


def fixed_graphs():
    rng = np.random.default_rng(3)
    star = np.c_[np.zeros(40, np.int64), np.arange(1, 41)]
    path = np.c_[np.arange(59), np.arange(1, 60)]
    tree = random_tree(300, rng).edges
    graph = sparse_random(250, rng).edges
    two_stars = np.concatenate([star, star + 41, [[0, 41]]])  # hubs joined, leaves left
    return {
        "star": (41, star, np.ones(40)),
        "path": (60, path, np.ones(59)),
        "random-tree-ties": (300, tree, rng.integers(1, 4, len(tree)).astype(float)),
        "sparse-graph-weights": (250, graph, rng.random(len(graph)) + 0.01),
        "two-stars": (82, two_stars, np.ones(len(two_stars))),
        "isolated-nodes": (30, path[:9], np.ones(9)),  # nodes 10.. have no edge
    }


@pytest.mark.parametrize("name", fixed_graphs().keys())
def test_pairwise_pass_equals_reference(name):
    n, edges, weights = fixed_graphs()[name]
    matrix = weighted_graph_matrix(n, edges, weights)
    aggregate, n_agg = agg.csr_pairwise_aggregate(*laplacian_csr(matrix), agg.PAIRWISE_STRENGTH)
    expect, n_expect = ref.pairwise_reference(matrix, agg.PAIRWISE_STRENGTH)
    np.testing.assert_array_equal(aggregate, expect)  # the same numbers: in the order formed
    assert n_agg == n_expect


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(2, 60),
    density=st.floats(0.02, 0.3),
    integer_weights=st.booleans(),
    seed=st.integers(0, 2**32 - 1),
)
def test_pairwise_passes_equal_reference_on_random_graphs(n, density, integer_weights, seed):
    # integer weights: many ties, and the coarse sums of the second pass are exact (the
    # kernel and scipy add them in different orders)
    rng = np.random.default_rng(seed)
    m = max(1, int(density * n * (n - 1) / 2))
    edges = rng.integers(0, n, (m, 2))
    edges = edges[edges[:, 0] != edges[:, 1]]
    weights = rng.integers(1, 4, len(edges)).astype(float) if integer_weights else (
        rng.random(len(edges)) + 0.01)
    matrix = weighted_graph_matrix(n, edges.reshape(-1, 2), weights)
    csr = laplacian_csr(matrix)
    aggregate, n_agg = agg.csr_pairwise_aggregate(*csr, agg.PAIRWISE_STRENGTH)
    expect, n_expect = ref.pairwise_reference(matrix, agg.PAIRWISE_STRENGTH)
    np.testing.assert_array_equal(aggregate, expect)
    assert n_agg == n_expect
    if integer_weights:
        aggregate, n_agg = agg.double_pairwise_aggregate(*csr)
        expect, n_expect = ref.double_pairwise_reference(matrix, agg.PAIRWISE_STRENGTH)
        np.testing.assert_array_equal(aggregate, expect)
        assert n_agg == n_expect


def assert_connected_pieces(matrix, aggregate):
    for label in np.unique(aggregate[aggregate >= 0]):
        members = np.flatnonzero(aggregate == label)
        n_comp, _ = csgraph.connected_components(matrix[members][:, members])
        assert n_comp == 1, label


# ---------------------------------------------------------------------------------------
# the split of oversized aggregates
# ---------------------------------------------------------------------------------------
def oversized_case(rng):
    """A level with two oversized aggregates and many small ones: a random tree (nodes
    0-999; its first 600 nodes are a connected subtree) joined to a chain (1000-1999); keys
    put tree nodes 0-599 in one block and chain nodes 1000-1499 in another, the rest in
    blocks of three consecutive nodes."""
    tree = random_tree(1000, rng).edges
    run = np.arange(1000, 2000)
    edges = np.concatenate([tree, np.c_[run[:-1], run[1:]], [[999, 1000]]])
    graph = Graph(rng.random((2000, 2)), edges)
    level = gs.CSRLevel.from_scipy(graph.laplacian())
    node = np.arange(2000)
    key = np.where(node < 600, 0, np.where((node >= 1000) & (node < 1500), 1, 2 + node // 3))
    aggregate, n_agg = agg.csr_block_aggregate(level.indptr, level.indices, level.data, key)
    return graph, level, aggregate, n_agg


def test_split_oversized_equals_per_aggregate_reference():
    rng = np.random.default_rng(11)
    graph, level, aggregate, n_agg = oversized_case(rng)
    max_size = 32
    split, n_split_agg, n_split = agg.split_oversized(
        level.indptr, level.indices, level.data, aggregate, n_agg, max_size
    )
    size = np.bincount(aggregate, minlength=n_agg)
    assert n_split == np.count_nonzero(size > max_size) == 2
    # the reference: each oversized aggregate's own graph, pairwise-aggregated alone
    matrix = graph.laplacian()
    labels = [("kept", int(a)) for a in aggregate]
    for label in np.flatnonzero(size > max_size):
        members = np.flatnonzero(aggregate == label)
        pieces, _ = ref.double_pairwise_reference(matrix[members][:, members],
                                                     agg.PAIRWISE_STRENGTH)
        for node, piece in zip(members, pieces, strict=True):
            labels[node] = ("split", int(label), int(piece))
    ids = {}
    expect = np.array([ids.setdefault(key, len(ids)) for key in labels])  # first appearance
    np.testing.assert_array_equal(split, expect)
    assert n_split_agg == len(ids)


def test_split_oversized_refines_only_oversized_aggregates_into_connected_pieces():
    rng = np.random.default_rng(12)
    graph, level, aggregate, n_agg = oversized_case(rng)
    split, n_new, _ = agg.split_oversized(
        level.indptr, level.indices, level.data, aggregate, n_agg, 32
    )
    size = np.bincount(aggregate, minlength=n_agg)
    assert n_new > n_agg
    pairs = np.unique(np.c_[split, aggregate], axis=0)
    assert len(np.unique(pairs[:, 0])) == len(pairs)  # each piece inside one aggregate
    small = size[aggregate] <= 32
    kept = np.unique(np.c_[split[small], aggregate[small]], axis=0)
    assert len(np.unique(kept[:, 1])) == len(kept)  # small aggregates unchanged
    assert_connected_pieces(graph.laplacian(), split)
    pieces = np.unique(split[~small]).size
    assert np.count_nonzero(~small) / pieces >= 3  # pairs of pairs (fewer where left alone)
    unsplit, n_same, n_split = agg.split_oversized(
        level.indptr, level.indices, level.data, aggregate, n_agg, size.max()
    )
    assert n_split == 0 and n_same == n_agg and unsplit is aggregate


# ---------------------------------------------------------------------------------------
# convergence where positions do not follow the edges
# ---------------------------------------------------------------------------------------
def error_bound(graph, result, direct):
    """Bound on ``max |(a - mean a) - (d - mean d)|`` of two maps of one connected graph.

    Each map's error, less its mean, is ``L^+ r``: at most ``||r|| / lambda_2`` in the
    2-norm, hence in the max norm, with ``||r|| = residual * ||s||``. For a connected graph
    of unit conductances ``lambda_2 >= 4 / (n D)`` (Mohar 1991); with conductances of at
    least ``c`` the Laplacian exceeds ``c`` times the unit one, so ``lambda_2 >= 4 c / (n D)``.
    The diameter ``D`` is at most twice the eccentricity of any node. (The bound is loose,
    ~1e6 times the errors measured, but it follows from the residual alone.)
    """
    n = graph.n_nodes
    hops = csgraph.shortest_path(graph.adjacency(), unweighted=True, indices=0)
    assert np.all(np.isfinite(hops))  # connected
    inverse_lambda2 = n * 2 * hops.max() / (4 * graph.conductance.min())
    s_norm = np.linalg.norm(result.source - result.sink)
    return (result.residual + direct.residual) * s_norm * inverse_lambda2


UNFAITHFUL = {
    "chain-5000": (chain, 5000),
    "random-tree-8000": (random_tree, 8000),
    "sparse-random-6000": (sparse_random, 6000),
}


@pytest.mark.parametrize("name", UNFAITHFUL.keys())
def test_amg_converges_when_positions_do_not_follow_the_edges(name):
    # fails on the old rule: the chain stopped at max_iter (residual 1e-3), the tree needed
    # 239 iterations; measured now 24, 18 and 11. The bound of 40 leaves a margin of 1.6 over
    # the worst measured on chains of 2000-25 000 nodes (22-25)
    make, n = UNFAITHFUL[name]
    graph = make(n, np.random.default_rng(7))
    result = solve_activity(graph, 0, n - 1, method="amg")
    assert result.status == "converged" and result.residual <= 1e-8
    assert result.iterations <= 40
    assert result.message == ""
    # the reported residual is the true one
    s = result.source - result.sink
    true = np.linalg.norm(s - graph.laplacian() @ result.activity) / np.linalg.norm(s)
    assert true == pytest.approx(result.residual, rel=1e-3, abs=1e-13)
    direct = solve_activity(graph, 0, n - 1, method="direct")
    a = result.activity - result.activity.mean()
    d = direct.activity - direct.activity.mean()
    assert np.abs(a - d).max() <= error_bound(graph, result, direct)


def test_amg_converges_on_a_mesh_with_a_randomly_placed_chain():
    # a mixed graph: the mesh keeps its block aggregates, the chain's are split (old rule:
    # max_iter here, 105 iterations with another draw, max_iter at 30 000 nodes; now 18)
    graph = mesh_with_chain(9000, np.random.default_rng(8))
    result = solve_activity(graph, 0, graph.n_nodes - 1, method="amg")
    assert result.status == "converged" and result.iterations <= 40
    direct = solve_activity(graph, 0, graph.n_nodes - 1, method="direct")
    a = result.activity - result.activity.mean()
    d = direct.activity - direct.activity.mean()
    assert np.abs(a - d).max() <= error_bound(graph, result, direct)


# ---------------------------------------------------------------------------------------
# above three dimensions: greedy, or pairwise on trees
# ---------------------------------------------------------------------------------------
class GreedyAMG(gs.AMGSolver):
    rule = "greedy"


def amg_on(graph):
    g, src, snk, blocked = check_inputs(graph, 0, graph.n_nodes - 1, None, "neumann")
    problem = Problem(g, src, snk, blocked, "neumann")
    return problem, gs.AMGSolver(problem.operator), GreedyAMG(problem.operator)


def test_a_tree_above_three_dimensions_is_aggregated_pairwise():
    # greedy aggregation leaves a random tree's hubs gathering star-shaped aggregates: 46
    # iterations on this one (73 on a 30 000-node 5-D tree); pairwise 16 (16), as on the
    # trees of the blocks rule above (11-24). The bound leaves a margin of 1.5
    graph = random_tree(8000, np.random.default_rng(11), dim=4)
    problem, auto, greedy = amg_on(graph)
    _, iterations, status, residual, _ = auto.solve(problem.rhs)
    _, greedy_iterations, _, _, _ = greedy.solve(problem.rhs)
    assert status == "converged" and residual <= 1e-8
    assert iterations <= 25 < greedy_iterations
    result = solve_activity(graph, 0, graph.n_nodes - 1, method="amg")
    direct = solve_activity(graph, 0, graph.n_nodes - 1, method="direct")
    assert result.iterations == iterations  # solve_activity takes the same rule
    a = result.activity - result.activity.mean()
    d = direct.activity - direct.activity.mean()
    assert np.abs(a - d).max() <= error_bound(graph, result, direct)


def test_a_dense_graph_above_three_dimensions_keeps_greedy_aggregation():
    # a 4-D 8-nearest-neighbour graph (mean degree ~9.5): greedy coarsens it ~18-fold per
    # level, pairwise only ~4-fold, which cost 1.6-2.5x the time on such graphs
    rng = np.random.default_rng(12)
    points = rng.random((3000, 4))
    _, nearest = cKDTree(points).query(points, 9)
    graph = Graph(points, np.c_[np.repeat(np.arange(3000), 8), nearest[:, 1:].ravel()])
    _, auto, greedy = amg_on(graph)
    assert len(auto.hierarchy.aggregates) == len(greedy.hierarchy.aggregates)
    for a, b in zip(auto.hierarchy.aggregates, greedy.hierarchy.aggregates, strict=True):
        np.testing.assert_array_equal(a, b)


def test_an_unknown_aggregation_rule_is_refused():
    graph = chain(50, np.random.default_rng(13))
    g, src, snk, blocked = check_inputs(graph, 0, 49, None, "neumann")
    problem = Problem(g, src, snk, blocked, "neumann")
    level = gs.CSRLevel.from_scipy(problem.operator.csr(), problem.operator.excess())
    with pytest.raises(ValueError, match="rule must be one of"):
        gs.AggregationHierarchy(level, rule="blockz")


# ---------------------------------------------------------------------------------------
# faithful positions: as before
# ---------------------------------------------------------------------------------------
class UnsplitAMG(gs.AMGSolver):
    """The AMG solver as it was: block aggregates never split."""

    max_nodes_per_cell = 10**9


def test_delaunay_graph_converges_as_before():
    # faithful positions put at most 15 nodes in a 2 x 2 block (limit 32): the hierarchy is
    # the one the blocks rule alone builds, bit for bit, and so is the solve (16 iterations)
    graph = delaunay(30000, np.random.default_rng(9))
    g, src, snk, blocked = check_inputs(graph, 0, graph.n_nodes - 1, None, "neumann")
    problem = Problem(g, src, snk, blocked, "neumann")
    new, old = gs.AMGSolver(problem.operator), UnsplitAMG(problem.operator)
    assert len(new.hierarchy.aggregates) == len(old.hierarchy.aggregates)
    for a, b in zip(new.hierarchy.aggregates, old.hierarchy.aggregates, strict=True):
        np.testing.assert_array_equal(a, b)
    x_new, it_new, status, _, _ = new.solve(problem.rhs)
    x_old, it_old, _, _, _ = old.solve(problem.rhs)
    assert status == "converged" and it_new == it_old <= 20
    np.testing.assert_array_equal(x_new, x_old)


# ---------------------------------------------------------------------------------------
# messages of a solve that stops short
# ---------------------------------------------------------------------------------------
STOPS = {
    "amg-max-iter": ("amg", {"max_iter": 1}, "max_iter",
                     "did not reach rtol 1e-08 in 1 iteration: relative residual "),
    "amg-time-budget": ("amg", {"time_budget": 1e-9}, "time_budget",
                        "time budget of 1e-09 s ran out after 0 iterations, before rtol 1e-08"),
    "multigrid-max-iter": ("multigrid", {"max_iter": 1}, "max_iter",
                           "did not reach rtol 1e-08 in 1 iteration: relative residual "),
}


@pytest.mark.parametrize("name", STOPS.keys())
def test_a_solve_that_stops_short_says_why(name):
    method, options, status, fragment = STOPS[name]
    rng = np.random.default_rng(10)
    graph = chain(3000, rng) if method == "amg" else GridGraph((64, 64))
    result = solve_activity(graph, 0, graph.n_nodes - 1, method=method, **options)
    assert result.status == status
    assert fragment in result.message
    assert f"relative residual {result.residual:.3g}" in result.message


def test_relaxation_that_stops_short_says_why_and_a_fixed_run_does_not():
    graph = GridGraph((12, 12))
    short = relax(graph, 0, graph.n_nodes - 1, steps=5, rtol=1e-8)
    assert short.status == "max_iter"
    assert short.message.startswith("did not reach rtol 1e-08 in 5 iterations: ")
    assert f"relative residual {short.residual:.3g}" in short.message
    fixed = relax(graph, 0, graph.n_nodes - 1, steps=5, rtol=None)  # ran the steps it was given
    assert fixed.message == ""

