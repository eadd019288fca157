"""The on-line update's small factorisations run with BLAS on one thread (planners._blas):
OpenBLAS's own threads would compete with the planners' spinning worker for the cores."""

import numpy as np
import pytest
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


def test_interleaved_blocks_of_two_threads_restore_the_count():
    # A enters, B enters, A leaves, B leaves: with a save/restore per block B would restore
    # A's limit of one thread and leave it for good
    import threading

    import scipy.linalg  # noqa: F401

    a_in, b_in, a_out = threading.Event(), threading.Event(), threading.Event()
    inside = {}

    def thread_a():
        with blas_on_one_thread():
            a_in.set()
            b_in.wait(5)
        a_out.set()

    def thread_b():
        a_in.wait(5)
        with blas_on_one_thread():
            b_in.set()
            a_out.wait(5)
            inside["b"] = _blas_threads()  # A has left, B is still inside

    # (no outer threadpool_limits here: a limit the main thread holds is not what worker
    # threads read back, so the test runs on the machine's own default count)
    default = _blas_threads()
    if min(default) < 2:
        pytest.skip("BLAS runs on one thread here already")
    threads = [threading.Thread(target=thread_a), threading.Thread(target=thread_b)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    assert set(inside["b"]) == {1}
    assert _blas_threads() == default
