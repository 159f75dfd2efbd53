"""The closed-loop cooperative scenario under the "torque" metric gives the same run whatever the solver.

Two 7-DoF arms slide the box on the table (``qphybrid run cooperative``) with the load shared in the
"torque" metric, through the torque limits that bind while the box accelerates; DAQP, quadprog,
Clarabel (an interior-point solver, which stalled on the unscaled QP) and ProxQP must give the same tracking,
table force, squeeze and torques, and no soft step.  Reference: the DAQP run, and the scenario's
own targets (``lambda_d``, the squeeze).
"""

from __future__ import annotations

import numpy as np
import pytest

from sim.plant import Plant
from sim.runlog import closed_loop
from sim.scenario_cooperative import COOP, _build, _Recorder

#: Through the start of the slide (0.2 s) and its peak acceleration, where the limits bind.
STEPS = 450


def _run(solver: str):
    ctrl, true, q0, _, _ = _build("computed_torque", solver, "torque")
    plant = Plant(true, 1e-3)
    plant.reset(q0)
    rec = _Recorder()
    closed_loop(plant, ctrl, STEPS, progress=False, desc=solver, observe=rec)
    assert ctrl.qp.solver.name == solver
    return ctrl.history.arrays(), rec


@pytest.fixture(scope="module")
def daqp_run():
    return _run("daqp")


@pytest.mark.parametrize("solver", ["quadprog", "clarabel", "proxqp"])
def test_the_torque_metric_runs_the_same_with_every_solver(solver, daqp_run):
    H0, rec0 = daqp_run
    H, rec = _run(solver)
    assert H0["limit_bound"].any(), "the torque limits must bind in this window"
    for h in (H0, H):
        assert not (h["mode"] == "soft").any()
    np.testing.assert_allclose(H["error"], H0["error"], atol=1e-8)  # tracking error, m and rad
    # N: interior-point answers (Clarabel) are within 5e-6 of the 20 N squeeze, active-set ones within 1e-9
    np.testing.assert_allclose(rec.table, rec0.table, atol=1e-4)
    np.testing.assert_allclose(rec.squeeze, rec0.squeeze, atol=1e-4)
    # the torques too, to 1e-4 of the limit: where a limit starts to bind the optimum is nearly flat
    np.testing.assert_allclose(H["tau"], H0["tau"], atol=1e-4 * COOP["tau_limit"])
    assert abs(rec.table[-1] - COOP["lambda_d"]) < 1e-6 and abs(rec.squeeze[-1] - COOP["squeeze"]) < 0.1  # mid-slide
