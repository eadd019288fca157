"""The pieces of a ball's outside kept from one obstacle move to the next
(planners._box_exits.OutsidePieces) against labelling afresh: the same partition and sizes,
the same pieces' members, and maps bit for bit the same as without them."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from planners import GridGraph, OnlinePlanner, serpentine_maze
from planners import _box_exits as bx


@st.composite
def grids(draw):
    dim = draw(st.integers(2, 3))
    shape = tuple(draw(st.integers(3, 14)) for _ in range(dim))
    periodic = tuple(draw(st.booleans()) for _ in range(dim))
    return GridGraph(shape, periodic=periodic)


def toggled_nearby(graph, outside, rng, count, spread):
    """``outside`` with ``count`` cells toggled within ``spread`` cells of a random cell."""
    shape = np.array(graph.shape)
    cells = np.clip(rng.integers(0, shape) + rng.integers(-spread, spread + 1,
                                                          size=(count, shape.size)),
                    0, shape - 1)
    out = outside.copy()
    flat = np.ravel_multi_index(tuple(cells.T), graph.shape)
    out[flat] = ~out[flat]
    return out


def assert_fresh_partition(graph, outside, labels, n_labels, sizes):
    fresh, count = bx.outside_labels(graph, outside)
    fresh = fresh.copy()  # a pooled buffer: the next labelling may reuse it
    np.testing.assert_array_equal(labels == 0, ~outside)
    pairs = np.unique(np.stack([labels[outside], fresh[outside]]), axis=1)
    # a bijection between label values: the same groups of cells
    assert pairs.shape[1] == np.unique(pairs[0]).size == np.unique(pairs[1]).size == count
    assert labels.max(initial=0) <= n_labels
    np.testing.assert_array_equal(sizes, bx.label_sizes(labels, n_labels))


@settings(max_examples=120, deadline=None)
@given(graph=grids(), density=st.floats(0.2, 0.9), seed=st.integers(0, 2**31),
       steps=st.lists(st.tuples(st.integers(0, 5), st.integers(0, 3)), min_size=1,
                      max_size=4))
def test_kept_pieces_are_those_of_a_fresh_labelling(graph, density, seed, steps):
    rng = np.random.default_rng(seed)
    outside = rng.random(graph.n_nodes) < density
    pieces = bx.OutsidePieces()
    assert_fresh_partition(graph, outside, *pieces.label(graph, outside))
    for count, spread in steps:
        outside = toggled_nearby(graph, outside, rng, count, spread)
        assert_fresh_partition(graph, outside, *pieces.label(graph, outside))
    assert sum(pieces.counts.values()) == len(steps) + 1


def test_a_local_change_is_patched_and_no_change_is_reused():
    graph = GridGraph((40, 50))
    outside = np.ones(graph.n_nodes, dtype=bool)
    outside.reshape(graph.shape)[20, :] = False  # a wall: two pieces
    pieces = bx.OutsidePieces()
    pieces.label(graph, outside)
    pieces.label(graph, outside.copy())
    moved = outside.copy()
    moved[graph.index(np.array([5, 5]))] = False  # a pillar in the open: patched
    labels, n_labels, sizes = pieces.label(graph, moved)
    assert pieces.counts == {"labelled": 1, "unchanged": 1, "patched": 1}
    assert_fresh_partition(graph, moved, labels, n_labels, sizes)
    door = moved.copy()
    door[graph.index(np.array([20, 25]))] = True  # the two pieces join: labelled afresh
    assert_fresh_partition(graph, door, *pieces.label(graph, door))
    assert pieces.counts["labelled"] == 2


def test_kept_members_follow_the_labels():
    graph = GridGraph((30, 30))
    outside = np.ones(graph.n_nodes, dtype=bool)
    outside.reshape(graph.shape)[10, :] = False
    outside.reshape(graph.shape)[20, :] = False  # three pieces
    pieces = bx.OutsidePieces()
    for change in (None, (2, 2), (25, 7)):
        if change is not None:
            outside = outside.copy()
            outside[graph.index(np.array(change))] = False
        labels, n_labels, sizes = pieces.label(graph, outside)
        others = np.unique(labels[[graph.index(np.array([0, 0])),
                                   graph.index(np.array([29, 0]))]])
        index = np.full(n_labels + 1, -1, dtype=np.int32)
        index[others] = np.arange(others.size)
        for _ in range(2):  # the second call is the kept answer
            members, piece = pieces.members(others, index, int(sizes[others].sum()))
            want = np.flatnonzero(index[labels] >= 0)
            np.testing.assert_array_equal(members, want)
            np.testing.assert_array_equal(piece, index[labels[want]])


class Renumbered(bx.OutsidePieces):
    """A fresh labelling with its pieces numbered in a random order."""

    def __init__(self, seed):
        super().__init__()
        self.rng = np.random.default_rng(seed)

    def label(self, graph, outside):
        labels, n_labels = bx.outside_labels(graph, outside)
        order = np.concatenate([[0], 1 + self.rng.permutation(n_labels)]).astype(np.int32)
        self._labels, self._n_labels = order[labels], n_labels
        self._sizes = bx.label_sizes(self._labels, n_labels)
        self._members = None
        return self._labels, self._n_labels, self._sizes


def corridor_planner(n=200):
    """A planner on a serpentine maze (corridors of 8), converged, and the masks of a
    one-cell obstacle at each of one corridor's 8 rows (mid-maze, a move across it)."""
    maze = serpentine_maze(n, corridor=8, wall=2)
    graph = GridGraph(maze.shape)
    free = np.flatnonzero(~maze.reshape(-1))
    column = n // 2
    rows = np.flatnonzero(~maze[:, column])
    corridor = rows[(rows >= rows[40]) & (rows < rows[40] + 8)]
    masks = []
    for row in corridor:
        mask = maze.copy()
        mask[row, column] = True
        masks.append(mask.reshape(-1))
    planner = OnlinePlanner(graph, method="multigrid", rtol=1e-9)
    planner.set_blocked(masks[3])
    planner.set_source(int(free[0]))
    planner.set_sink(int(free[-1]))
    planner.update()
    return planner, masks


def test_the_guess_does_not_depend_on_how_the_pieces_are_numbered(monkeypatch):
    from planners import _local_ball as lb

    planner, masks = corridor_planner()
    made = []
    real = lb.BoxExits

    def spy(graph, unknown, cells, factor, pieces=None):
        exits = real(graph, unknown, cells, factor)
        made.append((exits, real(graph, unknown, cells, factor, Renumbered(len(made))), cells))
        return exits

    monkeypatch.setattr(lb, "BoxExits", spy)
    planner.set_blocked(masks[1])
    assert planner.update().info["local_shifted"] > 0
    assert made
    rng = np.random.default_rng(3)
    for exits, renumbered, cells in made:
        assert renumbered.n_pieces == exits.n_pieces >= 2
        delta = rng.normal(size=cells.size)
        a, b = exits.guess(delta), renumbered.guess(delta)
        np.testing.assert_array_equal(a.delta, b.delta)
        np.testing.assert_array_equal(a.constants, b.constants)
        np.testing.assert_array_equal(exits._members, renumbered._members)


def test_an_obstacle_moving_across_a_corridor_keeps_its_pieces():
    # back and forth the outside of the ball stays the same, walking across the corridor
    # it changes around the ball only; either way the maps are those of a fresh labelling
    kept, fresh = corridor_planner(), corridor_planner()
    fresh[0]._outside_pieces = None  # BoxExits then labels afresh
    moves = [2, 3, 2, 3, 4, 5, 6, 7, 6, 5, 4, 3, 2, 1, 0]
    for k in moves:
        results = []
        for planner, masks in (kept, fresh):
            planner.set_blocked(masks[k])
            results.append(planner.update())
        assert results[0].status == results[1].status == "converged"
        assert results[0].info["local_shifted"] == results[1].info["local_shifted"]
        np.testing.assert_array_equal(results[0].activity, results[1].activity)
    counts = kept[0]._outside_pieces.counts
    assert counts["unchanged"] >= 2 and counts["patched"] >= 1


def test_a_plant_walking_along_a_corridor_keeps_its_boxes_pieces():
    # the boxes of a walking plant are kept, and a new (or doubled) box's outside is the
    # last one's patched around the box; the maps are those of a fresh labelling
    maze = serpentine_maze(200, corridor=8, wall=2)
    graph = GridGraph(maze.shape)
    free = np.flatnonzero(~maze.reshape(-1))
    row = int(np.flatnonzero(~maze[:, 100])[43])  # mid-corridor
    planners = []
    for _ in range(2):
        planner = OnlinePlanner(graph, method="multigrid", rtol=1e-9)
        planner.set_blocked(maze.reshape(-1))
        planner.set_sink(int(free[-1]))
        planners.append(planner)
    planners[1]._box_factors.outside = None  # BoxExits then labels afresh
    for column in range(60, 140, 3):
        results = []
        for planner in planners:
            planner.set_source(graph.index(np.array([row, column])))
            results.append(planner.update())
        assert results[0].status == results[1].status == "converged"
        assert results[0].info["local_shifted"] == results[1].info["local_shifted"]
        np.testing.assert_array_equal(results[0].activity, results[1].activity)
    counts = planners[0]._box_factors.outside.counts
    assert counts["patched"] + counts["unchanged"] >= 1 and sum(counts.values()) >= 2


def test_another_grid_of_as_many_cells_is_labelled_afresh():
    pieces = bx.OutsidePieces()
    wide, tall = GridGraph((6, 10)), GridGraph((10, 6))
    outside = np.ones(60, dtype=bool)
    outside[[5, 15, 25, 35, 45, 55]] = False  # a wall in the wide grid, posts in the tall one
    for graph in (wide, tall, wide):
        assert_fresh_partition(graph, outside, *pieces.label(graph, outside))
    assert pieces.counts["labelled"] == 3
