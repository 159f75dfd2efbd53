"""The parametric cooperative scene of the load-distribution studies (built from :mod:`formulations` only).

Two spatial arms (7-DoF by default) stand at ``y = +0.55 m`` (``"left"``) and
``y = -0.55 m`` (``"right"``) and hold a box welded between their tools, the
grasp line along world ``y``.  The right arm is the mirror image of the left
one in the ``x-z`` plane (same base orientation, the ``z``-axis joints'
angles negated), so with a symmetric grasp and equal arms every metric splits
a vertical load equally and both arms see the same ``|tau|``.

Parameters (:class:`SceneSpec`, all SI unless named otherwise):

- ``payload``: object mass (kg); ``inertia_scale``: its rotational inertia
  relative to a solid ``0.3 x 2 half_width x 0.2`` m box of that mass.
- ``half_width``: distance from the grasp centre to each grasp (m);
  ``asymmetry``: how far the CoM sits from the grasp centre along the grasp
  line, towards the left arm (m), so the CoM is ``half_width - asymmetry``
  from the left grasp and ``half_width + asymmetry`` from the right one.  The
  grasps stay where they are in the world, so the arms' configuration does not
  change with ``asymmetry`` (nor with the mass, inertia or arm strength).
- ``x, y, z``: the grasp centre in the world (m); ``yaw``: the object's
  rotation about world ``z``, ``tilt``: about the grasp line (rad).
- ``left_effort``, ``right_effort``: each arm's effort limits relative to the
  built-in arm (``spatial_arm(effort_scale=)``; ``0.5`` is an arm half as strong).
- ``length_unit``: ``"m"``, ``"cm"`` or ``"mm"``.  The whole scene (lengths,
  gravity, inertias, effort limits) is written down in the consistent unit
  system ``kg, <unit>, s``, so forces come out in ``kg <unit> / s^2`` and moments
  and torques in ``kg <unit>^2 / s^2``.  The physics is the same; a metric that
  is not unit-invariant (``"pinv"``) gives a different answer.
- ``ndof``: 7 (redundant) or 6 (the seed's square Jacobians).
- ``table``: 1 puts a rigid table under the box: the plane through the centre of its bottom face
  (normal world ``z``), a rigid surface contact at that point; 0 (default) has none.

:func:`build_scene` caches on the (hashable, frozen) :class:`SceneSpec`, and the
closed configuration on its kinematic part, so a worker process builds each
distinct geometry once and each distinct arm posture once.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields
from typing import Final, cast

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from formulations.arms import spatial_arm
from formulations.assembly import Assembly, Contact, RigidObject
from formulations.closure import closed_configuration
from formulations.errors import ParameterError, UnknownNameError
from formulations.grasp import grasp_matrix, virtual_inertia
from formulations.scenes import two_arm_box
from formulations.surfaces import Plane

Array = NDArray[np.float64]

#: Metres per unit of each supported length unit.
LENGTH_UNITS: Final[dict[str, float]] = {"m": 1.0, "cm": 0.01, "mm": 0.001}
#: The arms' names, in the assembly's order.
ARMS: Final[tuple[str, str]] = ("left", "right")
#: Where the arms' bases stand (world y, m) and the initial guesses of the left arm's posture.
BASE_Y: Final[float] = 0.55
POSTURE: Final[dict[int, tuple[float, ...]]] = {
    7: (-0.6, 0.5, 0.0, -1.5, 0.0, -0.6, 0.0),
    6: (-0.6, 0.3, 1.5, 0.0, -0.3, 0.0),
}
#: The joints about a z axis (their angles change sign in the mirrored right arm).
_Z_JOINTS: Final[dict[int, tuple[int, ...]]] = {7: (0, 2, 4, 6), 6: (0, 3, 5)}
#: The box's extent along x and z (m); along y it is ``2 half_width``.
BOX_DEPTH: Final[float] = 0.3
BOX_HEIGHT: Final[float] = 0.2
#: The largest object move (m, rad) between two projections when following a pose change.
_STEP: Final[float] = 0.05
_rot = pin.utils.rotate


@dataclass(frozen=True)
class SceneSpec:
    """The geometry and physics of one study scene (hashable: the cache key).  See the module docstring."""

    ndof: int = 7
    payload: float = 2.0
    inertia_scale: float = 1.0
    half_width: float = 0.15
    asymmetry: float = 0.0
    x: float = 0.45
    y: float = 0.0
    z: float = 0.4
    yaw: float = 0.0
    tilt: float = 0.0
    left_effort: float = 1.0
    right_effort: float = 1.0
    length_unit: str = "m"
    table: int = 0

    def __post_init__(self) -> None:
        ndof: object = self.ndof
        if isinstance(ndof, float) and ndof.is_integer():
            object.__setattr__(self, "ndof", int(ndof))
        if self.ndof not in POSTURE or isinstance(self.ndof, bool):
            raise ParameterError(f"ndof must be one of {sorted(POSTURE)}, got {self.ndof!r}")
        if isinstance(self.table, bool) or self.table not in (0, 1):
            raise ParameterError(f"table must be 0 (none) or 1 (a table under the box), got {self.table!r}")
        object.__setattr__(self, "table", int(self.table))
        if self.length_unit not in LENGTH_UNITS:
            raise UnknownNameError("length unit", self.length_unit, LENGTH_UNITS)
        for f in fields(self):
            if f.name in ("ndof", "length_unit", "table"):
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ParameterError(f"scene parameter {f.name!r} must be a finite number, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        for name in ("payload", "inertia_scale", "half_width", "left_effort", "right_effort"):
            if getattr(self, name) <= 0:
                raise ParameterError(f"scene parameter {name!r} must be > 0, got {getattr(self, name)!r}")
        if abs(self.asymmetry) >= self.half_width:
            raise ParameterError(
                f"asymmetry {self.asymmetry!r} m puts the CoM outside the grasps (|asymmetry| < half_width "
                f"= {self.half_width!r} m)"
            )

    @property
    def scale(self) -> float:
        """Units per metre (``1`` for m, ``1000`` for mm)."""
        return 1.0 / LENGTH_UNITS[self.length_unit]

    def kinematics(self) -> tuple[int, float, float, float, float, float, float]:
        """The part of the spec that fixes the closed configuration (in SI)."""
        return (self.ndof, self.half_width, self.x, self.y, self.z, self.yaw, self.tilt)


@dataclass(frozen=True, eq=False)
class Scene:
    """A built scene: the assembly (in the spec's length unit), a closed configuration, and SI references.

    Attributes:
        spec: what was built.
        assembly: the two arms and the box, in ``kg, <length_unit>, s``.
        q: a closed configuration of ``assembly`` (grasps welded).
        scale: units per metre; forces convert to SI by ``/ scale``, moments and torques by ``/ scale**2``.
        effort_limits: each arm's effort limits (N m, SI), ``{arm: (ndof,)}``.
        offsets: the grasp offsets ``r_i`` (world frame, m), one row per arm.
        Q: the grasp matrix of ``offsets`` (SI).
        M_v: the default virtual grasp inertia of ``offsets`` (SI, equal virtual masses) for the
            ``"inertia"`` definition of internal force.
    """

    spec: SceneSpec
    assembly: Assembly
    q: Array
    scale: float
    effort_limits: dict[str, Array]
    offsets: Array
    Q: Array
    M_v: Array


def _rescaled(model: pin.Model, s: float) -> pin.Model:
    """A copy of ``model`` with every length multiplied by ``s`` in the consistent ``kg, s-length, s`` system."""
    out = pin.Model(model)
    if s == 1.0:
        return out
    for j in range(out.njoints):
        X = out.jointPlacements[j]
        out.jointPlacements[j] = pin.SE3(X.rotation, s * X.translation)
        Y = out.inertias[j]
        out.inertias[j] = pin.Inertia(Y.mass, s * Y.lever, s * s * Y.inertia)
    for k in range(len(out.frames)):
        P = out.frames[k].placement
        out.frames[k].placement = pin.SE3(P.rotation, s * P.translation)
    out.gravity = pin.Motion(s * out.gravity.linear, out.gravity.angular)
    out.upperEffortLimit = s * s * out.upperEffortLimit
    out.lowerEffortLimit = s * s * out.lowerEffortLimit
    return out


def _arm_models(ndof: int, effort: float, s: float) -> pin.Model:
    return _rescaled(spatial_arm(ndof, effort_scale=effort), s)


def _orientation(yaw: float, tilt: float) -> Array:
    return np.asarray(_rot("z", yaw) @ _rot("y", tilt), dtype=float)


def _table(spec: SceneSpec, s: float) -> list[Contact]:
    """The table of ``spec`` (in ``s`` units per metre): the plane through the bottom centre of the posed box."""
    if not spec.table:
        return []
    bottom = np.array([0.0, -spec.asymmetry, -0.5 * BOX_HEIGHT])  # from the CoM, object frame (SI)
    pose = _object_pose(spec.kinematics(), spec.asymmetry)
    height = s * float((pose.translation + pose.rotation @ bottom)[2])
    return [Contact(Plane([0.0, 0.0, 1.0], height, name="table"), "object", s * bottom)]


def _assembly(spec: SceneSpec, s: float, asymmetry: float | None = None) -> Assembly:
    """The assembly of ``spec`` in ``s`` units per metre (``asymmetry`` overrides the spec's)."""
    e = spec.asymmetry if asymmetry is None else asymmetry
    w = spec.half_width
    box = RigidObject.box(spec.payload, [BOX_DEPTH, 2.0 * w, BOX_HEIGHT])
    # the CoM (the object frame's origin) is e from the grasp centre
    return two_arm_box(
        _arm_models(spec.ndof, spec.left_effort, s),
        _arm_models(spec.ndof, spec.right_effort, s),
        RigidObject(spec.payload, spec.inertia_scale * s * s * box.inertia),
        left_base=s * np.array([0.0, BASE_Y, 0.0]),
        right_base=s * np.array([0.0, -BASE_Y, 0.0]),
        half_width=s * w,
        offset=s * e,
        surfaces=_table(spec, s) if asymmetry is None else (),
    )


def _object_pose(kin: tuple[int, float, float, float, float, float, float], e: float) -> pin.SE3:
    """The object's pose (SI) with the grasp centre at ``(x, y, z)``: the CoM is ``R (0, e, 0)`` from it."""
    _, _, x, y, z, yaw, tilt = kin
    R = _orientation(yaw, tilt)
    return pin.SE3(R, np.array([x, y, z]) + R @ np.array([0.0, e, 0.0]))


@functools.lru_cache(maxsize=64)
def closed_posture(kin: tuple[int, float, float, float, float, float, float]) -> tuple[float, ...]:
    """The arms' joint angles (left then right) that close the grasps for a kinematic key (cached).

    ``kin`` is :meth:`SceneSpec.kinematics`.  The arms start from :data:`POSTURE`
    (mirrored for the right arm) with the object at the default pose, and
    follow the object to the asked pose in steps of at most ``0.05`` m or rad,
    each closed with the object held fixed and the joints within their limits
    (:func:`formulations.closure.closed_configuration`), so nearby poses land
    on the same branch of the inverse kinematics.
    """
    ndof, w = kin[0], kin[1]
    spec = SceneSpec(ndof=ndof, half_width=w)
    asm = _assembly(spec, 1.0, asymmetry=0.0)
    left = np.array(POSTURE[ndof])
    right = left.copy()
    right[list(_Z_JOINTS[ndof])] *= -1.0
    start = SceneSpec(ndof=ndof, half_width=w).kinematics()
    q = closed_configuration(asm, {"left": left, "right": right}, _object_pose(start, 0.0))
    a, b = np.array(start[2:]), np.array(kin[2:])
    n_steps = max(1, math.ceil(float(np.abs(b - a).max()) / _STEP))
    for k in range(1, n_steps + 1):
        target = cast(tuple[int, float, float, float, float, float, float], (ndof, w, *(a + (b - a) * k / n_steps)))
        q = closed_configuration(asm, q, _object_pose(target, 0.0))
    arm_q = np.concatenate([q[asm.arm_q[name]] for name in ARMS])
    return tuple(float(v) for v in arm_q)


@functools.lru_cache(maxsize=256)
def build_scene(spec: SceneSpec) -> Scene:
    """The assembly and closed configuration of ``spec`` (cached per worker process).

    Raises:
        ParameterError, UnknownNameError: a bad spec.
        ClosureError: the pose is out of the arms' reach within their joint limits.
    """
    s = spec.scale
    asm = _assembly(spec, s)
    posture = np.array(closed_posture(spec.kinematics()))
    n = spec.ndof
    pose = _object_pose(spec.kinematics(), spec.asymmetry)
    pose_s = pin.SE3(pose.rotation, s * pose.translation)
    q = asm.configuration({"left": posture[:n], "right": posture[n:]}, object_pose=pose_s)
    q = closed_configuration(asm, q, pose_s, tol=1e-12 * s)  # already closed up to round-off
    data = asm.create_data()
    offsets = asm.grasp_offsets(data, q) / s
    limits = {name: np.asarray(asm.effort_limits()[asm.arm_v[name]], dtype=float) / (s * s) for name in ARMS}
    return Scene(
        spec=spec,
        assembly=asm,
        q=q,
        scale=s,
        effort_limits=limits,
        offsets=offsets,
        Q=grasp_matrix(offsets),
        M_v=virtual_inertia(offsets, 1.0),
    )


__all__ = ["ARMS", "LENGTH_UNITS", "Scene", "SceneSpec", "build_scene", "closed_posture"]
