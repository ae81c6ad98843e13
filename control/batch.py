"""Many closed-loop runs that differ only in their parameters, on any executor.

Every run uses the same compiled closed loop (geometry and parameters are inputs), so a
worker process loads the cached library once and serves any run. Pass any
``concurrent.futures.Executor``: only ``submit`` is used. By default a process pool
over all cores; ``rprs.util.parallel.open_executor`` also gives a Dask cluster's. Before it
fans out, ``run_batch`` runs one control step of each kind of run in this process, so
that the libraries the runs need are loaded here (and a Dask executor ships them).
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass, field, replace

import numpy as np

from rprs.dynamics.params import DESIGNS, Friction, Geometry
from rprs.dynamics.paths import Circle, ReferencePath
from rprs.dynamics.robot import robot_of

from .disturbances import Disturbances
from .harness import simulate
from .laws import TS, Gains


@dataclass(frozen=True)
class RunSpec:
    """One run: everything ``simulate`` needs, plus labels to tell runs apart.

    ``geometry`` is any robot's design; ``inertia`` its true bodies, the robot's inertia dataclass
    (None: the robot's own defaults, Table 2 for the 3-RPRS).
    """

    controller: str = "pc"
    path: ReferencePath = Circle()
    geometry: Geometry = DESIGNS["paper-W3"]
    plant: str = "casadi"
    estimate_scale: float = 0.9
    inertia: object = None
    payload: float = 0.0
    friction: Friction = Friction()
    gains: Gains = Gains()
    disturbances: Disturbances = Disturbances()
    seed: int = 0
    duration: float | None = None
    labels: tuple = ()  # (name, value) pairs, e.g. (("sweep", "payload"), ("value", 1.5))
    keep_every: int = 100  # thin the time series (error norms, pose) to every n-th sample


# RunSpec's fields that are simulate()'s keywords, under the same names.
_SIMULATE_KEYS = (
    "plant",
    "estimate_scale",
    "inertia",
    "payload",
    "friction",
    "gains",
    "disturbances",
    "seed",
    "duration",
)


@dataclass
class RunOutcome:
    """What a batched run returns: its summary and thinned error norms against time."""

    spec: RunSpec
    summary: dict
    t: np.ndarray = field(repr=False)
    position_error: np.ndarray = field(repr=False)
    orientation_error: np.ndarray = field(repr=False)
    mu: np.ndarray = field(repr=False)  # the pose at the same thinned samples

    def row(self) -> dict:
        """The run as one table row: its labels, its design variables (the robot's), its metrics.

        ``peak_rho_rotary_Nm`` and ``peak_rho_prismatic_N`` are the largest peak |rho| over the
        robot's revolute and prismatic joints (None for a robot without joints of that kind).
        """
        s = self.summary
        row = dict(self.spec.labels)
        g = self.spec.geometry
        robot = robot_of(g)

        def peak(kind):
            values = [v for v, k in zip(s["peak_rho"], robot.kinds) if k == kind]
            return max(values) if values else None

        row.update(controller=self.spec.controller, plant=self.spec.plant)
        row.update({v.name: getattr(g, v.name) for v in robot.variables})
        row.update(
            estimate_scale=self.spec.estimate_scale,
            payload=self.spec.payload,
            seed=self.spec.seed,
            kappa_rms_mm=s["kappa_rms_mm"],
            phi_rms_deg=s["phi_rms_deg"],
            completed=s["completed"],
            stop=None if s["stop"] is None else s["stop"]["message"],
            crossings=len(s["singular_crossings"]),
            peak_rho_rotary_Nm=peak("revolute"),
            peak_rho_prismatic_N=peak("prismatic"),
            seconds=s["seconds"],
        )
        return row


def run_one(spec: RunSpec) -> RunOutcome:
    """Run a spec in this process (the unit of work the executors get)."""
    r = simulate(spec.path, spec.controller, spec.geometry, **{k: getattr(spec, k) for k in _SIMULATE_KEYS})
    k = slice(None, None, spec.keep_every)
    assert r.t is not None and r.mu is not None  # held in memory: the run was not streamed to a file
    return RunOutcome(spec, r.summary(), r.t[k], r.position_error[k], r.orientation_error[k], r.mu[k])


def run_batch(
    specs, executor: Executor | None = None, workers: int | None = None, progress: bool = True, on_result=None
) -> list[RunOutcome]:
    """Run every spec; results come back in the order of ``specs``.

    Parameters
    ----------
    executor : any concurrent.futures.Executor (only ``submit`` is used); default a process
        pool of ``workers`` (all cores), or this process when workers is 1
    progress : print runs done, runs left and the time estimate to stderr
    on_result : called with (index, RunOutcome) as each run finishes, e.g. to save it at once,
        so that an interrupt keeps every finished run
    """
    from rprs.util.parallel import PoolExecutor
    from rprs.util.runtime import quiet_worker

    specs = list(specs)
    own = None
    if executor is None:
        workers = workers or os.cpu_count() or 1
        if workers == 1:
            return [_report(i, run_one(s), on_result) for i, s in enumerate(specs)]
    prepare(specs)
    if executor is None:
        assert workers is not None  # set above
        executor = own = PoolExecutor(workers, initializer=quiet_worker)
    out: list = [None] * len(specs)
    start = time.perf_counter()
    tty = sys.stderr.isatty()
    futures = {}
    try:
        futures = {executor.submit(run_one, s): i for i, s in enumerate(specs)}
        for done, fut in enumerate(as_completed(futures), 1):
            i = futures[fut]
            out[i] = _report(i, fut.result(), on_result)
            if progress and (tty or done % max(1, len(specs) // 10) == 0 or done == len(specs)):
                el = time.perf_counter() - start
                eta = el / done * (len(specs) - done)
                line = (
                    f"  runs done {done}/{len(specs)}, left {len(specs) - done}, "
                    f"elapsed {el:.0f} s, about {eta:.0f} s to go"
                )
                print(f"\r{line}   " if tty else line, end="" if tty else "\n", file=sys.stderr, flush=True)
        if progress and tty:
            print(file=sys.stderr)
    except BaseException:
        for f in futures:
            f.cancel()
        raise
    finally:
        if own is not None:
            own.shutdown(wait=False, cancel_futures=True)
    return out


def prepare(specs) -> None:
    """Load in this process the compiled libraries that the runs of ``specs`` need: one step of each kind.

    A kind is what selects a library (the plant, the robot and its layout, whether the
    external disturbance is on); the rest are inputs. A step that fails is left for the
    real run to report.
    """
    import warnings

    from rprs.util.runtime import quiet_worker

    kinds: dict[tuple, RunSpec] = {}
    for s in specs:
        key = (s.plant, robot_of(s.geometry).name, tuple(s.geometry.layout), bool(s.disturbances.external))
        kinds.setdefault(key, s)
    for s in kinds.values():
        try:
            with warnings.catch_warnings():  # as quiet as the workers are
                quiet_worker()
                run_one(replace(s, duration=TS, keep_every=1))
        except Exception:  # noqa: BLE001 - the run itself says what is wrong with it
            pass


def _report(i, outcome, on_result):
    if on_result is not None:
        on_result(i, outcome)
    return outcome


__all__ = ["RunSpec", "RunOutcome", "run_one", "run_batch", "prepare"]
