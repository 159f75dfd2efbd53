r"""A column scaling of the per-step QP's variables, applied just before the solve and undone just after.

The variables of :class:`~qphybrid.qp.HybridQP` mix units (joint accelerations, newtons, newton
metres, slacks) and its objective mixes weights from ``1e-4 / tau_max^2`` to ``1e3``, so the
diagonal of ``P`` spans many orders of magnitude.  Active-set solvers (DAQP, quadprog) do not
mind; interior-point and first-order solvers (Clarabel, PIQP, OSQP) stall on such problems.
:class:`ColumnScaling` writes the problem in ``z = D z~`` with ``D = diag(1 / sqrt(P_jj))``
(Jacobi; 1 for a column without curvature), clipped to ``[1e-6, 1e6]``:

- ``P~ = D P D``, ``q~ = D q``, the rows ``G D``, ``A D`` (their bounds and duals unchanged),
  bounds ``lb / d``, ``ub / d``; the answer is ``z = D z~``;
- ``D`` is computed at the first solve of a layout and then kept, so that a ``P`` that does
  not change between steps stays unchanged for the solver (DAQP keeps its factorization).

The scaled problem is a second preallocated problem, refilled each step with a few vector
products; the solver's result is mapped back before anything reads it.
"""

from __future__ import annotations

from typing import cast

import numpy as np
from numpy.typing import NDArray

from qphybrid.problem import Problem, QPResult

Array = NDArray[np.float64]

__all__ = ["ColumnScaling", "jacobi_scales"]

#: The scales are clipped to ``[1 / LIMIT, LIMIT]``.
LIMIT = 1e6


def jacobi_scales(P: Array) -> Array:
    """``1 / sqrt(P_jj)`` where ``P_jj > 0`` (else 1), clipped to ``[1 / LIMIT, LIMIT]``."""
    diag = np.diag(P)
    d = np.ones(diag.shape[0])
    pos = diag > 0.0
    d[pos] = 1.0 / np.sqrt(diag[pos])
    return np.clip(d, 1.0 / LIMIT, LIMIT)


class ColumnScaling:
    """The column scaling of one layout's problem (module docstring): :meth:`apply`, then :meth:`undo`.

    The scaled problem is a preallocated copy (:attr:`scaled`), refilled by :meth:`apply`: the
    layout's own problem, whose constant rows are written once, is left as it is.
    """

    def __init__(self, problem: Problem) -> None:
        st = problem._stacked
        if st is None:
            raise ValueError("ColumnScaling needs a Problem.stacked problem (the per-step QP's layout)")
        nb = st[3]
        #: the problem the solver sees (its arrays are refilled by :meth:`apply`)
        self.scaled = Problem.stacked(problem.n, problem.m_eq, problem.m_in, bounds=nb > 0)
        #: the scales ``d`` (None until the first :meth:`apply`)
        self.d: Array | None = None
        self._dd: Array | None = None
        self._inv = np.ones(nb)

    def apply(self, problem: Problem) -> Problem:
        """:attr:`scaled`, refilled from ``problem``; the first call fixes ``D``."""
        if self.d is None:
            self.d = jacobi_scales(problem.P)
            self._dd = np.outer(self.d, self.d)
            nb = self._inv.size
            self._inv = 1.0 / self.d if nb else self._inv
        d, dd = self.d, cast(Array, self._dd)
        out = self.scaled
        np.multiply(problem.P, dd, out=out.P)
        np.multiply(problem.q, d, out=out.q)
        C, U, L, nb = problem._stacked  # type: ignore[misc]
        Cs, Us, Ls, _ = out._stacked  # type: ignore[misc]
        np.multiply(C, d, out=Cs)
        np.copyto(Us, U)
        np.copyto(Ls, L)
        if nb:
            Us[:nb] *= self._inv
            Ls[:nb] *= self._inv
        return out

    def undo(self, res: QPResult) -> QPResult:
        """``res`` in the original variables: ``x = D x~`` (and bound duals ``z_box / d``); row duals are unchanged."""
        if self.d is None:
            raise RuntimeError("ColumnScaling.undo before apply")
        out = object.__new__(QPResult)
        out.__dict__.update(res.__dict__)
        out.__dict__["x"] = res.x * self.d
        if res.z_box is not None:
            out.__dict__["z_box"] = res.z_box * self._inv
        return out
