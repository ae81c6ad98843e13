"""Geometry optimisation: certified designs reach every pose; seeds; a hand-derived optimum."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from design.optimize import optimize
from design.workspace import check_box, scan_box
from dynamics.params import WORKSPACES, Box

BOUND = {"W1": 1.0, "W2": 1.0, "W3": 1.1}  # W3 needs d_max > 1 m (SPEC section 7)


@pytest.fixture(scope="module")
def designs():
    return {ws: optimize(WORKSPACES[ws], seed=1, workers=2, d_max_bound=BOUND[ws]) for ws in BOUND}


@pytest.mark.parametrize("ws", list(BOUND))
def test_optimised_designs_reach_every_pose_of_a_fine_grid(designs, ws):
    res = designs[ws]
    assert res.certified and res.feasible
    geom = res.geometry
    fine = scan_box(geom, WORKSPACES[ws], n=41)  # 41^3 poses, faces included
    assert all(w.margin >= 0 for w in fine.worst.values()), fine.worst
    assert check_box(geom, WORKSPACES[ws]).feasible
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
    return Box(0, 0, 0, 0, z1, z2), 2 * r + l + math.sqrt(l * l - z1 * z1)


def test_ga_reaches_the_hand_derived_optimum():
    box, best = hand_case()
    assert best == pytest.approx(0.592762, abs=1e-6)
    res = optimize(box, seed=3)
    assert res.certified
    assert res.objective == pytest.approx(best, rel=5e-3)
    assert res.objective >= best - 1e-9  # never better than the true optimum


def test_de_baseline_reaches_it_too():
    box, best = hand_case()
    res = optimize(box, seed=3, method="de")
    assert res.certified and res.objective == pytest.approx(best, rel=5e-3)


def test_same_seed_same_design_and_seeds_agree(designs):
    box, _ = hand_case()
    a, b = optimize(box, seed=5), optimize(box, seed=5)
    assert np.array_equal(a.x, b.x) and a.evaluations == b.evaluations
    other = optimize(WORKSPACES["W1"], seed=2, workers=2)
    # Stated tolerance: two seeds agree on the objective to 0.5 % (measured: 0.014 %).
    assert other.objective == pytest.approx(designs["W1"].objective, rel=5e-3)


def test_a_z_span_too_wide_for_the_elevation_limits_is_infeasible():
    # z2 / z1 = 50 > sin 75 / sin 5 = 11.1: no link length keeps both ends within 5-75 deg.
    res = optimize(Box(-0.01, 0.01, -0.01, 0.01, 0.01, 0.5), seed=1, workers=2)
    assert not res.feasible and not res.certified
    assert "elevation" in res.message and "cannot be met" in res.message


def test_w3_within_eq32_says_which_bound_binds_and_what_admits_a_design():
    res = optimize(WORKSPACES["W3"], seed=1, workers=2)
    assert not res.feasible
    assert "d_max < 1 m binds" in res.message and "--d-max-bound 1.04" in res.message


def test_cli_optimize_json_and_errors():
    cmd = [sys.executable, "-m", "rprs.cli", "optimize", "--box", "0", "0", "0", "0", "0.05", "0.25",
           "--seed", "3", "--json", "--quiet"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert {"r", "l", "d_max", "objective", "certified", "evaluations", "seconds"} <= set(out)
    assert out["certified"] and out["objective"] == pytest.approx(hand_case()[1], rel=5e-3)
    r = subprocess.run(cmd[:4] + ["--workspace", "W1", "--pop", "2"], capture_output=True, text=True)
    assert r.returncode == 2 and "--pop needs at least 4" in r.stderr
