"""The virtual prototype: the CasADi plant against MuJoCo, the same control law in the loop.

    python -m studies.virtual_prototype [--out results] [--quick] [--scheduler ADDRESS]

Cases (SPEC section 6): design vp, the polygon and the circle with orientation x 0.2,
CTC, PCWO and PC, deterministic and with noise; and the paper's circle on paper-W3,
which a joint-actuated plant cannot follow past the first forward-singularity crossing.
Writes virtual_prototype.csv and virtual_prototype.md.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from rprs.control import CONTROLLERS, Disturbances, RunSpec, path, run_batch
from rprs.dynamics.params import DESIGNS
from rprs.util.parallel import open_executor

from ._io import markdown_table, max_rel, run_study, write_text

CASES = (("vp", "polygon", 1.0), ("vp", "circle", 0.2), ("paper-W3", "circle", 1.0))
MODES = (("deterministic", Disturbances.off()), ("with noise", Disturbances()))


def _specs(duration):
    out = []
    for design, name, scale in CASES:
        for mode, dist in MODES:
            for c in CONTROLLERS:
                for plant in ("mujoco", "casadi"):
                    out.append(
                        RunSpec(
                            c,
                            path(name, 0.1, scale),
                            DESIGNS[design],
                            plant=plant,
                            disturbances=dist,
                            duration=duration,
                            keep_every=1,
                            labels=(("design", design), ("case", f"{name} x{scale:g}"), ("mode", mode)),
                        )
                    )
    return out


def _summary(df: pd.DataFrame) -> list[str]:
    """What the table shows, read off it."""
    vp = df[df.design == "vp"]
    done = vp[vp.mujoco_completed]
    lines = [
        f"- On vp, MuJoCo completed {len(done)} of {len(vp)} runs; over those, kappa_rms differs from the "
        f"CasADi plant's by at most {100 * max_rel(done.kappa_rms_mujoco_mm, done.kappa_rms_casadi_mm):.2f} %,"
        f" the pose by at most {float(done.max_position_difference_mm.max()):.3f} mm and "
        f"{float(done.max_orientation_difference_deg.max()):.4f} deg, and the chain stays closed to "
        f"{float(done.max_constraint_violation_m.max()):.2g} m."
        if len(done)
        else "- On vp, no MuJoCo run completed."
    ]
    for r in vp[~vp.mujoco_completed].itertuples():
        lines.append(
            f"- vp, {r.case}, {r.mode}, {r.controller.upper()}: MuJoCo {r.mujoco_stop}; the CasADi plant "
            f"crosses the singularity {r.casadi_crossings} times in the same case."
        )
    paper = df[df.design == "paper-W3"]
    stops = paper[~paper.mujoco_completed]
    if len(stops):
        lines.append(
            f"- On paper-W3, the paper's circle stopped MuJoCo in {len(stops)} of {len(paper)} runs, first "
            f"at t = {float(stops.mujoco_stop_time_s.min()):.3f} s; the task-space plant runs on through "
            f"{int(paper.casadi_crossings.max())} crossings."
        )
    return lines


def main(out_dir="results", budget="full", scheduler=None) -> list[Path]:
    out = Path(out_dir)
    duration = 10.0 if budget == "quick" else None
    specs = _specs(duration)
    print(f"virtual_prototype: {len(specs)} runs", file=sys.stderr)
    with open_executor(scheduler) as ex:
        outcomes = run_batch(specs, executor=ex, workers=1 if ex is None else None)
    rows = []
    for mj, ref in zip(outcomes[0::2], outcomes[1::2]):
        lab = dict(mj.spec.labels)
        n = len(mj.t)
        sm, sr = mj.summary, ref.summary
        rows.append(
            {
                **lab,
                "controller": mj.spec.controller,
                "kappa_rms_casadi_mm": sr["kappa_rms_mm"],
                "kappa_rms_mujoco_mm": sm["kappa_rms_mm"],
                "phi_rms_casadi_deg": sr["phi_rms_deg"],
                "phi_rms_mujoco_deg": sm["phi_rms_deg"],
                "max_position_difference_mm": 1e3 * float(np.abs(mj.mu[:, :3] - ref.mu[:n, :3]).max(initial=0.0)),
                "max_orientation_difference_deg": float(
                    np.degrees(np.abs(mj.mu[:, 3:] - ref.mu[:n, 3:]).max(initial=0.0))
                ),
                "max_constraint_violation_m": sm.get("max_constraint_violation_m", np.nan),
                "casadi_crossings": len(sr["singular_crossings"]),
                "mujoco_completed": sm["completed"],
                "mujoco_stop": "" if sm["stop"] is None else sm["stop"]["message"],
                "mujoco_stop_time_s": np.nan if sm["stop"] is None else sm["stop"]["time"],
                "mujoco_seconds": sm["seconds"],
            }
        )
    df = pd.DataFrame(rows)
    paths = [write_text(out / "virtual_prototype.csv", df.to_csv(index=False))]
    md = [
        "# Virtual prototype: the CasADi task-space plant against MuJoCo",
        "",
        "The same compiled control law runs in the loop at Ts = 1 ms. MuJoCo steps once (RK4) between updates; "
        "the platform's measured pose and rates come from its free body; the efforts go to the six actuated "
        "joints as rho = J^-T tau. Differences are over the samples both runs have. A joint-actuated plant "
        "cannot pass a forward-singularity crossing, so MuJoCo stops there; the task-space plant runs on.",
        "",
        *_summary(df),
        "",
        markdown_table(df.drop(columns=["mujoco_seconds"])),
    ]
    paths.append(write_text(out / "virtual_prototype.md", "\n".join(md) + "\n"))
    for p in paths:
        print(f"wrote {p}")
    return paths


if __name__ == "__main__":
    run_study(main, __doc__, "virtual_prototype", scheduler=True)
