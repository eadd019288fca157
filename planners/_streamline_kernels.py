"""The streamline integrator of :func:`planners.streamline` on grids, in one compiled call.

:func:`streamline_kernel` runs the algorithm of the Python loop in
:func:`planners._paths._streamline_reference` (RK4 on the multilinearly interpolated,
ghosted node vectors of a :class:`~planners.SpeedField`, wall slides, descent hops, goal
radius, stall and length stops) for a :class:`~planners.GridGraph`, step for step and with
the same floating-point operations in the same order, so that both give bit-identical points:

* every norm sums the squares in axis order from 0.0 (the reference's ``_norm``, not the
  BLAS dot of ``np.linalg.norm``, whose order and fused multiply-adds depend on the machine);
* the interpolation is :func:`planners._speed.multilinear_point`, the body of
  :func:`~planners._speed.multilinear_kernel`; the normalisation is ``raw / sqrt(|raw|^2 + floor)``;
* the slide options are tried by decreasing norm, ties in mask order (a stable sort, like
  ``list.sort`` in ``_slide``);
* no ``fastmath``: LLVM neither reassociates nor fuses multiply-adds;
* on a periodic axis each new position is wrapped into ``[low, low + period)`` by adding or
  subtracting the period once, or with ``fmod`` when it is farther out (:func:`_wrapped`, the
  reference's ``_wrapped``): O(1) however far (a loop of additions never ended at 1e20,
  where ``1e20 - 30 == 1e20``).

The walk is one call (a Python step costs ~60 us, a compiled one under a microsecond);
the points go into a buffer that doubles when full.

Compile time is a first run's user time: the kernel is written with element loops (numba's
generic slice assignment cost ~5 s to compile) and calls the RK4 stage instead of inlining
it with its interpolation three times. Measured on the 512^2 serpentine of
``bench_planners.py --streamline`` (fresh cache, 2-D): 16.0 s -> 7.3 s to compile; the
walk 87-88 ms -> 98-104 ms (min of 15, three alternated processes).
"""

import math

import numpy as np

from ._jit import njit
from ._speed import multilinear_point

__all__ = ["streamline_kernel", "STATUS"]

# Status codes of streamline_kernel (the names of Path.status).
REACHED = 0
MAX_LENGTH = 1
STALLED_FIELD = 2  # the field vanishes
STALLED_WALL = 3  # the field pushes into a wall (no move left)
COLLISION = 4  # a descent hop would enter a wall

#: Path status of each code.
STATUS = {
    REACHED: "reached",
    MAX_LENGTH: "max_length",
    STALLED_FIELD: "stalled",
    STALLED_WALL: "stalled",
    COLLISION: "collision",
}


@njit(inline="always")
def _sumsq(vector):
    # squares summed in axis order from 0.0: the reference's _norm, bit for bit
    total = 0.0
    for i in range(vector.shape[0]):
        total += vector[i] * vector[i]
    return total


@njit(inline="always")
def _norm(vector):
    return math.sqrt(_sumsq(vector))


@njit(inline="always")
def _wrap(delta, periodic, period):
    """``_wrap_delta`` of one difference vector, in place."""
    for i in range(delta.shape[0]):
        if periodic[i]:
            delta[i] = delta[i] - period[i] * np.rint(delta[i] / period[i])


@njit(inline="always")
def _wrapped(x, low, period):
    """One coordinate into ``[low, low + period)`` in O(1) (the reference's ``_wrapped``)."""
    top = low + period
    if low <= x < top:
        return x
    # one period out (a step across the seam): a single add or subtract, as it always was
    shifted = x + period if x < low else x - period
    if low <= shifted < top:
        return shifted
    # farther out (a far start, a step longer than the period; NaN stays NaN): fmod is exact,
    # so r = x - low mod period up to the rounding of one difference of two numbers below the
    # period (not of x - low, whose ulp at x = 1e20 is 16384)
    r = np.fmod(np.fmod(x, period) - np.fmod(low, period), period)
    if r < 0.0:
        r += period
    x = low + r
    return low if x >= top else x  # low + r rounded up onto the seam, which is low


@njit(inline="always")
def _wrap_position(q, periodic, low, period):
    """A position into ``[low, low + period)`` on the periodic axes, in place."""
    for i in range(q.shape[0]):
        if periodic[i]:
            q[i] = _wrapped(q[i], low[i], period[i])


@njit(inline="always")
def _nearest(q, shape, origin, spacing, periodic, strides):
    """Node of the cell centre nearest to ``q`` (``GridGraph.locate(clip=True)`` + index)."""
    index = 0
    for i in range(q.shape[0]):
        t = np.rint((q[i] - origin[i]) / spacing[i])
        # reduced (fmod: exact) or clipped before int(): that of |t| >= 2**63 is undefined,
        # and a probe a huge step away gets there; the same cell as int(t) % n or clipping
        if periodic[i]:
            cell = int(np.fmod(t, shape[i])) % shape[i]
        else:
            cell = int(min(max(t, 0.0), shape[i] - 1.0))
        index += cell * strides[i]
    return index


@njit(inline="always")
def _is_free(q, free, shape, origin, spacing, periodic, strides, low, high):
    for i in range(q.shape[0]):
        if not periodic[i] and (q[i] < low[i] or q[i] > high[i]):
            return False
    return free[_nearest(q, shape, origin, spacing, periodic, strides)]


@njit  # a call, not inlined: three more inlined interpolations cost seconds to compile
def _rk4_stage(values, grid, q, h, k_in, floor, scratch, k_out):
    """k_out = the normalised field at q + h k_in (one RK4 stage)."""
    shape, origin, spacing, periodic, strides = grid[:5]
    probe, lower, frac, raw = scratch
    for i in range(q.shape[0]):
        probe[i] = q[i] + h * k_in[i]
    multilinear_point(values, shape, origin, spacing, periodic, strides, probe, lower, frac, raw,
                      True)
    _normalise(raw, floor, k_out)


@njit(inline="always")
def _normalise(raw, floor, out):
    norm = math.sqrt(_sumsq(raw) + floor)
    for i in range(raw.shape[0]):
        out[i] = raw[i] / norm


@njit(inline="always")
def _append(points, count, q):
    """Store ``q`` as point ``count``, doubling the buffer when it is full."""
    # element loops, not slice assignments: numba's generic setitem took ~5 s to compile
    dim = points.shape[1]
    if count == points.shape[0]:
        grown = np.empty((2 * points.shape[0], dim))
        for r in range(count):
            for i in range(dim):
                grown[r, i] = points[r, i]
        points = grown
    for i in range(dim):
        points[count, i] = q[i]
    return points


@njit
def streamline_kernel(start, grid, values, goals, descent, settings):
    """Integrate one streamline on a grid (see the module docstring). Trusting: no checks.

    Parameters
    ----------
    start : ndarray of shape (dim,)
        A free start position.
    grid : tuple
        ``(shape, origin, spacing, periodic, strides, low, high, period)``: the grid's shape
        (dim,) int64, origin and spacing (dim,) float, periodic (dim,) bool, C-order strides
        (dim,) int64, the box ``[low, high]`` (dim,) of the cells on bounded axes and the
        period ``shape * spacing`` (dim,); on periodic axes the points are kept in
        ``[low, low + period)`` (``start`` must be there already).
    values : ndarray of shape (n_nodes, dim)
        The interpolated node vectors (the field's ghosted ``_interpolated``).
    goals : ndarray of shape (n_goals, dim)
        Goal node positions.
    descent : tuple
        ``(free, successors, positions)``: free nodes (n_nodes,) bool, steepest-descent
        successors (n_nodes,) int64 (-1 for none) and node positions (n_nodes, dim).
    settings : tuple
        ``(step, goal_radius, max_length, floor, stall_speed, max_steps, capacity, hops)``:
        the RK4 step, goal radius and arc-length limit, the normalisation floor
        ``(eps V_max)^2``, the stall threshold ``stall_tolerance * V_max``, the step limit,
        the initial buffer rows and whether descent hops are on (a result was given).

    Returns
    -------
    points : ndarray of shape (n_points, dim)
    status : int
        One of the codes in :data:`STATUS`.
    slides, hops : int
    length : float
    q : ndarray of shape (dim,)
        The last position (for the message).
    """
    shape, origin, spacing, periodic, strides, low, high, period = grid
    free, successors, positions = descent
    step, goal_radius, max_length, floor, stall_speed, max_steps, capacity, hops_on = settings
    dim = start.shape[0]
    points = np.empty((max(capacity, 2), dim))
    q = start.copy()
    for i in range(dim):
        points[0, i] = q[i]
    count = 1
    length = 0.0
    status = MAX_LENGTH
    slides = 0
    hops = 0
    steps_taken = 0
    hop_target = -1
    lower = np.empty(dim, dtype=np.int64)
    frac = np.empty(dim)
    raw = np.empty(dim)
    k1 = np.empty(dim)
    k2 = np.empty(dim)
    k3 = np.empty(dim)
    k4 = np.empty(dim)
    probe = np.empty(dim)
    move = np.empty(dim)
    toward = np.empty(dim)
    delta = np.empty(dim)
    n_options = 2**dim - 1
    options = np.empty((n_options, dim))
    option_norm = np.empty(n_options)
    order = np.empty(n_options, dtype=np.int64)
    half = 0.5 * step
    while length < max_length:
        # goal: the nearest goal node, first of equals (argmin)
        best = np.inf
        best_goal = -1
        for g in range(goals.shape[0]):
            for i in range(dim):
                delta[i] = goals[g, i] - q[i]
            _wrap(delta, periodic, period)
            gap = _norm(delta)
            if gap < best:
                best = gap
                best_goal = g
        if best <= goal_radius:
            points = _append(points, count, goals[best_goal])
            count += 1
            length += best
            status = REACHED
            break
        multilinear_point(values, shape, origin, spacing, periodic, strides, q, lower, frac, raw,
                          True)
        if _norm(raw) <= stall_speed:
            status = STALLED_FIELD
            break
        if hop_target >= 0:
            # finish a committed hop to a descent node before trusting the field again
            for i in range(dim):
                toward[i] = positions[hop_target, i] - q[i]
            _wrap(toward, periodic, period)
            distance = _norm(toward)
            for i in range(dim):
                move[i] = toward[i] if distance <= step else step * toward[i] / distance
            if distance <= step:
                hop_target = -1
            for i in range(dim):
                probe[i] = q[i] + move[i]
            if not _is_free(probe, free, shape, origin, spacing, periodic, strides, low, high):
                status = COLLISION
                break
            for i in range(dim):
                q[i] = probe[i]
            _wrap_position(q, periodic, low, period)
            length += _norm(move)
            points = _append(points, count, q)
            count += 1
            steps_taken += 1
            if steps_taken > max_steps:
                break
            continue
        _normalise(raw, floor, k1)
        scratch = (probe, lower, frac, raw)
        _rk4_stage(values, grid, q, half, k1, floor, scratch, k2)
        _rk4_stage(values, grid, q, half, k2, floor, scratch, k3)
        _rk4_stage(values, grid, q, step, k3, floor, scratch, k4)
        for i in range(dim):
            move[i] = step * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) / 6.0
            probe[i] = q[i] + move[i]
        if not _is_free(probe, free, shape, origin, spacing, periodic, strides, low, high):
            # slide: the largest part of the move (components dropped) that stays free; the
            # options by decreasing norm, ties in mask order (stable insertion sort)
            for mask in range(1, n_options + 1):
                for i in range(dim):
                    options[mask - 1, i] = move[i] if (mask >> i) & 1 else 0.0
                option_norm[mask - 1] = _norm(options[mask - 1])
                order[mask - 1] = mask - 1
            for a in range(1, n_options):
                key = order[a]
                b = a
                while b > 0 and option_norm[order[b - 1]] < option_norm[key]:
                    order[b] = order[b - 1]
                    b -= 1
                order[b] = key
            chosen = -1
            for a in range(n_options):
                for i in range(dim):
                    probe[i] = q[i] + options[order[a], i]
                if _is_free(probe, free, shape, origin, spacing, periodic, strides, low, high):
                    chosen = order[a]
                    break
            for i in range(dim):
                move[i] = options[chosen, i] if chosen >= 0 else 0.0
            slides += 1
        if hops_on and _norm(move) < 0.25 * step:
            # pinned: head for the node the discrete descent takes from the nearest node
            node = _nearest(q, shape, origin, spacing, periodic, strides)
            target = successors[node] if successors[node] >= 0 else node
            for i in range(dim):
                toward[i] = positions[target, i] - q[i]
            _wrap(toward, periodic, period)
            distance = _norm(toward)
            if distance > 1e-3 * step:
                for i in range(dim):
                    move[i] = min(step, distance) * toward[i] / distance
                hops += 1
                if distance > step:
                    hop_target = target
        for i in range(dim):
            probe[i] = q[i] + move[i]
        if _norm(move) < 1e-3 * step or not _is_free(
            probe, free, shape, origin, spacing, periodic, strides, low, high
        ):
            status = STALLED_WALL
            break
        steps_taken += 1
        if steps_taken > max_steps:
            break
        for i in range(dim):
            q[i] = probe[i]
        _wrap_position(q, periodic, low, period)
        length += _norm(move)
        points = _append(points, count, q)
        count += 1
    return points[:count], status, slides, hops, length, q
