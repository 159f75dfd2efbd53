"""A recorded log back to its animation: rebuild the scenario's assembly and write the HTML.

A log written with ``--html`` holds the view recording (:class:`sim.view.recording.ViewLog`) and its
scene, ``{"scenario": name, "params": {...}, "title": ...}``.  The scenario module
``sim.scenario_<name>`` rebuilds the assembly with ``view_assembly(**params)``.
"""

from __future__ import annotations

import importlib
import os
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from formulations.assembly import Assembly
from sim.view.errors import ViewError, ViewLogError
from sim.view.html import write_html
from sim.view.recording import ViewLog

__all__ = ["SCENES", "assembly_from_scene", "read_view_log", "view_npz"]

#: The scenarios whose logs can be viewed (each module has ``view_assembly``).
SCENES: tuple[str, ...] = ("cooperative", "wall")


def assembly_from_scene(scene: Mapping[str, Any]) -> Assembly:
    """The assembly of ``scene`` (``{"scenario": one of SCENES, "params": keyword arguments}``)."""
    name = scene.get("scenario")
    if name not in SCENES:
        raise ViewLogError(f"the log's scene names scenario {name!r}; viewable scenarios: {', '.join(SCENES)}")
    params = scene.get("params", {})
    if not isinstance(params, dict):
        raise ViewLogError(f"the log's scene parameters must be a mapping, got {params!r}")
    module = importlib.import_module(f"sim.scenario_{name}")
    try:
        return module.view_assembly(**params)
    except TypeError as exc:
        raise ViewLogError(f"the log's parameters {params} do not rebuild scenario {name!r}: {exc}") from exc


def read_view_log(path: str | os.PathLike[str]) -> ViewLog:
    """The view recording in the npz log ``path``, else :class:`~sim.view.errors.ViewError` naming the problem."""
    p = Path(path)
    if not p.is_file():
        raise ViewError(f"no such log file: {str(p)!r}")
    try:
        with np.load(p, allow_pickle=False) as npz:
            return ViewLog.from_arrays(npz, source=str(p))
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        if isinstance(exc, ViewError):
            raise
        raise ViewLogError(f"{str(p)!r} is not a readable npz log: {exc}") from exc


def view_npz(path: str | os.PathLike[str], out: str | os.PathLike[str] | None = None) -> Path:
    """Write the animation of the npz log ``path`` to ``out`` (default: the log's name with ``.html``)."""
    log = read_view_log(path)
    target = Path(path).with_suffix(".html") if out is None else Path(out)
    return write_html(assembly_from_scene(log.scene), log, target, title=str(log.scene.get("title", "")))
