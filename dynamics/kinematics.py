"""Kinematics of the 3-RPRS: IK (eqs. 3-5), inverse Jacobian (eq. 8), reach limits.

The IK is written once over a tiny backend shim, so the same formulas give
vectorised numpy arrays and CasADi expressions (for the compiled model, whose
geometry is a symbolic input). The numpy Jacobian is derived by hand (matrix form
of eq. 2) and tested against finite differences and against CasADi's automatic one.

``margins`` is the one source of truth for the reach limits: it evaluates every
limit of SPEC section 1, vectorised over poses and, given a ``GeometryBatch``, over
designs too. The workspace certificate, the sizing problem, the task certificate
and the simulator's report all call it. Forward kinematics lives in ``forward_kinematics.py``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .params import PSI, Geometry, GeometryBatch, ReachLimits
from .pose import (  # noqa: F401  (eq. 2 and the reach errors, re-exported here where they were first)
    MATH,
    NUMPY,
    PLATFORM_LIMIT,
    ReachError,
    Violation,
    as_poses,
    home,
    omega_body,
    rotation,
    rotation_entries,
    rotation_sx,
)

LIMIT_NAMES = ("elevation", "clearance", "stroke", "singularity")
# Per-leg and per-pose margins that ``margins`` returns, and the limit each belongs to.
MARGIN_KEYS = {
    "elevation_min": "elevation",
    "elevation_max": "elevation",
    "clearance": "clearance",
    "stroke_min": "stroke",
    "stroke_max": "stroke",
    "singularity": "singularity",
}


_as_poses = as_poses


def as_batch(geom) -> tuple[GeometryBatch, bool]:
    """A GeometryBatch and whether the caller gave one (else one Geometry, squeezed on return)."""
    if isinstance(geom, GeometryBatch):
        return geom, True
    if isinstance(geom, Geometry):
        return GeometryBatch(
            np.array([geom.r]), np.array([geom.l]), np.array([geom.d_max]), geom.delta, geom.psi
        ), False
    raise TypeError(f"expected a Geometry or a GeometryBatch, got {type(geom).__name__}")


@functools.lru_cache(maxsize=64)
def _units(psi) -> tuple:
    """(cos psi_i, sin psi_i) of every leg: C_i^P = r u_i."""
    return tuple((math.cos(p), math.sin(p)) for p in psi)


def leg_of_point(cx, cy, cz, l2, delta, o=NUMPY):
    """Eqs. 4-5 of one leg from its spherical joint C = (cx, cy, cz): theta, rho, h = C_z - delta, w2 = l^2 - h^2.

    The one text of a leg's IK: d = rho + sqrt(w2) (the link leans inward). ``l2`` is l^2.
    """
    h = cz - delta
    return o.atan2(cy, cx), o.sqrt(cx * cx + cy * cy), h, l2 - h * h


def joint_point_offsets(alpha, beta, gamma, r, psi, o=NUMPY):
    """R C_i^P of every leg (eq. 3 less P), as three (x, y, z) tuples: C_i^P = r (cos psi_i, sin psi_i, 0)."""
    ca, sa, cb, sb, cc, sc = o.cos(alpha), o.sin(alpha), o.cos(beta), o.sin(beta), o.cos(gamma), o.sin(gamma)
    r0 = (ca * cb, sa * cb, -sb)
    r1 = (ca * sb * sc - sa * cc, sa * sb * sc + ca * cc, cb * sc)
    return [tuple(r * (r0[k] * ux + r1[k] * uy) for k in range(3)) for ux, uy in _units(tuple(psi))]


def leg_kernel(mu, r, l, delta, psi, o=NUMPY, jac: bool = True, lean=(1.0, 1.0, 1.0)):
    """The IK of every leg (eqs. 3-5) and J = dq/dmu (eq. 8), entry by entry: the one text of that algebra.

    It runs on Python floats with ``o = MATH`` (forward kinematics' Newton steps) and on numpy
    arrays that broadcast with ``o = NUMPY`` (designs x poses at once: r and l of shape (pop, 1)
    against pose entries of shape (1, npts)).

    Parameters
    ----------
    mu : six entries [Px, Py, Pz, alpha, beta, gamma] (m, rad)
    r, l, delta : platform radius, link length, revolute-joint height (m)
    psi : the three angles of the spherical joints on the platform (rad)
    jac : also J; ``lean`` picks the branch d_i = rho_i + lean_i w_i of its d rows (+1: eq. 5)

    Returns
    -------
    theta, rho, h, w2 : three entries each (per leg): arm angle (rad), axis distance (m), height
        C_z - delta (m) and l^2 - h^2 (m^2, negative where the link cannot reach)
    J : six rows of six entries, or None
    r33 : R_33 of the platform (its z axis up when positive)
    """
    px, py, pz, a, b, c = mu
    ca, sa, cb, sb, cc, sc = o.cos(a), o.sin(a), o.cos(b), o.sin(b), o.cos(c), o.sin(c)
    sbsc, sbcc = sb * sc, sb * cc
    # R u = u_x R[:, 0] + u_y R[:, 1], since every attachment u_i lies in the platform plane.
    r0 = (ca * cb, sa * cb, -sb)
    r1 = (ca * sbsc - sa * cc, sa * sbsc + ca * cc, cb * sc)
    if jac:
        r0b, r1b = (-ca * sb, -sa * sb, -cb), (ca * cb * sc, sa * cb * sc, -sbsc)
        r1c = (ca * sbcc + sa * sc, sa * sbcc - ca * sc, cb * cc)
    l2 = l * l
    J: list | None = [None] * 6 if jac else None
    thetas, rhos, hs, w2s = [], [], [], []
    for i, (ux, uy) in enumerate(_units(tuple(psi))):
        ox, oy, oz = (r0[k] * ux + r1[k] * uy for k in range(3))
        cx, cy, cz = px + r * ox, py + r * oy, pz + r * oz
        theta, rho, h, w2 = leg_of_point(cx, cy, cz, l2, delta, o)
        rho2 = cx * cx + cy * cy
        thetas.append(theta)
        rhos.append(rho)
        hs.append(h)
        w2s.append(w2)
        if J is not None:
            w = o.sqrt(o.pos(w2))
            # dC/dalpha = r e_z x (R u); beta and gamma through the partials of R's columns.
            va = (-oy, ox)
            vb = tuple(r0b[k] * ux + r1b[k] * uy for k in range(3))
            vc = tuple(r1c[k] * uy for k in range(3))
            gx, gy = -cy / rho2, cx / rho2  # d theta_i / dC_i
            J[i] = [
                gx,
                gy,
                0.0 * gx,
                r * (gx * va[0] + gy * va[1]),
                r * (gx * vb[0] + gy * vb[1]),
                r * (gx * vc[0] + gy * vc[1]),
            ]
            ex, ey, ez = cx / rho, cy / rho, -lean[i] * h / w  # d d_i / dC_i
            J[3 + i] = [
                ex,
                ey,
                ez,
                r * (ex * va[0] + ey * va[1]),
                r * (ex * vb[0] + ey * vb[1] + ez * vb[2]),
                r * (ex * vc[0] + ey * vc[1] + ez * vc[2]),
            ]
    return thetas, rhos, hs, w2s, J, cb * cc


@dataclass(frozen=True)
class _Legs:
    """Every leg's IK parts for designs x poses: arrays (pop, npts, 3 legs); J (pop, npts, 6, 6) if asked."""

    theta: np.ndarray
    rho: np.ndarray
    h: np.ndarray
    w: np.ndarray
    defined: np.ndarray
    J: np.ndarray | None = None


def _legs(mu2: np.ndarray, b: GeometryBatch, jac: bool = False, lean=(1.0, 1.0, 1.0)) -> _Legs:
    """``leg_kernel`` for every design of a batch at every pose mu2 (npts, 6); J where the IK is undefined is inf."""
    cols = [mu2[None, :, k] for k in range(6)]
    r = np.asarray(b.r, dtype=float)[:, None]
    l = np.asarray(b.l, dtype=float)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        theta, rho, h, w2, Jl, _ = leg_kernel(cols, r, l, b.delta, b.psi, NUMPY, jac, lean)
    shape = (len(r), len(mu2))

    def legs(x):
        return np.stack([np.broadcast_to(v, shape) for v in x], axis=-1)

    J = None if Jl is None else assemble_jacobian(Jl, shape)
    rho_a, w2_a = legs(rho), legs(w2)
    defined = (w2_a >= 0) & (rho_a > 0)
    return _Legs(legs(theta), rho_a, legs(h), np.sqrt(np.maximum(w2_a, 0.0)), defined, J)


def assemble_jacobian(Jl, shape) -> np.ndarray:
    """The kernel's 6 x 6 entries (arrays that broadcast to ``shape``) as one array (*shape, 6, 6)."""
    J = np.empty(tuple(shape) + (6, 6))
    for i in range(6):
        for k in range(6):
            J[..., i, k] = Jl[i][k]
    return J


def _jacobian(mu2: np.ndarray, b: GeometryBatch, lean=(1, 1, 1), legs: _Legs | None = None) -> np.ndarray:
    """J = dq/dmu of every design at every pose: (pop, npts, 6, 6); inf where the IK is undefined.

    ``lean`` picks the branch d_i = rho_i + lean_i * w_i; +1 (inward) is the IK of eq. 5.
    """
    if legs is not None and legs.J is not None and tuple(lean) == (1, 1, 1):
        return legs.J
    J = _legs(mu2, b, True, tuple(float(v) for v in lean)).J
    assert J is not None
    return J


def home_det_constant(b: GeometryBatch) -> np.ndarray:
    """det J(mu_home) / tan(phi)^3 of each design (pop,): the same at every height.

    At mu_home every joint sits at the height h = Pz - delta, and J is block-triangular: the
    theta rows' (x, y, alpha) block does not depend on the height, and each row of the d rows'
    (z, beta, gamma) block is tan(phi) = h / w times a constant. So det J(mu_home) =
    K tan^3(phi); K is taken at each design's own tan(phi) = 1 (so no design's K depends on
    another's in the batch).
    """
    r = np.asarray(b.r, dtype=float)[:, None]
    l = np.asarray(b.l, dtype=float)[:, None]
    zero = np.zeros_like(r)
    home_cols = [zero, zero, b.delta + l / math.sqrt(2.0), zero, zero, zero]
    # A platform radius so small that r^2 underflows puts every joint on the axis at home: K is then
    # not finite, and s_of_det says "undefined" (-inf) for every pose of that design.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        Jl = leg_kernel(home_cols, r, l, b.delta, b.psi, NUMPY, True)[4]
        return np.linalg.det(assemble_jacobian(Jl, r.shape))[:, 0]


def _singularity(mu2: np.ndarray, b: GeometryBatch, legs: _Legs | None = None) -> np.ndarray:
    """s = det J(mu) / det J(mu_home) (SPEC section 1) for designs x poses: (pop, npts); -inf where undefined.

    det J(mu_home) at the pose's height is K tan^3(phi) (``home_det_constant``).
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # J is inf where the IK is undefined
        det = np.linalg.det(_jacobian(mu2, b, legs=legs))
    return s_of_det(
        det, mu2[None, :, 2] - b.delta, np.asarray(b.l, dtype=float)[:, None], home_det_constant(b)[:, None]
    )


def s_of_det(det, h, l, K):
    """s from det J(mu), the pose's height h = Pz - delta, the link length l and ``home_det_constant`` K.

    -inf where it does not exist (the IK undefined, or links horizontal at home).
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        tan = h / np.sqrt(l * l - h * h)
        s = det / (K * tan**3)
    return np.where(np.isfinite(s), s, -np.inf)


def margins(mu, geom, limits: ReachLimits = ReachLimits(), singularity: bool = True) -> dict[str, np.ndarray]:
    """Margins to every reach limit (SPEC section 1), positive when met.

    Parameters
    ----------
    mu : poses, shape (..., 6) for one Geometry, (npts, 6) for a GeometryBatch (m, rad)
    geom : Geometry, or GeometryBatch for many designs at once
    singularity : False leaves out ``singularity`` (the costly part: two 6 x 6 determinants
        a pose), for callers that have s already

    Returns
    -------
    dict of per-leg arrays (..., 3): ``elevation_min`` (phi - phi_min, rad),
    ``elevation_max`` (phi_max - phi, rad), ``clearance`` (rho - rho_min, m),
    ``stroke_min`` (d - reserve, m), ``stroke_max`` (d_max - reserve - d, m); and per pose (...):
    ``singularity`` (s - s_min). A GeometryBatch adds a leading design axis. Never NaN:
    where a link cannot reach (|C_z - delta| > l), phi is clamped to +-90 deg, so its
    elevation margin is broken but finite (a search can still tell better from worse),
    and s is -inf there and wherever a joint is on the axis.
    """
    mu = _as_poses(mu)
    b, batched = as_batch(geom)
    mu2 = mu.reshape(-1, 6)
    L = _legs(mu2, b, jac=singularity)
    l = np.asarray(b.l, dtype=float)[:, None, None]
    d_max = np.asarray(b.d_max, dtype=float)[:, None, None]
    phi = np.arcsin(np.clip(L.h / l, -1.0, 1.0))
    d = L.w + L.rho
    out = {
        "elevation_min": phi - limits.phi_min,
        "elevation_max": limits.phi_max - phi,
        "clearance": L.rho - limits.rho_min,
        "stroke_min": d - limits.stroke_reserve,
        "stroke_max": d_max - limits.stroke_reserve - d,
    }
    if singularity:
        out["singularity"] = _singularity(mu2, b, L) - limits.s_min
    if not batched:
        shape = mu.shape[:-1]
        out = {k: v[0].reshape(shape + v.shape[2:]) for k, v in out.items()}
    return out


def worst_margin(m: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Collapse margins to one per limit of LIMIT_NAMES, min over legs and sides, shape (...)."""
    return {
        "elevation": np.minimum(m["elevation_min"], m["elevation_max"]).min(axis=-1),
        "clearance": m["clearance"].min(axis=-1),
        "stroke": np.minimum(m["stroke_min"], m["stroke_max"]).min(axis=-1),
        "singularity": m["singularity"],
    }


def per_leg_worst(m: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Margins per limit and leg, min over the two sides: elevation, clearance, stroke (..., 3)."""
    return {
        "elevation": np.minimum(m["elevation_min"], m["elevation_max"]),
        "clearance": m["clearance"],
        "stroke": np.minimum(m["stroke_min"], m["stroke_max"]),
    }


# ----------------------------------------------------------------------------- IK


@dataclass(frozen=True)
class IKSolution:
    """IK of many poses at once; leading shape ``(...)`` of the poses, legs last.

    Attributes
    ----------
    q : (..., 6) joints [theta_1..3 (rad), d_1..3 (m)]
    theta, d, rho, phi, h : (..., 3) arm angle (rad), stroke (m), axis distance (m),
        link elevation (rad) and height C_z - delta (m) of each leg
    defined : (..., 3) bool, False where the link cannot reach (|h| > l) or the spherical
        joint is on the axis (rho = 0); there q is not a solution (clamped to the nearest)
    """

    q: np.ndarray
    theta: np.ndarray
    d: np.ndarray
    rho: np.ndarray
    phi: np.ndarray
    h: np.ndarray
    defined: np.ndarray
    mu: np.ndarray
    geometry: Geometry
    limits: ReachLimits = ReachLimits()

    @property
    def reachable(self) -> np.ndarray:
        """(...) bool: the IK is defined and the pose meets every reach limit, the singularity included."""
        w = worst_margin(margins(self.mu, self.geometry, self.limits))
        return np.logical_and.reduce([v >= 0 for v in w.values()]) & self.defined.all(axis=-1)


def ik(mu, geom: Geometry, limits: ReachLimits | None = None, check: bool = False) -> IKSolution:
    """Inverse kinematics of one pose or many, shape (..., 6) -> IKSolution.

    ``check=True`` raises ReachError, naming the pose, leg, limit, value and bound, for the
    first pose that is unreachable (every limit of ``limits``, default SPEC's).
    """
    mu = _as_poses(mu)
    b, _ = as_batch(geom)
    L = _legs(mu.reshape(-1, 6), b)
    shape = mu.shape[:-1] + (3,)

    def leg(a):
        return a[0].reshape(shape)

    theta = leg(L.theta)
    rho, h, w, defined = leg(L.rho), leg(L.h), leg(L.w), leg(L.defined)
    d = w + rho
    phi = np.arcsin(np.clip(h / geom.l, -1.0, 1.0))
    sol = IKSolution(
        np.concatenate([theta, d], axis=-1), theta, d, rho, phi, h, defined, mu, geom, limits or ReachLimits()
    )
    if check:
        flat = mu.reshape(-1, 6)
        bad = np.flatnonzero(~np.asarray(sol.reachable).reshape(-1))
        if len(bad):
            report = check_pose(flat[bad[0]], geom, sol.limits)
            raise ReachError(report.violations, flat[bad[0]], index=int(bad[0]) if flat.shape[0] > 1 else None)
    return sol


def require_defined(mu, geom: Geometry, what: str) -> None:
    """Raise ReachError, naming the pose, leg and limit, where a link cannot reach or a joint is on the axis."""
    flat = _as_poses(mu).reshape(-1, 6)
    L = _legs(flat, as_batch(geom)[0])
    bad = np.argwhere(~L.defined[0])
    if len(bad):
        k, i = bad[0]
        report = check_pose(flat[k], geom)
        v = [x for x in report.violations if x.limit in ("link reach", "axis clearance") and x.leg == i + 1]
        raise ReachError(
            v or report.violations, flat[k], index=int(k) if len(flat) > 1 else None, prefix=f"{what} is undefined: "
        )


def jacobian(mu, geom: Geometry, lean=(1, 1, 1)) -> np.ndarray:
    """Inverse Jacobian J = dq/dmu (eq. 8), shape (..., 6, 6).

    ``lean`` picks the branch d_i = rho_i + lean_i * w_i; +1 (inward) is the IK of eq. 5.

    Raises
    ------
    ReachError
        Where a link cannot reach or a joint is on the axis: J does not exist there.
    """
    mu = _as_poses(mu)
    require_defined(mu, geom, "J")
    J = _jacobian(mu.reshape(-1, 6), as_batch(geom)[0], lean)[0]
    return J.reshape(mu.shape[:-1] + (6, 6))


def singularity_measure(mu, geom) -> np.ndarray:
    """s(mu) = det J(mu) / det J(mu_home) with mu_home at the same height (SPEC section 1).

    s = 1 at home, 0 at a forward singularity, negative beyond it. A GeometryBatch gives
    (pop, npts). Raises ReachError where the IK is undefined (one Geometry only; a batch
    gives -inf there, as ``margins`` does).
    """
    mu = _as_poses(mu)
    b, batched = as_batch(geom)
    if batched:
        return _singularity(mu.reshape(-1, 6), b)
    require_defined(mu, geom, "s")
    return _singularity(mu.reshape(-1, 6), b)[0].reshape(mu.shape[:-1])


def ik_points(mu, geom: Geometry) -> np.ndarray:
    """Spherical joint positions C_i, shape (..., 3 legs, 3), m."""
    mu = _as_poses(mu)
    offsets = joint_point_offsets(mu[..., 3], mu[..., 4], mu[..., 5], geom.r, geom.psi)
    return np.stack([np.stack([mu[..., k] + o[k] for k in range(3)], axis=-1) for o in offsets], axis=-2)


# ----------------------------------------------------------------------------- reach limits


@dataclass(frozen=True)
class PoseReport:
    """IK of one pose with its margins and broken limits."""

    pose: np.ndarray
    q: np.ndarray
    phi: np.ndarray
    rho: np.ndarray
    s: float
    margins: dict
    violations: list[Violation]
    defined: np.ndarray

    @property
    def reachable(self) -> bool:
        return not self.violations


def check_pose(mu, geom: Geometry, limits: ReachLimits = ReachLimits()) -> PoseReport:
    """Check one pose against every reach limit and report per leg; never raises on reach."""
    mu = _as_poses(mu)
    if mu.shape != (6,):
        raise ValueError(f"check_pose takes one pose of six entries, got shape {mu.shape}")
    if not np.all(np.isfinite(mu)):
        raise ValueError(f"pose has a non-finite entry: {mu.tolist()}")
    sol = ik(mu, geom, limits)
    m = margins(mu, geom, limits)
    s = float(m["singularity"] + limits.s_min)
    v: list[Violation] = []
    for i in range(3):
        leg = i + 1
        if abs(sol.h[i]) > geom.l:
            v.append(Violation(leg, "link reach", "|C_z - delta|", abs(float(sol.h[i])), geom.l, "m"))
            continue  # the other limits of this leg are meaningless
        if m["elevation_min"][i] < 0:
            v.append(Violation(leg, "elevation", "phi", float(sol.phi[i]), limits.phi_min, "deg"))
        if m["elevation_max"][i] < 0:
            v.append(Violation(leg, "elevation", "phi", float(sol.phi[i]), limits.phi_max, "deg"))
        if m["clearance"][i] < 0:
            v.append(Violation(leg, "axis clearance", "rho", float(sol.rho[i]), limits.rho_min, "m"))
        if m["stroke_min"][i] < 0:
            v.append(Violation(leg, "stroke", "d", float(sol.d[i]), limits.stroke_reserve, "m"))
        if m["stroke_max"][i] < 0:
            v.append(Violation(leg, "stroke", "d", float(sol.d[i]), geom.d_max - limits.stroke_reserve, "m"))
    if m["singularity"] < 0:
        v.append(Violation(None, "forward singularity", "s", s, limits.s_min, ""))
    return PoseReport(mu, sol.q, sol.phi, sol.rho, s, {k: np.asarray(a) for k, a in m.items()}, v, sol.defined)


def require_reachable(mu, geom: Geometry, limits: ReachLimits = ReachLimits()) -> PoseReport:
    """As check_pose, but raise ReachError naming leg, limit, value and bound when unreachable."""
    report = check_pose(mu, geom, limits)
    if report.violations:
        raise ReachError(report.violations, mu)
    return report


__all__ = [
    "PSI",
    "LIMIT_NAMES",
    "IKSolution",
    "ik",
    "jacobian",
    "singularity_measure",
    "margins",
    "worst_margin",
    "per_leg_worst",
    "check_pose",
    "require_reachable",
    "ReachError",
    "Violation",
    "PoseReport",
    "rotation",
    "home",
    "ik_points",
]
