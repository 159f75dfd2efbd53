r"""The acceleration of a point on an elastic surface, as one QP task: :class:`ElasticContactTask`.

An elastic surface (seed Part II eq 18, ``f = k_e x_f``) is no constraint of the QP: the point may
move into it, and its force is no QP variable.  The task asks for the point's penetration
acceleration ``xdd_f`` and its tangent accelerations ``xdd_t`` (the coordinates of
:class:`~qphybrid.laws.tangent.SurfaceTangentTask`):

    xdd_f = -(n^T (J_p qdd + a_p) + p'^T H p' / |grad phi|),     (penetration x_f = -phi / |grad phi|)
    xdd_t = T (J qdd + a) + (d/dt J_t) p',

with ``n`` the unit normal, ``J_p``, ``a_p`` the point's linear Jacobian and classical
acceleration at ``qdd = 0``, ``H`` the surface's Hessian (zero for a plane, where the first row is
exact).

The QP's nominal dynamics know nothing of the surface's push ``J_p^T n f`` on the arm, which
gives the arm the extra acceleration ``M^-1 J_p^T n f``.  So the task shifts its targets by what
that push does to its rows, ``J_task M^-1 J_p^T n f`` with the measured ``f``: the accelerations
the QP plans plus the push's are the targets.  (The torque the QP returns is then the torque that
realizes the targets against the measured force, as the seed's ``E_f f`` terms do at torque level,
Part II eq 57.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from formulations._linalg import spd_solve
from formulations.errors import ParameterError
from formulations.surfaces import Surface
from qphybrid.laws.tangent import SurfaceTangentTask, TaskLayout
from qphybrid.tasks import AccelerationTask, TaskContext, TaskRows

__all__ = ["ElasticContactTask"]

Vector = NDArray[np.float64]
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True, eq=False)
class ElasticContactTask(AccelerationTask):
    """``[xdd_f; xdd_t] = target`` for the point ``frame`` on the elastic ``surface`` (module docstring).

    ``target`` has ``1 + layout.dim`` entries, the penetration acceleration first (seed Part II
    eq 10's order ``x_w = [x_f; x_t]``); ``force`` is the measured normal force [N] whose push the
    targets account for.  Evaluated on the QP's data at the current state.
    """

    frame: str
    surface: Surface
    layout: TaskLayout
    target: Vector
    force: float = 0.0
    weight: float | Vector = 1.0
    hard: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.surface, Surface) or not self.surface.has_tangent:
            raise ParameterError(f"ElasticContactTask needs a surface with a tangent map phi_t, got {self.surface!r}")
        if self.target.shape != (1 + self.layout.dim,):
            raise ParameterError(
                f"ElasticContactTask target must have {1 + self.layout.dim} entries, got shape {self.target.shape}"
            )

    def evaluate(self, ctx: TaskContext) -> TaskRows:
        """The normal row and the tangent rows at the state of ``ctx``, targets shifted by the surface's push."""
        model, data = ctx.model, ctx.data
        tangent = SurfaceTangentTask(self.frame, self.surface, self.layout, self.target[1:])
        rows_t = tangent.evaluate(ctx)
        fid = ctx.frame_id(self.frame)
        J_p = pin.getFrameJacobian(model, data, fid, LWA)[:3]
        a_p = pin.getFrameClassicalAcceleration(model, data, fid, LWA).linear
        _, _, sp = ctx.surface_point(fid, self.surface)
        n = sp.normal
        assert rows_t.J is not None  # a frame task always has a Jacobian
        J = np.vstack((-(n @ J_p), rows_t.J))
        b = np.r_[self.target[0] + n @ a_p + sp.normal_drift, rows_t.b]
        if self.force != 0.0:
            b -= J @ spd_solve(ctx.M, J_p.T @ n * self.force)
        return TaskRows(J, b, None, False)
