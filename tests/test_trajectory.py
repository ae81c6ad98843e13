"""Trajectory files end to end: the file format, its C2 interpolant, every refusal, and --trajectory FILE.

A trajectory written from the circle's own formula gives the design, the certificate, the efforts and the
closed-loop kappa of ``--path circle`` within its interpolation error, which each test measures and scales
into a bound. The shipped figure-eight, which no test tunes to, is sized, run on both plants, exported and
replayed.
"""

import hashlib
import math
import shutil

import numpy as np
import pytest

from conftest import ROOT, errors, rprs, strict_json, study
from rprs.control.laws import Gains
from rprs.design.task import PathTask
from rprs.dynamics import kinematics as kin
from rprs.dynamics.designfile import DesignFile
from rprs.dynamics.effort import TaskSamples, efforts
from rprs.dynamics.params import TABLE2, ReachLimits
from rprs.dynamics.paths import Circle
from rprs.dynamics.trajectory import Trajectory, read_trajectory, write_trajectory

FIGURE_EIGHT = ROOT / "docs" / "examples" / "figure_eight.csv"
HEADER = "t,X,Y,Z,ALPHA,BETA,GAMMA"
CIRCLE = Circle(0.1, 0.2)  # SPEC's circle at the orientation scale vp is sized for
CIRCLE_FLAGS = ("--path", "circle", "--orientation-scale", "0.2")
BUDGET = ("--pop", "20", "--generations", "20", "--seed", "3", "--quiet")
needs_cc = pytest.mark.skipif(shutil.which("cc") is None, reason="needs the system C compiler (cc)")


def _csv(folder, name, text):
    f = folder / name
    f.write_text(text)
    return f


# ----------------------------------------------------------------------------- the file and its interpolant


def test_a_written_file_reads_back_as_written(tmp_path):
    rng = np.random.default_rng(7)
    t = 2.0 + np.cumsum(rng.uniform(0.01, 0.1, 40))
    mu, dmu = rng.uniform(-0.3, 0.3, (40, 6)), rng.uniform(-1, 1, (40, 6))
    f = write_trajectory(tmp_path / "x.csv", t, mu, dmu)
    back = read_trajectory(f)
    assert np.array_equal(back.knots, t - t[0]) or np.allclose(back.knots, t - t[0], rtol=0, atol=1e-14)
    assert back.dmu is not None
    assert np.allclose(back.mu, mu, rtol=1e-15, atol=0) and np.allclose(back.dmu, dmu, rtol=1e-15, atol=0)
    assert back.ddmu is None and back.source["t0"] == t[0]
    again = read_trajectory(write_trajectory(tmp_path / "y.csv", back))  # a Trajectory writes its own samples
    assert np.array_equal(again.mu, back.mu) and np.array_equal(again.knots, back.knots)


def test_the_interpolant_passes_through_the_samples_and_uses_given_velocities_as_given(tmp_path):
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.02, 0.2, 30)) - 0.02
    mu, dmu, ddmu = (rng.uniform(-1, 1, (30, 6)) for _ in range(3))
    for given in ((mu,), (mu, dmu), (mu, dmu, ddmu)):
        traj = Trajectory.from_samples(t, *given)
        at = traj(traj.knots)
        for k, a in enumerate(given):  # rounding grows as 1/h^k from the poses (about 1) over steps h >= 20 ms
            assert np.allclose(at[k], a, rtol=0, atol=1e-13 / 0.02**k), (len(given), k)


def test_poses_alone_are_a_clamped_spline_at_rest_at_both_ends_and_c2_at_every_knot():
    rng = np.random.default_rng(5)
    t = np.cumsum(rng.uniform(0.05, 0.2, 25))
    traj = Trajectory.from_samples(t, rng.uniform(-0.1, 0.1, (25, 6)))
    _, dmu, _ = traj(np.array([0.0, traj.duration]))
    assert np.abs(dmu).max() < 1e-14  # the robot is at rest at both ends (clamped ends), to rounding
    # C2: the one-sided limits of the acceleration agree at every inner knot. The jerk is constant on each
    # piece of a cubic, so two steps of h on each side measure it, and the accelerations at knot -+ h may
    # differ by h times the two jerks (and rounding), no more.
    h = 1e-6
    k = traj.knots[1:-1]
    acc = {s: traj(k + s * h)[2] for s in (-2, -1, 1, 2)}
    jerks = (np.abs(acc[-1] - acc[-2]) + np.abs(acc[2] - acc[1])) / h
    assert np.all(np.abs(acc[1] - acc[-1]) <= h * jerks * 1.001 + 1e-9)
    # Outside the samples the pose holds, at rest.
    mu, dmu, ddmu = traj(np.array([-1.0, traj.duration + 1.0]))
    assert np.allclose(mu, traj.mu[[0, -1]], rtol=0, atol=1e-15) and not dmu.any() and not ddmu.any()


def test_angles_are_degrees_in_the_file_and_radians_inside(tmp_path):
    f = _csv(
        tmp_path,
        "deg.csv",
        f"{HEADER},dX,dY,dZ,dALPHA,dBETA,dGAMMA\n0,0,0,0.2,90,0,-45,0,0,0,0,0,0\n1,0,0,0.2,90,0,-45,0,0,0,10,0,0\n",
    )
    traj = read_trajectory(f)
    assert np.allclose(traj.mu[0, 3:], [math.pi / 2, 0, -math.pi / 4], rtol=0, atol=1e-15)
    assert traj.dmu is not None and traj.dmu[1, 3] == pytest.approx(math.radians(10), rel=1e-15)


def test_parquet_reads_as_the_csv_it_was_written_from(tmp_path):
    pytest.importorskip("pyarrow", reason="the parquet extra (pip install 'rprs[parquet]') is not installed")
    traj = read_trajectory(FIGURE_EIGHT)
    back = read_trajectory(write_trajectory(tmp_path / "f8.parquet", traj))
    assert np.array_equal(back.knots, traj.knots) and np.allclose(back.mu, traj.mu, rtol=1e-15, atol=1e-18)
    r = rprs("reach", "--trajectory", tmp_path / "f8.parquet", "--design", "vp", "--json")
    assert r.returncode == 0 and strict_json(r.stdout)["task"]["file"] == "f8.parquet"


def test_parquet_without_pyarrow_exits_2_saying_what_to_install(tmp_path):
    fake = tmp_path / "site"
    (fake / "pyarrow").mkdir(parents=True)
    (fake / "pyarrow" / "__init__.py").write_text("raise ImportError('no pyarrow here')\n")
    f = _csv(tmp_path, "x.parquet", "not parquet")
    r = rprs("reach", "--trajectory", f, env={"PYTHONPATH": str(fake)})
    assert r.returncode == 2 and len(errors(r)) == 1, r.stderr
    assert "rprs[parquet]" in r.stderr and str(f) in r.stderr


# ----------------------------------------------------------------------------- refusals: exit 2, row and column


ROWS = "0,0,0,0.2,0,0,0\n1,0.01,0,0.2,0,0,0\n"


@pytest.mark.parametrize(
    "text, says",
    [
        ("0,0,0,0.2,0,0,0\n1,0,0,0.2,0,0,0\n", "the first row is not a header"),
        (f"{HEADER},x\n0,0,0,0.2,0,0,0,1\n1,0,0,0.2,0,0,0,1\n", "column X 2 times (fields 2, 8)"),
        ("t,X,Y,Z,ALPHA,BETA\n0,0,0,0.2,0,0\n1,0,0,0.2,0,0\n", "lacks column(s) GAMMA"),
        (f"{HEADER}\n0,0,0,0.2,0,0,0\n1,0,0,0.2,0,0,0\n\n1,0,0,0.2,0,0,0\n", "row 5, column t: the time must increase"),
        (f"{HEADER}\n0,0,0,0.2,0,0,0\n2,0,0,0.2,0,0,0\n1,0,0,0.2,0,0,0\n", "row 4, column t: the time must increase"),
        (f"{HEADER}\n0,0,0,0.2,0,0,0\n", "at least two samples, got 1"),
        (f"{HEADER}\n0,0,0,0.2,0,0,0\n0.0015,0,0,0.2,0,0,0\n", "spans 1.5 ms, under two control periods"),
        (f"{HEADER}\n0,0,0,0.2,0,0,0\n1,0,nan,0.2,0,0,0\n", "row 3, column Y: 'nan' is not finite"),
        (f"{HEADER}\n0,0,0,0.2,0,0,0\n1,0,0,0.2,0,inf,0\n", "row 3, column BETA: 'inf' is not finite"),
        (f"{HEADER}\n0,0,0,0.2,0,0,0\n1,0,0,0.2,0,abc,0\n", "row 3, column BETA: 'abc' is not a number"),
        (f"{HEADER},dX\n0,0,0,0.2,0,0,0,0\n1,0,0,0.2,0,0,0,0\n", "velocity columns given in part; add dY"),
        ("", "no rows"),
    ],
)
def test_a_bad_trajectory_file_exits_2_naming_the_row_and_column(tmp_path, text, says):
    f = _csv(tmp_path, "bad.csv", text)
    r = rprs("reach", "--trajectory", f, "--design", "vp")
    assert r.returncode == 2 and len(errors(r)) == 1, r.stderr
    assert says in r.stderr and str(f) in r.stderr and "--trajectory" in r.stderr


@pytest.mark.parametrize(
    "command",
    [
        ("optimize", "--max-torque", "5"),
        ("effort", "--design", "vp"),
        ("simulate", "--controller", "pc", "--design", "vp", "--plant", "mujoco"),
        ("export-controller", "--controller", "pc", "--out", "OUT"),
    ],
)
def test_every_command_refuses_a_bad_file_and_path_with_trajectory(tmp_path, command):
    bad = _csv(tmp_path, "bad.csv", f"{HEADER}\n0,0,0,0.2,0,0,0\n0,0,0,0.2,0,0,0\n")
    args = [tmp_path / "law" if a == "OUT" else a for a in command]
    r = rprs(*args, "--trajectory", bad)
    assert r.returncode == 2 and len(errors(r)) == 1 and "row 3, column t" in r.stderr, r.stderr
    assert not (tmp_path / "law").exists()  # nothing was exported
    r = rprs(*args, "--trajectory", FIGURE_EIGHT, "--path", "circle")
    assert r.returncode == 2 and "not allowed with argument" in r.stderr, r.stderr


def test_optimize_refuses_a_timed_pose_file_pointing_to_trajectory(tmp_path):
    f = _csv(tmp_path, "timed.csv", f"{HEADER.upper()}\n{ROWS}")
    r = rprs("optimize", "--poses", f, "--quiet")
    assert r.returncode == 2 and len(errors(r)) == 1 and "size it with --trajectory FILE" in r.stderr, r.stderr
    r = rprs("optimize", "--trajectory", f, "--omega", "1", "--quiet")
    assert r.returncode == 2 and "no effect on a trajectory" in r.stderr


# ----------------------------------------------------------------------------- the circle, as a file


@pytest.fixture(scope="module")
def circle_file(tmp_path_factory):
    """The circle's own formula written as a trajectory file, 100 s at 50 ms with velocities and accelerations,
    and its interpolation error (e_mu, e_dmu, e_ddmu), the largest over a 0.1 ms grid of the whole span."""
    t = np.arange(2001) * 0.05
    f = write_trajectory(tmp_path_factory.mktemp("circle") / "circle.csv", t, *CIRCLE(t))
    traj = read_trajectory(f)
    fine = np.linspace(0.0, 100.0, 1_000_001)
    e = [float(np.abs(a - b).max()) for a, b in zip(traj(fine), CIRCLE(fine))]
    # A quintic Hermite through exact samples errs as h^6 f^(6) / 46080: e_mu ~ 1e-13 m at most here.
    assert e[0] < 1e-12 and e[2] < 1e-9, e
    return f, e


@pytest.fixture(scope="module")
def circle_design(tmp_path_factory):
    """The design sized for --path circle (small fixed budget, fixed seed), as a file and as its JSON."""
    out = tmp_path_factory.mktemp("design") / "circle.json"
    r = rprs("optimize", *CIRCLE_FLAGS, *BUDGET, "--out", out, "--json")
    assert r.returncode == 0, r.stderr
    return out, strict_json(r.stdout)


def _margin_lipschitz(geom, limits) -> dict:
    """max over the circle of sum_k |d margin / d mu_k| per limit (units of the margin per m or rad)."""
    mu = CIRCLE(np.arange(0, 100, 0.1))[0]
    h = 1e-7
    out: dict[str, float] = {}
    for k in range(6):
        step = np.zeros(6)
        step[k] = h
        up, down = kin.margins(mu + step, geom, limits), kin.margins(mu - step, geom, limits)
        for key in up:
            name = kin.MARGIN_KEYS[key]
            d = np.abs(up[key] - down[key]) / (2 * h)
            out[name] = out.get(name, 0.0) + float(np.nanmax(d))
    return out


def _margin_bound(geom, limits, e_mu) -> dict:
    """How far the certificate of the file may be from the circle's, per limit.

    Every pose differs by at most e_mu, so every margin by at most L e_mu; each golden-section
    refinement ends within a bracket of (two samples) x 0.618^iterations, where a margin moves by at
    most L |dmu/dt| times its width, for each of the two tasks.
    """
    L = _margin_lipschitz(geom, limits)
    speed = float(np.abs(CIRCLE(np.arange(0, 100, 0.1))[1]).max())
    task = PathTask(CIRCLE)
    bracket = 2 * task.sample_period * ((math.sqrt(5) - 1) / 2) ** task.refine_iterations
    return {k: v * (e_mu + 2 * speed * bracket) for k, v in L.items()}


def test_the_circle_file_gives_the_circles_certificate(circle_file, circle_design):
    f, e = circle_file
    design, _ = circle_design
    d = DesignFile.load(design)
    bound = _margin_bound(d.geometry, d.limits, e[0])
    a = strict_json(rprs("reach", *CIRCLE_FLAGS, "--design", design, "--json").stdout)
    b = strict_json(rprs("reach", "--trajectory", f, "--design", design, "--json").stdout)
    assert a["feasible"] is b["feasible"] is True and a["crossings"] == b["crossings"] == []
    for name, w in a["worst"].items():
        assert abs(w["margin"] - b["worst"][name]["margin"]) <= bound[name], (name, bound[name])
    assert max(bound.values()) < 1e-9  # the bound is tight enough to mean something


def test_the_circle_file_gives_the_circles_design(circle_file, circle_design):
    f, e = circle_file
    _, a = circle_design
    r = rprs("optimize", "--trajectory", f, *BUDGET, "--json")
    assert r.returncode == 0, r.stderr
    b = strict_json(r.stdout)
    assert b["certified"] and b["task"]["path"] == "trajectory" and b["task"]["file"] == "circle.csv"
    xa, xb = (np.array([o["r"], o["l"], o["d_max"]]) for o in (a, b))
    # The design sits where its binding margins meet their limits: x moves by A^-1 (the margins' shift),
    # A = d(binding margins)/dx at their worst poses (the envelope theorem), by central differences.
    geom = DesignFile.load(circle_design[0]).geometry
    limits = ReachLimits(stroke_reserve=0.01)
    worst = a["certificate"]["worst"]
    binding = [n for n, w in worst.items() if w["margin"] < 1e-6]
    assert len(binding) == 3, binding  # a vertex of the feasible set: three limits bind

    def least(name, x):
        g = geom.replace(r=x[0], l=x[1], d_max=x[2])
        m = kin.margins(np.asarray(worst[name]["pose"]), g, limits)
        leg = worst[name].get("leg")
        return min(float(v if leg is None else v[leg - 1]) for k, v in m.items() if kin.MARGIN_KEYS[k] == name)

    h = 1e-7
    A = np.array([[(least(n, xa + h * u) - least(n, xa - h * u)) / (2 * h) for u in np.eye(3)] for n in binding])
    eps = max(_margin_bound(geom, limits, e[0])[n] for n in binding)
    bound = np.linalg.norm(np.linalg.inv(A), 2) * math.sqrt(3) * eps + 1e-14  # + the rounding of x itself
    assert np.linalg.norm(xa - xb) <= bound, (xa - xb, bound)


def _effort_sensitivity(geom, inertia, t, joint) -> np.ndarray:
    """|d rho_joint / d (mu, dmu, ddmu)| at times t: (len(t), 3), each summed over the six components."""
    mu, dmu, ddmu = CIRCLE(t)
    out = np.zeros((len(t), 3))
    for g, h in enumerate((1e-7, 1e-6, 1e-5)):
        for k in range(6):
            parts = [mu, dmu, ddmu]
            up, down = [p.copy() for p in parts], [p.copy() for p in parts]
            up[g][:, k] += h
            down[g][:, k] -= h
            a, b = (efforts(TaskSamples(t, *s), geom, inertia, keep=True).series[0][:, joint] for s in (up, down))
            out[:, g] += np.abs(a - b) / (2 * h)
    return out


def test_the_circle_file_gives_the_circles_efforts(circle_file, circle_design):
    f, e = circle_file
    design, _ = circle_design
    d = DesignFile.load(design)
    a = strict_json(rprs("effort", *CIRCLE_FLAGS, "--design", design, "--json").stdout)
    b = strict_json(rprs("effort", "--trajectory", f, "--design", design, "--json").stdout)
    assert a["feasible"] and b["feasible"]
    for j in range(6):
        # |peak_a - peak_b| <= |rho_a - rho_b| at one of the two peak times, and there
        # |rho_a - rho_b| <= sum over (mu, dmu, ddmu) of |d rho / d x| e_x (x 1.5 for the differences' own error).
        t = np.array([a["peak_time"][j], b["peak_time"][j]])
        s = _effort_sensitivity(d.geometry, d.inertia or TABLE2, t, j)
        bound = 1.5 * float((s @ np.asarray(e)).max()) + 1e-12 * abs(a["peak_rho"][j])
        assert abs(a["peak_rho"][j] - b["peak_rho"][j]) <= bound, (j, bound)
        assert bound < 1e-6 * abs(a["peak_rho"][j])  # tight: a millionth of the peak


def test_the_circle_file_gives_the_circles_closed_loop(circle_file, circle_design):
    f, e = circle_file
    design, _ = circle_design
    runs = [
        strict_json(rprs("simulate", *task, "--controller", "pc", "--design", design, "--json").stdout)
        for task in (CIRCLE_FLAGS, ("--trajectory", f))
    ]
    a, b = runs
    assert a["completed"] and b["completed"] and a["steps"] == b["steps"] == 100_000
    # PC's tracking error filters the reference through a stable loop of bandwidth Lam: a reference that
    # differs by (e_mu, e_dmu, e_ddmu) moves the error by at most G (e_mu + e_dmu / Lam + e_ddmu / Lam^2),
    # G = 10 covering the model estimate (0.9) and the observer; kappa in mm, phi in deg.
    lam = Gains().Lam
    G = 10.0
    delta = G * (e[0] + e[1] / lam + e[2] / lam**2)
    assert abs(a["kappa_rms_mm"] - b["kappa_rms_mm"]) <= 1e3 * delta
    assert abs(a["phi_rms_deg"] - b["phi_rms_deg"]) <= math.degrees(delta)
    assert 1e3 * delta < 1e-6 * a["kappa_rms_mm"]  # the bound is a millionth of kappa: it means something


# ----------------------------------------------------------------------------- the figure-eight, end to end


@pytest.fixture(scope="module")
def figure_eight_design(tmp_path_factory):
    out = tmp_path_factory.mktemp("f8") / "design.json"
    r = rprs("optimize", "--trajectory", FIGURE_EIGHT, *BUDGET, "--out", out, "--json")
    assert r.returncode == 0, r.stderr
    return out


def test_the_design_file_records_the_trajectory_it_was_certified_for(figure_eight_design):
    d = DesignFile.load(figure_eight_design)
    c = d.certified_for
    assert c is not None
    assert c["kind"] == "path" and c["path"] == "trajectory" and c["file"] == "figure_eight.csv"
    assert c["sha256"] == hashlib.sha256(FIGURE_EIGHT.read_bytes()).hexdigest()
    assert c["duration"] == 30.0 and c["samples"] == 601
    assert d.limits.stroke_reserve == 0.01  # a timed task keeps the stroke reserve of paths


def test_effort_bounds_size_for_the_figure_eight(figure_eight_design):
    free = DesignFile.load(figure_eight_design).certified_for
    assert free is not None
    r = rprs("optimize", "--trajectory", FIGURE_EIGHT, "--max-torque", "3.5", "--max-force", "40", *BUDGET, "--json")
    assert r.returncode == 0, r.stderr
    out = strict_json(r.stdout)
    assert out["certified"] and out["task"]["sha256"] == free["sha256"]
    assert out["peak_torque_Nm"] <= 3.5 and out["peak_force_N"] <= 40  # every sample of the trajectory
    # The design sized without the bound needs 3.82 N m there: the bound made a different robot.
    e = strict_json(rprs("effort", "--trajectory", FIGURE_EIGHT, "--design", figure_eight_design, "--json").stdout)
    assert e["peak_torque_Nm"] > 3.5


@pytest.mark.parametrize("plant", ["casadi", "mujoco"])
def test_the_figure_eight_runs_on_both_plants_with_pc(figure_eight_design, plant):
    r = rprs(
        "simulate", "--trajectory", FIGURE_EIGHT, "--controller", "pc", "--design", figure_eight_design,
        "--plant", plant, "--json",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    out = strict_json(r.stdout)
    assert out["completed"] and out["steps"] == 30_000 and out["singular_crossings"] == []
    assert 0 < out["kappa_rms_mm"] < 5  # followed: millimetres at most, on a figure a few cm across


@needs_cc
def test_the_figure_eight_exported_law_replays_the_builtin_run(figure_eight_design, tmp_path):
    law = tmp_path / "pc"
    r = rprs(
        "export-controller", "--controller", "pc", "--trajectory", FIGURE_EIGHT, "--design", figure_eight_design,
        "--out", law, "--json",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    manifest = strict_json((law / "rprs_pc.json").read_text())
    assert manifest["reference"]["path"] == str(FIGURE_EIGHT)
    reference = np.loadtxt(law / "reference.csv", delimiter=",", skiprows=1)
    mu_r = reference[:, 12:18]  # the recorded reference is the figure-eight's
    assert np.allclose(mu_r, read_trajectory(FIGURE_EIGHT)(np.arange(len(mu_r)) * 1e-3)[0], rtol=0, atol=1e-15)
    args = ["simulate", "--trajectory", FIGURE_EIGHT, "--controller", "pc", "--design", figure_eight_design, "--json"]
    builtin = strict_json(rprs(*args).stdout)
    r = rprs(*args, "--controller-lib", law)
    assert r.returncode == 0, r.stderr
    replay = strict_json(r.stdout)
    assert replay["steps"] == builtin["steps"] == 30_000
    assert replay["controller_lib"]["status_counts"] == {"ok": 30_000}
    assert math.isclose(replay["kappa_rms_mm"], builtin["kappa_rms_mm"], rel_tol=1e-9)
    assert math.isclose(replay["phi_rms_deg"], builtin["phi_rms_deg"], rel_tol=1e-9)


def test_the_animation_study_takes_a_trajectory_and_refuses_a_bad_one(tmp_path):
    bad = _csv(tmp_path, "bad.csv", f"{HEADER}\n0,0,0,0.2,0,0,0\n0,0,0,0.2,0,0,0\n")
    r = study("animation", "--out", tmp_path / "a", "--trajectory", bad)
    assert r.returncode == 2 and "row 3, column t" in r.stderr, r.stderr
    r = study("animation", "--out", tmp_path / "b", "--quick", "--renderer", "matplotlib", "--trajectory", FIGURE_EIGHT)
    assert r.returncode == 0, r.stderr
    assert {f.name for f in (tmp_path / "b").iterdir()} == {"animation.gif", "animation_frame.png"}
