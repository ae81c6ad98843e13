"""Frozen parameter sets of the 3-RPRS manipulator (SPEC sections 1-3).

Everything is SI: m, kg, kg m^2, rad. Degrees appear only at the edges.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from rprs.util.runtime import warn_once

G = 9.81  # m/s^2, along -z
TS = 1e-3  # s, the control period (SPEC section 5), at which the efforts are taken too

# Angular positions of the spherical joints on the platform, rad (SPEC section 1).
PSI = (0.0, 2 * math.pi / 3, 4 * math.pi / 3)

# No length of a design may exceed this: far beyond any bench-top 3-RPRS, and it keeps a
# typo (1e308) from being "certified".
MAX_LENGTH = 10.0  # m
# The same for the load and for the controller's belief: a payload of a tonne, and an estimate ten
# times the truth, are far beyond this robot; past them the numbers are overflow, not physics.
MAX_PAYLOAD = 1000.0  # kg
MAX_ESTIMATE_SCALE = 10.0
# Any one body: no heavier than the largest payload, and no larger an inertia than that mass at the
# largest length. Within these the efforts stay far from overflow (1e308 inertias gave inf torques).
MAX_MASS = MAX_PAYLOAD  # kg
MAX_INERTIA = MAX_MASS * MAX_LENGTH**2  # kg m^2

# The geometry vector that the compiled model takes, in this order.
GEOMETRY_FIELDS = ("r", "l", "d_max", "delta", "R")


class ParameterError(ValueError):
    """A parameter outside its physical range: ``field`` names it, ``message`` says what it must be."""

    def __init__(self, what: str, field: str, message: str):
        super().__init__(f"{what}: {field} {message}")
        self.what, self.field, self.message = what, field, message


def finite_number(value) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)


def check_non_negative(obj, names, what: str) -> None:
    """Raise ValueError naming the field unless each of ``names`` on ``obj`` is a finite number >= 0."""
    for name in names:
        value = getattr(obj, name)
        if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise ValueError(f"{what}: {name} must be finite and non-negative, got {value}")


def _length(name: str, value, positive: bool = True) -> None:
    ok = isinstance(value, (int, float)) and math.isfinite(value) and abs(value) <= MAX_LENGTH
    if ok and positive:
        ok = value > 0
    if not ok:
        kind = "a positive finite length" if positive else "a finite length"
        raise ParameterError("geometry", name, f"must be {kind} of at most {MAX_LENGTH:g} m, got {value}")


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
    psi: tuple[float, float, float] = PSI
    R: float | None = None

    robot_name: ClassVar[str] = "rprs"
    FIELDS: ClassVar[tuple[str, ...]] = GEOMETRY_FIELDS

    def __post_init__(self):
        for name in ("r", "l", "d_max"):
            _length(name, getattr(self, name))
        _length("delta", self.delta, positive=False)
        if self.R is not None:
            _length("R", self.R)
        if len(self.psi) != 3 or not all(math.isfinite(p) for p in self.psi):
            raise ParameterError("geometry", "psi", "needs three finite angles in rad")
        object.__setattr__(self, "psi", tuple(float(p) for p in self.psi))

    @property
    def slider_radius(self) -> float:
        """Radius at which the circular slider's mass sits, m (SPEC: R = d_max unless set)."""
        return self.d_max if self.R is None else self.R

    @property
    def attachments(self) -> np.ndarray:
        """Spherical joints in the platform frame, shape (3 legs, 3), m."""
        psi = np.asarray(self.psi)
        return np.stack([self.r * np.cos(psi), self.r * np.sin(psi), np.zeros(3)], axis=1)

    @property
    def layout(self) -> tuple[float, ...]:
        """What the compiled model takes as structure, not as input: the joint angles psi, rad."""
        return self.psi

    def vector(self) -> np.ndarray:
        """The geometry vector [r, l, d_max, delta, R] that the compiled model takes, m."""
        return np.array([self.r, self.l, self.d_max, self.delta, self.slider_radius], dtype=float)

    def replace(self, **changes) -> Geometry:
        return dataclasses.replace(self, **changes)

    @property
    def size(self) -> float:
        """r + l + d_max, m: the objective of the paper's sizing (eq. 32)."""
        return self.r + self.l + self.d_max


@dataclass(frozen=True)
class GeometryBatch:
    """Many designs that differ in r, l and d_max, for vectorised evaluation (arrays of shape (pop,)).

    delta and psi are shared by the batch.
    """

    r: np.ndarray
    l: np.ndarray
    d_max: np.ndarray
    delta: float = 0.0
    psi: tuple[float, float, float] = PSI

    robot_name: ClassVar[str] = "rprs"

    @property
    def layout(self) -> tuple[float, ...]:
        return self.psi

    @staticmethod
    def from_x(X, delta: float = 0.0, psi=PSI) -> GeometryBatch:
        """From rows [r, l, d_max] (m), shape (pop, 3)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        return GeometryBatch(X[:, 0], X[:, 1], X[:, 2], float(delta), tuple(psi))

    @staticmethod
    def of(geoms) -> GeometryBatch:
        geoms = list(geoms)
        if len({(g.delta, g.psi) for g in geoms}) > 1:
            raise ValueError("a batch of designs shares delta and psi")
        X = np.array([[g.r, g.l, g.d_max] for g in geoms])
        return GeometryBatch.from_x(X, geoms[0].delta, geoms[0].psi)

    def __len__(self) -> int:
        return len(self.r)

    def __getitem__(self, i) -> Geometry:
        return Geometry(float(self.r[i]), float(self.l[i]), float(self.d_max[i]), self.delta, self.psi)

    def vectors(self) -> np.ndarray:
        """Geometry vectors (pop, 5): [r, l, d_max, delta, R = d_max]."""
        n = len(self)
        return np.stack([self.r, self.l, self.d_max, np.full(n, self.delta), self.d_max], axis=1)


class LimitParameters:
    """What every robot's reach-limits dataclass shares: its values by name, and those that differ from SPEC's."""

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)  # type: ignore[call-overload]

    def changed(self) -> dict:
        """The limits that differ from SPEC's defaults, by name (SI)."""
        default = type(self)()
        return {k: v for k, v in self.as_dict().items() if v != getattr(default, k)}


@dataclass(frozen=True)
class ReachLimits(LimitParameters):
    """Reach limits of SPEC section 1; a pose is reachable when every leg meets all."""

    phi_min: float = math.radians(5.0)  # rad, a horizontal link is a forward singularity
    phi_max: float = math.radians(75.0)  # rad, a vertical link is an inverse singularity
    rho_min: float = 0.005  # m, axis clearance of the spherical joints
    s_min: float = 0.05  # normalised det J, forward-singularity margin
    # m of travel kept free at each end of the stroke (reserve <= d <= d_max - reserve), for the
    # tracking error of a robot that will follow a task; SPEC's limit (0 <= d <= d_max) is 0.
    stroke_reserve: float = 0.0

    def __post_init__(self):
        # Each limit within the range where it means what SPEC section 1 says: a limit at its
        # singular end (phi 0 or 90 deg, rho 0, s 0) or past it would certify singular poses.
        def need(ok: bool, name: str, what: str, why: str = "") -> None:
            if not ok:
                value = getattr(self, name)
                shown = f"{value!r} rad ({math.degrees(value):.6g} deg)" if name.startswith("phi") else repr(value)
                raise ParameterError("reach limits", name, f"must be {what}, got {shown}" + (f": {why}" if why else ""))

        for f in dataclasses.fields(self):
            if not finite_number(getattr(self, f.name)):
                raise ParameterError("reach limits", f.name, f"must be a finite number, got {getattr(self, f.name)!r}")
        need(
            0 < self.phi_min < math.pi / 2,
            "phi_min",
            "within (0, 90) deg",
            "a horizontal link is a forward singularity",
        )
        need(
            self.phi_min < self.phi_max < math.pi / 2,
            "phi_max",
            "above phi_min and below 90 deg",
            "a vertical link is an inverse singularity",
        )
        need(
            0 < self.rho_min <= MAX_LENGTH,
            "rho_min",
            f"a positive length of at most {MAX_LENGTH:g} m",
            "at rho = 0 the spherical joint is on the rotary axis and theta is undefined",
        )
        need(0 < self.s_min < 1, "s_min", "within (0, 1)", "s = det J / det J(home) is 1 at home and 0 where singular")
        need(0 <= self.stroke_reserve <= 1.0, "stroke_reserve", "within [0, 1] m")


class BodyParameters:
    """What every robot's inertia dataclass shares (a frozen dataclass of floats, ordered as FIELDS).

    Class attributes name the kind of each field: ``MASSES`` (kg, > 0), ``INERTIAS`` (kg m^2, > 0),
    ``LENGTHS`` (m, >= 0: centre-of-mass offsets, not scaled by an estimate), and ``payload``
    (kg at P, >= 0). ``ROBOT`` names the robot in its warnings.
    """

    FIELDS: ClassVar[tuple[str, ...]]
    MASSES: ClassVar[tuple[str, ...]]
    INERTIAS: ClassVar[tuple[str, ...]]
    LENGTHS: ClassVar[tuple[str, ...]] = ()
    ROBOT: ClassVar[str] = ""
    payload: float
    I_px: float
    I_py: float
    I_pz: float

    def __post_init__(self):
        # MuJoCo refuses a body without mass or inertia, and past the bounds the efforts overflow.
        for name in self.FIELDS:
            value = getattr(self, name)
            if name == "payload":
                ok, what = finite_number(value) and 0 <= value <= MAX_PAYLOAD, f"within [0, {MAX_PAYLOAD:g}] kg"
            elif name in self.MASSES:
                ok, what = finite_number(value) and 0 < value <= MAX_MASS, f"a mass within (0, {MAX_MASS:g}] kg"
            elif name in self.LENGTHS:
                ok, what = finite_number(value) and 0 <= value <= MAX_LENGTH, f"a length within [0, {MAX_LENGTH:g}] m"
            else:
                ok, what = finite_number(value) and 0 < value <= MAX_INERTIA, f"within (0, {MAX_INERTIA:g}] kg m^2"
            if not ok:
                raise ParameterError("inertia", name, f"must be {what}, got {value!r}")

    def vector(self) -> np.ndarray:
        """The parameter vector p that generated functions take, ordered as FIELDS."""
        return np.array([getattr(self, f) for f in self.FIELDS], dtype=float)

    def scaled(self, k: float):
        """The controller's belief: every mass and inertia times k, and no payload."""
        if not (math.isfinite(k) and 0 < k <= MAX_ESTIMATE_SCALE):
            raise ValueError(f"estimate scale must be within (0, {MAX_ESTIMATE_SCALE:g}], got {k}")
        values = {f: getattr(self, f) * k for f in self.MASSES + self.INERTIAS}
        values["payload"] = 0.0
        try:
            return dataclasses.replace(self, **values)  # type: ignore[type-var]
        except ParameterError as e:  # a body near a bound, scaled past it
            raise ParameterError("estimate", e.field, f"at scale {k:g}: {e.message}") from None

    def with_payload(self, kg: float):
        """The same bodies carrying kg at P (within [0, MAX_PAYLOAD])."""
        if not (math.isfinite(kg) and 0 <= kg <= MAX_PAYLOAD):
            raise ValueError(f"payload must be a mass in kg within [0, {MAX_PAYLOAD:g}], got {kg}")
        return dataclasses.replace(self, payload=kg)  # type: ignore[type-var]

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)  # type: ignore[call-overload]

    @property
    def valid_platform_inertia(self) -> tuple[float, float, float]:
        """The platform inertia where MuJoCo's compiler accepts it: each diagonal entry at most the others' sum."""
        a, b, c = self.I_px, self.I_py, self.I_pz
        return min(a, b + c), min(b, a + c), min(c, a + b)

    @property
    def is_rigid_body_platform(self) -> bool:
        """Whether diag(I_px, I_py, I_pz) meets the triangle inequality of a real rigid body."""
        a, b, c = self.I_px, self.I_py, self.I_pz
        return a <= b + c and b <= a + c and c <= a + b

    @property
    def is_default_platform(self) -> bool:
        """Whether diag(I_px, I_py, I_pz) is the robot's default (Table 2's for the 3-RPRS), or it scaled as a
        whole (a controller's estimate): a platform inertia whose nature docs/model.md states."""
        default = type(self)()
        k = self.I_px / default.I_px
        return all(math.isclose(getattr(self, f), k * getattr(default, f), rel_tol=1e-12) for f in ("I_py", "I_pz"))

    def warn_if_not_rigid(self) -> None:
        """Warn once per process (and robot) that a platform inertia of the caller's own is not a rigid body's.

        Table 2's diag(0.2, 0.02, 0.03) is not one either, but that is the paper's, documented
        (docs/model.md) and stated by ``rprs model``: it is not warned about on every run.
        """
        if not self.is_rigid_body_platform and not self.is_default_platform:
            warn_once(
                ("platform inertia", self.ROBOT),
                f"{self.ROBOT + ' ' if self.ROBOT else ''}platform inertia diag({self.I_px}, {self.I_py}, "
                f"{self.I_pz}) breaks the rigid-body triangle inequality; no real body has it (kept as given)",
            )


# Inertial parameter vector p, in this order everywhere (generated functions take it as input).
INERTIA_FIELDS = ("m_a", "m_b", "m_l", "m_p", "payload", "I_a", "I_b", "I_l", "I_px", "I_py", "I_pz")


@dataclass(frozen=True)
class Inertia(BodyParameters):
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

    FIELDS: ClassVar[tuple[str, ...]] = INERTIA_FIELDS
    MASSES: ClassVar[tuple[str, ...]] = ("m_a", "m_b", "m_l", "m_p")
    INERTIAS: ClassVar[tuple[str, ...]] = ("I_a", "I_b", "I_l", "I_px", "I_py", "I_pz")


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
    def off() -> Friction:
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
        if not all(isinstance(v, (int, float)) and math.isfinite(v) and abs(v) <= MAX_LENGTH for v in values):
            raise ValueError(f"box: every bound must be finite and within +-{MAX_LENGTH:g} m, got {values}")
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

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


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
        raise ValueError(f"unknown design {name!r}; choose one of {', '.join(DESIGNS)}, or a design file") from None


def workspace(name: str) -> Box:
    """Look up a named workspace (W1, W2, W3 of Table 1); the error lists the names there are."""
    try:
        return WORKSPACES[name]
    except KeyError:
        raise ValueError(f"unknown workspace {name!r}; choose one of {', '.join(WORKSPACES)}") from None


__all__ = [
    "G",
    "TS",
    "PSI",
    "MAX_LENGTH",
    "MAX_PAYLOAD",
    "MAX_ESTIMATE_SCALE",
    "MAX_MASS",
    "MAX_INERTIA",
    "ParameterError",
    "LimitParameters",
    "BodyParameters",
    "GEOMETRY_FIELDS",
    "Geometry",
    "GeometryBatch",
    "ReachLimits",
    "Inertia",
    "INERTIA_FIELDS",
    "Friction",
    "Box",
    "DESIGNS",
    "TABLE2",
    "WORKSPACES",
    "PAPER_DESIGN_FOR",
    "design",
    "workspace",
]
