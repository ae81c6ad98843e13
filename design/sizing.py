"""Size a design for a task (Sect. 4.1, SPEC sections 7 and 10): the entry points, for any robot.

The sizing is written in modules of one concern each, and its names are all here, where
their callers have always found them:

- ``design.problem``: the ``SizingProblem`` (the robot's named variables and bounds, its
  limits and design constraints over an active set of poses, ``evaluate(X) -> (F, G)``),
  ``evaluate_population`` over an executor, and ``polish`` (the local NLP step);
- ``design.ga``: the optimisers behind one ``minimize(problem, algorithm, termination,
  seed=...)`` (``GA``, ``DE``, ``NSGA2``; ``MaxGenerations``, ``Stall``, ``Feasible``), DEAP
  the engine, and one ``Result``;
- ``design.search``: ``optimize`` (size a design for a task, certify it, grow the active set
  until the certificate holds; say what binds when nothing is feasible), ``SizingResult``,
  the 3-RPRS's ``least_d_max``;
- ``design.orientation``: ``max_orientation_scale``, the bisection of a path's orientation.

>>> from rprs.design.sizing import optimize, max_orientation_scale
"""

from __future__ import annotations

from rprs.dynamics.robot import get

from .ga import (
    DE,
    GA,
    NSGA2,
    SEED_MAX,
    STALL_TOL,
    Draws,
    Feasible,
    MaxGenerations,
    Result,
    Stall,
    Termination,
    check_seed,
    deap_tools,
    minimize,
)
from .orientation import max_orientation_scale, recentred
from .problem import Problem, SizingProblem, evaluate_population, polish
from .search import (
    MAY_FIND,
    Search,
    SizingResult,
    as_task,
    check_bounds,
    crossing_poses,
    default_bounds,
    design_of,
    least_d_max,
    optimize,
)

# The 3-RPRS's, where its callers first found them: eq. 32's bounds on r, l, d_max (m), and their names.
EQ32 = default_bounds(get("rprs"))
VARIABLES = tuple(v.name for v in get("rprs").variables)
LIMITS = get("rprs").limit_names

__all__ = [
    "SizingProblem",
    "SizingResult",
    "Problem",
    "Search",
    "optimize",
    "max_orientation_scale",
    "recentred",
    "evaluate_population",
    "polish",
    "least_d_max",
    "deap_tools",
    "minimize",
    "GA",
    "DE",
    "NSGA2",
    "Result",
    "Termination",
    "MaxGenerations",
    "Stall",
    "Feasible",
    "Draws",
    "EQ32",
    "VARIABLES",
    "LIMITS",
    "MAY_FIND",
    "SEED_MAX",
    "STALL_TOL",
    "check_seed",
    "check_bounds",
    "default_bounds",
    "design_of",
    "as_task",
    "crossing_poses",
]
