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

The names below are imported on first use (PEP 562): ``import pda_net`` stays cheap, and the
``pda-net`` command line, which imports this package, does not load the simulator or
scipy.optimize for a subcommand that does not need them (``pda-net plan``).
"""

import importlib

#: submodule of each public name
_SUBMODULES = {
    "_delaunay": (
        "DelaunayAgreement",
        "delaunay_agreement",
        "delaunay_edges",
        "induced_delaunay_edges",
    ),
    "_evaluation": (
        "EvaluationResult",
        "evaluate_network",
        "learning_curves",
        "run_arm_protocol",
        "run_bioreactor_protocol",
        "sign_properness_margins",
    ),
    "_exploration": (
        "ARM_START",
        "ARM_TARGET",
        "BIOREACTOR_SET_POINTS",
        "Exploration",
        "OperatingRegion",
        "default_region",
    ),
    "_geometry": ("GeometryLayer", "NotFittedError"),
    "_interneurons": ("Interneurons", "directed_connections", "sense", "speed_at"),
    "_io": ("ModelFileError", "SCHEMA_VERSION", "load_network", "save_network"),
    "_lateral": ("LateralConnections",),
    "_network": ("PDANetwork",),
    "_occupancy": (
        "Ball",
        "Box",
        "Region",
        "as_shape",
        "occupy_obstacle",
        "occupy_obstacles",
        "occupy_point",
    ),
    "_pda_map": ("OnlinePDAMap", "PDAMap", "coarse_code"),
    "_planning": ("FollowResult", "NetworkPlanner"),
}
_OWNER = {name: module for module, names in _SUBMODULES.items() for name in names}

__all__ = sorted(_OWNER)


def __getattr__(name):
    module = _OWNER.get(name)
    if module is None:
        raise AttributeError(f"module 'pda_net' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"pda_net.{module}"), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
