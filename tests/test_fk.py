"""Forward kinematics: every assembly mode (against the former scalar search), joint logs, and rprs fk --joints-file."""

import math

import numpy as np
import pytest
from fk_reference import _ref_residual, _ref_wrap, reference_fk_all  # noqa: E402  (the oracle)
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from conftest import VP, W3, random_reachable_poses, rprs, strict_json
from rprs.dynamics import forward_kinematics as fkin
from rprs.dynamics import kinematics as kin
from rprs.dynamics.paths import Circle, Polygon


def pose_gap(a, b):
    """Max difference between two poses, angles wrapped."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    d[3:] = _ref_wrap(d[3:])
    return float(np.abs(d).max())


def is_solution(mu, q, geom, lean, tol=1e-9):
    return np.abs(_ref_residual(mu, q, geom, lean)).max() < tol


# ----------------------------------------------------------------------------- fk_all


def test_the_kernel_on_floats_and_on_arrays_and_its_jacobian_against_differences():
    # One text (kinematics.leg_kernel) runs on Python floats and on numpy arrays: the two must agree,
    # the residual must vanish at the IK on every branch, and J on each branch must be the central
    # difference of that branch's IK, and s the CasADi model's det J / det J(home).
    from rprs.dynamics.equations import symbolic_functions

    rng = np.random.default_rng(7)
    mu = np.c_[rng.uniform(-0.06, 0.06, (40, 2)), rng.uniform(0.08, 0.35, 40), rng.uniform(-0.6, 0.6, (40, 3))]
    sol = kin.ik(mu, W3)
    for lean in ((1, 1, 1), (1, -1, 1), (-1, -1, 1)):
        q = np.c_[sol.theta, sol.rho + np.array(lean) * np.sqrt(W3.l**2 - sol.h**2)]  # the joints on that branch
        ev = fkin.evaln(mu, q, lean, W3)
        assert ev.J is not None  # jac=True, the default
        assert np.abs(ev.F).max() < 1e-14
        one = fkin.eval1(mu[3].tolist(), q[3].tolist(), [float(v) for v in lean], W3)
        assert np.allclose(np.array(one[1]), ev.J[3], rtol=1e-13, atol=1e-13)
        h = 1e-6
        for k in (0, 17, 33):
            cols = [
                (
                    fkin.evaln((mu[k] + h * e)[None], q[k], lean, W3).F[0]
                    - fkin.evaln((mu[k] - h * e)[None], q[k], lean, W3).F[0]
                )
                / (2 * h)
                for e in np.eye(6)
            ]
            assert np.allclose(np.stack(cols, axis=1), ev.J[k], rtol=1e-6, atol=1e-6 * np.abs(ev.J[k]).max())
    q = kin.ik(mu, W3).q
    ok, s = fkin.modes_n(mu, q, W3)
    f = symbolic_functions()["singularity"]
    defined = np.isfinite(s)
    want = np.array([float(f(m, W3.vector())) for m in mu[defined]])
    assert np.allclose(s[defined], want, rtol=1e-9, atol=1e-12)


def _assert_same_modes(q, geom):
    ref_poses, ref_modes = reference_fk_all(q, geom)
    sols = fkin.fk_all(q, geom)
    for p, m in zip(ref_poses, ref_modes):
        gaps = [pose_gap(s.pose, p) for s in sols]
        i = int(np.argmin(gaps))
        assert gaps[i] < 1e-7, f"the scalar search found {np.round(p, 6).tolist()} ({m}); fk_all did not"
        assert sols[i].mode.as_dict() == m | {"working": sols[i].mode.working}
    for s in sols:  # anything more must be a distinct, genuine solution
        assert is_solution(s.pose, q, geom, s.mode.lean)
    assert len({tuple(np.round(s.pose, 6)) for s in sols}) == len(sols)
    return sols, ref_poses


@settings(max_examples=20, deadline=None)
@given(st.sampled_from(["paper-W3", "vp"]), st.integers(0, 2**31 - 1), st.sampled_from([0.35, 0.6]))
def test_fk_all_finds_every_mode_the_scalar_search_finds(design, seed, tilt):
    geom = W3 if design == "paper-W3" else VP
    mu = random_reachable_poses(geom, 1, seed=seed, tilt=tilt)[0]
    q = kin.ik(mu, geom).q
    sols, ref = _assert_same_modes(q, geom)
    assert len(sols) >= len(ref) >= 2
    assert sols[0].mode.working and pose_gap(sols[0].pose, mu) < 1e-9


def test_fk_all_keeps_both_modes_about_to_merge_at_the_singularity():
    # Close to s = 0 two modes lie close together, one on each side: fewer than a grid step apart.
    tilt = np.array([0.1, 0.2, -0.1])
    for target in (1e-4, 1e-5, 1e-6):

        def mu_of(lam):
            return np.r_[lam * math.cos(0.7), lam * math.sin(0.7), 0.2, tilt]

        lam = brentq(lambda x, target=target: kin.singularity_measure(mu_of(x), W3) - target, 0.0, 0.2, xtol=1e-15)
        mu = mu_of(lam)
        q = kin.ik(mu, W3).q
        sols = fkin.fk_all(q, W3)
        near = sorted((pose_gap(s.pose, mu), s) for s in sols if pose_gap(s.pose, mu) < 1e-2)
        assert len(near) == 2, f"s = {target:g}: expected the pose and its twin, found {len(near)}"
        assert near[0][0] < 1e-9 and near[0][1].mode.working_side
        twin = near[1][1]
        assert not twin.mode.working_side and twin.mode.det_sign == -near[0][1].mode.det_sign
        assert is_solution(twin.pose, q, W3, twin.mode.lean, 1e-11)


@pytest.mark.parametrize("t", [4.905, 4.91, 4.912, 4.92])
def test_fk_all_where_the_polygon_crosses_the_singular_circle(t):
    # Zero tilt at |P_xy| = r (s within 1e-4 of 0): three modes meet there, micro-radians apart in
    # every link angle, and the pose itself is one of them.
    mu = Polygon()(np.array([t]))[0][0]
    q = kin.ik(mu, W3).q
    sols, ref = _assert_same_modes(q, W3)
    assert min(pose_gap(s.pose, mu) for s in sols) < 1e-8


def test_fk_all_at_the_check_pose_lists_the_eight_modes():
    q = kin.ik([0.05, 0, 0.2, 0, 0, 0], W3).q
    sols, ref = _assert_same_modes(q, W3)
    assert len(sols) == len(ref) == 8
    assert [s.mode.working for s in sols] == [True] + [False] * 7


def _joints_back(pose, q, geom, lean):
    """Max |IK(pose) - q| on the branch lean (rad or m): zero when the pose has the joints q."""
    return float(np.abs(_ref_residual(pose, q, geom, lean)).max())


def test_fk_where_no_closure_changes_sign_says_no_pose_exists():
    # Every arm at theta = 0 with equal strokes: the univariate exists but never changes sign, so
    # there is no bracket to refine (this once crashed in _regula_falsi on an empty array).
    q = np.array([0.0, 0.0, 0.0, 0.5, 0.5, 0.5])
    for geom in (W3, VP):
        assert fkin.fk_all(q, geom) == []
        for mode in ("working", "any"):
            with pytest.raises(fkin.FKError, match="no pose has the joints"):
                fkin.fk(q, geom, mode=mode)


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(["paper-W3", "vp"]), st.integers(0, 2**31 - 1), st.sampled_from([0.2, 0.5]))
def test_fk_of_reachable_joints_gives_a_pose_with_those_joints(design, seed, tilt):
    geom = W3 if design == "paper-W3" else VP
    mu = random_reachable_poses(geom, 1, seed=seed, tilt=tilt)[0]  # reachable by construction
    q = kin.ik(mu, geom).q
    sol = fkin.fk(q, geom)
    assert sol.mode.working
    assert _joints_back(sol.pose, q, geom, (1, 1, 1)) < 1e-10
    assert min(pose_gap(s.pose, mu) for s in fkin.fk_all(q, geom)) < 1e-9


_ANGLE = st.floats(-4 * math.pi, 4 * math.pi, allow_nan=False)
_STROKE = st.floats(-0.05, 0.95, allow_nan=False)  # d_max = 0.884 m on both designs


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(["paper-W3", "vp"]), st.tuples(*[_ANGLE] * 3, *[_STROKE] * 3))
def test_fk_of_any_finite_joints_gives_poses_with_those_joints_or_fkerror(design, q):
    # Arbitrary joints, mostly with no pose: FK finds poses that have them, or says FKError.
    geom = W3 if design == "paper-W3" else VP
    q = np.array(q)
    if not ((q[3:] >= 0) & (q[3:] <= geom.d_max)).all():
        for solve in (fkin.fk_all, fkin.fk):
            with pytest.raises(fkin.FKError, match="stroke d = .* is outside"):
                solve(q, geom)
    else:
        sols = fkin.fk_all(q, geom)
        for s in sols:
            assert _joints_back(s.pose, q, geom, s.mode.lean) < 1e-9
        for mode in ("working", "any"):
            admitted = [s for s in sols if mode == "any" or s.mode.working]
            if admitted:
                sol = fkin.fk(q, geom, mode=mode)
                assert _joints_back(sol.pose, q, geom, sol.mode.lean) < 1e-9
            else:
                with pytest.raises(fkin.FKError, match="no pose has the joints" if not sols else "solution"):
                    fkin.fk(q, geom, mode=mode)


# ----------------------------------------------------------------------------- fk_track


def _ik_log(path, geom, duration, dt=1e-3):
    mu = path(np.arange(0.0, duration, dt))[0]
    return mu, kin.ik(mu, geom).q


def test_fk_track_inverts_the_ik_of_the_vp_circle():
    mu, Q = _ik_log(Circle(orientation_scale=0.2), VP, 100.0)
    track = fkin.fk_track(Q, VP)
    assert track.failed == [] and track.mode_changes == []
    assert np.abs(track.poses - mu).max() < 1e-9
    assert np.nanmax(track.residual) < 1e-10
    assert np.allclose(track.s, kin.singularity_measure(mu, VP), rtol=1e-8, atol=1e-10)
    first, last = track.mode(0), track.mode(len(Q) - 1)
    assert first is not None and last is not None
    assert first.working and last.working and len(track.modes) == 1


def test_fk_track_follows_the_paper_circle_through_the_forward_singularity():
    mu, Q = _ik_log(Circle(), W3, 8.0)
    s = kin.singularity_measure(mu, W3)
    crossings = (np.flatnonzero(np.sign(s[1:]) != np.sign(s[:-1])) + 1).tolist()
    assert len(crossings) == 1 and 4380 <= crossings[0] <= 4395  # SPEC section 6: t ~ 4.39 s
    track = fkin.fk_track(Q, W3)
    assert track.failed == []
    assert track.mode_changes == crossings
    before, after = track.mode(crossings[0] - 1), track.mode(crossings[0])
    assert before is not None and after is not None
    assert before.working and not after.working_side and after.det_sign == -before.det_sign
    assert after.lean == before.lean and after.elevation == before.elevation and after.upright
    assert np.abs(track.poses - mu).max() < 1e-9  # the platform's path, not its mirror across s = 0
    assert track.full_searches > 0  # the crossing was checked against every mode


def test_fk_track_reports_failed_samples_and_resumes_after_them():
    mu, Q = _ik_log(Circle(orientation_scale=0.2), VP, 1.0)
    Q = Q.copy()
    Q[300, 4] = VP.d_max + 0.01  # past the stroke end
    Q[600] = np.nan
    Q[800] = [0, 2.0944, -2.0944, 0.88, 0.88, 0.88]  # no pose closes these legs
    track = fkin.fk_track(Q, VP)
    assert track.failed == [300, 600, 800]
    assert np.isnan(track.poses[track.failed]).all() and np.isnan(track.s[track.failed]).all()
    ok = np.setdiff1d(np.arange(len(Q)), track.failed)
    assert np.abs(track.poses[ok] - mu[ok]).max() < 1e-9
    assert [k for k, _ in track.modes] == [0, 301, 601, 801] and track.mode_changes == []
    assert track.mode(300) is None
    resumed = track.mode(450)
    assert resumed is not None and resumed.working


def test_fk_track_mode_chooses_where_the_log_starts():
    # The polygon starts at |P_xy| = 0.071 m > r on paper-W3: beyond the singularity, no working mode.
    mu, Q = _ik_log(Polygon(), W3, 0.03)
    assert (kin.singularity_measure(mu, W3) < 0).all()
    assert fkin.fk_track(Q, W3).failed == list(range(len(Q)))
    track = fkin.fk_track(Q, W3, start=mu[0], mode="any")
    assert track.failed == [] and np.abs(track.poses - mu).max() < 1e-9
    start = track.mode(0)
    assert start is not None and not start.working_side
    with pytest.raises(ValueError, match="mode"):
        fkin.fk_track(Q, W3, mode="upright")
    with pytest.raises(fkin.FKError, match=r"\(N, 6\)"):
        fkin.fk_track(Q[:, :5], W3)


def test_fk_track_of_unrelated_poses_keeps_the_mode_it_starts_in():
    # No continuity between samples: each is solved on its own, in the mode of the sample before.
    for geom in (W3, VP):
        mu = random_reachable_poses(geom, 40, seed=12, tilt=0.5)
        track = fkin.fk_track(kin.ik(mu, geom).q, geom)
        assert track.failed == [] and track.mode_changes == []
        assert np.abs(track.poses - mu).max() < 1e-9


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.2, 3.0), st.sampled_from([1e-3, 1e-2]))
def test_fk_track_inverts_the_ik_of_any_smooth_reachable_motion(seed, speed, dt):
    # A swing about a reachable pose: mu(t) = mu0 + a sin(w t) + b (1 - cos(2 w t)).
    rng = np.random.default_rng(seed)
    mu0 = random_reachable_poses(VP, 1, seed=seed, tilt=0.4)[0]
    scale = np.r_[0.02, 0.02, 0.02, 0.2, 0.2, 0.2]
    a, b = rng.uniform(-1, 1, 6) * scale, rng.uniform(-0.5, 0.5, 6) * scale
    t = np.arange(0.0, 4.0, dt)
    for _ in range(6):  # shrink the swing until it stays reachable
        mu = mu0 + np.sin(speed * t)[:, None] * a + (1 - np.cos(2 * speed * t))[:, None] * b
        if np.all(kin.ik(mu, VP).reachable):
            break
        a, b = a / 2, b / 2
    assume(bool(np.all(kin.ik(mu, VP).reachable)))
    track = fkin.fk_track(kin.ik(mu, VP).q, VP)
    assert track.failed == [] and track.mode_changes == []
    assert np.abs(track.poses - mu).max() < 1e-9


# ----------------------------------------------------------------------------- rprs fk --joints-file


@pytest.fixture(scope="module")
def joint_log():
    """Half a second of the vp circle: poses, and joints in the file's units (deg, m)."""
    mu, Q = _ik_log(Circle(orientation_scale=0.2), VP, 0.5)
    return mu, np.c_[np.degrees(Q[:, :3]), Q[:, 3:]]


def _write(path, rows, header=True):
    lines = (["TH1,TH2,TH3,D1,D2,D3"] if header else []) + [",".join(repr(float(v)) for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_cli_fk_joints_file_with_its_header_and_without_one(tmp_path, joint_log):
    mu, rows = joint_log
    a = rprs("fk", "--joints-file", _write(tmp_path / "h.csv", rows), "--design", "vp", "--json")
    b = rprs("fk", "--joints-file", _write(tmp_path / "n.csv", rows, header=False), "--design", "vp", "--json")
    assert a.returncode == 0, a.stderr
    # Without a header the columns are not known (a column in front would shift every value): refused.
    assert b.returncode == 2 and "not a header" in b.stderr and "TH1,TH2,TH3,D1,D2,D3" in b.stderr
    out = strict_json(a.stdout)
    assert out["samples"] == len(rows) and out["failed"] == [] and out["mode_changes"] == []
    assert np.abs(np.array(out["poses"]) - mu).max() < 1e-9
    assert out["modes"][0]["sample"] == 0 and out["modes"][0]["mode"]["working"]


def test_cli_fk_joints_file_writes_poses_in_m_and_deg(tmp_path, joint_log):
    mu, rows = joint_log
    out = tmp_path / "poses.csv"
    r = rprs("fk", "--joints-file", _write(tmp_path / "j.csv", rows), "--design", "vp", "--out", out)
    assert r.returncode == 0, r.stderr
    lines = out.read_text().splitlines()
    assert lines[0] == "X,Y,Z,ALPHA,BETA,GAMMA" and len(lines) == len(rows) + 1
    got = np.array([[float(v) for v in x.split(",")] for x in lines[1:]])
    assert np.abs(got[:, :3] - mu[:, :3]).max() < 1e-9
    assert np.abs(got[:, 3:] - np.degrees(mu[:, 3:])).max() < 1e-7


def test_cli_fk_joints_file_with_a_failed_sample_exits_1_with_nulls(tmp_path, joint_log):
    mu, rows = joint_log
    rows = rows.copy()
    rows[100, 3] = 2.0  # stroke beyond d_max
    f = _write(tmp_path / "j.csv", rows)
    r = rprs("fk", "--joints-file", f, "--design", "vp", "--json", "--out", tmp_path / "p.csv")
    assert r.returncode == 1
    out = strict_json(r.stdout)
    assert out["failed"] == [100] and out["poses"][100] == [None] * 6 and "poses_null_reason" in out
    assert out["s"][100] is None and "s_null_reason" in out
    assert np.abs(np.array(out["poses"][101]) - mu[101]).max() < 1e-9
    # A run that exits 1 writes what it has beside --out, under a name that says so.
    assert not (tmp_path / "p.csv").exists() and out["csv"] == str(tmp_path / "p.incomplete.csv")
    assert (tmp_path / "p.incomplete.csv").read_text().splitlines()[101] == ",,,,,"
    text = rprs("fk", "--joints-file", f, "--design", "vp")
    assert text.returncode == 1 and "failed at samples 100" in text.stdout


def test_cli_fk_joints_file_judges_every_row_and_keeps_an_earlier_out_byte_for_byte(tmp_path, joint_log):
    mu, rows = joint_log
    rows = rows.copy()
    rows[50] = [0.0, 0.0, 0.0, 0.5, 0.5, 0.5]  # no pose closes these legs (once a crash of the whole log)
    earlier = tmp_path / "poses.csv"
    r = rprs("fk", "--joints-file", _write(tmp_path / "ok.csv", rows[:5]), "--design", "vp", "--out", earlier)
    assert r.returncode == 0, r.stderr
    before = earlier.read_bytes()
    assert len(before.splitlines()) == 6  # a result of 5 poses
    r = rprs("fk", "--joints-file", _write(tmp_path / "j.csv", rows), "--design", "vp", "--out", earlier, "--json")
    assert r.returncode == 1, r.stderr
    assert earlier.read_bytes() == before
    out = strict_json(r.stdout)
    partial = tmp_path / "poses.incomplete.csv"
    assert out["failed"] == [50] and out["csv"] == str(partial)
    ok = np.setdiff1d(np.arange(len(rows)), [50])
    assert np.abs(np.array([out["poses"][k] for k in ok]) - mu[ok]).max() < 1e-9
    lines = partial.read_text().splitlines()
    assert len(lines) == len(rows) + 1 and lines[51] == ",,,,,"
    said = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(said) == 1 and "1 of" in said[0] and ", 50 (" in said[0] and str(partial) in said[0]


def test_cli_fk_where_no_pose_exists_exits_1_with_one_line():
    for extra in ((), ("--all",), ("--mode", "any")):
        r = rprs("fk", "--joints", 0, 0, 0, 0.5, 0.5, 0.5, *extra, "--json")
        assert r.returncode == 1, r.stderr
        out = strict_json(r.stdout)
        assert out["ok"] is False and "no pose has" in out["error"]
        said = [x for x in r.stderr.splitlines() if x.strip()]
        assert len(said) == 1 and "cannot close the platform" in said[0]


@pytest.mark.parametrize(
    "content, message",
    [
        ("TH1,TH2,TH3,D1,D2\n0,120,-120,0.5,0.5\n", "lacks column"),
        ("TH1,TH2,TH3,D1,D2,D3\n0,120,-120,0.5,0.5,abc\n", "not a number"),
        ("TH1,TH2,TH3,D1,D2,D3\n", "no rows"),
        ("0,120,-120,0.5,0.5,0.5\n", "not a header"),
        ("TH1,TH2,TH3,D1,D2,D3\n0,120,-120,0.5,0.5,0.5,7\n", "row 2 has 7 fields"),
        ("", "empty"),
    ],
)
def test_cli_fk_joints_file_bad_files_exit_2_with_one_line(tmp_path, content, message):
    f = tmp_path / "bad.csv"
    f.write_text(content)
    r = rprs("fk", "--joints-file", f)
    assert r.returncode == 2 and message in r.stderr
    assert len([x for x in r.stderr.splitlines() if x.strip()]) == 1
    missing = rprs("fk", "--joints-file", tmp_path / "none.csv")
    assert missing.returncode == 2 and "no such file" in missing.stderr
