"""The fast block aggregation and Galerkin product (planners._block_aggregate,
planners._block_galerkin) against their generic block-by-block kernels: the same aggregates
and the same coarse CSR arrays, bit for bit, on random levels and on benchmark-like maps."""

import numpy as np
import pytest
from _levels import level_on
from hypothesis import given, settings
from hypothesis import strategies as st

from planners import GridGraph, random_blocks
from planners import _block_aggregate as ba
from planners import _block_galerkin as bg
from planners import _block_setup as bs
from planners import _multigrid as mg


# ---------------------------------------------------------------------------------------
# levels
# ---------------------------------------------------------------------------------------
def random_level(shape, periodic, rng, dirichlet=False, mode="cells"):
    """A structured level as the solver builds it: conductances only between active cells.

    ``mode``: "cells" (each cell active with probability 0.8, 10% of the edges cut: many
    blocks with several pieces), "sparse" (half the cells, 40% cut), "blocks" (activity in
    3-cell squares that do not line up with the 2-cell blocks, nothing cut: mostly blocks
    of one piece next to each other, the common case of a map), "full" (all active, 1% cut).
    Returns (active, diag, excess, conductances) of ``shape``.
    """
    if mode == "blocks":
        coarse = rng.random(tuple(-(-n // 3) for n in shape)) > 0.25
        active = coarse
        for a in range(len(shape)):
            active = np.repeat(active, 3, axis=a)
        active = active[tuple(slice(0, n) for n in shape)]
        p_cut = 0.0
    else:
        p_active, p_cut = {"cells": (0.8, 0.1), "sparse": (0.5, 0.4), "full": (1.0, 0.01)}[mode]
        active = rng.random(shape) < p_active
    return (active, *level_on(active, periodic, rng, p_cut, dirichlet))


def as_level3(active, diag, excess, conds):
    """The kernels' arguments: 2-D levels as (1, n0, n1) with a zero axis-0 conductance."""
    shape3 = (1,) * (3 - active.ndim) + active.shape
    c3 = [np.zeros(shape3)] * (3 - active.ndim) + [c.reshape(shape3) for c in conds]
    return active.reshape(shape3), diag.reshape(shape3), excess.reshape(shape3), c3


def assert_identical(new, old):
    """Same tuple of results: arrays of the same dtype and shape, floats bit for bit (the
    bit patterns are compared too, so even the sign of a zero must agree)."""
    assert len(new) == len(old)
    for a, b in zip(new, old, strict=True):
        if isinstance(b, np.ndarray):
            assert a.dtype == b.dtype and a.shape == b.shape
            np.testing.assert_array_equal(a, b)
            if b.dtype == np.float64:
                np.testing.assert_array_equal(a.view(np.uint64), b.view(np.uint64))
        else:
            assert int(a) == int(b)


def check_level(active, diag, excess, conds):
    """Both fast functions against the generic block-by-block reference (itself checked
    against NumPy/scipy twins in tests/test_planners_solve.py)."""
    a3, d3, e3, c3 = as_level3(active, diag, excess, conds)
    old = ba._aggregate(a3, *c3, generic=True)
    assert_identical(bs.block_aggregate(a3, *c3), old)
    aggregate, n_agg, _ = old
    shape = np.array(a3.shape, dtype=np.int64)
    old_g = bg._galerkin(shape, d3, e3, *c3, aggregate, n_agg, generic=True)
    assert_identical(bs.block_galerkin(shape, d3, e3, *c3, aggregate, n_agg), old_g)
    return n_agg


# sizes 1 and 2 (thin grids, wraps inside a block), 3 and 4 (fewer than 3 blocks), odd sizes
# (partial blocks) and enough blocks per axis for the fast paths
SHAPES_2D = {
    "1x1": (1, 1),
    "1x9": (1, 9),
    "9x1": (9, 1),
    "2x2": (2, 2),
    "2x11": (2, 11),
    "7x2": (7, 2),
    "3x3": (3, 3),
    "4x5": (4, 5),
    "5x5": (5, 5),
    "6x7": (6, 7),
    "9x12": (9, 12),
    "16x16": (16, 16),
    "21x18": (21, 18),
}
SHAPES_3D = {
    "2x2x2": (2, 2, 2),
    "1x6x7": (1, 6, 7),
    "2x6x7": (2, 6, 7),
    "6x1x7": (6, 1, 7),
    "6x7x2": (6, 7, 2),
    "3x3x3": (3, 3, 3),
    "5x5x5": (5, 5, 5),
    "6x8x10": (6, 8, 10),
    "9x7x11": (9, 7, 11),
    "12x12x12": (12, 12, 12),
}
MODES = ["cells", "sparse", "blocks", "full"]


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("shape", SHAPES_2D.values(), ids=SHAPES_2D.keys())
def test_2d_levels_match_reference(shape, mode):
    rng = np.random.default_rng(sum(shape) * 7 + MODES.index(mode))
    for periodic in [(False, False), (True, False), (False, True), (True, True)]:
        for dirichlet in (False, True):
            check_level(*random_level(shape, periodic, rng, dirichlet, mode))


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("shape", SHAPES_3D.values(), ids=SHAPES_3D.keys())
def test_3d_levels_match_reference(shape, mode):
    rng = np.random.default_rng(sum(shape) * 11 + MODES.index(mode))
    for periodic in [(False, False, False), (True, False, True), (True, True, True)]:
        check_level(*random_level(shape, periodic, rng, dirichlet=periodic[1], mode=mode))


def test_3d_call_with_one_layer_and_a_self_loop():
    # a (1, n1, n2) call whose axis-0 "wrap" conductance is non-zero couples each cell with
    # itself; the reference subtracts it twice from the diagonal, the 2-D path must not run
    rng = np.random.default_rng(3)
    active, diag, excess, conds = random_level((1, 8, 9), (True, True, False), rng, True)
    assert np.any(conds[0])
    check_level(active, diag, excess, conds)


def test_no_active_cell():
    for shape in [(10, 12), (6, 8, 10)]:
        active = np.zeros(shape, dtype=bool)
        zeros = np.zeros(shape)
        assert check_level(active, zeros, zeros, [zeros] * len(shape)) == 0


@settings(max_examples=60, deadline=None)
@given(
    shape=st.lists(st.integers(1, 11), min_size=2, max_size=3),
    periodic=st.lists(st.booleans(), min_size=3, max_size=3),
    mode=st.sampled_from(MODES),
    dirichlet=st.booleans(),
    seed=st.integers(0, 2**32 - 1),
)
def test_random_small_grids_match_reference(shape, periodic, mode, dirichlet, seed):
    rng = np.random.default_rng(seed)
    check_level(*random_level(tuple(shape), periodic[: len(shape)], rng, dirichlet, mode))


# ---------------------------------------------------------------------------------------
# the benchmark's maps, smaller, with the solver's conductances
# ---------------------------------------------------------------------------------------
def map_level(shape, periodic, blocked, dirichlet):
    """The level of a map: ``grid_conductances`` between free cells, the diagonal their sum
    plus, with ``dirichlet``, the excess (the conductances to blocked neighbours, which the
    Dirichlet operator clamps)."""
    graph = GridGraph(shape, periodic=periodic)
    active = ~blocked
    conds = [c.reshape(shape) for c in mg.grid_conductances(graph, active.reshape(-1))]
    every = [c.reshape(shape) for c in mg.grid_conductances(graph, np.ones(graph.n_nodes, bool))]
    excess = np.zeros(shape)
    if dirichlet:
        for a, c in enumerate(every):  # edges from a free cell to a blocked one, both ways
            excess += c * (active & ~np.roll(active, -1, axis=a))
            excess += np.roll(c * (~active & np.roll(active, -1, axis=a)), 1, axis=a)
    diag = sum(c + np.roll(c, 1, axis=a) for a, c in enumerate(conds)) + excess
    return active, np.where(active, diag, 0.0), np.where(active, excess, 0.0), conds


MAPS = {
    "blocks-200x200": ((200, 200), False, 0.2, (2, 32)),
    "blocks-odd-periodic-151x97": ((151, 97), True, 0.2, (2, 16)),
    "blocks-40x40x40": ((40, 40, 40), False, 0.15, (2, 10)),
    "blocks-odd-periodic-23x30x27": ((23, 30, 27), True, 0.15, (2, 6)),
}


@pytest.mark.parametrize("dirichlet", [False, True], ids=["neumann", "dirichlet"])
@pytest.mark.parametrize("shape, periodic, density, sizes", MAPS.values(), ids=MAPS.keys())
def test_benchmark_maps_match_reference(shape, periodic, density, sizes, dirichlet):
    corner = tuple(n - 1 for n in shape)
    blocked = random_blocks(
        shape,
        density,
        block_size=sizes,
        seed=0,
        keep_free=[(0,) * len(shape), corner],
        margin=2,
    )
    active, diag, excess, conds = map_level(shape, periodic, blocked, dirichlet)
    assert np.any(excess) == dirichlet
    n_agg = check_level(active, diag, excess, conds)
    assert n_agg >= active.sum() / 2 ** len(shape)  # an aggregate has at most 2^d cells


@pytest.mark.parametrize("shape", [(40, 36), (300,)])
def test_missing_axes_stay_zero_through_set_ups_rebuilds_and_refreshes(shape):
    from planners import GridGraph, OnlinePlanner

    graph = GridGraph(shape)
    blocked = np.zeros(shape, dtype=bool)
    if len(shape) == 2:
        blocked[3:-3, shape[1] // 2] = True
    grid_shape = shape if len(shape) > 1 else (1, *shape)  # a 1-D grid runs as (1, n)
    shared = bs.missing_axes(grid_shape)
    for reuse in (False, True):  # rebuild (exact) and refresh (reuse_setup) of the set-up
        planner = OnlinePlanner(graph, reuse_setup=reuse)
        planner.set_source(0)
        planner.set_sink(graph.n_nodes // 2)
        for k in range(4):  # an obstacle cell stepping along the last row (past the goal)
            moved = blocked.copy()
            moved[(shape[0] - 1,) * (len(shape) - 1) + (shape[-1] - 8 + k,)] = True
            planner.set_blocked(moved.reshape(-1))
            assert planner.update().status == "converged"
    assert shared[0] is bs.missing_axes(grid_shape)[0]
    assert not shared[0].any()


@pytest.mark.parametrize("periodic", [(False,), (True,), (False, False), (True, False),
                                      (False, True, True)])
def test_grid_conductances_are_the_free_edges_conductances(periodic):
    shape = {1: (9,), 2: (7, 5), 3: (4, 5, 3)}[len(periodic)]
    # anisotropic spacing: conductance 1 / h^2 differs by axis
    graph = GridGraph(shape, periodic=periodic, spacing=np.arange(1, len(shape) + 1) * 0.3)
    unknown = np.random.default_rng(len(periodic)).random(graph.n_nodes) < 0.7
    conds = mg.grid_conductances(graph, unknown)
    # the reference: each edge of the graph (blocks axis by axis) between two unknowns
    edges, counts = graph.edges, graph.axis_edge_counts()
    start = 0
    for a, count in enumerate(counts):
        expected = np.zeros(graph.n_nodes)
        i, j = edges[start : start + count].T
        both = unknown[i] & unknown[j]
        expected[i[both]] = graph.conductance[start : start + count][both]
        start += count
        np.testing.assert_array_equal(conds[a].reshape(-1), expected)
