"""Unstructured uncertainties T_u(t, q, qd) acting on the plant's actuated joints (seed Part I eq 1, Part II eq 9a).

The seed writes the uncertain dynamics as

    M(q) qdd + C(q, qd) qd + G(q) + T_u = T          (Part I eq 1)
    M(q) qdd + C(q, qd) qd + G(q) + T_u = T - T_c    (Part II eq 9a)

so ``T_u`` sits on the LEFT, next to ``G``: a positive ``T_u`` opposes the
actuator torque.  :class:`sim.plant.Plant` applies it with exactly that sign.

A disturbance is any callable ``T_u(t, q, qd) -> array of shape (n_actuated,)``
where ``t`` is the time [s], ``q`` one coordinate per actuated joint
(``assembly.actuated_coordinates(q)``: ``q[assembly.actuated_q]``, a continuous
joint's angle; passive joints left out) and ``qd`` the actuated joint velocities
(``v[assembly.actuated_v]``), both in arm order.  For the seed's two-link arm
these are just ``q`` and ``qd``.  The plant evaluates it at every stage of the integrator
(it is part of the dynamics, not held over a step like the torque).

Built-ins, from the seed's Part I section 5 simulation (``i`` runs over the joints):

- :func:`seed_polynomial`: ``T_ui = q_i + qd_i + q_i qd_i + cos(omega_f t)`` (controllers 1-2);
- :func:`seed_quadratic`: ``T_ui = q_i + qd_i + q_i qd_i + q_i^2 + qd_i^2 + cos(omega_f t)`` (controllers 3-4);
- :func:`zero`: no disturbance.

The seed uses ``omega_f = 1`` or ``100`` rad/s.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formulations.errors import NonFiniteError, ParameterError, ShapeError
from sim.errors import DisturbanceError

Disturbance = Callable[[float, NDArray[np.float64], NDArray[np.float64]], ArrayLike]
"""``T_u(t, q, qd) -> (n_actuated,)``: see the module docstring for the arguments and the sign."""


def zero(t: float, q: NDArray[np.float64], qd: NDArray[np.float64]) -> NDArray[np.float64]:
    """No disturbance: ``T_u = 0`` (one zero per actuated joint)."""
    return np.zeros(np.shape(qd))


def _omega(omega_f: float) -> float:
    try:
        w = float(omega_f)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"omega_f must be a number [rad/s], got {omega_f!r}") from exc
    if not math.isfinite(w):
        raise NonFiniteError(f"omega_f must be finite, got {w}")
    if w < 0.0:
        raise ParameterError(f"omega_f must be >= 0 [rad/s], got {w}")
    return w


def _same_size(q: NDArray[np.float64], qd: NDArray[np.float64], name: str) -> None:
    if np.shape(q) != np.shape(qd):
        raise ShapeError(
            f"{name} needs one coordinate per actuated velocity (the seed's T_ui uses q_i and qd_i): "
            f"got q of shape {np.shape(q)} and qd of shape {np.shape(qd)}"
        )


class SeedPolynomial:
    """Seed Part I section 5, controllers 1-2: ``T_ui = q_i + qd_i + q_i qd_i + cos(omega_f t)``."""

    def __init__(self, omega_f: float = 1.0) -> None:
        self.omega_f = _omega(omega_f)

    def __call__(self, t: float, q: NDArray[np.float64], qd: NDArray[np.float64]) -> NDArray[np.float64]:
        _same_size(q, qd, type(self).__name__)
        return q + qd + q * qd + math.cos(self.omega_f * t)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(omega_f={self.omega_f:g})"


class SeedQuadratic(SeedPolynomial):
    """Seed Part I section 5, controllers 3-4: ``T_ui = q_i + qd_i + q_i qd_i + q_i^2 + qd_i^2 + cos(omega_f t)``."""

    def __call__(self, t: float, q: NDArray[np.float64], qd: NDArray[np.float64]) -> NDArray[np.float64]:
        _same_size(q, qd, type(self).__name__)
        return q + qd + q * qd + q * q + qd * qd + math.cos(self.omega_f * t)


def seed_polynomial(omega_f: float = 1.0) -> SeedPolynomial:
    """The seed's first uncertainty (Part I section 5, controllers 1-2), ``omega_f`` in rad/s."""
    return SeedPolynomial(omega_f)


def seed_quadratic(omega_f: float = 1.0) -> SeedQuadratic:
    """The seed's quadratic uncertainty (Part I section 5, controllers 3-4), ``omega_f`` in rad/s."""
    return SeedQuadratic(omega_f)


def evaluate_checked(
    disturbance: Disturbance, t: float, q: NDArray[np.float64], qd: NDArray[np.float64], n_actuated: int
) -> NDArray[np.float64]:
    """Evaluate ``disturbance(t, q, qd)`` and check it returns ``n_actuated`` finite numbers.

    Raises :class:`sim.errors.DisturbanceError` naming the expected and the
    returned size (or the exception the callable raised), and
    :class:`formulations.errors.NonFiniteError` naming the indices of NaN/inf.
    """
    if not callable(disturbance):
        raise DisturbanceError(f"a disturbance must be a callable T_u(t, q, qd), got {disturbance!r}")
    try:
        raw: Any = disturbance(t, q, qd)
    except (ShapeError, ParameterError):
        raise
    except Exception as exc:
        raise DisturbanceError(
            f"disturbance {disturbance!r} failed at t={t:g} with q of shape {q.shape} and qd of shape "
            f"{qd.shape}: {type(exc).__name__}: {exc}"
        ) from exc
    try:
        out = np.asarray(raw, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DisturbanceError(f"disturbance {disturbance!r} must return numbers, got {raw!r}") from exc
    if out.shape != (n_actuated,):
        raise DisturbanceError(
            f"disturbance {disturbance!r} must return shape ({n_actuated},) (one torque per actuated joint, "
            f"n_actuated={n_actuated}), got shape {out.shape}"
        )
    if not np.all(np.isfinite(out)):
        bad = np.flatnonzero(~np.isfinite(out)).tolist()
        raise NonFiniteError(f"disturbance {disturbance!r} returned NaN or inf at indices {bad} (t={t:g}): {out}")
    return out


__all__ = [
    "Disturbance",
    "SeedPolynomial",
    "SeedQuadratic",
    "evaluate_checked",
    "seed_polynomial",
    "seed_quadratic",
    "zero",
]
