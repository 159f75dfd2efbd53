"""The per-step QP (``docs/qp.md``; seed Part III eqs 24, 27-28).

Every expected value comes from an independent reference: ``formulations.grasp.distribute`` and
``object_wrench`` for the wrenches, Pinocchio on each arm's *own* model for the torques, a KKT
system built here from ``formulations.dynamics`` for the limit-binding case, and Pinocchio's
forward dynamics for torque-level commands.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from formulations.arms import planar_two_link, spatial_arm
from formulations.assembly import Arm, Assembly, Contact, Grasp, RigidObject
from formulations.dynamics import constraint_residual, constraint_terms, mass_matrix, nonlinear_effects
from formulations.errors import NonFiniteError, ParameterError, QPHybridError, ShapeError, UnknownNameError
from formulations.grasp import distribute, grasp_matrix, object_wrench, virtual_inertia
from formulations.surfaces import Sphere
from qphybrid.errors import QPSolveError
from qphybrid.load_sharing import LoadSharing
from qphybrid.qp import (
    Command,
    FrameAccelerationTask,
    FrictionPyramid,
    HybridQP,
    InternalForceBounds,
    JointAccelerationTask,
    ObjectAccelerationTask,
    SoftConstraints,
    Weights,
    posture_task,
)
from qphybrid.solvers import available_solvers
from tests.scenes import (
    planar_two_link_on_wall,
    three_arms_object,
    two_arms_box,
    two_arms_box_on_table,
    two_arms_box_q,
    wall_q,
)

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
TABLE_ROWS = (0, 1, 3, 4, 5)  # object twist components the table leaves free (contact below the CoM, normal z)


# --------------------------------------------------------------------------- references


def random_state(asm: Assembly, q: np.ndarray, seed: int, speed: float = 0.3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return asm.project_velocity(q, speed * rng.standard_normal(asm.nv))


def object_kinematics(asm: Assembly, q: np.ndarray, v: np.ndarray):
    data = asm.create_data()
    pin.forwardKinematics(asm.model, data, q, v)
    pin.updateFramePlacements(asm.model, data)
    R = data.oMf[asm.object_frame].rotation
    p_c = data.oMf[asm.object_frame].translation
    omega = pin.getFrameVelocity(asm.model, data, asm.object_frame, LWA).angular
    return data, R, p_c, omega


def required_resultant(asm, q, v, a, surface_force=None):
    """F_o the arms must supply (seed Part III eq 27) via formulations.grasp.object_wrench.

    With a table force ``lam`` at the contact point (normal n, lever rho), the environment
    wrench about the CoM is [n lam; rho x n lam].
    """
    data, R, p_c, omega = object_kinematics(asm, q, v)
    env = None
    if surface_force is not None:
        fid = asm.model.getFrameId("contact0")
        rho = data.oMf[fid].translation - p_c
        n = asm.contacts[0].surface.normal(data.oMf[fid].translation)
        f = n * surface_force
        env = np.concatenate([f, np.cross(rho, f)])
    return object_wrench(
        asm.obj.mass, R @ asm.obj.inertia @ R.T, a, omega, gravity=asm.model.gravity.linear, environment_wrench=env
    )


def table_acceleration(asm, q, v, a_free):
    """The full object acceleration when the table fixes its normal component: n . a_contact = 0 (flat table)."""
    data, _, p_c, omega = object_kinematics(asm, q, v)
    fid = asm.model.getFrameId("contact0")
    rho = data.oMf[fid].translation - p_c
    a = np.array(a_free, dtype=float)
    alpha = a[3:]
    # a_p = a_c + alpha x rho + omega x (omega x rho); with n = z: a_cz = -(alpha x rho + omega x (omega x rho))_z
    a[2] = -(np.cross(alpha, rho) + np.cross(omega, np.cross(omega, rho)))[2]
    return a


def arm_torques_reference(asm, q, v, qdd, wrenches):
    """tau_i = M_i qdd_i + h_i + J_tool,i^T F_i on each arm's own model (RNEA; base-frame Jacobian rotated)."""
    out = []
    for arm in asm.arms:
        m = arm.model
        d = m.createData()
        qi, vi, ai = q[asm.arm_q[arm.name]], v[asm.arm_v[arm.name]], qdd[asm.arm_v[arm.name]]
        tau = np.array(pin.rnea(m, d, qi, vi, ai))
        J = pin.computeFrameJacobian(m, d, qi, m.getFrameId(arm.tool_frame), LWA)
        Rb = arm.base.rotation
        Jw = np.vstack([Rb @ J[:3], Rb @ J[3:]])
        if arm.name in wrenches:
            tau += Jw.T @ wrenches[arm.name]
        out.append(tau)
    return np.concatenate(out)


def split(asm, F):
    out, k = {}, 0
    for b in asm.constraint_blocks:
        if b.kind == "surface":
            continue
        n = b.rows.stop - b.rows.start
        out[asm.grasps[b.entry].arm] = F[k : k + n]
        k += n
    return out


def spd(n, seed):
    B = np.random.default_rng(seed).standard_normal((n, n))
    return B @ B.T + n * np.eye(n)


# --------------------------------------------------------------------------- no limit active: the closed forms


@pytest.mark.parametrize("metric", ["pinv", "inertia", "weighted"])
@pytest.mark.parametrize("elimination", ["reduced", "torques", "none"])
@pytest.mark.parametrize("posture", [False, True])
def test_no_limit_grasp_wrenches_equal_distribute_and_torques_the_arm_dynamics(metric, elimination, posture):
    asm = two_arms_box(7)
    q = two_arms_box_q(asm)
    v = random_state(asm, q, 1)
    a = np.array([0.3, -0.2, 0.5, 0.4, -0.3, 0.2])
    W = spd(12, 5) if metric == "weighted" else None
    qp = HybridQP(asm, load_sharing=LoadSharing(metric, W=W), elimination=elimination)
    tasks = [ObjectAccelerationTask(a, hard=True)]
    if posture:
        tasks.append(posture_task(asm, q, v, q, weight=1e-2))
    sol = qp.solve(q, v, Command(tasks=tuple(tasks)))

    F_o = required_resultant(asm, q, v, a)
    Q = grasp_matrix(asm.grasp_offsets(asm.create_data(), q))
    M_v = virtual_inertia(asm.grasp_offsets(asm.create_data(), q), 1.0) if metric == "inertia" else None
    F_ref = distribute(F_o, Q, metric, M=M_v, W=W)
    np.testing.assert_allclose(sol.F_s, F_ref, rtol=0, atol=1e-8)
    tau_ref = arm_torques_reference(asm, q, v, sol.qdd, split(asm, F_ref))
    np.testing.assert_allclose(sol.tau, tau_ref, rtol=0, atol=1e-8 * (1 + np.abs(tau_ref).max()))
    assert not sol.active_limits
    assert sol.max_slack == 0.0


@pytest.mark.parametrize("metric", ["pinv", "inertia"])
def test_no_limit_three_arms(metric):
    asm = three_arms_object()
    q0 = asm.configuration({f"arm{k}": (0.0, 0.6, 0.0, -1.2, 0.0, 0.9, 0.0) for k in range(3)})
    q = asm.project(q0)
    v = random_state(asm, q, 2, speed=0.2)
    a = np.array([0.1, 0.2, -0.3, 0.5, 0.1, -0.4])
    sol = HybridQP(asm, load_sharing=metric).solve(q, v, Command(tasks=(ObjectAccelerationTask(a, hard=True),)))
    r = asm.grasp_offsets(asm.create_data(), q)
    F_ref = distribute(required_resultant(asm, q, v, a), grasp_matrix(r), metric, M=virtual_inertia(r, 1.0))
    np.testing.assert_allclose(sol.F_s, F_ref, atol=1e-8)
    tau_ref = arm_torques_reference(asm, q, v, sol.qdd, split(asm, F_ref))
    np.testing.assert_allclose(sol.tau, tau_ref, atol=1e-8 * (1 + np.abs(tau_ref).max()))


def test_no_limit_box_pressed_on_a_table_with_a_hard_surface_force():
    asm = two_arms_box_on_table(7)
    q = two_arms_box_q(asm)
    v = random_state(asm, q, 3)
    a_free = np.array([0.3, -0.2, 0.0, 0.0, 0.0, 0.4])
    lam = 8.0
    cmd = Command(
        tasks=(ObjectAccelerationTask(a_free, rows=TABLE_ROWS, hard=True), posture_task(asm, q, v, q)),
        lam=[lam],
        lam_hard=True,
    )
    sol = HybridQP(asm).solve(q, v, cmd)
    a = table_acceleration(asm, q, v, a_free)
    F_ref = distribute(
        required_resultant(asm, q, v, a, surface_force=lam), grasp_matrix(asm.grasp_offsets(asm.create_data(), q))
    )
    np.testing.assert_allclose(sol.F_s, F_ref, atol=1e-8)
    np.testing.assert_allclose(sol.surface_forces, [lam], atol=1e-10)
    tau_ref = arm_torques_reference(asm, q, v, sol.qdd, split(asm, F_ref))
    np.testing.assert_allclose(sol.tau, tau_ref, atol=1e-8 * (1 + np.abs(tau_ref).max()))
    assert sol.slacks["unilateral"] == pytest.approx([0.0], abs=1e-12)


def test_internal_force_target_adds_to_the_closed_form():
    asm = two_arms_box(7)
    q = two_arms_box_q(asm)
    v = np.zeros(asm.nv)
    r = asm.grasp_offsets(asm.create_data(), q)
    Q = grasp_matrix(r)
    # a squeeze: equal and opposite forces along the grasp line, which Q maps to zero
    line = (r[0] - r[1]) / np.linalg.norm(r[0] - r[1])
    f_star = np.concatenate([-5.0 * line, np.zeros(3), 5.0 * line, np.zeros(3)])
    np.testing.assert_allclose(Q @ f_star, 0.0, atol=1e-12)
    for metric in ("pinv", "inertia"):
        cmd = Command(tasks=(ObjectAccelerationTask(np.zeros(6), hard=True),), f_int=f_star)
        sol = HybridQP(asm, load_sharing=metric).solve(q, v, cmd)
        F_o = required_resultant(asm, q, v, np.zeros(6))
        F_ref = distribute(F_o, Q, metric, M=virtual_inertia(r, 1.0)) + f_star
        np.testing.assert_allclose(sol.F_s, F_ref, atol=1e-8)


# --------------------------------------------------------------------------- limits binding: KKT


def limit_case(solver="daqp", elimination="reduced"):
    asm = two_arms_box(7)
    q = two_arms_box_q(asm)
    v = random_state(asm, q, 4, speed=0.2)
    a = np.array([0.2, 0.1, 0.4, 0.0, 0.2, 0.1])
    limits = asm.effort_limits().copy()
    limits[7:] *= 0.05  # a weak right arm
    b_p = np.linspace(-0.5, 0.5, 14)
    w_p, w_ls = 1e-2, 1e-3
    qp = HybridQP(
        asm,
        load_sharing=LoadSharing("pinv", weight=w_ls),
        torque_limits=limits,
        solver=solver,
        elimination=elimination,
    )
    cmd = Command(tasks=(ObjectAccelerationTask(a, hard=True), JointAccelerationTask(b_p, weight=w_p)))
    return asm, q, v, a, limits, b_p, w_p, w_ls, qp, cmd


def kkt_check(asm, q, v, a, limits, b_p, w_p, w_ls, sol):
    """KKT of the QP written here in x = [qdd, tau, lam] from formulations.dynamics and Pinocchio."""
    nv, na, nc = asm.nv, asm.n_actuated, asm.n_constraints
    data = asm.create_data()
    M = mass_matrix(asm.model, data, q)
    h = nonlinear_effects(asm.model, data, q, v)
    J, drift = constraint_terms(asm, asm.create_data(), q, v)
    pin.forwardKinematics(asm.model, data, q, v, np.zeros(nv))
    pin.updateFramePlacements(asm.model, data)
    J_o = pin.computeFrameJacobian(asm.model, data, q, asm.object_frame, LWA)
    a_o = pin.getFrameClassicalAcceleration(asm.model, data, asm.object_frame, LWA).vector
    S = asm.S
    E = np.block(
        [
            [M, -S.T, -J.T],
            [J, np.zeros((nc, na)), np.zeros((nc, nc))],
            [J_o, np.zeros((6, na)), np.zeros((6, nc))],
        ]
    )
    e = np.concatenate([-h, -drift, a - a_o])
    X = np.concatenate([sol.qdd, sol.tau, sol.lam])
    scale = 1.0 + np.abs(e).max()
    # primal feasibility
    assert np.abs(E @ X - e).max() <= 1e-8 * scale
    assert np.all(sol.tau <= limits + 1e-8) and np.all(sol.tau >= -limits - 1e-8)
    # the active set, from the primal point alone
    upper = np.flatnonzero(sol.tau >= limits - 1e-7 * (1 + limits))
    lower = np.flatnonzero(sol.tau <= -limits + 1e-7 * (1 + limits))
    active = np.concatenate([upper, lower])
    assert active.size > 0 and np.all(active >= 7), "only the weak right arm's limits should bind"
    # stationarity: grad f + E^T y + sum_upper mu e_i - sum_lower mu e_i = 0 with mu >= 0
    grad = np.zeros(nv + na + nc)
    grad[:na] = 2.0 * w_p * (sol.qdd[:na] - b_p)
    grad[nv + na :] = 2.0 * w_ls * sol.lam
    Gact = np.zeros((nv + na + nc, active.size))
    for k, i in enumerate(upper):
        Gact[nv + i, k] = 1.0
    for k, i in enumerate(lower):
        Gact[nv + i, upper.size + k] = -1.0
    B = np.hstack([E.T, Gact])
    mult, *_ = np.linalg.lstsq(B, -grad, rcond=None)
    residual = B @ mult + grad
    assert np.abs(residual).max() <= 1e-7 * (1 + np.abs(grad).max())
    mu = mult[E.shape[0] :]
    assert np.all(mu >= -1e-8 * (1 + np.abs(mu).max())), f"dual feasibility: {mu}"
    # complementarity: the inactive limits hold strictly (their multipliers are zero by construction)
    inactive = np.setdiff1d(np.arange(na), active)
    assert np.all(np.abs(sol.tau[inactive]) < limits[inactive])
    return mu


def test_limits_binding_satisfy_kkt():
    asm, q, v, a, limits, b_p, w_p, w_ls, qp, cmd = limit_case()
    sol = qp.solve(q, v, cmd)
    mu = kkt_check(asm, q, v, a, limits, b_p, w_p, w_ls, sol)
    assert np.any(mu > 1e-9)
    assert set(sol.active_limits) <= {f"right/joint{k}" for k in range(1, 8)}
    assert all(sol.limit_active[i] != 0 for i in range(7, 14) if sol.joint_names[i] in sol.active_limits)


@pytest.mark.parametrize("elimination", ["torques", "none"])
def test_limits_binding_same_answer_in_every_elimination(elimination):
    *_, qp_ref, cmd = limit_case()
    asm, q, v, a, limits, b_p, w_p, w_ls, qp, _ = limit_case(elimination=elimination)
    ref = qp_ref.solve(q, v, cmd)
    sol = qp.solve(q, v, cmd)
    kkt_check(asm, q, v, a, limits, b_p, w_p, w_ls, sol)
    np.testing.assert_allclose(sol.tau, ref.tau, atol=1e-7 * (1 + np.abs(ref.tau).max()))
    np.testing.assert_allclose(sol.lam, ref.lam, atol=1e-7 * (1 + np.abs(ref.lam).max()))


def test_at_least_four_solvers_agree_when_limits_bind():
    names = [n for n in ("daqp", "proxqp", "quadprog", "piqp", "clarabel", "osqp") if n in available_solvers()]
    assert len(names) >= 4
    results = {}
    for name in names:
        asm, q, v, a, limits, b_p, w_p, w_ls, qp, cmd = limit_case(solver=name)
        results[name] = qp.solve(q, v, cmd)
        kkt_check(asm, q, v, a, limits, b_p, w_p, w_ls, results[name])
    ref = results["daqp"]
    for name, sol in results.items():
        np.testing.assert_allclose(sol.tau, ref.tau, atol=1e-6 * (1 + np.abs(ref.tau).max()), err_msg=name)
        np.testing.assert_allclose(sol.lam, ref.lam, atol=1e-6 * (1 + np.abs(ref.lam).max()), err_msg=name)


#: Agreement with DAQP reachable by each backend with the registry's default settings.
SOLVER_TOL: dict[str, float] = {}


@pytest.mark.parametrize("name", available_solvers())
def test_every_installed_solver_gives_the_same_answer(name):
    *_, qp_ref, cmd = limit_case()
    _, q, v, *_, qp, _ = limit_case(solver=name)
    ref = qp_ref.solve(q, v, cmd)
    sol = qp.solve(q, v, cmd)
    t = SOLVER_TOL.get(name, 1e-6)
    assert sol.solver == name
    np.testing.assert_allclose(sol.tau, ref.tau, atol=t * (1 + np.abs(ref.tau).max()))
    np.testing.assert_allclose(sol.lam, ref.lam, atol=t * (1 + np.abs(ref.lam).max()))


# --------------------------------------------------------------------------- soft constraints


def test_unilateral_soft_constraint_conflicting_with_a_hard_pull_reports_its_slack():
    asm = two_arms_box_on_table(7)
    q = two_arms_box_q(asm)
    v = np.zeros(asm.nv)
    cmd = Command(
        tasks=(ObjectAccelerationTask(np.zeros(6), rows=TABLE_ROWS, hard=True), posture_task(asm, q, v, q)),
        lam=[-5.0],  # the table pulling: impossible for a unilateral contact
        lam_hard=True,
    )
    sol = HybridQP(asm).solve(q, v, cmd)
    assert sol.surface_forces == pytest.approx([-5.0], abs=1e-9)
    assert sol.slacks["unilateral"] == pytest.approx([5.0], abs=1e-8)
    assert sol.max_slack == pytest.approx(5.0, abs=1e-8)


def test_unilateral_soft_constraint_holds_when_only_a_soft_demand_conflicts():
    asm = two_arms_box_on_table(7)
    q = two_arms_box_q(asm)
    v = np.zeros(asm.nv)
    cmd = Command(
        tasks=(ObjectAccelerationTask(np.zeros(6), rows=TABLE_ROWS, hard=True), posture_task(asm, q, v, q)),
        lam=[-5.0],
    )
    sol = HybridQP(asm).solve(q, v, cmd)
    # the exact penalty (linear weight 1e3 > the soft demand's multiplier 2 * 5) keeps lam >= 0 exactly
    assert sol.surface_forces[0] >= -1e-9
    assert sol.slacks["unilateral"][0] <= 1e-9


def point_grasp_box():
    """two_arms_box with point grasps (force only), their frames' z axes the box's outward normals."""
    base = two_arms_box(7)
    grasps = [Grasp(g.arm, g.placement, kind="point") for g in base.grasps]
    return Assembly(base.arms, base.obj, grasps)


@pytest.mark.parametrize("mu", [0.8, 0.0])
def test_friction_pyramid_on_point_grasps(mu):
    asm = point_grasp_box()
    q = asm.project(
        asm.configuration({"left": (0.0, 0.5, 0.0, -1.3, 0.0, 0.8, 0.0), "right": (0.0, 0.5, 0.0, -1.3, 0.0, 0.8, 0.0)})
    )
    v = np.zeros(asm.nv)
    qp = HybridQP(asm, soft_constraints=SoftConstraints(friction=FrictionPyramid(mu)))
    cmd = Command(tasks=(ObjectAccelerationTask(np.zeros(6), rows=(0, 1, 2), hard=True), posture_task(asm, q, v, q)))
    sol = qp.solve(q, v, cmd)
    data = asm.create_data()
    pin.framesForwardKinematics(asm.model, data, q)
    total_z = 0.0
    for b in asm.constraint_blocks:
        f = sol.lam[b.rows]
        R = data.oMf[b.frame_a].rotation
        n_in = -R[:, 2]
        fn, ft = f @ n_in, np.hypot(f @ R[:, 0], f @ R[:, 1])
        total_z += f[2]
        if mu > 0:  # the squeeze needed for friction is an internal force: feasible, no slack
            assert fn >= -1e-9 and abs(f @ R[:, 0]) <= mu * fn + 1e-7 and abs(f @ R[:, 1]) <= mu * fn + 1e-7
            assert ft > 0
    assert total_z == pytest.approx(2.0 * 9.81, rel=1e-9)  # the object is held, whatever friction allows
    if mu > 0:
        assert sol.max_slack <= 1e-9
    else:  # no friction cannot hold a box between two point contacts: still a solution, with the slack
        assert sol.slacks["friction"].max() > 1.0


def test_planar_point_grasps_hold_a_box_with_friction():
    """Two planar 2-link arms squeeze a box between point contacts (planar friction rows, planar object task)."""
    arms = [
        Arm(planar_two_link(), "left", pin.SE3(np.eye(3), np.array([-1.0, 0.0, 0.0]))),
        Arm(planar_two_link(), "right", pin.SE3(pin.utils.rotate("z", np.pi), np.array([1.0, 0.0, 0.0]))),
    ]
    box = RigidObject(1.0, np.diag([0.0, 0.0, 0.02]), planar=True)
    # planar convention: the grasp frame's x axis is the box's outward normal
    grasps = [
        Grasp("left", pin.SE3(pin.utils.rotate("z", np.pi), np.array([-0.2, 0.0, 0.0])), "point"),
        Grasp("right", pin.SE3(np.eye(3), np.array([0.2, 0.0, 0.0])), "point"),
    ]
    asm = Assembly(arms, box, grasps)
    q = asm.project(
        asm.configuration({"left": (0.6, -1.4), "right": (-0.6, 1.4)}, object_pose=np.array([0.0, 0.3, 0.0]))
    )
    v = np.zeros(asm.nv)
    mu = 0.6
    qp = HybridQP(asm, soft_constraints=SoftConstraints(friction=FrictionPyramid(mu)))
    sol = qp.solve(q, v, Command(tasks=(ObjectAccelerationTask(np.zeros(3), hard=True),)))
    f_left, f_right = sol.grasp_wrenches["left"], sol.grasp_wrenches["right"]
    assert f_left[1] + f_right[1] == pytest.approx(1.0 * 9.8, rel=1e-9)  # planar_two_link's g is 9.8
    assert f_left[0] > 0 and f_right[0] < 0  # both push into the box
    for f in (f_left, f_right):
        assert abs(f[1]) <= mu * abs(f[0]) + 1e-7
    assert sol.max_slack <= 1e-9


def test_partial_posture_task_leaves_the_other_arm_to_the_null_space_regularizer():
    asm = two_arms_box(7)
    q = two_arms_box_q(asm)
    v = random_state(asm, q, 8)
    a = np.array([0.1, 0.0, 0.3, -0.2, 0.1, 0.0])
    left = tuple(f"left/joint{k}" for k in range(1, 8))
    cmd = Command(
        tasks=(ObjectAccelerationTask(a, hard=True), JointAccelerationTask(np.full(7, 0.2), joints=left, weight=1e-2))
    )
    sol = HybridQP(asm).solve(q, v, cmd)
    r = asm.grasp_offsets(asm.create_data(), q)
    F_ref = distribute(required_resultant(asm, q, v, a), grasp_matrix(r))
    np.testing.assert_allclose(sol.F_s, F_ref, atol=1e-8)
    # the right arm's self-motion is the minimum-norm one: qdd_right is orthogonal to its tool Jacobian's null space
    J, _ = constraint_terms(asm, asm.create_data(), q, v)
    Jr = J[6:12, 7:14]
    N = np.linalg.svd(Jr)[2][6:].T
    np.testing.assert_allclose(N.T @ sol.qdd[7:14], 0.0, atol=1e-8)


def test_internal_force_bounds_conflicting_with_the_limits_report_the_slack():
    asm, q, v, _, limits, *_, cmd = limit_case()
    bounds = InternalForceBounds(np.zeros(12), np.zeros(12))  # no internal force at all
    free = HybridQP(asm, torque_limits=limits).solve(q, v, cmd)
    assert np.abs(free.internal_force()).max() > 1e-3  # the weak arm needs the internal wrenches
    sol = HybridQP(asm, torque_limits=limits, soft_constraints=SoftConstraints(internal_force=bounds)).solve(q, v, cmd)
    assert sol.slacks["internal_force"].max() > 1e-6
    assert np.all(np.abs(sol.tau) <= limits + 1e-8)  # the hard limits still hold


def test_torque_metric_makes_a_weaker_arm_carry_less():
    asm = two_arms_box(7)
    q = two_arms_box_q(asm)
    v = np.zeros(asm.nv)
    limits = asm.effort_limits().copy()
    limits[7:] *= 0.5
    cmd = Command(tasks=(ObjectAccelerationTask(np.zeros(6), hard=True),))
    pinv = HybridQP(asm, torque_limits=limits, load_sharing="pinv").solve(q, v, cmd)
    torque = HybridQP(asm, torque_limits=limits, load_sharing="torque").solve(q, v, cmd)
    lift = 2.0 * 9.81
    assert pinv.grasp_wrenches["right"][2] == pytest.approx(lift / 2, rel=1e-6)  # symmetric scene: half each
    assert torque.grasp_wrenches["right"][2] < pinv.grasp_wrenches["right"][2]
    assert torque.grasp_wrenches["left"][2] > pinv.grasp_wrenches["left"][2]
    assert torque.grasp_wrenches["left"][2] + torque.grasp_wrenches["right"][2] == pytest.approx(lift, rel=1e-9)
    # and the metric is what it says: sum (tau / tau_max)^2 is lower than for the pinv split
    assert np.sum((torque.tau / limits) ** 2) < np.sum((pinv.tau / limits) ** 2)


# --------------------------------------------------------------------------- torque-level commands: exact


def test_free_arm_torque_target_is_exact_and_matches_forward_dynamics():
    asm = Assembly([Arm(spatial_arm(7), "arm")])
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, 7)
    v = rng.uniform(-1, 1, 7)
    tau_star = rng.uniform(-20, 20, 7)
    # joint limits off: these torques give the light wrist -3.6e4 rad/s^2, past its 3.14 rad/s in 62 us
    sol = HybridQP(asm, joint_limits=False).solve(q, v, Command(tau=tau_star))
    np.testing.assert_allclose(sol.tau, tau_star, atol=1e-9)
    qdd_ref = pin.aba(asm.model, asm.create_data(), q, v, tau_star)
    np.testing.assert_allclose(sol.qdd, qdd_ref, atol=1e-8 * (1 + np.abs(qdd_ref).max()))
    assert qdd_ref[6] < -3e4 and "arm/joint7" in HybridQP(asm).solve(q, v, Command(tau=tau_star)).active_joint_limits


def test_arm_on_a_wall_torque_target_matches_constrained_dynamics():
    asm = planar_two_link_on_wall()
    q = wall_q()
    v = asm.project_velocity(q, np.array([0.4, -0.3]))
    data = asm.create_data()
    M = mass_matrix(asm.model, data, q)
    h = nonlinear_effects(asm.model, data, q, v)
    J, drift = constraint_terms(asm, asm.create_data(), q, v)
    # press into the wall: the tip pushes along -n with 10 N on top of gravity compensation
    tau_star = h + J[0] * (-10.0)
    K = np.block([[M, -J.T], [J, np.zeros((1, 1))]])
    qdd_lam = np.linalg.solve(K, np.concatenate([tau_star - h, -drift]))
    assert qdd_lam[-1] > 0  # pressing, so the unilateral soft row is inactive
    sol = HybridQP(asm).solve(q, v, Command(tau=tau_star))
    np.testing.assert_allclose(sol.tau, tau_star, atol=1e-9)
    np.testing.assert_allclose(sol.qdd, qdd_lam[:2], atol=1e-8)
    np.testing.assert_allclose(sol.surface_forces, qdd_lam[2:], atol=1e-8)


def test_wall_tangent_task_and_force_target_are_realized():
    """Seed Part II: position control along the wall (tool y) and a normal force, both hard."""
    asm = planar_two_link_on_wall()
    q = wall_q()
    v = asm.project_velocity(q, np.array([0.4, -0.3]))
    cmd = Command(
        tasks=(FrameAccelerationTask("arm/tool", np.array([0.0, 0.7, 0, 0, 0, 0]), rows=(1,), hard=True),),
        lam=[12.0],
        lam_hard=True,
    )
    sol = HybridQP(asm).solve(q, v, cmd)
    data = asm.create_data()
    pin.forwardKinematics(asm.model, data, q, v, sol.qdd)
    pin.updateFramePlacements(asm.model, data)
    acc = pin.getFrameClassicalAcceleration(asm.model, data, asm.model.getFrameId("arm/tool"), LWA).linear
    assert acc[1] == pytest.approx(0.7, abs=1e-9)
    assert sol.surface_forces[0] == pytest.approx(12.0, abs=1e-9)
    # the torques reproduce qdd and lam through the dynamics M qdd + h = tau + J^T lam
    M = mass_matrix(asm.model, data, q)
    h = nonlinear_effects(asm.model, data, q, v)
    J, _ = constraint_terms(asm, asm.create_data(), q, v)
    np.testing.assert_allclose(M @ sol.qdd + h, sol.tau + J.T @ sol.lam, atol=1e-9)


# --------------------------------------------------------------------------- the unchecked fast path


def planar_point_box():
    arms = [
        Arm(planar_two_link(), "left", pin.SE3(np.eye(3), np.array([-1.0, 0.0, 0.0]))),
        Arm(planar_two_link(), "right", pin.SE3(pin.utils.rotate("z", np.pi), np.array([1.0, 0.0, 0.0]))),
    ]
    box = RigidObject(1.0, np.diag([0.0, 0.0, 0.02]), planar=True)
    grasps = [Grasp("left", np.array([-0.2, 0.0, 0.0]), "point"), Grasp("right", np.array([0.2, 0.0, 0.0]), "point")]
    asm = Assembly(arms, box, grasps)
    q0 = asm.configuration(
        {"left": (0.6, -1.4), "right": (-0.6, 1.4)}, object_pose=pin.SE3(np.eye(3), np.array([0.0, 0.3, 0.0]))
    )
    return asm, asm.project(q0)


def sphere_contact_box():
    base = two_arms_box(7)
    sphere = Sphere([0.0, 0.0, -1.0], 1.2)
    return Assembly(base.arms, base.obj, base.grasps, [Contact(sphere, "object", np.array([0.0, 0.0, -0.1]))])


@pytest.mark.parametrize("scene", ["table", "three", "wall", "planar_points", "sphere", "points"])
def test_fast_constraint_terms_equal_formulations(scene):
    if scene == "table":
        asm = two_arms_box_on_table(7)
        q = two_arms_box_q(asm)
    elif scene == "three":
        asm = three_arms_object()
        q = asm.configuration({f"arm{k}": (0.0, 0.6, 0.0, -1.2, 0.0, 0.9, 0.0) for k in range(3)})
    elif scene == "wall":
        asm = planar_two_link_on_wall()
        q = wall_q()
    elif scene == "planar_points":
        asm, q = planar_point_box()
    elif scene == "sphere":
        asm = sphere_contact_box()
        q = asm.configuration(
            {"left": (0.0, 0.5, 0.0, -1.3, 0.0, 0.8, 0.0), "right": (0.0, 0.5, 0.0, -1.3, 0.0, 0.8, 0.0)}
        )
    else:
        asm = point_grasp_box()
        q = asm.configuration(
            {"left": (0.0, 0.5, 0.0, -1.3, 0.0, 0.8, 0.0), "right": (0.0, 0.5, 0.0, -1.3, 0.0, 0.8, 0.0)}
        )
    rng = np.random.default_rng(7)
    q = pin.integrate(asm.model, q, 0.05 * rng.standard_normal(asm.nv))  # off the manifold on purpose
    v = rng.standard_normal(asm.nv)
    qp = HybridQP(asm)
    J, drift = qp.constraint_terms(q, v)
    J_ref, drift_ref = constraint_terms(asm, asm.create_data(), q, v)
    np.testing.assert_allclose(J, J_ref, atol=1e-12)
    np.testing.assert_allclose(drift, drift_ref, atol=1e-11)
    np.testing.assert_allclose(qp.constraint_residual(q), constraint_residual(asm, asm.create_data(), q), atol=1e-12)
    if asm.grasps:  # the grasp offsets the Solution reports, read off J_c
        qp.constraint_terms(q, v)
        np.testing.assert_allclose(qp.context.grasp_offsets, asm.grasp_offsets(asm.create_data(), q), atol=1e-12)


def test_baumgarte_stabilization_acts_on_the_residual():
    asm = two_arms_box(7)
    q = two_arms_box_q(asm)
    rng = np.random.default_rng(3)
    q_off = pin.integrate(asm.model, q, 1e-3 * rng.standard_normal(asm.nv))
    v = random_state(asm, q, 5)
    kp, kd = 100.0, 20.0
    cmd = Command(tasks=(ObjectAccelerationTask(np.zeros(6), hard=True), posture_task(asm, q_off, v, q)))
    sol = HybridQP(asm, baumgarte=(kp, kd)).solve(q_off, v, cmd)
    J, drift = constraint_terms(asm, asm.create_data(), q_off, v)
    phi = constraint_residual(asm, asm.create_data(), q_off)
    np.testing.assert_allclose(J @ sol.qdd, -drift - kd * (J @ v) - kp * phi, atol=1e-8)
    plain = HybridQP(asm).solve(q_off, v, cmd)
    np.testing.assert_allclose(J @ plain.qdd, -drift, atol=1e-8)


# --------------------------------------------------------------------------- errors and validation


def test_a_hard_demand_beyond_the_limits_raises_qpsolveerror_with_the_problem():
    asm = two_arms_box(7)
    q = two_arms_box_q(asm)
    qp = HybridQP(asm, torque_limits=1.0)  # 1 N m cannot hold two arms and a box
    with pytest.raises(QPSolveError) as exc:
        qp.solve(q, np.zeros(asm.nv), Command(tasks=(ObjectAccelerationTask(np.zeros(6), hard=True),)))
    assert exc.value.problem.n == qp.nz
    assert exc.value.solver == "daqp"
    assert "infeasible" in exc.value.status


def test_state_and_command_are_checked():
    asm = two_arms_box_on_table(7)
    q = two_arms_box_q(asm)
    v = np.zeros(asm.nv)
    qp = HybridQP(asm)
    bad_q = q.copy()
    bad_q[3] = np.nan
    with pytest.raises(NonFiniteError, match=r"q contains NaN or inf at indices \[3\]"):
        qp.solve(bad_q, v, Command())
    with pytest.raises(ShapeError, match=r"v must have shape \(20,\)"):
        qp.solve(q, np.zeros(3), Command())
    with pytest.raises(ShapeError, match="Command lam must have 1 entries"):
        qp.solve(q, v, Command(lam=[1.0, 2.0]))
    with pytest.raises(ShapeError, match="Command tau"):
        qp.solve(q, v, Command(tau=np.zeros(3)))
    with pytest.raises(ShapeError, match="6 entries here"):
        qp.solve(q, v, Command(tasks=(ObjectAccelerationTask(np.zeros(3)),)))
    with pytest.raises(UnknownNameError, match="frame 'nope'"):
        qp.solve(q, v, Command(tasks=(FrameAccelerationTask("nope", np.zeros(6)),)))
    with pytest.raises(UnknownNameError, match="joint 'nope'"):
        qp.solve(q, v, Command(tasks=(JointAccelerationTask(np.zeros(1), joints=("nope",)),)))
    with pytest.raises(ParameterError, match="needs a Command"):
        qp.solve(q, v, "go")  # type: ignore[arg-type]


def test_command_and_task_validation_messages():
    with pytest.raises(ParameterError, match="AccelerationTask instances"):
        Command(tasks=("task",))  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="lam_weight must be a finite number >= 0"):
        Command(lam=[1.0], lam_weight=-1.0)
    with pytest.raises(ParameterError, match="lam_hard=True needs lam"):
        Command(lam_hard=True)
    with pytest.raises(NonFiniteError):
        Command(tau=[np.inf])
    with pytest.raises(ShapeError, match="6 \\(spatial\\) or 3 \\(planar\\)"):
        ObjectAccelerationTask(np.zeros(4))
    with pytest.raises(ParameterError, match=r"distinct integers in 0\.\.5"):
        ObjectAccelerationTask(np.zeros(6), rows=(0, 0))
    with pytest.raises(ShapeError, match="weight has 2 entries but the task has 6 rows"):
        ObjectAccelerationTask(np.zeros(6), weight=[1.0, 2.0])
    with pytest.raises(ShapeError, match=r"shape \(k, 6\)"):
        FrameAccelerationTask("tool", np.zeros(6), rows=np.ones((2, 5)))
    with pytest.raises(ParameterError, match="joint names"):
        JointAccelerationTask(np.zeros(1), joints=(1,))  # type: ignore[arg-type]


def test_hybridqp_options_are_checked():
    asm = two_arms_box(7)
    with pytest.raises(UnknownNameError, match="load-sharing metric 'nope'"):
        HybridQP(asm, load_sharing="nope")
    with pytest.raises(ParameterError, match="needs W"):
        HybridQP(asm, load_sharing="weighted")
    with pytest.raises(ParameterError, match=r"W must be \(12, 12\)"):
        HybridQP(asm, load_sharing=LoadSharing("weighted", W=np.eye(3)))
    with pytest.raises(ParameterError, match="tau_min < tau_max"):
        HybridQP(asm, torque_limits=(np.ones(14), np.ones(14)))
    with pytest.raises(ShapeError, match=r"torque_limits must be a scalar or have shape \(14,\)"):
        HybridQP(asm, torque_limits=np.ones(3))
    with pytest.raises(ParameterError, match="baumgarte gains"):
        HybridQP(asm, baumgarte=(-1.0, 0.0))
    with pytest.raises(UnknownNameError, match="elimination 'fast'"):
        HybridQP(asm, elimination="fast")
    with pytest.raises(QPHybridError, match="is not available"):
        HybridQP(asm, solver="nosuchsolver")
    with pytest.raises(ParameterError, match=r"Weights\.slack"):
        Weights(slack=0.0)
    with pytest.raises(ParameterError, match="finite, nonzero torque limits"):
        HybridQP(asm, load_sharing="torque", torque_limits=(np.full(14, -np.inf), np.full(14, np.inf)))
    with pytest.raises(ShapeError, match="InternalForceBounds must have 12 entries"):
        HybridQP(asm, soft_constraints=SoftConstraints(internal_force=InternalForceBounds(np.zeros(3), np.ones(3))))


def test_solution_reports_the_run():
    asm = two_arms_box_on_table(7)
    q = two_arms_box_q(asm)
    v = np.zeros(asm.nv)
    qp = HybridQP(asm)
    cmd = Command(tasks=(ObjectAccelerationTask(np.zeros(6), rows=TABLE_ROWS), posture_task(asm, q, v, q)), lam=[10.0])
    sol = qp.solve(q, v, cmd)
    assert sol.solver == "daqp" and sol.status == "optimal"
    assert 0 < sol.solve_time < sol.step_time
    assert set(sol.grasp_wrenches) == {"left", "right"} and sol.grasp_wrenches["left"].shape == (6,)
    assert sol.surface_forces.shape == (1,)
    assert len(sol.joint_names) == 14 and sol.joint_names[0] == "left/joint1"
    assert qp.elimination == "reduced"
    assert qp.last_problem is not None and qp.last_problem.n == qp.nz + 5  # 5 residuals of the soft object task
    np.testing.assert_allclose(sol.grasp_matrix(), grasp_matrix(asm.grasp_offsets(asm.create_data(), q)), atol=1e-12)
    # a second step reuses the layout and the persistent solver, and gives the same answer
    again = qp.solve(q, v, cmd)
    np.testing.assert_allclose(again.tau, sol.tau, atol=1e-10)


def test_torque_limits_take_one_form_a_tuple_is_per_joint_symmetric():
    """Issue: a tuple of two on a 2-joint arm was read as the box [30, 40]; it is +-30, +-40 (one documented form)."""
    asm = planar_two_link_on_wall()
    qp = HybridQP(asm, torque_limits=(30.0, 40.0))
    np.testing.assert_array_equal(qp.tau_lo, [-30.0, -40.0])
    np.testing.assert_array_equal(qp.tau_hi, [30.0, 40.0])
    np.testing.assert_array_equal(HybridQP(asm, torque_limits=[30.0, 40.0]).tau_hi, qp.tau_hi)
    box = HybridQP(asm, torque_limits={"lower": [-10.0, -5.0], "upper": [30.0, 40.0]})
    np.testing.assert_array_equal(box.tau_lo, [-10.0, -5.0])
    with pytest.raises(ParameterError, match=r"symmetric torque_limits must be >= 0"):
        HybridQP(asm, torque_limits=(-30.0, 40.0))
