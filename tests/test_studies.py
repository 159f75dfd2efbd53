"""Load-distribution studies: closed forms, the weakened arm, executor determinism, the CLI and bad input.

References: ``formulations.grasp.distribute`` (the closed forms of each metric, in SI) on the grasp
offsets of the study scene, written down independently here from its geometry.
"""

from __future__ import annotations

import pickle

import numpy as np
import pandas as pd
import pytest

from formulations.errors import ParameterError, UnknownNameError
from formulations.grasp import distribute, grasp_matrix, virtual_inertia
from qphybrid.errors import SolverNotFound
from qphybrid.studies import (
    GridSyntaxError,
    SceneSpec,
    Study,
    Uniform,
    build_scene,
    grid_study,
    load_point,
    load_study,
    parse_grid,
    run,
)
from qphybrid.studies.figures import first_limit_payloads, make_figures
from qphybrid.studies.loads import resolve
from qphybrid.studies.scene import closed_posture
from sim.cli import main

G = 9.81
WRENCH = ("fx", "fy", "fz", "mx", "my", "mz")


def stacked(row) -> np.ndarray:
    return np.array([row[f"{arm}_{c}"] for arm in ("left", "right") for c in WRENCH])


def offsets(half_width: float, asymmetry: float) -> np.ndarray:
    """CoM -> grasp offsets of the scene with yaw = tilt = 0 (grasp line along world y)."""
    return np.array([[0.0, half_width - asymmetry, 0.0], [0.0, -half_width - asymmetry, 0.0]])


def serial(study) -> pd.DataFrame:
    return run(study, executor="serial", progress=False)


# --------------------------------------------------------------------------- closed forms


def test_symmetric_grasp_gives_equal_shares():
    table = serial(
        {
            "redundant": Study({"ndof": [6, 7], "metric": ["pinv", "inertia"]}, fixed={"payload": 5.0}),
            "torque": Study({"metric": ["torque"]}, fixed={"payload": 5.0, "ndof": 6, "solver": "quadprog"}),
        }
    )
    assert (table["error"] == "").all() and table["feasible"].all() and (table["n_binding"] == 0).all()
    for row in table.itertuples():
        exact = row.metric != "torque"  # the torque metric's optimum is found to the QP's tolerance
        tol = 1e-9 if exact else 1e-6
        assert row.left_share == pytest.approx(0.5, abs=tol), row
        assert row.left_fz == pytest.approx(row.right_fz, abs=1e3 * tol)
        assert row.left_util_max == pytest.approx(row.right_util_max, abs=tol)  # mirror-image arms
        if exact:
            np.testing.assert_allclose(stacked(table.loc[row.Index]), [0, 0, 5 * G / 2, 0, 0, 0] * 2, atol=1e-7)
            assert row.internal_inertia < 1e-7 and row.internal_pinv < 1e-7


@pytest.mark.parametrize("asymmetry", [-0.08, 0.05])
def test_rows_equal_the_closed_form_of_each_metric(asymmetry):
    table = serial(Study({"metric": ["pinv", "inertia"]}, fixed={"payload": 8.0, "asymmetry": asymmetry, "ndof": 6}))
    r = offsets(0.15, asymmetry)
    Q, F_o = grasp_matrix(r), np.array([0, 0, 8.0 * G, 0, 0, 0])
    for k, metric in enumerate(["pinv", "inertia"]):
        ref = distribute(F_o, Q, metric, M=virtual_inertia(r, 1.0))
        np.testing.assert_allclose(stacked(table.iloc[k]), ref, atol=1e-7)
    # "inertia" gives the arm nearer the CoM the larger share; "pinv" barely moves from an even split
    assert np.sign(table.iloc[1]["left_share"] - 0.5) == np.sign(asymmetry)
    assert abs(table.iloc[0]["left_share"] - 0.5) < abs(table.iloc[1]["left_share"] - 0.5)


def test_inertia_has_zero_internal_stress_and_pinv_does_not():
    table = serial(load_study("asymmetry", n=5))  # -10, -5, 0, 5, 10 cm at 10 kg
    assert (table["error"] == "").all() and (table["n_binding"] == 0).all()
    inertia, pinv = table[table.metric == "inertia"], table[table.metric == "pinv"]
    assert inertia["internal_inertia"].max() < 1e-6  # Erhart-Hirche: stress-free whatever the asymmetry
    assert pinv["internal_pinv"].max() < 1e-6  # each metric's own split is free of its own internal force
    stress = pinv.set_index("asymmetry")["internal_inertia_force"]
    assert stress[0.0] < 1e-6
    assert 15.0 < stress[0.1] == pytest.approx(stress[-0.1], rel=1e-6)  # N, symmetric in the offset
    assert stress[0.05] < stress[0.1]


def test_pinv_changes_with_the_length_unit_while_inertia_does_not():
    table = serial(load_study("units"))  # m, cm, mm x metrics at 10 kg, CoM 5 cm off centre
    assert (table["error"] == "").all()
    by = {(row.metric, row.length_unit): stacked(table.loc[row.Index]) for row in table.itertuples()}
    for unit in ("cm", "mm"):
        np.testing.assert_allclose(by["inertia", unit], by["inertia", "m"], atol=1e-6)
        assert np.abs(by["pinv", unit] - by["pinv", "m"]).max() > 10.0  # N: a different split
        # pinv in a unit s per metre minimizes |f|^2 + s^2 |m|^2 in SI: a "weighted" metric
        s = {"cm": 100.0, "mm": 1000.0}[unit]
        W = np.diag([1, 1, 1, s * s, s * s, s * s] * 2)
        ref = distribute([0, 0, 10 * G, 0, 0, 0], grasp_matrix(offsets(0.15, 0.05)), "weighted", W=W)
        np.testing.assert_allclose(by["pinv", unit], ref, atol=1e-5)
    row_m = table[(table.metric == "inertia") & (table.length_unit == "m")].iloc[0]
    row_mm = table[(table.metric == "inertia") & (table.length_unit == "mm")].iloc[0]
    assert row_mm["left_util_max"] == pytest.approx(row_m["left_util_max"], rel=1e-9)


# --------------------------------------------------------------------------- the weakened arm


def test_weakened_arm_torque_shifts_load_before_saturating_pinv_saturates_the_weak_arm():
    table = serial(load_study("weakened", n=14))  # 1, 4, ..., 40 kg; right arm at half strength; 6-DoF
    assert (table["error"] == "").all()
    pinv = table[table.metric == "pinv"].set_index("payload")
    torque = table[table.metric == "torque"].set_index("payload")
    first_pinv = pinv.index[pinv["n_binding"] > 0][0]
    first_torque = torque.index[torque["n_binding"] > 0][0]
    # pinv: an even split until the weak arm saturates; its first limit is the weak arm's, the strong arm has margin
    before = pinv.loc[: first_pinv - 1e-9]
    np.testing.assert_allclose(before["left_share"], 0.5, atol=1e-9)
    assert pinv.loc[first_pinv, "binding"].startswith("right/") and not pinv.loc[first_pinv, "left_binding"]
    assert pinv.loc[first_pinv, "left_util_max"] < 0.6
    # torque: the strong arm carries more from the first kilogram on, and neither arm is at a limit
    calm = torque.loc[: first_torque - 1e-9]
    assert len(calm) >= 8 and (calm["left_share"] > 0.6).all() and (calm["n_binding"] == 0).all()
    assert (calm[["left_util_max", "right_util_max"]] < 1.0 - 1e-6).all(axis=None)
    assert (torque.loc[before.index, "right_util_max"] < before["right_util_max"] - 0.05).all()
    assert first_torque > first_pinv + 5.0
    limits = first_limit_payloads(table).set_index("metric")
    assert limits.loc["pinv", "first_limit"] == pytest.approx(17.8, abs=0.1)  # kg: affine trend to util 1
    assert limits.loc["torque", "first_limit"] == pytest.approx(29.4, abs=0.1)
    assert limits.loc["pinv", "first_limit"] <= first_pinv


# --------------------------------------------------------------------------- the kernel and the scene


def test_kernel_rows_are_flat_and_the_scene_is_built_once_per_geometry():
    assert pickle.loads(pickle.dumps(load_point)) is load_point
    build_scene.cache_clear()
    posture_hits = closed_posture.cache_info().hits
    rows = [load_point({"payload": m, "ndof": 6}) for m in (3.0, 4.0, 3.0)]
    assert build_scene.cache_info().hits == 1 and build_scene.cache_info().misses == 2
    assert closed_posture.cache_info().hits >= posture_hits + 1  # the payload does not move the arms
    row = rows[0]
    assert row["error"] == "" and row["feasible"] and row["binding"] == ""
    assert all(isinstance(v, int | float | str | bool) for v in row.values())
    assert {"left_fz", "right_mz", "left_tau6", "right_util6", "left_util_max", "solve_time", "qdd_max"} <= set(row)
    assert row["left_util_max"] == pytest.approx(max(row[f"left_util{k}"] for k in range(1, 7)))
    assert row["left_fz"] + row["right_fz"] == pytest.approx(3.0 * G, rel=1e-9)
    assert row["payload"] == 3.0 and row["metric"] == "pinv" and row["length_unit"] == "m"  # defaults filled in
    spec = SceneSpec(ndof=6, payload=3.0)
    assert build_scene(spec) is build_scene(SceneSpec(ndof=6.0, payload=3))  # same key after conversion


@pytest.mark.parametrize("ndof", [6, 7])
def test_pose_and_acceleration_parameters(ndof):
    pose = {"x": 0.5, "z": 0.45, "yaw": 0.2, "tilt": 0.15, "ndof": ndof, "payload": 4.0}
    scene = build_scene(SceneSpec(**pose))
    # yaw turns the grasp line in the horizontal plane; tilt turns the box (and the tools) about it
    np.testing.assert_allclose(scene.offsets[0], 0.15 * np.array([-np.sin(0.2), np.cos(0.2), 0.0]), atol=1e-9)
    np.testing.assert_allclose(scene.offsets[1], -scene.offsets[0], atol=1e-9)
    level = build_scene(SceneSpec(**{**pose, "tilt": 0.0}))
    assert np.abs(scene.q[: 2 * ndof] - level.q[: 2 * ndof]).max() > 0.05
    row = load_point({**pose, "metric": "pinv"})
    assert row["error"] == "" and row["left_share"] == pytest.approx(0.5, abs=1e-9)
    np.testing.assert_allclose(stacked(row)[[3, 4, 5, 9, 10, 11]], 0.0, atol=1e-7)  # r_1 = -r_2: no moments
    up = load_point({**pose, "az": 2.0, "ax": 0.5})  # the object accelerates up and forward
    assert up["left_fz"] + up["right_fz"] == pytest.approx(4.0 * (G + 2.0), rel=1e-8)
    assert up["left_fx"] + up["right_fx"] == pytest.approx(4.0 * 0.5, rel=1e-8)
    spin = [load_point({**pose, "alpha_z": 3.0, "inertia_scale": k}) for k in (1.0, 2.0)]
    assert abs(spin[1]["left_fx"] - spin[0]["left_fx"]) > 1e-3  # the object's inertia matters when it turns


def test_an_unreachable_point_is_a_row_with_its_error():
    row = load_point({"x": 2.5, "ndof": 6})
    assert row["error"].startswith("ClosureError") and np.isnan(row["left_fz"]) and not row["feasible"]


# --------------------------------------------------------------------------- executors


def test_local_and_dask_rows_are_equal_for_a_seed():
    study = Study(
        {"payload": Uniform(1.0, 30.0), "asymmetry": Uniform(-0.06, 0.06), "metric": ["pinv", "inertia", "torque"]},
        fixed={"ndof": 6, "solver": "quadprog", "right_effort": 0.6},
        kind="random",
        samples=24,
        seed=3,
    )
    local = run(study, executor="local", workers=2, progress=False, chunk_size=5)
    dask = run(study, executor="dask", workers=2, progress=False, chunk_size=7)
    plain = pd.DataFrame([load_point(p) for p in study.points()])
    assert len(local) == 24 and (local["error"] == "").all()
    cols = [c for c in local.columns if c != "solve_time"]
    pd.testing.assert_frame_equal(local[cols], dask[cols], check_exact=True)
    pd.testing.assert_frame_equal(local[cols], plain[cols], check_exact=True)
    assert list(local["payload"]) == [p["payload"] for p in study.points()]  # point order


# --------------------------------------------------------------------------- the CLI


def test_cli_writes_the_table_and_the_figures(tmp_path, capsys):
    out = tmp_path / "grid"
    argv = ["study", "loads", "--grid", "payload=2:30:4,metric=pinv,torque", "--grid", "right_effort=0.5,ndof=6"]
    argv += ["--grid", "solver=quadprog", "--executor", "serial", "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    table = pd.read_parquet(out / "loads.parquet")
    assert len(table) == 8 and set(table["metric"]) == {"pinv", "torque"} and (table["right_effort"] == 0.5).all()
    for name in ("utilization", "first_limit", "weakened_arm"):
        assert (out / f"{name}.png").stat().st_size > 10_000, name
    assert "figure internal_stress: skipped" in text and "first torque limit" in text
    csv = tmp_path / "sweep"
    assert main(["study", "loads", "--sweep", "asymmetry", "--format", "csv", "--out", str(csv), "--no-progress"]) == 0
    table = pd.read_csv(csv / "loads.csv")
    assert len(table) == 63 and (csv / "internal_stress.png").exists() and "sweep" in table


def test_figures_report_what_they_cannot_draw(tmp_path):
    table = serial(Study({"metric": ["pinv"]}, fixed={"ndof": 6}))
    figures = make_figures(table, tmp_path)
    assert figures.written == {} and set(figures.skipped) == {
        "utilization",
        "internal_stress",
        "first_limit",
        "weakened_arm",
    }
    assert "at least 2 values of 'payload'" in figures.skipped["utilization"]


# --------------------------------------------------------------------------- bad input


def test_grid_text_is_read():
    grid = parse_grid(["payload=1:10:4,metric=pinv,inertia", "ndof=6,7, asymmetry=0.05"])
    assert grid == {
        "payload": [1.0, 4.0, 7.0, 10.0],
        "metric": ["pinv", "inertia"],
        "ndof": [6, 7],
        "asymmetry": [0.05],
    }
    study = grid_study("payload=1:10,metric=pinv", samples=5, seed=2)
    assert study.kind == "random" and study.parameters["payload"] == Uniform(1.0, 10.0)


@pytest.mark.parametrize(
    ("spec", "token", "why"),
    [
        ("payload=1:x:3", "payload=1:x:3", "'x' is not a number"),
        ("payload=1:10", "payload=1:10", "add a count"),
        ("payload=1:10:0", "payload=1:10:0", "positive integer"),
        ("payload=1,,2", "", "empty value"),
        ("3,payload=2", "3", "a value before any 'name='"),
        ("=3", "=3", "no parameter name"),
        ("payload=", "payload=", "no value for 'payload'"),
        ("metric=pinv:inertia", "metric=pinv:inertia", "takes words"),
        ("ndof=6.5", "ndof=6.5", "takes integers"),
        ("payload=1,payload=2", "payload=2", "given twice"),
    ],
)
def test_bad_grid_text_names_the_token(spec, token, why):
    with pytest.raises(GridSyntaxError, match=why) as exc:
        grid_study(spec)
    assert exc.value.token == token
    assert f"bad grid token {token!r}" in str(exc.value)


def test_bad_points_and_options_raise_typed_errors():
    with pytest.raises(UnknownNameError, match=r"unknown load-study parameter 'paylod'.*'payload'"):
        parse_grid("paylod=1")
    with pytest.raises(UnknownNameError, match="unknown study metric 'weighted'"):
        resolve({"metric": "weighted"})
    with pytest.raises(UnknownNameError, match="unknown length unit 'km'"):
        resolve({"length_unit": "km"})
    with pytest.raises(ParameterError, match=r"'payload' must be > 0, got -1\.0"):
        resolve({"payload": -1})
    with pytest.raises(ParameterError, match=r"asymmetry 0\.2 m puts the CoM outside the grasps"):
        resolve({"asymmetry": 0.2})
    with pytest.raises(ParameterError, match="'ndof' must be an integer"):
        resolve({"ndof": 6.5})
    with pytest.raises(SolverNotFound, match="solver 'nosuch' is not available"):
        run(Study({"payload": [1.0]}, fixed={"solver": "nosuch"}), executor="serial", progress=False)
    with pytest.raises(ParameterError, match="address is for executor='dask'"):
        run(Study({"payload": [1.0]}), executor="local", address="tcp://127.0.0.1:8786")
    with pytest.raises(UnknownNameError, match="unknown standard load study 'speed'"):
        load_study("speed")


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--grid", "payload=1:x:3"], "bad grid token 'payload=1:x:3': 'x' is not a number"),
        (["--grid", "metric=pinv,bogus", "--executor", "serial"], "unknown study metric 'bogus'"),
        (["--samples", "5"], "--samples needs --grid"),
        (["--executor", "dask", "--address", "nohost"], "--address must be HOST:PORT"),
        (["--address", "127.0.0.1:8786"], "--address is for --executor dask"),
    ],
)
def test_cli_bad_input_is_a_usage_error(argv, message, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["study", "loads", "--out", str(tmp_path), "--no-progress", *argv])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
