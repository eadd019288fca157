"""Aggregation rules of the hierarchy's CSR levels: which fine nodes form a coarse node.

* :func:`csr_block_aggregate`: the connected pieces of each block of cells (the nodes with
  one ``key``); the rule of grids and of graphs whose positions follow their edges.
* :func:`csr_greedy_aggregate`: the standard greedy scheme, for graphs of more than three
  dimensions that are not forests, and where cells no longer shrink a level.
* :func:`double_pairwise_aggregate` (two passes of :func:`csr_pairwise_aggregate`, Notay's
  pairwise matching by strength of connection): for forests of more than three dimensions
  (``AMGSolver.rule``), and through :func:`split_oversized` for the block aggregates that
  hold too many nodes per cell (positions that do not follow the edges).

Every aggregate is connected, which the coarse levels need to see a maze's topology (see
:mod:`planners._graph_solver` for the design and the measurements). Every kernel has a slow
twin in :mod:`planners._solver_reference`.
"""

import numpy as np

from ._csr_kernels import csr_galerkin
from ._jit import njit

__all__ = ["PAIRWISE_STRENGTH", "csr_block_aggregate", "csr_greedy_aggregate",
           "csr_pairwise_aggregate", "double_pairwise_aggregate", "find_root", "split_oversized"]


@njit
def find_root(parent, i):
    """Root of ``i`` in the union-find forest ``parent``, compressing the path to it."""
    root = i
    while parent[root] != root:
        root = parent[root]
    while parent[i] != root:  # path compression
        nxt = parent[i]
        parent[i] = root
        i = nxt
    return root


@njit
def csr_block_aggregate(indptr, indices, data, key):
    """Aggregates = connected pieces of the nodes sharing a key (a block of cells).

    Nodes with key -1 are left out (aggregate -1). Aggregates are numbered by first
    appearance, which keeps the memory order of blocks. Returns (aggregate, n_aggregates).
    """
    n = indptr.size - 1
    parent = np.arange(n)
    for i in range(n):
        if key[i] < 0:
            continue
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            if j != i and key[j] == key[i] and data[k] != 0.0:
                ri = find_root(parent, i)
                rj = find_root(parent, j)
                if ri != rj:
                    if ri < rj:
                        parent[rj] = ri
                    else:
                        parent[ri] = rj
    aggregate = np.full(n, -1, dtype=np.int64)
    count = 0
    for i in range(n):
        if key[i] < 0:
            continue
        r = find_root(parent, i)
        if aggregate[r] < 0:
            aggregate[r] = count
            count += 1
        aggregate[i] = aggregate[r]
    return aggregate, count


@njit
def csr_greedy_aggregate(indptr, indices, data):
    """Greedy aggregation (Vanek et al.): seeds take all their free neighbours, leftovers join
    the neighbouring aggregate with the strongest connection. Returns (aggregate, n_agg)."""
    n = indptr.size - 1
    aggregate = np.full(n, -1, dtype=np.int64)
    count = 0
    for i in range(n):
        if aggregate[i] >= 0:
            continue
        free = True
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            if j != i and aggregate[j] >= 0:
                free = False
                break
        if not free:
            continue
        aggregate[i] = count
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            if j != i and data[k] != 0.0:
                aggregate[j] = count
        count += 1
    first_pass = aggregate.copy()
    for i in range(n):
        if aggregate[i] >= 0:
            continue
        best = -1
        strongest = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            if j != i and first_pass[j] >= 0 and -data[k] > strongest:
                strongest = -data[k]
                best = first_pass[j]
        if best >= 0:
            aggregate[i] = best
        else:  # no aggregated neighbour: an isolated node
            aggregate[i] = count
            count += 1
    return aggregate, count


#: strength of connection of the pairwise rule: j is a strong neighbour of i when its
#: conductance is at least this fraction of i's largest (Notay 2010; pyamg's default)
PAIRWISE_STRENGTH = 0.25


@njit
def _strong(cond, rowmax_i, theta):
    return cond > 0.0 and cond >= theta * rowmax_i


@njit(inline="always")
def _bucket_append(i, c, head, tail, nxt, prv):
    """Append node ``i`` to the FIFO list of bucket ``c`` (doubly linked by nxt / prv)."""
    prv[i] = tail[c]
    if tail[c] >= 0:
        nxt[tail[c]] = i
    else:
        head[c] = i
    tail[c] = i


@njit(inline="always")
def _bucket_remove(i, c, head, tail, nxt, prv):
    """Unlink node ``i`` from the list of bucket ``c``."""
    if prv[i] >= 0:
        nxt[prv[i]] = nxt[i]
    else:
        head[c] = nxt[i]
    if nxt[i] >= 0:
        prv[nxt[i]] = prv[i]
    else:
        tail[c] = prv[i]


@njit
def csr_pairwise_aggregate(indptr, indices, data, theta):
    """One pass of pairwise aggregation (Notay, "An aggregation-based algebraic multigrid
    method", ETNA 37, 2010): every node is paired with its strongest unaggregated neighbour.

    Strong neighbours of ``i``: conductance ``-data`` at least ``theta`` times the largest
    of row ``i``. The next node taken is an unaggregated one with the fewest unaggregated
    strong neighbours (ties: the one whose count changed first, the initial order being the
    index), so that leaves and ends pair before their neighbours are taken. Its partner is
    its unaggregated strong neighbour of largest conductance (ties: the first in the row);
    with none it stays alone, except that a node with a single neighbour then joins that
    neighbour's aggregate: after its Gauss-Seidel update a pendant node's error is its
    neighbour's (with no excess), so the pair loses nothing; without it the leaves of a star
    stay alone level after level (a preferential-attachment tree of 25 000 nodes: operator
    complexity 2.14 and 20 iterations, with it 1.16 and 12).
    Aggregates are numbered in the order they are formed. Returns (aggregate, n_agg).
    """
    n = indptr.size - 1
    rowmax = np.zeros(n)
    for i in range(n):
        for k in range(indptr[i], indptr[i + 1]):
            if indices[k] != i and -data[k] > rowmax[i]:
                rowmax[i] = -data[k]
    count = np.zeros(n, dtype=np.int64)  # unaggregated strong neighbours
    for i in range(n):
        for k in range(indptr[i], indptr[i + 1]):
            if indices[k] != i and _strong(-data[k], rowmax[i], theta):
                count[i] += 1
    # bucket queue: one FIFO list per count (doubly linked), appended in index order
    head = np.full(n + 1, -1, dtype=np.int64)
    tail = np.full(n + 1, -1, dtype=np.int64)
    nxt = np.full(n, -1, dtype=np.int64)
    prv = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        _bucket_append(i, count[i], head, tail, nxt, prv)
    aggregate = np.full(n, -1, dtype=np.int64)
    alone = np.zeros(n, dtype=np.bool_)
    n_agg = 0
    low = 0
    left = n
    while left > 0:
        while head[low] < 0:
            low += 1
        i = head[low]
        best = -1
        strongest = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            if (j != i and aggregate[j] < 0 and _strong(-data[k], rowmax[i], theta)
                    and -data[k] > strongest):
                strongest = -data[k]
                best = j
        aggregate[i] = n_agg
        left -= 1
        if best >= 0:
            aggregate[best] = n_agg
            left -= 1
        else:
            alone[i] = True
        n_agg += 1
        for u in (i, best):
            if u < 0:
                continue
            _bucket_remove(u, count[u], head, tail, nxt, prv)
            for k in range(indptr[u], indptr[u + 1]):
                j = indices[k]
                if j == u or aggregate[j] >= 0 or not _strong(-data[k], rowmax[j], theta):
                    continue
                # u was a strong neighbour of j: j moves to the tail of the bucket below
                c = count[j]
                _bucket_remove(j, c, head, tail, nxt, prv)
                c -= 1
                count[j] = c
                nxt[j] = -1
                _bucket_append(j, c, head, tail, nxt, prv)
                if c < low:
                    low = c
    # pendant nodes left alone join their neighbour's aggregate
    drop = np.zeros(n_agg, dtype=np.bool_)
    first = aggregate.copy()
    for i in range(n):
        if not alone[i]:
            continue
        neighbours = 0
        other = -1
        for k in range(indptr[i], indptr[i + 1]):
            if indices[k] != i and -data[k] > 0.0:
                neighbours += 1
                other = indices[k]
        if neighbours == 1:
            drop[aggregate[i]] = True
            aggregate[i] = first[other]
    renumber = np.empty(n_agg, dtype=np.int64)
    kept = 0
    for a in range(n_agg):
        renumber[a] = kept
        if not drop[a]:
            kept += 1
    for i in range(n):
        aggregate[i] = renumber[aggregate[i]]
    return aggregate, kept


def double_pairwise_aggregate(indptr, indices, data, passes=2, theta=PAIRWISE_STRENGTH):
    """``passes`` pairwise passes (:func:`csr_pairwise_aggregate`), each on the Galerkin
    graph of the last: aggregates of about ``2**passes`` nodes, each connected (Notay's
    double pairwise aggregation). Returns (aggregate, n_agg)."""
    n = indptr.size - 1
    aggregate = np.arange(n, dtype=np.int64)
    n_agg = n
    for done in range(1, passes + 1):
        pairs, n_pairs = csr_pairwise_aggregate(indptr, indices, data, theta)
        aggregate = pairs[aggregate]
        # nothing paired (no edges left): another pass would not pair either
        if done == passes or n_pairs == n_agg:
            return aggregate, n_pairs
        zero = np.zeros(n_agg)  # only the conductances between pairs are needed
        indptr, indices, data, _, _ = csr_galerkin(
            indptr, indices, data, zero, zero, pairs, n_pairs
        )
        n_agg = n_pairs
    return aggregate, n_agg


def split_oversized(indptr, indices, data, aggregate, n_aggregates, max_size):
    """Aggregate again, by connectivity, the aggregates of more than ``max_size`` nodes.

    The members of every oversized aggregate are aggregated by double pairwise aggregation
    (:func:`double_pairwise_aggregate`) over the edges inside that aggregate only, so the
    pieces are connected and never mix two aggregates; the other aggregates stay as they
    are. Used after the ``"blocks"`` rule on a general graph, whose position cells can
    gather a long connected run of nodes that the positions do not follow (a chain with
    random positions: one aggregate of the whole chain, a coarse space of the constants).

    Returns (aggregate, n_aggregates, n_split): numbered by first appearance (the memory
    order, as :func:`csr_block_aggregate` numbers); ``n_split`` oversized aggregates were
    split (0: the input itself is returned).
    """
    assigned = aggregate >= 0
    size = np.bincount(aggregate[assigned], minlength=n_aggregates)
    oversized = size > max_size
    n_split = int(np.count_nonzero(oversized))
    if n_split == 0:
        return aggregate, n_aggregates, 0
    n = indptr.size - 1
    inside = assigned.copy()
    inside[assigned] = oversized[aggregate[assigned]]
    members = np.flatnonzero(inside)
    local = np.full(n, -1, dtype=np.int64)
    local[members] = np.arange(members.size)
    row = np.repeat(np.arange(n), np.diff(indptr))
    col = indices.astype(np.int64)
    keep = inside[row] & (aggregate[row] == aggregate[col]) & (data != 0.0) & (row != col)
    sub_indptr = np.zeros(members.size + 1, dtype=np.int64)
    np.cumsum(np.bincount(local[row[keep]], minlength=members.size), out=sub_indptr[1:])
    sub_indices = local[col[keep]].astype(np.int32)  # CSRLevel's dtypes: the same compilation
    pieces, _ = double_pairwise_aggregate(sub_indptr, sub_indices, data[keep])
    label = aggregate.copy()
    label[members] = n_aggregates + pieces  # ids past those of the aggregates that stay
    # number by first appearance
    seen, first = np.unique(label[assigned], return_index=True)
    renumber = np.empty(seen.size, dtype=np.int64)
    renumber[np.argsort(first)] = np.arange(seen.size)
    label[assigned] = renumber[np.searchsorted(seen, label[assigned])]
    return label, int(seen.size), n_split
