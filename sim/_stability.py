"""Numerical check of the sign-properness conditions of Theorems 2.2/2.4 and Corollary 2.5.

The theorems ask that, uniformly over the domain D,

* ``AᵀA > 0``  (the plant is controllable through ``A``),
* ``AᵀÂ > 0``  (sign-properness: the model pushes in the right direction),
* ``ÂᵀÂ > 0``  (Theorem 2.4, the any-order scheme; Corollary 2.5 at every instant).

For a non-symmetric product ``X`` "``X > 0``" means ``vᵀXv > 0`` for all ``v ≠ 0``, i.e. the
symmetric part ``sym(X) = (X + Xᵀ)/2`` is positive definite, so the margin reported is
``λ_min(sym(X))`` over sampled states. For the arm use ``A = M`` and ``Â = M̂`` (the Ψ0 form;
the zero block of ``A = [0, M]`` acts on θ̇ and is left out), for the bioreactor ``B⁻¹`` and
``B̂⁻¹``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SignPropernessResult", "check_sign_properness", "sym_min_eigenvalue"]

_CONDITIONS = ("AtA", "AtAhat", "AhattAhat")


def sym_min_eigenvalue(X: np.ndarray) -> float:
    """λ_min((X + Xᵀ)/2) of a square matrix ``X``."""
    return float(np.linalg.eigvalsh(0.5 * (X + X.T))[0])


@dataclass
class SignPropernessResult:
    """Margins of the sign-properness conditions over sampled states.

    Attributes
    ----------
    states : ndarray of shape (n_states, state_dim)
        The sampled states ``q``.
    margins : dict of str -> ndarray of shape (n_states,)
        ``λ_min(sym(·))`` per state for ``"AtA"`` (AᵀA), ``"AtAhat"`` (AᵀÂ) and
        ``"AhattAhat"`` (ÂᵀÂ).
    minimum : dict of str -> float
        The smallest margin of each condition.
    argmin_state : dict of str -> ndarray of shape (state_dim,)
        The state where it is attained.
    fraction_positive : dict of str -> float
        Fraction of the states where the margin is > 0.
    """

    states: np.ndarray
    margins: dict
    minimum: dict
    argmin_state: dict
    fraction_positive: dict

    @property
    def holds(self) -> bool:
        """True when all three conditions hold (margin > 0) at every sampled state."""
        return all(self.minimum[c] > 0.0 for c in _CONDITIONS)

    def __repr__(self):
        parts = ", ".join(f"{c}: min {self.minimum[c]:.4g} "
                          f"({100 * self.fraction_positive[c]:.0f}% > 0)" for c in _CONDITIONS)
        return f"SignPropernessResult({parts}; holds={self.holds})"


def check_sign_properness(A, A_hat, states) -> SignPropernessResult:
    """λ_min of sym(AᵀA), sym(AᵀÂ), sym(ÂᵀÂ) over sampled states.

    Parameters
    ----------
    A, A_hat : callable q -> ndarray of shape (m, n)
        The plant's ``A(q)`` and the model's ``Â(q)`` (same shape), e.g. ``arm_inertia``
        with the true and the model parameters, or ``BioreactorPhiHat(p).A_hat``.
    states : array_like of shape (n_states, state_dim)
        Where to evaluate (a grid or random samples of the domain D).

    Returns
    -------
    SignPropernessResult
    """
    if not callable(A) or not callable(A_hat):
        raise TypeError("A and A_hat must be callables q -> matrix")
    states = np.asarray(states, dtype=float)
    if states.ndim != 2 or states.shape[0] == 0:
        raise ValueError(f"states must have shape (n_states, state_dim), got {states.shape}")
    if not np.all(np.isfinite(states)):
        raise ValueError("states must be finite")
    margins = {c: np.empty(states.shape[0]) for c in _CONDITIONS}
    for i, q in enumerate(states):
        a = np.atleast_2d(np.asarray(A(q), dtype=float))
        ah = np.atleast_2d(np.asarray(A_hat(q), dtype=float))
        if a.shape != ah.shape:
            raise ValueError(f"A and A_hat must have one shape, got {a.shape} and {ah.shape}")
        margins["AtA"][i] = sym_min_eigenvalue(a.T @ a)
        margins["AtAhat"][i] = sym_min_eigenvalue(a.T @ ah)
        margins["AhattAhat"][i] = sym_min_eigenvalue(ah.T @ ah)
    minimum = {c: float(margins[c].min()) for c in _CONDITIONS}
    argmin_state = {c: states[int(np.argmin(margins[c]))].copy() for c in _CONDITIONS}
    fraction = {c: float(np.mean(margins[c] > 0.0)) for c in _CONDITIONS}
    return SignPropernessResult(states, margins, minimum, argmin_state, fraction)
