"""Every assembly mode of the 3-RPRS for given joints (``fk_all``), and one of them (``fk``).

Leg i's spherical joint sweeps a circle of radius l in its arm's vertical plane (link angle
phi_i); for a pivot leg's phi_i the two partner angles follow in closed form, on one of two
branches each, and the distance left between the partners' joints must match the platform's
(the closure univariate of Nag et al.). The search is vectorised over the three pivot legs and
the four branches at once: the residual is sampled on every interval where the closed forms
exist, its sign changes are refined together by regula falsi, and the candidates are polished
together by Newton on IK(mu) = q and labelled with their assembly mode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from .fk_modes import (
    TOL,
    FKError,
    FKSolution,
    canonical,
    distance,
    evaln,
    mode_from_code,
    modes_n,
    polish,
    poses_from_points,
    take,
    wrap,
)
from .params import Geometry

# fk_all samples the univariate at most this far apart in the link angle (rad), mid-interval.
GRID_STEP = math.radians(0.5)


# fk_all looks for a near-singular pose's twins (|s| < S_TWIN) this far along J's null direction.
S_TWIN = 1e-2


_TWIN_STEPS = np.array([-3e-3, -1e-3, -3e-4, -1e-4, 1e-4, 3e-4, 1e-3, 3e-3])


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
    d[..., 3:] = wrap(d[..., 3:])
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
    mu0 = poses_from_points(pts, geom)
    ev = evaln(mu0, q, lean, geom)
    # Every pivot leg finds every closure: polish each pose once.
    first = _unique(mu0, ev.norm)
    mu0, lean, ev = mu0[first], lean[first], take(ev, first)
    mu, norm, iters, ev = polish(mu0, q, lean, geom, tol, ev)
    ok = np.flatnonzero(norm < max(tol, 1e-11))
    mu, norm, iters, lean, mu0, ev = mu[ok], norm[ok], iters[ok], lean[ok], mu0[ok], take(ev, ok)
    codes, s = modes_n(mu, q, geom, ev, lean)
    # Near the forward singularity modes come in close pairs (a fold), or threes at zero tilt on
    # |P_xy| = r, down to a micro-radian apart in every link angle: no grid parts them. They lie
    # along the direction J cannot see, so Newton starts there from each near-singular pose.
    near = np.flatnonzero(np.abs(s) < S_TWIN)
    if len(near):
        assert ev.J is not None  # polish evaluates with the Jacobian
        v = np.linalg.svd(ev.J[near])[2][:, -1, :]
        starts = (mu[near, None, :] + _TWIN_STEPS[None, :, None] * v[:, None, :]).reshape(-1, 6)
        tl = np.repeat(lean[near], len(_TWIN_STEPS), axis=0)
        mt, nt, it, et = polish(starts, q, tl, geom, tol)
        good = np.flatnonzero(nt < max(tol, 1e-11))
        if len(good):
            ct, _ = modes_n(mt[good], q, geom, take(et, good), tl[good])
            mu, norm, iters = np.r_[mu, mt[good]], np.r_[norm, nt[good]], np.r_[iters, it[good]]
            lean, mu0, codes = np.r_[lean, tl[good]], np.r_[mu0, starts[good]], np.r_[codes, ct]
    mu[:, 3:] = canonical(mu[:, 3:])
    keep = _unique(mu, norm, codes)
    out = [FKSolution(mu[i], mode_from_code(int(codes[i])), float(norm[i]), int(iters[i]), mu0[i]) for i in keep]
    return sorted(out, key=lambda s: (not s.mode.working, -s.pose[2], tuple(np.round(s.pose, 9))))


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
    dist = distance(np.array([s.pose for s in admissible]), ref, geom)
    return admissible[int(np.argmin(dist))]


def _home_start(q, geom: Geometry) -> np.ndarray:
    """A zero-tilt pose whose strokes and yaw resemble q: rho_i = r at the centre."""
    w = np.clip(q[3:] - geom.r, 0.05 * geom.l, 0.95 * geom.l)
    z = geom.delta + float(np.mean(np.sqrt(geom.l**2 - w**2)))
    yaw = float(np.angle(np.mean(np.exp(1j * (q[:3] - np.asarray(geom.psi))))))
    return np.array([0.0, 0.0, z, yaw, 0.0, 0.0])


__all__ = ["GRID_STEP", "S_TWIN", "fk", "fk_all"]
