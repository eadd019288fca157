"""On-line adaptation of Φ̂ inside the SDS loop (Corollary 2.5).

Corollary 2.5: the any-order SDS loop stays stable while Φ̂ changes in time, by *any* rule,
as long as ``AᵀÂ(t)`` and ``Â(t)ᵀÂ(t)`` stay uniformly positive definite and ``Â(t)`` bounded.
:class:`AdaptivePhiHat` is one such rule, deliberately simple:

    Φ̂_t(q, q̇) = Φ̂_0(q, q̇) + K_t q̇ + W_t φ(q),     φ(q) = (1, q),

so ``Â_t(q) = Â_0(q) + K_t`` and ``b̂_t(q) = b̂_0(q) + W_t φ(q)``. At each control tick the
Python loop calls :meth:`AdaptivePhiHat.observe` with ``(q, q̇_meas, u_held)``: the control
held during the last period produced the measured q̇, so ``r = u_held − Φ̂_t(q, q̇_meas)`` is
the model's error at that point, and the parameters take a normalised-LMS step
``[K W] += η r zᵀ / (ε + zᵀz)`` with ``z = (q̇, φ(q))``.

To keep the conditions of the corollary *uniformly* over the domain, an update of ``K`` is
accepted only if, at every sampled domain state, ``λ_min(sym(AᵀÂ_t))`` and
``λ_min(Â_tᵀÂ_t)`` stay above ``margin_fraction`` times their values for the base model;
otherwise the step is halved (up to four times) and, failing that, ``K`` is kept. This is a
projection onto a set where the conditions hold by construction (the "projection method" the
paper mentions). Because ``K`` does not depend on ``q``, the check is one stacked eigenvalue
computation over the samples. Without ``domain_states`` only ``b̂`` adapts, which needs no
condition at all (in the any-order scheme it even cancels).

The margins at the current state are recorded at every tick (:attr:`AdaptivePhiHat.history_`).
"""

from __future__ import annotations

import numpy as np

from sim._checks import as_real
from sim._protocol import PhiHat
from sim._stability import sym_min_eigenvalue

__all__ = ["AdaptivePhiHat"]

_EPS = 1e-12  # regulariser of the normalised LMS step (z is never near 0: it contains 1)


class AdaptivePhiHat:
    """A :class:`PhiHat` that corrects a base model on-line by normalised LMS.

    Parameters
    ----------
    base : PhiHat
        The starting model Φ̂_0 (e.g. ``BioreactorPhiHat`` with γ̂ = 1.1γ).
    learning_rate : float, default 0.05
        η in (0, 2) (the stable range of normalised LMS).
    A : callable q -> ndarray of shape (control_dim, state_dim), optional
        The plant's true ``A(q)``, used only to size the projection of ``K`` and to record the
        ``AᵀÂ`` margin (a simulation can know it; a real plant would use a bound).
    domain_states : array_like of shape (n, state_dim), optional
        Samples of the domain D over which the conditions must hold; without them ``K`` stays 0.
    margin_fraction : float, default 0.5
        The adapted model must keep at least this fraction in (0, 1) of the base model's
        margins over ``domain_states``.

    Attributes
    ----------
    K_ : ndarray of shape (control_dim, state_dim)
        Correction of Â.
    W_ : ndarray of shape (control_dim, 1 + state_dim)
        Correction of b̂ (coefficients of φ(q) = (1, q)).
    floors_ : (float, float) or None
        The lower bounds kept on ``min_D λ_min(sym(AᵀÂ_t))`` (inf without ``A``) and
        ``min_D λ_min(Â_tᵀÂ_t)``; None without ``domain_states``.
    history_ : dict of str -> list
        Per observed tick: ``"q"``, ``"AhattAhat"`` and ``"AtAhat"`` (margins at q; the latter
        only when ``A`` is given), ``"K"`` (a copy of ``K_``), ``"K_norm"`` and
        ``"residual_norm"`` (``‖r‖`` before the step).
    """

    def __init__(self, base, *, learning_rate: float = 0.05, A=None, domain_states=None,
                 margin_fraction: float = 0.5):
        if not isinstance(base, PhiHat):
            raise TypeError(f"base must satisfy the PhiHat protocol, got {type(base).__name__}")
        self.base = base
        self.state_dim = base.state_dim
        self.control_dim = base.control_dim
        self.learning_rate = as_real(learning_rate, "learning_rate", positive=True)
        if not self.learning_rate < 2.0:
            raise ValueError(f"learning_rate must be < 2, got {self.learning_rate}")
        if A is not None and not callable(A):
            raise TypeError("A must be a callable q -> matrix")
        self.A = A
        self.margin_fraction = as_real(margin_fraction, "margin_fraction", positive=True)
        if not self.margin_fraction < 1.0:
            raise ValueError(f"margin_fraction must be < 1, got {self.margin_fraction}")
        self.floors_ = None
        if domain_states is not None:
            self._prepare_domain(np.asarray(domain_states, dtype=float))
        self.reset()

    def _prepare_domain(self, states):
        if states.ndim != 2 or states.shape[1] != self.state_dim or states.shape[0] == 0:
            raise ValueError(
                f"domain_states must have shape (n, {self.state_dim}), got {states.shape}"
            )
        self._A0_stack = np.array([self.base.A_hat(q) for q in states])
        self._A_stack = None if self.A is None else np.array([self.A(q) for q in states])
        margins = self._domain_margins(np.zeros((self.control_dim, self.state_dim)))
        if self.A is not None and margins[0] <= 0.0:
            raise ValueError(
                "domain_states: the base model is not sign-proper there (min λ(sym(AᵀÂ)) = "
                f"{margins[0]:.3g} <= 0); no adaptation of Â can keep Corollary 2.5"
            )
        if margins[1] <= 0.0:
            raise ValueError("domain_states: the base model's ÂᵀÂ is singular there")
        self.floors_ = tuple(self.margin_fraction * m for m in margins)

    def _domain_margins(self, K):
        """(min_D λ_min(sym(AᵀÂ)), min_D λ_min(ÂᵀÂ)) for Â = Â_0 + K (first: inf without A)."""
        A_hat = self._A0_stack + K
        gram = np.einsum("nki,nkj->nij", A_hat, A_hat)
        second = float(np.linalg.eigvalsh(gram)[:, 0].min())
        if self._A_stack is None:
            return np.inf, second
        X = np.einsum("nki,nkj->nij", self._A_stack, A_hat)
        first = float(np.linalg.eigvalsh(0.5 * (X + np.swapaxes(X, 1, 2)))[:, 0].min())
        return first, second

    def _admissible(self, K):
        first, second = self._domain_margins(K)
        return first >= self.floors_[0] and second >= self.floors_[1]

    def reset(self) -> None:
        """Forget what was learned (K = W = 0) and clear the history."""
        self.K_ = np.zeros((self.control_dim, self.state_dim))
        self.W_ = np.zeros((self.control_dim, 1 + self.state_dim))
        self.history_ = {"q": [], "AhattAhat": [], "K": [], "K_norm": [], "residual_norm": []}
        if self.A is not None:
            self.history_["AtAhat"] = []

    # -- the PhiHat protocol --------------------------------------------------------------
    def _phi_features(self, q):
        return np.concatenate([[1.0], np.asarray(q, dtype=float)])

    def A_hat(self, q) -> np.ndarray:
        """Â_t(q) = Â_0(q) + K_t."""
        return self.base.A_hat(q) + self.K_

    def b_hat(self, q) -> np.ndarray:
        """b̂_t(q) = b̂_0(q) + W_t φ(q)."""
        return self.base.b_hat(q) + self.W_ @ self._phi_features(q)

    def __call__(self, q, qdot) -> np.ndarray:
        """Φ̂_t(q, q̇) = Φ̂_0(q, q̇) + K_t q̇ + W_t φ(q)."""
        qdot = np.asarray(qdot, dtype=float)
        return self.base(q, qdot) + self.K_ @ qdot + self.W_ @ self._phi_features(q)

    # -- the loop's hook ------------------------------------------------------------------
    def observe(self, q, qdot_measured, control_held) -> None:
        """One normalised-LMS step from what the loop saw at a control tick.

        Parameters
        ----------
        q : ndarray of shape (state_dim,)
        qdot_measured : ndarray of shape (state_dim,)
            The measured velocity (produced by ``control_held``).
        control_held : ndarray of shape (control_dim,)
            The control held during the last period.
        """
        qdot_measured = np.asarray(qdot_measured, dtype=float)
        residual = np.asarray(control_held, dtype=float) - self(q, qdot_measured)
        z_phi = self._phi_features(q)
        scale = self.learning_rate / (_EPS + qdot_measured @ qdot_measured + z_phi @ z_phi)
        self.W_ = self.W_ + scale * np.outer(residual, z_phi)
        if self.floors_ is not None:
            step = scale * np.outer(residual, qdot_measured)
            for _ in range(5):  # the step, then four halvings
                if self._admissible(self.K_ + step):
                    self.K_ = self.K_ + step
                    break
                step = 0.5 * step
        A_hat = self.A_hat(q)
        h = self.history_
        h["q"].append(np.array(q, dtype=float))
        h["AhattAhat"].append(sym_min_eigenvalue(A_hat.T @ A_hat))
        if self.A is not None:
            h["AtAhat"].append(sym_min_eigenvalue(self.A(q).T @ A_hat))
        h["K"].append(self.K_.copy())
        h["K_norm"].append(float(np.linalg.norm(self.K_, 2)))
        h["residual_norm"].append(float(np.linalg.norm(residual)))
