"""One evaluation per control step (qphybrid.context) and the QP's terms as an extension point (qphybrid.terms)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from formulations.dynamics import constraint_terms
from formulations.errors import ParameterError
from formulations.grasp import generalized_inverse, grasp_matrix, virtual_inertia
from qphybrid import Command, HybridController, HybridQP, Measurement, ObjectAccelerationTask, posture_task
from qphybrid.laws import ConstantOrientation, CooperativeAccelerationLaw, PolynomialTrajectory
from qphybrid.load_sharing import internal_projector
from qphybrid.terms import Shape, Term
from sim.scenes import two_arms_box, two_arms_box_on_table, two_arms_box_q

TABLE_ROWS = (0, 1, 3, 4, 5)


def _box_law(asm, q0):
    data = asm.create_data()
    pin.framesForwardKinematics(asm.model, data, q0)
    p = data.oMf[asm.model.getFrameId("contact0")].translation
    x_t0 = np.asarray(asm.contacts[0].surface.tangent_coordinates(p))
    traj = PolynomialTrajectory.rest_to_rest(x_t0, x_t0 + np.array([0.02, -0.01]), 0.3)
    R0 = data.oMf[asm.object_frame].rotation.copy()
    return CooperativeAccelerationLaw(
        asm, traj, orientation=ConstantOrientation(R0), lambda_d=10.0, k_p=100.0, k_v=25.0, k_f=10.0
    )


def _count_calls(monkeypatch, names) -> dict[str, int]:
    """Count the calls of the named Pinocchio functions from now on (the returned dict fills as they run)."""
    calls: dict[str, int] = {}
    for name in names:
        original = getattr(pin, name)

        def counted(*args, _name=name, _f=original, **kw):
            calls[_name] = calls.get(_name, 0) + 1
            return _f(*args, **kw)

        monkeypatch.setattr(pin, name, counted)
    return calls


def test_a_controller_step_computes_the_kinematics_once(monkeypatch):
    """The law, the tasks and the QP read one StepContext: one computeAllTerms, no other kinematics pass."""
    asm = two_arms_box_on_table(7)
    q0 = two_arms_box_q(asm)
    ctrl = HybridController(asm, _box_law(asm, q0), load_sharing="inertia")
    m = Measurement(0.0, q0, np.zeros(asm.nv), {"contact0": 10.0}, {"left": np.zeros(6), "right": np.zeros(6)})
    ctrl.torques(0.0, m)  # first step: layouts and caches
    names = ("computeAllTerms", "forwardKinematics", "framesForwardKinematics", "crba", "computeJointJacobians")
    calls = _count_calls(monkeypatch, names)
    for k in range(1, 4):
        ctrl.torques(1e-3 * k, m._replace(t=1e-3 * k))
    assert calls == {"computeAllTerms": 3}


def test_the_context_holds_the_state_terms_of_independent_references():
    """J_c, drift (formulations.dynamics), Q_s (formulations.grasp) and the projectors (qphybrid.load_sharing)."""
    asm = two_arms_box_on_table(7)
    q = two_arms_box_q(asm)
    v = asm.project_velocity(q, np.random.default_rng(4).normal(scale=0.3, size=asm.nv))
    qp = HybridQP(asm, load_sharing="inertia")
    ctx = qp.evaluate(q, v)
    J, drift = constraint_terms(asm, asm.create_data(), q, v)
    np.testing.assert_allclose(ctx.J, J, atol=1e-12)
    np.testing.assert_allclose(ctx.drift, drift, atol=1e-11)
    Q = grasp_matrix(asm.grasp_offsets(asm.create_data(), q))
    np.testing.assert_allclose(ctx.grasp_matrix, Q, atol=1e-12)
    np.testing.assert_allclose(ctx.generalized_inverse(None), np.linalg.pinv(Q), atol=1e-10)
    M = virtual_inertia(asm.grasp_offsets(asm.create_data(), q), 1.0)
    W = np.linalg.inv(M)
    np.testing.assert_allclose(ctx.generalized_inverse(W), generalized_inverse(Q, "inertia", M=M), atol=1e-10)
    np.testing.assert_allclose(ctx.internal_projector(W), internal_projector(Q, W), atol=1e-10)
    assert ctx.internal_projector(W) is ctx.internal_projector(W)  # once per step
    first = ctx.grasp_matrix
    qp.evaluate(q, v)
    assert ctx.grasp_matrix is not first  # a new step, a new evaluation


class _TighterTorques(Term):
    """A user's limit: |tau_i| <= cap on the actuated joints (a new class, no other code changed)."""

    name = "tighter_torques"

    def __init__(self, cap: float) -> None:
        self.cap = cap

    def shape(self, qp, command):
        return Shape(ineq=qp.na)

    def fill(self, w, ctx, command):
        w.ineq_tau(None, -self.cap, self.cap)


def test_a_new_limit_is_a_new_term():
    """A Term given as limits= binds like the built-in torque box with the same numbers."""
    asm = two_arms_box(7)
    q = two_arms_box_q(asm)
    v = np.zeros(asm.nv)
    cmd = Command(tasks=(ObjectAccelerationTask(np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0])), posture_task(asm, q, v, q)))
    free = HybridQP(asm, torque_limits=1e3).solve(q, v, cmd)
    cap = 0.8 * float(np.max(np.abs(free.tau)))
    builtin = HybridQP(asm, torque_limits=cap).solve(q, v, cmd)
    custom = HybridQP(asm, torque_limits=1e3, limits=[_TighterTorques(cap)]).solve(q, v, cmd)
    assert np.max(np.abs(builtin.tau)) == pytest.approx(cap, rel=1e-6)  # the cap binds
    np.testing.assert_allclose(custom.tau, builtin.tau, atol=1e-6)
    np.testing.assert_allclose(custom.qdd, builtin.qdd, atol=1e-6)
    with pytest.raises(ParameterError, match=r"limits must be qphybrid\.terms\.Term objects, got str"):
        HybridQP(asm, limits=["tau <= 5"])  # type: ignore[list-item]


@pytest.mark.parametrize("law_name", ["computed_torque", "robust_adaptive", "impedance"])
def test_a_part2_law_reads_the_contexts_dynamics_and_equals_the_law_alone(monkeypatch, law_name):
    """Through the controller a Part II law (eqs 22-27) takes ``M`` and ``h`` from the step context and
    computes only the Coriolis matrix (with the frame's kinematics) itself; its record equals the same law
    stepped alone, which computes everything (its own crba, gravity, kinematics)."""
    import sim.scenario_wall as sw

    ctrl, _, law, q0 = sw._build(law_name, "daqp")
    _, _, alone, _ = sw._build(law_name, "daqp")
    rng = np.random.default_rng(3)
    states = [(1e-3 * k, q0 + 0.01 * rng.standard_normal(q0.size), rng.standard_normal(q0.size)) for k in range(4)]
    ctrl.torques(states[0][0], Measurement(states[0][0], states[0][1], states[0][2], {"contact0": 9.0}, {}))
    alone.step(states[0][0], states[0][1], states[0][2], 9.0)
    names = ("crba", "computeGeneralizedGravity", "forwardKinematics", "updateFramePlacements")
    calls = _count_calls(monkeypatch, (*names, "computeJointJacobiansTimeVariation", "computeCoriolisMatrix"))
    records = []
    for t, q, v in states[1:]:
        ctrl.torques(t, Measurement(t, q, v, {"contact0": 9.0}, {}))
        records.append(law.signals())
    regressor = 0 if law_name == "computed_torque" else 1  # the adaptive laws' regressor (its own pass)
    assert calls == {"computeCoriolisMatrix": 3 * (1 + regressor)}
    calls.clear()
    for (t, q, v), got in zip(states[1:], records, strict=True):
        ref = alone.step(t, q, v, 9.0)
        assert got is not None and np.abs(ref.tau).max() > 1.0
        for field in ("tau", "F", "e_t", "e_force"):
            np.testing.assert_allclose(getattr(got, field), getattr(ref, field), rtol=1e-10, atol=1e-10)
    assert calls["crba"] == 3 and calls["computeGeneralizedGravity"] == 3  # alone: every term itself


def test_a_cooperative_torque_law_reads_the_contexts_dynamics_and_equals_the_law_alone(monkeypatch):
    """Through the controller the robust adaptive cooperative law (Part III eqs 24-40) takes ``M`` and ``h``
    from the step context; its record equals the same law stepped alone (its own crba and gravity)."""
    import sim.scenario_cooperative as sc

    ctrl, _, q0, _, _ = sc._build("robust_adaptive", "daqp", "inertia")
    alone = sc._build("robust_adaptive", "daqp", "inertia")[0].law
    law = ctrl.law
    rng = np.random.default_rng(4)
    asm = ctrl.assembly
    wrenches = {"left": np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3]), "right": np.array([-1.0, -2.0, 3.0, 0.0, 0.1, 0.0])}
    states = []
    for k in range(4):
        v = asm.project_velocity(q0, 0.1 * rng.standard_normal(asm.nv))
        states.append((1e-3 * k, q0, v))
    calls = _count_calls(monkeypatch, ("crba", "computeGeneralizedGravity", "computeJointJacobiansTimeVariation"))
    records = []
    for t, q, v in states:
        ctrl.torques(t, Measurement(t, q, v, {"contact0": 20.0}, wrenches))
        records.append(law.signals())
    assert calls == {}  # M and h from the context, C and the kinematics from one Coriolis pass
    for (t, q, v), got in zip(states, records, strict=True):
        ref = alone.step(t, q, v, wrenches, 20.0)
        assert got is not None and np.abs(ref.tau).max() > 1.0
        np.testing.assert_allclose(got.tau, ref.tau, rtol=1e-9, atol=1e-9)
    assert calls["crba"] == 4 and calls["computeGeneralizedGravity"] == 4  # alone: every term itself
