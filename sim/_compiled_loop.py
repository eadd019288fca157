"""The compiled engine of the closed loop: one numba kernel for the analytic models.

:func:`simulate` calls :func:`run_compiled` when :func:`compiled_support` finds that the plant,
the controller's law, Φ̂, the speed field and the stop condition all have kernels. The kernel
:func:`_closed_loop` does exactly what the Python engine (:func:`sim._loop._run_python`) does,
step by step and in the same floating-point order where the formulas are written twice
(speed fields, control laws, integrators), so both engines agree to round-off; the plant and
Φ̂ kernels are the ``_*_into`` twins of :mod:`sim._bioreactor` and :mod:`sim._arm`.

For the arm every step evaluates the trigonometry of θ, M(θ) and h(θ, θ̇) once, at the state
the step starts from (``_arm_trig``, ``_arm_*_from_trig``): the exact sensor's θ̈ under the
held control, the integrator's (first) stage under the new control and the model's M̂(θ) (its
own parameters, the same θ) all reuse them. Sine and cosine were most of a step's time.

The kernel is allocation-free in its loop (scratch arrays are made once before it), releases
the GIL (``nogil``, so :func:`sim._batch.run_batch` can run it in threads) and dispatches on
small integer codes; parameters and gains come packed in arrays:

``codes`` (int64)
    plant, law, Φ̂, speed field, integrator, sensor, stop, substeps, n_steps, record_every,
    has_initial_control, has_bounds, has_noise.
``reals`` (float64)
    step h, control period T, divergence bound, Λ, λf, speed-field gain, speed-field kv,
    stop tolerance.
``vectors`` (float64, shape (5, control_dim))
    constant control, initial integrator w0, lower bounds, upper bounds, initial control.
"""

from __future__ import annotations

import math

import numpy as np

from sim._analytic import ArmPhiHat, BioreactorPhiHat
from sim._arm import (
    _arm_accel_into,
    _arm_bias_from_trig,
    _arm_forward_into,
    _arm_inertia_from_trig,
    _arm_simplified_inverse_from_trig_into,
    _arm_trig,
)
from sim._bioreactor import _C1_SINGULAR, _bioreactor_inverse_into, _bioreactor_rhs_into
from sim._controllers import (
    LAW_CONSTANT,
    LAW_DIFFERENCE,
    LAW_FIRST_ORDER,
    AnyOrderSDS,
    ArmSDS,
    ComputedTorque,
    ConstantControl,
    FeedForwardOnly,
    FirstOrderSDS,
    GenericSDS,
)
from sim._jit import njit
from sim._loop import INTEGRATORS, ArmReached
from sim._plants import CROSSED_C1, Arm, Bioreactor, crossed_pole
from sim._result import SimulationResult
from sim._speed_fields import ArmAccelerationField, LinearSpeedField, PDAccelerationField

__all__ = ["compiled_support", "run_compiled"]

PLANT_BIOREACTOR, PLANT_ARM = 0, 1
PHI_CODES = {"bioreactor_inverse": 0, "arm_simplified_inverse": 1}
SF_LINEAR, SF_ARM_ACCELERATION, SF_PD = 0, 1, 2
STOP_NONE, STOP_ARM_REACHED = 0, 1
STATUS_COMPLETED, STATUS_REACHED, STATUS_DIVERGED_STATE, STATUS_DIVERGED_CONTROL = 0, 1, 2, 3
STATUS_LEFT_DOMAIN = 4  # the bioreactor model's singular line c1 = 0 (as the NumPy twin)
# a step across c1 = 0 or across the pole c2 = 1 + β (Bioreactor.step_leaves_model)
STATUS_CROSSED_C1, STATUS_CROSSED_POLE = 5, 6

# Exact types only: a user's subclass may override a method the kernel cannot see.
_PLANT_TYPES = {Bioreactor: PLANT_BIOREACTOR, Arm: PLANT_ARM}
_PHI_TYPES = {BioreactorPhiHat: PLANT_BIOREACTOR, ArmPhiHat: PLANT_ARM}
_CONTROLLER_TYPES = (GenericSDS, FirstOrderSDS, AnyOrderSDS, ArmSDS, FeedForwardOnly,
                     ComputedTorque, ConstantControl)


# ---------------------------------------------------------------------------------------
# kernels (trusting; see the module docstring for the packed arguments)
# The two dispatch helpers are inlined at the numba IR level (inline="always"): it saves the
# call overhead of passing arrays. Each array argument of an inlined helper still costs an
# incref/decref pair per call that numba's reference-count pruning does not remove across
# the helper's branches, so the integrator stages and the exact sensor, which run every
# step, call the plant kernels directly (no ``_plant_rhs`` helper): with the shared M and h,
# the ArmSDS loop went from 176 to ~60 ns per step (benchmarks/bench_sim.py).


@njit(inline="always")
def _phi(code, q, arm_trig, velocity, p, out):
    """Φ̂(q, velocity) into ``out``; ``arm_trig`` is ``_arm_trig(q)`` (arm only)."""
    if code == 0:
        _bioreactor_inverse_into(q, velocity, p, out)
    else:
        _arm_simplified_inverse_from_trig_into(arm_trig, velocity, p, out)


@njit(inline="always")
def _speed(code, x, target, gain, kv, out):
    """The speed field v(x) into ``out`` (same operation order as sim._speed_fields)."""
    n = out.shape[0]
    if code == SF_LINEAR:
        for i in range(n):
            out[i] = gain * (target[i] - x[i])
    elif code == SF_ARM_ACCELERATION:
        for i in range(n):
            out[i] = kv * (gain * (target[i] - x[i]) - x[n + i])
    else:
        for i in range(n):
            out[i] = gain * (target[i] - x[i]) - kv * x[n + i]


@njit
def _closed_loop(codes, reals, plant_params, change_steps, phi_params, sf_target, stop_target,
                 vectors, x0, noise, out_t, out_x, out_u, out_w, out_e, counters):
    plant = codes[0]
    law = codes[1]
    phi_code = codes[2]
    sf_code = codes[3]
    rk4 = codes[4] == 1
    finite_difference = codes[5] == 1
    stop_code = codes[6]
    substeps = codes[7]
    n_steps = codes[8]
    record_every = codes[9]
    has_initial_control = codes[10] == 1
    has_bounds = codes[11] == 1
    has_noise = codes[12] == 1
    h = reals[0]
    T = reals[1]
    bound = reals[2]
    lam_T = reals[3] * T  # Λ T, as the Python controllers compute it
    lam_f = reals[4]
    sf_gain = reals[5]
    sf_kv = reals[6]
    stop_tol = reals[7]

    nx = x0.shape[0]
    m = vectors.shape[1]
    nq = 2 if plant == PLANT_BIOREACTOR else 3
    n_err = 0 if law == LAW_CONSTANT else nq
    n_changes = change_steps.shape[0]

    # scratch, allocated once
    x = x0.copy()
    x_new = np.empty(nx)
    xt = np.empty(nx)
    ks = np.empty((4, nx))  # the integrator's stage derivatives k1..k4 (Euler: k1 only)
    rhs = np.empty(nx)
    tmp3 = np.empty(3)
    u = np.zeros(m)
    held = np.zeros(m)
    w = vectors[1].copy()
    w_used = w.copy()
    ff = np.empty(m)
    u_new = np.empty(m)
    w_new = np.empty(m)
    e_new = np.empty(nq)
    fb = np.empty(m)
    v = np.empty(nq)
    qdot = np.empty(nq)
    err = np.zeros(nq)
    y_prev = np.zeros(nq)
    has_held = has_initial_control
    # the arm's trigonometry, M and h at the state each step starts from (typed here)
    trig = (0.0, 0.0, 0.0, 0.0)
    inertia = (0.0, 0.0, 0.0, 0.0)
    bias = (0.0, 0.0, 0.0)
    if has_initial_control:
        for j in range(m):
            held[j] = vectors[4, j]

    # views made once (x and xt are updated in place, never rebound)
    half = 3 if plant == PLANT_ARM else nx
    x_lo, x_hi = x[:half], x[half:]
    xt_lo, xt_hi = xt[:half], xt[half:]
    q = x[:nq]
    p = plant_params[0]
    prow = 0
    ci = 0
    n_rec = 0
    last_recorded = -1
    x_index = 0
    status = STATUS_COMPLETED
    steps_done = n_steps
    for i in range(n_steps):
        if ci < n_changes and change_steps[ci] <= i:
            while ci < n_changes and change_steps[ci] <= i:
                ci += 1
            prow = ci
            p = plant_params[prow]
        if plant == PLANT_ARM:
            trig = _arm_trig(x_lo)
            inertia = _arm_inertia_from_trig(trig, p)
            bias = _arm_bias_from_trig(trig, x_hi, p)
        if i % substeps == 0:
            k = i // substeps
            # measurement of q̇ (ċ or θ̈)
            if finite_difference:
                for j in range(nq):
                    y = x[j] if plant == PLANT_BIOREACTOR else x[3 + j]
                    qdot[j] = (y - y_prev[j]) / T if k > 0 else 0.0
            else:
                if has_held:
                    if plant == PLANT_ARM:
                        _arm_accel_into(inertia, bias, held, qdot)  # θ̈ under the held u
                    else:
                        _bioreactor_rhs_into(x, held, p, qdot)  # ċ
                else:
                    for j in range(nq):
                        qdot[j] = 0.0
            if has_noise:
                for j in range(nq):
                    qdot[j] = qdot[j] + noise[k, j]
            # control law, into the candidates u_new, w_new, e_new (committed if finite)
            if law == LAW_CONSTANT:
                for j in range(m):
                    u_new[j] = vectors[0, j]
                    w_new[j] = w[j]
            else:
                if phi_code == 0 and abs(q[0]) < _C1_SINGULAR:
                    status = STATUS_LEFT_DOMAIN
                    steps_done = i
                    break
                _speed(sf_code, x, sf_target, sf_gain, sf_kv, v)
                if law == LAW_DIFFERENCE and phi_code == 1:
                    # Ψ̂0(θ, a) − Ψ̂0(θ, θ̈) = M̂(θ)(a − θ̈): one inertia evaluation instead of
                    # two Ψ̂0 calls (equal up to round-off, Φ̂ being linear in its velocity);
                    # M̂ = diag(M̂11, [[M̂22, M̂23], [M̂23, M̂33]])
                    m11, m22, m23, m33 = _arm_inertia_from_trig(trig, phi_params)
                    e1 = v[0] - qdot[0]
                    e2 = v[1] - qdot[1]
                    e3 = v[2] - qdot[2]
                    d_arm = (m11 * e1, m22 * e2 + m23 * e3, m23 * e2 + m33 * e3)
                    for j in range(m):
                        d = d_arm[j]
                        u_new[j] = lam_f * d + w[j]
                        w_new[j] = w[j] + lam_T * d
                elif law == LAW_FIRST_ORDER:
                    _phi(phi_code, q, trig, v, phi_params, ff)
                    _phi(phi_code, q, trig, qdot, phi_params, fb)
                    for j in range(m):
                        u_new[j] = ff[j] + w[j]
                        w_new[j] = w[j] + lam_T * (ff[j] - fb[j])
                elif law == LAW_DIFFERENCE:
                    _phi(phi_code, q, trig, v, phi_params, ff)
                    _phi(phi_code, q, trig, qdot, phi_params, fb)
                    for j in range(m):
                        d = ff[j] - fb[j]
                        u_new[j] = lam_f * d + w[j]
                        w_new[j] = w[j] + lam_T * d
                else:
                    _phi(phi_code, q, trig, v, phi_params, ff)
                    for j in range(m):
                        u_new[j] = lam_f * ff[j]
                        w_new[j] = w[j]
                for j in range(nq):
                    e_new[j] = v[j] - qdot[j]
            if has_bounds:
                for j in range(m):
                    u_new[j] = min(max(u_new[j], vectors[2, j]), vectors[3, j])
            finite = True
            for j in range(m):
                if not math.isfinite(u_new[j]):
                    finite = False
            if not finite:
                status = STATUS_DIVERGED_CONTROL
                steps_done = i
                break
            for j in range(m):
                w_used[j] = w[j]
                w[j] = w_new[j]
                u[j] = u_new[j]
            for j in range(n_err):
                err[j] = e_new[j]
            for j in range(m):
                held[j] = u[j]
            has_held = True
            for j in range(nq):
                y_prev[j] = x[j] if plant == PLANT_BIOREACTOR else x[3 + j]
        if i % record_every == 0:
            out_t[n_rec] = i * h
            for j in range(nx):
                out_x[n_rec, j] = x[j]
            for j in range(m):
                out_u[n_rec, j] = u[j]
                out_w[n_rec, j] = w_used[j]
            for j in range(n_err):
                out_e[n_rec, j] = err[j]
            n_rec += 1
            last_recorded = i
        # one integration step with u held; its first stage k1 = F(x, u) is at x, where the
        # arm's M and h are known
        if plant == PLANT_ARM:
            _arm_accel_into(inertia, bias, u, tmp3)
            for j in range(3):
                ks[0, j] = x_hi[j]
                ks[0, 3 + j] = tmp3[j]
        else:
            _bioreactor_rhs_into(x, u, p, rhs)
            for j in range(nx):
                ks[0, j] = rhs[j]
        if rk4:
            # stages 2-4: k_s = F(x + c h k_(s-1), u), c = 1/2, 1/2, 1
            for s in range(1, 4):
                c = 1.0 if s == 3 else 0.5
                for j in range(nx):
                    xt[j] = x[j] + c * h * ks[s - 1, j]
                if plant == PLANT_ARM:
                    _arm_forward_into(xt_lo, xt_hi, u, p, tmp3)
                    for j in range(3):
                        ks[s, j] = xt_hi[j]
                        ks[s, 3 + j] = tmp3[j]
                else:
                    _bioreactor_rhs_into(xt, u, p, rhs)
                    for j in range(nx):
                        ks[s, j] = rhs[j]
            for j in range(nx):
                x_new[j] = x[j] + (h / 6.0) * (ks[0, j] + 2.0 * ks[1, j] + 2.0 * ks[2, j]
                                               + ks[3, j])
        else:
            for j in range(nx):
                x_new[j] = x[j] + h * ks[0, j]
        diverged = False
        for j in range(nx):
            if not (abs(x_new[j]) <= bound):  # also catches NaN
                diverged = True
        if diverged:
            status = STATUS_DIVERGED_STATE
            steps_done = i + 1
            break
        if plant == PLANT_BIOREACTOR:
            pole = 1.0 + p[0]
            if (x[0] > 0.0) != (x_new[0] > 0.0):
                status = STATUS_CROSSED_C1
            elif (x[1] < pole) != (x_new[1] < pole):
                status = STATUS_CROSSED_POLE
            if status != STATUS_COMPLETED:
                steps_done = i + 1
                break
        for j in range(nx):
            x[j] = x_new[j]
        x_index = i + 1
        if stop_code == STOP_ARM_REACHED:
            total = 0.0
            for j in range(3):
                total += abs(x[j] - stop_target[j])
            for j in range(3):
                total += abs(x[3 + j])
            if total < stop_tol:
                status = STATUS_REACHED
                steps_done = i + 1
                break
    if last_recorded != x_index:
        out_t[n_rec] = x_index * h
        for j in range(nx):
            out_x[n_rec, j] = x[j]
        for j in range(m):
            out_u[n_rec, j] = u[j]
            out_w[n_rec, j] = w_used[j]
        for j in range(n_err):
            out_e[n_rec, j] = err[j]
        n_rec += 1
    # hand the integrator back, as the Python engine leaves it in the controller
    for j in range(m):
        vectors[1, j] = w[j]
    counters[0] = n_rec
    counters[1] = status
    counters[2] = steps_done


# ---------------------------------------------------------------------------------------
# the Python side: eligibility and packing


def _speed_field_spec(field, plant_code):
    """``(code, target, gain, kv)`` of a speed field the kernel knows, else None."""
    if type(field) is LinearSpeedField and plant_code == PLANT_BIOREACTOR:
        if field.target.shape == (2,):
            return SF_LINEAR, field.target, field.gain, 0.0
    if type(field) is ArmAccelerationField and plant_code == PLANT_ARM:
        inner = field.configuration_field
        if type(inner) is LinearSpeedField and inner.target.shape == (3,):
            return SF_ARM_ACCELERATION, inner.target, inner.gain, field.velocity_gain
    if type(field) is PDAccelerationField and plant_code == PLANT_ARM:
        if field.target.shape == (3,):
            return SF_PD, field.target, field.position_gain, field.velocity_gain
    return None


def compiled_support(p) -> str | None:
    """``None`` when the compiled loop can run problem ``p``, else the reason it cannot."""
    plant_code = _PLANT_TYPES.get(type(p.plant))
    if plant_code is None:
        return f"the plant {type(p.plant).__name__} has no kernel"
    controller = p.controller
    if type(controller) not in _CONTROLLER_TYPES:
        return f"the controller {type(controller).__name__} has no kernel"
    spec = controller._kernel_spec()
    if spec is None:
        return "the controller's feed-forward is a Python function"
    if spec[0] != LAW_CONSTANT:
        phi = controller.phi_hat
        if _PHI_TYPES.get(type(phi)) != plant_code or getattr(phi, "kernel_name",
                                                               None) not in PHI_CODES:
            return f"phi_hat {type(phi).__name__} has no kernel for this plant"
        if hasattr(phi, "observe"):
            return "phi_hat adapts on-line (observe hook)"
        if _speed_field_spec(controller.speed_field, plant_code) is None:
            return f"the speed field {type(controller.speed_field).__name__} has no kernel"
    if p.stop is not None and type(p.stop) is not ArmReached:
        return "the stop condition is a Python function"
    if p.stop is not None and (plant_code != PLANT_ARM or p.stop.target.shape != (3,)):
        return "ArmReached needs the arm"
    return None


def run_compiled(p) -> SimulationResult:
    """Run problem ``p`` (validated by :func:`sim._loop._validate`) in the compiled kernel."""
    plant, controller = p.plant, p.controller
    plant_code = _PLANT_TYPES[type(plant)]
    law, feedback_gain, feedforward_gain = controller._kernel_spec()
    m = plant.control_dim
    nq = plant.phi_state_dim
    if law == LAW_CONSTANT:
        phi_code, phi_params = 0, np.zeros(1)
        sf_code, sf_target, sf_gain, sf_kv = SF_LINEAR, np.zeros(nq), 0.0, 0.0
    else:
        phi_code = PHI_CODES[controller.phi_hat.kernel_name]
        phi_params = np.ascontiguousarray(controller.phi_hat.params_array(), dtype=np.float64)
        sf_code, sf_target, sf_gain, sf_kv = _speed_field_spec(controller.speed_field,
                                                               plant_code)
    vectors = np.zeros((5, m))
    if law == LAW_CONSTANT:
        vectors[0] = controller.control
    vectors[1] = controller.w
    has_bounds = controller.control_bounds is not None
    if has_bounds:
        vectors[2] = np.broadcast_to(controller.control_bounds[0], (m,))
        vectors[3] = np.broadcast_to(controller.control_bounds[1], (m,))
    if p.initial_control is not None:
        vectors[4] = p.initial_control
    params_rows = [plant.params_array()] + [c[1].as_array() for c in p.changes]
    plant_params = np.ascontiguousarray(np.array(params_rows, dtype=np.float64))
    change_steps = np.array([c[0] for c in p.changes], dtype=np.int64)
    stop_target = p.stop.target if p.stop is not None else np.zeros(3)
    stop_tol = p.stop.tolerance if p.stop is not None else 0.0
    codes = np.array([
        plant_code, law, phi_code, sf_code, INTEGRATORS[p.integrator], p.sensor.code,
        STOP_ARM_REACHED if p.stop is not None else STOP_NONE, p.substeps, p.n_steps,
        p.record_every, int(p.initial_control is not None), int(has_bounds),
        int(p.noise is not None),
    ], dtype=np.int64)
    reals = np.array([p.step, p.control_period, p.bound, feedback_gain, feedforward_gain,
                      sf_gain, sf_kv, stop_tol], dtype=np.float64)
    n_rec_max = p.n_steps // p.record_every + 2
    nx = plant.state_dim
    error_dim = 0 if law == LAW_CONSTANT else nq
    out_t = np.empty(n_rec_max)
    out_x = np.empty((n_rec_max, nx))
    out_u = np.empty((n_rec_max, m))
    out_w = np.empty((n_rec_max, m))
    out_e = np.empty((n_rec_max, error_dim))
    counters = np.zeros(3, dtype=np.int64)
    # without noise a dummy row (the kernel does not read it): no (n_ticks, nq) array of zeros
    noise = np.zeros((1, nq)) if p.noise is None else np.ascontiguousarray(p.noise)
    _closed_loop(codes, reals, plant_params, change_steps, phi_params,
                 np.ascontiguousarray(sf_target, dtype=np.float64),
                 np.ascontiguousarray(stop_target, dtype=np.float64), vectors,
                 np.ascontiguousarray(p.x0), noise, out_t, out_x, out_u,
                 out_w, out_e, counters)
    n_rec, status_code, steps_done = (int(c) for c in counters)
    controller.w = vectors[1].copy()
    h = p.step
    if status_code == STATUS_COMPLETED:
        status, message, t_final = "completed", f"completed {steps_done} steps", steps_done * h
    elif status_code == STATUS_REACHED:
        t_final = steps_done * h
        status, message = "reached", f"stop condition met at t = {t_final:.6g}"
    elif status_code == STATUS_DIVERGED_STATE:
        t_final = steps_done * h
        status = "diverged"
        message = f"state diverged at t = {t_final:.6g} (non-finite or beyond {p.bound:g})"
    elif status_code == STATUS_DIVERGED_CONTROL:
        t_final = steps_done * h
        status, message = "diverged", f"non-finite control at t = {t_final:.6g}"
    else:
        t_final = steps_done * h
        status = "diverged"
        if status_code == STATUS_LEFT_DOMAIN:
            why = "c is on the singular line c1 = 0 of B(c)"
        elif status_code == STATUS_CROSSED_C1:
            why = CROSSED_C1
        else:  # the pole of the parameters in force at the last step
            row = int(np.searchsorted(change_steps, steps_done - 1, side="right"))
            why = crossed_pole(plant_params[row, 0])
        message = f"the state left the domain of the model at t = {t_final:.6g}: {why}"
    return SimulationResult(
        t=out_t[:n_rec].copy(), state=out_x[:n_rec].copy(), control=out_u[:n_rec].copy(),
        integrator=out_w[:n_rec].copy(), tracking_error=out_e[:n_rec].copy(), status=status,
        message=message, n_steps=steps_done, t_final=t_final, engine="compiled",
    )
