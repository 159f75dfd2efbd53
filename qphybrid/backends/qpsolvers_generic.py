"""Any other qpsolvers backend (``"quadprog"``, ``"clarabel"``, ...) through ``qpsolvers.solve_problem``."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qphybrid.backends.base import QPSolver, silenced
from qphybrid.problem import INF, Problem, WarmStart, _Raw

#: Settings that make a backend solve the per-step QPs: Clarabel without its own Ruiz equilibration (the QP
#: layer scales its problems before they reach a solver, :mod:`qphybrid.scaling` and
#: :mod:`qphybrid.reduction`; equilibrating them again stalls Clarabel at "InsufficientProgress" on the
#: torque metric's closed-loop QPs, which it solves to 1e-10 without), and to gaps and residuals of 1e-10
#: rather than its 1e-8: an optimum inside every limit (a load split no limit binds) then comes back to
#: 1e-9 of the closed form instead of 5e-7 (tests/test_distribution.py).
_DEFAULTS: dict[str, dict[str, Any]] = {
    "clarabel": {"equilibrate_enable": False, "tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10}
}

#: Statuses of a backend whose point the KKT check may still accept (the backend stopped just short of its
#: own tolerances): Clarabel's "AlmostSolved".
_NEARLY_OPTIMAL: dict[str, tuple[str, ...]] = {"clarabel": ("SolverStatus.AlmostSolved", "AlmostSolved")}

# --------------------------------------------------------------------------- any qpsolvers backend


class QpsolversSolver(QPSolver):
    """Any other qpsolvers backend through ``qpsolvers.solve_problem`` (e.g. ``"quadprog"``, ``"clarabel"``).

    Two-sided rows are passed as ``[G; -G]``.  No persistent workspace (those
    backends' Python APIs have none); warm start through ``initvals`` where
    qpsolvers supports it.  A point the backend reports as nearly optimal
    (Clarabel's ``AlmostSolved``) goes to the KKT check instead of being refused.
    """

    def __init__(self, name: str, **options: Any) -> None:
        super().__init__(name, **{**_DEFAULTS.get(name, {}), **options})
        import qpsolvers

        self._qpsolvers = qpsolvers

    def _solve(self, problem: Problem, warm: WarmStart | None) -> _Raw:
        qps = self._qpsolvers
        G, h = problem.G, problem.h
        lower_rows: NDArray[np.intp] = np.zeros(0, dtype=np.intp)
        if G is not None and h is not None:
            finite_up = np.isfinite(h)
            G_parts, h_parts = [G[finite_up]], [h[finite_up]]
            if problem.h_lower is not None:
                lower_rows = np.flatnonzero(np.isfinite(problem.h_lower))
                G_parts.append(-G[lower_rows])
                h_parts.append(-problem.h_lower[lower_rows])
            G, h = np.vstack(G_parts), np.concatenate(h_parts)
            up_rows = np.flatnonzero(finite_up)
        else:
            up_rows = np.zeros(0, dtype=np.intp)
        if G is not None and G.shape[0] == 0:
            G = h = None
        lb = None if problem.lb is None else np.maximum(problem.lb, -INF)
        ub = None if problem.ub is None else np.minimum(problem.ub, INF)
        qp = qps.Problem(problem.P, problem.q, G, h, problem.A, problem.b, lb, ub)
        with silenced(), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # qpsolvers' dense-to-sparse conversion notes
            sol = qps.solve_problem(qp, solver=self.name, initvals=None if warm is None else warm.x, **self.options)
        extra = "" if sol is None else str(getattr(sol, "extras", {}).get("status", ""))
        # a point the backend calls nearly optimal is handed to the KKT check, which decides
        usable = sol is not None and sol.x is not None and (sol.found or extra in _NEARLY_OPTIMAL.get(self.name, ()))
        if not usable:
            status = "not found" if sol is None else f"found={sol.found}" + (f" ({extra})" if extra else "")
            return _Raw(None, None, None, None, False, status, None)
        z = None
        if problem.m_in and sol.z is not None:  # no duals: the KKT check estimates them
            z = np.zeros(problem.m_in)
            zz = np.asarray(sol.z, dtype=float)
            if zz.size:
                z[up_rows] += zz[: up_rows.size]
                z[lower_rows] -= zz[up_rows.size :]
        y = None if (sol.y is None or not problem.m_eq) else np.asarray(sol.y, dtype=float)
        zb = None if (sol.z_box is None or not problem.has_bounds) else np.asarray(sol.z_box, dtype=float)
        return _Raw(np.asarray(sol.x, dtype=float), y, z, zb, True, "found" if sol.found else extra, None)
