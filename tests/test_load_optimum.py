"""Load sharing gives the optimum whatever the solver, or says why not (``qphybrid.distribute_load``).

The reference is built here from Pinocchio alone: the generalized gravity ``g(q)``
(``pin.computeGeneralizedGravity``) and the constraint Jacobian from the frames' own Jacobians
(``pin.getFrameJacobian``; weld rows ``J_object - J_tool``, the table's row ``n^T J_point``).  A
static hold is ``g = S^T tau + J_c^T lam``: the object's rows fix ``J_u^T lam = g_u``, the arms'
give ``tau = g_a - J_a^T lam``.  On the null space of the object's rows (``scipy.linalg.null_space``)
the metric is a strictly convex quadratic; ``quadprog.solve_qp`` minimizes it under
``|tau| <= tau_max`` and ``lam_table >= 0``, and infeasibility is proved by a linear program
(HiGHS) that relaxes the limits.  ``sim.bench_solvers.static_optimum`` (the benchmark's own
reference, Clarabel) is checked against it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin
import pytest
import quadprog
from scipy.linalg import null_space
from scipy.optimize import linprog

from formulations.errors import QPHybridError
from formulations.grasp import virtual_inertia
from qphybrid import distribute_load
from qphybrid.backends.base import QPSolver
from qphybrid.errors import QPSolveError
from qphybrid.solvers import available_solvers, register_solver, unregister_solver
from qphybrid.studies.scene import SceneSpec, build_scene
from sim.bench_solvers import agreement_report, classify, solver_agreement, static_optimum
from sim.scenes import two_arms_box_on_table, two_arms_box_q

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
METRICS = ("pinv", "inertia", "torque")
#: The holds of the default run: 6/7 joints, with and without the table, limits that bind, one infeasible.
HOLDS = (
    SceneSpec(ndof=6, payload=22.0, asymmetry=0.05, right_effort=0.5),
    SceneSpec(ndof=7, payload=30.0, asymmetry=-0.06, right_effort=0.8, table=1),
    SceneSpec(ndof=7, payload=38.0, asymmetry=0.08, right_effort=0.45),
    SceneSpec(ndof=6, payload=58.0, asymmetry=0.02, right_effort=0.35),
)


class Optimum(NamedTuple):
    feasible: bool
    cost: float
    lam: np.ndarray | None
    tau: np.ndarray | None


def pinocchio_terms(asm, q):
    """``(g, J_c)`` from Pinocchio's own algorithms, rows in the order of the assembly's constraint blocks."""
    model, data = asm.model, asm.create_data()
    g = pin.computeGeneralizedGravity(model, data, q).copy()
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    rows = []
    for b in asm.constraint_blocks:
        Ja = pin.getFrameJacobian(model, data, b.frame_a, LWA)
        if b.kind == "surface":
            rows.append(np.array([0.0, 0.0, 1.0]) @ Ja[:3])  # the study's table: normal +z
        else:
            rows.extend((Ja - pin.getFrameJacobian(model, data, b.frame_b, LWA))[b.selection])
    return g, np.array(rows)


def metric_cost(asm, q, metric, lam, tau):
    if metric == "torque":
        return float(np.sum((tau / asm.effort_limits()) ** 2))
    F = lam[:12]
    if metric == "pinv":
        return float(F @ F)
    return float(F @ np.linalg.solve(virtual_inertia(asm.grasp_offsets(asm.create_data(), q), 1.0), F))


def reference(asm, q, metric) -> Optimum:
    g, J = pinocchio_terms(asm, q)
    na, nc = asm.n_actuated, J.shape[0]
    g_a, g_u, Ja, Ju = g[:na], g[na:], J[:, :na], J[:, na:]
    lim = asm.effort_limits()
    lam0 = np.linalg.lstsq(Ju.T, g_u, rcond=None)[0]
    Z = null_space(Ju.T)
    # inequalities C^T w >= b: tau/lim within [-1, 1], the table's force >= 0
    B = (Ja.T @ Z) / lim[:, None]  # d(tau/lim)/dw = -B
    t0 = (g_a - Ja.T @ lam0) / lim
    C = [-B, B]
    b = [-1.0 - t0, -1.0 + t0]
    if nc > 12:
        C.append(Z[12:])
        b.append(-lam0[12:])
    Cm, bv = np.vstack(C), np.concatenate(b)
    # feasibility: min s s.t. -B w - (1 + ...) ; C w + s >= b
    lp = linprog(
        np.r_[np.zeros(Z.shape[1]), 1.0],
        A_ub=-np.hstack([Cm, np.ones((Cm.shape[0], 1))]),
        b_ub=-bv,
        bounds=[(None, None)] * Z.shape[1] + [(0.0, None)],
        method="highs",
    )
    assert lp.status == 0
    if lp.x[-1] > 1e-9:
        return Optimum(False, np.nan, None, None)
    if metric == "torque":
        H, c = 2.0 * B.T @ B, -2.0 * B.T @ t0
    else:
        W = (
            np.eye(12)
            if metric == "pinv"
            else np.linalg.inv(virtual_inertia(asm.grasp_offsets(asm.create_data(), q), 1.0))
        )
        Wf = np.zeros((nc, nc))
        Wf[:12, :12] = W
        H, c = 2.0 * Z.T @ Wf @ Z, 2.0 * Z.T @ Wf @ lam0
    s = np.abs(H).max()
    w = quadprog.solve_qp(H / s, -c / s, Cm.T, bv, 0)[0]
    lam = lam0 + Z @ w
    tau = g_a - Ja.T @ lam
    assert np.all(np.abs(tau) <= lim * (1 + 1e-9)) and np.allclose(Ju.T @ lam, g_u)
    return Optimum(True, metric_cost(asm, q, metric, lam, tau), lam, tau)


def cost_of(scene, metric, out):
    lam = np.concatenate([out.wrenches["left"], out.wrenches["right"], out.surface_forces])
    return metric_cost(scene.assembly, scene.q, metric, lam, out.tau)


@pytest.fixture(scope="module")
def references():
    return {
        (k, m): reference(build_scene(s).assembly, build_scene(s).q, m) for k, s in enumerate(HOLDS) for m in METRICS
    }


def test_the_holds_cover_binding_limits_and_an_infeasible_demand(references):
    feasible = [references[(k, "pinv")].feasible for k in range(len(HOLDS))]
    assert feasible == [True, True, True, False]
    for k in (0, 2):  # a limit binds in the "pinv" optimum (hold 1 rests on the table)
        util = np.abs(references[(k, "pinv")].tau) / build_scene(HOLDS[k]).assembly.effort_limits()
        assert util.max() == pytest.approx(1.0, abs=1e-9), k


@pytest.mark.parametrize("metric", METRICS)
def test_every_solver_gives_the_optimum_or_raises(metric, references):
    for k, spec in enumerate(HOLDS):
        scene = build_scene(spec)
        ref = references[(k, metric)]
        for name in available_solvers():
            try:
                out = distribute_load(scene.assembly, scene.q, metric=metric, solver=name)
            except QPHybridError:
                assert not (name == "daqp" and ref.feasible), f"daqp failed a feasible hold: {spec}"
                continue
            assert out.feasible == ref.feasible, (name, spec)
            if ref.feasible:
                assert cost_of(scene, metric, out) == pytest.approx(ref.cost, rel=1e-6), (name, spec)
                np.testing.assert_allclose(out.solution.qdd, 0.0, atol=1e-8)  # a static hold: nothing moves
            else:
                assert out.infeasibility > 0.0 and out.slacks["torque_limits"].max() > 0.0


def test_the_torque_metric_is_never_worse_than_pinv_and_is_the_static_optimum(references):
    scenes = [(build_scene(s).assembly, build_scene(s).q, references[(k, "torque")]) for k, s in enumerate(HOLDS[:3])]
    asm = two_arms_box_on_table(6)  # the example
    q = two_arms_box_q(asm)
    scenes.append((asm, q, reference(asm, q, "torque")))
    for asm, q, ref in scenes:
        assert ref.feasible
        lim = asm.effort_limits()
        torque = distribute_load(asm, q, metric="torque")
        pinv = distribute_load(asm, q, metric="pinv")
        own = float(np.sum((torque.tau / lim) ** 2))
        assert own <= float(np.sum((pinv.tau / lim) ** 2)) * (1 + 1e-12)
        assert own == pytest.approx(ref.cost, rel=1e-6)
        np.testing.assert_allclose(torque.tau, ref.tau, atol=1e-5 * lim.max())


def test_the_benchmark_reference_is_the_test_reference(references):
    for k, spec in enumerate(HOLDS):
        for metric in METRICS:
            ours, theirs = references[(k, metric)], static_optimum(build_scene(spec), metric)
            assert theirs.feasible == ours.feasible
            if ours.feasible:
                assert theirs.cost == pytest.approx(ours.cost, rel=1e-7)


def test_the_solvers_problem_is_well_conditioned_in_any_unit():
    for unit in ("m", "mm"):
        for spec in HOLDS[:3]:
            scene = build_scene(SceneSpec(**{**spec.__dict__, "length_unit": unit}))
            for metric in METRICS:
                out = distribute_load(scene.assembly, scene.q, metric=metric)
                assert out.condition == pytest.approx(1.0, abs=1e-6), (unit, spec, metric)  # docs/qp.md
                prob = seen_problem(scene, metric)
                np.testing.assert_allclose(prob.P, np.eye(prob.n), atol=1e-9)  # the Hessian the backend sees
                np.testing.assert_allclose(np.abs(prob.G).max(axis=1), 1.0)  # every row's largest coefficient is 1
                near = np.minimum(np.abs(prob.h), np.abs(prob.h_lower))
                assert 0.1 < np.median(near[near > 0]) < 10.0  # the rows' sides are of order one


def seen_problem(scene, metric):
    """The first problem the backend itself receives from ``distribute_load(scene, metric)``."""
    from qphybrid.solvers import get_solver

    solver = get_solver("daqp")
    seen = []
    original = solver.solve

    def spy(problem, warm_start=None):
        seen.append(problem.copy())
        return original(problem, warm_start)

    solver.solve = spy
    distribute_load(scene.assembly, scene.q, metric=metric, solver=solver)
    return seen[0]


def test_unit_invariant_metrics_give_the_same_physics_in_millimetres():
    for metric in ("inertia", "torque"):
        spec = HOLDS[1]
        m, mm = (build_scene(SceneSpec(**{**spec.__dict__, "length_unit": u})) for u in ("m", "mm"))
        a = distribute_load(m.assembly, m.q, metric=metric)
        b = distribute_load(mm.assembly, mm.q, metric=metric)
        np.testing.assert_allclose(b.wrenches["left"][:3] / 1e3, a.wrenches["left"][:3], rtol=1e-7, atol=1e-7)
        np.testing.assert_allclose(b.surface_forces / 1e3, a.surface_forces, rtol=1e-7)
        np.testing.assert_allclose(b.tau / 1e6, a.tau, rtol=1e-7, atol=1e-7)


class _Broken(QPSolver):
    def _solve(self, problem, warm):
        raise RuntimeError("out of order")


def test_a_solver_failure_is_a_failure_and_infeasible_is_proved(references):
    register_solver("test:broken", _Broken)
    try:
        scene = build_scene(HOLDS[0])
        with pytest.raises(QPSolveError, match=r"failed on a load distribution that has a solution \(phase one"):
            distribute_load(scene.assembly, scene.q, solver="test:broken")
        out = distribute_load(scene.assembly, scene.q, solver="test:broken", solver_options={"fallback": "quadprog"})
        assert out.feasible and out.solver == "quadprog"
        assert "(fallback after test:broken: exception: RuntimeError: out of order)" in out.solution.status
    finally:
        unregister_solver("test:broken")
    scene = build_scene(HOLDS[3])  # infeasible for the reference's linear program
    out = distribute_load(scene.assembly, scene.q)
    assert not out.feasible and out.infeasibility > 0.0
    lim = scene.assembly.effort_limits()
    excess = np.maximum(np.abs(out.tau) - lim, 0.0)
    np.testing.assert_allclose(out.slacks["torque_limits"], excess, atol=1e-9 * lim.max())
    assert excess.max() > 0.0
    assert np.all(excess <= (out.infeasibility * (1 + 2e-3) + 2e-3) * (1.0 + 2.0 * lim))  # within the relaxation
    g, J = pinocchio_terms(scene.assembly, scene.q)
    na = scene.assembly.n_actuated
    np.testing.assert_allclose(J[:, na:].T @ out.solution.lam, g[na:], atol=1e-8 * np.abs(g).max())  # still held


def test_the_agreement_table_counts_and_classifies(references):
    result = solver_agreement(holds=3, seed=5, solvers=("daqp", "quadprog"))
    assert result.total_wrong == 0
    assert sum(result.counts[("daqp", "torque")].values()) == 3
    lines = agreement_report(result)
    assert "| solver | pinv | inertia | torque |" in lines and lines[-1] == "wrong answers: 0"
    # an answer of another metric is not the optimum: classify sees it
    scene = build_scene(HOLDS[2])
    pinv = distribute_load(scene.assembly, scene.q, metric="pinv")
    assert classify(scene, "torque", pinv, static_optimum(scene, "torque")) == "wrong"
    assert classify(scene, "pinv", pinv, static_optimum(scene, "pinv")) == "right"
    infeasible = static_optimum(build_scene(HOLDS[3]), "pinv")
    assert classify(scene, "pinv", pinv, infeasible) == "wrong"


def test_bench_solvers_prints_the_table_and_refuses_bad_counts(capsys):
    from formulations.errors import ParameterError
    from sim.bench_solvers import random_holds
    from sim.cli import main

    assert main(["bench", "solvers", "--holds", "1", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    assert "solver agreement: 1 random static holds" in out and "| daqp | 1 / 0 / 0 |" in out
    assert "wrong answers: 0" in out
    with pytest.raises(SystemExit) as exc:
        main(["bench", "solvers", "--holds", "0"])
    assert exc.value.code == 2 and "--holds: expected a positive integer, got '0'" in capsys.readouterr().err
    with pytest.raises(ParameterError, match="the number of holds must be a positive integer, got 0"):
        random_holds(0)
