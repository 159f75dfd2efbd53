"""What the 3D view costs a run: recording against the closed loop it observes, and writing the page.

Run with ``.venv/bin/python -m pytest tests/benchmarks/test_bench_view.py --benchmark-only -q -s``.  Both
ratios are measured in one process against the closed loop of ``run_cooperative`` (0.5 s, 500
steps), and printed; they are reported, not checked against a target.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from sim.plant import Plant
from sim.scenario_cooperative import run_cooperative
from sim.scenes import two_arms_box_on_table, two_arms_box_q
from sim.view import ViewRecorder, read_view_log, write_html

STEPS = 500


def test_view_cost_ratios(benchmark, tmp_path: Path) -> None:
    res = run_cooperative(tmp_path, duration=STEPS * 1e-3, progress=False, html=True)
    loop = res["wall_time"]
    asm = two_arms_box_on_table(7)
    plant = Plant(asm, 1e-3)
    plant.reset(two_arms_box_q(asm))
    plant.step(np.zeros(asm.n_actuated))

    def record() -> None:  # the recorder's calls alone, one per step as in the run
        rec = ViewRecorder(asm, 1e-3, STEPS)
        for _ in range(STEPS):
            rec(plant)

    benchmark.pedantic(record, rounds=5, iterations=1)
    best = benchmark.stats.stats.min
    log = read_view_log(tmp_path / "cooperative_computed_torque.npz")
    t0 = time.perf_counter()
    page = write_html(asm, log, tmp_path / "again.html")
    write = time.perf_counter() - t0
    print(
        f"\nview of a {STEPS}-step cooperative run: recording / closed loop = {best / loop:.2e}; "
        f"writing the page ({len(log.t)} frames, {page.stat().st_size / 1e6:.2f} MB) / closed loop = {write / loop:.2f}"
    )
    assert best < loop and page.stat().st_size > 0
