"""Kinematics: IK closed form, Jacobians against finite differences, FK round trips, singularity, limits."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import VP, W3, random_reachable_poses
from rprs.dynamics import forward_kinematics as fkin
from rprs.dynamics import kinematics as kin
from rprs.dynamics.equations import symbolic_functions
from rprs.dynamics.params import Geometry, GeometryBatch

# SPEC section 9, from an independent implementation.
CHECK = [
    ((0.05, 0, 0.2, 0, 0, 0), (0, 1.256781943, -1.256781943, 0.587493400, 0.531768609, 0.531768609), -9.087819e-2),
    (
        (0.02, -0.01, 0.15, *np.radians([10, -5, 3])),
        (0.012938292, 2.070541269, -1.592701004, 0.572684056, 0.535948632, 0.563340050),
        -1.333216e-1,
    ),
]


@pytest.mark.parametrize("mu, q, det", CHECK)
def test_ik_and_det_match_independent_values(mu, q, det):
    assert np.allclose(kin.ik(mu, W3).q, q, atol=1e-9)
    assert np.linalg.det(kin.jacobian(mu, W3)) == pytest.approx(det, rel=1e-6)


def test_ik_at_home_is_the_hand_closed_form():
    # At mu_home each joint sits at rho = r, theta_i = psi_i, and the link's horizontal
    # reach is sqrt(l^2 - z^2), so d = r + sqrt(l^2 - z^2).
    for z in (0.05, 0.2, 0.4):
        sol = kin.ik(kin.home(z), W3)
        assert np.allclose(fkin.wrap(sol.theta - np.array(W3.psi)), 0, atol=1e-15)
        assert np.allclose(sol.d, W3.r + math.sqrt(W3.l**2 - z**2), atol=1e-15)
        assert np.allclose(sol.phi, math.asin(z / W3.l), atol=1e-15)


def test_ik_is_vectorised_and_matches_casadi():
    rng = np.random.default_rng(3)
    mu = np.c_[rng.uniform(-0.1, 0.1, (50, 2)), rng.uniform(0.05, 0.4, 50), rng.uniform(-0.5, 0.5, (50, 3))]
    f = symbolic_functions()["ik"]
    q_ca = np.array(f.map(50)(mu.T, W3.vector())).T
    assert np.allclose(kin.ik(mu, W3).q, q_ca, atol=1e-14)
    assert kin.ik(mu.reshape(5, 10, 6), W3).q.shape == (5, 10, 6)


def test_rotation_is_eq2_and_a_rotation():
    rng = np.random.default_rng(0)
    for a in rng.uniform(-3, 3, (20, 3)):
        R = kin.rotation(a)
        assert np.allclose(R, np.array(kin.rotation_entries(*a)), atol=1e-15)
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-14) and np.linalg.det(R) == pytest.approx(1)


# Reachable poses by construction: a seeded draw of the rejection sampler, so every example tests.
reachable = st.integers(0, 2**31 - 1).map(lambda s: random_reachable_poses(W3, 1, seed=s, tilt=0.5)[0])


@settings(max_examples=60, deadline=None)
@given(reachable)
def test_jacobian_equals_central_differences_of_ik(mu):
    h = 1e-6
    fd = np.stack([(kin.ik(mu + h * e, W3).q - kin.ik(mu - h * e, W3).q) / (2 * h) for e in np.eye(6)], axis=1)
    fd[:3] = fkin.wrap(fd[:3] * 2 * h) / (2 * h)
    J = kin.jacobian(mu, W3)
    assert np.allclose(J, fd, rtol=1e-6, atol=1e-6 * np.abs(J).max())
    J_ca = np.array(symbolic_functions()["jacobian"](mu, W3.vector()))
    assert np.allclose(J, J_ca, rtol=1e-12, atol=1e-12)


def test_jdot_mudot_equals_finite_difference_of_j_mudot_along_a_path():
    f = symbolic_functions()["jdot_dmu"]
    # mu(t) = mu0 + v t + a t^2 / 2, so d/dt (J mu_dot) = J mu_ddot + Jdot mu_dot.
    mu0 = np.array([0.02, -0.01, 0.18, 0.1, -0.05, 0.2])
    v = np.array([0.03, -0.02, 0.01, 0.2, 0.1, -0.3])
    a = np.array([0.1, 0.05, -0.02, 0.5, -0.4, 0.3])
    for t in (0.0, 0.1, 0.3):
        mu, dmu = mu0 + v * t + a * t * t / 2, v + a * t
        h = 1e-5

        def Jv(s):
            return kin.jacobian(mu0 + v * s + a * s * s / 2, W3) @ (v + a * s)

        fd = (Jv(t + h) - Jv(t - h)) / (2 * h)
        expected = fd - kin.jacobian(mu, W3) @ a
        assert np.allclose(np.array(f(mu, dmu, W3.vector())).ravel(), expected, rtol=1e-6, atol=1e-8)


def test_numpy_and_casadi_singularity_measures_agree():
    # Two formulations of s: the hand-derived numpy J and CasADi's automatic one, each divided by J at home.
    f = symbolic_functions()["singularity"]
    for geom in (W3, VP):
        for mu in random_reachable_poses(geom, 20, seed=8, tilt=0.5):
            assert float(f(mu, geom.vector())) == pytest.approx(kin.singularity_measure(mu, geom), rel=1e-10)


def test_margins_over_a_batch_of_designs_equal_one_design_at_a_time():
    rng = np.random.default_rng(4)
    X = np.c_[rng.uniform(0.04, 0.3, 7), rng.uniform(0.2, 0.8, 7), rng.uniform(0.3, 1.0, 7)]
    mu = np.c_[rng.uniform(-0.1, 0.1, (40, 2)), rng.uniform(0.05, 0.4, 40), rng.uniform(-0.4, 0.4, (40, 3))]
    batch = kin.margins(mu, GeometryBatch.from_x(X))
    for i, x in enumerate(X):
        one = kin.margins(mu, Geometry(*x))
        for k, v in one.items():
            assert np.array_equal(batch[k][i], v), k


@settings(max_examples=40, deadline=None)
@given(reachable)
def test_fk_inverts_ik_in_the_working_mode(mu):
    q = kin.ik(mu, W3).q
    sol = fkin.fk(q, W3)
    assert sol.mode.working
    assert np.allclose(sol.pose, mu, atol=1e-9)
    assert np.allclose(kin.ik(sol.pose, W3).q, q, atol=1e-9)  # IK o FK


def test_fk_where_plain_newton_from_home_lands_elsewhere():
    # Tilted 15-30 deg near the singularity: Newton from mu_home converges, but to another mode.
    rng = np.random.default_rng(1)
    hard = []
    for _ in range(2000):
        mu = np.r_[rng.uniform(-0.05, 0.05, 2), rng.uniform(0.08, 0.3), rng.uniform(-0.6, 0.6, 3)]
        if not kin.check_pose(mu, W3).reachable:
            continue
        q = kin.ik(mu, W3).q
        plain, norm, _ = fkin.newton(kin.home(mu[2]), q, W3, (1, 1, 1), 1e-12, 100)
        if norm < 1e-10 and np.abs(plain - mu).max() < 1e-6:
            continue  # plain Newton got this one; not a hard case
        hard.append(mu)
        if len(hard) == 5:
            break
    assert len(hard) == 5, "expected 5 hard cases within 2000 draws"
    for mu in hard:
        assert np.allclose(fkin.fk(kin.ik(mu, W3).q, W3).pose, mu, atol=1e-9)


def test_fk_offers_every_mode_and_names_them():
    q = kin.ik([0.05, 0, 0.2, 0, 0, 0], W3).q
    sols = fkin.fk_all(q, W3)
    assert sum(s.mode.working for s in sols) == 1
    assert any(not s.mode.working_side for s in sols)  # same joints beyond the singularity
    assert any(s.mode.elevation == (-1, -1, -1) for s in sols)  # mirrored below the guide
    for s in sols:
        assert np.allclose(kin.ik(s.pose, W3).q[:3], q[:3], atol=1e-9)


def test_fk_errors_are_clear():
    with pytest.raises(fkin.FKError, match="leg 2: stroke"):
        fkin.fk([0, 2, 4, 0.5, 1.5, 0.5], W3)
    with pytest.raises(fkin.FKError, match="finite"):
        fkin.fk([0, 2, np.nan, 0.5, 0.5, 0.5], W3)
    with pytest.raises(fkin.FKError, match="cannot close"):
        fkin.fk([0, 2.0944, -2.0944, 0.88, 0.88, 0.88], W3)  # joints >= 0.37 m out, 120 deg apart


@pytest.mark.parametrize("z", [0.1, 0.2, 0.3])
@pytest.mark.parametrize("direction", [0.3, 1.9, 4.0])
def test_singularity_at_zero_tilt_is_the_circle_of_radius_r(z, direction):
    u = np.array([math.cos(direction), math.sin(direction)])
    on = np.r_[W3.r * u, z, 0, 0, 0]
    assert abs(kin.singularity_measure(on, W3)) < 1e-9
    inside = kin.singularity_measure(np.r_[0.9 * W3.r * u, z, 0, 0, 0], W3)
    outside = kin.singularity_measure(np.r_[1.1 * W3.r * u, z, 0, 0, 0], W3)
    assert inside > 0 > outside


def test_reach_error_names_leg_limit_value_and_bound():
    with pytest.raises(kin.ReachError) as e:
        kin.require_reachable([0.064, 0, 0.2, 0, 0, 0], W3)  # |P_xy| = r: on the singular circle
    assert e.value.limit == "forward singularity"
    with pytest.raises(kin.ReachError) as e:
        kin.require_reachable([-0.0625, 0, 0.2, 0, 0, 0], W3)
    msg = str(e.value)
    assert "leg 1" in msg and "axis clearance" in msg and "rho = 0.0015 m" in msg and "0.005 m" in msg
    with pytest.raises(kin.ReachError, match="elevation limit broken, phi = 80"):
        kin.require_reachable([0, 0, W3.l * math.sin(math.radians(80)), 0, 0, 0], W3)


def test_an_undefined_pose_is_reported_never_nan():
    rep = kin.check_pose([0, 0, 0.6, 0, 0, 0], W3)  # beyond the link's reach
    assert not rep.reachable and not any(np.any(np.isnan(v)) for v in rep.margins.values())
    assert [v.limit for v in rep.violations].count("link reach") == 3
    sol = kin.ik([[0, 0, 0.6, 0, 0, 0], [0.05, 0, 0.2, 0, 0, 0]], W3)
    assert sol.defined.tolist() == [[False] * 3, [True] * 3]
    assert sol.reachable.tolist() == [False, True]
    with pytest.raises(kin.ReachError, match="pose 0: unreachable pose: leg 1: link reach"):
        kin.ik([[0, 0, 0.6, 0, 0, 0], [0.05, 0, 0.2, 0, 0, 0]], W3, check=True)
    with pytest.raises(kin.ReachError, match="J is undefined"):
        kin.jacobian([0, 0, 0.6, 0, 0, 0], W3)
    with pytest.raises(kin.ReachError, match="s is undefined.*axis clearance"):
        kin.singularity_measure([-W3.r, 0, 0.2, 0, 0, 0], W3)  # joint 1 on the axis


def test_geometry_rejects_bad_values():
    with pytest.raises(ValueError, match="r must be a positive"):
        Geometry(r=-0.1, l=0.5, d_max=0.8)
    with pytest.raises(ValueError, match="l must be"):
        Geometry(r=0.1, l=float("nan"), d_max=0.8)
    with pytest.raises(ValueError, match="at most 10 m"):
        Geometry(r=0.1, l=0.5, d_max=1e308)
