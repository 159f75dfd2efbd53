"""The view's part in a ``qphybrid run`` scenario: a recorder when asked for, the log and the page after."""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from formulations.assembly import Assembly
from sim.runlog import save_npz
from sim.view.html import write_html
from sim.view.recording import ViewRecorder

__all__ = ["save_run", "view_recorder"]


def view_recorder(
    assembly: Assembly, dt: float, steps: int, enabled: bool, scenario: str, params: Mapping[str, Any], title: str
) -> ViewRecorder | None:
    """A :class:`ViewRecorder` of a run of ``scenario`` (rebuilt from ``params``), or None unless ``enabled``."""
    if not enabled:
        return None
    return ViewRecorder(assembly, dt, steps, scene={"scenario": scenario, "params": dict(params), "title": title})


def save_run(
    stem: Path,
    log: dict[str, Any],
    assembly: Assembly,
    view: ViewRecorder | None,
    history: Mapping[str, Any],
) -> list[Path]:
    """Write ``<stem>.npz`` (``log``, plus the view recording) and, with a ``view``, ``<stem>.html``.

    Prints the page's frame count, size and writing time.  Returns the paths written.
    """
    if view is None:
        return [save_npz(stem.with_suffix(".npz"), log)]
    recording = view.finish(history)
    files = [save_npz(stem.with_suffix(".npz"), {**log, **recording.arrays()})]
    t0 = time.perf_counter()
    page = write_html(assembly, recording, stem.with_suffix(".html"), title=str(recording.scene.get("title", "")))
    print(
        f"view {page.name}: {len(recording.t)} frames, {page.stat().st_size / 1e6:.2f} MB, "
        f"written in {time.perf_counter() - t0:.2f} s"
    )
    return [*files, page]
