"""The 6-UPS's dynamics (SPEC section 10): the check values, M symmetric positive definite, the
Christoffel C, energy under RK4, static efforts, and MuJoCo's closed chain as an independent model."""

import functools

import casadi as ca
import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rprs.control import mujoco_plant as mp
from rprs.dynamics.equations import model
from rprs.dynamics.params import Friction, G
from rprs.dynamics.pose import rotation
from rprs.dynamics.robots import ups
from rprs.dynamics.robots import ups as um

GEOM = ups.StewartGeometry(R_b=0.25, R_p=0.15, L_min=0.30, stroke=0.20)  # SPEC section 10's check design
INERTIA = ups.StewartInertia()
P = INERTIA.vector()
MU1 = np.array([0.0, 0.0, 0.35, 0.0, 0.0, 0.0])
MU2 = np.array([0.02, -0.01, 0.33, 0.1, -0.05, 0.08])
FR_OFF = Friction.off().vector()


# ----------------------------------------------------------------------------- the library's model
# The generic builder of rprs.dynamics.equations turns ups.bodies() into M, C, g; "lagrange" is
# SPEC's definition (M = d^2T/dmu_dot^2), "newton-euler" an independent path through the same bodies.


@functools.cache
def vm(formulation: str = "lagrange"):
    """The check design's Model on CasADi's virtual machine (the same graphs as the compiled one)."""
    return model(GEOM, formulation, compiled=False)


def ev(name, mu, dmu=None, p=P, formulation="lagrange") -> np.ndarray:
    """M, g, C, Cdmu, T or V of the check design at mu (and dmu) with the inertia vector p."""
    m, dmu = vm(formulation), np.zeros(6) if dmu is None else dmu
    if name == "M":
        out = m.mass_matrix(mu, p)
    elif name == "g":
        out = m.gravity(mu, p)
    elif name == "C":
        out = m.coriolis(mu, dmu, p)
    elif name == "Cdmu":
        out = m.coriolis_dmu(mu, dmu, p)
    else:
        out = m.energy(mu, dmu, p)[("T", "V").index(name)]
    return np.array(out).squeeze()


# ----------------------------------------------------------------------------- poses by construction

S1 = [(-0.05, 0.05), (-0.05, 0.05), (0.30, 0.40), *[(-np.radians(a), np.radians(a)) for a in (10, 10, 15)]]
poses = st.tuples(*[st.floats(lo, hi) for lo, hi in S1]).map(np.array)  # the box S1: every pose has M defined
rates = st.lists(st.floats(-1, 1), min_size=6, max_size=6).map(np.array)


def s1_poses(n, seed):
    rng = np.random.default_rng(seed)
    return np.array([[rng.uniform(lo, hi) for lo, hi in S1] for _ in range(n)])


def printed(text: str):
    """The value as SPEC prints it, to its printed digits (half a unit of the last one)."""
    decimals = len(text.split(".")[1]) if "." in text else 0
    return pytest.approx(float(text), abs=0.5 * 10.0**-decimals, rel=0)


# ----------------------------------------------------------------------------- SPEC section 10's check values


@pytest.mark.parametrize(
    "mu, L, trace, m33, m66, g",
    [
        (MU1, ["0.3873586"] * 6, "11.10705", "3.758799", "0.03978649", ["0", "0", "38.53334", "0", "0", "0"]),
        (
            MU2,
            ["0.3537136", "0.3787996", "0.3851710", "0.3777028", "0.3520695", "0.3750496"],
            "11.20521",
            "3.762958",
            "0.03977390",
            ["-0.2561129", "0.1068767", "38.73814", "-0.02791715", "0.01523775", "-0.01191623"],
        ),
    ],
    ids=["level", "tilted"],
)
def test_spec_check_values(mu, L, trace, m33, m66, g):
    mu_s, geo = ca.SX.sym("mu", 6), ca.SX.sym("geo", 4)
    q = ca.Function("q", [mu_s, geo], [um.ik_sx(mu_s, um.symbolic_geometry(geo, GEOM.layout))])
    assert np.array(q(mu, GEOM.vector())).ravel().tolist() == [printed(x) for x in L]
    M = ev("M", mu)
    assert np.trace(M) == printed(trace)
    assert M[2, 2] == printed(m33) and M[5, 5] == printed(m66)
    assert ev("g", mu).tolist() == [printed(x) if x != "0" else pytest.approx(0, abs=1e-12) for x in g]


def test_the_potential_holds_every_body_and_the_payload():
    # The payload sits at P: its weight adds exactly payload * G to g_z and nothing else.
    for kg in (0.5, 3.0):
        dg = ev("g", MU2, p=INERTIA.with_payload(kg).vector()) - ev("g", MU2)
        assert dg[2] == pytest.approx(kg * G, abs=1e-12) and np.allclose(np.delete(dg, 2), 0, atol=1e-12)
    # And the weights are the twelve leg parts' and the platform's: 13 of them, 7.4 kg in all.
    mu, geo, p = ca.SX.sym("mu", 6), ca.SX.sym("geo", 4), ca.SX.sym("p", 11)
    w = um.bodies(um.symbolic_geometry(geo, GEOM.layout), mu, p).weights()
    total = ca.Function("m", [p], [sum(m for m, _ in w)])
    assert len(w) == 13 and float(total(P)) == pytest.approx(2.0 + 6 * (0.6 + 0.3), abs=1e-12)


# ----------------------------------------------------------------------------- properties of M and C


def test_newton_euler_agrees_with_the_lagrangian():
    rng = np.random.default_rng(11)
    for mu in s1_poses(10, seed=2):
        dmu = rng.uniform(-1, 1, 6)
        for name in ("M", "g", "Cdmu"):
            a, b = ev(name, mu, dmu, formulation="newton-euler"), ev(name, mu, dmu)
            assert np.linalg.norm(a - b) <= 1e-10 * max(float(np.linalg.norm(b)), 1e-12), name


def test_the_models_ik_is_the_kinematics():
    # ik_sx (in the model's Functions) and the numpy IK are the same leg_kernel on two namespaces.
    mus = s1_poses(10, seed=1)
    q = np.array([np.array(vm().ik(mu)).ravel() for mu in mus])
    assert np.allclose(q, ups.ROBOT.ik(mus, GEOM).q, rtol=0, atol=1e-15)
    assert np.allclose([np.array(vm().jacobian(mu)) for mu in mus], ups.ROBOT.jacobian(mus, GEOM), rtol=0, atol=1e-13)


inertias = st.lists(st.floats(0.2, 5.0), min_size=11, max_size=11).map(lambda k: P * np.array(k))


@settings(max_examples=30, deadline=None)
@given(poses, inertias)
def test_the_mass_matrix_is_symmetric_positive_definite(mu, p):
    M = ev("M", mu, p=p)
    assert np.all(np.isfinite(M))
    assert np.abs(M - M.T).max() <= 1e-12 * np.abs(M).max()
    assert np.linalg.eigvalsh(0.5 * (M + M.T)).min() > 0


@settings(max_examples=30, deadline=None)
@given(poses, rates)
def test_christoffel_c_against_finite_differences_of_m(mu, dmu):
    # M_dot from central differences of M along dmu must equal C + C^T, a property of the
    # Christoffel C; and C dmu must equal the Lagrangian's d(M dmu)/dmu dmu - dT/dmu.
    h = 1e-6
    Mdot = (ev("M", mu + h * dmu) - ev("M", mu - h * dmu)) / (2 * h)
    C = ev("C", mu, dmu)
    assert np.abs(Mdot - (C + C.T)).max() <= 1e-6 * max(np.abs(Mdot).max(), 1.0)
    lag = ev("Cdmu", mu, dmu)
    assert np.allclose(C @ dmu, lag, rtol=1e-9, atol=1e-9 * max(np.abs(lag).max(), 1.0))
    # C dmu is quadratic in dmu.
    assert np.allclose(ev("Cdmu", mu, 2 * dmu), 4 * lag, rtol=1e-9, atol=1e-12)


def _free_motion(mu0, dmu0, h, duration):
    """RK4 with no input and no friction: (mu, dmu), each (steps + 1, 6), and the energy T + V along it."""
    m, n = vm(), int(round(duration / h))
    mu, dmu = (np.c_[x0, np.array(x)] for x0, x in zip((mu0, dmu0), m.rk4(h, n)(mu0, dmu0, np.zeros(6), P, FR_OFF)))
    T, V = (np.array(e).ravel() for e in m.energy.map(n + 1)(mu, dmu, P))
    return mu.T, dmu.T, T + V


def test_energy_drift_under_rk4_is_of_order_h4():
    # No input, no friction: T + V is constant, and what drifts is RK4's global error, K t h^4.
    # Halving h must divide the drift by 2^4 = 16 (asserted within 12-20, at steps large enough to
    # sit well above round-off), and stay small at the coarser step.
    mu0 = np.array([0.01, -0.01, 0.35, 0.05, -0.03, 0.08])
    dmu0 = np.array([0.1, -0.05, 0.9, 0.8, -0.5, 1.0])  # thrown up, turning: it rises and falls back
    drift = {}
    for h in (4e-3, 2e-3):
        mu, dmu, E = _free_motion(mu0, dmu0, h, 0.2)
        assert np.all(np.isfinite(E))
        drift[h] = np.abs(E - E[0]).max() / abs(E[0])
    assert np.abs(mu[-1] - mu0).max() > 0.1  # it really moved
    assert ups.ROBOT.guard(mu, GEOM) is None  # within the legs' travel throughout
    assert np.all(ups.ROBOT.singularity_measure(mu, GEOM) > 0.5)  # far from the forward singularity
    assert 12 < drift[4e-3] / drift[2e-3] < 20
    assert drift[4e-3] < 1e-8


# ----------------------------------------------------------------------------- statics


def test_static_efforts_are_the_potential_gradient_in_joint_space():
    # rho = J^-T g, against an independent route: move one leg by +-eps, find the pose by FK,
    # and difference the potential V (the generalised force of gravity on that leg).
    for mu in (MU1, MU2, *s1_poses(3, seed=4)):
        rho = np.linalg.solve(ups.ROBOT.jacobian(mu, GEOM).T, ev("g", mu))
        q = ups.ROBOT.ik(mu, GEOM).q
        eps = 1e-6
        fd = []
        for i in range(6):
            V = [float(ev("V", ups.ROBOT.fk(q + s * eps * np.eye(6)[i], GEOM, start=mu).mu)) for s in (1, -1)]
            fd.append((V[0] - V[1]) / (2 * eps))
        assert np.allclose(rho, fd, rtol=1e-6, atol=1e-6 * np.abs(rho).max())


def test_gravity_is_the_gradient_of_the_potential_in_task_space():
    eps = 1e-6
    for mu in s1_poses(4, seed=5):
        fd = [(ev("V", mu + eps * e) - ev("V", mu - eps * e)) / (2 * eps) for e in np.eye(6)]
        assert np.allclose(ev("g", mu), fd, rtol=1e-7, atol=1e-7)


# ----------------------------------------------------------------------------- MuJoCo


@pytest.fixture(scope="module")
def mj():
    return mp.load(GEOM, INERTIA)


def test_the_mjcf_loads_assembled_with_its_joints_in_order(mj):
    model, data = mj
    assert model.nq == 6 * 3 + 7 and model.nv == 6 * 3 + 6 and model.nu == 6
    assert model.neq == 6 and list(model.eq_type) == [mujoco.mjtEq.mjEQ_CONNECT] * 6
    # The default configuration (qpos0, as loaded) closes every leg.
    assert data.nefc == 18 and np.abs(data.efc_pos).max() < 1e-12
    raw = mujoco.MjModel.from_xml_string(um.mjcf(GEOM, INERTIA))  # the text alone, as MuJoCo's tools open it
    fresh = mujoco.MjData(raw)
    mujoco.mj_forward(raw, fresh)
    assert np.abs(fresh.efc_pos).max() < 1e-12
    # Its layout is the home pose, every leg at mid-travel.
    body = model.body("platform").id
    assert np.allclose(data.xpos[body], ups.ROBOT.home(GEOM)[:3], atol=1e-15)
    for i in range(1, 7):
        assert data.qpos[model.joint(f"L{i}").qposadr[0]] == pytest.approx(GEOM.L_min + GEOM.stroke / 2, abs=1e-12)
    # The motors drive L1..L6 in that order, gear 1, unlimited; the dofs are in mujoco_rates' order.
    names = [model.joint(int(model.actuator_trnid[k, 0])).name for k in range(6)]
    assert names == [f"L{i}" for i in range(1, 7)]
    assert all(model.jnt_type[model.joint(n).id] == mujoco.mjtJoint.mjJNT_SLIDE for n in names)
    assert np.all(model.actuator_gear[:, 0] == 1) and not model.actuator_ctrllimited.any()
    order = [model.jnt_dofadr[model.joint(n).id] for n in um.dof_names()]
    assert order == list(range(18)) and model.jnt_dofadr[model.joint("platform").id] == 18
    assert model.jnt_type[model.joint("platform").id] == mujoco.mjtJoint.mjJNT_FREE
    assert np.allclose(model.opt.gravity, [0, 0, -9.81]) and model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    # The bodies carry SPEC's masses; the platform its exact inertia.
    assert model.body_mass[model.body("platform").id] == 2.0
    assert model.body_mass[model.body("cylinder1").id] == 0.6 and model.body_mass[model.body("rod6").id] == 0.3
    assert np.array_equal(model.body_inertia[body], [0.02, 0.02, 0.04])
    assert mp.load(GEOM, INERTIA, timestep=2e-3)[0].opt.timestep == 2e-3


def test_mujoco_mass_matrix_and_gravity_equal_ours(mj):
    model, data = mj
    for mu in [MU1, MU2, *s1_poses(8, seed=3)]:
        M_mj, g_mj = mp.task_space_terms(model, data, GEOM, mu)  # Phi^T M_q Phi and Phi^T g_q
        assert np.abs(data.efc_pos).max() < 1e-12  # set_pose closed the chain
        M, g = ev("M", mu), ev("g", mu)
        assert np.linalg.norm(M_mj - M) <= 1e-8 * np.linalg.norm(M)
        assert np.linalg.norm(g_mj - g) <= 1e-8 * np.linalg.norm(g)


def test_mujoco_bias_forces_equal_our_coriolis_terms(mj):
    # Independent of both Lagrangians: with q_dot = Phi mu_dot, q_ddot = Phi mu_ddot + Phi_dot mu_dot,
    # so C mu_dot + g = Phi^T (M_q Phi_dot mu_dot + qfrc_bias(q, q_dot)), Phi_dot from differences.
    model, data = mj
    rng = np.random.default_rng(8)
    for mu in s1_poses(4, seed=6):
        dmu = rng.uniform(-0.5, 0.5, 6)
        um.set_pose(model, data, GEOM, mu, dmu)
        Mq = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, Mq)
        h = 1e-6
        Phidot = (um.mujoco_rates(GEOM, mu + h * dmu) - um.mujoco_rates(GEOM, mu - h * dmu)) / (2 * h)
        Phi = um.mujoco_rates(GEOM, mu)
        got = Phi.T @ (Mq @ Phidot @ dmu + data.qfrc_bias)
        want = ev("Cdmu", mu, dmu) + ev("g", mu)
        assert np.linalg.norm(got - want) <= 1e-7 * np.linalg.norm(want)


def test_set_pose_gives_rates_the_constraints_accept(mj):
    model, data = mj
    rng = np.random.default_rng(2)
    for mu in s1_poses(4, seed=7):
        dmu = rng.uniform(-0.5, 0.5, 6)
        um.set_pose(model, data, GEOM, mu, dmu)
        assert np.abs(data.efc_pos).max() < 1e-12
        assert np.abs(data.efc_vel).max() < 1e-12 * max(np.abs(data.qvel).max(), 1.0)
        slides = [model.jnt_dofadr[model.joint(f"L{i}").id] for i in range(1, 7)]
        assert np.allclose(data.qvel[slides], ups.ROBOT.jacobian(mu, GEOM) @ dmu, rtol=0, atol=1e-12)
        free = model.jnt_dofadr[model.joint("platform").id]
        assert np.allclose(data.qvel[free : free + 3], dmu[:3], rtol=0, atol=1e-15)
        body = model.body("platform").id
        assert np.allclose(data.xpos[body], mu[:3], atol=1e-15)
        assert np.allclose(data.xmat[body].reshape(3, 3), rotation(mu[3:]), atol=1e-12)


def test_the_tiny_axial_inertia_does_not_change_the_result():
    # MuJoCo's leg parts spin with the universal joint; the model's do not. That term is linear in
    # the axial inertia: at 1e-9 kg m^2 it is 100x below its value at 1e-7, and within the 1e-8
    # that the comparison with MuJoCo allows.
    M = ev("M", MU2)
    err = []
    for a in (1e-9, 1e-7):
        model, data = mp.load(GEOM, INERTIA, axial=a)
        err.append(np.linalg.norm(mp.task_space_terms(model, data, GEOM, MU2)[0] - M))
    assert err[0] < 1e-8 * np.linalg.norm(M) and 90 < err[1] / err[0] < 110
