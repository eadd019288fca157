"""The seam between controllers and inverse-dynamics estimates.

Every SDS controller talks to its model of the plant only through :class:`PhiHat`:
an estimate of the inverse dynamics that is linear in the velocity,

    Φ̂(q, q̇) = Â(q) q̇ + b̂(q),

as Theorems 2.2-2.4 of the paper require. An analytic model (the bioreactor's
``B(c)⁻¹(ċ − f(c))``, the arm's simplified inverse dynamics ``Ψ̂0(θ, θ̈) = M̂(θ)θ̈ + V̂(θ, 0)``)
and a learned one (the PDA map of :mod:`pda_net`) both satisfy it.

For the arm the "state" argument of Ψ̂0 is the configuration θ and the "velocity" argument
is the acceleration θ̈, so ``A_hat(θ) = M̂(θ)`` and ``b_hat(θ) = V̂(θ, 0)`` (gravity).

Optional hooks (not part of the protocol; the closed loop looks for them):

* ``kernel_name`` and ``params_array()``: an analytic model that the compiled loop
  (:mod:`sim._compiled_loop`) can evaluate in numba; :class:`sim.BioreactorPhiHat` and
  :class:`sim.ArmPhiHat` have them. Anything else runs in the Python loop, which only calls
  ``__call__`` (the controllers never need ``A_hat``/``b_hat``; the stability check does).
* ``observe(q, qdot_measured, control_held)``: called by the Python loop at every control tick
  after the first, for a model that learns on-line (Corollary 2.5; see
  :class:`sim.AdaptivePhiHat`).
"""

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class PhiHat(Protocol):
    """An inverse-dynamics estimate ``Φ̂(q, q̇) = Â(q) q̇ + b̂(q)``.

    Attributes
    ----------
    state_dim : int
        Dimension ``n`` of ``q`` (and of ``q̇``).
    control_dim : int
        Dimension ``m`` of the control ``u``.
    """

    state_dim: int
    control_dim: int

    def A_hat(self, q: np.ndarray) -> np.ndarray:
        """Â(q), ndarray of shape (control_dim, state_dim)."""

    def b_hat(self, q: np.ndarray) -> np.ndarray:
        """b̂(q), ndarray of shape (control_dim,)."""

    def __call__(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """Φ̂(q, q̇) = Â(q) q̇ + b̂(q), ndarray of shape (control_dim,)."""
