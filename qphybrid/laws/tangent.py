r"""Tangent tasks on a surface: the position-controlled subspace at the acceleration level (seed Part II eqs 8-11, 22).

- :class:`TaskLayout` / :data:`SURFACE_TASKS`: which tangent coordinates a task has
  (surface coordinates ``phi_t``, then a planar angle or a spatial orientation);
- :class:`SurfaceTangentTask`: the QP task ``xdd_t = J_t qdd + J_t' qd`` of a contact point,
  with ``x_t = [phi_t(p); orientation]`` (Part II eqs 8, 10-11, 22 without the normal row;
  Part III eq 37's ``J_t J_sL``), which needs no ``J_w^-1``;
- :func:`tangent_measurement`: the tangent errors of a law from the step's kinematics;
- :func:`desired_tangent_acceleration`: ``xdd_td(t)`` of a law's task.

Conventions are those of the laws: ``x_f`` penetration, tangent coordinates the surface's
``phi_t``, angular errors ``log3(R R_d^T)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from formulations._checks import as_vector
from formulations.assembly import Assembly
from formulations.errors import ParameterError, UnknownNameError
from formulations.jit import kernel
from formulations.surfaces import Plane, Surface
from qphybrid._checks import new_tuple
from qphybrid.context import StepContext
from qphybrid.laws.tasks import TangentErrors, TangentTask
from qphybrid.tasks import AccelerationTask, TaskContext, TaskRows

__all__ = [
    "SURFACE_TASKS",
    "SurfaceContact",
    "SurfaceTangentTask",
    "TaskLayout",
    "desired_tangent_acceleration",
    "exact_surface",
    "surface_contact",
    "tangent_measurement",
]

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class TaskLayout(NamedTuple):
    """The tangent coordinates of a task: ``n_positions`` surface coordinates, then ``angular`` rows.

    ``angular`` is 0 (none), 1 (the planar angle about z) or 3 (a spatial orientation);
    ``planar`` says the positions use the x-y components only (seed Part II section 4).
    """

    n_positions: int
    angular: int
    planar: bool

    @property
    def dim(self) -> int:
        """The number of tangent rows."""
        return self.n_positions + self.angular

    def angular_rows(self) -> NDArray[np.intp]:
        """Rows of a 6-D ``LOCAL_WORLD_ALIGNED`` twist that are the angular tangent coordinates."""
        if self.angular == 0:
            return np.zeros(0, dtype=np.intp)
        return np.array([5], dtype=np.intp) if self.angular == 1 else np.arange(3, 6, dtype=np.intp)


#: Part II task layouts by name (seed Part II section 3: planar point, planar pose, spatial pose).
SURFACE_TASKS: dict[str, TaskLayout] = {
    "planar point": TaskLayout(1, 0, True),
    "planar pose": TaskLayout(1, 1, True),
    "spatial pose": TaskLayout(2, 3, False),
}


def desired_tangent_acceleration(task: TangentTask, t: float) -> Vector:
    """``xdd_td(t)``: the desired tangent acceleration of a law's :class:`~qphybrid.laws.tasks.TangentTask`.

    Positions (and the planar angle) from the trajectory's second derivative; for a
    spatial task the orientation trajectory's ``omegadot_d`` follows (the rows of
    :meth:`~qphybrid.laws.tasks.TangentTask.errors`).
    """
    p = task.trajectory(t)
    if p.qdd is None:  # excluded by require_trajectory(order=2)
        raise ParameterError(f"the trajectory {task.trajectory!r} returned no second derivative at t={t}")
    if task.angular == 3:
        assert task.orientation is not None  # required by TangentTask for angular == 3
        return np.r_[np.asarray(p.qdd, dtype=float), task.orientation(t).omega_dot]
    return np.asarray(p.qdd, dtype=float).copy()


# --------------------------------------------------------------------------------------------------
# The tangent task
# --------------------------------------------------------------------------------------------------


def _tangent_rows(layout: TaskLayout, sp_jacobian: Matrix) -> Matrix:
    """``T`` with ``xd_t = T [pdot; omega]``: the surface's tangent Jacobian rows, then the angular rows."""
    T = np.zeros((layout.dim, 6))
    k = layout.n_positions
    Tj = sp_jacobian[:k]
    if layout.planar:
        T[:k, :2] = Tj[:, :2]
    else:
        T[:k, :3] = Tj
    for i, row in enumerate(layout.angular_rows()):
        T[k + i, row] = 1.0
    return T


@kernel
def _tangent_task_rows(
    T: Matrix, J6: Matrix, acc: Vector, tangent_drift: Vector, n_positions: int, target: Vector, J: Matrix, b: Vector
) -> None:
    """``J = T J6`` and ``b = target - (T acc + [d/dt(J_t) pdot; 0])``: the rows of
    :class:`SurfaceTangentTask` (seed Part II eqs 10-11, 25), ``d/dt(J_t) pdot`` on the first ``n_positions``
    rows only, compiled."""
    nv = J.shape[1]
    for i in range(J.shape[0]):
        s = 0.0
        for r in range(6):
            s += T[i, r] * acc[r]
        if i < n_positions:
            s += tangent_drift[i]
        b[i] = target[i] - s
        for c in range(nv):
            s = 0.0
            for r in range(6):
                s += T[i, r] * J6[r, c]
            J[i, c] = s


@dataclass(frozen=True, eq=False)
class SurfaceTangentTask(AccelerationTask):
    """The tangent acceleration of a point on a surface: ``T (J qdd + J' qd) + T' pdot = target``.

    ``x_t = [phi_t(p)[:n_positions]; angle or orientation]`` of the frame ``frame`` (a contact
    point ``"contact<k>"``), so ``xd_t = T [pdot; omega]`` with ``T`` the rows of
    :func:`_tangent_rows`: the surface's tangent Jacobian ``J_t = d phi_t / dp`` (seed Part II
    eq 11) on the linear velocity and the identity on the angular rows.  Its derivative is
    ``T a + d/dt(J_t) pdot`` with ``a`` the frame's classical acceleration
    (``LOCAL_WORLD_ALIGNED``): the tangent rows of Part II eq 25's ``J_w qdd + J_w' qd`` and
    of Part III eq 39's ``J_c qdd_s + J_c' qd_s``, with no inverse.  ``target`` has
    ``layout.dim`` entries.  Evaluated on the QP's data at the current state.
    """

    frame: str
    surface: Surface
    layout: TaskLayout
    target: Vector
    weight: float | Vector = 1.0
    hard: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.surface, Surface) or not self.surface.has_tangent:
            raise ParameterError(f"SurfaceTangentTask needs a surface with a tangent map phi_t, got {self.surface!r}")
        object.__setattr__(
            self, "target", as_vector(self.target, self.layout.dim, f"SurfaceTangentTask({self.frame!r}) target")
        )
        w = self.weight
        if not isinstance(w, float | int):
            w = as_vector(w, self.layout.dim, "SurfaceTangentTask weight")
            if np.any(w < 0):
                raise ParameterError(f"SurfaceTangentTask weight must be >= 0, got {w.tolist()}")
        elif w < 0:
            raise ParameterError(f"SurfaceTangentTask weight must be >= 0, got {w}")
        else:
            w = float(w)
        object.__setattr__(self, "weight", w)
        object.__setattr__(self, "hard", bool(self.hard))

    def evaluate(self, ctx: TaskContext) -> TaskRows:
        """The task's rows at the state of ``ctx`` (frame Jacobian, classical drift, surface curvature).

        A :class:`~formulations.surfaces.Plane`'s ``J_t`` is constant and its drift zero: its rows
        ``T`` are kept in ``ctx.constants`` and no surface point is evaluated.
        """
        surface, layout = self.surface, self.layout
        fid = ctx.frame_id(self.frame)
        J6, acc = ctx.frame_motion(fid)  # a rigid contact's: read once per step with the constraint rows
        key = ("surface task", fid, layout, id(surface))
        hit = ctx.constants.get(key)
        if hit is None or hit[0] is not surface:
            hit = ctx.constants[key] = _task_constants(ctx, fid, surface, layout)
        T, drift = hit[1], hit[2]
        if T is None or drift is None:  # not a plane: J_t and its drift at the point
            _, _, sp = ctx.surface_point(fid, surface)
            Tj, drift = sp.tangent_jacobian, sp.tangent_drift
            assert Tj is not None and drift is not None  # has_tangent checked
            if Tj.flags.writeable:  # a curved surface: J_t moves with the point
                T = _tangent_rows(layout, Tj)
            else:  # a constant J_t (read-only): its rows once
                rows_key = ("tangent rows", layout, id(Tj))
                rows = ctx.constants.get(rows_key)
                if rows is None or rows[0] is not Tj:
                    rows = ctx.constants[rows_key] = (Tj, _tangent_rows(layout, Tj))
                T = rows[1]
        dim = T.shape[0]  # layout.dim
        J, b = np.empty((dim, J6.shape[1])), np.empty(dim)
        _tangent_task_rows(T, J6, acc, drift, layout.n_positions, self.target, J, b)
        return new_tuple(TaskRows, (J, b, None, hit[3]))


def _task_constants(
    ctx: TaskContext, fid: int, surface: Surface, layout: TaskLayout
) -> tuple[Surface, Matrix | None, Vector | None, bool]:
    """``(surface, T, tangent drift, object only)`` of a :class:`SurfaceTangentTask` (``T`` and the drift None:
    not a plane, whose ``T`` and drift come from the surface point)."""
    parent = ctx.model.frames[fid].parentJoint
    object_only = bool(ctx.object_root and parent == ctx.assembly.object_joint)
    if type(surface) is not Plane:
        return surface, None, None, object_only
    T = _tangent_rows(layout, surface.tangent_jacobian(np.zeros(3)))
    T.flags.writeable = False
    return surface, T, np.zeros(2), object_only


def tangent_measurement(
    task: TangentTask,
    layout: TaskLayout,
    t: float,
    surface: Surface | None,
    data: pin.Data,
    model: pin.Model,
    frame: int,
    body_frame: int,
    ctx: StepContext | None = None,
) -> tuple[TangentErrors, float]:
    """Tangent errors at ``t`` from the kinematics in ``data`` (placements and velocities computed).

    With a surface the positions are ``phi_t`` of the point ``frame`` and their rates
    ``J_t pdot``; without one the positions are the origin of ``frame``.  The orientation and
    the angular rates are those of ``body_frame``.  Returns the errors and the penetration.
    ``ctx``: the step's context when ``data`` is its data (the surface point is then shared
    with the QP's tangent task).
    """
    k = layout.n_positions
    x_f = 0.0
    if surface is not None:
        if ctx is not None:
            p, pdot, sp = ctx.surface_point(frame, surface)
        else:
            p = data.oMf[frame].translation
            pdot = pin.getFrameVelocity(model, data, frame, LWA).linear
            sp = surface.evaluate(p, pdot)
        assert sp.tangent is not None and sp.tangent_jacobian is not None
        Tj = sp.tangent_jacobian[:k]
        positions = np.asarray(sp.tangent[:k], dtype=float)
        rates = Tj[:, :2] @ pdot[:2] if layout.planar else Tj @ pdot
        g = sp.gradient
        x_f = -sp.value / math.sqrt(g @ g)
    else:
        p = data.oMf[frame].translation
        pdot = pin.getFrameVelocity(model, data, frame, LWA).linear
        positions = p[:k].copy()
        rates = pdot[:k]
    omega = pin.getFrameVelocity(model, data, body_frame, LWA).angular
    ang = omega[2:3] if layout.angular == 1 else (omega if layout.angular == 3 else omega[:0])
    R = data.oMf[body_frame].rotation
    return task.errors(t, positions, R, np.concatenate((rates, ang))), x_f


def exact_surface(assembly: Assembly, contact: int) -> tuple[bool, list[str]]:
    """Whether ``assembly``'s only rigid surface contact is ``contact<k>`` (the QP then has its force row)."""
    rigid = [b.name for b in assembly.constraint_blocks if b.kind == "surface"]
    return rigid == [f"contact{contact}"], rigid


class SurfaceContact(NamedTuple):
    """A single-arm law's contact: the surface, its task layout, the contact frame (name and id)."""

    surface: Surface
    layout: TaskLayout
    frame_name: str
    frame: int


def surface_contact(assembly: Assembly, contact: int, task: str | None, who: str, *, elastic: bool) -> SurfaceContact:
    """Check and describe the contact of a seed Part II law on one arm (any number of joints).

    ``elastic``: the law needs an elastic surface (the impedance law) rather than a rigid one (the
    computed torque at acceleration level, whose normal force is a QP variable).  ``task``: the
    name of the tangent coordinates (:data:`SURFACE_TASKS`), default by the number of joints.
    """
    if not isinstance(assembly, Assembly):
        raise ParameterError(f"{who} needs a formulations.assembly.Assembly, got {assembly!r}")
    if len(assembly.arms) != 1 or assembly.obj is not None:
        hint = "" if elastic else "; use CooperativeAccelerationLaw"
        raise ParameterError(f"{who} needs one arm and no object (seed Part II){hint}")
    if not 0 <= contact < len(assembly.contacts):
        raise ParameterError(f"contact index {contact} out of range: the assembly has {len(assembly.contacts)}")
    surface = assembly.contacts[contact].surface
    if elastic and not surface.is_elastic:
        raise ParameterError(
            f"{who}: surface {surface.name!r} is rigid; the impedance law regulates an elastic surface's force "
            "(eq 18): pass stiffness= to the surface, or use SurfaceAccelerationLaw on a rigid one"
        )
    if not elastic and not surface.is_rigid:
        raise ParameterError(f"{who}: surface {surface.name!r} is elastic; the QP realizes rigid surfaces only")
    if not surface.has_tangent:
        raise ParameterError(f"surface {surface.name!r} has no tangent map phi_t: pass tangent= (Part II eq 8)")
    name = task if task is not None else {2: "planar point", 3: "planar pose"}.get(assembly.nv, "spatial pose")
    if name not in SURFACE_TASKS:
        raise UnknownNameError("Part II task", name, list(SURFACE_TASKS))
    frame_name = f"contact{contact}"
    return SurfaceContact(surface, SURFACE_TASKS[name], frame_name, int(assembly.model.getFrameId(frame_name)))
