"""The compiled kernels and caches of the step's plumbing, each against the formula it replaces.

Every expected value is written out here with NumPy or Pinocchio: the posture target
``kp (q_ref - q) - kd qd`` with ``pin.difference`` (``docs/qp.md``, the null-space posture), the
posture cost on the arm block of ``z``, the hard surface-force rows ``lam_s = lam*`` (seed Part II
eq 31) with their augmented gradient, the step record by keyword, the slack columns of a layout.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qphybrid.assembler import _arm_cost
from qphybrid.controller import _flat_actuated, _posture_into
from qphybrid.qp import HybridQP, posture_task
from qphybrid.record import StepRecord
from qphybrid.terms.forces import _surface_targets
from tests.scenes import planar_two_link_on_wall, three_arms_object, two_arms_box, two_arms_box_on_table

RNG = np.random.default_rng(20261221)


def close(a, b):
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * (1.0 + (np.abs(b).max() if np.size(b) else 0.0)))


# --------------------------------------------------------------------------- the posture target


@pytest.mark.parametrize("make", [two_arms_box, two_arms_box_on_table, three_arms_object, planar_two_link_on_wall])
def test_posture_target_equals_pin_difference(make):
    asm = make()
    na = asm.n_actuated
    assert _flat_actuated(asm.model, na)  # revolute arms (and a free-flyer object after them)
    for _ in range(5):
        q = pin.randomConfiguration(asm.model, -np.ones(asm.nq), np.ones(asm.nq))
        q_ref = pin.randomConfiguration(asm.model, -np.ones(asm.nq), np.ones(asm.nq))
        v = RNG.standard_normal(asm.nv)
        kp, kd = float(RNG.uniform(0, 50)), float(RNG.uniform(0, 20))
        expected = kp * pin.difference(asm.model, q, q_ref)[asm.actuated_v] - kd * v[asm.actuated_v]
        got = np.full(na, np.nan)
        _posture_into(q, v, q_ref, kp, kd, got)  # every entry written
        close(got, expected)
    empty = np.empty(0)
    _posture_into(q, v, q_ref, kp, kd, empty)  # no actuated joint: nothing to write
    assert empty.shape == (0,)


def _model(*joints):
    model = pin.Model()
    parent = 0
    for k, jm in enumerate(joints):
        parent = model.addJoint(parent, jm, pin.SE3.Identity(), f"j{k}")
        model.appendBodyToJoint(parent, pin.Inertia.Random(), pin.SE3.Identity())
    return model


def test_flat_actuated_refuses_joints_whose_difference_is_not_a_subtraction():
    assert _flat_actuated(_model(pin.JointModelRZ(), pin.JointModelPX()), 2)
    assert _flat_actuated(_model(pin.JointModelRZ(), pin.JointModelRUBZ()), 1)  # the unbounded one is not actuated
    assert not _flat_actuated(_model(pin.JointModelRZ(), pin.JointModelRUBZ()), 2)  # q = (cos, sin)
    assert not _flat_actuated(_model(pin.JointModelRUBZ(), pin.JointModelRZ()), 2)  # idx_q != idx_v after it
    assert not _flat_actuated(_model(pin.JointModelSpherical()), 3)  # a quaternion
    assert not _flat_actuated(_model(pin.JointModelFreeFlyer(), pin.JointModelRZ()), 6)


def _cooperative():
    """The cooperative scenario's controller (two 7-DoF arms slide a box on a table) and its plant."""
    from sim.bench_steps import SCENARIOS

    ctrl, plant, _ = SCENARIOS["cooperative"]()
    return ctrl.assembly, ctrl, plant


def test_controller_posture_matches_posture_task():
    asm, ctrl, _ = _cooperative()
    assert ctrl.posture is not None and ctrl._flat_arms
    q0 = pin.neutral(asm.model)
    q = pin.randomConfiguration(asm.model, -np.ones(asm.nq), np.ones(asm.nq))
    v = RNG.standard_normal(asm.nv)
    ctrl._q_ref = q0.copy()
    (task,) = ctrl._posture(q, v)
    p = ctrl.posture
    ref = posture_task(asm, q, v, q0, kp=p.kp, kd=p.kd, weight=p.weight)
    close(task.target, ref.target)
    assert task.weight == ref.weight and not task.hard and task.joints is None
    ctrl._flat_arms = False  # the general path (pin.difference) gives the same target
    (general,) = ctrl._posture(q, v)
    close(general.target, task.target)


# --------------------------------------------------------------------------- the Writer's posture cost


@pytest.mark.parametrize("k", [0, 1, 7, 14])
def test_arm_cost_equals_numpy(k):
    nz = k + 5
    P = RNG.standard_normal((nz, nz))
    q = RNG.standard_normal(nz)
    target = RNG.standard_normal(k)
    w2 = float(RNG.uniform(0, 1))
    P_ref, q_ref = P.copy(), q.copy()
    P_ref[np.arange(k), np.arange(k)] += w2
    q_ref[:k] -= w2 * target
    diag = P.reshape(-1)[:: nz + 1]  # the strided view the layout hands its writers
    _arm_cost(diag, q, w2, target)
    close(P, P_ref)
    close(q, q_ref)


def _posture_writer(qp):
    lay = qp._last
    for term, w in zip(lay.terms, lay.writers, strict=True):
        if getattr(term, "kind", None) == "diag":
            return lay, w
    raise AssertionError("no posture task in the layout")


def test_cost_columns_scalar_and_vector_weights_agree():
    """The compiled posture path (a scalar weight) against the NumPy one (the same weight as a vector)."""
    asm = two_arms_box()
    qp = HybridQP(asm, load_sharing="inertia")
    from qphybrid.qp import Command, JointAccelerationTask
    from tests.scenes import two_arms_box_q

    q = two_arms_box_q(asm)
    target = RNG.standard_normal(asm.n_actuated)
    cmd = Command(tasks=(JointAccelerationTask(target, weight=1e-3),))
    qp.solve(q, np.zeros(asm.nv), cmd)
    lay, w = _posture_writer(qp)
    cols = qp.context.joint_columns(None)
    lay.begin()
    w.cost_columns(cols, target, 1e-3)
    P1, q1 = lay.problem.P.copy(), lay.problem.q.copy()
    lay.begin()
    w.cost_columns(cols, target, np.full(cols.size, 1e-3))
    close(P1, lay.problem.P)
    close(q1, lay.problem.q)
    lay.begin()
    P0, q0 = lay.problem.P.copy(), lay.problem.q.copy()
    n = cols.size
    P0[np.arange(n), np.arange(n)] += 2e-3
    q0[:n] -= 2e-3 * target
    close(P1, P0)
    close(q1, q0)


# --------------------------------------------------------------------------- the hard surface forces


@pytest.mark.parametrize(("n", "c"), [(1, 2e-2), (3, 1.0), (2, 0.0), (0, 1.0)])
def test_surface_targets_equal_numpy(n, c):
    nz = 12
    cols = RNG.choice(nz, size=n, replace=False).astype(np.intp)
    lam_t = RNG.standard_normal(n)
    b = np.full(n, np.nan)
    q = RNG.standard_normal(nz)
    q_ref = q.copy()
    if c:
        q_ref[cols] -= c * lam_t
    _surface_targets(b, q, cols, c, lam_t)
    close(b, lam_t)
    close(q, q_ref)


def test_surface_force_rows_of_a_solved_step():
    """The hard surface rows and the augmented gradient in the assembled QP of the table scene."""
    from qphybrid.qp import Command, ObjectAccelerationTask
    from qphybrid.terms import SurfaceForce
    from tests.scenes import two_arms_box_q

    asm = two_arms_box_on_table()
    qp = HybridQP(asm, load_sharing="inertia")
    q = two_arms_box_q(asm)
    lam_t = np.array([7.5])
    cmd = Command(tasks=(ObjectAccelerationTask(np.zeros(6)),), lam=lam_t, lam_hard=True)
    qp.solve(q, np.zeros(asm.nv), cmd)
    lay = qp._last
    (k,) = [i for i, t in enumerate(lay.terms) if isinstance(t, SurfaceForce)]
    term, w = lay.terms[k], lay.writers[k]
    assert term.hard and term.rho > 0
    lay.begin()
    q_before = lay.problem.q.copy()
    term.fill(w, qp.context, cmd)
    close(w.b, lam_t)
    expected = q_before.copy()
    expected[term.cols] -= 2.0 * term.rho * lam_t
    close(lay.problem.q, expected)
    assert np.isclose(qp.solve(q, np.zeros(asm.nv), cmd).surface_forces, lam_t).all()


# --------------------------------------------------------------------------- the record and the slack columns


def test_step_record_is_the_keyword_record():
    _, ctrl, plant = _cooperative()
    s = plant.state
    rec = ctrl.step(s.t, s, forces=plant)
    assert ctrl.history[-1] is rec
    sol = ctrl.qp.solve_step(ctrl.last_command)
    d = ctrl.law.update(s.t, ctrl.qp.context, ctrl.mode)
    got = ctrl._record(s.t, rec.mode, d, sol)
    expected = StepRecord(
        t=s.t,
        tau=sol.tau,
        mode=rec.mode,
        tau_target=d.tau,
        xdd_t_star=d.xdd_t,
        lam_star=d.lam,
        f_int_star=d.f_int,
        error=d.error,
        sliding=d.sliding,
        estimate=d.estimate,
        force_error=d.force_error,
        qdd=sol.qdd,
        lam=sol.lam,
        grasp_wrenches=sol.grasp_wrenches,
        surface_forces=sol.surface_forces,
        limit_active=sol.limit_active,
        active_limits=sol.active_limits,
        joint_limit_active=sol.joint_limit_active,
        active_joint_limits=sol.active_joint_limits,
        slacks=sol.slacks,
        max_slack=sol.max_slack,
        solve_time=sol.solve_time,
        step_time=sol.step_time,
        status=sol.status,
        signals=d.signals,
    )
    assert type(got) is StepRecord and len(got) == len(StepRecord._fields)
    for name in StepRecord._fields:
        assert getattr(got, name) is getattr(expected, name) or getattr(got, name) == getattr(expected, name), name


def test_slack_columns_are_the_soft_groups_in_z():
    asm = two_arms_box_on_table()
    qp = HybridQP(asm, load_sharing="inertia")
    from qphybrid.qp import Command, ObjectAccelerationTask
    from tests.scenes import two_arms_box_q

    q = two_arms_box_q(asm)
    sol = qp.solve(q, np.zeros(asm.nv), Command(tasks=(ObjectAccelerationTask(np.zeros(6)),), lam=np.array([5.0])))
    lay = qp._last
    assert lay.soft_groups  # the unilateral row at least
    assert [n for n, _ in lay.slack_columns] == [n for n, _ in lay.soft_groups]
    x = sol.result.x
    for name, sl in lay.soft_groups:
        np.testing.assert_array_equal(sol.slacks[name], x[lay.nz0 + sl.start : lay.nz0 + sl.stop])


# --------------------------------------------------------------------------- the state check


@pytest.mark.parametrize(("nq", "nv"), [(21, 20), (2, 2), (3, 0), (0, 0)])
def test_finite_pair_equals_isfinite(nq, nv):
    from qphybrid._checks import _finite_pair

    q, v = RNG.standard_normal(nq), RNG.standard_normal(nv)
    assert _finite_pair(q, v) == (np.isfinite(q).all() and np.isfinite(v).all())
    big = np.full(nq, 1e200)  # finite, though its squared norm overflows
    assert _finite_pair(big, v)
    for bad in (np.nan, np.inf, -np.inf):
        for a, b in ((q, v), (v, q)):
            if a.size:
                a2 = a.copy()
                a2[-1] = bad
                assert not _finite_pair(a2, b) and not _finite_pair(b, a2)
    assert _finite_pair(q[::2], v[::-1]) == (np.isfinite(q).all() and np.isfinite(v).all())  # strided views


def test_states_accepts_and_refuses_as_before():
    from formulations.errors import NonFiniteError, ShapeError
    from qphybrid._checks import _states

    q, v = RNG.standard_normal(4), RNG.standard_normal(3)
    qa, va = _states(q, v, 4, 3)
    assert qa is q and va is v
    qa, va = _states(q.tolist(), v.astype(np.float32), 4, 3)
    np.testing.assert_array_equal(qa, q)
    np.testing.assert_array_equal(va, v.astype(np.float32).astype(float))
    np.testing.assert_array_equal(_states(np.full(4, 1e200), v, 4, 3)[0], np.full(4, 1e200))
    q[1] = np.nan
    with pytest.raises(NonFiniteError, match=r"q contains NaN or inf at indices \[1\]"):
        _states(q, v, 4, 3)
    v[2] = np.inf
    with pytest.raises(NonFiniteError, match=r"v contains NaN or inf at indices \[2\]"):
        _states(np.zeros(4), v, 4, 3)
    with pytest.raises(ShapeError, match=r"v must have shape \(3,\)"):
        _states(np.zeros(4), np.zeros(2), 4, 3)


# --------------------------------------------------------------------------- the torque box rows


@pytest.mark.parametrize("elimination", ["reduced", "torques", "none"])
@pytest.mark.parametrize("make", [two_arms_box, planar_two_link_on_wall])
def test_torque_box_rows_equal_numpy(make, elimination):
    """``lo <= tau <= hi`` through the elimination: rows ``[M_a, -J_a^T]`` and sides ``lo - h_a``, ``hi - h_a``."""
    from qphybrid.qp import Command, JointAccelerationTask
    from qphybrid.terms import TorqueBox
    from tests.scenes import two_arms_box_q, wall_q

    asm = make()
    qp = HybridQP(asm, elimination=elimination)
    q = two_arms_box_q(asm) if asm.n_constraints > 1 else wall_q()
    na = asm.n_actuated
    qp.solve(q, RNG.standard_normal(asm.nv), Command(tasks=(JointAccelerationTask(np.zeros(na)),)))
    lay, elim = qp._last, qp.elim
    (k,) = [i for i, t in enumerate(lay.terms) if isinstance(t, TorqueBox)]
    w = lay.writers[k]
    lo, hi = RNG.standard_normal(na) - 5.0, RNG.standard_normal(na) + 5.0
    lo[0] = -0.0
    w.Gz[:] = 0.0
    w.h[:], w.hl[:] = np.nan, np.nan
    w.ineq_tau(None, lo, hi)
    A = np.zeros_like(w.Gz)
    shift = np.zeros(na)
    if elim.full:
        A[:, elim.tau] = np.eye(na)
    else:
        nq = elim.M_a.shape[1]
        A[:, :nq] = elim.M_a
        A[:, elim.lam] = -elim.J_aT
        shift -= elim.h_a
    np.testing.assert_array_equal(w.Gz, A)
    np.testing.assert_array_equal(w.hl, lo + shift)
    np.testing.assert_array_equal(w.h, hi + shift)
    # scalar sides take the general path, with the same rows
    w.Gz[:] = 0.0
    w.ineq_tau(None, -1.0, 1.0)
    np.testing.assert_array_equal(w.Gz, A)
    np.testing.assert_array_equal(w.h, 1.0 + shift)


def test_tau_box_refuses_rows_that_do_not_fit():
    from formulations.errors import ShapeError

    asm = two_arms_box()
    qp = HybridQP(asm)
    na, nz = asm.n_actuated, qp.elim.nz
    with pytest.raises(ShapeError):
        qp.elim.tau_box(np.zeros((na - 1, nz)), np.zeros(na - 1), np.ones(na - 1), np.zeros(na - 1), np.zeros(na - 1))
    with pytest.raises(ShapeError):
        qp.elim.tau_box(np.zeros((na, nz)), np.zeros(na), np.ones(na), np.zeros(na - 1), np.zeros(na))
