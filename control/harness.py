"""One run harness for every plant: ``simulate(path, controller, geom, plant=...)``.

The harness does the preparation once and the same way for every plant: the
references, the noise and disturbances (SPEC section 5, chunk by chunk), the start at
rest, the guard, the metrics and the result. A plant (``plants.CasadiPlant``,
``mujoco_plant.MujocoPlant``) only advances a chunk of control steps.

Runs too long to hold in memory stream to a CSV file chunk by chunk (``out=``), with
the same numbers and the same summary.
"""

from __future__ import annotations

import math
import time

import numpy as np

from rprs.dynamics import kinematics as kin
from rprs.dynamics.params import DESIGNS, TABLE2, Friction, Geometry, Inertia, ReachLimits
from rprs.files import staged_result
from rprs.runtime import interrupted

from .disturbances import Disturbances, Noise
from .laws import CONTROLLERS, TS, Gains
from .plants import CasadiPlant, LawInputs
from .results import GuardStop, RunStats, SimulationResult, table_columns

PLANTS = ("casadi", "mujoco")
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


def guard(mu: np.ndarray, geom: Geometry, s=None, s0=None, rho=None, rho_limit=None):
    """First sample where the mechanism stops being physical, as (index, leg, cause, value), or None.

    Always: the IK is undefined, a joint is on the axis, a stroke end stop is hit, or the
    state is not finite. For a joint-actuated plant (given s0, rho and rho_limit) also: s
    has changed sign since the start (the forward singularity was crossed) or a joint
    effort passed rho_limit.
    """
    first = None

    def hit(k, leg, cause, value):
        nonlocal first
        if first is None or k < first[0]:
            first = (int(k), int(leg), cause, float(value))

    finite = np.all(np.isfinite(mu), axis=1)
    if not finite.all():
        hit(int(np.argmin(finite)), 0, "numerical blow-up: the state is not finite", math.nan)
    sol = kin.ik(np.where(finite[:, None], mu, 0.0), geom)
    checks = (
        (~sol.defined & (sol.rho > 1e-9), np.abs(sol.h), "IK undefined: |C_z - delta| >= l"),
        (sol.rho <= 1e-9, sol.rho, "spherical joint on the axis: rho = 0"),
        (sol.d < 0, sol.d, "stroke end stop: d < 0"),
        (sol.d > geom.d_max, sol.d, f"stroke end stop: d > d_max = {geom.d_max:g} m"),
    )
    for bad, value, cause in checks:
        where = np.argwhere(bad & finite[:, None])
        if len(where):
            k, leg = where[0]
            hit(k, leg + 1, cause, value[k, leg])
    if s0 is not None:
        crossed = np.flatnonzero(s * s0 < 0)
        if len(crossed):
            k = crossed[0]
            hit(
                k,
                0,
                f"forward singularity crossed: s(mu) changed sign (s = {s[k]:.3g}); the joint efforts "
                "cannot hold the platform here",
                s[k],
            )
        big = np.flatnonzero(~np.all(np.abs(rho) <= rho_limit, axis=1))
        if len(big):
            k = big[0]
            j = int(np.nanargmax(np.where(np.isfinite(rho[k]), np.abs(rho[k]), np.inf)))
            joint = ("theta", "d")[j // 3] + str(j % 3 + 1)
            hit(
                k,
                j % 3 + 1,
                f"joint effort |rho_{joint}| above {rho_limit:g}: the forward singularity is near "
                f"(s = {s[k]:.3g}); no joint effort can hold the platform there",
                abs(rho[k, j]),
            )
    return first


def _make_plant(plant, geom, inertia, friction, law, compiled, rho_limit, external=None, mujoco_loop="auto"):
    if plant == "casadi":
        return CasadiPlant(geom, inertia, friction, law, compiled, external)
    if external is not None:
        raise ValueError("an external control law (law=) runs on the task-space plant only (plant='casadi')")
    if plant == "mujoco":
        from .mujoco_plant import MujocoPlant

        return MujocoPlant(geom, inertia, friction, law, rho_limit, mujoco_loop)
    raise ValueError(f"plant must be one of {', '.join(PLANTS)}, got {plant!r}")


def simulate(
    path,
    controller: str = "pc",
    geom: Geometry = DESIGNS["paper-W3"],
    *,
    plant: str = "casadi",
    duration: float | None = None,
    estimate_scale: float = 0.9,
    inertia: Inertia = TABLE2,
    payload: float = 0.0,
    friction: Friction = Friction(),
    disturbances: Disturbances = Disturbances(),
    seed: int = 0,
    gains: Gains = Gains(),
    constant_disturbance=None,
    Ts: float = TS,
    compiled: bool = True,
    rho_limit: float | None = None,
    out=None,
    progress=None,
    limits: ReachLimits = ReachLimits(),
    law=None,
    mujoco_loop: str = "auto",
) -> SimulationResult:
    """Run one closed loop from rest at mu_r(0).

    Parameters
    ----------
    path : a callable t -> (mu_r, dmu_r, ddmu_r), e.g. rprs.dynamics.paths.Circle()
    controller : "ctc", "pcwo" or "pc"
    plant : "casadi" (the task-space model) or "mujoco" (the closed chain, driven through
        its joints; it stops at a forward-singularity crossing)
    duration : s; default the path's own
    estimate_scale : every mass and inertia the controller believes in, times this
    inertia : the true plant's masses and inertias (Table 2 by default)
    payload : kg at P, carried by the true plant only
    disturbances : which of SPEC's disturbances are on (Disturbances.off() is deterministic mode)
    seed : seeds the one Generator of every random draw
    constant_disturbance : (6,) effort added at every step, N and N m (for observer tests)
    Ts : control period, s (SPEC: 1 ms); another value compiles another loop
    rho_limit : joint effort (N m or N) at which a joint-actuated plant stops; default 1e5
    out : a CSV file to stream the time series to, chunk by chunk: the result then holds
        the metrics only, and the run's length is not bounded by memory. A run the guard
        stops writes ``rprs.files.incomplete_name(out)`` instead and leaves ``out`` as it was
        (``SimulationResult.csv`` says where the rows went); an interrupted one writes nothing
    progress : called with (steps done, steps in all) after each chunk
    law : an external control law in place of the built-in one (e.g. the exported C of
        ``rprs.control.export.load_law``): an object with ``reset()`` and
        ``step(mu_m, dmu_m, ref) -> (tau_c, eta_hat)``; everything else is unchanged
    mujoco_loop : how plant="mujoco" runs its control periods: "auto" (in C, else in Python
        with a one-line message), "c" (in C, or RuntimeError) or "python"; the same numbers
        either way (see ``mujoco_plant.MujocoPlant``)

    Raises
    ------
    ReachError
        When mu_r(0) is not a physical pose of the design (the IK is undefined, a joint is
        on the axis, or a stroke is beyond its end).
    ValueError
        For bad arguments, and for a run that would not fit in memory without ``out``.
    """
    n = _checked_steps(path, controller, duration, Ts, mujoco_loop, law, streamed=out is not None)
    plant_inertia = inertia.with_payload(payload)
    inputs = LawInputs(geom.vector(), inertia.scaled(estimate_scale).vector(), gains.vector(controller), Ts)
    inertia.warn_if_not_rigid()
    mu0 = _start_pose(path, geom, limits)
    rho_limit = 1e5 if rho_limit is None else rho_limit
    the_plant = _make_plant(plant, geom, plant_inertia, friction, inputs, compiled, rho_limit, law, mujoco_loop)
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
            stop, plant_info = run(_csv_writer(f))
            staged.complete = stop is None
        csv = str(staged.path)
    info = {
        "estimate_scale": estimate_scale,
        "payload": payload,
        "seed": seed,
        "disturbances": disturbances,
        "gains": gains,
        "Ts": Ts,
        **(plant_info or {}),
    }
    return SimulationResult(
        stats,
        controller,
        getattr(path, "name", "path"),
        plant,
        stop=stop,
        seconds=time.perf_counter() - started,
        info=info,
        csv=csv,
        **(_series(parts) if out is None else {}),
    )


def _checked_steps(path, controller, duration, Ts, mujoco_loop, law, streamed) -> int:
    """The run's number of control steps, after the checks that need no model (ValueError if one fails)."""
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}, got {controller!r}")
    from .mujoco_plant import LOOPS

    if mujoco_loop not in LOOPS:
        raise ValueError(f"mujoco_loop must be one of {', '.join(LOOPS)}, got {mujoco_loop!r}")
    if not (math.isfinite(Ts) and 1e-6 <= Ts <= 0.1):
        raise ValueError(f"Ts must be a control period within [1 us, 100 ms], got {Ts}")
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


def _start_pose(path, geom: Geometry, limits: ReachLimits) -> np.ndarray:
    """mu_r(0), or ReachError (leg, limit, value, bound) when the design cannot take it."""
    mu0 = path(np.zeros(1))[0][0]
    start_hit = guard(mu0[None], geom)
    if start_hit is not None or not np.all(np.isfinite(mu0)):
        report = kin.check_pose(mu0, geom, limits) if np.all(np.isfinite(mu0)) else None
        if report is None or not report.violations:
            raise ValueError(f"the path's start pose is not physical: {start_hit[2] if start_hit else mu0}")
        raise kin.ReachError(report.violations, mu0, prefix="the path's start pose mu_r(0): ")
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


def _csv_writer(f):
    """A ``keep`` that appends each chunk's rows to the open CSV file f, the header first (so that a run
    stopped at its first sample still leaves a CSV with its header, as an in-memory run's would)."""
    from rprs.dynamics.numtext import format_rows

    header = [True]

    def write(piece) -> None:
        if len(piece[0]) or header[0]:
            t, mu_r, mu, _, tau, eta, rho, s = piece
            cols = table_columns(t, mu_r, mu, tau, eta, rho, s)
            if header[0]:
                f.write(",".join(cols) + "\n")
            f.write(format_rows(np.column_stack(list(cols.values()))))  # as SimulationResult.to_csv writes
            header[0] = False

    return write


__all__ = ["simulate", "guard", "PLANTS", "memory_budget"]
