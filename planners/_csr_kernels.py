"""The compiled kernels of a CSR level of the aggregation hierarchy.

A level stores its operator as A = diag(diagonal) + offdiag, the off-diagonal
part in CSR (entries -conductance), plus ``excess`` = row sums of A (zero for a pure Neumann
Laplacian, the conductance to clamped nodes with Dirichlet). Products are evaluated in
difference form, (A x)_i = excess_i x_i + sum_j c_ij (x_i - x_j): neighbouring activities are
close, so their difference is exact in floating point and the residual keeps its accuracy
when the map itself is large (long mazes), where D x - W x would cancel catastrophically.
The entries are indexed as unsigned: numba wraps negative signed indices, and that check in
the inner loops cost 17 % of a Gauss-Seidel sweep and 40 % of a product (262 144 rows).

Every kernel has a slow NumPy/scipy twin in :mod:`planners._solver_reference`.
"""

import numpy as np

from ._jit import njit

__all__ = ["csr_galerkin", "csr_gauss_seidel", "csr_matvec", "csr_residual",
           "csr_residual_restrict", "members_of", "prolong_add", "sort_row"]


@njit
def csr_matvec(indptr, indices, data, excess, x, out):
    """out = A x (difference form); returns x . out."""
    n = indptr.size - 1
    acc = 0.0
    for i in range(n):
        xi = x[i]
        s = excess[i] * xi
        for k in range(np.uint64(indptr[i]), np.uint64(indptr[i + 1])):
            s -= data[k] * (xi - x[np.uint64(indices[k])])
        out[i] = s
        acc += s * xi
    return acc


@njit
def csr_residual(indptr, indices, data, excess, x, b, out):
    """out = b - A x (difference form)."""
    n = indptr.size - 1
    for i in range(n):
        xi = x[i]
        s = b[i] - excess[i] * xi
        for k in range(np.uint64(indptr[i]), np.uint64(indptr[i + 1])):
            s += data[k] * (xi - x[np.uint64(indices[k])])
        out[i] = s


@njit
def csr_residual_restrict(indptr, indices, data, excess, x, b, aggregate, coarse):
    """coarse = P^T (b - A x) without storing the fine residual."""
    coarse[:] = 0.0
    n = indptr.size - 1
    for i in range(n):
        a = aggregate[i]
        if a < 0:
            continue
        xi = x[i]
        s = b[i] - excess[i] * xi
        for k in range(np.uint64(indptr[i]), np.uint64(indptr[i + 1])):
            s += data[k] * (xi - x[np.uint64(indices[k])])
        coarse[a] += s


@njit
def csr_gauss_seidel(indptr, indices, data, inv_diag, x, b, reverse):
    """One Gauss-Seidel sweep in place, forward or backward (its adjoint)."""
    n = indptr.size - 1
    for ii in range(n):
        i = n - 1 - ii if reverse else ii
        s = b[i]
        for k in range(np.uint64(indptr[i]), np.uint64(indptr[i + 1])):
            s -= data[k] * x[np.uint64(indices[k])]
        x[i] = s * inv_diag[i]


@njit
def prolong_add(aggregate, coarse, fine, scale):
    """fine += scale * P coarse."""
    for i in range(aggregate.size):
        a = aggregate[i]
        if a >= 0:
            fine[i] += scale * coarse[a]


@njit
def members_of(aggregate, n_aggregates):
    """Counting sort of nodes by aggregate: (pointer (n_agg+1,), members (n_assigned,))."""
    count = np.zeros(n_aggregates + 1, dtype=np.int64)
    for i in range(aggregate.size):
        if aggregate[i] >= 0:
            count[aggregate[i] + 1] += 1
    for a in range(n_aggregates):
        count[a + 1] += count[a]
    fill = count[:-1].copy()
    members = np.empty(count[n_aggregates], dtype=np.int64)
    for i in range(aggregate.size):
        a = aggregate[i]
        if a >= 0:
            members[fill[a]] = i
            fill[a] += 1
    return count, members


@njit
def sort_row(indices, data, lo, hi):
    """Sort the entries ``lo:hi`` of a CSR row by column, ``data`` alongside."""
    for a in range(lo + 1, hi):  # insertion sort; rows are short
        col = indices[a]
        val = data[a]
        b = a - 1
        while b >= lo and indices[b] > col:
            indices[b + 1] = indices[b]
            data[b + 1] = data[b]
            b -= 1
        indices[b + 1] = col
        data[b + 1] = val


@njit
def csr_galerkin(indptr, indices, data, diagonal, excess, aggregate, n_aggregates):
    """Coarse operator P^T A P for piecewise-constant P.

    Returns (indptr, indices (int32), data, diagonal, excess) of the coarse level: coarse
    off-diagonals are the summed conductances between aggregates, coarse diagonals the summed
    fine diagonals minus twice the conductance inside the aggregate.
    """
    ptr, members = members_of(aggregate, n_aggregates)
    marker = np.full(n_aggregates, -1, dtype=np.int64)
    position = np.zeros(n_aggregates, dtype=np.int64)
    c_diag = np.zeros(n_aggregates)
    c_excess = np.zeros(n_aggregates)
    c_indptr = np.zeros(n_aggregates + 1, dtype=np.int64)
    for big in range(n_aggregates):  # pass 1: count distinct coarse neighbours
        cnt = 0
        for m in range(ptr[big], ptr[big + 1]):
            i = members[m]
            for k in range(indptr[i], indptr[i + 1]):
                other = aggregate[indices[k]]
                if other >= 0 and other != big and marker[other] != big:
                    marker[other] = big
                    cnt += 1
        c_indptr[big + 1] = c_indptr[big] + cnt
    c_indices = np.empty(c_indptr[n_aggregates], dtype=np.int32)
    c_data = np.zeros(c_indptr[n_aggregates])
    marker[:] = -1
    for big in range(n_aggregates):  # pass 2: accumulate
        nxt = c_indptr[big]
        for m in range(ptr[big], ptr[big + 1]):
            i = members[m]
            c_diag[big] += diagonal[i]
            c_excess[big] += excess[i]
            for k in range(indptr[i], indptr[i + 1]):
                other = aggregate[indices[k]]
                if other < 0:
                    continue
                if other == big:
                    c_diag[big] += data[k]
                    continue
                if marker[other] != big:
                    marker[other] = big
                    position[other] = nxt
                    c_indices[nxt] = other
                    nxt += 1
                c_data[position[other]] += data[k]
        sort_row(c_indices, c_data, c_indptr[big], nxt)
    return c_indptr, c_indices, c_data, c_diag, c_excess
