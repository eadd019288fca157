"""Factorising the small symmetric positive definite systems of the local first guesses.

A ball of free space in a maze's corridor (:mod:`planners._local_ball`) is a strip a few
cells wide: ordered by reverse Cuthill-McKee its matrix is a band as wide as the corridor,
and a banded Cholesky (LAPACK's ``pbtrf``) costs ``n w^2`` for ``n`` cells and bandwidth
``w``. SuperLU's sparse LU with a minimum-degree ordering, which suits a square box or a
diamond in the open (where the band is as wide as the region), spends most of its time on
the ordering at these sizes. Measured (1024^2 and 512^2 serpentine, corridors 8 wide, one
core, best of 20): a ball of 975 cells, bandwidth 9: 0.63 ms (splu) against 0.06 (ordering)
+ 0.17 ms (banded); 2 019 cells, bandwidth 8: 1.47 against 0.09 + 0.30 ms, and 0.27 ms in
all for :func:`factor_spd` once the band's fill was compiled.

:func:`factor_spd` takes the band where ``n (w + 1)^2`` is below :data:`BANDED_MAX_WORK`,
else the sparse LU; both answer ``solve(b)`` for a vector or the columns of a matrix.
"""

import numpy as np

from ._jit import njit

__all__ = ["BANDED_MAX_WORK", "BandedCholesky", "factor_spd"]

#: largest ``n (w + 1)^2`` factorised as a band (about a millisecond of ``pbtrf``); above,
#: a sparse LU, whose minimum-degree fill grows slower than the band in two or more
#: dimensions
BANDED_MAX_WORK = 2_000_000


class BandedCholesky:
    """The Cholesky factor of a symmetric positive definite ``matrix`` (scipy sparse), in
    LAPACK's upper band storage after the ordering ``perm``.

    Raises ``numpy.linalg.LinAlgError`` where the matrix is not positive definite.
    """

    def __init__(self, matrix, perm, bandwidth, position=None):
        from scipy.linalg import cholesky_banded

        if position is None:
            position = np.empty_like(perm)
            position[perm] = np.arange(perm.size)
        band = np.zeros((bandwidth + 1, perm.size))
        _fill_band(matrix.indptr, matrix.indices, matrix.data, position, band)
        self.perm = perm
        self.bandwidth = bandwidth
        self._factor = cholesky_banded(band, lower=False, check_finite=False)

    def solve(self, b):
        """``matrix^-1 b`` for ``b`` of shape (n,) or (n, k)."""
        from scipy.linalg import cho_solve_banded

        b = np.asarray(b, dtype=float)
        out = np.empty_like(b)
        out[self.perm] = cho_solve_banded((self._factor, False), b[self.perm],
                                          check_finite=False)
        return out


def factor_spd(matrix, max_work=BANDED_MAX_WORK):
    """A factor of the symmetric positive definite ``matrix`` (scipy sparse, CSC or CSR)
    with ``solve(b)``: a :class:`BandedCholesky` in the order of reverse Cuthill-McKee
    where its band is narrow enough (``n (w + 1)^2 <= max_work``), else SuperLU's sparse LU
    (symmetric mode, no pivoting, minimum degree on A + A^T)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import reverse_cuthill_mckee
    from scipy.sparse.linalg import splu

    matrix = sp.csc_matrix(matrix)
    matrix.sum_duplicates()  # (nothing to do where the format is canonical, as here)
    n = matrix.shape[0]
    # a symmetric CSC matrix's arrays are its CSR arrays as well: no conversion
    pattern = sp.csr_matrix((matrix.data, matrix.indices, matrix.indptr), shape=matrix.shape)
    perm = reverse_cuthill_mckee(pattern, symmetric_mode=True).astype(np.int64)
    position = np.empty_like(perm)
    position[perm] = np.arange(n)
    bandwidth = int(_bandwidth(matrix.indptr, matrix.indices, position))
    if n * (bandwidth + 1) ** 2 <= max_work:
        return BandedCholesky(matrix, perm, bandwidth, position)
    return splu(matrix, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                options={"SymmetricMode": True})


@njit
def _bandwidth(indptr, indices, position):
    """Largest ``|position[row] - position[column]|`` over the entries of a CSC matrix."""
    width = 0
    for col in range(indptr.size - 1):
        for k in range(indptr[col], indptr[col + 1]):
            width = max(width, abs(position[indices[k]] - position[col]))
    return width


@njit
def _fill_band(indptr, indices, data, position, band):
    """LAPACK's upper band storage of the symmetric CSC matrix in the order ``position``:
    ``band[w + i - j, j] = A[i, j]`` for ``i <= j`` (rows and columns renumbered)."""
    w = band.shape[0] - 1
    for col in range(indptr.size - 1):
        j = position[col]
        for k in range(indptr[col], indptr[col + 1]):
            i = position[indices[k]]
            if i <= j:
                band[w + i - j, j] = data[k]
