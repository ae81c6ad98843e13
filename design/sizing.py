"""Size r, l and d_max for a task (Sect. 4.1, SPEC section 7).

``SizingProblem.evaluate(X) -> (F, G)`` scores a whole population on the poses of its
active set at once. ``optimize`` runs a DEAP genetic algorithm on it, with
MATLAB-``ga``-like defaults and Deb's feasibility rules, then certifies the answer
over the whole task (exactly for a box's elevation, clearance and stroke; dense and
refined for the singularity and along paths). A pose the certificate finds broken
joins the active set and the GA goes on. The active set starts small (a box's
corners, edge midpoints and face centres; a path every 0.5 s), so each generation
costs little, and the certificate keeps the answer honest.

DEAP's own operators draw from the ``random`` module. Each run loads private copies
of DEAP's operator modules bound to the run's own ``random.Random``, so that runs are
reproducible, thread-safe and leave the global state alone.
"""

from __future__ import annotations

import importlib.util
import math
import random
import time
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass, field, replace
from types import SimpleNamespace
from typing import TYPE_CHECKING

import numpy as np

from rprs.dynamics import kinematics as kin
from rprs.dynamics.params import MAX_LENGTH, PSI, Geometry, GeometryBatch, ReachLimits
from rprs.parallel import workers_of

from .objectives import BIG as BIG_EFFORT
from .task import BoxTask, Task
from .workspace import Report

if TYPE_CHECKING:
    from deap import base

# Eq. 32: 0.04 < r < 0.4, 0.1 < l < 0.8, 0 < d_max < 1 (m).
EQ32 = np.array([[0.04, 0.4], [0.1, 0.8], [0.0, 1.0]])
VARIABLES = ("r", "l", "d_max")
BOUND_FLAGS = {"r": "--r-bound", "l": "--l-bound", "d_max": "--d-max-bound"}
LIMITS = kin.LIMIT_NAMES
# Distribution indices of SBX crossover and polynomial mutation: larger is more local.
ETA_CX, ETA_MUT = 30.0, 60.0
# Stop when the best improved by less than this (relative) over `stall` generations. MATLAB ga
# uses 1e-6; 1e-4 stops ~3x sooner and still lands within 0.05 % of hand-derived optima.
STALL_TOL = 1e-4
# Violations are compared in these units, so that no one limit swamps the others.
_SCALE = {"elevation": 1.0, "clearance": 0.01, "stroke": 0.1, "singularity": 0.1}
SEED_MAX = 2**32 - 1


def check_seed(seed) -> int:
    """One rule for every method: an integer in [0, 2^32 - 1]."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed <= SEED_MAX:
        raise ValueError(f"seed must be an integer in [0, {SEED_MAX}], got {seed!r}")
    return int(seed)


@dataclass
class SizingProblem:
    """Minimise r + l + d_max so that every pose of the active set meets every reach limit.

    Parameters
    ----------
    poses : (n, 6) the active set of poses, m and rad
    bounds : (3, 2) bounds on r, l, d_max in m; eq. 32 by default
    extra : optional objective/constraint terms (see ``design.pareto``): a callable
        ``extra(X, margins) -> (F_extra (pop, k), G_extra (pop, j))``
    """

    poses: np.ndarray
    limits: ReachLimits = ReachLimits()
    bounds: np.ndarray = field(default_factory=lambda: EQ32.copy())
    delta: float = 0.0
    psi: tuple = PSI
    extra: Callable[[np.ndarray, dict[str, np.ndarray]], tuple[np.ndarray, np.ndarray]] | None = None
    evaluations: int = 0

    def __post_init__(self):
        self.poses = np.atleast_2d(np.asarray(self.poses, dtype=float))

    def add_poses(self, poses) -> None:
        """Scan these poses too (certification adds the ones it finds broken)."""
        self.poses = np.concatenate([self.poses, np.atleast_2d(poses)], axis=0)

    def margins(self, X) -> dict[str, np.ndarray]:
        """Worst margin per limit of every design over every pose of the active set: each (pop,)."""
        batch = GeometryBatch.from_x(X, self.delta, self.psi)
        worst = kin.worst_margin(kin.margins(self.poses, batch, self.limits))
        self.evaluations += len(batch)
        return {name: w.min(axis=1) for name, w in worst.items()}

    def evaluate(self, X) -> tuple[np.ndarray, np.ndarray]:
        """Objectives F (pop, k) with r + l + d_max (m) first, and constraints G (pop, m), met where G <= 0.

        The first four constraints are minus the worst margin of each limit in LIMITS,
        scaled so that limits compare.
        """
        X = np.atleast_2d(np.asarray(X, dtype=float))
        m = self.margins(X)
        G = np.stack([-m[name] / _SCALE[name] for name in LIMITS], axis=1)
        F = X.sum(axis=1)[:, None]
        if self.extra is not None:
            F_extra, G_extra = self.extra(X, m)
            F, G = np.concatenate([F, F_extra], axis=1), np.concatenate([G, G_extra], axis=1)
        return F, np.maximum(G, -1e3)

    @staticmethod
    def violation(G) -> np.ndarray:
        return np.maximum(G, 0.0).sum(axis=1)

    def prepare(self) -> None:
        """Load in this process the compiled code that ``evaluate`` needs (the effort model, if any).

        Called before the population fans out, so that an executor that ships compiled
        libraries to its workers (Dask) has them to ship.
        """
        if self.extra is not None and hasattr(self.extra, "prepare"):
            self.extra.prepare()


def evaluate_population(problem: SizingProblem, X: np.ndarray, executor: Executor | None, chunks: int | None = None):
    """problem.evaluate over X, cut into row chunks over an executor; bitwise the numbers of one serial call.

    Parameters
    ----------
    problem : the SizingProblem (it travels with each chunk)
    X : (pop, 3) designs r, l, d_max in m
    executor : any ``concurrent.futures.Executor`` (only ``map`` is used), or None for this process
    chunks : how many chunks to cut X into; default ``workers_of(executor)``, what the backend
        says it runs at once (a pool's processes, a Dask cluster's worker threads)

    Every row of F and G depends on its own design only (the margins and efforts are
    elementwise over designs), so the cut changes no bit of the result; the tests hold it to that.
    """
    n = workers_of(executor) if chunks is None else int(chunks)
    if executor is None or n <= 1 or len(X) < 2 * n:
        return problem.evaluate(X)
    problem.prepare()
    before = problem.evaluations
    parts = list(executor.map(problem.evaluate, np.array_split(X, n)))
    # Counted here, once: a copy of the problem counts on a worker, but an in-process executor (threads,
    # or one that runs at once) counts on this very problem.
    problem.evaluations = before + len(X)
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


# ----------------------------------------------------------------------------- DEAP, with a private generator


def deap_tools(rnd: random.Random) -> SimpleNamespace:
    """DEAP's operator modules (crossover, mutation, selection, emo), private copies drawing from ``rnd``."""
    mods = {}
    for name in ("crossover", "mutation", "selection", "emo"):
        spec = importlib.util.find_spec(f"deap.tools.{name}")
        assert spec is not None and spec.loader is not None  # DEAP's own modules, found on disk
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        vars(mod)["random"] = rnd  # the copy's global name `random`
        mods[name] = mod
    return SimpleNamespace(**mods)


def fitness_class(n_objectives: int):
    """A DEAP Fitness minimising (violation, objectives...) lexicographically: Deb's rules."""
    from deap import base

    return type(f"Fitness{n_objectives}", (base.Fitness,), {"weights": (-1.0,) * n_objectives})


class Individual(list):
    """A design [r, l, d_max] with a DEAP fitness."""

    fitness: base.Fitness


def make_population(X, fitness) -> list[Individual]:
    pop = []
    for x in X:
        ind = Individual(float(v) for v in x)
        ind.fitness = fitness()
        pop.append(ind)
    return pop


def _stalled(book, stall, tol=STALL_TOL) -> bool:
    """MATLAB ga's rule: the best changed by less than tol (relative) over the last `stall` generations."""
    if len(book) <= stall:
        return False
    then, now = book[-1 - stall], book[-1]
    if now["best_violation"] > 0:  # nothing feasible yet: watch the violation instead
        return then["best_violation"] - now["best_violation"] <= tol * then["best_violation"]
    if then["best_violation"] > 0:
        return False
    return then["best_objective"] - now["best_objective"] <= tol * abs(then["best_objective"])


@dataclass
class GAState:
    """Where one GA run stands, so that the certification loop can change the problem and go on."""

    pop: list
    F: np.ndarray
    G: np.ndarray
    generation: int = 0


def _assign(pop, F, G, problem):
    V = problem.violation(G)
    for ind, v, f in zip(pop, V, F[:, 0]):
        ind.fitness.values = (float(v), float(f))


def ga_run(
    problem,
    tools,
    rng,
    state: GAState | None,
    *,
    pop_size,
    generations,
    stall,
    executor,
    chunks,
    progress,
    book,
    stop_when_feasible=False,
    initial=None,
) -> GAState:
    """Generations of the single-objective GA until a stall, the cap, or (optionally) a feasible best.

    Elitism (5 %), binary tournaments (DEAP's selTournament), SBX crossover for 80 % of
    the rest and polynomial mutation for the others (DEAP's bounded operators).
    ``initial`` (m, 3) designs take the first places of a fresh population (a warm start).
    """
    from deap import tools as deap

    lo, hi = problem.bounds[:, 0], problem.bounds[:, 1]
    low, up = list(lo), list(hi)
    Fit = fitness_class(2)
    elite = max(1, math.ceil(0.05 * pop_size))
    n_cross = round(0.8 * (pop_size - elite))
    if state is None:
        X = lo + (hi - lo) * rng.random((pop_size, 3))
        if initial is not None:  # drawn all the same, so a warm start leaves the later draws as they were
            warm = np.clip(np.atleast_2d(np.asarray(initial, dtype=float)), lo, hi)[:pop_size]
            X[: len(warm)] = warm
        F, G = evaluate_population(problem, X, executor, chunks)
        state = GAState(make_population(X, Fit), F, G)
    _assign(state.pop, state.F, state.G, problem)
    start = len(book)
    while state.generation < generations:
        state.generation += 1
        best = deap.selBest(state.pop, 1)[0]
        record = {
            "generation": state.generation,
            "best_objective": best.fitness.values[1],
            "best_violation": best.fitness.values[0],
            "feasible_share": float(np.mean([i.fitness.values[0] == 0 for i in state.pop])),
            "evaluations": problem.evaluations,
        }
        book.record(**record)
        if progress:
            progress(record)
        if len(book) - start > stall and _stalled(book, stall):
            break
        if stop_when_feasible and record["best_violation"] == 0:
            break
        children = [Individual(i) for i in deap.selBest(state.pop, elite)]
        parents = tools.selection.selTournament(state.pop, 2 * math.ceil(n_cross / 2) + pop_size, tournsize=2)
        pairs = iter(parents)
        while len(children) < elite + n_cross:
            a, c = Individual(next(pairs)), Individual(next(pairs))
            tools.crossover.cxSimulatedBinaryBounded(a, c, eta=ETA_CX, low=low, up=up)
            children += [a, c]
        children = children[: elite + n_cross]
        while len(children) < pop_size:
            m = Individual(next(pairs))
            tools.mutation.mutPolynomialBounded(m, eta=ETA_MUT, low=low, up=up, indpb=1.0)
            children.append(m)
        X = np.clip(np.array(children, dtype=float), lo, hi)
        state.F, state.G = evaluate_population(problem, X, executor, chunks)
        state.pop = make_population(X, Fit)
        _assign(state.pop, state.F, state.G, problem)
    return state


def polish(problem: SizingProblem, x0: np.ndarray, safety: float = 1e-12, caps=None, ftol: float = 1e-14) -> np.ndarray:
    """The GA's best refined by a local NLP on the active set (MATLAB ga's hybrid function, fmincon).

    Minimise r + l + d_max with every margin of every active pose (per leg and side) kept
    above ``safety`` (scaled as the GA's constraints), by SLSQP from x0. ``caps`` bounds the
    problem's other objectives (its ``extra`` columns) from above: the epsilon-constraint
    step that moves a Pareto point onto the front without giving up any other objective.
    The answer is the farthest point towards SLSQP's solution that the active set still
    admits (bisection on the segment), so it is never worse, nor less feasible, than x0.
    ``ftol`` is SLSQP's: the default drives a single optimum to the last digit; a front,
    whose points only need to be on it, can stop sooner and spend its evaluations on the search.
    """
    from scipy.optimize import minimize

    lo, hi = problem.bounds[:, 0], problem.bounds[:, 1]

    def cons(x, tighten=0.0):
        """Every constraint, >= 0 where met; ``tighten`` asks SLSQP for a little more than is needed."""
        problem.evaluations += 1  # one design on the active set, as a GA evaluation: the budget counts it
        batch = GeometryBatch.from_x(x[None], problem.delta, problem.psi)
        m = kin.margins(problem.poses, batch, problem.limits)
        parts = [np.ravel(m[k][0]) / _SCALE[kin.MARGIN_KEYS[k]] - safety for k in kin.MARGIN_KEYS]
        if problem.extra is not None:  # the effort bounds, G <= 0, and the caps on the other objectives
            worst = {name: w.min(axis=1) for name, w in kin.worst_margin(m).items()}
            F_extra, G_extra = problem.extra(x[None], worst)
            parts.append(-G_extra[0])
            if caps is not None:  # no other objective worse than at x0 (x0 itself sits on these)
                parts.append((caps - F_extra[0]) / np.maximum(np.abs(caps), 1e-9))
        return np.maximum(np.concatenate(parts), -1e3) - tighten

    def feasible(x):
        return bool(np.all(cons(x) >= 0))

    if not feasible(x0):
        return x0
    try:
        # SLSQP may end a hair outside its constraints: ask it for 1e-10 more than the check needs.
        res = minimize(
            lambda x: float(np.sum(x)),
            x0,
            jac=lambda x: np.ones(3),
            method="SLSQP",
            bounds=list(zip(lo, hi)),
            constraints=[{"type": "ineq", "fun": lambda x: cons(x, 1e-10)}],
            options={"maxiter": 200, "ftol": ftol},
        )
    except (ValueError, np.linalg.LinAlgError):
        return x0
    x1 = np.clip(res.x, lo, hi)
    if not np.all(np.isfinite(x1)) or np.sum(x1) >= np.sum(x0):
        return x0
    if feasible(x1):
        return x1
    a, b = 0.0, 1.0  # x0 + a (x1 - x0) is feasible; + b is not
    for _ in range(60):
        mid = 0.5 * (a + b)
        if feasible(x0 + mid * (x1 - x0)):
            a = mid
        else:
            b = mid
    return x0 + a * (x1 - x0)


def best_index(F, G, problem) -> int:
    """Deb's order: least violation, then the least first objective."""
    return int(np.lexsort((F[:, 0], problem.violation(G)))[0])


# ----------------------------------------------------------------------------- results


@dataclass
class SizingResult:
    """The answer of one optimisation run.

    ``geometry`` is the certified (or best feasible) design, None when nothing is
    feasible; ``report`` its certificate over the whole task.
    """

    geometry: Geometry | None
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
    limits: ReachLimits = ReachLimits()
    bounds: np.ndarray = field(default_factory=lambda: EQ32.copy())
    max_orientation_scale: float | None = None
    poses_scanned: int = 0  # the size of the active set at the end
    efforts: dict | None = None  # the effort bounds met, and the design's exact peaks (EffortTerms.describe)

    def as_dict(self) -> dict:
        out = {
            "r": float(self.x[0]),
            "l": float(self.x[1]),
            "d_max": float(self.x[2]),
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
            "bounds": {k: [float(a), float(b)] for k, (a, b) in zip(VARIABLES, self.bounds)},
        }
        if self.report is not None:
            out["certificate"] = self.report.as_dict()
        if self.max_orientation_scale is not None:
            out["max_orientation_scale"] = self.max_orientation_scale
        if self.efforts is not None:
            out["efforts"] = self.efforts
        return out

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


def _as_task(task, orientations=None) -> Task:
    if hasattr(task, "certify"):
        if orientations is not None:
            raise ValueError("orientations go with a box; a task carries its own")
        return task
    return BoxTask(task, orientations)  # a Box, as the first version took


def _check_bounds(bounds) -> np.ndarray:
    b = np.asarray(bounds, dtype=float)
    if b.shape != (3, 2) or not np.all(np.isfinite(b)):
        raise ValueError("bounds are three finite (low, high) pairs for r, l, d_max in m")
    for name, (lo, hi) in zip(VARIABLES, b):
        if not 0 <= lo < hi:
            raise ValueError(f"bound on {name}: need 0 <= low < high, got ({lo:g}, {hi:g}) m")
        if hi > MAX_LENGTH:
            raise ValueError(
                f"bound on {name}: {hi:g} m is beyond any physical design of this toolkit (at most {MAX_LENGTH:g} m)"
            )
    return b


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
    limits: ReachLimits = ReachLimits(),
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
) -> SizingResult:
    """Size a design for a task and certify it over the whole task.

    Parameters
    ----------
    task : a Box (held at ``orientations``, rows of angles in rad, default zero), or any
        task of ``design.task`` (BoxTask, PathTask, PoseTask, UnionTask)
    seed : seeds every random draw of the run (an integer in [0, 2^32 - 1])
    pop, generations, stall : GA population, generation cap, and generations without improvement to stop
    workers : processes for evaluating the population, when no executor is given
    method : "ga" (DEAP) or "de" (scipy's differential evolution, the baseline)
    d_max_bound : upper bound on the stroke, m (eq. 32: 1 m); overridden by ``bounds``
    bounds : (3, 2) bounds on r, l, d_max, m (default eq. 32 with d_max_bound)
    progress : called with a dict per generation
    executor, chunks : evaluate the population over this executor, cut into ``chunks``
    relax : when nothing is feasible, run again with wider upper bounds to tell whether a
        bound binds, and what bound would admit a design
    active_set : start from the task's seed poses and grow (True), or scan the whole task
        grid from the start (False, the first version's method)
    stop_when_feasible : stop at the first certified feasible design (a feasibility test)
    efforts : ``objectives.EffortTerms`` with effort bounds (max_torque, max_force) to meet
        along the task; the answer's peaks are checked on every sample
    initial : (m, 3) designs r, l, d_max in m to start from (a warm start): the first
        members of the GA's first population, DE's first guess
    """
    from deap import tools as deap

    if method not in ("ga", "de"):
        raise ValueError(f"method must be 'ga' or 'de', got {method!r}")
    seed = check_seed(seed)
    task = _as_task(task, orientations)
    b = EQ32.copy() if bounds is None else np.array(bounds, dtype=float)
    if bounds is None:
        if not (math.isfinite(d_max_bound) and d_max_bound > 0):
            raise ValueError(f"d_max bound must be a positive length in m, got {d_max_bound}")
        b[2, 1] = d_max_bound
    b = _check_bounds(b)
    t0 = time.perf_counter()
    problem = SizingProblem(task.seed_poses() if active_set else task.scan_poses(), limits, b, extra=efforts)
    own = None
    if executor is None and workers > 1:
        from rprs.parallel import PoolExecutor, _quiet_worker

        executor = own = PoolExecutor(workers, initializer=_quiet_worker)
    book = deap.Logbook()
    rnd, rng = random.Random(seed), np.random.default_rng(seed)  # this run's own generators
    ops = deap_tools(rnd)
    try:
        state, report, gens = None, None, 0
        budget = generations  # the cap of the first round; each round that grows the active set adds to it
        for _ in range(rounds):
            if method == "ga":
                state = ga_run(
                    problem,
                    ops,
                    rng,
                    state,
                    pop_size=pop,
                    generations=budget,
                    stall=stall,
                    executor=executor,
                    chunks=chunks,
                    progress=progress,
                    book=book,
                    stop_when_feasible=stop_when_feasible,
                    initial=initial,
                )
                X, F, G = np.array(state.pop), state.F, state.G
                gens = state.generation
            else:
                x0 = None if initial is None else np.atleast_2d(initial)[0]
                X, F, G, g = _de(problem, int(rng.integers(SEED_MAX)), pop, generations, progress, book, x0)
                gens += g
            k = best_index(F, G, problem)
            if problem.violation(G)[k] > 0:
                x = X[k]
                break
            if not stop_when_feasible:
                # Polish the best and put it into the population in place of the worst.
                xp = polish(problem, X[k])
                if np.sum(xp) < np.sum(X[k]):
                    X, F, G = _replace_worst(problem, state, X, F, G, xp, executor, chunks)
                    k = best_index(F, G, problem)
            x = X[k]
            geom = Geometry(r=float(x[0]), l=float(x[1]), d_max=float(x[2]))
            report = task.certify(geom, limits)
            grew = efforts.refine(x) if efforts is not None else False  # exact peaks along the task
            if report.feasible and not grew:
                break
            # Broken between the scanned poses: scan those poses too, and go on.
            broken = [report.worst[name].pose for name in report.broken] + _crossing_poses(task, report)
            if broken:
                problem.add_poses(np.array(broken))
            if state is not None:
                state.F, state.G = evaluate_population(problem, np.array(state.pop), executor, chunks)
                # The problem changed: give the search room to answer it (a stall and one more generation),
                # so that a round that adds poses late never leaves the answer uncertified for want of time.
                budget = max(budget, state.generation + stall + 1)
            report = None
    finally:
        if own is not None:
            own.shutdown()
    V = problem.violation(G)
    feasible = bool(V[k] == 0)
    certified = bool(feasible and report is not None and report.feasible)
    names = list(LIMITS) + ([] if efforts is None else efforts.constraint_names)
    binding = [names[j] for j in np.flatnonzero(G[k] > 0)] if not feasible else []
    if feasible:
        on_bound = [name for name, v, (_, hi) in zip(VARIABLES, x, problem.bounds) if hi - v < 1e-4]
        message = "certified feasible" if certified else "feasible on the scan, not certified"
        if on_bound:
            message += f"; at the upper bound of {', '.join(on_bound)}"
    else:
        message = f"no feasible design found: {', '.join(binding)} cannot be met within the bounds"
        if relax:
            binding, message = _why_infeasible(
                task,
                seed,
                pop,
                generations,
                stall,
                limits,
                problem.bounds,
                binding,
                None if own is not None else executor,
                workers,
                chunks,
                method,
                efforts,
                x,
            )
    return SizingResult(
        Geometry(r=float(x[0]), l=float(x[1]), d_max=float(max(x[2], 1e-9))) if feasible else None,
        x,
        float(F[k, 0]),
        certified,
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
        efforts=None if efforts is None else efforts.describe(x if feasible else None),
    )


def _replace_worst(problem, state, X, F, G, x, executor, chunks):
    """The population with x in place of its worst member (Deb's order), re-evaluated at x only."""
    worst = int(np.lexsort((F[:, 0], problem.violation(G)))[-1])
    Fx, Gx = problem.evaluate(x[None])
    X, F, G = X.copy(), F.copy(), G.copy()
    X[worst], F[worst], G[worst] = x, Fx[0], Gx[0]
    if state is not None:
        state.pop = make_population(X, fitness_class(2))
        state.F, state.G = F, G
    return X, F, G


def _crossing_poses(task, report: Report) -> list:
    """Poses at the singularity crossings a path certificate found (they join the active set)."""
    if not report.crossings or not hasattr(task, "poses_at"):
        return []
    return list(task.poses_at(np.asarray(report.crossings)))


RELAXED_UPPER = np.array([1.0, 2.0, 3.0])  # r, l, d_max: far past any design eq. 32 admits
# What a search that found nothing, and proved nothing, may say of the budget.
MAY_FIND = "A larger budget (--pop, --generations) may find one"


def _searched(method, pop, generations, seed) -> str:
    return f"{'the GA' if method == 'ga' else 'DE'} (population {pop}, at most {generations} generations, seed {seed})"


def _why_infeasible(
    task, seed, pop, generations, stall, limits, bounds, binding, executor, workers, chunks, method, efforts, x
):
    """(binding, message) when nothing is feasible: the limits and bounds that truly bind, and what was searched.

    With effort bounds the reach limits are tried alone first. The best design's broken
    constraints mix both kinds, and a bound far below any design's peak swamps the reach
    limits in the violation the search minimises: ``--max-torque 1e-300`` once came out
    as "elevation, max_torque" though the reach limits alone are easily met.
    """
    if efforts is None or not efforts.constraint_names:
        return _relaxed_hint(
            task, seed, pop, generations, stall, limits, bounds, binding, executor, workers, chunks, method, efforts
        )
    alone = optimize(
        task,
        seed=seed,
        pop=pop,
        generations=generations,
        stall=stall,
        limits=limits,
        executor=executor,
        workers=workers,
        chunks=chunks,
        relax=False,
        bounds=bounds,
        method=method,
        stop_when_feasible=True,
    )
    if not alone.feasible:  # the reach limits bind on their own, whatever the efforts
        binding, hint = _relaxed_hint(
            task, seed, pop, generations, stall, limits, bounds, alone.binding, executor, workers, chunks, method
        )
        return binding, f"{hint}. That is with the reach limits alone, before any effort bound"
    return _effort_bounds_bind(efforts, alone.x, x, _searched(method, pop, generations, seed))


FAR = 1e3  # an effort bound this many times below the closest design's peak: change the bound, not the budget


def _effort_bounds_bind(efforts, x_reach, x_best, searched) -> tuple[list[str], str]:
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
    r, l, d = (float(v) for v in x_reach)
    far = [name for name, bound, peak, _ in broken if peak > FAR * bound]
    advice = (
        f"none comes within a factor {FAR:g} of {' or '.join(far)}: loosen the bound rather than the budget"
        if far
        else "a larger budget (--pop, --generations) may find one"
    )
    message = (
        f"no feasible design found: {' and '.join(needs)}. The reach limits alone are met (r = {r:.4f} m, "
        f"l = {l:.4f} m, d_max = {d:.4f} m: peak torque {float(t_reach[0]):.4g} N m, peak force "
        f"{float(f_reach[0]):.4g} N), so the effort bounds are what binds; {searched} found no design that meets "
        f"them and the reach limits together; {advice}"
    )
    return [g[0] for g in broken], message


def _relaxed_hint(
    task, seed, pop, generations, stall, limits, bounds, binding, executor, workers, chunks, method, efforts=None
):
    """(binding, message): why nothing is feasible, a bound (and which value would admit a design), or nothing
    found at all; the limits the message names are those it returns."""
    wide = bounds.copy()
    wide[:, 1] = np.maximum(bounds[:, 1], RELAXED_UPPER)
    relaxed = optimize(
        task,
        seed=seed,
        pop=pop,
        generations=generations,
        stall=stall,
        limits=limits,
        executor=executor,
        workers=workers,
        chunks=chunks,
        relax=False,
        bounds=wide,
        method=method,
        efforts=efforts,
    )
    searched = _searched(method, pop, generations, seed)
    if not relaxed.feasible:
        binding = relaxed.binding or binding
        return binding, (
            f"no feasible design found: {', '.join(binding)} could not be met; "
            f"{searched} found none within r < {wide[0, 1]:g} m, l < {wide[1, 1]:g} m, "
            f"d_max < {wide[2, 1]:g} m either. {MAY_FIND}"
        )
    over = [(k, relaxed.x[k]) for k in range(3) if relaxed.x[k] > bounds[k, 1]]
    parts = [
        f"{VARIABLES[k]} < {bounds[k, 1]:g} m binds: the best design needs {VARIABLES[k]} = {v:.4f} m "
        f"({BOUND_FLAGS[VARIABLES[k]]} {math.ceil(v * 1000) / 1000:.3f} admits one)"
        for k, v in over
    ]
    if not parts:  # the wider search found one inside the bounds: the first search missed it
        return binding, (
            f"no feasible design found by {searched}, but one exists within the bounds "
            f"(r + l + d_max = {relaxed.objective:.4f} m); a larger budget (--pop, --generations) finds it"
        )
    return binding, "infeasible within the bounds: " + "; ".join(parts) + f" [limits in tension: {', '.join(binding)}]"


def _de(problem, seed, pop, generations, progress, book, x0=None):
    """scipy's differential evolution on the same evaluation, with its own feasibility rules; x0 a first guess."""
    from scipy.optimize import NonlinearConstraint, differential_evolution

    def cb(intermediate_result):
        F, G = problem.evaluate(intermediate_result.x[None])
        record = {
            "generation": len(book) + 1,
            "best_objective": float(F[0, 0]),
            "best_violation": float(problem.violation(G)[0]),
            "feasible_share": None,
            "evaluations": problem.evaluations,
        }
        book.record(**record)
        if progress:
            progress(record)

    res = differential_evolution(
        lambda X: problem.evaluate(np.atleast_2d(X.T))[0][:, 0],
        bounds=[tuple(b) for b in problem.bounds],
        seed=seed,
        popsize=max(1, pop // 3),
        maxiter=generations,
        tol=1e-8,
        polish=False,
        vectorized=True,
        updating="deferred",
        callback=cb,
        x0=None if x0 is None else np.clip(x0, problem.bounds[:, 0], problem.bounds[:, 1]),
        constraints=NonlinearConstraint(lambda X: problem.evaluate(np.atleast_2d(X.T))[1].T, -np.inf, 0.0),
    )
    X = res.x[None]
    F, G = problem.evaluate(X)
    return X, F, G, res.nit


# ----------------------------------------------------------------------------- the stroke a design needs


def least_d_max(task, r: float, l: float, limits: ReachLimits = ReachLimits()) -> tuple[Geometry, Report]:
    """The design (r, l, d_max) with the least stroke that the task needs, and its certificate over the task.

    d_max is the largest d_i over the task's scan plus ``limits.stroke_reserve``, raised by
    the certificate's refined stroke margin where the continuous task goes a little
    further between samples. Only the stroke limit depends on d_max: the other limits of
    the certificate are those of (r, l) on the task, met or not.

    Parameters
    ----------
    task : any task of ``design.task`` (a PathTask for a path)
    r, l : platform radius and link length, m
    limits : the reach limits, with the stroke reserve kept at each end of the stroke, m

    Returns
    -------
    (Geometry, Report): the design and ``task.certify`` of it.
    """
    mu = task.scan_poses()
    probe = Geometry(r, l, MAX_LENGTH)
    m = kin.margins(mu, probe, limits, singularity=False)
    d = MAX_LENGTH - limits.stroke_reserve - m["stroke_max"]  # d_i at every pose, m
    d_max = float(np.max(d) + limits.stroke_reserve)
    geom = Geometry(float(r), float(l), d_max)
    report = task.certify(geom, limits)
    for _ in range(4):
        w = report.worst["stroke"]
        side = kin.margins(w.pose, geom, limits, singularity=False)
        over = float(np.min(side["stroke_max"]))
        if over >= 0:
            break
        d_max = float(d_max - over + 4 * np.spacing(d_max))  # the refined peak of d lies between samples
        geom = Geometry(float(r), float(l), d_max)
        report = task.certify(geom, limits)
    return geom, report


# ----------------------------------------------------------------------------- how far a path's orientation can go


def recentred(task, x, limits: ReachLimits = ReachLimits(), bounds=EQ32, rounds: int = 3) -> np.ndarray:
    """A design near x where the least margin over the task is largest: the warm start of a step of the bisection.

    Nelder-Mead from x's (r, l) on the least of the scaled margins (as the GA compares
    them) but the stroke's upper end, over the task's seed poses and, each round, the
    worst poses of the certificate of the design so far; then the least d_max the task
    needs at that (r, l) (``least_d_max``). As the task changes a little, the region of
    feasible designs moves and shrinks a little: this follows it from the last design
    certified, where a population drawn at random rarely lands once it is thin.

    Parameters
    ----------
    task : the task (any of ``design.task``)
    x : (3,) r, l, d_max in m, the design to start from
    limits : the reach limits
    bounds : (3, 2) bounds on r, l, d_max in m
    rounds : certificates whose worst poses join the poses the margins are taken over

    Returns
    -------
    (3,) r, l, d_max in m, within the bounds (certified or not).
    """
    from scipy.optimize import minimize

    b = np.asarray(bounds, dtype=float)
    lo, hi = b[:2, 0], b[:2, 1]
    problem = SizingProblem(task.seed_poses(), limits)
    rl = np.clip(np.asarray(x, dtype=float)[:2], lo, hi)

    def least_margin(y):  # at the longest stroke any design may have, only the stroke's lower end can bind
        return float(problem.evaluate(np.r_[np.clip(y, lo, hi), MAX_LENGTH][None])[1][0].max())

    def certified_margin(y):  # the same least margin, over the whole task
        report = task.certify(Geometry(float(y[0]), float(y[1]), MAX_LENGTH), limits)
        return report, max(-report.worst[name].margin / _SCALE[name] for name in LIMITS)

    report, _ = certified_margin(rl)
    for _ in range(rounds):
        problem.add_poses(np.array([w.pose for w in report.worst.values()] + _crossing_poses(task, report)))
        res = minimize(least_margin, rl, method="Nelder-Mead", options={"xatol": 1e-8, "fatol": 1e-10})
        rl = np.clip(res.x, lo, hi)
        report, whole = certified_margin(rl)
        if whole <= res.fun + 1e-6:  # the poses it was taken over hold the task's worst: done
            break
    geom, _ = least_d_max(task, float(rl[0]), float(rl[1]), limits)
    return np.r_[rl, np.clip(geom.d_max, b[2, 0], b[2, 1])]


def max_orientation_scale(make_task, *, tol: float = 0.001, hi: float = 1.0, progress=None, **opts):
    """The largest orientation scale k in [0, hi] at which a certified design exists, by bisection to ``tol``.

    SPEC section 7, "Sizing for a task". ``make_task(k)`` builds the task at scale k;
    ``opts`` go to ``optimize`` (seed, pop, generations, limits, bounds, executor, ...).
    A scale k is feasible when a design certified at a smaller scale so far is certified
    at k too (each is tried first, the latest first), or else when the GA, warm-started
    from the last feasible design moved to the middle of its feasible region at k
    (``recentred``) and from every design certified so far (the first members of its
    seeded population), certifies one, stopping at the first. So the test at k is
    reproducible and never loses what a smaller scale found. Below ``hi`` the bisection
    tries only multiples of ``tol``, and ends only when its upper end was searched from
    the design at its lower end: the answer is the largest multiple found feasible,
    whatever ``hi`` it started from.

    Returns
    -------
    (k, SizingResult): the largest feasible scale and a design certified at exactly k
    (its ``report`` is ``make_task(k).certify`` of it, its ``max_orientation_scale`` is k);
    k = hi when hi is feasible, else k + tol or less was found infeasible. (None, the
    result at 0) when not even k = 0 admits a design. ``progress`` gets each step after
    k = 0, from ``hi`` on: its ``orientation_scale``, ``certified``, ``result`` and
    ``source`` ("earlier design" or "GA").
    """
    if not (math.isfinite(tol) and tol > 0):
        raise ValueError(f"orientation scale tolerance must be positive, got {tol}")
    if not (math.isfinite(hi) and hi >= 0):
        raise ValueError(f"orientation scale upper bound must be a finite scale >= 0, got {hi}")
    if opts.get("efforts") is not None:
        raise ValueError("effort bounds belong to one task: the orientation scale is bisected on the reach limits")
    opts = {**opts, "relax": False, "stop_when_feasible": True}
    limits = opts.get("limits", ReachLimits())
    found: list[tuple[float, SizingResult]] = []  # (scale, design certified there), in the order found

    def attempt(k: float) -> tuple[SizingResult, str]:
        task = make_task(k)
        for k_was, was in reversed(found):
            assert was.geometry is not None  # a certified result has its design
            report = task.certify(was.geometry, limits)
            if report.feasible:
                message = f"certified feasible (the design the search certified at orientation scale {k_was:g})"
                return replace(was, task=task, report=report, message=message), "earlier design"
        if not found:  # k = 0: nothing to start from
            return optimize(task, **opts), "GA"
        last = found[-1][1]
        warm = [recentred(task, last.x, limits, last.bounds)] + [was.x for _, was in reversed(found)]
        return optimize(task, initial=np.array(warm), **opts), "GA"

    def step(k: float) -> SizingResult:
        res, source = attempt(k)
        if res.certified:
            res.max_orientation_scale = k
            found.append((k, res))
        else:
            failed[k] = len(found)
        if progress and k > 0:
            progress({"orientation_scale": k, "certified": res.certified, "result": res, "source": source})
        return res

    failed: dict[float, int] = {}  # scale found infeasible -> how many certified designs its search started from
    if not (at0 := step(0.0)).certified:
        return None, at0
    if hi == 0 or step(hi).certified:
        return hi, found[-1][1]
    # Bisection on the multiples n * tol below hi, between the largest feasible scale and the least infeasible one.
    while above := [k for k in failed if k > found[-1][0]]:
        k_lo, upper = found[-1][0], min(above)
        n_lo, n_hi = round(k_lo / tol), math.ceil(upper / tol - 1e-9)
        if n_hi - n_lo > 1:
            step(round((n_lo + n_hi) // 2 * tol, 12))
        elif failed[upper] < len(found):  # closed, but the upper end was searched before the design at k_lo was found
            step(upper)
        else:
            break
    return found[-1][0], found[-1][1]


__all__ = [
    "SizingProblem",
    "SizingResult",
    "optimize",
    "max_orientation_scale",
    "recentred",
    "evaluate_population",
    "least_d_max",
    "deap_tools",
    "EQ32",
    "VARIABLES",
    "check_seed",
]
