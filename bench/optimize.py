"""Benchmark of the sizing: the GA on a growing active set of poses against the first version's full grid.

    python -m bench.optimize [--seed 1]

Both methods run in this process on W1, W2 and W1 held at 3 deg tilts about 8 axes;
for each it prints the time, the designs evaluated, the poses each generation scanned
at the end, and the certified r + l + d_max. The target (issue: speed where users feel
it) is W1 within 5 s, on the same certified optimum as the full grid within 0.05 %.
"""

from __future__ import annotations

import argparse
import math
import time

from bench import record, verdict


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=1, help="seed of both runs (default 1)")
    ap.add_argument("--skip-full", action="store_true", help="time the active set only (the full grid takes minutes)")
    args = ap.parse_args()
    import warnings

    warnings.filterwarnings("ignore")
    import numpy as np

    from rprs.design import BoxTask, optimize
    from rprs.dynamics.params import WORKSPACES

    tilt = math.radians(3)
    dirs = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    tilted = np.array([(0.0, 0.0, 0.0)] + [(0.0, tilt * math.cos(a), tilt * math.sin(a)) for a in dirs])
    tasks = {
        "W1": BoxTask(WORKSPACES["W1"]),
        "W2": BoxTask(WORKSPACES["W2"]),
        "W1, 3 deg tilts": BoxTask(WORKSPACES["W1"], tilted),
    }
    print(f"GA sizing, seed {args.seed}: active set (ours) against the full 11^3 grid (the first version's method)")
    print(
        f"  {'task':16s} {'method':10s} {'seconds':>8s} {'designs':>8s} {'poses':>7s} {'r + l + d_max (m)':>18s}"
        "  certified"
    )
    for name, task in tasks.items():
        runs = {}
        for method, active in (("active set", True), ("full grid", False)):
            if not active and args.skip_full:
                continue
            t = time.perf_counter()
            res = optimize(task, seed=args.seed, active_set=active)
            runs[method] = (time.perf_counter() - t, res)
            print(
                f"  {name:16s} {method:10s} {runs[method][0]:8.2f} {res.evaluations:8d} {res.poses_scanned:7d} "
                f"{res.objective:18.6f}  {res.certified}"
            )
        fast_t, fast = runs["active set"]
        parts = []
        if "full grid" in runs:
            full_t, full = runs["full grid"]
            rel = (fast.objective - full.objective) / full.objective
            record(
                f"GA sizing of {name} on its active set",
                f"{fast_t:.2f} s" + (f" ({full_t / fast_t:.0f}x)"),
                baseline=f"the full 11^3 grid: {full_t:.1f} s; optimum {100 * rel:+.4f} % of its",
                target="within 0.05 % of its optimum" + (", <= 5 s" if name == "W1" else ""),
                met=abs(rel) <= 5e-4 and (fast_t <= 5 or name != "W1"),
            )
            parts.append(
                f"{full_t / fast_t:.1f}x faster, objective {100 * rel:+.4f} % against the full grid "
                f"(target within 0.05 %: {verdict(abs(rel) <= 5e-4)})"
            )
        if name == "W1":
            parts.append(f"{fast_t:.2f} s against the 5 s target: {verdict(fast_t <= 5)}")
        if parts:
            print(f"  {name}: " + "; ".join(parts))


if __name__ == "__main__":
    main()
