"""Bad input to the sim front doors: the exception type and a message naming the argument."""

import numpy as np
import pytest

import sim

THETA0 = np.array([0.0332, 0.0125, 1.0529])
THETA_D = np.array([0.1044, 1.1156, 0.6828])
X0_ARM = np.concatenate([THETA0, np.zeros(3)])
ARM_PHI = sim.ArmPhiHat(sim.ArmParams.nominal())
BIO_PHI = sim.BioreactorPhiHat(sim.BioreactorParams())
BIO_FIELD = sim.LinearSpeedField([0.1287, 0.8688], 0.3)


def _sds():
    return sim.ArmSDS(ARM_PHI, THETA_D)


def _simulate(**overrides):
    kwargs = dict(plant="arm", controller=_sds(), initial_state=X0_ARM, duration=1.0)
    kwargs.update(overrides)
    return lambda: sim.simulate(**kwargs)


SIMULATE_CASES = [
    ("state-shape", _simulate(initial_state=np.zeros(5)), ValueError, "initial_state"),
    ("state-2d", _simulate(initial_state=np.zeros((2, 3))), ValueError, "initial_state"),
    ("state-nan", _simulate(initial_state=[np.nan, 0, 0, 0, 0, 0]), ValueError,
     "initial_state"),
    ("state-inf", _simulate(initial_state=[np.inf, 0, 0, 0, 0, 0]), ValueError,
     "initial_state"),
    ("state-str", _simulate(initial_state="abc"), TypeError, "initial_state"),
    ("duration-zero", _simulate(duration=0.0), ValueError, "duration"),
    ("duration-nan", _simulate(duration=np.nan), ValueError, "duration"),
    ("step-zero", _simulate(step=0.0), ValueError, "step"),
    ("step-negative", _simulate(step=-0.01), ValueError, "step"),
    ("step-inf", _simulate(step=np.inf), ValueError, "step"),
    ("step-too-many-records", _simulate(step=1e-12), ValueError, "more than this machine"),
    ("period-negative", _simulate(control_period=-0.05), ValueError, "control_period"),
    ("period-not-multiple", _simulate(control_period=0.015), ValueError,
     "whole multiple of step"),
    ("period-shorter-than-step", _simulate(control_period=0.005), ValueError,
     "whole multiple of step"),
    ("period-ratio-overflows", _simulate(control_period=1e10, step=1e-300), ValueError,
     "whole multiple of step"),
    ("integrator", _simulate(integrator="rk45"), ValueError, "integrator"),
    ("engine", _simulate(engine="gpu"), ValueError, "engine"),
    ("sensor", _simulate(sensor="magic"), ValueError, "sensor"),
    ("record_every", _simulate(record_every=0), ValueError, "record_every"),
    ("record_every-float", _simulate(record_every=1.5), TypeError, "record_every"),
    ("bound", _simulate(divergence_bound=-1.0), ValueError, "divergence_bound"),
    ("initial_control", _simulate(initial_control=[0.0, 0.0]), ValueError, "initial_control"),
    ("changes-params", _simulate(parameter_changes=[(0.5, sim.BioreactorParams())]),
     TypeError, "parameter_changes"),
    ("changes-time", _simulate(parameter_changes=[(-1.0, sim.ArmParams.perturbed())]),
     ValueError, "parameter_changes time"),
    ("changes-shape", _simulate(parameter_changes=[sim.ArmParams.perturbed()]), ValueError,
     "parameter_changes"),
    ("stop", _simulate(stop=3), TypeError, "stop"),
    ("plant-name", _simulate(plant="pendulum"), ValueError, "unknown plant name"),
    ("plant-type", _simulate(plant=3), TypeError, "plant"),
    ("controller", _simulate(controller="arm_sds"), TypeError, "controller"),
    ("phi-plant-mismatch", _simulate(controller=sim.FirstOrderSDS(BIO_PHI, BIO_FIELD)),
     ValueError, "phi_hat"),
    ("constant-dim", _simulate(controller=sim.ConstantControl([0.0, 0.0])), ValueError,
     "control_dim"),
    ("bounds-shape", _simulate(controller=sim.ArmSDS(ARM_PHI, THETA_D,
                                                     control_bounds=([0, 0], [1, 1]))),
     ValueError, "control_bounds"),
    ("compiled-impossible", _simulate(stop=lambda t, x: False, engine="compiled"), ValueError,
     "stop condition"),
    ("noise-without-rng", lambda: sim.Sensor("exact", noise_std=0.1), TypeError, "rng"),
    ("noise-negative", lambda: sim.Sensor("exact", noise_std=-0.1), ValueError, "noise_std"),
]


CONTROLLER_CASES = [
    ("feedback_gain-nan", lambda: sim.FirstOrderSDS(BIO_PHI, BIO_FIELD, np.nan), ValueError,
     "feedback_gain"),
    ("feedback_gain-inf", lambda: sim.AnyOrderSDS(BIO_PHI, BIO_FIELD, np.inf), ValueError,
     "feedback_gain"),
    ("feedback_gain-zero", lambda: sim.FirstOrderSDS(BIO_PHI, BIO_FIELD, 0.0), ValueError,
     "feedback_gain"),
    ("feedback_gain-str", lambda: sim.FirstOrderSDS(BIO_PHI, BIO_FIELD, "1"), TypeError,
     "feedback_gain"),
    ("position_gain", lambda: sim.ArmSDS(ARM_PHI, THETA_D, position_gain=-8.0), ValueError,
     "position_gain"),
    ("feedforward_gain", lambda: sim.ArmSDS(ARM_PHI, THETA_D, feedforward_gain=0.0),
     ValueError, "feedforward_gain"),
    ("velocity_gain", lambda: sim.ArmSDS(ARM_PHI, THETA_D, velocity_gain=np.nan), ValueError,
     "velocity_gain"),
    ("ct-feedforward_gain", lambda: sim.ComputedTorque(ARM_PHI, THETA_D,
                                                       feedforward_gain=-0.5),
     ValueError, "feedforward_gain"),
    ("target-nan", lambda: sim.ArmSDS(ARM_PHI, [np.nan, 0.0, 0.0]), ValueError, "target"),
    ("phi_hat", lambda: sim.FirstOrderSDS(object(), BIO_FIELD), TypeError, "phi_hat"),
    ("speed_field", lambda: sim.FirstOrderSDS(BIO_PHI, 3.0), TypeError, "speed_field"),
    ("feedforward", lambda: sim.GenericSDS(BIO_PHI, BIO_FIELD, None, 1.0), TypeError,
     "feedforward"),
    ("bounds-order", lambda: sim.ConstantControl([0.0, 0.0], control_bounds=([1, 1], [0, 0])),
     ValueError, "control_bounds"),
    ("constant-nan", lambda: sim.ConstantControl([np.nan, 0.0]), ValueError, "control"),
    ("initial_integrator", lambda: sim.FirstOrderSDS(BIO_PHI, BIO_FIELD,
                                                     initial_integrator=[np.inf, 0.0]),
     ValueError, "initial_integrator"),
    ("controller-name", lambda: sim.make_controller("pid"), ValueError,
     "unknown controller name"),
    ("controller-type", lambda: sim.make_controller(3.0), TypeError, "controller"),
    ("field-gain", lambda: sim.LinearSpeedField([0.1, 0.8], 0.0), ValueError, "gain"),
    ("field-target", lambda: sim.LinearSpeedField([[0.1, 0.8]], 0.3), ValueError, "target"),
    ("accel-field", lambda: sim.ArmAccelerationField(3.0), TypeError, "configuration_field"),
    ("stop-tolerance", lambda: sim.ArmReached(THETA_D, tolerance=0.0), ValueError,
     "tolerance"),
]


MODEL_CASES = [
    ("singular-A_hat", lambda: BIO_PHI.A_hat([0.0, 0.5]), ValueError, "c1 = 0"),
    ("singular-b_hat", lambda: BIO_PHI.b_hat([0.0, 0.5]), ValueError, "c1 = 0"),
    ("singular-inverse", lambda: BIO_PHI([0.0, 0.5], [0.0, 0.0]), ValueError, "c1 = 0"),
    ("phi-params", lambda: sim.BioreactorPhiHat(sim.ArmParams()), TypeError, "params"),
    ("arm-phi-params", lambda: sim.ArmPhiHat(sim.BioreactorParams()), TypeError, "params"),
    ("plant-params", lambda: sim.Arm(sim.BioreactorParams()), TypeError, "params"),
    ("plant-fields-and-params", lambda: sim.make_plant("arm", sim.ArmParams(), M2=3.0),
     ValueError, "plant"),
    ("plant-instance-and-params", lambda: sim.make_plant(sim.Arm(), M2=3.0), ValueError,
     "plant"),
    ("adaptive-base", lambda: sim.AdaptivePhiHat(object()), TypeError, "base"),
    ("adaptive-rate", lambda: sim.AdaptivePhiHat(BIO_PHI, learning_rate=2.5), ValueError,
     "learning_rate"),
    ("adaptive-domain", lambda: sim.AdaptivePhiHat(BIO_PHI, domain_states=np.zeros((3, 3))),
     ValueError, "domain_states"),
    ("stability-callables", lambda: sim.check_sign_properness(1.0, np.eye, np.zeros((1, 2))),
     TypeError, "callables"),
]


@pytest.mark.parametrize("call, error, match",
                         [pytest.param(*case[1:], id=case[0]) for case in
                          SIMULATE_CASES + CONTROLLER_CASES + MODEL_CASES])
def test_bad_input_raises_a_clear_error(call, error, match):
    with pytest.raises(error, match=match):
        call()


def test_a_start_on_the_singular_line_is_a_clear_error():
    ctrl = sim.FirstOrderSDS(BIO_PHI, BIO_FIELD)
    with pytest.raises(ValueError, match="initial_state.*c1 = 0"):
        sim.simulate("bioreactor", ctrl, [0.0, 0.5], 1.0)


def test_a_phi_hat_of_the_wrong_output_shape_is_a_clear_error():
    class WrongShape:
        state_dim, control_dim = 2, 2

        def A_hat(self, q):
            return np.eye(2)

        def b_hat(self, q):
            return np.zeros(2)

        def __call__(self, q, qdot):
            return np.zeros(3)

    with pytest.raises(ValueError, match="phi_hat returned shape"):
        sim.simulate("bioreactor", sim.FirstOrderSDS(WrongShape(), BIO_FIELD), [0.1, 0.8], 1.0)


@pytest.mark.parametrize("engine", ["compiled", "python"])
def test_reaching_the_singular_line_ends_the_run_as_diverged(engine):
    # washout: the field asks for ċ1 = −50 c1, which Euler at h = 0.01 halves every step, so
    # c1 drops below the singular threshold 1e-12 of B(c) after ~40 steps
    field = (sim.LinearSpeedField([0.0, 0.8], 50.0) if engine == "compiled"
             else (lambda c: 50.0 * (np.array([0.0, 0.8]) - c)))
    ctrl = sim.FeedForwardOnly(BIO_PHI, field)
    result = sim.simulate("bioreactor", ctrl, [0.1, 0.8], 2.0, engine=engine)
    assert result.engine == engine
    assert result.status == "diverged" and "c1 = 0" in result.message
    assert 0.3 < result.t_final < 0.5  # log2(0.1 / 1e-12) ≈ 37 halvings
    assert np.all(np.isfinite(result.state)) and result.state[-1, 0] < 1e-11


@pytest.mark.parametrize("engine", ["compiled", "python"])
def test_huge_gain_with_slow_sampling_diverges_with_its_time(engine):
    ctrl = sim.ArmSDS(ARM_PHI, THETA_D, position_gain=8.0, feedforward_gain=1.0,
                      feedback_gain=1e4)
    result = sim.simulate("arm", ctrl, X0_ARM, 20.0, control_period=0.1, engine=engine)
    assert result.status == "diverged"
    assert 0.0 < result.t_final < 20.0
    assert "diverged" in result.message and np.all(np.isfinite(result.state))
