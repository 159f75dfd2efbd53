"""The view's force arrows: which forces, where they act, how long they are drawn, and their meshcat nodes.

One arrow per surface contact (the surface's force ``lambda n`` on the body, at the contact point)
and per grasp (the arm's force on the object, at the grasp point), at every sample of a
:class:`~sim.view.recording.ViewLog`.  In meshcat an arrow is a node whose +y axis points along the
force, holding a unit shaft scaled along y to the arrow's length, and a head node at its tip.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from formulations.assembly import Assembly
from sim.view.recording import ViewLog, frame_positions

Array = NDArray[np.float64]

__all__ = ["COLORS", "Arrow", "auto_scale", "draw", "force_arrows", "keyframe"]

#: Arrow colours (hex RGB) by kind.
COLORS = {"contact": 0xD62728, "grasp": 0x2CA02C}
_Y = np.array([0.0, 1.0, 0.0])
_RADIUS = 0.006  # shaft radius [m]
_HEAD = 4.0 * _RADIUS  # head length [m]


class Arrow(NamedTuple):
    """A force drawn at every sample: ``bases`` and ``forces`` have shape ``(samples, 3)`` (world, N)."""

    name: str
    kind: str  # "contact" or "grasp"
    bases: Array
    forces: Array


def force_arrows(assembly: Assembly, log: ViewLog) -> list[Arrow]:
    """The arrows of every surface contact and grasp of ``assembly`` over the samples of ``log``."""
    model = assembly.model
    contacts = [model.getFrameId(f"contact{k}") for k in range(len(assembly.contacts))]
    grasps = [b.frame_a for b in assembly.constraint_blocks if b.kind != "surface"]
    where = frame_positions(assembly, log.q, contacts + grasps)
    out = []
    for k, contact in enumerate(assembly.contacts):
        normals = np.array([contact.surface.normal(p) for p in where[:, k]], dtype=float).reshape(-1, 3)
        out.append(Arrow(f"contact{k}", "contact", where[:, k], log.surface_forces[:, k, None] * normals))
    for i, grasp in enumerate(assembly.grasps):
        out.append(Arrow(f"grasp_{grasp.arm}", "grasp", where[:, len(contacts) + i], log.grasp_forces[:, i]))
    return out


def auto_scale(arrows: list[Arrow], longest: float = 0.25) -> float | None:
    """Metres per newton: 1, 2 or 5 times a power of ten that draws the largest force at most ``longest``.

    None when there is no force to draw.
    """
    peak = max((float(np.linalg.norm(a.forces, axis=1).max()) for a in arrows if len(a.forces)), default=0.0)
    if peak <= 1e-9:
        return None
    x = longest / peak
    e = 10.0 ** np.floor(np.log10(x))
    return float(max(m * e for m in (1.0, 2.0, 5.0) if m * e <= x * (1 + 1e-12)))


def _transform(R: Array, p: Array) -> Array:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def draw(vis: Any, node: str, kind: str) -> None:
    """Create the arrow's meshcat objects under ``node`` (shaft) and ``<node>_head`` (cone)."""
    import meshcat.geometry as mg

    material = mg.MeshLambertMaterial(color=COLORS[kind])
    vis[f"{node}/shaft"].set_object(mg.Cylinder(1.0, _RADIUS), material)
    vis[f"{node}/shaft"].set_transform(_transform(np.eye(3), 0.5 * _Y))
    vis[f"{node}_head/cone"].set_object(mg.Cylinder(_HEAD, radiusTop=0.0, radiusBottom=2.5 * _RADIUS), material)
    vis[f"{node}_head/cone"].set_transform(_transform(np.eye(3), 0.5 * _HEAD * _Y))


def keyframe(frame: Any, node: str, base: Array, force: Array, scale: float) -> None:
    """Key the arrow of ``force`` [N] at ``base`` in an animation ``frame``, ``scale`` metres per newton."""
    length = scale * float(np.linalg.norm(force))
    direction = force / np.linalg.norm(force) if length > 1e-9 else _Y
    R = np.asarray(pin.Quaternion.FromTwoVectors(_Y, direction).matrix())
    frame[node].set_transform(_transform(R, base))
    frame[node].set_property("scale", "vector3", [1.0, max(length, 1e-6), 1.0])
    frame[f"{node}_head"].set_transform(_transform(R, base + length * direction))
    frame[f"{node}_head"].set_property("scale", "vector3", [min(1.0, length / (2.0 * _HEAD) + 1e-6)] * 3)
