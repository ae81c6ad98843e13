"""The 6-UPS Gough-Stewart platform through the whole toolkit, and beside the 3-RPRS (SPEC section 10).

    python -m studies.stewart [--out results] [--quick] [--scheduler ADDRESS]

1. Sizing (``design.search.optimize``, ``design.orientation.max_orientation_scale``) of the 6-UPS:
   for the box S1 held at ``robot.workspace_orientations("S1")`` (SPEC's limits), for the
   polygon of SPEC section 6 shifted up by ``robot.path_shift_z`` (0.30 m), and for the
   circle shifted up as well: at its full orientation (no design: the limit that binds, and
   the least joint angle a design would need, from a grid of (R_b, R_p)), at the largest
   orientation scale that admits a design (bisection), and at COMPARE_SCALE (SPEC's
   validation circle), which both robots follow. L_min and the stroke come from the task (SPEC section 10):
   the GA searches R_b and R_p. The 3-RPRS is sized here too, by the same ``optimize`` with
   the same budget, for the same paths unshifted (``studies.task_design``'s limits).
2. Tracking: CTC, PCWO and PC on both plants (CasADi and MuJoCo), disturbed (SPEC section 5,
   seed 0) and deterministic, on each robot's design for each path (Table 3's gains).
3. The two robots for the same motion: size (each its own objective), peak efforts (the
   6-UPS has prismatic joints only, so the comparison is of forces), kappa_rms and phi_rms.

Timed tasks keep a stroke reserve free at each end of the travel for the controllers'
tracking error: the 3-RPRS the toolkit's PATH_RESERVE (as ``rprs optimize --path``), the
6-UPS UPS_RESERVE, since its CTC strays further (the tracking table's
``max_stroke_deviation_mm`` says by how much). Writes stewart_sizing.csv/.md,
stewart_tracking.csv/.md and stewart_compare.md, then stewart_tracking.png and
stewart_design.png, and prints where. --quick: a small GA, a coarse bisection and 2 s runs.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from rprs.control import CONTROLLERS, run_batch
from rprs.design import BoxTask, PathTask
from rprs.design.orientation import max_orientation_scale
from rprs.design.search import design_of, optimize, sized_for_task
from rprs.dynamics.effort import TaskSamples, efforts
from rprs.dynamics.paths import Circle, Polygon, shifted
from rprs.dynamics.robot import get
from rprs.util.figures import legend_beneath
from rprs.util.parallel import open_executor

from . import table4 as table4_study
from ._io import markdown_table, max_rel, pyplot, run_study, save_figure, write_text

UPS, RPRS = get("ups"), get("rprs")
ROBOTS = {UPS.title.split()[0]: UPS, RPRS.title: RPRS}  # "6-UPS", "3-RPRS"
UP = UPS.path_shift_z  # m: SPEC section 10 runs section 6's paths this much higher for the 6-UPS
SEED = 1  # the GA's seed (rprs optimize's default); the runs' disturbances use seed 0, as Table 4
COMPARE_SCALE = 0.2  # the circle both robots follow: SPEC's validation circle (section 6), orientation x 0.2
UPS_RESERVE = UPS.path_reserve  # m of travel the 6-UPS's path designs keep free at each end
PATH_RESERVE = RPRS.path_reserve  # m of stroke the 3-RPRS's keep (as `rprs optimize --path`)
S1_LIMITS = UPS.limits()  # a box is reached, not followed: SPEC's limits, no reserve
UPS_LIMITS = UPS.limits(stroke_reserve=UPS_RESERVE)


def _held(name: str) -> np.ndarray:
    """The orientations the 6-UPS's named workspace is held at (S1 has its own)."""
    held = UPS.workspace_orientations(name)
    assert held is not None
    return held


S1_ORIENTATIONS = _held("S1")
RPRS_LIMITS = RPRS.limits(stroke_reserve=PATH_RESERVE)
PLANTS = ("casadi", "mujoco")
# GA population, generation cap and stall; bisection tolerance; S1's certificate grid; run length
BUDGETS: dict[str, dict[str, Any]] = {
    "full": {"pop": 50, "generations": 300, "stall": 50, "tol": 0.01, "n_xy": None, "duration": None},
    "quick": {"pop": 16, "generations": 25, "stall": 10, "tol": 0.25, "n_xy": 11, "duration": 2.0},
}
KEEP_EVERY = 10  # the runs' time series, every 10 ms
# A limit "binds" at a design when its certified margin is below this share of the unit the GA compares it in.
BINDS = 1e-3
GRID = 31  # (R_b, R_p) per axis of the search for the least joint angle the full circle needs
_DISPLAY = {"rad": ("deg", math.degrees(1.0)), "m": ("mm", 1e3), "": ("", 1.0)}


def robot_name(rob) -> str:
    """The short name the tables use: "6-UPS" or "3-RPRS"."""
    return next(k for k, r in ROBOTS.items() if r is rob)


def circle(k: float, rob=UPS):
    """SPEC's circle at orientation scale k, raised by the robot's ``path_shift_z``."""
    return shifted(Circle(orientation_scale=k), rob.path_shift_z)


def polygon(rob=UPS):
    return shifted(Polygon(), rob.path_shift_z)


def margin_column(rob, name: str) -> tuple[str, float]:
    """A limit's table column (its margin in deg, mm or as it is) and the factor from the limit's own unit."""
    unit, factor = _DISPLAY[rob.limit_units.get(name, "")]
    return (f"{name}_margin_{unit}" if unit else f"{name}_margin"), factor


def binding(rob, report) -> list[str]:
    """The limits a certified design sits on: margin below BINDS of each limit's unit."""
    return [n for n in rob.limit_names if report.worst[n].margin < BINDS * rob.limit_scale[n]]


def own_columns(df: pd.DataFrame, robot: str) -> pd.DataFrame:
    """A robot's rows of a table, without the robot column and the columns that are not its own (all NaN)."""
    return df[df.robot == robot].drop(columns=["robot"]).dropna(axis=1, how="all")


# ----------------------------------------------------------------------------- 1. sizing


def _certificate_columns(rob, report) -> dict:
    """A certificate's least margin per limit (deg, mm or as it is; NaN without one) and its crossings."""
    row = {}
    for name in rob.limit_names:
        col, factor = margin_column(rob, name)
        row[col] = np.nan if report is None else factor * float(report.worst[name].margin)
    row["crossings"] = np.nan if report is None else len(report.crossings)
    return row


def size_row(rob, task_name: str, res, limits, scale=None, source: str = "GA") -> dict:
    """One sizing: the design, its size, its certificate's least margin per limit, what binds."""
    row = {
        "robot": robot_name(rob),
        "task": task_name,
        "orientation_scale": np.nan if scale is None else float(scale),
        "stroke_reserve_mm": 1e3 * limits.stroke_reserve,
        "certified": bool(res.certified),
        "feasible": bool(res.feasible),
    }
    row.update({f"{v.name}_m": float(x) for v, x in zip(rob.variables, res.x)})
    row["size_m"] = float(res.objective) if res.feasible else np.nan
    row["objective"] = " + ".join(v.name for v in rob.variables)
    report = res.report
    if report is None and res.task is not None:  # nothing feasible: the certificate of the closest design found
        try:
            report = res.task.certify(design_of(rob, res.x), limits)
        except ValueError:  # no design at all (a length of zero): nothing to certify
            report = None
    row.update(_certificate_columns(rob, report))
    if res.certified:
        row["binding"] = ", ".join(binding(rob, report)) or "none"
    else:
        row["binding"] = ", ".join(res.binding) or "n/a"
    row.update(source=source, generations=res.generations, evaluations=res.evaluations, seconds=round(res.seconds, 1))
    return row


def needed_angles(row: dict) -> dict[str, float]:
    """The joint angles (deg) a design of the sizing table needs where it breaks its limits of ``UPS_LIMITS``."""
    out = {}
    for name in ANGLE_LIMITS:
        m = row.get(f"{name}_margin_deg", np.nan)
        if np.isfinite(m) and m < 0:
            out[name] = math.degrees(getattr(UPS_LIMITS, f"{name}_max")) - m
    return out


ANGLE_LIMITS = {"ujoint": "universal", "sjoint": "spherical"}  # the 6-UPS's joint-angle limits, by joint


def least_angle(task, name: str, limits, n: int = GRID) -> dict:
    """The least angle of one joint-angle limit (``name``: "ujoint" or "sjoint") any 6-UPS design needs along a task.

    The angle depends on R_b and R_p only (L_min and the stroke come from the task). A grid of
    n x n (R_b, R_p) over the bounds, each with L_min and the stroke set from the task's seed
    poses, then a finer grid (n x n over one step each side) about the best; the designs that
    meet every other limit on the seed poses and are buildable are kept, and the one whose
    worst angle is least is set from the whole task (``search.sized_for_task``) and certified along it.

    Returns
    -------
    dict: ``geometry``, its certificate ``report``, the angle it needs (``deg``) and whether it
    meets every other limit along the whole task (``others_met``); empty when no design on the
    grid meets the other limits.
    """
    poses = task.seed_poses()
    lo = np.array([v.low for v in UPS.variables])
    hi = np.array([v.high for v in UPS.variables])
    a, b = lo[:2].copy(), hi[:2].copy()
    best = None
    for _ in range(2):
        g0, g1 = np.linspace(a[0], b[0], n), np.linspace(a[1], b[1], n)
        R0, R1 = (x.ravel() for x in np.meshgrid(g0, g1, indexing="ij"))
        X = UPS.sized_for_poses(
            np.column_stack([R0, R1, hi[2] * np.ones_like(R0), hi[3] * np.ones_like(R0)]), poses, limits
        )
        ok = np.all((X >= lo) & (X <= hi), axis=1) & (UPS.design_margins(X, limits)["buildable"] >= 0)
        if not ok.any():
            break
        X = X[ok]
        w = UPS.worst_margin(UPS.margins(poses, UPS.batch_of_x(X), limits))
        others = np.all([w[k].min(axis=1) >= 0 for k in UPS.limit_names if k != name], axis=0)
        if not others.any():
            break
        m = np.where(others, w[name].min(axis=1), -np.inf)
        best = X[int(np.argmax(m))]
        step = (b - a) / (n - 1)
        a, b = np.maximum(best[:2] - step, lo[:2]), np.minimum(best[:2] + step, hi[:2])
    if best is None:
        return {}
    row, report, _ = sized_for_task(UPS, task, best, poses, limits)  # L_min and the stroke from the whole task
    geom = design_of(UPS, row)
    need = math.degrees(getattr(limits, f"{name}_max") - report.worst[name].margin)
    others_met = all(report.worst[k].margin >= 0 for k in UPS.limit_names if k != name)
    return {"geometry": geom, "x": row, "report": report, "deg": need, "others_met": others_met}


def least_angle_row(task_name: str, found: dict, name: str, limits, seconds: float) -> dict:
    """The sizing table's row of ``least_angle``'s design (not certified: it breaks ``name``)."""
    row = {
        "robot": robot_name(UPS),
        "task": task_name,
        "orientation_scale": 1.0,
        "stroke_reserve_mm": 1e3 * limits.stroke_reserve,
        "certified": False,
        "feasible": False,
    }
    row.update({f"{v.name}_m": float(x) for v, x in zip(UPS.variables, found["x"])})
    row["size_m"] = float(found["geometry"].size)
    row["objective"] = " + ".join(v.name for v in UPS.variables)
    row.update(_certificate_columns(UPS, found["report"]))
    row["binding"] = ", ".join(found["report"].broken) or "none"
    row.update(source=f"least {name} angle, {GRID} x {GRID} grid", generations=np.nan, evaluations=np.nan)
    row["seconds"] = round(seconds, 1)
    return row


def sizing(b: dict, ex) -> tuple[pd.DataFrame, dict, dict]:
    """Every sizing of the study: (the table, the designs the runs use, what the bisection found)."""
    opts = dict(seed=SEED, pop=b["pop"], generations=b["generations"], stall=b["stall"], executor=ex)
    rows, designs = [], {}

    def say(text):
        print(f"stewart: {text}", file=sys.stderr)

    say("sizing the 6-UPS for S1")
    box = BoxTask(UPS.workspaces["S1"], UPS.workspace_orientations("S1"), **({"n_xy": b["n_xy"]} if b["n_xy"] else {}))
    res = optimize(box, robot="ups", limits=S1_LIMITS, task_sized=True, **opts)
    rows.append(size_row(UPS, "S1", res, S1_LIMITS))
    designs[("6-UPS", "S1")] = res

    say("sizing the 6-UPS for the shifted polygon")
    res = optimize(PathTask(polygon()), robot="ups", limits=UPS_LIMITS, **opts)
    rows.append(size_row(UPS, "polygon", res, UPS_LIMITS))
    designs[("6-UPS", "polygon")] = res

    say("the 6-UPS for the shifted circle, at its full orientation")
    res = optimize(PathTask(circle(1.0)), robot="ups", limits=UPS_LIMITS, **opts)
    rows.append(size_row(UPS, "circle", res, UPS_LIMITS, scale=1.0))
    least = {}
    angle = next((n for n in res.binding if n in ANGLE_LIMITS), None) if not res.feasible else None
    if angle is not None:
        say(f"the least {ANGLE_LIMITS[angle]}-joint angle a design needs along the full circle")
        t0 = time.perf_counter()
        least = least_angle(PathTask(circle(1.0)), angle, UPS_LIMITS)
        if least:
            rows.append(least_angle_row(f"circle, least {angle}", least, angle, UPS_LIMITS, time.perf_counter() - t0))
        least["limit"] = angle

    say(f"bisecting the shifted circle's orientation scale (tol {b['tol']:g})")
    steps: list[dict] = []
    k_max, at_max = max_orientation_scale(
        lambda k: PathTask(circle(k)),
        tol=b["tol"],
        robot="ups",
        limits=UPS_LIMITS,
        progress=steps.append,
        **opts,
    )
    if k_max is None:
        raise RuntimeError(f"the 6-UPS admits no design even for the shifted circle at scale 0: {at_max.message}")
    rows.append(size_row(UPS, "circle at k_max", at_max, UPS_LIMITS, scale=k_max, source="bisection"))
    fails = [h["orientation_scale"] for h in steps if not h["certified"] and h["orientation_scale"] > k_max]
    bisection = {"k_max": k_max, "tol": b["tol"], "upper": min(fails) if fails else None}

    scale = COMPARE_SCALE if k_max >= COMPARE_SCALE else k_max
    bisection["scale"] = scale
    say(f"sizing the 6-UPS for the shifted circle x{scale:g}")
    res = optimize(PathTask(circle(scale)), robot="ups", limits=UPS_LIMITS, **opts)
    rows.append(size_row(UPS, f"circle x{scale:g}", res, UPS_LIMITS, scale=scale))
    designs[("6-UPS", "circle")] = res

    say(f"sizing the 3-RPRS for the same paths unshifted (polygon, circle x{scale:g})")
    for name, task in (("polygon", PathTask(polygon(RPRS))), (f"circle x{scale:g}", PathTask(circle(scale, RPRS)))):
        res = optimize(task, robot="rprs", limits=RPRS_LIMITS, **opts)
        rows.append(size_row(RPRS, name, res, RPRS_LIMITS, scale=scale if name.startswith("circle") else None))
        designs[("3-RPRS", name.split()[0])] = res
    for key in (("6-UPS", "polygon"), ("6-UPS", "circle"), ("3-RPRS", "polygon"), ("3-RPRS", "circle")):
        if not designs[key].certified:
            raise RuntimeError(f"the {key[0]} has no certified design for the {key[1]}: {designs[key].message}")
    bisection["least"] = least
    return ordered(pd.DataFrame(rows)), designs, bisection


def ordered(df: pd.DataFrame) -> pd.DataFrame:
    """The sizing table's columns in reading order: the task, every robot's variables, the size, the margins."""
    variables = [f"{v.name}_m" for rob in ROBOTS.values() for v in rob.variables]
    margins = [margin_column(rob, n)[0] for rob in ROBOTS.values() for n in rob.limit_names]
    margins = list(dict.fromkeys(margins))  # a limit both robots have (the singularity) once
    head = [c for c in df.columns if c not in variables + margins]
    at = head.index("objective") + 1
    cols = head[: head.index("size_m")] + [c for c in variables if c in df] + head[head.index("size_m") : at]
    return df[cols + [c for c in margins if c in df] + head[at:]]


def sizing_lines(df: pd.DataFrame, bis: dict) -> list[str]:
    """What the sizing table shows, read off it."""
    ups = df[df.robot == "6-UPS"].set_index("task")
    s1, poly, full = ups.loc["S1"], ups.loc["polygon"], ups.loc["circle"]
    scale = bis["scale"]
    here = ups.loc[f"circle x{scale:g}"]
    at_max = ups.loc["circle at k_max"]

    def design(r) -> str:
        return ", ".join(f"{v.name} = {r[f'{v.name}_m']:.4f} m" for v in UPS.variables)

    out = [
        f"- S1 (27 orientations, SPEC's limits): {'certified' if s1.certified else 'not certified'}, "
        f"R_b + R_p + L_min + stroke = {s1.size_m:.4f} m ({design(s1)}); on its bound: {s1.binding}. "
        f"The spherical joints keep {s1.sjoint_margin_deg:.2f} deg, the universal joints "
        f"{s1.ujoint_margin_deg:.2f} deg, s stays {s1.singularity_margin:.3f} above s_min.",
        f"- The polygon, 0.30 m up: {'certified' if poly.certified else 'not certified'}, "
        f"{poly.size_m:.4f} m ({design(poly)}); on its bound: {poly.binding}.",
    ]
    needs = needed_angles(full.to_dict())
    need_text = " and ".join(f"{v:.1f} deg of {ANGLE_LIMITS[k]} joint" for k, v in needs.items())
    line = (
        f"- The full circle, 0.30 m up: {'no design' if not full.feasible else 'a design'} within "
        f"{UPS.bounds_source}'s bounds; the limit that binds: {full.binding}. The closest design the GA "
        f"found ({design(full)}) would need {need_text or 'no more than the limits'}."
    )
    least = bis["least"]
    key = f"circle, least {least.get('limit')}"
    if key in ups.index:
        r = ups.loc[key]
        deg = needed_angles(r.to_dict())[least["limit"]]
        line += (
            f" Over a {GRID} x {GRID} grid of (R_b, R_p) across the bounds, refined about its best, the designs "
            f"that meet every other limit need at least {deg:.2f} deg of {ANGLE_LIMITS[least['limit']]} joint "
            f"({design(r)}, certified along the whole path with that one limit left out: "
            f"{'every other limit met' if least['others_met'] else 'another limit broken too'}); "
            "SPEC: about 61 deg."
        )
    out.append(line)
    upper = bis["upper"]
    bracket = f"; the search found none at k = {upper:g}" if upper is not None else ""
    out.append(
        f"- The largest orientation scale of the shifted circle that admits a design: k_max = "
        f"{bis['k_max']:.4f} (bisection to {bis['tol']:g}{bracket}). There, {at_max.size_m:.4f} m "
        f"({design(at_max)}); on its bound: {at_max.binding}."
    )
    out.append(
        f"- The circle x{scale:g}, which both robots follow: {here.size_m:.4f} m ({design(here)}); on its bound: "
        f"{here.binding}."
    )
    return out


# ----------------------------------------------------------------------------- 2. tracking


def tracked(designs: dict, scale: float):
    """(robot, task, path, geometry) of every path a robot's design was sized for and follows."""
    for (robot, path_name), res in designs.items():
        if path_name == "S1":
            continue
        rob = ROBOTS[robot]
        if path_name == "polygon":
            yield robot, "polygon", polygon(rob), res.geometry
        else:
            yield robot, f"circle x{scale:g}", circle(scale, rob), res.geometry


def tracking_specs(designs: dict, scale: float, duration) -> list:
    """Table 4's runs (``table4.specs``: every controller and mode) on each robot's design for each path."""
    out = []
    for robot, task, path, geom in tracked(designs, scale):
        label = (("robot", robot), ("task", task))
        out += table4_study.specs(geom, duration, plants=PLANTS, keep_every=KEEP_EVERY, paths=(path,), label=label)
    return out


def stroke_deviation(o) -> float:
    """The largest |q_i - q_i,ref| over the prismatic joints along a run's kept samples, m."""
    rob = ROBOTS[dict(o.spec.labels)["robot"]]
    cols = [i for i, k in enumerate(rob.kinds) if k == "prismatic"]
    if not len(o.t):
        return np.nan
    q = rob.ik(o.mu, o.spec.geometry).q[:, cols]
    q_r = rob.ik(o.spec.path(o.t)[0], o.spec.geometry).q[:, cols]
    return float(np.max(np.abs(q - q_r)))


def tracking_row(o) -> dict:
    lab, s, r = dict(o.spec.labels), o.summary, o.row()
    stop = s["stop"]
    reserve = (UPS_LIMITS if lab["robot"] == "6-UPS" else RPRS_LIMITS).stroke_reserve
    return {
        "robot": lab["robot"],
        "task": lab["task"],
        "mode": lab["mode"],
        "controller": o.spec.controller,
        "plant": o.spec.plant,
        "kappa_rms_mm": s["kappa_rms_mm"],
        "phi_rms_deg": s["phi_rms_deg"],
        "peak_force_N": r["peak_rho_prismatic_N"],
        "peak_torque_Nm": np.nan if r["peak_rho_rotary_Nm"] is None else r["peak_rho_rotary_Nm"],
        "max_stroke_deviation_mm": 1e3 * stroke_deviation(o),
        "stroke_reserve_mm": 1e3 * reserve,
        "crossings": len(s["singular_crossings"]),
        "completed": s["completed"],
        "stop": "" if stop is None else stop["message"],
        "seconds": round(s["seconds"], 2),
    }


def tracking_lines(df: pd.DataFrame) -> list[str]:
    """What the runs show, read off the table."""
    out = []
    for robot in ROBOTS:
        sub = df[df.robot == robot]
        done = sub[sub.completed]
        stopped = sub[~sub.completed]
        line = f"- {robot}: {len(done)} of {len(sub)} runs complete"
        if len(stopped):
            line += "; stopped: " + "; ".join(
                f"{r.controller.upper()} {r.plant} {r.mode} on the {r.task} ({r.stop})" for r in stopped.itertuples()
            )
        dev, reserve = sub.max_stroke_deviation_mm.max(), sub.stroke_reserve_mm.iloc[0]
        worst = sub.loc[sub.max_stroke_deviation_mm.idxmax()]
        line += (
            f". The largest deviation of a prismatic joint from its reference is {dev:.2f} mm "
            f"({worst.controller.upper()}, {worst['mode']}, the {worst.task}), "
            f"{'within' if dev <= reserve else 'beyond'} the {reserve:g} mm reserve"
        )
        if reserve > 1e3 * PATH_RESERVE and dev > 1e3 * PATH_RESERVE:
            line += f" and beyond the toolkit's {1e3 * PATH_RESERVE:g} mm path reserve, hence this robot's larger one"
        both = done.pivot_table(index=["task", "controller", "mode"], columns="plant", values="kappa_rms_mm")
        both = both.dropna()
        if len(both) and set(PLANTS) <= set(both.columns):
            line += (
                f"; MuJoCo's kappa_rms is within {100 * max_rel(both['mujoco'], both['casadi']):.2f} % of the "
                f"CasADi plant's on the {len(both)} cases both plants complete"
            )
        out.append(line + ".")
    return out


# ----------------------------------------------------------------------------- 3. the two robots compared


def reference_efforts(designs: dict, scale: float) -> pd.DataFrame:
    """Peak efforts along each reference path (nominal plant, no friction), per robot and path."""
    rows = []
    for robot, task, path, geom in tracked(designs, scale):
        e = efforts(TaskSamples.from_path(path), geom)
        rows.append(
            {
                "robot": robot,
                "task": task,
                "ref_peak_force_N": float(e.peak_force[0]),
                "ref_peak_torque_Nm": float(e.peak_torque[0]) if e.has("revolute") else np.nan,
            }
        )
    return pd.DataFrame(rows)


def compare_table(sizes: pd.DataFrame, track: pd.DataFrame, ref: pd.DataFrame, mode: str) -> pd.DataFrame:
    """Per path and robot: size, peak efforts, and each controller's kappa_rms and phi_rms (CasADi plant)."""
    rows = []
    for r in ref.itertuples():
        size = sizes[(sizes.robot == r.robot) & (sizes.task == r.task)].iloc[0]
        row = {
            "task": r.task,
            "robot": r.robot,
            "size_m": size.size_m,
            "objective": size.objective,
            "ref_peak_force_N": r.ref_peak_force_N,
            "ref_peak_torque_Nm": r.ref_peak_torque_Nm,
        }
        runs = track[(track.robot == r.robot) & (track.task == r.task) & (track.plant == "casadi")]
        runs = runs[runs["mode"] == mode].set_index("controller")
        for c in CONTROLLERS:
            row[f"{c}_kappa_rms_mm"] = runs.kappa_rms_mm[c]
        for c in CONTROLLERS:
            row[f"{c}_phi_rms_deg"] = runs.phi_rms_deg[c]
        row["peak_force_N"] = runs.peak_force_N.max()
        row["completed"] = bool(runs.completed.all())
        rows.append(row)
    return pd.DataFrame(rows)


def compare_lines(cmp: pd.DataFrame) -> list[str]:
    """What the comparison shows, read off its (deterministic) table."""
    out = []
    for task, sub in cmp.groupby("task", sort=False):
        u, r = (sub[sub.robot == name].iloc[0] for name in ("6-UPS", "3-RPRS"))
        ku = {c: u[f"{c}_kappa_rms_mm"] for c in CONTROLLERS}
        kr = {c: r[f"{c}_kappa_rms_mm"] for c in CONTROLLERS}
        best_u, best_r = min(ku, key=ku.__getitem__), min(kr, key=kr.__getitem__)
        out.append(
            f"- {task}: the 6-UPS's size is {u.size_m:.4f} m ({u.objective}), the 3-RPRS's {r.size_m:.4f} m "
            f"({r.objective}); "
            f"peak leg force along the reference {u.ref_peak_force_N:.3g} N against the 3-RPRS's "
            f"{r.ref_peak_force_N:.3g} N on its sliders (x{u.ref_peak_force_N / r.ref_peak_force_N:.2f}), "
            f"whose revolute joints also need {r.ref_peak_torque_Nm:.3g} N m, which the 6-UPS has no joint for; "
            f"in the runs the largest |rho| is {u.peak_force_N:.3g} N against {r.peak_force_N:.3g} N."
        )
        out.append(
            "  - kappa_rms, 6-UPS against 3-RPRS: "
            + ", ".join(f"{c.upper()} {ku[c]:.3f} vs {kr[c]:.3f} mm" for c in CONTROLLERS)
            + "; phi_rms: "
            + ", ".join(
                f"{c.upper()} {u[f'{c}_phi_rms_deg']:.4f} vs {r[f'{c}_phi_rms_deg']:.4f} deg" for c in CONTROLLERS
            )
            + f". The least kappa_rms: {best_u.upper()} on the 6-UPS, {best_r.upper()} on the 3-RPRS."
        )
    return out


# ----------------------------------------------------------------------------- figures

COLORS = {"ctc": "tab:red", "pcwo": "tab:orange", "pc": "tab:blue"}
STYLES = {"6-UPS": "-", "3-RPRS": "--"}


def tracking_figure(outcomes, tasks):
    """kappa(t) and phi(t) of every controller on both robots, deterministic, CasADi plant, per path."""
    plt = pyplot()
    fig, axes = plt.subplots(2, len(tasks), figsize=(6 * len(tasks), 6.5), constrained_layout=True, sharex="col")
    for j, task in enumerate(tasks):
        for o in outcomes:
            lab = dict(o.spec.labels)
            if lab["task"] != task or lab["mode"] != "deterministic" or o.spec.plant != "casadi":
                continue
            style = dict(color=COLORS[o.spec.controller], ls=STYLES[lab["robot"]], lw=1.1)
            name = f"{lab['robot']} {o.spec.controller.upper()}"
            o.plot("errors", ax=axes[:, j], label=name, **style)
        axes[0, j].set_title(f"{task} (6-UPS 0.30 m higher), deterministic, CasADi plant", fontsize=10)
        axes[0, j].set_xlabel("")  # t is shared with the panel below
    legend_beneath(fig, axes, fontsize=8)
    fig.suptitle("The pose errors' norms against time: 6-UPS (solid) and 3-RPRS (dashed), each controller")
    return fig


def _draw(ax, geom, mu, title: str, highlight=()):
    """A 6-UPS design at a pose: the base and platform hexagons, the legs (those in ``highlight`` in red)."""
    from matplotlib.ticker import MaxNLocator

    A = geom.base_joints
    B = UPS.ik(np.asarray(mu, dtype=float), geom).B
    for pts, color in ((A, "0.4"), (B, "tab:olive")):
        ring = np.vstack([pts, pts[:1]])
        ax.plot(*(1e3 * ring.T), color=color, lw=1.5)
    for i in range(len(A)):
        hot = (i + 1) in highlight
        seg = np.stack([A[i], B[i]])
        ax.plot(*(1e3 * seg.T), color="tab:red" if hot else "tab:blue", lw=2.2 if hot else 1.6)
        ax.text(*(1e3 * (0.5 * (A[i] + B[i]))), f"{i + 1}", fontsize=7)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title(title, fontsize=9)
    reach = 1e3 * max(geom.R_b, geom.R_p) * 1.2
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_zlim(0, 1e3 * (float(mu[2]) + 0.05))
    for axis in (ax.xaxis, ax.yaxis):  # fewer ticks: at the default density their labels run together
        axis.set_major_locator(MaxNLocator(5))
    ax.tick_params(labelsize=8)


def design_figure(designs: dict):
    """The 6-UPS designs sized for S1 and for the polygon, each at the pose where its legs come closest."""
    plt = pyplot()
    fig = plt.figure(figsize=(12, 5.2), constrained_layout=True)
    for j, (task, key) in enumerate((("S1", ("6-UPS", "S1")), ("the shifted polygon", ("6-UPS", "polygon")))):
        res = designs[key]
        w = res.report.worst["collision"]
        ax = fig.add_subplot(1, 2, j + 1, projection="3d")
        pose = ", ".join(f"{v:.3g}" for v in (*(1e3 * w.pose[:3]), *np.degrees(w.pose[3:])))
        _draw(
            ax,
            res.geometry,
            w.pose,
            f"sized for {task}: R_b + R_p + L_min + stroke = {res.objective:.3f} m\n"
            f"at its least leg clearance (legs {' and '.join(map(str, w.legs or ()))}, in red, "
            f"{1e3 * w.margin:.2f} mm beyond {1e3 * S1_LIMITS.clearance:g} mm)\npose ({pose}) mm, deg",
            highlight=w.legs or (),
        )
    return fig


# ----------------------------------------------------------------------------- the study


def main(out_dir="results", budget="full", scheduler=None) -> list[Path]:
    out = Path(out_dir)
    b = BUDGETS[budget]
    t_start = time.perf_counter()
    seconds = {}
    with open_executor(scheduler, workers=1 if scheduler is None else None) as ex:
        t0 = time.perf_counter()
        sizes, designs, bis = sizing(b, ex)
        seconds["sizing"] = time.perf_counter() - t0
        scale = bis["scale"]
        specs = tracking_specs(designs, scale, b["duration"])
        print(f"stewart: {len(specs)} closed-loop runs", file=sys.stderr)
        t0 = time.perf_counter()
        outcomes = run_batch(specs, executor=ex, workers=1 if ex is None else None, progress=True)
        seconds["runs"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    track = pd.DataFrame([tracking_row(o) for o in outcomes])
    ref = reference_efforts(designs, scale)
    compare = {mode: compare_table(sizes, track, ref, mode) for mode in table4_study.MODES}
    seconds["efforts"] = time.perf_counter() - t0
    total = time.perf_counter() - t_start
    quick = f"; quick: population {b['pop']}, {b['generations']} generations, bisection to {b['tol']:g}"
    budget_text = (
        f"GA: seed {SEED}, population {b['pop']}, at most {b['generations']} generations (stall {b['stall']})"
        + (quick if budget == "quick" else "")
    )
    run_text = f"the first {b['duration']:g} s of each path" if b["duration"] else "whole paths"
    paths = [write_text(out / "stewart_sizing.csv", sizes.to_csv(index=False))]
    md = [
        "# The 6-UPS sized for SPEC's tasks, and the 3-RPRS for the same motion",
        "",
        f"6-UPS: SPEC section 10's limits; the paths 0.30 m higher, with {1e3 * UPS_RESERVE:g} mm of travel kept "
        f"free at each end; L_min and the stroke come from the task (the least and the longest leg, less and more "
        f"the reserve), so the GA searches R_b and R_p. 3-RPRS: SPEC section 1's limits with "
        f"{1e3 * PATH_RESERVE:g} mm of stroke kept free (as `studies.task_design`), sized here by `optimize` for "
        f"the same paths unshifted. Certificates: the 6-UPS's are sampled (a dense scan refined at every local "
        f"minimum of every margin), over S1's {len(S1_ORIENTATIONS)} orientations and along "
        f"every path. {budget_text}.",
        "",
        *sizing_lines(sizes, bis),
        "",
    ]
    for robot in ROBOTS:
        md += [f"## {robot}", "", markdown_table(own_columns(sizes, robot)), ""]
    paths.append(write_text(out / "stewart_sizing.md", "\n".join(md) + "\n"))
    paths.append(write_text(out / "stewart_tracking.csv", track.to_csv(index=False)))
    md = [
        "# CTC, PCWO and PC on both robots, on both plants",
        "",
        f"Each robot's design for each path (`stewart_sizing.md`), Table 3's gains, controller estimate 0.9, "
        f"friction on, Ts = 1 ms, {run_text}. 'disturbed' is SPEC section 5's noise and external disturbance "
        "(seed 0), 'deterministic' switches them off. `max_stroke_deviation_mm` is the largest distance of a "
        f"prismatic joint from its reference value (samples every {KEEP_EVERY} ms): the stroke reserve must hold it.",
        "",
        *tracking_lines(track),
        "",
    ]
    for robot in ROBOTS:
        md += [f"## {robot}", "", markdown_table(own_columns(track, robot)), ""]
    paths.append(write_text(out / "stewart_tracking.md", "\n".join(md) + "\n"))
    md = [
        "# The 6-UPS and the 3-RPRS for the same motion",
        "",
        f"The polygon and the circle x{scale:g} of SPEC section 6 (the 6-UPS's 0.30 m higher: the same motion). "
        "Each robot is sized with its own objective (the 6-UPS's counts its two radii, its leg's length and "
        "travel; the 3-RPRS's its platform radius, link and stroke): each size is what its robot needs by its "
        "own measure, not a common one. Each includes its robot's stroke reserve once (the 6-UPS's "
        f"L_min + stroke is its longest leg plus {1e3 * UPS_RESERVE:g} mm, the 3-RPRS's d_max its longest "
        f"stroke plus {1e3 * PATH_RESERVE:g} mm). "
        "The 6-UPS has prismatic joints only: its efforts are leg forces, compared with the 3-RPRS's "
        "slider forces; the 3-RPRS's revolute joints' torques have no counterpart. `ref_peak_*` are along the "
        "reference (the nominal plant's inverse dynamics, no friction, every 1 ms), `peak_force_N` the largest "
        f"|rho| of the three controllers' runs; kappa_rms and phi_rms on the CasADi plant, {run_text}.",
        "",
        "## Deterministic",
        "",
        *compare_lines(compare["deterministic"]),
        "",
        markdown_table(compare["deterministic"]),
        "",
        "## Disturbed (seed 0)",
        "",
        *compare_lines(compare["disturbed"]),
        "",
        markdown_table(compare["disturbed"]),
        "",
        "## Time",
        "",
        f"This {budget} run took {total:.0f} s: "
        + ", ".join(f"{k} {v:.0f} s" for k, v in seconds.items())
        + f" ({'Dask ' + scheduler if scheduler else 'one process'}).",
        "",
    ]
    paths.append(write_text(out / "stewart_compare.md", "\n".join(md) + "\n"))
    tasks = ["polygon", f"circle x{scale:g}"]
    paths.append(save_figure(tracking_figure(outcomes, tasks), out / "stewart_tracking.png"))
    paths.append(save_figure(design_figure(designs), out / "stewart_design.png"))

    print("\n6-UPS sizing (R_b + R_p + L_min + stroke, m; what binds):")
    for r in sizes.itertuples():
        print(f"  {r.robot:7s} {r.task:16s} {'certified' if r.certified else 'none':9s} {r.size_m:8.4f}  {r.binding}")
    print(f"largest orientation scale of the shifted circle: k_max = {bis['k_max']:.4f}")
    print("kappa_rms mm, deterministic, CasADi plant (6-UPS vs 3-RPRS):")
    for r in compare["deterministic"].itertuples():
        print(
            f"  {r.task:12s} {r.robot:7s} "
            + "  ".join(f"{c} {getattr(r, f'{c}_kappa_rms_mm'):8.4f}" for c in CONTROLLERS)
        )
    print(f"stewart: {total:.0f} s ({', '.join(f'{k} {v:.0f} s' for k, v in seconds.items())})")
    for p in paths:
        print(f"wrote {p}")
    return paths


if __name__ == "__main__":
    run_study(main, __doc__, "stewart", scheduler=True)
