"""Joint limits in the per-step QP (:mod:`qphybrid.terms.joint_limits`), end to end.

Independent references:

- the closed-form solutions of the rows' binding dynamics on a one-joint double integrator
  (velocity row: ``v(t) = v_max - (v_max - v_0) exp(-t / h_v)``; position row:
  ``e'' + (1/h + 1/h_v) e' + e / (h h_v) = 0``, so ``e(t) = A exp(-t/h) + B exp(-t/h_v)``),
  integrated by the plant (RK4, exact for a double integrator under a held torque);
- the plant's joint-limit report (:mod:`sim.limits`), which knows nothing of the QP;
- a hard copy of the rows, which the solver reports infeasible where the soft rows solve.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from formulations.arms import neutral_configuration, panda7
from formulations.assembly import Arm, Assembly
from formulations.errors import ParameterError, ShapeError
from qphybrid import Command, HybridController, HybridQP, JointAccelerationTask, QPSolveError
from qphybrid.laws import NominalLaw, PolynomialTrajectory
from qphybrid.terms import JointLimitBounds, Shape
from sim.plant import Plant

V_MAX, Q_MAX, INERTIA = 2.0, 1.0, 0.5


def one_joint() -> Assembly:
    """A revolute joint about the vertical (gravity does no work): ``I qdd = tau``, limits +-1 rad, 2 rad/s."""
    model = pin.Model()
    model.gravity = pin.Motion(np.array([0.0, 0.0, -9.81]), np.zeros(3))
    jid = model.addJoint(
        0,
        pin.JointModelRZ(),
        pin.SE3.Identity(),
        "joint1",
        max_effort=np.array([1e3]),
        max_velocity=np.array([V_MAX]),
        min_config=np.array([-Q_MAX]),
        max_config=np.array([Q_MAX]),
    )
    model.appendBodyToJoint(jid, pin.Inertia(1.0, np.zeros(3), np.diag([0.1, 0.1, INERTIA])), pin.SE3.Identity())
    model.addFrame(pin.Frame("tool", jid, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    return Assembly([Arm(model, "arm")])


def push(asm, bounds, q0, v0, target, duration, dt):
    """Command ``qdd = target`` (a soft joint task) under the joint-limit rows; the plant integrates the torque."""
    qp = HybridQP(asm, joint_limits=bounds)
    plant = Plant(asm, dt)
    plant.reset(np.array([q0]), np.array([v0]))
    task = (JointAccelerationTask(np.array([target])),)
    t, q, v, active = [0.0], [q0], [v0], []
    for _ in range(round(duration / dt)):
        s = plant.state
        sol = qp.solve(s.q, s.v, Command(tasks=task))
        active.append(int(sol.joint_limit_active[0]) if sol.joint_limit_active.size else 0)
        plant.step(sol.tau)
        t.append(plant.t)
        q.append(float(plant.q[0]))
        v.append(float(plant.v[0]))
    return np.array(t), np.array(q), np.array(v), np.array(active), plant


def test_velocity_row_reaches_the_limit_as_a_first_order_lag_without_crossing():
    """|v + h_v qdd| <= v_max binding: v(t) = v_max - (v_max - v_0) exp(-t / h_v), from below."""
    h_v, dt = 0.02, 2e-4
    bounds = JointLimitBounds(one_joint().joint_limits(), horizon=0.1, velocity_horizon=h_v, margin=0.0)
    t, _, v, active, plant = push(one_joint(), bounds, -0.95, 0.5, 500.0, 0.1, dt)
    assert np.all(active == 1)  # the command (500 rad/s^2) saturates: the row binds from the first step
    ref = V_MAX - (V_MAX - 0.5) * np.exp(-t / h_v)
    assert np.max(np.abs(v - ref)) < 0.01 * (V_MAX - 0.5)  # sampling error O(dt / h_v) = 1 %
    assert v.max() < V_MAX and plant.limit_events == []


def test_position_row_stops_the_joint_at_the_limit_without_overshoot():
    """Binding position row: e(t) = A exp(-t/h) + B exp(-t/h_v), two real poles, e > 0 throughout."""
    h, h_v, dt = 0.1, 0.02, 2e-4
    e0, v0 = 0.2, 1.5  # inside the invariant set v <= e / h (1.5 <= 2)
    bounds = JointLimitBounds(one_joint().joint_limits(), horizon=h, velocity_horizon=h_v, margin=0.0)
    t, q, _, active, plant = push(one_joint(), bounds, Q_MAX - e0, v0, 50.0, 1.0, dt)
    assert np.all(active == 1)
    # A + B = e0, A / h + B / h_v = v0 (e' = -v)
    A, B = np.linalg.solve(np.array([[1.0, 1.0], [1.0 / h, 1.0 / h_v]]), np.array([e0, v0]))
    e_ref = A * np.exp(-t / h) + B * np.exp(-t / h_v)
    e = Q_MAX - q
    assert np.max(np.abs(e - e_ref)) < 0.01 * e0
    assert np.all(e > 0) and np.all(np.diff(q) >= 0)  # no overshoot: q rises monotonically to the limit
    assert e[-1] < 1e-3 * e0 and plant.limit_events == []
    *_, free = push(one_joint(), False, Q_MAX - e0, v0, 50.0, 0.2, dt)  # the same command without the rows
    assert ("position", Q_MAX) in [(ev.kind, ev.limit) for ev in free.limit_events]


def test_the_margin_moves_the_rest_point_inside():
    """With margin m the joint comes to rest at q_max - m, approached from below."""
    m, dt = 0.05, 1e-3
    bounds = JointLimitBounds(one_joint().joint_limits(), margin=m)
    _, q, _, active, _ = push(one_joint(), bounds, 0.0, 0.0, 20.0, 1.5, dt)
    assert abs(q[-1] - (Q_MAX - m)) < 1e-3 * m and q.max() < Q_MAX - m
    assert np.all(active[-100:] == 1)


def test_a_state_beyond_the_limits_solves_where_hard_rows_are_infeasible():
    """panda7 joint 4 past its upper limit, moving outwards at 1.5 v_max, 5 N m torques: soft rows solve."""
    asm = Assembly([Arm(panda7(), "arm")])
    limits = asm.joint_limits()
    q = neutral_configuration(asm.arms[0].model)
    q[3] = limits.upper[3] + 0.2
    v = np.zeros(7)
    v[3] = 1.5 * limits.velocity[3]
    cmd = Command(tau=np.zeros(7))
    sol = HybridQP(asm, torque_limits=5.0).solve(q, v, cmd)
    assert sol.status == "optimal" and np.all(np.abs(sol.tau) <= 5.0 + 1e-9)
    assert sol.slacks["joint_limits"].shape == (1,)  # one slack shared by the rows: the largest violation
    assert sol.slacks["joint_limits"][0] > 1.0 and "arm/joint4" in sol.active_joint_limits
    assert sol.tau[3] == pytest.approx(-5.0)  # it brakes joint 4 as hard as the torque box allows
    assert sol.qdd[3] < 0.0

    class HardRows(JointLimitBounds):
        def shape(self, qp, command):
            super().shape(qp, command)
            return Shape(ineq=self.size)

    with pytest.raises(QPSolveError):
        HybridQP(asm, torque_limits=5.0, joint_limits=HardRows(limits)).solve(q, v, cmd)


def reach_out(joint_limits):
    """panda7 under the nominal computed torque law: joint 4 from -1.2 to +0.3 rad (its upper limit: -0.07)."""
    asm = Assembly([Arm(panda7(), "arm")])
    q0 = neutral_configuration(asm.arms[0].model)
    q0[3] = -1.2
    q1 = q0.copy()
    q1[3] = 0.3
    traj = PolynomialTrajectory.rest_to_rest(q0, q1, 0.6)
    ctrl = HybridController(asm, NominalLaw(asm.model, traj, k_d=20.0, mu=5.0), joint_limits=joint_limits)
    plant = Plant(asm, 1e-3, q0=q0)
    for _ in range(1000):
        s = plant.state
        plant.step(ctrl.torques(s.t, s))
    return ctrl, plant


def test_a_command_beyond_the_limit_stays_inside_and_the_rows_are_reported():
    """The same run crosses joint 4's upper limit without the rows (the plant reports it) and stays inside with them."""
    ctrl, plant = reach_out(True)
    H = ctrl.history.arrays()
    upper = plant.assembly.joint_limits().upper[3]
    assert plant.limit_events == [] and plant.q[3] < upper
    assert plant.q[3] > upper - 2e-3  # it got there: at its margin of 1 mrad
    bound = H["joint_limit_active"][:, 3] == 1
    assert bound.sum() > 100 and H["slacks.joint_limits"].max() < 1e-9
    assert "arm/joint4" in {n for rec in ctrl.history for n in rec.active_joint_limits}
    free, plant_free = reach_out(False)
    crossed = {(e.kind, e.limit) for e in plant_free.limit_events if e.joint == "arm/joint4"}
    assert ("position", upper) in crossed and plant_free.q[3] > 0.25
    assert free.history[-1].joint_limit_active.size == 0 and "joint_limits" not in free.history[-1].slacks


def test_options_are_checked():
    asm = one_joint()
    with pytest.raises(ParameterError, match="joint_limits must be True, False, a JointLimits or a JointLimitBounds"):
        HybridQP(asm, joint_limits="yes")
    with pytest.raises(ParameterError, match=r"velocity_horizon must be <= horizon.*arm/joint1"):
        JointLimitBounds(asm.joint_limits(), horizon=0.01, velocity_horizon=0.02)
    with pytest.raises(ParameterError, match=r"horizon must be finite and > 0 \[s\], got \[-1.0\]"):
        JointLimitBounds(asm.joint_limits(), horizon=-1.0)
    with pytest.raises(ShapeError, match="one per joint"):
        JointLimitBounds(asm.joint_limits(), horizon=[0.1, 0.1])
    with pytest.raises(ParameterError, match=r"margin 1.5 leaves no range at \['arm/joint1'\]"):
        JointLimitBounds(asm.joint_limits(), margin=1.5)
    with pytest.raises(ParameterError, match=r"needs a formulations\.limits\.JointLimits, got dict"):
        JointLimitBounds({})
    assert math.isclose(HybridQP(asm).joint_limits.horizon[0], 0.05)


def test_a_variant_keeps_the_joint_limits_it_was_given():
    """``HybridQP.variant`` changes only what it is told: joint limits off stay off, custom ones stay."""
    asm = one_joint()
    off = HybridQP(asm, joint_limits=False).variant(elimination="none")
    assert off.joint_limits is None and off.options["elimination"] == "none"
    custom = JointLimitBounds(asm.joint_limits(), horizon=0.2)
    kept = HybridQP(asm, joint_limits=custom, torque_limits=3.0).variant(solver="quadprog")
    assert kept.joint_limits is custom and kept.options["torque_limits"] == 3.0
    assert kept.options["solver"] == "quadprog"


def slide_out_of_reach(joint_limits):
    """Two panda7 arms told to slide the box 0.5 m towards their bases: their wrists (joint 5) would cross."""
    from qphybrid import CooperativeAccelerationLaw
    from qphybrid.laws import ConstantOrientation
    from sim.scenes import two_arms_box_on_table, two_arms_box_q

    asm = two_arms_box_on_table(7, mass=2.0, arm=panda7())
    q0 = two_arms_box_q(asm)
    data = asm.create_data()
    pin.framesForwardKinematics(asm.model, data, q0)
    x_t0 = asm.contacts[0].surface.tangent_coordinates(data.oMf[asm.model.getFrameId("contact0")].translation)
    traj = PolynomialTrajectory.rest_to_rest(x_t0, x_t0 + np.array([-0.5, 0.0]), 1.4, t_start=0.1)
    law = CooperativeAccelerationLaw(
        asm,
        traj,
        orientation=ConstantOrientation(data.oMf[asm.object_frame].rotation.copy()),
        lambda_d=15.0,
        k_p=100.0,
        k_v=25.0,
        k_f=10.0,
    )
    ctrl = HybridController(asm, law, load_sharing="inertia", joint_limits=joint_limits)
    plant = Plant(asm, 1e-3, q0=q0)
    for _ in range(1600):
        s = plant.state
        plant.step(ctrl.torques(s.t, s, forces=plant))
    return ctrl, plant


@pytest.mark.slow
def test_two_panda7_arms_keep_their_limits_when_the_slide_is_out_of_reach():
    """Hard tasks that push joints through their limits: the steps go soft, the box stops short, no crossing."""
    ctrl, plant = slide_out_of_reach(True)
    H = ctrl.history.arrays()
    assert plant.limit_events == [] and plant.joint_limit_report.ok
    assert {"left/joint5", "right/joint5"} <= {n for rec in ctrl.history for n in rec.active_joint_limits}
    soft = H["mode"] == "soft"
    assert 50 < soft.sum() < 1600 and H["mode"][0] == "hard"
    assert np.linalg.norm(H["error"][-1, :2]) > 1e-3  # the box did not get there
    assert abs(plant.last_surface_forces["contact0"] - 15.0) < 0.5  # and was still pressed on the table
    free, plant_free = slide_out_of_reach(False)
    crossed = {(e.joint, e.kind) for e in plant_free.limit_events}
    assert {("left/joint5", "position"), ("right/joint5", "position")} <= crossed
    assert np.all(free.history.arrays()["mode"] == "hard")
