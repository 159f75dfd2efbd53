"""DAQP through its own ``daqp.Model``, set up once and updated in place: the fast path."""

from __future__ import annotations

from typing import Any, cast

import numpy as np

from qphybrid._checks import new_tuple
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


_MAX_SLOTS = 8


class _Slot:
    """One DAQP workspace: its problem (stacked problems are refilled in place), model, last Hessian, senses.

    For a stacked problem also its buffers ``(C, U, L)``, the equality rows of ``U`` and ``L``
    (``L``'s are synchronized with ``b`` before each solve) and the slices of DAQP's duals
    ``(y, z, z_box)`` (None: no such rows).
    """

    __slots__ = ("P", "P_shape", "buffers", "cuts", "eq", "model", "problem", "sense")

    def __init__(self, problem: Problem | None, model: Any, P: bytes, sense: np.ndarray, shape: Any) -> None:
        self.problem, self.model, self.P, self.sense, self.P_shape = problem, model, P, sense, shape
        self.buffers: tuple[Array, Array, Array] | None = None
        self.eq: tuple[Array, Array] | None = None
        self.cuts: tuple[slice | None, slice | None, slice | None] = (None, None, None)
        if problem is not None and problem._stacked is not None:
            C, U, L, ms = problem._stacked
            m_in = shape[2]
            self.buffers = (C, U, L)
            self.eq = (L[ms + m_in :], U[ms + m_in :])
            self.cuts = _cuts(shape)

    def update(self, problem: Problem, A: Array, bu: Array, bl: Array) -> int:
        """DAQP's update to ``problem`` over the buffers ``A, bu, bl``; its exit flag.

        An unchanged Hessian (compared bitwise: cheaper than ``np.array_equal``, and as exact) is
        left out, so that DAQP keeps its factorization: the per-step cost then drops by a third.
        """
        P_now = problem.P.tobytes()
        if P_now == self.P:
            return int(self.model.update(f=problem.q, A=A, bupper=bu, blower=bl))
        self.P = P_now
        return int(self.model.update(H=problem.P, f=problem.q, A=A, bupper=bu, blower=bl))


def _cuts(key: Any) -> tuple[slice | None, slice | None, slice | None]:
    """The slices of DAQP's duals ``(y, z, z_box)`` for a problem of shape ``key`` (None: no such rows)."""
    m_eq, m_in = key[1], key[2]
    ms = key[0] if key[3] else 0
    return (
        slice(ms + m_in, None) if m_eq else None,
        slice(ms, ms + m_in) if m_in else None,
        slice(0, ms) if ms else None,
    )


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

    needs_scaling = False  # an active-set method: the KKT check passes on the unscaled problems (tested)

    def __init__(self, name: str = "daqp", **options: Any) -> None:
        super().__init__(name, **options)
        import daqp

        self._daqp = daqp
        valid = set(daqp.Model().settings)
        _check_settings(name, self.options, valid)
        self._settings = dict(self.options)
        self._model: Any = None
        self._key: tuple[int, int, int, bool, bool] | None = None
        # one DAQP workspace per preallocated problem (a controller alternates its hard and soft layouts)
        self._slots: dict[Any, _Slot] = {}
        self._last: Any = None

    def _reset(self) -> None:
        """Forget the workspace of the last problem (after a failure it is set up afresh)."""
        self._slots.pop(self._last, None)
        self._model = None
        self._key = None

    def _buffers(self, problem: Problem) -> None:
        n, m_eq, m_in = problem.n, problem.m_eq, problem.m_in
        ms = n if problem.has_bounds else 0
        self._ms = ms
        self._Ac = np.zeros((m_in + m_eq, n))
        self._bu = np.zeros(ms + m_in + m_eq)
        self._bl = np.zeros(ms + m_in + m_eq)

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
        slot = self._slots.get(id(problem)) if warm is None else None
        if slot is not None and slot.problem is problem:  # the controller's path: this stacked problem's workspace
            lo_eq, b = slot.eq  # type: ignore[misc]
            np.copyto(lo_eq, b)  # the equality rows' lower sides are b
            self._last = id(problem)
            model = slot.model
            Ac, bu, bl = slot.buffers  # type: ignore[misc]
            flag = slot.update(problem, Ac, bu, bl)
            if flag < 0:
                return self._failed("update", flag)
            self._model, self._key = model, slot.P_shape
            x, fval, exitflag, info = model.solve()
            return self._answer(x, fval, exitflag, info, slot.cuts, problem._stacked)
        key = problem.shape_key()
        st = problem._stacked
        m_in = key[2]
        if st is not None:  # zero-copy: the problem's arrays are views into DAQP-ordered buffers
            Ac, bu, bl, ms = st
            bl[ms + m_in :] = bu[ms + m_in :]
            slot_key: Any = id(problem)
        else:  # one workspace over our own buffers, rebuilt when the shape changes
            plain = self._slots.get("plain")
            if plain is None or plain.P_shape != key:
                self._slots.pop("plain", None)
                self._buffers(problem)
            self._fill(problem)
            Ac, bu, bl, ms = self._Ac, self._bu, self._bl, self._ms
            slot_key = "plain"
        self._last = slot_key
        slot = self._slots.get(slot_key)
        if slot is not None and slot.problem is not problem and st is not None:
            slot = None  # another problem at a reused id
        if slot is None or warm is not None:
            sense = np.zeros(bu.shape[0], dtype=np.intc)
            sense[ms + m_in :] = 5
            model = self._daqp.Model()
            if self._settings:
                model.settings = self._settings
            kwargs: dict[str, Any] = {}
            if warm is not None:
                kwargs["primal_start"] = warm.x
            flag, _ = model.setup(problem.P, problem.q, Ac, bu, bl, sense, **kwargs)
            if flag < 0:
                return self._failed("setup", flag)
            if len(self._slots) >= _MAX_SLOTS:
                self._slots.pop(next(iter(self._slots)))
            slot = _Slot(problem if st is not None else None, model, problem.P.tobytes(), sense, key)
            self._slots[slot_key] = slot
        else:
            flag = slot.update(problem, Ac, bu, bl)
            if flag < 0:
                return self._failed("update", flag)
        self._model, self._key = slot.model, key
        x, fval, exitflag, info = self._model.solve()
        return self._answer(x, fval, exitflag, info, _cuts(key), st)

    def _failed(self, stage: str, flag: int) -> _Raw:
        """A setup or update that DAQP refused: the workspace dropped, the failure as a ``_Raw``."""
        self._reset()
        return _Raw(None, None, None, None, False, f"{stage} exitflag {flag}", None)

    @staticmethod
    def _answer(
        x: Any, fval: Any, exitflag: Any, info: Any, cuts: tuple[slice | None, slice | None, slice | None], st: Any
    ) -> _Raw:
        """DAQP's answer as a ``_Raw`` (``cuts``: :func:`_cuts` of the problem; ``st``: its stacked buffers, if any)."""
        if exitflag < 1:
            status = f"exitflag {exitflag} ({_DAQP_STATUS.get(int(exitflag), 'unknown')})"
            return _Raw(None, None, None, None, False, status, int(info.get("iterations", -1)))
        lam = info["lam"]
        sy, sz, sb = cuts
        return new_tuple(
            _Raw,
            (
                x,
                None if sy is None else lam[sy],
                None if sz is None else lam[sz],
                None if sb is None else lam[sb],
                True,
                "optimal" if exitflag == 1 else f"exitflag {exitflag} ({_DAQP_STATUS.get(int(exitflag), 'unknown')})",
                int(info["iterations"]),
                float(fval),
                lam if st is not None else None,
            ),
        )
