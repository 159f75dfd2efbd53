"""OSQP: one ``osqp.OSQP`` set up with a dense sparsity pattern, then updated in place."""

from __future__ import annotations

from typing import Any, cast

import numpy as np

from qphybrid.backends.base import QPSolver, _clip, _lower_rows, silenced
from qphybrid.problem import INF, Array, Problem, WarmStart, _Raw

# --------------------------------------------------------------------------- OSQP (persistent, dense pattern)


class OsqpSolver(QPSolver):
    """OSQP set up once with a dense sparsity pattern, then ``update(Px=, Ax=, q=, l=, u=)``.

    Constraint rows ``[A; G; I]`` with ``l = [b; h_lower; lb]``, ``u = [b; h; ub]``.
    Defaults ``eps_abs = eps_rel = 1e-9``, ``polishing=True`` (OSQP's defaults, 1e-3,
    are far too loose for a controller); options are OSQP settings.
    """

    def __init__(self, name: str = "osqp", **options: Any) -> None:
        opts = {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True, "max_iter": 200000, "verbose": False}
        opts.update(options)
        super().__init__(name, **opts)
        import osqp

        self._osqp = osqp
        self._solver: Any = None
        self._key: tuple[int, int, int, bool, bool] | None = None

    def _reset(self) -> None:
        self._solver = None
        self._key = None

    def _solve(self, problem: Problem, warm: WarmStart | None) -> _Raw:
        import scipy.sparse as sp

        n, m_eq, m_in = problem.n, problem.m_eq, problem.m_in
        nb = n if problem.has_bounds else 0
        m = m_eq + m_in + nb
        C = np.zeros((m, n))
        lo = np.empty(m)
        hi = np.empty(m)
        if m_eq:
            C[:m_eq] = problem.A
            lo[:m_eq] = problem.b
            hi[:m_eq] = problem.b
        if m_in:
            C[m_eq : m_eq + m_in] = problem.G
            lo[m_eq : m_eq + m_in] = _lower_rows(problem)
            hi[m_eq : m_eq + m_in] = np.minimum(cast(Array, problem.h), INF)
        if nb:
            C[m_eq + m_in :] = np.eye(n)
            lo[m_eq + m_in :] = _clip(problem.lb, n, -1.0)
            hi[m_eq + m_in :] = _clip(problem.ub, n, 1.0)
        key = problem.shape_key()
        if key != self._key or self._solver is None:
            rows, cols = np.triu_indices(n)
            order = np.lexsort((rows, cols))  # column-major order of the upper triangle
            self._p_rows, self._p_cols = rows[order], cols[order]
            indptr = np.concatenate([[0], np.cumsum(np.arange(1, n + 1))])
            P = sp.csc_matrix((problem.P[self._p_rows, self._p_cols], self._p_rows, indptr), shape=(n, n))
            a_indptr = np.arange(0, m * n + 1, m)
            a_rows = np.tile(np.arange(m), n)
            Amat = sp.csc_matrix((C.ravel(order="F"), a_rows, a_indptr), shape=(m, n))
            solver = self._osqp.OSQP()
            solver.setup(P, problem.q, Amat, lo, hi, **self.options)
            self._solver, self._key = solver, key
        else:
            self._solver.update(
                Px=problem.P[self._p_rows, self._p_cols], Ax=C.ravel(order="F"), q=problem.q, l=lo, u=hi
            )
        if warm is not None:
            y0 = None
            if warm.y is not None or warm.z is not None or warm.z_box is not None:
                y0 = np.zeros(m)
                if warm.y is not None and m_eq:
                    y0[:m_eq] = warm.y
                if warm.z is not None and m_in:
                    y0[m_eq : m_eq + m_in] = warm.z
                if warm.z_box is not None and nb:
                    y0[m_eq + m_in :] = warm.z_box
            self._solver.warm_start(x=warm.x, y=y0)
        with silenced():  # OSQP's polisher prints a note whatever its verbose setting
            res = self._solver.solve(raise_error=False)
        ok = res.info.status_val == self._osqp.SolverStatus.OSQP_SOLVED
        x = None if res.x is None else np.array(res.x, dtype=float)
        y = None if res.y is None else np.array(res.y, dtype=float)
        return _Raw(
            x,
            y[:m_eq].copy() if (y is not None and m_eq) else None,
            y[m_eq : m_eq + m_in].copy() if (y is not None and m_in) else None,
            y[m_eq + m_in :].copy() if (y is not None and nb) else None,
            ok,
            str(res.info.status),
            int(res.info.iter),
        )
