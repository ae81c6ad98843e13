"""Regenerate Figs 8-11: sensitivity and robustness of PC, PCWO and CTC on the circle.

    python -m studies.sensitivity [--out results] [--quick] [--workers N | --scheduler ADDRESS]

One thing varies at a time: the estimate scale (0.8-1.2, the paper's -20 % to +20 %),
the payload (0-2.5 kg, true plant only), omega (0.1-2 rad/s), and the gains K, Lam and
Gamma (x0.5, x1, x2). A Monte Carlo over 20 seeds at the nominal point gives the spread.
Writes sensitivity.csv, sensitivity.md, then fig8-fig11 PNGs. Each finished run is saved
at once, so an interrupt keeps them all.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from rprs.control import CONTROLLERS, Circle, Gains, RunSpec, run_batch
from rprs.control.batch import RunList
from rprs.util.figures import column_label, log_floor
from rprs.util.parallel import open_executor

from ._io import markdown_table, pyplot, run_study, save_figure, write_text

FULL = {
    "estimate_scale": [0.8, 0.9, 1.0, 1.1, 1.2],
    "payload_kg": [0.0, 0.5, 1.0, 1.5, 2.0, 2.5],
    "omega_rad_s": [0.1, 0.25, 0.5, 1.0, 1.5, 2.0],
    "gain_factor": [0.5, 1.0, 2.0],
}
QUICK = {"estimate_scale": [0.8, 1.2], "payload_kg": [0.0, 2.5], "omega_rad_s": [0.1, 2.0], "gain_factor": [0.5, 2.0]}
GAINS_OF = {"ctc": (), "pcwo": ("K", "Lam"), "pc": ("K", "Lam", "Gamma")}  # gains each controller has
# The unit of each sweep's value, by the first word of its name (a gain's value is a factor on it).
UNITS = {"estimate": "1", "payload": "kg", "omega": "rad/s", "gain": "1"}
COLORS = {"ctc": "tab:red", "pcwo": "tab:orange", "pc": "tab:blue"}


def specs(values, duration, seeds):
    out = []
    base = Gains()
    for c in CONTROLLERS:
        for v in values["estimate_scale"]:
            out.append(
                RunSpec(c, estimate_scale=v, duration=duration, labels=(("sweep", "estimate_scale"), ("value", v)))
            )
        for v in values["payload_kg"]:
            out.append(RunSpec(c, payload=v, duration=duration, labels=(("sweep", "payload_kg"), ("value", v))))
        for v in values["omega_rad_s"]:
            out.append(
                RunSpec(c, path=Circle(omega=v), duration=duration, labels=(("sweep", "omega_rad_s"), ("value", v)))
            )
        for gain in GAINS_OF[c]:
            for v in values["gain_factor"]:
                g = replace(base, **{gain: getattr(base, gain) * v})
                out.append(RunSpec(c, gains=g, duration=duration, labels=(("sweep", f"gain_{gain}"), ("value", v))))
        for s in seeds:
            out.append(RunSpec(c, seed=s, duration=duration, labels=(("sweep", "monte_carlo"), ("value", s))))
    return out


def budget_specs(budget: str) -> list:
    """The study's runs at a budget: "quick" (10 s runs, 3 seeds) or "full" (whole runs, 20 seeds)."""
    quick = budget == "quick"
    return specs(QUICK if quick else FULL, 10.0 if quick else None, range(3) if quick else range(20))


def main(out_dir="results", budget="full", workers=None, scheduler=None) -> list[Path]:
    out = Path(out_dir)
    quick = budget == "quick"
    all_specs = budget_specs(budget)
    rows: dict[int, dict] = {}
    runs_csv = out / "sensitivity.csv"

    def save(i, outcome):  # every finished run is on disk at once
        rows[i] = outcome.row()
        write_text(runs_csv, pd.DataFrame([rows[k] for k in sorted(rows)]).to_csv(index=False))

    print(f"sensitivity: {len(all_specs)} runs", file=sys.stderr)
    if scheduler is not None and workers is not None:
        raise ValueError("give --workers (a local process pool) or --scheduler (Dask), not both")
    with open_executor(scheduler) as ex:
        outcomes = run_batch(all_specs, executor=ex, workers=workers, on_result=save)
    df = pd.DataFrame([o.row() for o in outcomes])
    paths = [write_text(runs_csv, df.to_csv(index=False))]
    paths.append(write_text(out / "sensitivity.md", _markdown(df, quick)))
    paths += _figures(df, outcomes, out)
    for p in paths:
        print(f"wrote {p}")
    return paths


def _markdown(df, quick) -> str:
    md = [
        "# Sensitivity and robustness on the circle (Figs 8-11)",
        "",
        "paper-W3, disturbances on (seed 0 unless Monte Carlo), friction on, estimate 0.9 unless swept"
        + (" (quick: first 10 s only)." if quick else "."),
        "",
        "The paper (Sect. 4.3): 'error variations are very minimal for the parameter variations, "
        "except at higher speeds of operations'. Its figures give no numbers to set beside ours.",
        "",
    ]
    for sweep, sub in df[df.sweep != "monte_carlo"].groupby("sweep", sort=False):
        table = sub.pivot_table(index="value", columns="controller", values=["kappa_rms_mm", "phi_rms_deg"])
        table.columns = [f"{a} {b}" for a, b in table.columns]
        md += [f"## {sweep}", "", markdown_table(table.reset_index()), ""]
    mc = (
        df[df.sweep == "monte_carlo"]
        .groupby("controller")
        .agg(
            runs=("seed", "count"),
            kappa_mean_mm=("kappa_rms_mm", "mean"),
            kappa_std_mm=("kappa_rms_mm", "std"),
            phi_mean_deg=("phi_rms_deg", "mean"),
            phi_std_deg=("phi_rms_deg", "std"),
        )
        .reset_index()
    )
    md += ["## Monte Carlo over seeds at the nominal point", "", markdown_table(mc), ""]
    incomplete = df[~df.completed]
    if len(incomplete):
        md += (
            ["## Runs stopped by the guard", ""]
            + [f"- {r.controller} {r.sweep} = {r.value}: {r.stop}" for r in incomplete.itertuples()]
            + [""]
        )
    return "\n".join(md)


def _sweep_label(sweep: str) -> str:
    """A swept value as a name and its unit: "payload (kg)", "omega (rad/s)", "factor on K (1)"."""
    unit = UNITS[sweep.split("_")[0]]
    if sweep.startswith("gain_"):
        return f"factor on {sweep[len('gain_') :]} (1)"
    return column_label(sweep, unit)  # "payload_kg" -> "payload (kg)"


def _figures(df, outcomes: RunList, out):
    plt = pyplot()
    styles = {c: {"color": color, "label": c.upper()} for c, color in COLORS.items()}
    sweeps = [s for s in df.sweep.unique() if s != "monte_carlo"]
    paths = []
    for fig_no, metric, label in ((8, "kappa_rms_mm", "kappa_rms (mm)"), (9, "phi_rms_deg", "phi_rms (deg)")):
        n = len(sweeps)
        cols = min(n, 3)
        rows = -(-n // cols)
        fig, axes = plt.subplots(rows, cols, figsize=(3.8 * cols, 3.1 * rows + 0.5), constrained_layout=True)
        axes = np.atleast_1d(axes).ravel()
        for ax, sweep in zip(axes, sweeps):
            outcomes.where(sweep=sweep).plot("value", metric, "controller", ax=ax, styles=styles)
            ax.set_xlabel(_sweep_label(sweep))
            ax.get_legend().remove()  # one legend for the figure, beneath it
            if sweep.startswith("gain_"):  # not every law has every gain
                laws = [c.upper() for c, gains in GAINS_OF.items() if sweep[len("gain_") :] in gains]
                ax.set_title(f"{sweep[len('gain_') :]}: {', '.join(laws)} only", fontsize=9)
        for ax in axes[n:]:
            ax.set_axis_off()
        handles = [plt.Line2D([], [], marker="o", **styles[c]) for c in CONTROLLERS]
        fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=9)
        fig.suptitle(f"Fig. {fig_no}: {label} against each swept parameter (circle, paper-W3)")
        paths.append(save_figure(fig, out / f"fig{fig_no}_{metric}.png"))
    # Figs 10-11: error norms against time for the extremes of each physical sweep.
    pc = outcomes.where(controller="pc")
    for fig_no, panel, label in (
        (10, "position_error", "|p_r - p| (mm)"),
        (11, "orientation_error", "|o_r - o| (deg)"),
    ):
        fig, axes = plt.subplots(1, 3, figsize=(13, 4.0), constrained_layout=True)
        for ax, sweep in zip(axes, ("estimate_scale", "payload_kg", "omega_rad_s")):
            mine = pc.where(sweep=sweep)
            name, unit = _sweep_label(sweep).rsplit(" (", 1)
            unit = unit.rstrip(")")
            for o in (mine[0], mine[-1]) if mine else ():
                value = dict(o.spec.labels)["value"]
                o.plot(panel, ax=ax, label=f"{name} = {value:g}" + ("" if unit == "1" else f" {unit}"), marks=False)
            ax.set_yscale("log")
            log_floor(ax, after=0.5)  # the errors start at zero
            ax.set_title(f"PC, {name} at its two ends")
            if ax.get_legend() is not None:  # beneath the axes, off the data
                ax.get_legend().remove()
            ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2, fontsize=8)
        fig.suptitle(f"Fig. {fig_no}: {label} against time, PC at the ends of each sweep")
        paths.append(save_figure(fig, out / f"fig{fig_no}_{panel}.png"))
    return paths


if __name__ == "__main__":
    run_study(
        main,
        __doc__,
        "sensitivity",
        workers=True,
        scheduler=True,
        interrupted="the finished runs are in sensitivity.csv",
    )
