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
from rprs.dynamics.pose import casadi_ops, rotation, rotation_sx
from rprs.dynamics.robot import Joint, Robot, Variable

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
    joints = tuple(Joint(f"theta{i}", "revolute") for i in (1, 2, 3)) + tuple(
        Joint(f"d{i}", "prismatic") for i in (1, 2, 3)
    )
    limit_names = kin.LIMIT_NAMES
    # Violations are compared in these units, so that no one limit swamps the others.
    limit_scale = {"elevation": 1.0, "clearance": 0.01, "stroke": 0.1, "singularity": 0.1}
    certificate = "exact"
    designs = DESIGNS
    workspaces = WORKSPACES
    formulations = ("lagrange", "newton-euler", "leg-space")
    default_formulation = "leg-space"
    task_variables = ("d_max",)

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

    def fk(self, q, geom, start=None):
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

    def design_text(self, geom) -> str:
        psi = ", ".join(f"{math.degrees(p):g}" for p in geom.psi)
        return (
            f"r = {float(geom.r)!r} m, l = {float(geom.l)!r} m, d_max = {float(geom.d_max)!r} m, "
            f"delta = {float(geom.delta)!r} m, R = {float(geom.slider_radius)!r} m, psi = {psi} deg"
        )


ROBOT = RPRS()

__all__ = ["ROBOT", "RPRS", "Bodies", "SymbolicGeometry", "leg_space", "EQ32"]
