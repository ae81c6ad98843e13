"""Pareto-optimal designs of any robot: DEAP's NSGA-II over size, peak efforts and the singularity margin.

The same problem as the single-objective sizing (``SizingProblem`` with ``EffortTerms``),
run by ``ga.minimize`` with ``ga.NSGA2``, the same feasibility-first handling and seeding:
a design that breaks a limit is given objectives worse than any feasible design's, ranked
by its violation (Deb's constrained domination), so DEAP's ``selNSGA2`` and
``selTournamentDCD`` work unchanged. Every point
of the front is certified over the whole task, with its efforts taken on every sample;
a broken pose or an unseen effort peak joins the active sets and the search goes on.
Each point is then polished onto the front (size minimised with no other objective
worse: an epsilon-constraint SLSQP step, the single-objective GA's hybrid step).
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rprs.dynamics.robot import get
from rprs.util.figures import legend, once, with_unit
from rprs.util.parallel import workers_of

from .ga import NSGA2, PENALTY, Draws, MaxGenerations, check_seed, minimize, nondominated
from .objectives import OBJECTIVES, PEAK_RTOL, UNITS, EffortTerms
from .problem import Reordered, SizingProblem, evaluate_population, polish
from .search import (
    DesignResult,
    FrontPoint,
    as_task,
    certified,
    check_bounds,
    crossing_poses,
    default_bounds,
    objective_column,
    sizes_task_variables,
)
from .task import Task

# The distribution indices of SBX and polynomial mutation: Deb's NSGA-II values (pymoo's defaults too).
# Wider than the single-objective GA's (30, 60), which converges on one point; a front must spread.
ETA_CX, ETA_MUT = NSGA2.eta_cx, NSGA2.eta_mut
# SLSQP's tolerance when a front point is polished: 1e-10 m of size, far below what a front can show.
POLISH_FTOL = 1e-10


def hypervolume(points: np.ndarray, reference: np.ndarray) -> float:
    """The hypervolume (minimisation) dominated by points and bounded by the reference point (moocore)."""
    import moocore

    pts = np.asarray(points, dtype=float)
    pts = pts[np.all(pts < reference, axis=1)]
    return float(moocore.hypervolume(pts, ref=np.asarray(reference, dtype=float))) if len(pts) else 0.0


@dataclass
class ParetoResult(DesignResult):
    """A certified Pareto front and how it was found (several objectives; ``DesignResult``'s shape)."""

    objectives: tuple
    front: list
    hypervolume: float
    reference: np.ndarray
    evaluations: int
    seconds: float
    generations: int
    history: list
    message: str
    seed: int
    task: Task | None = None
    limits: Any = None
    bounds: np.ndarray | None = None
    efforts: EffortTerms | None = None
    robot: str = "rprs"

    default_panels = ("front",)

    @property
    def feasible(self) -> bool:
        return bool(self.front)

    @property
    def certified(self) -> bool:
        """Whether there is a front and every point of it is certified."""
        return bool(self.front) and all(p.certified for p in self.front)

    def as_dict(self) -> dict:
        return {
            "objectives": list(self.objectives),
            "front": [p.as_dict() for p in self.front],
            "hypervolume": self.hypervolume,
            "hypervolume_reference": {
                k: float(v) for k, v in zip(self.objectives, _signed(self.reference, self.objectives))
            },
            "evaluations": self.evaluations,
            "seconds": self.seconds,
            "generations": self.generations,
            "feasible": self.feasible,
            "certified": self.certified,
            "message": self.message,
            "method": "nsga2",
            "seed": self.seed,
            "units": {k: UNITS[k] for k in self.objectives},
        } | ({"efforts": e} if (e := self._efforts()) else {})

    def _efforts(self) -> dict | None:
        """The bounds, payload and friction the front's efforts assumed; None when it took none."""
        return self.efforts.describe() if self.efforts is not None and self.efforts.needs_efforts else None

    def rows(self) -> tuple[list[dict], dict[str, str]]:
        """front.csv's rows: the point, its variables, its objectives, certified and its design file's name."""
        variables = self.variable_columns()
        units = {"point": ""} | variables | {objective_column(k): UNITS[k] or "1" for k in self.objectives}
        units |= {"certified": "", "design_file": ""}
        rows = [
            {
                "point": i,
                **dict(zip(variables, (float(x) for x in p.x))),
                **{objective_column(k): v for k, v in p.objectives.items()},
                "certified": p.certified,
                "design_file": f"design_{i:02d}.json",
            }
            for i, p in enumerate(self.front)
        ]
        return rows, units

    def panels(self, what=None) -> list[str]:
        names = [what] if isinstance(what, str) else list(what or self.default_panels)
        if any(n != "front" for n in names):
            raise ValueError(f"unknown panel {next(n for n in names if n != 'front')!r}: a front draws 'front'")
        return [f"front:{a}:{b}" for i, a in enumerate(self.objectives) for b in self.objectives[i + 1 :]]

    def draw(self, key: str, ax, label, marks, **kwargs) -> None:
        _, a, b = key.split(":")
        xs = [p.objectives[a] for p in self.front]
        ys = [p.objectives[b] for p in self.front]
        ax.plot(xs, ys, "o", label=label or once(ax, "certified front"), **({"color": "tab:blue"} | kwargs))
        for k, (name, obj) in enumerate(marks):
            if a in obj and b in obj and all(math.isfinite(obj[n]) for n in (a, b)):
                ax.plot(obj[a], obj[b], "s", ms=8, color=f"C{k + 1}", label=name)
        names = {  # what each objective is; the margin is the least s over the task, a pure number (not seconds)
            "size": "size " + " + ".join(v.name for v in get(self.robot).variables),
            "torque": "peak torque",
            "force": "peak force",
            "margin": "margin, the least s",
        }

        def label_of(n):
            return with_unit(names.get(n, n), UNITS[n] or "1")

        ax.set_xlabel(label_of(a))
        ax.set_ylabel(label_of(b))
        if b in ("torque", "force") and ys and max(ys) / max(min(ys), 1e-12) > 50:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
        legend(ax)

    def title(self) -> str:
        return f"Pareto front ({', '.join(self.objectives)}), NSGA-II, {len(self.front)} certified designs"

    def save(self, folder) -> list:
        """front.csv, a design file a point (design_00.json, ...) and front.png: the folder written whole.

        The files are written into a folder beside ``folder`` that takes its place only when complete
        (``rprs.util.files.staged_dir``): an earlier front there is replaced whole, with none of its files
        left over, and stays as it was if the write fails. A folder that holds anything else is refused
        (ValueError, see ``check_front_folder``). The figure is drawn off-screen, whatever the backend.
        """
        from rprs.dynamics.designfile import DesignFile, provenance
        from rprs.util.files import staged_dir

        target = check_front_folder(folder)
        rob = get(self.robot)
        certified_for = None if self.task is None else self.task.describe()
        if certified_for is not None and (e := self._efforts()):
            certified_for["efforts"] = e  # each point's peaks are its objectives
        names = ["front.csv"] + [f"design_{i:02d}.json" for i in range(len(self.front))] + ["front.png"]
        fig = front_figure(self, offscreen=True)
        with staged_dir(target) as folder:
            (folder / "front.csv").write_text(self.to_pandas().to_csv(index=False))
            for i, p in enumerate(self.front):
                DesignFile(
                    p.geometry,
                    self.limits,
                    rob.inertia() if self.efforts is None else self.efforts.inertia,
                    certified_for,
                    None if p.report is None else p.report.as_dict(),
                    provenance("nsga2", self.seed, self.evaluations) | {"objectives": p.objectives},
                ).save(folder / f"design_{i:02d}.json")
            fig.savefig(folder / "front.png", dpi=120, bbox_inches="tight", format="png")
        return [target / n for n in names]


FRONT_FILES = re.compile(r"(front\.csv|front\.png|design_[0-9]+\.json)")


def check_front_folder(folder) -> Path:
    """``folder`` as a Path, or ValueError naming what is wrong: a front folder is replaced whole, so it
    must be new, empty or hold a front's files alone (front.csv, front.png, design_NN.json), and must not
    be the current folder or hold it."""
    folder = Path(folder)
    if not folder.is_dir():
        return folder
    if Path.cwd().resolve().is_relative_to(folder.resolve()):
        raise ValueError(f"{folder} is the current folder or holds it; give a folder of its own for the front")
    foreign = sorted(p.name for p in folder.iterdir() if not FRONT_FILES.fullmatch(p.name))
    if foreign:
        shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
        raise ValueError(
            f"{folder} holds files that are not a front's ({shown}); a front replaces its folder whole: "
            "give a new or empty folder, or one that holds a front"
        )
    return folder


def _signed(v, names):
    """Back from minimised form: margin's sign restored."""
    return [-x if n == "margin" else x for x, n in zip(v, names)]


def front_figure(res: ParetoResult, marks=(), offscreen: bool = False):
    """The front in every pair of objectives (``res.plot``); ``marks`` are (label, {objective: value}) to show
    beside it. ``offscreen``: on a Figure of no backend's (for a file; pyplot never sees it)."""
    if not offscreen:
        return res.plot(marks=marks)
    from matplotlib.figure import Figure

    n = len(res.panels())
    return res.plot(fig=Figure(figsize=(4.6 * n, 4.0), layout="constrained"), marks=marks)


def pareto(
    task,
    objectives=("size", "torque"),
    *,
    seed: int = 1,
    pop: int = 52,
    generations: int = 120,
    max_torque: float | None = None,
    max_force: float | None = None,
    bounds=None,
    limits=None,
    inertia=None,
    payload: float = 0.0,
    friction=None,
    executor=None,
    chunks: int | None = None,
    progress=None,
    rounds: int = 6,
    more: int = 30,
    robot: str = "rprs",
    task_sized: bool | None = None,
) -> ParetoResult:
    """NSGA-II over two or three objectives of OBJECTIVES, with every front point certified.

    Parameters
    ----------
    task : a PathTask (or a union of paths): efforts need a trajectory
    objectives : two or three of "size", "torque", "force", "margin" (a torque needs revolute joints:
        the 6-UPS has none)
    pop : population, rounded up to a multiple of 4 (DEAP's selTournamentDCD)
    generations : generations of the first search; ``more`` after each round that grew an active set
    max_torque, max_force : bounds on the peak efforts (N m, N)
    bounds : (n, 2) bounds on the robot's variables, m (the robot's by default)
    limits, inertia : the robot's reach limits and nominal inertia (its defaults when None)
    robot : the robot's name; a path does not name it
    task_sized : set the robot's task variables from the task (``optimize``'s default when None)
    """
    seed = check_seed(seed)
    names = tuple(objectives)
    if not 2 <= len(names) <= 3 or len(set(names)) != len(names) or any(n not in OBJECTIVES for n in names):
        raise ValueError(f"give two or three distinct objectives from {', '.join(OBJECTIVES)}, got {names}")
    rob = get(robot)
    task = as_task(task)
    b = check_bounds(default_bounds(rob) if bounds is None else np.array(bounds, dtype=float), rob)
    extra_names = tuple(n for n in names if n != "size")
    terms = EffortTerms(task, extra_names, max_torque, max_force, inertia, payload, friction, limits, robot=rob.name)
    limits = terms.limits
    sized = sizes_task_variables(rob, task, task_sized)
    problem = SizingProblem(task.seed_poses(), limits, b, extra=terms, robot=rob.name, task_sized=sized)
    # Where each objective sits in the problem's F: size always first, then the effort terms in order.
    view = Reordered(problem, tuple(0 if n == "size" else 1 + extra_names.index(n) for n in names))
    algorithm = NSGA2(pop, ETA_CX, ETA_MUT)
    t0 = time.perf_counter()
    draws = Draws(seed)
    from deap import tools as deap

    book = deap.Logbook()
    state, gen, budget = None, 0, generations
    front, report_of = [], {}
    for round_ in range(rounds):
        res = minimize(
            view,
            algorithm,
            MaxGenerations(budget),
            seed=draws,
            state=state,
            executor=executor,
            chunks=chunks,
            progress=progress,
            book=book,
            note={"round": round_},
        )
        gen = res.generations
        # Certify the front: every pose, every effort sample.
        Xp, Fp, Gp = res.X, res.F, res.G
        ok = problem.violation(Gp) == 0
        if not ok.any():
            break
        idx = np.flatnonzero(ok)[nondominated(Fp[ok])]
        rows = problem.designs(Xp)
        # each design with its certificate (its task variables from the whole task, where sized)
        for i, (row, rep) in zip(idx, _fan_out(problem, executor, certified, [task] * len(idx), rows[idx])):
            rows[i], report_of[i] = row, rep
        grew = terms.refine(rows[idx], rtol=PEAK_RTOL)  # its figures are taken exactly below
        broken_any = False
        for i in idx:
            rep = report_of[i]
            if not rep.feasible:
                broken_any = True
                broken = [rep.worst[n].pose for n in rep.broken] + crossing_poses(task, rep)
                if broken:
                    problem.add_poses(np.array(broken))
        if not (grew or broken_any):
            front = [(rows[i], report_of[i]) for i in idx]
            break
        Fp, Gp = evaluate_population(view, Xp, executor, chunks)  # the problem changed: re-rank the population
        state = algorithm.ranked(view, Xp, Fp, Gp, draws, gen)
        budget = gen + more
    known: dict = {}
    points = _exact_front(front, terms, names, limits, known, executor)
    points = _polished(points, problem, terms, names, limits, task, known, executor)
    F = np.array([_minimised_row(p.objectives, names) for p in points]) if points else np.zeros((0, len(names)))
    reference = _reference(F)
    message = (
        "certified front"
        if points
        else "no feasible design found: the limits (and effort bounds) could not be met within the bounds"
    )
    return ParetoResult(
        names,
        points,
        hypervolume(F, reference) if points else 0.0,
        reference,
        problem.evaluations,
        time.perf_counter() - t0,
        gen,
        list(book),
        message,
        seed,
        task,
        limits,
        b,
        terms,
        rob.name,
    )


def _minimised_row(obj: dict, names) -> list:
    return [-obj[n] if n == "margin" else obj[n] for n in names]


def _reference(F: np.ndarray) -> np.ndarray:
    """The stated reference point: 10 % of each objective's range beyond the front's worst (or 10 % of it)."""
    if not len(F):
        return np.zeros(F.shape[1])
    worst, best = F.max(axis=0), F.min(axis=0)
    span = np.where(worst > best, worst - best, np.maximum(np.abs(worst), 1e-12))
    return worst + 0.1 * span


def _exact_peaks(terms: EffortTerms, X: np.ndarray) -> tuple:
    """(peak torque, peak force) of designs X over every sample (``EffortTerms.exact``, without its series)."""
    torque, force, _ = terms.exact(X)
    return torque, force


def _exact_front(front, terms: EffortTerms, names, limits, known=None, executor=None) -> list:
    """FrontPoints with exact objectives (efforts on every sample, the certified least s), nondominated.

    ``known`` maps a design's bytes to its exact peaks ({"torque": N m, "force": N}, those the robot has
    joints for), so a point is evaluated once. The designs to evaluate are cut into ``workers_of(executor)``
    chunks over the executor (each design's peaks are its own, so the cut changes no bit of them).
    """
    if not front:
        return []
    known = {} if known is None else known
    todo = [x for x, _ in front if x.tobytes() not in known]
    if todo and terms.needs_efforts:
        X = np.array(todo)
        n = 1 if executor is None else min(workers_of(executor), len(X))
        if n <= 1:
            parts = [_exact_peaks(terms, X)]
        else:
            parts = list(executor.map(_exact_peaks, [terms] * n, np.array_split(X, n)))
        torque, force = (None if parts[0][k] is None else np.concatenate([q[k] for q in parts]) for k in (0, 1))
        for i, x in enumerate(todo):
            known[x.tobytes()] = {n: float(v[i]) for n, v in (("torque", torque), ("force", force)) if v is not None}
    points = []
    for x, rep in front:
        obj = {"size": float(np.sum(x))}
        if terms.needs_efforts:
            obj |= known[x.tobytes()]
            over = (terms.max_torque is not None and obj["torque"] > terms.max_torque) or (
                terms.max_force is not None and obj["force"] > terms.max_force
            )
            if over:  # the exact peak breaks a bound the active samples did not see
                continue
        obj["margin"] = float(rep.worst["singularity"].margin + limits.s_min)
        points.append(FrontPoint(x, {n: obj[n] for n in names}, bool(rep.feasible), rep, terms.robot))
    F = np.array([_minimised_row(p.objectives, names) for p in points]) if points else np.zeros((0, len(names)))
    keep = nondominated(F)
    return sorted((points[i] for i in keep), key=lambda p: p.objectives[names[0]])


def _polished(points, problem, terms, names, limits, task, known, executor=None) -> list:
    """Every point of the front moved onto it: size minimised with no other objective worse (epsilon-
    constraint SLSQP on the active sets, as the single-objective GA's hybrid step); a point is replaced
    only when its polished design is certified, and the front is re-evaluated exactly."""
    if not points or "size" not in names:
        return points

    # Each point with caps on its other objectives, and the end of the front: the smallest design on size
    # alone, whatever its other objectives.
    smallest = min(points, key=lambda p: p.objectives["size"])
    starts = [(p.x, _caps_for(terms, p), POLISH_FTOL) for p in points] + [(smallest.x, None, 1e-14)]
    done = _fan_out(problem, executor, _polished_one, [task] * len(starts), *zip(*starts))
    candidates = []
    for p, (x, rep) in zip(points, done):
        # The polished design replaces the point: no objective of it is worse (to rounding), size is better.
        candidates.append((x, rep) if rep is not None and rep.feasible else (p.x, p.report))
    x, rep = done[-1]
    if rep is not None and rep.feasible:
        candidates.append((x, rep))
    return _exact_front(candidates, terms, names, limits, known, executor)


def _polished_one(problem: SizingProblem, task, x, caps, ftol) -> tuple:
    """(row, certificate) of the design polished from the full row x (polish works on the searched
    variables), certified when it is smaller than x; (row, None) when it is not."""
    y = problem.designs(polish(problem, x[problem.searched], caps=caps, ftol=ftol)[None])[0]
    return certified(problem, task, y) if np.sum(y) < np.sum(x) - 1e-12 else (y, None)


def _counted(fn, problem: SizingProblem, items: list) -> tuple[list, int]:
    """fn(problem, *item) for each item, and the evaluations they counted on problem (a worker's copy)."""
    before = problem.evaluations
    out = [fn(problem, *item) for item in items]
    return out, problem.evaluations - before


def _fan_out(problem: SizingProblem, executor, fn, *iterables) -> list:
    """fn(problem, *item) for each item of the iterables, in order, over the executor's workers (one share of
    the items each, every workers-th one); the evaluations the workers counted are added to problem's, so the
    result and the count are those of a loop in this process. In this process when there is no executor,
    and when the robot's task variables are sized from the task: a certificate then adds poses to the
    problem, which the next one starts from."""
    items = list(zip(*iterables))
    n = 1 if executor is None or problem.task_sized else min(workers_of(executor), len(items))
    if n <= 1:
        return [fn(problem, *item) for item in items]
    shares = list(executor.map(_counted, [fn] * n, [problem] * n, [items[k::n] for k in range(n)]))
    problem.evaluations += sum(count for _, count in shares)
    out: list = [None] * len(items)
    for k, (results, _) in enumerate(shares):
        out[k::n] = results
    return out


def _caps_for(terms: EffortTerms, point: FrontPoint) -> np.ndarray:
    """The point's values of the effort terms, in the order the problem computes them (-margin for margin)."""
    return np.array([-point.objectives[n] if n == "margin" else point.objectives[n] for n in terms.objectives])


__all__ = ["pareto", "ParetoResult", "FrontPoint", "hypervolume", "nondominated", "front_figure", "PENALTY"]
