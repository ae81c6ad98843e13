"""The 6-UPS study (studies/stewart.py), run as the README says: its files, its designs certified again by
denser certificates than its own, its runs complete and agree across plants, and its prose is its numbers."""

import math

import numpy as np
import pandas as pd
import pytest

from conftest import study
from rprs.design import BoxTask, PathTask
from rprs.dynamics.paths import Circle, Polygon, shifted
from rprs.dynamics.robot import get

UPS, RPRS = get("ups"), get("rprs")
PATH_RESERVE = RPRS.path_reserve  # m, as `rprs optimize --path` keeps on the 3-RPRS
UP = 0.30  # m: SPEC section 10 runs section 6's paths this much higher for the 6-UPS
FILES = {
    "stewart_sizing.csv",
    "stewart_sizing.md",
    "stewart_tracking.csv",
    "stewart_tracking.md",
    "stewart_compare.md",
    "stewart_tracking.png",
    "stewart_design.png",
}
CONTROLLERS = ("ctc", "pcwo", "pc")


def _run(out, *args, timeout=900):
    r = study("stewart", "--out", out, *args, timeout=timeout)
    assert r.returncode == 0, r.stderr[-2000:]
    assert not [f for f in out.iterdir() if f.name.startswith(".")]  # no temporary left behind
    return r


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("stewart")
    return out, _run(out, "--quick")


def _tables(out):
    return (
        pd.read_csv(out / "stewart_sizing.csv", keep_default_na=False, na_values=[""]),
        pd.read_csv(out / "stewart_tracking.csv", keep_default_na=False, na_values=[""]),
    )


def _geometry(rob, row):
    return rob.geometry(*[float(row[f"{v.name}_m"]) for v in rob.variables])


def _row(df, robot, task):
    sub = df[(df.robot == robot) & (df.task == task)]
    assert len(sub) == 1, (robot, task, list(df.task))
    return sub.iloc[0]


def check_files(out, r):
    assert {f.name for f in out.iterdir()} == FILES
    for name in FILES:
        assert (out / name).stat().st_size > 0, name
        if name.endswith(".png"):
            assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert f"wrote {out / name}" in r.stdout


def check_sizing(out, r):
    sizes, _ = _tables(out)
    md = (out / "stewart_sizing.md").read_text()
    ups_limits = UPS.limits(stroke_reserve=0.02)
    # S1: certified again on a denser grid than the study's, bound by the leg clearance (SPEC section 10).
    s1 = _row(sizes, "6-UPS", "S1")
    g = _geometry(UPS, s1)
    assert s1.certified and s1.size_m == pytest.approx(g.size, abs=1e-12)
    assert UPS.design_margins(g.vector()[None])["buildable"][0] >= 0
    box = BoxTask(UPS.workspaces["S1"], UPS.workspace_orientations("S1"), n_xy=21)
    rep = box.certify(g)
    assert rep.feasible, rep.broken
    assert rep.worst["collision"].margin < 1e-6 and "collision" in s1.binding
    assert rep.worst["sjoint"].margin > 0.01 and rep.worst["singularity"].margin > 0.1
    assert f"R_b + R_p + L_min + stroke = {s1.size_m:.4f} m" in md
    # The shifted polygon and the circles: certified again with five times the study's samples.
    scale = float(_row(sizes, "6-UPS", "circle x0.2").orientation_scale)
    k_max = float(_row(sizes, "6-UPS", "circle at k_max").orientation_scale)
    assert 0 < k_max < 1 and scale == min(0.2, k_max)
    for task, path in (
        ("polygon", shifted(Polygon(), UP)),
        (f"circle x{scale:g}", shifted(Circle(orientation_scale=scale), UP)),
        ("circle at k_max", shifted(Circle(orientation_scale=k_max), UP)),
    ):
        row = _row(sizes, "6-UPS", task)
        g = _geometry(UPS, row)
        assert row.certified and row.stroke_reserve_mm == 20
        fine = PathTask(path, sample_period=0.002).certify(g, ups_limits)
        assert fine.feasible and fine.crossings == [], (task, fine.broken)
        L = UPS.ik(PathTask(path, sample_period=0.002).scan_poses(), g).q  # L_min, stroke from the task's legs
        assert g.L_min == pytest.approx(L.min() - 0.02, abs=1e-6) and g.L_max == pytest.approx(L.max() + 0.02, abs=1e-6)
        assert f"{row.size_m:.4f} m" in md
    assert f"k_max = {k_max:.4f}" in md and f"k_max = {k_max:.4f}" in r.stdout
    # The full circle: no design, bound by the spherical joints; the least angle a design needs is about 61 deg.
    full = _row(sizes, "6-UPS", "circle")
    assert not full.feasible and not full.certified and "sjoint" in full.binding
    least = _row(sizes, "6-UPS", "circle, least sjoint")
    need = 45.0 - least.sjoint_margin_deg
    assert f"need at least {need:.2f} deg of spherical joint" in md
    assert 59 < need < 63  # SPEC: about 61 deg
    g = _geometry(UPS, least)
    circle = PathTask(shifted(Circle(), UP))
    # That design meets every limit once its spherical joints may turn that far, and not a tenth of a degree less.
    assert circle.certify(g, UPS.limits(stroke_reserve=0.02, sjoint_max=math.radians(need + 0.01))).feasible
    assert circle.certify(g, UPS.limits(stroke_reserve=0.02, sjoint_max=math.radians(need - 0.1))).broken == ["sjoint"]
    # The 3-RPRS, sized for the same paths unshifted with the toolkit's path reserve.
    for task, path in (("polygon", Polygon()), (f"circle x{scale:g}", Circle(orientation_scale=scale))):
        row = _row(sizes, "3-RPRS", task)
        g = _geometry(RPRS, row)
        assert row.certified and row.size_m == pytest.approx(g.size, abs=1e-12)
        rep = PathTask(path, sample_period=0.002).certify(g, RPRS.limits(stroke_reserve=PATH_RESERVE))
        assert rep.feasible and rep.crossings == []
    return sizes


def check_tracking(out, r, duration):
    sizes, track = _tables(out)
    md = (out / "stewart_tracking.md").read_text()
    scale = float(_row(sizes, "6-UPS", "circle x0.2").orientation_scale)
    tasks = {"polygon", f"circle x{scale:g}"}
    for robot in ("6-UPS", "3-RPRS"):
        sub = track[track.robot == robot]
        # Every controller on both plants, both paths, disturbed and deterministic, once each.
        keys = set(zip(sub.task, sub.controller, sub.plant, sub["mode"]))
        assert len(sub) == len(keys) == 3 * 2 * 2 * 2
        assert {k[0] for k in keys} == tasks and {k[1] for k in keys} == set(CONTROLLERS)
        assert {k[2] for k in keys} == {"casadi", "mujoco"} and {k[3] for k in keys} == {"disturbed", "deterministic"}
        assert sub.completed.all(), sub[~sub.completed].stop.tolist()
        assert (sub.crossings == 0).all() and (sub.kappa_rms_mm > 0).all() and (sub.peak_force_N > 0).all()
        # The reserve holds the tracking error: no joint strays beyond it (and the guard stopped none).
        assert (sub.max_stroke_deviation_mm < sub.stroke_reserve_mm).all()
        assert f"- {robot}: {len(sub)} of {len(sub)} runs complete" in md
        w = sub.loc[sub.max_stroke_deviation_mm.idxmax()]
        said = f"reference is {w.max_stroke_deviation_mm:.2f} mm ({w.controller.upper()}, {w['mode']}, the {w.task})"
        assert said in md
        # MuJoCo's closed chain and the task-space plant: the same runs.
        both = sub.pivot_table(index=["task", "controller", "mode"], columns="plant", values="kappa_rms_mm")
        gap = float((both.mujoco / both.casadi - 1).abs().max())
        assert gap < 0.01
        assert f"within {100 * gap:.2f} % of the CasADi plant's" in md
    assert track[track.robot == "6-UPS"].peak_torque_Nm.isna().all()  # no revolute joint: no torque
    assert (track[track.robot == "3-RPRS"].peak_torque_Nm > 0).all()
    assert (
        track.stroke_reserve_mm == np.where(track.robot == "6-UPS", 1e3 * UPS.path_reserve, 1e3 * PATH_RESERVE)
    ).all()
    run = "the first 2 s of each path" if duration else "whole paths"
    assert run in md
    return track


def check_compare(out, sizes, track):
    md = (out / "stewart_compare.md").read_text()
    det = track[(track["mode"] == "deterministic") & (track.plant == "casadi")]
    for task in det.task.unique():
        u = det[(det.robot == "6-UPS") & (det.task == task)].set_index("controller")
        p = det[(det.robot == "3-RPRS") & (det.task == task)].set_index("controller")
        kappa = ", ".join(f"{c.upper()} {u.kappa_rms_mm[c]:.3f} vs {p.kappa_rms_mm[c]:.3f} mm" for c in CONTROLLERS)
        assert f"kappa_rms, 6-UPS against 3-RPRS: {kappa}" in md
        best = {c: u.kappa_rms_mm[c] for c in CONTROLLERS}
        assert f"The least kappa_rms: {min(best, key=lambda c: best[c]).upper()} on the 6-UPS" in md
        su, sp = _row(sizes, "6-UPS", task).size_m, _row(sizes, "3-RPRS", task).size_m
        assert f"- {task}: the 6-UPS's size is {su:.4f} m" in md and f"the 3-RPRS's {sp:.4f} m" in md
        peak = f"in the runs the largest |rho| is {u.peak_force_N.max():.3g} N against {p.peak_force_N.max():.3g} N"
        assert peak in md
    assert "prismatic joints only" in md


@pytest.mark.slow  # a whole study even when quick (about 80 s: 48 runs and four GAs), as test_studies_design's
def test_the_quick_study_writes_its_files_and_states_its_numbers(quick):
    out, r = quick
    check_files(out, r)
    sizes = check_sizing(out, r)
    track = check_tracking(out, r, duration=2.0)
    check_compare(out, sizes, track)


@pytest.mark.slow  # the whole study (about 10 min): a GA of population 50, a bisection to 0.01, 48 whole-path runs
def test_the_full_study(tmp_path):
    r = _run(tmp_path, timeout=3600)
    check_files(tmp_path, r)
    sizes = check_sizing(tmp_path, r)
    track = check_tracking(tmp_path, r, duration=None)
    check_compare(tmp_path, sizes, track)
    # On whole paths the passivity-based laws beat CTC on both robots.
    det = track[(track["mode"] == "deterministic") & (track.plant == "casadi")]
    for (_, _), sub in det.groupby(["robot", "task"]):
        k = sub.set_index("controller").kappa_rms_mm
        assert min(k["pc"], k["pcwo"]) < k["ctc"]
