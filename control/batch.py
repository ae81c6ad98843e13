"""Many closed-loop runs that differ only in their parameters, on any executor.

``run_batch`` returns a ``RunList``: the outcomes in the order of their specs, which make one
table (``to_pandas``, a row a run) and plot a metric against a swept label (``plot``).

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
from rprs.util.figures import column_label, legend, new_figure, panel_axes

from .disturbances import Disturbances
from .harness import simulate
from .laws import TS, ControlLaw, law_named
from .results import ERROR_PANELS, draw_error, expand, mark_events


@dataclass(frozen=True)
class RunSpec:
    """One run: everything ``simulate`` needs, plus labels to tell runs apart.

    ``geometry`` is any robot's design; ``inertia`` its true bodies, the robot's inertia dataclass
    (None: the robot's own defaults, Table 2 for the 3-RPRS).
    """

    controller: str | ControlLaw = "pc"  # a law of the paper by name, or a ControlLaw of your own
    path: ReferencePath = Circle()
    geometry: Geometry = DESIGNS["paper-W3"]
    plant: str = "casadi"
    estimate_scale: float = 0.9
    inertia: object = None
    payload: float = 0.0
    friction: Friction = Friction()
    gains: object = None  # the law's parameters (``ControlLaw.values``): None for its defaults, a mapping, or Gains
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

        row.update(controller=law_named(self.spec.controller).name, plant=self.spec.plant)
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

    def row_units(self, labels: dict[str, str] | None = None) -> dict[str, str]:
        """The unit of each column of ``row()`` whose unit is known ("" for text, "1" for a pure number);
        a label's only where ``labels`` (label name -> unit) gives it."""
        known = dict(labels or {})
        row = {name: known[name] for name, _ in self.spec.labels if name in known}
        row.update(controller="", plant="")
        row.update({v.name: v.unit for v in robot_of(self.spec.geometry).variables})
        return row | ROW_UNITS

    def plot(self, what=("errors",), fig=None, *, ax=None, label: str | None = None, marks: bool = True, **kwargs):
        """Draw the run's thinned pose errors against time: |p_r - p| in mm and |o_r - o| in deg, t in s.

        Parameters
        ----------
        what : "errors" (both), or "position_error" or "orientation_error" alone
        fig, ax : a figure to draw in (one this method drew: the run is drawn over it) or the axes to draw
            on, one per panel; default a new pyplot figure (``SimulationResult.plot``)
        label : the run's name in the legend
        marks : mark the forward-singularity crossings (dotted) and a guard stop (dashed, red)
        kwargs : properties of the run's lines (color, lw, ls, ...)

        Returns
        -------
        matplotlib.figure.Figure
        """
        keys = expand(what, {"errors": list(ERROR_PANELS)})
        fig, axes, new = panel_axes(keys, fig, ax, figsize=(8.0, 2.6 * len(keys) + 0.6))
        stop = self.summary["stop"]
        for key, a in zip(keys, axes):
            error = self.position_error if key == "position_error" else self.orientation_error
            draw_error(a, key, self.t, error, label, **kwargs)
            if marks:
                at = None if stop is None else stop["time"]
                mark_events(a, self.summary["singular_crossings"], at, named=key == keys[0])
            if key == keys[0]:
                legend(a)
        if new:
            fig.suptitle(f"{law_named(self.spec.controller).name} on {self.spec.path.name} ({self.spec.plant} plant)")
        return fig


# The units of RunOutcome.row()'s metric columns ("" for text and flags, "1" for a pure number).
ROW_UNITS = {
    "estimate_scale": "1",
    "payload": "kg",
    "seed": "",
    "kappa_rms_mm": "mm",
    "phi_rms_deg": "deg",
    "completed": "",
    "stop": "",
    "crossings": "1",
    "peak_rho_rotary_Nm": "N m",
    "peak_rho_prismatic_N": "N",
    "seconds": "s",
}


class RunList(list):
    """The outcomes of a batch, in the order of their specs: a list of RunOutcome that tabulates and plots
    itself (python-control's ``TimeResponseList``).

    ``label_units`` gives the units of the runs' labels (label name -> unit, e.g. {"value": "kg"}), which
    the labels themselves do not carry: they head ``units`` and the axes of ``plot``.
    """

    def __init__(self, outcomes=(), label_units: dict[str, str] | None = None):
        super().__init__(outcomes)
        self.label_units = dict(label_units or {})

    def where(self, **labels) -> RunList:
        """The runs whose labels (or spec fields: controller, plant, ...) have these values, in order."""

        def value(o, k):
            if k in dict(o.spec.labels):
                return dict(o.spec.labels)[k]
            return law_named(o.spec.controller).name if k == "controller" else getattr(o.spec, k, None)

        return RunList((o for o in self if all(value(o, k) == v for k, v in labels.items())), self.label_units)

    @property
    def units(self) -> dict[str, str]:
        """The unit of each column of ``to_pandas`` whose unit is known (``RunOutcome.row_units``)."""
        out: dict[str, str] = {}
        for o in self:
            out |= o.row_units(self.label_units)
        return out

    def to_pandas(self):
        """One row per run (``RunOutcome.row``), in order; ``df.attrs["units"]`` maps each column to its
        unit where it is known (``units``)."""
        import pandas as pd

        df = pd.DataFrame([o.row() for o in self])
        df.attrs["units"] = {k: u for k, u in self.units.items() if k in df.columns}
        return df

    def plot(
        self,
        x: str = "value",
        y: str = "kappa_rms_mm",
        by: str | None = "controller",
        *,
        ax=None,
        styles: dict | None = None,
        **kwargs,
    ):
        """A metric of the runs against a swept value: a line per group of runs, axes labelled with units.

        Parameters
        ----------
        x, y : columns of ``to_pandas`` (a label, a design variable, a metric), y numeric
        by : the column whose values group the runs into lines (None: one line)
        ax : the axes to draw on (default a new pyplot figure)
        styles : line properties per group (its value -> {color, label, ...})
        kwargs : properties of every line (marker "o" unless given)

        Returns
        -------
        matplotlib.figure.Figure
        """
        import pandas as pd

        if not self:
            raise ValueError("no runs to plot")
        df = self.to_pandas()
        missing = [c for c in (x, y, by) if c is not None and c not in df.columns]
        if missing:
            raise ValueError(f"no column {', '.join(missing)} in the runs' table: choose from {', '.join(df.columns)}")
        if ax is None:
            ax = new_figure((6.0, 4.0)).subplots()
        groups = df.groupby(by, sort=False) if by is not None else [(None, df)]
        for name, g in groups:
            g = g.sort_values(x, kind="stable")
            style = {"marker": "o", "label": None if name is None else str(name)} | kwargs
            style |= (styles or {}).get(name, {})
            ax.plot(g[x], pd.to_numeric(g[y], errors="coerce"), **style)
        units = df.attrs["units"]
        ax.set_xlabel(column_label(x, units.get(x)))
        ax.set_ylabel(column_label(y, units.get(y)))
        ax.grid(alpha=0.3)
        legend(ax)
        return ax.figure


def run_one(spec: RunSpec) -> RunOutcome:
    """Run a spec in this process (the unit of work the executors get)."""
    r = simulate(spec.path, spec.controller, spec.geometry, **{k: getattr(spec, k) for k in _SIMULATE_KEYS})
    k = slice(None, None, spec.keep_every)
    assert r.t is not None and r.mu is not None  # held in memory: the run was not streamed to a file
    return RunOutcome(spec, r.summary(), r.t[k], r.position_error[k], r.orientation_error[k], r.mu[k])


def run_batch(
    specs, executor: Executor | None = None, workers: int | None = None, progress: bool = True, on_result=None
) -> RunList:
    """Run every spec; results come back in the order of ``specs``, as a RunList (a list of RunOutcome).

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
            return RunList(_report(i, run_one(s), on_result) for i, s in enumerate(specs))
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
    return RunList(out)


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
        law = law_named(s.controller)  # a law of its own is a library of its own
        key = (s.plant, robot_of(s.geometry).name, tuple(s.geometry.layout), bool(s.disturbances.external), law)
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


__all__ = ["RunSpec", "RunOutcome", "RunList", "ROW_UNITS", "run_one", "run_batch", "prepare"]
