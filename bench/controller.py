"""Benchmark of the exported control law (rprs export-controller): its cost on a real processor.

    python -m bench.controller [--design vp] [--repeat 200] [--controllers ctc pcwo pc]

For each controller: the law is exported, example.c is built with the header's flags, and its
``--bench`` mode runs the recorded 2000 steps over and over in a tight C loop (CPU time, best
of three). Printed per controller:

- ns per step of the exported C law on this machine, and the share of a 1 ms control period;
- its floating-point operations a step, counted from CasADi's instruction list (the generated C
  is that list, one statement an instruction), by kind;
- the MFLOP/s that a 1 kHz loop needs, and the MFLOP/s this machine reached;
- the ratio against a baseline measured in the same run: the same law compiled the toolkit's
  usual way (CasADi codegen, the steps mapped in one call, driven through CasADi's Python API);
- an estimate, not a measurement, for a Cortex-M7 with a double-precision FPU (see ``M7``).

Then the exported law in the loop, as ``rprs simulate --controller-lib`` runs it: the whole path
(default the 120 s polygon) on each plant, with the built-in law compiled into the loop (the
baseline, measured in the same run), with the exported C law called from the compiled loop itself
(``plant_loop.c``, ``mujoco_loop.c``), and with the exported law stepped from Python (``--python``;
the way it ran before). The target is the in-loop C law within 2x the built-in law's time, with the
same numbers (kappa_rms to 1e-9 relative).
"""

from __future__ import annotations

import argparse
import platform
import re
import subprocess
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from bench import best_of, cpu_name, record

# Cortex-M7 (FPv5, double precision) cycles per operation of the generated straight-line code, as an
# estimate: (optimistic, pessimistic). Each CasADi statement loads its operands from the work array
# and stores its result, so an add or multiply costs its issue cycle plus the loads and the store
# (optimistic: dual-issued from tightly coupled memory; pessimistic: 6, in line with the ~13 cycles
# per double multiply that Teensy 4 users measure in loops that also count and index). Division and
# square root are iterative in the FPU; sin and cos are newlib/libm software routines.
M7 = {"add": (2, 6), "mul": (2, 6), "div": (16, 35), "sqrt": (16, 35), "libm": (100, 300), "other": (10, 50)}
M7_MHZ = (480, 216)  # e.g. STM32H7 (480 MHz) and STM32F7 (216 MHz)


def c_loop_ns(folder: Path, cc: str, repeat: int) -> float:
    """Build example.c with the law (the header's flags) and time its --bench loop: ns per step, best of 3."""
    from rprs.control.export import WARNING_FLAGS

    c_files = sorted(str(p) for p in folder.glob("*.c"))
    subprocess.run([cc, *WARNING_FLAGS, "-o", str(folder / "example"), *c_files, "-lm"], check=True, cwd=folder)
    best = np.inf
    for _ in range(3):
        out = subprocess.run(
            [str(folder / "example"), "--bench", str(repeat), "reference.csv"],
            check=True,
            capture_output=True,
            text=True,
            cwd=folder,
        ).stdout
        m = re.search(r"([0-9.]+) ns per step", out)
        assert m is not None, out
        best = min(best, float(m.group(1)))
    return best


def casadi_map_ns(law, folder: Path) -> float:
    """The same law compiled the toolkit's usual way (codegen, mapped over the recorded steps): ns per step.

    The inputs and outputs are bound as buffers (as the closed loop does), so no conversion is timed.
    """
    from rprs.dynamics import codegen

    data = np.loadtxt(folder / "reference.csv", delimiter=",", skiprows=1)
    n = len(data)
    fn = codegen.compile_library([law.map(n)], f"rprs_bench_{law.name()}_map")[0]
    # CasADi is column-major: a C-ordered (n, k) array is the k x n input it wants.
    ins = [np.ascontiguousarray(data[:, a:b]) for a, b in ((0, 6), (6, 12), (12, 30))] + [np.zeros((n, 12))]
    outs = [np.empty((n, fn.size1_out(i))) for i in range(fn.n_out())]
    buf, trigger = fn.buffer()
    for i, v in enumerate(ins):
        buf.set_arg(i, v.data)  # type: ignore[call-arg]  # casadi stub: SWIG takes size from the buffer
    for i, v in enumerate(outs):
        buf.set_res(i, v.data)  # type: ignore[call-arg]  # casadi stub: SWIG takes size from the buffer
    trigger()
    best = np.inf
    for _ in range(5):
        t = time.perf_counter()
        trigger()
        best = min(best, time.perf_counter() - t)
    return best / n * 1e9


def m7_estimate(flops: dict) -> tuple[float, float]:
    """Cycles a step on a Cortex-M7, (optimistic, pessimistic), from the operation counts and ``M7``."""
    lo, hi = (float(sum(flops[k] * M7[k][i] for k in M7)) for i in (0, 1))
    return lo, hi


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--design", default="vp", help="a named design (default vp)")
    ap.add_argument("--repeat", type=int, default=200, help="passes over the 2000 recorded steps per timing")
    ap.add_argument("--controllers", nargs="+", choices=["ctc", "pcwo", "pc"], default=["ctc", "pcwo", "pc"])
    ap.add_argument("--loop-path", default="polygon", choices=["circle", "polygon"], help="the in-loop runs' path")
    ap.add_argument("--python", action="store_true", help="also time the exported law stepped from Python (slow)")
    ap.add_argument("--no-loop", action="store_true", help="skip the in-loop runs")
    args = ap.parse_args()
    warnings.filterwarnings("ignore", message="platform inertia")
    warnings.filterwarnings("ignore", message="MuJoCo model: platform inertia")
    from rprs.control.export import export_controller, law_function
    from rprs.control.laws import Gains
    from rprs.dynamics import codegen
    from rprs.dynamics.params import DESIGNS, TABLE2

    cc = codegen.compiler()
    if cc is None:
        raise SystemExit("bench.controller needs a C compiler (cc, gcc or clang, or $CC)")
    geom = DESIGNS[args.design]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for c in args.controllers:
            folder = Path(tmp, c)
            done = export_controller(folder, c, geom, design=args.design)
            law = law_function(c, geom, TABLE2.scaled(0.9).vector(), Gains())
            rows.append((c, c_loop_ns(folder, cc, args.repeat), casadi_map_ns(law, folder), done.manifest["flops"]))
    print(
        f"exported control law, design {args.design}, on {cpu_name()} ({platform.machine()}), "
        f"{' '.join([Path(cc).name, '-std=c99 -O2'])}; tight C loop over 2000 recorded closed-loop steps"
    )
    print(
        f"{'law':5s} {'ns/step':>9s} {'of 1 ms':>8s} {'FLOPs':>6s} {'add':>5s} {'mul':>5s} {'div':>4s} "
        f"{'sqrt':>4s} {'libm':>4s} {'MFLOP/s at 1 kHz':>16s} {'MFLOP/s here':>12s} {'vs CasADi map':>13s}"
    )
    for c, ns, base, f in rows:
        print(
            f"{c:5s} {ns:9.0f} {ns / 1e6:8.2%} {f['total']:6d} {f['add']:5d} {f['mul']:5d} {f['div']:4d} "
            f"{f['sqrt']:4d} {f['libm']:4d} {f['total'] * 1e3 / 1e6:16.2f} {f['total'] / ns * 1e3:12.0f} "
            f"{base / ns:12.2f}x"
        )
    for c, ns, base, f in rows:
        record(
            f"the exported {c.upper()} law, a step in a tight C loop",
            f"{ns:.0f} ns ({f['total']} FLOPs)",
            baseline=f"CasADi's own generated code, mapped over the same steps: {base:.0f} ns",
        )
    print(
        "vs CasADi map: the same law compiled by the toolkit's usual codegen (rprs.dynamics.codegen, -O2) and "
        "evaluated over the same steps in one mapped call; ns per step of that / of the C loop"
    )
    print()
    print("Cortex-M7 with a double-precision FPU: an ESTIMATE from the operation counts, not a measurement")
    print(
        "  assumed cycles per operation (optimistic-pessimistic): "
        + ", ".join(f"{k} {lo}-{hi}" for k, (lo, hi) in M7.items())
    )
    for c, _, _, f in rows:
        lo, hi = m7_estimate(f)
        at = "; ".join(
            f"{mhz} MHz: {lo / mhz:.0f}-{hi / mhz:.0f} us ({lo / mhz / 1e3:.0%}-{hi / mhz / 1e3:.0%} of 1 ms)"
            for mhz in M7_MHZ
        )
        print(f"  {c:5s} {lo / 1e3:.1f}k-{hi / 1e3:.1f}k cycles a step; {at}")
    if not args.no_loop:
        print()
        in_the_loop(geom, args.design, args.loop_path, args.python)


def in_the_loop(geom, design: str, path_name: str, python: bool) -> None:
    """The exported PC law in the compiled loop of each plant against the built-in law in the same loop."""
    from rprs.control import path, simulate
    from rprs.control.export import export_controller
    from rprs.control.exported import load_law

    the_path = path(path_name)
    print(f"the exported PC law in the loop: the {path_name} ({the_path.duration:g} s at 1 ms), design {design}")
    print(
        f"{'plant':7s} {'steps':>7s} {'built-in s':>11s} {'C law s':>9s} {'ratio':>6s} {'kappa rel diff':>15s}"
        + (f" {'Python-stepped s':>17s}" if python else "")
    )
    with tempfile.TemporaryDirectory() as tmp:
        law = load_law(export_controller(Path(tmp, "pc"), "pc", geom, design=design, steps=10).out, "pc", geom)
        for plant in ("casadi", "mujoco"):

            def run(plant=plant, **kw):
                return simulate(the_path, "pc", geom, plant=plant, **kw)

            simulate(the_path, "pc", geom, plant=plant, duration=0.01)  # load (or build) the libraries first
            simulate(the_path, "pc", geom, plant=plant, duration=0.01, law=law)
            tb, builtin = best_of(run, 2)
            tc, in_c = best_of(lambda: run(law=law), 2)
            diff = abs(in_c.kappa_rms_mm / builtin.kappa_rms_mm - 1)
            row = f"{plant:7s} {in_c.steps:7d} {tb:11.2f} {tc:9.2f} {tc / tb:5.2f}x {diff:15.2g}"
            record(
                f"the exported PC law in the {plant} plant's compiled loop, {path_name} {the_path.duration:g} s",
                f"{tc:.2f} s, {tc / tb:.2f}x",
                baseline=f"the built-in law in the same loop: {tb:.2f} s",
                target="at most 2x",
                met=tc / tb <= 2,
            )
            if python:
                tp, _ = best_of(lambda: run(law=law.stepped(), mujoco_loop="python"), 1)
                row += f" {tp:17.2f}"
                record(
                    f"the exported PC law stepped from Python, {plant} plant, {path_name} {the_path.duration:g} s",
                    f"{tp:.2f} s ({tp / tb:.0f}x)",
                    baseline=f"the built-in law in the compiled loop: {tb:.2f} s",
                )
            print(row + ("" if in_c.completed else f"  (stopped at {in_c.stop.time:.3f} s, as the built-in law's run)"))
    print("ratio: the C law's time over the built-in law's, both in the compiled loop; target at most 2x")


if __name__ == "__main__":
    main()
