r"""Motion terms of the per-step QP: constraint consistency and the command's motion tasks.

- :class:`ConstraintConsistency`: ``J_c qdd = -J_c' qd - k_d J_c qd - k_p Phi(q)``, the closure
  constraints at the acceleration level (seed Part II eq 16, Part III eq 32) with optional
  Baumgarte terms (``docs/qp.md``, "Baumgarte").
- :class:`MotionTask`: one task of the :class:`~qphybrid.command.Command`,
  ``J qdd + J' qd = xdd*``, as equalities (``hard``), as residual rows with a constant
  weight (soft), or straight onto ``P``'s diagonal (a soft joint task on arm joints).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, cast

import numpy as np
from numpy.typing import NDArray

from formulations.errors import ShapeError
from formulations.jit import kernel
from qphybrid.terms.base import Shape, Term

if TYPE_CHECKING:
    from qphybrid.assembler import Writer
    from qphybrid.command import Command
    from qphybrid.context import StepContext
    from qphybrid.qp import HybridQP
    from qphybrid.tasks import AccelerationTask, TaskRows

Array = NDArray[np.float64]
IntArray = NDArray[np.intp]

__all__ = ["ConstraintConsistency", "MotionTask", "arm_columns", "task_kind"]


@kernel
def _consistency_rhs(drift: Array, J: Array, v: Array, phi: Array, kd: float, kp: float, out: Array) -> None:
    """``out = -J_c' qd - k_d J_c qd - k_p Phi`` (compiled; seed Part II eq 16, ``docs/qp.md``, "Baumgarte").

    A zero gain leaves its term out (``J_c qd`` is not computed for ``k_d = 0``, ``Phi`` not read for ``k_p = 0``).
    """
    n = J.shape[1]
    for i in range(out.shape[0]):
        r = -drift[i]
        if kd:
            acc = 0.0
            for j in range(n):
                acc += J[i, j] * v[j]
            r -= kd * acc
        if kp:
            r -= kp * phi[i]
        out[i] = r


class ConstraintConsistency(Term):
    """``J_c qdd = -(J_c' qd + k_d J_c qd + k_p Phi)`` over every closure constraint."""

    name = "constraints"

    def __init__(self, kp: float = 0.0, kd: float = 0.0) -> None:
        self.kp, self.kd = kp, kd

    def shape(self, qp: HybridQP, command: Command) -> Shape:
        return Shape(eq=qp.nc)

    def fill(self, w: Writer, ctx: StepContext, command: Command) -> None:
        if self.kd or self.kp:  # the rows' b, in place
            _consistency_rhs(ctx.drift, ctx.J, ctx.v, ctx.phi, self.kd, self.kp, w.b)
            w.eq_qdd(ctx.J, w.b)
        else:
            w.eq_qdd(ctx.J, ctx.drift, negate=True)


_ARM_COLUMNS: dict[int, tuple[IntArray, int, bool]] = {}


def arm_columns(cols: IntArray, n_arm: int) -> bool:
    """``cols`` are distinct arm joints (indices below ``n_arm``): a joint task the QP puts on ``z`` directly.

    Remembered per array object (a posture task passes the same index array every step).
    """
    hit = _ARM_COLUMNS.get(id(cols))
    if hit is not None and hit[0] is cols and hit[1] == n_arm:
        return hit[2]
    ok = bool(cols.size and int(cols.max()) < n_arm and np.unique(cols).size == cols.size)
    if not cols.flags.writeable:
        if len(_ARM_COLUMNS) > 64:
            _ARM_COLUMNS.clear()
        _ARM_COLUMNS[id(cols)] = (cols, n_arm, ok)
    return ok


def task_kind(rows: TaskRows, task: AccelerationTask, n_arm: int, nv: int) -> tuple[str, int]:
    """How a task's rows enter the QP: ``("diag"|"hard", k)`` for joint rows on arm joints, else
    ``("soft"|"hard", k)`` (``"-obj"`` appended when its Jacobian has object columns only)."""
    k = rows.b.size
    J = rows.J
    if J is None:
        if arm_columns(cast(IntArray, rows.columns), n_arm):
            return ("hard-cols", k) if task.hard else ("diag", 0)
        return ("hard", k) if task.hard else ("soft", k)
    if J.shape != (k, nv):
        raise ShapeError(f"{type(task).__name__} returned J of shape {J.shape}, expected ({k}, {nv})")
    if rows.object_only:
        return ("hard-obj", k) if task.hard else ("soft-obj", k)
    return ("hard", k) if task.hard else ("soft", k)


class MotionTask(Term):
    """Task ``index`` of the command (its rows evaluated this step by :class:`~qphybrid.qp.HybridQP`)."""

    name = "task"

    def __init__(self, index: int, kind: tuple[str, int], step_rows: list[Any], reduced: bool) -> None:
        self.index = index
        self.kind, self.k = kind
        self.step_rows = step_rows  # the QP's list of (TaskRows, task) of this step
        self.object_only = reduced and self.kind.endswith("-obj")
        # the kind's own fill, bound once (the kind is fixed for the layout)
        if self.kind == "diag":
            self.fill = self._fill_diag  # type: ignore[method-assign]
        elif self.kind in ("hard", "hard-obj"):
            self.fill = self._fill_hard  # type: ignore[method-assign]

    def shape(self, qp: HybridQP, command: Command) -> Shape:
        if self.kind == "diag":
            return Shape()
        if self.kind.startswith("soft"):
            return Shape(eq=self.k, residual=self.k)
        return Shape(eq=self.k)

    def _fill_diag(self, w: Writer, ctx: StepContext, command: Command) -> None:
        """:meth:`fill` of a ``"diag"`` task: its weight on ``P``'s diagonal."""
        rows, task = self.step_rows[self.index]
        w.cost_columns(rows.columns, rows.b, task.weight)

    def _fill_hard(self, w: Writer, ctx: StepContext, command: Command) -> None:
        """:meth:`fill` of a ``"hard"`` task with a Jacobian: its rows as equalities."""
        rows = self.step_rows[self.index][0]
        if rows.J is None:
            self._fill_any(w, ctx, command)
            return
        w.eq_qdd(rows.J, rows.b, object_only=self.object_only)

    def fill(self, w: Writer, ctx: StepContext, command: Command) -> None:
        self._fill_any(w, ctx, command)

    def _fill_any(self, w: Writer, ctx: StepContext, command: Command) -> None:
        rows, task = self.step_rows[self.index]
        kind = self.kind
        if kind == "diag":
            w.cost_columns(cast(IntArray, rows.columns), rows.b, task.weight)
            return
        if kind == "hard-cols":
            w.eq_columns(cast(IntArray, rows.columns), rows.b)
            return
        L = rows.J
        if L is None:  # joint rows that are not all arm joints: I[columns]
            cols = cast(IntArray, rows.columns)
            L = np.zeros((cols.size, ctx.nv))
            L[np.arange(cols.size), cols] = 1.0
        if kind.startswith("soft"):
            w.cost_qdd_rows(L, rows.b, task.weight, object_only=self.object_only)
        else:
            w.eq_qdd(L, rows.b, object_only=self.object_only)
