"""The structured level's kernels on bands of rows (planes in 3-D), one band per thread.

Within one colour of a red-black sweep every row depends only on its neighbour rows of the
other colour, as the previous stage left them. A band of the pipelined sweep therefore runs
its stages to within ``s + 1`` rows of each edge it shares with another band (stage ``s``),
so that no band reads a row another band writes; after all bands, the seam around each shared
edge is finished stage by stage (``grid2_seam`` / ``grid3_seam``). Every cell sees the same
updates in the same order as in the one-band sweep, so the result is the same bit for bit,
for any number of bands. The only read across a band edge that races with a write is the
wrap neighbour of the first row, through a conductance that is zero whenever bands are used
(no edge wraps around axis 0); whichever finite value it reads, the product is zero.

The restriction scatters each row into the aggregates of its 2 x 2 (x 2) blocks: with band
edges at even rows no aggregate is shared by two bands (checked once per aggregate array).
Matrix-vector products (and residuals, their norms) sum their dot products per row, then the
rows in order, whatever the bands. Work below ``min_cells`` (32 768) cells per band stays on
one thread: a hand-off to a worker costs microseconds to tens of microseconds
(:mod:`planners._threads`).
"""

import weakref

import numpy as np

from . import _grid2_kernels as g2
from . import _grid3_kernels as g3
from ._jit import njit
from ._threads import bands, run_bands

__all__ = ["BandedLevel"]


@njit
def aggregates_in_row_pairs(aggregate):
    """Whether every aggregate of ``aggregate`` (rows x cells, -1: none) lies within one pair
    of rows 2k, 2k + 1."""
    n = 0
    for a in aggregate.ravel():
        n = max(n, a + 1)
    pair = np.full(n, -1, dtype=np.int64)
    for i in range(aggregate.shape[0]):
        for a in aggregate[i]:
            if a < 0:
                continue
            if pair[a] < 0:
                pair[a] = i // 2
            elif pair[a] != i // 2:
                return False
    return True


class BandedLevel:
    """The banded versions of a :class:`planners._multigrid.GridLevel`'s cycle kernels.

    ``level`` provides ``shape``, ``three``, ``inv_diag``, ``excess``, ``_coef`` (the stencil
    arguments of its kernels) and ``independent_colours``; ``wraps_axis0``: an edge joins the
    last row to the first (then the pipeline runs on one band).
    """

    def __init__(self, level, wraps_axis0):
        # a proxy: the level holds this object, and a cycle would keep the level's
        # grid-sized arrays alive until the garbage collector runs (see planners._buffers)
        self.level = weakref.proxy(level)
        self.n_rows = level.shape[0]
        self.row_cells = level.n // self.n_rows
        # an odd periodic axis makes the colours touch, which the band argument excludes
        self.possible = level.independent_colours and not wraps_axis0
        self._aligned = (None, False)  # (aggregate array, whether bands may restrict it)

    def spans(self, stages):
        """(lo, hi) bands for a pipeline of ``stages`` stages; one band if threads do not pay."""
        if not self.possible:
            return [(0, self.n_rows)]
        return bands(self.n_rows, self.row_cells, min_rows=max(8, 2 * stages + 2))

    def restrict_spans(self, aggregate, spans):
        """``spans``, or one band if an aggregate straddles a pair of rows."""
        if len(spans) == 1:
            return spans
        if self._aligned[0] is not aggregate:  # the level passes the same arrays every cycle
            rows = aggregate.reshape(self.n_rows, -1)
            self._aligned = (aggregate, bool(aggregates_in_row_pairs(rows)))
        return spans if self._aligned[1] else [(0, self.n_rows)]

    def _pipeline(self, kernel, seam, args, spans):
        """The banded pipeline: every band (stopping short of its shared edges), then the
        seams."""
        n = self.n_rows
        run_bands(kernel, args, [(lo, hi, int(lo > 0), int(hi < n)) for lo, hi in spans])
        for lo, _ in spans[1:]:
            seam(*args[:-1], lo)  # the seams take the pipeline's arguments but ``backward``

    def smooth_restrict(self, x, b, sweeps, aggregate, coarse, zero_start, spans):
        lv = self.level
        stages = 2 * sweeps
        coarse[:] = 0.0
        if zero_start:  # row 0 reads the last row through a zero (wrap) conductance: not NaN
            x[self.n_rows - 1] = 0.0
        if lv.three:
            args = (x, b, lv.inv_diag, *lv._coef, stages, zero_start, 0, False)
            self._pipeline(g3.grid3_pipeline, g3.grid3_seam, args, spans)
            restrict = g3.grid3_restrict_planes
        else:
            first = g2.FIRST_FROM_ZERO if zero_start else g2.FIRST_SWEEP
            args = (x, b, lv.inv_diag, *lv._coef, stages, first, 0, aggregate, coarse, 0.0,
                    False)
            self._pipeline(g2.grid2_pipeline, g2.grid2_seam, args, spans)
            restrict = g2.grid2_restrict_rows
        run_bands(restrict, (x, b, lv.excess, *lv._coef, aggregate, coarse),
                  self.restrict_spans(aggregate, spans))

    def prolong_smooth(self, x, b, sweeps, aggregate, coarse, scale, spans):
        lv = self.level
        if lv.three:  # the correction is a pass of its own in 3-D (see grid3_prolong_smooth)
            run_bands(g3.grid3_prolong_planes, (x, aggregate, coarse, scale), spans)
            args = (x, b, lv.inv_diag, *lv._coef, 2 * sweeps, False, 1, False)
            self._pipeline(g3.grid3_pipeline, g3.grid3_seam, args, spans)
        else:
            args = (x, b, lv.inv_diag, *lv._coef, 2 * sweeps + 1, g2.FIRST_PROLONG, 0, aggregate,
                    coarse, scale, False)
            self._pipeline(g2.grid2_pipeline, g2.grid2_seam, args, spans)

    def matvec(self, x, out, spans):
        lv = self.level
        kernel = g3.grid3_matvec_planes if lv.three else g2.grid2_matvec_rows
        row_dots = np.empty(self.n_rows)
        run_bands(kernel, (x, lv.excess, *lv._coef, out, row_dots), spans)
        return g2.ordered_sum(row_dots)

    def residual(self, x, b, out, spans):
        lv = self.level
        kernel = g3.grid3_residual_planes if lv.three else g2.grid2_residual_rows
        run_bands(kernel, (x, b, lv.excess, *lv._coef, out), spans)

    def residual_norms(self, x, b, out, spans):
        lv = self.level
        kernel = g3.grid3_residual_norm_planes if lv.three else g2.grid2_residual_norm_rows
        row_rr, row_bb = np.empty(self.n_rows), np.empty(self.n_rows)
        run_bands(kernel, (x, b, lv.excess, *lv._coef, out, row_rr, row_bb), spans)
        return g2.ordered_sum(row_rr), g2.ordered_sum(row_bb)

    def residual_restrict(self, x, b, aggregate, coarse, spans):
        lv = self.level
        kernel = g3.grid3_restrict_planes if lv.three else g2.grid2_restrict_rows
        coarse[:] = 0.0
        run_bands(kernel, (x, b, lv.excess, *lv._coef, aggregate, coarse),
                  self.restrict_spans(aggregate, spans))
