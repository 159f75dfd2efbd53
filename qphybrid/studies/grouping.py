"""How the rows of a study table become a bounded number of series, whatever the number of points.

A figure draws a quantity against one input ``x`` for each metric and each *condition*: a
combination of the other inputs that vary in the table.  A grid of a few values gives a few
conditions, each one line; a random sample gives as many values as points, so the inputs are
grouped before they become series:

- a numeric input with more than :data:`MAX_LEVELS` distinct values is cut into :data:`BINS`
  quantile bins, and its condition is a range (``"CoM -5 to -1.7 cm off centre"``);
- while the observed conditions outnumber :data:`MAX_CONDITIONS`, the input with the most
  distinct values is pooled (left out of the condition, and named in :attr:`Grouping.pooled`);
- a series whose rows differ in another input (binned or pooled), or repeat an ``x`` value, is
  *aggregated*: :func:`band` gives the median and the 10-90 % quantiles of the quantity per
  ``x`` bin (at most :data:`X_BINS` bins) instead of one line through every point.

So a figure holds at most ``3 metrics x MAX_CONDITIONS`` series, and a table of first limits at
most as many rows, for any number of points.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from qphybrid.studies.loads import PARAMETERS, STUDY_METRICS

SWEEP = "sweep"
#: A numeric input with more distinct values than this is binned.
MAX_LEVELS = 6
#: Quantile bins of a binned input.
BINS = 3
#: The most conditions (combinations of the other inputs) a figure tells apart.
MAX_CONDITIONS = 4
#: The most ``x`` bins of an aggregated series.
X_BINS = 20
#: The quantiles of the band of an aggregated series.
QUANTILES = (0.1, 0.9)
_INPUTS = tuple(PARAMETERS)
_BIN = "_bin_"


class Series(NamedTuple):
    """One metric under one condition: ``extra`` labels the condition, ``rows`` are sorted by ``x``.

    ``aggregated``: the rows are a cloud (other inputs vary within it, or ``x`` repeats), to be
    drawn with :func:`band`.
    """

    metric: str
    extra: str
    rows: pd.DataFrame
    aggregated: bool


class Grouping(NamedTuple):
    """The series of a table, sorted by metric then condition, and the inputs pooled into every series."""

    series: list[Series]
    pooled: list[str]


def varying(df: pd.DataFrame, exclude: Sequence[str]) -> list[str]:
    """Input columns (and the sweep) that take more than one value in ``df``, other than ``exclude``."""
    names = [SWEEP, *_INPUTS]
    return [c for c in names if c in df and c not in exclude and df[c].nunique(dropna=False) > 1]


def fmt(name: str, value: Any) -> str:
    """A short, readable ``name=value`` (plain words for the common study inputs)."""
    if name == SWEEP:
        return f"{value} sweep"
    if name == "asymmetry":
        return "CoM at the grasp centre" if value == 0 else f"CoM {100 * value:g} cm off centre"
    if name in ("left_effort", "right_effort"):
        return f"{name.split('_')[0]} arm at {value:.0%} strength"
    unit = PARAMETERS[name].unit if name in PARAMETERS else ""
    text = f"{value:g}" if isinstance(value, float) else str(value)
    return f"{name}={text}{' ' + unit if unit else ''}"


def fmt_range(name: str, low: float, high: float) -> str:
    """A readable range of input ``name``, ``[low, high]``."""
    if name == "asymmetry":
        return f"CoM {100 * low:.3g} to {100 * high:.3g} cm off centre"
    if name in ("left_effort", "right_effort"):
        return f"{name.split('_')[0]} arm at {low:.0%}-{high:.0%} strength"
    unit = PARAMETERS[name].unit if name in PARAMETERS else ""
    return f"{name} {low:.3g} to {high:.3g}{' ' + unit if unit else ''}"


def order(metric: str) -> int:
    """The position of ``metric`` in :data:`~qphybrid.studies.loads.STUDY_METRICS` (unknown ones last)."""
    return STUDY_METRICS.index(metric) if metric in STUDY_METRICS else len(STUDY_METRICS)


def _binned(df: pd.DataFrame, name: str) -> pd.Series:
    """The bin label of each row's ``name`` (quantile bins, ranges from the values in each bin)."""
    codes = pd.qcut(df[name].rank(method="first"), BINS, labels=False)
    labels = {}
    for code, values in df[name].groupby(codes):
        labels[code] = fmt_range(name, float(values.min()), float(values.max()))
    return codes.map(labels)


def _sort_key(s: Series, keys: dict[str, str]) -> tuple[Any, ...]:
    """Metric order, then each condition input's value (a bin by its lowest value), as text when mixed."""
    first = s.rows.iloc[0]
    values = []
    for name, column in keys.items():
        value = s.rows[name].min() if column != name else first[name]
        values.append((0, value, "") if isinstance(value, int | float | np.number) else (1, 0.0, str(value)))
    return (order(s.metric), *values)


def group(df: pd.DataFrame, x: str) -> Grouping:
    """The series of ``df`` against ``x``: one per metric and condition, at most :data:`MAX_CONDITIONS` conditions."""
    others = varying(df, exclude=(x, "metric"))
    df = df.copy()
    keys: dict[str, str] = {}  # input -> the column holding its condition value
    binned: set[str] = set()
    for name in others:
        numeric = pd.api.types.is_numeric_dtype(df[name])
        if numeric and df[name].nunique() > MAX_LEVELS:
            df[_BIN + name] = _binned(df, name)
            keys[name] = _BIN + name
            binned.add(name)
        else:
            keys[name] = name
    pooled: list[str] = []
    while keys and len(df.groupby(list(keys.values()), dropna=False)) > MAX_CONDITIONS:
        widest = max(keys, key=lambda n: (df[keys[n]].nunique(), n != SWEEP))
        pooled.append(widest)
        del keys[widest]
    # the sweep's name says less than the inputs it fixes: label by those when there are any
    shown = [n for n in keys if n != SWEEP] or list(keys)
    columns = ["metric", *keys.values()]
    out = []
    for key, rows in df.groupby(columns, sort=False, dropna=False):
        values = dict(zip(columns, key if isinstance(key, tuple) else (key,), strict=True))
        extra = ", ".join(values[keys[n]] if n in binned else fmt(n, values[keys[n]]) for n in shown)
        spread = bool(pooled) or any(n in binned for n in keys) or bool(rows[x].duplicated().any())
        out.append(Series(str(values["metric"]), extra, rows.sort_values(x), spread))
    out.sort(key=lambda s: _sort_key(s, keys))
    seen: dict[tuple[str, str], int] = {}
    for i, s in enumerate(out):  # values that print alike (beyond 6 digits) still get their own label
        n = seen[s.metric, s.extra] = seen.get((s.metric, s.extra), 0) + 1
        if n > 1:
            out[i] = s._replace(extra=f"{s.extra} ({n})")
    return Grouping(out, pooled)


def band(rows: pd.DataFrame, x: str, y: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(x, median, low, high)`` of ``y`` per ``x`` bin: each distinct ``x`` if there are at most
    :data:`X_BINS`, else :data:`X_BINS` equal bins (centres); ``low, high`` the :data:`QUANTILES`."""
    xs = rows[x].to_numpy(dtype=float)
    ys = rows[y].to_numpy(dtype=float)
    levels = np.unique(xs)
    if levels.size <= X_BINS:
        centres, index = levels, np.searchsorted(levels, xs)
    else:
        edges = np.linspace(levels[0], levels[-1], X_BINS + 1)
        centres, index = 0.5 * (edges[:-1] + edges[1:]), np.clip(np.searchsorted(edges, xs, "right") - 1, 0, X_BINS - 1)
    stats = np.full((3, centres.size), np.nan)
    for k in range(centres.size):
        values = ys[(index == k) & np.isfinite(ys)]
        if values.size:
            stats[:, k] = np.quantile(values, (0.5, *QUANTILES))
    keep = np.isfinite(stats[0])
    return centres[keep], stats[0, keep], stats[1, keep], stats[2, keep]


__all__ = [
    "BINS",
    "MAX_CONDITIONS",
    "MAX_LEVELS",
    "QUANTILES",
    "SWEEP",
    "X_BINS",
    "Grouping",
    "Series",
    "band",
    "fmt",
    "fmt_range",
    "group",
    "order",
    "varying",
]
