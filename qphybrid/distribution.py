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

If the demand exceeds the torque limits, the hard problem has no solution; the
function then solves it once more with the torque box softened and reports
``feasible=False`` with the excess torques in ``slacks["torque_limits"]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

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
    JointAccelerationTask,
    ObjectAccelerationTask,
    SoftConstraints,
    Solution,
    Weights,
)
from qphybrid.solvers import QPSolver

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
        slacks: the slacks of the soft rows (``"torque_limits"`` when infeasible).
        metric: the load-sharing metric.
        solver: the solver's name.
        solve_time: seconds spent in the QP backend(s).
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
    slacks: dict[str, Array]
    metric: str
    solver: str
    solve_time: float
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


SELF_MOTION_WEIGHT = 1e4  # pins the arms' self-motion under the "torque" metric (see distribute_load)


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

    Raises:
        ParameterError: the assembly has no object or no grasp.
        ShapeError, NonFiniteError: inputs of the wrong shape, NaN or inf.
        QPSolveError: the backend failed for another reason than the torque limits.
    """
    if not isinstance(assembly, Assembly) or assembly.obj is None or not assembly.grasps:
        raise ParameterError("distribute_load needs an Assembly with an object and at least one grasp")
    qa = as_vector(q, assembly.nq, "q")
    va = np.zeros(assembly.nv) if v is None else as_vector(v, assembly.nv, "v")
    d_o = 3 if assembly.planar else 6
    a_o = np.zeros(d_o) if object_acceleration is None else as_vector(object_acceleration, d_o, "object_acceleration")
    spec = LoadSharing.named(metric)
    soft = soft_constraints if soft_constraints is not None else SoftConstraints()
    S = _free_object_directions(assembly, qa)
    task = ObjectAccelerationTask(a_o, rows=S, hard=True)
    command = Command(
        tasks=(task,),
        lam=None if surface_forces is None else np.asarray(surface_forces, dtype=float),
        lam_hard=surface_forces is not None,
        f_int=None if internal_force_target is None else np.asarray(internal_force_target, dtype=float),
    )

    def run(soft_c: SoftConstraints, sharing: LoadSharing = spec) -> Solution:
        qp = HybridQP(
            assembly,
            load_sharing=sharing,
            solver=solver,
            torque_limits=torque_limits,
            soft_constraints=soft_c,
            weights=weights,
            joint_limits=False,  # a split of the load at one state, not a motion: no joint-limit rows
        )
        return qp.solve(qa, va, command)  # the command as it is when run() is called

    if spec.metric == "torque":
        # A torque term would otherwise use the redundant arms' free self-motion to lower the torques (a
        # load distribution holds the arms' motion as the object's acceleration dictates): take the arms'
        # accelerations from a "pinv" solve (minimum self-motion; loads and limits do not change them) and pin them.
        kin = run(replace(soft, torque_limits=True), LoadSharing.named("pinv"))
        pinned = JointAccelerationTask(kin.qdd[assembly.actuated_v], weight=SELF_MOTION_WEIGHT)
        command = replace(command, tasks=(task, pinned))

    hard_ok = True
    try:
        sol = run(soft)
    except QPSolveError:
        if soft.torque_limits:
            raise
        # the torque box made it infeasible (if something else did, this raises the same way)
        sol = run(replace(soft, torque_limits=True))
        hard_ok = False
    feasible = hard_ok and sol.max_slack <= 1e-9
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
        slacks=sol.slacks,
        metric=name,
        solver=sol.solver,
        solve_time=sol.solve_time,
        solution=sol,
    )


__all__ = ["LoadDistribution", "distribute_load"]
