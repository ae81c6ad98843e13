"""Figs 5-7: desired and actual paths, per coordinate, and the pose-error norms against time.

    python -m studies.figures [--out results] [--quick]

Runs CTC, PCWO and PC on the circle and the polygon (paper-W3, disturbances on, seed 0)
and writes fig5_circle.png, fig6_polygon.png and fig7_error_norms.png.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rprs.control import CONTROLLERS, Circle, Disturbances, Polygon, simulate
from rprs.dynamics.params import DESIGNS
from rprs.util.figures import legend_beneath, log_floor

from ._io import pyplot, run_study, save_figure

COLORS = {"ctc": "tab:red", "pcwo": "tab:orange", "pc": "tab:blue"}


def run_all(duration=None):
    """CTC, PCWO and PC on both paths, paper-W3, disturbed (seed 0): {(path, controller, "disturbed"): result}."""
    return {
        (p.name, c, "disturbed"): simulate(
            p, c, DESIGNS["paper-W3"], duration=duration, disturbances=Disturbances(), seed=0
        )
        for p in (Circle(), Polygon())
        for c in CONTROLLERS
    }


def tracking_figure(results: dict, title: str):
    """3-D path and each coordinate against time; results maps controller -> SimulationResult."""
    plt = pyplot()
    fig = plt.figure(figsize=(13, 7.5), constrained_layout=True)
    # A spacer column between the 3-D axes and the panels: constrained layout does not see the
    # 3-D axes' z label and tick labels, which stand out to the right of its box.
    grid = fig.add_gridspec(3, 5, width_ratios=[1, 1, 0.12, 1, 1])
    ax3 = fig.add_subplot(grid[:, :2], projection="3d")
    ref = next(iter(results.values()))
    ax3.plot(*(1e3 * ref.mu_r[:, :3].T), "k--", lw=1.5, label="desired")
    for c, r in results.items():
        ax3.plot(*(1e3 * r.mu[:, :3].T), color=COLORS[c], lw=1, label=c.upper())
    ax3.set_box_aspect(None, zoom=0.9)  # the labels inside the axes' box
    ax3.set_xlabel("x (mm)", labelpad=8)
    ax3.set_ylabel("y (mm)", labelpad=8)
    ax3.set_zlabel("z (mm)", labelpad=8)
    ax3.legend(loc="upper left")
    names = ["x (mm)", "y (mm)", "z (mm)", "alpha (deg)", "beta (deg)", "gamma (deg)"]
    scale = [1e3] * 3 + [180 / np.pi] * 3
    for j in range(6):
        ax = fig.add_subplot(grid[j % 3, 3 + j // 3])
        ax.plot(ref.t, scale[j] * ref.mu_r[:, j], "k--", lw=1.2)
        for c, r in results.items():
            ax.plot(r.t, scale[j] * r.mu[:, j], color=COLORS[c], lw=0.8)
        ax.set_ylabel(names[j])
        ax.grid(alpha=0.3)
        if j % 3 == 2:
            ax.set_xlabel("t (s)")
    fig.suptitle(title)
    return fig


def error_figure(runs: dict):
    """Fig. 7: each run's pose-error norms (``SimulationResult.plot``), a column per path, on log scales."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(12, 6.5), sharex="col", constrained_layout=True)
    for col, path in enumerate(("circle", "polygon")):
        for c in CONTROLLERS:  # the crossings marked are PC's, as they always were
            r = runs[(path, c, "disturbed")]
            r.plot("errors", ax=axes[:, col], label=c.upper(), marks=c == "pc", color=COLORS[c], lw=0.8)
        axes[0, col].set_title(f"{path} (dotted: PC's forward-singularity crossings)")
        axes[0, col].set_xlabel("")  # t is shared with the panel below
        for ax in axes[:, col]:
            ax.set_yscale("log")
            log_floor(ax, after=1.0)  # the errors start at zero
    legend_beneath(fig, axes)
    fig.suptitle("Fig. 7: norms of the pose errors against time (paper-W3, disturbances on, seed 0)")
    return fig


def main(out_dir="results", budget="full") -> list[Path]:
    out = Path(out_dir)
    runs = run_all(10.0 if budget == "quick" else None)
    paths = []
    for fig_no, path in ((5, "circle"), (6, "polygon")):
        res = {c: runs[(path, c, "disturbed")] for c in CONTROLLERS}
        fig = tracking_figure(res, f"Fig. {fig_no}: {path}, desired (dashed) and actual, paper-W3")
        paths.append(save_figure(fig, out / f"fig{fig_no}_{path}.png"))
    paths.append(save_figure(error_figure(runs), out / "fig7_error_norms.png"))
    for p in paths:
        print(f"wrote {p}")
    return paths


if __name__ == "__main__":
    run_study(main, __doc__, "figures")
