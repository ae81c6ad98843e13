"""Task-space equations of motion of any robot (SPEC sections 2-3), built once in CasADi.

A robot (``rprs.dynamics.robot``) gives its IK and its bodies; this module builds the rest
the same way for every robot. Two generic formulations, each its own path through the code:

- ``"lagrange"``: T and V summed over the robot's bodies; M = d^2T/dmu_dot^2,
  C mu_dot = d(M mu_dot)/dmu mu_dot - dT/dmu, g = dV/dmu.
- ``"newton-euler"``: projected Newton-Euler (Kane). Every energy term is a
  "particle" x(mu) of mass m, so M = sum m J_x^T J_x and the bias is
  sum m J_x^T (J_x_dot mu_dot), plus each rotating body's J_w^T (I (J_w_dot mu_dot) + w x I w).

A robot may add its own (the 3-RPRS's ``"leg-space"``, its default and the fastest).

Inputs of the generated functions are

- ``mu`` (6): pose [Px, Py, Pz, alpha, beta, gamma], m and rad;
- ``dmu``, ``ddmu`` (6): its rate and acceleration, m/s, rad/s (and /s);
- ``tau`` (6): task-space effort, N and N m (conjugate to mu);
- ``geo``: the robot's geometry vector (``geom.vector()``; the 3-RPRS's [r, l, d_max, delta, R], m);
- ``p``: its masses and inertias, ordered as its inertia's FIELDS;
- ``fr`` (5): friction [b_rot, b_pris, fc_rot, fc_pris, v_s], each joint taking its kind's.

Geometry, inertias and friction are inputs, so one compiled library (per robot, layout and
formulation) serves every design, estimate, payload and sweep: a new design costs no compile.
``Model`` binds a library to one design, with the familiar signatures
(``mass_matrix(mu, p)``, ``forward_dynamics(mu, dmu, tau, p, fr)``, ...).

The joint efforts are rho = J^-T tau (``joint_efforts``), the one definition of rho: every
plant reports it for the effort the law commands at the pose the step starts from.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from rprs.util.runtime import memo

from . import codegen
from .params import GEOMETRY_FIELDS, INERTIA_FIELDS, PSI, Friction, G, Inertia
from .pose import omega_body
from .robot import Robot, get, robot_of

# The 3-RPRS's, kept here where its callers first found them.
FORMULATIONS = ("lagrange", "newton-euler", "leg-space")
DEFAULT_FORMULATION = "leg-space"
N_GEO, N_P, N_FR = len(GEOMETRY_FIELDS), len(INERTIA_FIELDS), 5


def p_len() -> int:
    return N_P


def rk4_step(rate, x, h):
    """One classic RK4 step of length h for x_dot = rate(x) (SPEC section 5): the only RK4 of the toolkit."""
    k1 = rate(x)
    k2 = rate(x + h / 2 * k1)
    k3 = rate(x + h / 2 * k2)
    k4 = rate(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _sym(robot: Robot):
    return {
        "mu": ca.SX.sym("mu", 6),
        "dmu": ca.SX.sym("dmu", 6),
        "ddmu": ca.SX.sym("ddmu", 6),
        "tau": ca.SX.sym("tau", 6),
        "geo": ca.SX.sym("geo", robot.n_geo),
        "p": ca.SX.sym("p", robot.n_p),
        "fr": ca.SX.sym("fr", N_FR),
    }


def _energies(b, mu, dmu):
    """Kinetic and potential energy T(mu, mu_dot), V(mu) of a robot's bodies."""
    T = 0
    for m, x in b.particles():
        v = ca.jtimes(x, mu, dmu)
        T += 0.5 * m * ca.dot(v, v)
    for R, I in b.rotations():
        w = omega_body(R, mu, dmu)
        T += 0.5 * ca.dot(w, I @ w)
    return T, G * sum(m * x[2] for m, x in b.weights())


def _lagrange(b, mu, dmu):
    T, V = _energies(b, mu, dmu)
    M = ca.hessian(T, dmu)[0]
    g = ca.gradient(V, mu)
    Mdmu = M @ dmu
    Cdmu = ca.jtimes(Mdmu, mu, dmu) - ca.gradient(T, mu)
    return T, V, M, g, Cdmu


def _newton_euler(b, mu, dmu):
    M = ca.SX.zeros(6, 6)
    bias = ca.SX.zeros(6)
    g = ca.SX.zeros(6)
    for m, x in b.particles():
        Jx = ca.jacobian(x, mu)
        M += m * (Jx.T @ Jx)
        bias += m * (Jx.T @ ca.jtimes(Jx @ dmu, mu, dmu))
    for m, x in b.weights():
        g += m * G * ca.jacobian(x[2], mu).T
    for R, I in b.rotations():
        w = omega_body(R, mu, dmu)
        Jw = ca.jacobian(w, dmu)
        M += Jw.T @ I @ Jw
        bias += Jw.T @ (I @ ca.jtimes(Jw @ dmu, mu, dmu) + ca.cross(w, I @ w))
    return M, g, bias


@memo
def symbolic_functions(formulation: str | None = None, layout=PSI, robot: str = "rprs") -> dict[str, ca.Function]:
    """Build, once per robot, layout and formulation, the named SX Functions of the model.

    ``layout`` is the robot's structural part that is not in the geometry vector
    (``geom.layout``: the 3-RPRS's joint angles psi).
    """
    rob = get(robot)
    formulation = rob.default_formulation if formulation is None else formulation
    if formulation not in rob.formulations:
        raise ValueError(f"formulation must be one of {rob.formulations}, got {formulation!r}")
    io = _sym(rob)
    mu, dmu, ddmu, tau, geo, p, fr = (io[k] for k in ("mu", "dmu", "ddmu", "tau", "geo", "p", "fr"))
    geom = rob.symbolic_geometry(geo, layout)
    b = rob.bodies(geom, mu, p)
    q = rob.ik_sx(mu, geom)
    J = ca.jacobian(q, mu)
    if formulation == "lagrange":
        T, V, M, g, Cdmu = _lagrange(b, mu, dmu)
    elif formulation == "newton-euler":
        M, g, Cdmu = _newton_euler(b, mu, dmu)
        T, V = _energies(b, mu, dmu)  # energies are not part of the NE path's dynamics
    else:
        M, g, Cdmu = rob.formulation(formulation, geom, mu, dmu, p)
        T, V = _energies(b, mu, dmu)
    M = 0.5 * (M + M.T)  # exact in exact arithmetic; removes rounding asymmetry
    # Christoffel-built C: C_kj = 1/2 sum_i (dM_kj/dmu_i + dM_ki/dmu_j - dM_ij/dmu_k) dmu_i.
    dMdmu = ca.jacobian(M @ dmu, mu)
    Cmat = 0.5 * (ca.jtimes(M, mu, dmu) + dMdmu - dMdmu.T)
    qdot = J @ dmu
    revolute = [k == "revolute" for k in rob.kinds]
    visc = ca.vertcat(*[fr[0] if r else fr[1] for r in revolute])
    coul = ca.vertcat(*[fr[2] if r else fr[3] for r in revolute])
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
    robot : the robot's name
    """

    def __init__(self, formulation: str | None = None, layout=PSI, compiled: bool = True, robot: str = "rprs"):
        rob = get(robot)
        self.robot = rob.name
        self.formulation = rob.default_formulation if formulation is None else formulation
        self.layout = tuple(layout)
        self.symbolic = symbolic_functions(self.formulation, self.layout, rob.name)
        self.functions = dict(self.symbolic)
        self.compiled = False
        if compiled:
            prefix = f"{rob.library_prefix}_model"
            lib = codegen.compile_library(
                list(self.symbolic.values()), f"{prefix}_{self.formulation.replace('-', '_')}"
            )
            self.compiled = lib[0] is not self.symbolic[lib[0].name()]
            self.functions = dict(zip(self.symbolic, lib))

    @property
    def psi(self):
        return self.layout


@memo
def library(formulation: str | None = None, layout=PSI, compiled: bool = True, robot: str = "rprs") -> Library:
    """The Library of a robot's formulation, built (and compiled) once per process."""
    return Library(formulation, tuple(layout), compiled, robot)


def library_of(geom, formulation: str | None = None, compiled: bool = True) -> Library:
    """The Library that serves a design (any robot's geometry)."""
    return library(formulation, geom.layout, compiled, robot_of(geom).name)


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

    def __init__(self, geom, formulation: str | None = None, compiled: bool = True):
        self.geometry = geom
        self.robot = robot_of(geom)
        self.library = library_of(geom, formulation, compiled)
        self.formulation = self.library.formulation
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
        mu = np.asarray(mu, dtype=float)
        self.robot.require_defined(mu, self.geometry, "the model")
        return mu

    def rk4(self, h: float, steps: int, hold_gravity: bool = False) -> ca.Function:
        """Open-loop RK4 over ``steps`` steps of ``h`` s, as one Function.

        (mu0, dmu0, tau, p, fr) -> (mu, dmu), each 6 x steps: the state after every step
        under a constant effort tau, plus g(mu) when ``hold_gravity`` (a weightless robot).
        """
        fd, grav = self.functions["forward_dynamics"], self.functions["gravity"]
        n_p = self.robot.n_p
        x, tau, p, fr = ca.MX.sym("x", 12), ca.MX.sym("tau", 6), ca.MX.sym("p", n_p), ca.MX.sym("fr", N_FR)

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
    def p(inertia=Inertia()) -> np.ndarray:
        """The parameter vector of an Inertia, with the once-only rigid-body warning."""
        inertia.warn_if_not_rigid()
        return inertia.vector()

    @staticmethod
    def fr(friction: Friction = Friction()) -> np.ndarray:
        return friction.vector()


@memo
def model(geom, formulation: str | None = None, compiled: bool = True) -> Model:
    """The Model of a design, bound once per process; every design shares one compiled library."""
    return Model(geom, formulation, compiled)


__all__ = [
    "FORMULATIONS",
    "DEFAULT_FORMULATION",
    "Library",
    "library",
    "Model",
    "model",
    "library_of",
    "symbolic_functions",
    "bind_geometry",
    "rk4_step",
]
