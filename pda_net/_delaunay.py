"""How close is a learned lateral graph to the induced Delaunay graph of its nodes?

The *induced* (masked) Delaunay graph of nodes on data X: the edges of the Delaunay
triangulation of the nodes whose second-order Voronoi region meets the data, estimated here as
the Delaunay edges whose two nodes are winner and runner-up of at least one sample of X
(Martinetz and Schulten, 1994). Every winner/runner-up pair is a Delaunay edge in exact
arithmetic; intersecting with ``scipy.spatial.Delaunay`` guards against ties and round-off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._geometry import _build_grid, _check_points, _empty_grid, _knn_batch

__all__ = ["DelaunayAgreement", "delaunay_agreement", "delaunay_edges", "induced_delaunay_edges"]


@dataclass(frozen=True)
class DelaunayAgreement:
    """Edge sets of a learned graph against the induced Delaunay graph.

    Attributes
    ----------
    n_learned, n_reference, n_shared : int
        Sizes of the learned edge set L, the induced Delaunay set D and of L ∩ D.
    jaccard : float
        |L ∩ D| / |L ∪ D| (1 when both are empty).
    precision : float
        |L ∩ D| / |L|: fraction of learned edges that are induced-Delaunay edges.
    recall : float
        |L ∩ D| / |D|: fraction of induced-Delaunay edges that were learned.
    """

    n_learned: int
    n_reference: int
    n_shared: int
    jaccard: float
    precision: float
    recall: float

    @property
    def agreement(self) -> float:
        """The headline number: the Jaccard index (shared fraction of both edge sets)."""
        return self.jaccard

    def __float__(self):
        return float(self.jaccard)


def _as_edge_set(edges, n_nodes, name="edges"):
    edges = np.asarray(edges)
    if edges.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    if edges.ndim != 2 or edges.shape[1] != 2 or not np.issubdtype(edges.dtype, np.integer):
        raise ValueError(f"{name} must be an integer array of shape (m, 2), got "
                         f"{edges.dtype} {edges.shape}")
    if edges.min() < 0 or edges.max() >= n_nodes:
        raise ValueError(f"{name} must index nodes in [0, {n_nodes})")
    e = np.sort(edges.astype(np.int64), axis=1)
    e = e[e[:, 0] != e[:, 1]]
    return np.unique(e, axis=0)


def delaunay_edges(nodes):
    """Edges of the Delaunay triangulation of ``nodes`` (shape (n, dim)) as sorted unique
    pairs, ndarray of shape (m, 2). In 1-D: consecutive nodes in sorted order."""
    nodes = _check_points(nodes, "nodes")
    n, dim = nodes.shape
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    if dim == 1:
        order = np.argsort(nodes[:, 0], kind="stable")
        return np.unique(np.sort(np.stack([order[:-1], order[1:]], axis=1), axis=1), axis=0)
    from scipy.spatial import Delaunay, QhullError

    try:
        tri = Delaunay(nodes)
    except QhullError:
        tri = Delaunay(nodes, qhull_options="QJ")
    simplices = tri.simplices
    k = simplices.shape[1]
    pairs = [simplices[:, [a, b]] for a in range(k) for b in range(a + 1, k)]
    return np.unique(np.sort(np.concatenate(pairs), axis=1), axis=0).astype(np.int64)


def induced_delaunay_edges(nodes, X):
    """Induced Delaunay graph of ``nodes`` on data ``X`` (see module docstring), shape (m, 2)."""
    nodes = _check_points(nodes, "nodes")
    X = _check_points(X, "X", dim=nodes.shape[1])
    n = nodes.shape[0]
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    grid = _build_grid(nodes) if nodes.shape[1] <= 3 and n >= 16 else _empty_grid(
        nodes.shape[1])
    idx = np.empty((len(X), 2), dtype=np.int64)
    d2 = np.empty((len(X), 2))
    _knn_batch(X, nodes, grid, 2, idx, d2)
    pairs = np.sort(idx, axis=1)
    keys = np.unique(pairs[:, 0] * np.int64(n) + pairs[:, 1])  # 1-D unique: fast
    pairs = np.stack([keys // n, keys % n], axis=1)
    dela = delaunay_edges(nodes)
    return _intersect(pairs, dela, n)


def _keys(edges, n):
    return edges[:, 0] * np.int64(n) + edges[:, 1]


def _intersect(a, b, n):
    keep = np.isin(_keys(a, n), _keys(b, n))
    return a[keep]


def delaunay_agreement(nodes, edges, X):
    """Compare learned ``edges`` with the induced Delaunay graph of ``nodes`` on ``X``.

    Parameters
    ----------
    nodes : ndarray of shape (n_nodes, dim)
    edges : ndarray of shape (m, 2), int
        The learned connections (any order; duplicates and orientation are ignored).
    X : ndarray of shape (n_samples, dim)
        Data on which the reference graph is induced; use held-out samples at least as dense
        as the training data.

    Returns
    -------
    DelaunayAgreement
        ``.agreement`` (the Jaccard index), ``.precision``, ``.recall`` and the counts.
    """
    nodes = _check_points(nodes, "nodes")
    learned = _as_edge_set(edges, nodes.shape[0])
    reference = induced_delaunay_edges(nodes, X)
    n = nodes.shape[0]
    shared = int(np.isin(_keys(learned, n), _keys(reference, n)).sum()) if len(learned) else 0
    union = len(learned) + len(reference) - shared
    return DelaunayAgreement(
        n_learned=len(learned),
        n_reference=len(reference),
        n_shared=shared,
        jaccard=1.0 if union == 0 else shared / union,
        precision=1.0 if len(learned) == 0 else shared / len(learned),
        recall=1.0 if len(reference) == 0 else shared / len(reference),
    )
