"""Kinematics and reach limits of the 6-UPS Gough-Stewart platform (SPEC section 10)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rprs.dynamics import pose, robot
from rprs.dynamics.params import ParameterError
from rprs.dynamics.robots import ups
from rprs.dynamics.robots.ups import (
    PAIRS,
    ROBOT,
    FKError,
    StewartBatch,
    StewartGeometry,
    StewartInertia,
    StewartLimits,
    leg_kernel,
    segment_distance,
)

G = ROBOT.designs["spec-check"]
DEG = math.radians

# SPEC section 10's check values (an independent implementation), design R_b 0.25, R_p 0.15, L_min 0.30, stroke 0.20.
CHECK = [
    ((0, 0, 0.35, 0, 0, 0), [0.3873586] * 6, 0.009598760, 1.0),
    (
        (0.02, -0.01, 0.33, 0.1, -0.05, 0.08),
        [0.3537136, 0.3787996, 0.3851710, 0.3777028, 0.3520695, 0.3750496],
        0.01040427,
        0.9724531,
    ),
]

# Poses drawn by construction inside a region the spec-check design reaches with every margin positive
# (x, y, z - 0.35 within +-0.03 m, each angle within +-6 deg; sampled margins >= 0.02 there).
reachable_poses = st.tuples(
    *[st.floats(-0.03, 0.03)] * 3,
    *[st.floats(-DEG(6), DEG(6))] * 3,
).map(lambda t: np.array(t) + np.array([0, 0, 0.35, 0, 0, 0]))

wild_poses = st.tuples(
    *[st.floats(-1.0, 1.0)] * 3,
    *[st.floats(-4.0, 4.0)] * 3,
).map(np.array)


# ----------------------------------------------------------------------------- SPEC's check values


@pytest.mark.parametrize("mu, L, det, s", CHECK)
def test_spec_check_values(mu, L, det, s):
    assert ROBOT.ik(mu, G).q == pytest.approx(L, rel=1e-6)
    assert np.linalg.det(ROBOT.jacobian(mu, G)) == pytest.approx(det, rel=1e-6)
    assert ROBOT.singularity_measure(mu, G) == pytest.approx(s, rel=1e-6)


def test_spec_layout():
    a = np.degrees(ups.base_angles(DEG(10)))
    b = np.degrees(ups.platform_angles(DEG(10)))
    assert a == pytest.approx([-10, 10, 110, 130, 230, 250])
    assert b == pytest.approx([-50, 50, 70, 170, 190, 290])
    assert np.linalg.norm(G.base_joints, axis=1) == pytest.approx([0.25] * 6)
    assert G.platform_joints[3] == pytest.approx([0.15 * math.cos(DEG(170)), 0.15 * math.sin(DEG(170)), 0.0])


def test_registry_finds_the_robot():
    assert robot.get("ups") is ROBOT
    assert robot.robot_of(G) is ROBOT and robot.robot_of(StewartBatch.of([G])) is ROBOT
    assert ROBOT.n_geo == 4 and ROBOT.n_p == 11
    assert [j.name for j in ROBOT.joints] == [f"L{i}" for i in range(1, 7)]


# ----------------------------------------------------------------------------- J, FK, the kernel's three paths


@settings(max_examples=40, deadline=None)
@given(reachable_poses)
def test_jacobian_matches_finite_differences(mu):
    J = ROBOT.jacobian(mu, G)
    h = 1e-6
    fd = np.empty((6, 6))
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        fd[:, k] = (ROBOT.ik(mu + e, G).q - ROBOT.ik(mu - e, G).q) / (2 * h)
    assert J == pytest.approx(fd, abs=1e-7)


@settings(max_examples=40, deadline=None)
@given(reachable_poses)
def test_fk_inverts_ik(mu):
    q = ROBOT.ik(mu, G).q
    sol = ROBOT.fk(q, G)
    assert sol.mu == pytest.approx(mu, abs=1e-9)
    assert sol.residual <= 1e-12
    assert sol.s == pytest.approx(float(ROBOT.singularity_measure(mu, G)), rel=1e-8)


def test_fk_errors():
    q = ROBOT.ik(CHECK[1][0], G).q
    with pytest.raises(FKError, match="leg 3: length .* outside its travel"):
        ROBOT.fk(np.r_[q[:2], 0.55, q[3:]], G)
    with pytest.raises(FKError, match="outside its travel"):
        ROBOT.fk(np.r_[0.29, q[1:]], G)
    with pytest.raises(FKError, match="did not converge"):
        ROBOT.fk(q, G, max_iter=1)
    # A start on the singularity (a twist of 90 deg about z, s = 0) has no Newton step.
    with pytest.raises(FKError, match="singular"):
        ROBOT.fk(q, G, start=[0, 0, 0.35, math.pi / 2, 0, 0])


def flatten(k):
    """B, L, u, J and the platform normal of a kernel's result, as one list of entries."""
    return [*(c for B in k.B for c in B), *k.L, *(c for u in k.u for c in u), *(e for row in k.J for e in row), *k.n]


@settings(max_examples=25, deadline=None)
@given(reachable_poses, st.floats(0.1, 0.4), st.floats(0.06, 0.3))
def test_kernel_paths_agree(mu, R_b, R_p):
    """MATH (floats), NUMPY (designs (pop, 1) x poses (1, npts)) and CasADi give the same B, L, u, J."""
    import casadi as ca

    ref = leg_kernel([float(v) for v in mu], R_b, R_p, ups.BETA, ups.BETA, pose.MATH)

    # numpy: three designs (the second is this one) against two poses (the first is this one).
    Rb = np.array([[0.2], [R_b], [0.3]])
    Rp = np.array([[0.1], [R_p], [0.12]])
    other = mu + np.array([0.01, 0, 0.02, 0.1, 0, 0])
    cols = [np.array([[mu[k], other[k]]]) for k in range(6)]
    npk = leg_kernel(cols, Rb, Rp, ups.BETA, ups.BETA, pose.NUMPY)

    x = ca.SX.sym("mu", 6)
    rb, rp = ca.SX.sym("R_b"), ca.SX.sym("R_p")
    sx = leg_kernel(x, rb, rp, ups.BETA, ups.BETA, pose.casadi_ops())
    f = ca.Function("k", [x, rb, rp], [ca.vertcat(*flatten(sx))])
    cas = f(mu, R_b, R_p).full().ravel()

    want = flatten(ref)
    got_np = [np.broadcast_to(v, (3, 2))[1, 0] for v in flatten(npk)]
    assert got_np == pytest.approx(want, rel=1e-12, abs=1e-14)
    assert list(cas) == pytest.approx(want, rel=1e-12, abs=1e-14)
    # The numeric IK of the robot is the same kernel.
    assert ROBOT.ik(mu, StewartGeometry(R_b, R_p, 0.3, 0.2)).q == pytest.approx(ref.L, rel=1e-14)


def test_jacobian_undefined_names_the_leg():
    # The platform level on the base with B_1 on A_1: leg 1 has no length, hence no direction.
    P = G.base_joints[0] - G.platform_joints[0]
    mu = np.r_[P, 0, 0, 0]
    assert ROBOT.ik(mu, G).defined.tolist() == [False] + [True] * 5
    with pytest.raises(pose.ReachError, match="leg 1") as err:
        ROBOT.jacobian(mu, G)
    assert err.value.leg == 1
    assert ROBOT.singularity_measure(mu, G) == -np.inf


# ----------------------------------------------------------------------------- segment distance


def brute_distance(p1, q1, p2, q2, n=1201):
    """Least distance over a dense grid of points of both segments, and the grid's error bound."""
    t = np.linspace(0.0, 1.0, n)
    a = p1 + t[:, None] * (q1 - p1)
    b = p2 + t[:, None] * (q2 - p2)
    d = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)).min()
    bound = (np.linalg.norm(q1 - p1) + np.linalg.norm(q2 - p2)) / (2 * (n - 1))
    return d, bound


def _pairs():
    rng = np.random.default_rng(7)
    out = [tuple(rng.uniform(-0.3, 0.3, (4, 3))) for _ in range(6)]
    p, d = rng.uniform(-0.2, 0.2, 3), rng.uniform(-0.2, 0.2, 3)
    off = np.cross(d, rng.normal(size=3)) * 0.3
    out += [
        (p, p + d, p + off + 0.3 * d, p + off + 1.5 * d),  # parallel, overlapping
        (p, p + d, p + off + 1.4 * d, p + off + 2.0 * d),  # parallel, disjoint along the axis
        (p, p + d, p + off + 2.0 * d, p + off - 0.5 * d),  # anti-parallel, one spanning the other
        (p, p + d, p + 1.2 * d, p + 2.0 * d),  # collinear, disjoint
        (p, p + d, p + 0.5 * d, p + 0.5 * d + off),  # touching
        (p, p, p + off, p + off + d),  # a point and a segment
        (p, p, p + off, p + off),  # two points
    ]
    return out


@pytest.mark.parametrize("seg", _pairs())
def test_segment_distance_against_brute_force(seg):
    p1, q1, p2, q2 = (np.asarray(v, dtype=float) for v in seg)
    d = float(segment_distance(p1, q1, p2, q2))
    brute, bound = brute_distance(p1, q1, p2, q2)
    assert brute >= d - 1e-12  # the exact distance is the least over both segments
    assert brute - d <= bound + 1e-12
    assert float(segment_distance(p2, q2, p1, q1)) == pytest.approx(d, abs=1e-12)
    assert float(segment_distance(q1, p1, q2, p2)) == pytest.approx(d, abs=1e-12)


def test_segment_distance_vectorised():
    segs = [tuple(np.asarray(v, dtype=float) for v in s) for s in _pairs()]
    stacked = [np.stack([s[k] for s in segs]) for k in range(4)]
    one_by_one = [float(segment_distance(*s)) for s in segs]
    assert segment_distance(*stacked) == pytest.approx(one_by_one, abs=1e-15)


def test_collision_margin_is_the_legs_distance_in_pairs_order():
    mu = np.array([0.01, -0.02, 0.34, 0.3, 0.1, -0.1])
    m = ROBOT.margins(mu, G)["collision"]
    A, B = G.base_joints, ROBOT.ik(mu, G).B
    assert len(PAIRS) == 15 and m.shape == (15,)
    for k, (i, j) in enumerate(PAIRS):
        brute, bound = brute_distance(A[i], B[i], A[j], B[j], n=801)
        assert m[k] + 0.03 == pytest.approx(brute, abs=bound + 1e-12)


# ----------------------------------------------------------------------------- margins and reports


@settings(max_examples=50, deadline=None)
@given(wild_poses)
def test_margins_never_nan(mu):
    m = ROBOT.margins(mu, G)
    for k, v in m.items():
        assert not np.any(np.isnan(v)), k
    assert not any(np.any(np.isnan(v)) for v in ROBOT.worst_margin(m).values())
    report = ROBOT.check_pose(mu, G)
    assert report.reachable == all(v >= 0 for v in ROBOT.worst_margin(m).values())


def test_margins_never_nan_where_degenerate():
    P = G.base_joints[0] - G.platform_joints[0]
    poses = np.array(
        [np.r_[P, 0, 0, 0], [0, 0, 0, 0, 0, 0], [0, 0, 0.35, 0, math.pi, 0], [0, 0, 0.35, math.pi / 2, 0, 0]]
    )
    m = ROBOT.margins(poses, G)
    assert all(not np.any(np.isnan(v)) for v in m.values())
    assert m["travel_min"][0, 0] == pytest.approx(-0.30)
    assert m["ujoint"][0, 0] < 0 and m["sjoint"][0, 0] < 0  # a leg without direction breaks its joints
    assert m["singularity"][1] == -np.inf  # at Pz = 0 the home pose itself is singular
    report = ROBOT.check_pose(poses[0], G)
    assert [(v.leg, v.limit) for v in report.violations if v.leg == 1] == [(1, "travel")]


def test_margins_values_and_batch_shapes():
    mu = np.array([CHECK[0][0], CHECK[1][0]], dtype=float)
    m = ROBOT.margins(mu, G)
    L = ROBOT.ik(mu, G).q
    assert m["travel_min"] == pytest.approx(L - 0.30)
    assert m["travel_max"] == pytest.approx(0.50 - L)
    u = ROBOT.ik(mu, G).u
    assert m["ujoint"] == pytest.approx(DEG(45) - np.arccos(u[..., 2]), abs=1e-12)
    assert m["singularity"] == pytest.approx([1 - 0.05, 0.9724531 - 0.05], rel=1e-6)
    assert {k: v.shape for k, v in m.items()} == {
        "travel_min": (2, 6),
        "travel_max": (2, 6),
        "ujoint": (2, 6),
        "sjoint": (2, 6),
        "collision": (2, 15),
        "singularity": (2,),
    }
    other = G.replace(R_b=0.3, stroke=0.1)
    mb = ROBOT.margins(mu, StewartBatch.of([G, other]), StewartLimits(stroke_reserve=0.01))
    assert mb["collision"].shape == (2, 2, 15) and mb["singularity"].shape == (2, 2)
    for k, g in enumerate((G, other)):
        one = ROBOT.margins(mu, g, StewartLimits(stroke_reserve=0.01))
        for key in one:
            assert mb[key][k] == pytest.approx(one[key], rel=1e-12, abs=1e-15)
    assert ROBOT.singularity_measure(mu, StewartBatch.of([G, other])).shape == (2, 2)
    w = ROBOT.worst_margin(m)
    assert set(w) == set(ROBOT.limit_names) and w["travel"].shape == (2,)
    assert set(ROBOT.per_leg_worst(m)) == {"travel", "ujoint", "sjoint"}


def test_check_pose_names_the_broken_limit():
    assert ROBOT.check_pose(CHECK[1][0], G).reachable
    tilted = ROBOT.check_pose([0, 0, 0.35, 0, DEG(50), 0], G)
    assert {v.limit for v in tilted.violations} & {"ujoint", "sjoint"}
    v = next(v for v in tilted.violations if v.limit == "sjoint")
    assert v.unit == "deg" and v.value > v.bound == pytest.approx(DEG(45)) and v.leg in range(1, 7)
    assert "deg" in str(v) and f"leg {v.leg}" in str(v)

    high = ROBOT.check_pose([0, 0, 0.6, 0, 0, 0], G)
    assert [(v.leg, v.limit) for v in high.violations] == [(i, "travel") for i in range(1, 7)]
    assert all(v.kind == "max" and v.bound == pytest.approx(0.5) for v in high.violations)
    low = ROBOT.check_pose([0, 0, 0.2, 0, 0, 0], G, StewartLimits(stroke_reserve=0.01))
    assert all(v.limit == "travel" and v.kind == "min" and v.bound == pytest.approx(0.31) for v in low.violations)

    # At home the legs of the pairs (1, 6), (2, 3), (4, 5) are 0.052 m apart: a 6 cm clearance breaks them.
    close = ROBOT.check_pose(CHECK[0][0], G, StewartLimits(clearance=0.06))
    pairs = [v.legs for v in close.violations]
    assert None not in pairs and sorted(p for p in pairs if p is not None) == [(1, 6), (2, 3), (4, 5)]
    assert all(v.limit == "collision" and v.unit == "m" and v.value < 0.06 for v in close.violations)
    assert "legs 1 and 6" in str(next(v for v in close.violations if v.legs == (1, 6)))

    twisted = ROBOT.check_pose([0, 0, 0.35, math.pi / 2, 0, 0], G)
    sing = [v for v in twisted.violations if v.limit == "forward singularity"]
    assert len(sing) == 1 and sing[0].leg is None and abs(twisted.s) < 1e-9

    with pytest.raises(pose.ReachError, match="sjoint"):
        ROBOT.require_reachable([0, 0, 0.35, 0, DEG(50), 0], G)
    with pytest.raises(pose.ReachError, match="pose 1: "):
        ROBOT.ik([CHECK[0][0], [0, 0, 0.6, 0, 0, 0]], G, check=True)
    assert ROBOT.ik(np.array([CHECK[0][0], CHECK[1][0]]), G, check=True).reachable.all()


def test_home_is_level_at_mid_travel():
    for g in (G, G.replace(R_b=0.35, stroke=0.0), G.replace(beta_b=DEG(20))):
        h = ROBOT.home(g)
        assert h[[0, 1, 3, 4, 5]].tolist() == [0.0] * 5
        assert ROBOT.ik(h, g).q == pytest.approx([g.L_min + g.stroke / 2] * 6, rel=1e-14)
    assert ROBOT.home(StewartBatch.of([G, G.replace(L_min=0.4)])).shape == (2, 6)
    with pytest.raises(ValueError, match="no home pose"):
        ROBOT.home(StewartGeometry(0.5, 0.05, 0.1, 0.0))


def test_guard_finds_the_first_end_stop():
    mu = np.array([CHECK[0][0], CHECK[1][0], [0.0, 0.0, 0.6, 0, 0, 0], [0.0, 0.0, 0.2, 0, 0, 0]])
    assert ROBOT.guard(mu[:2], G) is None
    k, leg, cause, value = ROBOT.guard(mu, G)
    assert (k, leg) == (2, 1) and "L > L_min + stroke" in cause and value > 0.5
    k, leg, cause, value = ROBOT.guard(mu[3:], G)
    assert (k, leg) == (0, 1) and "L < L_min" in cause and value < 0.3


def test_sizing_and_design_margins():
    rng = np.random.default_rng(3)
    poses = rng.uniform(-1, 1, (200, 6)) * [0.05, 0.05, 0.05, DEG(10), DEG(10), DEG(15)] + [0, 0, 0.35, 0, 0, 0]
    X = np.array([[0.25, 0.15, 9.0, 9.0], [0.3, 0.1, 0.0, 0.0]])
    lim = StewartLimits(stroke_reserve=0.01)
    S = ROBOT.sized_for_poses(X, poses, lim)
    assert S[:, :2].tolist() == X[:, :2].tolist() and X[0, 2] == 9.0  # X itself untouched
    m = ROBOT.margins(poses, StewartBatch.from_x(S), lim)
    assert m["travel_min"].min(axis=(1, 2)) == pytest.approx([0, 0], abs=1e-12)
    assert m["travel_max"].min(axis=(1, 2)) == pytest.approx([0, 0], abs=1e-12)
    L = ROBOT.ik(poses, G).q
    assert S[0, 2] == pytest.approx(L.min() - 0.01) and S[0, 3] == pytest.approx(L.max() - L.min() + 0.02)
    dm = ROBOT.design_margins(np.array([G.vector(), [0.2, 0.2, 0.3, 0.3]]))
    assert dm["buildable"] == pytest.approx([0.3 - 0.05 - 0.2, 0.3 - 0.05 - 0.3])
    assert ROBOT.exact_box_margins(G, ROBOT.workspaces["S1"], np.zeros(3)) == {}


# ----------------------------------------------------------------------------- parameters


def test_geometry_and_batch():
    assert G.vector().tolist() == [0.25, 0.15, 0.30, 0.20]
    assert G.size == pytest.approx(0.9) and G.L_max == pytest.approx(0.5)
    assert G.layout == (DEG(10), DEG(10)) and StewartGeometry.FIELDS == ("R_b", "R_p", "L_min", "stroke")
    assert StewartGeometry(0.2, 0.1, 0.3, 0).stroke == 0.0
    for field, bad in (("R_b", -0.1), ("R_p", 0.0), ("L_min", math.inf), ("stroke", -0.01), ("R_b", 11.0)):
        with pytest.raises(ParameterError) as err:
            G.replace(**{field: bad})
        assert err.value.field == field
    with pytest.raises(ParameterError, match="beta_p"):
        G.replace(beta_p=math.nan)
    wide = G.replace(beta_b=DEG(15))
    b = StewartBatch.from_x([G.vector(), [0.3, 0.1, 0.4, 0.1]], like=wide)
    assert len(b) == 2 and b[1] == StewartGeometry(0.3, 0.1, 0.4, 0.1, beta_b=DEG(15))
    assert b.vectors().tolist() == [G.vector().tolist(), [0.3, 0.1, 0.4, 0.1]]
    assert StewartBatch.from_x(G.vector()).beta_b == ups.BETA
    assert StewartBatch.of([G, G.replace(R_b=0.3)])[1].R_b == 0.3
    with pytest.raises(ValueError, match="shares beta"):
        StewartBatch.of([G, wide])


def test_limits():
    assert StewartLimits().changed() == {}
    assert StewartLimits(clearance=0.04).changed() == {"clearance": 0.04}
    for field, bad in (
        ("ujoint_max", DEG(90)),
        ("sjoint_max", 0.0),
        ("clearance", 0.0),
        ("s_min", 1.0),
        ("stroke_reserve", -0.01),
        ("buildable_gap", math.nan),
    ):
        with pytest.raises(ParameterError) as err:
            StewartLimits(**{field: bad})
        assert err.value.field == field


def test_inertia():
    p = StewartInertia()
    assert p.vector().tolist() == [2.0, 0.0, 0.02, 0.02, 0.04, 0.6, 0.3, 0.15, 0.15, 0.006, 0.003]
    assert StewartInertia.FIELDS[0] == "m_p" and len(StewartInertia.FIELDS) == 11
    k = p.with_payload(1.5).scaled(2.0)
    assert (k.m_p, k.payload, k.I_pz, k.m_c, k.I_r, k.e_c, k.e_r) == (4.0, 0.0, 0.08, 1.2, 0.006, 0.15, 0.15)
    with pytest.raises(ParameterError) as err:
        StewartInertia(m_r=0.0)
    assert err.value.field == "m_r"
    with pytest.raises(ParameterError, match="e_c"):
        StewartInertia(e_c=-0.1)
    with pytest.raises(ParameterError, match="at scale"):
        StewartInertia(m_c=900.0).scaled(2.0)
    with pytest.raises(ValueError, match="payload"):
        p.with_payload(-1.0)
    assert p.is_rigid_body_platform and not StewartInertia(I_pz=0.05).is_rigid_body_platform
    with pytest.warns(UserWarning, match="triangle inequality"):
        StewartInertia(I_pz=0.05).warn_if_not_rigid()


def test_the_model_refuses_a_pose_where_a_leg_has_no_length():
    # B_1 on A_1: u_1 and J do not exist there; the model says which leg instead of returning NaN.
    from rprs.dynamics.equations import model
    from rprs.dynamics.pose import ReachError

    geom = ROBOT.designs["spec-check"]
    A, Bp = geom.base_joints[0], geom.platform_joints[0]
    mu = np.r_[A - Bp, 0.0, 0.0, 0.0]  # level platform, B_1 = P + B_1^P = A_1
    with pytest.raises(ReachError, match="leg 1"):
        model(geom, compiled=False).require_defined(mu)
    model(geom, compiled=False).require_defined(ROBOT.home(geom))  # a pose where every leg exists passes
