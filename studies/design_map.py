"""A map of designs: PC's closed-loop tracking and the peak joint efforts over a grid of (r, l).

    python -m studies.design_map [--out results] [--quick] [--workers N | --scheduler ADDRESS]

Every design of the grid follows the same path, the circle of eq. 33 with its
orientation amplitudes scaled by 0.2 (SPEC section 6), with the least stroke d_max it
needs: the largest d_i along the path plus the 10 mm reserve the toolkit keeps for the
tracking error. For each design the study

- certifies it along the whole path (``PathTask.certify``), and marks it certified,
  singular (s = det J / det J(home) changes sign along the path) or neither (another
  limit broken: which one is in the CSV);
- takes the peak joint efforts of the nominal plant along the path at Ts = 1 ms
  (SPEC section 7, ``rprs.dynamics.effort``);
- runs PC in SPEC's deterministic mode (no noise, no disturbance; estimate 0.9,
  friction on) and records kappa_rms and phi_rms.

The geometry is an input of the compiled model and the compiled closed loop, so the
whole grid runs on one library each, compiled (or loaded) once per process. The three
steps fan out over the executor of --workers or --scheduler: the certificates and the
efforts in chunks of designs, the runs one by one. Writes design_map.csv (a row for
each design as soon as its run finishes, so an interrupt keeps them), design_map.md,
then design_map.png. --quick: a 5 x 5 grid with runs of the first 20 s; the default is
20 x 20 with whole runs.
"""

from __future__ import annotations

import os
import sys
from itertools import repeat
from pathlib import Path

import numpy as np
import pandas as pd

from rprs.control import Disturbances, RunSpec, run_batch
from rprs.design import PathTask
from rprs.design.objectives import EffortTerms
from rprs.design.sizing import least_d_max
from rprs.dynamics.params import ReachLimits
from rprs.dynamics.paths import Circle
from rprs.dynamics.robot import get
from rprs.util.parallel import open_executor, workers_of

from ._io import markdown_table, pyplot, run_study, save_figure, write_text

PATH = Circle(orientation_scale=0.2)
# m: from just outside the path's circle |P_xy| = 0.05 m to well outside it. Nearer 0.05 m a spherical joint
# passes within millimetres of the base axis, and the run stops there (measured: r = 0.048 m stops at t = 32 s).
R_RANGE = (0.06, 0.20)
L_RANGE = (0.30, 0.80)  # m: every link reaches the highest spherical joint of the path (C_z <= 0.21 m); eq. 32: l < 0.8
PATH_RESERVE = get("rprs").path_reserve  # m, as `rprs optimize --path` keeps
LIMITS = ReachLimits(stroke_reserve=PATH_RESERVE)
GRID = {"quick": 5, "full": 20}
RUN_SECONDS = {"quick": 20.0, "full": None}  # None: the whole path


def grid(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The designs' r and l, m: n values each, evenly spaced over R_RANGE and L_RANGE."""
    return np.linspace(*R_RANGE, n), np.linspace(*L_RANGE, n)


def region(report) -> str:
    """certified, singular (s changes sign along the path) or neither."""
    if report.feasible:
        return "certified"
    return "singular" if report.crossings else "neither"


def _map(executor, fn, *iterables, label="tasks"):
    """executor.map (the built-in map without an executor), printing how many are done every tenth of the way.

    The functions that travel are the library's own (``least_d_max``, ``EffortTerms.exact``,
    ``run_one``), so a worker needs rprs installed, not this repository's studies.
    """
    args = [list(it) for it in zip(*iterables)]
    results = map(fn, *zip(*args)) if executor is None else executor.map(fn, *zip(*args))
    out = []
    for k, res in enumerate(results, 1):
        out.append(res)
        if k % max(1, len(args) // 10) == 0 or k == len(args):
            print(f"  {label} done {k}/{len(args)}", file=sys.stderr, flush=True)
    return out


def designs(task, rl: np.ndarray, executor) -> list:
    """(Geometry, Report) of every row (r, l) of rl: the least d_max and its certificate, a design a task."""
    return _map(executor, least_d_max, repeat(task), rl[:, 0], rl[:, 1], repeat(LIMITS), label="certificates")


def peak_efforts(task, geoms, executor, chunks: int) -> tuple[np.ndarray, np.ndarray]:
    """Peak rotary (N m) and prismatic (N) efforts of the nominal plant along the path, every 1 ms sample."""
    X = np.array([[g.r, g.l, g.d_max] for g in geoms])
    terms = EffortTerms(task)
    out = _map(executor, terms.exact, np.array_split(X, min(len(X), chunks)), label="effort chunks")
    return np.concatenate([o[0] for o in out]), np.concatenate([o[1] for o in out])


def run_specs(geoms, duration) -> list[RunSpec]:
    """PC on the path for each design, deterministic (SPEC's mode without noise or disturbance)."""
    return [
        RunSpec("pc", PATH, g, disturbances=Disturbances.off(), duration=duration, labels=(("design", i),))
        for i, g in enumerate(geoms)
    ]


def main(out_dir="results", budget="full", workers=None, scheduler=None) -> list[Path]:
    out = Path(out_dir)
    n = GRID["quick" if budget == "quick" else "full"]
    duration = RUN_SECONDS["quick" if budget == "quick" else "full"]
    rs, ls = grid(n)
    rl = np.array([(r, l) for l in ls for r in rs])
    task = PathTask(PATH)
    csv = out / "design_map.csv"
    print(
        f"design_map: {len(rl)} designs ({n} x {n}) on the circle, orientation scale {PATH.orientation_scale:g}",
        file=sys.stderr,
        flush=True,
    )
    with open_executor(scheduler, (workers or os.cpu_count()) if scheduler is None else None) as ex:
        chunks = 4 * workers_of(ex)
        sized = designs(task, rl, ex)
        geoms = [g for g, _ in sized]
        print(
            f"design_map: peak efforts of {len(geoms)} designs along the path, every 1 ms", file=sys.stderr, flush=True
        )
        torque, force = peak_efforts(task, geoms, ex, chunks)
        base = [_design_row(i, g, rep, torque[i], force[i]) for i, (g, rep) in enumerate(sized)]
        specs = run_specs(geoms, duration)
        rows: dict[int, dict] = {}

        def save(i, outcome):  # every finished design is on disk at once
            rows[i] = {**base[i], **_run_columns(outcome)}
            write_text(csv, pd.DataFrame([rows[k] for k in sorted(rows)]).to_csv(index=False))

        print(
            f"design_map: {len(specs)} PC runs ({'whole path' if duration is None else f'first {duration:g} s'})",
            file=sys.stderr,
            flush=True,
        )
        outcomes = run_batch(specs, executor=ex, workers=1, on_result=save)
    df = pd.DataFrame([{**b, **_run_columns(o)} for b, o in zip(base, outcomes)])
    paths = [write_text(csv, df.to_csv(index=False))]
    paths.append(write_text(out / "design_map.md", _markdown(df, n, duration)))
    paths.append(_figure(df, rs, ls, out / "design_map.png"))
    for p in paths:
        print(f"wrote {p}")
    return paths


def _design_row(i, geom, report, torque, force) -> dict:
    w = report.worst
    return {
        "design": i,
        "r_m": geom.r,
        "l_m": geom.l,
        "d_max_m": geom.d_max,
        "region": region(report),
        "broken_limits": ", ".join(report.broken) or "none",
        "crossings": len(report.crossings),
        "min_s": w["singularity"].margin + LIMITS.s_min,
        "elevation_margin_deg": np.degrees(w["elevation"].margin),
        "clearance_margin_m": w["clearance"].margin,
        "peak_torque_Nm": float(torque),
        "peak_force_N": float(force),
    }


def _run_columns(outcome) -> dict:
    s = outcome.summary
    return {
        "kappa_rms_mm": s["kappa_rms_mm"],
        "phi_rms_deg": s["phi_rms_deg"],
        "completed": s["completed"],
        "stop": "" if s["stop"] is None else s["stop"]["message"],
        "run_crossings": len(s["singular_crossings"]),
        "run_peak_rho_rotary_Nm": max(s["peak_rho"][:3]),
        "run_peak_rho_prismatic_N": max(s["peak_rho"][3:]),
        "seconds": round(s["seconds"], 3),
    }


def _span(sub, col) -> str:
    return f"{sub[col].min():.3g}-{sub[col].max():.3g}"


def _findings(df: pd.DataFrame) -> list[str]:
    """What the map shows, read off the table itself."""
    out = []
    counts = df.region.value_counts()
    out.append(
        f"- Of {len(df)} designs, {counts.get('certified', 0)} are certified along the whole path, "
        f"{counts.get('singular', 0)} cross the forward singularity (s changes sign), and "
        f"{counts.get('neither', 0)} break another limit without a crossing."
    )
    for name in ("certified", "singular", "neither"):
        sub = df[df.region == name]
        if not len(sub):
            continue
        line = (
            f"- {name}: r {_span(sub, 'r_m')} m, l {_span(sub, 'l_m')} m, d_max {_span(sub, 'd_max_m')} m; "
            f"peak efforts {_span(sub, 'peak_torque_Nm')} N m and {_span(sub, 'peak_force_N')} N; PC's "
            f"kappa_rms {_span(sub, 'kappa_rms_mm')} mm"
        )
        if name == "neither":
            broken = sorted(set(", ".join(sub.broken_limits).split(", ")))
            line += f"; limits broken: {', '.join(broken)}"
            beyond = sub[sub.min_s < 0]
            if len(beyond):
                line += (
                    f"; {len(beyond)} of them lie beyond the singular surface along the whole path (s < 0 "
                    f"throughout, no crossing: r <= {beyond.r_m.max():.3g} m)"
                )
        out.append(line + ".")
    done = df[df.completed]
    across_r = (done.groupby("l_m").kappa_rms_mm.max() - done.groupby("l_m").kappa_rms_mm.min()).median()
    across_l = (done.groupby("r_m").kappa_rms_mm.max() - done.groupby("r_m").kappa_rms_mm.min()).median()
    lo, hi = done.l_m.min(), done.l_m.max()
    out.append(
        f"- PC's kappa_rms changes by {across_l:.3g} mm across l at one r and by {across_r:.3g} mm across "
        f"r at one l (medians over the grid): it is {'l' if across_l > across_r else 'r'} that matters "
        f"more. At l = {lo:.3g} m it is {_span(done[done.l_m == lo], 'kappa_rms_mm')} mm, at l = {hi:.3g} m "
        f"{_span(done[done.l_m == hi], 'kappa_rms_mm')} mm."
    )
    cert, sing = df[df.region == "certified"], df[df.region == "singular"]
    if len(cert):
        best = cert.loc[cert.kappa_rms_mm.idxmin()]
        light = cert.loc[cert.peak_torque_Nm.idxmin()]
        out.append(
            f"- Among certified designs PC tracks best at r = {best.r_m:.3f} m, l = {best.l_m:.3f} m "
            f"(kappa_rms {best.kappa_rms_mm:.4g} mm), and the peak rotary effort is least at r = "
            f"{light.r_m:.3f} m, l = {light.l_m:.3f} m ({light.peak_torque_Nm:.4g} N m)."
        )
    if len(cert) and len(sing):
        ratio = sing.peak_torque_Nm.median() / cert.peak_torque_Nm.median()
        out.append(
            f"- The singular designs need a median peak rotary effort {ratio:.3g} times the certified "
            f"designs' median ({sing.peak_torque_Nm.median():.3g} against {cert.peak_torque_Nm.median():.3g} "
            "N m): the joints of a real machine could not hold the platform there. Their kappa_rms is the "
            "task-space plant's, which the singularity does not stop; a joint-driven machine (the MuJoCo "
            "plant) stops at the first crossing, so it is the model's figure, not a machine's."
        )
    stopped = df[~df.completed]
    line = f"- {len(df) - len(stopped)} of {len(df)} runs completed."
    if len(stopped):
        first = stopped.iloc[0]
        line += (
            f" {len(stopped)} stopped (r {_span(stopped, 'r_m')} m, l {_span(stopped, 'l_m')} m), the first "
            f"(r = {first.r_m:.3f}, l = {first.l_m:.3f} m) {first.stop}."
        )
    out.append(line)
    return out


def _markdown(df: pd.DataFrame, n: int, duration) -> str:
    runs = "whole path (100 s)" if duration is None else f"first {duration:g} s of the path"
    md = [
        "# A map of designs on the circle (orientation scale 0.2)",
        "",
        (
            f"{n} x {n} designs, r {R_RANGE[0]:g}-{R_RANGE[1]:g} m and l {L_RANGE[0]:g}-{L_RANGE[1]:g} m, each at the "
            f"least d_max the path needs with a {PATH_RESERVE * 1e3:g} mm stroke reserve at each end. Certified: every "
            "reach limit met along the whole path (SPEC section 1); singular: s = det J / det J(home) changes sign "
            "along it. Peak efforts: the nominal plant (Table 2, no payload, no friction) along the whole path at "
            f"Ts = 1 ms. PC in deterministic mode (estimate 0.9, friction on), {runs}. The paper has no such map; "
            "these are our numbers only."
        ),
        "",
        *_findings(df),
        "",
        markdown_table(
            df[
                [
                    "design",
                    "r_m",
                    "l_m",
                    "d_max_m",
                    "region",
                    "broken_limits",
                    "crossings",
                    "min_s",
                    "peak_torque_Nm",
                    "peak_force_N",
                    "kappa_rms_mm",
                    "phi_rms_deg",
                    "completed",
                ]
            ]
        ),
    ]
    return "\n".join(md) + "\n"


def _figure(df: pd.DataFrame, rs, ls, path):
    from matplotlib.colors import LogNorm

    plt = pyplot()
    panels = (
        ("kappa_rms_mm", "PC kappa_rms (mm)", False),
        ("peak_torque_Nm", "peak rotary effort (N m)", True),
        ("peak_force_N", "peak prismatic effort (N)", True),
        ("d_max_m", "least d_max (m)", False),
    )
    fig, axes = plt.subplots(2, 2, figsize=(12, 9), constrained_layout=True)
    shape = (len(ls), len(rs))
    for ax, (col, label, log) in zip(axes.flat, panels):
        Z = df[col].to_numpy(dtype=float).reshape(shape)
        norm = LogNorm(vmin=max(np.nanmin(Z), 1e-9), vmax=np.nanmax(Z)) if log else None
        mesh = ax.pcolormesh(rs, ls, Z, shading="nearest", cmap="viridis", norm=norm)
        fig.colorbar(mesh, ax=ax, label=label)
        for name, marker, color in (("certified", "o", "white"), ("singular", "x", "red"), ("neither", ".", "k")):
            sub = df[df.region == name]
            ax.scatter(sub.r_m, sub.l_m, marker=marker, s=28, c=color, label=name, linewidths=1.2)
        ax.axvline(0.05, color="0.6", lw=1.2, ls=":", label="r = |P_xy| of the path")
        ax.set_xlabel("r (m)")
        ax.set_ylabel("l (m)")
        ax.set_title(label, fontsize=10)
    handles, labels = axes.flat[0].get_legend_handles_labels()  # one legend, beneath, off the grid
    labels = [
        {"singular": "singular (s changes sign)", "neither": "neither (another limit broken)"}.get(k, k) for k in labels
    ]
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), fontsize=9, facecolor="0.85")
    fig.suptitle("Designs on the circle (orientation scale 0.2), each at its least d_max")
    return save_figure(fig, path)


if __name__ == "__main__":
    run_study(
        main,
        __doc__,
        "design_map",
        workers=True,
        scheduler=True,
        interrupted="the finished designs are in design_map.csv",
    )
