"""The geometry-discretising layer of Fig. 9: online winner-takes-all competitive learning.

Each neuron of the layer has a weight vector (a *node*) in the plant's configuration or state
space. For every sensory sample only the winner (the nearest node) moves toward the sample;
the learning rate decays with the number of samples seen, so the nodes settle on a
problem-dependent discretisation (the Voronoi cells of the nodes partition the space).

Winner search is exact. For low dimension (``dim <= 3``) and many nodes it uses a uniform grid
of cells that is kept up to date as the winner moves (one node moves per sample, so updating
the index costs O(1)); the search visits cells in Chebyshev shells around the sample's cell and
stops as soon as the k-th best distance is below the distance to every unvisited cell, so the
answer equals brute force (ties broken by the lower node index in both). Otherwise it is brute
force.

Dead units (nodes that never win, e.g. initialised in a hole of a non-convex data set) are
re-seeded: every ``n_nodes`` samples the nodes that have not won for ``dead_after`` samples are
listed, and each of them is moved onto the next sample whose quantisation error exceeds the
running mean error (a region that is under-served). A conscience / frequency-sensitive term
would also revive them, but it biases the competition away from the nearest node, which would
break both the exact spatial index and the Voronoi meaning of the winner that the lateral
connections and the occupancy tests rely on.
"""

from __future__ import annotations

import numbers

import numpy as np

from sim._jit import njit

__all__ = ["GeometryLayer", "NotFittedError"]


class NotFittedError(ValueError, AttributeError):
    """Raised when a learned attribute is used before fitting (as in scikit-learn)."""

_INIT_METHODS = ("data", "random")

# Indices into the float parameter vector of the learning kernel.
_P_LR, _P_LR_FINAL, _P_DECAY, _P_DEAD_AFTER, _P_CHECK, _P_EMA_RATE = range(6)


# --------------------------------------------------------------------------------------------
# Spatial index: a uniform grid of cells with doubly linked lists of the nodes in each cell.
# --------------------------------------------------------------------------------------------


def _build_grid(nodes, cells_per_node=0.5):
    """Build the grid index of ``nodes`` (NumPy; O(n)).

    Returns the tuple ``(origin, cell_size, shape, strides, head, nxt, prv, cell_of)`` that the
    kernels take. The cell size aims at ``1 / cells_per_node`` nodes per cell over the bounding
    box of the nodes; samples and nodes outside the box are clamped into the border cells,
    which keeps the search exact (see :func:`_grid_knn`).
    """
    n, dim = nodes.shape
    lo = nodes.min(axis=0)
    hi = nodes.max(axis=0)
    extent = np.maximum(hi - lo, 1e-12)
    # Cells of equal side; degenerate (flat) axes get one cell.
    volume_axes = extent[extent > 1e-9 * extent.max()]
    if volume_axes.size == 0:
        volume_axes = extent[:1]
    n_cells_target = max(1.0, cells_per_node * n)
    cell_size = float(np.prod(volume_axes) / n_cells_target) ** (1.0 / volume_axes.size)
    cell_size = max(cell_size, float(extent.max()) / 4096.0)
    shape = np.maximum(1, np.ceil(extent / cell_size).astype(np.int64))
    strides = np.ones(dim, dtype=np.int64)
    for a in range(dim - 2, -1, -1):
        strides[a] = strides[a + 1] * shape[a + 1]
    n_cells = int(np.prod(shape))
    head = np.full(n_cells, -1, dtype=np.int64)
    nxt = np.full(n, -1, dtype=np.int64)
    prv = np.full(n, -1, dtype=np.int64)
    cell_of = np.empty(n, dtype=np.int64)
    origin = lo.astype(np.float64)
    _grid_insert_all(nodes, origin, cell_size, shape, strides, head, nxt, prv, cell_of)
    return (origin, float(cell_size), shape, strides, head, nxt, prv, cell_of)


def _empty_grid(dim):
    """A grid with no cells: the kernels then search by brute force."""
    z = np.zeros(0, dtype=np.int64)
    return (np.zeros(dim), 1.0, np.ones(dim, dtype=np.int64), np.ones(dim, dtype=np.int64),
            z, z.copy(), z.copy(), z.copy())


@njit
def _cell_index(x, origin, cell_size, shape, strides):
    c = 0
    for a in range(x.shape[0]):
        k = int(np.floor((x[a] - origin[a]) / cell_size))
        if k < 0:
            k = 0
        elif k > shape[a] - 1:
            k = shape[a] - 1
        c += k * strides[a]
    return c


@njit
def _grid_insert_all(nodes, origin, cell_size, shape, strides, head, nxt, prv, cell_of):
    for i in range(nodes.shape[0]):
        c = _cell_index(nodes[i], origin, cell_size, shape, strides)
        cell_of[i] = c
        prv[i] = -1
        nxt[i] = head[c]
        if head[c] >= 0:
            prv[head[c]] = i
        head[c] = i


@njit
def _grid_move(i, x, grid):
    """Keep node ``i`` in the right cell after it moved to ``x``."""
    origin, cell_size, shape, strides, head, nxt, prv, cell_of = grid
    if head.shape[0] == 0:
        return
    c = _cell_index(x, origin, cell_size, shape, strides)
    old = cell_of[i]
    if c == old:
        return
    # unlink from the old cell
    if prv[i] >= 0:
        nxt[prv[i]] = nxt[i]
    else:
        head[old] = nxt[i]
    if nxt[i] >= 0:
        prv[nxt[i]] = prv[i]
    # link at the head of the new cell
    prv[i] = -1
    nxt[i] = head[c]
    if head[c] >= 0:
        prv[head[c]] = i
    head[c] = i
    cell_of[i] = c


@njit
def _insert_best(j, d2, k, best_idx, best_d2):
    """Insert candidate ``j`` into the sorted k-best lists (ties: lower index first)."""
    last = k - 1
    if d2 > best_d2[last] or (d2 == best_d2[last] and j >= best_idx[last]):
        return
    p = last
    while p > 0 and (d2 < best_d2[p - 1] or (d2 == best_d2[p - 1] and j < best_idx[p - 1])):
        best_d2[p] = best_d2[p - 1]
        best_idx[p] = best_idx[p - 1]
        p -= 1
    best_d2[p] = d2
    best_idx[p] = j


@njit
def _sqdist(x, nodes, j):
    s = 0.0
    for a in range(x.shape[0]):
        diff = x[a] - nodes[j, a]
        s += diff * diff
    return s


@njit
def _knn_one(x, nodes, grid, k, best_idx, best_d2, offset, center):
    """Exact k nearest nodes of ``x`` (sorted by distance, then index).

    ``offset`` and ``center`` are int64 scratch of shape (dim,). Trusts its input:
    ``1 <= k <= n_nodes``.
    """
    origin, cell_size, shape, strides, head, nxt, prv, cell_of = grid
    n, dim = nodes.shape
    for p in range(k):
        best_idx[p] = -1
        best_d2[p] = np.inf
    if head.shape[0] == 0:
        for j in range(n):
            _insert_best(j, _sqdist(x, nodes, j), k, best_idx, best_d2)
        return
    # the (clamped) cell of x, per axis
    max_r = 0
    for a in range(dim):
        c = int(np.floor((x[a] - origin[a]) / cell_size))
        if c < 0:
            c = 0
        elif c > shape[a] - 1:
            c = shape[a] - 1
        center[a] = c
        far = max(c, shape[a] - 1 - c)
        if far > max_r:
            max_r = far
    r = 0
    while True:
        # visit every cell of the Chebyshev shell of radius r (odometer over [-r, r]^dim)
        for a in range(dim):
            offset[a] = -r
        while True:
            on_shell = False
            inside = True
            cell = 0
            for a in range(dim):
                o = offset[a]
                if o == r or o == -r:
                    on_shell = True
                ca = center[a] + o
                if ca < 0 or ca > shape[a] - 1:
                    inside = False
                    break
                cell += ca * strides[a]
            if inside and on_shell:
                j = head[cell]
                while j >= 0:
                    _insert_best(j, _sqdist(x, nodes, j), k, best_idx, best_d2)
                    j = nxt[j]
            # advance the odometer
            a = dim - 1
            while a >= 0:
                offset[a] += 1
                if offset[a] <= r:
                    break
                offset[a] = -r
                a -= 1
            if a < 0:
                break
        if r >= max_r:
            return
        # Lower bound on the distance from x to any node in a cell of shell > r. Cells strictly
        # between the x's cell and a far cell are interior cells of the grid (never clamped),
        # so the bound holds for clamped samples and nodes too.
        bound = np.inf
        for a in range(dim):
            c = center[a]
            if c - r - 1 >= 0:
                gap = x[a] - (origin[a] + (c - r) * cell_size)
                if gap < bound:
                    bound = gap
            if c + r + 1 <= shape[a] - 1:
                gap = (origin[a] + (c + r + 1) * cell_size) - x[a]
                if gap < bound:
                    bound = gap
        if bound > 0.0 and best_d2[k - 1] < bound * bound:
            return
        r += 1


@njit
def _knn_batch(X, nodes, grid, k, out_idx, out_d2):
    """Exact k nearest nodes for each row of ``X``; writes (N, k) indices and squared distances."""
    offset = np.empty(X.shape[1], dtype=np.int64)
    center = np.empty(X.shape[1], dtype=np.int64)
    for t in range(X.shape[0]):
        _knn_one(X[t], nodes, grid, k, out_idx[t], out_d2[t], offset, center)


# --------------------------------------------------------------------------------------------
# The learning kernel and its NumPy twin.
# --------------------------------------------------------------------------------------------


@njit
def _learning_rate(t, params):
    lr0 = params[_P_LR]
    frac = t / params[_P_DECAY]
    if frac > 1.0:
        frac = 1.0
    return lr0 * (params[_P_LR_FINAL] / lr0) ** frac


@njit
def _wta_kernel(X, nodes, win_counts, last_win, state, params, grid, winners, runners, reseeded,
                dead):
    """Online winner-takes-all learning over the rows of ``X`` (in order).

    Parameters (all trusted, preallocated)
    ----------
    X : (N, dim) float64 samples.
    nodes : (n, dim) float64, updated in place.
    win_counts, last_win : (n,) int64, updated in place.
    state : (4,) float64 ``[n_samples_seen, error_ema, next_check, n_dead]``, updated in place.
    params : float64 vector indexed by the ``_P_*`` constants.
    grid : spatial index tuple (empty arrays = brute force), updated in place.
    winners, runners : (N,) int64 outputs: winner and runner-up of each sample *before* the
        winner moved (what competitive Hebbian learning of lateral connections needs).
    reseeded : (N,) int64 output: the node re-seeded onto sample t, or -1.
    dead : (n,) int64 scratch/state: the queue of dead units, ``state[3]`` long.
    """
    n, dim = nodes.shape
    k = 2 if n >= 2 else 1
    best_idx = np.empty(2, dtype=np.int64)
    best_d2 = np.empty(2)
    offset = np.empty(dim, dtype=np.int64)
    center = np.empty(dim, dtype=np.int64)
    ema_rate = params[_P_EMA_RATE]
    for s in range(X.shape[0]):
        x = X[s]
        t = state[0]
        _knn_one(x, nodes, grid, k, best_idx, best_d2, offset, center)
        w = best_idx[0]
        winners[s] = w
        runners[s] = best_idx[1] if k == 2 else -1
        reseeded[s] = -1
        err = best_d2[0]
        j = -1
        if state[3] > 0 and err > state[1]:
            # an under-served sample: move the longest-dead unit onto it (skipping queued
            # units that have won since they were queued)
            limit = np.int64(params[_P_DEAD_AFTER])
            while state[3] > 0 and j < 0:
                n_dead = int(state[3])
                cand = dead[0]
                for p in range(n_dead - 1):
                    dead[p] = dead[p + 1]
                dead[n_dead - 1] = -1
                state[3] = n_dead - 1
                if np.int64(t) - last_win[cand] > limit:
                    j = cand
        if j >= 0:
            for a in range(dim):
                nodes[j, a] = x[a]
            _grid_move(j, x, grid)
            last_win[j] = np.int64(t)
            reseeded[s] = j
        else:
            eta = _learning_rate(t, params)
            for a in range(dim):
                nodes[w, a] += eta * (x[a] - nodes[w, a])
            _grid_move(w, nodes[w], grid)
            win_counts[w] += 1
            last_win[w] = np.int64(t)
        # running mean of the squared quantisation error (first sample initialises it)
        if t == 0.0:
            state[1] = err
        else:
            state[1] += ema_rate * (err - state[1])
        state[0] = t + 1.0
        if state[0] >= state[2]:
            state[2] += params[_P_CHECK]
            m = 0
            now = np.int64(state[0])
            limit = np.int64(params[_P_DEAD_AFTER])
            # oldest first, so the longest-dead unit is revived first
            order = np.argsort(last_win, kind="mergesort")
            for p in range(n):
                q = order[p]
                if now - last_win[q] > limit:
                    dead[m] = q
                    m += 1
                else:
                    break
            for p in range(m, n):
                dead[p] = -1
            state[3] = m


def _wta_numpy(X, nodes, win_counts, last_win, state, params, dead):
    """Slow, obvious NumPy twin of :func:`_wta_kernel` (brute-force winner search).

    Returns ``(nodes, win_counts, last_win, state, dead, winners, runners, reseeded)`` as new
    arrays; the tests compare it with the kernel.
    """
    nodes = nodes.copy()
    win_counts = win_counts.copy()
    last_win = last_win.copy()
    state = state.copy()
    n = nodes.shape[0]
    queue = [int(j) for j in dead[: int(state[3])]]
    winners = np.empty(len(X), dtype=np.int64)
    runners = np.empty(len(X), dtype=np.int64)
    reseeded = np.full(len(X), -1, dtype=np.int64)
    limit = int(params[_P_DEAD_AFTER])
    for s, x in enumerate(X):
        t = state[0]
        d2 = ((x - nodes) ** 2).sum(axis=1)
        order = np.lexsort((np.arange(n), d2))
        w = order[0]
        winners[s] = w
        runners[s] = order[1] if n >= 2 else -1
        err = d2[w]
        j = -1
        if queue and err > state[1]:
            while queue and j < 0:
                cand = queue.pop(0)
                if int(t) - last_win[cand] > limit:
                    j = cand
        if j >= 0:
            nodes[j] = x
            last_win[j] = int(t)
            reseeded[s] = j
        else:
            lr0 = params[_P_LR]
            eta = lr0 * (params[_P_LR_FINAL] / lr0) ** min(t / params[_P_DECAY], 1.0)
            nodes[w] += eta * (x - nodes[w])
            win_counts[w] += 1
            last_win[w] = int(t)
        state[1] = err if t == 0.0 else state[1] + params[_P_EMA_RATE] * (err - state[1])
        state[0] = t + 1.0
        if state[0] >= state[2]:
            state[2] += params[_P_CHECK]
            now = int(state[0])
            by_age = np.argsort(last_win, kind="mergesort")
            queue = [int(q) for q in by_age if now - last_win[q] > limit]
        state[3] = len(queue)
    dead_out = np.full(n, -1, dtype=np.int64)
    dead_out[: len(queue)] = queue
    return nodes, win_counts, last_win, state, dead_out, winners, runners, reseeded


# --------------------------------------------------------------------------------------------
# Input validation shared by the pda_net front doors.
# --------------------------------------------------------------------------------------------


def _check_points(X, name="X", dim=None, allow_1d=False):
    """Return ``X`` as a C-contiguous float64 (N, dim) array or raise a clear error."""
    if isinstance(X, (str, bytes)) or X is None:
        raise TypeError(f"{name} must be an array of numbers, got {type(X).__name__}")
    arr = np.asarray(X)
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number)
                                   or arr.dtype == np.bool_):
        raise TypeError(f"{name} must be numeric, got dtype {arr.dtype}")
    if np.iscomplexobj(arr):
        raise TypeError(f"{name} must be real, got complex dtype {arr.dtype}")
    if arr.ndim == 1 and allow_1d:
        arr = arr[None, :]
    if arr.ndim != 2:
        raise ValueError(f"{name} must be 2-D of shape (n_samples, dim), got shape {arr.shape}")
    if arr.shape[1] == 0:
        raise ValueError(f"{name} must have at least one feature, got shape {arr.shape}")
    if dim is not None and arr.shape[1] != dim:
        raise ValueError(f"{name} has {arr.shape[1]} features but the layer was fitted with {dim}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return arr


def _check_positive_int(value, name, minimum=1):
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer, got {type(value).__name__}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def _check_positive_float(value, name, allow_zero=False):
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    value = float(value)
    if not np.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise ValueError(f"{name} must be {'>= 0' if allow_zero else '> 0'} and finite, "
                         f"got {value}")
    return value


class GeometryLayer:
    """Geometry-discretising layer: online winner-takes-all competitive learning.

    Parameters
    ----------
    n_nodes : int, default 100
        Number of neurons (discretisation points).
    learning_rate : float, default 0.5
        Initial learning rate ε_i of the winner, in (0, 1].
    final_learning_rate : float, default 0.01
        Learning rate ε_f reached after ``decay_samples`` samples and kept afterwards (so the
        layer keeps adapting on-line). The schedule is ε(t) = ε_i (ε_f/ε_i)^min(t/T, 1).
    decay_samples : int or None, default None
        T in the schedule; None means ``50 * n_nodes`` (about 50 wins per node).
    init : {"data", "random"} or ndarray of shape (n_nodes, dim), default "data"
        "data": distinct samples of the first batch (with replacement if it is too small);
        "random": uniform in the bounding box of the first batch.
    dead_after : int or None, default None
        A node that has not won for this many samples is dead and gets re-seeded onto an
        under-served sample; None means ``20 * n_nodes`` (a node with an average share of the
        data wins about 20 times in that window, so a live node is mistaken for dead with
        probability about e⁻²⁰).
    search : {"auto", "grid", "brute"}, default "auto"
        Winner search. "grid" keeps a uniform grid index (exact; good for dim <= 3); "auto"
        uses it when dim <= 3 and n_nodes >= 16.
    random_state : int, numpy.random.Generator or None
        Seeds the initialisation and the shuffling in :meth:`fit`.

    Attributes
    ----------
    nodes_ : ndarray of shape (n_nodes, dim)
        The weight vectors (discretisation points).
    win_counts_ : ndarray of shape (n_nodes,), int64
        How often each node won (re-seeding moves do not count).
    last_win_ : ndarray of shape (n_nodes,), int64
        Index of the sample at which each node last won (or was re-seeded / initialised).
    n_samples_seen_ : int
        Samples used for learning so far.
    n_features_in_ : int
        Dimension fixed by the first :meth:`partial_fit`.
    n_reseeded_ : int
        Dead units re-seeded so far.
    """

    #: Names of the learned state, in the order a saved model should store them.
    learned_attributes = ("nodes_", "win_counts_", "last_win_", "state_", "dead_queue_")

    def __init__(self, n_nodes=100, *, learning_rate=0.5, final_learning_rate=0.01,
                 decay_samples=None, init="data", dead_after=None, search="auto",
                 random_state=None):
        self.n_nodes = n_nodes
        self.learning_rate = learning_rate
        self.final_learning_rate = final_learning_rate
        self.decay_samples = decay_samples
        self.init = init
        self.dead_after = dead_after
        self.search = search
        self.random_state = random_state

    # ---------------------------------------------------------------- validation / set-up
    def _validate_params(self):
        n = _check_positive_int(self.n_nodes, "n_nodes")
        lr = _check_positive_float(self.learning_rate, "learning_rate")
        lr_final = _check_positive_float(self.final_learning_rate, "final_learning_rate")
        if lr > 1.0:
            raise ValueError(f"learning_rate must be in (0, 1], got {lr}")
        if lr_final > lr:
            raise ValueError(f"final_learning_rate ({lr_final}) must not exceed "
                             f"learning_rate ({lr})")
        decay = (50 * n if self.decay_samples is None
                 else _check_positive_int(self.decay_samples, "decay_samples"))
        dead_after = (20 * n if self.dead_after is None
                      else _check_positive_int(self.dead_after, "dead_after"))
        if self.search not in ("auto", "grid", "brute"):
            raise ValueError(f"search must be 'auto', 'grid' or 'brute', got {self.search!r}")
        if isinstance(self.init, str):
            if self.init not in _INIT_METHODS:
                raise ValueError(f"init must be one of {_INIT_METHODS} or an array, "
                                 f"got {self.init!r}")
        return np.array([lr, lr_final, float(decay), float(dead_after), float(n),
                         1.0 / n], dtype=np.float64)

    def _rng(self):
        if isinstance(self.random_state, np.random.Generator):
            return self.random_state
        if self.random_state is None:
            return np.random.default_rng()
        if isinstance(self.random_state, bool) or not isinstance(self.random_state,
                                                                 numbers.Integral):
            raise TypeError("random_state must be an int, a numpy Generator or None, got "
                            f"{type(self.random_state).__name__}")
        # seeded by (seed, samples seen): reproducible, also after resuming from a checkpoint
        return np.random.default_rng([int(self.random_state), int(getattr(
            self, "n_samples_seen_", 0))])

    def _initialise(self, X, params):
        n = int(params[4])
        dim = X.shape[1]
        if isinstance(self.init, str):
            rng = self._rng()
            if self.init == "data":
                replace = len(X) < n
                nodes = X[np.sort(rng.choice(len(X), size=n, replace=replace))].copy()
            else:
                lo, hi = X.min(axis=0), X.max(axis=0)
                nodes = lo + (hi - lo) * rng.random((n, dim))
        else:
            nodes = _check_points(self.init, "init")
            if nodes.shape != (n, dim):
                raise ValueError(f"init array must have shape (n_nodes, dim) = {(n, dim)}, "
                                 f"got {nodes.shape}")
            nodes = nodes.copy()
        self.nodes_ = np.ascontiguousarray(nodes, dtype=np.float64)
        self.n_features_in_ = dim
        self.win_counts_ = np.zeros(n, dtype=np.int64)
        self.last_win_ = np.zeros(n, dtype=np.int64)
        # [n_samples_seen, error EMA, next dead-unit check, length of the dead queue]
        self.state_ = np.array([0.0, 0.0, float(n), 0.0])
        self.dead_queue_ = np.full(n, -1, dtype=np.int64)
        self._grid = None

    def _use_grid(self):
        if self.search == "grid":
            return True
        if self.search == "brute":
            return False
        # measured: the grid beats brute force from a few dozen nodes on (dim <= 3)
        return self.n_features_in_ <= 3 and self.nodes_.shape[0] >= 16

    def _index(self):
        """The spatial index of the current nodes (built lazily; exact, so results do not
        depend on when it is rebuilt)."""
        if not self._use_grid():
            return _empty_grid(self.n_features_in_)
        grid = getattr(self, "_grid", None)
        if (grid is None or getattr(self, "_grid_nodes", None) is not self.nodes_
                or grid[7].shape[0] != self.nodes_.shape[0] or self._grid_is_stale(grid)):
            self.nodes_ = np.ascontiguousarray(self.nodes_, dtype=np.float64)
            grid = _build_grid(self.nodes_)
            self._grid = grid
            self._grid_nodes = self.nodes_
        return grid

    def _grid_is_stale(self, grid):
        """Rebuild when the nodes spread well beyond, or shrank well inside, the box the grid
        was built for: the search stays exact either way (clamped border cells), but crowded
        cells make it slow. O(n), cheap next to a batch."""
        origin, cell_size, shape = grid[0], grid[1], grid[2]
        extent = np.maximum(shape * cell_size, 1e-300)
        lo, hi = self.nodes_.min(axis=0), self.nodes_.max(axis=0)
        grown = np.any(lo < origin - 0.5 * extent) or np.any(hi > origin + 1.5 * extent)
        shrunk = np.all(hi - lo < 0.25 * extent)
        return bool(grown or shrunk)

    def _check_fitted(self):
        if not hasattr(self, "nodes_"):
            raise NotFittedError("GeometryLayer is not fitted yet: call partial_fit or fit first")

    # ---------------------------------------------------------------- learning
    def partial_fit(self, X, lateral=None):
        """Learn from the samples ``X`` once, in order.

        Parameters
        ----------
        X : array-like of shape (n_samples, dim)
            Sensory samples. The first call fixes ``dim`` and initialises the nodes.
        lateral : LateralConnections, optional
            If given, it learns concurrently from the same competitions (winner and runner-up
            of each sample before the winner moves): Martinetz and Schulten's topology
            representing network. ``lateral.partial_fit(self.nodes_, X)`` afterwards would
            instead learn on the frozen nodes.

        Returns
        -------
        self
        """
        params = self._validate_params()
        first = not hasattr(self, "nodes_")
        X = _check_points(X, "X", dim=None if first else self.n_features_in_)
        if len(X) == 0:
            raise ValueError("X must contain at least one sample")
        if first:
            self._initialise(X, params)
        elif self.nodes_.shape[0] != int(params[4]):
            raise ValueError(f"n_nodes was changed to {self.n_nodes} after fitting "
                             f"{self.nodes_.shape[0]} nodes")
        winners = np.empty(len(X), dtype=np.int64)
        runners = np.empty(len(X), dtype=np.int64)
        reseeded = np.empty(len(X), dtype=np.int64)
        _wta_kernel(X, self.nodes_, self.win_counts_, self.last_win_, self.state_, params,
                    self._index(), winners, runners, reseeded, self.dead_queue_)
        if lateral is not None:
            lateral._learn_pairs(self.nodes_.shape[0], self.n_features_in_, winners, runners,
                                 reseeded)
        return self

    def fit(self, X, n_epochs=1, lateral=None, progress=False):
        """Learn from ``X`` for ``n_epochs`` passes, each in a fresh random order.

        Parameters
        ----------
        X : array-like of shape (n_samples, dim)
        n_epochs : int, default 1
        lateral : LateralConnections, optional
            Learned concurrently, see :meth:`partial_fit`.
        progress : bool, default False
            Show a tqdm bar over the epochs (only on a terminal).

        Returns
        -------
        self
        """
        n_epochs = _check_positive_int(n_epochs, "n_epochs")
        X = _check_points(X, "X", dim=getattr(self, "n_features_in_", None))
        epochs = range(n_epochs)
        if progress:
            import sys

            from tqdm import tqdm

            epochs = tqdm(epochs, desc="geometry", disable=not sys.stderr.isatty())
        for _ in epochs:
            order = self._rng().permutation(len(X))
            self.partial_fit(X[order], lateral=lateral)
        return self

    @property
    def n_samples_seen_(self):
        self._check_fitted()
        return int(self.state_[0])

    @property
    def n_reseeded_(self):
        self._check_fitted()
        return int(self.n_samples_seen_ - self.win_counts_.sum())

    # ---------------------------------------------------------------- queries
    def nearest(self, X, k=1):
        """The ``k`` nearest nodes of each sample.

        Parameters
        ----------
        X : array-like of shape (n_samples, dim) or (dim,)
        k : int, default 1

        Returns
        -------
        indices : ndarray of shape (n_samples, k), int64
            Sorted by distance (ties: lower index first).
        distances : ndarray of shape (n_samples, k)
            Euclidean distances.
        """
        self._check_fitted()
        X = _check_points(X, "X", dim=self.n_features_in_, allow_1d=True)
        k = _check_positive_int(k, "k")
        if k > self.nodes_.shape[0]:
            raise ValueError(f"k must be <= n_nodes = {self.nodes_.shape[0]}, got {k}")
        idx = np.empty((len(X), k), dtype=np.int64)
        d2 = np.empty((len(X), k))
        _knn_batch(X, self.nodes_, self._index(), k, idx, d2)
        return idx, np.sqrt(d2)

    def predict(self, X):
        """Winner (nearest node) of each sample, ndarray of shape (n_samples,), int64."""
        return self.nearest(X, 1)[0][:, 0]

    def quantization_error(self, X):
        """Mean Euclidean distance from each sample to its winner (float)."""
        return float(self.nearest(X, 1)[1][:, 0].mean())

    def coverage(self, X):
        """Fraction of nodes that win at least one sample of ``X`` (float in [0, 1])."""
        winners = self.predict(X)
        return float(np.unique(winners).size / self.nodes_.shape[0])

    def soft_assign(self, X, k=4, width=None):
        """Coarse coding of each sample over its ``k`` nearest nodes, smooth in ``X``.

        The weight of the i-th nearest node vanishes at the distance d_{k+1} of the (k+1)-th
        nearest node, so a node enters and leaves the code with zero weight and the weights
        are continuous in ``X`` (where d_1 < d_{k+1}):

        * ``width=None``:  w_i ∝ d_{k+1}² − d_i²;
        * ``width=σ``:     w_i ∝ exp(−d_i²/2σ²) − exp(−d_{k+1}²/2σ²).

        With ``k == n_nodes`` there is no (k+1)-th node: Gaussian weights (σ = ``width``, or
        the mean distance to the k nodes) are used. ``k=1`` is the hard winner.

        Parameters
        ----------
        X : array-like of shape (n_samples, dim) or (dim,)
        k : int, default 4
        width : float or None

        Returns
        -------
        indices : ndarray of shape (n_samples, k), int64
        weights : ndarray of shape (n_samples, k)
            Non-negative, each row sums to 1.
        """
        self._check_fitted()
        k = _check_positive_int(k, "k")
        if width is not None:
            width = _check_positive_float(width, "width")
        n = self.nodes_.shape[0]
        if k > n:
            raise ValueError(f"k must be <= n_nodes = {n}, got {k}")
        idx, dist = self.nearest(X, min(k + 1, n))
        return idx[:, :k], _coarse_weights(dist, k, width)


def _coarse_weights(dist, k, width):
    """Coarse-coding weights from sorted distances (N, k or k+1); see ``soft_assign``."""
    d2 = dist**2
    if dist.shape[1] > k:
        if width is None:
            w = d2[:, k:k + 1] - d2[:, :k]
        else:
            g = np.exp(-d2 / (2.0 * width**2))
            w = g[:, :k] - g[:, k:k + 1]
    else:
        sigma = width if width is not None else np.maximum(dist.mean(axis=1, keepdims=True),
                                                           1e-300)
        w = np.exp(-d2[:, :k] / (2.0 * sigma**2))
    w = np.maximum(w, 0.0)
    total = w.sum(axis=1, keepdims=True)
    degenerate = total[:, 0] <= 0.0
    if np.any(degenerate):
        # all k+1 nodes equidistant (or underflow): share equally among the nearest k
        w[degenerate] = 1.0
        total = w.sum(axis=1, keepdims=True)
    return w / total
