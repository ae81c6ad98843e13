"""Benchmark of the sweeps: the sensitivity study's runs and the design map, as they run today.

    python -m bench.sweep [--quick] [--workers N] [--only sensitivity,design-map]

Each sweep runs as its study runs it: every run one compiled loop, the runs on a pool of
``--workers`` processes (default all cores). Beside each it prints the floor that stepping
runs together could reach on the same cores: the compiled loops' own time (each run reports
it), summed over the runs and spread over the workers, as if everything around the loops
(references, noise, guard, metrics, processes) cost nothing. The target of issue 26 is a
sweep at twice today's throughput, and the full design map in two minutes; a floor above
the target says that batching alone cannot meet it, and that only a cheaper step can.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings

from bench import record, verdict

SWEEPS = ("sensitivity", "design-map")


def _runs(specs, workers):
    """(wall s, summed loop s, runs) of the specs on a pool of workers, as run_batch runs a study's."""
    from rprs.control import run_batch

    t = time.perf_counter()
    outcomes = run_batch(specs, workers=workers, progress=False)
    wall = time.perf_counter() - t
    return wall, sum(o.summary["seconds"] for o in outcomes), len(outcomes)


def sensitivity(quick: bool, workers: int) -> None:
    from studies import sensitivity as study

    wall, loops, n = _runs(study.budget_specs("quick" if quick else "full"), workers)
    floor = loops / workers
    print(
        f"sensitivity sweep: {n} runs on {workers} processes, {wall:.1f} s ({n / wall:.2f} runs a second); "
        f"their loops alone {loops:.1f} s, {floor:.1f} s spread over {workers}: batching could reach at most "
        f"{wall / floor:.2f}x today's throughput; target 2x: NOT met "
        "(runs are not stepped together)"
    )
    record(
        f"the sensitivity sweep, {n} runs, one compiled loop a run on {workers} processes",
        f"{wall:.1f} s ({n / wall:.2f} runs a second)",
        baseline=f"the loops alone, spread over {workers}: {floor:.1f} s (at most {wall / floor:.2f}x by batching)",
        target="2x today's throughput, by stepping runs together",
        met=False,
    )


def design_map(quick: bool, workers: int) -> None:
    import numpy as np

    from rprs.design import PathTask
    from rprs.util.parallel import open_executor
    from studies import design_map as study

    n = study.GRID["quick" if quick else "full"]
    duration = study.RUN_SECONDS["quick" if quick else "full"]
    rs, ls = study.grid(n)
    rl = [(r, l) for l in ls for r in rs]
    task = PathTask(study.PATH)
    t0 = time.perf_counter()
    with open_executor(None, workers) as ex:
        sized = study.designs(task, np.array(rl), ex)
        t1 = time.perf_counter()
        geoms = [g for g, _ in sized]
        study.peak_efforts(task, geoms, ex, 4 * workers)
    t2 = time.perf_counter()
    runs, loops, _ = _runs(study.run_specs(geoms, duration), workers)
    wall = t2 - t0 + runs
    floor = t2 - t0 + loops / workers
    print(
        f"design map: {len(rl)} designs ({n} x {n}) on {workers} processes, {wall:.1f} s: certificates "
        f"{t1 - t0:.1f} s, efforts {t2 - t1:.1f} s, PC runs {runs:.1f} s (their loops alone {loops:.1f} s, "
        f"{loops / workers:.1f} s spread over {workers}); with the runs batched to their loops' floor "
        f"{floor:.1f} s" + ("" if quick else f"; target 120 s: {verdict(wall <= 120)}")
    )
    record(
        f"the design map, {n} x {n} designs certified, their efforts taken and PC run, on {workers} processes",
        f"{wall:.1f} s (certificates {t1 - t0:.1f}, efforts {t2 - t1:.1f}, runs {runs:.1f})",
        baseline=f"the runs at their loops' floor: {floor:.1f} s in all",
        target="" if quick else "<= 120 s",
        met=None if quick else wall <= 120,
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="the studies' --quick sweeps (seconds, not minutes)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="processes (default all cores)")
    ap.add_argument("--only", metavar="NAMES", help=f"comma-separated sweeps of {', '.join(SWEEPS)} (default all)")
    args = ap.parse_args(argv)
    only = args.only.split(",") if args.only else list(SWEEPS)
    if unknown := set(only) - set(SWEEPS):
        ap.error(f"--only: no sweep {', '.join(sorted(unknown))}; choose from {', '.join(SWEEPS)}")
    if args.workers < 1:
        ap.error("--workers must be at least 1")
    warnings.filterwarnings("ignore", message="platform inertia")
    print(f"bench.sweep: {', '.join(only)}{' (quick)' if args.quick else ''}", file=sys.stderr)
    if "sensitivity" in only:
        sensitivity(args.quick, args.workers)
    if "design-map" in only:
        design_map(args.quick, args.workers)


if __name__ == "__main__":
    main()
