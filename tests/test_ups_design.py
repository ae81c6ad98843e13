"""The 6-UPS through the design layer (SPEC section 10): its box certified by sampling, sized by the GA, its
paths (SPEC section 6's, 0.30 m higher) sized with L_min and stroke set from the task, a Pareto front of
size and force, and its efforts (no torque: it has no revolute joint)."""

import itertools
import math

import numpy as np
import pytest

from rprs.design import BoxTask, PathTask, check_box, optimize
from rprs.design.ga import nondominated
from rprs.design.objectives import EffortTerms
from rprs.design.pareto import pareto
from rprs.design.workspace import scan_box
from rprs.dynamics.effort import TaskSamples, efforts
from rprs.dynamics.equations import model
from rprs.dynamics.paths import Circle, Polygon, Shifted, shifted
from rprs.dynamics.robot import get

UPS = get("ups")
S1 = UPS.workspaces["S1"]
# The box S1 is held at the 27 corners, edge midpoints, face centres and centre of its angle box
# (alpha, beta within +-10 deg, gamma within +-15 deg), as a 3-RPRS box is held at the orientations given.
HALF = (math.radians(10), math.radians(10), math.radians(15))
ORIENTATIONS = np.array(list(itertools.product(*[(-h, 0.0, h) for h in HALF])))
UP = 0.30  # m: SPEC section 10 runs section 6's paths this much higher
# A design near the answer of S1's sizing: every limit met over the box, the leg clearance by 1 mm.
NEAR = UPS.geometry(R_b=0.0868, R_p=0.0937, L_min=0.2536, stroke=0.1993)


def test_the_box_certificate_is_sampled_and_no_denser_scan_finds_less():
    held = ORIENTATIONS[[0, 13, 26]]  # two opposite corners of the angle box and its centre
    report = check_box(NEAR, S1, held)
    assert report.as_dict()["method"] == dict.fromkeys(UPS.limit_names, "sampled")  # SPEC: "sampled", not "exact"
    dense = scan_box(NEAR, S1, held, n=31).worst  # 31^3 poses an orientation, faces included
    h = (S1.xmax - S1.xmin) / 30
    for name in UPS.limit_names:
        # The certificate refines from its scan's worst points: never above a denser scan's least ...
        assert report.worst[name].margin <= dense[name].margin + 1e-12, name
        # ... and within what the margin can change over half a cell of the denser grid (1 rad/m for angles).
        assert dense[name].margin - report.worst[name].margin <= 2.0 * h, name
    w = report.worst["collision"]
    assert w.legs is not None and len(w.legs) == 2 and w.leg == w.legs[0] and w.as_dict()["legs"] == list(w.legs)
    # The worst collision margin is that pair's distance at that pose, less the clearance, and the least of all.
    m = UPS.margins(w.pose, NEAR)["collision"]
    pairs = UPS.margin_keys["collision"][1]
    assert pairs is not None
    pair = list(pairs).index(w.legs)
    assert m[pair] == pytest.approx(w.margin, abs=1e-12) and m.min() == pytest.approx(w.margin, abs=1e-12)


@pytest.fixture(scope="module")
def s1_design():
    # The GA certifies on an 11 x 11 x 5 scan; the test certifies its answer on the default 81 x 81 x 5.
    return optimize(BoxTask(S1, ORIENTATIONS, n_xy=11), robot="ups", seed=1, pop=30, generations=80)


def test_s1_admits_a_design_bound_by_the_leg_clearance(s1_design):
    res = s1_design
    assert res.certified and res.robot == "ups" and res.geometry is not None
    lo, hi = np.array([[v.low, v.high] for v in UPS.variables]).T
    assert np.all(res.x >= lo) and np.all(res.x <= hi)
    assert res.objective == pytest.approx(res.geometry.size, rel=1e-12)  # R_b + R_p + L_min + stroke
    assert UPS.design_margins(res.x[None])["buildable"][0] >= 0
    denser = check_box(res.geometry, S1, ORIENTATIONS)  # 81 x 81 x 5 an orientation
    assert denser.feasible
    margins = {k: w.margin for k, w in denser.worst.items()}
    # SPEC: bound by the leg clearance. Travel binds as any sized stroke does; the joints and s keep room.
    assert margins["collision"] < 1e-6 and margins["travel"] < 1e-6
    assert margins["ujoint"] > 0.01 and margins["sjoint"] > 0.01 and margins["singularity"] > 0.1
    assert res.as_dict()["certificate"]["worst"]["collision"]["legs"]


@pytest.mark.slow
def test_s1_sized_from_its_legs_has_the_same_size_and_its_least_leg_for_l_min(s1_design):
    # The size does not fix L_min (only L_min + stroke counts): set from the box, L_min is its least leg
    # length and the stroke the rest up to its longest (SPEC section 10), for the same size to a nanometre.
    res = optimize(BoxTask(S1, ORIENTATIONS, n_xy=11), robot="ups", seed=1, pop=12, generations=20, task_sized=True)
    assert res.certified and res.objective == pytest.approx(s1_design.objective, abs=1e-8)
    L = UPS.ik(BoxTask(S1, ORIENTATIONS, n=21).scan_poses(), res.geometry).q  # a grid of 21^3 an orientation
    L_min, stroke = res.x[2:]
    half_cell = math.sqrt(3) / 2 * (S1.xmax - S1.xmin) / 20  # a leg's length is 1-Lipschitz in P
    assert L_min <= L.min() <= L_min + half_cell and L_min + stroke - half_cell <= L.max() <= L_min + stroke
    # ... and the certificate's least travel margin (its refined shortest and longest legs) is the sizing's slack.
    assert res.report is not None and 0 <= res.report.worst["travel"].margin <= 1e-8


def test_the_same_seed_gives_the_same_design():
    task = BoxTask(S1, ORIENTATIONS[[0, 26]], n_xy=11)
    a, b = (optimize(task, robot="ups", seed=7, pop=8, generations=4, rounds=1, relax=False) for _ in range(2))
    assert np.array_equal(a.x, b.x) and a.evaluations == b.evaluations and a.history == b.history


def test_the_shifted_polygon_is_sized_with_l_min_and_stroke_from_its_legs():
    path = shifted(Polygon(), UP)
    res = optimize(PathTask(path), robot="ups", seed=1, pop=16, generations=25)
    assert res.certified and res.geometry is not None
    R_b, R_p, L_min, stroke = res.x
    # L_min is the least leg length the task reaches, L_min + stroke the longest (SPEC section 10).
    fine = PathTask(path, sample_period=0.002)  # five times the certificate's samples
    L = UPS.ik(fine.scan_poses(), res.geometry).q
    assert L_min == pytest.approx(L.min(), abs=1e-8) and L_min <= L.min() + 1e-15
    assert L_min + stroke == pytest.approx(L.max(), abs=1e-8) and L_min + stroke >= L.max() - 1e-15
    assert fine.certify(res.geometry).feasible  # a denser certificate than the search's
    assert all(0.05 <= v <= 0.5 for v in (R_b, R_p))


def test_the_shifted_full_circle_admits_no_design_for_want_of_the_spherical_joints():
    res = optimize(PathTask(shifted(Circle(), UP)), robot="ups", seed=1, pop=16, generations=20)
    assert not res.feasible and not res.certified and res.geometry is None
    assert "sjoint" in res.binding and "sjoint" in res.message


@pytest.mark.slow
def test_the_shifted_circle_needs_about_61_degrees_of_spherical_joint():
    task = PathTask(shifted(Circle(), UP))
    limits = {deg: UPS.limits(sjoint_max=math.radians(deg)) for deg in (60, 62)}
    tight = optimize(task, robot="ups", seed=1, pop=30, generations=60, limits=limits[60], relax=False)
    loose = optimize(task, robot="ups", seed=1, pop=30, generations=60, limits=limits[62], relax=False)
    assert not tight.feasible and tight.binding == ["sjoint"]
    assert loose.certified and loose.report is not None
    # The largest spherical-joint angle the design needs along the circle lies between the two limits.
    need = math.radians(62) - loose.report.worst["sjoint"].margin
    assert math.radians(60) < need < math.radians(62)


def test_a_front_of_size_and_force_on_the_shifted_polygon():
    path = shifted(Polygon(duration=10.0), UP)  # its first 10 s: the platform accelerates along y and rises
    res = pareto(PathTask(path), ("size", "force"), robot="ups", seed=2, pop=8, generations=6, rounds=3)
    assert res.front and all(p.certified for p in res.front)
    F = np.array([[p.objectives["size"], p.objectives["force"]] for p in res.front])
    assert len(nondominated(F)) == len(F)
    exact = efforts(TaskSamples.from_path(path), UPS.batch.from_x(np.array([p.x for p in res.front])))
    assert np.allclose(F[:, 1], exact.peak_force, rtol=1e-12)  # the force is the peak over every 1 ms sample
    assert np.allclose(F[:, 0], [p.geometry.size for p in res.front], rtol=1e-12)
    assert set(res.front[0].as_dict()) == {"R_b", "R_p", "L_min", "stroke", "objectives", "certified"}


def test_the_6ups_has_no_torque():
    task = PathTask(shifted(Polygon(duration=5.0), UP))
    with pytest.raises(ValueError, match="no revolute joint"):
        EffortTerms(task, ("torque",), robot="ups")
    with pytest.raises(ValueError, match="no revolute joint"):
        EffortTerms(task, (), max_torque=5.0, robot="ups")
    with pytest.raises(ValueError, match="no revolute joint"):
        _ = efforts(TaskSamples.from_path(task.path), NEAR).peak_torque


def test_the_efforts_of_a_still_pose_carry_the_weight_through_the_legs():
    mu = np.array([0.01, -0.02, 0.34, 0.05, -0.03, 0.08])
    s = TaskSamples(np.zeros(2), np.tile(mu, (2, 1)), np.zeros((2, 6)), np.zeros((2, 6)))
    eff = efforts(s, NEAR, keep=True)
    g = np.array(model(NEAR, compiled=False).gravity(mu, UPS.inertia().vector())).ravel()
    want = np.linalg.solve(UPS.jacobian(mu, NEAR).T, g)  # rho = J^-T g, J from the numpy kinematics
    assert np.allclose(eff.series[0], want, rtol=1e-9, atol=1e-12)
    assert eff.peak_force[0] == pytest.approx(np.abs(want).max(), rel=1e-12)


def test_a_shifted_path_is_the_path_higher():
    base, up = Polygon(), shifted(Polygon(), UP)
    assert isinstance(up, Shifted)  # which has the polygon's knots and one-sided limits
    t = np.array([0.0, 12.5, 25.0, 60.0, 119.0])
    (mu, dmu, ddmu), (mu2, dmu2, ddmu2) = base(t), up(t)
    assert np.array_equal(mu2[:, 2], mu[:, 2] + UP) and np.array_equal(np.delete(mu2, 2, 1), np.delete(mu, 2, 1))
    assert np.array_equal(dmu2, dmu) and np.array_equal(ddmu2, ddmu)
    assert np.array_equal(up.knots, base.knots) and np.array_equal(up.at(t, -1)[2], base.at(t, -1)[2])
    assert up.describe() == base.describe() | {"shift_z": UP} and up.name == "polygon"
    assert shifted(base, 0.0) is base and shifted(base, UP) == up and hash(shifted(base, UP)) == hash(up)
    with pytest.raises(ValueError):
        shifted(base, float("nan"))
