"""The closed loop's cache interference in a cache simulation (valgrind's cachegrind), free of the machine's noise.

``python -m sim.cache_sim [--steps N]`` runs the cooperative scenario three times under
``valgrind --tool=cachegrind``, with a 32 KiB L1 and a 1 MiB 8-way L2 as the last level (one
core of the machine these figures come from):

- ``none``: the set-up (building, a recorded closed loop, a warm-up of both orders, one more build);
- ``alone``: the same, then the controller over ``N`` recorded states and the plant over their torques;
- ``turns``: the same, then the two in turn on those states and torques (no feedback).

Each mode's counts minus the set-up's, over ``N``, are the per-step figures; ``turns`` minus
``alone`` is what running the two in turn costs in misses (``docs/architecture.md``, "Speed").
Valgrind is a system package (``apt-get install valgrind``); the three runs (in parallel) take a few minutes.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

__all__ = ["COUNTS", "MODES", "parse_summary", "per_step", "run_modes"]

MODES = ("none", "alone", "turns")
#: the summary lines of cachegrind read, and their short names
COUNTS = {"I   refs": "instructions", "I1  misses": "I1", "LLi misses": "LLi", "D1  misses": "D1", "LLd misses": "LLd"}
CACHES = ("--I1=32768,8,64", "--D1=32768,8,64", "--LL=1048576,8,64")


def parse_summary(text: str) -> dict[str, int]:
    """The counts of a cachegrind summary (its stderr), by the short names of :data:`COUNTS`."""
    out: dict[str, int] = {}
    for label, name in COUNTS.items():
        m = re.search(re.escape(label) + r":\s+([\d,]+)", text)
        if m is None:
            raise ValueError(f"no {label!r} line in the cachegrind summary")
        out[name] = int(m.group(1).replace(",", ""))
    return out


def per_step(base: dict[str, int], run: dict[str, int], steps: int) -> dict[str, float]:
    """``(run - base) / steps`` for each count."""
    if steps <= 0:
        raise ValueError(f"steps must be positive, got {steps}")
    return {k: (run[k] - base[k]) / steps for k in base}


def _workload(mode: str, steps: int) -> None:
    """One mode's work (module docstring), in this process."""
    from sim.bench_steps import _cooperative, _record

    ctrl, plant, _ = _cooperative()
    _, _, trajectory = _record(ctrl, plant, steps + 60, steps + 60)
    trajectory = trajectory[50 : 50 + steps]

    def alone() -> None:
        ctrl, plant, _ = _cooperative()
        for s in trajectory:
            ctrl.torques(s.t, s.measurement)
        for s in trajectory:
            plant.step(s.tau)

    def turns() -> None:
        ctrl, plant, _ = _cooperative()
        for s in trajectory:
            ctrl.torques(s.t, s.measurement)
            plant.step(s.tau)

    alone()
    turns()
    if mode == "alone":
        alone()
    elif mode == "turns":
        turns()
    else:
        _cooperative()  # what the other modes build before their steps, so that the difference is the steps


def run_modes(steps: int) -> dict[str, dict[str, int]]:
    """Run every mode under cachegrind, in parallel subprocesses; their summary counts by mode."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}  # a spinning BLAS thread would count as work
    with tempfile.TemporaryDirectory() as tmp:
        procs = {}
        for mode in MODES:
            cmd = [
                "valgrind",
                "--tool=cachegrind",
                "--cache-sim=yes",
                *CACHES,
                f"--cachegrind-out-file={Path(tmp) / mode}",
                sys.executable,
                "-m",
                "sim.cache_sim",
                "--workload",
                mode,
                "--steps",
                str(steps),
            ]
            procs[mode] = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
        out = {}
        for mode, proc in procs.items():
            _, err = proc.communicate()
            if proc.returncode != 0:
                raise RuntimeError(f"valgrind failed on mode {mode!r} (exit {proc.returncode}): {err[-2000:]}")
            out[mode] = parse_summary(err)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim.cache_sim", description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200, help="recorded states each part runs over (200)")
    parser.add_argument("--workload", choices=MODES, help=argparse.SUPPRESS)  # the run under valgrind
    args = parser.parse_args(argv)
    if args.steps <= 0:
        parser.error(f"--steps must be positive, got {args.steps}")
    if args.workload is not None:
        _workload(args.workload, args.steps)
        return 0
    try:
        counts = run_modes(args.steps)
    except FileNotFoundError:
        print("python -m sim.cache_sim: valgrind is not installed (apt-get install valgrind)", file=sys.stderr)
        return 2
    alone, turns = (per_step(counts["none"], counts[m], args.steps) for m in ("alone", "turns"))
    print(f"cachegrind, {args.steps} steps of the cooperative scenario (L1 32 KiB, L2 1 MiB as the last level):")
    print(f"  {'per step':14s} {'alone':>12s} {'in turn':>12s} {'difference':>12s}")
    for name in COUNTS.values():
        print(f"  {name:14s} {alone[name]:12,.0f} {turns[name]:12,.0f} {turns[name] - alone[name]:12,.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
