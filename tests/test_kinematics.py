"""Kinematics: IK closed form, Jacobians against finite differences, FK round trips, singularity."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from dynamics import kinematics as kin
from dynamics.model import symbolic_functions
from dynamics.params import DESIGNS, Geometry

W3 = DESIGNS["paper-W3"]

# SPEC section 9, from an independent implementation.
CHECK = [
    ((0.05, 0, 0.2, 0, 0, 0),
     (0, 1.256781943, -1.256781943, 0.587493400, 0.531768609, 0.531768609), -9.087819e-2),
    ((0.02, -0.01, 0.15, *np.radians([10, -5, 3])),
     (0.012938292, 2.070541269, -1.592701004, 0.572684056, 0.535948632, 0.563340050), -1.333216e-1),
]


@pytest.mark.parametrize("mu, q, det", CHECK)
def test_ik_and_det_match_independent_values(mu, q, det):
    assert np.allclose(kin.ik(mu, W3).q, q, atol=1e-9)
    assert np.linalg.det(kin.jacobian(mu, W3)) == pytest.approx(det, rel=1e-6)


def test_ik_at_home_is_the_hand_closed_form():
    # At mu_home each joint sits at radius r straight above... rho = r, theta_i = psi_i,
    # and the link's horizontal reach is sqrt(l^2 - z^2), so d = r + sqrt(l^2 - z^2).
    for z in (0.05, 0.2, 0.4):
        sol = kin.ik(kin.home(z), W3)
        assert np.allclose(kin._wrap(sol.theta - np.array(W3.psi)), 0, atol=1e-15)
        assert np.allclose(sol.d, W3.r + math.sqrt(W3.l**2 - z**2), atol=1e-15)
        assert np.allclose(sol.phi, math.asin(z / W3.l), atol=1e-15)


def test_ik_is_vectorised_and_matches_casadi():
    rng = np.random.default_rng(3)
    mu = np.c_[rng.uniform(-0.1, 0.1, (50, 2)), rng.uniform(0.05, 0.4, 50), rng.uniform(-0.5, 0.5, (50, 3))]
    f = symbolic_functions(W3)["ik"]
    q_ca = np.array(f.map(50)(mu.T)).T
    assert np.allclose(kin.ik(mu, W3).q, q_ca, atol=1e-14)
    assert kin.ik(mu.reshape(5, 10, 6), W3).q.shape == (5, 10, 6)


def test_rotation_is_eq2_and_a_rotation():
    rng = np.random.default_rng(0)
    for a in rng.uniform(-3, 3, (20, 3)):
        R = kin.rotation(a)
        assert np.allclose(R, np.array(kin.rotation_entries(*a)), atol=1e-15)
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-14) and np.linalg.det(R) == pytest.approx(1)


poses = st.tuples(
    st.floats(-0.05, 0.05), st.floats(-0.05, 0.05), st.floats(0.08, 0.35),
    st.floats(-0.6, 0.6), st.floats(-0.45, 0.45), st.floats(-0.45, 0.45),
).map(np.array)


@settings(max_examples=60, deadline=None)
@given(poses)
def test_jacobian_equals_central_differences_of_ik(mu):
    rep = kin.check_pose(mu, W3)
    if rep.rho.min() < 0.01 or not rep.reachable:
        return
    h = 1e-6
    fd = np.stack([(kin.ik(mu + h * e, W3).q - kin.ik(mu - h * e, W3).q) / (2 * h) for e in np.eye(6)], axis=1)
    fd[:3] = kin._wrap(fd[:3] * 2 * h) / (2 * h)
    J = kin.jacobian(mu, W3)
    assert np.allclose(J, fd, rtol=1e-6, atol=1e-6 * np.abs(J).max())
    J_ca = np.array(symbolic_functions(W3)["jacobian"](mu))
    assert np.allclose(J, J_ca, rtol=1e-12, atol=1e-12)


def test_jdot_mudot_equals_finite_difference_of_j_mudot_along_a_path():
    f = symbolic_functions(W3)["jdot_dmu"]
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
        assert np.allclose(np.array(f(mu, dmu)).ravel(), expected, rtol=1e-6, atol=1e-8)


@settings(max_examples=40, deadline=None)
@given(poses)
def test_fk_inverts_ik_in_the_working_mode(mu):
    rep = kin.check_pose(mu, W3)
    if not rep.reachable:
        return
    sol = kin.fk(rep.q, W3)
    assert sol.mode.working
    assert np.allclose(sol.pose, mu, atol=1e-9)
    assert np.allclose(kin.ik(sol.pose, W3).q, rep.q, atol=1e-9)  # IK o FK


def test_fk_where_plain_newton_from_home_lands_beyond_the_singularity():
    # Tilted 15-30 deg near the singularity: Newton from mu_home converges, but to another mode.
    rng = np.random.default_rng(1)
    hard = 0
    while hard < 5:
        mu = np.r_[rng.uniform(-0.05, 0.05, 2), rng.uniform(0.08, 0.3), rng.uniform(-0.6, 0.6, 3)]
        rep = kin.check_pose(mu, W3)
        if not rep.reachable:
            continue
        plain, norm, _ = kin._newton(kin.home(mu[2]), rep.q, W3, (1, 1, 1), 1e-12, 100)
        if norm < 1e-10 and np.abs(plain - mu).max() < 1e-6:
            continue  # plain Newton got this one; not a hard case
        hard += 1
        assert np.allclose(kin.fk(rep.q, W3).pose, mu, atol=1e-9)


def test_fk_offers_every_mode_and_names_them():
    q = kin.ik([0.05, 0, 0.2, 0, 0, 0], W3).q
    sols = kin.fk_all(q, W3)
    assert sum(s.mode.working for s in sols) == 1
    assert any(not s.mode.working_side for s in sols)  # same joints beyond the singularity
    assert any(s.mode.elevation == (-1, -1, -1) for s in sols)  # mirrored below the guide
    for s in sols:
        assert np.allclose(kin.ik(s.pose, W3).q[:3], q[:3], atol=1e-9)


def test_fk_errors_are_clear():
    with pytest.raises(kin.FKError, match="leg 2: stroke"):
        kin.fk([0, 2, 4, 0.5, 1.5, 0.5], W3)
    with pytest.raises(kin.FKError, match="finite"):
        kin.fk([0, 2, np.nan, 0.5, 0.5, 0.5], W3)
    with pytest.raises(kin.FKError, match="cannot close"):
        kin.fk([0, 2.0944, -2.0944, 0.88, 0.88, 0.88], W3)  # joints >= 0.37 m out, 120 deg apart


@pytest.mark.parametrize("z", [0.1, 0.2, 0.3])
@pytest.mark.parametrize("direction", [0.3, 1.9, 4.0])
def test_singularity_at_zero_tilt_is_the_circle_of_radius_r(z, direction):
    u = np.array([math.cos(direction), math.sin(direction)])
    on = np.r_[W3.r * u, z, 0, 0, 0]
    s = kin.singularity_measure(on, W3)
    assert abs(s) < 1e-9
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
    rep = kin.check_pose([0, 0, 0.6, 0, 0, 0], W3)  # beyond the link's reach: no NaN anywhere
    assert not rep.reachable and not any(np.any(np.isnan(v)) for v in rep.margins.values())
    assert any(v.limit == "link reach" for v in rep.violations)


def test_geometry_rejects_bad_values():
    with pytest.raises(ValueError, match="r must be a positive"):
        Geometry(r=-0.1, l=0.5, d_max=0.8)
    with pytest.raises(ValueError, match="l must be"):
        Geometry(r=0.1, l=float("nan"), d_max=0.8)
