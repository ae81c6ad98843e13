"""Forward kinematics of the 3-RPRS: every assembly mode for given joints, and whole joint logs.

- ``fk_all`` (``fk_closure``): every pose mu with IK(mu) = q, from the closure univariate;
- ``fk`` (``fk_closure``): one of them, the working mode or the one nearest a start pose;
- ``fk_track`` (``fk_track``): a whole joint log, by Newton continuation;
- ``fk_modes``: Newton on IK(mu) = q, and the assembly mode of a solution.
"""

from __future__ import annotations

from .fk_closure import fk, fk_all
from .fk_modes import (
    TOL,
    TOL_OK,
    AssemblyMode,
    FKError,
    FKSolution,
    assembly_mode,
    eval1,
    evaln,
    modes_n,
    newton,
    wrap,
)
from .fk_track import FKTrack, fk_track

__all__ = [
    "TOL",
    "TOL_OK",
    "AssemblyMode",
    "FKError",
    "FKSolution",
    "FKTrack",
    "assembly_mode",
    "eval1",
    "evaln",
    "fk",
    "fk_all",
    "fk_track",
    "modes_n",
    "newton",
    "wrap",
]
