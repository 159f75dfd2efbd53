"""The static and dynamic load-distribution problem on its own, for studies (seed Part III eqs 27-28).

:func:`distribute_load` asks: for the object to have the acceleration ``a_o``
at the state ``(q, v)``, which wrench must each arm apply, with which joint
torques, under the torque limits and in a named load-sharing metric?  It is the
per-step QP of :mod:`qphybrid.qp` with the object acceleration as a hard task,
so with no limit binding the wrenches are ``distribute(F_o, Q_s, metric)`` of
:mod:`formulations.grasp` (plus ``f_int*`` if one is given), and with limits
binding the load moves to the arms that can carry it through the internal
(null-space) wrenches.

Static case: ``v = 0`` and ``a_o = 0`` (holding the object against gravity).
Dynamic case: any consistent ``v`` (``assembly.project_velocity``) and ``a_o``.

The problem is well posed whatever the metric (``docs/qp.md``, "Load distribution"):

- the arms' self-motion is pinned by hard rows (:class:`~qphybrid.self_motion.SelfMotionTask`),
  so the joint accelerations are the ones the object's acceleration dictates, for every metric;
- the solver sees the QP on the null space of its equalities, in scaled variables
  (:class:`~qphybrid.reduction.ReducedSolver`), and every answer passes the KKT check of the
  solver layer on the original problem.

Infeasible is not failed: when the hard solve fails, a phase-one solve
(:func:`~qphybrid.reduction.phase_one`) decides.  If the limits can hold, the solver failed, and
that is a :class:`~qphybrid.errors.QPSolveError`.  If they cannot, the demand exceeds the torque
limits by the phase-one relaxation ``t`` (relative to each row's ``1 + max |limit|``): the
function reports ``feasible=False`` and ``infeasibility = t``, and answers with the best
compromise, the metric's optimum with every limit moved out by ``t``
(:func:`~qphybrid.reduction.relax`), whose excess torques are ``slacks["torque_limits"]``.
With ``SoftConstraints(torque_limits=True)`` the torque box is the QP's soft box instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from formulations._checks import as_vector
from formulations.assembly import Assembly
from formulations.errors import ParameterError
from formulations.grasp import internal_force
from qphybrid.errors import QPSolveError
from qphybrid.load_sharing import LoadSharing, default_virtual_inertia
from qphybrid.qp import (
    Command,
    HybridQP,
    ObjectAccelerationTask,
    SoftConstraints,
    Solution,
    Weights,
)
from qphybrid.reduction import ReducedSolver, phase_one
from qphybrid.self_motion import SelfMotionTask
from qphybrid.solvers import QPSolver, get_solver
from qphybrid.tasks import AccelerationTask

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class LoadDistribution:
    """The answer of :func:`distribute_load`.

    Attributes:
        wrenches: ``{arm: wrench it applies to the object about its grasp point, world frame}``.
        torques: ``{arm: its joint torques}``.
        tau: all actuated torques (arm order).
        internal_force: the internal part of the stacked grasp wrenches in the
            metric (Moore-Penrose for ``"torque"``), ``formulations.grasp.internal_force``.
        resultant: ``Q_s F_s``, the arms' resultant wrench about the CoM.
        surface_forces: the normal force of each rigid surface contact.
        limit_active: ``+1``/``-1`` per actuated joint at its upper/lower limit, else 0.
        binding: names of the joints whose limit binds.
        feasible: True if the demand is met with every hard limit and no slack.
        infeasibility: 0 when the hard problem has a solution; else the phase-one
            relaxation (:func:`~qphybrid.reduction.phase_one`): how far, relative to
            ``1 + |limit|``, its worst limit must move for one to exist.
        slacks: the slacks of the soft rows, and ``"torque_limits"`` when infeasible: each
            joint's excess over its limit in the compromise (N m).
        metric: the load-sharing metric.
        solver: the solver's name.
        solve_time: seconds spent in the QP backend(s).
        condition: the condition number of the Hessian the solver saw, reduced and scaled
            (:class:`~qphybrid.reduction.ReducedSolver`; 1 up to round-off, ``docs/qp.md``).
        solution: the underlying :class:`~qphybrid.qp.Solution`.
    """

    wrenches: dict[str, Array]
    torques: dict[str, Array]
    tau: Array
    internal_force: Array
    resultant: Array
    surface_forces: Array
    limit_active: NDArray[np.int8]
    binding: tuple[str, ...]
    feasible: bool
    infeasibility: float
    slacks: dict[str, Array]
    metric: str
    solver: str
    solve_time: float
    condition: float
    solution: Solution = field(repr=False)


def _free_object_directions(assembly: Assembly, q: Array) -> tuple[int, ...] | None:
    """The components of the object acceleration that the rigid surface contacts leave free (None: all).

    A contact point ``rho`` from the CoM with normal ``n`` fixes the row
    ``[n, rho x n]`` of the object twist acceleration (world frame,
    ``[linear; angular]``).  Each contact takes away one component: the linear
    one most aligned with its normal (the object's height on a table), or an
    angular one when the row has (almost) no linear part; the rest are imposed.
    """
    blocks = [b for b in assembly.constraint_blocks if b.kind == "surface"]
    data = assembly.create_data()
    pin.framesForwardKinematics(assembly.model, data, q)
    p_c = data.oMf[assembly.object_frame].translation
    rows = []
    for b in blocks:
        if assembly.model.frames[b.frame_a].parentJoint != assembly.object_joint:
            continue
        p = data.oMf[b.frame_a].translation
        n = assembly.contacts[b.entry].surface.normal(p)
        rows.append(np.concatenate([n, np.cross(p - p_c, n)]))
    if not rows:
        return None
    C = np.array(rows)
    n_lin = 3
    if assembly.planar:
        C, n_lin = C[:, [0, 1, 5]], 2
    remaining = list(range(C.shape[1]))
    for c in C:
        lin = [j for j in remaining if j < n_lin]
        scale = float(np.linalg.norm(c))
        use = lin if lin and max(abs(c[j]) for j in lin) > 1e-6 * scale else remaining
        remaining.remove(max(use, key=lambda j: abs(c[j])))
    if np.linalg.matrix_rank(np.vstack([C, np.eye(C.shape[1])[remaining]])) < C.shape[1]:
        raise ParameterError("the surface contacts on the object are not independent; cannot split its acceleration")
    return tuple(remaining)


#: How much further than the phase-one relaxation the limits move for the compromise of an infeasible demand.
RELAXATION_MARGIN = 1e-3
#: Largest slack of a soft row (N, N m) that still counts as feasible.
SLACK_TOL = 1e-9


def distribute_load(
    assembly: Assembly,
    q: ArrayLike,
    v: ArrayLike | None = None,
    object_acceleration: ArrayLike | None = None,
    torque_limits: float | ArrayLike | dict[str, ArrayLike] | None = None,
    metric: str | LoadSharing = "pinv",
    solver: str | QPSolver = "daqp",
    *,
    surface_forces: ArrayLike | None = None,
    internal_force_target: ArrayLike | None = None,
    soft_constraints: SoftConstraints | None = None,
    weights: Weights | None = None,
    solver_options: dict[str, Any] | None = None,
) -> LoadDistribution:
    """Each arm's wrench and torques for the object acceleration ``a_o`` (seed Part III eqs 27-28), under limits.

    Args:
        assembly: arms grasping one object (and optional rigid surfaces).
        q: a configuration on the constraint manifold (``assembly.project``).
        v: a consistent velocity (``assembly.project_velocity``); None means 0 (static).
        object_acceleration: the CoM twist acceleration ``[a_lin; alpha]``, world
            frame (planar ``[a_x, a_y, alpha_z]``); None means 0 (static).  With
            surface contacts on the object only its components in the
            directions the contacts leave free are imposed (the contacts fix the rest).
        torque_limits: as in :class:`~qphybrid.qp.HybridQP` (None: the arms' effort limits).
        metric: ``"pinv"``, ``"inertia"``, ``"weighted"``, ``"torque"``, or a
            :class:`~qphybrid.load_sharing.LoadSharing` (which carries ``W``/``M``).
        solver: a solver name or object.
        surface_forces: the normal force of each surface contact, imposed
            exactly; None lets the metric choose it (the surfaces then carry what
            they can).
        internal_force_target: a stacked internal wrench ``f*`` to add (null
            space of ``Q_s``); the answer is then ``Q^+ F_o + f*`` when no limit binds.
        soft_constraints, weights: as in :class:`~qphybrid.qp.HybridQP` (its joint-limit rows are off:
            they bound accelerations of a motion, and a load split is taken at one state).
        solver_options: passed to :func:`~qphybrid.solvers.get_solver` with a solver name
            (e.g. ``{"fallback": "quadprog"}``).

    Raises:
        ParameterError: the assembly has no object or no grasp.
        ShapeError, NonFiniteError: inputs of the wrong shape, NaN or inf.
        QPSolveError: the solver failed on a problem that has a solution (a phase-one solve
            shows it), or failed on the phase-one problem itself; the message says which.
    """
    if not isinstance(assembly, Assembly) or assembly.obj is None or not assembly.grasps:
        raise ParameterError("distribute_load needs an Assembly with an object and at least one grasp")
    qa = as_vector(q, assembly.nq, "q")
    va = np.zeros(assembly.nv) if v is None else as_vector(v, assembly.nv, "v")
    d_o = 3 if assembly.planar else 6
    a_o = np.zeros(d_o) if object_acceleration is None else as_vector(object_acceleration, d_o, "object_acceleration")
    spec = LoadSharing.named(metric)
    soft = soft_constraints if soft_constraints is not None else SoftConstraints()
    if isinstance(solver, QPSolver):
        base = solver
    elif isinstance(solver, str):
        base = get_solver(solver, **(solver_options or {}))
    else:
        raise ParameterError(f"solver must be a name or a QPSolver, got {type(solver).__name__}")
    reduced = ReducedSolver(base)
    # the solver works on the null space of the equalities: the augmented-Lagrangian term (zero there) and
    # the null-space regularization (zero once the self-motion is pinned) would only add round-off to it
    w = weights if weights is not None else Weights()
    w = replace(w, augmented=0.0, regularization=0.0)
    S = _free_object_directions(assembly, qa)
    tasks: tuple[AccelerationTask, ...] = (ObjectAccelerationTask(a_o, rows=S, hard=True),)

    def build(soft_c: SoftConstraints) -> HybridQP:
        return HybridQP(
            assembly,
            load_sharing=spec,
            solver=reduced,
            torque_limits=torque_limits,
            soft_constraints=soft_c,
            weights=w,
            joint_limits=False,  # a split of the load at one state, not a motion: no joint-limit rows
        )

    qp = build(soft)
    # the arms move as the object dictates, with no self-motion: no metric may lower its measure by accelerating it
    pin_self_motion = SelfMotionTask()
    if pin_self_motion.rows(qp.evaluate(qa, va)):
        tasks += (pin_self_motion,)
    command = Command(
        tasks=tasks,
        lam=None if surface_forces is None else np.asarray(surface_forces, dtype=float),
        lam_hard=surface_forces is not None,
        f_int=None if internal_force_target is None else np.asarray(internal_force_target, dtype=float),
    )
    infeasibility = 0.0
    slacks: dict[str, Array] = {}
    try:
        sol = qp.solve(qa, va, command)
    except QPSolveError as exc:
        if soft.torque_limits or qp.last_problem is None:
            raise
        infeasibility = phase_one(qp.last_problem.copy())
        if infeasibility <= base.feasibility_tol:
            raise QPSolveError(
                f"solver {base.name!r} failed on a load distribution that has a solution (phase one: every "
                f"limit holds with relaxation {infeasibility:.1e}): {exc}",
                problem=exc.problem,
                solver=exc.solver,
                status=exc.status,
                x=exc.x,
                violation=exc.violation,
            ) from exc
        # the best compromise: the metric's optimum with every limit moved out by the least relative amount
        reduced.relaxation = infeasibility * (1.0 + RELAXATION_MARGIN) + RELAXATION_MARGIN
        try:
            sol = qp.solve(qa, va, command)
        finally:
            reduced.relaxation = 0.0
        slacks["torque_limits"] = np.maximum(np.maximum(sol.tau - qp.tau_hi, qp.tau_lo - sol.tau), 0.0)
    feasible = infeasibility == 0.0 and sol.max_slack <= SLACK_TOL
    F = sol.F_s
    Q = sol.grasp_matrix()
    name = spec.metric
    if name == "inertia":
        Mv = spec.M if spec.M is not None else default_virtual_inertia(assembly, spec.masses)
        f_int = internal_force(F, Q, "inertia", M=Mv)
    elif name == "weighted":
        f_int = internal_force(F, Q, "weighted", W=spec.W)
    else:
        f_int = internal_force(F, Q, "pinv")
    torques = {a.name: sol.tau[assembly.arm_v[a.name]] for a in assembly.arms}
    return LoadDistribution(
        wrenches=dict(sol.grasp_wrenches),
        torques=torques,
        tau=sol.tau,
        internal_force=f_int,
        resultant=Q @ F,
        surface_forces=sol.surface_forces,
        limit_active=sol.limit_active,
        binding=sol.active_limits,
        feasible=feasible,
        infeasibility=infeasibility,
        slacks={**sol.slacks, **slacks},
        metric=name,
        solver=sol.solver,
        solve_time=sol.solve_time,
        condition=reduced.condition,
        solution=sol,
    )


__all__ = ["LoadDistribution", "distribute_load"]
