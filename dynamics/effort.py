"""Actuator efforts along a task: rho(t) = J^-T (M mu_ddot + C mu_dot + g) of the nominal plant, any robot.

SPEC section 7: the nominal plant has the robot's default inertias (Table 2 for the
3-RPRS), no payload and no friction unless asked, and the efforts are taken at the control
period Ts from the path's analytic derivatives. The peak torque is the largest |rho_i| over
time and the robot's revolute joints (N m), the peak force the largest over its prismatic
joints (N); a robot without joints of a kind (the 6-UPS has no revolute joint) has no such peak.

``efforts`` evaluates the robot's compiled inverse dynamics (``equations.library``, the
robot's default formulation, its design's layout) as one mapped call over designs x
samples (the geometry is an input of the compiled model), cut into blocks of samples only
to bound memory: there is no loop over designs.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from rprs.util.runtime import memo

from .params import TS, Friction
from .paths import check_times
from .robot import get, robot_of

if TYPE_CHECKING:
    from .paths import ReferencePath

BLOCK = 1 << 16  # columns (designs x samples) per mapped call
CHUNK = 1 << 16  # samples of a pose trajectory held at once (pose_chunks): memory bounded, whatever its length
MAX_SAMPLES = 10**10  # control periods of a task at most, as for a simulation (rprs simulate)


@dataclass(frozen=True, eq=False)
class TaskSamples:
    """A pose trajectory with its rates and accelerations, each (N, 6), at times t (N,), SI."""

    t: np.ndarray
    mu: np.ndarray
    dmu: np.ndarray
    ddmu: np.ndarray

    @staticmethod
    def from_path(path: ReferencePath, Ts: float = TS) -> TaskSamples:
        """Samples of a path (rprs.dynamics.paths) at the control period, from its analytic derivatives.

        A path's ``knots`` (s), where its acceleration may jump (the polygon's blends), are
        samples too: with both one-sided limits, from ``path.at(t, side)``, where the path
        offers them and they differ (a knot at an end of the task keeps the side within it),
        so that no sample has an acceleration that no instant of the motion has. A path
        without ``at`` (a C2 trajectory, whose knots are its own samples) gives one sample there.
        ``path_chunks`` gives the same samples a piece at a time.
        """
        return TaskSamples.concatenate(list(path_chunks(path, Ts)))

    @staticmethod
    def from_poses(table: np.ndarray, Ts: float = TS) -> TaskSamples:
        """From a pose file (``paths.read_poses``): with a T column, a cubic spline through the poses,
        sampled at Ts and at every pose's own time (rates and accelerations from the spline);
        without one, each pose held still. ``pose_chunks`` gives the same samples a piece at a time."""
        return TaskSamples.concatenate(list(pose_chunks(table, Ts)))

    @staticmethod
    def concatenate(parts) -> TaskSamples:
        """One task from consecutive pieces of it."""
        return TaskSamples(*(np.concatenate([getattr(p, k) for p in parts]) for k in ("t", "mu", "dmu", "ddmu")))

    def __len__(self) -> int:
        return len(self.t)


def check_pose_table(table: np.ndarray, Ts: float = TS) -> np.ndarray:
    """The pose table (``paths.read_poses``) as floats, or ValueError: its shape, its times, the bound.

    A timed table may span at most MAX_SAMPLES control periods.
    """
    table = np.asarray(table, dtype=float)
    if table.ndim != 2 or table.shape[1] not in (6, 7) or len(table) == 0:
        raise ValueError("a pose table has rows of X Y Z ALPHA BETA GAMMA, with the time T first if timed")
    if table.shape[1] == 7:
        T = table[:, 0]
        if len(T) < 2:
            raise ValueError("a timed pose file needs at least two rows")
        check_times(T)
        span = float(T[-1] - T[0])
        if span / Ts > MAX_SAMPLES:
            raise ValueError(
                f"the poses span {span:g} s, {span / Ts:.3g} samples at {Ts * 1e3:g} ms; efforts are taken "
                f"over at most {MAX_SAMPLES:.0e} samples (about {int(MAX_SAMPLES * TS / 86400)} days at 1 ms), "
                "as simulate runs at most that many steps"
            )
    return table


def path_chunks(path: ReferencePath, Ts: float = TS, chunk: int = CHUNK) -> Iterator[TaskSamples]:
    """The samples of ``TaskSamples.from_path``, at most about ``chunk`` control periods at a time, in order.

    Memory stays bounded however long the path; more than MAX_SAMPLES is a ValueError, raised at once.
    """
    n = math.floor(path.duration / Ts + 1e-9) + 1  # the grid; a path's end off it is a knot (below)
    if n > MAX_SAMPLES:
        raise ValueError(
            f"the task spans {path.duration:g} s, {n:.3g} samples at {Ts * 1e3:g} ms; efforts are taken over at most "
            f"{MAX_SAMPLES:.0e} samples (about {int(MAX_SAMPLES * TS / 86400)} days at 1 ms), as simulate runs "
            "at most that many steps"
        )
    end = max(float(path.duration), (n - 1) * Ts)
    knots = np.asarray(getattr(path, "knots", ()), dtype=float).ravel()
    knots = np.unique(knots[(knots >= 0.0) & (knots <= end)])

    def pieces():
        for a in range(0, n, chunk):
            b = min(a + chunk, n)
            hi = b * Ts if b < n else math.inf
            yield _sampled(path, np.arange(a, b) * Ts, knots[(knots >= a * Ts) & (knots < hi)], end)

    return pieces()


def _sampled(path, t: np.ndarray, knots: np.ndarray, end: float) -> TaskSamples:
    """The path at the times t and, with both one-sided limits where it offers them, at the knots among them."""
    mu, dmu, ddmu = path(t)
    if not len(knots):
        return TaskSamples(t, mu, dmu, ddmu)
    at = getattr(path, "at", None)
    if at is None:
        parts = [(knots, *path(knots))]
    else:
        before, after = knots[knots > 0.0], knots[knots < end]
        left, right = at(before, -1), at(after, +1)
        # One sample where the two sides agree (the acceleration does not jump there).
        same = np.zeros(len(before), dtype=bool)
        both = np.isin(before, after)
        k = np.searchsorted(after, before[both])
        same[both] = np.all([np.all(x[both] == y[k], axis=-1) for x, y in zip(left, right)], axis=0)
        parts = [(before[~same], *(x[~same] for x in left)), (after, *right)]
    on_knot = np.isin(t, knots)  # a grid sample at a knot is replaced by the knot's own samples
    parts.insert(0, (t[~on_knot], mu[~on_knot], dmu[~on_knot], ddmu[~on_knot]))
    tt = np.concatenate([p[0] for p in parts])
    order = np.argsort(tt, kind="stable")  # at a knot, the limit from before comes first
    return TaskSamples(tt[order], *(np.concatenate([p[k] for p in parts])[order] for k in (1, 2, 3)))


def pose_chunks(table: np.ndarray, Ts: float = TS, chunk: int = CHUNK) -> Iterator[TaskSamples]:
    """The samples of a pose table (``paths.read_poses``), at most about ``chunk`` at a time, in order of time.

    With a T column the table is a trajectory (``rprs.dynamics.trajectory``: its C2 interpolant, at
    rest at both ends, with time from 0 at its first pose), sampled as ``path_chunks`` samples a path:
    at every control period and at each pose's own time, so that every pose of the file is a sample
    whatever the spacing of the times. Without one, each pose is held still (rates and accelerations
    zero, t = 0). Memory stays bounded however long the task. A table that is no task (more than
    MAX_SAMPLES, times that do not rise, a span under two control periods) is a ValueError, raised at once.
    """
    table = check_pose_table(table, Ts)
    if table.shape[1] == 7:
        from .trajectory import Trajectory

        return path_chunks(Trajectory.from_samples(table[:, 0], table[:, 1:], name="poses"), Ts, chunk)
    return (
        TaskSamples(np.zeros(len(mu)), mu, np.zeros_like(mu), np.zeros_like(mu))
        for mu in (table[a : a + chunk] for a in range(0, len(table), chunk))
    )


@dataclass
class Efforts:
    """Joint efforts of D designs along a task: per joint of the robot, in its order (N m for a revolute
    joint, N for a prismatic one; the 3-RPRS's theta_1..3 then d_1..3).

    peak, peak_time, rms are (D, 6); rho is (D, N, 6) when kept; ``robot`` names the robot.
    """

    peak: np.ndarray
    peak_time: np.ndarray
    rms: np.ndarray
    rho: np.ndarray | None = None
    robot: str = "rprs"

    def joints_of(self, kind: str) -> list[int]:
        """The columns of the robot's joints of a kind ("revolute" or "prismatic")."""
        return [i for i, k in enumerate(get(self.robot).kinds) if k == kind]

    def has(self, kind: str) -> bool:
        return bool(self.joints_of(kind))

    def _peak_of(self, kind: str, what: str) -> np.ndarray:
        cols = self.joints_of(kind)
        if not cols:
            rob = get(self.robot)
            raise ValueError(
                f"the {rob.title} has no {kind} joint, so no peak {what}: its joints are "
                f"{', '.join(j.name for j in rob.joints)} ({', '.join(sorted(set(rob.kinds)))})"
            )
        return self.peak[:, cols].max(axis=1)

    @property
    def series(self) -> np.ndarray:
        """rho (D, N, 6), as ``efforts(..., keep=True)`` keeps it; ValueError for efforts taken without it."""
        if self.rho is None:
            raise ValueError("these efforts were taken without their series; take them with keep=True")
        return self.rho

    @property
    def peak_torque(self) -> np.ndarray:
        """The SPEC's peak rotary effort per design, N m: max over time and revolute joints of |rho_i|.

        ValueError for a robot with no revolute joint (the 6-UPS).
        """
        return self._peak_of("revolute", "torque")

    @property
    def peak_force(self) -> np.ndarray:
        """The SPEC's peak prismatic effort per design, N: max over time and prismatic joints of |rho_i|.

        ValueError for a robot with no prismatic joint.
        """
        return self._peak_of("prismatic", "force")

    @staticmethod
    def merge(parts: list[Efforts], counts) -> Efforts:
        """The efforts along a whole task from those along its consecutive pieces of ``counts`` samples."""
        peaks = np.stack([e.peak for e in parts])  # (pieces, D, 6)
        k = np.argmax(peaks, axis=0)[None]  # the first piece with the peak: the earliest, as in one call
        n = np.asarray(counts, dtype=float)[:, None, None]
        ms = np.sum(np.stack([e.rms for e in parts]) ** 2 * n, axis=0) / n.sum()
        rho = None if any(e.rho is None for e in parts) else np.concatenate([e.rho for e in parts], axis=1)
        return Efforts(
            np.take_along_axis(peaks, k, axis=0)[0],
            np.take_along_axis(np.stack([e.peak_time for e in parts]), k, axis=0)[0],
            np.sqrt(ms),
            rho,
            parts[0].robot,
        )


def effort_library(robot: str = "rprs", layout=None, compiled: bool = True):
    """The compiled library a robot's efforts come from: its default formulation, for designs of this
    layout (the robot's default layout when None)."""
    from .equations import library

    rob = get(robot)
    if layout is None:
        layout = rob.geometry(**{v.name: v.high for v in rob.variables}).layout
    return library(None, tuple(layout), compiled, rob.name)


@memo
def _mapped(n: int, compiled: bool, robot: str = "rprs", layout=None):
    return effort_library(robot, layout, compiled).functions["inverse_dynamics"].map(n)


def efforts(
    samples: TaskSamples,
    designs,
    inertia=None,
    payload: float = 0.0,
    friction: Friction | None = None,
    keep: bool = False,
    compiled: bool = True,
) -> Efforts:
    """rho(t) of every design at every sample, as mapped compiled calls over designs x samples.

    Parameters
    ----------
    designs : a geometry or a batch of geometries of any robot (``robot_of``)
    inertia, payload : the nominal plant (the robot's default inertia, Table 2 for the 3-RPRS;
        no payload by default)
    friction : None for none (SPEC's default), or a Friction
    keep : keep the whole rho (D, N, 6), else only peaks and RMS
    """
    rob = robot_of(designs)
    # One design gives its own vector (a 3-RPRS slider radius R of its own included); a batch its vectors.
    geos = designs.vectors() if hasattr(designs, "vectors") else designs.vector()[None]
    inertia = rob.inertia() if inertia is None else inertia
    D, N = len(geos), len(samples)
    p = inertia.with_payload(payload).vector()
    fr = (friction or Friction.off()).vector()
    per = max(1, BLOCK // D)  # samples per call
    F = _mapped(D * min(per, N), compiled, rob.name, tuple(designs.layout))
    peak, peak_t = np.zeros((D, 6)), np.zeros((D, 6))
    sq = np.zeros((D, 6))
    rho_all = np.empty((D, N, 6)) if keep else None
    for a in range(0, N, per):
        b = min(a + per, N)
        m = b - a
        cols = D * min(per, N)
        block = [np.zeros((6, cols)) for _ in range(3)]
        for k, x in enumerate((samples.mu, samples.dmu, samples.ddmu)):
            block[k][:, : D * m] = np.tile(x[a:b].T, (1, D))
        G = np.zeros((rob.n_geo, cols))
        G[:, : D * m] = np.repeat(geos.T, m, axis=1)
        if D * m < cols:  # padding columns: any valid design and pose
            G[:, D * m :] = geos[0][:, None]
            for k, x in enumerate((samples.mu, samples.dmu, samples.ddmu)):
                block[k][:, D * m :] = x[a][:, None]
        rho = np.asarray(F(*block, G, p, fr)[1])[:, : D * m].T.reshape(D, m, 6)
        a_rho = np.abs(rho)
        a_rho = np.where(np.isnan(a_rho), np.inf, a_rho)
        j = np.argmax(a_rho, axis=1)  # (D, 6)
        blk_peak = np.take_along_axis(a_rho, j[:, None, :], axis=1)[:, 0, :]
        better = blk_peak > peak
        peak = np.where(better, blk_peak, peak)
        peak_t = np.where(better, samples.t[a:b][j], peak_t)
        sq += np.sum(rho * rho, axis=1)
        if rho_all is not None:  # keep
            rho_all[:, a:b] = rho
    return Efforts(peak, peak_t, np.sqrt(sq / N), rho_all, rob.name)


def first_unreachable(samples, geom, limits=None):
    """(index, its ``PoseReport``) of the first sample that breaks a reach limit of the design's robot, or None."""
    robot = robot_of(geom)
    w = robot.worst_margin(robot.margins(samples.mu, geom, limits))
    bad = np.logical_or.reduce([~(np.asarray(v) >= 0) for v in w.values()])
    if not bad.any():
        return None
    k = int(np.argmax(bad))
    return k, robot.check_pose(samples.mu[k], geom, limits)


def path_efforts(path, geom, inertia=None, payload: float = 0.0, friction: Friction | None = None, limits=None):
    """The joint efforts of one design along a timed path (SPEC's "effort"), a piece at a time.

    Every sample is checked for reach first (``robot.check_pose``): ReachError naming the time, leg and
    limit of the first sample the design cannot take. Returns ``Efforts`` of the one design (peak,
    peak_time, rms per joint; ``peak_torque`` / ``peak_force`` by joint kind).
    """
    from .pose import ReachError

    parts, counts = [], []
    for piece in path_chunks(path):
        bad = first_unreachable(piece, geom, limits)
        if bad is not None:
            k, report = bad
            raise ReachError(report.violations, piece.mu[k], prefix=f"at t = {piece.t[k]:.6g} s: ")
        parts.append(efforts(piece, geom, inertia, payload, friction))
        counts.append(len(piece))
    return Efforts.merge(parts, counts)


__all__ = [
    "first_unreachable",
    "path_efforts",
    "TaskSamples",
    "Efforts",
    "efforts",
    "effort_library",
    "path_chunks",
    "pose_chunks",
    "check_pose_table",
    "TS",
    "CHUNK",
    "MAX_SAMPLES",
]
