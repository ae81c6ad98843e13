"""The 6-UPS Gough-Stewart platform (SPEC section 10) through the command line, as a user would run it.

The done-when commands: size the box S1, size the polygon (SPEC section 6's, 0.30 m higher) into a
design file, simulate that design on MuJoCo, and export its controller. Small budgets: the answers
are checked for what they must be (certified, the variables within their bounds, the objective their
sum, the file naming its robot and its task), not for the optimum itself.
"""

import json
import math

import numpy as np
import pytest

from conftest import errors, rprs, strict_json
from rprs.dynamics.robot import get

UPS = get("ups")
NAMES = [v.name for v in UPS.variables]
# scipy's differential evolution on a small population: the polygon sized in about 15 s (the GA takes ~1 min).
DE_BUDGET = ("--method", "de", "--pop", "8", "--generations", "10", "--quiet")


def _design_of(out) -> dict:
    return {k: out[k] for k in NAMES} if all(k in out for k in NAMES) else dict(zip(NAMES, out["x"]))


def _checked(out, task_kind):
    """What every certified 6-UPS answer must be: within its bounds, its objective the sum of its variables."""
    x = _design_of(out)
    for v in UPS.variables:
        assert v.low - 1e-12 <= x[v.name] <= v.high + 1e-12, v.name
    assert out["objective"] == pytest.approx(sum(x.values()), abs=1e-9)
    assert out["certified"] is True and out["task"]["kind"] == task_kind
    assert x["stroke"] <= x["L_min"] - UPS.limits().buildable_gap + 1e-9  # buildable
    return x


@pytest.fixture(scope="module")
def polygon_design(tmp_path_factory):
    """rprs optimize --robot ups --path polygon --out d.json (a small budget)."""
    d = tmp_path_factory.mktemp("ups") / "d.json"
    r = rprs("optimize", "--robot", "ups", "--path", "polygon", *DE_BUDGET, "--out", d, "--json")
    assert r.returncode == 0, r.stderr
    return d, strict_json(r.stdout)


@pytest.mark.slow
def test_optimize_s1_gives_a_certified_design_bound_by_the_leg_clearance():
    # The done-when command as it is, its default budget: about 2.5 min.
    r = rprs("optimize", "--robot", "ups", "--workspace", "S1", "--quiet", "--json")
    assert r.returncode == 0, r.stderr
    out = strict_json(r.stdout)
    _checked(out, "box")
    # S1 is held at its orientations (alpha, beta +-10 deg, gamma +-15 deg), not level only.
    angles = np.abs(np.array(out["task"]["orientations_rad"]))
    assert angles.max(axis=0) == pytest.approx(np.radians([10, 10, 15]), abs=1e-12)
    cert = out["certificate"]
    assert set(cert["worst"]) == set(UPS.limit_names) and cert["feasible"] is True
    assert set(cert["method"].values()) == {"sampled"}  # SPEC: "sampled", not "exact", for this robot
    collision = cert["worst"]["collision"]
    assert 0 <= collision["margin"] < 1e-4 and len(collision["legs"]) == 2  # SPEC: bound by the leg clearance


def test_optimize_the_polygon_writes_a_design_file_of_the_6_ups_certified_for_the_shifted_polygon(polygon_design):
    f, out = polygon_design
    x = _checked(out, "path")
    d = json.loads(f.read_text())
    assert d["format"] == "rprs-design/2" and d["robot"] == "ups"
    assert {k: d["geometry"][k] for k in NAMES} == pytest.approx(x)
    cert = d["certified_for"]
    assert cert["path"] == "polygon" and cert["shift_z"] == 0.3  # SPEC section 10: 0.30 m higher
    assert d["certificate"]["feasible"] is True
    # The task sets L_min and the stroke: the shortest and the longest leg along the path (no reserve lost).
    from rprs.design.task import PathTask
    from rprs.dynamics.paths import Polygon, shifted

    geom = UPS.geometry(**{k: d["geometry"][k] for k in d["geometry"]})
    L = UPS.ik(PathTask(shifted(Polygon(), 0.3)).scan_poses(), geom).q
    reserve = d["limits"]["stroke_reserve"]
    assert L.min() - reserve == pytest.approx(geom.L_min, abs=1e-3)
    assert L.max() + reserve == pytest.approx(geom.L_min + geom.stroke, abs=1e-3)


def test_reach_of_the_design_file_on_the_polygon_agrees_with_its_certificate(polygon_design):
    f, _ = polygon_design
    r = rprs("reach", "--design", f, "--path", "polygon", "--json")
    assert r.returncode == 0, r.stderr
    out = strict_json(r.stdout)
    assert out["feasible"] and out["task"]["shift_z"] == 0.3
    # Unshifted, the polygon is below the 6-UPS's reach: the task is the shifted one.
    low = rprs("reach", "--design", f, "--path", "polygon", "--shift-z", "0", "--json")
    assert low.returncode == 1 and strict_json(low.stdout)["feasible"] is False


def test_simulate_the_design_file_on_mujoco_follows_the_polygon_without_a_warning(polygon_design):
    f, _ = polygon_design
    r = rprs(
        "simulate", "--design", f, "--path", "polygon", "--controller", "pc", "--plant", "mujoco",
        "--duration", "1", "--no-noise", "--json",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "certified" not in r.stderr  # it was certified for this very task
    out = strict_json(r.stdout)
    assert out["completed"] and out["plant"] == "mujoco" and out["certified_for_check"]["matches"]
    assert len(out["peak_rho"]) == 6 and math.isfinite(out["kappa_rms_mm"])
    assert out["max_constraint_violation_m"] < 1e-6  # every leg closed at its spherical joint


def test_simulate_the_design_on_another_task_warns_and_strict_refuses(polygon_design):
    f, _ = polygon_design
    base = ("simulate", "--design", f, "--controller", "pc", "--duration", "0.05", "--no-noise")
    r = rprs(*base, "--path", "polygon", "--shift-z", "0.32")
    assert "was certified for the path polygon" in r.stderr and "shift_z 0.32 m" in r.stderr
    r = rprs(*base, "--path", "polygon", "--shift-z", "0.32", "--strict")
    assert r.returncode == 1 and len(errors(r)) == 1


def test_export_controller_of_the_design_file(polygon_design, tmp_path):
    f, _ = polygon_design
    out = tmp_path / "pc"
    r = rprs("export-controller", "--design", f, "--controller", "pc", "--out", out, "--steps", "200", "--json")
    assert r.returncode == 0, r.stderr
    res = strict_json(r.stdout)
    assert (out / "rprs_pc.c").exists() and (out / "rprs_pc.h").exists()
    assert str(f) in res["design"]
    manifest = json.loads((out / "rprs_pc.json").read_text())
    assert "ups" in json.dumps(manifest)  # the law is the 6-UPS's


def test_effort_names_the_six_legs_and_has_no_torque(polygon_design):
    f, _ = polygon_design
    r = rprs("effort", "--design", f, "--path", "polygon", "--json")
    assert r.returncode == 0, r.stderr
    out = strict_json(r.stdout)
    assert out["joints"] == ["L1", "L2", "L3", "L4", "L5", "L6"] and out["units"] == ["N"] * 6
    assert out["peak_torque_Nm"] is None and "no revolute joint" in out["peak_torque_Nm_null_reason"]
    assert out["peak_force_N"] == pytest.approx(max(out["peak_rho"]))
    # The legs hold the platform up: together at least its weight, so the largest at least a sixth of it.
    assert out["peak_force_N"] > UPS.inertia().m_p * 9.81 / 6
    # spec-check (stroke 0.20 m) is too short for the polygon's top: exit 1 naming the time, the leg and the limit.
    r = rprs("effort", "--design", "spec-check", "--path", "polygon")
    assert r.returncode == 1 and len(errors(r)) == 1 and "t = " in r.stderr and "travel limit" in r.stderr


def test_a_6_ups_design_file_given_to_a_3_rprs_flag_is_refused(polygon_design):
    f, _ = polygon_design
    r = rprs("reach", "--design", f, "--path", "polygon", "--l", "0.3")
    assert r.returncode == 2 and len(errors(r)) == 1 and "--l is a design variable of the 3-RPRS" in r.stderr


@pytest.mark.parametrize(
    "extra",
    [("--objectives", "size,torque"), ("--max-torque", "3"), ("--objectives", "size,force", "--max-torque", "3")],
)
def test_a_torque_of_the_6_ups_is_refused_before_any_search(extra):
    r = rprs("optimize", "--robot", "ups", "--path", "polygon", *extra, "--quiet", "--json", timeout=120)
    assert r.returncode == 2 and len(errors(r)) == 1 and "no revolute joint" in r.stderr
    assert strict_json(r.stdout)["ok"] is False


def test_retime_bounds_the_6_ups_by_its_own_joints():
    # It has prismatic joints only: a torque bound is a bad argument, and the default design cannot
    # reach the shifted polygon (exit 1, naming the limit), as rprs reach says of it.
    r = rprs("retime", "--robot", "ups", "--path", "polygon", "--max-force", "80", "--max-torque", "6")
    assert r.returncode == 2 and len(errors(r)) == 1 and "--max-torque bounds revolute joints" in r.stderr
    r = rprs("retime", "--robot", "ups", "--path", "polygon", "--max-force", "80")
    assert r.returncode == 1 and len(errors(r)) == 1 and "travel" in r.stderr
