"""Threads for the grid kernels: bands of rows (planes in 3-D) on a small thread pool.

The compiled kernels release the GIL (``nogil``), so Python threads run them in parallel on
disjoint bands of the grid; the calling thread takes the first band itself. A red-black
sweep's rows depend on their neighbours, which :mod:`planners._multigrid` resolves without
locks (each band stops short of its edges; the seams are finished afterwards), so a solve
gives the same map bit for bit with any number of threads.

The default is the number of cores this process may use; ``PLANNERS_NUM_THREADS`` or
:func:`set_num_threads` changes it (1: no threads at all).
"""

import os
import threading
from concurrent.futures import ThreadPoolExecutor

__all__ = ["get_num_threads", "set_num_threads", "run_bands", "bands"]

ENV = "PLANNERS_NUM_THREADS"

_lock = threading.Lock()
_state = {"threads": None, "pool": None, "pid": None}


def _parse_threads(value, name):
    try:
        n = int(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive integer, got {value!r}") from None
    if isinstance(value, float) and value != n:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    if n < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return n


def _default_threads():
    env = os.environ.get(ENV)
    if env:
        return _parse_threads(env, f"the environment variable {ENV}")
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def get_num_threads():
    """Threads the grid kernels use (see :func:`set_num_threads`)."""
    if _state["threads"] is None:
        _state["threads"] = _default_threads()
    return _state["threads"]


def set_num_threads(n):
    """Use ``n`` threads (>= 1) for the grid kernels from now on; results do not change."""
    n = _parse_threads(n, "n")
    with _lock:
        _state["threads"] = n
        pool = _state["pool"]
        _state["pool"] = None
    if pool is not None:
        pool.shutdown(wait=True)


def _pool():
    """The worker pool (threads - 1 workers), made again after a fork or a thread change."""
    with _lock:
        pool = _state["pool"]
        if pool is None or _state["pid"] != os.getpid():
            workers = max(get_num_threads() - 1, 1)
            pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="planners")
            _state["pool"], _state["pid"] = pool, os.getpid()
        return pool


def run_bands(kernel, args, spans):
    """``kernel(*args, *span)`` for each ``span`` (e.g. ``(lo, hi)``) in ``spans``, in
    parallel; returns their results in order. Every call has finished when this returns, also
    on an error."""
    if len(spans) == 1:
        return [kernel(*args, *spans[0])]
    pool = _pool()
    futures = [pool.submit(kernel, *args, *span) for span in spans[1:]]
    try:
        first = kernel(*args, *spans[0])
    finally:
        rest = [f.result() for f in futures]  # wait for all before anything else runs
    return [first, *rest]


def bands(n_rows, cells_per_row, min_rows, min_cells=1 << 15):
    """Split rows ``0..n_rows`` into bands of at least ``min_rows`` rows and ``min_cells``
    cells, one per thread at most, with boundaries at even rows (a 2 x 2 block of cells never
    straddles two bands). One band when threads would not pay."""
    threads = get_num_threads()
    k = min(threads, n_rows // max(min_rows, 1), (n_rows * cells_per_row) // min_cells)
    while k > 1:
        edges = [2 * ((i * n_rows) // (2 * k)) for i in range(k)] + [n_rows]
        spans = list(zip(edges[:-1], edges[1:], strict=True))
        thinnest = min(hi - lo for lo, hi in spans)
        if thinnest >= min_rows and thinnest * cells_per_row >= min_cells:
            return spans
        k -= 1  # rounding to even rows made a band too thin
    return [(0, n_rows)]
