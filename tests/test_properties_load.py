"""Property-based invariants of ``qphybrid.distribute_load``, through its public API only.

For random payloads, object accelerations, metrics and torque limits on two arms holding a box:

- the arms' resultant about the CoM, summed here from the reported wrenches and the grasp
  offsets with ``np.cross``, equals the object wrench ``M_o a + [0; w x I w] - [m g; 0]``
  (seed Part III eqs 12-14, 27), whether or not a limit binds (the object task is hard);
- a feasible answer keeps every torque within its limit, and a joint reported binding sits at it;
  an infeasible one (the torque box softened) has a torque beyond its limit;
- with no limit binding, ``"inertia"`` has zero Erhart-Hirche internal force and equals the closed
  form ``M Q^T (Q M Q^T)^-1 F_o``, and ``"pinv"`` equals the Moore-Penrose split (``np.linalg.pinv``).
"""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from formulations.grasp import grasp_matrix, internal_force, virtual_inertia
from qphybrid import distribute_load
from sim.scenes import two_arms_box, two_arms_box_q

G = np.array([0.0, 0.0, -9.81])


@functools.cache
def scene(ndof: int, mass: float):
    asm = two_arms_box(ndof, mass=mass)
    q = two_arms_box_q(asm)
    data = asm.create_data()
    pin.framesForwardKinematics(asm.model, data, q)
    R = data.oMf[asm.object_frame].rotation
    assert asm.obj is not None
    return asm, q, asm.grasp_offsets(data, q), R @ asm.obj.inertia @ R.T


def stacked(result, asm) -> np.ndarray:
    return np.concatenate([result.wrenches[a.name] for a in asm.arms])


@settings(max_examples=25, deadline=None)
@given(
    ndof=st.sampled_from([6, 7]),
    mass=st.sampled_from([0.5, 2.0, 8.0, 30.0]),
    accel=arrays(np.float64, 6, elements=st.floats(-3.0, 3.0)),
    metric=st.sampled_from(["pinv", "inertia", "torque"]),
    limit=st.sampled_from([None, 15.0, 40.0, 1000.0]),
)
def test_distribute_load_invariants(ndof, mass, accel, metric, limit):
    asm, q, r, I_w = scene(ndof, mass)
    result = distribute_load(asm, q, object_acceleration=accel, torque_limits=limit, metric=metric, solver="quadprog")
    F = stacked(result, asm)
    # the resultant of the reported wrenches, from first principles, against the object's own dynamics (v = 0)
    force = F[0:3] + F[6:9]
    moment = np.cross(r[0], F[0:3]) + F[3:6] + np.cross(r[1], F[6:9]) + F[9:12]
    expected = np.concatenate([mass * (accel[:3] - G), I_w @ accel[3:]])
    scale = 1.0 + np.abs(expected).max()
    np.testing.assert_allclose(np.concatenate([force, moment]), expected, atol=1e-6 * scale)
    np.testing.assert_allclose(result.resultant, expected, atol=1e-6 * scale)
    # limits
    upper = asm.effort_limits() if limit is None else np.full(asm.n_actuated, limit)
    if not result.feasible:  # the torque box was softened: some torque must exceed its limit
        assert np.any(np.abs(result.tau) > upper * (1 + 1e-9))
        return
    assert np.all(np.abs(result.tau) <= upper * (1 + 1e-7) + 1e-9)
    at_limit = np.abs(np.abs(result.tau) - upper) <= 1e-6 * upper
    assert np.all(at_limit[result.limit_active != 0])
    assert len(result.binding) == int(np.count_nonzero(result.limit_active))
    if not result.binding:
        Q = grasp_matrix(r)
        if metric == "inertia":
            M = virtual_inertia(r, 1.0)
            np.testing.assert_allclose(internal_force(F, Q, "inertia", M=M), 0.0, atol=1e-6 * scale)
            closed = M @ Q.T @ np.linalg.solve(Q @ M @ Q.T, expected)
            np.testing.assert_allclose(F, closed, atol=1e-6 * scale)
        elif metric == "pinv":
            np.testing.assert_allclose(F, np.linalg.pinv(Q) @ expected, atol=1e-6 * scale)
