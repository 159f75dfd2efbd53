"""Joint limits: the assembly's table of them, the plant's crossing reports, and the cooperative run on panda7 arms."""

from __future__ import annotations

from xml.etree import ElementTree

import numpy as np
import pytest

from formulations.arms import DATA_DIR, neutral_configuration, panda7
from formulations.assembly import Arm, Assembly
from formulations.errors import QPHybridError
from sim.plant import Plant
from sim.scenes import two_arms_box

URDF = DATA_DIR / "panda7.urdf"


def urdf_joint_table() -> dict[str, dict[str, float]]:
    """``{joint: {lower, upper, velocity, effort}}`` of the revolute joints, read from the URDF text."""
    root = ElementTree.parse(URDF).getroot()
    return {
        j.get("name"): {k: float(j.find("limit").get(k)) for k in ("lower", "upper", "velocity", "effort")}
        for j in root.iter("joint")
        if j.get("type") == "revolute"
    }


def test_joint_limits_name_every_actuated_joint_with_the_urdf_values():
    asm = two_arms_box(arm=panda7())
    limits = asm.joint_limits()
    table = urdf_joint_table()
    assert limits.names == tuple(f"{a}/joint{k}" for a in ("left", "right") for k in range(1, 8))
    np.testing.assert_array_equal(limits.v_index, asm.actuated_v)
    for k, name in enumerate(limits.names):
        row = table[name.split("/")[1]]
        assert (limits.lower[k], limits.upper[k]) == (row["lower"], row["upper"])
        assert (limits.velocity[k], limits.effort[k]) == (row["velocity"], row["effort"])
        assert asm.model.names[asm.model.joints[1 + k].id] == name  # q_index points at that joint
        assert limits.q_index[k] == asm.model.joints[asm.model.getJointId(name)].idx_q
    np.testing.assert_array_equal(limits.effort, asm.effort_limits())


def falling_arm() -> tuple[Plant, np.ndarray]:
    asm = Assembly([Arm(panda7(), "arm")])
    return Plant(asm, 1e-3, q0=neutral_configuration(asm.arms[0].model)), np.zeros(7)


def test_the_plant_reports_a_crossing_with_joint_time_value_and_limit():
    """No controller: the unpowered arm falls through its limits. Reference: a scan of the recorded states."""
    plant, tau = falling_arm()
    assert plant.limit_events == []
    qs, vs, ts = [plant.q.copy()], [plant.v.copy()], [plant.t]
    for _ in range(300):
        plant.step(tau)
        qs.append(plant.q.copy())
        vs.append(plant.v.copy())
        ts.append(plant.t)
    Q, V = np.array(qs), np.array(vs)
    table = urdf_joint_table()
    lo4, vmax6 = table["joint4"]["lower"], table["joint6"]["velocity"]
    k = int(np.argmax(Q[:, 3] < lo4))  # first state past joint 4's lower limit
    assert k > 0
    (ev,) = [e for e in plant.limit_events if e.joint == "arm/joint4" and e.kind == "position"]
    assert ts[k - 1] <= ev.time <= ts[k] and ev.value == Q[k, 3] and ev.limit == lo4
    kv = int(np.argmax(np.abs(V[:, 5]) > vmax6))
    (ev6,) = [e for e in plant.limit_events if e.joint == "arm/joint6" and e.kind == "velocity"]
    assert ts[kv - 1] <= ev6.time <= ts[kv] and ev6.value == V[kv, 5] and abs(ev6.limit) == vmax6
    rec = plant.joint_limit_report.records[("arm/joint4", "position")]
    assert rec.steps == int((Q[1:, 3] < lo4).sum()) and rec.worst_value == Q[1:, 3].min()
    summary = plant.joint_limit_report.summary()
    assert "arm/joint4 position: first at t=" in summary and f"lower limit {lo4:.4g}" in summary
    # a start beyond a limit is an event at the reset time
    q_bad = neutral_configuration(plant.assembly.arms[0].model)
    q_bad[3] = 0.1
    plant.reset(q_bad)
    assert [(e.time, e.joint, e.kind, e.value) for e in plant.limit_events] == [(0.0, "arm/joint4", "position", 0.1)]


def test_a_run_within_the_limits_reports_none():
    plant, _ = falling_arm()
    model = plant.assembly.model
    data = model.createData()
    import pinocchio as pin

    for _ in range(50):  # gravity compensation: the arm holds still
        plant.step(pin.computeGeneralizedGravity(model, data, plant.q))
    assert plant.joint_limit_report.ok and plant.limit_events == []
    assert plant.joint_limit_report.summary() == "joint limits: no position or velocity limit crossed in 50 steps"


@pytest.mark.slow
def test_two_panda7_arms_slide_the_box_within_their_limits(tmp_path, capsys):
    """The cooperative scenario (HybridController + CooperativeAccelerationLaw) on two shipped panda7 arms."""
    from sim.scenario_cooperative import COOP, run_cooperative

    out = run_cooperative(tmp_path, robot="panda7", duration=0.8, progress=False)
    H = out["histories"]["computed_torque"]
    e = np.linalg.norm(H["error"][:, :2], axis=1)
    assert e.max() < 5e-4  # the box tracks its slide to half a millimetre
    table = urdf_joint_table()
    effort = np.array([table[f"joint{k}"]["effort"] for k in range(1, 8)] * 2)
    assert np.all(np.abs(H["tau"]) <= effort * (1 + 1e-9))  # within the URDF's effort limits
    # the QP had a joint-limit row per joint (position and velocity from the URDF), never needing its slack
    assert H["joint_limit_active"].shape == (800, 14) and H["slacks.joint_limits"].max() < 1e-9
    assert np.all(H["mode"] == "hard")
    data = np.load(tmp_path / "cooperative_computed_torque.npz")
    assert abs(data["table_force"][-1] - COOP["lambda_d"]) < 1e-6
    assert abs(data["squeeze"][-1] - COOP["squeeze"]) < 1e-6
    assert out["rows"][0]["law"] == "computed_torque (7-DoF)"
    printed = capsys.readouterr().out
    assert "computed_torque: joint limits: no position or velocity limit crossed in 800 steps" in printed


def test_the_robot_option_says_how_to_install_a_missing_package(monkeypatch, capsys):
    import formulations.robots as robots
    from sim.cli import main

    monkeypatch.setattr(robots, "PACKAGE", "no-such-robot-package-for-qphybrid")
    with pytest.raises(robots.RobotPackageMissingError, match=r"pip install 'qphybrid\[robots\]'"):
        robots.load_robot("panda")
    assert main(["run", "cooperative", "--robot", "panda", "--out", "out/never"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pip install 'qphybrid[robots]'" in err
    assert main(["run", "cooperative", "--robot", "iiwa14"]) == 2
    assert "unknown robot 'iiwa14'; valid: panda, ur5, panda7" in capsys.readouterr().err
    with pytest.raises(QPHybridError, match="unknown robot"):
        robots.load_robot("iiwa14")
