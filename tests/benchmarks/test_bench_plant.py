"""One plant step against an RK4 step built directly on ``pin.constraintDynamics`` (same assembly, same dt).

Run with ``.venv/bin/python -m pytest tests/benchmarks/test_bench_plant.py --benchmark-only -q``.
The scene is two 7-DoF arms welded to a free-flying box (nq = 21, nv = 20, 12
constraint rows).  The plant step is RK4 on the manifold with the per-step
projection of q and v; the baseline is the textbook RK4 on ``pin.integrate``
with Pinocchio's constraint dynamics at each stage and no projection (so the
baseline does less work).  ``test_ratio_plant_over_baseline`` times both in
the same process, best of several repeats, and reports (and checks) the ratio
against the target of 2x (``docs/architecture.md``, "Speed"); a ratio above the target is
reported as a warning, not a failure, so ``make bench`` still runs to the end.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from sim.bench import PLANT_DT as DT
from sim.bench import PLANT_TARGET as TARGET_RATIO
from sim.bench import PinocchioRK4, plant_report, plant_scene
from sim.bench import baseline_stepper as _baseline_stepper
from sim.bench import plant_stepper as _plant_stepper
from sim.plant import Plant


@pytest.fixture(scope="module")
def scene():
    """The box held by the minimum-norm gravity-holding torque (see sim.bench.plant_scene)."""
    return plant_scene()


@pytest.mark.benchmark(group="plant step (two 7-DoF arms + box, dt = 1 ms)")
def test_plant_step_rk4_with_projection(benchmark, scene):
    benchmark(_plant_stepper(scene))


@pytest.mark.benchmark(group="plant step (two 7-DoF arms + box, dt = 1 ms)")
def test_baseline_rk4_on_pin_constraint_dynamics(benchmark, scene):
    benchmark(_baseline_stepper(scene))


@pytest.mark.benchmark(group="plant step (two 7-DoF arms + box, dt = 1 ms)")
def test_plant_step_rk4_without_projection(benchmark, scene):
    """No projection: the default Baumgarte gains are then (10, 10), so every stage evaluates Phi(q) (slower)."""
    benchmark(_plant_stepper(scene, projection=False))


@pytest.mark.benchmark(group="plant step (two 7-DoF arms + box, dt = 1 ms)")
def test_plant_step_semi_implicit_euler_with_projection(benchmark, scene):
    benchmark(_plant_stepper(scene, "semi_implicit_euler"))


@pytest.mark.benchmark(group="ratio")
def test_ratio_plant_over_baseline(benchmark, scene):
    """The plant step over the baseline in one process (sim.bench.plant_report, also `qphybrid bench plant`)."""
    benchmark.pedantic(_plant_stepper(scene), rounds=200, iterations=1)
    lines, ratio = plant_report()
    benchmark.extra_info.update(ratio=round(ratio, 3))
    print("\n" + "\n".join(lines))
    if ratio > TARGET_RATIO:
        warnings.warn(f"plant step is {ratio:.2f}x the baseline (target <= {TARGET_RATIO}x)", stacklevel=1)


# ---------------------------------------------------------------------------------------------- finer benchmarks
# One evaluation of the dynamics, and the parts of a plant step (internals of sim.kkt, the constraint kernel and
# sim.integrators, timed at the scene's start state), to see where a step's time goes.
def _stage_inputs(scene):
    asm, q, v, tau = scene
    plant = Plant(asm, DT, check_stability=False, q0=q, v0=v)
    tau_full = asm.S.T @ tau
    return plant, plant._kkt, q, v, tau, tau_full


@pytest.mark.benchmark(group="one evaluation (two 7-DoF arms + box)")
def test_one_kkt_stage_accel(benchmark, scene):
    """One RK4 stage of the plant: sim.kkt.KKT.accel (evaluate + solve, no input checks)."""
    _, kkt, q, v, _, tau_full = _stage_inputs(scene)
    out = np.empty(v.size)
    benchmark(kkt.accel, 0.0, q, v, tau_full, out)


@pytest.mark.benchmark(group="one evaluation (two 7-DoF arms + box)")
def test_one_baseline_constraint_dynamics(benchmark, scene):
    """One stage of the baseline: a single pin.constraintDynamics call."""
    asm, q, v, tau = scene
    base = PinocchioRK4(asm, DT)
    benchmark(base.acc, q, v, asm.S.T @ tau)


@pytest.mark.benchmark(group="one evaluation (two 7-DoF arms + box)")
def test_one_forward_dynamics_public(benchmark, scene):
    """Plant.forward_dynamics: the same stage plus input checks and copies of qdd and lam."""
    plant, _, q, v, tau, _ = _stage_inputs(scene)
    benchmark(plant.forward_dynamics, q, v, tau)


@pytest.mark.benchmark(group="parts of a step (two 7-DoF arms + box)")
def test_part_evaluate(benchmark, scene):
    """The torque-independent half: crba (WORLD), nonLinearEffects, forwardKinematics, J_c and the drift."""
    _, kkt, q, v, _, _ = _stage_inputs(scene)
    E = kkt.new_evaluation()
    benchmark(kkt.evaluate, E, q, v)


@pytest.mark.benchmark(group="parts of a step (two 7-DoF arms + box)")
def test_part_solve(benchmark, scene):
    """The torque-dependent half: dtrsm, dsyrk, dpotrf, two dpotrs, one product, one dtrsv."""
    _, kkt, q, v, _, tau_full = _stage_inputs(scene)
    E = kkt.new_evaluation()
    kkt.evaluate(E, q, v)
    out = np.empty(v.size)
    benchmark(kkt.solve, E, 0.0, q, v, tau_full, out)


@pytest.mark.benchmark(group="parts of a step (two 7-DoF arms + box)")
def test_part_residual_certificate(benchmark, scene):
    """The projection's usual check: |Phi|_inf <= tol certified from M_a^-1 M_b (one SE3.isIdentity per weld)."""
    plant, kkt, q, v, _, _ = _stage_inputs(scene)
    kkt.evaluate(kkt.new_evaluation(), q, v)
    assert kkt.constraints.residual_within(plant.projection_tol)
    benchmark(kkt.constraints.residual_within, plant.projection_tol)


@pytest.mark.benchmark(group="parts of a step (two 7-DoF arms + box)")
def test_part_residual_exact(benchmark, scene):
    """The exact residual Phi(q) (log3 per weld), needed only when the certificate cannot decide."""
    _, kkt, q, v, _, _ = _stage_inputs(scene)
    kkt.evaluate(kkt.new_evaluation(), q, v)
    phi = np.zeros(kkt.nc)
    benchmark(kkt.constraints.residual, phi)


@pytest.mark.benchmark(group="parts of a step (two 7-DoF arms + box)")
def test_part_rk4_glue(benchmark, scene):
    """RK4 on the manifold around three free stages: 4 integrate, 3 dDifference products, the vector updates."""
    plant, _, q, v, _, tau_full = _stage_inputs(scene)
    a1 = np.zeros(v.size)

    def free_stage(t, q, v, u, out):
        return out

    benchmark(plant._rk4.step, DT, 0.0, q, v, a1, free_stage, tau_full)
