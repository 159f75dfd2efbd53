"""Typed errors of the 3D view (:mod:`sim.view`)."""

from __future__ import annotations

from formulations.errors import ParameterError, QPHybridError

__all__ = ["ViewError", "ViewExportError", "ViewLogError"]


class ViewError(ParameterError):
    """A bad argument of the view (a scene it cannot rebuild, a bad frame rate or output path)."""


class ViewLogError(ViewError):
    """A log has no view recording, or its view recording is malformed (the message names the key)."""


class ViewExportError(QPHybridError, RuntimeError):
    """meshcat's exported page is not what the view expects (names the anchor and meshcat's version)."""
