"""Shared test configuration.

Hypothesis draws its examples from a fixed seed (``derandomize``), so CI runs the same cases
every time and a failure is reproducible; set ``HYPOTHESIS_PROFILE=explore`` to draw new ones.
"""

import os

import numpy as np
import pytest
from hypothesis import settings

settings.register_profile("deterministic", derandomize=True, database=None)
settings.register_profile("explore", max_examples=500)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))


@pytest.fixture
def check_symmetric_positive():
    """``check(hierarchy, mask, rng)``: the multigrid preconditioner B is symmetric and
    positive on random vectors supported on ``mask`` (what CG needs; rounding only: the
    two bilinear forms agree to rel 1e-10)."""

    def check(hierarchy, mask, rng):
        n = hierarchy.levels[0].n
        u, v = rng.normal(size=n) * mask, rng.normal(size=n) * mask
        bu, bv = np.empty(n), np.empty(n)
        hierarchy.precondition(u, bu)
        hierarchy.precondition(v, bv)
        assert u @ bv == pytest.approx(v @ bu, rel=1e-10)
        assert v @ bv > 0 and u @ bu > 0

    return check

