"""Threads for the grid kernels: bands of rows (planes in 3-D) on a few worker threads.

The compiled kernels release the GIL (``nogil``), so Python threads run them in parallel on
disjoint bands of the grid; the calling thread takes the first band itself. A red-black
sweep's rows depend on their neighbours, which :mod:`planners._grid_bands` resolves without
locks, so a solve gives the same map bit for bit with any number of threads.

A band that its worker has not started by the time the caller finishes its own is run by the
caller (each job is claimed under a lock by whichever thread comes first): a worker still
waking from its sleep, or descheduled because another process has its core, then costs
nothing but the serial time. Before, the caller waited for it: with a benchmark on the other
core, a 512^2 serpentine's budgeted update waited 7 ms per hand-off (40 ms in all).

A cycle hands out work every 0.1-10 ms with serial coarse-level work in between. A worker
that blocks on a condition variable between two hand-offs lets its core go idle, and on this
project's VM waking it again took 0.1-3 ms (a no-op round trip through a
``ThreadPoolExecutor``: median 30 us, max 3 ms), which ate most of the gain at 512^2. So a
worker first spins on a flag for up to :data:`SPIN_SECONDS` (an atomic load and a ``pause``
in compiled code, without the GIL) and only then sleeps: 1024^2 random blocks 0.418 ->
0.362 s, 512^2 0.110 -> 0.098 s (A/B against the executor, min of 4).

The default is the number of cores this process may use (its CPU affinity, capped by a
control group's CPU quota); ``PLANNERS_NUM_THREADS`` or
:func:`set_num_threads` changes it (1: no threads at all). Several Python threads may solve
at once: while one of them holds the workers, the others run their bands themselves.
"""

import os
import platform
import threading
import time

import numpy as np
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

from ._jit import njit

__all__ = ["bands", "get_num_threads", "run_bands", "set_num_threads"]

ENV = "PLANNERS_NUM_THREADS"
#: how long an idle worker spins before it sleeps
SPIN_SECONDS = 0.005

_lock = threading.Lock()
_state = {"threads": None, "workers": None}


# --- the thread count -------------------------------------------------------------------
def _parse_threads(value, name):
    try:
        n = int(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive integer, got {value!r}") from None
    if (isinstance(value, float) and value != n) or n < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return n


#: where Linux control groups state a CPU quota (v2; v1: quota and period apart)
CGROUP_V2 = "/sys/fs/cgroup/cpu.max"
CGROUP_V1 = ("/sys/fs/cgroup/cpu/cpu.cfs_quota_us", "/sys/fs/cgroup/cpu/cpu.cfs_period_us")


def _read(path):
    try:
        with open(path, encoding="ascii") as file:
            return file.read().split()
    except OSError:
        return None


def cpu_quota(v2=CGROUP_V2, v1=CGROUP_V1):
    """Cores the process's control group may use (``docker --cpus``), or None if unlimited
    or unknown. Spinning workers on more threads than that would only take turns."""
    fields = _read(v2)
    if fields is None:
        quota, period = _read(v1[0]), _read(v1[1])
        fields = quota + period if quota and period else None
    try:
        quota, period = float(fields[0]), float(fields[1])  # "max" (v2) is no limit
    except (TypeError, ValueError, IndexError):
        return None
    return quota / period if quota > 0 and period > 0 else None


def _default_threads():
    env = os.environ.get(ENV)
    if env:
        return _parse_threads(env, f"the environment variable {ENV}")
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    quota = cpu_quota()
    return max(1, min(cores, int(quota))) if quota is not None else cores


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
        workers, _state["workers"] = _state["workers"], None
    if workers is not None:
        workers.stop()


# --- spinning without the GIL -----------------------------------------------------------
_MACHINE = platform.machine().lower()


@intrinsic
def _load_acquire(typingctx, flags, index):
    """flags[index] as an atomic load (acquire): a plain load would be hoisted out of the
    spin loop, since nothing in the loop writes it."""

    def codegen(context, builder, signature, args):
        array = context.make_array(signature.args[0])(context, builder, args[0])
        pointer = builder.gep(array.data, [args[1]])
        return builder.load_atomic(pointer, ordering="acquire", align=8)

    return types.int64(flags, index), codegen


@intrinsic
def _cpu_relax(typingctx):
    """The CPU's spin-wait hint (``pause`` on x86, ``yield`` on ARM), or nothing."""

    def codegen(context, builder, signature, args):
        module = builder.module
        if _MACHINE in ("x86_64", "amd64"):
            pause = cgutils.get_or_insert_function(
                module, ir.FunctionType(ir.VoidType(), []), "llvm.x86.sse2.pause")
            builder.call(pause, [])
        elif _MACHINE in ("aarch64", "arm64"):
            hint = cgutils.get_or_insert_function(
                module, ir.FunctionType(ir.VoidType(), [ir.IntType(32)]), "llvm.aarch64.hint")
            builder.call(hint, [ir.Constant(ir.IntType(32), 1)])  # YIELD
        return context.get_dummy_value()

    return types.void(), codegen


@njit
def _spin_while_equal(flags, index, value, spins):
    """Spin until flags[index] != value, at most ``spins`` times; whether it changed."""
    for _ in range(spins):
        if _load_acquire(flags, index) != value:
            return True
        _cpu_relax()
    return _load_acquire(flags, index) != value


def _spins_for(seconds):
    """How many spins of :func:`_spin_while_equal` take about ``seconds``."""
    flag = np.zeros(1, dtype=np.int64)
    _spin_while_equal(flag, 0, 0, 10)  # compile (or load from the cache) first
    start = time.perf_counter()
    _spin_while_equal(flag, 0, 0, 20_000)
    per_spin = max((time.perf_counter() - start) / 20_000, 1e-9)
    return max(int(seconds / per_spin), 1)


class _Workers:
    """``n`` worker threads, each with a job slot, a request counter ``go[k]`` and the
    counter of the last request it finished, ``done[k]``."""

    def __init__(self, n):
        self.n = n
        self.go = np.zeros(n, dtype=np.int64)
        self.done = np.zeros(n, dtype=np.int64)
        self.jobs = [None] * n
        self.errors = [None] * n
        self.claims = [threading.Lock() for _ in range(n)]  # who takes job k: worker or caller
        self.stolen = 0  # bands the caller ran itself (a worker not started in time)
        self.busy = threading.Lock()  # one caller at a time owns the workers
        self.stopped = False
        self.wakeup = threading.Condition()
        self.spins = _spins_for(SPIN_SECONDS)
        self.pid = os.getpid()
        self.threads = [threading.Thread(target=self._loop, args=(k,), daemon=True,
                                         name=f"planners-{k + 1}") for k in range(n)]
        for t in self.threads:
            t.start()

    def _loop(self, k):
        seen = 0
        while True:
            if not _spin_while_equal(self.go, k, seen, self.spins):
                with self.wakeup:
                    while self.go[k] == seen:
                        self.wakeup.wait()
            seen = int(self.go[k])
            if seen < 0:
                return
            job = self._claim(k)
            if job is None:  # the caller ran it (and marked it done) while this one woke
                continue
            self._run_job(k, job)

    def _claim(self, k):
        """Take job ``k`` (None if it is taken already): exactly one thread runs it."""
        with self.claims[k]:
            job, self.jobs[k] = self.jobs[k], None
        return job

    def _run_job(self, k, job):
        """Run a claimed job and mark its own request done (not the request counter the
        worker last read: a worker that slept through a stolen job may take the next one)."""
        kernel, args, request = job
        try:
            kernel(*args)
        except BaseException as error:  # handed to the caller by run()
            self.errors[k] = error
        self.done[k] = request

    def run(self, kernel, args, spans):
        """Bands 1.. on the workers, band 0 here; None if another caller holds them."""
        if not self.busy.acquire(blocking=False):
            return None
        try:
            if self.stopped:  # replaced by set_num_threads while this caller held them
                return None
            for k, span in enumerate(spans[1:]):
                self.errors[k] = None  # (before the job: a worker may take it at once)
                self.jobs[k] = (kernel, (*args, *span), int(self.go[k]) + 1)
            with self.wakeup:
                for k in range(len(spans) - 1):
                    self.go[k] += 1
                self.wakeup.notify_all()
            try:
                first = kernel(*args, *spans[0])
            finally:
                self._finish(len(spans) - 1)  # every band, also on an error
            for error in self.errors[: len(spans) - 1]:
                if error is not None:
                    raise error
            return [first] + [None] * (len(spans) - 1)
        finally:
            self.busy.release()

    def _finish(self, n_jobs):
        """Wait for jobs ``0..n_jobs-1``; one that no worker has started yet runs here."""
        for k in range(n_jobs):
            job = self._claim(k)
            if job is not None:
                self.stolen += 1
                self._run_job(k, job)
            while not _spin_while_equal(self.done, k, self.go[k] - 1, self.spins):
                time.sleep(1e-4)

    def stop(self):
        """End the threads, after the caller that holds them (if any) is done."""
        with self.busy:
            self.stopped = True
            with self.wakeup:
                self.go[:] = -1
                self.wakeup.notify_all()


def _workers(n):
    """At least ``n`` workers, made again after a fork (threads do not survive one)."""
    with _lock:
        workers = _state["workers"]
        if workers is None or workers.pid != os.getpid() or workers.n < n:
            if workers is not None and workers.pid == os.getpid():
                workers.stop()
            workers = _Workers(max(n, get_num_threads() - 1))
            _state["workers"] = workers
        return workers


def _after_fork_in_child():
    """A forked child has none of the parent's threads, and a lock another thread held may
    stay held: start afresh."""
    global _lock
    _lock = threading.Lock()
    _state["workers"] = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)


# --- the public part ----------------------------------------------------------------------
def run_bands(kernel, args, spans):
    """``kernel(*args, *span)`` for each ``span`` (e.g. ``(lo, hi)``) in ``spans``, in
    parallel. Every call has finished when this returns, also on an error. Returns the
    first band's result (the bands' own results, if any, are dropped)."""
    if len(spans) > 1:
        result = _workers(len(spans) - 1).run(kernel, args, spans)
        if result is not None:
            return result[0]
    first = kernel(*args, *spans[0])  # one band, or the workers are someone else's
    for span in spans[1:]:
        kernel(*args, *span)
    return first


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
