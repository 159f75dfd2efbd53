"""Seed Part III section 3: hybrid laws for several arms holding one object on a surface (torque level).

Both laws work on the constraint-space model of
:class:`formulations.cooperative.CooperativeConstraintSpace` (eqs 35-40),

    M_c xdd_c + C_c xd_c + G_c + T_uc = T_cs - E_f F_cl,     x_c = [x_f; x_t],

with ``F_cl = [f_cl; lambda]`` (eq 33: the internal forces in the coordinates
of the null-space basis ``S``, then the surface normal force), compute the
constraint-space command ``T_cs`` and return the arms' joint torques
``T_s = J_c^T T_cs`` (section 3, line 2332), ``assembly.n_actuated`` entries:

- :class:`CooperativeComputedTorque`, eq 41 (Theorem 1, exact model, ``T_uc = 0``):
  ``T_cs = M_c (xdd_cd - k_v ed_c - k_p e_c) + C_c xd_c + G_c + E_f (F_cl,d - k_f e_F)``.
- :class:`CooperativeRobustAdaptive`, eqs 45-49 (Theorem 2, unknown parameters, ``|T_us| <= d_u``):
  ``T_cs = R_r Theta_hat - k x_cs + E_f (F_cl,d - k_f e_F)``,
  ``Theta_hat' = -Gamma^-1 (R_r^T x_cs + sigma Theta_hat)``, sigma of eq 49.

The closed forms invert ``J_c`` (eq 37): every arm must be non-redundant with as
many joints as its grasp constrains (two planar two-links with point grasps,
``spatial_arm(ndof=6)`` with welds).  Otherwise
:class:`~formulations.cooperative.CooperativeConstraintSpace` raises
:class:`~formulations.errors.SingularJacobianError`.  7-DoF arms go through the
QP (:mod:`qphybrid.qp`), which needs no ``J_c^-1`` and adds a null-space
posture task.

Choices where the seed leaves room (dissertation line numbers in brackets):

- **Internal forces.**  The seed's basis ``S`` of the null space of ``Q_s``
  (eq 28) is not unique (line 2160, "the choice for f_cl is not unique"); we use
  the differentiable basis of :class:`~formulations.cooperative.CooperativeConstraintSpace`
  (its ``J_c'`` contains ``S'``): for welds ``S = [[-Q(r_2 - r_1) ...], [I, 0 ...], ...]``,
  so ``f_cl`` are the internal parts of the wrenches of arms 2..v (arm 1
  balances them); for two planar point grasps ``S = [-u; u]`` with ``u`` the
  unit vector from grasp 1 to grasp 2, so ``f_cl`` is the force along the grasp
  line, *positive pulling the grasps apart*: a squeeze of 5 N is ``f_cl,d = -5``.
  Give the desired internal force as ``f_cl_d`` in these coordinates, or as a
  full stacked wrench ``F_int_d`` (arms' wrenches on the object, world frame,
  in arm order); the latter must lie in the null space of ``Q_s`` at every
  evaluated state: its component ``Q_s^+ Q_s F`` is checked against
  ``1e-8 (1 + |F|)`` and a larger one raises :class:`InternalForceError`
  (we raise rather than project silently: a constant world-frame wrench stops
  being internal as soon as the object rotates, and projecting would change
  the task without telling).  :func:`internal_force_coordinates` converts (and
  checks) once, at a given state.
- **Measured forces.**  ``f_cl`` is recovered from the arms' measured grasp
  wrenches ``F_s`` (e.g. the plant's ``last_grasp_wrenches``) as
  ``(S^T S)^-1 S^T F_s``; since ``S^T Q_s^T = 0`` this is the ``f_cl`` of eq 28
  whatever the load distribution of the manipulating part.  ``S`` is taken at
  the state of the call: with a wrench measured one sample earlier, while the
  object turns, a part of order ``dt |omega| |F_o|`` of the manipulating force
  leaks into the measured ``f_cl`` (about 1e-5 N in the tests' planar scene).
- **Load sharing.**  With ``J_c`` square, ``T_s`` is unique: the metric of the
  load distribution (``docs/conventions.md``) does not enter the closed forms.  It
  enters when the QP realizes the same command with redundant arms or limits.
- **Integral force error.**  Eq 47 prints ``E_f (F_cl,d - k_f e_f)``
  (line 2428), but the closed loop eq 50 (line 2442) and Theorem 2's proof (eqs 52-57) use
  ``e_f + k_f e_F`` with the integral ``e_F`` (as in eq 41): we follow eq 50.
  ``e_F`` advances by ``dt`` times the error measured at each call.
- **Ball of Theorem 2.**  The seed prints ``|x_ts| <= d_m / rho_max(k)``
  (line 2448); its proof (eq 55) gives ``d_m / rho_min(k)``, used here, with
  ``d_m >= sup |J_c^-T T_us|`` (the seed writes ``J_c^-1``; the norms agree).
- **Tangent coordinates** of the object: with a surface (m = 1) the tangent
  coordinates ``phi_t`` of the object's contact point (the rows ``J_t`` of
  :mod:`formulations.cooperative`), without one the CoM position; then the
  object's planar angle or (spatial) orientation, handled as in
  :mod:`qphybrid.laws.tasks`.
- **Regressor (Property 3, eq 45).**  ``Theta`` is
  :func:`formulations.regressor.parameters` of the whole assembly model: 10 per
  arm body, then the object's 10 (its first moments are zero because the
  object frame is its CoM, :class:`~formulations.assembly.RigidObject`; their
  columns are zero).  By eq 35,
  ``M_u y + C_u x + G_u = [M_s y + C_s x + G_s] + J_sL^T [M_o (J_sL y + J_sL' x) + C_o J_sL x + G_o]``;
  the bracket of the arms is the Slotine-Li regressor of the assembly model
  restricted to the arm rows (arm subtrees do not see the object joint), the
  object's bracket is linear in ``(m, I)`` and written out from
  :func:`formulations.grasp.object_dynamics_terms` (``M_o = diag(m I, R I R^T)``,
  ``C_o = [[0, 0], [0, skew(omega) R I R^T]]``, ``G_o = -m g``), so the
  regressor reproduces *the same* ``C_c`` as :mod:`formulations.cooperative`
  (a different factorization of the Coriolis terms would change
  ``C_c xd_cr``).  Then ``R_r = J_c^-T Y_u(J_c^-1 xd_cr, J_c^-1 (xdd_cr - J_c' J_c^-1 xd_cr))``
  (:func:`qphybrid.laws.constraint_space.constraint_space_regressor`).
- Sampled-time integration, ``theta0``/``theta_bar`` and the idempotent call
  semantics are as in :mod:`qphybrid.laws.constraint_space`.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Callable, Mapping
from typing import Any, ClassVar, NamedTuple, cast

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from formulations._checks import as_vector, positive
from formulations.assembly import Assembly
from formulations.cooperative import CooperativeConstraintSpace, CooperativeTerms
from formulations.errors import NonFiniteError, ParameterError, ShapeError, UnknownNameError
from formulations.grasp import grasp_matrix
from formulations.regressor import N_BODY_PARAMETERS, SlotineLiRegressor, parameters
from formulations.spatial import skew
from qphybrid.context import StepContext
from qphybrid.laws.base import Demand, Law, check_same_model
from qphybrid.laws.constraint_space import ParameterAdaptation, constraint_space_regressor
from qphybrid.laws.grasp_geometry import GraspGeometry, measured_wrenches
from qphybrid.laws.tangent import SurfaceTangentTask, TaskLayout
from qphybrid.laws.targets import ForceMotionTargets, Targets, cooperative_forces
from qphybrid.laws.tasks import (
    OrientationTrajectory,
    SampledStates,
    TangentErrors,
    TangentTask,
    check_time,
    continuous_leakage,
    diagonal_gain,
    spd_gain,
)
from qphybrid.laws.trajectory import Trajectory
from qphybrid.tasks import AccelerationTask, ObjectAccelerationTask

__all__ = [
    "CooperativeComputedTorque",
    "CooperativeRegressor",
    "CooperativeRobustAdaptive",
    "CooperativeSignals",
    "InternalForceError",
    "internal_force_coordinates",
    "stack_grasp_wrenches",
]

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]
Target = ArrayLike | Callable[[float], ArrayLike]
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: Relative tolerance of the null-space check of a stacked internal wrench.
INTERNAL_FORCE_RTOL = 1e-8
# Pinocchio's order of the rotational inertia parameters: xx, xy, yy, xz, yz, zz (columns 4..9).
_INERTIA_BASIS = [(0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2)]


class InternalForceError(ParameterError):
    """A desired internal force that is not in the null space of ``Q_s`` (seed Part III eq 28)."""


def stack_grasp_wrenches(space: CooperativeConstraintSpace, wrenches: Mapping[str, ArrayLike]) -> Vector:
    """``F_s``: the arms' wrenches on the object stacked in the order of ``J_s`` (arm order).

    ``wrenches`` maps arm names to ``[force; torque]`` (6-D, planar ``[f_x, f_y,
    tau_z]``), e.g. :attr:`sim.plant.Plant.last_grasp_wrenches`; each grasp
    keeps its constrained components (a point grasp its force).
    """
    out = []
    for b, d in zip(space.blocks, space.d_g, strict=True):
        arm = space.assembly.grasps[b.entry].arm
        if arm not in wrenches:
            raise UnknownNameError("arm in the grasp wrenches", arm, list(wrenches))
        w = np.atleast_1d(np.asarray(wrenches[arm], dtype=float))
        full = 3 if space.planar else 6
        if w.shape not in ((full,), (d,)):
            raise ShapeError(f"the wrench of arm {arm!r} must have shape ({full},) or ({d},), got {w.shape}")
        out.append(as_vector(w[:d], d, f"wrench of arm {arm!r}"))
    return np.concatenate(out)


def internal_force_coordinates(
    terms: CooperativeTerms, F_int: ArrayLike, *, rtol: float = INTERNAL_FORCE_RTOL
) -> Vector:
    """The ``f_cl`` with ``S f_cl = F_int`` for a stacked internal wrench ``F_int`` (seed Part III eq 28).

    Raises :class:`InternalForceError` when ``F_int`` is not in the null space of
    ``Q_s``: when its manipulating part ``Q_s^+ Q_s F_int`` exceeds
    ``rtol (1 + |F_int|)``.  The message gives both norms and the resultant
    ``Q_s F_int`` it would exert on the object.
    """
    S, Q = terms.S, terms.Q_s
    F = as_vector(F_int, S.shape[0], "F_int (stacked internal wrench)")
    resultant = Q @ F
    outside = Q.T @ np.linalg.solve(Q @ Q.T, resultant)
    size = float(np.linalg.norm(outside))
    if size > rtol * (1.0 + float(np.linalg.norm(F))):
        raise InternalForceError(
            f"the desired internal force F_int = {F.tolist()} is not in the null space of Q_s: it exerts the resultant "
            f"Q_s F_int = {resultant.tolist()} on the object (component outside the null space {size:.3e} > "
            f"{rtol:g} (1 + |F_int|) = {rtol * (1.0 + float(np.linalg.norm(F))):.3e}). Give f_cl_d in the coordinates "
            "of the basis S instead, or project F_int with (I - Q_s^+ Q_s) yourself"
        )
    return np.asarray(np.linalg.solve(S.T @ S, S.T @ F), dtype=np.float64)


class CooperativeRegressor:
    """The joint-space regressor ``Y_u`` of the combined model eq 35 (arms + object), see the module notes.

    ``Y_u(q, v, x, y) @ parameters(assembly.model) == M_u y + C_u x + G_u`` with
    ``M_u, C_u, G_u`` exactly those of :class:`~formulations.cooperative.CooperativeConstraintSpace`.
    Call :meth:`__call__` right after ``space.terms(data, q, v)`` on the same ``data``.
    """

    def __init__(self, space: CooperativeConstraintSpace) -> None:
        asm = space.assembly
        if asm.obj is None:  # CooperativeConstraintSpace refuses this already
            raise ParameterError("CooperativeRegressor needs an assembly with an object")
        self.space = space
        self.assembly = asm
        self.arms = SlotineLiRegressor(asm.model)
        self.nparameters = self.arms.nparameters
        j = asm.object_joint
        self.object_columns = slice(N_BODY_PARAMETERS * (j - 1), N_BODY_PARAMETERS * j)
        self.gravity = np.asarray(asm.model.gravity.linear, dtype=float)
        self._act = np.asarray(asm.actuated_v, dtype=np.intp)

    def J_sL_dot(self, data: pin.Data, terms: CooperativeTerms) -> Matrix:
        """``d/dt J_sL`` with ``J_sL = (Q_s^T)^+ J_s`` (eq 25), from the kinematics left in ``data`` by ``terms``."""
        sp, asm, model = self.space, self.assembly, self.assembly.model
        p_c = data.oMf[asm.object_frame].translation
        twist = pin.getFrameVelocity(model, data, asm.object_frame, LWA).vector
        Q = terms.Q_s
        Q_dot = np.zeros_like(Q)
        J_s_dot = np.zeros_like(terms.J_s)
        row = col = 0
        r_list = []
        for b, d in zip(sp.blocks, sp.d_g, strict=True):
            r = data.oMf[b.frame_a].translation - p_c
            if sp.planar:
                r_dot = np.array([-r[1], r[0]]) * twist[5]
                Q_dot[2, col : col + 2] = np.array([-r_dot[1], r_dot[0]])
                r_list.append(r[:2])
            else:
                Q_dot[3:, col : col + 3] = skew(np.cross(twist[3:], r))
                r_list.append(r)
            Jd = pin.getFrameJacobianTimeVariation(model, data, b.frame_b, LWA)[b.selection]
            J_s_dot[row : row + d] = Jd[:, self._act]
            row += d
            col += d
        # Q is the grasp matrix at these offsets (a consistency check on the data's kinematics)
        if not np.allclose(grasp_matrix(np.array(r_list), sp.kinds), Q, atol=1e-9):
            raise ParameterError("CooperativeRegressor: data does not hold the kinematics of these terms")
        P = np.linalg.inv(Q @ Q.T)
        QTp = P @ Q
        QTp_dot = -P @ (Q_dot @ Q.T + Q @ Q_dot.T) @ P @ Q + P @ Q_dot
        return np.asarray(QTp_dot @ terms.J_s + QTp @ J_s_dot, dtype=np.float64)

    def _object(self, R: Matrix, omega: Vector, u: Vector, a: Vector) -> Matrix:
        """``Y_o`` with ``Y_o theta_o = M_o a + C_o u + G_o`` (object twist about the CoM, world frame)."""
        if self.space.planar:
            Y = np.zeros((3, N_BODY_PARAMETERS))
            Y[:2, 0] = a[:2] - self.gravity[:2]
            Y[2, 9] = a[2]
            return Y
        Y = np.zeros((6, N_BODY_PARAMETERS))
        Y[:3, 0] = a[:3] - self.gravity
        W = skew(omega)
        for col, (i, j) in enumerate(_INERTIA_BASIS, start=4):
            E = np.zeros((3, 3))
            E[i, j] = E[j, i] = 1.0
            I_w = R @ E @ R.T
            Y[3:, col] = I_w @ a[3:] + W @ I_w @ u[3:]
        return Y

    def __call__(
        self, data: pin.Data, terms: CooperativeTerms, q: Vector, v: Vector, qd_r: Vector, qdd_r: Vector
    ) -> Matrix:
        """``Y_u`` (``n_actuated x nparameters``) at the state of ``terms`` for the arms' ``qd_r, qdd_r``."""
        asm = self.assembly
        x_full, y_full = np.zeros(asm.nv), np.zeros(asm.nv)
        x_full[self._act], y_full[self._act] = qd_r, qdd_r
        Y = self.arms(q, v, x_full, y_full)[self._act]  # object columns are zero in the arm rows
        R = data.oMf[asm.object_frame].rotation
        twist = pin.getFrameVelocity(asm.model, data, asm.object_frame, LWA).vector
        omega = twist[3:]
        u = terms.J_sL @ qd_r
        a = terms.J_sL @ qdd_r + self.J_sL_dot(data, terms) @ qd_r
        Y[:, self.object_columns] += terms.J_sL.T @ self._object(R, omega, u, a)
        return np.asarray(Y, dtype=np.float64)


class CooperativeSignals(NamedTuple):
    """One evaluation of a Part III law at time ``t``.

    ``x_t, e_t, ed_t``: the object's tangent coordinates and errors (section 3.1);
    ``F_cl`` the measured ``[f_cl; lambda]`` (eq 33), ``F_cl_d`` the target,
    ``e_f = F_cl - F_cl_d`` and ``e_F`` its integral; ``internal_wrench_d = S f_cl,d``
    the commanded internal wrenches (stacked, eq 28); ``T_cs`` the
    constraint-space command and ``tau = J_c^T T_cs``; for the adaptive law the
    sliding variable ``x_cs``, the reference velocity ``xd_cr``, the estimate and
    the leakage at it.
    """

    t: float
    x_t: Vector
    e_t: Vector
    ed_t: Vector
    F_cl: Vector
    F_cl_d: Vector
    e_f: Vector
    e_F: Vector
    internal_wrench_d: Vector
    T_cs: Vector
    tau: Vector
    sliding: Vector | None = None
    xd_r: Vector | None = None
    theta_hat: Vector | None = None
    sigma: float | None = None


class _CooperativeLaw(Law):
    """Model, task, desired forces, measurement and signal record shared by the Part III laws."""

    def __init__(
        self,
        assembly: Assembly,
        x_td: Trajectory,
        *,
        lambda_d: Target | None,
        f_cl_d: Target | None,
        F_int_d: Target | None,
        k_f: ArrayLike,
        orientation: OrientationTrajectory | None,
        reference_q: ArrayLike | None,
        e_F0: ArrayLike | None,
    ) -> None:
        who = type(self).__name__
        if not isinstance(assembly, Assembly):
            raise ParameterError(
                f"{who} needs a formulations.assembly.Assembly (the controller's model), got {assembly!r}"
            )
        self.assembly = assembly
        self.space = CooperativeConstraintSpace(assembly, reference_q)
        self.data = assembly.create_data()
        sp = self.space
        self.m, self.m_c, self.l, self.N = sp.m, sp.m_c, sp.l, sp.n_joints
        self.n_t = sp.d_o - sp.m
        if sp.planar:
            n_pos, angular = 2 - sp.m, 1
        else:
            n_pos, angular = 3 - sp.m, 3
        self.n_positions = n_pos
        self.task = TangentTask(x_td, n_pos, angular, orientation, who)
        self.lambda_d, self.f_cl_d, self.F_int_d = cooperative_forces(
            who, self.m, self.m_c, sum(sp.d_g), lambda_d, f_cl_d, F_int_d
        )
        self.k_f = diagonal_gain(k_f, self.l, "k_f")
        e0 = np.zeros(self.l) if e_F0 is None else as_vector(e_F0, self.l, "e_F0")
        self._e_F0 = e0
        self.E_f = np.eye(self.N)[:, : self.l]
        self.E_t = np.eye(self.N)[:, self.l :]
        self._last: CooperativeSignals | None = None

    @property
    def n_actuated(self) -> int:
        """Size of the torque vector (all arm joints, arm order)."""
        return self.assembly.n_actuated

    # ------------------------------------------------------------------ pieces
    def _measure(
        self, t: float, q: Vector, v: Vector, given: tuple[Vector, Vector] | None
    ) -> tuple[CooperativeTerms, TangentErrors]:
        """The constraint-space terms and tangent errors at ``(q, v)``; ``given``: ``(M, h)`` at ``(q, v)``
        from the controller's step context (same model), so that only what it lacks is computed."""
        space = self.space
        terms = space.terms(self.data, q, v) if given is None else space.terms_given(self.data, q, v, *given)
        data, asm = self.data, self.assembly
        if self.m == 1:
            assert self.space.surface is not None
            p = data.oMf[self.space.contact_frame].translation
            positions = np.asarray(self.space.surface.tangent_coordinates(p), dtype=float)[: self.n_positions]
        else:
            positions = data.oMf[asm.object_frame].translation[: self.n_positions].copy()
        R = data.oMf[asm.object_frame].rotation
        return terms, self.task.errors(t, positions, R, terms.xd_c[self.l :])

    def _desired_forces(self, t: float, terms: CooperativeTerms) -> tuple[Vector, Vector]:
        """``(F_cl,d, S f_cl,d)`` at ``t`` (raises :class:`InternalForceError` for a bad ``F_int_d``)."""
        if self.F_int_d is not None:
            f_cl = internal_force_coordinates(terms, self.F_int_d(t))
        else:
            assert self.f_cl_d is not None
            f_cl = self.f_cl_d(t)
        lam = self.lambda_d(t) if self.lambda_d is not None else np.zeros(0)
        return np.r_[f_cl, lam], terms.S @ f_cl

    def _measured_forces(self, terms: CooperativeTerms, F_s: Vector, lam: Vector) -> Vector:
        S = terms.S
        return np.r_[np.linalg.solve(S.T @ S, S.T @ F_s), lam]

    def _inputs(
        self, q: ArrayLike, v: ArrayLike, F_s: ArrayLike | Mapping[str, ArrayLike], lam: ArrayLike | None
    ) -> tuple[Vector, Vector, Vector, Vector]:
        q_ = as_vector(q, self.assembly.nq, "q")
        v_ = as_vector(v, self.assembly.nv, "v")
        if isinstance(F_s, Mapping):
            Fs = stack_grasp_wrenches(self.space, F_s)
        else:
            Fs = as_vector(F_s, sum(self.space.d_g), "F_s (stacked grasp wrenches)")
        if self.m == 1:
            if lam is None:
                raise ParameterError(f"{type(self).__name__}: pass lam, the measured normal force of the surface [N]")
            lam_ = as_vector(np.atleast_1d(np.asarray(lam, dtype=float)), 1, "lam")
        else:
            if lam is not None and np.size(lam) != 0:
                raise ShapeError(f"{type(self).__name__}: lam given but the assembly has no surface contact")
            lam_ = np.zeros(0)
        return q_, v_, Fs, lam_

    @abstractmethod
    def _evaluate(
        self, t: float, q: Vector, v: Vector, F_s: Vector, lam: Vector, given: tuple[Vector, Vector] | None = None
    ) -> CooperativeSignals: ...

    # ------------------------------------------------------------------ public API
    def step(
        self,
        t: float,
        q: ArrayLike,
        v: ArrayLike,
        F_s: ArrayLike | Mapping[str, ArrayLike],
        lam: ArrayLike | None = None,
    ) -> CooperativeSignals:
        """Evaluate the law at ``t`` and the assembly state ``(q, v)`` (object included).

        ``F_s`` are the measured grasp wrenches (stacked in arm order, or a
        mapping arm -> wrench such as the plant's ``last_grasp_wrenches``),
        ``lam`` the measured normal force of the surface (when there is one).
        """
        return self._step(check_time(t), *self._inputs(q, v, F_s, lam))

    def _step(
        self, t: float, q: Vector, v: Vector, F_s: Vector, lam: Vector, given: tuple[Vector, Vector] | None = None
    ) -> CooperativeSignals:
        """:meth:`step` on checked inputs (``given``: see :meth:`_measure`)."""
        rec = self._evaluate(t, q, v, F_s, lam, given)
        if not np.all(np.isfinite(rec.tau)):
            raise NonFiniteError(f"{type(self).__name__} produced a non-finite torque {rec.tau} at t={t}")
        self._last = rec
        return rec

    def torque(
        self,
        t: float,
        q: ArrayLike,
        v: ArrayLike,
        F_s: ArrayLike | Mapping[str, ArrayLike],
        lam: ArrayLike | None = None,
    ) -> Vector:
        """The arms' joint torques ``T_s = J_c^T T_cs`` (shape ``(n_actuated,)``)."""
        return self.step(t, q, v, F_s, lam).tau.copy()

    def signals(self) -> CooperativeSignals | None:
        """The record of the last call, or ``None``."""
        return self._last

    def reset(self) -> None:
        """Forget the last record and restore the initial internal states."""
        self._last = None

    # ------------------------------------------------------------------ the one law interface
    def check(self, assembly: Assembly) -> None:
        check_same_model(self.assembly, assembly, type(self).__name__)

    def _measured(self, m: StepContext) -> tuple[Any, Vector | None]:
        who = type(self).__name__
        return m.measured_wrenches(who), np.array([m.surface_force(0, who)]) if self.m else None

    def _demand(self, rec: CooperativeSignals) -> Demand:
        return Demand(rec, tau=rec.tau, error=rec.e_t, sliding=rec.sliding, estimate=rec.theta_hat, force_error=rec.e_f)

    def update(self, t: float, m: StepContext, realization: str) -> Demand:
        """The law's torque ``T_s = J_c^T T_cs`` at the measured state and forces (the torque realization)."""
        F_s, lam = self._measured(m)
        given = (m.M, m.h) if m.model is self.assembly.model else None  # the context's M and h are this model's
        return self._demand(self._step(check_time(t), *self._inputs(m.q, m.v, F_s, lam), given))


class CooperativeComputedTorque(_CooperativeLaw):
    """The modified computed torque of Part III eq 41 (Theorem 1: exact model, ``T_uc = 0``).

    ``T_cs = M_c E_t (xdd_td - k_v ed_t - k_p e_t) + C_c xd_c + G_c + E_f (F_cl,d - k_f e_F)``,
    ``e_F = int (F_cl - F_cl,d) dt``, ``T_s = J_c^T T_cs``.  Eq 43: ``e_t'' +
    k_v e_t' + k_p e_t = 0``; eq 44: ``e_f + k_f e_F = 0``, so the force errors
    decay at the rates ``k_f`` from ``-k_f e_F(0)``.

    Parameters
    ----------
    assembly:
        the controller's model (exact for Theorem 1): arms, object, grasps, at most one surface.
    x_td:
        desired tangent motion of the object (module notes), two derivatives.
    lambda_d:
        desired normal force on the surface [N] (required iff there is a surface).
    f_cl_d, F_int_d:
        desired internal force, in the S-coordinates or as a stacked wrench (module notes); default 0.
    k_p, k_v:
        positive diagonal tangent gains (size ``d_o - m``).
    k_f:
        positive diagonal integral force gain (size ``l = m_c + m``).
    reference_q:
        passed to :class:`~formulations.cooperative.CooperativeConstraintSpace` (grasp sets without a built-in basis).
    e_F0:
        initial force integral (the seed starts at 0).
    """

    def __init__(
        self,
        assembly: Assembly,
        x_td: Trajectory,
        *,
        k_p: ArrayLike,
        k_v: ArrayLike,
        k_f: ArrayLike,
        lambda_d: Target | None = None,
        f_cl_d: Target | None = None,
        F_int_d: Target | None = None,
        orientation: OrientationTrajectory | None = None,
        reference_q: ArrayLike | None = None,
        e_F0: ArrayLike | None = None,
    ) -> None:
        super().__init__(
            assembly,
            x_td,
            lambda_d=lambda_d,
            f_cl_d=f_cl_d,
            F_int_d=F_int_d,
            k_f=k_f,
            orientation=orientation,
            reference_q=reference_q,
            e_F0=e_F0,
        )
        self.targets = ForceMotionTargets(
            type(self).__name__, self.n_t, self.l, k_p=k_p, k_v=k_v, k_f=self.k_f, e0=self._e_F0
        )
        self.k_p, self.k_v = self.targets.k_p, self.targets.k_v
        self.states = self.targets.states
        self._targets: tuple[Targets, Matrix] | None = None
        self._geometry: GraspGeometry | None = None

    def reset(self) -> None:
        """Forget the last record; ``e_F`` back to ``e_F0``."""
        super().reset()
        self.targets.reset()

    def _evaluate(
        self, t: float, q: Vector, v: Vector, F_s: Vector, lam: Vector, given: tuple[Vector, Vector] | None = None
    ) -> CooperativeSignals:
        terms, err = self._measure(t, q, v, given)
        F_cl_d, internal = self._desired_forces(t, terms)
        F_cl = self._measured_forces(terms, F_s, lam)
        tg = self.targets(t, err, F_cl, F_cl_d)  # eqs 43-44, shared with CooperativeAccelerationLaw
        self._targets = (tg, terms.S)
        T_cs = terms.M_c @ (self.E_t @ tg.xdd_t) + terms.C_c @ terms.xd_c + terms.G_c + self.E_f @ tg.force_star
        return CooperativeSignals(
            t=t,
            x_t=err.x_t,
            e_t=err.e_t,
            ed_t=err.ed_t,
            F_cl=F_cl,
            F_cl_d=F_cl_d,
            e_f=tg.e_force,
            e_F=tg.e_integral,
            internal_wrench_d=internal,
            T_cs=T_cs,
            tau=terms.to_joint_space(T_cs),
        )

    # ------------------------------------------------------------------ the one law interface
    realizations: ClassVar[tuple[str, ...]] = ("acceleration", "torque")

    def realization(self, assembly: Assembly, asked: str = "auto") -> tuple[str, str]:
        """Accelerations and forces (eqs 43-44) when the grasps have an explicit internal-force basis."""
        self.check(assembly)
        if asked == "torque":
            return "torque", "the closed form T_s = J_c^T T_cs as the torque target (asked for)"
        try:
            self._geometry = GraspGeometry(assembly)
        except ParameterError as exc:
            reason = f"no explicit internal-force basis for these grasps ({exc})"
            if asked == "acceleration":
                raise ParameterError(
                    f"{type(self).__name__} cannot be realized as accelerations and forces: {reason}"
                ) from exc
            return "torque", reason
        return "acceleration", "Part III eqs 43-44: object tangent acceleration and F_cl*"

    def constrained_rows(self) -> int:
        return sum(self.space.d_g)

    def update(self, t: float, m: StepContext, realization: str) -> Demand:
        """Eq 41's torque; for the acceleration realization also the object task, ``lambda*`` and ``S f_cl*``."""
        if realization != "acceleration":
            return super().update(t, m, realization)
        geo = self._geometry if self._geometry is not None else GraspGeometry(self.assembly)
        self._geometry = geo
        _, lam = self._measured(m)
        d = self._demand(self.step(t, m.q, m.v, measured_wrenches(geo, m, type(self).__name__), lam))
        tg, S = cast(tuple[Targets, Matrix], self._targets)
        task: AccelerationTask
        layout = TaskLayout(self.task.n_positions, self.task.angular, self.space.planar)
        if self.m == 1:
            assert self.space.surface is not None
            task = SurfaceTangentTask("contact0", self.space.surface, layout, tg.xdd_t, hard=True)
        else:
            task = ObjectAccelerationTask(tg.xdd_t, hard=True)
        f_int = (S @ tg.force_star[: self.m_c])[geo.to_qp]  # eq 28's S f_cl*, in the QP's grasp-row order
        lam_star = tg.force_star[self.m_c :] if self.m else None
        return d._replace(tasks=(task,), lam=lam_star, f_int=f_int, xdd_t=tg.xdd_t)


class CooperativeRobustAdaptive(_CooperativeLaw):
    """Robust hybrid adaptive control of Part III eqs 45-49 (Theorem 2).

    ``xd_cr = E_t (xd_td - k_u e_t)``, ``x_cs = xd_c - xd_cr`` (section 3.2),
    ``T_cs = R_r(x_c, xd_c, xd_cr, xdd_cr) Theta_hat - k x_cs + E_f (F_cl,d - k_f e_F)`` (eq 47, read with eq 50),
    ``Theta_hat' = -Gamma^-1 (R_r^T x_cs + sigma(Theta_hat) Theta_hat)`` (eq 48), sigma of eq 49,
    ``T_s = J_c^T T_cs``.

    ``assembly`` is the controller's nominal model; ``Theta_hat(0)`` its
    :func:`~formulations.regressor.parameters` (arms' bodies, then the object)
    unless ``theta0`` is given.  ``k`` SPD (``N x N``), ``k_u`` positive
    diagonal (``d_o - m``), ``k_f`` positive diagonal (``l``), ``Gamma`` SPD,
    ``sigma0 > 0``, ``theta_bar`` the seed's ``Theta_0 > |Theta|``.  Other
    arguments as :class:`CooperativeComputedTorque`.
    """

    def __init__(
        self,
        assembly: Assembly,
        x_td: Trajectory,
        *,
        k: ArrayLike,
        k_u: ArrayLike,
        k_f: ArrayLike,
        Gamma: ArrayLike,
        sigma0: float,
        theta_bar: float,
        theta0: ArrayLike | None = None,
        lambda_d: Target | None = None,
        f_cl_d: Target | None = None,
        F_int_d: Target | None = None,
        orientation: OrientationTrajectory | None = None,
        reference_q: ArrayLike | None = None,
        e_F0: ArrayLike | None = None,
    ) -> None:
        super().__init__(
            assembly,
            x_td,
            lambda_d=lambda_d,
            f_cl_d=f_cl_d,
            F_int_d=F_int_d,
            k_f=k_f,
            orientation=orientation,
            reference_q=reference_q,
            e_F0=e_F0,
        )
        self.k = spd_gain(k, self.N, "k")
        self.k_u = diagonal_gain(k_u, self.n_t, "k_u")
        self.regressor = CooperativeRegressor(self.space)
        P = self.regressor.nparameters
        self.theta0 = parameters(assembly.model) if theta0 is None else as_vector(theta0, P, "theta0")
        self.adaptation = ParameterAdaptation(Gamma, P, sigma0=sigma0, theta_bar=theta_bar, leakage=continuous_leakage)
        self.states = SampledStates(type(self).__name__, {"theta": self.theta0, "e_F": self._e_F0})

    @property
    def theta_hat(self) -> Vector:
        """The current estimate (``theta0`` before the first call)."""
        return self.states.current()["theta"]

    def reset(self) -> None:
        """Forget the last record; estimate and force integral back to their initial values."""
        super().reset()
        self.states.reset()

    def reason(self, realization: str) -> str:
        return (
            "the robust adaptive law (Part III eqs 45-49) is T_cs = R_r Theta_hat - k x_cs + E_f (...): an "
            "acceleration target would need M_c^-1 of a model (J_c^-1 and the nominal Theta_0); the closed-form "
            "torque is the QP's target tau*"
        )

    def ultimate_bound(self, d_m: float) -> tuple[float, float]:
        """Theorem 2's ball for ``d_m >= sup |J_c^-T T_us|``: ``(d_m / rho_min(k), d_m / (rho_min(k) min k_u))``.

        The first bounds ``|x_ts|`` (Delta_f, with the seed's ``rho_max`` read
        as ``rho_min``, see the module notes), the second ``|e_t|`` (Part II Lemma 1).
        """
        d_m = positive(d_m, "d_m", strict=False)
        rho = float(np.linalg.eigvalsh(self.k)[0])
        return d_m / rho, d_m / (rho * float(np.min(self.k_u)))

    def _evaluate(
        self, t: float, q: Vector, v: Vector, F_s: Vector, lam: Vector, given: tuple[Vector, Vector] | None = None
    ) -> CooperativeSignals:
        terms, err = self._measure(t, q, v, given)
        F_cl_d, internal = self._desired_forces(t, terms)
        F_cl = self._measured_forces(terms, F_s, lam)
        e_f = F_cl - F_cl_d
        xd_cr = self.E_t @ (err.xd_td - self.k_u * err.e_t)
        xdd_cr = self.E_t @ (err.xdd_td - self.k_u * err.ed_t)
        s = terms.xd_c - xd_cr
        R = constraint_space_regressor(
            lambda a, b: self.regressor(self.data, terms, q, v, a, b), terms.J_c, terms.J_c_dot, xd_cr, xdd_cr
        )
        dt, st = self.states.base(t)
        theta = st["theta"]
        e_F = st["e_F"]
        if dt is not None:
            theta = self.adaptation.advance(theta, R.T @ s, dt)
            e_F = e_F + dt * e_f
        sigma = self.adaptation.sigma(theta)
        self.states.accept(t, {"theta": theta, "e_F": e_F})
        T_cs = R @ theta - self.k @ s + self.E_f @ (F_cl_d - self.k_f * e_F)
        return CooperativeSignals(
            t=t,
            x_t=err.x_t,
            e_t=err.e_t,
            ed_t=err.ed_t,
            F_cl=F_cl,
            F_cl_d=F_cl_d,
            e_f=e_f,
            e_F=e_F,
            internal_wrench_d=internal,
            T_cs=T_cs,
            tau=terms.to_joint_space(T_cs),
            sliding=s,
            xd_r=xd_cr,
            theta_hat=theta.copy(),
            sigma=sigma,
        )
