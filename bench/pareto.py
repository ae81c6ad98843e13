"""Benchmark of the certified NSGA-II (design.pareto) against pymoo's NSGA-II, on the same problem.

    python -m bench.pareto [--path polygon] [--objectives size,torque,force] [--pop 52] [--generations 120]

Both search the same ``SizingProblem`` with ``EffortTerms`` as its ``extra``, built as
``design.pareto`` builds it (the path's seed poses and effort samples, eq. 32's bounds,
SPEC's reach limits with rprs optimize's stroke reserve for a path). Ours runs first; pymoo
then gets the same population and the same number of problem evaluations (our rounds,
which grow the active sets, and every design the polish's SLSQP tries, included). pymoo's
NSGA-II runs with its own defaults (SBX and polynomial mutation, binary tournaments,
constraint-domination), seeded.

Both final fronts are then evaluated the same way: each nondominated feasible design is
certified over the whole path and its efforts are taken on every 1 ms sample; only
certified designs count; the hypervolume of each (moocore) is taken against one reference
point for both, 10 % of each objective's range beyond the worst of the two certified
fronts together. Prints both hypervolumes and both times, as ratios measured in the
same run. Needs pymoo (pip install ".[bench]").
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from typing import Any

import numpy as np

from bench import record


def _pymoo():
    try:
        from pymoo.algorithms.moo.nsga2 import NSGA2
        from pymoo.core.problem import Problem
        from pymoo.optimize import minimize
        from pymoo.termination import get_termination
    except ImportError:
        return None
    return NSGA2, Problem, minimize, get_termination


def pymoo_problem(Problem: Any, sizing, cols):
    """A pymoo Problem over the whole population at once, on a SizingProblem's F (columns ``cols``) and G."""

    class Sizing(Problem):
        def __init__(self):
            n_constraints = sizing.evaluate(sizing.bounds[:, 1][None])[1].shape[1]
            super().__init__(
                n_var=3, n_obj=len(cols), n_ieq_constr=n_constraints, xl=sizing.bounds[:, 0], xu=sizing.bounds[:, 1]
            )
            sizing.evaluations = 0  # the probe above is not part of the budget

        def _evaluate(self, X, out, *args, **kwargs):
            F, G = sizing.evaluate(X)
            out["F"], out["G"] = F[:, cols], G

    return Sizing()


def certified_front(X, task, terms, names, limits):
    """Designs X evaluated as the front's are: certified over the whole task, efforts on every sample.

    Returns (certified nondominated objective rows (k, n), designs (k, 3), how many were certified).
    """
    from rprs.design.pareto import nondominated
    from rprs.dynamics.params import Geometry

    def geometry(x) -> Geometry:  # a row [r, l, d_max]
        r, l, d_max = map(float, x)
        return Geometry(r, l, d_max)

    X = np.atleast_2d(np.asarray(X, dtype=float))
    ok = np.array([task.certify(geometry(x), limits).feasible for x in X], dtype=bool)
    X = X[ok]
    if not len(X):
        return np.zeros((0, len(names))), X, 0
    torque, force, _ = terms.exact(X)
    table = {"size": X.sum(axis=1), "torque": torque, "force": force}
    if "margin" in names:
        table["margin"] = np.array(
            [-(task.certify(geometry(x), limits).worst["singularity"].margin + limits.s_min) for x in X]
        )
    F = np.stack([table[n] for n in names], axis=1)
    keep = nondominated(F)
    return F[keep], X[keep], int(ok.sum())


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--path", choices=["polygon", "circle"], default="polygon", help="the task (default polygon)")
    ap.add_argument(
        "--orientation-scale",
        type=float,
        default=0.2,
        help="the circle's orientation scale (default 0.2, which admits designs)",
    )
    ap.add_argument("--objectives", default="size,torque,force", help="two or three of size, torque, force, margin")
    ap.add_argument("--pop", type=int, default=52, help="population of both (default 52)")
    ap.add_argument("--generations", type=int, default=120, help="our first search's generations (default 120)")
    ap.add_argument("--seed", type=int, default=1, help="seed of both (default 1)")
    ap.add_argument(
        "--workers", type=int, default=None, help="our search's process pool (default all cores; 1: this process)"
    )
    args = ap.parse_args()
    lib = _pymoo()
    if lib is None:
        print('bench.pareto: pymoo is not installed; pip install ".[bench]" to run this benchmark', file=sys.stderr)
        sys.exit(2)
    NSGA2, Problem, minimize, get_termination = lib
    warnings.filterwarnings("ignore", message="platform inertia")

    from rprs.dynamics.robot import get as get_robot

    PATH_RESERVE = get_robot("rprs").path_reserve
    from rprs.design import PathTask
    from rprs.design.objectives import EffortTerms, parse_objectives
    from rprs.design.pareto import _reference, hypervolume, pareto
    from rprs.design.sizing import EQ32, SizingProblem
    from rprs.dynamics.params import ReachLimits
    from rprs.dynamics.trajectory import path_named as path

    names = parse_objectives(args.objectives)
    limits = ReachLimits(stroke_reserve=PATH_RESERVE)
    task = PathTask(path(args.path, 0.1, args.orientation_scale))
    label = args.path if args.path == "polygon" else f"circle x{args.orientation_scale:g}"
    pop = 4 * -(-args.pop // 4)  # ours rounds up to a multiple of 4; pymoo gets the same
    print(f"bench.pareto: {label}, objectives {', '.join(names)}, population {pop}, seed {args.seed}", file=sys.stderr)

    import os

    from rprs.util.parallel import open_executor

    t = time.perf_counter()
    with open_executor(
        workers=args.workers or os.cpu_count() or 1
    ) as executor:  # as `rprs pareto` runs it: the population and the exact fronts
        ours = pareto(
            task, names, seed=args.seed, pop=pop, generations=args.generations, limits=limits, executor=executor
        )
    t_ours = time.perf_counter() - t
    print(f"  ours: {ours.generations} generations, {ours.evaluations} evaluations, {t_ours:.1f} s", file=sys.stderr)

    extra = tuple(n for n in names if n != "size")
    terms = EffortTerms(task, extra, limits=limits)
    sizing = SizingProblem(task.seed_poses(), limits, EQ32.copy(), extra=terms)
    cols = [0 if n == "size" else 1 + extra.index(n) for n in names]
    problem = pymoo_problem(Problem, sizing, cols)
    t = time.perf_counter()
    res = minimize(
        problem, NSGA2(pop_size=pop), get_termination("n_eval", ours.evaluations), seed=args.seed, verbose=False
    )
    t_pymoo = time.perf_counter() - t
    X_pymoo = res.opt.get("X") if res.opt is not None else np.zeros((0, 3))
    feasible = res.opt.get("feasible").ravel() if res.opt is not None else np.zeros(0, dtype=bool)
    X_pymoo = X_pymoo[feasible]
    print(
        f"  pymoo: {res.algorithm.n_gen} generations, {sizing.evaluations} evaluations, {t_pymoo:.1f} s",
        file=sys.stderr,
    )

    t = time.perf_counter()
    F_ours, _, n_ours = certified_front(np.array([p.x for p in ours.front]), task, terms, names, limits)
    t_cert_ours = time.perf_counter() - t
    t = time.perf_counter()
    F_pymoo, _, n_pymoo = certified_front(X_pymoo, task, terms, names, limits)
    t_cert_pymoo = time.perf_counter() - t
    both = np.concatenate([F_ours, F_pymoo])
    if not len(both):
        print("bench.pareto: neither front has a certified design", file=sys.stderr)
        sys.exit(1)
    ref = _reference(both)
    hv_ours, hv_pymoo = hypervolume(F_ours, ref), hypervolume(F_pymoo, ref)

    print(
        f"NSGA-II on {label}, objectives {', '.join(names)}, population {pop}, seed {args.seed}; the same "
        "SizingProblem, the same evaluation budget"
    )
    print("reference point (both): " + ", ".join(f"{n} = {v:.6g}" for n, v in zip(names, ref)))
    print(
        f"{'':8s} {'gens':>5s} {'evals':>7s} {'front':>6s} {'certified':>9s} {'on front':>8s} {'hypervolume':>12s} "
        f"{'search s':>9s} {'+ check s':>9s}"
    )
    print(
        f"{'ours':8s} {ours.generations:5d} {ours.evaluations:7d} {len(ours.front):6d} {n_ours:9d} {len(F_ours):8d} "
        f"{hv_ours:12.6g} {t_ours:9.1f} {t_cert_ours:9.1f}"
    )
    print(
        f"{'pymoo':8s} {res.algorithm.n_gen:5d} {sizing.evaluations:7d} {len(X_pymoo):6d} {n_pymoo:9d} "
        f"{len(F_pymoo):8d} {hv_pymoo:12.6g} {t_pymoo:9.1f} {t_cert_pymoo:9.1f}"
    )
    ratio = hv_ours / hv_pymoo if hv_pymoo > 0 else float("inf")
    print(f"hypervolume ours / pymoo: {ratio:.4f}" + ("" if hv_pymoo > 0 else " (pymoo: no certified design)"))
    print(
        f"time ours / pymoo: {t_ours / t_pymoo:.2f} (search alone; ours certifies and polishes its front inside), "
        f"{t_ours / (t_pymoo + t_cert_pymoo):.2f} (pymoo's front certified too)"
    )
    print("ours is " + ("at least as good" if hv_ours >= hv_pymoo else "WORSE") + " in hypervolume")
    what = f"the certified {'-'.join(names)} front of the {label}"
    record(
        f"{what}: hypervolume at equal evaluations ({ours.evaluations})",
        f"{ratio:.4f} of pymoo's",
        baseline=f"pymoo's NSGA-II, its front certified: {len(F_pymoo)} of {len(X_pymoo)} designs",
        target=">= 1",
        met=hv_ours >= hv_pymoo,
    )
    front_in_a_minute = args.path == "polygon" and names == ("size", "torque")  # issue 26's target
    record(
        f"{what}: the search, certified",
        f"{t_ours:.1f} s on {args.workers or os.cpu_count() or 1} processes",
        baseline=f"pymoo {t_pymoo:.1f} s, {t_pymoo + t_cert_pymoo:.1f} s with its front certified",
        target="<= 60 s" if front_in_a_minute else "",
        met=t_ours <= 60 if front_in_a_minute else None,
    )


if __name__ == "__main__":
    main()
