"""The 6-UPS's bodies for the dynamics, and its MuJoCo model (SPEC section 10).

``ups.Stewart`` delegates its dynamics methods here:

- ``symbolic_geometry`` and ``ik_sx``: the design vector geo = [R_b, R_p, L_min, stroke] (m) as
  CasADi symbols, and q = [L_1 .. L_6] from ``ups.leg_kernel`` (the one text of the IK);
- ``bodies``: every energy term as a "particle" (mass, point) plus the platform's rotation,
  which the generic Lagrangian builder of ``rprs.dynamics.equations`` turns into M, C and g;
- ``mjcf``, ``load``, ``set_pose``, ``mujoco_rates``, ``task_space_terms``: the same robot as a
  closed chain in MuJoCo, an independent plant and an independent check of M and g.

The model (SPEC section 10): each leg is a cylinder on A_i (mass m_c, centre of mass e_c from
A_i along u_i) and a rod on B_i (m_r, centre of mass e_r from B_i along -u_i); both turn with
u_i and do not spin about it, so each has kinetic energy 1/2 m |p_c_dot|^2 + 1/2 I_perp |u_dot|^2.
The platform has mass m_p + payload at P and inertia diag(I_px, I_py, I_pz) in its own frame.
The leg bodies keep their masses and offsets whatever the size of the design: a simplification
of the model (a longer leg is not heavier).

In MuJoCo each leg is a tree: the cylinder on a universal joint at A_i (two hinges, ``U{i}x``
then ``U{i}y``), the rod on a slide ``L{i}`` along the cylinder's axis (the actuated joint,
its position the leg length L_i itself), and the platform a free body named "platform". Each
spherical joint is an equality ``connect`` between the site ``tip{i}`` at the rod's end and the
platform's site ``B{i}``. The tree is laid out at ``ups.ROBOT.home(geom)`` with every joint's
``ref`` there, so the model's default configuration is assembled.

The universal joint's angles (rad) are those of u_i = Rx(theta_x) Ry(theta_y) e_z (in the base
frame): theta_y = asin(u_x), theta_x = atan2(-u_y, u_z); the first hinge is fixed to the base
(along e_x), the second turns with it. They are singular only for a horizontal leg along x,
far outside the universal joint's 45 deg limit.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from rprs.runtime import memo, warn_once

from ..params import G
from ..pose import MATH, casadi_ops, omega_body, rotation, rotation_sx
from . import ups

AXIAL = 1e-9  # kg m^2: a leg part's axial inertia, which MuJoCo needs positive (the model has none)
N_LEGS = ups.N_LEGS


def dof_names() -> list[str]:
    """MuJoCo's joints in its own dof order (the order ``mjcf`` writes them), the free joint last."""
    return [n for i in range(1, N_LEGS + 1) for n in (f"U{i}x", f"U{i}y", f"L{i}")]


# ----------------------------------------------------------------------------- the CasADi model's inputs


class SymbolicStewart:
    """A ``StewartGeometry``'s attributes as CasADi expressions of the design vector.

    Parameters
    ----------
    geo : casadi.SX, (4,)
        [R_b, R_p, L_min, stroke] (m), ordered as ``StewartGeometry.FIELDS``.
    layout : (float, float)
        (beta_b, beta_p) (rad), the structural part of the design that is not in ``geo``.

    Attributes
    ----------
    R_b, R_p, L_min, stroke : casadi.SX
        The entries of ``geo`` (m).
    beta_b, beta_p : float
        The layout (rad).
    base_joints, platform_joints : list of 3-tuples
        A_i in the base frame and B_i^P in the platform frame (m), expressions of R_b and R_p.
    """

    def __init__(self, geo, layout):
        self.geo = geo
        self.R_b, self.R_p, self.L_min, self.stroke = (geo[i] for i in range(len(ups.GEOMETRY_FIELDS)))
        self.beta_b, self.beta_p = (float(b) for b in layout)
        self.layout = (self.beta_b, self.beta_p)
        a, b = ups.base_angles(self.beta_b), ups.platform_angles(self.beta_p)
        self.base_joints = [(self.R_b * math.cos(t), self.R_b * math.sin(t), 0.0 * self.R_b) for t in a]
        self.platform_joints = [(self.R_p * math.cos(t), self.R_p * math.sin(t), 0.0 * self.R_p) for t in b]


def symbolic_geometry(geo, layout) -> SymbolicStewart:
    """The geometry vector geo (CasADi, [R_b, R_p, L_min, stroke] in m) with the layout (beta_b, beta_p) in rad."""
    return SymbolicStewart(geo, layout)


def _legs_sx(mu, sgeom, jac: bool = False):
    """``ups.leg_kernel`` on CasADi symbols: B_i, ell_i, L_i, u_i as SX columns (and J rows)."""
    import casadi as ca

    k = ups.leg_kernel(mu, sgeom.R_b, sgeom.R_p, sgeom.beta_b, sgeom.beta_p, casadi_ops(), jac)
    return SimpleNamespace(
        B=[ca.vertcat(*b) for b in k.B],
        ell=[ca.vertcat(*e) for e in k.ell],
        L=list(k.L),
        u=[ca.vertcat(*u) for u in k.u],
        J=k.J,
    )


def ik_sx(mu, sgeom):
    """q = [L_1 .. L_6] (m) as a CasADi column (6,), of the pose mu (SX (6,)) and a ``symbolic_geometry``."""
    import casadi as ca

    return ca.vertcat(*_legs_sx(mu, sgeom).L)


class StewartBodies:
    """The moving bodies of the 6-UPS as CasADi expressions of the pose mu (SPEC section 10).

    Parameters
    ----------
    sgeom : SymbolicStewart
    mu : casadi.SX, (6,)
        The pose [Px, Py, Pz, alpha, beta, gamma] (m, rad).
    p : casadi.SX, (11,)
        Masses (kg), inertias (kg m^2) and offsets (m), ordered as ``StewartInertia.FIELDS``.

    Attributes
    ----------
    q : casadi.SX, (6,)
        The leg lengths (m).
    B, u : lists of casadi.SX (3,)
        Each leg's spherical joint in the world (m) and unit vector from A_i to B_i.
    A : list of casadi.SX (3,)
        Each leg's universal joint in the world (m).
    R : casadi.SX, (3, 3)
        The platform's rotation, eq. 2.
    """

    def __init__(self, sgeom: SymbolicStewart, mu, p):
        import casadi as ca

        self.P = dict(zip(ups.INERTIA_FIELDS, ca.vertsplit(p)))
        legs = _legs_sx(mu, sgeom)
        self.q = ca.vertcat(*legs.L)
        self.B, self.u = legs.B, legs.u
        self.A = [ca.vertcat(*a) for a in sgeom.base_joints]
        self.R = rotation_sx(mu[3], mu[4], mu[5])
        self.position = mu[:3]
        P = self.P
        self.m_platform = P["m_p"] + P["payload"]
        self.I_platform = ca.diag(ca.vertcat(P["I_px"], P["I_py"], P["I_pz"]))
        self.cylinders = [a + P["e_c"] * u for a, u in zip(self.A, self.u)]
        self.rods = [b - P["e_r"] * u for b, u in zip(self.B, self.u)]

    def particles(self) -> list:
        """(mass, point) pairs whose 1/2 m |x_dot|^2 sum to every kinetic term but the platform's rotation.

        Per leg: the cylinder's centre of mass (m_c), the rod's (m_r), and the leg's rotation
        1/2 (I_c + I_r) |u_dot|^2 as a "particle" of mass I_c + I_r (kg m^2) at the point u_i;
        then the platform's translation, mass m_p + payload at P.
        """
        P = self.P
        out = []
        for c, r, u in zip(self.cylinders, self.rods, self.u):
            out += [(P["m_c"], c), (P["m_r"], r), (P["I_c"] + P["I_r"], u)]
        out.append((self.m_platform, self.position))
        return out

    def rotations(self) -> list:
        """(R, I) pairs: the platform's rotation (eq. 2) and its inertia diag(I_px, I_py, I_pz) in its frame."""
        return [(self.R, self.I_platform)]

    def weights(self) -> list:
        """(mass, point) pairs that gravity acts on: each leg's cylinder and rod, and the platform."""
        P = self.P
        out = []
        for c, r in zip(self.cylinders, self.rods):
            out += [(P["m_c"], c), (P["m_r"], r)]
        out.append((self.m_platform, self.position))
        return out

    def potential(self):
        """V = G sum m z over ``weights()`` (J)."""
        return G * sum(m * x[2] for m, x in self.weights())


def bodies(sgeom: SymbolicStewart, mu, p) -> StewartBodies:
    """The 6-UPS's bodies (``StewartBodies``) at the pose mu, for the Lagrangian builder."""
    return StewartBodies(sgeom, mu, p)


# ----------------------------------------------------------------------------- MuJoCo


def _f(x) -> str:
    """A number for MJCF: the shortest text that reads back as the same double."""
    return repr(float(x))


def _fs(v) -> str:
    return " ".join(_f(x) for x in v)


def _quat(Rm) -> np.ndarray:
    """The unit quaternion (w, x, y, z) of a rotation matrix (3, 3)."""
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(Rm, dtype=float).ravel())
    return q


def _ujoint_angles(u) -> tuple:
    """(theta_x, theta_y) (rad) of the universal joint for unit vectors u (..., 3): u = Rx(tx) Ry(ty) e_z."""
    u = np.asarray(u, dtype=float)
    return np.arctan2(-u[..., 1], u[..., 2]), np.arcsin(np.clip(u[..., 0], -1.0, 1.0))


def _rx(t) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(t) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _legs_np(geom, mu) -> SimpleNamespace:
    """One pose's IK from ``ups.leg_kernel`` on floats: L (6,), u (6, 3), B (6, 3)."""
    mu = [float(x) for x in np.asarray(mu, dtype=float)]
    k = ups.leg_kernel(mu, geom.R_b, geom.R_p, geom.beta_b, geom.beta_p, MATH, jac=False)
    L = np.array(k.L)
    if not np.all(L > 0):
        raise ValueError(f"pose {mu}: a leg has zero length, the MuJoCo model cannot be assembled there")
    return SimpleNamespace(L=L, u=np.array(k.u), B=np.array(k.B))


def valid_platform_inertia(inertia) -> tuple[float, float, float]:
    """The platform's inertia where MuJoCo's compiler accepts it: each entry at most the sum of the others (kg m^2)."""
    a, b, c = inertia.I_px, inertia.I_py, inertia.I_pz
    return min(a, b + c), min(b, a + c), min(c, a + b)


def mjcf(geom, inertia=None, timestep: float = 1e-3, axial: float = AXIAL, platform_inertia=None) -> str:
    """MJCF text of a 6-UPS design, laid out and assembled at ``ups.ROBOT.home(geom)``.

    Parameters
    ----------
    geom : ups.StewartGeometry
    inertia : ups.StewartInertia, optional
        The bodies (SPEC section 10's by default).
    timestep : float
        MuJoCo's step, s (RK4 integrator).
    axial : float
        The leg parts' inertia about their own axis, kg m^2 (the model has none; MuJoCo needs it positive).
    platform_inertia : 3 floats, optional
        The platform's diagonal inertia written into the file, kg m^2; by default the design's own
        where MuJoCo's compiler accepts it (``valid_platform_inertia``). ``load`` writes the exact one.

    Returns
    -------
    str
        The model: per leg a body "cylinder{i}" on the universal joint "U{i}x", "U{i}y" at A_i and a
        body "rod{i}" on the slide "L{i}" (i = 1..6), the free body "platform", an equality
        ``connect`` per leg between the sites "tip{i}" and "B{i}", and a motor (gear 1) on each
        slide L1..L6 in that order. Gravity 9.81 m/s^2 along -z, no contacts.
    """
    i_ = ups.StewartInertia() if inertia is None else inertia
    mu0 = ups.ROBOT.home(geom)
    legs = _legs_np(geom, mu0)
    tx, ty = _ujoint_angles(legs.u)
    A = geom.base_joints
    out = []
    for k in range(N_LEGS):
        n = k + 1
        txk, tyk, L0 = float(tx[k]), float(ty[k]), float(legs.L[k])
        # The body's frame at the layout is Rx(tx) Ry(ty); the first hinge's axis, fixed to the base
        # along e_x, is Ry(ty)^T e_x in it, and the second turns with the first (MuJoCo applies a
        # body's joints in order, each about the frame the previous ones left).
        q = _quat(_rx(txk) @ _ry(tyk))
        ax = (math.cos(tyk), 0.0, math.sin(tyk))
        out.append(f"""
    <body name="cylinder{n}" pos="{_fs(A[k])}" quat="{_fs(q)}">
      <joint name="U{n}x" type="hinge" axis="{_fs(ax)}" ref="{_f(txk)}"/>
      <joint name="U{n}y" type="hinge" axis="0 1 0" ref="{_f(tyk)}"/>
      <inertial pos="0 0 {_f(i_.e_c)}" mass="{_f(i_.m_c)}" diaginertia="{_f(i_.I_c)} {_f(i_.I_c)} {_f(axial)}"/>
      <geom class="look" type="cylinder" fromto="0 0 0 0 0 {_f(geom.L_min)}" size="0.015" rgba="0.3 0.3 0.35 1"/>
      <body name="rod{n}" pos="0 0 {_f(L0)}">
        <joint name="L{n}" type="slide" axis="0 0 1" ref="{_f(L0)}"/>
        <inertial pos="0 0 {_f(-i_.e_r)}" mass="{_f(i_.m_r)}" diaginertia="{_f(i_.I_r)} {_f(i_.I_r)} {_f(axial)}"/>
        <site name="tip{n}" pos="0 0 0"/>
        <geom class="look" type="capsule" fromto="0 0 0 0 0 {_f(-geom.L_min)}" size="0.008" rgba="0.85 0.45 0.1 1"/>
      </body>
    </body>""")
    sites = "".join(f'\n      <site name="B{k + 1}" pos="{_fs(b)}"/>' for k, b in enumerate(geom.platform_joints))
    connects = "".join(
        f'\n    <connect site1="tip{k}" site2="B{k}" solref="0.002 1" solimp="0.9999 0.9999 0.001"/>'
        for k in range(1, N_LEGS + 1)
    )
    motors = "".join(f'\n    <motor joint="L{k}" gear="1" ctrllimited="false"/>' for k in range(1, N_LEGS + 1))
    Ip = valid_platform_inertia(i_) if platform_inertia is None else tuple(platform_inertia)
    P0, q0 = mu0[:3], _quat(rotation(mu0[3:]))
    return f"""<mujoco model="6-UPS">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{_f(timestep)}" integrator="RK4" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <default>
    <default class="look"><geom contype="0" conaffinity="0" group="1"/></default>
  </default>
  <visual><global offwidth="960" offheight="720"/></visual>
  <worldbody>
    <light pos="0 -1 2" dir="0 0.5 -1" diffuse="0.9 0.9 0.9"/>
    <camera name="view" pos="1.1 -1.1 0.6" xyaxes="0.707 0.707 0 -0.2 0.2 0.96"/>
    <geom class="look" type="cylinder" pos="0 0 -0.005" size="{_f(geom.R_b * 1.15)} 0.005" rgba="0.75 0.75 0.78 1"/>\
{"".join(out)}
    <body name="platform" pos="{_fs(P0)}" quat="{_fs(q0)}">
      <freejoint name="platform"/>
      <inertial pos="0 0 0" mass="{_f(i_.m_p + i_.payload)}" diaginertia="{_fs(Ip)}"/>{sites}
      <geom class="look" type="cylinder" size="{_f(geom.R_p * 1.15)} 0.005" rgba="0.8 0.8 0.2 1"/>
    </body>
  </worldbody>
  <equality>{connects}
  </equality>
  <actuator>{motors}
  </actuator>
</mujoco>
"""


def load(geom, inertia=None, timestep: float = 1e-3, axial: float = AXIAL):
    """Compile ``mjcf`` and write the design's exact platform inertia after MuJoCo's own checks.

    Returns
    -------
    (mujoco.MjModel, mujoco.MjData)
        At the default configuration, assembled at ``ups.ROBOT.home(geom)``.
    """
    import mujoco

    from rprs.control.mujoco_plant import ModelError, compile_mjcf

    i_ = ups.StewartInertia() if inertia is None else inertia
    model = compile_mjcf(mjcf(geom, i_, timestep, axial))
    exact = (i_.I_px, i_.I_py, i_.I_pz)
    if min(exact) < mujoco.mjMINVAL:
        raise ModelError(
            f"MuJoCo cannot load the model of this design: the platform's inertia diag{exact} kg m^2 has an "
            f"entry below MuJoCo's smallest, mjMINVAL = {mujoco.mjMINVAL:g}"
        )
    model.body_inertia[model.body("platform").id] = exact
    data = mujoco.MjData(model)
    mujoco.mj_setConst(model, data)  # quantities derived from the inertias
    mujoco.mj_resetData(model, data)  # mj_setConst leaves qpos at zero (MuJoCo 4): back to qpos0, assembled
    if not i_.is_rigid_body_platform:
        warn_once(
            "mujoco platform inertia", "MuJoCo model: platform inertia written after compilation; no rigid body has it"
        )
    mujoco.mj_forward(model, data)
    return model, data


def set_pose(model, data, geom, mu, dmu=None) -> None:
    """Assemble the closed chain at the pose mu (m, rad) with rates dmu (m/s, rad/s; at rest if None).

    Every joint's qpos comes from the IK (the slides' are the leg lengths, the universal joints'
    the angles of u_i), qvel from ``mujoco_rates(geom, mu) @ dmu``; then ``mj_forward``.
    """
    import mujoco

    mu = np.asarray(mu, dtype=float)
    legs = _legs_np(geom, mu)
    tx, ty = _ujoint_angles(legs.u)
    for k in range(N_LEGS):
        n = k + 1
        data.qpos[model.joint(f"U{n}x").qposadr[0]] = tx[k]
        data.qpos[model.joint(f"U{n}y").qposadr[0]] = ty[k]
        data.qpos[model.joint(f"L{n}").qposadr[0]] = legs.L[k]
    a = model.joint("platform").qposadr[0]
    data.qpos[a : a + 3] = mu[:3]
    data.qpos[a + 3 : a + 7] = _quat(rotation(mu[3:]))
    data.qvel[:] = 0.0 if dmu is None else mujoco_rates(geom, mu) @ np.asarray(dmu, dtype=float)
    mujoco.mj_forward(model, data)


@memo
def _rates_function(layout: tuple[float, float]):
    """Phi(mu, geo) as a CasADi Function, once per layout: mu_dot -> qvel in MuJoCo's dof order (24 x 6)."""
    import casadi as ca

    mu, dmu = ca.SX.sym("mu", 6), ca.SX.sym("dmu", 6)
    geo = ca.SX.sym("geo", len(ups.GEOMETRY_FIELDS))
    sgeom = symbolic_geometry(geo, layout)
    legs = _legs_sx(mu, sgeom)
    coords = []
    for L, u in zip(legs.L, legs.u):
        coords += [ca.atan2(-u[1], u[2]), ca.asin(u[0]), L]  # U{i}x, U{i}y, L{i}: as _ujoint_angles
    coords = ca.vertcat(*coords)
    w_body = omega_body(rotation_sx(mu[3], mu[4], mu[5]), mu, dmu)
    rates = ca.vertcat(ca.jtimes(coords, mu, dmu), dmu[:3], w_body)  # the free joint: v world, w body
    return ca.Function("ups_mujoco_rates", [mu, geo], [ca.jacobian(rates, dmu)], ["mu", "geo"], ["Phi"])


def mujoco_rates(geom, mu) -> np.ndarray:
    """Phi(mu) (24 x 6): mu_dot -> MuJoCo's qvel, in its dof order.

    The order is U1x, U1y, L1, ..., U6x, U6y, L6 (rad/s, m/s), then the free joint's linear
    velocity in the world frame (m/s) and angular velocity in the platform's frame (rad/s).
    """
    return np.array(_rates_function(tuple(geom.layout))(np.asarray(mu, dtype=float), geom.vector()))


def task_space_terms(model, data, geom, mu):
    """MuJoCo's mass matrix and gravity projected to task space at mu: (Phi^T M_q Phi, Phi^T g_q).

    Returns
    -------
    (numpy.ndarray (6, 6), numpy.ndarray (6,))
        In kg, kg m, kg m^2 and N, N m, conjugate to mu.
    """
    import mujoco

    set_pose(model, data, geom, mu)
    names = dof_names()
    order = [int(model.jnt_dofadr[model.joint(n).id]) for n in names]
    free = int(model.jnt_dofadr[model.joint("platform").id])
    order += list(range(free, free + 6))  # the rows of Phi, should MuJoCo's order ever differ
    Mq = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, Mq)
    Phi = mujoco_rates(geom, mu)
    Mq, gq = Mq[np.ix_(order, order)], data.qfrc_bias[order]  # at rest qfrc_bias is gravity alone
    return Phi.T @ Mq @ Phi, Phi.T @ gq


__all__ = [
    "AXIAL",
    "SymbolicStewart",
    "StewartBodies",
    "symbolic_geometry",
    "ik_sx",
    "bodies",
    "mjcf",
    "load",
    "set_pose",
    "mujoco_rates",
    "task_space_terms",
    "valid_platform_inertia",
    "dof_names",
]
