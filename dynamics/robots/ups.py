"""The 6-UPS Gough-Stewart platform (SPEC section 10): parameters, kinematics and reach limits.

Six legs, each a universal joint A_i on the base, an actuated prismatic joint of length L_i and
a spherical joint B_i on the platform. The pose mu = [Px, Py, Pz, alpha, beta, gamma] (m, rad)
places the platform with R of eq. 2; q = [L_1 .. L_6] (m).

``leg_kernel`` is the one text of the IK and of J = dq/dmu: it runs on Python floats (``MATH``,
forward kinematics' Newton steps), on numpy arrays that broadcast (``NUMPY``: designs x poses
at once) and on CasADi symbols (``pose.casadi_ops()``: the compiled model's ``ik_sx``).
``Stewart.margins`` is the one source of truth for the reach limits. The bodies, the CasADi
model's geometry and the MuJoCo model live in ``ups_model``.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np

from .. import params
from ..params import MAX_LENGTH, BodyParameters, Box, LimitParameters, ParameterError
from ..pose import MATH, NUMPY, ReachError, Violation, as_poses
from ..robot import FKError, Joint, Robot, Variable

ROBOT_NAME = "ups"
BETA = math.radians(10.0)  # rad, the half-spread of each pair of joints (SPEC: beta_b = beta_p = 10 deg)
N_LEGS = 6
# m: a leg shorter than this has no direction (its u_i, joint angles and J row are undefined).
LENGTH_EPS = 1e-9
# The 15 pairs of legs (0-based) that the collision margin takes, in this order.
PAIRS: tuple[tuple[int, int], ...] = tuple(itertools.combinations(range(N_LEGS), 2))

GEOMETRY_FIELDS = ("R_b", "R_p", "L_min", "stroke")
INERTIA_FIELDS = ("m_p", "payload", "I_px", "I_py", "I_pz", "m_c", "m_r", "e_c", "e_r", "I_c", "I_r")


def base_angles(beta_b: float) -> tuple[float, ...]:
    """a_i of the base joints A_i = R_b [cos a_i, sin a_i, 0], rad (SPEC section 10)."""
    d = 2 * math.pi / 3
    return (-beta_b, beta_b, d - beta_b, d + beta_b, 2 * d - beta_b, 2 * d + beta_b)


def platform_angles(beta_p: float) -> tuple[float, ...]:
    """b_i of the platform joints B_i^P = R_p [cos b_i, sin b_i, 0], rad (SPEC section 10)."""
    s = math.pi / 3
    return (-s + beta_p, s - beta_p, s + beta_p, 3 * s - beta_p, 3 * s + beta_p, 5 * s - beta_p)


@functools.lru_cache(maxsize=64)
def _units(beta_b: float, beta_p: float) -> tuple[tuple[tuple[float, float], ...], tuple[tuple[float, float], ...]]:
    """((cos a_i, sin a_i), ...), ((cos b_i, sin b_i), ...) of the six legs."""
    return (
        tuple((math.cos(a), math.sin(a)) for a in base_angles(beta_b)),
        tuple((math.cos(b), math.sin(b)) for b in platform_angles(beta_p)),
    )


# ----------------------------------------------------------------------------- parameters


def _check_length(name: str, value, allow_zero: bool = False) -> None:
    ok = params.finite_number(value) and value <= MAX_LENGTH and (value >= 0 if allow_zero else value > 0)
    if not ok:
        kind = "a finite length >= 0" if allow_zero else "a positive finite length"
        raise ParameterError("geometry", name, f"must be {kind} of at most {MAX_LENGTH:g} m, got {value!r}")


def _check_beta(name: str, value) -> None:
    if not (params.finite_number(value) and 0 <= value < math.pi / 3):
        raise ParameterError("geometry", name, f"must be an angle within [0, 60) deg in rad, got {value!r}")


@dataclass(frozen=True)
class StewartGeometry:
    """Geometry of one 6-UPS design (SPEC section 10).

    Parameters
    ----------
    R_b : float
        Radius of the circle of the base's universal joints A_i, m.
    R_p : float
        Radius of the circle of the platform's spherical joints B_i, m.
    L_min : float
        Leg length fully retracted, m.
    stroke : float
        Travel of each prismatic joint, m (0 allowed): L_min <= L_i <= L_min + stroke.
    beta_b, beta_p : float
        Half-spread of each pair of joints on the base and on the platform, rad (SPEC: 10 deg).
    """

    R_b: float
    R_p: float
    L_min: float
    stroke: float
    beta_b: float = BETA
    beta_p: float = BETA

    robot_name: ClassVar[str] = ROBOT_NAME
    FIELDS: ClassVar[tuple[str, ...]] = GEOMETRY_FIELDS

    def __post_init__(self):
        for name in ("R_b", "R_p", "L_min"):
            _check_length(name, getattr(self, name))
        _check_length("stroke", self.stroke, allow_zero=True)
        for name in ("beta_b", "beta_p"):
            _check_beta(name, getattr(self, name))
        for name in dataclasses.fields(self):
            object.__setattr__(self, name.name, float(getattr(self, name.name)))

    def vector(self) -> np.ndarray:
        """The geometry vector [R_b, R_p, L_min, stroke] (m) that the compiled model takes."""
        return np.array([getattr(self, f) for f in self.FIELDS], dtype=float)

    @property
    def layout(self) -> tuple[float, float]:
        """(beta_b, beta_p), rad: the structural part of the design that is not in ``vector()``."""
        return (self.beta_b, self.beta_p)

    @property
    def size(self) -> float:
        """R_b + R_p + L_min + stroke, m: the sizing objective of SPEC section 10."""
        return self.R_b + self.R_p + self.L_min + self.stroke

    @property
    def L_max(self) -> float:
        """Leg length fully extended, L_min + stroke, m."""
        return self.L_min + self.stroke

    @property
    def base_joints(self) -> np.ndarray:
        """A_i in the base frame, shape (6 legs, 3), m."""
        a = np.asarray(base_angles(self.beta_b))
        return np.stack([self.R_b * np.cos(a), self.R_b * np.sin(a), np.zeros(N_LEGS)], axis=1)

    @property
    def platform_joints(self) -> np.ndarray:
        """B_i^P in the platform frame, shape (6 legs, 3), m."""
        b = np.asarray(platform_angles(self.beta_p))
        return np.stack([self.R_p * np.cos(b), self.R_p * np.sin(b), np.zeros(N_LEGS)], axis=1)

    def replace(self, **changes) -> StewartGeometry:
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class StewartBatch:
    """Many 6-UPS designs that differ in R_b, R_p, L_min and stroke (arrays (pop,)); the betas are shared."""

    R_b: np.ndarray
    R_p: np.ndarray
    L_min: np.ndarray
    stroke: np.ndarray
    beta_b: float = BETA
    beta_p: float = BETA

    robot_name: ClassVar[str] = ROBOT_NAME
    FIELDS: ClassVar[tuple[str, ...]] = GEOMETRY_FIELDS

    @staticmethod
    def from_x(X, like=None) -> StewartBatch:
        """From rows [R_b, R_p, L_min, stroke] (m), shape (pop, 4); ``like`` (a geometry or batch) gives the betas."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.ndim != 2 or X.shape[1] != len(GEOMETRY_FIELDS):
            raise ValueError(f"a 6-UPS design row is [{', '.join(GEOMETRY_FIELDS)}]; got shape {X.shape}")
        bb, bp = (BETA, BETA) if like is None else (float(like.beta_b), float(like.beta_p))
        return StewartBatch(X[:, 0].copy(), X[:, 1].copy(), X[:, 2].copy(), X[:, 3].copy(), bb, bp)

    @staticmethod
    def of(geoms) -> StewartBatch:
        """The batch of these geometries (which must share their betas)."""
        geoms = list(geoms)
        if not geoms:
            raise ValueError("a batch needs at least one design")
        if len({g.layout for g in geoms}) > 1:
            raise ValueError("a batch of 6-UPS designs shares beta_b and beta_p")
        return StewartBatch.from_x(np.array([g.vector() for g in geoms]), like=geoms[0])

    def __len__(self) -> int:
        return len(self.R_b)

    def __getitem__(self, i) -> StewartGeometry:
        return StewartGeometry(
            float(self.R_b[i]),
            float(self.R_p[i]),
            float(self.L_min[i]),
            float(self.stroke[i]),
            self.beta_b,
            self.beta_p,
        )

    @property
    def layout(self) -> tuple[float, float]:
        return (self.beta_b, self.beta_p)

    def vectors(self) -> np.ndarray:
        """Geometry vectors (pop, 4): [R_b, R_p, L_min, stroke], m."""
        return np.stack([np.asarray(getattr(self, f), dtype=float) for f in self.FIELDS], axis=1)


def _as_batch(geom) -> tuple[StewartBatch, bool]:
    """A StewartBatch and whether the caller gave one (else one geometry, squeezed on return)."""
    if isinstance(geom, StewartBatch):
        return geom, True
    if isinstance(geom, StewartGeometry):
        return StewartBatch.from_x(geom.vector()[None, :], like=geom), False
    raise TypeError(f"expected a StewartGeometry or a StewartBatch, got {type(geom).__name__}")


@dataclass(frozen=True)
class StewartLimits(LimitParameters):
    """Reach limits of the 6-UPS (SPEC section 10); a pose is reachable when every leg meets all.

    Attributes
    ----------
    ujoint_max : rad, largest angle between a leg and the base normal e_z (universal joint)
    sjoint_max : rad, largest angle between a leg and the platform normal R e_z (spherical joint)
    clearance : m, least distance between the segments A_i B_i of any two legs
    s_min : forward-singularity margin on s = det J / det J(home)
    stroke_reserve : m of travel kept free at each end (L_min + reserve <= L_i <= L_max - reserve),
        as ``params.ReachLimits.stroke_reserve``; SPEC's limit is 0
    buildable_gap : m, a design needs stroke <= L_min - gap (the cylinder holds the retracted rod)
    """

    ujoint_max: float = math.radians(45.0)
    sjoint_max: float = math.radians(45.0)
    clearance: float = 0.03
    s_min: float = 0.05
    stroke_reserve: float = 0.0
    buildable_gap: float = 0.05

    def __post_init__(self):
        def need(ok: bool, name: str, what: str) -> None:
            if not ok:
                value = getattr(self, name)
                shown = f"{value!r} rad ({math.degrees(value):.6g} deg)" if name.endswith("_max") else repr(value)
                raise ParameterError("reach limits", name, f"must be {what}, got {shown}")

        for f in dataclasses.fields(self):
            if not params.finite_number(getattr(self, f.name)):
                raise ParameterError("reach limits", f.name, f"must be a finite number, got {getattr(self, f.name)!r}")
        for name in ("ujoint_max", "sjoint_max"):
            need(0 < getattr(self, name) < math.pi / 2, name, "within (0, 90) deg")
        need(0 < self.clearance <= MAX_LENGTH, "clearance", f"a positive length of at most {MAX_LENGTH:g} m")
        need(0 < self.s_min < 1, "s_min", "within (0, 1)")
        need(0 <= self.stroke_reserve <= 1.0, "stroke_reserve", "within [0, 1] m")
        need(0 <= self.buildable_gap <= MAX_LENGTH, "buildable_gap", f"a length within [0, {MAX_LENGTH:g}] m")


@dataclass(frozen=True)
class StewartInertia(BodyParameters):
    """Masses (kg), inertias (kg m^2) and centre-of-mass offsets (m) of the 6-UPS's bodies (SPEC section 10).

    Attributes
    ----------
    m_p, payload : platform mass and a payload at P, kg
    I_px, I_py, I_pz : platform inertia about P in the platform frame, kg m^2
    m_c, m_r : each leg's cylinder (on A_i) and rod (on B_i), kg
    e_c : m, the cylinder's centre of mass from A_i along u_i
    e_r : m, the rod's centre of mass from B_i along -u_i
    I_c, I_r : kg m^2, cylinder's and rod's inertia about their centre of mass, perpendicular to the leg
    """

    m_p: float = 2.0
    payload: float = 0.0
    I_px: float = 0.02
    I_py: float = 0.02
    I_pz: float = 0.04
    m_c: float = 0.6
    m_r: float = 0.3
    e_c: float = 0.15
    e_r: float = 0.15
    I_c: float = 0.006
    I_r: float = 0.003

    FIELDS: ClassVar[tuple[str, ...]] = INERTIA_FIELDS
    MASSES: ClassVar[tuple[str, ...]] = ("m_p", "m_c", "m_r")
    INERTIAS: ClassVar[tuple[str, ...]] = ("I_px", "I_py", "I_pz", "I_c", "I_r")
    LENGTHS: ClassVar[tuple[str, ...]] = ("e_c", "e_r")
    ROBOT: ClassVar[str] = "6-UPS"


# ----------------------------------------------------------------------------- the leg kernel


class LegParts(NamedTuple):
    """What ``leg_kernel`` returns, one entry a leg (six), each component an entry of the namespace.

    B : (Bx, By, Bz) the spherical joint in the world, m
    ell : (lx, ly, lz) the leg vector B_i - A_i, m
    L : the leg length |ell_i|, m
    u : (ux, uy, uz) the unit vector ell_i / L_i (inf or NaN where L_i = 0: callers mask it)
    J : six rows of six entries, J = dL/dmu, or None
    n : (nx, ny, nz) the platform normal R e_z (one, not per leg)
    """

    B: list
    ell: list
    L: list
    u: list
    J: list | None
    n: tuple


def leg_kernel(mu, R_b, R_p, beta_b, beta_p, o=NUMPY, jac: bool = True) -> LegParts:
    """The IK of every leg and J = dq/dmu, entry by entry: the one text of the 6-UPS's IK.

    It runs on Python floats with ``o = MATH``, on numpy arrays that broadcast with
    ``o = NUMPY`` (designs as (pop, 1) against pose entries (1, npts)) and on CasADi SX with
    ``o = pose.casadi_ops()``.

    Parameters
    ----------
    mu : six entries [Px, Py, Pz, alpha, beta, gamma] (m, rad), indexable by 0..5
    R_b, R_p : radii of the base and platform joint circles (m)
    beta_b, beta_p : the layout's half-spreads (rad, plain floats)
    jac : also J

    Returns
    -------
    LegParts
        B_i, ell_i, L_i, u_i per leg, J's six rows (row i = [u_i, u_i . d(R b_i)/d(alpha, beta,
        gamma)], b_i = B_i^P) and the platform normal R e_z.
    """
    px, py, pz, a, b, c = (mu[k] for k in range(6))
    ca, sa, cb, sb, cc, sc = o.cos(a), o.sin(a), o.cos(b), o.sin(b), o.cos(c), o.sin(c)
    sbsc, sbcc = sb * sc, sb * cc
    # R b = b_x R[:, 0] + b_y R[:, 1], since every B_i^P lies in the platform plane.
    r0 = (ca * cb, sa * cb, -sb)
    r1 = (ca * sbsc - sa * cc, sa * sbsc + ca * cc, cb * sc)
    r2 = (ca * sbcc + sa * sc, sa * sbcc - ca * sc, cb * cc)  # R e_z, and also dR[:, 1]/dgamma
    if jac:
        # dR[:, 0]/dbeta, dR[:, 1]/dbeta; R[:, 0] does not depend on gamma.
        r0b = (-ca * sb, -sa * sb, -cb)
        r1b = (ca * cb * sc, sa * cb * sc, -sbsc)
    base, plat = _units(float(beta_b), float(beta_p))
    Bs, ells, Ls, us = [], [], [], []
    J: list | None = [] if jac else None
    for (cai, sai), (cbi, sbi) in zip(base, plat):
        w = tuple(R_p * (r0[k] * cbi + r1[k] * sbi) for k in range(3))  # R b_i
        B = (px + w[0], py + w[1], pz + w[2])
        ell = (B[0] - R_b * cai, B[1] - R_b * sai, B[2])
        L = o.sqrt(ell[0] * ell[0] + ell[1] * ell[1] + ell[2] * ell[2])
        u = (ell[0] / L, ell[1] / L, ell[2] / L)
        Bs.append(B)
        ells.append(ell)
        Ls.append(L)
        us.append(u)
        if J is not None:
            # d(R b)/dalpha = e_z x (R b); beta and gamma through the partials of R's columns.
            wb = tuple(R_p * (r0b[k] * cbi + r1b[k] * sbi) for k in range(3))
            wc = tuple(R_p * (r2[k] * sbi) for k in range(3))
            J.append(
                [
                    u[0],
                    u[1],
                    u[2],
                    u[1] * w[0] - u[0] * w[1],
                    u[0] * wb[0] + u[1] * wb[1] + u[2] * wb[2],
                    u[0] * wc[0] + u[1] * wc[1] + u[2] * wc[2],
                ]
            )
    return LegParts(Bs, ells, Ls, us, J, r2)


# ----------------------------------------------------------------------------- numpy, vectorised


@dataclass(frozen=True)
class _Legs:
    """Every leg's IK for designs x poses: B, ell, u (pop, npts, 6, 3), L (pop, npts, 6); J (pop, npts, 6, 6)."""

    A: np.ndarray  # (pop, 1, 6, 3)
    B: np.ndarray
    ell: np.ndarray
    L: np.ndarray
    u: np.ndarray  # zero where undefined
    n: np.ndarray  # (pop, npts, 3), R e_z
    defined: np.ndarray
    J: np.ndarray | None = None


def _stack3(parts, shape) -> np.ndarray:
    """Per-leg triples of arrays that broadcast to ``shape`` -> (*shape, legs, 3)."""
    return np.stack([np.stack([np.broadcast_to(v, shape) for v in p], axis=-1) for p in parts], axis=-2)


def _legs(mu2: np.ndarray, b: StewartBatch, jac: bool = False) -> _Legs:
    """``leg_kernel`` for every design of a batch at every pose mu2 (npts, 6); J rows are inf where L = 0."""
    cols = [mu2[None, :, k] for k in range(6)]
    R_b = np.asarray(b.R_b, dtype=float)[:, None]
    R_p = np.asarray(b.R_p, dtype=float)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        k = leg_kernel(cols, R_b, R_p, b.beta_b, b.beta_p, NUMPY, jac)
    shape = (len(R_b), len(mu2))
    L = np.stack([np.broadcast_to(v, shape) for v in k.L], axis=-1)
    defined = L > LENGTH_EPS
    u = np.where(defined[..., None], _stack3(k.u, shape), 0.0)
    J = None
    if k.J is not None:
        J = np.empty(shape + (6, 6))
        for i in range(6):
            for j in range(6):
                J[..., i, j] = k.J[i][j]
        J = np.where(defined[..., None], J, np.inf)
    base, _ = _units(b.beta_b, b.beta_p)
    A = np.zeros((len(R_b), 1, N_LEGS, 3))
    A[..., 0] = R_b[:, :, None] * np.array([c for c, _ in base])
    A[..., 1] = R_b[:, :, None] * np.array([s for _, s in base])
    n = np.stack([np.broadcast_to(v, shape) for v in k.n], axis=-1)
    return _Legs(A, _stack3(k.B, shape), _stack3(k.ell, shape), L, u, n, defined, J)


def _det(J: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return np.linalg.det(J)


def _singularity(mu2: np.ndarray, b: StewartBatch, legs: _Legs | None = None) -> np.ndarray:
    """s = det J(mu) / det J(mu_home at the pose's Pz) for designs x poses: (pop, npts); -inf where undefined."""
    if legs is None or legs.J is None:
        legs = _legs(mu2, b, jac=True)
    assert legs.J is not None
    homes = np.zeros_like(mu2)
    homes[:, 2] = mu2[:, 2]
    J0 = _legs(homes, b, jac=True).J
    assert J0 is not None
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        s = _det(legs.J) / _det(J0)
    return np.where(np.isfinite(s), s, -np.inf)


def segment_distance(p1, q1, p2, q2) -> np.ndarray:
    """Least distance between the segments p1-q1 and p2-q2, arrays (..., 3) that broadcast, m.

    The closest points' parameters are clamped to [0, 1] (Ericson, Real-Time Collision Detection
    5.1.9); parallel and degenerate (point) segments are handled. Shape (...).
    """
    p1, q1, p2, q2 = (np.asarray(x, dtype=float) for x in (p1, q1, p2, q2))
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.sum(d1 * d1, axis=-1)
    e = np.sum(d2 * d2, axis=-1)
    f = np.sum(d2 * r, axis=-1)
    c = np.sum(d1 * r, axis=-1)
    bb = np.sum(d1 * d2, axis=-1)
    tiny = 1e-300
    pt1, pt2 = a <= tiny, e <= tiny
    a_, e_ = np.where(pt1, 1.0, a), np.where(pt2, 1.0, e)
    denom = a * e - bb * bb
    parallel = denom <= 1e-12 * a * e
    s = np.where(parallel, 0.0, np.clip((bb * f - c * e) / np.where(parallel, 1.0, denom), 0.0, 1.0))
    t = (bb * s + f) / e_
    s = np.where(t < 0, np.clip(-c / a_, 0.0, 1.0), np.where(t > 1, np.clip((bb - c) / a_, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    # A point segment: its parameter is 0 and the other is the projection onto the other segment.
    s = np.where(pt1, 0.0, np.where(pt2, np.clip(-c / a_, 0.0, 1.0), s))
    t = np.where(pt1, np.clip(f / e_, 0.0, 1.0), np.where(pt2, 0.0, t))
    gap = (p1 + s[..., None] * d1) - (p2 + t[..., None] * d2)
    return np.sqrt(np.sum(gap * gap, axis=-1))


def _angle(u: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Angle between unit vectors (..., 3), rad, accurate near 0 and pi (atan2 of |u x n| and u . n)."""
    return np.arctan2(np.linalg.norm(np.cross(u, n), axis=-1), np.sum(u * n, axis=-1))


def _joint_angles(L: _Legs) -> tuple[np.ndarray, np.ndarray]:
    """Angles of each leg to e_z (universal joint) and to R e_z (spherical), (pop, npts, 6); pi where L = 0."""
    ez = np.array([0.0, 0.0, 1.0])
    uj = np.where(L.defined, _angle(L.u, ez), np.pi)
    sj = np.where(L.defined, _angle(L.u, L.n[..., None, :]), np.pi)
    return uj, sj


def _collision(L: _Legs) -> np.ndarray:
    """Least distance between the legs of each pair of PAIRS, (pop, npts, 15), m."""
    A = np.broadcast_to(L.A, L.B.shape)
    return np.stack(
        [segment_distance(A[..., i, :], L.B[..., i, :], A[..., j, :], L.B[..., j, :]) for i, j in PAIRS], -1
    )


# ----------------------------------------------------------------------------- results


@dataclass(frozen=True)
class StewartIK:
    """IK of many poses at once; leading shape ``(...)`` of the poses, legs last.

    Attributes
    ----------
    q, L : (..., 6) leg lengths (m), q = L
    u : (..., 6, 3) unit leg vectors (zero where undefined)
    B : (..., 6, 3) spherical joints in the world, m
    defined : (..., 6) bool, L > LENGTH_EPS (the leg has a direction)
    """

    q: np.ndarray
    L: np.ndarray
    u: np.ndarray
    B: np.ndarray
    defined: np.ndarray
    mu: np.ndarray
    geometry: StewartGeometry
    limits: StewartLimits = StewartLimits()

    @property
    def reachable(self) -> np.ndarray:
        """(...) bool: the IK is defined and the pose meets every reach limit, the singularity included."""
        w = ROBOT.worst_margin(ROBOT.margins(self.mu, self.geometry, self.limits))
        return np.logical_and.reduce([v >= 0 for v in w.values()]) & self.defined.all(axis=-1)


@dataclass(frozen=True)
class StewartPoseReport:
    """IK of one pose with its margins and broken limits.

    Attributes
    ----------
    pose : (6,) mu; q : (6,) leg lengths, m; s : det J / det J(home)
    ujoint, sjoint : (6,) each leg's angle to e_z and to R e_z, rad
    margins : ``Stewart.margins`` of the pose; violations : every broken limit
    defined : (6,) bool, L > LENGTH_EPS
    """

    pose: np.ndarray
    q: np.ndarray
    ujoint: np.ndarray
    sjoint: np.ndarray
    s: float
    margins: dict
    violations: list[Violation]
    defined: np.ndarray

    @property
    def reachable(self) -> bool:
        return not self.violations


_DEG = math.radians


class Stewart(Robot):
    """The 6-UPS Gough-Stewart platform of SPEC section 10."""

    name = ROBOT_NAME
    title = "6-UPS Gough-Stewart platform"
    geometry = StewartGeometry
    batch = StewartBatch
    inertia = StewartInertia
    limits = StewartLimits
    variables = (
        Variable("R_b", 0.05, 0.5, doc="radius of the base joints A_i"),
        Variable("R_p", 0.05, 0.5, doc="radius of the platform joints B_i"),
        Variable("L_min", 0.1, 1.0, doc="leg length fully retracted"),
        Variable("stroke", 0.0, 1.0, doc="travel of each leg"),
    )
    joints = tuple(Joint(f"L{i}", "prismatic") for i in range(1, N_LEGS + 1))
    limit_names = ("travel", "ujoint", "sjoint", "collision", "singularity")
    # The unit each limit's violation is compared in by the optimisers (as sizing._SCALE).
    limit_scale = {"travel": 0.1, "ujoint": 1.0, "sjoint": 1.0, "collision": 0.01, "singularity": 0.1}
    certificate = "sampled"
    task_variables = ("L_min", "stroke")
    designs = {"spec-check": StewartGeometry(R_b=0.25, R_p=0.15, L_min=0.30, stroke=0.20)}
    workspaces = {"S1": Box(-0.05, 0.05, -0.05, 0.05, 0.30, 0.40)}
    # Half-widths (rad) of alpha, beta, gamma over a workspace: each angle within [-h, h].
    ORIENTATION_RANGES = {"S1": (_DEG(10.0), _DEG(10.0), _DEG(15.0))}

    # ------------------------------------------------------------------ kinematics

    def ik(self, mu, geom, limits=None, check: bool = False) -> StewartIK:
        """IK of poses (..., 6) -> StewartIK; ``check=True`` raises ReachError for the first unreachable pose."""
        mu = as_poses(mu)
        b, _ = _as_batch(geom)
        L = _legs(mu.reshape(-1, 6), b)
        lead = mu.shape[:-1]
        q = L.L[0].reshape(lead + (6,))
        sol = StewartIK(
            q.copy(),
            q,
            L.u[0].reshape(lead + (6, 3)),
            L.B[0].reshape(lead + (6, 3)),
            L.defined[0].reshape(lead + (6,)),
            mu,
            geom,
            limits or StewartLimits(),
        )
        if check:
            flat = mu.reshape(-1, 6)
            bad = np.flatnonzero(~np.asarray(sol.reachable).reshape(-1))
            if len(bad):
                report = self.check_pose(flat[bad[0]], geom, sol.limits)
                raise ReachError(report.violations, flat[bad[0]], index=int(bad[0]) if flat.shape[0] > 1 else None)
        return sol

    def jacobian(self, mu, geom) -> np.ndarray:
        """J = dq/dmu, (..., 6, 6); raises ReachError where a leg has no length (B_i = A_i)."""
        mu = as_poses(mu)
        flat = mu.reshape(-1, 6)
        L = _legs(flat, _as_batch(geom)[0], jac=True)
        bad = np.argwhere(~L.defined[0])
        if len(bad):
            k, i = bad[0]
            v = Violation(int(i) + 1, "leg length", "L", 0.0, float(geom.L_min), "m")
            raise ReachError([v], flat[k], index=int(k) if len(flat) > 1 else None, prefix="J is undefined: ")
        assert L.J is not None
        return L.J[0].reshape(mu.shape[:-1] + (6, 6))

    def singularity_measure(self, mu, geom) -> np.ndarray:
        """s(mu) = det J(mu) / det J(mu_home), mu_home = (0, 0, Pz, 0, 0, 0) at the pose's height.

        Shape (...) for one geometry, (pop, npts) for a batch; -inf where undefined (a leg of
        zero length, or a singular home at that height).
        """
        mu = as_poses(mu)
        b, batched = _as_batch(geom)
        s = _singularity(mu.reshape(-1, 6), b)
        return s if batched else s[0].reshape(mu.shape[:-1])

    def home(self, geom) -> np.ndarray:
        """The level pose (0, 0, z, 0, 0, 0) at which every leg is at mid-travel, L = L_min + stroke / 2.

        (6,) for one geometry, (pop, 6) for a batch. ValueError when mid-travel is shorter than the
        level legs' horizontal reach (no such height).
        """
        b, batched = _as_batch(geom)
        (cai, sai), (cbi, sbi) = (u[0] for u in _units(b.beta_b, b.beta_p))
        R_b, R_p = np.asarray(b.R_b, dtype=float), np.asarray(b.R_p, dtype=float)
        h2 = (R_p * cbi - R_b * cai) ** 2 + (R_p * sbi - R_b * sai) ** 2  # the same for every leg
        mid = np.asarray(b.L_min, dtype=float) + np.asarray(b.stroke, dtype=float) / 2
        z2 = mid * mid - h2
        if np.any(z2 <= 0):
            i = int(np.flatnonzero(z2 <= 0)[0])
            raise ValueError(
                f"design {i}: mid-travel L = {mid[i]:.6g} m does not reach above the base "
                f"(the level legs' horizontal reach is {math.sqrt(h2[i]):.6g} m); no home pose"
            )
        out = np.zeros((len(b), 6))
        out[:, 2] = np.sqrt(z2)
        return out if batched else out[0]

    def margins(self, mu, geom, limits=None, singularity: bool = True) -> dict[str, np.ndarray]:
        """Margins to every reach limit (SPEC section 10), positive when met; never NaN.

        Parameters
        ----------
        mu : poses, shape (..., 6) for one geometry, (npts, 6) for a StewartBatch (m, rad)
        geom : StewartGeometry, or StewartBatch for many designs at once
        singularity : False leaves out ``singularity`` (two 6 x 6 determinants a pose)

        Returns
        -------
        dict of per-leg arrays (..., 6): ``travel_min`` (L - L_min - reserve, m), ``travel_max``
        (L_min + stroke - reserve - L, m), ``ujoint`` (ujoint_max - angle(u_i, e_z), rad),
        ``sjoint`` (sjoint_max - angle(u_i, R e_z), rad); per pair of legs (..., 15) in the order
        of PAIRS: ``collision`` (distance of the segments A_iB_i, A_jB_j - clearance, m); per pose
        (...): ``singularity`` (s - s_min, -inf where undefined). A batch adds a leading design
        axis: (pop, npts, k). Where a leg has no length its angles count as pi (broken).
        """
        limits = limits or StewartLimits()
        mu = as_poses(mu)
        b, batched = _as_batch(geom)
        mu2 = mu.reshape(-1, 6)
        L = _legs(mu2, b, jac=singularity)
        L_min = np.asarray(b.L_min, dtype=float)[:, None, None]
        L_max = L_min + np.asarray(b.stroke, dtype=float)[:, None, None]
        uj, sj = _joint_angles(L)
        out = {
            "travel_min": L.L - L_min - limits.stroke_reserve,
            "travel_max": L_max - limits.stroke_reserve - L.L,
            "ujoint": limits.ujoint_max - uj,
            "sjoint": limits.sjoint_max - sj,
            "collision": _collision(L) - limits.clearance,
        }
        if singularity:
            out["singularity"] = _singularity(mu2, b, L) - limits.s_min
        if not batched:
            shape = mu.shape[:-1]
            out = {k: v[0].reshape(shape + v.shape[2:]) for k, v in out.items()}
        return out

    def worst_margin(self, m: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """One margin per limit of ``limit_names`` (min over legs, pairs and sides), shape (...)."""
        out = {
            "travel": np.minimum(m["travel_min"], m["travel_max"]).min(axis=-1),
            "ujoint": m["ujoint"].min(axis=-1),
            "sjoint": m["sjoint"].min(axis=-1),
            "collision": m["collision"].min(axis=-1),
        }
        if "singularity" in m:
            out["singularity"] = m["singularity"]
        return out

    def per_leg_worst(self, m: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Margins per limit and leg (..., 6): travel (min of both ends), ujoint, sjoint."""
        return {
            "travel": np.minimum(m["travel_min"], m["travel_max"]),
            "ujoint": m["ujoint"],
            "sjoint": m["sjoint"],
        }

    def check_pose(self, mu, geom, limits=None) -> StewartPoseReport:
        """Check one pose against every reach limit and report per leg (or pair of legs); never raises on reach."""
        limits = limits or StewartLimits()
        mu = as_poses(mu)
        if mu.shape != (6,):
            raise ValueError(f"check_pose takes one pose of six entries, got shape {mu.shape}")
        if not np.all(np.isfinite(mu)):
            raise ValueError(f"pose has a non-finite entry: {mu.tolist()}")
        L = _legs(mu[None, :], _as_batch(geom)[0], jac=True)
        uj, sj = (x[0, 0] for x in _joint_angles(L))
        m = self.margins(mu, geom, limits)
        q, defined = L.L[0, 0], L.defined[0, 0]
        s = float(m["singularity"] + limits.s_min)
        v: list[Violation] = []
        for i in range(N_LEGS):
            leg = i + 1
            if m["travel_min"][i] < 0:
                v.append(Violation(leg, "travel", "L", float(q[i]), geom.L_min + limits.stroke_reserve, "m"))
            if m["travel_max"][i] < 0:
                v.append(Violation(leg, "travel", "L", float(q[i]), geom.L_max - limits.stroke_reserve, "m"))
            if not defined[i]:
                continue  # a leg without a direction has no joint angles
            if m["ujoint"][i] < 0:
                v.append(Violation(leg, "ujoint", "angle(u, e_z)", float(uj[i]), limits.ujoint_max, "deg"))
            if m["sjoint"][i] < 0:
                v.append(Violation(leg, "sjoint", "angle(u, R e_z)", float(sj[i]), limits.sjoint_max, "deg"))
        for k, (i, j) in enumerate(PAIRS):
            if m["collision"][k] < 0:
                d = float(m["collision"][k] + limits.clearance)
                v.append(Violation(i + 1, "collision", "leg distance", d, limits.clearance, "m", legs=(i + 1, j + 1)))
        if m["singularity"] < 0:
            v.append(Violation(None, "forward singularity", "s", s, limits.s_min, ""))
        return StewartPoseReport(mu, q.copy(), uj, sj, s, {k: np.asarray(a) for k, a in m.items()}, v, defined)

    def require_reachable(self, mu, geom, limits=None) -> StewartPoseReport:
        """As check_pose, but raise ReachError naming leg, limit, value and bound when unreachable."""
        report = self.check_pose(mu, geom, limits)
        if report.violations:
            raise ReachError(report.violations, mu)
        return report

    def fk_residual(self, mu, q, geom):
        k = leg_kernel([float(v) for v in mu], geom.R_b, geom.R_p, geom.beta_b, geom.beta_p, MATH, jac=True)
        return np.array(k.L) - q, np.array(k.J, dtype=float)

    def fk(self, q, geom, start=None, tol: float = 1e-12, max_iter: int = 50):
        """Newton on IK(mu) = q (``Robot.fk``), once the lengths are checked against the travel."""
        q = np.asarray(q, dtype=float)
        if q.shape == (6,):
            slack = 1e-12
            for i, Li in enumerate(q):
                if np.isfinite(Li) and not geom.L_min - slack <= Li <= geom.L_max + slack:
                    raise FKError(
                        f"leg {i + 1}: length {Li:.6g} m is outside its travel [{geom.L_min:.6g}, {geom.L_max:.6g}] m"
                    )
        return super().fk(q, geom, start, tol, max_iter)

    # ------------------------------------------------------------------ certification and sizing

    def exact_box_margins(self, geom, box, angles, limits=None) -> dict:
        """None: every limit of the 6-UPS is certified by the dense scan ("sampled")."""
        return {}

    def design_margins(self, X, limits=None) -> dict[str, np.ndarray]:
        """``buildable`` = L_min - gap - stroke per design row [R_b, R_p, L_min, stroke] (pop,), m."""
        limits = limits or StewartLimits()
        X = np.atleast_2d(np.asarray(X, dtype=float))
        return {"buildable": X[:, 2] - limits.buildable_gap - X[:, 3]}

    def sized_for_poses(self, X, poses, limits=None) -> np.ndarray:
        """Designs X (pop, 4) with L_min = min L - reserve and stroke = max L + reserve - L_min over the poses (n, 6).

        The leg lengths depend on R_b and R_p only; the result's L_min may be at most 0 where the
        poses need a leg that short (the geometry's own checks then refuse the design).
        """
        limits = limits or StewartLimits()
        X = np.array(np.atleast_2d(np.asarray(X, dtype=float)))
        poses = as_poses(poses).reshape(-1, 6)
        L = _legs(poses, StewartBatch.from_x(X)).L  # (pop, n, 6)
        lo = L.min(axis=(1, 2)) - limits.stroke_reserve
        hi = L.max(axis=(1, 2)) + limits.stroke_reserve
        X[:, 2], X[:, 3] = lo, hi - lo
        return X

    # ------------------------------------------------------------------ dynamics (CasADi): ups_model

    def symbolic_geometry(self, geo, layout):
        from . import ups_model

        return ups_model.symbolic_geometry(geo, layout)

    def ik_sx(self, mu, sgeom):
        from . import ups_model

        return ups_model.ik_sx(mu, sgeom)

    def bodies(self, sgeom, mu, p):
        from . import ups_model

        return ups_model.bodies(sgeom, mu, p)

    # ------------------------------------------------------------------ simulation

    def guard(self, mu: np.ndarray, geom):
        """First sample of mu (n, 6) where a leg is past an end stop: (index, leg 1-based, cause, L in m), or None."""
        mu = as_poses(mu).reshape(-1, 6)
        if len(mu) == 0:
            return None
        L = _legs(mu, _as_batch(geom)[0]).L[0]  # (n, 6)
        bad = (L < geom.L_min) | (L > geom.L_max) | ~np.isfinite(L)
        hits = np.argwhere(bad)
        if not len(hits):
            return None
        k, i = (int(v) for v in hits[0])
        value = float(L[k, i])
        if value < geom.L_min:
            cause = f"travel end stop: L < L_min = {geom.L_min:g} m"
        else:
            cause = f"travel end stop: L > L_min + stroke = {geom.L_max:g} m"
        return k, i + 1, cause, value

    def mjcf(self, geom, inertia, timestep: float = 1e-3) -> str:
        from . import ups_model

        return ups_model.mjcf(geom, inertia, timestep)

    def set_pose(self, model, data, geom, mu, dmu=None) -> None:
        from . import ups_model

        return ups_model.set_pose(model, data, geom, mu, dmu)

    def mujoco_rates(self, geom, mu) -> np.ndarray:
        from . import ups_model

        return ups_model.mujoco_rates(geom, mu)


ROBOT = Stewart()
DESIGNS = Stewart.designs
WORKSPACES = Stewart.workspaces
ORIENTATION_RANGES = Stewart.ORIENTATION_RANGES

__all__ = [
    "ROBOT",
    "ROBOT_NAME",
    "BETA",
    "N_LEGS",
    "LENGTH_EPS",
    "PAIRS",
    "GEOMETRY_FIELDS",
    "INERTIA_FIELDS",
    "DESIGNS",
    "WORKSPACES",
    "ORIENTATION_RANGES",
    "base_angles",
    "platform_angles",
    "StewartGeometry",
    "StewartBatch",
    "StewartLimits",
    "StewartInertia",
    "LegParts",
    "leg_kernel",
    "segment_distance",
    "StewartIK",
    "StewartPoseReport",
    "FKError",
    "Stewart",
]
