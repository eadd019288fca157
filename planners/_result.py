"""The result of an equilibrium (or relaxation) solve: the activity map and its bookkeeping."""

from dataclasses import dataclass, field

import numpy as np

__all__ = ["ActivityResult"]


@dataclass(eq=False)
class ActivityResult:
    """Equilibrium activity map of the spreading equation ``L a = s`` and how it was found.

    Attributes
    ----------
    activity : ndarray of shape (n_nodes,)
        The map, NaN-free. Its maximum is at the plant, its minimum at the goal. Normalisation
        (the pure-Neumann map is defined up to a constant per connected component): the
        smallest activity on each reached component is 0 (attained at a goal node by the
        maximum principle). Nodes that take no part (blocked nodes, free nodes cut off from
        plant and goal) hold the largest reached activity, the "high" value, so a descent that
        ignores ``reached`` still never enters them. With ``boundary="dirichlet"`` obstacles
        hold their clamp value 1, the goal 0, and the plant takes no part in the field.
    reached : ndarray of bool, shape (n_nodes,)
        Nodes of the free components that contain both plant and goal weight.
    reachable : bool
        The plant and the goal share a free component.
    status : str
        ``"converged"``, ``"unreachable"``, ``"max_iter"``, ``"time_budget"``, or
        ``"stagnated"`` (the true residual stalls above ``rtol`` at the floating-point floor
        of a map with a very large range, e.g. a long maze; ``residual`` says how close).
    message : str
        Notes, "; "-separated, empty when there are none: why an iterative solve stopped
        short of ``rtol`` (status "max_iter", "time_budget" or "stagnated": the iterations
        and the relative residual it reached), plant/goal weight dropped in components
        without the other, a flat Dirichlet field.
    residual : float
        Relative residual ``||s - L a|| / ||s||`` (2-norm over the system's unknowns).
    iterations : int
        Solver iterations (CG iterations / multigrid cycles / relaxation steps; 1 for a
        direct solve, 0 when nothing had to be solved).
    seconds : float
        Wall time of the solve, setup included.
    method : str
    blocked : ndarray of bool, shape (n_nodes,)
    boundary : str
        ``"neumann"`` or ``"dirichlet"``.
    source, sink : ndarray of shape (n_nodes,)
        Plant inflow and goal outflow weights actually used (unit totals on the reached part;
        with Dirichlet walls the plant weights select the component only).
    graph : Graph
        The graph the map lives on (for :meth:`edge_flux`).
    info : dict
        Solver-specific counters (levels, setup seconds, sweep equivalents, ...).
    """

    activity: np.ndarray
    reached: np.ndarray
    reachable: bool
    status: str
    message: str
    residual: float
    iterations: int
    seconds: float
    method: str
    blocked: np.ndarray
    boundary: str
    source: np.ndarray
    sink: np.ndarray
    graph: object = field(repr=False)
    info: dict = field(default_factory=dict)

    @property
    def converged(self):
        return self.status == "converged"

    def activity_grid(self):
        """The map in grid shape (only for a :class:`GridGraph`)."""
        shape = getattr(self.graph, "shape", None)
        if shape is None:
            raise TypeError("activity_grid needs a GridGraph")
        return self.activity.reshape(shape)

    def edge_flux(self):
        """Activity flux along each edge, ndarray of shape (n_edges,).

        ``conductance * (a[i] - a[j])`` for edge ``(i, j)`` of ``graph.edges``: what the
        interneuron sitting on that lateral connection senses. Positive when activity flows
        from ``i`` to ``j`` (downhill towards the goal). Zero on edges that take no part in
        spreading (Neumann: an endpoint blocked or unreached).
        """
        e = self.graph.edges
        a = self.activity
        flux = self.graph.conductance * (a[e[:, 0]] - a[e[:, 1]])
        if self.boundary == "neumann":
            live = self.reached[e[:, 0]] & self.reached[e[:, 1]]
        else:  # Dirichlet: edges into clamped obstacles carry flux; between two obstacles none
            live = ~(self.blocked[e[:, 0]] & self.blocked[e[:, 1]])
            live &= self.reached[e[:, 0]] | self.reached[e[:, 1]]
        flux[~live] = 0.0
        return flux

    def __repr__(self):
        return (
            f"ActivityResult(status={self.status!r}, reachable={self.reachable}, "
            f"residual={self.residual:.2e}, iterations={self.iterations}, "
            f"seconds={self.seconds:.4f}, method={self.method!r})"
        )
