"""Property-based test of the CLI: random option values give exit code 0 or 2, never a traceback.

The commands' work (the closed loops, the reproduction, the study's points) is replaced by a
stand-in that records its arguments, so each example costs only the option checks; that the
work itself runs on accepted options is tested end to end in ``tests/test_cli_inputs.py`` and
the scenario tests.  An exit code 2 must come with exactly one line on stderr.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim import reproduce_part1, scenarios
from sim.cli import main

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(1e-6, 10.0).map(lambda x: f"{x:.6g}"),
    st.sampled_from(["0", "-1", "1e-3", "0.0005", "abc", "", "1e400", "0x10", "3,5"]),
)
counts = st.one_of(st.integers(-3, 5).map(str), st.sampled_from(["x", "2.5", "", "1e3"]))
words = st.one_of(
    st.sampled_from(["all", "computed_torque", "robust_adaptive", "impedance", "daqp", "quadprog", "pinv", "inertia"]),
    st.text(alphabet="abcxyz_:=,.- 0123456789", max_size=12),
)


@st.composite
def command(draw: st.DrawFn) -> list[str]:
    which = draw(st.sampled_from(["run wall", "run cooperative", "reproduce part1", "study loads"]))
    argv = which.split()
    options: dict[str, st.SearchStrategy[str]]
    if which.startswith("run"):
        options = {"--dt": numbers, "--duration": numbers, "--law": words, "--solver": words, "--load-sharing": words}
        if which == "run cooperative":
            options["--robot"] = st.one_of(words, st.sampled_from(["panda", "ur5", "panda7"]))
    elif which.startswith("reproduce"):
        options = {"--dt": numbers, "--duration": numbers}
    else:
        grid = st.one_of(
            words, st.sampled_from(["payload=1:40,asymmetry=-0.05:0.05", "payload=1:5:3,metric=pinv", "payload=2"])
        )
        options = {
            "--grid": grid,
            "--sweep": st.one_of(words, st.sampled_from(["payload", "units", "all"])),
            "--samples": counts,
            "--seed": counts,
            "--workers": counts,
            "--executor": st.sampled_from(["serial", "local", "dask", "threads"]),
            "--format": st.sampled_from(["csv", "parquet", "xlsx"]),
        }
    for name in draw(st.lists(st.sampled_from(sorted(options)), unique=True, max_size=len(options))):
        value = draw(options[name])
        argv += [f"{name}={value}"]  # "=" keeps values such as "-1" from reading as options
    return argv


def _fake_rows(kernel, points, **kwargs):
    return [{"error": "", "qdd_max": 0.0, **p} for p in points]


def _fake_reproduction(calls: list[str]):
    def reproduce(out, *, dt, duration, progress):
        calls.append("reproduce")
        step = {"dt": 0.005, "n_diverged": 14, "n_runs": 14, "h_lambda_max": 5.8}
        return SimpleNamespace(seed_step=step, dt=dt, entries=[], conclusions=[], files=[])

    return reproduce


@pytest.fixture
def stand_ins(monkeypatch):
    calls: list[str] = []
    monkeypatch.setattr(scenarios, "run_wall", lambda *a, **k: calls.append("wall"))
    monkeypatch.setattr(scenarios, "run_cooperative", lambda *a, **k: calls.append("cooperative"))
    monkeypatch.setattr(reproduce_part1, "reproduce_part1", _fake_reproduction(calls))
    monkeypatch.setattr("qphybrid.studies.evaluate", _fake_rows)
    return calls


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(argv=command())
def test_random_options_exit_0_or_2_with_one_line(argv, stand_ins, tmp_path: Path, capsys):
    argv = [*argv, "--out", str(tmp_path / "out"), "--no-progress"]
    if argv[0] == "study":
        argv.append("--no-figures")
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code
    captured = capsys.readouterr()
    assert code in (0, 2), (argv, code, captured.err)
    if code == 2:
        assert captured.err.count("\n") == 1 and "Traceback" not in captured.err, (argv, captured.err)
        assert not stand_ins, f"work started before a failed check: {argv}"
    else:
        assert stand_ins or argv[0] == "study", argv
        dt = next((float(a.split("=", 1)[1]) for a in argv if a.startswith("--dt=")), 1e-3)
        assert math.isfinite(dt) and dt > 0
    stand_ins.clear()
