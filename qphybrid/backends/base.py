"""The base class of every QP backend (:class:`QPSolver`) and the helpers the backends share.

:meth:`QPSolver.solve` validates the problem and the warm start, calls the
backend's ``_solve``, and checks its answer (status, finiteness, feasibility
within ``feasibility_tol``, and optimality: the KKT conditions of
:mod:`qphybrid.optimality` within ``optimality_tol``), raising
:class:`~qphybrid.errors.QPSolveError`.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from abc import ABC, abstractmethod
from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from formulations.errors import ParameterError
from qphybrid._checks import trusted
from qphybrid.errors import QPSolveError
from qphybrid.optimality import _stacked_eval, kkt_residuals
from qphybrid.problem import INF, Array, Problem, QPResult, WarmStart, _as_warm, _Raw

# --------------------------------------------------------------------------- the solver base class


class QPSolver(ABC):
    """A persistent QP solver; :meth:`solve` is the only method a caller needs.

    Args:
        name: the registry name.
        feasibility_tol: largest accepted :meth:`Problem.violation` of a
            returned point; worse raises :class:`QPSolveError`.
        optimality_tol: largest accepted relative KKT residual (stationarity,
            dual feasibility, complementarity; :func:`~qphybrid.optimality.kkt_residuals`)
            of a returned point and its duals; worse raises :class:`QPSolveError`.
        **options: backend settings, passed through (e.g. ``eps_abs`` for
            ProxQP/OSQP/PIQP, ``iter_limit`` for DAQP, or a CasADi ``conic``
            options dict entry).
    """

    #: whether the per-step QP's columns are scaled for this solver (:mod:`qphybrid.scaling`): interior-point
    #: and first-order methods need it, an active-set method with exact linear algebra does not
    needs_scaling: bool = True

    def __init__(
        self, name: str, *, feasibility_tol: float = 1e-6, optimality_tol: float = 1e-6, **options: Any
    ) -> None:
        for label, tol in (("feasibility_tol", feasibility_tol), ("optimality_tol", optimality_tol)):
            if isinstance(tol, bool) or not isinstance(tol, int | float) or not (np.isfinite(tol) and tol > 0):
                raise ParameterError(f"{label} must be a positive number, got {tol!r}")
        self.name = name
        self.feasibility_tol = float(feasibility_tol)
        self.optimality_tol = float(optimality_tol)
        self.options = dict(options)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, options={self.options!r})"

    def solve(self, problem: Problem, warm_start: WarmStart | QPResult | ArrayLike | None = None) -> QPResult:
        """Solve ``problem``, optionally from ``warm_start`` (a :class:`WarmStart`, a :class:`QPResult` or an x).

        Raises:
            QPSolveError: the backend raised, returned no point, reported a
                failure, or returned a point violating the constraints by more
                than ``feasibility_tol`` (relative; see :meth:`Problem.violation`),
                or a point whose KKT residuals exceed ``optimality_tol`` (the
                message names the condition and its value).
                The error keeps a copy of ``problem`` and the backend's status.
            ShapeError: ``warm_start`` does not match the problem.
        """
        if not isinstance(problem, Problem):
            raise ParameterError(f"solve() needs a qphybrid.solvers.Problem, got {type(problem).__name__}")
        ws = None if warm_start is None else _as_warm(warm_start, problem.n)
        t0 = time.perf_counter()
        try:
            raw = self._solve(problem, ws)
        except QPSolveError:  # a wrapper's inner solver already said what failed
            self._reset()
            raise
        except Exception as exc:  # every backend exception becomes one typed error
            self._reset()
            raise QPSolveError(
                f"solver {self.name!r} raised {type(exc).__name__}: {exc}",
                problem=problem.copy(),
                solver=self.name,
                status=f"exception: {type(exc).__name__}: {exc}",
            ) from exc
        elapsed = time.perf_counter() - t0
        return self._check(problem, raw, elapsed)

    def _check(self, problem: Problem, raw: _Raw, elapsed: float) -> QPResult:
        x = raw.x
        if not raw.ok or x is None:
            self._reset()
            raise QPSolveError(
                f"solver {self.name!r} failed: status {raw.status}"
                + (" (no solution returned)" if x is None else "")
                + f"; problem with n={problem.n}, m_eq={problem.m_eq}, m_in={problem.m_in}",
                problem=problem.copy(),
                solver=self.name,
                status=raw.status,
                x=None if x is None else np.array(x, dtype=float),
            )
        x = np.asarray(x, dtype=float)
        shaped = x.shape == (problem._key[0],)  # type: ignore[attr-defined]
        fast = shaped and raw.duals is not None and problem._stacked is not None
        if fast:  # the controller's path: finiteness, violation and KKT residuals in one pass
            finite, viol, kkt = _stacked_eval(problem, x, raw.duals)  # type: ignore[arg-type]
        else:  # the dot is inf/nan iff an entry is (or it overflows)
            finite = shaped and (math.isfinite(x @ x) or bool(np.isfinite(x).all()))
        if not finite:
            self._reset()
            raise QPSolveError(
                f"solver {self.name!r} returned a non-finite or mis-shaped x (shape {x.shape}), status {raw.status}",
                problem=problem.copy(),
                solver=self.name,
                status=raw.status,
                x=x.copy(),
            )
        estimated = False
        if not fast:
            viol = problem.violation(x)
        if not viol <= self.feasibility_tol:
            self._reset()
            raise QPSolveError(
                f"solver {self.name!r} reported {raw.status} but its point violates the constraints by {viol:.3e} "
                f"(relative) > feasibility_tol {self.feasibility_tol:.1e}",
                problem=problem.copy(),
                solver=self.name,
                status=f"constraint violation {viol:.3e} > {self.feasibility_tol:.1e} ({raw.status})",
                x=x.copy(),
                violation=viol,
            )
        if not fast:
            kkt, estimated = kkt_residuals(problem, x, raw.y, raw.z, raw.z_box, self._objective_scale())
        if not max(kkt) <= self.optimality_tol:
            self._reset()
            if fast:  # the breakdown, for the message
                kkt, estimated = kkt_residuals(problem, x, raw.y, raw.z, raw.z_box)
            cond, value = kkt.worst()
            raise QPSolveError(
                f"solver {self.name!r} reported {raw.status} but its point is not optimal: {cond} residual "
                f"{value:.3e} (relative) > optimality_tol {self.optimality_tol:.1e}"
                + (" (duals estimated: the backend returned none)" if estimated else ""),
                problem=problem.copy(),
                solver=self.name,
                status=f"not optimal: {cond} {value:.3e} > {self.optimality_tol:.1e} ({raw.status})",
                x=x.copy(),
                violation=viol,
            )
        # the frozen dataclass's __init__ costs a microsecond per call on the control path; the fields are ours
        return trusted(
            QPResult,
            x=x,
            y=raw.y,
            z=raw.z,
            z_box=raw.z_box,
            obj=problem.objective(x) if raw.obj is None else float(raw.obj),
            status=raw.status,
            solver=self.name,
            solve_time=elapsed,
            iterations=raw.iterations,
            violation=viol,
            kkt=kkt,
            duals_estimated=estimated,
        )

    @abstractmethod
    def _solve(self, problem: Problem, warm: WarmStart | None) -> _Raw:
        """Run the backend; exceptions are turned into :class:`QPSolveError` by :meth:`solve`."""

    def _objective_scale(self) -> float:
        """An objective scale for the last answer's KKT check (beyond ``problem.objective_scale``); 0: none."""
        return 0.0

    def _reset(self) -> None:  # noqa: B027  (optional hook)
        """Forget the workspace (called after any failure); the next solve sets up from scratch."""


# --------------------------------------------------------------------------- helpers


@contextlib.contextmanager
def silenced() -> Iterator[None]:
    """Silence C-level stdout and stderr (banners of qpOASES, SuperSCS, CasADi warnings) inside the block."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    saved: list[int] = []
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
    except OSError:  # pragma: no cover - no /dev/null
        yield
        return
    try:
        for fd in (1, 2):
            try:
                saved.append(os.dup(fd))
                os.dup2(devnull, fd)
            except OSError:
                saved.append(-1)
        yield
    finally:
        for fd, old in zip((1, 2), saved, strict=False):
            if old >= 0:
                os.dup2(old, fd)
                os.close(old)
        os.close(devnull)


def _check_settings(solver: str, options: dict[str, Any], valid: set[str]) -> None:
    """Reject option names the backend would silently ignore."""
    unknown = sorted(set(options) - valid)
    if unknown:
        raise ParameterError(f"unknown {solver} setting(s) {unknown}; valid: {sorted(valid)}")


def _clip(v: Array | None, n: int, sign: float) -> Array:
    """``v`` with infinities replaced by ``sign * INF`` (or a constant vector of them when ``v`` is None)."""
    if v is None:
        return np.full(n, sign * INF)
    return np.clip(v, -INF, INF)


def _lower_rows(problem: Problem) -> Array:
    if problem.h_lower is None:
        return np.full(problem.m_in, -INF)
    return np.maximum(problem.h_lower, -INF)
