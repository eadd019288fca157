"""Multigrid on regular grids: a structured finest level under an aggregation hierarchy.

The finest level, which costs most, is the grid itself: a (2d+1)-point stencil with one
conductance array per axis (zero where an edge is cut by an obstacle, at a non-periodic border,
or leads out of the solved region) and red-black Gauss-Seidel smoothing, with no index arrays
to load. 1-D and 2-D grids run as 3-D ones with leading axes of length 1. The first coarse level
aggregates the connected pieces of each 2 x 2 x 2 block of cells; from there the coarse levels
are CSR matrices aggregated the same way on the halved block coordinates (see
:mod:`planners._graph_solver` for the design and why aggregates must be connected). Grids with
more than three axes start from the CSR level directly.
"""

import time

import numpy as np

from ._graph_solver import AggregationHierarchy, CSRLevel, members_of, pcg
from ._grid import GridGraph
from ._jit import njit
from ._solver_base import ActivitySolver

__all__ = ["GridMultigridSolver", "grid_conductances"]


# ---------------------------------------------------------------------------------------
# structured kernels (shape (n0, n1, n2); per-axis conductance c_a[i] couples cell i with
# its +1 neighbour along axis a, wrapped at the end; zero where there is no such edge)
# ---------------------------------------------------------------------------------------
@njit
def grid_matvec(x, diag, c0, c1, c2, out):
    """out = A x with A = D - W."""
    n0, n1, n2 = x.shape
    for i in range(n0):
        im = i - 1 if i > 0 else n0 - 1
        ip = i + 1 if i < n0 - 1 else 0
        for j in range(n1):
            jm = j - 1 if j > 0 else n1 - 1
            jp = j + 1 if j < n1 - 1 else 0
            for k in range(n2):
                km = k - 1 if k > 0 else n2 - 1
                kp = k + 1 if k < n2 - 1 else 0
                s = (
                    c0[i, j, k] * x[ip, j, k]
                    + c0[im, j, k] * x[im, j, k]
                    + c1[i, j, k] * x[i, jp, k]
                    + c1[i, jm, k] * x[i, jm, k]
                    + c2[i, j, k] * x[i, j, kp]
                    + c2[i, j, km] * x[i, j, km]
                )
                out[i, j, k] = diag[i, j, k] * x[i, j, k] - s


@njit
def grid_residual(x, b, diag, c0, c1, c2, out):
    """out = b - A x."""
    n0, n1, n2 = x.shape
    for i in range(n0):
        im = i - 1 if i > 0 else n0 - 1
        ip = i + 1 if i < n0 - 1 else 0
        for j in range(n1):
            jm = j - 1 if j > 0 else n1 - 1
            jp = j + 1 if j < n1 - 1 else 0
            for k in range(n2):
                km = k - 1 if k > 0 else n2 - 1
                kp = k + 1 if k < n2 - 1 else 0
                s = (
                    c0[i, j, k] * x[ip, j, k]
                    + c0[im, j, k] * x[im, j, k]
                    + c1[i, j, k] * x[i, jp, k]
                    + c1[i, jm, k] * x[i, jm, k]
                    + c2[i, j, k] * x[i, j, kp]
                    + c2[i, j, km] * x[i, j, km]
                )
                out[i, j, k] = b[i, j, k] - diag[i, j, k] * x[i, j, k] + s


@njit
def grid_red_black(x, b, inv_diag, c0, c1, c2, reverse):
    """Red-black Gauss-Seidel in place: red then black, or (reverse) its exact adjoint.

    On an odd periodic axis two neighbours share a colour; the reverse sweep also reverses the
    order inside each colour, so the pair of sweeps stays symmetric.
    """
    n0, n1, n2 = x.shape
    for half in range(2):
        colour = 1 - half if reverse else half
        for ii in range(n0):
            i = n0 - 1 - ii if reverse else ii
            im = i - 1 if i > 0 else n0 - 1
            ip = i + 1 if i < n0 - 1 else 0
            for jj in range(n1):
                j = n1 - 1 - jj if reverse else jj
                jm = j - 1 if j > 0 else n1 - 1
                jp = j + 1 if j < n1 - 1 else 0
                first = (colour + i + j) % 2
                count = (n2 - first + 1) // 2
                for kk in range(count):
                    k = first + 2 * (count - 1 - kk) if reverse else first + 2 * kk
                    km = k - 1 if k > 0 else n2 - 1
                    kp = k + 1 if k < n2 - 1 else 0
                    s = (
                        b[i, j, k]
                        + c0[i, j, k] * x[ip, j, k]
                        + c0[im, j, k] * x[im, j, k]
                        + c1[i, j, k] * x[i, jp, k]
                        + c1[i, jm, k] * x[i, jm, k]
                        + c2[i, j, k] * x[i, j, kp]
                        + c2[i, j, km] * x[i, j, km]
                    )
                    x[i, j, k] = s * inv_diag[i, j, k]


@njit
def _root(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit
def grid_block_aggregate(active, c0, c1, c2):
    """Connected pieces of the active cells of each 2x2x2 block (numbered in block C order).

    Returns (aggregate (n,) int64 with -1 for inactive cells, n_aggregates, block coordinates
    (n_aggregates, 3)).
    """
    n0, n1, n2 = active.shape
    n = n0 * n1 * n2
    parent = np.arange(n)
    for i in range(n0):
        for j in range(n1):
            for k in range(n2):
                if not active[i, j, k]:
                    continue
                here = (i * n1 + j) * n2 + k
                # +1 neighbours inside the same block (never across a wrap)
                if i % 2 == 0 and i + 1 < n0 and c0[i, j, k] != 0.0:
                    a = _root(parent, here)
                    bb = _root(parent, here + n1 * n2)
                    parent[max(a, bb)] = min(a, bb)
                if j % 2 == 0 and j + 1 < n1 and c1[i, j, k] != 0.0:
                    a = _root(parent, here)
                    bb = _root(parent, here + n2)
                    parent[max(a, bb)] = min(a, bb)
                if k % 2 == 0 and k + 1 < n2 and c2[i, j, k] != 0.0:
                    a = _root(parent, here)
                    bb = _root(parent, here + 1)
                    parent[max(a, bb)] = min(a, bb)
    aggregate = np.full(n, -1, dtype=np.int64)
    coords = np.empty((n, 3), dtype=np.int64)
    count = 0
    b0, b1, b2 = (n0 + 1) // 2, (n1 + 1) // 2, (n2 + 1) // 2
    # visit blocks in C order so that aggregates are numbered block by block
    for bi in range(b0):
        for bj in range(b1):
            for bk in range(b2):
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
                            if k >= n2 or not active[i, j, k]:
                                continue
                            here = (i * n1 + j) * n2 + k
                            r = _root(parent, here)
                            if aggregate[r] < 0:
                                aggregate[r] = count
                                coords[count, 0] = bi
                                coords[count, 1] = bj
                                coords[count, 2] = bk
                                count += 1
                            aggregate[here] = aggregate[r]
    return aggregate, count, coords[:count].copy()


@njit
def grid_galerkin(shape, diag, c0, c1, c2, aggregate, n_aggregates):
    """P^T A P of the stencil operator for piecewise-constant P, as CSR (sorted columns)."""
    n0, n1, n2 = shape[0], shape[1], shape[2]
    d = diag.ravel()
    f0 = c0.ravel()
    f1 = c1.ravel()
    f2 = c2.ravel()
    ptr, members = members_of(aggregate, n_aggregates)
    marker = np.full(n_aggregates, -1, dtype=np.int64)
    position = np.zeros(n_aggregates, dtype=np.int64)
    nbr = np.empty(6, dtype=np.int64)
    cond = np.empty(6)
    # upper bound: each member contributes at most 7 distinct coarse columns
    cap = 7 * members.size + n_aggregates
    indices = np.empty(cap, dtype=np.int64)
    data = np.zeros(cap)
    indptr = np.zeros(n_aggregates + 1, dtype=np.int64)
    nxt = 0
    for big in range(n_aggregates):
        lo = nxt
        for m in range(ptr[big], ptr[big + 1]):
            here = members[m]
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
            if marker[big] != big:
                marker[big] = big
                position[big] = nxt
                indices[nxt] = big
                nxt += 1
            data[position[big]] += d[here]
            for t in range(6):
                if cond[t] == 0.0:
                    continue
                other = aggregate[nbr[t]]
                if marker[other] != big:
                    marker[other] = big
                    position[other] = nxt
                    indices[nxt] = other
                    nxt += 1
                data[position[other]] -= cond[t]
        for a in range(lo + 1, nxt):  # insertion sort of the row
            col = indices[a]
            val = data[a]
            b = a - 1
            while b >= lo and indices[b] > col:
                indices[b + 1] = indices[b]
                data[b + 1] = data[b]
                b -= 1
            indices[b + 1] = col
            data[b + 1] = val
        indptr[big + 1] = nxt
    return indptr, indices[:nxt].copy(), data[:nxt].copy()


def grid_conductances(graph, unknown):
    """Per-axis conductance arrays of the operator over ``unknown`` (list of ``graph.shape``
    arrays): ``c[a][cell]`` couples ``cell`` with its +1 neighbour along axis ``a``."""
    shape = graph.shape
    u = unknown.reshape(shape)
    out = []
    for a in range(graph.dim):
        both = u & np.roll(u, -1, axis=a)
        c = np.where(both, graph.axis_conductance[a], 0.0)
        if not graph.periodic[a]:
            idx = [slice(None)] * graph.dim
            idx[a] = -1
            c[tuple(idx)] = 0.0
        out.append(c)
    return out


class GridLevel:
    """The structured finest level: diagonal and three conductance arrays of shape (n0, n1, n2)."""

    def __init__(self, shape3, diag, conductances):
        self.shape = shape3
        self.n = int(np.prod(shape3))
        self.diag = np.ascontiguousarray(diag.reshape(shape3))
        self.inv_diag = np.where(self.diag > 0, 1.0 / np.where(self.diag > 0, self.diag, 1.0), 0.0)
        self.c = [np.ascontiguousarray(c.reshape(shape3)) for c in conductances]

    def matvec(self, x, out):
        s = self.shape
        grid_matvec(x.reshape(s), self.diag, *self.c, out.reshape(s))

    def residual(self, x, b, out):
        s = self.shape
        grid_residual(x.reshape(s), b.reshape(s), self.diag, *self.c, out.reshape(s))

    def smooth(self, x, b, reverse):
        s = self.shape
        grid_red_black(x.reshape(s), b.reshape(s), self.inv_diag, *self.c, reverse)

    def galerkin(self, aggregate, n_aggregates):
        indptr, indices, data = grid_galerkin(
            np.array(self.shape, dtype=np.int64), self.diag, *self.c, aggregate, n_aggregates
        )
        return CSRLevel(indptr, indices, data)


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

    @classmethod
    def supports(cls, graph):
        return isinstance(graph, GridGraph)

    def _setup_impl(self):
        op = self.operator
        graph = op.graph
        self.structured = graph.dim <= 3
        opts = {"cycle": self.cycle, "pre_smooth": self.pre_smooth, "post_smooth": self.post_smooth}
        if self.structured:
            shape3 = (1,) * (3 - graph.dim) + tuple(graph.shape)
            cond = grid_conductances(graph, op.unknown)
            zeros = [np.zeros(shape3)] * (3 - graph.dim)
            cond3 = zeros + [c.reshape(shape3) for c in cond]
            self._finest = GridLevel(shape3, op.diagonal, cond3)
            active = op.unknown.reshape(shape3)
            aggregate, n_agg, coords = grid_block_aggregate(active, *self._finest.c)
            self.hierarchy = AggregationHierarchy(
                self._finest,
                first_aggregate=(aggregate, n_agg),
                keys=coords,
                rule="blocks",
                **opts,
            )
            self._nodes = None
        else:
            nodes = op.nodes
            self._nodes = nodes
            self._finest = CSRLevel.from_scipy(op.csr())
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
