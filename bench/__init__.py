"""The benchmarks: each prints its figure beside a baseline measured in the same run (python -m bench.<name>).

Each also records its headline figures, with their baselines, targets and verdicts, through
`record`; ``python -m bench.docs`` runs them and writes the tables the README and the docs include.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from pathlib import Path
from typing import Any

RECORD = "RPRS_BENCH_RECORD"  # a file of JSON lines that `record` appends to, when set (by bench.docs)


def best_of(fn, repeat: int) -> tuple[float, Any]:
    """The least wall time of repeat calls (s), and the last result."""
    best, out = math.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def verdict(met: bool) -> str:
    return "met" if met else "NOT met"


def record(figure: str, measured: str, *, baseline: str = "", target: str = "", met: bool | None = None) -> None:
    """One headline figure of this benchmark, for ``python -m bench.docs``'s table (a no-op otherwise).

    ``measured`` and ``baseline`` are as the benchmark prints them (value and unit, the baseline
    measured in the same run); ``target`` is the goal, ``met`` whether it holds (None: no target).
    """
    path = os.environ.get(RECORD)
    if path:
        row = {"figure": figure, "measured": measured, "baseline": baseline, "target": target, "met": met}
        with open(path, "a", encoding="utf-8") as f:
            f.write(json.dumps(row) + "\n")


def cpu_name() -> str:
    """The CPU's model name, as /proc/cpuinfo gives it (else what platform knows)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def load() -> float | None:
    """The 1-minute load average (None where the system has none)."""
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return None
