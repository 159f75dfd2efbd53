"""A real headless Chromium (the system's package, driven by playwright) for the view's browser test.

The browser is never downloaded: ``chromium`` comes from the system's package manager (``.ci/run``
installs it when it is missing), or from ``$QPHYBRID_CHROMIUM``.  When it cannot be found or
started, :func:`headless_page` fails the test with that reason; it never skips.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

#: Chromium's switches for a headless run that reaches for no network of its own.
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)


def chromium_path() -> str:
    """``$QPHYBRID_CHROMIUM``, or ``chromium`` on the PATH; fails the test (with how to install it) if neither."""
    path = os.environ.get("QPHYBRID_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    if not path or not Path(path).is_file():
        pytest.fail(
            "the browser test needs Chromium, not found (set QPHYBRID_CHROMIUM or install the Debian package: "
            "apt-get update && apt-get install -y chromium, as .ci/run does)",
            pytrace=False,
        )
    return path


@contextmanager
def headless_page(width: int = 1000, height: int = 700) -> Iterator[Any]:
    """A playwright ``Page`` of a fresh headless Chromium profile, ``width`` x ``height`` pixels."""
    try:
        from playwright.sync_api import Error, sync_playwright
    except ImportError as exc:
        pytest.fail(f"the browser test needs the 'playwright' package (pip install -e '.[dev]'): {exc}", pytrace=False)
    executable = chromium_path()
    with tempfile.TemporaryDirectory(prefix="qphybrid-chromium-") as profile, sync_playwright() as pw:
        try:
            context = pw.chromium.launch_persistent_context(
                profile,
                executable_path=executable,
                headless=True,
                args=list(FLAGS),
                viewport={"width": width, "height": height},
            )
        except Error as exc:
            pytest.fail(f"could not start Chromium at {executable}: {exc}", pytrace=False)
        try:
            yield context.pages[0] if context.pages else context.new_page()
        finally:
            context.close()
