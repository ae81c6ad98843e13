"""The virtual prototype: the CasADi plant against MuJoCo, the same controllers in the loop.

    python -m studies.virtual_prototype [--out results] [--quick]

Cases (SPEC section 6): design vp, the polygon and the circle with orientation x 0.2,
CTC, PCWO and PC, deterministic and with noise; and the paper's circle on paper-W3,
which a joint-actuated plant cannot follow past the first forward-singularity crossing.
Writes virtual_prototype.csv and virtual_prototype.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from control.mujoco_plant import simulate_mujoco
from control.paths import path
from control.simulate import CONTROLLERS, Disturbances, simulate
from dynamics.params import DESIGNS

from ._io import markdown_table, run_study, write_text


def main(out_dir="results", budget="full") -> list[Path]:
    out = Path(out_dir)
    duration = 10.0 if budget == "quick" else None
    rows = []
    for design, name, scale in (("vp", "polygon", 1.0), ("vp", "circle", 0.2), ("paper-W3", "circle", 1.0)):
        for mode, dist in (("deterministic", Disturbances.off()), ("with noise", Disturbances())):
            for c in CONTROLLERS:
                P, geom = path(name, 0.1, scale), DESIGNS[design]
                mj = simulate_mujoco(P, c, geom, duration=duration, disturbances=dist)
                ref = simulate(P, c, geom, duration=duration, disturbances=dist)
                n = len(mj.t)
                rows.append({
                    "design": design, "path": f"{name} x{scale:g}" if name == "circle" else name, "mode": mode,
                    "controller": c, "kappa_rms_casadi_mm": ref.kappa_rms_mm, "kappa_rms_mujoco_mm": mj.kappa_rms_mm,
                    "phi_rms_casadi_deg": ref.phi_rms_deg, "phi_rms_mujoco_deg": mj.phi_rms_deg,
                    "max_position_difference_mm": 1e3 * float(np.abs(mj.mu[:, :3] - ref.mu[:n, :3]).max()),
                    "max_orientation_difference_deg": float(np.degrees(np.abs(mj.mu[:, 3:] - ref.mu[:n, 3:]).max())),
                    "max_constraint_violation_m": mj.info["max_constraint_violation_m"],
                    "casadi_crossings": len(ref.singular_crossings),
                    "casadi_first_crossing_s": ref.singular_crossings[0] if ref.singular_crossings else np.nan,
                    "mujoco_completed": mj.completed, "mujoco_stop": "" if mj.stop is None else str(mj.stop),
                    "mujoco_seconds_per_100s": mj.seconds / max(mj.t[-1], 1e-9) * 100 if n else np.nan,
                })
                print(f"virtual_prototype: {design} {name} {mode} {c}: kappa {ref.kappa_rms_mm:.4f} (casadi) "
                      f"{mj.kappa_rms_mm:.4f} (mujoco) mm" + ("" if mj.completed else f"; {mj.stop}"))
    df = pd.DataFrame(rows)
    paths = [write_text(out / "virtual_prototype.csv", df.to_csv(index=False))]
    md = ["# Virtual prototype: the CasADi task-space plant against MuJoCo", "",
          "The same compiled controllers run in the loop at Ts = 1 ms. MuJoCo steps once (RK4) between "
          "updates; the platform's measured pose and rates come from its free body; the efforts go to the "
          "six actuated joints as rho = J^-T tau. Differences are over the samples both runs have. On the "
          "paper's circle and design, the joint-space plant stops at the first forward-singularity crossing, "
          "where no joint effort can hold the platform; the task-space plant runs on. The same happens "
          "on vp wherever the actual motion (not the reference, which keeps s >= 0.08) crosses the "
          "singularity: casadi_crossings counts the task-space plant's crossings in the same case.", "",
          markdown_table(df.drop(columns=["mujoco_seconds_per_100s"]))]
    paths.append(write_text(out / "virtual_prototype.md", "\n".join(md) + "\n"))
    for p in paths:
        print(f"wrote {p}")
    return paths


if __name__ == "__main__":
    run_study(main, __doc__, "virtual_prototype")
