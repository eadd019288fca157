"""The three-joint arm: the proof that the model is the Lagrangian mechanics of its masses.

The oracle throughout is the geometry alone: the point-mass positions written out below (not
taken from ``sim``), their velocities by finite differences, and L = T − V. Everything else
(inertia, Coriolis, gravity, the kernels) must agree with it.
"""

import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim._arm import (
    ArmParams,
    _arm_accel_into,
    _arm_bias_from_trig,
    _arm_bias_into,
    _arm_forward_into,
    _arm_gravity_from_trig,
    _arm_gravity_into,
    _arm_inertia_from_trig,
    _arm_inertia_into,
    _arm_simplified_inverse_from_trig_into,
    _arm_simplified_inverse_into,
    _arm_trig,
    _bias,
    _forward,
    _gravity,
    _inertia,
    _simplified_inverse,
    arm_bias,
    arm_coriolis,
    arm_energy,
    arm_forward_dynamics,
    arm_forward_kinematics,
    arm_gravity,
    arm_inertia,
    arm_inverse_dynamics,
    arm_simplified_inverse_dynamics,
)

NOMINAL = ArmParams.nominal()
PERTURBED = ArmParams.perturbed()
PRESETS = pytest.mark.parametrize("params", [NOMINAL, PERTURBED], ids=["nominal", "perturbed"])


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


def _random_state(rng):
    theta = rng.uniform(-math.pi, math.pi, 3)
    thetadot = rng.uniform(-2.0, 2.0, 3)
    return theta, thetadot


# --------------------------------------------------------------------------- the oracle


def _positions(theta, P):
    """Elbow and hand positions straight from the geometry of Section 3.2."""
    th1, th2, th3 = theta
    r1 = P.L1 * math.cos(th2)
    r2 = r1 + P.L2 * math.cos(th3)
    z1 = P.L1 * math.sin(th2)
    z2 = z1 + P.L2 * math.sin(th3)
    direction = np.array([math.cos(th1), math.sin(th1), 0.0])
    return r1 * direction + [0, 0, z1], r2 * direction + [0, 0, z2]


def _d4(fun, h):
    """Fourth-order central difference of ``fun`` at 0 (truncation h⁴ f⁽⁵⁾/30)."""
    return (-fun(2 * h) + 8 * fun(h) - 8 * fun(-h) + fun(-2 * h)) / (12 * h)


# Velocity stencil step: truncation (s|θ̇|)⁴ ~ 1e-11 relative, round-off eps/s ~ 2e-13.
_S_VELOCITY = 1e-3


def _kinetic_from_positions(theta, thetadot, P):
    """T = ½ J θ̇1² + Σ ½ m |ṗ|², the velocities ṗ by differencing positions along θ̇."""
    elbow_velocity = _d4(lambda t: _positions(theta + t * thetadot, P)[0], _S_VELOCITY)
    hand_velocity = _d4(lambda t: _positions(theta + t * thetadot, P)[1], _S_VELOCITY)
    return 0.5 * (P.J * thetadot[0] ** 2 + P.M1 * elbow_velocity @ elbow_velocity
                  + P.M2 * hand_velocity @ hand_velocity)


def _lagrangian(theta, thetadot, P):
    elbow, hand = _positions(theta, P)
    potential = P.g * (P.M1 * elbow[2] + P.M2 * hand[2])
    return _kinetic_from_positions(theta, thetadot, P) - potential


def _euler_lagrange_torque(theta, thetadot, thetaddot, P, h=1e-3):
    """u = d/dt ∂L/∂θ̇ − ∂L/∂θ + k θ̇, every derivative a central difference."""
    eye = np.eye(3)

    def momentum(th, thd):
        return np.array([_d4(lambda e, i=i: _lagrangian(th, thd + e * eye[i], P), h)
                         for i in range(3)])

    # d/dt along any path through (θ, θ̇) with acceleration θ̈: only these enter d/dt at t = 0.
    dmomentum_dt = _d4(lambda t: momentum(theta + t * thetadot + 0.5 * t * t * thetaddot,
                                          thetadot + t * thetaddot), h)
    dL_dtheta = np.array([_d4(lambda e, i=i: _lagrangian(theta + e * eye[i], thetadot, P), h)
                          for i in range(3)])
    return dmomentum_dt - dL_dtheta + P.k * thetadot


# --------------------------------------------------------------------------- parameters


def test_presets_and_array():
    np.testing.assert_array_equal(NOMINAL.as_array(), [0.5, 10, 10, 0.6, 0.8, 20, 9.81])
    assert NOMINAL.as_array().dtype == np.float64
    np.testing.assert_array_equal(PERTURBED.as_array(), [0.75, 20, 20, 0.6, 0.8, 30, 9.81])
    assert NOMINAL.replace(k=0.0).k == 0.0 and NOMINAL.k == 20.0
    with pytest.raises(AttributeError):
        NOMINAL.M1 = 1.0


# --------------------------------------------------------------------------- inertia


@settings(max_examples=100, deadline=None)
@given(
    theta=st.lists(st.floats(-2 * math.pi, 2 * math.pi), min_size=3, max_size=3),
    params=st.sampled_from([NOMINAL, PERTURBED]),
)
def test_inertia_symmetric_positive_definite(theta, params):
    M = arm_inertia(theta, params)
    np.testing.assert_array_equal(M, M.T)
    # det of the 2×2 block = M2 L1² L2² (M1 + M2 sin²(θ2 − θ3)) ≥ M1 M2 L1² L2², and
    # M11 ≥ J: both bounded away from 0, so the smallest eigenvalue is too (up to round-off).
    block_det_floor = params.M1 * params.M2 * (params.L1 * params.L2) ** 2
    assert np.linalg.det(M[1:, 1:]) >= block_det_floor * (1 - 1e-12)
    assert M[0, 0] >= params.J
    assert np.linalg.eigvalsh(M).min() > 0
    np.linalg.cholesky(M)


@PRESETS
def test_kinetic_energy_from_point_mass_velocities(rng, params):
    for _ in range(20):
        theta, thetadot = _random_state(rng)
        expected = _kinetic_from_positions(theta, thetadot, params)
        quadratic = 0.5 * thetadot @ arm_inertia(theta, params) @ thetadot
        # Stencil error ~1e-11 relative (see _S_VELOCITY); 1e-9 leaves room for round-off.
        assert quadratic == pytest.approx(expected, rel=1e-9, abs=1e-9)


def _printed_a1(theta, P):
    _, th2, th3 = theta
    return ((P.M1 + P.M2) * P.L1**2 * math.cos(th2) ** 2
            + P.M2 * P.L1 * P.L2 * math.cos(th2) * math.cos(th3)
            + P.M2 * P.L2**2 * math.cos(th3) ** 2 + P.J)


def test_printed_a1_violates_kinetic_energy_identity(rng):
    # The Appendix's a1 lacks the factor 2 on M2 L1 L2 cos θ2 cos θ3: spinning the base alone
    # (θ̇ = (ω, 0, 0)) it under-counts T by exactly ½ M2 L1 L2 cos θ2 cos θ3 ω².
    P = NOMINAL
    for _ in range(10):
        theta, _ = _random_state(rng)
        omega = rng.uniform(0.5, 2.0)
        thetadot = np.array([omega, 0.0, 0.0])
        true_kinetic = _kinetic_from_positions(theta, thetadot, P)
        printed_kinetic = 0.5 * _printed_a1(theta, P) * omega**2
        missing = 0.5 * P.M2 * P.L1 * P.L2 * math.cos(theta[1]) * math.cos(theta[2]) * omega**2
        assert true_kinetic - printed_kinetic == pytest.approx(missing, rel=1e-8, abs=1e-9)
        assert arm_inertia(theta, P)[0, 0] == pytest.approx(
            _printed_a1(theta, P) + P.M2 * P.L1 * P.L2 * math.cos(theta[1]) * math.cos(theta[2]))


def test_printed_coupling_sin_sum_is_wrong(rng):
    # With θ̇1 = 0 only the 2×2 block matters; the true coupling is cos(θ2 − θ3), and the
    # printed sin(θ2 + θ3) gives a different kinetic energy at generic states.
    P = NOMINAL
    mismatches = 0
    for _ in range(20):
        theta, thetadot = _random_state(rng)
        thetadot[0] = 0.0
        true_kinetic = _kinetic_from_positions(theta, thetadot, P)
        printed = arm_inertia(theta, P)
        printed[1, 2] = printed[2, 1] = P.M2 * P.L1 * P.L2 * math.sin(theta[1] + theta[2])
        printed_kinetic = 0.5 * thetadot @ printed @ thetadot
        mismatches += abs(printed_kinetic - true_kinetic) > 1e-3 * (1 + true_kinetic)
    assert mismatches >= 18  # equal only where cos(θ2 − θ3) ≈ sin(θ2 + θ3) by chance


# --------------------------------------------------------------------------- equations of motion


@PRESETS
def test_inverse_dynamics_matches_numerical_euler_lagrange(rng, params):
    for _ in range(12):
        theta, thetadot = _random_state(rng)
        thetaddot = rng.uniform(-5.0, 5.0, 3)
        expected = _euler_lagrange_torque(theta, thetadot, thetaddot, params)
        torque = arm_inverse_dynamics(theta, thetadot, thetaddot, params)
        # Nested differences: T carries round-off ~1e-11 (velocity stencil), ∂L/∂θ̇ divides
        # by h = 1e-3 (→ 1e-8), d/dt by h again (→ 1e-5 N m); truncation h⁴ ~ 1e-12 is
        # negligible. Torques are O(100 N m), so 1e-4 N m is a 1e-6 relative check.
        np.testing.assert_allclose(torque, expected, rtol=0, atol=1e-4)


@PRESETS
def test_inverse_undoes_forward(rng, params):
    for _ in range(50):
        theta, thetadot = _random_state(rng)
        torque = rng.uniform(-200.0, 200.0, 3)
        thetaddot = arm_forward_dynamics(theta, thetadot, torque, params)
        back = arm_inverse_dynamics(theta, thetadot, thetaddot, params)
        # cond(M) ≲ 1e3 here; torques are ≲ 1e3 N m: agreement to ~1e-10 N m.
        np.testing.assert_allclose(back, torque, rtol=0, atol=1e-9)


def _energy_rate(theta, thetadot, thetaddot, params):
    """dE/dt by differencing E along the path (θ + tθ̇, θ̇ + tθ̈)."""
    return _d4(lambda t: arm_energy(theta + t * thetadot, thetadot + t * thetaddot, params),
               1e-3)


@PRESETS
def test_power_balance(rng, params):
    # dE/dt = θ̇ᵀ(u − kθ̇) for any torque: Coriolis forces do no work. dE/dt is taken by
    # differencing the energy along (θ + tθ̇, θ̇ + tθ̈); error ~ eps·E/h ~ 1e-11, h⁴ ~ 1e-12.
    for _ in range(20):
        theta, thetadot = _random_state(rng)
        torque = rng.uniform(-100.0, 100.0, 3)
        thetaddot = arm_forward_dynamics(theta, thetadot, torque, params)
        de_dt = _energy_rate(theta, thetadot, thetaddot, params)
        expected = thetadot @ (torque - params.k * thetadot)
        assert de_dt == pytest.approx(expected, abs=1e-6)


def _max_energy_drift(x0, dt, duration, params):
    def rhs(x):
        return np.concatenate([x[3:], _forward(x[:3], x[3:], np.zeros(3), params)])

    x = x0.copy()
    e0 = arm_energy(x[:3], x[3:], params)
    drift = 0.0
    for _ in range(int(round(duration / dt))):
        k1 = rhs(x)
        k2 = rhs(x + 0.5 * dt * k1)
        k3 = rhs(x + 0.5 * dt * k2)
        k4 = rhs(x + dt * k3)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        drift = max(drift, abs(arm_energy(x[:3], x[3:], params) - e0))
    return drift


@pytest.mark.parametrize("params", [NOMINAL.replace(k=0.0), PERTURBED.replace(k=0.0)],
                         ids=["nominal", "perturbed"])
def test_energy_conserved_to_fourth_order_without_friction(rng, params):
    # With k = 0, u = 0 the energy is conserved exactly; RK4 errs by O(dt⁴), so halving the
    # step must shrink the drift ~16×. A model error (a non-conservative term) would leave a
    # drift that does not vanish as dt → 0. We accept an observed order 4 ± 0.5.
    theta, thetadot = _random_state(rng)
    x0 = np.concatenate([theta, thetadot])
    coarse, fine = (_max_energy_drift(x0, dt, 1.0, params) for dt in (0.005, 0.0025))
    order = math.log2(coarse / fine)
    assert 3.5 <= order <= 4.5, (coarse, fine, order)
    assert fine < 1e-5 * (1.0 + abs(arm_energy(theta, thetadot, params)))


def test_friction_dissipates(rng):
    theta, thetadot = _random_state(rng)
    thetaddot = arm_forward_dynamics(theta, thetadot, np.zeros(3), NOMINAL)
    de_dt = _energy_rate(theta, thetadot, thetaddot, NOMINAL)
    assert de_dt < 0


# --------------------------------------------------------------------------- printed terms


@PRESETS
def test_printed_terms_that_are_right(rng, params):
    P = params
    for _ in range(10):
        theta, _ = _random_state(rng)
        w2, w3 = rng.uniform(-2.0, 2.0, 2)
        b3 = P.M2 * P.L1 * P.L2 * math.sin(theta[2] - theta[1])
        # −b3 θ̇3² in row 2 and +b3 θ̇2² in row 3 (the rows' only terms with θ̇1 = 0).
        np.testing.assert_allclose(arm_coriolis(theta, [0.0, 0.0, w3], P),
                                   [0.0, -b3 * w3**2, 0.0], atol=1e-12)
        np.testing.assert_allclose(arm_coriolis(theta, [0.0, w2, 0.0], P),
                                   [0.0, 0.0, b3 * w2**2], atol=1e-12)
        np.testing.assert_allclose(
            arm_gravity(theta, P),
            [0.0, (P.M1 + P.M2) * P.L1 * P.g * math.cos(theta[1]),
             P.M2 * P.L2 * P.g * math.cos(theta[2])], rtol=1e-14, atol=1e-12)


def test_bias_and_simplified_inverse_compose(rng):
    theta, thetadot = _random_state(rng)
    thetaddot = rng.normal(size=3)
    np.testing.assert_allclose(
        arm_bias(theta, thetadot),
        arm_coriolis(theta, thetadot) + arm_gravity(theta) + NOMINAL.k * thetadot, rtol=1e-14)
    np.testing.assert_allclose(
        arm_simplified_inverse_dynamics(theta, thetaddot),
        arm_inverse_dynamics(theta, np.zeros(3), thetaddot), rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(arm_coriolis(theta, np.zeros(3)), 0.0, atol=0)


# --------------------------------------------------------------------------- kinematics


def test_forward_kinematics_vectorised_and_geometric(rng):
    theta = rng.uniform(-math.pi, math.pi, (4, 5, 3))
    elbow, hand = arm_forward_kinematics(theta)
    assert elbow.shape == hand.shape == (4, 5, 3)
    for index in np.ndindex(4, 5):
        expected_elbow, expected_hand = _positions(theta[index], NOMINAL)
        np.testing.assert_allclose(elbow[index], expected_elbow, atol=1e-14)
        np.testing.assert_allclose(hand[index], expected_hand, atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(elbow, axis=-1), NOMINAL.L1)
    np.testing.assert_allclose(np.linalg.norm(hand - elbow, axis=-1), NOMINAL.L2)
    # θ3 is the forearm's absolute elevation: its z-rise is L2 sin θ3.
    np.testing.assert_allclose((hand - elbow)[..., 2], NOMINAL.L2 * np.sin(theta[..., 2]),
                               atol=1e-14)
    single_elbow, _ = arm_forward_kinematics(theta[0, 0])
    assert single_elbow.shape == (3,)


# --------------------------------------------------------------------------- kernels


@PRESETS
def test_kernels_equal_numpy_twins(rng, params):
    p = params.as_array()
    out3 = np.empty(3)
    out33 = np.empty((3, 3))
    for _ in range(50):
        theta, thetadot = _random_state(rng)
        torque = rng.uniform(-200.0, 200.0, 3)
        thetaddot = rng.uniform(-5.0, 5.0, 3)
        # Same formulas, different operation order (cos(θ2 − θ3) from products): a few ulps
        # of the largest term; |terms| ≲ 1e3, so 1e-11 absolute.
        _arm_inertia_into(theta, p, out33)
        np.testing.assert_allclose(out33, _inertia(theta, params), rtol=1e-13, atol=1e-12)
        _arm_gravity_into(theta, p, out3)
        np.testing.assert_allclose(out3, _gravity(theta, params), rtol=1e-13, atol=1e-11)
        _arm_bias_into(theta, thetadot, p, out3)
        np.testing.assert_allclose(out3, _bias(theta, thetadot, params), rtol=1e-13,
                                   atol=1e-11)
        _arm_forward_into(theta, thetadot, torque, p, out3)
        np.testing.assert_allclose(out3, _forward(theta, thetadot, torque, params), rtol=1e-10,
                                   atol=1e-10)
        _arm_simplified_inverse_into(theta, thetaddot, p, out3)
        np.testing.assert_allclose(out3, _simplified_inverse(theta, thetaddot, params),
                                   rtol=1e-13, atol=1e-11)


def _block(inertia):
    """The 3×3 matrix of the entries ``(M11, M22, M23, M33)`` the trig kernels return."""
    m11, m22, m23, m33 = inertia
    return np.array([[m11, 0.0, 0.0], [0.0, m22, m23], [0.0, m23, m33]])


@PRESETS
def test_trig_kernels_equal_numpy_twins(rng, params):
    p = params.as_array()
    out3 = np.empty(3)
    for _ in range(50):
        theta, thetadot = _random_state(rng)
        thetaddot = rng.uniform(-5.0, 5.0, 3)
        trig = _arm_trig(theta)
        # libm (numba) and NumPy's own sin/cos are both within ~1 ulp (2.2e-16 on [-1, 1])
        np.testing.assert_allclose(trig, [np.cos(theta[1]), np.sin(theta[1]),
                                          np.cos(theta[2]), np.sin(theta[2])],
                                   rtol=0, atol=4e-16)
        # Tolerances as in test_kernels_equal_numpy_twins (same formulas, other order).
        np.testing.assert_allclose(_block(_arm_inertia_from_trig(trig, p)),
                                   _inertia(theta, params), rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(_arm_gravity_from_trig(trig, p), _gravity(theta, params),
                                   rtol=1e-13, atol=1e-11)
        np.testing.assert_allclose(_arm_bias_from_trig(trig, thetadot, p),
                                   _bias(theta, thetadot, params), rtol=1e-13, atol=1e-11)
        _arm_simplified_inverse_from_trig_into(trig, thetaddot, p, out3)
        np.testing.assert_allclose(out3, _simplified_inverse(theta, thetaddot, params),
                                   rtol=1e-13, atol=1e-11)


@PRESETS
def test_one_evaluation_of_m_and_h_serves_several_torques(rng, params):
    # The closed loop evaluates M and h once per state and solves them for the held and the
    # new control; each solve must be the forward dynamics of its own torque. Tolerance as
    # for _arm_forward_into (cond(M) ≲ 1e3, torques ≲ 200 N m).
    p = params.as_array()
    out3 = np.empty(3)
    for _ in range(50):
        theta, thetadot = _random_state(rng)
        trig = _arm_trig(theta)
        inertia = _arm_inertia_from_trig(trig, p)
        bias = _arm_bias_from_trig(trig, thetadot, p)
        for torque in rng.uniform(-200.0, 200.0, (2, 3)):
            _arm_accel_into(inertia, bias, torque, out3)
            np.testing.assert_allclose(out3, _forward(theta, thetadot, torque, params),
                                       rtol=1e-10, atol=1e-10)


# --------------------------------------------------------------------------- bad input

_T = np.zeros(3)

BAD_CALLS = [
    ("M1-negative", lambda: ArmParams(M1=-1.0), ValueError, "M1 must be > 0"),
    ("M2-zero", lambda: ArmParams(M2=0.0), ValueError, "M2 must be > 0"),
    ("J-zero", lambda: ArmParams(J=0.0), ValueError, "J must be > 0"),
    ("L1-nan", lambda: ArmParams(L1=float("nan")), ValueError, "L1 must be finite"),
    ("L2-inf", lambda: ArmParams(L2=float("inf")), ValueError, "L2 must be finite"),
    ("k-negative", lambda: ArmParams(k=-1.0), ValueError, "k must be >= 0"),
    ("g-negative", lambda: ArmParams(g=-9.81), ValueError, "g must be >= 0"),
    ("J-string", lambda: ArmParams(J="0.5"), TypeError, "J must be a real number"),
    ("M1-bool", lambda: ArmParams(M1=True), TypeError, "M1"),
    ("replace-bad", lambda: NOMINAL.replace(M2=-3.0), ValueError, "M2"),
    ("params-type", lambda: arm_inertia(_T, params=NOMINAL.as_array()), TypeError, "params"),
    ("theta-shape", lambda: arm_inertia(np.zeros(2)), ValueError, "theta must have shape (3,)"),
    ("theta-2d", lambda: arm_gravity(np.zeros((1, 3))), ValueError, "theta must have shape"),
    ("theta-nan", lambda: arm_inertia([0.0, np.nan, 0.0]), ValueError, "theta must be finite"),
    ("theta-string", lambda: arm_gravity(["a", "b", "c"]), TypeError, "theta"),
    ("theta-complex", lambda: arm_inertia(np.zeros(3) + 1j), TypeError, "theta"),
    ("thetadot-inf", lambda: arm_bias(_T, [np.inf, 0, 0]), ValueError, "thetadot"),
    ("thetadot-shape", lambda: arm_coriolis(_T, np.zeros(4)), ValueError, "thetadot"),
    ("torque-shape", lambda: arm_forward_dynamics(_T, _T, np.zeros(2)), ValueError, "torque"),
    ("torque-nan", lambda: arm_forward_dynamics(_T, _T, [np.nan] * 3), ValueError, "torque"),
    ("thetaddot-shape", lambda: arm_inverse_dynamics(_T, _T, [1.0]), ValueError, "thetaddot"),
    ("thetaddot-nan", lambda: arm_simplified_inverse_dynamics(_T, [0, 0, np.nan]), ValueError,
     "thetaddot"),
    ("energy-shape", lambda: arm_energy(_T, np.zeros((3, 1))), ValueError, "thetadot"),
    ("fk-last-axis", lambda: arm_forward_kinematics(np.zeros((5, 2))), ValueError,
     "theta must have shape (..., 3)"),
    ("fk-scalar", lambda: arm_forward_kinematics(0.0), ValueError, "theta must have shape"),
    ("fk-nan", lambda: arm_forward_kinematics(np.full((2, 3), np.nan)), ValueError,
     "theta must be finite"),
]


@pytest.mark.parametrize("call, exc, fragment", [row[1:] for row in BAD_CALLS],
                         ids=[row[0] for row in BAD_CALLS])
def test_bad_input(call, exc, fragment):
    with pytest.raises(exc, match=re.escape(fragment)):
        call()
