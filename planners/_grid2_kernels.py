"""Kernels of the structured finest level in 2-D (1-D grids run as (1, n)).

One conductance array per axis: ``c_a[i, j]`` couples the cell with its +1 neighbour along
axis ``a`` (wrapped at the end of a periodic axis), zero where there is no edge. Unlike 3-D
(:mod:`planners._grid3_kernels`), where streaming memory is what costs and a one-byte edge
mask pays, the 2-D sweep is bound by arithmetic and loads (a row of every array stays in
cache), so the float arrays stay and the work per cell is what is cut:

* a half-sweep computes the update of a whole row in one contiguous loop, which LLVM
  vectorises, and stores it for its colour by a strided copy; a loop over the colour's cells
  only (``j = lo + 2 q``) vectorised with gathers in a stand-alone kernel (two sweeps at
  1024^2: 4.4 instead of 5.3 ms) but not once inlined into the pipeline (7.3 ms);
* the ``2 * sweeps`` half-sweeps (and the prolongation before them) are pipelined over the
  rows, so the arrays stream through memory once; exactly the result of the half-sweeps one
  after another. The residual restriction after them is a pass of its own: as one more
  stage it measured slower (1024^2 serpentine, two sweeps: 10.2-11.4 against 8.8-9.0 ms;
  the prolongation fused is 3-6 % faster than apart);
* the adjoint sweep (black, then red) keeps the forward row order when the two colours are
  independent (no odd periodic axis with an open seam); otherwise every loop is reversed,
  which the exact adjoint then needs. A seam open across axis 0 couples the last row to the
  first: there the half-sweeps run one after another.

Tried and kept out (session 8, 1024^2 random blocks, two sweeps, fastest of 20 runs, two
runs): the 3-D kernels on the one-byte edge mask run this grid as (n0, 1, n1), bit for bit
the same. On one thread they were faster (smooth + restrict 6.8-7.1 against 9.1-11.2 ms, the
prolongation with its sweeps 5.5-5.6 against 6.4-7.6 ms); on two threads, where the two cores
of this machine slow each other down (one band alone 2.3-3.7 ms, two at once 4.2-4.7 ms),
no faster (3.5-3.9 against 3.8-6.0 ms; 3.0-3.2 against 3.1-3.2 ms). The matrix-vector
product is memory-bound on two threads (1.4-1.8 ms either way, ~24 GB/s). A half-sweep
that blends its colour into the row instead of the strided copy measured the same (6.0-6.2
against 5.9-6.4 ms, one thread).

Every kernel has a NumPy twin in :mod:`planners._solver_reference`, compared in the tests.
"""

import numpy as np

from ._jit import njit

__all__ = [
    "grid2_matvec",
    "grid2_residual",
    "grid2_residual_norms",
    "grid2_residual_restrict",
    "grid2_red_black",
    "grid2_smooth_restrict",
    "grid2_prolong_smooth",
    "line_dot",
    "scatter_line",
]


@njit(inline="always")
def _wrap(i, n):
    """(i - 1, i + 1) wrapped on an axis of n cells."""
    return (i - 1 if i > 0 else n - 1), (i + 1 if i < n - 1 else 0)


@njit(inline="always")
def _nsum(x, c0, c1, i, im, ip, j, jm, jp):
    """sum over neighbours of conductance * x[neighbour]."""
    return c0[i, j] * x[ip, j] + c0[im, j] * x[im, j] + c1[i, j] * x[i, jp] + c1[i, jm] * x[i, jm]


@njit(inline="always")
def _ax(x, excess, c0, c1, i, im, ip, j, jm, jp):
    """(A x) at cell (i, j): excess x + sum of conductance * (x[cell] - x[neighbour])."""
    xi = x[i, j]
    return excess[i, j] * xi + (
        c0[i, j] * (xi - x[ip, j])
        + c0[im, j] * (xi - x[im, j])
        + c1[i, j] * (xi - x[i, jp])
        + c1[i, jm] * (xi - x[i, jm])
    )


@njit(inline="always")
def _apply_row(x, b, excess, c0, c1, i, residual, out):
    """out[:] = (A x)[i, :], or (``residual``) (b - A x)[i, :]: the interior in one
    branch-free (SIMD) loop, the two border cells (wrap neighbours) apart."""
    n0, n1 = x.shape
    im, ip = _wrap(i, n0)
    ax = _ax(x, excess, c0, c1, i, im, ip, 0, n1 - 1, 1 % n1)
    out[0] = b[i, 0] - ax if residual else ax
    if residual:
        for j in range(1, n1 - 1):
            out[j] = b[i, j] - _ax(x, excess, c0, c1, i, im, ip, j, j - 1, j + 1)
    else:
        for j in range(1, n1 - 1):
            out[j] = _ax(x, excess, c0, c1, i, im, ip, j, j - 1, j + 1)
    if n1 > 1:
        j = n1 - 1
        ax = _ax(x, excess, c0, c1, i, im, ip, j, j - 1, 0)
        out[j] = b[i, j] - ax if residual else ax


@njit(inline="always")
def line_dot(u, v):
    """u . v with four independent partial sums (one chain of dependent adds is the
    bottleneck of a plain loop); deterministic: the same order every time."""
    n = u.size
    s0 = s1 = s2 = s3 = 0.0
    q = n - n % 4
    for k in range(0, q, 4):
        s0 += u[k] * v[k]
        s1 += u[k + 1] * v[k + 1]
        s2 += u[k + 2] * v[k + 2]
        s3 += u[k + 3] * v[k + 3]
    for k in range(q, n):
        s0 += u[k] * v[k]
    return (s0 + s1) + (s2 + s3)


@njit(inline="always")
def scatter_line(values, aggregate, coarse):
    """coarse[aggregate[k]] += values[k] over one line (aggregate -1: skipped). Cells 2q and
    2q + 1 share a block and almost always an aggregate: adding them first halves the chain
    of dependent read-modify-writes on ``coarse``."""
    n = aggregate.size
    for q in range(n // 2):
        k = 2 * q
        a0 = aggregate[k]
        a1 = aggregate[k + 1]
        if a0 == a1:
            if a0 >= 0:
                coarse[a0] += values[k] + values[k + 1]
        else:
            if a0 >= 0:
                coarse[a0] += values[k]
            if a1 >= 0:
                coarse[a1] += values[k + 1]
    if n % 2 == 1:
        a = aggregate[n - 1]
        if a >= 0:
            coarse[a] += values[n - 1]


@njit
def grid2_matvec_rows(x, excess, c0, c1, out, row_dots, lo, hi):
    """out = A x over rows ``lo:hi``; row_dots[i] = x[i] . out[i]."""
    for i in range(lo, hi):
        _apply_row(x, x, excess, c0, c1, i, False, out[i])
        row_dots[i] = line_dot(out[i], x[i])


@njit
def ordered_sum(values):
    """values[0] + values[1] + ... from the left (the order a serial loop adds in)."""
    acc = 0.0
    for v in values:
        acc += v
    return acc


@njit
def grid2_matvec(x, excess, c0, c1, out):
    """out = A x; returns x . out (the CG curvature p.Ap for free), summed row by row."""
    row_dots = np.empty(x.shape[0])
    grid2_matvec_rows(x, excess, c0, c1, out, row_dots, 0, x.shape[0])
    return ordered_sum(row_dots)


@njit
def grid2_residual_rows(x, b, excess, c0, c1, out, lo, hi):
    """out = b - A x over rows ``lo:hi``."""
    for i in range(lo, hi):
        _apply_row(x, b, excess, c0, c1, i, True, out[i])


@njit
def grid2_residual(x, b, excess, c0, c1, out):
    """out = b - A x."""
    grid2_residual_rows(x, b, excess, c0, c1, out, 0, x.shape[0])


@njit
def grid2_residual_norm_rows(x, b, excess, c0, c1, out, row_rr, row_bb, lo, hi):
    """out = b - A x over rows ``lo:hi``; row_rr[i] = out[i] . out[i], row_bb[i] = b[i] . b[i]
    (both norms in the pass that reads b and writes the residual anyway)."""
    for i in range(lo, hi):
        _apply_row(x, b, excess, c0, c1, i, True, out[i])
        row_rr[i] = line_dot(out[i], out[i])
        row_bb[i] = line_dot(b[i], b[i])


@njit
def grid2_residual_norms(x, b, excess, c0, c1, out):
    """out = b - A x; returns (out . out, b . b), each summed row by row."""
    row_rr, row_bb = np.empty(x.shape[0]), np.empty(x.shape[0])
    grid2_residual_norm_rows(x, b, excess, c0, c1, out, row_rr, row_bb, 0, x.shape[0])
    return ordered_sum(row_rr), ordered_sum(row_bb)


@njit(inline="always")
def _restrict_row(x, b, excess, c0, c1, aggregate, coarse, i, tmp):
    """coarse += P^T (b - A x) over row ``i``."""
    _apply_row(x, b, excess, c0, c1, i, True, tmp)
    scatter_line(tmp, aggregate[i], coarse)


@njit
def grid2_restrict_rows(x, b, excess, c0, c1, aggregate, coarse, lo, hi):
    """coarse += P^T (b - A x) over rows ``lo:hi``."""
    tmp = np.empty_like(x[0])
    for i in range(lo, hi):
        _restrict_row(x, b, excess, c0, c1, aggregate, coarse, i, tmp)


@njit
def grid2_residual_restrict(x, b, excess, c0, c1, aggregate, coarse):
    """coarse = P^T (b - A x), without storing the fine residual."""
    coarse[:] = 0.0
    grid2_restrict_rows(x, b, excess, c0, c1, aggregate, coarse, 0, x.shape[0])


@njit(inline="always")
def _gs_cell(x, b, inv_diag, c0, c1, i, im, ip, j, jm, jp):
    return (b[i, j] + _nsum(x, c0, c1, i, im, ip, j, jm, jp)) * inv_diag[i, j]


@njit(inline="always")
def _rb_row(x, b, inv_diag, c0, c1, i, colour, backward, tmp):
    """One colour of row ``i`` of a red-black sweep (``backward``: border cells in reverse
    order, which only the exact adjoint on an odd periodic axis needs)."""
    n0, n1 = x.shape
    im, ip = _wrap(i, n0)
    first = (colour + i) % 2
    last = n1 - 1 if (n1 - 1 - first) % 2 == 0 else n1 - 2
    lo = first if first > 0 else 2  # interior cells of this colour: skip j = 0 ...
    hi = last if last < n1 - 1 else last - 2  # ... and j = n1 - 1
    do_first = first == 0
    do_last = last == n1 - 1 and n1 > 1
    j = n1 - 1
    if backward and do_last:
        x[i, j] = _gs_cell(x, b, inv_diag, c0, c1, i, im, ip, j, j - 1, 0)
    if not backward and do_first:
        x[i, 0] = _gs_cell(x, b, inv_diag, c0, c1, i, im, ip, 0, n1 - 1, 1 % n1)
    # The interior cells of one colour depend only on the other colour: the update is
    # computed for the whole interior in one contiguous (SIMD) loop and stored for this
    # colour by a strided copy; bit-identical to the cell-by-cell loop (see the docstring).
    for jj in range(1, n1 - 1):
        tmp[jj] = _gs_cell(x, b, inv_diag, c0, c1, i, im, ip, jj, jj - 1, jj + 1)
    for jj in range(lo, hi + 1, 2):
        x[i, jj] = tmp[jj]
    if backward and do_first:
        x[i, 0] = _gs_cell(x, b, inv_diag, c0, c1, i, im, ip, 0, n1 - 1, 1 % n1)
    if not backward and do_last:
        x[i, j] = _gs_cell(x, b, inv_diag, c0, c1, i, im, ip, j, j - 1, 0)


@njit
def _wraps_axis0(c0):
    """Whether any edge wraps around axis 0 (a periodic first axis with an open seam)."""
    for v in c0[c0.shape[0] - 1]:
        if v != 0.0:
            return True
    return False


#: what the first stage of :func:`grid2_pipeline` is: a half-sweep like the others, the red
#: half-sweep from x = 0, or the prolongation x += scale P coarse
FIRST_SWEEP, FIRST_FROM_ZERO, FIRST_PROLONG = 0, 1, 2


@njit(inline="always")
def _red_from_zero_row(x, b, inv_diag, i):
    """The first (red) half-sweep of row ``i`` from x = 0: red cells b / d, black 0 (valid
    when the colours are independent: a red cell's neighbours are all black, still zero)."""
    n1 = x.shape[1]
    first = i % 2
    for j in range(1 - first, n1, 2):
        x[i, j] = 0.0
    for j in range(first, n1, 2):
        x[i, j] = (b[i, j] + 0.0) * inv_diag[i, j]


@njit(inline="always")
def _prolong_row(x, aggregate, coarse, scale, i):
    """x += scale P coarse over row ``i``."""
    xi = x[i]
    ai = aggregate[i]
    for j in range(xi.size):
        a = ai[j]
        if a >= 0:
            xi[j] += scale * coarse[a]


@njit(inline="always")
def _stage_row(x, b, inv_diag, c0, c1, first, colour_offset, aggregate, coarse, scale, s, i,
               backward, tmp):
    """Stage ``s`` of the pipeline on row ``i``: stage 0 is ``first``, the others half-sweeps
    of colour (s + colour_offset) % 2."""
    if s == 0 and first == FIRST_FROM_ZERO:
        _red_from_zero_row(x, b, inv_diag, i)
    elif s == 0 and first == FIRST_PROLONG:
        _prolong_row(x, aggregate, coarse, scale, i)
    else:
        _rb_row(x, b, inv_diag, c0, c1, i, (s + colour_offset) % 2, backward, tmp)


@njit(inline="always")
def pipeline_row(t, s, lo, hi, cut_lo, cut_hi, n0, backward):
    """The row (plane) that stage ``s`` of a pipeline over ``lo:hi`` works on at step ``t``,
    or -1: none yet, none left, or one within s + 1 of a ``cut`` edge (see
    :func:`grid2_pipeline`)."""
    r = t - s
    if r < lo + (s + 1) * cut_lo or r >= hi - (s + 1) * cut_hi:
        return -1
    return n0 - 1 - r if backward else r


@njit
def grid2_pipeline(x, b, inv_diag, c0, c1, stages, first, colour_offset, aggregate, coarse,
                   scale, backward, lo, hi, cut_lo, cut_hi):
    """``stages`` stages (see :func:`_stage_row`) over rows ``lo:hi``, pipelined: stage s
    runs on row t - s at step t, one row behind stage s - 1, whose rows t - s - 1 .. t - s + 1
    it reads. ``backward``: rows in reverse order (the exact adjoint when the colours are not
    independent; only over the whole grid).

    A band of a threaded sweep has a neighbour band beyond a ``cut`` edge: there stage s
    stops s + 1 rows short of the edge, so that no band reads a row the other one writes,
    and :func:`grid2_seam` finishes those rows afterwards."""
    tmp = np.empty_like(x[0])
    n0 = x.shape[0]
    for t in range(lo, hi + stages - 1):
        for s in range(stages):
            i = pipeline_row(t, s, lo, hi, cut_lo, cut_hi, n0, backward)
            if i < 0:
                continue
            _stage_row(x, b, inv_diag, c0, c1, first, colour_offset, aggregate, coarse, scale,
                       s, i, backward, tmp)


@njit
def grid2_seam(x, b, inv_diag, c0, c1, stages, first, colour_offset, aggregate, coarse, scale,
               edge):
    """The rows that the two bands meeting at row ``edge`` left out (stage s on rows
    edge - s - 1 .. edge + s), stage by stage: each reads stage s - 1, which the bands or the
    seam's previous stage have written, and stage s + 1 has not yet reached its rows."""
    tmp = np.empty_like(x[0])
    for s in range(stages):
        for i in range(edge - s - 1, edge + s + 1):
            _stage_row(x, b, inv_diag, c0, c1, first, colour_offset, aggregate, coarse, scale,
                       s, i, False, tmp)



@njit
def grid2_red_black(x, b, inv_diag, c0, c1, reverse, sweeps, independent):
    """``sweeps`` red-black Gauss-Seidel sweeps in place: red then black, or (``reverse``)
    the exact adjoint, black then red. ``independent``: no two cells of one colour touch
    (then the adjoint keeps the forward row order). Pipelined over the rows."""
    n0 = x.shape[0]
    stages = 2 * sweeps
    backward = reverse and not independent
    if _wraps_axis0(c0):
        tmp = np.empty_like(x[0])
        for s in range(stages):
            colour = 1 - s % 2 if reverse else s % 2
            for ii in range(n0):
                i = n0 - 1 - ii if backward else ii
                _rb_row(x, b, inv_diag, c0, c1, i, colour, backward, tmp)
        return
    # no aggregate or coarse vector (no restriction stage): small local arrays, not module
    # constants, which numba types as read-only arrays and so as another specialisation of
    # the pipeline to compile (~2 s)
    grid2_pipeline(x, b, inv_diag, c0, c1, stages, FIRST_SWEEP, 1 if reverse else 0,
                   np.zeros((1, 1), dtype=np.int32), np.zeros(1), 0.0, backward, 0, n0, 0, 0)


@njit
def grid2_smooth_restrict(
    x, b, inv_diag, excess, c0, c1, sweeps, aggregate, coarse, zero_start, independent
):
    """``sweeps`` forward sweeps (pipelined), then coarse = P^T (b - A x) in a second pass.
    ``zero_start``: from x = 0 whatever ``x`` holds (the cycle's first visit; needs
    ``independent``). The restriction as one more stage of the pipeline measured slower
    (1024^2 serpentine, 2 sweeps: 10.2-11.4 ms against 8.8-9.0 ms, bit-identical): the rows
    stay in cache either way, and the fused loop nest was what cost."""
    n0 = x.shape[0]
    coarse[:] = 0.0
    if _wraps_axis0(c0):
        if zero_start:
            x[:] = 0.0
        grid2_red_black(x, b, inv_diag, c0, c1, False, sweeps, independent)
    else:
        if zero_start:  # row 0 reads the last row through a zero (wrap) conductance: not NaN
            x[n0 - 1] = 0.0
        first = FIRST_FROM_ZERO if zero_start else FIRST_SWEEP
        grid2_pipeline(x, b, inv_diag, c0, c1, 2 * sweeps, first, 0, aggregate, coarse, 0.0,
                       False, 0, n0, 0, 0)
    grid2_restrict_rows(x, b, excess, c0, c1, aggregate, coarse, 0, n0)


@njit
def grid2_prolong_smooth(x, b, inv_diag, c0, c1, sweeps, aggregate, coarse, scale, independent):
    """x += scale P coarse, then ``sweeps`` reverse (adjoint) sweeps, in one pass (the
    correction of a row is the first stage of the pipeline)."""
    n0 = x.shape[0]
    if _wraps_axis0(c0):
        for i in range(n0):
            _prolong_row(x, aggregate, coarse, scale, i)
        grid2_red_black(x, b, inv_diag, c0, c1, True, sweeps, independent)
        return
    # stage 1 onwards: black first (colour s % 2)
    grid2_pipeline(x, b, inv_diag, c0, c1, 2 * sweeps + 1, FIRST_PROLONG, 0, aggregate, coarse,
                   scale, not independent, 0, n0, 0, 0)
