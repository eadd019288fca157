"""Fast set-up of the first coarse level of grid multigrid: block pieces and their Galerkin.

:func:`block_aggregate` and :func:`block_galerkin` return exactly what the generic
block-by-block kernels ``_block_aggregate._aggregate_generic`` and
``_block_galerkin._galerkin_generic`` return: the same
aggregate numbering (blocks in C order, the pieces of a block in the order of their first
active cell) and the same CSR arrays, bit for bit. The generic kernels (formerly
``_multigrid.grid_block_aggregate`` / ``grid_galerkin``) are the slow reference the tests
compare with (``_block_aggregate._aggregate(..., generic=True)``,
``_block_galerkin._galerkin(..., generic=True)``) and run
the shapes the fast paths do not cover. The speed comes from specialising on the 2 x 2 (x 2)
block: the aggregation in :mod:`planners._block_aggregate` (a table lookup of each block's
pieces by its active and edge bits), the Galerkin product in :mod:`planners._block_galerkin`
(two sweeps: the faces between blocks, then the rows). Both share the memory layout:

Outputs and scratch are NumPy arrays passed in (large ones get huge pages):
first-touch page faults of numba-allocated arrays cost more than the kernels here. The
returned ``indices``/``data`` are views of buffers sized by an upper bound (8 entries per
2-D block, 24 per 3-D block); the untouched rest costs address space only.

Measured on the shared 2-core machine (other sessions running; min of 5 after a warm-up, the
old functions then the new in one process, repeated over an hour; the benchmark's maps
``random_blocks(1024, 0.2, block_size=(2, 32), seed=0, ...)`` and ``random_blocks((128,) * 3,
0.15, block_size=(2, 10), seed=0, ...)``, conductances from ``grid_conductances``, diagonal
their sums as in the tests), in milliseconds:

=============  ====================  =====================  ================
map            aggregate old -> new  Galerkin old -> new    both old -> new
=============  ====================  =====================  ================
1024^2 blocks  9.5-10.4 -> 1.6-1.9   27.3-28.6 -> 7.3-8.0   37-39 -> 9-10
128^3 blocks   25-27 -> 4.6-8.6      50-52 -> 15.7-18.1     75-79 -> 21-27
=============  ====================  =====================  ================

The spread in 3-D follows the machine's load (first-touch page faults and memory bandwidth:
the aggregation reads 50 MB and writes 16 MB, the Galerkin reads 96 MB). Where the 3-D
Galerkin goes: ~9 ms sweep 1 (a third of it the one-piece diagonals, vector loops of 64
blocks whose alias checks and gathers dominate), ~3.5 ms sweep 2, ~2 ms first touches of
the outputs. In ``GridMultigridSolver`` (patched in for a check, not committed) the set-up
went 0.101 -> 0.060 s at 1024^2 and 0.185 -> 0.122 s at 128^3 with identical solves.
"""

from ._block_aggregate import block_aggregate, missing_axes
from ._block_galerkin import block_galerkin

__all__ = ["block_aggregate", "block_galerkin", "missing_axes"]
