"""Lateral ("geometrical") connections of the geometry layer, learned by competitive Hebbian
learning with ageing (Martinetz and Schulten's topology representing networks).

For every sample the winner and the runner-up are co-active, so the connection between them is
created (or refreshed: age 0); every other connection of the winner ages by one, and a
connection older than ``max_age`` is pruned. A pair (i, j) can be winner and runner-up of a
sample only if the second-order Voronoi region of {i, j} is non-empty, i.e. only if (i, j) is an
edge of the Delaunay triangulation of the nodes; with dense data every Delaunay edge whose
second-order region meets the data is created, so the graph approaches the *induced* Delaunay
graph. Ageing removes connections that became stale because the nodes moved.

The connections are stored as fixed-capacity adjacency rows (``max_degree`` per node, both
directions with the same age); a node whose row is full drops its oldest connection to make
room (it is the one ageing would prune first).
"""

from __future__ import annotations

import numpy as np

from sim._jit import njit

from ._geometry import (
    GeometryLayer,
    _build_grid,
    _check_points,
    _check_positive_int,
    _empty_grid,
    _knn_batch,
)

__all__ = ["LateralConnections"]


@njit
def _find(row, j):
    for p in range(row.shape[0]):
        if row[p] == j:
            return p
    return -1


@njit
def _remove_edge(nbr, age, i, p):
    """Remove the edge stored in slot ``p`` of row ``i`` (and its reverse)."""
    j = nbr[i, p]
    nbr[i, p] = -1
    age[i, p] = 0
    q = _find(nbr[j], i)
    if q >= 0:
        nbr[j, q] = -1
        age[j, q] = 0


@njit
def _free_slot(nbr, age, i):
    """A free slot of row ``i``, evicting the oldest connection if the row is full."""
    oldest = -1
    for p in range(nbr.shape[1]):
        if nbr[i, p] < 0:
            return p
        if oldest < 0 or age[i, p] > age[i, oldest]:
            oldest = p
    _remove_edge(nbr, age, i, oldest)
    return oldest


@njit
def _chl_kernel(winners, runners, reseeded, nbr, age, max_age):
    """Competitive Hebbian learning with ageing over a sequence of competitions.

    Parameters (trusted, updated in place)
    ----------
    winners, runners : (N,) int64 winner and runner-up of each sample (runner -1: none).
    reseeded : (N,) int64, node re-seeded at sample t (its connections are cleared) or -1.
    nbr : (n, max_degree) int64 adjacency rows, -1 = empty slot.
    age : (n, max_degree) int64 ages, equal in both directions.
    max_age : int, connections older than this are pruned.
    """
    for t in range(winners.shape[0]):
        w = winners[t]
        r = runners[t]
        if r >= 0 and r != w:
            p = _find(nbr[w], r)
            if p >= 0:
                age[w, p] = 0
                age[r, _find(nbr[r], w)] = 0
            else:
                p = _free_slot(nbr, age, w)
                q = _free_slot(nbr, age, r)  # evicting only clears slots: p stays free
                nbr[w, p] = r
                age[w, p] = 0
                nbr[r, q] = w
                age[r, q] = 0
            for s in range(nbr.shape[1]):
                j = nbr[w, s]
                if j < 0 or j == r:
                    continue
                age[w, s] += 1
                q = _find(nbr[j], w)
                age[j, q] = age[w, s]
                if age[w, s] > max_age:
                    _remove_edge(nbr, age, w, s)
        j = reseeded[t]
        if j >= 0:
            for s in range(nbr.shape[1]):
                if nbr[j, s] >= 0:
                    _remove_edge(nbr, age, j, s)


def _chl_numpy(winners, runners, reseeded, n_nodes, max_age, edges=None):
    """Slow, obvious twin of :func:`_chl_kernel` on a dict ``{(i, j): age}`` (no capacity
    limit). Returns the dict."""
    edges = dict(edges or {})
    for w, r, j in zip(winners, runners, reseeded, strict=True):
        w, r, j = int(w), int(r), int(j)
        if r >= 0 and r != w:
            edges[(min(w, r), max(w, r))] = 0
            for key in list(edges):
                if w in key and key != (min(w, r), max(w, r)):
                    edges[key] += 1
                    if edges[key] > max_age:
                        del edges[key]
        if j >= 0:
            for key in list(edges):
                if j in key:
                    del edges[key]
    return edges


class LateralConnections:
    """Lateral connections learned by competitive Hebbian learning with ageing.

    Parameters
    ----------
    max_age : int, default 50
        A connection is pruned once its winner end has won this many times without the
        connection being refreshed. In 2-D a node has about 6 Delaunay neighbours, so a valid
        connection is refreshed on about 1/6 of its winner's wins and survives 50 wins with
        probability about 1 − (5/6)⁵⁰ ≈ 1 − 10⁻⁴.
    max_degree : int or None, default None
        Capacity of a node's adjacency row; None means ``12 * dim`` (Delaunay degrees average
        6 in 2-D and about 15.5 in 3-D).

    Attributes
    ----------
    edges_ : ndarray of shape (m, 2), int64
        Connections as sorted pairs ``i < j``, rows in lexicographic order.
    ages_ : ndarray of shape (m,), int64
        Age of each connection.
    adjacency_ : ndarray of shape (n_nodes, max_degree), int64
        Adjacency rows (-1 = empty slot): the learning state.
    adjacency_ages_ : ndarray of shape (n_nodes, max_degree), int64
    n_nodes_ : int
    """

    learned_attributes = ("adjacency_", "adjacency_ages_")

    def __init__(self, *, max_age=50, max_degree=None):
        self.max_age = max_age
        self.max_degree = max_degree

    def _validate_params(self, dim):
        max_age = _check_positive_int(self.max_age, "max_age")
        cap = 12 * dim if self.max_degree is None else _check_positive_int(self.max_degree,
                                                                          "max_degree")
        return max_age, max(cap, 2)

    def _ensure_tables(self, n_nodes, dim):
        max_age, cap = self._validate_params(dim)
        if not hasattr(self, "adjacency_"):
            self.adjacency_ = np.full((n_nodes, cap), -1, dtype=np.int64)
            self.adjacency_ages_ = np.zeros((n_nodes, cap), dtype=np.int64)
            self.n_nodes_ = n_nodes
        elif self.adjacency_.shape[0] != n_nodes:
            raise ValueError(f"nodes has {n_nodes} rows but the connections were learned for "
                             f"{self.adjacency_.shape[0]} nodes")
        return max_age

    def _learn_pairs(self, n_nodes, dim, winners, runners, reseeded):
        """Trusting core: learn from given competitions (used by ``GeometryLayer``)."""
        max_age = self._ensure_tables(n_nodes, dim)
        _chl_kernel(np.ascontiguousarray(winners, dtype=np.int64),
                    np.ascontiguousarray(runners, dtype=np.int64),
                    np.ascontiguousarray(reseeded, dtype=np.int64),
                    self.adjacency_, self.adjacency_ages_, max_age)
        return self

    def partial_fit(self, nodes, X):
        """Learn from the samples ``X`` on fixed ``nodes``.

        Parameters
        ----------
        nodes : ndarray of shape (n_nodes, dim) or a fitted GeometryLayer
        X : array-like of shape (n_samples, dim)

        Returns
        -------
        self
        """
        if isinstance(nodes, GeometryLayer):
            layer = nodes
            layer._check_fitted()
            nodes = layer.nodes_
            X = _check_points(X, "X", dim=nodes.shape[1])
            grid = layer._index()
        else:
            nodes = _check_points(nodes, "nodes")
            X = _check_points(X, "X", dim=nodes.shape[1])
            use_grid = nodes.shape[1] <= 3 and nodes.shape[0] >= 16
            grid = _build_grid(nodes) if use_grid else _empty_grid(nodes.shape[1])
        if nodes.shape[0] < 2:
            raise ValueError("nodes must have at least 2 rows to learn connections")
        if not hasattr(self, "adjacency_"):
            self._ensure_tables(nodes.shape[0], nodes.shape[1])
        idx = np.empty((len(X), 2), dtype=np.int64)
        d2 = np.empty((len(X), 2))
        _knn_batch(X, nodes, grid, 2, idx, d2)
        none = np.full(len(X), -1, dtype=np.int64)
        return self._learn_pairs(nodes.shape[0], nodes.shape[1], idx[:, 0], idx[:, 1], none)

    @classmethod
    def from_edges(cls, n_nodes, edges, ages=None, **params):
        """Rebuild connections from an edge list (e.g. a saved model).

        Parameters
        ----------
        n_nodes : int
        edges : array-like of shape (m, 2), int
        ages : array-like of shape (m,), int, optional (default 0)
        **params : hyperparameters of :class:`LateralConnections`
        """
        n_nodes = _check_positive_int(n_nodes, "n_nodes", minimum=2)
        edges = np.asarray(edges)
        if edges.size == 0:
            edges = edges.reshape(0, 2)
        if edges.ndim != 2 or edges.shape[1] != 2 or not np.issubdtype(edges.dtype, np.integer):
            raise ValueError(f"edges must be an integer array of shape (m, 2), got "
                             f"{edges.dtype} {edges.shape}")
        if edges.size and (edges.min() < 0 or edges.max() >= n_nodes):
            raise ValueError(f"edges must index nodes in [0, {n_nodes})")
        if np.any(edges[:, 0] == edges[:, 1]):
            raise ValueError("edges must not contain self-loops")
        ages = np.zeros(len(edges), dtype=np.int64) if ages is None else np.asarray(ages)
        if ages.shape != (len(edges),) or not np.issubdtype(ages.dtype, np.integer):
            raise ValueError(f"ages must be an integer array of shape ({len(edges)},)")
        self = cls(**params)
        degree = np.bincount(edges.ravel(), minlength=n_nodes) if edges.size else [0]
        cap = self._validate_params(2)[1] if self.max_degree is not None else max(
            24, int(np.max(degree)))
        self.adjacency_ = np.full((n_nodes, cap), -1, dtype=np.int64)
        self.adjacency_ages_ = np.zeros((n_nodes, cap), dtype=np.int64)
        self.n_nodes_ = n_nodes
        fill = np.zeros(n_nodes, dtype=np.int64)
        for (i, j), a in zip(edges.tolist(), ages.tolist(), strict=True):
            for u, v in ((i, j), (j, i)):
                if fill[u] >= cap:
                    raise ValueError(f"node {u} has more than max_degree={cap} connections")
                self.adjacency_[u, fill[u]] = v
                self.adjacency_ages_[u, fill[u]] = a
                fill[u] += 1
        return self

    def _check_fitted(self):
        if not hasattr(self, "adjacency_"):
            from ._geometry import NotFittedError

            raise NotFittedError("LateralConnections is not fitted yet: call partial_fit first")

    @property
    def edges_(self):
        self._check_fitted()
        i, p = np.nonzero(self.adjacency_ >= 0)
        j = self.adjacency_[i, p]
        keep = i < j
        pairs = np.stack([i[keep], j[keep]], axis=1).astype(np.int64)
        order = np.lexsort((pairs[:, 1], pairs[:, 0]))
        return pairs[order]

    @property
    def ages_(self):
        self._check_fitted()
        i, p = np.nonzero(self.adjacency_ >= 0)
        j = self.adjacency_[i, p]
        keep = i < j
        order = np.lexsort((j[keep], i[keep]))
        return self.adjacency_ages_[i, p][keep][order].astype(np.int64)

    @property
    def n_edges_(self):
        self._check_fitted()
        return int((self.adjacency_ >= 0).sum() // 2)

    def to_graph(self, nodes, conductance=None):
        """The learned graph as a :class:`planners.Graph` over ``nodes`` (shape (n_nodes, dim)).

        Every connection conducts equally unless ``conductance`` (shape (m,)) is given.
        """
        self._check_fitted()
        nodes = _check_points(nodes.nodes_ if isinstance(nodes, GeometryLayer) else nodes,
                              "nodes")
        if nodes.shape[0] != self.adjacency_.shape[0]:
            raise ValueError(f"nodes has {nodes.shape[0]} rows but the connections were learned "
                             f"for {self.adjacency_.shape[0]} nodes")
        import planners

        return planners.Graph(nodes, self.edges_, conductance=conductance)
