"""MuJoCo as an independent check of the model: the same closed chain, projected to task space, and the
same control law driving it through its joints."""

from typing import Any, cast

import numpy as np
import pytest

from conftest import VP, W3, random_reachable_poses
from rprs.control import Disturbances, path, simulate
from rprs.control import mujoco_plant as mp
from rprs.dynamics import model
from rprs.dynamics.params import TABLE2, ReachLimits


@pytest.mark.parametrize("geom", [W3, VP], ids=["paper-W3", "vp"])
def test_mujoco_mass_matrix_and_gravity_equal_ours(geom):
    m, d = mp.load(geom)
    ours = model(geom, compiled=False)
    p = TABLE2.vector()
    for mu in random_reachable_poses(geom, 15, seed=3, tilt=0.4):
        M_mj, g_mj = mp.task_space_terms(m, d, geom, mu)  # Phi^T M_q Phi and Phi^T g_q
        assert np.abs(d.efc_pos).max() < 1e-12  # the chain is closed at start
        M, g = np.array(ours.mass_matrix(mu, p)), np.array(ours.gravity(mu, p)).ravel()
        assert np.linalg.norm(M_mj - M) <= 1e-8 * np.linalg.norm(M)
        assert np.linalg.norm(g_mj - g) <= 1e-8 * np.linalg.norm(g)


def test_the_tiny_axial_link_inertia_does_not_change_the_result():
    mu = np.array([0.02, -0.01, 0.15, 0.17, -0.09, 0.05])
    Ms = [mp.task_space_terms(*cast("tuple[Any, Any]", mp.load(W3, axial=a)), W3, mu)[0] for a in (1e-9, 1e-7)]
    ours = np.array(model(W3, compiled=False).mass_matrix(mu, TABLE2.vector()))
    # Its effect is linear in the axial inertia: at 1e-9 kg m^2 it is 100x below that at 1e-7.
    e9, e7 = np.linalg.norm(Ms[0] - ours), np.linalg.norm(Ms[1] - ours)
    assert e9 < 1e-10 * np.linalg.norm(ours) and e7 / e9 > 50


def test_static_efforts_hold_the_platform_in_mujoco():
    import mujoco

    from rprs.dynamics.kinematics import jacobian

    m, d = mp.load(VP)
    mu = np.array([0.02, -0.01, 0.15, 0.05, -0.03, 0.02])
    mp.set_pose(m, d, VP, mu)
    g = np.array(model(VP, compiled=False).gravity(mu, TABLE2.vector())).ravel()
    rho = np.linalg.solve(jacobian(mu, VP).T, g)  # rho = J^-T g(mu)
    body = m.body("platform").id
    start = d.xpos[body].copy()
    for _ in range(1000):  # 1 s
        d.ctrl[:] = rho
        mujoco.mj_step(m, d)
    assert np.linalg.norm(d.xpos[body] - start) < 0.05e-3


VALIDATION = [("polygon", 1.0), ("circle", 0.2)]  # SPEC section 6: singularity-free on vp


@pytest.fixture(scope="module")
def agreement():
    out = {}
    for name, scale in VALIDATION:
        for c in ("ctc", "pcwo", "pc"):
            P = path(name, 0.1, scale)
            kw: dict[str, Any] = dict(disturbances=Disturbances.off())
            out[(name, c)] = (simulate(P, c, VP, plant="mujoco", **kw), simulate(P, c, VP, **kw))
    return out


@pytest.mark.parametrize(
    "case", [(n, c) for n, _ in VALIDATION for c in ("ctc", "pcwo", "pc")], ids=lambda x: f"{x[0]}-{x[1]}"
)
def test_mujoco_closed_loop_agrees_with_the_casadi_plant(agreement, case):
    mj, ca_ = agreement[case]
    assert mj.completed and ca_.completed and mj.steps == ca_.steps
    assert mj.kappa_rms_mm == pytest.approx(ca_.kappa_rms_mm, rel=0.01)
    assert np.abs(mj.mu[:, :3] - ca_.mu[:, :3]).max() < 0.2e-3
    assert np.degrees(np.abs(mj.mu[:, 3:] - ca_.mu[:, 3:]).max()) < 0.05
    assert mj.summary()["max_constraint_violation_m"] < 1e-6


def test_the_papers_circle_on_paper_w3_is_stopped_at_the_first_crossing():
    r = simulate(path("circle"), "pc", W3, plant="mujoco", disturbances=Disturbances.off(), duration=10.0)
    assert not r.completed
    assert r.stop is not None and r.mu is not None and r.rho is not None  # stopped; kept in memory
    assert r.stop.time == pytest.approx(4.4, abs=0.1)
    assert "forward singularity" in str(r.stop)
    assert np.all(np.isfinite(r.mu)) and np.all(np.isfinite(r.rho))


# ----------------------------------------------------------------------------- the loop in C

# Deterministic validation cases, and one with every disturbance on (seed 0).
LOOP_CASES = [("polygon", 1.0, "pc", False), ("circle", 0.2, "pc", False), ("circle", 0.2, "pc", True)]


@pytest.fixture(scope="module")
def loops():
    out = {}
    for name, scale, c, noisy in LOOP_CASES:
        kw: dict[str, Any] = dict(plant="mujoco", disturbances=Disturbances() if noisy else Disturbances.off(), seed=0)
        # "c" raises when the C loop cannot be built, so this never compares the Python loop with itself.
        out[(name, c, noisy)] = tuple(
            simulate(path(name, 0.1, scale), c, VP, mujoco_loop=loop, **kw) for loop in ("c", "python")
        )
    return out


@pytest.mark.parametrize(
    "case",
    [(n, c, noisy) for n, _, c, noisy in LOOP_CASES],
    ids=lambda x: f"{x[0]}-{x[1]}-{'noise' if x[2] else 'deterministic'}",
)
def test_the_c_loop_gives_the_numbers_of_the_python_loop(loops, case):
    c, py = loops[case]
    assert c.completed and py.completed and c.steps == py.steps
    assert c.kappa_rms_mm == pytest.approx(py.kappa_rms_mm, rel=1e-9)
    assert c.phi_rms_deg == pytest.approx(py.phi_rms_deg, rel=1e-9)
    # Record by record: the loops do the same arithmetic, except that numpy's tanh (friction) and
    # libm's differ in the last bit now and then; the closed loop keeps that at round-off.
    for field in ("mu", "dmu", "tau", "eta", "rho", "s"):
        a, b = getattr(c, field), getattr(py, field)
        assert np.abs(a - b).max() <= 1e-8 * np.abs(b).max(), field
    cv, pv = (r.summary()["max_constraint_violation_m"] for r in (c, py))
    assert 0 < cv < 1e-6 and cv == pytest.approx(pv, rel=1e-6)


def test_the_c_loop_stops_at_the_same_sample_on_the_papers_circle():
    kw: dict[str, Any] = dict(plant="mujoco", disturbances=Disturbances.off(), duration=10.0)
    c, py = (simulate(path("circle"), "pc", W3, mujoco_loop=loop, **kw) for loop in ("c", "python"))
    assert not c.completed and not py.completed
    assert c.stop is not None and py.stop is not None  # both stopped
    assert c.s is not None and c.rho is not None and c.mu is not None and py.mu is not None  # kept in memory
    assert c.steps == py.steps and c.stop.time == py.stop.time and c.stop.limit == py.stop.limit
    assert c.stop.time == pytest.approx(4.39, abs=0.02) and "forward singularity" in c.stop.limit
    assert c.s[-1] * c.s[0] > 0 and np.all(np.isfinite(c.rho))  # the crossing sample itself is the guard's
    assert np.abs(c.mu - py.mu).max() <= 1e-8 * np.abs(py.mu).max()


def test_the_c_loop_continues_over_chunks_and_stops_itself():
    from rprs.control.laws import Gains
    from rprs.control.plants import LawInputs
    from rprs.dynamics.params import Friction

    law = LawInputs(W3.vector(), TABLE2.scaled(0.9).vector(), Gains().vector("pc"))
    P = path("circle")
    t = np.arange(5000) * 1e-3
    ref = np.concatenate(P(t), axis=1)
    zeros = np.zeros((len(t), 12)), np.zeros((len(t), 6))
    chunks = {}
    for loop in ("c", "python"):
        plant = mp.MujocoPlant(W3, TABLE2, Friction(), law, loop=loop)
        assert plant.loop == loop
        plant.start(ref[0, :6])
        parts = []
        for k in range(0, len(t), 700):  # chunks of uneven length: E, Z, s0 and the stop carry over
            part = plant.advance(ref[k : k + 700], zeros[0][k : k + 700], zeros[1][k : k + 700])
            parts.append(part)
            if part.stopped is not None:
                break
        chunks[loop] = parts
    c, py = chunks["c"], chunks["python"]
    assert len(c) == len(py) and [p.stopped for p in c] == [p.stopped for p in py]
    # The plant's own rule (s changed sign, or an effort beyond rho_limit) holds at the last sample only.
    s, rho = np.concatenate([p.s for p in c]), np.concatenate([p.rho for p in c])
    beyond = (s * s[0] < 0) | ~np.all(np.abs(rho) <= mp.RHO_LIMIT, axis=1)
    assert c[-1].stopped == len(c[-1].s) and beyond[-1] and not beyond[:-1].any()
    assert 4.3 < len(s) * 1e-3 < 4.5
    # The two loops differ by rounding (libm's tanh against numpy's in the friction). Where s is within
    # the reach limit the run is well conditioned and they agree to 1e-9; in the last samples, where s
    # falls below s_min towards the singularity that stops the run, J's conditioning amplifies that
    # difference by up to s0 / |s| (about 2000 at the last sample), and the bound grows with it there only
    # (the last 0.43 s of the 4.39 s run).
    s_py = np.concatenate([p.s for p in py])
    amplified = np.where(np.abs(s_py) < ReachLimits().s_min, np.abs(s_py[0] / s_py), 1.0)
    for field in ("mu", "dmu", "tau", "eta", "rho", "s"):
        a, b = (np.concatenate([getattr(p, field) for p in parts]) for parts in (c, py))
        err = np.abs(a - b).reshape(len(a), -1).max(axis=1)
        assert a.shape == b.shape and np.all(err <= 1e-9 * max(1.0, np.abs(b).max()) * amplified), field


def test_without_a_build_the_mujoco_plant_falls_back_to_the_python_loop(tmp_path):
    import os
    import subprocess
    import sys

    probe = (
        "import warnings; warnings.simplefilter('ignore')\n"
        "from rprs.control import Disturbances, path, simulate\n"
        "from rprs.dynamics.params import DESIGNS\n"
        "r = simulate(path('polygon'), 'pc', DESIGNS['vp'], plant='mujoco', disturbances=Disturbances.off(), "
        "duration=0.05)\n"
        "print(r.completed, r.steps)\n"
        "try:\n"
        "    simulate(path('polygon'), 'pc', DESIGNS['vp'], plant='mujoco', duration=0.05, mujoco_loop='c')\n"
        "except RuntimeError as e:\n"
        "    print('refused:', e)\n"
    )
    # A compiler that always fails, and a fresh cache: the loop's build fails, so does the controller's.
    env = {**os.environ, "CC": "false", "RPRS_CACHE_DIR": str(tmp_path)}
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    out = r.stdout.splitlines()
    assert out[0] == "True 50" and out[1].startswith("refused: the C co-simulation loop is not available")
    said = [line for line in r.stderr.splitlines() if "Python loop" in line]
    assert len(said) == 1 and said[0].startswith("rprs: compiling rprs_mujoco_loop failed")


# ----------------------------------------------------------------------------- the robot's part of the model


@pytest.mark.parametrize("robot", ["rprs", "ups"])
def test_set_pose_with_rates_moves_the_closed_chain_as_the_pose_moves(robot):
    # Phi = robot.mujoco_rates is in MuJoCo's own dof order: the chain's constraints do not move, and
    # the platform's velocity is dmu's (linear in the world frame).
    from rprs.dynamics.robot import get

    rob = get(robot)
    geom = VP if robot == "rprs" else rob.designs["spec-check"]
    m, d = mp.load(geom)
    mu = rob.home(geom) + np.array([0.01, -0.02, 0.01, 0.05, -0.04, 0.03])
    dmu = np.array([0.02, 0.01, -0.03, 0.2, -0.1, 0.15])
    mp.set_pose(m, d, geom, mu, dmu)
    assert d.nefc and np.abs(d.efc_pos).max() < 1e-12
    assert np.abs(d.efc_vel).max() < 1e-12 * max(1.0, np.abs(d.qvel).max())
    free = m.jnt_dofadr[m.joint("platform").id]
    assert np.allclose(d.qvel[free : free + 3], dmu[:3], rtol=0, atol=1e-15)
    # The actuated joints, found by the robot's joint names, move at q_dot = J mu_dot.
    act = [m.jnt_dofadr[m.joint(j.name).id] for j in rob.joints]
    assert np.allclose(d.qvel[act], rob.jacobian(mu, geom) @ dmu, rtol=1e-12, atol=1e-15)


def test_the_exported_mjcf_says_what_it_changes_and_names_the_joints_as_the_robot():
    from rprs.dynamics.robot import get

    text = mp.export_mjcf(W3)
    assert "3-RPRS design r = 0.064 m" in text and "axial inertia" in text and "diag(0.2, 0.02, 0.03)" in text
    m = mp.compile_mjcf(text)
    assert [m.actuator(i).trnid[0] for i in range(m.nu)] == [m.joint(j.name).id for j in get("rprs").joints]
    ups = get("ups")
    text = mp.export_mjcf(ups.designs["spec-check"])
    assert "6-UPS Gough-Stewart platform design R_b = 0.25 m" in text and "triangle" not in text
    m = mp.compile_mjcf(text)
    assert [m.actuator(i).trnid[0] for i in range(m.nu)] == [m.joint(j.name).id for j in ups.joints]


def test_mujoco_reports_the_laws_command_and_carries_the_disturbance_through_the_actuators():
    from rprs.dynamics.equations import library_of

    r = simulate(path("polygon"), "pc", VP, plant="mujoco", duration=0.3, seed=5)
    n_mu, _, dist = Disturbances().draw(5, r.steps)
    je = library_of(VP, compiled=False).functions["joint_efforts"]
    assert r.mu is not None and r.tau is not None and r.rho is not None  # kept in memory
    mu_m = r.mu + n_mu
    law = np.array([np.asarray(je(m, t, VP.vector())).ravel() for m, t in zip(mu_m, r.tau)])
    carried = np.array([np.asarray(je(m, t + e, VP.vector())).ravel() for m, t, e in zip(mu_m, r.tau, dist)])
    scale = np.abs(law).max(axis=0)
    assert np.all(np.abs(r.rho - law).max(axis=0) <= 1e-9 * scale)
    assert np.any(np.abs(r.rho - carried).max(axis=0) > 1e-4 * scale)
