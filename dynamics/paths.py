"""Reference paths with analytic velocity and acceleration (SPEC section 6), and pose files.

A path maps times t (s) to (mu_r, dmu_r, ddmu_r), each of shape (len(t), 6), SI. Paths
are tasks too: the sizing certifies designs along them, and the controllers track them.
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

DEG = math.pi / 180
POSE_COLUMNS = ("X", "Y", "Z", "ALPHA", "BETA", "GAMMA")


class ReferencePath(Protocol):
    """What a path offers (Circle, Polygon, Sampled, or any object shaped like them).

    ``path(t)`` gives (mu_r, dmu_r, ddmu_r), each of shape (len(t), 6), SI; ``duration``
    is its length in s; ``describe()`` is what a design file records as "certified for".
    """

    @property
    def duration(self) -> float: ...

    @property
    def name(self) -> str: ...

    def __call__(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...

    def describe(self) -> dict: ...


@dataclass(frozen=True)
class Circle:
    """Eq. 33: a tilted circle with swinging orientation.

    x = 0.05 cos wt, y = 0.05 sin wt, z = 0.15 + 0.05 cos wt; alpha, beta, gamma =
    (22.5, 15, 45) deg x scale x sin wt.
    """

    omega: float = 0.1  # rad/s
    orientation_scale: float = 1.0
    duration: float = 100.0  # s

    name = "circle"

    def __post_init__(self):
        if not (math.isfinite(self.omega) and 0 < self.omega <= 1e3):
            raise ValueError(f"circle: omega must be positive and at most 1000 rad/s, got {self.omega}")
        if not (math.isfinite(self.orientation_scale) and 0 <= self.orientation_scale <= 10):
            raise ValueError(f"circle: orientation scale must be within [0, 10], got {self.orientation_scale}")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"circle: duration must be positive, got {self.duration}")

    def __call__(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        w = self.omega
        c, s = np.cos(w * t), np.sin(w * t)
        amp = np.radians([22.5, 15.0, 45.0]) * self.orientation_scale
        mu = np.stack([0.05 * c, 0.05 * s, 0.15 + 0.05 * c, *(a * s for a in amp)], axis=-1)
        dmu = np.stack([-0.05 * w * s, 0.05 * w * c, -0.05 * w * s, *(a * w * c for a in amp)], axis=-1)
        ddmu = np.stack(
            [-0.05 * w * w * c, -0.05 * w * w * s, -0.05 * w * w * c, *(-a * w * w * s for a in amp)], axis=-1
        )
        return mu, dmu, ddmu

    def describe(self) -> dict:
        return {
            "kind": "path",
            "path": "circle",
            "omega": self.omega,
            "orientation_scale": self.orientation_scale,
            "duration": self.duration,
        }


# Eqs. 34-37 with the 4.8e-4 correction: c(tau) = a2 tau^2 - a3 tau^3 rises by 0.1 m over 25 s.
A2, A3, SEGMENT = 4.8e-4, 1.28e-5, 25.0


def _cubic(tau, side: int = 0):
    """c, c', c'' of the rising cubic, held flat outside [0, 25 s].

    c'' jumps at tau = 0 and 25 s: ``side`` -1 takes its limit from before tau, +1 from after,
    0 the flat value at the ends themselves (c and c' are continuous, so only c'' differs).
    """
    tau = np.asarray(tau, dtype=float)
    if side > 0:
        inside = (tau >= 0) & (tau < SEGMENT)
    elif side < 0:
        inside = (tau > 0) & (tau <= SEGMENT)
    else:
        inside = (tau > 0) & (tau < SEGMENT)
    tau = np.clip(tau, 0.0, SEGMENT)
    c = A2 * tau**2 - A3 * tau**3
    dc = np.where(inside, 2 * A2 * tau - 3 * A3 * tau**2, 0.0)
    ddc = np.where(inside, 2 * A2 - 6 * A3 * tau, 0.0)
    return c, dc, ddc


@dataclass(frozen=True)
class Polygon:
    """Eqs. 34-37: a square in xy with z steps, cubic blends, zero orientation; run 120 s.

    y rises on 0-25 s, x rises on 25-50 s, y falls on 50-75 s, x falls on 75-100 s; z
    rises 0.05 -> 0.15 m on 25-50 s and falls on 75-100 s; then holds.

    The acceleration jumps at the blends' ends, ``knots`` (0, 25, 50, 75 and 100 s, those
    within the duration); ``at(t, side)`` gives its one-sided limits there.
    """

    duration: float = 120.0

    name = "polygon"

    def __post_init__(self):
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"polygon: duration must be positive, got {self.duration}")

    @property
    def knots(self) -> np.ndarray:
        """Times (s) within the duration where the acceleration jumps: every blend's start and end."""
        k = SEGMENT * np.arange(5.0)
        return k[k <= self.duration]

    def __call__(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.at(t)

    def at(self, t, side: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(mu, dmu, ddmu) at times t (s). At a knot the acceleration jumps: side -1 takes its limit
        from before the knot, +1 from after it; 0 (``path(t)``) takes zero there, which neither side
        has (the efforts take both sides: ``effort.TaskSamples.from_path``)."""
        t = np.asarray(t, dtype=float)

        def seg(t0):
            return _cubic(t - t0, side)

        up_y, up_x, down_y, down_x = seg(0.0), seg(25.0), seg(50.0), seg(75.0)
        mu = np.zeros(t.shape + (6,))
        dmu, ddmu = np.zeros_like(mu), np.zeros_like(mu)
        for k in range(3):
            # x = -0.05 + (rise at 25) - (fall at 75); y = -0.05 + (rise at 0) - (fall at 50); z likewise.
            plus, minus, base = {0: (up_x, down_x, -0.05), 1: (up_y, down_y, -0.05), 2: (up_x, down_x, 0.05)}[k]
            mu[..., k] = base + plus[0] - minus[0]
            dmu[..., k] = plus[1] - minus[1]
            ddmu[..., k] = plus[2] - minus[2]
        return mu, dmu, ddmu

    def describe(self) -> dict:
        return {"kind": "path", "path": "polygon", "duration": self.duration}


@dataclass(frozen=True, eq=False)
class Sampled:
    """A path given as samples at a fixed period: mu_r, dmu_r, ddmu_r arrays of shape (N, 6)."""

    mu: np.ndarray
    dmu: np.ndarray
    ddmu: np.ndarray
    Ts: float = 1e-3
    name: str = "sampled"

    @property
    def duration(self) -> float:
        return (len(self.mu) - 1) * self.Ts

    def __call__(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        k = np.clip(np.rint(np.asarray(t) / self.Ts).astype(int), 0, len(self.mu) - 1)
        return self.mu[k], self.dmu[k], self.ddmu[k]

    def describe(self) -> dict:
        return {
            "kind": "path",
            "path": self.name,
            "duration": self.duration,
            "sample_period": self.Ts,
            "samples": len(self.mu),
        }

    @staticmethod
    def constant(mu, duration: float, Ts: float = 1e-3) -> Sampled:
        n = int(round(duration / Ts)) + 1
        m = np.tile(np.asarray(mu, dtype=float), (n, 1))
        return Sampled(m, np.zeros_like(m), np.zeros_like(m), Ts, "constant")


@dataclass(frozen=True)
class Shifted:
    """A path moved up by ``dz`` (m): the same motion, orientation and timing, every pose dz higher.

    SPEC section 10 runs section 6's circle and polygon 0.30 m higher for the 6-UPS, whose
    platform sits above its base rather than level with its sliders. ``describe()`` is the
    path's own with ``shift_z``; its other attributes (``omega``, ``orientation_scale``,
    ``knots``, ...) are the path's.
    """

    path: ReferencePath
    dz: float

    def __post_init__(self):
        if not (isinstance(self.dz, (int, float)) and math.isfinite(self.dz) and abs(self.dz) <= 10.0):
            raise ValueError(f"a path is shifted by a finite height of at most 10 m, got {self.dz!r}")

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def duration(self) -> float:
        return self.path.duration

    def __call__(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        mu, dmu, ddmu = self.path(t)
        return self._up(mu), dmu, ddmu

    def at(self, t, side: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(mu, dmu, ddmu) at t with the one-sided limits of the path's ``at`` (its own call where it has none)."""
        at = getattr(self.path, "at", None)
        mu, dmu, ddmu = self.path(t) if at is None else at(t, side)
        return self._up(mu), dmu, ddmu

    def _up(self, mu):
        mu = np.array(mu, dtype=float)
        mu[..., 2] += self.dz
        return mu

    def __getattr__(self, name):
        if name.startswith("_") or name in ("path", "dz"):
            raise AttributeError(name)
        return getattr(self.path, name)

    def describe(self) -> dict:
        return {**self.path.describe(), "shift_z": float(self.dz)}


def shifted(path: ReferencePath, dz: float) -> ReferencePath:
    """The path moved up by dz (m); the path itself for dz = 0 (so a 3-RPRS task stays as it was)."""
    return path if dz == 0 else Shifted(path, float(dz))


def read_table(path, columns, optional=()) -> np.ndarray:
    """Rows of numbers from a CSV file with a header row: ``optional`` columns present, then ``columns``.

    The one reader of the toolkit's tables (pose files, joint logs). The first row must
    name the columns: in any order, case-insensitive, a UTF-8 byte-order mark allowed;
    columns it does not name are ignored, and none may be named twice. Raises ValueError
    naming the file and what to change: a missing header or column, a repeated column, or
    the row (its line in the file) and column of an entry that is not a finite number.
    """
    import pandas as pd

    want = ",".join(columns) + (f"; optionally {','.join(optional)}" if optional else "")
    text = {"dtype": str, "keep_default_na": False, "encoding": "utf-8-sig", "header": None}
    header = header_row(path)
    if all(_is_number(x) for x in header if x):
        raise ValueError(f"{path}: the first row is not a header; start the file with one naming the columns {want}")
    check_repeats(path, header)
    missing = [x for x in columns if x not in header]
    if missing:
        raise ValueError(f"{path}: the header lacks column(s) {', '.join(missing)} (need {want})")
    cols = [x for x in optional if x in header] + list(columns)
    idx = [header.index(x) for x in cols]
    try:  # the common case at pandas' speed, each number read as Python's float() reads it
        with warnings.catch_warnings():
            warnings.simplefilter("error", pd.errors.ParserWarning)  # rows longer than the header
            data = pd.read_csv(
                path,
                header=0,
                index_col=False,
                dtype=dict.fromkeys(idx, float),
                encoding="utf-8-sig",
                **_exact_floats(pd),
            )
        out = data.iloc[:, idx].to_numpy(dtype=float)
    except (ValueError, pd.errors.ParserWarning):
        out = None
    if out is not None and len(out) and np.isfinite(out).all():
        return out
    return _read_cells(path, cols, idx, text)  # find and name what is wrong, or read what the fast path could not


def header_row(path) -> list[str]:
    """The first row of a CSV file that is not blank, its cells stripped and upper-cased (linear in its length)."""
    import csv

    with open(path, encoding="utf-8-sig", newline="") as f:
        try:
            for row in csv.reader(f):
                if row and (len(row) > 1 or row[0].strip()):
                    return [x.strip().upper() for x in row]
        except csv.Error as e:
            raise ValueError(f"{path}: the header row cannot be read ({e})") from None
    raise ValueError(f"{path}: no rows (the file is empty)")


def check_repeats(path, header, what="the header names column") -> None:
    """ValueError if a (non-empty) name appears more than once in ``header``: one pass, a dict of positions."""
    where: dict[str, list[int]] = {}
    for k, x in enumerate(header):
        if x:
            where.setdefault(x, []).append(k + 1)
    for name, fields in where.items():
        if len(fields) > 1:
            raise ValueError(
                f"{path}: {what} {name} {len(fields)} times (fields {', '.join(map(str, fields))}); keep one"
            )


# A plain CSV number: ASCII digits, an optional sign, point and exponent (what float() reads beyond it,
# such as 1_0 or fullwidth digits, is refused); inf and nan words are refused as not finite.
_PLAIN_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NOT_FINITE = re.compile(r"[+-]?(?:inf|infinity|nan)", re.IGNORECASE)
SHOWN_CHARS = 40  # characters of a bad cell echoed in a message


def shown_cell(cell: str) -> str:
    """A cell's text for a message: quoted, cut to its first SHOWN_CHARS characters if longer."""
    if len(cell) <= SHOWN_CHARS:
        return repr(cell)
    return f"{cell[:SHOWN_CHARS]!r}... ({len(cell):,} characters)"


def _unterminated_quote(path) -> str | None:
    """Where a quote opens that never closes: 'row L, column C' (L its line in the file), or None."""
    header = header_row(path)
    inside, start = False, None
    with open(path, encoding="utf-8-sig", errors="replace", newline="") as f:
        for k, line in enumerate(f, 1):
            field = 0
            for ch in line:
                if ch == '"':
                    inside = not inside
                    if inside:
                        start = (k, field)
                elif ch == "," and not inside:
                    field += 1
    if not inside or start is None:
        return None
    row, at = start
    name = header[at] if at < len(header) and header[at] else f"field {at + 1}"
    return f"row {row}, column {name}"


def _exact_floats(pd) -> dict:
    """read_csv's option for numbers read as Python reads them: pandas 3 does by default (and deprecates it)."""
    return {} if int(pd.__version__.split(".")[0]) >= 3 else {"float_precision": "round_trip"}


def _read_cells(path, cols, idx, text) -> np.ndarray:
    """``read_table``'s careful path: every cell as text, each bad one named by its line in the file."""
    import pandas as pd

    try:
        raw = pd.read_csv(path, skip_blank_lines=False, **text)
    except pd.errors.ParserError as e:
        m = re.search(r"Expected (\d+) fields in line (\d+), saw (\d+)", str(e))
        quote = None if m else _unterminated_quote(path)
        if m:
            why = f"row {m[2]} has {m[3]} fields, the header {m[1]}"
        elif quote:
            why = f"{quote}: a quote opens there and is never closed"
        else:
            why = str(e).splitlines()[-1]
        raise ValueError(f"{path}: {why}") from None
    blank = np.ones(len(raw), dtype=bool)
    for k in raw.columns:
        blank &= (raw[k].str.strip() == "").to_numpy(dtype=bool)
    rows = np.flatnonzero(~blank)[1:]  # line k + 1 of the file; the first is the header
    if len(rows) == 0:
        raise ValueError(f"{path}: a header but no rows")
    cells = raw.to_numpy(dtype=object)[np.ix_(rows, idx)]
    out = np.empty(cells.shape)
    for (i, j), cell in np.ndenumerate(cells):
        cell = str(cell).strip()
        where = f"{path}: row {rows[i] + 1}, column {cols[j]}"
        if not cell:
            raise ValueError(f"{where}: the cell is empty")
        if _NOT_FINITE.fullmatch(cell):
            raise ValueError(f"{where}: {shown_cell(cell)} is not finite")
        if not _PLAIN_NUMBER.fullmatch(cell):
            raise ValueError(f"{where}: {shown_cell(cell)} is not a number")
        out[i, j] = float(cell)
        if not math.isfinite(out[i, j]):
            raise ValueError(f"{where}: {shown_cell(cell)} is not finite")
    return out


def read_poses(path) -> np.ndarray:
    """Poses from a CSV file: X Y Z in m, ALPHA BETA GAMMA in deg, one row per pose (SI on return).

    The header row names the columns, in any order (``read_table``); a column T (s) may
    give each pose's time. Returns (N, 6), or (N, 7) with the times first when the file
    has a T column.
    """
    out = read_table(path, POSE_COLUMNS, optional=("T",))
    out[:, -3:] *= DEG
    if out.shape[1] == 7:
        try:
            check_times(out[:, 0])
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from None
    return out


def check_times(T) -> None:
    """ValueError unless the times T (s) of a pose table rise from each pose to the next."""
    bad = np.flatnonzero(np.diff(np.asarray(T, dtype=float)) <= 0)
    if len(bad):
        k = int(bad[0])
        raise ValueError(
            f"the times T must increase from pose to pose; pose {k + 2} has T = {T[k + 1]:g} s after {T[k]:g} s"
        )


# Rows formatted per call of format_rows by write_table: a few MB of text, whatever the table's length.
ROWS_PER_BLOCK = 10_000


def write_table(path, columns, data) -> Path:
    """Write a CSV file: a header row naming ``columns``, then ``data`` (N, len(columns)), atomically.

    What ``read_table`` reads back bit for bit (``numtext.format_rows``: 16 or 17 digits, NaN as
    an empty cell). The file appears whole or not at all (``rprs.util.files.staged``). Returns the path.
    """
    from concurrent.futures import ThreadPoolExecutor

    from rprs.util.files import staged

    from .numtext import format_rows

    data = np.asarray(data, dtype=float)
    columns = [str(c) for c in columns]
    if data.ndim != 2 or data.shape[1] != len(columns):
        raise ValueError(f"{len(columns)} column names for a table of shape {data.shape}")
    starts = range(0, len(data), ROWS_PER_BLOCK)
    with staged(path) as tmp, open(tmp, "w", encoding="utf-8", newline="\n") as f:
        f.write(",".join(columns) + "\n")
        if len(starts) < 2:
            f.write(format_rows(data))
            return Path(path)
        # numpy formats with the GIL released: two blocks at a time on two threads, written in order
        with ThreadPoolExecutor(2) as pool:
            for k in range(0, len(starts), 2):
                blocks = [data[a : a + ROWS_PER_BLOCK] for a in starts[k : k + 2]]
                for text in pool.map(format_rows, blocks):
                    f.write(text)
    return Path(path)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


__all__ = [
    "ReferencePath",
    "Circle",
    "Polygon",
    "Sampled",
    "Shifted",
    "shifted",
    "read_poses",
    "read_table",
    "write_table",
    "check_times",
    "POSE_COLUMNS",
]
