"""The continuous stirred-tank bioreactor of Section 3.1 (Eq. 9), as pure dynamics.

State ``c = (c1, c2)`` (cell mass and substrate concentration, dimensionless), controls
``control = (u, feed)``: ``u`` the flow rate and ``feed`` the substrate feed flow (the paper
calls it ``v``; here ``v`` is reserved for the speed field of the SDS controller)::

    ċ1 = −c1 (u + feed) + c1 (1 − c2) exp(c2/γ)
    ċ2 = −c2 (u + feed) + S feed + c1 (1 − c2) exp(c2/γ) (1 + β)/(1 + β − c2)

The plant is affine in the controls, ``ċ = f(c) + B(c) control`` with
``B(c) = [[−c1, −c1], [−c2, S − c2]]`` and ``det B = −S c1``, so the inverse dynamics
``Φ(c, ċ) = B(c)⁻¹ (ċ − f(c))`` exists exactly where ``c1 ≠ 0``.

Public functions validate their arguments and compute with NumPy; the ``_*_into`` numba
kernels are their trusting, allocation-free twins that the compiled closed loop calls with
``p = params.as_array()``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from sim._checks import as_vector
from sim._jit import njit

__all__ = [
    "BioreactorParams",
    "bioreactor_drift",
    "bioreactor_equilibrium",
    "bioreactor_equilibrium_control",
    "bioreactor_input_matrix",
    "bioreactor_inverse_dynamics",
    "bioreactor_jacobian",
    "bioreactor_rhs",
]

# |c1| below this is treated as the singular washout line c1 = 0 of B(c). The states of
# interest have c1 ~ 0.1; at c1 = 1e-12 the inverse would amplify errors by 1e12, past any
# use a controller could make of it.
_C1_SINGULAR = 1e-12
# (1 + β − c2) below this is the pole of the growth term's substrate factor.
_POLE_MARGIN = 1e-12


@dataclass(frozen=True)
class BioreactorParams:
    """Physical parameters of Eq. 9.

    Parameters
    ----------
    beta : float
        β > 0, the substrate-inhibition constant (paper: 0.02).
    gamma : float
        γ > 0, the growth-rate constant of ``exp(c2/γ)`` (paper: 0.48).
    S : float
        S > 0, the substrate concentration of the feed (paper: 1).
    """

    beta: float = 0.02
    gamma: float = 0.48
    S: float = 1.0

    def __post_init__(self):
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer,
                                                                 np.floating)):
                raise TypeError(f"{field.name} must be a real number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{field.name} must be finite, got {value!r}")
            if value <= 0:
                raise ValueError(f"{field.name} must be > 0, got {value!r}")
            # Store plain floats so equality, hashing and as_array are uniform.
            object.__setattr__(self, field.name, float(value))

    def as_array(self) -> np.ndarray:
        """``[beta, gamma, S]`` as a float64 ndarray of shape (3,), the kernels' ``p``."""
        return np.array([self.beta, self.gamma, self.S], dtype=np.float64)

    def replace(self, **changes) -> BioreactorParams:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


# ---------------------------------------------------------------------------------------
# validation (the front door)


def _check_params(params) -> BioreactorParams:
    if not isinstance(params, BioreactorParams):
        raise TypeError(f"params must be a BioreactorParams, got {type(params).__name__}")
    return params


def _check_state(c, params: BioreactorParams) -> np.ndarray:
    c = as_vector(c, "c", 2)
    if abs(1.0 + params.beta - c[1]) < _POLE_MARGIN:
        raise ValueError(
            f"c is on the pole c2 = 1 + beta = {1.0 + params.beta} of Eq. 9, got c = {c}"
        )
    return c


# ---------------------------------------------------------------------------------------
# NumPy core (trusting)


def _growth(c2: float, beta: float, gamma: float):
    """g(c2) = (1 − c2) exp(c2/γ) and h(c2) = (1 + β)/(1 + β − c2) with their derivatives."""
    e = math.exp(c2 / gamma)
    g = (1.0 - c2) * e
    dg = e * ((1.0 - c2) / gamma - 1.0)
    h = (1.0 + beta) / (1.0 + beta - c2)
    dh = h / (1.0 + beta - c2)
    return g, dg, h, dh


def _drift(c: np.ndarray, params: BioreactorParams) -> np.ndarray:
    g, _, h, _ = _growth(c[1], params.beta, params.gamma)
    growth = c[0] * g
    return np.array([growth, growth * h])


def _input_matrix(c: np.ndarray, params: BioreactorParams) -> np.ndarray:
    return np.array([[-c[0], -c[0]], [-c[1], params.S - c[1]]])


def _rhs(c, control, params):
    return _drift(c, params) + _input_matrix(c, params) @ control


def _inverse(c, cdot, params):
    # B⁻¹ = (1/det) [[S − c2, c1], [c2, −c1]] with det = −S c1, written out so the only
    # division is by S c1 (checked non-zero by the caller).
    r = cdot - _drift(c, params)
    sc1 = params.S * c[0]
    return np.array([
        -((params.S - c[1]) * r[0] + c[0] * r[1]) / sc1,
        (c[0] * r[1] - c[1] * r[0]) / sc1,
    ])


def _jacobian(c, control, params):
    g, dg, h, dh = _growth(c[1], params.beta, params.gamma)
    dilution = control[0] + control[1]
    return np.array([
        [g - dilution, c[0] * dg],
        [g * h, c[0] * (dg * h + g * dh) - dilution],
    ])


# ---------------------------------------------------------------------------------------
# numba kernels (trusting, allocation-free; p = [beta, gamma, S])


@njit
def _bioreactor_rhs_into(c, control, p, out):
    """ċ = f(c) + B(c) control into ``out`` (shape (2,)); twin of :func:`bioreactor_rhs`."""
    beta = p[0]
    gamma = p[1]
    S = p[2]
    c1 = c[0]
    c2 = c[1]
    dilution = control[0] + control[1]
    growth = c1 * (1.0 - c2) * math.exp(c2 / gamma)
    out[0] = growth - c1 * dilution
    out[1] = growth * (1.0 + beta) / (1.0 + beta - c2) - c2 * dilution + S * control[1]


@njit
def _bioreactor_inverse_into(c, cdot, p, out):
    """Φ(c, ċ) = B(c)⁻¹(ċ − f(c)) into ``out`` (shape (2,)); assumes c1 ≠ 0."""
    beta = p[0]
    gamma = p[1]
    S = p[2]
    c1 = c[0]
    c2 = c[1]
    growth = c1 * (1.0 - c2) * math.exp(c2 / gamma)
    r1 = cdot[0] - growth
    r2 = cdot[1] - growth * (1.0 + beta) / (1.0 + beta - c2)
    sc1 = S * c1
    out[0] = -((S - c2) * r1 + c1 * r2) / sc1
    out[1] = (c1 * r2 - c2 * r1) / sc1


# ---------------------------------------------------------------------------------------
# public front door


def bioreactor_drift(c, params: BioreactorParams = BioreactorParams()) -> np.ndarray:
    """The uncontrolled part f(c) of ``ċ = f(c) + B(c) control``.

    Parameters
    ----------
    c : array_like of shape (2,)
        State ``(c1, c2)``.
    params : BioreactorParams

    Returns
    -------
    ndarray of shape (2,)
        ``f(c) = c1 (1 − c2) exp(c2/γ) · (1, (1 + β)/(1 + β − c2))``.
    """
    params = _check_params(params)
    return _drift(_check_state(c, params), params)


def bioreactor_input_matrix(c, params: BioreactorParams = BioreactorParams()) -> np.ndarray:
    """The control matrix ``B(c) = [[−c1, −c1], [−c2, S − c2]]``, ndarray of shape (2, 2)."""
    params = _check_params(params)
    return _input_matrix(_check_state(c, params), params)


def bioreactor_rhs(c, control, params: BioreactorParams = BioreactorParams()) -> np.ndarray:
    """The right-hand side of Eq. 9, ``ċ = f(c) + B(c) control``.

    Parameters
    ----------
    c : array_like of shape (2,)
        State ``(c1, c2)``.
    control : array_like of shape (2,)
        ``(u, feed)``: flow rate and substrate feed flow (the paper's ``(u, v)``).
    params : BioreactorParams

    Returns
    -------
    ndarray of shape (2,)
        ``ċ``.
    """
    params = _check_params(params)
    c = _check_state(c, params)
    control = as_vector(control, "control", 2)
    return _rhs(c, control, params)


def bioreactor_inverse_dynamics(c, cdot,
                                params: BioreactorParams = BioreactorParams()) -> np.ndarray:
    """The inverse dynamics Φ(c, ċ) = B(c)⁻¹ (ċ − f(c)): the control that produces ``ċ``.

    Parameters
    ----------
    c : array_like of shape (2,)
        State; ``c1`` must be non-zero (``det B = −S c1``).
    cdot : array_like of shape (2,)
        Desired time derivative ċ of the state.
    params : BioreactorParams

    Returns
    -------
    ndarray of shape (2,)
        ``(u, feed)``.

    Raises
    ------
    ValueError
        If ``c1`` is (numerically) zero, where B(c) is singular.
    """
    params = _check_params(params)
    c = _check_state(c, params)
    cdot = as_vector(cdot, "cdot", 2)
    if abs(c[0]) < _C1_SINGULAR:
        raise ValueError(
            f"c is on the singular line c1 = 0 of B(c) (det B = -S c1), got c = {c}; "
            "the inverse dynamics does not exist there"
        )
    return _inverse(c, cdot, params)


def bioreactor_equilibrium_control(c,
                                   params: BioreactorParams = BioreactorParams()) -> np.ndarray:
    """The constant control that makes ``c`` an equilibrium, Φ(c, 0), shape (2,)."""
    return bioreactor_inverse_dynamics(c, np.zeros(2), params)


def bioreactor_equilibrium(control,
                           params: BioreactorParams = BioreactorParams()) -> np.ndarray:
    """The non-trivial (``c1 > 0``) equilibrium of Eq. 9 under a constant control.

    With ``D = u + feed`` and ``g(c2) = (1 − c2) exp(c2/γ)``, ``ċ1 = 0`` with ``c1 > 0`` gives
    ``g(c2) = D``; then ``ċ2 = 0`` gives ``c1 = (c2 − S feed/D)(1 + β − c2)/(1 + β)``.
    ``g`` rises from ``g(0) = 1`` to its maximum at ``c2 = 1 − γ`` and falls to ``g(1) = 0``,
    so for ``1 < D < g(1 − γ)`` there are two roots; the one on the falling branch
    ``c2 > 1 − γ`` is returned (it holds all the set points of the paper, and for ``D < 1``
    it is the only one).

    Parameters
    ----------
    control : array_like of shape (2,)
        Constant ``(u, feed)``.
    params : BioreactorParams

    Returns
    -------
    ndarray of shape (2,)
        ``(c1, c2)`` with ``c1 > 0`` and ``0 < c2 < 1``.

    Raises
    ------
    ValueError
        If no such equilibrium exists for this control.
    """
    params = _check_params(params)
    control = as_vector(control, "control", 2)
    u, feed = control
    dilution = u + feed
    beta, gamma, S = params.beta, params.gamma, params.S
    lower = max(0.0, 1.0 - gamma)
    g_max = (1.0 - lower) * math.exp(lower / gamma)
    if not 0.0 < dilution < g_max:
        raise ValueError(
            f"control gives u + feed = {dilution:.6g}; a non-trivial equilibrium with "
            f"0 < c2 < 1 needs 0 < u + feed < {g_max:.6g}"
        )

    def residual(c2):
        return (1.0 - c2) * math.exp(c2 / gamma) - dilution

    c2 = brentq(residual, lower, 1.0, xtol=1e-15, rtol=4 * np.finfo(float).eps)
    c1 = (c2 - S * feed / dilution) * (1.0 + beta - c2) / (1.0 + beta)
    if not c1 > 0.0:
        raise ValueError(
            f"control = {control} has no equilibrium with c1 > 0 (the feed S*feed/(u+feed) "
            f"= {S * feed / dilution:.6g} exceeds the substrate c2 = {c2:.6g}); "
            "only washout c1 = 0 remains"
        )
    return np.array([c1, c2])


def bioreactor_jacobian(c, control,
                        params: BioreactorParams = BioreactorParams()) -> np.ndarray:
    """The analytic Jacobian ∂ċ/∂c of Eq. 9 at ``(c, control)``, ndarray of shape (2, 2)."""
    params = _check_params(params)
    c = _check_state(c, params)
    control = as_vector(control, "control", 2)
    return _jacobian(c, control, params)
