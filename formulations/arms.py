"""Arms: the seed's planar two-link, a realistic spatial arm built in code, and any URDF.

Every builder returns a plain :class:`pinocchio.Model` with joint, velocity and
effort limits and a frame named ``"tool"`` at the end effector.  No mesh files.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from os import PathLike
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pinocchio as pin

from formulations._checks import as_vector, finite, positive
from formulations.errors import ModelLoadError, NotSPDError, ParameterError, UnknownNameError
from formulations.limits import finite_bounds, into_bounds

TOOL_FRAME = "tool"
#: The robot descriptions shipped with qphybrid (no meshes).
DATA_DIR = Path(__file__).resolve().parent / "data"


def planar_two_link(
    l1: float = 1.0,
    l2: float = 1.0,
    m1: float = 1.0,
    m2: float = 1.0,
    g: float = 9.8,
    *,
    effort_limit: float = 1.0e3,
    velocity_limit: float = 1.0e2,
) -> pin.Model:
    """The two-link planar arm of seed Part I section 5 (Fig. 2) and Part II section 4 (Fig. 6).

    Both joints rotate about the world z axis; the arm moves in the x-y plane
    with gravity ``(0, -g, 0)``, and ``q_i`` is measured from the x axis, so
    the tip is at ``x = l1 c1 + l2 c12``, ``y = l1 s1 + l2 s12`` (Part II
    section 4).  The masses are points at the distal end of each link, which
    gives exactly the seed's closed forms (Part I section 5):

    - ``M = [[m2 l2^2 + 2 m2 l1 l2 c2 + (m1+m2) l1^2, m2 l2^2 + m2 l1 l2 c2], [., m2 l2^2]]``
    - ``G = [m2 l2 g c12 + (m1+m2) l1 g c1, m2 l2 g c12]``
    - ``C(q, qd) qd = [-m2 l1 l2 s2 (2 qd1 qd2 + qd2^2), m2 l1 l2 s2 qd1^2]``.

    Note on C: the matrix the seed prints, ``[[-2h qd2, -h qd2], [h qd1, 0]]``
    with ``h = m2 l1 l2 s2``, factors ``C qd`` correctly but does *not* make
    ``M' - 2C`` skew-symmetric (its (1,1) entry is ``2h qd2``), although the
    seed's Property 3 relies on that.  The Christoffel matrix
    ``[[-h qd2, -h (qd1 + qd2)], [h qd1, 0]]``, which Pinocchio's
    ``computeCoriolisMatrix`` returns and :func:`formulations.dynamics.coriolis_matrix`
    uses, has the same product and the skew property.

    The parameter vector of the seed is ``Theta = [l1, l2, m1, m2]``; a nominal
    model with ``Theta_0`` is ``planar_two_link(*Theta_0)``.
    """
    l1, l2 = positive(l1, "l1"), positive(l2, "l2")
    m1, m2 = positive(m1, "m1"), positive(m2, "m2")
    g = positive(g, "g", strict=False)
    model = pin.Model()
    model.name = "planar_two_link"
    model.gravity = pin.Motion(np.array([0.0, -g, 0.0]), np.zeros(3))
    limits = dict(
        max_effort=np.array([effort_limit]),
        max_velocity=np.array([velocity_limit]),
        min_config=np.array([-2.0 * np.pi]),
        max_config=np.array([2.0 * np.pi]),
    )
    parent = 0
    for k, (length, mass) in enumerate(((l1, m1), (l2, m2)), start=1):
        placement = pin.SE3(np.eye(3), np.array([l1, 0.0, 0.0]) if k == 2 else np.zeros(3))
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{k}", **limits)
        point_mass = pin.Inertia(mass, np.array([length, 0.0, 0.0]), np.zeros((3, 3)))
        model.appendBodyToJoint(jid, point_mass, pin.SE3.Identity())
        joint_frame = model.addJointFrame(jid, 0)
        model.addBodyFrame(f"link{k}", jid, pin.SE3.Identity(), joint_frame)
        parent = jid
    model.addFrame(pin.Frame(TOOL_FRAME, parent, pin.SE3(np.eye(3), np.array([l2, 0.0, 0.0])), pin.FrameType.OP_FRAME))
    return model


# Spatial arm geometry: joint axes and the offset of each joint along the previous link's z axis.
# 7 DoF: z-y-z-y-z-y-z (an anthropomorphic redundant arm, upper arm and forearm 0.4 m).
# 6 DoF: z-y-y-z-y-z with a spherical wrist (non-redundant, for the seed's square Jacobians).
_SPATIAL_GEOMETRY: dict[int, dict[str, Sequence]] = {
    7: dict(
        axes="zyzyzyz",
        offsets=(0.34, 0.0, 0.20, 0.20, 0.20, 0.20, 0.0),
        masses=(4.0, 4.0, 3.0, 2.7, 1.7, 1.8, 0.3),
        effort=(176.0, 176.0, 110.0, 110.0, 110.0, 40.0, 40.0),
        velocity=(1.71, 1.71, 1.75, 2.27, 2.44, 3.14, 3.14),
        position=(2.96, 2.09, 2.96, 2.09, 2.96, 2.09, 3.05),
        neutral=(0.0, 0.6, 0.0, -1.2, 0.0, 0.9, 0.0),
    ),
    6: dict(
        axes="zyyzyz",
        offsets=(0.34, 0.0, 0.40, 0.40, 0.0, 0.0),
        masses=(4.0, 4.0, 3.0, 1.7, 1.8, 0.3),
        effort=(176.0, 176.0, 110.0, 40.0, 40.0, 40.0),
        velocity=(1.71, 1.71, 1.75, 2.44, 3.14, 3.14),
        position=(2.96, 2.09, 2.6, 2.96, 2.09, 3.05),
        neutral=(0.0, 0.5, 1.0, 0.0, 0.6, 0.0),
    ),
}
_AXIS_JOINTS = {"x": pin.JointModelRX, "y": pin.JointModelRY, "z": pin.JointModelRZ}


def _cylinder(mass: float, length: float, radius: float = 0.06) -> pin.Inertia:
    """A solid cylinder along +z from the joint origin, CoM at mid-length."""
    length = max(length, 0.08)
    ixx = mass * (3.0 * radius**2 + length**2) / 12.0
    izz = 0.5 * mass * radius**2
    return pin.Inertia(mass, np.array([0.0, 0.0, 0.5 * length]), np.diag([ixx, ixx, izz]))


def spatial_arm(
    ndof: int = 7,
    *,
    mass_scale: float = 1.0,
    effort_scale: float = 1.0,
    tool_length: float = 0.126,
    gravity: float = 9.81,
) -> pin.Model:
    """A realistic spatial arm built in code: 7-DoF (redundant) or 6-DoF (non-redundant).

    The 7-DoF arm has the z-y-z-y-z-y-z layout and the inertias, joint limits,
    velocity limits and effort limits of common lightweight collaborative arms
    (0.4 m upper arm and forearm, about 18 kg in all).  The 6-DoF arm has a
    shoulder, an elbow and a spherical wrist, so its 6x6 Jacobian is square as
    the seed's constraint-space transformations need (Part II eq 22, Part III
    eq 37; ``docs/architecture.md``, "Redundancy").  Links are solid cylinders; the frame
    ``"tool"`` sits ``tool_length`` beyond the last joint.  A bent, non-singular
    configuration is stored as ``model.referenceConfigurations["neutral"]``.

    ``mass_scale`` scales every link mass and inertia (a nominal model with
    wrong masses); ``effort_scale`` scales the effort limits (a weaker arm).
    """
    if ndof not in _SPATIAL_GEOMETRY:
        raise ParameterError(f"spatial_arm supports ndof in {sorted(_SPATIAL_GEOMETRY)}, got ndof={ndof!r}")
    mass_scale = positive(mass_scale, "mass_scale")
    effort_scale = positive(effort_scale, "effort_scale")
    tool_length = positive(tool_length, "tool_length", strict=False)
    geo = _SPATIAL_GEOMETRY[ndof]
    model = pin.Model()
    model.name = f"spatial_arm_{ndof}dof"
    model.gravity = pin.Motion(np.array([0.0, 0.0, -positive(gravity, "gravity", strict=False)]), np.zeros(3))
    offsets = (*geo["offsets"], tool_length)
    parent = 0
    for k in range(ndof):
        placement = pin.SE3(np.eye(3), np.array([0.0, 0.0, offsets[k]]))
        jid = model.addJoint(
            parent,
            _AXIS_JOINTS[geo["axes"][k]](),
            placement,
            f"joint{k + 1}",
            max_effort=np.array([effort_scale * geo["effort"][k]]),
            max_velocity=np.array([geo["velocity"][k]]),
            min_config=np.array([-geo["position"][k]]),
            max_config=np.array([geo["position"][k]]),
        )
        model.appendBodyToJoint(jid, _cylinder(mass_scale * geo["masses"][k], offsets[k + 1]), pin.SE3.Identity())
        joint_frame = model.addJointFrame(jid, 0)
        model.addBodyFrame(f"link{k + 1}", jid, pin.SE3.Identity(), joint_frame)
        parent = jid
    tool = pin.SE3(np.eye(3), np.array([0.0, 0.0, tool_length]))
    model.addFrame(pin.Frame(TOOL_FRAME, parent, tool, pin.FrameType.OP_FRAME))
    model.referenceConfigurations["neutral"] = np.array(geo["neutral"], dtype=float)
    return model


def from_urdf(
    path: str | PathLike[str],
    *,
    locked_joints: Sequence[str] | Mapping[str, float] = (),
    tool_frame: str | None = None,
    srdf: str | PathLike[str] | None = None,
    mimic: bool = True,
) -> pin.Model:
    """Load any URDF (no meshes needed), check its inertias, and lock the named joints.

    - ``locked_joints``: joint names (locked at :func:`neutral_configuration`, so
      at an SRDF's ``"default"`` posture if given) or a mapping ``name -> value``.
      Locking a joint that other joints mimic locks those too.
    - ``tool_frame``: a frame of the URDF; a frame ``"tool"`` is added at the
      same place, so the rest of qphybrid finds the end effector by one name.
    - ``srdf``: an SRDF whose ``group_state`` s become
      ``model.referenceConfigurations`` (``"default"``, ``"ready"``, ...;
      ``pin.loadReferenceConfigurations``), reduced with the locked joints.
    - ``mimic``: a ``<mimic>`` joint follows its leader (``pin.buildModelFromUrdf(...,
      mimic=True)``: no coordinate of its own); False makes it an independent joint.

    Raises :class:`ModelLoadError` (no such file, unparsable), :class:`ParameterError`
    or :class:`NotSPDError` naming the link (negative mass, an inertia that is not
    positive semi-definite or breaks the triangle inequality), :class:`UnknownNameError`
    (joint, frame), :class:`NonFiniteError` / :class:`ShapeError` (a locked value).
    """
    if path is None or not isinstance(path, str | PathLike):
        raise ModelLoadError(f"the URDF path must be a file path (str or os.PathLike), got {path!r}")
    path = Path(path)
    if not path.is_file():
        raise ModelLoadError(f"URDF file not found: {str(path)!r}")
    check_urdf_inertias(path)
    try:
        model = pin.buildModelFromUrdf(str(path), mimic=bool(mimic))
    except (RuntimeError, ValueError) as exc:
        raise ModelLoadError(f"could not parse URDF {str(path)!r}: {exc}") from exc
    if srdf is not None:
        load_reference_postures(model, srdf)
    joint_names = [str(n) for n in model.names][1:]
    if isinstance(locked_joints, str):
        raise ParameterError(f"locked_joints must be a sequence of joint names or a mapping, got {locked_joints!r}")
    values = dict(locked_joints) if isinstance(locked_joints, Mapping) else dict.fromkeys(locked_joints, None)
    if values:
        q_ref = neutral_configuration(model)
        ids = []
        for name, value in values.items():
            if not model.existJointName(name):
                raise UnknownNameError("joint", name, joint_names)
            jid = model.getJointId(name)
            if value is not None:
                if model.joints[jid].nq != 1:
                    raise ParameterError(f"locked joint {name!r} has nq={model.joints[jid].nq}; give no value for it")
                q_ref[model.joints[jid].idx_q] = finite(value, f"value of locked joint {name!r}")
            ids.append(jid)
        followers = [
            int(f) for lead, f in zip(model.mimicked_joints, model.mimicking_joints, strict=True) if lead in ids
        ]
        model = pin.buildReducedModel(model, sorted(set(ids + followers)), q_ref)
    if tool_frame is not None:
        if not model.existFrame(tool_frame):
            raise UnknownNameError("frame", tool_frame, [f.name for f in model.frames])
        frame = model.frames[model.getFrameId(tool_frame)]
        model.addFrame(pin.Frame(TOOL_FRAME, frame.parentJoint, frame.placement, pin.FrameType.OP_FRAME))
    return model


def panda7(*, fingers: bool = False) -> pin.Model:
    """The shipped ``data/panda7.urdf``: the Franka Panda's kinematics and limits, approximate inertias.

    A 7-DoF arm (joint, velocity and effort limits of the real one; see the
    file's header for the sources) with a two-finger hand whose second finger
    mimics the first.  ``fingers=False`` (default) locks the fingers at the
    SRDF's ``"default"`` opening; the tool frame is the hand's centre point
    ``"tcp"``; ``data/panda7.srdf`` supplies the ``"default"`` and ``"ready"``
    postures.
    """
    locked = () if fingers else ("finger_joint1",)
    return from_urdf(DATA_DIR / "panda7.urdf", locked_joints=locked, tool_frame="tcp", srdf=DATA_DIR / "panda7.srdf")


def check_urdf_inertias(path: str | PathLike[str]) -> None:
    """Reject a URDF link whose ``<inertial>`` is not physical, naming the link.

    The mass must be finite and >= 0; the inertia matrix (about the CoM) must be
    finite, positive semi-definite (a point mass has zero inertia) and satisfy the
    triangle inequality ``I_xx + I_yy >= I_zz`` (and cyclic) of every rigid body.
    """
    try:
        root = ElementTree.parse(path).getroot()
    except ElementTree.ParseError as exc:
        raise ModelLoadError(f"could not parse URDF {str(path)!r}: {exc}") from exc
    for link in root.iter("link"):
        name = link.get("name", "?")
        inertial = link.find("inertial")
        if inertial is None:
            continue
        mass_el, inertia_el = inertial.find("mass"), inertial.find("inertia")
        if mass_el is not None:
            mass = _urdf_number(mass_el.get("value"), f"mass of link {name!r}")
            if mass < 0.0:
                raise ParameterError(f"link {name!r} has a negative mass {mass:g} kg in {str(path)!r}")
        if inertia_el is None:
            continue
        c = {k: _urdf_number(inertia_el.get(k, "0"), f"{k} of link {name!r}") for k in _INERTIA_KEYS}
        inertia = np.array(
            [[c["ixx"], c["ixy"], c["ixz"]], [c["ixy"], c["iyy"], c["iyz"]], [c["ixz"], c["iyz"], c["izz"]]]
        )
        scale = max(1e-12, float(np.abs(inertia).max()))
        eig = np.linalg.eigvalsh(inertia)
        if eig[0] < -1e-9 * scale or np.any(eig.sum() - 2.0 * eig < -1e-9 * scale):
            raise NotSPDError(
                f"link {name!r} has a non-physical inertia in {str(path)!r}: principal moments {eig.tolist()} "
                "(they must be >= 0 and each at most the sum of the other two)"
            )


_INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def _urdf_number(text: str | None, name: str) -> float:
    try:
        return finite(float(text) if text is not None else float("nan"), name)
    except ValueError as exc:
        raise ModelLoadError(f"{name} must be a number, got {text!r}") from exc


def load_reference_postures(model: pin.Model, srdf: str | PathLike[str]) -> None:
    """Read the SRDF's ``group_state`` s into ``model.referenceConfigurations`` (pin.loadReferenceConfigurations)."""
    if srdf is None or not isinstance(srdf, str | PathLike) or not Path(srdf).is_file():
        raise ModelLoadError(f"SRDF file not found: {srdf!r}")
    try:
        pin.loadReferenceConfigurations(model, str(srdf), False)
    except (RuntimeError, ValueError) as exc:
        raise ModelLoadError(f"could not read the reference postures of SRDF {str(srdf)!r}: {exc}") from exc


def reference_posture(model: pin.Model, name: str) -> np.ndarray:
    """The reference configuration ``name`` of ``model`` (e.g. an SRDF's ``"default"`` or ``"ready"``)."""
    if name not in model.referenceConfigurations:
        raise UnknownNameError("reference posture", name, [str(e.key()) for e in model.referenceConfigurations])
    return np.array(model.referenceConfigurations[name], dtype=float)


#: Reference postures tried by :func:`neutral_configuration`, in order.
REFERENCE_POSTURES = ("neutral", "default", "ready")


def neutral_configuration(model: pin.Model) -> np.ndarray:
    """A posture within the joint limits to start from.

    The first stored reference configuration of :data:`REFERENCE_POSTURES`
    (``"neutral"``; an SRDF's ``"default"`` or ``"ready"``), else
    ``pin.neutral(model)``; a joint outside its position limits is then put at
    the middle of its range (``pin.neutral`` puts the Panda's joint 4, range
    ``[-3.07, -0.07]``, at 0).
    """
    for name in REFERENCE_POSTURES:
        if name in model.referenceConfigurations:
            q = np.array(model.referenceConfigurations[name], dtype=float)
            break
    else:
        q = np.asarray(pin.neutral(model), dtype=float)
    lo, hi = finite_bounds(model.lowerPositionLimit, model.upperPositionLimit)
    idx = [model.joints[j].idx_q for j in range(1, model.njoints) if model.joints[j].nq == model.joints[j].nv == 1]
    idx = [i for i in idx if np.isfinite(lo[i]) and np.isfinite(hi[i])]
    q[idx] = into_bounds(q[idx], lo[idx], hi[idx])
    return q


def effort_limits(model: pin.Model) -> np.ndarray:
    """The symmetric effort limits of the model's velocity coordinates (N m or N)."""
    return as_vector(np.asarray(model.upperEffortLimit, dtype=float), model.nv, "effort limit")
