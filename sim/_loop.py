"""The sampled closed loop: :func:`simulate` (front door) over two engines.

The plant is integrated with a fixed step ``h`` (explicit Euler as in the paper, or RK4);
the controller runs every ``control_period = T = n h`` and its control is held (zero-order
hold) until the next tick. One step ``i`` (time ``t_i = i h``):

1. apply a scheduled parameter change of the plant (a payload change, say);
2. at a control tick (``i % n == 0``): measure q̇ (:mod:`sim._sensors`), let an adapting Φ̂
   observe ``(q, q̇_meas, u_held)``, compute the control ``u`` (:mod:`sim._controllers`);
3. record (every ``record_every`` steps);
4. integrate one step with ``u`` held; stop on divergence (a non-finite state,
   ``max |x| > divergence_bound``, or a step that ``plant.step_leaves_model``: across a set
   no solution crosses, such as the bioreactor's pole) or when ``stop(t, x)`` holds.

The Python engine (:func:`_run_python`) is the slow, obvious reference that accepts any plant,
controller, Φ̂, speed field and stop condition; the compiled engine
(:mod:`sim._compiled_loop`) runs the same steps in one numba kernel when all of them are the
analytic ones. A test checks that both give the same trajectories to round-off.
"""

from __future__ import annotations

import math
import os

import numpy as np

from sim._checks import as_count, as_real, as_vector, whole_substeps
from sim._controllers import Controller
from sim._plants import make_plant
from sim._result import SimulationResult
from sim._sensors import make_sensor

__all__ = ["INTEGRATORS", "ArmReached", "simulate"]

INTEGRATORS = {"euler": 0, "rk4": 1}
ENGINES = ("auto", "compiled", "python")


class ArmReached:
    """Stop condition of the arm experiment: ``Σ|θ − θd| + Σ|θ̇| < tolerance``.

    Parameters
    ----------
    target : array_like of shape (3,)
        θd.
    tolerance : float, default 0.05
        The paper's 0.05 (rad + rad/s).
    """

    kernel_code = 1

    def __init__(self, target, tolerance: float = 0.05):
        self.target = as_vector(target, "target")
        self.tolerance = as_real(tolerance, "tolerance", positive=True)

    def __repr__(self):
        return f"ArmReached(target={self.target.tolist()}, tolerance={self.tolerance})"

    def __call__(self, t, x) -> bool:
        n = self.target.shape[0]
        x = np.asarray(x)
        return bool(np.sum(np.abs(x[:n] - self.target)) + np.sum(np.abs(x[n:])) < self.tolerance)


class _Problem:
    """The validated arguments of one run (what both engines consume)."""

    __slots__ = ("plant", "controller", "x0", "step", "n_steps", "substeps", "control_period",
                 "integrator", "sensor", "noise", "changes", "stop", "record_every", "bound",
                 "initial_control")


def _check_record_memory(n_records, plant, duration, step):
    """Refuse a run whose recorded trajectory cannot fit in memory (clear error, no crash)."""
    floats_per_record = 1 + plant.state_dim + 2 * plant.control_dim + plant.phi_state_dim
    needed = 8 * n_records * floats_per_record
    try:
        physical = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # not a POSIX system: no limit known
        return
    # the Python engine keeps lists of arrays, several times the packed size: allow a quarter
    if needed > physical // 4:
        raise ValueError(
            f"duration/step = {duration:g}/{step:g} gives {n_records - 2} recorded steps "
            f"({needed / 2**30:.3g} GiB), more than this machine can hold: use a larger step, "
            "a shorter duration or record_every > 1"
        )


def _validate(plant, controller, initial_state, duration, step, control_period, integrator,
              sensor, parameter_changes, stop, record_every, divergence_bound, initial_control):
    p = _Problem()
    p.plant = make_plant(plant)
    if not isinstance(controller, Controller):
        raise TypeError(
            f"controller must be a Controller (see sim.CONTROLLERS), got "
            f"{type(controller).__name__}"
        )
    p.controller = controller
    p.x0 = as_vector(initial_state, "initial_state", p.plant.state_dim)
    duration = as_real(duration, "duration", positive=True)
    p.step = as_real(step, "step", positive=True)
    if control_period is None:
        control_period = p.step
    control_period = as_real(control_period, "control_period", positive=True)
    substeps = whole_substeps(control_period, p.step)
    if substeps is None:
        raise ValueError(
            f"control_period ({control_period}) must be a whole multiple of step ({p.step}); "
            f"got control_period/step = {control_period / p.step:.12g}"
        )
    p.substeps = substeps
    p.control_period = substeps * p.step
    p.n_steps = max(1, math.ceil(duration / p.step - 1e-9))
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {sorted(INTEGRATORS)}, got {integrator!r}")
    p.integrator = integrator
    p.sensor = make_sensor(sensor)
    changes = []
    for entry in parameter_changes or ():
        try:
            time, params = entry
        except (TypeError, ValueError):
            raise ValueError("parameter_changes must be a list of (time, params) pairs") from None
        time = as_real(time, "parameter_changes time", nonnegative=True)
        if not isinstance(params, p.plant.params_type):
            raise TypeError(
                f"parameter_changes params must be {p.plant.params_type.__name__}, got "
                f"{type(params).__name__}"
            )
        changes.append((round(time / p.step), params))
    changes.sort(key=lambda c: c[0])
    p.changes = changes
    if stop is not None and not callable(stop):
        raise TypeError(f"stop must be callable (t, x) -> bool, got {type(stop).__name__}")
    p.stop = stop
    p.record_every = as_count(record_every, "record_every")
    _check_record_memory(p.n_steps // p.record_every + 2, p.plant, duration, p.step)
    if divergence_bound == math.inf:  # "never stop on size", only on non-finite states
        p.bound = math.inf
    else:
        p.bound = as_real(divergence_bound, "divergence_bound", positive=True)
    p.initial_control = None if initial_control is None else as_vector(
        initial_control, "initial_control", p.plant.control_dim)
    # reset validates the controller against the plant (dimensions, bounds)
    controller.reset(p.plant, p.control_period)
    phi = controller.phi_hat
    if phi is not None:
        # Evaluate Φ̂ once at the start: a start outside its domain (the bioreactor's c1 = 0)
        # or a model returning the wrong shape is a clear error here, so that a ValueError
        # during the run can only mean that the state left the model's domain.
        q0 = p.plant.phi_state(p.x0)
        try:
            out = np.asarray(phi(q0, np.zeros(p.plant.phi_state_dim)))
        except ValueError as exc:
            raise ValueError(f"initial_state: phi_hat cannot be evaluated at q = {q0}: {exc}"
                             ) from exc
        if out.shape != (p.plant.control_dim,):
            raise ValueError(
                f"phi_hat returned shape {out.shape}, expected ({p.plant.control_dim},)"
            )
    n_ticks = (p.n_steps + substeps - 1) // substeps
    p.noise = p.sensor.draw_noise(n_ticks, p.plant.phi_state_dim)
    return p


def simulate(plant, controller, initial_state, duration, *, step=0.01, control_period=None,
             integrator="euler", sensor="exact", parameter_changes=(), stop=None,
             record_every=1, divergence_bound=1e6, initial_control=None, engine="auto"):
    """Run the sampled closed loop of ``plant`` under ``controller``.

    Parameters
    ----------
    plant : str, Plant subclass or Plant
        ``"bioreactor"``, ``"arm"`` or a plant object (see :func:`~sim.make_plant`).
    controller : Controller
        E.g. :class:`~sim.FirstOrderSDS`, :class:`~sim.ArmSDS`; reset at the start.
    initial_state : array_like of shape (plant.state_dim,)
        ``x(0)`` (bioreactor ``c``, arm ``(θ, θ̇)``).
    duration : float
        Simulated time in s (> 0), rounded up to a whole number of steps.
    step : float, default 0.01
        Integration step ``h`` in s (> 0); the paper: 0.01.
    control_period : float, optional
        ``T``, a whole multiple of ``step`` (default: ``step``). Bioreactor 0.5, arm 0.01/0.05.
    integrator : {"euler", "rk4"}, default "euler"
    sensor : {"exact", "finite_difference"} or Sensor, default "exact"
        How q̇ is measured at the ticks (see :mod:`sim._sensors`).
    parameter_changes : sequence of (time, params), optional
        At ``time`` the plant's parameters become ``params`` (the controller keeps its Φ̂).
    stop : callable (t, x) -> bool, optional
        Checked after every step; e.g. :class:`ArmReached`. True ends with status "reached".
    record_every : int, default 1
        Record every this many steps (the last state is always recorded).
    divergence_bound : float, default 1e6
        The run is "diverged" when a state is non-finite or ``max |x| >`` this bound.
    initial_control : array_like of shape (control_dim,), optional
        The control held before ``t = 0`` (seen by the exact sensor at the first tick).
    engine : {"auto", "compiled", "python"}, default "auto"
        "auto" takes the compiled loop when the plant, controller, Φ̂, speed field, sensor and
        stop condition all have kernels, else the Python loop; "compiled" insists.

    Returns
    -------
    SimulationResult
    """
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    p = _validate(plant, controller, initial_state, duration, step, control_period, integrator,
                  sensor, parameter_changes, stop, record_every, divergence_bound,
                  initial_control)
    if engine != "python":
        from sim._compiled_loop import compiled_support, run_compiled

        reason = compiled_support(p)
        if reason is None:
            return run_compiled(p)
        if engine == "compiled":
            raise ValueError(f"engine='compiled' is not possible here: {reason}")
    else:
        reason = "engine='python' was asked for"
    result = _run_python(p)
    result.info["python_engine_reason"] = reason
    return result


def _integrate_step(plant, x, u, h, method):
    if method == "euler":
        return x + h * plant.rhs(x, u)
    k1 = plant.rhs(x, u)
    k2 = plant.rhs(x + 0.5 * h * k1, u)
    k3 = plant.rhs(x + 0.5 * h * k2, u)
    k4 = plant.rhs(x + h * k3, u)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _run_python(p: _Problem) -> SimulationResult:
    """The reference engine: every step in plain Python over the objects' methods."""
    plant, controller, sensor = p.plant, p.controller, p.sensor
    h, n = p.step, p.substeps
    observe = getattr(controller.phi_hat, "observe", None)
    m = plant.control_dim
    x = p.x0.copy()
    held = p.initial_control  # the control held during the last period (None: none yet)
    previous_signal = None
    control = np.zeros(m)
    w_used = controller.w.copy()
    error = np.zeros(controller.error_dim)
    changes = list(p.changes)
    rec_t, rec_x, rec_u, rec_w, rec_e = [], [], [], [], []
    last_recorded = -1
    x_index = 0  # the step index of the state now in x (always finite)

    def record(i, state):
        nonlocal last_recorded
        rec_t.append(i * h)
        rec_x.append(state.copy())
        rec_u.append(control.copy())
        rec_w.append(w_used.copy())
        rec_e.append(np.array(error, dtype=float))
        last_recorded = i

    status, message = "completed", f"completed {p.n_steps} steps"
    steps_done = p.n_steps
    t_final = p.n_steps * h
    for i in range(p.n_steps):
        t = i * h
        while changes and changes[0][0] <= i:
            plant = plant.with_params(changes.pop(0)[1])
        if i % n == 0:
            qdot = sensor.measure(plant, x, held, previous_signal, p.control_period,
                                  None if p.noise is None else p.noise[i // n])
            if observe is not None and held is not None:
                observe(plant.phi_state(x), qdot, held)
            try:
                new_control, new_error = controller.step(x, qdot)
            except ValueError as exc:  # the state left the model's domain (e.g. c1 = 0)
                status = "diverged"
                message = f"the state left the domain of the model at t = {t:.6g}: {exc}"
                steps_done, t_final = i, t
                break
            if not np.all(np.isfinite(new_control)):
                status = "diverged"
                message = f"non-finite control at t = {t:.6g}"
                steps_done, t_final = i, t
                break
            control, error = new_control, new_error
            w_used = controller.last_integrator
            held = control
            previous_signal = plant.measured_signal(x).copy()
        if i % p.record_every == 0:
            record(i, x)
        x_new = _integrate_step(plant, x, control, h, p.integrator)
        if not np.all(np.isfinite(x_new)) or np.max(np.abs(x_new)) > p.bound:
            status = "diverged"
            message = (f"state diverged at t = {(i + 1) * h:.6g} (non-finite or beyond "
                       f"{p.bound:g})")
            steps_done, t_final = i + 1, (i + 1) * h
            break
        crossing = plant.step_leaves_model(x, x_new)
        if crossing is not None:
            status = "diverged"
            message = f"the state left the domain of the model at t = {(i + 1) * h:.6g}: {crossing}"
            steps_done, t_final = i + 1, (i + 1) * h
            break
        x = x_new
        x_index = i + 1
        if p.stop is not None and p.stop((i + 1) * h, x):
            status, message = "reached", f"stop condition met at t = {(i + 1) * h:.6g}"
            steps_done, t_final = i + 1, (i + 1) * h
            break
    if last_recorded != x_index:
        record(x_index, x)
    return SimulationResult(
        t=np.array(rec_t), state=np.array(rec_x), control=np.array(rec_u),
        integrator=np.array(rec_w), tracking_error=np.array(rec_e).reshape(len(rec_t), -1)
        if controller.error_dim else np.zeros((len(rec_t), 0)),
        status=status, message=message, n_steps=steps_done, t_final=t_final, engine="python",
    )
