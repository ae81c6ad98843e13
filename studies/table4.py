"""Regenerate Table 4: RMS tracking errors of CTC, PCWO and PC on the circle and the polygon.

    python -m studies.table4 [--out results] [--quick]

Disturbances on (seed 0), as the paper, and SPEC's deterministic mode beside it. Writes
results/table4.csv and results/table4.md, with the paper's values beside ours, the
improvements the paper quotes (85 % and 49 %), and each path's forward-singularity
crossings and peak joint efforts.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from control.paths import Circle, Polygon
from control.simulate import CONTROLLERS, Disturbances, simulate
from dynamics.params import DESIGNS

from ._io import run_study, markdown_table, write_text

# Table 4 of the paper: (kappa_rms mm, phi_rms deg) per controller and path.
PAPER = {
    ("circle", "ctc"): (3.02, 0.33), ("circle", "pcwo"): (0.84, 0.18), ("circle", "pc"): (0.43, 0.05),
    ("polygon", "ctc"): (4.49, 0.04), ("polygon", "pcwo"): (0.99, 0.02), ("polygon", "pc"): (0.54, 0.01),
}
NAMES = {"ctc": "Computed torque control (CTC)", "pcwo": "Proposed control without observer (PCWO)",
         "pc": "Proposed control with observer (PC)"}


def run_all(duration=None, modes=("disturbed", "deterministic"), progress=True):
    """Every (path, controller, mode) run on paper-W3; returns {(path, controller, mode): result}."""
    runs = {}
    for path in (Circle(), Polygon()):
        for mode in modes:
            dist = Disturbances() if mode == "disturbed" else Disturbances.off()
            for c in CONTROLLERS:
                if progress:
                    print(f"table4: {path.name} {c} {mode} ...", file=sys.stderr, flush=True)
                runs[(path.name, c, mode)] = simulate(path, c, DESIGNS["paper-W3"], duration=duration,
                                                      disturbances=dist, seed=0)
    return runs


def main(out_dir="results", budget="full") -> list[Path]:
    out = Path(out_dir)
    duration = 10.0 if budget == "quick" else None
    runs = run_all(duration)
    rows = []
    for (path, c, mode), r in runs.items():
        pk, pf = PAPER[(path, c)]
        peak = r.peak_rho
        rows.append({"path": path, "controller": c, "mode": mode, "kappa_rms_mm": r.kappa_rms_mm,
                     "paper_kappa_rms_mm": pk, "phi_rms_deg": r.phi_rms_deg, "paper_phi_rms_deg": pf,
                     "singular_crossings": len(r.singular_crossings),
                     "first_crossing_s": r.singular_crossings[0] if r.singular_crossings else np.nan,
                     "peak_rho_rotary_Nm": float(peak[:3].max()), "peak_rho_prismatic_N": float(peak[3:].max()),
                     "completed": r.completed, "seconds": round(r.seconds, 2)})
    df = pd.DataFrame(rows)
    paths = [write_text(out / "table4.csv", df.to_csv(index=False))]
    md = ["# Table 4: RMS pose errors (ours) beside the paper's", "",
          f"Design paper-W3, Table 2 inertias, controller estimate 0.9, friction on, Ts = 1 ms "
          f"({'quick: first 10 s only' if duration else 'whole paths'}). 'disturbed' is SPEC's noise and "
          "external disturbance with seed 0; 'deterministic' switches them off.", ""]
    for mode in ("disturbed", "deterministic"):
        sub = df[df["mode"] == mode]
        md += [f"## {mode}", "", markdown_table(sub.drop(columns=["mode"])), ""]
        for path in ("circle", "polygon"):
            k = {c: float(sub[(sub.path == path) & (sub.controller == c)].kappa_rms_mm.iloc[0]) for c in CONTROLLERS}
            md.append(f"- {path}: PC improves on CTC by {100 * (1 - k['pc'] / k['ctc']):.0f} % and on PCWO by "
                      f"{100 * (1 - k['pc'] / k['pcwo']):.0f} % in kappa_rms (paper, circle: 85 % and 49 %)")
        md.append("")
    md += ["## Forward-singularity crossings", "",
           "Both paths cross the forward singularity of paper-W3 (s = det J / det J(home) changes sign). "
           "The task-space plant runs through, since M(mu) stays regular; the joint efforts rho = J^-T tau "
           "that a real machine would need grow without bound there, as the peak efforts above show. "
           "No joint-actuated prototype could follow these paths.", ""]
    for path in ("circle", "polygon"):
        r = runs[(path, "pc", "disturbed")]
        md.append(f"- {path}: {len(r.singular_crossings)} crossings at t = "
                  f"{', '.join(f'{t:.2f}' for t in r.singular_crossings)} s")
    paths.append(write_text(out / "table4.md", "\n".join(md) + "\n"))
    print("\nTable 4, kappa_rms mm / phi_rms deg, disturbed (paper's value beside ours):")
    for (path, c, mode), r in runs.items():
        if mode == "disturbed":
            pk, pf = PAPER[(path, c)]
            print(f"  {path:8s} {c:5s} ours {r.kappa_rms_mm:7.3f} / {r.phi_rms_deg:6.3f}   paper {pk:5.2f} / {pf:4.2f}")
    for p in paths:
        print(f"wrote {p}")
    return paths


if __name__ == "__main__":
    run_study(main, __doc__, "table4")
