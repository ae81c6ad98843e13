"""The plants behind one protocol, and the task-space plant with the control law fused into one compiled step.

A plant (``Plant``) is a small object that runs a chunk of control steps: ``start(mu0)`` puts
it at rest at mu0, ``advance(ref, noise, dist)`` runs the steps and returns a ``Chunk``. The
harness (``harness.simulate``) does everything else, for every plant alike, and finds a plant
by its name in ``PLANT_TYPES`` (the task-space model here, MuJoCo's closed chain in
``mujoco_plant``, imported only when a run asks for it).

The task-space plant's whole control step (measurement, controller, integrators, observer,
one RK4 plant step of Ts with the effort held, the joint efforts and s) is one CasADi
function. ``mapaccum`` runs it over chunks of steps, compiled to C, with the geometry, the
true and estimated inertias, friction and gains as inputs: one library per robot serves
every design and run of that robot.

Every plant reports the same two derived quantities at every step:

- rho, the law's joint command J(mu_m)^-T tau_c at the measured pose mu_m (N m for a revolute
  joint, N for a prismatic one; ``results.RHO_DOC``): what the controller asks of the joints,
  whatever disturbance the plant then adds;
- s, the singularity measure s(mu) = det J(mu) / det J(mu_home) at the true pose mu.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Protocol, cast, runtime_checkable

import numpy as np

from rprs.dynamics.equations import N_FR, library, rk4_step
from rprs.dynamics.params import PSI
from rprs.dynamics.robot import get, robot_of
from rprs.util.runtime import memo

from .laws import PC, TS, ControlLaw
from .stop import RHO_LIMIT

CHUNK = 1000  # control steps per compiled call
LOOPS = ("auto", "c", "python")  # how the MuJoCo plant runs its control periods (``mujoco_plant.MujocoPlant``)


def library_name(robot: str, stem: str) -> str:
    """The name of a compiled library of the control layer: the 3-RPRS's as it always was, others' with the robot.

    ``library_name("rprs", "closed_loop_1000")`` is "rprs_closed_loop_1000" (the name its cached
    libraries have); ``library_name("ups", "closed_loop_1000")`` is "rprs_ups_closed_loop_1000".
    """
    return f"{get(robot).library_prefix}_{stem}"


@dataclass
class LawInputs:
    """What the control law is given besides the measurements: design, model estimate, gains.

    Attributes
    ----------
    geo : (robot.n_geo,) the design's geometry vector ``geom.vector()``, m
    p_hat : (robot.n_p,) the controller's inertias, ordered as the robot's inertia FIELDS (kg, kg m^2, m)
    gains : (law.n_params,) the law's parameter vector (``ControlLaw.vector``)
    Ts : the control period, s
    controller : the control law compiled into the loop (``laws.ControlLaw``; default the paper's PC),
        None when an external law runs in its place
    """

    geo: np.ndarray
    p_hat: np.ndarray
    gains: np.ndarray
    Ts: float = TS
    controller: ControlLaw | None = PC


@dataclass
class Chunk:
    """What a plant returns for m steps: each array has the steps first.

    mu, dmu: the true state at the start of each step; tau: the law's task-space effort tau_c;
    eta: the observer; rho: the law's joint command J(mu_m)^-T tau_c at the measured pose; s:
    s(mu) at the true pose. ``stopped`` is the number of steps actually run when the plant
    stopped early itself (the stop rule, ``stop.stops``); ``info`` what the plant adds to the result.
    """

    mu: np.ndarray
    dmu: np.ndarray
    tau: np.ndarray
    eta: np.ndarray
    rho: np.ndarray
    s: np.ndarray
    stopped: int | None = None
    info: dict | None = None


@dataclass(frozen=True)
class PlantOptions:
    """How the harness asks for a plant; each plant takes what applies to it and refuses what it cannot do.

    compiled : run compiled C (False: CasADi's virtual machine, where the plant has one)
    rho_limit : joint effort (N m or N) at which a joint-actuated plant stops (``stop.stops``)
    external : an external control law (``reset()``, ``step(mu_m, dmu_m, ref) -> (tau_c, eta_hat)``), or None
    mujoco_loop : how the MuJoCo plant runs its control periods, one of ``LOOPS``
    """

    compiled: bool = True
    rho_limit: float = RHO_LIMIT
    external: object | None = None
    mujoco_loop: str = "auto"


@runtime_checkable
class Plant(Protocol):
    """What the harness asks of a plant.

    Attributes
    ----------
    name : the plant's name, as in results ("casadi", "mujoco")
    joint_actuated : whether the efforts act through the joints (then the stop rule of
        ``stop.stops`` applies: such a plant cannot pass the forward singularity)
    chunk : the most control steps one ``advance`` runs
    """

    name: str
    joint_actuated: bool
    chunk: int

    def start(self, mu0) -> None:
        """At rest at the pose mu0 (m, rad), the law's integrals at zero."""
        ...

    def advance(self, ref: np.ndarray, noise: np.ndarray, dist: np.ndarray) -> Chunk:
        """Run m <= chunk steps: references (m, 18), measurement noise (m, 12), effort disturbance (m, 6)."""
        ...


class PlantType(Protocol):
    """A plant's factory, as ``PLANT_TYPES`` holds them: ``from_options`` builds one for a run."""

    def from_options(self, geom, inertia, friction, law: LawInputs, options: PlantOptions) -> Plant: ...


# The plants by name: a class (or "module:Class", imported when a run asks for it, so that a run
# on the task-space plant never imports MuJoCo). A new plant is one more entry.
PLANT_TYPES: dict[str, str | type] = {
    "casadi": "rprs.control.plants:CasadiPlant",
    "mujoco": "rprs.control.mujoco_plant:MujocoPlant",
}


def plant_type(name: str) -> PlantType:
    """The factory of the plant named ``name`` in ``PLANT_TYPES``; ValueError listing the plants there are."""
    try:
        entry = PLANT_TYPES[name]
    except (KeyError, TypeError):
        raise ValueError(f"plant must be one of {', '.join(PLANT_TYPES)}, got {name!r}") from None
    if isinstance(entry, str):
        module, _, attr = entry.partition(":")
        entry = getattr(importlib.import_module(module), attr)
    return cast(PlantType, entry)


class ClosedLoop:
    """The compiled closed-loop step of one robot and one control law, over chunks of ``chunk`` steps.

    Inputs of ``run``: x (12, plant state), state (law.n_state, the law's own), then per step ref
    (18 = mu_r, dmu_r, ddmu_r), noise (12), dist (6), and constants geo (robot.n_geo), p (true
    inertia, robot.n_p), p_hat (controller's), fr (5), gains (the law's parameters, law.n_params).
    Outputs after every step: x, state; at every step: tau_c, eta_hat, rho (the law's joint command
    J(mu_m)^-T tau_c at the measured pose mu_m), s of the true pose the step started from.
    """

    def __init__(
        self,
        Ts: float = TS,
        chunk: int = CHUNK,
        formulation: str | None = None,
        layout=PSI,
        compiled: bool = True,
        robot: str = "rprs",
        law: ControlLaw = PC,
    ):
        import casadi as ca

        from rprs.dynamics import codegen

        rob = get(robot)
        self.Ts, self.chunk, self.robot, self.law = Ts, chunk, rob.name, law
        f = library(formulation, layout, compiled=False, robot=rob.name).symbolic
        fd = f["forward_dynamics"]
        x, st = ca.MX.sym("x", 12), ca.MX.sym("state", law.n_state)
        ref, noise, dist = ca.MX.sym("ref", 18), ca.MX.sym("noise", 12), ca.MX.sym("dist", 6)
        geo, p, ph = ca.MX.sym("geo", rob.n_geo), ca.MX.sym("p", rob.n_p), ca.MX.sym("p_hat", rob.n_p)
        fr, k = ca.MX.sym("fr", N_FR), ca.MX.sym("gains", law.n_params)
        mu_m, dmu_m = x[:6] + noise[:6], x[6:] + noise[6:]
        tau_c, st_next, eta = law.expressions(f, mu_m, dmu_m, ref, st, geo, ph, k, Ts)
        tau = tau_c + dist

        def rate(s):
            return ca.vertcat(s[6:], fd(s[:6], s[6:], tau, geo, p, fr))

        x_next = rk4_step(rate, x, Ts)
        rho = f["joint_efforts"](mu_m, tau_c, geo)
        s = f["singularity"](x[:6], geo)
        consts = [geo, p, ph, fr, k]
        step = ca.Function(
            "closed_loop_step", [x, st, ref, noise, dist, *consts], [x_next, st_next, tau_c, eta, rho, s]
        )
        steps = step.mapaccum("closed_loop_steps", chunk, [0, 1], [0, 1])
        # The constants enter once a chunk, not once a step.
        REF, NOISE, DIST = ca.MX.sym("REF", 18, chunk), ca.MX.sym("NOISE", 12, chunk), ca.MX.sym("DIST", 6, chunk)
        # One MX per output (casadi's stub types a call as returning one MX).
        outs = cast("tuple[ca.MX, ...]", steps(x, st, REF, NOISE, DIST, *(ca.repmat(c, 1, chunk) for c in consts)))
        run = ca.Function(
            "closed_loop",
            [x, st, REF, NOISE, DIST, *consts],
            outs,
            ["x", "state", "ref", "noise", "dist", "geo", "p", "p_hat", "fr", "gains"],
            ["x_next", "state_next", "tau_c", "eta_hat", "rho", "s"],
        )
        self.step = step
        name = library_name(rob.name, f"{law.library_stem}closed_loop_{chunk}")
        self.run = codegen.compile_library([run], name)[0] if compiled else run


@memo
def plant_step(Ts: float = TS, formulation: str | None = None, layout=PSI, compiled: bool = True, robot: str = "rprs"):
    """One RK4 step of a robot's task-space plant under a held effort, for a law that runs outside (compiled).

    (x, mu_m, tau_c, dist, geo, p, fr) -> (x_next, rho, s): rho = J(mu_m)^-T tau_c at the measured
    pose mu_m and s at the true pose x[:6] the step starts from, exactly as the fused closed loop
    reports them.
    """
    import casadi as ca

    from rprs.dynamics import codegen

    rob = get(robot)
    f = library(formulation, layout, compiled=False, robot=rob.name).symbolic
    x, mu_m = ca.MX.sym("x", 12), ca.MX.sym("mu_m", 6)
    tau, dist = ca.MX.sym("tau_c", 6), ca.MX.sym("dist", 6)
    geo, p, fr = ca.MX.sym("geo", rob.n_geo), ca.MX.sym("p", rob.n_p), ca.MX.sym("fr", N_FR)

    def rate(s):
        return ca.vertcat(s[6:], f["forward_dynamics"](s[:6], s[6:], tau + dist, geo, p, fr))

    fn = ca.Function(
        "plant_step",
        [x, mu_m, tau, dist, geo, p, fr],
        [rk4_step(rate, x, Ts), f["joint_efforts"](mu_m, tau, geo), f["singularity"](x[:6], geo)],
        ["x", "mu_m", "tau_c", "dist", "geo", "p", "fr"],
        ["x_next", "rho", "s"],
    )
    return codegen.compile_library([fn], library_name(rob.name, "plant_step"))[0] if compiled else fn


@memo
def plant_loop(Ts: float = TS, layout=PSI, robot: str = "rprs"):
    """The task-space plant's loop in C around an exported law (``plant_loop.c``, with ``plant_step``), built once.

    Returns the ctypes function ``rprs_plant_loop_external`` (see the C file for its arguments), or a
    one-line reason why it is not available (no compiler, RPRS_NO_COMPILE, a failed build or load).
    """
    import ctypes
    import sys
    from importlib import resources

    from rprs.dynamics import codegen

    try:
        source = resources.files("rprs.control").joinpath("plant_loop.c").read_bytes()
    except OSError as e:
        return f"plant_loop.c is missing from the installed rprs.control ({e.strerror or e})"
    rob = get(robot)
    # The loop calls its own plant_step, not the one of the rprs_plant_step library (same name).
    flags = ["-Wl,-Bsymbolic"] if sys.platform.startswith("linux") else []
    built = codegen.shared_library(
        [plant_step(Ts, None, layout, False, rob.name)],
        library_name(rob.name, "plant_loop"),
        [("plant_loop.c", source)],
        flags,
    )
    if isinstance(built, str):
        return built
    try:
        fn = ctypes.CDLL(str(built[1])).rprs_plant_loop_external
    except (OSError, AttributeError) as e:
        return f"{built[1].name} does not load through ctypes ({e})"
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_int, *[ctypes.c_void_p] * 16]
    return fn


@memo
def closed_loop(
    Ts: float = TS,
    chunk: int = CHUNK,
    formulation: str | None = None,
    layout=PSI,
    compiled: bool = True,
    robot: str = "rprs",
    law: ControlLaw = PC,
) -> ClosedLoop:
    """The ClosedLoop of a robot and a law, built (and compiled) once per process; every design of that robot shares it.

    ``formulation`` None is the robot's default (the 3-RPRS's leg-space); ``layout`` is the design's
    (``geom.layout``: the 3-RPRS's joint angles psi, the 6-UPS's (beta_b, beta_p)).
    """
    return ClosedLoop(Ts, chunk, formulation, layout, compiled, get(robot).name, law)


class CasadiPlant:
    """The task-space model of SPEC section 3 as the plant, for any robot (it runs through singularity crossings).

    Parameters
    ----------
    geom : the design (any robot's geometry: its robot comes from it)
    inertia, friction : the true plant's bodies (the robot's inertia dataclass) and ``params.Friction``
    law : the controller's inputs (``LawInputs``)
    compiled : run the compiled closed loop (False: CasADi's virtual machine)
    external : an external control law (``reset()``, ``step(mu_m, dmu_m, ref) -> (tau_c, eta_hat)``),
        run a step at a time in place of the fused law, or None
    """

    name = "casadi"
    joint_actuated = False  # tau acts on mu directly; M(mu) stays regular at a crossing

    def __init__(self, geom, inertia, friction, law: LawInputs, compiled: bool = True, external=None):
        robot = robot_of(geom).name
        self.external = external
        if external is not None:
            self.chunk = CHUNK
            self._n_state = 0
            self._geo, self._p, self._fr = (
                np.ascontiguousarray(v, dtype=float) for v in (law.geo, inertia.vector(), friction.vector())
            )
            # An exported law runs inside the loop in C; any other external law is stepped from Python.
            loop = plant_loop(law.Ts, tuple(geom.layout), robot) if compiled and hasattr(external, "c_calls") else None
            if isinstance(loop, str):
                from rprs.dynamics import codegen

                codegen.notice(("plant loop", loop), f"{loop}; the exported law is stepped from Python (slower)")
            self._c_loop = loop if callable(loop) else None
            self.external_loop = "python" if self._c_loop is None else "c"  # how the external law runs
            if self._c_loop is None:  # the loop in C has its own plant step compiled in
                self._step = plant_step(law.Ts, None, geom.layout, compiled, robot)
            return
        control = law.controller if law.controller is not None else PC
        self._n_state = control.n_state
        self.loop = closed_loop(law.Ts, CHUNK, None, geom.layout, compiled, robot, control)
        self.chunk = self.loop.chunk
        consts = (law.geo, inertia.vector(), law.p_hat, friction.vector(), law.gains)
        self._consts = [np.ascontiguousarray(v, dtype=float) for v in consts]
        # CasADi is column-major, so a C-ordered (steps, k) array is the k x steps input it
        # wants: the compiled chunk reads and writes these numpy buffers with no conversion.
        c, n = self.chunk, control.n_state
        self._outs = [np.empty((c, k)) for k in (12, n, 6, 6, 6, 1)]
        self._buf, self._trigger = self.loop.run.buffer()
        for i, v in enumerate(self._consts):
            self._buf.set_arg(5 + i, v.data)
        for i, v in enumerate(self._outs):
            self._buf.set_res(i, v.data)
        self._x: np.ndarray | None = None

    @classmethod
    def from_options(cls, geom, inertia, friction, law: LawInputs, options: PlantOptions) -> CasadiPlant:
        """The plant for a run of the harness (``PLANT_TYPES``): compiled and external apply here."""
        return cls(geom, inertia, friction, law, options.compiled, options.external)

    def start(self, mu0) -> None:
        """At rest at mu0, the law's integrals at zero."""
        self._x = np.r_[np.asarray(mu0, dtype=float), np.zeros(6)]
        self._state = np.zeros(self._n_state)
        if self.external is not None:
            self.external.reset()

    def advance(self, ref: np.ndarray, noise: np.ndarray, dist: np.ndarray) -> Chunk:
        """Run m <= chunk steps from the current state; inputs (m, 18), (m, 12), (m, 6)."""
        if self.external is not None:
            return self._advance_external(ref, noise, dist)
        m, c = len(ref), self.chunk
        pad = ((0, c - m), (0, 0))
        ins = [np.ascontiguousarray(v) for v in (self._x, self._state)]
        ins += [np.ascontiguousarray(np.pad(a, pad, mode="edge")) for a in (ref, noise, dist)]
        for i, v in enumerate(ins):
            self._buf.set_arg(i, v.data)
        self._trigger()
        xs, states, taus, etas, rhos, ss = self._outs
        X = np.empty((m, 12))
        X[0] = self._x
        X[1:] = xs[: m - 1]
        out = Chunk(X[:, :6], X[:, 6:], taus[:m].copy(), etas[:m].copy(), rhos[:m].copy(), ss[:m, 0].copy())
        self._x, self._state = xs[m - 1].copy(), states[m - 1].copy()
        return out

    def _advance_external(self, ref, noise, dist) -> Chunk:
        """A step at a time: the external law (e.g. exported C) measures and acts, the compiled plant steps."""
        if self._c_loop is not None:
            return self._advance_external_c(ref, noise, dist)
        m = len(ref)
        X, TAU, ETA, RHO, S = np.empty((m, 12)), np.empty((m, 6)), np.empty((m, 6)), np.empty((m, 6)), np.empty(m)
        law, step = self.external, self._step
        x = self._x
        assert x is not None  # start() set it
        for k in range(m):
            X[k] = x
            mu_m = x[:6] + noise[k, :6]
            tau, eta = law.step(mu_m, x[6:] + noise[k, 6:], ref[k])
            x_next, rho, s = step(x, mu_m, tau, dist[k], self._geo, self._p, self._fr)
            TAU[k], ETA[k], RHO[k], S[k] = tau, eta, np.asarray(rho).ravel(), float(s)
            x = np.asarray(x_next).ravel()
        self._x = x
        return Chunk(X[:, :6], X[:, 6:], TAU, ETA, RHO, S)

    def _advance_external_c(self, ref, noise, dist) -> Chunk:
        """The same chunk as the Python loop around an exported law, in one call into plant_loop.c."""
        m = len(ref)
        ins = [np.ascontiguousarray(a, dtype=float) for a in (ref, noise, dist)]
        if [a.shape for a in ins] != [(m, 18), (m, 12), (m, 6)]:  # the C reads these many rows and columns
            raise ValueError(f"advance takes ref (m, 18), noise (m, 12), dist (m, 6); got {[a.shape for a in ins]}")
        X, TAU, ETA, RHO, S = np.empty((m, 12)), np.empty((m, 6)), np.empty((m, 6)), np.empty((m, 6)), np.empty(m)
        codes = np.zeros(m, dtype=np.intc)
        x = np.array(self._x, dtype=float)
        step, last_eta, state, lock = self.external.c_calls()
        with lock:
            arrays = [*ins, self._geo, self._p, self._fr]
            pre = [a.ctypes.data for a in arrays] + [step, last_eta, state.ctypes.data]
            post = [a.ctypes.data for a in (x, X, TAU, ETA, RHO, S, codes)]
            assert self._c_loop is not None  # _advance_external checked it
            n = self._c_loop(m, *pre, *post)
        if n < 0:
            raise MemoryError("the C loop could not allocate the plant step's work memory")
        self.external.count(codes, RHO[-1] if m else None)
        self._x = x
        return Chunk(X[:, :6], X[:, 6:], TAU, ETA, RHO, S)


__all__ = [
    "CHUNK",
    "LOOPS",
    "PLANT_TYPES",
    "CasadiPlant",
    "Chunk",
    "ClosedLoop",
    "LawInputs",
    "Plant",
    "PlantOptions",
    "PlantType",
    "closed_loop",
    "library_name",
    "plant_step",
    "plant_type",
]
