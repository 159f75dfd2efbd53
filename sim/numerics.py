"""The plant's non-finite watch: cheap finiteness tests and the internal signal of the fast path.

The plant's kernels (:mod:`sim.kkt`, :mod:`formulations.constraint_kernel`, :mod:`sim.contacts`,
:mod:`sim.projection`) run unchecked on the fast path.  When a step's result is
not finite, :class:`sim.plant.Plant` re-runs it with ``Guard.checking`` set, so
that every kernel checks what it computes and records the first bad quantity in
``Guard.bad`` before raising :class:`UnstableError`; the plant turns that into a
:class:`sim.errors.SimulationDivergedError` naming the time, the quantity and
the index.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.blas import ddot

FloatArray = NDArray[np.float64]

#: A read-only empty vector and matrix (placeholders for terms a scene does not have).
NONE: FloatArray = np.zeros(0)
NONE.flags.writeable = False
NONE2: FloatArray = np.zeros((0, 0))
NONE2.flags.writeable = False


class UnstableError(Exception):
    """Internal: a non-finite number was met on the fast path (the step is re-run with checks to name it)."""


def finite_vec(x: FloatArray) -> bool:
    """True if every entry of the float64 vector ``x`` is finite (one BLAS ``ddot``; exact fallback on overflow)."""
    if x.ndim != 1 or not x.size:
        return bool(np.all(np.isfinite(x)))
    return math.isfinite(ddot(x, x)) or bool(np.all(np.isfinite(x)))


def first_bad(x: FloatArray) -> int | None:
    """The index of the first non-finite entry of ``x`` (None if all are finite)."""
    bad = np.flatnonzero(~np.isfinite(np.asarray(x, dtype=float)))
    return int(bad[0]) if bad.size else None


def as_slice(idx: NDArray[np.intp]) -> slice | NDArray[np.intp]:
    """A contiguous index array as a slice (views are cheaper than fancy indexing)."""
    if idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return slice(int(idx[0]), int(idx[0]) + idx.size)
    return idx


class Guard:
    """Whether the kernels check what they compute (``checking``), and the first bad quantity met (``bad``).

    ``bad`` is ``(quantity, index)``: the name of what went bad (``"q"``,
    ``"qdd"``, ``"M"``, ``"Phi"``, ...) and its first offending index (or None).
    """

    __slots__ = ("bad", "checking")

    def __init__(self) -> None:
        self.checking = False
        self.bad: tuple[str, int | None] = ("state", None)

    def check(self, what: str, x: FloatArray) -> None:
        """Raise :class:`UnstableError` (recording ``what`` and the index) if ``x`` is not finite."""
        arr = np.atleast_1d(np.asarray(x, dtype=float))
        if not finite_vec(arr):
            self.bad = (what, first_bad(arr))
            raise UnstableError(what)

    def fail(self, what: str, index: int | None, message: str) -> UnstableError:
        """Record ``(what, index)`` and return the :class:`UnstableError` to raise."""
        self.bad = (what, index)
        return UnstableError(message)


__all__ = ["NONE", "NONE2", "FloatArray", "Guard", "UnstableError", "as_slice", "finite_vec", "first_bad"]
