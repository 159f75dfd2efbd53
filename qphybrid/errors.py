"""Typed errors of the QP layer (``docs/qp.md``).

Both subclass :class:`formulations.errors.QPHybridError`, the root of every
error qphybrid raises on purpose, so ``except QPHybridError`` catches them too.

- :class:`SolverNotFound`: an unknown or uninstalled solver name.  It is also an
  :class:`~formulations.errors.UnknownNameError` (hence a ``KeyError``/``LookupError``),
  and its message lists what is installed and how to install the rest.
- :class:`QPSolveError`: whatever a backend did wrong (raised, returned None,
  reported a failure status, or returned a point that violates the constraints
  beyond tolerance).  It keeps the :class:`~qphybrid.solvers.Problem` for
  debugging, with the backend's status, so a failed control step never returns
  garbage torques silently.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

from formulations.errors import QPHybridError, UnknownNameError

if TYPE_CHECKING:
    from qphybrid.solvers import Problem


class SolverNotFound(UnknownNameError):  # noqa: N818  (the name is the API's)
    """A solver name that is unknown, or known but not installed here.

    ``installed`` lists the names :func:`qphybrid.solvers.available_solvers`
    returns; ``hint`` says how to get the one asked for (for example
    ``pip install "qpsolvers[cvxopt]"``).  ``choices`` (from
    :class:`~formulations.errors.UnknownNameError`) equals ``installed``.
    """

    def __init__(self, name: object, installed: Iterable[str], hint: str) -> None:
        self.installed = tuple(installed)
        self.hint = hint
        super().__init__("solver", name, self.installed)
        shown = ", ".join(repr(c) for c in self.installed) or "(none)"
        self.args = (f"solver {name!r} is not available. Installed solvers: {shown}. {hint}",)


class QPSolveError(QPHybridError, RuntimeError):
    """A QP backend failed; ``problem`` is the QP it was given.

    Attributes:
        problem: the :class:`~qphybrid.solvers.Problem` (a copy, safe to keep).
        solver: the solver's registry name, e.g. ``"daqp"`` or ``"casadi:osqp"``.
        status: the backend's own status (a string), e.g. ``"exitflag -1"``,
            ``"PROXQP_PRIMAL_INFEASIBLE"``, ``"exception: ..."``, or
            ``"constraint violation 3.2e-03 > 1.0e-06"``.
        x: the point the backend returned, if any (None when it returned none).
        violation: the largest constraint violation of ``x``, if computed.
    """

    def __init__(
        self,
        message: str,
        *,
        problem: Problem,
        solver: str,
        status: str,
        x: Any = None,
        violation: float | None = None,
    ) -> None:
        super().__init__(message)
        self.problem = problem
        self.solver = solver
        self.status = status
        self.x = x
        self.violation = violation


__all__ = ["QPSolveError", "SolverNotFound"]
