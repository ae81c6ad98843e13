"""The largest orientation scale of the circle, to 0.001 (SPEC section 7, "Sizing for a task").

The bisection is run twice on the paper's circle with a small GA: from the default bracket
[0, 1] in the library, and from 0.4441 through the command line (as a user asking for that
scale gets it). Started at 0.4441, the first version answered 0.44063 where [0, 1] gave
0.44141, with tolerance 0.005 and a GA started afresh at every step.
"""

from typing import Any

import pytest

from conftest import rprs, strict_json
from rprs.design import PathTask, optimize
from rprs.design.sizing import max_orientation_scale
from rprs.dynamics.params import Geometry, ReachLimits
from rprs.dynamics.paths import Circle
from rprs.dynamics.robot import get as get_robot

PATH_RESERVE = get_robot("rprs").path_reserve  # m, as `rprs optimize --path` keeps on the 3-RPRS

LIMITS = ReachLimits(stroke_reserve=PATH_RESERVE)  # what rprs optimize --path keeps
BUDGET = {"seed": 1, "pop": 20, "generations": 60}
TOL = 0.001  # SPEC


def circle(k: float) -> PathTask:
    return PathTask(Circle(orientation_scale=k))


@pytest.fixture(scope="module")
def from_default():
    """max_orientation_scale from its default bracket: (k, result, every step it reported, in order)."""
    steps: list[dict] = []
    k, res = max_orientation_scale(circle, progress=steps.append, limits=LIMITS, **BUDGET)
    return k, res, steps


@pytest.fixture(scope="module")
def from_cli():
    """rprs optimize on the circle at 0.4441, which no design follows: its JSON."""
    args = ["--pop", BUDGET["pop"], "--generations", BUDGET["generations"], "--seed", BUDGET["seed"]]
    r = rprs("optimize", "--path", "circle", "--orientation-scale", "0.4441", *args, "--json", "--quiet")
    assert r.returncode == 1, r.stderr  # the circle at 0.4441 admits no design: the robot cannot do the job
    return strict_json(r.stdout)


def test_the_answer_does_not_depend_on_the_starting_bracket(from_default, from_cli):
    k, _, _ = from_default
    # Both brackets end on the same multiple of 0.001 (the first version: 0.44141 against 0.44063).
    assert k is not None and from_cli["max_orientation_scale"] == pytest.approx(k, abs=1e-9)
    assert round(k / TOL) * TOL == pytest.approx(k, abs=1e-12)


def test_the_bisection_closes_to_0001_on_a_scale_its_search_found_infeasible(from_default):
    k, _, steps = from_default
    scales = [h["orientation_scale"] for h in steps]
    assert scales[0] == 1.0  # the default bracket's top, tried first
    assert not any(h["certified"] and h["orientation_scale"] > k for h in steps)
    failed = [h for h in steps if not h["certified"] and h["orientation_scale"] > k]
    upper = min(h["orientation_scale"] for h in failed)
    assert 0 < upper - k <= TOL + 1e-12
    # The upper end was searched after the design at k was found, so from it (the warm start).
    at_k = max(i for i, h in enumerate(steps) if h["certified"] and h["orientation_scale"] == k)
    assert any(i > at_k for i, h in enumerate(steps) if h["orientation_scale"] == upper and not h["certified"])


def test_the_reported_design_is_certified_at_the_reported_scale(from_default, from_cli):
    k, res, _ = from_default
    assert res.max_orientation_scale == k and res.task.path.orientation_scale == k
    assert res.report.feasible and circle(k).certify(res.geometry, LIMITS).feasible  # an independent certificate
    at = from_cli["max_orientation_scale_design"]
    geom = Geometry(at["r"], at["l"], at["d_max"])
    assert at["certificate"]["feasible"] and circle(from_cli["max_orientation_scale"]).certify(geom, LIMITS).feasible
    assert (
        f"bisecting the orientation scale to 0.001, the search certifies a design at {k:.3f} and none at 0.44"
        in from_cli["message"]
    )


def test_a_warm_started_search_starts_from_the_design_it_is_given():
    task = circle(0.44)  # near the end of feasibility: a population drawn at random needs generations
    opts: dict[str, Any] = dict(limits=LIMITS, stop_when_feasible=True, relax=False, **BUDGET)
    cold = optimize(task, **opts)
    assert cold.certified and cold.generations > 1
    warm = optimize(task, initial=[cold.x], **opts)
    assert warm.certified and warm.generations == 1


def test_a_feasible_top_is_the_answer_itself():
    k, res = max_orientation_scale(circle, hi=0.3, limits=LIMITS, **BUDGET)
    assert k == 0.3 and res.max_orientation_scale == 0.3 and circle(0.3).certify(res.geometry, LIMITS).feasible


def test_no_design_even_at_scale_zero_is_none():
    tight = [[0.04, 0.041], [0.1, 0.101], [0.0, 0.01]]  # no stroke to speak of
    k, res = max_orientation_scale(circle, limits=LIMITS, bounds=tight, seed=1, pop=8, generations=5)
    assert k is None and not res.certified and res.task.path.orientation_scale == 0.0


@pytest.mark.parametrize("kwargs", [{"tol": 0.0}, {"tol": float("nan")}, {"hi": -0.1}, {"efforts": object()}])
def test_a_bisection_that_cannot_be_asked_is_refused(kwargs):
    with pytest.raises(ValueError):
        max_orientation_scale(circle, **kwargs)
