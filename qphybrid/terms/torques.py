r"""Torque terms of the per-step QP: the torque target of torque-level laws and the ``"torque"`` metric.

:class:`TorqueCost` is ``sum_i w_i (tau_i - tau*_i)^2 + w_ls sum_i (tau_i / tau_max,i)^2``: the
first part realizes a law given at torque level (seed Part I eq 2; Part II eqs 41, 57; Part III
eq 47), the second the ``"torque"`` load-sharing metric.  Both reach the decision variables
through ``tau = T_z z + t_0`` (:mod:`qphybrid.elimination`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from qphybrid._checks import _sized
from qphybrid.terms.base import Shape, Term

if TYPE_CHECKING:
    from qphybrid.assembler import Writer
    from qphybrid.command import Command
    from qphybrid.context import StepContext
    from qphybrid.qp import HybridQP

Array = NDArray[np.float64]

__all__ = ["TorqueCost"]


class TorqueCost(Term):
    """The torque target ``tau*`` of the command (if any) plus the ``"torque"`` metric (if chosen)."""

    name = "torque_cost"

    def __init__(self, qp: HybridQP, target: bool) -> None:
        self.na = qp.na
        self.target = target
        self.metric = None if qp.torque_scale is None else qp.w_ls * qp.torque_scale

    def shape(self, qp: HybridQP, command: Command) -> Shape:
        return Shape()

    def fill(self, w: Writer, ctx: StepContext, command: Command) -> None:
        weight = np.zeros(self.na)
        linear = np.zeros(self.na)
        if self.target:
            assert command.tau is not None  # this term targets tau only when the command has one
            tau_t = _sized(command.tau, self.na, "Command tau (actuated joints)")
            weight += np.asarray(command.tau_weight, dtype=float)
            linear += weight * tau_t
        if self.metric is not None:
            weight += self.metric
        w.cost_tau(weight, linear)
