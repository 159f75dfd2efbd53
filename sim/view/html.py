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
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from formulations.assembly import Assembly
from sim.view.arrows import COLORS as ARROW_COLORS
from sim.view.arrows import auto_scale, force_arrows
from sim.view.arrows import draw as draw_arrow
from sim.view.arrows import keyframe as keyframe_arrow
from sim.view.errors import ViewError, ViewExportError
from sim.view.recording import ViewLog
from sim.view.visuals import assembly_visuals

Array = NDArray[np.float64]

__all__ = ["ROOT", "write_html"]

#: The meshcat path under which the view draws everything.
ROOT = "qphybrid"
_COLORS = {"desired": 0x111111, "marker": 0xC000C0}
_FOV = np.deg2rad(75.0)  # meshcat's default camera


def _import_meshcat() -> Any:
    """The ``meshcat`` package (0.3 imports pyzmq's deprecated ``zmq.eventloop.ioloop``: that warning is muted)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        import meshcat
        import meshcat.animation
        import meshcat.geometry
    return meshcat


@contextlib.contextmanager
def _meshcat() -> Iterator[Any]:
    """A ``meshcat.Visualizer`` on its own server subprocess (loopback), ended on exit."""
    meshcat = _import_meshcat()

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


def _homogeneous(R: Array, p: Array) -> Array:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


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


def _caption(title: str, scale: float, kinds: set[str], desired: bool) -> str:
    lines = [f"<b>{html.escape(title)}</b>"] if title else []
    legend = {"contact": "surface on the body", "grasp": "each arm on the object"}
    if kinds:
        what = ", ".join(f"<span style='color:#{ARROW_COLORS[k]:06x}'>{legend[k]}</span>" for k in legend if k in kinds)
        lines.append(f"arrows: measured forces, {100.0 * scale:g} cm per N ({what})")
    if desired:
        lines.append("black line and magenta dot: the desired path of the contact point")
    lines.append("Open Controls &gt; Animations: play, pause, time slider (real time)")
    style = (
        "position:fixed;left:8px;top:8px;padding:6px 9px;background:rgba(255,255,255,0.82);"
        "font:13px/1.45 sans-serif;color:#222;border-radius:4px;pointer-events:none"
    )
    return f"<div id='qphybrid-caption' style='{style}'>{'<br>'.join(lines)}</div>\n"


def _check(assembly: Assembly, log: ViewLog, path: Path, force_scale: float | None, camera: Any) -> Array | None:
    """Validate the arguments of :func:`write_html`; return the camera direction (world frame) or None."""
    if log.q.ndim != 2 or log.q.shape[1] != assembly.nq:
        raise ViewError(f"the log's configurations have shape {log.q.shape}; the assembly needs nq = {assembly.nq}")
    if force_scale is not None and not (force_scale > 0.0 and np.isfinite(force_scale)):
        raise ViewError(f"force_scale must be a positive number of metres per newton, got {force_scale!r}")
    if not path.parent.is_dir():
        raise ViewError(f"cannot write {str(path)!r}: the directory {str(path.parent)!r} does not exist")
    if camera is None:
        return None
    d = np.asarray(camera, dtype=float) if np.size(camera) == 3 else np.zeros(0)
    if d.shape != (3,) or not np.isfinite(d).all() or np.linalg.norm(d) < 1e-9:
        raise ViewError(f"camera must be a non-zero direction (3 numbers), got {camera!r}")
    return d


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
    ``arm_visuals`` as there), the arrows of :func:`sim.view.arrows.force_arrows` at ``force_scale``
    metres per newton (default :func:`sim.view.arrows.auto_scale`: the largest force about 0.25 m
    long), the desired path with a dot moving along it, and a caption.  Gravity points down the page.
    ``camera`` is the direction from the scene's centre to the eye, world frame (default: an oblique
    view from the front, or square onto a planar scene).  Raises :class:`~sim.view.errors.ViewError`
    on a bad argument or an unwritable path.
    """
    out = Path(path)
    direction = _check(assembly, log, out, force_scale, camera)
    meshcat = _import_meshcat()

    model, data = assembly.model, assembly.create_data()
    arrows = force_arrows(assembly, log)
    contacts = [a.bases for a in arrows if a.kind == "contact"]
    geom = assembly_visuals(
        assembly, arm_visuals=arm_visuals, surface_centres=[c.mean(axis=0) for c in contacts] if contacts else None
    )
    moving = sorted({int(g.parentJoint) for g in geom.geometryObjects if g.parentJoint != 0})
    placements = []  # per sample, the world placement of each moving joint
    for q in log.q:
        pin.forwardKinematics(model, data, q)
        placements.append([data.oMi[j].copy() for j in moving])
    scale = force_scale if force_scale is not None else auto_scale(arrows)
    if scale is None:  # no force to draw
        arrows, scale = [], 0.0
    has_desired = log.desired.shape[0] == len(log.t)
    R_display = _display_rotation(assembly)
    points = [M.translation for row in placements for M in row] + [a.base.translation for a in assembly.arms]
    points += [p for a in arrows for p in a.bases] + list(log.desired)
    target, offset = _camera(np.array(points) @ R_display.T, None if direction is None else R_display @ direction)

    mg = meshcat.geometry
    with _meshcat() as vis:
        vis["/Axes"].set_property("visible", False)
        vis["/Grid"].set_property("visible", False)
        vis["/Background"].set_property("top_color", [0.98, 0.98, 0.98])  # Pinocchio's "gray"
        vis["/Background"].set_property("bottom_color", [0.78, 0.78, 0.80])
        # meshcat's orbit controls look at the world origin: move the scene's centre there
        vis[ROOT].set_transform(_homogeneous(R_display, -target))
        vis["/Cameras/default/rotated/<object>"].set_property("position", [offset[0], offset[2], -offset[1]])
        nodes = _load_bodies(vis, assembly, geom)
        for a in arrows:
            draw_arrow(vis, f"{ROOT}/forces/{a.name}", a.kind)
        if has_desired:
            line = mg.PointsGeometry(log.desired.T.astype(np.float32))
            vis[f"{ROOT}/desired/path"].set_object(mg.Line(line, mg.LineBasicMaterial(color=_COLORS["desired"])))
            vis[f"{ROOT}/desired/point"].set_object(mg.Sphere(0.012), mg.MeshLambertMaterial(color=_COLORS["marker"]))
        anim = meshcat.animation.Animation(default_framerate=1)  # keyframes at the samples' times in seconds
        for i, t in enumerate(log.t):
            with anim.at_frame(vis, float(t)) as frame:
                for j, M in zip(moving, placements[i], strict=True):
                    frame[nodes[j]].set_transform(_homogeneous(M.rotation, M.translation))
                for a in arrows:
                    keyframe_arrow(frame, f"{ROOT}/forces/{a.name}", a.bases[i], a.forces[i], scale)
                if has_desired:
                    frame[f"{ROOT}/desired/point"].set_transform(_homogeneous(np.eye(3), log.desired[i]))
        vis.set_animation(anim, play=True, repetitions=1_000_000)
        page = vis.static_html()
    page = _decorate(page, title or "qphybrid", _caption(title, scale, {a.kind for a in arrows}, has_desired))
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
