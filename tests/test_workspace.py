"""Reach over a box workspace: the exact check against dense grids; Table 1 designs."""

import numpy as np
import pytest

from design.workspace import check_box, exact_margins, scan_box
from dynamics.params import DESIGNS, PAPER_DESIGN_FOR, WORKSPACES, Box, Geometry


@pytest.mark.parametrize("ws", ["W1", "W2", "W3"])
def test_paper_designs_break_clearance_and_singularity_only(ws):
    report = check_box(DESIGNS[PAPER_DESIGN_FOR[ws]], WORKSPACES[ws], n_xy=41)
    assert report.broken == ["clearance", "singularity"]
    assert report.worst["elevation"].margin > 0 and report.worst["stroke"].margin > 0


def test_exact_check_agrees_with_a_41_cubed_grid_on_random_designs():
    rng = np.random.default_rng(7)
    box = Box(-0.1, 0.1, -0.08, 0.12, 0.05, 0.25)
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
            assert grid["stroke"].margin == pytest.approx(exact["stroke"].margin, abs=1e-6)
        # The clearance worst is a continuous minimum; a 41-grid gets within one cell of it.
        assert grid["clearance"].margin - exact["clearance"].margin < 0.2 / 40 * 1.5


def test_exact_check_finds_a_clearance_hole_an_11_grid_misses():
    # Joint 1 sits at P + (r, 0, 0); P_x = -r lies between grid points of an 11-point x axis
    # over [-0.1, 0.1] (spacing 0.02), so the joint passes within 5 mm of the axis unseen.
    geom = Geometry(r=0.0893, l=0.5, d_max=0.9)
    box = Box(-0.1, 0.1, -0.002, 0.002, 0.1, 0.2)
    coarse = scan_box(geom, box, n=11).worst["clearance"]
    exact = exact_margins(geom, box, np.zeros(3))["clearance"]
    assert coarse.margin > 0 > exact.margin
    assert exact.leg == 1 and exact.pose[0] == pytest.approx(-0.0893)


def test_singularity_scan_certifies_a_safe_design():
    geom = DESIGNS["vp"]
    report = check_box(geom, Box(-0.05, 0.05, -0.05, 0.05, 0.05, 0.15), n_xy=41)
    assert report.feasible
    assert 0 < report.worst["singularity"].margin < 1
