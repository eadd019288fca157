"""The one place where the numba flags of ``planners`` are set.

``cache=True`` writes compiled kernels next to the sources, so the second run of a
command does not recompile (numba compile time is user time).
"""

import numba

JIT_OPTIONS = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}


def njit(function=None, **overrides):
    """``numba.njit`` with the project's flags; usable bare or with overrides."""
    options = {**JIT_OPTIONS, **overrides}
    if function is None:
        return lambda f: numba.njit(**options)(f)
    return numba.njit(**options)(function)
