"""Dynamics in the design loop: actuator efforts along a task as objectives and constraints.

SPEC section 7: the peak effort of the revolute joints (``torque``, N m) and of the
prismatic joints (``force``, N) of the nominal plant along the task at the control period;
``size`` is the sum of the robot's design variables (m: r + l + d_max for the 3-RPRS,
R_b + R_p + L_min + stroke for the 6-UPS); ``margin`` the smallest s along the task
(maximised). A robot without revolute joints (the 6-UPS) has no torque: asking for one is a
ValueError.

A generation cannot afford the efforts of every design at every 1 ms sample (120 001 on
the polygon), so they are taken on an active set of samples: every 0.5 s to start, and
every sample where a design the search returns has its peak. ``refine`` finds those
peaks (a scan every 10 ms, then every 1 ms sample around each peak) and grows the set;
the search goes on until its answers' peaks are the ones it optimised. The figures the
answers report come from ``exact``: every sample of the task.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from rprs.dynamics.effort import Efforts, TaskSamples, effort_library, efforts
from rprs.dynamics.params import Friction
from rprs.dynamics.robot import get
from rprs.util.runtime import memo

if TYPE_CHECKING:
    from .task import Task

OBJECTIVES = ("size", "torque", "force", "margin")
UNITS = {"size": "m", "torque": "N m", "force": "N", "margin": ""}
# The joints each effort objective (and bound) is the peak of.
KIND = {"torque": "revolute", "force": "prismatic"}
BIG = 1e12  # stands for an effort that does not exist (a singular J) in a search
# How far below a peak the active set's view of it may be, relative, for NSGA-II to stop refining.
# Where a design's peak is smooth in time (the circle), every new design's peak falls a hair between
# the active samples, so with no tolerance the active set grows every round and no front is returned.
# A front's figures are exact anyway (``exact``). ``optimize`` with effort bounds keeps refine's strict
# default: there a peak must meet its bound.
PEAK_RTOL = 1e-3


def parse_objectives(text: str) -> tuple[str, ...]:
    """'size,torque' -> ('size', 'torque'); two or three distinct names of OBJECTIVES."""
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    bad = [n for n in names if n not in OBJECTIVES]
    if bad:
        raise ValueError(f"unknown objective(s) {', '.join(bad)}; choose from {', '.join(OBJECTIVES)}")
    if len(set(names)) != len(names) or not 2 <= len(names) <= 3:
        raise ValueError(f"give two or three distinct objectives from {', '.join(OBJECTIVES)}, got {text!r}")
    return names


@memo
def _path_samples(path, Ts: float) -> TaskSamples:
    return TaskSamples.from_path(path, Ts)


def task_samples(task: Task, Ts: float = 1e-3) -> TaskSamples:
    """The trajectory of a task at the control period: a path's, or a union's paths' end to end."""
    from .task import PathTask, UnionTask

    if isinstance(task, PathTask):
        return _path_samples(task.path, Ts)
    if isinstance(task, UnionTask) and all(isinstance(t, PathTask) for t in task.tasks):
        parts = [_path_samples(t.path, Ts) for t in task.tasks if isinstance(t, PathTask)]  # all are: narrows t
        offsets = np.cumsum([0.0] + [p.t[-1] + Ts for p in parts[:-1]])
        return TaskSamples(
            *(
                np.concatenate([getattr(p, k) + (o if k == "t" else 0) for p, o in zip(parts, offsets)])
                for k in ("t", "mu", "dmu", "ddmu")
            )
        )
    raise ValueError("efforts need a task in time: a path (or paths), not a box or a pose list")


@dataclass
class EffortTerms:
    """The objectives beyond size, and the effort bounds, for ``SizingProblem.extra``.

    Parameters
    ----------
    task : a PathTask or a union of them (its trajectory at Ts)
    objectives : the objectives after ``size`` (any of torque, force, margin), in order
    max_torque, max_force : bounds on the peak efforts, N m and N (None: no bound)
    inertia : the nominal plant's inertia (the robot's default: Table 2 for the 3-RPRS)
    limits : the robot's reach limits (its defaults)
    robot : the robot's name; a torque (a force) it has no revolute (prismatic) joint for is a ValueError
    """

    task: Task
    objectives: tuple = ()
    max_torque: float | None = None
    max_force: float | None = None
    inertia: Any = None
    payload: float = 0.0
    friction: Friction | None = None
    limits: Any = None
    Ts: float = 1e-3
    seed_period: float = 0.5
    robot: str = "rprs"
    active: np.ndarray = field(init=False)

    def __post_init__(self):
        rob = get(self.robot)
        self.robot = rob.name
        if self.inertia is None:
            self.inertia = rob.inertia()
        if self.limits is None:
            self.limits = rob.limits()
        asked = {n for n in self.objectives if n in KIND}
        asked |= {n for n, bound in (("torque", self.max_torque), ("force", self.max_force)) if bound is not None}
        for name in sorted(asked):
            if KIND[name] not in rob.kinds:
                raise ValueError(
                    f"the {rob.title} has no {KIND[name]} joint, so no {name} objective or bound: its joints are "
                    f"{', '.join(j.name for j in rob.joints)} (ask for "
                    + " or ".join(n for n, k in KIND.items() if k in rob.kinds)
                    + ")"
                )
        self.active = np.zeros(0, dtype=int)
        if self.needs_efforts:  # only efforts need the trajectory; the margin objective works on any task
            n = len(self.samples)
            every = max(1, int(round(self.seed_period / self.Ts)))
            self.active = np.unique(np.r_[np.arange(0, n, every), n - 1])

    @property
    def samples(self) -> TaskSamples:
        """The task's trajectory at Ts, rebuilt (once a process) wherever the terms are evaluated."""
        return task_samples(self.task, self.Ts)

    @property
    def needs_efforts(self) -> bool:
        return (
            bool({"torque", "force"} & set(self.objectives))
            or self.max_torque is not None
            or self.max_force is not None
        )

    @property
    def constraint_names(self) -> list[str]:
        return [n for n, v in (("max_torque", self.max_torque), ("max_force", self.max_force)) if v is not None]

    def prepare(self) -> None:
        """Load the compiled effort model in this process (before a population fans out to workers)."""
        if self.needs_efforts:
            effort_library(self.robot, compiled=True)

    def _peaks(self, X, idx) -> tuple[np.ndarray | None, np.ndarray | None, Efforts]:
        """(peak torque, peak force, Efforts) of designs X (rows of the robot's variables) over samples idx;
        a peak the robot has no joint for is None, one that does not exist (a singular J) is BIG."""
        s = self.samples
        sub = TaskSamples(s.t[idx], s.mu[idx], s.dmu[idx], s.ddmu[idx])
        eff = efforts(sub, get(self.robot).batch_of_x(X), self.inertia, self.payload, self.friction)

        def finite(peak):
            return np.where(np.isfinite(peak), peak, BIG)

        torque = finite(eff.peak_torque) if eff.has("revolute") else None
        force = finite(eff.peak_force) if eff.has("prismatic") else None
        return torque, force, eff

    def __call__(self, X, margins) -> tuple[np.ndarray, np.ndarray]:
        """Objectives (pop, len(objectives)) to minimise and constraints (pop, m), met where <= 0."""
        X = np.atleast_2d(X)
        torque = force = None
        if self.needs_efforts:
            torque, force, _ = self._peaks(X, self.active)
        cols: list[np.ndarray] = []
        for name in self.objectives:
            if name == "torque":
                assert torque is not None  # needs_efforts
                cols.append(torque)
            elif name == "force":
                assert force is not None  # needs_efforts
                cols.append(force)
            elif name == "margin":  # maximise the least s: minimise its negative
                cols.append(-(margins["singularity"] + self.limits.s_min))
            else:
                raise ValueError(f"objective {name!r} is not an effort term")
        G: list[np.ndarray] = []
        with np.errstate(over="ignore"):  # a bound so far below a peak that the ratio overflows: an inf violation
            if self.max_torque is not None:
                assert torque is not None  # needs_efforts
                G.append(torque / self.max_torque - 1.0)
            if self.max_force is not None:
                assert force is not None  # needs_efforts
                G.append(force / self.max_force - 1.0)
        pop = len(X)
        F = np.stack(cols, axis=1) if cols else np.zeros((pop, 0))
        return F, (np.stack(G, axis=1) if G else np.zeros((pop, 0)))

    def describe(self, x=None) -> dict:
        """The effort bounds and what shapes the efforts; with a design x, its exact peaks along the
        task and which bounds are active (a peak within PEAK_RTOL of its bound)."""
        bounds = (("max_torque_Nm", self.max_torque), ("max_force_N", self.max_force))
        out: dict = {
            **{k: v for k, v in bounds if v is not None},  # a bound not given is left out, not null
            "payload_kg": self.payload,
            "friction": self.friction is not None,
            "Ts": self.Ts,
        }
        if x is not None and self.needs_efforts:
            torque, force, _ = self.exact(x)
            if torque is not None:
                out["peak_torque_Nm"] = float(torque[0])
            if force is not None:
                out["peak_force_N"] = float(force[0])
            pairs = (("max_torque", torque, self.max_torque), ("max_force", force, self.max_force))
            out["active"] = [n for n, peak, bound in pairs if bound is not None and peak[0] >= bound * (1 - PEAK_RTOL)]
        return out

    def exact(self, X):
        """Exact efforts of designs X over every sample: (peak torque, peak force, Efforts); a peak the robot
        has no joint for is None."""
        return self._peaks(np.atleast_2d(X), np.arange(len(self.samples)))

    def refine(self, X, coarse: int = 10, window: int = 10, rtol: float = 1e-12) -> bool:
        """Grow the active set where the peaks of designs X sit, and say whether it saw them too low.

        A scan every ``coarse`` samples, then every sample within ``window`` of each joint's
        coarse peak, finds each design's peak at the control period's resolution for the cost
        of a tenth of the samples; those samples (and their neighbours) join the active set.
        Returns True when a peak found so is above what the active set saw by more than
        ``rtol`` (relative), so that the search's view of those designs was optimistic and it
        must go on.
        """
        if not self.needs_efforts:
            return False
        X = np.atleast_2d(X)
        n = len(self.samples)
        scan = np.arange(0, n, coarse)
        _, _, eff = self._peaks(X, scan)
        k = np.searchsorted(self.samples.t, eff.peak_time.ravel())
        near = np.unique(np.clip(k[:, None] + np.arange(-window, window + 1)[None], 0, n - 1))
        t_fine, f_fine, fine = self._peaks(X, near)
        t_act, f_act, _ = self._peaks(X, self.active)
        k = np.searchsorted(self.samples.t, fine.peak_time.ravel())
        self.active = np.unique(np.r_[self.active, np.clip(np.r_[k - 1, k, k + 1], 0, n - 1)])
        pairs = ((t_fine, t_act), (f_fine, f_act))
        return bool(any(np.any(seen > act * (1 + rtol)) for seen, act in pairs if seen is not None and act is not None))


__all__ = ["OBJECTIVES", "UNITS", "PEAK_RTOL", "EffortTerms", "parse_objectives", "task_samples"]
