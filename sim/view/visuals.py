"""What the view draws: the arms, the object and the surfaces of an assembly as a ``pin.GeometryModel``.

An arm is drawn from its model: its URDF visuals when given (``arm_visuals``, e.g. from
``pin.buildGeomFromUrdf(arm_model, path, pin.VISUAL)``), otherwise stand-ins built from the
kinematics: a cylinder from each joint to the next one (and to the tool frame) and a slightly
wider sphere at each joint.  The object is the see-through solid box of its mass and inertia (exact for
:meth:`RigidObject.box`); a plane surface is a thin square slab just under the plane, centred where
its contact point goes.  Each geometry object's
``parentJoint`` is a joint of the assembly's model (0: fixed in the world), so
``pin.updateGeometryPlacements`` places it.
"""

from __future__ import annotations

from collections.abc import Mapping

import coal
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from formulations.assembly import SEP, Assembly, RigidObject
from formulations.errors import ParameterError, UnknownNameError
from formulations.surfaces import Plane

__all__ = ["COLORS", "assembly_visuals", "box_size"]

#: RGBA colours of the stand-ins: arms (cycled), the object, surfaces.
COLORS: dict[str, tuple[float, ...]] = {
    "arm0": (0.30, 0.45, 0.70, 1.0),
    "arm1": (0.45, 0.50, 0.58, 1.0),
    "arm2": (0.35, 0.60, 0.55, 1.0),
    "object": (0.95, 0.55, 0.10, 0.6),  # see-through: force arrows act inside it
    "surface": (0.62, 0.60, 0.57, 0.85),
}
_Z = np.array([0.0, 0.0, 1.0])


def box_size(obj: RigidObject) -> NDArray[np.float64]:
    """Edge lengths ``(a, b, c)`` of the solid box with the mass and inertia of ``obj``.

    Inverts ``I = m/12 diag(b^2 + c^2, a^2 + c^2, a^2 + b^2)`` on the diagonal of the inertia; an
    inertia no box has (a negative square) gets that edge clipped to 1 % of the largest.
    """
    ixx, iyy, izz = np.diag(obj.inertia)
    squares = 6.0 / obj.mass * np.array([iyy + izz - ixx, ixx + izz - iyy, ixx + iyy - izz])
    edges = np.sqrt(np.clip(squares, 0.0, None))
    return np.maximum(edges, 0.01 * max(float(edges.max()), 1e-3))


def _segment(name: str, joint: int, start: ArrayLike, end: ArrayLike, radius: float) -> pin.GeometryObject | None:
    """A cylinder from ``start`` to ``end`` (in the frame of ``joint``), or None for a zero-length segment."""
    a, b = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    length = float(np.linalg.norm(b - a))
    if length < 1e-6:
        return None
    R = pin.Quaternion.FromTwoVectors(_Z, (b - a) / length).matrix()
    return pin.GeometryObject(name, joint, pin.SE3(R, 0.5 * (a + b)), coal.Cylinder(radius, length))


def _stand_in(assembly: Assembly, arm_index: int) -> list[pin.GeometryObject]:
    """Cylinders between consecutive joints and to the tool frame, spheres at the joints (assembly joints)."""
    model = assembly.model
    arm = assembly.arms[arm_index]
    prefix = f"{arm.name}{SEP}"
    joints = [j for j in range(1, model.njoints) if model.names[j].startswith(prefix)]
    tool = model.frames[assembly.tool_frames[arm.name]]
    # (joint, start, end) in that joint's frame; a root joint's segment starts at the arm's base, in the world
    spans = []
    for j in joints:
        parent = int(model.parents[j])
        start = arm.base.translation if parent == 0 else np.zeros(3)
        spans.append((parent, start, model.jointPlacements[j].translation))
    spans.append((int(tool.parentJoint), np.zeros(3), tool.placement.translation))
    reach = sum(float(np.linalg.norm(np.asarray(e) - np.asarray(s))) for _, s, e in spans)
    radius = float(np.clip(0.028 * reach, 0.01, 0.04))
    out = []
    for k, (joint, start, end) in enumerate(spans):
        seg = _segment(f"{arm.name}/link{k}", joint, start, end, radius)
        if seg is not None:
            out.append(seg)
    for j in joints:
        out.append(pin.GeometryObject(f"{model.names[j]}/sphere", j, pin.SE3.Identity(), coal.Sphere(1.15 * radius)))
    color = np.array(COLORS[f"arm{arm_index % 3}"])
    for g in out:
        g.meshColor = color
    return out


def _from_visuals(assembly: Assembly, arm_index: int, visuals: pin.GeometryModel) -> list[pin.GeometryObject]:
    """The arm's own visuals (joints of the arm's model) moved onto the assembly's joints."""
    arm = assembly.arms[arm_index]
    out = []
    for g in visuals.geometryObjects:
        if not 0 <= g.parentJoint < arm.model.njoints:
            raise ParameterError(
                f"visual {g.name!r} of arm {arm.name!r} hangs on joint {g.parentJoint}; the arm has "
                f"{arm.model.njoints - 1} joints"
            )
        copy = pin.GeometryObject(g)
        copy.name = f"{arm.name}/{g.name}"
        copy.parentFrame = 0
        if g.parentJoint == 0:
            copy.placement = arm.base * g.placement
        else:
            copy.parentJoint = assembly.model.getJointId(f"{arm.name}{SEP}{arm.model.names[g.parentJoint]}")
        out.append(copy)
    return out


def _surfaces(assembly: Assembly, centres: ArrayLike | None, size: float) -> list[pin.GeometryObject]:
    """A thin square slab per plane contact, its top face 1 mm under the plane, centred under ``centres[k]``."""
    out = []
    pts = None if centres is None else np.asarray(centres, dtype=float).reshape(-1, 3)
    for k, contact in enumerate(assembly.contacts):
        plane = contact.surface
        if not isinstance(plane, Plane):
            continue
        n = plane.plane_normal
        centre = plane.offset * n if pts is None or k >= len(pts) else pts[k] - (n @ pts[k] - plane.offset) * n
        R = np.column_stack([plane.tangent_basis, n])
        thick = 0.02 * size
        slab = pin.GeometryObject(
            f"surface{k}/{plane.name}", 0, pin.SE3(R, centre - (0.5 * thick + 1e-3) * n), coal.Box(size, size, thick)
        )
        slab.meshColor = np.array(COLORS["surface"])
        out.append(slab)
    return out


def assembly_visuals(
    assembly: Assembly,
    *,
    arm_visuals: Mapping[str, pin.GeometryModel] | None = None,
    surface_centres: ArrayLike | None = None,
    surface_size: float | None = None,
) -> pin.GeometryModel:
    """The geometry of ``assembly`` to draw: arms, object (a box), plane surfaces (slabs).

    ``arm_visuals`` maps arm names to the arm's own visual ``pin.GeometryModel`` (built on the arm's
    model); arms not named get stand-ins (cylinders and spheres).  ``surface_centres[k]`` is a point whose projection
    centres the slab of contact ``k`` (default: the plane's point nearest the origin);
    ``surface_size`` is the slab's edge [m] (default: 2.5 times the object's largest edge, at least 0.6).
    Geometry names are ``"<arm>/..."``, ``"<object>/box"`` and ``"surface<k>/<plane name>"``.
    """
    visuals = dict(arm_visuals or {})
    names = [a.name for a in assembly.arms]
    for name, gm in visuals.items():
        if name not in names:
            raise UnknownNameError("arm", name, names)
        if not isinstance(gm, pin.GeometryModel):
            raise ParameterError(f"arm_visuals[{name!r}] must be a pinocchio.GeometryModel, got {type(gm).__name__}")
    geom = pin.GeometryModel()
    for i, arm in enumerate(assembly.arms):
        objects = _from_visuals(assembly, i, visuals[arm.name]) if arm.name in visuals else _stand_in(assembly, i)
        for g in objects:
            geom.addGeometryObject(g)
    edge = 0.24
    if assembly.obj is not None:
        size = box_size(assembly.obj)
        edge = float(size.max())
        box = pin.GeometryObject(f"{assembly.obj.name}/box", assembly.object_joint, pin.SE3.Identity(), coal.Box(*size))
        box.meshColor = np.array(COLORS["object"])
        geom.addGeometryObject(box)
    side = max(0.6, 2.5 * edge) if surface_size is None else float(surface_size)
    if not (side > 0.0 and np.isfinite(side)):
        raise ParameterError(f"surface_size must be a positive number of metres, got {surface_size!r}")
    for g in _surfaces(assembly, surface_centres, side):
        geom.addGeometryObject(g)
    return geom
