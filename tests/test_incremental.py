"""Patched component labels of free space (planners._incremental) against labelling afresh:
the same partition of free space, and the changes where the patch must give up."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planners import GridGraph, OnlinePlanner, solve_activity
from planners._incremental import components_after_change


def world(shape_periodic, density, seed):
    shape, periodic = shape_periodic
    rng = np.random.default_rng(seed)
    graph = GridGraph(shape, spacing=rng.uniform(0.5, 2.0, len(shape)), periodic=periodic)
    return graph, rng.random(graph.n_nodes) < density, rng


@st.composite
def grids(draw, max_dim=3):
    dim = draw(st.integers(1, max_dim))
    shape = tuple(draw(st.integers(3, 12)) for _ in range(dim))
    periodic = tuple(draw(st.booleans()) for _ in range(dim))
    return shape, periodic


def changed_nearby(graph, blocked, rng, count, spread):
    """``blocked`` with ``count`` cells toggled within ``spread`` cells of a random cell."""
    shape = np.array(graph.shape)
    centre = rng.integers(0, shape)
    offsets = rng.integers(-spread, spread + 1, size=(count, shape.size))
    cells = np.clip(centre + offsets, 0, shape - 1)
    out = blocked.copy()
    flat = np.ravel_multi_index(tuple(cells.T), graph.shape)
    out[flat] = ~out[flat]
    return out


def assert_same_partition(graph, blocked, components):
    n_comp, labels = components
    ref_n, ref = graph.connected_components(blocked)
    assert n_comp == ref_n
    np.testing.assert_array_equal(labels < 0, blocked)
    free = ~blocked
    pairs = np.unique(np.stack([labels[free], ref[free]]), axis=1)
    # a bijection between label values: same groups of cells
    assert pairs.shape[1] == np.unique(pairs[0]).size == np.unique(pairs[1]).size == n_comp
    assert labels.max(initial=-1) < n_comp


@settings(max_examples=150, deadline=None)
@given(grid=grids(), density=st.floats(0.0, 0.6), seed=st.integers(0, 2**31),
       count=st.integers(0, 4), spread=st.integers(0, 2))
def test_patched_components_are_the_same_partition(grid, density, seed, count, spread):
    graph, blocked, rng = world(grid, density, seed)
    after = changed_nearby(graph, blocked, rng, count, spread)
    patched = components_after_change(graph, blocked, graph.connected_components(blocked), after)
    if patched is not None:
        assert_same_partition(graph, after, patched)


def corridor_world():
    """A 30 x 30 room with a wall at row 15 whose only door is cell (15, 10)."""
    blocked = np.zeros((30, 30), dtype=bool)
    blocked[15, :] = True
    blocked[15, 10] = False
    return GridGraph(blocked.shape), blocked


def patch(graph, before, after):
    b, a = before.reshape(-1), after.reshape(-1)
    return components_after_change(graph, b, graph.connected_components(b), a)


def test_obstacle_moving_in_open_space_keeps_the_labels():
    graph, blocked = corridor_world()
    before, after = blocked.copy(), blocked.copy()
    before[5, 5] = True
    after[5, 6] = True
    patched = patch(graph, before, after)
    assert patched is not None
    assert_same_partition(graph, after.reshape(-1), patched)


@pytest.mark.parametrize("case", ["door closed", "door opened elsewhere", "pocket sealed",
                                  "pocket opened", "across a periodic seam", "far apart"])
def test_changes_the_patch_must_refuse(case):
    graph, blocked = corridor_world()
    before, after = blocked.copy(), blocked.copy()
    if case == "door closed":  # one component becomes two
        after[15, 10] = True
    elif case == "door opened elsewhere":  # two doors: still one component, but the rim's
        before[15, 10] = True  # groups merge (two before, one after)
        after[15, 10] = True
        after[15, 20] = False
    elif case == "pocket sealed":  # a free cell walled in: a new component in the box
        before[3:6, 3:6] = True
        before[4, 4] = False
        before[3, 4] = False
        after[3:6, 3:6] = True
        after[4, 4] = False
    elif case == "pocket opened":
        before[3:6, 3:6] = True
        before[4, 4] = False
        after[3:6, 3:6] = True
        after[4, 4] = False
        after[3, 4] = False
    elif case == "across a periodic seam":
        graph = GridGraph(blocked.shape, periodic=(False, True))
        before[5, 0] = True
        after[5, 29] = True
    else:  # one box around both changes would be too large
        big = np.zeros((400, 400), dtype=bool)
        graph, before, after = GridGraph(big.shape), big.copy(), big.copy()
        after[0, 0] = after[399, 399] = True
    assert patch(graph, before, after) is None


def test_online_obstacle_moves_patch_the_labels():
    graph, blocked = corridor_world()
    planner = OnlinePlanner(graph)
    planner.set_source(graph.index(np.array([2, 2])))
    planner.set_sink(graph.index(np.array([27, 27])))
    for column in (5, 6, 7):
        mask = blocked.copy()
        mask[5, column] = True
        planner.set_blocked(mask)
        result = planner.update()
        assert result.reachable
        assert_same_partition(graph, mask.reshape(-1), (planner._space.n_comp,
                                                        planner._space.labels))
    mask[15, 10] = True  # the door shuts: the goal is now out of reach
    planner.set_blocked(mask)
    assert not planner.update().reachable


@settings(max_examples=80, deadline=None)
@given(grid=grids(max_dim=3), density=st.floats(0.0, 0.4), seed=st.integers(0, 2**31),
       steps=st.lists(st.tuples(st.integers(0, 3), st.integers(0, 2)), min_size=1,
                      max_size=3))
def test_a_patched_space_gives_a_fresh_problems_region_and_diagonal(grid, density, seed,
                                                                     steps):
    # a free space made from the last one (its labels patched in a box) patches the
    # problem's reached region and Neumann diagonal there: bit for bit a fresh problem's
    from planners._incremental import patch_components
    from planners._solve import FreeSpace, Problem

    graph, blocked, rng = world(grid, density, seed)
    free = np.flatnonzero(~blocked)
    if free.size < 2:
        return
    source, sink = np.zeros(graph.n_nodes), np.zeros(graph.n_nodes)
    source[free[0]], sink[free[-1]] = 1.0, 1.0
    space = FreeSpace(graph, blocked)
    Problem(graph, source, sink, blocked, "neumann", space=space)
    for count, spread in steps:
        after = changed_nearby(graph, blocked, rng, count, spread)
        after[[free[0], free[-1]]] = False  # plant and goal stay free
        patch = patch_components(graph, blocked, (space.n_comp, space.labels), after)
        if patch is None:
            space = FreeSpace(graph, after)
        else:
            space = FreeSpace(graph, after, patch[:2], previous=(space, patch[2]))
        shared = Problem(graph, source, sink, after, "neumann", space=space)
        fresh = Problem(graph, source, sink, after, "neumann")
        assert shared.reachable == fresh.reachable
        if fresh.reachable:
            np.testing.assert_array_equal(shared.reached, fresh.reached)
            np.testing.assert_array_equal(shared.operator.diagonal, fresh.operator.diagonal)
        assert space._patch is None  # the last space's arrays are let go
        blocked = after


def test_an_obstacle_move_patches_the_region_and_diagonal_in_a_box(monkeypatch):
    # on the planner's path the region and the diagonal are patched, not made afresh
    import planners._grid as grid_module

    graph, blocked = corridor_world()
    planner = OnlinePlanner(graph)
    planner.set_source(graph.index(np.array([2, 2])))
    planner.set_sink(graph.index(np.array([27, 27])))
    planner.set_blocked(blocked)
    planner.update()
    calls = []
    real = grid_module.GridGraph.degree
    monkeypatch.setattr(grid_module.GridGraph, "degree",
                        lambda self, b=None: calls.append(1) or real(self, b))
    for column in (5, 6):
        mask = blocked.copy()
        mask[5, column] = True
        planner.set_blocked(mask)
        result = planner.update()
        assert result.status == "converged"
    assert not calls
    fresh = solve_activity(graph, graph.index(np.array([2, 2])), graph.index(np.array([27, 27])),
                           mask, method="direct")
    np.testing.assert_allclose(result.activity, fresh.activity,
                               atol=1e-7 * np.ptp(fresh.activity))
