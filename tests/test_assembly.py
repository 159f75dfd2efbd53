"""The Assembly: model building, index maps, Pinocchio constraint models, consistent initial states."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from formulations.arms import planar_two_link, spatial_arm
from formulations.assembly import Arm, Assembly, Grasp, RigidObject
from formulations.dynamics import constraint_residual, constraint_terms, mass_matrix
from formulations.errors import ConstraintViolationError, NotSPDError, ParameterError, ShapeError, UnknownNameError
from tests.scenes import three_arms_object, two_arms_box, two_arms_box_q

RNG = np.random.default_rng(3)


def test_index_maps_and_names():
    asm = two_arms_box()
    assert (asm.nq, asm.nv, asm.n_actuated) == (21, 20, 14)
    assert asm.arm_q == {"left": slice(0, 7), "right": slice(7, 14)}
    assert asm.arm_v == {"left": slice(0, 7), "right": slice(7, 14)}
    assert asm.object_q == slice(14, 21) and asm.object_v == slice(14, 20)
    np.testing.assert_array_equal(asm.actuated_v, np.arange(14))
    np.testing.assert_array_equal(asm.S, np.hstack([np.eye(14), np.zeros((14, 6))]))
    assert asm.model.existJointName("left/joint4") and asm.model.existFrame("right/tool")
    assert asm.model.existFrame("object/grasp_left")
    assert [b.name for b in asm.constraint_blocks] == ["grasp_left", "grasp_right"]
    assert asm.n_constraints == 12
    np.testing.assert_allclose(asm.effort_limits(), np.tile(spatial_arm(7).upperEffortLimit, 2))
    assert "2 arm(s)" in asm.summary() and "free-flyer" in asm.summary()


def test_each_arm_keeps_its_own_dynamics_and_base_placement():
    """The assembly's arm blocks equal each arm's own M, and the tool sits at base * tool pose."""
    asm = two_arms_box()
    data = asm.create_data()
    q = two_arms_box_q(asm)
    M = mass_matrix(asm.model, data, q)
    pin.framesForwardKinematics(asm.model, data, q)
    for arm in asm.arms:
        sv, sq = asm.arm_v[arm.name], asm.arm_q[arm.name]
        own = arm.model.createData()
        np.testing.assert_allclose(M[sv, sv], mass_matrix(arm.model, own, q[sq]), atol=1e-12)
        np.testing.assert_allclose(M[sv, asm.object_v], 0.0, atol=1e-12)  # coupling only through constraints
        pin.framesForwardKinematics(arm.model, own, q[sq])
        expected = arm.base * own.oMf[arm.model.getFrameId("tool")]
        assert expected.isApprox(data.oMf[asm.tool_frames[arm.name]], 1e-12)
    np.testing.assert_allclose(M[asm.object_v, asm.object_v][:3, :3], 2.0 * np.eye(3), atol=1e-12)


@pytest.mark.parametrize("scene", [two_arms_box, three_arms_object])
def test_project_closes_every_grasp(scene):
    asm = scene()
    q0 = asm.configuration({a.name: [0.1, 0.5, 0.0, -1.3, 0.0, 0.8, 0.2] for a in asm.arms})
    data = asm.create_data()
    assert np.abs(constraint_residual(asm, data, q0)).max() > 1e-2
    q = asm.project(q0)
    assert np.abs(constraint_residual(asm, data, q)).max() < 1e-12
    pin.framesForwardKinematics(asm.model, data, q)
    for b in asm.constraint_blocks:  # independent check: the frames coincide
        assert data.oMf[b.frame_a].isApprox(data.oMf[b.frame_b], 1e-10)
    v = asm.project_velocity(q, RNG.normal(size=asm.nv))
    assert np.abs(constraint_terms(asm, data, q, v).J @ v).max() < 1e-12


def test_rigid_constraint_models_match_our_constraints():
    """Pinocchio's constraintDynamics on our RigidConstraintModels has the same null space as our J_c."""
    asm = two_arms_box()
    q = two_arms_box_q(asm)
    data = asm.create_data()
    models = asm.rigid_constraint_models()
    assert [m.name for m in models] == ["grasp_left", "grasp_right"]
    assert all(m.type == pin.ContactType.CONTACT_6D for m in models)
    datas = [m.createData() for m in models]
    pin.initConstraintDynamics(asm.model, data, models, datas)
    pin.constraintDynamics(asm.model, data, q, np.zeros(asm.nv), np.zeros(asm.nv), models, datas)
    J_pin = pin.getConstraintsJacobian(asm.model, data, models, datas)
    J = constraint_terms(asm, data, q, np.zeros(asm.nv)).J
    # Same row space: each is a (rotation) recombination of the other.
    np.testing.assert_allclose(J_pin @ np.linalg.pinv(J) @ J, J_pin, atol=1e-9)
    np.testing.assert_allclose(J @ np.linalg.pinv(J_pin) @ J_pin, J, atol=1e-9)


def test_point_grasp_is_a_3d_constraint():
    arms = [Arm(spatial_arm(7), f"a{k}", pin.SE3(pin.utils.rotate("z", 2.1 * k), np.zeros(3))) for k in range(3)]
    grasps = [Grasp(f"a{k}", np.array([0.1 * np.cos(2.1 * k), 0.1 * np.sin(2.1 * k), 0.0]), "point") for k in range(3)]
    asm = Assembly(arms, RigidObject(1.0, np.eye(3) * 0.01), grasps)
    assert asm.n_constraints == 9
    assert all(m.type == pin.ContactType.CONTACT_3D for m in asm.rigid_constraint_models())


def test_planar_scene_uses_planar_rows():
    arms = [
        Arm(planar_two_link(), "left", pin.SE3(np.eye(3), np.array([-0.6, 0.0, 0.0]))),
        Arm(planar_two_link(), "right", pin.SE3(pin.utils.rotate("z", np.pi), np.array([2.6, 0.0, 0.0]))),
    ]
    obj = RigidObject(1.0, np.diag([0.01, 0.01, 0.02]), planar=True)
    grasps = [Grasp("left", np.array([-0.2, 0.0, 0.0]), "point"), Grasp("right", np.array([0.2, 0.0, 0.0]), "point")]
    asm = Assembly(arms, obj, grasps)
    assert asm.planar and asm.nv == 7 and asm.n_constraints == 4
    q = asm.project(asm.configuration({"left": [0.5, -1.0], "right": [-0.5, 1.0]}))
    data = asm.create_data()
    assert np.abs(constraint_residual(asm, data, q)).max() < 1e-12
    r = asm.grasp_offsets(data, q)  # the body may have turned; offsets keep their length and oppose
    assert r.shape == (2, 2)
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), [0.2, 0.2], atol=1e-9)
    np.testing.assert_allclose(r[0], -r[1], atol=1e-9)


def test_bad_input_raises_typed_errors_naming_the_value():
    arm = spatial_arm(7)
    with pytest.raises(UnknownNameError, match="unknown frame 'gripper'"):
        Arm(arm, "left", tool_frame="gripper")
    with pytest.raises(ParameterError, match="contain no '/'"):
        Arm(arm, "le/ft")
    with pytest.raises(ParameterError, match=r"arm names must be unique, got \['a', 'a'\]"):
        Assembly([Arm(arm, "a"), Arm(arm, "a")])
    with pytest.raises(UnknownNameError, match=r"unknown arm 'ghost'.*'a'"):
        Assembly([Arm(arm, "a")], RigidObject(1.0, np.eye(3)), [Grasp("ghost")])
    with pytest.raises(ParameterError, match="grasps need an object"):
        Assembly([Arm(arm, "a")], None, [Grasp("a")])
    with pytest.raises(NotSPDError, match="object inertia must be positive definite"):
        RigidObject(1.0, np.diag([1.0, -1.0, 1.0]))
    with pytest.raises(NotSPDError, match=r"object inertia must be positive definite; its smallest eigenvalue is 0"):
        RigidObject(2.0, np.zeros((3, 3)))  # a point mass: the object's mass matrix would be singular
    with pytest.raises(NotSPDError, match=r"planar body needs I_zz > 0 .*got 0\.0"):
        RigidObject(2.0, np.diag([0.1, 0.1, 0.0]), planar=True)
    assert RigidObject(2.0, np.diag([0.0, 0.0, 0.02]), planar=True).inertia[2, 2] == 0.02  # only I_zz matters
    with pytest.raises(NotSPDError, match="object inertia must be symmetric"):
        RigidObject(1.0, np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))
    with pytest.raises(ParameterError, match=r"object mass must be > 0, got -2\.0"):
        RigidObject(-2.0, np.eye(3))
    with pytest.raises(UnknownNameError, match=r"unknown grasp kind 'glue'.*'weld', 'point'"):
        Grasp("a", kind="glue")
    with pytest.raises(
        ShapeError, match=r"grasp of arm 'a' must be a pin.SE3, a 4x4 matrix or a 3-vector, got shape \(2,\)"
    ):
        Grasp("a", np.zeros(2))
    from formulations.assembly import Contact

    with pytest.raises(ParameterError, match=r"Contact needs a formulations\.surfaces\.Surface"):
        Contact("table")
    with pytest.raises(UnknownNameError, match="unknown frame 'object/bottom'"):
        from formulations.surfaces import Plane

        Assembly([Arm(arm, "a")], surfaces=[Contact(Plane([0, 0, 1], 0.0), "object/bottom")])
    asm = two_arms_box()
    with pytest.raises(ShapeError, match=r"q must have shape \(21,\), got shape \(20,\)"):
        asm.project(np.zeros(20))
    with pytest.raises(ShapeError, match=r"q of arm 'left' must have shape \(7,\)"):
        asm.configuration({"left": np.zeros(6)})
    with pytest.raises(UnknownNameError, match="unknown arm 'center'"):
        asm.configuration({"center": np.zeros(7)})


def test_project_reports_an_unreachable_closure():
    arms = [Arm(spatial_arm(7), "a"), Arm(spatial_arm(7), "b", pin.SE3(np.eye(3), np.array([5.0, 0.0, 0.0])))]
    asm = Assembly(arms, RigidObject(1.0, np.eye(3) * 0.01), [Grasp("a"), Grasp("b")])
    with pytest.raises(ConstraintViolationError, match="could not close the constraints"):
        asm.project(asm.configuration(), max_iter=20)


@pytest.mark.parametrize("ndof", [6, 7])
def test_box_scene_configuration_is_within_limits_and_well_conditioned(ndof):
    asm = two_arms_box(ndof)
    q = two_arms_box_q(asm)
    data = asm.create_data()
    assert np.abs(constraint_residual(asm, data, q)).max() < 1e-12
    act = asm.actuated_v
    assert np.all(q[act] < asm.model.upperPositionLimit[act]) and np.all(q[act] > asm.model.lowerPositionLimit[act])
    J = constraint_terms(asm, data, q, np.zeros(asm.nv)).J
    for k, arm in enumerate(asm.arms):  # each arm's 6x n grasp Jacobian is far from singular
        assert np.linalg.svd(J[6 * k : 6 * k + 6, asm.arm_v[arm.name]], compute_uv=False).min() > 0.1
