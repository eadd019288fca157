"""Shared test configuration.

Hypothesis draws its examples from a fixed seed (``derandomize``), so CI runs the same cases
every time and a failure is reproducible; set ``HYPOTHESIS_PROFILE=explore`` to draw new ones.
"""

import os

from hypothesis import settings

settings.register_profile("deterministic", derandomize=True, database=None)
settings.register_profile("explore", max_examples=500)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))
