"""Robots, their parameters, kinematics and CasADi models (the bottom layer of the toolkit but rprs.util).

The names here are the 3-RPRS's, the default robot; every robot (``robots()``, the 6-UPS
among them) answers the same through its ``Robot`` (``get(name)``, ``robot_of(design)``).

>>> from rprs.dynamics import model, ik, DESIGNS
"""

from .forward_kinematics import FKError, FKSolution, FKTrack, fk, fk_all, fk_track
from .kinematics import (
    LIMIT_NAMES,
    IKSolution,
    ReachError,
    check_pose,
    ik,
    jacobian,
    margins,
    require_reachable,
    singularity_measure,
    worst_margin,
)
from .params import (
    DESIGNS,
    TABLE2,
    WORKSPACES,
    Box,
    Friction,
    Geometry,
    GeometryBatch,
    Inertia,
    ReachLimits,
    design,
    workspace,
)
from .robot import Joint, Robot, Variable, get, robot_of, robots

_LAZY = {"Library": "equations", "Model": "equations", "library": "equations", "model": "equations"}


def __getattr__(name):
    # The CasADi model is imported on first use, so that numpy-only work starts fast.
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "Box",
    "DESIGNS",
    "FKError",
    "FKSolution",
    "FKTrack",
    "Friction",
    "Geometry",
    "GeometryBatch",
    "IKSolution",
    "Inertia",
    "Joint",
    "LIMIT_NAMES",
    "Library",
    "Model",
    "ReachError",
    "ReachLimits",
    "Robot",
    "TABLE2",
    "Variable",
    "WORKSPACES",
    "check_pose",
    "design",
    "fk",
    "fk_all",
    "fk_track",
    "get",
    "ik",
    "jacobian",
    "library",
    "margins",
    "model",
    "require_reachable",
    "robot_of",
    "robots",
    "singularity_measure",
    "workspace",
    "worst_margin",
]
