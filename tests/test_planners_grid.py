"""Graphs and grids: structure, Laplacian, components, cell/position maps."""

import itertools

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import csgraph

from planners import Graph, GridGraph, solve_activity
from planners._degree import grid_degree, grid_degree_reference
from planners._grid import cell_box

GRIDS = {
    "1d": ((7,), False),
    "2d": ((4, 5), False),
    "2d-periodic-first": ((4, 5), (True, False)),
    "2d-torus-odd": ((3, 5), True),
    "3d": ((3, 4, 2), False),
    "3d-periodic-last": ((2, 3, 4), (False, False, True)),
    "4d": ((2, 3, 2, 3), (False, True, False, True)),
}


def brute_force_edges(shape, periodic):
    """All pairs of cells one step apart along one axis (with wrap), as a set of pairs."""
    periodic = np.broadcast_to(periodic, (len(shape),))
    cells = list(itertools.product(*[range(s) for s in shape]))
    index = {c: i for i, c in enumerate(cells)}
    pairs = set()
    for c in cells:
        for a in range(len(shape)):
            d = list(c)
            d[a] += 1
            if d[a] == shape[a]:
                if not periodic[a]:
                    continue
                d[a] = 0
            i, j = index[c], index[tuple(d)]
            pairs.add((min(i, j), max(i, j)))
    return pairs


@pytest.mark.parametrize("shape, periodic", GRIDS.values(), ids=GRIDS.keys())
def test_grid_edges_are_the_axis_neighbours(shape, periodic):
    g = GridGraph(shape, periodic=periodic)
    got = {(min(i, j), max(i, j)) for i, j in g.edges}
    assert got == brute_force_edges(shape, periodic)
    assert g.n_edges == len(got) == g.edges.shape[0]  # no duplicates
    assert g.n_nodes == int(np.prod(shape))


@pytest.mark.parametrize("shape, periodic", GRIDS.values(), ids=GRIDS.keys())
def test_grid_neighbors_match_edges(shape, periodic):
    g = GridGraph(shape, periodic=periodic)
    adj = g.adjacency()
    for i in range(g.n_nodes):
        np.testing.assert_array_equal(g.neighbors(i), np.sort(adj[i].indices))


def test_grid_conductance_is_finite_volume():
    # face area over distance: 2-D (h0, h1) -> along axis 0: h1/h0, along axis 1: h0/h1
    g = GridGraph((3, 4), spacing=(0.5, 2.0))
    np.testing.assert_allclose(g.axis_conductance, [2.0 / 0.5, 0.5 / 2.0])
    counts = g.axis_edge_counts()
    np.testing.assert_allclose(g.conductance[: counts[0]], 4.0)
    np.testing.assert_allclose(g.conductance[counts[0] :], 0.25)


@pytest.mark.parametrize(
    ("spacing", "expected"),
    [((1e-300, 1e-300), (1.0, 1.0)), ((1e300, 1e300), (1.0, 1.0)),
     ((1e-120,) * 3, (1e-120,) * 3), ((1e-150, 1e-100, 1e-120), (1e-70, 1e-170, 1e-130))],
    ids=["2d-tiny", "2d-huge", "3d-1e-120", "3d-mixed"],
)
def test_grid_conductance_of_extreme_spacing(spacing, expected):
    # prod(spacing) itself under- or overflows in each case; the conductance does not. Three
    # roundings of the decimal spacings and two of the arithmetic: 5 half-ulps < 1e-15.
    g = GridGraph((3,) * len(spacing), spacing=spacing)
    np.testing.assert_allclose(g.axis_conductance, expected, rtol=1e-15)
    if len(spacing) == 2:
        assert g.axis_conductance.tolist() == [1.0, 1.0]  # equal spacing in 2-D: exactly 1


@pytest.mark.parametrize("method", ["direct", "multigrid"])
@pytest.mark.parametrize("exponent", [-1000, -400, 400])
def test_grid_map_scales_exactly_with_power_of_two_spacing(method, exponent):
    # In 3-D the conductance is the spacing; scaling by a power of two is exact in every
    # floating-point operation of the solve, so the map is the unit map over 2**exponent
    shape = (6, 7, 5)
    unit = solve_activity(GridGraph(shape), 0, 209, method=method)
    scaled = solve_activity(GridGraph(shape, spacing=2.0**exponent), 0, 209, method=method)
    assert scaled.status == unit.status == "converged"
    np.testing.assert_array_equal(np.ldexp(scaled.activity, exponent), unit.activity)


@pytest.mark.parametrize("method", ["direct", "amg"])
@pytest.mark.parametrize("exponent", [-1000, 1000])
def test_graph_map_scales_exactly_with_power_of_two_conductance(method, exponent):
    rng = np.random.default_rng(5)
    positions = rng.random((40, 2))
    edges = [[i, i + 1] for i in range(39)] + [[i, i + 5] for i in range(35)]
    conductance = rng.uniform(0.5, 2.0, len(edges))
    unit = solve_activity(Graph(positions, edges, conductance), 0, 39, method=method)
    scaled = solve_activity(Graph(positions, edges, np.ldexp(conductance, exponent)), 0, 39,
                            method=method)
    assert scaled.status == unit.status == "converged"
    np.testing.assert_array_equal(np.ldexp(scaled.activity, exponent), unit.activity)


@pytest.mark.parametrize("shape, periodic", GRIDS.values(), ids=GRIDS.keys())
def test_grid_laplacian_equals_general_graph(shape, periodic):
    rng = np.random.default_rng(3)
    g = GridGraph(shape, spacing=rng.uniform(0.5, 2, len(shape)), periodic=periodic)
    general = Graph(g.positions, g.edges, g.conductance)
    blocked = rng.random(g.n_nodes) < 0.3
    lg = g.laplacian(blocked).toarray()
    np.testing.assert_allclose(lg, general.laplacian(blocked).toarray())
    np.testing.assert_allclose(lg.sum(axis=1), 0, atol=1e-12)  # Laplacian rows sum to zero
    assert np.all(lg[blocked] == 0) and np.all(lg[:, blocked] == 0)  # Neumann: edges removed


@pytest.mark.parametrize("shape, periodic", GRIDS.values(), ids=GRIDS.keys())
def test_structured_degree_and_matvec_match_csr(shape, periodic):
    rng = np.random.default_rng(4)
    g = GridGraph(shape, spacing=rng.uniform(0.5, 2, len(shape)), periodic=periodic)
    blocked = rng.random(g.n_nodes) < 0.3
    w = g.adjacency(blocked)
    v = rng.normal(size=g.n_nodes)
    np.testing.assert_allclose(g.degree(blocked), np.asarray(w.sum(axis=1)).ravel())
    np.testing.assert_allclose(g.adjacency_matvec(v, blocked), w @ v)
    np.testing.assert_allclose(g.adjacency_matvec(v), g.adjacency() @ v)


def random_grid_masks(min_side, max_dim):
    """Hypothesis arguments of a random grid with obstacles: ``shape`` (1 to ``max_dim``
    axes of ``min_side`` to 9 cells), ``periodic_bits`` (one bit per axis), an obstacle
    ``density`` and a ``seed``."""
    return dict(shape=st.lists(st.integers(min_side, 9), min_size=1, max_size=max_dim),
                periodic_bits=st.integers(0, 2**max_dim - 1), density=st.floats(0.0, 0.7),
                seed=st.integers(0, 2**31))


@settings(max_examples=30, deadline=None)
@given(**random_grid_masks(3, 3))
def test_components_match_scipy(shape, periodic_bits, density, seed):
    rng = np.random.default_rng(seed)
    periodic = [bool(periodic_bits >> a & 1) for a in range(len(shape))]
    g = GridGraph(shape, periodic=periodic)
    blocked = rng.random(g.n_nodes) < density
    n_comp, labels = g.connected_components(blocked)
    # oracle: scipy on the materialised free subgraph
    _, ref = csgraph.connected_components(g.adjacency(blocked), directed=False)
    free = ~blocked
    assert np.all(labels[blocked] == -1)
    if free.any():
        assert n_comp == len(np.unique(ref[free]))
        # same partition: label pairs are in one-to-one correspondence
        pairs = set(zip(labels[free], ref[free], strict=True))
        assert len(pairs) == n_comp
        assert set(labels[free]) == set(range(n_comp))
    else:
        assert n_comp == 0


def test_graph_merges_duplicates_and_canonicalises():
    pos = np.zeros((4, 2))
    g = Graph(pos, [[0, 1], [1, 0], [2, 3], [3, 1]], conductance=[1.0, 2.0, 0.5, 4.0])
    np.testing.assert_array_equal(g.edges, [[0, 1], [1, 3], [2, 3]])
    np.testing.assert_allclose(g.conductance, [3.0, 4.0, 0.5])  # parallel connections add
    np.testing.assert_array_equal(g.neighbors(1), [0, 3])
    lap = g.laplacian().toarray()
    np.testing.assert_allclose(lap.sum(axis=1), 0)
    assert lap[0, 1] == -3.0


def test_graph_components_and_blocking():
    pos = np.zeros((5, 1))
    g = Graph(pos, [[0, 1], [1, 2], [3, 4]])
    n, labels = g.connected_components()
    assert n == 2 and labels[0] == labels[2] != labels[3]
    n, labels = g.connected_components(np.array([False, True, False, False, False]))
    assert n == 3 and labels[1] == -1 and labels[0] != labels[2]


@pytest.mark.parametrize("shape, periodic", GRIDS.values(), ids=GRIDS.keys())
def test_index_cell_locate_roundtrip(shape, periodic):
    g = GridGraph(shape, spacing=0.25, origin=-1.0, periodic=periodic)
    idx = np.arange(g.n_nodes)
    cells = g.cell(idx)
    np.testing.assert_array_equal(g.index(cells), idx)
    np.testing.assert_array_equal(g.locate(g.positions), cells)
    # a point a little off a cell centre still maps to that cell
    jitter = np.random.default_rng(0).uniform(-0.12, 0.12, g.positions.shape)
    np.testing.assert_array_equal(g.locate(g.positions + jitter), cells)
    assert g.index(cells[-1]) == g.n_nodes - 1


def test_locate_wraps_periodic_axes_and_clips_others():
    g = GridGraph((4, 4), spacing=1.0, periodic=(True, False))
    np.testing.assert_array_equal(g.locate([4.2, 1.0]), [0, 1])  # 4 cells: 4.2 wraps to 0
    np.testing.assert_array_equal(g.locate([-1.0, 9.0], clip=True), [3, 3])
    np.testing.assert_array_equal(g.index([-1, 2]), g.index([3, 2]))


def test_large_grid_is_lazy():
    g = GridGraph((5000, 5000, 10))  # 250 M cells: fine as long as nothing is materialised
    assert g.n_nodes == 250_000_000
    assert g.n_edges == sum(g.axis_edge_counts())
    assert g.index([4999, 4999, 9]) == g.n_nodes - 1
    assert isinstance(g.cell(7), np.ndarray)


def test_adjacency_is_symmetric():
    g = GridGraph((5, 6), periodic=True)
    w = g.adjacency(np.random.default_rng(1).random(30) < 0.2)
    assert (abs(w - w.T)).max() == 0
    assert sp.isspmatrix_csr(w) or w.format == "csr"


@settings(max_examples=60, deadline=None)
@given(**random_grid_masks(1, 4))
def test_compiled_degree_equals_numpy_twin_bit_for_bit(shape, periodic_bits, density, seed):
    # the refresh path recomputes degrees in the reference's order: bit for bit
    rng = np.random.default_rng(seed)
    shape = tuple(shape)
    periodic = tuple(bool(periodic_bits >> a & 1) and n >= 3 for a, n in enumerate(shape))
    conductances = tuple(rng.uniform(0.3, 3.0, len(shape)))
    free = rng.random(shape) >= density
    np.testing.assert_array_equal(
        grid_degree(shape, conductances, periodic, free),
        grid_degree_reference(shape, conductances, periodic, free))


# ---------------------------------------------------------------------------------------
# coarse coding of continuous points
# ---------------------------------------------------------------------------------------
@settings(max_examples=150, deadline=None)
@given(data=st.data(), dim=st.integers(1, 3))
def test_coarse_code_is_multilinear_interpolation_on_the_free_cells(data, dim):
    periodic = tuple(data.draw(st.lists(st.booleans(), min_size=dim, max_size=dim)))
    shape = tuple(data.draw(st.integers(3 if p else 1, 6)) for p in periodic)
    spacing = tuple(data.draw(st.lists(st.floats(0.1, 3.0), min_size=dim, max_size=dim)))
    graph = GridGraph(shape, spacing=spacing, origin=-1.5, periodic=periodic)
    # inside the span of the cell centres (a periodic axis: up to the wrap cell)
    u = np.array([data.draw(st.floats(0.0, n - (0.0 if p else 1.0))) for n, p in
                  zip(shape, periodic, strict=True)])
    point = -1.5 + u * np.array(spacing)
    blocked = np.array(data.draw(st.lists(st.booleans(), min_size=graph.n_nodes,
                                          max_size=graph.n_nodes)))
    # the corners and their weights, brute force: every cell within one spacing per axis
    weights = np.zeros(graph.n_nodes)
    for i, cell in enumerate(itertools.product(*[range(n) for n in shape])):
        w = 1.0
        for k in range(dim):
            d = abs(u[k] - cell[k])
            if periodic[k]:
                d = min(d, shape[k] - d)
            w *= max(0.0, 1.0 - d)
        weights[i] = w
    free_weights = np.where(blocked, 0.0, weights)
    if free_weights.sum() <= 1e-12:
        if free_weights.sum() == 0:
            with pytest.raises(ValueError, match="inside an obstacle"):
                graph.coarse_code(point, blocked)
        return
    got = graph.coarse_code(point, blocked)
    np.testing.assert_allclose(got, free_weights / free_weights.sum(), atol=1e-9)
    assert got.sum() == pytest.approx(1.0) and got.min() >= 0
    assert not np.any(got[blocked] > 0)
    # with nothing blocked the weights reproduce the point (away from a periodic seam)
    plain = graph.coarse_code(point)
    if not any(p and x > n - 1 for p, x, n in zip(periodic, u, shape, strict=True)):
        np.testing.assert_allclose(plain @ graph.positions, point, atol=1e-9)


def test_coarse_code_clips_outside_and_rejects_bad_points():
    graph = GridGraph((4, 5))
    np.testing.assert_array_equal(graph.coarse_code([-3.0, 2.0]),
                                  np.eye(graph.n_nodes)[graph.index((0, 2))])
    at_centre = graph.coarse_code([1.0, 2.0])
    assert at_centre[graph.index((1, 2))] == 1.0 and at_centre.sum() == 1.0
    blocked = np.zeros((4, 5), bool)
    blocked[1:3, 2:4] = True
    with pytest.raises(ValueError, match="inside an obstacle"):
        graph.coarse_code([1.5, 2.5], blocked)
    with pytest.raises(ValueError, match="point must have shape"):
        graph.coarse_code([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="finite"):
        graph.coarse_code([np.nan, 1.0])
    with pytest.raises(ValueError, match="blocked must have 20 entries"):
        graph.coarse_code([1.0, 1.0], np.zeros(7, bool))


@pytest.mark.parametrize("periodic", [(False, False), (True, True), (False, True)])
def test_compiled_degree_of_a_large_plane_equals_numpy_twin(periodic):
    # the 2-D kernel (both axes in one pass over the rows) on a map of realistic size
    free = np.random.default_rng(7).random((601, 333)) >= 0.3
    np.testing.assert_array_equal(grid_degree(free.shape, (0.7, 1.9), periodic, free),
                                  grid_degree_reference(free.shape, (0.7, 1.9), periodic, free))


@settings(max_examples=100, deadline=None)
@given(
    shape=st.lists(st.integers(3, 40), min_size=1, max_size=4),
    data=st.data(),
)
def test_cell_box_is_the_cells_extent_bit_for_bit(shape, data):
    dim = len(shape)
    reals = st.floats(-1e3, 1e3, allow_subnormal=False)
    spacing = data.draw(st.lists(st.floats(1e-3, 1e3), min_size=dim, max_size=dim))
    origin = data.draw(st.lists(reals, min_size=dim, max_size=dim))
    graph = GridGraph(shape, spacing=spacing, origin=origin, periodic=True)
    low, high, period = cell_box(graph)
    # the expressions the streamline front door, its kernel and the seam plot each had
    np.testing.assert_array_equal(low, graph.origin - 0.5 * graph.spacing)
    np.testing.assert_array_equal(high, graph.origin + (np.asarray(shape) - 0.5) * graph.spacing)
    np.testing.assert_array_equal(period, graph.spacing * np.asarray(shape, dtype=float))
    positions = graph.positions
    assert np.all((positions > low) & (positions < high))
    # the boxes span a period, up to the rounding of low and high
    rounding = 4 * np.finfo(float).eps * (np.abs(graph.origin) + period)
    assert np.all(np.abs((high - low) - period) <= rounding)
