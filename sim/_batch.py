"""Batches of closed-loop runs over parameter grids, on several cores.

The compiled kernel releases the GIL, so a thread pool runs compiled tasks in parallel with no
pickling; a process pool is there for tasks that need the Python engine (a learned Φ̂, say).
Each task gets its own deep copy of its controller (controllers carry the integrator state),
so tasks may share one controller object.
"""

from __future__ import annotations

import copy
import itertools
import sys
from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

from sim._checks import as_count
from sim._loop import simulate

__all__ = ["BACKENDS", "parameter_grid", "run_batch"]

BACKENDS = ("threads", "processes")


def parameter_grid(**axes) -> list[dict]:
    """The Cartesian product of named value lists, in order (the last axis varies fastest).

    ``parameter_grid(feedback_gain=[1, 10], control_period=[0.01, 0.05])`` gives four dicts.
    """
    for name, values in axes.items():
        if isinstance(values, (str, bytes)) or not hasattr(values, "__iter__"):
            raise TypeError(f"{name} must be a sequence of values")
    names = list(axes)
    return [dict(zip(names, combo, strict=True))
            for combo in itertools.product(*(list(axes[n]) for n in names))]


def _run_task(task):
    task = dict(task)
    task["controller"] = copy.deepcopy(task["controller"])
    return simulate(**task)


def run_batch(tasks, n_jobs: int = 2, progress: bool = True, backend: str = "threads"):
    """Run many :func:`~sim.simulate` calls; results in the order of ``tasks``.

    Parameters
    ----------
    tasks : sequence of dict
        Keyword arguments of :func:`~sim.simulate` (``plant``, ``controller``,
        ``initial_state``, ``duration`` and any options).
    n_jobs : int, default 2
        Workers (this machine has 2 cores); 1 runs in the calling thread.
    progress : bool, default True
        Show a tqdm bar (only when stderr is a terminal).
    backend : {"threads", "processes"}, default "threads"
        Threads suit compiled runs (the kernel releases the GIL); processes suit runs in the
        Python engine (tasks must then be picklable).

    Returns
    -------
    list of SimulationResult
    """
    from tqdm.auto import tqdm

    tasks = list(tasks)
    for i, task in enumerate(tasks):
        if not isinstance(task, Mapping):
            raise TypeError(f"tasks[{i}] must be a dict of simulate() arguments")
        missing = {"plant", "controller", "initial_state", "duration"} - set(task)
        if missing:
            raise ValueError(f"tasks[{i}] lacks {sorted(missing)}")
    n_jobs = as_count(n_jobs, "n_jobs")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    bar = tqdm(total=len(tasks), disable=not progress or not sys.stderr.isatty(),
               desc="simulations")
    try:
        if n_jobs == 1:
            results = []
            for task in tasks:
                results.append(_run_task(task))
                bar.update()
            return results
        pool_type = ThreadPoolExecutor if backend == "threads" else ProcessPoolExecutor
        with pool_type(max_workers=n_jobs) as pool:
            futures = [pool.submit(_run_task, task) for task in tasks]
            for future in futures:
                future.add_done_callback(lambda _f: bar.update())
            return [future.result() for future in futures]
    finally:
        bar.close()
