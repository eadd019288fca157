"""The linear system of one planning problem and the base class of its solvers.

The equilibrium of activity spreading is ``L a = s`` restricted to the *unknowns* (the free
nodes of the components that hold both plant and goal; with the Dirichlet variant the goal
nodes are clamped and are not unknowns). Written as ``A = D - W``: ``D`` the diagonal (sum of
the conductances that stay, including those to clamped nodes), ``W`` the conductances between
unknowns. A solver is set up once per operator (obstacles fixed) and can then solve for many
right-hand sides (plant and goal moving), which is what on-line re-planning needs.
"""

import time

import numpy as np
import scipy.sparse as sp

__all__ = ["Operator", "ActivitySolver"]


class Operator:
    """The masked Laplacian ``A = D - W`` over the unknown nodes of a graph.

    Parameters
    ----------
    graph : Graph or GridGraph
    unknown : ndarray of bool, shape (n_nodes,)
        Nodes solved for. Edges with an endpoint outside are dropped from ``W``.
    diagonal : ndarray of shape (n_nodes,)
        ``D``; zero outside ``unknown``.
    labels : ndarray of int64, shape (n_nodes,), or a callable returning it
        Component label of each unknown (``-1`` elsewhere). A callable is called once, on
        first use of :attr:`labels` (only some solvers need the n-long array).
    singular : bool
        Pure Neumann: ``A`` has the constants of each component as null space and the right
        hand side sums to zero on each component.
    n_components : int, optional
        ``labels.max() + 1`` (components with unknowns), if the caller knows it.
    """

    def __init__(self, graph, unknown, diagonal, labels, singular, n_components=None):
        self.graph = graph
        self.unknown = unknown
        self.diagonal = diagonal
        self._labels = labels
        self.singular = singular
        if n_components is None:
            labels = self.labels
            n_components = int(labels.max()) + 1 if labels.size and labels.max() >= 0 else 0
        self.n_components = n_components
        self._csr = None
        self._nodes = None

    @property
    def labels(self):
        """Component label of each unknown, ndarray of int64 (n_nodes,), ``-1`` elsewhere."""
        if callable(self._labels):
            self._labels = self._labels()
        return self._labels

    @property
    def nodes(self):
        """Indices of the unknowns, ndarray of int64 (the CSR numbering)."""
        if self._nodes is None:
            self._nodes = np.flatnonzero(self.unknown)
        return self._nodes

    def excess(self):
        """Row sums of ``A`` (conductance to clamped nodes; exactly 0 for pure Neumann)."""
        if self.singular:
            return np.zeros(self.graph.n_nodes)
        return np.where(self.unknown, self.diagonal - self.graph.degree(~self.unknown), 0.0)

    def csr(self):
        """``A`` over the unknowns as scipy CSR (numbered by :attr:`nodes`)."""
        if self._csr is None:
            nodes = self.nodes
            w = self.graph.adjacency(~self.unknown)[nodes][:, nodes]
            self._csr = (sp.diags(self.diagonal[nodes]) - w).tocsr()
            self._csr.sort_indices()
        return self._csr

    def key(self):
        """Hashable identity: equal keys mean the same operator (hierarchy can be reused).

        Copies the n-long mask and diagonal (milliseconds on a megapixel grid); an owner of
        the obstacle mask compares a version counter and :attr:`Problem.setup_key` instead
        (as :class:`OnlinePlanner` does).
        """
        return (id(self.graph), self.singular, self.unknown.tobytes(), self.diagonal.tobytes())


class ActivitySolver:
    """Base class: setup once per :class:`Operator`, then solve for right-hand sides.

    Subclasses set :attr:`name` and implement ``_setup_impl`` and ``_solve_impl``; this class
    owns timing and the bookkeeping. ``_solve_impl(rhs, x0, rtol, max_iter, deadline)`` gets
    full-length vectors (zeros outside the unknowns) and returns
    ``(x, iterations, status, residual, info)``. The returned ``x`` is handed over: the
    solver keeps no reference to it (nor to ``x0``), so the caller may overwrite it (the
    activity map is normalised in place; keep work vectors for the next solve elsewhere).
    """

    name = "base"
    #: whether ``initial`` is used (iterative methods)
    warm_startable = False

    def __init__(self, operator):
        self.operator = operator
        start = time.perf_counter()
        self._setup_impl()
        self.setup_seconds = time.perf_counter() - start

    @classmethod
    def supports(cls, graph):
        """Whether this solver can handle ``graph`` (override for structured solvers)."""
        return True

    def _setup_impl(self):  # pragma: no cover - abstract
        raise NotImplementedError

    def _solve_impl(self, rhs, x0, rtol, max_iter, deadline):  # pragma: no cover - abstract
        raise NotImplementedError

    def solve(self, rhs, x0=None, rtol=1e-8, max_iter=None, deadline=None, overwrite_x0=False):
        """Solve ``A x = rhs`` from ``x0``; ``x0`` is copied first unless ``overwrite_x0``
        (then it must be float64 and may be used as the solver's own vector)."""
        if x0 is not None and not overwrite_x0:
            x0 = np.array(x0, dtype=float)
        x, iterations, status, residual, info = self._solve_impl(rhs, x0, rtol, max_iter, deadline)
        info = dict(info)
        info.setdefault("setup_seconds", self.setup_seconds)
        return x, iterations, status, residual, info


def relative_residual(operator, x, rhs):
    """``||rhs - A x|| / ||rhs||`` over the unknowns via the CSR operator (slow, exact)."""
    nodes = operator.nodes
    r = rhs[nodes] - operator.csr() @ x[nodes]
    norm = np.linalg.norm(rhs[nodes])
    return float(np.linalg.norm(r) / norm) if norm > 0 else float(np.linalg.norm(r))
