"""Forward kinematics of the 3-RPRS: every assembly mode for given joints, and whole joint logs.

``fk_all`` finds every pose mu with IK(mu) = q from the closure univariate of Nag et al.:
leg i's spherical joint sweeps a circle of radius l in its arm's vertical plane (link angle
phi_i); for a pivot leg's phi_i the two partner angles follow in closed form, on one of two
branches each, and the distance left between the partners' joints must match the platform's.
The search is vectorised over the three pivot legs and the four branches at once: the
residual is sampled on every interval where the closed forms exist, its sign changes are
refined together by regula falsi, and the candidates are polished together by Newton on
IK(mu) = q and labelled with their assembly mode.

``fk_track`` follows a joint log by Newton continuation: a sequential predictor on a coarse,
adaptive subsample, then one batched Newton (chord) solve over every sample in between,
from cubic Hermite starts. Wherever the branch is ambiguous (near the forward singularity, or when
Newton does not converge) it goes sample by sample and, closest to the singularity, asks
``fk_all`` for every mode and keeps the one nearest the predicted pose.

``fk`` picks one mode of ``fk_all``: the working one, or the one nearest a start pose.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any, cast

import numpy as np

from .kinematics import MATH as _MATH
from .kinematics import NUMPY as _NUMPY
from .kinematics import _assemble, _batch, home_det_constant, leg_kernel, s_of_det
from .params import Geometry

# Newton polishes to TOL (max |IK(mu) - q|, rad or m) and accepts a pose at TOL_OK.
TOL, TOL_OK = 1e-13, 1e-10
# fk_all samples the univariate at most this far apart in the link angle (rad), mid-interval.
GRID_STEP = math.radians(0.5)
# fk_all looks for a near-singular pose's twins (|s| < S_TWIN) this far along J's null direction.
S_TWIN = 1e-2
_TWIN_STEPS = np.array([-3e-3, -1e-3, -3e-4, -1e-4, 1e-4, 3e-4, 1e-3, 3e-3])
# fk_track: the batched solve is trusted where |s| >= S_BATCH; closer to the singularity the
# log is followed sample by sample, and where |s| < S_FULL every mode is searched (fk_all).
# Two modes merge at s = 0, a distance of order |s| / |grad s| apart (about 1e-4 m at
# s = 2e-3 on paper-W3), while a 1 kHz predictor is off by about 1e-9 m.
S_BATCH, S_FULL = 0.02, 2e-3
# fk_track: coarse strides, in samples, and the Newton correction (m, angles as the arc of a
# spherical joint) that a stride aims at and that a step may not exceed.
K_MIN, K_START, K_MAX, BLOCK = 4, 8, 256, 8192
E_TARGET, E_MAX = 5e-4, 2e-3
SEQ_MIN = 8  # samples followed one by one before a coarse stride is tried again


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
        return {
            "lean": list(self.lean),
            "elevation": list(self.elevation),
            "det_sign": self.det_sign,
            "working_side": self.working_side,
            "upright": self.upright,
            "working": self.working,
        }


@dataclass(frozen=True)
class FKSolution:
    """One pose with IK(pose) = q.

    Attributes
    ----------
    pose : (6,) [Px, Py, Pz (m), alpha, beta, gamma (rad)], |beta| <= pi/2, angles in [-pi, pi)
    mode : its assembly mode
    residual : max |IK(pose) - q| on its branch (rad or m)
    iterations : Newton iterations of the polish
    start : (6,) the pose Newton started from (the rigid fit of a closure of the univariate)
    """

    pose: np.ndarray
    mode: AssemblyMode
    residual: float
    iterations: int
    start: np.ndarray


class FKError(ValueError):
    """Forward kinematics failed: q out of range, no convergence, or not in the asked mode."""


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


# ----------------------------------------------------------------------------- residual and Jacobian


def _core(mu, q, lean, geom: Geometry, o, jac: bool):
    """IK(mu) - q on the branch d_i = rho_i + lean_i w_i, its Jacobian, and each leg's rho, h and w^2.

    ``kinematics.leg_kernel`` (the one text of that algebra) on floats or arrays; theta
    residuals are wrapped to [-pi, pi). Returns F (6), J (6 rows of 6, or None), rho, h, w^2
    (3 each) and R_33.
    """
    theta, rho, h, w2, J, r33 = leg_kernel(mu, geom.r, geom.l, geom.delta, geom.psi, o, jac, lean)
    F: list[Any] = [None] * 6
    for i in range(3):
        F[i] = (theta[i] - q[i] + math.pi) % (2 * math.pi) - math.pi
        F[3 + i] = rho[i] + lean[i] * o.sqrt(o.pos(w2[i])) - q[3 + i]
    return F, J, rho, h, w2, r33


def _eval1(mu, q, lean, geom: Geometry, jac: bool = True):
    """``_core`` on one pose of Python floats; None where the IK is undefined (|h| >= l or rho = 0)."""
    try:
        out = _core(mu, q, lean, geom, _MATH, jac)
    except ZeroDivisionError:
        return None
    if min(out[4]) <= 0.0:
        return None
    return out


@dataclass(frozen=True)
class _Batch:
    """``_core`` on n poses: F (n, 6), J (n, 6, 6) or None, rho and h (n, 3), R_33 (n,), defined (n,)."""

    F: np.ndarray
    J: np.ndarray | None
    rho: np.ndarray
    h: np.ndarray
    r33: np.ndarray
    defined: np.ndarray

    @property
    def norm(self) -> np.ndarray:
        """max |F| a pose; inf where the IK is undefined."""
        return np.where(self.defined, np.abs(self.F).max(axis=-1), np.inf)


def _evaln(mu: np.ndarray, q: np.ndarray, lean, geom: Geometry, jac: bool = True) -> _Batch:
    """``_core`` on poses mu (n, 6) for joints q (6,) or (n, 6) and lean (3,) or (n, 3)."""
    lean = np.asarray(lean, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        F, J, rho, h, w2, r33 = _core(mu.T, np.asarray(q, dtype=float).T, lean.T, geom, _NUMPY, jac)
        n = mu.shape[0]
        Fa = np.empty((n, 6))
        for k in range(6):
            Fa[:, k] = F[k]
        Ja = _assemble(J, (n,)) if jac else None
    rho, h, w2 = np.stack(rho, axis=-1), np.stack(h, axis=-1), np.stack(w2, axis=-1)
    defined = cast(np.ndarray, (w2 > 0).all(axis=-1) & (rho > 0).all(axis=-1) & np.isfinite(Fa).all(axis=-1))
    return _Batch(Fa, Ja, rho, h, np.asarray(r33) + np.zeros(n), defined)


def _solve(J: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Newton steps J^-1 F for stacks (n, 6, 6), (n, 6); least squares if one J is singular."""
    try:
        return np.linalg.solve(J, F[..., None])[..., 0]
    except np.linalg.LinAlgError:
        return (np.linalg.pinv(J) @ F[..., None])[..., 0]


def _solve1(J, F) -> list:
    try:
        return np.linalg.solve(J, F).tolist()
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(np.asarray(J, dtype=float), np.asarray(F, dtype=float), rcond=None)[0].tolist()


def _newton1(mu, q, lean, geom: Geometry, tol: float = TOL, max_iter: int = 12):
    """Newton with backtracking on max |F| for one pose.

    Returns
    -------
    mu (list of 6 floats), max |F| (inf where the IK is undefined at mu), iterations, J at mu (or None).
    """
    mu, q, lean = [float(x) for x in mu], [float(x) for x in q], [float(x) for x in lean]
    ev = _eval1(mu, q, lean, geom)
    if ev is None:
        return mu, math.inf, 0, None
    F, J = ev[0], ev[1]
    norm = max(abs(f) for f in F)
    for it in range(max_iter):
        if norm <= tol:
            return mu, norm, it, J
        step = _solve1(J, F)
        lam = 1.0
        while True:
            trial = [m - lam * s for m, s in zip(mu, step)]
            ev = _eval1(trial, q, lean, geom)
            nt = math.inf if ev is None else max(abs(f) for f in ev[0])
            if nt < norm:
                mu, F, J, norm = trial, ev[0], ev[1], nt
                break
            # At the rounding floor a full step no longer helps; far from it, backtrack.
            lam *= 0.5
            if norm < TOL_OK or lam < 1 / 64:
                return mu, norm, it, J
    return mu, norm, max_iter, J


def _newton(mu, q, geom, lean, tol, max_iter):
    """Newton with backtracking on max |F| from mu, on the branch lean: (mu (6,), max |F|, iterations)."""
    mu, norm, it, _ = _newton1(mu, q, lean, geom, tol, max_iter)
    return np.array(mu), norm, it


def _polish(
    mu: np.ndarray, q, lean: np.ndarray, geom: Geometry, tol: float, ev: _Batch | None = None, max_iter: int = 30
):
    """Newton with backtracking on max |F|, on many poses at once (n, 6), each on its branch lean (n, 3).

    Starts from exact roots of the univariate converge in a step or two; the backtracking is
    for the few between two modes about to merge, where J is nearly singular and a full step
    overshoots. ``ev`` is an evaluation at mu, if one is at hand.

    Returns
    -------
    poses (n, 6), max |F| (n,), iterations (n,), and the evaluation at the poses returned.
    """
    mu = mu.copy()
    ev = _evaln(mu, q, lean, geom) if ev is None else ev
    assert ev.J is not None  # evaluated with its Jacobian
    norm = ev.norm
    iters = np.zeros(len(mu), dtype=int)
    active = np.flatnonzero(norm > tol)
    for _ in range(max_iter):
        if not len(active):
            break
        step = _solve(ev.J[active], ev.F[active])
        lam = np.ones(len(active))
        moved = np.zeros(len(active), dtype=bool)
        for _ in range(6):  # step lengths 1, 1/2, ..., 1/32
            t = np.flatnonzero(~moved)
            trial = mu[active[t]] - lam[t, None] * step[t]
            et = _evaln(trial, q, lean[active[t]], geom)
            better = et.norm < norm[active[t]]
            u = active[t[better]]
            mu[u], norm[u] = trial[better], et.norm[better]
            for name in ("F", "J", "rho", "h", "r33", "defined"):
                getattr(ev, name)[u] = getattr(et, name)[better]
            iters[u] += 1
            moved[t[better]] = True
            lam[t[~better]] *= 0.5
            if moved.all():
                break
        # At the rounding floor no step helps any more: stop there.
        active = active[moved & (norm[active] > tol)]
    return mu, norm, iters, ev


# ----------------------------------------------------------------------------- assembly modes


@functools.lru_cache(maxsize=64)
def _home_det_constant(geom: Geometry) -> float:
    """det J(mu_home) / tan(phi)^3 of the design (``kinematics.home_det_constant``), once a design."""
    return float(home_det_constant(_batch(geom)[0])[0])


def _s_from_det(det, pz, geom: Geometry):
    """s = det J(mu) / det J(mu_home) at the pose's height (SPEC section 1): ``kinematics.s_of_det``."""
    return s_of_det(det, np.asarray(pz, dtype=float) - geom.delta, geom.l, _home_det_constant(geom))


# A mode packed in one integer, so that a whole log is compared at once.
_LEAN_BITS, _ELEV_BITS, _DET_BIT, _SIDE_BIT, _UP_BIT = (1, 2, 4), (8, 16, 32), 64, 128, 256


def _mode_codes(d, rho, h, det, s, r33) -> np.ndarray:
    """Assembly modes (see AssemblyMode) of n poses, packed: d, rho, h (n, 3); det, s, R_33 (n,)."""
    code = np.zeros(np.shape(det), dtype=np.int64)
    for i in range(3):
        code += np.where(d[..., i] - rho[..., i] >= 0, _LEAN_BITS[i], 0)
        code += np.where(h[..., i] >= 0, _ELEV_BITS[i], 0)
    code += np.where(det >= 0, _DET_BIT, 0) + np.where(s > 0, _SIDE_BIT, 0) + np.where(r33 > 0, _UP_BIT, 0)
    return code


def _mode_from_code(code: int) -> AssemblyMode:
    def sign(bit):
        return 1 if code & bit else -1

    return AssemblyMode(
        tuple(sign(b) for b in _LEAN_BITS),
        tuple(sign(b) for b in _ELEV_BITS),
        sign(_DET_BIT),
        bool(code & _SIDE_BIT),
        bool(code & _UP_BIT),
    )


def _lean_of(code: int) -> tuple[float, float, float]:
    a, b, c = (1.0 if code & bit else -1.0 for bit in _LEAN_BITS)
    return a, b, c


def _modes_n(mu: np.ndarray, q: np.ndarray, geom: Geometry, ev: _Batch | None = None, lean=None):
    """Mode codes and s of poses mu (n, 6) for joints q (6,) or (n, 6).

    ``ev`` is an evaluation at mu on the branches ``lean`` (n, 3) (default (1, 1, 1)); s takes
    J on the branch (1, 1, 1), evaluated afresh where another branch was.
    """
    if ev is None:
        ev = _evaln(mu, q, (1.0, 1.0, 1.0), geom)
    J = ev.J
    assert J is not None  # evaluated with its Jacobian
    if lean is not None and (lean != 1).any():
        other = np.flatnonzero((lean != 1).any(axis=1))
        J = J.copy()
        J[other] = _evaln(mu[other], q, (1.0, 1.0, 1.0), geom).J
    with np.errstate(invalid="ignore"):
        det = np.linalg.det(np.where(ev.defined[:, None, None], J, 0.0))
    s = np.where(ev.defined, _s_from_det(det, mu[:, 2], geom), -np.inf)
    d = np.broadcast_to(np.asarray(q, dtype=float), mu.shape)[:, 3:]
    return _mode_codes(d, ev.rho, ev.h, det, s, ev.r33), s


def _mode1(mu, q, geom: Geometry, J=None):
    """Mode code and s of one pose (floats); J, if given, is J at mu on the branch lean = (1, 1, 1)."""
    mu, q = [float(x) for x in mu], [float(x) for x in q]
    ev = _eval1(mu, q, (1.0, 1.0, 1.0), geom, jac=J is None)  # a J given is not computed again
    if ev is None:
        return -1, -math.inf
    det = float(np.linalg.det(np.asarray(ev[1] if J is None else J, dtype=float)))
    s = float(_s_from_det(det, mu[2], geom))
    code = _mode_codes(
        np.asarray(q[3:], dtype=float),
        np.asarray(ev[2]),
        np.asarray(ev[3]),
        np.float64(det),
        np.float64(s),
        np.float64(ev[5]),
    )
    return int(code), s


def assembly_mode(mu, q, geom: Geometry) -> AssemblyMode:
    """The assembly mode of pose mu for joints q: lean from d - rho, elevation from h."""
    mu = np.asarray(mu, dtype=float).reshape(1, 6)
    code, _ = _modes_n(mu, np.asarray(q, dtype=float), geom)
    return _mode_from_code(int(code[0]))


# ----------------------------------------------------------------------------- angles and rigid fits


def _canonical(angles: np.ndarray) -> np.ndarray:
    """The same rotations with |beta| <= pi/2 and every angle in [-pi, pi): angles (..., 3)."""
    a, b, c = np.moveaxis(_wrap(angles), -1, 0)
    flip = np.abs(b) > np.pi / 2
    a, b, c = np.where(flip, a + np.pi, a), np.where(flip, np.pi - b, b), np.where(flip, c + np.pi, c)
    return _wrap(np.stack([a, b, c], axis=-1))


def _poses_from_points(C: np.ndarray, geom: Geometry) -> np.ndarray:
    """Rigid fits (Kabsch) of the platform attachments onto joint points C (n, 3 legs, 3): poses (n, 6)."""
    cp = geom.attachments
    a0, c0 = cp.mean(axis=0), C.mean(axis=1)
    H = np.einsum("li,nlj->nij", cp - a0, C - c0[:, None, :])
    U, _, Vt = np.linalg.svd(H)
    V, Ut = np.swapaxes(Vt, -1, -2), np.swapaxes(U, -1, -2)
    D = np.ones((len(C), 3))
    D[:, 2] = np.sign(np.linalg.det(V @ Ut))
    R = (V * D[:, None, :]) @ Ut
    P = c0 - R @ a0
    # Eq. 2 inverted on the branch |beta| <= pi/2.
    angles = np.stack(
        [
            np.arctan2(R[:, 1, 0], R[:, 0, 0]),
            -np.arcsin(np.clip(R[:, 2, 0], -1.0, 1.0)),
            np.arctan2(R[:, 2, 1], R[:, 2, 2]),
        ],
        axis=-1,
    )
    return np.concatenate([P, angles], axis=-1)


def _distance(mu: np.ndarray, ref: np.ndarray, geom: Geometry) -> np.ndarray:
    """Pose distances (m): an angle counts as the arc it moves a spherical joint through."""
    d = mu - ref
    d[..., 3:] = geom.r * _wrap(d[..., 3:])
    return np.sqrt(np.sum(d * d, axis=-1))


# ----------------------------------------------------------------------------- the closure univariate

_PIVOT_LEGS = np.array([[0, 1, 2], [1, 2, 0], [2, 0, 1]])  # pivot leg, then its two partners
_PIVOT_SLOTS = np.argsort(_PIVOT_LEGS, axis=1)  # the slot of legs 1, 2, 3 for each pivot


@dataclass(frozen=True)
class _Closure:
    """Coefficients of the closure univariate for joints q, per pivot (axis 0) and partner (axis 1).

    With c, s = cos, sin of the pivot's link angle, partner m's angle phi_m obeys
    A cos phi_m + B sin phi_m = K, with A = A0 + A1 c, B = -2 l^2 s and K = K0 + K1 c.
    """

    A0: np.ndarray
    A1: np.ndarray
    K0: np.ndarray
    K1: np.ndarray
    d: np.ndarray  # (3, 2) partners' strokes, m
    cos_jk: np.ndarray  # (3,) cos(theta_j - theta_k)
    L2_jk: np.ndarray  # (3,) |c_j - c_k|^2 on the platform, m^2
    l: float

    @staticmethod
    def of(q: np.ndarray, geom: Geometry) -> _Closure:
        l, th, d = geom.l, q[:3], q[3:]
        cp = geom.attachments
        i, m = _PIVOT_LEGS[:, :1], _PIVOT_LEGS[:, 1:]
        cd = np.cos(th[i] - th[m])
        L2 = np.sum((cp[i] - cp[m]) ** 2, axis=-1)
        A0, A1 = 2 * l * (d[i] * cd - d[m]), -2 * l * l * cd
        K0 = L2 - d[i] ** 2 - d[m] ** 2 - 2 * l * l + 2 * d[i] * d[m] * cd
        K1 = 2 * l * (d[i] - d[m] * cd)
        j, k = _PIVOT_LEGS[:, 1], _PIVOT_LEGS[:, 2]
        return _Closure(A0, A1, K0, K1, d[m], np.cos(th[j] - th[k]), np.sum((cp[j] - cp[k]) ** 2, axis=-1), l)

    def c_intervals(self, p: int) -> list[tuple[float, float]]:
        """Where both partners' closed forms exist, as intervals of c = cos phi_p in [-1, 1].

        Partner m exists where A^2 + B^2 >= K^2, a quadratic in c alone (s^2 = 1 - c^2).
        """
        l4 = 4 * self.l**4
        quads, cuts = [], {-1.0, 1.0}
        for m in range(2):
            A0, A1, K0, K1 = self.A0[p, m], self.A1[p, m], self.K0[p, m], self.K1[p, m]
            quad = (A1 * A1 - l4 - K1 * K1, 2 * (A0 * A1 - K0 * K1), A0 * A0 + l4 - K0 * K0)
            quads.append(quad)
            cuts.update(x for x in _quadratic_roots(*quad) if -1.0 < x < 1.0)
        edges = sorted(cuts)
        out: list[list[float]] = []
        for lo, hi in zip(edges[:-1], edges[1:]):
            mid = 0.5 * (lo + hi)
            if all(a * mid * mid + b * mid + e >= 0 for a, b, e in quads):
                if out and out[-1][1] == lo:
                    out[-1][1] = hi
                else:
                    out.append([lo, hi])
        return [(lo, hi) for lo, hi in out]

    def at(self, p) -> SimpleNamespace:
        """The coefficients of pivot p (an array of pivots), gathered once for many evaluations."""
        return SimpleNamespace(
            A0=self.A0[p].T,
            A1=self.A1[p].T,
            K0=self.K0[p].T,
            K1=self.K1[p].T,
            d=self.d[p].T,
            cos_jk=self.cos_jk[p],
            L2_jk=self.L2_jk[p],
            l=self.l,
        )


def _partners(c, s, g: SimpleNamespace, side):
    """cos and sin of both partners' link angles (axis -2) on branches side (+-1), pivot at (c, s)."""
    A = g.A0 + g.A1 * c
    B = (-2 * g.l * g.l) * s
    K = g.K0 + g.K1 * c
    n = np.sqrt(A * A + B * B)
    ca, sa = A / n, B / n
    kap = np.minimum(np.maximum(K / n, -1.0), 1.0)
    root = side * np.sqrt(1.0 - kap * kap)
    return ca * kap - sa * root, sa * kap + ca * root


def _gap(pj, pk, g: SimpleNamespace):
    """|C_j - C_k|^2 / L_jk^2 - 1 for partner angles pj, pk (cos, sin pairs): zero at a closure."""
    rj, rk = g.d[0] - g.l * pj[0], g.d[1] - g.l * pk[0]
    dz = g.l * (pj[1] - pk[1])
    return (rj * rj + rk * rk - 2 * rj * rk * g.cos_jk + dz * dz) / g.L2_jk - 1.0


def _quadratic_roots(a: float, b: float, e: float) -> list[float]:
    """Real roots of a x^2 + b x + e, without cancellation."""
    if a == 0.0:
        return [] if b == 0.0 else [-e / b]
    disc = b * b - 4 * a * e
    if disc < 0:
        return []
    t = -0.5 * (b + math.copysign(math.sqrt(disc), b))
    return [t / a] + ([e / t] if t != 0.0 else [])


def _phi_intervals(closure: _Closure) -> list[tuple[int, float, float]]:
    """(pivot, phi_a, phi_b): the link-angle intervals where the univariate exists, ends included."""
    out = []
    for p in range(3):
        for lo, hi in closure.c_intervals(p):
            if hi - lo < 1e-15:
                continue
            if lo == -1.0 and hi == 1.0:
                out.append((p, -math.pi, math.pi))
            elif hi == 1.0:
                out.append((p, -math.acos(lo), math.acos(lo)))
            elif lo == -1.0:
                out.append((p, math.acos(hi), 2 * math.pi - math.acos(hi)))
            else:
                out += [(p, math.acos(hi), math.acos(lo)), (p, -math.acos(lo), -math.acos(hi))]
    return out


def _univariate_roots(q: np.ndarray, geom: Geometry):
    """Every closure of the platform triangle, from every pivot leg and branch at once.

    On each interval [phi_a, phi_b] where both partners exist, the link angle is sampled as
    phi = phi_a + (phi_b - phi_a) (1 - cos(pi u)) / 2. A branch ends where its closed form
    stops existing, the residual goes like sqrt(phi - phi_a) there, and roots often sit right
    at an end (the two branches meet there); in u the residual is smooth up to and through the
    ends, so the end cells bracket and refine like any other.

    Returns
    -------
    points (n, 3 legs, 3) of the spherical joints, and lean (n, 3): +1 where cos phi_i >= 0.
    """
    cl = _Closure.of(q, geom)
    iv = _phi_intervals(cl)
    if not iv:
        return np.empty((0, 3, 3)), np.empty((0, 3))
    piv = np.array([p for p, _, _ in iv])
    a = np.array([x for _, x, _ in iv])
    width = np.array([y - x for _, x, y in iv])
    # Mid-interval the map spreads samples pi/2 wider than uniform: GRID_STEP holds there.
    n = np.maximum(17, np.ceil(width * (np.pi / 2) / GRID_STEP).astype(int) + 1)
    seg = np.repeat(np.arange(len(iv)), n)
    first = np.r_[0, np.cumsum(n)[:-1]]
    u = (np.arange(len(seg)) - first[seg]) / (n[seg] - 1)

    def closure(u, a, width, g, sides):
        phi = a + width * (0.5 - 0.5 * np.cos(np.pi * u))
        c, s = np.cos(phi), np.sin(phi)
        return (c, s), _partners(c, s, g, sides)

    # On the grid: axes (branch, partner, sample), then the gap for every pair of branches.
    grid = cl.at(piv[seg])
    sides = np.array([-1.0, 1.0])
    _, (cp, sp) = closure(u, a[seg], width[seg], grid, sides[:, None, None])
    g = _gap((cp[:, None, 0], sp[:, None, 0]), (cp[None, :, 1], sp[None, :, 1]), grid)

    def along(bj, bk, sg):
        """Closure and residual along the branches (bj, bk) of the segments sg, at points t."""
        args = (a[sg], width[sg], cl.at(piv[sg]), np.stack([sides[bj], sides[bk]]))

        def residual(t):
            _, (cp, sp) = closure(t, *args)
            return _gap((cp[0], sp[0]), (cp[1], sp[1]), args[2])

        return (lambda t: closure(t, *args)), residual

    cell = (seg[:-1] == seg[1:]) & (g[..., :-1] * g[..., 1:] <= 0)
    bj, bk, at = np.nonzero(cell)
    brackets = [(bj, bk, seg[at], u[at], u[at + 1], g[bj, bk, at], g[bj, bk, at + 1])]
    dips, touching = _dips(along, u, g, seg)
    brackets += dips
    bj, bk, sg, lo, hi, flo, fhi = (np.concatenate(v) for v in zip(*brackets))
    x = _regula_falsi(along(bj, bk, sg)[1], lo, hi, flo, fhi)
    bj, bk, sg, x = (np.r_[v, w] for v, w in zip((bj, bk, sg, x), touching))
    if not len(x):
        return np.empty((0, 3, 3)), np.empty((0, 3))
    (c, s), (cp, sp) = along(bj, bk, sg)[0](x)
    pj, pk = (cp[0], sp[0]), (cp[1], sp[1])
    p = piv[sg]
    cs = np.stack([np.stack([c, s], -1), np.stack(pj, -1), np.stack(pk, -1)], axis=1)  # (n, pivot|j|k, cos|sin)
    cs = cs[np.arange(len(p))[:, None], _PIVOT_SLOTS[p]]  # slots back to legs 1, 2, 3
    rho = q[3:] - geom.l * cs[..., 0]
    th = q[:3]
    pts = np.stack([rho * np.cos(th), rho * np.sin(th), geom.delta + geom.l * cs[..., 1]], axis=-1)
    lean = np.where(cs[..., 0] >= 0, 1.0, -1.0)
    # A joint behind the axis (rho < 0) sits in the opposite arm: not these joints' pose.
    keep = (rho > 0).all(axis=1)
    return pts[keep], lean[keep]


def _dips(along, u, g, seg, rounds: int = 4):
    """Pairs of roots closer than the grid: no sign change, only a dip of |g| towards zero.

    Two assembly modes about to merge (near a forward singularity) give such a pair. Each
    local minimum of |g| whose parabola through its three samples reaches zero (or nearly)
    is followed by successive parabolic steps until g changes sign there.

    Returns
    -------
    brackets (branch j, branch k, segment, lo, hi, g(lo), g(hi)) on either side of each dip that
    crossed zero, and (branch j, branch k, segment, u) of the dips that touched it (|g| < 1e-12).
    """
    y0, y1, y2 = g[..., :-2], g[..., 1:-1], g[..., 2:]
    dip = (
        (seg[:-2] == seg[2:]) & (y0 * y1 > 0) & (y1 * y2 > 0) & (np.abs(y1) <= np.abs(y0)) & (np.abs(y1) <= np.abs(y2))
    )
    bj, bk, at = np.nonzero(dip)
    x0, x1, x2 = u[at], u[at + 1], u[at + 2]
    y0, y1, y2 = g[bj, bk, at], g[bj, bk, at + 1], g[bj, bk, at + 2]
    empty = np.empty(0)
    out_b: list[tuple[np.ndarray, ...]] = []
    out_t = (empty.astype(int), empty.astype(int), empty.astype(int), empty)

    def vertex(x0, x1, x2, y0, y1, y2):
        d01, d12 = (y1 - y0) / (x1 - x0), (y2 - y1) / (x2 - x1)
        a2 = (d12 - d01) / (x2 - x0)
        xv = np.minimum(np.maximum(0.5 * (x0 + x1) - d01 / (2 * a2), x0), x2)
        return xv, y0 + d01 * (xv - x0) + a2 * (xv - x0) * (xv - x1), a2

    xv, yv, a2 = vertex(x0, x1, x2, y0, y1, y2)
    go = (a2 * y1 > 0) & ((yv * y1 <= 0) | (np.abs(yv) < 0.05 * np.abs(y1)))
    if not go.any():
        return out_b, out_t
    bj, bk, sg = bj[go], bk[go], seg[at[go]]
    x0, x1, x2, y0, y1, y2 = (v[go] for v in (x0, x1, x2, y0, y1, y2))
    f = along(bj, bk, sg)[1]
    live = np.ones(len(bj), dtype=bool)
    for _ in range(rounds):
        xv = vertex(x0, x1, x2, y0, y1, y2)[0]
        fv = f(xv)
        crossed = live & (fv * y1 <= 0)
        if crossed.any():
            c = crossed
            out_b += [
                (bj[c], bk[c], sg[c], x0[c], xv[c], y0[c], fv[c]),
                (bj[c], bk[c], sg[c], xv[c], x2[c], fv[c], y2[c]),
            ]
        live &= ~crossed
        # Keep the three best points around the lowest |g|, as successive parabolic minimisation does.
        lower, left = np.abs(fv) < np.abs(y1), xv < x1
        nx0 = np.where(lower, np.where(left, x0, x1), np.where(left, xv, x0))
        ny0 = np.where(lower, np.where(left, y0, y1), np.where(left, fv, y0))
        nx2 = np.where(lower, np.where(left, x1, x2), np.where(left, x2, xv))
        ny2 = np.where(lower, np.where(left, y1, y2), np.where(left, y2, fv))
        x1, y1 = np.where(lower, xv, x1), np.where(lower, fv, y1)
        x0, y0, x2, y2 = nx0, ny0, nx2, ny2
        live &= (x0 < x1) & (x1 < x2)
        if not live.any():
            break
    t = live & (np.abs(y1) < 1e-12)
    return out_b, (bj[t], bk[t], sg[t], x1[t])


def _regula_falsi(f, lo, hi, flo, fhi, ftol: float = 1e-13, max_iter: int = 12):
    """Roots of f in the brackets [lo, hi] (f(lo) f(hi) <= 0), all at once: Anderson-Bjoerck regula falsi.

    Returns, for each bracket, the point of smallest |f| seen. ``ftol`` sits just above the
    rounding floor of the closure residual; Newton on the full system polishes from there.
    """
    lo, hi, flo, fhi = (np.array(v, dtype=float) for v in (lo, hi, flo, fhi))
    best = np.where(np.abs(flo) <= np.abs(fhi), lo, hi)
    fbest = np.minimum(np.abs(flo), np.abs(fhi))
    for _ in range(max_iter):
        # Not fbest.max(): where no bracket changes sign there are no brackets at all.
        if not (fbest > ftol).any():
            break
        den = fhi - flo
        flat = den == 0  # a converged bracket, both ends at the root
        x = np.where(flat, lo, (lo * fhi - hi * flo) / np.where(flat, 1.0, den))
        fx = f(x)
        ax = np.abs(fx)
        better = ax < fbest
        best, fbest = np.where(better, x, best), np.where(better, ax, fbest)
        right = fx * flo > 0  # the root lies in [x, hi]: x replaces lo
        # Scale the value kept at the end that stays, so that the next secant moves it too.
        gone = np.where(right, flo, fhi)
        m = 1.0 - fx / np.where(gone == 0, 1.0, gone)
        m = np.where(m > 0, m, 0.5)
        fhi, flo = np.where(right, m * fhi, fx), np.where(right, fx, m * flo)
        lo, hi = np.where(right, x, lo), np.where(right, hi, x)
    return best


# ----------------------------------------------------------------------------- every mode, one mode


def _check_joints(q, geom):
    q = np.asarray(q, dtype=float)
    if q.shape != (6,) or not np.all(np.isfinite(q)):
        raise FKError(f"joints must be six finite numbers [th1 th2 th3 d1 d2 d3], got {np.ravel(q).tolist()}")
    for i, d in enumerate(q[3:]):
        if not 0.0 <= d <= geom.d_max:
            raise FKError(f"leg {i + 1}: stroke d = {d:.4g} m is outside [0, d_max = {geom.d_max:.4g} m]")
    return q


def _unique(poses: np.ndarray, norm: np.ndarray, codes=None, tol: float = 1e-7, tol_mode: float = 1e-5) -> np.ndarray:
    """Indices of distinct poses, best residual first: apart by tol at least (max difference, angles
    wrapped), or by tol_mode in the same assembly mode.

    Within |s| of about 1e-6 a pose is fixed only to about the square root of its residual along the
    direction J cannot see: two polishes of it can differ by 1e-6, while its twin across s = 0,
    however close, is in another mode.
    """
    order = np.argsort(norm, kind="stable")
    p = poses[order]
    d = p[:, None, :] - p[None, :, :]
    d[..., 3:] = _wrap(d[..., 3:])
    gap = np.abs(d).max(axis=-1)
    near = gap < tol
    if codes is not None:
        c = np.asarray(codes)[order]
        near |= (c[:, None] == c[None, :]) & (gap < tol_mode)
    # A pose goes if a better one is near it (chains of near poses are one pose, well inside tol_mode).
    return order[~np.tril(near, -1).any(axis=1)]


def fk_all(q, geom: Geometry, tol: float = TOL) -> list[FKSolution]:
    """Every assembly mode for joints q: all poses mu with the joints q, polished to tol.

    Each link may lean in or out and sit above or below its revolute joint; the platform
    may be upright or flipped. Solutions come from the closure univariate of every pivot leg
    (a root pressed against a branch end for one pivot leg is well inside for another), then
    Newton on IK(mu) = q polishes them all at once. Close to the forward singularity, where two
    or three modes lie closer together than any grid step parts, Newton also starts along the
    direction J cannot see from each pose with |s| < S_TWIN. The working mode, if any, comes first.

    Parameters
    ----------
    q : (6,) joints [theta_1..3 (rad), d_1..3 (m)]
    tol : residual to polish to, max |IK(mu) - q| (rad or m); a pose is kept at max(tol, 1e-11)
    """
    q = _check_joints(q, geom)
    with np.errstate(divide="ignore", invalid="ignore"):  # a partner's closed form is 0/0 at A = B = 0 only
        pts, lean = _univariate_roots(q, geom)
    if not len(pts):
        return []
    mu0 = _poses_from_points(pts, geom)
    ev = _evaln(mu0, q, lean, geom)
    # Every pivot leg finds every closure: polish each pose once.
    first = _unique(mu0, ev.norm)
    mu0, lean, ev = mu0[first], lean[first], _take(ev, first)
    mu, norm, iters, ev = _polish(mu0, q, lean, geom, tol, ev)
    ok = np.flatnonzero(norm < max(tol, 1e-11))
    mu, norm, iters, lean, mu0, ev = mu[ok], norm[ok], iters[ok], lean[ok], mu0[ok], _take(ev, ok)
    codes, s = _modes_n(mu, q, geom, ev, lean)
    # Near the forward singularity modes come in close pairs (a fold), or threes at zero tilt on
    # |P_xy| = r, down to a micro-radian apart in every link angle: no grid parts them. They lie
    # along the direction J cannot see, so Newton starts there from each near-singular pose.
    near = np.flatnonzero(np.abs(s) < S_TWIN)
    if len(near):
        assert ev.J is not None  # _polish evaluates with the Jacobian
        v = np.linalg.svd(ev.J[near])[2][:, -1, :]
        starts = (mu[near, None, :] + _TWIN_STEPS[None, :, None] * v[:, None, :]).reshape(-1, 6)
        tl = np.repeat(lean[near], len(_TWIN_STEPS), axis=0)
        mt, nt, it, et = _polish(starts, q, tl, geom, tol)
        good = np.flatnonzero(nt < max(tol, 1e-11))
        if len(good):
            ct, _ = _modes_n(mt[good], q, geom, _take(et, good), tl[good])
            mu, norm, iters = np.r_[mu, mt[good]], np.r_[norm, nt[good]], np.r_[iters, it[good]]
            lean, mu0, codes = np.r_[lean, tl[good]], np.r_[mu0, starts[good]], np.r_[codes, ct]
    mu[:, 3:] = _canonical(mu[:, 3:])
    keep = _unique(mu, norm, codes)
    out = [FKSolution(mu[i], _mode_from_code(int(codes[i])), float(norm[i]), int(iters[i]), mu0[i]) for i in keep]
    return sorted(out, key=lambda s: (not s.mode.working, -s.pose[2], tuple(np.round(s.pose, 9))))


def _take(ev: _Batch, idx) -> _Batch:
    return _Batch(*(getattr(ev, f)[idx] for f in _Batch.__dataclass_fields__))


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
            raise FKError(
                f"no {mode}-mode solution for q = {np.round(q, 6).tolist()}; "
                f"found {len(solutions)} in other modes: {seen}"
            )
        raise FKError(f"no pose has the joints q = {np.round(q, 6).tolist()} (the legs cannot close the platform)")
    ref = _home_start(q, geom) if start is None else np.asarray(start, dtype=float)
    dist = _distance(np.array([s.pose for s in admissible]), ref, geom)
    return admissible[int(np.argmin(dist))]


def _home_start(q, geom: Geometry) -> np.ndarray:
    """A zero-tilt pose whose strokes and yaw resemble q: rho_i = r at the centre."""
    w = np.clip(q[3:] - geom.r, 0.05 * geom.l, 0.95 * geom.l)
    z = geom.delta + float(np.mean(np.sqrt(geom.l**2 - w**2)))
    yaw = float(np.angle(np.mean(np.exp(1j * (q[:3] - np.asarray(geom.psi))))))
    return np.array([0.0, 0.0, z, yaw, 0.0, 0.0])


# ----------------------------------------------------------------------------- joint logs


@dataclass(frozen=True)
class FKTrack:
    """Forward kinematics along a joint log (``fk_track``), one row a sample.

    Attributes
    ----------
    poses : (N, 6) poses [Px, Py, Pz (m), alpha, beta, gamma (rad)], angles as ``fk`` gives
        them (|beta| <= pi/2, each in [-pi, pi)); NaN rows where FK failed
    s : (N,) singularity measure s(mu) of SPEC section 1; NaN where FK failed
    residual : (N,) max |IK(mu) - q| (rad or m); NaN where FK failed
    mode_changes : sample indices whose assembly mode differs from that of the last solved
        sample before them
    failed : sample indices without a pose: joints not finite or outside the strokes, or no
        pose closes the legs (or none in the asked mode, where the log starts or resumes)
    modes : (sample index, AssemblyMode) at the first solved sample, at each mode change and
        at each sample solved after a failed one; a sample's mode is that of the last entry at
        or before it
    full_searches : how many samples needed every mode searched (``fk_all``): near the
        forward singularity, or where Newton did not converge from the predicted pose
    """

    poses: np.ndarray
    s: np.ndarray
    residual: np.ndarray
    mode_changes: list[int]
    failed: list[int]
    modes: list[tuple[int, AssemblyMode]] = field(default_factory=list)
    full_searches: int = 0

    def mode(self, k: int) -> AssemblyMode | None:
        """The assembly mode at sample k, or None where FK failed there."""
        if not np.isfinite(self.poses[k]).all():
            return None
        return [m for i, m in self.modes if i <= k][-1]


class _Tracker:
    """The state of one ``fk_track`` run: every sample's pose, packed mode, s and residual."""

    def __init__(self, Q: np.ndarray, geom: Geometry):
        n = len(Q)
        self.Q, self.geom = Q, geom
        self.mu = np.full((n, 6), np.nan)
        self.code = np.full(n, -1, dtype=np.int64)
        self.s = np.full(n, np.nan)
        self.res = np.full(n, np.nan)
        self.full, self.last_full = 0, -(10**9)

    def put(self, k, mu, code, s, res) -> None:
        self.mu[k], self.code[k], self.s[k], self.res[k] = mu, code, s, res

    def acquire(self, k: int, ref, mode: str) -> bool:
        """Solve sample k from scratch (the first sample, or after a failed one), as ``fk`` does."""
        try:
            sol = fk(self.Q[k], self.geom, start=ref, mode=mode)
        except FKError:
            return False
        mu = sol.pose.copy()
        if ref is not None:  # keep the angles continuous with the pose before the gap
            mu[3:] = ref[3:] + _wrap(mu[3:] - ref[3:])
        code, s = _mode1(mu.tolist(), self.Q[k].tolist(), self.geom)
        self.put(k, mu, code, s, sol.residual)
        return True

    def follow(self, a: int, end: int) -> int:
        """Follow the samples after the solved sample a up to end (excluded), every one with valid joints.

        Returns the first sample not solved: end, or the sample where no pose was found.
        """
        k, K = a, K_START
        while k < end - 1:
            nodes, K, stuck = self._coarse(k, end, K)
            if len(nodes[0]) > 1:
                k, bad = self._fill(*nodes)
                stuck = stuck or bad
            if k < end - 1 and stuck:
                k, ok = self._sequential(k, end)
                if not ok:
                    return k + 1
                K = K_MIN
        return end

    def _velocity(self, k: int) -> np.ndarray:
        """The pose's rate per sample at solved sample k, over up to 8 solved samples before it."""
        j = k
        while j > max(k - 8, 0) and self.code[j - 1] >= 0:
            j -= 1
        return (self.mu[k] - self.mu[j]) / (k - j) if j < k else np.zeros(6)

    def _coarse(self, k: int, end: int, K: int):
        """Nodes every K samples from k (K adapting), by Newton from the extrapolated pose.

        A node is kept only where Newton converges, the mode stays that of sample k, |s| >=
        S_BATCH and the correction stays under E_MAX; otherwise the stride halves, and below
        K_MIN the pass stops (``stuck``): the samples after the last node go one by one.
        """
        geom, Q = self.geom, self.Q
        code0 = int(self.code[k])
        lean = _lean_of(code0)
        ev = _eval1(self.mu[k].tolist(), Q[k].tolist(), lean, geom)
        nodes, poses, jinv, ss, res = [k], [self.mu[k]], [], [self.s[k]], [self.res[k]]
        try:
            jinv.append(np.linalg.inv(ev[1]))
        except (TypeError, np.linalg.LinAlgError):
            return (nodes, poses, jinv, ss, res, code0, lean), K, True
        limit, v = min(end - 1, k + BLOCK), self._velocity(k)
        while nodes[-1] < limit:
            k0 = nodes[-1]
            k2 = min(k0 + K, limit)
            pred = poses[-1] + (k2 - k0) * v
            mu, norm, _, J = _newton1(pred, Q[k2], lean, geom)
            ok, e = norm <= TOL_OK, math.inf
            if ok:
                mu = np.array(mu)
                code, s2 = _mode1(mu, Q[k2], geom, J if lean == (1.0, 1.0, 1.0) else None)
                e = float(_distance(mu, pred, geom))
                ok = code == code0 and abs(s2) >= S_BATCH and e <= E_MAX
            if ok:
                try:
                    jinv.append(np.linalg.inv(J))
                except np.linalg.LinAlgError:
                    ok = False
            if not ok:
                if K > K_MIN:
                    K = max(K_MIN, K // 2)
                    continue
                return (nodes, poses, jinv, ss, res, code0, lean), K, True
            v = (mu - poses[-1]) / (k2 - k0)
            nodes.append(k2)
            poses.append(mu)
            ss.append(s2)
            res.append(norm)
            # The correction grows as the stride squared: aim it at E_TARGET.
            K = int(min(K_MAX, max(K_MIN, K * min(2.0, max(0.5, 0.9 * math.sqrt(E_TARGET / max(e, 1e-300)))))))
        return (nodes, poses, jinv, ss, res, code0, lean), K, False

    def _fill(self, nodes, poses, jinv, ss, res, code0, lean):
        """Every sample between the nodes at once: chord Newton from cubic Hermite starts.

        The chord takes J^-1 interpolated between the nodes; each sample must then converge,
        keep the nodes' mode, stay clear of the singularity (|s| >= S_BATCH, and s not dipping
        between samples) and close to its start. The intervals before the first one that does
        not are kept. Returns the last node kept, and whether an interval was refused.
        """
        geom = self.geom
        nodes = np.asarray(nodes)
        idx = np.arange(nodes[0], nodes[-1] + 1)
        is_node = np.zeros(len(idx), dtype=bool)
        is_node[nodes - nodes[0]] = True
        interval = np.searchsorted(nodes, idx, side="right") - 1
        x, m = idx[~is_node], interval[~is_node]
        start = _hermite(nodes, np.asarray(poses), x, m)
        lam = ((x - nodes[m]) / (nodes[m + 1] - nodes[m]))[:, None, None]
        Jn = np.asarray(jinv)
        Ji = (1 - lam) * Jn[m] + lam * Jn[m + 1]
        q = self.Q[x]
        mu, norm = _chord(start, q, lean, Ji, geom)
        codes, sv = _modes_n(mu, q, geom)
        bad = (norm > TOL_OK) | (_distance(mu, start, geom) > E_MAX) | (codes != code0) | (np.abs(sv) < S_BATCH)
        # s sampled: a dip to zero between samples shows as |s| below the steps of s around it.
        S = np.empty(len(idx))
        S[is_node], S[~is_node] = ss, sv
        step = np.abs(np.diff(S))
        near = np.abs(S) < 2 * np.maximum(np.r_[step, 0.0], np.r_[0.0, step])
        bad_iv = np.r_[m[bad], interval[near], interval[near & is_node] - 1]
        bad_iv = bad_iv[bad_iv >= 0]
        first = int(bad_iv.min()) if len(bad_iv) else len(nodes) - 1
        keep = idx <= nodes[first]
        xi = ~is_node[keep]
        self.mu[idx[keep][xi]], self.code[idx[keep][xi]] = mu[: xi.sum()], codes[: xi.sum()]
        self.s[idx[keep][xi]], self.res[idx[keep][xi]] = sv[: xi.sum()], norm[: xi.sum()]
        for j in range(1, first + 1):
            self.put(nodes[j], poses[j], code0, ss[j], res[j])
        return int(nodes[first]), bool(len(bad_iv))

    def _sequential(self, k: int, end: int):
        """Sample by sample from the solved sample k, until the log is clear of the singularity
        again for SEQ_MIN samples. Returns the last sample solved, and False if the next failed."""
        count = 0
        while k < end - 1:
            if not self._step(k + 1):
                return k, False
            k += 1
            count += 1
            if (
                count >= SEQ_MIN
                and abs(self.s[k]) >= S_BATCH
                and k - self.last_full >= SEQ_MIN
                and (self.code[k - SEQ_MIN + 1 : k + 1] == self.code[k]).all()
            ):
                break
        return k, True

    def _step(self, j: int) -> bool:
        """Solve sample j from the two before it: Newton from the extrapolated pose, or every
        mode (``fk_all``) and the one nearest that pose where the branch is in doubt."""
        geom, Q = self.geom, self.Q
        prev = j - 1
        lean = _lean_of(int(self.code[prev]))
        pred = 2 * self.mu[prev] - self.mu[j - 2] if j >= 2 and self.code[j - 2] >= 0 else self.mu[prev]
        # To the rounding floor: near the singularity the pose error is the residual times cond J.
        mu, norm, _, J = _newton1(pred, Q[j], lean, geom, tol=1e-15)
        mu = np.array(mu)
        code, s = -1, math.nan
        if norm <= TOL_OK:
            code, s = _mode1(mu, Q[j], geom, J if lean == (1.0, 1.0, 1.0) else None)
        # In doubt: Newton failed, the mode changed, or the two modes that merge at s = 0 are close.
        sure = (
            code == self.code[prev]
            and abs(s) >= max(S_FULL, 10 * abs(s - self.s[prev]))
            and float(_distance(mu, pred, geom)) <= E_MAX
        )
        if not sure:
            self.full, self.last_full = self.full + 1, j
            sols = fk_all(Q[j], geom)
            cands = [c.pose for c in sols] + ([mu] if code >= 0 else [])
            if not cands:
                return False
            mu, gap = _nearest(np.array(cands), pred, geom)
            if gap > E_MAX:
                # Nothing near the predicted pose: the log jumped, and the motion says nothing about
                # the mode. Stay in the mode of the sample before if it still exists, nearest it.
                before = _mode_from_code(int(self.code[prev]))
                same = [c.pose for c in sols if c.mode == before]
                mu = _nearest(np.array(same or cands), self.mu[prev], geom)[0]
            code, _ = _mode1(mu, Q[j], geom)
            mu, norm, _, _ = _newton1(mu, Q[j], _lean_of(code), geom, tol=1e-15)
            mu = np.array(mu)
            code, s = _mode1(mu, Q[j], geom)
        self.put(j, mu, code, s, norm)
        return True


def _hermite(xn: np.ndarray, yn: np.ndarray, x: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Cubic Hermite interpolation of yn (n, 6) at nodes xn, at points x inside intervals m.

    The slope at a node is that of the parabola through it and its neighbours (one-sided at
    the ends, a line with two nodes), so the error falls as the fourth power of the stride.
    """
    h = np.diff(xn).astype(float)[:, None]
    sl = np.diff(yn, axis=0) / h
    if len(xn) == 2:
        d = np.repeat(sl, 2, axis=0)
    else:
        d = np.empty_like(yn)
        d[1:-1] = (h[1:] * sl[:-1] + h[:-1] * sl[1:]) / (h[:-1] + h[1:])
        d[0] = ((2 * h[0] + h[1]) * sl[0] - h[0] * sl[1]) / (h[0] + h[1])
        d[-1] = ((2 * h[-1] + h[-2]) * sl[-1] - h[-1] * sl[-2]) / (h[-2] + h[-1])
    t = ((x - xn[m]) / h[m, 0])[:, None]
    t2, t3 = t * t, t * t * t
    hm = h[m]
    return (
        (2 * t3 - 3 * t2 + 1) * yn[m]
        + (t3 - 2 * t2 + t) * hm * d[m]
        + (3 * t2 - 2 * t3) * yn[m + 1]
        + (t3 - t2) * hm * d[m + 1]
    )


def _chord(mu: np.ndarray, q: np.ndarray, lean, Ji: np.ndarray, geom: Geometry, max_iter: int = 8):
    """Chord Newton mu <- mu - Ji F(mu) on many poses at once, each with its own approximate J^-1.

    A pose whose residual stops falling keeps its best iterate. Returns poses and max |F|.
    """
    mu = mu.copy()
    ev = _evaln(mu, q, lean, geom, jac=False)
    F, norm = ev.F, ev.norm
    active = np.flatnonzero(norm > TOL)
    for _ in range(max_iter):
        if not len(active):
            break
        trial = mu[active] - np.einsum("nij,nj->ni", Ji[active], F[active])
        et = _evaln(trial, q[active], lean, geom, jac=False)
        better = et.norm < norm[active]
        u = active[better]
        mu[u], F[u], norm[u] = trial[better], et.F[better], et.norm[better]
        active = u[norm[u] > TOL]
    return mu, norm


def _nearest(cands: np.ndarray, ref: np.ndarray, geom: Geometry):
    """The candidate pose nearest ref, its angles written continuously with ref's, and its distance (m).

    Each rotation has two angle triples under eq. 2, (a, b, c) and (a + pi, pi - b, c + pi):
    both are measured.
    """
    other = cands.copy()
    other[:, 3:] = other[:, 3:] + np.array([np.pi, 0.0, np.pi])
    other[:, 4] = np.pi - cands[:, 4]
    both = np.concatenate([cands, other])
    dist = _distance(both, ref, geom)
    i = int(np.argmin(dist))
    best = both[i].copy()
    best[3:] = ref[3:] + _wrap(best[3:] - ref[3:])
    return best, float(dist[i])


def fk_track(Q, geom: Geometry, start=None, mode: str = "working") -> FKTrack:
    """Forward kinematics along a joint log, sample by sample in one call.

    The first sample is solved as ``fk`` does (``start`` and ``mode`` choose its assembly
    mode); every later one continues from the samples before it, wherever the motion takes
    it: a crossing of the forward singularity is followed and reported in ``mode_changes``,
    not refused. After a failed sample the log resumes as at its start, nearest the last pose.

    Parameters
    ----------
    Q : (N, 6) joints, one row a sample: [theta_1..3 (rad), d_1..3 (m)]
    geom : the design
    start : (6,) pose (m, rad), optional: the first sample takes the admissible pose nearest it
    mode : ``"working"`` (default) or ``"any"``: the modes admitted where the log starts or resumes

    Returns
    -------
    FKTrack

    Raises
    ------
    FKError
        When Q is not an (N, 6) array with N >= 1.
    """
    if mode not in ("working", "any"):
        raise ValueError(f"mode must be 'working' or 'any', got {mode!r}")
    Q = np.asarray(Q, dtype=float)
    if Q.ndim != 2 or Q.shape[1] != 6 or len(Q) == 0:
        raise FKError(f"a joint log is an (N, 6) array of rows [th1 th2 th3 d1 d2 d3], got shape {Q.shape}")
    ref = None
    if start is not None:
        ref = np.asarray(start, dtype=float)
        if ref.shape != (6,) or not np.all(np.isfinite(ref)):
            raise FKError(f"start must be a pose of six finite numbers, got {np.ravel(ref).tolist()}")
    with np.errstate(invalid="ignore"):
        usable = np.isfinite(Q).all(axis=1) & (Q[:, 3:] >= 0).all(axis=1) & (Q[:, 3:] <= geom.d_max).all(axis=1)
    t = _Tracker(Q, geom)
    k, n = 0, len(Q)
    while k < n:
        if not usable[k] or not t.acquire(k, ref, mode):
            k += 1
            continue
        end = k + 1
        while end < n and usable[end]:
            end += 1
        k = t.follow(k, end)
        ref = t.mu[np.flatnonzero(t.code[:k] >= 0)[-1]]
        k += k < end  # the sample follow() could not solve has failed; resume after it
    return _track_result(t)


def _track_result(t: _Tracker) -> FKTrack:
    solved = np.flatnonzero(t.code >= 0)
    poses = t.mu.copy()
    poses[solved, 3:] = _canonical(poses[solved, 3:])
    c = t.code[solved]
    changed, resumed = np.zeros(len(c), dtype=bool), np.ones(len(c), dtype=bool)
    changed[1:], resumed[1:] = c[1:] != c[:-1], np.diff(solved) > 1
    modes = [(int(k), _mode_from_code(int(code))) for k, code, e in zip(solved, c, changed | resumed) if e]
    return FKTrack(
        poses,
        t.s,
        t.res,
        [int(k) for k in solved[changed]],
        [int(k) for k in np.flatnonzero(t.code < 0)],
        modes,
        t.full,
    )


__all__ = ["AssemblyMode", "FKSolution", "FKTrack", "FKError", "assembly_mode", "fk", "fk_all", "fk_track"]
