"""The network's own relaxation: activity spreading step by step (Section 4).

Each neuron of the geometry-discretizing layer integrates the activity differences with its
neighbours plus its external inflow (plant) or outflow (goal):

    da/dt = -L a + s,        a <- a + rate * (s - L a)      (explicit Euler)

Explicit Euler is stable when ``rate * lambda_max(L) < 2``; since ``lambda_max <= 2 max(D)``
(Gershgorin), any ``rate < 1 / max(D)`` is stable; the default is ``0.95 / max(D)``. With pure
Neumann walls ``s`` sums to zero on each component, so the dynamics preserve each component's mean
activity and converge to the equilibrium map plus that mean; the map is then normalised exactly
like the solver's (minimum 0 on each reached component), so the two are directly comparable.
With Dirichlet walls the clamped nodes simply stay at their values.
"""

import time

import numpy as np

from ._result import ActivityResult
from ._solve import Problem, check_inputs, stop_message, unreachable_result
from ._sources import free_source_info

__all__ = ["relax"]

#: default step as a fraction of the stability bound 1/max(D): strictly inside, because on a
#: bipartite regular graph (an even periodic grid) lambda_max = 2 max(D) exactly and the
#: checkerboard mode would never decay at the bound itself
DEFAULT_RATE_FRACTION = 0.95


def relax(
    graph,
    source,
    sink,
    blocked=None,
    *,
    rate=None,
    steps=1000,
    initial=None,
    boundary="neumann",
    rtol=None,
    check_every=50,
):
    """Relax the spreading dynamics for a number of explicit Euler steps.

    Parameters
    ----------
    graph, source, sink, blocked, boundary
        As for :func:`solve_activity`.
    rate : float, optional
        Step size ``dt``; default ``0.95 / max(D)``. Must be in ``(0, 1 / max(D))``, the
        range where explicit Euler is stable on every graph (see module notes).
    steps : int, default 1000
        Maximum number of steps.
    initial : ndarray of shape (n_nodes,), optional
        Starting activity (a previous map); default zero.
    rtol : float, optional
        Stop early once the relative residual ``||s - L a|| / ||s||`` is below ``rtol``
        (checked every ``check_every`` steps).

    Returns
    -------
    ActivityResult
        ``method="relax"``, ``iterations`` = steps taken, ``status`` "converged" (residual
        below ``rtol``) or "max_iter"; ``info["residual_history"]`` the residual at each check.
    """
    start = time.perf_counter()
    graph, source_w, sink_w, blocked = check_inputs(graph, source, sink, blocked, boundary)
    if not isinstance(steps, int | np.integer) or steps < 0:
        raise ValueError(f"steps must be a non-negative int, got {steps!r}")
    if not isinstance(check_every, int | np.integer) or check_every < 1:
        raise ValueError(f"check_every must be a positive int, got {check_every!r}")
    if rtol is not None and not (np.isfinite(rtol) and rtol > 0):
        raise ValueError(f"rtol must be positive, got {rtol!r}")
    problem = Problem(graph, source_w, sink_w, blocked, boundary)
    if not problem.reachable:
        return unreachable_result(problem, "relax", time.perf_counter() - start)
    op = problem.operator
    nodes = op.nodes
    a_matrix = op.csr()
    d_max = float(op.diagonal[nodes].max()) if nodes.size else 0.0
    limit = 1.0 / d_max if d_max > 0 else 1.0
    if rate is None:
        rate = DEFAULT_RATE_FRACTION * limit
    elif not (np.isfinite(rate) and 0 < rate < limit):
        raise ValueError(
            f"rate must be in (0, 1/max(D)) = (0, {limit:.4g}) for stability, got {rate!r}"
        )
    b = problem.rhs[nodes]
    if initial is None:
        a = np.zeros(nodes.size)
    else:
        init = np.asarray(initial, dtype=float).reshape(-1)
        if init.shape != (graph.n_nodes,) or not np.all(np.isfinite(init)):
            raise ValueError(f"initial must be a finite array of shape ({graph.n_nodes},)")
        a = init[nodes].copy()
    bnorm = float(np.linalg.norm(b)) or 1.0
    history = []
    status = "max_iter"
    taken = 0
    for taken in range(1, steps + 1):
        r = b - a_matrix @ a
        a += rate * r
        if rtol is not None and taken % check_every == 0:
            res = float(np.linalg.norm(b - a_matrix @ a) / bnorm)
            history.append(res)
            if res <= rtol:
                status = "converged"
                break
    residual = float(np.linalg.norm(b - a_matrix @ a) / bnorm)
    if rtol is not None and residual <= rtol:
        status = "converged"
    x = np.zeros(graph.n_nodes)
    x[nodes] = a
    # (without rtol the steps asked for are what ends the run: nothing fell short)
    stopped = "" if rtol is None else stop_message(status, rtol, taken, residual)
    return ActivityResult(
        activity=problem.activity(x),
        reached=problem.reached,
        reachable=True,
        status=status,
        message="; ".join(m for m in (stopped, problem.message) if m),
        residual=residual,
        iterations=taken if steps else 0,
        seconds=time.perf_counter() - start,
        method="relax",
        blocked=blocked,
        boundary=boundary,
        source=problem.source,
        sink=problem.sink,
        graph=graph,
        info={"rate": rate, "residual_history": history, **free_source_info(source)},
    )
