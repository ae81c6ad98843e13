"""The benchmarks: each prints its figure beside a baseline measured in the same run (python -m bench.<name>)."""

from __future__ import annotations

import math
import time
from typing import Any


def best_of(fn, repeat: int) -> tuple[float, Any]:
    """The least wall time of repeat calls (s), and the last result."""
    best, out = math.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out
