"""Timed trajectories from files: a C2 interpolant through timed poses (a ``paths.ReferencePath``).

The file is a CSV (or Parquet, with the ``parquet`` extra) with a header naming ``t`` and the
six pose columns ``X, Y, Z, ALPHA, BETA, GAMMA`` (s, m, deg), in any order and any case, and
optionally the velocities ``dX .. dGAMMA`` (m/s, deg/s) and the accelerations ``ddX .. ddGAMMA``
(m/s^2, deg/s^2). Angles are in degrees in the file and in radians inside.

Between the samples the pose follows a C2 interpolant:

- poses only: a cubic spline of each pose column, clamped (zero velocity at the first and the last
  sample): the robot is at rest at both ends;
- with velocities: a quintic through each sample's pose, velocity and acceleration, so the velocities
  are used as given; the accelerations are the file's if it gives them, else the derivative of a
  cubic spline of the given velocities.

Path time starts at 0 at the first sample. Before it and after the last sample the pose holds with
zero velocity and acceleration.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .params import TS
from .paths import DEG, POSE_COLUMNS, Circle, Polygon, ReferencePath, check_repeats, header_row, read_table, write_table

CONTROL_PERIOD = TS  # s, the controllers' sample period
MIN_SPAN = 2 * CONTROL_PERIOD  # s, the shortest trajectory a closed loop can follow
TIME_COLUMN = "T"
VELOCITY_COLUMNS = tuple("D" + c for c in POSE_COLUMNS)
ACCELERATION_COLUMNS = tuple("DD" + c for c in POSE_COLUMNS)
_ANGLES = slice(3, 6)
# The physical range of a trajectory file's cells (file units); past it a cell is refused, so that no
# arithmetic on it overflows: positions m, angles deg, velocities m/s and deg/s, accelerations m/s^2, deg/s^2.
MAX_TIME = 1e9  # s, |t|
MAX_POSITION = 100.0  # m, |X|, |Y|, |Z|
MAX_ANGLE = 1e4  # deg, |ALPHA|, |BETA|, |GAMMA|
MAX_SPEED = (1e4, 1e6)  # m/s and deg/s, |dX| .. |dGAMMA|
MAX_ACCELERATION = (1e8, 1e10)  # m/s^2 and deg/s^2, |ddX| .. |ddGAMMA|


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A timed path through samples: ``traj(t)`` -> (mu, dmu, ddmu), each (len(t), 6), SI.

    Build it with ``from_samples`` or ``read_trajectory``. ``knots`` are the sample times in path
    time (s, the first is 0); ``mu`` (and ``dmu``, ``ddmu`` where given) the samples, SI.
    """

    knots: np.ndarray
    mu: np.ndarray
    dmu: np.ndarray | None = None
    ddmu: np.ndarray | None = None
    name: str = "trajectory"
    source: dict = field(default_factory=dict)  # where it came from: file, sha256, first time in the file
    _poly: Any = field(init=False, repr=False, compare=False)  # scipy's piecewise polynomial: p(t, nu)

    def __post_init__(self):
        object.__setattr__(self, "_poly", _interpolant(self.knots, self.mu, self.dmu, self.ddmu))

    @staticmethod
    def from_samples(t, mu, dmu=None, ddmu=None, name: str = "trajectory", source: dict | None = None) -> Trajectory:
        """A trajectory through poses ``mu`` (N, 6) at times ``t`` (N,), s and SI (m, rad).

        ``dmu`` (m/s, rad/s) and ``ddmu`` (m/s^2, rad/s^2) are optional; ``ddmu`` needs ``dmu``.
        Raises ValueError naming the sample (1-based) and the column of what is wrong.
        """
        t = np.asarray(t, dtype=float).reshape(-1)
        mu = _samples(mu, len(t), "pose")
        dmu = None if dmu is None else _samples(dmu, len(t), "velocity")
        ddmu = None if ddmu is None else _samples(ddmu, len(t), "acceleration")
        if ddmu is not None and dmu is None:
            raise ValueError("accelerations need velocities too; give dX .. dGAMMA with ddX .. ddGAMMA")
        if len(t) < 2:
            raise ValueError(f"a trajectory needs at least two samples, got {len(t)}")
        bad = np.flatnonzero(~np.isfinite(t))
        if len(bad):
            raise ValueError(f"sample {bad[0] + 1}, column t: {t[bad[0]]} is not finite")
        for what, a in (("pose", mu), ("velocity", dmu), ("acceleration", ddmu)):
            if a is not None and not np.isfinite(a).all():
                i, j = np.argwhere(~np.isfinite(a))[0]
                raise ValueError(f"sample {i + 1}, {what} column {POSE_COLUMNS[j]}: {a[i, j]} is not finite")
        k = _first_not_rising(t)
        if k is not None:
            raise ValueError(
                f"sample {k + 1}, column t: the time must increase strictly; t = {t[k]:g} s after {t[k - 1]:g} s"
            )
        span = float(t[-1] - t[0])
        if span < MIN_SPAN:
            raise ValueError(
                f"column t: the trajectory spans {span * 1e3:g} ms, under two control periods "
                f"({MIN_SPAN * 1e3:g} ms); give samples over a longer time"
            )
        src = {"t0": float(t[0])} | dict(source or {})
        return Trajectory(t - t[0], mu, dmu, ddmu, name, src)

    @property
    def times(self) -> np.ndarray:
        """The sample times, s, in path time (as ``knots``)."""
        return self.knots

    @property
    def duration(self) -> float:
        return float(self.knots[-1])

    @property
    def samples(self) -> int:
        return len(self.knots)

    def __call__(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        tc = np.clip(t, 0.0, self.duration)
        poly = self._poly
        mu, dmu, ddmu = poly(tc), poly(tc, 1), poly(tc, 2)
        outside = (t < 0) | (t > self.duration)
        if np.any(outside):  # held at the end poses, at rest
            dmu[outside] = 0.0
            ddmu[outside] = 0.0
        return mu, dmu, ddmu

    def describe(self) -> dict:
        """What a design file records as "certified for": the file, its SHA-256, duration, samples."""
        d: dict[str, Any] = {"kind": "path", "path": "trajectory", "name": self.name}
        d |= {k: self.source[k] for k in ("file", "sha256") if k in self.source}
        d |= {"duration": self.duration, "samples": self.samples, "interpolant": self.interpolant}
        return d

    @property
    def interpolant(self) -> str:
        if self.dmu is None:
            return "cubic spline, clamped (at rest at both ends)"
        if self.ddmu is None:
            return "quintic through the given velocities (accelerations from a cubic spline of them)"
        return "quintic through the given velocities and accelerations"


def _first_not_rising(t: np.ndarray) -> int | None:
    """The index of the first time that is not after the one before it, or None."""
    bad = np.flatnonzero(np.diff(t) <= 0)
    return int(bad[0]) + 1 if len(bad) else None


def _samples(a, n: int, what: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape != (n, 6):
        raise ValueError(f"{what} samples must have shape ({n}, 6), one row per time; got {a.shape}")
    return a


def _interpolant(t, mu, dmu, ddmu):
    """The C2 interpolant of the samples, called as scipy's piecewise polynomials are: ``p(t, nu)``."""
    from scipy.interpolate import BPoly, CubicSpline

    if dmu is None:
        return CubicSpline(t, mu, axis=0, bc_type="clamped")
    if ddmu is None:
        ddmu = CubicSpline(t, dmu, axis=0)(t, 1)
    # Per knot: position, velocity, acceleration (N, 3, 6): one quintic a piece, C2 at the knots.
    return BPoly.from_derivatives(t, np.stack([mu, dmu, ddmu], axis=1))


# ----------------------------------------------------------------------------- files


def _sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def require_pyarrow(path) -> None:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        raise ValueError(
            f"{path}: Parquet files need pyarrow; install it with  pip install 'rprs[parquet]'  or give a CSV file"
        ) from None


def _header(path) -> list[str]:
    return header_row(path)


def _bound(column: str) -> tuple[float, str]:
    """The largest magnitude a cell of the column may have, and its unit."""
    if column == TIME_COLUMN:
        return MAX_TIME, "s"
    angle = column.lstrip("D") in POSE_COLUMNS[3:]
    if column in POSE_COLUMNS:
        return (MAX_ANGLE, "deg") if angle else (MAX_POSITION, "m")
    if column in VELOCITY_COLUMNS:
        return MAX_SPEED[angle], "deg/s" if angle else "m/s"
    return MAX_ACCELERATION[angle], "deg/s^2" if angle else "m/s^2"


def _check_range(path, col: dict, parquet: bool) -> None:
    """ValueError naming the first row (its line in the file) and column of a cell out of its physical range."""
    first = None
    for c, a in col.items():
        limit, _ = _bound(c)
        bad = np.flatnonzero(~(np.abs(a) <= limit))
        if len(bad) and (first is None or bad[0] < first[0]):
            first = (int(bad[0]), c)
    if first is None:
        return
    k, c = first
    limit, unit = _bound(c)
    row = f"data row {k + 1}" if parquet else f"row {int(_lines(path)[k])}"
    raise ValueError(
        f"{path}: {row}, column {_shown(c)}: {col[c][k]:g} {unit} is outside the physical range "
        f"[-{limit:g}, {limit:g}] {unit} a trajectory file may hold"
    )


def _lines(path) -> np.ndarray:
    """The line (1-based) in the file of each data row, as pandas counts them (blank lines skipped)."""
    with open(path, encoding="utf-8-sig", errors="replace") as f:
        lines = [k + 1 for k, line in enumerate(f) if line.strip(" \t\r\n,")]
    return np.asarray(lines[1:])


def _read_csv(path) -> tuple[np.ndarray, list[str]]:
    cols = (TIME_COLUMN,) + POSE_COLUMNS
    table = read_table(path, cols, optional=VELOCITY_COLUMNS + ACCELERATION_COLUMNS)
    header = _header(path)
    present = [c for c in VELOCITY_COLUMNS + ACCELERATION_COLUMNS if c in header]
    return table, present + list(cols)


def _read_parquet(path) -> tuple[np.ndarray, list[str]]:
    require_pyarrow(path)
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    try:
        table = pq.ParquetFile(path).read()
    except Exception as e:  # pyarrow raises its own error types for a file that is not Parquet
        raise ValueError(f"{path}: not a readable Parquet file ({str(e).splitlines()[0]})") from None
    header = [str(x).strip().upper() for x in table.column_names]
    check_repeats(path, header, "the file has column")
    want = (TIME_COLUMN,) + POSE_COLUMNS
    missing = [c for c in want if c not in header]
    if missing:
        raise ValueError(f"{path}: the file lacks column(s) {', '.join(missing)} (need t,{','.join(POSE_COLUMNS)})")
    present = [c for c in VELOCITY_COLUMNS + ACCELERATION_COLUMNS if c in header]
    cols = present + list(want)
    if table.num_rows == 0:
        raise ValueError(f"{path}: no rows")
    out = np.empty((table.num_rows, len(cols)))
    for j, c in enumerate(cols):
        column = table.column(header.index(c))
        kind = column.type
        if not (pa.types.is_integer(kind) or pa.types.is_floating(kind)):
            raise ValueError(
                f"{path}: column {_shown(c)} holds {kind} entries, not numbers; store it as floats (s, m, deg)"
            )
        if column.null_count:
            k = int(pc.index(pc.is_null(column), True).as_py())
            raise ValueError(f"{path}: data row {k + 1}, column {_shown(c)}: the cell is empty")
        out[:, j] = column.to_numpy().astype(float)
        bad = np.flatnonzero(~np.isfinite(out[:, j]))
        if len(bad):
            raise ValueError(f"{path}: data row {bad[0] + 1}, column {_shown(c)}: {out[bad[0], j]} is not finite")
    return out, cols


def read_trajectory(path) -> Trajectory:
    """The trajectory of a CSV or Parquet file (see the module's docstring for its columns and units).

    Raises ValueError naming the file and what to change: a missing header or column, a repeated
    column, a cell that is not a finite number (its row, i.e. line in the file, and column), time that
    does not increase strictly (its row), fewer than two samples, a span under two control periods,
    velocity or acceleration columns given in part.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: " + ("not a file" if path.exists() else "no such file"))
    parquet = path.suffix.lower() in (".parquet", ".pq")
    table, cols = _read_parquet(path) if parquet else _read_csv(path)
    col = {c: table[:, j] for j, c in enumerate(cols)}
    for group, what in ((VELOCITY_COLUMNS, "velocity"), (ACCELERATION_COLUMNS, "acceleration")):
        given = [c for c in group if c in col]
        if given and len(given) < 6:
            lacking = ", ".join(_shown(c) for c in group if c not in col)
            raise ValueError(f"{path}: {what} columns given in part; add {lacking} or remove the others")
    if ACCELERATION_COLUMNS[0] in col and VELOCITY_COLUMNS[0] not in col:
        raise ValueError(f"{path}: acceleration columns need the velocity columns dX .. dGAMMA too")

    def stack(names):
        if names[0] not in col:
            return None
        a = np.stack([col[c] for c in names], axis=1)
        a[:, _ANGLES] *= DEG
        return a

    _check_range(path, col, parquet)
    t = col[TIME_COLUMN]
    mu, dmu, ddmu = stack(POSE_COLUMNS), stack(VELOCITY_COLUMNS), stack(ACCELERATION_COLUMNS)
    k = _first_not_rising(t)
    if k is not None:  # named here by its line in the file, which only the file knows
        row = f"data row {k + 1}" if parquet else f"row {int(_lines(path)[k])}"
        raise ValueError(
            f"{path}: {row}, column t: the time must increase strictly from row to row; "
            f"t = {t[k]:g} s after {t[k - 1]:g} s"
        )
    source = {"file": path.name, "sha256": _sha256(path)}
    try:
        return Trajectory.from_samples(t, mu, dmu, ddmu, name=path.stem, source=source)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None


def write_trajectory(path, traj_or_t, mu=None, dmu=None, ddmu=None) -> Path:
    """Write a trajectory file (CSV, or Parquet for a ``.parquet`` name), atomically.

    Give a ``Trajectory`` (its samples are written, times as in its source file), or times ``t`` (s)
    with poses ``mu`` (N, 6) SI and optionally ``dmu``, ``ddmu``. Columns and units as
    ``read_trajectory`` reads them: t, X .. GAMMA (m, deg), dX .. (m/s, deg/s), ddX .. (deg/s^2).
    """
    if isinstance(traj_or_t, Trajectory):
        tr = traj_or_t
        t, mu, dmu, ddmu = tr.knots + tr.source.get("t0", 0.0), tr.mu, tr.dmu, tr.ddmu
    else:
        t = traj_or_t
        tr = Trajectory.from_samples(t, mu, dmu, ddmu)  # the same checks as on reading
        t = np.asarray(t, dtype=float).reshape(-1)
        mu, dmu, ddmu = tr.mu, tr.dmu, tr.ddmu
    columns, blocks = ["t"], [np.asarray(t, dtype=float)[:, None]]
    for names, a in (
        (POSE_COLUMNS, mu),
        ([f"d{c}" for c in POSE_COLUMNS], dmu),
        ([f"dd{c}" for c in POSE_COLUMNS], ddmu),
    ):
        if a is None:
            continue
        a = np.array(a, dtype=float)
        a[:, _ANGLES] /= DEG
        columns += list(names)
        blocks.append(a)
    data = np.hstack(blocks)
    path = Path(path)
    if path.suffix.lower() in (".parquet", ".pq"):
        import pandas as pd

        from rprs.util.files import atomic_write

        require_pyarrow(path)
        frame = pd.DataFrame(data, columns=columns)
        return atomic_write(path, lambda tmp: frame.to_parquet(tmp, index=False))
    return write_table(path, columns, data)  # the CSV writer of every table: read back bit for bit


def _shown(column: str) -> str:
    """A column's name as the file spells it: DDALPHA -> ddALPHA, T -> t."""
    stem = column.lstrip("D") if column not in POSE_COLUMNS else column
    return "t" if column == TIME_COLUMN else "d" * (len(column) - len(stem)) + stem


def path_named(
    name: str, omega: float = 0.1, orientation_scale: float = 1.0, duration: float | None = None
) -> ReferencePath:
    """The named path of SPEC section 6, or the trajectory of a file (``trajectory.read_trajectory``).

    omega (rad/s) and the orientation scale shape the circle only; ``duration`` (s) sets the
    circle's or the polygon's. Any name other than circle and polygon is a trajectory file's.
    """
    if name == "circle":
        return Circle(omega, orientation_scale) if duration is None else Circle(omega, orientation_scale, duration)
    if name == "polygon":
        return Polygon() if duration is None else Polygon(duration)
    if name.endswith((".csv", ".parquet", ".pq")) or "/" in name:
        return read_trajectory(name)
    raise ValueError(f"unknown path {name!r}; choose circle or polygon, or give a trajectory file (.csv)")


__all__ = ["path_named", "Trajectory", "read_trajectory", "write_trajectory", "CONTROL_PERIOD", "MIN_SPAN"]
