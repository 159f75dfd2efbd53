"""Motion tasks of the per-step QP: desired accelerations ``J(q) qdd + J'(q, qd) qd = xdd*``.

A :class:`~qphybrid.qp.HybridQP` evaluates each task of a
:class:`~qphybrid.command.Command` on the step's :class:`~qphybrid.context.StepContext`
(kinematics computed once for the step) and gets its rows as :class:`TaskRows`.  The tasks here:
the object's CoM acceleration (:class:`ObjectAccelerationTask`), a frame's
acceleration (:class:`FrameAccelerationTask`) and joint accelerations
(:class:`JointAccelerationTask`, e.g. :func:`posture_task`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, NamedTuple, cast

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from formulations._checks import as_vector
from formulations.assembly import Assembly
from formulations.errors import ParameterError, ShapeError
from qphybrid._checks import _check_weight_size, _rows_spec, _state, _states, _vec, _weight
from qphybrid.context import StepContext, joint_columns

Array = NDArray[np.float64]
IntArray = NDArray[np.intp]

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_PLANAR_ROWS = np.array([0, 1, 5])


# --------------------------------------------------------------------------- tasks


class TaskRows(NamedTuple):
    """One motion task at one state: ``J qdd ~ b`` (``b = xdd* - J' qd``).

    ``J`` is ``(k, nv)``; a joint task may instead give ``J=None`` and the
    velocity indices ``columns`` it selects (``J = I[columns]``), which the QP
    adds without a matrix product.  ``object_only`` promises that ``J`` is zero
    outside the unactuated (object) columns, which saves work in the reduced QP.
    """

    J: Array | None
    b: Array
    columns: IntArray | None = None
    object_only: bool = False


#: What a task reads when it is evaluated: the step's :class:`~qphybrid.context.StepContext`
#: (kinematics and dynamics already computed on its ``data``, cached name lookups).
TaskContext = StepContext


class AccelerationTask(ABC):
    """A desired acceleration of something, ``J(q) qdd + J'(q, qd) qd = xdd*`` (weighted rows, or hard).

    Subclasses are frozen dataclasses with at least ``weight`` (scalar or one
    per row, >= 0) and ``hard`` (enforce as an equality instead of a cost).
    """

    weight: float | Array
    hard: bool

    @abstractmethod
    def evaluate(self, ctx: TaskContext) -> TaskRows:
        """The task's rows at the state of ``ctx``."""

    def soft(self, weight: float | Array) -> AccelerationTask:
        """The same task as a weighted cost (``hard=False``) with ``weight``."""
        return replace(self, weight=weight, hard=False)  # type: ignore[type-var]

    @staticmethod
    def _select(rows: IntArray | Array | None, J6: Array, err: Array) -> tuple[Array, Array]:
        if rows is None:
            return J6, err
        if rows.ndim == 1:
            idx = cast(IntArray, rows)
            return J6[idx], err[idx]
        return rows @ J6, rows @ err


@dataclass(frozen=True, eq=False)
class ObjectAccelerationTask(AccelerationTask):
    """The object's CoM twist acceleration ``[a_lin; alpha]`` (world frame; planar ``[a_x, a_y, alpha_z]``).

    ``J`` is the object frame's ``LOCAL_WORLD_ALIGNED`` Jacobian and the drift
    its classical acceleration at ``qdd = 0``, so the task asks
    ``d/dt [p_c'; omega] = target`` (seed Part III eqs 12, 26).  ``rows``
    selects components (indices into the ``d_o`` = 6 or 3 components) or is a
    ``(k, d_o)`` matrix ``S`` (the task is then ``S (J qdd + J' qd - target)``),
    e.g. the tangent directions of a table (seed Part III eq 37, ``J_t``).
    """

    target: Array
    rows: Any = None
    weight: float | Array = 1.0
    hard: bool = False

    def __post_init__(self) -> None:
        t = _vec(self.target, "ObjectAccelerationTask target")
        if t.size not in (3, 6):
            raise ShapeError(f"ObjectAccelerationTask target must have 6 (spatial) or 3 (planar) entries, got {t.size}")
        object.__setattr__(self, "target", t)
        object.__setattr__(self, "rows", _rows_spec(self.rows, t.size, "ObjectAccelerationTask"))
        w = _weight(self.weight, "ObjectAccelerationTask weight")
        k = t.size if self.rows is None else int(self.rows.shape[0])
        _check_weight_size(w, k, "ObjectAccelerationTask weight")
        object.__setattr__(self, "weight", w)
        object.__setattr__(self, "hard", bool(self.hard))

    def evaluate(self, ctx: TaskContext) -> TaskRows:
        asm = ctx.assembly
        if asm.obj is None:
            raise ParameterError("ObjectAccelerationTask needs an assembly with an object")
        d_o = 3 if asm.planar else 6
        if self.target.size != d_o:
            raise ShapeError(f"ObjectAccelerationTask target must have {d_o} entries here, got {self.target.size}")
        fid = asm.object_frame
        J6 = pin.getFrameJacobian(ctx.model, ctx.data, fid, LWA)
        a6 = pin.getFrameClassicalAcceleration(ctx.model, ctx.data, fid, LWA).vector
        if asm.planar:
            J6, a6 = J6[_PLANAR_ROWS], a6[_PLANAR_ROWS]
        J, b = self._select(self.rows, J6, self.target - a6)
        # the object is its own root body: its frame's Jacobian has no arm columns
        return TaskRows(J, b, None, ctx.object_root)


@dataclass(frozen=True, eq=False)
class FrameAccelerationTask(AccelerationTask):
    """A frame's classical acceleration ``[a_origin; alpha]`` in the world frame (``LOCAL_WORLD_ALIGNED``).

    ``target`` has 6 entries; ``rows`` selects components or is a ``(k, 6)``
    matrix.  E.g. the tangent acceleration of the tool on a wall (seed Part II
    eq 25, position control in the tangent directions).
    """

    frame: str
    target: Array
    rows: Any = None
    weight: float | Array = 1.0
    hard: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.frame, str) or not self.frame:
            raise ParameterError(f"FrameAccelerationTask frame must be a frame name, got {self.frame!r}")
        object.__setattr__(self, "target", as_vector(self.target, 6, f"FrameAccelerationTask({self.frame!r}) target"))
        object.__setattr__(self, "rows", _rows_spec(self.rows, 6, f"FrameAccelerationTask({self.frame!r})"))
        w = _weight(self.weight, "FrameAccelerationTask weight")
        _check_weight_size(w, 6 if self.rows is None else int(self.rows.shape[0]), "FrameAccelerationTask weight")
        object.__setattr__(self, "weight", w)
        object.__setattr__(self, "hard", bool(self.hard))

    def evaluate(self, ctx: TaskContext) -> TaskRows:
        fid = ctx.frame_id(self.frame)
        J6 = pin.getFrameJacobian(ctx.model, ctx.data, fid, LWA)
        a6 = pin.getFrameClassicalAcceleration(ctx.model, ctx.data, fid, LWA).vector
        return TaskRows(*self._select(self.rows, J6, self.target - a6))


@dataclass(frozen=True, eq=False)
class JointAccelerationTask(AccelerationTask):
    """Joint accelerations ``qdd[joints] = target`` (a posture task; see :func:`posture_task`).

    ``joints``: assembly joint names (e.g. ``"left/joint1"``); None means every
    actuated joint, in actuated order.
    """

    target: Array
    joints: tuple[str, ...] | None = None
    weight: float | Array = 1.0
    hard: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "target", _vec(self.target, "JointAccelerationTask target"))
        if self.joints is not None:
            joints = (self.joints,) if isinstance(self.joints, str) else tuple(self.joints)
            if not joints or not all(isinstance(j, str) for j in joints):
                raise ParameterError(f"JointAccelerationTask joints must be joint names, got {self.joints!r}")
            object.__setattr__(self, "joints", joints)
        w = _weight(self.weight, "JointAccelerationTask weight")
        _check_weight_size(w, self.target.size, "JointAccelerationTask weight")
        object.__setattr__(self, "weight", w)
        object.__setattr__(self, "hard", bool(self.hard))

    def evaluate(self, ctx: TaskContext) -> TaskRows:
        cols = ctx.joint_columns(self.joints)
        if cols.size != self.target.size:
            raise ShapeError(
                f"JointAccelerationTask target has {self.target.size} entries but the joints have {cols.size} dofs"
            )
        return TaskRows(None, self.target, cols)


def posture_task(
    assembly: Assembly,
    q: ArrayLike,
    v: ArrayLike,
    q_ref: ArrayLike,
    *,
    kp: float = 25.0,
    kd: float = 10.0,
    weight: float = 1e-3,
    joints: Sequence[str] | None = None,
) -> JointAccelerationTask:
    """A PD posture task ``qdd* = kp (q_ref - q) - kd qd`` on the actuated joints (or ``joints``).

    The null-space posture of redundant arms (``docs/qp.md``): give it a small weight
    so the motion and force tasks dominate.  ``q_ref - q`` is
    ``pin.difference(model, q, q_ref)`` (configuration-manifold aware).
    """
    model = assembly.model
    q, v = _states(q, v, assembly.nq, assembly.nv)
    q_ref = _state(q_ref, assembly.nq, "q_ref")
    err = pin.difference(model, q, q_ref)
    if joints is None:
        cols = assembly.actuated_v
        names = None
    else:
        names = tuple(joints)
        cols = joint_columns(assembly, names)
    return JointAccelerationTask(kp * err[cols] - kd * v[cols], names, weight)
