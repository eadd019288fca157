"""Occupancy of discretisation points by the plant and the goal (coarse coding).

The paper lets an object occupy several discretisation points with graded weights, which
gives smoother control. A source or sink is given as one node index, a sequence of indices
(equal weights), a boolean mask, or a non-negative weight vector over all nodes; it is turned
into a weight vector of unit total. The source may also be ``"free"``: the inflow spread
equally over every free node (see "Inflow everywhere" in :mod:`planners._solve`), resolved
against the obstacles of each solve.
"""

import numpy as np

__all__ = ["node_weights", "resolve_free", "free_source_info", "FREE_SOURCE"]

#: ``source="free"``: the inflow spread equally over every free node
FREE_SOURCE = "free"


def resolve_free(spec, blocked, name):
    """``~blocked`` (a mask of every free node) where ``spec`` is ``"free"`` and ``name`` the
    source; any other string is a TypeError naming ``name``; anything else is returned."""
    if isinstance(spec, str):
        if name == "source" and spec == FREE_SOURCE:
            return ~np.asarray(blocked, dtype=bool)
        allowed = " or 'free'" if name == "source" else ""
        raise TypeError(f"{name} must be a node index, indices or weights{allowed}, got {spec!r}")
    return spec


def free_source_info(spec):
    """What a result's ``info`` records of a source given as ``"free"`` (there is no plant
    to start a path from, see :func:`planners.descent_path`), else nothing."""
    return {"source": FREE_SOURCE} if isinstance(spec, str) and spec == FREE_SOURCE else {}


def node_weights(spec, n_nodes, name):
    """Weight vector of unit total, ndarray of shape (n_nodes,).

    Parameters
    ----------
    spec : int, sequence of int, bool mask of shape (n_nodes,), or float array of shape (n_nodes,)
    n_nodes : int
    name : str
        Argument name used in error messages ("source", "sink").
    """
    if isinstance(spec, bool | np.bool_):
        raise TypeError(f"{name} must be a node index, indices or weights, got a bool")
    arr = np.asarray(spec)
    if arr.dtype == object or arr.dtype.kind not in "biuf":
        raise TypeError(
            f"{name} must be a node index, indices or weights, got {type(spec).__name__}"
        )
    weights = np.zeros(n_nodes)
    if arr.dtype.kind in "iu":
        idx = arr.reshape(-1).astype(np.int64)
        if idx.size == 0:
            raise ValueError(f"{name} must name at least one node")
        if idx.min() < 0 or idx.max() >= n_nodes:
            raise ValueError(f"{name} node index out of range [0, {n_nodes})")
        nodes = np.unique(idx)
        # equal weights 1/k, written at the k nodes only: no pass over the n-long vector,
        # whose untouched pages then cost nothing (a plant move at 1024^2: ~3 ms less)
        weights[nodes] = 1.0 / nodes.size
        return weights
    if arr.dtype.kind == "b":
        if arr.shape != (n_nodes,):
            raise ValueError(f"{name} mask must have shape ({n_nodes},), got {arr.shape}")
        weights[arr] = 1.0
    else:
        if arr.shape != (n_nodes,):
            raise ValueError(
                f"{name} weights must have shape ({n_nodes},), got {arr.shape} "
                "(pass node indices as integers)"
            )
        if not np.all(np.isfinite(arr)) or np.any(arr < 0):
            raise ValueError(f"{name} weights must be finite and non-negative")
        weights[:] = arr
    total = weights.sum()
    if not total > 0:
        raise ValueError(f"{name} must have positive total weight")
    return weights / total
