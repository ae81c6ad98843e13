"""The rprs command line, run as a user would: answers, strict JSON everywhere, exit codes, bad input."""

import os
import stat
import subprocess
import sys

import numpy as np
import pytest

from conftest import errors, rprs, strict_json
from rprs.cli import ALIASES, COMMANDS

POSE = ["--pose", "0.05", "0", "0.2", "0", "0", "0"]
JOINTS = ["--joints", "0", "72.00823", "-72.00823", "0.5874934", "0.5317686", "0.5317686"]


def test_ik_json_prints_q():
    r = rprs("ik", *POSE, "--design", "paper-W3", "--json")
    assert r.returncode == 0
    out = strict_json(r.stdout)
    assert out["reachable"] and out["q"][3] == pytest.approx(0.5874934, abs=1e-7)


def test_ik_unreachable_exits_1_with_one_line():
    r = rprs("ik", "--pose", "-0.0625", "0", "0.2", "0", "0", "0")
    assert r.returncode == 1
    assert len(errors(r)) == 1 and "leg 1" in r.stderr and "axis clearance" in r.stderr


def test_negative_numbers_in_e_notation_are_numbers():
    a = strict_json(rprs("ik", "--pose", "-5e-2", "0", "0.2", "0", "0", "-1E0", "--json").stdout)
    b = strict_json(rprs("ik", "--pose", "-0.05", "0", "0.2", "0", "0", "-1", "--json").stdout)
    assert a["q"] == b["q"]


def test_reach_w3_names_every_broken_limit():
    r = rprs("reach", "--workspace", "W3", "--design", "paper-W3", "--json")
    assert r.returncode == 1
    out = strict_json(r.stdout)
    assert out["feasible"] is False and out["broken"] == ["clearance", "singularity"]


def test_reach_shows_a_margin_at_a_pole_of_s_as_its_bound():
    """On W3, paper-W3's leg 1 joint crosses the base axis, where s changes sign through infinity: the least s
    found is only how near the scan came (its digits change with the libraries). The text shows the bound; the
    JSON keeps the number found, finite, and its pose."""
    from rprs.cli.kinematics import POLE_MARGIN

    r = rprs("reach", "--workspace", "W3", "--design", "paper-W3")
    assert r.returncode == 1
    (line,) = [x for x in r.stdout.splitlines() if x.lstrip().startswith("singularity")]
    assert line.split() == [
        *"singularity worst margin < -1000 near a pole of s, where det J is unbounded".split(),
        *"(--json has the pose found) BROKEN (sampled)".split(),
    ]
    out = strict_json(rprs("reach", "--workspace", "W3", "--design", "paper-W3", "--json").stdout)
    worst = out["worst"]["singularity"]
    assert POLE_MARGIN == -1000 and worst["margin"] < POLE_MARGIN and len(worst["pose"]) == 6

    # A least s that is a true minimum is shown as it is, with where and when (the circle passes 5.5 mm from
    # the axis on paper-W3).
    r = rprs("reach", "--path", "circle", "--design", "paper-W3")
    (line,) = [x for x in r.stdout.splitlines() if x.lstrip().startswith("singularity")]
    assert line.split()[:10] == "singularity worst margin -41.52 at t = 48.015 s P".split()


def test_reach_along_a_path_gives_the_time_of_each_worst_margin():
    r = rprs("reach", "--path", "circle", "--design", "paper-W3", "--json")
    assert r.returncode == 1
    out = strict_json(r.stdout)
    assert len(out["crossings"]) == 7 and out["crossings"][0] == pytest.approx(4.39, abs=0.01)
    assert 0 <= out["worst"]["singularity"]["time"] <= 100
    r = rprs("reach", "--path", "polygon", "--design", "vp")
    assert r.returncode == 0 and "t =" in r.stdout


def test_fk_round_trip_in_degrees_and_every_mode():
    out = strict_json(rprs("fk", *JOINTS, "--json").stdout)
    assert out["mode"]["working"] and out["pose"][0] == pytest.approx(0.05, abs=1e-6)
    r = rprs("fk", *JOINTS, "--all", "--json")
    sols = strict_json(r.stdout)["solutions"]
    assert r.returncode == 0 and sum(s["mode"]["working"] for s in sols) == 1 and len(sols) >= 4


@pytest.mark.parametrize(
    "args, says",
    [
        (("ik", "--pose", "0", "0", "nan", "0", "0", "0"), "not a finite number"),
        (("ik", "--pose", "0", "0", "0.2", "0", "0", "0", "--l", "-0.5"), "must be positive"),
        (("ik", "--pose", "0", "0", "0.2", "0", "0", "0", "--d-max", "1e308"), "at most 10 m"),
        (("reach", "--box", "0.1", "-0.1", "0", "0.1", "0.05", "0.2"), "swap them"),
        (("ik", "--pose", "0", "0"), "expected 6 arguments"),
        (("model", *POSE, "--payload", "-1"), "must not be negative"),
        (("optimize", "--workspace", "W1", "--pop", "2"), "--pop needs at least 4"),
        (("optimize", "--workspace", "W1", "--seed", str(2**32)), "--seed"),
        (("optimize", "--workspace", "W1", "--seed", "x"), "--seed"),
        (("optimize", "--workspace", "W1", "--method", "de", "--workers", "2"), "no effect with --method de"),
        (("optimize", "--workspace", "W1", "--orientations", "o.txt", "--yaw", "5"), "--yaw has no effect"),
        (("optimize", "--workspace", "W1", "--d-max-bound", "1e308"), "beyond any physical design"),
        (("optimize", "--path", "polygon", "--omega", "0.2"), "shapes the circle only"),
        (("simulate", "--path", "polygon", "--controller", "pc", "--orientation-scale", "0.5"), "shapes the circle"),
        (("simulate", "--path", "circle", "--controller", "pc", "--duration", "1e-4"), "shorter than one control"),
        (("simulate", "--path", "circle", "--controller", "pc", "--duration", "1e308"), "at most 1e10"),
        (("simulate", "--path", "circle", "--controller", "pc", "--duration", "1e6"), "give --out DIR"),
        (("simulate", "--path", "circle", "--controller", "pc", "--out", "/proc/x"), "cannot write"),
        (("simulate", "--path", "circle", "--controller", "pc", "--out", ""), "empty string"),
        (("optimize", "--workspace", "W1", "--scheduler", "udp://nowhere"), "tcp://HOST:PORT"),
        (("effort", "--path", "polygon", "--omega", "0.3"), "shapes the circle"),
        (("simulate", "--path", "polygon", "--controller", "pc", "--payload", "1001"), "largest payload, 1000 kg"),
        (("model", *POSE, "--payload", "1e308"), "largest payload"),
        (("effort", "--path", "polygon", "--design", "vp", "--payload", "1e308"), "largest payload"),
        (("simulate", "--path", "polygon", "--controller", "pc", "--estimate-scale", "1e308"), "largest estimate"),
        (("export-controller", "--controller", "pc", "--out", "c", "--estimate-scale", "11"), "largest estimate"),
        (("export", "--out", "/proc/x.xml"), "cannot write"),
    ],
)
def test_bad_input_exits_2_with_what_to_change(args, says, tmp_path):
    (tmp_path / "o.txt").write_text("0 0 0\n")
    r = rprs(*args, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert says in r.stderr and "Traceback" not in r.stderr
    assert len(errors(r)) == 1, r.stderr
    assert not (tmp_path / "c").exists()  # refused before anything was written


@pytest.mark.parametrize(
    "args, code",
    [
        (("ik", "--pose", "0", "0"), 2),
        (("export", "--out", "/proc/x.xml"), 2),
        (("simulate", "--path", "polygon", "--controller", "pc", "--payload", "-1"), 2),
        (("optimize",), 2),
    ],
)
def test_usage_errors_with_json_print_a_strict_json_error(args, code):
    r = rprs(*args, "--json")
    assert r.returncode == code
    out = strict_json(r.stdout)
    assert out["ok"] is False and out["exit"] == code and out["error"] == errors(r)[0]


def test_out_that_is_an_existing_file_is_refused_before_the_run(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    r = rprs("simulate", "--path", "circle", "--controller", "pc", "--out", f)
    assert r.returncode == 2 and "not a folder" in r.stderr and "steps" not in r.stdout


def test_every_command_has_help():
    assert set(COMMANDS) >= {"ik", "fk", "reach", "model", "effort", "optimize", "simulate", "export"}
    for cmd in (*COMMANDS, *ALIASES):
        r = rprs(cmd, "--help")
        assert r.returncode == 0 and "--json" in r.stdout and "--debug" in r.stdout, cmd
        assert "``" not in r.stdout, f"rprs {cmd} --help shows reST markup"  # the docstrings' ``x``, as plain x
    r = rprs("--help")
    assert r.returncode == 0 and "``" not in r.stdout and "<key>_null_reason" in r.stdout
    r = rprs("--version")
    from importlib.metadata import version

    assert r.returncode == 0 and r.stdout.strip() == f"rprs {version('rprs')}"


def test_optimise_is_optimize():
    r = rprs("--help")
    assert "optimize (optimise)" in r.stdout  # the alias is shown
    a = strict_json(rprs("optimise", "--workspace", "W1", "--quiet", "--json").stdout)
    b = strict_json(rprs("optimize", "--workspace", "W1", "--quiet", "--json").stdout)
    assert a["feasible"] and [a[k] for k in ("r", "l", "d_max")] == [b[k] for k in ("r", "l", "d_max")]
    r = rprs("optimise", "--workspace", "W1", "--pop", "2")
    assert r.returncode == 2 and errors(r)[0].startswith("rprs optimize: error: ")  # named as the command


def test_model_json_keys_and_static_efforts():
    r = rprs("model", *POSE, "--json")
    assert r.returncode == 0
    out = strict_json(r.stdout)
    assert set(out) == {"q", "J", "M", "g", "C", "C_mudot", "rho_static", "platform_inertia"}
    assert out["g"][2] == pytest.approx(19.1295, abs=1e-9)
    r = rprs("model", "--pose", "0.064", "0", "0.2", "0", "0", "0")
    assert r.returncode == 1 and "forward singularity" in r.stderr


@pytest.mark.parametrize(
    "args",
    [
        ("ik", "--pose", "0", "0", "0.6", "0", "0", "0"),  # no link reaches: every leg undefined
        ("ik", "--pose", "-0.064", "0", "0.2", "0", "0", "0"),  # a joint on the axis
        ("ik", "--pose", "0", "0", "0.2", "0", "0", "0", "--r", "0.001"),
        ("reach", "--box", "-0.3", "0.3", "-0.3", "0.3", "0.6", "0.7"),  # beyond the links' reach
        ("reach", "--path", "circle", "--design", "paper-W3"),
        ("fk", "--joints", "0", "120", "-120", "0.88", "0.88", "0.88"),
        ("model", "--pose", "0", "0", "0.6", "0", "0", "0"),
        ("effort", "--path", "circle", "--design", "paper-W3"),
        ("simulate", "--path", "circle", "--controller", "pc", "--duration", "0.001"),
        ("simulate", "--path", "polygon", "--controller", "ctc", "--r", "0.02", "--duration", "2"),
        ("optimize", "--workspace", "W3", "--quiet"),
        (
            "optimize",
            "--box",
            "-0.01",
            "0.01",
            "-0.01",
            "0.01",
            "0.01",
            "0.5",
            "--quiet",
            "--pop",
            "8",
            "--generations",
            "10",
        ),
        ("reach", "--poses", "POSES"),
    ],
)
def test_failure_paths_print_strict_json_with_reasons(args, tmp_path):
    poses = tmp_path / "poses.csv"
    poses.write_text("X,Y,Z,ALPHA,BETA,GAMMA\n0,0,0.2,0,0,0\n0,0,0.6,0,0,0\n-0.064,0,0.2,0,0,0\n")
    r = rprs(*[poses if a == "POSES" else a for a in args], "--json")
    assert r.returncode in (0, 1), r.stderr
    out = strict_json(r.stdout)  # raises on NaN or Infinity
    for key, value in out.items():
        if value is None and not key.endswith("_reason"):
            assert f"{key}_null_reason" in out, key


def test_effort_on_untimed_poses_has_no_times_and_says_why(tmp_path):
    poses = tmp_path / "poses.csv"
    poses.write_text("X,Y,Z,ALPHA,BETA,GAMMA\n0,0,0.2,0,0,0\n0.01,0,0.22,0,0,0\n")
    out = strict_json(rprs("effort", "--poses", poses, "--design", "vp", "--json").stdout)
    assert out["peak_time"] is None and out["sample_period_s"] is None
    assert "no time" in out["peak_time_null_reason"] and out["samples"] == 2


def test_ik_at_an_undefined_pose_gives_null_and_why():
    out = strict_json(rprs("ik", "--pose", "-0.064", "0", "0.2", "0", "0", "0", "--json").stdout)
    assert out["s"] is None and "axis" in out["s_null_reason"]
    assert out["defined"] == [False, True, True]


def test_the_papers_platform_inertia_is_stated_by_model_not_warned_on_every_run():
    # Table 2's diag(0.2, 0.02, 0.03) is no rigid body's: rprs model says so for the design it shows ...
    r = rprs("model", *POSE)
    assert r.returncode == 0 and r.stderr == ""
    assert "platform inertia: diag(0.2, 0.02, 0.03) kg m^2" in r.stdout and "triangle inequality" in r.stdout
    out = strict_json(rprs("model", *POSE, "--json").stdout)["platform_inertia"]
    assert (
        out["diag_kg_m2"] == [0.2, 0.02, 0.03] and out["rigid_body"] is False and "(0.2 > 0.02 + 0.03)" in out["note"]
    )
    ups = strict_json(rprs("model", "--robot", "ups", "--pose", "0", "0", "0.35", "0", "0", "0", "--json").stdout)
    assert ups["platform_inertia"]["rigid_body"] is True
    # ... and the runs on it, on both plants, do not warn about it.
    for plant in ("casadi", "mujoco"):
        r = rprs(
            "simulate",
            "--path",
            "polygon",
            "--controller",
            "pc",
            "--design",
            "vp",
            "--plant",
            plant,
            "--duration",
            "0.2",
        )
        assert r.returncode == 0 and r.stderr == "", r.stderr
    r = rprs("effort", "--path", "polygon", "--design", "vp")
    assert r.returncode == 0 and r.stderr == "", r.stderr
    # In Python too; an inertia of the caller's own that no rigid body has is warned about, once a process.
    script = (
        "import warnings\n"
        "warnings.simplefilter('always')\n"
        "from rprs.control import Polygon, simulate\n"
        "from rprs.dynamics import DESIGNS, TABLE2, Inertia\n"
        "with warnings.catch_warnings(record=True) as seen:\n"
        "    simulate(Polygon(), 'pc', DESIGNS['vp'], duration=0.2, plant='mujoco')\n"
        "    TABLE2.scaled(0.9).warn_if_not_rigid()\n"
        "assert not seen, [str(w.message) for w in seen]\n"
        "with warnings.catch_warnings(record=True) as seen:\n"
        "    for _ in range(2):\n"
        "        simulate(Polygon(), 'pc', DESIGNS['vp'], duration=0.2, inertia=Inertia(I_px=0.3), plant='mujoco')\n"
        "said = [str(w.message) for w in seen]\n"
        "assert len(said) == 2 and 'triangle inequality' in said[0] and 'written after compilation' in said[1], said\n"
    )
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr


def test_simulate_says_none_when_nothing_crosses():
    r = rprs("simulate", "--path", "polygon", "--controller", "pc", "--design", "vp", "--no-noise", "--duration", "1")
    assert r.returncode == 0 and "forward-singularity crossings: none" in r.stdout.splitlines()
    assert "t = none" not in r.stdout
    r = rprs("simulate", "--path", "circle", "--controller", "pc", "--no-noise", "--duration", "5", "--json")
    assert strict_json(r.stdout)["singular_crossings"][0] == pytest.approx(4.39, abs=0.01)  # the JSON as it was
    r = rprs("simulate", "--path", "circle", "--controller", "pc", "--no-noise", "--duration", "5")
    assert "forward-singularity crossings at t = 4.39 s" in r.stdout


def test_simulate_forms(tmp_path):
    r = rprs(
        "simulate", "--path", "circle", "--controller", "pc", "--duration", "2", "--out", tmp_path / "runs", "--json"
    )
    assert r.returncode == 0, r.stderr
    out = strict_json(r.stdout)
    csv = tmp_path / "runs" / "circle_pc.csv"
    assert out["csv"] == str(csv) and len(csv.read_text().splitlines()) == 2001
    assert stat.S_IMODE(csv.stat().st_mode) == 0o666 & ~_umask()  # the user's umask, not 0600
    r = rprs(
        "simulate",
        "--path",
        "polygon",
        "--controller",
        "pc",
        "--design",
        "vp",
        "--plant",
        "mujoco",
        "--no-noise",
        "--duration",
        "2",
        "--json",
    )
    assert r.returncode == 0, r.stderr
    out = strict_json(r.stdout)
    assert out["plant"] == "mujoco" and out["max_constraint_violation_m"] < 1e-6 and out["completed"]


def test_a_guard_stop_exits_1_with_the_json_and_the_stop():
    r = rprs(
        "simulate",
        "--path",
        "circle",
        "--controller",
        "pc",
        "--plant",
        "mujoco",
        "--no-noise",
        "--duration",
        "6",
        "--json",
    )
    assert r.returncode == 1
    out = strict_json(r.stdout)
    assert out["completed"] is False and out["stop"]["time"] == pytest.approx(4.39, abs=0.02)
    assert "forward singularity" in out["stop"]["message"] and "forward singularity" in r.stderr


def test_a_start_outside_the_design_exits_1_with_the_reach_error():
    r = rprs("simulate", "--path", "circle", "--controller", "pc", "--l", "0.1", "--duration", "1")
    assert r.returncode == 1 and "start pose" in r.stderr and "link reach" in r.stderr
    assert len(errors(r)) == 1


def test_an_internal_error_exits_3_in_one_line_and_debug_shows_the_traceback():
    script = (
        "import sys, rprs.cli.kinematics as k\n"
        "def boom(args): raise RuntimeError('something broke')\n"
        "k.ik = boom\n"
        "from rprs.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    for extra, lines in (([], 1), (["--debug"], None)):
        r = subprocess.run([sys.executable, "-c", script, "ik", *POSE, *extra], capture_output=True, text=True)
        assert r.returncode == 3
        if lines:
            assert len(errors(r)) == 1 and "--debug" in r.stderr and "something broke" in r.stderr
        else:
            assert "Traceback" in r.stderr


def test_effort_prints_six_peaks_and_names_the_first_unreachable_time():
    out = strict_json(rprs("effort", "--path", "polygon", "--design", "vp", "--json").stdout)
    assert len(out["peak_rho"]) == len(out["rms_rho"]) == len(out["peak_time"]) == 6
    r = rprs("effort", "--path", "circle", "--design", "paper-W3")
    assert r.returncode == 1 and "t = " in r.stderr and "forward singularity" in r.stderr


def test_optimize_orientation_sets(tmp_path):
    f = tmp_path / "orient.txt"
    f.write_text("0 0 0\n0 3 0\n")
    a = strict_json(rprs("optimize", "--workspace", "W1", "--orientations", f, "--json", "--quiet").stdout)
    b = strict_json(rprs("optimize", "--workspace", "W1", "--yaw", "2", "--json", "--quiet").stdout)
    c = strict_json(rprs("optimize", "--workspace", "W1", "--json", "--quiet").stdout)
    assert a["certified"] and b["certified"] and c["certified"]
    assert len(a["task"]["orientations_rad"]) == 2 and len(b["task"]["orientations_rad"]) == 3
    assert a["objective"] > c["objective"] and b["objective"] > c["objective"]  # more orientations, a bigger robot
    d = strict_json(rprs("optimize", "--workspace", "W1", "--tilt", "3", "--json", "--quiet").stdout)
    assert d["certified"] and len(d["task"]["orientations_rad"]) == 9  # the identity and 8 tilts of 3 deg
    tilts = np.degrees(np.array(d["task"]["orientations_rad"]))
    assert np.allclose(tilts[:, 0], 0) and np.allclose(np.hypot(tilts[1:, 1], tilts[1:, 2]), 3)
    assert d["objective"] > a["objective"]
    assert d["objective"] == pytest.approx(1.077151, abs=1e-6)  # the README's figure
    empty = tmp_path / "empty.txt"
    empty.write_text("")
    r = rprs("optimize", "--workspace", "W1", "--orientations", empty)
    assert r.returncode == 2 and len(errors(r)) == 1 and "no rows" in r.stderr


def _umask():
    old = os.umask(0)
    os.umask(old)
    return old


def test_a_csv_that_cannot_be_written_at_the_end_still_gives_the_summary(tmp_path, monkeypatch, capsys):
    from rprs.cli import main
    from rprs.control.results import SimulationResult

    def full_disk(self, path):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(SimulationResult, "to_csv", full_disk)
    code = main(
        ["simulate", "--path", "circle", "--controller", "pc", "--duration", "1", "--out", str(tmp_path), "--json"]
    )
    out = strict_json(capsys.readouterr().out)
    assert code == 3 and out["kappa_rms_mm"] > 0 and "No space left" in out["csv_error"]


def test_a_run_too_long_for_memory_streams_to_its_csv(tmp_path, monkeypatch, capsys):
    from rprs.cli import main
    from rprs.control import harness

    code = main(["simulate", "--path", "circle", "--controller", "pc", "--duration", "3", "--json"])
    in_memory = strict_json(capsys.readouterr().out)
    monkeypatch.setattr(harness, "memory_budget", lambda: 1000)  # nothing fits: every run streams
    code = main(
        ["simulate", "--path", "circle", "--controller", "pc", "--duration", "3", "--out", str(tmp_path), "--json"]
    )
    streamed = strict_json(capsys.readouterr().out)
    assert code == 0 and streamed["csv"].endswith("circle_pc.csv")
    assert streamed["kappa_rms_mm"] == in_memory["kappa_rms_mm"] and streamed["steps"] == 3000
    assert len((tmp_path / "circle_pc.csv").read_text().splitlines()) == 3001
    r = main(["simulate", "--path", "circle", "--controller", "pc", "--duration", "3"])
    assert r == 2  # without --out there is nowhere to stream to


def test_a_numerical_blow_up_is_named_as_such():
    from rprs.control import Circle, Disturbances, Gains, simulate

    r = simulate(Circle(), "pc", duration=2.0, gains=Gains(K=1e6, Lam=1e4), disturbances=Disturbances.off())
    assert r.stop is not None and r.mu is not None
    assert not r.completed and "numerical blow-up" in r.stop.limit and "IK undefined" not in r.stop.limit
    assert np.all(np.isfinite(r.mu))


# ----------------------------------------------------------------------------- --robot


def _ups_file(tmp_path, name="ups.json", **fields):
    from rprs.dynamics.designfile import DesignFile
    from rprs.dynamics.robot import get

    f = tmp_path / name
    DesignFile(get("ups").designs["spec-check"], **fields).save(f)
    return f


def test_every_command_takes_the_robots_of_the_registry():
    from rprs.cli import build_parser
    from rprs.dynamics.robot import robots

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices
    for cmd in COMMANDS:
        robot = next(a for a in sub[cmd]._actions if a.dest == "robot")
        assert list(robot.choices) == list(robots()), cmd
        assert robot.default is None  # the design's robot, else the registry's default
        assert all(r.title in robot.help for r in robots().values()), cmd
    r = rprs("ik", "--robot", "hexapod", *POSE)
    assert r.returncode == 2 and len(errors(r)) == 1 and "'rprs', 'ups'" in r.stderr


@pytest.mark.parametrize(
    "args, robot",
    [
        ([], "rprs"),  # the default robot, on its default design (paper-W3)
        (["--robot", "rprs"], "rprs"),
        (["--robot", "ups"], "ups"),  # on the 6-UPS's default design, spec-check
        (["--design", "spec-check"], "ups"),  # a named design names its robot
        (["--design", "vp"], "rprs"),
        (["--robot", "ups", "--design", "spec-check"], "ups"),
    ],
)
def test_the_robot_comes_from_the_design_or_from_robot(args, robot):
    from rprs.cli import _common as c
    from rprs.cli import build_parser

    ns = build_parser().parse_args(["ik", "--pose", "0", "0", "0.35", "0", "0", "0", *args])
    assert c.robot(ns).name == robot
    assert c.geometry(ns).robot_name == robot
    assert type(c.limits(ns)) is c.robot(ns).limits and type(c.inertia(ns)) is c.robot(ns).inertia


def test_ik_of_the_6_ups_gives_spec_s_check_values():
    # SPEC section 10's second check pose on spec-check: the six leg lengths and s.
    deg = np.degrees([0.1, -0.05, 0.08])
    r = rprs("ik", "--robot", "ups", "--pose", "0.02", "-0.01", "0.33", *map(str, deg), "--json")
    assert r.returncode == 0, r.stderr
    out = strict_json(r.stdout)
    assert out["robot"] == "ups" and out["joints"] == ["L1", "L2", "L3", "L4", "L5", "L6"]
    want = [0.3537136, 0.3787996, 0.3851710, 0.3777028, 0.3520695, 0.3750496]
    assert out["q"] == pytest.approx(want, abs=1e-7) and out["s"] == pytest.approx(0.9724531, abs=1e-7)
    text = rprs("ik", "--design", "spec-check", "--pose", "0", "0", "0.35", "0", "0", "0").stdout
    assert text.splitlines()[0].startswith("L (m):") and text.count("0.387359") == 6


def test_fk_of_the_6_ups_inverts_its_ik():
    q = ["0.3537136", "0.3787996", "0.3851710", "0.3777028", "0.3520695", "0.3750496"]
    out = strict_json(rprs("fk", "--robot", "ups", "--joints", *q, "--json").stdout)
    assert out["pose"] == pytest.approx([0.02, -0.01, 0.33, 0.1, -0.05, 0.08], abs=2e-6)
    assert out["residual"] < 1e-12
    r = rprs("fk", "--robot", "ups", "--joints", *q, "--all")
    assert r.returncode == 2 and "assembly modes" in r.stderr and len(errors(r)) == 1


def test_a_robot_that_contradicts_the_design_is_refused_in_one_line(tmp_path):
    ups = _ups_file(tmp_path)
    from rprs.dynamics.designfile import DesignFile

    rprs_file = tmp_path / "rprs.json"
    DesignFile(W3_GEOMETRY()).save(rprs_file)
    for args, says in (
        (["--robot", "rprs", "--design", ups], "contradicts the design file"),
        (["--robot", "ups", "--design", rprs_file], "contradicts the design file"),
        (["--robot", "rprs", "--design", "spec-check"], "is a design of the 6-UPS"),
        (["--robot", "ups", "--design", "paper-W3"], "is a design of the 3-RPRS"),
        (["--robot", "ups", "--r", "0.1"], "--r is a design variable of the 3-RPRS"),
        (["--design", ups, "--d-max", "0.5"], "--d-max is a design variable of the 3-RPRS"),
        (["--stroke", "0.3"], "--stroke is a design variable of the 6-UPS"),
    ):
        r = rprs("ik", *POSE, *args)
        assert r.returncode == 2, (args, r.stderr)
        assert len(errors(r)) == 1 and says in r.stderr, (args, r.stderr)
    # Agreeing, or left to the file, it runs: the file's robot, its variables changed by their flags.
    for args in (["--design", ups], ["--robot", "ups", "--design", ups]):
        out = strict_json(rprs("ik", "--pose", "0", "0", "0.35", "0", "0", "0", *args, "--json").stdout)
        assert out["robot"] == "ups" and out["reachable"]
    from rprs.dynamics.robot import get

    mu = [0, 0, 0.35, 0, 0, 0]
    out = strict_json(rprs("ik", "--pose", *map(str, mu), "--design", ups, "--R-p", "0.2", "--json").stdout)
    wider = get("ups").designs["spec-check"].replace(R_p=0.2)
    assert out["q"] == pytest.approx(get("ups").ik(np.array(mu, float), wider).q.tolist(), abs=1e-12)
    assert out["q"][0] != pytest.approx(0.3873586, abs=1e-4)  # not spec-check's own


def W3_GEOMETRY():
    from rprs.dynamics.params import DESIGNS

    return DESIGNS["paper-W3"]


def test_workspaces_and_bounds_are_the_robots():
    r = rprs("reach", "--robot", "ups", "--workspace", "W1")
    assert r.returncode == 2 and len(errors(r)) == 1 and "W1 is the 3-RPRS's" in r.stderr and "S1" in r.stderr
    r = rprs("reach", "--workspace", "S1")
    assert r.returncode == 2 and "S1 is the 6-UPS" in r.stderr
    r = rprs("optimize", "--workspace", "W1", "--stroke-bound", "0.5")
    assert r.returncode == 2 and len(errors(r)) == 1 and "--stroke-bound bounds a variable of the 6-UPS" in r.stderr
    r = rprs("optimize", "--robot", "ups", "--workspace", "S1", "--L-min-bound", "0.05")
    assert r.returncode == 2 and "must exceed the lower one" in r.stderr
    r = rprs("optimize", "--robot", "ups", "--workspace", "S1", "--shift-z", "0.1")
    assert r.returncode == 2 and "--shift-z moves SPEC's circle and polygon" in r.stderr


def test_spec_s_paths_are_raised_by_the_robots_shift(tmp_path):
    from rprs.cli import _common as c
    from rprs.cli import build_parser

    def path(*args):
        ns = build_parser().parse_args(["effort", "--path", "polygon", *args])
        return c.reference_path(ns)

    t = np.linspace(0, 120, 7)
    base = path()(t)[0]
    assert path().describe() == {"kind": "path", "path": "polygon", "duration": 120.0}  # the 3-RPRS's, as it was
    ups = path("--robot", "ups")
    assert ups.describe()["shift_z"] == 0.3
    assert np.array_equal(ups(t)[0][:, :2], base[:, :2]) and ups(t)[0][:, 2] == pytest.approx(base[:, 2] + 0.3)
    assert path("--robot", "ups", "--shift-z", "0.25")(t)[0][:, 2] == pytest.approx(base[:, 2] + 0.25)
    assert path("--shift-z", "0.1").describe()["shift_z"] == 0.1


# ----------------------------------------------------------------------------- simulate: certified for what?


def _certified_vp(tmp_path, certified_for="polygon", name="vp.json"):
    from rprs.design.task import PathTask
    from rprs.dynamics.designfile import DesignFile
    from rprs.dynamics.params import DESIGNS
    from rprs.dynamics.paths import Polygon

    f = tmp_path / name
    cert = {"polygon": PathTask(Polygon()).describe(), None: None}[certified_for]
    DesignFile(DESIGNS["vp"], certified_for=cert).save(f)
    return f


SHORT_RUN = ("--controller", "pc", "--duration", "0.05", "--no-noise")


def test_simulate_warns_when_the_design_was_certified_for_another_task(tmp_path):
    f = _certified_vp(tmp_path)
    same = rprs("simulate", "--design", f, "--path", "polygon", *SHORT_RUN, "--json")
    assert same.returncode == 0 and "certif" not in same.stderr, same.stderr
    assert strict_json(same.stdout)["certified_for_check"]["matches"] is True
    other = rprs("simulate", "--design", f, "--path", "circle", "--orientation-scale", "0.2", *SHORT_RUN, "--json")
    assert other.returncode == 0, other.stderr  # warned, and run
    warned = [x for x in other.stderr.splitlines() if ": warning:" in x and "certified" in x]
    assert len(warned) == 1 and "the path polygon" in warned[0] and "the path circle" in warned[0]
    out = strict_json(other.stdout)
    assert out["completed"] and out["certified_for_check"]["matches"] is False
    assert out["certified_for_check"]["running"]["path"] == "circle"
    # The shift is part of the task: the polygon raised by 0.1 m is another task.
    moved = rprs("simulate", "--design", f, "--path", "polygon", "--shift-z", "0.1", *SHORT_RUN)
    assert "certified for" in moved.stderr and "shift_z 0.1 m" in moved.stderr


def test_strict_refuses_a_design_not_certified_for_the_task_before_the_run(tmp_path):
    f = _certified_vp(tmp_path)
    r = rprs(
        "simulate", "--design", f, "--path", "circle", "--orientation-scale", "0.2", *SHORT_RUN, "--strict", "--json"
    )
    assert r.returncode == 1 and len(errors(r)) == 1 and "certified for the path polygon" in r.stderr
    out = strict_json(r.stdout)
    assert out["ok"] is False and out["completed"] is False and "steps" not in out  # not run
    assert rprs("simulate", "--design", f, "--path", "polygon", *SHORT_RUN, "--strict").returncode == 0


def test_a_design_without_a_certificate_is_warned_of_and_strict_refuses_it(tmp_path):
    f = _certified_vp(tmp_path, None)
    r = rprs("simulate", "--design", f, "--path", "polygon", *SHORT_RUN)
    assert r.returncode == 0 and "carries no certificate" in r.stderr and len(errors(r)) == 0
    r = rprs("simulate", "--design", f, "--path", "polygon", *SHORT_RUN, "--strict")
    assert r.returncode == 1 and "carries no certificate" in r.stderr and len(errors(r)) == 1
    named = rprs("simulate", "--design", "vp", "--path", "polygon", *SHORT_RUN)
    assert named.returncode == 0 and "certif" not in named.stderr
    r = rprs("simulate", "--design", "vp", "--path", "polygon", *SHORT_RUN, "--strict")
    assert r.returncode == 1 and "named design vp carries no certificate" in r.stderr
