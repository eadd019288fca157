"""The geometry-discretising layer: WTA kernel vs its NumPy twin, exact winner search,
quantisation, dead units, determinism, coarse coding, input validation."""

import numpy as np
import pytest

from pda_net._geometry import (
    GeometryLayer,
    NotFittedError,
    _build_grid,
    _empty_grid,
    _knn_batch,
    _wta_kernel,
    _wta_numpy,
)


def _uniform(rng, n, dim=2):
    return rng.random((n, dim))


def _l_shape(rng, n):
    """Uniform samples of the non-convex L = [0,1]² minus [0.4,1]²."""
    out = np.empty((0, 2))
    while len(out) < n:
        x = rng.random((2 * n, 2))
        out = np.vstack([out, x[(x[:, 0] < 0.4) | (x[:, 1] < 0.4)]])
    return out[:n]


def _hexagon_mean_distance():
    """Mean distance from the centre over a regular hexagon of unit area (closed form).

    Over one of its six equilateral wedges with apothem h, in polar coordinates:
    ∫∫ r · r dr dθ / ∫∫ r dr dθ = (h/3) ∫sec³θ dθ / ((1/2)∫sec²θ dθ) on |θ| <= π/6.
    """
    t = np.pi / 6
    sec3 = np.tan(t) / np.cos(t) + np.log(1 / np.cos(t) + np.tan(t))  # ∫_{-t}^{t} sec³
    sec2 = 2 * np.tan(t)  # ∫_{-t}^{t} sec²
    h = np.sqrt(1 / (6 * np.tan(t)))  # 6 wedges of area h² tan(t) each make unit area
    return (h / 3) * sec3 / (0.5 * sec2)


# ------------------------------------------------------------------ kernel vs twin


@pytest.mark.parametrize("dim", [1, 2, 3], ids=["1d", "2d", "3d"])
@pytest.mark.parametrize("search", ["grid", "brute"])
def test_wta_kernel_matches_numpy_twin(dim, search):
    rng = np.random.default_rng(1)
    # random init on a non-convex (L-shaped in the first two axes) set: dead units appear
    # and the re-seeding branch of both implementations is exercised
    X = rng.random((3000, dim))
    if dim >= 2:
        X = X[(X[:, 0] < 0.3) | (X[:, 1] < 0.3)]
    layer = GeometryLayer(40, init="random", dead_after=60, search=search, random_state=3)
    layer.partial_fit(X[:50])
    before = [a.copy() for a in (layer.nodes_, layer.win_counts_, layer.last_win_,
                                 layer.state_, layer.dead_queue_)]
    twin = _wta_numpy(X[50:], *before[:4], layer._validate_params(), before[4])
    layer.partial_fit(X[50:])
    nodes, wins, last, state, dead, winners, runners, reseeded = twin
    # same operations in the same order on float64: identical up to the last bit
    np.testing.assert_array_equal(layer.nodes_, nodes)
    np.testing.assert_array_equal(layer.win_counts_, wins)
    np.testing.assert_array_equal(layer.last_win_, last)
    np.testing.assert_array_equal(layer.state_, state)
    np.testing.assert_array_equal(layer.dead_queue_, dead)
    assert (reseeded >= 0).sum() > 0, "the re-seeding branch was not exercised"


def test_kernel_reports_winner_and_runner_up_before_the_move():
    rng = np.random.default_rng(2)
    nodes = rng.random((30, 2))
    X = rng.random((200, 2))
    layer = GeometryLayer(30, init=nodes.copy(), search="brute", random_state=0)
    layer.partial_fit(X[:1])
    start = [a.copy() for a in (layer.nodes_, layer.win_counts_, layer.last_win_, layer.state_,
                                layer.dead_queue_)]
    out = _wta_numpy(X[1:], *start[:4], layer._validate_params(), start[4])
    w, r = np.empty(199, np.int64), np.empty(199, np.int64)
    s = np.empty(199, np.int64)
    _wta_kernel(X[1:], *start[:4], layer._validate_params(), _empty_grid(2), w, r, s, start[4])
    np.testing.assert_array_equal(w, out[5])
    np.testing.assert_array_equal(r, out[6])
    assert np.all(w != r)


@pytest.mark.parametrize("dim", [1, 2, 3], ids=["1d", "2d", "3d"])
@pytest.mark.parametrize("layout", ["uniform", "clustered"])
def test_grid_search_is_exact(dim, layout):
    rng = np.random.default_rng(4)
    if layout == "uniform":
        nodes = rng.random((500, dim))
    else:
        centres = rng.random((5, dim))
        nodes = centres[rng.integers(0, 5, 500)] + 0.01 * rng.standard_normal((500, dim))
    # queries inside and far outside the nodes' bounding box (clamped cells)
    X = rng.uniform(-1.0, 2.0, (2000, dim))
    k = 5
    idx, d2 = np.empty((2000, k), np.int64), np.empty((2000, k))
    _knn_batch(X, nodes, _build_grid(nodes), k, idx, d2)
    full = ((X[:, None, :] - nodes[None]) ** 2).sum(axis=2)
    order = np.argsort(full, axis=1, kind="stable")[:, :k]
    np.testing.assert_array_equal(idx, order)
    np.testing.assert_allclose(d2, np.take_along_axis(full, order, axis=1), rtol=1e-12)


def test_grid_and_brute_force_learning_are_bit_identical():
    rng = np.random.default_rng(5)
    X = _uniform(rng, 20000)
    a = GeometryLayer(200, search="grid", random_state=7).fit(X)
    b = GeometryLayer(200, search="brute", random_state=7).fit(X)
    np.testing.assert_array_equal(a.nodes_, b.nodes_)


# ------------------------------------------------------------------ quantisation


def test_quantization_error_falls_with_training():
    rng = np.random.default_rng(6)
    X, test = _uniform(rng, 40000), _uniform(rng, 20000)
    layer = GeometryLayer(100, random_state=0)
    errors = []
    for chunk in np.array_split(X, 8):
        layer.partial_fit(chunk)
        errors.append(layer.quantization_error(test))
    initial = GeometryLayer(100, random_state=0).partial_fit(X[:100])
    assert errors[-1] < 0.8 * initial.quantization_error(test)
    assert errors[-1] <= min(errors[:4])


@pytest.mark.parametrize("n_nodes", [64, 256], ids=["64", "256"])
def test_quantization_error_near_fejes_toth_bound(n_nodes):
    """Fejes Tóth's moment theorem: on a convex polygon with at most six sides, n points have
    mean distance at least that of n regular hexagons of area 1/n, c/√n with
    c = mean distance over a unit-area hexagon (≈ 0.377). The layer must not beat the bound and
    should come within 12 % of it (boundary cells of a square cannot be hexagons; online
    learning with ε_f = 0.01 leaves the nodes jittering)."""
    rng = np.random.default_rng(8)
    X, test = _uniform(rng, 300 * n_nodes), _uniform(rng, 200000)
    layer = GeometryLayer(n_nodes, random_state=1).fit(X, n_epochs=2)
    bound = _hexagon_mean_distance() / np.sqrt(n_nodes)
    qe = layer.quantization_error(test)
    # Monte Carlo error of the mean over 2e5 samples is ~0.2 %; allow 1 % below the bound
    assert 0.99 * bound <= qe <= 1.12 * bound


def test_quantization_error_falls_with_n_nodes():
    rng = np.random.default_rng(9)
    X, test = _uniform(rng, 80000), _uniform(rng, 20000)
    errors = [GeometryLayer(n, random_state=0).fit(X).quantization_error(test)
              for n in (25, 100, 400)]
    # mean distance scales as n^(-1/2) in 2-D: each 4× more nodes halves it (within 20 %)
    ratios = np.array(errors[1:]) / np.array(errors[:-1])
    assert np.all((ratios > 0.4) & (ratios < 0.6)), ratios


# ------------------------------------------------------------------ dead units


@pytest.mark.parametrize("init", ["data", "random"])
def test_no_dead_units_on_uniform_data(init):
    rng = np.random.default_rng(10)
    X, test = _uniform(rng, 60000), _uniform(rng, 100000)
    layer = GeometryLayer(200, init=init, random_state=2).fit(X)
    assert layer.coverage(test) == 1.0


def test_dead_units_on_non_convex_data_are_reseeded():
    rng = np.random.default_rng(11)
    X, test = _l_shape(rng, 100000), _l_shape(rng, 100000)
    # random init in the bounding box leaves ~36 % of the nodes in the missing quadrant
    revived = GeometryLayer(100, init="random", random_state=3).fit(X)
    never = GeometryLayer(100, init="random", dead_after=10**9, random_state=3).fit(X)
    assert never.coverage(test) < 0.8
    assert revived.coverage(test) == 1.0
    assert revived.n_reseeded_ > 0
    assert revived.quantization_error(test) < never.quantization_error(test)


# ------------------------------------------------------------------ determinism


def test_same_seed_gives_bit_identical_nodes():
    rng = np.random.default_rng(12)
    X = _uniform(rng, 20000, dim=3)
    a = GeometryLayer(150, random_state=42).fit(X, n_epochs=2)
    b = GeometryLayer(150, random_state=42).fit(X, n_epochs=2)
    c = GeometryLayer(150, random_state=43).fit(X, n_epochs=2)
    np.testing.assert_array_equal(a.nodes_, b.nodes_)
    np.testing.assert_array_equal(a.win_counts_, b.win_counts_)
    assert not np.array_equal(a.nodes_, c.nodes_)


def test_partial_fit_in_chunks_equals_one_call():
    """The learning state lives entirely in the learned attributes: splitting the stream into
    calls changes nothing (the schedule depends on the sample counter, not on calls)."""
    rng = np.random.default_rng(13)
    X = _uniform(rng, 5000)
    one = GeometryLayer(50, init=X[:50].copy(), dead_after=200, random_state=0).partial_fit(X)
    chunked = GeometryLayer(50, init=X[:50].copy(), dead_after=200, random_state=0)
    for chunk in np.array_split(X, 7):
        chunked.partial_fit(chunk)
    np.testing.assert_array_equal(one.nodes_, chunked.nodes_)
    assert one.n_samples_seen_ == chunked.n_samples_seen_ == 5000


# ------------------------------------------------------------------ queries, coarse coding


@pytest.fixture(scope="module")
def layer_2d():
    rng = np.random.default_rng(14)
    return GeometryLayer(120, random_state=5).fit(_uniform(rng, 30000))


def test_predict_nearest_and_coverage_agree(layer_2d):
    rng = np.random.default_rng(15)
    X = _uniform(rng, 500)
    idx, dist = layer_2d.nearest(X, 3)
    assert np.all(np.diff(dist, axis=1) >= 0)
    np.testing.assert_array_equal(layer_2d.predict(X), idx[:, 0])
    np.testing.assert_allclose(dist[:, 0], np.linalg.norm(X - layer_2d.nodes_[idx[:, 0]], axis=1))
    assert layer_2d.quantization_error(X) == pytest.approx(dist[:, 0].mean())
    assert layer_2d.coverage(layer_2d.nodes_) == 1.0


@pytest.mark.parametrize("width", [None, 0.05], ids=["quadratic", "gaussian"])
@pytest.mark.parametrize("k", [1, 4, 120], ids=["k1", "k4", "kall"])
def test_soft_assign_rows_are_distributions(layer_2d, k, width):
    rng = np.random.default_rng(16)
    idx, w = layer_2d.soft_assign(_uniform(rng, 300), k=k, width=width)
    assert idx.shape == w.shape == (300, k)
    assert np.all(w >= 0)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, rtol=1e-12)


@pytest.mark.parametrize("width", [None, 0.05], ids=["quadratic", "gaussian"])
def test_soft_assign_is_continuous_in_x(layer_2d, width):
    """Along a fine line the dense occupancy vector changes by O(step): the weights vanish when
    a node enters or leaves the k nearest. The hard winner (k=1) jumps by 2 (L1) at every
    Voronoi facet crossed."""
    n = layer_2d.nodes_.shape[0]
    t = np.linspace(0, 1, 20001)[:, None]
    line = np.hstack([0.05 + 0.9 * t, 0.1 + 0.8 * t])
    step = np.linalg.norm(line[1] - line[0])

    def dense(k):
        idx, w = layer_2d.soft_assign(line, k=k, width=width)
        out = np.zeros((len(line), n))
        np.add.at(out, (np.arange(len(line))[:, None], idx), w)
        return out

    jumps = np.abs(np.diff(dense(4), axis=0)).sum(axis=1)
    hard = np.abs(np.diff(dense(1), axis=0)).sum(axis=1)
    assert hard.max() == pytest.approx(2.0)
    # a Lipschitz code: L1 change per step bounded by a constant / node spacing (~0.09) times
    # the step (~6e-5); 0.05 is ~100 such steps' worth, far below a jump of 2
    assert jumps.max() < 0.05, (jumps.max(), step)


# ------------------------------------------------------------------ validation


@pytest.mark.parametrize(
    ("kwargs", "X", "error", "fragment"),
    [
        ({"n_nodes": 0}, np.zeros((5, 2)), ValueError, "n_nodes"),
        ({"n_nodes": 2.5}, np.zeros((5, 2)), TypeError, "n_nodes"),
        ({"learning_rate": 1.5}, np.zeros((5, 2)), ValueError, "learning_rate"),
        ({"learning_rate": 0.1, "final_learning_rate": 0.2}, np.zeros((5, 2)), ValueError,
         "final_learning_rate"),
        ({"init": "kmeans++"}, np.zeros((5, 2)), ValueError, "init"),
        ({"init": np.zeros((4, 2))}, np.zeros((5, 2)), ValueError, "init"),
        ({"search": "kd"}, np.zeros((5, 2)), ValueError, "search"),
        ({}, np.zeros(5), ValueError, "2-D"),
        ({}, np.zeros((0, 2)), ValueError, "at least one sample"),
        ({}, np.array([[0.0, np.nan]]), ValueError, "finite"),
        ({}, np.array([["a", "b"]]), TypeError, "numeric"),
        ({}, np.zeros((4, 2), dtype=complex), TypeError, "real"),
    ],
    ids=["zero-nodes", "float-nodes", "lr>1", "final>initial", "bad-init", "init-shape",
         "bad-search", "1d-X", "empty-X", "nan-X", "string-X", "complex-X"],
)
def test_invalid_input_raises(kwargs, X, error, fragment):
    params = {"n_nodes": 3, **kwargs}
    with pytest.raises(error, match=fragment):
        GeometryLayer(**params).partial_fit(X)


def test_dimension_is_fixed_by_first_partial_fit(layer_2d):
    with pytest.raises(ValueError, match="features"):
        layer_2d.predict(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="k must be"):
        layer_2d.nearest(np.zeros((1, 2)), k=500)


def test_unfitted_layer_raises():
    with pytest.raises(NotFittedError, match="not fitted"):
        GeometryLayer(5).predict(np.zeros((1, 2)))
