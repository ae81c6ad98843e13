"""rprs retime for the 6-UPS: the fastest timing of the shifted polygon within the leg force and speed bounds.

The design has the SPEC check design's radii, R_b = 0.25 m and R_p = 0.15 m, with L_min and the stroke
sized for the shifted polygon (``robot.sized_for_poses``) with 0.02 m of travel kept free at each end, and
is written as a design file with SPEC's limits (no reserve), as ``rprs optimize`` writes one. The retimed
trajectory is read back from its file, and its efforts (``rprs.dynamics.effort.efforts``) and leg speeds
(``robot.jacobian``) are taken along it independently of the TOPP coefficients.
"""

import contextlib
import io

import numpy as np
import pytest

from conftest import strict_json
from rprs.design import retime as rt
from rprs.dynamics.designfile import DesignFile
from rprs.dynamics.effort import TaskSamples, efforts
from rprs.dynamics.paths import Polygon, shifted
from rprs.dynamics.robot import get
from rprs.dynamics.trajectory import read_trajectory

UPS = get("ups")
POLYGON = shifted(Polygon(), 0.30)
TOL = rt.RTOL  # what a 1 ms sample may pass a bound by between toppra's grid points, at most
FORCE, SPEED = 20.0, 0.2  # N, m/s: 1.6 x the polygon's peak force in its own timing; a leg speed that binds too
GRID = 300


def run(*argv):
    """rprs in this process: (exit code, strict JSON)."""
    from rprs.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main([*map(str, argv), "--json"])
    return code, strict_json(out.getvalue())


@pytest.fixture(scope="module")
def design(tmp_path_factory):
    """The design file and its geometry: L_min and the stroke from the legs' lengths over the polygon, +-0.02 m."""
    poses = POLYGON(np.arange(0.0, POLYGON.duration + 0.005, 0.01))[0]
    X = UPS.sized_for_poses(np.array([[0.25, 0.15, 0.30, 0.20]]), poses, UPS.limits(stroke_reserve=0.02))
    geom = UPS.geometry(*X[0])
    path = tmp_path_factory.mktemp("ups-retime") / "ups-polygon.json"
    DesignFile(geom).save(path)
    return {"file": path, "geom": geom}


@pytest.fixture(scope="module")
def retimed(design):
    """The shifted polygon retimed by the CLI within FORCE and SPEED, written as a trajectory file."""
    out = design["file"].parent / "ups-polygon-fast.csv"
    argv = ["--path", "polygon", "--max-force", FORCE, "--max-joint-speed", SPEED, "--grid", GRID, "--out", out]
    code, res = run("retime", "--robot", "ups", "--design", design["file"], *argv)
    assert code == 0, res
    return {"out": out, "json": res, "traj": read_trajectory(out)}


def test_every_sample_of_the_retimed_polygon_meets_the_force_and_speed_bounds_and_both_bind(design, retimed):
    traj, geom = retimed["traj"], design["geom"]
    samples = TaskSamples.from_path(traj)  # the file's motion, at its own 1 ms samples
    rho = efforts(samples, geom, keep=True).series[0]
    qdot = np.einsum("nij,nj->ni", UPS.jacobian(samples.mu, geom), samples.dmu)
    force, speed = np.abs(rho).max(axis=0) / FORCE, np.abs(qdot).max(axis=0) / SPEED
    assert force.max() <= 1 + TOL and speed.max() <= 1 + TOL
    # The fastest timing, not merely a feasible one: each kind of bound is used to the full somewhere.
    assert force.max() >= 0.99 and speed.max() >= 0.99
    # The path retimed is the polygon's, shifted up: its first and last poses, at rest.
    assert np.allclose(samples.mu[[0, -1]], POLYGON(np.array([0.0, 100.0]))[0], atol=1e-9)
    assert np.abs(samples.dmu[[0, -1]]).max() < 1e-9
    res = retimed["json"]
    assert res["meets_bounds"] and res["robot"] == "ups" and res["joints"] == ["L1", "L2", "L3", "L4", "L5", "L6"]
    assert res["limits"] == {"max_force_N": FORCE, "max_prismatic_speed_m_s": SPEED}  # no torque: no revolute joint
    assert set(res["bounds"]) == {f"{k}_L{i}" for k in ("rho", "qdot") for i in range(1, 7)}
    assert res["duration_s"] == pytest.approx(traj.duration, abs=1e-9)
    assert res["original_duration_s"] == pytest.approx(100.0)  # the motion; the last 20 s hold still
    assert retimed["out"].with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_retimed_polygon_is_faster_than_its_best_uniform_time_scaling(design, retimed):
    # Played at a uniform speed k, the path's leg speeds are k |J mu'| and its efforts c + d k^2 (d the
    # dynamic part at k = 1): the fastest k within both bounds is a feasible timing; the optimum beats it.
    geom = design["geom"]
    samples = TaskSamples.from_path(POLYGON, Ts=0.01)
    zero = np.zeros_like(samples.mu)
    c = efforts(TaskSamples(samples.t, samples.mu, zero, zero), geom, keep=True).series[0]
    d = efforts(samples, geom, keep=True).series[0] - c
    room = np.where(d > 0, (FORCE - c) / np.where(d > 0, d, 1), (FORCE + c) / np.where(d < 0, -d, 1))
    v = np.abs(np.einsum("nij,nj->ni", UPS.jacobian(samples.mu, geom), samples.dmu)).max()
    k = min(np.sqrt(room.min()), SPEED / v)
    assert retimed["traj"].duration < 0.9 * 100.0 / k


def test_rprs_effort_takes_the_retimed_trajectory_file(design, retimed):
    code, res = run("effort", "--robot", "ups", "--design", design["file"], "--trajectory", retimed["out"])
    assert code == 0 and res["robot"] == "ups" and res["peak_torque_Nm"] is None
    assert res["samples"] == retimed["json"]["samples"]
    assert 0.99 * FORCE <= res["peak_force_N"] <= FORCE * (1 + TOL)


def test_the_coefficients_are_the_6ups_inverse_dynamics_along_the_path(design):
    # rho = a sdd + b sd^2 + c must equal the inverse dynamics at mu_dot = mu' sd, mu_ddot = mu' sdd + mu'' sd^2.
    geom = design["geom"]
    path = rt.GeometricPath.of_path(POLYGON)
    rng = np.random.default_rng(7)
    s = np.sort(rng.uniform(0.0, 1.0, 17))  # off the knots
    k = rt.coefficients(path, s, geom, rt.ActuatorLimits(max_force=FORCE, max_prismatic_speed=SPEED))
    sd, sdd = rng.uniform(0.1, 2.0, len(s)), rng.uniform(-3.0, 3.0, len(s))
    mu, d1, d2 = path.derivatives(s)
    samples = TaskSamples(s, mu, d1 * sd[:, None], d1 * sdd[:, None] + d2 * (sd * sd)[:, None])
    direct = efforts(samples, geom, keep=True).series[0]
    ours = k.a[:, 0] * sdd[:, None] + k.b[:, 0] * (sd * sd)[:, None] + k.c[:, 0]
    # The coefficients are taken 1e-9 to each side of s: the difference that makes is of that order.
    assert np.abs(ours - direct).max() <= 1e-6 * np.abs(direct).max()
    # The speed bound on sd^2: the fastest leg at sd = sqrt(xmax) moves at SPEED (the coefficients' own side).
    fastest = np.abs(np.einsum("nij,nj->ni", UPS.jacobian(mu, geom), d1)).max(axis=1) * np.sqrt(k.xmax)
    assert fastest == pytest.approx(np.full(len(s), SPEED), rel=1e-6)


def test_the_bounds_must_fit_the_robots_joints():
    with pytest.raises(ValueError, match="max_torque bounds revolute joints; the 6-UPS"):
        rt.ActuatorLimits(6.0, FORCE).of(UPS)
    with pytest.raises(ValueError, match="max_rotary_speed bounds revolute joints; the 6-UPS"):
        rt.ActuatorLimits(None, FORCE, 1.0, SPEED).of(UPS)
    with pytest.raises(ValueError, match=r"the 3-RPRS has revolute joints \(theta1, theta2, theta3\); give max_torque"):
        rt.ActuatorLimits(max_force=FORCE).of(get("rprs"))
    with pytest.raises(ValueError, match="a speed bound for each kind of joint of the 3-RPRS"):
        rt.ActuatorLimits(6.0, FORCE, max_prismatic_speed=SPEED).of(get("rprs"))
    with pytest.raises(ValueError, match="give an effort bound"):
        rt.ActuatorLimits()
    b = rt.ActuatorLimits(max_force=FORCE, max_prismatic_speed=SPEED).of(UPS)
    assert b.names()[0] == "rho_L1" and b.names()[-1] == "qdot_L6" and b.units() == ["N"] * 6 + ["m/s"] * 6
    assert b.bounds().tolist() == [FORCE] * 6 + [SPEED] * 6


def test_the_reach_limits_and_inertias_must_be_the_robots(design):
    path = rt.GeometricPath.of_path(POLYGON)
    limits = rt.ActuatorLimits(max_force=FORCE)
    with pytest.raises(
        ValueError, match="reach: the 6-UPS Gough-Stewart platform's design takes its own StewartLimits"
    ):
        rt.retime(path, design["geom"], limits, reach=get("rprs").limits(), grid=10)
    with pytest.raises(ValueError, match="inertia: .* takes its own StewartInertia"):
        rt.retime(path, design["geom"], limits, inertia=get("rprs").inertia(), grid=10)


def test_gravity_beyond_the_force_bound_exits_1_naming_the_leg(design, tmp_path):
    out = tmp_path / "fast.csv"
    argv = ["--path", "polygon", "--max-force", 5, "--grid", 10, "--out", out]
    code, res = run("retime", "--design", design["file"], *argv)  # the design file names its robot
    assert code == 1 and "gravity alone" in res["error"] and "--max-force" in res["error"]
    assert res["joint"].startswith("L") and res["need"] > 5 and res["limits"] == {"max_force_N": 5.0}
    assert not out.exists()


def test_a_design_that_cannot_reach_the_path_exits_1_naming_the_limit():
    # SPEC's check design: its legs are at most 0.50 m long; the shifted polygon needs about 0.51 m.
    code, res = run("retime", "--robot", "ups", "--path", "polygon", "--max-force", FORCE, "--grid", 10)
    assert code == 1 and "travel" in res["error"] and res["violations"][0]["limit"] == "travel"


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--max-torque", 6, "--max-force", FORCE], "--max-torque bounds revolute joints; the 6-UPS"),
        (["--max-force", FORCE, "--max-joint-speed", 1.0, SPEED], "--max-joint-speed takes 1 value(s) for the 6-UPS"),
        ([], "--max-force"),
    ],
)
def test_bad_bounds_for_the_6ups_exit_2(argv, needle):
    code, res = run("retime", "--robot", "ups", "--path", "polygon", *argv)
    assert code == 2 and needle in res["error"]
