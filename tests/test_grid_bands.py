"""The structured level's kernels on bands of rows (threads) give the one-band result bit for
bit, and the thread settings are validated."""

import multiprocessing
import os

import numpy as np
import pytest
from _levels import counts_on, level_on
from hypothesis import given, settings
from hypothesis import strategies as st

from planners import GridGraph, _threads, random_blocks, solve_activity
from planners import _multigrid as mg
from planners._grid_bands import aggregates_in_row_pairs


@pytest.fixture
def threads():
    """Set the thread count for one test and restore it afterwards."""
    before = _threads.get_num_threads()
    yield _threads.set_num_threads
    _threads.set_num_threads(before)


def block_aggregate(active):
    """One aggregate per 2 x 2 (x 2) block of active cells (-1 elsewhere), int32."""
    coords = np.indices(active.shape) // 2
    dims = tuple((n + 1) // 2 for n in active.shape)
    agg = np.ravel_multi_index(tuple(coords), dims).astype(np.int32)
    return np.where(active, agg, -1).astype(np.int32), int(np.prod(dims))


def make_level(shape, kind, dirichlet, rng):
    """A random structured level (axis 0 not periodic, so that bands apply) and its active
    cells; ``kind``: "2d" (one conductance per edge), "3d" (edge mask), "3d-counts"."""
    active = rng.random(shape) > 0.2
    # axis 0 not periodic; the others periodic where even (an odd periodic axis makes the
    # colours touch, and then no bands are possible: a 2-D row of 7 is not periodic)
    periodic = (False,) + tuple(n % 2 == 0 for n in shape[1:])
    diag, excess, conds = level_on(active, periodic, rng, 0.1, dirichlet, per_edge=kind == "2d")
    if kind != "3d-counts":
        return active, mg.GridLevel(shape, diag, excess, conds)
    diag, _, edges = counts_on(active, excess, conds, rng)
    return active, mg.GridLevel(shape, diag, excess, None, edges=edges)


def even_spans(n_rows, cuts):
    """Bands of ``n_rows`` rows with edges at the (even) rows ``cuts``."""
    edges = [0, *sorted(cuts), n_rows]
    return list(zip(edges[:-1], edges[1:], strict=True))


@st.composite
def banded_case(draw):
    kind = draw(st.sampled_from(["2d", "3d", "3d-counts"]))
    sweeps = draw(st.integers(1, 3))
    min_rows = max(8, 2 * (2 * sweeps + 1) + 2)  # what BandedLevel.spans asks for
    n_bands = draw(st.integers(2, 4))
    n_rows = draw(st.integers(n_bands * min_rows, n_bands * min_rows + 9))
    # even edges, each band at least min_rows thick
    slack = n_rows - n_bands * min_rows
    extra = sorted(draw(st.lists(st.integers(0, slack), min_size=n_bands - 1,
                                 max_size=n_bands - 1)))
    cuts = [k * min_rows + e for k, e in zip(range(1, n_bands), extra, strict=True)]
    cuts = [c + c % 2 for c in cuts]
    if any(b - a < min_rows for a, b in zip([0, *cuts], [*cuts, n_rows], strict=True)):
        cuts = [k * min_rows + (k * min_rows) % 2 for k in range(1, n_bands)]
    if kind == "2d":
        rest = (draw(st.sampled_from([4, 6, 7])),)
    else:
        rest = (4, draw(st.sampled_from([4, 6])))
    shape = (n_rows, *rest)
    return kind, shape, sweeps, cuts, draw(st.booleans()), draw(st.integers(0, 2**31))


@settings(max_examples=40, deadline=None)
@given(banded_case())
def test_banded_kernels_equal_one_band_bit_for_bit(case):
    kind, shape, sweeps, cuts, dirichlet, seed = case
    rng = np.random.default_rng(seed)
    active, level = make_level(shape, kind, dirichlet, rng)
    spans = even_spans(shape[0], cuts)
    if any(hi - lo < max(8, 2 * (2 * sweeps + 1) + 2) for lo, hi in spans):
        pytest.skip("bands too thin for this pipeline")  # not drawn by the strategy
    assert level._bands.possible
    aggregate, n_agg = block_aggregate(active)
    x0 = rng.normal(size=level.n) * active.reshape(-1)
    b = rng.normal(size=level.n) * active.reshape(-1)
    coarse_in = rng.normal(size=n_agg)
    s = level.shape
    banded = level._bands

    for zero_start in (False, True):
        one, many = x0.copy(), x0.copy()
        c_one, c_many = np.full(n_agg, np.nan), np.full(n_agg, np.nan)
        level.smooth_restrict(one, b, sweeps, aggregate, c_one, zero_start)
        banded.smooth_restrict(many.reshape(s), b.reshape(s), sweeps, level._aggregate(aggregate),
                               c_many, zero_start, spans)
        assert np.array_equal(one, many) and np.array_equal(c_one, c_many)

    one, many = x0.copy(), x0.copy()
    level.prolong_smooth(one, b, sweeps, aggregate, coarse_in, 1.9)
    banded.prolong_smooth(many.reshape(s), b.reshape(s), sweeps, level._aggregate(aggregate),
                          coarse_in, 1.9, spans)
    assert np.array_equal(one, many)

    out_one, out_many = np.empty(level.n), np.empty(level.n)
    d_one = level.matvec(x0, out_one)
    d_many = banded.matvec(x0.reshape(s), out_many.reshape(s), spans)
    assert np.array_equal(out_one, out_many) and d_one == d_many
    level.residual(x0, b, out_one)
    banded.residual(x0.reshape(s), b.reshape(s), out_many.reshape(s), spans)
    assert np.array_equal(out_one, out_many)
    norms_one = level.residual_norms(x0, b, out_one)  # a grid this small: one band
    norms_many = banded.residual_norms(x0.reshape(s), b.reshape(s), out_many.reshape(s), spans)
    assert np.array_equal(out_one, out_many) and norms_one == norms_many
    c_one, c_many = np.empty(n_agg), np.empty(n_agg)
    level.residual_restrict(x0, b, aggregate, c_one)
    banded.residual_restrict(x0.reshape(s), b.reshape(s), level._aggregate(aggregate), c_many,
                             spans)
    assert np.array_equal(c_one, c_many)


def test_an_aggregate_across_a_row_pair_keeps_the_restriction_on_one_band():
    rng = np.random.default_rng(3)
    active, level = make_level((24, 6), "2d", False, rng)
    aggregate, n_agg = block_aggregate(active)
    assert aggregates_in_row_pairs(aggregate)
    straddling = aggregate.copy()
    straddling[2, :] = straddling[1, :]  # row 2 joins the aggregates of rows 0-1
    assert not aggregates_in_row_pairs(straddling)
    spans = even_spans(24, [12])
    assert level._bands.restrict_spans(straddling, spans) == [(0, 24)]
    assert level._bands.restrict_spans(aggregate, spans) == spans
    # and the result is still the one-band restriction
    x, b = rng.normal(size=level.n), rng.normal(size=level.n)
    c_one, c_many = np.empty(n_agg), np.empty(n_agg)
    level.residual_restrict(x, b, straddling, c_one)
    level._bands.residual_restrict(x.reshape(24, 6), b.reshape(24, 6), straddling, c_many, spans)
    assert np.array_equal(c_one, c_many)


def test_no_bands_where_the_colours_touch_or_rows_wrap():
    rng = np.random.default_rng(5)
    active = np.ones((64, 6), dtype=bool)
    diag, excess, conds = level_on(active, (True, True), rng, 0.0, False)
    assert not mg.GridLevel((64, 6), diag, excess, conds)._bands.possible  # wraps axis 0
    diag, excess, conds = level_on(np.ones((64, 7), dtype=bool), (False, True), rng, 0.0, False)
    assert not mg.GridLevel((64, 7), diag, excess, conds)._bands.possible  # odd periodic axis


CASES = {
    "2-D blocks": random_blocks(320, 0.2, block_size=(2, 10), seed=1,
                                keep_free=[(0, 0), (319, 319)], margin=2),
    "3-D blocks": random_blocks((48,) * 3, 0.15, block_size=(2, 5), seed=1,
                                keep_free=[(0, 0, 0), (47,) * 3], margin=2),
}


@pytest.mark.parametrize("boundary", ["neumann", "dirichlet"])
@pytest.mark.parametrize("name", CASES)
def test_solve_gives_the_same_map_on_one_and_two_threads(name, boundary, threads):
    blocked = CASES[name]
    free = np.flatnonzero(~blocked.reshape(-1))
    graph = GridGraph(blocked.shape)
    maps = []
    for n in (1, 2):
        threads(n)
        r = solve_activity(graph, free[0], free[-1], blocked.reshape(-1), rtol=1e-8,
                           boundary=boundary)
        maps.append(r)
    assert maps[0].status == "converged"
    assert np.array_equal(maps[0].activity, maps[1].activity)
    assert maps[0].iterations == maps[1].iterations and maps[0].residual == maps[1].residual


def test_the_two_thread_solve_runs_on_bands(threads, monkeypatch):
    """The test above must not pass by never using bands."""
    from planners import _grid_bands

    calls = []
    real = _grid_bands.run_bands
    monkeypatch.setattr(_grid_bands, "run_bands",
                        lambda k, a, spans: calls.append(len(spans)) or real(k, a, spans))
    threads(2)
    blocked = CASES["2-D blocks"]
    free = np.flatnonzero(~blocked.reshape(-1))
    solve_activity(GridGraph(blocked.shape), free[0], free[-1], blocked.reshape(-1))
    assert calls and max(calls) == 2


# --- the thread settings ----------------------------------------------------------------
@pytest.mark.parametrize("bad", [0, -1, 1.5, "two", None])
def test_set_num_threads_rejects_non_positive_integers(bad, threads):
    with pytest.raises(ValueError, match="n must be a positive integer"):
        threads(bad)


def test_environment_variable_is_validated(monkeypatch):
    monkeypatch.setenv(_threads.ENV, "zero")
    with pytest.raises(ValueError, match="PLANNERS_NUM_THREADS must be a positive integer"):
        _threads._default_threads()
    monkeypatch.setenv(_threads.ENV, "3")
    assert _threads._default_threads() == 3


@given(n_rows=st.integers(1, 5000), row_cells=st.integers(1, 5000), threads_n=st.integers(1, 8),
       min_rows=st.integers(1, 40))
@settings(max_examples=200, deadline=None)
def test_bands_cover_the_rows_with_even_edges(n_rows, row_cells, threads_n, min_rows):
    before = _threads.get_num_threads()
    _threads._state["threads"] = threads_n  # no pool change needed for bands()
    try:
        spans = _threads.bands(n_rows, row_cells, min_rows)
    finally:
        _threads._state["threads"] = before
    assert spans[0][0] == 0 and spans[-1][1] == n_rows
    assert all(a[1] == b[0] for a, b in zip(spans, spans[1:], strict=False))
    assert len(spans) <= threads_n
    if len(spans) > 1:
        assert all(lo % 2 == 0 for lo, _ in spans)
        assert all(hi - lo >= min_rows for lo, hi in spans)
        assert all((hi - lo) * row_cells >= 1 << 15 for lo, hi in spans)


def test_run_bands_waits_for_every_band_before_raising(threads):
    threads(2)
    done = []

    def kernel(lo, hi):
        if lo == 0:
            raise RuntimeError("first band failed")
        import time

        time.sleep(0.05)
        done.append(lo)

    with pytest.raises(RuntimeError, match="first band failed"):
        _threads.run_bands(kernel, (), [(0, 1), (1, 2)])
    assert done == [1]


def _banded_sum_in_child():
    out = []
    _threads.run_bands(lambda lo, hi: out.append(hi - lo), (), [(0, 3), (3, 10)])
    return sorted(out)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")
def test_pool_works_in_a_forked_child(threads):
    threads(2)
    _threads.run_bands(lambda lo, hi: None, (), [(0, 1), (1, 2)])  # the parent's pool exists
    with multiprocessing.get_context("fork").Pool(1) as pool:
        assert pool.apply_async(_banded_sum_in_child).get(timeout=60) == [3, 7]


def test_an_error_in_a_worker_band_reaches_the_caller(threads):
    threads(2)

    def kernel(lo, hi):
        if lo > 0:
            raise ZeroDivisionError("band 1 failed")

    with pytest.raises(ZeroDivisionError, match="band 1 failed"):
        _threads.run_bands(kernel, (), [(0, 1), (1, 2)])
    out = []
    _threads.run_bands(lambda lo, hi: out.append(lo), (), [(0, 1), (1, 2)])  # still works
    assert sorted(out) == [0, 1]


def test_workers_wake_from_sleep_after_spinning(threads, monkeypatch):
    monkeypatch.setattr(_threads, "SPIN_SECONDS", 1e-4)
    threads(2)  # new workers, with the short spin
    out = []
    for _ in range(3):
        _threads.run_bands(lambda lo, hi: out.append(lo), (), [(0, 1), (1, 2)])
        import time

        time.sleep(0.05)  # far longer than the spin: the worker is asleep on its condition
    assert sorted(out) == [0, 0, 0, 1, 1, 1]


def test_concurrent_callers_get_their_own_results(threads):
    """Two Python threads solving at once: one owns the workers, the other runs its bands
    itself; both maps equal the single-threaded one."""
    import threading

    threads(1)
    blocked = CASES["2-D blocks"]
    free = np.flatnonzero(~blocked.reshape(-1))
    graph = GridGraph(blocked.shape)
    expect = solve_activity(graph, free[0], free[-1], blocked.reshape(-1)).activity
    threads(2)
    results = [None, None]

    def solve(k):
        results[k] = solve_activity(graph, free[0], free[-1], blocked.reshape(-1)).activity

    workers = [threading.Thread(target=solve, args=(k,)) for k in range(2)]
    for t in workers:
        t.start()
    for t in workers:
        t.join(timeout=120)
    assert all(np.array_equal(r, expect) for r in results)


def test_set_num_threads_stops_the_old_workers(threads):
    threads(2)
    _threads.run_bands(lambda lo, hi: None, (), [(0, 1), (1, 2)])
    old = _threads._state["workers"].threads
    threads(3)
    for t in old:
        t.join(timeout=10)
    assert not any(t.is_alive() for t in old)


@pytest.mark.parametrize("v2, v1, expect", [
    ("max 100000\n", None, None),
    ("150000 100000\n", None, 1.5),
    (None, ("200000\n", "100000\n"), 2.0),
    (None, ("-1\n", "100000\n"), None),  # v1: no quota
    (None, None, None),  # no control group files
    ("garbage\n", None, None),
])
def test_cpu_quota_from_control_group_files(tmp_path, v2, v1, expect):
    def write(name, text):
        path = tmp_path / name
        if text is not None:
            path.write_text(text)
        return str(path)

    v1_paths = (write("quota", v1 and v1[0]), write("period", v1 and v1[1]))
    assert _threads.cpu_quota(write("cpu.max", v2), v1_paths) == expect


def test_default_threads_follow_the_quota(monkeypatch):
    monkeypatch.delenv(_threads.ENV, raising=False)
    monkeypatch.setattr(_threads, "cpu_quota", lambda: 1.5)
    assert _threads._default_threads() == 1  # two spinning threads on 1.5 cores take turns
    monkeypatch.setattr(_threads, "cpu_quota", lambda: 64.0)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert _threads._default_threads() == cores


def test_stopped_workers_are_not_used(threads):
    """A caller that still holds the old workers after set_num_threads runs its bands
    itself instead of waiting for threads that have ended."""
    threads(2)
    _threads.run_bands(lambda lo, hi: None, (), [(0, 1), (1, 2)])
    old = _threads._state["workers"]
    old.stop()
    out = []
    assert old.run(lambda lo, hi: out.append(lo), (), [(0, 1), (1, 2)]) is None
    _threads._state["workers"] = None  # the next caller makes new ones
    _threads.run_bands(lambda lo, hi: out.append(lo), (), [(0, 1), (1, 2)])
    assert sorted(out) == [0, 1]


def _slow_claims_on_workers(workers, delays):
    """Delay the worker threads' claims of a job by ``delays`` seconds, one per claim (then
    none): a worker still waking, or descheduled by another process on its core."""
    import threading
    import time

    claim = workers._claim
    pending = list(delays)

    def slow(k):
        if threading.current_thread().name.startswith("planners-") and pending:
            time.sleep(pending.pop(0))
        return claim(k)

    workers._claim = slow


def test_a_band_its_worker_has_not_started_runs_on_the_caller():
    import threading

    workers = _threads._Workers(1)
    try:
        _slow_claims_on_workers(workers, [0.3])
        ran_on = {}

        def kernel(lo, hi):
            ran_on[lo] = threading.get_ident()

        assert workers.run(kernel, (), [(0, 1), (1, 2)]) == [None, None]
        here = threading.get_ident()
        assert ran_on == {0: here, 1: here} and workers.stolen == 1
    finally:
        workers.stop()


def test_a_worker_that_slept_through_a_stolen_band_takes_the_next_one():
    # request 1 is stolen while the worker is still on its way to claim it; the worker then
    # claims request 2's job with its old count read, and must mark request 2 done (marking
    # 1 would leave the caller waiting for ever)
    import threading
    import time

    workers = _threads._Workers(1)
    finished = threading.Event()
    try:
        _slow_claims_on_workers(workers, [0.2])
        ran_on = []

        def kernel(pause, lo, hi):  # run_bands calls kernel(*args, *span)
            if lo == 0:
                time.sleep(pause)  # the caller's own band: long enough for the worker to wake
            ran_on.append((lo, threading.current_thread().name))

        workers.run(kernel, (0.0,), [(0, 1), (1, 2)])
        assert workers.stolen == 1

        def second():
            workers.run(kernel, (0.5,), [(0, 1), (1, 2)])
            finished.set()

        caller = threading.Thread(target=second, daemon=True)
        caller.start()
        assert finished.wait(timeout=20), "the caller waits for a band that was done"
        assert workers.stolen == 1  # the worker took request 2 itself
        assert (1, "planners-1") in ran_on[2:]
    finally:
        if finished.is_set():
            workers.stop()
        else:  # the stuck caller holds the workers: end the thread without waiting for it
            with workers.wakeup:
                workers.go[:] = -1
                workers.wakeup.notify_all()
