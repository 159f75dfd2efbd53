r"""Limits of the per-step QP: rows ``lo <= L y <= hi`` on one block of ``x = [qdd, tau, lam]``.

- :class:`TorqueBox`: ``tau_min <= tau <= tau_max``, hard (the default) or soft;
- :class:`Unilateral`: rigid surfaces only push, ``lam_s >= 0`` (soft);
- :class:`FrictionPyramid`: the force of each point grasp inside a pyramid around the
  inward normal (soft);
- :class:`InternalForceLimit`: ``lower <= P_W F_s <= upper`` on the internal wrench (soft).

A soft limit gets one slack per row with the cost ``w_l s + w_q s^2 / 2``: the linear weight
makes the penalty exact (the row holds whenever its multiplier would stay below ``w_l``),
and the QP stays feasible whatever the demand (``docs/qp.md``, "Limits").
"""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

import numpy as np
from numpy.typing import NDArray

from qphybrid.terms.base import Shape, Term

if TYPE_CHECKING:
    from qphybrid.assembler import Writer
    from qphybrid.command import Command, InternalForceBounds
    from qphybrid.command import FrictionPyramid as FrictionSpec
    from qphybrid.context import StepContext
    from qphybrid.qp import HybridQP

Array = NDArray[np.float64]
IntArray = NDArray[np.intp]

__all__ = ["FrictionPyramid", "InternalForceLimit", "TorqueBox", "Unilateral"]


class TorqueBox(Term):
    """``tau_min <= tau <= tau_max`` on the actuated joints (``soft``: with a slack per joint)."""

    def __init__(self, lower: Array, upper: Array, *, soft: bool = False) -> None:
        self.lower, self.upper, self.soft = lower, upper, soft
        self.name = "torque_limits"

    def shape(self, qp: HybridQP, command: Command) -> Shape:
        n = self.lower.size
        return Shape(ineq=2 * n, soft=n) if self.soft else Shape(ineq=n)

    def fill(self, w: Writer, ctx: StepContext, command: Command) -> None:
        w.ineq_tau(None, self.lower, self.upper)


class Unilateral(Term):
    """``lam_k >= 0`` for every rigid surface contact (the surface pushes, never pulls), soft."""

    name = "unilateral"
    fills = False

    def __init__(self, qp: HybridQP) -> None:
        n = qp.n_surf
        self.L = np.zeros((n, qp.nc))
        self.L[np.arange(n), qp.surface_rows] = 1.0

    def shape(self, qp: HybridQP, command: Command) -> Shape:
        n = self.L.shape[0]
        return Shape(ineq=n, soft=n)

    def prepare(self, w: Writer) -> None:
        """The rows are constant: written once per layout."""
        w.ineq_lam(self.L, 0.0, None)

    def fill(self, w: Writer, ctx: StepContext, command: Command) -> None:
        """Nothing changes with the state (:meth:`prepare` wrote the rows)."""


class FrictionPyramid(Term):
    """``|f . t_k| <= mu f . n`` and ``f . n >= 0`` on every point grasp, soft (see :class:`~qphybrid.FrictionPyramid`).

    ``n`` is the inward normal, minus the grasp frame's z axis (its x axis in planar scenes).
    """

    name = "friction"

    def __init__(self, qp: HybridQP, spec: FrictionSpec) -> None:
        self.mu = spec.mu
        self.planar = qp.assembly.planar
        self.blocks = [b for b in qp.grasp_blocks if b.kind == "point"]
        self.per = 3 if self.planar else 5
        self.L = np.zeros((self.per * len(self.blocks), qp.nc))

    def shape(self, qp: HybridQP, command: Command) -> Shape:
        n = self.L.shape[0]
        return Shape(ineq=n, soft=n)

    def fill(self, w: Writer, ctx: StepContext, command: Command) -> None:
        mu, L, r = self.mu, self.L, 0
        for blk in self.blocks:
            R = ctx.frame_placement(blk.frame_a).rotation
            cols = slice(blk.rows.start, blk.rows.stop)
            if self.planar:  # outward normal: the grasp frame's x axis
                n = -R[:2, 0]
                t = np.array([-n[1], n[0]])
                rows = np.array([t - mu * n, -t - mu * n, -n])
            else:  # outward normal: the grasp frame's z axis; n points into the object
                n, t1, t2 = -R[:, 2], R[:, 0], R[:, 1]
                rows = np.array([t1 - mu * n, -t1 - mu * n, t2 - mu * n, -t2 - mu * n, -n])
            L[r : r + self.per, cols] = rows
            r += self.per
        w.ineq_lam(L, None, 0.0)


class InternalForceLimit(Term):
    """``lower <= P_W F_s <= upper`` for the finite entries of the bounds, soft."""

    name = "internal_force"

    def __init__(self, qp: HybridQP, bounds: InternalForceBounds) -> None:
        self.hi = np.flatnonzero(np.isfinite(bounds.upper))
        self.lo = np.flatnonzero(np.isfinite(bounds.lower))
        self.h = np.concatenate([bounds.upper[self.hi], -bounds.lower[self.lo]])
        self.rows = qp.grasp_rows
        self.W_int = qp.W_int
        self.L = np.zeros((self.h.size, qp.nc))

    @property
    def size(self) -> int:
        """The number of rows (finite bounds)."""
        return int(self.h.size)

    def shape(self, qp: HybridQP, command: Command) -> Shape:
        return Shape(ineq=self.size, soft=self.size)

    def fill(self, w: Writer, ctx: StepContext, command: Command) -> None:
        P = ctx.internal_projector(self.W_int)
        k = self.hi.size
        L = self.L
        L[:k, self.rows] = P[self.hi]
        L[k:, self.rows] = -cast(Array, P[self.lo])
        w.ineq_lam(L, None, self.h)
