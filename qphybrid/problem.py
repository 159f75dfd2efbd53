"""The QP problem and result types of :mod:`qphybrid.solvers` (see its docstring for the form and duals).

:class:`Problem` (``1/2 x^T P x + q^T x`` under ``A x = b``,
``h_lower <= G x <= h``, ``lb <= x <= ub``), :class:`QPResult`,
:class:`WarmStart`, and the backends' raw answer ``_Raw``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formulations.errors import NonFiniteError, ParameterError, ShapeError

if TYPE_CHECKING:
    from qphybrid.optimality import KKT

Array = NDArray[np.float64]

_MAX = np.maximum.reduce  # ndarray.max goes through a Python wrapper; this does not

#: Magnitude that the backends treat as infinite (DAQP's DAQP_INF; OSQP clips at 1e30 too).
INF = 1.0e30


# --------------------------------------------------------------------------- problem and result


def _array(value: ArrayLike | None, name: str, ndim: int) -> Array | None:
    if value is None:
        return None
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"Problem.{name} must be a numeric array, got {value!r}") from exc
    if arr.ndim != ndim:
        raise ShapeError(f"Problem.{name} must be {ndim}-D, got shape {arr.shape}")
    return arr


@dataclass(frozen=True)
class Problem:
    """A convex QP ``min 1/2 x^T P x + q^T x`` s.t. ``A x = b``, ``h_lower <= G x <= h``, ``lb <= x <= ub``.

    Like ``qpsolvers.Problem`` (same names and meaning), plus ``h_lower``: an
    optional lower side of the ``G`` rows (DAQP, ProxQP, OSQP, PIQP and CasADi
    take two-sided rows natively; the other backends get ``[G; -G]``).  Shapes
    and finiteness are checked here: ``P``, ``q``, ``A``, ``b`` and ``G`` must be
    finite; ``h``, ``lb`` may hold ``+inf`` and ``h_lower``, ``lb`` ``-inf``
    (``ub`` ``+inf``), never NaN.  ``P`` must be symmetric; positive
    (semi-)definiteness is the backend's business.

    The arrays are stored as given (no copy when they already are float64
    arrays), so a caller may refill them in place between solves of the same
    shape, which is what :class:`qphybrid.qp.HybridQP` does.

    ``objective_scale`` (optional) is how much objective a change that matters
    costs: the KKT check measures the duality gap against the larger of it and the
    objective's own terms (:func:`qphybrid.optimality.kkt_residuals`), which
    matters when the optimum sits at ``x = 0`` with ``q = 0`` (then both terms vanish).
    """

    P: Array
    q: Array
    G: Array | None = None
    h: Array | None = None
    A: Array | None = None
    b: Array | None = None
    lb: Array | None = None
    ub: Array | None = None
    h_lower: Array | None = None
    _stacked: tuple[Array, Array, Array, int] | None = field(default=None, repr=False, compare=False)
    objective_scale: float | None = None

    def __post_init__(self) -> None:
        if self.objective_scale is not None:
            sc = self.objective_scale
            if isinstance(sc, bool) or not isinstance(sc, int | float) or not (np.isfinite(sc) and sc > 0):
                raise ParameterError(f"Problem.objective_scale must be a positive number or None, got {sc!r}")
        P = _array(self.P, "P", 2)
        q = _array(self.q, "q", 1)
        if P is None or q is None:
            raise ShapeError("Problem.P and Problem.q are required")
        n = q.shape[0]
        if P.shape != (n, n):
            raise ShapeError(f"Problem.P must have shape ({n}, {n}) to match q of shape ({n},), got {P.shape}")
        for name in ("P", "q"):
            if not np.all(np.isfinite(locals()[name])):
                raise NonFiniteError(f"Problem.{name} contains NaN or inf")
        scale = max(1.0, float(np.max(np.abs(P)))) if P.size else 1.0
        if not np.allclose(P, P.T, rtol=0.0, atol=1e-9 * scale):
            raise ParameterError(f"Problem.P must be symmetric; max |P - P^T| = {np.max(np.abs(P - P.T)):.3e}")
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "q", q)
        pairs = (("A", "b"), ("G", "h"))
        for mat, vec in pairs:
            M = _array(getattr(self, mat), mat, 2)
            v = _array(getattr(self, vec), vec, 1)
            if (M is None) != (v is None):
                raise ShapeError(f"Problem.{mat} and Problem.{vec} must be given together (got only one)")
            if M is not None and v is not None:
                if M.shape[1] != n or v.shape[0] != M.shape[0]:
                    raise ShapeError(
                        f"Problem.{mat} must have shape (m, {n}) and {vec} shape (m,), got {M.shape} and {v.shape}"
                    )
                if not np.all(np.isfinite(M)):
                    raise NonFiniteError(f"Problem.{mat} contains NaN or inf")
            object.__setattr__(self, mat, M)
            object.__setattr__(self, vec, v)
        if self.b is not None and not np.all(np.isfinite(self.b)):
            raise NonFiniteError("Problem.b contains NaN or inf")
        if self.h is not None and (np.any(np.isnan(self.h)) or np.any(self.h == -np.inf)):
            raise NonFiniteError("Problem.h contains NaN or -inf")
        hl = _array(self.h_lower, "h_lower", 1)
        if hl is not None:
            if self.G is None:
                raise ShapeError("Problem.h_lower needs G and h")
            if hl.shape != self.h.shape:  # type: ignore[union-attr]
                raise ShapeError(f"Problem.h_lower must have shape {self.h.shape}, got {hl.shape}")  # type: ignore[union-attr]
            if np.any(np.isnan(hl)) or np.any(hl == np.inf):
                raise NonFiniteError("Problem.h_lower contains NaN or +inf")
            if np.any(hl > self.h):  # type: ignore[operator]
                bad = np.flatnonzero(hl > self.h).tolist()  # type: ignore[operator]
                raise ParameterError(f"Problem.h_lower > h in rows {bad}")
        object.__setattr__(self, "h_lower", hl)
        for name, forbidden in (("lb", np.inf), ("ub", -np.inf)):
            v = _array(getattr(self, name), name, 1)
            if v is not None:
                if v.shape != (n,):
                    raise ShapeError(f"Problem.{name} must have shape ({n},), got {v.shape}")
                if np.any(np.isnan(v)) or np.any(v == forbidden):
                    raise NonFiniteError(f"Problem.{name} contains NaN or {forbidden}")
            object.__setattr__(self, name, v)
        if self.lb is not None and self.ub is not None and np.any(self.lb > self.ub):
            raise ParameterError(f"Problem.lb > ub at indices {np.flatnonzero(self.lb > self.ub).tolist()}")
        m_eq = 0 if self.A is None else int(self.A.shape[0])
        m_in = 0 if self.G is None else int(self.G.shape[0])
        key = (n, m_eq, m_in, self.lb is not None or self.ub is not None, hl is not None)
        object.__setattr__(self, "_key", key)  # shapes are fixed: arrays are refilled in place, never replaced

    @classmethod
    def stacked(cls, n: int, m_eq: int, m_in: int, *, bounds: bool = False) -> Problem:
        """A zero problem whose arrays are views into DAQP-ordered buffers, for refilling in place.

        ``G`` and ``A`` are consecutive rows of one matrix ``C = [G; A]``; ``ub``,
        ``h`` and ``b`` consecutive entries of one vector ``U = [ub; h; b]``, and
        ``lb``, ``h_lower`` of ``L = [lb; h_lower; b]`` (the tail of ``L`` is
        synchronized with ``b`` before each use).  :class:`DaqpSolver` then hands
        ``C``, ``U``, ``L`` to DAQP without copying, and :meth:`violation` checks
        all rows with one product.  ``h`` and ``ub`` start at ``+inf``,
        ``h_lower`` and ``lb`` at ``-inf`` (no constraint).
        """
        nb = n if bounds else 0
        C = np.zeros((m_in + m_eq, n))
        U = np.full(nb + m_in + m_eq, np.inf)
        L = np.full(nb + m_in + m_eq, -np.inf)
        U[nb + m_in :] = 0.0
        L[nb + m_in :] = 0.0
        prob = cls(
            np.zeros((n, n)),
            np.zeros(n),
            C[:m_in],
            U[nb : nb + m_in],
            C[m_in:],
            U[nb + m_in :],
            L[:nb] if bounds else None,
            U[:nb] if bounds else None,
            L[nb : nb + m_in],
            (C, U, L, nb),
        )
        return prob

    @property
    def n(self) -> int:
        """Number of variables."""
        return int(self.q.shape[0])

    @property
    def m_eq(self) -> int:
        """Number of equality rows."""
        return int(self._key[1])  # type: ignore[attr-defined]

    @property
    def m_in(self) -> int:
        """Number of (one- or two-sided) inequality rows."""
        return int(self._key[2])  # type: ignore[attr-defined]

    @property
    def has_bounds(self) -> bool:
        """True when ``lb`` or ``ub`` is given."""
        return self.lb is not None or self.ub is not None

    def shape_key(self) -> tuple[int, int, int, bool, bool]:
        """What a persistent backend's workspace depends on: ``(n, m_eq, m_in, has_bounds, two_sided)``."""
        key: tuple[int, int, int, bool, bool] = self._key  # type: ignore[attr-defined]
        return key

    def copy(self) -> Problem:
        """A deep copy (what :class:`~qphybrid.errors.QPSolveError` keeps)."""

        def c(a: Array | None) -> Array | None:
            return None if a is None else a.copy()

        return Problem(
            self.P.copy(),
            self.q.copy(),
            c(self.G),
            c(self.h),
            c(self.A),
            c(self.b),
            c(self.lb),
            c(self.ub),
            c(self.h_lower),
            objective_scale=self.objective_scale,
        )

    def violation(self, x: Array) -> float:
        """Largest constraint violation of ``x``, relative to ``1 + max |row value|``.

        Every row ``l <= r(x) <= u`` (``r = A x`` with ``l = u = b``, ``G x``,
        or ``x`` itself for the bounds) contributes ``max(r - u, l - r, 0)``;
        the largest is divided by ``1 + max_i |r_i|`` (a normwise relative
        measure, so that rows of newtons and of radians compare).  Zero for a
        feasible point.
        """
        if self._stacked is not None:
            C, U, L, nb = self._stacked
            if not U.shape[0]:
                return 0.0
            k = nb + self._key[2]  # type: ignore[attr-defined]
            L[k:] = U[k:]
            y = C @ x if not nb else np.concatenate((x, C @ x))
            worst = max(_MAX(y - U), _MAX(L - y))
            return 0.0 if worst <= 0.0 else float(worst) / (1.0 + float(_MAX(np.abs(y))))
        worst, scale = 0.0, 0.0
        rows: list[tuple[Array, Array | None, Array | None]] = []
        if self.A is not None and self.b is not None and self.A.shape[0]:
            rows.append((self.A @ x, self.b, self.b))
        if self.G is not None and self.h is not None and self.G.shape[0]:
            rows.append((self.G @ x, self.h_lower, self.h))
        if self.lb is not None or self.ub is not None:
            rows.append((x, self.lb, self.ub))
        for r, lo, hi in rows:
            scale = max(scale, float(np.abs(r).max()) if r.size else 0.0)
            if hi is not None and r.size:
                worst = max(worst, float((r - hi).max()))
            if lo is not None and r.size:
                worst = max(worst, float((lo - r).max()))
        return 0.0 if worst <= 0.0 else worst / (1.0 + scale)

    def objective(self, x: Array) -> float:
        """``1/2 x^T P x + q^T x``."""
        return float(0.5 * x @ (self.P @ x) + self.q @ x)


@dataclass(frozen=True)
class QPResult:
    """A solved QP (failures raise :class:`~qphybrid.errors.QPSolveError` instead).

    Attributes:
        x: the primal solution, shape ``(n,)``.
        y: equality duals ``(m_eq,)``, or None if the backend gives none.
        z: inequality duals ``(m_in,)`` (positive: upper side active; negative: lower side).
        z_box: bound duals ``(n,)`` (same sign rule), or None.
        obj: the objective value ``1/2 x^T P x + q^T x``.
        status: the backend's status, as a string.
        solver: the registry name of the solver.
        solve_time: wall time of the backend call, seconds (setup/update included).
        iterations: the backend's iteration count, or None.
        violation: :meth:`Problem.violation` of ``x`` (checked <= ``feasibility_tol``).
        kkt: the relative KKT residuals of ``x`` and the duals (each checked <= ``optimality_tol``;
            :mod:`qphybrid.optimality`), or None for a result not made by a solver.
        duals_estimated: True when the backend returned no duals and ``kkt`` used least-squares ones.
    """

    x: Array
    y: Array | None
    z: Array | None
    z_box: Array | None
    obj: float
    status: str
    solver: str
    solve_time: float
    iterations: int | None
    violation: float
    kkt: KKT | None = None
    duals_estimated: bool = False


class WarmStart(NamedTuple):
    """A warm start: a primal guess and optional duals (a :class:`QPResult` works as well)."""

    x: Array
    y: Array | None = None
    z: Array | None = None
    z_box: Array | None = None


class _Raw(NamedTuple):
    """What a backend's ``_solve`` hands back to :meth:`QPSolver.solve`."""

    x: Array | None
    y: Array | None
    z: Array | None
    z_box: Array | None
    ok: bool
    status: str
    iterations: int | None
    obj: float | None = None
    #: every dual in the order of a :meth:`Problem.stacked` problem's rows ``[bounds; G; A]`` (if the backend has it)
    duals: Array | None = None


def _as_warm(warm_start: WarmStart | QPResult | ArrayLike | None, n: int) -> WarmStart | None:
    if warm_start is None:
        return None
    if isinstance(warm_start, WarmStart | QPResult):
        x = np.asarray(warm_start.x, dtype=float)
        ws = WarmStart(x, warm_start.y, warm_start.z, warm_start.z_box)
    else:
        ws = WarmStart(np.asarray(warm_start, dtype=float))
    if ws.x.shape != (n,) or not np.all(np.isfinite(ws.x)):
        raise ShapeError(f"warm_start.x must be a finite vector of shape ({n},), got shape {ws.x.shape}")
    return ws
