"""Analytic inverse-dynamics estimates Φ̂ of the two plants (the :class:`PhiHat` protocol).

A deliberately wrong model is the same class with other parameters: the bioreactor with
``γ̂ = 1.1 γ`` (``BioreactorPhiHat(BioreactorParams(gamma=1.1 * 0.48))``), the nominal arm
model driving the perturbed arm (``ArmPhiHat(ArmParams.nominal())``).

Both carry the hook of the compiled closed loop: a ``kernel_name`` that
:mod:`sim._compiled_loop` knows and :meth:`params_array`. A subclass that overrides
``__call__``, ``A_hat`` or ``b_hat`` must set ``kernel_name = None`` so that it runs in the
Python loop, which calls the methods.
"""

from __future__ import annotations

import numpy as np

from sim._arm import ArmParams, arm_gravity, arm_inertia, arm_simplified_inverse_dynamics
from sim._bioreactor import (
    BioreactorParams,
    bioreactor_input_matrix,
    bioreactor_inverse_dynamics,
)

__all__ = ["ArmPhiHat", "BioreactorPhiHat"]


class BioreactorPhiHat:
    """Φ̂(c, ċ) = B̂(c)⁻¹ (ċ − f̂(c)) of Eq. 9 with parameters ``params``.

    ``Â(c) = B̂(c)⁻¹`` and ``b̂(c) = −B̂(c)⁻¹ f̂(c)``; defined for ``c1 ≠ 0``.

    Parameters
    ----------
    params : BioreactorParams
        The model's parameters (the true ones for an ideal model).
    """

    kernel_name = "bioreactor_inverse"
    state_dim = 2
    control_dim = 2

    def __init__(self, params: BioreactorParams | None = None):
        if params is None:
            params = BioreactorParams()
        if not isinstance(params, BioreactorParams):
            raise TypeError(f"params must be a BioreactorParams, got {type(params).__name__}")
        self.params = params

    def __repr__(self):
        return f"BioreactorPhiHat({self.params!r})"

    def params_array(self) -> np.ndarray:
        """``[beta, gamma, S]`` for the compiled loop."""
        return self.params.as_array()

    def A_hat(self, q) -> np.ndarray:
        """Â(c) = B̂(c)⁻¹, ndarray of shape (2, 2); ValueError on the singular line c1 = 0."""
        B = bioreactor_input_matrix(q, self.params)
        # The inverse exists where det B = -S c1 != 0; reuse the plant module's check and
        # message by evaluating the inverse dynamics once.
        bioreactor_inverse_dynamics(q, np.zeros(2), self.params)
        det = B[0, 0] * B[1, 1] - B[0, 1] * B[1, 0]
        return np.array([[B[1, 1], -B[0, 1]], [-B[1, 0], B[0, 0]]]) / det

    def b_hat(self, q) -> np.ndarray:
        """b̂(c) = Φ̂(c, 0) = −B̂(c)⁻¹ f̂(c), ndarray of shape (2,)."""
        return bioreactor_inverse_dynamics(q, np.zeros(2), self.params)

    def __call__(self, q, qdot) -> np.ndarray:
        """Φ̂(c, ċ), the control ``(u, feed)`` that the model says produces ``ċ``."""
        return bioreactor_inverse_dynamics(q, qdot, self.params)


class ArmPhiHat:
    """The arm's simplified inverse dynamics Ψ̂0(θ, θ̈) = M̂(θ) θ̈ + Ĝ(θ) (Section 3.2).

    As a :class:`PhiHat`, ``q = θ`` and the "velocity" argument is the acceleration θ̈:
    ``Â(θ) = M̂(θ)``, ``b̂(θ) = Ĝ(θ)`` (the bias forces at θ̇ = 0: gravity only).

    Parameters
    ----------
    params : ArmParams
        The model's parameters (``ArmParams.nominal()`` by default).
    """

    kernel_name = "arm_simplified_inverse"
    state_dim = 3
    control_dim = 3

    def __init__(self, params: ArmParams | None = None):
        if params is None:
            params = ArmParams.nominal()
        if not isinstance(params, ArmParams):
            raise TypeError(f"params must be an ArmParams, got {type(params).__name__}")
        self.params = params

    def __repr__(self):
        return f"ArmPhiHat({self.params!r})"

    def params_array(self) -> np.ndarray:
        """``[J, M1, M2, L1, L2, k, g]`` for the compiled loop."""
        return self.params.as_array()

    def A_hat(self, q) -> np.ndarray:
        """Â(θ) = M̂(θ), ndarray of shape (3, 3)."""
        return arm_inertia(q, self.params)

    def b_hat(self, q) -> np.ndarray:
        """b̂(θ) = Ĝ(θ), ndarray of shape (3,)."""
        return arm_gravity(q, self.params)

    def __call__(self, q, qdot) -> np.ndarray:
        """Ψ̂0(θ, θ̈), ndarray of shape (3,); ``qdot`` is the acceleration θ̈."""
        return arm_simplified_inverse_dynamics(q, qdot, self.params)
