"""Bad command-line options are one line on stderr and exit code 2, found before any work starts.

Each case is a row of the input checks: a duration shorter than a step or not finite, a step
above the law's limit, an unwritable output directory, an unreachable Dask scheduler, negative
counts.  "Before any work" is checked by replacing the work with a function that fails the test.
"""

from __future__ import annotations

import socket
from pathlib import Path

import numpy as np
import pytest

from formulations.arms import planar_two_link
from formulations.assembly import Arm, Assembly, Contact
from formulations.surfaces import wall_x
from sim import reproduce_part1, scenarios
from sim.cli import main
from sim.errors import SimulationDivergedError
from sim.options import check_duration, check_step, sliding_limit, tracking_limit, zoh_limit
from sim.plant import Plant
from sim.runlog import ScenarioError
from sim.scenario_cooperative import run_cooperative
from sim.scenario_wall import run_wall
from sim.scenario_wall import step_limits as wall_step_limits
from sim.scenes import wall_q


@pytest.fixture(autouse=True, scope="module")
def _probed_solvers():
    """Probe the solvers once outside ``capsys`` (CasADi's plugin probe writes through ``sys.stderr``)."""
    from qphybrid.solvers import available_solvers

    available_solvers()


def _no_work(*args, **kwargs):
    raise AssertionError("the work started before the options were checked")


@pytest.fixture
def no_work(monkeypatch):
    """Every command's work replaced by a failure: only the option checks may run."""
    monkeypatch.setattr(scenarios, "run_wall", _no_work)
    monkeypatch.setattr(scenarios, "run_cooperative", _no_work)
    monkeypatch.setattr(reproduce_part1, "reproduce_part1", _no_work)
    monkeypatch.setattr("qphybrid.studies.run", _no_work)


def _one_line_exit_2(argv: list[str], capsys) -> str:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own usage errors
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "cooperative", "--duration", "0.0001"], "--duration 0.0001 s is shorter than one step of dt = 0.001"),
        (["run", "wall", "--dt", "10", "--duration", "1"], "--dt 10 s is too large for law 'impedance'"),
        (["run", "cooperative", "--duration", "inf"], "--duration must be a finite number, got inf"),
        (["run", "cooperative", "--dt", "nan"], "--dt must be a finite number, got nan"),
        (["run", "cooperative", "--dt", "-0.001"], "--dt must be > 0 s, got -0.001"),
        (["run", "cooperative", "--law", "robust_adaptive", "--dt", "0.002"], "too large for law 'robust_adaptive'"),
        (["run", "wall", "--law", "computed_torque", "--dt", "0.08"], "too large for law 'computed_torque'"),
        (["run", "wall", "--duration", "1e300", "--dt", "1e-300"], "more than 1e+08"),
        (["reproduce", "part1", "--duration", "0.0001"], "--duration 0.0001 s is shorter than 2 steps"),
        (["reproduce", "part1", "--duration", "inf"], "--duration must be a finite number, got inf"),
        (["reproduce", "part1", "--dt", "0.1"], "--dt 0.1 s is too large for the Part I laws"),
        (["reproduce", "part1", "--dt", "1"], "--dt 1 s is too large for the Part I laws"),
        (["run", "cooperative", "--robot", "panda7", "--law", "robust_adaptive"], "needs 6-DoF arms"),
        (["study", "loads", "--seed", "-1"], "--seed must be an integer >= 0, got -1"),
        (["study", "loads", "--workers", "0"], "--workers must be an integer >= 1, got 0"),
        (["study", "loads", "--grid", "payload=1:2", "--samples", "0"], "--samples must be an integer >= 1"),
    ],
)
def test_bad_options_are_one_line_before_any_work(argv, message, no_work, capsys, tmp_path):
    err = _one_line_exit_2([*argv, "--out", str(tmp_path / "out"), "--no-progress"], capsys)
    assert message in err


@pytest.mark.parametrize(
    "argv", [["run", "wall"], ["run", "cooperative"], ["reproduce", "part1"], ["study", "loads", "--sweep", "units"]]
)
def test_an_unwritable_out_is_one_line_before_any_work(argv, no_work, capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    err = _one_line_exit_2([*argv, "--out", str(blocker / "sub"), "--no-progress"], capsys)
    assert f"cannot write to --out '{blocker / 'sub'}'" in err


def test_an_unreachable_scheduler_is_one_line_before_any_work(no_work, capsys, tmp_path):
    with socket.socket() as s:  # a port that was free a moment ago: nothing listens on it
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    argv = ["study", "loads", "--executor", "dask", "--address", f"127.0.0.1:{port}", "--out", str(tmp_path)]
    err = _one_line_exit_2(argv, capsys)
    assert f"cannot reach the Dask scheduler at --address tcp://127.0.0.1:{port}" in err


def test_the_reported_limit_is_the_tightest_and_the_suggestion_is_accepted():
    limits = wall_step_limits("all")
    tight = min(limits.values(), key=lambda lim: lim.dt_max)
    with pytest.raises(ScenarioError, match="use --dt ") as exc:
        check_step(1.0, limits.values())
    assert tight.reason in str(exc.value)
    suggested = float(str(exc.value).split("use --dt ")[1].split()[0])
    assert check_step(suggested, limits.values()) == suggested and suggested >= 0.9 * tight.dt_max


def test_step_limits_against_their_closed_forms():
    # s^2 + 25 s + 100 = (s + 5)(s + 20): the fast root is 20 1/s, and 1.5 / 20 = 0.075 s
    assert tracking_limit("x", 100.0, 25.0).dt_max == pytest.approx(0.075, rel=1e-12)
    assert zoh_limit(1000.0, "x").dt_max == pytest.approx(1.5e-3, rel=1e-12)
    M_t = np.diag([2.0, 0.5])  # lambda_min 0.5, k = 10: rate 20 1/s
    assert sliding_limit("x", 10.0, M_t, "M").dt_max == pytest.approx(0.075, rel=1e-12)
    # the Part I arm: lambda_min(M) over q2 of the seed's two-link arm, by hand (point masses at the tips)
    q2 = np.linspace(-np.pi, np.pi, 721)
    m11 = 1 + 1 * (1 + 1 + 2 * np.cos(q2))  # m1 l1^2 + m2 (l1^2 + l2^2 + 2 l1 l2 cos q2)
    m12 = 1 * (1 + np.cos(q2))
    m22 = np.ones_like(q2)
    lam = 0.5 * (m11 + m22) - np.sqrt(0.25 * (m11 - m22) ** 2 + m12**2)
    assert reproduce_part1.step_limit().dt_max == pytest.approx(1.5 * lam.min() / 200.0, rel=1e-6)


@pytest.mark.parametrize(
    ("duration", "dt", "steps"), [(0.001, 0.001, 1), (0.0015, 0.001, 2), (2.0, 0.001, 2000), (0.00051, 0.001, 1)]
)
def test_durations_give_the_rounded_step_count(duration, dt, steps):
    assert check_duration(duration, dt) == steps


def test_the_library_functions_check_too(tmp_path):
    with pytest.raises(ScenarioError, match=r"duration 0\.0001 s is shorter than one step"):
        run_cooperative(tmp_path, duration=1e-4, progress=False)
    with pytest.raises(ScenarioError, match="dt 10 s is too large for law 'computed_torque'"):
        run_wall(tmp_path, law="computed_torque", dt=10.0, progress=False)
    with pytest.raises(ScenarioError, match="dt must be a finite number, got 'x'"):
        run_wall(tmp_path, dt="x", progress=False)  # type: ignore[arg-type]
    with pytest.raises(ScenarioError, match="duration must be a finite number, got inf"):
        reproduce_part1.reproduce_part1(tmp_path, duration=float("inf"), progress=False)


def test_a_one_step_run_completes(tmp_path, capsys):
    assert main(["run", "wall", "--law", "computed_torque", "--duration", "0.001", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "wall_computed_torque.npz").exists()
    assert "Traceback" not in capsys.readouterr().err


def test_a_projection_that_stalls_names_its_tolerance():
    wall = Assembly([Arm(planar_two_link(), "arm")], surfaces=[Contact(wall_x(1.2), frame="arm/tool")])
    plant = Plant(wall, 1.0, check_stability=False, q0=wall_q(1.2, 0.7))
    with pytest.raises(SimulationDivergedError, match=r"did not reach \|Phi\|_inf <= 1\.0e-12 in 20 Gauss-Newton"):
        for _ in range(5):
            plant.step(np.array([10.0, 5.0]))


def test_out_path_is_created_only_when_writable(tmp_path: Path, capsys):
    # --out is created by the check (a fresh directory), and the command still refuses a bad --dt after it
    out = tmp_path / "new" / "dir"
    _one_line_exit_2(["run", "wall", "--dt", "0", "--out", str(out)], capsys)
    assert not out.exists()  # the step is checked before the directory is made
