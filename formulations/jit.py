"""Compiled kernels for the per-step path (``docs/architecture.md``, "Speed").

A NumPy call on a vector of a few dozen entries costs about a microsecond of dispatch, whatever
the arithmetic; a control step written as such calls spends most of its time there.  The hot
sums, products and small factorizations are written instead as loops in one function each,
compiled by numba on first use and cached on disk beside the source (``__pycache__``), so
later processes load them at once.

:func:`kernel` is the one decorator: ``nopython`` mode, NumPy's floating-point semantics (a
division by zero gives ``inf`` or ``nan``, never an exception), no ``fastmath`` (results equal
the NumPy reference to round-off).  ``NUMBA_DISABLE_JIT=1`` runs every kernel as plain Python,
for debugging.  Each kernel's tests compare it with the NumPy formula it replaces.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba

F = TypeVar("F", bound=Callable[..., Any])

__all__ = ["kernel"]


def kernel(fn: F) -> F:
    """``fn`` compiled on first call (numba ``njit``, cached on disk)."""
    return cast(F, numba.njit(cache=True, nogil=True, error_model="numpy")(fn))
