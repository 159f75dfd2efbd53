r"""What makes the per-step QP's objective definite without moving its solution (``docs/qp.md``, "Regularization").

The objective is only positive semi-definite: nothing fixes the self-motion of a redundant arm,
and nothing but the equalities fixes some multipliers.  :class:`Regularization`, the last term,
adds two pieces that leave the minimizer where it is:

1. ``eps |N_i^T qdd_i|^2`` for each arm ``i``, ``N_i`` spanning the null space of the arm's rows
   of ``J_c`` stacked with its columns of every motion task: directions that change neither a
   constraint nor a task, along which the objective and the constraints are constant.  It picks
   the minimizer with ``N^T qdd = 0`` (no self-motion).  Not needed when a torque term (a target,
   or the ``"torque"`` metric) or joint tasks on every arm joint fix everything; likewise
   ``eps |lam_k|^2`` only for surface contacts on an arm when no ``lam*`` fixes them.
2. ``rho |A z - b|^2`` over the equalities (an augmented-Lagrangian term): zero, with zero
   gradient, on the feasible set, and definite along every direction the equalities fix.  Left
   out when ``P`` is definite without it, which keeps ``P`` constant for DAQP.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

import numpy as np
from numpy.typing import NDArray

from formulations.jit import kernel
from qphybrid.terms.base import Shape, Term
from qphybrid.terms.forces import SurfaceForce
from qphybrid.terms.motion import MotionTask, arm_columns
from qphybrid.terms.torques import TorqueCost

if TYPE_CHECKING:
    from qphybrid.assembler import Layout, Writer
    from qphybrid.command import Command
    from qphybrid.context import StepContext
    from qphybrid.qp import HybridQP

Array = NDArray[np.float64]
IntArray = NDArray[np.intp]

__all__ = ["Regularization"]


@kernel
def _null_space_cost(P: Array, D: Array, c0: int, free: NDArray[np.bool_], eps: float) -> None:
    """``P[idx, idx] += 2 eps N N^T`` for one arm (compiled; piece 1 of the module docstring, ``docs/qp.md``).

    The arm's columns are ``c0, c0 + 1, ...`` of ``D`` (``J_c`` stacked with the dense task rows),
    ``idx`` those with ``free`` set; ``N`` spans the null space of ``D``'s non-zero rows on them
    (the identity when every row is zero; nothing when they have full column rank: rank by
    ``s > 1e-9 s_max``).
    """
    n_free = 0
    for j in range(free.shape[0]):
        if free[j]:
            n_free += 1
    if n_free == 0:
        return
    idx = np.empty(n_free, dtype=np.intp)
    k = 0
    for j in range(free.shape[0]):
        if free[j]:
            idx[k] = c0 + j
            k += 1
    T = np.empty((D.shape[0], n_free))
    m = 0
    for r in range(D.shape[0]):
        nonzero = False
        for k in range(n_free):
            T[m, k] = D[r, idx[k]]
            nonzero = nonzero or T[m, k] != 0.0
        if nonzero:
            m += 1
    if m == 0:
        N = np.eye(n_free)
    else:
        _, sv, Vt = np.linalg.svd(T[:m], full_matrices=True)
        rank = 0
        for i in range(sv.shape[0]):
            if sv[i] > 1e-9 * sv[0]:
                rank += 1
        if rank >= n_free:
            return
        N = np.ascontiguousarray(Vt[rank:].T)
    c = 2.0 * eps
    for a in range(n_free):
        for b in range(n_free):
            acc = 0.0
            for r in range(N.shape[1]):
                acc += N[a, r] * N[b, r]
            P[idx[a], idx[b]] += c * acc


@kernel
def _augmented_cost(P: Array, q: Array, A: Array, b: Array, c: float) -> None:
    """``P += c A^T A`` and ``q -= c A^T b`` (compiled): ``c/2 |A z - b|^2``, piece 2 of the module docstring.

    ``A^T A`` is computed once per pair ``(i, j), i <= j``, so the added matrix is exactly symmetric.
    """
    m, n = A.shape
    for i in range(n):
        for j in range(i, n):
            acc = 0.0
            for r in range(m):
                acc += A[r, i] * A[r, j]
            P[i, j] += c * acc
            if j != i:
                P[j, i] += c * acc
        acc = 0.0
        for r in range(m):
            acc += A[r, i] * b[r]
        q[i] -= c * acc


class Regularization(Term):
    """The null-space and augmented-Lagrangian terms (module docstring); always the last term."""

    name = "regularization"

    def __init__(self, qp: HybridQP) -> None:
        self.qp = qp
        self.covered = np.zeros(qp.na, dtype=bool)
        #: the layout's soft joint tasks on arm joints (indices into the step's tasks), when its other
        #: tasks cannot change the decisions of :meth:`fill` (see :meth:`prepare`); else None
        self._diag: tuple[int, ...] | None = None
        #: the augmented term is needed when a joint task covers every arm joint (with :attr:`_diag`)
        self._augment = True
        #: a layout without motion tasks whose decisions are all fixed: whether the augmented term is needed
        self._fixed: bool | None = None

    def shape(self, qp: HybridQP, command: Command) -> Shape:
        return Shape()

    def prepare(self, w: Writer) -> None:
        """What :meth:`fill` decides from the layout alone.

        Once a soft joint task covers every arm joint, the null space is empty, and whether ``P``
        is definite depends on the layout alone when it has no other soft task and its surface
        forces (if any) are hard.  Without motion tasks (a torque-level law) everything is fixed
        when the null-space term is left out (a torque term, or no arm joint).
        """
        qp, lay = self.qp, w.layout
        tasks = [t for t in lay.terms if isinstance(t, MotionTask)]
        diag = tuple(t.index for t in tasks if t.kind == "diag")
        soft = any(t.kind.startswith("soft") for t in tasks)
        lam = [t for t in lay.terms if isinstance(t, SurfaceForce)]
        lam_soft = any(not t.hard for t in lam)
        if not tasks and not lam_soft:
            torque_term = qp.torque_scale is not None or any(isinstance(t, TorqueCost) and t.target for t in lay.terms)
            joints_covered = qp.na == 0
            if qp.weights.regularization > 0 and not (torque_term or joints_covered):
                return  # the null space of J_c, at each step
            lam_fixed = bool(lam) and qp.weights.augmented > 0
            self._fixed = self._needs_augmented(lay, joints_covered, False, lam_fixed)
            return
        if not diag or soft or lam_soft:
            return
        self._diag = diag
        self._augment = self._needs_augmented(lay, True, False, bool(lam) and qp.weights.augmented > 0)

    def _needs_augmented(self, lay: Layout, joints_covered: bool, zero_weight: bool, lam_fixed: bool) -> bool:
        """Whether the augmented-Lagrangian term is added: ``P`` would not be definite without it (module
        docstring), and the layout has equalities."""
        qp = self.qp
        definite = (
            qp.elim.reduced
            and joints_covered
            and not zero_weight
            and (qp.n_g == 0 or qp.W is not None)
            and (qp.n_surf == 0 or lam_fixed)
        )
        return qp.weights.augmented > 0 and lay.A.shape[0] > 0 and not definite

    def _augmented(self, w: Writer) -> None:
        """The augmented-Lagrangian term ``rho |A z - b|^2`` on the objective."""
        lay = w.layout
        _augmented_cost(w.P, w.q, lay.A, lay.b, 2.0 * self.qp.weights.augmented)

    def fill(self, w: Writer, ctx: StepContext, command: Command) -> None:
        fixed = self._fixed
        if fixed is not None:  # no motion task: decided by the layout
            if fixed:
                self._augmented(w)
            return
        diag = self._diag
        if diag is not None:  # the usual posture task: a positive scalar weight on every arm joint
            step_rows = self.qp._step_rows
            actuated = w.layout._actuated
            for i in diag:
                r, task = step_rows[i]
                wt = task.weight
                if r.columns is actuated and type(wt) is float and wt > 0:
                    if self._augment:
                        self._augmented(w)
                    return
        qp = self.qp
        weights = qp.weights
        covered = self.covered
        covered[:] = False
        all_joints = False  # a joint task with a positive weight on every arm joint (the usual posture task)
        zero_weight = False
        dense: list[Array] = []
        for rows, task in qp._step_rows:
            wt = task.weight
            if rows.J is None and arm_columns(cast(IntArray, rows.columns), qp.na):
                cols = cast(IntArray, rows.columns)
                if task.hard:
                    covered[cols] = True
                elif isinstance(wt, np.ndarray):
                    covered[cols[wt > 0]] = True
                elif wt > 0:
                    if cols.size == qp.na and w.layout.arm_block(cols):
                        all_joints = True
                    else:
                        covered[cols] = True
                continue
            if rows.J is not None:
                dense.append(rows.J)
            if not task.hard and not (np.all(wt > 0) if isinstance(wt, np.ndarray) else wt > 0):
                zero_weight = True
        lam_fixed = False  # a cost with curvature on every surface force (soft, or hard with its penalty)
        if command.lam is not None:
            if command.lam_hard:
                lam_fixed = weights.augmented > 0
            else:
                wl = command.lam_weight
                lam_fixed = bool((wl > 0).all()) if isinstance(wl, np.ndarray) else wl > 0
        torque_term = command.tau is not None or qp.torque_scale is not None
        joints_covered = all_joints or bool(covered.all())
        eps = weights.regularization
        if eps > 0 and not (torque_term or joints_covered):
            self._null_space(w.P, ctx.J, dense, eps)
            if qp.arm_surface.size and command.lam is None:
                idx = qp.elim.lam.start + qp.surface_rows[qp.arm_surface]
                w.P[idx, idx] += 2.0 * eps
        if self._needs_augmented(w.layout, joints_covered, zero_weight, lam_fixed):
            self._augmented(w)

    def _null_space(self, P: Array, J: Array, dense: list[Array], eps: float) -> None:
        """``2 eps N_i N_i^T`` on each arm's free joints (``covered`` joints are left out)."""
        covered = self.covered
        D = np.concatenate([J, *dense], axis=0) if dense else J
        if D.dtype != np.float64:
            D = D.astype(np.float64)
        for cols in self.qp.arm_cols:
            _null_space_cost(P, D, cols.start, ~covered[cols], eps)
