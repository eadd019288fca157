"""Exact solves of a coarse level of the aggregation hierarchy: grounding, a sparse factor,
and the cost model that picks the level whose factor replaces the W-cycle below it.

Why: on a maze the CSR levels coarsen slowly (~2.4 per level on the 1024^2 serpentine of
corridor 8, against ~3.7 on random blocks), so the W-cycle, which visits level k 2^k times,
spent as much there (~20 ms per iteration) as on the finest grid. Those levels are
quasi-one-dimensional: ordered by reverse Cuthill-McKee their bandwidth is 2-5, their
envelope ~0.7-0.95 entries per operator entry, so an exact envelope factorisation of the
first CSR level costs ~8 ms at set-up and a solve there costs less than one W-cycle visit
of the level below it. On random blocks and 3-D boxes the envelope grows like n^1.5 or more
(17x and 37x the operator at 15 039 and 4 134 nodes) and the model keeps the dense coarsest
solve.

The factor (:class:`SparseCoarsest`): ``P A P^T = L D L^T`` over the envelope, rows stored
contiguously, solved by :func:`envelope_solve` inside the compiled ``coarse_cycle``; its
size and work are known from the ordering before any arithmetic (:class:`EnvelopePlan`),
which keeps the model exact and deterministic (it counts entries, it never times).
SuperLU (scipy's ``splu``, symmetric mode, diagonal pivots) was tried first and measured on
the same levels: MMD on A^T + A gave 248 059 entries in U at the serpentine's first CSR
level (COLAMD 235 263) and took 31-48 ms, against 261 271 entries and 1.7 ms for the
envelope factorisation (plus 6.5 ms for the ordering); on random blocks MMD had 4-14x less
fill than the envelope, but did not pay either: at the 15 039-node level it saved ~3 ms per
cycle (timed per W-cycle visit) for ~32 ms of set-up.

Symmetry: the solve's forward pass (row dot products) and backward pass (the same rows'
transposed updates) are each other's transposes, so ``u . S v = v . S u`` up to rounding,
as with the dense inverse it replaces; the preconditioner stays symmetric positive definite
on the range (the tests check it with the suite's rel 1e-10).
"""

import numpy as np

from ._jit import njit

__all__ = ["KeptChoice", "SparseCoarsest", "ground_nodes", "grounded_matrix"]


def ground_nodes(level, matrix=None):
    """One grounded node per pure-Neumann connected component of ``level`` (bool (n,)).

    A component is pure Neumann (singular: constants) when its row sums (``excess``) vanish
    relative to its diagonal; grounding its first node makes the operator definite there, and
    every consistent right-hand side is then solved exactly (the answer differs from the
    pseudo-inverse's by a constant per component, which CG never sees). ``matrix`` is the
    level's scipy matrix if the caller has it already.
    """
    from scipy.sparse import csgraph

    m = level.to_scipy() if matrix is None else matrix
    n_comp, labels = csgraph.connected_components(m, directed=False)
    return ground_of_components(level, n_comp, labels)


def ground_of_components(level, n_comp, labels):
    """:func:`ground_nodes` from the components of ``level``'s graph (``n_comp``,
    ``labels``), which depend on its sparsity pattern only."""
    excess = np.bincount(labels, weights=np.abs(level.excess), minlength=n_comp)
    scale = np.bincount(labels, weights=level.diagonal, minlength=n_comp)
    singular = excess <= 1e-12 * np.maximum(scale, 1e-300)
    first = np.full(n_comp, -1, dtype=np.int64)
    first[labels[::-1]] = np.arange(level.n - 1, -1, -1)  # the lowest node of each component
    ground = np.zeros(level.n, dtype=bool)
    ground[first[singular]] = True
    return ground


def grounded_matrix(matrix, ground):
    """``matrix`` (a level's symmetric operator, scipy CSR) with the ``ground`` rows and columns
    replaced by the identity's, as CSC (symmetric positive definite when ``ground`` is from
    :func:`ground_nodes`). The operator the factor stands for; for the tests' references."""
    import scipy.sparse as sp

    a = matrix.tocsr(copy=True)
    if ground.any():
        rows = np.repeat(np.arange(a.shape[0]), np.diff(a.indptr))
        a.data[ground[rows] | ground[a.indices]] = 0.0
        a.eliminate_zeros()
        a = a + sp.diags(ground.astype(float), format="csr")
    return a.tocsc()


class EnvelopePlan:
    """Ordering and envelope of a level's grounded operator: what its factor will cost,
    known before any arithmetic.

    The nodes are ordered by reverse Cuthill-McKee (scipy), which numbers a quasi-one-
    dimensional graph (a maze's corridors) along its length; the Cholesky factor of a matrix
    stays inside its envelope (row ``i`` from its first nonzero ``first[i]`` to the diagonal),
    so the factor's size and the factorisation's work follow from ``first`` alone.

    Attributes
    ----------
    ground : ndarray of bool (n,)
        Grounded nodes (:func:`ground_nodes`).
    order, position : ndarray of int64 (n,)
        Node at each factor position, and the factor position of each node.
    first : ndarray of int64 (n,)
        First column of the envelope of each factor row (``first[i] <= i``).
    ptr : ndarray of int64 (n + 1,)
        Start of each row's strictly lower envelope in the factor's storage.
    size : int
        Stored entries of the factor (envelope below the diagonal, and the diagonal).
    flops : int
        ``sum_i w_i^2`` over the row widths ``w_i = i - first[i]``: twice an upper bound
        of the multiply-adds of the factorisation.
    """

    def __init__(self, level):
        import scipy.sparse as sp
        from scipy.sparse.csgraph import connected_components, reverse_cuthill_mckee

        n = level.n
        offdiag = sp.csr_matrix((level.data, level.indices, level.indptr), shape=(n, n))
        # what the plan depends on: the pattern (the components and the ordering follow from
        # it alone) and which components are grounded (see reusable_for)
        self._indptr, self._indices = level.indptr, level.indices
        self._components = connected_components(offdiag, directed=False)
        self.ground = ground_of_components(level, *self._components)
        self.order = reverse_cuthill_mckee(offdiag, symmetric_mode=True).astype(np.int64)
        self.position = np.empty(n, dtype=np.int64)
        self.position[self.order] = np.arange(n)
        self.first = envelope_first(level.indptr, level.indices, self.position, self.ground)
        width = np.arange(n) - self.first
        self.ptr = np.concatenate([[0], np.cumsum(width)]).astype(np.int64)
        self.size = int(self.ptr[-1] + n)
        self.flops = int(np.sum(width**2))

    def reusable_for(self, level):
        """Whether this plan is the one ``level`` would get: the same sparsity pattern and
        the same grounded nodes (the values may differ: an obstacle move changes a few
        conductances of every coarse level, rarely the pattern). Costs a comparison of the
        pattern and a pass over the nodes, against an ordering and a components search."""
        return (
            level.n == self.position.size
            and np.array_equal(level.indptr, self._indptr)
            and np.array_equal(level.indices, self._indices)
            and np.array_equal(ground_of_components(level, *self._components), self.ground)
        )


class SparseCoarsest:
    """Exact solve of a level by an envelope factorisation ``P A P^T = L D L^T``.

    ``A`` is the level's operator grounded as in :func:`ground_nodes` (symmetric positive
    definite), ``P`` the :class:`EnvelopePlan`'s ordering, ``L`` unit lower triangular stored
    row by row over the envelope (one contiguous run per row: no indices), ``D`` diagonal. The
    solve ``z = L^-T D^-1 L^-1 (P b)`` is a forward pass of row dot products and a backward
    pass of the transposed row updates, so it is a symmetric map up to rounding (the two
    passes read the same entries in reverse order).

    Attributes
    ----------
    n : int
    plan : EnvelopePlan
    ground_at : ndarray of int64 (n_grounded,)
        Factor positions of the grounded nodes (their right-hand side is zeroed).
    envelope : ndarray (plan.size - n,)
        The strictly lower rows of ``L``, row ``i`` at ``plan.ptr[i]:plan.ptr[i + 1]``
        covering columns ``plan.first[i]:i``.
    inv_diag : ndarray (n,)
        ``1 / D``.
    fill : int
        Stored entries (``plan.size``).
    """

    def __init__(self, level, plan=None):
        if plan is None:
            plan = EnvelopePlan(level)
        self.plan = plan
        self.n = level.n
        envelope, diag = envelope_ldl(
            level.indptr,
            level.indices,
            level.data,
            level.diagonal,
            plan.position,
            plan.ground,
            plan.first,
            plan.ptr,
        )
        if not np.all(diag > 0):  # a singular component left ungrounded (not expected)
            raise RuntimeError("sparse coarse solve: the grounded operator is not definite")
        self.envelope = envelope
        self.inv_diag = 1.0 / diag
        self.ground_at = np.ascontiguousarray(plan.position[plan.ground], dtype=np.int64)
        self.work = np.zeros(self.n)
        self.fill = plan.size

    def kernel_args(self, dtype=np.float64):
        """The arrays :func:`coarsest_solve` takes, in its order (the factor stays float64
        whatever the cycle's ``dtype``: its solve is a small part of the cycle)."""
        p = self.plan
        return (np.zeros((0, 0)), p.order, self.ground_at, p.first, p.ptr, self.envelope,
                self.inv_diag, self.work)

    def solve(self, b, out):
        """out = A^-1 b (grounded; ``b`` consistent on the pure-Neumann components)."""
        coarsest_solve(self.kernel_args(), b, out)


@njit
def envelope_first(indptr, indices, position, ground):
    """First envelope column of each factor row of the grounded operator (grounded nodes
    keep only their diagonal)."""
    n = position.size
    first = np.arange(n)
    for node in range(n):
        if ground[node]:
            continue
        i = position[node]
        for k in range(indptr[node], indptr[node + 1]):
            other = indices[k]
            if not ground[other]:
                first[i] = min(first[i], position[other])
    return first


@njit
def envelope_ldl(indptr, indices, data, diagonal, position, ground, first, ptr):
    """L D L^T of the grounded operator in the envelope order (row by row, up-looking).

    Row ``i``: for ``j`` from ``first[i]`` up, ``L_ij D_j = A_ij - sum_k L_ik D_k L_jk`` over
    the columns ``k < j`` in both envelopes; then ``D_i = A_ii - sum_k L_ik^2 D_k``. Returns
    (envelope (ptr[n],), D (n,)); a non-positive ``D_i`` means ``A`` was not definite.
    """
    n = position.size
    env = np.zeros(ptr[n])
    d = np.empty(n)
    for node in range(n):
        i = position[node]
        if ground[node]:
            d[i] = 1.0
            continue
        d[i] = diagonal[node]
        base = ptr[i] - first[i]
        for k in range(indptr[node], indptr[node + 1]):
            other = indices[k]
            if not ground[other]:
                j = position[other]
                if j < i:
                    env[base + j] += data[k]
    w = np.empty(n)  # w[k] = L_ik D_k of the current row
    for i in range(n):
        fi = first[i]
        base = ptr[i] - fi
        for j in range(fi, i):
            fj = first[j]
            base_j = ptr[j] - fj
            s = env[base + j]
            for k in range(max(fi, fj), j):
                s -= w[k] * env[base_j + k]
            w[j] = s
            env[base + j] = s / d[j]
        s = d[i]
        for j in range(fi, i):
            s -= w[j] * env[base + j]
        d[i] = s
        if not s > 0.0:
            break
    return env, d


@njit
def envelope_solve(order, ground_at, first, ptr, env, inv_diag, work, b, x):
    """x = P^T L^-T D^-1 L^-1 P b with the grounded entries of ``P b`` zeroed (see
    :class:`SparseCoarsest`); ``work`` (n,) is scratch."""
    n = order.size
    y = work
    for i in range(n):
        y[i] = b[order[i]]
    for g in ground_at:
        y[g] = 0.0
    for i in range(n):  # L v = y: a dot product along each row
        base = ptr[i] - first[i]
        s = y[i]
        for j in range(first[i], i):
            s -= env[base + j] * y[j]
        y[i] = s
    for i in range(n):
        y[i] *= inv_diag[i]
    for i in range(n - 1, -1, -1):  # L^T z = D^-1 v: the same rows, transposed (updates)
        base = ptr[i] - first[i]
        zi = y[i]
        for j in range(first[i], i):
            y[j] -= env[base + j] * zi
    for i in range(n):
        x[order[i]] = y[i]


@njit
def coarsest_solve(coarsest, b, x):
    """The exact solve of the coarsest level: ``coarsest`` is a dense grounded inverse
    (n, n) followed by empty factor arrays, or an empty (0, 0) inverse followed by a
    :class:`SparseCoarsest`'s arrays (see its ``kernel_args``)."""
    inverse, order, ground_at, first, ptr, env, inv_diag, work = coarsest
    n = x.size
    if inverse.shape[0] == n:
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += inverse[i, j] * b[j]
            x[i] = s
        return
    envelope_solve(order, ground_at, first, ptr, env, inv_diag, work, b, x)


def level_visits(hierarchy):
    """Visits per cycle of each level when it is not the coarsest: float (n_levels,).

    The W-cycle repeats the correction ``top_repeats`` times under the finest level and twice
    under the others, except on the level just above the coarsest, whose exact solve needs one
    visit; so the level above a coarsest ``k`` is visited ``visits[k - 1]`` times and so is
    ``k`` itself.
    """
    w_cycle = hierarchy.cycle == "W"
    visits = np.ones(len(hierarchy.levels))
    for j in range(1, visits.size):
        repeats = (hierarchy.top_repeats if j == 1 else 2) if w_cycle else 1
        visits[j] = visits[j - 1] * repeats
    return visits


class DirectLevelModel:
    """Cost model that picks the level whose factor replaces the cycle below it.

    Costs are counted in entries streamed (one stored operator entry read once is one unit;
    on this machine ~1.1 ns each in the CSR kernels), per application of the preconditioner,
    for the CSR levels only (the structured levels above cost the same whichever is chosen):

    * a visit of CSR level ``j``: ``(pre + post + 1) (nnz_j + n_j) + n_j`` (the sweeps, the
      residual and its restriction, the prolongation);
    * the dense coarsest solve: ``n^2``; the factor's solve: ``2 (size - n) + 4 n`` (the
      envelope read twice, permutations and diagonal);
    * the cost ``C(k)`` of the cycle when level ``k`` is solved exactly: the visits of levels
      ``first_csr..k-1`` times their cost plus ``visits[k-1]`` solves (:func:`level_visits`);
      ``C_dense`` is that of today's cycle, exact only on the coarsest level;
    * the set-up: ``setup_overhead + setup_per_operator_entry (nnz + n) + setup_per_entry *
      size + setup_per_flop * flops`` (:class:`EnvelopePlan`'s counts, in the same units):
      the ordering and envelope, for this level and the smaller ones planned before it, go
      with the operator's size, the factorisation with the envelope and its work.

    Level ``k`` is worth ``gain(k) = payback_cycles (C_dense - C(k)) - setup(k)``: what a cold
    solve saves. The best level is taken if its gain is at least ``min_gain`` of the
    ``payback_cycles (C_dense)`` the CSR levels cost today (below that the gain is within the
    model's error), and only levels whose factor holds at most ``max_fill_ratio`` entries per
    operator entry are considered. Plans are made from the coarsest level up and stop at the
    first level over that cap (an envelope only grows with the level on 2-D and 3-D maps), so
    a 2-D-like map spends only the orderings of a few small levels.
    """

    #: applications of the preconditioner a cold solve makes (7-9 iterations on the
    #: benchmark maps); the set-up is paid back over these
    payback_cycles = 8
    #: set-up constants, fitted to this machine's timings of EnvelopePlan and SparseCoarsest
    #: on the benchmark maps' coarse levels (min of 5; units of ~1.1 ns): ~0.1 ms per
    #: level, 24-31 ns per operator entry for the plan (x 1.25 for the smaller levels planned
    #: first), ~5.5 ns per stored entry and 0.36-0.48 ns per flop for the factorisation
    setup_overhead = 1e5
    setup_per_operator_entry = 30.0
    setup_per_entry = 5.0
    setup_per_flop = 0.4
    #: the smallest gain taken, relative to the CSR levels' cost over ``payback_cycles``
    min_gain = 0.1
    #: factor entries per operator entry (nnz + n) at most: the serpentine's levels have
    #: 0.7-0.95, random blocks 1.7-43, 3-D random boxes 2-115
    max_fill_ratio = 4.0

    def visit_cost(self, level, sweeps):
        return (sweeps + 1) * (level.indices.size + level.n) + level.n

    def solve_cost(self, plan, n):
        return 2 * (plan.size - n) + 4 * n

    def setup_cost(self, plan, level):
        return (
            self.setup_overhead
            + self.setup_per_operator_entry * (level.indices.size + level.n)
            + self.setup_per_entry * plan.size
            + self.setup_per_flop * plan.flops
        )

    def choose(self, hierarchy):
        """The level to factor: a dict with ``level`` (None if none pays), ``solver``, the
        model's numbers (``candidates``: level -> (size, flops, C(k), gain)), the plans made
        (``plans``: level -> :class:`EnvelopePlan`) and how many of them were
        ``hierarchy.envelope_plans``'s (``plans_reused``: the last set-up's plans, taken
        where :meth:`EnvelopePlan.reusable_for` the level; the choice is the same either
        way)."""
        levels = hierarchy.levels
        first, last = hierarchy.first_csr, len(levels) - 1
        info = {"level": None, "solver": None, "candidates": {}}
        if first > last:
            return info
        visits = level_visits(hierarchy)
        sweeps = hierarchy.pre_smooth + hierarchy.post_smooth
        work = [visits[j] * self.visit_cost(levels[j], sweeps) for j in range(first, last)]
        above = np.concatenate([[0.0], np.cumsum(work)])  # above[k - first]: levels first..k-1

        def exact_visits(k):
            return visits[k - 1] if k >= 1 else 1.0

        dense = above[last - first] + exact_visits(last) * float(levels[last].n) ** 2
        info["dense_cost"] = dense
        forced = hierarchy.direct_level
        plans = {}
        kept = getattr(hierarchy, "envelope_plans", {})  # the last set-up's, by level
        info["plans"] = {}  # every plan made, for the next set-up of this hierarchy
        info["plans_reused"] = 0
        for k in range(last, first - 1, -1):
            if forced is not None and k != forced:
                continue
            lv = levels[k]
            plan = kept.get(k)
            if plan is not None and plan.reusable_for(lv):
                info["plans_reused"] += 1
            else:
                plan = EnvelopePlan(lv)
            info["plans"][k] = plan
            if forced is None and plan.size > self.max_fill_ratio * (lv.indices.size + lv.n):
                break
            plans[k] = plan
            cost = above[k - first] + exact_visits(k) * self.solve_cost(plan, lv.n)
            gain = self.payback_cycles * (dense - cost) - self.setup_cost(plan, lv)
            info["candidates"][k] = (plan.size, plan.flops, cost, gain)
        if not plans:
            return info
        best = max(plans, key=lambda k: info["candidates"][k][3])
        threshold = self.min_gain * self.payback_cycles * dense
        if forced is None and info["candidates"][best][3] < threshold:
            return info
        info["level"] = best
        info["solver"] = SparseCoarsest(levels[best], plans[best])
        return info


def _choice_inputs(hierarchy):
    """What the levels below and the choice read besides the levels: the coarsening's and the
    cycle's settings and the model's constants."""
    m = hierarchy.direct_model
    return (hierarchy.coarsest_size, hierarchy.min_coarsening, hierarchy.cycle,
            hierarchy.top_repeats, hierarchy.pre_smooth, hierarchy.post_smooth,
            hierarchy.first_csr, type(m), m.payback_cycles, m.setup_overhead,
            m.setup_per_operator_entry, m.setup_per_entry, m.setup_per_flop, m.min_gain,
            m.max_fill_ratio)


class KeptChoice:
    """The last choice of a direct level and what it followed from, so that a set-up update
    (an obstacle move) that leaves all of that as it was takes the choice again without
    building the levels below the factored one (on the 1024^2 serpentine: six levels built,
    aggregated, planned and thrown away, ~9 of 14 ms of a rebuild).

    Exact: the levels below level ``k`` follow from level ``k``'s pattern, which of its
    entries are non-zero (the blocks rule reads ``data != 0``) and its block coordinates, as
    long as the blocks rule made them all (the greedy rule reads the values); with no
    excess on the levels ``first_csr..k`` (pure Neumann) every component is grounded at its
    first node, which the pattern fixes too. The plans and the model's numbers are then the
    same, and so is the choice; only level ``k``'s factor is made again (its values changed).
    """

    def __init__(self, level, signatures, info, inputs):
        self.level = level
        self._signatures = signatures  # j -> (indptr, indices, data != 0, coords)
        self._info = info
        self._inputs = inputs

    @classmethod
    def of(cls, hierarchy, built, below_by_blocks):
        """The kept choice of ``hierarchy.direct`` (None where it cannot be taken again);
        ``built``: level -> (level, block coordinates) of the levels just made."""
        info = hierarchy.direct
        k = info["level"]
        if k is None or not below_by_blocks or hierarchy.direct_level is not None:
            return None
        signatures = {}
        for j in range(hierarchy.first_csr, k + 1):
            level, coords = built[j]
            if level.excess.any():
                return None
            signatures[j] = (level.indptr, level.indices, level.data != 0, coords)
        kept = {key: info[key] for key in ("level", "candidates", "dense_cost", "plans")}
        return cls(k, signatures, kept, _choice_inputs(hierarchy))

    def matches(self, j, level, coords, hierarchy):
        """Whether level ``j`` (with its block coordinates) is the one the choice saw."""
        sig = self._signatures.get(j)
        if sig is None or _choice_inputs(hierarchy) != self._inputs:
            return False
        indptr, indices, nonzero, seen = sig
        return (not level.excess.any()
                and np.array_equal(level.indptr, indptr)
                and np.array_equal(level.indices, indices)
                and np.array_equal(level.data != 0, nonzero)
                and np.array_equal(coords, seen))

    def again(self, level):
        """The choice's dict for the level ``self.level`` as it is now: its new factor."""
        plan = self._info["plans"][self.level]
        if not plan.reusable_for(level):  # the pattern and zero excess fix it (see above)
            raise RuntimeError("kept direct level: its plan no longer fits (a bug)")
        return {**self._info, "solver": SparseCoarsest(level, plan),
                "plans_reused": len(self._info["plans"]), "kept": self}


def choose_direct_level(hierarchy):
    """:meth:`DirectLevelModel.choose` with the hierarchy's model (``direct_model``)."""
    return hierarchy.direct_model.choose(hierarchy)
