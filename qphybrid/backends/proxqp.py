"""ProxQP (``proxsuite.proxqp.dense.QP``): ``init`` once, then ``update``, warm started."""

from __future__ import annotations

from typing import Any, cast

import numpy as np

from qphybrid.backends.base import QPSolver, _check_settings, _clip, _lower_rows
from qphybrid.problem import Array, Problem, WarmStart, _Raw

# --------------------------------------------------------------------------- ProxQP (dense, persistent)


class ProxqpSolver(QPSolver):
    """ProxSuite's ``proxqp.dense.QP``: ``init`` once, ``update`` each step, warm start from the last result.

    Defaults ``eps_abs=1e-9``, ``eps_rel=0`` (ProxQP's own default, 1e-3, is too
    loose for a controller), and the duality gap checked to the same tolerance
    (``check_duality_gap``: without it ProxQP stops with duals whose complementarity
    is off by up to 1e-5, which the KKT check then refuses), and at most 1000
    outer iterations (these problems converge in tens; on an infeasible one, for
    which ProxQP reports no infeasibility here, 10000 took 17 s); options are
    ``qp.settings`` attributes.
    """

    def __init__(self, name: str = "proxqp", **options: Any) -> None:
        opts = {
            "eps_abs": 1e-9,
            "eps_rel": 0.0,
            "max_iter": 1000,  # on an infeasible problem 10000 outer iterations run 10^7 inner ones (17 s)
            "check_duality_gap": True,
            "eps_duality_gap_abs": 1e-9,
            "eps_duality_gap_rel": 0.0,
        }
        opts.update(options)
        super().__init__(name, **opts)
        from proxsuite import proxqp

        self._proxqp = proxqp
        probe = proxqp.dense.QP(1, 0, 0).settings
        _check_settings(name, self.options, {k for k in dir(probe) if not k.startswith("_")})
        self._qp: Any = None
        self._key: tuple[int, int, int, bool, bool] | None = None

    def _reset(self) -> None:
        self._qp = None
        self._key = None

    def _solve(self, problem: Problem, warm: WarmStart | None) -> _Raw:
        proxqp = self._proxqp
        n, m_eq, m_in = problem.n, problem.m_eq, problem.m_in
        key = problem.shape_key()
        box = problem.has_bounds
        args: list[Any] = [
            problem.P,
            problem.q,
            problem.A if m_eq else None,
            problem.b if m_eq else None,
            problem.G if m_in else None,
            np.maximum(_lower_rows(problem), -1e20) if m_in else None,
            np.minimum(cast(Array, problem.h), 1e20) if m_in else None,
        ]
        if box:
            args += [np.maximum(_clip(problem.lb, n, -1.0), -1e20), np.minimum(_clip(problem.ub, n, 1.0), 1e20)]
        if key != self._key or self._qp is None:
            qp = proxqp.dense.QP(n, m_eq, m_in, box)
            for k, v in self.options.items():
                setattr(qp.settings, k, v)
            qp.settings.verbose = False
            # No previous result yet: warm-starting "with previous result" before the first solve crashes ProxSuite.
            qp.settings.initial_guess = proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
            qp.init(*args)
            self._qp, self._key = qp, key
        else:
            self._qp.update(*args)
        qp = self._qp
        if warm is not None:
            qp.settings.initial_guess = proxqp.InitialGuess.WARM_START
            qp.solve(warm.x, warm.y, _stack_z(warm, m_in, n if box else 0))
        else:
            qp.solve()
        qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        res = qp.results
        st = res.info.status
        ok = st == proxqp.QPSolverOutput.PROXQP_SOLVED
        z = np.asarray(res.z, dtype=float)
        return _Raw(
            np.array(res.x, dtype=float),
            np.array(res.y, dtype=float) if m_eq else None,
            z[:m_in].copy() if m_in else None,
            z[m_in:].copy() if box else None,
            ok,
            str(st).split(".")[-1],
            int(res.info.iter),
        )


def _stack_z(warm: WarmStart, m_in: int, n_box: int) -> Array | None:
    if warm.z is None and warm.z_box is None:
        return None
    z = np.zeros(m_in + n_box)
    if warm.z is not None:
        z[:m_in] = warm.z
    if n_box and warm.z_box is not None:
        z[m_in:] = warm.z_box
    return z
