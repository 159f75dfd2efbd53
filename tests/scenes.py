"""Assemblies used across the tests (from :mod:`sim.scenes`, and a few of the tests' own), all built in code."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from formulations.arms import planar_two_link
from formulations.assembly import Arm, Assembly, Grasp, RigidObject
from sim.scenes import (
    planar_two_link_on_wall,
    three_arms_object,
    two_arms_box,
    two_arms_box_on_table,
    two_arms_box_q,
    wall_q,
)

__all__ = [
    "planar_pair_assembly",
    "planar_two_link_on_wall",
    "three_arms_object",
    "two_arms_box",
    "two_arms_box_on_table",
    "two_arms_box_q",
    "wall_q",
]


def planar_pair_assembly(kind: str = "point") -> Assembly:
    """Two planar two-link arms (bases at x = -1 and x = +1, the right one turned by pi) holding a planar box
    with ``kind`` grasps."""
    turn = pin.utils.rotate("z", np.pi)
    arms = [
        Arm(planar_two_link(), "left", pin.SE3(np.eye(3), np.array([-1.0, 0.0, 0.0]))),
        Arm(planar_two_link(), "right", pin.SE3(turn, np.array([1.0, 0.0, 0.0]))),
    ]
    grasps = [
        Grasp("left", pin.SE3(np.eye(3), np.array([-0.2, 0.0, 0.0])), kind),
        Grasp("right", pin.SE3(turn, np.array([0.2, 0.0, 0.0])), kind),
    ]
    return Assembly(arms, RigidObject.box(1.0, [0.4, 0.2, 0.1], planar=True), grasps)
