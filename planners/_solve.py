"""The equilibrium activity map: front door, problem assembly and the solver registry.

Spreading (Section 4): unit inflow at the plant, unit outflow at the goal, diffusion along the
lateral connections, obstacles blocking it. At equilibrium ``L a = s`` with ``s = inflow -
outflow``. With ``L = D - W`` positive semi-definite the activity is highest at the plant and
lowest at the goal, so following its descent leads from the plant to the goal.

Boundary conditions at obstacles
--------------------------------
``"neumann"`` (the paper): edges to obstacle nodes are removed, no activity crosses them. The
operator is singular (a constant per component); the map is fixed by grounding (see the
solvers) and then shifted so that its minimum on each reached component is 0. Away from the
plant and goal the field is harmonic with zero normal derivative at walls: its level lines
meet walls at right angles, so descent paths run *along* walls and round corners tightly
(they hug obstacles, like a shortest path but smoother).

``"dirichlet"`` (harmonic-function planning, Connolly, Burns & Weiss 1990): obstacle nodes
are clamped to the high value 1, goal nodes to 0, and the field is harmonic in between. The
operator is non-singular. Walls are level lines at the top value, so the descent is pushed
*away* from walls and keeps clearance (a safer, longer path); far from walls the field becomes
very flat, the known weakness of that method (with no obstacle touching free space it is
identically 0 and gives no direction: block the border of a grid to avoid that). The plant
only selects the component (reachability): a unit inflow at the plant cannot be added to
this variant, because the activity it raises around the plant exceeds the wall value and
the walls would then drain it (the descent would run into the nearest wall). Only blocked
nodes are walls: the border of a grid is Neumann unless you block it.

Inflow everywhere (beyond the paper)
------------------------------------
``source="free"`` (or the mask ``~blocked``: equal weights on every free node) spreads the
unit inflow over all of free space, with the unit outflow at the goal. The map then no
longer depends on where the plant is, so a plant move needs no re-plan, only an obstacle or
goal move does, and by the discrete minimum principle every free node other than the goal
has a strictly lower neighbour: ``(L a)_i = s_i > 0`` makes ``a_i`` exceed the
conductance-weighted mean of its neighbours by ``s_i / d_i``. The descent from *any* free
node reaches the goal, with no plateaus (a dead-end pocket drains its own inflow towards the
way out), and by superposition the map is the mean of the point-source maps of all free
nodes, up to a constant. The plant-centred map, near a wall, senses its own source's image
there: in the arm's 3-D configuration space that image can outweigh the way to the goal (see
``demos/arm_cspace_replanning.py``, where this variant reaches the goal and the plant-centred
one does not).
"""

import time

import numpy as np

from ._buffers import POOL
from ._cg_vectors import SEGMENT, segment_bands, segment_count
from ._graph import Graph, check_blocked, check_real
from ._grid import GridGraph, available_memory_bytes
from ._jit import njit
from ._refresh import box_degree
from ._result import ActivityResult
from ._solver_base import ActivitySolver, Operator
from ._solver_direct import DirectSolver
from ._sources import free_source_info, node_weights, resolve_free
from ._threads import run_bands

__all__ = ["solve_activity", "SOLVERS", "register_solver", "Problem", "FreeSpace"]

#: name -> solver class. ``method`` also accepts an :class:`ActivitySolver` subclass.
SOLVERS = {"direct": DirectSolver}

BOUNDARIES = ("neumann", "dirichlet")
DIRICHLET_HIGH = 1.0


def register_solver(cls):
    """Add an :class:`ActivitySolver` subclass to :data:`SOLVERS` under ``cls.name``."""
    SOLVERS[cls.name] = cls
    return cls


def _auto_method(graph):
    if (
        isinstance(graph, GridGraph)
        and "multigrid" in SOLVERS
        and SOLVERS["multigrid"].supports(graph)
    ):
        return SOLVERS["multigrid"]
    if graph.n_nodes > 20_000 and "amg" in SOLVERS:
        return SOLVERS["amg"]
    return SOLVERS["direct"]


def resolve_method(method, graph):
    """Solver class for ``method`` (a registered name, ``"auto"`` or a subclass)."""
    if isinstance(method, type) and issubclass(method, ActivitySolver):
        cls = method
    elif isinstance(method, str):
        if method == "auto":
            return _auto_method(graph)
        if method not in SOLVERS:
            raise ValueError(f"method must be 'auto' or one of {sorted(SOLVERS)}, got {method!r}")
        cls = SOLVERS[method]
    else:
        raise TypeError(f"method must be a name or an ActivitySolver subclass, got {method!r}")
    if not cls.supports(graph):
        raise ValueError(f"method {cls.name!r} does not support {type(graph).__name__} {graph!r}")
    return cls


def check_graph(graph):
    if not isinstance(graph, Graph):
        raise TypeError(f"graph must be a Graph or GridGraph, got {type(graph).__name__}")
    if isinstance(graph, GridGraph):
        # working set of the grid solvers: ~ (dim + 12) float arrays plus the hierarchy
        need = graph.n_nodes * (8 * (graph.dim + 12) * 1.5 + 16)
        if need > available_memory_bytes():
            raise MemoryError(
                f"graph: a grid of shape {graph.shape} needs about {need / 2**30:.1f} GiB to "
                "solve, more than this machine's memory"
            )
    return graph


class FreeSpace:
    """The obstacle-dependent parts of planning problems over one fixed obstacle mask.

    On-line re-planning moves the plant and the goal far more often than the obstacles. The
    connected components of free space, the reached region of the components that hold both
    plant and goal, and the :class:`Operator` over it depend on the mask (and on *which*
    components are live, and with Dirichlet walls on the clamped goal nodes), not on the
    plant's and goal's weights; a :class:`Problem` built with ``space=`` takes them from here
    while they stay the same instead of recomputing them. The owner must make a new
    ``FreeSpace`` whenever the mask changes (this class never looks at the mask again).

    Parameters
    ----------
    graph : Graph or GridGraph
    blocked : ndarray of bool, shape (n_nodes,)
        The obstacle mask; must not be modified afterwards.
    components : tuple (n_comp, labels), optional
        ``graph.connected_components(blocked)`` if already known.
    previous : tuple (FreeSpace, box), optional
        The free space of the last mask on the same grid and the box (a tuple of slices;
        None: the same mask) outside which the two masks and labels agree, as
        :func:`~planners._incremental.patch_components` gives them. The first problem then
        patches that space's reached region and operator diagonal in the box instead of
        computing them over the grid (1024^2: ~0.7 and ~1.7 ms), bit for bit the same.
    """

    def __init__(self, graph, blocked, components=None, previous=None):
        self.graph = graph
        self.blocked = blocked
        if components is None:
            components = graph.connected_components(blocked)
        self.n_comp, self.labels = components
        # one entry each (the last live set / operator / source): every entry holds n-long
        # arrays
        self._reach = None  # (live key, reached, _ProblemLabels)
        self._setup = None  # (setup key, Operator, Dirichlet rhs or None)
        self._source = None  # (source weights, their nodes, _SourcePart)
        # (box, the last space's _reach, its _setup), until the first problem used them
        self._patch = None
        if previous is not None and isinstance(graph, GridGraph):
            old, box = previous
            self._patch = (box, old._reach, old._setup)

    def patched_reached(self, live_key, live_id):
        """The reached region of the one live component ``live_id`` from the last space's,
        where it had the same live set, else None."""
        if self._patch is None or self._patch[1] is None or self._patch[1][0] != live_key:
            return None
        box, (_, old, _) = self._patch[0], self._patch[1]
        if box is None:
            return old  # the same mask: the same region (read-only, shared)
        reached = POOL.empty(old.shape, bool)
        np.copyto(reached, old)
        shape = tuple(self.graph.shape)
        reached.reshape(shape)[box] = self.labels.reshape(shape)[box] == live_id
        return reached

    def patched_degree(self, setup_key, reached):
        """The Neumann operator's diagonal (the degree over ``reached``) from the last
        space's operator, where it had the same set-up key, else None. The cells whose
        degree can change are those of the box grown by one; a box that would grow across
        a periodic seam is not patched."""
        if self._patch is None or self._patch[2] is None or self._patch[2][0] != setup_key:
            return None
        box, old = self._patch[0], self._patch[2][1].diagonal
        if box is None:
            return old
        shape = tuple(self.graph.shape)
        for axis, n in enumerate(shape):
            if self.graph.periodic[axis] and (box[axis].start == 0 or box[axis].stop == n):
                return None
        lo = np.array([max(b.start - 1, 0) for b in box])
        hi = np.array([min(b.stop + 1, n) for b, n in zip(box, shape, strict=True)])
        diagonal = POOL.empty(old.shape)
        np.copyto(diagonal, old)
        grown = tuple(slice(int(a), int(b)) for a, b in zip(lo, hi, strict=True))
        diagonal.reshape(shape)[grown] = box_degree(self.graph, reached, lo, hi)
        return diagonal


class _SourcePart:
    """What a problem computes from the plant's weights alone, given the free space's labels
    (``labels``, ``mass``: the weights' components and their mass per component) and, per set
    of live components (``live_key``), the kept weights, the source array and the inflow per
    live component (``live``).

    A re-planner keeps one per free space and plant: with the inflow everywhere
    (``source="free"``) the plant's weights cover every free node, and recomputing these
    n-long gathers and scatters at every goal move took 23 of 32 ms of an update on the
    1024^2 serpentine.
    """

    def __init__(self, labels, source_w, src_idx, n_comp, kept):
        self.kept = kept  # shared by the problems of one free space and plant
        self.labels = labels[src_idx]
        self.mass = weighted_counts(self.labels, source_w, src_idx, n_comp)
        # ((live key, own weights), keep_src, w_src, source, inflow)
        self.live = None


@njit
def weighted_counts(labels, weights, nodes, n):
    """``np.bincount(labels, weights=weights[nodes], minlength=n)`` without the gathered
    weights or widened labels, the same sums in the same order (bit for bit): with the
    inflow everywhere 840 000 nodes, 6 against ~1 ms."""
    out = np.zeros(n)
    for k in range(labels.size):
        out[labels[k]] += weights[nodes[k]]
    return out


@njit
def live_inflow(new_of, src_lab, keep_src, w_src, n_live):
    """``np.bincount(new_of[src_lab[keep_src]], weights=w_src, minlength=n_live)``: the
    inflow per live component, the same sums in the same order, without the gathers."""
    out = np.zeros(n_live)
    k = 0
    for i in range(src_lab.size):
        if keep_src[i]:
            out[new_of[src_lab[i]]] += w_src[k]
            k += 1
    return out


def _shared(a):
    """``a`` made read-only: the array is handed to several problems and results."""
    a.setflags(write=False)
    return a


class _ProblemLabels:
    """The component labels of a problem (live components renumbered ``0..k-1``, ``-1``
    elsewhere), as a callable that builds the n-long array on first use.

    With one live component (the usual case) they are the reached mask in other clothes, and
    only some solvers (direct: one grounded node per component) and the several-component
    normalisation ever read them: the multigrid solve never pays for the int64 array.
    """

    def __init__(self, reached, labels=None, shared=False):
        self.reached = reached
        self._array = labels
        self._shared = shared

    def __call__(self):
        if self._array is None:
            labels = np.where(self.reached, 0, -1)
            self._array = _shared(labels) if self._shared else labels
        return self._array


#: independent running minima/maxima of :func:`shift_single_component`: element-wise
#: selects, which LLVM vectorises (one running minimum is a chain it may not reorder)
LANES = 64


@njit
def _extremes_segments(x, reached, lows, highs, nans, lo, hi):
    """Per segment ``lo..hi`` of :data:`~planners._cg_vectors.SEGMENT` entries: the least
    and largest reached value and whether a reached value is NaN."""
    for seg in range(lo, hi):
        a, b = seg * SEGMENT, min((seg + 1) * SEGMENT, x.size)
        lows[seg], highs[seg], nans[seg] = _extremes_span(x[a:b], reached[a:b])


@njit(inline="always")
def _extremes_span(x, reached):
    n = x.size
    lows = np.full(LANES, np.inf)
    highs = np.full(LANES, -np.inf)
    nans = np.zeros(LANES, dtype=np.bool_)
    m = n - n % LANES
    for start in range(0, m, LANES):
        for k in range(LANES):  # branch-free: the mask would defeat branch prediction
            v = x[start + k]
            r = reached[start + k]
            lo = v if r else np.inf
            hi = v if r else -np.inf
            lows[k] = lo if lo < lows[k] else lows[k]
            highs[k] = hi if hi > highs[k] else highs[k]
            nans[k] |= r & (v != v)
    low = np.inf
    high = -np.inf
    nan = False
    for i in range(m, n):
        if reached[i]:
            v = x[i]
            low = v if v < low else low
            high = v if v > high else high
            nan |= v != v
    for k in range(LANES):
        low = lows[k] if lows[k] < low else low
        high = highs[k] if highs[k] > high else high
        nan |= nans[k]
    return low, high, nan


@njit
def _shift_segments(x, reached, low, top, out, lo, hi):
    for i in range(lo * SEGMENT, min(hi * SEGMENT, x.size)):
        out[i] = x[i] - low if reached[i] else top


def shift_single_component(x, reached, out):
    """The one-component Neumann map: ``out = x - min(x[reached])`` on the reached nodes and
    ``max(x[reached]) - min(x[reached])`` elsewhere, in two passes without n-long temporaries,
    on the planners' threads for long vectors (segments as the CG vectors', whole ones per
    thread; the extremes are exact in any order, so the result does not depend on the
    threads; in a 1024^2 on-line update 4.2 ms before, 2.2 ms on two threads).

    NumPy twin: ``y = x[reached]; np.where(reached, x - y.min(), y.max() - y.min())``, bit for
    bit (minimum and maximum are exact in any order, up to which zero wins when both +0 and -0
    are present; a NaN among ``x[reached]`` makes every entry NaN, as there). Rounding of
    ``x - low`` is monotone in ``x``, so ``max(x - low) == fl(max(x) - low)``: the fill value
    is the largest reached activity exactly.
    """
    count = segment_count(x.size)
    lows, highs = np.empty(count), np.empty(count)
    nans = np.empty(count, dtype=np.bool_)
    spans = segment_bands(x.size) or [(0, count)]
    run_bands(_extremes_segments, (x, reached, lows, highs, nans), spans)
    if nans.any():
        low = high = np.nan
    else:
        low, high = lows.min(), highs.max()
    run_bands(_shift_segments, (x, reached, low, high - low, out), spans)


class Problem:
    """One planning problem: graph, plant/goal weights, obstacles, boundary condition.

    Assembles the :class:`Operator` and the right-hand side; turns a solution of the system
    into the normalised map. Front doors validate; this class trusts its input.

    ``space`` (a :class:`FreeSpace` of ``blocked``) lends the obstacle-dependent parts,
    ``source_idx``/``sink_idx`` (sorted ``flatnonzero`` of the weights) spare the scans of
    the n-long weight vectors. ``own_weights`` says that ``source_w`` and ``sink_w`` were
    made for this problem alone from node indices or masks (exactly +0.0 off their support):
    where they already hold the weights used, they become :attr:`source` and :attr:`sink`
    instead of zero-filled copies. :attr:`setup_key` is a small hashable that, for one
    obstacle mask, is equal exactly when the operator is the same (so a solver's set-up can
    be reused).
    """

    def __init__(
        self,
        graph,
        source_w,
        sink_w,
        blocked,
        boundary,
        labels=None,
        n_comp=None,
        *,
        space=None,
        source_idx=None,
        sink_idx=None,
        own_weights=False,
    ):
        self.graph = graph
        self.blocked = blocked
        self.boundary = boundary
        n = graph.n_nodes
        if space is not None:
            n_comp, labels = space.n_comp, space.labels
        elif labels is None:
            n_comp, labels = graph.connected_components(blocked)
        self.free_labels = labels
        # plant and goal occupy few nodes: work on their indices, not on n-long masks
        src_idx = np.flatnonzero(source_w) if source_idx is None else source_idx
        snk_idx = np.flatnonzero(sink_w) if sink_idx is None else sink_idx
        part = self._source_part(space, labels, source_w, src_idx, n_comp)
        src_lab, snk_lab = part.labels, labels[snk_idx]  # never -1: checked free
        src_mass = part.mass
        snk_mass = np.bincount(snk_lab, weights=sink_w[snk_idx], minlength=n_comp)
        live = (src_mass > 0) & (snk_mass > 0)
        live_ids = np.flatnonzero(live)
        self.reachable = bool(live_ids.size)
        self.n_components = int(live_ids.size)
        messages = []
        dropped = src_mass[~live].sum() + snk_mass[~live].sum()
        if self.reachable and dropped > 0:
            messages.append(
                f"weight {dropped:.3g} of plant/goal lies in components without the other; dropped"
            )
        live_key = tuple(live_ids.tolist())
        if space is not None and space._reach is not None and space._reach[0] == live_key:
            _, reached, self._labels = space._reach
        else:
            shared = space is not None
            if live_ids.size == 1:  # the usual case: one component, no table look-ups
                reached = None if space is None else space.patched_reached(live_key,
                                                                           live_ids[0])
                if reached is None:
                    reached = labels == live_ids[0]
                self._labels = _ProblemLabels(reached, shared=shared)  # built if ever needed
            else:
                new_id = np.full(n_comp + 1, -1, dtype=np.int64)  # index -1 -> trailing -1
                new_id[live_ids] = np.arange(live_ids.size)
                problem_labels = new_id[labels]
                reached = problem_labels >= 0
                if shared:
                    _shared(problem_labels)
                self._labels = _ProblemLabels(reached, problem_labels, shared)
            if shared:
                space._reach = (live_key, _shared(reached), self._labels)
        self.reached = reached
        new_of = np.full(n_comp, -1, dtype=np.int64)
        new_of[live_ids] = np.arange(live_ids.size)
        keep_snk = live[snk_lab]
        if self.reachable:
            if part.live is None or part.live[0] != (live_key, own_weights):
                keep_src = live[src_lab]
                every = bool(keep_src.all())  # (the usual case: no boolean gathers then)
                w_src = source_w[src_idx] if every else source_w[src_idx][keep_src]
                total = w_src.sum()
                w_src = w_src / total
                if own_weights and total == 1.0 and every:
                    source = source_w  # already exactly w_src on its support, +0.0 elsewhere
                else:
                    source = np.zeros(n)
                    source[src_idx if every else src_idx[keep_src]] = w_src
                    if part.kept:  # results of several updates share it
                        _shared(source)
                # per live component the outflow must balance its inflow (solvability)
                inflow = live_inflow(new_of, src_lab, keep_src, w_src, live_ids.size)
                part.live = ((live_key, own_weights), keep_src, w_src, source, inflow)
            _, keep_src, w_src, source, inflow = part.live
            lab_snk = new_of[snk_lab[keep_snk]]
            w_snk = sink_w[snk_idx][keep_snk]
            outflow = np.bincount(lab_snk, weights=w_snk, minlength=live_ids.size)
            factor = (inflow / outflow)[lab_snk]
            w_snk = w_snk * factor
            if own_weights and keep_snk.all() and np.all(factor == 1.0):
                sink = sink_w
            else:
                sink = np.zeros(n)
                sink[snk_idx[keep_snk]] = w_snk
        else:
            source = np.zeros(n)
            sink = np.zeros(n)
        self.source = source
        self.sink = sink
        self.message = "; ".join(messages)
        if not self.reachable:
            if space is not None:
                space._patch = None
            self.operator = None
            self.setup_key = None
            self.rhs = np.zeros(n)
            return
        clamped = snk_idx[keep_snk]
        self.setup_key = (live_key, None if boundary == "neumann" else tuple(clamped.tolist()))
        if space is not None and space._setup is not None and space._setup[0] == self.setup_key:
            _, operator, fixed_rhs = space._setup
        else:
            operator, fixed_rhs = self._assemble(graph, blocked, boundary, reached, clamped,
                                                 space)
            if space is not None:
                space._setup = (self.setup_key, operator, fixed_rhs)
        if space is not None:
            space._patch = None  # the last space's arrays: not kept any longer
        if boundary == "neumann":
            # source - sink, written only where either is non-zero (the same numbers); with a
            # kept source part the source array is that scatter already, and is copied
            if not part.kept:
                rhs = POOL.zeros(n)
                rhs[src_idx[keep_src]] = w_src
            else:
                rhs = POOL.empty(n)
                np.copyto(rhs, source)
            rhs[clamped] -= w_snk  # clamped: the kept goal nodes, distinct indices
        else:
            rhs = fixed_rhs
            if not rhs.any():
                messages.append("Dirichlet field is flat: no obstacle touches the reached space")
                self.message = "; ".join(messages)
        self.operator = operator
        self.rhs = rhs

    @staticmethod
    def _source_part(space, labels, source_w, src_idx, n_comp):
        """The plant's :class:`_SourcePart`: kept in ``space`` for read-only weights and
        nodes (a re-planner's, the same arrays until the plant or the mask moves), else made
        for this problem alone."""
        kept = space is not None and not (source_w.flags.writeable or src_idx.flags.writeable)
        if kept and space._source is not None and space._source[0] is source_w \
                and space._source[1] is src_idx:
            return space._source[2]
        part = _SourcePart(labels, source_w, src_idx, n_comp, kept)
        if kept:
            space._source = (source_w, src_idx, part)
        return part

    @property
    def labels(self):
        """Component label of each node over the reached region (``0..k-1``; ``-1`` outside),
        ndarray of int64 (n_nodes,), built on first use."""
        return self._labels()

    def _assemble(self, graph, blocked, boundary, reached, clamped, space=None):
        """(Operator, Dirichlet right-hand side or None): the obstacle-dependent parts."""
        if boundary == "neumann":
            # degree(~reached) is already 0 outside the reached nodes
            diagonal = None if space is None else space.patched_degree(self.setup_key, reached)
            if diagonal is None:
                diagonal = graph.degree(~reached)
            operator = Operator(graph, reached, diagonal, self._labels, True, self.n_components)
            return operator, None
        unknown = reached.copy()
        unknown[clamped] = False
        diagonal = np.where(unknown, graph.degree(None), 0.0)
        # clamped obstacle neighbours move to the right-hand side; goal (0) adds nothing
        to_obstacle = graph.adjacency_matvec(blocked.astype(float))
        rhs = np.where(unknown, DIRICHLET_HIGH * to_obstacle, 0.0)
        labels_unknown = np.where(unknown, self.labels, -1)
        _shared(unknown)
        return Operator(graph, unknown, diagonal, labels_unknown, False), _shared(rhs)

    def activity(self, x, overwrite=False):
        """Normalised map from a solution ``x`` over the unknowns (see ActivityResult).

        ``overwrite``: ``x`` (float64, shape (n_nodes,)) belongs to the caller and may
        become the map itself, sparing a fresh n-long array (whose page faults cost as much
        as the normalisation).
        """
        n = self.graph.n_nodes
        if not self.reachable:
            return np.zeros(n)
        reached = self.reached
        if self.boundary == "neumann":
            if self.n_components == 1:
                # shift so the minimum is 0; unreached nodes take the maximum (one kernel:
                # no index arrays, no gathered copy of x)
                in_place = (
                    overwrite
                    and x.dtype == np.float64
                    and x.shape == (n,)
                    and x.flags.c_contiguous
                    and x.flags.writeable
                )
                a = x if in_place else np.empty(n)
                shift_single_component(x, reached, a)
                return a
            a = np.zeros(n)
            a[reached] = x[reached]
            lab = self.labels[reached]
            low = np.full(self.n_components, np.inf)
            np.minimum.at(low, lab, a[reached])
            a[reached] -= low[lab]
            a[~reached] = a[reached].max()
            return a
        unknown = self.operator.unknown
        a = np.where(unknown, x, DIRICHLET_HIGH)
        a[reached & ~unknown] = 0.0
        return a


def support(spec, weights):
    """Sorted nodes of positive weight, ``np.flatnonzero(weights)`` for ``weights =
    node_weights(spec, ...)``, without the n-long scan when ``spec`` names node indices
    (each named node then has weight 1/k > 0)."""
    arr = np.asarray(spec)
    if arr.dtype.kind in "iu":
        return np.unique(arr.reshape(-1).astype(np.int64))
    return np.flatnonzero(weights)


def check_inputs_support(graph, source, sink, blocked, boundary):
    """:func:`check_inputs` that also returns the supports of the plant and goal weights
    (sorted node indices, for ``Problem(source_idx=, sink_idx=)``)."""
    graph = check_graph(graph)
    n = graph.n_nodes
    blocked = check_blocked(blocked, n, shape=getattr(graph, "shape", None))
    if boundary not in BOUNDARIES:
        raise ValueError(f"boundary must be one of {BOUNDARIES}, got {boundary!r}")
    if blocked.all():
        raise ValueError("blocked: no free nodes (every node is an obstacle)")
    source = resolve_free(source, blocked, "source")
    sink = resolve_free(sink, blocked, "sink")
    source_w = node_weights(source, n, "source")
    sink_w = node_weights(sink, n, "sink")
    source_idx = support(source, source_w)
    sink_idx = support(sink, sink_w)
    for name, idx in (("source", source_idx), ("sink", sink_idx)):
        inside = idx[blocked[idx]]  # sorted: the first blocked node, as a mask scan finds it
        if inside.size:
            raise ValueError(f"{name} node {int(inside[0])} is blocked (inside an obstacle)")
    return graph, source_w, sink_w, blocked, source_idx, sink_idx


def check_inputs(graph, source, sink, blocked, boundary):
    """Validate the arguments shared by the front doors; returns clean arrays."""
    return check_inputs_support(graph, source, sink, blocked, boundary)[:4]


def _check_options(rtol, max_iter, time_budget, initial, n):
    rtol = check_real(rtol, "rtol")
    if time_budget is not None:
        time_budget = check_real(time_budget, "time_budget")
    if not (np.isfinite(rtol) and 0 < rtol < 1):
        raise ValueError(f"rtol must be in (0, 1), got {rtol}")
    if max_iter is not None and (not isinstance(max_iter, int | np.integer) or max_iter < 1):
        raise ValueError(f"max_iter must be a positive int or None, got {max_iter!r}")
    if time_budget is not None and not (np.isfinite(time_budget) and time_budget > 0):
        raise ValueError(f"time_budget must be positive seconds or None, got {time_budget!r}")
    if initial is not None:
        initial = np.asarray(initial, dtype=float).reshape(-1) if np.ndim(initial) else None
        if initial is None or initial.shape != (n,):
            raise ValueError(f"initial must have shape ({n},)")
        if not np.all(np.isfinite(initial)):
            raise ValueError("initial must be finite")
    return initial


def unreachable_result(problem, method_name, seconds):
    n = problem.graph.n_nodes
    msg = "plant and goal are in different connected components of free space"
    return ActivityResult(
        activity=np.zeros(n),
        reached=problem.reached,
        reachable=False,
        status="unreachable",
        message=msg,
        residual=0.0,
        iterations=0,
        seconds=seconds,
        method=method_name,
        blocked=problem.blocked,
        boundary=problem.boundary,
        source=problem.source,
        sink=problem.sink,
        graph=problem.graph,
    )


def stop_message(status, rtol, iterations, residual, time_budget=None):
    """Why an iterative solve ended short of ``rtol`` ("" when it converged): the status in
    words, with the iterations and the relative residual it reached."""
    reached = f"relative residual {residual:.3g}"
    done = f"{iterations} iteration{'' if iterations == 1 else 's'}"
    if status == "max_iter":
        return f"did not reach rtol {rtol:g} in {done}: {reached}"
    if status == "time_budget":
        budget = "" if time_budget is None else f" of {time_budget:g} s"
        return f"time budget{budget} ran out after {done}, before rtol {rtol:g}: {reached}"
    if status == "stagnated":
        return (f"stagnated above rtol {rtol:g} after {done}, at the floating-point floor "
                f"of the map: {reached}")
    return ""


def run_solver(solver, problem, initial, rtol, max_iter, time_budget, start,
               initial_ready=False):
    """Solve ``problem`` with a set-up ``solver`` and wrap the result. ``initial_ready``:
    ``initial`` is float64, zero outside the unknowns and the caller's to give away (a warm
    start made for this solve), so it is used as it is, without a copy."""
    deadline = None if time_budget is None else start + time_budget
    x0 = None
    if initial is not None and solver.warm_startable:
        x0 = initial if initial_ready else np.where(problem.operator.unknown, initial, 0.0)
    x, iterations, status, residual, info = solver.solve(
        problem.rhs, x0, rtol, max_iter, deadline, overwrite_x0=True
    )
    seconds = time.perf_counter() - start
    stopped = stop_message(status, rtol, iterations, residual, time_budget)
    return ActivityResult(
        activity=problem.activity(x, overwrite=True),  # a solver hands its x over (see solve)
        reached=problem.reached,
        reachable=True,
        status=status,
        message="; ".join(m for m in (stopped, problem.message) if m),
        residual=residual,
        iterations=iterations,
        seconds=seconds,
        method=solver.name,
        blocked=problem.blocked,
        boundary=problem.boundary,
        source=problem.source,
        sink=problem.sink,
        graph=problem.graph,
        info=info,
    )


def solve_activity(
    graph,
    source,
    sink,
    blocked=None,
    *,
    method="auto",
    boundary="neumann",
    initial=None,
    rtol=1e-8,
    max_iter=None,
    time_budget=None,
):
    """Equilibrium activity map of spreading with inflow at the plant, outflow at the goal.

    Parameters
    ----------
    graph : Graph or GridGraph
    source : int, sequence of int, ndarray of shape (n_nodes,), or "free"
        The plant: unit inflow, on one node, equally on several, or with graded non-negative
        weights (coarse coding; normalised to unit total). ``"free"``: spread equally over
        every free node, a map that leads every start to the goal (see "Inflow everywhere"
        in the module notes; pass ``start`` to :func:`descent_path`).
    sink : same forms as ``source``
        The goal: unit outflow.
    blocked : ndarray of bool, shape (n_nodes,) (or the grid's shape), optional
        Obstacle nodes. They take no part in spreading.
    method : str or ActivitySolver subclass, default "auto"
        ``"direct"`` (sparse LU), ``"multigrid"`` (grids), ``"amg"`` (graphs), or ``"auto"``.
    boundary : {"neumann", "dirichlet"}, default "neumann"
        Obstacle boundary condition (see the module notes: hugging walls vs keeping clearance).
    initial : ndarray of shape (n_nodes,), optional
        Warm start (a previous map); used by the iterative methods.
    rtol : float, default 1e-8
        Target relative residual ``||s - L a|| / ||s||``.
    max_iter : int, optional
        Iteration cap of iterative methods (default: none for the map's accuracy; the
        multigrid and AMG conjugate gradients still stop at 1000 iterations, a safety net for
        a broken preconditioner: a working one needs 5-30).
    time_budget : float, optional
        Seconds; an iterative method stops after the iteration that passes it.

    Returns
    -------
    ActivityResult
        ``status`` is "converged", "unreachable" (plant and goal in different components; the
        map is then all zeros and ``reached`` all False), "max_iter", "time_budget" or
        "stagnated" (residual stalled above ``rtol`` at the floating-point floor).

    Raises
    ------
    TypeError, ValueError
        Malformed arguments; plant or goal inside an obstacle; no free node.
    MemoryError
        A grid too large for this machine's memory.
    """
    start = time.perf_counter()
    graph, source_w, sink_w, blocked, source_idx, sink_idx = check_inputs_support(
        graph, source, sink, blocked, boundary
    )
    initial = _check_options(rtol, max_iter, time_budget, initial, graph.n_nodes)
    cls = resolve_method(method, graph)
    # weights made here from indices or masks (not a caller's float vector, which may hold
    # -0.0) belong to this problem alone and can become the result's source and sink
    own = all(np.asarray(w).dtype.kind in "biu" for w in (source, sink))
    problem = Problem(
        graph,
        source_w,
        sink_w,
        blocked,
        boundary,
        source_idx=source_idx,
        sink_idx=sink_idx,
        own_weights=own,
    )
    if not problem.reachable:
        return unreachable_result(problem, cls.name, time.perf_counter() - start)
    solver = cls(problem.operator)
    result = run_solver(solver, problem, initial, rtol, max_iter, time_budget, start)
    result.info.update(free_source_info(source))
    return result


def _register_builtin():
    from ._graph_solver import AMGSolver
    from ._multigrid import GridMultigridSolver

    register_solver(AMGSolver)
    register_solver(GridMultigridSolver)


_register_builtin()
