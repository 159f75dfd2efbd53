r"""Force terms of the per-step QP: surface-force targets, internal-wrench targets, load sharing.

- :class:`SurfaceForce`: ``lam_s = lam*`` (hard) or ``w |lam_s - lam*|^2``: the normal forces the
  law commands on the rigid surfaces (seed Part II eq 31, Part III eq 44).
- :class:`InternalForce`: ``w |P_W F_s - P_W f*|^2``, the commanded internal wrench ``S f_cl*``
  (seed Part III eq 28) in the load-sharing metric's sense.
- :class:`WrenchMetric`: ``w_ls (F_s - f*)^T W (F_s - f*)``, the load-sharing metric on the grasp
  wrenches (``"pinv"``: ``W = I``; ``"inertia"``: ``W = M_v^-1``; ``"weighted"``); its constrained
  minimizer is ``Q_W^+ F_o + f*`` (``docs/qp.md``, "Load sharing").
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from formulations.errors import ShapeError
from formulations.jit import kernel
from qphybrid._checks import _sized
from qphybrid.terms.base import Shape, Term

if TYPE_CHECKING:
    from qphybrid.assembler import Writer
    from qphybrid.command import Command
    from qphybrid.context import StepContext
    from qphybrid.qp import HybridQP

Array = NDArray[np.float64]
IntArray = NDArray[np.intp]

__all__ = ["InternalForce", "SurfaceForce", "WrenchMetric"]

_NONE = np.zeros((0, 0))  # an absent matrix of _internal_cost


@kernel
def _internal_cost(
    P: Array, q: Array, idx: IntArray, f: Array, Qp: Array, Q: Array, W: Array, c_ls: float, P_int: Array, c_int: float
) -> None:
    """The step's internal-wrench objective on ``lam``'s grasp entries ``idx`` (compiled; seed Part III eq 28).

    ``f* = f - Q_W^+ (Q_s f)`` (the internal part of the target), then ``q -= c_ls W f*`` (``W`` of
    size 0: none; the load-sharing metric recentred on ``f*``) and, for ``c_int > 0``,
    ``P += c_int P_W^T P_W`` and ``q -= c_int P_W^T f*`` (``w |P_W F_s - f*|^2``).
    """
    n = f.shape[0]
    m = Q.shape[0]
    fo = np.empty(m)
    for r in range(m):
        acc = 0.0
        for j in range(n):
            acc += Q[r, j] * f[j]
        fo[r] = acc
    fs = np.empty(n)
    for i in range(n):
        acc = 0.0
        for r in range(m):
            acc += Qp[i, r] * fo[r]
        fs[i] = f[i] - acc
    if W.shape[0]:
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += W[i, j] * fs[j]
            q[idx[i]] -= c_ls * acc
    if c_int > 0.0:
        for i in range(n):
            acc = 0.0
            for r in range(n):
                acc += P_int[r, i] * fs[r]
            q[idx[i]] -= c_int * acc
            for j in range(n):
                acc = 0.0
                for r in range(n):
                    acc += P_int[r, i] * P_int[r, j]
                P[idx[i], idx[j]] += c_int * acc


@kernel
def _surface_targets(b: Array, q: Array, cols: IntArray, c: float, lam_t: Array) -> None:
    """``b = lam*``, ``q[cols] -= c lam*`` (compiled): the hard surface forces ``lam_s = lam*`` (Part II eq 31).

    ``c = 2 rho`` (0: no augmented term), the gradient of ``rho |lam_s - lam*|^2`` (:meth:`SurfaceForce.prepare`).
    """
    for i in range(lam_t.shape[0]):
        b[i] = lam_t[i]
        if c != 0.0:
            q[cols[i]] -= c * lam_t[i]


class SurfaceForce(Term):
    """The command's surface normal forces ``lam*``: equalities with ``lam_hard``, else a weighted cost."""

    name = "surface_force"

    def __init__(self, qp: HybridQP, hard: bool) -> None:
        self.hard = hard
        self.n = qp.n_surf
        self.cols = qp.elim.lam.start + qp.surface_rows
        c = self.cols
        run = c.size > 0 and bool(np.array_equal(c, np.arange(c[0], c[0] + c.size)))
        self._cs: slice | IntArray = slice(int(c[0]), int(c[-1]) + 1) if run else c  # a view when contiguous
        self.rho = qp.weights.augmented
        self._c2 = 2.0 * self.rho if self.rho > 0 else 0.0
        self._ci = np.ascontiguousarray(c, dtype=np.intp)

    def shape(self, qp: HybridQP, command: Command) -> Shape:
        return Shape(eq=self.n if self.hard else 0)

    def prepare(self, w: Writer) -> None:
        """Hard: also ``rho |lam_s - lam*|^2``, zero with zero gradient where ``lam_s = lam*`` holds.

        It gives ``P`` curvature along the surface forces with a constant Hessian, so the
        augmented-Lagrangian term (which changes ``P`` every step) is not needed for them.
        """
        if self.hard:
            w.eq_columns(self.cols, np.zeros(self.n))  # the pattern is constant; fill writes the targets
            if self.rho > 0:
                w.base_cost_lam(2.0 * self.rho * np.eye(self.n), self.cols - w.elim.lam.start)

    def fill(self, w: Writer, ctx: StepContext, command: Command) -> None:
        lam_t = command.lam
        assert lam_t is not None  # the term exists only when the command has lam
        if lam_t.shape[0] != self.n:
            raise ShapeError(f"Command lam must have {self.n} entries (one per surface contact), got {lam_t.size}")
        if self.hard:
            if lam_t.dtype == np.float64 and lam_t.ndim == 1:  # the law's checked vector: one pass
                _surface_targets(w.b, w.q, self._ci, self._c2, lam_t)
                return
            w.b[:] = lam_t
            if self.rho > 0:
                w.q[self._cs] -= 2.0 * self.rho * lam_t
        else:
            w.cost_columns(self.cols, lam_t, command.lam_weight)


class WrenchMetric(Term):
    """``w_ls (F_s - f*)^T W (F_s - f*)`` on the grasp wrenches: a constant Hessian, a linear part per step."""

    name = "load_sharing"
    fills = False

    def __init__(self, qp: HybridQP, W: Array) -> None:
        self.W = W
        self.weight = qp.w_ls
        self.rows = qp.grasp_rows

    def shape(self, qp: HybridQP, command: Command) -> Shape:
        return Shape()

    def prepare(self, w: Writer) -> None:
        w.base_cost_lam(2.0 * self.weight * self.W, self.rows)

    def fill(self, w: Writer, ctx: StepContext, command: Command) -> None:
        """The linear part recentres the metric on the step's internal target (set by :class:`InternalForce`)."""


class InternalForce(Term):
    """``w |P_W F_s - P_W f*|^2`` with ``P_W`` the metric's internal projector at this step."""

    name = "internal_force_target"

    def __init__(self, qp: HybridQP) -> None:
        self.rows = qp.grasp_rows
        self.n_g = qp.n_g
        self.W_int = qp.W_int  # None: Moore-Penrose
        self.W = qp.W  # the wrench metric's W (None for "torque")
        self.w_ls = qp.w_ls
        self._idx: IntArray | None = None
        self._W = _NONE if self.W is None else self.W  # the kernel's arguments
        self._c_ls = 2.0 * self.w_ls

    def shape(self, qp: HybridQP, command: Command) -> Shape:
        return Shape()

    def fill(self, w: Writer, ctx: StepContext, command: Command) -> None:
        f = command.f_int
        assert f is not None  # the term exists only when the command has f_int
        if f.shape != (self.n_g,):
            _sized(f, self.n_g, "Command f_int (stacked grasp rows)")  # raises with the message
        wi = float(command.f_int_weight)
        if self._idx is None:
            self._idx = np.ascontiguousarray(np.arange(w.elim.lam.start, w.elim.lam.stop)[self.rows], dtype=np.intp)
        # f* = P_W f, the internal part; the load-sharing piece centred on it, (F - f*)^T W (F - f*); w |P_W F - f*|^2
        W_int = self.W_int
        _internal_cost(
            w.P,
            w.q,
            self._idx,
            np.asarray(f, dtype=float),
            ctx.generalized_inverse(W_int),
            ctx.grasp_matrix,
            self._W,
            self._c_ls,
            ctx.internal_projector(W_int) if wi > 0.0 else _NONE,
            2.0 * wi,
        )
