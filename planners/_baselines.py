"""Shortest-path baselines on the planner's own graph (scipy.sparse.csgraph).

The baselines use exactly the lateral connections of the graph the activity spreads on (the
5-point / 2·dim-neighbour stencil of a :class:`~planners.GridGraph`, the learned edges of a
:class:`~planners.Graph`) with Euclidean edge lengths, so a harmonic descent path and a
shortest path are measured in the same metric and ``harmonic_length / shortest_length >= 1``
holds exactly for discrete descent paths.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ._grid import GridGraph

__all__ = [
    "ShortestPath",
    "shortest_path",
    "distance_map",
    "bfs_reachable",
    "path_length",
    "as_node_mask",
    "as_node_set",
]


def as_node_mask(graph, blocked, name="blocked"):
    """Validate an obstacle mask: None, bool of shape (n_nodes,) or of the grid's shape."""
    n = graph.n_nodes
    if blocked is None:
        return np.zeros(n, dtype=bool)
    blocked = np.asarray(blocked)
    if blocked.dtype != bool:
        raise TypeError(f"{name} must be a boolean array, got dtype {blocked.dtype}")
    grid_shape = tuple(getattr(graph, "shape", ()))
    if blocked.size != n or (blocked.ndim > 1 and blocked.shape != grid_shape):
        raise ValueError(f"{name} must have {n} entries (or the grid's shape), got {blocked.shape}")
    return blocked.reshape(n)


def as_node_set(graph, nodes, name):
    """Validate one node index or a sequence of node indices; returns an int array (k,)."""
    array = np.atleast_1d(np.asarray(nodes))
    if array.size == 0:
        raise ValueError(f"{name} must name at least one node")
    if not np.issubdtype(array.dtype, np.integer):
        raise TypeError(f"{name} must be node indices (integers), got dtype {array.dtype}")
    array = array.reshape(-1).astype(np.int64)
    if array.min() < 0 or array.max() >= graph.n_nodes:
        raise ValueError(f"{name} index out of range [0, {graph.n_nodes}): {array.tolist()[:5]}")
    return array


def free_adjacency(graph, blocked, weights=None):
    """Symmetric CSR adjacency of the free subgraph, with edge lengths (or ``weights``) as data.

    Edges touching a blocked node are dropped (obstacles block every connection of the node
    they occupy, as in Section 4).
    """
    from scipy.sparse import coo_array

    edges = np.asarray(graph.edges)
    if weights is None:
        weights = edge_lengths(graph)
    keep = ~(blocked[edges[:, 0]] | blocked[edges[:, 1]])
    i, j, w = edges[keep, 0], edges[keep, 1], np.asarray(weights, dtype=float)[keep]
    n = graph.n_nodes
    matrix = coo_array(
        (np.concatenate([w, w]), (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n)
    )
    return matrix.tocsr()


def edge_lengths(graph):
    """Euclidean length of each edge, ndarray of shape (n_edges,).

    On periodic axes the positions of the two ends can be a whole period apart; the length is
    then taken as the grid spacing along that axis (the edge joins neighbouring cells).
    On a :class:`GridGraph` that is every edge's length: the spacing of its axis, without
    the n-long positions (1001^2: 0.15 s before, per call).
    """
    if isinstance(graph, GridGraph):  # ``edges`` lists the axes' edges block by block
        return np.repeat(np.asarray(graph.spacing, dtype=float), graph.axis_edge_counts())
    return _edge_lengths_from_positions(graph)


def _edge_lengths_from_positions(graph):
    """:func:`edge_lengths` from the ends' positions (any graph; the grids' twin)."""
    positions = np.asarray(graph.positions, dtype=float)
    edges = np.asarray(graph.edges)
    delta = positions[edges[:, 1]] - positions[edges[:, 0]]
    delta = _wrap_delta(graph, delta)
    return np.linalg.norm(delta, axis=1)


def _wrap_delta(graph, delta):
    """Map position differences across a periodic seam to the short way round."""
    periodic = getattr(graph, "periodic", None)
    shape = getattr(graph, "shape", None)
    if periodic is None or shape is None:
        return delta
    periodic = np.broadcast_to(np.asarray(periodic, dtype=bool), (len(shape),))
    if not periodic.any():
        return delta
    spacing = np.broadcast_to(np.asarray(graph.spacing, dtype=float), (len(shape),))
    period = spacing * np.asarray(shape, dtype=float)
    delta = delta.copy()
    for axis in np.flatnonzero(periodic):
        d = delta[:, axis]
        delta[:, axis] = d - period[axis] * np.round(d / period[axis])
    return delta


def path_length(graph, nodes):
    """Euclidean length of a node path (sum of its edge lengths, seams wrapped)."""
    nodes = np.asarray(nodes, dtype=np.int64)
    if nodes.size < 2:
        return 0.0
    positions = np.asarray(graph.positions, dtype=float)
    delta = _wrap_delta(graph, np.diff(positions[nodes], axis=0))
    return float(np.linalg.norm(delta, axis=1).sum())


@dataclass
class ShortestPath:
    """A Dijkstra shortest path on the free subgraph.

    Attributes
    ----------
    reachable : bool
    nodes : ndarray of int, shape (n_steps + 1,)
        Node indices from a source node to a target node (empty when unreachable).
    length : float
        Euclidean path length (``inf`` when unreachable).
    seconds : float
        Wall time of the Dijkstra search.
    """

    reachable: bool
    nodes: np.ndarray = field(repr=False)
    length: float
    seconds: float


def shortest_path(graph, source, target, blocked=None):
    """Dijkstra shortest path from any source node to the nearest target node.

    Parameters
    ----------
    graph : Graph or GridGraph
    source, target : int or sequence of int
        Node indices (several nodes mean a set: the path starts at the best source and ends
        at the nearest target).
    blocked : ndarray of bool, shape (n_nodes,) or the grid's shape, optional

    Returns
    -------
    ShortestPath
    """
    from scipy.sparse.csgraph import dijkstra

    blocked = as_node_mask(graph, blocked)
    source = as_node_set(graph, source, "source")
    target = as_node_set(graph, target, "target")
    for name, nodes in (("source", source), ("target", target)):
        if blocked[nodes].any():
            raise ValueError(f"{name} node {nodes[blocked[nodes]][0]} lies in an obstacle")
    adjacency = free_adjacency(graph, blocked)
    start = time.perf_counter()
    distance, predecessors, _ = dijkstra(
        adjacency, indices=source, min_only=True, return_predecessors=True
    )
    seconds = time.perf_counter() - start
    best = target[np.argmin(distance[target])]
    if not np.isfinite(distance[best]):
        return ShortestPath(False, np.zeros(0, dtype=np.int64), float("inf"), seconds)
    nodes = [best]
    while predecessors[nodes[-1]] >= 0:
        nodes.append(predecessors[nodes[-1]])
    nodes = np.asarray(nodes[::-1], dtype=np.int64)
    return ShortestPath(True, nodes, float(distance[best]), seconds)


def distance_map(graph, target, blocked=None):
    """Full Dijkstra distance map to the target set: ndarray (n_nodes,), ``inf`` if unreachable."""
    from scipy.sparse.csgraph import dijkstra

    blocked = as_node_mask(graph, blocked)
    target = as_node_set(graph, target, "target")
    distance = dijkstra(free_adjacency(graph, blocked), indices=target, min_only=True)
    distance[blocked] = np.inf
    return distance


def bfs_reachable(graph, source, target, blocked=None):
    """Breadth-first search: can any target node be reached from a source node in free space?"""
    from scipy.sparse.csgraph import breadth_first_order

    blocked = as_node_mask(graph, blocked)
    source = as_node_set(graph, source, "source")
    target = as_node_set(graph, target, "target")
    if blocked[source].any() or blocked[target].any():
        return False
    adjacency = free_adjacency(graph, blocked, weights=np.ones(len(graph.edges)))
    seen = np.zeros(graph.n_nodes, dtype=bool)
    # Several source nodes are one object (coarse coding), so reaching from any of them counts.
    for start in source:
        if not seen[start]:
            order = breadth_first_order(
                adjacency, int(start), directed=False, return_predecessors=False
            )
            seen[order] = True
    return bool(seen[target].any())
