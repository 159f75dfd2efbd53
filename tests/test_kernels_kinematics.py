"""The compiled frame kinematics (:class:`formulations.constraint_kernel.FrameTable`) against Pinocchio's calls.

Every expected value is Pinocchio's own (``getFrameJacobian``, ``getFrameClassicalAcceleration``,
``getFrameVelocity`` in ``LOCAL_WORLD_ALIGNED``, ``updateFramePlacement``), computed on a second
``pin.Data`` at the same state, for every frame of several models: the built-in 7-DoF arm, the
planar 2-link arm, the shipped Panda with its mimic finger, a free-flyer body, the two arms
holding a box; after the controller's kinematics pass (``computeAllTerms``) and the plant's
(``crba`` in the world convention, then ``forwardKinematics(q, v, 0)``).  Then the constraint rows
the tables feed, against the Pinocchio path they replace, on welds, point grasps, planes and curved
surfaces, planar and spatial.
"""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pinocchio as pin
import pytest

from formulations.arms import panda7, planar_two_link, spatial_arm
from formulations.assembly import Arm, Assembly, Contact, Grasp, RigidObject
from formulations.constraint_kernel import LWA, ConstraintKernel, FrameTable, joint_memory
from formulations.surfaces import Plane, Sphere
from qphybrid.context import StepContext
from qphybrid.laws.tangent import SURFACE_TASKS, SurfaceTangentTask, _tangent_task_rows
from sim.scenes import three_arms_object, two_arms_box, two_arms_box_on_table
from tests.scenes import planar_pair_assembly

RNG = np.random.default_rng(11)
WORLD = pin.Convention.WORLD


def _free_flyer() -> pin.Model:
    """A free-flying body with frames at random placements, one on the universe."""
    model = pin.Model()
    j = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Random(), "ff")
    model.appendBodyToJoint(j, pin.Inertia.Random(), pin.SE3.Identity())
    body = model.addFrame(pin.Frame("body", j, 0, pin.SE3.Identity(), pin.FrameType.BODY))
    for k in range(3):
        model.addFrame(pin.Frame(f"point{k}", j, body, pin.SE3.Random(), pin.FrameType.OP_FRAME))
    model.addFrame(pin.Frame("fixed", 0, 0, pin.SE3.Random(), pin.FrameType.OP_FRAME))
    return model


MODELS = {
    "spatial 7": lambda: spatial_arm(7),
    "planar 2-link": planar_two_link,
    "panda": panda7,
    "free flyer": _free_flyer,
    "two arms and a box": lambda: two_arms_box_on_table().model,
}


def _state(model: pin.Model) -> tuple[np.ndarray, np.ndarray]:
    q = pin.integrate(model, pin.neutral(model), RNG.normal(scale=0.6, size=model.nv))
    return q, RNG.normal(size=model.nv)


def _pinocchio(model, q, v, f):
    """Frame ``f``'s ``(J, classical acceleration, oMf, pdot)`` from Pinocchio on a fresh data."""
    data = model.createData()
    pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
    pin.computeJointJacobians(model, data)
    J = pin.getFrameJacobian(model, data, f, LWA).copy()
    acc = pin.getFrameClassicalAcceleration(model, data, f, LWA).vector.copy()
    M = pin.updateFramePlacement(model, data, f)
    pdot = pin.getFrameVelocity(model, data, f, LWA).linear.copy()
    return J, acc, M.homogeneous.copy(), pdot


@pytest.mark.parametrize("name", list(MODELS))
@pytest.mark.parametrize("kinematics", ["computeAllTerms", "crba+forwardKinematics", "computeJointJacobians"])
def test_frame_table_matches_pinocchio_on_every_frame(name, kinematics):
    model = MODELS[name]()
    data = model.createData()
    memory = joint_memory(data)
    assert memory is not None  # Pinocchio's layout as expected: the compiled path is the one in use
    frames = list(range(model.nframes))
    table = FrameTable(model, data, memory, frames[::-1] + frames[:2])  # any order, repeats dropped
    assert table.frames == frames[::-1]
    for _ in range(3):
        q, v = _state(model)
        table.jacobians[:] = np.nan
        table.motions[:] = np.nan
        if kinematics == "crba+forwardKinematics":  # the plant's passes
            pin.crba(model, data, q, WORLD)
            table.update(1)
            pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
            table.update(2)
        elif kinematics == "computeAllTerms":  # the controller's
            pin.computeAllTerms(model, data, q, v)
            table.update(3)
        else:  # ConstraintKernel.at's
            pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
            pin.computeJointJacobians(model, data)
            table.update(3)
        for f in frames:
            k = table.index[f]
            J, acc, H, pdot = _pinocchio(model, q, v, f)
            np.testing.assert_allclose(table.jacobians[k], J, rtol=1e-12, atol=1e-12, err_msg=f"J of frame {f}")
            np.testing.assert_allclose(table.motions[k, :6], acc, rtol=1e-11, atol=1e-11, err_msg=f"acc of {f}")
            np.testing.assert_allclose(table.motions[k, 6:9], H[:3, 3], rtol=1e-12, atol=1e-13)
            np.testing.assert_allclose(table.motions[k, 9:], pdot, rtol=1e-12, atol=1e-12)
            # data.oMf is written as Pinocchio's frame calls write it
            np.testing.assert_allclose(data.oMf[f].homogeneous, H, rtol=1e-12, atol=1e-13)


def test_joint_memory_views_are_pinocchios_memory():
    model = spatial_arm(7)
    data = model.createData()
    memory = joint_memory(data)
    assert memory is not None
    q, v = _state(model)
    pin.computeAllTerms(model, data, q, v)
    for j in range(model.njoints):
        np.testing.assert_array_equal(memory.oMi[j, :9].reshape(3, 3, order="F"), data.oMi[j].rotation)
        np.testing.assert_array_equal(memory.oMi[j, 9:], data.oMi[j].translation)
        np.testing.assert_array_equal(memory.v[j], data.v[j].vector)
        np.testing.assert_array_equal(memory.a[j], data.a[j].vector)
    np.testing.assert_array_equal(memory.J, data.J)


def test_frame_table_with_no_frames_is_a_no_op():
    model = spatial_arm(7)
    data = model.createData()
    memory = joint_memory(data)
    assert memory is not None
    table = FrameTable(model, data, memory, [])
    pin.computeAllTerms(model, data, *_state(model))
    table.update(3)
    assert table.jacobians.shape == (0, 6, model.nv) and table.motions.shape == (0, 12)


# ----------------------------------------------------------------------------------------- constraint rows
def _rot(axis, angle):
    return pin.utils.rotate(axis, angle)


def _mixed_box():
    """Two spatial arms on a box, one weld and one point grasp, the box on a tilted plane and a sphere."""
    arm = spatial_arm(7)
    arms = [
        Arm(arm, "left", pin.SE3(np.eye(3), np.array([0.0, 0.6, 0.0]))),
        Arm(arm, "right", pin.SE3(_rot("z", np.pi), np.array([0.0, -0.6, 0.0]))),
    ]
    grasps = [
        Grasp("left", pin.SE3(_rot("x", -np.pi / 2), np.array([0.0, 0.15, 0.0]))),
        Grasp("right", pin.SE3(_rot("x", np.pi / 2), np.array([0.0, -0.15, 0.0])), "point"),
    ]
    surfaces = [
        Contact(Plane([0.1, 0.2, 1.0], 0.3), "object", np.array([0.0, 0.0, -0.1])),
        Contact(Sphere([0.4, 0.1, 0.2], 0.5), "object", np.array([0.1, 0.0, 0.1])),
    ]
    return Assembly(arms, RigidObject.box(2.0, [0.3, 0.3, 0.2]), grasps, surfaces=surfaces)


ASSEMBLIES = {
    "two arms, box on a table": two_arms_box_on_table,
    "two arms, box": lambda: two_arms_box(),
    "planar point grasps": lambda: planar_pair_assembly("point"),
    "planar welds": lambda: planar_pair_assembly("weld"),
    "weld, point, plane, sphere": _mixed_box,
    "one arm on a sphere": lambda: Assembly(
        [Arm(spatial_arm(6), "arm")], surfaces=[Contact(Sphere([0.4, 0.1, 0.2], 0.5), frame="arm/tool")]
    ),
    "panda on a plane": lambda: Assembly(
        [Arm(panda7(), "arm")], surfaces=[Contact(Plane([0, 0, 1], 0.2), frame="arm/tool")]
    ),
}


def _reference_rows(asm, data, kernel):
    """``J_c`` and ``J_c' qd`` written out from Pinocchio's frame calls (seed Part II eq 16, Part III eq 6)."""
    model = asm.model
    J = np.zeros((kernel.nc, model.nv))
    drift = np.zeros(kernel.nc)
    for b in asm.constraint_blocks:
        if b.kind == "surface":
            s = asm.contacts[b.entry].surface
            p = pin.updateFramePlacement(model, data, b.frame_a).translation.copy()
            pdot = pin.getFrameVelocity(model, data, b.frame_a, LWA).linear
            acc = pin.getFrameClassicalAcceleration(model, data, b.frame_a, LWA).linear
            g = s.gradient(p)
            n = g / np.linalg.norm(g)
            H = s.hessian(p)
            J[b.rows] = n @ pin.getFrameJacobian(model, data, b.frame_a, LWA)[:3]
            drift[b.rows] = n @ acc + pdot @ ((np.eye(3) - np.outer(n, n)) @ H @ pdot) / np.linalg.norm(g)
        else:
            Ja = pin.getFrameJacobian(model, data, b.frame_a, LWA)
            Jb = pin.getFrameJacobian(model, data, b.frame_b, LWA)
            aa = pin.getFrameClassicalAcceleration(model, data, b.frame_a, LWA).vector
            ab = pin.getFrameClassicalAcceleration(model, data, b.frame_b, LWA).vector
            J[b.rows] = (Ja - Jb)[b.selection]
            drift[b.rows] = (aa - ab)[b.selection]
    return J, drift


@pytest.mark.parametrize("name", list(ASSEMBLIES))
def test_compiled_constraint_rows_match_pinocchio(name):
    asm = ASSEMBLIES[name]()
    model = asm.model
    kernel = ConstraintKernel(asm)
    assert kernel.table is not None
    data = kernel.data
    J = np.full((kernel.nc, model.nv), np.nan)
    drift = np.full(kernel.nc, np.nan)
    rows = kernel.bind(J, drift)
    for _ in range(3):
        q, v = _state(model)
        pin.computeAllTerms(model, data, q, v)
        rows.fill()
        J_ref, drift_ref = _reference_rows(asm, data, kernel)
        np.testing.assert_allclose(J, J_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(drift, drift_ref, rtol=1e-10, atol=1e-11)
        # the plant's passes: J after crba(WORLD), the drift after forwardKinematics(q, v, 0)
        J[:] = np.nan
        drift[:] = np.nan
        pin.crba(model, data, q, WORLD)
        rows.fill_J()
        pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
        rows.fill_drift()
        np.testing.assert_allclose(J, J_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(drift, drift_ref, rtol=1e-10, atol=1e-11)
        # the unbound API and the Pinocchio fallback give the same numbers
        terms = kernel.at(q, v)
        np.testing.assert_allclose(terms.J, J_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(terms.drift, drift_ref, rtol=1e-10, atol=1e-11)
        fallback = ConstraintKernel(asm)
        fallback.table = None
        slow = fallback.at(q, v)
        np.testing.assert_allclose(slow.J, J_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(slow.drift, drift_ref, rtol=1e-10, atol=1e-11)
        np.testing.assert_allclose(slow.residual, terms.residual, rtol=1e-12, atol=1e-13)


def test_a_model_with_mimic_joints_keeps_pinocchios_calls():
    """The table reads a joint's columns from its ``idx_v``; a mimic joint has none of its own, so a model
    with one (the Panda with its fingers) keeps one Pinocchio call per frame, with the same rows."""
    asm = Assembly([Arm(panda7(fingers=True), "arm")], surfaces=[Contact(Plane([0, 0, 1], 0.2), frame="arm/tool")])
    kernel = ConstraintKernel(asm)
    assert kernel.table is None
    q, v = _state(asm.model)
    terms = kernel.at(q, v)
    data = asm.model.createData()
    pin.forwardKinematics(asm.model, data, q, v, np.zeros(asm.model.nv))
    pin.computeJointJacobians(asm.model, data)
    J_ref, drift_ref = _reference_rows(asm, data, kernel)
    np.testing.assert_allclose(terms.J, J_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(terms.drift, drift_ref, rtol=1e-10, atol=1e-11)


@pytest.mark.parametrize(
    "make",
    [
        two_arms_box_on_table,
        lambda: planar_pair_assembly("point"),
        lambda: planar_pair_assembly("weld"),
        _mixed_box,
        three_arms_object,
    ],
    ids=["box on a table", "planar points", "planar welds", "weld and point", "three arms"],
)
def test_compiled_grasp_offsets_match_the_frame_placements(make):
    asm = make()
    model = asm.model
    kernel = ConstraintKernel(asm)
    assert kernel.table is not None
    d = 2 if asm.planar else 3
    for _ in range(3):
        q, _v = _state(model)
        pin.forwardKinematics(model, kernel.data, q)  # any pass that leaves the joint placements
        r = kernel.grasp_offsets()
        data = model.createData()
        pin.framesForwardKinematics(model, data, q)
        p_c = data.oMf[asm.object_frame].translation
        expected = np.array(
            [data.oMf[b.frame_a].translation - p_c for b in asm.constraint_blocks if b.kind != "surface"]
        )
        assert r.shape == (len(asm.grasps), d)
        np.testing.assert_allclose(r, expected[:, :d], rtol=1e-12, atol=1e-13)
        for b in asm.constraint_blocks:  # data.oMf of the frames read is current, as updateFramePlacement leaves it
            if b.kind != "surface":
                np.testing.assert_allclose(
                    kernel.data.oMf[b.frame_a].homogeneous, data.oMf[b.frame_a].homogeneous, atol=1e-13
                )


def test_grasp_offsets_without_grasps_are_empty():
    asm = ASSEMBLIES["one arm on a sphere"]()
    kernel = ConstraintKernel(asm)
    assert kernel.grasp_offsets().shape == (0, 3)


# ----------------------------------------------------------------------------------------- the step's frames
def _context(asm):
    ctx = StepContext(asm)
    q, v = _state(asm.model)
    ctx.update(q, v)
    data = asm.model.createData()
    pin.computeAllTerms(asm.model, data, q, v)
    return ctx, data


@pytest.mark.parametrize("name", ["two arms, box on a table", "weld, point, plane, sphere", "one arm on a sphere"])
def test_step_context_frames_match_pinocchio(name):
    asm = ASSEMBLIES[name]()
    model = asm.model
    ctx, data = _context(asm)
    blocks = list(asm.constraint_blocks)
    constraint_frames = {b.frame_a for b in blocks} | {b.frame_b for b in blocks if b.frame_b >= 0}
    other = next(f for f in range(1, model.nframes) if f not in constraint_frames)
    for f in [*sorted(constraint_frames), other]:
        J6, acc = ctx.frame_motion(f)
        np.testing.assert_allclose(J6, pin.getFrameJacobian(model, data, f, LWA), rtol=1e-12, atol=1e-12)
        acc_ref = pin.getFrameClassicalAcceleration(model, data, f, LWA).vector
        np.testing.assert_allclose(acc, acc_ref, rtol=1e-11, atol=1e-11)
    held = []
    for b in blocks:
        if b.kind == "surface":
            s = asm.contacts[b.entry].surface
            p, pdot, sp = ctx.surface_point(b.frame_a, s)
            p_ref = pin.updateFramePlacement(model, data, b.frame_a).translation
            pdot_ref = pin.getFrameVelocity(model, data, b.frame_a, LWA).linear
            np.testing.assert_allclose(p, p_ref, rtol=1e-12, atol=1e-13)
            np.testing.assert_allclose(pdot, pdot_ref, rtol=1e-12, atol=1e-12)
            assert sp.value == pytest.approx(s.value(p_ref), rel=1e-12, abs=1e-12)
            held.append((p, pdot, p.copy(), pdot.copy()))
    # the step's values do not move when the next step's kinematics overwrite the tables
    ctx.update(*_state(model))
    for p, pdot, p0, pdot0 in held:
        np.testing.assert_array_equal(p, p0)
        np.testing.assert_array_equal(pdot, pdot0)


@pytest.mark.parametrize("dim,n_positions,nv", [(1, 1, 4), (2, 1, 7), (5, 2, 20), (3, 0, 6), (2, 2, 0)])
@pytest.mark.parametrize("fortran", [False, True])
def test_tangent_task_rows_match_numpy(dim, n_positions, nv, fortran):
    T = RNG.normal(size=(dim, 6))
    J6 = RNG.normal(size=(6, nv))
    if fortran:
        J6 = np.asfortranarray(J6)  # Pinocchio's layout
    acc = RNG.normal(size=6)
    tangent_drift = RNG.normal(size=max(n_positions, 1) + 1)
    target = RNG.normal(size=dim)
    J = np.full((dim, nv), np.nan)
    b = np.full(dim, np.nan)
    _tangent_task_rows(T, J6, acc, tangent_drift, n_positions, target, J, b)
    drift = T @ acc
    drift[:n_positions] += tangent_drift[:n_positions]  # d/dt(J_t) pdot on the position rows
    np.testing.assert_allclose(J, T @ J6, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(b, target - drift, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("layout", ["spatial pose", "planar point", "planar pose"])
@pytest.mark.parametrize(
    "surface", [Plane([0.1, 0.2, 1.0], 0.3), Sphere([0.4, 0.1, 0.2], 0.5)], ids=["plane", "sphere"]
)
def test_surface_tangent_task_rows_match_seed_part_ii_eqs_10_11(layout, surface):
    asm = ASSEMBLIES["two arms, box on a table"]()
    model = asm.model
    ctx, data = _context(asm)
    lay = SURFACE_TASKS[layout]
    target = RNG.normal(size=lay.dim)
    for frame in ("contact0", "left/link4"):  # a constraint frame (the table's), another one (Pinocchio's)
        rows = SurfaceTangentTask(frame, surface, lay, target).evaluate(ctx)
        f = model.getFrameId(frame)
        p = pin.updateFramePlacement(model, data, f).translation.copy()
        pdot = pin.getFrameVelocity(model, data, f, LWA).linear
        sp = surface.evaluate(p, pdot)
        k = lay.n_positions
        T = np.zeros((lay.dim, 6))  # xd_t = T [pdot; omega]
        cols = slice(0, 2) if lay.planar else slice(0, 3)
        T[:k, cols] = sp.tangent_jacobian[:k, cols]
        if lay.angular == 1:
            T[k, 5] = 1.0
        elif lay.angular == 3:
            T[k:, 3:] = np.eye(3)
        J6 = pin.getFrameJacobian(model, data, f, LWA)
        acc = pin.getFrameClassicalAcceleration(model, data, f, LWA).vector
        drift = T @ acc + np.r_[sp.tangent_drift[:k], np.zeros(lay.dim - k)]
        np.testing.assert_allclose(rows.J, T @ J6, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(rows.b, target - drift, rtol=1e-10, atol=1e-11)


@pytest.mark.parametrize(
    "copy_of", [copy.deepcopy, lambda k: pickle.loads(pickle.dumps(k))], ids=["deepcopy", "pickle"]
)
def test_a_copied_kernel_reads_its_own_data(copy_of):
    asm = two_arms_box_on_table()
    kernel = ConstraintKernel(asm)
    twin = copy_of(kernel)
    assert twin.table is not None and twin.data is not kernel.data
    q, v = _state(asm.model)
    terms = twin.at(q, v)
    data = asm.model.createData()
    pin.forwardKinematics(asm.model, data, q, v, np.zeros(asm.model.nv))
    pin.computeJointJacobians(asm.model, data)
    J_ref, drift_ref = _reference_rows(asm, data, twin)
    np.testing.assert_allclose(terms.J, J_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(terms.drift, drift_ref, rtol=1e-10, atol=1e-11)
    np.testing.assert_array_equal(kernel.grasp_offsets(), ConstraintKernel(asm).grasp_offsets())  # untouched
