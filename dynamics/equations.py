"""Task-space equations of motion of the 3-RPRS (SPEC sections 2-3), built once in CasADi.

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
- ``dmu``, ``ddmu`` (6): its rate and acceleration, m/s, rad/s (and /s);
- ``tau`` (6): task-space effort, N and N m (conjugate to mu);
- ``geo`` (5): the geometry [r, l, d_max, delta, R] in m (``Geometry.vector()``);
- ``p`` (11): masses and inertias ordered as ``params.INERTIA_FIELDS``;
- ``fr`` (5): friction [b_rot, b_pris, fc_rot, fc_pris, v_s].

Geometry, inertias and friction are inputs, so one compiled library (per formulation)
serves every design, estimate, payload and sweep: a new design costs no compile.
``Model`` binds a library to one design, with the familiar signatures
(``mass_matrix(mu, p)``, ``forward_dynamics(mu, dmu, tau, p, fr)``, ...).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from rprs.runtime import memo

from . import codegen
from .kinematics import _require_defined, ik_expr, joint_points, omega_body, rotation_sx
from .params import GEOMETRY_FIELDS, INERTIA_FIELDS, PSI, Friction, G, Geometry, Inertia

FORMULATIONS = ("lagrange", "newton-euler", "leg-space")
DEFAULT_FORMULATION = "leg-space"
N_GEO, N_P, N_FR = len(GEOMETRY_FIELDS), len(INERTIA_FIELDS), 5


def p_len() -> int:
    return N_P


class SymbolicGeometry:
    """The geometry vector geo = [r, l, d_max, delta, R] as CasADi symbols, with Geometry's attributes.

    The kinematics' formulas take it in place of a Geometry, so the same code builds
    the numeric IK and the compiled model.
    """

    def __init__(self, geo, psi=PSI):
        self.geo = geo
        self.r, self.l, self.d_max, self.delta, self.slider_radius = (geo[i] for i in range(N_GEO))
        self.psi = tuple(psi)
        c, s = np.cos(np.asarray(psi)), np.sin(np.asarray(psi))  # as Geometry.attachments
        self.attachments = [(self.r * float(ci), self.r * float(si), 0.0) for ci, si in zip(c, s)]


def rk4_step(rate, x, h):
    """One classic RK4 step of length h for x_dot = rate(x) (SPEC section 5): the only RK4 of the toolkit."""
    k1 = rate(x)
    k2 = rate(x + h / 2 * k1)
    k3 = rate(x + h / 2 * k2)
    k4 = rate(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _sym():
    return {
        "mu": ca.SX.sym("mu", 6),
        "dmu": ca.SX.sym("dmu", 6),
        "ddmu": ca.SX.sym("ddmu", 6),
        "tau": ca.SX.sym("tau", 6),
        "geo": ca.SX.sym("geo", N_GEO),
        "p": ca.SX.sym("p", N_P),
        "fr": ca.SX.sym("fr", N_FR),
    }


class _Bodies:
    """Positions of every body point as expressions of mu, shared by the Lagrange and NE formulations."""

    def __init__(self, geom: SymbolicGeometry, mu, p):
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


def _leg_space(geom: SymbolicGeometry, mu, dmu, p):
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
    leg = ca.Function("leg", [c, cd, p, geom.geo], [Mleg, bleg])
    R = rotation_sx(mu[3], mu[4], mu[5])
    for cp in geom.attachments:
        Ci = mu[:3] + R @ ca.vertcat(*cp)
        Gi = ca.jacobian(Ci, mu)
        Gdot_dmu = ca.jtimes(Gi @ dmu, mu, dmu)
        Mi, bi = leg(Ci, Gi @ dmu, p, geom.geo)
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


@memo
def symbolic_functions(formulation: str = DEFAULT_FORMULATION, psi=PSI) -> dict[str, ca.Function]:
    """Build, once per formulation (and joint layout psi), the named SX Functions of the model."""
    if formulation not in FORMULATIONS:
        raise ValueError(f"formulation must be one of {FORMULATIONS}, got {formulation!r}")
    io = _sym()
    mu, dmu, ddmu, tau, geo, p, fr = (io[k] for k in ("mu", "dmu", "ddmu", "tau", "geo", "p", "fr"))
    geom = SymbolicGeometry(geo, psi)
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
    ddmu_fd = ca.solve(M, tau - Cdmu - f - g)
    rho = ca.solve(J.T, tau)
    tau_id = M @ ddmu + Cdmu + f + g
    J_home = ca.substitute(J, mu, ca.vertcat(0, 0, mu[2], 0, 0, 0))
    s = ca.det(J) / ca.det(J_home)

    def fn(name, ins, outs):
        # Common-subexpression elimination shortens the generated code by about a third.
        exprs = ca.cse(list(outs.values()))
        return ca.Function(name, [io[i] for i in ins], exprs, list(ins), list(outs))

    fns = [
        fn("ik", ["mu", "geo"], {"q": q}),
        fn("jacobian", ["mu", "geo"], {"J": J}),
        fn("jdot_dmu", ["mu", "dmu", "geo"], {"Jdot_dmu": ca.jtimes(qdot, mu, dmu)}),
        fn("singularity", ["mu", "geo"], {"s": s}),
        fn("energy", ["mu", "dmu", "geo", "p"], {"T": T, "V": V}),
        fn("mass_matrix", ["mu", "geo", "p"], {"M": M}),
        fn("gravity", ["mu", "geo", "p"], {"g": g}),
        fn("coriolis", ["mu", "dmu", "geo", "p"], {"C": Cmat}),
        fn("coriolis_dmu", ["mu", "dmu", "geo", "p"], {"C_dmu": Cdmu}),
        fn("friction", ["mu", "dmu", "geo", "fr"], {"f": f}),
        fn("forward_dynamics", ["mu", "dmu", "tau", "geo", "p", "fr"], {"ddmu": ddmu_fd}),
        fn("inverse_dynamics", ["mu", "dmu", "ddmu", "geo", "p", "fr"], {"tau": tau_id, "rho": ca.solve(J.T, tau_id)}),
        fn("joint_efforts", ["mu", "tau", "geo"], {"rho": rho}),
    ]
    return {f.name(): f for f in fns}


class Library:
    """The model's named Functions with the geometry as an input, compiled to C once and cached.

    Attributes
    ----------
    functions : dict of name -> casadi.Function, compiled (or the SX ones on the VM)
    symbolic : the same as SX Functions, for composing larger graphs
    compiled : whether ``functions`` run compiled C
    """

    def __init__(self, formulation: str = DEFAULT_FORMULATION, psi=PSI, compiled: bool = True):
        self.formulation, self.psi = formulation, tuple(psi)
        self.symbolic = symbolic_functions(formulation, self.psi)
        self.functions = dict(self.symbolic)
        self.compiled = False
        if compiled:
            lib = codegen.compile_library(list(self.symbolic.values()), f"rprs_model_{formulation.replace('-', '_')}")
            self.compiled = lib[0] is not self.symbolic[lib[0].name()]
            self.functions = dict(zip(self.symbolic, lib))


@memo
def library(formulation: str = DEFAULT_FORMULATION, psi=PSI, compiled: bool = True) -> Library:
    """The Library of a formulation, built (and compiled) once per process."""
    return Library(formulation, psi, compiled)


def bind_geometry(f: ca.Function, geo) -> ca.Function:
    """f with its ``geo`` input fixed to the geometry vector geo: a thin MX wrapper, no compile."""
    names = f.name_in()
    if "geo" not in names:
        return f
    keep = [n for n in names if n != "geo"]
    syms = {n: ca.MX.sym(n, f.size_in(n)) for n in keep}
    outs = f.call({**syms, "geo": ca.DM(np.asarray(geo, dtype=float))})
    return ca.Function(f.name(), [syms[n] for n in keep], [outs[n] for n in f.name_out()], keep, f.name_out())


class Model:
    """The dynamics of one design: the Library's Functions with this design's geometry bound.

    Parameters
    ----------
    geom : Geometry
    formulation : "leg-space" (default, the fastest), "newton-euler" or "lagrange" (the SPEC's
        definition); the other two are test oracles
    compiled : use the compiled library (C, cached on disk); False uses CasADi's VM

    Attributes
    ----------
    functions : dict of name -> casadi.Function (ik, jacobian, jdot_dmu, singularity, energy,
        mass_matrix, gravity, coriolis, coriolis_dmu, friction, forward_dynamics,
        inverse_dynamics, joint_efforts), each also an attribute: ``m.mass_matrix(mu, p)``
    library : the geometry-parametric Library they call

    Notes
    -----
    The Functions are CasADi's, for numeric and symbolic arguments alike, so they do not check
    their poses: where a link cannot reach or a spherical joint is on the axis they return NaN,
    and at the forward singularity (s = 0) ``joint_efforts`` is unbounded. Pass numeric poses
    through ``m.require_defined(mu)`` first: it raises ReachError, naming the leg and the limit.
    """

    def __init__(self, geom: Geometry, formulation: str = DEFAULT_FORMULATION, compiled: bool = True):
        self.geometry = geom
        self.formulation = formulation
        self.library = library(formulation, geom.psi, compiled)
        self.geo = geom.vector()
        self.functions = {n: bind_geometry(f, self.geo) for n, f in self.library.functions.items()}

    @property
    def compiled(self) -> bool:
        return self.library.compiled

    def __getattr__(self, name):
        try:
            return self.__dict__["functions"][name]
        except KeyError:
            raise AttributeError(name) from None

    def require_defined(self, mu) -> np.ndarray:
        """mu (one pose, or N x 6) as floats, where every Function of this Model is defined.

        Raises ReachError, naming the pose, the leg and the limit, where a link cannot reach or a
        spherical joint is on the axis (the Functions would return NaN there).
        """
        _require_defined(mu, self.geometry, "the model")
        return np.asarray(mu, dtype=float)

    def rk4(self, h: float, steps: int, hold_gravity: bool = False) -> ca.Function:
        """Open-loop RK4 over ``steps`` steps of ``h`` s, as one Function.

        (mu0, dmu0, tau, p, fr) -> (mu, dmu), each 6 x steps: the state after every step
        under a constant effort tau, plus g(mu) when ``hold_gravity`` (a weightless robot).
        """
        fd, grav = self.functions["forward_dynamics"], self.functions["gravity"]
        x, tau, p, fr = ca.MX.sym("x", 12), ca.MX.sym("tau", 6), ca.MX.sym("p", N_P), ca.MX.sym("fr", N_FR)

        def rate(x):
            mu, dmu = x[:6], x[6:]
            effort = tau + grav(mu, p) if hold_gravity else tau
            return ca.vertcat(dmu, fd(mu, dmu, effort, p, fr))

        step = ca.Function("rk4_step", [x, tau, p, fr], [rk4_step(rate, x, h)])
        run = step.mapaccum("rk4_run", steps)
        mu0, dmu0 = ca.MX.sym("mu0", 6), ca.MX.sym("dmu0", 6)
        X = run(ca.vertcat(mu0, dmu0), tau, p, fr)
        return ca.Function(
            "rk4", [mu0, dmu0, tau, p, fr], [X[:6, :], X[6:, :]], ["mu0", "dmu0", "tau", "p", "fr"], ["mu", "dmu"]
        )

    @staticmethod
    def p(inertia: Inertia = Inertia()) -> np.ndarray:
        """The parameter vector of an Inertia, with the once-only rigid-body warning."""
        inertia.warn_if_not_rigid()
        return inertia.vector()

    @staticmethod
    def fr(friction: Friction = Friction()) -> np.ndarray:
        return friction.vector()


@memo
def model(geom: Geometry, formulation: str = DEFAULT_FORMULATION, compiled: bool = True) -> Model:
    """The Model of a design, bound once per process; every design shares one compiled library."""
    return Model(geom, formulation, compiled)


__all__ = [
    "FORMULATIONS",
    "DEFAULT_FORMULATION",
    "Library",
    "library",
    "Model",
    "model",
    "symbolic_functions",
    "bind_geometry",
    "rk4_step",
    "SymbolicGeometry",
]
