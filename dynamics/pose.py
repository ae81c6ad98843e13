"""What every robot's kinematics shares: eq. 2, the numeric namespaces, and the reach error types.

The kinematics of each robot is written once over a namespace ``o`` (``MATH`` for Python
floats, ``NUMPY`` for arrays that broadcast, ``CASADI`` for symbols), so that one text
gives the numeric IK, the vectorised margins and the compiled model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

# Numbers for a kernel: Python floats (one pose, a few microseconds) or numpy arrays (many at once).
MATH = SimpleNamespace(
    cos=math.cos, sin=math.sin, sqrt=math.sqrt, atan2=math.atan2, pos=lambda x: max(x, 0.0), acos=math.acos
)
NUMPY = SimpleNamespace(
    cos=np.cos, sin=np.sin, sqrt=np.sqrt, atan2=np.arctan2, pos=lambda x: np.maximum(x, 0.0), acos=np.arccos
)


def casadi_ops() -> SimpleNamespace:
    """CasADi's functions, in the namespace's names (imported only when asked)."""
    import casadi as ca

    return SimpleNamespace(
        cos=ca.cos, sin=ca.sin, sqrt=ca.sqrt, atan2=ca.atan2, pos=lambda x: ca.fmax(x, 0.0), acos=ca.acos
    )


def ops(x) -> SimpleNamespace:
    """numpy functions for numbers and arrays, CasADi's for its symbols."""
    if type(x).__module__.startswith("casadi"):
        return casadi_ops()
    return NUMPY


def rotation_entries(alpha, beta, gamma):
    """Eq. 2, R = Rz(alpha) Ry(beta) Rx(gamma), as a 3x3 nested list of entries."""
    o = ops(alpha)
    ca_, sa = o.cos(alpha), o.sin(alpha)
    cb, sb = o.cos(beta), o.sin(beta)
    cg, sg = o.cos(gamma), o.sin(gamma)
    return [
        [ca_ * cb, ca_ * sb * sg - sa * cg, ca_ * sb * cg + sa * sg],
        [sa * cb, sa * sb * sg + ca_ * cg, sa * sb * cg - ca_ * sg],
        [-sb, cb * sg, cb * cg],
    ]


def rotation(angles) -> np.ndarray:
    """Rotation matrices of eq. 2 for angles (..., 3) -> (..., 3, 3)."""
    a = np.asarray(angles, dtype=float)
    rows = rotation_entries(a[..., 0], a[..., 1], a[..., 2])
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def rotation_sx(alpha, beta, gamma):
    """Eq. 2 as a CasADi 3 x 3 matrix of expressions."""
    import casadi as ca

    R = ca.SX(3, 3)
    for i, row in enumerate(rotation_entries(alpha, beta, gamma)):
        for j, e in enumerate(row):
            R[i, j] = e
    return R


def omega_body(R, x, xdot):
    """Body angular velocity (R^T R_dot)^vee of a rotation R(x) moving with rate xdot (CasADi)."""
    import casadi as ca

    W = R.T @ ca.jtimes(R, x, xdot)
    return ca.vertcat(W[2, 1], W[0, 2], W[1, 0])


def as_poses(mu) -> np.ndarray:
    """Poses as floats, shape (..., 6); ValueError otherwise."""
    mu = np.asarray(mu, dtype=float)
    if mu.shape[-1:] != (6,):
        raise ValueError(f"a pose has six entries [Px, Py, Pz, alpha, beta, gamma]; got shape {mu.shape}")
    return mu


def home(pz) -> np.ndarray:
    """mu_home = (0, 0, Pz, 0, 0, 0) for each height given, shape (..., 6)."""
    pz = np.asarray(pz, dtype=float)
    out = np.zeros(pz.shape + (6,))
    out[..., 2] = pz
    return out


PLATFORM_LIMIT = "a limit of the whole platform (the forward singularity), not of one leg"


@dataclass(frozen=True)
class Violation:
    """One broken limit: which leg (None for the whole platform), which limit, value and bound.

    ``legs`` names both legs of a limit between two legs (a collision); ``leg`` is then the first.
    """

    leg: int | None
    limit: str
    quantity: str
    value: float
    bound: float
    unit: str
    legs: tuple[int, int] | None = None

    def __str__(self) -> str:
        if self.legs is not None:
            where = f"legs {self.legs[0]} and {self.legs[1]}"
        else:
            where = f"leg {self.leg}" if self.leg is not None else "platform"
        side = "below" if self.kind == "min" else "above"
        return (
            f"{where}: {self.limit} limit broken, {self.quantity} = {_fmt(self.value, self.unit)} "
            f"is {side} its bound {_fmt(self.bound, self.unit)}"
        )

    @property
    def kind(self) -> str:
        return "min" if self.value < self.bound else "max"

    def as_dict(self) -> dict:
        out: dict[str, Any] = {
            "leg": self.leg,
            "limit": self.limit,
            "quantity": self.quantity,
            "value": self.value,
            "bound": self.bound,
            "unit": "rad" if self.unit == "deg" else self.unit,
            "message": str(self),
        }
        if self.legs is not None:
            out["legs"] = list(self.legs)
        if self.leg is None:
            out["leg_null_reason"] = PLATFORM_LIMIT
        return out


def _fmt(value: float, unit: str) -> str:
    if unit == "deg":
        return f"{math.degrees(value):.4g} deg"
    return f"{value:.4g} {unit}".rstrip()


class ReachError(ValueError):
    """A pose breaks a reach limit; ``violations`` lists every one."""

    def __init__(self, violations: list[Violation], pose=None, index: int | None = None, prefix: str = ""):
        self.violations = violations
        self.pose = None if pose is None else np.asarray(pose, dtype=float)
        self.index = index
        first = violations[0]
        self.leg, self.limit, self.value, self.bound = first.leg, first.limit, first.value, first.bound
        where = "" if index is None else f"pose {index}: "
        super().__init__(f"{prefix}{where}unreachable pose: " + "; ".join(str(v) for v in violations))


__all__ = [
    "MATH",
    "NUMPY",
    "casadi_ops",
    "ops",
    "rotation_entries",
    "rotation",
    "rotation_sx",
    "omega_body",
    "as_poses",
    "home",
    "Violation",
    "ReachError",
    "PLATFORM_LIMIT",
]
