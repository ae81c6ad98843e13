"""From a task to a robot: design files, path certificates, path sizing, the orientation-scale frontier,
and the exported MJCF."""

import json
import math

import numpy as np
import pytest

from conftest import VP, W3, random_reachable_poses, rprs, strict_json
from rprs.design import BoxTask, PathTask, PoseTask, UnionTask, optimize
from rprs.design.sizing import max_orientation_scale
from rprs.dynamics.designfile import DesignFile, DesignFileError
from rprs.dynamics.params import TABLE2, Box, Inertia, ReachLimits
from rprs.dynamics.paths import Circle, Polygon


def test_a_design_file_round_trips_exactly(tmp_path):
    res = optimize(PathTask(Polygon()), seed=1)
    assert res.certified
    f = tmp_path / "d.json"
    res.save(f, inertia=TABLE2)
    back = DesignFile.load(f)
    assert back.geometry == res.geometry and DesignFile.load(f).geometry == res.geometry
    assert back.limits == ReachLimits() and back.inertia == TABLE2
    assert back.as_dict() == res.design_file(TABLE2).as_dict() | {"provenance": back.provenance}
    assert back.certified_for is not None and back.certificate is not None
    assert back.certified_for["path"] == "polygon" and back.certificate["feasible"] is True
    assert back.provenance["method"] == "ga" and back.provenance["seed"] == 1
    again = tmp_path / "again.json"
    back.save(again)
    assert again.read_text() == f.read_text()  # byte for byte


@pytest.mark.parametrize(
    "text, field",
    [
        ("{not json", "not valid JSON"),
        (json.dumps({"format": "rprs-design/9", "geometry": {"r": 0.1, "l": 0.5, "d_max": 0.8}}), "'format'"),
        (json.dumps({"format": "rprs-design/1"}), "'geometry' is missing"),
        (json.dumps({"geometry": {"r": 0.1, "l": 0.5, "d_max": 0.8}}), "'format' is missing"),
        (
            json.dumps({"format": "rprs-design/1", "geometry": {"r": 0.1, "l": 0.5, "d_max": 0.8}, "geometery": {}}),
            "'geometery'",  # named as an unknown field
        ),
        (
            json.dumps({"format": "rprs-design/1", "geometry": {"r": 0.1, "l": 0.5, "d_max": 0.8, "dleta": 0.03}}),
            "'geometry.dleta'",
        ),
        (
            json.dumps(
                {"format": "rprs-design/1", "geometry": {"r": 0.1, "l": 0.5, "d_max": 0.8}, "limits": {"s_mn": 0.2}}
            ),
            "'limits.s_mn'",
        ),
        (json.dumps({"format": "rprs-design/1", "geometry": {"r": 0.1, "d_max": 0.8}}), "'geometry.l' is missing"),
        (json.dumps({"format": "rprs-design/1", "geometry": {"r": -0.1, "l": 0.5, "d_max": 0.8}}), "'geometry.r'"),
        (json.dumps({"format": "rprs-design/1", "geometry": {"r": "a", "l": 0.5, "d_max": 0.8}}), "'geometry.r'"),
        ('{"format": "rprs-design/1", "geometry": {"r": NaN, "l": 0.5, "d_max": 0.8}}', "not valid JSON"),
        (
            json.dumps({"format": "rprs-design/1", "geometry": {"r": 0.1, "l": 0.5, "d_max": 0.8, "psi": [0, 1]}}),
            "'geometry.psi'",
        ),
        (
            json.dumps(
                {"format": "rprs-design/1", "geometry": {"r": 0.1, "l": 0.5, "d_max": 0.8}, "inertia": {"m_a": -1}}
            ),
            "'inertia.m_a'",
        ),
    ],
)
def test_every_bad_design_file_names_its_field(tmp_path, text, field):
    f = tmp_path / "bad.json"
    f.write_text(text)
    with pytest.raises(DesignFileError, match=field.replace("(", r"\(")):
        DesignFile.load(f)
    r = rprs("ik", "--pose", "0", "0", "0.2", "0", "0", "0", "--design", f)
    assert r.returncode == 2 and field.split()[0].strip("'") in r.stderr and len(r.stderr.splitlines()) == 1


def test_a_missing_design_file_exits_2(tmp_path):
    r = rprs("reach", "--workspace", "W1", "--design", tmp_path / "none.json")
    assert r.returncode == 2 and "not found" in r.stderr


class Dip:
    """A held pose with a 2 ms excursion across the singular circle, centred between two 10 ms samples."""

    name, duration = "dip", 1.0

    def __init__(self, geom, t0=0.505, width=0.001):
        self.geom, self.t0, self.w = geom, t0, width

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        bump = np.exp(-0.5 * ((t - self.t0) / self.w) ** 2)
        mu = np.zeros(t.shape + (6,))
        mu[..., 0] = 0.5 * self.geom.r + 0.7 * self.geom.r * bump  # out to 1.2 r for an instant
        mu[..., 2] = 0.2
        return mu, np.zeros_like(mu), np.zeros_like(mu)

    def describe(self):
        return {"kind": "path", "path": self.name}


def test_the_path_certificate_catches_a_crossing_between_samples():
    task = PathTask(Dip(VP))
    samples = task.scan_poses()
    from rprs.dynamics import kinematics as kin

    s = kin.margins(samples, VP)["singularity"] + 0.05
    assert s.min() > 0.05  # every sample is fine ...
    report = task.certify(VP)
    assert not report.feasible and report.worst["singularity"].margin < -0.05  # ... but not the path
    assert len(report.crossings) == 2  # out across the singular circle and back, both between two samples
    out, back = report.crossings
    assert 0.503 < out < 0.505 < back < 0.507 and abs(out + back - 2 * 0.505) < 1e-6  # the dip is symmetric
    t_worst = report.worst["singularity"].time
    assert t_worst is not None and abs(t_worst - 0.505) < 1e-4


class Segment:
    """z from z1 to z2 at x = y = 0 in 10 s, at one fixed orientation: the box [0,0]x[0,0]x[z1,z2]."""

    name, duration = "segment", 10.0

    def __init__(self, angles):
        self.angles = np.asarray(angles, dtype=float)

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        mu = np.zeros(t.shape + (6,))
        mu[..., 2] = 0.05 + 0.2 * t / self.duration
        mu[..., 3:] = self.angles
        d = np.zeros_like(mu)
        d[..., 2] = 0.2 / self.duration
        return mu, d, np.zeros_like(mu)

    def describe(self):
        return {"kind": "path", "path": self.name}


@pytest.mark.parametrize("angles", [(0, 0, 0), (0, math.radians(4), 0)])
def test_a_path_at_one_orientation_sizes_as_the_box_at_that_orientation(angles):
    path = optimize(PathTask(Segment(angles)), seed=2)
    box = optimize(BoxTask(Box(0, 0, 0, 0, 0.05, 0.25), np.array([angles])), seed=2)
    assert path.certified and box.certified
    assert path.objective == pytest.approx(box.objective, rel=1e-4)
    if not any(angles):  # the hand-derived optimum of test_sizing
        l = 0.25 / math.sin(math.radians(75))
        assert path.objective == pytest.approx(0.08 + l + math.sqrt(l * l - 0.05**2), rel=1e-4)


def test_a_union_of_paths_is_certified_for_each():
    res = optimize(UnionTask((PathTask(Polygon()), PathTask(Circle(orientation_scale=0.2)))), seed=1)
    assert res.certified and res.geometry is not None
    for task in (PathTask(Polygon()), PathTask(Circle(orientation_scale=0.2))):
        assert task.certify(res.geometry).feasible


def test_a_pose_list_is_certified_pose_by_pose():
    poses = random_reachable_poses(W3, 30, seed=3, tilt=0.2)
    res = optimize(PoseTask(poses), seed=1)
    assert res.certified and res.geometry is not None
    from rprs.dynamics import kinematics as kin

    assert all(kin.check_pose(mu, res.geometry).reachable for mu in poses)


def test_the_largest_orientation_scale_is_where_feasibility_ends():
    def make(k):
        return PathTask(Circle(orientation_scale=k))

    k, res = max_orientation_scale(make, seed=1, tol=0.005)
    assert k is not None and 0 < k < 1 and res.certified
    assert optimize(make(max(0.0, k - 0.01)), seed=1, stop_when_feasible=True, relax=False).certified
    assert not optimize(make(min(1.0, k + 0.01)), seed=1, stop_when_feasible=True, relax=False).feasible


def test_a_design_sized_for_the_polygon_runs_it_without_crossing(tmp_path):
    f = tmp_path / "d.json"
    r = rprs("optimize", "--path", "polygon", "--json", "--quiet", "--out", f)
    assert r.returncode == 0, r.stderr
    out = strict_json(r.stdout)
    assert out["certified"] and out["design_file"] == str(f) and f.exists()
    r = rprs(
        "simulate", "--design", f, "--path", "polygon", "--controller", "pc", "--no-noise", "--duration", "30", "--json"
    )
    assert r.returncode == 0, r.stderr
    sim = strict_json(r.stdout)
    assert sim["completed"] and sim["singular_crossings"] == []
    assert sim["design_margins"]["singularity"] + 0.05 > 0.04  # s stays near its limit, far from 0


def test_the_papers_circle_admits_no_design_and_says_how_far_it_can_go():
    r = rprs("optimize", "--path", "circle", "--json", "--quiet")
    assert r.returncode == 1
    out = strict_json(r.stdout)
    assert out["feasible"] is False and out["binding"] and 0 < out["max_orientation_scale"] < 1


def test_the_exported_mjcf_opens_closed_and_has_our_mass_matrix(tmp_path):
    import mujoco

    from rprs.control import mujoco_plant as mp
    from rprs.dynamics import model

    f = tmp_path / "robot.xml"
    r = rprs("export", "--design", "vp", "--format", "mjcf", "--out", f)
    assert r.returncode == 0, r.stderr
    text = f.read_text()
    assert "triangle inequality" in text and "diag(0.05, 0.02, 0.03)" in text  # what was changed, and why
    m = mujoco.MjModel.from_xml_path(str(f))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert d.nefc and np.abs(d.efc_pos[: d.nefc]).max() < 1e-12  # closed at its default configuration
    valid = Inertia(I_px=0.05)  # the file's platform inertia
    ours = model(VP, compiled=False)
    for mu in random_reachable_poses(VP, 5, seed=5, tilt=0.3):
        M_mj, g_mj = mp.task_space_terms(m, d, VP, mu)
        M, g = np.array(ours.mass_matrix(mu, valid.vector())), np.array(ours.gravity(mu, valid.vector())).ravel()
        assert np.linalg.norm(M_mj - M) <= 1e-8 * np.linalg.norm(M)
        assert np.linalg.norm(g_mj - g) <= 1e-8 * np.linalg.norm(g)


def test_the_design_sized_for_the_polygon_runs_it_whole_on_mujoco(tmp_path):
    f = tmp_path / "d.json"
    assert rprs("optimize", "--path", "polygon", "--quiet", "--out", f).returncode == 0
    r = rprs(
        "simulate",
        "--design",
        f,
        "--path",
        "polygon",
        "--controller",
        "pc",
        "--plant",
        "mujoco",
        "--no-noise",
        "--json",
    )
    assert r.returncode == 0, r.stderr
    out = strict_json(r.stdout)
    assert out["completed"] and out["steps"] == 120_000 and out["singular_crossings"] == []
