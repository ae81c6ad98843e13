"""A whole joint log of the 3-RPRS followed by Newton continuation (``fk_track``).

A sequential predictor on a coarse, adaptive subsample, then one batched Newton (chord)
solve over every sample in between, from cubic Hermite starts. Wherever the branch is
ambiguous (near the forward singularity, or when Newton does not converge) it goes sample
by sample and, closest to the singularity, asks ``fk_all`` for every mode and keeps the one
nearest the predicted pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .fk_closure import fk, fk_all
from .fk_modes import (
    TOL,
    TOL_OK,
    AssemblyMode,
    FKError,
    canonical,
    distance,
    eval1,
    evaln,
    lean_of,
    mode1,
    mode_from_code,
    modes_n,
    newton1,
    wrap,
)
from .params import Geometry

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
            mu[3:] = ref[3:] + wrap(mu[3:] - ref[3:])
        code, s = mode1(mu.tolist(), self.Q[k].tolist(), self.geom)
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
        lean = lean_of(code0)
        ev = eval1(self.mu[k].tolist(), Q[k].tolist(), lean, geom)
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
            mu, norm, _, J = newton1(pred, Q[k2], lean, geom)
            ok, e = norm <= TOL_OK, math.inf
            if ok:
                mu = np.array(mu)
                code, s2 = mode1(mu, Q[k2], geom, J if lean == (1.0, 1.0, 1.0) else None)
                e = float(distance(mu, pred, geom))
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
        codes, sv = modes_n(mu, q, geom)
        bad = (norm > TOL_OK) | (distance(mu, start, geom) > E_MAX) | (codes != code0) | (np.abs(sv) < S_BATCH)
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
        lean = lean_of(int(self.code[prev]))
        pred = 2 * self.mu[prev] - self.mu[j - 2] if j >= 2 and self.code[j - 2] >= 0 else self.mu[prev]
        # To the rounding floor: near the singularity the pose error is the residual times cond J.
        mu, norm, _, J = newton1(pred, Q[j], lean, geom, tol=1e-15)
        mu = np.array(mu)
        code, s = -1, math.nan
        if norm <= TOL_OK:
            code, s = mode1(mu, Q[j], geom, J if lean == (1.0, 1.0, 1.0) else None)
        # In doubt: Newton failed, the mode changed, or the two modes that merge at s = 0 are close.
        sure = (
            code == self.code[prev]
            and abs(s) >= max(S_FULL, 10 * abs(s - self.s[prev]))
            and float(distance(mu, pred, geom)) <= E_MAX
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
                before = mode_from_code(int(self.code[prev]))
                same = [c.pose for c in sols if c.mode == before]
                mu = _nearest(np.array(same or cands), self.mu[prev], geom)[0]
            code, _ = mode1(mu, Q[j], geom)
            mu, norm, _, _ = newton1(mu, Q[j], lean_of(code), geom, tol=1e-15)
            mu = np.array(mu)
            code, s = mode1(mu, Q[j], geom)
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
    ev = evaln(mu, q, lean, geom, jac=False)
    F, norm = ev.F, ev.norm
    active = np.flatnonzero(norm > TOL)
    for _ in range(max_iter):
        if not len(active):
            break
        trial = mu[active] - np.einsum("nij,nj->ni", Ji[active], F[active])
        et = evaln(trial, q[active], lean, geom, jac=False)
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
    dist = distance(both, ref, geom)
    i = int(np.argmin(dist))
    best = both[i].copy()
    best[3:] = ref[3:] + wrap(best[3:] - ref[3:])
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
    poses[solved, 3:] = canonical(poses[solved, 3:])
    c = t.code[solved]
    changed, resumed = np.zeros(len(c), dtype=bool), np.ones(len(c), dtype=bool)
    changed[1:], resumed[1:] = c[1:] != c[:-1], np.diff(solved) > 1
    modes = [(int(k), mode_from_code(int(code))) for k, code, e in zip(solved, c, changed | resumed) if e]
    return FKTrack(
        poses,
        t.s,
        t.res,
        [int(k) for k in solved[changed]],
        [int(k) for k in np.flatnonzero(t.code < 0)],
        modes,
        t.full,
    )


__all__ = [
    "BLOCK",
    "E_MAX",
    "E_TARGET",
    "FKTrack",
    "K_MAX",
    "K_MIN",
    "K_START",
    "SEQ_MIN",
    "S_BATCH",
    "S_FULL",
    "fk_track",
]
