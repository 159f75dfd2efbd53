"""Parametric scenes: any arms (models or URDF paths) at their bases, holding one object, on surfaces.

:func:`build_assembly` turns a list of :class:`Mount` s (an arm, its base
placement, its tool frame, where it grasps the object) plus an object and
surface contacts into an :class:`~formulations.assembly.Assembly`.
:func:`two_arm_box` is the cooperative scene of seed Part III used across the
project: two arms hold a box by two opposite side faces, the tools' z axes
pointing into the faces along world ``y``.  ``sim.scenes`` (the ready-made
scenes) and ``qphybrid.studies.scene`` (the load-distribution studies) are
both calls of it (``docs/robots.md``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from os import PathLike
from typing import TypeAlias

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from formulations.arms import TOOL_FRAME, from_urdf
from formulations.assembly import Arm, Assembly, Contact, Grasp, GraspKind, RigidObject, _as_se3
from formulations.errors import ParameterError

#: An arm: a Pinocchio model, or the path of a URDF file.
ArmSource: TypeAlias = "pin.Model | str | PathLike[str]"
_rot = pin.utils.rotate


def load_arm(
    arm: ArmSource,
    *,
    tool_frame: str | None = None,
    locked_joints: Sequence[str] | Mapping[str, float] = (),
    srdf: str | PathLike[str] | None = None,
) -> pin.Model:
    """A model from a :data:`ArmSource`: a ``pin.Model`` as it is, a URDF path through :func:`from_urdf`.

    For a URDF, ``tool_frame`` names its end-effector frame (a ``"tool"`` frame
    is added there); a model must already have the tool frame its mount names.
    """
    if isinstance(arm, pin.Model):
        if locked_joints or srdf is not None:
            raise ParameterError("locked_joints and srdf apply to a URDF path, not to a pinocchio.Model")
        return arm
    if isinstance(arm, str | PathLike):
        return from_urdf(arm, locked_joints=locked_joints, tool_frame=tool_frame, srdf=srdf)
    raise ParameterError(f"an arm must be a pinocchio.Model or a URDF path, got {type(arm).__name__}: {arm!r}")


@dataclass(frozen=True)
class Mount:
    """One arm of a scene: the arm, its name, base placement, tool frame and grasp of the object.

    ``grasp`` is the grasp frame's placement in the object frame (``pin.SE3``,
    a 4x4 matrix or a 3-vector), or None for an arm that does not hold the
    object.  ``tool_frame`` is the frame of the arm welded to it; for a URDF
    path it may name any frame of the file.  ``actuated`` selects the motors
    (default: every joint).
    """

    arm: ArmSource
    name: str
    base: pin.SE3 | ArrayLike | None = None
    grasp: pin.SE3 | ArrayLike | None = None
    tool_frame: str = TOOL_FRAME
    grasp_kind: GraspKind = "weld"
    locked_joints: Sequence[str] | Mapping[str, float] = field(default_factory=tuple)
    srdf: str | PathLike[str] | None = None
    actuated: Sequence[str] | None = None

    def build(self) -> tuple[Arm, Grasp | None]:
        """The :class:`Arm` and its :class:`Grasp` (None without one)."""
        if isinstance(self.arm, pin.Model):
            model = load_arm(self.arm, locked_joints=self.locked_joints, srdf=self.srdf)
            tool = self.tool_frame
        else:  # from_urdf adds a "tool" frame at the named one
            named = self.tool_frame if self.tool_frame != TOOL_FRAME else None
            model = load_arm(self.arm, tool_frame=named, locked_joints=self.locked_joints, srdf=self.srdf)
            tool = TOOL_FRAME
        arm = Arm(model, self.name, _as_se3(self.base, f"base of arm {self.name!r}"), tool, self.actuated)
        grasp = None if self.grasp is None else Grasp(self.name, self.grasp, self.grasp_kind)
        return arm, grasp


def build_assembly(
    mounts: Sequence[Mount], obj: RigidObject | None = None, surfaces: Sequence[Contact] = ()
) -> Assembly:
    """The :class:`Assembly` of ``mounts`` (arms with bases and grasps), an object and surface contacts."""
    built = [m.build() for m in mounts]
    return Assembly([a for a, _ in built], obj, [g for _, g in built if g is not None], surfaces)


def face_grasps(half_width: float, offset: float = 0.0) -> tuple[pin.SE3, pin.SE3]:
    """The two side-face welds of :func:`two_arm_box`: ``(left, right)`` placements in the object frame.

    The faces are at ``y = +half_width`` (left) and ``y = -half_width``
    (right) from the grasp centre, which sits ``offset`` from the object's
    CoM along ``-y``; the grasp frames' z axes point into the faces.
    """
    if not half_width > 0.0:
        raise ParameterError(f"half_width must be > 0, got {half_width!r}")
    left = pin.SE3(_rot("x", np.pi / 2), np.array([0.0, half_width - offset, 0.0]))
    right = pin.SE3(_rot("x", -np.pi / 2), np.array([0.0, -half_width - offset, 0.0]))
    return left, right


def two_arm_box(
    left: ArmSource,
    right: ArmSource,
    obj: RigidObject,
    *,
    left_base: pin.SE3 | ArrayLike,
    right_base: pin.SE3 | ArrayLike,
    half_width: float,
    offset: float = 0.0,
    surfaces: Sequence[Contact] = (),
    tool_frame: str = TOOL_FRAME,
) -> Assembly:
    """Two arms, ``"left"`` and ``"right"``, welded to the side faces of ``obj`` (see :func:`face_grasps`)."""
    g_left, g_right = face_grasps(half_width, offset)
    return build_assembly(
        [
            Mount(left, "left", left_base, g_left, tool_frame),
            Mount(right, "right", right_base, g_right, tool_frame),
        ],
        obj,
        surfaces,
    )


__all__ = ["ArmSource", "Mount", "build_assembly", "face_grasps", "load_arm", "two_arm_box"]
