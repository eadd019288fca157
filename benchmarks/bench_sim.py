"""Benchmark of the sim closed loop: compiled kernel vs a plain NumPy loop, and batch speed-up.

One table, measured in one run:

* the SDS-controlled arm (ArmSDS, exact and finite-difference sensors, control every step) in
  the compiled loop: steps per second on one core;
* the same dynamics and controller as a plain NumPy per-step loop (M(θ) and the bias forces
  as small arrays, ``np.linalg.solve``): steps per second, and the ratio; for context also
  the library's own Python engine, which calls the validating public functions every step;
* a batch sweep (gains × control period × perturbation) with ``run_batch`` on 1 and 2 workers:
  wall time and speed-up.

Targets (issue 2): >= 5 M steps/s per core, >= 300x the NumPy loop, >= 1.8x on 2 cores. The
machine may be shared: the load average is printed with the table.

Run: ``python benchmarks/bench_sim.py`` (``--quick`` for a short version).
"""

# %%
import argparse
import os
import time

import numpy as np

import sim

THETA0 = np.array([0.0332, 0.0125, 1.0529])
THETA_D = np.array([0.1044, 1.1156, 0.6828])
X0 = np.concatenate([THETA0, np.zeros(3)])
GAINS = dict(position_gain=1.0, feedforward_gain=0.3, feedback_gain=20.0, velocity_gain=4.0)
STEP = 0.01


# %% the plain NumPy loop
def numpy_inertia(theta, p):
    J, M1, M2, L1, L2 = p[:5]
    r1 = L1 * np.cos(theta[1])
    r2 = r1 + L2 * np.cos(theta[2])
    m23 = M2 * L1 * L2 * np.cos(theta[1] - theta[2])
    return np.array([[J + M1 * r1**2 + M2 * r2**2, 0.0, 0.0],
                     [0.0, (M1 + M2) * L1**2, m23],
                     [0.0, m23, M2 * L2**2]])


def numpy_gravity(theta, p):
    M1, M2, L1, L2, g = p[1], p[2], p[3], p[4], p[6]
    return np.array([0.0, (M1 + M2) * g * L1 * np.cos(theta[1]), M2 * g * L2 * np.cos(theta[2])])


def numpy_bias(theta, thetadot, p):
    M1, M2, L1, L2, k = p[1], p[2], p[3], p[4], p[5]
    s2, c2, s3, c3 = np.sin(theta[1]), np.cos(theta[1]), np.sin(theta[2]), np.cos(theta[2])
    r1 = L1 * c2
    r2 = r1 + L2 * c3
    b3 = M2 * L1 * L2 * np.sin(theta[2] - theta[1])
    q = L1 * s2 * (M1 * r1 + M2 * r2)
    s = M2 * L2 * s3 * r2
    w1, w2, w3 = thetadot
    coriolis = np.array([-2.0 * w1 * (q * w2 + s * w3), q * w1**2 - b3 * w3**2,
                         s * w1**2 + b3 * w2**2])
    return coriolis + numpy_gravity(theta, p) + k * thetadot


def numpy_sds_loop(n_steps, plant_params, model_params, gains, sensor="exact"):
    """ArmSDS, control every step, Euler: the obvious NumPy code."""
    lam_p, lam_f = gains["position_gain"], gains["feedforward_gain"]
    lam, kv = gains["feedback_gain"], gains["velocity_gain"]
    x = X0.copy()
    w = np.zeros(3)
    held = None
    states = np.empty((n_steps + 1, 6))
    states[0] = x
    for i in range(n_steps):
        theta, thetadot = x[:3], x[3:]
        M = numpy_inertia(theta, plant_params)
        h = numpy_bias(theta, thetadot, plant_params)
        if held is None:
            measured = np.zeros(3)
        elif sensor == "exact":
            measured = np.linalg.solve(M, held - h)
        else:
            measured = (thetadot - states[i - 1, 3:]) / STEP
        a = kv * (lam_p * (THETA_D - theta) - thetadot)
        M_hat = numpy_inertia(theta, model_params)
        G_hat = numpy_gravity(theta, model_params)
        d = (M_hat @ a + G_hat) - (M_hat @ measured + G_hat)
        u = lam_f * d + w
        w = w + lam * STEP * d
        held = u
        x = x + STEP * np.concatenate([thetadot, np.linalg.solve(M, u - h)])
        states[i + 1] = x
    return states


def _check_numpy_twin(p_nom):
    rng = np.random.default_rng(0)
    params = sim.ArmParams.nominal()
    for _ in range(20):
        theta, thetadot = rng.uniform(-3, 3, 3), rng.normal(size=3)
        np.testing.assert_allclose(numpy_inertia(theta, p_nom), sim.arm_inertia(theta, params),
                                   atol=1e-12)
        np.testing.assert_allclose(numpy_bias(theta, thetadot, p_nom),
                                   sim.arm_bias(theta, thetadot, params), atol=1e-10)


# %% the compiled loop
def _controller():
    return sim.ArmSDS(sim.ArmPhiHat(sim.ArmParams.nominal()), THETA_D, **GAINS)


def _timed(function, repeats=3):
    """Best (wall, CPU) seconds of ``function()`` over ``repeats`` calls.

    CPU time of the process is what "per core" means on a machine shared with other jobs:
    it does not count the time the scheduler gives to them.
    """
    wall, cpu = np.inf, np.inf
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        function()
        wall = min(wall, time.perf_counter() - w0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu


def compiled_rate(duration, sensor):
    """(steps per wall second, steps per CPU second) of the compiled ArmSDS loop."""
    n_steps = round(duration / STEP)
    wall, cpu = _timed(lambda: sim.simulate("arm", _controller(), X0, duration, step=STEP,
                                            sensor=sensor, record_every=10**9,
                                            engine="compiled"))
    return n_steps / wall, n_steps / cpu


# %% the batch sweep
def batch_tasks(duration):
    phi = sim.ArmPhiHat(sim.ArmParams.nominal())
    tasks = []
    # Λ = 40 with T = 0.05 diverges at once (ΛT > 1); a batch of one instant and 15 long
    # runs caps 2 workers at 15/8 = 1.88×, so every task here runs its full duration
    for cell in sim.parameter_grid(feedback_gain=[5.0, 10.0, 15.0, 20.0],
                                   control_period=[0.01, 0.05], arm=["nominal", "perturbed"]):
        gains = dict(GAINS, feedback_gain=cell["feedback_gain"])
        tasks.append(dict(plant=sim.Arm(getattr(sim.ArmParams, cell["arm"])()),
                          controller=sim.ArmSDS(phi, THETA_D, **gains), initial_state=X0,
                          duration=duration, control_period=cell["control_period"],
                          record_every=10**9))
    return tasks


def batch_time(tasks, n_jobs, backend):
    """(wall seconds, CPU seconds of this process) of one batch (processes: wall only)."""
    return _timed(lambda: sim.run_batch(tasks, n_jobs=n_jobs, progress=False,
                                        backend=backend), repeats=2)


def gil_check(duration):
    """Progress of a pure-Python loop while a compiled run works in another thread, relative
    to its progress alone: ~1 when the kernel releases the GIL and a core is free, ~0 if the
    kernel held the GIL (the loop could not run at all)."""
    import threading

    def count(seconds):
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            n += 1
        return n

    alone = count(0.3)
    worker = threading.Thread(target=lambda: sim.simulate(
        "arm", _controller(), X0, duration, step=STEP, record_every=10**9))
    worker.start()
    time.sleep(0.01)
    beside = count(0.3)
    worker.join()
    return beside / alone


# %%
def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short runs (a smoke test)")
    args = parser.parse_args(argv)
    compiled_duration = 2_000.0 if args.quick else 20_000.0  # 0.2 M / 2 M steps
    numpy_steps = 2_000 if args.quick else 20_000
    # per task: 60 k / 600 k steps, ~0.5 s for the batch on one core: long enough that the
    # pool's start-up does not decide the speed-up
    batch_duration = 600.0 if args.quick else 6_000.0

    load_before = os.getloadavg()[0]
    p_nom = sim.ArmParams.nominal().as_array()
    _check_numpy_twin(p_nom)
    # warm up (compile or load the cache) and check that both loops compute the same thing
    reference = sim.simulate("arm", _controller(), X0, 20.0, step=STEP, engine="compiled")
    twin = numpy_sds_loop(2000, p_nom, p_nom, GAINS)
    twin_diff = float(np.max(np.abs(twin[-1] - reference.state[-1])))

    wall_exact, rate_exact = compiled_rate(compiled_duration, "exact")
    wall_fd, rate_fd = compiled_rate(compiled_duration, "finite_difference")
    twin_fd = numpy_sds_loop(2000, p_nom, p_nom, GAINS, "finite_difference")
    reference_fd = sim.simulate("arm", _controller(), X0, 20.0, step=STEP,
                                sensor="finite_difference")
    twin_diff = max(twin_diff, float(np.max(np.abs(twin_fd[-1] - reference_fd.state[-1]))))
    rate_numpy = {}
    for sensor in ("exact", "finite_difference"):
        _, cpu = _timed(lambda s=sensor: numpy_sds_loop(numpy_steps, p_nom, p_nom, GAINS, s))
        rate_numpy[sensor] = numpy_steps / cpu
    python_steps = numpy_steps // 4
    _, cpu = _timed(lambda: sim.simulate("arm", _controller(), X0, python_steps * STEP,
                                         step=STEP, record_every=10**9, engine="python"),
                    repeats=1)
    rate_python = python_steps / cpu

    tasks = batch_tasks(batch_duration)
    n_steps_batch = sum(round(t["duration"] / STEP) for t in tasks)
    sim.run_batch(tasks[:2], n_jobs=2, progress=False)  # warm the pool path
    t_one, cpu_one = batch_time(tasks, 1, "threads")
    t_threads, cpu_threads = batch_time(tasks, 2, "threads")
    t_procs, _ = batch_time(tasks, 2, "processes")
    gil = gil_check(max(compiled_duration, 8_000.0))

    rows = [
        ("compiled ArmSDS, exact sensor [M steps/CPU-s]", f"{rate_exact / 1e6:.2f}", ">= 5"),
        ("compiled ArmSDS, finite-difference sensor [M steps/CPU-s]", f"{rate_fd / 1e6:.2f}",
         ">= 5"),
        ("  (the same per wall second, exact / finite-difference)",
         f"{wall_exact / 1e6:.2f} / {wall_fd / 1e6:.2f}", ""),
        ("plain NumPy loop, exact sensor [k steps/CPU-s]", f"{rate_numpy['exact'] / 1e3:.1f}",
         ""),
        ("plain NumPy loop, finite-difference sensor [k steps/CPU-s]",
         f"{rate_numpy['finite_difference'] / 1e3:.1f}", ""),
        ("compiled / NumPy (exact sensor)", f"{rate_exact / rate_numpy['exact']:.0f}x",
         ">= 300x"),
        ("compiled / NumPy (finite-difference sensor)",
         f"{rate_fd / rate_numpy['finite_difference']:.0f}x", ">= 300x"),
        ("sim Python engine (validated public calls) [k steps/CPU-s]",
         f"{rate_python / 1e3:.1f}", ""),
        ("compiled / sim Python engine (exact sensor)", f"{rate_exact / rate_python:.0f}x", ""),
        (f"batch: {len(tasks)} tasks, {n_steps_batch / 1e6:.1f} M steps, 1 worker [wall s]",
         f"{t_one:.2f}", ""),
        ("batch, 2 threads [wall s] / speed-up", f"{t_threads:.2f} / {t_one / t_threads:.2f}x",
         ">= 1.8x"),
        ("batch, 2 threads: CPU s / wall s (cores in use)", f"{cpu_threads / t_threads:.2f}",
         "2"),
        ("Python progress beside a kernel thread (GIL released: ~1)", f"{gil:.2f}", "> 0"),
        ("batch, 2 processes [wall s] / speed-up", f"{t_procs:.2f} / {t_one / t_procs:.2f}x",
         ">= 1.8x"),
        ("max |x_numpy − x_compiled| after 20 s, both sensors", f"{twin_diff:.1e}",
         "round-off"),
    ]
    width = max(len(r[0]) for r in rows)
    print(f"sim closed-loop benchmark  (cpus: {os.cpu_count()}, load average before/after: "
          f"{load_before:.2f}/{os.getloadavg()[0]:.2f}; wall-time figures suffer from other "
          "jobs on a shared machine, CPU-time rates much less)")
    print(f"{'quantity':<{width}}  {'measured':>16}  {'target':>9}")
    print("-" * (width + 29))
    for name, value, target in rows:
        print(f"{name:<{width}}  {value:>16}  {target:>9}")


if __name__ == "__main__":
    main()
