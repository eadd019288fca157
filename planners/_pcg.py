"""Preconditioned conjugate gradients over a multigrid hierarchy, for grids and graphs.

:func:`pcg` runs on the finest level of either solver (the grid's structured level or a CSR
level) with the hierarchy's cycle as the preconditioner (flexible CG for the K-cycle); it
reports the true residual, restarting from it when the recurrence drifts, and stops at a
deadline with the iteration that passes it. :func:`scale_start` scales a warm start to its
best multiple first.
"""

import numpy as np

from ._cg_vectors import (  # the CG vector kernels (threaded for long vectors)
    all_zero,
    axpy,
    cg_update,
    dot,
    dot2,
    residual_step,
    residual_step_keep,
    scale_step,
)

__all__ = ["PCG_ITERATION_CAP", "pcg", "scale_start"]


PCG_ITERATION_CAP = 1000


def scale_start(x, b, r, rr):
    """Scale a non-zero start ``x`` (in place, with its residual ``r = b - A x``) by the
    factor that minimises the energy norm of its error, and return the new ``r . r``.

    The error's energy ``|x* - a x|_A^2 = x*.b - 2 a x.b + a^2 x.A x`` is least at
    ``a = x.b / x.A x``, where ``A x = b - r``: the scaled start is never worse in that norm
    than the start itself (a = 1) or a cold start (a = 0), which is the norm CG minimises.
    A warm start after an obstacle move that redirects the flow globally (the arm's
    configuration space with a drifting sphere: residual 14 times the right-hand side's, a
    = 0.006) would otherwise cost more iterations than a cold start. Where the start is
    good (a plant move) a is ~1 and the scaling changes little; it costs two passes (3-4 ms at
    128^3 on 2 threads, against ~30 ms per iteration).
    """
    xb, xr = dot2(x, b, r)
    xax = xb - xr
    if not xax > 0.0:  # x in the null space (a constant) or lost to round-off: keep it
        return rr
    return scale_step(x, r, b, xb / xax)  # b - A (a x) = a r + (1 - a) b


def pcg(level, hierarchy, b, x, rtol, max_iter, deadline, restarts=3, zero=None):
    """Preconditioned conjugate gradients on ``level`` (the finest), in place on ``x``.

    The recurrence residual can drift from the true one; when the recurrence says converged
    but the true residual ``b - A x`` does not, CG restarts from the true residual (at most
    ``restarts`` times). If a restart no longer halves the true residual, the map has hit the
    floating-point floor of its own size (a long maze: activities ~1e5 with differences ~1
    carry only ~1e-11 absolute precision per node) and the status is ``"stagnated"``.

    ``max_iter`` None means at most :data:`PCG_ITERATION_CAP` iterations: a safety net (a
    working hierarchy needs 5-30), so that a preconditioner broken by a bad level ends with
    the status "max_iter" instead of a loop that never returns.

    A non-zero start is first scaled to its best multiple in the energy norm
    (:func:`scale_start`), so that a warm start is never worse than a cold one in that norm.
    ``zero``: whether ``x`` is known to be all zero (None: look; a cold start's scan of
    every entry took ~1.8 ms at 1024^2).

    ``deadline``: a ``time.perf_counter()`` (None: none). No preconditioner application
    starts that would end past it by ``hierarchy.fits_before`` (the last cycle's time),
    and none after it; a direction made is always used for its step, even where its cycle
    ended past the deadline. The status is then ``"time_budget"``.

    Returns (iterations, status, relative residual of the final x).
    """
    if max_iter is None:
        max_iter = PCG_ITERATION_CAP
    n = b.size
    r, z, q, p, r_old = hierarchy.cg_vectors(n)  # kept between solves: no page faults
    # from x = 0 (a cold start) the residual b - A x is b itself, bit for bit (every product
    # with a zero is a zero; only a -0.0 in b could come back as +0.0, and right-hand sides
    # built by Problem hold none): a copy instead of a pass of the stencil and a dot
    zero_start = all_zero(x) if zero is None else bool(zero)
    start_rr = None  # a warm start's r . r, from the pass that gives b . b
    if zero_start:
        bb = dot(b, b)
    else:
        start_rr, bb = level.residual_norms(x, b, r)
    bnorm = np.sqrt(bb)
    if bnorm == 0.0:
        return 0, "converged", 0.0
    target = (rtol * bnorm) ** 2
    iterations = 0
    flexible = hierarchy.flexible  # nonlinear/rounded preconditioner: flexible CG
    previous = np.inf
    true_rr = None  # ||b - A x||^2 while r holds the true residual of the current x
    first_pass = True
    for _ in range(restarts + 1):
        status = "converged"
        if zero_start:
            r[:] = b
            rr = true_rr = bb
            zero_start = False
        else:
            if start_rr is None:
                start_rr = level.residual_norms(x, b, r)[0]
            rr = true_rr = start_rr
            start_rr = None
            if first_pass and rr > target:
                rr = true_rr = scale_start(x, b, r, rr)
        first_pass = False
        if rr <= target or rr > 0.25 * previous:
            break  # done, or the last restart did not halve the true residual
        if not hierarchy.fits_before(deadline):
            # no time for an iteration: not even its direction is made (the first cycle
            # also makes the levels an on-line update deferred: ~4 ms at 256^2, ~40 at 1024^2)
            status = "time_budget"
            break
        true_rr = None  # x and r are about to change
        previous = rr
        hierarchy.precondition(r, p)  # the first direction is z = B r itself: no copy
        rz = dot(r, p)
        while True:
            if iterations >= max_iter:
                status = "max_iter"
                break
            # no deadline check here: a direction made is always used, even where its cycle
            # ended past the deadline (dropping it would leave a budget shorter than one
            # cycle with no progress at all); whether the next cycle fits is asked below
            pq = level.matvec(p, q)
            if pq <= 0.0:  # breakdown: p in the null space (only by round-off)
                break
            alpha = rz / pq
            # r -= alpha q now, x += alpha p together with the next direction (same numbers,
            # one pass over p fewer): x is only read again after the loop
            if flexible:
                rr = residual_step_keep(r, q, alpha, r_old)
            else:
                rr = residual_step(r, q, alpha)
            iterations += 1
            if rr <= target:
                axpy(x, p, alpha)
                break
            # out of iterations or time: stop before the next preconditioner application,
            # whose direction would never be used (a budgeted on-line update of k cycles then
            # costs k applications after the first, not k + 1), or would end past the budget
            out_of_iterations = iterations >= max_iter
            if out_of_iterations or not hierarchy.fits_before(deadline):
                axpy(x, p, alpha)
                status = "max_iter" if out_of_iterations else "time_budget"
                break
            hierarchy.precondition(r, z)
            if flexible:
                rz_new, z_r_old = dot2(z, r, r_old)
                beta = (rz_new - z_r_old) / rz
            else:
                rz_new = dot(r, z)
                beta = rz_new / rz
            cg_update(x, p, z, alpha, beta)
            rz = rz_new
        if status != "converged":
            break
    if true_rr is None:  # the loop ended on the recurrence (max_iter, budget, last restart)
        true_rr = level.residual_norms(x, b, r)[0]
    # else the restart check just computed b - A x for this very x: no second residual
    residual = float(np.sqrt(true_rr) / bnorm)
    if status == "converged" and residual > rtol:
        status = "stagnated"
    return iterations, status, residual
