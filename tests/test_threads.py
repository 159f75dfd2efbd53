"""BLAS threads: one by default for the hot path, overridable (qphybrid.threads)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from formulations.errors import ParameterError
from qphybrid import threads

PROBE = (
    "import numpy, scipy.linalg\n"
    "from threadpoolctl import threadpool_info\n"
    "before = [p['num_threads'] for p in threadpool_info() if p['user_api'] == 'blas']\n"
    "from sim.plant import Plant\n"
    "from sim.scenes import two_arms_box\n"
    "Plant(two_arms_box(7), 1e-3)\n"
    "after = [p['num_threads'] for p in threadpool_info() if p['user_api'] == 'blas']\n"
    "import json; print(json.dumps([before, after]))\n"
)


def _probe(env_value: str | None) -> tuple[list[int], list[int]]:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="2")
    env.pop(threads.ENV, None)
    if env_value is not None:
        env[threads.ENV] = env_value
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True)
    before, after = json.loads(out.stdout.strip().splitlines()[-1])
    return before, after


def test_building_the_plant_limits_blas_to_one_thread_and_keep_leaves_it():
    before, after = _probe(None)
    assert before and all(n == 2 for n in before)
    assert all(n == 1 for n in after)
    _, kept = _probe("keep")
    assert all(n == 2 for n in kept)


def test_explicit_limit_and_undo():
    was_limited = threads._limiter is not None  # another test may have built a plant already
    threads.limit_blas_threads(None)
    original = threads.blas_threads()
    try:
        threads.limit_blas_threads(1)
        assert all(n == 1 for n in threads.blas_threads())
        threads.limit_blas_threads(None)
        assert threads.blas_threads() == original
    finally:
        if was_limited:
            threads.limit_blas_threads(1)


def test_bad_thread_counts_are_named(monkeypatch):
    with pytest.raises(ParameterError, match=r"integer >= 1, got 0"):
        threads.limit_blas_threads(0)
    monkeypatch.setenv(threads.ENV, "many")
    with pytest.raises(
        ParameterError, match=r"QPHYBRID_BLAS_THREADS must be a number of threads or 'keep', got 'many'"
    ):
        threads._requested()
    monkeypatch.setenv(threads.ENV, "-2")
    with pytest.raises(ParameterError, match=r">= 1 \(or 'keep'\), got -2"):
        threads._requested()
