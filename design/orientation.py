"""How far a path's orientation can go: the largest orientation scale at which a certified design exists.

SPEC section 7, "Sizing for a task": the paper's circle admits no design at its full
orientation; ``max_orientation_scale`` bisects the scale k of a family of tasks
``make_task(k)`` for the largest k at which ``optimize`` certifies a design, each step
warm-started from the designs certified so far and, where the robot has one
(``RECENTRE``: the 3-RPRS's ``recentred``), from the last of them moved to the middle of
its feasible region at k.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from rprs.dynamics.params import MAX_LENGTH
from rprs.dynamics.robot import get

from .problem import SizingProblem
from .search import SizingResult, crossing_poses, default_bounds, design_of, least_d_max, optimize


def recentred(task, x, limits=None, bounds=None, rounds: int = 3) -> np.ndarray:
    """A 3-RPRS design near x where the least margin over the task is largest: the warm start of a step
    of the bisection.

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
    bounds : (3, 2) bounds on r, l, d_max in m (eq. 32 by default)
    rounds : certificates whose worst poses join the poses the margins are taken over

    Returns
    -------
    (3,) r, l, d_max in m, within the bounds (certified or not).
    """
    from scipy.optimize import minimize

    rob = get("rprs")
    limits = rob.limits() if limits is None else limits
    b = default_bounds(rob) if bounds is None else np.asarray(bounds, dtype=float)
    lo, hi = b[:2, 0], b[:2, 1]
    problem = SizingProblem(task.seed_poses(), limits)
    rl = np.clip(np.asarray(x, dtype=float)[:2], lo, hi)

    def least_margin(y):  # at the longest stroke any design may have, only the stroke's lower end can bind
        return float(problem.evaluate(np.r_[np.clip(y, lo, hi), MAX_LENGTH][None])[1][0].max())

    def certified_margin(y):  # the same least margin, over the whole task
        report = task.certify(design_of(rob, [float(y[0]), float(y[1]), MAX_LENGTH]), limits)
        return report, max(-report.worst[name].margin / rob.limit_scale[name] for name in rob.limit_names)

    report, _ = certified_margin(rl)
    for _ in range(rounds):
        problem.add_poses(np.array([w.pose for w in report.worst.values()] + crossing_poses(task, report)))
        res = minimize(least_margin, rl, method="Nelder-Mead", options={"xatol": 1e-8, "fatol": 1e-10})
        rl = np.clip(res.x, lo, hi)
        report, whole = certified_margin(rl)
        if whole <= res.fun + 1e-6:  # the poses it was taken over hold the task's worst: done
            break
    geom, _ = least_d_max(task, float(rl[0]), float(rl[1]), limits)
    return np.r_[rl, np.clip(geom.d_max, b[2, 0], b[2, 1])]


# The warm start that moves a robot's last certified design into its feasible region at the next scale,
# where one is written for it: recentred(task, x, limits, bounds) -> x.
RECENTRE = {"rprs": recentred}


def max_orientation_scale(make_task, *, tol: float = 0.001, hi: float = 1.0, progress=None, **opts):
    """The largest orientation scale k in [0, hi] at which a certified design exists, by bisection to ``tol``.

    SPEC section 7, "Sizing for a task". ``make_task(k)`` builds the task at scale k;
    ``opts`` go to ``optimize`` (seed, pop, generations, limits, bounds, executor, robot, ...).
    A scale k is feasible when a design certified at a smaller scale so far is certified
    at k too (each is tried first, the latest first), or else when the GA, warm-started
    from the last feasible design moved to the middle of its feasible region at k
    (``RECENTRE``, for the robots that have it) and from every design certified so far (the
    first members of its seeded population), certifies one, stopping at the first. So the
    test at k is reproducible and never loses what a smaller scale found. Below ``hi`` the
    bisection tries only multiples of ``tol``, and ends only when its upper end was
    searched from the design at its lower end: the answer is the largest multiple found
    feasible, whatever ``hi`` it started from.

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
    rob = get(opts.get("robot", "rprs"))
    limits = opts.get("limits") or rob.limits()
    recentre = RECENTRE.get(rob.name)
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
        warm = [recentre(task, last.x, limits, last.bounds)] if recentre is not None else []
        warm += [was.x for _, was in reversed(found)]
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


__all__ = ["max_orientation_scale", "recentred", "RECENTRE"]
