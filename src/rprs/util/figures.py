"""What the results' ``plot`` methods share: their axes, legends without repeats, labels with units.

A result draws its panels (named by keys such as "position_error") on the axes it is
given, on the axes of a figure it drew before (found again by their keys, so that a
second run is drawn over the first, as python-control's plots do), or on new axes in an
empty figure or a new pyplot figure. Nothing here chooses a matplotlib backend: a
script that runs headless selects one (Agg) before it draws.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

TAG = "rprs:"  # the label of an axes a result laid out: TAG + its panel's key
HIDDEN = "_nolegend_"


def new_figure(figsize: tuple[float, float]):
    """A new pyplot figure with constrained layout (shown by ``plt.show()``, closed by ``plt.close``)."""
    import matplotlib.pyplot as plt

    return plt.figure(figsize=figsize, layout="constrained")


def stacked(fig, keys: Sequence[str]) -> dict[str, Any]:
    """One axes per key, in a column."""
    return dict(zip(keys, fig.subplots(len(keys), 1, squeeze=False)[:, 0]))


def in_a_row(fig, keys: Sequence[str]) -> dict[str, Any]:
    """One axes per key, in a row."""
    return dict(zip(keys, fig.subplots(1, len(keys), squeeze=False)[0]))


def panel_axes(
    keys: Sequence[str],
    fig=None,
    ax=None,
    layout: Callable[[Any, Sequence[str]], dict[str, Any]] = stacked,
    figsize: tuple[float, float] = (8.0, 6.0),
) -> tuple[Any, list, bool]:
    """The axes to draw the panels ``keys`` on, one per key: (figure, axes, whether they were laid out here).

    Parameters
    ----------
    keys : the panels' keys, in order
    fig : a figure to draw in: one laid out before for these keys (they are drawn over), or an
        empty one (``layout`` lays them out); default a new pyplot figure of ``figsize`` (in)
    ax : instead of fig, the axes to draw on: one Axes per key, in order (a single Axes for one key)
    layout : ``layout(fig, keys) -> {key: Axes}`` for the new axes
    """
    keys = list(keys)
    if not keys:
        raise ValueError("nothing to draw: no panel was asked for")
    if ax is not None:
        if fig is not None:
            raise ValueError("give fig (a figure to draw in) or ax (the axes to draw on), not both")
        axes = [ax] if hasattr(ax, "plot") else list(getattr(ax, "flat", ax))
        if len(axes) != len(keys):
            raise ValueError(f"ax has {len(axes)} axes for {len(keys)} panels ({', '.join(keys)})")
        return axes[0].figure, axes, False
    if fig is None:
        fig = new_figure(figsize)
    found = {a.get_label()[len(TAG) :]: a for a in fig.axes if a.get_label().startswith(TAG)}
    if all(k in found for k in keys):
        return fig, [found[k] for k in keys], False
    if fig.axes:
        missing = ", ".join(k for k in keys if k not in found)
        raise ValueError(
            f"the figure has no axes for {missing}: give an empty figure, one this method drew with these "
            "panels, or the axes to draw on (ax)"
        )
    made = layout(fig, keys)
    for k, a in made.items():
        a.set_label(TAG + k)
    return fig, [made[k] for k in keys], True


def once(ax, label: str | None) -> str:
    """``label``, or a hidden one if a line or patch of ``ax`` already carries it (a legend names it once)."""
    if not label:
        return HIDDEN
    return HIDDEN if label in ax.get_legend_handles_labels()[1] else label


def legend(ax, **kw) -> None:
    """A legend on ``ax`` when something on it is labelled (again after a second run is drawn)."""
    if ax.get_legend_handles_labels()[1]:
        ax.legend(**({"fontsize": 8} | kw))


def legend_beneath(fig, axes, **kw) -> None:
    """One legend for the figure, beneath its axes and off their data, in place of each axes' own: the
    entries of the first axes (which every panel shares)."""
    import numpy as np

    axes = list(np.ravel(axes)) if not hasattr(axes, "get_legend") else [axes]
    handles, labels = axes[0].get_legend_handles_labels()
    for ax in axes:
        if ax.get_legend() is not None:
            ax.get_legend().remove()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), **({"fontsize": 9} | kw))


def log_floor(ax, after: float) -> None:
    """The bottom of a log axes just under its lines' lowest value from x = ``after`` on: a pose error that
    starts at zero would otherwise stretch the axis decades down (the lines themselves are not changed)."""
    import numpy as np

    lines = [ln for ln in ax.get_lines() if len(ln.get_xdata()) > 2]  # not the marks (axvline: 2 points)
    values = [np.asarray(ln.get_ydata(), float)[np.asarray(ln.get_xdata(), float) >= after] for ln in lines]
    low = np.concatenate(values) if values else np.empty(0)
    low = low[np.isfinite(low) & (low > 0)]
    if low.size:
        ax.set_ylim(bottom=0.7 * low.min())


def with_unit(name: str, unit: str) -> str:
    """An axis label: "name (unit)"; a dimensionless quantity's unit is "1"."""
    return f"{name} ({unit or '1'})"


def column_label(column: str, unit: str | None) -> str:
    """A table column as an axis label: its unit in parentheses, taken off the name's end where the name
    carries it ("kappa_rms_mm" -> "kappa_rms (mm)"); the bare name when the unit is not known."""
    if unit is None:
        return column
    suffix = "_" + unit.replace(" ", "").replace("/", "_")
    name = column[: -len(suffix)] if column.endswith(suffix) and len(column) > len(suffix) else column
    return with_unit(name, unit)


__all__ = [
    "TAG",
    "new_figure",
    "stacked",
    "in_a_row",
    "panel_axes",
    "once",
    "legend",
    "legend_beneath",
    "log_floor",
    "with_unit",
    "column_label",
]
