"""See the motion: a run's 3D animation as one self-contained HTML file (meshcat, offline).

- :class:`ViewRecorder` samples a run (configurations, measured forces) when a view is asked for;
  :class:`ViewLog` is the recording, stored in the run's npz log.
- :func:`assembly_visuals` is what is drawn (URDF visuals or stand-ins, the object, the surfaces).
- :func:`write_html` writes the page; :func:`view_npz` does it from a recorded log.
"""

from sim.view.errors import ViewError, ViewExportError, ViewLogError
from sim.view.from_log import SCENES, assembly_from_scene, read_view_log, view_npz
from sim.view.html import write_html
from sim.view.recording import DEFAULT_FPS, MAX_FRAMES, ViewLog, ViewRecorder, desired_on_plane
from sim.view.visuals import assembly_visuals, box_size

__all__ = [
    "DEFAULT_FPS",
    "MAX_FRAMES",
    "SCENES",
    "ViewError",
    "ViewExportError",
    "ViewLog",
    "ViewLogError",
    "ViewRecorder",
    "assembly_from_scene",
    "assembly_visuals",
    "box_size",
    "desired_on_plane",
    "read_view_log",
    "view_npz",
    "write_html",
]
