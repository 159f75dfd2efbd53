"""Study figures and the printed summary stay bounded for any number of points.

The tables here are synthetic (the columns the figures read, with a known utilization law), so a
table of thousands of random points costs nothing to build; the figures are drawn for real.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pandas as pd

from qphybrid.studies.figures import first_limit_payloads, make_figures
from qphybrid.studies.grouping import BINS, MAX_CONDITIONS, X_BINS, band, group
from sim.cli import main


def synthetic(n: int, seed: int = 0, metrics=("pinv", "inertia", "torque")) -> pd.DataFrame:
    """A random study table: utilization grows linearly with the payload, faster for an asymmetric grasp."""
    rng = np.random.default_rng(seed)
    payload = rng.uniform(1.0, 40.0, n)
    asym = rng.uniform(-0.05, 0.05, n)
    right = rng.uniform(0.4, 1.0, n)
    metric = rng.choice(list(metrics), n)
    util = payload / 36.0 * (1.0 + 2.0 * np.abs(asym)) / np.sqrt(right)
    binding = util >= 1.0
    share = 0.5 + asym
    return pd.DataFrame(
        {
            "payload": payload,
            "asymmetry": asym,
            "right_effort": right,
            "left_effort": 1.0,
            "metric": metric,
            "ndof": 6,
            "solver": "quadprog",
            "util_max": np.minimum(util, 1.0),
            "left_util_max": np.minimum(util, 1.0) * 0.9,
            "right_util_max": np.minimum(util, 1.0),
            "left_share": share,
            "right_share": 1.0 - share,
            "n_binding": binding.astype(int),
            "feasible": True,
            "binding": np.where(binding, "right/joint2", ""),
            "internal_inertia_force": 10.0 * np.abs(asym),
            "internal_inertia_moment": np.abs(asym),
            "qdd_max": 0.0,
            "error": "",
        }
    )


def png_size(path: Path) -> tuple[int, int]:
    with open(path, "rb") as f:
        header = f.read(24)
    return struct.unpack(">II", header[16:24])


def test_the_series_are_bounded_whatever_the_number_of_points():
    for n in (60, 5000):
        grouping = group(synthetic(n), "payload")
        # asymmetry and right_effort both vary continuously: binned into BINS each, then one is pooled
        assert len(grouping.series) <= 3 * MAX_CONDITIONS
        assert len({s.extra for s in grouping.series}) == BINS
        assert len(grouping.pooled) == 1
        assert all(s.aggregated for s in grouping.series)
        assert sum(len(s.rows) for s in grouping.series) == n  # every row in exactly one series


def test_a_small_grid_keeps_one_line_per_condition():
    grid = pd.concat(
        [synthetic(1).assign(payload=p, asymmetry=a, metric="pinv") for p in (1.0, 2.0) for a in (0.0, 0.05)]
    )
    grouping = group(grid, "payload")
    assert [s.extra for s in grouping.series] == ["CoM at the grasp centre", "CoM 5 cm off centre"]
    assert not any(s.aggregated for s in grouping.series) and grouping.pooled == []


def test_the_band_is_the_median_and_quantiles_per_bin():
    rows = pd.DataFrame(
        {"x": np.repeat([1.0, 2.0, 3.0], 11), "y": np.tile(np.arange(11.0), 3) + np.repeat([0, 10, 20], 11)}
    )
    x, median, low, high = band(rows, "x", "y")
    np.testing.assert_array_equal(x, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(median, [5.0, 15.0, 25.0])  # 0..10 shifted: median 5, 10 % quantile 1, 90 % 9
    np.testing.assert_allclose(low, [1.0, 11.0, 21.0])
    np.testing.assert_allclose(high, [9.0, 19.0, 29.0])
    many = pd.DataFrame({"x": np.linspace(0.0, 1.0, 1001), "y": np.linspace(0.0, 1.0, 1001)})
    x, median, _, _ = band(many, "x", "y")
    assert x.size == X_BINS
    np.testing.assert_allclose(median, x, atol=1e-3)  # y = x: the median of each bin is its centre


def test_first_limits_of_binned_conditions_are_the_lowest_binding_payload():
    table = synthetic(3000, metrics=("pinv",)).assign(right_effort=1.0)
    limits = first_limit_payloads(table)
    assert len(limits) == BINS and limits["pooled"].all()
    for s in group(table[table["error"] == ""], "payload").series:
        row = limits[limits["condition"] == s.extra].iloc[0]
        lowest = s.rows.loc[s.rows["n_binding"] > 0, "payload"].min()
        assert row["first_limit"] == lowest == row["first_limit_grid"]
    # the bin closest to a symmetric grasp binds last (util = payload / 36 (1 + 2 |e|))
    assert limits["first_limit"].idxmax() == 1


def test_figures_have_the_same_size_for_60_and_5000_points(tmp_path):
    sizes = {}
    for n in (60, 5000):
        figures = make_figures(synthetic(n, seed=n), tmp_path / str(n))
        assert set(figures.written) == {"utilization", "internal_stress", "first_limit", "weakened_arm"}
        sizes[n] = {name: png_size(path) for name, path in figures.written.items()}
    assert sizes[60] == sizes[5000]
    assert max(w * h for w, h in sizes[5000].values()) < 3e6  # pixels


def test_the_printed_summary_has_a_fixed_size(monkeypatch, tmp_path, capsys):
    lines = {}
    for n in (50, 4000):
        monkeypatch.setattr("qphybrid.studies.run", lambda *a, n=n, **k: synthetic(n, seed=1))
        argv = ["study", "loads", "--grid", "payload=1:40,asymmetry=-0.05:0.05", "--samples", str(n), "--seed", "1"]
        assert main([*argv, "--out", str(tmp_path / str(n)), "--no-progress", "--format", "csv"]) == 0
        lines[n] = capsys.readouterr().out.count("\n")
    assert lines[50] == lines[4000] <= 25


def test_a_two_point_table_still_draws_or_says_why(tmp_path):
    figures = make_figures(synthetic(2, seed=3), tmp_path)
    assert set(figures.written) | set(figures.skipped) == {
        "utilization",
        "internal_stress",
        "first_limit",
        "weakened_arm",
    }


def test_conditions_that_print_alike_keep_their_own_bars(tmp_path):
    base = synthetic(400, metrics=("pinv",)).assign(right_effort=1.0)
    table = pd.concat([base.assign(asymmetry=0.05), base.assign(asymmetry=0.05 + 1e-12)])
    limits = first_limit_payloads(table)
    assert list(limits["condition"]) == ["CoM 5 cm off centre", "CoM 5 cm off centre (2)"]
    assert "first_limit" in make_figures(table, tmp_path).written
