"""Numbers as CSV text, exactly and at numpy's speed: what every table file of the toolkit is written with.

Each double is written so that it reads back (``float``, strtod, ``paths.read_table``) to the
very double written, in 16 significant digits where they are enough and 17 where not,
trailing zeros dropped, as Python's ``repr`` does: ``0.3``, ``-1.25``, ``100``,
``0.0012345678901234567``, and from 1e16 and below 1e-4 with an exponent,
``1.2345678901234567e-5``. (17 digits are always enough when the decimal written is within
half a unit of its last digit of the number; here it is within 0.5 + 1e-14 of one; 16 are
taken only where the gap to the neighbouring doubles, worked out, leaves room.) A NaN is an
empty cell (no value there); zero is ``0.0`` or ``-0.0``; infinities are ``inf`` and ``-inf``.

Python's ``'%.17g' % x`` costs about 0.4 us a number and pandas' ``to_csv`` about 2 us; a
joint log of 120 000 samples has 720 000 of them. Here the digits come from a double-double
product (Dekker's exact product) and lookup tables, over whole arrays. The few numbers
outside [1e-250, 1e250] go through ``repr``.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

_RANGE = (1e-250, 1e250)  # magnitudes done with arrays; 10^k of the tables stays finite and splittable
_SPLIT = 134217729.0  # 2^27 + 1: Veltkamp's splitting of a double into two halves of 26 bits
_K0 = 300  # the tables' index of 10^0 and of exponent 0
_POSITIONAL = range(-4, 16)  # decimal exponents written without one, as repr does
_BODY = 23  # the widest cell but its sign: 0.000 and 17 digits, or d.dddd (17 digits) e-123
_WIDTH = 1 + _BODY
# Where each byte of a cell's text comes from: its 17 digits, then these (an exponent is put after).
_DOT, _NOUGHT, _NOTHING = 17, 18, 19


class _Tables(NamedTuple):
    ten_hi: np.ndarray  # 10^k, k = -300 .. 300, as a double-double: the nearest double
    ten_lo: np.ndarray  # and what it misses
    groups: np.ndarray  # "0000" .. "9999" in ASCII, 4 bytes (one uint32) each
    zeros: np.ndarray  # trailing zeros of each group
    keep: np.ndarray  # for 0 .. 16 digits kept, a mask of 16 bytes (two uint64)
    exponent: np.ndarray  # "", "e1", "e-1", .. "e-300" for exponents -300 .. 300, 5 bytes each
    layout: np.ndarray  # the source of each byte of a cell: one row per exponent of _POSITIONAL, then one


@functools.cache
def _tables() -> _Tables:
    hi, lo = [], []
    for k in range(-_K0, _K0 + 1):  # integer arithmetic, and int / int, are exact or correctly rounded
        num, den = (10**k, 1) if k >= 0 else (1, 10**-k)
        h = num / den
        a, b = h.as_integer_ratio()
        hi.append(h)
        lo.append((num * b - a * den) / (den * b))
    digits = np.arange(10_000)[:, None] // np.array([1000, 100, 10, 1]) % 10  # (10000, 4)
    keep = (np.arange(16)[None, :] < np.arange(17)[:, None]).astype(np.uint8) * 0xFF
    exponent = "".join(f"e{e}".ljust(5, "\0") if e else "\0" * 5 for e in range(-_K0, _K0 + 1))
    layout = []
    for e in _POSITIONAL:  # 123.45 or 0.0012345
        cells = (
            [*range(e + 1), _DOT, *range(e + 1, 17)] if e >= 0 else [_NOUGHT, _DOT, *[_NOUGHT] * (-e - 1), *range(17)]
        )
        layout.append(cells + [_NOTHING] * (_BODY - len(cells)))
    layout.append([0, _DOT, *range(1, 17), *[_NOTHING] * 5])  # 1.2345e-5
    return _Tables(
        np.array(hi),
        np.array(lo),
        (digits + ord("0")).astype(np.uint8).view(np.uint32).ravel(),
        np.cumprod(digits[:, ::-1] == 0, axis=1).sum(axis=1),
        keep.view(np.uint64),
        np.frombuffer(exponent.encode(), dtype=np.uint8).reshape(-1, 5),
        np.array(layout, dtype=np.intp),
    )


def _split(a):
    c = _SPLIT * a
    h = c - (c - a)
    return h, a - h


def _exact_product(a, b):
    """p, e with p + e = a b exactly (Dekker), p = fl(a b)."""
    p = a * b
    ah, al = _split(a)
    bh, bl = _split(b)
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


def _digits(ax) -> tuple[np.ndarray, np.ndarray]:
    """(m, e): ax ~ m 10^(e - 16), m of 17 digits; the decimal reads back as ax. ax > 0, within _RANGE."""
    t = _tables()
    e = np.floor(np.log10(ax)).astype(np.int64)
    for _ in range(3):  # log10 may miss the decade by one next to a power of ten
        k = _K0 + 16 - e
        p, err = _exact_product(ax, t.ten_hi[k])
        # ax 10^(16 - e) = p + r to 1e-14; p >= 1e16 > 2^53 is an integer, r a few units
        r = err + ax * t.ten_lo[k]
        p = p.astype(np.int64)
        m = p + np.rint(r).astype(np.int64)
        up, down = m >= 10**17, m < 10**16
        if not (up.any() or down.any()):
            break
        e = e + up - down
    else:  # pragma: no cover - log10 is within one
        raise AssertionError("the decimal exponent did not settle")
    # 16 digits where the decimal they make stays closer to ax than half the gap to its neighbours
    m16 = (m + 5) // 10 * 10
    miss = (m16 - p).astype(float) - r  # decimal - ax, in units of the 17th digit
    half_gap = 0.5 * np.spacing(ax) * t.ten_hi[k]
    half_gap = np.where((miss < 0) & (np.frexp(ax)[0] == 0.5), 0.5 * half_gap, half_gap)  # below a power of 2
    m = np.where(np.abs(miss) < half_gap * (1 - 1e-9), m16, m)
    carry = m >= 10**17  # 99999999999999999 rounded up
    return np.where(carry, m // 10, m), e + carry


def _cells(x) -> np.ndarray:
    """The text of each number of the 1-d array x: rows of _WIDTH + 1 bytes, zero bytes after the text."""
    out = np.zeros((len(x), _WIDTH + 1), dtype=np.uint8)
    ax = np.abs(x)
    fast = (ax >= _RANGE[0]) & (ax < _RANGE[1])
    every = bool(fast.all())
    if fast.any():
        t = _tables()
        m, e = _digits(ax if every else ax[fast])
        lead, rest = np.divmod(m, 10**16)
        g = [rest // 10**12, rest // 10**8 % 10**4, rest // 10**4 % 10**4, rest % 10**4]
        trailing = t.zeros[g[3]]  # the trailing zeros, group by group from the last
        for j in (2, 1, 0):
            trailing = np.where(trailing == 4 * (3 - j), trailing + t.zeros[g[j]], trailing)
        positional = (e >= _POSITIONAL.start) & (e < _POSITIONAL.stop)
        kept = np.maximum(17 - trailing, np.where(positional, e + 1, 1))  # an integer part keeps its zeros
        source = np.zeros((len(m), _NOTHING + 1), dtype=np.uint8)
        source[:, 0] = lead.astype(np.uint8) + ord("0")
        frac = np.empty((len(m), 4), dtype=np.uint32)
        for j in range(4):
            frac[:, j] = t.groups[g[j]]
        source[:, 1:17] = (frac.view(np.uint64) & t.keep[kept - 1]).view(np.uint8)
        source[:, _DOT] = np.where(kept > np.where(positional, np.maximum(e + 1, 0), 1), ord("."), 0)
        source[:, _NOUGHT] = ord("0")
        shape = np.where(positional, e - _POSITIONAL.start, len(_POSITIONAL))
        cell = out if every else np.zeros((len(m), _WIDTH + 1), dtype=np.uint8)
        cell[:, 0] = np.where(np.signbit(x if every else x[fast]), ord("-"), 0)
        body = cell[:, 1:_WIDTH]
        for c in np.flatnonzero(np.bincount(shape)):  # a table has few exponents: one gather each
            rows = np.flatnonzero(shape == c)
            body[rows] = np.take(source[rows], t.layout[c], axis=1)
            if c == len(_POSITIONAL):
                body[rows, 18:] = t.exponent[e[rows] + _K0]
        if not every:
            out[fast] = cell
    for i in np.flatnonzero(~fast):  # zeros, NaN, infinities and the extremes: few
        v = float(x[i])
        text = "" if v != v else repr(v)
        out[i, : len(text)] = np.frombuffer(text.encode(), dtype=np.uint8)
    return out


def format_rows(data) -> str:
    """CSV lines of a table of numbers (rows, columns), each ending in a newline; no header.

    Every number reads back to the double written (see the module's docstring); a NaN is an
    empty cell.
    """
    data = np.asarray(data, dtype=float)
    if data.ndim != 2:
        raise ValueError(f"a table is two-dimensional (rows, columns); got shape {data.shape}")
    n, k = data.shape
    if data.size == 0:
        return "\n" * n
    text = _cells(data.ravel()).reshape(n, k, _WIDTH + 1)
    text[:, :, _WIDTH] = ord(",")
    text[:, -1, _WIDTH] = ord("\n")
    flat = text.ravel()
    return flat[flat != 0].tobytes().decode("ascii")


__all__ = ["format_rows"]
