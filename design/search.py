"""Size a design for a task and certify it over the whole task (Sect. 4.1, SPEC sections 7 and 10).

``optimize`` runs the GA (or DE) of ``design.ga`` on the ``SizingProblem`` of the task's
robot, then certifies the answer over the whole task (exactly for the limits a robot has
in closed form over a box, dense and refined for the others and along paths). A pose the
certificate finds broken joins the active set and the search goes on. The active set
starts small (a box's corners, edge midpoints and face centres; a path every 0.5 s), so
each generation costs little, and the certificate keeps the answer honest.

For a task other than a box, a robot whose ``task_variables`` the task alone fixes (the
6-UPS's L_min and stroke: the least leg length the task reaches, and the rest up to the
longest) has them set from the task's poses (``robot.sized_for_poses``), and the search
goes over its other variables. The 3-RPRS's d_max is searched with r and l, as it always
was: its optima stay those it always had (``Robot.task_sized``).
"""

from __future__ import annotations

import math
import time
from concurrent.futures import Executor
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from rprs.dynamics.params import MAX_LENGTH
from rprs.dynamics.robot import Robot, get
from rprs.util.figures import HIDDEN, in_a_row, legend, once, panel_axes, with_unit

from .ga import DE, GA, Draws, MaxGenerations, Stall, best_index, check_seed, minimize
from .ga import Feasible as FirstFeasible
from .objectives import BIG as BIG_EFFORT
from .objectives import UNITS
from .problem import TASK_SLACK, SizingProblem, evaluate_population, polish
from .task import BoxTask, Task
from .workspace import Report

# The least any design variable is given when a design is made of a row (a stroke of 0 m is no design).
LEAST = 1e-9
# What a search that found nothing, and proved nothing, may say of the budget.
MAY_FIND = "A larger budget (--pop, --generations) may find one"
FAR = 1e3  # an effort bound this many times below the closest design's peak: change the bound, not the budget
NUMBERS = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five", 6: "six"}


def default_bounds(robot: Robot) -> np.ndarray:
    """(n, 2) the robot's bounds on its design variables, m (eq. 32 for the 3-RPRS)."""
    return np.array([[v.low, v.high] for v in robot.variables])


def check_bounds(bounds, robot: Robot | str = "rprs") -> np.ndarray:
    """The bounds as an (n, 2) array of finite (low, high) pairs with 0 <= low < high <= MAX_LENGTH, or ValueError."""
    rob = get(robot)
    names = [v.name for v in rob.variables]
    b = np.asarray(bounds, dtype=float)
    if b.shape != (len(names), 2) or not np.all(np.isfinite(b)):
        count = NUMBERS.get(len(names), str(len(names)))
        raise ValueError(f"bounds are {count} finite (low, high) pairs for {', '.join(names)} in m")
    for name, (lo, hi) in zip(names, b):
        if not 0 <= lo < hi:
            raise ValueError(f"bound on {name}: need 0 <= low < high, got ({lo:g}, {hi:g}) m")
        if hi > MAX_LENGTH:
            raise ValueError(
                f"bound on {name}: {hi:g} m is beyond any physical design of this toolkit (at most {MAX_LENGTH:g} m)"
            )
    return b


def sizes_task_variables(robot: Robot, task, task_sized: bool | None = None) -> bool:
    """Whether a search sets the robot's ``task_variables`` from the task (True, False, or None: the default,
    for a task other than a box and a robot that is ``task_sized``)."""
    if task_sized is None:
        task_sized = robot.task_sized and not isinstance(task, BoxTask)
    return bool(task_sized and robot.task_variables)


def design_of(robot: Robot, row, like=None):
    """The robot's design (geometry) of a full row of its variables (m), each at least LEAST."""
    return robot.batch_of_x(np.maximum(np.asarray(row, dtype=float), LEAST)[None], like)[0]


# ----------------------------------------------------------------------------- results

# What a limit's margin (in the limit's own unit: rad, m, or "" for s) is drawn in: (unit, factor).
SHOWN_IN = {"rad": ("deg", math.degrees(1.0)), "m": ("mm", 1e3), "": ("1", 1.0)}


def objective_column(name: str) -> str:
    """An objective's column in a front's table (front.csv): size_m, torque_Nm, force_N, margin_s."""
    return f"{name}_{UNITS[name].replace(' ', '') or 's'}"


@dataclass
class FrontPoint:
    """One design of the front (x: its row of the robot's variables, m), with its exact objectives
    (SI; margin as the smallest s itself)."""

    x: np.ndarray
    objectives: dict
    certified: bool
    report: Report | None = None
    robot: str = "rprs"

    @property
    def geometry(self):
        return design_of(get(self.robot), self.x)

    def as_dict(self) -> dict:
        return {
            **{v.name: float(x) for v, x in zip(get(self.robot).variables, self.x)},
            "objectives": {k: float(v) for k, v in self.objectives.items()},
            "certified": self.certified,
        }


class DesignResult:
    """What a sizing run gives back, with one objective (``SizingResult``) or several (``ParetoResult``).

    Both have one shape: ``front`` (a list of FrontPoint: the chosen design alone for one
    objective, none when nothing is feasible), ``objectives`` (their names), ``feasible``,
    ``certified``, the search's ``history`` (a dict a generation), ``evaluations``, ``seconds``,
    ``generations``, ``message``, ``seed``, ``task``, ``limits``, ``bounds`` and ``robot``; a table
    (``to_pandas``, with its columns' units in ``df.attrs["units"]``), a figure (``plot``),
    ``as_dict`` and ``save``.
    """

    robot: str  # these three are fields of each result (dataclass), which __post_init__ completes
    limits: Any
    bounds: np.ndarray | None
    default_panels: tuple[str, ...] = ()  # what ``plot`` draws when not told (``panels`` gives their keys)

    def __post_init__(self):
        rob = get(self.robot)
        if self.limits is None:
            self.limits = rob.limits()
        if self.bounds is None:
            self.bounds = default_bounds(rob)

    @property
    def variables(self) -> tuple[str, ...]:
        return tuple(v.name for v in get(self.robot).variables)

    def variable_columns(self) -> dict[str, str]:
        """The design variables' columns (name_unit: r_m, l_m, ...) and their units."""
        return {f"{v.name}_{v.unit}": v.unit for v in get(self.robot).variables}

    def rows(self) -> tuple[list[dict], dict[str, str]]:
        """(rows, units): the table's rows and the unit of each column ("" for text and flags)."""
        raise NotImplementedError

    def to_pandas(self):
        """The run's designs as a table, SI; ``df.attrs["units"]`` maps every column to its unit ("" for text
        and flags, "1" for a pure number). One objective: one row (the chosen design, or the closest one when
        nothing is feasible): its variables, size_m, certified, feasible, the certificate's worst margin per
        limit and the design's exact peak efforts when the search bounded them. Several: a row per front
        point, as front.csv has."""
        import pandas as pd

        rows, units = self.rows()
        df = pd.DataFrame(rows, columns=list(units))
        df.attrs["units"] = units
        return df

    def panels(self, what=None) -> list[str]:
        """The keys of the axes ``plot`` draws for ``what`` (default ``default_panels``)."""
        raise NotImplementedError

    def plot(self, what=None, fig=None, *, ax=None, label: str | None = None, marks=(), **kwargs):
        """Draw the run, each axis labelled with its unit.

        Parameters
        ----------
        what : panels. One objective: "history" (the best feasible size per generation, m) and "margins"
            (the certificate's worst margin per limit as bars: deg, mm, or s itself); several: "front"
            (the front in every pair of objectives)
        fig : a figure to draw in: one this method drew with the same panels (drawn over) or an empty
            one; default a new pyplot figure
        ax : instead of fig, the axes to draw on, one per panel in the order of ``panels(what)``
        label : the run's name in the legends
        marks : (label, {objective: value}) pairs to show beside it: points beside a front, a level
            (its size) on the history
        kwargs : properties of the run's lines and markers

        Returns
        -------
        matplotlib.figure.Figure
        """
        keys = self.panels(what)
        fig, axes, new = panel_axes(keys, fig, ax, in_a_row, (4.6 * len(keys), 4.0))
        for key, a in zip(keys, axes):
            self.draw(key, a, label, marks, **kwargs)
        if new:
            fig.suptitle(self.title(), fontsize=10)
        return fig

    def draw(self, key: str, ax, label, marks, **kwargs) -> None:
        """Draw the panel ``key`` on ``ax``."""
        raise NotImplementedError

    def title(self) -> str:
        return ""


@dataclass
class SizingResult(DesignResult):
    """The answer of one optimisation run (one objective: the size).

    ``geometry`` is the certified (or best feasible) design, None when nothing is
    feasible; ``x`` its row of the robot's variables (m); ``report`` its certificate over
    the whole task. ``front`` is that design as a one-point front (``DesignResult``).
    """

    geometry: Any
    x: np.ndarray
    objective: float
    certified: bool
    feasible: bool
    evaluations: int
    seconds: float
    generations: int
    history: list[dict]
    report: Report | None
    binding: list[str]
    message: str
    method: str
    seed: int = 1
    task: Task | None = None
    limits: Any = None
    bounds: np.ndarray | None = None
    max_orientation_scale: float | None = None
    poses_scanned: int = 0  # the size of the active set at the end
    efforts: dict | None = None  # the effort bounds met, and the design's exact peaks (EffortTerms.describe)
    robot: str = "rprs"

    default_panels = ("history", "margins")

    @property
    def objectives(self) -> tuple[str, ...]:
        return ("size",)

    @property
    def front(self) -> list[FrontPoint]:
        """The chosen design as a one-point front ([] when nothing is feasible)."""
        if not self.feasible:
            return []
        return [
            FrontPoint(np.asarray(self.x), {"size": float(self.objective)}, self.certified, self.report, self.robot)
        ]

    def as_dict(self) -> dict:
        assert self.bounds is not None  # __post_init__ fills in the default
        out = {
            **{name: float(v) for name, v in zip(self.variables, self.x)},
            "objective": float(self.objective),
            "certified": self.certified,
            "feasible": self.feasible,
            "evaluations": self.evaluations,
            "seconds": self.seconds,
            "generations": self.generations,
            "binding": self.binding,
            "message": self.message,
            "method": self.method,
            "seed": self.seed,
            "poses_scanned": self.poses_scanned,
            "bounds": {k: [float(a), float(b)] for k, (a, b) in zip(self.variables, self.bounds)},
            "robot": self.robot,
        }
        if self.report is not None:
            out["certificate"] = self.report.as_dict()
        if self.max_orientation_scale is not None:
            out["max_orientation_scale"] = self.max_orientation_scale
        if self.efforts is not None:
            out["efforts"] = self.efforts
        return out

    def rows(self) -> tuple[list[dict], dict[str, str]]:
        rob = get(self.robot)
        units = self.variable_columns() | {objective_column("size"): "m", "certified": "", "feasible": ""}
        row: dict = {column: float(v) for column, v in zip(self.variable_columns(), self.x)}
        row |= {objective_column("size"): float(self.objective), "certified": self.certified}
        row["feasible"] = self.feasible
        for name in rob.limit_names:
            unit = rob.limit_units.get(name, "")
            column = f"{name}_margin_{unit}" if unit else f"{name}_margin"
            units[column] = unit or "1"
            worst = None if self.report is None else self.report.worst.get(name)
            row[column] = np.nan if worst is None else float(worst.margin)
        for key, name in (("peak_torque_Nm", "torque"), ("peak_force_N", "force")):
            if self.efforts is not None and key in self.efforts:
                units[objective_column(name)] = UNITS[name]
                row[objective_column(name)] = self.efforts[key]
        return [row], units

    def panels(self, what=None) -> list[str]:
        rob = get(self.robot)
        groups = list(dict.fromkeys(SHOWN_IN[rob.limit_units.get(n, "")][0] for n in rob.limit_names))
        if what is None:
            what = self.default_panels if self.report is not None else ("history",)
        names = [what] if isinstance(what, str) else list(what)
        if "margins" in names and self.report is None:
            raise ValueError(f"no certificate to draw: {self.message}")
        out: list[str] = []
        for n in names:
            if n not in ("history", "margins"):
                raise ValueError(f"unknown panel {n!r}: choose from history, margins")
            out += ["history"] if n == "history" else [f"margins:{u}" for u in groups]
        return out

    def draw(self, key: str, ax, label, marks, **kwargs) -> None:
        rob = get(self.robot)
        size = " + ".join(v.name for v in rob.variables)
        if key == "history":
            gen = [h["generation"] for h in self.history]
            best = [h["best_objective"] if h["best_violation"] == 0 else np.nan for h in self.history]
            name = label or f"{self.method.upper()}, best feasible"
            name += " (no generation feasible)" if np.all(np.isnan(best)) else ""
            (line,) = ax.plot(gen, best, label=name if label else once(ax, name), **kwargs)
            if self.certified:  # where the search ended: its design polished and certified
                ax.axhline(self.objective, color=line.get_color(), ls=":", lw=1, label=once(ax, "certified design"))
            for name, obj in marks:
                if "size" in obj and math.isfinite(obj["size"]):
                    ax.axhline(obj["size"], color="0.3", ls="--", lw=1, label=name)
            ax.set_xlabel("generation (count)")
            ax.set_ylabel(with_unit(f"best feasible {size}", "m"))
            ax.grid(alpha=0.3)
            legend(ax)
            return
        assert self.report is not None  # panels() asks for one
        shown = key.split(":", 1)[1]
        limits = [n for n in rob.limit_names if SHOWN_IN[rob.limit_units.get(n, "")][0] == shown]
        values, ticks = [], []
        for n in limits:
            w = self.report.worst[n]
            values.append(w.margin * SHOWN_IN[rob.limit_units.get(n, "")][1])
            legs = getattr(w, "legs", None)
            where = f"legs {legs[0]}, {legs[1]}" if legs else (f"leg {w.leg}" if w.leg else "")
            ticks.append(f"{n}\n{where}" if where else n)
        colours = ["tab:red" if v < 0 else "tab:green" for v in values]
        bars = ax.bar(range(len(values)), values, width=0.6, color=colours, label=label or HIDDEN, **kwargs)
        ax.bar_label(bars, fmt="%.3g", fontsize=8)
        # At least a degree, a millimetre or 0.01 of s tall: a margin of 1e-9 (a binding limit) is drawn
        # as the near-zero it is, not stretched to fill the axes.
        lo, hi = min([0.0, *values]), max([0.0, *values])
        span = max(hi - lo, {"deg": 1.0, "mm": 1.0, "1": 0.01}.get(shown, 0.0))
        ax.set_ylim(lo - (0.12 * span if lo < 0 else 0.0), max(hi, lo + span) + 0.12 * span)
        ax.set_xlim(-0.8, len(values) - 0.2)
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xticks(range(len(values)), ticks, fontsize=8)
        ax.set_xlabel("limit (name)")
        ax.set_ylabel(with_unit("worst margin", shown))
        ax.grid(alpha=0.3, axis="y")

    def title(self) -> str:
        state = "certified" if self.certified else ("feasible, not certified" if self.feasible else "infeasible")
        return f"{self.method.upper()} sizing ({get(self.robot).title}, seed {self.seed}): {state}"

    def design_file(self, inertia=None):
        """The design file of this result (raises ValueError when nothing was feasible)."""
        from rprs.dynamics.designfile import DesignFile, provenance

        if self.geometry is None:
            raise ValueError(f"no design to save: {self.message}")
        return DesignFile(
            self.geometry,
            self.limits,
            inertia,
            None if self.task is None else self.task.describe() | ({"efforts": self.efforts} if self.efforts else {}),
            None if self.report is None else self.report.as_dict(),
            provenance(self.method, self.seed, self.evaluations),
        )

    def save(self, path, inertia=None):
        """Write the design file (JSON, see ``rprs.dynamics.designfile``)."""
        return self.design_file(inertia).save(path)


# ----------------------------------------------------------------------------- the optimiser


def as_task(task, orientations=None) -> Task:
    """A task of ``design.task``, or a Box held at ``orientations`` (rows of angles, rad; default zero)."""
    if hasattr(task, "certify"):
        if orientations is not None:
            raise ValueError("orientations go with a box; a task carries its own")
        return task
    return BoxTask(task, orientations)  # a Box, as the first version took


_as_task = as_task  # the name it had


@dataclass(frozen=True)
class Search:
    """The settings a search runs with, so that a second search (with wider bounds, or without the effort
    bounds) is the first one changed in one place: ``search.run(task, **changes)``."""

    seed: int = 1
    pop: int = 50
    generations: int = 300
    stall: int = 50
    limits: Any = None
    executor: Executor | None = None
    workers: int = 1
    chunks: int | None = None
    method: str = "ga"
    robot: str = "rprs"
    task_sized: bool | None = None

    def run(self, task, **changes) -> SizingResult:
        opts: dict[str, Any] = {k: getattr(self, k) for k in self.__dataclass_fields__} | {"relax": False} | changes
        return optimize(task, **opts)

    @property
    def searched(self) -> str:
        """What was searched, for a message."""
        name = "the GA" if self.method == "ga" else "DE"
        return f"{name} (population {self.pop}, at most {self.generations} generations, seed {self.seed})"


def optimize(
    task,
    orientations=None,
    *,
    seed: int = 1,
    pop: int = 50,
    generations: int = 300,
    stall: int = 50,
    workers: int = 1,
    method: str = "ga",
    d_max_bound: float = 1.0,
    limits=None,
    progress=None,
    rounds: int = 12,
    executor: Executor | None = None,
    chunks: int | None = None,
    relax: bool = True,
    bounds=None,
    active_set: bool = True,
    stop_when_feasible: bool = False,
    efforts=None,
    initial=None,
    robot: str = "rprs",
    task_sized: bool | None = None,
) -> SizingResult:
    """Size a design for a task and certify it over the whole task.

    Parameters
    ----------
    task : a Box (held at ``orientations``, rows of angles in rad, default zero), or any
        task of ``design.task`` (BoxTask, PathTask, PoseTask, UnionTask)
    seed : seeds every random draw of the run (an integer in [0, 2^32 - 1])
    pop, generations, stall : GA population, generation cap, and generations without improvement to stop
        (``ga.MaxGenerations(generations) | ga.Stall(stall)``)
    workers : processes for evaluating the population, when no executor is given
    method : "ga" (DEAP) or "de" (scipy's differential evolution, the baseline)
    d_max_bound : upper bound on the 3-RPRS's stroke, m (eq. 32: 1 m); overridden by ``bounds``
    limits : the robot's reach limits (its defaults when None)
    bounds : (n, 2) bounds on the robot's variables, m (default the robot's: eq. 32 with
        d_max_bound for the 3-RPRS)
    progress : called with a dict per generation
    rounds : certificates at most (each that finds a broken pose grows the active set, and the search goes on)
    executor, chunks : evaluate the population over this executor, cut into ``chunks``
    relax : when nothing is feasible, run again with wider upper bounds to tell whether a
        bound binds, and what bound would admit a design
    active_set : start from the task's seed poses and grow (True), or scan the whole task
        grid from the start (False, the first version's method)
    stop_when_feasible : stop at the first certified feasible design (a feasibility test: ``ga.Feasible``)
    efforts : ``objectives.EffortTerms`` with effort bounds (max_torque, max_force) to meet
        along the task; the answer's peaks are checked on every sample
    initial : (m, n) designs (rows of the robot's variables, m) to start from (a warm start):
        the first members of the GA's first population, DE's first guess
    robot : the robot's name ("rprs", "ups"); a task (a box, a path) does not name it
    task_sized : set the robot's ``task_variables`` from the active set's poses (``robot.sized_for_poses``)
        rather than search them; default: for a task other than a box, for the robots that are ``task_sized``
    """
    from deap import tools as deap

    if method not in ("ga", "de"):
        raise ValueError(f"method must be 'ga' or 'de', got {method!r}")
    seed = check_seed(seed)
    rob = get(robot)
    task = as_task(task, orientations)
    limits = rob.limits() if limits is None else limits
    b = default_bounds(rob) if bounds is None else np.array(bounds, dtype=float)
    names = [v.name for v in rob.variables]
    if bounds is None and "d_max" in names:
        if not (math.isfinite(d_max_bound) and d_max_bound > 0):
            raise ValueError(f"d_max bound must be a positive length in m, got {d_max_bound}")
        b[names.index("d_max"), 1] = d_max_bound
    b = check_bounds(b, rob)
    t0 = time.perf_counter()
    problem = SizingProblem(
        task.seed_poses() if active_set else task.scan_poses(),
        limits,
        b,
        extra=efforts,
        robot=rob.name,
        task_sized=sizes_task_variables(rob, task, task_sized),
    )
    searched = problem.searched
    warm = None if initial is None else np.atleast_2d(np.asarray(initial, dtype=float))[:, searched]
    own = None
    if executor is None and workers > 1:
        from rprs.util.parallel import PoolExecutor
        from rprs.util.runtime import quiet_worker

        executor = own = PoolExecutor(workers, initializer=quiet_worker)
    book = deap.Logbook()
    draws = Draws(seed)  # this run's own generators
    algorithm = GA(pop) if method == "ga" else DE(pop)
    try:
        state, report, gens = None, None, 0
        budget = generations  # the cap of the first round; each round that grows the active set adds to it
        for _ in range(rounds):
            if method == "ga":
                stop = MaxGenerations(budget) | Stall(stall)
                stop = stop | FirstFeasible() if stop_when_feasible else stop
            else:
                stop = MaxGenerations(generations)
            res = minimize(
                problem,
                algorithm,
                stop,
                seed=draws,
                state=state,
                initial=warm,
                executor=executor,
                chunks=chunks,
                progress=progress,
                book=book,
            )
            state, X, F, G, gens = res.state, res.X, res.F, res.G, res.generations
            k = best_index(F, G, problem)
            if problem.violation(G)[k] > 0:
                x = X[k]
                break
            if not stop_when_feasible:
                # Polish the best and put it into the population in place of the worst.
                xp = polish(problem, X[k])
                if problem.size(xp) < problem.size(X[k]):
                    X, F, G = _replace_worst(problem, X, F, G, xp)
                    if method == "ga":
                        GA.adopt(state, X, F, G)
                    k = best_index(F, G, problem)
            x = X[k]
            row, report = certified(problem, task, problem.designs(x[None])[0])
            grew = efforts.refine(row) if efforts is not None else False  # exact peaks along the task
            if report.feasible and not grew:
                break
            # Broken between the scanned poses: scan those poses too, and go on.
            broken = [report.worst[name].pose for name in report.broken] + crossing_poses(task, report)
            if broken:
                problem.add_poses(np.array(broken))
            if method == "ga":
                GA.reevaluate(problem, state, executor, chunks)
                # The problem changed: give the search room to answer it (a stall and one more generation),
                # so that a round that adds poses late never leaves the answer uncertified for want of time.
                budget = max(budget, state.generation + stall + 1)
            report = None
    finally:
        if own is not None:
            own.shutdown()
    if report is None:  # the last round's design: the search's own (its certificate, if any, was broken)
        row = problem.designs(x[None])[0]
    V = problem.violation(G)
    feasible = bool(V[k] == 0)
    objective = float(np.sum(row)) if problem.task_sized else float(F[k, 0])
    own_ok = all(np.all(v >= 0) for v in rob.design_margins(row[None], limits).values())
    is_certified = bool(feasible and report is not None and report.feasible and own_ok)
    constraint_names = problem.constraint_names
    binding = [constraint_names[j] for j in np.flatnonzero(G[k] > 0)] if not feasible else []
    if feasible:
        on_bound = [name for name, v, (_, hi) in zip(names, row, b) if hi - v < 1e-4]
        message = "certified feasible" if is_certified else "feasible on the scan, not certified"
        if on_bound:
            message += f"; at the upper bound of {', '.join(on_bound)}"
    else:
        message = f"no feasible design found: {', '.join(binding)} cannot be met within the bounds"
        if relax:
            search = Search(
                seed,
                pop,
                generations,
                stall,
                limits,
                None if own is not None else executor,
                workers,
                chunks,
                method,
                rob.name,
                task_sized,
            )
            binding, message = _why_infeasible(task, search, problem.bounds, binding, efforts, row)
    return SizingResult(
        design_of(rob, row) if feasible else None,
        row,
        objective,
        is_certified,
        feasible,
        problem.evaluations,
        time.perf_counter() - t0,
        gens,
        list(book),
        report,
        binding,
        message,
        method,
        seed,
        task,
        limits,
        problem.bounds,
        poses_scanned=len(problem.poses),
        efforts=None if efforts is None else efforts.describe(row if feasible else None),
        robot=rob.name,
    )


def sized_for_task(robot: Robot, task, row, poses, limits) -> tuple[np.ndarray, Report, list]:
    """A design row with the robot's task variables set from the whole task, and its certificate.

    ``robot.sized_for_poses`` over the active set ``poses`` and the task's whole scan (with
    ``problem.TASK_SLACK`` more stroke reserve), raised where the certificate finds the continuous task going
    further between samples (its worst poses of a broken limit join the poses, up to four
    times), as ``least_d_max`` raises the 3-RPRS's stroke.

    Returns
    -------
    (row, report, poses added): the design's row (m), its certificate, and the poses beyond
    the scan it was sized on (for the active set).
    """
    slack = replace(limits, stroke_reserve=limits.stroke_reserve + TASK_SLACK)
    scan = np.concatenate([np.atleast_2d(poses), task.scan_poses()])
    row = robot.sized_for_poses(np.asarray(row, dtype=float)[None], scan, slack)[0]
    report = task.certify(design_of(robot, row), limits)
    added: list = []
    for _ in range(4):
        broken = [report.worst[name].pose for name in report.broken]
        if not broken:
            break
        scan = np.concatenate([scan, broken])
        new = robot.sized_for_poses(row[None], scan, slack)[0]
        if np.array_equal(new, row):  # nothing the task variables can mend
            break
        added += broken
        row, report = new, task.certify(design_of(robot, new), limits)
    return row, report, added


def certified(problem: SizingProblem, task, row) -> tuple[np.ndarray, Report]:
    """A design row of the problem's search and its certificate over the whole task; with ``task_sized``, its
    task variables set from the whole task (``sized_for_task``), the poses that needed more joining the active set."""
    rob = problem.rob
    if not problem.task_sized:
        return row, task.certify(design_of(rob, row), problem.limits)
    row, report, added = sized_for_task(rob, task, row, problem.poses, problem.limits)
    if added:
        problem.add_poses(np.array(added))
    return row, report


def _replace_worst(problem, X, F, G, x):
    """The population with x in place of its worst member (Deb's order), re-evaluated at x only."""
    worst = int(np.lexsort((F[:, 0], problem.violation(G)))[-1])
    Fx, Gx = problem.evaluate(x[None])
    X, F, G = X.copy(), F.copy(), G.copy()
    X[worst], F[worst], G[worst] = x, Fx[0], Gx[0]
    return X, F, G


def crossing_poses(task, report: Report) -> list:
    """Poses at the singularity crossings a path certificate found (they join the active set)."""
    if not report.crossings or not hasattr(task, "poses_at"):
        return []
    return list(task.poses_at(np.asarray(report.crossings)))


_crossing_poses = crossing_poses  # the name it had


def relaxed_upper(robot: Robot) -> np.ndarray:
    """Upper bounds far past any design the robot's own admit: 2.5 times them, up to whole metres
    (the 3-RPRS's r < 1 m, l < 2 m, d_max < 3 m)."""
    return np.ceil(2.5 * default_bounds(robot)[:, 1] - 1e-9)


def _why_infeasible(task, search: Search, bounds, binding, efforts, x):
    """(binding, message) when nothing is feasible: the limits and bounds that truly bind, and what was searched.

    With effort bounds the reach limits are tried alone first. The best design's broken
    constraints mix both kinds, and a bound far below any design's peak swamps the reach
    limits in the violation the search minimises: ``--max-torque 1e-300`` once came out
    as "elevation, max_torque" though the reach limits alone are easily met.
    """
    if efforts is None or not efforts.constraint_names:
        return _relaxed_hint(task, search, bounds, binding, efforts)
    alone = search.run(task, bounds=bounds, stop_when_feasible=True)
    if not alone.feasible:  # the reach limits bind on their own, whatever the efforts
        binding, hint = _relaxed_hint(task, search, bounds, alone.binding)
        return binding, f"{hint}. That is with the reach limits alone, before any effort bound"
    return _effort_bounds_bind(efforts, alone.x, x, search)


def _design_text(robot: Robot, x) -> str:
    return ", ".join(f"{v.name} = {float(value):.4f} {v.unit}" for v, value in zip(robot.variables, x))


def _effort_bounds_bind(efforts, x_reach, x_best, search: Search) -> tuple[list[str], str]:
    """(binding, message) when the reach limits alone admit a design but none found meets the effort bounds."""
    t_reach, f_reach, _ = efforts.exact(x_reach)
    t_best, f_best, _ = efforts.exact(x_best)
    given = [
        (name, bound, float(best[0]), unit)
        for name, bound, best, unit in (
            ("max_torque", efforts.max_torque, t_best, "N m"),
            ("max_force", efforts.max_force, f_best, "N"),
        )
        if bound is not None
    ]
    broken = [g for g in given if g[2] > g[1]] or given
    needs = [
        f"{name} = {bound:g} {unit}, where the closest design found needs "
        + (f"{peak:.4g} {unit}" if peak < BIG_EFFORT else "more than any finite effort (J is singular on its task)")
        for name, bound, peak, unit in broken
    ]
    far = [name for name, bound, peak, _ in broken if peak > FAR * bound]
    advice = (
        f"none comes within a factor {FAR:g} of {' or '.join(far)}: loosen the bound rather than the budget"
        if far
        else "a larger budget (--pop, --generations) may find one"
    )
    peaks = [f"peak torque {float(t_reach[0]):.4g} N m"] if t_reach is not None else []
    peaks += [f"peak force {float(f_reach[0]):.4g} N"] if f_reach is not None else []
    message = (
        f"no feasible design found: {' and '.join(needs)}. The reach limits alone are met "
        f"({_design_text(get(search.robot), x_reach)}: {', '.join(peaks)}), so the effort bounds are what binds; "
        f"{search.searched} found no design that meets them and the reach limits together; {advice}"
    )
    return [g[0] for g in broken], message


def _bound_flag(name: str) -> str:
    """The command line's option for a variable's upper bound (--r-bound, --d-max-bound, ...)."""
    return f"--{name.replace('_', '-')}-bound"


def _relaxed_hint(task, search: Search, bounds, binding, efforts=None):
    """(binding, message): why nothing is feasible, a bound (and which value would admit a design), or nothing
    found at all; the limits the message names are those it returns."""
    rob = get(search.robot)
    wide = bounds.copy()
    wide[:, 1] = np.maximum(bounds[:, 1], relaxed_upper(rob))
    relaxed = search.run(task, bounds=wide, efforts=efforts)
    names = [v.name for v in rob.variables]
    if not relaxed.feasible:
        binding = relaxed.binding or binding
        within = ", ".join(f"{name} < {hi:g} m" for name, hi in zip(names, wide[:, 1]))
        return binding, (
            f"no feasible design found: {', '.join(binding)} could not be met; "
            f"{search.searched} found none within {within} either. {MAY_FIND}"
        )
    over = [(k, relaxed.x[k]) for k in range(len(names)) if relaxed.x[k] > bounds[k, 1]]
    parts = [
        f"{names[k]} < {bounds[k, 1]:g} m binds: the best design needs {names[k]} = {v:.4f} m "
        f"({_bound_flag(names[k])} {math.ceil(v * 1000) / 1000:.3f} admits one)"
        for k, v in over
    ]
    if not parts:  # the wider search found one inside the bounds: the first search missed it
        size = " + ".join(names)
        return binding, (
            f"no feasible design found by {search.searched}, but one exists within the bounds "
            f"({size} = {relaxed.objective:.4f} m); a larger budget (--pop, --generations) finds it"
        )
    return binding, "infeasible within the bounds: " + "; ".join(parts) + f" [limits in tension: {', '.join(binding)}]"


# ----------------------------------------------------------------------------- the 3-RPRS's stroke for (r, l)


def least_d_max(task, r: float, l: float, limits=None) -> tuple[Any, Report]:
    """The 3-RPRS design (r, l, d_max) with the least stroke that the task needs, and its certificate over the task.

    d_max is the largest d_i over the task's scan plus ``limits.stroke_reserve``
    (``RPRS.sized_for_poses``), raised by the certificate's refined stroke margin where the
    continuous task goes a little further between samples. Only the stroke limit depends on
    d_max: the other limits of the certificate are those of (r, l) on the task, met or not.

    Parameters
    ----------
    task : any task of ``design.task`` (a PathTask for a path)
    r, l : platform radius and link length, m
    limits : the reach limits, with the stroke reserve kept at each end of the stroke, m

    Returns
    -------
    (Geometry, Report): the design and ``task.certify`` of it.
    """
    rob = get("rprs")
    limits = rob.limits() if limits is None else limits
    d_max = float(rob.sized_for_poses([[r, l, MAX_LENGTH]], task.scan_poses(), limits)[0, 2])
    geom = design_of(rob, [r, l, d_max])
    report = task.certify(geom, limits)
    for _ in range(4):
        w = report.worst["stroke"]
        side = rob.margins(w.pose, geom, limits, singularity=False)
        over = float(np.min(side["stroke_max"]))
        if over >= 0:
            break
        d_max = float(d_max - over + 4 * np.spacing(d_max))  # the refined peak of d lies between samples
        geom = design_of(rob, [r, l, d_max])
        report = task.certify(geom, limits)
    return geom, report


__all__ = [
    "DesignResult",
    "SizingResult",
    "FrontPoint",
    "objective_column",
    "Search",
    "optimize",
    "least_d_max",
    "check_bounds",
    "default_bounds",
    "design_of",
    "as_task",
    "crossing_poses",
    "relaxed_upper",
    "MAY_FIND",
    "sizes_task_variables",
    "sized_for_task",
    "certified",
    "evaluate_population",
]
