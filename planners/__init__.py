"""Diffusion planners: equilibrium activity maps of activity spreading (Section 4).

Unit inflow at the plant, unit outflow at the goal, spreading along the lateral connections
of a graph (a regular grid or a learned one), obstacles blocking it; the descent of the
equilibrium map leads from the plant to the goal.
"""

from ._graph import Graph
from ._grid import GridGraph
from ._result import ActivityResult
from ._solve import SOLVERS, register_solver, solve_activity
from ._solver_base import ActivitySolver

__all__ = [
    "ActivityResult",
    "ActivitySolver",
    "Graph",
    "GridGraph",
    "SOLVERS",
    "register_solver",
    "solve_activity",
]

# --- speed fields, paths, certificates, c-space, baselines, plotting (second engineer) ---
