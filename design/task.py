"""Tasks a design must reach, each with its own certificate (SPEC section 7, "Sizing for a task").

A task is a set of poses with orientation in every pose: a box held at orientations, a
path sampled in time, a list of poses, or the union of several. Every task offers

- ``seed_poses()``: a small set to start the sizing's active set from;
- ``scan_poses()``: the full scan (the box grid, every path sample, every pose);
- ``certify(geom)``: the worst margin per limit over the whole continuous task, where
  it occurs, and (along a path) every crossing of the forward singularity, for the robot
  of ``geom`` (``robot_of``) and its limits (its ``limits()`` by default);
- ``describe()``: what a design file records as "certified for".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from rprs.dynamics.params import Box
from rprs.dynamics.robot import Robot, robot_of
from rprs.util.runtime import memo

from .workspace import (
    EXACT,
    N_XY,
    N_Z,
    SAMPLED,
    Report,
    Worst,
    box_poses,
    check_box,
    leg_fields,
    orientation_rows,
    worst_over_poses,
)

if TYPE_CHECKING:
    from rprs.dynamics.paths import ReferencePath

SAMPLE_PERIOD = 0.01  # s: SPEC asks at least one sample per 10 ms of path time,
POSITION_STEP = 1e-3  # m: and per 1 mm of position change,
ANGLE_STEP = math.radians(0.5)  # rad: or 0.5 deg of orientation change, whichever is denser
MAX_PATH_SAMPLES = 5_000_000  # samples of one path's certificate at most (its times and s, 8 bytes each, kept)
PIECE = 1 << 16  # samples judged at once: the certificate's memory is bounded whatever the path's length
_SPLIT_BLOCK = 1024  # intervals of the 10 ms grid that sample_times splits at once
_MIN_INTERVAL = 1e-9  # s: sample_times splits no interval below this (a path that jumps)
_GOLDEN = (math.sqrt(5) - 1) / 2


class Task(Protocol):
    """What every task offers (BoxTask, PoseTask, PathTask, UnionTask): see the module's docstring."""

    def seed_poses(self) -> np.ndarray: ...

    def scan_poses(self) -> np.ndarray: ...

    def certify(self, geom, limits=None) -> Report: ...

    def describe(self) -> dict: ...

    @property
    def label(self) -> str: ...


@dataclass(frozen=True)
class BoxTask:
    """Every position of a box, held at each orientation (rows of [alpha, beta, gamma], rad).

    ``n`` is the scan grid's points per axis (``scan_poses``); ``n_xy`` and ``n_z`` the
    certificate's dense scan of the limits a robot has no closed form for (``check_box``).
    """

    box: Box
    orientations: np.ndarray | None = None
    n: int = 11  # scan grid points per axis, faces, edges and corners included
    n_xy: int = N_XY
    n_z: int = N_Z

    def __post_init__(self):
        object.__setattr__(self, "orientations", orientation_rows(self.orientations))

    def seed_poses(self) -> np.ndarray:
        # Corners, edge midpoints, face centres and the centre: where elevation, stroke and
        # (at zero tilt) the singularity bind. The certificate adds whatever else breaks.
        return box_poses(self.box, self.orientations, 3)

    def scan_poses(self) -> np.ndarray:
        return box_poses(self.box, self.orientations, self.n)

    def certify(self, geom, limits=None) -> Report:
        return check_box(geom, self.box, self.orientations, limits, self.n_xy, self.n_z)

    def describe(self) -> dict:
        assert self.orientations is not None  # __post_init__ made it rows of angles
        return {"kind": "box", "box": self.box.as_dict(), "orientations_rad": self.orientations.tolist()}

    @property
    def label(self) -> str:
        b = self.box
        assert self.orientations is not None  # __post_init__ made it rows of angles
        return (
            f"box x [{b.xmin:g}, {b.xmax:g}] y [{b.ymin:g}, {b.ymax:g}] z [{b.zmin:g}, {b.zmax:g}] m "
            f"at {len(self.orientations)} orientation(s)"
        )


@dataclass(frozen=True)
class PoseTask:
    """A list of poses (n, 6), each to be reached as it is (no motion between them is implied)."""

    poses: np.ndarray
    name: str = "poses"

    def __post_init__(self):
        p = np.atleast_2d(np.asarray(self.poses, dtype=float))
        if p.ndim != 2 or p.shape[1] != 6 or len(p) == 0 or not np.all(np.isfinite(p)):
            raise ValueError("a pose task needs rows of six finite numbers [X Y Z ALPHA BETA GAMMA] (m, rad)")
        object.__setattr__(self, "poses", p)

    def seed_poses(self) -> np.ndarray:
        return self.poses if len(self.poses) <= 400 else self.poses[:: math.ceil(len(self.poses) / 400)]

    def scan_poses(self) -> np.ndarray:
        return self.poses

    def certify(self, geom, limits=None) -> Report:
        return worst_over_poses(self.poses, geom, limits, method=EXACT)  # the poses are the whole task

    def describe(self) -> dict:
        return {"kind": "poses", "name": self.name, "poses": self.poses.tolist()}

    @property
    def label(self) -> str:
        return f"{len(self.poses)} poses ({self.name})"


def sample_times(
    path: ReferencePath,
    period: float = SAMPLE_PERIOD,
    position_step: float = POSITION_STEP,
    angle_step: float = ANGLE_STEP,
    cap: int = MAX_PATH_SAMPLES,
) -> np.ndarray:
    """The times (s) at which a path is certified: at most ``period`` apart, and at most
    ``position_step`` (m) or ``angle_step`` (rad) of pose change apart (SPEC section 7).

    The uniform grid at ``period`` comes first, and stays where it is dense enough (as on the
    paper's slow paths). Every interval is then split into as many equal parts as its pose
    change asks, again until none asks more. An interval's change is the larger of the chord
    between its two samples and the faster end's speed (|dmu| of the path) times its length,
    for the position (the norm over X, Y, Z) and for the orientation (the norm over the three
    angles). An interval shorter than 1 ns is split no further: the path jumps there. The grid
    is built a piece at a time, so memory stays bounded; ValueError if it would pass ``cap``
    samples.
    """
    duration = float(path.duration)
    n = int(math.ceil(duration / period - 1e-9)) + 1
    if n > cap:
        raise ValueError(_too_many(path, n, period, position_step, angle_step, cap))
    base = np.linspace(0.0, duration, n)
    # A first count from the grid alone refuses a task that needs too many before any is kept.
    first = 1
    for a in range(0, n - 1, _SPLIT_BLOCK):
        t = base[a : a + _SPLIT_BLOCK + 1]
        mu, dmu, _ = path(t)
        first += int(_parts(t, mu, dmu, position_step, angle_step).sum())
    if first > cap:
        raise ValueError(_too_many(path, first, period, position_step, angle_step, cap))
    pieces, total = [base[:1]], 1
    for a in range(0, n - 1, _SPLIT_BLOCK):
        piece = _split(path, base[a : a + _SPLIT_BLOCK + 1], position_step, angle_step, cap - total)
        if piece is None:
            raise ValueError(_too_many(path, cap + 1, period, position_step, angle_step, cap))
        pieces.append(piece[1:])
        total += len(piece) - 1
    return np.concatenate(pieces)


def _too_many(path, need, period, position_step, angle_step, cap) -> str:
    return (
        f"the {path.name} ({path.duration:g} s) needs at least {need:,} samples to be certified (one per "
        f"{period * 1e3:g} ms and per {position_step * 1e3:g} mm or {math.degrees(angle_step):g} deg of pose change), "
        f"more than the {cap:,} a certificate takes; certify a shorter or slower path"
    )


def _split(path, t, position_step, angle_step, room) -> np.ndarray | None:
    """``sample_times`` on one piece of the grid (both ends kept); None past ``room`` more samples."""
    mu, dmu, _ = path(t)
    while True:  # each pass at least halves every interval it splits, none below 1 ns: this ends
        k = _parts(t, mu, dmu, position_step, angle_step)
        i = np.flatnonzero(k > 1)
        if not len(i):
            return t
        reps = k[i] - 1
        extra = int(reps.sum())
        if len(t) - 1 + extra > room:
            return None
        j = np.arange(1, extra + 1) - np.repeat(np.cumsum(reps) - reps, reps)  # 1 .. k - 1 in each interval
        new = np.repeat(t[i], reps) + np.repeat(t[i + 1] - t[i], reps) * j / np.repeat(k[i], reps)
        m2, d2, _ = path(new)
        at = np.repeat(i + 1, reps)
        t, mu, dmu = np.insert(t, at, new), np.insert(mu, at, m2, axis=0), np.insert(dmu, at, d2, axis=0)


def _parts(t, mu, dmu, position_step, angle_step) -> np.ndarray:
    """Into how many equal parts each interval of the samples must be split (1: none)."""
    dt = np.diff(t)
    change = []
    for cols, step in ((slice(0, 3), position_step), (slice(3, 6), angle_step)):
        chord = np.linalg.norm(np.diff(mu[:, cols], axis=0), axis=1)
        speed = np.linalg.norm(dmu[:, cols], axis=1)
        change.append(np.maximum(chord, np.maximum(speed[:-1], speed[1:]) * dt) / step)
    ratio = np.maximum(*change)
    ratio = np.where(np.isfinite(ratio), ratio, 1.0)  # a pose that is not finite is the margins' to judge
    finest = np.maximum(np.floor(dt / _MIN_INTERVAL), 1.0)
    return np.clip(np.ceil(ratio), 1.0, finest).astype(np.int64)  # a still interval is one part


@dataclass(frozen=True, eq=False)
class PathTask:
    """A path followed in time, certified continuously: dense samples, then every local minimum refined.

    The samples (``times``, from ``sample_times``) are at most ``sample_period`` (10 ms at most,
    SPEC) apart, and at most 1 mm or 0.5 deg of pose change apart, whichever is denser. Every
    column of every margin of the design's robot (per leg and side, per pair of legs, and s:
    ``series``) is sampled; each local minimum is refined between its neighbours by
    golden-section search on the path itself. Each sign change of s between
    two samples is a crossing of the forward singularity, and so are the two ends of a dip of
    s below zero between positive samples (a refined minimum) or of a rise above zero between
    negative ones (a refined maximum). The samples are judged a piece at a time, so memory
    stays bounded however many there are.
    """

    path: ReferencePath
    sample_period: float = SAMPLE_PERIOD
    seed_period: float = 0.5  # s between the poses the sizing starts from
    refine_iterations: int = 48
    times: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        if not (0 < self.sample_period <= SAMPLE_PERIOD):
            raise ValueError(f"a path is certified with at least one sample per {SAMPLE_PERIOD * 1e3:g} ms")
        object.__setattr__(self, "times", sample_times(self.path, self.sample_period))

    def poses_at(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if t.ndim != 1 or len(t) <= PIECE:
            return self.path(t)[0]
        return np.concatenate([self.path(t[a : a + PIECE])[0] for a in range(0, len(t), PIECE)])

    def seed_poses(self) -> np.ndarray:
        n = int(math.ceil(self.path.duration / self.sample_period - 1e-9)) + 1
        every = max(1, int(round(self.seed_period / self.sample_period)))
        return self.poses_at(np.linspace(0.0, self.path.duration, n)[::every])

    def scan_poses(self) -> np.ndarray:
        return self.poses_at(self.times)

    def describe(self) -> dict:
        return {**self.path.describe(), "sample_period": self.sample_period}

    @property
    def label(self) -> str:
        d = self.path.describe()
        extra = ", ".join(f"{k} {v:g}" for k, v in d.items() if k in ("omega", "orientation_scale"))
        return f"the {self.path.name}" + (f" ({extra})" if extra else "")

    def certify(self, geom, limits=None) -> Report:
        robot = robot_of(geom)
        limits = limits or robot.limits()
        S = series(robot)
        t = self.times
        n = len(t)
        s = np.empty(n)  # s at every sample, for the crossings
        found: list[list[np.ndarray]] = [[] for _ in S.keys]  # per series, its local minima's sample indices
        changes = []  # i where s changes sign between samples i and i + 1
        sample_worst = None
        for a in range(0, n, PIECE):
            b = min(a + PIECE, n)
            lo, hi = max(a - 1, 0), min(b + 1, n)  # a neighbour on each side, to judge the piece's own ends
            mu = self.poses_at(t[lo:hi])
            m = robot.margins(mu, geom, limits)
            V = S.values(m)
            own = slice(a - lo, b - lo)
            s[a:b] = m["singularity"][own] + limits.s_min
            for c in range(len(S.keys)):
                k = _local_minima(V[:, c]) + lo
                found[c].append(k[(k >= a) & (k < b)])
            sv = m["singularity"] + limits.s_min
            k = np.flatnonzero(np.sign(sv[1:]) * np.sign(sv[:-1]) < 0) + lo
            changes.append(k[(k >= a) & (k < b)])
            piece = worst_over_poses(mu[own], geom, limits, times=t[a:b], margins={key: v[own] for key, v in m.items()})
            sample_worst = piece if sample_worst is None else _earliest_worst(sample_worst, piece)
        assert sample_worst is not None  # a path has one sample at least
        # Candidates, series by series in order of time: the order in which ties are settled.
        code = np.concatenate([np.full(sum(len(k) for k in f), c) for c, f in enumerate(found)]).astype(int)
        k = np.concatenate([np.concatenate(f) for f in found]).astype(int)
        rise = S.sign[code] < 0
        keep = ~rise | (s[k] < 0)  # a maximum of s matters only below zero: it may rise above it between samples
        code, k, rise = code[keep], k[keep], rise[keep]
        tm, value = self._refine(code, t[np.maximum(k - 1, 0)], t[np.minimum(k + 1, n - 1)], geom, limits)
        evaluations = n + len(code) * (self.refine_iterations + 2)
        worst = dict(sample_worst.worst)
        for name in robot.limit_names:
            sel = np.flatnonzero(np.isin(code, S.codes[name]))
            if len(sel):
                j = sel[int(np.argmin(value[sel]))]
                if value[j] < worst[name].margin:
                    legs = leg_fields(S.legs[code[j]])
                    worst[name] = Worst(float(value[j]), self.poses_at(tm[j]), time=float(tm[j]), **legs)
        # Crossings: every sign change between samples, and both ends of a refined dip (or rise) of s
        # through zero between samples on the other side of it.
        k = np.concatenate(changes).astype(int)
        brackets = [(t[k], t[k + 1], s[k])]
        sing = S.key[code] == "singularity"
        s_m = np.where(rise, -value, value) + limits.s_min  # s at the refined extremum
        i = np.searchsorted(t, tm)
        inner = sing & (i > 0) & (i < n)
        i = np.clip(i, 1, n - 1)
        lone = inner & (np.sign(s[i - 1]) * np.sign(s_m) < 0) & (np.sign(s[i]) * np.sign(s_m) < 0)
        brackets += [(t[i - 1][lone], tm[lone], s[i - 1][lone]), (tm[lone], t[i][lone], s_m[lone])]
        lo_t, hi_t, s_lo = (np.concatenate(x) for x in zip(*brackets))
        crossings = self._roots(lo_t, hi_t, s_lo, geom, limits)
        method = dict.fromkeys(robot.limit_names, SAMPLED)
        return Report(worst, evaluations, sorted({float(x) for x in crossings}), method=method)

    def _refine(self, code, a, b, geom, limits):
        """Golden-section search on every candidate bracket [a, b] at once: (t_min, value_min) arrays.

        ``code`` names each candidate's series (``Series``); the series of sign -1 (s's maxima)
        is searched, and returned, negated.
        """
        if not len(code):
            return np.zeros(0), np.zeros(0)
        robot = robot_of(geom)
        S = series(robot)

        def f(tt):
            out = np.empty(len(tt))
            for p in range(0, len(tt), PIECE):  # bounded memory however many candidates
                q = slice(p, p + PIECE)
                v = S.values(robot.margins(self.poses_at(tt[q]), geom, limits))
                out[q] = v[np.arange(len(v)), code[q]]
            return out

        x1, x2 = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
        f1, f2 = f(x1), f(x2)
        best_t, best_v = np.where(f1 < f2, x1, x2), np.minimum(f1, f2)
        for _ in range(self.refine_iterations):
            left = f1 < f2  # the minimum lies in [a, x2]
            b = np.where(left, x2, b)
            a = np.where(left, a, x1)
            x1n = np.where(left, b - _GOLDEN * (b - a), x2)
            x2n = np.where(left, x1, a + _GOLDEN * (b - a))
            fn = f(np.where(left, x1n, x2n))
            f1, f2 = np.where(left, fn, f2), np.where(left, f1, fn)
            x1, x2 = x1n, x2n
            better = np.minimum(f1, f2) < best_v
            best_t = np.where(better, np.where(f1 < f2, x1, x2), best_t)
            best_v = np.minimum(best_v, np.minimum(f1, f2))
        return best_t, best_v

    def _roots(self, a, b, sa, geom, limits):
        """The zero of s in each bracket [a, b] (s of sign sa at a, of the other sign at b), by bisection to 1 ns."""
        if not len(a):
            return np.zeros(0)
        robot = robot_of(geom)
        a, b = a.astype(float), b.astype(float)
        for _ in range(int(math.ceil(math.log2(self.sample_period / 1e-9)))):
            mid = 0.5 * (a + b)
            sm = robot.margins(self.poses_at(mid), geom, limits)["singularity"] + limits.s_min
            same = np.sign(sm) == np.sign(sa)
            a, b = np.where(same, mid, a), np.where(same, b, mid)
        return 0.5 * (a + b)


@dataclass(frozen=True, eq=False)
class Series:
    """The sampled series of a robot's path certificate: every column of every margin key (per leg,
    per pair of legs, per pose) with the limit it belongs to, then s once more (sign -1) for its
    maxima, which can rise above zero between samples below it.

    Attributes
    ----------
    keys : the series' (margin key, column or None)
    key, sign : arrays of each series' key and sign (+1, or -1 for s's maxima)
    legs : the legs of each series' column (1-based tuples, None for a key of one value a pose)
    codes : limit -> the series (indices) of that limit, s's maxima left out
    """

    keys: list
    key: np.ndarray
    sign: np.ndarray
    legs: list
    codes: dict

    def values(self, m: dict[str, np.ndarray]) -> np.ndarray:
        """The margins at n poses as the columns of the series, each signed: (n, len(keys))."""
        cols = [m[key] if col is None else m[key][:, col] for key, col in self.keys]
        return np.stack(cols, axis=1) * self.sign


@memo
def series(robot: Robot) -> Series:
    """The path certificate's series of a robot, in the order of its ``margin_keys`` (ties settle in it)."""
    keys, legs = [], []
    limit: list[str | None] = []  # each series' limit; None for s's maxima, in no limit's codes
    for key, (name, cols) in robot.margin_keys.items():
        if key == "singularity":
            continue
        for c, leg in enumerate(cols) if cols is not None else [(None, None)]:
            keys.append((key, c))
            legs.append(leg)
            limit.append(name)
    keys += [("singularity", None), ("singularity", None)]
    legs += [None, None]
    limit += ["singularity", None]
    codes = {name: [c for c, x in enumerate(limit) if x == name] for name in robot.limit_names}
    sign = np.r_[np.ones(len(keys) - 1), -1.0]
    return Series(keys, np.array([k for k, _ in keys]), sign, legs, codes)


def _earliest_worst(first: Report, then: Report) -> Report:
    """The worst of two pieces' samples per limit, the earlier piece's on a tie (as one argmin would)."""
    return Report({k: then.worst[k] if then.worst[k].margin < w.margin else w for k, w in first.worst.items()})


def _local_minima(v: np.ndarray) -> np.ndarray:
    """Indices of the local minima of a sampled series, ends included, plateaus once."""
    if len(v) == 1:
        return np.array([0])
    left = np.r_[np.inf, v[:-1]]
    right = np.r_[v[1:], np.inf]
    return np.flatnonzero((v < left) & (v <= right))


@dataclass(frozen=True, eq=False)
class UnionTask:
    """Several tasks at once: a design certified for the union is certified for each."""

    tasks: tuple[Task, ...]

    def seed_poses(self) -> np.ndarray:
        return np.concatenate([t.seed_poses() for t in self.tasks])

    def scan_poses(self) -> np.ndarray:
        return np.concatenate([t.scan_poses() for t in self.tasks])

    def certify(self, geom, limits=None) -> Report:
        reports = [t.certify(geom, limits) for t in self.tasks]
        out = reports[0]
        for r in reports[1:]:
            out = out.merged(r)
        return out

    def describe(self) -> dict:
        return {"kind": "union", "tasks": [t.describe() for t in self.tasks]}

    @property
    def label(self) -> str:
        return " and ".join(t.label for t in self.tasks)


__all__ = [
    "Task",
    "BoxTask",
    "PoseTask",
    "PathTask",
    "UnionTask",
    "sample_times",
    "SAMPLE_PERIOD",
    "POSITION_STEP",
    "ANGLE_STEP",
    "MAX_PATH_SAMPLES",
]
