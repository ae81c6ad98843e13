"""Frozen parameter sets of the 3-RPRS manipulator (SPEC sections 1-3).

Everything is SI: m, kg, kg m^2, rad. Degrees appear only at the edges.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass

import numpy as np

G = 9.81  # m/s^2, along -z


@dataclass(frozen=True)
class Geometry:
    """Geometry of one design.

    Parameters
    ----------
    r : float
        Platform radius: distance from P to each spherical joint, m.
    l : float
        Link length D_i -> C_i, m.
    d_max : float
        Stroke of the prismatic joints, m.
    delta : float
        Height of the passive revolute joint above the guide, m.
    psi : tuple of float
        Angular positions of the spherical joints on the platform, rad.
    R : float or None
        Radius of the circular slider's centre of mass, m; ``None`` means d_max.
    """

    r: float
    l: float
    d_max: float
    delta: float = 0.0
    psi: tuple[float, float, float] = (0.0, 2 * math.pi / 3, 4 * math.pi / 3)
    R: float | None = None

    def __post_init__(self):
        for name in ("r", "l", "d_max"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"geometry: {name} must be a positive finite length in m, got {value}")
        if not math.isfinite(self.delta):
            raise ValueError(f"geometry: delta must be finite, got {self.delta}")
        if self.R is not None and not (math.isfinite(self.R) and self.R > 0):
            raise ValueError(f"geometry: R must be a positive length in m, got {self.R}")
        if len(self.psi) != 3:
            raise ValueError("geometry: psi needs three angles")

    @property
    def slider_radius(self) -> float:
        """Radius at which the circular slider's mass sits, m (SPEC: R = d_max unless set)."""
        return self.d_max if self.R is None else self.R

    @property
    def attachments(self) -> np.ndarray:
        """Spherical joints in the platform frame, shape (3 legs, 3), m."""
        psi = np.asarray(self.psi)
        return np.stack([self.r * np.cos(psi), self.r * np.sin(psi), np.zeros(3)], axis=1)

    def replace(self, **changes) -> "Geometry":
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class ReachLimits:
    """Reach limits of SPEC section 1; a pose is reachable when every leg meets all."""

    phi_min: float = math.radians(5.0)  # rad, a horizontal link is a forward singularity
    phi_max: float = math.radians(75.0)  # rad, a vertical link is an inverse singularity
    rho_min: float = 0.005  # m, axis clearance of the spherical joints
    s_min: float = 0.05  # normalised det J, forward-singularity margin


# Inertial parameter vector p, in this order everywhere (generated functions take it as input).
INERTIA_FIELDS = ("m_a", "m_b", "m_l", "m_p", "payload", "I_a", "I_b", "I_l", "I_px", "I_py", "I_pz")

_warned_triangle = False


@dataclass(frozen=True)
class Inertia:
    """Masses (kg) and inertias (kg m^2) of the ten moving bodies, plus a payload at P (kg).

    The defaults are the paper's Table 2.
    """

    m_a: float = 1.5
    m_b: float = 0.7
    m_l: float = 0.5
    m_p: float = 1.2
    payload: float = 0.0
    I_a: float = 0.07
    I_b: float = 0.36
    I_l: float = 0.12
    I_px: float = 0.2
    I_py: float = 0.02
    I_pz: float = 0.03

    def __post_init__(self):
        for name in INERTIA_FIELDS:
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"inertia: {name} must be finite and non-negative, got {value}")

    def vector(self) -> np.ndarray:
        """The parameter vector p that generated functions take, ordered as INERTIA_FIELDS."""
        return np.array([getattr(self, f) for f in INERTIA_FIELDS], dtype=float)

    def scaled(self, k: float) -> "Inertia":
        """The controller's belief: every mass and inertia times k, and no payload."""
        if not (math.isfinite(k) and k > 0):
            raise ValueError(f"estimate scale must be positive, got {k}")
        values = {f: getattr(self, f) * k for f in INERTIA_FIELDS}
        values["payload"] = 0.0
        return Inertia(**values)

    def with_payload(self, kg: float) -> "Inertia":
        return dataclasses.replace(self, payload=kg)

    @property
    def is_rigid_body_platform(self) -> bool:
        """Whether diag(I_px, I_py, I_pz) meets the triangle inequality of a real rigid body."""
        a, b, c = self.I_px, self.I_py, self.I_pz
        return a <= b + c and b <= a + c and c <= a + b

    def warn_if_not_rigid(self) -> None:
        """Warn once per process that Table 2's platform inertia is not a rigid body's."""
        global _warned_triangle
        if not self.is_rigid_body_platform and not _warned_triangle:
            _warned_triangle = True
            warnings.warn(
                f"platform inertia diag({self.I_px}, {self.I_py}, {self.I_pz}) breaks the rigid-body "
                "triangle inequality; no real body has it (kept as the paper's Table 2)",
                stacklevel=2,
            )


@dataclass(frozen=True)
class Friction:
    """Joint friction of SPEC section 3: viscous b and Coulomb f_c, smoothed over v_s."""

    b_rot: float = 0.05  # N m s/rad
    b_pris: float = 2.0  # N s/m
    fc_rot: float = 0.05  # N m
    fc_pris: float = 0.5  # N
    v_s: float = 0.01  # rad/s or m/s

    def vector(self) -> np.ndarray:
        return np.array([self.b_rot, self.b_pris, self.fc_rot, self.fc_pris, self.v_s])

    @staticmethod
    def off() -> "Friction":
        return Friction(0.0, 0.0, 0.0, 0.0, 0.01)


# Table 1's designs; paper-W3 is also Table 2's and the one the paper controls.
DESIGNS: dict[str, Geometry] = {
    "paper-W1": Geometry(r=0.098, l=0.277, d_max=0.559),
    "paper-W2": Geometry(r=0.081, l=0.382, d_max=0.699),
    "paper-W3": Geometry(r=0.064, l=0.514, d_max=0.884),
    # paper-W3 widened to r = 0.12 m: singularity-free on the validation paths (SPEC section 6).
    "vp": Geometry(r=0.12, l=0.514, d_max=0.884),
}

TABLE2 = Inertia()


@dataclass(frozen=True)
class Box:
    """Axis-aligned workspace box of platform positions P, m."""

    xmin: float
    xmax: float
    ymin: float
    ymax: float
    zmin: float
    zmax: float

    def __post_init__(self):
        values = dataclasses.astuple(self)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"box: every bound must be finite, got {values}")
        for axis in "xyz":
            lo, hi = getattr(self, axis + "min"), getattr(self, axis + "max")
            if lo > hi:
                raise ValueError(f"box: {axis}min = {lo} is above {axis}max = {hi}; swap them")

    @property
    def lower(self) -> np.ndarray:
        return np.array([self.xmin, self.ymin, self.zmin])

    @property
    def upper(self) -> np.ndarray:
        return np.array([self.xmax, self.ymax, self.zmax])


# Table 1's workspaces.
WORKSPACES: dict[str, Box] = {
    "W1": Box(-0.1, 0.1, -0.1, 0.1, 0.05, 0.25),
    "W2": Box(-0.15, 0.15, -0.15, 0.15, 0.05, 0.35),
    "W3": Box(-0.2, 0.2, -0.2, 0.2, 0.05, 0.45),
}

# Which Table 1 design belongs to which workspace.
PAPER_DESIGN_FOR = {"W1": "paper-W1", "W2": "paper-W2", "W3": "paper-W3"}


def design(name: str) -> Geometry:
    """Look up a named design; the error lists the names there are."""
    try:
        return DESIGNS[name]
    except KeyError:
        raise ValueError(f"unknown design {name!r}; choose one of {', '.join(DESIGNS)}") from None


def workspace(name: str) -> Box:
    try:
        return WORKSPACES[name]
    except KeyError:
        raise ValueError(f"unknown workspace {name!r}; choose one of {', '.join(WORKSPACES)}") from None


__all__ = [
    "G", "Geometry", "ReachLimits", "Inertia", "INERTIA_FIELDS", "Friction", "Box",
    "DESIGNS", "TABLE2", "WORKSPACES", "PAPER_DESIGN_FOR", "design", "workspace",
]
