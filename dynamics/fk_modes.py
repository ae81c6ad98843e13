"""Newton on IK(mu) = q for the 3-RPRS, and the assembly mode of a solution (each link's lean and elevation).

The building blocks of ``fk_all``, ``fk`` and ``fk_track``: the residual and its Jacobian
from ``kinematics.leg_kernel`` (one pose on floats, many on arrays), Newton with a polish,
and the mode labels.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from .kinematics import MATH as _MATH
from .kinematics import NUMPY as _NUMPY
from .kinematics import as_batch, assemble_jacobian, home_det_constant, leg_kernel, s_of_det
from .params import Geometry

# Newton polishes to TOL (max |IK(mu) - q|, rad or m) and accepts a pose at TOL_OK.
TOL, TOL_OK = 1e-13, 1e-10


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

    @property
    def mu(self) -> np.ndarray:
        """The pose, under the name every robot's ``fk`` result has (``robot.FKResult.mu``)."""
        return self.pose


class FKError(ValueError):
    """Forward kinematics failed: q out of range, no convergence, or not in the asked mode."""


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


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


def eval1(mu, q, lean, geom: Geometry, jac: bool = True):
    """``_core`` on one pose of Python floats; None where the IK is undefined (|h| >= l or rho = 0)."""
    try:
        out = _core(mu, q, lean, geom, _MATH, jac)
    except ZeroDivisionError:
        return None
    if min(out[4]) <= 0.0:
        return None
    return out


@dataclass(frozen=True)
class Batch:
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


def evaln(mu: np.ndarray, q: np.ndarray, lean, geom: Geometry, jac: bool = True) -> Batch:
    """``_core`` on poses mu (n, 6) for joints q (6,) or (n, 6) and lean (3,) or (n, 3)."""
    lean = np.asarray(lean, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        F, J, rho, h, w2, r33 = _core(mu.T, np.asarray(q, dtype=float).T, lean.T, geom, _NUMPY, jac)
        n = mu.shape[0]
        Fa = np.empty((n, 6))
        for k in range(6):
            Fa[:, k] = F[k]
        Ja = assemble_jacobian(J, (n,)) if jac else None
    rho, h, w2 = np.stack(rho, axis=-1), np.stack(h, axis=-1), np.stack(w2, axis=-1)
    defined = cast(np.ndarray, (w2 > 0).all(axis=-1) & (rho > 0).all(axis=-1) & np.isfinite(Fa).all(axis=-1))
    return Batch(Fa, Ja, rho, h, np.asarray(r33) + np.zeros(n), defined)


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


def newton1(mu, q, lean, geom: Geometry, tol: float = TOL, max_iter: int = 12):
    """Newton with backtracking on max |F| for one pose.

    Returns
    -------
    mu (list of 6 floats), max |F| (inf where the IK is undefined at mu), iterations, J at mu (or None).
    """
    mu, q, lean = [float(x) for x in mu], [float(x) for x in q], [float(x) for x in lean]
    ev = eval1(mu, q, lean, geom)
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
            ev = eval1(trial, q, lean, geom)
            nt = math.inf if ev is None else max(abs(f) for f in ev[0])
            if nt < norm:
                mu, F, J, norm = trial, ev[0], ev[1], nt
                break
            # At the rounding floor a full step no longer helps; far from it, backtrack.
            lam *= 0.5
            if norm < TOL_OK or lam < 1 / 64:
                return mu, norm, it, J
    return mu, norm, max_iter, J


def newton(mu, q, geom, lean, tol, max_iter):
    """Newton with backtracking on max |F| from mu, on the branch lean: (mu (6,), max |F|, iterations)."""
    mu, norm, it, _ = newton1(mu, q, lean, geom, tol, max_iter)
    return np.array(mu), norm, it


def polish(
    mu: np.ndarray, q, lean: np.ndarray, geom: Geometry, tol: float, ev: Batch | None = None, max_iter: int = 30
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
    ev = evaln(mu, q, lean, geom) if ev is None else ev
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
            et = evaln(trial, q, lean[active[t]], geom)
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


@functools.lru_cache(maxsize=64)
def _home_det_constant(geom: Geometry) -> float:
    """det J(mu_home) / tan(phi)^3 of the design (``kinematics.home_det_constant``), once a design."""
    return float(home_det_constant(as_batch(geom)[0])[0])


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


def mode_from_code(code: int) -> AssemblyMode:
    def sign(bit):
        return 1 if code & bit else -1

    return AssemblyMode(
        tuple(sign(b) for b in _LEAN_BITS),
        tuple(sign(b) for b in _ELEV_BITS),
        sign(_DET_BIT),
        bool(code & _SIDE_BIT),
        bool(code & _UP_BIT),
    )


def lean_of(code: int) -> tuple[float, float, float]:
    a, b, c = (1.0 if code & bit else -1.0 for bit in _LEAN_BITS)
    return a, b, c


def modes_n(mu: np.ndarray, q: np.ndarray, geom: Geometry, ev: Batch | None = None, lean=None):
    """Mode codes and s of poses mu (n, 6) for joints q (6,) or (n, 6).

    ``ev`` is an evaluation at mu on the branches ``lean`` (n, 3) (default (1, 1, 1)); s takes
    J on the branch (1, 1, 1), evaluated afresh where another branch was.
    """
    if ev is None:
        ev = evaln(mu, q, (1.0, 1.0, 1.0), geom)
    J = ev.J
    assert J is not None  # evaluated with its Jacobian
    if lean is not None and (lean != 1).any():
        other = np.flatnonzero((lean != 1).any(axis=1))
        J = J.copy()
        J[other] = evaln(mu[other], q, (1.0, 1.0, 1.0), geom).J
    with np.errstate(invalid="ignore"):
        det = np.linalg.det(np.where(ev.defined[:, None, None], J, 0.0))
    s = np.where(ev.defined, _s_from_det(det, mu[:, 2], geom), -np.inf)
    d = np.broadcast_to(np.asarray(q, dtype=float), mu.shape)[:, 3:]
    return _mode_codes(d, ev.rho, ev.h, det, s, ev.r33), s


def mode1(mu, q, geom: Geometry, J=None):
    """Mode code and s of one pose (floats); J, if given, is J at mu on the branch lean = (1, 1, 1)."""
    mu, q = [float(x) for x in mu], [float(x) for x in q]
    ev = eval1(mu, q, (1.0, 1.0, 1.0), geom, jac=J is None)  # a J given is not computed again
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
    code, _ = modes_n(mu, np.asarray(q, dtype=float), geom)
    return mode_from_code(int(code[0]))


def canonical(angles: np.ndarray) -> np.ndarray:
    """The same rotations with |beta| <= pi/2 and every angle in [-pi, pi): angles (..., 3)."""
    a, b, c = np.moveaxis(wrap(angles), -1, 0)
    flip = np.abs(b) > np.pi / 2
    a, b, c = np.where(flip, a + np.pi, a), np.where(flip, np.pi - b, b), np.where(flip, c + np.pi, c)
    return wrap(np.stack([a, b, c], axis=-1))


def poses_from_points(C: np.ndarray, geom: Geometry) -> np.ndarray:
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


def distance(mu: np.ndarray, ref: np.ndarray, geom: Geometry) -> np.ndarray:
    """Pose distances (m): an angle counts as the arc it moves a spherical joint through."""
    d = mu - ref
    d[..., 3:] = geom.r * wrap(d[..., 3:])
    return np.sqrt(np.sum(d * d, axis=-1))


def take(ev: Batch, idx) -> Batch:
    return Batch(*(getattr(ev, f)[idx] for f in Batch.__dataclass_fields__))


__all__ = [
    "AssemblyMode",
    "Batch",
    "FKError",
    "FKSolution",
    "TOL",
    "TOL_OK",
    "assembly_mode",
    "canonical",
    "distance",
    "eval1",
    "evaln",
    "lean_of",
    "mode1",
    "mode_from_code",
    "modes_n",
    "newton",
    "newton1",
    "polish",
    "poses_from_points",
    "take",
    "wrap",
]
