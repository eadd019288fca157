"""Interneurons: one per directed lateral connection, sensing the activity difference.

Section 4: "The diffusing activities are sensed by the interneurons. The speed-field is
represented by interneural activities". The interneuron on the directed connection i → j
fires on s_ij = a_i − a_j; activity spreads from the plant (maximum) to the goal (minimum), so a
positive s_ij says that moving from node i toward node j goes downhill, toward the goal. The
speed field at a continuous position q is the sum over the nodes q occupies (coarse coded,
weights w_i) of their interneurons' positive parts weighted by the connection directions:

    v(q) = Σ_i w_i(q) Σ_{j ~ i} max(a_i − a_j, 0) · (n_j − n_i)/|n_j − n_i|.

Ordering of the directed connections (deterministic, shared with the PDA map): both
directions of every undirected connection, sorted by (source, target). Connection ``c`` of
source ``i`` lies in ``indptr[i]:indptr[i + 1]``.
"""

from __future__ import annotations

import numpy as np

from ._delaunay import _as_edge_set
from ._geometry import GeometryLayer, _check_points, _check_positive_float, _check_positive_int

__all__ = ["Interneurons", "directed_connections", "sense", "speed_at"]


def _directed(nodes, edges):
    src = np.concatenate([edges[:, 0], edges[:, 1]])
    dst = np.concatenate([edges[:, 1], edges[:, 0]])
    order = np.lexsort((dst, src))
    src, dst = src[order], dst[order]
    delta = nodes[dst] - nodes[src]
    length = np.linalg.norm(delta, axis=1)
    if np.any(length == 0):
        raise ValueError("two connected nodes coincide: a connection has no direction")
    return src, dst, delta / length[:, None], length


def directed_connections(nodes, edges):
    """Both directions of every lateral connection, sorted by (source, target).

    Parameters
    ----------
    nodes : ndarray of shape (n_nodes, dim)
    edges : ndarray of shape (m, 2), int
        Undirected connections (each pair once or more, any orientation; merged).

    Returns
    -------
    src, dst : ndarray of shape (2m,), int64
    directions : ndarray of shape (2m, dim)
        Unit vectors from ``nodes[src]`` to ``nodes[dst]``.
    """
    nodes = _check_points(nodes, "nodes")
    edges = _as_edge_set(edges, nodes.shape[0])
    src, dst, directions, _ = _directed(nodes, edges)
    return src, dst, directions


def sense(activity, src, dst):
    """Interneuron inputs ``a_src − a_dst``, ndarray of shape (2m,)."""
    a = np.asarray(activity, dtype=float)
    if a.ndim != 1:
        raise ValueError(f"activity must be 1-D, got shape {a.shape}")
    src = np.asarray(src, dtype=np.int64)
    dst = np.asarray(dst, dtype=np.int64)
    if src.shape != dst.shape:
        raise ValueError("src and dst must have the same shape")
    return a[src] - a[dst]


class Interneurons:
    """The interneural layer over fixed nodes and connections (precomputed, fast queries).

    Parameters
    ----------
    nodes : ndarray of shape (n_nodes, dim) or GeometryLayer
    edges : ndarray of shape (m, 2), int

    Attributes
    ----------
    src, dst : ndarray of shape (2m,), int64
    directions : ndarray of shape (2m, dim)
    lengths : ndarray of shape (2m,)
    indptr : ndarray of shape (n_nodes + 1,), int64
        Connections of source ``i`` are ``indptr[i]:indptr[i + 1]``.
    """

    def __init__(self, nodes, edges):
        if isinstance(nodes, GeometryLayer):
            nodes._check_fitted()
            self._layer = nodes
            nodes = nodes.nodes_
        else:
            nodes = _check_points(nodes, "nodes")
            from ._occupancy import _FrozenLayer

            self._layer = _FrozenLayer(nodes)
        self.nodes = nodes
        edges = _as_edge_set(edges, nodes.shape[0])
        self.src, self.dst, self.directions, self.lengths = _directed(nodes, edges)
        self.indptr = np.searchsorted(self.src, np.arange(nodes.shape[0] + 1)).astype(np.int64)

    @property
    def n_connections(self):
        return self.src.size

    def sense(self, activity, blocked=None):
        """Interneuron activities ``a_src − a_dst`` (2m,), 0 on connections of blocked nodes."""
        s = self.nodes_activity(activity)[self.src] - self.nodes_activity(activity)[self.dst]
        if blocked is not None:
            b = np.asarray(blocked, dtype=bool)
            s = np.where(b[self.src] | b[self.dst], 0.0, s)
        return s

    def nodes_activity(self, activity):
        a = np.asarray(activity, dtype=float)
        if a.shape != (self.nodes.shape[0],):
            raise ValueError(f"activity must have shape ({self.nodes.shape[0]},), got {a.shape}")
        return a

    def node_vectors(self, activity, blocked=None):
        """Σ_j max(a_i − a_j, 0) d_ij at every node, ndarray of shape (n_nodes, dim)."""
        s = np.maximum(self.sense(activity, blocked), 0.0)
        out = np.zeros_like(self.nodes)
        np.add.at(out, self.src, s[:, None] * self.directions)
        return out

    def speed_at(self, q, activity, *, blocked=None, k=3, width=None, speed=1.0):
        """The speed field v(q) at continuous positions (see the module docstring).

        Parameters
        ----------
        q : array-like of shape (dim,) or (N, dim)
        activity : ndarray of shape (n_nodes,)
            Equilibrium activity map (maximum at the plant, minimum at the goal).
        blocked : ndarray of bool, shape (n_nodes,), optional
            Obstacle nodes: their interneurons are silent.
        k, width : coarse coding of q (:meth:`GeometryLayer.soft_assign`).
        speed : float or None, default 1.0
            Scale the direction to this speed (zero vectors stay zero); None returns the raw
            interneuron sum.

        Returns
        -------
        ndarray of shape (dim,) or (N, dim)
        """
        single = np.ndim(q) == 1
        q = _check_points(q, "q", dim=self.nodes.shape[1], allow_1d=True)
        k = _check_positive_int(k, "k")
        if speed is not None:
            speed = _check_positive_float(speed, "speed", allow_zero=True)
        k = min(k, self.nodes.shape[0])
        idx, w = self._layer.soft_assign(q, k=k, width=width)
        vec = self.node_vectors(activity, blocked)
        if blocked is not None:
            # obstacle nodes occupied by q take no part (their cells touch the obstacle)
            w = np.where(np.asarray(blocked, dtype=bool)[idx], 0.0, w)
        v = np.einsum("nk,nkd->nd", w, vec[idx])
        if speed is not None:
            norm = np.linalg.norm(v, axis=1, keepdims=True)
            v = np.where(norm > 0, v * (speed / np.where(norm > 0, norm, 1.0)), 0.0)
        return v[0] if single else v


def speed_at(q, nodes, edges, activity, *, blocked=None, k=3, width=None, speed=1.0):
    """The network's speed field at ``q``: the interneurons of the nodes q occupies.

    One-shot convenience over :class:`Interneurons` (build that once for repeated queries).

    Parameters
    ----------
    q : array-like of shape (dim,) or (N, dim)
    nodes : ndarray of shape (n_nodes, dim) or GeometryLayer
    edges : ndarray of shape (m, 2), int
    activity : ndarray of shape (n_nodes,)
    blocked, k, width, speed : see :meth:`Interneurons.speed_at`

    Returns
    -------
    ndarray of shape (dim,) or (N, dim)
        A direction of descent toward the goal, of length ``speed`` (or 0 where every
        occupied interneuron is silent).
    """
    return Interneurons(nodes, edges).speed_at(q, activity, blocked=blocked, k=k, width=width,
                                               speed=speed)
