r"""The self-motion of redundant arms, pinned exactly: hard rows ``N_i^T qdd_i = 0`` (``docs/qp.md``, "Redundancy").

A 7-DoF arm welded to an object keeps one direction of joint motion that moves no grasp: the
null space ``N_i`` of its columns of the closure Jacobian ``J_c``.  A load distribution holds
the arms' motion as the object's acceleration dictates, so :class:`SelfMotionTask` pins it:
``N_i^T qdd_i = 0`` for every arm, the minimum-norm joint accelerations that satisfy the
closure (the same choice the QP's null-space regularization makes, but as equalities, so that
no metric can trade self-motion for lower torques, and no penalty weight dwarfs the objective).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from qphybrid.tasks import AccelerationTask, TaskContext, TaskRows

Array = NDArray[np.float64]

__all__ = ["SelfMotionTask", "self_motion_basis"]

#: Singular values below this times the largest count as zero.
RANK_TOL = 1e-9


def self_motion_basis(J: Array) -> Array:
    """An orthonormal basis (columns) of ``null(J)``, rank-revealing (``k x 0`` when ``J`` has full column rank)."""
    n = J.shape[1]
    if J.shape[0] == 0 or not np.any(J):
        return np.eye(n)
    _, s, Vt = np.linalg.svd(J, full_matrices=True)
    rank = int(np.count_nonzero(s > RANK_TOL * s[0]))
    return np.asarray(Vt[rank:].T, dtype=float)


@dataclass(frozen=True, eq=False)
class SelfMotionTask(AccelerationTask):
    """``N_i^T qdd_i = 0`` for each arm ``i``, ``N_i`` spanning ``null(J_c[:, arm i])`` at the step's state.

    Hard by default.  :meth:`rows` says how many rows a state gives (0 for non-redundant arms:
    the grasps then fix every joint acceleration, and the task is not needed).
    """

    weight: float = 1.0
    hard: bool = True

    def rows(self, ctx: TaskContext) -> int:
        """How many self-motion directions the arms have at the state of ``ctx``."""
        return int(sum(self_motion_basis(ctx.J[:, ctx.assembly.arm_v[a.name]]).shape[1] for a in ctx.assembly.arms))

    def evaluate(self, ctx: TaskContext) -> TaskRows:
        asm = ctx.assembly
        blocks = []
        for arm in asm.arms:
            cols = asm.arm_v[arm.name]
            N = self_motion_basis(ctx.J[:, cols])
            if N.shape[1]:
                L = np.zeros((N.shape[1], ctx.nv))
                L[:, cols] = N.T
                blocks.append(L)
        J = np.vstack(blocks) if blocks else np.zeros((0, ctx.nv))
        return TaskRows(J, np.zeros(J.shape[0]))
