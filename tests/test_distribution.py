"""``qphybrid.distribute_load``: static and dynamic load distribution under torque limits (seed Part III eqs 27-28).

References: ``formulations.grasp.distribute``/``object_wrench``/``internal_force`` for the wrenches and
Pinocchio on each arm's own model for the torques (see tests/test_qp.py for the helpers).
"""

from __future__ import annotations

import numpy as np
import pytest

from formulations.arms import spatial_arm
from formulations.assembly import Arm, Assembly
from formulations.errors import ParameterError
from formulations.grasp import distribute, grasp_matrix, internal_force, virtual_inertia
from qphybrid import LoadDistribution, distribute_load
from qphybrid.load_sharing import (
    LoadSharing,
    default_virtual_inertia,
    internal_projector,
    torque_objective,
    torque_scale,
    wrench_objective,
    wrench_weight,
)
from qphybrid.solvers import available_solvers
from tests.scenes import two_arms_box, two_arms_box_on_table, two_arms_box_q
from tests.test_qp import arm_torques_reference, random_state, required_resultant, spd, split, table_acceleration


@pytest.mark.parametrize("solver", available_solvers())
@pytest.mark.parametrize("ndof", [6, 7])
@pytest.mark.parametrize("metric", ["pinv", "inertia", "weighted"])
def test_static_hold_equals_the_closed_form(ndof, metric, solver):
    """Every solver, on a hold where no limit binds: the optimum is interior (the reduced QP's ``x = 0``)."""
    asm = two_arms_box(ndof)
    q = two_arms_box_q(asm)
    W = spd(12, 2) if metric == "weighted" else None
    out = distribute_load(asm, q, metric=LoadSharing(metric, W=W), solver=solver)
    assert isinstance(out, LoadDistribution)
    r = asm.grasp_offsets(asm.create_data(), q)
    Q = grasp_matrix(r)
    M_v = virtual_inertia(r, 1.0)
    F_o = np.array([0.0, 0.0, 2.0 * 9.81, 0.0, 0.0, 0.0])  # a 2 kg box held still
    np.testing.assert_allclose(required_resultant(asm, q, np.zeros(asm.nv), np.zeros(6)), F_o, atol=1e-12)
    F_ref = distribute(F_o, Q, metric, M=M_v, W=W)
    F = np.concatenate([out.wrenches["left"], out.wrenches["right"]])
    np.testing.assert_allclose(F, F_ref, atol=1e-8)
    np.testing.assert_allclose(out.resultant, F_o, atol=1e-8)
    tau_ref = arm_torques_reference(asm, q, np.zeros(asm.nv), out.solution.qdd, split(asm, F_ref))
    np.testing.assert_allclose(out.tau, tau_ref, atol=1e-8 * (1 + np.abs(tau_ref).max()))
    np.testing.assert_allclose(np.concatenate([out.torques["left"], out.torques["right"]]), out.tau)
    np.testing.assert_allclose(out.internal_force, 0.0, atol=1e-8)  # each metric's own split is stress-free
    assert out.feasible and out.binding == () and out.metric == metric and out.solver == solver
    np.testing.assert_allclose(out.solution.qdd, 0.0, atol=1e-9)  # nothing moves


def test_dynamic_case_equals_the_closed_form():
    asm = two_arms_box(7)
    q = two_arms_box_q(asm)
    v = random_state(asm, q, 11)
    a = np.array([0.5, 0.0, -1.0, 0.3, 0.6, -0.2])
    out = distribute_load(asm, q, v, a, metric="inertia")
    r = asm.grasp_offsets(asm.create_data(), q)
    F_ref = distribute(required_resultant(asm, q, v, a), grasp_matrix(r), "inertia", M=virtual_inertia(r, 1.0))
    np.testing.assert_allclose(np.concatenate(list(out.wrenches.values())), F_ref, atol=1e-8)
    tau_ref = arm_torques_reference(asm, q, v, out.solution.qdd, split(asm, F_ref))
    np.testing.assert_allclose(out.tau, tau_ref, atol=1e-8 * (1 + np.abs(tau_ref).max()))


def test_binding_limits_shift_the_load_through_internal_forces():
    asm = two_arms_box(7)
    q = two_arms_box_q(asm)
    limits = asm.effort_limits().copy()
    limits[7:] *= 0.05
    out = distribute_load(asm, q, torque_limits=limits)
    assert out.feasible
    assert out.binding and all(name.startswith("right/") for name in out.binding)
    assert np.all(np.abs(out.tau) <= limits + 1e-8)
    # the object still gets exactly what it needs, with an internal (stress) part now
    np.testing.assert_allclose(out.resultant, [0, 0, 2 * 9.81, 0, 0, 0], atol=1e-8)
    Q = out.solution.grasp_matrix()
    F = out.solution.F_s
    np.testing.assert_allclose(out.internal_force, internal_force(F, Q, "pinv"), atol=1e-12)
    assert np.abs(out.internal_force).max() > 1e-3
    free = distribute_load(asm, q)
    assert out.wrenches["left"][2] > free.wrenches["left"][2]  # the strong arm lifts more


def test_an_impossible_demand_is_reported_not_raised():
    asm = two_arms_box(7)
    q = two_arms_box_q(asm)
    out = distribute_load(asm, q, torque_limits=1.0)  # 1 N m per joint
    assert not out.feasible
    assert out.slacks["torque_limits"].max() > 1.0
    np.testing.assert_allclose(out.resultant, [0, 0, 2 * 9.81, 0, 0, 0], atol=1e-7)  # the demand itself is met


def test_table_takes_the_commanded_share():
    asm = two_arms_box_on_table(7)
    q = two_arms_box_q(asm)
    v = random_state(asm, q, 12)
    a_free = np.array([0.2, -0.1, 0.0, 0.0, 0.0, 0.3])
    out = distribute_load(asm, q, v, a_free, surface_forces=[6.0])
    a = table_acceleration(asm, q, v, a_free)
    F_ref = distribute(required_resultant(asm, q, v, a, surface_force=6.0), out.solution.grasp_matrix())
    np.testing.assert_allclose(np.concatenate(list(out.wrenches.values())), F_ref, atol=1e-8)
    assert out.surface_forces == pytest.approx([6.0])
    # left to the metric, the table carries nearly all the weight; the arms supply the balance of eq 27
    free = distribute_load(asm, q)
    assert free.surface_forces[0] > 0.95 * 2.0 * 9.81
    zero = np.zeros(asm.nv)
    np.testing.assert_allclose(
        free.resultant, required_resultant(asm, q, zero, np.zeros(6), surface_force=free.surface_forces[0]), atol=1e-8
    )


def test_torque_metric_relieves_the_weaker_arm():
    asm = two_arms_box(7)
    q = two_arms_box_q(asm)
    limits = asm.effort_limits().copy()
    limits[7:] *= 0.5
    weak = distribute_load(asm, q, torque_limits=limits, metric="torque")
    even = distribute_load(asm, q, torque_limits=limits, metric="pinv")
    assert weak.wrenches["right"][2] < even.wrenches["right"][2]
    assert np.sum((weak.tau / limits) ** 2) < np.sum((even.tau / limits) ** 2)


def test_inputs_are_checked():
    with pytest.raises(ParameterError, match="needs an Assembly with an object"):
        distribute_load(Assembly([Arm(spatial_arm(7), "a")]), np.zeros(7))
    asm = two_arms_box(7)
    with pytest.raises(Exception, match="object_acceleration must have shape"):
        distribute_load(asm, two_arms_box_q(asm), object_acceleration=np.zeros(3))


@pytest.mark.parametrize("metric", ["pinv", "inertia", "weighted"])
def test_objective_pieces_minimize_to_the_closed_form(metric):
    """min 1/2 F^T H F + c^T F s.t. Q F = F_o, solved as a KKT system, is distribute(F_o, Q, metric) + f*."""
    asm = two_arms_box(7)
    q = two_arms_box_q(asm)
    r = asm.grasp_offsets(asm.create_data(), q)
    Q = grasp_matrix(r)
    W_user = spd(12, 9)
    spec = LoadSharing(metric, W=W_user if metric == "weighted" else None)
    W = wrench_weight(spec, asm)
    M_v = virtual_inertia(r, 1.0)
    if metric == "inertia":
        np.testing.assert_allclose(default_virtual_inertia(asm), M_v, atol=1e-12)  # orientation-free
        np.testing.assert_allclose(W @ M_v, np.eye(12), atol=1e-10)
    F_o = np.array([1.0, -2.0, 20.0, 0.3, 0.1, -0.2])
    line = (r[0] - r[1]) / np.linalg.norm(r[0] - r[1])
    f_star = np.concatenate([-3.0 * line, np.zeros(3), 3.0 * line, np.zeros(3)])
    H, c = wrench_objective(W, f_star)
    K = np.block([[H, Q.T], [Q, np.zeros((6, 6))]])
    F = np.linalg.solve(K, np.concatenate([-c, F_o]))[:12]
    F_ref = distribute(F_o, Q, metric, M=M_v, W=W_user) + f_star
    np.testing.assert_allclose(F, F_ref, atol=1e-9)
    # the metric's internal projector removes exactly the commanded internal wrench
    P = internal_projector(Q, None if metric == "pinv" else W)
    np.testing.assert_allclose(P @ F, f_star, atol=1e-9)
    np.testing.assert_allclose(P @ F, internal_force(F, Q, metric, M=M_v, W=W_user), atol=1e-9)


def test_torque_objective_weights_each_joint_by_its_limit():
    lo, hi = -np.array([10.0, 40.0]), np.array([20.0, 20.0])
    scale = torque_scale(hi, lo)
    np.testing.assert_allclose(scale, [1 / 400.0, 1 / 1600.0])
    H, c = torque_objective(scale, np.array([1.0, 2.0]))
    tau = np.array([3.0, -1.0])
    value = 0.5 * tau @ H @ tau + c @ tau
    np.testing.assert_allclose(
        value, np.sum(scale * (tau - [1.0, 2.0]) ** 2) - np.sum(scale * np.array([1.0, 2.0]) ** 2)
    )
    with pytest.raises(ParameterError, match="joints \\[1\\]"):
        torque_scale(np.array([1.0, np.inf]), -np.ones(2))


def test_torque_metric_holds_redundant_arms_still():
    """Static hold with 7-DoF arms: the "torque" metric must not lower torques by accelerating self-motion."""
    from qphybrid.distribution import distribute_load
    from sim.scenes import two_arms_box, two_arms_box_q

    asm = two_arms_box(7, mass=5.0)
    q = two_arms_box_q(asm)
    for solver in ("quadprog", "daqp"):
        out = distribute_load(asm, q, metric="torque", solver=solver)
        assert out.feasible
        assert np.abs(out.solution.qdd).max() < 1e-8, (solver, np.abs(out.solution.qdd).max())
        np.testing.assert_allclose(out.resultant[2], 5.0 * 9.81, rtol=1e-8)  # still holds the weight
