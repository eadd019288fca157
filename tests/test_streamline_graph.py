"""Streamlines on general graphs (nodes anywhere, inverse-distance field): the domain.

On a :class:`planners.Graph` a position is free when its nearest node is free and within
that node's reach (the largest span ``min(|x_i - x_j|, 2 d_ij)`` of its connections, ``d_ij``
the distance from the connection's midpoint to the nearest node); descent hops run along
connections between free nodes, which count as free too. The oracle here is a brute-force
twin of that definition (every distance computed, no k-d tree).
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial import Delaunay

from planners import Graph, GridGraph, descent_path, solve_activity, speed_field, streamline
from planners._paths import _node_reach

SETTINGS = settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
CENTRE = np.array([0.5, 0.5])


def _delaunay_edges(positions):
    simplices = Delaunay(positions).simplices
    edges = np.vstack([simplices[:, [0, 1]], simplices[:, [1, 2]], simplices[:, [0, 2]]])
    return np.unique(np.sort(edges, axis=1), axis=0)


def _graph(positions, edges, unit=False):
    """Graph with conductance 1/length (a learned map's lateral weights), or 1."""
    length = np.linalg.norm(positions[edges[:, 0]] - positions[edges[:, 1]], axis=1)
    return Graph(positions, edges, None if unit else 1.0 / length)


def _segment_distance(point, a, b):
    """Distance of ``point`` (dim,) to each segment ``a[k] b[k]`` (k, dim) -> (k,)."""
    ab = b - a
    t = np.clip(((point - a) * ab).sum(axis=1) / (ab * ab).sum(axis=1), 0.0, 1.0)
    return np.linalg.norm(a + t[:, None] * ab - point, axis=1)


def _ring(n, rng, inner, outer):
    """Nodes in an annulus about CENTRE; no connection crosses the hole of radius inner."""
    radius = np.sqrt(rng.uniform(inner**2, outer**2, n))
    angle = rng.uniform(0.0, 2.0 * np.pi, n)
    positions = CENTRE + np.c_[radius * np.cos(angle), radius * np.sin(angle)]
    edges = _delaunay_edges(positions)
    clear = _segment_distance(CENTRE, positions[edges[:, 0]], positions[edges[:, 1]]) >= inner
    return positions, edges[clear]


def _reach_twin(positions, edges):
    """The reach by its definition, one connection at a time."""
    reach = np.zeros(len(positions))
    for i, j in edges:
        midpoint = 0.5 * (positions[i] + positions[j])
        clearance = np.min(np.linalg.norm(positions - midpoint, axis=1))
        span = min(np.linalg.norm(positions[i] - positions[j]), 2.0 * clearance)
        reach[i] = max(reach[i], span)
        reach[j] = max(reach[j], span)
    return reach


def _outside_domain(points, graph, free, reach, step):
    """Points neither within reach of their (free) nearest node nor on a free connection."""
    positions = graph.positions
    distance = np.linalg.norm(points[:, None, :] - positions[None, :, :], axis=2)
    nearest = np.argmin(distance, axis=1)
    gap = distance[np.arange(len(points)), nearest]
    # 1e-9: the integrator's k-d tree and this twin round distances differently
    inside = free[nearest] & (gap <= reach[nearest] * (1.0 + 1e-9))
    edges = graph.edges[free[graph.edges[:, 0]] & free[graph.edges[:, 1]]]
    a, b = positions[edges[:, 0]], positions[edges[:, 1]]
    # a hop starts on a connection when within 1e-3 steps of its node
    tolerance = 1e-3 * step + 1e-12
    return [
        k for k in np.flatnonzero(~inside) if _segment_distance(points[k], a, b).min() > tolerance
    ]


def _check_line(graph, result, plant, line):
    """The streamline's invariants on a general graph; returns the reach."""
    positions = graph.positions
    goal = int(np.flatnonzero(result.sink > 0)[0])
    descent = descent_path(graph, result, plant)
    assert descent.reached  # every case here is reachable: the check below is not vacuous
    assert line.reached, (line.status, line.message, line.info)
    np.testing.assert_array_equal(line.positions[0], positions[plant])
    np.testing.assert_array_equal(line.positions[-1], positions[goal])
    reach = _reach_twin(positions, graph.edges)
    step = 0.25 * np.median(
        np.linalg.norm(positions[graph.edges[:, 0]] - positions[graph.edges[:, 1]], axis=1)
    )
    outside = _outside_domain(line.positions, graph, result.reached, reach, step)
    assert not outside, line.positions[outside[:5]]
    polyline = np.linalg.norm(np.diff(line.positions, axis=0), axis=1).sum()
    assert np.isfinite(line.length)
    assert line.length == pytest.approx(polyline, rel=1e-9)
    assert line.length >= np.linalg.norm(positions[goal] - positions[plant]) * (1.0 - 1e-12)
    return reach


def _check_in_unit_square(line, reach):
    # a free point lies within reach of a node in the square (or on a connection, inside)
    beyond = np.maximum(-line.positions, line.positions - 1.0).max()
    assert beyond <= reach.max() * (1.0 + 1e-9)


def _plan(graph, plant, goal, blocked=None):
    result = solve_activity(graph, int(plant), int(goal), blocked)
    return result, streamline(speed_field(graph, result), graph.positions[plant], result=result)


@pytest.mark.parametrize("name", ["delaunay", "lattice"])
def test_reach_matches_its_twin(name):
    if name == "delaunay":
        positions = np.random.default_rng(3).random((200, 2))
        graph = _graph(positions, _delaunay_edges(positions))
        np.testing.assert_allclose(
            _node_reach(graph), _reach_twin(positions, graph.edges), rtol=1e-12
        )
    else:
        # a square lattice: every connection is as long as its span, so the reach is the
        # spacing, and the domain holds each node's whole cell (corners 0.71 spacings out)
        graph = GridGraph((6, 7), spacing=0.5)
        np.testing.assert_allclose(
            _node_reach(Graph(graph.positions, graph.edges)), 0.5, rtol=1e-12
        )


@pytest.mark.parametrize(
    "seed, unit",
    [(8, False), (9, False), (0, True)],
    ids=["delaunay400-seed8", "delaunay400-seed9", "delaunay300-seed0-unit-conductance"],
)
def test_streamlines_that_left_the_square_reach_the_goal(seed, unit):
    # the cases of the audit (check_stream2.py: seeds 8 and 9 left the unit square and
    # stopped at max_length after arc length ~42; check_stream.py: 300 nodes, seed 0, plant
    # and goal at opposite corners, unit conductance, stopped at (28.7, 24.5))
    if unit:
        positions = np.random.default_rng(seed).random((300, 2))
        plant, goal = np.argmin(positions.sum(axis=1)), np.argmax(positions.sum(axis=1))
    else:
        positions = np.random.default_rng(seed).random((400, 2))
        plant, goal = np.random.default_rng(100 + seed).choice(400, 2, replace=False)
    graph = _graph(positions, _delaunay_edges(positions), unit=unit)
    result, line = _plan(graph, plant, goal)
    reach = _check_line(graph, result, int(plant), line)
    _check_in_unit_square(line, reach)


@st.composite
def delaunay_problems(draw):
    seed = draw(st.integers(0, 2**32 - 1))
    n = draw(st.sampled_from([60, 150, 400]))
    with_obstacle = draw(st.booleans())
    rng = np.random.default_rng(seed)
    positions = rng.random((n, 2))
    blocked = None
    candidates = np.arange(n)
    if with_obstacle:
        blocked = np.linalg.norm(positions - CENTRE, axis=1) < 0.2
        candidates = np.flatnonzero(~blocked)
    plant, goal = rng.choice(candidates, 2, replace=False)
    return positions, blocked, int(plant), int(goal)


@SETTINGS
@given(delaunay_problems())
def test_streamline_reaches_the_goal_within_the_domain(problem):
    positions, blocked, plant, goal = problem
    graph = _graph(positions, _delaunay_edges(positions))
    result, line = _plan(graph, plant, goal, blocked)
    if not result.reachable:  # an obstacle node set can cut the free nodes apart
        assert line.status == "unreachable"
        return
    reach = _check_line(graph, result, plant, line)
    _check_in_unit_square(line, reach)


@pytest.mark.parametrize(
    "inner, seed", [(0.35, 0), (0.25, 3)], ids=["hole-0.35-seed0", "hole-0.25-seed3"]
)
def test_streamline_goes_round_a_hole(inner, seed):
    # Plant and goal on the inner rim at opposite ends of a diameter: the straight line is
    # across the hole. (Before the reach, both streamlines strayed into the hole and
    # stopped at max_length.)
    positions, edges = _ring(300, np.random.default_rng(seed), inner, 0.5)
    graph = _graph(positions, edges)
    offset = np.array([inner + 0.01, 0.0])
    plant = int(np.argmin(np.linalg.norm(positions - (CENTRE - offset), axis=1)))
    goal = int(np.argmin(np.linalg.norm(positions - (CENTRE + offset), axis=1)))
    result, line = _plan(graph, plant, goal)
    reach = _check_line(graph, result, plant, line)
    # Every free point is within reach of a node, none of which is inside the hole, or on
    # a connection, none of which crosses it: so the points keep this far from the centre,
    # and a segment between two of them (at most ``longest`` long) dips in by less than
    # the sagitta of a chord that long.
    margin = inner - reach.max()
    assert margin > 0  # the hole is wider than any reach: otherwise the test says nothing
    radius = np.linalg.norm(line.positions - CENTRE, axis=1)
    assert radius.min() >= margin * (1.0 - 1e-9)
    longest = np.linalg.norm(np.diff(line.positions, axis=0), axis=1).max()
    segments = _segment_distance(CENTRE, line.positions[:-1], line.positions[1:])
    dip = np.sqrt(max(margin**2 - (0.5 * longest) ** 2, 0.0))
    assert dip > 0.5 * margin  # the explicit cases: short steps in a wide hole
    assert segments.min() >= dip * (1.0 - 1e-9)


def test_a_start_beyond_the_reach_is_rejected():
    positions = np.random.default_rng(1).random((60, 2))
    graph = _graph(positions, _delaunay_edges(positions))
    result = solve_activity(graph, 0, 1)
    with pytest.raises(ValueError, match="beyond the reach"):
        streamline(speed_field(graph, result), [2.0, 2.0], result=result)
