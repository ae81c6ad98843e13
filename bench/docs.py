"""The timing tables of the docs, measured: ``python -m bench.docs [--only SECTIONS]``.

    python -m bench.docs                          # every section (about 40 minutes on 2 cores)
    python -m bench.docs --only first-run,cluster  # some; the others keep their last measurement
    python -m bench.docs --render                  # write the tables again from docs/timings.json

It times what the docs promise, each command as a whole process, one at a time, and writes
the measurements with the machine they were made on (cores, CPU model, the load average
before and after) to docs/timings.json, then renders them: docs/timings.md (a page of the
site), and the regions between ``<!-- bench.docs: SECTION -->`` and ``<!-- /bench.docs -->``
in README.md, docs/index.md and docs/cluster.md. tests/test_docs.py holds those regions to
the rendering of the JSON, so a table cannot be edited by hand, and a figure cannot drift
from its measurement without the test saying so. Run it with nothing else running: the
load it saw is printed with the table.

Sections: ``first-run`` (what each first command costs with an empty compile cache, and
the next run), ``commands`` (the longer commands the docs show, the cache warm),
``studies`` (each study, full and --quick), ``cluster`` (--scheduler local:2 against the
default), ``benchmarks`` (each ``python -m bench.X``'s headline figures, as it
records them, beside its baseline and target, with the verdict). Files go to a temporary
folder. Each section is written as soon as it is measured (every file through a temporary
name), so a run that is interrupted or fails keeps the sections before it.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench import RECORD, cpu_name, load

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "docs" / "timings.json"
PAGE = ROOT / "docs" / "timings.md"
INCLUDERS = ("README.md", "docs/index.md", "docs/cluster.md")
REGION = re.compile(r"(<!-- bench\.docs: ([a-z-]+) -->\n)(.*?)(<!-- /bench\.docs -->)", re.S)
PY = "python"  # how the tables write the interpreter

POSE = ["--pose", "0.05", "0", "0.2", "0", "0", "0"]
FIRST_RUN = [  # (command, what it compiles on a fresh machine)
    (["rprs", "optimize", "--workspace", "W1"], "nothing (the GA is numpy)"),
    (["rprs", "simulate", "--path", "circle", "--controller", "pc", "--no-noise"], "the closed loop"),
    (
        [
            "rprs",
            "simulate",
            "--path",
            "polygon",
            "--design",
            "vp",
            "--controller",
            "pc",
            "--plant",
            "mujoco",
            "--no-noise",
        ],
        "MuJoCo's controller and C loop",
    ),
    (["rprs", "model", *POSE, "--compiled"], "the leg-space model"),
    (["rprs", "model", *POSE, "--formulation", "lagrange", "--compiled"], "the Lagrange model"),
    ([PY, "docs/make_tutorial.py", "--no-write"], "what its cells use (in its kernel, not counted here)"),
]
COMMANDS = [  # the commands the docs name that take longer than a few seconds, from a warm cache
    ["rprs", "optimize", "--workspace", "W1"],
    ["rprs", "optimize", "--path", "polygon"],
    ["rprs", "optimize", "--path", "polygon", "--objectives", "size,torque"],
    ["rprs", "optimize", "--robot", "ups", "--workspace", "S1"],
    ["rprs", "optimize", "--robot", "ups", "--path", "polygon"],
    ["rprs", "effort", "--path", "polygon", "--design", "vp"],
    ["rprs", "retime", "--path", "polygon", "--design", "vp", "--max-torque", "6", "--max-force", "80"],
    ["rprs", "simulate", "--path", "polygon", "--design", "vp", "--controller", "pc"],
    ["rprs", "simulate", "--path", "polygon", "--design", "vp", "--controller", "pc", "--plant", "mujoco"],
]
STUDIES = [
    "table1",
    "table4",
    "figures",
    "sensitivity",
    "virtual_prototype",
    "animation",
    "task_design",
    "pareto",
    "design_map",
    "stewart",
]
CLUSTER = [
    ["rprs", "optimize", "--workspace", "W1", "--seed", "1", "--json"],
    [PY, "-m", "studies.table1", "--quick"],
    [PY, "-m", "studies.table4", "--quick"],
    [PY, "-m", "studies.sensitivity", "--quick"],
    [PY, "-m", "studies.design_map", "--quick"],
]
BENCHMARKS = [
    ["simulate"],
    ["cli"],
    ["optimize"],
    ["fk"],
    ["mujoco"],
    ["controller", "--python"],
    ["dynamics"],
    ["pareto"],
    ["pareto", "--objectives", "size,torque"],
    ["sweep"],
]
SECTIONS = ("first-run", "commands", "studies", "cluster", "benchmarks")
TITLES = {
    "first-run": "The first run and the next",
    "commands": "The longer commands",
    "studies": "The studies",
    "cluster": "A local Dask cluster against the default",
    "benchmarks": "The benchmarks",
}


# -- measuring ------------------------------------------------------------------------------------


def _argv(cmd: list[str]) -> list[str]:
    """The command as this interpreter runs it (rprs through -m, so that the installed one runs)."""
    if cmd[0] == "rprs":
        return [sys.executable, "-m", "rprs.cli", *cmd[1:]]
    if cmd[0] == PY:
        return [sys.executable, *cmd[1:]]
    return cmd


def _run(cmd: list[str], cwd: Path, env: dict | None = None, out: Path | None = None) -> tuple[float, str]:
    """(wall seconds, stderr) of one command; a failure stops the measurement with its message."""
    argv = _argv(cmd) + ([] if out is None else ["--out", str(out)])
    print(f"bench.docs: {' '.join(cmd)}", file=sys.stderr, flush=True)
    t = time.perf_counter()
    r = subprocess.run(argv, cwd=cwd, env={**os.environ, **(env or {})}, capture_output=True, text=True)
    wall = time.perf_counter() - t
    if r.returncode != 0:
        tail = (r.stderr.strip().splitlines() or ["(no message)"])[-1]
        raise SystemExit(f"bench.docs: `{' '.join(cmd)}` exited {r.returncode}: {tail}")
    return wall, r.stderr


def _workdir() -> Path:
    """A temporary folder, with an empty results/, where the commands run that write beside them."""
    tmp = Path(tempfile.mkdtemp(prefix="rprs-bench-docs-"))
    (tmp / "results").mkdir()
    return tmp


def first_run(work: Path) -> list[dict]:
    rows = []
    for cmd, compiles in FIRST_RUN:
        cache = Path(tempfile.mkdtemp(prefix="cache-", dir=work))
        env = {"RPRS_CACHE_DIR": str(cache)}
        cwd = ROOT if cmd[0] == PY else work
        cold, err = _run(cmd, cwd, env)
        warm, _ = _run(cmd, cwd, env)
        built = re.findall(r"rprs: compiling (\S+)", err)
        rows.append(
            {
                "command": " ".join(cmd),
                "first": cold,
                "next": warm,
                "compiles": compiles,
                "libraries": len(set(built)),
            }
        )
    return rows


def commands(work: Path) -> list[dict]:
    rows: list[dict] = []
    for cmd in COMMANDS:
        out = ["--out", str(work / f"out-{len(rows)}.csv")] if "retime" in cmd else []
        wall, _ = _run(cmd + out, work)
        rows.append({"command": " ".join(cmd), "wall": wall})
    return rows


def studies(work: Path) -> list[dict]:
    rows = []
    for name in STUDIES:
        full, _ = _run([PY, "-m", f"studies.{name}"], ROOT, out=work / name)
        quick, _ = _run([PY, "-m", f"studies.{name}", "--quick"], ROOT, out=work / f"{name}-quick")
        rows.append({"command": f"{PY} -m studies.{name}", "full": full, "quick": quick})
    return rows


def cluster(work: Path) -> list[dict]:
    rows = []
    for cmd in CLUSTER:
        study = cmd[0] == PY  # a study writes under --out; rprs optimize writes nothing
        cwd, out = (ROOT, work / "cluster") if study else (work, None)
        alone, _ = _run(cmd, cwd, out=out)
        local, _ = _run([*cmd, "--scheduler", "local:2"], cwd, out=out)
        rows.append({"command": " ".join(cmd), "without": alone, "local2": local})
    return rows


def benchmarks(work: Path) -> list[dict]:
    rows: list[dict] = []
    for args in BENCHMARKS:
        record = work / f"bench-{len(rows)}.jsonl"
        cmd = [PY, "-m", f"bench.{args[0]}", *args[1:]]
        wall, _ = _run(cmd, ROOT, {RECORD: str(record)})
        figures = [json.loads(line) for line in record.read_text().splitlines()] if record.exists() else []
        if not figures:
            raise SystemExit(f"bench.docs: `{' '.join(cmd)}` recorded no figure")
        rows.append({"command": " ".join(cmd), "wall": wall, "figures": figures})
    return rows


def machine() -> dict:
    return {"cores": os.cpu_count(), "cpu": cpu_name(), "arch": platform.machine(), "system": platform.system()}


MEASURE = {
    "first-run": first_run,
    "commands": commands,
    "studies": studies,
    "cluster": cluster,
    "benchmarks": benchmarks,
}


def measure(section: str, work: Path) -> dict:
    from importlib.metadata import version

    before, t = load(), time.perf_counter()
    rows = MEASURE[section](work)
    return {
        "command": f"python -m bench.docs --only {section}",
        "date": datetime.date.today().isoformat(),
        "minutes": round((time.perf_counter() - t) / 60, 1),
        "machine": machine(),
        "load": [before, load()],
        "versions": {"python": platform.python_version(), **{p: version(p) for p in ("rprs", "casadi", "mujoco")}},
        "rows": rows,
    }


# -- rendering ------------------------------------------------------------------------------------


def _s(seconds: float | None) -> str:
    if seconds is None:
        return "—"
    return f"{seconds:.1f} s" if seconds < 100 else f"{seconds / 60:.1f} min"


def _compiled(what: str, n: int) -> str:
    return what if not n else f"{what} ({n} {'library' if n == 1 else 'libraries'})"


def _cells(*cells) -> str:
    return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"


def _stamp(data: dict) -> str:
    m, (before, after) = data["machine"], data["load"]
    v = data["versions"]
    return (
        f"*Measured by `{data['command']}` on {data['date']} ({data['minutes']:g} min), on a machine of "
        f"{m['cores']} cores ({m['cpu']}, {m['arch']}, {m['system']}), with a 1-minute load average of "
        f"{before} before and {after} after; rprs {v['rprs']}, Python {v['python']}, CasADi {v['casadi']}, "
        f"MuJoCo {v['mujoco']}. Wall clock, one command at a time.*"
    )


def render(section: str, data: dict) -> str:
    """The markdown of one section's measurement: its stamp and its table."""
    rows = data["rows"]
    if section == "first-run":
        head = ["command", "first run (empty cache)", "next run", "the first run compiles"]
        body = [
            [f"`{r['command']}`", _s(r["first"]), _s(r["next"]), _compiled(r["compiles"], r["libraries"])] for r in rows
        ]
    elif section == "commands":
        head = ["command", "wall clock"]
        body = [[f"`{r['command']}`", _s(r["wall"])] for r in rows]
    elif section == "studies":
        head = ["command", "full", "`--quick`"]
        body = [[f"`{r['command']}`", _s(r["full"]), _s(r["quick"])] for r in rows]
    elif section == "cluster":
        head = ["command", "without", "`--scheduler local:2`", "`local:2` / without"]
        body = [
            [f"`{r['command']}`", _s(r["without"]), _s(r["local2"]), f"{r['local2'] / r['without']:.1f}"] for r in rows
        ]
    else:
        head = ["benchmark", "figure", "measured", "baseline, same run", "target", "verdict"]
        body = []
        for r in rows:
            for i, f in enumerate(r["figures"]):
                said = {True: "met", False: "**NOT met**", None: "—"}[f["met"]]
                first = f"`{r['command']}` ({_s(r['wall'])})" if i == 0 else ""
                body.append([first, f["figure"], f["measured"], f["baseline"] or "—", f["target"] or "—", said])
    table = [_cells(*head), _cells(*["---"] * len(head)), *(_cells(*b) for b in body)]
    return _stamp(data) + "\n\n" + "\n".join(table) + "\n"


def region(section: str, data: dict) -> str:
    """What stands between a section's markers in the including files."""
    return "<!-- generated: edit bench/docs.py or run it, not this table -->\n" + render(section, data)


def page(all_data: dict) -> str:
    parts = [
        "# Timings\n",
        "Every time the documentation gives is measured by `python -m bench.docs` and written here, with the "
        "machine and the load it was measured on; the README and the other pages include these tables. On "
        "another machine the times differ; the ratios (each benchmark's figure against a baseline measured "
        "in the same run) hold better. The machine of a table is the one its first line names.\n",
    ]
    for section in SECTIONS:
        body = render(section, all_data[section]) if section in all_data else "*Not measured yet.*\n"
        parts.append(f"## {TITLES[section]}\n\n" + body)
    return "\n".join(parts)


def include(text: str, all_data: dict) -> str:
    """text with every bench.docs region replaced by its section's rendering."""

    def sub(m):
        section = m.group(2)
        if section not in SECTIONS:
            raise SystemExit(f"bench.docs: a region names section {section!r}; the sections are {', '.join(SECTIONS)}")
        if section not in all_data:  # tests/test_timings.py fails until it is measured
            return m.group(1) + f"*Not measured yet: `python -m bench.docs --only {section}`.*\n" + m.group(4)
        return m.group(1) + region(section, all_data[section]) + m.group(4)

    return REGION.sub(sub, text)


def write_all(all_data: dict) -> list[Path]:
    from rprs.util.files import write_text

    written = [write_text(DATA, json.dumps(all_data, indent=1) + "\n"), write_text(PAGE, page(all_data))]
    for name in INCLUDERS:
        path = ROOT / name
        text = path.read_text()
        new = include(text, all_data)
        if new != text:
            written.append(write_text(path, new))
    return written


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", metavar="SECTIONS", help=f"comma-separated, of {', '.join(SECTIONS)} (default all)")
    ap.add_argument("--render", action="store_true", help="measure nothing: render docs/timings.json again")
    args = ap.parse_args(argv)
    only = args.only.split(",") if args.only else list(SECTIONS)
    if unknown := set(only) - set(SECTIONS):
        ap.error(f"--only: no section {', '.join(sorted(unknown))}; choose from {', '.join(SECTIONS)}")
    all_data = json.loads(DATA.read_text()) if DATA.exists() else {}
    if args.render:
        _report(write_all(all_data))
        return 0
    work = _workdir()
    try:
        for section in only:  # each section written as soon as it is measured, every file whole
            all_data[section] = measure(section, work)
            _report(write_all(all_data))
    except KeyboardInterrupt:
        print("bench.docs: interrupted; the sections measured before it are written, this one is not", file=sys.stderr)
        return 130
    finally:
        import shutil

        shutil.rmtree(work, ignore_errors=True)
    return 0


def _report(paths) -> None:
    for p in paths:
        print(f"wrote {p.relative_to(ROOT)}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
