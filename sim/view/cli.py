"""The ``qphybrid view LOG.npz`` command: a recorded run's animation as an HTML file."""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["register"]


def _view(args: argparse.Namespace) -> int:
    from formulations.errors import QPHybridError
    from sim.view.from_log import view_npz

    try:
        path = view_npz(args.log, args.out)
    except QPHybridError as exc:
        print(f"qphybrid view: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)")
    return 0


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``view LOG [--out FILE]`` to ``subparsers``; the handler is ``args.func(args) -> exit code``."""
    view = subparsers.add_parser(
        "view",
        help="write the 3D animation of a run logged with 'qphybrid run ... --html' (one offline HTML file)",
        description="Rebuild a logged run's scene and write its animation as one self-contained HTML file.",
    )
    view.add_argument("log", help="an npz log written by 'qphybrid run <scenario> --html'")
    view.add_argument("--out", default=None, help="the HTML file to write (default: the log's name with .html)")
    view.set_defaults(func=_view)
    return view
