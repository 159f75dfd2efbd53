"""Seed Part II section 3: hybrid position/force laws for one arm on a known surface (torque level).

All three laws work on the constraint-space model of
:class:`formulations.constraint_space.SingleArmConstraintSpace` (eqs 25-28),

    M_w xdd_w + C_w xd_w + G_w + F_u = F - E_f f_bar,     x_w = [x_f; x_t],

compute a constraint-space force ``F`` and return the joint torque
``T = J_w^T F`` (section 3, "T = J_w^T F"; section 4), a vector of
``assembly.n_actuated`` entries:

- :class:`HybridComputedTorque`, eqs 29-32 (Theorem 1, rigid surface, exact model):
  ``F = M_w [xdd_wd - k_v ed_w - k_p e_w] + C_w xd_w + G_w + E_f (lambda_d - k_f e_Lambda)``.
- :class:`RobustAdaptiveHybrid`, eqs 37-43 (Theorem 2, rigid surface, unknown
  parameters, bounded ``T_u``): ``F = R_r Theta_hat - k x_ws + E_f (lambda - k_f e_lambda)``,
  ``Theta_hat' = -Gamma^-1 (R_r^T x_ws + sigma(Theta_hat) Theta_hat)`` with the
  continuous leakage of eq 43.
- :class:`AdaptiveHybridImpedance`, eqs 53-59 (Theorem 3, elastic surface,
  unknown parameters): ``F = R_bar Theta_hat - k xbar_ws + E_f (f_d + k_f ebar_f)``,
  the same adaptation with the switching leakage of eq 59.

These closed forms invert ``J_w`` (eq 22): they need a non-redundant arm (the
planar two-link, a planar 3-DoF arm, ``spatial_arm(ndof=6)``).  Anything else
raises :class:`~formulations.errors.SingularJacobianError` from
:class:`~formulations.constraint_space.SingleArmConstraintSpace`, at
construction for a non-square ``J_w`` and at run time near a singularity.
7-DoF arms are handled by the QP (:mod:`qphybrid.qp`), which needs no
``J_w^-1``.

Choices where the seed leaves room (dissertation line numbers in brackets):

- **Signs and units** follow :mod:`formulations.constraint_space`: ``x_f`` is the
  penetration (grows into the surface), ``lambda`` and ``f`` are the normal
  forces in newtons, positive when the arm presses (eq 26a holds as written).
- **Measured forces.**  Every law takes the measured normal force as an input
  (``lambda`` for the rigid laws, ``f`` for the impedance law), e.g. the
  plant's ``last_surface_forces["contact0"]``; the seed assumes a force sensor
  (section 3, line 1435).
- **Tangent coordinates** are those of the surface (``phi_t``, eq 8); for the
  planar pose task the angle and for spatial tasks the orientation are added as
  described in :mod:`qphybrid.laws.tasks` (the angular error is ``log3(R R_d^T)``).
- **Reference motion (eqs 37, 54).**  ``x_w = [x_f; x_t]`` (eq 10) puts the normal
  row first; eq 37 prints ``[xd_tr; xd_fr]``, which is the same vector in the
  other order: we keep eq 10's order throughout.  Eq 54 prints
  ``xbar_fr = k_b ebar_f`` and ``xbar_tr = xd_td - k_a e_f``: read as the
  reference *velocities* ``xd_fr = k_b ebar_f`` and ``xd_tr = xd_td - k_a e_t``
  (the sliding variable of eq 55 is ``xd_w - xd_wr``, and "k_rho" there is ``k_b``).
- **Sliding variables** use the *measured* ``xd_w``, normal row included: on a
  rigid surface its normal entry is ~0 (eqs 38, 44 assume ``x_fs = 0``); on an
  elastic one it is the penetration rate.  The proof of Theorem 3 sets
  ``xbar_fs = -k_b ebar_f`` by assuming ``x_f = 0`` (eq 52b), which an elastic
  environment contradicts (``f = k_e x_f``).  With ``xd_f = -ed_f / k_e``
  (constant ``f_d``) the normal row of eq 60 is, for a normal effective mass
  ``m``, ``(m/k_e) E''' + (k/k_e) E'' + (m k_b + 1) E' + (k k_b + k_f) E = 0``
  with ``E = ebar_f``; Routh-Hurwitz gives stability iff ``k > m k_f``
  (independent of ``k_e`` and ``k_b``).  :class:`AdaptiveHybridImpedance`
  warns (:class:`GainConditionWarning`) when ``rho_min(k) <= k_f m`` with
  ``m = E_f^T M_w E_f`` of its model.
- **Force feed-through in eq 41.**  ``E_f (lambda - k_f e_lambda)`` uses the
  *measured* ``lambda`` (the closed loop eq 44 needs it).  With a sampled
  measurement one period old the normal row is the recursion
  ``lambda_k = (1 - k_f) lambda_{k-1} + k_f lambda_d + ...``, stable only for
  ``0 < k_f < 2``: :class:`RobustAdaptiveHybrid` refuses other values
  (``k_f = 1`` makes the law independent of the measurement).  The force error
  is bounded, not zero (line 1619, eq 51): ``k_f e_lambda`` equals the normal
  row of the model error.
- **Integrals and adaptation in sampled time.**  The law is called once per
  control period and its torque held.  ``e_Lambda`` (eq 30b) and ``ebar_f``
  (eq 53b) advance by ``dt`` times the error measured at the call; ``Theta_hat``
  by explicit Euler with the regressor and sliding variable of the call and the
  leakage of the previous estimate (the regressor does not depend on
  ``Theta_hat``, so this uses the freshest information and stays causal).  The
  first call uses the initial values.  Repeated calls at one ``t`` are
  idempotent; calls must not go back in time (see
  :class:`~qphybrid.laws.tasks.SampledStates`).
- **Regressor in constraint space (Property 3, eqs 39, 56).**  With
  ``M_w = J_w^-T M J_w^-1`` and ``C_w = J_w^-T (C - M J_w^-1 J_w') J_w^-1``
  (eq 25), for any ``y, z``:
  ``M_w z + C_w y + G_w = J_w^-T [M J_w^-1 (z - J_w' J_w^-1 y) + C J_w^-1 y + G]``,
  so ``R_w = J_w^-T Y(q, qd, J_w^-1 y, J_w^-1 (z - J_w' J_w^-1 y))`` with ``Y``
  the joint-space Slotine-Li regressor (:class:`formulations.regressor.SlotineLiRegressor`,
  whose ``C`` makes ``M' - 2C`` skew, as the proofs need).  ``Theta`` is the
  10-per-body vector of :func:`formulations.regressor.parameters` (the seed's
  ``[l1, l2, m1, m2]`` of section 4 is not linear in the lengths; Remark 1 of
  Part II allows another choice).  ``Theta_hat(0)`` is the parameter vector of
  the law's (nominal) model unless ``theta0`` is given.
- **Leakage bound.**  ``theta_bar`` is the seed's ``Theta_bar_0`` (eq 43) /
  ``Theta_0`` (eq 59), which must exceed the unknown ``|Theta|``: choose it
  with a margin over the nominal model's ``|Theta_0|``.
- **Theorem 2's ball** is ``|x_ts| <= d / rho_min(k)`` with ``d >= sup |J_w^-T T_u|``
  (eq 40 and below), and by Lemma 1 ultimately ``|e_t| <= d / (rho_min(k) k_a)``:
  :meth:`RobustAdaptiveHybrid.ultimate_bound` returns both.
"""

from __future__ import annotations

import math
import warnings
from abc import abstractmethod
from collections.abc import Callable
from typing import ClassVar, NamedTuple, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formulations._checks import as_vector, positive
from formulations.assembly import Assembly
from formulations.constraint_space import ConstraintSpaceTerms, SingleArmConstraintSpace
from formulations.errors import NonFiniteError, ParameterError, ShapeError
from formulations.jit import kernel
from formulations.regressor import SlotineLiRegressor, parameters
from qphybrid.context import StepContext
from qphybrid.laws.base import Demand, Law, check_same_model
from qphybrid.laws.tangent import SurfaceTangentTask, TaskLayout, exact_surface
from qphybrid.laws.targets import ForceMotionTargets, Targets
from qphybrid.laws.tasks import (
    DesiredVector,
    OrientationTrajectory,
    SampledStates,
    TangentErrors,
    TangentTask,
    check_time,
    continuous_leakage,
    diagonal_gain,
    spd_gain,
    switching_leakage,
)
from qphybrid.laws.trajectory import Trajectory

__all__ = [
    "AdaptiveHybridImpedance",
    "GainConditionWarning",
    "HybridComputedTorque",
    "HybridSignals",
    "ParameterAdaptation",
    "RobustAdaptiveHybrid",
    "constraint_space_regressor",
]

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]
ForceInput = float | ArrayLike
Target = ArrayLike | Callable[[float], ArrayLike]

#: (tangent position coordinates, angular coordinates) of each task size (see SingleArmConstraintSpace).
_TASK_LAYOUT = {2: (1, 0), 3: (1, 1), 6: (2, 3)}
_NO_ROTATION = np.eye(3)


class GainConditionWarning(UserWarning):
    """A gain combination outside a stability condition derived beyond the seed's proof (see module notes)."""


class HybridSignals(NamedTuple):
    """One evaluation of a Part II law at time ``t``.

    ``x_t, e_t, ed_t``: tangent coordinates and errors (eq 29); ``x_f`` the
    penetration; ``force`` the measured normal force (``lambda`` or ``f``),
    ``force_d`` its target; ``e_force`` the force error as the law defines it
    (``e_lambda = lambda - lambda_d``, eq 30a; ``e_f = f_d - f``, eq 53a);
    ``e_force_integral`` its integral (``e_Lambda`` eq 30b, ``ebar_f`` eq 53b;
    ``None`` for eq 41, which has none); ``F`` the constraint-space command
    and ``tau = J_w^T F``; ``sliding`` the sliding variable (``x_ws`` eq 38,
    ``xbar_ws`` eq 55), ``xd_r`` the reference velocity (eqs 37, 54),
    ``theta_hat`` the estimate used and ``sigma`` the leakage at it.
    """

    t: float
    x_t: Vector
    x_f: float
    e_t: Vector
    ed_t: Vector
    force: float
    force_d: float
    e_force: float
    e_force_integral: float | None
    F: Vector
    tau: Vector
    sliding: Vector | None = None
    xd_r: Vector | None = None
    theta_hat: Vector | None = None
    sigma: float | None = None


@kernel
def _lu(A: Matrix) -> tuple[Matrix, NDArray[np.intp], bool]:
    """``(LU, perm, ok)``: LU of ``A[perm]`` with partial pivoting; ``ok`` is False for an exactly singular ``A``."""
    n = A.shape[0]
    LU = A.copy()
    perm = np.arange(n)
    for c in range(n):
        p = c
        for i in range(c + 1, n):
            if abs(LU[i, c]) > abs(LU[p, c]):
                p = i
        if LU[p, c] == 0.0:
            return LU, perm, False
        if p != c:
            for j in range(n):
                LU[c, j], LU[p, j] = LU[p, j], LU[c, j]
            perm[c], perm[p] = perm[p], perm[c]
        for i in range(c + 1, n):
            f = LU[i, c] / LU[c, c]
            LU[i, c] = f
            for j in range(c + 1, n):
                LU[i, j] -= f * LU[c, j]
    return LU, perm, True


@kernel
def _lu_solve(LU: Matrix, perm: NDArray[np.intp], b: Vector) -> Vector:
    """``x`` with ``A x = b`` from :func:`_lu`'s factors."""
    n = LU.shape[0]
    x = np.empty(n)
    for i in range(n):
        acc = b[perm[i]]
        for j in range(i):
            acc -= LU[i, j] * x[j]
        x[i] = acc
    for i in range(n - 1, -1, -1):
        acc = x[i]
        for j in range(i + 1, n):
            acc -= LU[i, j] * x[j]
        x[i] = acc / LU[i, i]
    return x


@kernel
def _lu_solve_transposed(LU: Matrix, perm: NDArray[np.intp], B: Matrix) -> Matrix:
    """``X`` with ``A^T X = B`` from :func:`_lu`'s factors (``A^T = U^T L^T P``)."""
    n, m = B.shape
    Z = np.empty((n, m))
    for c in range(m):
        for i in range(n):  # U^T z = b
            acc = B[i, c]
            for j in range(i):
                acc -= LU[j, i] * Z[j, c]
            Z[i, c] = acc / LU[i, i]
        for i in range(n - 1, -1, -1):  # L^T w = z
            acc = Z[i, c]
            for j in range(i + 1, n):
                acc -= LU[j, i] * Z[j, c]
            Z[i, c] = acc
    X = np.empty((n, m))
    for i in range(n):
        for c in range(m):
            X[perm[i], c] = Z[i, c]
    return X


@kernel
def _joint_reference(J: Matrix, J_dot: Matrix, xd_r: Vector, xdd_r: Vector) -> tuple[Vector, Vector, bool]:
    """``qd_r = J^-1 xd_r``, ``qdd_r = J^-1 (xdd_r - J' qd_r)`` (Property 3 in constraint space, compiled)."""
    n = J.shape[0]
    LU, perm, ok = _lu(J)
    qd_r = _lu_solve(LU, perm, xd_r)
    rhs = xdd_r.copy()
    for i in range(n):
        for j in range(n):
            rhs[i] -= J_dot[i, j] * qd_r[j]
    return qd_r, _lu_solve(LU, perm, rhs), ok


@kernel
def _from_joint_space(J: Matrix, Y: Matrix) -> tuple[Matrix, bool]:
    """``J^-T Y`` (the constraint-space regressor of the joint one, compiled)."""
    LU, perm, ok = _lu(J)
    return _lu_solve_transposed(LU, perm, Y), ok


@kernel
def _sliding(
    J_w: Matrix,
    J_w_dot: Matrix,
    xd_w: Vector,
    xd_td: Vector,
    xdd_td: Vector,
    e_t: Vector,
    ed_t: Vector,
    k_a: Vector,
    xd_fr: float,
    xdd_fr: float,
) -> tuple[Vector, Vector, Vector, Vector]:
    """The reference motion, sliding variable and joint reference rates of Part II eqs 37-39 / 54-56 (compiled).

    ``xd_wr = [xd_fr; xd_td - k_a e_t]``, ``xdd_wr = [xdd_fr; xdd_td - k_a ed_t]`` (eqs 37, 54; the normal
    row is ``0`` for eq 37 and ``k_b ebar_f``, ``k_b e_f`` for eq 54), ``s = xd_w - xd_wr`` (eqs 38, 55),
    ``qd_r = J_w^-1 xd_wr``, ``qdd_r = J_w^-1 (xdd_wr - J_w' qd_r)``.  Returns ``(xd_wr, s, qd_r, qdd_r)``;
    ``J_w`` passed the condition check of :meth:`SingleArmConstraintSpace.terms`.
    """
    n = xd_w.shape[0]
    xd_wr = np.empty(n)
    xdd_wr = np.empty(n)
    xd_wr[0] = xd_fr
    xdd_wr[0] = xdd_fr
    for i in range(1, n):
        xd_wr[i] = xd_td[i - 1] - k_a[i - 1] * e_t[i - 1]
        xdd_wr[i] = xdd_td[i - 1] - k_a[i - 1] * ed_t[i - 1]
    s = xd_w - xd_wr
    qd_r, qdd_r, _ = _joint_reference(J_w, J_w_dot, xd_wr, xdd_wr)
    return xd_wr, s, qd_r, qdd_r


@kernel
def _adaptive_command(
    J_w: Matrix,
    Y: Matrix,
    s: Vector,
    theta: Vector,
    Gamma_inv: Matrix,
    dt: float,
    sigma: float,
    k: Matrix,
    normal: float,
) -> tuple[Vector, Vector, Vector, float]:
    """One step of Part II eqs 41-42 / 57-58 (compiled).

    ``R = J_w^-T Y`` (eqs 39, 56), ``theta' = theta - dt Gamma^-1 (R^T s + sigma theta)`` (explicit
    Euler of eqs 42, 58; ``dt = 0`` keeps ``theta``), ``F = R theta' - k s + E_f normal`` (eqs 41, 57)
    and ``tau = J_w^T F``.  Returns ``(theta', F, tau, |theta'|)``.
    """
    n = s.shape[0]
    P = theta.shape[0]
    R, _ = _from_joint_space(J_w, Y)
    new = theta.copy()
    if dt != 0.0:
        drive = np.empty(P)
        for p in range(P):
            acc = sigma * theta[p]
            for i in range(n):
                acc += R[i, p] * s[i]
            drive[p] = acc
        for p in range(P):
            acc = 0.0
            for c in range(P):
                acc += Gamma_inv[p, c] * drive[c]
            new[p] = theta[p] - dt * acc
    norm = 0.0
    for p in range(P):
        norm += new[p] * new[p]
    F = np.empty(n)
    for i in range(n):
        acc = 0.0
        for p in range(P):
            acc += R[i, p] * new[p]
        for j in range(n):
            acc -= k[i, j] * s[j]
        F[i] = acc
    F[0] += normal
    return new, F, _joint_torque(J_w, F), np.sqrt(norm)


@kernel
def _joint_torque(J_w: Matrix, F: Vector) -> Vector:
    """``tau = J_w^T F``, the joint torque of a constraint-space force (compiled)."""
    n = F.shape[0]
    tau = np.zeros(J_w.shape[1])
    for i in range(J_w.shape[1]):
        for j in range(n):
            tau[i] += J_w[j, i] * F[j]
    return tau


@kernel
def _computed_torque(
    M_w: Matrix, C_w: Matrix, G_w: Vector, xd_w: Vector, J_w: Matrix, xdd_t: Vector, force_star: float
) -> tuple[Vector, Vector]:
    """Part II eq 31, ``F = M_w E_t xdd_t* + C_w xd_w + G_w + E_f lambda*``, and ``tau = J_w^T F`` (compiled)."""
    n = G_w.shape[0]
    F = np.empty(n)
    for i in range(n):
        acc = G_w[i]
        for j in range(n):
            acc += C_w[i, j] * xd_w[j]
        for j in range(1, n):
            acc += M_w[i, j] * xdd_t[j - 1]
        F[i] = acc
    F[0] += force_star
    return F, _joint_torque(J_w, F)


def constraint_space_regressor(
    joint_regressor: Callable[[Vector, Vector], Matrix],
    J: Matrix,
    J_dot: Matrix,
    xd_r: Vector,
    xdd_r: Vector,
) -> Matrix:
    """``R = J^-T Y(J^-1 xd_r, J^-1 (xdd_r - J' J^-1 xd_r))``: Property 3 in constraint space.

    ``joint_regressor(qd_r, qdd_r)`` is the joint-space Slotine-Li regressor at
    the current ``(q, qd)``, so that ``R Theta = M_w xdd_r + C_w xd_r + G_w``
    (Part II eqs 39a, 56a with ``J = J_w``) or ``M_c xdd_r + C_c xd_r + G_c``
    (Part III eq 45a with ``J = J_c``).  See the module notes for the derivation.
    """
    J = np.asarray(J, dtype=np.float64)
    qd_r, qdd_r, ok = _joint_reference(
        J, np.asarray(J_dot, dtype=np.float64), np.asarray(xd_r, dtype=np.float64), np.asarray(xdd_r, dtype=np.float64)
    )
    if not ok:
        raise np.linalg.LinAlgError("Singular matrix")
    R, _ = _from_joint_space(J, np.asarray(joint_regressor(qd_r, qdd_r), dtype=np.float64))
    return R


def _scalar_force(value: ForceInput, name: str) -> float:
    if type(value) is float and math.isfinite(value):  # the common case: StepContext.surface_force
        return value
    return float(as_vector(np.atleast_1d(np.asarray(value, dtype=float)), 1, name)[0])


class ParameterAdaptation:
    """``Theta_hat' = -Gamma^-1 (R^T s + sigma(Theta_hat) Theta_hat)`` (Part II eqs 42, 58; Part III eq 48).

    ``Gamma`` symmetric positive definite (scalar, diagonal vector or matrix);
    ``sigma0 > 0`` and ``theta_bar > 0`` the leakage parameters; ``leakage``
    is :func:`~qphybrid.laws.tasks.continuous_leakage` (eqs 43, 49) or
    :func:`~qphybrid.laws.tasks.switching_leakage` (eq 59).  :meth:`advance`
    is one explicit Euler step (see the module notes).
    """

    def __init__(
        self,
        Gamma: ArrayLike,
        size: int,
        *,
        sigma0: float,
        theta_bar: float,
        leakage: Callable[[float, float, float], float],
    ) -> None:
        self.Gamma = spd_gain(Gamma, size, "Gamma")
        self.Gamma_inv: Matrix = np.asarray(np.linalg.inv(self.Gamma), dtype=np.float64)
        self.sigma0 = positive(sigma0, "sigma0")
        self.theta_bar = positive(theta_bar, "theta_bar")
        self.leakage = leakage

    def sigma(self, theta: Vector) -> float:
        """The leakage coefficient at ``theta``."""
        return self.leakage(float(np.linalg.norm(theta)), self.sigma0, self.theta_bar)

    def advance(self, theta: Vector, drive: Vector, dt: float) -> Vector:
        """``theta - dt Gamma^-1 (drive + sigma(theta) theta)`` with ``drive = R^T s``."""
        return theta - dt * (self.Gamma_inv @ (drive + self.sigma(theta) * theta))


class _HybridLaw(Law):
    """The common frame of the Part II laws: model, task, state validation and the signal record."""

    def __init__(
        self,
        assembly: Assembly,
        x_td: Trajectory,
        *,
        contact: int,
        orientation: OrientationTrajectory | None,
    ) -> None:
        who = type(self).__name__
        if not isinstance(assembly, Assembly):
            raise ParameterError(
                f"{who} needs a formulations.assembly.Assembly (the controller's model), got {assembly!r}"
            )
        self.assembly = assembly
        self.space = SingleArmConstraintSpace(assembly, contact)
        self.contact = contact
        self.data = assembly.create_data()
        self.n = self.space.n
        n_pos, angular = _TASK_LAYOUT[self.n]
        self.task = TangentTask(x_td, n_pos, angular, orientation, who)
        self.E_f = self.space.E_f
        self.E_t = self.space.E_t
        self._last: HybridSignals | None = None

    @property
    def n_actuated(self) -> int:
        """Size of the torque vector (the arm's joints)."""
        return self.assembly.n_actuated

    def _measure(
        self, t: float, q: Vector, v: Vector, given: tuple[Vector, Vector] | None
    ) -> tuple[ConstraintSpaceTerms, TangentErrors]:
        """The constraint-space terms and tangent errors at ``(q, v)`` (validated by :meth:`step`).

        ``given``: ``(M, h)`` at ``(q, v)`` from the controller's step context (same model), so that
        only what the context lacks is computed (``SingleArmConstraintSpace.terms_given``).
        """
        if given is None:
            terms = self.space.terms(self.data, q, v, checked=True)
        else:
            terms = self.space.terms_given(self.data, q, v, *given)
        R = self.data.oMf[self.space.frame].rotation if self.task.angular else _NO_ROTATION  # planar point: unused
        return terms, self.task.errors(t, terms.x_t, R, terms.xd_w[1:])

    @abstractmethod
    def _evaluate(
        self, t: float, q: Vector, v: Vector, force: float, given: tuple[Vector, Vector] | None = None
    ) -> HybridSignals: ...

    def step(self, t: float, q: ArrayLike, v: ArrayLike, force: ForceInput) -> HybridSignals:
        """Evaluate the law at ``t``, state ``(q, v)`` and measured normal force; return (and keep) its signals."""
        t = check_time(t)
        f = _scalar_force(force, "force")
        return self._step(t, as_vector(q, self.assembly.nq, "q"), as_vector(v, self.assembly.nv, "v"), f)

    def _step(
        self, t: float, q: Vector, v: Vector, force: float, given: tuple[Vector, Vector] | None = None
    ) -> HybridSignals:
        """:meth:`step` on a checked time, state and force (``given``: see :meth:`_measure`)."""
        rec = self._evaluate(t, q, v, force, given)
        if not np.isfinite(rec.tau).all():
            raise NonFiniteError(f"{type(self).__name__} produced a non-finite torque {rec.tau} at t={t}")
        self._last = rec
        return rec

    def torque(self, t: float, q: ArrayLike, v: ArrayLike, force: ForceInput) -> Vector:
        """The joint torque ``T = J_w^T F`` (shape ``(n_actuated,)``)."""
        return self.step(t, q, v, force).tau.copy()

    def signals(self) -> HybridSignals | None:
        """The record of the last call, or ``None``."""
        return self._last

    def reset(self) -> None:
        """Forget the last record and restore the initial internal states."""
        self._last = None

    # ------------------------------------------------------------------ the one law interface
    def check(self, assembly: Assembly) -> None:
        check_same_model(self.assembly, assembly, type(self).__name__)

    def update(self, t: float, m: StepContext, realization: str) -> Demand:
        """The law's torque ``T = J_w^T F`` at the measured state and normal force (the torque realization)."""
        force = m.surface_force(self.contact, type(self).__name__)
        t = check_time(t)
        given = (m.M, m.h) if m.model is self.assembly.model else None  # the context's M and h are this model's
        rec = self._step(t, m.q, m.v, _scalar_force(force, "force"), given)  # the context's state is checked
        return Demand(
            rec,
            tau=rec.tau,
            error=rec.e_t,
            sliding=rec.sliding,
            estimate=rec.theta_hat,
            force_error=np.array([rec.e_force]),
        )


class HybridComputedTorque(_HybridLaw):
    """The modified computed torque of Part II eqs 29-32 (Theorem 1: rigid surface, exact model, ``F_u = 0``).

    ``F = M_w [E_t (xdd_td - k_v ed_t - k_p e_t)] + C_w xd_w + G_w + E_f (lambda_d - k_f e_Lambda)``,
    ``e_Lambda = int (lambda - lambda_d) dt`` (eq 30b), ``T = J_w^T F``.

    Parameters
    ----------
    assembly:
        the controller's model: one arm, one surface contact (index ``contact``).
        Theorem 1 assumes it is exact.
    x_td:
        desired tangent motion (:class:`~qphybrid.laws.trajectory.Trajectory`
        with two derivatives; planar pose tasks include the angle; spatial
        tasks add ``orientation``).
    lambda_d:
        desired normal force [N] (> 0 presses), a constant or ``t -> value``.
    k_p, k_v:
        the tangent gains ``kbar_p, kbar_v`` of eq 32 (positive diagonal, size
        ``n - 1``).  Eq 35: ``e_t'' + k_v e_t' + k_p e_t = 0``, so the slowest
        error rate is ``k_v/2 - sqrt(k_v^2/4 - k_p)`` (real poles).
    k_f:
        the integral force gain (> 0).  Eq 36 (the seed prints
        ``e_lambda + k_f e_lambda``; with eq 31's ``e_Lambda`` it is
        ``e_lambda + k_f e_Lambda = 0``): the force error decays at the rate
        ``k_f``, from ``-k_f e_Lambda(0)``.
    e_Lambda0:
        initial value of the force integral (eq 30b starts it at 0).
    """

    def __init__(
        self,
        assembly: Assembly,
        x_td: Trajectory,
        *,
        lambda_d: Target,
        k_p: ArrayLike,
        k_v: ArrayLike,
        k_f: ArrayLike,
        contact: int = 0,
        orientation: OrientationTrajectory | None = None,
        e_Lambda0: float = 0.0,
    ) -> None:
        super().__init__(assembly, x_td, contact=contact, orientation=orientation)
        self.lambda_d = DesiredVector(lambda_d, 1, "lambda_d")
        e0 = np.array([_scalar_force(e_Lambda0, "e_Lambda0")])
        self.targets = ForceMotionTargets(type(self).__name__, self.n - 1, 1, k_p=k_p, k_v=k_v, k_f=k_f, e0=e0)
        self.k_p, self.k_v, self.k_f = self.targets.k_p, self.targets.k_v, self.targets.k_f
        self.states = self.targets.states
        surface = assembly.contacts[contact].surface
        n_pos, angular = _TASK_LAYOUT[self.n]
        self.layout = TaskLayout(n_pos, angular, self.n in (2, 3))
        self.surface = surface
        self._targets: Targets | None = None

    def reset(self) -> None:
        """Forget the last record; ``e_Lambda`` back to ``e_Lambda0``."""
        super().reset()
        self.targets.reset()

    def _evaluate(
        self, t: float, q: Vector, v: Vector, force: float, given: tuple[Vector, Vector] | None = None
    ) -> HybridSignals:
        terms, err = self._measure(t, q, v, given)
        lam_d = self.lambda_d(t)
        tg = self.targets(t, err, np.array([force]), lam_d)  # eqs 30b-32, shared with SurfaceAccelerationLaw
        self._targets = tg
        F, tau = _computed_torque(
            terms.M_w, terms.C_w, terms.G_w, terms.xd_w, terms.J_w, tg.xdd_t, float(tg.force_star[0])
        )
        return HybridSignals(
            t=t,
            x_t=err.x_t,
            x_f=terms.x_f,
            e_t=err.e_t,
            ed_t=err.ed_t,
            force=force,
            force_d=float(lam_d[0]),
            e_force=float(tg.e_force[0]),
            e_force_integral=float(tg.e_integral[0]),
            F=F,
            tau=tau,
        )

    # ------------------------------------------------------------------ the one law interface
    realizations: ClassVar[tuple[str, ...]] = ("acceleration", "torque")

    def realization(self, assembly: Assembly, asked: str = "auto") -> tuple[str, str]:
        """Accelerations and forces (eqs 35-36) when the QP has this law's contact as its only rigid row."""
        self.check(assembly)
        if asked == "torque":
            return "torque", "the closed form T = J_w^T F as the torque target (asked for)"
        exact, rigid = exact_surface(assembly, self.contact)
        if exact:
            return "acceleration", "Part II eqs 35-36: tangent acceleration and normal force"
        reason = (
            f"the QP has no constraint row for contact{self.contact} (an elastic surface, or other rigid contacts "
            f"{rigid}): no force variable to hold at lambda*"
        )
        if asked == "acceleration":
            raise ParameterError(f"{type(self).__name__} cannot be realized as accelerations and forces: {reason}")
        return "torque", reason

    def constrained_rows(self) -> int:
        return self.layout.dim + 1

    def update(self, t: float, m: StepContext, realization: str) -> Demand:
        """Eq 31's torque; for the acceleration realization also the hard tangent task and ``lambda*`` (eqs 35-36)."""
        d = super().update(t, m, realization)
        if realization != "acceleration":
            return d
        tg = cast(Targets, self._targets)
        frame = f"contact{self.contact}"
        task = SurfaceTangentTask(frame, self.surface, self.layout, tg.xdd_t, hard=True)
        return d._replace(tasks=(task,), lam=tg.force_star, xdd_t=tg.xdd_t)


class _AdaptiveHybridLaw(_HybridLaw):
    """Shared part of eqs 41-42 and 57-58: the regressor in constraint space and the estimate."""

    def __init__(
        self,
        assembly: Assembly,
        x_td: Trajectory,
        *,
        k: ArrayLike,
        k_a: ArrayLike,
        Gamma: ArrayLike,
        sigma0: float,
        theta_bar: float,
        theta0: ArrayLike | None,
        contact: int,
        orientation: OrientationTrajectory | None,
        leakage: Callable[[float, float, float], float],
        extra_states: dict[str, Vector],
    ) -> None:
        super().__init__(assembly, x_td, contact=contact, orientation=orientation)
        self.k = spd_gain(k, self.n, "k")
        self.k_a = diagonal_gain(k_a, self.n - 1, "k_a")
        self.regressor = SlotineLiRegressor(assembly.model)
        P = self.regressor.nparameters
        self.theta0 = parameters(assembly.model) if theta0 is None else as_vector(theta0, P, "theta0")
        self.adaptation = ParameterAdaptation(Gamma, P, sigma0=sigma0, theta_bar=theta_bar, leakage=leakage)
        self.states = SampledStates(type(self).__name__, {"theta": self.theta0, **extra_states})

    @property
    def theta_hat(self) -> Vector:
        """The current estimate (``theta0`` before the first call)."""
        return self.states.current()["theta"]

    def reset(self) -> None:
        """Forget the last record; the estimate back to ``theta0`` (and the force integral to its start)."""
        super().reset()
        self.states.reset()

    def _command(
        self,
        q: Vector,
        v: Vector,
        terms: ConstraintSpaceTerms,
        err: TangentErrors,
        ref: tuple[float, float],
        normal: float,
        dt: float | None,
        theta: Vector,
    ) -> tuple[Vector, Vector, Vector, Vector, Vector, float]:
        """Eqs 37-42 / 54-58 from the estimate ``theta`` kept at the previous call.

        ``ref`` is the normal row ``(xd_fr, xdd_fr)`` of the reference motion, ``normal`` the law's
        normal feed-through (``E_f`` times it is added to ``F``).  Returns ``(xd_wr, s, theta', F, tau,
        sigma(theta'))``.
        """
        if not err.xd_td.shape == err.xdd_td.shape == err.e_t.shape:  # the kernel does not check its bounds
            raise ShapeError(
                f"{type(self).__name__}: the trajectory returned shapes {err.xd_td.shape}, {err.xdd_td.shape}"
            )
        xd_wr, s, qd_r, qdd_r = _sliding(
            terms.J_w, terms.J_w_dot, terms.xd_w, err.xd_td, err.xdd_td, err.e_t, err.ed_t, self.k_a, *ref
        )
        Y = self.regressor(q, v, qd_r, qdd_r, checked=True)
        a = self.adaptation
        sigma = 0.0 if dt is None else a.sigma(theta)
        new, F, tau, norm = _adaptive_command(
            terms.J_w, Y, s, theta, a.Gamma_inv, 0.0 if dt is None else dt, sigma, self.k, normal
        )
        return xd_wr, s, new, F, tau, a.leakage(norm, a.sigma0, a.theta_bar)


class RobustAdaptiveHybrid(_AdaptiveHybridLaw):
    """Robust adaptive hybrid control, Part II eqs 37-43 (Theorem 2: rigid surface, unknown Theta, ``|T_u| <= d_1``).

    ``xd_wr = E_t (xd_td - k_a e_t)`` (eq 37), ``x_ws = xd_w - xd_wr`` (eq 38),
    ``F = R_r(x_w, xd_w, xd_wr, xdd_wr) Theta_hat - k x_ws + E_f (lambda - k_f e_lambda)`` (eq 41),
    ``Theta_hat' = -Gamma^-1 (R_r^T x_ws + sigma(Theta_hat) Theta_hat)`` (eq 42) with the continuous
    leakage of eq 43, ``T = J_w^T F``.

    ``assembly`` is the controller's (nominal) model: its kinematics build
    ``R_r`` and its parameters are ``Theta_hat(0)`` unless ``theta0`` is given.
    ``k`` SPD (n x n), ``k_a`` positive (diagonal, ``n - 1``), ``k_f`` in
    ``(0, 2)`` (see the module notes), ``Gamma`` SPD (size of Theta),
    ``sigma0 > 0``, ``theta_bar`` the seed's ``Theta_bar_0 > |Theta|``.
    """

    def __init__(
        self,
        assembly: Assembly,
        x_td: Trajectory,
        *,
        lambda_d: Target,
        k: ArrayLike,
        k_a: ArrayLike,
        k_f: ArrayLike,
        Gamma: ArrayLike,
        sigma0: float,
        theta_bar: float,
        theta0: ArrayLike | None = None,
        contact: int = 0,
        orientation: OrientationTrajectory | None = None,
    ) -> None:
        super().__init__(
            assembly,
            x_td,
            k=k,
            k_a=k_a,
            Gamma=Gamma,
            sigma0=sigma0,
            theta_bar=theta_bar,
            theta0=theta0,
            contact=contact,
            orientation=orientation,
            leakage=continuous_leakage,
            extra_states={},
        )
        self.lambda_d = DesiredVector(lambda_d, 1, "lambda_d")
        try:
            self.k_f = diagonal_gain(k_f, 1, "k_f", upper=2.0)
        except ParameterError as exc:
            raise ParameterError(
                f"{exc}: eq 41 feeds the measured lambda through as (1 - k_f) lambda; with a sampled force "
                "measurement the normal loop is lambda_k = (1 - k_f) lambda_(k-1) + ..., stable only for 0 < k_f < 2"
            ) from exc

    def reason(self, realization: str) -> str:
        return (
            "the robust adaptive law (Part II eqs 37-43) is F = R_r Theta_hat - k x_ws + E_f (...): an "
            "acceleration target would need M_w^-1 of a model (J_w^-1 and the nominal Theta_0 the law does "
            "not trust); the closed-form torque is the QP's target tau*"
        )

    def ultimate_bound(self, d: float) -> tuple[float, float]:
        """Theorem 2's ball for ``d >= sup |J_w^-T T_u|``: ``(d / rho_min(k), d / (rho_min(k) min k_a))``.

        The first bounds ``|x_ts|`` (the set Delta_f), the second ``|e_t|``
        ultimately (Lemma 1).
        """
        d = positive(d, "d", strict=False)
        rho = float(np.linalg.eigvalsh(self.k)[0])
        return d / rho, d / (rho * float(np.min(self.k_a)))

    def _evaluate(
        self, t: float, q: Vector, v: Vector, force: float, given: tuple[Vector, Vector] | None = None
    ) -> HybridSignals:
        terms, err = self._measure(t, q, v, given)
        lam_d = float(self.lambda_d(t)[0])
        e_lam = force - lam_d
        dt, st = self.states.base(t)
        normal = force - float(self.k_f[0]) * e_lam  # E_f (lambda - k_f e_lambda), eq 41
        xd_wr, s, theta, F, tau, sigma = self._command(q, v, terms, err, (0.0, 0.0), normal, dt, st["theta"])
        self.states.accept(t, {"theta": theta})
        return HybridSignals(
            t=t,
            x_t=err.x_t,
            x_f=terms.x_f,
            e_t=err.e_t,
            ed_t=err.ed_t,
            force=force,
            force_d=lam_d,
            e_force=e_lam,
            e_force_integral=None,
            F=F,
            tau=tau,
            sliding=s,
            xd_r=xd_wr,
            theta_hat=theta.copy(),
            sigma=sigma,
        )


class AdaptiveHybridImpedance(_AdaptiveHybridLaw):
    """Adaptive hybrid impedance control for an elastic environment, Part II eqs 53-59 (Theorem 3).

    ``e_f = f_d - f`` (eq 53a), ``ebar_f = int e_f dt`` (53b),
    ``xd_wr = [k_b ebar_f; xd_td - k_a e_t]`` (eq 54), ``xbar_ws = xd_w - xd_wr`` (eq 55),
    ``F = R_bar(x_w, xd_w, xd_wr, xdd_wr) Theta_hat - k xbar_ws + E_f (f_d + k_f ebar_f)`` (eq 57),
    ``Theta_hat' = -Gamma^-1 (R_bar^T xbar_ws + sigma Theta_hat)`` (eq 58) with the switching
    leakage of eq 59, ``T = J_w^T F``.

    ``force`` in :meth:`step` is the measured environment force ``f`` (eq 18).
    ``k`` SPD (n x n), ``k_a`` positive (``n - 1``), ``k_b > 0``, ``k_f > 0``,
    ``Gamma`` SPD, ``sigma0 > 0``, ``theta_bar`` the seed's ``Theta_0 > |Theta|``.
    On an elastic surface stability also needs ``rho_min(k) > k_f m`` (module
    notes); the law warns once if its model violates it.
    """

    def __init__(
        self,
        assembly: Assembly,
        x_td: Trajectory,
        *,
        f_d: Target,
        k: ArrayLike,
        k_a: ArrayLike,
        k_b: float,
        k_f: float,
        Gamma: ArrayLike,
        sigma0: float,
        theta_bar: float,
        theta0: ArrayLike | None = None,
        contact: int = 0,
        orientation: OrientationTrajectory | None = None,
        ebar_f0: float = 0.0,
    ) -> None:
        e0 = _scalar_force(ebar_f0, "ebar_f0")
        super().__init__(
            assembly,
            x_td,
            k=k,
            k_a=k_a,
            Gamma=Gamma,
            sigma0=sigma0,
            theta_bar=theta_bar,
            theta0=theta0,
            contact=contact,
            orientation=orientation,
            leakage=switching_leakage,
            extra_states={"ebar_f": np.array([e0])},
        )
        self.f_d = DesiredVector(f_d, 1, "f_d")
        self.k_b = positive(k_b, "k_b")
        self.k_f = positive(k_f, "k_f")
        self._warned = False

    def reason(self, realization: str) -> str:
        return (
            "the impedance law (Part II eqs 53-59) regulates the force of an elastic environment (eq 18), "
            "which is not a constraint of the QP (no force variable), and adapts Theta_hat as the robust "
            "adaptive law; the closed-form torque is the QP's target tau*"
        )

    def _check_gain_condition(self, M_w: Matrix) -> None:
        if self._warned:
            return
        m = float(self.E_f[:, 0] @ M_w @ self.E_f[:, 0])
        rho = float(np.linalg.eigvalsh(self.k)[0])
        if rho <= self.k_f * m:
            self._warned = True
            warnings.warn(
                f"AdaptiveHybridImpedance: rho_min(k) = {rho:.4g} <= k_f * m = {self.k_f:g} * {m:.4g}: on an elastic "
                "surface the normal force loop is unstable unless rho_min(k) > k_f m (see the module notes)",
                GainConditionWarning,
                stacklevel=4,
            )

    def _evaluate(
        self, t: float, q: Vector, v: Vector, force: float, given: tuple[Vector, Vector] | None = None
    ) -> HybridSignals:
        terms, err = self._measure(t, q, v, given)
        self._check_gain_condition(terms.M_w)
        f_d = float(self.f_d(t)[0])
        e_f = f_d - force
        dt, st = self.states.base(t)
        ebar = float(st["ebar_f"][0]) + (0.0 if dt is None else dt * e_f)
        ref = (self.k_b * ebar, self.k_b * e_f)  # the normal row of eq 54
        normal = f_d + self.k_f * ebar  # E_f (f_d + k_f ebar_f), eq 57
        xd_wr, s, theta, F, tau, sigma = self._command(q, v, terms, err, ref, normal, dt, st["theta"])
        self.states.accept(t, {"theta": theta, "ebar_f": np.array([ebar])})
        if not math.isfinite(ebar):
            raise NonFiniteError(f"AdaptiveHybridImpedance: the force integral is not finite at t={t}")
        return HybridSignals(
            t=t,
            x_t=err.x_t,
            x_f=terms.x_f,
            e_t=err.e_t,
            ed_t=err.ed_t,
            force=force,
            force_d=f_d,
            e_force=e_f,
            e_force_integral=ebar,
            F=F,
            tau=tau,
            sliding=s,
            xd_r=xd_wr,
            theta_hat=theta.copy(),
            sigma=sigma,
        )
