"""A control law of the user's own, written here and not in the package, through every loop and into C.

Two laws are defined in this file, as a user would write them:

- ``pc_again``: the paper's PC written again through the public interface (``ControlLaw``, ``Terms``),
  with its own parameters (K, Lam, Gamma only) and its own code: it must be the built-in PC to
  1e-12 in kappa_rms;
- ``sliding_mode``: a law the package does not have, computed torque on the sliding variable
  s = de + Lam e with a boundary layer, a = ddmu_r + Lam de + K tanh(s / phi). Its independent
  check: where phi is large, K tanh(s / phi) = (K / phi) s to O((s / phi)^3), so with Lam = 10,
  K / phi = 10 it is CTC with K_P = Lam K / phi = 100 and K_D = Lam + K / phi = 20 (Table 3's).
"""

import os
import re
import shutil
import stat
import textwrap

import casadi as ca
import numpy as np
import pytest

from conftest import VP, W3, errors, rprs, strict_json
from rprs.control import Circle, ControlLaw, Disturbances, Polygon, simulate
from rprs.control.export import WARNING_FLAGS, export_controller
from rprs.control.exported import load_law
from rprs.dynamics.paths import shifted
from rprs.dynamics.robot import get

needs_cc = pytest.mark.skipif(shutil.which("cc") is None, reason="needs the system C compiler (cc)")
OFF = Disturbances.off()


def pc_again(t):
    """PC, written again by a user (SPEC section 4)."""
    K, Lam, Gamma = t.p["K"], t.p["Lam"], t.p["Gamma"]
    E, Z = t.state[:6], t.state[6:]
    e, de = t.mu_r - t.mu, t.dmu_r - t.dmu
    xi = de + 2 * Lam * e + Lam**2 * E
    eta = Gamma * Z
    a = t.ddmu_r + 2 * Lam * de + Lam**2 * e + K * xi + eta
    return t.M @ a + t.C_dmu + t.g, ca.vertcat(E + t.Ts * e, Z + t.Ts * xi), eta


def sliding_mode(t):
    """Sliding-mode control with a boundary layer: computed torque on s = de + Lam e, plus K tanh(s / phi)."""
    e, de = t.mu_r - t.mu, t.dmu_r - t.dmu
    s = de + t.p["Lam"] * e
    a = t.ddmu_r + t.p["Lam"] * de + t.p["K"] * ca.tanh(s / t.p["phi"])
    return t.M @ a + t.C_dmu + t.g


PC_AGAIN = ControlLaw("mypc", pc_again, {"K": [10.0] * 6, "Lam": [2.0] * 6, "Gamma": [10.0] * 6}, n_state=12)
SMC = ControlLaw("smc", sliding_mode, {"Lam": [20.0] * 6, "K": [2.0] * 6, "phi": [0.05] * 6})
# The linear limit: K tanh(s / phi) = (K / phi) s + O(s^3 / phi^2), here (K / phi) = 10 and |s| / phi < 1e-5.
SMC_LINEAR = SMC.with_defaults(Lam=10.0, K=1e5, phi=1e4)

UPS = get("ups")
UPS_POLYGON = shifted(Polygon(), 0.30)


@pytest.fixture(scope="module")
def ups_geom():
    """A 6-UPS design sized for the polygon shifted up (SPEC section 10), as tests/test_ups_control.py sizes it."""
    poses = UPS_POLYGON(np.arange(0.0, UPS_POLYGON.duration + 0.005, 0.01))[0]
    X = UPS.sized_for_poses(np.array([[0.25, 0.15, 0.30, 0.20]]), poses, UPS.limits(stroke_reserve=0.02))
    return UPS.geometry(*X[0])


# ----------------------------------------------------------------------------- the law, compiled in


def test_pc_written_again_is_the_builtin_pc_to_1e_12_on_the_deterministic_circle():
    mine = simulate(Circle(), PC_AGAIN, W3, disturbances=OFF)
    builtin = simulate(Circle(), "pc", W3, disturbances=OFF)
    assert mine.completed and mine.steps == 100_000 and mine.controller == "mypc"
    assert mine.kappa_rms_mm == pytest.approx(builtin.kappa_rms_mm, rel=1e-12, abs=0)
    assert mine.phi_rms_deg == pytest.approx(builtin.phi_rms_deg, rel=1e-12, abs=0)
    assert mine.kappa_rms_mm == pytest.approx(0.7738590154229462, rel=1e-9)  # tests/test_control.py's pin
    assert mine.eta is not None and builtin.eta is not None and np.abs(mine.eta - builtin.eta).max() < 1e-9


def test_pc_written_again_is_the_builtin_pc_on_mujoco_and_with_the_noise_on():
    for kw in (dict(plant="mujoco", duration=2.0, disturbances=OFF), dict(duration=5.0, seed=4)):
        mine, builtin = simulate(Circle(), PC_AGAIN, W3, **kw), simulate(Circle(), "pc", W3, **kw)
        assert mine.kappa_rms_mm == pytest.approx(builtin.kappa_rms_mm, rel=1e-12, abs=0), kw


def test_the_sliding_mode_law_in_its_linear_limit_is_ctc_with_table_3s_gains():
    for plant, duration in (("casadi", 10.0), ("mujoco", 3.0)):
        smc = simulate(Circle(), SMC_LINEAR, W3, plant=plant, duration=duration, disturbances=OFF)
        ctc = simulate(Circle(), "ctc", W3, plant=plant, duration=duration, disturbances=OFF)
        assert smc.kappa_rms_mm == pytest.approx(ctc.kappa_rms_mm, rel=1e-7), plant
        assert smc.tau is not None and ctc.tau is not None
        assert np.abs(smc.tau - ctc.tau).max() <= 1e-6 * np.abs(ctc.tau).max(), plant


def test_the_sliding_mode_law_tracks_on_both_plants_of_both_robots(ups_geom):
    # Its own gains: a stiffer law than CTC's, so it tracks the circle closer than CTC does.
    smc = simulate(Circle(), SMC, W3, disturbances=OFF)
    ctc = simulate(Circle(), "ctc", W3, disturbances=OFF)
    assert smc.kappa_rms_mm is not None and ctc.kappa_rms_mm is not None
    assert smc.completed and smc.kappa_rms_mm < ctc.kappa_rms_mm
    assert len(smc.singular_crossings) == 7  # the task-space plant runs through the crossings (SPEC section 6)
    mj = simulate(Circle(), SMC, W3, plant="mujoco", disturbances=OFF)
    assert not mj.completed and mj.stop is not None and 4.3 < mj.stop.time < 4.5  # the joint-space plant stops there
    for plant in ("casadi", "mujoco"):
        r = simulate(UPS_POLYGON, SMC, ups_geom, plant=plant, duration=20.0)
        assert r.completed and r.robot is UPS and r.kappa_rms_mm is not None, plant
        assert 0 < r.kappa_rms_mm < 2.0, (plant, r.kappa_rms_mm)


def test_a_law_with_more_gains_is_the_same_compiled_law_with_other_inputs():
    stiff = simulate(Circle(), SMC, W3, duration=2.0, disturbances=OFF, gains={"K": 4.0})
    same = simulate(Circle(), SMC.with_defaults(K=4.0), W3, duration=2.0, disturbances=OFF)
    default = simulate(Circle(), SMC, W3, duration=2.0, disturbances=OFF)
    assert stiff.kappa_rms_mm == same.kappa_rms_mm != default.kappa_rms_mm
    assert SMC.with_defaults(K=4.0) == SMC  # one law to the compiler: the values are inputs
    with pytest.raises(ValueError, match="has no parameter KP; its parameters: Lam, K, phi"):
        simulate(Circle(), SMC, W3, duration=0.01, gains={"KP": 1.0})


@pytest.mark.parametrize(
    "law,message",
    [
        (ControlLaw("short", lambda t: t.g[:3]), "tau must be a vector of 6 CasADi expressions, got \\(3, 1\\)"),
        (ControlLaw("nostate", lambda t: t.g, n_state=2), "has a state of 2 but returned no next state"),
        (ControlLaw("badstate", lambda t: (t.g, t.mu), n_state=2), "state must be a vector of 2"),
        (ControlLaw("toomany", lambda t: (t.g, t.state, t.mu, t.mu)), "returned 4 values"),
    ],
)
def test_a_law_of_the_wrong_shape_is_refused_with_its_name(law, message):
    with pytest.raises(ValueError, match=message):
        simulate(Circle(), law, W3, duration=0.01)


@pytest.mark.parametrize(
    "kwargs,message",
    [
        (dict(name="Bad Name", law=sliding_mode), "a law's name must match"),
        (dict(name="x", law=3), "law must be a function"),
        (dict(name="x", law=sliding_mode, n_state=-1), "n_state must be a whole number"),
        (dict(name="x", law=sliding_mode, params={"K": [np.nan]}), "parameter K: the default must be finite"),
        (dict(name="x", law=sliding_mode, params={"K": 1.0}, free=("L",)), "free names L"),
    ],
)
def test_a_law_that_cannot_be_one_is_refused_when_it_is_made(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ControlLaw(**kwargs)


# ----------------------------------------------------------------------------- the law, in C


@pytest.fixture(scope="module")
def exported_smc(tmp_path_factory):
    return export_controller(tmp_path_factory.mktemp("smc") / "smc", SMC, VP, design="vp", steps=300).out


@needs_cc
def test_the_exported_sliding_mode_law_compiles_clean_and_replays_the_compiled_one(exported_smc):
    import subprocess

    for src in ("rprs_smc.c", "example.c"):
        r = subprocess.run(["cc", *WARNING_FLAGS, "-c", src], cwd=exported_smc, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    header = (exported_smc / "rprs_smc.h").read_text()
    assert "#define RPRS_SMC_N_STATE 0" in header and "test_user_law.sliding_mode" in header
    subprocess.run(["make", "-s", "-C", str(exported_smc)], check=True, capture_output=True)
    out = subprocess.run(["./example", "-q"], cwd=exported_smc, capture_output=True, text=True, check=True).stdout
    worst = float(out.rsplit(" ", 1)[1])
    assert out.startswith("300 steps, 0 not ok") and worst < 1e-12, out


@needs_cc
@pytest.mark.parametrize("plant", ["casadi", "mujoco"])
def test_the_exported_sliding_mode_law_in_the_loop_is_the_compiled_law(exported_smc, plant):
    law = load_law(exported_smc, "smc", VP)
    kw = dict(plant=plant, duration=3.0, seed=2)
    here, builtin = simulate(Polygon(), SMC, VP, law=law, **kw), simulate(Polygon(), SMC, VP, **kw)
    assert dict(law.status_counts) == {"ok": here.steps} and here.controller == "smc"
    assert here.kappa_rms_mm == pytest.approx(builtin.kappa_rms_mm, rel=1e-9)
    assert here.rho is not None and builtin.rho is not None
    assert np.abs(here.rho - builtin.rho).max() <= 1e-9 * np.abs(builtin.rho).max()


@pytest.fixture(scope="module")
def exported_pc(tmp_path_factory):
    return export_controller(tmp_path_factory.mktemp("pc") / "pc", "pc", W3, design="paper-W3", steps=10).out


@needs_cc
@pytest.mark.parametrize("plant", ["casadi", "mujoco"])
def test_the_exported_law_in_the_compiled_loop_is_the_python_stepped_loop_to_1e_12(exported_pc, plant):
    law = load_law(exported_pc, "pc", W3)
    kw = dict(plant=plant, duration=4.0, seed=5)
    in_c = simulate(Circle(), "pc", W3, law=law, **kw)
    in_python = simulate(Circle(), "pc", W3, law=law.stepped(), mujoco_loop="python", **kw)
    assert in_c.steps == in_python.steps == 4000
    assert in_c.kappa_rms_mm == pytest.approx(in_python.kappa_rms_mm, rel=1e-12, abs=0)
    assert in_c.phi_rms_deg == pytest.approx(in_python.phi_rms_deg, rel=1e-12, abs=0)
    assert in_c.mu is not None and in_python.mu is not None and np.abs(in_c.mu - in_python.mu).max() < 1e-12
    assert in_c.eta is not None and in_python.eta is not None and np.abs(in_c.eta - in_python.eta).max() < 1e-9


# ----------------------------------------------------------------------------- the command line

LAW_FILE = textwrap.dedent(
    '''
    import casadi as ca
    from rprs.control import ControlLaw

    def sliding_mode(t):
        """Sliding-mode control with a boundary layer."""
        e, de = t.mu_r - t.mu, t.dmu_r - t.dmu
        s = de + t.p["Lam"] * e
        return t.M @ (t.ddmu_r + t.p["Lam"] * de + t.p["K"] * ca.tanh(s / t.p["phi"])) + t.C_dmu + t.g

    SMC = ControlLaw("smc", sliding_mode, {"Lam": [20.0] * 6, "K": [2.0] * 6, "phi": [0.05] * 6})
    '''
)


@pytest.fixture
def law_file(tmp_path):
    f = tmp_path / "mylaws.py"
    f.write_text(LAW_FILE)
    os.chmod(f, 0o644)
    os.chmod(tmp_path, 0o755)
    return f


def test_the_cli_runs_a_law_from_the_users_own_file(law_file):
    r = rprs("simulate", "--path", "circle", "--design", "paper-W3", "--controller", f"{law_file}:SMC")
    r2 = rprs("simulate", "--path", "circle", "--design", "paper-W3", "--controller", f"{law_file}:SMC", "--json")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("SMC on the circle (casadi): kappa_rms = ")
    out = strict_json(r2.stdout)
    assert out["controller"] == "smc" and out["kappa_rms_mm"] == pytest.approx(
        simulate(Circle(), SMC, W3).kappa_rms_mm, rel=1e-12
    )


@needs_cc
def test_the_cli_exports_a_users_law_and_runs_it_in_the_mujoco_loop(law_file, tmp_path):
    out = tmp_path / "smc-c"
    r = rprs("export-controller", "--controller", f"{law_file}:SMC", "--param", "K=3", "--design", "vp", "--out", out)
    assert r.returncode == 0, r.stderr
    assert "wrote the SMC law of design vp" in r.stdout and "K = 3" in r.stdout
    sim = ("simulate", "--path", "polygon", "--design", "vp", "--duration", "2", "--json", "--controller-lib", out)
    r = rprs(*sim, "--controller", "smc", "--plant", "mujoco")
    assert r.returncode == 0, r.stderr
    got = strict_json(r.stdout)
    want = simulate(Polygon(), SMC, VP, plant="mujoco", duration=2.0, gains={"K": 3.0})
    assert got["controller"] == "smc" and got["controller_lib"]["status_counts"] == {"ok": 2000}
    assert got["kappa_rms_mm"] == pytest.approx(want.kappa_rms_mm, rel=1e-9)


@pytest.mark.parametrize(
    "spec,message",
    [
        ("{f}:NOPE", "defines no ControlLaw 'NOPE' \\(it defines SMC\\)"),
        ("{d}/missing.py:SMC", "no such file"),
        ("lqr", "give ctc, pcwo, pc or FILE.py:NAME"),
    ],
)
def test_the_cli_refuses_a_law_it_cannot_load_in_one_line(law_file, spec, message):
    r = rprs("simulate", "--path", "circle", "--controller", spec.format(f=law_file, d=law_file.parent))
    assert r.returncode == 2 and len(errors(r)) == 1 and "Traceback" not in r.stderr
    assert re.search(message, r.stderr), r.stderr


def test_the_cli_never_runs_a_law_file_another_user_could_change(law_file):
    os.chmod(law_file, os.stat(law_file).st_mode | stat.S_IWOTH)
    r = rprs("simulate", "--path", "circle", "--controller", f"{law_file}:SMC")
    assert r.returncode == 2 and "writable by" in r.stderr and "only your own law files are run" in r.stderr
    os.chmod(law_file, 0o644)
    law_file.write_text(LAW_FILE + "\nraise RuntimeError('boom')\n")
    r = rprs("simulate", "--path", "circle", "--controller", f"{law_file}:SMC")
    assert r.returncode == 2 and "raised RuntimeError: boom" in r.stderr and "Traceback" not in r.stderr


# ----------------------------------------------------------------------------- batches


def test_a_users_law_runs_in_a_batch_on_a_process_pool_with_the_numbers_of_one_run():
    from rprs.control import RunSpec, run_batch

    specs = [
        RunSpec(controller=law, path=Polygon(), geometry=VP, duration=1.0, seed=seed, labels=(("seed", seed),))
        for law in (SMC, "pc")
        for seed in (1, 2)
    ]
    runs = run_batch(specs, workers=2, progress=False)
    df = runs.to_pandas()
    assert list(df.controller) == ["smc", "smc", "pc", "pc"]
    for spec, run in zip(specs, runs):
        alone = simulate(Polygon(), spec.controller, VP, duration=1.0, seed=spec.seed)
        assert run.summary["kappa_rms_mm"] == alone.kappa_rms_mm
    assert len(runs.where(controller="smc")) == 2
