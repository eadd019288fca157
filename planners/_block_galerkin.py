"""The Galerkin product P^T A P of the block aggregates of :mod:`planners._block_aggregate`.

:func:`block_galerkin` returns exactly the CSR arrays of the generic block-by-block kernel
``_galerkin_generic``, bit for bit, which the tests compare with (``_galerkin(...,
generic=True)``) and which runs the shapes the fast paths do not cover. The speed:

* Sweep 1, the one pass over the fine arrays, finds each block's piece (-1 none,
  -2 several) and, for the face between two neighbour blocks, the sum of its conductances
  subtracted from zero in block order and whether one is non-zero; both blocks list the
  face's cells in the same order, so this is the reference's value of the coarse entry in
  either row. It also computes the diagonal and excess of every one-piece block in the
  reference's order (cell by cell; per cell its internal edges axis by axis; an inactive
  cell adds zero, its conductances being zero). Sweep 2 writes the rows: a one-piece block
  whose neighbours have at most one piece each takes its six (four) entries from the faces,
  in aggregate order except at a wrap (then a short insertion sort); another full block goes
  through a per-piece routine (internal edges with a non-zero conductance always join cells
  of one piece, so each side's entries are conductances subtracted in cell order); a partial
  block (odd sizes) through a faithful copy of the reference. Grids with fewer than 3 blocks
  along an axis, and a (1, n1, n2) call with a non-zero axis-0 (self-loop) conductance, take
  the faithful copy throughout.

Preconditions (what ``grid_conductances`` and ``GridMultigridSolver`` provide; the reference
gives meaningless rows without them too): a conductance is zero unless both of its cells are
active, and ``aggregate`` passed to :func:`block_galerkin` is
:func:`~planners._block_aggregate.block_aggregate`'s.

A quirk kept for exactness: the reference finds an internal edge by the difference of flat
indices, which aliases when an inner axis has 1 or 2 cells (with 2 cells along the last axis,
cells (j, 1) and (j + 1, 0) differ by one and are joined when the wrap conductance of (j, 1)
is non-zero). Such shapes (last axis <= 2, or middle axis <= 2 in 3-D) take the faithful copy,
so the results stay identical; real grids do not have them with a wrap (a periodic
``GridGraph`` axis has at least 3 cells).

See :mod:`planners._block_setup` for the measurements and the memory layout.
"""

import numpy as np

from ._block_aggregate import block_cells, flat_contiguous
from ._buffers import POOL
from ._csr_kernels import sort_row
from ._jit import njit

__all__ = ["block_galerkin"]


# ---------------------------------------------------------------------------------------
# Galerkin product
# ---------------------------------------------------------------------------------------
@njit
def _generic_block(n0, n1, n2, bi, bj, bk, fine, rows, nxt, scratch):
    """The reference's rows for the pieces of one block (any block, any shape); returns the
    new fill. Entries are appended in order of first contribution and sorted at the end,
    like the reference's marker arrays."""
    d, ex, f0, f1, f2, agg = fine
    indptr, indices, data, c_diag, c_excess = rows
    cells, nbr, cond = scratch
    m = block_cells(n0, n1, n2, bi, bj, bk, cells)
    lo_agg = agg.size
    hi_agg = -1
    for u in range(m):
        a = agg[cells[u]]
        if a >= 0:
            lo_agg = min(lo_agg, a)
            hi_agg = max(hi_agg, a)
    for big in range(lo_agg, hi_agg + 1):
        lo = nxt
        for u in range(m):
            here = cells[u]
            if agg[here] != big:
                continue
            k = here % n2
            j = (here // n2) % n1
            i = here // (n1 * n2)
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
                other = agg[nbr[t]]
                if other == big:
                    c_diag[big] -= cond[t]
                    continue
                q = lo
                while q < nxt and indices[q] != other:
                    q += 1
                if q == nxt:
                    indices[nxt] = other
                    data[nxt] = 0.0
                    nxt += 1
                data[q] -= cond[t]
        sort_row(indices, data, lo, nxt)
        indptr[big + 1] = nxt
    return nxt


@njit
def _galerkin_generic(
    n0, n1, n2, d, ex, f0, f1, f2, agg, n_agg, indptr, indices, data, c_diag, c_excess
):
    """The reference Galerkin product, block by block, into the given outputs; returns the
    number of entries."""
    cells = np.empty(8, dtype=np.int64)
    nbr = np.empty(6, dtype=np.int64)
    cond = np.empty(6)
    # the reference block's inputs, outputs and scratch, bundled for its calls
    fine = (d, ex, f0, f1, f2, agg)
    rows = (indptr, indices, data, c_diag, c_excess)
    scratch = (cells, nbr, cond)
    nxt = np.int64(0)  # not a literal: one compilation of the callees
    for bi in range((n0 + 1) // 2):
        for bj in range((n1 + 1) // 2):
            for bk in range((n2 + 1) // 2):
                nxt = _generic_block(n0, n1, n2, bi, bj, bk, fine, rows, nxt, scratch)
    return nxt


_BIG = 1 << 62  # above every aggregate number


@njit(inline="always")
def _join(hi, lo, a):
    """Running (largest aggregate, smallest non-negative aggregate) of a block's cells."""
    return max(hi, a), min(lo, a if a >= 0 else _BIG)


@njit(inline="always")
def _piece_of(hi, lo):
    """The block's one piece, -1 when it has no active cell, -2 when it has several."""
    return hi if hi < 0 or lo == hi else -2


@njit(inline="always")
def _face4(x0, x1, x2, x3):
    return (((0.0 - x0) - x1) - x2) - x3


@njit(inline="always")
def _open4(x0, x1, x2, x3):
    return (x0 != 0.0) | (x1 != 0.0) | (x2 != 0.0) | (x3 != 0.0)


@njit(inline="always")
def _masked(x, g):
    return x if g >= 0 else 0.0


@njit(inline="always")
def _one2(m0, x0, m1, x1):
    """Both cells of a side reach one aggregate: (whether there is an entry, its value).
    Subtracting a masked or zero conductance as +0.0 leaves the value's bits unchanged."""
    y0 = x0 if m0 else 0.0
    y1 = x1 if m1 else 0.0
    return (y0 != 0.0) | (y1 != 0.0), (0.0 - y0) - y1


@njit(inline="always")
def _two2(m0, a0, x0, m1, a1, x1):
    """The two cells of a side reach different aggregates: (count, col, val, col, val) of the
    entries, sorted."""
    ok0 = m0 and x0 != 0.0
    ok1 = m1 and x1 != 0.0
    if ok0 and ok1:
        if a0 < a1:
            return 2, a0, 0.0 - x0, a1, 0.0 - x1
        return 2, a1, 0.0 - x1, a0, 0.0 - x0
    if ok0:
        return 1, a0, 0.0 - x0, a1, 0.0
    return int(ok1), a1, 0.0 - x1, a0, 0.0


@njit
def _block_rows2(
    n2,
    p,
    up,
    down,
    left,
    right,
    wraps,
    d,
    ex,
    c1,
    c2,
    agg,
    n_agg,
    indptr,
    indices,
    data,
    c_diag,
    c_excess,
    nxt,
):
    """Rows of the pieces of the full 2 x 2 block at flat cell ``p`` of a (1, n1, n2) grid
    whose neighbour blocks are distinct (any pieces here and next door); returns the fill.
    ``up``/``down`` (from the block's first/second row) and ``left``/``right`` (from its
    first/second column): flat offsets to the cells beyond the block, wrapped."""
    p01, p10, p11 = p + 1, p + n2, p + n2 + 1
    g00, g01, g10, g11 = agg[p], agg[p01], agg[p10], agg[p11]
    lo = n_agg
    hi = -1
    for g in (g00, g01, g10, g11):
        if g >= 0:
            lo = min(lo, g)
            hi = max(hi, g)
    v0, v1, h0, h1 = c1[p], c1[p01], c2[p], c2[p10]  # internal edges
    for big in range(lo, hi + 1):
        m00, m01, m10, m11 = g00 == big, g01 == big, g10 == big, g11 == big
        # the reference's order: cell by cell, per cell its internal edge along the first
        # axis, then along the second (an internal edge of a piece's cell that is not in
        # the piece has zero conductance, so subtracting it changes nothing)
        x = 0.0
        e = 0.0
        if m00:
            x = ((x + d[p]) - v0) - h0
            e += ex[p]
        if m01:
            x = ((x + d[p01]) - v1) - h0
            e += ex[p01]
        if m10:
            x = ((x + d[p10]) - v0) - h1
            e += ex[p10]
        if m11:
            x = ((x + d[p11]) - v1) - h1
            e += ex[p11]
        c_diag[big] = x
        c_excess[big] = e
        row = nxt
        # sides in aggregate order away from the wraps: above, left, right, below; each
        # the pair of cells in block order with their neighbours and edges
        for side in range(4):
            if side == 0:
                q = p + up
                ma, mb, qa, qb, xa, xb = m00, m01, q, q + 1, c1[q], c1[q + 1]
            elif side == 1:
                q = p + left
                ma, mb, qa, qb, xa, xb = m00, m10, q, q + n2, c2[q], c2[q + n2]
            elif side == 2:
                q = p01 + right
                ma, mb, qa, qb, xa, xb = m01, m11, q, q + n2, c2[p01], c2[p11]
            else:
                q = p10 + down
                ma, mb, qa, qb, xa, xb = m10, m11, q, q + 1, c1[p10], c1[p11]
            aa = agg[qa]
            ab = agg[qb]
            if aa == ab:
                on, val = _one2(ma, xa, mb, xb)
                indices[nxt] = aa
                data[nxt] = val
                nxt += on
            else:
                n, ca, va, cb, vb = _two2(ma, aa, xa, mb, ab, xb)
                indices[nxt] = ca
                data[nxt] = va
                indices[nxt + 1] = cb
                data[nxt + 1] = vb
                nxt += n
        if wraps:
            sort_row(indices, data, row, nxt)
        indptr[big + 1] = nxt
    return nxt


@njit
def _faces2(n1, n2, d, ex, c1, c2, agg, piece, face, opened, c_diag, c_excess):
    """Sweep 1 of the 2-D Galerkin, the one pass over the fine grid (contiguous loops over a
    block row): the piece of each block (``piece`` (blocks,), -1 none, -2 several); for the
    face after each block along each axis, the sum of its conductances subtracted from zero
    in block order (``face`` (2, blocks)) and whether one of them is non-zero (``opened``),
    a value that is the same seen from either side, since both blocks list the face's cells
    in the same order; and the diagonal and excess of each full block with one piece."""
    b1, b2 = (n1 + 1) // 2, (n2 + 1) // 2
    nf1, nf2 = n1 // 2, n2 // 2
    face_j, face_k = face[0], face[1]  # along the first / second axis
    open_j, open_k = opened[0], opened[1]
    one_d = np.empty(nf2)
    one_e = np.empty(nf2)
    for bj in range(b1):
        r0 = 2 * bj * n2
        r1 = r0 + n2
        g0 = agg[r0:]
        pc = piece[bj * b2 : (bj + 1) * b2]
        if bj < nf1:
            g1 = agg[r1:]
            for bk in range(nf2):
                k = 2 * bk
                hi, lo = _join(-1, _BIG, g0[k])
                hi, lo = _join(hi, lo, g0[k + 1])
                hi, lo = _join(hi, lo, g1[k])
                hi, lo = _join(hi, lo, g1[k + 1])
                pc[bk] = _piece_of(hi, lo)
            if nf2 < b2:
                hi, lo = _join(-1, _BIG, g0[n2 - 1])
                hi, lo = _join(hi, lo, g1[n2 - 1])
                pc[nf2] = _piece_of(hi, lo)
            x0, x1 = c2[r0 + 1 :], c2[r1 + 1 :]  # the block's cells 1 and 3
            fk = face_k[bj * b2 : (bj + 1) * b2]
            ok = open_k[bj * b2 : (bj + 1) * b2]
            for bk in range(nf2):
                y0, y1 = x0[2 * bk], x1[2 * bk]
                fk[bk] = (0.0 - y0) - y1
                ok[bk] = (y0 != 0.0) | (y1 != 0.0)
            if nf2 < b2:  # the partial last block's face is its single column
                y0, y1 = c2[r0 + n2 - 1], c2[r1 + n2 - 1]
                fk[nf2] = (0.0 - y0) - y1
                ok[nf2] = (y0 != 0.0) | (y1 != 0.0)
            # the diagonal and excess of each block as one piece, in the reference's order
            # (cell by cell; per cell its internal edge along the first axis, then the
            # second) from 0.0; inactive cells add zero (their conductances are zero)
            d0, d1, v0, h0, h1 = d[r0:], d[r1:], c1[r0:], c2[r0:], c2[r1:]
            for bk in range(nf2):
                k = 2 * bk
                x = ((0.0 + _masked(d0[k], g0[k])) - v0[k]) - h0[k]
                one_d[bk] = ((x + _masked(d0[k + 1], g0[k + 1])) - v0[k + 1]) - h0[k]
            for bk in range(nf2):
                k = 2 * bk
                x = ((one_d[bk] + _masked(d1[k], g1[k])) - v0[k]) - h1[k]
                one_d[bk] = ((x + _masked(d1[k + 1], g1[k + 1])) - v0[k + 1]) - h1[k]
            e0, e1 = ex[r0:], ex[r1:]
            for bk in range(nf2):
                k = 2 * bk
                e = (0.0 + _masked(e0[k], g0[k])) + _masked(e0[k + 1], g0[k + 1])
                one_e[bk] = (e + _masked(e1[k], g1[k])) + _masked(e1[k + 1], g1[k + 1])
            for bk in range(nf2):
                g = pc[bk]
                if g >= 0:
                    c_diag[g] = one_d[bk]
                    c_excess[g] = one_e[bk]
        else:
            for bk in range(b2):
                hi, lo = _join(-1, _BIG, g0[2 * bk])
                if 2 * bk + 1 < n2:
                    hi, lo = _join(hi, lo, g0[2 * bk + 1])
                pc[bk] = _piece_of(hi, lo)
        y = c1[(r1 if bj < nf1 else r0) :]  # the face's row: the block's last
        fj = face_j[bj * b2 : (bj + 1) * b2]
        oj = open_j[bj * b2 : (bj + 1) * b2]
        for bk in range(nf2):
            y0, y1 = y[2 * bk], y[2 * bk + 1]
            fj[bk] = (0.0 - y0) - y1
            oj[bk] = (y0 != 0.0) | (y1 != 0.0)


@njit
def _rows2(
    n1,
    n2,
    d,
    ex,
    c0,
    c1,
    c2,
    agg,
    n_agg,
    piece,
    face,
    opened,
    indptr,
    indices,
    data,
    c_diag,
    c_excess,
):
    """Sweep 2 of the 2-D Galerkin: the rows. A full block with one piece whose neighbours
    have at most one piece each takes its entries from the faces of sweep 1; another full
    block goes through ``_block_rows2``, a partial one through the reference's code.
    Returns the number of entries."""
    b1, b2 = (n1 + 1) // 2, (n2 + 1) // 2
    nf1, nf2 = n1 // 2, n2 // 2
    one, zero = np.int64(1), np.int64(0)  # the layer of a (1, n1, n2) grid, as int64
    cells = np.empty(8, dtype=np.int64)
    nbr = np.empty(6, dtype=np.int64)
    cond = np.empty(6)
    # the reference block's inputs, outputs and scratch, bundled for its calls
    fine = (d, ex, c0, c1, c2, agg)
    rows = (indptr, indices, data, c_diag, c_excess)
    scratch = (cells, nbr, cond)
    face_j, face_k = face[0], face[1]
    open_j, open_k = opened[0], opened[1]
    nxt = np.int64(0)  # not a literal: one compilation of the callees
    for bj in range(b1):
        if bj >= nf1:  # partial last block row
            for bk in range(b2):
                nxt = _generic_block(one, n1, n2, zero, bj, bk, fine, rows, nxt, scratch)
            continue
        j = 2 * bj
        r0 = j * n2
        bjm = bj - 1 if bj > 0 else b1 - 1
        bjp = bj + 1 if bj + 1 < b1 else 0
        up = (j - 1 if j > 0 else n1 - 1) * n2 - r0
        down = (j + 2 if j + 2 < n1 else 0) * n2 - (r0 + n2)
        wrap_row = bj == 0 or j + 2 >= n1
        row, row_m, row_p = bj * b2, bjm * b2, bjp * b2
        for bk in range(nf2):
            g = piece[row + bk]
            if g == -1:
                continue
            bkm = bk - 1 if bk > 0 else b2 - 1
            bkp = bk + 1 if bk + 1 < b2 else 0
            gu, gl = piece[row_m + bk], piece[row + bkm]
            gr, gd = piece[row + bkp], piece[row_p + bk]
            k = 2 * bk
            wraps = wrap_row or bk == 0 or k + 2 >= n2
            if g < 0 or min(gu, gl, gr, gd) == -2:
                left = (k - 1 if k > 0 else n2 - 1) - k
                right = (k + 2 if k + 2 < n2 else 0) - (k + 1)
                nxt = _block_rows2(
                    n2,
                    r0 + k,
                    up,
                    down,
                    left,
                    right,
                    wraps,
                    d,
                    ex,
                    c1,
                    c2,
                    agg,
                    n_agg,
                    indptr,
                    indices,
                    data,
                    c_diag,
                    c_excess,
                    nxt,
                )
                continue
            lo = nxt
            # above, left, right, below: in aggregate order away from the wraps (an empty
            # neighbour's -1 is written and not kept: its face is closed)
            indices[nxt] = gu
            data[nxt] = face_j[row_m + bk]
            nxt += open_j[row_m + bk]
            indices[nxt] = gl
            data[nxt] = face_k[row + bkm]
            nxt += open_k[row + bkm]
            indices[nxt] = gr
            data[nxt] = face_k[row + bk]
            nxt += open_k[row + bk]
            indices[nxt] = gd
            data[nxt] = face_j[row + bk]
            nxt += open_j[row + bk]
            if wraps:
                sort_row(indices, data, lo, nxt)
            indptr[g + 1] = nxt
        for bk in range(nf2, b2):  # partial last block of the row
            nxt = _generic_block(one, n1, n2, zero, bj, bk, fine, rows, nxt, scratch)
    return nxt


@njit(inline="always")
def _one4(m0, x0, m1, x1, m2, x2, m3, x3):
    """The 4 cells of a side reach one aggregate: (whether there is an entry, its value)."""
    y0 = x0 if m0 else 0.0
    y1 = x1 if m1 else 0.0
    y2 = x2 if m2 else 0.0
    y3 = x3 if m3 else 0.0
    on = (y0 != 0.0) | (y1 != 0.0) | (y2 != 0.0) | (y3 != 0.0)
    return on, (((0.0 - y0) - y1) - y2) - y3


@njit
def _side_entries(m0, a0, x0, m1, a1, x1, m2, a2, x2, m3, a3, x3, indices, data, nxt):
    """Entries of a side whose 4 cells reach several aggregates: summed per aggregate in
    cell order, in order of first contribution (the row is sorted afterwards)."""
    lo = nxt
    for t in range(4):
        if t == 0:
            m, a, x = m0, a0, x0
        elif t == 1:
            m, a, x = m1, a1, x1
        elif t == 2:
            m, a, x = m2, a2, x2
        else:
            m, a, x = m3, a3, x3
        if m and x != 0.0:
            r = lo
            while r < nxt and indices[r] != a:
                r += 1
            if r == nxt:
                indices[nxt] = a
                data[nxt] = 0.0 - x
                nxt += 1
            else:
                data[r] -= x
    return nxt


@njit
def _block_rows3(
    s0,
    s1,
    p,
    im,
    ip,
    jm,
    jp,
    km,
    kp,
    wraps,
    d,
    ex,
    c0,
    c1,
    c2,
    agg,
    n_agg,
    indptr,
    indices,
    data,
    c_diag,
    c_excess,
    nxt,
):
    """Rows of the pieces of the full 2 x 2 x 2 block at flat cell ``p`` whose neighbour
    blocks are distinct (any pieces here and next door); returns the fill. ``im``/``ip``
    etc.: flat offsets from the block's first/second layer along an axis to the cells
    beyond the block, wrapped."""
    s01 = s0 + s1
    lo = n_agg
    hi = -1
    for u in range(8):
        a = agg[p + (u >> 2) * s0 + ((u >> 1) & 1) * s1 + (u & 1)]
        if a >= 0:
            lo = min(lo, a)
            hi = max(hi, a)
    for big in range(lo, hi + 1):
        m = 0
        x = 0.0
        e = 0.0
        for u in range(8):  # the reference's order: cell by cell, axis by axis
            di, dj, dk = u >> 2, (u >> 1) & 1, u & 1
            r = p + di * s0 + dj * s1 + dk
            if agg[r] == big:
                m |= 1 << u
                x = (((x + d[r]) - c0[r - di * s0]) - c1[r - dj * s1]) - c2[r - dk]
                e += ex[r]
        c_diag[big] = x
        c_excess[big] = e
        row = nxt
        sort = wraps
        # sides in aggregate order away from the wraps: -i, -j, -k, +k, +j, +i; each: its 4
        # cells in block order (mask bits), their neighbours beyond the block (q + the
        # steps t1, t2, t1 + t2) and the edges' conductances
        for side in range(6):
            if side == 0:  # cells 0 1 2 3, edges stored at the neighbour
                q, t1, t2 = p + im, 1, s1
                x0, x1, x2, x3 = c0[q], c0[q + 1], c0[q + s1], c0[q + s1 + 1]
                w0, w1, w2, w3 = 1, 2, 4, 8
            elif side == 1:  # cells 0 1 4 5
                q, t1, t2 = p + jm, 1, s0
                x0, x1, x2, x3 = c1[q], c1[q + 1], c1[q + s0], c1[q + s0 + 1]
                w0, w1, w2, w3 = 1, 2, 16, 32
            elif side == 2:  # cells 0 2 4 6
                q, t1, t2 = p + km, s1, s0
                x0, x1, x2, x3 = c2[q], c2[q + s1], c2[q + s0], c2[q + s01]
                w0, w1, w2, w3 = 1, 4, 16, 64
            elif side == 3:  # cells 1 3 5 7, edges stored at the block's cells
                r = p + 1
                q, t1, t2 = r + kp, s1, s0
                x0, x1, x2, x3 = c2[r], c2[r + s1], c2[r + s0], c2[r + s01]
                w0, w1, w2, w3 = 2, 8, 32, 128
            elif side == 4:  # cells 2 3 6 7
                r = p + s1
                q, t1, t2 = r + jp, 1, s0
                x0, x1, x2, x3 = c1[r], c1[r + 1], c1[r + s0], c1[r + s0 + 1]
                w0, w1, w2, w3 = 4, 8, 64, 128
            else:  # cells 4 5 6 7
                r = p + s0
                q, t1, t2 = r + ip, 1, s1
                x0, x1, x2, x3 = c0[r], c0[r + 1], c0[r + s1], c0[r + s1 + 1]
                w0, w1, w2, w3 = 16, 32, 64, 128
            a0 = agg[q]
            a1 = agg[q + t1]
            a2 = agg[q + t2]
            a3 = agg[q + t1 + t2]
            m0, m1, m2, m3 = m & w0, m & w1, m & w2, m & w3
            if a0 == a1 and a0 == a2 and a0 == a3:
                on, val = _one4(m0, x0, m1, x1, m2, x2, m3, x3)
                indices[nxt] = a0
                data[nxt] = val
                nxt += on
            else:
                nxt = _side_entries(
                    m0, a0, x0, m1, a1, x1, m2, a2, x2, m3, a3, x3, indices, data, nxt
                )
                sort = True
        if sort:
            sort_row(indices, data, row, nxt)
        indptr[big + 1] = nxt
    return nxt


@njit
def _one_piece3(p0, nf2, s0, s1, d, ex, c0, c1, c2, agg, one_d, one_e):
    """Diagonal and excess of every full block of the block row at flat cell ``p0`` as one
    piece, in the reference's order (cell by cell; per cell its internal edges axis by
    axis, each stored at the lower cell), from 0.0 like the reference. Inactive cells add
    zero (their conductances are zero). Contiguous loops, one per row of the blocks."""
    one_d[:] = 0.0
    one_e[:] = 0.0
    for t in range(4):  # the blocks' rows (di, dj) in block order
        di, dj = t >> 1, t & 1
        r = p0 + di * s0 + dj * s1
        dr, er, gr, x2 = d[r:], ex[r:], agg[r:], c2[r:]
        x0, x1 = c0[r - di * s0 :], c1[r - dj * s1 :]
        for bk in range(nf2):
            k = 2 * bk
            x = (((one_d[bk] + _masked(dr[k], gr[k])) - x0[k]) - x1[k]) - x2[k]
            one_d[bk] = (((x + _masked(dr[k + 1], gr[k + 1])) - x0[k + 1]) - x1[k + 1]) - x2[k]
        for bk in range(nf2):
            k = 2 * bk
            one_e[bk] = (one_e[bk] + _masked(er[k], gr[k])) + _masked(er[k + 1], gr[k + 1])


@njit
def _faces3(n0, n1, n2, d, ex, c0, c1, c2, agg, piece, face, opened, c_diag, c_excess):
    """Sweep 1 of the 3-D Galerkin, the one pass over the fine grid: pieces, faces along
    each axis (``face`` (3, blocks)) and the diagonal of full one-piece blocks, as in
    :func:`_faces2`; contiguous loops over each block row."""
    s0, s1 = n1 * n2, n2
    s01 = s0 + s1
    b0, b1, b2 = (n0 + 1) // 2, (n1 + 1) // 2, (n2 + 1) // 2
    nf0, nf1, nf2 = n0 // 2, n1 // 2, n2 // 2
    one_d = np.empty(nf2)
    one_e = np.empty(nf2)
    for bi in range(b0):
        for bj in range(b1):
            p0 = 2 * bi * s0 + 2 * bj * s1
            row = (bi * b1 + bj) * b2
            pc = piece[row : row + b2]
            full_i, full_j = bi < nf0, bj < nf1
            if full_i and full_j:
                g00, g01, g10, g11 = agg[p0:], agg[p0 + s1 :], agg[p0 + s0 :], agg[p0 + s01 :]
                for bk in range(nf2):
                    k = 2 * bk
                    hi, lo = _join(-1, _BIG, g00[k])
                    hi, lo = _join(hi, lo, g00[k + 1])
                    hi, lo = _join(hi, lo, g01[k])
                    hi, lo = _join(hi, lo, g01[k + 1])
                    hi, lo = _join(hi, lo, g10[k])
                    hi, lo = _join(hi, lo, g10[k + 1])
                    hi, lo = _join(hi, lo, g11[k])
                    hi, lo = _join(hi, lo, g11[k + 1])
                    pc[bk] = _piece_of(hi, lo)
                # faces along axis 2: the block's cells 1 3 5 7 (the single column of a
                # partial last block)
                x00, x01 = c2[p0 + 1 :], c2[p0 + s1 + 1 :]
                x10, x11 = c2[p0 + s0 + 1 :], c2[p0 + s01 + 1 :]
                fk = face[2, row : row + b2]
                ok = opened[2, row : row + b2]
                for bk in range(nf2):
                    k = 2 * bk
                    y0, y1, y2, y3 = x00[k], x01[k], x10[k], x11[k]
                    fk[bk] = _face4(y0, y1, y2, y3)
                    ok[bk] = _open4(y0, y1, y2, y3)
                if nf2 < b2:
                    k = n2 - 1
                    y0, y1, y2, y3 = c2[p0 + k], c2[p0 + s1 + k], c2[p0 + s0 + k], c2[p0 + s01 + k]
                    fk[nf2] = _face4(y0, y1, y2, y3)
                    ok[nf2] = _open4(y0, y1, y2, y3)
                _one_piece3(p0, nf2, s0, s1, d, ex, c0, c1, c2, agg, one_d, one_e)
                for bk in range(nf2):
                    g = pc[bk]
                    if g >= 0:
                        c_diag[g] = one_d[bk]
                        c_excess[g] = one_e[bk]
            if full_i:  # faces along axis 1: cells 2 3 6 7 (the last row of a partial block)
                r = p0 + (s1 if full_j else 0)
                y0, y1 = c1[r:], c1[r + s0 :]
                fj = face[1, row : row + b2]
                oj = opened[1, row : row + b2]
                for bk in range(nf2):
                    k = 2 * bk
                    z0, z1, z2, z3 = y0[k], y0[k + 1], y1[k], y1[k + 1]
                    fj[bk] = _face4(z0, z1, z2, z3)
                    oj[bk] = _open4(z0, z1, z2, z3)
            if full_j:  # faces along axis 0: cells 4 5 6 7 (the last layer of a partial block)
                r = p0 + (s0 if full_i else 0)
                y0, y1 = c0[r:], c0[r + s1 :]
                fi = face[0, row : row + b2]
                oi = opened[0, row : row + b2]
                for bk in range(nf2):
                    k = 2 * bk
                    z0, z1, z2, z3 = y0[k], y0[k + 1], y1[k], y1[k + 1]
                    fi[bk] = _face4(z0, z1, z2, z3)
                    oi[bk] = _open4(z0, z1, z2, z3)
            if not (full_i and full_j) or nf2 < b2:  # blocks missing a layer: their cells
                for bk in range(nf2 if full_i and full_j else 0, b2):
                    hi, lo = -1, _BIG
                    for u in range(8):
                        di, dj, dk = u >> 2, (u >> 1) & 1, u & 1
                        i, j, k = 2 * bi + di, 2 * bj + dj, 2 * bk + dk
                        if i < n0 and j < n1 and k < n2:
                            hi, lo = _join(hi, lo, agg[i * s0 + j * s1 + k])
                    pc[bk] = _piece_of(hi, lo)


@njit
def _clean_rows3(
    bk,
    nf2,
    b2,
    row,
    row_im,
    row_ip,
    row_jm,
    row_jp,
    wrap_ij,
    wrap_sides,
    piece,
    face,
    opened,
    indptr,
    indices,
    data,
    nxt,
):
    """Rows of the blocks of a block row from ``bk`` on while each has one piece (or none)
    and so have its neighbours, from the faces. Returns (the first block that needs
    ``_block_rows3``, or ``nf2``; the fill). A function of its own so that this loop has no
    calls in it."""
    while bk < nf2:
        g = piece[row + bk]
        if g != -1:
            bkm = bk - 1 if bk > 0 else b2 - 1
            bkp = bk + 1 if bk + 1 < b2 else 0
            gim, gjm, gkm = piece[row_im + bk], piece[row_jm + bk], piece[row + bkm]
            gkp, gjp, gip = piece[row + bkp], piece[row_jp + bk], piece[row_ip + bk]
            if g < 0 or min(gim, gjm, gkm, gkp, gjp, gip) == -2:
                return bk, nxt
            lo = nxt
            # -i, -j, -k, +k, +j, +i: in aggregate order away from the wraps (an empty
            # neighbour's -1 is written and not kept: its face is closed)
            indices[nxt] = gim
            data[nxt] = face[0, row_im + bk]
            nxt += opened[0, row_im + bk]
            indices[nxt] = gjm
            data[nxt] = face[1, row_jm + bk]
            nxt += opened[1, row_jm + bk]
            indices[nxt] = gkm
            data[nxt] = face[2, row + bkm]
            nxt += opened[2, row + bkm]
            indices[nxt] = gkp
            data[nxt] = face[2, row + bk]
            nxt += opened[2, row + bk]
            indices[nxt] = gjp
            data[nxt] = face[1, row + bk]
            nxt += opened[1, row + bk]
            indices[nxt] = gip
            data[nxt] = face[0, row + bk]
            nxt += opened[0, row + bk]
            # out of order only when a face across a wrap is open (periodic axes)
            if wrap_ij or bk == 0 or bk + 1 == b2:
                if (
                    (wrap_sides & 1 and opened[0, row_im + bk])
                    or (wrap_sides & 2 and opened[0, row + bk])
                    or (wrap_sides & 4 and opened[1, row_jm + bk])
                    or (wrap_sides & 8 and opened[1, row + bk])
                    or (bk == 0 and opened[2, row + bkm])
                    or (bk + 1 == b2 and opened[2, row + bk])
                ):
                    sort_row(indices, data, lo, nxt)
            indptr[g + 1] = nxt
        bk += 1
    return bk, nxt


@njit
def _rows3(
    n0,
    n1,
    n2,
    d,
    ex,
    c0,
    c1,
    c2,
    agg,
    n_agg,
    piece,
    face,
    opened,
    indptr,
    indices,
    data,
    c_diag,
    c_excess,
):
    """Sweep 2 of the 3-D Galerkin: the rows, as in :func:`_rows2` (``_clean_rows3``,
    ``_block_rows3``, the reference's code for partial blocks). Returns the fill."""
    s0, s1 = n1 * n2, n2
    b0, b1, b2 = (n0 + 1) // 2, (n1 + 1) // 2, (n2 + 1) // 2
    nf0, nf1, nf2 = n0 // 2, n1 // 2, n2 // 2
    cells = np.empty(8, dtype=np.int64)
    nbr = np.empty(6, dtype=np.int64)
    cond = np.empty(6)
    # the reference block's inputs, outputs and scratch, bundled for its calls
    fine = (d, ex, c0, c1, c2, agg)
    rows = (indptr, indices, data, c_diag, c_excess)
    scratch = (cells, nbr, cond)
    nxt = np.int64(0)  # not a literal: one compilation of the callees
    for bi in range(b0):
        i = 2 * bi
        im = ((i - 1 if i > 0 else n0 - 1) - i) * s0
        ip = ((i + 2 if i + 2 < n0 else 0) - (i + 1)) * s0
        bim = bi - 1 if bi > 0 else b0 - 1
        bip = bi + 1 if bi + 1 < b0 else 0
        wrap_i = bi == 0 or i + 2 >= n0
        for bj in range(b1):
            j = 2 * bj
            p0 = i * s0 + j * s1
            if bi >= nf0 or bj >= nf1:
                for bk in range(b2):
                    nxt = _generic_block(n0, n1, n2, bi, bj, bk, fine, rows, nxt, scratch)
                continue
            jm = ((j - 1 if j > 0 else n1 - 1) - j) * s1
            jp = ((j + 2 if j + 2 < n1 else 0) - (j + 1)) * s1
            bjm = bj - 1 if bj > 0 else b1 - 1
            bjp = bj + 1 if bj + 1 < b1 else 0
            wrap_ij = wrap_i or bj == 0 or j + 2 >= n1
            # the sides -i, +i, -j, +j whose neighbour is across a wrap
            wrap_sides = (bi == 0) | ((i + 2 >= n0) << 1) | ((bj == 0) << 2) | ((j + 2 >= n1) << 3)
            row = (bi * b1 + bj) * b2
            row_im = (bim * b1 + bj) * b2
            row_ip = (bip * b1 + bj) * b2
            row_jm = (bi * b1 + bjm) * b2
            row_jp = (bi * b1 + bjp) * b2
            bk = np.int64(0)
            while True:
                bk, nxt = _clean_rows3(
                    bk,
                    nf2,
                    b2,
                    row,
                    row_im,
                    row_ip,
                    row_jm,
                    row_jp,
                    wrap_ij,
                    wrap_sides,
                    piece,
                    face,
                    opened,
                    indptr,
                    indices,
                    data,
                    nxt,
                )
                if bk == nf2:
                    break
                k = 2 * bk
                km = (k - 1 if k > 0 else n2 - 1) - k
                kp = (k + 2 if k + 2 < n2 else 0) - (k + 1)
                wraps = wrap_ij or bk == 0 or k + 2 >= n2
                nxt = _block_rows3(
                    s0,
                    s1,
                    p0 + k,
                    im,
                    ip,
                    jm,
                    jp,
                    km,
                    kp,
                    wraps,
                    d,
                    ex,
                    c0,
                    c1,
                    c2,
                    agg,
                    n_agg,
                    indptr,
                    indices,
                    data,
                    c_diag,
                    c_excess,
                    nxt,
                )
                bk += 1
            for bk in range(nf2, b2):  # partial last block of the row
                nxt = _generic_block(n0, n1, n2, bi, bj, bk, fine, rows, nxt, scratch)
    return nxt


def block_galerkin(shape, diag, excess, c0, c1, c2, aggregate, n_aggregates):
    """P^T A P of the stencil operator for the piecewise-constant P of
    :func:`~planners._block_aggregate.block_aggregate`.

    Same result as the generic kernel (``_galerkin(..., generic=True)``), bit for bit.

    Parameters
    ----------
    shape : array of int, (3,)
        Grid shape (n0, n1, n2); 2-D grids as (1, n0, n1).
    diag, excess, c0, c1, c2 : ndarray of float, ``shape``
        Fine diagonal, row sums (conductance to clamped nodes) and per-axis conductances.
    aggregate : ndarray of int64, (n0 * n1 * n2,)
        From :func:`~planners._block_aggregate.block_aggregate` (-1 for inactive cells).
    n_aggregates : int

    Returns
    -------
    indptr : ndarray of int64, (n_aggregates + 1,)
    indices : ndarray of int32, (nnz,)
        Sorted within each row.
    data : ndarray of float, (nnz,)
        Off-diagonal entries.
    diagonal, excess : ndarray of float, (n_aggregates,)
    """
    return _galerkin(shape, diag, excess, c0, c1, c2, aggregate, n_aggregates, False)


def _galerkin(shape, diag, excess, c0, c1, c2, aggregate, n_aggregates, generic):
    """:func:`block_galerkin`; with ``generic`` always on the reference's path."""
    n0, n1, n2 = (int(s) for s in shape)
    d, ex, f0, f1, f2 = (flat_contiguous(x) for x in (diag, excess, c0, c1, c2))
    agg = flat_contiguous(aggregate)
    n_agg = int(n_aggregates)
    blocks = ((n0 + 1) // 2, (n1 + 1) // 2, (n2 + 1) // 2)
    n_blocks = blocks[0] * blocks[1] * blocks[2]
    n_full = (n0 // 2) * (n1 // 2) * (n2 // 2)
    two = n0 == 1 and min(blocks[1:]) >= 3 and not f0.any()
    fast = not generic and (two or (n0 > 1 and min(blocks) >= 3))
    # outputs and scratch from NumPy (huge pages, see :mod:`planners._block_setup`). Entries: a full
    # block's pieces have at most one per cell and direction out of the block (8 in 2-D,
    # 24 in 3-D), a partial block's (or any block's on the reference's path) at most 6 per
    # cell
    if fast:
        cap = (8 if two else 24) * min(n_agg, n_full) + 24 * (n_blocks - n_full) + 64
    else:
        cap = 6 * d.size + 64
    indptr = np.zeros(n_agg + 1, dtype=np.int64)
    indices = POOL.empty(cap, dtype=np.int32)
    data = POOL.empty(cap)
    c_diag = np.zeros(n_agg)
    c_excess = np.zeros(n_agg)
    outputs = (indptr, indices, data, c_diag, c_excess)
    if not fast:
        nnz = _galerkin_generic(n0, n1, n2, d, ex, f0, f1, f2, agg, n_agg, *outputs)
    else:
        piece = np.empty(n_blocks, dtype=np.int32)
        face = POOL.empty((2 if two else 3, n_blocks))
        opened = np.zeros((2 if two else 3, n_blocks), dtype=np.uint8)
        if two:
            _faces2(n1, n2, d, ex, f1, f2, agg, piece, face, opened, c_diag, c_excess)
            nnz = _rows2(n1, n2, d, ex, f0, f1, f2, agg, n_agg, piece, face, opened, *outputs)
        else:
            _faces3(n0, n1, n2, d, ex, f0, f1, f2, agg, piece, face, opened, c_diag, c_excess)
            nnz = _rows3(n0, n1, n2, d, ex, f0, f1, f2, agg, n_agg, piece, face, opened, *outputs)
    # views, not copies: the rest of the buffers was never touched, so it costs no memory
    return indptr, indices[:nnz], data[:nnz], c_diag, c_excess
