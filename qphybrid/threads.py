"""BLAS threads for small dense algebra: one by default (``docs/architecture.md``, "Speed").

The controller's and the plant's matrices are tens of rows wide; a multi-threaded BLAS spends
more time waking its threads than multiplying (in one run the plant for six arms took 2.6 ms a
step with OpenBLAS's default threads and 1.1 ms with one).  Building a
:class:`~qphybrid.HybridController` or a ``sim.plant.Plant`` therefore limits the process's BLAS
pools to one thread, once, through ``threadpoolctl``.

Override with the environment variable ``QPHYBRID_BLAS_THREADS``: a number of threads, or
``keep`` to leave the BLAS configuration alone.  :func:`limit_blas_threads` can also be called
directly (``limit_blas_threads(None)`` undoes a limit this module set).
"""

from __future__ import annotations

import os
from typing import Any

from formulations.errors import ParameterError

__all__ = ["ENV", "blas_threads", "limit_blas_threads", "limit_by_default"]

#: The environment variable that overrides the default (a count, or ``keep``).
ENV = "QPHYBRID_BLAS_THREADS"

_limiter: Any = None
_applied = False


def _requested() -> int | None:
    value = os.environ.get(ENV, "1").strip().lower()
    if value in ("keep", ""):
        return None
    try:
        n = int(value)
    except ValueError as exc:
        raise ParameterError(f"{ENV} must be a number of threads or 'keep', got {value!r}") from exc
    if n < 1:
        raise ParameterError(f"{ENV} must be >= 1 (or 'keep'), got {n}")
    return n


def limit_blas_threads(n: int | None = 1) -> None:
    """Limit every BLAS pool of the process to ``n`` threads (``None``: undo a limit set here)."""
    global _limiter
    from threadpoolctl import threadpool_limits

    if _limiter is not None:
        _limiter.restore_original_limits()
        _limiter = None
    if n is not None:
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise ParameterError(f"the number of BLAS threads must be an integer >= 1, got {n!r}")
        _limiter = threadpool_limits(limits=n, user_api="blas")


def limit_by_default() -> None:
    """Apply :data:`ENV` (default: one thread) the first time the library's hot path is built."""
    global _applied
    if _applied:
        return
    _applied = True
    n = _requested()
    if n is not None:
        limit_blas_threads(n)


def blas_threads() -> list[int]:
    """The current thread count of each BLAS pool of the process."""
    from threadpoolctl import threadpool_info

    return [int(p["num_threads"]) for p in threadpool_info() if p.get("user_api") == "blas"]
