"""rprs retime: the fastest timing of a path within the joint effort bounds, checked in closed loop.

The retimed trajectory is read back from its file and its efforts taken by rprs.dynamics.effort along it,
independently of the TOPP coefficients; then PC follows it on both plants.
"""

import contextlib
import io

import numpy as np
import pytest

from conftest import VP, W3, strict_json
from rprs.design import retime as rt
from rprs.dynamics.effort import TaskSamples, efforts
from rprs.dynamics.paths import Polygon
from rprs.dynamics.trajectory import read_trajectory

# Between toppra's grid points the 1 ms samples may pass a bound by this much at most (the grid is
# refined until they do not): the tolerance every test below states.
TOL = rt.RTOL
GRID = "300"


def run(*argv):
    """rprs in this process: (exit code, strict JSON)."""
    from rprs.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main([*map(str, argv), "--json"])
    return code, strict_json(out.getvalue())


@pytest.fixture(scope="module")
def polygon(tmp_path_factory):
    """The polygon on vp retimed with bounds above its original peaks (from rprs effort)."""
    code, orig = run("effort", "--path", "polygon", "--design", "vp")
    assert code == 0
    torque, force = 1.35 * orig["peak_torque_Nm"], 1.2 * orig["peak_force_N"]
    out = tmp_path_factory.mktemp("retime") / "polygon-fast.csv"
    code, res = run(
        "retime", "--path", "polygon", "--design", "vp", "--max-torque", torque, "--max-force", force,
        "--grid", GRID, "--out", out,
    )  # fmt: skip
    assert code == 0, res
    bounds = np.r_[[torque] * 3, [force] * 3]
    return {"out": out, "json": res, "bounds": bounds, "original": orig, "traj": read_trajectory(out)}


def test_the_retimed_polygon_meets_the_bounds_on_every_sample_and_one_is_active(polygon):
    traj, bounds = polygon["traj"], polygon["bounds"]
    rho = efforts(TaskSamples.from_path(traj), VP, keep=True).series[0]  # independently, along the file's motion
    use = np.abs(rho) / bounds
    assert use.max() <= 1 + TOL
    assert use.max(axis=0).max() >= 0.99  # at least one bound is active (within 1 %)
    # The bounds are above the original peaks: the motors had room, so the motion is much faster.
    res = polygon["json"]
    assert res["original_duration_s"] == pytest.approx(100.0)  # the motion; the last 20 s hold still
    assert traj.duration == pytest.approx(res["duration_s"], abs=1e-9) and traj.duration < 100.0
    assert res["original_peak_rho"] == pytest.approx(polygon["original"]["peak_rho"], rel=1e-9)
    assert res["meets_bounds"] and set(res["active_share"]) & {"rho_th1", "rho_th2", "rho_th3"}
    assert polygon["out"].with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_retimed_polygon_is_faster_than_its_best_uniform_time_scaling(polygon):
    # Played at a uniform speed k, a path's efforts are c + d k^2 (d: the dynamic part at k = 1). The
    # fastest uniform k meets |c + d k^2| <= bound everywhere; the time-optimal timing must beat it.
    samples = TaskSamples.from_path(Polygon(duration=100.0), Ts=0.01)  # every 10 ms: the uniform bound, near enough
    zero = np.zeros_like(samples.mu)
    c = efforts(TaskSamples(samples.t, samples.mu, zero, zero), VP, keep=True).series[0]
    d = efforts(samples, VP, keep=True).series[0] - c
    B = polygon["bounds"]
    room = np.where(d > 0, (B - c) / np.where(d > 0, d, 1), (B + c) / np.where(d < 0, -d, 1))
    uniform = 100.0 / np.sqrt(room.min())
    assert polygon["traj"].duration < 0.9 * uniform


def test_retiming_the_retimed_trajectory_finds_no_faster_timing(polygon):
    # The file's own timing is already the fastest: retiming it gives it back, to the interpolation between
    # its 1 ms samples (the corners, where the path stops, are rounded off there: under 1 % of the time).
    B = polygon["bounds"]
    again = rt.retime(
        rt.GeometricPath.of_path(polygon["traj"]),
        VP,
        rt.ActuatorLimits(B[0], B[3]),
        grid=int(GRID),
        original_peaks=False,
    )
    assert again.duration == pytest.approx(polygon["traj"].duration, rel=0.01)
    # The motion's own span is found sample by sample: the file's last sample, a fraction of a period after
    # the one before it and all but at rest, may not count as motion.
    assert again.original_duration == pytest.approx(polygon["traj"].duration, abs=rt.TS)


@pytest.mark.parametrize("plant", ["casadi", "mujoco"])
def test_pc_follows_the_retimed_polygon_on_both_plants(polygon, plant):
    from rprs.control import simulate

    res = simulate(polygon["traj"], "pc", VP, plant=plant)  # SPEC's defaults: noise, friction, a 0.9 estimate
    assert res.stop is None and res.kappa_rms_mm is not None and res.kappa_rms_mm < 10.0
    assert res.rho is not None
    # The timing uses all of the motors, so the feedback's share (the 0.9 estimate, the friction the law does
    # not know) takes the closed loop's peaks above the bounds, by a bounded amount.
    peak = np.abs(res.rho).max(axis=0)
    B = polygon["bounds"]
    assert 0.95 <= (peak[:3] / B[:3]).max() <= 1.5
    assert (peak[3:] / B[3:]).max() <= 1.5


def test_the_coefficients_are_the_inverse_dynamics_along_the_path():
    # rho = a sdd + b sd^2 + c must equal the inverse dynamics at mu_dot = mu' sd, mu_ddot = mu' sdd + mu'' sd^2.
    path = rt.GeometricPath.of_path(Polygon())
    rng = np.random.default_rng(4)
    s = np.sort(rng.uniform(0.0, 1.0, 23))  # off the knots (there the sides differ: the next test)
    k = rt.coefficients(path, s, VP, rt.ActuatorLimits(10.0, 100.0))
    sd, sdd = rng.uniform(0.1, 2.0, len(s)), rng.uniform(-3.0, 3.0, len(s))
    mu, d1, d2 = path.derivatives(s)
    samples = TaskSamples(s, mu, d1 * sd[:, None], d1 * sdd[:, None] + d2 * (sd * sd)[:, None])
    direct = efforts(samples, VP, keep=True).series[0]
    ours = k.a[:, 0] * sdd[:, None] + k.b[:, 0] * (sd * sd)[:, None] + k.c[:, 0]
    # The coefficients are taken 1e-9 to each side of s: the difference that makes is of that order.
    assert np.abs(ours - direct).max() <= 1e-6 * np.abs(direct).max()


def test_the_coefficients_take_both_sides_of_a_knot_where_the_acceleration_jumps():
    # At t = 25 s the polygon's y blend ends (y'' = -2 a2) and its x blend starts (x'' = +2 a2).
    path = rt.GeometricPath.of_path(Polygon())
    k = rt.coefficients(path, np.array([0.25]), VP, rt.ActuatorLimits(10.0, 100.0))
    left, right = (rt.coefficients(path, np.array([x]), VP, rt.ActuatorLimits(10.0, 100.0)) for x in (0.2499, 0.2501))
    assert np.allclose(k.b[0, 0], left.b[0, 0], rtol=2e-2) and np.allclose(k.b[0, 1], right.b[0, 1], rtol=2e-2)
    assert not np.allclose(k.b[0, 0], k.b[0, 1], rtol=0.1)


def test_joint_speed_bounds_are_met_and_make_the_motion_slower():
    path = rt.GeometricPath.of_path(Polygon())
    fast = rt.retime(path, VP, rt.ActuatorLimits(6.0, 80.0), grid=200, original_peaks=False)
    vmax = 0.5 * fast.peak_qdot[:3].max()  # rad/s: half the speed the effort-bound timing reaches
    slow = rt.retime(path, VP, rt.ActuatorLimits(6.0, 80.0, vmax, 1.0), grid=200, original_peaks=False)
    assert np.abs(slow.qdot[:, :3]).max() <= vmax * (1 + TOL)
    assert np.abs(slow.qdot[:, :3]).max() >= 0.99 * vmax and slow.duration > fast.duration
    assert any(n.startswith("qdot_") for n in slow.active_share())


def test_a_pose_list_is_visited_in_order_and_has_no_original_timing(tmp_path):
    poses = Polygon()(np.linspace(0.0, 100.0, 9))[0]
    f = tmp_path / "poses.csv"
    rows = [f"{x},{y},{z},{np.degrees(a)},{np.degrees(b)},{np.degrees(g)}" for x, y, z, a, b, g in poses]
    f.write_text("X,Y,Z,ALPHA,BETA,GAMMA\n" + "\n".join(rows) + "\n")
    code, res = run("retime", "--poses", f, "--design", "vp", "--max-torque", 6, "--max-force", 80, "--grid", 200)
    assert code == 0 and res["original_duration_s"] is None and "no timing" in res["original_duration_s_null_reason"]
    assert res["speedup"] is None and max(res["peak_over_bound"].values()) <= 1 + TOL


def test_gravity_beyond_a_bound_exits_1_and_replaces_no_result(tmp_path):
    out = tmp_path / "fast.csv"
    out.write_text("an earlier result\n")
    code, res = run("retime", "--path", "polygon", "--design", "vp", "--max-torque", 6, "--max-force", 50, "--out", out)
    assert code == 1 and res["ok"] is False and res["joint"].startswith("d") and res["need"] > 50
    assert "gravity alone" in res["error"] and "--max-force" in res["error"]
    assert out.read_text() == "an earlier result\n" and not (tmp_path / "fast.png").exists()


def test_an_unreachable_path_exits_1_naming_the_limit():
    # The polygon crosses the forward singularity on paper-W3 (SPEC section 6).
    code, res = run("retime", "--path", "polygon", "--design", "paper-W3", "--max-torque", 6, "--max-force", 80)
    assert code == 1 and "singularity" in res["error"] and res["violations"]
    assert W3.r < VP.r  # vp is paper-W3 with a wider platform: the same path on it is reachable (above)


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--path", "polygon", "--max-torque", 6, "--max-force", 80, "--grid", 5], "--grid 5"),
        (["--path", "polygon", "--omega", 2, "--max-torque", 6, "--max-force", 80], "--omega"),
        (["--path", "polygon", "--max-torque", 6], "--max-force"),
        (["--path", "polygon", "--max-torque", 6, "--max-force", 80, "--max-joint-speed", 1, -2], "--max-joint-speed"),
        (["--path", "polygon", "--max-torque", 6, "--max-force", 80, "--max-joint-speed", 1], "takes 2 value(s)"),
        (["--poses", "{timed}", "--max-torque", 6, "--max-force", 80], "time column T"),
        (["--poses", "{repeated}", "--max-torque", 6, "--max-force", 80], "pose 2 repeats pose 1"),
        (["--trajectory", "{missing}", "--max-torque", 6, "--max-force", 80], "no such file"),
    ],
)
def test_bad_input_exits_2_naming_the_flag_or_row(tmp_path, argv, needle):
    files = {"timed": tmp_path / "timed.csv", "repeated": tmp_path / "rep.csv", "missing": tmp_path / "none.csv"}
    files["timed"].write_text("T,X,Y,Z,ALPHA,BETA,GAMMA\n0,0,0,0.15,0,0,0\n1,0.01,0,0.15,0,0,0\n")
    files["repeated"].write_text("X,Y,Z,ALPHA,BETA,GAMMA\n0,0,0.15,0,0,0\n0,0,0.15,0,0,0\n0.01,0,0.15,0,0,0\n")
    argv = [str(a).format(**files) for a in argv]
    code, res = run("retime", "--design", "vp", *argv)
    assert code == 2 and needle in res["error"]


def test_a_trajectory_that_holds_still_midway_is_retimed_through_the_hold():
    # Between t = 1 and 2 s the pose holds: nothing bounds the path speed there (toppra once found the
    # instance uncontrollable); the hold is no motion, so the retimed trajectory passes it at once.
    from rprs.dynamics.trajectory import Trajectory

    a = np.array([0.0, 0.0, 0.15, 0.0, 0.0, 0.0])
    b, c = a + [0.03, 0, 0, 0, 0, 0], a + [0.03, 0.03, 0.02, 0.1, 0, 0]
    mu = np.array([a, b, b, c])
    traj = Trajectory.from_samples([0.0, 1.0, 2.0, 3.0], mu, np.zeros_like(mu), np.zeros_like(mu))
    res = rt.retime(rt.GeometricPath.of_path(traj), VP, rt.ActuatorLimits(8.0, 90.0), grid=100, original_peaks=False)
    still = (res.s > 1 / 3 + 1e-3) & (res.s < 2 / 3 - 1e-3)
    assert res.duration < 3.0 - 0.9 and still.sum() <= 1  # at most one 1 ms sample inside the hold
    assert res.utilisation().max() <= 1.0 and res.utilisation().max() >= 0.99


def test_a_path_too_short_for_the_motors_is_held_to_20_ms():
    # A 1 um move: the efforts bound neither the path speed nor its acceleration (toppra once failed there);
    # toppra's own scale then holds them, bang-bang in 2 sqrt(1 / SDD_MAX) = 20 ms.
    poses = np.array([[0.0, 0.0, 0.15, 0.0, 0.0, 0.0], [1e-6, 0.0, 0.15, 0.0, 0.0, 0.0]])
    res = rt.retime(rt.GeometricPath.of_poses(poses), VP, rt.ActuatorLimits(100.0, 1000.0), grid=50)
    assert res.duration == pytest.approx(2 / np.sqrt(rt.SDD_MAX), rel=1e-3) and res.active_share() == {}


F8_DESIGN = {  # a design certified for the figure eight with an elevation margin of 1e-12 rad: no room between samples
    "format": "rprs-design/1",
    "geometry": {
        "r": 0.04512216831344579,
        "l": 0.21985283425549504,
        "d_max": 0.26487180690188106,
        "delta": 0.0,
        "psi": [0.0, 2.0943951023931953, 4.1887902047863905],
        "R": None,
    },
    "limits": {"phi_min": 0.08726646259971647, "phi_max": 1.3089969389957472, "rho_min": 0.005, "s_min": 0.05,
               "stroke_reserve": 0.01},
}  # fmt: skip


def test_a_written_trajectory_that_leaves_the_reach_limits_between_samples_exits_1_and_replaces_nothing(tmp_path):
    import json
    from pathlib import Path

    design, out = tmp_path / "f8.json", tmp_path / "r.csv"
    design.write_text(json.dumps(F8_DESIGN))
    out.write_text("an earlier result\n")
    f8 = Path(__file__).parents[1] / "docs" / "examples" / "figure_eight.csv"
    argv = ["retime", "--trajectory", f8, "--design", design, "--max-torque", 1e4, "--max-force", 1e4, "--out", out]
    code, res = run(*argv)
    assert code == 1 and "elevation" in res["error"] and res["reach"]["broken"] == ["elevation"]
    assert out.read_text() == "an earlier result\n" and res["out"] is None
    assert res["incomplete_out"] == str(tmp_path / "r.incomplete.csv") and (tmp_path / "r.incomplete.csv").exists()
    assert not (tmp_path / "r.png").exists()
    # What --out would have been does fail rprs reach, as the run said.
    code, reach = run("reach", "--trajectory", tmp_path / "r.incomplete.csv", "--design", design)
    assert code == 1 and reach["broken"] == ["elevation"]


def test_gravity_is_judged_against_the_given_bound_not_the_solving_margin(tmp_path):
    # Gravity needs 1.002 x less than the bound: within it, but not within the 0.5 % solving margin.
    poses = np.array([[0.0, 0.0, 0.15, 0.0, 0.0, 0.0], [1e-4, 0.0, 0.15, 0.0, 0.0, 0.0]])
    k = rt.coefficients(rt.GeometricPath.of_poses(poses), np.linspace(0.0, 1.0, 50), VP, rt.ActuatorLimits(1.0, 1.0))
    need = float(np.abs(k.c[..., 3:]).max())
    f = tmp_path / "poses.csv"
    f.write_text("X,Y,Z,ALPHA,BETA,GAMMA\n0,0,0.15,0,0,0\n0.0001,0,0.15,0,0,0\n")
    code, res = run(
        "retime", "--poses", f, "--design", "vp", "--max-torque", 1, "--max-force", 1.002 * need, "--grid", 50
    )
    assert code == 0 and res["meets_bounds"] and max(res["peak_over_bound"].values()) <= 1.0
    below = round(0.999 * need, 4)
    code, res = run("retime", "--poses", f, "--design", "vp", "--max-torque", 1, "--max-force", below, "--grid", 50)
    assert code == 1 and "gravity alone" in res["error"] and f"the bound {below:g} N" in res["error"]
    assert res["bound"] == below


def test_a_timing_too_slow_to_write_exits_1_naming_the_speed_bound():
    argv = ["--max-torque", 6, "--max-force", 80, "--grid", 100, "--max-joint-speed", 1e-12, 1e-12]
    code, res = run("retime", "--path", "polygon", "--design", "vp", *argv)
    assert code == 1 and "--max-joint-speed" in res["error"] and "samples" in res["error"]


def test_huge_speed_bounds_warn_of_nothing():
    import warnings

    path = rt.GeometricPath.of_path(Polygon())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = rt.retime(path, VP, rt.ActuatorLimits(6.0, 80.0, 1e300, 1e300), grid=100, original_peaks=False)
    assert res.utilisation().max() <= 1.0


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--grid", 0], "10 to 100000"),
        (["--grid", 9], "10 to 100000"),
        (["--grid", 100001], "10 to 100000"),
        (["--out", ""], "--out is empty"),
        (["--plot", ""], "--plot is empty"),
        (["--plot", "{dir}/fig.jpg"], "--plot"),
        (["--out", "{dir}/same.csv", "--plot", "{dir}/same.csv"], "are the same file"),
    ],
)
def test_bad_output_arguments_exit_2_before_the_run(tmp_path, argv, needle):
    argv = [str(a).format(dir=tmp_path) for a in argv]
    code, res = run("retime", "--path", "polygon", "--design", "vp", "--max-torque", 6, "--max-force", 80, *argv)
    assert code == 2 and needle in res["error"]
    assert not list(tmp_path.iterdir())


def test_a_parquet_out_without_pyarrow_exits_2_before_the_run(tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow raises ImportError
    out = tmp_path / "r.parquet"
    code, res = run("retime", "--path", "polygon", "--design", "vp", "--max-torque", 6, "--max-force", 80, "--out", out)
    assert code == 2 and "pyarrow" in res["error"] and f"--out {out}" in res["error"]
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("suffix, magic", [("svg", b"<?xml"), ("pdf", b"%PDF"), ("png", b"\x89PNG")])
def test_the_figure_is_written_in_the_format_its_suffix_names(tmp_path, suffix, magic):
    fig = tmp_path / f"fig.{suffix}"
    argv = ["--max-torque", 6, "--max-force", 80, "--grid", 100, "--plot", fig]
    code, res = run("retime", "--path", "polygon", "--design", "vp", *argv)
    assert code == 0 and res["plot"] == str(fig) and fig.read_bytes().startswith(magic)
