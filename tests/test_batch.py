"""Batches over parameter grids: same results as one-by-one runs, in order."""

import numpy as np
import pytest

import sim

THETA0 = np.array([0.0332, 0.0125, 1.0529])
THETA_D = np.array([0.1044, 1.1156, 0.6828])
X0_ARM = np.concatenate([THETA0, np.zeros(3)])


def _tasks():
    phi = sim.ArmPhiHat(sim.ArmParams.nominal())
    tasks = []
    for cell in sim.parameter_grid(feedback_gain=[5.0, 20.0], control_period=[0.01, 0.05],
                                   arm=["nominal", "perturbed"]):
        controller = sim.ArmSDS(phi, THETA_D, position_gain=1.0, feedforward_gain=0.3,
                                feedback_gain=cell["feedback_gain"], velocity_gain=4.0)
        tasks.append(dict(plant=sim.Arm(getattr(sim.ArmParams, cell["arm"])()),
                          controller=controller, initial_state=X0_ARM, duration=5.0,
                          control_period=cell["control_period"], record_every=10))
    return tasks


def test_parameter_grid_is_the_ordered_product():
    grid = sim.parameter_grid(a=[1, 2], b=["x", "y", "z"])
    assert grid == [{"a": a, "b": b} for a in (1, 2) for b in ("x", "y", "z")]
    with pytest.raises(TypeError, match="a"):
        sim.parameter_grid(a=3)


@pytest.mark.parametrize("n_jobs, backend", [(1, "threads"), (2, "threads"), (2, "processes")])
def test_batch_equals_one_by_one_runs_in_order(n_jobs, backend):
    tasks = _tasks()
    results = sim.run_batch(tasks, n_jobs=n_jobs, progress=False, backend=backend)
    assert len(results) == len(tasks)
    for task, result in zip(tasks, results, strict=True):
        alone = sim.simulate(**task)
        assert result.status == alone.status and result.n_steps == alone.n_steps
        np.testing.assert_array_equal(result.state, alone.state)
        np.testing.assert_array_equal(result.control, alone.control)


def test_tasks_may_share_one_controller():
    # Each task gets its own copy: a shared Python-engine controller (integrator state in
    # Python) must not mix the runs of concurrent threads.
    class Slow(sim.ArmSDS):  # a subclass runs in the Python engine
        pass

    shared = Slow(sim.ArmPhiHat(sim.ArmParams.nominal()), THETA_D, position_gain=1.0,
                  feedforward_gain=0.3, feedback_gain=20.0, velocity_gain=4.0)
    tasks = [dict(plant="arm", controller=shared, initial_state=X0_ARM, duration=1.0,
                  control_period=T) for T in (0.01, 0.02, 0.05, 0.1)]
    results = sim.run_batch(tasks, n_jobs=2, progress=False)
    for task, result in zip(tasks, results, strict=True):
        np.testing.assert_array_equal(result.state, sim.simulate(**task).state)


@pytest.mark.parametrize("tasks, kwargs, error, match", [
    ([1], {}, TypeError, r"tasks\[0\]"),
    ([{"plant": "arm"}], {}, ValueError, r"tasks\[0\] lacks"),
    ([], {"n_jobs": 0}, ValueError, "n_jobs"),
    ([], {"backend": "gpu"}, ValueError, "backend"),
], ids=["not-a-dict", "missing-keys", "n_jobs", "backend"])
def test_bad_batches(tasks, kwargs, error, match):
    with pytest.raises(error, match=match):
        sim.run_batch(tasks, progress=False, **kwargs)
