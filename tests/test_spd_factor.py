"""The factors of the local guesses' systems (planners._spd_factor) against dense solves:
the banded Cholesky in its reverse Cuthill-McKee order, and which factor is chosen."""

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from planners import GridGraph
from planners._spd_factor import BandedCholesky, factor_spd


def grid_system(shape, rng, blocked_share=0.2):
    """A grid Laplacian on random free cells of ``shape`` plus a positive leak on a few of
    them (what a box or ball with zero outside looks like): SPD, as CSC."""
    graph = GridGraph(shape)
    free = rng.random(graph.n_nodes) >= blocked_share
    free[rng.integers(graph.n_nodes)] = True
    cells = np.flatnonzero(free)
    lap = graph.laplacian(~free).tocsr()[cells][:, cells]
    leak = np.zeros(cells.size)
    leak[rng.choice(cells.size, size=max(1, cells.size // 10), replace=False)] = 1.0
    # every piece of the free cells needs a leak to be definite: one on each
    n_pieces, piece = sp.csgraph.connected_components(lap, directed=False)
    leak[np.unique(piece, return_index=True)[1]] += 0.5
    return sp.csc_matrix(lap + sp.diags(leak))


@settings(max_examples=60, deadline=None)
@given(rows=st.integers(1, 9), cols=st.integers(1, 40), seed=st.integers(0, 2**31),
       columns=st.integers(0, 3))
def test_the_banded_factor_solves_like_a_dense_solve(rows, cols, seed, columns):
    rng = np.random.default_rng(seed)
    matrix = grid_system((rows, cols), rng)
    factor = factor_spd(matrix, max_work=np.inf)  # always the band
    assert isinstance(factor, BandedCholesky)
    b = rng.normal(size=(matrix.shape[0], columns) if columns else matrix.shape[0])
    dense = matrix.toarray()
    want = np.linalg.solve(dense, b)
    scale = np.abs(want).max() + np.abs(b).max()
    np.testing.assert_allclose(factor.solve(b), want, rtol=0,
                               atol=1e-10 * np.linalg.cond(dense) * scale)
    assert factor.bandwidth <= max(rows, cols)  # at most a row of the strip


def test_a_corridor_is_a_narrow_band_and_a_square_box_a_sparse_lu():
    rng = np.random.default_rng(1)
    corridor = factor_spd(grid_system((8, 250), rng, blocked_share=0.0))
    assert isinstance(corridor, BandedCholesky) and corridor.bandwidth <= 9
    matrix = grid_system((90, 90), rng, blocked_share=0.0)
    square = factor_spd(matrix)  # a band 90 wide: n w^2 ~ 7e7
    assert not isinstance(square, BandedCholesky)
    b = rng.normal(size=matrix.shape[0])
    np.testing.assert_allclose(matrix @ square.solve(b), b, rtol=0, atol=1e-9)


def test_a_matrix_that_is_not_positive_definite_is_refused():
    graph = GridGraph((4, 30))
    singular = sp.csc_matrix(graph.laplacian(np.zeros(graph.n_nodes, dtype=bool)))
    with pytest.raises(np.linalg.LinAlgError):
        factor_spd(singular - sp.identity(graph.n_nodes, format="csc"), max_work=np.inf)
