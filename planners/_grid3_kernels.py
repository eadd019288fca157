"""Kernels of the structured finest level in 3-D, on a one-byte edge mask.

A 3-D grid's operator is fixed by which edges exist and one conductance per axis: bit ``a``
of ``mask[i, j, k]`` says that the cell is joined to its +1 neighbour along axis ``a``
(wrapped at the end of a periodic axis) with conductance ``g_a``; the -1 neighbour's edge is
that neighbour's bit. One byte per cell instead of three float64 conductance arrays: the
red-black sweep streams ``x``, ``b``, ``1/d`` and the mask, 25 instead of 48 bytes per cell,
and the pipelined sweeps (see below) keep their planes in the L2 cache. Measured at 128^3
(random blocks, min of 10): two pipelined sweeps 29.9 ms with the float arrays, 12.2 ms on the
mask.

Pipelining: within one colour every cell depends only on the other colour, so half-sweep
``s`` can run on plane ``r - s`` as soon as half-sweep ``s - 1`` has finished planes
``r - s - 1 .. r - s + 1``; the ``2 * sweeps`` half-sweeps then stream through memory once.
The result is exactly that of the half-sweeps one after another. The residual restriction
after them and the prolongation before them are passes of their own: as further stages of
the pipeline they measured slower (128^3, two sweeps: 23-25 against 18.5 ms, and 21-25
against 17-18 ms). When the two colours are independent (no
odd periodic axis with an open seam) the adjoint sweep (black, then red) visits the planes in
the same forward order, which the hardware prefetches best; otherwise it reverses every
loop, which the exact adjoint then needs. A seam open across axis 0 couples the last plane to
the first: there the half-sweeps run one after another.

Every kernel has a NumPy twin in :mod:`planners._solver_reference` (via the float
conductance arrays ``g_a * bit_a``), compared in the tests.
"""

import warnings

import numpy as np
from numba import types
from numba.core.errors import NumbaIRAssumptionWarning
from numba.extending import overload

from ._grid2_kernels import line_dot, ordered_sum, pipeline_row, scatter_line
from ._jit import njit

__all__ = [
    "edge_conductance",
    "edge_conductances",
    "edge_mask",
    "grid3_matvec",
    "grid3_residual",
    "grid3_residual_norms",
    "grid3_residual_restrict",
    "grid3_red_black",
    "grid3_smooth_restrict",
    "grid3_prolong_smooth",
]


def edge_mask(conductances):
    """(mask uint8, per-axis conductance tuple) from per-axis conductance arrays of the form
    ``g_a * edge``; raises ValueError if an axis has two different non-zero conductances."""
    mask = np.zeros(conductances[0].shape, dtype=np.uint8)
    g = []
    for a, c in enumerate(conductances):
        value, low, high = _mark_edges(c.reshape(-1), mask.reshape(-1), np.uint8(1 << a))
        if low != high:
            raise ValueError(
                f"conductances[{a}] must take one non-zero value per axis (a grid's axis "
                f"conductance), got values from {low:g} to {high:g}"
            )
        g.append(float(value))
    return mask, tuple(g)


@njit
def _mark_edges(c, mask, bit):
    """Set ``bit`` in ``mask`` where ``c`` is non-zero; returns (first non-zero value, min,
    max of the non-zero values), all 0.0 when there is none."""
    value = low = high = 0.0
    seen = False
    for k in range(c.size):
        v = c[k]
        if v != 0.0:
            mask[k] |= bit
            if not seen:
                value = low = high = v
                seen = True
            low = min(low, v)
            high = max(high, v)
    return value, low, high


def edge_conductances(mask, g):
    """The per-axis float conductance arrays of an edge array (uint8 mask or uint16 counts)
    and its per-axis conductances ``g``: what the set-up and the NumPy twins take."""
    return tuple(edge_conductance(mask, a, float(ga)) for a, ga in enumerate(g))


def edge_conductance(m, axis, g):
    """The conductance along ``axis`` of the edge that an edge-array entry ``m`` describes:
    ``g`` times bit ``axis`` of a uint8 mask (the finest level: an edge or none), or ``g``
    times the 3-bit field ``axis`` of a uint16 count (a block grid: how many fine edges cross
    the face, 0-4). The kernels take either; numba compiles one variant per dtype."""
    if np.asarray(m).dtype == np.uint8:
        return g * ((np.asarray(m) >> axis) & 1)
    return g * ((np.asarray(m) >> (3 * axis)) & 7)


# Inlined at numba's IR level: a plain call (LLVM left it un-inlined) took two sweeps at
# 128^3 from 15 to 30 ms. Its if-expression trips a pedantic SSA check of numba on Python
# 3.11 (numba#9489: the code is right, the check's scope bookkeeping after inlining is not);
# the kernels are compared with their NumPy twins in the tests.
warnings.filterwarnings(
    "ignore", message=r"variable '_edge_conductance\S*' is not in scope",
    category=NumbaIRAssumptionWarning,
)


@overload(edge_conductance, inline="always")
def _edge_conductance(m, axis, g):
    if isinstance(m, types.Integer) and m.bitwidth == 8:
        # a select (compare, blend) vectorises; a multiplication by the bit measured slower
        return lambda m, axis, g: g if m & (1 << axis) else 0.0
    return lambda m, axis, g: g * ((m >> (3 * axis)) & 7)


@njit(inline="always")
def _nsum(x, m, g0, g1, g2, i, im, ip, j, jm, jp, k, km, kp):
    """sum over neighbours of conductance * x[neighbour]."""
    return (
        edge_conductance(m[i, j, k], 0, g0) * x[ip, j, k]
        + edge_conductance(m[im, j, k], 0, g0) * x[im, j, k]
        + edge_conductance(m[i, j, k], 1, g1) * x[i, jp, k]
        + edge_conductance(m[i, jm, k], 1, g1) * x[i, jm, k]
        + edge_conductance(m[i, j, k], 2, g2) * x[i, j, kp]
        + edge_conductance(m[i, j, km], 2, g2) * x[i, j, km]
    )


@njit(inline="always")
def _dsum(x, m, g0, g1, g2, i, im, ip, j, jm, jp, k, km, kp):
    """sum over neighbours of conductance * (x[cell] - x[neighbour])."""
    xi = x[i, j, k]
    return (
        edge_conductance(m[i, j, k], 0, g0) * (xi - x[ip, j, k])
        + edge_conductance(m[im, j, k], 0, g0) * (xi - x[im, j, k])
        + edge_conductance(m[i, j, k], 1, g1) * (xi - x[i, jp, k])
        + edge_conductance(m[i, jm, k], 1, g1) * (xi - x[i, jm, k])
        + edge_conductance(m[i, j, k], 2, g2) * (xi - x[i, j, kp])
        + edge_conductance(m[i, j, km], 2, g2) * (xi - x[i, j, km])
    )


@njit(inline="always")
def _wrap(i, n):
    """(i - 1, i + 1) wrapped on an axis of n cells."""
    return (i - 1 if i > 0 else n - 1), (i + 1 if i < n - 1 else 0)


@njit(inline="always")
def _ax(x, excess, m, g0, g1, g2, i, im, ip, j, jm, jp, k, km, kp):
    return excess[i, j, k] * x[i, j, k] + _dsum(x, m, g0, g1, g2, i, im, ip, j, jm, jp, k, km, kp)


@njit(inline="always")
def _apply_line(x, b, excess, m, g0, g1, g2, i, j, residual, out):
    """out[:] = (A x)[i, j, :], or (``residual``) (b - A x)[i, j, :]: the interior in one
    branch-free (SIMD) loop, the two border cells (wrap neighbours) apart."""
    n0, n1, n2 = x.shape
    im, ip = _wrap(i, n0)
    jm, jp = _wrap(j, n1)
    ax = _ax(x, excess, m, g0, g1, g2, i, im, ip, j, jm, jp, 0, n2 - 1, 1 % n2)
    out[0] = b[i, j, 0] - ax if residual else ax
    if residual:
        for k in range(1, n2 - 1):
            out[k] = b[i, j, k] - _ax(
                x, excess, m, g0, g1, g2, i, im, ip, j, jm, jp, k, k - 1, k + 1
            )
    else:
        for k in range(1, n2 - 1):
            out[k] = _ax(x, excess, m, g0, g1, g2, i, im, ip, j, jm, jp, k, k - 1, k + 1)
    if n2 > 1:
        k = n2 - 1
        ax = _ax(x, excess, m, g0, g1, g2, i, im, ip, j, jm, jp, k, k - 1, 0)
        out[k] = b[i, j, k] - ax if residual else ax


@njit
def grid3_matvec_planes(x, excess, m, g0, g1, g2, out, plane_dots, lo, hi):
    """out = A x over planes ``lo:hi``; plane_dots[i] = x[i] . out[i] (line by line)."""
    for i in range(lo, hi):
        acc = 0.0
        for j in range(x.shape[1]):
            _apply_line(x, x, excess, m, g0, g1, g2, i, j, False, out[i, j])
            acc += line_dot(out[i, j], x[i, j])
        plane_dots[i] = acc


@njit
def grid3_matvec(x, excess, m, g0, g1, g2, out):
    """out = A x; returns x . out (the CG curvature p.Ap for free), summed plane by plane."""
    plane_dots = np.empty(x.shape[0])
    grid3_matvec_planes(x, excess, m, g0, g1, g2, out, plane_dots, 0, x.shape[0])
    return ordered_sum(plane_dots)


@njit
def grid3_residual_planes(x, b, excess, m, g0, g1, g2, out, lo, hi):
    """out = b - A x over planes ``lo:hi``."""
    for i in range(lo, hi):
        for j in range(x.shape[1]):
            _apply_line(x, b, excess, m, g0, g1, g2, i, j, True, out[i, j])


@njit
def grid3_residual(x, b, excess, m, g0, g1, g2, out):
    """out = b - A x."""
    grid3_residual_planes(x, b, excess, m, g0, g1, g2, out, 0, x.shape[0])


@njit
def grid3_residual_norm_planes(x, b, excess, m, g0, g1, g2, out, plane_rr, plane_bb, lo, hi):
    """out = b - A x over planes ``lo:hi``; plane_rr[i] = out[i] . out[i] and
    plane_bb[i] = b[i] . b[i], line by line."""
    for i in range(lo, hi):
        rr = bb = 0.0
        for j in range(x.shape[1]):
            _apply_line(x, b, excess, m, g0, g1, g2, i, j, True, out[i, j])
            rr += line_dot(out[i, j], out[i, j])
            bb += line_dot(b[i, j], b[i, j])
        plane_rr[i] = rr
        plane_bb[i] = bb


@njit
def grid3_residual_norms(x, b, excess, m, g0, g1, g2, out):
    """out = b - A x; returns (out . out, b . b), each summed plane by plane."""
    plane_rr, plane_bb = np.empty(x.shape[0]), np.empty(x.shape[0])
    grid3_residual_norm_planes(x, b, excess, m, g0, g1, g2, out, plane_rr, plane_bb, 0,
                               x.shape[0])
    return ordered_sum(plane_rr), ordered_sum(plane_bb)


@njit(inline="always")
def _restrict_plane(x, b, excess, m, g0, g1, g2, aggregate, coarse, i, tmp):
    """coarse += P^T (b - A x) over plane ``i``."""
    for j in range(x.shape[1]):
        _apply_line(x, b, excess, m, g0, g1, g2, i, j, True, tmp)
        scatter_line(tmp, aggregate[i, j], coarse)


@njit
def grid3_restrict_planes(x, b, excess, m, g0, g1, g2, aggregate, coarse, lo, hi):
    """coarse += P^T (b - A x) over planes ``lo:hi``."""
    tmp = np.empty_like(x[0, 0])
    for i in range(lo, hi):
        _restrict_plane(x, b, excess, m, g0, g1, g2, aggregate, coarse, i, tmp)


@njit
def grid3_residual_restrict(x, b, excess, m, g0, g1, g2, aggregate, coarse):
    """coarse = P^T (b - A x), without storing the fine residual."""
    coarse[:] = 0.0
    grid3_restrict_planes(x, b, excess, m, g0, g1, g2, aggregate, coarse, 0, x.shape[0])


@njit(inline="always")
def _gs_cell(x, b, inv_diag, m, g0, g1, g2, i, im, ip, j, jm, jp, k, km, kp):
    return (b[i, j, k] + _nsum(x, m, g0, g1, g2, i, im, ip, j, jm, jp, k, km, kp)) * inv_diag[
        i, j, k
    ]


@njit(inline="always")
def _rb_plane(x, b, inv_diag, m, g0, g1, g2, i, colour, backward, tmp):
    """One colour of plane ``i`` of a red-black sweep (``backward``: every loop reversed)."""
    n0, n1, n2 = x.shape
    im, ip = _wrap(i, n0)
    for jj in range(n1):
        j = n1 - 1 - jj if backward else jj
        jm, jp = _wrap(j, n1)
        first = (colour + i + j) % 2
        last = n2 - 1 if (n2 - 1 - first) % 2 == 0 else n2 - 2
        lo = first if first > 0 else 2  # interior cells of this colour: skip k = 0 ...
        hi = last if last < n2 - 1 else last - 2  # ... and k = n2 - 1
        do_first = first == 0
        do_last = last == n2 - 1 and n2 > 1
        k = n2 - 1
        if backward and do_last:
            x[i, j, k] = _gs_cell(x, b, inv_diag, m, g0, g1, g2, i, im, ip, j, jm, jp, k, k - 1, 0)
        if not backward and do_first:
            x[i, j, 0] = _gs_cell(
                x, b, inv_diag, m, g0, g1, g2, i, im, ip, j, jm, jp, 0, n2 - 1, 1 % n2
            )
        # The interior cells of one colour depend only on the other colour: the update is
        # computed for the whole interior in one contiguous (SIMD) loop and stored for this
        # colour by a strided copy (a stride-2 loop does not vectorise); bit-identical.
        for kk in range(1, n2 - 1):
            tmp[kk] = _gs_cell(
                x, b, inv_diag, m, g0, g1, g2, i, im, ip, j, jm, jp, kk, kk - 1, kk + 1
            )
        for kk in range(lo, hi + 1, 2):
            x[i, j, kk] = tmp[kk]
        if backward and do_first:
            x[i, j, 0] = _gs_cell(
                x, b, inv_diag, m, g0, g1, g2, i, im, ip, j, jm, jp, 0, n2 - 1, 1 % n2
            )
        if not backward and do_last:
            x[i, j, k] = _gs_cell(x, b, inv_diag, m, g0, g1, g2, i, im, ip, j, jm, jp, k, k - 1, 0)


@njit
def _wraps_axis0(m):
    """Whether any edge wraps around axis 0 (a periodic first axis with an open seam)."""
    for v in m[m.shape[0] - 1].ravel():
        if edge_conductance(v, 0, 1.0) != 0.0:
            return True
    return False


@njit(inline="always")
def _red_from_zero_plane(x, b, inv_diag, i):
    """The first (red) half-sweep of plane ``i`` from x = 0: red cells b / d, black 0 (valid
    when the colours are independent: a red cell's neighbours are all black, still zero)."""
    n1, n2 = x.shape[1], x.shape[2]
    for j in range(n1):
        first = (i + j) % 2
        for k in range(1 - first, n2, 2):
            x[i, j, k] = 0.0
        for k in range(first, n2, 2):
            x[i, j, k] = (b[i, j, k] + 0.0) * inv_diag[i, j, k]


@njit(inline="always")
def _stage_plane(x, b, inv_diag, m, g0, g1, g2, from_zero, colour_offset, s, i, backward, tmp):
    """Stage ``s`` of the pipeline on plane ``i``: the half-sweep of colour
    (s + colour_offset) % 2, stage 0 from x = 0 if ``from_zero``."""
    if s == 0 and from_zero:
        _red_from_zero_plane(x, b, inv_diag, i)
    else:
        _rb_plane(x, b, inv_diag, m, g0, g1, g2, i, (s + colour_offset) % 2, backward, tmp)


@njit
def grid3_pipeline(x, b, inv_diag, m, g0, g1, g2, stages, from_zero, colour_offset, backward,
                   lo, hi, cut_lo, cut_hi):
    """``stages`` half-sweeps over planes ``lo:hi``, pipelined: stage s runs on plane t - s at
    step t, one plane behind stage s - 1. ``backward``: planes in reverse order (the exact
    adjoint when the colours are not independent; only over the whole grid). At a ``cut``
    edge stage s stops s + 1 planes short (a neighbour band is beyond, see
    :func:`planners._grid2_kernels.grid2_pipeline`); :func:`grid3_seam` finishes them."""
    tmp = np.empty_like(x[0, 0])
    n0 = x.shape[0]
    for t in range(lo, hi + stages - 1):
        for s in range(stages):
            i = pipeline_row(t, s, lo, hi, cut_lo, cut_hi, n0, backward)
            if i < 0:
                continue
            _stage_plane(x, b, inv_diag, m, g0, g1, g2, from_zero, colour_offset, s, i,
                         backward, tmp)


@njit
def grid3_seam(x, b, inv_diag, m, g0, g1, g2, stages, from_zero, colour_offset, edge):
    """The planes that the two bands meeting at plane ``edge`` left out, stage by stage (see
    :func:`planners._grid2_kernels.grid2_seam`)."""
    tmp = np.empty_like(x[0, 0])
    for s in range(stages):
        for i in range(edge - s - 1, edge + s + 1):
            _stage_plane(x, b, inv_diag, m, g0, g1, g2, from_zero, colour_offset, s, i, False,
                         tmp)


@njit
def grid3_red_black(x, b, inv_diag, m, g0, g1, g2, reverse, sweeps, independent):
    """``sweeps`` red-black Gauss-Seidel sweeps in place: red then black, or (``reverse``)
    the exact adjoint, black then red. ``independent``: no two cells of one colour touch
    (then the adjoint keeps the forward plane order). Pipelined over the planes."""
    n0 = x.shape[0]
    stages = 2 * sweeps
    backward = reverse and not independent
    if _wraps_axis0(m):
        tmp = np.empty_like(x[0, 0])
        for s in range(stages):
            colour = 1 - s % 2 if reverse else s % 2
            for ii in range(n0):
                i = n0 - 1 - ii if backward else ii
                _rb_plane(x, b, inv_diag, m, g0, g1, g2, i, colour, backward, tmp)
        return
    grid3_pipeline(x, b, inv_diag, m, g0, g1, g2, stages, False, 1 if reverse else 0, backward,
                   0, n0, 0, 0)


@njit
def grid3_smooth_restrict(
    x, b, inv_diag, excess, m, g0, g1, g2, sweeps, aggregate, coarse, zero_start, independent
):
    """``sweeps`` forward sweeps (pipelined), then coarse = P^T (b - A x) in a second pass.
    ``zero_start``: from x = 0 whatever ``x`` holds (the cycle's first visit; needs
    ``independent``). The restriction as one more stage of the pipeline measured slower
    (128^3, 2 sweeps: 23-25 ms against 18.5 ms, bit-identical)."""
    n0 = x.shape[0]
    coarse[:] = 0.0
    if _wraps_axis0(m):
        if zero_start:
            x[:] = 0.0
        grid3_red_black(x, b, inv_diag, m, g0, g1, g2, False, sweeps, independent)
    else:
        if zero_start:  # plane 0 reads the last plane through a zero (wrap) conductance
            x[n0 - 1] = 0.0
        grid3_pipeline(x, b, inv_diag, m, g0, g1, g2, 2 * sweeps, zero_start, 0, False, 0, n0,
                       0, 0)
    grid3_restrict_planes(x, b, excess, m, g0, g1, g2, aggregate, coarse, 0, n0)


@njit(inline="always")
def _prolong_plane(x, aggregate, coarse, scale, i):
    """x += scale P coarse over plane ``i``."""
    xi = x[i].ravel()
    ai = aggregate[i].ravel()
    for k in range(xi.size):
        a = ai[k]
        if a >= 0:
            xi[k] += scale * coarse[a]


@njit
def grid3_prolong_planes(x, aggregate, coarse, scale, lo, hi):
    """x += scale P coarse over planes ``lo:hi``."""
    for i in range(lo, hi):
        _prolong_plane(x, aggregate, coarse, scale, i)


@njit
def grid3_prolong_smooth(
    x, b, inv_diag, m, g0, g1, g2, sweeps, aggregate, coarse, scale, independent
):
    """x += scale P coarse, then ``sweeps`` reverse (adjoint) sweeps. Two passes: the
    correction as the first stage of the sweeps' pipeline measured slower (128^3, 2 sweeps:
    21-25 ms against 17-18 ms)."""
    grid3_prolong_planes(x, aggregate, coarse, scale, 0, x.shape[0])
    grid3_red_black(x, b, inv_diag, m, g0, g1, g2, True, sweeps, independent)
