"""One controller step of the per-step QP against the floor ``pin.computeAllTerms`` + one raw ``daqp.solve``.

Run with ``.venv/bin/python -m pytest tests/benchmarks/test_bench_qp.py --benchmark-only -q -s``
(``-s`` shows the tables).  The scene: two 7-DoF arms welded to a
2 kg box pressed on a table (``sim.scenes.two_arms_box_on_table(7)``: nq = 21,
nv = 20, 12 grasp rows + 1 surface row, 14 torques).  The command is what a
Part III law sends every step: a soft object acceleration in the five
directions the table leaves free, a soft normal force, and a small posture
task for the redundant arms.

A controller step (:meth:`qphybrid.qp.HybridQP.solve`) is: validate the state,
``pin.computeAllTerms`` (dynamics terms), the constraint Jacobian and drift
(the QP's fast path), the task rows, the QP assembly into preallocated arrays,
the solve with the persistent solver (with its own feasibility check), and the
torques and the :class:`~qphybrid.qp.Solution`.

The floor is ``pin.computeAllTerms`` plus one raw ``daqp.solve`` of the QP in
the canonical variables ``[qdd, tau, lam]`` (``elimination="none"``), i.e. the
problem as stated, before any elimination; ``test_ratio_report`` also reports
the stricter floor with the raw ``daqp.solve`` of the reduced QP that the step
actually solves.  Everything is timed in the same process (best of several
repeats); a ratio above the target is a warning, not a failure, so that
``make bench`` runs to the end.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

from qphybrid.qp import HybridQP
from qphybrid.solvers import get_solver
from sim.bench import QP_TARGET, design_form, qp_report, raw_daqp
from sim.bench import qp_scene as scene


@pytest.fixture(scope="module")
def setup():
    asm, q, v, cmd = scene()
    qp = HybridQP(asm, solver="daqp")
    qp.solve(q, v, cmd)
    full = HybridQP(asm, solver="daqp", elimination="none")
    ref = full.solve(q, v, cmd)
    design = design_form(full)
    x = get_solver("daqp").solve(design).x
    np.testing.assert_allclose(x[: asm.nv], ref.qdd, atol=1e-9)  # the same problem
    data = asm.create_data()
    return asm, q, v, cmd, qp, design, data


def test_bench_step(benchmark, setup):
    _, q, v, cmd, qp, *_ = setup
    sol = benchmark(qp.solve, q, v, cmd)
    assert sol.status == "optimal"


def test_bench_floor_full_qp(benchmark, setup):
    asm, q, v, _, _, design, data = setup
    solve = raw_daqp(design)
    model = asm.model

    def floor():
        pin.computeAllTerms(model, data, q, v)
        return solve()

    benchmark(floor)


def test_bench_floor_reduced_qp(benchmark, setup):
    asm, q, v, _, qp, _, data = setup
    solve = raw_daqp(qp.last_problem)
    model = asm.model

    def floor():
        pin.computeAllTerms(model, data, q, v)
        return solve()

    benchmark(floor)


def test_ratio_report(benchmark, setup):
    """All numbers in one process (sim.bench.qp_report, also `qphybrid bench qp`): per elimination, per solver."""
    _, q, v, cmd, qp, *_ = setup
    lines, ratio = qp_report()
    print("\n".join(lines))
    benchmark.extra_info.update({"ratio_full": ratio})
    benchmark.pedantic(lambda: qp.solve(q, v, cmd), rounds=20, iterations=10)
    if ratio > QP_TARGET:
        warnings.warn(f"controller step is {ratio:.2f} x the floor (target {QP_TARGET} x)", stacklevel=1)
