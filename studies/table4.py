"""Regenerate Table 4: RMS tracking errors of CTC, PCWO and PC on the circle and the polygon.

    python -m studies.table4 [--out results] [--quick] [--scheduler ADDRESS]

Disturbances on (seed 0), as the paper, and SPEC's deterministic mode beside it. Writes
results/table4.csv and results/table4.md, with the paper's values beside ours, the
improvements the paper quotes, and each path's forward-singularity crossings and peak
joint efforts.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from rprs.control import CONTROLLERS, Circle, Disturbances, Polygon, RunSpec, run_batch
from rprs.dynamics.params import DESIGNS
from rprs.util.parallel import open_executor

from ._io import markdown_table, run_study, write_text

# Table 4 of the paper: (kappa_rms mm, phi_rms deg) per controller and path.
PAPER = {
    ("circle", "ctc"): (3.02, 0.33),
    ("circle", "pcwo"): (0.84, 0.18),
    ("circle", "pc"): (0.43, 0.05),
    ("polygon", "ctc"): (4.49, 0.04),
    ("polygon", "pcwo"): (0.99, 0.02),
    ("polygon", "pc"): (0.54, 0.01),
}
PAPER_IMPROVEMENT = {"ctc": 85, "pcwo": 49}  # % by which PC improves on each, the paper's Sect. 5 (circle)
MODES = {"disturbed": Disturbances(), "deterministic": Disturbances.off()}


def specs(
    geom=DESIGNS["paper-W3"], duration=None, modes=tuple(MODES), plants=("casadi",), keep_every=1, paths=None, label=()
):
    """Every (path, mode, controller, plant) run of the table, labelled (``label`` first)."""
    return [
        RunSpec(
            c,
            path,
            geom,
            plant=plant,
            disturbances=MODES[mode],
            seed=0,
            duration=duration,
            labels=(*label, ("path", path.name), ("mode", mode)),
            keep_every=keep_every,
        )
        for path in ((Circle(), Polygon()) if paths is None else paths)
        for mode in modes
        for c in CONTROLLERS
        for plant in plants
    ]


def run_row(o, paper=PAPER) -> dict:
    """One run's columns: its labels, our kappa_rms and phi_rms beside the paper's (NaN where it has none),
    its forward-singularity crossings, peak joint efforts and why it stopped."""
    lab, s = dict(o.spec.labels), o.summary
    pk, pf = paper.get((lab["path"], o.spec.controller), (np.nan, np.nan))
    crossings = s["singular_crossings"]
    return {
        **lab,
        "controller": o.spec.controller,
        "plant": o.spec.plant,
        "kappa_rms_mm": s["kappa_rms_mm"],
        "paper_kappa_rms_mm": pk,
        "phi_rms_deg": s["phi_rms_deg"],
        "paper_phi_rms_deg": pf,
        "singular_crossings": len(crossings),
        "first_crossing_s": crossings[0] if crossings else np.nan,
        "peak_rho_rotary_Nm": max(s["peak_rho"][:3]),
        "peak_rho_prismatic_N": max(s["peak_rho"][3:]),
        "completed": s["completed"],
        "stop": "" if s["stop"] is None else s["stop"]["message"],
        "seconds": round(s["seconds"], 2),
    }


def rows_of(outcomes) -> pd.DataFrame:
    return pd.DataFrame([run_row(o) for o in outcomes])


def improvements(df: pd.DataFrame, mode: str) -> list[str]:
    """PC's improvement on CTC and PCWO per path, read off the table, beside the paper's."""
    out = []
    sub = df[df["mode"] == mode]
    for path in ("circle", "polygon"):
        k = {c: float(sub[(sub.path == path) & (sub.controller == c)].kappa_rms_mm.iloc[0]) for c in CONTROLLERS}
        ours = {c: 100 * (1 - k["pc"] / k[c]) for c in ("ctc", "pcwo")}
        paper = ""
        if path == "circle":
            paper = f" (the paper: {PAPER_IMPROVEMENT['ctc']} % and {PAPER_IMPROVEMENT['pcwo']} %)"
        order = " < ".join(c.upper() for c in sorted(CONTROLLERS, key=k.__getitem__))
        out.append(
            f"- {path}: PC improves on CTC by {ours['ctc']:.0f} % and on PCWO by {ours['pcwo']:.0f} % in "
            f"kappa_rms{paper}; ordered by kappa_rms: {order}"
        )
    return out


def _pc_rows(df: pd.DataFrame) -> dict:
    """PC's row on each path, deterministic where the table has it."""
    rows = {}
    for path in ("circle", "polygon"):
        sub = df[(df.path == path) & (df["mode"] == "deterministic") & (df.controller == "pc")]
        if not len(sub):
            sub = df[(df.path == path) & (df.controller == "pc")]
        rows[path] = sub.iloc[0]
    return rows


def crossing_lines(df: pd.DataFrame) -> list[str]:
    """The crossings section: which paths s changes sign along, then PC's crossings and efforts on each."""
    rows = _pc_rows(df)
    crossed = [p for p, r in rows.items() if r.singular_crossings]
    if crossed:
        where = " and ".join(f"the {p}" for p in crossed)
        head = (
            f"s = det J / det J(home) changes sign along {where} on paper-W3. The task-space plant runs "
            "through, since M(mu) stays regular; the joint efforts rho = J^-T tau that a real machine would "
            "need peak at the crossings:"
        )
    else:
        head = "s = det J / det J(home) keeps its sign along both paths in these runs:"
    out = [head, ""]
    for path, r in rows.items():
        n = r.singular_crossings
        first = f", the first at t = {r.first_crossing_s:.2f} s" if n else ""
        out.append(
            f"- {path}: {n} crossing{'' if n == 1 else 's'} of the forward singularity by PC "
            f"({r['mode']}){first}; peak joint efforts "
            f"{r.peak_rho_rotary_Nm:.3g} N m and {r.peak_rho_prismatic_N:.3g} N"
        )
    return out


def main(out_dir="results", budget="full", scheduler=None) -> list[Path]:
    out = Path(out_dir)
    duration = 10.0 if budget == "quick" else None
    print(f"table4: {len(specs())} runs on paper-W3", file=sys.stderr)
    with open_executor(scheduler, workers=1 if scheduler is None else None) as ex:
        outcomes = run_batch(specs(duration=duration), executor=ex, workers=1, progress=True)
    df = rows_of(outcomes)
    paths = [write_text(out / "table4.csv", df.to_csv(index=False))]
    md = [
        "# Table 4: RMS pose errors (ours) beside the paper's",
        "",
        f"Design paper-W3, Table 2 inertias, controller estimate 0.9, friction on, Ts = 1 ms "
        f"({'quick: first 10 s only' if duration else 'whole paths'}). 'disturbed' is SPEC's noise and "
        "external disturbance with seed 0; 'deterministic' switches them off.",
        "",
    ]
    for mode in MODES:
        sub = df[df["mode"] == mode]
        md += [f"## {mode}", "", markdown_table(sub.drop(columns=["mode"])), "", *improvements(df, mode), ""]
    md += [
        "## Forward-singularity crossings",
        "",
        *crossing_lines(df),
        "",
    ]
    paths.append(write_text(out / "table4.md", "\n".join(md) + "\n"))
    print("\nTable 4, kappa_rms mm / phi_rms deg, disturbed (paper's value beside ours):")
    for r in df[df["mode"] == "disturbed"].itertuples():
        pk, pf = PAPER[(r.path, r.controller)]
        print(
            f"  {r.path:8s} {r.controller:5s} ours {r.kappa_rms_mm:7.3f} / {r.phi_rms_deg:6.3f}   "
            f"paper {pk:5.2f} / {pf:4.2f}"
        )
    for p in paths:
        print(f"wrote {p}")
    return paths


if __name__ == "__main__":
    run_study(main, __doc__, "table4", scheduler=True)
