"""Ready-made assemblies: the seed's planar wall task and cooperative arms carrying a box.

All are built in code (no downloads, no meshes).  Each ``*_q`` helper returns a
configuration on the constraint manifold.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from formulations.arms import planar_two_link, spatial_arm
from formulations.assembly import Arm, Assembly, Contact, Grasp, RigidObject
from formulations.errors import ParameterError
from formulations.surfaces import Plane, wall_x

_rot = pin.utils.rotate
#: Initial guesses of each built-in spatial arm's posture for the box scenes, and where the box is held.
BOX_POSTURE = {7: (-0.6, 0.5, 0.0, -1.5, 0.0, -0.6, 0.0), 6: (-0.6, 0.3, 1.5, 0.0, -0.3, 0.0)}
BOX_POSITION = (0.45, 0.0, 0.4)


def two_arms_box(ndof: int = 7, surfaces: Sequence[Contact] = (), *, mass: float = 2.0) -> Assembly:
    """Two spatial arms facing each other across y, welded to the side faces of a 0.3 x 0.3 x 0.2 m box."""
    arms = [
        Arm(spatial_arm(ndof), "left", pin.SE3(np.eye(3), np.array([0.0, 0.55, 0.0]))),
        Arm(spatial_arm(ndof), "right", pin.SE3(_rot("z", np.pi), np.array([0.0, -0.55, 0.0]))),
    ]
    box = RigidObject.box(mass, [0.3, 0.3, 0.2])
    grasps = [
        # tool z axes point into the box faces
        Grasp("left", pin.SE3(_rot("x", np.pi / 2), np.array([0.0, 0.15, 0.0]))),
        Grasp("right", pin.SE3(_rot("x", -np.pi / 2), np.array([0.0, -0.15, 0.0]))),
    ]
    return Assembly(arms, box, grasps, surfaces)


def two_arms_box_q(assembly: Assembly) -> np.ndarray:
    """A closed, well-conditioned configuration of :func:`two_arms_box`, within the joint limits.

    The box is held at :data:`BOX_POSITION`; the arms start from :data:`BOX_POSTURE` and are projected
    onto the grasps with the object kept (nearly) fixed.
    """
    posture = BOX_POSTURE[assembly.arms[0].model.nq]
    q0 = assembly.configuration({"left": posture, "right": posture}, object_pose=np.array(BOX_POSITION))
    weights = np.ones(assembly.nv)
    weights[assembly.object_v] = 1e6
    return assembly.project(q0, weights=weights)


def two_arms_box_on_table(ndof: int = 7, *, mass: float = 2.0, unilateral: bool = False) -> Assembly:
    """:func:`two_arms_box` with the box's bottom centre held on a table (the plane through it).

    The table is rigid and bilateral (the seed's Part III eq 16: it can pull), or with
    ``unilateral=True`` one-sided: it only pushes, and the box lifts off when pulled up.
    """
    probe = two_arms_box(ndof, mass=mass)
    data = probe.create_data()
    q = two_arms_box_q(probe)
    pin.framesForwardKinematics(probe.model, data, q)
    height = float(data.oMf[probe.object_frame].translation[2]) - 0.1
    table = Plane([0.0, 0.0, 1.0], height, name="table")
    contact = Contact(table, "object", np.array([0.0, 0.0, -0.1]), unilateral=unilateral)
    return two_arms_box(ndof, [contact], mass=mass)


def three_arms_object() -> Assembly:
    """Three 7-DoF arms at 120 degrees, welded around a 3 kg body."""
    arms, grasps = [], []
    for k in range(3):
        yaw = 2 * np.pi * k / 3
        base = pin.SE3(_rot("z", yaw + np.pi), _rot("z", yaw) @ np.array([0.65, 0.0, 0.0]))
        arms.append(Arm(spatial_arm(7), f"arm{k}", base))
        offset = _rot("z", yaw) @ np.array([0.15, 0.0, 0.0])
        grasps.append(Grasp(f"arm{k}", pin.SE3(_rot("z", yaw) @ _rot("y", np.pi / 2), offset)))
    return Assembly(arms, RigidObject(3.0, np.diag([0.03, 0.03, 0.04])), grasps)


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
