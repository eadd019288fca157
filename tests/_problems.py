"""Planning problems and level comparisons for the set-up update tests (a helper module,
not a test file)."""

import numpy as np

from planners._solve import Problem
from planners._sources import node_weights


def problem(graph, blocked, boundary, source, sink):
    """The :class:`Problem` of plant ``source`` and goal ``sink`` (node indices)."""
    n = graph.n_nodes
    return Problem(graph, node_weights(source, n, "source"), node_weights(sink, n, "sink"),
                   blocked, boundary)


def assert_same_grid_level(a, b):
    """Two structured grid levels hold the same arrays and flags, bit for bit."""
    for name in ("diag", "excess", "inv_diag"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    if a.three:
        np.testing.assert_array_equal(a.mask, b.mask)
        assert a.g == b.g
    else:
        for ca, cb in zip(a._c, b._c, strict=True):
            np.testing.assert_array_equal(ca, cb)
    assert (a.independent_colours, a.wraps_axis0) == (b.independent_colours, b.wraps_axis0)
    assert a._bands.possible == b._bands.possible
