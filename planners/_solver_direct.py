"""Sparse direct solve (SuperLU): the reference, and a good choice for small graphs.

The pure-Neumann operator is singular (constants on each component). We *ground* one
reference node per component (its activity is fixed to 0, its row and column removed). The
right-hand side sums to zero on each component, so the grounded solution satisfies the full
system exactly; the reference node does not depend on plant or goal, so the factorisation is
reused when only they move (on-line re-planning).
"""

import numpy as np
import scipy.sparse.linalg as spla

from ._solver_base import ActivitySolver

__all__ = ["DirectSolver"]


class DirectSolver(ActivitySolver):
    """LU factorisation of the grounded operator, computed once, reused per right-hand side."""

    name = "direct"

    def _setup_impl(self):
        op = self.operator
        nodes = op.nodes
        a = op.csr()
        keep = np.ones(nodes.size, dtype=bool)
        if op.singular:
            labels = op.labels[nodes]
            # first unknown of each component is its reference node
            _, first = np.unique(labels, return_index=True)
            keep[first] = False
        self._keep = keep
        self._nodes = nodes
        sub = a[keep][:, keep].tocsc()
        if sub.shape[0]:
            self._lu = spla.splu(
                sub,
                permc_spec="MMD_AT_PLUS_A",
                diag_pivot_thresh=0.0,
                options={"SymmetricMode": True},
            )
        else:
            self._lu = None

    def _solve_impl(self, rhs, x0, rtol, max_iter, deadline):
        x = np.zeros_like(rhs)
        b = rhs[self._nodes]
        sol = np.zeros(self._nodes.size)
        if self._lu is not None:
            sol[self._keep] = self._lu.solve(b[self._keep])
        x[self._nodes] = sol
        r = b - self.operator.csr() @ sol
        norm = np.linalg.norm(b)
        residual = float(np.linalg.norm(r) / norm) if norm > 0 else float(np.linalg.norm(r))
        return x, 1, "converged", residual, {}
