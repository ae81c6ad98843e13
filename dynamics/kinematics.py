"""Kinematics of the 3-RPRS: IK (eqs. 3-5), inverse Jacobian (eq. 8), reach limits, FK.

The IK is written once over a tiny backend shim, so the same formulas give
vectorised numpy arrays and CasADi expressions. The numpy Jacobian is derived
by hand (matrix form of eq. 2) and tested against finite differences and
against CasADi's automatic one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import casadi as ca
import numpy as np

from .params import Geometry, ReachLimits

_NP = SimpleNamespace(cos=np.cos, sin=np.sin, atan2=np.arctan2, sqrt=np.sqrt)
_CA = SimpleNamespace(cos=ca.cos, sin=ca.sin, atan2=ca.atan2, sqrt=ca.sqrt)

LIMIT_NAMES = ("elevation", "clearance", "stroke", "singularity")


def _ops(x):
    return _CA if isinstance(x, (ca.SX, ca.MX, ca.DM)) else _NP


def rotation_entries(alpha, beta, gamma):
    """Eq. 2, R = Rz(alpha) Ry(beta) Rx(gamma), as a 3x3 nested list of entries."""
    o = _ops(alpha)
    ca_, sa = o.cos(alpha), o.sin(alpha)
    cb, sb = o.cos(beta), o.sin(beta)
    cg, sg = o.cos(gamma), o.sin(gamma)
    return [
        [ca_ * cb, ca_ * sb * sg - sa * cg, ca_ * sb * cg + sa * sg],
        [sa * cb, sa * sb * sg + ca_ * cg, sa * sb * cg - ca_ * sg],
        [-sb, cb * sg, cb * cg],
    ]


def rotation_sx(alpha, beta, gamma) -> ca.SX:
    """Eq. 2 as a CasADi 3 x 3 matrix of expressions."""
    R = ca.SX(3, 3)
    for i, row in enumerate(rotation_entries(alpha, beta, gamma)):
        for j, e in enumerate(row):
            R[i, j] = e
    return R


def omega_body(R, x, xdot):
    """Body angular velocity (R^T R_dot)^vee of a rotation R(x) moving with rate xdot."""
    W = R.T @ ca.jtimes(R, x, xdot)
    return ca.vertcat(W[2, 1], W[0, 2], W[1, 0])


def joint_points(mu, geom: Geometry):
    """Spherical joints C_i = R C_i^P + P (eq. 3).

    Parameters
    ----------
    mu : sequence of six entries (numpy arrays that broadcast, or CasADi scalars)
        Pose [Px, Py, Pz, alpha, beta, gamma], m and rad.

    Returns
    -------
    list of three (Cx, Cy, Cz) tuples, one a leg.
    """
    px, py, pz, a, b, c = (mu[k] for k in range(6))
    R = rotation_entries(a, b, c)
    points = []
    for cx, cy, _ in geom.attachments:
        points.append(tuple(R[j][0] * cx + R[j][1] * cy + p for j, p in enumerate((px, py, pz))))
    return points


def leg_coordinates(mu, geom: Geometry):
    """Per-leg theta, rho, h = C_z - delta for every leg (the parts eqs. 4-5 are built of)."""
    o = _ops(mu[0])
    out = []
    for cx, cy, cz in joint_points(mu, geom):
        out.append((o.atan2(cy, cx), o.sqrt(cx * cx + cy * cy), cz - geom.delta))
    return out


def ik_expr(mu, geom: Geometry):
    """IK as CasADi-friendly expressions: q = [theta_1..3, d_1..3] (eqs. 4-5)."""
    o = _ops(mu[0])
    legs = leg_coordinates(mu, geom)
    thetas = [theta for theta, _, _ in legs]
    ds = [o.sqrt(geom.l**2 - h * h) + rho for _, rho, h in legs]
    return thetas + ds


# ----------------------------------------------------------------------------- numpy, vectorised


@dataclass(frozen=True)
class IKSolution:
    """IK of many poses at once; leading shape ``(...)`` of the poses, legs last.

    Attributes
    ----------
    q : (..., 6) joints [theta_1..3 (rad), d_1..3 (m)]
    theta, d, rho, phi, h : (..., 3) arm angle (rad), stroke (m), axis distance (m),
        link elevation (rad) and height C_z - delta (m) of each leg
    defined : (..., 3) bool, False where |h| > l and the link cannot reach
    """

    q: np.ndarray
    theta: np.ndarray
    d: np.ndarray
    rho: np.ndarray
    phi: np.ndarray
    h: np.ndarray
    defined: np.ndarray


def _as_poses(mu) -> np.ndarray:
    mu = np.asarray(mu, dtype=float)
    if mu.shape[-1:] != (6,):
        raise ValueError(f"a pose has six entries [Px, Py, Pz, alpha, beta, gamma]; got shape {mu.shape}")
    return mu


def ik(mu, geom: Geometry) -> IKSolution:
    """Inverse kinematics of one pose or many, shape (..., 6) -> IKSolution."""
    mu = _as_poses(mu)
    legs = leg_coordinates(np.moveaxis(mu, -1, 0), geom)
    theta = np.stack([t for t, _, _ in legs], axis=-1)
    rho = np.stack([r for _, r, _ in legs], axis=-1)
    h = np.stack([z for _, _, z in legs], axis=-1)
    l = geom.l
    defined = np.abs(h) <= l
    w = np.sqrt(np.maximum(l * l - h * h, 0.0))
    d = w + rho
    phi = np.arcsin(np.clip(h / l, -1.0, 1.0))
    return IKSolution(np.concatenate([theta, d], axis=-1), theta, d, rho, phi, h, defined)


def _rotation_and_derivatives(angles: np.ndarray):
    """R = Rz Ry Rx and its partials wrt (alpha, beta, gamma), each (..., 3, 3)."""
    a, b, c = np.moveaxis(angles, -1, 0)

    def rz(t, d=False):
        ct, st = np.cos(t), np.sin(t)
        z, o = np.zeros_like(t), np.ones_like(t)
        if d:
            return np.stack([np.stack([-st, -ct, z], -1), np.stack([ct, -st, z], -1), np.stack([z, z, z], -1)], -2)
        return np.stack([np.stack([ct, -st, z], -1), np.stack([st, ct, z], -1), np.stack([z, z, o], -1)], -2)

    def ry(t, d=False):
        ct, st = np.cos(t), np.sin(t)
        z, o = np.zeros_like(t), np.ones_like(t)
        if d:
            return np.stack([np.stack([-st, z, ct], -1), np.stack([z, z, z], -1), np.stack([-ct, z, -st], -1)], -2)
        return np.stack([np.stack([ct, z, st], -1), np.stack([z, o, z], -1), np.stack([-st, z, ct], -1)], -2)

    def rx(t, d=False):
        ct, st = np.cos(t), np.sin(t)
        z, o = np.zeros_like(t), np.ones_like(t)
        if d:
            return np.stack([np.stack([z, z, z], -1), np.stack([z, -st, -ct], -1), np.stack([z, ct, -st], -1)], -2)
        return np.stack([np.stack([o, z, z], -1), np.stack([z, ct, -st], -1), np.stack([z, st, ct], -1)], -2)

    Rz, Ry, Rx = rz(a), ry(b), rx(c)
    R = Rz @ Ry @ Rx
    dR = (rz(a, True) @ Ry @ Rx, Rz @ ry(b, True) @ Rx, Rz @ Ry @ rx(c, True))
    return R, dR


def rotation(angles) -> np.ndarray:
    """Rotation matrices of eq. 2 for angles (..., 3) -> (..., 3, 3)."""
    return _rotation_and_derivatives(np.asarray(angles, dtype=float))[0]


def jacobian(mu, geom: Geometry, lean=(1, 1, 1)) -> np.ndarray:
    """Inverse Jacobian J = dq/dmu (eq. 8), shape (..., 6, 6).

    ``lean`` picks the branch d_i = rho_i + lean_i * w_i; +1 (inward) is the IK of eq. 5.
    At rho_i = 0 or |h_i| = l the entries are infinite; callers guard with the reach limits.
    """
    mu = _as_poses(mu)
    J = jacobian_designs(mu.reshape(-1, 6), [geom.r], [geom.l], geom.delta, geom.psi, lean)[0]
    return J.reshape(mu.shape[:-1] + (6, 6))


def jacobian_designs(mu, r, l, delta=0.0, psi=(0.0, 2 * math.pi / 3, 4 * math.pi / 3), lean=(1, 1, 1)):
    """J of many designs at many poses: r, l of shape (pop,), mu (npts, 6) -> (pop, npts, 6, 6).

    Each row is the gradient g of theta_i or d_i in C_i times dC_i/dmu = [I | dR/da c_i | ...].
    The attachments are r u_i, so dR/dangle c_i = r (dR/dangle u_i): the pose-only parts are
    formed once for all designs, and no (..., 3, 3, 6) intermediate is needed.
    """
    mu = _as_poses(mu)
    r = np.asarray(r, dtype=float)[:, None, None]
    l = np.asarray(l, dtype=float)[:, None, None]
    unit = np.stack([np.cos(psi), np.sin(psi), np.zeros(3)], axis=1)
    R, dR = _rotation_and_derivatives(mu[:, 3:])
    o = unit @ np.swapaxes(R, -1, -2)  # R u_i, (npts, 3 legs, 3)
    v = [unit @ np.swapaxes(dr, -1, -2) for dr in dR]  # dR u_i, each (npts, 3 legs, 3)
    cx = mu[None, :, None, 0] + r * o[None, ..., 0]
    cy = mu[None, :, None, 1] + r * o[None, ..., 1]
    h = mu[None, :, None, 2] + r * o[None, ..., 2] - delta
    rho2 = cx * cx + cy * cy
    rho = np.sqrt(rho2)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.sqrt(np.maximum(l * l - h * h, 0.0))
        grads = ((-cy / rho2, cx / rho2, 0.0), (cx / rho, cy / rho, -np.asarray(lean, dtype=float) * h / w))
    J = np.empty(cx.shape[:2] + (6, 6))
    for block, (gx, gy, gz) in enumerate(grads):
        rows = slice(3 * block, 3 * block + 3)
        J[..., rows, 0], J[..., rows, 1], J[..., rows, 2] = gx, gy, gz
        for k, vk in enumerate(v):
            J[..., rows, 3 + k] = r * (gx * vk[..., 0] + gy * vk[..., 1] + gz * vk[..., 2])
    return J


def ik_points(mu, geom: Geometry) -> np.ndarray:
    """Spherical joint positions C_i, shape (..., 3 legs, 3), m."""
    mu = _as_poses(mu)
    pts = joint_points(np.moveaxis(mu, -1, 0), geom)
    return np.stack([np.stack(p, axis=-1) for p in pts], axis=-2)


def home(pz) -> np.ndarray:
    """mu_home = (0, 0, Pz, 0, 0, 0) for each height given, shape (..., 6)."""
    pz = np.asarray(pz, dtype=float)
    out = np.zeros(pz.shape + (6,))
    out[..., 2] = pz
    return out


def singularity_measure(mu, geom: Geometry) -> np.ndarray:
    """s(mu) = det J(mu) / det J(mu_home) with mu_home at the same height (SPEC section 1).

    s = 1 at home, 0 at a forward singularity, negative beyond it.
    """
    mu = _as_poses(mu)
    with np.errstate(divide="ignore", invalid="ignore"):
        num = np.linalg.det(jacobian(mu, geom))
        den = np.linalg.det(jacobian(home(mu[..., 2]), geom))
        s = num / den
    return s


# ----------------------------------------------------------------------------- reach limits


@dataclass(frozen=True)
class Violation:
    """One broken limit: which leg (None for the whole platform), which limit, value and bound."""

    leg: int | None
    limit: str
    quantity: str
    value: float
    bound: float
    unit: str

    def __str__(self) -> str:
        where = f"leg {self.leg}" if self.leg is not None else "platform"
        side = "below" if self.kind == "min" else "above"
        return (
            f"{where}: {self.limit} limit broken, {self.quantity} = {_fmt(self.value, self.unit)} "
            f"is {side} its bound {_fmt(self.bound, self.unit)}"
        )

    @property
    def kind(self) -> str:
        return "min" if self.value < self.bound else "max"


def _fmt(value: float, unit: str) -> str:
    if unit == "deg":
        return f"{math.degrees(value):.4g} deg"
    return f"{value:.4g} {unit}".rstrip()


class ReachError(ValueError):
    """A pose breaks a reach limit; ``violations`` lists every one."""

    def __init__(self, violations: list[Violation], pose=None):
        self.violations = violations
        self.pose = None if pose is None else np.asarray(pose, dtype=float)
        first = violations[0]
        self.leg, self.limit, self.value, self.bound = first.leg, first.limit, first.value, first.bound
        super().__init__("unreachable pose: " + "; ".join(str(v) for v in violations))


def margins(mu, geom: Geometry, limits: ReachLimits = ReachLimits()) -> dict[str, np.ndarray]:
    """Margins to every reach limit, positive when met, for poses (..., 6).

    Returns a dict with per-leg arrays (..., 3): ``elevation_min`` (phi - phi_min, rad),
    ``elevation_max`` (phi_max - phi, rad), ``clearance`` (rho - rho_min, m),
    ``stroke_min`` (d, m), ``stroke_max`` (d_max - d, m); and per pose (...):
    ``singularity`` (s - s_min).
    """
    sol = ik(mu, geom)
    s = singularity_measure(mu, geom)
    return {
        "elevation_min": sol.phi - limits.phi_min,
        "elevation_max": limits.phi_max - sol.phi,
        "clearance": sol.rho - limits.rho_min,
        "stroke_min": sol.d,
        "stroke_max": geom.d_max - sol.d,
        "singularity": np.where(np.isfinite(s), s, -np.inf) - limits.s_min,
    }


def worst_margin(m: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Collapse margins to one per limit of LIMIT_NAMES, min over legs and sides, shape (...)."""
    return {
        "elevation": np.minimum(m["elevation_min"], m["elevation_max"]).min(axis=-1),
        "clearance": m["clearance"].min(axis=-1),
        "stroke": np.minimum(m["stroke_min"], m["stroke_max"]).min(axis=-1),
        "singularity": m["singularity"],
    }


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
    sol = ik(mu, geom)
    m = margins(mu, geom, limits)
    s = float(m["singularity"] + limits.s_min)
    v: list[Violation] = []
    for i in range(3):
        leg = i + 1
        if not sol.defined[i]:
            v.append(Violation(leg, "link reach", "|C_z - delta|", abs(float(sol.h[i])), geom.l, "m"))
        if m["elevation_min"][i] < 0:
            v.append(Violation(leg, "elevation", "phi", float(sol.phi[i]), limits.phi_min, "deg"))
        if m["elevation_max"][i] < 0:
            v.append(Violation(leg, "elevation", "phi", float(sol.phi[i]), limits.phi_max, "deg"))
        if m["clearance"][i] < 0:
            v.append(Violation(leg, "axis clearance", "rho", float(sol.rho[i]), limits.rho_min, "m"))
        if m["stroke_min"][i] < 0:
            v.append(Violation(leg, "stroke", "d", float(sol.d[i]), 0.0, "m"))
        if m["stroke_max"][i] < 0:
            v.append(Violation(leg, "stroke", "d", float(sol.d[i]), geom.d_max, "m"))
    if m["singularity"] < 0:
        v.append(Violation(None, "forward singularity", "s", s, limits.s_min, ""))
    return PoseReport(mu, sol.q, sol.phi, sol.rho, s, {k: np.asarray(a) for k, a in m.items()}, v)


def require_reachable(mu, geom: Geometry, limits: ReachLimits = ReachLimits()) -> PoseReport:
    """As check_pose, but raise ReachError naming leg, limit, value and bound when unreachable."""
    report = check_pose(mu, geom, limits)
    if report.violations:
        raise ReachError(report.violations, mu)
    return report


# ----------------------------------------------------------------------------- forward kinematics


@dataclass(frozen=True)
class AssemblyMode:
    """Which of the assembly modes a pose is in, for given joints.

    Attributes
    ----------
    lean : per leg, +1 when the link leans inward (d_i > rho_i, eq. 5), -1 outward
    elevation : per leg, +1 when the spherical joint is above the revolute joint, -1 below
    det_sign : sign of det J at the pose
    working_side : True when s(mu) > 0, on the same side of the forward singularity as mu_home
    upright : True when the platform's z axis points up (R_33 > 0)
    """

    lean: tuple[int, int, int]
    elevation: tuple[int, int, int]
    det_sign: int
    working_side: bool
    upright: bool

    @property
    def working(self) -> bool:
        """The mode the machine is built to run in: inward, above, upright, on the home side."""
        return self.lean == (1, 1, 1) and self.elevation == (1, 1, 1) and self.working_side and self.upright

    def as_dict(self) -> dict:
        return {"lean": list(self.lean), "elevation": list(self.elevation), "det_sign": self.det_sign,
                "working_side": self.working_side, "upright": self.upright, "working": self.working}


@dataclass(frozen=True)
class FKSolution:
    pose: np.ndarray
    mode: AssemblyMode
    residual: float
    iterations: int
    start: np.ndarray


class FKError(ValueError):
    """Forward kinematics failed: q out of range, no convergence, or not in the asked mode."""


def _signs(x) -> tuple[int, int, int]:
    return tuple(int(v) for v in np.where(np.asarray(x) >= 0, 1, -1))


def assembly_mode(mu, q, geom: Geometry) -> AssemblyMode:
    """The assembly mode of pose mu for joints q: lean from d - rho, elevation from h."""
    sol = ik(mu, geom)
    d = np.asarray(q, dtype=float)[3:]
    s = float(singularity_measure(mu, geom))
    det = float(np.linalg.det(jacobian(mu, geom)))
    upright = bool(rotation(np.asarray(mu, dtype=float)[3:])[2, 2] > 0)
    return AssemblyMode(_signs(d - sol.rho), _signs(sol.h), int(np.sign(det)) or 1, s > 0, upright)


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _branch_joints(mu, geom, lean):
    """Joints of pose mu on the branch d_i = rho_i + lean_i * w_i (lean +1 is eq. 5)."""
    sol = ik(mu, geom)
    w = np.sqrt(np.maximum(geom.l**2 - sol.h**2, 0.0))
    return np.concatenate([sol.theta, sol.rho + np.asarray(lean) * w])


def _residual(mu, q, geom, lean):
    f = _branch_joints(mu, geom, lean) - q
    f[:3] = _wrap(f[:3])
    return f


def _newton(mu, q, geom, lean, tol, max_iter):
    """Newton with backtracking on ||F||, for polishing; returns (mu, ||F||, iterations)."""
    f = _residual(mu, q, geom, lean)
    norm = np.linalg.norm(f)
    for it in range(max_iter):
        if norm < tol:
            return mu, norm, it
        J = jacobian(mu, geom, lean)
        if not np.all(np.isfinite(J)):
            return mu, norm, it
        step = np.linalg.lstsq(J, -f, rcond=None)[0]
        lam = 1.0
        while lam > 1e-6:
            trial = mu + lam * step
            ft = _residual(trial, q, geom, lean)
            nt = np.linalg.norm(ft)
            if np.isfinite(nt) and nt < norm:
                mu, f, norm = trial, ft, nt
                break
            lam *= 0.5
        else:
            return mu, norm, it
    return mu, norm, max_iter


def _canonical_angles(angles) -> np.ndarray:
    """The same rotation with |beta| <= pi/2 and every angle in [-pi, pi)."""
    a, b, c = _wrap(angles)
    if abs(b) > np.pi / 2:
        a, b, c = a + np.pi, np.pi - b, c + np.pi
    return _wrap(np.array([a, b, c]))


def _angles_from_rotation(R: np.ndarray) -> np.ndarray:
    """Inverse of eq. 2 on the branch |beta| <= pi/2."""
    beta = -np.arcsin(np.clip(R[2, 0], -1.0, 1.0))
    return np.array([np.arctan2(R[1, 0], R[0, 0]), beta, np.arctan2(R[2, 1], R[2, 2])])


def _pose_from_points(C: np.ndarray, geom: Geometry) -> np.ndarray:
    """Rigid fit (Kabsch) of the platform attachments onto joint points C (3 legs, 3)."""
    cp = geom.attachments
    a0, c0 = cp.mean(axis=0), C.mean(axis=0)
    H = (cp - a0).T @ (C - c0)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return np.concatenate([c0 - R @ a0, _angles_from_rotation(R)])


def _leg_points(phi, theta, d, geom):
    """C_i(phi_i) on leg i's circle: the link turned by phi in the arm's vertical plane."""
    rho = d - geom.l * np.cos(phi)
    return np.stack([rho * np.cos(theta), rho * np.sin(theta), geom.delta + geom.l * np.sin(phi)], axis=-1)


def _partner_angles(phi_i, i, j, q, geom, side):
    """phi_j with |C_i(phi_i) - C_j(phi_j)| = |c_i - c_j|: A cos phi_j + B sin phi_j = K."""
    l, th, d = geom.l, q[:3], q[3:]
    cp = geom.attachments
    L2 = float(np.sum((cp[i] - cp[j]) ** 2))
    a_i = d[i] - l * np.cos(phi_i)
    s_i = np.sin(phi_i)
    cd = np.cos(th[i] - th[j])
    A = 2 * l * (a_i * cd - d[j])
    B = -2 * l * l * s_i
    K = L2 - a_i**2 - d[j] ** 2 - l * l + 2 * a_i * d[j] * cd - l * l * s_i**2
    n = np.hypot(A, B)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = K / n
    ok = np.abs(c) <= 1.0
    return np.arctan2(B, A) + side * np.arccos(np.clip(c, -1.0, 1.0)), ok


def _univariate_roots(q, geom, pivot=0, n_grid=721):
    """All (phi_1, phi_2, phi_3) closing the platform triangle: the FK univariate of Nag et al.

    For each link angle phi_1, legs 2 and 3 follow in closed form on one of two branches
    each; the leftover distance |C_2 - C_3| must match. A branch ends where its closed form
    stops having a solution, and roots often sit right at such an end (the two branches
    meet there), so cells that straddle an end are searched up to the end as well.
    """
    from scipy.optimize import brentq

    i1, i2, i3 = pivot, (pivot + 1) % 3, (pivot + 2) % 3
    cp = geom.attachments
    L23 = float(np.sum((cp[i2] - cp[i3]) ** 2))
    th, d = q[:3], q[3:]

    def residual(phi1, s2, s3):
        phi2, ok2 = _partner_angles(phi1, i1, i2, q, geom, s2)
        phi3, ok3 = _partner_angles(phi1, i1, i3, q, geom, s3)
        C2 = _leg_points(phi2, th[i2], d[i2], geom)
        C3 = _leg_points(phi3, th[i3], d[i3], geom)
        return np.sum((C2 - C3) ** 2, axis=-1) - L23, ok2 & ok3, phi2, phi3

    grid = np.linspace(-np.pi, np.pi, n_grid)
    ok = residual(grid, 1, 1)[1]  # where the closed forms exist, whatever the branch
    # Branch ends, all at once: bisect each cell where validity flips down to 1e-16 rad.
    edge = np.flatnonzero(ok[:-1] ^ ok[1:])
    good = np.where(ok[edge], grid[edge], grid[edge + 1])
    bad = np.where(ok[edge], grid[edge + 1], grid[edge])
    for _ in range(56):
        mid = 0.5 * (good + bad)
        m_ok = residual(mid, 1, 1)[1]
        good, bad = np.where(m_ok, mid, good), np.where(m_ok, bad, mid)
    # Near an end e the residual goes like sqrt(e - phi_1): sample it on
    # phi_1 = e - (e - a) t^2, where it is smooth in t and two close roots part.
    t2 = np.linspace(0.0, 1.0, 65) ** 2
    edge_samples = good[:, None] - (good - grid[np.where(ok[edge], edge, edge + 1)])[:, None] * t2
    roots = []
    for s2 in (-1, 1):
        for s3 in (-1, 1):
            f = lambda x: float(residual(np.array(x), s2, s3)[0])  # noqa: E731
            g = residual(grid, s2, s3)[0]
            inner = ok[:-1] & ok[1:] & (np.sign(g[:-1]) != np.sign(g[1:]))
            brackets = [(grid[k], grid[k + 1]) for k in np.flatnonzero(inner)]
            gs = residual(edge_samples, s2, s3)[0]
            for e, j in zip(*np.nonzero(np.sign(gs[:, :-1]) != np.sign(gs[:, 1:]))):
                brackets.append(tuple(sorted((edge_samples[e, j], edge_samples[e, j + 1]))))
            for lo, hi in brackets:
                x = brentq(f, lo, hi, xtol=1e-15, rtol=1e-15)
                _, _, p2, p3 = residual(np.array(x), s2, s3)
                phis = np.empty(3)
                phis[[i1, i2, i3]] = x, float(p2), float(p3)
                roots.append(phis)
    return roots


def fk_all(q, geom: Geometry, tol: float = 1e-13) -> list[FKSolution]:
    """Every assembly mode for joints q: all poses mu with the joints q, polished to tol.

    Each link may lean in or out and sit above or below its revolute joint; the
    platform may be upright or flipped. Solutions are found from the univariate
    closure equation in the first link's angle, then polished by Newton on IK(mu) = q.
    """
    q = _check_joints(q, geom)
    out: list[FKSolution] = []
    # A root pressed against a branch end for one pivot leg is well inside for another.
    for phis in (p for pivot in range(3) for p in _univariate_roots(q, geom, pivot)):
        C = np.stack([_leg_points(p, q[i], q[3 + i], geom) for i, p in enumerate(phis)])
        mu0 = _pose_from_points(C, geom)
        lean = tuple(int(v) for v in np.where(np.cos(phis) >= 0, 1, -1))
        mu, norm, iters = _newton(mu0, q, geom, lean, tol, 20)
        if not norm < max(tol, 1e-11):
            continue
        mu = np.concatenate([mu[:3], _canonical_angles(mu[3:])])
        if any(np.abs(mu - s.pose).max() < 1e-7 for s in out):
            continue
        out.append(FKSolution(mu, assembly_mode(mu, q, geom), float(norm), iters, mu0))
    return out


def _check_joints(q, geom):
    q = np.asarray(q, dtype=float)
    if q.shape != (6,) or not np.all(np.isfinite(q)):
        raise FKError(f"joints must be six finite numbers [th1 th2 th3 d1 d2 d3], got {np.ravel(q).tolist()}")
    for i, d in enumerate(q[3:]):
        if not 0.0 <= d <= geom.d_max:
            raise FKError(f"leg {i + 1}: stroke d = {d:.4g} m is outside [0, d_max = {geom.d_max:.4g} m]")
    return q


def fk(q, geom: Geometry, start=None, mode: str = "working") -> FKSolution:
    """Forward kinematics: the pose mu with IK(mu) = q.

    Parameters
    ----------
    q : (6,) joints [theta_1..3 (rad), d_1..3 (m)]
    start : (6,) pose, optional; among the admissible solutions the nearest to it is returned
    mode : ``"working"`` (default) admits only the working mode: every link leaning
        inward and above its revolute joint, the platform upright, and s(mu) > 0, on the
        same side of the forward singularity as mu_home. ``"any"`` admits every mode.

    Raises
    ------
    FKError
        When q is not finite or outside the strokes, or no solution in the asked mode exists.
    """
    if mode not in ("working", "any"):
        raise ValueError(f"mode must be 'working' or 'any', got {mode!r}")
    q = _check_joints(q, geom)
    solutions = fk_all(q, geom)
    admissible = [s for s in solutions if mode == "any" or s.mode.working]
    if not admissible:
        if solutions:
            seen = "; ".join(str(s.mode.as_dict()) for s in solutions)
            raise FKError(f"no {mode}-mode solution for q = {np.round(q, 6).tolist()}; "
                          f"found {len(solutions)} in other modes: {seen}")
        raise FKError(f"no pose has the joints q = {np.round(q, 6).tolist()} (the legs cannot close the platform)")
    ref = _home_start(q, geom) if start is None else np.asarray(start, dtype=float)
    # Distance in metres: an angle counts as the arc it moves a spherical joint through.
    dist = [np.linalg.norm(np.r_[s.pose[:3] - ref[:3], geom.r * _wrap(s.pose[3:] - ref[3:])]) for s in admissible]
    return admissible[int(np.argmin(dist))]


def _home_start(q, geom: Geometry) -> np.ndarray:
    """A zero-tilt pose whose strokes and yaw resemble q: rho_i = r at the centre."""
    w = np.clip(q[3:] - geom.r, 0.05 * geom.l, 0.95 * geom.l)
    z = geom.delta + float(np.mean(np.sqrt(geom.l**2 - w**2)))
    yaw = float(np.angle(np.mean(np.exp(1j * (q[:3] - np.asarray(geom.psi))))))
    return np.array([0.0, 0.0, z, yaw, 0.0, 0.0])
