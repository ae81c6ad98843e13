"""The 3-RPRS manipulator of the paper (SPEC sections 1-3) as a ``Robot``.

Its kinematics (``kinematics.leg_kernel``, the one text of its IK; the margins; the closed
forms of its forward kinematics in ``forward_kinematics``) and its parameter sets
(``params``) came first and stay where they are; this module gives them to the generic
layers through the interface, and holds what the generic layers need besides: the bodies
for the Lagrangian, its own leg-space formulation, the exact box margins, the guard.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from rprs.dynamics import kinematics as kin
from rprs.dynamics.params import (
    DESIGNS,
    GEOMETRY_FIELDS,
    INERTIA_FIELDS,
    MAX_LENGTH,
    PSI,
    WORKSPACES,
    Geometry,
    GeometryBatch,
    Inertia,
    ReachLimits,
)
from rprs.dynamics.pose import casadi_ops, omega_body, rotation, rotation_sx
from rprs.dynamics.robot import Joint, Robot, Variable
from rprs.util.runtime import memo

# Eq. 32: 0.04 < r < 0.4, 0.1 < l < 0.8, 0 < d_max < 1 (m).
EQ32 = ((0.04, 0.4), (0.1, 0.8), (0.0, 1.0))


class SymbolicGeometry:
    """The geometry vector geo = [r, l, d_max, delta, R] as CasADi symbols, with Geometry's attributes."""

    def __init__(self, geo, psi=PSI):
        self.geo = geo
        self.r, self.l, self.d_max, self.delta, self.slider_radius = (geo[i] for i in range(len(GEOMETRY_FIELDS)))
        self.psi = tuple(psi)


class Bodies:
    """The ten moving bodies (SPEC section 2) as expressions of mu, for the generic formulations."""

    def __init__(self, geom: SymbolicGeometry, mu, p):
        o = casadi_ops()
        P = dict(zip(INERTIA_FIELDS, ca.vertsplit(p)))
        self.P = P
        parts = ca.vertsplit(mu)
        offsets = kin.joint_point_offsets(parts[3], parts[4], parts[5], geom.r, geom.psi, o)
        self.C = [mu[:3] + ca.vertcat(*c) for c in offsets]
        self.theta, self.d = [], []
        for C in self.C:
            theta, rho, _, w2 = kin.leg_of_point(C[0], C[1], C[2], geom.l * geom.l, geom.delta, o)
            self.theta.append(theta)
            self.d.append(ca.sqrt(w2) + rho)
        self.B = [ca.vertcat(d * ca.cos(t), d * ca.sin(t), 0) for t, d in zip(self.theta, self.d)]
        self.D = [b + ca.vertcat(0, 0, geom.delta) for b in self.B]
        self.mid = [(d + c) / 2 for d, c in zip(self.D, self.C)]
        self.u = [(c - d) / geom.l for d, c in zip(self.D, self.C)]
        self.R = rotation_sx(mu[3], mu[4], mu[5])
        self.m_platform = P["m_p"] + P["payload"]
        self.I_platform = ca.diag(ca.vertcat(P["I_px"], P["I_py"], P["I_pz"]))
        # The circular slider and the linear slider both turn with theta about the base axis.
        self.I_theta = P["m_a"] * geom.slider_radius**2 + P["I_a"] + P["I_b"]
        self.position = mu[:3]

    def particles(self):
        """(mass, point) pairs whose 1/2 m |x_dot|^2 sum to every energy term but the platform's rotation."""
        P = self.P
        out = [(self.I_theta, t) for t in self.theta]
        out += [(P["m_b"], b) for b in self.B]
        out += [(P["m_l"], m) for m in self.mid]
        out += [(P["I_l"], u) for u in self.u]  # 1/2 I_l |u_dot|^2: a slender rod's rotation
        out.append((self.m_platform, self.position))
        return out

    def rotations(self):
        return [(self.R, self.I_platform)]

    def weights(self):
        """(mass, point) pairs that gravity acts on: the links' midpoints and the platform."""
        return [(self.P["m_l"], m) for m in self.mid] + [(self.m_platform, self.position)]


def leg_space(geom: SymbolicGeometry, mu, dmu, p):
    """Projected through the spherical joints: each leg is a 3-DOF system in its joint point C_i.

    A leg's three bodies depend on mu only through C_i, so its inertia M_i(C) (3 x 3), bias
    b_i(C, C_dot) and weight come from derivatives in 3 coordinates, not 6. With
    C_i = P + R c_i and G_i = dC_i/dmu: M = sum G_i^T M_i G_i + platform, and the bias is
    sum G_i^T (M_i G_dot_i mu_dot + b_i) + the platform's.
    """
    from rprs.dynamics.params import G
    from rprs.dynamics.pose import omega_body

    o = casadi_ops()
    P = dict(zip(INERTIA_FIELDS, ca.vertsplit(p)))
    c, cd = ca.SX.sym("C", 3), ca.SX.sym("C_dot", 3)
    I_theta = P["m_a"] * geom.slider_radius**2 + P["I_a"] + P["I_b"]
    M = ca.SX.zeros(6, 6)
    bias = ca.SX.zeros(6)
    g = ca.SX.zeros(6)
    # A leg in its own coordinates C (eqs. 4-7 in terms of C); the same for all three.
    theta, rho, _, w2 = kin.leg_of_point(c[0], c[1], c[2], geom.l * geom.l, geom.delta, o)
    d = ca.sqrt(w2) + rho
    B = ca.vertcat(d * c[0] / rho, d * c[1] / rho, 0)
    D = B + ca.vertcat(0, 0, geom.delta)
    Mleg, bleg = ca.SX.zeros(3, 3), ca.SX.zeros(3)
    for m, x in [(I_theta, theta), (P["m_b"], B), (P["m_l"], (D + c) / 2), (P["I_l"], (c - D) / geom.l)]:
        Jx = ca.jacobian(x, c)
        Mleg += m * (Jx.T @ Jx)
        bleg += m * (Jx.T @ ca.jtimes(Jx @ cd, c, cd))
    leg = ca.Function("leg", [c, cd, p, geom.geo], [Mleg, bleg])
    parts = ca.vertsplit(mu)
    for off in kin.joint_point_offsets(parts[3], parts[4], parts[5], geom.r, geom.psi, o):
        Ci = mu[:3] + ca.vertcat(*off)
        Gi = ca.jacobian(Ci, mu)
        Gdot_dmu = ca.jtimes(Gi @ dmu, mu, dmu)
        Mi, bi = leg(Ci, Gi @ dmu, p, geom.geo)
        M += Gi.T @ Mi @ Gi
        bias += Gi.T @ (Mi @ Gdot_dmu + bi)
        g += Gi.T @ ca.vertcat(0, 0, P["m_l"] * G / 2)  # the link's midpoint rises at half C_z's rate
    m_p = P["m_p"] + P["payload"]
    M[:3, :3] += m_p * ca.SX.eye(3)
    g[2] += m_p * G
    R = rotation_sx(mu[3], mu[4], mu[5])
    w = omega_body(R, mu, dmu)
    Jw = ca.jacobian(w, dmu)
    I = ca.diag(ca.vertcat(P["I_px"], P["I_py"], P["I_pz"]))
    M += Jw.T @ I @ Jw
    bias += Jw.T @ (I @ ca.jtimes(Jw @ dmu, mu, dmu) + ca.cross(w, I @ w))
    return M, g, bias


AXIAL = 1e-9  # kg m^2: a slender link's axial inertia in the MuJoCo model, which MuJoCo needs positive


def _f(x) -> str:
    """A number for MJCF: the shortest text that reads back as the same double."""
    return repr(float(x))


@memo
def _rates_function(layout):
    """Phi(mu, geo) as a CasADi Function, once per layout: mu_dot -> MuJoCo's qvel in its dof order (15 x 6)."""
    mu, dmu = ca.SX.sym("mu", 6), ca.SX.sym("dmu", 6)
    geo = ca.SX.sym("geo", len(GEOMETRY_FIELDS))
    sgeom = SymbolicGeometry(geo, layout)
    parts = ca.vertsplit(mu)
    q = ROBOT.ik_sx(mu, sgeom)  # theta1-3, d1-3
    offsets = kin.joint_point_offsets(parts[3], parts[4], parts[5], sgeom.r, sgeom.psi, casadi_ops())
    phis = [ca.asin((mu[2] + off[2] - sgeom.delta) / sgeom.l) for off in offsets]
    coords = ca.vertcat(*[c for k in range(3) for c in (q[k], q[3 + k], phis[k])])  # the tree's order
    w_body = omega_body(rotation_sx(mu[3], mu[4], mu[5]), mu, dmu)
    rates = ca.vertcat(ca.jtimes(coords, mu, dmu), dmu[:3], w_body)  # the free joint: v world, w body
    return ca.Function("rprs_mujoco_rates", [mu, geo], [ca.jacobian(rates, dmu)], ["mu", "geo"], ["Phi"])


class RPRS(Robot):
    """The spatial 3-RPRS of the paper: three legs, each a rotary and a prismatic joint at the base."""

    name = "rprs"
    title = "3-RPRS"
    geometry = Geometry
    batch = GeometryBatch
    inertia = Inertia
    limits = ReachLimits
    variables = (
        Variable("r", *EQ32[0], doc="platform radius"),
        Variable("l", *EQ32[1], doc="link length"),
        Variable("d_max", *EQ32[2], doc="stroke of the prismatic joints"),
    )
    joints = tuple(Joint(f"theta{i}", "revolute", f"th{i}") for i in (1, 2, 3)) + tuple(
        Joint(f"d{i}", "prismatic") for i in (1, 2, 3)
    )
    limit_names = kin.LIMIT_NAMES
    margin_keys = {
        k: (limit, None if k == "singularity" else ((1,), (2,), (3,))) for k, limit in kin.MARGIN_KEYS.items()
    }
    limit_units = {"elevation": "rad", "clearance": "m", "stroke": "m", "singularity": ""}
    default_design = "paper-W3"
    bounds_source = "eq. 32"
    fk_modes = True
    # Violations are compared in these units, so that no one limit swamps the others.
    limit_scale = {"elevation": 1.0, "clearance": 0.01, "stroke": 0.1, "singularity": 0.1}
    certificate = "exact"
    designs = DESIGNS
    workspaces = WORKSPACES
    formulations = ("lagrange", "newton-euler", "leg-space")
    default_formulation = "leg-space"
    task_variables = ("d_max",)

    @property
    def library_prefix(self) -> str:
        return "rprs"  # the names its cached libraries have always had ("rprs_model_leg_space")

    def batch_of_x(self, X, like=None) -> GeometryBatch:
        like = like if like is not None else Geometry(0.1, 0.3, 0.5)
        return GeometryBatch.from_x(X, like.delta, like.psi)

    # kinematics: the 3-RPRS's own modules
    def ik(self, mu, geom, limits=None, check: bool = False):
        return kin.ik(mu, geom, limits, check)

    def require_defined(self, mu, geom, what: str = "the model") -> None:
        kin.require_defined(mu, geom, what)

    def jacobian(self, mu, geom):
        return kin.jacobian(mu, geom)

    def singularity_measure(self, mu, geom):
        return kin.singularity_measure(mu, geom)

    def margins(self, mu, geom, limits=None, singularity: bool = True):
        return kin.margins(mu, geom, limits or ReachLimits(), singularity)

    def worst_margin(self, m):
        return kin.worst_margin(m)

    def per_leg_worst(self, m):
        return kin.per_leg_worst(m)

    def check_pose(self, mu, geom, limits=None):
        return kin.check_pose(mu, geom, limits or ReachLimits())

    def fk(self, q, geom, start=None, tol: float = 1e-12, max_iter: int = 50):
        """The working-mode pose nearest ``start``, from the closed forms (``fk_closure.fk``); ``tol`` and
        ``max_iter`` are ``Robot.fk``'s Newton's, which the closed forms do not need (they are ignored)."""
        from rprs.dynamics import forward_kinematics as fkm

        return fkm.fk(q, geom, start)

    def home(self, geom) -> np.ndarray:
        """Centred, level, the links at half their reach in height."""
        return np.array([0.0, 0.0, geom.delta + 0.5 * geom.l, 0.0, 0.0, 0.0])

    # certification and sizing
    def exact_box_margins(self, geom, box, angles, limits=None) -> dict:
        """Exact worst elevation, clearance and stroke margins over the box at one orientation.

        At one orientation R, spherical joint i sweeps the box translated by R c_i. Its
        height, its distance to the axis and its stroke then take their extremes at faces,
        edges and corners, so these three limits are exact and cheap.
        """
        limits = limits or ReachLimits()
        angles = np.asarray(angles, dtype=float)
        offsets = geom.attachments @ rotation(angles).T  # R c_i, (3 legs, 3)
        best: dict = {}

        def keep(name, margin, P, leg):
            if name not in best or margin < best[name][0]:
                best[name] = (float(margin), np.concatenate([P, angles]), leg)

        centre = 0.5 * (box.lower + box.upper)
        l = geom.l
        for i, o in enumerate(offsets):
            leg = i + 1
            lo, hi = box.lower + o, box.upper + o  # the box that C_i sweeps
            h_lo, h_hi = lo[2] - geom.delta, hi[2] - geom.delta
            phi_lo = np.arcsin(np.clip(h_lo / l, -1, 1))
            phi_hi = np.arcsin(np.clip(h_hi / l, -1, 1))
            keep("elevation", phi_lo - limits.phi_min, np.r_[centre[:2], box.zmin], leg)
            keep("elevation", limits.phi_max - phi_hi, np.r_[centre[:2], box.zmax], leg)
            # Clearance: the point of C_i's xy-rectangle nearest the axis.
            near = np.clip(0.0, lo[:2], hi[:2])
            rho_min = float(np.hypot(*near))
            keep("clearance", rho_min - limits.rho_min, np.r_[near - o[:2], centre[2]], leg)
            # Stroke d = w(h) + rho separates into an xy part and a z part.
            corners = np.array([[x, y] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
            far = corners[np.argmax(np.hypot(corners[:, 0], corners[:, 1]))]
            rho_max = float(np.hypot(*far))
            h_near = float(np.clip(0.0, h_lo, h_hi))  # the height with the longest reach w
            h_far = h_lo if abs(h_lo) > abs(h_hi) else h_hi

            def w(h):
                return np.sqrt(max(l * l - h * h, 0.0))

            reserve = limits.stroke_reserve
            keep("stroke", rho_min + w(h_far) - reserve, np.r_[near - o[:2], h_far + geom.delta - o[2]], leg)
            keep(
                "stroke",
                geom.d_max - reserve - (rho_max + w(h_near)),
                np.r_[far - o[:2], h_near + geom.delta - o[2]],
                leg,
            )
        return best

    def sized_for_poses(self, X, poses, limits=None) -> np.ndarray:
        """d_max of each design row [r, l, d_max]: the largest stroke over the poses plus the reserve."""
        limits = limits or ReachLimits()
        X = np.array(X, dtype=float, ndmin=2)
        probe = X.copy()
        probe[:, 2] = MAX_LENGTH
        m = kin.margins(np.atleast_2d(poses), self.batch_of_x(probe), limits, singularity=False)
        d = MAX_LENGTH - limits.stroke_reserve - m["stroke_max"]  # (pop, npts, 3)
        X[:, 2] = d.reshape(len(X), -1).max(axis=1) + limits.stroke_reserve
        return X

    # dynamics
    def symbolic_geometry(self, geo, layout):
        return SymbolicGeometry(geo, layout)

    def ik_sx(self, mu, sgeom):
        theta, rho, _, w2, _, _ = kin.leg_kernel(
            ca.vertsplit(mu), sgeom.r, sgeom.l, sgeom.delta, sgeom.psi, casadi_ops(), jac=False
        )
        return ca.vertcat(*theta, *[ca.sqrt(w) + r for r, w in zip(rho, w2)])

    def bodies(self, sgeom, mu, p):
        return Bodies(sgeom, mu, p)

    def formulation(self, name, sgeom, mu, dmu, p):
        if name != "leg-space":
            raise ValueError(f"the 3-RPRS has no formulation {name!r}")
        return leg_space(sgeom, mu, dmu, p)

    # simulation
    def guard(self, mu, geom):
        """The IK undefined, a joint on the axis, or a stroke end stop hit, first in time."""
        sol = kin.ik(mu, geom)
        checks = (
            (~sol.defined & (sol.rho > 1e-9), np.abs(sol.h), "IK undefined: |C_z - delta| >= l"),
            (sol.rho <= 1e-9, sol.rho, "spherical joint on the axis: rho = 0"),
            (sol.d < 0, sol.d, "stroke end stop: d < 0"),
            (sol.d > geom.d_max, sol.d, f"stroke end stop: d > d_max = {geom.d_max:g} m"),
        )
        first = None
        for bad, value, cause in checks:
            where = np.argwhere(bad)
            if len(where):
                k, leg = where[0]
                if first is None or k < first[0]:
                    first = (int(k), int(leg) + 1, cause, float(value[k, leg]))
        return first

    # MuJoCo: the same robot as a closed chain, an independent plant (rprs.control.mujoco_plant)
    def mjcf(
        self,
        geom,
        inertia=None,
        timestep: float = 1e-3,
        axial: float = AXIAL,
        platform_inertia=None,
        comment: str = "",
        **options,
    ) -> str:
        """MJCF text of a design, laid out and assembled at ``home(geom)``.

        Each leg is a tree: a hinge ``theta{i}`` about z carries the circular slider (body
        ``arm{i-1}``), a slide ``d{i}`` the linear slider (``slider{i-1}``), and a hinge ``phi{i}``
        about the arm's tangential axis the link (``link{i-1}``), i = 1..3; the actuated joints are
        named as ``joints``, one motor on each in that order. The platform is a free body
        "platform"; each spherical joint is an equality ``connect`` between the site ``tip{i-1}`` at
        the link's end and the platform's site ``joint{i-1}``. Every joint's ``ref`` is its value at
        the home pose, so the default configuration closes the chain. Geoms are for looks only (no
        contacts; every body's inertia is given explicitly).

        Parameters
        ----------
        geom : params.Geometry
        inertia : params.Inertia, optional
            The bodies (Table 2 by default).
        timestep : float
            MuJoCo's step, s (RK4 integrator).
        axial : float
            The links' inertia about their own axis, kg m^2 (a slender rod has none; MuJoCo needs it positive).
        platform_inertia : 3 floats, optional
            The platform's diagonal inertia written into the file, kg m^2; by default the design's own
            where MuJoCo's compiler accepts it (``inertia.valid_platform_inertia``). The
            co-simulation writes the exact one into the compiled model (``mujoco_plant.load``).
        comment : str
            Text put right after the opening ``<mujoco>`` tag (an XML comment).
        **options
            None other: ``Robot.mjcf`` takes any robot's options, and this robot has only those above
            (any other is a TypeError, as for an unknown keyword).

        Notes
        -----
        Bodies a and b only ever turn about the base z axis, so their x and y inertias never
        enter the dynamics: they are set to I/2 to satisfy MuJoCo's triangle check.
        """
        if options:
            raise TypeError(f"mjcf() got an unexpected keyword argument {next(iter(options))!r}")
        i = Inertia() if inertia is None else inertia
        R, l = geom.slider_radius, geom.l
        sol = kin.ik(self.home(geom), geom)
        legs = []
        for k, psi in enumerate(geom.psi):
            n = k + 1
            d0, phi0 = float(sol.d[k]), float(sol.phi[k])
            legs.append(f"""
    <body name="arm{k}" pos="0 0 0" euler="0 0 {_f(psi)}">
      <joint name="theta{n}" type="hinge" axis="0 0 1"/>
      <inertial pos="{_f(R)} 0 0" mass="{_f(i.m_a)}" diaginertia="{_f(i.I_a / 2)} {_f(i.I_a / 2)} {_f(i.I_a)}"/>
      <geom class="look" type="capsule" fromto="0 0 0 {_f(R)} 0 0" size="0.006" rgba="0.5 0.5 0.55 1"/>
      <geom class="look" type="box" pos="{_f(R)} 0 0" size="0.02 0.03 0.012" rgba="0.3 0.3 0.35 1"/>
      <body name="slider{k}" pos="{_f(d0)} 0 0">
        <joint name="d{n}" type="slide" axis="1 0 0" ref="{_f(d0)}"/>
        <inertial pos="0 0 0" mass="{_f(i.m_b)}" diaginertia="{_f(i.I_b / 2)} {_f(i.I_b / 2)} {_f(i.I_b)}"/>
        <geom class="look" type="box" size="0.025 0.018 0.012" rgba="0.85 0.45 0.1 1"/>
        <body name="link{k}" pos="0 0 {_f(geom.delta)}" euler="0 {_f(phi0)} 0">
          <joint name="phi{n}" type="hinge" axis="0 1 0" ref="{_f(phi0)}"/>
          <inertial pos="{_f(-l / 2)} 0 0" mass="{_f(i.m_l)}" diaginertia="{_f(axial)} {_f(i.I_l)} {_f(i.I_l)}"/>
          <site name="tip{k}" pos="{_f(-l)} 0 0"/>
          <geom class="look" type="capsule" fromto="0 0 0 {_f(-l)} 0 0" size="0.007" rgba="0.2 0.45 0.8 1"/>
        </body>
      </body>
    </body>""")
        sites = "".join(
            f'\n      <site name="joint{k}" pos="{_f(c[0])} {_f(c[1])} {_f(c[2])}"/>'
            for k, c in enumerate(geom.attachments)
        )
        connects = "".join(
            f'\n    <connect site1="tip{k}" site2="joint{k}" solref="0.002 1" solimp="0.9999 0.9999 0.001"/>'
            for k in range(3)
        )
        motors = "".join(f'\n    <motor joint="{j.name}"/>' for j in self.joints)
        m_p = i.m_p + i.payload
        Ip = " ".join(_f(v) for v in (i.valid_platform_inertia if platform_inertia is None else platform_inertia))
        z0 = self.home(geom)[2]
        return f"""<mujoco model="3-RPRS">{comment}
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{_f(timestep)}" integrator="RK4" gravity="0 0 -9.81"/>
  <default>
    <default class="look"><geom contype="0" conaffinity="0" group="1"/></default>
  </default>
  <visual><global offwidth="960" offheight="720"/></visual>
  <worldbody>
    <light pos="0 -1 2" dir="0 0.5 -1" diffuse="0.9 0.9 0.9"/>
    <camera name="view" pos="0.9 -0.9 0.42" xyaxes="0.707 0.707 0 -0.148 0.148 0.978"/>
    <geom class="look" type="cylinder" pos="0 0 -0.015" size="{_f(R * 1.05)} 0.005" rgba="0.75 0.75 0.78 1"/>
    <geom class="look" type="cylinder" pos="0 0 0" size="0.02 0.02" rgba="0.3 0.3 0.3 1"/>{"".join(legs)}
    <body name="platform" pos="0 0 {_f(z0)}">
      <freejoint name="platform"/>
      <inertial pos="0 0 0" mass="{_f(m_p)}" diaginertia="{Ip}"/>{sites}
      <geom class="look" type="cylinder" size="{_f(geom.r * 1.15)} 0.005" rgba="0.8 0.8 0.2 1"/>
    </body>
  </worldbody>
  <equality>{connects}
  </equality>
  <actuator>{motors}
  </actuator>
</mujoco>
"""

    def mjcf_notes(self, geom, inertia) -> list[str]:
        """What the MJCF file of a design changes from the model, one line each (for its comment)."""
        return [
            f"- the links' axial inertia is {AXIAL:g} kg m^2 (a slender rod has none; MuJoCo needs it positive);",
            "- bodies a and b turn only about z, so their unused x and y inertias are I/2 (MuJoCo's check);",
        ]

    def set_pose(self, model, data, geom, mu, dmu=None) -> None:
        """Assemble the closed chain at the pose mu (m, rad) with rates dmu (m/s, rad/s; at rest if None).

        qpos from the IK (theta_i less psi_i, since each arm's frame is turned by psi_i; d_i; phi_i;
        the platform's position and quaternion), qvel from ``mujoco_rates(geom, mu) @ dmu``; then
        ``mj_forward``.
        """
        import mujoco

        mu = np.asarray(mu, dtype=float)
        sol = kin.ik(mu, geom)
        for k in range(3):
            n = k + 1
            data.qpos[model.joint(f"theta{n}").qposadr[0]] = sol.theta[k] - geom.psi[k]
            data.qpos[model.joint(f"d{n}").qposadr[0]] = sol.d[k]
            data.qpos[model.joint(f"phi{n}").qposadr[0]] = sol.phi[k]
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, rotation(mu[3:]).ravel())
        a = model.joint("platform").qposadr[0]
        data.qpos[a : a + 3] = mu[:3]
        data.qpos[a + 3 : a + 7] = quat
        data.qvel[:] = 0 if dmu is None else self.mujoco_rates(geom, mu) @ np.asarray(dmu, dtype=float)
        mujoco.mj_forward(model, data)

    def mujoco_rates(self, geom, mu) -> np.ndarray:
        """Phi(mu) (15 x 6): mu_dot -> MuJoCo's qvel, in its dof order.

        The order is theta1, d1, phi1, theta2, d2, phi2, theta3, d3, phi3 (rad/s, m/s), then the
        free joint's linear velocity in the world frame (m/s) and angular velocity in the
        platform's frame (rad/s).
        """
        return np.array(_rates_function(tuple(geom.layout))(np.asarray(mu, dtype=float), geom.vector()))

    def design_text(self, geom) -> str:
        psi = ", ".join(f"{math.degrees(p):g}" for p in geom.psi)
        return (
            f"r = {float(geom.r)!r} m, l = {float(geom.l)!r} m, d_max = {float(geom.d_max)!r} m, "
            f"delta = {float(geom.delta)!r} m, R = {float(geom.slider_radius)!r} m, psi = {psi} deg"
        )


ROBOT = RPRS()

__all__ = ["ROBOT", "RPRS", "Bodies", "SymbolicGeometry", "leg_space", "EQ32", "AXIAL"]
