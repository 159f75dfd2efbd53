r"""Seed Part II eqs 53-59 at the acceleration level, for any arm on an elastic surface: :class:`SurfaceImpedanceLaw`.

The adaptive hybrid impedance law (:class:`~qphybrid.laws.AdaptiveHybridImpedance`) computes a
torque ``J_w^T F`` and needs a square ``J_w``.  This form gives the same error dynamics as
accelerations of the contact point, which the QP realizes on any arm (7-DoF too, with the
controller's null-space posture).  The signals are the seed's (eq 10's order, normal first):

    e_f = f_d - f,   ebar_f = int e_f dt                                     (eq 53)
    xd_fr = k_b ebar_f,   xd_tr = xd_td - k_a e_t                            (eq 54)
    xbar_fs = xd_f - xd_fr,   x_ts = xd_t - xd_tr = ed_t + k_a e_t           (eq 55)

with ``f`` the measured force of the elastic surface (eq 18, ``f = k_e x_f``, plus the plant's
damper ``d_e xd_f``) and ``x_f`` the penetration.  Eq 57 gives, in the exact model,
``M_w xbar_ws' = -(C_w + k) xbar_ws + E_f (e_f + k_f ebar_f)`` (eq 60).  Dividing by the mass
and leaving out ``C_w`` (a choice of the closed loop, as the computed-torque form makes), the
commanded accelerations are

    xdd_f* = xdd_fr - k_s,f xbar_fs + k_g (e_f + k_f ebar_f),   xdd_fr = k_b e_f,
    xdd_t* = xdd_tr - k_s,t x_ts,                                 xdd_tr = xdd_td - k_a ed_t,

(``k_s`` plays ``k / m``, ``k_g`` plays ``1 / m``), realized by the QP as one hard
:class:`~qphybrid.laws.elastic_contact.ElasticContactTask`, which accounts for the surface's push.

Rates (exact realization, constant ``f_d``, ``x_td`` twice differentiable):

- tangent: ``x_ts' = -k_s,t x_ts`` and ``e_t' = -k_a e_t + x_ts``, so ``e_t`` has the poles
  ``-k_a`` and ``-k_s,t``: it vanishes at the slower of the two rates;
- normal: with ``f = k_e x_f + d_e xd_f``, ``E = ebar_f`` obeys ``p(s) E = 0`` with

      p(s) = s^3 + (k_s,f + d_e a_1) s^2 + (k_e a_1 + d_e c_0) s + k_e c_0,
      a_1 = k_b + k_g,   c_0 = k_s,f k_b + k_g k_f,

  and ``f -> f_d``, ``ebar_f -> 0``, ``x_f -> f_d / k_e`` at the rate of the slowest root.
  Without damping, poles ``-p_1, -p_2, -p_3`` follow from ``k_s,f = p_1 + p_2 + p_3``,
  ``k_e (k_b + k_g) = p_1 p_2 + p_1 p_3 + p_2 p_3``, ``k_e c_0 = p_1 p_2 p_3``.

Gain condition: by Routh-Hurwitz ``p`` is stable for every ``k_e > 0`` and ``d_e >= 0`` iff
``k_s,f > k_f`` (at ``d_e = 0``: ``k_s,f a_1 > c_0``).  This is the torque law's ``rho_min(k) >
k_f m`` (:mod:`qphybrid.laws.constraint_space`, module notes) with ``k = m k_s``: at the
acceleration level it needs no mass.  The law warns (:class:`~qphybrid.laws.GainConditionWarning`)
when ``k_s,f <= k_f``.  The feed-through ``k_g (e_f + ...)`` is what damps the normal loop: with
``k_g = 0``, ``p(s) = (s + k_s,f)(s^2 + k_e k_b)`` at ``d_e = 0``, an undamped oscillation.

Adaptation (eq 58): none.  The torque-level law adapts ``Theta_hat`` because its torque is built
from the regressor ``R_bar Theta_hat``; here the QP's nominal model turns the accelerations into
torques (``docs/architecture.md``, "Realizations"), so there is no estimate to adapt.  A model
error leaves an acceleration error on the rows; for a constant one, ``d_f`` on the normal row and
``d_t`` on the tangent rows, the force integral still brings ``f`` to ``f_d`` (``ebar_f`` settles
at ``-d_f / c_0`` instead of 0) and the tangent error settles at ``-d_t / (k_a k_s,t)``.  On
non-redundant arms with unknown parameters use :class:`~qphybrid.laws.AdaptiveHybridImpedance`.

Sampled time: ``ebar_f`` advances by ``dt`` times the error measured at the call (the first call
uses ``ebar_f0``), as :class:`~qphybrid.laws.AdaptiveHybridImpedance`.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from typing import ClassVar, Literal, NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from formulations._checks import as_vector, finite, positive
from formulations.assembly import Assembly
from formulations.errors import NonFiniteError, ParameterError
from qphybrid._checks import trusted
from qphybrid.context import StepContext
from qphybrid.laws.acceleration import own_kinematics
from qphybrid.laws.base import Demand, Law, check_same_model
from qphybrid.laws.constraint_space import GainConditionWarning
from qphybrid.laws.elastic_contact import ElasticContactTask
from qphybrid.laws.tangent import surface_contact, tangent_measurement
from qphybrid.laws.tasks import (
    DesiredVector,
    OrientationTrajectory,
    SampledStates,
    TangentTask,
    check_time,
    diagonal_gain,
)
from qphybrid.laws.trajectory import Trajectory

__all__ = ["ImpedanceSignals", "SurfaceImpedanceLaw"]

Vector = NDArray[np.float64]
Target = ArrayLike | Callable[[float], ArrayLike]


class ImpedanceSignals(NamedTuple):
    """One evaluation of :class:`SurfaceImpedanceLaw` at time ``t`` (eq 10's order: normal first).

    ``x_t, e_t, ed_t`` tangent coordinates and errors; ``x_f``, ``xd_f`` the penetration and its
    rate; ``force`` the measured ``f``, ``force_d`` ``f_d``, ``e_force = f_d - f`` (eq 53a),
    ``e_force_integral = ebar_f`` (eq 53b); ``xd_r = [xd_fr; xd_tr]`` (eq 54); ``sliding =
    [xbar_fs; x_ts]`` (eq 55); ``xdd_star`` the commanded ``[xdd_f*; xdd_t*]``.
    """

    t: float
    x_t: Vector
    e_t: Vector
    ed_t: Vector
    x_f: float
    xd_f: float
    force: float
    force_d: float
    e_force: float
    e_force_integral: float
    xd_r: Vector
    sliding: Vector
    xdd_star: Vector


class SurfaceImpedanceLaw(Law):
    """Part II eqs 53-57 at the acceleration level, one arm (redundant too) on an elastic surface (module docstring).

    Args:
        assembly: one arm, no object, with the elastic surface contact ``contact``.
        x_td: the desired tangent motion (twice differentiable), as :class:`~qphybrid.SurfaceAccelerationLaw`.
        f_d: the desired normal force [N] (a constant or ``t -> f_d``).
        k_s: ``k / m`` [1/s]: a scalar or ``1 + dim`` entries (normal first).
        k_a: the tangent reference gain of eq 54 [1/s] (``dim`` entries or a scalar).
        k_b: the normal reference gain of eq 54 [m/(N s)].
        k_g: the force feed-through gain, ``1 / m`` [1/kg].
        k_f: the force integral gain of eq 57 [1/s].
        contact, task, orientation: as :class:`~qphybrid.SurfaceAccelerationLaw`.
        ebar_f0: the initial force integral [N s].
    """

    realizations: ClassVar[tuple[str, ...]] = ("acceleration",)

    def __init__(
        self,
        assembly: Assembly,
        x_td: Trajectory,
        *,
        f_d: Target,
        k_s: ArrayLike,
        k_a: ArrayLike,
        k_b: float,
        k_g: float,
        k_f: float,
        contact: int = 0,
        task: Literal["planar point", "planar pose", "spatial pose"] | None = None,
        orientation: OrientationTrajectory | None = None,
        ebar_f0: float = 0.0,
    ) -> None:
        who = type(self).__name__
        sc = surface_contact(assembly, contact, task, who, elastic=True)
        self.assembly = assembly
        self.contact = contact
        self.surface, self.layout, self.frame_name, self.frame = sc
        self.data = assembly.create_data()
        dim = self.layout.dim
        self.task = TangentTask(x_td, self.layout.n_positions, self.layout.angular, orientation, who)
        self.f_d = DesiredVector(f_d, 1, "f_d")
        self.k_s = diagonal_gain(k_s, 1 + dim, "k_s")
        self.k_a = diagonal_gain(k_a, dim, "k_a")
        self.k_b = positive(k_b, "k_b")
        self.k_g = positive(k_g, "k_g")
        self.k_f = positive(k_f, "k_f")
        self.states = SampledStates(who, {"ebar_f": np.array([finite(ebar_f0, "ebar_f0")])})
        self._last: ImpedanceSignals | None = None
        if self.k_s[0] <= self.k_f:
            warnings.warn(
                f"{who}: k_s (normal) = {self.k_s[0]:g} <= k_f = {self.k_f:g}: the normal force loop on an elastic "
                "surface is unstable unless k_s > k_f (qphybrid.laws.impedance)",
                GainConditionWarning,
                stacklevel=2,
            )

    # ------------------------------------------------------------------ the law
    def _evaluate(self, t: float, data: pin.Data, force: float, ctx: StepContext | None) -> ImpedanceSignals:
        model = self.assembly.model
        pin.updateFramePlacement(model, data, self.frame)
        err, x_f = tangent_measurement(
            self.task, self.layout, t, self.surface, data, model, self.frame, self.frame, ctx
        )
        if ctx is not None:
            _, pdot, sp = ctx.surface_point(self.frame, self.surface)
        else:
            pdot = pin.getFrameVelocity(model, data, self.frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).linear
            sp = self.surface.evaluate(data.oMf[self.frame].translation, pdot)
        xd_f = -float(sp.normal @ pdot)
        f_d = float(self.f_d(t)[0])
        e_f = f_d - force
        dt, st = self.states.base(t)
        ebar = float(st["ebar_f"][0]) + (0.0 if dt is None else dt * e_f)
        self.states.accept(t, {"ebar_f": np.array([ebar])})
        xd_r = np.r_[self.k_b * ebar, err.xd_td - self.k_a * err.e_t]
        sliding = np.r_[xd_f - xd_r[0], err.ed_t + self.k_a * err.e_t]
        xdd_r = np.r_[self.k_b * e_f, err.xdd_td - self.k_a * err.ed_t]
        xdd = xdd_r - self.k_s * sliding
        xdd[0] += self.k_g * (e_f + self.k_f * ebar)
        if not math.isfinite(float(xdd @ xdd)):
            raise NonFiniteError(f"{type(self).__name__} produced non-finite accelerations {xdd.tolist()} at t={t}")
        rec = ImpedanceSignals(t, err.x_t, err.e_t, err.ed_t, x_f, xd_f, force, f_d, e_f, ebar, xd_r, sliding, xdd)
        self._last = rec
        return rec

    def step(self, t: float, q: ArrayLike, v: ArrayLike, force: float) -> ImpedanceSignals:
        """The commanded accelerations at ``t``, state ``(q, v)`` and measured normal force ``f`` [N]."""
        t = check_time(t)
        asm = self.assembly
        q_ = as_vector(q, asm.nq, "q")
        v_ = as_vector(v, asm.nv, "v")
        pin.forwardKinematics(asm.model, self.data, q_, v_)
        return self._evaluate(t, self.data, finite(force, "force"), None)

    def update(self, t: float, m: StepContext, realization: str) -> Demand:
        """The hard contact-point task (normal and tangent accelerations), from the step's kinematics."""
        t = check_time(t)
        force = m.surface_force(self.contact, type(self).__name__)
        data = own_kinematics(m, self.assembly, self.data)
        rec = self._evaluate(t, data, force, m if data is m.data else None)
        task = trusted(
            ElasticContactTask,
            frame=self.frame_name,
            surface=self.surface,
            layout=self.layout,
            target=rec.xdd_star,
            force=force,
            weight=1.0,
            hard=True,
        )
        return Demand(
            rec,
            tasks=(task,),
            xdd_t=rec.xdd_star[1:],
            error=rec.e_t,
            sliding=rec.sliding,
            force_error=np.array([rec.e_force]),
        )

    # ------------------------------------------------------------------ the interface
    def check(self, assembly: Assembly) -> None:
        check_same_model(self.assembly, assembly, type(self).__name__)

    def realization(self, assembly: Assembly, asked: str = "auto") -> tuple[str, str]:
        self.check(assembly)
        who = type(self).__name__
        if asked == "torque":
            raise ParameterError(f"{who} computes no torque (it is the acceleration-level law); use 'auto'")
        if not assembly.contacts[self.contact].surface.is_elastic:
            raise ParameterError(f"{who}: contact{self.contact} of the nominal_assembly is rigid; it must be elastic")
        return "acceleration", "the acceleration-level form of Part II eqs 53-57 (elastic surface)"

    def constrained_rows(self) -> int:
        return 1 + self.layout.dim

    def signals(self) -> ImpedanceSignals | None:
        """The record of the last call, or ``None``."""
        return self._last

    def reset(self) -> None:
        """Forget the last record; ``ebar_f`` back to ``ebar_f0``."""
        self._last = None
        self.states.reset()
