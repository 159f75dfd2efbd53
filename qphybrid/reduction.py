r"""A QP solved on the null space of its equalities, in scaled variables (``docs/qp.md``, "Reduction").

:class:`ReducedSolver` wraps any :class:`~qphybrid.backends.base.QPSolver`.  Given

    minimize ``1/2 x^T P x + q^T x``  s.t.  ``A x = b``, ``h_lower <= G x <= h``, ``lb <= x <= ub``,

it solves the equalities exactly once (an SVD of ``A``: rank-revealing, so dependent rows are
harmless and inconsistent ones are reported), writes ``x = x_p + N w`` with ``N`` an
orthonormal basis of ``null(A)``, and hands the inner solver the problem in ``w`` alone:

- **variables** ``w = D u``: each column scaled by its curvature, ``d_j = s / sqrt((N^T P N)_jj)``,
  and all of them by a reference ``s``: the median distance from ``x_p`` to the rows' sides
  (the size of the unconstrained step when there are no rows), so that the bounds are of order
  one in ``u``, and ``diag(P_u) = 1``;
- **objective** multiplied by ``1 / s^2`` (it does not move the minimizer);
- **inequality rows** (the bounds become rows) divided by their largest coefficient.

The answer is mapped back, ``x = x_p + N D u``; the inequality duals are rescaled, the equality
duals follow from stationarity (``A^T y = -(P x + q + G^T z + z_box)``, exact in ``range(A^T)``),
and the wrapper's own :meth:`~qphybrid.backends.base.QPSolver.solve` checks feasibility and the
KKT conditions on the original problem, as for any backend.  :attr:`ReducedSolver.condition`
is the condition number of ``P_u`` of the last solve (``docs/qp.md`` documents its range on
the load-distribution problems).

:func:`phase_one` is the feasibility test of the same reduced rows: the smallest uniform
relaxation ``t`` of every inequality (relative to ``1 + max |bound|`` of its row) for which the
rows have a solution with the equalities exact, a linear program.  ``t = 0`` proves
feasibility; ``t > 0`` is how far the hard problem is from it, and :func:`relax` moves the rows
out by that much.

The reduction costs an SVD of ``A`` per solve: it is for studies and one-off problems
(:func:`qphybrid.distribute_load`), not for the controller's step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike

from qphybrid.backends.base import QPSolver
from qphybrid.errors import QPSolveError
from qphybrid.problem import INF, Array, Problem, QPResult, WarmStart, _Raw

__all__ = ["ReducedSolver", "Reduction", "phase_one", "reduce", "relax", "relaxation_units"]

#: Singular values of ``A`` below this times the largest count as zero (dependent equality rows).
RANK_TOL = 1e-10
#: Largest accepted residual of the equalities at their least-squares point, relative to ``1 + |b|``.
CONSISTENCY_TOL = 1e-9
#: Curvature below this times the largest one counts as none (the column is then scaled by its rows).
FLAT_TOL = 1e-12


@dataclass(frozen=True, eq=False)
class Reduction:
    """``x = x_p + N (d * u)``, and the rows ``lo <= G_u u <= hi`` with ``G_u = diag(r) G_w diag(d)``.

    Attributes:
        x_p: the least-squares (minimum-norm) solution of ``A x = b``.
        N: orthonormal basis of ``null(A)`` (``n x k``).
        U_r, s_r, V_r: the range part of the SVD of ``A`` (for the equality duals).
        d: column scales (``k``).
        G_w: the inequality rows in ``w`` (``G N``, then ``N`` for the bounds), unscaled.
        lo_w, hi_w: their bounds, shifted by ``x_p`` (infinite where a side is absent).
        r: row scales (``1 / max |G_u row|``; 0 for a row with no finite side, which is dropped).
        m_in: how many of the rows are ``G`` rows (the rest are bounds).
        objective_scale: ``s^2``, the objective's divisor.
    """

    x_p: Array
    N: Array
    U_r: Array
    s_r: Array
    V_r: Array
    d: Array
    G_w: Array
    lo_w: Array
    hi_w: Array
    r: Array
    m_in: int
    objective_scale: float

    def x(self, u: Array) -> Array:
        """The original variables of the scaled reduced ``u``."""
        return self.x_p + self.N @ (self.d * u)

    def rows(self) -> tuple[Array, Array, Array]:
        """``(G_u, lo_u, hi_u)``: the scaled inequality rows in ``u``."""
        G_u = (self.r[:, None] * self.G_w) * self.d[None, :]
        return G_u, self.r * self.lo_w, self.r * self.hi_w


def reduce(problem: Problem, column_scales: Array | None = None) -> Reduction:
    """The null-space reduction of ``problem`` (module docstring); ``column_scales`` overrides ``d``.

    Raises:
        QPSolveError: the equalities have no solution (the residual of their least-squares point
            exceeds :data:`CONSISTENCY_TOL` relative to ``1 + |b|``).
    """
    n = problem.n
    if problem.m_eq:
        A, b = cast(Array, problem.A), cast(Array, problem.b)
        U, s, Vt = np.linalg.svd(A, full_matrices=True)
        rank = int(np.count_nonzero(s > RANK_TOL * s[0])) if s.size and s[0] > 0 else 0
        U_r, s_r, V_r = U[:, :rank], s[:rank], Vt[:rank].T
        x_p = V_r @ ((U_r.T @ b) / s_r)
        res = float(np.max(np.abs(A @ x_p - b)))
        if res > CONSISTENCY_TOL * (1.0 + float(np.max(np.abs(b)))):
            raise QPSolveError(
                f"the equality rows have no solution: least-squares residual {res:.3e} (rank {rank} of "
                f"{problem.m_eq} rows)",
                problem=problem.copy(),
                solver="reduction",
                status=f"inconsistent equalities {res:.3e}",
                x=x_p,
            )
        N = Vt[rank:].T
    else:
        x_p, N = np.zeros(n), np.eye(n)
        U_r, s_r, V_r = np.zeros((0, 0)), np.zeros(0), np.zeros((n, 0))
    parts, lo, hi = [], [], []
    m_in = problem.m_in
    if m_in:
        parts.append(problem.G @ N)
        gx = problem.G @ x_p
        lo.append((np.full(m_in, -np.inf) if problem.h_lower is None else problem.h_lower) - gx)
        hi.append(problem.h - gx)
    if problem.has_bounds:
        parts.append(N)
        lo.append((np.full(n, -np.inf) if problem.lb is None else problem.lb) - x_p)
        hi.append((np.full(n, np.inf) if problem.ub is None else problem.ub) - x_p)
    k = N.shape[1]
    G_w = np.vstack(parts) if parts else np.zeros((0, k))
    lo_w = np.concatenate(lo) if lo else np.zeros(0)
    hi_w = np.concatenate(hi) if hi else np.zeros(0)
    lo_w[lo_w <= -INF] = -np.inf
    hi_w[hi_w >= INF] = np.inf
    keep = np.isfinite(lo_w) | np.isfinite(hi_w)
    if column_scales is None:
        d, step = _column_scales(problem, x_p, N, G_w[keep], lo_w[keep], hi_w[keep])
    else:
        d, step = column_scales, 1.0
    row_max = np.max(np.abs(G_w * d[None, :]), axis=1) if k else np.zeros(G_w.shape[0])
    r = np.where(row_max > 0.0, 1.0 / np.where(row_max > 0.0, row_max, 1.0), 1.0)
    r[~keep] = 0.0  # rows without bounds: dropped by the caller
    return Reduction(x_p, N, U_r, s_r, V_r, d, G_w, lo_w, hi_w, r, m_in, step * step)


def _column_scales(problem: Problem, x_p: Array, N: Array, G_w: Array, lo: Array, hi: Array) -> tuple[Array, float]:
    """``(d, s)``: ``d_j = s / sqrt(curvature_j)`` (by the column's rows where it is flat); ``s`` the reference.

    ``s`` is the median reach of the rows (:func:`_row_reach`, in the curvature-scaled variables),
    so that the rows' sides are of order one in ``u``; without rows, the unconstrained step.
    """
    k = N.shape[1]
    if not k:
        return np.ones(0), 1.0
    curv = np.einsum("ij,ij->j", N, problem.P @ N)
    top = float(curv.max()) if curv.size else 0.0
    flat = curv <= FLAT_TOL * top if top > 0 else np.ones(k, dtype=bool)
    d0 = np.ones(k)
    d0[~flat] = 1.0 / np.sqrt(curv[~flat])
    if flat.any():
        col = np.max(np.abs(G_w[:, flat]), axis=0) if G_w.shape[0] else np.zeros(int(flat.sum()))
        d0[flat] = np.where(col > 0, 1.0 / np.where(col > 0, col, 1.0), 1.0)
    ref = _row_reach(G_w * d0[None, :], lo, hi)
    if ref == 0.0:  # no rows: the size of the unconstrained step
        g = N.T @ (problem.P @ x_p + problem.q)
        ref = float(np.max(np.abs(d0 * g))) if g.size else 0.0
    ref = ref if ref > 0.0 else 1.0
    return d0 * ref, ref


def _row_reach(G: Array, lo: Array, hi: Array) -> float:
    """The median distance from ``0`` to the nearer finite side of the rows of ``lo <= G u <= hi`` that have one.

    Rows whose side passes through 0 (a slack's ``s >= 0``) say nothing about the scale and are
    left out; 0 when no row is left.
    """
    if not G.shape[0]:
        return 0.0
    norm = np.max(np.abs(G), axis=1)
    near = np.minimum(np.where(np.isfinite(hi), np.abs(hi), np.inf), np.where(np.isfinite(lo), np.abs(lo), np.inf))
    ok = np.isfinite(near) & (norm > 0) & (near > 0)
    return float(np.median(near[ok] / norm[ok])) if ok.any() else 0.0


class ReducedSolver(QPSolver):
    """``inner`` on the scaled null-space reduction of every problem (module docstring).

    Args:
        inner: the solver of the reduced problems (its name is this solver's name).
        **options: ``feasibility_tol``, ``optimality_tol`` of the check on the original
            problem (default: the inner solver's).
    """

    def __init__(self, inner: QPSolver, **options: Any) -> None:
        if not isinstance(inner, QPSolver):
            raise TypeError(f"ReducedSolver wraps a QPSolver, got {type(inner).__name__}")
        options.setdefault("feasibility_tol", inner.feasibility_tol)
        options.setdefault("optimality_tol", inner.optimality_tol)
        super().__init__(inner.name, **options)
        self.inner = inner
        #: solve :func:`relax` ``(problem, relaxation)`` instead of the problem given (0: the problem itself)
        self.relaxation = 0.0
        #: the condition number of the scaled reduced Hessian of the last solve (nan before any)
        self.condition = float("nan")
        #: the last :class:`Reduction`
        self.reduction: Reduction | None = None

    def solve(self, problem: Problem, warm_start: WarmStart | QPResult | ArrayLike | None = None) -> QPResult:
        """As :meth:`QPSolver.solve`, on :func:`relax` ``(problem, relaxation)`` when :attr:`relaxation` > 0."""
        if self.relaxation > 0.0 and isinstance(problem, Problem):
            problem = relax(problem, self.relaxation)
        return super().solve(problem, warm_start)

    def _solve(self, problem: Problem, warm: WarmStart | None) -> _Raw:
        red = reduce(problem)
        self.reduction = red
        N, d = red.N, red.d
        k = N.shape[1]
        g = N.T @ (problem.P @ red.x_p + problem.q)
        scale = red.objective_scale
        P_u = (d[:, None] * (N.T @ problem.P @ N) * d[None, :]) / scale
        P_u = 0.5 * (P_u + P_u.T)
        q_u = d * g / scale
        self.condition = float(np.linalg.cond(P_u)) if k else 1.0
        G_u, lo_u, hi_u = red.rows()
        keep = red.r > 0.0
        rows = dict(G=G_u[keep], h=hi_u[keep], h_lower=lo_u[keep]) if keep.any() else {}
        inner_problem = Problem(P_u, q_u, **rows)  # type: ignore[arg-type]
        try:
            res = self.inner.solve(inner_problem)
        except QPSolveError as exc:  # the same failure, on the problem the caller gave
            raise QPSolveError(
                f"{exc} (on its null-space reduction to {k} variables)",
                problem=problem.copy(),
                solver=self.name,
                status=exc.status,
                x=None if exc.x is None else red.x(np.asarray(exc.x)),
            ) from exc
        x = red.x(res.x)
        z_rows = np.zeros(red.G_w.shape[0])
        if res.z is not None:
            z_rows[keep] = red.r[keep] * res.z * scale
        z = z_rows[: red.m_in] if problem.m_in else None
        z_box = z_rows[red.m_in :] if problem.has_bounds else None
        y = None
        if problem.m_eq:
            grad = problem.P @ x + problem.q
            if z is not None:
                grad += cast(Array, problem.G).T @ z
            if z_box is not None:
                grad += z_box
            # A^T y = -grad on range(A^T): y = -U_r S_r^-1 V_r^T grad
            y = -(red.U_r @ ((red.V_r.T @ grad) / red.s_r))
        return _Raw(x, y, z, z_box, True, f"{res.status} (reduced to {k} variables)", res.iterations)


def relaxation_units(problem: Problem) -> Array:
    """The unit each inequality row is relaxed in: ``1 + max |finite side|`` (``G`` rows, then bounds)."""
    lo, hi = _original_bounds(problem)
    lo = np.where(np.isfinite(lo) & (lo > -INF), np.abs(lo), 0.0)
    hi = np.where(np.isfinite(hi) & (hi < INF), np.abs(hi), 0.0)
    return 1.0 + np.maximum(lo, hi)


def relax(problem: Problem, t: float) -> Problem:
    """A copy of ``problem`` with every finite inequality side moved outwards by ``t`` of its row's unit.

    The unit is :func:`relaxation_units`; the equalities are kept.  ``relax(problem, t)`` is
    feasible for ``t`` at least the :func:`phase_one` value of ``problem``.
    """
    w = t * relaxation_units(problem)
    m = problem.m_in
    h = h_lower = lb = ub = None
    if m:
        h = cast(Array, problem.h) + w[:m]
        h_lower = None if problem.h_lower is None else problem.h_lower - w[:m]
    if problem.has_bounds:
        lb = None if problem.lb is None else problem.lb - w[m:]
        ub = None if problem.ub is None else problem.ub + w[m:]
    return Problem(
        problem.P.copy(),
        problem.q.copy(),
        None if problem.G is None else problem.G.copy(),
        h,
        None if problem.A is None else problem.A.copy(),
        None if problem.b is None else problem.b.copy(),
        lb,
        ub,
        h_lower,
    )


def phase_one(problem: Problem) -> float:
    """The smallest relaxation ``t >= 0`` of the inequalities of ``problem`` that makes it feasible.

    Every finite side of every inequality moves outwards by ``t`` times its row's unit,
    ``1 + max |finite side|`` (:func:`relaxation_units`), and the equalities stay exact.  The
    linear program ``min t`` over the scaled rows of :func:`reduce` is solved by HiGHS
    (``scipy.optimize.linprog``, dual simplex), whatever solver the QP itself uses: a feasibility
    verdict should not depend on the backend whose failure it explains.  Returns ``t``: 0 when
    the problem is feasible, else how far, relative, its worst row must move for a solution to exist.

    Raises:
        QPSolveError: the linear program failed, or the equalities are inconsistent.
    """
    from scipy.optimize import linprog

    red = reduce(problem)
    keep = red.r > 0.0
    if not keep.any():
        return 0.0
    G_u, lo_u, hi_u = red.rows()
    G_u, lo_u, hi_u = G_u[keep], lo_u[keep], hi_u[keep]
    fin_lo, fin_hi = np.isfinite(lo_u), np.isfinite(hi_u)
    # each side moves by t * unit, in the row's scaled units; t itself is scaled to unit size by c
    units = red.r[keep] * relaxation_units(problem)[keep]
    c = float(np.median(units))
    k = G_u.shape[1]
    up = np.hstack([G_u[fin_hi], -(units[fin_hi] / c)[:, None]])  # g u - unit t <= hi
    down = np.hstack([-G_u[fin_lo], -(units[fin_lo] / c)[:, None]])  # -g u - unit t <= -lo
    cost = np.zeros(k + 1)
    cost[k] = 1.0
    out = linprog(
        cost,
        A_ub=np.vstack([up, down]),
        b_ub=np.concatenate([hi_u[fin_hi], -lo_u[fin_lo]]),
        bounds=[(None, None)] * k + [(0.0, None)],
        method="highs-ds",
    )
    if out.status != 0 or out.x is None:
        raise QPSolveError(
            f"the phase-one linear program failed: {out.message}",
            problem=problem.copy(),
            solver="phase one (HiGHS)",
            status=str(out.status),
        )
    return max(0.0, float(out.x[k]) / c)


def _original_bounds(problem: Problem) -> tuple[Array, Array]:
    """The row bounds of ``problem`` in the order of :func:`reduce`'s rows (``G`` rows, then bounds)."""
    lo: list[Array] = []
    hi: list[Array] = []
    if problem.m_in:
        lo.append(np.full(problem.m_in, -np.inf) if problem.h_lower is None else problem.h_lower)
        hi.append(cast(Array, problem.h))
    if problem.has_bounds:
        n = problem.n
        lo.append(np.full(n, -np.inf) if problem.lb is None else problem.lb)
        hi.append(np.full(n, np.inf) if problem.ub is None else problem.ub)
    return (np.concatenate(lo), np.concatenate(hi)) if lo else (np.zeros(0), np.zeros(0))
