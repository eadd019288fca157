"""BLAS on one thread while the planners run their own threads.

The local first guesses of on-line updates factorise small banded or sparse systems
(:mod:`planners._spd_factor`: LAPACK's banded Cholesky, SuperLU) right after the grid
kernels have handed work to the planners' worker thread, which then spins for up to
``planners._threads.SPIN_SECONDS`` on the other core. OpenBLAS's own threads (numpy and
scipy each load an OpenBLAS) compete with it for that core, and with any other process
there. Measured (2-core machine, a busy loop on the other core): the banded factor and solve
of a 30 x 30 box 3.99 ms (median of 60) with OpenBLAS's two threads against 0.32 ms on one,
max 55 against 0.7 ms; a ball of 858 cells with bandwidth 41 0.29 ms on one thread against a
median 1.4 ms and single calls of 0.9-6.8 s on two. Factorising a 300 000-node grid system
with SuperLU took the same time either way (1.7-1.9 s).

threadpoolctl sets and restores the thread count of every BLAS library loaded in the
process (~30 us for the pair). The limit is process-wide: BLAS calls of other Python threads
in that window run on one thread too. Nested or concurrent blocks (two planners updated from
two threads) share one limit, set by the first to enter and undone by the last to leave, so
that no interleaving of their exits leaves BLAS on one thread for good.
"""

import contextlib
import threading

__all__ = ["blas_on_one_thread"]

_lock = threading.Lock()
_state = {"controller": None, "depth": 0, "limit": None}


@contextlib.contextmanager
def blas_on_one_thread():
    """A context manager: the loaded BLAS libraries on one thread inside it."""
    with _lock:
        if _state["depth"] == 0:
            if _state["controller"] is None:
                import scipy.linalg  # noqa: F401  (loads scipy's OpenBLAS: it must be seen)
                from threadpoolctl import ThreadpoolController

                _state["controller"] = ThreadpoolController()
            _state["limit"] = _state["controller"].limit(limits=1, user_api="blas")
        _state["depth"] += 1
    try:
        yield
    finally:
        with _lock:
            _state["depth"] -= 1
            if _state["depth"] == 0:
                _state["limit"].restore_original_limits()
                _state["limit"] = None
