"""Strict JSON for every ``--json``: numbers that do not exist are ``null``, with the reason beside them.

Python's ``json`` writes ``NaN`` and ``Infinity``, which most parsers reject. ``strict``
turns them into ``null`` and adds, beside any key whose value held one, a key
``<key>_null_reason`` that says why: the caller's reason when it knows one, else what
the value was (``-inf``, ``+inf``, ``nan``). ``dumps`` then refuses any non-finite
number that is left (``allow_nan=False``).
"""

from __future__ import annotations

import json
import math

import numpy as np


def _kind(x: float) -> str:
    return "nan" if math.isnan(x) else ("+inf" if x > 0 else "-inf")


def _clean(obj, found: list):
    if isinstance(obj, dict):
        return strict(obj)
    if isinstance(obj, (list, tuple)):
        return [_clean(v, found) for v in obj]
    if isinstance(obj, np.ndarray) and obj.dtype.kind in "biuf":
        # A whole array at once (a joint log's poses: 10^6 numbers), not number by number.
        bad = ~np.isfinite(obj) if obj.dtype.kind == "f" else np.zeros(obj.shape, dtype=bool)
        if not bad.any():
            return obj.tolist()
        found += [
            k for k, hit in (("nan", np.isnan(obj)), ("+inf", obj == np.inf), ("-inf", obj == -np.inf)) if hit.any()
        ]
        cells = obj.astype(object)
        cells[bad] = None
        return cells.tolist()
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist(), found)
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        if math.isfinite(x):
            return x
        found.append(_kind(x))
        return None
    return obj


def strict(obj: dict, reasons: dict | None = None) -> dict:
    """A JSON-safe copy of a dict: non-finite numbers as null, with ``<key>_null_reason`` beside them."""
    out = {}
    for key, value in obj.items():
        found: list = []
        out[key] = _clean(value, found)
        if found:
            why = (reasons or {}).get(key)
            kinds = ", ".join(sorted(set(found)))
            out[f"{key}_null_reason"] = f"{why} ({kinds})" if why else f"no finite value exists ({kinds})"
    return out


def dumps(obj: dict, reasons: dict | None = None, **kw) -> str:
    """``json.dumps`` of ``strict(obj)``; never writes NaN or Infinity."""
    return json.dumps(strict(obj, reasons), allow_nan=False, **kw)


def loads_strict(text: str, **kw):
    """Parse JSON, rejecting NaN and Infinity (what the tests hold every command's output to).

    Other keywords go to ``json.loads`` (an ``object_pairs_hook`` that refuses repeated keys, say).
    """

    def reject(name):
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=reject, **kw)


__all__ = ["strict", "dumps", "loads_strict"]
