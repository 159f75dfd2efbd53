"""Desired joint trajectories ``q_d(t)`` with their first two derivatives (seed Part I Assumption 5).

Every Part I law is a function of ``(q_d, qd_d, qdd_d)``: the nominal law (2)
uses ``edd_r = qdd_d - U ed`` and ``ed_r = qd_d - U e``, so the seed requires
``q_d in C^2`` with bounded derivatives (Assumption 5).  A trajectory here is
anything that satisfies the small :class:`Trajectory` protocol: it has a
dimension ``dim``, an ``order`` (how many derivatives it supplies, 0-2) and is
called as ``traj(t) -> TrajectoryPoint(q, qd, qdd)``.

Built-ins, all twice continuously differentiable:

- :class:`Cosine`: ``q_d = offset + amplitude cos(omega t + phase)``; the seed's
  ``q_d1 = q_d2 = 0.1 cos(10 t)`` (Part I section 5) is ``Cosine([0.1, 0.1], 10.0)``.
- :class:`PolynomialTrajectory`: a polynomial in ``t - t0`` per joint, optionally
  held constant outside a window (only if that keeps it C^2), with the
  rest-to-rest quintic :meth:`PolynomialTrajectory.rest_to_rest`.
- :class:`Spline`: a cubic spline through way-points (``scipy``), C^2 on its span.
- :class:`CallableTrajectory`: user functions for ``q_d``, ``qd_d`` and ``qdd_d``.

A bare callable (position only) is refused where derivatives are needed:
:func:`require_trajectory` raises :class:`NotTwiceDifferentiableError` (a
:class:`~formulations.errors.ParameterError`), because differentiating a user's
function numerically inside a control loop would silently amplify noise.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from formulations._checks import as_matrix, as_vector, finite
from formulations.errors import ParameterError, ShapeError
from formulations.jit import kernel

__all__ = [
    "CallableTrajectory",
    "Cosine",
    "NotTwiceDifferentiableError",
    "PolynomialTrajectory",
    "Spline",
    "Trajectory",
    "TrajectoryPoint",
    "require_trajectory",
]


class NotTwiceDifferentiableError(ParameterError):
    """A desired trajectory does not supply (or is not) the derivatives a law needs (Assumption 5)."""


class TrajectoryPoint(NamedTuple):
    """``(q_d, qd_d, qdd_d)`` at one instant; a derivative the trajectory does not supply is ``None``."""

    q: NDArray[np.float64]
    qd: NDArray[np.float64] | None
    qdd: NDArray[np.float64] | None


@runtime_checkable
class Trajectory(Protocol):
    """What a law needs from a desired trajectory.

    ``dim`` is the number of joint coordinates, ``order`` the number of time
    derivatives supplied (2 for every built-in), and ``traj(t)`` returns a
    :class:`TrajectoryPoint` whose arrays have length ``dim``.
    """

    @property
    def dim(self) -> int:
        """Number of joint coordinates."""
        ...

    @property
    def order(self) -> int:
        """How many time derivatives ``traj(t)`` supplies (0, 1 or 2)."""
        ...

    def __call__(self, t: float) -> TrajectoryPoint:
        """``(q_d, qd_d, qdd_d)`` at time ``t``."""
        ...


class Cosine:
    """``q_d(t) = offset + amplitude * cos(omega t + phase)``, element-wise (C^infinity).

    ``amplitude`` fixes the dimension; ``omega``, ``offset`` and ``phase`` are
    scalars or vectors of that length.  The seed's desired motion (Part I
    section 5, ``q_d1 = q_d2 = 0.1 cos(10 t)``) is ``Cosine([0.1, 0.1], 10.0)``.
    """

    order = 2

    def __init__(
        self, amplitude: ArrayLike, omega: ArrayLike, *, offset: ArrayLike = 0.0, phase: ArrayLike = 0.0
    ) -> None:
        self.amplitude = as_vector(np.atleast_1d(np.asarray(amplitude, dtype=float)), None, "amplitude")
        n = self.amplitude.shape[0]
        self.omega = self._broadcast(omega, n, "omega")
        self.offset = self._broadcast(offset, n, "offset")
        self.phase = self._broadcast(phase, n, "phase")

    @staticmethod
    def _broadcast(value: ArrayLike, n: int, name: str) -> NDArray[np.float64]:
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 0:
            arr = np.full(n, float(arr))
        return as_vector(arr, n, name)

    @property
    def dim(self) -> int:
        """Number of joint coordinates (the length of ``amplitude``)."""
        return int(self.amplitude.shape[0])

    def __call__(self, t: float) -> TrajectoryPoint:
        """``(q_d, qd_d, qdd_d)`` at ``t``."""
        t = finite(t, "t")
        arg = self.omega * t + self.phase
        c, s = np.cos(arg), np.sin(arg)
        return TrajectoryPoint(
            self.offset + self.amplitude * c,
            -self.amplitude * self.omega * s,
            -self.amplitude * self.omega**2 * c,
        )

    def __repr__(self) -> str:
        return f"Cosine(amplitude={self.amplitude.tolist()}, omega={self.omega.tolist()})"


@kernel
def _polynomial_point(s: float, c: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    """``(p(s), p'(s), p''(s))`` of ``p(s) = sum_k c[k] s^k`` per column into ``out``'s rows, by Horner's rule
    (compiled)."""
    deg = c.shape[0] - 1
    for j in range(c.shape[1]):
        v = c[deg, j]
        d1 = 0.0
        d2 = 0.0
        for k in range(deg - 1, -1, -1):  # p = c_k + s p, p' = p + s p', p'' = 2 p' + s p''
            d2 = 2.0 * d1 + s * d2
            d1 = v + s * d1
            v = c[k, j] + s * v
        out[0, j], out[1, j], out[2, j] = v, d1, d2


class PolynomialTrajectory:
    """``q_d(t) = sum_k coefficients[k] * (t - t0)**k`` per joint (C^infinity).

    ``coefficients`` has shape ``(degree + 1, dim)`` (a 1-D array is one joint).
    With ``hold=(t_start, t_end)`` the trajectory is the polynomial on
    ``[t_start, t_end]`` and constant (zero velocity and acceleration) outside
    it; the constructor checks that velocity and acceleration vanish at both
    ends, because otherwise the held trajectory would not be C^2 (Assumption 5)
    and raises :class:`NotTwiceDifferentiableError` naming the end that fails.
    """

    order = 2

    def __init__(self, coefficients: ArrayLike, *, t0: float = 0.0, hold: tuple[float, float] | None = None) -> None:
        c = np.asarray(coefficients, dtype=float)
        if c.ndim == 1:
            c = c[:, None]
        self.coefficients = as_matrix(c, (None, None), "coefficients")
        if self.coefficients.shape[0] == 0 or self.coefficients.shape[1] == 0:
            raise ShapeError(f"coefficients must have shape (degree + 1, dim), got {self.coefficients.shape}")
        self.t0 = finite(t0, "t0")
        self.coefficients = np.ascontiguousarray(self.coefficients)
        self.hold: tuple[float, float] | None = None
        if hold is not None:
            lo, hi = finite(hold[0], "hold[0]"), finite(hold[1], "hold[1]")
            if not hi > lo:
                raise ParameterError(f"hold must be (t_start, t_end) with t_end > t_start, got {hold!r}")
            scale = 1.0 + float(np.max(np.abs(self.coefficients)))
            for label, tb in (("start", lo), ("end", hi)):
                _, v, a = self._poly(tb)
                if max(float(np.max(np.abs(v))), float(np.max(np.abs(a)))) > 1e-9 * scale:
                    raise NotTwiceDifferentiableError(
                        f"holding the polynomial outside hold={hold!r} is not C^2: at the {label} t={tb} "
                        f"qd_d={v.tolist()} and qdd_d={a.tolist()} must vanish"
                    )
            self.hold = (lo, hi)

    @classmethod
    def rest_to_rest(
        cls, q_start: ArrayLike, q_end: ArrayLike, duration: float, *, t_start: float = 0.0
    ) -> PolynomialTrajectory:
        """The quintic ``q_start -> q_end`` in ``duration`` with zero velocity and acceleration at both ends.

        ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5``; the trajectory holds
        ``q_start`` before ``t_start`` and ``q_end`` after ``t_start + duration``.
        """
        q0 = as_vector(np.atleast_1d(np.asarray(q_start, dtype=float)), None, "q_start")
        q1 = as_vector(np.atleast_1d(np.asarray(q_end, dtype=float)), q0.shape[0], "q_end")
        T = finite(duration, "duration")
        if T <= 0.0:
            raise ParameterError(f"duration must be > 0, got {T}")
        d = q1 - q0
        coeffs = np.zeros((6, q0.shape[0]))
        coeffs[0] = q0
        coeffs[3] = 10.0 * d / T**3
        coeffs[4] = -15.0 * d / T**4
        coeffs[5] = 6.0 * d / T**5
        return cls(coeffs, t0=t_start, hold=(t_start, t_start + T))

    @property
    def dim(self) -> int:
        """Number of joint coordinates."""
        return int(self.coefficients.shape[1])

    def _poly(self, t: float) -> NDArray[np.float64]:
        """The rows ``q, qd, qdd`` of the polynomial at ``t``."""
        out = np.empty((3, self.coefficients.shape[1]))
        _polynomial_point(t - self.t0, self.coefficients, out)
        return out

    def __call__(self, t: float) -> TrajectoryPoint:
        """``(q_d, qd_d, qdd_d)`` at ``t`` (held constant outside ``hold`` if given)."""
        t = finite(t, "t")
        if self.hold is not None and not self.hold[0] <= t <= self.hold[1]:
            q = self._poly(min(max(t, self.hold[0]), self.hold[1]))[0]
            return TrajectoryPoint(q, np.zeros(self.dim), np.zeros(self.dim))
        q, qd, qdd = self._poly(t)
        return TrajectoryPoint(q, qd, qdd)


class Spline:
    """A cubic spline through way-points ``positions[k]`` at ``times[k]`` (C^2 on ``[times[0], times[-1]]``).

    ``bc_type`` is scipy's (``"clamped"``: zero end velocities, the default;
    ``"natural"``: zero end accelerations; ``"not-a-knot"``).  Outside the
    span the spline is not extended: no cubic through given way-points has
    both zero velocity and zero acceleration at an end, so holding it would
    break C^2 and extrapolating it would invent motion.  Asking for such a
    ``t`` raises :class:`~formulations.errors.ParameterError` naming the span.
    """

    order = 2

    def __init__(self, times: ArrayLike, positions: ArrayLike, *, bc_type: str = "clamped") -> None:
        self.times = as_vector(times, None, "times")
        if self.times.shape[0] < 2 or not np.all(np.diff(self.times) > 0):
            raise ParameterError(f"times must be strictly increasing with at least 2 entries, got {self.times}")
        pos = np.asarray(positions, dtype=float)
        if pos.ndim == 1:
            pos = pos[:, None]
        self.positions = as_matrix(pos, (self.times.shape[0], None), "positions")
        if bc_type not in ("clamped", "natural", "not-a-knot"):
            raise ParameterError(f"bc_type must be 'clamped', 'natural' or 'not-a-knot', got {bc_type!r}")
        self._spline = CubicSpline(self.times, self.positions, axis=0, bc_type=bc_type, extrapolate=False)

    @property
    def dim(self) -> int:
        """Number of joint coordinates."""
        return int(self.positions.shape[1])

    def __call__(self, t: float) -> TrajectoryPoint:
        """``(q_d, qd_d, qdd_d)`` at ``t`` in ``[times[0], times[-1]]``."""
        t = finite(t, "t")
        if not self.times[0] <= t <= self.times[-1]:
            raise ParameterError(f"t={t} is outside the spline's span [{self.times[0]}, {self.times[-1]}]")
        return TrajectoryPoint(
            np.asarray(self._spline(t), dtype=float),
            np.asarray(self._spline(t, 1), dtype=float),
            np.asarray(self._spline(t, 2), dtype=float),
        )


VectorFunction = Callable[[float], ArrayLike]


class CallableTrajectory:
    """A trajectory from user functions ``position(t)``, ``velocity(t)``, ``acceleration(t)``.

    ``order`` is the number of derivative functions given (an acceleration
    without a velocity is refused).  With ``check_times`` the constructor
    compares each given derivative with a central difference of the function
    below it at those times (step ``1e-5`` s, relative tolerance ``rtol``) and
    raises :class:`NotTwiceDifferentiableError` on a mismatch, which catches
    a wrong sign or a forgotten chain-rule factor.
    """

    def __init__(
        self,
        position: VectorFunction,
        velocity: VectorFunction | None = None,
        acceleration: VectorFunction | None = None,
        *,
        check_times: Sequence[float] = (),
        rtol: float = 1e-4,
    ) -> None:
        if not callable(position):
            raise ParameterError(f"position must be callable t -> q_d, got {position!r}")
        if acceleration is not None and velocity is None:
            raise NotTwiceDifferentiableError("an acceleration function needs a velocity function too")
        for name, f in (("velocity", velocity), ("acceleration", acceleration)):
            if f is not None and not callable(f):
                raise ParameterError(f"{name} must be callable t -> vector, got {f!r}")
        self._f: tuple[VectorFunction, ...] = tuple(f for f in (position, velocity, acceleration) if f is not None)
        self._dim = as_vector(np.atleast_1d(np.asarray(position(0.0), dtype=float)), None, "position(0)").shape[0]
        h = 1e-5
        for t in check_times:
            t = finite(t, "check time")
            for k in range(1, len(self._f)):
                fd = (self._value(k - 1, t + h) - self._value(k - 1, t - h)) / (2 * h)
                given = self._value(k, t)
                err = float(np.max(np.abs(fd - given)))
                if err > rtol * (1.0 + float(np.max(np.abs(fd)))):
                    which = ("velocity", "acceleration")[k - 1]
                    raise NotTwiceDifferentiableError(
                        f"{which}(t) does not match the derivative of the function below it at t={t}: "
                        f"given {given.tolist()}, central difference {fd.tolist()} (max error {err:.3e})"
                    )

    def _value(self, k: int, t: float) -> NDArray[np.float64]:
        name = ("position", "velocity", "acceleration")[k]
        return as_vector(np.atleast_1d(np.asarray(self._f[k](t), dtype=float)), self._dim, f"{name}({t})")

    @property
    def dim(self) -> int:
        """Number of joint coordinates (the length of ``position(0)``)."""
        return int(self._dim)

    @property
    def order(self) -> int:
        """How many derivative functions were given (0, 1 or 2)."""
        return len(self._f) - 1

    def __call__(self, t: float) -> TrajectoryPoint:
        """``(q_d, qd_d, qdd_d)`` at ``t``; missing derivatives are ``None``."""
        t = finite(t, "t")
        n = len(self._f)
        return TrajectoryPoint(
            self._value(0, t),
            self._value(1, t) if n > 1 else None,
            self._value(2, t) if n > 2 else None,
        )


def require_trajectory(trajectory: object, dim: int, order: int, who: str) -> Trajectory:
    """Check that ``trajectory`` is a :class:`Trajectory` of dimension ``dim`` with ``order`` derivatives.

    ``who`` names the law in the message.  A bare callable (it gives ``q_d``
    only) and a trajectory of too low an order raise
    :class:`NotTwiceDifferentiableError`; a wrong dimension raises
    :class:`~formulations.errors.ShapeError`.
    """
    names = {1: "q_d and qd_d", 2: "q_d, qd_d and qdd_d (q_d in C^2, seed Part I Assumption 5)"}
    if not isinstance(trajectory, Trajectory):
        if callable(trajectory):
            raise NotTwiceDifferentiableError(
                f"{who} needs a desired trajectory that supplies {names[order]}; got the bare callable "
                f"{trajectory!r}, which gives q_d only. Wrap it as CallableTrajectory(q_d, qd_d, qdd_d) or "
                "use Cosine, PolynomialTrajectory or Spline"
            )
        raise ParameterError(f"{who} needs a Trajectory (dim, order, __call__(t)), got {trajectory!r}")
    if int(trajectory.dim) != dim:
        raise ShapeError(f"{who}: the trajectory has dim={trajectory.dim} but the model has nv={dim}")
    if int(trajectory.order) < order:
        raise NotTwiceDifferentiableError(
            f"{who} needs a desired trajectory that supplies {names[order]}; {trajectory!r} supplies only "
            f"{int(trajectory.order)} derivative(s)"
        )
    return trajectory
