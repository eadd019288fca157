"""The first coarse level of grid multigrid: the connected pieces of each 2 x 2 (x 2) block.

:func:`block_aggregate` numbers the pieces exactly as the generic block-by-block kernel
``_aggregate_generic`` does (blocks in C order, the pieces of a block in the order of their
first active cell), which the tests compare with (``_aggregate(..., generic=True)``) and
which runs the shapes the fast path does not cover. The speed:

* A block's pieces are a function of a few bits: which cells are active and which
  internal edges count (an edge counts when its lower cell is active and its conductance is
  non-zero, as in the reference). In 2-D a 256-entry table maps the 4 active and 4 edge bits
  to each cell's piece number and the number of pieces; in 3-D a 4096-entry table maps the 12
  edge bits to each cell's component root, the number of pieces is the number of active
  roots, and a block with at most one piece (nearly every block of a map) is numbered without
  a loop. Pass 1 computes the bits in contiguous loops over a block row; pass 2 numbers.

See :mod:`planners._block_setup` for the measurements and the memory layout; the coarse
operator of these aggregates is :mod:`planners._block_galerkin`'s.
"""

from functools import cache, lru_cache

import numpy as np

from ._buffers import POOL
from ._jit import njit

__all__ = ["block_aggregate", "block_cells", "flat_contiguous", "missing_axes"]

# ---------------------------------------------------------------------------------------
# connectivity tables. Local cell numbers follow the reference's block order:
# u = 2 * dj + dk in 2-D, u = 4 * di + 2 * dj + dk in 3-D. An edge is (lower, upper) cell.
# ---------------------------------------------------------------------------------------
#: 2-D edge bits: 0: (0, 1) along the last axis from cell 0, 1: (2, 3) from cell 2,
#: 2: (0, 2) along the first axis from cell 0, 3: (1, 3) from cell 1
_EDGES2 = ((0, 1), (2, 3), (0, 2), (1, 3))
#: 3-D edge bits: 0-3 along axis 0 from cells 0-3, 4-7 along axis 1 from cells 0, 1, 4, 5,
#: 8-11 along axis 2 from cells 0, 2, 4, 6
_EDGES3 = (
    tuple((u, u + 4) for u in (0, 1, 2, 3))
    + tuple((u, u + 2) for u in (0, 1, 4, 5))
    + tuple((u, u + 1) for u in (0, 2, 4, 6))
)
#: label of an inactive cell in the 2-D table: count + this is still negative, and the
#: kernel takes max(-1, count + label) to get -1 without a branch
_INACTIVE = -(1 << 40)


def _component_roots(n_cells, edges):
    """Smallest cell of each cell's component, for every subset of ``edges``.

    Returns (2 ** len(edges), n_cells) int8; row ``code`` uses the edges whose bit is set.
    Min-label propagation: each pass over the edges moves labels one hop at least, and a
    component of ``n_cells`` cells has diameter below ``n_cells``.
    """
    codes = np.arange(1 << len(edges))
    roots = np.tile(np.arange(n_cells), (codes.size, 1))
    for _ in range(n_cells):
        for e, (u, v) in enumerate(edges):
            on = ((codes >> e) & 1) == 1
            low = np.minimum(roots[on, u], roots[on, v])
            roots[on, u] = low
            roots[on, v] = low
    return roots.astype(np.int8)


@cache
def _tables2():
    """(labels (256, 4) int64, counts (256,) int64) for index ``active | edges << 4``.

    A cell's label is the rank of its piece among the block's pieces ordered by their first
    active cell (``_INACTIVE`` for an inactive cell); ``counts`` the number of pieces.
    """
    roots = _component_roots(4, _EDGES2)
    labels = np.full((256, 4), _INACTIVE, dtype=np.int64)
    counts = np.zeros(256, dtype=np.int64)
    for code in range(256):
        active, r = code & 15, roots[code >> 4]
        seen = {}
        for u in range(4):
            if (active >> u) & 1:
                labels[code, u] = seen.setdefault(r[u], len(seen))
        counts[code] = len(seen)
    return labels, counts


@cache
def _tables3():
    """Tables of the 2 x 2 x 2 block for each set of 12 edge bits: component roots
    (4096, 8) int8, the cells that are roots (4096,) uint8 bits, and popcount (256,)."""
    roots = _component_roots(8, _EDGES3)
    root_bits = ((roots == np.arange(8)) << np.arange(8)).sum(axis=1).astype(np.uint8)
    popcount = np.array([bin(x).count("1") for x in range(256)], dtype=np.int64)
    return roots, root_bits, popcount


# ---------------------------------------------------------------------------------------
# aggregation
# ---------------------------------------------------------------------------------------
@njit(inline="always")
def _bit(x):
    return 1 if x != 0 else 0


@njit
def _codes2(n1, n2, active, c1, c2, counts, code):
    """Pass 1 of the 2-D aggregation: the table index of each block (``code``, (b1 * b2,)
    uint8: 4 active bits, 4 edge bits); returns the number of pieces."""
    b1, b2 = (n1 + 1) // 2, (n2 + 1) // 2
    nf = n2 // 2  # full blocks along a block row
    for bj in range(b1):
        r0 = 2 * bj * n2
        row = code[bj * b2 : (bj + 1) * b2]
        a0, v0, h0 = active[r0:], c1[r0:], c2[r0:]  # views: contiguous loops over k
        if 2 * bj + 1 < n1:
            a1, h1 = active[r0 + n2 :], c2[r0 + n2 :]
            for bk in range(nf):
                k = 2 * bk
                x00, x01, x10, x11 = _bit(a0[k]), _bit(a0[k + 1]), _bit(a1[k]), _bit(a1[k + 1])
                row[bk] = (
                    x00
                    | (x01 << 1)
                    | (x10 << 2)
                    | (x11 << 3)
                    | ((x00 & _bit(h0[k])) << 4)
                    | ((x10 & _bit(h1[k])) << 5)
                    | ((x00 & _bit(v0[k])) << 6)
                    | ((x01 & _bit(v0[k + 1])) << 7)
                )
            if nf < b2:
                k = n2 - 1
                x00 = _bit(a0[k])
                row[nf] = x00 | (_bit(a1[k]) << 2) | ((x00 & _bit(v0[k])) << 6)
        else:
            for bk in range(nf):
                k = 2 * bk
                x00 = _bit(a0[k])
                row[bk] = x00 | (_bit(a0[k + 1]) << 1) | ((x00 & _bit(h0[k])) << 4)
            if nf < b2:
                row[nf] = _bit(a0[n2 - 1])
    total = 0
    for b in range(b1 * b2):
        total += counts[code[b]]
    return total


@njit
def _number2(n1, n2, code, labels, counts, agg, coords):
    """Pass 2 of the 2-D aggregation: ``agg`` (n1 * n2,) and ``coords`` (n_aggregates, 3),
    the latter zero on entry. An inactive cell's label makes count + label negative."""
    b1, b2 = (n1 + 1) // 2, (n2 + 1) // 2
    nf = n2 // 2
    count = 0
    for bj in range(b1):
        r0 = 2 * bj * n2
        row = code[bj * b2 : (bj + 1) * b2]
        g0 = agg[r0:]
        if 2 * bj + 1 < n1:
            g1 = agg[r0 + n2 :]
            for bk in range(nf):
                c = row[bk]
                k = 2 * bk
                g0[k] = max(-1, count + labels[c, 0])
                g0[k + 1] = max(-1, count + labels[c, 1])
                g1[k] = max(-1, count + labels[c, 2])
                g1[k + 1] = max(-1, count + labels[c, 3])
                count = _block_coords(coords, count, counts[c], 0, bj, bk)
            if nf < b2:
                c = row[nf]
                g0[n2 - 1] = max(-1, count + labels[c, 0])
                g1[n2 - 1] = max(-1, count + labels[c, 2])
        else:
            for bk in range(nf):
                c = row[bk]
                k = 2 * bk
                g0[k] = max(-1, count + labels[c, 0])
                g0[k + 1] = max(-1, count + labels[c, 1])
                count = _block_coords(coords, count, counts[c], 0, bj, bk)
            if nf < b2:
                c = row[nf]
                g0[n2 - 1] = max(-1, count + labels[c, 0])
        if nf < b2:
            count = _block_coords(coords, count, counts[row[nf]], 0, bj, nf)


@njit
def _codes3(n0, n1, n2, active, c0, c1, c2, root_bits, popcount, acode, ecode):
    """Pass 1 of the 3-D aggregation: active bits (``acode``, (blocks,) uint8, bit
    u = 4 di + 2 dj + dk) and edge bits (``ecode``, uint16, ``_EDGES3``) of every block;
    cells that a partial block lacks count as inactive and edgeless. Returns the number of
    pieces (a piece per active cell that is the smallest of its component)."""
    s0, s1 = n1 * n2, n2
    s01 = s0 + s1
    b0, b1, b2 = (n0 + 1) // 2, (n1 + 1) // 2, (n2 + 1) // 2
    nf = n2 // 2
    for bi in range(b0):
        for bj in range(b1):
            p0 = 2 * bi * s0 + 2 * bj * s1
            row = (bi * b1 + bj) * b2
            ar = acode[row : row + b2]
            er = ecode[row : row + b2]
            first = 0
            if 2 * bi + 1 < n0 and 2 * bj + 1 < n1:
                first = nf
                a00, a01, a10, a11 = (
                    active[p0:],
                    active[p0 + s1 :],
                    active[p0 + s0 :],
                    active[p0 + s01 :],
                )
                for bk in range(nf):  # contiguous loops over k
                    k = 2 * bk
                    ar[bk] = (
                        _bit(a00[k])
                        | (_bit(a00[k + 1]) << 1)
                        | (_bit(a01[k]) << 2)
                        | (_bit(a01[k + 1]) << 3)
                        | (_bit(a10[k]) << 4)
                        | (_bit(a10[k + 1]) << 5)
                        | (_bit(a11[k]) << 6)
                        | (_bit(a11[k + 1]) << 7)
                    )
                x00, x01 = c0[p0:], c0[p0 + s1 :]  # axis-0 edges from cells 0 1 2 3
                y00, y10 = c1[p0:], c1[p0 + s0 :]  # axis-1 edges from cells 0 1 4 5
                for bk in range(nf):
                    k = 2 * bk
                    a = ar[bk]
                    er[bk] = (
                        (a & _bit(x00[k]))
                        | (a & (_bit(x00[k + 1]) << 1))
                        | (a & (_bit(x01[k]) << 2))
                        | (a & (_bit(x01[k + 1]) << 3))
                        | ((a & _bit(y00[k])) << 4)
                        | ((a & (_bit(y00[k + 1]) << 1)) << 4)
                        | ((a & (_bit(y10[k]) << 4)) << 2)
                        | ((a & (_bit(y10[k + 1]) << 5)) << 2)
                    )
                z00, z01 = c2[p0:], c2[p0 + s1 :]  # axis-2 edges from cells 0 2 4 6
                z10, z11 = c2[p0 + s0 :], c2[p0 + s01 :]
                for bk in range(nf):
                    k = 2 * bk
                    a = ar[bk]
                    er[bk] |= (
                        ((a & _bit(z00[k])) << 8)
                        | ((a & (_bit(z01[k]) << 2)) << 7)
                        | ((a & (_bit(z10[k]) << 4)) << 6)
                        | ((a & (_bit(z11[k]) << 6)) << 5)
                    )
            for bk in range(first, b2):  # blocks missing a layer
                a, e = _partial_codes(n0, n1, n2, active, c0, c1, c2, bi, bj, bk)
                ar[bk] = a
                er[bk] = e
    total = 0
    for b in range(b0 * b1 * b2):
        total += popcount[acode[b] & root_bits[ecode[b]]]
    return total


@njit
def _partial_codes(n0, n1, n2, active, c0, c1, c2, bi, bj, bk):
    """(active bits, edge bits) of a block that lacks the second layer along an axis."""
    s0, s1 = n1 * n2, n2
    hi, hj, hk = 2 * bi + 1 < n0, 2 * bj + 1 < n1, 2 * bk + 1 < n2
    p = 2 * bi * s0 + 2 * bj * s1 + 2 * bk
    a = 0
    for u in range(8):
        di, dj, dk = u >> 2, (u >> 1) & 1, u & 1
        if (hi or di == 0) and (hj or dj == 0) and (hk or dk == 0):
            a |= _bit(active[p + di * s0 + dj * s1 + dk]) << u
    e = 0
    for t in range(4):
        # an edge needs both cells; load only where the lower cell exists
        if hi and (hj or t < 2) and (hk or t % 2 == 0):
            e |= ((a >> t) & 1) * _bit(c0[p + (t >> 1) * s1 + (t & 1)]) << t
        if hj and (hi or t < 2) and (hk or t % 2 == 0):
            lower = (t >> 1) * 4 + (t & 1)
            e |= ((a >> lower) & 1) * _bit(c1[p + (t >> 1) * s0 + (t & 1)]) << (4 + t)
        if hk and (hi or t < 2) and (hj or t % 2 == 0):
            e |= ((a >> (2 * t)) & 1) * _bit(c2[p + (t >> 1) * s0 + (t & 1) * s1]) << (8 + t)
    return a, e


@njit(inline="always")
def _label_cell(a, root, u, q, label, agg, seen, n, count):
    """Number cell ``u`` (flat index ``q``) of a block of several pieces: its piece (the
    component ``root``), new pieces numbered from ``count`` in the order of their first
    active cell; inactive cells get -1. Returns the updated (seen roots, pieces)."""
    if (a >> u) & 1:
        if not (seen >> root) & 1:
            seen |= 1 << root
            label[root] = count + n
            n += 1
        agg[q] = label[root]
    else:
        agg[q] = -1
    return seen, n


@njit(inline="always")
def _block_coords(coords, count, n, bi, bj, bk):
    """The block coordinates of its ``n`` pieces from ``count`` on; returns the next count."""
    for t in range(n):
        coords[count + t, 0] = bi
        coords[count + t, 1] = bj
        coords[count + t, 2] = bk
    return count + n


@njit
def _number3(n0, n1, n2, acode, ecode, roots, root_bits, popcount, agg, coords):
    """Pass 2 of the 3-D aggregation: ``agg`` (cells,) and ``coords`` (n_aggregates, 3).
    A block with one piece (or none) needs no table of roots: the piece is its active
    cells."""
    s0, s1 = n1 * n2, n2
    s01 = s0 + s1
    b0, b1, b2 = (n0 + 1) // 2, (n1 + 1) // 2, (n2 + 1) // 2
    nf = n2 // 2
    label = np.empty(8, dtype=np.int64)
    count = 0
    for bi in range(b0):
        for bj in range(b1):
            p0 = 2 * bi * s0 + 2 * bj * s1
            row = (bi * b1 + bj) * b2
            first = 0
            if 2 * bi + 1 < n0 and 2 * bj + 1 < n1:
                first = nf
                g00, g01, g10, g11 = agg[p0:], agg[p0 + s1 :], agg[p0 + s0 :], agg[p0 + s01 :]
                for bk in range(nf):
                    a = acode[row + bk]
                    e = ecode[row + bk]
                    k = 2 * bk
                    n = popcount[a & root_bits[e]]
                    if n <= 1:  # at most one piece: its active cells (most blocks of a map)
                        g00[k] = count if a & 1 else -1
                        g00[k + 1] = count if a & 2 else -1
                        g01[k] = count if a & 4 else -1
                        g01[k + 1] = count if a & 8 else -1
                        g10[k] = count if a & 16 else -1
                        g10[k + 1] = count if a & 32 else -1
                        g11[k] = count if a & 64 else -1
                        g11[k + 1] = count if a & 128 else -1
                    else:
                        seen = 0
                        n = 0
                        for u in range(8):
                            q = p0 + (u >> 2) * s0 + ((u >> 1) & 1) * s1 + k + (u & 1)
                            seen, n = _label_cell(a, roots[e, u], u, q, label, agg, seen, n,
                                                  count)
                    count = _block_coords(coords, count, n, bi, bj, bk)
            for bk in range(first, b2):  # blocks missing a layer: only their own cells
                a = acode[row + bk]
                e = ecode[row + bk]
                seen = 0
                n = 0
                for u in range(8):
                    di, dj, dk = u >> 2, (u >> 1) & 1, u & 1
                    if 2 * bi + di >= n0 or 2 * bj + dj >= n1 or 2 * bk + dk >= n2:
                        continue
                    q = p0 + di * s0 + dj * s1 + 2 * bk + dk
                    seen, n = _label_cell(a, roots[e, u], u, q, label, agg, seen, n, count)
                count = _block_coords(coords, count, n, bi, bj, bk)


@njit
def _aggregate_generic(n0, n1, n2, active, c0, c1, c2):
    """The reference algorithm: union-find over each block's cells (an internal edge found by
    the difference of flat indices, which aliases on thin axes: see
    :mod:`planners._block_galerkin`)."""
    f = (c0, c1, c2)
    stride = (n1 * n2, n2, 1)
    aggregate = np.full(n0 * n1 * n2, -1, dtype=np.int64)
    b0, b1, b2 = (n0 + 1) // 2, (n1 + 1) // 2, (n2 + 1) // 2
    coords = np.empty((b0 * b1 * b2 * 8, 3), dtype=np.int64)
    cells = np.empty(8, dtype=np.int64)
    parent = np.empty(8, dtype=np.int64)
    label = np.empty(8, dtype=np.int64)
    count = 0
    for bi in range(b0):
        for bj in range(b1):
            for bk in range(b2):
                m = block_cells(n0, n1, n2, bi, bj, bk, cells)
                for u in range(m):
                    parent[u] = u
                for u in range(m):
                    cu = cells[u]
                    if active[cu] == 0:
                        continue
                    for v in range(u + 1, m):
                        d = cells[v] - cu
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
                    if active[cu] == 0:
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
def block_cells(n0, n1, n2, bi, bj, bk, cells):
    """Flat indices of the cells of block (bi, bj, bk) in block order; returns their number."""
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
                    m += 1
    return m


def flat_contiguous(a):
    """``a`` as a contiguous 1-D array (a view where it already is contiguous)."""
    return np.ascontiguousarray(a).reshape(-1)


@lru_cache(maxsize=4)
def _zero_conductance(shape3):
    return np.zeros(shape3)


def missing_axes(shape):
    """The conductances of the axes a grid of ``shape`` lacks to be 3-D: a tuple of
    ``3 - len(shape)`` zero arrays of the 3-D shape ``(1, ..., *shape)``, one array per shape
    shared by every call (each set-up and rebuild of a 2-D grid asked for 4-5 fresh 8 MiB
    zero arrays at 1024^2, ~1 ms each to clear). Conductances are only ever read, never
    written (a read-only flag would not do: numba cannot index a tuple that mixes read-only
    and writable arrays); a test checks that it stays zero."""
    shape3 = (1,) * (3 - len(shape)) + tuple(int(s) for s in shape)
    return (_zero_conductance(shape3),) * (3 - len(shape))


def block_aggregate(active, c0, c1, c2):
    """Connected pieces of the active cells of each 2 x 2 x 2 block (2-D as (1, n0, n1)).

    Same result as the generic kernel (``_aggregate(..., generic=True)``): aggregates
    numbered block by block in C order of the blocks, the pieces of a block in the order of
    their first active cell.

    Parameters
    ----------
    active : ndarray of bool, shape (n0, n1, n2)
    c0, c1, c2 : ndarray of float, shape (n0, n1, n2)
        Conductance to the +1 neighbour along each axis (the last index holds the wrap).

    Returns
    -------
    aggregate : ndarray of int64, shape (n0 * n1 * n2,)
        Aggregate of each cell, -1 for inactive cells.
    n_aggregates : int
    coords : ndarray of int64, shape (n_aggregates, 3)
        Block coordinates of each aggregate.
    """
    return _aggregate(active, c0, c1, c2, False)


def _aggregate(active, c0, c1, c2, generic):
    """:func:`block_aggregate`; with ``generic`` always on the reference's path."""
    n0, n1, n2 = active.shape
    a, f0, f1, f2 = (flat_contiguous(x) for x in (active, c0, c1, c2))
    n_blocks = ((n0 + 1) // 2) * ((n1 + 1) // 2) * ((n2 + 1) // 2)
    # outputs and scratch from NumPy, whose large arrays get huge pages: first-touch page
    # faults of numba-allocated arrays cost more than the kernels on this machine
    if not generic and n0 == 1 and n2 >= 3:
        labels, counts = _tables2()
        code = np.empty(n_blocks, dtype=np.uint8)
        n_agg = _codes2(n1, n2, a, f1, f2, counts, code)
        agg = POOL.empty(a.size, dtype=np.int64)
        coords = np.zeros((n_agg, 3), dtype=np.int64)
        _number2(n1, n2, code, labels, counts, agg, coords)
        return agg, n_agg, coords
    if not generic and n0 > 1 and n1 >= 3 and n2 >= 3:
        roots, root_bits, popcount = _tables3()
        acode = np.empty(n_blocks, dtype=np.uint8)
        ecode = np.empty(n_blocks, dtype=np.uint16)
        n_agg = _codes3(n0, n1, n2, a, f0, f1, f2, root_bits, popcount, acode, ecode)
        agg = POOL.empty(a.size, dtype=np.int64)
        coords = np.empty((n_agg, 3), dtype=np.int64)
        _number3(n0, n1, n2, acode, ecode, roots, root_bits, popcount, agg, coords)
        return agg, n_agg, coords
    return _aggregate_generic(n0, n1, n2, a, f0, f1, f2)
