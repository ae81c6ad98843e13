"""Control laws as objects: a user's law, or the paper's CTC, PCWO and PC, compiled into every loop.

A law is a Python function of CasADi expressions, wrapped in a ``ControlLaw`` with its parameters
and the size of its own state. The function is given a ``Terms``: what the controller measured
(``mu``, ``dmu``), the reference and its derivatives (``mu_r``, ``dmu_r``, ``ddmu_r``), the law's
state and parameters, the control period and the robot's model terms at the measured pose with the
controller's inertias (``M``, ``C``, ``C_dmu``, ``g``, ``J``, ``s``), and returns the task-space effort
tau_c (6), and, if it has a state, the state at the next step (and, optionally, a disturbance estimate
eta_hat (6) to record)::

    import casadi as ca
    from rprs.control import ControlLaw

    def pd_gravity(t):
        return t.p["KP"] * (t.mu_r - t.mu) + t.p["KD"] * (t.dmu_r - t.dmu) + t.g

    PDG = ControlLaw("pdg", pd_gravity, params={"KP": [4e3] * 6, "KD": [200.0] * 6})

The toolkit builds the law once into each loop it runs in: the task-space plant's fused closed loop
(``plants.ClosedLoop``), MuJoCo's controller (``mujoco_plant.mujoco_controller``) and the exported C
(``export.law_function``). Its parameters are inputs of those compiled functions (so a gain sweep
compiles nothing), except in the export, where they are baked in. Two ``ControlLaw`` objects with
the same function, parameter sizes and state size are the same law to the compiler: they share one
compiled library, whatever their names and default values.

The paper's three controllers (SPEC section 4) are three instances of one such law::

    a     = ddmu_r + K_P e + K_D de + 2 Lam de + Lam^2 e + K xi + Gamma Z
    tau_c = M^(mu) a + C^(mu, dmu) dmu + g^(mu),   xi = de + 2 Lam e + Lam^2 E,

CTC with K_P, K_D free; PCWO with K, Lam; PC with K, Lam, Gamma (the others held at zero). So one
compiled library serves every controller, gain sweep, estimate, payload and design of a robot.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from rprs.dynamics.params import TS, check_non_negative

NAME = re.compile(r"[a-z][a-z0-9_]{0,31}")  # a law's name: a C identifier and a file name


class Terms:
    """What a control law is given at a control step, as CasADi expressions (SX or MX).

    Attributes
    ----------
    mu, dmu : (6,) the measured pose [Px, Py, Pz (m), alpha, beta, gamma (rad)] and its rate
    mu_r, dmu_r, ddmu_r : (6,) the reference pose, rate and acceleration
    ref : (18,) the three stacked
    state : (n_state,) the law's own state at this step (zero at the start of a run)
    p : the law's parameters by name, each an expression of its size
    Ts : the control period, s (a number)
    geo, p_hat : the design's geometry vector and the controller's inertias (the robot's inertia FIELDS)
    model : the robot's model library's symbolic Functions (``equations.symbolic_functions``)

    The model terms at the measured pose, with the controller's inertias, are built when first read
    (so a law pays only for what it uses): ``M`` (6 x 6), ``C`` (6 x 6, C(mu, dmu) with C dmu the
    Coriolis and centrifugal effort), ``C_dmu`` (6,), ``g`` (6,), ``J`` (6 x 6, dq/dmu), ``s`` (the
    singularity measure det J / det J(mu_home)).
    """

    def __init__(self, model, mu, dmu, ref, state, params: dict, geo, p_hat, Ts: float):
        self.model, self.mu, self.dmu, self.ref, self.state = model, mu, dmu, ref, state
        self.mu_r, self.dmu_r, self.ddmu_r = ref[:6], ref[6:12], ref[12:]
        self.p, self.geo, self.p_hat, self.Ts = params, geo, p_hat, Ts

    @cached_property
    def M(self):
        return self.model["mass_matrix"](self.mu, self.geo, self.p_hat)

    @cached_property
    def C(self):
        return self.model["coriolis"](self.mu, self.dmu, self.geo, self.p_hat)

    @cached_property
    def C_dmu(self):
        return self.model["coriolis_dmu"](self.mu, self.dmu, self.geo, self.p_hat)

    @cached_property
    def g(self):
        return self.model["gravity"](self.mu, self.geo, self.p_hat)

    @cached_property
    def J(self):
        return self.model["jacobian"](self.mu, self.geo)

    @cached_property
    def s(self):
        return self.model["singularity"](self.mu, self.geo)


@dataclass(frozen=True, eq=False)
class ControlLaw:
    """A control law: ``law(t: Terms)`` returns tau_c, or (tau_c, state_next), or (tau_c, state_next, eta_hat).

    Parameters
    ----------
    name : the law's name in results, files and C (``[a-z][a-z0-9_]*``, at most 32 characters)
    law : the function of CasADi expressions (see the module docstring); it must work on SX and MX
    params : each parameter's name and default value, a number or a sequence (its size is the
        default's); a run may give a number for a parameter of any size, which fills it
    n_state : the size of the law's own state (integrators, observers), zero at a run's start
    title : one line on what the law is, for the exported C's header (default the function's docstring's first line)
    free : the parameters a run may set (default all); the others keep their defaults
    units : each parameter's unit, for the exported header and the docs (optional)
    """

    name: str
    law: Callable
    params: Mapping = None  # type: ignore[assignment]  # None: no parameters (set in __post_init__)
    n_state: int = 0
    title: str = ""
    free: tuple = None  # type: ignore[assignment]  # None: every parameter (set in __post_init__)
    units: Mapping | None = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not NAME.fullmatch(self.name):
            raise ValueError(f"a law's name must match [a-z][a-z0-9_]* (at most 32 characters), got {self.name!r}")
        if not callable(self.law):
            raise ValueError(f"law must be a function of the law's Terms, got {type(self.law).__name__}")
        if not isinstance(self.n_state, int) or isinstance(self.n_state, bool) or self.n_state < 0:
            raise ValueError(f"n_state must be a whole number >= 0, got {self.n_state!r}")
        defaults = {}
        for k, v in dict(self.params or {}).items():
            if not (isinstance(k, str) and k.isidentifier()):
                raise ValueError(f"a parameter's name must be an identifier, got {k!r}")
            a = np.atleast_1d(np.asarray(v, dtype=float)).ravel()
            if not len(a) or not np.all(np.isfinite(a)):
                raise ValueError(f"parameter {k}: the default must be finite numbers, got {v!r}")
            defaults[k] = a
        object.__setattr__(self, "params", defaults)
        free = tuple(defaults) if self.free is None else tuple(self.free)
        unknown = [k for k in free if k not in defaults]
        if unknown:
            raise ValueError(f"free names {', '.join(unknown)}, which are not parameters of {self.name}")
        object.__setattr__(self, "free", free)
        if not self.title:
            doc = (getattr(self.law, "__doc__", None) or "").strip().splitlines()
            object.__setattr__(self, "title", doc[0] if doc else self.name)

    # One law to the compiler: the same function with the same sizes, whatever the name and defaults.
    @property
    def key(self) -> tuple:
        return (self.law, self.sizes, self.n_state)

    def __eq__(self, other):
        return isinstance(other, ControlLaw) and self.key == other.key

    def __hash__(self):
        return hash(self.key)

    @property
    def sizes(self) -> tuple:
        """(name, size) of each parameter, in the order of the parameter vector."""
        return tuple((k, len(v)) for k, v in self.params.items())

    @property
    def n_params(self) -> int:
        return sum(n for _, n in self.sizes)

    @property
    def library_stem(self) -> str:
        """What the names of this law's compiled libraries start with: "" for the paper's, else "law_<function>_"."""
        if self.law is passivity_law:
            return ""
        return f"law_{re.sub(r'[^A-Za-z0-9_]', '_', getattr(self.law, '__name__', 'law'))[:40]}_"

    def values(self, gains=None) -> dict:
        """Every parameter's value (arrays of their sizes) for a run's ``gains``.

        ``gains`` is None (the defaults), a mapping of parameter names to values (a number fills its
        parameter), or, for the paper's laws, ``Gains``.
        Only the ``free`` parameters are taken from it; ValueError for a name the law does not have.
        """
        out = {k: v.copy() for k, v in self.params.items()}
        if gains is None:
            return out
        if isinstance(gains, Mapping):
            given = dict(gains)
            unknown = [k for k in given if k not in self.params]
            if unknown:
                raise ValueError(
                    f"the {self.name} law has no parameter {', '.join(unknown)}; its parameters: "
                    f"{', '.join(self.params) or 'none'}"
                )
            fixed = [k for k in given if k not in self.free]
            if fixed:
                raise ValueError(f"the {self.name} law holds {', '.join(fixed)} fixed; it takes {', '.join(self.free)}")
        elif self.law is passivity_law:
            given = {k: getattr(gains, k) for k in self.free}  # the paper's Gains
        else:
            raise ValueError(
                f"the {self.name} law takes its parameters as a mapping ({', '.join(self.free) or 'none'}), "
                f"not {type(gains).__name__}: Gains are the paper's laws' gains"
            )
        for k, v in given.items():
            a = np.asarray(v, dtype=float).ravel()
            if not np.all(np.isfinite(a)) or a.size not in (1, len(out[k])):
                raise ValueError(f"parameter {k} of {self.name}: {len(out[k])} finite numbers (or one), got {v!r}")
            out[k] = np.broadcast_to(a, out[k].shape).astype(float)
        return out

    def vector(self, gains=None) -> np.ndarray:
        """The parameter vector the compiled law takes (``values`` stacked, in ``sizes`` order)."""
        v = self.values(gains)
        return np.concatenate([v[k] for k in self.params]) if v else np.zeros(0)

    def expressions(self, model, mu, dmu, ref, state, geo, p_hat, params, Ts: float):
        """The law as CasADi expressions: (tau_c (6), state_next (n_state), eta_hat (6)).

        ``params`` is the parameter vector (a symbol of ``n_params``, or constants to bake in).
        ValueError, naming the law, when what it returns has the wrong shape.
        """
        import casadi as ca

        split, i = {}, 0
        for k, n in self.sizes:
            split[k] = params[i : i + n]
            i += n
        out = self.law(Terms(model, mu, dmu, ref, state, split, geo, p_hat, Ts))
        if isinstance(out, Mapping):
            parts = [out.get("tau"), out.get("state"), out.get("eta")]
        elif isinstance(out, tuple):
            if not 1 <= len(out) <= 3:
                raise ValueError(f"the {self.name} law returned {len(out)} values; it returns tau, state, eta")
            parts = [*out, None, None][:3]
        else:
            parts = [out, None, None]
        tau, nxt, eta = parts
        if nxt is None:
            if self.n_state:
                raise ValueError(f"the {self.name} law has a state of {self.n_state} but returned no next state")
            nxt = state
        got = []
        for what, x, n in (("tau", tau, 6), ("state", nxt, self.n_state), ("eta", eta, 6)):
            if x is None:  # no eta_hat: the law has no disturbance estimate to record
                x = ca.DM.zeros(6)
            elif isinstance(x, (list, tuple)):
                x = ca.vertcat(*x)
            elif isinstance(x, np.ndarray):
                x = ca.DM(x)
            if not isinstance(x, (ca.SX, ca.MX, ca.DM)) or x.numel() != n or min(x.shape) > 1:
                shape = x.shape if isinstance(x, (ca.SX, ca.MX, ca.DM)) else type(x).__name__
                raise ValueError(
                    f"the {self.name} law's {what} must be a vector of {n} CasADi expressions, got {shape}"
                )
            got.append(ca.vec(x))
        return tuple(got)

    def with_defaults(self, **values) -> ControlLaw:
        """This law with other default parameter values (the same law to the compiler)."""
        v = self.values(values)
        return ControlLaw(self.name, self.law, v, self.n_state, self.title, self.free, self.units)

    def __repr__(self):
        fn = getattr(self.law, "__name__", "law")
        return f"ControlLaw({self.name!r}, {fn}, params={list(self.params)}, n_state={self.n_state})"


def passivity_law(t: Terms):
    """Computed torque with a passivity-based error and a disturbance observer (SPEC section 4)."""
    import casadi as ca

    KP, KD, K, Lam, Gam = (t.p[k] for k in GAIN_NAMES)
    E, Z = t.state[:6], t.state[6:]
    e, de = t.mu_r - t.mu, t.dmu_r - t.dmu
    xi = de + 2 * Lam * e + Lam**2 * E
    eta = Gam * Z
    a = t.ddmu_r + KP * e + KD * de + 2 * Lam * de + Lam**2 * e + K * xi + eta
    tau_c = t.M @ a + t.C_dmu + t.g
    return tau_c, ca.vertcat(E + t.Ts * e, Z + t.Ts * xi), eta


GAIN_NAMES = ("KP", "KD", "K", "Lam", "Gamma")
UNITS = {"KP": "1/s^2", "KD": "1/s", "K": "1/s", "Lam": "1/s", "Gamma": "1/s^2"}


@dataclass(frozen=True)
class Gains:
    """Table 3's gains (each times the 6 x 6 identity)."""

    KP: float = 100.0
    KD: float = 20.0
    K: float = 10.0
    Lam: float = 2.0
    Gamma: float = 10.0

    def __post_init__(self):
        check_non_negative(self, GAIN_NAMES, "gain")

    def vector(self, controller: str) -> np.ndarray:
        """The 30 gains the paper's compiled law takes: K_P, K_D, K, Lam, Gamma, each a 6-vector."""
        return law_named(controller).vector(self)


def _paper(name: str, free: tuple, title: str) -> ControlLaw:
    table3 = Gains()
    params = {k: [getattr(table3, k) if k in free else 0.0] * 6 for k in GAIN_NAMES}
    return ControlLaw(name, passivity_law, params, 12, title, free, UNITS)


CTC = _paper("ctc", ("KP", "KD"), "CTC: computed-torque control")
PCWO = _paper("pcwo", ("K", "Lam"), "PCWO: passivity-based control without observer")
PC = _paper("pc", ("K", "Lam", "Gamma"), "PC: passivity-based control with the disturbance observer")
LAWS = {law.name: law for law in (CTC, PCWO, PC)}  # the paper's laws by name
CONTROLLERS = tuple(LAWS)
N_STATE = PC.n_state  # the paper's law's state: E (integral of e) and Z (integral of xi)
N_GAINS = PC.n_params  # its parameters: K_P, K_D, K, Lam, Gamma, each a 6-vector


def law_named(controller) -> ControlLaw:
    """A law: a ``ControlLaw`` as it is, or one of the paper's by name; ValueError listing them otherwise."""
    if isinstance(controller, ControlLaw):
        return controller
    try:
        return LAWS[controller]
    except (KeyError, TypeError):
        raise ValueError(
            f"controller must be one of {', '.join(CONTROLLERS)} or a ControlLaw, got {controller!r}"
        ) from None


def check_period(Ts: float) -> None:
    """ValueError unless Ts is a control period within [1 us, 100 ms]."""
    if not (isinstance(Ts, (int, float)) and math.isfinite(Ts) and 1e-6 <= Ts <= 0.1):
        raise ValueError(f"Ts must be a control period within [1 us, 100 ms], got {Ts}")


__all__ = [
    "CONTROLLERS",
    "CTC",
    "PCWO",
    "PC",
    "LAWS",
    "TS",
    "N_STATE",
    "N_GAINS",
    "GAIN_NAMES",
    "UNITS",
    "ControlLaw",
    "Gains",
    "Terms",
    "check_period",
    "law_named",
    "passivity_law",
]
