"""Controllers: one-tick oracles, registry, saturation, and the closed-loop claims they serve."""

import numpy as np
import pytest
from scipy.optimize import fsolve

import sim

THETA0 = np.array([0.0332, 0.0125, 1.0529])
THETA_D = np.array([0.1044, 1.1156, 0.6828])
X0_ARM = np.concatenate([THETA0, np.zeros(3)])
# Gains that make SDS reach θd on the consistent arm at both control periods (the paper's
# λf = Λ = 0.3, λp = 8 were tuned on its printed model): a slow position field, a stiff
# acceleration field, strong dynamic feedback.
ARM_GAINS = dict(position_gain=1.0, feedforward_gain=0.3, feedback_gain=20.0, velocity_gain=4.0)
GAMMA_HAT = 1.1 * 0.48


def _bio_phi(gamma=0.48):
    return sim.BioreactorPhiHat(sim.BioreactorParams(gamma=gamma))


def _arm_phi():
    return sim.ArmPhiHat(sim.ArmParams.nominal())


# ---------------------------------------------------------------------------------------
# one control tick against formulas written with Â and b̂ (a different path from Φ̂.__call__)


def _one_tick_cases():
    rng = np.random.default_rng(0)
    c = np.array([0.13, 0.86]) + 0.01 * rng.standard_normal(2)
    cdot = 1e-3 * rng.standard_normal(2)
    w0_bio = 0.1 * rng.standard_normal(2)
    target_c = np.array([0.1287, 0.8688])
    x_arm = np.concatenate([THETA0 + 0.1 * rng.standard_normal(3), rng.standard_normal(3)])
    thetaddot = rng.standard_normal(3)
    w0_arm = 10 * rng.standard_normal(3)
    T = 0.05
    bio = _bio_phi(GAMMA_HAT)
    arm = _arm_phi()
    v_c = 0.3 * (target_c - c)
    A_c, b_c = bio.A_hat(c), bio.b_hat(c)
    th, thd = x_arm[:3], x_arm[3:]
    M, G = arm.A_hat(th), arm.b_hat(th)
    a_sds = 4.0 * (1.0 * (THETA_D - th) - thd)
    a_ct = 8.0 * (THETA_D - th) - 1.0 * thd
    field_c = sim.LinearSpeedField(target_c, 0.3)

    def ff_custom(q, v):
        return 2.0 * v + 0.5

    return [
        pytest.param(
            sim.FirstOrderSDS(bio, field_c, 2.0, initial_integrator=w0_bio), "bioreactor",
            c, cdot, T, A_c @ v_c + b_c + w0_bio, w0_bio + 2.0 * T * A_c @ (v_c - cdot),
            id="first_order_sds"),
        pytest.param(
            sim.AnyOrderSDS(bio, field_c, 2.0, initial_integrator=w0_bio), "bioreactor",
            c, cdot, T, A_c @ (v_c - cdot) + w0_bio, w0_bio + 2.0 * T * A_c @ (v_c - cdot),
            id="any_order_sds"),
        pytest.param(
            sim.GenericSDS(bio, field_c, ff_custom, 2.0, initial_integrator=w0_bio),
            "bioreactor", c, cdot, T, 2.0 * v_c + 0.5 + w0_bio,
            w0_bio + 2.0 * T * A_c @ (v_c - cdot), id="generic_sds"),
        pytest.param(
            sim.FeedForwardOnly(bio, field_c), "bioreactor", c, cdot, T, A_c @ v_c + b_c,
            np.zeros(2), id="feedforward_only"),
        pytest.param(
            sim.ArmSDS(arm, THETA_D, **ARM_GAINS, initial_integrator=w0_arm), "arm", x_arm,
            thetaddot, T, 0.3 * M @ (a_sds - thetaddot) + w0_arm,
            w0_arm + 20.0 * T * M @ (a_sds - thetaddot), id="arm_sds"),
        pytest.param(
            sim.ComputedTorque(arm, THETA_D, position_gain=8.0, velocity_gain=1.0,
                               feedforward_gain=0.9), "arm", x_arm, thetaddot, T,
            0.9 * (M @ a_ct + G), np.zeros(3), id="computed_torque"),
        pytest.param(
            sim.ConstantControl([1.0, 2.0, 3.0]), "arm", x_arm, thetaddot, T,
            np.array([1.0, 2.0, 3.0]), np.zeros(3), id="constant"),
    ]


@pytest.mark.parametrize(
    "controller, plant, x, qdot, T, expected_u, expected_w", _one_tick_cases())
def test_one_tick_matches_the_equations(controller, plant, x, qdot, T, expected_u, expected_w):
    controller.reset(sim.make_plant(plant), T)
    w_before = controller.w.copy()
    u, error = controller.step(x, qdot)
    # Â v + b̂ and Φ̂(q, v) are the same number computed two ways: round-off only.
    np.testing.assert_allclose(u, expected_u, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(controller.w, expected_w, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(controller.last_integrator, w_before)
    assert error.shape == (controller.error_dim,)


def test_tracking_error_is_desired_minus_measured():
    field = sim.LinearSpeedField([0.13, 0.87], 0.3)
    controller = sim.FirstOrderSDS(_bio_phi(), field)
    controller.reset(sim.Bioreactor(), 0.5)
    c, cdot = np.array([0.12, 0.88]), np.array([1e-3, -2e-3])
    _, error = controller.step(c, cdot)
    np.testing.assert_allclose(error, field(c) - cdot, rtol=0, atol=1e-15)


def test_saturation_clips_each_component():
    controller = sim.ConstantControl([5.0, -5.0, 0.5], control_bounds=([-1, -1, -1], [1, 1, 1]))
    controller.reset(sim.Arm(), 0.01)
    u, _ = controller.step(X0_ARM, np.zeros(3))
    np.testing.assert_array_equal(u, [1.0, -1.0, 0.5])


def test_registry_and_front_door():
    assert set(sim.CONTROLLERS) >= {"first_order_sds", "any_order_sds", "arm_sds",
                                    "computed_torque", "feedforward_only", "constant",
                                    "generic_sds"}
    ctrl = sim.make_controller("arm_sds", _arm_phi(), THETA_D, **ARM_GAINS)
    assert isinstance(ctrl, sim.ArmSDS) and ctrl.feedback_gain == 20.0
    assert sim.make_controller(ctrl) is ctrl

    class Zero(sim.ConstantControl):
        pass

    assert isinstance(sim.make_controller(Zero, [0.0, 0.0]), Zero)


# ---------------------------------------------------------------------------------------
# behaviour in the loop


BIO_START = np.array([0.1237, 0.8760])
BIO_TARGETS = [np.array([0.1287, 0.8688]), np.array([0.1737, 0.7978])]


def _bioreactor_phases(make_controller):
    """Final error percent of each 50 s phase (paper protocol; finite-difference ċ)."""
    c, errors = BIO_START, []
    for target in BIO_TARGETS:
        result = sim.simulate("bioreactor", make_controller(sim.LinearSpeedField(target, 0.3)),
                              c, 50.0, step=0.01, control_period=0.5,
                              sensor="finite_difference", record_every=500)
        assert result.status == "completed"
        c = result.state[-1]
        errors.append(100 * (c - target) / target)
    return np.array(errors)


@pytest.mark.parametrize("gamma_hat", [0.48, GAMMA_HAT], ids=["ideal", "gamma_hat_1.1"])
def test_first_order_sds_bioreactor_reaches_each_set_point(gamma_hat):
    phi = _bio_phi(gamma_hat)
    errors = _bioreactor_phases(lambda field: sim.FirstOrderSDS(phi, field, 1.0))
    # 50 s is 15 time constants of λ = 0.3 1/s, so a converging loop is far inside 0.1 %.
    assert np.all(np.abs(errors) < 0.1), errors


def test_feedforward_only_keeps_the_model_error():
    phi = _bio_phi(GAMMA_HAT)
    errors = _bioreactor_phases(lambda field: sim.FeedForwardOnly(phi, field))
    # Without the integrator nothing removes the additive model error: several percent.
    assert np.max(np.abs(errors[:, 0])) > 1.0, errors


@pytest.mark.parametrize("control_period", [0.01, 0.05])
@pytest.mark.parametrize("arm", ["nominal", "perturbed"])
def test_arm_sds_reaches_target(arm, control_period):
    plant = sim.Arm(getattr(sim.ArmParams, arm)())
    ctrl = sim.ArmSDS(_arm_phi(), THETA_D, **ARM_GAINS)
    result = sim.simulate(plant, ctrl, X0_ARM, 20.0, control_period=control_period,
                          stop=sim.ArmReached(THETA_D))
    assert result.status == "reached", result.message
    final = result.state[-1]
    assert np.sum(np.abs(final[:3] - THETA_D)) + np.sum(np.abs(final[3:])) < 0.05


def test_computed_torque_settles_at_its_static_equilibrium():
    """λf < 1 with a perfect model: the arm stops where λf Ψ0(θ, kp(θd − θ)) = G(θ)."""
    params = sim.ArmParams.nominal()
    lam_f, kp = 0.9, 8.0
    ctrl = sim.ComputedTorque(sim.ArmPhiHat(params), THETA_D, position_gain=kp,
                              feedforward_gain=lam_f)
    result = sim.simulate(sim.Arm(params), ctrl, X0_ARM, 40.0, record_every=4000)

    def residual(theta):
        return lam_f * sim.arm_simplified_inverse_dynamics(
            theta, kp * (THETA_D - theta), params) - sim.arm_gravity(theta, params)

    theta_eq = fsolve(residual, THETA_D, xtol=1e-13)
    final = result.state[-1]
    # At rest (θ̇ ~ 1e-9) the remaining distance to the equilibrium is of the order of the
    # residual velocity over the slowest decay rate (~0.1 1/s): far below 1e-6 rad.
    assert np.max(np.abs(final[3:])) < 1e-7
    np.testing.assert_allclose(final[:3], theta_eq, atol=1e-6)
    # ... and that equilibrium is a steady-state error well above 1e-2 rad.
    assert np.max(np.abs(theta_eq - THETA_D)) > 1e-2


def test_tracking_error_shrinks_like_one_over_lambda():
    """Theorem 2.2/2.3: the eventual bound of ‖v(q) − q̇‖ is O(1/Λ).

    A persistent task: a limit-cycle speed field around (0.1287, 0.8688) tracked with the
    γ̂ = 1.1γ model. The model error δ(c) is additive (γ enters only f), so the integrator
    obeys ẇ ≈ −Λ(δ(c(t)) + w) and lags the moving δ by ~1/Λ: e ≈ −A⁻¹ δ̇ / Λ + O(1/Λ²).
    """
    center, scale = np.array([0.1287, 0.8688]), np.array([0.01, 0.01])

    def limit_cycle(c):
        z = (np.asarray(c) - center) / scale
        return scale * (0.5 * np.array([-z[1], z[0]]) + 0.5 * (1.0 - z @ z) * z)

    phi = _bio_phi(GAMMA_HAT)
    gains = np.array([2.0, 4.0, 8.0, 16.0])
    rms = []
    for gain in gains:
        result = sim.simulate("bioreactor", sim.FirstOrderSDS(phi, limit_cycle, gain),
                              center + scale * np.array([1.0, 0.0]), 60.0, control_period=0.01)
        assert result.status == "completed"
        tail = result.tracking_error[result.t > 30.0]  # after >= 60 time constants 1/Λ
        rms.append(np.sqrt(np.mean(np.sum(tail**2, axis=1))))
    slope = np.polyfit(np.log(gains), np.log(rms), 1)[0]
    # Slope −1 up to the O(1/Λ²) term and the sampling correction O(ΛT) <= 0.16.
    assert -1.15 < slope < -0.85, (slope, rms)


def test_arm_sds_defaults_reach_the_target_nominal_and_perturbed():
    """The default gains are ones that work on the consistent arm (not the paper's, with
    which it falls): from the protocol's start both arms reach θd under the paper's stop
    criterion within the 20 s horizon."""
    theta_d = np.array([0.1044, 1.1156, 0.6828])
    x0 = np.array([0.0332, 0.0125, 1.0529, 0.0, 0.0, 0.0])
    model = sim.ArmPhiHat(sim.ArmParams.nominal())
    for params in (sim.ArmParams.nominal(), sim.ArmParams.perturbed()):
        result = sim.simulate(sim.Arm(params), sim.ArmSDS(model, theta_d), x0, 20.0,
                              sensor="finite_difference", stop=sim.ArmReached(theta_d))
        assert result.status == "reached"
