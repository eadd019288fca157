"""Graphs on which activity spreads: nodes with positions, lateral connections with conductances.

A node is a neuron of the geometry-discretizing layer (Section 4 of the paper); an edge is a
lateral "geometrical" connection; its conductance is how easily activity spreads along it.
The graph Laplacian ``L = D - W`` (``W`` the symmetric conductance matrix, ``D`` its row sums)
is the operator of the spreading equation ``da/dt = -L a + s``.
"""

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

__all__ = ["Graph", "check_blocked", "check_real"]

#: smallest conductance: a normal float (a subnormal one has lost digits, and SuperLU calls
#: a matrix of them exactly singular)
MIN_CONDUCTANCE = float(np.finfo(float).tiny)
#: largest total conductance of a graph: half the largest float, so the Laplacian's diagonal
#: (which counts each conductance at both ends) sums to a finite number, and so does every
#: sum over edges the solvers form (a node's degree, the entries of coarse levels)
MAX_TOTAL_CONDUCTANCE = float(np.finfo(float).max) / 2


def check_conductance_range(conductance, counts, what):
    """``ValueError`` beginning with ``what`` unless the conductances (ndarray, each held
    by ``counts`` edges) are normal floats of a total at most
    :data:`MAX_TOTAL_CONDUCTANCE`."""
    low = float(np.min(conductance)) if conductance.size else MIN_CONDUCTANCE
    if not low >= MIN_CONDUCTANCE:
        raise ValueError(f"{what} must be at least {MIN_CONDUCTANCE:.4g} (a normal float), "
                         f"got {low:.4g}")
    with np.errstate(over="ignore"):
        total = float(np.sum(conductance * np.asarray(counts, dtype=float)))
    if not total <= MAX_TOTAL_CONDUCTANCE:
        raise ValueError(f"{what} must sum to at most {MAX_TOTAL_CONDUCTANCE:.4g} over all "
                         f"edges (half the largest float), got {total:.4g}")


def check_real(value, name):
    """``value`` as a float; ``TypeError`` naming the argument unless it is a real number (a
    Python or NumPy int or float, or a 0-d array of one; a bool is not). Callers check the
    range themselves, NaN included."""
    if np.ndim(value) != 0 or np.asarray(value).dtype.kind not in "iuf":
        raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    return float(value)


def check_blocked(blocked, n_nodes, *, shape=None, name="blocked"):
    """Validate an obstacle mask and return it as a flat bool array of shape (n_nodes,).

    ``None`` means no obstacle. A grid may pass its mask in grid shape.
    """
    if blocked is None:
        return np.zeros(n_nodes, dtype=bool)
    mask = np.asarray(blocked)
    if mask.dtype != np.bool_:
        if mask.dtype.kind not in "iuf" or not np.all(np.isin(mask, (0, 1))):
            raise TypeError(f"{name} must be a boolean mask, got dtype {mask.dtype}")
        mask = mask.astype(bool)
    if shape is not None and mask.shape == tuple(shape):
        return np.ascontiguousarray(mask.reshape(-1))
    if mask.shape != (n_nodes,):
        expected = f"({n_nodes},)" if shape is None else f"({n_nodes},) or {tuple(shape)}"
        raise ValueError(f"{name} must have shape {expected}, got {mask.shape}")
    return np.ascontiguousarray(mask)


class Graph:
    """An undirected graph with node positions and positive edge conductances.

    Parameters
    ----------
    positions : array_like of shape (n_nodes, dim)
        Node positions (the weight vectors of the discretizing neurons). Finite floats.
    edges : array_like of int, shape (n_edges, 2)
        Undirected lateral connections. Indices must be in range; self loops are rejected.
        Duplicates (in either orientation) are merged into one edge whose conductance is the
        sum of theirs (parallel connections add, as in the Laplacian of a multigraph).
    conductance : array_like of shape (n_edges,), optional
        Positive conductance of each edge; default 1. Each (after merging duplicates) must be
        a normal float, at least ``MIN_CONDUCTANCE`` (2.2e-308), and their total at most
        ``MAX_TOTAL_CONDUCTANCE`` (9e307, half the largest float), so that no sum over edges
        overflows; the map does not depend on a common scale of the conductances.

    Attributes
    ----------
    n_nodes, n_edges, dim : int
    positions : ndarray of shape (n_nodes, dim)
    edges : ndarray of int64, shape (n_edges, 2)
        Canonical form: ``edges[:, 0] < edges[:, 1]``, sorted lexicographically.
    conductance : ndarray of shape (n_edges,)
    """

    def __init__(self, positions, edges, conductance=None):
        pos = np.asarray(positions, dtype=float)
        if pos.ndim == 1:
            pos = pos[:, None]
        if pos.ndim != 2 or pos.shape[0] < 1:
            raise ValueError(f"positions must have shape (n_nodes, dim), got {pos.shape}")
        if not np.all(np.isfinite(pos)):
            raise ValueError("positions must be finite")
        n = pos.shape[0]
        e = np.asarray(edges)
        if e.size == 0:
            e = np.zeros((0, 2), dtype=np.int64)
        if e.ndim != 2 or e.shape[1] != 2:
            raise ValueError(f"edges must have shape (n_edges, 2), got {e.shape}")
        if e.dtype.kind not in "iu":
            if e.dtype.kind == "f" and np.all(e == np.round(e)):
                e = e.astype(np.int64)
            else:
                raise TypeError(f"edges must be integers, got dtype {e.dtype}")
        e = e.astype(np.int64)
        if e.size and (e.min() < 0 or e.max() >= n):
            raise ValueError(
                f"edges must index nodes in [0, {n}), got range [{e.min()}, {e.max()}]"
            )
        if np.any(e[:, 0] == e[:, 1]):
            raise ValueError("edges must not contain self loops")
        if conductance is None:
            c = np.ones(e.shape[0])
        else:
            c = np.asarray(conductance, dtype=float).reshape(-1)
            if c.shape != (e.shape[0],):
                raise ValueError(f"conductance must have shape ({e.shape[0]},), got {c.shape}")
            if not np.all(np.isfinite(c)) or np.any(c <= 0):
                raise ValueError("conductance must be finite and positive")
        lo = np.minimum(e[:, 0], e[:, 1])
        hi = np.maximum(e[:, 0], e[:, 1])
        key = lo * n + hi
        unique, inverse = np.unique(key, return_inverse=True)
        merged = np.bincount(inverse, weights=c, minlength=unique.size)
        check_conductance_range(merged, 1, "conductance")
        self._positions = pos
        self._edges = np.stack([unique // n, unique % n], axis=1).astype(np.int64)
        self._conductance = merged
        self._adjacency = None

    # -- basic attributes ------------------------------------------------------------------
    @property
    def n_nodes(self):
        return self._positions.shape[0]

    @property
    def dim(self):
        return self._positions.shape[1]

    @property
    def positions(self):
        return self._positions

    @property
    def edges(self):
        return self._edges

    @property
    def conductance(self):
        return self._conductance

    @property
    def n_edges(self):
        return self._edges.shape[0]

    def __repr__(self):
        return (
            f"{type(self).__name__}(n_nodes={self.n_nodes}, n_edges={self.n_edges}, dim={self.dim})"
        )

    # -- matrices ------------------------------------------------------------------------
    def adjacency(self, blocked=None):
        """Symmetric conductance matrix ``W`` (CSR), edges touching blocked nodes removed."""
        blocked = check_blocked(blocked, self.n_nodes)
        e, c = self.edges, self.conductance
        if blocked.any():
            keep = ~(blocked[e[:, 0]] | blocked[e[:, 1]])
            e, c = e[keep], c[keep]
        n = self.n_nodes
        rows = np.concatenate([e[:, 0], e[:, 1]])
        cols = np.concatenate([e[:, 1], e[:, 0]])
        vals = np.concatenate([c, c])
        return sp.csr_matrix((vals, (rows, cols)), shape=(n, n))

    def degree(self, blocked=None):
        """Weighted degree (sum of conductances per node), edges to blocked nodes removed."""
        return np.asarray(self.adjacency(blocked).sum(axis=1)).ravel()

    def adjacency_matvec(self, values, blocked=None):
        """``W @ values`` with edges to blocked nodes removed, ndarray of shape (n_nodes,)."""
        return self.adjacency(blocked) @ np.asarray(values, dtype=float)

    def laplacian(self, blocked=None):
        """Graph Laplacian ``L = D - W`` as a scipy CSR matrix of shape (n_nodes, n_nodes).

        Edges to blocked nodes are removed (Neumann: no activity crosses an obstacle), so
        blocked rows and columns are zero.
        """
        w = self.adjacency(blocked)
        degree = np.asarray(w.sum(axis=1)).ravel()
        return (sp.diags(degree) - w).tocsr()

    def neighbors(self, i):
        """Indices of the nodes connected to node ``i`` (ndarray of int64, sorted)."""
        i = _check_node(i, self.n_nodes, "i")
        if self._adjacency is None:
            self._adjacency = self.adjacency()
        a = self._adjacency
        return a.indices[a.indptr[i] : a.indptr[i + 1]].astype(np.int64)

    def connected_components(self, blocked=None):
        """Connected components of the free subgraph.

        Returns
        -------
        n_components : int
            Number of components made of free nodes.
        labels : ndarray of int64, shape (n_nodes,)
            Component label in ``[0, n_components)`` for free nodes, ``-1`` for blocked ones.
        """
        blocked = check_blocked(blocked, self.n_nodes)
        return _label_free(self.adjacency(blocked), blocked)


def _label_free(adjacency, blocked):
    _, labels = csgraph.connected_components(adjacency, directed=False)
    labels = labels.astype(np.int64)
    labels[blocked] = -1
    free = ~blocked
    if not free.any():
        return 0, labels
    unique, inverse = np.unique(labels[free], return_inverse=True)
    labels[free] = inverse
    return int(unique.size), labels


def _check_node(i, n, name):
    if isinstance(i, bool | np.bool_) or not isinstance(i, int | np.integer):
        raise TypeError(f"{name} must be an int node index, got {type(i).__name__}")
    if not 0 <= int(i) < n:
        raise ValueError(f"{name} must be in [0, {n}), got {int(i)}")
    return int(i)
