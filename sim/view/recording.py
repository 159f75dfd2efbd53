"""What a run records for its 3D view: subsampled configurations, measured forces, the desired path.

:class:`ViewRecorder` is an observer of :func:`sim.runlog.closed_loop`: it keeps one sample every
``stride`` plant steps (``fps`` samples per simulated second, at most ``max_frames`` in all), so a
run that does not ask for a view creates none and pays nothing.  :meth:`ViewRecorder.finish` returns a
:class:`ViewLog`, which a run writes into its npz log (keys ``view__*``) and :func:`sim.view.write_html`
draws.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from formulations.assembly import Assembly
from formulations.surfaces import Plane
from sim.view.errors import ViewError, ViewLogError

Array = NDArray[np.float64]

__all__ = ["DEFAULT_FPS", "MAX_FRAMES", "ViewLog", "ViewRecorder", "desired_on_plane"]

#: Samples per simulated second by default: playback at the run's real time stays smooth.
DEFAULT_FPS = 50.0
#: At most this many samples per run by default (a 20 s run at 50 fps); longer runs are sampled sparser.
MAX_FRAMES = 1000


@dataclass(frozen=True)
class ViewLog:
    """One run's view recording (SI units, world frame); every array has one row per sample.

    ``t`` (m,) sample times [s]; ``q`` (m, nq) configurations; ``surface_forces`` (m, n_contacts) each
    surface contact's measured normal force [N] (positive pushes the point out of the surface, as
    :attr:`sim.plant.Plant.last_surface_forces`); ``grasp_forces`` (m, n_grasps, 3) the force each arm
    applies to the object at its grasp point [N]; ``desired`` (m, 3) the desired position of the tracked
    contact point, or shape (0, 3) when the run has none; ``scene`` the scenario's name and parameters
    (enough to rebuild its assembly, see :func:`sim.view.assembly_from_scene`).
    """

    t: Array
    q: Array
    surface_forces: Array
    grasp_forces: Array
    desired: Array = field(default_factory=lambda: np.zeros((0, 3)))
    scene: Mapping[str, Any] = field(default_factory=dict)

    def arrays(self) -> dict[str, NDArray[Any]]:
        """The recording as ``{"view.<name>": array}`` for :func:`sim.runlog.save_npz` (scene as JSON text)."""
        return {
            "view.t": self.t,
            "view.q": self.q,
            "view.surface_forces": self.surface_forces,
            "view.grasp_forces": self.grasp_forces,
            "view.desired": self.desired,
            "view.scene": np.array(json.dumps(dict(self.scene), sort_keys=True)),
        }

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, Any], source: str = "the log") -> ViewLog:
        """The recording in ``arrays`` (an open npz or a dict, keys ``view.*`` or ``view__*``), else ViewLogError."""
        keys = set(arrays.keys())

        def get(name: str) -> Any:
            for key in (f"view.{name}", f"view__{name}"):
                if key in keys:
                    return arrays[key]
            raise ViewLogError(
                f"{source} has no view recording (no key 'view__{name}'): rerun the scenario with --html"
            )

        try:
            scene = json.loads(str(get("scene")))
        except json.JSONDecodeError as exc:
            raise ViewLogError(f"{source}: 'view__scene' is not JSON text: {exc}") from exc
        if not isinstance(scene, dict):
            raise ViewLogError(f"{source}: 'view__scene' must hold a JSON object, got {scene!r}")
        log = cls(
            t=np.asarray(get("t"), dtype=float),
            q=np.asarray(get("q"), dtype=float),
            surface_forces=np.asarray(get("surface_forces"), dtype=float),
            grasp_forces=np.asarray(get("grasp_forces"), dtype=float),
            desired=np.asarray(get("desired"), dtype=float),
            scene=scene,
        )
        m = log.t.shape[0] if log.t.ndim == 1 else -1
        for name in ("q", "surface_forces", "grasp_forces"):
            if getattr(log, name).ndim < 2 or getattr(log, name).shape[0] != m:
                raise ViewLogError(f"{source}: 'view__{name}' has shape {getattr(log, name).shape}; want {m} rows")
        if m < 1 or log.desired.shape not in ((0, 3), (m, 3)):
            raise ViewLogError(f"{source}: {m} samples and a desired path of shape {log.desired.shape}")
        return log


class ViewRecorder:
    """Observer of a run that keeps what its view draws, every ``stride`` steps.

    Pass it (or a callable that calls it) as ``observe`` to :func:`sim.runlog.closed_loop`: after each
    of the ``steps`` plant steps of ``dt`` it is called with the plant.  It samples after steps
    ``1, 1 + stride, 1 + 2 stride, ...`` and after the last one, with ``stride`` the smallest number of
    steps that keeps at most ``fps`` samples per simulated second and at most ``max_frames`` samples.  The
    forces of a sample are those the plant reports for its last step (measured at the step's start).
    ``scene`` is stored with the recording (the scenario's name and parameters).
    """

    def __init__(
        self,
        assembly: Assembly,
        dt: float,
        steps: int,
        *,
        fps: float = DEFAULT_FPS,
        max_frames: int = MAX_FRAMES,
        scene: Mapping[str, Any] | None = None,
    ) -> None:
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ViewError(f"ViewRecorder: dt must be a positive number, got {dt!r}")
        if not (isinstance(steps, int) and steps >= 1):
            raise ViewError(f"ViewRecorder: steps must be an integer >= 1, got {steps!r}")
        if not (fps > 0.0 and math.isfinite(fps)):
            raise ViewError(f"ViewRecorder: fps must be a positive number, got {fps!r}")
        if not (isinstance(max_frames, int) and max_frames >= 2):
            raise ViewError(f"ViewRecorder: max_frames must be an integer >= 2, got {max_frames!r}")
        self.assembly = assembly
        self.steps = steps
        self.stride = max(1, math.ceil(1.0 / (fps * dt) - 1e-9), math.ceil(steps / (max_frames - 1)))
        self.scene = dict(scene or {})
        self._contacts = [f"contact{k}" for k in range(len(assembly.contacts))]
        self._grasps = [g.arm for g in assembly.grasps]
        self._count = 0
        self._t: list[float] = []
        self._q: list[Array] = []
        self._surface: list[list[float]] = []
        self._grasp: list[Array] = []

    def __call__(self, plant: Any) -> None:
        self._count += 1
        if (self._count - 1) % self.stride and self._count != self.steps:
            return
        s = plant.state
        self._t.append(float(s.t))
        self._q.append(np.array(s.q, dtype=float))
        forces = plant.last_surface_forces
        self._surface.append([forces.get(name, 0.0) for name in self._contacts])
        wrenches = plant.last_grasp_wrenches
        n_f = 2 if self.assembly.planar else 3  # planar wrenches are [f_x, f_y, tau_z]
        g = np.zeros((len(self._grasps), 3))
        for i, arm in enumerate(self._grasps):
            g[i, :n_f] = np.asarray(wrenches[arm], dtype=float)[:n_f]
        self._grasp.append(g)

    def finish(self, history: Mapping[str, NDArray[Any]] | None = None) -> ViewLog:
        """The recording so far; with a controller ``history`` (see :func:`desired_on_plane`) its desired path."""
        if not self._t:
            raise ViewError("ViewRecorder.finish: nothing recorded (the recorder was never called)")
        t = np.array(self._t)
        desired = np.zeros((0, 3))
        if history is not None:
            desired = desired_on_plane(self.assembly, history, t)
        return ViewLog(
            t=t,
            q=np.array(self._q),
            surface_forces=np.array(self._surface, dtype=float).reshape(len(t), len(self._contacts)),
            grasp_forces=np.array(self._grasp).reshape(len(t), len(self._grasps), 3),
            desired=desired,
            scene=self.scene,
        )


def desired_on_plane(assembly: Assembly, history: Mapping[str, NDArray[Any]], t: Array) -> Array:
    """The desired world position at times ``t`` of the point the law tracks on the first surface contact.

    ``history`` holds the controller's ``"t"``, ``"signals.x_t"`` (whose first two entries, or one in
    a planar scene, are the tangent coordinates of the contact point; orientation entries may follow)
    and ``"signals.e_t"`` (``x_t - x_d``).  On a :class:`~formulations.surfaces.Plane` the point with
    tangent coordinates ``x_d`` is ``offset n + T x_d`` (its tangent basis ``T``; a 1-D ``x_d`` uses
    the first tangent direction).  Returns shape ``(0, 3)`` when the assembly has no
    surface contact, the first one is not a plane, or the history lacks those signals.
    """
    none = np.zeros((0, 3))
    if not assembly.contacts or not isinstance(assembly.contacts[0].surface, Plane):
        return none
    if not {"t", "signals.x_t", "signals.e_t"} <= set(history):
        return none
    plane = assembly.contacts[0].surface
    t_h = np.asarray(history["t"], dtype=float)
    x_d = np.asarray(history["signals.x_t"], dtype=float) - np.asarray(history["signals.e_t"], dtype=float)
    x_d = x_d.reshape(len(t_h), -1)[:, :2]
    if len(t_h) == 0:
        return none
    x_at = np.column_stack([np.interp(t, t_h, x_d[:, k]) for k in range(x_d.shape[1])])
    T = plane.tangent_basis[:, : x_d.shape[1]]
    return np.asarray(plane.offset * plane.plane_normal + x_at @ T.T)


def frame_positions(assembly: Assembly, q: Array, frames: list[int]) -> Array:
    """World positions, shape ``(len(q), len(frames), 3)``, of the model frames ``frames`` at each row of ``q``."""
    data = assembly.create_data()
    out = np.zeros((len(q), len(frames), 3))
    for i, qi in enumerate(q):
        pin.framesForwardKinematics(assembly.model, data, qi)
        for j, fid in enumerate(frames):
            out[i, j] = data.oMf[fid].translation
    return out
