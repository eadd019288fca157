"""Multigrid on regular grids: a structured finest level under an aggregation hierarchy.

The finest level, which costs most, is the grid itself: a (2d+1)-point stencil with one
conductance array per axis (zero where an edge is cut by an obstacle, at a non-periodic border,
or leads out of the solved region; the wrap conductance on a periodic axis) and red-black
Gauss-Seidel smoothing, with no index arrays to load. 1-D grids run as (1, n). The first coarse
level aggregates the connected pieces of each 2 x 2 (x 2) block of cells; from there the coarse
levels are CSR matrices aggregated the same way on the halved block coordinates (see
:mod:`planners._graph_solver` for the design and why aggregates must be connected). Grids with
more than three axes start from the CSR level directly.

The fine-level sweep: within one colour every interior cell depends only on the other colour,
so a row's update is computed for the whole row in one contiguous loop (which LLVM turns into
SIMD) and stored for that colour by a strided copy; the ``2 * sweeps`` half-sweeps, the
residual restriction (after the pre-sweeps) and the prolongation (before the post-sweeps) are
pipelined over the rows (planes in 3-D), so the arrays stream through memory once per
smoothing step; the cycle's first half-sweep starts from zero by itself (red cells b / d).
All of this is bit-identical to the plain sweeps one after another (twins in the tests).

Measured on the shared 2-core machine (same session, the commit before these changes against
them, twice each; min of 5 cold ``solve_activity(..., method="multigrid", rtol=1e-8)``):
1024^2 random blocks 0.545-0.548 s -> 0.489-0.530 s (9 iterations), serpentine 0.461-0.478 s
-> 0.433-0.473 s (7), 128^3 1.07-1.23 s -> 1.11-1.14 s (8): a few per cent, of the order of
the machine's noise. ``benchmarks/bench_planners.py`` (a quieter run): 0.521 s = 857 measured
sweeps at 1024^2 blocks, 0.450 s = 737 on the serpentine, 1.049 s = 618 at 128^3.
Where the time goes at 1024^2 (blocks): one preconditioner
application ~34 ms = ~57 numba 5-point sweeps (0.6 ms each), of which the fine level ~18 ms
(four red-black sweeps at ~2.7 ms, compute-bound: the stencil has five coefficient arrays),
the two W visits of the CSR levels ~16 ms (8 ms each: level 1 has 215k nodes, a CSR
Gauss-Seidel sweep there costs 1.1 ms); CG vectors and A p ~5 ms; set-up ~0.1 s, problem
assembly ~0.05 s. At 128^3 one application costs ~88 ms, ~72 ms of it on the fine level (the
2 x 2 x 2 coarsening makes the CSR levels cheap), set-up ~0.16 s.

Tried and dropped (measured): a V-cycle below the first one or two coarse levels (1024^2
blocks 9 -> 11-16 iterations; serpentine 7 -> 28-141: the maze needs the W-cycle all the way
down); one fine sweep (9 -> 12 iterations, no faster), three (no fewer iterations), two coarse
sweeps (no fewer iterations), correction scale 1.8 (one iteration more); a single-precision
cycle (``cycle_dtype``, off by default: no gain in 2-D, ~20% in 3-D but flexible CG and float32
coarse levels for a gain within the noise of the 2-D cases) and a colour-ordered renumbering
of the coarse levels (removed) measured no faster.
"""

import time

import numpy as np

from . import _grid3_kernels as g3
from ._graph_solver import AggregationHierarchy, CSRLevel, _sort_row, pcg
from ._grid import GridGraph
from ._grid3_kernels import edge_mask
from ._jit import njit
from ._solver_base import ActivitySolver

__all__ = ["GridMultigridSolver", "grid_conductances"]


# ---------------------------------------------------------------------------------------
# structured kernels. Per-axis conductance c_a[cell] couples the cell with its +1 neighbour
# along axis a, wrapped at the end; it is zero where there is no such edge (obstacle, border
# of a non-periodic axis, outside the solved region), so one code path serves all cases and
# the wrap indices below are harmless on non-periodic axes. The innermost axis has its two
# border cells peeled off so that the interior loop is branch-free (and vectorises).
# ---------------------------------------------------------------------------------------
@njit(inline="always")
def _nsum2(x, c0, c1, i, im, ip, j, jm, jp):
    return c0[i, j] * x[ip, j] + c0[im, j] * x[im, j] + c1[i, j] * x[i, jp] + c1[i, jm] * x[i, jm]


@njit(inline="always")
def _dsum2(x, c0, c1, i, im, ip, j, jm, jp):
    xi = x[i, j]
    return (
        c0[i, j] * (xi - x[ip, j])
        + c0[im, j] * (xi - x[im, j])
        + c1[i, j] * (xi - x[i, jp])
        + c1[i, jm] * (xi - x[i, jm])
    )


@njit(inline="always")
def _dsum3(x, c0, c1, c2, i, im, ip, j, jm, jp, k, km, kp):
    xi = x[i, j, k]
    return (
        c0[i, j, k] * (xi - x[ip, j, k])
        + c0[im, j, k] * (xi - x[im, j, k])
        + c1[i, j, k] * (xi - x[i, jp, k])
        + c1[i, jm, k] * (xi - x[i, jm, k])
        + c2[i, j, k] * (xi - x[i, j, kp])
        + c2[i, j, km] * (xi - x[i, j, km])
    )


@njit(inline="always")
def _nsum3(x, c0, c1, c2, i, im, ip, j, jm, jp, k, km, kp):
    return (
        c0[i, j, k] * x[ip, j, k]
        + c0[im, j, k] * x[im, j, k]
        + c1[i, j, k] * x[i, jp, k]
        + c1[i, jm, k] * x[i, jm, k]
        + c2[i, j, k] * x[i, j, kp]
        + c2[i, j, km] * x[i, j, km]
    )


@njit
def grid2_matvec(x, excess, c0, c1, out):
    """out = A x (2-D); returns x . out (the CG curvature p.Ap for free)."""
    n0, n1 = x.shape
    acc = 0.0
    for i in range(n0):
        im = i - 1 if i > 0 else n0 - 1
        ip = i + 1 if i < n0 - 1 else 0
        v = excess[i, 0] * x[i, 0] + _dsum2(x, c0, c1, i, im, ip, 0, n1 - 1, 1 % n1)
        out[i, 0] = v
        acc += v * x[i, 0]
        for j in range(1, n1 - 1):
            v = excess[i, j] * x[i, j] + _dsum2(x, c0, c1, i, im, ip, j, j - 1, j + 1)
            out[i, j] = v
            acc += v * x[i, j]
        if n1 > 1:
            j = n1 - 1
            v = excess[i, j] * x[i, j] + _dsum2(x, c0, c1, i, im, ip, j, j - 1, 0)
            out[i, j] = v
            acc += v * x[i, j]
    return acc


@njit
def grid2_residual(x, b, excess, c0, c1, out):
    """out = b - A x (2-D)."""
    for i in range(x.shape[0]):
        _residual_row2(x, b, excess, c0, c1, i, out[i])


@njit
def grid2_residual_restrict(x, b, excess, c0, c1, aggregate, coarse):
    """coarse = P^T (b - A x) (2-D), without storing the fine residual."""
    coarse[:] = 0.0
    tmp = np.empty_like(x[0])
    for i in range(x.shape[0]):
        _restrict_row2(x, b, excess, c0, c1, aggregate, coarse, i, tmp)


@njit(inline="always")
def _rb_row2(x, b, inv_diag, c0, c1, i, colour, reverse, tmp):
    """One colour of one row of a 2-D red-black sweep (see :func:`grid2_red_black`)."""
    n0, n1 = x.shape
    im = i - 1 if i > 0 else n0 - 1
    ip = i + 1 if i < n0 - 1 else 0
    first = (colour + i) % 2
    last = n1 - 1 if (n1 - 1 - first) % 2 == 0 else n1 - 2
    lo = first if first > 0 else 2  # interior cells: skip the border j = 0 ...
    hi = last if last < n1 - 1 else last - 2  # ... and j = n1 - 1
    do_first = first == 0
    do_last = last == n1 - 1 and n1 > 1
    if reverse and do_last:
        j = n1 - 1
        x[i, j] = (b[i, j] + _nsum2(x, c0, c1, i, im, ip, j, j - 1, 0)) * inv_diag[i, j]
    if not reverse and do_first:
        x[i, 0] = (b[i, 0] + _nsum2(x, c0, c1, i, im, ip, 0, n1 - 1, 1 % n1)) * inv_diag[i, 0]
    # The interior cells of one colour depend only on the other colour, so the update is
    # computed for the whole interior in one contiguous (SIMD) loop and stored for this colour
    # by a strided copy; the same expression per cell, so the result is bit-identical to the
    # cell-by-cell loop, and faster than a stride-2 loop, which does not vectorise.
    for j in range(1, n1 - 1):
        tmp[j] = (b[i, j] + _nsum2(x, c0, c1, i, im, ip, j, j - 1, j + 1)) * inv_diag[i, j]
    for j in range(lo, hi + 1, 2):
        x[i, j] = tmp[j]
    if reverse and do_first:
        x[i, 0] = (b[i, 0] + _nsum2(x, c0, c1, i, im, ip, 0, n1 - 1, 1 % n1)) * inv_diag[i, 0]
    if not reverse and do_last:
        j = n1 - 1
        x[i, j] = (b[i, j] + _nsum2(x, c0, c1, i, im, ip, j, j - 1, 0)) * inv_diag[i, j]


@njit
def _wraps_axis0(c0):
    """Whether any edge wraps around axis 0 (a periodic first axis with an open seam)."""
    last = c0[c0.shape[0] - 1]
    for v in last.ravel():
        if v != 0.0:
            return True
    return False


@njit
def grid2_red_black(x, b, inv_diag, c0, c1, reverse, sweeps=1):
    """``sweeps`` red-black Gauss-Seidel sweeps in place (2-D): red then black, or (reverse)
    the exact adjoint, black then red with the rows and border cells in reverse order.

    On an odd periodic axis two wrap neighbours share a colour; the reverse sweep also reverses
    the order of rows and of the two border cells, so the pair of sweeps stays symmetric.

    The ``2 * sweeps`` half-sweeps are pipelined over the rows: half-sweep ``s`` runs on row
    ``r - s`` right after half-sweep ``s - 1`` has finished rows ``r - s - 1 .. r - s + 1``,
    which is all a row depends on, so the result is exactly that of the half-sweeps one after
    another, but the arrays stream through memory once instead of ``2 * sweeps`` times (the
    sweep is memory-bound). A seam open across axis 0 couples the last row to the first, so
    there the half-sweeps run one after another.
    """
    n0 = x.shape[0]
    tmp = np.empty_like(x[0])
    stages = 2 * sweeps
    if _wraps_axis0(c0):
        for s in range(stages):
            colour = 1 - s % 2 if reverse else s % 2
            for ii in range(n0):
                i = n0 - 1 - ii if reverse else ii
                _rb_row2(x, b, inv_diag, c0, c1, i, colour, reverse, tmp)
        return
    for t in range(n0 + stages - 1):
        for s in range(stages):
            r = t - s
            if r < 0 or r >= n0:
                continue
            colour = 1 - s % 2 if reverse else s % 2
            i = n0 - 1 - r if reverse else r
            _rb_row2(x, b, inv_diag, c0, c1, i, colour, reverse, tmp)


@njit(inline="always")
def _scatter_row(values, aggregate, coarse):
    """coarse[aggregate[j]] += values[j] over one row (cells with aggregate -1 are skipped).

    Cells 2q and 2q+1 share a block and almost always an aggregate: adding them first halves
    the chain of dependent read-modify-writes on ``coarse``.
    """
    n = aggregate.size
    for q in range(n // 2):
        j = 2 * q
        a0 = aggregate[j]
        a1 = aggregate[j + 1]
        if a0 == a1:
            if a0 >= 0:
                coarse[a0] += values[j] + values[j + 1]
        else:
            if a0 >= 0:
                coarse[a0] += values[j]
            if a1 >= 0:
                coarse[a1] += values[j + 1]
    if n % 2 == 1:
        a = aggregate[n - 1]
        if a >= 0:
            coarse[a] += values[n - 1]


@njit(inline="always")
def _residual_row2(x, b, excess, c0, c1, i, out):
    """out[:] = (b - A x)[i, :] (2-D), the interior in one branch-free (SIMD) loop."""
    n0, n1 = x.shape
    im = i - 1 if i > 0 else n0 - 1
    ip = i + 1 if i < n0 - 1 else 0
    out[0] = b[i, 0] - excess[i, 0] * x[i, 0] - _dsum2(x, c0, c1, i, im, ip, 0, n1 - 1, 1 % n1)
    for j in range(1, n1 - 1):
        out[j] = b[i, j] - excess[i, j] * x[i, j] - _dsum2(x, c0, c1, i, im, ip, j, j - 1, j + 1)
    if n1 > 1:
        j = n1 - 1
        out[j] = b[i, j] - excess[i, j] * x[i, j] - _dsum2(x, c0, c1, i, im, ip, j, j - 1, 0)


@njit(inline="always")
def _restrict_row2(x, b, excess, c0, c1, aggregate, coarse, i, tmp):
    """coarse += P^T (b - A x) over row ``i`` (2-D)."""
    _residual_row2(x, b, excess, c0, c1, i, tmp)
    _scatter_row(tmp, aggregate[i], coarse)


@njit(inline="always")
def _prolong_row(x, aggregate, coarse, scale, i):
    """x += scale P coarse over row ``i`` (2-D; in 3-D a plane, flattened)."""
    xi = x[i].ravel()
    ai = aggregate[i].ravel()
    for j in range(xi.size):
        a = ai[j]
        if a >= 0:
            xi[j] += scale * coarse[a]


@njit(inline="always")
def _red_from_zero_row2(x, b, inv_diag, i):
    """The first (red) half-sweep of row ``i`` from x = 0: red cells b / d, black cells 0.

    Exactly what :func:`_rb_row2` gives from zero when the cells of one colour are independent
    (no odd axis with an open seam): their neighbours are all black, i.e. still zero.
    """
    n1 = x.shape[1]
    first = i % 2
    for j in range(1 - first, n1, 2):
        x[i, j] = 0.0
    for j in range(first, n1, 2):
        x[i, j] = (b[i, j] + 0.0) * inv_diag[i, j]


@njit
def grid2_smooth_restrict(
    x, b, inv_diag, excess, c0, c1, sweeps, aggregate, coarse, zero_start=False
):
    """``sweeps`` forward red-black sweeps, then coarse = P^T (b - A x) (2-D), all in one pass
    through memory: the residual of a row is one more stage of the pipeline of
    :func:`grid2_red_black` (it needs the final values of the row and its two neighbours).

    ``zero_start``: start from x = 0 whatever ``x`` holds (the cycle's first visit); the first
    half-sweep is then the cheap :func:`_red_from_zero_row2`. Only valid when the cells of one
    colour are independent (``GridLevel.independent_colours``).
    """
    n0 = x.shape[0]
    tmp = np.empty_like(x[0])
    coarse[:] = 0.0
    stages = 2 * sweeps
    if _wraps_axis0(c0):
        if zero_start:
            x[:] = 0.0
        grid2_red_black(x, b, inv_diag, c0, c1, False, sweeps)
        for i in range(n0):
            _restrict_row2(x, b, excess, c0, c1, aggregate, coarse, i, tmp)
        return
    if zero_start:  # row 0 reads the last row through a zero (wrap) conductance: not NaN
        x[n0 - 1] = 0.0
    for t in range(n0 + stages):
        for s in range(stages + 1):
            i = t - s
            if i < 0 or i >= n0:
                continue
            if s == stages:
                _restrict_row2(x, b, excess, c0, c1, aggregate, coarse, i, tmp)
            elif s == 0 and zero_start:
                _red_from_zero_row2(x, b, inv_diag, i)
            else:
                _rb_row2(x, b, inv_diag, c0, c1, i, s % 2, False, tmp)


@njit
def grid2_prolong_smooth(x, b, inv_diag, c0, c1, sweeps, aggregate, coarse, scale):
    """x += scale P coarse, then ``sweeps`` reverse red-black sweeps (2-D), in one pass (the
    correction of a row is the first stage of the pipeline of :func:`grid2_red_black`)."""
    n0 = x.shape[0]
    tmp = np.empty_like(x[0])
    stages = 2 * sweeps
    if _wraps_axis0(c0):
        for i in range(n0):
            _prolong_row(x, aggregate, coarse, scale, i)
        grid2_red_black(x, b, inv_diag, c0, c1, True, sweeps)
        return
    for t in range(n0 + stages):
        for s in range(stages + 1):
            r = t - s
            if r < 0 or r >= n0:
                continue
            i = n0 - 1 - r
            if s == 0:
                _prolong_row(x, aggregate, coarse, scale, i)
            else:
                _rb_row2(x, b, inv_diag, c0, c1, i, s % 2, True, tmp)


@njit
def grid3_matvec(x, excess, c0, c1, c2, out):
    """out = A x (3-D); returns x . out."""
    n0, n1, n2 = x.shape
    acc = 0.0
    for i in range(n0):
        im = i - 1 if i > 0 else n0 - 1
        ip = i + 1 if i < n0 - 1 else 0
        for j in range(n1):
            jm = j - 1 if j > 0 else n1 - 1
            jp = j + 1 if j < n1 - 1 else 0
            for k in range(n2):
                km = k - 1 if k > 0 else n2 - 1
                kp = k + 1 if k < n2 - 1 else 0
                v = excess[i, j, k] * x[i, j, k] + _dsum3(
                    x, c0, c1, c2, i, im, ip, j, jm, jp, k, km, kp
                )
                out[i, j, k] = v
                acc += v * x[i, j, k]
    return acc


@njit
def grid3_residual(x, b, excess, c0, c1, c2, out):
    """out = b - A x (3-D)."""
    for i in range(x.shape[0]):
        for j in range(x.shape[1]):
            _residual_line3(x, b, excess, c0, c1, c2, i, j, out[i, j])


@njit
def grid3_residual_restrict(x, b, excess, c0, c1, c2, aggregate, coarse):
    """coarse = P^T (b - A x) (3-D), without storing the fine residual."""
    coarse[:] = 0.0
    tmp = np.empty_like(x[0, 0])
    for i in range(x.shape[0]):
        _restrict_plane3(x, b, excess, c0, c1, c2, aggregate, coarse, i, tmp)


@njit(inline="always")
def _rb_plane3(x, b, inv_diag, c0, c1, c2, i, colour, reverse, tmp):
    """One colour of one plane (fixed first index) of a 3-D red-black sweep."""
    n0, n1, n2 = x.shape
    im = i - 1 if i > 0 else n0 - 1
    ip = i + 1 if i < n0 - 1 else 0
    for jj in range(n1):
        j = n1 - 1 - jj if reverse else jj
        jm = j - 1 if j > 0 else n1 - 1
        jp = j + 1 if j < n1 - 1 else 0
        first = (colour + i + j) % 2
        last = n2 - 1 if (n2 - 1 - first) % 2 == 0 else n2 - 2
        lo = first if first > 0 else 2  # interior cells, as in _rb_row2
        hi = last if last < n2 - 1 else last - 2
        do_first = first == 0
        do_last = last == n2 - 1 and n2 > 1
        if reverse and do_last:
            k = n2 - 1
            x[i, j, k] = (
                b[i, j, k] + _nsum3(x, c0, c1, c2, i, im, ip, j, jm, jp, k, k - 1, 0)
            ) * inv_diag[i, j, k]
        if not reverse and do_first:
            x[i, j, 0] = (
                b[i, j, 0] + _nsum3(x, c0, c1, c2, i, im, ip, j, jm, jp, 0, n2 - 1, 1 % n2)
            ) * inv_diag[i, j, 0]
        for k in range(1, n2 - 1):  # contiguous (SIMD), stored by colour: see _rb_row2
            tmp[k] = (
                b[i, j, k] + _nsum3(x, c0, c1, c2, i, im, ip, j, jm, jp, k, k - 1, k + 1)
            ) * inv_diag[i, j, k]
        for k in range(lo, hi + 1, 2):
            x[i, j, k] = tmp[k]
        if reverse and do_first:
            x[i, j, 0] = (
                b[i, j, 0] + _nsum3(x, c0, c1, c2, i, im, ip, j, jm, jp, 0, n2 - 1, 1 % n2)
            ) * inv_diag[i, j, 0]
        if not reverse and do_last:
            k = n2 - 1
            x[i, j, k] = (
                b[i, j, k] + _nsum3(x, c0, c1, c2, i, im, ip, j, jm, jp, k, k - 1, 0)
            ) * inv_diag[i, j, k]


@njit
def grid3_red_black(x, b, inv_diag, c0, c1, c2, reverse, sweeps=1):
    """``sweeps`` red-black Gauss-Seidel sweeps in place (3-D), pipelined over the planes of
    the first axis; see :func:`grid2_red_black`."""
    n0 = x.shape[0]
    tmp = np.empty_like(x[0, 0])
    stages = 2 * sweeps
    if _wraps_axis0(c0):
        for s in range(stages):
            colour = 1 - s % 2 if reverse else s % 2
            for ii in range(n0):
                i = n0 - 1 - ii if reverse else ii
                _rb_plane3(x, b, inv_diag, c0, c1, c2, i, colour, reverse, tmp)
        return
    for t in range(n0 + stages - 1):
        for s in range(stages):
            r = t - s
            if r < 0 or r >= n0:
                continue
            colour = 1 - s % 2 if reverse else s % 2
            i = n0 - 1 - r if reverse else r
            _rb_plane3(x, b, inv_diag, c0, c1, c2, i, colour, reverse, tmp)


@njit(inline="always")
def _residual_line3(x, b, excess, c0, c1, c2, i, j, out):
    """out[:] = (b - A x)[i, j, :] (3-D), the interior in one branch-free (SIMD) loop."""
    n0, n1, n2 = x.shape
    im = i - 1 if i > 0 else n0 - 1
    ip = i + 1 if i < n0 - 1 else 0
    jm = j - 1 if j > 0 else n1 - 1
    jp = j + 1 if j < n1 - 1 else 0
    out[0] = (
        b[i, j, 0]
        - excess[i, j, 0] * x[i, j, 0]
        - _dsum3(x, c0, c1, c2, i, im, ip, j, jm, jp, 0, n2 - 1, 1 % n2)
    )
    for k in range(1, n2 - 1):
        out[k] = (
            b[i, j, k]
            - excess[i, j, k] * x[i, j, k]
            - _dsum3(x, c0, c1, c2, i, im, ip, j, jm, jp, k, k - 1, k + 1)
        )
    if n2 > 1:
        k = n2 - 1
        out[k] = (
            b[i, j, k]
            - excess[i, j, k] * x[i, j, k]
            - _dsum3(x, c0, c1, c2, i, im, ip, j, jm, jp, k, k - 1, 0)
        )


@njit(inline="always")
def _restrict_plane3(x, b, excess, c0, c1, c2, aggregate, coarse, i, tmp):
    """coarse += P^T (b - A x) over plane ``i`` (3-D)."""
    for j in range(x.shape[1]):
        _residual_line3(x, b, excess, c0, c1, c2, i, j, tmp)
        _scatter_row(tmp, aggregate[i, j], coarse)


@njit(inline="always")
def _red_from_zero_plane3(x, b, inv_diag, i):
    """3-D :func:`_red_from_zero_row2` on plane ``i``."""
    n1, n2 = x.shape[1], x.shape[2]
    for j in range(n1):
        first = (i + j) % 2
        for k in range(1 - first, n2, 2):
            x[i, j, k] = 0.0
        for k in range(first, n2, 2):
            x[i, j, k] = (b[i, j, k] + 0.0) * inv_diag[i, j, k]


@njit
def grid3_smooth_restrict(
    x, b, inv_diag, excess, c0, c1, c2, sweeps, aggregate, coarse, zero_start=False
):
    """3-D :func:`grid2_smooth_restrict`, pipelined over the planes of the first axis."""
    n0 = x.shape[0]
    tmp = np.empty_like(x[0, 0])
    coarse[:] = 0.0
    stages = 2 * sweeps
    if _wraps_axis0(c0):
        if zero_start:
            x[:] = 0.0
        grid3_red_black(x, b, inv_diag, c0, c1, c2, False, sweeps)
        for i in range(n0):
            _restrict_plane3(x, b, excess, c0, c1, c2, aggregate, coarse, i, tmp)
        return
    if zero_start:  # see grid2_smooth_restrict
        x[n0 - 1] = 0.0
    for t in range(n0 + stages):
        for s in range(stages + 1):
            i = t - s
            if i < 0 or i >= n0:
                continue
            if s == stages:
                _restrict_plane3(x, b, excess, c0, c1, c2, aggregate, coarse, i, tmp)
            elif s == 0 and zero_start:
                _red_from_zero_plane3(x, b, inv_diag, i)
            else:
                _rb_plane3(x, b, inv_diag, c0, c1, c2, i, s % 2, False, tmp)


@njit
def grid3_prolong_smooth(x, b, inv_diag, c0, c1, c2, sweeps, aggregate, coarse, scale):
    """3-D :func:`grid2_prolong_smooth`."""
    n0 = x.shape[0]
    tmp = np.empty_like(x[0, 0])
    stages = 2 * sweeps
    if _wraps_axis0(c0):
        for i in range(n0):
            _prolong_row(x, aggregate, coarse, scale, i)
        grid3_red_black(x, b, inv_diag, c0, c1, c2, True, sweeps)
        return
    for t in range(n0 + stages):
        for s in range(stages + 1):
            r = t - s
            if r < 0 or r >= n0:
                continue
            i = n0 - 1 - r
            if s == 0:
                _prolong_row(x, aggregate, coarse, scale, i)
            else:
                _rb_plane3(x, b, inv_diag, c0, c1, c2, i, s % 2, True, tmp)


@njit
def _block_cells(n0, n1, n2, bi, bj, bk, cells, ci, cj, ck):
    """Cells of block (bi, bj, bk) in local (di, dj, dk) order: flat indices into ``cells``
    and coordinates into ``ci, cj, ck``; returns their number."""
    m = 0
    for di in range(2):
        i = 2 * bi + di
        if i >= n0:
            continue
        for dj in range(2):
            j = 2 * bj + dj
            if j >= n1:
                continue
            for dk in range(2):
                k = 2 * bk + dk
                if k < n2:
                    cells[m] = (i * n1 + j) * n2 + k
                    ci[m] = i
                    cj[m] = j
                    ck[m] = k
                    m += 1
    return m


@njit
def grid_block_aggregate(active, c0, c1, c2):
    """Connected pieces of the active cells of each 2x2x2 block.

    Aggregates are numbered block by block in C order of the blocks (the pieces of one block
    get consecutive numbers), which ``grid_galerkin`` relies on. Returns (aggregate (n,) int64
    with -1 for inactive cells, n_aggregates, block coordinates (n_aggregates, 3)).
    """
    n0, n1, n2 = active.shape
    flat_active = active.ravel()
    f = (c0.ravel(), c1.ravel(), c2.ravel())
    stride = (n1 * n2, n2, 1)
    aggregate = np.full(n0 * n1 * n2, -1, dtype=np.int64)
    b0, b1, b2 = (n0 + 1) // 2, (n1 + 1) // 2, (n2 + 1) // 2
    coords = np.empty((b0 * b1 * b2 * 4, 3), dtype=np.int64)  # <= 4 pieces per block
    cells = np.empty(8, dtype=np.int64)
    ci = np.empty(8, dtype=np.int64)
    cj = np.empty(8, dtype=np.int64)
    ck = np.empty(8, dtype=np.int64)
    parent = np.empty(8, dtype=np.int64)
    label = np.empty(8, dtype=np.int64)
    count = 0
    for bi in range(b0):
        for bj in range(b1):
            for bk in range(b2):
                m = _block_cells(n0, n1, n2, bi, bj, bk, cells, ci, cj, ck)
                for u in range(m):
                    parent[u] = u
                # union cells joined by an edge inside the block
                for u in range(m):
                    cu = cells[u]
                    if not flat_active[cu]:
                        continue
                    for v in range(u + 1, m):
                        cv = cells[v]
                        d = cv - cu
                        for a in range(3):
                            if d == stride[a] and f[a][cu] != 0.0:
                                ru = u
                                while parent[ru] != ru:
                                    ru = parent[ru]
                                rv = v
                                while parent[rv] != rv:
                                    rv = parent[rv]
                                if ru != rv:
                                    parent[max(ru, rv)] = min(ru, rv)
                for u in range(m):
                    label[u] = -1
                for u in range(m):
                    cu = cells[u]
                    if not flat_active[cu]:
                        continue
                    r = u
                    while parent[r] != r:
                        r = parent[r]
                    if label[r] < 0:
                        label[r] = count
                        coords[count, 0] = bi
                        coords[count, 1] = bj
                        coords[count, 2] = bk
                        count += 1
                    aggregate[cu] = label[r]
    return aggregate, count, coords[:count].copy()


@njit
def grid_galerkin(shape, diag, excess, c0, c1, c2, aggregate, n_aggregates):
    """P^T A P of the stencil operator for piecewise-constant P.

    Works block by block (the aggregates of a block are consecutive, see
    ``grid_block_aggregate``). Returns the coarse CSR level arrays (indptr, indices (int32),
    off-diagonal data, diagonal, excess) with sorted rows.
    """
    n0, n1, n2 = shape[0], shape[1], shape[2]
    d = diag.ravel()
    ex = excess.ravel()
    f0 = c0.ravel()
    f1 = c1.ravel()
    f2 = c2.ravel()
    marker = np.full(n_aggregates, -1, dtype=np.int64)
    position = np.zeros(n_aggregates, dtype=np.int64)
    nbr = np.empty(6, dtype=np.int64)
    cond = np.empty(6)
    cells = np.empty(8, dtype=np.int64)
    ci = np.empty(8, dtype=np.int64)
    cj = np.empty(8, dtype=np.int64)
    ck = np.empty(8, dtype=np.int64)
    cap = 8 * n_aggregates + 64  # grown below if a level needs more (rarely)
    indices = np.empty(cap, dtype=np.int32)
    data = np.zeros(cap)
    c_diag = np.zeros(n_aggregates)
    c_excess = np.zeros(n_aggregates)
    indptr = np.zeros(n_aggregates + 1, dtype=np.int64)
    nxt = 0
    big = 0
    b0, b1, b2 = (n0 + 1) // 2, (n1 + 1) // 2, (n2 + 1) // 2
    for bi in range(b0):
        for bj in range(b1):
            for bk in range(b2):
                m = _block_cells(n0, n1, n2, bi, bj, bk, cells, ci, cj, ck)
                lo_agg = n_aggregates
                hi_agg = -1
                for u in range(m):
                    a = aggregate[cells[u]]
                    if a >= 0:
                        lo_agg = min(lo_agg, a)
                        hi_agg = max(hi_agg, a)
                for big in range(lo_agg, hi_agg + 1):
                    if nxt + 48 > cap:  # a row has at most 6 entries per cell of the block
                        cap *= 2
                        grown_i = np.empty(cap, dtype=np.int32)
                        grown_d = np.zeros(cap)
                        grown_i[:nxt] = indices[:nxt]
                        grown_d[:nxt] = data[:nxt]
                        indices, data = grown_i, grown_d
                    lo = nxt
                    for u in range(m):
                        here = cells[u]
                        if aggregate[here] != big:
                            continue
                        i, j, k = ci[u], cj[u], ck[u]
                        ip = i + 1 if i < n0 - 1 else 0
                        im = i - 1 if i > 0 else n0 - 1
                        jp = j + 1 if j < n1 - 1 else 0
                        jm = j - 1 if j > 0 else n1 - 1
                        kp = k + 1 if k < n2 - 1 else 0
                        km = k - 1 if k > 0 else n2 - 1
                        nbr[0] = (ip * n1 + j) * n2 + k
                        cond[0] = f0[here]
                        nbr[1] = (im * n1 + j) * n2 + k
                        cond[1] = f0[nbr[1]]
                        nbr[2] = (i * n1 + jp) * n2 + k
                        cond[2] = f1[here]
                        nbr[3] = (i * n1 + jm) * n2 + k
                        cond[3] = f1[nbr[3]]
                        nbr[4] = (i * n1 + j) * n2 + kp
                        cond[4] = f2[here]
                        nbr[5] = (i * n1 + j) * n2 + km
                        cond[5] = f2[nbr[5]]
                        c_diag[big] += d[here]
                        c_excess[big] += ex[here]
                        for t in range(6):
                            if cond[t] == 0.0:
                                continue
                            other = aggregate[nbr[t]]
                            if other == big:
                                c_diag[big] -= cond[t]
                                continue
                            if marker[other] != big:
                                marker[other] = big
                                position[other] = nxt
                                indices[nxt] = other
                                nxt += 1
                            data[position[other]] -= cond[t]
                    _sort_row(indices, data, lo, nxt)
                    indptr[big + 1] = nxt
    return indptr, indices[:nxt].copy(), data[:nxt].copy(), c_diag, c_excess


def grid_conductances(graph, unknown):
    """Per-axis conductance arrays of the operator over ``unknown`` (list of ``graph.shape``
    arrays): ``c[a][cell]`` couples ``cell`` with its +1 neighbour along axis ``a``."""
    shape = graph.shape
    u = unknown.reshape(shape)
    out = []
    for a in range(graph.dim):
        # slices instead of np.roll: no shifted copy of the mask (3-D setup: 84 -> ~30 ms)
        lo = [slice(None)] * graph.dim
        hi = [slice(None)] * graph.dim
        lo[a], hi[a] = slice(0, -1), slice(1, None)
        c = np.zeros(shape)
        c[tuple(lo)] = np.logical_and(u[tuple(lo)], u[tuple(hi)])
        if graph.periodic[a]:  # the wrap edge (periodic axes have at least 3 cells)
            last = [slice(None)] * graph.dim
            first = [slice(None)] * graph.dim
            last[a], first[a] = -1, 0
            c[tuple(last)] = np.logical_and(u[tuple(last)], u[tuple(first)])
        c *= graph.axis_conductance[a]
        out.append(c)
    return out


class GridLevel:
    """The structured finest level of a 2-D or 3-D grid (1-D grids run as (1, n)).

    ``diag``, ``excess`` (row sums: conductance to clamped nodes, zero for Neumann) and one
    conductance array per axis, all of the grid's shape. In 3-D each axis must have one
    conductance (a grid's ``axis_conductance``) on the edges that exist: the kernels of
    :mod:`planners._grid3_kernels` store the edges as one byte per cell.
    """

    def __init__(self, shape, diag, excess, conductances):
        self.shape = tuple(shape)
        self.n = int(np.prod(self.shape))
        self.diag = np.ascontiguousarray(diag.reshape(self.shape), dtype=float)
        self.excess = np.ascontiguousarray(excess.reshape(self.shape), dtype=float)
        pos = self.diag > 0
        self.inv_diag = np.where(pos, 1.0 / np.where(pos, self.diag, 1.0), 0.0)
        cond = tuple(np.ascontiguousarray(c.reshape(self.shape), dtype=float) for c in conductances)
        # cells of one colour never touch (no odd axis whose seam is open): then the first
        # half-sweep from zero is just b / d on that colour
        self.independent_colours = bool(
            all(
                n % 2 == 0 or not np.any(np.take(c, -1, axis=a))
                for a, (n, c) in enumerate(zip(self.shape, cond, strict=True))
            )
        )
        self.three = len(self.shape) == 3
        self._c = cond  # in 3-D only until the set-up is done (release_setup_arrays)
        if self.three:
            self.mask, self.g = edge_mask(cond)
            self._coef = (self.mask, *self.g)  # what the kernels take for the stencil
            self._flags = (self.independent_colours,)
            kernels = (g3.grid3_matvec, g3.grid3_residual, g3.grid3_residual_restrict,
                       g3.grid3_red_black, g3.grid3_smooth_restrict, g3.grid3_prolong_smooth)
        else:
            self._coef = cond
            self._flags = ()
            kernels = (grid2_matvec, grid2_residual, grid2_residual_restrict, grid2_red_black,
                       grid2_smooth_restrict, grid2_prolong_smooth)
        (self._matvec, self._residual, self._restrict, self._smooth, self._smooth_restrict,
         self._prolong_smooth) = kernels

    @property
    def c(self):
        """The per-axis conductance arrays (built from the edge mask in 3-D)."""
        if self._c is not None:
            return self._c
        return tuple(g * ((self.mask >> a) & 1) for a, g in enumerate(self.g))

    def release_setup_arrays(self):
        """Drop the float conductance arrays that only the set-up needs (3-D)."""
        if self.three:
            self._c = None

    def matvec(self, x, out):
        """out = A x; returns x . A x."""
        s = self.shape
        return self._matvec(x.reshape(s), self.excess, *self._coef, out.reshape(s))

    def residual(self, x, b, out):
        s = self.shape
        self._residual(x.reshape(s), b.reshape(s), self.excess, *self._coef, out.reshape(s))

    def residual_restrict(self, x, b, aggregate, coarse):
        s = self.shape
        self._restrict(
            x.reshape(s), b.reshape(s), self.excess, *self._coef, aggregate.reshape(s), coarse
        )

    def smooth(self, x, b, reverse, sweeps=1):
        """``sweeps`` red-black sweeps in place (one pass through memory, see
        :func:`grid2_red_black`)."""
        s = self.shape
        self._smooth(
            x.reshape(s), b.reshape(s), self.inv_diag, *self._coef, reverse, sweeps, *self._flags
        )

    def smooth_restrict(self, x, b, sweeps, aggregate, coarse, zero_start=False):
        """``sweeps`` forward sweeps (from zero with ``zero_start``), then
        coarse = P^T (b - A x), in one pass."""
        if zero_start and not (self.independent_colours and sweeps > 0):
            x[:] = 0.0
            zero_start = False
        s = self.shape
        self._smooth_restrict(
            x.reshape(s),
            b.reshape(s),
            self.inv_diag,
            self.excess,
            *self._coef,
            sweeps,
            aggregate.reshape(s),
            coarse,
            zero_start,
            *self._flags,
        )

    def prolong_smooth(self, x, b, sweeps, aggregate, coarse, scale):
        """x += scale P coarse, then ``sweeps`` reverse sweeps, in one pass."""
        s = self.shape
        self._prolong_smooth(
            x.reshape(s),
            b.reshape(s),
            self.inv_diag,
            *self._coef,
            sweeps,
            aggregate.reshape(s),
            coarse,
            scale,
            *self._flags,
        )

    def astype(self, dtype):
        """A copy whose values are stored in ``dtype`` (for the mixed-precision cycle)."""
        out = object.__new__(GridLevel)
        out.__dict__.update(self.__dict__)
        out.diag = self.diag.astype(dtype)
        out.excess = self.excess.astype(dtype)
        out.inv_diag = self.inv_diag.astype(dtype)
        if not self.three:
            out._c = tuple(c.astype(dtype) for c in self._c)
            out._coef = out._c
        else:
            out._c = None
        return out

    def galerkin(self, aggregate, n_aggregates):
        shape3 = (1,) * (3 - len(self.shape)) + self.shape
        zeros = (np.zeros(shape3),) * (3 - len(self.shape))
        c3 = zeros + tuple(c.reshape(shape3) for c in self.c)
        arrays = grid_galerkin(
            np.array(shape3, dtype=np.int64),
            self.diag.reshape(shape3),
            self.excess.reshape(shape3),
            *c3,
            aggregate,
            n_aggregates,
        )
        return CSRLevel(*arrays)


class GridMultigridSolver(ActivitySolver):
    """Block-aggregation multigrid preconditioned CG on a :class:`GridGraph` (any dim).

    ``cycle`` ("W" or "V"), ``pre_smooth`` and ``post_smooth`` are class attributes; a
    subclass may change them.
    """

    name = "multigrid"
    warm_startable = True
    cycle = "W"
    pre_smooth = 1
    post_smooth = 1
    #: red-black sweeps before and after on the structured finest level: 2 instead of 1 took
    #: 13 -> 9 iterations at 1024^2 (random blocks), 18 -> 16 on the serpentine maze
    fine_smooth = 2
    #: factor on every coarse correction. Piecewise-constant interpolation under-corrects smooth
    #: errors (by about half in 2-D); scaling the correction (Braess; Blaheta) restores most
    #: of two-grid convergence. Below 2 the two-level iteration stays convergent, so the
    #: preconditioner stays positive definite (measured: 25 -> 13 CG iterations at 1024^2).
    correction_scale = 1.9
    #: precision of the multigrid cycle (the outer CG is always float64)
    cycle_dtype = np.float64

    @classmethod
    def supports(cls, graph):
        return isinstance(graph, GridGraph)

    def _setup_impl(self):
        op = self.operator
        graph = op.graph
        self.structured = graph.dim <= 3
        opts = {
            "cycle": self.cycle,
            "pre_smooth": self.pre_smooth,
            "post_smooth": self.post_smooth,
            "dtype": self.cycle_dtype,
            "fine_smooth": self.fine_smooth if self.structured else None,
        }
        self.hierarchy = None
        if self.structured:
            shape = tuple(graph.shape) if graph.dim > 1 else (1, graph.n_nodes)
            cond = grid_conductances(graph, op.unknown)
            if graph.dim == 1:
                cond = [np.zeros(shape)] + cond
            self._finest = GridLevel(shape, op.diagonal, op.excess(), cond)
            shape3 = (1,) * (3 - len(shape)) + shape
            active = op.unknown.reshape(shape3)
            c3 = [np.zeros(shape3)] * (3 - len(shape)) + [c.reshape(shape3) for c in self._finest.c]
            aggregate, n_agg, coords = grid_block_aggregate(active, *c3)
            self.hierarchy = AggregationHierarchy(
                self._finest,
                first_aggregate=(aggregate, n_agg),
                keys=coords,
                rule="blocks",
                **opts,
            )
            self._finest.release_setup_arrays()
            self._nodes = None
        else:
            nodes = op.nodes
            self._nodes = nodes
            self._finest = CSRLevel.from_scipy(op.csr(), op.excess()[op.nodes])
            cells = np.stack(np.unravel_index(nodes, graph.shape), axis=1).astype(np.int64)
            self.hierarchy = AggregationHierarchy(self._finest, keys=cells, rule="blocks", **opts)

    def _solve_impl(self, rhs, x0, rtol, max_iter, deadline):
        nodes = self._nodes
        if nodes is None:
            b = np.ascontiguousarray(rhs, dtype=float)
            x = np.zeros(b.size) if x0 is None else np.array(x0, dtype=float)
        else:
            b = np.ascontiguousarray(rhs[nodes])
            x = np.zeros(nodes.size) if x0 is None else np.ascontiguousarray(x0[nodes], dtype=float)
        self.hierarchy.scale = self.correction_scale
        start = time.perf_counter()
        iterations, status, residual = pcg(
            self._finest, self.hierarchy, b, x, rtol, max_iter, deadline
        )
        if nodes is not None:
            out = np.zeros_like(rhs)
            out[nodes] = x
            x = out
        info = {
            "levels": self.hierarchy.n_levels,
            "operator_complexity": self.hierarchy.operator_complexity(),
            "cycle_seconds": time.perf_counter() - start,
        }
        return x, iterations, status, residual, info
