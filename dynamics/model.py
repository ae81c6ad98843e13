"""Task-space dynamics of the 3-RPRS (SPEC sections 2-3), built once in CasADi.

Three formulations, each its own path through the code:

- ``"lagrange"``: T and V summed over the ten bodies; M = d^2T/dmu_dot^2,
  C mu_dot = d(M mu_dot)/dmu mu_dot - dT/dmu, g = dV/dmu.
- ``"newton-euler"``: projected Newton-Euler (Kane). Every energy term is a
  "particle" x(mu) of mass m, so M = sum m J_x^T J_x and the bias is
  sum m J_x^T (J_x_dot mu_dot), plus the platform's rotation,
  J_w^T (I (J_w_dot mu_dot) + w x I w).
- ``"leg-space"`` (the default, the fastest): the same projection taken through the
  spherical joints, each leg a 3-DOF system in its joint point C_i (see ``_leg_space``).

Inputs of the generated functions are

- ``mu`` (6): pose [Px, Py, Pz, alpha, beta, gamma], m and rad;
- ``dmu`` (6): its rate, m/s and rad/s;
- ``tau`` (6): task-space effort, N and N m (conjugate to mu);
- ``p`` (11): masses and inertias ordered as ``params.INERTIA_FIELDS``;
- ``fr`` (5): friction [b_rot, b_pris, fc_rot, fc_pris, v_s].

Geometry is fixed per model, so one compiled library serves every estimate,
payload and friction setting.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from . import codegen
from .kinematics import ik_expr, joint_points, omega_body, rotation_sx
from .params import G, INERTIA_FIELDS, Friction, Geometry, Inertia

FORMULATIONS = ("lagrange", "newton-euler", "leg-space")
DEFAULT_FORMULATION = "leg-space"


def p_len() -> int:
    return len(INERTIA_FIELDS)


def _sym():
    return (
        ca.SX.sym("mu", 6),
        ca.SX.sym("dmu", 6),
        ca.SX.sym("tau", 6),
        ca.SX.sym("p", len(INERTIA_FIELDS)),
        ca.SX.sym("fr", 5),
    )


class _Bodies:
    """Positions of every body point as expressions of mu, shared by the Lagrange and NE formulations."""

    def __init__(self, geom: Geometry, mu, p):
        P = dict(zip(INERTIA_FIELDS, ca.vertsplit(p)))
        self.P = P
        q = ik_expr(ca.vertsplit(mu), geom)
        self.q = ca.vertcat(*q)
        self.theta, self.d = q[:3], q[3:]
        self.C = [ca.vertcat(*c) for c in joint_points(ca.vertsplit(mu), geom)]
        self.B = [ca.vertcat(d * ca.cos(t), d * ca.sin(t), 0) for t, d in zip(self.theta, self.d)]
        self.D = [b + ca.vertcat(0, 0, geom.delta) for b in self.B]
        self.mid = [(d + c) / 2 for d, c in zip(self.D, self.C)]
        self.u = [(c - d) / geom.l for d, c in zip(self.D, self.C)]
        self.R = rotation_sx(mu[3], mu[4], mu[5])
        self.mu_position = mu[:3]
        self.m_platform = P["m_p"] + P["payload"]
        self.I_platform = ca.diag(ca.vertcat(P["I_px"], P["I_py"], P["I_pz"]))
        # The circular slider and the linear slider both turn with theta about the base axis.
        self.I_theta = P["m_a"] * geom.slider_radius**2 + P["I_a"] + P["I_b"]

    def particles(self):
        """(mass, point) pairs whose 1/2 m |x_dot|^2 sum to every energy term but the platform's rotation."""
        P = self.P
        out = [(self.I_theta, t) for t in self.theta]
        out += [(P["m_b"], b) for b in self.B]
        out += [(P["m_l"], m) for m in self.mid]
        out += [(P["I_l"], u) for u in self.u]  # 1/2 I_l |u_dot|^2: a slender rod's rotation
        out.append((self.m_platform, self.mu_position))
        return out

    def weights(self):
        """(mass, point) pairs that gravity acts on: the links' midpoints and the platform."""
        return [(self.P["m_l"], m) for m in self.mid] + [(self.m_platform, self.mu_position)]

    def potential(self):
        return G * sum(m * x[2] for m, x in self.weights())


def _energies(b: _Bodies, mu, dmu):
    """Kinetic and potential energy T(mu, mu_dot), V(mu) of the ten bodies."""
    T = 0
    for m, x in b.particles():
        v = ca.jtimes(x, mu, dmu)
        T += 0.5 * m * ca.dot(v, v)
    w = omega_body(b.R, mu, dmu)
    T += 0.5 * ca.dot(w, b.I_platform @ w)
    return T, b.potential()


def _lagrange(b: _Bodies, mu, dmu):
    T, V = _energies(b, mu, dmu)
    M = ca.hessian(T, dmu)[0]
    g = ca.gradient(V, mu)
    Mdmu = M @ dmu
    Cdmu = ca.jtimes(Mdmu, mu, dmu) - ca.gradient(T, mu)
    return T, V, M, g, Cdmu


def _newton_euler(b: _Bodies, mu, dmu):
    M = ca.SX.zeros(6, 6)
    bias = ca.SX.zeros(6)
    g = ca.SX.zeros(6)
    for m, x in b.particles():
        Jx = ca.jacobian(x, mu)
        M += m * (Jx.T @ Jx)
        bias += m * (Jx.T @ ca.jtimes(Jx @ dmu, mu, dmu))
    for m, x in b.weights():
        g += m * G * ca.jacobian(x[2], mu).T
    w = omega_body(b.R, mu, dmu)
    Jw = ca.jacobian(w, dmu)
    I = b.I_platform
    M += Jw.T @ I @ Jw
    bias += Jw.T @ (I @ ca.jtimes(Jw @ dmu, mu, dmu) + ca.cross(w, I @ w))
    return M, g, bias


def _leg_space(geom: Geometry, mu, dmu, p):
    """Projected through the spherical joints: each leg is a 3-DOF system in its joint point C_i.

    A leg's three bodies depend on mu only through C_i, so its inertia M_i(C) (3 x 3), bias
    b_i(C, C_dot) and weight come from derivatives in 3 coordinates, not 6. With
    C_i = P + R c_i and G_i = dC_i/dmu: M = sum G_i^T M_i G_i + platform, and the bias is
    sum G_i^T (M_i G_dot_i mu_dot + b_i) + the platform's.
    """
    P = dict(zip(INERTIA_FIELDS, ca.vertsplit(p)))
    c, cd = ca.SX.sym("C", 3), ca.SX.sym("C_dot", 3)
    I_theta = P["m_a"] * geom.slider_radius**2 + P["I_a"] + P["I_b"]
    M = ca.SX.zeros(6, 6)
    bias = ca.SX.zeros(6)
    g = ca.SX.zeros(6)
    # A leg in its own coordinates C (eqs. 4-7 in terms of C); the same for all three.
    rho = ca.sqrt(c[0] ** 2 + c[1] ** 2)
    theta = ca.atan2(c[1], c[0])
    h = c[2] - geom.delta
    d = ca.sqrt(geom.l**2 - h * h) + rho
    B = ca.vertcat(d * c[0] / rho, d * c[1] / rho, 0)
    D = B + ca.vertcat(0, 0, geom.delta)
    Mleg, bleg = ca.SX.zeros(3, 3), ca.SX.zeros(3)
    for m, x in [(I_theta, theta), (P["m_b"], B), (P["m_l"], (D + c) / 2), (P["I_l"], (c - D) / geom.l)]:
        Jx = ca.jacobian(x, c)
        Mleg += m * (Jx.T @ Jx)
        bleg += m * (Jx.T @ ca.jtimes(Jx @ cd, c, cd))
    leg = ca.Function("leg", [c, cd, p], [Mleg, bleg])
    R = rotation_sx(mu[3], mu[4], mu[5])
    for cp in geom.attachments:
        Ci = mu[:3] + R @ ca.DM(cp)
        Gi = ca.jacobian(Ci, mu)
        Gdot_dmu = ca.jtimes(Gi @ dmu, mu, dmu)
        Mi, bi = leg(Ci, Gi @ dmu, p)
        M += Gi.T @ Mi @ Gi
        bias += Gi.T @ (Mi @ Gdot_dmu + bi)
        g += Gi.T @ ca.vertcat(0, 0, P["m_l"] * G / 2)  # the link's midpoint rises at half C_z's rate
    m_p = P["m_p"] + P["payload"]
    M[:3, :3] += m_p * ca.SX.eye(3)
    g[2] += m_p * G
    w = omega_body(R, mu, dmu)
    Jw = ca.jacobian(w, dmu)
    I = ca.diag(ca.vertcat(P["I_px"], P["I_py"], P["I_pz"]))
    M += Jw.T @ I @ Jw
    bias += Jw.T @ (I @ ca.jtimes(Jw @ dmu, mu, dmu) + ca.cross(w, I @ w))
    return M, g, bias


@functools.lru_cache(maxsize=None)
def symbolic_functions(geom: Geometry, formulation: str = DEFAULT_FORMULATION) -> dict[str, ca.Function]:
    """Build, once per geometry and formulation, the named SX Functions of the model."""
    if formulation not in FORMULATIONS:
        raise ValueError(f"formulation must be one of {FORMULATIONS}, got {formulation!r}")
    mu, dmu, tau, p, fr = _sym()
    b = _Bodies(geom, mu, p)
    q, J = b.q, ca.jacobian(b.q, mu)
    if formulation == "lagrange":
        T, V, M, g, Cdmu = _lagrange(b, mu, dmu)
    elif formulation == "leg-space":
        M, g, Cdmu = _leg_space(geom, mu, dmu, p)
        T, V = _energies(b, mu, dmu)
    else:
        M, g, Cdmu = _newton_euler(b, mu, dmu)
        T, V = _energies(b, mu, dmu)  # energies are not part of the NE path's dynamics
    M = 0.5 * (M + M.T)  # exact in exact arithmetic; removes rounding asymmetry
    # Christoffel-built C: C_kj = 1/2 sum_i (dM_kj/dmu_i + dM_ki/dmu_j - dM_ij/dmu_k) dmu_i.
    dMdmu = ca.jacobian(M @ dmu, mu)
    Cmat = 0.5 * (ca.jtimes(M, mu, dmu) + dMdmu - dMdmu.T)
    qdot = J @ dmu
    visc = ca.vertcat(fr[0], fr[0], fr[0], fr[1], fr[1], fr[1])
    coul = ca.vertcat(fr[2], fr[2], fr[2], fr[3], fr[3], fr[3])
    f = J.T @ (visc * qdot + coul * ca.tanh(qdot / fr[4]))
    ddmu = ca.solve(M, tau - Cdmu - f - g)
    rho = ca.solve(J.T, tau)
    io = dict(mu=mu, dmu=dmu, tau=tau, p=p, fr=fr)

    def fn(name, ins, outs):
        # Common-subexpression elimination shortens the generated code by about a third.
        exprs = ca.cse(list(outs.values()))
        return ca.Function(name, [io[i] for i in ins], exprs, list(ins), list(outs))

    fns = [
        fn("ik", ["mu"], {"q": q}),
        fn("jacobian", ["mu"], {"J": J}),
        fn("jdot_dmu", ["mu", "dmu"], {"Jdot_dmu": ca.jtimes(qdot, mu, dmu)}),
        fn("energy", ["mu", "dmu", "p"], {"T": T, "V": V}),
        fn("mass_matrix", ["mu", "p"], {"M": M}),
        fn("gravity", ["mu", "p"], {"g": g}),
        fn("coriolis", ["mu", "dmu", "p"], {"C": Cmat}),
        fn("coriolis_dmu", ["mu", "dmu", "p"], {"C_dmu": Cdmu}),
        fn("friction", ["mu", "dmu", "fr"], {"f": f}),
        fn("forward_dynamics", ["mu", "dmu", "tau", "p", "fr"], {"ddmu": ddmu}),
        fn("joint_efforts", ["mu", "tau"], {"rho": rho}),
    ]
    return {f.name(): f for f in fns}


class Model:
    """The dynamics of one design: named CasADi Functions, compiled to C and cached on disk.

    Parameters
    ----------
    geom : Geometry
    formulation : "leg-space" (default, the fastest), "newton-euler" or "lagrange" (the SPEC's
        definition); the other two are test oracles
    compiled : generate C, compile it (cached) and load it; False uses CasADi's VM

    Attributes
    ----------
    functions : dict of name -> casadi.Function (ik, jacobian, jdot_dmu, energy,
        mass_matrix, gravity, coriolis, coriolis_dmu, friction, forward_dynamics,
        joint_efforts)
    symbolic : the same as SX Functions, for composing larger graphs
    """

    def __init__(self, geom: Geometry, formulation: str = DEFAULT_FORMULATION, compiled: bool = True):
        self.geometry = geom
        self.formulation = formulation
        self.symbolic = symbolic_functions(geom, formulation)
        if compiled:
            lib = codegen.compile_library(list(self.symbolic.values()), f"rprs_model_{formulation.replace('-', '_')}")
            self.functions = dict(zip(self.symbolic, lib))
            self.compiled = lib[0] is not self.symbolic[next(iter(self.symbolic))]
        else:
            self.functions = dict(self.symbolic)
            self.compiled = False

    def __getattr__(self, name):
        try:
            return self.__dict__["functions"][name]
        except KeyError:
            raise AttributeError(name) from None

    def rk4(self, h: float, steps: int, hold_gravity: bool = False) -> ca.Function:
        """Open-loop RK4 over ``steps`` steps of ``h`` s, as one Function.

        (mu0, dmu0, tau, p, fr) -> (mu, dmu), each 6 x steps: the state after every step
        under a constant effort tau, plus g(mu) when ``hold_gravity`` (a weightless robot).
        """
        fd, grav = self.functions["forward_dynamics"], self.functions["gravity"]
        x, tau, p, fr = ca.MX.sym("x", 12), ca.MX.sym("tau", 6), ca.MX.sym("p", p_len()), ca.MX.sym("fr", 5)

        def rate(x):
            mu, dmu = x[:6], x[6:]
            effort = tau + grav(mu, p) if hold_gravity else tau
            return ca.vertcat(dmu, fd(mu, dmu, effort, p, fr))

        k1 = rate(x)
        k2 = rate(x + h / 2 * k1)
        k3 = rate(x + h / 2 * k2)
        k4 = rate(x + h * k3)
        step = ca.Function("rk4_step", [x, tau, p, fr], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
        run = step.mapaccum("rk4_run", steps)
        mu0, dmu0 = ca.MX.sym("mu0", 6), ca.MX.sym("dmu0", 6)
        X = run(ca.vertcat(mu0, dmu0), tau, p, fr)
        return ca.Function("rk4", [mu0, dmu0, tau, p, fr], [X[:6, :], X[6:, :]],
                           ["mu0", "dmu0", "tau", "p", "fr"], ["mu", "dmu"])

    @staticmethod
    def p(inertia: Inertia = Inertia()) -> np.ndarray:
        """The parameter vector of an Inertia, with the once-only rigid-body warning."""
        inertia.warn_if_not_rigid()
        return inertia.vector()

    @staticmethod
    def fr(friction: Friction = Friction()) -> np.ndarray:
        return friction.vector()


@functools.lru_cache(maxsize=None)
def model(geom: Geometry, formulation: str = DEFAULT_FORMULATION, compiled: bool = True) -> Model:
    """The Model of a design, built and compiled once per process."""
    return Model(geom, formulation, compiled)
