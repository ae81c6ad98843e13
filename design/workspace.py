"""Reach of a whole box workspace (SPEC section 7), for any robot.

At each orientation the robot gives the limits it has in closed form
(``Robot.exact_box_margins``: the 3-RPRS's elevation, clearance and stroke, whose extremes
lie at the box's faces, edges and corners). Every other limit (the 3-RPRS's forward
singularity, every limit of the 6-UPS) is certified by a dense scan of the box refined by
local minimisation from the worst points of its margin. A report says which is which
(``Report.method``: "exact" or "sampled" per limit).

The margins of a robot have its own keys (per leg, per pair of legs, per pose);
``Robot.margin_keys`` maps each to its limit and names the legs of each column, so that
everything here is written once, for every robot.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rprs.dynamics.params import Box
from rprs.dynamics.robot import Robot, robot_of

ZERO_ORIENTATION = np.zeros((1, 3))
EXACT, SAMPLED = "exact", "sampled"
# The dense scan of a box at one orientation, and how many of its worst points each margin is refined from.
N_XY, N_Z, REFINE = 81, 5, 5


@dataclass(frozen=True)
class Worst:
    """The least margin to one limit over a workspace or a task, and where it occurs.

    margin is in the limit's unit (rad for angles, m for lengths, unitless for the
    singularity); negative means broken. pose is the 6-vector (m, rad) where it occurs; leg
    is 1-based or None (a limit of the whole platform); ``legs`` names both legs of a limit
    between two legs (a collision), ``leg`` being the first; time (s) is set along a path.
    """

    margin: float
    pose: np.ndarray
    leg: int | None = None
    time: float | None = None
    legs: tuple[int, ...] | None = None

    def as_dict(self) -> dict:
        """margin and pose; leg (legs) for a leg's limit (a pair's), time along a path (left out where
        they do not apply)."""
        out: dict = {"margin": float(self.margin), "pose": [float(v) for v in self.pose]}
        if self.leg is not None:
            out["leg"] = self.leg
        if self.legs is not None:
            out["legs"] = list(self.legs)
        if self.time is not None:
            out["time"] = self.time
        return out


@dataclass(frozen=True)
class Report:
    """Feasibility of a workspace or task: the worst margin for each limit of the robot's ``limit_names``.

    ``crossings`` lists the times (s) at which s(mu) changes sign along a path; ``method``
    says per limit how its worst margin was found: "exact" (a closed form over the box) or
    "sampled" (a dense scan refined at its worst points, or a path's samples refined at
    every local minimum).
    """

    worst: dict[str, Worst]
    evaluations: int = 0
    crossings: list[float] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    method: dict[str, str] = field(default_factory=dict)

    @property
    def feasible(self) -> bool:
        return all(w.margin >= 0 for w in self.worst.values()) and not self.crossings

    @property
    def broken(self) -> list[str]:
        return [name for name, w in self.worst.items() if w.margin < 0]

    def as_dict(self) -> dict:
        out = {
            "feasible": self.feasible,
            "broken": self.broken,
            "worst": {k: w.as_dict() for k, w in self.worst.items()},
            "crossings": list(self.crossings),
            "evaluations": self.evaluations,
        }
        if self.method:
            out["method"] = dict(self.method)
        return out

    def merged(self, other: Report) -> Report:
        """The worst of two reports, limit by limit (a union of workspaces or tasks)."""
        worst = {k: min(self.worst[k], other.worst[k], key=lambda w: w.margin) for k in self.worst}
        method = {
            k: EXACT if self.method.get(k) == other.method.get(k) == EXACT else SAMPLED
            for k in self.worst
            if k in self.method or k in other.method
        }
        return Report(
            worst,
            self.evaluations + other.evaluations,
            sorted(self.crossings + other.crossings),
            self.notes + other.notes,
            method,
        )


BoxReport = Report  # the name the box checks had first


def limit_columns(robot: Robot, m: dict[str, np.ndarray]) -> dict[str, tuple[np.ndarray, list]]:
    """The margins of each limit as columns: limit -> (values (..., columns), the legs of each column).

    The keys of one limit over the same legs (the two sides of a stroke) collapse to their
    least, column by column; keys over other legs add columns. A key of one value a pose is
    one column whose legs are None. Limits whose keys ``m`` lacks are left out.
    """
    keys = robot.margin_keys
    out: dict[str, tuple[np.ndarray, list]] = {}
    for name in robot.limit_names:
        parts = [(np.asarray(m[k]), legs) for k, (limit, legs) in keys.items() if limit == name and k in m]
        if not parts:
            continue
        if all(legs == parts[0][1] for _, legs in parts):
            values = np.minimum.reduce([v for v, _ in parts])
            legs = parts[0][1]
            out[name] = (values[..., None], [None]) if legs is None else (values, list(legs))
        else:
            cols = [v[..., None] if legs is None else v for v, legs in parts]
            out[name] = (np.concatenate(cols, axis=-1), [x for v, legs in parts for x in (legs or [None])])
    return out


def leg_fields(legs) -> dict:
    """``Worst``'s leg and legs for a column's legs: one leg, both legs of a pair, or none."""
    if legs is None:
        return {"leg": None}
    if len(legs) == 1:
        return {"leg": int(legs[0])}
    return {"leg": int(legs[0]), "legs": tuple(int(i) for i in legs)}


def orientation_rows(orientations) -> np.ndarray:
    """Rows of [alpha, beta, gamma] (rad); None means zero orientation only."""
    o = ZERO_ORIENTATION if orientations is None else np.atleast_2d(np.asarray(orientations, dtype=float))
    if o.ndim != 2 or o.shape[-1] != 3 or len(o) == 0 or not np.all(np.isfinite(o)):
        raise ValueError("orientations are rows of three finite angles [alpha, beta, gamma] in rad")
    return o


def exact_margins(geom, box: Box, angles, limits=None) -> dict[str, Worst]:
    """The robot's closed-form worst margins over the box at one orientation (rad), as Worsts.

    ``Robot.exact_box_margins``: the 3-RPRS's elevation, clearance and stroke; none for a
    robot certified by sampling alone.
    """
    robot = robot_of(geom)
    found = robot.exact_box_margins(geom, box, np.asarray(angles, dtype=float), limits or robot.limits())
    return {name: Worst(float(m), np.asarray(pose, dtype=float), leg) for name, (m, pose, leg) in found.items()}


def box_grid(box: Box, n_xy: int, n_z: int) -> np.ndarray:
    """Positions on a grid that includes the box's faces, edges and corners, shape (n_xy, n_xy, n_z, 3)."""
    xs = np.linspace(box.xmin, box.xmax, n_xy)
    ys = np.linspace(box.ymin, box.ymax, n_xy)
    zs = np.linspace(box.zmin, box.zmax, n_z)
    return np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1)


def box_poses(box: Box, orientations, n_xy: int, n_z: int | None = None) -> np.ndarray:
    """Every grid position held at every orientation, shape (positions x orientations, 6); no repeats."""
    P = np.unique(box_grid(box, n_xy, n_xy if n_z is None else n_z).reshape(-1, 3), axis=0)
    o = orientation_rows(orientations)
    return np.concatenate([np.repeat(P, len(o), 0), np.tile(o, (len(P), 1))], axis=1)


def lockstep_minimize(f_batch: Callable[[np.ndarray, np.ndarray], np.ndarray], starts, wave: int = 1024) -> list:
    """scipy's L-BFGS-B on [0, 1]^d from each start, the evaluations of every run batched into one call.

    Run i is the very run ``minimize(f_i, starts[i], method="L-BFGS-B", bounds=[(0, 1)] * d)``
    would make with f_i(u) = f_batch(u[None], [i])[0]. The runs take turns, one computing at
    a time, and whenever each waits for a value, the points they wait for are evaluated in
    one call ``f_batch(U (k, d), runs (k,)) -> (k,)``. So a robot whose margins cost little a
    pose but much a call is refined at many points for the cost of a few calls, with the
    numbers of one run after another (``f_batch`` being elementwise over its rows). At most
    ``wave`` runs go at once (each in a thread of its own, waiting but for its turn).

    Returns
    -------
    list of scipy ``OptimizeResult``, one a start, in order.
    """
    starts = np.atleast_2d(np.asarray(starts, dtype=float))
    results: list = []
    for a in range(0, len(starts), wave):
        results += _lockstep_wave(f_batch, starts, list(range(a, min(a + wave, len(starts)))))
    return results


def _lockstep_wave(f_batch, starts: np.ndarray, ids: list[int]) -> list:
    """``lockstep_minimize`` of the starts ``ids``, all at once: their results, in order."""
    from scipy.optimize import minimize

    bounds = [(0.0, 1.0)] * starts.shape[1]
    results: dict[int, object] = {}
    ready = threading.Condition()  # guards pending and live; the caller's thread waits on it
    turn = threading.Lock()  # held by the one run that computes; let go while it waits for a value
    woken = {i: threading.Event() for i in ids}
    pending: dict[int, np.ndarray] = {}
    values: dict[int, float] = {}
    live = set(ids)
    failed: list[BaseException] = []

    def run(i):
        def f(u):
            with ready:
                pending[i] = np.array(u, dtype=float)
                if len(pending) == len(live):
                    ready.notify()
            turn.release()
            woken[i].wait()
            woken[i].clear()
            turn.acquire()
            if i not in values:
                raise RuntimeError("the batched evaluation failed")
            return values.pop(i)

        turn.acquire()
        try:
            results[i] = minimize(f, starts[i], method="L-BFGS-B", bounds=bounds)
        except BaseException as error:  # noqa: BLE001 - handed to the caller's thread below
            failed.append(error)
        finally:
            turn.release()
            with ready:
                live.discard(i)
                if len(pending) == len(live):
                    ready.notify()

    threads = [threading.Thread(target=run, args=(i,), daemon=True) for i in ids]
    for t in threads:
        t.start()
    try:
        with ready:
            while True:
                ready.wait_for(lambda: len(pending) == len(live))
                if not live or failed:
                    break
                keys = sorted(pending)
                U = np.stack([pending.pop(k) for k in keys])
                v = np.asarray(f_batch(U, np.array(keys)), dtype=float)
                values.update((k, float(x)) for k, x in zip(keys, v))
                for k in keys:
                    woken[k].set()
    except BaseException as error:
        failed.append(error)
        raise
    finally:
        if failed:  # wake every run that waits, so that each ends
            for event in woken.values():
                event.set()
        for t in threads:
            t.join()
    if failed:
        raise failed[0]
    return [results[i] for i in ids]


def sampled_margins(
    geom,
    box: Box,
    orientations,
    limits=None,
    names=None,
    n_xy: int = N_XY,
    n_z: int = N_Z,
    refine: int = REFINE,
) -> tuple[list[dict[str, Worst]], int]:
    """Least margin to each limit of ``names`` over the box at each orientation: dense scan, then local minimisation.

    At each orientation (rows of [alpha, beta, gamma], rad) the margins are scanned on an
    n_xy x n_xy x n_z grid of the box (faces, edges and corners included); each limit's least
    margin over its legs (or pairs of legs) is then minimised over the box by L-BFGS-B from
    its ``refine`` worst grid points, every run of every orientation in lockstep
    (``lockstep_minimize``). A limit whose worst grid point is not finite (the IK undefined
    there) keeps that point.

    Returns
    -------
    (a dict limit -> Worst for each orientation, the number of poses evaluated)
    """
    robot = robot_of(geom)
    limits = limits or robot.limits()
    names = list(robot.limit_names if names is None else names)
    P = box_grid(box, n_xy, n_z).reshape(-1, 3)
    scale = np.maximum(box.upper - box.lower, 1e-9)
    best: list[dict[str, Worst]] = []
    runs: list[tuple[int, str]] = []  # (orientation, limit) of each local minimisation
    starts = []
    evaluations = 0
    rows = orientation_rows(orientations)
    for o, angles in enumerate(rows):
        mu = np.concatenate([P, np.broadcast_to(angles, (len(P), 3))], axis=1)
        cols = limit_columns(robot, robot.margins(mu, geom, limits))
        evaluations += len(P)
        here: dict[str, Worst] = {}
        for name in names:
            V, legs = cols[name]
            w = V.min(axis=1)
            k = int(np.argmin(w))
            here[name] = Worst(float(w[k]), mu[k], **leg_fields(legs[int(np.argmin(V[k]))]))
            if np.isfinite(w[k]):
                for k in np.argsort(w)[:refine]:
                    runs.append((o, name))
                    starts.append((mu[k, :3] - box.lower) / scale)
        best.append(here)
    if not runs:
        return best, evaluations
    run_angles = rows[[o for o, _ in runs]]
    run_limit = np.array([name for _, name in runs])

    def at(U, ids):
        return np.concatenate([box.lower + U * scale, run_angles[ids]], axis=1)

    def least(mu_u, which):
        """Each pose's least margin to its limit over the limit's columns, and the legs of that column."""
        m = robot.margins(mu_u, geom, limits, singularity=bool(np.any(which == "singularity")))
        cols = limit_columns(robot, m)
        out, legs_of = np.empty(len(mu_u)), [None] * len(mu_u)
        for name in dict.fromkeys(which):
            sel = np.flatnonzero(which == name)
            V, legs = cols[name]
            out[sel] = V[sel].min(axis=1)
            for j, c in zip(sel, np.argmin(V[sel], axis=1)):
                legs_of[j] = legs[c]
        return out, legs_of

    def f_batch(U, ids):
        return least(at(U, ids), run_limit[ids])[0]

    for r, ((o, name), res) in enumerate(zip(runs, lockstep_minimize(f_batch, np.array(starts)))):
        evaluations += res.nfev
        if res.fun < best[o][name].margin:
            mu_x = at(res.x[None], [r])
            best[o][name] = Worst(float(res.fun), mu_x[0], **leg_fields(least(mu_x, run_limit[[r]])[1][0]))
    return best, evaluations


def singularity_margin(geom, box: Box, angles, limits=None, n_xy: int = N_XY, n_z: int = N_Z, refine: int = REFINE):
    """Least s(mu) - s_min over the box at one orientation (``sampled_margins`` of the singularity alone):
    (the Worst, the number of poses evaluated)."""
    best, n = sampled_margins(geom, box, np.atleast_2d(angles), limits, ["singularity"], n_xy, n_z, refine)
    return best[0]["singularity"], n


def check_box(
    geom,
    box: Box,
    orientations=None,
    limits=None,
    n_xy: int = N_XY,
    n_z: int = N_Z,
) -> Report:
    """Certify a box workspace at each orientation given (rows of [alpha, beta, gamma], rad), for any robot.

    The limits the robot has in closed form over a box (``Robot.exact_box_margins``) are
    exact; every other limit comes from an n_xy x n_xy x n_z scan (n_z at least 5) refined by
    local minimisation from its worst points (``sampled_margins``). ``Report.method`` says which.
    """
    robot = robot_of(geom)
    limits = limits or robot.limits()
    rows = orientation_rows(orientations)
    exact = [exact_margins(geom, box, angles, limits) for angles in rows]
    method = dict.fromkeys(exact[0], EXACT)
    rest = [name for name in robot.limit_names if name not in exact[0]]
    sampled, evaluations = sampled_margins(geom, box, rows, limits, rest, n_xy, max(n_z, 5)) if rest else ([], 0)
    method |= dict.fromkeys(rest, SAMPLED)
    worst: dict[str, Worst] = {}
    for o in range(len(rows)):
        found = exact[o] | (sampled[o] if rest else {})
        for name, w in found.items():
            if name not in worst or w.margin < worst[name].margin:
                worst[name] = w
    names = robot.limit_names
    return Report({name: worst[name] for name in names}, evaluations, method={name: method[name] for name in names})


def worst_over_poses(mu: np.ndarray, geom, limits=None, times=None, margins=None, method: str = SAMPLED) -> Report:
    """The worst margin per limit over given poses (n, 6), with the leg (or legs) and (optionally) the time.

    ``margins``: the robot's margins of them, when the caller has them already; ``method``:
    what the report says of every limit ("sampled" for samples of something continuous,
    "exact" when the poses are the whole task).
    """
    robot = robot_of(geom)
    m = robot.margins(mu, geom, limits or robot.limits()) if margins is None else margins
    worst = {}
    for name, (V, legs) in limit_columns(robot, m).items():
        k, c = np.unravel_index(np.argmin(V), V.shape)
        time = None if times is None else float(times[k])
        worst[name] = Worst(float(V[k, c]), mu[k], time=time, **leg_fields(legs[c]))
    names = robot.limit_names
    return Report({name: worst[name] for name in names}, len(mu), method=dict.fromkeys(names, method))


def scan_box(geom, box: Box, orientations=None, limits=None, n: int = 11) -> Report:
    """Worst margins over an n x n x n grid of the box (faces included), at each orientation."""
    return worst_over_poses(box_poses(box, orientations, n), geom, limits)


__all__ = [
    "Worst",
    "Report",
    "BoxReport",
    "EXACT",
    "SAMPLED",
    "limit_columns",
    "exact_margins",
    "sampled_margins",
    "singularity_margin",
    "lockstep_minimize",
    "check_box",
    "scan_box",
    "box_grid",
    "box_poses",
    "worst_over_poses",
    "orientation_rows",
]
