"""Dynamics in the design loop: the size-torque-force trade-off for the polygon and for the circle.

    python -m studies.pareto [--out results] [--quick] [--scheduler ADDRESS]

NSGA-II (``design.pareto``) over r + l + d_max, the peak rotary effort and the peak
prismatic effort of the nominal plant along each path, every point certified over the
whole path. The circle is at orientation scale CIRCLE_SCALE, which admits designs (the
paper's circle admits none within eq. 32). paper-W3 and the smallest certified design
(the single-objective GA) are marked beside each front; the extreme designs and the knee
are run in closed loop with PC (deterministic, CasADi plant), so that the table shows
whether a cheaper robot tracks worse.

The knee is the front point nearest the ideal point (each objective's best on the front)
in relative excess: the least sqrt(sum_i (f_i / f_i* - 1)^2). It needs no range
normalisation, so an objective that hardly varies along a front does not weigh in.

Writes pareto.csv (every front point, and the marked designs) and pareto.md, then
pareto_front.png, and prints where. --quick: a smaller population, fewer generations,
10 s runs.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from rprs.control import Disturbances, RunSpec, run_batch
from rprs.design import PathTask, optimize
from rprs.design.pareto import ParetoResult, pareto
from rprs.dynamics.effort import TaskSamples, efforts
from rprs.dynamics.params import DESIGNS, Geometry, ReachLimits
from rprs.dynamics.paths import Circle, Polygon
from rprs.dynamics.robot import get as get_robot
from rprs.util.parallel import open_executor

from ._io import markdown_table, pyplot, run_study, save_figure, write_text

PATH_RESERVE = get_robot("rprs").path_reserve  # m, as `rprs optimize --path` keeps on the 3-RPRS

LIMITS = ReachLimits(stroke_reserve=PATH_RESERVE)
W3 = DESIGNS["paper-W3"]
SEED = 1
CIRCLE_SCALE = 0.2  # SPEC's validation circle (section 6); studies.task_design sizes for the same one
OBJECTIVES = ("size", "torque", "force")
LABEL = {"size": "r + l + d_max (m)", "torque": "peak rotary effort (N m)", "force": "peak prismatic effort (N)"}
# NSGA-II population and generations, the single-objective GA's, closed-loop run length
BUDGETS: dict[str, dict[str, Any]] = {
    "full": {"pop": 52, "generations": 120, "ga_pop": 50, "ga_generations": 300, "duration": None},
    "quick": {"pop": 12, "generations": 15, "ga_pop": 30, "ga_generations": 80, "duration": 10.0},
}
ROLES = ("least size", "least torque", "least force", "knee")


def paths() -> dict:
    return {"polygon": Polygon(), "circle": Circle(orientation_scale=CIRCLE_SCALE)}


def knee_index(F: np.ndarray) -> int:
    """The row of F (minimised, positive) nearest the ideal point in relative excess over each best."""
    excess = F / F.min(axis=0) - 1.0
    return int(np.argmin(np.sqrt((excess**2).sum(axis=1))))


def roles_of(F: np.ndarray) -> dict[int, list[str]]:
    """Front rows -> their roles: each objective's least, and the knee (a row may have several)."""
    out: dict[int, list[str]] = {}
    for j, name in enumerate(OBJECTIVES):
        out.setdefault(int(np.argmin(F[:, j])), []).append(f"least {name}")
    out.setdefault(knee_index(F), []).append("knee")
    return out


def design_row(path_name, role, geom: Geometry, torque, force, report, certified, extra=None) -> dict:
    return {
        "path": path_name,
        "role": role,
        "r_m": geom.r,
        "l_m": geom.l,
        "d_max_m": geom.d_max,
        "size_m": geom.size,
        "peak_torque_Nm": float(torque),
        "peak_force_N": float(force),
        "min_s": report.worst["singularity"].margin + LIMITS.s_min,
        "path_crossings": len(report.crossings),
        "certified": bool(certified),
        **(extra or {}),
    }


def study_path(name: str, path, b: dict, ex) -> tuple[pd.DataFrame, ParetoResult, dict]:
    """The front of one path, with paper-W3 and the smallest certified design beside it."""
    task = PathTask(path)
    t0 = time.perf_counter()
    res = pareto(
        task,
        OBJECTIVES,
        seed=SEED,
        pop=b["pop"],
        generations=b["generations"],
        limits=LIMITS,
        executor=ex,
        progress=_progress(name, b["generations"]),
    )
    if not res.front:
        raise RuntimeError(f"no certified front for the {name}: {res.message}")
    front_s = time.perf_counter() - t0
    print(
        f"  {name}: {len(res.front)} certified designs, {res.generations} generations, {front_s:.0f} s", file=sys.stderr
    )
    single = optimize(
        task, relax=False, seed=SEED, pop=b["ga_pop"], generations=b["ga_generations"], limits=LIMITS, executor=ex
    )
    samples = TaskSamples.from_path(path)
    refs = {"paper-W3": W3}
    if single.certified:
        assert single.geometry is not None  # certified
        refs["smallest certified"] = single.geometry
    eff = {k: efforts(samples, g) for k, g in refs.items()}  # every 1 ms sample, as the front's
    F = np.array([[p.objectives[n] for n in OBJECTIVES] for p in res.front])
    roles = roles_of(F)
    rows = [
        design_row(
            name,
            "; ".join(roles.get(i, [])),
            p.geometry,
            p.objectives["torque"],
            p.objectives["force"],
            p.report,
            p.certified,
            {"point": i},
        )
        for i, p in enumerate(res.front)
    ]
    for k, g in refs.items():
        rep = task.certify(g, LIMITS)
        rows.append(
            design_row(name, k, g, eff[k].peak_torque[0], eff[k].peak_force[0], rep, rep.feasible, {"point": np.nan})
        )
    return pd.DataFrame(rows), res, {"front": res, "single": single}


def _progress(name, generations):
    def show(h):
        if h["generation"] % 20 == 0 or h["generation"] == generations:
            print(
                f"  {name}: generation {h['generation']}, {h['feasible']} feasible in the population "
                f"(round {h['round']})",
                file=sys.stderr,
            )

    return show


def closed_loop(df: pd.DataFrame, b: dict, ex) -> pd.DataFrame:
    """PC, deterministic, CasADi plant, on every marked design (paper-W3 runs through its crossings)."""
    marked = df[df.role != ""]
    p = paths()
    specs = [
        RunSpec(
            "pc",
            p[r.path],
            Geometry(r.r_m, r.l_m, r.d_max_m),
            disturbances=Disturbances.off(),
            seed=0,
            duration=b["duration"],
            labels=(("row", int(i)),),
            keep_every=1000,
        )
        for i, r in marked.iterrows()
    ]
    outcomes = run_batch(specs, executor=ex, workers=1 if ex is None else None, progress=True)
    df = df.copy()
    for col in ("pc_kappa_rms_mm", "pc_phi_rms_deg", "pc_crossings"):
        df[col] = np.nan
    df["pc_completed"] = pd.array([pd.NA] * len(df), dtype="boolean")
    for o in outcomes:
        i, s = dict(o.spec.labels)["row"], o.summary
        df.loc[i, ["pc_kappa_rms_mm", "pc_phi_rms_deg", "pc_crossings"]] = (
            s["kappa_rms_mm"],
            s["phi_rms_deg"],
            len(s["singular_crossings"]),
        )
        df.loc[i, "pc_completed"] = bool(s["completed"])
    return df


def marked_table(df: pd.DataFrame) -> pd.DataFrame:
    """The marked designs of every path, in a fixed order: paper-W3, smallest certified, then the front's."""
    order = {"paper-W3": 0, "smallest certified": 1}
    sub = df[df.role != ""].copy()
    sub["_o"] = [order[r] if r in order else 2 + min(ROLES.index(x) for x in r.split("; ")) for r in sub.role]
    sub["_p"] = [0 if p == "polygon" else 1 for p in sub.path]
    return sub.sort_values(["_p", "_o"]).drop(columns=["_o", "_p", "point"])


def lines_of(df: pd.DataFrame, name: str, res) -> list[str]:
    """What one path's front shows, read off the table."""
    d = df[df.path == name]
    front = d[d.point.notna()]
    w3 = d[d.role == "paper-W3"].iloc[0]
    single = d[d.role == "smallest certified"]
    least = front.loc[front.size_m.idxmin()]
    knee = front[front.role.str.contains("knee")].iloc[0]
    label = name if name == "polygon" else f"circle x{CIRCLE_SCALE:g}"
    out = [
        f"- {label}: {len(front)} certified designs on the front, r + l + d_max {front.size_m.min():.4f}-"
        f"{front.size_m.max():.4f} m, peak torque {front.peak_torque_Nm.min():.4g}-{front.peak_torque_Nm.max():.4g} "
        f"N m (x{front.peak_torque_Nm.max() / front.peak_torque_Nm.min():.2f}), peak force "
        f"{front.peak_force_N.min():.4g}-{front.peak_force_N.max():.4g} N "
        f"(x{front.peak_force_N.max() / front.peak_force_N.min():.3f}); hypervolume {res.hypervolume:.4g} against "
        f"the reference point " + ", ".join(f"{n} = {v:.4g}" for n, v in zip(OBJECTIVES, res.reference)) + "."
    ]
    if len(single):
        s = single.iloc[0]
        gap = round(100 * (least.size_m / s.size_m - 1), 3) + 0.0  # no "-0.000"
        out.append(
            f"  - The smallest certified design (single-objective GA) has r + l + d_max = {s.size_m:.4f} m; the "
            f"front's smallest has {least.size_m:.4f} m ({gap:+.3f} %)."
        )
    out.append(
        f"  - paper-W3 (r + l + d_max = {w3.size_m:.4f} m) crosses the singularity {int(w3.path_crossings)} "
        f"times along the path (min s = {w3.min_s:.3f}); its peak efforts are {w3.peak_torque_Nm:.4g} N m and "
        f"{w3.peak_force_N:.4g} N, {w3.peak_torque_Nm / front.peak_torque_Nm.min():.3g} and "
        f"{w3.peak_force_N / front.peak_force_N.min():.3g} times the front's least."
    )
    over = {c: 100 * (knee[c] / front[c].min() - 1) for c in ("size_m", "peak_torque_Nm", "peak_force_N")}
    out.append(
        f"  - The knee: r = {knee.r_m:.4f} m, l = {knee.l_m:.4f} m, d_max = {knee.d_max_m:.4f} m, "
        f"r + l + d_max = {knee.size_m:.4f} m ({over['size_m']:+.1f} % over the least), "
        f"{knee.peak_torque_Nm:.4g} N m ({over['peak_torque_Nm']:+.1f} % over the least), "
        f"{knee.peak_force_N:.4g} N ({over['peak_force_N']:+.1f} %)."
    )
    run = d[d.pc_kappa_rms_mm.notna() & (d.role != "paper-W3")]
    if len(run) > 1:
        small, large = run.loc[run.size_m.idxmin()], run.loc[run.size_m.idxmax()]
        change = 100 * (small.pc_kappa_rms_mm / large.pc_kappa_rms_mm - 1)
        verdict = "tracks worse" if change > 1 else "tracks better" if change < -1 else "tracks as well, within 1 %"
        out.append(
            f"  - PC's kappa_rms (deterministic): {small.pc_kappa_rms_mm:.4f} mm on the smallest marked design "
            f"({small.role}, {small.size_m:.4f} m), {large.pc_kappa_rms_mm:.4f} mm on the largest "
            f"({large.role}, {large.size_m:.4f} m), {knee.pc_kappa_rms_mm:.4f} mm on the knee: the cheaper "
            f"robot {verdict} ({change:+.1f} %). paper-W3: {w3.pc_kappa_rms_mm:.4f} mm, through "
            f"{int(w3.pc_crossings)} crossing{'' if int(w3.pc_crossings) == 1 else 's'} of the run."
        )
    return out


def front_figure(df: pd.DataFrame):
    """Per path: size against each peak effort on log scales (paper-W3's peaks are huge), the front zoomed in."""
    plt = pyplot()
    pairs = [("size", "torque"), ("size", "force")]
    col = {"size": "size_m", "torque": "peak_torque_Nm", "force": "peak_force_N"}
    names = list(paths())
    fig, axes = plt.subplots(
        len(names), len(pairs), figsize=(12, 4.6 * len(names)), constrained_layout=True, squeeze=False
    )
    style = {
        "paper-W3": dict(marker="X", color="tab:red", ms=10, ls=""),
        "smallest certified": dict(marker="s", color="black", ms=8, ls="", mfc="none", mew=1.6),
        "knee": dict(marker="*", color="gold", ms=15, ls="", mec="black"),
    }

    def draw(ax, d, a, b, with_w3):
        front = d[d.point.notna()]
        ax.plot(front[col[a]], front[col[b]], "o", color="tab:blue", ms=4.5, alpha=0.8, label="certified front")
        ext = front[front.role.str.contains("least")]
        ax.plot(
            ext[col[a]], ext[col[b]], "o", ms=9, mfc="none", mec="tab:green", mew=1.5, label="least size, torque, force"
        )
        for role, st in style.items():
            if role == "paper-W3" and not with_w3:
                continue
            pick = front[front.role.str.contains(role)] if role == "knee" else d[d.role == role]
            if len(pick):
                ax.plot(pick[col[a]], pick[col[b]], label=role, **st)
        ax.grid(alpha=0.3)

    for row, name in zip(axes, names):
        d = df[df.path == name]
        for ax, (a, b) in zip(row, pairs):
            draw(ax, d, a, b, True)
            ax.set_yscale("log")
            ax.set_xlabel(LABEL[a])
            ax.set_ylabel(LABEL[b])
            near = d[d.role != "paper-W3"]
            x, y = near[col[a]], near[col[b]]
            inset = ax.inset_axes([0.1, 0.4, 0.5, 0.52])
            draw(inset, d, a, b, False)
            pad_x, pad_y = 0.08 * max(x.max() - x.min(), 1e-3 * x.max()), 0.12 * max(y.max() - y.min(), 1e-3 * y.max())
            inset.set_xlim(x.min() - pad_x, x.max() + pad_x)
            inset.set_ylim(y.min() - pad_y, y.max() + pad_y)
            inset.tick_params(labelsize=7)
            inset.set_title("the front, linear scales", fontsize=8)
            ax.indicate_inset_zoom(inset, edgecolor="gray")
        n = int(d.point.notna().sum())
        row[0].set_title(
            (name if name == "polygon" else f"circle, orientation x{CIRCLE_SCALE:g}") + f": {n} certified designs",
            loc="left",
            fontweight="bold",
        )
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), fontsize=9, frameon=False)
    fig.suptitle(
        "Certified Pareto fronts (NSGA-II over size, peak torque, peak force) beside paper-W3, whose "
        "peaks are those of its singularity crossings (effort axes on log scales)",
        fontsize=10,
    )
    return fig


def main(out_dir="results", budget="full", scheduler=None) -> list[Path]:
    out = Path(out_dir)
    b = BUDGETS[budget]
    t_start = time.perf_counter()
    frames, results, infos = [], {}, {}
    with open_executor(scheduler, workers=1 if scheduler is None else None) as ex:
        for name, path in paths().items():
            print(
                f"pareto: NSGA-II over {', '.join(OBJECTIVES)} on the {name} (population {4 * -(-b['pop'] // 4)}, "
                f"{b['generations']} generations)",
                file=sys.stderr,
            )
            t0 = time.perf_counter()
            d, res, info = study_path(name, path, b, ex)
            frames.append(d)
            results[name], infos[name] = res, {**info, "seconds": time.perf_counter() - t0}
        df = pd.concat(frames, ignore_index=True)
        t0 = time.perf_counter()
        df = closed_loop(df, b, ex)
        runs_s = time.perf_counter() - t0
    total = time.perf_counter() - t_start

    paths_out = [write_text(out / "pareto.csv", df.to_csv(index=False))]
    table = marked_table(df)
    md = [
        "# Dynamics in the design loop: size, peak torque and peak force",
        "",
        f"NSGA-II (seed {SEED}, population {4 * -(-b['pop'] // 4)}, {b['generations']} generations and more while "
        "the certificate or the effort peaks grow an active set) over r + l + d_max, the peak rotary effort and "
        "the peak prismatic effort of the nominal plant (Table 2, no payload, no friction) at Ts = 1 ms along each "
        f"path. Every front point is certified over the whole path, with {1e3 * PATH_RESERVE:g} mm of stroke kept "
        "free at each end, and its efforts are taken on every 1 ms sample. The circle is at orientation scale "
        f"{CIRCLE_SCALE:g} (the paper's admits no design within eq. 32).",
        "",
        "The knee is the front point nearest the ideal point (each objective's best on the front) in relative "
        "excess: the least sqrt(sum_i (f_i / f_i* - 1)^2). The closed-loop kappa_rms is PC's, deterministic, on the "
        f"CasADi plant ({'the first 10 s' if b['duration'] else 'the whole path'}).",
        "",
    ]
    for name in results:
        md += lines_of(df, name, results[name])
    md += [
        "",
        "## The marked designs",
        "",
        markdown_table(table),
        "",
        "`pareto.csv` holds every point of both fronts (`point`), with these roles beside them.",
        "",
        "## Time",
        "",
        f"This {budget} run took {total:.0f} s: "
        + ", ".join(f"the {n}'s front and single-objective design {infos[n]['seconds']:.0f} s" for n in infos)
        + f", the closed-loop runs {runs_s:.0f} s ({'Dask ' + scheduler if scheduler else 'one process'}).",
        "",
    ]
    paths_out.append(write_text(out / "pareto.md", "\n".join(md) + "\n"))
    paths_out.append(save_figure(front_figure(df), out / "pareto_front.png"))

    print("\nmarked designs (r + l + d_max m, peak torque N m, peak force N, PC kappa_rms mm):")
    for r in table.itertuples():
        print(
            f"  {r.path:8s} {r.role:34s} {r.size_m:7.4f} {r.peak_torque_Nm:11.4g} {r.peak_force_N:11.4g} "
            f"{r.pc_kappa_rms_mm:8.4f}{'' if r.certified else f'  (not certified: {r.path_crossings} crossings)'}"
        )
    for name, res in results.items():
        print(f"{name}: hypervolume {res.hypervolume:.4g}, {len(res.front)} designs")
    print(f"pareto: {total:.0f} s")
    for p in paths_out:
        print(f"wrote {p}")
    return paths_out


if __name__ == "__main__":
    run_study(main, __doc__, "pareto", scheduler=True)
