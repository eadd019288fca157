"""The three-joint arm of Section 3.2, derived from the Lagrangian of its point masses.

Angles ``θ = (θ1, θ2, θ3)``: θ1 the base rotation about the vertical z axis, θ2 the elevation
of the upper arm above the horizontal, θ3 the *absolute* elevation of the forearm above the
horizontal. Point mass M1 at the elbow and M2 at the hand, link lengths L1, L2, base inertia J
about z, viscous joint friction k::

    elbow  p1 = (r1 cos θ1, r1 sin θ1, L1 sin θ2),               r1 = L1 cos θ2
    hand   p2 = (r2 cos θ1, r2 sin θ1, L1 sin θ2 + L2 sin θ3),   r2 = L1 cos θ2 + L2 cos θ3

The kinetic energy ``T = ½ J θ̇1² + ½ M1 |ṗ1|² + ½ M2 |ṗ2|² = ½ θ̇ᵀ M(θ) θ̇`` gives

    M11 = J + M1 L1² cos²θ2 + M2 r2²,   M22 = (M1 + M2) L1²,   M33 = M2 L2²,
    M23 = M2 L1 L2 cos(θ2 − θ3),        M12 = M13 = 0,

the potential ``V = g (M1 + M2) L1 sin θ2 + g M2 L2 sin θ3`` gives the gravity torques
``G = ∂V/∂θ = (0, (M1 + M2) g L1 cos θ2, M2 g L2 cos θ3)``, and the Christoffel symbols of M
give the Coriolis and centrifugal torques, with ``b3 = M2 L1 L2 sin(θ3 − θ2)`` and
``q = L1 sin θ2 (M1 L1 cos θ2 + M2 r2)``, ``s = M2 L2 sin θ3 r2``::

    C1 = −2 θ̇1 (q θ̇2 + s θ̇3),   C2 = q θ̇1² − b3 θ̇3²,   C3 = s θ̇1² + b3 θ̇2².

The equation of motion is ``u = M(θ) θ̈ + C(θ, θ̇) + G(θ) + k θ̇`` (friction dissipates).
The Appendix of the paper prints a model that is not of this form (see REFERENCE §3):
its coupling ``sin(θ2 + θ3)`` and the missing factor 2 on ``M2 L1 L2 cos θ2 cos θ3`` in a1
break the energy identity; its b3 and gravity magnitudes agree with the model here.

Public functions validate their arguments and compute with NumPy; the ``_arm_*_into`` numba
kernels are their trusting, allocation-free twins, with ``p = params.as_array() =
[J, M1, M2, L1, L2, k, g]``. They are built on ``_arm_trig`` and the ``_arm_*_from_trig``
kernels (one formula per quantity), which the compiled closed loop calls directly to evaluate
the sines and cosines, M and h once per state.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from sim._checks import as_real_array, as_vector
from sim._jit import njit

__all__ = [
    "ArmParams",
    "arm_bias",
    "arm_coriolis",
    "arm_energy",
    "arm_forward_dynamics",
    "arm_forward_kinematics",
    "arm_gravity",
    "arm_inertia",
    "arm_inverse_dynamics",
    "arm_simplified_inverse_dynamics",
]

# Fields that must be strictly positive; the rest (k, g) may be zero (a frictionless or
# weightless arm is a useful test case) but not negative.
_POSITIVE = ("J", "M1", "M2", "L1", "L2")


@dataclass(frozen=True)
class ArmParams:
    """Physical parameters of the three-joint arm (Section 3.2).

    Parameters
    ----------
    J : float
        Inertia of the base about the vertical axis, kg m² (> 0).
    M1, M2 : float
        Point masses at the elbow and at the hand, kg (> 0).
    L1, L2 : float
        Lengths of the upper arm and the forearm, m (> 0).
    k : float
        Viscous friction coefficient of every joint, kg m²/s (≥ 0).
    g : float
        Gravitational acceleration, m/s² (≥ 0).
    """

    J: float = 0.5
    M1: float = 10.0
    M2: float = 10.0
    L1: float = 0.6
    L2: float = 0.8
    k: float = 20.0
    g: float = 9.81

    def __post_init__(self):
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer,
                                                                 np.floating)):
                raise TypeError(f"{field.name} must be a real number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{field.name} must be finite, got {value!r}")
            if field.name in _POSITIVE and value <= 0:
                raise ValueError(f"{field.name} must be > 0, got {value!r}")
            if value < 0:
                raise ValueError(f"{field.name} must be >= 0, got {value!r}")
            object.__setattr__(self, field.name, float(value))

    @classmethod
    def nominal(cls) -> ArmParams:
        """The arm of Section 3.2: J = 0.5, M1 = M2 = 10, L1 = 0.6, L2 = 0.8, k = 20."""
        return cls()

    @classmethod
    def perturbed(cls) -> ArmParams:
        """The perturbed arm of Section 3.2: M1 = M2 = 20, J = 0.75, k = 30."""
        return cls(J=0.75, M1=20.0, M2=20.0, k=30.0)

    def as_array(self) -> np.ndarray:
        """``[J, M1, M2, L1, L2, k, g]`` as a float64 ndarray of shape (7,), the kernels' ``p``."""
        return np.array([self.J, self.M1, self.M2, self.L1, self.L2, self.k, self.g],
                        dtype=np.float64)

    def replace(self, **changes) -> ArmParams:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


# ---------------------------------------------------------------------------------------
# validation (the front door)


def _check_params(params) -> ArmParams:
    if not isinstance(params, ArmParams):
        raise TypeError(f"params must be an ArmParams, got {type(params).__name__}")
    return params


def _as_joint_vector(x, name: str) -> np.ndarray:
    """``x`` as a finite float64 vector of shape (3,), or a clear error naming ``name``."""
    return as_vector(x, name, 3)


# ---------------------------------------------------------------------------------------
# NumPy core (trusting, obviously correct; the kernels' twins)


def _inertia(theta, P: ArmParams) -> np.ndarray:
    _, th2, th3 = theta
    r2 = P.L1 * np.cos(th2) + P.L2 * np.cos(th3)
    m23 = P.M2 * P.L1 * P.L2 * np.cos(th2 - th3)
    return np.array([
        [P.J + P.M1 * (P.L1 * np.cos(th2)) ** 2 + P.M2 * r2**2, 0.0, 0.0],
        [0.0, (P.M1 + P.M2) * P.L1**2, m23],
        [0.0, m23, P.M2 * P.L2**2],
    ])


def _coriolis(theta, thetadot, P: ArmParams) -> np.ndarray:
    _, th2, th3 = theta
    w1, w2, w3 = thetadot
    r2 = P.L1 * np.cos(th2) + P.L2 * np.cos(th3)
    q = P.L1 * np.sin(th2) * (P.M1 * P.L1 * np.cos(th2) + P.M2 * r2)  # −½ ∂M11/∂θ2
    s = P.M2 * P.L2 * np.sin(th3) * r2  # −½ ∂M11/∂θ3
    b3 = P.M2 * P.L1 * P.L2 * np.sin(th3 - th2)
    return np.array([
        -2.0 * w1 * (q * w2 + s * w3),
        q * w1**2 - b3 * w3**2,
        s * w1**2 + b3 * w2**2,
    ])


def _gravity(theta, P: ArmParams) -> np.ndarray:
    _, th2, th3 = theta
    return np.array([0.0, (P.M1 + P.M2) * P.g * P.L1 * np.cos(th2),
                     P.M2 * P.g * P.L2 * np.cos(th3)])


def _bias(theta, thetadot, P: ArmParams) -> np.ndarray:
    return _coriolis(theta, thetadot, P) + _gravity(theta, P) + P.k * np.asarray(thetadot)


def _forward(theta, thetadot, torque, P: ArmParams) -> np.ndarray:
    return np.linalg.solve(_inertia(theta, P), torque - _bias(theta, thetadot, P))


def _inverse(theta, thetadot, thetaddot, P: ArmParams) -> np.ndarray:
    return _inertia(theta, P) @ thetaddot + _bias(theta, thetadot, P)


def _simplified_inverse(theta, thetaddot, P: ArmParams) -> np.ndarray:
    return _inertia(theta, P) @ thetaddot + _gravity(theta, P)


def _energy(theta, thetadot, P: ArmParams) -> float:
    kinetic = 0.5 * thetadot @ _inertia(theta, P) @ thetadot
    _, th2, th3 = theta
    potential = P.g * ((P.M1 + P.M2) * P.L1 * np.sin(th2) + P.M2 * P.L2 * np.sin(th3))
    return float(kinetic + potential)


def _forward_kinematics(theta, P: ArmParams):
    th1, th2, th3 = theta[..., 0], theta[..., 1], theta[..., 2]
    c1, s1 = np.cos(th1), np.sin(th1)
    r1 = P.L1 * np.cos(th2)
    z1 = P.L1 * np.sin(th2)
    r2 = r1 + P.L2 * np.cos(th3)
    z2 = z1 + P.L2 * np.sin(th3)
    elbow = np.stack([r1 * c1, r1 * s1, z1], axis=-1)
    hand = np.stack([r2 * c1, r2 * s1, z2], axis=-1)
    return elbow, hand


# ---------------------------------------------------------------------------------------
# numba kernels (trusting, allocation-free; p = [J, M1, M2, L1, L2, k, g])
#
# M, C and G depend on θ only through (cos θ2, sin θ2, cos θ3, sin θ3) (θ1 is cyclic). The
# ``*_from_trig`` kernels hold the one formula of each quantity and take that tuple, so a
# caller that needs several quantities at one θ (the closed loop: the plant's M and h, the
# model's M̂) pays for the trigonometry once; the ``*_into`` kernels of θ are built on them.
# They return tuples of scalars (no allocation): M as its nonzero entries
# ``(M11, M22, M23, M33)`` (M = diag(M11, [[M22, M23], [M23, M33]])), G and h as 3-tuples.


@njit
def _arm_trig(theta):
    """``(cos θ2, sin θ2, cos θ3, sin θ3)``, the trigonometry every arm kernel needs."""
    return math.cos(theta[1]), math.sin(theta[1]), math.cos(theta[2]), math.sin(theta[2])


@njit
def _arm_inertia_from_trig(trig, p):
    """The nonzero entries ``(M11, M22, M23, M33)`` of M(θ), θ given by ``_arm_trig(θ)``."""
    J, M1, M2, L1, L2 = p[0], p[1], p[2], p[3], p[4]
    c2, s2, c3, s3 = trig
    r1 = L1 * c2
    r2 = r1 + L2 * c3
    m23 = M2 * L1 * L2 * (c2 * c3 + s2 * s3)  # cos(θ2 − θ3) from the sines and cosines we have
    return J + M1 * r1 * r1 + M2 * r2 * r2, (M1 + M2) * L1 * L1, m23, M2 * L2 * L2


@njit
def _arm_gravity_from_trig(trig, p):
    """G(θ) = (0, (M1 + M2) g L1 cos θ2, M2 g L2 cos θ3) as a 3-tuple."""
    M1, M2, L1, L2, g = p[1], p[2], p[3], p[4], p[6]
    c2, _, c3, _ = trig
    return 0.0, (M1 + M2) * g * L1 * c2, M2 * g * L2 * c3


@njit
def _arm_bias_from_trig(trig, thetadot, p):
    """h(θ, θ̇) = C(θ, θ̇) + G(θ) + k θ̇ as a 3-tuple."""
    M1, M2, L1, L2, k = p[1], p[2], p[3], p[4], p[5]
    c2, s2, c3, s3 = trig
    w1 = thetadot[0]
    w2 = thetadot[1]
    w3 = thetadot[2]
    r1 = L1 * c2
    r2 = r1 + L2 * c3
    b3 = M2 * L1 * L2 * (s3 * c2 - c3 * s2)  # M2 L1 L2 sin(θ3 − θ2)
    q = L1 * s2 * (M1 * r1 + M2 * r2)  # −½ ∂M11/∂θ2
    s = M2 * L2 * s3 * r2  # −½ ∂M11/∂θ3
    _, g2, g3 = _arm_gravity_from_trig(trig, p)
    return (-2.0 * w1 * (q * w2 + s * w3) + k * w1,
            q * w1 * w1 - b3 * w3 * w3 + g2 + k * w2,
            s * w1 * w1 + b3 * w2 * w2 + g3 + k * w3)


@njit
def _arm_accel_into(inertia, bias, torque, out3):
    """θ̈ = M⁻¹(u − h) into ``out3`` from M's entries and h already evaluated at (θ, θ̇).

    One evaluation of M and h serves any number of torques (the closed loop solves for the
    held and the new control at the same state). θ̈1 is a division and the 2×2 block is
    solved by Cramer's rule with det = M22 M33 − M23² = M2 L1² L2² (M1 + M2 sin²(θ2 − θ3)) > 0.
    """
    m11, m22, m23, m33 = inertia
    h1, h2, h3 = bias
    r1 = torque[0] - h1
    r2 = torque[1] - h2
    r3 = torque[2] - h3
    inv_det = 1.0 / (m22 * m33 - m23 * m23)
    out3[0] = r1 / m11
    out3[1] = (m33 * r2 - m23 * r3) * inv_det
    out3[2] = (m22 * r3 - m23 * r2) * inv_det


@njit
def _arm_simplified_inverse_from_trig_into(trig, thetaddot, p, out3):
    """Ψ0(θ, θ̈) = M(θ)θ̈ + G(θ) into ``out3`` (shape (3,)), θ given by ``_arm_trig(θ)``."""
    m11, m22, m23, m33 = _arm_inertia_from_trig(trig, p)
    _, g2, g3 = _arm_gravity_from_trig(trig, p)
    a1 = thetaddot[0]
    a2 = thetaddot[1]
    a3 = thetaddot[2]
    out3[0] = m11 * a1
    out3[1] = m22 * a2 + m23 * a3 + g2
    out3[2] = m23 * a2 + m33 * a3 + g3


@njit
def _arm_inertia_into(theta, p, out33):
    """M(θ) into ``out33`` (shape (3, 3)); twin of :func:`arm_inertia`."""
    m11, m22, m23, m33 = _arm_inertia_from_trig(_arm_trig(theta), p)
    out33[0, 0] = m11
    out33[0, 1] = 0.0
    out33[0, 2] = 0.0
    out33[1, 0] = 0.0
    out33[1, 1] = m22
    out33[1, 2] = m23
    out33[2, 0] = 0.0
    out33[2, 1] = m23
    out33[2, 2] = m33


@njit
def _arm_gravity_into(theta, p, out3):
    """G(θ) into ``out3`` (shape (3,)); twin of :func:`arm_gravity`."""
    out3[0], out3[1], out3[2] = _arm_gravity_from_trig(_arm_trig(theta), p)


@njit
def _arm_bias_into(theta, thetadot, p, out3):
    """h(θ, θ̇) = C + G + kθ̇ into ``out3`` (shape (3,)); twin of :func:`arm_bias`."""
    out3[0], out3[1], out3[2] = _arm_bias_from_trig(_arm_trig(theta), thetadot, p)


@njit
def _arm_forward_into(theta, thetadot, torque, p, out3):
    """θ̈ = M⁻¹(u − h) into ``out3`` (shape (3,)); twin of :func:`arm_forward_dynamics`."""
    trig = _arm_trig(theta)
    _arm_accel_into(_arm_inertia_from_trig(trig, p), _arm_bias_from_trig(trig, thetadot, p),
                    torque, out3)


@njit
def _arm_simplified_inverse_into(theta, thetaddot, p, out3):
    """Ψ0(θ, θ̈) = M(θ)θ̈ + G(θ) into ``out3`` (shape (3,)); twin of
    :func:`arm_simplified_inverse_dynamics`."""
    _arm_simplified_inverse_from_trig_into(_arm_trig(theta), thetaddot, p, out3)


# ---------------------------------------------------------------------------------------
# public front door


def arm_inertia(theta, params: ArmParams = ArmParams()) -> np.ndarray:
    """The inertia matrix M(θ), symmetric positive definite.

    Parameters
    ----------
    theta : array_like of shape (3,)
        Joint angles (θ1 base, θ2 upper-arm elevation, θ3 absolute forearm elevation), rad.
    params : ArmParams

    Returns
    -------
    ndarray of shape (3, 3)
    """
    params = _check_params(params)
    return _inertia(_as_joint_vector(theta, "theta"), params)


def arm_coriolis(theta, thetadot, params: ArmParams = ArmParams()) -> np.ndarray:
    """Coriolis and centrifugal torques C(θ, θ̇) (quadratic in θ̇; no gravity, no friction).

    Parameters
    ----------
    theta, thetadot : array_like of shape (3,)
        Joint angles (rad) and angular velocities (rad/s).
    params : ArmParams

    Returns
    -------
    ndarray of shape (3,)
    """
    params = _check_params(params)
    return _coriolis(_as_joint_vector(theta, "theta"), _as_joint_vector(thetadot, "thetadot"),
                     params)


def arm_gravity(theta, params: ArmParams = ArmParams()) -> np.ndarray:
    """Gravity torques G(θ) = ∂V/∂θ = (0, (M1 + M2) g L1 cos θ2, M2 g L2 cos θ3), shape (3,)."""
    params = _check_params(params)
    return _gravity(_as_joint_vector(theta, "theta"), params)


def arm_bias(theta, thetadot, params: ArmParams = ArmParams()) -> np.ndarray:
    """The bias torques h(θ, θ̇) = C(θ, θ̇) + G(θ) + k θ̇, ndarray of shape (3,)."""
    params = _check_params(params)
    return _bias(_as_joint_vector(theta, "theta"), _as_joint_vector(thetadot, "thetadot"),
                 params)


def arm_forward_dynamics(theta, thetadot, torque, params: ArmParams = ArmParams()) -> np.ndarray:
    """The joint accelerations θ̈ = M(θ)⁻¹ (u − h(θ, θ̇)).

    Parameters
    ----------
    theta, thetadot : array_like of shape (3,)
        Joint angles (rad) and angular velocities (rad/s).
    torque : array_like of shape (3,)
        Joint torques u, N m.
    params : ArmParams

    Returns
    -------
    ndarray of shape (3,)
        θ̈, rad/s².
    """
    params = _check_params(params)
    return _forward(_as_joint_vector(theta, "theta"), _as_joint_vector(thetadot, "thetadot"),
                    _as_joint_vector(torque, "torque"), params)


def arm_inverse_dynamics(theta, thetadot, thetaddot,
                         params: ArmParams = ArmParams()) -> np.ndarray:
    """The inverse dynamics Ψ(θ, θ̇, θ̈) = M(θ) θ̈ + h(θ, θ̇): the torque that gives θ̈.

    Parameters
    ----------
    theta, thetadot, thetaddot : array_like of shape (3,)
        Joint angles, velocities and accelerations.
    params : ArmParams

    Returns
    -------
    ndarray of shape (3,)
        Torques u, N m.
    """
    params = _check_params(params)
    return _inverse(_as_joint_vector(theta, "theta"), _as_joint_vector(thetadot, "thetadot"),
                    _as_joint_vector(thetaddot, "thetaddot"), params)


def arm_simplified_inverse_dynamics(theta, thetaddot,
                                    params: ArmParams = ArmParams()) -> np.ndarray:
    """The simplified inverse dynamics Ψ0(θ, θ̈) = M(θ) θ̈ + V(θ, 0) = M(θ) θ̈ + G(θ).

    It drops the velocity-dependent terms (Coriolis, centrifugal, friction), so only the
    configuration space has to be represented (Section 3.2 of the paper).

    Parameters
    ----------
    theta, thetaddot : array_like of shape (3,)
        Joint angles and accelerations.
    params : ArmParams

    Returns
    -------
    ndarray of shape (3,)
        Torques, N m.
    """
    params = _check_params(params)
    return _simplified_inverse(_as_joint_vector(theta, "theta"),
                               _as_joint_vector(thetaddot, "thetaddot"), params)


def arm_energy(theta, thetadot, params: ArmParams = ArmParams()) -> float:
    """Total mechanical energy ½ θ̇ᵀ M(θ) θ̇ + V(θ), J; V is zero with both links horizontal.

    Parameters
    ----------
    theta, thetadot : array_like of shape (3,)
    params : ArmParams

    Returns
    -------
    float
    """
    params = _check_params(params)
    return _energy(_as_joint_vector(theta, "theta"), _as_joint_vector(thetadot, "thetadot"),
                   params)


def arm_forward_kinematics(theta, params: ArmParams = ArmParams()):
    """Cartesian positions of the elbow and the hand, vectorised over leading axes.

    Parameters
    ----------
    theta : array_like of shape (..., 3)
        Joint angles; any number of leading (batch) axes.
    params : ArmParams

    Returns
    -------
    elbow, hand : ndarray of shape (..., 3)
        Positions ``(x, y, z)`` in m, the base joint at the origin and z pointing up.
    """
    params = _check_params(params)
    theta = as_real_array(theta, "theta")
    if theta.ndim < 1 or theta.shape[-1] != 3:
        raise ValueError(f"theta must have shape (..., 3), got {theta.shape}")
    return _forward_kinematics(theta, params)
