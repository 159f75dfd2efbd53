"""The closed-chain inverse kinematics within joint limits, scenes from any arm, and surfaces for Pinocchio."""

from __future__ import annotations

from xml.etree import ElementTree

import numpy as np
import pinocchio as pin
import pytest

from formulations.arms import DATA_DIR, panda7
from formulations.assembly import Contact, RigidObject
from formulations.closure import LIMIT_MARGIN, closed_configuration
from formulations.errors import ClosureError, JointLimitError
from formulations.scenes import Mount, build_assembly, face_grasps, two_arm_box
from formulations.surfaces import Plane
from sim.plant import Plant
from sim.scenes import BOX_POSITION, BUILTIN_BASES, FACING_BASES, two_arms_box, two_arms_box_on_table, two_arms_box_q

RNG = np.random.default_rng(7)
URDF = DATA_DIR / "panda7.urdf"


def urdf_limits() -> dict[str, tuple[float, float]]:
    """Each revolute joint's (lower, upper) read from the URDF text, independently of Pinocchio."""
    root = ElementTree.parse(URDF).getroot()
    out = {}
    for j in root.iter("joint"):
        lim = j.find("limit")
        if j.get("type") == "revolute" and lim is not None:
            out[j.get("name")] = (float(lim.get("lower")), float(lim.get("upper")))
    return out


def assert_closed_within_limits(asm, q, margin=0.0):
    data = asm.create_data()
    pin.framesForwardKinematics(asm.model, data, q)
    for b in asm.constraint_blocks:  # the welded frames coincide (independent of Phi's definition)
        if b.kind != "surface":
            assert data.oMf[b.frame_a].isApprox(data.oMf[b.frame_b], 1e-10), b.name
    limits = urdf_limits()
    for arm in asm.arms:
        for name, (lo, hi) in limits.items():
            if arm.model.existJointName(name):
                x = q[asm.model.joints[asm.model.getJointId(f"{arm.name}/{name}")].idx_q]
                assert lo + margin - 1e-9 <= x <= hi - margin + 1e-9, (arm.name, name, x, lo, hi)


def box_of(arm, bases):
    return two_arm_box(
        arm, arm, RigidObject.box(2.0, [0.3, 0.3, 0.2]), left_base=bases[0], right_base=bases[1], half_width=0.15
    )


def test_the_closure_stays_within_the_limits_where_plain_gauss_newton_breaks_them():
    """With the built-in bases the right Panda reaches behind itself: the plain closure puts joint 2 past -1.76."""
    asm = box_of(panda7(), BUILTIN_BASES)
    pose = np.array(BOX_POSITION)
    plain = closed_configuration(asm, None, pose, within_limits=False)
    assert [v.joint for v in asm.joint_limits().violations(plain)] == ["right/joint2"]
    q = closed_configuration(asm, None, pose)
    assert_closed_within_limits(asm, q, margin=LIMIT_MARGIN)
    np.testing.assert_allclose(q[asm.object_q][:3], pose, atol=0)  # the object is held exactly where asked


def test_a_closure_that_needs_a_joint_past_its_limit_raises_naming_it():
    """Joint 4's range cut to [-0.9, -0.07]: the grasps need about -2.3, so the error names left/right joint4."""
    model = panda7()
    model.lowerPositionLimit[3] = -0.9
    asm = box_of(model, FACING_BASES)
    with pytest.raises(ClosureError) as info:
        closed_configuration(asm, None, np.array(BOX_POSITION))
    err = info.value
    assert "left/joint4" in str(err) and "right/joint4" in str(err) and "|Phi|_inf" in str(err)
    assert any(s.startswith("left/joint4 = ") and "lower limit" in s for s in err.at_limits)
    assert {v.joint for v in err.violations} >= {"left/joint4", "right/joint4"}
    assert all(v.kind == "position" and v.value < v.limit == -0.9 for v in err.violations if "joint4" in v.joint)
    assert max(err.residual.values()) > 1e-3


def test_an_out_of_reach_pose_raises_with_the_residual():
    asm = box_of(panda7(), FACING_BASES)
    with pytest.raises(ClosureError, match=r"could not close the kinematic chains: \|Phi\|_inf = .*grasp_left"):
        closed_configuration(asm, None, np.array([1.6, 0.0, 0.4]))


def test_scenes_from_a_model_and_from_a_urdf_path_are_the_same_and_close_within_limits():
    by_model = two_arms_box(arm=panda7())
    by_path = two_arms_box(arm=URDF, tool_frame="tcp")  # fingers free here: 8 joints per arm
    assert by_model.nv == 2 * 7 + 6 and by_path.nv == 2 * 8 + 6
    q = two_arms_box_q(by_model)
    assert_closed_within_limits(by_model, q, margin=LIMIT_MARGIN)
    table = two_arms_box_on_table(arm=panda7())
    q_t = two_arms_box_q(table)
    plant = Plant(table, 1e-3, q0=q_t)  # the plant accepts it: on the manifold, the box on the table
    assert plant.constraint_error()[0] < 1e-10
    assert plant.limit_events == []


def test_mounts_build_any_arms_and_the_builtin_scene_is_one_call_of_the_builder():
    left, _ = face_grasps(0.15)
    asm = build_assembly(
        [Mount(URDF, "a", FACING_BASES[0], left, "tcp", locked_joints=["finger_joint1"]), Mount(panda7(), "b")],
        RigidObject.box(1.0, [0.3, 0.3, 0.2]),
    )
    assert [g.arm for g in asm.grasps] == ["a"] and asm.n_actuated == 14
    builtin = two_arms_box()
    assert [a.base for a in builtin.arms] == list(BUILTIN_BASES)
    assert builtin.arms[0].model.name == "spatial_arm_7dof"


def test_surface_contacts_as_pinocchio_constraints_match_the_plant():
    """Three orthogonal planes hold the box's bottom point: together the point constraint that Pinocchio's
    CONTACT_3D is; pin.constraintDynamics on rigid_constraint_models(q, surfaces=True) is the reference."""
    probe = two_arms_box()
    q = two_arms_box_q(probe)
    data = probe.create_data()
    pin.framesForwardKinematics(probe.model, data, q)
    p = data.oMf[probe.object_frame].translation + np.array([0.0, 0.0, -0.1])
    planes = [Plane(n, float(np.dot(n, p)), name=f"plane{k}") for k, n in enumerate(np.eye(3))]
    asm = two_arms_box(surfaces=[Contact(s, "object", np.array([0.0, 0.0, -0.1])) for s in planes])
    q = asm.project(two_arms_box_q(probe))
    models = asm.rigid_constraint_models(q, surfaces=True)
    assert [m.name for m in models] == ["grasp_left", "grasp_right", "contact0+contact1+contact2"]
    assert models[-1].type == pin.ContactType.CONTACT_3D
    v = asm.project_velocity(q, RNG.normal(scale=0.3, size=asm.nv))
    tau = RNG.normal(scale=5.0, size=asm.n_actuated)
    plant = Plant(asm, 1e-3, check_stability=False)
    qdd, lam = plant.forward_dynamics(q, v, tau)
    pdata = asm.model.createData()
    datas = [m.createData() for m in models]
    pin.initConstraintDynamics(asm.model, pdata, models, datas)
    prox = pin.ProximalSettings(1e-14, 0.0, 1)
    qdd_pin = pin.constraintDynamics(asm.model, pdata, q, v, asm.S.T @ tau, models, datas, prox)
    np.testing.assert_allclose(qdd, qdd_pin, atol=1e-8)
    # Pinocchio's force is the world's force on the point in the point's LOCAL frame; ours is along each normal
    pin.framesForwardKinematics(asm.model, pdata, q)
    R = pdata.oMf[asm.model.getFrameId("contact0")].rotation
    f_world = R @ np.asarray(pdata.lambda_c)[-3:]
    surface = [b.rows.start for b in asm.constraint_blocks if b.kind == "surface"]
    np.testing.assert_allclose(lam[surface], f_world, atol=1e-7)
    with pytest.raises(Exception, match="needs q"):
        asm.rigid_constraint_models(surfaces=True)


def test_every_configuration_helper_checks_the_limits():
    """A posture outside the limits is moved inside before the closure; a hand-made q outside them is named."""
    asm = box_of(panda7(), FACING_BASES)
    bad = {"left": np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])}  # joint 4 = 0 > -0.0698
    q = closed_configuration(asm, bad, np.array(BOX_POSITION))
    assert_closed_within_limits(asm, q, margin=LIMIT_MARGIN)
    with pytest.raises(JointLimitError, match=r"left/joint4 position 0 above its limit -0.0698") as info:
        asm.joint_limits().check(asm.configuration(bad), what="q")
    assert [(v.joint, v.limit) for v in info.value.violations] == [("left/joint4", -0.0698)]


def test_an_open_chain_needs_no_closure_but_gets_its_posture_moved_inside_the_limits():
    from formulations.assembly import Arm, Assembly

    asm = Assembly([Arm(panda7(), "arm")])
    q = closed_configuration(asm, {"arm": np.zeros(7)})
    assert q[3] == pytest.approx(0.5 * (-3.0718 - 0.0698))  # joint 4 was outside: the middle of its range
    assert asm.joint_limits().violations(q) == []
