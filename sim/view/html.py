"""A run's 3D animation as one self-contained HTML file, drawn by meshcat through Pinocchio's visualizer.

:func:`write_html` loads the geometry of :func:`sim.view.visuals.assembly_visuals` with
``pinocchio.visualize.MeshcatVisualizer``, adds arrows for the measured forces and the desired
path, and records a meshcat animation with one keyframe per sample at the sample's simulated time,
so the page plays at the run's real time (meshcat's *Animations* controls: play, pause, a time
slider, a time scale).  meshcat keeps the scene in its server (a subprocess on 127.0.0.1, started
for the export and ended after it), which exports it with the three.js viewer bundle that ships in
the meshcat wheel: the page loads nothing from the network and needs no server.
"""

from __future__ import annotations

import contextlib
import html
import io
import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from formulations.assembly import Assembly
from sim.view.errors import ViewError, ViewExportError
from sim.view.recording import ViewLog, frame_positions
from sim.view.visuals import assembly_visuals

Array = NDArray[np.float64]

__all__ = ["ROOT", "write_html"]

#: The meshcat path under which the view draws everything.
ROOT = "qphybrid"
_COLORS = {"contact": 0xD62728, "grasp": 0x2CA02C, "desired": 0x111111, "marker": 0xC000C0}
_Y = np.array([0.0, 1.0, 0.0])
_FOV = np.deg2rad(75.0)  # meshcat's default camera


@contextlib.contextmanager
def _meshcat() -> Iterator[Any]:
    """A ``meshcat.Visualizer`` on its own server subprocess (loopback), ended on exit."""
    import meshcat

    with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the server's URL
        vis = meshcat.Visualizer()
    try:
        yield vis
    finally:
        proc = vis.window.server_proc
        proc.kill()
        proc.wait()


def _display_rotation(assembly: Assembly) -> Array:
    """The rotation that points the model's gravity down the viewer's -z (identity without gravity)."""
    g = np.asarray(assembly.model.gravity.linear, dtype=float)
    if np.linalg.norm(g) < 1e-12:
        return np.eye(3)
    return np.asarray(pin.Quaternion.FromTwoVectors(g / np.linalg.norm(g), -np.array([0.0, 0.0, 1.0])).matrix())


def _homogeneous(R: Array, p: Array, scale: Array | None = None) -> Array:
    T = np.eye(4)
    T[:3, :3] = R if scale is None else R @ np.diag(scale)
    T[:3, 3] = p
    return T


def _nice(x: float) -> float:
    """The largest of 1, 2, 5 times a power of ten not above ``x``."""
    e = 10.0 ** np.floor(np.log10(x))
    return float(max(m * e for m in (1.0, 2.0, 5.0) if m * e <= x * (1 + 1e-12)))


def _camera(points: Array, direction: Array | None) -> tuple[Array, Array]:
    """``(target, offset)``: look at the points' box centre from far enough to see them all (display frame)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = 0.5 * (lo + hi)
    radius = max(float(np.linalg.norm(points - centre, axis=1).max()), 0.2)
    if direction is None:
        flat = np.flatnonzero(hi - lo < 1e-6)  # a planar scene: look at its plane
        direction = np.array([1.0, -0.4, 0.7])
        if flat.size:
            direction = np.zeros(3)
            direction[flat[0]] = -1.0
            direction += np.array([0.15, 0.0, 0.25]) if flat[0] == 1 else np.array([0.0, 0.15, 0.25])
    d = np.asarray(direction, dtype=float)
    if d.shape != (3,) or not np.isfinite(d).all() or np.linalg.norm(d) < 1e-9:
        raise ViewError(f"camera direction must be a non-zero 3-vector, got {direction!r}")
    return centre, d / np.linalg.norm(d) * 0.9 * radius / np.sin(0.5 * _FOV)


def _load_bodies(vis: Any, assembly: Assembly, geom: pin.GeometryModel) -> dict[int, str]:
    """Send every geometry object under ``ROOT/bodies/<joint>``; return ``{joint id: node}`` of moving ones."""
    from pinocchio.visualize import MeshcatVisualizer
    from pinocchio.visualize.meshcat_visualizer import applyScalingOnHomegeneousTransform

    viz = MeshcatVisualizer(assembly.model, visual_model=geom)
    viz.initViewer(viewer=vis)
    moving: dict[int, str] = {}
    for g in geom.geometryObjects:
        joint = int(g.parentJoint)
        group = f"{ROOT}/bodies/{'world' if joint == 0 else assembly.model.names[joint]}"
        viz.viewerVisualGroupName = group
        viz.loadViewerGeometryObject(g, pin.GeometryType.VISUAL)
        node = viz.getViewerNodeName(g, pin.GeometryType.VISUAL)
        vis[node].set_transform(applyScalingOnHomegeneousTransform(g.placement.homogeneous, g.meshScale))
        if joint:
            moving[joint] = group
    return moving


def _arrow(vis: Any, node: str, color: int, radius: float) -> float:
    """An arrow along +y of ``node``: a unit shaft (scaled along y) and a head node ``<node>_head``."""
    import meshcat.geometry as mg

    material = mg.MeshLambertMaterial(color=color)
    head = 4.0 * radius
    vis[f"{node}/shaft"].set_object(mg.Cylinder(1.0, radius), material)
    vis[f"{node}/shaft"].set_transform(_homogeneous(np.eye(3), 0.5 * _Y))
    vis[f"{node}_head/cone"].set_object(mg.Cylinder(head, radiusTop=0.0, radiusBottom=2.5 * radius), material)
    vis[f"{node}_head/cone"].set_transform(_homogeneous(np.eye(3), 0.5 * head * _Y))
    return head


def _arrow_frame(frame: Any, node: str, base: Array, force: Array, scale: float, head: float) -> None:
    """Keyframe the arrow of ``force`` [N] at ``base``: ``scale`` metres per newton."""
    length = scale * float(np.linalg.norm(force))
    direction = force / np.linalg.norm(force) if length > 1e-9 else _Y
    R = np.asarray(pin.Quaternion.FromTwoVectors(_Y, direction).matrix())
    frame[node].set_transform(_homogeneous(R, base))
    frame[node].set_property("scale", "vector3", [1.0, max(length, 1e-6), 1.0])
    frame[f"{node}_head"].set_transform(_homogeneous(R, base + length * direction))
    frame[f"{node}_head"].set_property("scale", "vector3", [min(1.0, length / (2.0 * head) + 1e-6)] * 3)


def _caption(title: str, scale: float | None, kinds: set[str], desired: bool) -> str:
    lines = [f"<b>{html.escape(title)}</b>"] if title else []
    legend = {"contact": "surface on the body", "grasp": "each arm on the object"}
    if scale is not None and kinds:
        what = ", ".join(
            f"<span style='color:#{_COLORS[k]:06x}'>{legend[k]}</span>" for k in ("contact", "grasp") if k in kinds
        )
        lines.append(f"arrows: measured forces, {100.0 * scale:g} cm per N ({what})")
    if desired:
        lines.append("black line and magenta dot: the desired path of the contact point")
    lines.append("Open Controls &gt; Animations: play, pause, time slider (real time)")
    style = (
        "position:fixed;left:8px;top:8px;padding:6px 9px;background:rgba(255,255,255,0.82);"
        "font:13px/1.45 sans-serif;color:#222;border-radius:4px;pointer-events:none"
    )
    return f"<div id='qphybrid-caption' style='{style}'>{'<br>'.join(lines)}</div>\n"


def write_html(
    assembly: Assembly,
    log: ViewLog,
    path: str | os.PathLike[str],
    *,
    title: str = "",
    arm_visuals: Mapping[str, pin.GeometryModel] | None = None,
    force_scale: float | None = None,
    camera: Any = None,
) -> Path:
    """Write the animation of ``log`` (recorded on ``assembly``) to the HTML file ``path``; return the path.

    The page shows the arms, the object and the plane surfaces (:func:`sim.view.visuals.assembly_visuals`,
    ``arm_visuals`` as there), an arrow per surface contact (the surface's force on the body) and per
    grasp (the arm's force on the object) at ``force_scale`` metres per newton (default: a round value
    that draws the largest force about 0.25 m long), the desired path and a dot moving along it, and a
    caption.  Gravity points down the page.  ``camera`` is the direction from the scene's centre to the
    eye in the world frame (default: an oblique view, or square onto a planar scene).  Raises
    :class:`~sim.view.errors.ViewError` on a bad argument or an unwritable path.
    """
    if log.q.ndim != 2 or log.q.shape[1] != assembly.nq:
        raise ViewError(f"the log's configurations have shape {log.q.shape}; the assembly needs nq = {assembly.nq}")
    if force_scale is not None and not (force_scale > 0.0 and np.isfinite(force_scale)):
        raise ViewError(f"force_scale must be a positive number of metres per newton, got {force_scale!r}")
    out = Path(path)
    if not out.parent.is_dir():
        raise ViewError(f"cannot write {str(out)!r}: the directory {str(out.parent)!r} does not exist")
    from meshcat.animation import Animation

    model = assembly.model
    contact_frames = [model.getFrameId(f"contact{k}") for k in range(len(assembly.contacts))]
    grasp_frames = [b.frame_a for b in assembly.constraint_blocks if b.kind != "surface"]
    contact_p = frame_positions(assembly, log.q, contact_frames)
    grasp_p = frame_positions(assembly, log.q, grasp_frames)
    geom = assembly_visuals(
        assembly, arm_visuals=arm_visuals, surface_centres=contact_p.mean(axis=0) if contact_frames else None
    )
    R_display = _display_rotation(assembly)
    normals = [np.asarray(c.surface.normal(contact_p[0, k]), dtype=float) for k, c in enumerate(assembly.contacts)]
    forces = np.concatenate(
        [
            log.surface_forces[:, :, None] * np.array(normals)[None] if normals else np.zeros((len(log.t), 0, 3)),
            log.grasp_forces,
        ],
        axis=1,
    )
    bases = np.concatenate([contact_p, grasp_p], axis=1)
    names = [f"contact{k}" for k in range(len(contact_frames))] + [f"grasp_{g.arm}" for g in assembly.grasps]
    colors = [_COLORS["contact"]] * len(contact_frames) + [_COLORS["grasp"]] * len(grasp_frames)
    peak = float(np.linalg.norm(forces, axis=2).max()) if forces.size else 0.0
    scale = force_scale if force_scale is not None else (_nice(0.25 / peak) if peak > 1e-9 else None)

    data = assembly.create_data()
    with _meshcat() as vis:
        import meshcat.geometry as mg

        vis["/Axes"].set_property("visible", False)
        vis["/Grid"].set_property("visible", False)
        vis["/Background"].set_property("top_color", [0.98, 0.98, 0.98])  # Pinocchio's "gray"
        vis["/Background"].set_property("bottom_color", [0.78, 0.78, 0.80])
        moving = _load_bodies(vis, assembly, geom)
        heads = {n: _arrow(vis, f"{ROOT}/forces/{n}", c, 0.006) for n, c in zip(names, colors, strict=True)}
        has_desired = log.desired.shape[0] == len(log.t)
        if has_desired:
            line = mg.PointsGeometry(log.desired.T.astype(np.float32))
            vis[f"{ROOT}/desired/path"].set_object(mg.Line(line, mg.LineBasicMaterial(color=_COLORS["desired"])))
            vis[f"{ROOT}/desired/point"].set_object(mg.Sphere(0.012), mg.MeshLambertMaterial(color=_COLORS["marker"]))
        anim = Animation(default_framerate=1)  # keyframes at the samples' times in seconds
        eye_points = []
        for i, (t, q) in enumerate(zip(log.t, log.q, strict=True)):
            pin.forwardKinematics(model, data, q)
            with anim.at_frame(vis, float(t)) as frame:
                for joint, node in moving.items():
                    M = data.oMi[joint]
                    frame[node].set_transform(_homogeneous(M.rotation, M.translation))
                    eye_points.append(M.translation.copy())
                for k, n in enumerate(names):
                    if scale is not None:
                        _arrow_frame(frame, f"{ROOT}/forces/{n}", bases[i, k], forces[i, k], scale, heads[n])
                if has_desired:
                    frame[f"{ROOT}/desired/point"].set_transform(_homogeneous(np.eye(3), log.desired[i]))
        vis.set_animation(anim, play=True, repetitions=1_000_000)
        eye_points += [a.base.translation for a in assembly.arms]
        pts = np.array(eye_points + list(bases.reshape(-1, 3)) + list(log.desired)) @ R_display.T
        cam_dir = None if camera is None else R_display @ np.asarray(camera, dtype=float)
        target, offset = _camera(pts, cam_dir)
        # meshcat's orbit controls look at the world origin: move the scene's centre there
        vis[ROOT].set_transform(_homogeneous(R_display, -target))
        vis["/Cameras/default/rotated/<object>"].set_property("position", [offset[0], offset[2], -offset[1]])
        page = vis.static_html()
    kinds = {"contact"} if contact_frames else set()
    kinds |= {"grasp"} if grasp_frames else set()
    page = _decorate(page, title or "qphybrid", _caption(title, scale, kinds, has_desired))
    try:
        out.write_text(page, encoding="utf-8")
    except OSError as exc:
        raise ViewError(f"cannot write {str(out)!r}: {exc.strerror or exc}") from exc
    return out


def _decorate(page: str, title: str, caption: str) -> str:
    """meshcat's page with ``title`` and the caption (before ``</body>``)."""
    from importlib.metadata import version

    for anchor in ("<title>MeshCat</title>", "</body>"):
        if anchor not in page:
            raise ViewExportError(f"meshcat {version('meshcat')}'s exported page has no {anchor!r}")
    page = page.replace("<title>MeshCat</title>", f"<title>{html.escape(title)}</title>", 1)
    return page.replace("</body>", caption + "</body>", 1)
