"""What the optimisers solve: a problem with named variables, bounds and a vectorised ``evaluate``.

pymoo's separation: a ``Problem`` says what is minimised and what must hold (its named
variables, their bounds, and ``evaluate(X) -> (F, G)`` over a whole population, met where
G <= 0); an algorithm (``design.ga``) says how to search, a termination when to stop.

``SizingProblem`` is the one problem of the sizing, for any robot: minimise the size (the
sum of the robot's design variables: r + l + d_max for the 3-RPRS, R_b + R_p + L_min +
stroke for the 6-UPS) so that every pose of an active set meets each of the robot's limits
(each compared in the unit of ``robot.limit_scale``) and the design meets the robot's own
constraints (``robot.design_margins``: the 6-UPS's "buildable"). For a task other than a
box, the robot's ``task_variables`` can be set from the active set's poses
(``task_sized``: ``robot.sized_for_poses``, the 6-UPS's L_min and stroke, the least those
poses need), the search going over the other variables alone; a pose of the task that needs
more joins the active set when the certificate finds it.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from rprs.dynamics.robot import Robot, Variable, get
from rprs.util.parallel import workers_of

# A task variable set from the task is held within its bounds by a constraint, compared in this unit (m).
BOUND_SCALE = 0.1
# The unit a design constraint (robot.design_margins) is compared in when its robot gives none, m.
DESIGN_SCALE = 0.1
# m of stroke reserve the task variables are sized with beyond the limits' own: the travel it leaves at
# the poses it was sized for keeps those margins clear of the local step's safety (a nanometre of size).
TASK_SLACK = 1e-9


class Problem:
    """Minimise F(X) subject to G(X) <= 0 over the box ``xl <= x <= xu`` of named variables.

    Subclasses give ``variables`` (the searched ones, in the order of X's columns), ``xl``
    and ``xu`` (their bounds), ``evaluate(X) -> (F (pop, n_obj), G (pop, n_constr))`` and
    count ``evaluations``. ``constraint_names`` name G's columns.
    """

    evaluations: int = 0

    @property
    def variables(self) -> tuple[Variable, ...]:
        raise NotImplementedError

    @property
    def xl(self) -> np.ndarray:
        return np.array([v.low for v in self.variables])

    @property
    def xu(self) -> np.ndarray:
        return np.array([v.high for v in self.variables])

    @property
    def n_var(self) -> int:
        return len(self.variables)

    @property
    def constraint_names(self) -> list[str]:
        raise NotImplementedError

    def evaluate(self, X) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    @staticmethod
    def violation(G) -> np.ndarray:
        """The total violation of each row, 0 where every constraint is met."""
        return np.maximum(G, 0.0).sum(axis=1)

    def prepare(self) -> None:
        """Load in this process what ``evaluate`` needs before a population fans out (nothing by default)."""


@dataclass
class SizingProblem(Problem):
    """Minimise a robot's size so that every pose of the active set meets every reach limit.

    Parameters
    ----------
    poses : (n, 6) the active set of poses, m and rad
    limits : the robot's reach limits (its ``limits()`` by default)
    bounds : (len(robot.variables), 2) bounds on every design variable, m; the robot's by default
        (eq. 32 for the 3-RPRS)
    extra : optional objective/constraint terms (see ``design.objectives``): a callable
        ``extra(designs, margins) -> (F_extra (pop, k), G_extra (pop, j))`` of full design rows
    robot : the robot's name
    like : a design whose layout (the 3-RPRS's delta and psi, the 6-UPS's betas) every design
        takes; the robot's default layout when None
    task_sized : set the robot's ``task_variables`` from the active set's poses
        (``robot.sized_for_poses``), the search going over the other variables; False searches all

    Notes
    -----
    The problem's X has a column per searched variable; ``designs(X)`` gives the full rows (every
    variable of the robot) that F, G and the results are of.
    """

    poses: np.ndarray
    limits: Any = None
    bounds: np.ndarray | None = None
    extra: Callable[[np.ndarray, dict[str, np.ndarray]], tuple[np.ndarray, np.ndarray]] | None = None
    evaluations: int = 0
    robot: str = "rprs"
    like: Any = None
    task_sized: bool = False

    def __post_init__(self):
        rob = get(self.robot)
        self.robot = rob.name
        self.poses = np.atleast_2d(np.asarray(self.poses, dtype=float))
        if self.limits is None:
            self.limits = rob.limits()
        if self.bounds is None:
            self.bounds = np.array([[v.low, v.high] for v in rob.variables])
        self.bounds = np.asarray(self.bounds, dtype=float)

    @property
    def rob(self) -> Robot:
        return get(self.robot)

    @property
    def _bounds(self) -> np.ndarray:
        """``bounds``, an array once ``__post_init__`` has filled in the default (None is only an argument)."""
        assert self.bounds is not None
        return self.bounds

    @property
    def fixed(self) -> list[int]:
        """The columns of a design row set from the task (none unless ``task_sized``)."""
        if not self.task_sized:
            return []
        names = [v.name for v in self.rob.variables]
        return [names.index(n) for n in self.rob.task_variables]

    @property
    def searched(self) -> list[int]:
        """The columns of a design row that the search goes over, in the order of X's columns."""
        fixed = self.fixed
        return [i for i in range(len(self.rob.variables)) if i not in fixed]

    @property
    def variables(self) -> tuple[Variable, ...]:
        vs = self.rob.variables
        return tuple(
            Variable(vs[i].name, float(self._bounds[i, 0]), float(self._bounds[i, 1]), vs[i].unit, vs[i].doc)
            for i in self.searched
        )

    @property
    def xl(self) -> np.ndarray:
        return self._bounds[self.searched, 0]

    @property
    def xu(self) -> np.ndarray:
        return self._bounds[self.searched, 1]

    @property
    def constraint_names(self) -> list[str]:
        """G's columns: the robot's limits, its design constraints, the task variables' bounds, then extra's."""
        names = list(self.rob.limit_names) + list(self._design_names())
        names += [self.rob.variables[i].name for i in self.fixed]
        if self.extra is not None:
            names += list(getattr(self.extra, "constraint_names", []))
        return names

    def _design_names(self):
        return self.rob.design_margins(self._bounds[:, 1][None], self.limits).keys()

    def designs(self, X) -> np.ndarray:
        """Full design rows (pop, len(robot.variables)) of rows X of the searched variables."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if not self.task_sized:
            return X
        rows = np.empty((len(X), len(self.rob.variables)))
        rows[:, self.searched] = X
        rows[:, self.fixed] = self._bounds[self.fixed, 1]
        return self.rob.sized_for_poses(rows, self.poses, self.sizing_limits)

    @property
    def sizing_limits(self):
        """The limits the task variables are sized with: TASK_SLACK more stroke reserve than ``limits``."""
        return replace(self.limits, stroke_reserve=self.limits.stroke_reserve + TASK_SLACK)

    def batch(self, rows):
        """The robot's batch of designs of full rows."""
        return self.rob.batch_of_x(rows, self.like)

    def add_poses(self, poses) -> None:
        """Scan these poses too (certification adds the ones it finds broken; the task variables see them)."""
        self.poses = np.concatenate([self.poses, np.atleast_2d(poses)], axis=0)

    def margins(self, X) -> dict[str, np.ndarray]:
        """Worst margin per limit of every design (full rows) over every pose of the active set: each (pop,)."""
        rob = self.rob
        batch = self.batch(X)
        worst = rob.worst_margin(rob.margins(self.poses, batch, self.limits))
        self.evaluations += len(batch)
        return {name: w.min(axis=1) for name, w in worst.items()}

    def evaluate(self, X) -> tuple[np.ndarray, np.ndarray]:
        """Objectives F (pop, k) with the size (m) first, and constraints G (pop, m), met where G <= 0.

        X has a column per searched variable. G's columns are ``constraint_names``: minus the
        worst margin of each limit, scaled so that limits compare, then minus each design
        margin, the task variables' distance outside their bounds, and extra's constraints.
        """
        rows = self.designs(X)
        rob = self.rob
        m = self.margins(rows)
        cols = [-m[name] / rob.limit_scale[name] for name in rob.limit_names]
        cols += self._design_columns(rows)
        G = np.stack(cols, axis=1)
        F = rows.sum(axis=1)[:, None]
        if self.extra is not None:
            F_extra, G_extra = self.extra(rows, m)
            F, G = np.concatenate([F, F_extra], axis=1), np.concatenate([G, G_extra], axis=1)
        return F, np.maximum(G, -1e3)

    def _design_columns(self, rows) -> list[np.ndarray]:
        """Constraints on the designs themselves, G <= 0 where met: the robot's, then the task variables' bounds."""
        rob = self.rob
        cols = [
            -v / rob.limit_scale.get(name, DESIGN_SCALE) for name, v in rob.design_margins(rows, self.limits).items()
        ]
        for i in self.fixed:
            lo, hi = self._bounds[i]
            cols.append(np.maximum(lo - rows[:, i], rows[:, i] - hi) / BOUND_SCALE)
        return cols

    def size(self, x) -> float:
        """The objective of one searched row x: the sum of its design's variables, m."""
        return float(np.sum(self.designs(np.asarray(x, dtype=float)[None])[0]))

    def prepare(self) -> None:
        """Load in this process the compiled code that ``evaluate`` needs (the effort model, if any).

        Called before the population fans out, so that an executor that ships compiled
        libraries to its workers (Dask) has them to ship.
        """
        if self.extra is not None and hasattr(self.extra, "prepare"):
            self.extra.prepare()


@dataclass
class Reordered(Problem):
    """A problem with its objectives picked and reordered (``columns`` of its F): what a front is over."""

    problem: Problem
    columns: tuple[int, ...]

    @property
    def variables(self):
        return self.problem.variables

    @property
    def xl(self):
        return self.problem.xl

    @property
    def xu(self):
        return self.problem.xu

    @property
    def constraint_names(self):
        return self.problem.constraint_names

    @property
    def evaluations(self) -> int:
        return self.problem.evaluations

    @evaluations.setter
    def evaluations(self, n: int) -> None:
        self.problem.evaluations = n

    def evaluate(self, X):
        F, G = self.problem.evaluate(X)
        return F[:, list(self.columns)], G

    def prepare(self) -> None:
        self.problem.prepare()


def evaluate_population(
    problem: Problem, X: np.ndarray, executor: Executor | None, chunks: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """problem.evaluate over X, cut into row chunks over an executor; bitwise the numbers of one serial call.

    Parameters
    ----------
    problem : the problem (it travels with each chunk)
    X : (pop, n_var) rows of the problem's variables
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


def polish(problem: SizingProblem, x0: np.ndarray, safety: float = 1e-12, caps=None, ftol: float = 1e-14) -> np.ndarray:
    """The GA's best refined by a local NLP on the active set (MATLAB ga's hybrid function, fmincon).

    Minimise the size with every margin of every active pose (per leg, pair and side) kept
    above ``safety`` (scaled as the GA's constraints), by SLSQP from x0 (a row of the searched
    variables). ``caps`` bounds the problem's other objectives (its ``extra`` columns) from
    above: the epsilon-constraint step that moves a Pareto point onto the front without
    giving up any other objective. The answer is the farthest point towards SLSQP's solution
    that the active set still admits (bisection on the segment), so it is never worse, nor
    less feasible, than x0. ``ftol`` is SLSQP's: the default drives a single optimum to the
    last digit; a front, whose points only need to be on it, can stop sooner and spend its
    evaluations on the search.
    """
    from scipy.optimize import minimize

    lo, hi = problem.xl, problem.xu
    rob = problem.rob
    keys = rob.margin_keys

    def cons(x, tighten=0.0):
        """Every constraint, >= 0 where met; ``tighten`` asks SLSQP for a little more than is needed."""
        problem.evaluations += 1  # one design on the active set, as a GA evaluation: the budget counts it
        rows = problem.designs(x[None])
        m = rob.margins(problem.poses, problem.batch(rows), problem.limits)
        parts = [np.ravel(m[k][0]) / rob.limit_scale[limit] - safety for k, (limit, _) in keys.items()]
        parts += [-g - safety for g in problem._design_columns(rows)]
        if problem.extra is not None:  # the effort bounds, G <= 0, and the caps on the other objectives
            worst = {name: w.min(axis=1) for name, w in rob.worst_margin(m).items()}
            F_extra, G_extra = problem.extra(rows, worst)
            parts.append(-G_extra[0])
            if caps is not None:  # no other objective worse than at x0 (x0 itself sits on these)
                parts.append((caps - F_extra[0]) / np.maximum(np.abs(caps), 1e-9))
        return np.maximum(np.concatenate(parts), -1e3) - tighten

    def feasible(x):
        return bool(np.all(cons(x) >= 0))

    if not feasible(x0):
        return x0
    if problem.fixed:  # the size depends on the task variables the task sets: SLSQP takes its gradient itself
        objective, jac = problem.size, None
    else:
        n = len(x0)
        objective, jac = (lambda x: float(np.sum(x))), (lambda x: np.ones(n))
    try:
        # SLSQP may end a hair outside its constraints: ask it for 1e-10 more than the check needs.
        res = minimize(
            objective,
            x0,
            jac=jac,
            method="SLSQP",
            bounds=list(zip(lo, hi)),
            constraints=[{"type": "ineq", "fun": lambda x: cons(x, 1e-10)}],
            options={"maxiter": 200, "ftol": ftol},
        )
    except (ValueError, np.linalg.LinAlgError):
        return x0
    x1 = np.clip(res.x, lo, hi)
    if not np.all(np.isfinite(x1)) or objective(x1) >= objective(x0):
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


__all__ = ["Problem", "SizingProblem", "Reordered", "evaluate_population", "polish", "TASK_SLACK"]
