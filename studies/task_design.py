"""From a task to a robot that can run it: sizing for the paper's paths, certified, then Table 4 on it.

    python -m studies.task_design [--out results] [--quick] [--scheduler ADDRESS]

1. The frontier: the smallest certified design (r + l + d_max, and each of r, l, d_max)
   against the circle's orientation scale k, from 0 up to the largest k that admits a
   design within eq. 32 (``max_orientation_scale``, bisection to 0.001, SPEC section 7).
2. One design certified for both the polygon and the circle at k = UNION_SCALE, sized by
   the GA over the union of their poses; its design file is written beside the tables.
3. Table 4 rerun on that design and on paper-W3, on the same two paths: CTC, PCWO and PC,
   disturbed (seed 0) and deterministic, on the CasADi plant and on MuJoCo, with the
   singularity crossings and the peak joint efforts.
4. s(t) along both paths on paper-W3 and on the certified design, with the 0.05 line.

Designs keep PATH_RESERVE of stroke free at each end for the controllers' tracking error,
as ``rprs optimize --path`` does. Writes task_design_frontier.csv, task_design_table4.csv,
task_design.md and task_design_union.json, then task_design_frontier.png and
task_design_s.png, and prints where. --quick: three scales, bisection to 0.02, a smaller
GA, 10 s runs.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from rprs.control import CONTROLLERS, run_batch
from rprs.design import PathTask, UnionTask, optimize
from rprs.design.sizing import max_orientation_scale
from rprs.dynamics import kinematics as kin
from rprs.dynamics.params import DESIGNS, Geometry, ReachLimits
from rprs.dynamics.paths import Circle, Polygon
from rprs.dynamics.robot import get as get_robot
from rprs.util.parallel import open_executor

from . import table4 as table4_study
from ._io import markdown_table, max_rel, pyplot, run_study, save_figure, write_text
from .table4 import PAPER

PATH_RESERVE = get_robot("rprs").path_reserve  # m, as `rprs optimize --path` keeps on the 3-RPRS

POLYGON_PAPER = {k: v for k, v in PAPER.items() if k[0] == "polygon"}  # our circle is scaled

LIMITS = ReachLimits(stroke_reserve=PATH_RESERVE)
W3 = DESIGNS["paper-W3"]
SEED = 1  # the GA's seed (rprs optimize's default); the runs' disturbances use seed 0, as Table 4
UNION_SCALE = 0.2  # the circle of the union design: SPEC's validation circle (section 6), orientation x 0.2
AMPLITUDES_DEG = (22.5, 15.0, 45.0)  # alpha, beta, gamma of eq. 33 at scale 1
PLANTS = ("casadi", "mujoco")
BUDGETS = {  # GA population and generation cap, bisection tolerance, frontier scales, run length (None: whole path)
    "full": {"pop": 50, "generations": 300, "tol": 0.001, "step": 0.05, "duration": None},
    "quick": {"pop": 30, "generations": 80, "tol": 0.02, "step": None, "duration": 10.0},
}
# A limit "binds" at a design when its certified margin is below this share of the unit the GA compares it in.
_UNIT = {"elevation": 1.0, "clearance": 0.01, "stroke": 0.1, "singularity": 0.1}
BINDS = 1e-3


def circle_task(k: float) -> PathTask:
    return PathTask(Circle(orientation_scale=k))


def binding(report) -> list[str]:
    """The limits a certified design sits on: margin below BINDS of each limit's unit."""
    return [n for n in kin.LIMIT_NAMES if report.worst[n].margin < BINDS * _UNIT[n]]


def margins_row(report) -> dict:
    w = report.worst
    return {
        "min_s": w["singularity"].margin + LIMITS.s_min,
        "elevation_margin_deg": math.degrees(w["elevation"].margin),
        "clearance_margin_mm": 1e3 * w["clearance"].margin,
        "stroke_margin_mm": 1e3 * w["stroke"].margin,
        "binding": ", ".join(binding(report)) or "none",
        "crossings": len(report.crossings),
    }


def largest_certified_scale(geom: Geometry, tol: float) -> float:
    """The largest k at which a fixed design is certified for the circle (bisection to tol; 0 if not at k = 0)."""
    if not circle_task(0.0).certify(geom, LIMITS).feasible:
        return 0.0
    lo, hi = 0.0, 1.0
    if circle_task(hi).certify(geom, LIMITS).feasible:
        return hi
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if circle_task(mid).certify(geom, LIMITS).feasible else (lo, mid)
    return lo


# ----------------------------------------------------------------------------- 1. the frontier


def frontier(b: dict, ex) -> tuple[pd.DataFrame, dict]:
    """The smallest certified design at each scale from 0 to the largest; and what the bisection found."""
    opts = dict(seed=SEED, pop=b["pop"], generations=b["generations"], limits=LIMITS, executor=ex)
    t0 = time.perf_counter()
    steps = []

    def show(h):
        steps.append(h)
        print(f"  k = {h['orientation_scale']:.4f}: {'certified' if h['certified'] else 'none'}", file=sys.stderr)

    k_max, at_max = max_orientation_scale(circle_task, tol=b["tol"], progress=show, **opts)
    if k_max is None:
        raise RuntimeError(f"not even the circle at orientation scale 0 admits a design: {at_max.message}")
    # The bisection's upper bracket: its GA found nothing there, and its result says which limits it could not meet.
    fails = [h for h in steps if not h["certified"] and h["orientation_scale"] > k_max]
    if fails:
        upper = min(fails, key=lambda h: h["orientation_scale"])
        past, beyond = upper["orientation_scale"], upper["result"]
    else:  # every scale up to the top admits a design: the top's own result
        past, beyond = k_max, at_max
    bisection_s = time.perf_counter() - t0
    if b["step"] is None:
        scales = np.linspace(0.0, k_max, 3)
    else:
        scales = np.r_[np.round(np.arange(0.0, k_max - 0.01, b["step"]), 10), k_max]
    rows = []
    for k in scales:
        res, source = optimize(circle_task(float(k)), relax=False, **opts), "GA"
        if k == k_max and at_max.certified and (not res.certified or at_max.objective < res.objective):
            res, source = at_max, "bisection's GA"  # the bisection's own design is the smaller certified one
        print(f"  frontier k = {k:.4f}: r + l + d_max = {res.objective:.4f} m ({res.message})", file=sys.stderr)
        row = {
            "orientation_scale": float(k),
            **{f"{n}_amplitude_deg": a * float(k) for n, a in zip(("alpha", "beta", "gamma"), AMPLITUDES_DEG)},
            "r_m": res.x[0],
            "l_m": res.x[1],
            "d_max_m": res.x[2],
            "size_m": res.objective,
            "certified": res.certified,
        }
        row.update(margins_row(res.report) if res.report is not None else {})
        row.update(
            source=source, generations=res.generations, evaluations=res.evaluations, seconds=round(res.seconds, 1)
        )
        rows.append(row)
    df = pd.DataFrame(rows)
    info = {
        "k_max": k_max,
        "tol": b["tol"],
        "past": past,
        "beyond": beyond,
        "seconds": bisection_s,
        "generations": b["generations"],
        "w3_k": largest_certified_scale(W3, b["tol"]),
    }
    return df, info


def frontier_lines(df: pd.DataFrame, info: dict) -> list[str]:
    """What the frontier shows, read off it."""
    ok = df[df.certified]
    first, last = ok.iloc[0], ok.iloc[-1]
    beyond = info["beyond"]
    why = (
        f"none (its best design still breaks {', '.join(beyond.binding) or 'the certificate'})"
        if not beyond.certified
        else "one when asked again, so the bracket is loose there"
    )
    out = [
        f"- The largest orientation scale that admits a certified design within eq. 32 is "
        f"k_max = {info['k_max']:.4f} (bisection to {info['tol']:g}; amplitudes "
        f"{', '.join(format(a * info['k_max'], '.2f') for a in AMPLITUDES_DEG)} deg). At k = {info['past']:.4f}, "
        f"the bisection's upper bracket, the GA finds {why}.",
        f"- The smallest certified design grows from r + l + d_max = {first.size_m:.4f} m at k = "
        f"{first.orientation_scale:.4f} to {last.size_m:.4f} m at k = {last.orientation_scale:.4f} "
        f"(x{last.size_m / first.size_m:.2f}): r {first.r_m:.4f} -> {last.r_m:.4f} m, l {first.l_m:.4f} -> "
        f"{last.l_m:.4f} m, d_max {first.d_max_m:.4f} -> {last.d_max_m:.4f} m.",
        f"- At k = {first.orientation_scale:.4f} the design sits on {first.binding}; at k = "
        f"{last.orientation_scale:.4f} on {last.binding}.",
    ]
    sizes = ok.size_m.to_numpy()
    drops = np.flatnonzero(np.diff(sizes) < -1e-4 * sizes[:-1])
    if len(drops):
        out.append(
            "- The frontier is not monotone: "
            + "; ".join(
                f"k = {ok.orientation_scale.iloc[i]:.3f} -> {ok.orientation_scale.iloc[i + 1]:.3f} gives "
                f"{sizes[i]:.4f} -> {sizes[i + 1]:.4f} m"
                for i in drops
            )
            + ". A larger scale cannot need a smaller "
            "design only if its poses include the smaller scale's; here they do not, or the GA missed."
        )
    if len(ok) < len(df):
        out.append(
            f"- The GA certified no design at k = "
            f"{', '.join(f'{k:.4f}' for k in df[~df.certified].orientation_scale)}, below k_max."
        )
    out.append(
        f"- paper-W3 (r + l + d_max = {W3.size:.3f} m) is certified for the circle only up to k = "
        f"{info['w3_k']:.4f}; beyond it s changes sign along the path."
    )
    return out


def frontier_figure(df: pd.DataFrame, info: dict):
    plt = pyplot()
    ok = df[df.certified]
    fig, ax = plt.subplots(figsize=(7.0, 4.4), constrained_layout=True)
    ax.plot(ok.orientation_scale, ok.size_m, "o-", color="black", lw=2.2, label="r + l + d_max")
    for col, name, color in (("d_max_m", "d_max", "tab:blue"), ("l_m", "l", "tab:orange"), ("r_m", "r", "tab:green")):
        ax.plot(ok.orientation_scale, ok[col], "s--", color=color, lw=1.3, ms=4, label=name)
    k = info["k_max"]
    right = max(1.15 * k, k + 0.05)
    top = 1.25 * float(ok.size_m.max())
    ax.axvline(k, color="tab:red", lw=1.2)
    ax.axvspan(k, right, color="tab:red", alpha=0.08)
    ax.text(k - 0.004, 0.97 * top, f"k_max = {k:.3f}", color="tab:red", va="top", ha="right", fontsize=9)
    ax.text(
        0.5 * (k + right),
        0.5 * top,
        "no design within eq. 32",
        color="tab:red",
        rotation=90,
        va="center",
        ha="center",
        fontsize=9,
    )
    ax.set_xlim(0, right)
    ax.set_ylim(0, top)
    ax.set_xlabel("orientation scale k of the circle (eq. 33 angles x k)")
    ax.set_ylabel("length (m)")
    sec = ax.secondary_xaxis("top", functions=(lambda x: AMPLITUDES_DEG[2] * x, lambda g: g / AMPLITUDES_DEG[2]))
    sec.set_xlabel("gamma amplitude (deg)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=9)
    ax.set_title(
        f"The smallest certified design for the circle (stroke reserve {1e3 * PATH_RESERVE:g} mm)\n"
        f"paper-W3, r + l + d_max = {W3.size:.3f} m, is certified only to k = {info['w3_k']:.3f}",
        fontsize=9,
    )
    return fig


# ----------------------------------------------------------------------------- 2. the union design


def union_design(b: dict, ex, scale: float):
    opts = dict(seed=SEED, pop=b["pop"], generations=b["generations"], limits=LIMITS, executor=ex)
    paths = {"polygon": PathTask(Polygon()), "circle": circle_task(scale)}
    res = optimize(UnionTask(tuple(paths.values())), relax=False, **opts)
    if not res.certified:
        raise RuntimeError(f"no certified design for the polygon and the circle x{scale:g}: {res.message}")
    assert res.geometry is not None  # certified
    alone = {name: optimize(task, relax=False, **opts) for name, task in paths.items()}
    per_path = {name: task.certify(res.geometry, LIMITS) for name, task in paths.items()}
    return res, alone, per_path, paths


def union_lines(res, alone, per_path, scale) -> list[str]:
    g = res.geometry
    out = [
        f"- The union design: r = {g.r:.4f} m, l = {g.l:.4f} m, d_max = {g.d_max:.4f} m; certified "
        f"r + l + d_max = {res.objective:.4f} m ({res.message}; {res.generations} generations, "
        f"{res.poses_scanned} poses in the active set at the end). paper-W3's is {W3.size:.4f} m "
        f"(x{W3.size / res.objective:.2f}).",
        "- Each path alone: "
        + "; ".join(
            f"{name} {a.objective:.4f} m ({'certified' if a.certified else a.message})" for name, a in alone.items()
        )
        + f". The union costs {res.objective - max(a.objective for a in alone.values()):+.4f} m over the larger.",
    ]
    for name, rep in per_path.items():
        m = margins_row(rep)
        out.append(
            f"- Along the {name}{f' x{scale:g}' if name == 'circle' else ''}: min s = {m['min_s']:.4f}, "
            f"{m['crossings']} crossings, elevation margin {m['elevation_margin_deg']:.3f} deg, clearance "
            f"{m['clearance_margin_mm']:.3f} mm, stroke {m['stroke_margin_mm']:.3f} mm beyond the reserve; "
            f"on its bound: {m['binding']}."
        )
    return out


# ----------------------------------------------------------------------------- 3. Table 4 on both designs


def table4_specs(designs: dict, scale: float, duration):
    """Table 4's runs (``table4.specs``) on each design, on both plants, the circle at ``scale``."""
    paths = (Polygon(), Circle(orientation_scale=scale))
    return [
        spec
        for name, geom in designs.items()
        for spec in table4_study.specs(
            geom, duration, plants=PLANTS, keep_every=1000, paths=paths, label=(("design", name),)
        )
    ]


def table4_rows(outcomes, path_crossings: dict) -> pd.DataFrame:
    """Table 4's columns (the paper's values on the polygon only: our circle is scaled), with the path's
    crossings on each design and where and why a run stopped."""
    rows = []
    for o in outcomes:
        row = table4_study.run_row(o, POLYGON_PAPER)
        stop = o.summary["stop"]
        row.update(
            stop="" if stop is None else stop["limit"].split(";")[0],
            stop_s=np.nan if stop is None else stop["time"],
            path_crossings=path_crossings[(row["design"], row["path"])],
        )
        rows.append(row)
    return pd.DataFrame(rows)


def table4_lines(df: pd.DataFrame, scale: float) -> list[str]:
    """What the rerun shows, read off the table."""
    out = []
    for path in ("polygon", "circle"):
        label = path if path == "polygon" else f"circle x{scale:g}"
        w3 = df[(df.design == "paper-W3") & (df.path == path)]
        ours = df[(df.design == "certified") & (df.path == path)]
        w3c, w3m = w3[w3.plant == "casadi"], w3[w3.plant == "mujoco"]
        mj_stops = w3m[~w3m.completed]
        lo, hi = int(w3c.singular_crossings.min()), int(w3c.singular_crossings.max())
        line = (
            f"- {label}: on paper-W3 the reference path crosses s = 0 {int(w3.path_crossings.iloc[0])} times; "
            f"the CasADi runs cross {lo if lo == hi else f'{lo} to {hi}'} time{'' if hi == 1 else 's'}"
        )
        if len(mj_stops):
            line += (
                f", and MuJoCo stops in {len(mj_stops)} of {len(w3m)} runs (first at t = "
                f"{mj_stops.stop_s.min():.3f} s, last at {mj_stops.stop_s.max():.3f} s)"
            )
        line += (
            f"; peak joint efforts up to {w3.peak_rho_rotary_Nm.max():.4g} N m and "
            f"{w3.peak_rho_prismatic_N.max():.4g} N. On the certified design the path crosses "
            f"{int(ours.path_crossings.iloc[0])} times, {int((ours.singular_crossings > 0).sum())} of "
            f"{len(ours)} runs cross, {int(ours.completed.sum())} complete, and the peaks are at most "
            f"{ours.peak_rho_rotary_Nm.max():.4g} N m and {ours.peak_rho_prismatic_N.max():.4g} N "
            f"({w3.peak_rho_rotary_Nm.max() / ours.peak_rho_rotary_Nm.max():.3g} and "
            f"{w3.peak_rho_prismatic_N.max() / ours.peak_rho_prismatic_N.max():.3g} times less)."
        )
        out.append(line)
        k = {
            d: sub.set_index("controller").kappa_rms_mm
            for d, sub in df[(df.path == path) & (df.plant == "casadi") & (df["mode"] == "deterministic")].groupby(
                "design"
            )
        }
        out.append(
            "  - kappa_rms, deterministic, CasADi plant, certified vs paper-W3: "
            + ", ".join(f"{c.upper()} {k['certified'][c]:.4f} vs {k['paper-W3'][c]:.4f} mm" for c in CONTROLLERS)
            + "."
        )
        both = ours.pivot_table(index=["controller", "mode"], columns="plant", values="kappa_rms_mm")
        if ours.completed.all() and len(both):
            gap = max_rel(both["mujoco"], both["casadi"])
            out.append(
                f"  - On the certified design MuJoCo's kappa_rms is within {100 * gap:.3f} % of the CasADi "
                "plant's in every case: a joint-actuated plant runs what the task-space plant runs."
            )
    return out


# ----------------------------------------------------------------------------- 4. s(t)


def s_series(task: PathTask, geom: Geometry) -> tuple[np.ndarray, np.ndarray]:
    t = task.times
    return t, kin.margins(task.poses_at(t), geom, LIMITS)["singularity"] + LIMITS.s_min


def s_figure(designs: dict, paths: dict, scale: float):
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), constrained_layout=True, sharey=True)
    colors = {"paper-W3": "tab:red", "certified": "tab:blue"}
    for ax, (name, task) in zip(axes, paths.items()):
        for dname, geom in designs.items():
            t, s = s_series(task, geom)
            ax.plot(
                t,
                s,
                color=colors[dname],
                lw=1.3,
                label=f"{dname} (r + l + d_max = {geom.size:.3f} m), min s = {s.min():.3f}",
            )
            cross = task.certify(geom, LIMITS).crossings
            if cross:
                ax.plot(
                    cross,
                    np.zeros(len(cross)),
                    "|",
                    color=colors[dname],
                    ms=12,
                    mew=2,
                    label=f"{dname}: {len(cross)} crossings of s = 0",
                )
        ax.axhline(LIMITS.s_min, color="black", ls="--", lw=1, label=f"s_min = {LIMITS.s_min:g}")
        ax.axhline(0.0, color="gray", lw=0.8)
        ax.set_title(name if name == "polygon" else f"circle, orientation x{scale:g}")
        ax.set_xlabel("t (s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=1, frameon=False)
    axes[0].set_ylabel("s = det J / det J(home) (1)")
    fig.suptitle(
        "The singularity margin s along each reference path: paper-W3 and the design certified for both paths",
        fontsize=10,
    )
    return fig


# ----------------------------------------------------------------------------- the study


def main(out_dir="results", budget="full", scheduler=None) -> list[Path]:
    out = Path(out_dir)
    b = BUDGETS[budget]
    t_start = time.perf_counter()
    seconds = {}
    with open_executor(scheduler, workers=1 if scheduler is None else None) as ex:
        print(
            f"task_design: bisecting the circle's orientation scale (tol {b['tol']:g}), then the frontier",
            file=sys.stderr,
        )
        t0 = time.perf_counter()
        front, info = frontier(b, ex)
        seconds["frontier"] = time.perf_counter() - t0
        scale = UNION_SCALE if UNION_SCALE <= info["k_max"] else info["k_max"]
        print(f"task_design: one design for the polygon and the circle x{scale:g}", file=sys.stderr)
        t0 = time.perf_counter()
        union, alone, per_path, paths = union_design(b, ex, scale)
        seconds["union design"] = time.perf_counter() - t0
        designs = {"paper-W3": W3, "certified": union.geometry}
        path_crossings = {
            (d, p): len(task.certify(g, LIMITS).crossings) for d, g in designs.items() for p, task in paths.items()
        }
        specs = table4_specs(designs, scale, b["duration"])
        print(f"task_design: Table 4 on both designs, {len(specs)} runs", file=sys.stderr)
        t0 = time.perf_counter()
        outcomes = run_batch(specs, executor=ex, workers=1 if ex is None else None, progress=True)
        seconds["Table 4 runs"] = time.perf_counter() - t0
    table = table4_rows(outcomes, path_crossings)
    total = time.perf_counter() - t_start

    paths_out = [
        write_text(out / "task_design_frontier.csv", front.to_csv(index=False)),
        write_text(out / "task_design_table4.csv", table.to_csv(index=False)),
        union.save(out / "task_design_union.json"),
    ]
    g = union.geometry
    md = [
        "# From a task to a robot that can run it",
        "",
        f"Reach limits of SPEC section 1, with {1e3 * PATH_RESERVE:g} mm of stroke kept free at each end for the "
        f"controllers' tracking error (as `rprs optimize --path`). Every design is certified over the whole "
        f"continuous path (samples every 10 ms, each local minimum refined). GA: seed {SEED}, population "
        f"{b['pop']}, at most {b['generations']} generations"
        + (f"; quick: bisection to {b['tol']:g}, three scales, 10 s runs" if budget == "quick" else "")
        + ".",
        "",
        "## 1. The smallest certified design against the circle's orientation scale",
        "",
        *frontier_lines(front, info),
        "",
        markdown_table(front.drop(columns=["alpha_amplitude_deg", "beta_amplitude_deg", "generations"])),
        "",
        f"## 2. One design for the polygon and the circle x{scale:g}",
        "",
        *union_lines(union, alone, per_path, scale),
        "",
        f"Its design file is `task_design_union.json`: `rprs simulate --design {out / 'task_design_union.json'} "
        f"--path circle --orientation-scale {scale:g}` runs it.",
        "",
        "## 3. Table 4 on the certified design and on paper-W3",
        "",
        f"The same two paths on both designs (the polygon, and the circle x{scale:g}, since no design within eq. 32 "
        f"follows the paper's circle: k_max = {info['k_max']:.4f}). 'disturbed' is SPEC's noise and external "
        "disturbance with seed 0, 'deterministic' switches them off. `path_crossings` counts the sign changes of s "
        "along the whole reference path; `singular_crossings` those of the run itself"
        f"{' (the first 10 s only)' if b['duration'] else ''}. MuJoCo, a joint-actuated plant, stops at a crossing.",
        "",
        *table4_lines(table, scale),
        "",
        "The paper's Table 4 is on paper-W3; its polygon values are beside our polygon rows. Its circle is at "
        "scale 1 ("
        + ", ".join(
            f"{c.upper()} {PAPER[('circle', c)][0]:g} mm / {PAPER[('circle', c)][1]:g} deg" for c in CONTROLLERS
        )
        + "), which no design here can follow, so it has no row "
        "beside ours (`python -m studies.table4` reruns it).",
        "",
    ]
    for design in ("certified", "paper-W3"):
        md += [f"### {design}", "", markdown_table(table[table.design == design].drop(columns=["design"])), ""]
    md += [
        "## 4. s(t) along both paths",
        "",
        "`task_design_s.png`: s = det J / det J(home) along the reference paths, on paper-W3 and on the certified "
        f"design (r + l + d_max = {g.size:.4f} m), with the limit s_min = {LIMITS.s_min:g}.",
        "",
        "## Time",
        "",
        f"This {budget} run took {total:.0f} s: "
        + ", ".join(f"{k} {v:.0f} s" for k, v in seconds.items())
        + f" ({'Dask ' + scheduler if scheduler else 'one process'}).",
        "",
    ]
    paths_out.append(write_text(out / "task_design.md", "\n".join(md) + "\n"))
    paths_out.append(save_figure(frontier_figure(front, info), out / "task_design_frontier.png"))
    paths_out.append(save_figure(s_figure(designs, paths, scale), out / "task_design_s.png"))

    print(
        f"\nlargest orientation scale of the circle: k_max = {info['k_max']:.4f}; paper-W3 is certified to "
        f"k = {info['w3_k']:.4f}"
    )
    print(
        f"union design (polygon + circle x{scale:g}): r = {g.r:.4f} m, l = {g.l:.4f} m, d_max = {g.d_max:.4f} m, "
        f"r + l + d_max = {union.objective:.4f} m (paper-W3 {W3.size:.4f} m)"
    )
    print(
        "Table 4, deterministic, CasADi plant, kappa_rms mm / peak |rho| N m, N / crossings "
        "(paper's value beside ours on the polygon):"
    )
    det = table[(table["mode"] == "deterministic") & (table.plant == "casadi")]
    for r in det.itertuples():
        paper = f"   paper {r.paper_kappa_rms_mm:5.2f}" if r.path == "polygon" else ""
        print(
            f"  {r.design:10s} {r.path:8s} {r.controller:5s} {r.kappa_rms_mm:8.4f} / {r.peak_rho_rotary_Nm:10.4g}, "
            f"{r.peak_rho_prismatic_N:10.4g} / {r.singular_crossings}{paper}"
        )
    print(f"task_design: {total:.0f} s ({', '.join(f'{k} {v:.0f} s' for k, v in seconds.items())})")
    for p in paths_out:
        print(f"wrote {p}")
    return paths_out


if __name__ == "__main__":
    run_study(main, __doc__, "task_design", scheduler=True)
