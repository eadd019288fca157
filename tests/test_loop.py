"""The sampled closed loop: engines agree, zero-order hold, integrators, sensors, events."""

import numpy as np
import pytest

import sim

THETA0 = np.array([0.0332, 0.0125, 1.0529])
THETA_D = np.array([0.1044, 1.1156, 0.6828])
X0_ARM = np.concatenate([THETA0, np.zeros(3)])
ARM_GAINS = dict(position_gain=1.0, feedforward_gain=0.3, feedback_gain=20.0, velocity_gain=4.0)
C0 = np.array([0.1237, 0.8760])
C_TARGET = np.array([0.1737, 0.7978])  # the unstable set point of phase 2


def _bio_phi(gamma=0.48):
    return sim.BioreactorPhiHat(sim.BioreactorParams(gamma=gamma))


ARM_PHI = sim.ArmPhiHat(sim.ArmParams.nominal())
BIO_FIELD = sim.LinearSpeedField(C_TARGET, 0.3)
ARM_ACCEL = sim.ArmAccelerationField(sim.LinearSpeedField(THETA_D, 1.0), 4.0)


def _controllers():
    bio = _bio_phi(1.1 * 0.48)
    return [
        pytest.param("bioreactor", lambda: sim.FirstOrderSDS(bio, BIO_FIELD, 1.0), id="bio-first"),
        pytest.param("bioreactor", lambda: sim.AnyOrderSDS(bio, BIO_FIELD, 1.0,
                                                           initial_integrator=[0.77, 0.0]),
                     id="bio-any"),
        pytest.param("bioreactor", lambda: sim.GenericSDS(bio, BIO_FIELD, bio, 1.0),
                     id="bio-generic"),
        pytest.param("bioreactor", lambda: sim.FeedForwardOnly(bio, BIO_FIELD), id="bio-ff"),
        pytest.param("bioreactor", lambda: sim.ConstantControl([1.0652, 0.0004]),
                     id="bio-constant"),
        pytest.param("arm", lambda: sim.ArmSDS(ARM_PHI, THETA_D, **ARM_GAINS), id="arm-sds"),
        pytest.param("arm", lambda: sim.ArmSDS(ARM_PHI, THETA_D, **ARM_GAINS,
                                               control_bounds=([-60] * 3, [60] * 3)),
                     id="arm-sds-saturated"),
        pytest.param("arm", lambda: sim.ComputedTorque(ARM_PHI, THETA_D, feedforward_gain=0.9),
                     id="arm-ct"),
        pytest.param("arm", lambda: sim.FeedForwardOnly(ARM_PHI, ARM_ACCEL), id="arm-ff"),
        pytest.param("arm", lambda: sim.AnyOrderSDS(ARM_PHI, ARM_ACCEL, 20.0), id="arm-any"),
        pytest.param("arm", lambda: sim.FirstOrderSDS(ARM_PHI, ARM_ACCEL, 20.0),
                     id="arm-first"),
        pytest.param("arm", lambda: sim.ConstantControl(ARM_PHI.b_hat(THETA0)),
                     id="arm-constant"),
    ]


def _run_kwargs(plant, sensor, integrator):
    if plant == "bioreactor":
        return dict(initial_state=C0, duration=20.0, control_period=0.5, sensor=sensor,
                    integrator=integrator, initial_control=[0.7688, 0.0004],
                    parameter_changes=[(10.0, sim.BioreactorParams(S=1.05))])
    return dict(initial_state=X0_ARM, duration=8.0, control_period=0.05, sensor=sensor,
                integrator=integrator, stop=sim.ArmReached(THETA_D),
                parameter_changes=[(2.0, sim.ArmParams.perturbed())])


@pytest.mark.parametrize("sensor, integrator", [("exact", "euler"),
                                                ("finite_difference", "rk4")])
@pytest.mark.parametrize("plant, make", _controllers())
def test_compiled_and_python_engines_agree(plant, make, sensor, integrator):
    kwargs = _run_kwargs(plant, sensor, integrator)
    compiled_controller, python_controller = make(), make()
    compiled = sim.simulate(plant, compiled_controller, engine="compiled", **kwargs)
    python = sim.simulate(plant, python_controller, engine="python", **kwargs)
    # both engines leave the integrator in the controller where the run ended, so a
    # second phase can continue from it
    np.testing.assert_allclose(compiled_controller.w, python_controller.w, rtol=0,
                               atol=1e-9 * max(1.0, float(np.max(np.abs(python_controller.w)))))
    assert compiled.engine == "compiled" and python.engine == "python"
    assert (compiled.status, compiled.n_steps, compiled.t_final) == (
        python.status, python.n_steps, python.t_final)
    # The kernels and the NumPy functions evaluate the same formulas in a different order
    # (~1e-16 relative per evaluation); these loops contract, so over the run the difference
    # stays near 1e-12 of the signal scale. 1e-9 is round-off with margin, not a tuning.
    for name in ("t", "state", "control", "integrator", "tracking_error"):
        a, b = getattr(compiled, name), getattr(python, name)
        assert a.shape == b.shape, name
        scale = max(1.0, float(np.max(np.abs(b)))) if b.size else 1.0
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * scale, err_msg=name)


@pytest.mark.parametrize("sensor", ["exact", "finite_difference"])
def test_engines_agree_with_control_every_step(sensor):
    # Control period = step: every step the compiled loop evaluates the arm's M and h once and
    # solves them for two torques (the exact sensor's held control, the Euler step's new one).
    # Tolerance as in test_compiled_and_python_engines_agree: round-off in a contracting loop.
    def run(engine):
        controller = sim.ArmSDS(ARM_PHI, THETA_D, **ARM_GAINS)
        return sim.simulate("arm", controller, X0_ARM, 4.0, step=0.01, control_period=0.01,
                            sensor=sensor, engine=engine,
                            parameter_changes=[(2.0, sim.ArmParams.perturbed())])

    a, b = run("compiled"), run("python")
    assert a.engine == "compiled" and a.status == b.status == "completed"
    for name in ("state", "control", "integrator", "tracking_error"):
        ref = getattr(b, name)
        np.testing.assert_allclose(getattr(a, name), ref, rtol=0,
                                   atol=1e-9 * max(1.0, float(np.max(np.abs(ref)))),
                                   err_msg=name)


def test_engines_agree_with_sensor_noise():
    def run(engine):
        sensor = sim.Sensor("finite_difference", noise_std=0.05,
                            rng=np.random.default_rng(7))
        return sim.simulate("arm", sim.ArmSDS(ARM_PHI, THETA_D, **ARM_GAINS), X0_ARM, 3.0,
                            sensor=sensor, engine=engine)

    a, b = run("compiled"), run("python")
    np.testing.assert_allclose(a.state, b.state, rtol=0, atol=1e-9)


def test_same_seed_same_run_other_seed_other_run():
    def run(seed):
        sensor = sim.Sensor("exact", noise_std=0.05, rng=np.random.default_rng(seed))
        return sim.simulate("arm", sim.ArmSDS(ARM_PHI, THETA_D, **ARM_GAINS), X0_ARM, 2.0,
                            sensor=sensor)

    np.testing.assert_array_equal(run(3).state, run(3).state)
    assert not np.array_equal(run(3).state, run(4).state)


class PythonPsi0:
    """A learned-style Ψ̂0: pure Python, Â q̇ + b̂ from its own arrays (no kernel)."""

    state_dim = 3
    control_dim = 3

    def __init__(self, params):
        self._exact = sim.ArmPhiHat(params)

    def A_hat(self, q):
        return self._exact.A_hat(q)

    def b_hat(self, q):
        return self._exact.b_hat(q)

    def __call__(self, q, qdot):
        return self.A_hat(q) @ np.asarray(qdot) + self.b_hat(q)


def test_a_pure_python_phi_hat_runs_in_the_python_engine():
    learned = PythonPsi0(sim.ArmParams.nominal())
    assert isinstance(learned, sim.PhiHat)
    kwargs = dict(control_period=0.01, stop=sim.ArmReached(THETA_D))
    result = sim.simulate("arm", sim.ArmSDS(learned, THETA_D, **ARM_GAINS), X0_ARM, 20.0,
                          **kwargs)
    assert result.engine == "python" and result.status == "reached"
    reference = sim.simulate("arm", sim.ArmSDS(ARM_PHI, THETA_D, **ARM_GAINS), X0_ARM, 20.0,
                             **kwargs)
    assert reference.engine == "compiled"
    assert result.n_steps == reference.n_steps
    np.testing.assert_allclose(result.state, reference.state, rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="phi_hat"):
        sim.simulate("arm", sim.ArmSDS(learned, THETA_D), X0_ARM, 1.0, engine="compiled")


def test_zero_order_hold_changes_the_control_only_at_ticks():
    result = sim.simulate("arm", sim.ArmSDS(ARM_PHI, THETA_D, **ARM_GAINS), X0_ARM, 2.0,
                          control_period=0.05)
    steps = np.rint(result.t[:-1] / 0.01).astype(int)
    changed = np.flatnonzero(np.any(np.diff(result.control[:-1], axis=0) != 0, axis=1)) + 1
    assert changed.size > 10
    assert np.all(steps[changed] % 5 == 0)


def test_euler_open_loop_equals_hand_rolled_euler():
    control = np.array([0.9, 0.0004])
    result = sim.simulate("bioreactor", sim.ConstantControl(control), C0, 5.0, step=0.01,
                          engine="python")
    x = C0.copy()
    for _ in range(500):
        x = x + 0.01 * sim.bioreactor_rhs(x, control)
    np.testing.assert_allclose(result.state[-1], x, rtol=0, atol=1e-15)


@pytest.mark.parametrize("integrator, order", [("euler", 1), ("rk4", 4)])
def test_integrator_convergence_order(integrator, order):
    torque = ARM_PHI.b_hat(THETA0) + np.array([1.0, 5.0, -3.0])

    def final(step):
        return sim.simulate("arm", sim.ConstantControl(torque), X0_ARM, 1.0, step=step,
                            integrator=integrator).state[-1]

    reference = sim.simulate("arm", sim.ConstantControl(torque), X0_ARM, 1.0, step=1e-4,
                             integrator="rk4").state[-1]
    e1 = np.max(np.abs(final(0.02) - reference))
    e2 = np.max(np.abs(final(0.01) - reference))
    # Halving h divides the global error by 2^order; ±30 % covers the next-order term.
    assert 0.7 * 2**order < e1 / e2 < 1.3 * 2**order


def test_parameter_change_equals_a_restart_with_the_new_parameters():
    torque = ARM_PHI.b_hat(THETA0)
    both = sim.simulate("arm", sim.ConstantControl(torque), X0_ARM, 2.0,
                        parameter_changes=[(1.0, sim.ArmParams.perturbed())], engine="python")
    first = sim.simulate(sim.Arm(sim.ArmParams.nominal()), sim.ConstantControl(torque),
                         X0_ARM, 1.0, engine="python")
    second = sim.simulate(sim.Arm(sim.ArmParams.perturbed()), sim.ConstantControl(torque),
                          first.state[-1], 1.0, engine="python")
    np.testing.assert_array_equal(both.state[-1], second.state[-1])
    # and the change matters: the heavier arm sags
    stay = sim.simulate("arm", sim.ConstantControl(torque), X0_ARM, 2.0)
    assert np.max(np.abs(stay.state[-1] - both.state[-1])) > 0.1


@pytest.mark.parametrize("engine", ["compiled", "python"])
def test_stop_condition_ends_at_the_first_state_that_meets_it(engine):
    stop = sim.ArmReached(THETA_D)
    result = sim.simulate("arm", sim.ArmSDS(ARM_PHI, THETA_D, **ARM_GAINS), X0_ARM, 20.0,
                          stop=stop, engine=engine)
    assert result.status == "reached"
    assert result.t_final == pytest.approx(result.t[-1])
    assert stop(result.t[-1], result.state[-1])
    assert not any(stop(t, x) for t, x in zip(result.t[1:-1], result.state[1:-1], strict=True))


@pytest.mark.parametrize("engine", ["compiled", "python"])
def test_divergence_stops_with_status_time_and_finite_arrays(engine):
    # a huge feedback gain at the slow control period: Λ T = 50, far outside stability
    ctrl = sim.ArmSDS(ARM_PHI, THETA_D, position_gain=8, feedforward_gain=1.0,
                      feedback_gain=1000.0)
    result = sim.simulate("arm", ctrl, X0_ARM, 20.0, control_period=0.05, engine=engine)
    assert result.status == "diverged"
    assert 0.0 < result.t_final < 20.0
    assert f"{result.t_final:.6g}" in result.message
    for name in ("t", "state", "control", "integrator", "tracking_error"):
        assert np.all(np.isfinite(getattr(result, name))), name
    assert result.t[-1] < result.t_final


@pytest.mark.parametrize("target, crossed", [((0.1, 1.5), "pole c2 = 1 + beta = 1.02"),
                                             ((-0.1, 0.5), "line c1 = 0")])
def test_a_step_across_an_invariant_set_of_the_bioreactor_stops_the_run(target, crossed):
    # SDS chasing a set point beyond the pole c2 = 1 + beta (or with c1 < 0) pushes the
    # state against a set that no solution of Eq. 9 crosses: the step that jumps it is the
    # integrator's artefact, and the run ends there, the same in both engines
    # (λ = 1: at 0.3 the state creeps up to the pole, c2 = 1.0102 after 20 s, and stays)
    field = sim.LinearSpeedField(np.array(target), 1.0)
    runs = [sim.simulate("bioreactor", sim.FirstOrderSDS(_bio_phi(), field, 1.0), C0, 20.0,
                         control_period=0.5, initial_control=[0.7688, 0.0004], engine=engine)
            for engine in ("compiled", "python")]
    for result in runs:
        assert result.status == "diverged" and crossed in result.message, result.message
        assert f"{result.t_final:.6g}" in result.message
        # every recorded state is on the start's side of both sets
        assert np.all(result.state[:, 0] > 0.0) and np.all(result.state[:, 1] < 1.02)
    compiled, python = runs
    assert compiled.message == python.message and compiled.n_steps == python.n_steps
    np.testing.assert_allclose(compiled.state, python.state, rtol=1e-9, atol=1e-12)


def test_record_every_keeps_the_last_state():
    result = sim.simulate("arm", sim.ArmSDS(ARM_PHI, THETA_D, **ARM_GAINS), X0_ARM, 1.005,
                          record_every=10)
    np.testing.assert_allclose(np.diff(result.t[:-1]), 0.1, atol=1e-12)
    assert result.t[-1] == pytest.approx(1.01) and result.n_steps == 101
    full = sim.simulate("arm", sim.ArmSDS(ARM_PHI, THETA_D, **ARM_GAINS), X0_ARM, 1.005)
    np.testing.assert_array_equal(result.state[-1], full.state[-1])


class RecordingSDS(sim.ArmSDS):
    """A user's subclass: records what the loop hands it (runs in the Python engine)."""

    def reset(self, plant, control_period):
        super().reset(plant, control_period)
        self.seen = []

    def _step_impl(self, x, q, qdot_measured):
        self.seen.append((x.copy(), np.array(qdot_measured)))
        return super()._step_impl(x, q, qdot_measured)


@pytest.mark.parametrize("kind", ["exact", "finite_difference"])
def test_sensor_measures_what_its_docstring_says(kind):
    ctrl = RecordingSDS(ARM_PHI, THETA_D, **ARM_GAINS)
    result = sim.simulate("arm", ctrl, X0_ARM, 0.5, control_period=0.05, sensor=kind)
    assert result.engine == "python"
    T, plant = 0.05, sim.Arm()
    np.testing.assert_array_equal(ctrl.seen[0][1], np.zeros(3))  # at rest before t = 0
    ticks = np.flatnonzero(np.isclose(result.t / T, np.rint(result.t / T)))
    for k in range(1, len(ctrl.seen)):
        x, measured = ctrl.seen[k]
        if kind == "exact":
            held = result.control[ticks[k - 1]]
            expected = plant.rhs(x, held)[3:]
        else:
            expected = (x[3:] - ctrl.seen[k - 1][0][3:]) / T
        np.testing.assert_allclose(measured, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("suffix", [".npz", ".json"])
def test_save_and_load_round_trip(tmp_path, suffix):
    result = sim.simulate("bioreactor", sim.FirstOrderSDS(_bio_phi(), BIO_FIELD), C0, 2.0)
    path = result.save(tmp_path / f"run{suffix}")
    loaded = sim.SimulationResult.load(path)
    for name in ("t", "state", "control", "integrator", "tracking_error"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(result, name))
    assert (loaded.status, loaded.n_steps, loaded.t_final) == (
        result.status, result.n_steps, result.t_final)
    with pytest.raises(ValueError, match="path"):
        result.save(tmp_path / "run.csv")


def test_plot_draws_state_control_and_error():
    import matplotlib

    matplotlib.use("Agg")
    result = sim.simulate("arm", sim.ArmSDS(ARM_PHI, THETA_D, **ARM_GAINS), X0_ARM, 0.5)
    fig = result.plot()
    assert [len(ax.lines) for ax in fig.axes] == [6, 3, 3]
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_plants_registry_and_user_subclass():
    assert sim.PLANTS == {"bioreactor": sim.Bioreactor, "arm": sim.Arm}
    heavy = sim.make_plant("arm", M2=20.0)
    assert heavy.params.M2 == 20.0 and heavy.state_dim == 6 and heavy.control_dim == 3

    class FrictionlessArm(sim.Arm):
        def __init__(self, params=None):
            super().__init__((params or sim.ArmParams.nominal()).replace(k=0.0))

    plant = sim.make_plant(FrictionlessArm)
    assert plant.params.k == 0.0
    result = sim.simulate(plant, sim.ConstantControl(np.zeros(3)), X0_ARM, 0.1)
    assert result.engine == "python" and result.status == "completed"
