"""Benchmark of the dynamics model: per-call time and compile time.

    python -m bench.dynamics [--calls 20000]

Per-call times are measured inside one mapped CasADi call (no Python per evaluation),
and printed as ratios against the virtual machine measured in the same run.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

from bench import record


def per_call(f, n):
    from rprs.dynamics.params import DESIGNS, TABLE2, Friction

    F = f.map(n)
    mu = np.tile(np.array([0.02, -0.01, 0.15, 0.17, -0.09, 0.05])[:, None], (1, n))
    dmu = np.tile(np.array([0.01, 0.02, -0.01, 0.1, -0.05, 0.2])[:, None], (1, n))
    args = (mu, dmu, np.zeros((6, n)), DESIGNS["paper-W3"].vector(), TABLE2.vector(), Friction().vector())
    F(*args)
    best = np.inf
    for _ in range(3):
        t = time.perf_counter()
        F(*args)
        best = min(best, time.perf_counter() - t)
    return best / n


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--calls", type=int, default=20000, help="evaluations per timing (default 20000)")
    args = parser.parse_args()
    from rprs.dynamics import codegen
    from rprs.dynamics.equations import Library

    with tempfile.TemporaryDirectory() as tmp:
        os.environ["RPRS_CACHE_DIR"] = tmp  # a cold cache, so the first compile is measured
        rows = []
        for form in ("leg-space", "newton-euler", "lagrange"):
            t = time.perf_counter()
            cold = Library(form, compiled=True)
            t_cold = time.perf_counter() - t
            codegen.forget_loaded()
            t = time.perf_counter()
            Library(form, compiled=True)
            t_warm = time.perf_counter() - t
            vm = Library(form, compiled=False)
            c = per_call(cold.functions["forward_dynamics"], args.calls)
            v = per_call(vm.functions["forward_dynamics"], args.calls)
            rows.append((form, c, v, t_cold, t_warm, vm.symbolic["forward_dynamics"].n_instructions()))
    base = rows[0][2]
    print(
        f"forward dynamics, paper-W3, {args.calls} evaluations per timing; ratios against the "
        "leg-space VM time of this run"
    )
    print(
        f"{'formulation':14s} {'compiled':>12s} {'VM':>12s} {'speed-up':>9s} {'vs LS VM':>9s} "
        f"{'SX instr':>9s} {'compile cold':>13s} {'from cache':>11s}"
    )
    for form, c, v, t_cold, t_warm, n in rows:
        record(
            f"forward dynamics, {form}, compiled",
            f"{c * 1e6:.2f} us a call",
            baseline=f"CasADi's VM {v * 1e6:.2f} us ({v / c:.1f}x); compile {t_cold:.1f} s, {t_warm:.2f} s cached",
        )
        print(
            f"{form:14s} {c * 1e6:9.2f} us {v * 1e6:9.2f} us {v / c:8.1f}x {base / c:8.1f}x {n:9d} "
            f"{t_cold:11.1f} s {t_warm:9.2f} s"
        )


if __name__ == "__main__":
    main()
