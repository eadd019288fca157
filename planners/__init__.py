"""Diffusion planners: equilibrium activity maps of activity spreading (Section 4).

Unit inflow at the plant, unit outflow at the goal, spreading along the lateral connections
of a graph (a regular grid or a learned one), obstacles blocking it; the descent of the
equilibrium map leads from the plant to the goal.
"""

from ._buffers import release_buffers
from ._graph import Graph
from ._grid import GridGraph
from ._memory import avoid_hugepage_stalls
from ._online import OnlinePlanner
from ._relax import relax
from ._result import ActivityResult
from ._solve import SOLVERS, register_solver, solve_activity
from ._solver_base import ActivitySolver
from ._threads import get_num_threads, set_num_threads

__all__ = [
    "ActivityResult",
    "ActivitySolver",
    "Graph",
    "GridGraph",
    "OnlinePlanner",
    "SOLVERS",
    "avoid_hugepage_stalls",
    "get_num_threads",
    "register_solver",
    "release_buffers",
    "relax",
    "set_num_threads",
    "solve_activity",
]

# --- speed fields, paths, certificates, c-space, baselines, plotting (second engineer) ---
from ._baselines import ShortestPath, bfs_reachable, distance_map, path_length, shortest_path
from ._certify import MapCertificate, certify_map
from ._cspace import Box, CSpaceMap, Floor, Sphere, cspace_occupancy
from ._maps import dfs_maze, free_cells, load_map, random_blocks, serpentine_maze
from ._paths import Path, descent_path, streamline
from ._plotting import animate_replanning, plot_activity, plot_path, plot_plan, plot_speed_field
from ._speed import SPEED_PROFILES, SpeedField, node_velocity, speed_field

__all__ += [
    "Box",
    "CSpaceMap",
    "Floor",
    "MapCertificate",
    "Path",
    "SPEED_PROFILES",
    "ShortestPath",
    "SpeedField",
    "Sphere",
    "animate_replanning",
    "bfs_reachable",
    "certify_map",
    "cspace_occupancy",
    "descent_path",
    "dfs_maze",
    "distance_map",
    "free_cells",
    "load_map",
    "node_velocity",
    "path_length",
    "plot_activity",
    "plot_path",
    "plot_plan",
    "plot_speed_field",
    "random_blocks",
    "serpentine_maze",
    "shortest_path",
    "speed_field",
    "streamline",
]
