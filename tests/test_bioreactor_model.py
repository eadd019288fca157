"""The bioreactor of Eq. 9: kernels, inverse dynamics, set points and the Hopf bifurcation."""

import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from sim._bioreactor import (
    BioreactorParams,
    _bioreactor_inverse_into,
    _bioreactor_rhs_into,
    _drift,
    _inverse,
    _rhs,
    bioreactor_drift,
    bioreactor_equilibrium,
    bioreactor_equilibrium_control,
    bioreactor_input_matrix,
    bioreactor_inverse_dynamics,
    bioreactor_jacobian,
    bioreactor_rhs,
)

PARAMS = BioreactorParams()
FEED = 0.0004
# Printed values carry 4 decimals: each is within half a unit of the last digit of the truth.
HALF_ULP4 = 0.5e-4


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)


def _random_states(rng, n):
    # Positive quadrant, c2 kept below 0.95 so the pole c2 = 1 + β = 1.02 stays far away.
    return np.column_stack([rng.uniform(1e-3, 1.0, n), rng.uniform(0.0, 0.95, n)])


def _rk4(rhs, c0, dt, n_steps):
    """Classical RK4 with a fixed step; returns the trajectory, shape (n_steps + 1, 2)."""
    out = np.empty((n_steps + 1, c0.size))
    out[0] = c = c0
    for i in range(n_steps):
        k1 = rhs(c)
        k2 = rhs(c + 0.5 * dt * k1)
        k3 = rhs(c + 0.5 * dt * k2)
        k4 = rhs(c + dt * k3)
        c = c + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        out[i + 1] = c
    return out


# --------------------------------------------------------------------------- parameters


def test_params_defaults_and_array():
    assert PARAMS.as_array().dtype == np.float64
    np.testing.assert_array_equal(PARAMS.as_array(), [0.02, 0.48, 1.0])
    changed = PARAMS.replace(gamma=1.1 * 0.48)
    assert changed.gamma == pytest.approx(0.528) and changed.beta == PARAMS.beta
    assert PARAMS.gamma == 0.48  # frozen: replace makes a copy
    with pytest.raises(AttributeError):
        PARAMS.gamma = 1.0


# --------------------------------------------------------------------------- structure


def test_rhs_is_drift_plus_input_matrix_times_control(rng):
    for c in _random_states(rng, 20):
        control = rng.uniform(-1.0, 2.0, 2)
        expected = bioreactor_drift(c) + bioreactor_input_matrix(c) @ control
        np.testing.assert_allclose(bioreactor_rhs(c, control), expected, rtol=1e-13, atol=1e-15)
        # det B = −S c1: the singular line is exactly c1 = 0.
        assert np.linalg.det(bioreactor_input_matrix(c)) == pytest.approx(-PARAMS.S * c[0])


def test_rhs_matches_eq9_written_out():
    c = np.array([0.2, 0.7])
    u, feed = 0.9, 0.05
    beta, gamma, S = 0.02, 0.48, 1.0
    growth = c[0] * (1 - c[1]) * math.exp(c[1] / gamma)
    expected = [
        -c[0] * (u + feed) + growth,
        -c[1] * (u + feed) + S * feed + growth * (1 + beta) / (1 + beta - c[1]),
    ]
    np.testing.assert_allclose(bioreactor_rhs(c, (u, feed)), expected, rtol=1e-14)


@pytest.mark.parametrize("params", [PARAMS, BioreactorParams(beta=0.05, gamma=0.6, S=2.0)],
                         ids=["paper", "other"])
def test_kernels_equal_numpy_twins(rng, params):
    p = params.as_array()
    out = np.empty(2)
    for c in _random_states(rng, 50):
        control = rng.uniform(-1.0, 2.0, 2)
        _bioreactor_rhs_into(c, control, p, out)
        # Same formulas in a different order of operations: agreement to a few ulps.
        np.testing.assert_allclose(out, _rhs(c, control, params), rtol=1e-12, atol=1e-14)
        cdot = rng.normal(size=2)
        _bioreactor_inverse_into(c, cdot, p, out)
        np.testing.assert_allclose(out, _inverse(c, cdot, params), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("params", [PARAMS, BioreactorParams(beta=0.05, gamma=0.6, S=2.0)],
                         ids=["paper", "other"])
def test_jacobian_matches_central_differences(rng, params):
    h = 1e-6
    for c in _random_states(rng, 20):
        control = rng.uniform(-1.0, 2.0, 2)
        jac = bioreactor_jacobian(c, control, params)
        fd = np.empty((2, 2))
        for j in range(2):
            dc = np.zeros(2)
            dc[j] = h
            fd[:, j] = (bioreactor_rhs(c + dc, control, params)
                        - bioreactor_rhs(c - dc, control, params)) / (2 * h)
        # Central differences: truncation h²|f'''|/6 ~ 1e-10 (|f'''| ≲ 1e3 near c2 = 0.95,
        # where (1 + β − c2)⁻⁴ ~ 2e5 is damped by (1 − c2)) plus round-off eps|f|/h ~ 1e-10.
        np.testing.assert_allclose(jac, fd, rtol=1e-7, atol=1e-7)


@settings(max_examples=200, deadline=None)
@given(
    c1=st.floats(1e-3, 1.0),
    c2=st.floats(0.0, 1.0),
    u=st.floats(-2.0, 2.0),
    feed=st.floats(-2.0, 2.0),
)
def test_inverse_dynamics_undoes_rhs(c1, c2, u, feed):
    c = np.array([c1, c2])
    control = np.array([u, feed])
    cdot = bioreactor_rhs(c, control)
    back = bioreactor_inverse_dynamics(c, cdot)
    # B⁻¹ has norm ~ 1/(S c1): round-off in ċ − f (of size eps·(|ċ| + |f|)) is amplified by it.
    scale = (1.0 + np.abs(cdot).sum() + np.abs(_drift(c, PARAMS)).sum()) / (PARAMS.S * c1)
    np.testing.assert_allclose(back, control, rtol=0, atol=1e-13 * scale)


def test_equilibrium_control_makes_state_rest(rng):
    for c in _random_states(rng, 20):
        control = bioreactor_equilibrium_control(c)
        np.testing.assert_allclose(bioreactor_rhs(c, control), 0.0, atol=1e-12)


def test_equilibrium_inverts_equilibrium_control():
    for control in [(0.5, 0.0), (0.8012, FEED), (1.0652, FEED), (1.2, 0.01)]:
        c = bioreactor_equilibrium(control)
        assert c[0] > 0 and 1.0 - PARAMS.gamma < c[1] < 1.0
        np.testing.assert_allclose(bioreactor_rhs(c, control), 0.0, atol=1e-12)
        np.testing.assert_allclose(bioreactor_equilibrium_control(c), control, atol=1e-9)


# --------------------------------------------------------------------------- set points


def _state_tolerance(state, control):
    """How far the exact equilibrium of the printed control may sit from the printed state.

    The printed state is the truth rounded to 4 decimals (±HALF_ULP4), and so is the printed
    control. At an equilibrium f + B·control = 0, so by the implicit function theorem
    ∂c/∂control = −J⁻¹B (J = ∂ċ/∂c). Rounding the control moves the equilibrium by at most
    |J⁻¹B|·HALF_ULP4 (first order; the second-order terms are ~1e-8 here).
    """
    jac = bioreactor_jacobian(state, control)
    sensitivity = -np.linalg.solve(jac, bioreactor_input_matrix(state))
    return HALF_ULP4 + np.abs(sensitivity).sum(axis=1) * HALF_ULP4


@pytest.mark.parametrize(
    "state, control",
    [
        ((0.1287, 0.8688), (0.8012, FEED)),
        ((0.1737, 0.7978), (1.0652, FEED)),
    ],
    ids=["phase1-target", "phase2-target"],
)
def test_printed_set_points_are_equilibria_of_printed_controls(state, control):
    exact = bioreactor_equilibrium(control)
    tolerance = _state_tolerance(exact, np.asarray(control))
    assert np.all(np.abs(exact - state) <= tolerance), (exact, state, tolerance)


def test_start_point_equilibrium_of_u_07688():
    # REFERENCE §2 quotes the start as (0.1237, 0.8760) with u ≈ 0.7688, feed 0.0004. The
    # exact equilibrium of (0.7688, 0.0004) is (0.12361, 0.87599): c2 and u agree to 4-digit
    # rounding, but c1 rounds to 0.1236, not 0.1237 (9e-5 away, beyond the ~6.7e-5 that
    # rounding allows). u = 0.7688 itself is consistent: it is g(0.8760) − feed from ċ1 = 0.
    control = np.array([0.7688, FEED])
    exact = bioreactor_equilibrium(control)
    tolerance = _state_tolerance(exact, control)
    assert abs(exact[1] - 0.8760) <= tolerance[1]
    assert abs(exact[0] - 0.1236) <= tolerance[0]
    g = (1 - 0.8760) * math.exp(0.8760 / PARAMS.gamma)
    assert abs(g - FEED - 0.7688) <= HALF_ULP4 + abs(
        math.exp(0.876 / 0.48) * ((1 - 0.876) / 0.48 - 1)) * HALF_ULP4


def test_printed_paper_start_is_not_an_equilibrium():
    # Erratum: the paper's start (0.0737, 0.8760) would need feed ≈ 0.27, not 0.0004.
    # At an equilibrium J dc + B dcontrol = 0, so rounding the state by ±HALF_ULP4 moves the
    # equilibrium control by at most |B⁻¹J|·HALF_ULP4; the discrepancy is far beyond that.
    state = np.array([0.0737, 0.8760])
    control = bioreactor_equilibrium_control(state)
    jac = bioreactor_jacobian(state, control)
    sensitivity = np.linalg.solve(bioreactor_input_matrix(state), jac)
    tolerance = HALF_ULP4 + np.abs(sensitivity).sum(axis=1) * HALF_ULP4
    assert abs(control[1] - FEED) > 100 * tolerance[1]
    # Conversely, the constant control with feed = 0.0004 that keeps c2 = 0.8760 at rest has
    # its equilibrium at c1 ≈ 0.1236, nowhere near 0.0737.
    u = (1 - 0.8760) * math.exp(0.8760 / PARAMS.gamma) - FEED
    assert abs(bioreactor_equilibrium((u, FEED))[0] - 0.0737) > 100 * HALF_ULP4


# --------------------------------------------------------------------------- Hopf


def _max_real_part(u):
    control = np.array([u, FEED])
    c = bioreactor_equilibrium(control)
    return np.linalg.eigvals(bioreactor_jacobian(c, control)).real.max()


def test_hopf_bifurcation_near_0829():
    assert _max_real_part(0.80) < 0
    assert _max_real_part(0.86) > 0
    # Complex pair at the crossing: a Hopf (oscillatory) bifurcation, not a saddle-node.
    c = bioreactor_equilibrium((0.829, FEED))
    eig = np.linalg.eigvals(bioreactor_jacobian(c, (0.829, FEED)))
    assert abs(eig[0].imag) > 1.0
    u_hopf = brentq(_max_real_part, 0.80, 0.86, xtol=1e-10)
    assert abs(u_hopf - 0.829) <= 0.005


def _simulate_from_neighbourhood(control, rng, duration, dt=0.05):
    control = np.asarray(control)
    c_eq = bioreactor_equilibrium(control)
    c0 = c_eq + 1e-4 * rng.uniform(-1.0, 1.0, 2)
    n_steps = int(round(duration / dt))
    traj = _rk4(lambda c: _rhs(c, control, PARAMS), c0, dt, n_steps)
    return c_eq, np.linalg.norm(traj - c_eq, axis=1), traj


def test_stable_focus_at_phase1_control(rng):
    # Below the Hopf point the perturbation decays like exp(Re λ t) (Re λ ≈ −0.027 1/s); the
    # envelope over two windows 50 s apart must shrink by that factor. RK4 at dt = 0.05 with
    # |λ| dt ≈ 0.09 has relative error ~1e-6 in the decay rate; the 20 % slack covers the
    # envelope sampling over one ~3.6 s period and the decay of the transient mode.
    control = np.array([0.8012, FEED])
    c_eq, distance, _ = _simulate_from_neighbourhood(control, rng, 150.0)
    rate = np.linalg.eigvals(bioreactor_jacobian(c_eq, control)).real.max()
    n = distance.size
    early = distance[n // 3: n // 3 + n // 10].max()
    late = distance[-n // 10:].max()
    assert late < 0.1 * 1e-4
    window_gap = (n - n // 10 - n // 3) * 0.05
    measured = math.log(late / early) / window_gap
    assert measured == pytest.approx(rate, rel=0.2)


def test_limit_cycle_at_phase2_control(rng):
    # Above the Hopf point the 1e-4 perturbation grows (Re λ ≈ +0.16 1/s) until the
    # nonlinearity stops it: a finite-amplitude limit cycle. Growth alone would reach
    # 1e-4·exp(0.16·150) ~ 1e6; instead the amplitude must saturate, the same (to 1 %) in two
    # late windows, and the state must stay inside the physical box.
    control = np.array([1.0652, FEED])
    _, distance, traj = _simulate_from_neighbourhood(control, rng, 150.0)
    n = distance.size
    window1 = distance[n // 2: 3 * n // 4].max()
    window2 = distance[3 * n // 4:].max()
    assert window1 > 100 * 1e-4  # grew by orders of magnitude
    assert window2 == pytest.approx(window1, rel=0.01)  # and stopped growing
    assert np.all(traj[n // 2:] > 0) and np.all(traj[n // 2:] < 1)


# --------------------------------------------------------------------------- bad input


BAD_CALLS = [
    ("beta-negative", lambda: BioreactorParams(beta=-0.1), ValueError, "beta"),
    ("gamma-zero", lambda: BioreactorParams(gamma=0.0), ValueError, "gamma"),
    ("S-nan", lambda: BioreactorParams(S=float("nan")), ValueError, "S must be finite"),
    ("gamma-inf", lambda: BioreactorParams(gamma=float("inf")), ValueError, "gamma"),
    ("beta-string", lambda: BioreactorParams(beta="0.02"), TypeError, "beta"),
    ("S-bool", lambda: BioreactorParams(S=True), TypeError, "S"),
    ("replace-bad", lambda: PARAMS.replace(gamma=-1.0), ValueError, "gamma"),
    ("params-type", lambda: bioreactor_rhs((0.1, 0.8), (0.8, 0.0), params=(0.02, 0.48, 1.0)),
     TypeError, "params"),
    ("c-shape", lambda: bioreactor_rhs((0.1, 0.8, 0.0), (0.8, 0.0)), ValueError, "c must"),
    ("c-2d", lambda: bioreactor_drift([[0.1, 0.8]]), ValueError, "c must have shape"),
    ("c-nan", lambda: bioreactor_rhs((np.nan, 0.8), (0.8, 0.0)), ValueError, "c must be finite"),
    ("c-string", lambda: bioreactor_rhs(("a", "b"), (0.8, 0.0)), TypeError, "c must"),
    ("c-complex", lambda: bioreactor_jacobian((0.1j, 0.8), (0.8, 0.0)), TypeError, "c must"),
    ("c-pole", lambda: bioreactor_rhs((0.1, 1.02), (0.8, 0.0)), ValueError, "pole"),
    ("control-shape", lambda: bioreactor_rhs((0.1, 0.8), (0.8,)), ValueError, "control"),
    ("control-inf", lambda: bioreactor_rhs((0.1, 0.8), (np.inf, 0.0)), ValueError, "control"),
    ("cdot-shape", lambda: bioreactor_inverse_dynamics((0.1, 0.8), np.zeros(3)), ValueError,
     "cdot"),
    ("cdot-nan", lambda: bioreactor_inverse_dynamics((0.1, 0.8), (np.nan, 0)), ValueError,
     "cdot"),
    ("inverse-c1-zero", lambda: bioreactor_inverse_dynamics((0.0, 0.8), (0.0, 0.0)), ValueError,
     "c1 = 0"),
    ("inverse-c1-tiny", lambda: bioreactor_equilibrium_control((1e-15, 0.8)), ValueError,
     "singular"),
    ("equilibrium-too-fast", lambda: bioreactor_equilibrium((1.5, 0.0)), ValueError,
     "u + feed"),
    ("equilibrium-no-flow", lambda: bioreactor_equilibrium((0.0, 0.0)), ValueError, "u + feed"),
    ("equilibrium-washout", lambda: bioreactor_equilibrium((0.1, 0.7)), ValueError, "c1 > 0"),
    ("equilibrium-shape", lambda: bioreactor_equilibrium(0.8), ValueError, "control"),
]


@pytest.mark.parametrize("call, exc, fragment", [row[1:] for row in BAD_CALLS],
                         ids=[row[0] for row in BAD_CALLS])
def test_bad_input(call, exc, fragment):
    with pytest.raises(exc, match=re.escape(fragment)):
        call()


def test_inverse_near_but_off_the_singular_line_is_finite():
    # Small but representable c1 is legitimate: large finite controls, never NaN.
    control = bioreactor_inverse_dynamics((1e-9, 0.8), (0.0, 0.0))
    assert np.all(np.isfinite(control))
