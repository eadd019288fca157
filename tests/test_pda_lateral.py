"""Lateral connections: competitive Hebbian learning with ageing against its twin, the
Delaunay oracle, and the induced Delaunay graph on dense uniform data."""

import numpy as np
import pytest

from pda_net._delaunay import delaunay_agreement, delaunay_edges, induced_delaunay_edges
from pda_net._geometry import GeometryLayer, NotFittedError
from pda_net._lateral import LateralConnections, _chl_numpy

MAX_AGE = 50


def _check_symmetric(lat):
    """Every stored connection appears in both rows with the same age."""
    nbr, age = lat.adjacency_, lat.adjacency_ages_
    for i, p in zip(*np.nonzero(nbr >= 0), strict=True):
        j = nbr[i, p]
        q = np.flatnonzero(nbr[j] == i)
        assert q.size == 1
        assert age[j, q[0]] == age[i, p]
        assert np.count_nonzero(nbr[i] == j) == 1


@pytest.mark.parametrize("max_age", [3, 10, 1000], ids=["age3", "age10", "age1000"])
def test_chl_kernel_matches_twin(max_age):
    rng = np.random.default_rng(0)
    n, m = 40, 6000
    winners = rng.integers(0, n, m)
    runners = (winners + rng.integers(1, 6, m)) % n
    reseeded = np.where(rng.random(m) < 0.01, rng.integers(0, n, m), -1)
    lat = LateralConnections(max_age=max_age, max_degree=n)._learn_pairs(n, 2, winners, runners,
                                                                         reseeded)
    twin = _chl_numpy(winners, runners, reseeded, n, max_age)
    expected = np.array(sorted(twin), dtype=np.int64).reshape(-1, 2)
    np.testing.assert_array_equal(lat.edges_, expected)
    np.testing.assert_array_equal(lat.ages_, [twin[tuple(e)] for e in expected])
    _check_symmetric(lat)


def test_full_rows_evict_their_oldest_connection():
    rng = np.random.default_rng(1)
    n, m = 30, 4000
    winners = rng.integers(0, n, m)
    runners = (winners + rng.integers(1, n, m)) % n
    lat = LateralConnections(max_age=10**6, max_degree=4)._learn_pairs(
        n, 2, winners, runners, np.full(m, -1))
    assert np.all((lat.adjacency_ >= 0).sum(axis=1) <= 4)
    _check_symmetric(lat)
    # the last competition's pair is always present (just refreshed, age 0)
    last = tuple(sorted((int(winners[-1]), int(runners[-1]))))
    assert last in set(map(tuple, lat.edges_))


def test_ages_bounded_by_max_age():
    rng = np.random.default_rng(2)
    layer = GeometryLayer(150, random_state=0)
    lat = LateralConnections(max_age=20)
    layer.fit(rng.random((30000, 2)), lateral=lat)
    assert lat.ages_.max() <= 20
    assert np.all(lat.edges_[:, 0] < lat.edges_[:, 1])
    order = np.lexsort((lat.edges_[:, 1], lat.edges_[:, 0]))
    np.testing.assert_array_equal(order, np.arange(len(order)))
    _check_symmetric(lat)


@pytest.mark.parametrize("dim", [2, 3], ids=["2d", "3d"])
def test_winner_runner_up_pairs_are_delaunay_edges(dim):
    """On fixed nodes, every pair CHL creates is a Delaunay edge (the second-order Voronoi
    region of a non-Delaunay pair is empty); with no ageing it is exactly the induced
    Delaunay graph on the same data."""
    rng = np.random.default_rng(3)
    nodes = rng.random((200, dim))
    X = rng.random((20000, dim))
    lat = LateralConnections(max_age=10**9, max_degree=64).partial_fit(nodes, X)
    dela = set(map(tuple, delaunay_edges(nodes)))
    assert set(map(tuple, lat.edges_)) <= dela
    result = delaunay_agreement(nodes, lat.edges_, X)
    assert result.agreement == 1.0
    assert result.n_learned == len(induced_delaunay_edges(nodes, X))


def test_learned_graph_approaches_induced_delaunay_on_dense_uniform_data():
    """Concurrent WTA + CHL with ageing on dense 2-D uniform data.

    Precision: a learned edge that is not induced-Delaunay is stale (its nodes moved after it
    was last refreshed); with ε_f = 0.01 a node drifts by a small fraction of the spacing per
    max_age wins, so stale edges must be rare: precision >= 0.98.

    Recall follows from a renewal model of ageing: the age of edge (i, j) counts the wins of i
    or j since its last refresh, and each such win refreshes it with probability
    q_ij = (c_ij + c_ji)/(w_i + w_j) (c: winner/runner-up counts, w: win counts, measured on
    held-out data). The edge is absent at the end with probability (1 - q_ij)^(max_age + 1),
    so the expected recall is mean(1 - (1 - q)^(max_age + 1)). With ~800 reference edges the
    binomial spread of the measured recall is ~0.01: we allow 0.03 (3σ). Sliver edges (tiny
    second-order regions, q < 5 %) are what is missing; edges with q >= 0.1 must be learned
    ((0.9)^51 < 0.5 %), recall >= 0.98 on them.
    """
    rng = np.random.default_rng(4)
    n = 300
    layer = GeometryLayer(n, random_state=1)
    lat = LateralConnections(max_age=MAX_AGE)
    layer.fit(rng.random((300 * n, 2)), lateral=lat)
    test = rng.random((400000, 2))
    result = delaunay_agreement(layer.nodes_, lat.edges_, test)
    assert result.precision >= 0.98

    idx, _ = layer.nearest(test, 2)
    wins = np.bincount(idx[:, 0], minlength=n)
    counts = np.bincount(idx[:, 0] * n + idx[:, 1], minlength=n * n).reshape(n, n)
    ref = induced_delaunay_edges(layer.nodes_, test)
    i, j = ref[:, 0], ref[:, 1]
    q = (counts[i, j] + counts[j, i]) / (wins[i] + wins[j])
    predicted = np.mean(1 - (1 - q) ** (MAX_AGE + 1))
    learned = set(map(tuple, lat.edges_))
    have = np.array([tuple(e) in learned for e in ref])
    assert abs(result.recall - predicted) <= 0.03, (result.recall, predicted)
    assert have[q >= 0.1].mean() >= 0.98
    assert result.agreement >= predicted - 0.05


def test_partial_fit_with_layer_uses_its_index_and_matches_array_nodes():
    rng = np.random.default_rng(5)
    layer = GeometryLayer(100, random_state=0).fit(rng.random((20000, 2)))
    X = rng.random((5000, 2))
    a = LateralConnections().partial_fit(layer, X)
    b = LateralConnections().partial_fit(layer.nodes_.copy(), X)
    np.testing.assert_array_equal(a.edges_, b.edges_)
    np.testing.assert_array_equal(a.ages_, b.ages_)


def test_from_edges_round_trip_and_graph():
    rng = np.random.default_rng(6)
    layer = GeometryLayer(80, random_state=0)
    lat = LateralConnections()
    layer.fit(rng.random((10000, 2)), lateral=lat)
    copy = LateralConnections.from_edges(80, lat.edges_, lat.ages_)
    np.testing.assert_array_equal(copy.edges_, lat.edges_)
    np.testing.assert_array_equal(copy.ages_, lat.ages_)
    graph = lat.to_graph(layer.nodes_)
    np.testing.assert_array_equal(graph.edges, lat.edges_)
    np.testing.assert_array_equal(graph.positions, layer.nodes_)


@pytest.mark.parametrize(
    ("call", "error", "fragment"),
    [
        (lambda: LateralConnections(max_age=0).partial_fit(np.zeros((3, 2)), np.zeros((1, 2))),
         ValueError, "max_age"),
        (lambda: LateralConnections().partial_fit(np.zeros((3, 2)), np.zeros((1, 3))),
         ValueError, "features"),
        (lambda: LateralConnections().partial_fit(np.zeros((1, 2)), np.zeros((1, 2))),
         ValueError, "at least 2"),
        (lambda: LateralConnections.from_edges(3, [[0, 3]]), ValueError, "index nodes"),
        (lambda: LateralConnections.from_edges(3, [[1, 1]]), ValueError, "self-loops"),
        (lambda: LateralConnections.from_edges(3, [[0.5, 1]]), ValueError, "integer"),
        (lambda: LateralConnections().edges_, NotFittedError, "not fitted"),
        (lambda: delaunay_agreement(np.zeros((3, 2)), [[0, 5]], np.zeros((1, 2))), ValueError,
         "index nodes"),
    ],
    ids=["age0", "dim-mismatch", "one-node", "edge-range", "self-loop", "float-edges",
         "unfitted", "agreement-range"],
)
def test_invalid_input_raises(call, error, fragment):
    with pytest.raises(error, match=fragment):
        call()
