r"""The acceleration-level forms of the seed's computed-torque laws, for any arms (redundant too).

:class:`SurfaceAccelerationLaw` (Part II eqs 29-32) and :class:`CooperativeAccelerationLaw`
(Part III eq 41) give the modified computed torque at the acceleration/force level,

    xdd_t* = xdd_td - k_v ed_t - k_p e_t,      F_cl* = F_cl,d - k_f e_F,

which is what eqs 35-36 (Part II) and 43-44 (Part III) say the closed-form torque achieves in
the exact model.  They share their targets with :class:`~qphybrid.laws.HybridComputedTorque`
and :class:`~qphybrid.laws.CooperativeComputedTorque` (:mod:`qphybrid.laws.targets`) but compute
no torque, so they accept redundant arms (7-DoF): the QP turns the targets into torques (the
tasks plus a posture task, no ``J_c^-1``; ``docs/architecture.md``, "Redundancy").

Conventions are those of the laws (:mod:`qphybrid.laws.constraint_space`,
:mod:`qphybrid.laws.cooperative`): ``x_f`` penetration, normal forces positive when pressing,
tangent coordinates the surface's ``phi_t``, angular errors ``log3(R R_d^T)``, the internal
force ``f_cl`` in the coordinates of ``S``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping
from typing import Any, ClassVar, Literal, NamedTuple, cast

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from formulations._checks import as_vector
from formulations._linalg import cho_substitute, cholesky, product_upper, spd_solve
from formulations.assembly import Assembly
from formulations.constraint_kernel import _place
from formulations.cooperative import check_part3_assembly
from formulations.errors import NonFiniteError, ParameterError, ShapeError
from formulations.grasp import grasp_matrix
from formulations.jit import kernel
from formulations.surfaces import Plane
from qphybrid._checks import new_tuple, trusted
from qphybrid.context import StepContext
from qphybrid.laws.base import Demand, Law, check_same_model
from qphybrid.laws.cooperative import internal_force_coordinates
from qphybrid.laws.grasp_geometry import (
    GraspGeometry,
    _fill_weld_basis,
    _resplit,
    internal_force_basis,
    measured_wrenches,
    stack_wrenches,
)
from qphybrid.laws.tangent import (
    SurfaceTangentTask,
    TaskLayout,
    exact_surface,
    surface_contact,
    tangent_measurement,
)
from qphybrid.laws.targets import ForceMotionTargets, Targets, cooperative_forces
from qphybrid.laws.tasks import (
    ConstantOrientation,
    DesiredVector,
    OrientationPoint,
    OrientationTrajectory,
    TangentErrors,
    TangentTask,
    _tangent_errors,
    check_time,
    log3,
)
from qphybrid.laws.trajectory import PolynomialTrajectory, Trajectory, _polynomial_point
from qphybrid.tasks import AccelerationTask, ObjectAccelerationTask

__all__ = ["AccelerationSignals", "CooperativeAccelerationLaw", "SurfaceAccelerationLaw"]

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
Target = ArrayLike | Callable[[float], ArrayLike]


class AccelerationSignals(NamedTuple):
    """One evaluation of an acceleration-level law at time ``t``.

    ``x_t, e_t, ed_t`` the tangent coordinates and errors (Part II eq 29, Part III section 3.1);
    ``xdd_t_star`` the commanded tangent acceleration ``xdd_td - k_v ed_t - k_p e_t``;
    ``force`` the measured force vector (Part II: ``[lambda]``; Part III: ``F_cl = [f_cl; lambda]``,
    eq 33), ``force_d`` its target, ``e_force = force - force_d`` (eqs 30a, 41),
    ``e_force_integral`` its integral (``e_Lambda`` eq 30b, ``e_F``), ``force_star`` the commanded
    ``force_d - k_f e_force_integral`` (eqs 31, 41); ``internal_wrench_star = S f_cl*`` the commanded
    internal wrenches in arm order (Part III; ``None`` for Part II); ``x_f`` the penetration (Part II).
    """

    t: float
    x_t: Vector
    e_t: Vector
    ed_t: Vector
    xdd_t_star: Vector
    force: Vector
    force_d: Vector
    e_force: Vector
    e_force_integral: Vector
    force_star: Vector
    internal_wrench_star: Vector | None = None
    x_f: float | None = None


def own_kinematics(m: StepContext, assembly: Assembly, data: pin.Data) -> pin.Data:
    """The kinematics a law reads: the step's when ``m`` is of the law's own model, else computed on ``data``."""
    if m.model is assembly.model:
        return m.data
    pin.forwardKinematics(assembly.model, data, m.q, m.v)
    pin.updateFramePlacements(assembly.model, data)
    return data


class SurfaceAccelerationLaw(Law):
    """Part II eqs 29-32 at the acceleration/force level, for any arm on a rigid surface (redundant too).

    ``xdd_t* = xdd_td - k_v ed_t - k_p e_t`` and ``lambda* = lambda_d - k_f e_Lambda`` with
    ``e_Lambda = int (lambda - lambda_d) dt`` (eq 30b): what :class:`~qphybrid.laws.HybridComputedTorque`'s
    torque achieves in the exact model (eqs 35-36), from the same targets
    (:class:`~qphybrid.laws.targets.ForceMotionTargets`).  The QP realizes both (plus the
    constraint ``x_f'' = 0``); no ``J_w^-1`` is formed, so a 7-DoF arm is fine (the controller
    adds a null-space posture task).

    ``task`` names the tangent coordinates: ``"planar point"`` (the seed's two-link on the
    wall, ``x_t = y``), ``"planar pose"`` (``[y, theta]``) or ``"spatial pose"`` (two surface
    coordinates and the orientation, ``orientation=`` required); default by the number of
    joints (2, 3, else spatial).  Gains, ``lambda_d``, ``e_Lambda0`` and the sampled-time
    semantics as :class:`~qphybrid.laws.HybridComputedTorque`.
    """

    realizations: ClassVar[tuple[str, ...]] = ("acceleration",)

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
        task: Literal["planar point", "planar pose", "spatial pose"] | None = None,
        orientation: OrientationTrajectory | None = None,
        e_Lambda0: float = 0.0,
    ) -> None:
        who = type(self).__name__
        sc = surface_contact(assembly, contact, task, who, elastic=False)
        self.assembly = assembly
        self.contact = contact
        self.surface, self.layout, self.frame_name, self.frame = sc
        self.data = assembly.create_data()
        self.task = TangentTask(x_td, self.layout.n_positions, self.layout.angular, orientation, who)
        self.lambda_d = DesiredVector(lambda_d, 1, "lambda_d")
        e0 = as_vector(np.atleast_1d(np.asarray(e_Lambda0, dtype=float)), 1, "e_Lambda0")
        self.targets = ForceMotionTargets(who, self.layout.dim, 1, k_p=k_p, k_v=k_v, k_f=k_f, e0=e0)
        self.k_p, self.k_v, self.k_f = self.targets.k_p, self.targets.k_v, self.targets.k_f
        self.states = self.targets.states
        self._last: AccelerationSignals | None = None

    @property
    def n_actuated(self) -> int:
        """Size of the torque vector the controller produces."""
        return self.assembly.n_actuated

    # ------------------------------------------------------------------ the law
    def _evaluate(self, t: float, data: pin.Data, force: float, ctx: StepContext | None = None) -> AccelerationSignals:
        model = self.assembly.model
        pin.updateFramePlacement(model, data, self.frame)
        err, x_f = tangent_measurement(
            self.task, self.layout, t, self.surface, data, model, self.frame, self.frame, ctx
        )
        tg = self.targets(t, err, np.array([force]), self.lambda_d(t))
        rec = _signals(t, err, np.array([force]), tg, None, x_f)
        _check_finite(rec, type(self).__name__)
        self._last = rec
        return rec

    def step(self, t: float, q: ArrayLike, v: ArrayLike, force: float | ArrayLike) -> AccelerationSignals:
        """The targets at ``t``, state ``(q, v)`` and measured normal force (N, > 0 pressing)."""
        t = check_time(t)
        asm = self.assembly
        q_ = as_vector(q, asm.nq, "q")
        v_ = as_vector(v, asm.nv, "v")
        lam = float(as_vector(np.atleast_1d(np.asarray(force, dtype=float)), 1, "force")[0])
        pin.forwardKinematics(asm.model, self.data, q_, v_)
        return self._evaluate(t, self.data, lam)

    def update(self, t: float, m: StepContext, realization: str) -> Demand:
        """The hard tangent task and the normal force ``lambda*`` (the step's kinematics, no recomputation)."""
        t = check_time(t)
        force = m.surface_force(self.contact, type(self).__name__)
        data = own_kinematics(m, self.assembly, self.data)
        rec = self._evaluate(t, data, force, m if data is m.data else None)
        task = _tangent_task(self.frame_name, self.surface, self.layout, rec.xdd_t_star)
        return _demand(rec, (task,), rec.force_star, None)

    # ------------------------------------------------------------------ the interface
    def check(self, assembly: Assembly) -> None:
        check_same_model(self.assembly, assembly, type(self).__name__)

    def realization(self, assembly: Assembly, asked: str = "auto") -> tuple[str, str]:
        self.check(assembly)
        who = type(self).__name__
        if asked == "torque":
            raise ParameterError(f"{who} computes no torque (it is the acceleration-level law); use 'auto'")
        exact, rigid = exact_surface(assembly, self.contact)
        if not exact:
            raise ParameterError(
                f"{who}: the acceleration realization needs exactly one rigid surface contact in the "
                f"nominal_assembly, its own contact{self.contact}; got {rigid}"
            )
        return "acceleration", "the acceleration-level form of Part II eqs 29-32"

    def constrained_rows(self) -> int:
        return self.layout.dim + 1

    def signals(self) -> AccelerationSignals | None:
        """The record of the last call, or ``None``."""
        return self._last

    def reset(self) -> None:
        """Forget the last record; ``e_Lambda`` back to ``e_Lambda0``."""
        self._last = None
        self.targets.reset()


class CooperativeAccelerationLaw(Law):
    """Part III eq 41 at the acceleration/force level, for any arms holding one object (redundant too).

    ``xdd_t* = xdd_td - k_v ed_t - k_p e_t`` (object tangent motion, eq 43) and
    ``F_cl* = F_cl,d - k_f e_F`` with ``F_cl = [f_cl; lambda]`` (eq 33) and
    ``e_F = int (F_cl - F_cl,d) dt`` (eq 44): what :class:`~qphybrid.laws.CooperativeComputedTorque`'s
    torque achieves in the exact model, from the same targets
    (:class:`~qphybrid.laws.targets.ForceMotionTargets`).  The QP realizes the tangent
    acceleration, the normal force ``lambda*`` and the internal wrench ``S f_cl*``, and the
    load-sharing metric splits the rest (eq 28); no ``J_c^-1`` is formed, so 7-DoF arms are fine.

    Tangent coordinates: with a surface (m = 1) the surface coordinates ``phi_t`` of the
    object's contact point, without one (m = 0) the CoM position; then the object's planar
    angle or orientation (``orientation=`` for spatial scenes).  The measured velocities are
    the object's own (on the constraint manifold they equal ``J_t J_sL qd_s``).  The internal
    force ``f_cl`` is in the coordinates of :func:`~qphybrid.laws.grasp_geometry.internal_force_basis`
    (the laws' basis), the measured one is ``(S^T S)^-1 S^T F_s``; a stacked ``F_int_d`` must lie
    in the null space of ``Q_s`` (else :class:`~qphybrid.laws.InternalForceError`, as the laws).
    Gains and the sampled-time semantics as :class:`~qphybrid.laws.CooperativeComputedTorque`.
    """

    realizations: ClassVar[tuple[str, ...]] = ("acceleration",)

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
        who = type(self).__name__
        if not isinstance(assembly, Assembly):
            raise ParameterError(f"{who} needs a formulations.assembly.Assembly, got {assembly!r}")
        rigid = check_part3_assembly(assembly, who, "use SurfaceAccelerationLaw")
        self.assembly = assembly
        self.geometry = GraspGeometry(assembly, reference_q)
        self.data = assembly.create_data()
        self.m = len(rigid)
        self.surface = rigid[0].surface if rigid else None
        planar = assembly.planar
        d_o = 3 if planar else 6
        self.m_c = self.geometry.n_rows - d_o
        if self.m_c < 0:
            raise ParameterError(f"{who}: the grasps constrain {self.geometry.n_rows} < {d_o} object directions")
        self.l = self.m_c + self.m
        self.layout = TaskLayout((2 if planar else 3) - self.m, 1 if planar else 3, planar)
        self.n_t = self.layout.dim
        self.frame = assembly.model.getFrameId("contact0") if self.m else assembly.object_frame
        self.task = TangentTask(x_td, self.layout.n_positions, self.layout.angular, orientation, who)
        self.lambda_d, self.f_cl_d, self.F_int_d = cooperative_forces(
            who, self.m, self.m_c, self.geometry.n_rows, lambda_d, f_cl_d, F_int_d
        )
        # [f_cl,d; lambda_d] once when both are constants (read-only)
        self._F_cl_d: Vector | None = None
        if self.f_cl_d is not None and self.f_cl_d.constant is not None:
            lam_d = self.lambda_d.constant if self.lambda_d is not None else np.zeros(0)
            if lam_d is not None:
                self._F_cl_d = np.concatenate((self.f_cl_d.constant, lam_d))
                self._F_cl_d.flags.writeable = False
        e0 = np.zeros(self.l) if e_F0 is None else as_vector(e_F0, self.l, "e_F0")
        self.targets = ForceMotionTargets(who, self.n_t, self.l, k_p=k_p, k_v=k_v, k_f=k_f, e0=e0)
        self.k_p, self.k_v, self.k_f = self.targets.k_p, self.targets.k_v, self.targets.k_f
        self.states = self.targets.states
        self._no_force = np.zeros(0)
        self._last: AccelerationSignals | None = None
        self._fused = _FusedStep.of(self)

    @property
    def n_actuated(self) -> int:
        """Size of the torque vector the controller produces."""
        return self.assembly.n_actuated

    # ------------------------------------------------------------------ the law
    def _evaluate(
        self, t: float, data: pin.Data, r: Matrix, Fs: Vector, lam: Vector, ctx: StepContext | None = None
    ) -> AccelerationSignals:
        asm = self.assembly
        model = asm.model
        pin.updateFramePlacement(model, data, self.frame)
        pin.updateFramePlacement(model, data, asm.object_frame)
        err, _ = tangent_measurement(
            self.task, self.layout, t, self.surface, data, model, self.frame, asm.object_frame, ctx
        )
        geo = self.geometry
        S = internal_force_basis(r, geo.kinds, geo.planar, geo.S_ref)
        F_cl_d = self._F_cl_d
        if F_cl_d is None:
            if self.F_int_d is not None:
                terms = cast(Any, _GraspTerms(grasp_matrix(r, geo.kinds), S))  # .Q_s and .S are what it reads
                f_cl_d = internal_force_coordinates(terms, self.F_int_d(t))
            else:
                assert self.f_cl_d is not None
                f_cl_d = self.f_cl_d(t)
            F_cl_d = np.concatenate((f_cl_d, self.lambda_d(t))) if self.lambda_d is not None else f_cl_d
        F_cl = np.empty(self.l)  # [f_cl; lambda] (eq 33)
        F_cl[self.m_c :] = lam
        if not _basis_coordinates(S, Fs, F_cl):  # f_cl = (S^T S)^-1 S^T F_s, S of full column rank
            F_cl[: self.m_c] = spd_solve(S.T @ S, S.T @ Fs)  # not numerically positive definite: LU
        tg = self.targets(t, err, F_cl, F_cl_d)
        rec = _signals(t, err, F_cl, tg, S @ tg.force_star[: self.m_c], None)
        _check_finite(rec, type(self).__name__)
        self._last = rec
        return rec

    def _surface_lam(self, lam: ArrayLike | None) -> Vector:
        if self.m == 1:
            if lam is None:
                raise ParameterError(f"{type(self).__name__}: pass lam, the measured normal force of the surface [N]")
            return as_vector(np.atleast_1d(np.asarray(lam, dtype=float)), 1, "lam")
        if lam is not None and np.size(lam) != 0:
            raise ShapeError(f"{type(self).__name__}: lam given but the assembly has no surface contact")
        return self._no_force

    def step(
        self,
        t: float,
        q: ArrayLike,
        v: ArrayLike,
        F_s: Mapping[str, ArrayLike] | ArrayLike,
        lam: ArrayLike | None = None,
    ) -> AccelerationSignals:
        """The targets at ``t`` and the assembly state ``(q, v)``, from the measured wrenches and normal force.

        ``F_s`` as :meth:`qphybrid.laws.CooperativeComputedTorque.step` (a mapping arm -> wrench
        or the stack in arm order), ``lam`` the measured surface force (when there is one).
        """
        t = check_time(t)
        asm = self.assembly
        q_ = as_vector(q, asm.nq, "q")
        v_ = as_vector(v, asm.nv, "v")
        Fs = stack_wrenches(self.geometry, F_s)
        lam_ = self._surface_lam(lam)
        pin.forwardKinematics(asm.model, self.data, q_, v_)
        pin.updateFramePlacements(asm.model, self.data)
        return self._evaluate(t, self.data, self.geometry.offsets(self.data), Fs, lam_)

    def update(self, t: float, m: StepContext, realization: str) -> Demand:
        """The hard object task, ``lambda*`` and ``S f_cl*`` at the step's kinematics and measured forces.

        The common case (welds, a plane or no surface, a :class:`PolynomialTrajectory`, constant
        desired forces and orientation, the plant's wrenches) takes one compiled call,
        :func:`_cooperative_step`; anything else, or anything that call refuses (a non-finite
        value, a basis or ``Q Q^T`` not numerically positive definite), the general path, which
        gives the same numbers or raises.
        """
        fu = self._fused
        if fu is None or m.model is not fu.model or t.__class__ is not float or t - t != 0.0:
            return self._update(t, m)
        ws, sf, st = m.grasp_wrenches, m.surface_forces, self.states
        try:
            lam = float(sf["contact0"]) if fu.m else 0.0
            if fu.pair:
                w0, w1 = ws[fu.arms[0]], ws[fu.arms[1]]
                if not (
                    w0.__class__ is w1.__class__ is np.ndarray
                    and w0.dtype == _F64 == w1.dtype
                    and w0.shape == w1.shape == fu.full
                ):
                    return self._update(t, m)
            else:
                w0, w1 = stack_wrenches(self.geometry, ws), self._no_force
        except (KeyError, TypeError, ValueError, AttributeError, IndexError):
            return self._update(t, m)  # it names what is wrong
        bound = m.constants.get(self)  # the context's frame memory, once per context
        if bound is None:
            bound = fu.bind(self, m)
        if not bound:
            return self._update(t, m)
        tr = fu.trajectory
        dt, kept_states = st.base(t)  # idempotent at the same t; an earlier t raises
        e_prev = kept_states["e_F"]
        W = m.internal_metric
        r = m.grasp_offsets
        Q, QWp = (m.grasp_matrix, m.generalized_inverse(W)) if W is not None else (_NO_MATRIX, _NO_MATRIX)
        buf, kept = np.empty(fu.size), np.empty(self.l)
        if tr.t0 is not fu.t0 or tr.hold is not fu.hold or not _cooperative_step(
            t, dt or 0.0, lam, tr.coefficients, fu.ints, fu.consts, self.targets.gains, bound[0], bound[1], bound[2],
            r, Q, QWp, w0, w1, e_prev, buf, kept,
        ):  # fmt: skip
            return self._update(t, m)
        st.keep(t, {"e_F": kept})
        v = fu.views
        xdd, e_t, e_F, F_star = buf[v[3]], buf[v[1]], buf[v[5]], buf[v[7]]
        rec = new_tuple(
            AccelerationSignals,
            (t, buf[v[0]], e_t, buf[v[2]], xdd, buf[v[4]], self._F_cl_d, e_F, buf[v[6]], F_star, buf[v[8]], None),
        )
        self._last = rec
        task: Any = trusted(fu.task_type, **fu.task_fields, target=xdd)
        return new_tuple(
            Demand, (rec, None, (task,), buf[v[10]] if fu.m else None, buf[v[9]], xdd, e_t, None, None, e_F)
        )

    def _update(self, t: float, m: StepContext) -> Demand:
        """:meth:`update` without the compiled common case."""
        t = check_time(t)
        who = type(self).__name__
        Fs = measured_wrenches(self.geometry, m, who)
        lam = np.array([m.surface_force(0, who)]) if self.m else self._no_force
        data = own_kinematics(m, self.assembly, self.data)
        r = m.grasp_offsets[self.geometry.from_constraint] if data is m.data else self.geometry.offsets(data)
        rec = self._evaluate(t, data, r, Fs, lam, m if data is m.data else None)
        task: AccelerationTask
        if self.m == 1:
            assert self.surface is not None
            task = _tangent_task("contact0", self.surface, self.layout, rec.xdd_t_star)
        else:
            task = trusted(ObjectAccelerationTask, target=rec.xdd_t_star, rows=None, weight=1.0, hard=True)
        f_int = cast(Vector, rec.internal_wrench_star)[self.geometry.to_qp]
        return _demand(rec, (task,), rec.force_star[self.m_c :] if self.m else None, f_int)

    # ------------------------------------------------------------------ the interface
    def check(self, assembly: Assembly) -> None:
        check_same_model(self.assembly, assembly, type(self).__name__)

    def realization(self, assembly: Assembly, asked: str = "auto") -> tuple[str, str]:
        self.check(assembly)
        if asked == "torque":
            raise ParameterError(
                f"{type(self).__name__} computes no torque (it is the acceleration-level law); use 'auto'"
            )
        return "acceleration", "the acceleration-level form of Part III eq 41"

    def constrained_rows(self) -> int:
        return self.geometry.n_rows

    def signals(self) -> AccelerationSignals | None:
        """The record of the last call, or ``None``."""
        return self._last

    def reset(self) -> None:
        """Forget the last record; ``e_F`` back to ``e_F0``."""
        self._last = None
        self.targets.reset()


@kernel
def _basis_coordinates(S: Matrix, F: Vector, out: Vector) -> bool:
    """``(S^T S)^-1 S^T F`` into ``out[:k]`` (``k`` columns of ``S``): the coordinates of ``F``'s part in the range
    of ``S`` (compiled).  Normal equations by Cholesky; False when ``S^T S`` is not numerically positive definite.
    """
    n, k = S.shape
    x = out[:k]
    for i in range(k):  # S^T F
        acc = 0.0
        for r in range(n):
            acc += S[r, i] * F[r]
        x[i] = acc
    L, ok = cholesky(product_upper(S.T, S))  # S^T S
    if ok:
        cho_substitute(L, x)
    return ok


def _tangent_task(frame: str, surface: Any, layout: TaskLayout, target: Vector) -> SurfaceTangentTask:
    """The hard tangent task of a checked target (the checks of ``SurfaceTangentTask`` passed at construction)."""
    return trusted(
        SurfaceTangentTask, frame=frame, surface=surface, layout=layout, target=target, weight=1.0, hard=True
    )


def _signals(
    t: float, err: TangentErrors, force: Vector, tg: Targets, internal: Vector | None, x_f: float | None
) -> AccelerationSignals:
    x_t, e_t, ed_t = err[:3]
    xdd, force_d, e_force, e_integral, force_star = tg
    return new_tuple(
        AccelerationSignals, (t, x_t, e_t, ed_t, xdd, force, force_d, e_force, e_integral, force_star, internal, x_f)
    )


def _demand(
    rec: AccelerationSignals, tasks: tuple[AccelerationTask, ...], lam: Vector | None, f_int: Vector | None
) -> Demand:
    return Demand(rec, tasks=tasks, lam=lam, f_int=f_int, xdd_t=rec.xdd_t_star, error=rec.e_t, force_error=rec.e_force)


class _GraspTerms(NamedTuple):
    Q_s: Matrix
    S: Matrix


def _check_finite(rec: AccelerationSignals, who: str) -> None:
    xdd, force = rec.xdd_t_star, rec.force_star
    if math.isfinite(xdd @ xdd + force @ force):  # both finite (else NaN, inf or an overflow: look closer)
        return
    for name, value in (("xdd_t_star", xdd), ("force_star", force)):
        if not np.all(np.isfinite(value)):
            raise NonFiniteError(f"{who} produced a non-finite {name} {value.tolist()} at t={rec.t}")


_NO_MATRIX = np.zeros((0, 0))
_F64 = np.dtype(np.float64)


class _FusedStep(NamedTuple):
    """What :func:`_cooperative_step` needs of a :class:`CooperativeAccelerationLaw`, fixed at construction."""

    model: pin.Model
    m: int
    pair: bool  # two arms: their wrenches go to the kernel as they are
    arms: tuple[str, ...]
    full: tuple[int]  # the shape of one arm's wrench
    trajectory: PolynomialTrajectory
    t0: float
    hold: tuple[float, float] | None
    ints: NDArray[np.intp]
    consts: Vector
    size: int
    views: tuple[slice, ...]
    task_type: type
    task_fields: dict[str, Any]

    @staticmethod
    def of(law: CooperativeAccelerationLaw) -> _FusedStep | None:
        """The fused step of ``law``, or None when its configuration is not the kernel's."""
        asm, geo, task = law.assembly, law.geometry, law.task
        tr = task.trajectory
        planar = geo.planar
        if (
            not all(k == "weld" for k in geo.kinds)
            or law._F_cl_d is None
            or type(tr) is not PolynomialTrajectory
            or (law.m and type(law.surface) is not Plane)
            or (not planar and type(task.orientation) is not ConstantOrientation)
        ):
            return None
        n, nf, nr, na = law.n_t, law.l, geo.n_rows, len(geo.arms)
        fr = asm.model.frames[asm.object_frame]
        o = (
            task.orientation(0.0)
            if task.orientation is not None
            else OrientationPoint(np.eye(3), np.zeros(3), np.zeros(3))
        )
        Tt = law.surface.tangent_jacobian(np.zeros(3)) if law.surface is not None else np.zeros((2, 3))
        local = np.r_[fr.placement.rotation.reshape(-1, order="F"), fr.placement.translation]
        hold = tr.hold
        lo, hi = hold if hold is not None else (-math.inf, math.inf)
        consts = np.concatenate(([tr.t0, lo, hi], o.R.ravel(), o.omega, o.omega_dot, local, Tt.ravel(), law._F_cl_d))
        head = [law.layout.n_positions, law.layout.angular, law.m, law.m_c, nr, na, int(fr.parentJoint)]
        ints = np.array(head + list(geo.from_constraint) + list(geo.to_qp), dtype=np.intp)
        cuts = [int(x) for x in np.cumsum([0, n, n, n, n, nf, nf, nf, nf, nr, nr])]
        views = tuple(slice(a, b) for a, b in itertools.pairwise(cuts))
        views += (slice(cuts[7] + law.m_c, cuts[8]),)  # lambda*: the last m entries of F*
        if law.m:
            assert law.surface is not None
            fields: dict[str, Any] = dict(
                frame="contact0", surface=law.surface, layout=law.layout, weight=1.0, hard=True
            )
            task_type: type = SurfaceTangentTask
        else:
            fields, task_type = dict(rows=None, weight=1.0, hard=True), ObjectAccelerationTask
        d_o = 3 if planar else 6
        return _FusedStep(
            asm.model, law.m, na == 2, tuple(geo.arms), (d_o,),
            tr, tr.t0, hold, ints, consts, int(cuts[-1]), views, task_type, fields,
        )  # fmt: skip

    def bind(self, law: CooperativeAccelerationLaw, m: StepContext) -> tuple[Any, ...]:
        """``(oMi, v, contact row)``, the context's frame memory the kernel reads, kept in ``m.constants[law]``
        (empty when the context has none: the general path)."""
        table = m.kernel.table
        row = -1 if table is None or not m.nc else table.index.get(law.frame, -1) if self.m else 0
        bound = () if table is None or row < 0 else (table.memory.oMi, table.memory.v, table.motions[row])
        m.constants[law] = bound
        return bound


@kernel
def _cooperative_step(
    t: float,
    dt: float,
    lam: float,
    c: Matrix,
    ints: NDArray[np.intp],
    consts: Vector,
    gains: Vector,
    oMi: Matrix,
    v: Matrix,
    point: Vector,
    r: Matrix,
    Q: Matrix,
    QWp: Matrix,
    w0: Vector,
    w1: Vector,
    e_prev: Vector,
    buf: Vector,
    kept: Vector,
) -> bool:
    """One step of :class:`CooperativeAccelerationLaw` (Part III eqs 33, 41-44) in its common case, compiled.

    The general path's numbers in one call: the object's tangent errors (:meth:`TangentTask.errors` with the
    trajectory ``c`` of a :class:`PolynomialTrajectory`, ``t0, hold`` in ``consts``, and a constant orientation)
    from the joint memory ``oMi, v`` (the object frame's placement and twist, as ``pin.updateFramePlacement``
    and ``pin.getFrameVelocity``) and the contact's row ``point`` of the frame table (a plane's ``phi_t``,
    Part II eq 8); ``F_s`` from the wrenches ``w0, w1`` (or the stack ``w0``) re-split in the metric
    (:func:`~qphybrid.laws.grasp_geometry._resplit`, when ``QWp`` has rows); ``f_cl = (S^T S)^-1 S^T F_s`` with
    the weld basis ``S`` at the offsets ``r``; the targets of :func:`~qphybrid.laws.targets._targets` with the
    integral advanced by ``dt`` from ``e_prev``; ``S f_cl*`` and its constraint-order copy.  Writes the record
    (``x_t, e_t, ed_t, xdd_t*, F_cl, e_F, its integral, F*, S f_cl*, f_int``) into ``buf`` and the integral into
    ``kept``; False, the states untouched, when a wrench, ``xdd_t*`` or ``F*`` is not finite or a
    factorization fails (the caller then takes the general path).
    """
    k, ang, m, mc, nr, na, j = ints[0], ints[1], ints[2], ints[3], ints[4], ints[5], ints[6]
    n, ln = k + ang, mc + m
    # the object frame's placement (oMi jMf, as FrameTable) and its world twist
    L = consts[18:30]
    Rj, vj = oMi[j], v[j]
    M = np.empty(12)
    _place(Rj, L, M)
    R = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            R[a, b] = M[3 * b + a]
    wx, wy, wz = vj[3], vj[4], vj[5]
    omega = np.empty(3)
    for a in range(3):
        omega[a] = Rj[a] * wx + Rj[3 + a] * wy + Rj[6 + a] * wz
    positions = np.empty(k)
    xd_t = np.empty(n)
    if m:  # a plane's phi_t = T^T p and its rate T^T pdot (planar: the x-y components)
        Tt = consts[30:36]
        px, py, pz, vx, vy, vz = point[6], point[7], point[8], point[9], point[10], point[11]
        for i in range(k):
            positions[i] = Tt[3 * i] * px + Tt[3 * i + 1] * py + Tt[3 * i + 2] * pz
            if ang == 1:
                xd_t[i] = Tt[3 * i] * vx + Tt[3 * i + 1] * vy
            else:
                xd_t[i] = Tt[3 * i] * vx + Tt[3 * i + 1] * vy + Tt[3 * i + 2] * vz
    else:  # the object frame's origin and its velocity R (v_l + w x r)
        rx, ry, rz = L[9], L[10], L[11]
        ux = vj[0] + (wy * rz - wz * ry)
        uy = vj[1] + (wz * rx - wx * rz)
        uz = vj[2] + (wx * ry - wy * rx)
        for i in range(k):
            positions[i] = M[9 + i]
            xd_t[i] = Rj[i] * ux + Rj[3 + i] * uy + Rj[6 + i] * uz
    if ang == 1:
        xd_t[k] = omega[2]
    else:
        for i in range(3):
            xd_t[k + i] = omega[i]
    # the desired motion (PolynomialTrajectory.__call__)
    t0, lo, hi = consts[0], consts[1], consts[2]
    P = np.empty((3, c.shape[1]))
    if lo <= t <= hi:
        _polynomial_point(t - t0, c, P)
    else:
        _polynomial_point(min(max(t, lo), hi) - t0, c, P)
        P[1:] = 0.0
    rows = np.empty((5, n))
    if ang == 1:
        theta = np.arctan2(R[1, 0], R[0, 0])
        angle = np.empty(2)
        angle[0] = theta
        angle[1] = (theta - P[0, k] + np.pi) % (2.0 * np.pi) - np.pi
        _tangent_errors(positions, angle, False, P[0], P[1], P[2], xd_t, angle[:0], angle[:0], rows)
    else:
        RRd = np.empty((3, 3))  # R R_d^T, R_d row-major in consts
        for a in range(3):
            for b in range(3):
                RRd[a, b] = R[a, 0] * consts[3 + 3 * b] + R[a, 1] * consts[4 + 3 * b] + R[a, 2] * consts[5 + 3 * b]
        logs = np.empty(6)
        log3(R, logs[:3])
        log3(RRd, logs[3:])
        _tangent_errors(positions, logs, True, P[0], P[1], P[2], xd_t, consts[12:15], consts[15:18], rows)
    # the measured F_s in arm order (finite), re-split in the metric
    Fs = np.empty(nr)
    if w1.shape[0] == 0:
        for i in range(nr):
            Fs[i] = w0[i]
    else:
        d = nr // 2
        for i in range(d):
            Fs[i] = w0[i]
            Fs[d + i] = w1[i]
    for i in range(nr):
        if not np.isfinite(Fs[i]):
            return False
    to_qp = ints[7 + na : 7 + na + nr]
    if QWp.shape[0] > 0:
        split = np.empty(nr)
        if not _resplit(Fs, to_qp, Q, QWp, split):
            return False
        Fs = split
    # S at the offsets (arm order), f_cl = (S^T S)^-1 S^T F_s, F_cl = [f_cl; lambda]
    dim = r.shape[1]
    ra = np.empty((na, dim))
    for a in range(na):
        for b in range(dim):
            ra[a, b] = r[ints[7 + a], b]
    S = np.zeros((nr, mc))
    _fill_weld_basis(ra, S)
    o = 4 * n
    F = buf[o : o + ln]
    if m:
        F[mc] = lam
    if not _basis_coordinates(S, Fs, F):
        return False
    # the record's rows and the targets (as _targets)
    for i in range(3 * n):
        buf[i] = rows[i // n, i % n]
    F_d = consts[36 : 36 + ln]
    for i in range(n):
        buf[3 * n + i] = rows[4, i] - gains[n + i] * rows[2, i] - gains[i] * rows[1, i]
    ef, ei, fs = buf[o + ln : o + 2 * ln], buf[o + 2 * ln : o + 3 * ln], buf[o + 3 * ln : o + 4 * ln]
    for i in range(ln):
        e = F[i] - F_d[i]
        ef[i] = e
        ei[i] = e_prev[i] + dt * e
        fs[i] = F_d[i] - gains[2 * n + i] * ei[i]
        kept[i] = ei[i]
    for i in range(n):
        if not np.isfinite(buf[3 * n + i]):
            return False
    for i in range(ln):
        if not np.isfinite(fs[i]):
            return False
    # S f_cl* (arm order) and in constraint order
    o += 4 * ln
    for i in range(nr):
        acc = 0.0
        for a in range(mc):
            acc += S[i, a] * fs[a]
        buf[o + i] = acc
    for i in range(nr):
        buf[o + nr + i] = buf[o + to_qp[i]]
    return True
