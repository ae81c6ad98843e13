"""Benchmark of the command line as a user runs it: each command as a whole process against its own core.

    python -m bench.cli [--repeat 3]

For each command it times the whole process (start-up, imports, argument checks, the
work, the output), best of ``--repeat``, and the command's core measured in the same
run: the closed loop's own time for ``simulate`` (which it reports), and the library
call in this process for the others; it prints both and their ratio. It also times a
bare ``import numpy, casadi``, the floor every command pays. The targets (issue 14):
``simulate`` (the circle, 100 s simulated) a whole process within 1.5 x its loop plus
that import; ``optimize --workspace W1`` within 5 s; ``fk --joints-file`` (a 120 s log
at 1 kHz on vp) within 20 us a sample for its core, ``fk_track``. Issue 22: the same log,
read and its poses written with ``--out`` (``fk-out``), within 1.5 x ``fk_track`` plus the
command's own start-up, which is the same command on a log of two rows (its imports,
pandas among them, and its argument checks).

    python -m bench.cli --only fk,fk-out    # some of the commands
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench import record
from bench import verdict as said


def _process(args, repeat):
    """(best wall seconds, stdout of the last run) of `python -m rprs.cli ARGS`."""
    best, out = float("inf"), ""
    for _ in range(repeat):
        t = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "rprs.cli", *args], capture_output=True, text=True)
        best = min(best, time.perf_counter() - t)
        out = r.stdout
    return best, out


def _import_floor(repeat):
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import numpy, casadi"], check=True)
        best = min(best, time.perf_counter() - t)
    return best


def _best(fn, repeat):
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3, help="runs of each command; the best counts (default 3)")
    ap.add_argument("--only", metavar="NAMES", help="comma-separated commands to time (default: all)")
    args = ap.parse_args()
    import warnings

    warnings.filterwarnings("ignore")
    import numpy as np

    from rprs.control import Circle, Disturbances, simulate
    from rprs.control.export import generate
    from rprs.control.mujoco_plant import export_mjcf
    from rprs.design import BoxTask, PathTask, optimize
    from rprs.dynamics import DESIGNS, WORKSPACES, check_pose, ik, model
    from rprs.dynamics.effort import TaskSamples, efforts
    from rprs.dynamics.forward_kinematics import fk_track
    from rprs.dynamics.paths import Polygon

    W3, VP = DESIGNS["paper-W3"], DESIGNS["vp"]
    mu = np.array([0.05, 0, 0.2, 0, 0, 0])
    tmp = Path(tempfile.mkdtemp(prefix="rprs-bench-cli-"))
    log = Circle(orientation_scale=0.2)
    Q = ik(log(np.arange(120_000) * 1e-3)[0], VP).q
    log_rows = np.c_[np.degrees(Q[:, :3]), Q[:, 3:]]
    for name, rows in (("log.csv", log_rows), ("log2.csv", log_rows[:2])):
        np.savetxt(tmp / name, rows, delimiter=",", header="TH1,TH2,TH3,D1,D2,D3", comments="")
    floor = _import_floor(args.repeat)
    cores = {
        "ik": lambda: check_pose(mu, W3),
        "fk": lambda: fk_track(Q, VP),
        "fk-out": lambda: fk_track(Q, VP),
        "reach": lambda: PathTask(Polygon()).certify(VP),
        "model": lambda: model(W3, compiled=False).mass_matrix(mu, np.ones(11)),
        "effort": lambda: efforts(TaskSamples.from_path(Polygon()), VP),
        "optimize": lambda: optimize(BoxTask(WORKSPACES["W1"]), seed=1),
        "export": lambda: export_mjcf(VP),
        "export-controller": lambda: generate("pc", VP),
    }
    commands: dict[str, list] = {
        "ik": ["ik", "--pose", "0.05", "0", "0.2", "0", "0", "0", "--json"],
        "fk": ["fk", "--joints-file", tmp / "log.csv", "--design", "vp", "--out", tmp / "poses.csv", "--json"],
        "fk-out": ["fk", "--joints-file", tmp / "log.csv", "--design", "vp", "--out", tmp / "poses.csv"],
        "reach": ["reach", "--path", "polygon", "--design", "vp", "--json"],
        "model": ["model", "--pose", "0.05", "0", "0.2", "0", "0", "0", "--json"],
        "effort": ["effort", "--path", "polygon", "--design", "vp", "--json"],
        "optimize": ["optimize", "--workspace", "W1", "--seed", "1", "--json", "--quiet"],
        "simulate": ["simulate", "--path", "circle", "--controller", "pc", "--no-noise", "--json"],
        "export": ["export", "--design", "vp", "--out", tmp / "robot.xml", "--json"],
        "export-controller": ["export-controller", "--controller", "pc", "--design", "vp", "--out", tmp / "pc"],
    }
    if args.only:
        unknown = set(args.only.split(",")) - set(commands)
        if unknown:
            ap.error(f"--only: no command {', '.join(sorted(unknown))}; choose from {', '.join(commands)}")
        commands = {k: v for k, v in commands.items() if k in args.only.split(",")}
    simulate(Circle(), "pc", duration=1.0, disturbances=Disturbances.off())  # load the libraries once
    print(f"whole process against its core, best of {args.repeat}; `import numpy, casadi` alone: {floor:.3f} s")
    print(f"  {'command':18s} {'process':>9s} {'core':>9s} {'ratio':>7s}  target")
    try:
        for name, argv in commands.items():
            wall, out = _process([str(a) for a in argv], args.repeat)
            # simulate reports its loop's own time, measured inside that process; the others' cores run here.
            core = json.loads(out)["seconds"] if name == "simulate" else _best(cores[name], args.repeat)
            verdict, goal, met = "", "", None
            if name == "simulate":
                target = 1.5 * core + floor
                goal, met = f"<= 1.5 x loop + import = {target:.2f} s", wall <= target
                verdict = f"{goal}: {said(met)}"
            elif name == "optimize":
                goal, met = "<= 5 s", wall <= 5
                verdict = f"{goal}: {said(met)}"
            elif name == "fk":
                us = core / len(Q) * 1e6
                verdict = f"fk_track {us:.1f} us a sample of {len(Q)} <= 20 us: {said(us <= 20)}"
                record(
                    f"fk_track, a {len(Q)}-sample joint log", f"{us:.1f} us a sample", target="<= 20 us", met=us <= 20
                )
            elif name == "fk-out":
                start, _ = _process(
                    [str(a) if a != tmp / "log.csv" else str(tmp / "log2.csv") for a in argv], args.repeat
                )
                target = 1.5 * core + start
                goal, met = f"<= 1.5 x fk_track + start-up = {target:.2f} s", wall <= target
                verdict = (
                    f"<= 1.5 x fk_track + start-up ({start:.2f} s, a 2-row log) = {target:.2f} s: "
                    f"{said(met)}; read, write and the rest {max(wall - start - core, 0.0):.2f} s"
                )
            print(f"  {name:18s} {wall:8.2f}s {core:8.3f}s {wall / core:6.1f}x  {verdict}")
            record(
                f"`rprs {name}` as a whole process (bench.cli's arguments)",
                f"{wall:.2f} s",
                baseline=f"its core in process {core:.3f} s ({wall / core:.1f}x); `import numpy, casadi` {floor:.2f} s",
                target=goal,
                met=met,
            )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
