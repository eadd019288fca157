"""Aggregation multigrid as a preconditioner for conjugate gradients, on any graph.

Design (why this method)
------------------------
The operator is a weighted graph Laplacian (an M-matrix) restricted to the free nodes, often of
mazes: long corridors, thin walls. Naive geometric multigrid couples cells across walls and
stalls there. *Aggregation* multigrid builds each coarse level from groups of connected fine
nodes ("aggregates") with piecewise-constant interpolation ``P``; the coarse operator is the
Galerkin product ``P^T A P``, which for a Laplacian is again a Laplacian whose conductances are
the sums of the fine conductances between aggregates. Because an aggregate is always
*connected* (it never straddles a wall), the coarse levels see the maze's topology exactly,
and the coarse operators cost one pass over the fine edges to build (no sparse products).

Unsmoothed aggregation under-corrects smooth errors; two remedies are implemented: a fixed
over-correction of every coarse correction inside a W-cycle (grids: factor 1.9, 25 -> 13 CG
iterations at 1024^2 with random blocks, 165 -> 17 on a serpentine maze) and the K-cycle of
Notay & Vassilevski (two flexible-CG steps per coarse level; used for general graphs, where it
measured 16 iterations against 20 for the W-cycle on a 50k-node Delaunay graph). The W-cycle
is symmetric (forward Gauss-Seidel before, backward after, exact coarsest solve), so it
preconditions plain CG; the K-cycle is nonlinear and runs under flexible CG. The coarse part
of a V/W-cycle runs as one compiled recursive call over the packed CSR levels.

How aggregates are formed, and a repair of the first rule:

* ``"blocks"`` (grids, and graphs whose positions give cells): the nodes of one
  ``2 x 2 (x 2)`` block of cells, split into their connected pieces; the block coordinate is
  halved at every level. Graph nodes are renumbered cell by cell for memory locality.
* ``"greedy"`` (general graphs, dim > 3): the standard greedy scheme -- a node whose
  neighbours are all free becomes a seed and takes them all; leftovers join the neighbouring
  aggregate they are most strongly connected to. Aggregates are connected by construction.
  On a graph with fewer edges than nodes (a tree, a forest, a chain) Notay's double pairwise
  aggregation instead (``"pairwise"``; see ``AMGSolver.rule`` for the measurements).
* Positions need not follow the edges of a general graph (a chain whose nodes are placed at
  random): cells the size of the median edge then hold thousands of nodes, and one connected
  piece of a block can be the whole graph -- a coarse space of the constants alone, which
  left CG at a relative residual of 0.89 after 1000 iterations on a 25 000-node chain. So
  for graphs (``AMGSolver``, not the grid solver) an aggregate of more than
  ``AMGSolver.max_nodes_per_cell`` nodes per cell of its block is aggregated again by its
  own edges, with Notay's double pairwise aggregation
  (:func:`~planners._aggregation.split_oversized`): pieces of
  about four nodes, connected, formed leaves first, which a chain and a tree need (the
  greedy scheme there: 50 iterations on an 8000-node random tree against 14). Faithful
  positions put at most 4 nodes in a cell (measured: Delaunay and 3-D neighbour graphs),
  so they keep their block aggregates (but for the coarse levels a cell has merged whole),
  and any limit from 2 to 64 per cell gave them the same iterations.

Accuracy: products are evaluated in difference form (see :mod:`planners._csr_kernels`), and
CG restarts from the true residual when its recurrence drifts, so the reported residual is the
true one.
The pure-Neumann operator is singular (constants per component); the right-hand side is
consistent, CG never sees the null space in the residual, and the coarsest level is solved
exactly with one node per singular component grounded (equal to the pseudo-inverse up to a
constant per component). Where the cost model of :mod:`planners._coarse_direct` says it
pays (quasi-one-dimensional levels: mazes), a sparse envelope factorisation of a higher CSR
level replaces the W-cycle below it (``AggregationHierarchy.direct_coarse``).

Why not a sparse factorisation on graphs: SuperLU ("direct") is the better choice up to ~20k
nodes and is what ``"auto"`` picks there (factor once, re-solve in milliseconds when only
plant and goal move); on a 200k-node Delaunay graph it took 2.3-3.8 s against 1.3-1.8 s for
this solver (shared 2-core machine), and fill-in grows faster than the graph.

The pieces: the CSR kernels in :mod:`planners._csr_kernels`, the aggregation rules in
:mod:`planners._aggregation`, conjugate gradients in :mod:`planners._pcg`; this module holds
the levels, the hierarchy and its cycles, and :class:`AMGSolver`. Every kernel has a slow
NumPy/scipy twin in :mod:`planners._solver_reference`.
"""

import time

import numpy as np

from ._aggregation import (
    csr_block_aggregate,
    csr_greedy_aggregate,
    double_pairwise_aggregate,
    split_oversized,
)
from ._buffers import POOL
from ._cg_vectors import dot
from ._coarse_direct import (
    DirectLevelModel,
    KeptChoice,
    choose_direct_level,
    coarsest_solve,
    ground_nodes,
)
from ._csr_kernels import (
    csr_galerkin,
    csr_gauss_seidel,
    csr_matvec,
    csr_residual,
    csr_residual_restrict,
    prolong_add,
)
from ._jit import njit
from ._pcg import pcg
from ._solver_base import ActivitySolver

__all__ = ["AggregationHierarchy", "AMGSolver", "CSRLevel"]

# ---------------------------------------------------------------------------------------
# levels
# ---------------------------------------------------------------------------------------
class CSRLevel:
    """A level whose operator is ``diag(diagonal) + offdiag`` (see :mod:`planners._csr_kernels`)."""

    def __init__(self, indptr, indices, data, diagonal, excess):
        self.indptr = np.ascontiguousarray(indptr, dtype=np.int64)
        self.indices = np.ascontiguousarray(indices, dtype=np.int32)
        self.data = np.ascontiguousarray(data, dtype=np.float64)
        self.diagonal = np.ascontiguousarray(diagonal, dtype=np.float64)
        self.excess = np.ascontiguousarray(excess, dtype=np.float64)
        self.n = self.indptr.size - 1
        pos = self.diagonal > 0
        self.inv_diag = np.where(pos, 1.0 / np.where(pos, self.diagonal, 1.0), 0.0)

    @classmethod
    def from_scipy(cls, matrix, excess=None):
        """From a symmetric CSR matrix; ``excess`` (row sums) is computed if not given."""
        m = matrix.tocsr().copy()
        m.sort_indices()
        diagonal = m.diagonal()
        if excess is None:
            excess = np.asarray(m.sum(axis=1)).ravel()
        m.setdiag(0.0)
        m.eliminate_zeros()
        return cls(m.indptr, m.indices, m.data, diagonal, excess)

    def to_scipy(self):
        import scipy.sparse as sp

        off = sp.csr_matrix((self.data, self.indices, self.indptr), shape=(self.n, self.n))
        return (off + sp.diags(self.diagonal)).tocsr()

    def matvec(self, x, out):
        """out = A x; returns x . A x."""
        return csr_matvec(self.indptr, self.indices, self.data, self.excess, x, out)

    def residual(self, x, b, out):
        csr_residual(self.indptr, self.indices, self.data, self.excess, x, b, out)

    def residual_norms(self, x, b, out):
        """out = b - A x; returns (out . out, b . b)."""
        self.residual(x, b, out)
        return dot(out, out), dot(b, b)

    def residual_restrict(self, x, b, aggregate, coarse):
        csr_residual_restrict(
            self.indptr, self.indices, self.data, self.excess, x, b, aggregate, coarse
        )

    def smooth(self, x, b, reverse, sweeps=1):
        for _ in range(sweeps):
            csr_gauss_seidel(self.indptr, self.indices, self.data, self.inv_diag, x, b, reverse)

    def smooth_restrict(self, x, b, sweeps, aggregate, coarse, zero_start=False):
        """``sweeps`` forward sweeps (from zero with ``zero_start``), then
        coarse = P^T (b - A x)."""
        if zero_start:
            x[:] = 0.0
        self.smooth(x, b, False, sweeps)
        self.residual_restrict(x, b, aggregate, coarse)

    def prolong_smooth(self, x, b, sweeps, aggregate, coarse, scale):
        """x += scale P coarse, then ``sweeps`` backward sweeps."""
        prolong_add(aggregate, coarse, x, scale)
        self.smooth(x, b, True, sweeps)

    def astype(self, dtype):
        """A copy whose values are stored in ``dtype`` (for the mixed-precision cycle)."""
        out = object.__new__(CSRLevel)
        out.indptr, out.indices, out.n = self.indptr, self.indices, self.n
        for name in ("data", "diagonal", "excess", "inv_diag"):
            setattr(out, name, getattr(self, name).astype(dtype))
        return out

    def galerkin(self, aggregate, n_aggregates):
        return CSRLevel(
            *csr_galerkin(
                self.indptr,
                self.indices,
                self.data,
                self.diagonal,
                self.excess,
                aggregate,
                n_aggregates,
            )
        )


@njit
def grounded_inverse(a, ground):
    """Symmetric inverse of ``a`` with the ``ground`` rows/columns removed (zero there).

    Dense Cholesky in plain loops: the coarsest level has at most a few hundred nodes, and
    LAPACK through a multi-threaded BLAS costs tens of milliseconds per call for such sizes
    on a busy machine (measured: 44 ms for a 64 x 64 ``eigh``), more than the whole cycle.
    """
    n = a.shape[0]
    keep = np.flatnonzero(~ground)
    m = keep.size
    l = np.zeros((m, m))
    for i in range(m):
        for j in range(m):
            l[i, j] = a[keep[i], keep[j]]
    for j in range(m):  # in-place Cholesky, lower triangle
        s = l[j, j]
        for k in range(j):
            s -= l[j, k] * l[j, k]
        d = np.sqrt(s) if s > 0 else 0.0
        l[j, j] = d
        for i in range(j + 1, m):
            s = l[i, j]
            for k in range(j):
                s -= l[i, k] * l[j, k]
            l[i, j] = s / d if d > 0 else 0.0
        for i in range(j):
            l[i, j] = 0.0
    inv_l = np.zeros((m, m))  # inverse of the triangular factor
    for j in range(m):
        inv_l[j, j] = 1.0 / l[j, j] if l[j, j] > 0 else 0.0
        for i in range(j + 1, m):
            s = 0.0
            for k in range(j, i):
                s -= l[i, k] * inv_l[k, j]
            inv_l[i, j] = s / l[i, i] if l[i, i] > 0 else 0.0
    out = np.zeros((n, n))
    for i in range(m):
        for j in range(m):
            s = 0.0
            for k in range(max(i, j), m):
                s += inv_l[k, i] * inv_l[k, j]
            out[keep[i], keep[j]] = s
    return out


class DenseCoarsest:
    """Exact solve on the coarsest level; symmetric, so the cycle stays so.

    A pure-Neumann component is singular (constants); one node per such component is grounded
    (:func:`~planners._coarse_direct.ground_nodes`), which solves every consistent right-hand
    side exactly (the answer differs from the pseudo-inverse's by a constant per component,
    which CG never sees).
    """

    def __init__(self, level):
        m = level.to_scipy()
        ground = ground_nodes(level, m)
        self.n = level.n
        self.inverse = grounded_inverse(np.ascontiguousarray(m.toarray()), ground)

    def kernel_args(self, dtype=np.float64):
        """The arrays :func:`~planners._coarse_direct.coarsest_solve` takes (the inverse in
        ``dtype``, no factor)."""
        empty_i = np.zeros(0, np.int64)
        return (self.inverse.astype(dtype, copy=False), empty_i, empty_i, empty_i,
                np.zeros(1, np.int64), np.zeros(0), np.zeros(0), np.zeros(0))

    def solve(self, b, out):
        out[:] = dense_matvec(self.inverse, b)


@njit
def dense_matvec(a, x):
    n = a.shape[0]
    out = np.zeros(n)
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += a[i, j] * x[j]
        out[i] = s
    return out


#: the aggregation rules of :class:`AggregationHierarchy`
RULES = ("blocks", "greedy", "pairwise")


class AggregationHierarchy:
    """Levels, aggregates and work vectors of an aggregation multigrid.

    Parameters
    ----------
    finest : level object (``CSRLevel`` or a structured grid level)
        Has ``n``, ``matvec``, ``residual``, ``smooth`` and ``galerkin``.
    first_aggregate : (aggregate, n_agg) for the first coarsening (from the finest level's own
        rule, e.g. blocks of grid cells), or None to use ``rule`` on it (CSR only).
    keys : ndarray of int64 (n_agg, 3) or None
        Block coordinates of the first coarse level's nodes for the ``"blocks"`` rule.
    rule : {"blocks", "greedy", "pairwise"}
        How the CSR levels aggregate (:mod:`planners._aggregation`). Where the blocks no
        longer shrink a level by ``min_coarsening`` the greedy rule takes over; with the
        greedy or pairwise rule coarsening stops there, and that level is the coarsest.
    cycle : {"W", "V", "K"}
    coarse_grid : (level, aggregate, n_agg, keys) or None
        A structured first coarse level (``first_aggregate`` then maps the finest cells onto
        its cells), its aggregation to the first CSR level and that level's block keys.
    grid_smooth : int
        Sweeps before and after on a structured coarse level.
    max_aggregate : int or None
        With the ``"blocks"`` rule, aggregates of more nodes than this are aggregated again
        by connectivity (:func:`~planners._aggregation.split_oversized`): for general graphs,
        whose positions need
        not follow the edges. None (grids, whose cells are the nodes) leaves them.
    """

    #: levels with at most this many nodes are solved directly (dense Cholesky)
    coarsest_size = 200
    #: stop coarsening when a level shrinks by less than this factor
    min_coarsening = 1.3
    #: let a sparse factorisation of a CSR level replace the cycle below it where the cost
    #: model of :class:`~planners._coarse_direct.DirectLevelModel` says it pays (W/V-cycle
    #: only; the K-cycle of AMGSolver keeps the dense coarsest solve); False keeps the dense
    #: solve of the coarsest level. A/B on a cold 1024^2 serpentine (corridor 8, rtol 1e-8,
    #: min of 10, one process): 0.335 -> 0.258 s, 7 iterations both; the model picks no
    #: level on the benchmark's random blocks and 3-D boxes
    direct_coarse = True
    #: None: the cost model picks the level; an int forces that level (tests, experiments)
    direct_level = None
    #: the cost model (its constants are class attributes)
    direct_model = DirectLevelModel()

    def __init__(
        self,
        finest,
        first_aggregate=None,
        keys=None,
        rule="greedy",
        cycle="W",
        pre_smooth=1,
        post_smooth=1,
        dtype=np.float64,
        fine_smooth=None,
        coarse_grid=None,
        grid_smooth=1,
        max_aggregate=None,
    ):
        if rule not in RULES:
            raise ValueError(f"rule must be one of {RULES}, got {rule!r}")
        self.levels = [finest]
        self.max_aggregate = max_aggregate
        # the last cycle's and deferred levels' times, which a time budget plans with
        self.cycle_seconds = 0.0
        self.settle_seconds = 0.0
        self.aggregates = []
        self.cycle = cycle
        self.pre_smooth = pre_smooth
        self.post_smooth = post_smooth
        self.scale = 1.0
        self.top_repeats = 2  # coarse iterations under the finest level (W-cycle: 2)
        # sweeps before and after on the finest level (its structured sweep is the cheapest
        # work per node of the whole cycle, so more of it buys iterations cheaply)
        self.fine_smooth = pre_smooth if fine_smooth is None else fine_smooth
        self.grid_smooth = grid_smooth  # sweeps on a structured coarse level
        level = finest
        coords = keys  # block coordinates of the nodes of the level being aggregated next
        #: levels below this one are CSR (run by the compiled coarse cycle)
        self.first_csr = 1
        if first_aggregate is not None:
            self.aggregates.append(first_aggregate[0])
            if coarse_grid is None:
                level = finest.galerkin(*first_aggregate)
            else:
                # a structured first coarse level (its operator is finest's Galerkin product)
                # and its own block aggregation to the first CSR level
                level, aggregate, n_agg, coords = coarse_grid
                self.levels.append(level)
                self.aggregates.append(aggregate)
                level = level.galerkin(aggregate, n_agg)
                self.first_csr = 2
            self.levels.append(level)
        self.dtype = np.dtype(dtype)
        self._pending = None  # a deferred rebuild of the levels below (see defer_below_grid)
        self._coarsen(level, coords, rule, 0)

    def defer_below_grid(self, make):
        """Leave the levels below a structured first coarse level to be made again by
        ``make(self)`` (which calls :meth:`rebuild_below_grid` from the grid as it is then)
        when a cycle first needs them, not now: an update whose warm start already meets the
        tolerance never cycles (an obstacle moving in a maze, on the 1024^2 serpentine 7.7 of
        31 ms of an update). A later deferral replaces this one: the levels follow from the
        grid level alone, so making them once from the last grid is what making them after
        every change would have left."""
        self._pending = make

    def settle(self):
        """Make the deferred levels now, if any (see :meth:`defer_below_grid`)."""
        make, self._pending = self._pending, None
        if make is not None:
            make(self)

    @property
    def settled(self):
        """Whether no rebuild of the levels is deferred."""
        return self._pending is None

    def rebuild_below_grid(self, aggregate, n_aggregates, keys):
        """Make the levels below a structured first coarse level again, from its new
        aggregation (``coarsen_structured`` of its updated grid): what a new hierarchy over
        the same two top levels builds, for an exact set-up update after an obstacle move."""
        if self.first_csr != 2:
            raise ValueError("rebuild_below_grid needs a structured first coarse level")
        self._pending = None  # superseded
        del self.levels[2:]
        del self.aggregates[1:]
        self.aggregates.append(aggregate)
        level = self.levels[1].galerkin(aggregate, n_aggregates)
        self.levels.append(level)
        self._coarsen(level, keys, "blocks", 2)

    def _coarsen(self, level, coords, rule, keep_work):
        """Aggregate ``level`` (the last of :attr:`levels`) down to the coarsest and set up
        the cycle's state; the work vectors of the first ``keep_work`` levels stay."""
        last = getattr(self, "direct", None)
        kept = last.get("kept") if last else None  # the last choice, if it can be taken again
        built = {}  # level -> (level, block coordinates): what the levels below follow from
        below_by_blocks = rule == "blocks"
        taken = False
        while level.n > self.coarsest_size:
            j = len(self.levels) - 1
            built[j] = (level, coords)
            if kept is not None:
                if not kept.matches(j, level, coords, self):
                    kept = None
                elif j == kept.level:
                    taken = True
                    break  # the same levels below, and the same choice: not built again
            if rule == "blocks":
                for _ in range(4):  # halve the cells until the level shrinks enough
                    coords = coords // 2
                    dims = coords.max(axis=0) + 1
                    key = np.ravel_multi_index(tuple(coords.T), tuple(dims)).astype(
                        np.int64, copy=False
                    )
                    aggregate, n_agg = csr_block_aggregate(
                        level.indptr, level.indices, level.data, key
                    )
                    if n_agg and level.n / n_agg >= self.min_coarsening:
                        break
                else:
                    rule = "greedy"  # cells no longer shrink the level: go topological
                    below_by_blocks = False
                    continue
                if self.max_aggregate is not None:
                    # pieces of one aggregate share its cell: the coordinates below still hold
                    aggregate, n_agg, n_split = split_oversized(
                        level.indptr, level.indices, level.data, aggregate, n_agg,
                        self.max_aggregate,
                    )
                    if n_split:
                        # the pieces read the values: the levels below no longer follow
                        # from the pattern alone (KeptChoice)
                        below_by_blocks = False
                        if level.n / n_agg < self.min_coarsening:
                            rule = "greedy"  # the pieces do not shrink the level: go greedy
                            continue
                coords_next = np.zeros((n_agg, coords.shape[1]), dtype=np.int64)
                coords_next[aggregate] = coords
                coords = coords_next
            else:
                topological = double_pairwise_aggregate if rule == "pairwise" else (
                    csr_greedy_aggregate)
                aggregate, n_agg = topological(level.indptr, level.indices, level.data)
                if n_agg == 0 or level.n / n_agg < self.min_coarsening:
                    break
            self.aggregates.append(aggregate)
            level = level.galerkin(aggregate, n_agg)
            self.levels.append(level)
        self.coarsest = None
        built[len(self.levels) - 1] = (level, coords)
        if not taken and kept is not None and len(self.levels) - 1 == kept.level:
            taken = kept.matches(kept.level, level, coords, self)  # the coarsest itself
        # the orderings of the last choice: a rebuild after an obstacle move reuses those of
        # the levels whose pattern stayed (EnvelopePlan.reusable_for; 15 of 29 ms of a
        # rebuild on the 1024^2 serpentine went to ordering its levels again)
        self.envelope_plans = last.pop("plans", {}) if last else {}
        self.direct = None  # what the choice of a sparse direct level found (see _coarse_direct)
        if self.direct_coarse and self.cycle != "K":
            if taken:
                self.direct = kept.again(self.levels[-1])
            else:
                self.direct = choose_direct_level(self)
                self.direct["kept"] = KeptChoice.of(self, built, below_by_blocks)
            self.envelope_plans = {}
            k = self.direct["level"]
            if k is not None:
                # the factor replaces the W-cycle below level k
                del self.levels[k + 1 :]
                del self.aggregates[k:]
                self.coarsest = self.direct.pop("solver")
                level = self.levels[-1]
        if self.coarsest is None:
            self.coarsest = DenseCoarsest(level) if level.n <= 4000 else None
        if self.coarsest is None:
            raise RuntimeError("multigrid: coarsening stalled above 4000 nodes")
        # The cycle may run in single precision: it only has to approximate A^-1 (to ~1e-3),
        # and its kernels are memory-bound, so float32 halves their cost; the outer CG stays
        # in double precision and keeps the accuracy (flexible CG absorbs the rounding).
        if self.dtype == np.float64:
            self.cycle_levels = self.levels
        else:
            self.cycle_levels = [lv.astype(self.dtype) for lv in self.levels]
        # work vectors per level: x, b, and for the K-cycle only c1, c2, v1, v2, r~ (five
        # vectors per inner level: 10 MB of zeros at 1024^2 that a W-cycle never reads).
        # The finest level works on the caller's vectors and packed CSR levels on views into
        # the packed arrays (_pack); only the other levels get their own (before, 16 MB of
        # zeros at 1024^2 went to the finest level alone and were never read)
        self.work = self.work[:keep_work] if keep_work else []
        self.work += [None] * (len(self.levels) - len(self.work))
        self._pack()
        for lev in range(max(keep_work, 1), len(self.levels)):
            if self.work[lev] is None:
                n = self.levels[lev].n
                self.work[lev] = (POOL.zeros(n, self.dtype), POOL.zeros(n, self.dtype))
        self.kwork = [
            tuple(np.zeros(lv.n, self.dtype) for _ in range(5))
            if self.cycle == "K" and 0 < i < len(self.levels) - 1
            else None
            for i, lv in enumerate(self.levels)
        ]

    def _pack(self):
        """Concatenate the CSR levels (those below the structured ones) into flat arrays so
        that the coarse part of a V/W-cycle runs as one compiled recursive call (Python would
        otherwise visit 2^levels coarse levels per W-cycle); the work vectors become views
        into them."""
        first = self.first_csr
        coarse = self.cycle_levels[first:]
        self._packed = None
        if not coarse or not all(isinstance(lv, CSRLevel) for lv in coarse):
            return
        sizes = [lv.n for lv in coarse]
        offs = np.concatenate([[0], np.cumsum(sizes), [sum(sizes)]]).astype(np.int64)
        ipo = np.concatenate([[0], np.cumsum([lv.n + 1 for lv in coarse])]).astype(np.int64)
        io = np.concatenate([[0], np.cumsum([lv.indices.size for lv in coarse])]).astype(np.int64)
        aggs = self.aggregates[first:]
        ao = np.concatenate([[0], np.cumsum([a.size for a in aggs])]).astype(np.int64)
        dtype = self.dtype
        x_all = np.zeros(offs[-1], dtype)
        b_all = np.zeros(offs[-1], dtype)
        self._packed = (
            offs,
            ipo,
            io,
            np.concatenate([lv.indptr for lv in coarse]),
            np.concatenate([lv.indices for lv in coarse]).astype(np.int32, copy=False),
            np.concatenate([lv.data for lv in coarse]).astype(dtype, copy=False),
            np.concatenate([lv.inv_diag for lv in coarse]).astype(dtype, copy=False),
            np.concatenate([lv.excess for lv in coarse]).astype(dtype, copy=False),
            ao,
            np.concatenate(aggs).astype(np.int64, copy=False) if aggs else np.zeros(0, np.int64),
            x_all,
            b_all,
            self.coarsest.kernel_args(dtype),
        )
        for lev in range(first, len(self.levels)):
            lo, hi = offs[lev - first], offs[lev - first + 1]
            self.work[lev] = (x_all[lo:hi], b_all[lo:hi])

    @property
    def n_levels(self):
        self.settle()
        return len(self.levels)

    def operator_complexity(self):
        """Sum of all levels' sizes over the finest size (cost of one V-cycle in fine sweeps)."""
        self.settle()
        return sum(lv.n for lv in self.levels) / self.levels[0].n

    @property
    def flexible(self):
        """Whether the preconditioner is not an exactly symmetric linear map (K-cycle, or the
        rounding of a single-precision cycle): the outer CG must then be flexible."""
        return self.cycle == "K" or self.dtype != np.float64

    def precondition(self, r, z):
        """z = B r: one cycle from zero (B symmetric positive definite on the range)."""
        if not self.settled:
            began = time.perf_counter()
            self.settle()
            self.settle_seconds = time.perf_counter() - began
        began = time.perf_counter()
        if self.dtype == np.float64:
            self._cycle(0, z, r, zero=True)  # the first sweep starts from zero itself
        else:
            x0, b0 = self._top
            b0[:] = r
            x0[:] = 0.0
            self._cycle(0, x0, b0)
            z[:] = x0
        self.cycle_seconds = time.perf_counter() - began

    #: each time :meth:`fits_before` refuses a cycle its estimates are lowered by this
    #: factor, so that one slow cycle (a stall of the host) does not keep refusing them
    ESTIMATE_DECAY = 0.8

    def fits_before(self, deadline):
        """Whether the next :meth:`precondition` ends before a ``time.perf_counter()``
        ``deadline`` (None: none), by the last cycle's time and, where levels are deferred,
        the time they took to make the last time (0 before any: unknown, it is tried)."""
        if deadline is None:
            return True
        ahead = self.cycle_seconds + (0.0 if self.settled else self.settle_seconds)
        if time.perf_counter() + ahead <= deadline:
            return True
        self.cycle_seconds *= self.ESTIMATE_DECAY
        self.settle_seconds *= self.ESTIMATE_DECAY
        return False

    def cg_vectors(self, n):
        """Five float64 work vectors of length ``n`` for :func:`~planners._pcg.pcg`, allocated
        once."""
        vectors = getattr(self, "_cg_vectors", None)
        if vectors is None or vectors[0].size != n:
            vectors = tuple(POOL.empty(n) for _ in range(5))
            self._cg_vectors = vectors
        return vectors

    @property
    def _top(self):
        if not hasattr(self, "_top_vectors"):
            n = self.levels[0].n
            self._top_vectors = (np.zeros(n, self.dtype), np.zeros(n, self.dtype))
        return self._top_vectors

    def _cycle(self, lev, x, b, zero=False):
        """One cycle on level ``lev`` from ``x`` (from zero, whatever ``x`` holds, if ``zero``)."""
        if zero and lev >= 1:  # only the finest level's sweep starts from zero by itself
            x[:] = 0.0
            zero = False
        if lev >= self.first_csr and self._packed is not None and self.cycle != "K":
            # x, b are this level's work vectors, i.e. views into the packed arrays
            p = self._packed
            coarse_cycle(
                lev - self.first_csr,
                len(self.levels) - self.first_csr,
                *p[:12],
                p[12],
                self.scale,
                self.cycle == "W",
                self.pre_smooth,
                self.post_smooth,
            )
            return
        levels = self.cycle_levels
        if lev == len(levels) - 1:
            self.coarsest.solve(b, x)
            return
        level = levels[lev]
        xc, bc = self.work[lev + 1]
        aggregate = self.aggregates[lev]
        sweeps = self._sweeps(lev, self.pre_smooth)
        level.smooth_restrict(x, b, sweeps, aggregate, bc, zero)
        xc[:] = 0.0
        inner = lev + 1 < len(levels) - 1  # the coarsest solve is exact: once suffices
        if self.cycle == "K" and inner:
            self._krylov_correction(lev + 1, bc, xc)
        else:
            # W-cycle: two coarse iterations
            repeats = (self.top_repeats if lev == 0 else 2) if (self.cycle == "W" and inner) else 1
            for _ in range(repeats):
                self._cycle(lev + 1, xc, bc)
        sweeps = self._sweeps(lev, self.post_smooth)
        level.prolong_smooth(x, b, sweeps, aggregate, xc, self.scale)

    def _sweeps(self, lev, csr_sweeps):
        """Smoothing sweeps on level ``lev``: the finest's, a structured coarse level's, or
        ``csr_sweeps``."""
        if lev == 0:
            return self.fine_smooth
        return self.grid_smooth if lev < self.first_csr else csr_sweeps

    def _krylov_correction(self, lev, r, out):
        """K-cycle (Notay & Vassilevski): two flexible-CG steps on level ``lev`` preconditioned
        by one cycle each; the energy-optimal combination of the two corrections. It replaces
        the fixed over-correction that unsmoothed aggregation needs."""
        level = self.cycle_levels[lev]
        c1, c2, v1, v2, rt = self.kwork[lev]
        c1[:] = 0.0
        self._cycle(lev, c1, r)
        rho1 = level.matvec(c1, v1)
        alpha1 = dot(c1, r)
        if not rho1 > 0.0:
            out[:] = c1
            return
        rr = dot(r, r)
        residual_update(rt, r, v1, alpha1 / rho1)
        if dot(rt, rt) <= 0.0625 * rr:  # one step already reduced the residual 4-fold
            combine(out, c1, alpha1 / rho1, c2, 0.0)
            return
        c2[:] = 0.0
        self._cycle(lev, c2, rt)
        beta = level.matvec(c2, v2)
        gamma = dot(c2, v1)
        alpha2 = dot(c2, rt)
        rho2 = beta - gamma * gamma / rho1
        if not rho2 > 0.0:
            combine(out, c1, alpha1 / rho1, c2, 0.0)
            return
        combine(out, c1, alpha1 / rho1 - gamma * alpha2 / (rho1 * rho2), c2, alpha2 / rho2)


@njit
def coarse_cycle(
    lev,
    n_levels,
    offs,
    ipo,
    io,
    indptr_all,
    indices_all,
    data_all,
    inv_diag_all,
    excess_all,
    ao,
    aggregate_all,
    x_all,
    b_all,
    coarsest,
    scale,
    w_cycle,
    pre,
    post,
):
    """One V/W-cycle on packed CSR level ``lev`` (0 = first coarse level), recursively.

    Same algorithm as :meth:`AggregationHierarchy._cycle`, compiled: level ``l`` occupies
    ``offs[l]:offs[l+1]`` of ``x_all``/``b_all``, its CSR arrays the ``ipo``/``io`` slices,
    its aggregates (to level ``l+1``) the ``ao`` slice; ``coarsest`` (the arrays of
    :func:`~planners._coarse_direct.coarsest_solve`) solves the coarsest level exactly.
    """
    x = x_all[offs[lev] : offs[lev + 1]]
    b = b_all[offs[lev] : offs[lev + 1]]
    if lev == n_levels - 1:
        coarsest_solve(coarsest, b, x)
        return 0
    ip = indptr_all[ipo[lev] : ipo[lev + 1]]
    idx = indices_all[io[lev] : io[lev + 1]]
    dat = data_all[io[lev] : io[lev + 1]]
    inv_diag = inv_diag_all[offs[lev] : offs[lev + 1]]
    excess = excess_all[offs[lev] : offs[lev + 1]]
    aggregate = aggregate_all[ao[lev] : ao[lev + 1]]
    xc = x_all[offs[lev + 1] : offs[lev + 2]]
    bc = b_all[offs[lev + 1] : offs[lev + 2]]
    for _ in range(pre):
        csr_gauss_seidel(ip, idx, dat, inv_diag, x, b, False)
    csr_residual_restrict(ip, idx, dat, excess, x, b, aggregate, bc)
    xc[:] = 0.0
    repeats = 2 if (w_cycle and lev + 1 < n_levels - 1) else 1
    for _ in range(repeats):
        coarse_cycle(
            lev + 1,
            n_levels,
            offs,
            ipo,
            io,
            indptr_all,
            indices_all,
            data_all,
            inv_diag_all,
            excess_all,
            ao,
            aggregate_all,
            x_all,
            b_all,
            coarsest,
            scale,
            w_cycle,
            pre,
            post,
        )
    prolong_add(aggregate, xc, x, scale)
    for _ in range(post):
        csr_gauss_seidel(ip, idx, dat, inv_diag, x, b, True)
    return 0


@njit
def residual_update(out, r, v, alpha):
    """out = r - alpha v"""
    for i in range(out.size):
        out[i] = r[i] - alpha * v[i]


@njit
def combine(out, a, alpha, b, beta):
    """out = alpha a + beta b"""
    for i in range(out.size):
        out[i] = alpha * a[i] + beta * b[i]


def position_cells(graph, nodes):
    """Integer cell of each node's position, cells the size of the median edge length.

    Halving these coordinates level by level groups nodes into quadtree/octree cells; the
    aggregates are the connected pieces of each cell (see the module notes).
    """
    pos = graph.positions[nodes]
    e = graph.edges
    if e.shape[0] == 0:
        return np.zeros((nodes.size, pos.shape[1]), dtype=np.int64)
    length = np.linalg.norm(graph.positions[e[:, 0]] - graph.positions[e[:, 1]], axis=1)
    h = float(np.median(length))
    if not h > 0:
        h = 1.0
    return np.floor((pos - pos.min(axis=0)) / h).astype(np.int64)


class AMGSolver(ActivitySolver):
    """Aggregation multigrid preconditioned CG on a general graph (see the module notes:
    blocks of position cells, repaired by pairwise aggregation where the positions do not
    follow the edges; above three dimensions greedy aggregation, pairwise on forests).

    The hierarchy depends only on the operator (obstacles), so an :class:`OnlinePlanner`
    reuses it when only plant or goal move.
    """

    name = "amg"
    warm_startable = True
    #: "blocks" (cells of the node positions), "greedy", "pairwise", or "auto": blocks for
    #: dim <= 3; above, pairwise on a graph with fewer edges than nodes (a tree, a chain, a
    #: forest), greedy otherwise. Greedy takes a seed's whole neighbourhood, which coarsens
    #: a dense graph fast and well but on a tree leaves hubs that gather star-shaped
    #: aggregates (random recursive trees, 4-D, 8 000 nodes, two draws: greedy 40 and 46
    #: iterations, pairwise 14 and 16, 1.6x faster; 5-D, 30 000 nodes: 73 against 16, 3x
    #: faster; a 4-D chain of 20 000 nodes: pairwise 23 against greedy 18, in the same
    #: time), while on dense graphs pairwise coarsens
    #: by only ~4 per level (4-D to 6-D nearest-neighbour graphs and lattices: 1.6-2.5x
    #: slower than greedy, for 2-5 fewer iterations)
    rule = "auto"
    #: K-cycle with two smoothing steps: on irregular graphs (Delaunay of random points,
    #: 50k nodes) 16 iterations against 20 for a W-cycle and 42 for a V-cycle
    cycle = "K"
    pre_smooth = 2
    post_smooth = 2
    correction_scale = 1.0
    #: "blocks" rule: an aggregate of more than this many nodes per cell of its block
    #: (``2**dim`` cells) is aggregated again by connectivity
    #: (:func:`~planners._aggregation.split_oversized`).
    #: Faithful positions put at most 15 nodes in a 2 x 2 block (Delaunay of random points,
    #: 3.75 per cell) and 18 in a 2 x 2 x 2 one (3-D 6-nearest-neighbour graph) on any
    #: level, positions that do not follow the edges thousands. Limits of 2 to 64 per cell
    #: gave the same iterations on 30k-node Delaunay and 3-D graphs (16, 15) and 15-17 on a
    #: mesh with a randomly placed chain; 8 is twice the faithful maximum
    max_nodes_per_cell = 8

    def _setup_impl(self):
        op = self.operator
        graph = op.graph
        nodes = op.nodes
        keys = None
        max_aggregate = None
        rule = self.rule
        matrix = op.csr()
        if rule == "auto":
            # the stored diagonal entries are the non-zero ones (scipy drops a zero)
            edges = (matrix.nnz - np.count_nonzero(matrix.diagonal())) // 2
            rule = "blocks" if graph.dim <= 3 else "pairwise" if edges < nodes.size else "greedy"
        excess = op.excess()[nodes]
        if rule == "blocks":
            keys = position_cells(graph, nodes)
            # number the nodes cell by cell: neighbours end up close in memory
            order = np.lexsort(keys.T[::-1])
            keys = keys[order]
            matrix = matrix[order][:, order]
            excess = excess[order]
            nodes = nodes[order]
            max_aggregate = self.max_nodes_per_cell * 2**keys.shape[1]
        self._nodes = nodes
        self._finest = CSRLevel.from_scipy(matrix, excess)
        self.hierarchy = AggregationHierarchy(
            self._finest,
            keys=keys,
            rule=rule,
            cycle=self.cycle,
            pre_smooth=self.pre_smooth,
            post_smooth=self.post_smooth,
            max_aggregate=max_aggregate,
        )

    def _solve_impl(self, rhs, x0, rtol, max_iter, deadline):
        nodes = self._nodes
        b = np.ascontiguousarray(rhs[nodes])
        x = np.zeros(nodes.size) if x0 is None else np.ascontiguousarray(x0[nodes], dtype=float)
        self.hierarchy.scale = self.correction_scale
        start = time.perf_counter()
        iterations, status, residual = pcg(
            self._finest, self.hierarchy, b, x, rtol, max_iter, deadline
        )
        out = np.zeros_like(rhs)
        out[nodes] = x
        info = {
            "levels": self.hierarchy.n_levels,
            "operator_complexity": self.hierarchy.operator_complexity(),
            "cycle_seconds": time.perf_counter() - start,
        }
        return out, iterations, status, residual, info
