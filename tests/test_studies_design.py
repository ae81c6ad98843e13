"""The design studies, run as the README says (--quick, headless): their files, and their prose is their numbers."""

import numpy as np
import pandas as pd
import pytest

from conftest import W3, study
from rprs.design import PathTask
from rprs.design.pareto import nondominated
from rprs.dynamics.designfile import DesignFile
from rprs.dynamics.effort import TaskSamples, efforts
from rprs.dynamics.params import Geometry, ReachLimits
from rprs.dynamics.paths import Circle, Polygon, ReferencePath
from rprs.dynamics.robot import get as get_robot

PATH_RESERVE = get_robot("rprs").path_reserve  # m, as `rprs optimize --path` keeps on the 3-RPRS

LIMITS = ReachLimits(stroke_reserve=PATH_RESERVE)
SCALE = 0.2  # the circle both studies use
QUICK_RUN = 10.0  # s, the length of a --quick run
PAPER_POLYGON_KAPPA = {"ctc": 4.49, "pcwo": 0.99, "pc": 0.54}  # the paper's Table 4


def _run(name, tmp_path):
    r = study(name, "--quick", "--out", tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".")]  # no temporary left behind
    return r


@pytest.fixture(scope="module")
def task_design(tmp_path_factory):
    out = tmp_path_factory.mktemp("task_design")
    return out, _run("task_design", out)


@pytest.fixture(scope="module")
def front(tmp_path_factory):
    out = tmp_path_factory.mktemp("pareto")
    return out, _run("pareto", out)


@pytest.mark.slow  # a whole study, if at its quick budget: about a minute with its fixture
def test_task_design_writes_its_files_and_states_its_numbers(task_design):
    out, r = task_design
    assert {f.name for f in out.iterdir()} == {
        "task_design_frontier.csv",
        "task_design_table4.csv",
        "task_design.md",
        "task_design_union.json",
        "task_design_frontier.png",
        "task_design_s.png",
    }
    fr = pd.read_csv(out / "task_design_frontier.csv")
    md = (out / "task_design.md").read_text()
    assert fr.certified.all() and fr.orientation_scale.iloc[0] == 0.0
    k_max = fr.orientation_scale.max()
    assert 0 < k_max < 1
    assert f"k_max = {k_max:.4f}" in md and f"k_max = {k_max:.4f}" in r.stdout
    first, last = fr.iloc[0], fr.iloc[-1]
    assert f"grows from r + l + d_max = {first.size_m:.4f} m at k = 0.0000 to {last.size_m:.4f} m" in md
    assert (fr.min_s >= LIMITS.s_min - 1e-9).all() and (fr.crossings == 0).all()
    assert np.allclose(fr.size_m, fr.r_m + fr.l_m + fr.d_max_m)


@pytest.mark.slow  # a whole study, if at its quick budget: about a minute with its fixture
def test_the_union_design_is_certified_for_both_paths_and_said_so(task_design):
    out, r = task_design
    g = DesignFile.load(out / "task_design_union.json").geometry
    md = (out / "task_design.md").read_text()
    assert f"r = {g.r:.4f} m, l = {g.l:.4f} m, d_max = {g.d_max:.4f} m; certified r + l + d_max = {g.size:.4f} m" in md
    for task in (PathTask(Polygon()), PathTask(Circle(orientation_scale=SCALE))):  # an independent certificate
        rep = task.certify(g, LIMITS)
        assert rep.feasible and rep.crossings == []
    assert g.size < W3.size


@pytest.mark.slow  # a whole study, if at its quick budget: about a minute with its fixture
def test_table4_on_the_certified_design_has_no_crossing_and_paper_w3_has_the_papers(task_design):
    out, r = task_design
    df = pd.read_csv(out / "task_design_table4.csv")
    md = (out / "task_design.md").read_text()
    assert len(df) == 2 * 2 * 2 * 3 * 2  # designs x paths x modes x controllers x plants
    ours, w3 = df[df.design == "certified"], df[df.design == "paper-W3"]
    assert (ours.singular_crossings == 0).all() and (ours.path_crossings == 0).all() and ours.completed.all()
    expected = {"circle": 7, "polygon": 8}  # SPEC section 6, along the whole path
    for path, n in expected.items():
        assert (w3[w3.path == path].path_crossings == n).all()
        assert (
            f"{path if path == 'polygon' else f'circle x{SCALE:g}'}: on paper-W3 the reference path crosses "
            f"s = 0 {n} times" in md
        )
    # The quick runs last 10 s: each CasADi run crosses where its reference does before then.
    task = {"circle": PathTask(Circle(orientation_scale=SCALE)), "polygon": PathTask(Polygon())}
    for path in expected:
        before = sum(t < QUICK_RUN for t in task[path].certify(W3, LIMITS).crossings)
        runs = w3[(w3.path == path) & (w3.plant == "casadi")]
        assert (runs.singular_crossings == before).all()
        assert runs.completed.all()
    mj = w3[(w3.path == "polygon") & (w3.plant == "mujoco")]
    assert (~mj.completed).all() and (mj.stop.str.contains("forward singularity")).all()
    # The paper's values beside ours, where the path is the paper's.
    poly = df[df.path == "polygon"]
    assert (poly.paper_kappa_rms_mm == poly.controller.map(PAPER_POLYGON_KAPPA)).all()
    assert df[df.path == "circle"].paper_kappa_rms_mm.isna().all()
    assert "paper" in r.stdout
    # Its peak efforts are read off the table.
    for path in expected:
        sub = ours[ours.path == path]
        peaks = f"{sub.peak_rho_rotary_Nm.max():.4g} N m and {sub.peak_rho_prismatic_N.max():.4g} N"
        assert f"the peaks are at most {peaks}" in md


@pytest.mark.slow  # a whole study, if at its quick budget: about a minute with its fixture
def test_pareto_fronts_are_certified_nondominated_and_their_prose_is_their_numbers(front):
    out, r = front
    assert {f.name for f in out.iterdir()} == {"pareto.csv", "pareto.md", "pareto_front.png"}
    df = pd.read_csv(out / "pareto.csv", keep_default_na=False, na_values=[""])
    df["role"] = df.role.fillna("")
    md = (out / "pareto.md").read_text()
    paths: dict[str, ReferencePath] = {"polygon": Polygon(), "circle": Circle(orientation_scale=SCALE)}
    for name, path in paths.items():
        d = df[df.path == name]
        pts = d[d.point.notna()]
        assert len(pts) >= 2 and pts.certified.all() and (pts.path_crossings == 0).all()
        assert (pts.min_s >= LIMITS.s_min - 1e-9).all()
        F = pts[["size_m", "peak_torque_Nm", "peak_force_N"]].to_numpy()
        assert len(nondominated(F)) == len(F)
        roles = "; ".join(pts.role)
        assert all(x in roles for x in ("least size", "least torque", "least force", "knee"))
        # The knee as the study defines it: nearest the ideal point in relative excess.
        excess = F / F.min(axis=0) - 1
        knee = pts.iloc[int(np.argmin(np.sqrt((excess**2).sum(axis=1))))]
        assert "knee" in knee.role
        assert f"r + l + d_max = {knee.size_m:.4f} m" in md
        # Its efforts are the exact peaks over every 1 ms sample.
        e = efforts(TaskSamples.from_path(path), Geometry(knee.r_m, knee.l_m, knee.d_max_m))
        assert knee.peak_torque_Nm == pytest.approx(e.peak_torque[0], rel=1e-9)
        assert knee.peak_force_N == pytest.approx(e.peak_force[0], rel=1e-9)
        w3 = d[d.role == "paper-W3"].iloc[0]
        assert not w3.certified and w3.path_crossings == {"polygon": 8, "circle": 7}[name]
        assert f"its peak efforts are {w3.peak_torque_Nm:.4g} N m and {w3.peak_force_N:.4g} N" in md
        assert f"{len(pts)} certified designs on the front" in md
        marked = d[d.role != ""]
        assert marked.pc_kappa_rms_mm.notna().all() and (marked.pc_kappa_rms_mm > 0).all()
        assert marked[marked.role != "paper-W3"].pc_crossings.eq(0).all()
