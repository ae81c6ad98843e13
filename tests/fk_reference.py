"""The former scalar fk_all, kept as the oracle the vectorised search is tested and benchmarked against.

scipy's brentq on every bracket of a uniform 0.5 deg grid of each pivot's link angle, branch
ends found by bisection and searched on a t^2 grid, Newton with backtracking one candidate at
a time. It shares only the IK and J of rprs.dynamics.kinematics with the code under test.
The tests import it (``from fk_reference import reference_fk_all``), and so does
``bench/fk.py`` (``from tests.fk_reference import ...``, run from the repository).
"""

import numpy as np
from scipy.optimize import brentq

from rprs.dynamics import kinematics as kin


def _ref_wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _ref_residual(mu, q, geom, lean):
    sol = kin.ik(mu, geom)
    w = np.sqrt(np.maximum(geom.l**2 - sol.h**2, 0.0))
    f = np.concatenate([sol.theta, sol.rho + np.asarray(lean) * w]) - q
    f[:3] = _ref_wrap(f[:3])
    return f


def _ref_newton(mu, q, geom, lean, tol=1e-13, max_iter=20):
    f = _ref_residual(mu, q, geom, lean)
    norm = np.linalg.norm(f)
    for _ in range(max_iter):
        if norm < tol:
            break
        J = kin._jacobian(np.asarray(mu)[None], kin.as_batch(geom)[0], lean)[0, 0]
        if not np.all(np.isfinite(J)):
            break
        step = np.linalg.lstsq(J, -f, rcond=None)[0]
        lam = 1.0
        while lam > 1e-6:
            trial = mu + lam * step
            ft = _ref_residual(trial, q, geom, lean)
            nt = np.linalg.norm(ft)
            if np.isfinite(nt) and nt < norm:
                mu, f, norm = trial, ft, nt
                break
            lam *= 0.5
        else:
            break
    return mu, norm


def _ref_leg_points(phi, theta, d, geom):
    rho = d - geom.l * np.cos(phi)
    return np.stack([rho * np.cos(theta), rho * np.sin(theta), geom.delta + geom.l * np.sin(phi)], axis=-1)


def _ref_partner(phi_i, i, j, q, geom, side):
    l, th, d = geom.l, q[:3], q[3:]
    cp = geom.attachments
    L2 = float(np.sum((cp[i] - cp[j]) ** 2))
    a_i, s_i, cd = d[i] - l * np.cos(phi_i), np.sin(phi_i), np.cos(th[i] - th[j])
    A, B = 2 * l * (a_i * cd - d[j]), -2 * l * l * s_i
    K = L2 - a_i**2 - d[j] ** 2 - l * l + 2 * a_i * d[j] * cd - l * l * s_i**2
    n = np.hypot(A, B)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = K / n
    return np.arctan2(B, A) + side * np.arccos(np.clip(c, -1.0, 1.0)), np.abs(c) <= 1.0


def _ref_roots(q, geom, pivot, n_grid=721):
    i1, i2, i3 = pivot, (pivot + 1) % 3, (pivot + 2) % 3
    cp = geom.attachments
    L23 = float(np.sum((cp[i2] - cp[i3]) ** 2))

    def residual(phi1, s2, s3):
        phi2, ok2 = _ref_partner(phi1, i1, i2, q, geom, s2)
        phi3, ok3 = _ref_partner(phi1, i1, i3, q, geom, s3)
        C2, C3 = _ref_leg_points(phi2, q[i2], q[3 + i2], geom), _ref_leg_points(phi3, q[i3], q[3 + i3], geom)
        return np.sum((C2 - C3) ** 2, axis=-1) - L23, ok2 & ok3, phi2, phi3

    grid = np.linspace(-np.pi, np.pi, n_grid)
    ok = residual(grid, 1, 1)[1]
    edge = np.flatnonzero(ok[:-1] ^ ok[1:])
    good, bad = np.where(ok[edge], grid[edge], grid[edge + 1]), np.where(ok[edge], grid[edge + 1], grid[edge])
    for _ in range(56):
        mid = 0.5 * (good + bad)
        m_ok = residual(mid, 1, 1)[1]
        good, bad = np.where(m_ok, mid, good), np.where(m_ok, bad, mid)
    t2 = np.linspace(0.0, 1.0, 65) ** 2
    edge_samples = good[:, None] - (good - grid[np.where(ok[edge], edge, edge + 1)])[:, None] * t2
    roots = []
    for s2 in (-1, 1):
        for s3 in (-1, 1):
            g = residual(grid, s2, s3)[0]
            inner = ok[:-1] & ok[1:] & (np.sign(g[:-1]) != np.sign(g[1:]))
            brackets = [(grid[k], grid[k + 1]) for k in np.flatnonzero(inner)]
            gs = residual(edge_samples, s2, s3)[0]
            for e, j in zip(*np.nonzero(np.sign(gs[:, :-1]) != np.sign(gs[:, 1:]))):
                brackets.append(tuple(sorted((edge_samples[e, j], edge_samples[e, j + 1]))))
            for lo, hi in brackets:
                x = brentq(
                    lambda x, s2=s2, s3=s3: float(residual(np.array(x), s2, s3)[0]), lo, hi, xtol=1e-15, rtol=1e-15
                )
                _, _, p2, p3 = residual(np.array(x), s2, s3)
                phis = np.empty(3)
                phis[[i1, i2, i3]] = x, float(p2), float(p3)
                roots.append(phis)
    return roots


def _ref_pose_from_points(C, geom):
    cp = geom.attachments
    a0, c0 = cp.mean(axis=0), C.mean(axis=0)
    U, _, Vt = np.linalg.svd((cp - a0).T @ (C - c0))
    R = Vt.T @ np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))]) @ U.T
    angles = [np.arctan2(R[1, 0], R[0, 0]), -np.arcsin(np.clip(R[2, 0], -1, 1)), np.arctan2(R[2, 1], R[2, 2])]
    return np.concatenate([c0 - R @ a0, angles])


def reference_fk_all(q, geom):
    """(poses, modes as dicts) of every assembly mode, by the former scalar search."""
    poses: list[np.ndarray] = []
    modes = []
    for phis in (p for pivot in range(3) for p in _ref_roots(q, geom, pivot)):
        C = np.stack([_ref_leg_points(p, q[i], q[3 + i], geom) for i, p in enumerate(phis)])
        lean = tuple(int(v) for v in np.where(np.cos(phis) >= 0, 1, -1))
        mu, norm = _ref_newton(_ref_pose_from_points(C, geom), q, geom, lean)
        if not norm < 1e-11:
            continue
        a, b, c = _ref_wrap(mu[3:])
        if abs(b) > np.pi / 2:
            a, b, c = a + np.pi, np.pi - b, c + np.pi
        mu = np.r_[mu[:3], _ref_wrap([a, b, c])]
        if any(np.abs(mu - p).max() < 1e-7 for p in poses):
            continue
        sol = kin.ik(mu, geom)
        s = float(kin._singularity(mu[None], kin.as_batch(geom)[0])[0, 0])
        det = float(np.linalg.det(kin._jacobian(mu[None], kin.as_batch(geom)[0])[0, 0]))
        modes.append(
            {
                "lean": [1 if v >= 0 else -1 for v in q[3:] - sol.rho],
                "elevation": [1 if v >= 0 else -1 for v in sol.h],
                "det_sign": int(np.sign(det)) or 1,
                "working_side": s > 0,
                "upright": bool(kin.rotation(mu[3:])[2, 2] > 0),
            }
        )
        poses.append(mu)
    return poses, modes
