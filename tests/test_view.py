"""The 3D view (sim.view): what it draws, what a run records, the log round trip, bad input.

References are independent of the view's code: Pinocchio's kinematics of the assembly (joint and
tool frames), Pinocchio's own placement of a URDF's visuals on the arm alone, the seed's wall
geometry (x = a, y_d = y0 + A cos(w t)), and the sampling rule written out by hand.
"""

from __future__ import annotations

import re
from pathlib import Path
from types import SimpleNamespace

import coal
import numpy as np
import pinocchio as pin
import pytest

from formulations.arms import from_urdf, spatial_arm
from formulations.assembly import Arm, Assembly, RigidObject
from formulations.errors import ParameterError, UnknownNameError
from sim.cli import main
from sim.scenario_wall import WALL
from sim.view import (
    ViewError,
    ViewLog,
    ViewLogError,
    ViewRecorder,
    assembly_from_scene,
    assembly_visuals,
    box_size,
    desired_on_plane,
    read_view_log,
    write_html,
)
from sim.view.arrows import auto_scale, force_arrows
from tests.scenes import planar_two_link_on_wall, two_arms_box_on_table, two_arms_box_q

_URDF = """<?xml version="1.0"?>
<robot name="two_boxes">
  <link name="base"/>
  <link name="link1">
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.15" rpy="0.3 0 0"/><geometry><box size="0.05 0.06 0.3"/></geometry></visual>
  </link>
  <link name="link2">
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.1 0 0" rpy="0 1.5708 0"/><geometry><cylinder radius="0.03" length="0.2"/></geometry></visual>
  </link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="link1"/><origin xyz="0 0 0.1"/>
    <axis xyz="0 0 1"/><limit effort="10" velocity="2" lower="-3" upper="3"/></joint>
  <joint name="j2" type="revolute"><parent link="link1"/><child link="link2"/><origin xyz="0 0 0.3"/>
    <axis xyz="0 1 0"/><limit effort="10" velocity="2" lower="-3" upper="3"/></joint>
</robot>
"""


def _placements(asm: Assembly, geom: pin.GeometryModel, q: np.ndarray) -> dict[str, pin.SE3]:
    data, gdata = asm.create_data(), geom.createData()
    pin.updateGeometryPlacements(asm.model, data, geom, gdata, q)
    return {g.name: gdata.oMg[k] for k, g in enumerate(geom.geometryObjects)}


def test_stand_ins_join_the_joints_and_the_tool() -> None:
    asm = two_arms_box_on_table(7)
    q = two_arms_box_q(asm)
    geom = assembly_visuals(asm)
    placed = _placements(asm, geom, q)
    data = asm.create_data()
    pin.framesForwardKinematics(asm.model, data, q)
    joints = {asm.model.names[j]: data.oMi[j].translation for j in range(1, asm.model.njoints - 1)}  # arm joints
    anchors = [*joints.values(), *(a.base.translation for a in asm.arms)]
    anchors += [data.oMf[f].translation for f in asm.tool_frames.values()]
    cylinders = [g for g in geom.geometryObjects if isinstance(g.geometry, coal.Cylinder)]
    assert len(cylinders) == 2 * 6  # per arm: base to joint 1, four links, joint 7 to the tool (two offsets are 0)
    for g in cylinders:  # each end of each cylinder is a joint, a base or a tool frame
        M = placed[g.name]
        for end in (-1.0, 1.0):
            p = M.translation + end * g.geometry.halfLength * M.rotation[:, 2]
            assert min(np.linalg.norm(p - a) for a in anchors) < 1e-9, (g.name, p)
    spheres = {g.name: placed[g.name].translation for g in geom.geometryObjects if isinstance(g.geometry, coal.Sphere)}
    assert len(spheres) == len(joints) == 14
    for name, p in joints.items():
        np.testing.assert_allclose(spheres[f"{name}/sphere"], p, atol=1e-12)
    # the object is the 0.3 x 0.3 x 0.2 m box at the object's frame; the table slab lies just under the plane
    np.testing.assert_allclose(
        2 * geom.geometryObjects[geom.getGeometryId("object/box")].geometry.halfSide, [0.3, 0.3, 0.2]
    )
    np.testing.assert_allclose(placed["object/box"].translation, data.oMf[asm.object_frame].translation, atol=1e-12)
    slab = geom.geometryObjects[geom.getGeometryId("surface0/table")]
    top = placed["surface0/table"].translation[2] + slab.geometry.halfSide[2]
    assert asm.contacts[0].surface.value([0.0, 0.0, top]) == pytest.approx(-1e-3, abs=1e-12)


def test_box_size_inverts_the_box_inertia() -> None:
    np.testing.assert_allclose(box_size(RigidObject.box(3.0, [0.4, 0.25, 0.1])), [0.4, 0.25, 0.1], rtol=1e-12)
    rod = RigidObject(1.0, np.diag([1.0, 1.0, 1e-9]), name="rod")  # thin rod: no box, edges clipped positive
    assert (box_size(rod) > 0).all()


def test_urdf_visuals_are_moved_onto_the_assembly(tmp_path: Path) -> None:
    path = tmp_path / "two_boxes.urdf"
    path.write_text(_URDF)
    model = from_urdf(path, tool_frame="link2")
    visuals = pin.buildGeomFromUrdf(model, str(path), pin.GeometryType.VISUAL)
    base = pin.SE3(pin.utils.rotate("z", 0.7), np.array([0.2, -0.1, 0.05]))
    asm = Assembly([Arm(spatial_arm(6), "other"), Arm(model, "urdf", base)])
    geom = assembly_visuals(asm, arm_visuals={"urdf": visuals})
    q_arm = np.array([0.4, -0.9])
    q = pin.neutral(asm.model)
    q[asm.arm_q["urdf"]] = q_arm
    placed = _placements(asm, geom, q)
    alone_data, alone_gdata = model.createData(), visuals.createData()
    pin.updateGeometryPlacements(model, alone_data, visuals, alone_gdata, q_arm)
    assert len(visuals.geometryObjects) == 2
    for k, g in enumerate(visuals.geometryObjects):  # Pinocchio's own placement on the arm alone, moved by the base
        expected = base * alone_gdata.oMg[k]
        np.testing.assert_allclose(placed[f"urdf/{g.name}"].homogeneous, expected.homogeneous, atol=1e-12)
    assert any(name.startswith("other/") for name in placed)  # the other arm gets stand-ins
    with pytest.raises(UnknownNameError, match="nope"):
        assembly_visuals(asm, arm_visuals={"nope": visuals})
    with pytest.raises(ParameterError, match=r"must be a pinocchio\.GeometryModel, got str"):
        assembly_visuals(asm, arm_visuals={"urdf": "meshes.urdf"})  # type: ignore[dict-item]


class _FakePlant:
    """What a recorder reads from a plant: the state, the surface forces and the grasp wrenches."""

    def __init__(self, nq: int) -> None:
        self.state = SimpleNamespace(t=0.0, q=np.zeros(nq))
        self.last_surface_forces = {"contact0": 0.0}
        self.last_grasp_wrenches: dict[str, np.ndarray] = {}

    def step(self, dt: float) -> None:
        self.state = SimpleNamespace(t=self.state.t + dt, q=self.state.q + 1.0)
        self.last_surface_forces = {"contact0": 10.0 * self.state.t}


def test_arrows_act_at_the_contact_and_grasp_points() -> None:
    asm = two_arms_box_on_table(7)
    q = np.array([two_arms_box_q(asm)] * 2)
    grasp = np.array([[[1.0, -20.0, 9.8], [0.0, 20.0, 9.8]], [[2.0, -21.0, 9.0], [0.5, 19.0, 10.6]]])
    log = ViewLog(np.array([0.1, 0.2]), q, np.array([[15.0], [14.0]]), grasp)
    arrows = force_arrows(asm, log)
    assert [(a.name, a.kind) for a in arrows] == [
        ("contact0", "contact"),
        ("grasp_left", "grasp"),
        ("grasp_right", "grasp"),
    ]
    data = asm.create_data()
    pin.framesForwardKinematics(asm.model, data, q[0])
    where = [
        data.oMf[asm.model.getFrameId(n)].translation for n in ("contact0", "object/grasp_left", "object/grasp_right")
    ]
    for a, p in zip(arrows, where, strict=True):
        np.testing.assert_allclose(a.bases, [p, p], atol=1e-12)
    np.testing.assert_allclose(
        arrows[0].forces, [[0.0, 0.0, 15.0], [0.0, 0.0, 14.0]], atol=1e-12
    )  # the table pushes up
    np.testing.assert_allclose(arrows[1].forces, grasp[:, 0])
    assert auto_scale(arrows) == 0.01  # 0.25 m / 22.9 N, rounded down to 1, 2 or 5 x 10^k
    assert auto_scale(arrows, longest=1.0) == 0.02
    assert auto_scale([arrows[0]._replace(forces=np.zeros((2, 3)))]) is None


def test_recorder_keeps_one_sample_per_stride_and_the_last() -> None:
    asm = planar_two_link_on_wall()
    for fps, max_frames, steps, stride in ((50.0, 1000, 1000, 20), (50.0, 10, 1000, 112), (2000.0, 1000, 30, 1)):
        plant, rec = _FakePlant(asm.nq), ViewRecorder(asm, 1e-3, steps, fps=fps, max_frames=max_frames)
        assert rec.stride == stride
        for _ in range(steps):
            plant.step(1e-3)
            rec(plant)
        log = rec.finish()
        k = np.unique(np.r_[np.arange(1, steps + 1, stride), steps])  # steps after which a sample is kept
        np.testing.assert_allclose(log.t, 1e-3 * k, atol=1e-12)
        np.testing.assert_allclose(log.q[:, 0], k)  # the state after step k
        np.testing.assert_allclose(log.surface_forces[:, 0], 10.0 * log.t)
        assert len(log.t) <= max_frames and log.grasp_forces.shape == (len(k), 0, 3)
    for bad, match in (
        (dict(dt=0.0), "dt must be a positive number, got 0.0"),
        (dict(steps=0), "steps must be an integer >= 1, got 0"),
        (dict(fps=float("nan")), "fps must be a positive number, got nan"),
        (dict(max_frames=1), "max_frames must be an integer >= 2, got 1"),
    ):
        kw = dict(dt=1e-3, steps=10) | bad
        with pytest.raises(ParameterError, match=match):
            ViewRecorder(asm, kw.pop("dt"), kw.pop("steps"), **kw)
    with pytest.raises(ParameterError, match="nothing recorded"):
        ViewRecorder(asm, 1e-3, 10).finish()


def test_desired_path_is_on_the_plane_at_the_tangent_coordinates() -> None:
    a = 1.2
    t = np.linspace(0.0, 1.0, 11)
    y_d = 0.6 + 0.15 * np.cos(2.0 * t)
    e = 0.01 * np.sin(t)
    history = {"t": t, "signals.x_t": (y_d + e)[:, None], "signals.e_t": e[:, None]}
    path = desired_on_plane(planar_two_link_on_wall(a), history, t[::2])
    np.testing.assert_allclose(path, np.column_stack([np.full(6, a), y_d[::2], np.zeros(6)]), atol=1e-12)
    table = two_arms_box_on_table(7)  # tangent coordinates of the table are (x, y); later entries are orientation
    height = -table.contacts[0].surface.value(np.zeros(3))
    xy = np.column_stack([0.4 + 0.1 * t, -0.2 * t, 9.0 + t])
    path = desired_on_plane(table, {"t": t, "signals.x_t": xy, "signals.e_t": np.zeros_like(xy)}, t)
    np.testing.assert_allclose(path, np.column_stack([xy[:, :2], np.full(11, height)]), atol=1e-12)
    assert desired_on_plane(table, {"t": t}, t).shape == (0, 3)


def test_run_html_records_the_view_and_view_rebuilds_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "wall"
    base = ["run", "wall", "--law", "computed_torque", "--duration", "0.2", "--out", str(out), "--no-progress"]
    assert main(base) == 0  # without --html: nothing recorded, no page
    with np.load(out / "wall_computed_torque.npz") as log:
        assert not [k for k in log.files if k.startswith("view")]
    assert not list(out.glob("*.html"))
    assert main([*base, "--html"]) == 0
    page = out / "wall_computed_torque.html"
    assert "view wall_computed_torque.html: 11 frames" in capsys.readouterr().out
    text = page.read_text()
    assert page.stat().st_size < 5e6 and "<title>wall computed_torque" in text
    assert set(re.findall(r"https?://[\w./-]+", text)) <= {"http://www.w3.org/1999/xhtml"}  # nothing to fetch
    log = read_view_log(out / "wall_computed_torque.npz")
    np.testing.assert_allclose(log.t, np.r_[0.001:0.2:0.02, 0.2], atol=1e-12)
    # the seed's wall task: the tip on x = a, 10 N on the wall, the desired height y0 + A cos(w t)
    asm = assembly_from_scene(log.scene)
    data = asm.create_data()
    tool = asm.model.getFrameId("arm/tool")
    for q in log.q:
        pin.framesForwardKinematics(asm.model, data, q)
        assert abs(data.oMf[tool].translation[0] - WALL["a"]) < 1e-9
    np.testing.assert_allclose(log.surface_forces[-3:, 0], WALL["lambda_d"], atol=1e-6)
    y_d = WALL["y0"] + WALL["amplitude"] * np.cos(WALL["omega"] * log.t)
    np.testing.assert_allclose(log.desired[:, 1], y_d, atol=1e-3)  # the last sample uses the last step's target
    np.testing.assert_allclose(log.desired[:, [0, 2]], [[WALL["a"], 0.0]] * len(log.t), atol=1e-12)
    assert main(["view", str(out / "wall_computed_torque.npz"), "--out", str(tmp_path / "again.html")]) == 0
    assert "<title>wall computed_torque" in (tmp_path / "again.html").read_text()


def test_view_errors_are_one_line_naming_the_problem(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.npz"
    bad.write_text("not a zip")
    plain = tmp_path / "plain.npz"
    np.savez(plain, t=np.zeros(3))
    for path, message in (
        (tmp_path / "missing.npz", f"no such log file: '{tmp_path / 'missing.npz'}'"),
        (bad, "is not a readable npz log"),
        (plain, "has no view recording (no key 'view__scene'): rerun the scenario with --html"),
    ):
        assert main(["view", str(path)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("qphybrid view: error: ") and message in err, err
    with pytest.raises(ViewLogError, match="scenario 'moon'; viewable scenarios: cooperative, wall"):
        assembly_from_scene({"scenario": "moon"})
    with pytest.raises(ViewLogError, match="do not rebuild scenario 'cooperative'"):
        assembly_from_scene({"scenario": "cooperative", "params": {"legs": 4}})
    shapes = dict(t=np.zeros(3), q=np.zeros((2, 2)), surface_forces=np.zeros((3, 1)), grasp_forces=np.zeros((3, 0, 3)))
    with pytest.raises(ViewLogError, match=r"'view__q' has shape \(2, 2\); want 3 rows"):
        ViewLog.from_arrays(
            {f"view.{k}": v for k, v in shapes.items()} | {"view.desired": np.zeros((0, 3)), "view.scene": "{}"}
        )
    asm = planar_two_link_on_wall()
    log = ViewLog(np.array([0.1]), np.zeros((1, 2)), np.zeros((1, 1)), np.zeros((1, 0, 3)))
    with pytest.raises(ViewError, match="force_scale must be a positive number of metres per newton, got -1"):
        write_html(asm, log, tmp_path / "x.html", force_scale=-1.0)
    with pytest.raises(ViewError, match=r"shape \(1, 3\); the assembly needs nq = 2"):
        write_html(asm, ViewLog(log.t, np.zeros((1, 3)), log.surface_forces, log.grasp_forces), tmp_path / "x.html")
    with pytest.raises(ViewError, match=r"camera must be a non-zero direction \(3 numbers\), got \[0, 0, 0\]"):
        write_html(asm, log, tmp_path / "x.html", camera=[0, 0, 0])
    with pytest.raises(ViewError, match=r"the directory .*nowhere' does not exist"):
        write_html(asm, log, tmp_path / "nowhere" / "x.html")
