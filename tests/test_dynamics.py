"""Dynamics: independent values, three formulations, the Christoffel C against finite differences of M,
energy and dissipation, statics through FK, the geometry as an input, inverse dynamics."""

from typing import cast

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import VP, W3, random_reachable_poses
from rprs.dynamics import forward_kinematics as fkin
from rprs.dynamics import kinematics as kin
from rprs.dynamics.equations import library, model
from rprs.dynamics.params import TABLE2, Friction, G, Geometry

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
            assert np.linalg.norm(a - b) <= 1e-9 * max(float(np.linalg.norm(b)), 1e-12), name


mus = st.integers(0, 10_000).map(lambda s: random_reachable_poses(W3, 1, seed=s, tilt=0.5)[0])


@settings(max_examples=30, deadline=None)
@given(mus, st.lists(st.floats(-1, 1), min_size=6, max_size=6).map(np.array))
def test_christoffel_c_against_finite_differences_of_m_and_the_lagrangian(vm_models, p, mu, dmu):
    # Independent of how C is built: Mdot from central differences of M along dmu must equal C + C^T
    # (a property of the Christoffel C), and C dmu must equal the Lagrangian's
    # d(M dmu)/dmu dmu - dT/dmu, a formula that never forms C.
    m = vm_models["leg-space"]
    M = ev(m.mass_matrix, mu, p)
    assert np.allclose(M, M.T, rtol=0, atol=1e-12 * np.abs(M).max())
    assert np.linalg.eigvalsh(M).min() > 0
    h = 1e-6
    Mdot = (ev(m.mass_matrix, mu + h * dmu, p) - ev(m.mass_matrix, mu - h * dmu, p)) / (2 * h)
    C = ev(m.coriolis, mu, dmu, p)
    assert np.abs(Mdot - (C + C.T)).max() <= 1e-6 * max(np.abs(Mdot).max(), 1.0)
    lag = ev(vm_models["lagrange"].coriolis_dmu, mu, dmu, p)
    assert np.allclose(C @ dmu, lag, rtol=1e-9, atol=1e-9 * max(np.abs(lag).max(), 1.0))


def _energy_drift(m, p, fr, mu0, dmu0, h, duration, hold_gravity, total):
    n = int(round(duration / h))
    mu, dmu = (np.array(a) for a in m.rk4(h, n, hold_gravity)(mu0, dmu0, np.zeros(6), p, fr))
    E = m.energy.map(n)(mu, dmu, p)
    E = np.array(E[0] + E[1] if total else E[0]).ravel()
    T0, V0 = (float(e) for e in m.energy(mu0, dmu0, p))
    ref = T0 + V0 if total else T0
    return np.abs(E - ref).max() / abs(ref), mu, dmu, E


def test_kinetic_energy_is_constant_when_gravity_is_held(compiled, p, fr_off):
    # With tau = g(mu) and no friction, M mu_dd + C mu_d = 0, so dT/dt = mu_d^T (1/2 Mdot - C) mu_d = 0:
    # T is exact, and what drifts is RK4's global error K t h^4. Halving h must divide the drift
    # by 2^4 = 16 (asserted within 12-20, at steps large enough to sit above roundoff), and the
    # drift at h = 10 ms is then below 1e-11 of T, so at Ts = 1 ms it is below 1e-15.
    mu0 = np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0])
    dmu0 = np.array([0.01, -0.01, 0.005, 0.05, -0.05, 0.1])
    e20, *_ = _energy_drift(compiled, p, fr_off, mu0, dmu0, 0.02, 2.0, True, False)
    e10, mu, *_ = _energy_drift(compiled, p, fr_off, mu0, dmu0, 0.01, 2.0, True, False)
    assert 12 < e20 / e10 < 20
    assert e10 < 1e-11
    assert all(kin.check_pose(m, W3).reachable for m in mu.T[::20])  # stayed inside the workspace


def test_total_energy_is_constant_in_free_fall(compiled, p, fr_off):
    mu0 = np.array([0.0, 0.01, 0.25, 0.0, 0.05, 0.0])
    e5, *_ = _energy_drift(compiled, p, fr_off, mu0, np.zeros(6), 5e-3, 0.2, False, True)
    e25, mu, *_ = _energy_drift(compiled, p, fr_off, mu0, np.zeros(6), 2.5e-3, 0.2, False, True)
    assert mu[2, -1] < mu0[2] - 0.01  # it really fell
    assert 12 < e5 / e25 < 20
    assert e25 < 1e-9


def test_friction_dissipates_exactly_the_energy_lost(compiled, p):
    # With friction on and no input, d(T + V)/dt = -mu_dot^T f(mu, mu_dot): the energy lost over
    # the run equals the integral of the friction power (Simpson's rule on the RK4 samples).
    fr = Friction().vector()
    mu0, dmu0 = np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0]), np.array([0.02, -0.01, 0.0, 0.1, 0.0, 0.2])
    h, n = 1e-3, 400
    mu, dmu = (np.array(a) for a in compiled.rk4(h, n, True)(mu0, dmu0, np.zeros(6), p, fr))
    mu, dmu = np.c_[mu0, mu], np.c_[dmu0, dmu]
    T = np.array(compiled.energy.map(n + 1)(mu, dmu, p)[0]).ravel()  # gravity is held, so T alone
    f = np.array(compiled.friction.map(n + 1)(mu, dmu, fr))
    power = np.sum(dmu * f, axis=0)
    assert np.all(power >= 0)  # friction never adds energy
    lost = T[0] - T[-1]
    integral = h / 3 * (power[0] + power[-1] + 4 * power[1:-1:2].sum() + 2 * power[2:-1:2].sum())
    assert lost > 1e-4 * T[0]  # the friction does something
    assert lost == pytest.approx(integral, rel=1e-6)


def test_static_efforts_are_the_potential_gradient_in_joint_space(compiled, p):
    # rho_static = J^-T g, against an independent route: move one joint by +-eps, find the pose by
    # FK, and difference the potential V (the generalized force of gravity on that joint).
    for mu in (MU1, MU2):
        rho = ev(compiled.joint_efforts, mu, ev(compiled.gravity, mu, p))
        q = kin.ik(mu, W3).q
        eps = 1e-6
        fd = []
        for i in range(6):
            V = []
            for sgn in (1, -1):
                pose = fkin.fk(q + sgn * eps * np.eye(6)[i], W3, start=mu).pose
                V.append(float(compiled.energy(pose, np.zeros(6), p)[1]))
            fd.append((V[0] - V[1]) / (2 * eps))
        assert np.allclose(rho, fd, rtol=1e-6, atol=1e-6 * np.abs(rho).max())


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
        for name, args in (
            ("forward_dynamics", (mu, dmu, tau, p, fr)),
            ("mass_matrix", (mu, p)),
            ("coriolis", (mu, dmu, p)),
            ("friction", (mu, dmu, fr)),
            ("joint_efforts", (mu, tau)),
            ("jdot_dmu", (mu, dmu)),
            ("singularity", (mu,)),
        ):
            a, b = ev(getattr(compiled, name), *args), ev(getattr(vm, name), *args)
            assert np.abs(a - b).max() <= 1e-12 * max(np.abs(b).max(), 1.0), name


def _per_design_mass_matrix(geom):
    """The first version's model: the geometry baked into the expressions as constants (an oracle)."""
    import casadi as ca

    from rprs.dynamics.robots import rprs

    mu, dmu, tau = ca.SX.sym("mu", 6), ca.SX.sym("dmu", 6), ca.SX.sym("tau", 6)
    p, geo_sym = ca.SX.sym("p", 11), ca.SX.sym("geo", 5)

    class Const:  # a Geometry's numbers where the parametric model has symbols
        r, l, d_max, delta, slider_radius, psi = geom.r, geom.l, geom.d_max, geom.delta, geom.slider_radius, geom.psi
        geo = geo_sym

    M, g, Cdmu = rprs.leg_space(cast("rprs.SymbolicGeometry", Const), mu, dmu, p)  # duck-typed
    fd = ca.solve(M, tau - Cdmu - g)
    return ca.Function("per_design", [mu, dmu, tau, p, geo_sym], [M, g, Cdmu, fd])


def test_geometry_as_an_input_equals_the_per_design_model(p):
    # The one parametric library against models with each design's numbers baked in, on random designs.
    rng = np.random.default_rng(12)
    lib = library(compiled=False).functions
    fr = Friction.off().vector()
    rl = [(rng.uniform(0.06, 0.3), rng.uniform(0.35, 0.8)) for _ in range(4)]
    designs = [VP] + [Geometry(r, l, r + l) for r, l in rl]  # stroke enough for every pose drawn
    # delta (the revolute joints' height) and R (the slider's centre of mass) are inputs too.
    designs += [Geometry(0.12, 0.5, 0.62, delta=0.03, R=0.4), Geometry(0.1, 0.45, 0.55, delta=-0.02, R=0.7)]
    for geom in designs:
        oracle = _per_design_mass_matrix(geom)
        for mu in random_reachable_poses(geom, 4, seed=int(rng.integers(int(1e6))), tilt=0.3):
            dmu, tau = rng.normal(0, 0.3, 6), rng.normal(0, 3, 6)
            M0, g0, C0, fd0 = (np.array(x).squeeze() for x in oracle(mu, dmu, tau, p, geom.vector()))
            geo = geom.vector()
            for got, want in (
                (ev(lib["mass_matrix"], mu, geo, p), M0),
                (ev(lib["gravity"], mu, geo, p), g0),
                (ev(lib["coriolis_dmu"], mu, dmu, geo, p), C0),
            ):
                assert np.abs(got - want).max() <= 1e-12 * max(np.abs(want).max(), 1e-300)
            # A solve is judged by its backward error: M (up to cond(M) ~ 1e4 here) amplifies rounding
            # in the accelerations, not in what they must balance.
            ddmu = ev(lib["forward_dynamics"], mu, dmu, tau, geo, p, fr)
            assert np.abs(M0 @ ddmu - (tau - C0 - g0)).max() <= 1e-12 * np.abs(tau - C0 - g0).max()
            assert np.abs(ddmu - fd0).max() <= 1e-15 * np.linalg.cond(M0) * np.abs(fd0).max() * 10


def test_inverse_dynamics_inverts_the_forward_dynamics(compiled, p):
    fr = Friction().vector()
    rng = np.random.default_rng(6)
    for mu in random_reachable_poses(W3, 5, seed=4):
        dmu, ddmu = rng.normal(0, 0.2, 6), rng.normal(0, 0.5, 6)
        tau, rho = (np.array(x).squeeze() for x in compiled.inverse_dynamics(mu, dmu, ddmu, p, fr))
        assert np.allclose(ev(compiled.forward_dynamics, mu, dmu, tau, p, fr), ddmu, atol=1e-9)
        assert np.allclose(kin.jacobian(mu, W3).T @ rho, tau, atol=1e-9 * np.abs(tau).max())


def test_one_library_serves_every_design_without_compiling():
    from rprs.dynamics import codegen

    library(compiled=True)  # compiled (or loaded) once
    before = codegen.COMPILES["count"]
    rng = np.random.default_rng(2)
    for _ in range(5):
        geom = Geometry(rng.uniform(0.06, 0.3), rng.uniform(0.3, 0.8), rng.uniform(0.5, 1.0))
        m = model(geom)
        assert m.compiled and float(m.singularity(kin.home(0.5 * geom.l))) == pytest.approx(1.0)
    assert codegen.COMPILES["count"] == before


def test_the_model_says_where_its_functions_are_undefined(p):
    m = model(W3, compiled=False)
    inside, beyond, on_axis = [0.05, 0, 0.2, 0, 0, 0], [0, 0, 0.6, 0, 0, 0], [-0.064, 0, 0.2, 0, 0, 0]
    assert np.all(np.isfinite(np.array(m.mass_matrix(inside, p))))
    assert np.array_equal(m.require_defined(inside), inside)
    for mu, limit in ((beyond, "link reach"), (on_axis, "axis clearance")):
        assert np.isnan(np.array(m.mass_matrix(mu, p))).any()  # the raw CasADi Function does not check
        with pytest.raises(kin.ReachError, match=limit) as e:
            m.require_defined([inside, mu])
        assert "pose 1" in str(e.value) and e.value.violations[0].leg == 1
