"""One run harness for every plant and every robot: ``simulate(path, controller, geom, plant=...)``.

The harness does the preparation once and the same way for every plant: the
references, the noise and disturbances (SPEC section 5, chunk by chunk), the start at
rest, the guard, the metrics and the result. A plant (``plants.Plant``: the task-space
model, ``plants.CasadiPlant``, or MuJoCo's closed chain, ``mujoco_plant.MujocoPlant``) only
advances a chunk of control steps; the harness finds it by name in ``plants.PLANT_TYPES``
(MuJoCo is imported only for a run on it). The robot comes from the design (``robot_of(geom)``).

Runs too long to hold in memory stream to a CSV file chunk by chunk (``out=``), with
the same numbers and the same summary.
"""

from __future__ import annotations

import math
import re
import time

import numpy as np

from rprs.dynamics.params import DESIGNS, Friction, Geometry
from rprs.dynamics.pose import ReachError
from rprs.dynamics.robot import robot_of
from rprs.util.files import staged_result
from rprs.util.runtime import interrupted

from . import stop as rule
from .disturbances import Disturbances, Noise
from .laws import NAME, TS, ControlLaw, check_period, law_named
from .plants import LOOPS, PLANT_TYPES, LawInputs, PlantOptions, plant_type
from .results import GuardStop, RunStats, SimulationResult, table_columns
from .stop import RHO_LIMIT

PLANTS = tuple(PLANT_TYPES)  # the plants' names: ("casadi", "mujoco")
# Bytes a step of an in-memory run holds (references, noise, outputs), for the memory bound.
BYTES_PER_STEP = 8 * (18 + 12 + 6 + 12 + 6 * 5 + 2)


def memory_budget() -> int:
    """Bytes an in-memory run may use: half of what the machine has available now."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024 // 2
    except OSError:
        pass
    return 4 * 2**30


def _leg_of(joint_name: str) -> int:
    """The leg a joint belongs to, from the number its name ends with ("theta2", "d2" -> 2; "L5" -> 5); 0 if none."""
    m = re.search(r"(\d+)$", joint_name)
    return int(m[1]) if m else 0


def guard(mu: np.ndarray, geom, s=None, s0=None, rho=None, rho_limit=None):
    """First sample where the mechanism stops being physical, as (index, leg, cause, value), or None.

    Always: the state is not finite, or the robot's own causes (``robot.guard``: for the 3-RPRS
    the IK undefined, a joint on the axis, a stroke end stop; for the 6-UPS a travel end stop).
    For a joint-actuated plant (given s, s0, rho and rho_limit) also the stop rule of
    ``stop.stops``: s has changed sign since the start (the forward singularity was crossed) or
    a joint effort passed rho_limit (or is not finite).
    """
    robot = robot_of(geom)
    first = None

    def hit(k, leg, cause, value):
        nonlocal first
        if first is None or k < first[0]:
            first = (int(k), int(leg), cause, float(value))

    finite = np.all(np.isfinite(mu), axis=1)
    n = len(mu) if finite.all() else int(np.argmin(finite))  # rows up to the first that is not finite
    if n < len(mu):
        hit(n, 0, "numerical blow-up: the state is not finite", math.nan)
    own = robot.guard(mu[:n], geom) if n else None
    if own is not None:
        hit(*own)
    if s0 is not None:
        crossed = np.flatnonzero(rule.crossed(s, s0))
        if len(crossed):
            k = crossed[0]
            hit(
                k,
                0,
                f"forward singularity crossed: s(mu) changed sign (s = {s[k]:.3g}); the joint efforts "
                "cannot hold the platform here",
                s[k],
            )
        big = np.flatnonzero(rule.NUMPY_RULE.any_joint(rule.beyond(rho, rho_limit)))
        if len(big):
            k = big[0]
            j = int(np.nanargmax(np.where(np.isfinite(rho[k]), np.abs(rho[k]), np.inf)))
            joint = robot.joints[j].name
            hit(
                k,
                _leg_of(joint),
                f"joint effort |rho_{joint}| above {rho_limit:g}: the forward singularity is near "
                f"(s = {s[k]:.3g}); no joint effort can hold the platform there",
                abs(rho[k, j]),
            )
    return first


def simulate(
    path,
    controller: str | ControlLaw = "pc",
    geom: Geometry = DESIGNS["paper-W3"],
    *,
    plant="casadi",
    duration: float | None = None,
    estimate_scale: float = 0.9,
    inertia=None,
    payload: float = 0.0,
    friction: Friction = Friction(),
    disturbances: Disturbances = Disturbances(),
    seed: int = 0,
    gains=None,
    constant_disturbance=None,
    Ts: float = TS,
    compiled: bool = True,
    rho_limit: float | None = None,
    out=None,
    progress=None,
    limits=None,
    law=None,
    mujoco_loop: str = "auto",
) -> SimulationResult:
    """Run one closed loop from rest at mu_r(0).

    Parameters
    ----------
    path : a callable t -> (mu_r, dmu_r, ddmu_r), e.g. rprs.dynamics.paths.Circle()
    controller : the control law: a ``laws.ControlLaw`` (a user's own), or the name of one of the
        paper's, "ctc", "pcwo" or "pc" (``laws.LAWS``)
    geom : the design, any robot's (its robot comes from it; default the 3-RPRS's paper-W3)
    plant : a name of ``plants.PLANT_TYPES``, "casadi" (the task-space model) or "mujoco" (the
        closed chain, driven through its joints; it stops at a forward-singularity crossing), or
        a plant factory (an object with ``from_options``, see ``plants.PlantType``)
    duration : s; default the path's own
    estimate_scale : every mass and inertia the controller believes in, times this
    inertia : the true plant's masses and inertias, the robot's inertia dataclass (default its
        own defaults: Table 2 for the 3-RPRS, SPEC section 10's bodies for the 6-UPS)
    payload : kg at P, carried by the true plant only
    friction : ``params.Friction``; each joint takes its kind's viscous and Coulomb terms
    disturbances : which of SPEC's disturbances are on (Disturbances.off() is deterministic mode)
    seed : seeds the one Generator of every random draw
    gains : the law's parameters: None (its defaults; Table 3 for the paper's laws), a mapping of
        parameter names to values, or ``laws.Gains`` (``ControlLaw.values``)
    constant_disturbance : (6,) effort added at every step, N and N m (for observer tests)
    Ts : control period, s (SPEC: 1 ms); another value compiles another loop
    rho_limit : joint effort (N m or N) at which a joint-actuated plant stops; default
        ``stop.RHO_LIMIT`` (1e5)
    out : a CSV file to stream the time series to, chunk by chunk: the result then holds
        the metrics only, and the run's length is not bounded by memory. A run the guard
        stops writes ``rprs.util.files.incomplete_name(out)`` instead and leaves ``out`` as it was
        (``SimulationResult.csv`` says where the rows went); an interrupted one writes nothing
    progress : called with (steps done, steps in all) after each chunk
    limits : the robot's reach limits the design margins are reported against (default its own)
    law : an external control law in place of the compiled one (e.g. the exported C of
        ``rprs.control.exported.load_law``): an object with ``reset()`` and
        ``step(mu_m, dmu_m, ref) -> (tau_c, eta_hat)``; everything else is unchanged. An exported
        law runs inside the compiled loop of either plant (``c_calls``); another object is stepped
        from Python
    mujoco_loop : how plant="mujoco" runs its control periods: "auto" (in C, else in Python
        with a one-line message), "c" (in C, or RuntimeError) or "python"; the same numbers
        either way (see ``mujoco_plant.MujocoPlant``)

    Returns
    -------
    SimulationResult
        Its rho is the law's joint command J(mu_m)^-T tau_c at the measured pose on every plant
        (``results.RHO_DOC``).

    Raises
    ------
    ReachError
        When mu_r(0) is not a physical pose of the design (for the 3-RPRS: the IK is undefined,
        a joint is on the axis, or a stroke is beyond its end; for the 6-UPS a leg beyond its travel).
    ValueError
        For bad arguments (an inertia or limits of another robot than the design's among them),
        and for a run that would not fit in memory without ``out``.
    """
    robot = robot_of(geom)
    inertia = robot.inertia() if inertia is None else inertia
    limits = robot.limits() if limits is None else limits
    for what, value, want in (("inertia", inertia, robot.inertia), ("limits", limits, robot.limits)):
        if not isinstance(value, want):
            raise ValueError(f"{what}: a design of the {robot.title} takes {want.__name__}, got {type(value).__name__}")
    # An external law is its own: the run's controller only names it.
    control = law_named(controller) if law is None else None
    name = _external_name(controller) if control is None else control.name
    n = _checked_steps(path, name, duration, Ts, mujoco_loop, law, streamed=out is not None)
    factory = plant_type(plant) if isinstance(plant, str) else plant
    plant_inertia = inertia.with_payload(payload)
    p_hat = inertia.scaled(estimate_scale).vector()
    params = np.zeros(0) if control is None else control.vector(gains)
    inputs = LawInputs(geom.vector(), p_hat, params, Ts, control)
    inertia.warn_if_not_rigid()
    mu0 = _start_pose(path, geom, limits)
    rho_limit = RHO_LIMIT if rho_limit is None else rho_limit
    options = PlantOptions(compiled, rho_limit, law, mujoco_loop)
    the_plant = factory.from_options(geom, plant_inertia, friction, inputs, options)
    the_plant.start(mu0)
    stats = RunStats(geom, limits)
    noise = Noise(disturbances, seed, n, the_plant.chunk, Ts)
    const = None if constant_disturbance is None else np.asarray(constant_disturbance, dtype=float)

    def run(keep):
        return _run_chunks(path, the_plant, noise, const, stats, geom, n, Ts, rho_limit, progress, keep)

    started = time.perf_counter()
    parts: list = []
    csv = None
    if out is None:
        stop, plant_info = run(parts.append)
    else:  # a run the guard stops is no result: its rows go beside out, which stays as it was
        with staged_result(out) as staged, open(staged.tmp, "w") as f:
            stop, plant_info = run(_csv_writer(f, robot))
            staged.complete = stop is None
        csv = str(staged.path)
    info = {
        "estimate_scale": estimate_scale,
        "payload": payload,
        "seed": seed,
        "disturbances": disturbances,
        "gains": gains,
        "law": control,
        "Ts": Ts,
        **(plant_info or {}),
    }
    return SimulationResult(
        stats,
        name,
        getattr(path, "name", "path"),
        the_plant.name,
        stop=stop,
        seconds=time.perf_counter() - started,
        info=info,
        csv=csv,
        **(_series(parts) if out is None else {}),
    )


def _checked_steps(path, controller, duration, Ts, mujoco_loop, law, streamed) -> int:
    """The run's number of control steps, after the checks that need no model (ValueError if one fails)."""
    if mujoco_loop not in LOOPS:
        raise ValueError(f"mujoco_loop must be one of {', '.join(LOOPS)}, got {mujoco_loop!r}")
    check_period(Ts)
    duration = path.duration if duration is None else duration
    if not (math.isfinite(duration) and duration >= Ts):
        raise ValueError(f"duration must be at least one control period ({Ts:g} s), got {duration}")
    n = int(round(duration / Ts))
    if not streamed and n * BYTES_PER_STEP > memory_budget():
        raise ValueError(
            f"a run of {duration:g} s ({n} steps) needs {n * BYTES_PER_STEP / 2**30:.1f} GiB in "
            f"memory, more than half of what is available ({memory_budget() / 2**30:.1f} GiB); "
            "stream it to disk instead (--out DIR, or out= a CSV file)"
        )
    if law is not None:
        # An exported law carries its own controller and period: running it at another would be another law.
        theirs = getattr(law, "controller", controller)
        if theirs != controller:
            raise ValueError(f"the external law is the {theirs} law, but the run asks for {controller}")
        if not math.isclose(getattr(law, "Ts", Ts), Ts, rel_tol=1e-12):
            raise ValueError(f"the external law was built for Ts = {law.Ts:g} s, but the run steps at Ts = {Ts:g} s")
    return n


def _external_name(controller) -> str:
    """The name of the law a run with an external law labels its result with (ValueError if it is none)."""
    if isinstance(controller, ControlLaw):
        return controller.name
    if isinstance(controller, str) and NAME.fullmatch(controller):
        return controller
    raise ValueError(f"controller must name the external law (a law's name or a ControlLaw), got {controller!r}")


def _start_pose(path, geom, limits) -> np.ndarray:
    """mu_r(0), or ReachError (leg, limit, value, bound) when the design cannot take it."""
    mu0 = path(np.zeros(1))[0][0]
    start_hit = guard(mu0[None], geom)
    if start_hit is not None or not np.all(np.isfinite(mu0)):
        report = robot_of(geom).check_pose(mu0, geom, limits) if np.all(np.isfinite(mu0)) else None
        if report is None or not report.violations:
            raise ValueError(f"the path's start pose is not physical: {start_hit[2] if start_hit else mu0}")
        raise ReachError(report.violations, mu0, prefix="the path's start pose mu_r(0): ")
    return mu0


def _run_chunks(path, plant, noise, const, stats, geom, n, Ts, rho_limit, progress, keep):
    """Advance the plant chunk by chunk until n steps or a stop; each chunk's records go to ``keep``.

    Returns the stop (a GuardStop, or None) and the plant's last info.
    """
    stop, info = None, None
    act = plant.joint_actuated
    s0 = None
    for a in range(0, n, plant.chunk):
        if interrupted():  # a SIGTERM whose KeyboardInterrupt was swallowed (in a destructor, in C): stop here
            raise KeyboardInterrupt("interrupted")
        b = min(a + plant.chunk, n)
        t = np.arange(a, b) * Ts
        mu_r, dmu_r, ddmu_r = path(t)
        n_mu, n_dmu, dist = noise.chunk(a, b)
        if const is not None:
            dist = dist + const
        res = plant.advance(np.concatenate([mu_r, dmu_r, ddmu_r], axis=1), np.concatenate([n_mu, n_dmu], axis=1), dist)
        info = res.info
        m = len(res.mu)
        if s0 is None and m:
            s0 = res.s[0]
        hit = guard(res.mu, geom, res.s if act else None, s0 if act else None, res.rho if act else None, rho_limit)
        if hit is not None:
            k, leg, cause, value = hit
            stop = GuardStop(float(t[k]), leg, cause, value)
            m = k
        piece = (t[:m], mu_r[:m], res.mu[:m], res.dmu[:m], res.tau[:m], res.eta[:m], res.rho[:m], res.s[:m])
        stats.update(piece[0], piece[1], piece[2], piece[6], piece[7])
        keep(piece)
        if progress:
            progress(a + m, n)
        if stop is not None or res.stopped is not None:
            if stop is None:  # the plant stopped itself where the guard sees nothing: say so
                stop = GuardStop(float(t[m - 1]) if m else a * Ts, 0, "the plant stopped", math.nan)
            break
    return stop, info


SERIES = ("t", "mu_r", "mu", "dmu", "tau", "eta", "rho", "s")


def _series(parts: list) -> dict:
    """The kept chunks' records, joined into one array per series."""
    return {
        nm: np.concatenate([p[i] for p in parts]) if parts else np.empty((0,) if i in (0, 7) else (0, 6))
        for i, nm in enumerate(SERIES)
    }


def _csv_writer(f, robot):
    """A ``keep`` that appends each chunk's rows to the open CSV file f, the header first (so that a run
    stopped at its first sample still leaves a CSV with its header, as an in-memory run's would)."""
    from rprs.dynamics.numtext import format_rows

    header = [True]

    def write(piece) -> None:
        if len(piece[0]) or header[0]:
            t, mu_r, mu, _, tau, eta, rho, s = piece
            cols = table_columns(t, mu_r, mu, tau, eta, rho, s, robot)
            if header[0]:
                f.write(",".join(cols) + "\n")
            f.write(format_rows(np.column_stack(list(cols.values()))))  # as SimulationResult.to_csv writes
            header[0] = False

    return write


__all__ = ["simulate", "guard", "PLANTS", "RHO_LIMIT", "memory_budget"]
