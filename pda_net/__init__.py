"""The self-organising network of Section 4 (Fig. 9) of Szepesvári & Lőrincz.

Layers: a geometry-discretising layer learned by winner-takes-all competition
(:class:`GeometryLayer`), lateral connections learned by competitive Hebbian learning
(:class:`LateralConnections`, compared with the induced Delaunay graph by
:func:`delaunay_agreement`), occupancy of nodes by the plant, the goal and obstacles, planning by
activity spreading on the learned graph (:class:`NetworkPlanner`), interneurons on the directed
lateral connections, and the control layer: the Hebbian Position-and-Direction-to-Action map
(:class:`PDAMap`), an estimate Φ̂(q, q̇) = Â(q) q̇ + b̂(q) that every SDS controller of
:mod:`sim` accepts. :class:`PDANetwork` composes the layers and learns them from
:class:`Exploration` of a plant; :func:`save_network` / :func:`load_network` store it.
"""

from pda_net._delaunay import (
    DelaunayAgreement,
    delaunay_agreement,
    delaunay_edges,
    induced_delaunay_edges,
)
from pda_net._evaluation import (
    EvaluationResult,
    evaluate_network,
    learning_curves,
    run_arm_protocol,
    run_bioreactor_protocol,
    sign_properness_margins,
)
from pda_net._exploration import (
    ARM_START,
    ARM_TARGET,
    BIOREACTOR_SET_POINTS,
    Exploration,
    OperatingRegion,
    default_region,
)
from pda_net._geometry import GeometryLayer, NotFittedError
from pda_net._interneurons import Interneurons, directed_connections, sense, speed_at
from pda_net._io import SCHEMA_VERSION, ModelFileError, load_network, save_network
from pda_net._lateral import LateralConnections
from pda_net._network import PDANetwork
from pda_net._occupancy import (
    Ball,
    Box,
    Region,
    as_shape,
    occupy_obstacle,
    occupy_obstacles,
    occupy_point,
)
from pda_net._pda_map import OnlinePDAMap, PDAMap, coarse_code
from pda_net._planning import FollowResult, NetworkPlanner

__all__ = [
    "ARM_START",
    "ARM_TARGET",
    "BIOREACTOR_SET_POINTS",
    "SCHEMA_VERSION",
    "Ball",
    "Box",
    "DelaunayAgreement",
    "EvaluationResult",
    "Exploration",
    "FollowResult",
    "GeometryLayer",
    "Interneurons",
    "LateralConnections",
    "ModelFileError",
    "NetworkPlanner",
    "NotFittedError",
    "OnlinePDAMap",
    "OperatingRegion",
    "PDAMap",
    "PDANetwork",
    "Region",
    "as_shape",
    "coarse_code",
    "default_region",
    "delaunay_agreement",
    "delaunay_edges",
    "directed_connections",
    "evaluate_network",
    "induced_delaunay_edges",
    "learning_curves",
    "load_network",
    "occupy_obstacle",
    "occupy_obstacles",
    "occupy_point",
    "run_arm_protocol",
    "run_bioreactor_protocol",
    "save_network",
    "sense",
    "sign_properness_margins",
    "speed_at",
]
