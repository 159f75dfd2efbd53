"""The ``qphybrid`` console script's placeholder jobs run and print the system summary."""

from __future__ import annotations

import pytest

from sim.cli import main


def test_demo_prints_the_system_summary(capsys):
    assert main(["demo"]) == 0
    out = capsys.readouterr().out
    assert "Assembly: 2 arm(s), nq=19, nv=18, actuated=12" in out
    assert "seed Part III constraint space: J_c (12, 12), l = 7 force rows" in out
    assert "F_o = [ 0.    0.   19.62" in out  # 2 kg x 9.81 m/s^2 held up


def test_info_lists_the_solvers(capsys):
    assert main(["info"]) == 0
    assert "daqp" in capsys.readouterr().out


def test_unknown_command_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["fly"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "invalid choice: 'fly'" in err and "'run'" in err


def test_unknown_scenario_is_one_line_listing_the_valid_ones(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["run", "moon"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'wall'" in err and "'cooperative'" in err


def test_bench_reports_ratios(capsys):
    assert main(["bench", "qp", "--daqp-only"]) == 0
    out = capsys.readouterr().out
    assert "floor (full QP)" in out and "fastest solver: daqp" in out
    assert "the targets (worst ratio/target" in out


def test_run_is_wired_into_the_cli(capsys, tmp_path):
    code = main(["run", "cooperative", "--solver", "nope", "--out", str(tmp_path / "x"), "--no-progress"])
    assert code == 2
    err = capsys.readouterr().err
    assert "unknown solver 'nope'" in err and "daqp" in err


def test_reproduce_is_wired_into_the_cli(capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert main(["reproduce", "part1", "--out", str(blocker / "sub"), "--no-progress"]) == 2
    assert "cannot write to --out" in capsys.readouterr().err


def test_closed_loop_timing_reports_the_loop_its_parts_and_their_interference():
    """The closed-loop benchmark on a small scene (Part I PD): each figure is a time per step, the ratios
    and the real-time factor follow from them, and the loop, the parts alone and the parts in turn all
    apply every step (no timing asserted: speed is a benchmark's, not a unit test's)."""
    from sim.bench_steps import SCENARIOS, closed_loop_timing

    make = SCENARIOS["part1 PD"]
    calls: list[int] = []
    plant_steps: list[int] = []

    def counted():
        ctrl, plant, _ = make()
        step, advance = ctrl.step, plant.step

        def count(*args, **kwargs):
            calls.append(1)
            return step(*args, **kwargs)

        def count_plant(*args, **kwargs):
            plant_steps.append(1)
            return advance(*args, **kwargs)

        ctrl.step, plant.step = count, count_plant
        return ctrl, plant, 50

    r = closed_loop_timing(counted, runs=1)
    assert len(calls) == 4 * 50  # recording, loop, controller alone, in turn
    assert len(plant_steps) == 4 * 50  # recording, loop, plant alone, in turn
    assert min(r.loop, r.turns, r.controller, r.plant) > 0.0
    assert r.ratio == pytest.approx(r.loop / r.turns)  # one round: the medians are its figures
    assert r.interference == pytest.approx(r.turns / (r.controller + r.plant))
    assert r.isolated == pytest.approx(r.loop / (r.controller + r.plant))
    assert r.real_time_factor == pytest.approx(1e3 / r.loop)


def test_closed_loop_timing_takes_each_ratio_within_a_round(monkeypatch):
    """Three rounds on a fake clock: each ratio is the median of the rounds' own ratios (not a ratio of
    medians, which a slow phase of the machine in one round would skew), the times are medians."""
    import types

    import sim.bench_steps
    import sim.runlog
    from sim.bench_steps import SCENARIOS, closed_loop_timing

    make = SCENARIOS["part1 PD"]
    # per round: the loop, the two parts in turn, the controller alone and the plant alone [s]
    rounds = [(1.0, 1.0, 0.25, 0.25), (4.0, 2.0, 1.0, 1.0), (3.0, 2.5, 1.0, 1.5)]
    loops = iter(r[0] for r in rounds)
    # perf_counter readings: the recording's start and end, then per round each part's start and end
    ticks = iter([0.0, 1.0] + [x for r in rounds for x in (0.0, r[2], 0.0, r[3], 0.0, r[1])])
    monkeypatch.setattr(sim.runlog, "closed_loop", lambda *a, **k: next(loops))
    monkeypatch.setattr(sim.bench_steps, "time", types.SimpleNamespace(perf_counter=lambda: next(ticks)))

    r = closed_loop_timing(lambda: (*make()[:2], 10), runs=3)
    assert r.ratio == pytest.approx(1.2)  # loop / turns per round: 1.0, 2.0, 1.2 (of the medians: 1.5)
    assert r.interference == pytest.approx(1.0)  # turns / (controller + plant): 2.0, 1.0, 1.0
    assert r.isolated == pytest.approx(2.0)  # loop / (controller + plant): 2.0, 2.0, 1.2
    assert r.loop == pytest.approx(3.0e6 / 10) and r.turns == pytest.approx(2.0e6 / 10)
    assert r.controller == pytest.approx(1.0e6 / 10) and r.plant == pytest.approx(1.0e6 / 10)


def test_blas_report_times_both_steps_under_both_thread_counts_and_leaves_one_thread():
    """``qphybrid bench blas`` on one arm: both steps timed with the BLAS's own threads and with one, and the
    library's default (one thread) in force afterwards (no timing asserted)."""
    from qphybrid.threads import blas_threads
    from sim.bench_steps import blas_report

    lines, (p_default, p_one) = blas_report(arms=1)
    assert p_default > 0.0 and p_one > 0.0
    assert "plant step" in lines[1] and "controller step" in lines[1]
    assert blas_threads() and all(n == 1 for n in blas_threads())
