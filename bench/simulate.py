"""Benchmark of the closed-loop simulation.

    python -m bench.simulate [--baseline-steps 2000] [--runs 4]

Prints the seconds per 100 s of simulated time (one compiled mapaccum call per chunk
of 1000 steps) against the target of under 1 s on one core, the runs per second on all
cores, and the ratio against a naive baseline measured in the same run: a Python loop
calling the compiled per-step function, over a short horizon, scaled to 100 000 steps.
Then the MuJoCo plant's figure, as ``python -m bench.mujoco`` prints it (``--no-mujoco``
leaves it out): its C loop a period against bare ``mj_step``, target 2x.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

import numpy as np

from bench import record, verdict


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline-steps", type=int, default=2000, help="steps of the Python-loop baseline")
    ap.add_argument("--runs", type=int, default=4, help="100 s runs for the all-cores figure")
    ap.add_argument("--no-mujoco", action="store_true", help="leave out the MuJoCo plant's figure")
    args = ap.parse_args()
    warnings.filterwarnings("ignore", message="platform inertia")
    from rprs.control import PC, Circle, Disturbances, RunSpec, run_batch, simulate
    from rprs.control.plants import closed_loop
    from rprs.dynamics import codegen
    from rprs.dynamics.params import DESIGNS, TABLE2, Friction

    geom = DESIGNS["paper-W3"]
    loop = closed_loop()
    simulate(Circle(), "pc", duration=1.0)  # warm: load the library
    timings, walls = {}, {}
    for mode, dist in (("deterministic", Disturbances.off()), ("disturbed", Disturbances())):
        best, wall = np.inf, np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            r = simulate(Circle(), "pc", disturbances=dist)
            wall = min(wall, time.perf_counter() - t0)
            best = min(best, r.seconds)
        timings[mode], walls[mode] = best, wall
    # Naive baseline: the per-step function, compiled, called once a step from Python.
    step = codegen.compile_library([loop.step], "rprs_closed_loop_step")[0]
    t = np.arange(args.baseline_steps) * 1e-3
    mu_r, dmu_r, ddmu_r = Circle()(t)
    x, state = np.r_[mu_r[0], np.zeros(6)], np.zeros(PC.n_state)  # PC's state: the integral and the observer's
    p, ph, fr, g = TABLE2.vector(), TABLE2.scaled(0.9).vector(), Friction().vector(), PC.vector(None)
    geo = geom.vector()
    start = time.perf_counter()
    for k in range(args.baseline_steps):
        x, state, *_ = step(x, state, np.r_[mu_r[k], dmu_r[k], ddmu_r[k]], np.zeros(12), np.zeros(6), geo, p, ph, fr, g)
    naive = (time.perf_counter() - start) * 100_000 / args.baseline_steps
    workers = os.cpu_count() or 1
    start = time.perf_counter()
    run_batch([RunSpec("pc", seed=s) for s in range(args.runs)], workers=workers, progress=False)
    per_run_all = (time.perf_counter() - start) / args.runs
    print("closed loop, PC on the circle, paper-W3, 100 000 steps of 1 ms (100 s simulated)")
    for mode, sec in timings.items():
        print(
            f"  {mode:14s} {sec:6.2f} s per 100 s simulated ({sec / 1e5 * 1e6:5.1f} us a step), "
            f"{naive / sec:5.1f}x faster than the Python-loop baseline; the whole simulate() call, with "
            f"references, noise, guard and metrics (s and rho come out of the loop), {walls[mode]:.2f} s; "
            f"target under 1 s: {verdict(sec < 1)}"
        )
        record(
            f"the closed loop, PC on the circle, {mode}, 100 s at 1 kHz",
            f"{sec:.2f} s ({sec / 1e5 * 1e6:.1f} us a step)",
            baseline=f"a Python loop over the compiled step: {naive:.1f} s ({naive / sec:.0f}x)",
            target="< 1 s on one core",
            met=sec < 1,
        )
    record(f"100 s PC runs on {workers} processes", f"{1 / per_run_all:.2f} runs a second")
    print(
        f"  baseline       {naive:6.2f} s per 100 s (Python loop over the compiled step, "
        f"{args.baseline_steps} steps, scaled)"
    )
    print(f"  all cores      {1 / per_run_all:6.2f} runs of 100 s a second on {workers} processes ({args.runs} runs)")
    if not args.no_mujoco:
        from bench import mujoco as mujoco_bench

        print()
        mujoco_bench.main([])


if __name__ == "__main__":
    main()
