"""Dynamics: independent values, structure (SPD, skew), two formulations, energy, statics."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from conftest import W3, random_reachable_poses
from dynamics.params import G, TABLE2, Friction

MU1 = np.array([0.05, 0, 0.2, 0, 0, 0])
MU2 = np.array([0.02, -0.01, 0.15, *np.radians([10, -5, 3])])
DMU = np.array([0.01, 0.02, -0.01, 0.1, -0.05, 0.2])


def ev(f, *args):
    return np.array(f(*args)).squeeze()


@pytest.mark.parametrize("formulation", ["leg-space", "newton-euler", "lagrange"])
def test_spec_check_values(vm_models, p, formulation):
    m = vm_models[formulation]
    for mu, trace, m33, m66 in ((MU1, 1312.811811, 3.622316, 0.204961), (MU2, 1705.843338, 3.295381, 0.241225)):
        M = ev(m.mass_matrix, mu, p)
        assert np.trace(M) == pytest.approx(trace, abs=1e-6)
        assert M[2, 2] == pytest.approx(m33, abs=1e-6) and M[5, 5] == pytest.approx(m66, abs=1e-6)
        assert np.allclose(ev(m.gravity, mu, p), [0, 0, 19.1295, 0, 0, 0], atol=1e-12)
    expected = [5.787251, 0.9995729, 0.0469295, 0.1821861, 0.00394779, -0.0007348421]
    assert np.allclose(ev(m.coriolis_dmu, MU1, DMU, p), expected, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("formulation", ["leg-space", "newton-euler"])
def test_the_formulations_agree_with_the_lagrangian(vm_models, p, formulation):
    fast, la = vm_models[formulation], vm_models["lagrange"]
    rng = np.random.default_rng(11)
    for mu in random_reachable_poses(W3, 25, seed=2, tilt=0.5):
        dmu = rng.normal(0, 0.3, 6)
        for name, args in (("mass_matrix", (mu, p)), ("gravity", (mu, p)), ("coriolis_dmu", (mu, dmu, p))):
            a, b = ev(getattr(fast, name), *args), ev(getattr(la, name), *args)
            assert np.linalg.norm(a - b) <= 1e-9 * max(np.linalg.norm(b), 1e-12), name


mus = st.integers(0, 10_000).map(lambda s: random_reachable_poses(W3, 1, seed=s, tilt=0.5)[0])


@settings(max_examples=30, deadline=None)
@given(mus, st.lists(st.floats(-1, 1), min_size=6, max_size=6).map(np.array))
def test_mass_matrix_spd_and_mdot_minus_2c_skew(vm_models, p, mu, dmu):
    m = vm_models["leg-space"]
    M = ev(m.mass_matrix, mu, p)
    assert np.allclose(M, M.T, rtol=0, atol=1e-12 * np.abs(M).max())
    assert np.linalg.eigvalsh(M).min() > 0
    h = 1e-6
    Mdot = (ev(m.mass_matrix, mu + h * dmu, p) - ev(m.mass_matrix, mu - h * dmu, p)) / (2 * h)
    N = Mdot - 2 * ev(m.coriolis, mu, dmu, p)
    assert np.abs(N + N.T).max() <= 1e-6 * max(np.abs(Mdot).max(), 1.0)
    assert np.allclose(ev(m.coriolis, mu, dmu, p) @ dmu, ev(m.coriolis_dmu, mu, dmu, p), atol=1e-10)


def _energy_drift(m, p, fr, mu0, dmu0, h, duration, hold_gravity, total):
    n = int(round(duration / h))
    mu, dmu = (np.array(a) for a in m.rk4(h, n, hold_gravity)(mu0, dmu0, np.zeros(6), p, fr))
    E = m.energy.map(n)(mu, dmu, p)
    E = np.array(E[0] + E[1] if total else E[0]).ravel()
    T0, V0 = (float(e) for e in m.energy(mu0, dmu0, p))
    ref = T0 + V0 if total else T0
    return np.abs(E - ref).max() / abs(ref), mu


def test_kinetic_energy_is_constant_when_gravity_is_held(compiled, p, fr_off):
    # With tau = g(mu) and no friction, M mu_dd + C mu_d = 0, so dT/dt = mu_d^T (1/2 Mdot - C) mu_d = 0:
    # T is exact, and what drifts is RK4's global error K t h^4. Halving h must divide the drift
    # by 2^4 = 16 (asserted within 12-20, at steps large enough to sit above roundoff), and the
    # drift at h = 10 ms is then below 1e-11 of T, so at Ts = 1 ms it is below 1e-15.
    mu0 = np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0])  # from home, a drift that stays reachable for 2 s
    dmu0 = np.array([0.01, -0.01, 0.005, 0.05, -0.05, 0.1])
    e20, _ = _energy_drift(compiled, p, fr_off, mu0, dmu0, 0.02, 2.0, True, False)
    e10, mu = _energy_drift(compiled, p, fr_off, mu0, dmu0, 0.01, 2.0, True, False)
    assert 12 < e20 / e10 < 20
    assert e10 < 1e-11
    from dynamics import kinematics as kin
    assert all(kin.check_pose(m, W3).reachable for m in mu.T[::20])  # stayed inside the workspace


def test_total_energy_is_constant_in_free_fall(compiled, p, fr_off):
    # No input: T + V is exact, the drift is RK4's (order 4, as above).
    mu0 = np.array([0.0, 0.01, 0.25, 0.0, 0.05, 0.0])
    e5, _ = _energy_drift(compiled, p, fr_off, mu0, np.zeros(6), 5e-3, 0.2, False, True)
    e25, mu = _energy_drift(compiled, p, fr_off, mu0, np.zeros(6), 2.5e-3, 0.2, False, True)
    assert mu[2, -1] < mu0[2] - 0.01  # it really fell
    assert 12 < e5 / e25 < 20
    assert e25 < 1e-9


def test_static_efforts_hold_the_pose(compiled, p):
    from dynamics.kinematics import jacobian
    fr = Friction().vector()
    for mu in (MU1, MU2):
        g = ev(compiled.gravity, mu, p)
        rho = ev(compiled.joint_efforts, mu, g)
        assert np.allclose(jacobian(mu, W3).T @ rho, g, atol=1e-12)
        traj, _ = compiled.rk4(1e-3, 500, False)(mu, np.zeros(6), jacobian(mu, W3).T @ rho, p, fr)
        assert np.abs(np.array(traj) - mu[:, None]).max() < 1e-12


def test_payload_adds_exactly_its_weight(vm_models):
    m = vm_models["newton-euler"]
    for kg in (0.5, 2.5):
        dg = ev(m.gravity, MU2, TABLE2.with_payload(kg).vector()) - ev(m.gravity, MU2, TABLE2.vector())
        assert dg[2] == pytest.approx(kg * G, abs=1e-12)
        assert np.allclose(np.delete(dg, 2), 0, atol=1e-12)


def test_compiled_equals_virtual_machine(compiled, vm_models, p):
    vm = vm_models["leg-space"]
    assert compiled.compiled
    fr = Friction().vector()
    rng = np.random.default_rng(5)
    for mu in random_reachable_poses(W3, 5, seed=9):
        dmu, tau = rng.normal(0, 0.3, 6), rng.normal(0, 5, 6)
        for name, args in (("forward_dynamics", (mu, dmu, tau, p, fr)), ("mass_matrix", (mu, p)),
                           ("coriolis", (mu, dmu, p)), ("friction", (mu, dmu, fr)),
                           ("joint_efforts", (mu, tau)), ("jdot_dmu", (mu, dmu))):
            a, b = ev(getattr(compiled, name), *args), ev(getattr(vm, name), *args)
            assert np.abs(a - b).max() <= 1e-12 * max(np.abs(b).max(), 1.0), name


def test_friction_acts_at_the_joints(vm_models):
    from dynamics.kinematics import jacobian
    m = vm_models["newton-euler"]
    fr = Friction().vector()
    qdot = jacobian(MU2, W3) @ DMU
    b = np.r_[[0.05] * 3, [2.0] * 3]
    fc = np.r_[[0.05] * 3, [0.5] * 3]
    expected = jacobian(MU2, W3).T @ (b * qdot + fc * np.tanh(qdot / 0.01))
    assert np.allclose(ev(m.friction, MU2, DMU, fr), expected, atol=1e-12)
