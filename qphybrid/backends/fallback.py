"""A solver with a second one behind it: ``get_solver(name, fallback="quadprog")``.

:class:`FallbackSolver` asks its primary solver first; if that raises
:class:`~qphybrid.errors.QPSolveError` (a failure status, or an answer that fails the
feasibility or KKT check), it solves the same problem with the fallback solver.  The result
names the solver that produced it (``result.solver``) and says why in ``result.status``;
:attr:`FallbackSolver.fallbacks` counts the times it happened and :attr:`last_failure` keeps
the primary's last error.  A :class:`~qphybrid.HybridQP` or :class:`~qphybrid.HybridController`
gets one through ``solver_options={"fallback": name}``.
"""

from __future__ import annotations

from dataclasses import replace

from numpy.typing import ArrayLike

from qphybrid.backends.base import QPSolver
from qphybrid.errors import QPSolveError
from qphybrid.problem import Problem, QPResult, WarmStart, _Raw

__all__ = ["FallbackSolver"]


class FallbackSolver(QPSolver):
    """``primary``, then ``fallback`` on the same problem when ``primary`` raises :class:`QPSolveError`."""

    def __init__(self, primary: QPSolver, fallback: QPSolver) -> None:
        super().__init__(primary.name, feasibility_tol=primary.feasibility_tol, optimality_tol=primary.optimality_tol)
        self.primary = primary
        self.fallback = fallback
        self.needs_scaling = primary.needs_scaling or fallback.needs_scaling
        #: how many solves the fallback answered
        self.fallbacks = 0
        #: the primary's last failure (None before any)
        self.last_failure: QPSolveError | None = None

    def __repr__(self) -> str:
        return f"FallbackSolver({self.primary!r}, fallback={self.fallback!r})"

    def solve(self, problem: Problem, warm_start: WarmStart | QPResult | ArrayLike | None = None) -> QPResult:
        """The primary's answer, or the fallback's (its status says after which failure)."""
        try:
            return self.primary.solve(problem, warm_start)
        except QPSolveError as exc:
            self.last_failure = exc
            first = exc
        try:
            res = self.fallback.solve(problem)
        except QPSolveError as exc:
            raise QPSolveError(
                f"{first}; fallback {self.fallback.name!r} failed too: {exc}",
                problem=exc.problem,
                solver=self.fallback.name,
                status=exc.status,
                x=exc.x,
                violation=exc.violation,
            ) from exc
        self.fallbacks += 1
        return replace(res, status=f"{res.status} (fallback after {self.primary.name}: {first.status})")

    def _solve(self, problem: Problem, warm: WarmStart | None) -> _Raw:  # pragma: no cover - solve() is overridden
        raise NotImplementedError("FallbackSolver.solve calls its two solvers directly")
