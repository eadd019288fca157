"""The PDA map: kernel against its NumPy twin, linearity in the velocity, continuity of the
coarse code, an exactly learnable plant, driving from interneurons, exploration streams."""

import numpy as np
import pytest
from scipy.spatial import Delaunay

import sim
from pda_net import Exploration, PDAMap, coarse_code
from pda_net._pda_map import _delta_rule_kernel, _delta_rule_numpy, directed_connections_csr
from sim._protocol import PhiHat


def _delaunay_graph(nodes):
    simplices = Delaunay(nodes).simplices
    pairs = set()
    for simplex in simplices:
        for a in range(len(simplex)):
            for b in range(a + 1, len(simplex)):
                pairs.add(tuple(sorted((int(simplex[a]), int(simplex[b])))))
    return np.array(sorted(pairs), dtype=np.int64)


@pytest.fixture(scope="module")
def grid_geometry():
    # A jittered 8 x 8 grid on the unit square and its Delaunay graph.
    rng = np.random.default_rng(0)
    g = np.stack(np.meshgrid(np.linspace(0, 1, 8), np.linspace(0, 1, 8)), -1).reshape(-1, 2)
    nodes = g + rng.uniform(-0.02, 0.02, g.shape)
    return nodes, _delaunay_graph(nodes)


def _affine_plant(rng, n):
    """u = A0 q̇ + b0 + C q: exactly representable by every node's local model."""
    A0 = np.array([[2.0, -1.0], [0.5, 3.0]])
    b0 = np.array([0.3, -0.7])
    C = np.array([[1.5, 0.0], [-2.0, 1.0]])
    q = rng.random((n, 2))
    qdot = rng.normal(size=(n, 2))
    u = qdot @ A0.T + b0 + q @ C.T
    return q, qdot, u, (A0, b0, C)


# ---------------------------------------------------------------------------------------
# kernel and twin


@pytest.mark.parametrize("rule", ["local", "nlms", "lms"])
@pytest.mark.parametrize("annealing", [0.0, 5.0], ids=["constant", "annealed"])
def test_kernel_matches_numpy_twin(grid_geometry, rule, annealing):
    nodes, edges = grid_geometry
    rng = np.random.default_rng(1)
    q, qdot, u, _ = _affine_plant(rng, 200)
    pda = PDAMap(rule=rule, learning_rate=0.05 if rule == "lms" else 1.0,
                 velocity_scale=1.0).set_geometry(nodes, edges)
    pda._init_weights(qdot, 2)
    index, weight, x, r = pda._inputs(q, qdot)
    rates = np.array([pda.learning_rate, pda.normalization_floor,
                      {"lms": 0, "nlms": 1, "local": 2}[rule], annealing])
    outs = []
    for core in (_delta_rule_kernel, _delta_rule_numpy):
        # Non-zero starting weights, so that every term of the prediction is exercised.
        W = np.full(pda.connection_weights_.shape, 0.1)
        b = np.full(pda.bias_weights_.shape, -0.2)
        activity = np.zeros(nodes.shape[0])
        residual = np.empty_like(u)
        core(index, weight, x, r, u, pda.indptr_, pda.directions_, W, b, activity, rates,
             residual)
        outs.append((W, b, activity, residual))
    # Same arithmetic in a different summation order: agreement to round-off.
    for fast, slow in zip(*outs, strict=True):
        np.testing.assert_allclose(fast, slow, rtol=1e-10, atol=1e-12)


# ---------------------------------------------------------------------------------------
# the learned model


@pytest.fixture(scope="module")
def trained_affine(grid_geometry):
    nodes, edges = grid_geometry
    rng = np.random.default_rng(2)
    q, qdot, u, truth = _affine_plant(rng, 100000)
    pda = PDAMap().set_geometry(nodes, edges)
    pda.partial_fit(q, qdot, u)
    return pda, truth


def test_exactly_representable_plant_is_learned(trained_affine):
    # Every node's local model (Â_i, b_i + P_i (q − w_i)) can equal the affine plant, and the
    # data are noise free, so the local delta rule converges to it: the error shrinks
    # geometrically, far below any approximation error of a real plant.
    pda, (A0, b0, C) = trained_affine
    rng = np.random.default_rng(3)
    q = rng.uniform(0.1, 0.9, (500, 2))
    np.testing.assert_allclose(pda.A_hat(q), np.broadcast_to(A0, (500, 2, 2)), atol=1e-4)
    np.testing.assert_allclose(pda.b_hat(q), b0 + q @ C.T, atol=1e-4)


def test_phi_hat_is_linear_in_the_velocity(trained_affine):
    # Theorems 2.2-2.4 need Φ̂(q, q̇) = Â(q) q̇ + b̂(q): affine in q̇ at every q.
    pda, _ = trained_affine
    rng = np.random.default_rng(4)
    q = rng.random(2)
    v1, v2 = rng.normal(size=(2, 2))
    a, b = 0.7, -1.9
    base = pda(q, np.zeros(2))
    lhs = pda(q, a * v1 + b * v2) - base
    rhs = a * (pda(q, v1) - base) + b * (pda(q, v2) - base)
    np.testing.assert_allclose(lhs, rhs, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(pda(q, v1), pda.A_hat(q) @ v1 + pda.b_hat(q), rtol=1e-12)
    np.testing.assert_array_equal(base, pda.b_hat(q))


def test_satisfies_phi_hat_protocol(trained_affine):
    pda, _ = trained_affine
    assert isinstance(pda, PhiHat)
    assert (pda.state_dim, pda.control_dim) == (2, 2)
    assert pda.A_hat(np.zeros(2)).shape == (2, 2)
    assert pda.b_hat(np.zeros(2)).shape == (2,)


def test_drive_from_interneurons_equals_phi_hat_of_the_speed(trained_affine):
    # Interneurons carrying a speed field's components ⟨d_ij, v⟩ drive the control neurons
    # to Φ̂(q, v): the network can control the plant directly from its interneurons.
    pda, _ = trained_affine
    q = np.array([0.43, 0.61])
    v = np.array([0.2, -0.5])
    activity = pda.directions_ @ v
    np.testing.assert_allclose(pda.drive(q, activity), pda(q, v), rtol=1e-12, atol=1e-12)


def test_coarse_code_is_a_continuous_partition_of_unity(grid_geometry):
    nodes, _ = grid_geometry
    rng = np.random.default_rng(5)
    q = rng.random((300, 2))
    step = 1e-7 * rng.normal(size=q.shape)
    sigma = 0.14

    def dense(points):
        index, weight = coarse_code(nodes, points, 5, sigma)
        out = np.zeros((points.shape[0], nodes.shape[0]))
        np.put_along_axis(out, index, weight, axis=1)
        return out, weight

    g0, w0 = dense(q)
    g1, _ = dense(q + step)
    assert np.all(w0 >= 0)
    np.testing.assert_allclose(w0.sum(axis=1), 1.0, rtol=1e-12)
    # The weights are Lipschitz with a constant of order k / σ ≈ 40 per unit length, so a
    # 1e-7 step moves them by ~1e-6; a node entering or leaving with non-zero weight would
    # jump by ~1/k = 0.2.
    assert np.abs(g1 - g0).max() < 1e-4


def test_same_data_same_map_and_batches_do_not_matter(grid_geometry):
    nodes, edges = grid_geometry
    rng = np.random.default_rng(6)
    q, qdot, u, _ = _affine_plant(rng, 3000)
    one = PDAMap(velocity_scale=1.0).set_geometry(nodes, edges).partial_fit(q, qdot, u)
    two = PDAMap(velocity_scale=1.0).set_geometry(nodes, edges)
    two.partial_fit(q[:1234], qdot[:1234], u[:1234]).partial_fit(q[1234:], qdot[1234:],
                                                                 u[1234:])
    np.testing.assert_array_equal(one.connection_weights_, two.connection_weights_)
    np.testing.assert_array_equal(one.bias_weights_, two.bias_weights_)


def test_directed_connections_cover_both_directions(grid_geometry):
    nodes, edges = grid_geometry
    indptr, src, dst, directions = directed_connections_csr(nodes, edges)
    assert src.shape[0] == 2 * edges.shape[0]
    assert set(zip(src.tolist(), dst.tolist(), strict=True)) == (
        {(int(a), int(b)) for a, b in edges} | {(int(b), int(a)) for a, b in edges})
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0)
    np.testing.assert_array_equal(np.diff(indptr), np.bincount(src, minlength=len(nodes)))


# ---------------------------------------------------------------------------------------
# validation


def _fitted(grid_geometry):
    nodes, edges = grid_geometry
    rng = np.random.default_rng(7)
    q, qdot, u, _ = _affine_plant(rng, 50)
    return PDAMap().set_geometry(nodes, edges).partial_fit(q, qdot, u)


@pytest.mark.parametrize(
    ("call", "error", "fragment"),
    [
        (lambda g: PDAMap(rule="hebb").set_geometry(*g), ValueError, "rule"),
        (lambda g: PDAMap(learning_rate=2.5).set_geometry(*g), ValueError, "learning_rate"),
        (lambda g: PDAMap(n_active=0).set_geometry(*g), ValueError, "n_active"),
        (lambda g: PDAMap(width=True).set_geometry(*g), TypeError, "width"),
        (lambda g: PDAMap().set_geometry(g[0], g[1] + 1000), ValueError, "edges"),
        (lambda g: PDAMap().set_geometry(g[0], g[1].astype(float)), TypeError, "edges"),
        (lambda g: PDAMap().set_geometry(g[0][:1], g[1][:0]), ValueError, "nodes"),
        (lambda g: PDAMap().partial_fit(np.zeros((3, 2)), np.zeros((3, 2)), np.zeros((3, 2))),
         RuntimeError, "set_geometry"),
        (lambda g: PDAMap().set_geometry(*g).A_hat(np.zeros(2)), RuntimeError, "not trained"),
        (lambda g: PDAMap().set_geometry(*g).partial_fit(np.zeros((3, 3)), np.zeros((3, 3)),
                                                         np.zeros((3, 2))), ValueError, "q"),
        (lambda g: PDAMap().set_geometry(*g).partial_fit(np.zeros((3, 2)), np.zeros((2, 2)),
                                                         np.zeros((3, 2))), ValueError,
         "same number of rows"),
        (lambda g: PDAMap().set_geometry(*g).partial_fit(np.full((3, 2), np.nan),
                                                         np.zeros((3, 2)), np.zeros((3, 2))),
         ValueError, "finite"),
        (lambda g: _fitted(g).partial_fit(np.zeros((3, 2)), np.zeros((3, 2)),
                                          np.zeros((3, 3))), ValueError, "u must have 2"),
        (lambda g: _fitted(g)(np.zeros(3), np.zeros(3)), ValueError, "q must have shape"),
        (lambda g: _fitted(g).drive(np.zeros(2), np.zeros(3)), ValueError,
         "interneuron_activity"),
    ],
    ids=["rule", "learning-rate", "n-active", "width-bool", "edges-range", "edges-float",
         "one-node", "unbound", "untrained", "q-columns", "rows", "nan", "u-columns",
         "query-shape", "drive-shape"],
)
def test_bad_input_table(grid_geometry, call, error, fragment):
    with pytest.raises(error, match=fragment):
        call(grid_geometry)


# ---------------------------------------------------------------------------------------
# exploration


@pytest.mark.parametrize("plant", ["bioreactor", "arm"])
def test_exploration_stream_does_not_depend_on_batching(plant):
    a = Exploration(plant, random_state=11)
    b = Exploration(plant, random_state=11)
    whole = a.sample(60)
    parts = [b.sample(25), b.sample(35)]
    for i in range(3):
        np.testing.assert_array_equal(whole[i], np.concatenate([p[i] for p in parts]))


def test_exploration_state_round_trip():
    a = Exploration("bioreactor", random_state=3)
    a.sample(17)
    b = Exploration("bioreactor", random_state=99).set_state(a.get_state())
    for x, y in zip(a.sample(10), b.sample(10), strict=True):
        np.testing.assert_array_equal(x, y)
    assert b.n_samples_drawn_ == 27


def test_exploration_triples_obey_the_plant():
    # The triples are what the plant does: the analytic inverse dynamics of the measured
    # motion gives back the applied action (Euler differences over one step are exact for
    # ċ and, from rest, for θ̈; only round-off remains).
    q, cdot, u = Exploration("bioreactor", random_state=1).sample(50)
    back = np.array([sim.bioreactor_inverse_dynamics(c, v) for c, v in zip(q, cdot,
                                                                           strict=True)])
    np.testing.assert_allclose(back, u, atol=1e-9)
    theta, thetaddot, torque = Exploration("arm", random_state=1).sample(50)
    back = np.array([sim.arm_simplified_inverse_dynamics(t, a) for t, a in zip(
        theta, thetaddot, strict=True)])
    np.testing.assert_allclose(back, torque, atol=1e-8)
    region = Exploration("arm").region
    assert np.all(region.contains(theta))


@pytest.mark.parametrize(
    ("kwargs", "error", "fragment"),
    [
        ({"plant": "pendulum"}, ValueError, "plant"),
        ({"plant": "arm", "params": sim.BioreactorParams()}, TypeError, "ArmParams"),
        ({"plant": "arm", "random_state": 1.5}, TypeError, "random_state"),
        ({"plant": "arm", "random_state": -1}, ValueError, "non-negative"),
    ],
    ids=["plant", "params", "seed-type", "seed-sign"],
)
def test_exploration_bad_input_table(kwargs, error, fragment):
    plant = kwargs.pop("plant")
    with pytest.raises(error, match=fragment):
        Exploration(plant, **kwargs)
