"""PIQP (``piqp.DenseSolver``): ``setup`` once, then ``update``."""

from __future__ import annotations

from typing import Any

import numpy as np

from qphybrid.backends.base import QPSolver, _check_settings, _lower_rows
from qphybrid.problem import Problem, WarmStart, _Raw

# --------------------------------------------------------------------------- PIQP (dense, persistent)


class PiqpSolver(QPSolver):
    """PIQP's ``DenseSolver``: ``setup`` once, ``update`` each step.  Defaults ``eps_abs=1e-11``, ``eps_rel=1e-12``.

    Tighter than PIQP's own: an optimum inside every limit (a load split no limit binds) comes back
    to 1e-9 of the closed form rather than 4e-8 (tests/test_distribution.py).
    """

    def __init__(self, name: str = "piqp", **options: Any) -> None:
        opts = {"eps_abs": 1e-11, "eps_rel": 1e-12}
        opts.update(options)
        super().__init__(name, **opts)
        import piqp

        self._piqp = piqp
        probe = piqp.DenseSolver().settings
        _check_settings(name, self.options, {k for k in dir(probe) if not k.startswith("_")})
        self._solver: Any = None
        self._key: tuple[int, int, int, bool, bool] | None = None

    def _reset(self) -> None:
        self._solver = None
        self._key = None

    def _solve(self, problem: Problem, warm: WarmStart | None) -> _Raw:
        n, m_eq, m_in = problem.n, problem.m_eq, problem.m_in
        F = np.asfortranarray
        args = dict(
            P=F(problem.P),
            c=problem.q,
            A=F(problem.A) if m_eq else np.zeros((0, n), order="F"),
            b=problem.b if m_eq else np.zeros(0),
            G=F(problem.G) if m_in else np.zeros((0, n), order="F"),
            h_l=np.maximum(_lower_rows(problem), -np.inf) if m_in else np.zeros(0),
            h_u=problem.h if m_in else np.zeros(0),
            x_l=problem.lb,
            x_u=problem.ub,
        )
        if m_in and problem.h_lower is None:
            args["h_l"] = np.full(m_in, -np.inf)
        key = problem.shape_key()
        if key != self._key or self._solver is None:
            solver = self._piqp.DenseSolver()
            solver.settings.verbose = False
            for k, v in self.options.items():
                setattr(solver.settings, k, v)
            solver.setup(**args)
            self._solver, self._key = solver, key
        else:
            self._solver.update(**args)
        status = self._solver.solve()
        res = self._solver.result
        ok = status == self._piqp.PIQP_SOLVED
        return _Raw(
            np.array(res.x, dtype=float),
            np.array(res.y, dtype=float) if m_eq else None,
            (np.asarray(res.z_u) - np.asarray(res.z_l)).astype(float) if m_in else None,
            (np.asarray(res.z_bu) - np.asarray(res.z_bl)).astype(float) if problem.has_bounds else None,
            ok,
            str(status).split(".")[-1],
            int(res.info.iter),
        )
