"""Many closed-loop runs that differ only in their parameters, spread over all cores.

Every run uses the same compiled closed loop (parameters are inputs), so a worker
process loads the cached library once and serves any run. Pass any
``concurrent.futures.Executor`` (a Dask or Ray executor works unchanged); by default
a process pool over all cores.
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field

import numpy as np

from dynamics.params import DESIGNS, Geometry

from .paths import Circle
from .simulate import Disturbances, Gains, simulate


@dataclass(frozen=True)
class RunSpec:
    """One run: everything ``simulate`` needs, plus labels to tell runs apart."""

    controller: str = "pc"
    path: object = Circle()
    geometry: Geometry = DESIGNS["paper-W3"]
    estimate_scale: float = 0.9
    payload: float = 0.0
    gains: Gains = Gains()
    disturbances: Disturbances = Disturbances()
    seed: int = 0
    duration: float | None = None
    labels: tuple = ()  # (name, value) pairs, e.g. (("sweep", "payload"), ("value", 1.5))
    keep_every: int = 100  # thin the error-norm time series to every n-th sample


@dataclass
class RunOutcome:
    """What a batched run returns: its summary and thinned error norms against time."""

    spec: RunSpec
    summary: dict
    t: np.ndarray = field(repr=False)
    position_error: np.ndarray = field(repr=False)
    orientation_error: np.ndarray = field(repr=False)

    def row(self) -> dict:
        s = self.summary
        row = dict(self.spec.labels)
        row.update(controller=self.spec.controller, estimate_scale=self.spec.estimate_scale,
                   payload=self.spec.payload, seed=self.spec.seed, kappa_rms_mm=s["kappa_rms_mm"],
                   phi_rms_deg=s["phi_rms_deg"], completed=s["completed"], stop=s["stop"],
                   crossings=len(s["singular_crossings"]), seconds=s["seconds"])
        return row


def run_one(spec: RunSpec) -> RunOutcome:
    """Run a spec in this process (the unit of work the executors get)."""
    r = simulate(spec.path, spec.controller, spec.geometry, duration=spec.duration,
                 estimate_scale=spec.estimate_scale, payload=spec.payload, disturbances=spec.disturbances,
                 seed=spec.seed, gains=spec.gains)
    k = slice(None, None, spec.keep_every)
    return RunOutcome(spec, r.summary(), r.t[k], r.position_error[k], r.orientation_error[k])


def _quiet_worker():
    import warnings

    warnings.filterwarnings("ignore", message="platform inertia")


def run_batch(specs, executor: Executor | None = None, workers: int | None = None, progress: bool = True,
              on_result=None) -> list[RunOutcome]:
    """Run every spec; results come back in the order of ``specs``.

    Parameters
    ----------
    executor : any concurrent.futures.Executor; default a process pool of ``workers`` (all cores)
    progress : print runs done, runs left and the time estimate to stderr
    on_result : called with (index, RunOutcome) as each run finishes, e.g. to save it at once,
        so that an interrupt keeps every finished run
    """
    specs = list(specs)
    own = None
    if executor is None:
        workers = workers or os.cpu_count() or 1
        if workers == 1:
            return [_report(i, run_one(s), on_result) for i, s in enumerate(specs)]
        executor = own = ProcessPoolExecutor(workers, initializer=_quiet_worker)
    out: list = [None] * len(specs)
    start = time.perf_counter()
    tty = sys.stderr.isatty()
    try:
        futures = {executor.submit(run_one, s): i for i, s in enumerate(specs)}
        for done, fut in enumerate(as_completed(futures), 1):
            i = futures[fut]
            out[i] = _report(i, fut.result(), on_result)
            if progress and (tty or done % max(1, len(specs) // 10) == 0 or done == len(specs)):
                el = time.perf_counter() - start
                eta = el / done * (len(specs) - done)
                line = (f"  runs done {done}/{len(specs)}, left {len(specs) - done}, "
                        f"elapsed {el:.0f} s, about {eta:.0f} s to go")
                print(f"\r{line}   " if tty else line, end="" if tty else "\n", file=sys.stderr, flush=True)
        if progress and tty:
            print(file=sys.stderr)
    except KeyboardInterrupt:
        for f in futures:
            f.cancel()
        raise
    finally:
        if own is not None:
            own.shutdown(wait=False, cancel_futures=True)
    return out


def _report(i, outcome, on_result):
    if on_result is not None:
        on_result(i, outcome)
    return outcome
