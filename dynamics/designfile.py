"""The design file: one JSON file that carries a design from the optimiser to the simulators.

Layout (``"format": "rprs-design/2"``)::

    {
      "format": "rprs-design/2",
      "robot": "rprs" | "ups" | ...,      # the robot's name (``rprs.dynamics.robot.robots()``)
      "geometry": {field: value, ...},    # the robot's geometry dataclass, field by field
      "limits": {field: value, ...},      # its reach-limits dataclass
      "inertia": {field: value, ...} or null,   # its inertia dataclass; null: the robot's defaults
      "certified_for": {"kind": "box" | "path" | "poses" | "union", ...,
                        "efforts"?: {"max_torque_Nm"?, "max_force_N"?, "payload_kg", "friction", "Ts",
                                     "peak_torque_Nm", "peak_force_N", "active": [bound]}} or null,
      "certificate": {"feasible": bool, "worst": {limit: {"margin", "pose", "leg"?, "time"?}},
                      "crossings": [s], "evaluations": n} or null,
      "provenance": {"toolkit": "rprs X.Y.Z", "method": ..., "seed": ..., "evaluations": ..., "date": ISO 8601}
    }

The sections are written and read through ``dataclasses.fields`` of the robot's own
``geometry``, ``limits`` and ``inertia`` classes, so a robot needs nothing here: the
3-RPRS's geometry is {"r", "l", "d_max", "delta", "psi", "R"} (m, rad; R null means d_max),
the 6-UPS's {"R_b", "R_p", "L_min", "stroke", "beta_b", "beta_p"} (m, rad). A field with a
default may be left out (it takes the default); one without must be given. A tuple field
(the 3-RPRS's psi) is a list of that many numbers; a field whose default is None may be null.

``"rprs-design/1"`` files (before robots had names) are read as 3-RPRS designs: the same
layout without ``"robot"``. Files are always written as ``"rprs-design/2"``.

Everything is SI. Floats are written with Python's shortest round-trip repr, so a file
reads back to exactly the numbers that were saved. A file that is missing, malformed
or of an unknown format raises ``DesignFileError``, which names the field; so does a key
that is not the robot's (a misspelt one would leave its default silently), a key given
twice (JSON would keep the last silently), and a value outside its physical range
(limits that would certify singular poses, a body without mass or inertia).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rprs.util.files import write_text
from rprs.util.jsonout import dumps, loads_strict

from .params import ParameterError
from .robot import Robot, get, robot_of, robots

FORMAT = "rprs-design/2"
FORMAT_V1 = "rprs-design/1"  # read as a 3-RPRS design; never written
READS = (FORMAT, FORMAT_V1)
FIELDS = ("format", "robot", "geometry", "limits", "inertia", "certified_for", "certificate", "provenance")
FIELDS_V1 = tuple(f for f in FIELDS if f != "robot")
V1_ROBOT = "rprs"


class DesignFileError(ValueError):
    """A design file that cannot be used: the message names the file and the field."""


@dataclass(frozen=True)
class DesignFile:
    """A design with what it was certified for, its certificate and where it came from.

    Parameters
    ----------
    geometry : a robot's geometry (``params.Geometry``, ``StewartGeometry``, ...); it names the robot
    limits : that robot's reach limits; None takes its defaults (SPEC's)
    inertia : that robot's inertias, or None for its defaults (the 3-RPRS's Table 2)
    certified_for : the task's ``describe()`` (and the effort bounds), or None
    certificate : the certificate's ``as_dict()``, or None
    provenance : who made it, and how (``provenance()``)
    """

    geometry: Any
    limits: Any = None
    inertia: Any = None
    certified_for: dict | None = None
    certificate: dict | None = None
    provenance: dict = field(default_factory=dict)

    def __post_init__(self):
        rob = self.robot
        if not isinstance(self.geometry, rob.geometry):
            raise ValueError(
                f"a design file holds one design: a {rob.geometry.__name__}, got {type(self.geometry).__name__}"
            )
        if self.limits is None:
            object.__setattr__(self, "limits", rob.limits())
        for what, value, cls in (("limits", self.limits, rob.limits), ("inertia", self.inertia, rob.inertia)):
            if value is not None and not isinstance(value, cls):
                raise ValueError(
                    f"design file: {what} of type {type(value).__name__} are not the {rob.title}'s ({cls.__name__})"
                )

    @property
    def robot(self) -> Robot:
        """The robot the design belongs to (its geometry names it)."""
        return robot_of(self.geometry)

    def as_dict(self) -> dict:
        return {
            "format": FORMAT,
            "robot": self.robot.name,
            "geometry": _fields_of(self.geometry),
            "limits": _fields_of(self.limits),
            "inertia": None if self.inertia is None else _fields_of(self.inertia),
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
        reads = " or ".join(repr(f) for f in READS)
        if "format" not in d:
            raise DesignFileError(f"{where}: field 'format' is missing; this toolkit reads {reads}")
        fmt = d["format"]
        if fmt not in READS:
            raise DesignFileError(f"{where}: field 'format' is {fmt!r}; this toolkit reads {reads}")
        _refuse_unknown(d, FIELDS if fmt == FORMAT else FIELDS_V1, where)
        rob = get(V1_ROBOT) if fmt == FORMAT_V1 else _robot(d, where)
        geometry = _build(rob.geometry, where, "geometry", _section(d, "geometry", where, rob.geometry, required=True))
        lim = _section(d, "limits", where, rob.limits, required=False)
        limits = rob.limits() if lim is None else _build(rob.limits, where, "limits", lim)
        ine = _section(d, "inertia", where, rob.inertia, required=False)
        inertia = None if ine is None else _build(rob.inertia, where, "inertia", ine)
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

    from rprs.util import version

    return {
        "toolkit": f"rprs {version()}",
        "method": method,
        "seed": seed,
        "evaluations": evaluations,
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }


def _robot(d: dict, where: str) -> Robot:
    """The robot a rprs-design/2 file names (field "robot")."""
    known = ", ".join(robots())
    if "robot" not in d:
        raise DesignFileError(f"{where}: field 'robot' is missing; a {FORMAT} file names its robot ({known})")
    name = d["robot"]
    if not isinstance(name, str) or name not in robots():
        shown = repr(name) if len(repr(name)) <= 60 else f"{type(name).__name__} {repr(name)[:40]}..."
        raise DesignFileError(f"{where}: field 'robot' is {shown}; this toolkit knows the robots {known}")
    return get(name)


def _fields_of(obj) -> dict:
    """A dataclass as a JSON object, field by field (tuples as lists)."""
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        out[f.name] = list(v) if isinstance(v, tuple) else v
    return out


def _section(d, key, where, cls, required: bool) -> dict | None:
    """The values of section ``key`` for the dataclass ``cls``, each read by ``_value``; None when null or absent."""
    v = d.get(key)
    if v is None:
        if required:
            raise DesignFileError(f"{where}: field {key!r} is missing")
        return None
    if not isinstance(v, dict):
        raise DesignFileError(f"{where}: field {key!r} must be an object")
    fields = [f for f in dataclasses.fields(cls) if f.init]
    _refuse_unknown(v, [f.name for f in fields], where, key)
    return {f.name: _value(v, f, where, key) for f in fields}


def _default(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return _MISSING


def _value(section: dict, f: dataclasses.Field, where: str, parent: str):
    """One field: a finite number, or (where its default is a tuple) a list of that many, or null where its
    default is None; its default where left out, and a DesignFileError naming it where it has none."""
    default = _default(f)
    if isinstance(default, tuple):
        v = section.get(f.name, _MISSING)
        if v is _MISSING:
            return default
        n = len(default)
        values = [_finite(x, f"{parent}.{f.name}", where) for x in v] if isinstance(v, list) and len(v) == n else None
        if values is None or None in values:
            raise DesignFileError(f"{where}: field '{parent}.{f.name}' must be a list of {n} finite numbers")
        return tuple(values)
    return _number(section, f.name, where, parent, default=default)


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


def _build(cls, where, parent, values):
    try:
        return cls(**values)
    except ParameterError as e:
        raise DesignFileError(f"{where}: field '{parent}.{e.field}' {e.message}") from None
    except ValueError as e:
        raise DesignFileError(f"{where}: field '{parent}': {e}") from None


def load_design(source) -> DesignFile:
    """A design: a design file (JSON, see ``DesignFile``), or the name of a robot's built-in design.

    ``load_design("paper-W3").geometry`` is Table 1's W3 design of the 3-RPRS; a name of another
    robot's ``designs`` (the 6-UPS's among them) works too. DesignFileError when neither.
    """
    from .robot import robots

    if isinstance(source, str) and not source.endswith(".json"):
        for robot in robots().values():
            if source in robot.designs:
                return DesignFile(robot.designs[source], provenance={"design": source})
        names = ", ".join(n for r in robots().values() for n in r.designs)
        raise DesignFileError(f"{source!r} is neither a design file (.json) nor a built-in design ({names})")
    return DesignFile.load(source)


def save_design(path, design, *, limits=None, inertia=None, certified_for=None, certificate=None) -> Path:
    """Write a design file atomically: ``design`` is a geometry, a ``DesignFile`` or a sizing result
    (anything with ``design_file(inertia)``, which carries its certificate). Returns the path."""
    if isinstance(design, DesignFile):
        return design.save(path)
    if hasattr(design, "design_file"):
        return design.design_file(inertia).save(path)
    return DesignFile(
        design, limits, inertia, certified_for, certificate, provenance("rprs.save_design", None, 0)
    ).save(path)


__all__ = ["load_design", "save_design", "DesignFile", "DesignFileError", "FORMAT", "FORMAT_V1", "READS", "provenance"]
