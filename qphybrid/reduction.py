r"""A QP solved on the null space of its equalities, in scaled variables (``docs/qp.md``, "Reduction").

:class:`ReducedSolver` wraps any :class:`~qphybrid.backends.base.QPSolver`.  Given

    minimize ``1/2 x^T P x + q^T x``  s.t.  ``A x = b``, ``h_lower <= G x <= h``, ``lb <= x <= ub``,

it equilibrates the variables (:func:`equilibrate`: every column of ``A`` of unit size, so
units do not matter), solves the equalities exactly once (an SVD: rank-revealing, so dependent
rows are harmless and inconsistent ones are reported), writes ``x = c (x_p + N w)`` with ``N``
an orthonormal basis of the null space (a variable no equality touches keeps its own column),
and hands the inner solver the problem in ``w`` alone:

- **variables** ``w = T u``, ``T`` the whitening of the reduced Hessian ``N^T P N`` (after a
  Jacobi scaling, its eigenvectors over the square roots of its eigenvalues), times a
  reference ``s``: the median distance from ``x_p`` to the rows' sides (the unconstrained step
  when there are no rows).  The solver's Hessian is then the identity, whatever the metric
  and the units, and the rows' sides are of order one in ``u``; a direction without
  curvature (a flat objective along it) is scaled by its rows instead;
- **objective** divided by ``s^2`` (it does not move the minimizer);
- **inequality rows** (the bounds become rows) divided by their largest coefficient.

The answer is mapped back, ``x = x_p + N D u``; the inequality duals are rescaled, the equality
duals follow from stationarity (``A^T y = -(P x + q + G^T z + z_box)``, exact in ``range(A^T)``),
and the wrapper's own :meth:`~qphybrid.backends.base.QPSolver.solve` checks feasibility and the
KKT conditions on the original problem, as for any backend.  :attr:`ReducedSolver.condition`
is the condition number of the last solve's ``P_u``, the Hessian the inner solver saw (1 up to
round-off; ``docs/qp.md`` documents it on the load-distribution problems).

:func:`phase_one` is the feasibility test of the same reduced rows: the smallest uniform
relaxation ``t`` of every inequality (relative to ``1 + max |bound|`` of its row) for which the
rows have a solution with the equalities exact, a linear program.  ``t = 0`` proves
feasibility; ``t > 0`` is how far the hard problem is from it, and :func:`relax` moves the rows
out by that much.

The reduction costs an SVD of ``A`` per solve: it is for studies and one-off problems
(:func:`qphybrid.distribute_load`), not for the controller's step.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike

from qphybrid.backends.base import QPSolver
from qphybrid.errors import QPSolveError
from qphybrid.problem import INF, Array, Problem, QPResult, WarmStart, _Raw

__all__ = [
    "ReducedSolver",
    "Reduction",
    "equilibrate",
    "phase_one",
    "reduce",
    "relax",
    "relaxation_units",
]

#: Singular values of ``A`` below this times the largest count as zero (dependent equality rows).
RANK_TOL = 1e-10
#: Largest accepted residual of the equalities at their least-squares point, relative to ``1 + |b|``.
CONSISTENCY_TOL = 1e-9
#: Curvature below this times its round-off scale (a column) or the largest (an eigenvalue) counts as none.
FLAT_TOL = 1e-12
#: The objective scale of the reduced problem (``Problem.objective_scale``): the cost of a step of 1/10
#: of the rows' reach (``P_u = I``), against which the KKT check measures the duality gap.
GAP_SCALE = 1e-2


@dataclass(frozen=True, eq=False)
class Reduction:
    """``x = c * (x_p + N T u)``, the objective ``1/2 u^T P_u u + q_u^T u``, the rows ``lo <= G_u u <= hi``.

    Attributes:
        scaled: the problem in the equilibrated variables ``x / c`` (what ``x_p``, ``N`` refer to).
        c: the equilibration of the original variables (``n``).
        x_p: the least-squares (minimum-norm) solution of the scaled equalities.
        N: orthonormal basis of their null space (``n x k``); a variable that no equality
            touches keeps its own column.
        U_r, s_r, V_r: the range part of the SVD of the scaled ``A`` (for the equality duals).
        T: the variables' transform ``w = T u`` (``k x k``, :func:`_whitening`).
        P_u, q_u: the reduced objective in ``u``, divided by ``objective_scale``.
        G_w: the inequality rows in ``w`` (``G N``, then ``N`` for the bounds), unscaled.
        lo_w, hi_w: their bounds, shifted by ``x_p`` (infinite where a side is absent).
        r: row scales (``1 / max |G_u row|``; 0 for a row with no finite side, which is dropped).
        m_in: how many of the rows are ``G`` rows (the rest are bounds).
        objective_scale: ``s^2``, the objective's divisor.
    """

    scaled: Problem
    c: Array
    x_p: Array
    N: Array
    U_r: Array
    s_r: Array
    V_r: Array
    T: Array
    P_u: Array
    q_u: Array
    G_w: Array
    lo_w: Array
    hi_w: Array
    r: Array
    m_in: int
    objective_scale: float

    def x(self, u: Array) -> Array:
        """The original variables of the scaled reduced ``u``."""
        return self.c * (self.x_p + self.N @ (self.T @ u))

    def rows(self) -> tuple[Array, Array, Array]:
        """``(G_u, lo_u, hi_u)``: the scaled inequality rows in ``u``."""
        G_u = self.r[:, None] * (self.G_w @ self.T)
        return G_u, self.r * self.lo_w, self.r * self.hi_w


def equilibrate(problem: Problem) -> Array:
    """Scales ``c`` of the original variables: ``1 / max |A_:j|`` where an equality touches ``x_j``.

    Elsewhere ``1 / sqrt(P_jj)`` (or ``1 / max |G_:j|`` when ``P_jj = 0``, else 1).  In ``x / c``
    every equality column has unit size, so the null-space basis does not depend on the
    variables' units (rad/s^2 against newtons, metres against millimetres).
    """
    n = problem.n
    c = np.ones(n)
    col_a = np.max(np.abs(problem.A), axis=0) if problem.m_eq else np.zeros(n)  # type: ignore[arg-type]
    col_g = np.max(np.abs(problem.G), axis=0) if problem.m_in else np.zeros(n)  # type: ignore[arg-type]
    diag = np.diag(problem.P)
    touched = col_a > 0.0
    c[touched] = 1.0 / col_a[touched]
    curved = ~touched & (diag > 0.0)
    c[curved] = 1.0 / np.sqrt(diag[curved])
    rowed = ~touched & ~curved & (col_g > 0.0)
    c[rowed] = 1.0 / col_g[rowed]
    return c


def _scaled(problem: Problem, c: Array) -> Problem:
    """``problem`` in the variables ``x / c``."""

    def cols(M: Array | None) -> Array | None:
        return None if M is None else M * c[None, :]

    return Problem(
        (problem.P * c[:, None]) * c[None, :],
        problem.q * c,
        cols(problem.G),
        None if problem.h is None else problem.h.copy(),
        cols(problem.A),
        None if problem.b is None else problem.b.copy(),
        None if problem.lb is None else problem.lb / c,
        None if problem.ub is None else problem.ub / c,
        None if problem.h_lower is None else problem.h_lower.copy(),
    )


def reduce(problem: Problem) -> Reduction:
    """The scaled null-space reduction of ``problem`` (module docstring).

    Raises:
        QPSolveError: the equalities have no solution (the residual of their least-squares point
            exceeds :data:`CONSISTENCY_TOL` relative to ``1 + |b|``).
    """
    n = problem.n
    c = equilibrate(problem)
    sp = _scaled(problem, c)
    if sp.m_eq:
        A, b = cast(Array, sp.A), cast(Array, sp.b)
        touched = np.flatnonzero(np.any(A != 0.0, axis=0))
        free = np.setdiff1d(np.arange(n), touched)
        U, s, Vt = np.linalg.svd(A[:, touched], full_matrices=True)
        rank = int(np.count_nonzero(s > RANK_TOL * s[0])) if s.size and s[0] > 0 else 0
        U_r, s_r = U[:, :rank], s[:rank]
        V_r = np.zeros((n, rank))
        V_r[touched] = Vt[:rank].T
        x_p = V_r @ ((U_r.T @ b) / s_r)
        res = float(np.max(np.abs(A @ x_p - b)))
        if res > CONSISTENCY_TOL * (1.0 + float(np.max(np.abs(b)))):
            raise QPSolveError(
                f"the equality rows have no solution: least-squares residual {res:.3e} (rank {rank} of "
                f"{problem.m_eq} rows)",
                problem=problem.copy(),
                solver="reduction",
                status=f"inconsistent equalities {res:.3e}",
                x=c * x_p,
            )
        k_t = touched.size - rank
        N = np.zeros((n, k_t + free.size))
        N[touched, :k_t] = Vt[rank:].T
        N[free, k_t:] = np.eye(free.size)
    else:
        x_p, N = np.zeros(n), np.eye(n)
        U_r, s_r, V_r = np.zeros((0, 0)), np.zeros(0), np.zeros((n, 0))
    parts, lo, hi = [], [], []
    m_in = sp.m_in
    if m_in:
        G = cast(Array, sp.G)
        parts.append(G @ N)
        gx = G @ x_p
        lo.append((np.full(m_in, -np.inf) if sp.h_lower is None else sp.h_lower) - gx)
        hi.append(cast(Array, sp.h) - gx)
    if sp.has_bounds:
        parts.append(N)
        lo.append((np.full(n, -np.inf) if sp.lb is None else sp.lb) - x_p)
        hi.append((np.full(n, np.inf) if sp.ub is None else sp.ub) - x_p)
    k = N.shape[1]
    G_w = np.vstack(parts) if parts else np.zeros((0, k))
    lo_w = np.concatenate(lo) if lo else np.zeros(0)
    hi_w = np.concatenate(hi) if hi else np.zeros(0)
    lo_w[lo_w <= -INF] = -np.inf
    hi_w[hi_w >= INF] = np.inf
    keep = np.isfinite(lo_w) | np.isfinite(hi_w)
    PN = sp.P @ N
    H = N.T @ PN
    H = 0.5 * (H + H.T)
    g = N.T @ (sp.P @ x_p + sp.q)
    noise = np.einsum("ij,ij->j", np.abs(N), np.abs(sp.P) @ np.abs(N))  # round-off scale of diag(H)
    T0 = _whitening(H, noise, G_w[keep])
    ref = _row_reach(G_w[keep] @ T0, lo_w[keep], hi_w[keep])
    if ref == 0.0:  # no rows: the size of the unconstrained step
        ref = float(np.max(np.abs(T0.T @ g))) if k else 0.0
    ref = ref if ref > 0.0 else 1.0
    T = T0 * ref
    S = ref * ref
    P_u = (T.T @ H @ T) / S
    row_max = np.max(np.abs(G_w @ T), axis=1) if k else np.zeros(G_w.shape[0])
    r = np.where(row_max > 0.0, 1.0 / np.where(row_max > 0.0, row_max, 1.0), 1.0)
    r[~keep] = 0.0  # rows without bounds: dropped by the caller
    return Reduction(sp, c, x_p, N, U_r, s_r, V_r, T, 0.5 * (P_u + P_u.T), (T.T @ g) / S, G_w, lo_w, hi_w, r, m_in, S)


def _whitening(H: Array, noise: Array, G_w: Array) -> Array:
    """``T0`` with ``T0^T H T0 = I`` on the curved directions of ``H`` (the reduced Hessian).

    A Jacobi scaling first (``1 / sqrt(H_jj)``; a column whose curvature is at round-off level,
    ``H_jj <= FLAT_TOL * noise_j``, gets ``1 / max |its rows|`` instead), then the eigenvectors
    of the scaled matrix over the square roots of their eigenvalues; an eigenvalue below
    :data:`FLAT_TOL` times the largest leaves its direction unscaled.
    """
    k = H.shape[0]
    if not k:
        return np.zeros((0, 0))
    diag = np.diag(H).copy()
    curved = diag > FLAT_TOL * np.maximum(noise, np.finfo(float).tiny)
    d0 = np.ones(k)
    d0[curved] = 1.0 / np.sqrt(diag[curved])
    if (~curved).any() and G_w.shape[0]:
        col = np.max(np.abs(G_w[:, ~curved]), axis=0)
        d0[~curved] = np.where(col > 0, 1.0 / np.where(col > 0, col, 1.0), 1.0)
    Hs = (d0[:, None] * H) * d0[None, :]
    lam, V = np.linalg.eigh(0.5 * (Hs + Hs.T))
    top = float(lam.max()) if lam.size else 0.0
    ok = lam > FLAT_TOL * top if top > 0.0 else np.zeros(k, dtype=bool)
    inv_sqrt = np.ones(k)
    inv_sqrt[ok] = 1.0 / np.sqrt(lam[ok])
    return np.asarray((d0[:, None] * V) * inv_sqrt[None, :], dtype=float)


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
        self._answered_by = inner.name
        #: the condition number of the last solve's ``P_u``, the Hessian the inner solver saw (nan before any)
        self.condition = float("nan")
        #: the last :class:`Reduction`
        self.reduction: Reduction | None = None

    def solve(self, problem: Problem, warm_start: WarmStart | QPResult | ArrayLike | None = None) -> QPResult:
        """As :meth:`QPSolver.solve`, on :func:`relax` ``(problem, relaxation)`` when :attr:`relaxation` > 0."""
        if self.relaxation > 0.0 and isinstance(problem, Problem):
            problem = relax(problem, self.relaxation)
        res = super().solve(problem, warm_start)
        if self._answered_by != res.solver:  # a fallback behind the inner solver answered
            res = replace(res, solver=self._answered_by)
        return res

    def _objective_scale(self) -> float:
        """:data:`GAP_SCALE` in the original objective's units (``s^2`` of the last reduction times it)."""
        return 0.0 if self.reduction is None else GAP_SCALE * self.reduction.objective_scale

    def _solve(self, problem: Problem, warm: WarmStart | None) -> _Raw:
        red = reduce(problem)
        self.reduction = red
        k = red.N.shape[1]
        scale = red.objective_scale
        G_u, lo_u, hi_u = red.rows()
        keep = red.r > 0.0
        rows = dict(G=G_u[keep], h=hi_u[keep], h_lower=lo_u[keep]) if keep.any() else {}
        # P_u = I and the rows' sides are of order one: a step of a hundredth of them is a change that matters
        inner_problem = Problem(red.P_u, red.q_u, **rows, objective_scale=GAP_SCALE)  # type: ignore[arg-type]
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
        self._answered_by = res.solver
        self.condition = float(np.linalg.cond(red.P_u)) if k else 1.0
        x = red.x(res.x)
        z_rows = np.zeros(red.G_w.shape[0])
        if res.z is not None:
            z_rows[keep] = red.r[keep] * res.z * scale
        z = z_rows[: red.m_in] if problem.m_in else None
        z_box = z_rows[red.m_in :] / red.c if problem.has_bounds else None  # bounds on x / c: duals times 1 / c
        y = None
        if problem.m_eq:
            grad = problem.P @ x + problem.q
            if z is not None:
                grad += cast(Array, problem.G).T @ z
            if z_box is not None:
                grad += z_box
            # (A C)^T y = -C grad on range: y = -U_r S_r^-1 V_r^T (c * grad)
            y = -(red.U_r @ ((red.V_r.T @ (red.c * grad)) / red.s_r))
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
    units = relaxation_units(problem)
    if problem.has_bounds:
        units[red.m_in :] /= red.c  # a bound on x is a bound on x / c
    units = red.r[keep] * units[keep]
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
