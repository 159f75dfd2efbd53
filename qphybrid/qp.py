r"""The per-step QP: realize a law's accelerations and forces under limits (``docs/qp.md``).

At every control step a law hands :class:`HybridQP` a :class:`~qphybrid.command.Command`
(desired task accelerations ``xdd_t*``, surface normal forces ``lam*``, internal wrenches
``f_int*``, a torque target ``tau*``, each with a weight) and gets back the torques in a
:class:`~qphybrid.command.Solution`.  The QP uses the controller's *nominal* model (the
assembly it was given) and has three separate pieces:

formulation
    :mod:`qphybrid.terms`: small objects that write rows over ``x = [qdd, tau, lam]``:
    the closure constraints, the motion tasks, force targets, the load-sharing metric, the
    torque target, the limits (torque box, unilateral surface forces, friction pyramid,
    internal-force bounds, and any :class:`~qphybrid.terms.Term` given as ``limits=``) and
    the regularization that makes the objective definite without moving its minimizer.
assembly and solve
    :mod:`qphybrid.elimination` maps the rows onto the solver's variables (``"reduced"``,
    ``"torques"`` or ``"none"``); :mod:`qphybrid.assembler` keeps one preallocated problem
    per command structure; :mod:`qphybrid.scaling` scales its columns for the solver; the
    solver object is persistent (:mod:`qphybrid.solvers`).
decoding
    ``qdd``, ``tau``, ``lam``, the slacks and the binding limits back from the solver's ``z``.

Everything the terms read about the state (``M``, ``h``, ``J_c``, drift, ``Phi``, grasp
offsets, ``Q_s``, the internal projector) is computed once per step in the QP's
:class:`~qphybrid.context.StepContext` (:attr:`HybridQP.context`).

The Baumgarte default is ``(k_p, k_d) = (0, 0)``, deliberately: the plant keeps its state on
the constraint manifold, so on the real state ``Phi = 0`` and ``J_c qd = 0``; and when the
nominal model differs from the plant's, ``Phi_nominal(q) != 0`` is a modelling error, which
fed back would make the QP squeeze the object for a violation that does not exist.  Give e.g.
``baumgarte=(100.0, 20.0)`` for a controller that must pull an exact-model state back onto
the manifold itself.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from itertools import compress
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formulations._checks import torque_limits
from formulations.assembly import Assembly
from formulations.errors import ParameterError, ShapeError
from formulations.jit import kernel
from formulations.limits import JointLimits
from qphybrid._checks import _states, trusted
from qphybrid.assembler import Layout
from qphybrid.command import (
    Command,
    FrictionPyramid,
    InternalForceBounds,
    SoftConstraints,
    Solution,
    Weights,
)
from qphybrid.context import StepContext
from qphybrid.elimination import ELIMINATIONS, Elimination, _box_flags, _decode_step
from qphybrid.load_sharing import LoadSharing, grasp_layout, torque_scale, wrench_weight
from qphybrid.problem import INF
from qphybrid.scaling import ColumnScaling
from qphybrid.solvers import Problem, QPSolver, get_solver
from qphybrid.tasks import (
    AccelerationTask,
    FrameAccelerationTask,
    JointAccelerationTask,
    ObjectAccelerationTask,
    TaskContext,
    TaskRows,
    posture_task,
)
from qphybrid.terms import (
    ConstraintConsistency,
    InternalForce,
    InternalForceLimit,
    JointLimitBounds,
    MotionTask,
    Regularization,
    SurfaceForce,
    Term,
    TorqueBox,
    TorqueCost,
    Unilateral,
    WrenchMetric,
)
from qphybrid.terms import FrictionPyramid as FrictionLimit
from qphybrid.terms.motion import task_kind
from qphybrid.threads import limit_by_default

Array = NDArray[np.float64]
IntArray = NDArray[np.intp]

__all__ = [
    "ELIMINATIONS",
    "AccelerationTask",
    "Command",
    "FrameAccelerationTask",
    "FrictionPyramid",
    "HybridQP",
    "InternalForceBounds",
    "JointAccelerationTask",
    "ObjectAccelerationTask",
    "SoftConstraints",
    "Solution",
    "TaskContext",
    "TaskRows",
    "Weights",
    "posture_task",
]


_NO_JOINT_LIMITS = np.zeros(0, dtype=np.int8)


class HybridQP:
    """The per-step QP for one assembly (see the module docstring and ``docs/qp.md``).

    Args:
        assembly: the controller's nominal model (arms, object, grasps, rigid surfaces).
        load_sharing: a metric name (``"pinv"``, ``"inertia"``, ``"weighted"``,
            ``"torque"``) or a :class:`~qphybrid.load_sharing.LoadSharing`.
        solver: a name from :func:`qphybrid.solvers.available_solvers` or a
            :class:`~qphybrid.solvers.QPSolver`; the object is kept for every step.
        torque_limits: None (the arms' effort limits, symmetric), or the one form of
            :func:`formulations._checks.torque_limits`: a scalar or ``n_act`` bounds ``t``
            (``-t <= tau <= t``; a tuple is a sequence like a list, never a box), or an
            explicit box ``{"lower": ..., "upper": ...}`` / a ``2 x n_act`` array.
        weights: :class:`~qphybrid.command.Weights`.
        soft_constraints: :class:`~qphybrid.command.SoftConstraints`.
        baumgarte: ``(k_p, k_d)`` of the constraint stabilization (>= 0).
        elimination: ``"reduced"`` (default: variables ``[qdd_arms, lam]``),
            ``"torques"`` (``[qdd, lam]``) or ``"none"`` (``[qdd, tau, lam]``).
            ``"reduced"`` needs the unactuated coordinates to be one root body
            (the object), as :class:`~formulations.assembly.Assembly` builds it;
            otherwise ``"torques"`` is used (see :attr:`elimination`).
        active_tol: a torque within ``active_tol * (1 + |limit|)`` of a limit counts as active.
        solver_options: passed to :func:`~qphybrid.solvers.get_solver` when ``solver`` is a name.
        limits: extra :class:`~qphybrid.terms.Term` objects (e.g. new limits), added to every step.
        joint_limits: the joints' position and velocity limits as soft acceleration bounds
            (:class:`~qphybrid.terms.JointLimitBounds`): ``True`` (default: the assembly's own,
            :meth:`~formulations.assembly.Assembly.joint_limits`), ``False``, a
            :class:`~formulations.limits.JointLimits` table, or a ``JointLimitBounds``.

    Raises:
        ParameterError, ShapeError, UnknownNameError: bad options (checked here, once).
        SolverNotFound: unknown or uninstalled solver.
    """

    def __init__(
        self,
        assembly: Assembly,
        *,
        load_sharing: str | LoadSharing = "pinv",
        solver: str | QPSolver = "daqp",
        torque_limits: float | ArrayLike | dict[str, ArrayLike] | None = None,
        weights: Weights | None = None,
        soft_constraints: SoftConstraints | None = None,
        baumgarte: tuple[float, float] = (0.0, 0.0),
        elimination: str = "reduced",
        active_tol: float = 1e-6,
        solver_options: dict[str, Any] | None = None,
        limits: Sequence[Term] = (),
        joint_limits: bool | JointLimits | JointLimitBounds = True,
    ) -> None:
        if not isinstance(assembly, Assembly):
            raise ParameterError(f"HybridQP needs a formulations.Assembly, got {type(assembly).__name__}")
        limit_by_default()  # one BLAS thread for these small matrices (qphybrid.threads)
        #: the constructor's keyword arguments (see :meth:`variant`)
        self.options: dict[str, Any] = dict(
            load_sharing=load_sharing,
            solver=solver,
            torque_limits=torque_limits,
            weights=weights,
            soft_constraints=soft_constraints,
            baumgarte=baumgarte,
            elimination=elimination,
            active_tol=active_tol,
            solver_options=solver_options,
            limits=tuple(limits),
            joint_limits=joint_limits,
        )
        self.assembly = assembly
        self.model = assembly.model
        self.weights = weights if weights is not None else Weights()
        if not isinstance(self.weights, Weights):
            raise ParameterError(f"weights must be a Weights, got {type(self.weights).__name__}")
        self.soft = soft_constraints if soft_constraints is not None else SoftConstraints()
        if not isinstance(self.soft, SoftConstraints):
            raise ParameterError(f"soft_constraints must be a SoftConstraints, got {type(self.soft).__name__}")
        self.load_sharing = LoadSharing.named(load_sharing)
        self.w_ls = self.weights.load_sharing if self.weights.load_sharing is not None else self.load_sharing.weight
        try:
            kp, kd = (float(g) for g in baumgarte)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"baumgarte must be a pair (k_p, k_d) of numbers, got {baumgarte!r}") from exc
        if not (np.isfinite(kp) and np.isfinite(kd) and kp >= 0 and kd >= 0):
            raise ParameterError(f"baumgarte gains must be finite and >= 0, got {baumgarte!r}")
        self.kp, self.kd = kp, kd
        at = float(active_tol)
        if not (np.isfinite(at) and at >= 0):
            raise ParameterError(f"active_tol must be a finite number >= 0, got {active_tol!r}")
        self.active_tol = at
        if isinstance(solver, QPSolver):
            self.solver = solver
        elif isinstance(solver, str):
            self.solver = get_solver(solver, **(solver_options or {}))
        else:
            raise ParameterError(f"solver must be a name or a QPSolver, got {type(solver).__name__}")

        nv, na, nc = assembly.nv, assembly.n_actuated, assembly.n_constraints
        self.nv, self.na, self.nc = nv, na, nc
        self.nq_config = assembly.nq
        if not np.array_equal(assembly.actuated_v, np.arange(na)):
            raise ParameterError(
                "HybridQP expects the actuated joints first in v (as formulations.Assembly builds them)"
            )
        self.nu = nv - na
        self.joint_names = tuple(self._actuated_names())
        self.tau_lo, self.tau_hi = self._torque_limits(torque_limits)
        #: the thresholds of :attr:`Solution.limit_active`, rows ``[lower; upper]``
        self._box_t = np.array(
            [self.tau_lo + at * (1.0 + np.abs(self.tau_lo)), self.tau_hi - at * (1.0 + np.abs(self.tau_hi))]
        )
        self._lo_active, self._hi_active = self._box_t

        #: everything computed from the state, once per step
        self.context = StepContext(assembly)
        self.data = self.context.data
        self.elim = Elimination(elimination, assembly, self.context)
        #: the elimination in use (``"reduced"`` falls back to ``"torques"`` when it does not apply).
        self.elimination = self.elim.name

        # constraint layout
        g_rows, kinds = grasp_layout(assembly)
        self.grasp_rows = np.asarray(g_rows, dtype=np.intp)
        self.grasp_kinds = tuple(kinds)
        blocks = assembly.constraint_blocks
        self.grasp_blocks = [b for b in blocks if b.kind != "surface"]
        self.grasp_arms = tuple(assembly.grasps[b.entry].arm for b in self.grasp_blocks)
        surf_blocks = [b for b in blocks if b.kind == "surface"]
        self.surface_rows = np.asarray([b.rows.start for b in surf_blocks], dtype=np.intp)
        self.n_g, self.n_surf = self.grasp_rows.size, self.surface_rows.size
        self.arm_cols = [assembly.arm_v[a.name] for a in assembly.arms]
        #: surface contacts on an arm (Part II): their multiplier enters nothing but tau
        self.arm_surface = np.asarray(
            [k for k, b in enumerate(surf_blocks) if self.model.frames[b.frame_a].parentJoint != assembly.object_joint],
            dtype=np.intp,
        )

        # load sharing
        ls = self.load_sharing
        self.W: Array | None = None
        self.W_int: Array | None = None  # metric of the internal projector (None: Moore-Penrose)
        self.torque_scale: Array | None = None
        if ls.metric == "torque":
            self.torque_scale = torque_scale(self.tau_hi, self.tau_lo)
        else:
            self.W = wrench_weight(ls, assembly) if self.n_g else None
            self.W_int = None if ls.metric == "pinv" else self.W

        # the terms every step has: the closure constraints, the limits
        self._constraints = ConstraintConsistency(kp, kd)
        self._limits: list[Term] = self._fixed_limits()
        #: the joint-limit rows (None: off, or no joint has a limit)
        self.joint_limits = self._joint_limit_term(joint_limits)
        if self.joint_limits is not None:
            self._limits.append(self.joint_limits)
        for term in limits:
            if not isinstance(term, Term):
                raise ParameterError(f"limits must be qphybrid.terms.Term objects, got {type(term).__name__}")
            self._limits.append(term)
        probe = Command()
        n_soft = sum(t.shape(self, probe).soft for t in self._limits)
        #: core variables plus the limits' slacks (soft tasks add residual variables after them)
        self.nz = self.elim.nz + n_soft
        self._step_rows: list[tuple[TaskRows, AccelerationTask]] = []
        self._layouts: dict[tuple[Any, ...], Layout] = {}
        self._scalings: dict[tuple[Any, ...], ColumnScaling] = {}
        self._last: Layout | None = None
        self._wrench_rows = [(arm, b.rows) for arm, b in zip(self.grasp_arms, self.grasp_blocks, strict=True)]
        s_rows = self.surface_rows
        contiguous = s_rows.size > 0 and np.array_equal(s_rows, np.arange(s_rows[0], s_rows[0] + s_rows.size))
        self._surf_sl = slice(int(s_rows[0]), int(s_rows[-1]) + 1) if contiguous else None
        # the decoding of a step (_solve): one compiled pass for qdd, tau and the bounds they are at
        elim, jl = self.elim, self.joint_limits
        self._decode_args: tuple[Any, ...] | None = None
        if not elim.full:
            vx, jl_t = (np.zeros(0, np.intp), np.zeros((4, 0))) if jl is None else (jl._vx, jl._out)
            self._decode_args = (elim.M_a, elim.h_a, elim.J_aT, elim.K, elim.k0, elim.lam.start, elim.reduced)
            self._decode_args += (self._box_t, vx, jl_t)
        self._n_flags = na + (0 if jl is None else jl.size)
        self._jl_names = () if jl is None else jl.names

    # ------------------------------------------------------------------ setup helpers
    def _actuated_names(self) -> list[str]:
        names = ["?"] * self.na
        model = self.model
        for j in range(1, model.njoints):
            jm = model.joints[j]
            for k in range(jm.nv):
                if jm.idx_v + k < self.na:
                    names[jm.idx_v + k] = model.names[j] if jm.nv == 1 else f"{model.names[j]}[{k}]"
        return names

    def _torque_limits(self, spec: Any) -> tuple[Array, Array]:
        """The torque box from ``torque_limits`` (:func:`formulations._checks.torque_limits`; None: the arms' own)."""
        if spec is None:
            hi = self.assembly.effort_limits()
            lo, hi = -hi, hi.copy()
        else:
            lo, hi = torque_limits(spec, self.na, self.joint_names)
        if np.any(lo >= hi):
            bad = np.flatnonzero(lo >= hi).tolist()
            raise ParameterError(f"torque limits need tau_min < tau_max; violated at joints {bad}")
        return np.clip(lo, -INF, INF), np.clip(hi, -INF, INF)

    def _fixed_limits(self) -> list[Term]:
        """The limits of the options, in slack order: unilateral, friction, internal force, torques."""
        soft = self.soft
        out: list[Term] = []
        if soft.unilateral and self.n_surf:
            out.append(Unilateral(self))
        if soft.friction is not None and any(b.kind == "point" for b in self.grasp_blocks):
            out.append(FrictionLimit(self, soft.friction))
        if soft.internal_force is not None:
            bounds = soft.internal_force
            if bounds.lower.shape != (self.n_g,):
                raise ShapeError(
                    f"InternalForceBounds must have {self.n_g} entries (the grasp rows), got {bounds.lower.size}"
                )
            limit = InternalForceLimit(self, bounds)
            if limit.size:
                out.append(limit)
        out.append(TorqueBox(self.tau_lo, self.tau_hi, soft=soft.torque_limits))
        return out

    def _joint_limit_term(self, spec: Any) -> JointLimitBounds | None:
        if spec is True:
            term = JointLimitBounds(self.assembly.joint_limits())
        elif spec is False or spec is None:
            return None
        elif isinstance(spec, JointLimits):
            term = JointLimitBounds(spec)
        elif isinstance(spec, JointLimitBounds):
            term = spec
        else:
            raise ParameterError(
                f"joint_limits must be True, False, a JointLimits or a JointLimitBounds, got {type(spec).__name__}"
            )
        return term if term.size else None

    # ------------------------------------------------------------------ the layout of a command
    def _layout(self, key: tuple[Any, ...], command: Command) -> Layout:
        """The preallocated problem for this command structure (built once per structure, then reused)."""
        lay = self._layouts.get(key)
        if lay is not None:
            return lay
        kinds, _, _, _ = key
        terms: list[Term] = []
        if self.nc:
            terms.append(self._constraints)
        for k, kind in enumerate(kinds):
            terms.append(MotionTask(k, kind, self._step_rows, self.elim.reduced))
        if command.lam is not None:
            terms.append(SurfaceForce(self, command.lam_hard))
        if self.W is not None:
            terms.append(WrenchMetric(self, self.W))
        if command.f_int is not None:
            terms.append(InternalForce(self))
        if command.tau is not None or self.torque_scale is not None:
            terms.append(TorqueCost(self, command.tau is not None))
        terms.extend(self._limits)
        terms.append(Regularization(self))
        shapes = [t.shape(self, command) for t in terms]
        lay = Layout(self.elim, terms, shapes, slack_weight=self.weights.slack, slack_linear=self.weights.slack_linear)
        self._layouts[key] = lay
        return lay

    # ------------------------------------------------------------------ the step
    def evaluate(
        self, q: ArrayLike, v: ArrayLike, t: float = 0.0, *, surface_forces: Any = None, grasp_wrenches: Any = None
    ) -> StepContext:
        """Check the state and compute the step's :class:`~qphybrid.context.StepContext` (with the measured forces)."""
        return self._evaluate(q, v, t, surface_forces, grasp_wrenches)

    def _evaluate(self, q: ArrayLike, v: ArrayLike, t: float, surface_forces: Any, grasp_wrenches: Any) -> StepContext:
        """:meth:`evaluate` with the measured forces as positional arguments (the controller's path)."""
        qa, va = _states(q, v, self.nq_config, self.nv)
        ctx = self.context.update(
            qa, va, t, surface_forces=surface_forces, grasp_wrenches=grasp_wrenches, residual=self.kp > 0
        )
        self.elim.update()
        return ctx

    def solve(self, q: ArrayLike, v: ArrayLike, command: Command) -> Solution:
        """Solve the QP at state ``(q, v)`` for ``command``: the torques, and the rest, in a :class:`Solution`.

        Raises:
            ShapeError, NonFiniteError: ``q``/``v`` of the wrong size or not
                finite, or a command that does not fit the assembly.
            QPSolveError: the backend failed (e.g. hard tasks that conflict with
                each other or with the torque limits); it carries the problem.
        """
        t_start = time.perf_counter()
        if not isinstance(command, Command):
            raise ParameterError(f"HybridQP.solve needs a Command, got {type(command).__name__}")
        self.evaluate(q, v)
        return self._solve(command, t_start)

    def solve_step(self, command: Command) -> Solution:
        """Solve at the state of the last :meth:`evaluate` (the controller's path: one evaluation per step)."""
        return self._solve(command, time.perf_counter())

    def _solve(self, command: Command, t_start: float) -> Solution:
        ctx = self.context
        rows = self._step_rows
        rows.clear()
        append = rows.append
        na, nv = self.na, self.nv
        kinds = []
        for task in command.tasks:
            r = task.evaluate(ctx)
            append((r, task))
            kinds.append(task_kind(r, task, na, nv))
        f_int = command.f_int is not None
        if f_int and not self.n_g:
            raise ShapeError("Command f_int needs grasps; the assembly has none")
        key = (tuple(kinds), None if command.lam is None else command.lam_hard, f_int, command.tau is not None)
        lay = self._layouts.get(key)
        if lay is None:
            lay = self._layout(key, command)
        self._last = lay
        lay.step(ctx, command)
        solver = self.solver
        if solver.needs_scaling:
            scaling = self._scalings.get(key)
            if scaling is None:  # the variables' column scaling (qphybrid.scaling), fixed at a layout's first step
                scaling = self._scalings[key] = ColumnScaling(lay.problem)
            res = scaling.undo(solver.solve(scaling.apply(lay.problem)))
        else:
            res = solver.solve(lay.problem)
        x = res.x  # a fresh array per solve: the views below are safe to keep
        lam = x[self.elim.lam]
        dec = self._decode_args
        if dec is not None:  # fresh buffers (a Solution is kept): [qdd; tau] and the flags [torque; joint limits]
            out = np.empty(nv + na)
            flags = np.empty(self._n_flags, dtype=np.int8)
            span = lay.slack_span
            n_tau, n_jl, max_slack = _decode_step(x, *dec, out, flags, span.start, span.stop)  # type: ignore[call-arg]
            qdd, tau, limit_active, jl_active = out[:nv], out[nv:], flags[:na], flags[na:]
        else:
            qdd, tau, lam = self.elim.decode(x)
            jl = self.joint_limits
            limit_active = _torque_limit_active(tau, self._lo_active, self._hi_active)
            jl_active = _NO_JOINT_LIMITS if jl is None else jl.active(qdd)
            max_slack = max(x[lay.slack_span].tolist(), default=0.0)
        sol = trusted(
            Solution,
            tau=tau,
            qdd=qdd,
            lam=lam,
            grasp_wrenches={arm: lam[rs] for arm, rs in self._wrench_rows},
            surface_forces=lam[self._surf_sl] if self._surf_sl is not None else lam[self.surface_rows],
            slacks={name: x[cols] for name, cols in lay.slack_columns},
            limit_active=limit_active,
            joint_names=self.joint_names,
            joint_limit_active=jl_active,
            joint_limit_names=self._jl_names,
            grasp_offsets=ctx.grasp_offsets,
            grasp_kinds=self.grasp_kinds,
            solve_time=res.solve_time,
            step_time=time.perf_counter() - t_start,
            solver=res.solver,
            status=res.status,
            iterations=res.iterations,
            objective=res.obj,
            result=res,
        )
        # Solution's cached properties, as they compute them: the slacks are finite (the solver checked x)
        # and consecutive in x
        fields = sol.__dict__
        fields["max_slack"] = max_slack
        if dec is not None:
            fields["active_limits"] = tuple(compress(self.joint_names, limit_active.tolist())) if n_tau else ()
            if not n_jl:
                fields["active_joint_limits"] = ()
        return sol

    def variant(self, **changes: Any) -> HybridQP:
        """A new QP on the same assembly with the same options but ``changes`` (e.g. ``elimination="none"``).

        A solver given as an object is shared; pass ``solver=<name>`` for a fresh one.
        """
        return HybridQP(self.assembly, **{**self.options, **changes})

    # ------------------------------------------------------------------ inspection
    def constraint_terms(self, q: ArrayLike, v: ArrayLike) -> tuple[Array, Array]:
        """``(J_c, drift)`` as the step computes them (equal to :func:`formulations.dynamics.constraint_terms`)."""
        ctx = self.evaluate(q, v)
        return ctx.J.copy(), ctx.drift.copy()

    def constraint_residual(self, q: ArrayLike) -> Array:
        """``Phi(q)`` as the step computes it (equal to :func:`formulations.dynamics.constraint_residual`)."""
        ctx = self.context.update(*_states(q, np.zeros(self.nv), self.nq_config, self.nv), residual=True)
        return ctx.phi.copy()

    @property
    def last_problem(self) -> Problem | None:
        """The problem of the last :meth:`solve` (its arrays are reused next step: ``.copy()`` to keep it)."""
        return None if self._last is None else self._last.problem


@kernel
def _torque_limit_active(tau: Array, lo_t: Array, hi_t: Array) -> NDArray[np.int8]:
    """:attr:`Solution.limit_active` (compiled): ``+1`` where ``tau >= hi_t``, ``-1`` where ``tau <= lo_t`` (it wins).

    ``lo_t``, ``hi_t``: the torque box moved inwards by ``active_tol (1 + |bound|)``.
    """
    out = np.empty(tau.shape[0], dtype=np.int8)
    _box_flags(tau, lo_t, hi_t, out)
    return out
