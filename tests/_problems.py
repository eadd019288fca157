"""Planning problems for the set-up update tests (a helper module, not a test file)."""

from planners._solve import Problem
from planners._sources import node_weights


def problem(graph, blocked, boundary, source, sink):
    """The :class:`Problem` of plant ``source`` and goal ``sink`` (node indices)."""
    n = graph.n_nodes
    return Problem(graph, node_weights(source, n, "source"), node_weights(sink, n, "sink"),
                   blocked, boundary)
