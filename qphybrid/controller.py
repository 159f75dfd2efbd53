r"""The controller: every law of the seed, realized each step through the per-step QP.

:class:`HybridController` couples a law (:mod:`qphybrid.laws`, any :class:`~qphybrid.laws.base.Law`)
to :class:`~qphybrid.qp.HybridQP` built on the controller's nominal assembly.  One step is
(``docs/architecture.md``, "One control step"):

1. the measured state and forces go into the QP's :class:`~qphybrid.context.StepContext`,
   which computes the kinematics and dynamics once;
2. ``law.update(t, context, realization)`` returns a :class:`~qphybrid.laws.base.Demand`;
3. the demand's command (:meth:`~qphybrid.laws.base.Demand.command`), plus a null-space
   posture task for redundant arms, goes to the QP; if the hard command is infeasible (a limit
   makes it impossible), its soft form (:meth:`~qphybrid.laws.base.Demand.soft_command`,
   weighted by :class:`~qphybrid.inputs.Fallback`) is solved instead;
4. a :class:`~qphybrid.record.StepRecord` joins :attr:`HybridController.history`.

The controller dispatches on nothing: the law says which realizations it supports and why
(``law.realization(assembly, asked)``), and writes its own targets.

Realizations (``docs/architecture.md``, "Realizations"):

``"torque"``
    the law's torque is the QP's target ``tau*`` under a hard torque box: with no limit
    active ``tau = tau*`` exactly (the closed form), with limits the QP returns the least
    squares point of the box and reports which joints bind.  The load-sharing term would
    compete with ``tau*`` through the grasp wrenches it fixes, so its weight is
    :data:`TORQUE_TARGET_LOAD_SHARING_WEIGHT` (1e-12) unless ``weights=`` is given, and the
    unilateral row ``lam >= 0`` is off unless ``soft_constraints=`` is given: the seed's
    surfaces are bilateral (Part II eq 9b), and a torque law does not command the normal force.
``"acceleration"``
    the modified computed-torque laws (Part II eqs 29-32, Part III eq 41) and their
    acceleration-level forms: a hard tangent task, the hard normal force ``lam*``, and for
    several arms the internal wrench ``S f_cl*`` (eq 28); the load-sharing metric chooses the
    rest, ``F_s = Q_W^+ F_o + S f_cl*``.  With the seed's assumptions (square ``J``, exact model,
    no limit active) the QP's torque is the closed form's.  Redundant arms get a posture task
    ``qdd* = kp (q_ref - q) - kd qd`` with a small weight (:class:`~qphybrid.inputs.Posture`),
    acting in the null space of the hard tasks.

Measurements: ``state`` is anything with ``q`` and ``v`` (and optionally ``t``): the plant's
``PlantState``, or a :class:`~qphybrid.inputs.Measurement` that also carries the measured
forces.  Forces may instead be passed as ``forces=`` (a :class:`~qphybrid.inputs.Forces`, or
any object with ``last_surface_forces`` and ``last_grasp_wrenches``, e.g. the plant).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from inspect import getattr_static
from time import perf_counter
from typing import Any, Literal

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from formulations._checks import as_vector
from formulations.assembly import Assembly
from formulations.errors import NonFiniteError, ParameterError, ShapeError, UnknownNameError
from formulations.jit import kernel
from formulations.limits import JointLimits
from qphybrid._checks import new_tuple, trusted
from qphybrid.errors import QPSolveError
from qphybrid.inputs import Fallback, Forces, Measurement, Posture
from qphybrid.laws.base import Law
from qphybrid.load_sharing import LoadSharing
from qphybrid.qp import Command, HybridQP, SoftConstraints, Solution, Weights
from qphybrid.record import History, StepRecord
from qphybrid.solvers import QPSolver
from qphybrid.tasks import AccelerationTask, JointAccelerationTask
from qphybrid.terms import JointLimitBounds, Term

__all__ = [
    "REALIZATIONS",
    "TORQUE_TARGET_LOAD_SHARING_WEIGHT",
    "Fallback",
    "Forces",
    "History",
    "HybridController",
    "Measurement",
    "Posture",
    "StepRecord",
]

Vector = NDArray[np.float64]

#: The realizations :class:`HybridController` offers (``"auto"``: the law's preferred one).
REALIZATIONS: tuple[str, ...] = ("auto", "torque", "acceleration")
#: A joint-limit slack above this [rad/s^2] in a hard-realization step sends the step to the soft realization.
JOINT_LIMIT_SLACK_TOL = 1e-9
#: Weight of the load-sharing term when a torque-level law fixes the grasp wrenches itself.
TORQUE_TARGET_LOAD_SHARING_WEIGHT = 1e-12


class HybridController:
    """A law of the seed, realized every step by the per-step QP; ``torques(t, state) -> tau``.

    Args:
        nominal_assembly: the controller's model (``Theta_0``), the QP's dynamics.  It must
            describe the same system as the law's model (sizes, arms, constraints), else
            :class:`~formulations.errors.ShapeError` names both.
        law: any :class:`~qphybrid.laws.base.Law`: a Part I law (the nominal law, laws 1-4, PD),
            a Part II law (:class:`~qphybrid.laws.HybridComputedTorque`,
            :class:`~qphybrid.laws.RobustAdaptiveHybrid`, :class:`~qphybrid.laws.AdaptiveHybridImpedance`),
            a Part III law (:class:`~qphybrid.laws.CooperativeComputedTorque`,
            :class:`~qphybrid.laws.CooperativeRobustAdaptive`), or an acceleration-level law
            (:class:`~qphybrid.laws.SurfaceAccelerationLaw`,
            :class:`~qphybrid.laws.CooperativeAccelerationLaw`, any number of joints).
        solver: a solver name (:func:`qphybrid.available_solvers`) or a ``QPSolver``;
            an unknown name raises :class:`~qphybrid.SolverNotFound`.
        torque_limits: as :class:`~qphybrid.qp.HybridQP` (None: the arms' effort limits).
        load_sharing: the metric of the grasp wrenches (``"pinv"``, ``"inertia"``, ``"weighted"``,
            ``"torque"`` or a :class:`~qphybrid.LoadSharing`).
        realization: ``"auto"`` (the law's preferred realization), ``"torque"`` or
            ``"acceleration"`` (refused, with the law's reason, where the law cannot).
        posture: the null-space posture task of the acceleration realization: ``None`` (on,
            with the defaults of :class:`~qphybrid.inputs.Posture`, when the arms are redundant),
            ``False`` (off), or a :class:`~qphybrid.inputs.Posture`.
        fallback: the soft weights used when the hard realization is infeasible.
        weights, soft_constraints, baumgarte, elimination, solver_options, limits, joint_limits: passed
            to :class:`~qphybrid.qp.HybridQP` (``joint_limits``: on by default, the assembly's own).
        record: keep a :class:`~qphybrid.record.StepRecord` per step in :attr:`history`.

    Raises:
        ParameterError: an unsupported law or option; UnknownNameError: an unknown realization;
        ShapeError: a law/assembly mismatch; SolverNotFound: an unknown solver.
    """

    def __init__(
        self,
        nominal_assembly: Assembly,
        law: Law,
        *,
        solver: str | QPSolver = "daqp",
        torque_limits: float | ArrayLike | dict[str, ArrayLike] | None = None,
        load_sharing: str | LoadSharing = "pinv",
        realization: Literal["auto", "torque", "acceleration"] = "auto",
        posture: Posture | Literal[False] | None = None,
        fallback: Fallback | None = None,
        weights: Weights | None = None,
        soft_constraints: SoftConstraints | None = None,
        baumgarte: tuple[float, float] = (0.0, 0.0),
        elimination: str = "reduced",
        solver_options: dict[str, Any] | None = None,
        record: bool = True,
        limits: Sequence[Term] = (),
        joint_limits: bool | JointLimits | JointLimitBounds = True,
    ) -> None:
        if not isinstance(nominal_assembly, Assembly):
            raise ParameterError(
                f"HybridController needs a formulations.assembly.Assembly (the nominal model), got {nominal_assembly!r}"
            )
        if realization not in REALIZATIONS:
            raise UnknownNameError("realization", realization, REALIZATIONS)
        if posture is not None and posture is not False and not isinstance(posture, Posture):
            raise ParameterError(f"posture must be None, False or a Posture, got {posture!r}")
        if not isinstance(law, Law):
            raise ParameterError(
                "HybridController: law must be a Part I law (JointSpaceController), HybridComputedTorque, "
                "RobustAdaptiveHybrid, AdaptiveHybridImpedance, CooperativeComputedTorque, CooperativeRobustAdaptive, "
                "SurfaceAccelerationLaw, CooperativeAccelerationLaw or another qphybrid.laws.Law; "
                f"got {type(law).__name__}"
            )
        self.assembly = nominal_assembly
        self.law = law
        self.fallback = fallback if fallback is not None else Fallback()
        if not isinstance(self.fallback, Fallback):
            raise ParameterError(f"fallback must be a Fallback, got {fallback!r}")
        asm = nominal_assembly
        who = type(law).__name__
        mode, reason = law.realization(asm, realization)
        self.mode, self.reason = mode, reason
        if mode == "torque":  # the law's torque decides the wrenches and the surface force (module docstring)
            if weights is None:
                weights = Weights(load_sharing=TORQUE_TARGET_LOAD_SHARING_WEIGHT)
            if soft_constraints is None:
                soft_constraints = SoftConstraints(unilateral=False)
        self.qp = HybridQP(
            asm,
            load_sharing=load_sharing,
            solver=solver,
            torque_limits=torque_limits,
            weights=weights,
            soft_constraints=soft_constraints,
            baumgarte=baumgarte,
            elimination=elimination,
            solver_options=solver_options,
            limits=limits,
            joint_limits=joint_limits,
        )
        # the acceleration realization measures internal forces in the metric's sense (docs/qp.md)
        self.qp.context.internal_metric = self.qp.W_int if mode == "acceleration" else None
        #: the arms have more joints than the acceleration realization's tasks and grasps constrain
        self.redundant = mode == "acceleration" and asm.n_actuated > law.constrained_rows()
        if posture is None:
            self.posture: Posture | None = Posture() if self.redundant else None
        else:
            self.posture = posture or None
            if self.posture is not None and mode != "acceleration":
                raise ParameterError(
                    f"posture= is a task of the acceleration realization; {who} is realized as a torque target "
                    "(the law's torque is applied as it is)"
                )
        self._q_ref: Vector | None = None
        if self.posture is not None and self.posture.q_ref is not None:
            self._q_ref = as_vector(self.posture.q_ref, asm.nq, "Posture.q_ref")
        self.record = bool(record)
        self.history = History()
        self._who = who
        self._soft = self.fallback.weights
        # the hard command leaves the internal wrench to a wrench metric centred on it (docs/qp.md)
        self._internal_weight = 0.0 if self.qp.W is not None else self.fallback.internal
        self.last_command: Command | None = None
        self._act = asm.actuated_v
        #: the actuated joints are revolute or prismatic with ``q`` and ``v`` at the same indices:
        #: ``pin.difference`` is then ``q_ref - q`` there (the posture's compiled path)
        self._flat_arms = _flat_actuated(asm.model, asm.n_actuated)

    # ------------------------------------------------------------------ inputs
    def _state(self, t: float, state: Any) -> tuple[float, Vector, Vector]:
        try:
            tt = float(t)
        except (TypeError, ValueError) as exc:
            raise ShapeError(f"t must be a number [s], got {t!r}") from exc
        if not math.isfinite(tt):
            raise NonFiniteError(f"t must be finite, got {tt}")
        try:
            q, v = state.q, state.v  # checked by HybridQP.evaluate
        except AttributeError:
            raise ParameterError(
                f"state must have q and v (a Measurement or the plant's PlantState), got {type(state).__name__}"
            ) from None
        st = getattr(state, "t", None)
        if st is not None and abs(float(st) - tt) > 1e-9 * (1.0 + abs(tt)):
            raise ParameterError(f"t = {tt} but state.t = {float(st)}: pass the state of the sample time")
        return tt, q, v

    @staticmethod
    def _forces(state: Any, forces: Any) -> Forces:
        carried = Forces(getattr(state, "surface_forces", None), getattr(state, "grasp_wrenches", None))
        if forces is None:
            return carried
        if carried != (None, None):
            raise ParameterError("the forces are given twice: in the Measurement and as forces=")
        if isinstance(forces, Forces):
            return forces
        try:  # the plant: each property read once (hasattr would read it too)
            return Forces.from_plant(forces)
        except AttributeError:
            names = ("last_surface_forces", "last_grasp_wrenches")
            if all(getattr_static(forces, n, _MISSING) is not _MISSING for n in names):
                raise  # raised inside one of them: not a missing attribute
            raise ParameterError(
                "forces must be a Forces or an object with last_surface_forces and last_grasp_wrenches (the plant), "
                f"got {type(forces).__name__}"
            ) from None

    # ------------------------------------------------------------------ the step
    def torques(self, t: float, state: Any, forces: Forces | Any | None = None) -> Vector:
        """The actuated torques at sample time ``t`` for the measured ``state`` (and forces); records the step.

        ``state``: a :class:`~qphybrid.inputs.Measurement` or any object with ``q``, ``v`` (the
        plant's ``PlantState``; its ``t``, if any, must equal ``t``).  ``forces``: a
        :class:`~qphybrid.inputs.Forces` or an object with ``last_surface_forces``/``last_grasp_wrenches``
        (the plant), when the state does not carry them.  Call once per control period with
        non-decreasing ``t`` (the laws' integrators and estimates advance between calls) and
        hold the torque.
        """
        return self.step(t, state, forces).tau.copy()

    def step(self, t: float, state: Any, forces: Forces | Any | None = None) -> StepRecord:
        """As :meth:`torques`, returning the whole :class:`~qphybrid.record.StepRecord`.

        Raises the law's own errors (e.g. :class:`~qphybrid.laws.InternalForceError` for a
        desired internal force outside the null space of ``Q_s``), ``ShapeError`` /
        ``NonFiniteError`` for a bad state, and :class:`~qphybrid.QPSolveError` if the QP fails.
        """
        tt, q, v = self._state(t, state)
        sf, gw = self._forces(state, forces)
        qp = self.qp
        ctx = qp._evaluate(q, v, tt, sf, gw)  # HybridQP.evaluate, the forces as arguments
        extra = self._posture(ctx.q, ctx.v)
        d = self.law.update(tt, ctx, self.mode)
        mode = "torque" if self.mode == "torque" else "hard"
        cmd = d.command(self.mode, extra, internal_weight=self._internal_weight)
        try:
            sol = qp._solve(cmd, perf_counter())  # HybridQP.solve_step
        except QPSolveError:
            soft = d.soft_command(self._soft, extra)
            if soft is None:
                raise
            sol = qp._solve(soft, perf_counter())
            cmd, mode = soft, "soft"
        else:  # hard tasks that push a joint through its limit: the tasks yield (qphybrid.terms.joint_limits)
            # (the slacks are finite: the solver checked x; max_slack bounds the joint-limit slack)
            if mode == "hard" and sol.max_slack > JOINT_LIMIT_SLACK_TOL and _jl_slack(sol) > JOINT_LIMIT_SLACK_TOL:
                soft = d.soft_command(self._soft, extra)
                if soft is not None:
                    sol = qp._solve(soft, perf_counter())
                    cmd, mode = soft, "soft"
        #: the command of the last step, as the QP solved it (for inspection and benchmarks)
        self.last_command = cmd
        rec = self._record(tt, mode, d, sol)
        if self.record:
            self.history.append(rec)
        return rec

    def _posture(self, q: Vector, v: Vector) -> tuple[AccelerationTask, ...]:
        """The null-space posture task ``qdd* = kp (q_ref - q) - kd qd`` on the actuated joints (or none)."""
        p = self.posture
        if p is None:
            return ()
        if self._q_ref is None:
            self._q_ref = q.copy()
        if self._flat_arms:
            target = np.empty(self._act.size)  # a fresh target: the task is kept with the step's command
            _posture_into(q, v, self._q_ref, p.kp, p.kd, target)
        else:
            e = pin.difference(self.assembly.model, q, self._q_ref)[self._act]  # as qphybrid.tasks.posture_task
            target = p.kp * e - p.kd * v[self._act]
        return (trusted(JointAccelerationTask, target=target, joints=None, weight=p.weight, hard=False),)

    @staticmethod
    def _record(t: float, mode: str, d: Any, sol: Solution) -> StepRecord:
        # positionally, in StepRecord's field order: a NamedTuple's keyword __new__ costs microseconds per step
        return new_tuple(
            StepRecord,
            (
                t,
                sol.tau,
                mode,
                d.tau,
                d.xdd_t,
                d.lam,
                d.f_int,
                d.error,
                d.sliding,
                d.estimate,
                d.force_error,
                sol.qdd,
                sol.lam,
                sol.grasp_wrenches,
                sol.surface_forces,
                sol.limit_active,
                sol.active_limits,
                sol.joint_limit_active,
                sol.active_joint_limits,
                sol.slacks,
                sol.max_slack,
                sol.solve_time,
                sol.step_time,
                sol.status,
                d.signals,
            ),
        )

    # ------------------------------------------------------------------ state
    @property
    def last(self) -> StepRecord | None:
        """The record of the last step (``None`` before the first, or with ``record=False``)."""
        return self.history[-1] if len(self.history) else None

    def reset(self) -> None:
        """Restart: the law's integrators and estimates, the posture reference (unless given) and the history."""
        self.law.reset()
        self.history.clear()
        if self.posture is None or self.posture.q_ref is None:
            self._q_ref = None

    def __repr__(self) -> str:
        return (
            f"HybridController(law={self._who}, realization={self.mode!r}, solver={self.qp.solver.name!r}, "
            f"load_sharing={self.qp.load_sharing.metric!r}, redundant={self.redundant})"
        )


_MISSING = object()
#: joint types whose configuration is one coordinate per velocity, ``q_ref - q`` being ``pin.difference``
_FLAT_JOINTS = frozenset(
    {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelPX", "JointModelPY", "JointModelPZ"}
    | {"JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"}
)


def _flat_actuated(model: Any, na: int) -> bool:
    """Every joint with velocities among the first ``na`` is flat (:data:`_FLAT_JOINTS`), with ``idx_q == idx_v``."""
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.idx_v < na and (jm.shortname() not in _FLAT_JOINTS or jm.idx_q != jm.idx_v or jm.idx_v + jm.nv > na):
            return False
    return True


@kernel
def _posture_into(q: Vector, v: Vector, q_ref: Vector, kp: float, kd: float, out: Vector) -> None:
    """The posture target ``qdd* = kp (q_ref - q) - kd qd`` on the first ``out.size`` coordinates, into ``out``.

    Compiled: :func:`qphybrid.tasks.posture_task` with ``q_ref - q = pin.difference(model, q, q_ref)``,
    which it is for flat joints (:func:`_flat_actuated`).
    """
    for i in range(out.shape[0]):
        out[i] = kp * (q_ref[i] - q[i]) - kd * v[i]


def _jl_slack(sol: Solution) -> float:
    """The largest joint-limit slack of ``sol`` (0 without joint limits; the slacks are finite)."""
    s = sol.slacks.get("joint_limits")
    return 0.0 if s is None else max(s.tolist(), default=0.0)
