"""The work-buffer pool: a buffer is handed out again only when no array uses it, and solves
free their grid-sized arrays at once (no reference cycles), so a second solve of the same
grid takes all of them from the pool once it has settled."""

import gc
import threading

import numpy as np
import pytest

from planners import GridGraph, OnlinePlanner, solve_activity
from planners import _buffers as bf
from planners._jit import njit

MIB = 1 << 20


def test_a_buffer_is_reused_only_after_every_array_made_from_it_is_gone():
    pool = bf.BufferPool()
    a = pool.empty((512, 256))  # 1 MiB of float64
    view = a[3:, ::2]
    del a
    b = pool.empty(MIB // 8)
    assert not np.shares_memory(b, view)  # the view still uses the first buffer
    del view
    c = pool.empty(MIB, np.uint8)
    assert pool.hits == 1 and pool.misses == 2
    assert c.shape == (MIB,) and c.dtype == np.uint8
    assert not np.shares_memory(b, c)


def test_zeros_are_zero_after_reuse_and_sizes_never_mix():
    pool = bf.BufferPool()
    a = pool.empty(MIB // 8)
    a[:] = 7.0
    del a
    z = pool.zeros((MIB // 16, 2))
    assert pool.hits == 1 and z.shape == (MIB // 16, 2) and not z.any()
    del z
    other = pool.zeros(MIB // 8 + 1)  # one element more: another size, a new buffer
    assert pool.misses == 2 and other.size == MIB // 8 + 1


def test_small_arrays_come_from_numpy():
    pool = bf.BufferPool()
    a = pool.zeros(10, np.int32)
    assert a.dtype == np.int32 and a.base is None and pool.misses == pool.hits == 0


def test_an_array_a_compiled_kernel_returns_keeps_its_buffer():
    @njit
    def tail(x):
        return x[1:]

    pool = bf.BufferPool()
    a = pool.zeros(MIB // 8)
    t = tail(a)
    del a
    b = pool.zeros(MIB // 8)
    assert not np.shares_memory(b, t)


def test_free_buffers_are_capped_least_recently_used_first():
    pool = bf.BufferPool(max_free_bytes=2 * MIB)
    arrays = [pool.empty(MIB, np.uint8) for _ in range(3)]
    first = id(arrays[0].base)
    del arrays
    assert pool.free_bytes() == 3 * MIB  # only a new buffer trims
    big = pool.empty(2 * MIB, np.uint8)
    # room for the new one: two of the three 1 MiB buffers go, the oldest first
    assert pool.free_bytes() <= 2 * MIB and big.nbytes == 2 * MIB
    assert all(id(b) != first for b in pool._buffers[MIB])


def test_release_drops_free_buffers_and_keeps_used_ones():
    pool = bf.BufferPool()
    kept = pool.zeros(MIB // 8)
    dropped = pool.zeros(MIB // 4)
    del dropped
    pool.release()
    assert pool.free_bytes() == 0
    kept[:] = 1.0  # still valid
    assert list(pool._buffers) == [MIB]


def test_bad_cap():
    with pytest.raises(ValueError, match="max_free_bytes"):
        bf.BufferPool(max_free_bytes=-1)


def test_threads_never_share_a_buffer_in_use():
    pool = bf.BufferPool()
    clashes = []

    def work(k):
        for _ in range(50):
            a = pool.empty(MIB // 8)
            a.fill(k)
            if not (a == k).all():
                clashes.append(k)
            del a  # before the next request: one buffer per thread at a time

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not clashes
    assert pool.misses <= 4  # at most one buffer per thread at a time


def _garbage_after(run):
    """Objects that only the garbage collector would free after ``run()``."""
    run()
    gc.collect()
    gc.disable()
    gc.set_debug(gc.DEBUG_SAVEALL)
    try:
        run()
        gc.collect()
        return [type(o).__name__ for o in gc.garbage]
    finally:
        gc.garbage.clear()
        gc.set_debug(0)
        gc.enable()


@pytest.mark.parametrize("shape", [(128, 128), (16, 16, 16)])
def test_solves_free_their_arrays_without_the_garbage_collector(shape):
    # a cycle (the banded kernels' reference back to their level did) keeps a solve's
    # grid-sized arrays until the collector runs: the next solve cannot reuse them
    blocked = np.zeros(shape, dtype=bool)
    blocked[(slice(4, -4),) * (len(shape) - 1) + (shape[-1] // 2,)] = True
    g = GridGraph(shape)
    flat = blocked.reshape(-1)
    src, snk = 0, g.n_nodes - 1

    def cold():
        solve_activity(g, src, snk, blocked=flat, rtol=1e-8)

    def online():
        planner = OnlinePlanner(g)
        planner.set_blocked(flat)
        planner.set_source(src)
        planner.set_sink(snk)
        planner.update()
        moved = flat.copy()
        moved[g.n_nodes // 2 + 3] = True
        planner.set_blocked(moved)
        planner.update()
        planner.set_source(1)
        planner.update()

    assert _garbage_after(cold) == []
    assert _garbage_after(online) == []


def test_repeated_cold_solves_take_their_pooled_arrays_from_free_buffers():
    g = GridGraph((512, 512))  # grid-sized arrays of 2 MiB: pooled
    blocked = np.zeros(g.shape, dtype=bool)
    blocked[40:400, 256] = True
    # two solves to settle: which buffer an array takes depends on what the last solve left
    # in use (its map is freed after the next solve has begun)
    for _ in range(2):
        solve_activity(g, 0, g.n_nodes - 1, blocked=blocked.reshape(-1), rtol=1e-8)
    misses, hits = bf.POOL.misses, bf.POOL.hits
    solve_activity(g, 0, g.n_nodes - 1, blocked=blocked.reshape(-1), rtol=1e-8)
    assert bf.POOL.misses == misses and bf.POOL.hits > hits


def test_release_buffers_is_public_and_frees_the_planners_pool():
    import planners

    keep = bf.POOL.zeros(MIB // 8)
    gone = bf.POOL.zeros(MIB // 8 + 8)
    del gone
    planners.release_buffers()
    assert bf.POOL.free_bytes() == 0 and keep.nbytes == MIB


def test_a_planner_left_with_deferred_levels_frees_them_without_the_collector():
    # an obstacle moving in a maze needs no cycle: the levels below stay deferred, and what
    # the hierarchy keeps for them must not refer back to it
    from planners import serpentine_maze

    blocked = serpentine_maze(128, corridor=8, wall=2)
    graph = GridGraph(blocked.shape)

    def moves():
        planner = OnlinePlanner(graph)
        planner.set_source(0)
        planner.set_sink(graph.n_nodes - 1)
        for column in (60, 61, 60):
            mask = blocked.copy()
            mask[44, column] = True
            planner.set_blocked(mask.reshape(-1))
            planner.update()
        assert not planner._solver.hierarchy.settled

    assert _garbage_after(moves) == []


def test_zeroed_scratch_lends_one_array_per_borrower_and_drops_it_on_an_error():
    from planners._buffers import ZeroedScratch

    scratch = ZeroedScratch()
    with scratch.borrow(10, np.int32) as a:
        assert a.dtype == np.int32 and a.shape == (10,) and not a.any()
        with scratch.borrow(10, np.int32) as b:
            assert b is not a  # nested: another array
    with scratch.borrow(10, np.int32) as again:
        assert again is a or again is b
        kept = again
    with pytest.raises(RuntimeError), scratch.borrow(10, np.int32) as c:
        assert c is kept or c is not None
        c[3] = 1  # a borrower that fails may leave marks: never lent again
        raise RuntimeError
    with scratch.borrow(10, np.int32) as d:
        assert not d.any()
    scratch.release()
    with scratch.borrow(10, np.int32) as e:
        assert not e.any()
