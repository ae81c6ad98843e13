"""The flat namespace: rprs.ik, rprs.fk, rprs.reach, rprs.effort, ... for any robot, imported on first use."""

import subprocess
import sys

import numpy as np
import pytest

import rprs
from conftest import VP, random_reachable_poses, strict_json
from conftest import rprs as run_cli
from rprs.dynamics.robot import get


def test_importing_rprs_imports_no_subpackage_and_each_verb_is_its_subpackages_own():
    code = "import sys, rprs; print(sorted(m for m in sys.modules if m.startswith('rprs.')))"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout == "[]\n"
    from rprs.control import export_controller, simulate
    from rprs.design import optimize

    assert rprs.simulate is simulate and rprs.optimize is optimize and rprs.export_controller is export_controller
    assert set(rprs.VERBS) <= set(dir(rprs)) and set(rprs.VERBS) <= set(rprs.__all__)


def test_ik_and_fk_are_inverse_on_both_robots():
    ups = get("ups")
    u = rprs.load_design(next(iter(ups.designs))).geometry
    cases = [(VP, random_reachable_poses(VP, 5, seed=7))]
    home = ups.home(u)
    cases.append((u, home + np.random.default_rng(3).uniform(-1, 1, (5, 6)) * [0.01, 0.01, 0.01, 0.03, 0.03, 0.03]))
    for geom, poses in cases:
        for mu in poses:
            sol = rprs.ik(mu, geom)
            assert np.all(sol.defined)
            back = rprs.fk(sol.q, geom, start=mu + 1e-3)
            assert np.abs(back.mu - mu).max() < 1e-9, (type(geom).__name__, mu)


def test_reach_names_what_a_pose_breaks():
    ok = rprs.reach(np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0]), VP)
    far = rprs.reach(np.array([0.0, 0.0, 5.0, 0.0, 0.0, 0.0]), VP)
    assert ok.reachable and not ok.violations
    assert not far.reachable and far.violations and all(v.limit for v in far.violations)


def test_effort_along_a_path_is_the_clis(tmp_path):
    mine = rprs.effort(rprs.path("polygon"), VP)
    r = run_cli("effort", "--path", "polygon", "--design", "vp", "--json")
    theirs = strict_json(r.stdout)
    assert np.allclose(mine.peak[0], theirs["peak_rho"], rtol=1e-12) and np.allclose(mine.rms[0], theirs["rms_rho"])
    with pytest.raises(rprs.dynamics.pose.ReachError, match="at t = 3.94 s: .*forward singularity"):
        rprs.effort(rprs.path("circle"), rprs.load_design("paper-W3").geometry)


def test_a_design_saved_and_loaded_again_is_the_same(tmp_path):
    d = rprs.load_design("vp")
    assert d.geometry == VP
    path = rprs.save_design(tmp_path / "d.json", d.geometry)
    assert rprs.load_design(path).geometry == VP
    with pytest.raises(ValueError, match="neither a design file .* nor a built-in design"):
        rprs.load_design("no-such-design")
