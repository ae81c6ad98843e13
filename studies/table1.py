"""Regenerate Table 1: optimised geometry for the three workspaces, beside the paper's.

    python -m studies.table1 [--out results] [--quick] [--scheduler ADDRESS]

Writes results/table1.csv and results/table1.md, then table1_convergence.png and
table1_margins.png, and prints where. Our designs are certified against the reach
limits of SPEC section 1. The paper's three designs are checked against the same
limits and shown beside ours.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from rprs.design import check_box, optimize
from rprs.dynamics import kinematics as kin
from rprs.dynamics.params import DESIGNS, PAPER_DESIGN_FOR, WORKSPACES, Geometry, ReachLimits
from rprs.util.parallel import open_executor

from ._io import fmt, markdown_table, pyplot, run_study, save_figure, write_text

RELAXED_D_MAX = 1.1  # m: admits W3 (SPEC section 7), reported beside the eq. 32 run
LIMITS = ReachLimits()


def _row(ws, source, geom: Geometry | None, objective, report, result=None, note=""):
    box = WORKSPACES[ws]
    row = {
        "workspace": ws,
        "x": f"[{box.xmin:g}, {box.xmax:g}]",
        "y": f"[{box.ymin:g}, {box.ymax:g}]",
        "z": f"[{box.zmin:g}, {box.zmax:g}]",
        "source": source,
        "r_m": np.nan if geom is None else geom.r,
        "l_m": np.nan if geom is None else geom.l,
        "d_max_m": np.nan if geom is None else geom.d_max,
        "r+l+d_max_m": objective,
    }
    if report is not None:
        row["feasible"] = report.feasible
        row["broken_limits"] = ", ".join(report.broken) or "none"
        row["min_s"] = report.worst["singularity"].margin + LIMITS.s_min
        row["clearance_margin_m"] = report.worst["clearance"].margin
    else:
        row.update(feasible=False, broken_limits="-", min_s=np.nan, clearance_margin_m=np.nan)
    row["evaluations"] = result.evaluations if result else np.nan
    row["seconds"] = round(result.seconds, 1) if result else np.nan
    row["note"] = note
    return row


def _conclusions(df: pd.DataFrame) -> list[str]:
    """What the table shows, read off the table itself."""
    out = []
    paper = df[df.source == "paper"]
    broken = sorted(set(", ".join(paper.broken_limits).split(", ")) - {"none", "-"})
    if len(broken):
        out.append(
            f"- The paper's designs break {', '.join(broken)} against these limits "
            f"({', '.join(f'{r.workspace}: {r.broken_limits}' for r in paper.itertuples())})."
        )
    else:
        out.append("- The paper's designs meet every limit.")
    ga = df[df.source.str.startswith("ours (ga, d_max < 1 m")]
    for r in ga.to_dict("records"):
        if r["feasible"]:
            box = WORKSPACES[r["workspace"]]
            a = max(abs(box.xmax), abs(box.xmin), abs(box.ymax), abs(box.ymin))
            out.append(
                f"- {r['workspace']}: certified r + l + d_max = {r['r+l+d_max_m']:.4f} m with r = "
                f"{r['r_m']:.4f} m = {r['r_m'] / (a * np.sqrt(2)):.3f} x a sqrt(2) (a sqrt(2) = "
                f"{a * np.sqrt(2):.4f} m: the singular circle |P_xy| = r stays outside the box); the least "
                f"s over it is {r['min_s']:.4f}."
            )
        else:
            out.append(f"- {r['workspace']}: no design within eq. 32's bounds: {r['note']}")
    relaxed = df[df.source.str.contains(f"d_max < {RELAXED_D_MAX:g} m", regex=False)]
    for r in relaxed.to_dict("records"):
        out.append(
            f"- {r['workspace']} with d_max < {RELAXED_D_MAX:g} m: r + l + d_max = "
            f"{fmt(r['r+l+d_max_m'], '.4f')} m (d_max = {fmt(r['d_max_m'], '.4f')} m), "
            f"{'certified' if r['feasible'] else 'not certified'}."
        )
    return out


def main(out_dir="results", budget="full", scheduler=None) -> list[Path]:
    """Run the study; budget "quick" shrinks the GA (for tests) and skips the DE baseline."""
    out = Path(out_dir)
    quick = budget == "quick"
    ga_opts: dict = {}  # the GA takes seconds; quick only skips the DE baseline
    rows, searches = [], {}
    with open_executor(scheduler) as ex:
        for ws, box in WORKSPACES.items():
            paper = DESIGNS[PAPER_DESIGN_FOR[ws]]
            paper_report = check_box(paper, box, n_xy=41 if quick else 81)
            rows.append(
                _row(
                    ws,
                    "paper",
                    paper,
                    paper.size,
                    paper_report,
                    note="the paper's Table 1 design, checked against our limits",
                )
            )
            for method in ("ga",) if quick else ("ga", "de"):
                print(f"table1: {ws} with {method} ...", file=sys.stderr, flush=True)
                res = optimize(box, seed=1, method=method, executor=ex if method == "ga" else None, **ga_opts)
                searches[(ws, method, 1.0)] = res
                rows.append(
                    _row(
                        ws,
                        f"ours ({method}, d_max < 1 m)",
                        res.geometry,
                        res.objective if res.feasible else np.nan,
                        res.report if res.feasible else None,
                        res,
                        res.message,
                    )
                )
                if not res.feasible and method == "ga":
                    res2 = optimize(box, seed=1, method=method, d_max_bound=RELAXED_D_MAX, executor=ex, **ga_opts)
                    searches[(ws, method, RELAXED_D_MAX)] = res2
                    rows.append(
                        _row(
                            ws,
                            f"ours ({method}, d_max < {RELAXED_D_MAX:g} m)",
                            res2.geometry,
                            res2.objective,
                            res2.report,
                            res2,
                            res2.message,
                        )
                    )
    df = pd.DataFrame(rows)
    paths = [write_text(out / "table1.csv", df.to_csv(index=False))]
    md = [
        "# Table 1: optimised geometry (ours) beside the paper's",
        "",
        f"Reach limits (SPEC section 1): link elevation {np.degrees(LIMITS.phi_min):g}-"
        f"{np.degrees(LIMITS.phi_max):g} deg, axis clearance >= {LIMITS.rho_min * 1e3:g} mm, stroke "
        f"0 <= d <= d_max, forward-singularity margin s >= {LIMITS.s_min:g}. The paper's designs are checked "
        "against the same limits.",
        "",
        *_conclusions(df),
        "",
        markdown_table(df.drop(columns=["x", "y", "z"])),
    ]
    paths.append(write_text(out / "table1.md", "\n".join(md)))
    paths.append(_convergence_figure(searches, out / "table1_convergence.png"))
    ours = {r["workspace"]: r for r in rows if r["source"].startswith("ours (ga") and r["feasible"]}
    paths.append(_margins_figure(ours, out / "table1_margins.png"))
    print("\nTable 1, r / l / d_max in m (paper's value beside ours):")
    for ws in WORKSPACES:
        p = DESIGNS[PAPER_DESIGN_FOR[ws]]
        o = ours.get(ws)
        mine = "no certified design" if o is None else f"{o['r_m']:.3f} / {o['l_m']:.3f} / {o['d_max_m']:.3f}"
        print(f"  {ws}: ours {mine}   paper {p.r:.3f} / {p.l:.3f} / {p.d_max:.3f}")
    for written in paths:
        print(f"wrote {written}")
    return paths


def _convergence_figure(searches, path):
    """The best feasible size per generation of every search (``SizingResult.plot``'s history), on one axes."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(10, 4.5), constrained_layout=True)
    for (ws, method, bound), res in searches.items():
        res.plot(
            "history", ax=ax, label=f"{ws} {method.upper()} (d_max < {bound:g} m)", ls="-" if method == "ga" else "--"
        )
    handles, labels = ax.get_legend_handles_labels()
    labels = ["certified design (dotted, its search's colour)" if k == "certified design" else k for k in labels]
    ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)  # off the curves
    ax.set_title("Geometry optimisation: convergence")
    return save_figure(fig, path)


def _margins_figure(ours, path):
    """s(mu) over each workspace's xy at mid height, our design above the paper's."""
    from matplotlib.colors import TwoSlopeNorm

    plt = pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(12, 7.5), constrained_layout=True)
    cs = None
    norm = TwoSlopeNorm(vmin=-1, vcenter=LIMITS.s_min, vmax=1.5)
    for j, (ws, box) in enumerate(WORKSPACES.items()):
        designs = [
            ("ours", None if ws not in ours else Geometry(ours[ws]["r_m"], ours[ws]["l_m"], ours[ws]["d_max_m"])),
            ("paper", DESIGNS[PAPER_DESIGN_FOR[ws]]),
        ]
        for i, (label, geom) in enumerate(designs):
            ax = axes[i, j]
            if geom is None:
                ax.set_axis_off()
                continue
            pad = 0.15 * (box.xmax - box.xmin)
            x = np.linspace(box.xmin - pad, box.xmax + pad, 161)
            y = np.linspace(box.ymin - pad, box.ymax + pad, 161)
            X, Y = np.meshgrid(x, y)
            zmid = 0.5 * (box.zmin + box.zmax)
            mu = np.stack([X, Y, np.full_like(X, zmid), 0 * X, 0 * X, 0 * X], axis=-1)
            s = np.clip(kin.margins(mu, geom, LIMITS)["singularity"] + LIMITS.s_min, -1, 1.5)
            # red below the limit s_min, blue above it (white at s_min itself)
            cs = ax.contourf(X, Y, s, levels=np.linspace(-1, 1.5, 26), cmap="RdBu", norm=norm)
            ax.contour(X, Y, s, levels=[LIMITS.s_min], colors="k", linewidths=1)
            ax.plot(
                [box.xmin, box.xmax, box.xmax, box.xmin, box.xmin],
                [box.ymin, box.ymin, box.ymax, box.ymax, box.ymin],
                "g-",
                lw=2,
            )
            t = np.linspace(0, 2 * np.pi, 200)
            ax.plot(geom.r * np.cos(t), geom.r * np.sin(t), "k:", lw=1)
            ax.set_aspect("equal")
            ax.set_title(f"{ws}, {label}: r={geom.r:.3f}, l={geom.l:.3f} m", fontsize=9)
            ax.set_xlabel("x (m)")
            ax.set_ylabel("y (m)")
    fig.colorbar(cs, ax=axes, shrink=0.6, label=f"s = det J / det J(home) at mid height (black: s = {LIMITS.s_min:g})")
    fig.suptitle("Forward-singularity margin over each workspace (green box); dotted: |P_xy| = r")
    return save_figure(fig, path)


if __name__ == "__main__":
    run_study(main, __doc__, "table1", scheduler=True)
