"""Sign-properness check (Theorems 2.2/2.4, Corollary 2.5)."""

import numpy as np
import pytest

import sim


def _bioreactor_states(rng, n=200):
    # the operating region of the experiments: c1 in [0.05, 0.3], c2 in [0.6, 0.95]
    return np.column_stack([rng.uniform(0.05, 0.3, n), rng.uniform(0.6, 0.95, n)])


def _arm_states(rng, n=200):
    return rng.uniform(-np.pi, np.pi, size=(n, 3))


def test_bioreactor_gamma_hat_model_is_sign_proper():
    rng = np.random.default_rng(0)
    true = sim.BioreactorPhiHat(sim.BioreactorParams())
    model = sim.BioreactorPhiHat(sim.BioreactorParams(gamma=1.1 * 0.48))
    result = sim.check_sign_properness(true.A_hat, model.A_hat, _bioreactor_states(rng))
    assert result.holds
    assert all(result.fraction_positive[c] == 1.0 for c in result.minimum)
    # γ enters only the drift f, so Â = A = B⁻¹ and the three margins coincide.
    np.testing.assert_allclose(result.margins["AtAhat"], result.margins["AtA"], rtol=1e-12)


def test_nominal_arm_model_is_sign_proper_for_the_perturbed_arm():
    rng = np.random.default_rng(1)
    nominal, perturbed = sim.ArmParams.nominal(), sim.ArmParams.perturbed()
    result = sim.check_sign_properness(lambda q: sim.arm_inertia(q, perturbed),
                                       lambda q: sim.arm_inertia(q, nominal), _arm_states(rng))
    assert result.holds
    # the reported minimum is the margin recomputed by hand at the reported argmin state
    q = result.argmin_state["AtAhat"]
    X = sim.arm_inertia(q, perturbed).T @ sim.arm_inertia(q, nominal)
    assert result.minimum["AtAhat"] == pytest.approx(np.linalg.eigvalsh((X + X.T) / 2)[0])
    assert result.minimum["AtAhat"] == pytest.approx(result.margins["AtAhat"].min())


def test_sign_flipped_model_fails():
    rng = np.random.default_rng(2)
    params = sim.ArmParams.nominal()
    result = sim.check_sign_properness(lambda q: sim.arm_inertia(q, params),
                                       lambda q: -sim.arm_inertia(q, params), _arm_states(rng))
    assert not result.holds
    assert result.fraction_positive["AtAhat"] == 0.0
    # ÂᵀÂ does not see the sign: only the sign-properness condition fails
    assert result.minimum["AhattAhat"] > 0 and result.minimum["AtA"] > 0


def test_margins_scale_with_a_scaled_model():
    rng = np.random.default_rng(3)
    params = sim.ArmParams.nominal()
    states = _arm_states(rng, 20)
    result = sim.check_sign_properness(lambda q: sim.arm_inertia(q, params),
                                       lambda q: 0.5 * sim.arm_inertia(q, params), states)
    np.testing.assert_allclose(result.margins["AtAhat"], 0.5 * result.margins["AtA"],
                               rtol=1e-12)
    np.testing.assert_allclose(result.margins["AhattAhat"], 0.25 * result.margins["AtA"],
                               rtol=1e-12)


def test_non_symmetric_product_uses_the_symmetric_part():
    # AᵀÂ = [[1, 4], [0, 1]]: eigenvalues 1, 1, but vᵀXv < 0 for v = (1, -1); sym has −1.
    result = sim.check_sign_properness(lambda q: np.eye(2),
                                       lambda q: np.array([[1.0, 4.0], [0.0, 1.0]]),
                                       np.zeros((1, 2)))
    assert result.minimum["AtAhat"] == pytest.approx(-1.0)
    assert not result.holds


@pytest.mark.parametrize("states, match", [
    (np.zeros(3), "states"),
    (np.zeros((0, 3)), "states"),
    (np.full((2, 3), np.nan), "states"),
], ids=["1d", "empty", "nan"])
def test_bad_states(states, match):
    with pytest.raises(ValueError, match=match):
        sim.check_sign_properness(np.eye, np.eye, states)
