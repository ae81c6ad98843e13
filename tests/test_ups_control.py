"""The 6-UPS through the control layer: CTC, PCWO and PC on both plants, the exported C law, the guard.

SPEC section 10 runs the controllers on section 6's paths shifted up by 0.30 m. The full circle
shifted up admits no design (its spherical joints would need about 61 deg), so these runs use
the polygon shifted up, and the circle with its orientation scaled by 0.2 (SPEC section 6's
validation circle), shifted up too. The design has the SPEC check design's radii, R_b = 0.25 m
and R_p = 0.15 m, with L_min and the stroke sized for both paths (``robot.sized_for_poses``)
with 0.02 m of travel kept free at each end for the controllers' tracking error.
"""

import shutil
from typing import Any

import numpy as np
import pytest

from rprs.control import Disturbances, Sampled, simulate
from rprs.dynamics.paths import Circle, Polygon, shifted
from rprs.dynamics.robot import get

UPS = get("ups")
POLYGON = shifted(Polygon(), 0.30)
CIRCLE = shifted(Circle(orientation_scale=0.2), 0.30)
FULL_CIRCLE = shifted(Circle(), 0.30)
LIMITS = UPS.limits(stroke_reserve=0.02)
OFF: dict[str, Any] = dict(disturbances=Disturbances.off())

needs_cc = pytest.mark.skipif(shutil.which("cc") is None, reason="needs the system C compiler (cc)")


def _poses(path, dt=0.01):
    return path(np.arange(0.0, path.duration + dt / 2, dt))[0]


@pytest.fixture(scope="module")
def geom():
    """R_b = 0.25, R_p = 0.15 m; L_min and the stroke from the legs' lengths over both paths, with the reserve."""
    poses = np.concatenate([_poses(POLYGON), _poses(CIRCLE)])
    X = UPS.sized_for_poses(np.array([[0.25, 0.15, 0.30, 0.20]]), poses, LIMITS)
    return UPS.geometry(*X[0])


def test_the_design_reaches_both_paths_with_its_reserve_and_not_the_full_circle(geom):
    assert UPS.design_margins(np.array([geom.vector()]))["buildable"][0] > 0  # stroke <= L_min - 0.05 m
    for path in (POLYGON, CIRCLE):
        poses = _poses(path, 0.1)
        worst = UPS.worst_margin(UPS.margins(poses, geom, LIMITS))
        assert all(float(v.min()) >= -1e-12 for v in worst.values()), {k: float(v.min()) for k, v in worst.items()}
        assert all(UPS.check_pose(mu, geom, LIMITS).reachable for mu in poses[::50])
    # The paper's full circle, shifted up, breaks the spherical joints' 45 deg (SPEC section 10: no design
    # takes it; the best would need about 61 deg, this one more).
    tilted = UPS.worst_margin(UPS.margins(_poses(FULL_CIRCLE, 0.1), geom))
    need = np.degrees(LIMITS.sjoint_max - float(tilted["sjoint"].min()))
    assert need > 61


# ----------------------------------------------------------------------------- both plants

CONTROLLERS = ("ctc", "pcwo", "pc")


@pytest.fixture(scope="module")
def agreement(geom):
    """Each controller for 2 s of the shifted polygon on both plants, deterministic."""
    return {
        c: (
            simulate(POLYGON, c, geom, plant="mujoco", duration=2.0, **OFF),
            simulate(POLYGON, c, geom, duration=2.0, **OFF),
        )
        for c in CONTROLLERS
    }


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_mujoco_and_the_task_space_plant_agree_on_the_6ups(agreement, controller):
    mj, ca_ = agreement[controller]
    assert mj.completed and ca_.completed and mj.steps == ca_.steps == 2000
    assert mj.robot is UPS and mj.joints == ("L1", "L2", "L3", "L4", "L5", "L6")
    assert mj.kappa_rms_mm == pytest.approx(ca_.kappa_rms_mm, rel=0.01)
    assert np.abs(mj.mu[:, :3] - ca_.mu[:, :3]).max() < 0.2e-3
    assert np.degrees(np.abs(mj.mu[:, 3:] - ca_.mu[:, 3:]).max()) < 0.05
    # The same quantity on both: the law's joint command at the measured pose, N for every leg.
    assert np.abs(mj.rho - ca_.rho).max() < 1e-3 * np.abs(ca_.rho).max()
    assert mj.summary()["peak_rho_units"] == ["N"] * 6
    assert mj.summary()["max_constraint_violation_m"] < 1e-6


def test_the_c_loop_gives_the_python_loops_numbers_on_the_6ups(geom):
    kw: dict[str, Any] = dict(plant="mujoco", duration=0.5, seed=1)
    c, py = (simulate(CIRCLE, "pc", geom, mujoco_loop=loop, **kw) for loop in ("c", "python"))
    assert c.completed and py.completed and c.steps == py.steps == 500
    for field in ("mu", "dmu", "tau", "eta", "rho", "s"):
        a, b = getattr(c, field), getattr(py, field)
        assert np.abs(a - b).max() <= 1e-8 * np.abs(b).max(), field


def test_mujoco_reports_the_laws_command_not_what_the_actuators_carry(geom):
    # Every disturbance on: the actuators carry J^-T (tau_c + tau_d), rho is J(mu_m)^-T tau_c alone.
    from rprs.dynamics.equations import library_of

    r = simulate(CIRCLE, "pcwo", geom, plant="mujoco", duration=0.3, seed=2)
    n_mu, _, dist = Disturbances().draw(2, r.steps)
    je = library_of(geom, compiled=False).functions["joint_efforts"]
    assert r.mu is not None and r.tau is not None and r.rho is not None  # kept in memory
    mu_m = r.mu + n_mu
    law = np.array([np.asarray(je(m, t, geom.vector())).ravel() for m, t in zip(mu_m, r.tau)])
    carried = np.array([np.asarray(je(m, t + d, geom.vector())).ravel() for m, t, d in zip(mu_m, r.tau, dist)])
    scale = np.abs(law).max()
    assert np.abs(r.rho - law).max() <= 1e-9 * scale
    assert np.abs(r.rho - carried).max() > 1e-4 * scale  # the disturbance is there, and left out


# ----------------------------------------------------------------------------- the guard


def push_to_an_end_stop(geom):
    """10 s from home along a fixed direction (a smooth cubic): leg 2 of this design runs out of travel first."""
    t = np.arange(0, 10001) * 1e-3
    c = 3 * (t / 10) ** 2 - 2 * (t / 10) ** 3
    dc = 6 * t / 100 - 6 * t**2 / 1000
    ddc = 6 / 100 - 12 * t / 1000
    d = np.array([-0.03, 0.015, 0.105, 0.19, -0.19, 0.125])  # m and rad, at the end of the 10 s
    mu = UPS.home(geom) + np.outer(c, d)
    return Sampled(mu, np.outer(dc, d), np.outer(ddc, d))


@pytest.mark.parametrize("plant", ["casadi", "mujoco"])
def test_the_guard_stops_a_run_driven_to_an_end_stop_and_names_the_leg(geom, plant):
    P = push_to_an_end_stop(geom)
    ref = P(np.arange(0, 10001) * 1e-3)[0]
    L = UPS.ik(ref, geom).q
    out = L > geom.L_max
    first = [int(np.argmax(out[:, i])) if out[:, i].any() else len(ref) for i in range(6)]
    leg = int(np.argmin(first)) + 1  # the leg whose reference leaves its travel first
    assert leg == 2 and sorted(first)[1] - min(first) > 1000  # by more than a second
    r = simulate(P, "pc", geom, plant=plant, **OFF)
    assert not r.completed and r.stop is not None and r.mu is not None
    assert r.stop.leg == leg and "travel end stop: L > L_min + stroke" in r.stop.limit
    assert r.stop.value > geom.L_max and abs(r.stop.time - min(first) * 1e-3) < 0.5
    assert UPS.guard(r.mu, geom) is None  # every sample kept is within travel; the next one is not
    assert r.summary()["stop"]["leg"] == leg


def test_a_6ups_run_is_refused_a_3rprs_inertia(geom):
    from rprs.dynamics.params import TABLE2

    with pytest.raises(ValueError, match="inertia: a design of the 6-UPS .* takes StewartInertia, got Inertia"):
        simulate(POLYGON, "pc", geom, inertia=TABLE2, duration=0.01)


# ----------------------------------------------------------------------------- the exported law


@needs_cc
@pytest.mark.parametrize("controller", ["pc", pytest.param("ctc", marks=pytest.mark.slow)])
def test_the_exported_c_law_of_the_6ups_is_the_compiled_law(geom, tmp_path, controller):
    from rprs.control.export import export_controller
    from rprs.control.exported import load_law
    from rprs.control.recording import recorded_run
    from rprs.dynamics.equations import library_of

    out = export_controller(tmp_path / controller, controller, geom, path=POLYGON, steps=300).out
    m = load_law(out, controller, geom).manifest
    assert m["robot"] == "ups" and m["reference"]["shift_z"] == pytest.approx(0.30)
    assert "6-UPS" in (out / f"rprs_{controller}.h").read_text()
    law = load_law(out, controller, geom)
    rec = recorded_run(controller, geom, path=POLYGON, steps=300)  # noise on, seed 0
    law.reset()
    n = len(rec["tau"])
    tau, eta, rho = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6))
    for k in range(n):
        tau[k], eta[k] = law.step(rec["mu_meas"][k], rec["dmu_meas"][k], rec["ref"][k])
        rho[k] = law.last_rho
    assert dict(law.status_counts) == {"ok": n}
    assert np.abs(tau - rec["tau"]).max() <= 1e-12 * np.abs(rec["tau"]).max()
    assert np.abs(eta - rec["eta"]).max() <= 1e-12 * max(1.0, np.abs(rec["eta"]).max())
    je = library_of(geom, compiled=False).functions["joint_efforts"]
    want = np.array([np.asarray(je(a, t, geom.vector())).ravel() for a, t in zip(rec["mu_meas"], rec["tau"])])
    assert np.abs(rho - want).max() <= 1e-12 * np.abs(want).max()
    # In the loop, in place of the built-in law: the same run.
    here = simulate(POLYGON, controller, geom, duration=0.5, law=law, seed=3)
    builtin = simulate(POLYGON, controller, geom, duration=0.5, seed=3)
    assert here.kappa_rms_mm == pytest.approx(builtin.kappa_rms_mm, rel=1e-9)
    assert here.rho is not None and builtin.rho is not None  # kept in memory
    assert np.abs(here.rho - builtin.rho).max() <= 1e-9 * np.abs(builtin.rho).max()


@needs_cc
def test_a_3rprs_law_is_refused_for_a_6ups_design(geom, tmp_path):
    from rprs.control.export import export_controller
    from rprs.control.exported import load_law
    from rprs.dynamics.params import DESIGNS

    out = export_controller(tmp_path / "pc", "pc", DESIGNS["vp"], design="vp", steps=10).out
    with pytest.raises(ValueError, match="law of a 3-RPRS design .* runs a 6-UPS"):
        load_law(out, "pc", geom)


# ----------------------------------------------------------------------------- whole paths


@pytest.mark.slow
@pytest.mark.parametrize("path", [POLYGON, CIRCLE], ids=["polygon", "circle-0.2"])
def test_the_whole_shifted_paths_on_both_plants(geom, path):
    runs = {(p, c): simulate(path, c, geom, plant=p, **OFF) for p in ("casadi", "mujoco") for c in CONTROLLERS}
    for c in CONTROLLERS:
        mj, ca_ = runs["mujoco", c], runs["casadi", c]
        assert mj.completed and ca_.completed and mj.steps == ca_.steps
        assert mj.kappa_rms_mm == pytest.approx(ca_.kappa_rms_mm, rel=0.02)
        assert ca_.singular_crossings == [] and ca_.design_margins()["travel"] > 0
    # The passivity-based laws beat CTC several times over, as on the 3-RPRS. Unlike there, PCWO edges out
    # PC here (about 1.9 against 2.5 mm on the polygon): with the legs' friction on (all six prismatic),
    # the observer's Gamma = 10 costs more than it removes; without friction PC is the better of the two.
    k = {c: runs["casadi", c].kappa_rms_mm for c in CONTROLLERS}
    pc, pcwo, ctc = k["pc"], k["pcwo"], k["ctc"]
    assert pc is not None and pcwo is not None and ctc is not None  # runs of more than one sample
    assert 3 * max(pc, pcwo) < ctc
