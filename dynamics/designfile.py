"""The design file: one JSON file that carries a design from the optimiser to the simulators.

Layout (``"format": "rprs-design/1"``)::

    {
      "format": "rprs-design/1",
      "geometry": {"r": m, "l": m, "d_max": m, "delta": m, "psi": [rad, rad, rad], "R": m or null},
      "limits": {"phi_min": rad, "phi_max": rad, "rho_min": m, "s_min": 1},
      "inertia": {"m_a": kg, ..., "I_pz": kg m^2} or null,
      "certified_for": {"kind": "box" | "path" | "poses" | "union", ...,
                        "efforts"?: {"max_torque_Nm"?, "max_force_N"?, "payload_kg", "friction", "Ts",
                                     "peak_torque_Nm", "peak_force_N", "active": [bound]}} or null,
      "certificate": {"feasible": bool, "worst": {limit: {"margin", "pose", "leg"?, "time"?}},
                      "crossings": [s], "evaluations": n} or null,
      "provenance": {"toolkit": "rprs X.Y.Z", "method": ..., "seed": ..., "evaluations": ..., "date": ISO 8601}
    }

Everything is SI. Floats are written with Python's shortest round-trip repr, so a file
reads back to exactly the numbers that were saved. A file that is missing, malformed
or of an unknown format raises ``DesignFileError``, which names the field; so does a key
given twice (JSON would keep the last silently), and a value outside its physical range
(limits that would certify singular poses, a body without mass or inertia).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

from rprs.files import write_text
from rprs.jsonout import dumps, loads_strict

from .params import INERTIA_FIELDS, Geometry, Inertia, ParameterError, ReachLimits

FORMAT = "rprs-design/1"
FIELDS = ("format", "geometry", "limits", "inertia", "certified_for", "certificate", "provenance")


class DesignFileError(ValueError):
    """A design file that cannot be used: the message names the file and the field."""


@dataclass(frozen=True)
class DesignFile:
    """A design with what it was certified for, its certificate and where it came from."""

    geometry: Geometry
    limits: ReachLimits = ReachLimits()
    inertia: Inertia | None = None
    certified_for: dict | None = None
    certificate: dict | None = None
    provenance: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        g = self.geometry
        return {
            "format": FORMAT,
            "geometry": {"r": g.r, "l": g.l, "d_max": g.d_max, "delta": g.delta, "psi": list(g.psi), "R": g.R},
            "limits": self.limits.as_dict(),
            "inertia": None if self.inertia is None else self.inertia.as_dict(),
            "certified_for": self.certified_for,
            "certificate": self.certificate,
            "provenance": self.provenance,
        }

    def save(self, path) -> Path:
        """Write the file atomically (a temporary file, then a rename)."""
        return write_text(path, dumps(self.as_dict(), indent=2) + "\n")

    @staticmethod
    def load(path) -> DesignFile:
        """Read a design file; raises DesignFileError naming the field of any problem."""
        p = Path(path)
        try:
            text = p.read_text()
        except FileNotFoundError:
            raise DesignFileError(f"design file {p}: not found") from None
        except (OSError, UnicodeDecodeError) as e:
            raise DesignFileError(f"design file {p}: cannot read it ({e})") from None
        try:
            d = loads_strict(text, object_pairs_hook=_unique_keys)
        except _RepeatedKey as e:
            raise DesignFileError(f"design file {p}: {e}") from None
        except RecursionError:
            raise DesignFileError(
                f"design file {p}: not valid JSON here: nested too deeply to read (a design file is a few levels deep)"
            ) from None
        except ValueError as e:
            raise DesignFileError(f"design file {p}: not valid JSON ({e})") from None
        return DesignFile.from_dict(d, str(p))

    @staticmethod
    def from_dict(d, where: str = "design file") -> DesignFile:
        if not isinstance(d, dict):
            raise DesignFileError(f"{where}: expected a JSON object at the top")
        if "format" not in d:
            raise DesignFileError(f"{where}: field 'format' is missing; this toolkit reads {FORMAT!r}")
        fmt = d["format"]
        if fmt != FORMAT:
            raise DesignFileError(f"{where}: field 'format' is {fmt!r}; this toolkit reads {FORMAT!r}")
        _refuse_unknown(d, FIELDS, where)
        g = _section(d, "geometry", where, required=True, fields=("r", "l", "d_max", "delta", "psi", "R"))
        geometry = _build(
            Geometry,
            where,
            "geometry",
            {
                "r": _number(g, "r", where, "geometry"),
                "l": _number(g, "l", where, "geometry"),
                "d_max": _number(g, "d_max", where, "geometry"),
                "delta": _number(g, "delta", where, "geometry", default=0.0),
                "psi": _psi(g, where),
                "R": _number(g, "R", where, "geometry", default=None),
            },
        )
        lim = _section(d, "limits", where, required=False, fields=[f.name for f in dataclasses.fields(ReachLimits)])
        limits = (
            ReachLimits()
            if lim is None
            else _build(
                ReachLimits,
                where,
                "limits",
                {
                    f.name: _number(lim, f.name, where, "limits", default=f.default)
                    for f in dataclasses.fields(ReachLimits)
                },
            )
        )
        ine = _section(d, "inertia", where, required=False, fields=INERTIA_FIELDS)
        inertia = (
            None
            if ine is None
            else _build(
                Inertia,
                where,
                "inertia",
                {k: _number(ine, k, where, "inertia", default=getattr(Inertia(), k)) for k in INERTIA_FIELDS},
            )
        )
        extras = {}
        for key in ("certified_for", "certificate", "provenance"):
            v = d.get(key)
            if v is not None and not isinstance(v, dict):
                raise DesignFileError(f"{where}: field {key!r} must be an object or null")
            extras[key] = v
        return DesignFile(
            geometry, limits, inertia, extras["certified_for"], extras["certificate"], extras["provenance"] or {}
        )


def provenance(method: str, seed, evaluations) -> dict:
    """Who made a design, and how: the toolkit's version, the method, its seed and evaluations, and when."""
    import datetime

    from rprs import __version__

    return {
        "toolkit": f"rprs {__version__}",
        "method": method,
        "seed": seed,
        "evaluations": evaluations,
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }


def _section(d, key, where, required, fields):
    v = d.get(key)
    if v is None:
        if required:
            raise DesignFileError(f"{where}: field {key!r} is missing")
        return None
    if not isinstance(v, dict):
        raise DesignFileError(f"{where}: field {key!r} must be an object")
    _refuse_unknown(v, fields, where, key)
    return v


def _refuse_unknown(section: dict, fields, where: str, parent: str | None = None) -> None:
    """A misspelt key would leave its default in place, silently another robot: refuse it by name."""
    unknown = sorted(set(section) - set(fields))
    if unknown:
        names = ", ".join(repr(k if parent is None else f"{parent}.{k}") for k in unknown)
        raise DesignFileError(f"{where}: unknown field(s) {names}; {parent or 'the file'} has {', '.join(fields)}")


class _RepeatedKey(ValueError):
    pass


def _unique_keys(pairs) -> dict:
    """A JSON object whose keys are all different: json keeps the last of two silently."""
    seen = set()
    for key, _ in pairs:
        if key in seen:
            names = list(dict.fromkeys(k for k, _ in pairs))
            keys = ", ".join(names[:8]) + (", ..." if len(names) > 8 else "")
            raise _RepeatedKey(f"key {key!r} is given twice (in the object with {keys}); keep one")
        seen.add(key)
    return dict(pairs)


_MISSING = object()


def _finite(v, name: str, where: str) -> float | None:
    """v as a float, or None unless it is a finite number (an int too large for a double is not)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    try:
        x = float(v)
    except OverflowError:
        raise DesignFileError(
            f"{where}: field {name!r} must be a finite number, got an integer of {len(str(abs(v)))} digits"
        ) from None
    return x if math.isfinite(x) else None


def _number(section, key, where, parent, default=_MISSING):
    v = section.get(key, _MISSING)
    if v is _MISSING or (v is None and default is None):
        if default is _MISSING:
            raise DesignFileError(f"{where}: field '{parent}.{key}' is missing")
        return default
    x = _finite(v, f"{parent}.{key}", where)
    if x is None:
        shown = repr(v) if len(repr(v)) <= 60 else f"{type(v).__name__} {repr(v)[:40]}..."
        raise DesignFileError(f"{where}: field '{parent}.{key}' must be a finite number, got {shown}")
    return x


def _psi(g, where):
    v = g.get("psi", _MISSING)
    if v is _MISSING:
        return Geometry.__dataclass_fields__["psi"].default
    angles = [_finite(x, "geometry.psi", where) for x in v] if isinstance(v, list) and len(v) == 3 else None
    if angles is None or None in angles:
        raise DesignFileError(f"{where}: field 'geometry.psi' must be a list of three finite angles in rad")
    return tuple(angles)


def _build(cls, where, parent, values):
    try:
        return cls(**values)
    except ParameterError as e:
        raise DesignFileError(f"{where}: field '{parent}.{e.field}' {e.message}") from None
    except ValueError as e:
        raise DesignFileError(f"{where}: field '{parent}': {e}") from None


__all__ = ["DesignFile", "DesignFileError", "FORMAT", "provenance"]
