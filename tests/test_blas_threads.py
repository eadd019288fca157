"""The on-line update's small factorisations run with BLAS on one thread (planners._blas):
OpenBLAS's own threads would compete with the planners' spinning worker for the cores."""

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

import planners._local_correction as lc
from planners import GridGraph, OnlinePlanner
from planners._blas import blas_on_one_thread


def _blas_threads():
    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


def test_the_context_sets_one_thread_and_restores_the_count():
    import scipy.linalg  # noqa: F401  (both OpenBLAS libraries loaded)

    with threadpool_limits(limits=2, user_api="blas"):
        assert set(_blas_threads()) == {2}
        with blas_on_one_thread():
            assert set(_blas_threads()) == {1}
        assert set(_blas_threads()) == {2}


def test_the_local_guess_factorises_on_one_blas_thread(monkeypatch):
    seen = []
    original = lc.factor_spd

    def recording(matrix, *args, **kwargs):
        seen.append(_blas_threads())
        return original(matrix, *args, **kwargs)

    monkeypatch.setattr(lc, "factor_spd", recording)
    graph = GridGraph((200, 200))  # the box (33^2 cells) within 1/32 of the free cells
    planner = OnlinePlanner(graph)
    planner.set_blocked(np.zeros(graph.n_nodes, dtype=bool))
    planner.set_sink(graph.n_nodes - 1)
    planner.set_source(graph.index(np.array([100, 100])))
    planner.update()
    with threadpool_limits(limits=2, user_api="blas"):  # as on a machine with 2 cores
        planner.set_source(graph.index(np.array([100, 101])))  # a plant move: the local box
        r = planner.update()
        assert set(_blas_threads()) == {2}  # restored after the update
    assert r.status == "converged" and r.info["local_cells"] > 0
    assert seen and all(set(threads) == {1} for threads in seen)
