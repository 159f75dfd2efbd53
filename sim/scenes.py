"""Ready-made assemblies: the seed's planar wall task and cooperative arms carrying a box.

All are built in code (no downloads, no meshes) from the built-in arms, or from any arm
(``arm=``: a ``pin.Model`` or a URDF path) through :mod:`formulations.scenes`.  Each ``*_q``
helper returns a configuration on the constraint manifold and within the joint limits.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from formulations.arms import neutral_configuration, planar_two_link, spatial_arm
from formulations.assembly import Arm, Assembly, Contact, Grasp, RigidObject
from formulations.closure import closed_configuration
from formulations.errors import ParameterError
from formulations.scenes import ArmSource, load_arm, two_arm_box
from formulations.surfaces import Plane, wall_x

_rot = pin.utils.rotate
#: Initial guesses of each built-in spatial arm's posture for the box scenes, and where the box is held.
BOX_POSTURE = {7: (-0.6, 0.5, 0.0, -1.5, 0.0, -0.6, 0.0), 6: (-0.6, 0.3, 1.5, 0.0, -0.3, 0.0)}
BOX_POSITION = (0.45, 0.0, 0.4)
#: The reference configuration of an arm model that :func:`two_arms_box_q` starts from, when stored.
POSTURE_KEY = "box"
#: Base placements ``(left, right)``: the built-in arms' (the right arm turned about z, the seed scenario's
#: calibration) and any other arm's (both facing +x, the box in front of them: the right arm of the first
#: layout reaches behind itself, beyond the joint range of a Panda).
BUILTIN_BASES = (pin.SE3(np.eye(3), np.array([0.0, 0.55, 0.0])), pin.SE3(_rot("z", np.pi), np.array([0.0, -0.55, 0.0])))
FACING_BASES = (pin.SE3(np.eye(3), np.array([0.0, 0.55, 0.0])), pin.SE3(np.eye(3), np.array([0.0, -0.55, 0.0])))


def _arm(arm: ArmSource | None, ndof: int, tool_frame: str) -> tuple[pin.Model, str]:
    """The arm model and its tool frame: the built-in ``spatial_arm(ndof)`` (with its box posture) or ``arm``."""
    if arm is None:
        return spatial_arm(ndof), "tool"
    model = load_arm(arm, tool_frame=None if tool_frame == "tool" or isinstance(arm, pin.Model) else tool_frame)
    return model, tool_frame if isinstance(arm, pin.Model) else "tool"


def two_arms_box(
    ndof: int = 7,
    surfaces: Sequence[Contact] = (),
    *,
    mass: float = 2.0,
    arm: ArmSource | None = None,
    tool_frame: str = "tool",
    bases: tuple[pin.SE3, pin.SE3] | None = None,
) -> Assembly:
    """Two arms across y, welded to the side faces of a 0.3 x 0.3 x 0.2 m box (:func:`formulations.scenes.two_arm_box`).

    ``arm``: a ``pin.Model``, a URDF path (its frame ``tool_frame`` becomes the
    tool), or None for the built-in ``spatial_arm(ndof)``.  ``bases``: the two
    base placements, default :data:`BUILTIN_BASES` for the built-in arm and
    :data:`FACING_BASES` for any other.
    """
    model, tool = _arm(arm, ndof, tool_frame)
    left, right = bases if bases is not None else (BUILTIN_BASES if arm is None else FACING_BASES)
    box = RigidObject.box(mass, [0.3, 0.3, 0.2])
    return two_arm_box(
        model, model, box, left_base=left, right_base=right, half_width=0.15, surfaces=surfaces, tool_frame=tool
    )


def scene_posture(model: pin.Model) -> np.ndarray:
    """The posture :func:`two_arms_box_q` starts an arm from.

    Its ``"box"`` reference configuration if stored; :data:`BOX_POSTURE` for a built-in
    ``spatial_arm``; else :func:`~formulations.arms.neutral_configuration` (an SRDF's ``"default"``).
    """
    if POSTURE_KEY in model.referenceConfigurations:
        return np.array(model.referenceConfigurations[POSTURE_KEY], dtype=float)
    if model.name == f"spatial_arm_{model.nq}dof" and model.nq in BOX_POSTURE:
        return np.array(BOX_POSTURE[model.nq], dtype=float)
    return neutral_configuration(model)


def two_arms_box_q(assembly: Assembly, posture: Mapping[str, ArrayLike] | None = None) -> np.ndarray:
    """A closed configuration of :func:`two_arms_box` with the box at :data:`BOX_POSITION`, within the joint limits.

    The closed-chain inverse kinematics (:func:`formulations.closure.closed_configuration`) starts
    each arm from ``posture[arm]`` or :func:`scene_posture` (:data:`BOX_POSTURE` for the built-in
    arms, an SRDF's ``"default"`` for a URDF) and holds the box fixed; it raises
    :class:`~formulations.errors.ClosureError` naming the joints if the grasps cannot close within
    the limits.
    """
    start = {a.name: scene_posture(a.model) for a in assembly.arms}
    start.update({k: np.asarray(v, dtype=float) for k, v in (posture or {}).items()})
    return closed_configuration(assembly, start, np.array(BOX_POSITION))


def two_arms_box_on_table(
    ndof: int = 7,
    *,
    mass: float = 2.0,
    arm: ArmSource | None = None,
    tool_frame: str = "tool",
    bases: tuple[pin.SE3, pin.SE3] | None = None,
    unilateral: bool = False,
) -> Assembly:
    """:func:`two_arms_box` with the box's bottom centre held on a table (the plane through it).

    The table is rigid and bilateral (the seed's Part III eq 16: it can pull), or with
    ``unilateral=True`` one-sided: it only pushes, and the box lifts off when pulled up.
    """
    kw = dict(mass=mass, arm=arm, tool_frame=tool_frame, bases=bases)
    probe = two_arms_box(ndof, **kw)  # type: ignore[arg-type]
    data = probe.create_data()
    q = two_arms_box_q(probe)
    pin.framesForwardKinematics(probe.model, data, q)
    height = float(data.oMf[probe.object_frame].translation[2]) - 0.1
    table = Plane([0.0, 0.0, 1.0], height, name="table")
    contact = Contact(table, "object", np.array([0.0, 0.0, -0.1]), unilateral=unilateral)
    return two_arms_box(ndof, [contact], **kw)  # type: ignore[arg-type]


def arms_around_object(n: int, arm: ArmSource | None = None, *, tool_frame: str = "tool") -> Assembly:
    """``n`` arms (built-in 7-DoF by default) at equal angles around a 3 kg body, each welded to it.

    Arm ``k`` stands 0.65 m from the body's centre at yaw ``2 pi k / n``, facing it, and holds it
    0.15 m from its centre.  The scene of the arm-count scaling benchmark (``qphybrid bench``).
    """
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise ParameterError(f"the number of arms must be an integer >= 1, got {n!r}")
    model, tool = _arm(arm, 7, tool_frame)
    arms, grasps = [], []
    for k in range(n):
        yaw = 2 * np.pi * k / n
        base = pin.SE3(_rot("z", yaw + np.pi), _rot("z", yaw) @ np.array([0.65, 0.0, 0.0]))
        arms.append(Arm(model, f"arm{k}", base, tool))
        offset = _rot("z", yaw) @ np.array([0.15, 0.0, 0.0])
        grasps.append(Grasp(f"arm{k}", pin.SE3(_rot("z", yaw) @ _rot("y", np.pi / 2), offset)))
    return Assembly(arms, RigidObject(3.0, np.diag([0.03, 0.03, 0.04])), grasps)


#: The posture each arm of :func:`arms_around_object` starts from (the first arm's grasp places the body).
AROUND_POSTURE = (0.1, 0.5, 0.0, -1.3, 0.0, 0.8, 0.2)


def arms_around_object_q(assembly: Assembly) -> np.ndarray:
    """A closed configuration of :func:`arms_around_object` from :data:`AROUND_POSTURE`, within the joint limits."""
    return closed_configuration(assembly, {a.name: np.array(AROUND_POSTURE) for a in assembly.arms})


def three_arms_object(arm: ArmSource | None = None, *, tool_frame: str = "tool") -> Assembly:
    """Three arms (built-in 7-DoF by default) at 120 degrees, welded around a 3 kg body."""
    return arms_around_object(3, arm, tool_frame=tool_frame)


def planar_two_link_on_wall(a: float = 1.2, stiffness: float | None = None, damping: float = 0.0) -> Assembly:
    """Seed Part II section 4 (Fig. 6): the two-link arm with its tip on the wall x = a (rigid or elastic)."""
    wall = wall_x(a, stiffness=stiffness, damping=damping)
    return Assembly([Arm(planar_two_link(), "arm")], surfaces=[Contact(wall, frame="arm/tool")])


def wall_q(a: float = 1.2, y: float = 0.6, l1: float = 1.0, l2: float = 1.0) -> np.ndarray:
    """Elbow-down inverse kinematics of the two-link tip at ``(a, y)`` (seed Part II section 4)."""
    c2 = (a * a + y * y - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    if abs(c2) > 1.0:
        raise ParameterError(f"the point ({a}, {y}) is out of reach of a two-link arm with l1={l1}, l2={l2}")
    q2 = -np.arccos(c2)
    q1 = np.arctan2(y, a) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
    return np.array([q1, q2])
