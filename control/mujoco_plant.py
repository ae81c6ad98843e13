"""The same robot in MuJoCo, generated from the parameter dataclasses (issue: virtual prototype).

Each leg is a tree: a hinge about z carries the circular slider (body a), a slide
carries the linear slider (body b), and a hinge about the arm's tangential axis
carries the link. The platform is a free body; each spherical joint is an equality
``connect`` between a site at the link's end and a site on the platform.

Work in progress: the model, its consistent initialisation from a pose, and the
closed-chain map Phi (mu_dot -> the 15 joint rates) used to compare MuJoCo's
mass matrix and gravity with ours. The co-simulation is not here yet.
"""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np

from dynamics.kinematics import ik, ik_expr, leg_coordinates, rotation, rotation_entries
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
      <body name="slider{k}" pos="0 0 0">
        <joint name="d{k}" type="slide" axis="1 0 0"/>
        <inertial pos="0 0 0" mass="{i.m_b}" diaginertia="{i.I_b / 2} {i.I_b / 2} {i.I_b}"/>
        <body name="link{k}" pos="0 0 {geom.delta}">
          <joint name="phi{k}" type="hinge" axis="0 1 0"/>
          <inertial pos="{-l / 2} 0 0" mass="{i.m_l}" diaginertia="{axial} {i.I_l} {i.I_l}"/>
          <site name="tip{k}" pos="{-l} 0 0"/>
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
  <worldbody>{"".join(legs)}
    <body name="platform" pos="0 0 {0.5 * l}">
      <freejoint name="platform"/>
      <inertial pos="0 0 0" mass="{m_p}" diaginertia="1 1 1"/>{sites}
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
        Rm = ca.SX(3, 3)
        for a, row in enumerate(rotation_entries(mu[3], mu[4], mu[5])):
            for b, e in enumerate(row):
                Rm[a, b] = e
        W = Rm.T @ ca.jtimes(Rm, mu, dmu)
        w_body = ca.vertcat(W[2, 1], W[0, 2], W[1, 0])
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
