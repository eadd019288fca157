"""Patched component labels of free space (planners._incremental) against labelling afresh:
the same partition of free space, and the changes where the patch must give up."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planners import GridGraph, OnlinePlanner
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
