"""What a closed-loop run gives back: its time series, its metrics, and why it stopped.

The metrics (eqs. 39-40, crossings, peak efforts, design margins) accumulate chunk by
chunk in ``RunStats``, so a run streamed to disk has the same summary as one held in
memory, and both come from one place. The joints are the robot's (``robot.joints``): their
names head the effort columns, their kinds give the efforts' units. A run held in memory
tabulates itself (``to_pandas``, with every column's unit) and draws itself (``plot``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rprs.dynamics.pose import PLATFORM_LIMIT
from rprs.dynamics.robot import Joint, Robot, get, robot_of
from rprs.util.figures import HIDDEN, legend, once, panel_axes, with_unit

POSE_NAMES = ("x", "y", "z", "alpha", "beta", "gamma")
# The one definition of the joint efforts every plant reports (Table 4's peaks, the CSV's rho columns).
RHO_DOC = (
    "rho: the law's joint command J(mu_m)^-T tau_c at the measured pose mu_m, per joint of q (N m for a "
    "revolute joint, N for a prismatic one), the same on every plant; MuJoCo's actuators also carry the "
    "disturbance, J(mu_m)^-T tau_d, which rho leaves out"
)


def column_name(joint: Joint) -> str:
    """A joint's name in the CSV's effort columns: its own, with "theta" shortened to "th" ("th1", "d1", "L1").

    The 3-RPRS's columns have been rho_th1 .. rho_d3 since the first version.
    """
    return joint.name.replace("theta", "th")


def joint_columns(robot: Robot | str | None = None) -> tuple[str, ...]:
    """The effort columns' joint names of a robot (default the 3-RPRS: th1, th2, th3, d1, d2, d3)."""
    return tuple(column_name(j) for j in get(robot if robot is not None else "rprs").joints)


JOINT_NAMES = joint_columns("rprs")  # the 3-RPRS's, as they were
# What SimulationResult.plot draws (``SimulationResult.panels``), and the pose errors' panels of a run's plot.
PANELS = ("path", "errors", "efforts")
ERROR_PANELS = ("position_error", "orientation_error")


@dataclass
class GuardStop:
    """Where a run stopped because the mechanism stopped being physical (or, on a joint-actuated
    plant, where it crossed the forward singularity or needed an unbounded effort)."""

    time: float
    leg: int
    limit: str
    value: float

    def __str__(self):
        where = f"leg {self.leg}" if self.leg else "platform"  # leg 0: not one leg's limit
        value = "" if not math.isfinite(self.value) else f" ({self.value:.4g})"
        return f"stopped at t = {self.time:.3f} s: {where}: {self.limit}{value}"

    def as_dict(self) -> dict:
        out = {
            "time": self.time,
            "leg": self.leg or None,
            "limit": self.limit,
            "value": self.value if math.isfinite(self.value) else None,
            "message": str(self),
        }
        if not self.leg:
            out["leg_null_reason"] = (
                PLATFORM_LIMIT if "singularity" in self.limit else "the stop concerns the whole machine, not one leg"
            )
        if out["value"] is None:
            out["value_null_reason"] = "the limit has no finite value here"
        return out


@dataclass
class RunStats:
    """Metrics of a run, accumulated chunk by chunk (SPEC section 5, eqs. 39-40).

    ``geometry`` is the design (any robot's); ``limits`` its robot's reach limits (default the
    robot's own defaults), against which the design margins are reported. ``peak_rho`` is the
    largest |rho| per joint (``RHO_DOC``).
    """

    geometry: Any
    limits: Any = None
    n: int = 0
    sq_position: float = 0.0
    sq_orientation: float = 0.0
    crossings: list = field(default_factory=list)
    peak_rho: np.ndarray = field(default_factory=lambda: np.zeros(6))
    peak_rho_time: np.ndarray = field(default_factory=lambda: np.zeros(6))
    worst: dict = field(default_factory=dict)
    _last_s: float | None = None
    _last_t: float | None = None

    def __post_init__(self):
        self.robot = robot_of(self.geometry)
        if self.limits is None:
            self.limits = self.robot.limits()

    def update(self, t, mu_r, mu, rho, s) -> None:
        """Add the samples of one chunk (arrays with the samples first)."""
        if len(t) == 0:
            return
        self.n += len(t)
        self.sq_position += float(np.sum((mu_r[:, :3] - mu[:, :3]) ** 2))
        self.sq_orientation += float(np.sum((mu_r[:, 3:] - mu[:, 3:]) ** 2))
        s_all = s if self._last_s is None else np.r_[self._last_s, s]
        t_all = t if self._last_t is None else np.r_[self._last_t, t]
        sign = np.sign(s_all)
        k = np.flatnonzero(sign[1:] * sign[:-1] < 0) + 1
        self.crossings += [float(t_all[i]) for i in k]
        self._last_s, self._last_t = float(s[-1]), float(t[-1])
        a = np.abs(rho)
        a = np.where(np.isnan(a), np.inf, a)  # a non-finite effort is the largest there is
        j = np.argmax(a, axis=0)
        peak = a[j, np.arange(6)]
        better = peak > self.peak_rho
        self.peak_rho = np.where(better, peak, self.peak_rho)
        self.peak_rho_time = np.where(better, t[j], self.peak_rho_time)
        m = self.robot.margins(mu, self.geometry, self.limits, singularity=False)
        m["singularity"] = np.where(np.isfinite(s), s, -np.inf) - self.limits.s_min
        for name, v in self.robot.worst_margin(m).items():
            self.worst[name] = min(self.worst.get(name, np.inf), float(np.min(v)))

    @property
    def kappa_rms_mm(self) -> float | None:
        """Eq. 39 over every sample, transient included, mm; None for a run of one sample (the start)."""
        return None if self.n < 2 else 1e3 * math.sqrt(self.sq_position / self.n)

    @property
    def phi_rms_deg(self) -> float | None:
        """Eq. 40 over every sample, deg; None for a run of one sample (the start)."""
        return None if self.n < 2 else math.degrees(math.sqrt(self.sq_orientation / self.n))


@dataclass
class SimulationResult:
    """One closed-loop run: time series (unless streamed to a file), metrics, and what they mean.

    Arrays have the samples first: t (n,), mu_r, mu, dmu (the true state), tau (the law's
    task-space effort tau_c, N and N m), eta (observer), rho (the law's joint command
    J(mu_m)^-T tau_c at the measured pose, per joint of ``joints``: N m for a revolute joint, N for
    a prismatic one; see ``RHO_DOC``) each (n, 6), and s (n,, at the true pose).
    """

    stats: RunStats
    controller: str
    path: str
    plant: str = "casadi"
    t: np.ndarray | None = None
    mu_r: np.ndarray | None = None
    mu: np.ndarray | None = None
    dmu: np.ndarray | None = None
    tau: np.ndarray | None = None
    eta: np.ndarray | None = None
    rho: np.ndarray | None = None
    s: np.ndarray | None = None
    stop: GuardStop | None = None
    seconds: float = 0.0
    info: dict = field(default_factory=dict)
    csv: str | None = None  # where the time series went (the incomplete name for a run that stopped)

    @property
    def geometry(self):
        return self.stats.geometry

    @property
    def robot(self) -> Robot:
        return self.stats.robot

    @property
    def joints(self) -> tuple[str, ...]:
        """The robot's joint names, in the order of rho's columns."""
        return tuple(j.name for j in self.robot.joints)

    @property
    def effort_units(self) -> tuple[str, ...]:
        """rho's unit per joint: "N m" for a revolute joint, "N" for a prismatic one."""
        return tuple(j.effort_unit for j in self.robot.joints)

    @property
    def completed(self) -> bool:
        return self.stop is None

    @property
    def steps(self) -> int:
        return self.stats.n

    def _series(self) -> tuple[np.ndarray, np.ndarray]:
        """(mu_r, mu), held in memory unless the run was streamed to a file."""
        if self.mu is None:
            raise ValueError(f"this run was streamed to {self.csv}; its time series are there, not in memory")
        assert self.mu_r is not None  # the series are kept together
        return self.mu_r, self.mu

    @property
    def position_error(self) -> np.ndarray:
        """|p_r - p| per sample, m."""
        mu_r, mu = self._series()
        return np.linalg.norm(mu_r[:, :3] - mu[:, :3], axis=1)

    @property
    def orientation_error(self) -> np.ndarray:
        """|o_r - o| per sample, rad."""
        mu_r, mu = self._series()
        return np.linalg.norm(mu_r[:, 3:] - mu[:, 3:], axis=1)

    @property
    def kappa_rms_mm(self) -> float | None:
        return self.stats.kappa_rms_mm

    @property
    def phi_rms_deg(self) -> float | None:
        return self.stats.phi_rms_deg

    @property
    def singular_crossings(self) -> list[float]:
        """Times (s) at which s(mu) changes sign: the platform crossed the forward singularity."""
        return list(self.stats.crossings)

    @property
    def peak_rho(self) -> np.ndarray:
        """Largest |rho| per joint over the run (``RHO_DOC``): N m for a revolute joint, N for a prismatic one."""
        return self.stats.peak_rho.copy()

    def design_margins(self) -> dict[str, float]:
        """Worst margin to each design limit of SPEC section 1 over the run (reported, not enforced)."""
        return dict(self.stats.worst)

    def summary(self) -> dict:
        out = {
            "kappa_rms_mm": self.kappa_rms_mm,
            "phi_rms_deg": self.phi_rms_deg,
            "steps": self.steps,
            "seconds": self.seconds,
            "completed": self.completed,
            "stop": None if self.stop is None else self.stop.as_dict(),
            "singular_crossings": self.singular_crossings,
            "peak_rho": self.peak_rho.tolist(),
            "joints": list(self.joints),
            "peak_rho_units": list(self.effort_units),
            "design_margins": self.design_margins(),
            "controller": self.controller,
            "path": self.path,
            "plant": self.plant,
        }
        if self.stop is None:
            out["stop_null_reason"] = "nothing stopped the run: it ran its whole duration"
        if self.kappa_rms_mm is None:
            out["kappa_rms_mm_null_reason"] = out["phi_rms_deg_null_reason"] = (
                "the run has only its first sample, where the error is zero by construction"
            )
        if "max_constraint_violation_m" in self.info:
            out["max_constraint_violation_m"] = self.info["max_constraint_violation_m"]
        return out | self.csv_fields()

    def csv_fields(self) -> dict:
        """Where the time series went, for the summary: ``csv``, or (a run that did not complete, whose
        rows are no result and replaced none) ``csv`` null with ``incomplete_csv``; {} when not written."""
        if not self.csv:
            return {}
        if self.completed:
            return {"csv": self.csv}
        return {
            "csv": None,
            "csv_null_reason": "the run did not complete, so it replaced no earlier result; its rows are in "
            "incomplete_csv",
            "incomplete_csv": self.csv,
        }

    @property
    def units(self) -> dict[str, str]:
        """The unit of each column of ``to_pandas`` and of the CSV (``table_units``)."""
        return table_units(self.robot)

    def to_pandas(self):
        """The time series as a DataFrame, a column each (``table_columns``), SI; ``df.attrs["units"]`` maps
        every column to its unit (``units``). Raises ValueError for a run streamed to a file."""
        import pandas as pd

        self._series()
        df = pd.DataFrame(table_columns(self.t, self.mu_r, self.mu, self.tau, self.eta, self.rho, self.s, self.robot))
        df.attrs["units"] = self.units
        return df

    def panels(self, what=PANELS) -> list[str]:
        """The keys of the axes ``plot`` draws for ``what``: "path", "position_error", "orientation_error",
        and "efforts:<unit>" per kind of joint the robot has ("efforts:N m", "efforts:N")."""
        efforts = [f"efforts:{u}" for u in dict.fromkeys(self.effort_units)]
        return expand(what, {"path": ["path"], "errors": list(ERROR_PANELS), "efforts": efforts})

    def plot(self, what=PANELS, fig=None, *, ax=None, label: str | None = None, marks: bool = True, **kwargs):
        """Draw the run: its path, its pose errors and its joint efforts, each axis labelled with its unit.

        Parameters
        ----------
        what : panels, any of "path" (the reference, dashed, and the actual path in the x-y plane, mm),
            "errors" (|p_r - p| in mm and |o_r - o| in deg against t in s; "position_error" or
            "orientation_error" for one of them) and "efforts" (rho against t, a line per joint, one
            axes per effort unit: N m for the revolute joints, N for the prismatic ones)
        fig : a figure to draw in: one this method drew with the same panels (the run is drawn over
            what is there, to compare runs) or an empty one; default a new pyplot figure
        ax : instead of fig, the axes to draw on, one per panel in the order of ``panels(what)``
        label : the run's name in the legends (default "actual" on the path)
        marks : mark the forward-singularity crossings (dotted) and a guard stop (dashed, red) on the time axes
        kwargs : properties of the run's lines (color, lw, ls, ...)

        Returns
        -------
        matplotlib.figure.Figure

        Raises ValueError for a run streamed to a file (its series are there, not in memory).
        """
        mu_r, mu = self._series()
        keys = self.panels(what)
        times = sum(k != "path" for k in keys)
        size = (11.0 if "path" in keys and times else 6.5, max(4.5 if "path" in keys else 3.0, 2.3 * times))
        fig, axes, new = panel_axes(keys, fig, ax, path_beside_time, size)
        assert self.t is not None and self.rho is not None  # held with mu
        stop = None if self.stop is None else self.stop.time
        for key, a in zip(keys, axes):
            if key == "path":
                draw_path(a, mu_r, mu, label, stopped=self.stop is not None, **kwargs)
            elif key in ERROR_PANELS:
                error = self.position_error if key == "position_error" else self.orientation_error
                draw_error(a, key, self.t, error, label, **kwargs)
            else:
                unit = key.split(":", 1)[1]
                for j, joint in enumerate(self.robot.joints):
                    if joint.effort_unit == unit:
                        name = f"rho_{column_name(joint)}" + (f", {label}" if label else "")
                        a.plot(self.t, self.rho[:, j], label=name, **({"lw": 0.8} | kwargs))
                a.set_xlabel(with_unit("t", "s"))
                a.set_ylabel(with_unit("joint effort rho", unit))
                a.grid(alpha=0.3)
            if key != "path" and marks:  # named in the first time axes' legend
                mark_events(a, self.singular_crossings, stop, named=key == next(k for k in keys if k != "path"))
            if key not in ("path", "orientation_error"):
                legend(a)
        if new:
            fig.suptitle(f"{self.controller} on {self.path} ({self.plant} plant, {self.robot.title})")
        return fig

    def to_csv(self, path) -> Path:
        """Write the time series atomically (temporary file, then rename); returns where they went.

        A run that did not complete is no result: its rows go beside ``path``, under
        ``rprs.util.files.incomplete_name(path)``, and an earlier file at ``path`` stays as it was.
        """
        from rprs.dynamics.paths import write_table
        from rprs.util.files import incomplete_name

        self._series()
        cols = table_columns(self.t, self.mu_r, self.mu, self.tau, self.eta, self.rho, self.s, self.robot)
        target = Path(path) if self.completed else incomplete_name(path)
        return write_table(target, list(cols), np.column_stack(list(cols.values())))


def table_units(robot: Robot | str | None = None) -> dict[str, str]:
    """The unit of each column of ``table_columns`` (same order): t s; x, y, z m and the angles rad (and their
    references); tau N and N m, eta m/s^2 and rad/s^2; rho_<joint> N m or N by the joint's kind; s "1"."""
    units = {"t": "s"}
    for j, n in enumerate(POSE_NAMES):
        units[f"{n}_ref"] = units[n] = "m" if j < 3 else "rad"
    for j, n in enumerate(POSE_NAMES):
        units[f"tau_{n}"] = "N" if j < 3 else "N m"
        units[f"eta_{n}"] = "m/s^2" if j < 3 else "rad/s^2"
    for joint in get(robot if robot is not None else "rprs").joints:
        units[f"rho_{column_name(joint)}"] = joint.effort_unit
    units["s"] = "1"
    return units


# ----------------------------------------------------------------------------- figures


def expand(what, groups: dict[str, list[str]]) -> list[str]:
    """The panel keys of ``what`` (a name or names): a group's name stands for its keys, a key for itself."""
    names = [what] if isinstance(what, str) else list(what)
    keys = {k for ks in groups.values() for k in ks}
    out: list[str] = []
    for n in names:
        if n in groups:
            out += groups[n]
        elif n in keys:
            out.append(n)
        else:
            raise ValueError(f"unknown panel {n!r}: choose from {', '.join([*groups, *sorted(keys - set(groups))])}")
    return list(dict.fromkeys(out))


def path_beside_time(fig, keys) -> dict:
    """The x-y path on the left, the time panels stacked on the right sharing t (or either alone)."""
    timed = [k for k in keys if k != "path"]
    path = "path" in keys
    grid = fig.add_gridspec(
        max(len(timed), 1), 2 if path and timed else 1, width_ratios=[1, 1.4] if path and timed else None
    )
    out = {"path": fig.add_subplot(grid[:, 0])} if path else {}
    first = None
    for i, k in enumerate(timed):
        out[k] = fig.add_subplot(grid[i, -1], sharex=first)
        first = first or out[k]
    return out


def draw_path(ax, mu_r, mu, label=None, stopped: bool = False, **kwargs) -> None:
    """The reference (dashed) and the actual path in the x-y plane, mm; a cross where a guard stopped the run."""
    ax.plot(1e3 * mu_r[:, 0], 1e3 * mu_r[:, 1], color="k", ls="--", lw=1, label=once(ax, "reference"))
    (line,) = ax.plot(1e3 * mu[:, 0], 1e3 * mu[:, 1], label=label or once(ax, "actual"), **({"lw": 1} | kwargs))
    if stopped:
        ax.plot(1e3 * mu[-1, 0], 1e3 * mu[-1, 1], "x", ms=9, mew=2, color=line.get_color(), label=once(ax, "stop"))
    ax.set_xlabel(with_unit("x", "mm"))
    ax.set_ylabel(with_unit("y", "mm"))
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    legend(ax)


def draw_error(ax, key: str, t, error, label=None, **kwargs) -> None:
    """A pose error's norm against time: "position_error" (m, drawn in mm) or "orientation_error" (rad, in deg)."""
    if key == "position_error":
        ax.plot(t, 1e3 * np.asarray(error), label=label or HIDDEN, **({"lw": 0.8} | kwargs))
        ax.set_ylabel(with_unit("|p_r - p|", "mm"))
    else:
        ax.plot(t, np.degrees(error), label=label or HIDDEN, **({"lw": 0.8} | kwargs))
        ax.set_ylabel(with_unit("|o_r - o|", "deg"))
    ax.set_xlabel(with_unit("t", "s"))
    ax.grid(alpha=0.3, which="both")


def mark_events(ax, crossings, stop: float | None, named: bool = True) -> None:
    """Vertical lines at the forward-singularity crossings (dotted, grey) and at a guard stop (dashed, red), s;
    ``named``: in the legend."""
    for t in crossings:
        ax.axvline(t, color="0.5", ls=":", lw=0.8, label=once(ax, "singularity crossing") if named else HIDDEN)
    if stop is not None:
        ax.axvline(stop, color="tab:red", ls="--", lw=1, label=once(ax, "guard stop") if named else HIDDEN)


def table_columns(t, mu_r, mu, tau, eta, rho, s, robot: Robot | str | None = None) -> dict:
    """The CSV columns of a run, in order: t, then per pose coordinate its reference and value, ...

    ... then tau_<x> and eta_<x> per pose coordinate, rho_<joint> per joint of the robot (default
    the 3-RPRS; ``joint_columns``: the law's joint command at the measured pose, ``RHO_DOC``), and s.
    """
    cols = {"t": t}
    for j, n in enumerate(POSE_NAMES):
        cols[f"{n}_ref"] = mu_r[:, j]
        cols[n] = mu[:, j]
    for j, n in enumerate(POSE_NAMES):
        cols[f"tau_{n}"] = tau[:, j]
        cols[f"eta_{n}"] = eta[:, j]
    for j, n in enumerate(joint_columns(robot)):
        cols[f"rho_{n}"] = rho[:, j]
    cols["s"] = s
    return cols


__all__ = [
    "GuardStop",
    "RunStats",
    "SimulationResult",
    "table_columns",
    "table_units",
    "joint_columns",
    "column_name",
    "RHO_DOC",
    "POSE_NAMES",
    "JOINT_NAMES",
]
