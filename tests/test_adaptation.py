"""On-line adaptation of Φ̂ (Corollary 2.5): stability kept, conditions kept, learning helps."""

import numpy as np
import pytest

import sim

THETA0 = np.array([0.0332, 0.0125, 1.0529])
THETA_D = np.array([0.1044, 1.1156, 0.6828])
X0_ARM = np.concatenate([THETA0, np.zeros(3)])
ARM_GAINS = dict(position_gain=1.0, feedforward_gain=0.3, feedback_gain=20.0, velocity_gain=4.0)
NOMINAL, PERTURBED = sim.ArmParams.nominal(), sim.ArmParams.perturbed()


def _perturbed_inertia(q):
    return sim.arm_inertia(q, PERTURBED)


@pytest.fixture(scope="module")
def arm_domain():
    return np.random.default_rng(0).uniform(-np.pi, np.pi, size=(100, 3))


def _adaptive_arm_run(domain, control_period):
    model = sim.AdaptivePhiHat(sim.ArmPhiHat(NOMINAL), learning_rate=0.2, A=_perturbed_inertia,
                               domain_states=domain)
    result = sim.simulate(sim.Arm(PERTURBED), sim.ArmSDS(model, THETA_D, **ARM_GAINS), X0_ARM,
                          20.0, control_period=control_period, stop=sim.ArmReached(THETA_D))
    return model, result


@pytest.mark.parametrize("control_period", [0.01, 0.05])
def test_sds_with_an_adapting_model_converges_and_keeps_the_conditions(arm_domain,
                                                                       control_period):
    model, result = _adaptive_arm_run(arm_domain, control_period)
    assert result.engine == "python"
    assert result.status == "reached", result.message
    history = model.history_
    assert len(history["K"]) > 50
    # Â really changed in time (the perturbed arm's heavier upper arm: M22 doubles) ...
    assert max(history["K_norm"]) > 1.0
    # ... and the conditions of Corollary 2.5 held at every recorded instant: at the current
    # state (recorded by the model) ...
    assert min(history["AtAhat"]) > 0.0 and min(history["AhattAhat"]) > 0.0
    # ... and uniformly over the domain samples, checked independently of the projection.
    base = sim.ArmPhiHat(NOMINAL)
    for K in history["K"][:: max(1, len(history["K"]) // 25)] + [model.K_]:
        check = sim.check_sign_properness(_perturbed_inertia, lambda q, K=K: base.A_hat(q) + K,
                                          arm_domain)
        assert check.holds
        assert check.minimum["AtAhat"] >= model.floors_[0] * (1 - 1e-12)
        assert check.minimum["AhattAhat"] >= model.floors_[1] * (1 - 1e-12)


def test_adapting_model_reaches_faster_than_the_fixed_one(arm_domain):
    _, adaptive = _adaptive_arm_run(arm_domain, 0.01)
    fixed = sim.simulate(sim.Arm(PERTURBED), sim.ArmSDS(sim.ArmPhiHat(NOMINAL), THETA_D,
                                                        **ARM_GAINS),
                         X0_ARM, 20.0, control_period=0.01, stop=sim.ArmReached(THETA_D))
    assert fixed.status == "reached"
    # learning the heavier inertia shortens the approach (measured: ~3.5 s vs ~12 s)
    assert adaptive.t_final < 0.75 * fixed.t_final


BIO_START = np.array([0.1237, 0.8760])
BIO_TARGETS = [np.array([0.1287, 0.8688]), np.array([0.1737, 0.7978])]


def _phase_errors(model, make):
    c, errors = BIO_START, []
    for target in BIO_TARGETS:
        field = sim.LinearSpeedField(target, 0.3)
        result = sim.simulate("bioreactor", make(model, field), c, 50.0, control_period=0.5,
                              sensor="finite_difference", initial_control=[0.7688, 0.0004])
        assert result.status == "completed"
        c = result.state[-1]
        errors.append(100 * (c - target) / target)
    return np.abs(np.array(errors))


@pytest.mark.parametrize("make", [
    pytest.param(lambda m, f: sim.FeedForwardOnly(m, f), id="feedforward_only"),
    pytest.param(lambda m, f: sim.FirstOrderSDS(m, f, 1.0), id="first_order_sds"),
])
def test_learning_b_hat_removes_the_gamma_error(make):
    wrong = sim.BioreactorPhiHat(sim.BioreactorParams(gamma=1.1 * 0.48))
    true = sim.BioreactorPhiHat(sim.BioreactorParams())
    domain = np.column_stack([np.linspace(0.08, 0.25, 30), np.linspace(0.7, 0.92, 30)])
    adaptive = sim.AdaptivePhiHat(wrong, learning_rate=0.5, A=true.A_hat,
                                  domain_states=domain)
    errors = _phase_errors(adaptive, make)
    # Normalised LMS drives the residual u − Φ̂(c, ċ) at the operating point to zero, so the
    # feed-forward becomes exact at the set point: each phase ends within 0.1 %.
    assert np.all(errors < 0.1), errors
    assert min(adaptive.history_["AtAhat"]) > 0


def test_without_domain_states_only_b_hat_adapts():
    wrong = sim.BioreactorPhiHat(sim.BioreactorParams(gamma=1.1 * 0.48))
    adaptive = sim.AdaptivePhiHat(wrong, learning_rate=0.5)
    _phase_errors(adaptive, lambda m, f: sim.FeedForwardOnly(m, f))
    np.testing.assert_array_equal(adaptive.K_, 0.0)
    assert np.any(adaptive.W_ != 0)
    adaptive.reset()
    assert not adaptive.history_["q"] and np.all(adaptive.W_ == 0)


def test_not_sign_proper_base_is_refused(arm_domain):
    class Flipped:
        """Â = −M: sign-properness fails everywhere."""

        state_dim = control_dim = 3

        def A_hat(self, q):
            return -sim.arm_inertia(q, NOMINAL)

        def b_hat(self, q):
            return np.zeros(3)

        def __call__(self, q, qdot):
            return self.A_hat(q) @ qdot

    with pytest.raises(ValueError, match="sign-proper"):
        sim.AdaptivePhiHat(Flipped(), A=_perturbed_inertia, domain_states=arm_domain)
