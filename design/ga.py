"""The optimisers behind one ``minimize(problem, algorithm, termination, seed=...)``, DEAP the engine.

pymoo's separation: a problem (``design.problem``: named variables, bounds, a vectorised
``evaluate(X) -> (F, G)``), an algorithm (``GA``, ``DE``, ``NSGA2``), a termination as an
object (``MaxGenerations(n)``, ``Stall(generations, tol)``, ``Feasible()``, combined with
``|``), and one ``Result`` for single- and multi-objective runs. Constraints are handled
by Deb's feasibility rules: a feasible design beats an infeasible one, two infeasible ones
compare by their violation.

- ``GA``: MATLAB-``ga``-like: elitism (5 %), binary tournaments (DEAP's selTournament),
  SBX crossover for 80 % of the rest and polynomial mutation for the others (DEAP's
  bounded operators), fitness (violation, objective) minimised lexicographically.
- ``DE``: scipy's differential evolution on the same evaluation, with its own
  feasibility rules (the baseline).
- ``NSGA2``: DEAP's selNSGA2 and selTournamentDCD; an infeasible design gets objectives
  worse than any feasible design's, ranked by its violation (Deb's constrained domination).

DEAP's own operators draw from the ``random`` module. Each run loads private copies of
DEAP's operator modules bound to the run's own ``random.Random`` (``Draws``), so that runs
are reproducible, thread-safe and leave the global state alone. A run can go on from
where it stopped (``state``), on the same problem or on one that changed (a grown active
set), drawing on with the same generators.
"""

from __future__ import annotations

import importlib.util
import math
import random
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import numpy as np

from .problem import Problem, evaluate_population

if TYPE_CHECKING:
    from deap import base

SEED_MAX = 2**32 - 1
# Distribution indices of SBX crossover and polynomial mutation: larger is more local.
ETA_CX, ETA_MUT = 30.0, 60.0
# Stop when the best improved by less than this (relative) over `stall` generations. MATLAB ga
# uses 1e-6; 1e-4 stops ~3x sooner and still lands within 0.05 % of hand-derived optima.
STALL_TOL = 1e-4
PENALTY = 1e9  # NSGA-II: the objectives of an infeasible design, above any feasible one, ranked by violation


def check_seed(seed) -> int:
    """One rule for every method: an integer in [0, 2^32 - 1]."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed <= SEED_MAX:
        raise ValueError(f"seed must be an integer in [0, {SEED_MAX}], got {seed!r}")
    return int(seed)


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


class Draws:
    """The random generators of one run, from its seed: ``rnd`` (Python's, for DEAP's operators, whose
    private copies are ``tools``) and ``rng`` (numpy's, for first populations and DE's seeds)."""

    def __init__(self, seed: int):
        self.seed = check_seed(seed)
        self.rnd = random.Random(self.seed)
        self.rng = np.random.default_rng(self.seed)
        self.tools = deap_tools(self.rnd)


def fitness_class(n_objectives: int):
    """A DEAP Fitness minimising (violation, objectives...) lexicographically: Deb's rules."""
    from deap import base

    return type(f"Fitness{n_objectives}", (base.Fitness,), {"weights": (-1.0,) * n_objectives})


class Individual(list):
    """A row of a problem's variables with a DEAP fitness."""

    fitness: base.Fitness


def make_population(X, fitness) -> list[Individual]:
    pop = []
    for x in X:
        ind = Individual(float(v) for v in x)
        ind.fitness = fitness()
        pop.append(ind)
    return pop


def best_index(F, G, problem) -> int:
    """Deb's order: least violation, then the least first objective."""
    return int(np.lexsort((F[:, 0], problem.violation(G)))[0])


# ----------------------------------------------------------------------------- terminations


class Termination:
    """When a run stops. ``before(generation)``: stop before the next generation starts (a cap);
    ``after(book, start)``: stop once this generation is recorded (``book`` the run's Logbook,
    ``start`` the length it had when this call of ``minimize`` began). ``a | b`` stops at either."""

    def before(self, generation: int) -> bool:
        return False

    def after(self, book, start: int) -> bool:
        return False

    def __or__(self, other: Termination) -> Termination:
        return AnyOf((self, other))

    def cap(self) -> int | None:
        """The generation cap, if any (an algorithm that runs to a count, such as DE, reads it)."""
        return None


@dataclass(frozen=True)
class MaxGenerations(Termination):
    """At most n generations in all (counted over every call that goes on from a state)."""

    n: int

    def before(self, generation: int) -> bool:
        return generation >= self.n

    def cap(self) -> int | None:
        return self.n


@dataclass(frozen=True)
class Stall(Termination):
    """MATLAB ga's rule: the best changed by less than ``tol`` (relative) over the last ``generations``,
    watching the violation while nothing is feasible; judged only once this call has run that many."""

    generations: int = 50
    tol: float = STALL_TOL

    def after(self, book, start: int) -> bool:
        return len(book) - start > self.generations and stalled(book, self.generations, self.tol)


@dataclass(frozen=True)
class Feasible(Termination):
    """The best design of the generation is feasible (a feasibility test, not an optimisation)."""

    def after(self, book, start: int) -> bool:
        return len(book) > 0 and book[-1]["best_violation"] == 0


@dataclass(frozen=True)
class AnyOf(Termination):
    """Stop when any of ``parts`` says so."""

    parts: tuple

    def before(self, generation: int) -> bool:
        return any(t.before(generation) for t in self.parts)

    def after(self, book, start: int) -> bool:
        return any(t.after(book, start) for t in self.parts)

    def cap(self) -> int | None:
        caps = [c for t in self.parts if (c := t.cap()) is not None]
        return min(caps) if caps else None


def stalled(book, stall, tol=STALL_TOL) -> bool:
    """MATLAB ga's rule: the best changed by less than tol (relative) over the last `stall` generations."""
    if len(book) <= stall:
        return False
    then, now = book[-1 - stall], book[-1]
    if now["best_violation"] > 0:  # nothing feasible yet: watch the violation instead
        return then["best_violation"] - now["best_violation"] <= tol * then["best_violation"]
    if then["best_violation"] > 0:
        return False
    return then["best_objective"] - now["best_objective"] <= tol * abs(then["best_objective"])


# ----------------------------------------------------------------------------- results


@dataclass
class Result:
    """What ``minimize`` returns, single- or multi-objective.

    Attributes
    ----------
    X, F, G : the final population (pop, n_var), its objectives (pop, n_obj) and constraints
        (pop, n_constr), met where G <= 0 (for NSGA-II, the ranked population)
    generations : generations run in all (over every call that went on from a state)
    evaluations : the problem's count of designs evaluated
    history : one dict a generation (the Logbook's records)
    state : where the run stands, to go on from (``minimize(..., state=result.state)``)
    algorithm : "ga", "de" or "nsga2"
    """

    X: np.ndarray
    F: np.ndarray
    G: np.ndarray
    generations: int
    evaluations: int
    history: list
    state: Any
    algorithm: str
    V: np.ndarray = field(init=False)

    def __post_init__(self):
        self.V = np.maximum(self.G, 0.0).sum(axis=1)

    @property
    def best(self) -> int:
        """The index of the best member by Deb's order (least violation, then the first objective)."""
        return int(np.lexsort((self.F[:, 0], self.V))[0])

    @property
    def x(self) -> np.ndarray:
        return self.X[self.best]

    @property
    def feasible(self) -> np.ndarray:
        return self.V == 0

    @property
    def front(self) -> np.ndarray:
        """Indices of the feasible members that no other feasible member dominates (duplicates once)."""
        ok = np.flatnonzero(self.feasible)
        return ok[nondominated(self.F[ok])] if len(ok) else ok


def nondominated(F: np.ndarray) -> np.ndarray:
    """Indices of the rows of F (minimised) that no other row dominates (duplicates kept once)."""
    keep: list[int] = []
    for i, f in enumerate(F):
        dominated = np.any(np.all(F <= f, axis=1) & np.any(F < f, axis=1))
        duplicate = any(np.array_equal(F[j], f) for j in keep)
        if not dominated and not duplicate:
            keep.append(i)
    return np.array(keep, dtype=int)


# ----------------------------------------------------------------------------- algorithms


@dataclass
class GAState:
    """Where one GA run stands, so that the certification loop can change the problem and go on."""

    pop: list
    F: np.ndarray
    G: np.ndarray
    generation: int = 0


@dataclass(frozen=True)
class GA:
    """The single-objective GA (see the module docstring); ``initial`` rows take the first places of
    the first population (a warm start)."""

    pop_size: int = 50
    elite: float = 0.05
    crossover: float = 0.8
    eta_cx: float = ETA_CX
    eta_mut: float = ETA_MUT
    name: str = "ga"

    def run(
        self,
        problem: Problem,
        termination: Termination,
        draws: Draws,
        *,
        state,
        initial,
        executor,
        chunks,
        progress,
        book,
        note=None,
    ) -> Result:
        from deap import tools as deap

        tools, rng = draws.tools, draws.rng
        pop_size = self.pop_size
        lo, hi = problem.xl, problem.xu
        low, up = list(lo), list(hi)
        Fit = fitness_class(2)
        elite = max(1, math.ceil(self.elite * pop_size))
        n_cross = round(self.crossover * (pop_size - elite))
        if state is None:
            X = lo + (hi - lo) * rng.random((pop_size, len(lo)))
            if initial is not None:  # drawn all the same, so a warm start leaves the later draws as they were
                warm = np.clip(np.atleast_2d(np.asarray(initial, dtype=float)), lo, hi)[:pop_size]
                X[: len(warm)] = warm
            F, G = evaluate_population(problem, X, executor, chunks)
            state = GAState(make_population(X, Fit), F, G)
        _assign(state.pop, state.F, state.G, problem)
        start = len(book)
        while not termination.before(state.generation):
            state.generation += 1
            best = deap.selBest(state.pop, 1)[0]
            record = {
                "generation": state.generation,
                "best_objective": best.fitness.values[1],
                "best_violation": best.fitness.values[0],
                "feasible_share": float(np.mean([i.fitness.values[0] == 0 for i in state.pop])),
                "evaluations": problem.evaluations,
                **(note or {}),
            }
            book.record(**record)
            if progress:
                progress(record)
            if termination.after(book, start):
                break
            children = [Individual(i) for i in deap.selBest(state.pop, elite)]
            parents = tools.selection.selTournament(state.pop, 2 * math.ceil(n_cross / 2) + pop_size, tournsize=2)
            pairs = iter(parents)
            while len(children) < elite + n_cross:
                a, c = Individual(next(pairs)), Individual(next(pairs))
                tools.crossover.cxSimulatedBinaryBounded(a, c, eta=self.eta_cx, low=low, up=up)
                children += [a, c]
            children = children[: elite + n_cross]
            while len(children) < pop_size:
                m = Individual(next(pairs))
                tools.mutation.mutPolynomialBounded(m, eta=self.eta_mut, low=low, up=up, indpb=1.0)
                children.append(m)
            X = np.clip(np.array(children, dtype=float), lo, hi)
            state.F, state.G = evaluate_population(problem, X, executor, chunks)
            state.pop = make_population(X, Fit)
            _assign(state.pop, state.F, state.G, problem)
        return Result(
            np.array(state.pop, dtype=float),
            state.F,
            state.G,
            state.generation,
            problem.evaluations,
            list(book),
            state,
            self.name,
        )

    @staticmethod
    def adopt(state: GAState, X, F, G) -> None:
        """Make X (with its F and G) the population a run goes on from."""
        state.pop = make_population(X, fitness_class(2))
        state.F, state.G = F, G

    @staticmethod
    def reevaluate(problem: Problem, state: GAState, executor=None, chunks=None) -> None:
        """The population's F and G again, on a problem that changed (its active set grew)."""
        state.F, state.G = evaluate_population(problem, np.array(state.pop), executor, chunks)


def _assign(pop, F, G, problem):
    V = problem.violation(G)
    for ind, v, f in zip(pop, V, F[:, 0]):
        ind.fitness.values = (float(v), float(f))


@dataclass(frozen=True)
class DE:
    """scipy's differential evolution (population ``pop_size // 3`` a variable, as scipy counts it) on the
    same evaluation, with scipy's own feasibility rules; it runs to the termination's generation cap or
    its own tolerance. ``initial``'s first row is its first guess. Each call draws its seed from the run's."""

    pop_size: int = 50
    tol: float = 1e-8
    name: str = "de"

    def run(
        self,
        problem: Problem,
        termination: Termination,
        draws: Draws,
        *,
        state,
        initial,
        executor,
        chunks,
        progress,
        book,
        note=None,
    ) -> Result:
        from scipy.optimize import NonlinearConstraint, differential_evolution

        seed = int(draws.rng.integers(SEED_MAX))
        generations = termination.cap()
        if generations is None:
            raise ValueError("DE runs to a generation cap: give it MaxGenerations(n)")
        lo, hi = problem.xl, problem.xu
        x0 = None if initial is None else np.clip(np.atleast_2d(initial)[0], lo, hi)

        def cb(intermediate_result):
            F, G = problem.evaluate(intermediate_result.x[None])
            record = {
                "generation": len(book) + 1,
                "best_objective": float(F[0, 0]),
                "best_violation": float(problem.violation(G)[0]),
                "feasible_share": None,
                "evaluations": problem.evaluations,
                **(note or {}),
            }
            book.record(**record)
            if progress:
                progress(record)

        res = differential_evolution(
            lambda X: problem.evaluate(np.atleast_2d(X.T))[0][:, 0],
            bounds=list(zip(lo, hi)),
            seed=seed,
            popsize=max(1, self.pop_size // 3),
            maxiter=generations,
            tol=self.tol,
            polish=False,
            vectorized=True,
            updating="deferred",
            callback=cb,
            x0=x0,
            constraints=NonlinearConstraint(lambda X: problem.evaluate(np.atleast_2d(X.T))[1].T, -np.inf, 0.0),
        )
        X = res.x[None]
        F, G = problem.evaluate(X)
        done = (0 if state is None else state) + res.nit
        return Result(X, F, G, done, problem.evaluations, list(book), done, self.name)


@dataclass
class NSGA2State:
    """Where an NSGA-II run stands: its ranked population and the generations run."""

    population: list
    generation: int = 0


@dataclass(frozen=True)
class NSGA2:
    """NSGA-II (DEAP's selNSGA2 and selTournamentDCD) with Deb's NSGA-II operators: SBX (``p_cx``) and
    polynomial mutation (each variable with probability 1 / n_var). ``pop_size`` is rounded up to a
    multiple of 4 (selTournamentDCD)."""

    pop_size: int = 52
    eta_cx: float = 15.0
    eta_mut: float = 20.0
    p_cx: float = 0.9
    name: str = "nsga2"

    @property
    def size(self) -> int:
        return 4 * math.ceil(self.pop_size / 4)

    def fitness(self, n_obj: int):
        from deap import base

        return type(f"ParetoFitness{n_obj}", (base.Fitness,), {"weights": (-1.0,) * n_obj})

    def individuals(self, problem: Problem, X, F, G) -> list[Individual]:
        """Members with Deb's constrained objectives: an infeasible one is PENALTY (1 + violation) in each."""
        V = problem.violation(G)
        Fit = self.fitness(F.shape[1])
        out = []
        for x, f, v in zip(X, F, V):
            ind = Individual(float(t) for t in x)
            ind.fitness = Fit()
            with np.errstate(over="ignore"):  # a violation near the largest double (a bound of 1e-300): inf
                ind.fitness.values = tuple(float(t) for t in (f if v == 0 else PENALTY * (1 + v) * np.ones(len(f))))
            out.append(ind)
        return out

    def ranked(self, problem: Problem, X, F, G, draws: Draws, generation: int = 0) -> NSGA2State:
        """The state of a population (X with its F and G) ranked by NSGA-II, to go on from."""
        return NSGA2State(draws.tools.emo.selNSGA2(self.individuals(problem, X, F, G), self.size), generation)

    def run(
        self,
        problem: Problem,
        termination: Termination,
        draws: Draws,
        *,
        state,
        initial,
        executor,
        chunks,
        progress,
        book,
        note=None,
    ) -> Result:
        ops, rnd = draws.tools, draws.rnd
        pop = self.size
        lo, hi = problem.xl, problem.xu
        if state is None:
            X = lo + (hi - lo) * draws.rng.random((pop, len(lo)))
            if initial is not None:
                warm = np.clip(np.atleast_2d(np.asarray(initial, dtype=float)), lo, hi)[:pop]
                X[: len(warm)] = warm
            # selNSGA2 assigns the crowding distances the tournament reads
            state = self.ranked(problem, X, *evaluate_population(problem, X, executor, chunks), draws)
        population, gen = state.population, state.generation
        start = len(book)
        while not termination.before(gen):
            gen += 1
            parents = ops.emo.selTournamentDCD(population, pop)
            children = [Individual(p) for p in parents]
            for a, c in zip(children[::2], children[1::2]):
                if rnd.random() <= self.p_cx:
                    ops.crossover.cxSimulatedBinaryBounded(a, c, eta=self.eta_cx, low=list(lo), up=list(hi))
            for m in children:
                ops.mutation.mutPolynomialBounded(m, eta=self.eta_mut, low=list(lo), up=list(hi), indpb=1.0 / len(lo))
            Xc = np.clip(np.array(children, dtype=float), lo, hi)
            population = ops.emo.selNSGA2(
                population + self.individuals(problem, Xc, *evaluate_population(problem, Xc, executor, chunks)), pop
            )
            feasible = [p for p in population if p.fitness.values[0] < PENALTY]
            record = {"generation": gen, "feasible": len(feasible), "evaluations": problem.evaluations, **(note or {})}
            book.record(**record)
            if progress:
                progress(record)
            if termination.after(book, start):
                break
        X = np.array(population, dtype=float)
        F, G = evaluate_population(problem, X, executor, chunks)
        return Result(X, F, G, gen, problem.evaluations, list(book), NSGA2State(population, gen), self.name)


def minimize(
    problem: Problem,
    algorithm,
    termination: Termination,
    *,
    seed: int | Draws = 1,
    state=None,
    initial=None,
    executor=None,
    chunks: int | None = None,
    progress=None,
    book=None,
    note: dict | None = None,
) -> Result:
    """Minimise a problem with an algorithm (``GA``, ``DE``, ``NSGA2``) until the termination says stop.

    Parameters
    ----------
    problem : a ``design.problem.Problem``
    algorithm : ``GA()``, ``DE()`` or ``NSGA2()`` with their settings
    termination : ``MaxGenerations(n)``, ``Stall(generations, tol)``, ``Feasible()``, or ``a | b``
    seed : an integer in [0, 2^32 - 1], or the ``Draws`` of a run to go on drawing from
    state : a ``Result.state`` to go on from (the problem may have changed: re-evaluate it first)
    initial : rows to start from (a warm start): the first members of the first population
    executor, chunks : evaluate populations over this executor, cut into ``chunks``
    progress : called with each generation's record
    book : the DEAP Logbook to record into (a new one by default)
    note : fields added to every generation's record (e.g. the round of a certification loop)

    Returns
    -------
    Result
    """
    from deap import tools as deap

    draws = seed if isinstance(seed, Draws) else Draws(seed)
    book = deap.Logbook() if book is None else book
    return algorithm.run(
        problem,
        termination,
        draws,
        state=state,
        initial=initial,
        executor=executor,
        chunks=chunks,
        progress=progress,
        book=book,
        note=note,
    )


__all__ = [
    "minimize",
    "GA",
    "DE",
    "NSGA2",
    "Result",
    "Termination",
    "MaxGenerations",
    "Stall",
    "Feasible",
    "AnyOf",
    "Draws",
    "check_seed",
    "deap_tools",
    "nondominated",
    "best_index",
    "SEED_MAX",
    "STALL_TOL",
    "PENALTY",
]
