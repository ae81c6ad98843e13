"""Reach over a box workspace: the exact check against dense grids; Table 1 designs."""

import math

import numpy as np
import pytest

from conftest import VP
from rprs.design.workspace import check_box, exact_margins, scan_box
from rprs.dynamics import kinematics as kin
from rprs.dynamics.params import DESIGNS, PAPER_DESIGN_FOR, WORKSPACES, Box, Geometry


@pytest.mark.parametrize("ws", ["W1", "W2", "W3"])
def test_paper_designs_break_clearance_and_singularity_only(ws):
    report = check_box(DESIGNS[PAPER_DESIGN_FOR[ws]], WORKSPACES[ws], n_xy=41)
    assert report.broken == ["clearance", "singularity"]
    assert report.worst["elevation"].margin > 0 and report.worst["stroke"].margin > 0


def test_exact_check_agrees_with_a_41_cubed_grid_on_random_designs():
    rng = np.random.default_rng(7)
    box = Box(-0.1, 0.1, -0.08, 0.12, 0.05, 0.25)
    cell = max(box.xmax - box.xmin, box.ymax - box.ymin) / 40
    for _ in range(12):
        geom = Geometry(r=rng.uniform(0.04, 0.3), l=rng.uniform(0.2, 0.8), d_max=rng.uniform(0.3, 1.0))
        angles = rng.uniform(-0.3, 0.3, 3) * (rng.random() < 0.5)
        exact = exact_margins(geom, box, angles)
        grid = scan_box(geom, box, angles[None], n=41).worst
        for name in ("elevation", "stroke", "clearance"):
            # The grid only samples, so it can never find less than the exact worst ...
            assert grid[name].margin >= exact[name].margin - 1e-12
        # ... and extremes at faces and corners are on the grid for elevation and stroke.
        assert grid["elevation"].margin == pytest.approx(exact["elevation"].margin, abs=1e-12)
        if np.allclose(angles, 0):
            assert grid["stroke"].margin == pytest.approx(exact["stroke"].margin, abs=1e-12)
        # rho is 1-Lipschitz in P, and the nearest grid point is within half a cell diagonal.
        assert grid["clearance"].margin - exact["clearance"].margin <= cell / 2 * math.sqrt(2) + 1e-12


def test_exact_check_finds_a_clearance_hole_an_11_grid_misses():
    # Joint 1 sits at P + (r, 0, 0); P_x = -r lies between grid points of an 11-point x axis
    # over [-0.1, 0.1] (spacing 0.02), so the joint passes within 5 mm of the axis unseen.
    geom = Geometry(r=0.0893, l=0.5, d_max=0.9)
    box = Box(-0.1, 0.1, -0.002, 0.002, 0.1, 0.2)
    coarse = scan_box(geom, box, n=11).worst["clearance"]
    exact = exact_margins(geom, box, np.zeros(3))["clearance"]
    assert coarse.margin > 0 > exact.margin
    assert exact.leg == 1 and exact.pose[0] == pytest.approx(-0.0893)


def test_singularity_certificate_is_the_minimum_of_a_much_denser_scan():
    # At zero tilt s depends on |P_xy| and z; the certificate (81 x 81 x 5, refined) must find the
    # minimum of a 201 x 201 x 11 brute-force scan, to within its resolution, and never above it.
    box = Box(-0.05, 0.05, -0.05, 0.05, 0.05, 0.15)
    report = check_box(VP, box)
    assert report.feasible
    xs, zs = np.linspace(-0.05, 0.05, 201), np.linspace(0.05, 0.15, 11)
    X, Y, Z = np.meshgrid(xs, xs, zs, indexing="ij")
    mu = np.stack([X, Y, Z, 0 * X, 0 * X, 0 * X], axis=-1).reshape(-1, 6)
    brute = float(kin.margins(mu, VP)["singularity"].min())
    assert report.worst["singularity"].margin <= brute + 1e-12
    assert report.worst["singularity"].margin == pytest.approx(brute, abs=1e-6)
    # ... at a corner of the box, the point farthest from the axis, where s is least at zero tilt.
    assert np.abs(report.worst["singularity"].pose[:2]) == pytest.approx([0.05, 0.05], abs=1e-6)


def test_a_certificate_says_which_limits_are_exact_and_which_sampled():
    from rprs.design import PathTask, PoseTask
    from rprs.dynamics.paths import Polygon

    box = check_box(VP, WORKSPACES["W1"], n_xy=21).as_dict()["method"]
    assert box == {"elevation": "exact", "clearance": "exact", "stroke": "exact", "singularity": "sampled"}
    path = PathTask(Polygon(duration=5.0)).certify(VP).as_dict()["method"]
    assert path == dict.fromkeys(kin.LIMIT_NAMES, "sampled")  # samples refined at their local minima
    poses = PoseTask(np.array([[0.0, 0.0, 0.15, 0.0, 0.0, 0.0]])).certify(VP).as_dict()["method"]
    assert poses == dict.fromkeys(kin.LIMIT_NAMES, "exact")  # the poses are the whole task
    merged = check_box(VP, WORKSPACES["W1"], n_xy=21).merged(PathTask(Polygon(duration=5.0)).certify(VP))
    assert merged.method["elevation"] == "sampled" and merged.method["singularity"] == "sampled"


def test_the_exact_margins_are_the_robots_own():
    from rprs.dynamics.robot import get

    box, angles = WORKSPACES["W2"], np.array([0.02, -0.05, 0.1])
    mine = exact_margins(VP, box, angles)
    theirs = get("rprs").exact_box_margins(VP, box, angles)
    assert set(mine) == set(theirs) == {"elevation", "clearance", "stroke"}
    for name, (margin, pose, leg) in theirs.items():
        assert mine[name].margin == margin and np.array_equal(mine[name].pose, pose) and mine[name].leg == leg
        assert mine[name].as_dict().get("leg") == leg and "legs" not in mine[name].as_dict()


def test_lockstep_runs_are_the_runs_one_after_another():
    # Each run of L-BFGS-B is the very run scipy makes alone, however many wait together for their values.
    from scipy.optimize import minimize

    from rprs.design.workspace import lockstep_minimize

    centres = np.array([[0.2, 0.7], [0.9, 0.1], [0.5, 0.5], [0.05, 0.95], [0.3, 0.3]])

    def f_one(u, c):
        return float(np.sum((u - c) ** 2) + 0.1 * np.sin(7 * u[0]) * np.cos(5 * u[1]))

    calls = []

    def f_batch(U, ids):
        calls.append(len(U))
        return np.array([f_one(u, centres[i]) for u, i in zip(U, ids)])

    starts = np.array([[0.5, 0.5], [0.1, 0.9], [0.8, 0.2], [0.0, 0.0], [1.0, 1.0]])
    together = lockstep_minimize(f_batch, starts)
    for u0, c, res in zip(starts, centres, together):
        alone = minimize(lambda u, c=c: f_one(u, c), u0, method="L-BFGS-B", bounds=[(0.0, 1.0)] * 2)
        assert np.array_equal(res.x, alone.x) and res.fun == alone.fun and res.nfev == alone.nfev
    assert max(calls) == len(starts) and len(calls) < sum(r.nfev for r in together)  # batched, not one by one
    in_waves = lockstep_minimize(f_batch, starts, wave=2)
    assert all(np.array_equal(a.x, b.x) for a, b in zip(together, in_waves))


def test_a_failing_batch_is_raised_in_the_callers_thread():
    from rprs.design.workspace import lockstep_minimize

    def f_batch(U, ids):
        raise ArithmeticError("no margins here")

    with pytest.raises(ArithmeticError, match="no margins here"):
        lockstep_minimize(f_batch, np.full((3, 3), 0.5))
