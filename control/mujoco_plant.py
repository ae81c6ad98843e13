"""The same robot in MuJoCo, generated from the parameter dataclasses (issue: virtual prototype).

Each leg is a tree: a hinge about z carries the circular slider (body a), a slide
carries the linear slider (body b), and a hinge about the arm's tangential axis
carries the link. The platform is a free body; each spherical joint is an equality
``connect`` between a site at the link's end and a site on the platform.

Geoms are for looks only (no contacts; every body's inertia is given explicitly).
``task_space_terms`` projects MuJoCo's mass matrix and gravity to task space through
the closed-chain map Phi (mu_dot -> the 15 joint rates), to compare with ours;
``simulate_mujoco`` runs the same compiled controllers with MuJoCo as the plant.
"""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np

from dynamics.kinematics import ik, ik_expr, leg_coordinates, omega_body, rotation, rotation_sx
from dynamics.params import TABLE2, Geometry, Inertia

AXIAL = 1e-9  # kg m^2: a slender link's axial inertia, which MuJoCo needs positive


def mjcf(geom: Geometry, inertia: Inertia = TABLE2, timestep: float = 1e-3, axial: float = AXIAL) -> str:
    """MJCF text for a design. The platform gets a valid placeholder inertia; see load().

    Bodies a and b only ever turn about the base z axis, so their x and y inertias never
    enter the dynamics: they are set to I/2 to satisfy MuJoCo's triangle check.
    """
    R, l = geom.slider_radius, geom.l
    i = inertia
    legs = []
    for k, psi in enumerate(geom.psi):
        legs.append(f"""
    <body name="arm{k}" pos="0 0 0" euler="0 0 {psi}">
      <joint name="theta{k}" type="hinge" axis="0 0 1"/>
      <inertial pos="{R} 0 0" mass="{i.m_a}" diaginertia="{i.I_a / 2} {i.I_a / 2} {i.I_a}"/>
      <geom class="look" type="capsule" fromto="0 0 0 {R} 0 0" size="0.006" rgba="0.5 0.5 0.55 1"/>
      <geom class="look" type="box" pos="{R} 0 0" size="0.02 0.03 0.012" rgba="0.3 0.3 0.35 1"/>
      <body name="slider{k}" pos="0 0 0">
        <joint name="d{k}" type="slide" axis="1 0 0"/>
        <inertial pos="0 0 0" mass="{i.m_b}" diaginertia="{i.I_b / 2} {i.I_b / 2} {i.I_b}"/>
        <geom class="look" type="box" size="0.025 0.018 0.012" rgba="0.85 0.45 0.1 1"/>
        <body name="link{k}" pos="0 0 {geom.delta}">
          <joint name="phi{k}" type="hinge" axis="0 1 0"/>
          <inertial pos="{-l / 2} 0 0" mass="{i.m_l}" diaginertia="{axial} {i.I_l} {i.I_l}"/>
          <site name="tip{k}" pos="{-l} 0 0"/>
          <geom class="look" type="capsule" fromto="0 0 0 {-l} 0 0" size="0.007" rgba="0.2 0.45 0.8 1"/>
        </body>
      </body>
    </body>""")
    sites = "".join(f'\n      <site name="joint{k}" pos="{c[0]} {c[1]} {c[2]}"/>' for k, c in enumerate(geom.attachments))
    connects = "".join(f'\n    <connect site1="tip{k}" site2="joint{k}" solref="0.002 1" '
                       f'solimp="0.9999 0.9999 0.001"/>' for k in range(3))
    motors = "".join(f'\n    <motor joint="{j}{k}"/>' for j in ("theta", "d") for k in range(3))
    m_p = i.m_p + i.payload
    return f"""<mujoco model="3-RPRS">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep}" integrator="RK4" gravity="0 0 -9.81"/>
  <default>
    <default class="look"><geom contype="0" conaffinity="0" group="1"/></default>
  </default>
  <visual><global offwidth="960" offheight="720"/></visual>
  <worldbody>
    <light pos="0 -1 2" dir="0 0.5 -1" diffuse="0.9 0.9 0.9"/>
    <camera name="view" pos="0.9 -0.9 0.42" xyaxes="0.707 0.707 0 -0.148 0.148 0.978"/>
    <geom class="look" type="cylinder" pos="0 0 -0.015" size="{R * 1.05} 0.005" rgba="0.75 0.75 0.78 1"/>
    <geom class="look" type="cylinder" pos="0 0 0" size="0.02 0.02" rgba="0.3 0.3 0.3 1"/>{"".join(legs)}
    <body name="platform" pos="0 0 {0.5 * l}">
      <freejoint name="platform"/>
      <inertial pos="0 0 0" mass="{m_p}" diaginertia="1 1 1"/>{sites}
      <geom class="look" type="cylinder" size="{geom.r * 1.15} 0.005" rgba="0.8 0.8 0.2 1"/>
    </body>
  </worldbody>
  <equality>{connects}
  </equality>
  <actuator>{motors}
  </actuator>
</mujoco>
"""


_warned = False


def load(geom: Geometry, inertia: Inertia = TABLE2, timestep: float = 1e-3, axial: float = AXIAL):
    """Compile the model and write the true platform inertia after MuJoCo's own checks.

    Table 2's diag(0.2, 0.02, 0.03) breaks the rigid-body triangle inequality, so the
    compiler rejects it; the dynamics do not care, so it is written into the compiled model.
    """
    import mujoco

    global _warned
    model = mujoco.MjModel.from_xml_string(mjcf(geom, inertia, timestep, axial))
    b = model.body("platform").id
    model.body_inertia[b] = [inertia.I_px, inertia.I_py, inertia.I_pz]
    data = mujoco.MjData(model)
    mujoco.mj_setConst(model, data)  # MuJoCo 4 caches quantities derived from the inertias
    if not inertia.is_rigid_body_platform and not _warned:
        _warned = True
        warnings.warn("MuJoCo model: platform inertia written after compilation; no rigid body has it", stacklevel=2)
    return model, data


def joint_order(model) -> list[int]:
    """qpos addresses of theta0-2, d0-2, phi0-2, then the free joint's 7."""
    names = [f"{j}{k}" for j in ("theta", "d", "phi") for k in range(3)]
    return [model.joint(n).qposadr[0] for n in names] + [model.joint("platform").qposadr[0]]


def set_pose(model, data, geom: Geometry, mu, dmu=None) -> None:
    """Assemble the closed chain at pose mu (and rates dmu) from our IK and Phi."""
    import mujoco

    mu = np.asarray(mu, dtype=float)
    sol = ik(mu, geom)
    adr = joint_order(model)
    for k in range(3):
        data.qpos[adr[k]] = sol.theta[k] - geom.psi[k]
        data.qpos[adr[3 + k]] = sol.d[k]
        data.qpos[adr[6 + k]] = sol.phi[k]
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rotation(mu[3:]).ravel())
    data.qpos[adr[9]:adr[9] + 3] = mu[:3]
    data.qpos[adr[9] + 3:adr[9] + 7] = quat
    data.qvel[:] = 0 if dmu is None else phi_map(geom)(mu) @ np.asarray(dmu, dtype=float)
    mujoco.mj_forward(model, data)


_PHI: dict = {}


def phi_map(geom: Geometry):
    """Phi(mu): mu_dot -> the 15 joint rates [theta_dot, d_dot, phi_dot, v_world, w_body]."""
    if geom not in _PHI:
        mu, dmu = ca.SX.sym("mu", 6), ca.SX.sym("dmu", 6)
        parts = ca.vertsplit(mu)
        q = ca.vertcat(*ik_expr(parts, geom))
        phis = ca.vertcat(*[ca.asin(h / geom.l) for _, _, h in leg_coordinates(parts, geom)])
        w_body = omega_body(rotation_sx(mu[3], mu[4], mu[5]), mu, dmu)
        rates = ca.vertcat(ca.jacobian(q, mu) @ dmu, ca.jacobian(phis, mu) @ dmu, dmu[:3], w_body)
        f = ca.Function("phi", [mu], [ca.jacobian(rates, dmu)])
        _PHI[geom] = lambda m: np.array(f(m))
    return _PHI[geom]


def task_space_terms(model, data, geom: Geometry, mu):
    """MuJoCo's mass matrix and gravity projected to task space: Phi^T M_q Phi and Phi^T g_q."""
    import mujoco

    set_pose(model, data, geom, mu)
    # Columns of Phi are in our joint order; MuJoCo's dofs follow its own.
    dof = [model.jnt_dofadr[model.joint(f"{j}{k}").id] for j in ("theta", "d", "phi") for k in range(3)]
    free = model.jnt_dofadr[model.joint("platform").id]
    order = dof + list(range(free, free + 6))
    Mq = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, Mq)  # MuJoCo 4: (m, d, dst)
    Phi = phi_map(geom)(mu)
    Mq, gq = Mq[np.ix_(order, order)], data.qfrc_bias[order]  # qfrc_bias at rest is gravity alone
    return Phi.T @ Mq @ Phi, Phi.T @ gq


# ----------------------------------------------------------------------------- co-simulation


class MujocoController:
    """The compiled controller for the joint-space plant, one call a control period.

    Inputs: meas (13 = P, quaternion w x y z, linear velocity in the world frame, angular
    velocity in the body frame), noise (12), ref (18), E, Z, p_hat, gains, dist (6).
    It converts the platform's state to mu and Euler rates, adds the measurement noise,
    applies the same law as the task-space plant, and returns rho = J^-T (tau_c + tau_d)
    at the measured pose, with tau_c, E, Z, eta_hat and the noise-free mu, dmu.
    """

    def __init__(self, geom: Geometry, Ts: float = 1e-3, compiled: bool = True):
        from dynamics import codegen
        from dynamics.model import symbolic_functions

        from .simulate import control_law

        f = symbolic_functions(geom)
        meas, noise, ref = ca.SX.sym("meas", 13), ca.SX.sym("noise", 12), ca.SX.sym("ref", 18)
        E, Z, ph, k, dist = (ca.SX.sym(n, m) for n, m in (("E", 6), ("Z", 6), ("p_hat", 11), ("gains", 30),
                                                           ("dist", 6)))
        w, x, y, z = (meas[3 + i] for i in range(4))
        R = ca.vertcat(
            ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
            ca.horzcat(2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
            ca.horzcat(2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)))
        angles = ca.vertcat(ca.atan2(R[1, 0], R[0, 0]), -ca.asin(R[2, 0]), ca.atan2(R[2, 1], R[2, 2]))
        # Euler rates from the body angular velocity: w_b = Em(angles) a_dot (eq. 2's chain rule).
        a, ad = ca.SX.sym("a", 3), ca.SX.sym("ad", 3)
        w_b = omega_body(rotation_sx(a[0], a[1], a[2]), a, ad)
        Em = ca.Function("Em", [a], [ca.jacobian(w_b, ad)])(angles)
        mu = ca.vertcat(meas[:3], angles)
        dmu = ca.vertcat(meas[7:10], ca.solve(Em, meas[10:13]))
        mu_m, dmu_m = mu + noise[:6], dmu + noise[6:]
        tau_c, E_next, Z_next, eta = control_law(f, mu_m, dmu_m, ref, E, Z, ph, k, Ts)
        rho = ca.solve(f["jacobian"](mu_m).T, tau_c + dist)
        home = ca.vertcat(0, 0, mu[2], 0, 0, 0)
        s = ca.det(f["jacobian"](mu)) / ca.det(f["jacobian"](home))  # s(mu) of the true pose
        fn = ca.Function("mujoco_controller", [meas, noise, ref, E, Z, ph, k, dist],
                         [rho, tau_c, E_next, Z_next, eta, mu, dmu, s])
        self.function = codegen.compile_library([fn], "rprs_mujoco_controller")[0] if compiled else fn


def simulate_mujoco(path, controller: str = "pc", geom: Geometry | None = None, *, duration=None,
                    estimate_scale: float = 0.9, payload: float = 0.0, friction=None, disturbances=None,
                    seed: int = 0, gains=None, rho_limit: float = 1e5):
    """The closed loop with MuJoCo as the plant; returns a SimulationResult like simulate().

    MuJoCo steps once (RK4, Ts) between control updates, with the joint efforts held.
    Friction acts at the actuated joints as efforts. The run stops, with a message naming
    the time and the cause, where the forward singularity is crossed (s changes sign),
    where |rho| passes rho_limit, or where the mechanism stops being physical.
    Its info adds max_constraint_violation_m.
    """
    import time

    import mujoco

    from dynamics.params import DESIGNS, Friction

    from .simulate import Disturbances, Gains, GuardStop, SimulationResult, guard

    geom = DESIGNS["paper-W3"] if geom is None else geom
    friction = Friction() if friction is None else friction
    disturbances = Disturbances() if disturbances is None else disturbances
    gains = Gains() if gains is None else gains
    Ts = 1e-3
    ctl = _controller(geom)
    truth = TABLE2.with_payload(payload)
    model, data = load(geom, truth, Ts)
    duration = path.duration if duration is None else duration
    n = int(round(duration / Ts))
    t = np.arange(n) * Ts
    mu_r, dmu_r, ddmu_r = path(t)
    ref = np.ascontiguousarray(np.concatenate([mu_r, dmu_r, ddmu_r], axis=1))
    n_mu, n_dmu, dist = disturbances.draw(seed, n, Ts)
    noise = np.ascontiguousarray(np.concatenate([n_mu, n_dmu], axis=1))
    dist = np.ascontiguousarray(dist)
    set_pose(model, data, geom, mu_r[0])  # at rest at mu_r(0)
    act = [model.jnt_dofadr[model.joint(f"{j}{k}").id] for j in ("theta", "d") for k in range(3)]
    body = model.body("platform").id
    free = model.jnt_dofadr[model.joint("platform").id]
    b = np.r_[[friction.b_rot] * 3, [friction.b_pris] * 3]
    fc = np.r_[[friction.fc_rot] * 3, [friction.fc_pris] * 3]
    ph = np.ascontiguousarray(TABLE2.scaled(estimate_scale).vector())
    gv = np.ascontiguousarray(gains.vector(controller))
    # Bound once: each step copies into these buffers in place and triggers the compiled call.
    ins = [np.zeros(13), np.zeros(12), np.zeros(18), np.zeros(6), np.zeros(6), ph, gv, np.zeros(6)]
    meas, nz, rf, Ein, Zin, _, _, ds = ins
    outs = [np.zeros(6) for _ in range(7)] + [np.zeros(1)]
    buf, trigger = ctl.function.buffer()
    for i_, v in enumerate(ins):
        buf.set_arg(i_, memoryview(v))
    for i_, v in enumerate(outs):
        buf.set_res(i_, memoryview(v))
    MU, DMU, TAU, ETA, RHO = (np.empty((n, 6)) for _ in range(5))
    S = np.empty(n)
    viol, stop, s0 = 0.0, None, None
    start = time.perf_counter()
    for k in range(n):
        meas[:3], meas[3:7] = data.xpos[body], data.xquat[body]
        meas[7:10], meas[10:13] = data.qvel[free:free + 3], data.qvel[free + 3:free + 6]
        nz[:], rf[:], ds[:] = noise[k], ref[k], dist[k]
        trigger()
        rho, tau_c, E_next, Z_next, eta, mu, dmu, s_k = outs
        MU[k], DMU[k], TAU[k], ETA[k], RHO[k], S[k] = mu, dmu, tau_c, eta, rho, s_k[0]
        Ein[:], Zin[:] = E_next, Z_next
        if data.nefc:
            viol = max(viol, float(np.abs(data.efc_pos[:data.nefc]).max()))
        s = S[k]
        s0 = s if s0 is None else s0
        if s * s0 < 0 or k % 10 == 0 or np.abs(rho).max() > rho_limit:
            hit = guard(mu[None], geom)
            cause = None
            if hit is not None:
                cause = (hit[1], hit[2], hit[3])
            elif s * s0 < 0:
                cause = (0, f"forward singularity crossed: s(mu) changed sign (s = {s:.3g}); the joint "
                            "efforts cannot hold the platform here", s)
            elif np.abs(rho).max() > rho_limit or not np.all(np.isfinite(rho)):
                j = int(np.argmax(np.abs(rho)))
                joint = ("theta", "d")[j // 3] + str(j % 3 + 1)
                cause = (j % 3 + 1, f"joint effort |rho_{joint}| above {rho_limit:g}: the forward singularity "
                         f"is near (s = {s:.3g}); no joint effort can hold the platform there",
                         float(np.abs(rho).max()))
            if cause is not None:
                stop = GuardStop(float(t[k]), *cause)
                MU, DMU, TAU, ETA, RHO, S, t, mu_r = (a[:k] for a in (MU, DMU, TAU, ETA, RHO, S, t, mu_r))
                break
        qd = data.qvel[act]
        data.ctrl[:] = rho
        data.qfrc_applied[act] = -(b * qd + fc * np.tanh(qd / friction.v_s))
        mujoco.mj_step(model, data)
    seconds = time.perf_counter() - start
    return SimulationResult(t, mu_r, MU, DMU, TAU, ETA, RHO, S, controller, getattr(path, "name", "path"), geom,
                            stop, seconds, {"plant": "mujoco", "max_constraint_violation_m": viol,
                                            "estimate_scale": estimate_scale, "payload": payload, "seed": seed})


_CONTROLLERS: dict = {}


def _controller(geom: Geometry) -> MujocoController:
    if geom not in _CONTROLLERS:
        _CONTROLLERS[geom] = MujocoController(geom)
    return _CONTROLLERS[geom]
