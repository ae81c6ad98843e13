"""Reach of a whole box workspace (SPEC section 7).

At one orientation R, spherical joint i sweeps the box translated by R c_i. Its
height, its distance to the axis and its stroke then take their extremes at
faces, edges and corners, so elevation, clearance and stroke are checked
exactly and cheaply. The forward-singularity margin has no closed form over a
box: it is certified by a dense scan refined by local minimisation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rprs.dynamics import kinematics as kin
from rprs.dynamics.params import Box, Geometry, ReachLimits

ZERO_ORIENTATION = np.zeros((1, 3))


@dataclass(frozen=True)
class Worst:
    """The least margin to one limit over a workspace or a task, and where it occurs.

    margin is in rad (elevation), m (clearance, stroke) or unitless (singularity);
    negative means broken. pose is the 6-vector (m, rad) where it occurs; leg is 1-3 or
    None; time (s) is set along a path.
    """

    margin: float
    pose: np.ndarray
    leg: int | None = None
    time: float | None = None

    def as_dict(self) -> dict:
        """margin and pose; leg for a leg's limit, time along a path (left out where they do not apply)."""
        out: dict = {"margin": float(self.margin), "pose": [float(v) for v in self.pose]}
        if self.leg is not None:
            out["leg"] = self.leg
        if self.time is not None:
            out["time"] = self.time
        return out


@dataclass(frozen=True)
class Report:
    """Feasibility of a workspace or task: the worst margin for each limit of LIMIT_NAMES.

    ``crossings`` lists the times (s) at which s(mu) changes sign along a path.
    """

    worst: dict[str, Worst]
    evaluations: int = 0
    crossings: list[float] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def feasible(self) -> bool:
        return all(w.margin >= 0 for w in self.worst.values()) and not self.crossings

    @property
    def broken(self) -> list[str]:
        return [name for name, w in self.worst.items() if w.margin < 0]

    def as_dict(self) -> dict:
        return {
            "feasible": self.feasible,
            "broken": self.broken,
            "worst": {k: w.as_dict() for k, w in self.worst.items()},
            "crossings": list(self.crossings),
            "evaluations": self.evaluations,
        }

    def merged(self, other: Report) -> Report:
        """The worst of two reports, limit by limit (a union of workspaces or tasks)."""
        worst = {k: min(self.worst[k], other.worst[k], key=lambda w: w.margin) for k in self.worst}
        return Report(
            worst,
            self.evaluations + other.evaluations,
            sorted(self.crossings + other.crossings),
            self.notes + other.notes,
        )


BoxReport = Report  # the name the box checks had first


def orientation_rows(orientations) -> np.ndarray:
    """Rows of [alpha, beta, gamma] (rad); None means zero orientation only."""
    o = ZERO_ORIENTATION if orientations is None else np.atleast_2d(np.asarray(orientations, dtype=float))
    if o.ndim != 2 or o.shape[-1] != 3 or len(o) == 0 or not np.all(np.isfinite(o)):
        raise ValueError("orientations are rows of three finite angles [alpha, beta, gamma] in rad")
    return o


def exact_margins(geom: Geometry, box: Box, angles, limits: ReachLimits = ReachLimits()) -> dict[str, Worst]:
    """Exact worst elevation, clearance and stroke margins over the box at one orientation."""
    angles = np.asarray(angles, dtype=float)
    R = kin.rotation(angles)
    offsets = geom.attachments @ R.T  # R c_i, (3 legs, 3)
    best: dict[str, Worst] = {}

    def keep(name, margin, P, leg):
        if name not in best or margin < best[name].margin:
            best[name] = Worst(float(margin), np.concatenate([P, angles]), leg)

    centre = 0.5 * (box.lower + box.upper)
    l = geom.l
    for i, o in enumerate(offsets):
        leg = i + 1
        lo, hi = box.lower + o, box.upper + o  # the box that C_i sweeps
        h_lo, h_hi = lo[2] - geom.delta, hi[2] - geom.delta
        phi_lo = np.arcsin(np.clip(h_lo / l, -1, 1))
        phi_hi = np.arcsin(np.clip(h_hi / l, -1, 1))
        keep("elevation", phi_lo - limits.phi_min, np.r_[centre[:2], box.zmin], leg)
        keep("elevation", limits.phi_max - phi_hi, np.r_[centre[:2], box.zmax], leg)
        # Clearance: the point of C_i's xy-rectangle nearest the axis.
        near = np.clip(0.0, lo[:2], hi[:2])
        rho_min = float(np.hypot(*near))
        keep("clearance", rho_min - limits.rho_min, np.r_[near - o[:2], centre[2]], leg)
        # Stroke d = w(h) + rho separates into an xy part and a z part.
        corners = np.array([[x, y] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
        far = corners[np.argmax(np.hypot(corners[:, 0], corners[:, 1]))]
        rho_max = float(np.hypot(*far))
        h_near = float(np.clip(0.0, h_lo, h_hi))  # the height with the longest reach w
        h_far = h_lo if abs(h_lo) > abs(h_hi) else h_hi

        def w(h):
            return np.sqrt(max(l * l - h * h, 0.0))

        reserve = limits.stroke_reserve
        keep("stroke", rho_min + w(h_far) - reserve, np.r_[near - o[:2], h_far + geom.delta - o[2]], leg)
        keep(
            "stroke", geom.d_max - reserve - (rho_max + w(h_near)), np.r_[far - o[:2], h_near + geom.delta - o[2]], leg
        )
    return best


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


def _s(mu, geom: Geometry, limits: ReachLimits) -> np.ndarray:
    """s - s_min over poses, -inf where the IK is undefined (the one margin function, singularity part)."""
    return kin.margins(mu, geom, limits)["singularity"]


def singularity_margin(
    geom: Geometry,
    box: Box,
    angles,
    limits: ReachLimits = ReachLimits(),
    n_xy: int = 81,
    n_z: int = 5,
    refine: int = 5,
) -> tuple[Worst, int]:
    """Least s(mu) - s_min over the box at one orientation: dense scan, then local minimisation.

    Returns the worst margin and the number of poses evaluated.
    """
    from scipy.optimize import minimize

    angles = np.asarray(angles, dtype=float)
    P = box_grid(box, n_xy, n_z).reshape(-1, 3)
    mu = np.concatenate([P, np.broadcast_to(angles, (len(P), 3))], axis=1)
    m = _s(mu, geom, limits)
    evaluations = len(P)
    k = int(np.argmin(m))
    best = Worst(float(m[k]), mu[k])
    if not np.isfinite(m[k]):
        return best, evaluations
    scale = np.maximum(box.upper - box.lower, 1e-9)

    def f(u):
        return float(_s(np.r_[box.lower + u * scale, angles], geom, limits))

    for k in np.argsort(m)[:refine]:
        u0 = (mu[k, :3] - box.lower) / scale
        res = minimize(f, u0, method="L-BFGS-B", bounds=[(0.0, 1.0)] * 3)
        evaluations += res.nfev
        if res.fun < best.margin:
            best = Worst(float(res.fun), np.r_[box.lower + res.x * scale, angles])
    return best, evaluations


def check_box(
    geom: Geometry,
    box: Box,
    orientations=None,
    limits: ReachLimits = ReachLimits(),
    n_xy: int = 81,
    n_z: int = 5,
) -> Report:
    """Certify a box workspace at each orientation given (rows of [alpha, beta, gamma], rad).

    Elevation, clearance and stroke are exact; the singularity margin comes from an
    n_xy x n_xy x n_z scan refined by local minimisation from its worst points.
    """
    worst: dict[str, Worst] = {}
    evaluations = 0
    for angles in orientation_rows(orientations):
        found = exact_margins(geom, box, angles, limits)
        found["singularity"], n = singularity_margin(geom, box, angles, limits, n_xy, max(n_z, 5))
        evaluations += n
        for name, w in found.items():
            if name not in worst or w.margin < worst[name].margin:
                worst[name] = w
    return Report({name: worst[name] for name in kin.LIMIT_NAMES}, evaluations)


def worst_over_poses(
    mu: np.ndarray, geom: Geometry, limits: ReachLimits = ReachLimits(), times=None, margins=None
) -> Report:
    """The worst margin per limit over given poses (n, 6), with the leg and (optionally) the time;
    ``margins``: their ``kin.margins``, when the caller has them already."""
    m = kin.margins(mu, geom, limits) if margins is None else margins
    worst = {}
    for name, a in kin.per_leg_worst(m).items():
        k, leg = np.unravel_index(np.argmin(a), a.shape)
        worst[name] = Worst(float(a[k, leg]), mu[k], int(leg) + 1, None if times is None else float(times[k]))
    i = int(np.argmin(m["singularity"]))
    worst["singularity"] = Worst(float(m["singularity"][i]), mu[i], None, None if times is None else float(times[i]))
    return Report({name: worst[name] for name in kin.LIMIT_NAMES}, len(mu))


def scan_box(
    geom: Geometry,
    box: Box,
    orientations=None,
    limits: ReachLimits = ReachLimits(),
    n: int = 11,
) -> Report:
    """Worst margins over an n x n x n grid of the box (faces included), at each orientation."""
    return worst_over_poses(box_poses(box, orientations, n), geom, limits)


__all__ = [
    "Worst",
    "Report",
    "BoxReport",
    "exact_margins",
    "singularity_margin",
    "check_box",
    "scan_box",
    "box_grid",
    "box_poses",
    "worst_over_poses",
    "orientation_rows",
]
