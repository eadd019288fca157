"""Multigrid on regular grids: structured levels under an aggregation hierarchy.

The finest level, which costs most, is the grid itself: a (2d+1)-point stencil and red-black
Gauss-Seidel smoothing with no index arrays to load; 1-D grids run as (1, n). Its kernels live
in :mod:`planners._grid2_kernels` (one float conductance array per axis: the 2-D sweep is bound
by arithmetic, a row of every array stays in cache) and :mod:`planners._grid3_kernels` (a
one-byte edge mask and one conductance per axis: the 3-D sweep is bound by streaming memory). The
first coarse level aggregates the connected pieces of each 2 x 2 (x 2) block of cells
(:mod:`planners._block_setup`). That level is a grid of blocks and runs on the same kernels
(:mod:`planners._grid_coarse`; in 3-D on uint16 edge counts instead of the one-byte mask); a
block cut into several pieces adds the smaller ones as extra nodes beside the grid, exactly (a
CSR level when more than 5 % are). Below, the levels are CSR matrices aggregated the same way
on the halved block coordinates (see :mod:`planners._graph_solver` for the design and why
aggregates must be connected). Grids with more than three axes start from CSR directly.

Sweeps: within one colour every interior cell depends only on the other colour, so a row's
update is computed in one contiguous (SIMD) loop and stored for that colour; the ``2 * sweeps``
half-sweeps are pipelined over the rows (planes in 3-D), in 2-D with the prolongation before
the post-sweeps; the adjoint sweep keeps the forward order when the colours are independent;
the cycle's first half-sweep starts from zero by itself (red cells b / d). All of this is
exactly the plain sweeps one after another (NumPy twins and symmetry checks of the
preconditioner on every path in the tests).

Threads: the structured levels' kernels and the CG vectors run on bands of rows, one per
thread (:mod:`planners._grid_bands`, :mod:`planners._cg_vectors`, :mod:`planners._threads`),
with the same result bit for bit on any number of threads; the CSR levels and the set-up stay
on one thread.

Where the time goes (one cold ``solve_activity(..., rtol=1e-8)``, cProfile, this 2-core
machine on 2 threads, session 4): 1024^2 random blocks ~0.32 s, 9 iterations: set-up ~60 ms;
per iteration the finest level's pipelined sweeps (with the block grid's) ~10 ms, its
restriction ~2.4 ms and A p ~1.6 ms, the CSR levels ~8 ms (four visits, one thread), the CG
vectors ~2 ms. 128^3 ~0.45 s, 8 iterations: set-up ~0.12 s, per iteration sweeps ~16 ms
(and ~1.4 ms of seams between the bands), restriction ~4 ms, A p ~3 ms, CSR levels ~3.4 ms.
The 1024^2 serpentine solves its first CSR level directly (:mod:`planners._coarse_direct`).
On one thread (session 3): 1024^2 blocks ~0.48 s, finest level ~23 ms per iteration, the
block grid ~6 ms, CSR levels ~11 ms, CG vectors ~6 ms.

Tried and dropped (measured): a V-cycle below the first one or two coarse levels (1024^2
blocks 9 -> 11-16 iterations; serpentine 7 -> 28-141: the maze needs the W-cycle all the way
down); topological (greedy) aggregation where blocks coarsen poorly (serpentine 7 -> 11
iterations); one fine sweep (9 -> 12 iterations, no faster), three (no fewer iterations), two
sweeps on the CSR levels (no fewer iterations), correction scale 1.8 (one iteration more);
red-black SOR with omega 1.15 or 1.3 (no fewer iterations); a 1/d rounded to float32 (the
overwrite form x = (b + W x) / d is then no longer a Gauss-Seidel step of A, and the cycle
stops being symmetric: caught by the symmetry test); a 2-D half-sweep over its colour's
cells only (vectorised with gathers stand-alone, 4.4 vs 5.3 ms per two sweeps at 1024^2,
but not when inlined into the pipeline, 7.3 ms); numba ``prange`` over rows (the parallel
loop body did not vectorise: 25 ms against 6 ms serial); a single-precision cycle
(``cycle_dtype``, off by default: no gain in 2-D, ~15 % in 3-D before the edge mask, with
flexible CG); a colour-ordered renumbering of the coarse levels (no faster). Session 3:
deeper structured levels in 2-D (a block grid of the block grid, up to 9 levels, 1 or 2
sweeps below the first): within +-3 % (min of 6), 1024^2 blocks 9 -> 10 iterations with one
sweep; a colour-split storage of the rows (each half-sweep a unit-stride loop over its own
colour): a prototype of two sweeps at 1024^2 7.1 -> 6.3 ms, too little for rewriting every
kernel. Session 5: the K-cycle on the grid hierarchy (1024^2 blocks and serpentine: the same
9 and 7 iterations with correction scale 1.9, 13 without, and slower). Session 13: a linear
prolongation across the blocks' faces on the finest level, P1 = K P0 with K = I + L_f / 4 over
the fine edges between two aggregates (exact for linear fields, zero across walls), its
transpose as the restriction and the block grid kept (non-Galerkin, correction 2.0 on the
finest level): 512^2 blocks 10 -> 8 iterations, 1024^2 blocks 9 -> 9 (final residual 8.8e-9
-> 1.3e-9), serpentines 7 -> 7 (NumPy prototype of the transfers, so no time measured); the
Galerkin product P1^T A P1 would do better (two-grid, exact coarse solve, 256^2 blocks: 10 ->
6 iterations), but it is a 9-point operator on every coarse level. As a whole hierarchy of
such levels (pyamg's cycle, Gauss-Seidel 2 + 2, 256^2 blocks and serpentine) it takes 6 and
6 iterations with the W-cycle (this solver: 10 and 7) and 13-14 with the V-cycle, at operator
complexity 1.8-1.9 against 1.33 and 8.8-9 entries per coarse row against 4.5-4.7: the coarse
visits would cost about twice as much for 0.6-0.86 of the iterations, no faster by that
estimate. Also session 13, the F-cycle (one F and one V visit below each level instead of
two W visits): on the CSR levels alone the same iterations and their time within 10 % (most
of it is the first CSR level's own work: 0.84 of 1.69 ms per visit at 1024^2 blocks); through
the whole hierarchy the 512^2 blocks keep 10 iterations and the CSR levels' time drops 21 ->
12 ms, but the 1024^2 blocks take 9 -> 11 iterations and 128^3 8 -> 9.

After an obstacle move :meth:`GridMultigridSolver.rebuild` updates the set-up exactly
(:mod:`planners._rebuild`), and :meth:`GridMultigridSolver.refresh` patches only the
finest level (:mod:`planners._refresh`), instead of a new set-up.
"""

import time

import numpy as np

from . import _grid2_kernels as g2
from . import _grid3_kernels as g3
from ._block_setup import block_aggregate, block_galerkin, missing_axes
from ._buffers import POOL
from ._graph_solver import AggregationHierarchy, CSRLevel
from ._grid import GridGraph
from ._grid3_kernels import edge_conductances, edge_mask
from ._grid_bands import BandedLevel
from ._grid_coarse import coarsen_structured, structured_coarse_level
from ._jit import njit
from ._pcg import pcg
from ._rebuild import rebuild_structured
from ._refresh import (
    block_topology_kept,
    changed_unknowns,
    dilate,
    refresh_aggregate,
    refresh_finest,
)
from ._solver_base import ActivitySolver

__all__ = ["GridMultigridSolver", "grid_conductances"]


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
        g = graph.axis_conductance[a]
        c = POOL.empty(shape)  # every entry written below: one pass, no clearing first
        np.multiply(np.logical_and(u[tuple(lo)], u[tuple(hi)]), g, out=c[tuple(lo)])
        last = [slice(None)] * graph.dim
        last[a] = slice(-1, None)  # slices, not indices: views even in 1-D
        if graph.periodic[a]:  # the wrap edge (periodic axes have at least 3 cells)
            first = [slice(None)] * graph.dim
            first[a] = slice(0, 1)
            np.multiply(np.logical_and(u[tuple(last)], u[tuple(first)]), g, out=c[tuple(last)])
        else:
            c[tuple(last)] = 0.0
        out.append(c)
    return out


@njit
def inverse_or_zero(diag):
    """1 / d where d > 0, else 0 (one pass; the NumPy expression took 10 ms at 128^3)."""
    out = np.empty_like(diag)
    flat, res = diag.reshape(-1), out.reshape(-1)
    for k in range(flat.size):
        d = flat[k]
        res[k] = 1.0 / d if d > 0 else 0.0
    return out


class GridLevel:
    """The structured finest level of a 2-D or 3-D grid (1-D grids run as (1, n)).

    ``diag``, ``excess`` (row sums: conductance to clamped nodes, zero for Neumann) and one
    conductance array per axis, all of the grid's shape. In 3-D each axis must have one
    conductance (a grid's ``axis_conductance``) on the edges that exist: the kernels of
    :mod:`planners._grid3_kernels` store the edges as one byte per cell. A 3-D block grid
    passes ``edges = (counts, g)`` instead (uint16 edge counts per axis, see
    :mod:`planners._grid_coarse`), and ``conductances`` is then ignored.
    """

    def __init__(self, shape, diag, excess, conductances, edges=None):
        self.shape = tuple(shape)
        self.n = int(np.prod(self.shape))
        self.diag = np.ascontiguousarray(diag.reshape(self.shape), dtype=float)
        self.excess = np.ascontiguousarray(excess.reshape(self.shape), dtype=float)
        self.inv_diag = inverse_or_zero(self.diag)
        self.three = len(self.shape) == 3
        if edges is not None:  # 3-D: (mask or counts, per-axis g) instead of float arrays
            if not self.three:
                raise ValueError("edges (an edge mask or counts) are for 3-D levels only")
            conductances = edge_conductances(*edges)
        cond = tuple(np.ascontiguousarray(c.reshape(self.shape), dtype=float) for c in conductances)
        # cells of one colour never touch (no odd axis whose seam is open): then the first
        # half-sweep from zero is just b / d on that colour
        self.independent_colours = bool(
            all(
                n % 2 == 0 or not np.any(np.take(c, -1, axis=a))
                for a, (n, c) in enumerate(zip(self.shape, cond, strict=True))
            )
        )
        self._c = cond  # in 3-D only until the set-up is done (release_setup_arrays)
        self.wraps_axis0 = bool(np.any(np.take(cond[0], -1, axis=0)))
        self._agg_source = self._agg_kernel = None
        if self.three:
            if edges is None:
                edges = edge_mask(cond)
            self.mask = np.ascontiguousarray(edges[0].reshape(self.shape))
            self.g = tuple(float(v) for v in edges[1])
            self._coef = (self.mask, *self.g)  # what the kernels take for the stencil
            kernels = (g3.grid3_matvec, g3.grid3_residual, g3.grid3_residual_norms,
                       g3.grid3_residual_restrict, g3.grid3_red_black, g3.grid3_smooth_restrict,
                       g3.grid3_prolong_smooth)
        else:
            self._coef = cond
            kernels = (g2.grid2_matvec, g2.grid2_residual, g2.grid2_residual_norms,
                       g2.grid2_residual_restrict, g2.grid2_red_black, g2.grid2_smooth_restrict,
                       g2.grid2_prolong_smooth)
        (self._matvec, self._residual, self._residual_norms, self._restrict, self._smooth,
         self._smooth_restrict, self._prolong_smooth) = kernels
        self._bands = BandedLevel(self, self.wraps_axis0)  # the same kernels on threads

    @property
    def c(self):
        """The per-axis conductance arrays (built from the edge array in 3-D)."""
        if self._c is not None:
            return self._c
        return edge_conductances(self.mask, self.g)

    def release_setup_arrays(self):
        """Drop the float conductance arrays that only the set-up needs (3-D)."""
        if self.three:
            self._c = None

    def _aggregate(self, aggregate):
        """``aggregate`` as int32 of the grid's shape (what the kernels stream; converted once
        per aggregate array, which the hierarchy passes again and again)."""
        if aggregate is not self._agg_source:
            self._agg_source = aggregate
            self._agg_kernel = np.ascontiguousarray(aggregate, dtype=np.int32).reshape(self.shape)
        return self._agg_kernel

    def matvec(self, x, out):
        """out = A x; returns x . A x."""
        s = self.shape
        spans = self._bands.spans(0)
        if len(spans) > 1:
            return self._bands.matvec(x.reshape(s), out.reshape(s), spans)
        return self._matvec(x.reshape(s), self.excess, *self._coef, out.reshape(s))

    def residual(self, x, b, out):
        s = self.shape
        spans = self._bands.spans(0)
        if len(spans) > 1:
            self._bands.residual(x.reshape(s), b.reshape(s), out.reshape(s), spans)
            return
        self._residual(x.reshape(s), b.reshape(s), self.excess, *self._coef, out.reshape(s))

    def residual_norms(self, x, b, out):
        """out = b - A x; returns (out . out, b . b), both from the same pass."""
        s = self.shape
        spans = self._bands.spans(0)
        if len(spans) > 1:
            return self._bands.residual_norms(x.reshape(s), b.reshape(s), out.reshape(s), spans)
        return self._residual_norms(x.reshape(s), b.reshape(s), self.excess, *self._coef,
                                    out.reshape(s))

    def residual_restrict(self, x, b, aggregate, coarse):
        s = self.shape
        aggregate = self._aggregate(aggregate)
        spans = self._bands.spans(0)
        if len(spans) > 1:
            self._bands.residual_restrict(x.reshape(s), b.reshape(s), aggregate, coarse, spans)
            return
        self._restrict(x.reshape(s), b.reshape(s), self.excess, *self._coef, aggregate, coarse)

    def smooth(self, x, b, reverse, sweeps=1):
        """``sweeps`` red-black sweeps in place (one pass through memory, see
        :func:`grid2_red_black`)."""
        s = self.shape
        self._smooth(
            x.reshape(s),
            b.reshape(s),
            self.inv_diag,
            *self._coef,
            reverse,
            sweeps,
            self.independent_colours,
        )

    def smooth_restrict(self, x, b, sweeps, aggregate, coarse, zero_start=False):
        """``sweeps`` forward sweeps (from zero with ``zero_start``), then
        coarse = P^T (b - A x), in one pass."""
        if zero_start and not (self.independent_colours and sweeps > 0):
            x[:] = 0.0
            zero_start = False
        s = self.shape
        aggregate = self._aggregate(aggregate)
        spans = self._bands.spans(2 * sweeps)
        if len(spans) > 1:
            self._bands.smooth_restrict(x.reshape(s), b.reshape(s), sweeps, aggregate, coarse,
                                        zero_start, spans)
            return
        self._smooth_restrict(
            x.reshape(s),
            b.reshape(s),
            self.inv_diag,
            self.excess,
            *self._coef,
            sweeps,
            aggregate,
            coarse,
            zero_start,
            self.independent_colours,
        )

    def prolong_smooth(self, x, b, sweeps, aggregate, coarse, scale):
        """x += scale P coarse, then ``sweeps`` reverse sweeps, in one pass."""
        s = self.shape
        aggregate = self._aggregate(aggregate)
        spans = self._bands.spans(2 * sweeps + 1)
        if len(spans) > 1:
            self._bands.prolong_smooth(x.reshape(s), b.reshape(s), sweeps, aggregate, coarse,
                                       scale, spans)
            return
        self._prolong_smooth(
            x.reshape(s),
            b.reshape(s),
            self.inv_diag,
            *self._coef,
            sweeps,
            aggregate,
            coarse,
            scale,
            self.independent_colours,
        )

    def astype(self, dtype):
        """A copy whose values are stored in ``dtype`` (for the mixed-precision cycle)."""
        out = object.__new__(GridLevel)
        out.__dict__.update(self.__dict__)
        out.diag = self.diag.astype(dtype)
        out.excess = self.excess.astype(dtype)
        out.inv_diag = self.inv_diag.astype(dtype)
        out._agg_source = out._agg_kernel = None
        out._bands = BandedLevel(out, self.wraps_axis0)
        if not self.three:
            out._c = tuple(c.astype(dtype) for c in self._c)
            out._coef = out._c
        else:
            out._c = None
        return out

    def galerkin(self, aggregate, n_aggregates):
        shape3 = (1,) * (3 - len(self.shape)) + self.shape
        zeros = missing_axes(self.shape)
        c3 = zeros + tuple(c.reshape(shape3) for c in self.c)
        arrays = block_galerkin(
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
    #: run the first coarse level on the grid kernels, with the blocks' extra pieces beside
    #: them (see :mod:`planners._grid_coarse`); False: a CSR level
    structured_coarse = True
    #: red-black sweeps before and after on that level. A/B against the CSR level (min of 5,
    #: cold, rtol 1e-8, one process): one sweep 1024^2 blocks 0.468 -> 0.424 s (9 it),
    #: serpentine 0.428 -> 0.380 s (7), 512^2 blocks 0.104 -> 0.101 s (9 -> 10 it),
    #: serpentine 0.091 -> 0.085 s; two sweeps keep 9 iterations at 512^2 but are slower at
    #: 1024^2 (0.449, 0.407 s)
    coarse_grid_smooth = 1
    #: precision of the multigrid cycle (the outer CG is always float64)
    cycle_dtype = np.float64
    #: :meth:`refresh` asks for a new set-up once more cells than this changed their solved
    #: status since the last one. Measured on the 1024^2 maps, warm, no local guess, extra
    #: iterations over a new set-up: a cell toggled +0; a 2 x 2 box moved by one cell eight
    #: times (4 cells each) +1 every time; 4 x 4 moved twice (16 cells) +2 on random blocks,
    #: +6 in the serpentine's corridor; 8 x 8 moved once (14-16 cells) +1, four times +6 / +13.
    #: (Those moves change the blocks' topology, which refresh now refuses on its own.)
    refresh_max_cells = 12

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
        self._stale_cells = 0  # cells whose solved status changed since (see refresh)
        self._block_active = None
        if self.structured:
            shape = tuple(graph.shape) if graph.dim > 1 else (1, graph.n_nodes)
            cond = grid_conductances(graph, op.unknown)
            if graph.dim == 1:
                cond = [np.zeros(shape)] + cond
            self._finest = GridLevel(shape, op.diagonal, op.excess(), cond)
            shape3 = (1,) * (3 - len(shape)) + shape
            active = op.unknown.reshape(shape3)
            c3 = [*missing_axes(shape)] + [c.reshape(shape3) for c in self._finest.c]
            aggregate, n_agg, coords = block_aggregate(active, *c3)
            coarse_grid = None
            if self.structured_coarse:
                built = structured_coarse_level(self._finest, aggregate, n_agg, coords)
                if built is not None:
                    level, aggregate, block_active = built
                    self._block_active = block_active  # blocks with a grid node (rebuild)
                    n_agg, coords = level.n, None
                    coarse_grid = (level, *coarsen_structured(level, block_active))
            self.hierarchy = AggregationHierarchy(
                self._finest,
                first_aggregate=(aggregate, n_agg),
                keys=coords,
                rule="blocks",
                coarse_grid=coarse_grid,
                grid_smooth=self.coarse_grid_smooth,
                **opts,
            )
            for level in self.hierarchy.levels[: self.hierarchy.first_csr]:
                level.release_setup_arrays()
            self._nodes = None
        else:
            nodes = op.nodes
            self._nodes = nodes
            self._finest = CSRLevel.from_scipy(op.csr(), op.excess()[op.nodes])
            cells = np.stack(np.unravel_index(nodes, graph.shape), axis=1).astype(np.int64)
            self.hierarchy = AggregationHierarchy(self._finest, keys=cells, rule="blocks", **opts)

    def refresh(self, operator):
        """Take a new ``operator`` on the same grid without a new set-up, where it differs
        from the current one in a few cells joining or leaving the solved region (an
        obstacle move): the finest level is patched in place, the coarse levels stay (see
        :mod:`planners._refresh`). Solves then give the new operator's map, within the
        tolerance, in about as many iterations.

        Returns the flat indices of the cells whose solved status changed (empty if none),
        or None, changing nothing, where a new set-up is needed: another graph or boundary
        kind, a grid of one or more than three axes, a single-precision cycle, more changed
        cells since the last set-up than :attr:`refresh_max_cells`, or a change of which
        2 x 2 (x 2) blocks hold free space, in how many pieces, and which of their faces an
        edge crosses (:func:`~planners._refresh.block_topology_kept`).
        """
        old = self.operator
        graph = old.graph
        if (
            operator.graph is not graph
            or operator.singular != old.singular
            or not self.structured
            or graph.dim not in (2, 3)
            or self.hierarchy.dtype != np.float64
        ):
            return None
        self.hierarchy.settle()  # stale levels are relative to a complete set-up
        changed = changed_unknowns(old, operator)
        if changed.size:
            if self._stale_cells + changed.size > self.refresh_max_cells:
                return None
            if not block_topology_kept(graph, old.unknown, operator.unknown, changed):
                return None
            finest = self._finest
            if not refresh_finest(finest, graph, operator, dilate(graph, changed)):
                return None
            aggregate = self.hierarchy.aggregates[0]
            cached = finest._agg_kernel if finest._agg_source is aggregate else None
            refresh_aggregate(aggregate, cached, graph.shape, operator.unknown, changed)
            self._stale_cells += changed.size
        self.operator = operator
        return changed

    def rebuild(self, operator, defer=False):
        """Take a new ``operator`` on the same grid by updating the set-up exactly: the same
        hierarchy, bit for bit, as a new set-up (:mod:`planners._rebuild`), for a fraction
        of its cost where a few cells joined or left the solved region. ``defer``: the
        levels below the block grid are made when a cycle first needs them (a solve that
        meets the tolerance from its start never does).

        Returns the flat indices of those cells, or None, changing nothing, where a new
        set-up is needed: another graph or boundary kind, no structured block grid, a
        single-precision cycle, coarse levels left stale by :meth:`refresh`, changes in more
        than 1/16 of the cells, a block around them cut into pieces or next to
        a block that is, or a change :func:`~planners._refresh.refresh_finest` cannot follow.
        """
        old = self.operator
        if (
            operator.graph is not old.graph
            or operator.singular != old.singular
            or not self.structured
            or old.graph.dim not in (2, 3)
            or self.hierarchy.dtype != np.float64
            or self._stale_cells
        ):
            return None
        changed = changed_unknowns(old, operator)
        if changed.size and not rebuild_structured(self, operator, changed, defer):
            return None
        self.operator = operator
        return changed

    def _solve_impl(self, rhs, x0, rtol, max_iter, deadline):
        nodes = self._nodes
        if nodes is None:
            b = np.ascontiguousarray(rhs, dtype=float)
            if not b.flags.writeable:  # a shared Dirichlet right-hand side: numba would
                b = b.copy()  # compile a read-only variant of every kernel it reaches
            # x0 is the solver's own (ActivitySolver.solve copies a caller's array)
            x = POOL.zeros(b.size) if x0 is None else np.ascontiguousarray(x0, dtype=float)
        else:
            b = np.ascontiguousarray(rhs[nodes])
            x = np.zeros(nodes.size) if x0 is None else np.ascontiguousarray(x0[nodes], dtype=float)
        self.hierarchy.scale = self.correction_scale
        start = time.perf_counter()
        iterations, status, residual = pcg(
            self._finest, self.hierarchy, b, x, rtol, max_iter, deadline,
            zero=True if x0 is None else None,
        )
        if nodes is not None:
            out = np.zeros_like(rhs)
            out[nodes] = x
            x = out
        info = {"cycle_seconds": time.perf_counter() - start}
        if self.hierarchy.settled:  # (not worth making deferred levels for the record)
            info["levels"] = self.hierarchy.n_levels
            info["operator_complexity"] = self.hierarchy.operator_complexity()
        return x, iterations, status, residual, info
