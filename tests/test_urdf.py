"""URDF arms: the shipped panda7 against its published DH table, mimic joints, locking, SRDF postures, bad files."""

from __future__ import annotations

from xml.etree import ElementTree

import numpy as np
import pinocchio as pin
import pytest

from formulations.arms import DATA_DIR, from_urdf, neutral_configuration, panda7, reference_posture
from formulations.assembly import Arm, Assembly
from formulations.errors import (
    ModelLoadError,
    NonFiniteError,
    NotSPDError,
    ParameterError,
    ShapeError,
    UnknownNameError,
)

RNG = np.random.default_rng(12)
URDF = DATA_DIR / "panda7.urdf"
SRDF = DATA_DIR / "panda7.srdf"

# The Franka Panda's modified (Craig) DH table, (a_{i-1}, d_i, alpha_{i-1}), and the flange d, typed from the
# Franka Control Interface documentation ("Robot and interface specifications"), as are the limits below.
PANDA_DH = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -np.pi / 2),
    (0.0, 0.316, np.pi / 2),
    (0.0825, 0.0, np.pi / 2),
    (-0.0825, 0.384, -np.pi / 2),
    (0.0, 0.0, np.pi / 2),
    (0.088, 0.0, np.pi / 2),
]
PANDA_Q_MAX = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
PANDA_Q_MIN = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
PANDA_QD_MAX = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]
PANDA_TAU_MAX = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _trans(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def dh_flange(q: np.ndarray) -> np.ndarray:
    """The flange pose by Craig's convention: prod Rx(alpha) Tx(a) Rz(theta) Tz(d), then Tz(0.107)."""
    T = np.eye(4)
    for (a, d, alpha), theta in zip(PANDA_DH, q, strict=True):
        T = T @ _rot_x(alpha) @ _trans(a, 0, 0) @ _rot_z(theta) @ _trans(0, 0, d)
    return T @ _trans(0, 0, 0.107)


def test_panda7_has_the_published_kinematics_and_limits():
    model = panda7()
    data = model.createData()
    flange = model.getFrameId("link8")
    for _ in range(10):
        q = RNG.uniform(PANDA_Q_MIN, PANDA_Q_MAX)
        pin.framesForwardKinematics(model, data, q)
        np.testing.assert_allclose(data.oMf[flange].homogeneous, dh_flange(q), atol=1e-12)
        # the tool centre point: 0.1034 m along the hand z axis, which is the flange's turned by -45 deg about z
        tcp = dh_flange(q) @ _rot_z(-np.pi / 4) @ _trans(0, 0, 0.1034)
        np.testing.assert_allclose(data.oMf[model.getFrameId("tool")].homogeneous, tcp, atol=1e-12)
    np.testing.assert_array_equal(model.upperPositionLimit, PANDA_Q_MAX)
    np.testing.assert_array_equal(model.lowerPositionLimit, PANDA_Q_MIN)
    np.testing.assert_array_equal(model.upperVelocityLimit, PANDA_QD_MAX)
    np.testing.assert_array_equal(model.upperEffortLimit, PANDA_TAU_MAX)
    assert 15.0 < sum(i.mass for i in model.inertias) < 20.0  # about the real arm's 18 kg


def test_the_mimic_finger_follows_its_leader():
    """With ``mimic`` the right finger has no coordinate: M equals T^T M_full T of the model with two free fingers."""
    mimic = panda7(fingers=True)
    free = from_urdf(URDF, mimic=False)
    assert (mimic.nq, free.nq) == (8, 9)
    T = np.zeros((9, 8))
    T[:8, :8] = np.eye(8)
    T[8, 7] = 1.0  # finger_joint2 = finger_joint1 (multiplier 1, offset 0 in the URDF)
    dm, df = mimic.createData(), free.createData()
    for _ in range(5):
        q = np.r_[RNG.uniform(PANDA_Q_MIN, PANDA_Q_MAX), RNG.uniform(0.0, 0.04)]
        v = RNG.normal(size=8)
        np.testing.assert_allclose(pin.crba(mimic, dm, q), T.T @ pin.crba(free, df, T @ q) @ T, atol=1e-12)
        np.testing.assert_allclose(
            pin.rnea(mimic, dm, q, v, np.zeros(8)), T.T @ pin.rnea(free, df, T @ q, T @ v, np.zeros(9)), atol=1e-10
        )
        pin.framesForwardKinematics(mimic, dm, q)
        left = dm.oMf[mimic.getFrameId("leftfinger")].translation
        right = dm.oMf[mimic.getFrameId("rightfinger")].translation
        assert np.linalg.norm(left - right) == pytest.approx(2.0 * q[7], abs=1e-12)


def test_locking_the_leader_locks_its_mimic_at_the_given_opening():
    model = from_urdf(URDF, locked_joints={"finger_joint1": 0.03}, tool_frame="tcp")
    assert model.nq == 7 and not model.existJointName("finger_joint2")
    full = from_urdf(URDF, mimic=False)
    dr, df = model.createData(), full.createData()
    q = RNG.uniform(PANDA_Q_MIN, PANDA_Q_MAX)
    pin.framesForwardKinematics(model, dr, q)
    pin.framesForwardKinematics(full, df, np.r_[q, 0.03, 0.03])
    for name in ("leftfinger", "rightfinger", "tcp"):
        assert dr.oMf[model.getFrameId(name)].isApprox(df.oMf[full.getFrameId(name)], 1e-12)
    np.testing.assert_allclose(pin.crba(model, dr, q), pin.crba(full, df, np.r_[q, 0.03, 0.03])[:7, :7], atol=1e-12)


def _srdf_states() -> dict[str, dict[str, float]]:
    root = ElementTree.parse(SRDF).getroot()
    return {
        s.get("name"): {j.get("name"): float(j.get("value")) for j in s.iter("joint")} for s in root.iter("group_state")
    }


def test_srdf_postures_are_read_and_reduced_with_the_locked_joints():
    states = _srdf_states()
    hand = panda7(fingers=True)
    arm = panda7()
    for name in ("default", "ready"):
        want = [states[name][f"joint{k}"] for k in range(1, 8)]
        np.testing.assert_allclose(reference_posture(hand, name), [*want, states[name]["finger_joint1"]])
        np.testing.assert_allclose(reference_posture(arm, name), want)
    np.testing.assert_allclose(neutral_configuration(arm), reference_posture(arm, "default"))
    with pytest.raises(UnknownNameError, match=r"unknown reference posture 'home'.*'default'"):
        reference_posture(arm, "home")


def test_neutral_configuration_is_within_the_limits_without_an_srdf():
    """pin.neutral puts joint 4 (range [-3.07, -0.07]) at 0; the neutral configuration puts it mid-range."""
    model = from_urdf(URDF, locked_joints=["finger_joint1"], tool_frame="tcp")
    q = neutral_configuration(model)
    assert pin.neutral(model)[3] == 0.0
    assert q[3] == pytest.approx(0.5 * (PANDA_Q_MIN[3] + PANDA_Q_MAX[3]))
    np.testing.assert_array_equal(np.delete(q, 3), 0.0)
    assert np.all(q >= model.lowerPositionLimit) and np.all(q <= model.upperPositionLimit)


def _edited(tmp_path, old: str, new: str):
    text = URDF.read_text()
    assert old in text
    path = tmp_path / "edited.urdf"
    path.write_text(text.replace(old, new, 1))
    return path


def test_bad_urdf_input_gets_a_typed_error_naming_it(tmp_path):
    with pytest.raises(ModelLoadError, match=r"must be a file path.*None"):
        from_urdf(None)  # type: ignore[arg-type]
    with pytest.raises(ModelLoadError, match=r"not found: '.*nowhere.urdf'"):
        from_urdf(tmp_path / "nowhere.urdf")
    with pytest.raises(ShapeError, match="value of locked joint 'finger_joint1' must be a number, got 'wide'"):
        from_urdf(URDF, locked_joints={"finger_joint1": "wide"})
    with pytest.raises(NonFiniteError, match="value of locked joint 'finger_joint1' must be finite, got nan"):
        from_urdf(URDF, locked_joints={"finger_joint1": float("nan")})
    with pytest.raises(ParameterError, match="locked_joints must be a sequence"):
        from_urdf(URDF, locked_joints="finger_joint1")
    with pytest.raises(ParameterError, match=r"link 'link3' has a negative mass -3.23 kg"):
        from_urdf(_edited(tmp_path, '<mass value="3.23"/>', '<mass value="-3.23"/>'))
    bad_inertia = _edited(tmp_path, 'ixx="0.0433632"', 'ixx="-0.01"')
    with pytest.raises(NotSPDError, match=r"link 'link1' has a non-physical inertia"):
        from_urdf(bad_inertia)
    triangle = _edited(tmp_path, 'izz="0.0121765"', 'izz="0.1"')  # larger than ixx + iyy = 0.087
    with pytest.raises(NotSPDError, match=r"link 'link1' has a non-physical inertia"):
        from_urdf(triangle)
    with pytest.raises(ModelLoadError, match="could not parse URDF"):
        from_urdf(_edited(tmp_path, "</robot>", "</robt>"))
    with pytest.raises(ModelLoadError, match="SRDF file not found"):
        from_urdf(URDF, srdf=tmp_path / "none.srdf")


def test_the_actuated_selection_leaves_a_passive_finger_out_of_S():
    """The finger is passive: the plant's torques exclude it (reference: M^-1 (S^T tau - h) with tau_finger = 0;
    ABA does not take mimic joints, CRBA and RNEA do, see the test above)."""
    from sim.plant import Plant

    model = panda7(fingers=True)
    joints = [f"joint{k}" for k in range(1, 8)]
    asm = Assembly([Arm(model, "arm", actuated=joints)])
    assert asm.n_actuated == 7 and asm.nv == 8
    np.testing.assert_array_equal(asm.actuated_v, np.arange(7))
    np.testing.assert_array_equal(asm.S, np.eye(8)[:7])
    limits = asm.joint_limits()
    assert limits.names == tuple(f"arm/{j}" for j in joints)
    passive = asm.joint_limits(include_passive=True)
    assert passive.names[-1] == "arm/finger_joint1" and passive.effort[-1] == 0.0 and not passive.actuated[-1]
    q = np.r_[reference_posture(model, "default")]
    tau = RNG.normal(size=7)
    plant = Plant(asm, 1e-3, check_stability=False)
    qdd, _ = plant.forward_dynamics(q, np.zeros(8), tau)
    data = model.createData()
    h = pin.rnea(model, data, q, np.zeros(8), np.zeros(8))
    np.testing.assert_allclose(qdd, np.linalg.solve(pin.crba(model, data, q), np.r_[tau, 0.0] - h), atol=1e-9)
    with pytest.raises(UnknownNameError, match="unknown movable joint of arm 'arm' 'finger_joint2'"):
        Arm(model, "arm", actuated=["finger_joint2"])
    with pytest.raises(ParameterError, match="names a joint twice"):
        Arm(model, "arm", actuated=["joint1", "joint1"])


def test_the_disturbance_sees_the_actuated_joints_only_beside_a_passive_finger():
    """T_u(t, q_a, qd_a) (seed Part I eq 1) gets one q_i per qd_i: the passive finger is in neither.

    Reference: M qdd + h + S^T T_u = S^T tau with T_u the seed's polynomial at (q[:7], v[:7]), by CRBA and RNEA.
    """
    from sim.disturbances import seed_polynomial
    from sim.plant import Plant

    model = panda7(fingers=True)
    asm = Assembly([Arm(model, "arm", actuated=[f"joint{k}" for k in range(1, 8)])])
    np.testing.assert_array_equal(asm.actuated_q, np.arange(7))
    seen: list[tuple[np.ndarray, np.ndarray]] = []
    T_u = seed_polynomial(omega_f=1.0)

    def recording(t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        seen.append((q.copy(), qd.copy()))
        return T_u(t, q, qd)

    plant = Plant(asm, 1e-3, disturbance=recording, check_stability=False)
    q = np.r_[reference_posture(model, "default")]
    q[7] = 0.02  # the finger opened: its coordinate differs from every arm joint's
    v, tau = RNG.normal(size=8), RNG.normal(size=7)
    qdd, _ = plant.forward_dynamics(q, v, tau, t=0.3)
    np.testing.assert_array_equal(seen[-1][0], q[:7])
    np.testing.assert_array_equal(seen[-1][1], v[:7])
    data = model.createData()
    rhs = np.r_[tau - T_u(0.3, q[:7], v[:7]), 0.0] - pin.rnea(model, data, q, v, np.zeros(8))
    np.testing.assert_allclose(qdd, np.linalg.solve(pin.crba(model, data, q), rhs), atol=1e-9)


def test_a_continuous_joint_gives_the_disturbance_its_angle():
    """A continuous joint's configuration is (cos, sin): T_u sees the angle, atan2(sin, cos)."""
    from sim.plant import Plant

    model = pin.Model()
    j1 = model.addJoint(0, pin.JointModelRUBZ(), pin.SE3.Identity(), "wrist")
    model.appendBodyToJoint(
        j1, pin.Inertia(1.0, np.array([0.3, 0.0, 0.0]), np.diag([0.01, 0.02, 0.03])), pin.SE3.Identity()
    )
    j2 = model.addJoint(j1, pin.JointModelRY(), pin.SE3(np.eye(3), np.array([0.5, 0.0, 0.0])), "elbow")
    model.appendBodyToJoint(
        j2, pin.Inertia(0.5, np.array([0.2, 0.0, 0.0]), np.diag([0.01, 0.01, 0.01])), pin.SE3.Identity()
    )
    model.addFrame(pin.Frame("tool", j2, pin.SE3(np.eye(3), np.array([0.4, 0.0, 0.0])), pin.FrameType.OP_FRAME))
    asm = Assembly([Arm(model, "arm")])
    assert asm.nq == 3 and asm.nv == 2 and asm.actuated_q is None
    angle = 2.5
    q = np.array([np.cos(angle), np.sin(angle), -0.4])
    np.testing.assert_allclose(asm.actuated_coordinates(q), [angle, -0.4], atol=1e-12)
    seen: list[np.ndarray] = []
    plant = Plant(asm, 1e-3, disturbance=lambda t, qa, qd: seen.append(qa.copy()) or np.zeros(2), check_stability=False)
    plant.forward_dynamics(q, np.zeros(2), np.zeros(2))
    np.testing.assert_allclose(seen[-1], [angle, -0.4], atol=1e-12)
