"""Figures of a load-distribution study table (matplotlib, Agg backend; PNG files).

- :func:`utilization_figure`: the largest ``|tau| / tau_max`` against payload for
  each metric, and the left arm's share of the load;
- :func:`internal_stress_figure`: the internal force and moment (Erhart-Hirche
  definition) that each metric's split causes as the grasp becomes asymmetric;
- :func:`first_limit_figure`: the payload at which each metric first hits a
  torque limit (from :func:`first_limit_payloads`);
- :func:`weakened_arm_figure`: each arm's utilization and the strong arm's share
  against payload when one arm is weaker.

Each takes the table of :func:`qphybrid.studies.run`.  With a ``"sweep"``
column (the standard sweeps run together) each figure uses its own sweep
(``"payload"``, ``"asymmetry"``, ``"weakened"``); otherwise it uses the rows it
can.  Inputs other than the x axis and the metric that vary within those rows
become separate, labelled lines; a random sample's inputs are binned or pooled
first, and its series drawn as medians with quantile bands
(:mod:`qphybrid.studies.grouping`), so every figure has the same size and at
most a dozen series for any number of points.  :func:`make_figures` writes
every figure the table supports and says why it skipped the others.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from formulations.errors import ParameterError
from qphybrid.studies.grouping import QUANTILES, SWEEP, Grouping, Series, band, fmt, group, order
from qphybrid.studies.loads import PARAMETERS

#: One colour per metric, the same in every figure.
COLORS = {"pinv": "#1f77b4", "inertia": "#2ca02c", "torque": "#d95f02"}
LABELS = {
    "pinv": '"pinv" (Moore-Penrose)',
    "inertia": '"inertia" (Erhart-Hirche)',
    "torque": '"torque" (|tau|/tau_max)',
}
DPI = 150


class FigureDataError(ParameterError):
    """The table lacks what a figure needs (e.g. a single payload); the message says what."""


class Figures(NamedTuple):
    """What :func:`make_figures` did: the files written, and why the others were skipped."""

    written: dict[str, Path]
    skipped: dict[str, str]


# --------------------------------------------------------------------------- table helpers


def _rows(table: pd.DataFrame, sweeps: Sequence[str]) -> pd.DataFrame:
    """The rows of the named sweeps if the table has them, else the whole table (failed points dropped)."""
    ok = table if "error" not in table else table[table["error"].fillna("") == ""]  # CSV reads "" back as NaN
    if SWEEP in ok and ok[SWEEP].isin(sweeps).any():
        return ok[ok[SWEEP].isin(sweeps)]
    return ok


def _need(df: pd.DataFrame, column: str, figure: str) -> None:
    if column not in df or df[column].nunique() < 2:
        n = 0 if column not in df else df[column].nunique()
        raise FigureDataError(f"{figure} needs at least 2 values of {column!r}; the table has {n}")


def _label(s: Series) -> str:
    base = LABELS.get(s.metric, s.metric)
    return f"{base}, {s.extra}" if s.extra else base


def _style(ax: Axes) -> None:
    ax.grid(True, alpha=0.3)
    ax.spines[["top", "right"]].set_visible(False)


def _save(fig: Figure, path: str | Path) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI)
    plt.close(fig)
    return out


_DASHES = ("-", "--", ":", "-.")


def _linestyles(series: Sequence[Series]) -> dict[str, str]:
    """A line style per condition (the colour is the metric's)."""
    extras = list(dict.fromkeys(s.extra for s in series))
    return {e: _DASHES[k % len(_DASHES)] for k, e in enumerate(extras)}


def _draw(ax: Axes, s: Series, x: str, y: str, x_scale: float = 1.0, **style: Any) -> Line2D:
    """``y`` against ``x`` (times ``x_scale``): a line through the rows, or for an aggregated series the
    median per ``x`` bin with its 10-90 % band (:func:`qphybrid.studies.grouping.band`)."""
    if not s.aggregated:
        (line,) = ax.plot(x_scale * s.rows[x], s.rows[y], **style)
        return line
    xs, median, low, high = band(s.rows, x, y)
    xs = x_scale * xs
    style.pop("marker", None)
    (line,) = ax.plot(xs, median, **style)
    ax.fill_between(xs, low, high, color=line.get_color(), alpha=0.15, lw=0)
    return line


def _pooled_note(grouping: Grouping) -> str:
    """A caption clause for aggregated series: what the bands span."""
    if not any(s.aggregated for s in grouping.series):
        return ""
    pooled = f", pooled over {', '.join(grouping.pooled)}" if grouping.pooled else ""
    return f"; bands: {100 * QUANTILES[0]:g}-{100 * QUANTILES[1]:g} % of the rows{pooled}, lines: medians"


# --------------------------------------------------------------------------- first limit


def _first_limit(rows: pd.DataFrame, aggregated: bool = False) -> tuple[float, float, str]:
    """(payload on the grid where a limit first binds, the extrapolated crossing of util 1, the binding joints).

    For an ``aggregated`` series (a cloud of rows) both are the lowest payload at which a limit binds
    in any row: the neighbours of a cloud's row are other conditions, not a trend to extend.
    """
    rows = rows.sort_values("payload")
    hit = np.flatnonzero((rows["n_binding"].to_numpy() > 0) | ~rows["feasible"].to_numpy(dtype=bool))
    if hit.size == 0:
        return np.nan, np.nan, ""
    k = int(hit[0])
    p = rows["payload"].to_numpy(dtype=float)
    u = rows["util_max"].to_numpy(dtype=float)
    joints = str(rows["binding"].iloc[k])
    if k == 0 or aggregated:
        return float(p[k]), float(p[k]), joints
    est = float(p[k])
    if k >= 2 and u[k - 1] > u[k - 2]:
        # below the first limit the static torques are affine in the payload: extend that line to util = 1
        slope = (u[k - 1] - u[k - 2]) / (p[k - 1] - p[k - 2])
        est = float(min(p[k], p[k - 1] + (1.0 - u[k - 1]) / slope))
    return float(p[k]), est, joints


def first_limit_payloads(table: pd.DataFrame) -> pd.DataFrame:
    """The payload at which each metric (and condition) first hits a torque limit.

    Columns: ``metric``, ``condition`` (the other varying inputs, or the
    sweep's name), ``first_limit_grid`` (the first payload of the grid where a
    limit binds or the demand is infeasible), ``first_limit`` (kg: the affine
    trend of the largest utilization below it, extended to 1), ``binding`` (the
    joints at that grid point), ``pooled`` (``True`` where the condition is a bin
    or pools other inputs: both payloads are then the lowest one at which a limit
    binds in any of its rows).  NaN where no limit binds in the range.  One row per
    series of :func:`qphybrid.studies.grouping.group`, so at most 3 metrics times
    :data:`~qphybrid.studies.grouping.MAX_CONDITIONS` rows for any table.

    Raises:
        FigureDataError: fewer than 2 payloads.
    """
    df = _rows(table, ("payload", "weakened"))
    _need(df, "payload", "the first-limit payload")
    out = []
    for s in group(df, "payload").series:
        grid, est, joints = _first_limit(s.rows, s.aggregated)
        out.append(
            {
                "metric": s.metric,
                "condition": s.extra,
                "first_limit_grid": grid,
                "first_limit": est,
                "binding": joints,
                "pooled": s.aggregated,
            }
        )
    return pd.DataFrame(out)


# --------------------------------------------------------------------------- figures


def utilization_figure(table: pd.DataFrame, path: str | Path) -> Path:
    """Largest utilization ``|tau| / tau_max`` (over both arms) against payload per metric, and the left arm's share.

    Raises:
        FigureDataError: fewer than 2 payloads.
    """
    df = _rows(table, ("payload",))
    _need(df, "payload", "the utilization figure")
    grouping = group(df, "payload")
    series = grouping.series
    ls = _linestyles(series)
    fig, (ax_u, ax_s) = plt.subplots(1, 2, figsize=(11.5, 4.6), constrained_layout=True)
    marked = 0
    for s in series:
        style: dict[str, Any] = {"lw": 1.8, "color": COLORS.get(s.metric), "ls": ls[s.extra], "label": _label(s)}
        line = _draw(ax_u, s, "payload", "util_max", **style)
        _draw(ax_s, s, "payload", "left_share", **style)
        _, est, _ = _first_limit(s.rows, s.aggregated)
        if np.isfinite(est):
            ax_u.plot([est], [1.0], "o", ms=7, mfc="white", mec=line.get_color(), mew=2, zorder=5)
            ax_u.annotate(
                f"{est:.1f} kg",
                (est, 1.0),
                xytext=(0, 6 + 11 * marked),
                textcoords="offset points",
                ha="center",
                va="bottom",
                fontsize=8,
                color=line.get_color(),
            )
            marked += 1
    ax_u.axhline(1.0, color="0.3", ls="--", lw=1)
    ax_u.text(ax_u.get_xlim()[0], 1.01, " torque limit", va="bottom", fontsize=8, color="0.3")
    ax_u.set(
        xlabel="payload (kg)",
        ylabel=r"largest utilization $|\tau_j| / \tau_{j,\max}$ (both arms)",
        title="(a) utilization (open circle: first torque limit)",
    )
    ax_u.set_ylim(bottom=0.0, top=max(1.25, float(np.nanmax(df["util_max"])) * 1.1))
    ax_s.axhline(0.5, color="0.3", ls=":", lw=1)
    lo, hi = min(0.5, float(np.nanmin(df["left_share"]))), max(0.5, float(np.nanmax(df["left_share"])))
    ax_s.set_ylim(lo - 0.08 * (hi - lo + 1e-3), hi + 0.08 * (hi - lo + 1e-3))
    ax_s.set(xlabel="payload (kg)", ylabel="left arm's share of the load force", title="(b) load share of the left arm")
    for ax in (ax_u, ax_s):
        _style(ax)
    ax_u.legend(fontsize=8, loc="lower right")
    fig.suptitle(
        f"Static hold against payload: {_context(df, ('payload', 'metric'))}{_pooled_note(grouping)}", fontsize=11
    )
    return _save(fig, path)


def internal_stress_figure(table: pd.DataFrame, path: str | Path) -> Path:
    """Internal force and moment (Erhart-Hirche definition) of each metric's split against the grasp asymmetry.

    Raises:
        FigureDataError: fewer than 2 asymmetries.
    """
    df = _rows(table, ("asymmetry",))
    _need(df, "asymmetry", "the internal-stress figure")
    grouping = group(df, "asymmetry")
    series = grouping.series
    ls = _linestyles(series)
    fig, axes = plt.subplots(1, 3, figsize=(14.5, 4.4), constrained_layout=True)
    ax_f, ax_m, ax_s = axes
    for s in series:
        style = {
            "color": COLORS.get(s.metric),
            "ls": ls[s.extra],
            "lw": 1.8,
            "label": _label(s),
            "marker": ".",
            "ms": 5,
        }
        for ax, y in ((ax_f, "internal_inertia_force"), (ax_m, "internal_inertia_moment"), (ax_s, "left_share")):
            _draw(ax, s, "asymmetry", y, x_scale=100.0, **style)
    ax_f.set(ylabel="internal force (N)", title="(a) internal force, Erhart-Hirche definition")
    ax_m.set(ylabel="internal moment (N m)", title="(b) internal moment, Erhart-Hirche definition")
    ax_s.axhline(0.5, color="0.3", ls=":", lw=1)
    ax_s.set(ylabel="left arm's share of the load force", title="(c) load share of the left arm")
    for ax in axes:
        ax.set_xlabel("CoM offset from the grasp centre, towards the left arm (cm)")
        _style(ax)
    handles, labels = ax_f.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 4), fontsize=8.5, frameon=False)
    fig.suptitle(
        f"Internal stress as the grasp becomes asymmetric: {_context(df, ('asymmetry', 'metric'))}"
        f"{_pooled_note(grouping)}",
        fontsize=11,
    )
    return _save(fig, path)


def first_limit_figure(table: pd.DataFrame, path: str | Path) -> Path:
    """Bars: the payload at which each metric first hits a torque limit, per condition.

    Raises:
        FigureDataError: fewer than 2 payloads, or no limit binds anywhere.
    """
    limits = first_limit_payloads(table)
    if not np.isfinite(limits["first_limit"]).any():
        raise FigureDataError("the first-limit figure needs a payload range in which some limit binds; none does")
    conditions = list(dict.fromkeys(limits["condition"]))
    metrics = sorted(dict.fromkeys(limits["metric"]), key=order)
    fig, ax = plt.subplots(figsize=(max(6.5, 2.3 * len(conditions) + 3), 4.6), constrained_layout=True)
    width = 0.8 / len(metrics)
    x = np.arange(len(conditions))
    top = float(np.nanmax(limits["first_limit"]))
    for k, m in enumerate(metrics):
        sub = limits[limits["metric"] == m].set_index("condition").reindex(conditions)
        vals = sub["first_limit"].to_numpy(dtype=float)
        pos = x + (k - (len(metrics) - 1) / 2) * width
        ax.bar(pos, np.nan_to_num(vals), width * 0.92, color=COLORS.get(m), label=LABELS.get(m, m))
        for xi, v, j in zip(pos, vals, sub["binding"].fillna(""), strict=True):
            text = "none in range" if not np.isfinite(v) else f"{v:.1f} kg\n{_short(j)}"
            ax.text(xi, (v if np.isfinite(v) else 0.0) + 0.01 * top, text, ha="center", va="bottom", fontsize=7.5)
    ax.set_xticks(x, [textwrap.fill(c or "all rows", 28) for c in conditions])
    ax.set_ylim(0, top * 1.22)
    context = _context(_rows(table, ("payload", "weakened")), ("payload", "metric", "asymmetry", "right_effort"))
    ax.set_ylabel("payload at the first torque limit (kg)")
    ax.set_title(f"Payload at which each metric first hits a torque limit\n({context})", fontsize=11)
    _style(ax)
    ax.grid(False, axis="x")
    ax.legend(fontsize=8, loc="upper left", ncols=len(metrics))
    return _save(fig, path)


def _short(joints: str) -> str:
    """``"left/joint2;right/joint2"`` -> ``"left j2, right j2"`` (first two)."""
    parts = [j.replace("/joint", " j") for j in joints.split(";") if j]
    return ", ".join(parts[:2]) + (" ..." if len(parts) > 2 else "")


def weakened_arm_figure(table: pd.DataFrame, path: str | Path, metrics: Sequence[str] = ("pinv", "torque")) -> Path:
    """Each arm's utilization and the strong arm's share against payload when the arms' strengths differ.

    ``metrics``: the metrics to draw (default ``"pinv"`` and ``"torque"``; with a
    symmetric grasp ``"inertia"`` splits like ``"pinv"`` until a limit binds).

    Raises:
        FigureDataError: no rows with unequal arms, or fewer than 2 payloads.
    """
    df = _rows(table, ("weakened",))
    if SWEEP not in df or "weakened" not in set(df[SWEEP]):
        df = df[df["left_effort"] != df["right_effort"]]
    df = df[df["metric"].isin(metrics)]
    if df.empty:
        raise FigureDataError(
            f"the weakened-arm figure needs rows of metrics {list(metrics)} where left_effort != right_effort"
        )
    _need(df, "payload", "the weakened-arm figure")
    grouping = group(df, "payload")
    series = grouping.series
    fig, (ax_u, ax_s) = plt.subplots(1, 2, figsize=(12, 5.0), constrained_layout=True)
    arms_label: dict[str, str] = {}
    for s in series:
        r = s.rows
        eff = {a: float(r[f"{a}_effort"].median()) for a in ("left", "right")}
        weak = "right" if eff["right"] < eff["left"] else "left"
        strong = "left" if weak == "right" else "right"
        arms_label = {
            "strong": f"strong arm ({strong}, {eff[strong]:.0%})",
            "weak": f"weak arm ({weak}, {eff[weak]:.0%})",
        }
        color = COLORS.get(s.metric)
        _draw(ax_u, s, "payload", f"{strong}_util_max", color=color, lw=2.0)
        _draw(ax_u, s, "payload", f"{weak}_util_max", color=color, lw=2.0, ls="--")
        _draw(ax_s, s, "payload", f"{strong}_share", color=color, lw=2.0)
        _, est, joints = _first_limit(r, s.aggregated)
        if np.isfinite(est):
            first = joints.split("/")[0] if joints else weak
            ax_u.plot([est], [1.0], "o", ms=7, mfc="white", mec=color, mew=2, zorder=5)
            ax_u.annotate(
                f"{est:.1f} kg: {first} ({'weak' if first == weak else 'strong'}) arm",
                (est, 1.0),
                xytext=(-6, 8 + 13 * order(s.metric)),
                textcoords="offset points",
                ha="right",
                fontsize=8.5,
                color=color,
            )
            ax_s.axvline(est, color=color, lw=0.9, ls=":")
    ax_u.axhline(1.0, color="0.3", ls="--", lw=1)
    ax_u.set(
        xlabel="payload (kg)",
        ylabel=r"largest utilization $|\tau_j| / \tau_{j,\max}$ of the arm",
        title="(a) utilization of each arm (open circle: first torque limit)",
    )
    ax_u.set_ylim(0.0, max(1.3, float(np.nanmax(df[["left_util_max", "right_util_max"]].to_numpy())) * 1.1))
    ax_s.axhline(0.5, color="0.3", ls=":", lw=1)
    ax_s.text(ax_s.get_xlim()[1], 0.5, "even split ", ha="right", va="bottom", fontsize=8, color="0.3")
    ax_s.set(
        xlabel="payload (kg)",
        ylabel="strong arm's share of the load force",
        title="(b) load share of the strong arm (dotted: first limit)",
    )
    for ax in (ax_u, ax_s):
        _style(ax)
    handles = [Line2D([], [], color=COLORS.get(s.metric), lw=2.0, label=_label(s)) for s in series]
    handles += [
        Line2D([], [], color="0.2", lw=2.0, label=arms_label.get("strong", "strong arm")),
        Line2D([], [], color="0.2", lw=2.0, ls="--", label=arms_label.get("weak", "weak arm")),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=8.5, frameon=False)
    fig.suptitle(f"One arm weakened: {_context(df, ('payload', 'metric'))}{_pooled_note(grouping)}", fontsize=11)
    return _save(fig, path)


def _context(df: pd.DataFrame, exclude: Sequence[str]) -> str:
    """The inputs that are constant in ``df`` and differ from their defaults, as a short caption."""
    parts = []
    for name in ("ndof", "asymmetry", "payload", "left_effort", "right_effort", "length_unit", "solver"):
        if name in exclude or name not in df or df[name].nunique() != 1:
            continue
        value = df[name].iloc[0]
        if name == "ndof":
            parts.append(f"two {value}-DoF arms")
        elif value != PARAMETERS[name].default or name in ("solver",):
            parts.append(fmt(name, value))
    return ", ".join(parts) or "two arms holding a box"


FIGURES = {
    "utilization": utilization_figure,
    "internal_stress": internal_stress_figure,
    "first_limit": first_limit_figure,
    "weakened_arm": weakened_arm_figure,
}


def make_figures(table: pd.DataFrame, out_dir: str | Path) -> Figures:
    """Write every figure the table supports as ``<out_dir>/<name>.png``; say why the others were skipped."""
    out = Path(out_dir)
    written: dict[str, Path] = {}
    skipped: dict[str, str] = {}
    for name, make in FIGURES.items():
        try:
            written[name] = make(table, out / f"{name}.png")
        except FigureDataError as exc:
            skipped[name] = str(exc)
    return Figures(written, skipped)


__all__ = [
    "FIGURES",
    "FigureDataError",
    "Figures",
    "first_limit_figure",
    "first_limit_payloads",
    "internal_stress_figure",
    "make_figures",
    "utilization_figure",
    "weakened_arm_figure",
]
