"""Slow, obviously correct NumPy/scipy twins of the solver kernels (used by the tests).

Each function states which kernel it mirrors. Nothing here is fast or used by the solvers.
"""

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse import csgraph

__all__ = [
    "stencil_csr",
    "red_black_numpy",
    "smooth_restrict_numpy",
    "prolong_smooth_numpy",
    "block_pieces_numpy",
    "galerkin_scipy",
    "gauss_seidel_scipy",
    "greedy_aggregate_python",
    "canonical_partition",
    "pairwise_reference",
    "double_pairwise_reference",
]


def stencil_csr(diag, conductances):
    """The operator of a structured level (``GridLevel``) as a scipy CSR matrix.

    ``conductances[a][cell]`` couples ``cell`` with its +1 neighbour along axis ``a``, wrapped
    (mirrors ``grid*_matvec``/``grid*_residual``/``grid_galerkin``).
    """
    shape = diag.shape
    n = diag.size
    idx = np.arange(n).reshape(shape)
    rows, cols, vals = [], [], []
    for a, c in enumerate(conductances):
        nbr = np.roll(idx, -1, axis=a)
        on = c != 0
        rows += [idx[on], nbr[on]]
        cols += [nbr[on], idx[on]]
        vals += [-c[on], -c[on]]
    rows = np.concatenate(rows + [np.arange(n)])
    cols = np.concatenate(cols + [np.arange(n)])
    vals = np.concatenate(vals + [diag.reshape(-1)])
    return sp.csr_matrix((vals, (rows, cols)), shape=(n, n))


def red_black_numpy(x, b, inv_diag, conductances, reverse):
    """Red-black Gauss-Seidel with colour masks and ``np.roll`` (mirrors ``grid*_red_black``
    where the colours are independent: non-periodic axes or even periodic ones)."""
    x = x.copy()
    shape = x.shape
    colour = np.indices(shape).sum(axis=0) % 2
    for c in (1, 0) if reverse else (0, 1):
        total = b.copy()
        for a, cond in enumerate(conductances):
            total += cond * np.roll(x, -1, axis=a) + np.roll(cond, 1, axis=a) * np.roll(x, 1, a)
        mask = colour == c
        x[mask] = (total * inv_diag)[mask]
    return x


def _inverse_diagonal(diag):
    pos = diag > 0
    return np.where(pos, 1.0 / np.where(pos, diag, 1.0), 0.0)


def smooth_restrict_numpy(x, b, diag, conductances, sweeps, aggregate, n_agg):
    """``sweeps`` red-black sweeps, then ``P^T (b - A x)`` (mirrors ``grid*_smooth_restrict``).

    Returns (smoothed x, restricted residual of shape (n_agg,)).
    """
    for _ in range(sweeps):
        x = red_black_numpy(x, b, _inverse_diagonal(diag), conductances, False)
    r = b.reshape(-1) - stencil_csr(diag, conductances) @ x.reshape(-1)
    agg = aggregate.reshape(-1)
    keep = agg >= 0
    return x, np.bincount(agg[keep], weights=r[keep], minlength=n_agg)


def prolong_smooth_numpy(x, b, diag, conductances, sweeps, aggregate, coarse, scale):
    """``x + scale P coarse``, then ``sweeps`` reverse red-black sweeps (mirrors
    ``grid*_prolong_smooth``)."""
    agg = aggregate.reshape(x.shape)
    x = x + np.where(agg >= 0, scale * coarse[np.maximum(agg, 0)], 0.0)
    for _ in range(sweeps):
        x = red_black_numpy(x, b, _inverse_diagonal(diag), conductances, True)
    return x


def block_pieces_numpy(active, conductances):
    """Connected pieces of each 2x2(x2) block of active cells (mirrors
    ``planners._block_aggregate._aggregate_generic``), as a label per cell (-1 inactive)."""
    shape = active.shape
    n = active.size
    idx = np.arange(n).reshape(shape)
    block = np.zeros(shape, dtype=np.int64)
    for a in range(len(shape)):
        coord = np.indices(shape)[a] // 2
        block = block * ((shape[a] + 1) // 2) + coord
    rows, cols = [], []
    for a, c in enumerate(conductances):
        nbr = np.roll(idx, -1, axis=a)
        same = (block == np.roll(block, -1, axis=a)) & (c != 0) & active & np.roll(active, -1, a)
        rows.append(idx[same])
        cols.append(nbr[same])
    rows = np.concatenate(rows)
    cols = np.concatenate(cols)
    g = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(n, n))
    _, labels = csgraph.connected_components(g, directed=False)
    labels = labels.astype(np.int64)
    labels[~active.reshape(-1)] = -1
    return labels


def canonical_partition(labels):
    """Relabel a partition by first appearance (-1 stays -1), to compare two partitions."""
    labels = np.asarray(labels)
    out = np.full(labels.size, -1, dtype=np.int64)
    seen = {}
    for i, v in enumerate(labels.reshape(-1)):
        if v < 0:
            continue
        if v not in seen:
            seen[v] = len(seen)
        out[i] = seen[v]
    return out


def galerkin_scipy(matrix, aggregate, n_aggregates):
    """``P^T A P`` with piecewise-constant ``P`` (mirrors ``csr_galerkin``/``grid_galerkin``)."""
    keep = aggregate >= 0
    rows = np.flatnonzero(keep)
    p = sp.csr_matrix(
        (np.ones(rows.size), (rows, aggregate[keep])), shape=(aggregate.size, n_aggregates)
    )
    return (p.T @ matrix @ p).tocsr()


def gauss_seidel_scipy(matrix, x, b, reverse):
    """One Gauss-Seidel sweep: solve ``(D + L) x' = b - U x`` (forward) or the transpose
    splitting (backward), mirrors ``csr_gauss_seidel``."""
    m = matrix.tocsr()
    lower = sp.tril(m, k=0).tocsr()
    upper = sp.triu(m, k=1).tocsr()
    if reverse:
        lower, upper = sp.triu(m, k=0).tocsr(), sp.tril(m, k=-1).tocsr()
        return spla.spsolve_triangular(lower, b - upper @ x, lower=False)
    return spla.spsolve_triangular(lower, b - upper @ x, lower=True)


def greedy_aggregate_python(matrix):
    """Greedy aggregation in plain Python (mirrors ``csr_greedy_aggregate``)."""
    m = matrix.tocsr()
    n = m.shape[0]
    nbrs = [
        [
            (int(j), float(v))
            for j, v in zip(
                m.indices[m.indptr[i] : m.indptr[i + 1]],
                m.data[m.indptr[i] : m.indptr[i + 1]],
                strict=True,
            )
            if j != i
        ]
        for i in range(n)
    ]
    aggregate = [-1] * n
    count = 0
    for i in range(n):
        if aggregate[i] >= 0 or any(aggregate[j] >= 0 for j, _ in nbrs[i]):
            continue
        aggregate[i] = count
        for j, v in nbrs[i]:
            if v != 0.0:
                aggregate[j] = count
        count += 1
    first = list(aggregate)
    for i in range(n):
        if aggregate[i] >= 0:
            continue
        best, strongest = -1, 0.0
        for j, v in nbrs[i]:
            if first[j] >= 0 and -v > strongest:
                strongest, best = -v, first[j]
        if best >= 0:
            aggregate[i] = best
        else:
            aggregate[i] = count
            count += 1
    return np.array(aggregate, dtype=np.int64), count


def pairwise_reference(matrix, theta):
    """One pairwise pass in plain Python (mirrors ``csr_pairwise_aggregate``).

    Repeatedly takes the unaggregated node with the smallest (unaggregated strong
    neighbours, time its count last changed), by a scan of all nodes; pairs it with its
    strongest unaggregated strong neighbour (first in the row on ties); then pendant
    nodes left alone join their neighbour's aggregate.
    """
    m = sp.csr_matrix(matrix)
    m.sort_indices()
    n = m.shape[0]
    nbrs = [
        [(int(j), -float(v)) for j, v in zip(m.indices[m.indptr[i] : m.indptr[i + 1]],
                                            m.data[m.indptr[i] : m.indptr[i + 1]],
                                            strict=True) if j != i]
        for i in range(n)
    ]
    rowmax = [max([c for _, c in row if c > 0], default=0.0) for row in nbrs]

    def strong(i, c):
        return c > 0 and c >= theta * rowmax[i]

    count = [sum(strong(i, c) for _, c in nbrs[i]) for i in range(n)]
    changed = list(range(n))
    clock = n
    aggregate = [-1] * n
    alone = []
    n_agg = 0
    while any(a < 0 for a in aggregate):
        i = min((u for u in range(n) if aggregate[u] < 0), key=lambda u: (count[u], changed[u]))
        best, strongest = -1, 0.0
        for j, c in nbrs[i]:
            if aggregate[j] < 0 and strong(i, c) and c > strongest:
                best, strongest = j, c
        aggregate[i] = n_agg
        if best >= 0:
            aggregate[best] = n_agg
        else:
            alone.append(i)
        n_agg += 1
        for u in (i, best) if best >= 0 else (i,):
            for j, c in nbrs[u]:
                if aggregate[j] < 0 and strong(j, c):
                    count[j] -= 1
                    changed[j] = clock
                    clock += 1
    first = list(aggregate)
    for i in alone:
        linked = [j for j, c in nbrs[i] if c > 0]
        if len(linked) == 1:
            aggregate[i] = first[linked[0]]
    order = {label: k for k, label in enumerate(sorted(set(aggregate)))}  # as formed
    return np.array([order[a] for a in aggregate], dtype=np.int64), len(order)


def double_pairwise_reference(matrix, theta):
    """Two pairwise passes, the second on the scipy Galerkin graph of the first (mirrors
    ``double_pairwise_aggregate``)."""
    first, n_first = pairwise_reference(matrix, theta)
    coarse = galerkin_scipy(sp.csr_matrix(matrix), first, n_first)
    second, n_second = pairwise_reference(coarse, theta)
    return second[first], n_second
