"""Vector kernels of conjugate gradients, on threads for long vectors.

Reductions use LANES independent partial sums: lane k adds the terms i = k (mod LANES) in
increasing i, and the lanes are then added pairwise in a fixed order (:func:`lane_total`).
Without fastmath (kept off: results must not depend on the compiler's whim) LLVM keeps the
order of a floating-point sum, so a single running sum is a chain of dependent adds that
cannot use SIMD; independent lanes make the inner loop element-wise, which the loop
vectoriser turns into SIMD code. Numba leaves LLVM's SLP vectoriser off, and a loop of 8 or 16
lanes is fully unrolled into scalar code first: only from 64 lanes on did the kernels
vectorise (measured, numba 0.68: dot of 20k cached doubles 11.4 -> 3.9 us; on vectors that
live in memory the kernels are bandwidth-bound and gain less).

The lanes run over segments of :data:`SEGMENT` entries, and the segments' totals are added
from the left. That order does not depend on the number of threads, which take whole
segments: a result is a function of the input alone. Its rounding error is at most
~(SEGMENT / LANES + log2 LANES + n / SEGMENT) eps sum |x_i y_i|, below the n eps sum
|x_i y_i| of one running sum.
"""

import numpy as np

from ._grid2_kernels import ordered_sum
from ._jit import njit
from ._threads import bands, run_bands

__all__ = ["LANES", "SEGMENT", "all_zero", "axpy", "cg_update", "dot", "dot2", "lane_total",
           "segment_bands", "segment_count",
           "residual_step", "residual_step_keep", "scale_step"]

LANES = 64
SEGMENT = 1 << 15  # a multiple of LANES
#: vectors shorter than this stay on one thread (a hand-off costs more than it saves)
THREADED_SIZE = 1 << 17


@njit
def lane_total(acc):
    """Sum of the LANES partial sums, pairwise in a fixed order (``acc`` is overwritten)."""
    w = acc.size
    while w > 1:
        w //= 2
        for k in range(w):
            acc[k] += acc[k + w]
    return acc[0]


# --- one segment (views from index 0: LLVM then sees non-negative indices and drops the
# negative-index wraparound that otherwise blocks vectorisation, 20 against 7 us per 40k) ---
@njit(inline="always")
def _dot_span(x, y):
    n = x.size
    acc = np.zeros(LANES)  # a fresh array: LLVM knows it aliases nothing
    m = n - n % LANES
    for start in range(0, m, LANES):
        for k in range(LANES):
            acc[k] += x[start + k] * y[start + k]
    for i in range(m, n):
        acc[i - m] += x[i] * y[i]
    return lane_total(acc)


@njit(inline="always")
def _dot2_span(z, r, s):
    n = z.size
    acc_r = np.zeros(LANES)
    acc_s = np.zeros(LANES)
    m = n - n % LANES
    for start in range(0, m, LANES):
        for k in range(LANES):
            zi = z[start + k]
            acc_r[k] += zi * r[start + k]
            acc_s[k] += zi * s[start + k]
    for i in range(m, n):
        acc_r[i - m] += z[i] * r[i]
        acc_s[i - m] += z[i] * s[i]
    return lane_total(acc_r), lane_total(acc_s)


@njit(inline="always")
def _residual_step_span(r, q, alpha):
    n = r.size
    acc = np.zeros(LANES)
    m = n - n % LANES
    for start in range(0, m, LANES):
        for k in range(LANES):
            ri = r[start + k] - alpha * q[start + k]
            r[start + k] = ri
            acc[k] += ri * ri
    for i in range(m, n):
        ri = r[i] - alpha * q[i]
        r[i] = ri
        acc[i - m] += ri * ri
    return lane_total(acc)


@njit(inline="always")
def _residual_step_keep_span(r, q, alpha, r_old):
    n = r.size
    acc = np.zeros(LANES)
    m = n - n % LANES
    for start in range(0, m, LANES):
        for k in range(LANES):
            ri = r[start + k]
            r_old[start + k] = ri
            ri = ri - alpha * q[start + k]
            r[start + k] = ri
            acc[k] += ri * ri
    for i in range(m, n):
        ri = r[i]
        r_old[i] = ri
        ri = ri - alpha * q[i]
        r[i] = ri
        acc[i - m] += ri * ri
    return lane_total(acc)


@njit(inline="always")
def _scale_step_span(x, r, b, a):
    n = r.size
    acc = np.zeros(LANES)
    c = 1.0 - a
    m = n - n % LANES
    for start in range(0, m, LANES):
        for k in range(LANES):
            x[start + k] *= a
            ri = a * r[start + k] + c * b[start + k]
            r[start + k] = ri
            acc[k] += ri * ri
    for i in range(m, n):
        x[i] *= a
        ri = a * r[i] + c * b[i]
        r[i] = ri
        acc[i - m] += ri * ri
    return lane_total(acc)


# --- segments lo..hi: what one thread does ------------------------------------------------
@njit(inline="always")
def _segment(seg, n):
    return seg * SEGMENT, min((seg + 1) * SEGMENT, n)


@njit
def _dot_segments(x, y, partial, lo, hi):
    for seg in range(lo, hi):
        a, b = _segment(seg, x.size)
        partial[seg] = _dot_span(x[a:b], y[a:b])


@njit
def _dot2_segments(z, r, s, partial_r, partial_s, lo, hi):
    for seg in range(lo, hi):
        a, b = _segment(seg, z.size)
        partial_r[seg], partial_s[seg] = _dot2_span(z[a:b], r[a:b], s[a:b])


@njit
def _residual_step_segments(r, q, alpha, partial, lo, hi):
    for seg in range(lo, hi):
        a, b = _segment(seg, r.size)
        partial[seg] = _residual_step_span(r[a:b], q[a:b], alpha)


@njit
def _residual_step_keep_segments(r, q, alpha, r_old, partial, lo, hi):
    for seg in range(lo, hi):
        a, b = _segment(seg, r.size)
        partial[seg] = _residual_step_keep_span(r[a:b], q[a:b], alpha, r_old[a:b])


@njit
def _scale_step_segments(x, r, b, a, partial, lo, hi):
    for seg in range(lo, hi):
        lo_i, hi_i = _segment(seg, r.size)
        partial[seg] = _scale_step_span(x[lo_i:hi_i], r[lo_i:hi_i], b[lo_i:hi_i], a)


@njit
def _cg_update_segments(x, p, z, alpha, beta, lo, hi):
    a, b = lo * SEGMENT, min(hi * SEGMENT, p.size)
    xv, pv, zv = x[a:b], p[a:b], z[a:b]
    for i in range(pv.size):
        pi = pv[i]
        xv[i] += alpha * pi
        pv[i] = zv[i] + beta * pi


@njit
def _axpy_segments(x, p, alpha, lo, hi):
    a, b = lo * SEGMENT, min(hi * SEGMENT, x.size)
    xv, pv = x[a:b], p[a:b]
    for i in range(xv.size):
        xv[i] += alpha * pv[i]


# --- whole vectors: one compiled call below THREADED_SIZE, bands above ---------------------
@njit
def segment_count(n):
    """Segments of a vector of ``n`` entries (at least one)."""
    return max(-(-n // SEGMENT), 1)


@njit
def _dot_serial(x, y):
    partial = np.empty(segment_count(x.size))
    _dot_segments(x, y, partial, 0, partial.size)
    return ordered_sum(partial)


@njit
def _dot2_serial(z, r, s):
    partial_r, partial_s = np.empty(segment_count(z.size)), np.empty(segment_count(z.size))
    _dot2_segments(z, r, s, partial_r, partial_s, 0, partial_r.size)
    return ordered_sum(partial_r), ordered_sum(partial_s)


@njit
def _residual_step_serial(r, q, alpha):
    partial = np.empty(segment_count(r.size))
    _residual_step_segments(r, q, alpha, partial, 0, partial.size)
    return ordered_sum(partial)


@njit
def _residual_step_keep_serial(r, q, alpha, r_old):
    partial = np.empty(segment_count(r.size))
    _residual_step_keep_segments(r, q, alpha, r_old, partial, 0, partial.size)
    return ordered_sum(partial)


@njit
def _scale_step_serial(x, r, b, a):
    partial = np.empty(segment_count(r.size))
    _scale_step_segments(x, r, b, a, partial, 0, partial.size)
    return ordered_sum(partial)


def segment_bands(n):
    """The segment bands of a vector of ``n`` entries, or None for one compiled call."""
    if n < THREADED_SIZE:
        return None
    spans = bands(segment_count(n), SEGMENT, min_rows=1, min_cells=THREADED_SIZE // 2)
    return spans if len(spans) > 1 else None


def dot(x, y):
    """x . y (see the module notes for the order of the sum)."""
    spans = segment_bands(x.size)
    if spans is None:
        return _dot_serial(x, y)
    partial = np.empty(segment_count(x.size))
    run_bands(_dot_segments, (x, y, partial), spans)
    return ordered_sum(partial)


def dot2(z, r, s):
    """(z . r, z . s) in one pass over ``z``; each equal bit for bit to :func:`dot`."""
    spans = segment_bands(z.size)
    if spans is None:
        return _dot2_serial(z, r, s)
    partial_r, partial_s = np.empty(segment_count(z.size)), np.empty(segment_count(z.size))
    run_bands(_dot2_segments, (z, r, s, partial_r, partial_s), spans)
    return ordered_sum(partial_r), ordered_sum(partial_s)


def residual_step(r, q, alpha):
    """r -= alpha q; returns r.r (in the order of :func:`dot`).

    The matching ``x += alpha p`` waits for :func:`cg_update`, which reads ``p`` anyway."""
    spans = segment_bands(r.size)
    if spans is None:
        return _residual_step_serial(r, q, alpha)
    partial = np.empty(segment_count(r.size))
    run_bands(_residual_step_segments, (r, q, float(alpha), partial), spans)
    return ordered_sum(partial)


def residual_step_keep(r, q, alpha, r_old):
    """:func:`residual_step` that first copies ``r`` into ``r_old`` (flexible CG), one pass."""
    spans = segment_bands(r.size)
    if spans is None:
        return _residual_step_keep_serial(r, q, alpha, r_old)
    partial = np.empty(segment_count(r.size))
    run_bands(_residual_step_keep_segments, (r, q, float(alpha), r_old, partial), spans)
    return ordered_sum(partial)


def scale_step(x, r, b, a):
    """x *= a and r = a r + (1 - a) b (the residual of a x where r = b - A x); returns
    r.r (in the order of :func:`dot`). One pass."""
    spans = segment_bands(r.size)
    if spans is None:
        return _scale_step_serial(x, r, b, float(a))
    partial = np.empty(segment_count(r.size))
    run_bands(_scale_step_segments, (x, r, b, float(a), partial), spans)
    return ordered_sum(partial)


def cg_update(x, p, z, alpha, beta):
    """x += alpha p; then p = z + beta p (one pass over ``p`` for both)"""
    spans = segment_bands(p.size) or [(0, segment_count(p.size))]
    run_bands(_cg_update_segments, (x, p, z, float(alpha), float(beta)), spans)


def axpy(x, p, alpha):
    """x += alpha p"""
    spans = segment_bands(x.size) or [(0, segment_count(x.size))]
    run_bands(_axpy_segments, (x, p, float(alpha)), spans)


@njit
def all_zero(x):
    """Whether every entry of ``x`` is zero (stops at the first that is not)."""
    for i in range(x.size):
        if x[i] != 0.0:
            return False
    return True
