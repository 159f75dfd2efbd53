r"""The one core of each computed-torque law: its motion and force targets (seed Part II eqs 30-32, Part III eqs 43-44).

The torque-level laws (:class:`~qphybrid.laws.HybridComputedTorque`,
:class:`~qphybrid.laws.CooperativeComputedTorque`) and their acceleration-level forms
(:class:`~qphybrid.laws.SurfaceAccelerationLaw`, :class:`~qphybrid.laws.CooperativeAccelerationLaw`)
compute their targets here, once:

    xdd_t* = xdd_td - k_v ed_t - k_p e_t                       (Part II eq 32, Part III eq 43)
    F*     = F_d - k_f e_F,   e_F = int (F - F_d) dt            (Part II eqs 30b-31, Part III eq 44)

with ``F = lambda`` (one arm on a surface) or ``F = F_cl = [f_cl; lambda]`` (Part III eq 33).
The torque-level laws add ``T = J^T (M xdd* + C xd + G + E_f F*)`` in their constraint space;
the acceleration-level forms hand the targets to the QP as they are.

The integral advances in sampled time (:class:`~qphybrid.laws.tasks.SampledStates`): by ``dt``
times the error measured at the call, the first call at the initial value.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formulations.errors import ParameterError
from formulations.jit import kernel
from qphybrid._checks import new_tuple
from qphybrid.laws.tasks import DesiredVector, SampledStates, TangentErrors, diagonal_gain

Vector = NDArray[np.float64]
Target = ArrayLike | Callable[[float], ArrayLike]

__all__ = ["CooperativeForces", "ForceMotionTargets", "Targets", "cooperative_forces"]


class Targets(NamedTuple):
    """One evaluation: ``xdd_t`` the commanded tangent acceleration; ``force_d`` the desired force,
    ``e_force = force - force_d``, ``e_integral`` its integral, ``force_star = force_d - k_f e_integral``."""

    xdd_t: Vector
    force_d: Vector
    e_force: Vector
    e_integral: Vector
    force_star: Vector


class ForceMotionTargets:
    """The targets of a computed-torque law: tangent gains ``k_p, k_v`` (size ``n_t``), force gain ``k_f`` (``n_f``).

    ``force_d`` is a :class:`~qphybrid.laws.tasks.DesiredVector` of ``n_f`` entries (or a
    callable giving them, for Part III's ``[f_cl,d; lambda_d]``); ``e0`` the initial integral.
    """

    def __init__(self, who: str, n_t: int, n_f: int, *, k_p: ArrayLike, k_v: ArrayLike, k_f: ArrayLike, e0: Vector):
        #: ``[k_p; k_v; k_f]`` in one array; :attr:`k_p`, :attr:`k_v`, :attr:`k_f` are views of it
        self.gains = np.concatenate(
            (diagonal_gain(k_p, n_t, "k_p"), diagonal_gain(k_v, n_t, "k_v"), diagonal_gain(k_f, n_f, "k_f"))
        )
        self.k_p, self.k_v, self.k_f = self.gains[:n_t], self.gains[n_t : 2 * n_t], self.gains[2 * n_t :]
        self.states = SampledStates(who, {"e_F": np.asarray(e0, dtype=float)})

    def __call__(self, t: float, err: TangentErrors, force: Vector, force_d: Vector) -> Targets:
        """The targets at ``t`` from the tangent errors and the measured and desired forces (advances ``e_F``)."""
        dt, st = self.states.base(t)
        xdd_t = np.empty(err.xdd_td.shape[0])
        forces = np.empty((3, force.shape[0]))  # e_F, its integral, F*
        _targets(
            err.xdd_td,
            err.ed_t,
            err.e_t,
            self.k_v,
            self.k_p,
            force,
            force_d,
            st["e_F"],
            dt or 0.0,
            self.k_f,
            xdd_t,
            forces,
        )
        self.states.accept(t, {"e_F": forces[1]})
        return new_tuple(Targets, (xdd_t, force_d, forces[0], forces[1], forces[2]))

    def reset(self) -> None:
        """The integral back to its initial value."""
        self.states.reset()


@kernel
def _targets(
    xdd_td: Vector,
    ed_t: Vector,
    e_t: Vector,
    k_v: Vector,
    k_p: Vector,
    force: Vector,
    force_d: Vector,
    e_prev: Vector,
    dt: float,
    k_f: Vector,
    xdd_t: Vector,
    forces: NDArray[np.float64],
) -> None:
    """``xdd_t*`` into ``xdd_t``, and ``e_F``, its integral advanced by ``dt`` and ``F*`` into the rows of ``forces``
    (the module's two laws; compiled)."""
    for i in range(xdd_td.shape[0]):
        xdd_t[i] = xdd_td[i] - k_v[i] * ed_t[i] - k_p[i] * e_t[i]
    for i in range(force.shape[0]):
        e = force[i] - force_d[i]
        forces[0, i] = e
        forces[1, i] = e_prev[i] + dt * e
        forces[2, i] = force_d[i] - k_f[i] * forces[1, i]


class CooperativeForces(NamedTuple):
    """The desired forces of a Part III law: ``lambda_d`` (with a surface) and the internal force,
    as ``f_cl_d`` in the coordinates of ``S`` or as a stacked wrench ``F_int_d`` (one of them is None)."""

    lambda_d: DesiredVector | None
    f_cl_d: DesiredVector | None
    F_int_d: DesiredVector | None


def cooperative_forces(
    who: str, m: int, m_c: int, n_rows: int, lambda_d: Target | None, f_cl_d: Target | None, F_int_d: Target | None
) -> CooperativeForces:
    """Check and wrap the desired forces of a Part III law (``m`` surfaces, ``m_c`` internal coordinates)."""
    if m == 1:
        if lambda_d is None:
            raise ParameterError(f"{who}: the object touches a surface; pass lambda_d (desired normal force, N)")
        lam = DesiredVector(lambda_d, 1, "lambda_d")
    else:
        if lambda_d is not None:
            raise ParameterError(f"{who}: lambda_d given but the assembly has no surface contact (m = 0)")
        lam = None
    if f_cl_d is not None and F_int_d is not None:
        raise ParameterError(f"{who}: give the desired internal force as f_cl_d or as F_int_d, not both")
    if F_int_d is not None:
        return CooperativeForces(lam, None, DesiredVector(F_int_d, n_rows, "F_int_d"))
    f_cl = DesiredVector(np.zeros(m_c) if f_cl_d is None else f_cl_d, m_c, "f_cl_d")
    return CooperativeForces(lam, f_cl, None)
