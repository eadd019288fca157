"""The weighted degree of a grid's free cells, compiled: one pass per axis over the cells.

The NumPy form (:func:`grid_degree_reference`, two ``np.roll`` copies per axis) took 11-18
ms at 1024^2 and 32-52 ms at 128^3, as long as a twentieth of a cold solve; the kernels take
1 (2-D: both axes in one pass) and 4-5 ms. Both add, per cell, the forward and then the
backward edge of each axis in axis order, so the values are the same bit for bit
(:mod:`planners._refresh` recomputes degrees in that order and relies on it).
"""

import numpy as np

from ._jit import njit

__all__ = ["grid_degree", "grid_degree_reference"]


def grid_degree(shape, conductances, periodic, free):
    """Sum of the conductances of the edges between free cells, per cell (flat, float64).

    ``conductances`` and ``periodic``: one per axis; ``free``: bool of ``shape``. In 2-D
    both axes in one pass over the rows (:func:`_plane_rows`; 1024^2: ~3.5 -> 1.0 ms, and
    no faster on two threads).
    """
    if len(shape) == 2:
        out = np.empty(shape)
        _plane_rows(free, float(conductances[0]), float(conductances[1]), bool(periodic[0]),
                    bool(periodic[1]), out, 0, shape[0])
        return out.reshape(-1)
    out = np.zeros(shape)
    for axis, n in enumerate(shape):
        outer, inner = int(np.prod(shape[:axis])), int(np.prod(shape[axis + 1 :]))
        c, wrap = float(conductances[axis]), bool(periodic[axis])
        if inner == 1:
            _last_axis(free.reshape(outer, n), c, wrap, out.reshape(outer, n))
        else:
            view = (outer, n, inner)
            _middle_axis(free.reshape(view), c, wrap, out.reshape(view))
    return out.reshape(-1)


@njit
def _plane_rows(free, c0, c1, periodic0, periodic1, out, lo, hi):
    """Rows ``lo..hi`` of a 2-D degree: per cell the forward then the backward edge of axis
    0, then of axis 1, added to +0.0 in that order (the axis-by-axis passes' order)."""
    n0, n1 = free.shape
    for i in range(lo, hi):
        up = i + 1 if i + 1 < n0 else (0 if periodic0 else -1)
        down = i - 1 if i > 0 else (n0 - 1 if periodic0 else -1)
        if up >= 0 and down >= 0:
            for k in range(n1):
                f = free[i, k]
                out[i, k] = (0.0 + c0 * (f & free[up, k])) + c0 * (f & free[down, k])
        elif up >= 0:
            for k in range(n1):
                out[i, k] = (0.0 + c0 * (free[i, k] & free[up, k])) + 0.0
        elif down >= 0:
            for k in range(n1):
                out[i, k] = (0.0 + 0.0) + c0 * (free[i, k] & free[down, k])
        else:
            for k in range(n1):
                out[i, k] = 0.0
        _last_axis_row(free, c1, periodic1, out, i)


@njit
def _middle_axis(free, c, periodic, out):
    """Adds the edges along the middle axis of (outer, n, inner) views: rows of ``inner``
    contiguous cells, a branch-free inner loop."""
    n0, n, n2 = free.shape
    for i in range(n0):
        for j in range(n):
            up = j + 1 if j + 1 < n else (0 if periodic else -1)
            down = j - 1 if j > 0 else (n - 1 if periodic else -1)
            if up >= 0 and down >= 0:
                for k in range(n2):
                    f = free[i, j, k]
                    out[i, j, k] = (out[i, j, k] + c * (f & free[i, up, k])) + c * (
                        f & free[i, down, k])
            elif up >= 0:
                for k in range(n2):
                    out[i, j, k] = (out[i, j, k] + c * (free[i, j, k] & free[i, up, k])) + 0.0
            elif down >= 0:
                for k in range(n2):
                    out[i, j, k] = (out[i, j, k] + 0.0) + c * (free[i, j, k] & free[i, down, k])


@njit
def _last_axis(free, c, periodic, out):
    """Adds the edges along the last (contiguous) axis of (outer, n) views."""
    for i in range(free.shape[0]):
        _last_axis_row(free, c, periodic, out, i)


@njit(inline="always")
def _last_axis_row(free, c, periodic, out, i):
    """Adds the edges along the last axis to row ``i`` of (outer, n) views."""
    n = free.shape[1]
    for j in range(1, n - 1):
        f = free[i, j]
        out[i, j] = (out[i, j] + c * (f & free[i, j + 1])) + c * (f & free[i, j - 1])
    if n == 1:
        return  # no edge: the reference adds +0.0 twice, which changes nothing
    first, last = free[i, 0], free[i, n - 1]
    wrap = (first & last) if periodic else False
    out[i, 0] = (out[i, 0] + c * (first & free[i, 1])) + c * wrap
    out[i, n - 1] = (out[i, n - 1] + c * wrap) + c * (last & free[i, n - 2])


def grid_degree_reference(shape, conductances, periodic, free):
    """:func:`grid_degree` in NumPy, axis by axis (the slow, obvious twin)."""
    out = np.zeros(shape)
    for k in range(len(shape)):
        fwd = free & np.roll(free, -1, axis=k)  # the edge (cell, cell + e_k) is kept
        if not periodic[k]:
            idx = [slice(None)] * len(shape)
            idx[k] = -1
            fwd[tuple(idx)] = False
        c = conductances[k]
        out += c * fwd
        out += c * np.roll(fwd, 1, axis=k)
    return out.reshape(-1)
