"""Regular n-D grids as graphs, with a structured fast path for the solvers.

Cells are nodes in C order; each cell is connected to its 2*d axis neighbours (the 5-point
stencil in 2-D, 7-point in 3-D). An axis may be periodic (joint angles wrap around). The
conductance along axis k is the finite-volume value ``prod(spacing) / spacing[k]**2`` (face
area over distance), so the activity map approximates the continuous potential of a unit point
inflow whatever the resolution; with equal spacing in 2-D it is exactly 1.
"""

import os

import numpy as np
import scipy.ndimage as ndi
import scipy.sparse as sp
from scipy.sparse import csgraph

from ._degree import grid_degree
from ._graph import Graph, _check_node, check_blocked, check_conductance_range

__all__ = ["GridGraph", "available_memory_bytes"]


def available_memory_bytes():
    """Physical memory of the machine in bytes (a bound for the size checks)."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-POSIX
        return 8 * 2**30


def _per_axis(value, d, name, kind):
    arr = np.asarray(value)
    if arr.ndim == 0:
        arr = np.full(d, arr.item())
    if arr.shape != (d,):
        raise ValueError(f"{name} must be a scalar or have shape ({d},), got {arr.shape}")
    if kind == "bool":
        if arr.dtype != np.bool_:
            raise TypeError(f"{name} must be bool per axis, got dtype {arr.dtype}")
        return tuple(bool(v) for v in arr)
    arr = arr.astype(float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    if kind == "positive" and np.any(arr <= 0):
        raise ValueError(f"{name} must be positive")
    return arr


def axis_conductance(spacing):
    """``prod(spacing) / spacing[k]**2`` per axis, ndarray of shape (dim,), as the product of
    the other axes' spacings over axis k's, with mantissas and exponents taken apart: no
    intermediate product over- or underflows when the result is representable (spacing 1e-120
    in 3-D gives 1e-120, not 1e-360 / 1e-240 = 0)."""
    mantissa, exponent = np.frexp(spacing)
    out = np.empty(len(spacing))
    for k in range(len(spacing)):
        others = np.arange(len(spacing)) != k
        scale = int(exponent[others].sum()) - int(exponent[k])
        with np.errstate(over="ignore", under="ignore"):  # the caller refuses 0 and inf
            out[k] = np.ldexp(np.prod(mantissa[others]) / mantissa[k], scale)
    return out


def cell_box(grid):
    """``(low, high, period)`` of a grid's cells, ndarrays of shape (dim,).

    The cell boxes (one spacing around each node) span ``[low, high]`` per axis,
    ``low = origin - spacing / 2``, ``high = origin + (shape - 1/2) spacing``; on a periodic
    axis ``[low, low + period)`` with ``period = spacing * shape``. The one place these are
    computed (streamlines, their compiled kernel, the plot's seams). ``grid``: a
    :class:`GridGraph` or anything with its ``shape``, ``spacing`` and ``origin``.
    """
    spacing = np.asarray(grid.spacing, dtype=float)
    origin = np.asarray(grid.origin, dtype=float)
    shape = np.asarray(grid.shape, dtype=float)
    return origin - 0.5 * spacing, origin + (shape - 0.5) * spacing, spacing * shape


class GridGraph(Graph):
    """A regular grid of ``prod(shape)`` cells; same interface as :class:`Graph`.

    Parameters
    ----------
    shape : sequence of int
        Cells per axis, at least 1 each (2-D, 3-D or n-D).
    spacing : float or sequence of float, default 1.0
        Cell size per axis. The conductances it gives must be in the range of a
        :class:`Graph`'s (normal floats, total at most 9e307), else ``ValueError``.
    origin : float or sequence of float, default 0.0
        Position of the centre of cell (0, ..., 0).
    periodic : bool or sequence of bool, default False
        Per axis: wrap around (the last cell is connected to the first). A periodic axis needs
        at least 3 cells (with fewer the wrap edge would duplicate an edge or be a self loop).

    Notes
    -----
    ``positions``, ``edges`` and ``conductance`` are materialised on first access only; the
    solvers use the structured description (``shape``, ``axis_conductance``, ``periodic``).
    Edges are ordered axis by axis; within an axis by the C-order index of their first cell,
    the forward neighbour (index + 1 along the axis, wrapped if periodic) being the second.
    """

    def __init__(self, shape, spacing=1.0, origin=0.0, periodic=False):
        try:
            given = np.atleast_1d(np.asarray(shape))
        except ValueError:  # NumPy's "inhomogeneous shape" of a ragged sequence
            raise TypeError(f"shape must be a sequence of ints, got {shape!r}") from None
        # whole floats pass (as for Graph's edges); 5.5 is not truncated to 5
        if given.dtype.kind not in "iuf" or given.ndim != 1 or (
            given.dtype.kind == "f" and not np.all(np.isfinite(given) & (given == np.round(given)))
        ):
            raise TypeError(f"shape must be a sequence of ints, got {shape!r}")
        shape = tuple(int(s) for s in given)
        if len(shape) < 1 or any(s < 1 for s in shape):
            raise ValueError(f"shape must contain positive ints, got {shape}")
        d = len(shape)
        self._shape = shape
        self._spacing = _per_axis(spacing, d, "spacing", "positive")
        self._origin = _per_axis(origin, d, "origin", "finite")
        self._periodic = _per_axis(periodic, d, "periodic", "bool")
        for k in range(d):
            if self._periodic[k] and shape[k] < 3:
                raise ValueError(
                    f"periodic axis {k} needs at least 3 cells, got shape[{k}] = {shape[k]}"
                )
        self._axis_conductance = axis_conductance(self._spacing)
        self._n_nodes = int(np.prod(shape, dtype=object))
        check_conductance_range(
            self._axis_conductance, self.axis_edge_counts(),
            f"spacing {self._spacing.tolist()}: the axis conductances "
            f"{self._axis_conductance.tolist()} (the product of the other axes' spacings over "
            "the axis's own)",
        )
        self._positions = None
        self._edges = None
        self._conductance = None
        self._adjacency = None

    # -- structured description -----------------------------------------------------------
    @property
    def shape(self):
        return self._shape

    @property
    def spacing(self):
        return self._spacing.copy()

    @property
    def origin(self):
        return self._origin.copy()

    @property
    def periodic(self):
        return self._periodic

    @property
    def axis_conductance(self):
        """Conductance of every edge along each axis, ndarray of shape (dim,)."""
        return self._axis_conductance.copy()

    @property
    def n_nodes(self):
        return self._n_nodes

    @property
    def dim(self):
        return len(self._shape)

    def axis_edge_counts(self):
        """Number of edges along each axis (the block sizes of ``edges``)."""
        counts = []
        for k, n_k in enumerate(self._shape):
            per_line = n_k if self._periodic[k] else n_k - 1
            counts.append(self._n_nodes // n_k * per_line)
        return counts

    @property
    def n_edges(self):
        return int(sum(self.axis_edge_counts()))

    def _check_size(self, bytes_per_node, what):
        need = self._n_nodes * bytes_per_node
        if need > available_memory_bytes():
            raise MemoryError(
                f"graph: materialising {what} of a grid of shape {self._shape} needs about "
                f"{need / 2**30:.1f} GiB, more than this machine's memory"
            )

    # -- lazily materialised graph view --------------------------------------------------
    @property
    def positions(self):
        if self._positions is None:
            self._check_size(8 * self.dim * 2, "positions")
            axes = [
                o + h * np.arange(n)
                for o, h, n in zip(self._origin, self._spacing, self._shape, strict=True)
            ]
            mesh = np.meshgrid(*axes, indexing="ij")
            self._positions = np.stack([m.reshape(-1) for m in mesh], axis=1)
        return self._positions

    @property
    def edges(self):
        if self._edges is None:
            self._check_size(16 * self.dim * 2, "edges")
            idx = np.arange(self._n_nodes, dtype=np.int64).reshape(self._shape)
            blocks = []
            for k in range(self.dim):
                if self._periodic[k]:
                    first, second = idx, np.roll(idx, -1, axis=k)
                else:
                    sl_a = [slice(None)] * self.dim
                    sl_b = [slice(None)] * self.dim
                    sl_a[k] = slice(0, -1)
                    sl_b[k] = slice(1, None)
                    first, second = idx[tuple(sl_a)], idx[tuple(sl_b)]
                blocks.append(np.stack([first.reshape(-1), second.reshape(-1)], axis=1))
            self._edges = np.concatenate(blocks, axis=0) if blocks else np.zeros((0, 2), np.int64)
        return self._edges

    @property
    def conductance(self):
        if self._conductance is None:
            counts = self.axis_edge_counts()
            self._conductance = np.repeat(self._axis_conductance, counts)
        return self._conductance

    def adjacency(self, blocked=None):
        blocked = check_blocked(blocked, self.n_nodes, shape=self._shape)
        e, c = self.edges, self.conductance
        keep = ~(blocked[e[:, 0]] | blocked[e[:, 1]])
        e, c = e[keep], c[keep]
        n = self.n_nodes
        rows = np.concatenate([e[:, 0], e[:, 1]])
        cols = np.concatenate([e[:, 1], e[:, 0]])
        return sp.csr_matrix((np.concatenate([c, c]), (rows, cols)), shape=(n, n))

    def _axis_views(self, values, blocked):
        """Per axis: (forward neighbour values, backward neighbour values, conductance masks)."""
        shape = self._shape
        v = np.asarray(values, dtype=float).reshape(shape)
        free = (
            None
            if blocked is None
            else ~check_blocked(blocked, self.n_nodes, shape=shape).reshape(shape)
        )
        for k in range(self.dim):
            fwd = np.ones(shape, dtype=bool)  # an edge (cell, cell + e_k) exists
            if not self._periodic[k]:
                idx = [slice(None)] * self.dim
                idx[k] = -1
                fwd[tuple(idx)] = False
            if free is not None:
                fwd &= free & np.roll(free, -1, axis=k)
            bwd = np.roll(fwd, 1, axis=k)
            yield k, v, fwd, bwd

    def degree(self, blocked=None):
        """Weighted degree per cell (see :meth:`Graph.degree`), computed axis by axis.

        The last result is cached (read-only) with its mask: on-line re-planning asks for the
        same obstacles at every control tick. Compiled (:mod:`planners._degree`).
        """
        mask = check_blocked(blocked, self.n_nodes, shape=self._shape)
        key = mask.tobytes()
        cached = getattr(self, "_degree_cache", None)
        if cached is not None and cached[0] == key:
            return cached[1]
        free = np.ascontiguousarray(~mask.reshape(self._shape))
        out = grid_degree(self._shape, self._axis_conductance, self._periodic, free)
        out.setflags(write=False)
        self._degree_cache = (key, out)
        return out

    def adjacency_matvec(self, values, blocked=None):
        out = np.zeros(self._shape)
        for k, v, fwd, bwd in self._axis_views(values, blocked):
            c = self._axis_conductance[k]
            out += c * (
                np.where(fwd, np.roll(v, -1, axis=k), 0.0)
                + np.where(bwd, np.roll(v, 1, axis=k), 0.0)
            )
        return out.reshape(-1)

    def neighbors(self, i):
        i = _check_node(i, self.n_nodes, "i")
        cell = np.array(np.unravel_index(i, self._shape))
        out = []
        for k in range(self.dim):
            for step in (-1, 1):
                c = cell.copy()
                c[k] += step
                if self._periodic[k]:
                    c[k] %= self._shape[k]
                elif not 0 <= c[k] < self._shape[k]:
                    continue
                out.append(int(np.ravel_multi_index(tuple(c), self._shape)))
        return np.unique(np.array(out, dtype=np.int64))

    def connected_components(self, blocked=None):
        """Connected components of the free cells (see :meth:`Graph.connected_components`).

        Uses ``scipy.ndimage.label`` with the axis-neighbour structure, then merges labels
        across periodic faces.
        """
        blocked = check_blocked(blocked, self.n_nodes, shape=self._shape)
        free = ~blocked.reshape(self._shape)
        structure = ndi.generate_binary_structure(self.dim, 1)
        labels, n_labels = ndi.label(free, structure=structure)
        table = None  # ndimage labels are 1..n_labels; merged across periodic faces: table
        if n_labels and any(self._periodic):
            pairs = []
            for k in range(self.dim):
                if not self._periodic[k]:
                    continue
                first = np.take(labels, 0, axis=k).reshape(-1)
                last = np.take(labels, -1, axis=k).reshape(-1)
                both = (first > 0) & (last > 0)
                pairs.append(np.stack([first[both], last[both]], axis=1))
            pairs = np.concatenate(pairs, axis=0)
            if pairs.size:
                m = n_labels + 1
                g = sp.csr_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
                _, merged = csgraph.connected_components(g, directed=False)
                _, compact = np.unique(merged[1:], return_inverse=True)
                table = np.arange(n_labels + 1, dtype=np.int64)
                table[1:] = compact + 1
                n_labels = int(compact.max()) + 1
        # one n-long int64 array, shifted in place (a gather and a subtraction made two)
        out = labels.reshape(-1).astype(np.int64) if table is None else table[labels.reshape(-1)]
        out -= 1
        return int(n_labels), out

    # -- cells and positions ---------------------------------------------------------------
    def index(self, cell):
        """Flat node index of a cell (shape (dim,)) or cells (shape (k, dim)).

        Periodic axes accept any integer (wrapped); other axes must be in range.
        """
        arr = np.asarray(cell)
        if arr.dtype.kind not in "iu":
            raise TypeError(f"cell must be integers, got dtype {arr.dtype}")
        single = arr.ndim == 1
        arr = np.atleast_2d(arr)
        if arr.ndim != 2 or arr.shape[1] != self.dim:
            raise ValueError(
                f"cell must have shape ({self.dim},) or (k, {self.dim}), got {np.shape(cell)}"
            )
        arr = arr.astype(np.int64).copy()
        for k in range(self.dim):
            if self._periodic[k]:
                arr[:, k] %= self._shape[k]
            elif arr[:, k].min() < 0 or arr[:, k].max() >= self._shape[k]:
                raise ValueError(f"cell: axis {k} index out of range [0, {self._shape[k]})")
        flat = np.ravel_multi_index(tuple(arr.T), self._shape).astype(np.int64)
        return int(flat[0]) if single else flat

    def cell(self, index):
        """Cell (shape (dim,)) of a flat index, or cells (shape (k, dim)) of an index array."""
        arr = np.asarray(index)
        if arr.dtype.kind not in "iu":
            raise TypeError(f"index must be integers, got dtype {arr.dtype}")
        if arr.size and (arr.min() < 0 or arr.max() >= self.n_nodes):
            raise ValueError(f"index must be in [0, {self.n_nodes})")
        cells = np.stack(np.unravel_index(arr.reshape(-1), self._shape), axis=-1).astype(np.int64)
        return cells[0] if arr.ndim == 0 else cells

    def locate(self, points, *, clip=False):
        """Cell whose centre is nearest to each continuous point.

        Parameters
        ----------
        points : array_like of shape (dim,) or (k, dim)
        clip : bool, default False
            Non-periodic axes: clip points outside the grid to the border cell instead of
            raising.

        Returns
        -------
        ndarray of int64, shape (dim,) or (k, dim)
        """
        p = np.asarray(points, dtype=float)
        single = p.ndim == 1
        p = np.atleast_2d(p)
        if p.ndim != 2 or p.shape[1] != self.dim:
            raise ValueError(
                f"points must have shape ({self.dim},) or (k, {self.dim}), got {np.shape(points)}"
            )
        if not np.all(np.isfinite(p)):
            raise ValueError("points must be finite")
        cells = np.rint((p - self._origin) / self._spacing).astype(np.int64)
        for k in range(self.dim):
            n_k = self._shape[k]
            if self._periodic[k]:
                cells[:, k] %= n_k
            elif clip:
                cells[:, k] = np.clip(cells[:, k], 0, n_k - 1)
            elif cells[:, k].min() < 0 or cells[:, k].max() >= n_k:
                raise ValueError(f"points: axis {k} outside the grid (use clip=True to clip)")
        return cells[0] if single else cells

    def coarse_code(self, point, blocked=None):
        """Graded weights of a continuous point on the cells around it (coarse coding).

        The multilinear interpolation weights of the 2^dim cell centres around ``point``
        (periodic axes wrap; outside the grid a non-periodic axis holds its border cell),
        without the ``blocked`` cells, scaled to unit total: what a plant or goal between
        cell centres passes as ``source`` or ``sink``, so that the map and its speed field
        follow the point smoothly instead of jumping from cell to cell. Where no cell is
        blocked, the weighted mean of the cell centres is the point itself.

        Parameters
        ----------
        point : array_like of shape (dim,)
        blocked : array_like of bool, shape (n_nodes,) or the grid's shape, optional

        Returns
        -------
        ndarray of shape (n_nodes,)

        Raises
        ------
        ValueError
            If the point is not finite or has the wrong shape, or every cell around it is
            blocked (the point lies inside an obstacle).
        """
        p = np.asarray(point, dtype=float)
        if p.shape != (self.dim,):
            raise ValueError(f"point must have shape ({self.dim},), got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError(f"point must be finite, got {p.tolist()}")
        u = (p - self._origin) / self._spacing
        low = np.floor(u).astype(np.int64)
        frac = u - low
        axes = []  # per axis: the two cell indices and their weights
        for k in range(self.dim):
            cells = np.array([low[k], low[k] + 1])
            if self._periodic[k]:
                cells %= self._shape[k]
            else:
                cells = np.clip(cells, 0, self._shape[k] - 1)
            axes.append((cells, np.array([1.0 - frac[k], frac[k]])))
        corners = np.stack(np.meshgrid(*[a[0] for a in axes], indexing="ij"), -1)
        weight = np.prod(np.stack(np.meshgrid(*[a[1] for a in axes], indexing="ij"), -1), -1)
        index = np.ravel_multi_index(tuple(corners.reshape(-1, self.dim).T), self._shape)
        weight = weight.reshape(-1)
        if blocked is not None:
            mask = np.asarray(blocked, dtype=bool).reshape(-1)
            if mask.shape != (self.n_nodes,):
                raise ValueError(
                    f"blocked must have {self.n_nodes} entries, got {np.shape(blocked)}"
                )
            weight = np.where(mask[index], 0.0, weight)
        total = weight.sum()
        if not total > 0:
            raise ValueError(
                f"point {p.tolist()} lies inside an obstacle: every cell around it is blocked"
            )
        out = np.zeros(self.n_nodes)
        np.add.at(out, index, weight / total)  # clipped or 2-cell periodic axes repeat cells
        return out

    def __repr__(self):
        return (
            f"GridGraph(shape={self._shape}, spacing={self._spacing.tolist()}, "
            f"periodic={list(self._periodic)})"
        )
