r"""The KKT check every solve passes (``docs/qp.md``, "Optimality"): is the backend's point the optimum?

For the problem of :class:`~qphybrid.problem.Problem` and the duals of its dual convention
(``P x + q + A^T y + G^T z + z_box = 0``; ``z_i > 0`` when the upper side of row ``i`` is
active, ``z_i < 0`` when its lower side is), a point ``x`` is optimal if and only if

- **stationarity**: ``P x + q + A^T y + G^T z + z_box = 0``;
- **primal feasibility**: every row within its bounds (:meth:`Problem.violation`);
- **dual feasibility**: a row's dual pushes only against a side that exists (``z_i <= 0``
  where ``h_i = +inf``, ``z_i >= 0`` where ``h_lower_i = -inf``);
- **complementarity**: a row's dual is zero unless the side it pushes against is active.

:func:`kkt_residuals` measures the three dual conditions, each relative to the size of the
terms it compares, so that no scaling of the objective, the variables or the rows changes
them; complementarity is measured as the duality gap against the objective's size, so a
point that passes is within about that relative distance of the optimal cost.  A few
vectorized products on the arrays already there.  A backend that returns no duals gets least-squares
duals of the rows active at ``x`` (:func:`estimate_duals`); a point that is not optimal then
shows as a stationarity residual.
"""

from __future__ import annotations

import math
from typing import NamedTuple, cast

import numpy as np

from formulations.jit import kernel
from qphybrid._checks import new_tuple
from qphybrid.problem import _MAX, INF, Array, Problem

#: A row within this of its side, relative to ``1 + max |row value|`` (as :meth:`Problem.violation`), is on it:
#: its gap is round-off, whatever its dual.
ON_SIDE = 1e-10

__all__ = ["KKT", "estimate_duals", "kkt_residuals", "stacked_check"]


class KKT(NamedTuple):
    """The relative residuals of the dual conditions of one point (0 at an exact optimum)."""

    stationarity: float
    dual_feasibility: float
    complementarity: float

    def worst(self) -> tuple[str, float]:
        """The name and value of the largest residual."""
        k = int(np.argmax(self))
        return self._fields[k].replace("_", " "), float(self[k])


def _rows(problem: Problem) -> tuple[Array, Array, Array, int]:
    """``(C, lo, hi, nb)``: every row ``lo <= C x <= hi`` in the order ``[G; A]``, ``nb`` bound rows before them.

    A :meth:`Problem.stacked` problem hands out its own buffers (no copy); others are stacked here.
    """
    if problem._stacked is not None:
        C, U, L, nb = problem._stacked
        k = nb + problem.m_in
        L[k:] = U[k:]
        return C, L[nb:], U[nb:], nb
    n = problem.n
    parts: list[Array] = []
    lo: list[Array] = []
    hi: list[Array] = []
    if problem.m_in:
        parts.append(cast(Array, problem.G))
        lo.append(np.full(problem.m_in, -np.inf) if problem.h_lower is None else problem.h_lower)
        hi.append(cast(Array, problem.h))
    if problem.m_eq:
        parts.append(cast(Array, problem.A))
        lo.append(cast(Array, problem.b))
        hi.append(cast(Array, problem.b))
    C = np.vstack(parts) if parts else np.zeros((0, n))
    return C, np.concatenate(lo) if lo else np.zeros(0), np.concatenate(hi) if hi else np.zeros(0), 0


def _bounds(problem: Problem) -> tuple[Array, Array]:
    n = problem.n
    if problem._stacked is not None:
        _, U, L, nb = problem._stacked
        return L[:nb], U[:nb]
    lb = np.full(n, -np.inf) if problem.lb is None else problem.lb
    ub = np.full(n, np.inf) if problem.ub is None else problem.ub
    return lb, ub


def _stack_duals(problem: Problem, y: Array | None, z: Array | None) -> Array:
    """The row duals in the order of :func:`_rows` (``[z; y]``)."""
    if not problem.m_eq:
        return z if z is not None else np.zeros(0)
    if not problem.m_in:
        return y if y is not None else np.zeros(0)
    return np.concatenate((z, y))  # type: ignore[arg-type]


def estimate_duals(problem: Problem, x: Array, active_tol: float = 1e-7) -> tuple[Array, Array]:
    """Least-squares duals ``(d_rows, d_box)`` of the rows active at ``x`` (for backends that return none).

    A row counts as active when ``x`` is within ``active_tol * (1 + |row value|)`` of one of
    its sides; equality rows always are.  The duals minimize the stationarity residual over
    those rows; the others get 0.  Their signs are whatever stationarity asks for, so a
    point that is not optimal fails the dual-feasibility or stationarity check.
    """
    C, lo, hi, nb = _rows(problem)
    lb, ub = _bounds(problem)
    r = C @ x
    tol_r = active_tol * (1.0 + np.abs(r))
    act = (np.abs(hi - r) <= tol_r) | (np.abs(r - lo) <= tol_r)
    tol_x = active_tol * (1.0 + np.abs(x))
    act_b = (np.abs(ub - x) <= tol_x) | (np.abs(x - lb) <= tol_x) if nb or problem.has_bounds else np.zeros(0, bool)
    grad = problem.P @ x + problem.q
    cols = [C[act].T]
    n = problem.n
    if act_b.size:
        cols.append(np.eye(n)[:, act_b])
    B = np.hstack(cols)
    d = np.zeros(C.shape[0])
    d_box = np.zeros(n if act_b.size else 0)
    if B.shape[1]:
        sol = np.linalg.lstsq(B, -grad, rcond=None)[0]
        k = int(act.sum())
        d[act] = sol[:k]
        if act_b.size:
            d_box[act_b] = sol[k:]
    return d, d_box


def kkt_residuals(
    problem: Problem, x: Array, y: Array | None, z: Array | None, z_box: Array | None, scale: float = 0.0
) -> tuple[KKT, bool]:
    """The relative KKT residuals of ``x`` with the duals ``(y, z, z_box)``; the flag says whether they were estimated.

    Missing duals (None where the problem has such rows) are replaced by :func:`estimate_duals`.
    Each residual is relative, and none changes when the objective, a variable or a row is
    multiplied by a constant:

    - stationarity: ``max |P x + q + C^T d|`` over ``max(|P x|, |q|, |C^T d|)``, the largest of
      the terms that must cancel, or the gradient of a change that matters, ``sqrt(S |P|)`` with
      ``S`` the objective scale below, if larger (at an optimum ``x = 0`` with ``q = 0`` every term
      is round-off, and their ratio says nothing);
    - dual feasibility: the largest wrong-sign dual over the largest dual;
    - complementarity: ``sum |d_i| gap_i`` over the inequality rows (``gap_i`` the distance to
      the side ``d_i`` pushes against: the duality gap, what the point can lose in objective)
      beyond :data:`ON_SIDE` (round-off), over the size of the objective's terms,
      ``max(|x^T P x|, |q^T x|)`` (at a stationary point the duals' part ``d^T C x`` is
      ``-(x^T P x + q^T x)``), or ``problem.objective_scale`` or ``scale`` if larger (for an
      optimum at ``x = 0`` with ``q = 0``, where both terms vanish).
    """
    C, lo, hi, _ = _rows(problem)
    has_box = problem.has_bounds
    missing = (problem.m_in and z is None) or (problem.m_eq and y is None) or (has_box and z_box is None)
    d_box: Array | None
    if missing:
        d, d_box = estimate_duals(problem, x)
        if not has_box:
            d_box = None
    else:
        d = _stack_duals(problem, y, z)
        d_box = z_box if has_box else None
    Px = problem.P @ x
    grad = Px + problem.q
    Cd = C.T @ d
    s = grad + Cd
    big = max(
        _MAX(np.abs(Px)),
        _MAX(np.abs(problem.q)),
        _MAX(np.abs(Cd)) if Cd.size else 0.0,
        gradient_floor(problem, scale),
    )
    if d_box is not None:
        s += d_box
        big = max(big, _MAX(np.abs(d_box)))
    worst = float(_MAX(np.abs(s)))
    stat = worst / big if big > 0.0 else worst
    if not d.size and d_box is None:
        return KKT(stat, 0.0, 0.0), bool(missing)
    r = C @ x
    m_in = problem.m_in  # complementarity and signs on the inequality rows; equality rows are always active
    floor = ON_SIDE * (1.0 + float(_MAX(np.abs(r))) if r.size else 1.0)
    wrong, gap, d_max = _sides(d[:m_in], r[:m_in], lo[:m_in], hi[:m_in], floor)
    if problem.m_eq:
        d_max = max(d_max, float(_MAX(np.abs(d[m_in:]))))
    if d_box is not None:
        lb, ub = _bounds(problem)
        wrong_b, gap_b, db_max = _sides(d_box, x, lb, ub, ON_SIDE * (1.0 + float(_MAX(np.abs(x)))))
        wrong, gap, d_max = max(wrong, wrong_b), gap + gap_b, max(d_max, db_max)
    size = max(abs(float(x @ Px)), abs(float(problem.q @ x)), problem.objective_scale or 0.0, scale)
    return (
        KKT(stat, wrong / d_max if d_max > 0.0 else 0.0, gap / size if size > 0.0 else gap),
        bool(missing),
    )


def gradient_floor(problem: Problem, scale: float = 0.0) -> float:
    """``sqrt(S |P|_max)``: the gradient of a step that changes the objective by ``S``.

    ``S`` is the larger of ``problem.objective_scale`` and ``scale`` (0 when neither is set:
    then no floor).  A step ``dx`` of that cost has ``|P dx| ~ sqrt(S |P|)``, so a stationarity
    residual well below it moves the objective by much less than a change that matters.
    """
    S = max(problem.objective_scale or 0.0, scale)
    if S <= 0.0:
        return 0.0
    return math.sqrt(S * float(np.abs(problem.P).max())) if problem.P.size else 0.0


def _sides(d: Array, r: Array, lo: Array, hi: Array, floor: float) -> tuple[float, float, float]:
    """``(largest wrong-sign dual, sum |d_i| gap_i, max |d|)`` of rows ``lo <= r <= hi`` with duals ``d``.

    A gap below ``floor`` counts as none (the row is on its side).
    """
    if not d.size:
        return 0.0, 0.0, 0.0
    up = np.maximum(d, 0.0)
    down = np.maximum(-d, 0.0)
    no_hi = hi >= INF
    no_lo = lo <= -INF
    wrong = max(_MAX(np.where(no_hi, up, 0.0)), _MAX(np.where(no_lo, down, 0.0)))
    gap_hi = np.where(no_hi, 0.0, np.maximum(np.abs(np.where(no_hi, 0.0, hi) - r) - floor, 0.0))
    gap_lo = np.where(no_lo, 0.0, np.maximum(np.abs(r - np.where(no_lo, 0.0, lo)) - floor, 0.0))
    return float(wrong), float(up @ gap_hi + down @ gap_lo), float(_MAX(np.abs(d)))


@kernel
def _stacked_measures(
    C: Array, U: Array, L: Array, P: Array, q: Array, x: Array, d: Array, nb: int, k: int, os: float, floor2: float
) -> tuple[bool, float, float, float]:
    """``(finite, violation, stationarity, complementarity)`` of :func:`stacked_check`, in one pass (compiled).

    Rows ``i < nb`` are the bounds (``r_i = x_i``), then ``C``'s rows; rows ``i >= k`` are
    equalities (their lower side is ``U_i``).  The sums: ``|s|^2`` (``s = P x + q + C^T d`` plus the
    bound duals), ``|P x|^2``, ``|q|^2``, ``x^T P x``, ``q^T x``, ``max |r_i|``, the largest side
    violation, ``sum d+_i gap_hi_i + d-_i gap_lo_i`` and ``sum |d_i|`` over the inequality rows
    (gaps capped at ``INF``); then the three measures from them as :func:`stacked_check` says
    (``os``: the objective scale, 0 for none; ``floor2``: :func:`gradient_floor` squared, read
    when ``os`` is set).  ``finite``: every entry of ``x`` is.
    """
    n = x.shape[0]
    m = C.shape[0]
    s = np.empty(n)
    px2 = 0.0
    q2 = 0.0
    xpx = 0.0
    qx = 0.0
    finite = True
    for i in range(n):
        finite = finite and math.isfinite(x[i])
        acc = 0.0
        for j in range(n):
            acc += P[i, j] * x[j]
        px2 += acc * acc
        q2 += q[i] * q[i]
        xpx += x[i] * acc
        qx += q[i] * x[i]
        s[i] = acc + q[i]
    r_max = 0.0
    worst = -np.inf
    gap = 0.0
    d_sum = 0.0
    for i in range(nb + m):
        if i < nb:
            ri = x[i]
            s[i] += d[i]
        else:
            row = i - nb
            ri = 0.0
            for j in range(n):
                ri += C[row, j] * x[j]
            di = d[i]
            if di != 0.0:
                for j in range(n):
                    s[j] += C[row, j] * di
        r_max = max(r_max, abs(ri))
        hi = U[i] - ri
        lo = ri - (U[i] if i >= k else L[i])
        worst = max(worst, -hi, -lo)
        if i < k:
            di = d[i]
            if di > 0.0:
                gap += di * min(abs(hi), INF)
                d_sum += di
            elif di < 0.0:
                gap -= di * min(abs(lo), INF)
                d_sum -= di
    s2 = 0.0
    for i in range(n):
        s2 += s[i] * s[i]
    # as Python's max(a, b): the first unless the second is larger
    big = q2 if q2 > px2 else px2  # 2-norms here: as scale-free, and cheaper
    if os != 0.0 and floor2 > big:
        big = floor2
    stat = math.sqrt(s2 / big) if big > 0.0 else math.sqrt(s2)
    if nb + m == 0:
        return finite, 0.0, stat, 0.0
    scale_r = 1.0 + r_max
    viol = 0.0 if worst <= 0.0 else worst / scale_r
    # gaps below ON_SIDE * scale_r are round-off: take that much off every dual's gap (a lower bound of
    # sum |d_i| max(gap_i - floor, 0), off by at most floor * sum |d_i|)
    gap = gap - ON_SIDE * scale_r * d_sum
    if not gap > 0.0:
        gap = 0.0
    size = abs(xpx)
    if abs(qx) > size:
        size = abs(qx)
    if os > size:
        size = os
    return finite, viol, stat, gap / size if size > 0.0 else gap


def stacked_check(problem: Problem, x: Array, d: Array) -> tuple[float, KKT]:
    """``(violation, kkt)`` of a :meth:`Problem.stacked` problem with all its duals ``d`` in its order, fast.

    The same measures as :meth:`Problem.violation` and :func:`kkt_residuals` in one compiled pass
    (the controller's path; :func:`_stacked_measures`), with two differences: stationarity is measured
    in 2-norms (``|s| / max(|P x|, |q|)``), and a dual that pushes against an absent side counts
    as a duality gap of ``|d_i| * 1e30`` (so it fails complementarity) rather than separately,
    ``dual_feasibility`` being reported as 0.  A caller that needs the
    breakdown of a failure asks :func:`kkt_residuals`.
    """
    return _stacked_eval(problem, x, d)[1:]


def _stacked_eval(problem: Problem, x: Array, d: Array) -> tuple[bool, float, KKT]:
    """``(finite, violation, kkt)``: :func:`stacked_check` and whether every entry of ``x`` is finite."""
    C, U, L, nb = problem._stacked  # type: ignore[misc]
    os = problem.objective_scale
    floor2 = gradient_floor(problem) ** 2 if os else 0.0
    k = nb + problem._key[2]  # type: ignore[attr-defined]
    finite, viol, stat, comp = _stacked_measures(C, U, L, problem.P, problem.q, x, d, nb, k, os or 0.0, floor2)
    return finite, viol, new_tuple(KKT, (stat, 0.0, comp))
