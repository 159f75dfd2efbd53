"""DAQP through its own ``daqp.Model``, set up once and updated in place: the fast path."""

from __future__ import annotations

from typing import Any, cast

import numpy as np

from qphybrid.backends.base import QPSolver, _check_settings, _clip, _lower_rows
from qphybrid.problem import INF, Array, Problem, WarmStart, _Raw

# --------------------------------------------------------------------------- DAQP (raw, persistent)


_DAQP_STATUS = {
    1: "optimal",
    2: "soft optimal",
    -1: "infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration limit",
    -5: "nonconvex problem",
    -6: "initial working set overdetermined",
}


class DaqpSolver(QPSolver):
    """DAQP through its own ``daqp.Model`` (set up once, then updated): the fast path.

    Layout: simple bounds on all ``n`` variables first (when the problem has
    any), then the ``G`` rows (two-sided), then the ``A`` rows with DAQP's
    equality sense (5).  A problem made by :meth:`Problem.stacked` already has
    that layout and is passed without copies.  Each update keeps DAQP's last
    active set (its warm start), and leaves the Hessian out when ``P`` equals
    the previous one, so that DAQP keeps its factorization.  Options are DAQP
    settings (``primal_tol``, ``dual_tol``, ``iter_limit``, ``eps_prox``, ...).
    """

    def __init__(self, name: str = "daqp", **options: Any) -> None:
        super().__init__(name, **options)
        import daqp

        self._daqp = daqp
        valid = set(daqp.Model().settings)
        _check_settings(name, self.options, valid)
        self._settings = dict(self.options)
        self._model: Any = None
        self._key: tuple[int, int, int, bool, bool] | None = None

    def _reset(self) -> None:
        self._model = None
        self._key = None

    def _buffers(self, problem: Problem) -> None:
        n, m_eq, m_in = problem.n, problem.m_eq, problem.m_in
        ms = n if problem.has_bounds else 0
        self._ms = ms
        self._Ac = np.zeros((m_in + m_eq, n))
        self._bu = np.zeros(ms + m_in + m_eq)
        self._bl = np.zeros(ms + m_in + m_eq)
        self._sense = np.zeros(ms + m_in + m_eq, dtype=np.intc)
        self._sense[ms + m_in :] = 5

    def _fill(self, problem: Problem) -> None:
        ms, m_in, n = self._ms, problem.m_in, problem.n
        if m_in:
            self._Ac[:m_in] = problem.G
            self._bu[ms : ms + m_in] = np.minimum(cast(Array, problem.h), INF)
            self._bl[ms : ms + m_in] = _lower_rows(problem)
        if problem.m_eq:
            self._Ac[m_in:] = problem.A
            self._bu[ms + m_in :] = problem.b
            self._bl[ms + m_in :] = problem.b
        if ms:
            self._bu[:ms] = _clip(problem.ub, n, 1.0)
            self._bl[:ms] = _clip(problem.lb, n, -1.0)

    def _solve(self, problem: Problem, warm: WarmStart | None) -> _Raw:
        key = problem.shape_key()
        st = problem._stacked
        m_in = problem.m_in
        if st is not None:  # zero-copy: the problem's arrays are views into DAQP-ordered buffers
            Ac, bu, bl, ms = st
            bl[ms + m_in :] = bu[ms + m_in :]
            if key != self._key:
                self._sense = np.zeros(bu.shape[0], dtype=np.intc)
                self._sense[ms + m_in :] = 5
                self._ms = ms
        else:
            if key != self._key:
                self._buffers(problem)
            self._fill(problem)
            Ac, bu, bl, ms = self._Ac, self._bu, self._bl, self._ms
        if key != self._key or self._model is None or warm is not None:
            model = self._daqp.Model()
            if self._settings:
                model.settings = self._settings
            kwargs: dict[str, Any] = {}
            if warm is not None:
                kwargs["primal_start"] = warm.x
            flag, _ = model.setup(problem.P, problem.q, Ac, bu, bl, self._sense, **kwargs)
            if flag < 0:
                self._reset()
                return _Raw(None, None, None, None, False, f"setup exitflag {flag}", None)
            self._model, self._key = model, key
            self._P_prev = problem.P.tobytes()
        else:
            # an unchanged Hessian keeps DAQP's factorization: the per-step cost then drops by a third
            P_now = problem.P.tobytes()  # bitwise: cheaper than np.array_equal, and as exact
            if P_now == self._P_prev:
                flag = self._model.update(f=problem.q, A=Ac, bupper=bu, blower=bl)
            else:
                flag = self._model.update(H=problem.P, f=problem.q, A=Ac, bupper=bu, blower=bl)
                self._P_prev = P_now
            if flag < 0:
                self._reset()
                return _Raw(None, None, None, None, False, f"update exitflag {flag}", None)
        x, fval, exitflag, info = self._model.solve()
        if exitflag < 1:
            status = f"exitflag {exitflag} ({_DAQP_STATUS.get(int(exitflag), 'unknown')})"
            return _Raw(None, None, None, None, False, status, int(info.get("iterations", -1)))
        lam = info["lam"]
        return _Raw(
            x,
            lam[ms + m_in :] if problem.m_eq else None,
            lam[ms : ms + m_in] if m_in else None,
            lam[:ms] if ms else None,
            True,
            "optimal" if exitflag == 1 else f"exitflag {exitflag} ({_DAQP_STATUS.get(int(exitflag), 'unknown')})",
            int(info["iterations"]),
            float(fval),
            lam if st is not None else None,
        )
