"""What the toolkit asks of a parallel robot: the ``Robot`` interface, and the registry of robots.

A robot is one module in ``rprs.dynamics.robots`` that defines ``ROBOT``, an instance of a
``Robot`` subclass. The registry finds every such module by itself (``pkgutil``), so a
third robot is one new file and nothing else. Everything that is not in this interface
(certifying a task, sizing, the compiled model and closed loop, the controllers, the
MuJoCo harness, the C export and the CLI) is written once, for every robot, in terms of it.

A robot's geometry is a frozen dataclass that names its robot (``robot_name``), so that
every function that takes a design finds the robot from it: ``robot_of(geom)``.

Conventions shared by every robot:

- the pose mu = [Px, Py, Pz, alpha, beta, gamma] (m, rad), R = Rz(alpha) Ry(beta) Rx(gamma)
  (eq. 2 of the paper);
- q = IK(mu), J = dq/dmu (6 x 6), so q_dot = J mu_dot; the joint efforts are J^-T tau;
- s(mu) = det J(mu) / det J(mu_home), mu_home = (0, 0, Pz, 0, 0, 0): 1 at home, 0 at a
  forward singularity;
- a margin is positive where its limit is met, in the limit's own unit.
"""

from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np


@dataclass(frozen=True)
class Variable:
    """A design variable: its name, its bounds (low, high) and its unit."""

    name: str
    low: float
    high: float
    unit: str = "m"
    doc: str = ""


@dataclass(frozen=True)
class Joint:
    """An actuated joint: its name (as in tables, e.g. "theta1", "L4") and kind."""

    name: str
    kind: str  # "revolute" (effort in N m, rate in rad/s) or "prismatic" (N, m/s)
    short: str = ""  # its column in joint logs and effort tables (default: the name)

    def __post_init__(self):
        if self.kind not in ("revolute", "prismatic"):
            raise ValueError(f"joint {self.name}: kind must be 'revolute' or 'prismatic', got {self.kind!r}")

    @property
    def column(self) -> str:
        return self.short or self.name

    @property
    def effort_unit(self) -> str:
        return "N m" if self.kind == "revolute" else "N"

    @property
    def unit(self) -> str:
        return "rad" if self.kind == "revolute" else "m"


class FKError(ValueError):
    """No pose has these joints (near the start): the message says why, on one line."""


@dataclass(frozen=True)
class FKResult:
    """A pose found by ``Robot.fk``: mu (6,), the joints q it reaches, Newton's iterations, the residual, s."""

    mu: np.ndarray
    q: np.ndarray
    iterations: int
    residual: float
    s: float


class Robot:
    """The interface every robot implements; see the module docstring.

    Class attributes
    ----------------
    name : the short name of ``--robot`` and of design files ("rprs", "ups")
    title : a human name ("3-RPRS", "6-UPS Gough-Stewart platform")
    geometry : the frozen geometry dataclass (``vector()``, ``layout``, ``size``, ``robot_name``)
    batch : its batch of many designs (``from_x(X, like)``, ``of(geoms)``, ``len``, ``[i]``, ``vectors()``)
    inertia : the frozen inertia dataclass (``vector()``, ``scaled(k)``, ``with_payload(kg)``, ``as_dict()``)
    limits : the frozen reach-limits dataclass (``as_dict()``, ``changed()``)
    variables : the design variables the optimisers see, with their default bounds
    joints : the six actuated joints, in the order of q
    limit_names : the named limits a certificate reports, one worst margin each
    margin_keys : each key of ``margins`` -> (its limit, the legs of each of its columns or None),
        so that a certificate follows every column and names the leg (or both legs) of its worst
    limit_scale : the unit each limit's violation is compared in by the optimisers
    certificate : "exact" where ``exact_box_margins`` gives some limits in closed form, "sampled"
        where every limit comes from a dense scan refined at its local minima
    designs : named designs
    workspaces : named boxes (``params.Box``) of this robot
    """

    name: ClassVar[str]
    title: ClassVar[str]
    # Classes of the interfaces above (duck-typed: each robot's own dataclasses, no common base).
    geometry: ClassVar[type[Any]]
    batch: ClassVar[type[Any]]
    inertia: ClassVar[type[Any]]
    limits: ClassVar[type[Any]]
    variables: ClassVar[tuple[Variable, ...]]
    joints: ClassVar[tuple[Joint, ...]]
    limit_names: ClassVar[tuple[str, ...]]
    # Each key of ``margins``: (the limit it belongs to, the legs of each of its columns, 1-based): a
    # column per leg ((1,), (2,), ...), per pair of legs ((1, 2), ...), or None for one value per pose.
    margin_keys: ClassVar[dict[str, tuple[str, tuple[tuple[int, ...], ...] | None]]] = {}
    limit_scale: ClassVar[dict[str, float]]
    certificate: ClassVar[str] = "sampled"
    designs: ClassVar[dict[str, Any]] = {}
    workspaces: ClassVar[dict[str, Any]] = {}
    formulations: ClassVar[tuple[str, ...]] = ("lagrange", "newton-euler")
    default_formulation: ClassVar[str] = "lagrange"
    default_design: ClassVar[str] = ""  # the named design a command takes without --design ("" = the first)
    bounds_source: ClassVar[str] = ""  # where the variables' default bounds come from ("eq. 32")
    path_shift_z: ClassVar[float] = 0.0  # m that SPEC's circle and polygon are raised by for this robot
    fk_modes: ClassVar[bool] = False  # fk offers every assembly mode (fk_all, a mode to follow)
    task_sized: ClassVar[bool] = False  # sizing for a task sets task_variables from it by default
    # m of stroke (travel) a design sized for a path keeps free at each end, for the tracking error of the
    # robot that will follow it (about the worst error of CTC on SPEC's paths, on a certified design).
    path_reserve: ClassVar[float] = 0.01
    # Each limit's unit ("rad", "m" or "" for s): margins in rad are shown in deg.
    limit_units: ClassVar[dict[str, str]] = {}

    # ------------------------------------------------------------------ sizes of the compiled model's inputs

    @property
    def n_geo(self) -> int:
        """Length of the geometry vector ``geom.vector()`` the compiled model takes."""
        return len(self.geometry.FIELDS)

    @property
    def n_p(self) -> int:
        """Length of the inertia vector ``inertia.vector()``."""
        return len(self.inertia.FIELDS)

    @property
    def library_prefix(self) -> str:
        """How the names of this robot's compiled libraries begin ("rprs_ups" for "rprs_ups_model_lagrange")."""
        return f"rprs_{self.name}"

    @property
    def kinds(self) -> tuple[str, ...]:
        return tuple(j.kind for j in self.joints)

    def batch_of_x(self, X, like=None):
        """The batch of designs of rows X (pop, len(variables)); ``like`` gives the layout (default the robot's)."""
        raise NotImplementedError

    # ------------------------------------------------------------------ kinematics (numpy, vectorised)

    def ik(self, mu, geom, limits=None, check: bool = False):
        """IK of poses (..., 6): an object with ``q`` (..., 6), ``defined`` (..., legs) and ``reachable`` (...)."""
        raise NotImplementedError

    def require_defined(self, mu, geom, what: str = "the model") -> None:
        """Raise ReachError (naming pose, leg and limit) where the IK of a pose is undefined."""
        raise NotImplementedError

    def jacobian(self, mu, geom) -> np.ndarray:
        """J = dq/dmu, (..., 6, 6); ReachError where the IK is undefined."""
        raise NotImplementedError

    def singularity_measure(self, mu, geom) -> np.ndarray:
        """s(mu), shape (...); a batch of designs gives (pop, npts)."""
        raise NotImplementedError

    def margins(self, mu, geom, limits=None, singularity: bool = True) -> dict[str, np.ndarray]:
        """Named margins (positive where met) for poses (..., 6), or (npts, 6) against a batch.

        Keys are the robot's own (per leg, per pair of legs, or per pose); ``worst_margin``
        collapses them to one per limit of ``limit_names``, and ``per_leg_worst`` to one per
        limit and leg (``leg_axis``). Never NaN.
        """
        raise NotImplementedError

    def worst_margin(self, m: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """One margin per limit of ``limit_names``, shape (...)."""
        raise NotImplementedError

    def per_leg_worst(self, m: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Margins per limit and leg (..., legs), for the limits that belong to one leg."""
        raise NotImplementedError

    def check_pose(self, mu, geom, limits=None):
        """One pose against every limit: a ``PoseReport`` with its violations (each naming leg, limit, value)."""
        raise NotImplementedError

    def fk_residual(self, mu, q, geom):
        """IK(mu) - q (6,) and J = dq/dmu (6, 6) at one pose (floats): what Newton needs for ``fk``."""
        raise NotImplementedError

    def fk(self, q, geom, start=None, tol: float = 1e-12, max_iter: int = 50):
        """Forward kinematics: Newton on IK(mu) = q from ``start`` (default ``home(geom)``), backtracking.

        A robot with closed forms (the 3-RPRS's every assembly mode) overrides this.

        Returns
        -------
        FKResult: mu (6,), q, iterations, residual (max |IK(mu) - q|), s at mu.

        Raises
        ------
        FKError
            Joints not finite, a singular J on the way, or no convergence within max_iter.
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise FKError(f"FK takes six finite joint values, got {q.tolist() if q.size <= 12 else q.shape}")
        try:
            mu = np.array(self.home(geom) if start is None else start, dtype=float)
        except ValueError as e:
            raise FKError(f"FK has no start pose: {e}") from None
        if mu.shape != (6,) or not np.all(np.isfinite(mu)):
            raise FKError(f"FK start must be one finite pose of six entries, got {mu.tolist()}")
        F, J = self.fk_residual(mu, q, geom)
        err = float(np.max(np.abs(F)))
        for it in range(max_iter + 1):
            if err <= tol:
                return FKResult(mu, q.copy(), it, err, float(self.singularity_measure(mu, geom)))
            if it == max_iter:
                break
            if not np.all(np.isfinite(J)) or np.linalg.cond(J) > 1e12:
                raise FKError(f"J is singular at iteration {it} (pose {np.round(mu, 6).tolist()}): no Newton step")
            step = np.linalg.solve(J, F)
            # Backtrack until the residual drops, so that a far start cannot jump to another mode's side.
            t = 1.0
            while True:
                trial = mu - t * step
                F_t, J_t = self.fk_residual(trial, q, geom)
                err_t = float(np.max(np.abs(F_t)))
                if np.isfinite(err_t) and err_t < err:
                    break
                if t < 1e-6:
                    raise FKError(
                        f"FK stalled at iteration {it}: no Newton step lowers the residual {err:.3g} "
                        "(no pose with these joints near the start)"
                    )
                t /= 2
            mu, F, J, err = trial, F_t, J_t, err_t
        raise FKError(f"FK did not converge in {max_iter} Newton steps: residual {err:.3g} above {tol:.3g}")

    def home(self, geom) -> np.ndarray:
        """The pose the robot rests at and its models are laid out at, (6,)."""
        raise NotImplementedError

    def workspace_orientations(self, name: str) -> np.ndarray | None:
        """The orientations (rows of [alpha, beta, gamma], rad) a named workspace is held at, or None (level)."""
        return None

    # ------------------------------------------------------------------ certification and sizing

    def exact_box_margins(self, geom, box, angles, limits=None) -> dict:
        """Worst margins over a box at one orientation (rad), for the limits that have a closed form.

        A dict limit -> (margin, pose (6,), leg or None); the limits it leaves out are certified
        by the generic dense scan, refined at every local minimum (``design.workspace``).
        """
        return {}

    def design_margins(self, X, limits=None) -> dict[str, np.ndarray]:
        """Margins of constraints on the design itself (not on a pose), (pop,) each; {} when none."""
        return {}

    task_variables: ClassVar[tuple[str, ...]] = ()

    def sized_for_poses(self, X, poses, limits=None) -> np.ndarray:
        """Designs X (pop, len(variables)) with the ``task_variables`` set from the poses (n, 6).

        For a task, these variables (the 3-RPRS's d_max, the 6-UPS's L_min and stroke) are the
        least the poses need, plus the limits' stroke reserve; the optimiser searches the others.
        """
        return np.asarray(X, dtype=float)

    # ------------------------------------------------------------------ dynamics (CasADi, built once)

    def symbolic_geometry(self, geo, layout):
        """An object with the geometry's attributes as CasADi expressions of the vector ``geo``."""
        raise NotImplementedError

    def ik_sx(self, mu, sgeom):
        """q as a CasADi column (6) of the pose mu (an SX column) and a ``symbolic_geometry``."""
        raise NotImplementedError

    def bodies(self, sgeom, mu, p):
        """The moving bodies as an object with ``particles()`` -> [(mass, point)], ``rotations()`` ->
        [(R, I 3x3 in the body frame)] and ``weights()`` -> [(mass, point)] (CasADi expressions of mu)."""
        raise NotImplementedError

    def formulation(self, name: str, sgeom, mu, dmu, p):
        """A robot's own formulation of (M, g, C mu_dot), for names beyond the generic ones; None otherwise."""
        return None

    # ------------------------------------------------------------------ simulation

    def guard(self, mu: np.ndarray, geom):
        """First sample (n, 6) where the mechanism stops being physical: (index, leg, cause, value) or None.

        Only the robot's own causes (an IK undefined, an end stop); the harness adds the
        rest (a state not finite, the forward singularity crossed, an effort beyond bound).
        """
        raise NotImplementedError

    def mjcf(self, geom, inertia, timestep: float = 1e-3, **options) -> str:
        """The MJCF model of a design: each leg's actuated joint named as in ``joints``, the platform a
        free body named "platform", each leg closed by an equality constraint. ``options`` are the
        robot's own (e.g. ``axial``, the leg parts' axial inertia MuJoCo needs positive, kg m^2)."""
        raise NotImplementedError

    def mjcf_notes(self, geom, inertia) -> list[str]:
        """What the MJCF file of a design changes from the model, one line each (for its comment)."""
        return []

    def set_pose(self, model, data, geom, mu, dmu=None) -> None:
        """Assemble the MuJoCo model at mu (and rates dmu), then ``mj_forward``."""
        raise NotImplementedError

    def mujoco_rates(self, geom, mu) -> np.ndarray:
        """Phi(mu): mu_dot -> MuJoCo's qvel in its own dof order (nv x 6)."""
        raise NotImplementedError

    def design_text(self, geom) -> str:
        """One line naming the design, for generated code and reports."""
        return f"{self.title}: " + ", ".join(f"{v.name} = {getattr(geom, v.name):.6g} {v.unit}" for v in self.variables)


def robots() -> dict[str, Robot]:
    """Every robot of ``rprs.dynamics.robots``, by name: each module there that defines ROBOT."""
    return dict(_found())


def _found() -> tuple[tuple[str, Robot], ...]:
    global _cache
    if _cache is None:
        pkg = importlib.import_module("rprs.dynamics.robots")  # the package, not rprs.dynamics.robots()

        found = []
        for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda i: i.name):
            mod = importlib.import_module(f"{pkg.__name__}.{info.name}")
            robot = getattr(mod, "ROBOT", None)
            if isinstance(robot, Robot):
                found.append((robot.name, robot))
        _cache = tuple(found)
    return _cache


_cache: tuple[tuple[str, Robot], ...] | None = None
DEFAULT = "rprs"


def get(name: str | Robot = DEFAULT) -> Robot:
    """The robot of that name (a robot itself passes through); the error lists the robots there are."""
    if isinstance(name, Robot):
        return name
    found = robots()
    if name not in found:
        raise ValueError(f"unknown robot {name!r}; choose one of {', '.join(found)}")
    return found[name]


def robot_of(geom) -> Robot:
    """The robot a design (a geometry or a batch of them) belongs to."""
    return get(getattr(geom, "robot_name", DEFAULT))


def ik(mu, geom, limits=None, check: bool = False):
    """Inverse kinematics of any robot's design (``Robot.ik``): an object with ``q``, ``defined`` and ``reachable``."""
    return robot_of(geom).ik(mu, geom, limits, check)


def fk(q, geom, start=None):
    """Forward kinematics of any robot's design (``Robot.fk``): the pose ``mu`` of the joint coordinates q."""
    return robot_of(geom).fk(q, geom, start)


def reach(mu, geom, limits=None):
    """Whether a design takes a pose, against every limit of its robot (``Robot.check_pose``): a report with
    ``reachable`` and its ``violations`` (each naming the leg, the limit and the value)."""
    return robot_of(geom).check_pose(mu, geom, limits)


__all__ = [
    "Robot",
    "Variable",
    "Joint",
    "FKError",
    "FKResult",
    "robots",
    "get",
    "robot_of",
    "DEFAULT",
    "ik",
    "fk",
    "reach",
]
