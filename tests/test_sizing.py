"""Geometry sizing: certified designs reach every pose; a hand-derived optimum; seeds; messages that are true."""

import math
import random
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from rprs.design import BoxTask, optimize, scan_box
from rprs.design.problem import Problem
from rprs.design.sizing import check_seed
from rprs.dynamics.params import WORKSPACES, Box

BOUND = {"W1": 1.0, "W2": 1.0, "W3": 1.1}  # W3 needs d_max > 1 m (SPEC section 7)


@pytest.fixture(scope="module")
def designs():
    return {ws: optimize(WORKSPACES[ws], seed=1, d_max_bound=BOUND[ws]) for ws in BOUND}


@pytest.mark.parametrize("ws", list(BOUND))
def test_optimised_designs_reach_every_pose_of_a_fine_grid(designs, ws):
    res = designs[ws]
    assert res.certified and res.feasible
    geom = res.geometry
    fine = scan_box(geom, WORKSPACES[ws], n=41)  # 41^3 poses, faces included
    assert all(w.margin >= 0 for w in fine.worst.values()), fine.worst
    a = WORKSPACES[ws].xmax
    assert geom.r > a * math.sqrt(2)  # the singular circle |P_xy| = r lies outside the box


def hand_case():
    """A workspace whose optimum follows by hand.

    The box is the vertical segment x = y = 0, z in [z1, z2] = [0.05, 0.25] m, at zero tilt.
    There every joint sits at rho = r, s = 1 (it is mu_home), and the link height is h = z.
    - Elevation: z2 / l <= sin 75 deg and z1 / l >= sin 5 deg, so l >= z2 / sin 75 deg = 0.258819 m.
    - Clearance: rho = r >= 5 mm, weaker than eq. 32's r > 0.04 m.
    - Stroke: d = r + sqrt(l^2 - z^2) is largest at z1, so d_max >= r + sqrt(l^2 - z1^2).
    The objective r + l + d_max = 2r + l + sqrt(l^2 - z1^2) grows with r and l, so the optimum
    is r = 0.04, l = z2 / sin 75 deg, d_max = r + sqrt(l^2 - z1^2): 0.592762 m.
    """
    z1, z2 = 0.05, 0.25
    l = z2 / math.sin(math.radians(75))
    r = 0.04
    return (
        Box(0, 0, 0, 0, z1, z2),
        2 * r + l + math.sqrt(l * l - z1 * z1),
        np.array([r, l, r + math.sqrt(l * l - z1 * z1)]),
    )


@pytest.mark.parametrize("method", ["ga", "de"])
def test_the_hand_derived_optimum(method):
    box, best, x = hand_case()
    assert best == pytest.approx(0.592762, abs=1e-6)
    res = optimize(box, seed=3, method=method)
    assert res.certified
    assert res.objective == pytest.approx(best, rel=1e-4)
    assert res.objective >= best - 1e-9  # never better than the true optimum
    assert res.x == pytest.approx(x, rel=1e-4)


def test_a_tighter_elevation_limit_moves_the_optimum_as_derived():
    # With phi_max = 74 deg the hand derivation gives l = z2 / sin 74 deg: 1e-4 tells the two apart.
    from rprs.dynamics.params import ReachLimits

    box, _, _ = hand_case()
    lim = ReachLimits(phi_max=math.radians(74))
    l = 0.25 / math.sin(math.radians(74))
    best = 0.08 + l + math.sqrt(l * l - 0.05**2)
    res = optimize(box, seed=3, limits=lim)
    assert res.certified and res.objective == pytest.approx(best, rel=1e-4)
    assert abs(res.objective - hand_case()[1]) > 10 * 1e-4 * best


def test_same_seed_same_design_and_seeds_agree(designs):
    box, _, _ = hand_case()
    a, b = optimize(box, seed=5), optimize(box, seed=5)
    assert np.array_equal(a.x, b.x) and a.evaluations == b.evaluations
    other = optimize(WORKSPACES["W1"], seed=2)
    assert other.objective == pytest.approx(designs["W1"].objective, rel=1e-4)


def test_runs_leave_the_global_random_state_alone_and_run_in_threads():
    box, _, _ = hand_case()
    state = random.getstate()
    serial = [optimize(box, seed=s).x for s in (7, 8)]
    assert random.getstate() == state
    with ThreadPoolExecutor(2) as ex:
        threaded = list(ex.map(lambda s: optimize(box, seed=s).x, (7, 8)))
    assert all(np.array_equal(a, b) for a, b in zip(serial, threaded))


def test_a_z_span_too_wide_for_the_elevation_limits_is_infeasible():
    # z2 / z1 = 50 > sin 75 / sin 5 = 11.1: no link length keeps both ends within 5-75 deg.
    res = optimize(Box(-0.01, 0.01, -0.01, 0.01, 0.01, 0.5), seed=1)
    assert not res.feasible and not res.certified
    assert "elevation" in res.message and "could not be met" in res.message
    assert "a larger budget" in res.message.lower()  # what was searched, not a claim that nothing exists


def test_w3_within_eq32_says_which_bound_binds_and_what_admits_a_design():
    res = optimize(WORKSPACES["W3"], seed=1)
    assert not res.feasible
    assert "d_max < 1 m binds" in res.message and "--d-max-bound 1.04" in res.message


def _tilted(deg):
    tilt = math.radians(deg)
    dirs = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    return np.array([(0.0, 0.0, 0.0)] + [(0.0, tilt * math.cos(a), tilt * math.sin(a)) for a in dirs])


# The first version's certified optima (seed 1), from its full 11^3-grid GA: W1 in 22 s, W2 in 22 s,
# W1 held at 3 deg tilts about 8 axes in 290 s.
FIRST_VERSION = {"W1": 0.956490929, "W2": 1.386940549, "W1 tilted 3 deg": 1.077232359}


def _boxes():
    return {
        "W1": BoxTask(WORKSPACES["W1"]),
        "W2": BoxTask(WORKSPACES["W2"]),
        "W1 tilted 3 deg": BoxTask(WORKSPACES["W1"], _tilted(3)),
    }


@pytest.mark.parametrize("name", list(FIRST_VERSION))
def test_the_active_set_lands_on_the_first_versions_optimum(name):
    # The active set starts from 27 poses an orientation and grows; it must certify the same
    # design as the full-grid method did, within 0.05 %, and scan a small fraction of the poses.
    fast = optimize(_boxes()[name], seed=1)
    assert fast.certified
    assert fast.objective == pytest.approx(FIRST_VERSION[name], rel=5e-4)
    assert fast.poses_scanned < len(_boxes()[name].scan_poses()) / 5


def _agree(name, task):
    fast = optimize(task, seed=1)
    full = optimize(task, seed=1, active_set=False)
    assert fast.certified and full.certified, name
    assert fast.objective == pytest.approx(full.objective, rel=5e-4), name


def test_the_active_set_and_the_full_grid_agree_on_w1():
    _agree("W1", _boxes()["W1"])  # about 25 s: the full grid is the first version's method


@pytest.mark.slow
def test_the_active_set_and_the_full_grid_agree_today():
    for name, task in _boxes().items():
        if name != "W1":
            _agree(name, task)


def test_bounds_and_seeds_are_checked():
    with pytest.raises(ValueError, match="beyond any physical design"):
        optimize(WORKSPACES["W1"], d_max_bound=1e308)
    for bad in (-1, 2**32, 1.5, True):
        with pytest.raises(ValueError, match=r"seed must be an integer in \[0, 4294967295\]"):
            check_seed(bad)
    assert check_seed(2**32 - 1) == 2**32 - 1


# ----------------------------------------------------------------------------- the optimisers on their own


class Hyperbola(Problem):
    """Minimise x + y on [0, 1]^2 with x y >= 1/2: the optimum is x = y = sqrt(1/2), x + y = sqrt 2."""

    from rprs.dynamics.robot import Variable

    variables = (Variable("x", 0.0, 1.0), Variable("y", 0.0, 1.0))
    constraint_names = ["xy"]
    evaluations = 0

    xl, xu = np.zeros(2), np.ones(2)

    def evaluate(self, X):
        X = np.atleast_2d(X)
        self.evaluations += len(X)
        return X.sum(axis=1)[:, None], (0.5 - X[:, 0] * X[:, 1])[:, None]

    violation = staticmethod(lambda G: np.maximum(G, 0.0).sum(axis=1))

    def prepare(self):
        pass


def test_one_minimize_behind_the_ga_and_de_with_terminations_as_objects():
    from rprs.design.ga import DE, GA, Feasible, MaxGenerations, Stall, minimize

    res = minimize(Hyperbola(), GA(30), MaxGenerations(60), seed=4)
    assert res.generations == 60 and len(res.history) == 60 and res.algorithm == "ga"
    assert res.feasible[res.best] and res.F[res.best, 0] == pytest.approx(math.sqrt(2), rel=2e-3)
    assert res.F[res.best, 0] >= math.sqrt(2) - 1e-12  # never better than the optimum
    again = minimize(Hyperbola(), GA(30), MaxGenerations(60), seed=4)
    assert np.array_equal(again.X, res.X) and again.history == res.history
    stalled = minimize(Hyperbola(), GA(30), MaxGenerations(500) | Stall(10, tol=1e-3), seed=4)
    assert 10 < stalled.generations < 500  # the stall, not the cap, ended it
    first = minimize(Hyperbola(), GA(30), MaxGenerations(500) | Feasible(), seed=4)
    V = [h["best_violation"] for h in first.history]
    assert V[-1] == 0 and all(v > 0 for v in V[:-1])  # stopped at the first feasible best
    # Going on from a state counts the generations of both calls.
    more = minimize(Hyperbola(), GA(30), MaxGenerations(70), seed=4, state=res.state)
    assert more.generations == 70
    de = minimize(Hyperbola(), DE(30), MaxGenerations(80), seed=4)
    assert de.algorithm == "de" and de.feasible[0] and de.F[0, 0] == pytest.approx(math.sqrt(2), rel=2e-3)
    with pytest.raises(ValueError, match="generation cap"):
        minimize(Hyperbola(), DE(30), Stall(10), seed=4)


class TwoObjectives(Hyperbola):
    """Minimise (x, (1 - x)^2 + y) on [0, 1]^2: the front is y = 0, f2 = (1 - f1)^2."""

    constraint_names = []

    def evaluate(self, X):
        X = np.atleast_2d(X)
        self.evaluations += len(X)
        return np.stack([X[:, 0], (1 - X[:, 0]) ** 2 + X[:, 1]], axis=1), np.zeros((len(X), 0))


def test_nsga2_behind_the_same_minimize_finds_a_front_derived_by_hand():
    from rprs.design.ga import NSGA2, MaxGenerations, minimize

    res = minimize(TwoObjectives(), NSGA2(40), MaxGenerations(60), seed=3)
    assert res.algorithm == "nsga2" and res.generations == 60
    front = res.F[res.front]
    assert len(front) >= 20 and np.ptp(front[:, 0]) > 0.5  # spread along the front
    above = front[:, 1] - (1 - front[:, 0]) ** 2
    assert np.all(above >= -1e-12)  # nothing beyond the true front ...
    assert np.mean(above < 5e-3) >= 0.8  # ... and most of it on it
