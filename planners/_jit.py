"""The one place where the numba flags of ``planners`` are set: the project's (:mod:`pda_jit`).

``cache=True`` writes compiled kernels next to the sources, so the second run of a command
does not recompile (numba compile time is user time); :mod:`pda_jit` stamps each cached
kernel with every project module it imports, so that an edit anywhere it could inline
compiles it again.
"""

from pda_jit import JIT_OPTIONS, njit

__all__ = ["JIT_OPTIONS", "njit"]
