"""Property-based test of the plant against ``pin.constraintDynamics`` on random closed-chain states.

Random configurations near the scenes' own (projected onto the grasps), random consistent
velocities (``J_c v = 0``) and random torques: the plant's KKT accelerations and grasp wrenches
equal Pinocchio's constrained dynamics (``tests.test_plant.pinocchio_reference``, Pinocchio's
multipliers turned into the arm-on-object wrench in the world frame).
"""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from sim.plant import Plant
from tests.scenes import three_arms_object, two_arms_box, two_arms_box_q
from tests.test_plant import box_q_three, pinocchio_reference

unit = st.floats(-1.0, 1.0, allow_nan=False)


@functools.cache
def scene(name: str):
    asm = two_arms_box() if name == "two_arms_box" else three_arms_object()
    q0 = two_arms_box_q(asm) if name == "two_arms_box" else box_q_three(asm)
    return asm, q0, Plant(asm, 1e-3, check_stability=False)


@settings(max_examples=15, deadline=None)
@given(
    name=st.sampled_from(["two_arms_box", "three_arms_object"]),
    dq=arrays(np.float64, 27, elements=unit),
    dv=arrays(np.float64, 27, elements=unit),
    dtau=arrays(np.float64, 21, elements=unit),
    speed=st.sampled_from([0.0, 0.5, 2.0]),
)
def test_plant_dynamics_equal_pinocchio_on_random_closed_chain_states(name, dq, dv, dtau, speed):
    asm, q0, plant = scene(name)
    weights = np.ones(asm.nv)
    weights[asm.object_v] = 1e3  # move the arms, keep the object near its place: a reachable closure
    q = asm.project(pin.integrate(asm.model, q0, 0.3 * dq[: asm.nv]), weights=weights)
    v = asm.project_velocity(q, speed * dv[: asm.nv])
    tau = 20.0 * dtau[: asm.n_actuated]
    qdd, lam = plant.forward_dynamics(q, v, tau)
    qdd_pin, lam_pin = pinocchio_reference(asm, q, v, tau)
    scale = 1.0 + np.abs(qdd_pin).max()
    np.testing.assert_allclose(qdd, qdd_pin, rtol=0, atol=1e-8 * scale)
    np.testing.assert_allclose(lam, lam_pin, rtol=0, atol=1e-8 * (1.0 + np.abs(lam_pin).max()))
