"""The PD baseline of seed Part I section 5 (Figs 37-40).

The seed compares its laws with "the PD controller (T = k_p e + k_v ed) ...
control gains being the same (k_p = 400, k_v = 200)" (line 832).  Decisions:

- **Sign.**  With the seed's ``e = q - q_d`` (section 2.2) the printed
  ``T = k_p e + k_v ed`` is positive feedback and diverges; the baseline is
  the stabilizing ``T = -k_p e - k_v ed``.
- **No gravity compensation** by default: the seed's formula has no model
  term.  ``gravity_compensation=True`` adds ``G_0(q)`` of the nominal model
  (PD plus gravity compensation) for users who want that baseline instead.
- **"Control gains being the same"**: ``k_v = k_u = 200`` and
  ``k_p = k_u mu = 400``, i.e. exactly the feedback ``-k_u e_s`` of the robust
  laws.  The PD baseline is therefore the seed's laws without the
  model-based part and without ``T_rob``; its record reports
  ``e_s = ed + (k_p / k_v) e`` (so ``T = -k_v e_s``), ``T_nom`` the PD torque
  and ``T_rob = 0``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from formulations._checks import positive
from formulations.dynamics import gravity
from formulations.errors import ShapeError
from formulations.jit import kernel
from qphybrid.laws.joint_space import JointSpaceController, LawSignals, Vector, arm_dimension
from qphybrid.laws.trajectory import Trajectory, require_trajectory

__all__ = ["PDLaw"]


@kernel
def _pd(
    q: Vector, qd: Vector, q_d: Vector, qd_d: Vector, k_p: float, k_v: float
) -> tuple[Vector, Vector, Vector, Vector]:
    """``(e, ed, e_s, T)``: ``T = -k_p e - k_v ed`` (line 832, module notes), ``e_s = ed + (k_p / k_v) e``."""
    n = q.shape[0]
    e = np.empty(n)
    ed = np.empty(n)
    e_s = np.empty(n)
    T = np.empty(n)
    for i in range(n):
        e[i] = q[i] - q_d[i]
        ed[i] = qd[i] - qd_d[i]
        T[i] = -k_p * e[i] - k_v * ed[i]
        e_s[i] = ed[i] + (k_p / k_v) * e[i]
    return e, ed, e_s, T


class PDLaw(JointSpaceController):
    """``T = -k_p (q - q_d) - k_v (qd - qd_d)`` [``+ G_0(q)``]: the seed's PD baseline (line 832).

    ``model`` is the nominal model (its ``nv``; ``G_0`` if
    ``gravity_compensation``); the trajectory needs ``q_d`` and ``qd_d`` only.
    ``k_p, k_v > 0``; seed values ``k_p = 400, k_v = 200``.
    """

    def __init__(
        self,
        model: pin.Model,
        trajectory: Trajectory,
        *,
        k_p: float,
        k_v: float,
        gravity_compensation: bool = False,
    ) -> None:
        super().__init__()
        self.nv = arm_dimension(model, "PDLaw")
        self.trajectory = require_trajectory(trajectory, self.nv, 1, "PDLaw")
        self.k_p = positive(k_p, "k_p")
        self.k_v = positive(k_v, "k_v")
        self.gravity_compensation = bool(gravity_compensation)
        self.model = pin.Model(model)
        self.data = self.model.createData()

    def _evaluate(self, t: float, q: Vector, qd: Vector) -> LawSignals:
        p = self.trajectory(t)
        qd_d = p.qd if p.qd is not None else np.zeros(self.nv)
        if not p.q.shape == qd_d.shape == q.shape:  # the kernel does not check its bounds
            raise ShapeError(f"PDLaw: the trajectory returned shapes {p.q.shape}, {qd_d.shape}")
        e, ed, e_s, T = _pd(q, qd, p.q, qd_d, self.k_p, self.k_v)
        if self.gravity_compensation:
            T = T + gravity(self.model, self.data, q)
        return LawSignals(t, e, ed, e_s, T, np.zeros(self.nv), T.copy())
