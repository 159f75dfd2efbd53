"""Shared pieces of the constraint-space laws (seed Part II section 3, Part III section 3).

- Desired tangent motion ``x_td(t)`` (Part II eq 29, Part III section 3.1): a
  :class:`~qphybrid.laws.trajectory.Trajectory` for the position coordinates
  (and the planar angle), plus, for spatial tasks, an
  :class:`OrientationTrajectory`.  :class:`TangentTask` turns measurements into
  the errors ``e_t, ed_t`` and the feed-forward ``xd_td, xdd_td``.
- Desired forces ``lambda_d(t)``, ``f_d(t)``, ``f_cl,d(t)``: :class:`DesiredVector`
  (a constant or a function of time; forces need no derivatives in any law).
- Gain validation (:func:`diagonal_gain`, :func:`spd_gain`) with typed errors.
- The leakage terms sigma of the adaptation laws: the continuous one of Part II
  eq 43 / Part III eq 49 and the switching one of Part II eq 59.
- :class:`SampledStates`: the bookkeeping of a sampled law's internal states
  (integral force errors, parameter estimates) between calls.

Orientation: the seed's coordinates ``x_t`` (Part II eq 10, Part III eq 36) are
``phi_t(p)``; its own Euler angles (Part I eqs 1-4) are singular, and the
constraint-space Jacobians of :mod:`formulations` use the angular *velocity* for
the angular rows.  So, for a spatial task, the angular part of the tangent
error is the rotation vector ``e_R = log3(R R_d^T)`` (world frame) with rate
``ed_R = omega - omega_d``.  That is ``d/dt e_R`` to first order in ``e_R``
(the exact rate is ``J_l(e_R)^-1 (omega - R R_d^T omega_d)``), so the error
equations of Theorems 1-3 hold to first order in the orientation error: the
convergence statements become local for orientation, and stay global for the
positions.  Planar tasks have a true angle coordinate ``theta = atan2(R_10,
R_00)``; its error is wrapped to ``[-pi, pi)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from formulations._checks import as_matrix, as_spd, as_vector, finite
from formulations.errors import ParameterError, ShapeError
from formulations.jit import kernel
from qphybrid._checks import new_tuple
from qphybrid.laws.trajectory import NotTwiceDifferentiableError, Trajectory, TrajectoryPoint, require_trajectory

__all__ = [
    "AxisRotation",
    "ConstantOrientation",
    "DesiredVector",
    "OrientationPoint",
    "OrientationTrajectory",
    "SampledStates",
    "TangentErrors",
    "TangentTask",
    "check_time",
    "continuous_leakage",
    "diagonal_gain",
    "planar_angle",
    "spd_gain",
    "switching_leakage",
]

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]


def check_time(t: float) -> float:
    """``t`` as a finite float, else :class:`ShapeError` / :class:`NonFiniteError`."""
    return finite(t, "t")


# --------------------------------------------------------------------------------------------------
# Gains
# --------------------------------------------------------------------------------------------------


def diagonal_gain(value: ArrayLike, size: int, name: str, *, upper: float | None = None) -> Vector:
    """A positive-definite *diagonal* gain as the vector of its diagonal entries.

    Accepts a scalar (``value * E``), a vector of ``size`` entries or a
    diagonal ``size x size`` matrix; every entry must be ``> 0`` (and
    ``< upper`` when given), else :class:`ParameterError` naming the value.
    The seed asks for diagonal positive-definite ``k_p, k_v, k_f`` (Part II
    after eq 31, Part III after eq 41) and ``k_a = k_a E`` (after eq 37).
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{name} must be a number, a vector or a diagonal matrix, got {value!r}") from exc
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    elif arr.ndim == 2:
        arr = as_matrix(arr, (size, size), name)
        if np.any(arr != np.diag(np.diag(arr))):
            raise ParameterError(
                f"{name} must be diagonal (seed: diagonal positive-definite gains), got {arr.tolist()}"
            )
        arr = np.diag(arr).copy()
    v = as_vector(arr, size, name)
    if np.any(v <= 0.0):
        raise ParameterError(f"{name} must be positive definite (every diagonal entry > 0), got {v.tolist()}")
    if upper is not None and np.any(v >= upper):
        raise ParameterError(f"{name} must have every entry < {upper}, got {v.tolist()}")
    return v


def spd_gain(value: ArrayLike, size: int, name: str) -> Matrix:
    """A symmetric positive-definite gain matrix from a scalar, a diagonal vector or a full SPD matrix."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{name} must be a number, a vector or an SPD matrix, got {value!r}") from exc
    if arr.ndim < 2:
        return np.diag(diagonal_gain(arr, size, name))
    return as_spd(arr, size, name)


# --------------------------------------------------------------------------------------------------
# Desired forces
# --------------------------------------------------------------------------------------------------


class DesiredVector:
    """A desired force (or force vector) of fixed size: a constant or a function ``t -> value``.

    The seed only asks that the desired forces be continuous and bounded
    (Part II section 3, Part III Theorem 2); no law uses their derivatives.
    """

    def __init__(self, value: ArrayLike | Callable[[float], ArrayLike], size: int, name: str) -> None:
        self.size = int(size)
        self.name = name
        self._fun: Callable[[float], ArrayLike] | None = None
        self._const: Vector | None = None
        if callable(value):
            self._fun = value
        else:
            self._const = as_vector(np.atleast_1d(np.array(value, dtype=float)), self.size, name)
            self._const.flags.writeable = False

    @property
    def constant(self) -> Vector | None:
        """The constant value, or ``None`` for a function of time."""
        return None if self._const is None else self._const.copy()

    def __call__(self, t: float) -> Vector:
        """The value at ``t`` (checked: shape ``(size,)``, finite; a constant is one read-only array)."""
        if self._const is not None:
            return self._const
        assert self._fun is not None
        raw = self._fun(t)
        return as_vector(np.atleast_1d(np.asarray(raw, dtype=float)), self.size, f"{self.name}({t})")


# --------------------------------------------------------------------------------------------------
# Orientation trajectories (spatial tasks)
# --------------------------------------------------------------------------------------------------


class OrientationPoint(NamedTuple):
    """A desired orientation ``R_d`` with world angular velocity ``omega_d`` and acceleration ``omegad_d``."""

    R: Matrix
    omega: Vector
    omega_dot: Vector


@runtime_checkable
class OrientationTrajectory(Protocol):
    """A desired orientation with two derivatives: ``traj(t) -> OrientationPoint``."""

    def __call__(self, t: float) -> OrientationPoint:
        """``(R_d, omega_d, omegadot_d)`` at ``t`` (world frame)."""
        ...


def _rotation(R: ArrayLike, name: str) -> Matrix:
    Rm = as_matrix(R, (3, 3), name)
    if not np.allclose(Rm.T @ Rm, np.eye(3), atol=1e-9) or np.linalg.det(Rm) <= 0.0:
        raise ParameterError(f"{name} must be a rotation matrix, got {Rm.tolist()}")
    return Rm


class ConstantOrientation:
    """Hold the orientation ``R`` (``omega_d = omegadot_d = 0``)."""

    def __init__(self, R: ArrayLike) -> None:
        self.R = _rotation(R, "R")
        point = OrientationPoint(self.R.copy(), np.zeros(3), np.zeros(3))
        for a in point:
            a.flags.writeable = False
        self._point = point

    def __call__(self, t: float) -> OrientationPoint:
        """``(R, 0, 0)`` (the same read-only arrays at every ``t``)."""
        return self._point


class AxisRotation:
    """``R_d(t) = exp(angle(t) axis) R0`` about a fixed world axis; ``angle`` is a 1-D :class:`Trajectory`.

    Exact derivatives: ``omega_d = angle' axis`` and ``omegadot_d = angle'' axis``.
    """

    def __init__(self, R0: ArrayLike, axis: ArrayLike, angle: Trajectory) -> None:
        self.R0 = _rotation(R0, "R0")
        a = as_vector(axis, 3, "axis")
        norm = float(np.linalg.norm(a))
        if norm < 1e-12:
            raise ParameterError(f"axis must be non-zero, got {a.tolist()}")
        self.axis = a / norm
        self.angle = require_trajectory(angle, 1, 2, "AxisRotation")

    def __call__(self, t: float) -> OrientationPoint:
        """``(R_d, omega_d, omegadot_d)`` at ``t``."""
        p = self.angle(t)
        assert p.qd is not None and p.qdd is not None  # order 2 checked
        R = pin.exp3(float(p.q[0]) * self.axis) @ self.R0
        return OrientationPoint(R, float(p.qd[0]) * self.axis, float(p.qdd[0]) * self.axis)


def _require_orientation(orientation: object, who: str) -> OrientationTrajectory:
    if isinstance(orientation, ConstantOrientation | AxisRotation):
        return orientation
    if not callable(orientation):
        raise ParameterError(f"{who}: orientation must be an OrientationTrajectory, got {orientation!r}")
    probe = orientation(0.0)
    if not isinstance(probe, OrientationPoint):
        raise NotTwiceDifferentiableError(
            f"{who} needs a desired orientation with omega_d and omegadot_d (an OrientationTrajectory returning "
            f"OrientationPoint(R, omega, omega_dot)); {orientation!r} returned {type(probe).__name__}. Use "
            "ConstantOrientation or AxisRotation"
        )
    return orientation


# --------------------------------------------------------------------------------------------------
# Tangent task
# --------------------------------------------------------------------------------------------------


class TangentErrors(NamedTuple):
    """Errors and feed-forward of the position-controlled subspace (Part II eq 29, Part III section 3.1).

    ``x_t`` the measured coordinates (positions, then the planar angle; for a
    spatial task positions, then ``log3(R)``), ``e_t = x_t - x_td`` (angular
    part as in the module notes), ``ed_t`` its rate, ``xd_td`` and ``xdd_td``
    the desired velocity and acceleration in the same rows as ``xd_t``.
    """

    x_t: Vector
    e_t: Vector
    ed_t: Vector
    xd_td: Vector
    xdd_td: Vector


def planar_angle(R: Matrix) -> float:
    """The rotation angle about z of a rotation matrix."""
    return float(math.atan2(R[1, 0], R[0, 0]))


def _wrap(angle: float) -> float:
    return float((angle + math.pi) % (2.0 * math.pi) - math.pi)


class TangentTask:
    """The desired tangent motion of a constraint-space law and its error computation.

    ``n_positions`` position coordinates, then ``angular`` = 0 (none), 1 (a
    planar angle, part of ``trajectory``) or 3 (a spatial orientation, given by
    ``orientation``).  ``trajectory`` has dimension ``n_positions`` (+1 when
    ``angular == 1``) and two derivatives; a bare callable or a trajectory of
    lower order raises :class:`NotTwiceDifferentiableError` (the laws use
    ``xdd_td``: Part II eqs 31, 37; Part III eqs 41, 45).
    """

    def __init__(
        self,
        trajectory: Trajectory,
        n_positions: int,
        angular: int,
        orientation: OrientationTrajectory | None,
        who: str,
    ) -> None:
        if angular not in (0, 1, 3):
            raise ParameterError(f"angular must be 0, 1 or 3, got {angular}")
        self.n_positions = int(n_positions)
        self.angular = angular
        self.dim = self.n_positions + angular
        traj_dim = self.n_positions + (1 if angular == 1 else 0)
        self.trajectory = require_trajectory(trajectory, traj_dim, 2, who)
        self.orientation: OrientationTrajectory | None = None
        if angular == 3:
            if orientation is None:
                raise ParameterError(
                    f"{who}: this is a spatial task; pass orientation= (ConstantOrientation(R) or AxisRotation) for "
                    "the three angular tangent directions"
                )
            self.orientation = _require_orientation(orientation, who)
        elif orientation is not None:
            raise ParameterError(f"{who}: orientation= is only for spatial tasks (3 angular tangent directions)")

    def errors(self, t: float, positions: Vector, R: Matrix, xd_t: Vector) -> TangentErrors:
        """``TangentErrors`` from the measured tangent positions, the orientation ``R`` and the rate ``xd_t``."""
        p: TrajectoryPoint = self.trajectory(t)
        if p.qd is None or p.qdd is None:  # excluded by require_trajectory; a misbehaving trajectory
            raise NotTwiceDifferentiableError(f"the trajectory {self.trajectory!r} returned no derivatives at t={t}")
        out = np.empty((5, self.dim))  # the rows of TangentErrors
        if self.angular == 0:
            _tangent_errors(positions, _NONE, False, p.q, p.qd, p.qdd, xd_t, _NONE, _NONE, out)
        elif self.angular == 1:
            theta = planar_angle(R)
            angle = np.array([theta, _wrap(theta - float(p.q[self.n_positions]))])
            _tangent_errors(positions, angle, False, p.q, p.qd, p.qdd, xd_t, _NONE, _NONE, out)
        else:
            assert self.orientation is not None
            o = self.orientation(t)
            _spatial_errors(positions, R, o.R, p.q, p.qd, p.qdd, xd_t, o.omega, o.omega_dot, out)
        return new_tuple(TangentErrors, tuple(out))


_NONE = np.zeros(0)


@kernel
def log3(R: Matrix, out: Vector) -> None:
    """The rotation vector ``log3(R)`` into ``out`` (compiled; Pinocchio's ``log3`` to round-off).

    With ``vee(R - R^T) = 2 sin(theta) a`` and ``tr R = 1 + 2 cos(theta)``, ``theta = atan2(sin, cos)``
    (accurate at both ends, unlike ``acos``) and ``log3 = theta / (2 sin theta) vee(R - R^T)``.  Within
    0.01 of ``pi``, where ``vee(R - R^T)`` has lost its digits, the axis comes from the symmetric part
    ``R + R^T = 2 cos(theta) I + 2 (1 - cos theta) a a^T``: its largest diagonal entry gives one
    component, that column the others, and ``vee(R - R^T)`` the sign.
    """
    w0, w1, w2 = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    s = 0.5 * np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    theta = np.arctan2(s, c)
    if theta < np.pi - 1e-2:
        f = 0.5 * theta / s if s > 0.0 else 0.5
        out[0], out[1], out[2] = f * w0, f * w1, f * w2
        return
    c = max(c, -1.0)
    i0 = 0
    if R[1, 1] > R[i0, i0]:
        i0 = 1
    if R[2, 2] > R[i0, i0]:
        i0 = 2
    i1, i2 = (i0 + 1) % 3, (i0 + 2) % 3
    a0 = np.sqrt(max((R[i0, i0] - c) / (1.0 - c), 0.0))
    k = 0.5 / ((1.0 - c) * a0)
    out[i0], out[i1], out[i2] = a0, (R[i1, i0] + R[i0, i1]) * k, (R[i2, i0] + R[i0, i2]) * k
    norm = np.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2])
    scale = theta / norm if out[0] * w0 + out[1] * w1 + out[2] * w2 >= 0.0 else -theta / norm
    for i in range(3):
        out[i] *= scale


@kernel
def _spatial_errors(
    positions: Vector,
    R: Matrix,
    R_d: Matrix,
    q_d: Vector,
    qd_d: Vector,
    qdd_d: Vector,
    xd_t: Vector,
    omega_d: Vector,
    omegadot_d: Vector,
    out: Matrix,
) -> None:
    """:func:`_tangent_errors` of a spatial task: the angular rows ``log3(R)`` and ``log3(R R_d^T)`` (compiled)."""
    logs = np.empty(6)
    log3(R, logs[:3])
    log3(R @ R_d.T, logs[3:])
    _tangent_errors(positions, logs, True, q_d, qd_d, qdd_d, xd_t, omega_d, omegadot_d, out)


@kernel
def _tangent_errors(
    positions: Vector,
    angle: Vector,
    spatial: bool,
    q_d: Vector,
    qd_d: Vector,
    qdd_d: Vector,
    xd_t: Vector,
    omega_d: Vector,
    omegadot_d: Vector,
    out: Matrix,
) -> None:
    """The rows ``(x_t, e_t, ed_t, xd_td, xdd_td)`` of :meth:`TangentTask.errors` into ``out`` (compiled).

    ``angle``: none; ``[theta, wrapped theta - theta_d]`` for a planar angle (the trajectory's last
    row); or, ``spatial``, ``[log3(R), log3(R R_d^T)]`` for an orientation ``R_d`` with rates
    ``omega_d``, ``omegadot_d``.
    """
    k = positions.shape[0]
    n = xd_t.shape[0]
    x_t, e_t, ed_t, xd_td, xdd_td = out[0], out[1], out[2], out[3], out[4]
    for i in range(k):
        x_t[i] = positions[i]
        e_t[i] = positions[i] - q_d[i]
    if spatial:  # the desired angular rates are the orientation's
        for i in range(3):
            x_t[k + i] = angle[i]
            e_t[k + i] = angle[3 + i]
        for i in range(k):
            xd_td[i], xdd_td[i] = qd_d[i], qdd_d[i]
        for i in range(3):
            xd_td[k + i], xdd_td[k + i] = omega_d[i], omegadot_d[i]
    else:
        if angle.size:
            x_t[k], e_t[k] = angle[0], angle[1]
        for i in range(n):
            xd_td[i], xdd_td[i] = qd_d[i], qdd_d[i]
    for i in range(n):
        ed_t[i] = xd_t[i] - xd_td[i]


# --------------------------------------------------------------------------------------------------
# Leakage (sigma-modification)
# --------------------------------------------------------------------------------------------------


def continuous_leakage(theta_norm: float, sigma0: float, theta_bar: float) -> float:
    """Part II eq 43 / Part III eq 49: 0 below ``theta_bar``, linear up to ``sigma0`` at ``2 theta_bar``."""
    if theta_norm <= theta_bar:
        return 0.0
    if theta_norm <= 2.0 * theta_bar:
        return sigma0 * (theta_norm / theta_bar - 1.0)
    return sigma0


def switching_leakage(theta_norm: float, sigma0: float, theta_bar: float) -> float:
    """Part II eq 59: 0 for ``|Theta_hat| <= Theta_0``, ``sigma0`` above (discontinuous)."""
    return 0.0 if theta_norm <= theta_bar else sigma0


# --------------------------------------------------------------------------------------------------
# Sampled internal states
# --------------------------------------------------------------------------------------------------


class SampledStates:
    """Internal states of a sampled law (integrals, estimates), advanced from call to call.

    Semantics (as :class:`qphybrid.laws.robust.AdaptiveBoundLaw`): the states
    after a call at ``t`` are kept; a later call at ``t' > t`` advances them
    over ``dt = t' - t`` from that call; a repeated call at the same ``t``
    recomputes the step from the previous accepted call (idempotent); an
    earlier ``t`` raises :class:`ParameterError`.  The first call after
    construction or :meth:`reset` uses the initial values (``dt = None``).
    """

    def __init__(self, who: str, initial: dict[str, Vector]) -> None:
        self.who = who
        self._initial = {k: np.array(v, dtype=float) for k, v in initial.items()}
        for a in self._initial.values():
            a.flags.writeable = False
        self._anchor: tuple[float, dict[str, Vector]] | None = None
        self._current: tuple[float, dict[str, Vector]] | None = None

    def reset(self) -> None:
        """Back to the initial values; forget the time of the last call."""
        self._anchor = None
        self._current = None

    @property
    def time(self) -> float | None:
        """The time of the last accepted call (``None`` before the first)."""
        return None if self._current is None else self._current[0]

    def base(self, t: float) -> tuple[float | None, dict[str, Vector]]:
        """``(dt, states)`` to advance from for a call at ``t``: ``dt`` is ``None`` on the first call.

        The states are the kept, read-only arrays (compute new ones from them; do not edit them).
        """
        cur = self._current
        if cur is not None and t < cur[0]:
            raise ParameterError(
                f"{self.who} was called at t={t} after t={cur[0]}; its internal states only move forward "
                "(call reset() to start again)"
            )
        if cur is not None and t > cur[0]:
            self._anchor = cur
        if self._anchor is None:
            return None, self._initial
        t0, states = self._anchor
        return t - t0, states

    def accept(self, t: float, states: dict[str, Vector]) -> None:
        """Keep ``states`` as the values after the call at ``t`` (copied, read-only)."""
        kept = {}
        for k, v in states.items():
            a = np.array(v, dtype=float)
            a.flags.writeable = False
            kept[k] = a
        self._current = (t, kept)

    def keep(self, t: float, states: dict[str, Vector]) -> None:
        """As :meth:`accept` for fresh float64 arrays that nothing else holds: kept as they are, made read-only."""
        for a in states.values():
            a.flags.writeable = False
        self._current = (t, states)

    def current(self) -> dict[str, Vector]:
        """The values after the last call (the initial values before the first); copies."""
        src = self._initial if self._current is None else self._current[1]
        return {k: v.copy() for k, v in src.items()}
