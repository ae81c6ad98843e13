"""The exported C law: it compiles clean, needs nothing but libm, is the built-in law, and fails safely.

The built-in law's numbers come from the fused, compiled closed loop (``plants.ClosedLoop``); the
C law's from the exported sources built by the system compiler. They share only the symbolic
model, so agreement to 1e-12 is agreement of two different programs.
"""

import errno
import hashlib
import json
import math
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from conftest import VP, W3, errors, rprs, strict_json
from rprs.control.export import WARNING_FLAGS, export_controller
from rprs.control.exported import load_law
from rprs.control.isolated import simulate_isolated
from rprs.control.laws import CONTROLLERS, TS, Gains
from rprs.control.recording import recorded_run
from rprs.dynamics.params import TABLE2

DESIGN_NAMES = {"vp": VP, "paper-W3": W3}
CASES = [(c, d) for d in DESIGN_NAMES for c in CONTROLLERS]
LIBM = {"sin", "cos", "sincos", "sqrt", "tan", "atan2", "atan", "asin", "acos", "tanh", "exp", "log", "pow", "fabs"}

needs_cc = pytest.mark.skipif(shutil.which("cc") is None, reason="needs the system C compiler (cc)")


def rel_error(a, b):
    """Largest difference per component over the run, relative to that component's largest magnitude."""
    a, b = np.asarray(a), np.asarray(b)
    scale = np.max(np.abs(b), axis=0)
    return float(np.max(np.max(np.abs(a - b), axis=0) / np.where(scale > 0, scale, 1.0)))


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    """Every controller exported for two designs, each into its own folder (recorded reference included)."""
    base = tmp_path_factory.mktemp("exports")
    return {(c, d): export_controller(base / f"{c}_{d}", c, DESIGN_NAMES[d], design=d).out for c, d in CASES}


@pytest.fixture(scope="module")
def recordings():
    """The built-in law's closed loops, as the law saw them (noise on, seed 0), 2000 steps each."""
    return {(c, d): recorded_run(c, DESIGN_NAMES[d]) for c, d in CASES}


@needs_cc
@pytest.mark.parametrize("controller,design", CASES)
def test_it_compiles_with_the_warning_flags_and_the_example_reproduces_the_builtin_efforts(exports, controller, design):
    folder = exports[controller, design]
    for src in (f"rprs_{controller}.c", "example.c"):
        r = subprocess.run(["cc", *WARNING_FLAGS, "-c", src], cwd=folder, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    # Nothing but libm: the law's object file calls no allocator, no stdio, not even memcpy.
    nm = shutil.which("nm")
    if nm:
        undefined = set(
            subprocess.run(
                [nm, "-u", f"rprs_{controller}.o"], cwd=folder, capture_output=True, text=True, check=True
            ).stdout.split()
        ) - {"U"}
        assert undefined <= LIBM, undefined - LIBM
    r = subprocess.run(
        ["cc", "-o", "example", "example.o", f"rprs_{controller}.o", "-lm"], cwd=folder, capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    out = subprocess.run(["./example"], cwd=folder, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert len(lines) == 2001 and lines[0].split()[:2] == ["0", "0"] and len(lines[0].split()) == 14
    last = re.search(r"(\d+) steps, (\d+) not ok; .* difference (\S+)", lines[-1])
    assert last and last[1] == "2000" and last[2] == "0"
    assert float(last[3]) <= 1e-12


@needs_cc
@pytest.mark.parametrize("controller,design", CASES)
def test_over_2000_closed_loop_steps_the_c_law_is_the_builtin_law(exports, recordings, controller, design):
    from rprs.dynamics.equations import library

    rec = recordings[controller, design]
    law = load_law(exports[controller, design], controller, DESIGN_NAMES[design])
    law.reset()
    n = len(rec["tau"])
    tau, eta, rho, codes = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6)), np.empty(n, int)
    for k in range(n):
        tau[k], eta[k] = law.step(rec["mu_meas"][k], rec["dmu_meas"][k], rec["ref"][k])
        rho[k], codes[k] = law.last_rho, law.last_status
    assert n == 2000 and np.all(codes == 0)
    assert rel_error(tau, rec["tau"]) <= 1e-12
    if controller == "pc":
        assert rel_error(eta, rec["eta"]) <= 1e-12 and np.max(np.abs(rec["eta"])) > 0
    else:
        assert np.all(eta == 0) and np.all(rec["eta"] == 0)
    # rho = J^-T tau at the measured pose, from the model library's own compiled joint_efforts.
    je = library().functions["joint_efforts"]
    want = np.array(
        [np.asarray(je(m, t, DESIGN_NAMES[design].vector())).ravel() for m, t in zip(rec["mu_meas"], rec["tau"])]
    )
    assert rel_error(rho, want) <= 1e-12
    # The integrators, summed independently: E = sum Ts e, Z = sum Ts xi (SPEC section 5).
    e = rec["ref"][:, :6] - rec["mu_meas"]
    de = rec["ref"][:, 6:12] - rec["dmu_meas"]
    lam = Gains().Lam if controller != "ctc" else 0.0
    E = np.vstack([np.zeros(6), np.cumsum(TS * e, axis=0)])
    xi = de + 2 * lam * e + lam**2 * E[:-1]
    Z = np.sum(TS * xi, axis=0)
    np.testing.assert_allclose(law.state, np.r_[E[-1], Z], rtol=1e-12, atol=1e-12 * np.max(np.abs(Z)))


@needs_cc
def test_the_comparison_can_fail_a_law_with_another_estimate_is_told_apart(tmp_path, recordings):
    rec = recordings["pc", "vp"]
    folder = export_controller(tmp_path, "pc", VP, estimate_scale=0.8, steps=10).out
    law = load_law(folder, "pc", VP)
    law.reset()
    tau = np.array([law.step(m, d, r)[0] for m, d, r in zip(rec["mu_meas"], rec["dmu_meas"], rec["ref"])])
    assert rel_error(tau, rec["tau"]) > 1e-3


@needs_cc
def test_a_singular_j_and_non_finite_inputs_return_non_zero_and_never_a_nan(exports):
    from rprs.dynamics import model

    law = load_law(exports["pc", "vp"], "pc", VP)
    m = model(VP)
    dmu = np.array([0.01, -0.02, 0.0, 0.1, 0.0, -0.05])

    def call(mu, dmu=dmu, ref=None, state=None):
        law.reset()
        if state is not None:
            law._state[:] = state
        before = law.state
        ref = np.r_[np.asarray(mu) + 1e-3, np.zeros(12)] if ref is None else ref
        tau, eta = law.step(np.asarray(mu, float), dmu, ref)
        return law.last_status, tau, law.last_rho, before, law.state

    # At zero orientation, s = 0 exactly where |P_xy| = r (SPEC section 1): J is singular there.
    singular = [VP.r, 0.0, 0.2, 0.0, 0.0, 0.0]
    assert abs(float(m.singularity(np.array(singular)))) < 1e-12
    code, tau, rho, before, after = call(singular)
    assert code == 2 and np.all(np.isfinite(tau)) and np.any(tau != 0) and np.all(rho == 0)
    assert not np.array_equal(before, after)  # tau is the law's, and the law's integrators advanced
    # A little way off it, J is regular: the same call gives the joint efforts.
    code, tau, rho, *_ = call([0.9 * VP.r, 0.0, 0.2, 0.0, 0.0, 0.0])
    assert code == 0 and np.all(np.isfinite(rho)) and np.any(rho != 0)
    # Not finite inputs: nothing is computed, nothing is NaN, the state is kept.
    good = [0.0, 0.0, 0.2, 0.0, 0.0, 0.0]
    for bad in (
        {"mu": [np.nan, 0, 0.2, 0, 0, 0]},
        {"dmu": np.r_[0, np.inf, 0, 0, 0, 0]},
        {"ref": np.r_[good, np.nan, np.zeros(11)]},
        {"state": np.r_[np.zeros(11), np.nan]},
    ):
        code, tau, rho, before, after = call(bad.get("mu", good), bad.get("dmu", dmu), bad.get("ref"), bad.get("state"))
        assert code == 1 and np.all(tau == 0) and np.all(rho == 0), bad
        np.testing.assert_array_equal(before, after)
    # A measured pose that is not one of the robot's (the links cannot reach that high): the IK is
    # undefined, the model is NaN there, and the C law says so instead of passing the NaN on.
    code, tau, rho, before, after = call([0.0, 0.0, 0.6, 0.0, 0.0, 0.0])
    assert code == 3 and np.all(tau == 0) and np.all(rho == 0)
    np.testing.assert_array_equal(before, after)


@needs_cc
def test_load_law_refuses_another_controller_design_period_estimate_or_edited_sources(exports, tmp_path):
    folder = exports["pc", "vp"]
    with pytest.raises(ValueError, match="design vp"):
        load_law(folder, "pc", W3)
    with pytest.raises(ValueError, match="not the pcwo law"):
        load_law(folder, "pcwo", VP)
    with pytest.raises(ValueError, match="Ts = 0.001 s"):
        load_law(folder, "pc", VP, Ts=2e-3)
    with pytest.raises(ValueError, match="estimate is 0.9 x the inertia of vp"):
        load_law(folder, "pc", VP, p_hat=TABLE2.scaled(0.8).vector())
    edited = tmp_path / "edited"
    shutil.copytree(folder, edited)
    src = edited / "rprs_pc.c"
    src.write_text(src.read_text().replace("1.0800000000000001e+00", "1.0900000000000001e+00", 1))
    with pytest.raises(ValueError, match="changed since it was exported"):
        load_law(edited, "pc", VP)
    # The harness refuses to run a law at another period or for another controller than its own.
    from rprs.control import Polygon, simulate

    law = load_law(folder, "pc", VP)
    with pytest.raises(ValueError, match="pc law"):
        simulate(Polygon(), "pcwo", VP, duration=0.01, law=law)


@needs_cc
def test_the_done_when_export_make_example_and_the_builtin_kappa(tmp_path):
    out = tmp_path / "pc"
    r = rprs("export-controller", "--controller", "pc", "--design", "vp", "--out", out, "--json")
    assert r.returncode == 0, r.stderr
    info = strict_json(r.stdout)
    assert set(info["files"]) == {"rprs_pc.c", "rprs_pc.h", "Makefile", "example.c", "reference.csv", "rprs_pc.json"}
    assert info["flops"]["total"] > 1000 and info["gains"] == {"K": 10.0, "Lam": 2.0, "Gamma": 10.0}
    header = (out / "rprs_pc.h").read_text()
    from rprs import __version__

    assert f"rprs {__version__}" in header and "Gamma = 10.0" in header and "estimate scale  0.9" in header
    assert "int rprs_pc_step(const double mu_meas[6], const double dmu_meas[6], const double ref[18]," in header
    if shutil.which("make"):
        made = subprocess.run(["make", "-C", str(out)], capture_output=True, text=True)
        assert made.returncode == 0, made.stderr
        run = subprocess.run(["./example", "-q"], cwd=out, capture_output=True, text=True)
        assert run.returncode == 0 and "2000 steps, 0 not ok" in run.stdout
    args = [
        "simulate",
        "--path",
        "polygon",
        "--design",
        "vp",
        "--controller",
        "pc",
        "--no-noise",
        "--duration",
        "20",
        "--json",
    ]
    builtin = strict_json(rprs(*args).stdout)
    r = rprs(*args, "--controller-lib", out)
    assert r.returncode == 0, r.stderr
    exported = strict_json(r.stdout)
    assert exported["steps"] == builtin["steps"] == 20000
    assert exported["controller_lib"]["status_counts"] == {"ok": 20000}
    assert math.isclose(exported["kappa_rms_mm"], builtin["kappa_rms_mm"], rel_tol=1e-9)
    assert math.isclose(exported["phi_rms_deg"], builtin["phi_rms_deg"], rel_tol=1e-9)


@needs_cc
@pytest.mark.slow
def test_the_whole_polygon_with_the_exported_law_gives_the_builtin_kappa(tmp_path):
    out = tmp_path / "pc"
    assert rprs("export-controller", "--controller", "pc", "--design", "vp", "--out", out).returncode == 0
    args = ["simulate", "--path", "polygon", "--design", "vp", "--controller", "pc", "--no-noise", "--json"]
    builtin = strict_json(rprs(*args).stdout)
    exported = strict_json(rprs(*args, "--controller-lib", out).stdout)
    assert exported["steps"] == 120000
    assert math.isclose(exported["kappa_rms_mm"], builtin["kappa_rms_mm"], rel_tol=1e-9)


def test_gains_of_the_controller_are_baked_in_and_stated(tmp_path):
    r = rprs(
        "export-controller",
        "--controller",
        "ctc",
        "--kp",
        "64",
        "--kd",
        "16",
        "--design",
        "vp",
        "--steps",
        "10",
        "--out",
        tmp_path,
        "--json",
    )
    assert r.returncode == 0, r.stderr
    assert strict_json(r.stdout)["gains"] == {"KP": 64.0, "KD": 16.0}
    header = (tmp_path / "rprs_ctc.h").read_text()
    assert "KP = 64.0 1/s^2, KD = 16.0 1/s" in header
    manifest = strict_json((tmp_path / "rprs_ctc.json").read_text())
    assert manifest["gains_vector"] == [64.0] * 6 + [16.0] * 6 + [0.0] * 18


@pytest.mark.parametrize(
    "flags,what",
    [
        (["--controller", "lqr"], "give ctc, pcwo, pc or FILE.py:NAME"),
        (["--controller", "pc", "--gains", "10", "-2", "10"], "must not be negative"),
        (["--controller", "ctc", "--kp", "-1"], "must not be negative"),
        (["--controller", "pc", "--kp", "100"], "--kp is a gain of ctc"),
        (["--controller", "ctc", "--gains", "10", "2", "10"], "CTC takes --kp KP --kd KD"),
        (["--controller", "pcwo", "--gains", "10", "2", "10"], "no GAMMA"),
        (["--controller", "pc", "--gains", "10", "2"], "K LAM GAMMA"),
        (["--controller", "pc", "--ts", "0.5"], "--ts"),
        # A billion steps would be ~1 TB of reference.csv: bounded when the flags are read, with the reason.
        (["--controller", "pc", "--steps", "1_000_000_000"], "1 to 120000 steps (the whole polygon at 1 ms)"),
    ],
)
def test_bad_flags_exit_2_with_one_line(tmp_path, flags, what):
    r = rprs("export-controller", *flags, "--out", tmp_path / "out")
    assert r.returncode == 2, r.stderr
    assert what in r.stderr and len(errors(r)) == 1
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_an_unwritable_dir_is_refused_before_anything_is_generated(tmp_path):
    # A design whose links cannot reach the polygon's start: generating would exit 1 (the
    # recorded run cannot start); checking the folder first exits 2.
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    short = ["--controller", "pc", "--design", "vp", "--l", "0.03"]
    r = rprs("export-controller", *short, "--out", blocker / "sub")
    assert r.returncode == 2 and "a-file" in r.stderr and len(errors(r)) == 1
    r = rprs("export-controller", *short, "--out", tmp_path / "ok" / "deeper")
    assert r.returncode == 1 and "reference run" in r.stderr
    # A failed first export leaves no folder, not even the empty ones the check of --out made.
    assert not (tmp_path / "ok").exists()


@needs_cc
def test_a_damaged_cached_library_is_built_again(exports, tmp_path, monkeypatch, capfd):
    from rprs.control.exported import build_library

    monkeypatch.setenv("RPRS_CACHE_DIR", str(tmp_path))
    folder = exports["pcwo", "vp"]
    cached = tmp_path / build_library(folder, "pcwo").name  # what is loaded is a private copy of it
    assert cached.is_file()
    cached.write_bytes(b"\x00garbage" * 100)
    law = load_law(folder, "pcwo", VP)
    assert "moved aside" in capfd.readouterr().err and list(tmp_path.glob("*.bad-*"))
    law.reset()
    tau, _ = law.step(np.array([0.0, 0, 0.2, 0, 0, 0]), np.zeros(6), np.r_[0.0, 0, 0.2, np.zeros(15)])
    assert law.last_status == 0 and np.all(np.isfinite(tau))


def test_a_design_files_inertia_is_what_the_estimate_scales(tmp_path):
    from rprs.dynamics.designfile import DesignFile
    from rprs.dynamics.params import Inertia

    design = tmp_path / "heavy.json"
    DesignFile(VP, inertia=Inertia(m_p=2.0)).save(design)
    out = tmp_path / "out"
    r = rprs("export-controller", "--controller", "pc", "--design", design, "--steps", "10", "--out", out)
    assert r.returncode == 0, r.stderr
    manifest = strict_json((out / "rprs_pc.json").read_text())
    assert manifest["p_hat"] == Inertia(m_p=2.0).scaled(0.9).vector().tolist()
    assert "m_p      1.8" in (out / "rprs_pc.h").read_text()
    # The same geometry with Table 2's inertia is another model estimate: refused, not run.
    r = rprs(
        "simulate",
        "--path",
        "polygon",
        "--design",
        "vp",
        "--controller",
        "pc",
        "--duration",
        "0.01",
        "--controller-lib",
        out,
    )
    assert r.returncode == 2 and "model estimate" in r.stderr and len(errors(r)) == 1


# ----------------------------------------------------------------------------- what is built and run, and how


@pytest.fixture(scope="module")
def small_pc(tmp_path_factory):
    """The PC law of vp with a 10-step reference (its C is that of the 2000-step export: one library)."""
    return export_controller(tmp_path_factory.mktemp("small") / "pc", "pc", VP, design="vp", steps=10).out


def copy_of(folder, to):
    shutil.copytree(folder, to)
    return to


def rewrite_sources(folder, c_text: str, h_text: str = "/* no constants */\n", **manifest_changes):
    """Replace the law's sources and give the manifest their new hashes, as someone editing it would."""
    (folder / "rprs_pc.c").write_text(c_text)
    (folder / "rprs_pc.h").write_text(h_text)
    m = json.loads((folder / "rprs_pc.json").read_text())
    m["files"] = {n: hashlib.sha256((folder / n).read_bytes()).hexdigest() for n in ("rprs_pc.c", "rprs_pc.h")}
    m.update(manifest_changes)
    (folder / "rprs_pc.json").write_text(json.dumps(m))


def other_user() -> int:
    """The uid of a user other than this one, created with useradd when running as root (as CI does)."""
    import pwd

    if os.geteuid() != 0:
        pytest.skip("needs root, to create another user (useradd) and give a folder to it; CI runs as root")
    name = "rprs-other"
    try:
        return pwd.getpwnam(name).pw_uid
    except KeyError:
        pass
    if shutil.which("useradd") is None:
        pytest.skip("needs useradd, to create another user")
    subprocess.run(["useradd", "--no-create-home", "--shell", "/usr/sbin/nologin", name], capture_output=True)
    return pwd.getpwnam(name).pw_uid  # created here, or by a test running beside this one


SIM = ["simulate", "--path", "polygon", "--design", "vp", "--controller", "pc", "--duration", "0.01"]


@needs_cc
def test_a_folder_or_file_that_others_can_write_or_that_is_a_link_is_refused(small_pc, tmp_path):
    # (file in the folder, or "" for the folder itself; its mode; who could write it)
    cases = [("", 0o777, "others"), ("", 0o775, "its group"), ("rprs_pc.c", 0o666, "others")]
    cases += [("rprs_pc.h", 0o664, "its group"), ("rprs_pc.json", 0o646, "others")]
    for i, (name, mode, who) in enumerate(cases):
        folder = copy_of(small_pc, tmp_path / f"case{i}")
        os.chmod(folder / name, mode)
        with pytest.raises(ValueError, match=f"{re.escape(str(folder / name))} is writable by {who}"):
            load_law(folder, "pc", VP)
    # A symbolic link, even to the exported file itself, is not read: what is checked is what is built.
    linked = copy_of(small_pc, tmp_path / "linked")
    (linked / "rprs_pc.h").rename(tmp_path / "rprs_pc.h")
    (linked / "rprs_pc.h").symlink_to(tmp_path / "rprs_pc.h")
    with pytest.raises(ValueError, match="rprs_pc.h is a symbolic link"):
        load_law(linked, "pc", VP)
    # The command: exit 2, one line naming the path.
    r = rprs(*SIM, "--controller-lib", tmp_path / "case0")
    assert r.returncode == 2 and len(errors(r)) == 1 and f"{tmp_path / 'case0'} is writable by others" in r.stderr


@needs_cc
def test_a_folder_or_file_of_another_user_is_refused(small_pc, tmp_path):
    uid = other_user()
    theirs = copy_of(small_pc, tmp_path / "theirs")
    os.chown(theirs, uid, -1)
    with pytest.raises(ValueError, match=f"{re.escape(str(theirs))} belongs to another user"):
        load_law(theirs, "pc", VP)
    os.chown(theirs, 0, -1)
    os.chown(theirs / "rprs_pc.c", uid, -1)
    with pytest.raises(ValueError, match=f"{re.escape(str(theirs / 'rprs_pc.c'))} belongs to another user"):
        load_law(theirs, "pc", VP)
    r = rprs(*SIM, "--controller-lib", theirs, "--json")
    assert r.returncode == 2 and len(errors(r)) == 1 and "belongs to another user" in r.stderr
    assert strict_json(r.stdout)["exit"] == 2


@needs_cc
def test_the_sizes_are_the_librarys_and_a_manifest_that_says_otherwise_is_refused(small_pc, tmp_path):
    law = load_law(small_pc, "pc", VP)
    assert law.sizes["n_state"] == 12 and law.state.shape == (12,)
    m = json.loads((small_pc / "rprs_pc.json").read_text())
    assert law.sizes == m["sizes"]
    # A zero-length state in the manifest once let the law write past the buffer (and SIGSEGV).
    edited = copy_of(small_pc, tmp_path / "edited")
    m["sizes"] = {**m["sizes"], "n_state": 0}
    (edited / "rprs_pc.json").write_text(json.dumps(m))
    with pytest.raises(ValueError, match=r"gives the sizes .*'n_state': 0.* has .*'n_state': 12"):
        load_law(edited, "pc", VP)
    r = rprs(*SIM, "--controller-lib", edited, "--json")
    assert r.returncode == 2 and len(errors(r)) == 1 and "n_state" in r.stderr
    assert strict_json(r.stdout)["ok"] is False
    # The library's own size is checked too: a state the wrapper does not have is not allocated.
    odd = copy_of(small_pc, tmp_path / "odd")
    src = (small_pc / "rprs_pc.c").read_text()
    rewrite_sources(
        odd,
        src.replace("int rprs_pc_n_state(void) { return RPRS_PC_N_STATE; }", "int rprs_pc_n_state(void) { return 3; }"),
        (small_pc / "rprs_pc.h").read_text(),
    )
    assert "return 3;" in (odd / "rprs_pc.c").read_text()
    with pytest.raises(ValueError, match="a state of 3 doubles"):
        load_law(odd, "pc", VP)
    # An export of the first format (sizes from the manifest only) is refused, with what to do.
    old = copy_of(small_pc, tmp_path / "old")
    (old / "rprs_pc.json").write_text(json.dumps({**m, "format": "rprs-controller/1"}))
    with pytest.raises(ValueError, match="rprs-controller/1.*export the law again"):
        load_law(old, "pc", VP)


CRASHING_LAW = """#include "rprs_pc.h"
void rprs_pc_reset(double state[12]) { int i; for (i = 0; i < 12; ++i) state[i] = 0; }
int rprs_pc_step(const double mu[6], const double dmu[6], const double ref[18], double state[12], double tau[6],
                 double rho[6]) {
  (void)mu; (void)dmu; (void)ref; (void)state; (void)tau; (void)rho;
  *(volatile double *)0 = 1.0;  /* a bug of the law's own: SIGSEGV */
  return 0;
}
void rprs_pc_last_eta(double eta[6]) { int i; for (i = 0; i < 6; ++i) eta[i] = 0; }
int rprs_pc_n_state(void) { return 12; }
int rprs_pc_sz_w(void) { return SZ_W; }
"""


@needs_cc
def test_a_law_that_crashes_ends_in_one_line_and_exit_3_not_in_a_signal(small_pc, tmp_path):
    folder = copy_of(small_pc, tmp_path / "crashes")
    sz_w = json.loads((folder / "rprs_pc.json").read_text())["sizes"]["sz_w"]
    rewrite_sources(folder, CRASHING_LAW.replace("SZ_W", str(sz_w)))
    r = rprs(*SIM, "--controller-lib", folder, "--json")
    assert r.returncode == 3, (r.returncode, r.stderr)
    out = strict_json(r.stdout)
    assert out["ok"] is False and out["exit"] == 3 and out["completed"] is False and "SIGSEGV" in out["error"]
    assert len(errors(r)) == 1 and "the controller library crashed (SIGSEGV)" in errors(r)[0]
    assert "Traceback" not in r.stderr


@needs_cc
def test_the_law_in_a_child_process_gives_the_numbers_of_the_law_in_this_one(small_pc):
    from dataclasses import replace

    from rprs.control import Polygon, simulate
    from rprs.dynamics.kinematics import ReachError

    law = load_law(small_pc, "pc", VP)
    here = simulate(Polygon(), "pc", VP, duration=0.05, law=law, seed=3)
    counts, state = dict(law.status_counts), law.state
    law.reset()
    there = simulate_isolated(Polygon(), "pc", VP, duration=0.05, law=law, seed=3)
    assert here.tau is not None and there.tau is not None and here.mu is not None and there.mu is not None
    assert np.array_equal(there.tau, here.tau) and np.array_equal(there.mu, here.mu)
    assert there.kappa_rms_mm == here.kappa_rms_mm
    # What the law counted and where it ended come back from the child.
    assert dict(law.status_counts) == counts == {"ok": 50} and np.array_equal(law.state, state)
    # So does an exception, whole (ReachError's violations included).
    with pytest.raises(ReachError) as e:
        simulate_isolated(Polygon(), "pc", replace(VP, l=0.03), duration=0.05, law=law)
    assert e.value.violations


@needs_cc
def test_a_failed_export_leaves_the_earlier_one_byte_for_byte_and_a_failed_first_one_nothing(tmp_path, monkeypatch):
    import rprs.util.files

    out = tmp_path / "law"
    export_controller(out, "pc", VP, design="vp", steps=10)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    calls = []

    def disk_full_after_the_first_file(write):
        def failing(path, data):
            calls.append(path)
            if len(calls) > 1:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
            return write(path, data)

        return failing

    for name in ("write_bytes", "write_text"):  # whichever the export writes with
        monkeypatch.setattr(rprs.util.files, name, disk_full_after_the_first_file(getattr(rprs.util.files, name)))
    with pytest.raises(OSError, match="No space left"):
        export_controller(out, "pc", VP, design="vp", estimate_scale=0.5, steps=10)  # another law
    assert len(calls) == 2
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["law"]  # no staging folder left beside it
    calls.clear()
    with pytest.raises(OSError, match="No space left"):
        export_controller(tmp_path / "first", "pc", VP, design="vp", steps=10)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["law"]


@needs_cc
def test_an_export_replaces_only_an_earlier_export_and_keeps_the_other_laws(tmp_path):
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "todo.txt").write_text("mine")
    r = rprs("export-controller", "--controller", "pc", "--design", "vp", "--steps", "10", "--out", notes)
    assert r.returncode == 2 and len(errors(r)) == 1 and "todo.txt, which no export wrote" in r.stderr
    assert [p.name for p in notes.iterdir()] == ["todo.txt"]
    # Into a folder of the PC law (built with make, say), CTC: the PC law stays, byte for byte, and loads.
    out = tmp_path / "laws"
    export_controller(out, "pc", VP, design="vp", steps=10)
    (out / "example").write_bytes(b"a build of the PC example")
    pc = {n: (out / n).read_bytes() for n in ("rprs_pc.c", "rprs_pc.h", "rprs_pc.json")}
    done = export_controller(out, "ctc", VP, design="vp", steps=10)
    assert {n: (out / n).read_bytes() for n in pc} == pc
    assert not (out / "example").exists()  # the PC example's build is not the CTC example's
    assert sorted(p.name for p in out.iterdir()) == sorted([*done.files, *pc])
    assert load_law(out, "pc", VP).sizes["n_state"] == 12


@needs_cc
def test_the_manifest_names_the_robot_and_one_without_a_robot_is_the_3rprs(small_pc, tmp_path):
    m = json.loads((small_pc / "rprs_pc.json").read_text())
    assert m["robot"] == "rprs" and "shift_z" not in m["reference"]  # the 3-RPRS's paths are SPEC's own
    # An export from before the robots were named: the manifest (which no hash covers) has no "robot".
    older = copy_of(small_pc, tmp_path / "older")
    (older / "rprs_pc.json").write_text(json.dumps({k: v for k, v in m.items() if k != "robot"}))
    assert load_law(older, "pc", VP).manifest.get("robot") is None
    # A robot this rprs does not have is refused, with the field named.
    (older / "rprs_pc.json").write_text(json.dumps({**m, "robot": "delta"}))
    with pytest.raises(ValueError, match="'robot' 'delta' is not a robot of this rprs"):
        load_law(older, "pc", VP)


def test_without_out_the_law_goes_beside_its_design_file(tmp_path):
    # `rprs export-controller --design d.json` (the default controller, PC): into d-pc/ beside the file.
    from rprs.dynamics.designfile import DesignFile

    design = tmp_path / "d.json"
    DesignFile(VP).save(design)
    r = rprs("export-controller", "--design", design, "--steps", "10", "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "d-pc"
    manifest = json.loads((out / "rprs_pc.json").read_text())
    assert manifest["controller"] == "pc" and strict_json(r.stdout)["out"].endswith("d-pc")
    r = rprs("export-controller", "--design", "vp", "--controller", "ctc", "--steps", "10", cwd=tmp_path)
    assert r.returncode == 0 and (tmp_path / "vp-ctc" / "rprs_ctc.c").is_file(), r.stderr
