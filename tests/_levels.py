"""Random structured levels for the kernel tests (a helper module, not a test file)."""

import numpy as np


def level_on(active, periodic, rng, p_cut, dirichlet, per_edge=True):
    """A structured level over the ``active`` cells as the solver builds one: (diag, excess,
    conductances), all of ``active.shape``.

    Conductances join active neighbours only (wrapped on periodic axes, zero across the end
    of the others), a fraction ``p_cut`` of them cut; random per edge in [0.5, 2], or one
    random value per axis (``per_edge=False``: a grid's ``axis_conductance``, which 3-D
    levels need); ``dirichlet``: a random excess (conductance to clamped nodes).
    """
    shape = active.shape
    conds = []
    for a in range(len(shape)):
        c = rng.uniform(0.5, 2.0, shape if per_edge else None)
        c = c * (active & np.roll(active, -1, axis=a)) * (rng.random(shape) >= p_cut)
        if not periodic[a]:
            idx = [slice(None)] * len(shape)
            idx[a] = -1
            c[tuple(idx)] = 0
        conds.append(c)
    diag = sum(c + np.roll(c, 1, axis=a) for a, c in enumerate(conds))
    excess = np.where(active, rng.uniform(0, 1, shape), 0.0) if dirichlet else np.zeros(shape)
    return np.where(active, diag + excess, 0.0), excess, conds


def counts_on(active, excess, conds, rng):
    """A 3-D block-grid level's stencil from a level's per-axis conductances: 0-4 edges of
    one conductance per axis across each face (uint16 counts, 3 bits per axis), as
    :mod:`planners._grid_coarse` builds it. Returns (diag, conds, (packed counts, g))."""
    shape = active.shape
    g = tuple(float(c.max()) for c in conds)
    counts = [np.where(c > 0, rng.integers(1, 5, shape), 0).astype(np.uint16) for c in conds]
    conds = [ga * n for ga, n in zip(g, counts, strict=True)]
    diag = sum(c + np.roll(c, 1, axis=a) for a, c in enumerate(conds))
    diag = np.where(active, diag + excess, 0.0)
    packed = counts[0] | (counts[1] << 3) | (counts[2] << 6)
    return diag, conds, (packed, g)
