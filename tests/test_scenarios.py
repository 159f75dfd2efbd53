"""``qphybrid run wall|cooperative`` end to end (sim.scenarios.register on a fresh parser), short runs."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest

from sim.scenarios import register


def run_cli(argv: list[str]) -> int:
    """Parse ``argv`` with a fresh parser holding only ``run`` and call its handler."""
    parser = argparse.ArgumentParser(prog="qphybrid")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args))


def check_png(path: Path) -> None:
    assert path.is_file() and path.stat().st_size > 10_000
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_run_wall_all_laws(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "wall"
    assert run_cli(["run", "wall", "--duration", "0.2", "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "lambda_d = 10.0 N" in text and "k_e = 10000 N/m" in text and "results" in text
    check_png(out / "wall.png")
    for law in ("computed_torque", "robust_adaptive", "impedance"):
        with np.load(out / f"wall_{law}.npz") as log:
            for key in ("t", "tau", "error", "signals__force", "signals__force_d", "limit_bound", "step_time"):
                assert key in log.files, (law, key)
            assert log["t"].shape == (200,) and log["tau"].shape == (200, 2)
            assert np.isfinite(log["error"]).all() and np.isfinite(log["tau"]).all()
            assert np.abs(log["tau"]).max() <= 40.0 + 1e-9
    with np.load(out / "wall_computed_torque.npz") as log:  # eqs 35-36: the force loop is exact on a rigid wall
        np.testing.assert_allclose(log["signals__force"][-10:], 10.0, atol=1e-6)
        assert abs(log["error"][-1, 0]) < abs(log["error"][0, 0])  # converging from the 5 cm offset


def test_run_cooperative_default_law(tmp_path: Path) -> None:
    out = tmp_path / "coop"
    argv = ["run", "cooperative", "--duration", "0.3", "--out", str(out), "--no-progress", "--load-sharing", "pinv"]
    assert run_cli(argv) == 0
    check_png(out / "cooperative.png")
    with np.load(out / "cooperative_computed_torque.npz") as log:
        for key in ("t", "tau", "error", "limit_bound", "table_force", "squeeze", "grasp_wrenches__left"):
            assert key in log.files, key
        assert log["tau"].shape == (300, 14)
        assert np.isfinite(log["error"]).all() and np.abs(log["error"]).max() < 1e-3
        assert np.abs(log["tau"]).max() <= 38.0 + 1e-9
        assert log["limit_bound"].any()  # the slide starts at 0.2 s and the limits bind
        np.testing.assert_allclose(log["table_force"][-10:], 15.0, atol=1e-3)
        np.testing.assert_allclose(log["squeeze"][-10:], 20.0, atol=0.5)


def test_run_cooperative_robust_adaptive_on_six_dof_arms(tmp_path: Path) -> None:
    out = tmp_path / "ra"
    argv = ["run", "cooperative", "--law", "robust_adaptive", "--duration", "0.1", "--out", str(out), "--no-progress"]
    assert run_cli(argv) == 0
    check_png(out / "cooperative_robust_adaptive.png")
    with np.load(out / "cooperative_robust_adaptive.npz") as log:
        assert log["tau"].shape == (100, 12) and np.isfinite(log["error"]).all()


@pytest.mark.parametrize(
    ("argv", "names"),
    [
        (["run", "wall", "--law", "nope"], ["computed_torque", "robust_adaptive", "impedance"]),
        (["run", "cooperative", "--law", "impedance"], ["computed_torque", "robust_adaptive"]),
        (["run", "cooperative", "--solver", "nosuch"], ["daqp", "osqp"]),
        (["run", "cooperative", "--load-sharing", "nosuch"], ["pinv", "inertia", "torque"]),
    ],
)
def test_bad_names_exit_2_with_the_valid_ones(
    argv: list[str], names: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert run_cli([*argv, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and "valid:" in err
    assert all(name in err for name in names)
    assert not (tmp_path / "x").exists()  # validated before anything ran or was written


def test_unwritable_out_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert run_cli(["run", "wall", "--out", str(blocker / "sub")]) == 2
    err = capsys.readouterr().err
    assert "cannot write to --out" in err and err.count("\n") == 1


def test_real_time_factor_is_simulated_over_wall_time():
    from sim.runlog import real_time_factor

    assert real_time_factor({"t": np.array([0.0, 1e-3, 2e-3])}, 1.5e-3) == pytest.approx(2.0)
    assert np.isnan(real_time_factor({"t": np.zeros(0)}, 1.0))
