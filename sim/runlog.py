"""Shared helpers of the ``qphybrid run`` scenarios: the closed loop, the results table, logs and figures."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from formulations.errors import ParameterError

Array = NDArray[Any]

__all__ = ["ScenarioError", "check_out_dir", "closed_loop", "print_table", "rms", "save_npz", "validate_name"]


class ScenarioError(ParameterError):
    """A bad scenario option (unknown name, unwritable output directory): one line, exit code 2."""


def validate_name(kind: str, value: str, valid: Sequence[str]) -> str:
    """``value`` if it is one of ``valid``, else :class:`ScenarioError` listing the valid names."""
    if value not in valid:
        raise ScenarioError(f"unknown {kind} {value!r}; valid: {', '.join(valid)}")
    return value


def check_out_dir(out_dir: str | os.PathLike[str], what: str = "output directory") -> Path:
    """Create ``out_dir`` and check it is writable, else :class:`ScenarioError` saying so (``what`` names it)."""
    path = Path(out_dir)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".qphybrid-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ScenarioError(f"cannot write to {what} {str(path)!r}: {exc.strerror or exc}") from exc
    return path


def closed_loop(
    plant: Any,
    ctrl: Any,
    steps: int,
    *,
    progress: bool,
    desc: str,
    observe: Callable[[Any], None] | Sequence[Callable[[Any], None] | None] | None = None,
) -> float:
    """Run ``steps`` plant steps with the torque of ``ctrl`` held over each (forces measured one step late).

    ``observe(plant)`` (or each of a sequence of observers, None entries skipped) is called after
    every step (to log what the plant measured).  Returns the wall time [s].  A tqdm bar is shown
    when ``progress``.
    """
    from tqdm import tqdm

    observers = [f for f in (observe if isinstance(observe, Sequence) else (observe,)) if f is not None]
    t0 = time.perf_counter()
    for _ in tqdm(range(steps), desc=desc, unit="step", disable=not progress, leave=False):
        s = plant.state
        plant.step(ctrl.torques(s.t, s, forces=plant))
        for f in observers:
            f(plant)
    return time.perf_counter() - t0


def real_time_factor(history: Mapping[str, Array], wall_time: float) -> float:
    """Simulated time over wall time of a closed loop (> 1: faster than real time), from its history's ``t``."""
    t = np.asarray(history["t"])
    if t.size == 0 or wall_time <= 0.0:
        return float("nan")
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    return (float(t[-1] - t[0]) + dt) / wall_time


def rms(x: Array, axis: int = 0) -> Array:
    """Root mean square along ``axis``."""
    return np.sqrt(np.mean(np.square(x), axis=axis))


def save_npz(path: Path, arrays: Mapping[str, Array]) -> Path:
    """Write the numeric arrays of ``arrays`` (strings kept as unicode arrays) to a compressed npz."""
    clean = {k.replace(".", "__"): np.asarray(v) for k, v in arrays.items() if np.asarray(v).dtype != object}
    np.savez_compressed(path, **clean)  # type: ignore[arg-type]
    return path


def print_table(title: str, rows: Sequence[Mapping[str, str]], write: Callable[[str], None] = print) -> str:
    """Print ``rows`` (same keys, string values) as an aligned table under ``title``; return the text."""
    if not rows:
        return ""
    keys = list(rows[0])
    width = {k: max(len(k), *(len(r[k]) for r in rows)) for k in keys}
    lines = [title, "  ".join(k.rjust(width[k]) for k in keys), "  ".join("-" * width[k] for k in keys)]
    lines += ["  ".join(r[k].rjust(width[k]) for k in keys) for r in rows]
    text = "\n".join(lines)
    write(text)
    return text


def figure_setup() -> Any:
    """``matplotlib.pyplot`` with the Agg backend (no display needed) and a clean style."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"axes.grid": True, "grid.alpha": 0.3, "figure.dpi": 110, "legend.fontsize": 8})
    return plt


def fail(message: str) -> int:
    """Print ``qphybrid run: error: <message>`` as one line on stderr; return exit code 2."""
    import sys

    print(f"qphybrid run: error: {message}", file=sys.stderr)
    return 2
