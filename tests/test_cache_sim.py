"""``python -m sim.cache_sim``: the cachegrind summary it reads, its per-step arithmetic and its workload.

The valgrind runs themselves take minutes and a system package, so they are not in the default suite;
the workload each one runs is, without valgrind.
"""

from __future__ import annotations

import pytest

from sim.cache_sim import MODES, _workload, main, parse_summary, per_step

# a summary as valgrind 3.19's cachegrind prints it on stderr (from a run of this tool's "none" mode)
SUMMARY = """==25574== I   refs:      9,026,312,399
==25574== I1  misses:      160,931,998
==25574== LLi misses:        4,097,697
==25574== I1  miss rate:          1.78%
==25574== LLi miss rate:          0.05%
==25574==
==25574== D   refs:      3,970,231,688  (2,614,167,641 rd   + 1,356,064,047 wr)
==25574== D1  misses:      100,844,515  (   85,260,714 rd   +    15,583,801 wr)
==25574== LLd misses:       22,205,105  (   17,956,899 rd   +     4,248,206 wr)
==25574== LL misses:        26,302,802  (   22,054,596 rd   +     4,248,206 wr)
"""


def test_the_summary_gives_the_total_of_each_count():
    assert parse_summary(SUMMARY) == {
        "instructions": 9_026_312_399,
        "I1": 160_931_998,
        "LLi": 4_097_697,
        "D1": 100_844_515,
        "LLd": 22_205_105,
    }


def test_a_summary_without_a_count_is_an_error_naming_it():
    with pytest.raises(ValueError, match="'LLd misses'"):
        parse_summary(SUMMARY.replace("LLd misses", "LLx misses"))


def test_per_step_is_the_difference_over_the_steps():
    base = parse_summary(SUMMARY)
    run = {k: v + 400 for k, v in base.items()}
    assert per_step(base, run, 200) == {k: 2.0 for k in base}
    with pytest.raises(ValueError, match="steps must be positive"):
        per_step(base, run, 0)


def test_steps_must_be_positive(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--steps", "0"])
    assert exc.value.code == 2
    assert "--steps must be positive, got 0" in capsys.readouterr().err


@pytest.mark.parametrize("mode", MODES)
def test_each_mode_runs_its_workload(mode, monkeypatch):
    """The work valgrind measures: the set-up, then the parts alone or in turn (counted, no valgrind)."""
    import sim.bench_steps as bs

    made = []
    original = bs._cooperative

    def counted():
        ctrl, plant, steps = original()
        made.append((ctrl, plant))
        return ctrl, plant, steps

    monkeypatch.setattr(bs, "_cooperative", counted)
    _workload(mode, 3)
    # the recording, the warm-up's two orders, and one more: the measured mode's (built only for "none")
    assert len(made) == 4
    stepped = made[1:] if mode != "none" else made[1:3]
    for ctrl, plant in stepped:
        assert len(ctrl.history) == 3 and plant.state.t > 0.0
    if mode == "none":
        assert len(made[3][0].history) == 0


def test_without_valgrind_it_says_so_in_one_line(monkeypatch, capsys):
    import sim.cache_sim as cs

    def missing(*args, **kwargs):
        raise FileNotFoundError("valgrind")

    monkeypatch.setattr(cs.subprocess, "Popen", missing)
    assert main(["--steps", "5"]) == 2
    assert capsys.readouterr().err.strip() == (
        "python -m sim.cache_sim: valgrind is not installed (apt-get install valgrind)"
    )
