"""The fastest timing of a path that the motors allow: time-optimal path parameterisation (TOPP-RA).

Along a geometric path mu(s), s in [0, 1], with mu' = dmu/ds and mu'' = d^2mu/ds^2, the task-space
rates are mu_dot = mu' sd and mu_ddot = mu' sdd + mu'' sd^2, so the joint efforts of the nominal plant
(SPEC section 7: rho = J^-T (M mu_ddot + C mu_dot + g), no friction) are second order in the timing:

    rho = a(s) sdd + b(s) sd^2 + c(s),   a = J^-T M mu',   b = J^-T (M mu'' + C(mu, mu') mu'),   c = J^-T g,

and the joint rates are q_dot = J mu' sd. ``toppra`` (Pham and Pham, 2018) finds the fastest sd(s) with
|rho_i| <= the effort bound and |q_dot_i| <= the speed bound at every grid point, at rest at both ends.

Any robot (``rprs.dynamics.robot``): the robot of the design (``robot_of``) gives J, the reach limits
and the kind of each joint (``robot.kinds``); a revolute joint takes the torque and rotary-speed bounds
of ``ActuatorLimits``, a prismatic one the force and prismatic-speed bounds (the 3-RPRS has both kinds,
the 6-UPS prismatic joints only, so no torque bound).

The coefficients come from the compiled inverse dynamics, evaluated over the whole grid in one mapped
call (``rprs.dynamics.effort.efforts``): with ID(mu, dmu, ddmu) = rho, c = ID(mu, 0, 0),
a = ID(mu, 0, mu') - c and b = ID(mu, mu', mu'') - c, since C(mu, mu_dot) mu_dot is quadratic in
mu_dot. Each grid point takes both one-sided limits of the path (at s -+ 1e-9), so where the path's
acceleration jumps (the polygon's blends) both sides are bounded.

Between grid points the timing is one of constant sdd, and its 1 ms samples may go over a bound where
the path changes faster than the grid sees (where it stops and turns, at the polygon's corners): the
grid is refined there until every sample is within RTOL of the bounds it was solved for, which are RTOL
below the given ones (less where gravity alone needs more: the given bounds decide feasibility), and
within the given ones: so every sample meets the given bounds. Where the path stands still
(a dwell in a trajectory file), each moving piece is timed from rest to rest and the hold takes no time.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import toppra
from toppra.constants import MAXU, MAXX
from toppra.constraint import DiscretizationType, LinearConstraint
from toppra.constraint.linear_constraint import canlinear_colloc_to_interpolate

from rprs.dynamics.effort import TS, TaskSamples, efforts
from rprs.dynamics.paths import DEG, ReferencePath
from rprs.dynamics.pose import ReachError
from rprs.dynamics.robot import Robot, robot_of
from rprs.dynamics.trajectory import Trajectory
from rprs.util.figures import new_figure

# Each kind of joint (``Joint.kind``): the ActuatorLimits fields of its effort and speed bounds, their
# units, and the rprs retime flag of its effort bound.
KINDS = {
    "revolute": ("max_torque", "max_rotary_speed", "N m", "rad/s", "--max-torque"),
    "prismatic": ("max_force", "max_prismatic_speed", "N", "m/s", "--max-force"),
}
SIDE = 1e-9  # path parameter step to each one-sided limit at a grid point
MIN_STEP = 4 * SIDE  # the closest two grid points may be
# Where no bound limits them (the path barely moves, or is near a stop), sd^2 and sdd are held to toppra's own
# scale (constants.MAXX, MAXU; its solver fails on feasible stages far beyond it): a whole path takes 20 ms
# at least, 2 sqrt(1 / SDD_MAX).
SD_MAX, SDD_MAX = math.sqrt(MAXX), float(MAXU)  # 1/s, 1/s^2
RTOL = 0.005  # the margin below the bounds that toppra's grid is solved for, relative: the samples use it
REFINE_ROUNDS = 8  # grid refinements at most, each where the samples go over a bound by more than RTOL
ACTIVE = 0.99  # a bound is active where the timing uses at least this share of it
# A pose list's parameter: one unit per 1 mm or 0.5 deg of pose change, whichever is more (SPEC's sampling).
CHORD_LENGTH, CHORD_ANGLE = 1e-3, 0.5 * DEG
MAX_SAMPLES = 10**8  # a result of more samples than this (a motion over a day at 1 ms) is refused
MAX_GRID = 100_000  # toppra's grid points at most
STILL = 1e-12  # m or rad: a pose that changes less than this from one 1 ms sample to the next stands still


class Infeasible(Exception):
    """No timing meets the bounds (exit 1): where (``s``), the ``joint``, what it needs and its ``bound``."""

    def __init__(self, message: str, s: float | None = None, joint: str | None = None, need=None, bound=None):
        super().__init__(message)
        self.s, self.joint, self.need, self.bound = s, joint, need, bound

    def as_dict(self) -> dict:
        """Where and what, the keys that are known (s, joint, need, bound)."""
        d = {"s": self.s, "joint": self.joint, "need": self.need, "bound": self.bound}
        return {k: v for k, v in d.items() if v is not None}


@dataclass(frozen=True)
class ActuatorLimits:
    """Bounds on the joints, by kind: effort (N m revolute, N prismatic) and optionally speed (rad/s, m/s).

    A robot takes the bounds of the kinds of joint it has (``robot.kinds``) and no others: the 3-RPRS
    (revolute and prismatic joints) both effort bounds, the 6-UPS (prismatic joints only) ``max_force``
    with ``max_torque`` None; speed bounds for every kind it has, or none. ``of(robot)`` checks them
    against a robot and gives them joint by joint.

    Attributes
    ----------
    max_torque : N m, bound on |rho| of each revolute joint; None for a robot without one
    max_force : N, bound on |rho| of each prismatic joint; None for a robot without one
    max_rotary_speed : rad/s, bound on |q_dot| of each revolute joint; None for no speed bound
    max_prismatic_speed : m/s, bound on |q_dot| of each prismatic joint; None for no speed bound
    """

    max_torque: float | None = None
    max_force: float | None = None
    max_rotary_speed: float | None = None
    max_prismatic_speed: float | None = None

    def __post_init__(self):
        for name in ("max_torque", "max_force", "max_rotary_speed", "max_prismatic_speed"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"actuator limits: {name} must be a positive finite number, got {v!r}")
        if self.max_torque is None and self.max_force is None:
            raise ValueError("actuator limits: give an effort bound (max_torque N m, max_force N, or both)")

    def of(self, robot: Robot) -> JointBounds:
        """The bounds of each of the robot's joints, in q's order.

        Raises
        ------
        ValueError
            A kind of joint the robot has without its effort bound (the 3-RPRS without max_torque), a bound
            of a kind it has not (max_torque for the 6-UPS), or speed bounds for some of its kinds only.
        """
        kinds = robot.kinds
        speeds = [KINDS[k][1] for k in KINDS if k in kinds and getattr(self, KINDS[k][1]) is not None]
        for kind, (effort_name, speed_name, unit, _, _) in KINDS.items():
            joints = ", ".join(j.name for j in robot.joints if j.kind == kind)
            if kind in kinds and getattr(self, effort_name) is None:
                raise ValueError(
                    f"actuator limits: the {robot.title} has {kind} joints ({joints}); give {effort_name} ({unit})"
                )
            for name in (effort_name, speed_name):
                if kind not in kinds and getattr(self, name) is not None:
                    raise ValueError(f"actuator limits: {name} bounds {kind} joints; the {robot.title} has none")
            if speeds and kind in kinds and getattr(self, speed_name) is None:
                wanted = ", ".join(f"{KINDS[k][1]} ({KINDS[k][3]})" for k in KINDS if k in kinds)
                raise ValueError(
                    f"actuator limits: give a speed bound for each kind of joint of the {robot.title} ({wanted}) "
                    "or none"
                )
        effort = np.array([getattr(self, KINDS[k][0]) for k in kinds], dtype=float)
        speed = np.array([getattr(self, KINDS[k][1]) for k in kinds], dtype=float) if speeds else None
        return JointBounds(robot, effort, speed)

    def as_dict(self) -> dict:
        """The bounds given, SI (the speed bounds only where given)."""
        d = {"max_torque_Nm": self.max_torque, "max_force_N": self.max_force}
        d |= {"max_rotary_speed_rad_s": self.max_rotary_speed, "max_prismatic_speed_m_s": self.max_prismatic_speed}
        return {k: v for k, v in d.items() if v is not None}


@dataclass(frozen=True, eq=False)
class JointBounds:
    """ActuatorLimits joint by joint for one robot (``ActuatorLimits.of``), in q's order.

    Attributes
    ----------
    robot : the Robot
    effort : (6,) bound on |rho_i|, N m (revolute) or N (prismatic)
    speed : (6,) bound on |q_dot_i|, rad/s or m/s; None without speed bounds
    """

    robot: Robot
    effort: np.ndarray
    speed: np.ndarray | None = None

    def names(self) -> list[str]:
        """The name of every bound, efforts then speeds: rho_th1 .. rho_d3, qdot_th1 .. qdot_d3 for the 3-RPRS."""
        cols = [j.column for j in self.robot.joints]
        return [f"rho_{j}" for j in cols] + ([f"qdot_{j}" for j in cols] if self.speed is not None else [])

    def bounds(self) -> np.ndarray:
        """Every bound in the order of ``names``."""
        return self.effort if self.speed is None else np.r_[self.effort, self.speed]

    def units(self) -> list[str]:
        """The unit of every bound in the order of ``names``."""
        kinds = self.robot.kinds
        return [KINDS[k][2] for k in kinds] + ([KINDS[k][3] for k in kinds] if self.speed is not None else [])


@dataclass(frozen=True, eq=False)
class GeometricPath:
    """A path mu(s), s in [0, 1]: ``source`` followed from t0 to t1 (s), whatever its timing.

    ``timed`` says whether the source's time is a timing to compare against (a path or a trajectory
    file); for a pose list it is only a parameter. ``holds`` are the intervals of s (lo, hi) where the
    path stands still: no motion, so the fastest timing passes each at once, coming to rest before it
    and leaving from rest after it. Callable as toppra's geometric paths are: ``path(s, order)``, with
    ``dof`` and ``path_interval``.
    """

    source: ReferencePath
    t0: float
    t1: float
    timed: bool = True
    name: str = "path"
    holds: tuple[tuple[float, float], ...] = ()

    dof = 6

    @property
    def path_interval(self) -> np.ndarray:
        return np.array([0.0, 1.0])

    @property
    def original_duration(self) -> float | None:
        """The source's time for the motion, s (its holds included); None for a pose list (no timing)."""
        return self.t1 - self.t0 if self.timed else None

    @property
    def hold_time(self) -> float:
        """The source's time spent standing still between the ends of the motion, s."""
        return sum(hi - lo for lo, hi in self.holds) * (self.t1 - self.t0)

    def in_hold(self, s) -> np.ndarray:
        """Whether each path parameter s lies strictly inside a hold."""
        s = np.asarray(s, dtype=float)
        inside = np.zeros(s.shape, dtype=bool)
        for lo, hi in self.holds:
            inside |= (s > lo) & (s < hi)
        return inside

    def derivatives(self, s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """mu, mu', mu'' at path parameters s (n,), each (n, 6), SI per unit of s."""
        L = self.t1 - self.t0
        mu, dmu, ddmu = self.source(self.t0 + np.clip(np.asarray(s, dtype=float), 0.0, 1.0) * L)
        return mu, dmu * L, ddmu * (L * L)

    def __call__(self, s, order: int = 0) -> np.ndarray:
        scalar = np.ndim(s) == 0
        out = self.derivatives(np.atleast_1d(s))[order]
        return out[0] if scalar else out

    @staticmethod
    def of_path(path: ReferencePath, Ts: float = TS) -> GeometricPath:
        """The motion of a timed path: its duration less the rest at either end (the polygon's last 20 s).

        Where the path stands still between (a dwell in a trajectory file: poses that do not change from
        one 1 ms sample to the next), the hold is recorded in ``holds``. Raises ValueError when the path
        does not move.
        """
        t = np.asarray(getattr(path, "knots", ()), dtype=float)
        t = np.union1d(t, np.linspace(0.0, path.duration, int(round(path.duration / Ts)) + 1))
        mu = path(t)[0]
        moves = np.abs(np.diff(mu, axis=0)).max(axis=1) > STILL  # from sample k to k + 1
        if not moves.any():
            raise ValueError(f"{getattr(path, 'name', 'the path')} does not move: there is no timing to find")
        first, last = int(np.argmax(moves)), len(moves) - 1 - int(np.argmax(moves[::-1]))
        t0, t1 = float(t[first]), float(t[last + 1])
        edges = np.flatnonzero(np.diff(moves[first : last + 1].astype(int)))  # where motion stops or starts
        stops, starts = edges[::2] + first + 1, edges[1::2] + first + 1  # sample indices: still from stop to start
        held = t[starts] - t[stops] >= 0.5 * Ts  # not two samples a rounding error apart (a knot beside a period)
        L = t1 - t0
        holds = tuple(((t[a] - t0) / L, (t[b] - t0) / L) for a, b in zip(stops[held], starts[held]))
        return GeometricPath(path, t0, t1, True, getattr(path, "name", "path"), holds)

    @staticmethod
    def of_poses(poses, name: str = "poses") -> GeometricPath:
        """Through poses (N, 6) SI in order, at rest at the first and the last: a C2 spline in a chord parameter.

        The parameter grows by one per 1 mm or 0.5 deg of pose change, whichever is more, scaled to [0, 1].
        Raises ValueError naming the pose (1-based) that repeats the one before it.
        """
        poses = np.asarray(poses, dtype=float)
        if poses.ndim != 2 or poses.shape[1] != 6 or len(poses) < 2:
            raise ValueError("a pose list needs at least two poses of X Y Z ALPHA BETA GAMMA")
        step = np.diff(poses, axis=0)
        chord = np.maximum(
            np.linalg.norm(step[:, :3], axis=1) / CHORD_LENGTH, np.abs(step[:, 3:]).max(axis=1) / CHORD_ANGLE
        )
        same = np.flatnonzero(chord <= 0)
        if len(same):
            raise ValueError(
                f"pose {same[0] + 2} repeats pose {same[0] + 1}; remove it (a path goes from pose to pose)"
            )
        u = np.r_[0.0, np.cumsum(chord)]
        spline = Trajectory.from_samples(u / u[-1], poses, name=name)  # clamped: at rest at both ends
        return GeometricPath(spline, 0.0, 1.0, False, name)


class _MotorConstraint(LinearConstraint):
    """toppra's canonical linear constraint of the joint efforts (and speeds), from precomputed coefficients."""

    def __init__(self, coefficients, title: str):
        super().__init__()
        self.coefficients = coefficients  # callable (path, gridpoints) -> (a, b, c, F, g, ubound, xbound)
        self.set_discretization_type(DiscretizationType.Interpolation)
        self.identical = True
        self.dof = 6
        self._format_string = f"    joint efforts and speeds of the {title}\n"

    def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
        a, b, c, F, g, ubound, xbound = self.coefficients(path, gridpoints)
        a, b, c, F, g, _, _ = canlinear_colloc_to_interpolate(a, b, c, F, g, None, None, gridpoints, identical=True)
        return a, b, c, F, g, ubound, xbound


@dataclass(frozen=True, eq=False)
class Coefficients:
    """rho = a sdd + b sd^2 + c at each grid point's two one-sided limits, (n, 2, 6); xmax bounds sd^2 (n,)."""

    s: np.ndarray
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    xmax: np.ndarray

    def part(self, i: int, j: int) -> Coefficients:
        """Those of the grid points i to j - 1."""
        return Coefficients(*(x[i:j] for x in (self.s, self.a, self.b, self.c, self.xmax)))


def coefficients(
    path: GeometricPath, s, geom, limits: ActuatorLimits, inertia=None, payload: float = 0.0
) -> Coefficients:
    """The second-order effort coefficients and the speed bound on sd^2 at path parameters s, in one mapped call.

    Parameters
    ----------
    path : the GeometricPath
    s : path parameters (n,)
    geom : a design of any robot (its geometry)
    limits : the bounds (``ActuatorLimits.of`` the design's robot: only the speed bounds are used here)
    inertia, payload : the nominal plant (the robot's default inertia, no payload by default), kg

    Returns
    -------
    Coefficients: a, b, c (n, 2, 6) in N m or N per (1/s^2, 1/s^2, 1) and xmax (n,) in 1/s^2
    """
    robot = robot_of(geom)
    speed = limits.of(robot).speed
    s = np.asarray(s, dtype=float)
    sides = np.stack([np.clip(s - SIDE, 0.0, 1.0), np.clip(s + SIDE, 0.0, 1.0)], axis=1).reshape(-1)
    mu, d1, d2 = path.derivatives(sides)
    zero = np.zeros_like(mu)
    # Three inverse dynamics per point, all in one call: ID(mu,0,0) = c, ID(mu,0,mu') = a + c, ID(mu,mu',mu'') = b + c.
    stacked = TaskSamples(np.zeros(3 * len(mu)), np.tile(mu, (3, 1)), np.r_[zero, zero, d1], np.r_[zero, d1, d2])
    rho = efforts(stacked, geom, inertia, payload, keep=True).series[0].reshape(3, len(s), 2, 6)
    c = rho[0]
    a, b = rho[1] - c, rho[2] - c
    xmax = np.full(len(s), np.inf)
    if speed is not None:
        qs = np.abs(np.einsum("nij,nj->ni", robot.jacobian(mu, geom), d1)).reshape(len(s), 2, 6)  # |J mu'|
        with np.errstate(divide="ignore", over="ignore"):  # inf where the path does not move a joint
            xmax = np.min((speed / qs) ** 2, axis=(1, 2))
    return Coefficients(s, a, b, c, xmax)


@dataclass(frozen=True, eq=False)
class RetimeResult:
    """The fastest timing of a path and what it takes.

    Attributes
    ----------
    path : the GeometricPath retimed
    limits : the ActuatorLimits met
    robot : the Robot of the design (its joints name the bounds: ``bounds`` = ``limits.of(robot)``)
    grid, sd : toppra's grid of s and the path speed there (1/s); ``t_grid`` the time at each (s)
    samples : the retimed trajectory at the control period (TaskSamples: t, mu, dmu, ddmu), SI
    s : the path parameter of each sample
    rho : the joint efforts at the samples (N, 6), N m (revolute) or N (prismatic), from the inverse dynamics
    qdot : the joint rates there (N, 6), rad/s (revolute) or m/s (prismatic)
    original_peak : peak |rho| per joint along the original timing (6,), or None for a pose list
    """

    path: GeometricPath
    limits: ActuatorLimits
    grid: np.ndarray
    sd: np.ndarray
    t_grid: np.ndarray
    samples: TaskSamples
    s: np.ndarray
    rho: np.ndarray
    qdot: np.ndarray
    robot: Robot
    original_peak: np.ndarray | None = None

    @property
    def bounds(self) -> JointBounds:
        """The bounds joint by joint (``limits.of(robot)``)."""
        return self.limits.of(self.robot)

    @property
    def duration(self) -> float:
        """The retimed motion's length, s."""
        return float(self.t_grid[-1])

    @property
    def original_duration(self) -> float | None:
        return self.path.original_duration

    @property
    def peak_rho(self) -> np.ndarray:
        return np.abs(self.rho).max(axis=0)

    @property
    def peak_qdot(self) -> np.ndarray:
        return np.abs(self.qdot).max(axis=0)

    def utilisation(self) -> np.ndarray:
        """(N, 6 or 12): |rho_i| / bound and, with speed bounds, |qdot_i| / bound, in ``bounds.names()``'s order."""
        b = self.bounds
        use = np.abs(self.rho) / b.effort
        if b.speed is not None:
            use = np.concatenate([use, np.abs(self.qdot) / b.speed], axis=1)
        return use

    def active(self) -> np.ndarray:
        """Per sample, the index (in ``bounds.names()``) of the bound most used, or -1 where none is active."""
        use = self.utilisation()
        k = np.argmax(use, axis=1)
        return np.where(use[np.arange(len(k)), k] >= ACTIVE, k, -1)

    def active_share(self) -> dict[str, float]:
        """The share of the retimed time each bound is active (only the bounds that ever are)."""
        k = self.active()
        names = self.bounds.names()
        return {names[i]: float(np.mean(k == i)) for i in np.unique(k[k >= 0])}

    def trajectory(self, name: str | None = None) -> Trajectory:
        """The retimed motion as a Trajectory (poses, rates and accelerations at every sample)."""
        sm = self.samples
        return Trajectory.from_samples(sm.t, sm.mu, sm.dmu, sm.ddmu, name=name or f"{self.path.name}-retimed")

    def as_dict(self) -> dict:
        """The figures of the report, SI (strict JSON once passed through rprs.util.jsonout)."""
        T0 = self.original_duration
        jb = self.bounds
        bounds, names = jb.bounds(), jb.names()
        peaks = np.r_[self.peak_rho, self.peak_qdot] if jb.speed is not None else self.peak_rho
        out = {
            "path": self.path.name,
            "duration_s": self.duration,
            "original_duration_s": T0,
            "speedup": None if T0 is None else T0 / self.duration,
            "grid_points": len(self.grid),
            "samples": len(self.samples),
            "sample_period_s": TS,
            "limits": self.limits.as_dict(),
            "robot": self.robot.name,
            "joints": [j.column for j in self.robot.joints],
            "peak_rho": self.peak_rho.tolist(),
            "peak_qdot": self.peak_qdot.tolist(),
            "original_peak_rho": None if self.original_peak is None else self.original_peak.tolist(),
            "bounds": dict(zip(names, bounds.tolist())),
            "peak_over_bound": dict(zip(names, (peaks / bounds).tolist())),
            "active_share": self.active_share(),
            "holds": len(self.path.holds),
            "hold_time_s": self.path.hold_time if T0 is not None else 0.0,
        }
        if T0 is None:
            why = "a pose list has no timing of its own to compare with"
            out.update(original_duration_s_null_reason=why, speedup_null_reason=why, original_peak_rho_null_reason=why)
        return out

    def plot(self, fig=None):
        """The share of each bound used along the retimed motion, and which bound is active.

        Parameters
        ----------
        fig : an empty figure to draw in (default a new pyplot figure)

        Returns
        -------
        matplotlib.figure.Figure
        """
        import matplotlib

        t, use, names = self.samples.t, self.utilisation(), self.bounds.names()
        if fig is None:
            fig = new_figure((9, 6.5))
        ax, ax2 = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 2]})
        colours = matplotlib.colormaps["tab20" if len(names) > 10 else "tab10"]
        for i, n in enumerate(names):
            ax.plot(t, 100 * use[:, i], lw=1, color=colours(i), label=n, ls="-" if i < 6 else "--")
        ax.axhline(100, color="k", lw=0.8, ls=":")
        ax.set_ylabel("share of the bound used (%)")
        ax.set_ylim(0, 110)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2 if len(names) > 12 else 1, loc="upper left", bbox_to_anchor=(1.01, 1.0))
        T0 = self.original_duration
        was = "" if T0 is None else f" (originally {T0:.4g} s)"
        ax.set_title(f"{self.path.name} retimed: {self.duration:.4g} s{was}")
        k = self.active()
        for i in range(len(names)):
            on = k == i
            if on.any():
                ax2.plot(t[on], np.full(on.sum(), i), "|", ms=8, color=colours(i))
        ax2.set_yticks(range(len(names)), names, fontsize=7)
        ax2.set_ylim(-0.5, len(names) - 0.5)
        ax2.set_ylabel(f"active bound (>= {ACTIVE:.0%})")
        ax2.set_xlabel("t (s), retimed")
        ax2.grid(alpha=0.3)
        ax3 = ax2.twinx()
        ax3.plot(t, self.s, color="0.4", lw=1)
        ax3.set_ylabel("path parameter s (1)", color="0.4")
        return fig

    figure = plot  # the name it had


def retime(
    path: GeometricPath,
    geom,
    limits: ActuatorLimits,
    *,
    inertia=None,
    payload: float = 0.0,
    reach=None,
    grid: int = 1000,
    Ts: float = TS,
    original_peaks: bool = True,
) -> RetimeResult:
    """The fastest timing of ``path`` within ``limits``, at rest at both ends (TOPP-RA, toppra's seidel solver).

    Parameters
    ----------
    path : a GeometricPath (``GeometricPath.of_path`` or ``of_poses``)
    geom : the design, of any robot (``robot_of``)
    inertia, payload : its nominal plant: the robot's inertias (default its own, Table 2 for the 3-RPRS)
        and a payload at P (kg); no friction
    limits : effort (and speed) bounds of the joints, for the kinds of joint the robot has
    reach : the reach limits every sample must meet (the robot's limits; default its defaults)
    grid : toppra's grid points, uniform in s
    Ts : s, the period of the samples of the result
    original_peaks : also take the peak efforts along the path's own timing (a timed path's), as
        ``rprs effort`` does, for the report

    Raises
    ------
    ReachError
        Where the design cannot reach the path (the first grid point or sample that breaks a limit).
    Infeasible
        Where no timing meets the bounds: gravity alone exceeds one, or toppra finds none.
    ValueError
        For bad arguments: bounds that do not fit the robot's joints (``ActuatorLimits.of``), inertias or
        reach limits of another robot, a grid out of range.
    """
    robot = robot_of(geom)
    limits.of(robot)  # the bounds fit the robot's joints
    inertia = robot.inertia() if inertia is None else inertia
    reach = robot.limits() if reach is None else reach
    for what, value, cls in (("inertia", inertia, robot.inertia), ("reach", reach, robot.limits)):
        if not isinstance(value, cls):
            raise ValueError(
                f"{what}: the {robot.title}'s design takes its own {cls.__name__}, got {type(value).__name__}"
            )
    if not (isinstance(grid, int) and 10 <= grid <= MAX_GRID):
        raise ValueError(f"the grid needs 10 to {MAX_GRID} points, got {grid!r}")
    s_grid = _around_holds(path, np.linspace(0.0, 1.0, grid))
    # Solved within bounds RTOL below the given ones (less where gravity alone needs more of an effort
    # bound: the margin only shapes the timing, the given bounds decide what is feasible), and refined
    # until no sample goes more than RTOL over those nor over the given ones.
    for _ in range(REFINE_ROUNDS + 1):
        res = _attempt(path, s_grid, geom, limits, inertia, payload, reach, Ts)
        use = res.utilisation().max(axis=1)
        over = (use > 1 + RTOL) | (dataclasses.replace(res, limits=limits).utilisation().max(axis=1) > 1)
        if not over.any():
            break
        s_grid = _around_holds(path, _refined(s_grid, res.s, over))
    original = None
    if path.timed and original_peaks:  # as rprs effort takes them: every Ts, and both sides of each knot
        original = efforts(TaskSamples.from_path(path.source, Ts), geom, inertia, payload).peak[0]
    return dataclasses.replace(res, limits=limits, original_peak=original)


def _attempt(path, s_grid, geom, limits, inertia, payload, reach, Ts) -> RetimeResult:
    """The fastest timing on one grid of s, with its samples' efforts and rates."""
    robot = robot_of(geom)
    _require_reachable(path, path.derivatives(s_grid)[0], s_grid, geom, reach)
    k = coefficients(path, s_grid, geom, limits, inertia, payload)
    if not all(np.isfinite(x).all() for x in (k.a, k.b, k.c)):
        i = int(np.flatnonzero(~np.isfinite(k.c).all(axis=(1, 2)) | ~np.isfinite(k.a + k.b).all(axis=(1, 2)))[0])
        raise Infeasible(f"the efforts do not exist at s = {s_grid[i]:.6g} (the forward singularity)", s_grid[i])
    _require_static(k, limits.of(robot))  # judged against the given bounds
    limits = _margined(k, limits, robot)
    effort = limits.of(robot).effort
    # Rest to rest between the holds, each piece its own problem; a hold takes no time.
    cut = np.flatnonzero(np.isin(s_grid, np.ravel(path.holds)))
    pieces = np.r_[0, cut, len(s_grid) - 1].reshape(-1, 2)  # (first, last) grid index of each moving piece
    sd = np.zeros(len(s_grid))
    for i, j in pieces:
        sd[i : j + 1] = _solve(k.part(i, j + 1), effort, robot.title)
    hold = np.zeros(len(s_grid) - 1, dtype=bool)
    hold[pieces[1:, 0] - 1] = True  # the interval from a hold's start to its end
    with np.errstate(divide="ignore"):
        dt = np.where(hold, 0.0, 2 * np.diff(s_grid) / (sd[:-1] + sd[1:]))
    if not np.isfinite(dt).all():
        i = int(np.flatnonzero(~np.isfinite(dt))[0])
        raise Infeasible(f"the path cannot move past s = {s_grid[i]:.6g} within the bounds", s_grid[i])
    t_grid = np.r_[0.0, np.cumsum(dt)]
    if t_grid[-1] / Ts > MAX_SAMPLES:
        flags = ", ".join(["--max-joint-speed"] + [KINDS[kind][4] for kind in KINDS if kind in robot.kinds])
        raise Infeasible(
            f"the fastest timing within the bounds takes {t_grid[-1]:.6g} s, over {MAX_SAMPLES:.0e} samples at "
            f"{Ts * 1e3:g} ms: too slow to write; raise the bounds ({flags})"
        )
    t, s, sdot, sddot = _timing(s_grid, sd, t_grid, Ts)
    mu, d1, d2 = path.derivatives(s)
    samples = TaskSamples(t, mu, d1 * sdot[:, None], d1 * sddot[:, None] + d2 * (sdot * sdot)[:, None])
    _require_reachable(path, mu, s, geom, reach)
    rho = efforts(samples, geom, inertia, payload, keep=True).series[0]
    qdot = np.einsum("nij,nj->ni", robot.jacobian(mu, geom), samples.dmu)
    return RetimeResult(path, limits, s_grid, sd, t_grid, samples, s, rho, qdot, robot)


def _around_holds(path: GeometricPath, s_grid) -> np.ndarray:
    """The grid with each hold one interval of it: no point inside a hold or beside one of its ends."""
    ends = np.ravel(path.holds)
    if not len(ends):
        return s_grid
    beside = np.min(np.abs(s_grid[:, None] - ends[None, :]), axis=1) <= MIN_STEP
    return np.union1d(s_grid[~path.in_hold(s_grid) & ~beside], ends)


def _refined(s_grid, s, over) -> np.ndarray:
    """The grid with more points where the samples at path parameters s go over a bound (``over``).

    Each such sample and its neighbours join the grid, and so do the quarter points of their grid
    intervals: there the timing changes faster than the grid sees (where the path stops and turns, as
    at the polygon's corners), and halving the intervals closes in on it whatever the samples' spacing.
    """
    near = np.convolve(over, np.ones(3), "same") > 0
    i = np.unique(np.clip(np.searchsorted(s_grid, s[near], side="right") - 1, 0, len(s_grid) - 2))
    lo, hi = s_grid[i], s_grid[i + 1]
    new = np.unique(np.r_[s[near], (3 * lo + hi) / 4, (lo + hi) / 2, (lo + 3 * hi) / 4])
    out = np.union1d(s_grid, new[np.min(np.abs(new[:, None] - s_grid[None, :]), axis=1) > MIN_STEP])
    keep = np.r_[True, np.diff(out) > MIN_STEP]
    keep[-1] = True  # the end stays at 1
    return out[keep]


def _require_reachable(path: GeometricPath, mu, s, geom, reach) -> None:
    """ReachError naming the first pose of ``mu`` (at parameters s) that breaks a reach limit of the robot."""
    robot = robot_of(geom)
    w = robot.worst_margin(robot.margins(mu, geom, reach))
    bad = np.logical_or.reduce([v < 0 for v in w.values()])
    if bad.any():
        i = int(np.argmax(bad))
        where = f"s = {s[i]:.6g}" + (f", t = {path.t0 + s[i] * (path.t1 - path.t0):.6g} s" if path.timed else "")
        raise ReachError(robot.check_pose(mu[i], geom, reach).violations, mu[i], prefix=f"the path at {where}: ")


def _require_static(k: Coefficients, bounds: JointBounds) -> None:
    """Infeasible where gravity alone (rho = c: the robot held still) needs more than a bound."""
    over = np.abs(k.c).max(axis=1) / bounds.effort  # (n, 6)
    if over.max() > 1:
        i, j = np.unravel_index(int(np.argmax(over)), over.shape)
        need, bound = float(np.abs(k.c[i, :, j]).max()), float(bounds.effort[j])
        joint = bounds.robot.joints[j]
        _, _, unit, _, flag = KINDS[joint.kind]
        raise Infeasible(
            f"gravity alone needs |rho_{joint.column}| = {need:.6g} {unit} at s = {k.s[i]:.6g}, above the bound "
            f"{bound:.6g} {unit} ({flag}): no timing can hold the platform there",
            float(k.s[i]),
            joint.column,
            need,
            bound,
        )


def _margined(k: Coefficients, limits: ActuatorLimits, robot: Robot) -> ActuatorLimits:
    """The bounds toppra is solved for: RTOL below the given ones, or less where gravity needs more.

    An effort bound that gravity alone (rho = c) needs more than bound / (1 + RTOL) of, at any joint of
    its kind, is solved at just above that need (never above the bound itself): the margin shapes the
    timing only. The bounds of a kind the robot has not stay None.
    """
    need = np.abs(k.c).max(axis=(0, 1)) if len(k.s) else np.zeros(6)  # (6,)
    changed = {}
    for kind, (effort, speed, *_) in KINDS.items():
        cols = [i for i, x in enumerate(robot.kinds) if x == kind]
        if not cols:
            continue
        bound, static = getattr(limits, effort), float(need[cols].max())
        changed[effort] = min(bound, max(bound / (1 + RTOL), static * (1 + 1e-9)))
        if getattr(limits, speed) is not None:
            changed[speed] = getattr(limits, speed) / (1 + RTOL)
    return dataclasses.replace(limits, **changed)


@dataclass(frozen=True)
class _Span:
    """What toppra asks of a path besides the constraints' coefficients: its interval of s and its dof."""

    path_interval: np.ndarray
    dof: int = 6


def _solve(k: Coefficients, effort: np.ndarray, title: str) -> np.ndarray:
    """toppra's fastest sd at the grid points k.s, from rest to rest, within |rho_i| <= effort[i] (6,).

    Infeasible if it finds none; ``title`` names the robot in toppra's description of the constraint.
    """
    bounds = np.tile(effort, 2)
    F = np.r_[np.eye(12), -np.eye(12)]
    g = np.r_[bounds, bounds]
    xmax = np.minimum(k.xmax, SD_MAX**2)
    xbound = np.stack([np.zeros_like(xmax), xmax], axis=1)
    ubound = np.tile([-SDD_MAX, SDD_MAX], (len(k.s), 1))

    def params(_path, gridpoints):
        n = len(gridpoints)
        return k.a.reshape(n, 12), k.b.reshape(n, 12), k.c.reshape(n, 12), F, g, ubound, xbound

    span = _Span(np.array([k.s[0], k.s[-1]]))
    algo = toppra.algorithm.TOPPRA([_MotorConstraint(params, title)], span, gridpoints=k.s, solver_wrapper="seidel")
    sdd, sd, _ = algo.compute_parameterization(0.0, 0.0)
    if sd is None or not np.isfinite(sd).all():
        code = algo.problem_data.return_code
        raise Infeasible(f"toppra finds no timing within the bounds ({code.value})")
    return np.asarray(sd, dtype=float)


def _timing(s_grid, sd, t_grid, Ts: float):
    """s, sd, sdd at every multiple of Ts and at the end, for constant sdd between grid points."""
    T = float(t_grid[-1])
    t = np.arange(0.0, T, Ts)
    t = np.r_[t, T] if T - t[-1] > 1e-9 * max(T, 1.0) else np.r_[t[:-1], T]
    i = np.clip(np.searchsorted(t_grid, t, side="right") - 1, 0, len(s_grid) - 2)
    x = sd * sd
    u = (x[1:] - x[:-1]) / (2 * np.diff(s_grid))  # sdd on each interval
    tau = t - t_grid[i]
    sdot = np.maximum(sd[i] + u[i] * tau, 0.0)
    s = np.clip(s_grid[i] + sd[i] * tau + 0.5 * u[i] * tau * tau, 0.0, 1.0)
    s[-1], sdot[-1] = 1.0, sd[-1]
    return t, s, sdot, u[i]


__all__ = [
    "MAX_GRID",
    "MAX_SAMPLES",
    "ActuatorLimits",
    "JointBounds",
    "KINDS",
    "GeometricPath",
    "RetimeResult",
    "Infeasible",
    "Coefficients",
    "coefficients",
    "retime",
]
