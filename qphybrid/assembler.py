r"""The assembler of the per-step QP: one preallocated problem per command structure, filled by the terms.

For each structure (which terms, how many rows each: :meth:`~qphybrid.terms.base.Term.shape`)
a :class:`Layout` allocates the problem once (:meth:`qphybrid.solvers.Problem.stacked`,
the zero-copy DAQP layout) and gives every term a :class:`Writer` over its own rows.
Each step the base objective (slack costs, constant Hessians) is restored, every term
writes its rows through its writer, and the problem goes to the persistent solver.

The decision vector is ``z = [core | slacks | residuals]``: the elimination's core
variables (:class:`~qphybrid.elimination.Elimination`), one slack per soft limit row group,
and the residual variables of soft motion tasks.  Equality rows: the dynamics rows the
elimination keeps, then each term's.  Inequality rows: each term's, then ``s >= 0``
(general rows: cheaper for DAQP than simple bounds on every variable).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, cast

import numpy as np
from numpy.typing import NDArray

from formulations.jit import kernel
from qphybrid.elimination import Elimination
from qphybrid.problem import Problem
from qphybrid.terms.base import Shape, Term

if TYPE_CHECKING:
    from qphybrid.command import Command

Array = NDArray[np.float64]
IntArray = NDArray[np.intp]

__all__ = ["Layout", "Writer"]

_NO_BOX = (object(), object())  # no torque box checked yet (matches no bounds)


@kernel
def _shifted_sides(lo: Array, hi: Array, shift: Array, hl: Array, h: Array) -> None:
    """``hl = lo + shift``, ``h = hi + shift`` (compiled): the sides of hard rows (:meth:`Writer._bounds`)."""
    for i in range(shift.shape[0]):
        hl[i] = lo[i] + shift[i]
        h[i] = hi[i] + shift[i]


@kernel
def _arm_cost(diag: Array, q: Array, w2: float, target: Array) -> None:
    """``diag[:k] += w2``, ``q[:k] -= w2 target`` (compiled): ``weight |qdd_a - target|^2`` on the arm block.

    The arm accelerations are the first columns of ``z`` (:meth:`Writer.cost_columns`, ``w2 = 2 weight``).
    """
    for i in range(target.shape[0]):
        diag[i] += w2
        q[i] -= w2 * target[i]


@kernel
def _restore(P: Array, P_base: Array, q: Array, q_base: Array) -> None:
    """``P[:] = P_base``, ``q[:] = q_base`` (compiled, one call): the base objective of a step."""
    for i in range(P.shape[0]):
        for j in range(P.shape[1]):
            P[i, j] = P_base[i, j]
    for i in range(q.shape[0]):
        q[i] = q_base[i]


class Writer:
    """A term's view of the problem: its equality and inequality rows, its slacks and residual variables.

    Every method writes rows on one block of ``x = [qdd, tau, lam]`` and maps them onto
    ``z`` through the elimination.  Inequalities are ``lo <= L y <= hi`` (``None``: no side);
    a soft writer turns them into one-sided rows ``g^T z - s <= h`` with the term's slacks.
    """

    __slots__ = (
        "A",
        "Az",
        "G",
        "Gz",
        "P",
        "_box",
        "b",
        "diag",
        "e",
        "elim",
        "h",
        "hl",
        "ineq_rows",
        "layout",
        "q",
        "shape",
        "slacks",
        "soft",
        "term",
    )

    def __init__(self, layout: Layout, term: Term, shape: Shape, eq: slice, ineq: slice, slacks: slice, e: slice):
        prob = layout.problem
        nz0 = layout.nz0
        self.layout, self.term, self.shape, self.elim = layout, term, shape, layout.elim
        self.P, self.q, self.diag = prob.P, prob.q, layout.diag
        A, b = layout.A, layout.b
        self.A, self.b, self.Az = A[eq], b[eq], A[eq, :nz0]
        self.G, self.h, self.hl, self.Gz = layout.G[ineq], layout.h[ineq], layout.hl[ineq], layout.G[ineq, :nz0]
        self.ineq_rows, self.slacks, self.e = ineq, slacks, e
        self.soft = shape.soft > 0
        #: the bounds of the last hard torque box (:meth:`ineq_tau`): float vectors of this writer's size
        self._box: tuple[Any, Any] = _NO_BOX

    # ------------------------------------------------------------------ equalities
    def eq_qdd(
        self, L: Array, b: Array, *, object_only: bool = False, rows: slice | None = None, negate: bool = False
    ) -> None:
        """Rows ``L qdd = b`` (``L`` is ``k x nv``); ``rows`` picks part of this term's equalities.

        ``b`` may be this writer's own :attr:`b` (a term that wrote its right-hand side there);
        ``negate``: the rows are ``L qdd = -b``.
        """
        if rows is None and type(b) is np.ndarray and b is not self.b:  # b copied (or negated) by the mapping
            self.elim.qdd_rows_from(L, self.Az, self.b, b, -1.0 if negate else 1.0, object_only=object_only)
            return
        Az, bb = (self.Az, self.b) if rows is None else (self.Az[rows], self.b[rows])
        if negate:
            np.negative(b, out=bb)
        elif b is not bb:
            bb[:] = b
        self.elim.qdd_rows(L, Az, bb, object_only=object_only)

    def eq_columns(self, cols: IntArray, b: Array, *, rows: slice | None = None) -> None:
        """Rows ``z[cols] = b`` (``cols`` are columns of ``z``: arm accelerations or ``lam`` entries)."""
        Az, bb = (self.Az, self.b) if rows is None else (self.Az[rows], self.b[rows])
        Az[:] = 0.0
        Az[np.arange(cols.size), cols] = 1.0
        bb[:] = b

    # ------------------------------------------------------------------ inequalities
    def _bounds(self, lo: Array | float | None, hi: Array | float | None, shift: Array | float) -> None:
        """Sides of the rows just written (``shift = -L y_0`` from the elimination).

        Hard rows are two-sided, ``lo + shift <= g^T z <= hi + shift``.  Soft rows are one-sided
        with their slack: ``g^T z - s <= hi + shift`` and ``-g^T z - s <= -(lo + shift)``.
        """
        if not self.soft:
            if (
                isinstance(lo, np.ndarray)
                and isinstance(hi, np.ndarray)
                and isinstance(shift, np.ndarray)
                and lo.shape == hi.shape == shift.shape == self.h.shape
            ):
                _shifted_sides(lo, hi, shift, self.hl, self.h)  # e.g. the torque box: one pass
                return
            if hi is None:
                self.h[:] = np.inf
            else:
                np.add(hi, shift, out=self.h)
            if lo is None:
                self.hl[:] = -np.inf
            else:
                np.add(lo, shift, out=self.hl)
            return
        k = self.Gz.shape[0] // 2
        if hi is not None and lo is not None:
            np.add(hi, shift, out=self.h[:k])
            np.negative(self.Gz[:k], out=self.Gz[k:])
            np.add(lo, shift, out=self.h[k:])
            np.negative(self.h[k:], out=self.h[k:])
        elif hi is not None:
            np.add(hi, shift, out=self.h)
        elif lo is not None:
            np.negative(self.Gz, out=self.Gz)
            np.add(lo, shift, out=self.h)
            np.negative(self.h, out=self.h)

    def _rows(self, two_sided: bool) -> Array:
        """The rows the mapping writes: all of them, or the first half of a soft two-sided limit."""
        return self.Gz[: self.Gz.shape[0] // 2] if self.soft and two_sided else self.Gz

    def ineq_tau(self, L: Array | None, lo: Array | float | None, hi: Array | float | None) -> None:
        """``lo <= L tau <= hi`` (``L=None``: the identity, e.g. the torque box)."""
        if L is None and lo is self._box[0] and hi is self._box[1]:  # the bounds of the last step, checked then
            self.elim.tau_box(self.Gz, lo, hi, self.hl, self.h)
            return
        if (
            L is None
            and not self.soft
            and isinstance(lo, np.ndarray)
            and isinstance(hi, np.ndarray)
            and lo.dtype == hi.dtype == np.float64
            and lo.shape == hi.shape == self.h.shape
        ):
            self.elim.tau_box(self.Gz, lo, hi, self.hl, self.h)  # the hard torque box: rows and sides in one pass
            self._box = (lo, hi)
            return
        Gz = self._rows(lo is not None and hi is not None)
        shift = np.zeros(Gz.shape[0])
        self.elim.tau_rows(L, Gz, shift)
        self._bounds(lo, hi, shift)

    def ineq_lam(self, L: Array, lo: Array | float | None, hi: Array | float | None) -> None:
        """``lo <= L lam <= hi`` (``L`` is ``k x n_c``)."""
        Gz = self._rows(lo is not None and hi is not None)
        Gz[:, self.elim.lam] = L
        self._bounds(lo, hi, 0.0)

    def ineq_qdd(self, L: Array, lo: Array | float | None, hi: Array | float | None) -> None:
        """``lo <= L qdd <= hi`` (``L`` is ``k x nv``)."""
        Gz = self._rows(lo is not None and hi is not None)
        shift = np.zeros(Gz.shape[0])
        self.elim.qdd_rows(L, Gz, shift)
        self._bounds(lo, hi, shift)

    def ineq_sides(self, lo: Array | float | None, hi: Array | float | None) -> None:
        """New sides for inequality rows written once in :meth:`~qphybrid.terms.base.Term.prepare`.

        Only for rows the elimination maps without a shift (rows on the arms' accelerations).
        """
        if self.soft and lo is not None and hi is not None:  # the coefficient rows stay as written
            k = self.Gz.shape[0] // 2
            self.h[:k] = hi
            np.negative(lo, out=self.h[k:])
            return
        self._bounds(lo, hi, 0.0)

    # ------------------------------------------------------------------ objectives
    def cost_qdd_rows(self, L: Array, b: Array, weight: float | Array, *, object_only: bool = False) -> None:
        """``weight |L qdd - b|^2`` as residual variables: rows ``L z - e = b``, ``2 weight`` on ``P``'s diagonal."""
        self.eq_qdd(L, b, object_only=object_only)
        self.diag[self.e] = 2.0 * weight

    def cost_columns(self, cols: IntArray, target: Array, weight: float | Array) -> None:
        """``weight |z[cols] - target|^2`` on columns of ``z`` (arm accelerations, ``lam`` entries)."""
        w2 = 2.0 * weight
        lay = self.layout
        if cols is lay._actuated or (cols.size == self.elim.na and lay.arm_block(cols)):
            if type(w2) is float and target.shape == cols.shape:  # the usual posture task: one pass
                _arm_cost(self.diag, self.q, w2, target)
                return
            self.diag[: cols.size] += w2
            self.q[: cols.size] -= w2 * target
            return
        self.P[cols, cols] += w2
        self.q[cols] -= w2 * target

    def cost_lam(self, H: Array | None, c: Array | None, rows: IntArray | None = None) -> None:
        """``1/2 lam^T H lam + c^T lam`` on ``lam`` (or on its entries ``rows``)."""
        sl = self.elim.lam
        if rows is None:
            if H is not None:
                self.P[sl, sl] += H
            if c is not None:
                self.q[sl] += c
            return
        idx = np.arange(sl.start, sl.stop)[rows]
        if H is not None:
            self.P[np.ix_(idx, idx)] += H
        if c is not None:
            self.q[idx] += c

    def cost_tau(self, weight: Array, linear: Array) -> None:
        """``sum weight_i tau_i^2 - 2 linear_i tau_i`` through ``tau = T_z z + t_0``.

        ``weight (tau - tau*)^2`` is ``linear = weight tau*`` (up to a constant).
        """
        nz0, elim = self.layout.nz0, self.elim
        if elim.full:
            ts = elim.tau
            self.diag[ts] += 2.0 * weight
            self.q[ts] -= 2.0 * linear
            return
        T, t0 = self.layout.tau_map()
        Tw = T * (2.0 * weight)[:, None]
        self.P[:nz0, :nz0] += T.T @ Tw
        self.q[:nz0] += Tw.T @ t0 - 2.0 * (T.T @ linear)

    def base_cost_lam(self, H: Array, rows: IntArray | None = None) -> None:
        """A constant Hessian on ``lam`` (or its entries ``rows``), written once per layout."""
        sl = self.elim.lam
        idx = np.arange(sl.start, sl.stop) if rows is None else np.arange(sl.start, sl.stop)[rows]
        self.layout.P_base[np.ix_(idx, idx)] += H


class Layout:
    """The preallocated problem of one command structure, and a writer per term (see the module docstring)."""

    def __init__(
        self,
        elim: Elimination,
        terms: list[Term],
        shapes: list[Shape],
        *,
        slack_weight: float,
        slack_linear: float,
    ) -> None:
        self.elim = elim
        self.terms = terms
        nz0 = elim.nz
        n_soft = sum(s.soft for s in shapes)
        n_res = sum(s.residual for s in shapes)
        n_eq = elim.n_dyn + sum(s.eq for s in shapes)
        n_in = sum(s.ineq for s in shapes) + n_soft
        nz = nz0 + n_soft + n_res
        self.nz0, self.n_soft, self.n_res, self.nz = nz0, n_soft, n_res, nz
        prob = Problem.stacked(nz, n_eq, n_in)
        self.problem = prob
        # a stacked problem has every block
        self.A, self.b = cast(Array, prob.A), cast(Array, prob.b)
        self.G, self.h, self.hl = cast(Array, prob.G), cast(Array, prob.h), cast(Array, prob.h_lower)
        self.diag = prob.P.reshape(-1)[:: nz + 1]  # a writable view of diag(P)
        self.P_base = np.zeros((nz, nz))
        self.q_base = np.zeros(nz)
        self.dyn_A, self.dyn_b = self.A[: elim.n_dyn], self.b[: elim.n_dyn]
        self.writers: list[Writer] = []
        #: ``(name, slice of the slacks relative to the first slack)`` per soft term
        self.soft_groups: list[tuple[str, slice]] = []
        r_eq, r_in, s0, e0 = elim.n_dyn, 0, nz0, nz0 + n_soft
        for term, sh in zip(terms, shapes, strict=True):
            eq = slice(r_eq, r_eq + sh.eq)
            ineq = slice(r_in, r_in + sh.ineq)
            slacks = slice(s0, s0 + sh.soft)
            e = slice(e0, e0 + sh.residual)
            w = Writer(self, term, sh, eq, ineq, slacks, e)
            if sh.residual:  # the rows L z - e = b: -I on the residual columns, fixed
                self.A[r_eq : r_eq + sh.residual, e] = -np.eye(sh.residual)
            if sh.soft:
                for i in range(sh.ineq):  # g^T z - s <= h: one-sided rows with their slack (or the shared one)
                    self.G[r_in + i, s0 + (0 if sh.shared else i % sh.soft)] = -1.0
                self.hl[ineq] = -np.inf
                self.soft_groups.append((term.name, slice(s0 - nz0, s0 - nz0 + sh.soft)))
            self.writers.append(w)
            term.prepare(w)
            r_eq, r_in, s0, e0 = r_eq + sh.eq, r_in + sh.ineq, s0 + sh.soft, e0 + sh.residual
        for k in range(n_soft):  # s >= 0
            self.G[r_in + k, nz0 + k] = -1.0
        self.h[r_in : r_in + n_soft] = 0.0
        s = slice(nz0, nz0 + n_soft)
        self.P_base[s, s] = slack_weight * np.eye(n_soft)
        self.q_base[s] = slack_linear
        self._tau_map: tuple[Array, Array] | None = None
        self._arm = np.arange(elim.na, dtype=np.intp)
        self._actuated = elim.ctx.joint_columns(None)  # the context's own array, the same object every step
        #: ``(name, columns of z)`` of each soft term's slacks (:attr:`soft_groups` moved by ``nz0``)
        self.slack_columns = [(name, slice(nz0 + sl.start, nz0 + sl.stop)) for name, sl in self.soft_groups]
        #: the columns of every slack (they are consecutive)
        self.slack_span = slice(nz0, nz0 + n_soft)
        # the terms' bound fill methods, paired with their writers once (a term whose rows are all written
        # by prepare has nothing to fill)
        self._fills = [(term.fill, w) for term, w in zip(terms, self.writers, strict=True) if term.fills]

    def arm_block(self, cols: IntArray) -> bool:
        """``cols`` are the arm accelerations ``0..n_act-1`` in order (the usual posture task)."""
        return cols is self._actuated or bool(np.array_equal(cols, self._arm))

    def tau_map(self) -> tuple[Array, Array]:
        """``(T_z, t_0)`` of this step (computed once per step by the first term that asks)."""
        if self._tau_map is None:
            self._tau_map = self.elim.tau_map()
        return self._tau_map

    def begin(self) -> None:
        """Start a step: the base objective, the elimination's dynamics rows."""
        prob = self.problem
        prob.P[:] = self.P_base
        prob.q[:] = self.q_base
        self._tau_map = None
        if self.elim.n_dyn:
            self.elim.dynamics_rows(self.dyn_A, self.dyn_b)

    def fill(self, ctx: Any, command: Command) -> None:
        """Every term's rows at this step."""
        for fill, w in self._fills:
            fill(w, ctx, command)

    def step(self, ctx: Any, command: Command) -> None:
        """:meth:`begin` then :meth:`fill`: the problem of this step."""
        prob = self.problem
        _restore(prob.P, self.P_base, prob.q, self.q_base)  # the same shapes: allocated together
        self._tau_map = None
        if self.elim.n_dyn:
            self.elim.dynamics_rows(self.dyn_A, self.dyn_b)
        for fill, w in self._fills:
            fill(w, ctx, command)
