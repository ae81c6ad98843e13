"""The 6-UPS Gough-Stewart platform (SPEC section 10): the whole robot, in one module.

Six legs, each a universal joint A_i on the base, an actuated prismatic joint of length L_i and
a spherical joint B_i on the platform. The pose mu = [Px, Py, Pz, alpha, beta, gamma] (m, rad)
places the platform with R of eq. 2; q = [L_1 .. L_6] (m).

- ``leg_kernel`` is the one text of the IK and of J = dq/dmu: it runs on Python floats (``MATH``,
  forward kinematics' Newton steps), on numpy arrays that broadcast (``NUMPY``: designs x poses
  at once) and on CasADi symbols (``pose.casadi_ops()``: the compiled model's ``ik_sx``).
- ``Stewart.margins`` is the one source of truth for the reach limits, leg-leg collision (a limit
  between two legs) among them.
- ``StewartBodies``: every energy term as a "particle" (mass, point) plus the platform's rotation,
  which the generic builder of ``rprs.dynamics.equations`` turns into M, C and g. Each leg is a
  cylinder on A_i (mass m_c, centre of mass e_c from A_i along u_i) and a rod on B_i (m_r, centre of
  mass e_r from B_i along -u_i); both turn with u_i and do not spin about it, so each has kinetic
  energy 1/2 m |p_c_dot|^2 + 1/2 I_perp |u_dot|^2. The leg bodies keep their masses and offsets
  whatever the size of the design: a simplification of the model (a longer leg is not heavier).
- ``mjcf``, ``set_pose``, ``mujoco_rates``: the same robot as a closed chain in MuJoCo, an
  independent plant and an independent check of M and g. Each leg is a tree: the cylinder on a
  universal joint at A_i (two hinges, ``U{i}x`` then ``U{i}y``; u_i = Rx(theta_x) Ry(theta_y) e_z,
  singular only for a horizontal leg along x, far outside the 45 deg limit), the rod on a slide
  ``L{i}`` along the cylinder's axis (the actuated joint, its position the leg length itself), and
  the platform a free body named "platform". Each spherical joint is an equality ``connect``
  between the site ``tip{i}`` at the rod's end and the platform's site ``B{i}``; the tree is laid
  out at ``Stewart.home(geom)`` with every joint's ``ref`` there, so the model opens assembled.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from dataclasses import dataclass
from types import SimpleNamespace
from typing import ClassVar, NamedTuple

import numpy as np

from rprs.util.runtime import memo

from .. import params
from ..params import MAX_LENGTH, BodyParameters, Box, G, LimitParameters, ParameterError
from ..pose import MATH, NUMPY, ReachError, Violation, as_poses, casadi_ops, omega_body, rotation, rotation_sx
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
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, float(getattr(self, f.name)))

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
    # A pair at a time: all 15 at once is slower here (measured), its arrays 15 times larger.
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


# ----------------------------------------------------------------------------- the bodies and the MuJoCo model
AXIAL = 1e-9  # kg m^2: a leg part's axial inertia, which MuJoCo needs positive (the model has none)


def dof_names() -> list[str]:
    """MuJoCo's joints in its own dof order (the order ``mjcf`` writes them), the free joint last."""
    return [n for i in range(1, N_LEGS + 1) for n in (f"U{i}x", f"U{i}y", f"L{i}")]


# ----------------------------------------------------------------------------- the CasADi model's inputs


class SymbolicStewart:
    """A ``StewartGeometry``'s attributes as CasADi expressions of the design vector.

    Parameters
    ----------
    geo : casadi.SX, (4,)
        [R_b, R_p, L_min, stroke] (m), ordered as ``StewartGeometry.FIELDS``.
    layout : (float, float)
        (beta_b, beta_p) (rad), the structural part of the design that is not in ``geo``.

    Attributes
    ----------
    R_b, R_p, L_min, stroke : casadi.SX
        The entries of ``geo`` (m).
    beta_b, beta_p : float
        The layout (rad).
    base_joints, platform_joints : list of 3-tuples
        A_i in the base frame and B_i^P in the platform frame (m), expressions of R_b and R_p.
    """

    def __init__(self, geo, layout):
        self.geo = geo
        self.R_b, self.R_p, self.L_min, self.stroke = (geo[i] for i in range(len(GEOMETRY_FIELDS)))
        self.beta_b, self.beta_p = (float(b) for b in layout)
        self.layout = (self.beta_b, self.beta_p)
        a, b = base_angles(self.beta_b), platform_angles(self.beta_p)
        self.base_joints = [(self.R_b * math.cos(t), self.R_b * math.sin(t), 0.0 * self.R_b) for t in a]
        self.platform_joints = [(self.R_p * math.cos(t), self.R_p * math.sin(t), 0.0 * self.R_p) for t in b]


def symbolic_geometry(geo, layout) -> SymbolicStewart:
    """The geometry vector geo (CasADi, [R_b, R_p, L_min, stroke] in m) with the layout (beta_b, beta_p) in rad."""
    return SymbolicStewart(geo, layout)


def _legs_sx(mu, sgeom, jac: bool = False):
    """``leg_kernel`` on CasADi symbols: B_i, ell_i, L_i, u_i as SX columns (and J rows)."""
    import casadi as ca

    k = leg_kernel(mu, sgeom.R_b, sgeom.R_p, sgeom.beta_b, sgeom.beta_p, casadi_ops(), jac)
    return SimpleNamespace(
        B=[ca.vertcat(*b) for b in k.B],
        ell=[ca.vertcat(*e) for e in k.ell],
        L=list(k.L),
        u=[ca.vertcat(*u) for u in k.u],
        J=k.J,
    )


def ik_sx(mu, sgeom):
    """q = [L_1 .. L_6] (m) as a CasADi column (6,), of the pose mu (SX (6,)) and a ``symbolic_geometry``."""
    import casadi as ca

    return ca.vertcat(*_legs_sx(mu, sgeom).L)


class StewartBodies:
    """The moving bodies of the 6-UPS as CasADi expressions of the pose mu (SPEC section 10).

    Parameters
    ----------
    sgeom : SymbolicStewart
    mu : casadi.SX, (6,)
        The pose [Px, Py, Pz, alpha, beta, gamma] (m, rad).
    p : casadi.SX, (11,)
        Masses (kg), inertias (kg m^2) and offsets (m), ordered as ``StewartInertia.FIELDS``.

    Attributes
    ----------
    q : casadi.SX, (6,)
        The leg lengths (m).
    B, u : lists of casadi.SX (3,)
        Each leg's spherical joint in the world (m) and unit vector from A_i to B_i.
    A : list of casadi.SX (3,)
        Each leg's universal joint in the world (m).
    R : casadi.SX, (3, 3)
        The platform's rotation, eq. 2.
    """

    def __init__(self, sgeom: SymbolicStewart, mu, p):
        import casadi as ca

        self.P = dict(zip(INERTIA_FIELDS, ca.vertsplit(p)))
        legs = _legs_sx(mu, sgeom)
        self.q = ca.vertcat(*legs.L)
        self.B, self.u = legs.B, legs.u
        self.A = [ca.vertcat(*a) for a in sgeom.base_joints]
        self.R = rotation_sx(mu[3], mu[4], mu[5])
        self.position = mu[:3]
        P = self.P
        self.m_platform = P["m_p"] + P["payload"]
        self.I_platform = ca.diag(ca.vertcat(P["I_px"], P["I_py"], P["I_pz"]))
        self.cylinders = [a + P["e_c"] * u for a, u in zip(self.A, self.u)]
        self.rods = [b - P["e_r"] * u for b, u in zip(self.B, self.u)]

    def particles(self) -> list:
        """(mass, point) pairs whose 1/2 m |x_dot|^2 sum to every kinetic term but the platform's rotation.

        Per leg: the cylinder's centre of mass (m_c), the rod's (m_r), and the leg's rotation
        1/2 (I_c + I_r) |u_dot|^2 as a "particle" of mass I_c + I_r (kg m^2) at the point u_i;
        then the platform's translation, mass m_p + payload at P.
        """
        P = self.P
        out = []
        for c, r, u in zip(self.cylinders, self.rods, self.u):
            out += [(P["m_c"], c), (P["m_r"], r), (P["I_c"] + P["I_r"], u)]
        out.append((self.m_platform, self.position))
        return out

    def rotations(self) -> list:
        """(R, I) pairs: the platform's rotation (eq. 2) and its inertia diag(I_px, I_py, I_pz) in its frame."""
        return [(self.R, self.I_platform)]

    def weights(self) -> list:
        """(mass, point) pairs that gravity acts on: each leg's cylinder and rod, and the platform."""
        P = self.P
        out = []
        for c, r in zip(self.cylinders, self.rods):
            out += [(P["m_c"], c), (P["m_r"], r)]
        out.append((self.m_platform, self.position))
        return out

    def potential(self):
        """V = G sum m z over ``weights()`` (J)."""
        return G * sum(m * x[2] for m, x in self.weights())


def bodies(sgeom: SymbolicStewart, mu, p) -> StewartBodies:
    """The 6-UPS's bodies (``StewartBodies``) at the pose mu, for the Lagrangian builder."""
    return StewartBodies(sgeom, mu, p)


# ----------------------------------------------------------------------------- MuJoCo


def _f(x) -> str:
    """A number for MJCF: the shortest text that reads back as the same double."""
    return repr(float(x))


def _fs(v) -> str:
    return " ".join(_f(x) for x in v)


def _quat(Rm) -> np.ndarray:
    """The unit quaternion (w, x, y, z) of a rotation matrix (3, 3)."""
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(Rm, dtype=float).ravel())
    return q


def _ujoint_angles(u) -> tuple:
    """(theta_x, theta_y) (rad) of the universal joint for unit vectors u (..., 3): u = Rx(tx) Ry(ty) e_z."""
    u = np.asarray(u, dtype=float)
    return np.arctan2(-u[..., 1], u[..., 2]), np.arcsin(np.clip(u[..., 0], -1.0, 1.0))


def _rx(t) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(t) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _legs_np(geom, mu) -> SimpleNamespace:
    """One pose's IK from ``leg_kernel`` on floats: L (6,), u (6, 3), B (6, 3)."""
    mu = [float(x) for x in np.asarray(mu, dtype=float)]
    k = leg_kernel(mu, geom.R_b, geom.R_p, geom.beta_b, geom.beta_p, MATH, jac=False)
    L = np.array(k.L)
    if not np.all(L > 0):
        raise ValueError(f"pose {mu}: a leg has zero length, the MuJoCo model cannot be assembled there")
    return SimpleNamespace(L=L, u=np.array(k.u), B=np.array(k.B))


def mjcf(geom, inertia=None, timestep: float = 1e-3, axial: float = AXIAL, platform_inertia=None) -> str:
    """MJCF text of a 6-UPS design, laid out and assembled at ``ROBOT.home(geom)``.

    Parameters
    ----------
    geom : StewartGeometry
    inertia : StewartInertia, optional
        The bodies (SPEC section 10's by default).
    timestep : float
        MuJoCo's step, s (RK4 integrator).
    axial : float
        The leg parts' inertia about their own axis, kg m^2 (the model has none; MuJoCo needs it positive).
    platform_inertia : 3 floats, optional
        The platform's diagonal inertia written into the file, kg m^2; by default the design's own
        where MuJoCo's compiler accepts it (``inertia.valid_platform_inertia``). ``load`` writes the exact one.

    Returns
    -------
    str
        The model: per leg a body "cylinder{i}" on the universal joint "U{i}x", "U{i}y" at A_i and a
        body "rod{i}" on the slide "L{i}" (i = 1..6), the free body "platform", an equality
        ``connect`` per leg between the sites "tip{i}" and "B{i}", and a motor (gear 1) on each
        slide L1..L6 in that order. Gravity 9.81 m/s^2 along -z, no contacts.
    """
    i_ = StewartInertia() if inertia is None else inertia
    mu0 = ROBOT.home(geom)
    legs = _legs_np(geom, mu0)
    tx, ty = _ujoint_angles(legs.u)
    A = geom.base_joints
    out = []
    for k in range(N_LEGS):
        n = k + 1
        txk, tyk, L0 = float(tx[k]), float(ty[k]), float(legs.L[k])
        # The body's frame at the layout is Rx(tx) Ry(ty); the first hinge's axis, fixed to the base
        # along e_x, is Ry(ty)^T e_x in it, and the second turns with the first (MuJoCo applies a
        # body's joints in order, each about the frame the previous ones left).
        q = _quat(_rx(txk) @ _ry(tyk))
        ax = (math.cos(tyk), 0.0, math.sin(tyk))
        out.append(f"""
    <body name="cylinder{n}" pos="{_fs(A[k])}" quat="{_fs(q)}">
      <joint name="U{n}x" type="hinge" axis="{_fs(ax)}" ref="{_f(txk)}"/>
      <joint name="U{n}y" type="hinge" axis="0 1 0" ref="{_f(tyk)}"/>
      <inertial pos="0 0 {_f(i_.e_c)}" mass="{_f(i_.m_c)}" diaginertia="{_f(i_.I_c)} {_f(i_.I_c)} {_f(axial)}"/>
      <geom class="look" type="cylinder" fromto="0 0 0 0 0 {_f(geom.L_min)}" size="0.015" rgba="0.3 0.3 0.35 1"/>
      <body name="rod{n}" pos="0 0 {_f(L0)}">
        <joint name="L{n}" type="slide" axis="0 0 1" ref="{_f(L0)}"/>
        <inertial pos="0 0 {_f(-i_.e_r)}" mass="{_f(i_.m_r)}" diaginertia="{_f(i_.I_r)} {_f(i_.I_r)} {_f(axial)}"/>
        <site name="tip{n}" pos="0 0 0"/>
        <geom class="look" type="capsule" fromto="0 0 0 0 0 {_f(-geom.L_min)}" size="0.008" rgba="0.85 0.45 0.1 1"/>
      </body>
    </body>""")
    sites = "".join(f'\n      <site name="B{k + 1}" pos="{_fs(b)}"/>' for k, b in enumerate(geom.platform_joints))
    connects = "".join(
        f'\n    <connect site1="tip{k}" site2="B{k}" solref="0.002 1" solimp="0.9999 0.9999 0.001"/>'
        for k in range(1, N_LEGS + 1)
    )
    motors = "".join(f'\n    <motor joint="L{k}" gear="1" ctrllimited="false"/>' for k in range(1, N_LEGS + 1))
    Ip = i_.valid_platform_inertia if platform_inertia is None else tuple(platform_inertia)
    P0, q0 = mu0[:3], _quat(rotation(mu0[3:]))
    return f"""<mujoco model="6-UPS">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{_f(timestep)}" integrator="RK4" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <default>
    <default class="look"><geom contype="0" conaffinity="0" group="1"/></default>
  </default>
  <visual><global offwidth="960" offheight="720"/></visual>
  <worldbody>
    <light pos="0 -1 2" dir="0 0.5 -1" diffuse="0.9 0.9 0.9"/>
    <camera name="view" pos="1.1 -1.1 0.6" xyaxes="0.707 0.707 0 -0.2 0.2 0.96"/>
    <geom class="look" type="cylinder" pos="0 0 -0.005" size="{_f(geom.R_b * 1.15)} 0.005" rgba="0.75 0.75 0.78 1"/>\
{"".join(out)}
    <body name="platform" pos="{_fs(P0)}" quat="{_fs(q0)}">
      <freejoint name="platform"/>
      <inertial pos="0 0 0" mass="{_f(i_.m_p + i_.payload)}" diaginertia="{_fs(Ip)}"/>{sites}
      <geom class="look" type="cylinder" size="{_f(geom.R_p * 1.15)} 0.005" rgba="0.8 0.8 0.2 1"/>
    </body>
  </worldbody>
  <equality>{connects}
  </equality>
  <actuator>{motors}
  </actuator>
</mujoco>
"""


def set_pose(model, data, geom, mu, dmu=None) -> None:
    """Assemble the closed chain at the pose mu (m, rad) with rates dmu (m/s, rad/s; at rest if None).

    Every joint's qpos comes from the IK (the slides' are the leg lengths, the universal joints'
    the angles of u_i), qvel from ``mujoco_rates(geom, mu) @ dmu``; then ``mj_forward``.
    """
    import mujoco

    mu = np.asarray(mu, dtype=float)
    legs = _legs_np(geom, mu)
    tx, ty = _ujoint_angles(legs.u)
    for k in range(N_LEGS):
        n = k + 1
        data.qpos[model.joint(f"U{n}x").qposadr[0]] = tx[k]
        data.qpos[model.joint(f"U{n}y").qposadr[0]] = ty[k]
        data.qpos[model.joint(f"L{n}").qposadr[0]] = legs.L[k]
    a = model.joint("platform").qposadr[0]
    data.qpos[a : a + 3] = mu[:3]
    data.qpos[a + 3 : a + 7] = _quat(rotation(mu[3:]))
    data.qvel[:] = 0.0 if dmu is None else mujoco_rates(geom, mu) @ np.asarray(dmu, dtype=float)
    mujoco.mj_forward(model, data)


@memo
def _rates_function(layout: tuple[float, float]):
    """Phi(mu, geo) as a CasADi Function, once per layout: mu_dot -> qvel in MuJoCo's dof order (24 x 6)."""
    import casadi as ca

    mu, dmu = ca.SX.sym("mu", 6), ca.SX.sym("dmu", 6)
    geo = ca.SX.sym("geo", len(GEOMETRY_FIELDS))
    sgeom = symbolic_geometry(geo, layout)
    legs = _legs_sx(mu, sgeom)
    coords = []
    for L, u in zip(legs.L, legs.u):
        coords += [ca.atan2(-u[1], u[2]), ca.asin(u[0]), L]  # U{i}x, U{i}y, L{i}: as _ujoint_angles
    coords = ca.vertcat(*coords)
    w_body = omega_body(rotation_sx(mu[3], mu[4], mu[5]), mu, dmu)
    rates = ca.vertcat(ca.jtimes(coords, mu, dmu), dmu[:3], w_body)  # the free joint: v world, w body
    return ca.Function("ups_mujoco_rates", [mu, geo], [ca.jacobian(rates, dmu)], ["mu", "geo"], ["Phi"])


def mujoco_rates(geom, mu) -> np.ndarray:
    """Phi(mu) (24 x 6): mu_dot -> MuJoCo's qvel, in its dof order.

    The order is U1x, U1y, L1, ..., U6x, U6y, L6 (rad/s, m/s), then the free joint's linear
    velocity in the world frame (m/s) and angular velocity in the platform's frame (rad/s).
    """
    return np.array(_rates_function(tuple(geom.layout))(np.asarray(mu, dtype=float), geom.vector()))


# ----------------------------------------------------------------------------- the robot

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
    # The unit each limit's violation is compared in by the optimisers (as the 3-RPRS's limit_scale).
    limit_scale = {"travel": 0.1, "ujoint": 1.0, "sjoint": 1.0, "collision": 0.01, "singularity": 0.1}
    certificate = "sampled"
    # Newton-Euler's forward dynamics is about half the size of the Lagrangian's here (and agrees with it).
    default_formulation = "newton-euler"
    task_variables = ("L_min", "stroke")
    path_reserve = 0.02  # its CTC strays further than 10 mm on SPEC's paths (studies.stewart)
    task_sized = True  # for a path or poses, L_min and stroke come from the task: R_b and R_p are searched
    default_design = "spec-check"
    bounds_source = "SPEC section 10"
    path_shift_z = 0.30  # SPEC section 10: section 6's circle and polygon, shifted up 0.30 m
    limit_units = {"travel": "m", "ujoint": "rad", "sjoint": "rad", "collision": "m", "singularity": ""}
    margin_keys = {
        "travel_min": ("travel", tuple((i + 1,) for i in range(N_LEGS))),
        "travel_max": ("travel", tuple((i + 1,) for i in range(N_LEGS))),
        "ujoint": ("ujoint", tuple((i + 1,) for i in range(N_LEGS))),
        "sjoint": ("sjoint", tuple((i + 1,) for i in range(N_LEGS))),
        "collision": ("collision", tuple((i + 1, j + 1) for i, j in PAIRS)),
        "singularity": ("singularity", None),
    }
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

    def require_defined(self, mu, geom, what: str = "J") -> None:
        """Raise ReachError where a leg has no length (B_i = A_i): there u_i, J and the model do not exist."""
        self._defined_legs(mu, geom, what)

    def _defined_legs(self, mu, geom, what: str) -> _Legs:
        flat = as_poses(mu).reshape(-1, 6)
        L = _legs(flat, _as_batch(geom)[0], jac=True)
        bad = np.argwhere(~L.defined[0])
        if len(bad):
            k, i = bad[0]
            v = Violation(int(i) + 1, "leg length", "L", 0.0, float(geom.L_min), "m")
            raise ReachError([v], flat[k], index=int(k) if len(flat) > 1 else None, prefix=f"{what} is undefined: ")
        return L

    def jacobian(self, mu, geom) -> np.ndarray:
        """J = dq/dmu, (..., 6, 6); raises ReachError where a leg has no length (B_i = A_i)."""
        mu = as_poses(mu)
        L = self._defined_legs(mu, geom, "J")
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

    def batch_of_x(self, X, like=None) -> StewartBatch:
        return StewartBatch.from_x(X, like)

    def workspace_orientations(self, name: str) -> np.ndarray | None:
        """S1 is held at the 27 corners, edge and face centres and centre of its box of angles (each -h, 0, +h)."""
        h = self.ORIENTATION_RANGES.get(name)
        if h is None:
            return None
        return np.array(list(itertools.product(*[(-x, 0.0, x) for x in h])))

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

    # ------------------------------------------------------------------ dynamics (CasADi)

    def symbolic_geometry(self, geo, layout):
        return symbolic_geometry(geo, layout)

    def ik_sx(self, mu, sgeom):
        return ik_sx(mu, sgeom)

    def bodies(self, sgeom, mu, p):
        return bodies(sgeom, mu, p)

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

    def mjcf(self, geom, inertia, timestep: float = 1e-3, **options) -> str:
        return mjcf(geom, inertia, timestep, **options)

    def set_pose(self, model, data, geom, mu, dmu=None) -> None:
        return set_pose(model, data, geom, mu, dmu)

    def mujoco_rates(self, geom, mu) -> np.ndarray:
        return mujoco_rates(geom, mu)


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
