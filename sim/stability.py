"""Step-size stability: cheap estimates of the fastest linear modes and the step-size warning.

The plant's fastest modes are estimated cheaply, each as ``s^2 + c s + k = 0``:
the Baumgarte error dynamics ``s^2 + 2 kd s + kp^2``, each elastic contact
``s^2 + G k_d s + G k_e`` with ``G = n^T J_k M_c^-1 J_k^T n`` the inverse
effective mass along the normal (``M_c^-1`` the constrained inverse inertia), the
joint damping (largest generalized eigenvalue of ``(D, M)``), and any
stiffness/damping a controller adds.  For each, :func:`stable_step` gives the
largest stable step of the integration method, and :func:`warn_step_size` warns
with :class:`sim.errors.StepSizeWarning` when ``dt`` exceeds ``safety`` times it.
"""

from __future__ import annotations

import math
import warnings
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from scipy.linalg import eigh

from formulations.constraint_kernel import LWA
from formulations.errors import UnknownNameError
from sim.contacts import ElasticContacts
from sim.errors import StepSizeWarning
from sim.integrators import METHODS
from sim.numerics import FloatArray


class Mode(NamedTuple):
    """One estimated linear mode ``s^2 + damping s + stiffness = 0`` and the largest stable step for it.

    ``omega`` is the largest root magnitude [rad/s], ``period`` is ``2 pi / omega``
    [s], ``dt_max`` the stability limit of the plant's method [s].
    """

    source: str
    stiffness: float
    damping: float
    omega: float
    period: float
    dt_max: float


def _rk4_growth(z: complex) -> float:
    return abs(1.0 + z + z * z / 2.0 + z**3 / 6.0 + z**4 / 24.0)


def mode_roots(k: float, c: float) -> tuple[complex, complex]:
    """The two roots of ``s^2 + c s + k = 0``."""
    disc = complex(c * c - 4.0 * k)
    r = disc**0.5
    return (-c + r) / 2.0, (-c - r) / 2.0


def _spectral_radius(method: str, k: float, c: float, h: float) -> float:
    if method == "rk4":
        return max(_rk4_growth(h * s) for s in mode_roots(k, c))
    # semi-implicit Euler on x'' = -k x - c x': v+ = v + h(-k x - c v), x+ = x + h v+
    A = np.array([[1.0 - h * h * k, h * (1.0 - h * c)], [-h * k, 1.0 - h * c]])
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def stable_step(method: str, stiffness: float, damping: float) -> float:
    """The largest step for which ``method`` is stable on ``x'' + damping x' + stiffness x = 0`` [s].

    Exact for the linear mode: the first step size at which the spectral radius
    of the method's one-step map exceeds 1 (``inf`` when the mode is static).
    """
    if method not in METHODS:
        raise UnknownNameError("integration method", method, METHODS)
    k, c = float(stiffness), float(damping)
    omega = max(abs(s) for s in mode_roots(k, c))
    if omega == 0.0:
        return math.inf
    lo, hi = 0.0, 0.5 / omega
    while _spectral_radius(method, k, c, hi) <= 1.0 + 1e-9:
        lo, hi = hi, hi * 1.25
        if hi * omega > 1e3:
            return math.inf
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _spectral_radius(method, k, c, mid) <= 1.0 + 1e-9:
            lo = mid
        else:
            hi = mid
    return lo


def estimate_modes(
    model: pin.Model,
    data: pin.Data,
    q: FloatArray,
    J: FloatArray | None,
    contacts: ElasticContacts,
    S: FloatArray,
    *,
    method: str,
    baumgarte: tuple[float, float] | None,
    joint_damping: FloatArray | None,
    stiffness: FloatArray | None,
    damping: FloatArray | None,
) -> list[Mode]:
    """The modes at ``q``, fastest (smallest ``dt_max``) first.

    ``J`` is ``J_c(q)`` (None without rigid constraints), ``S`` the actuation
    selection, ``baumgarte`` ``(kp^2, 2 kd)`` (None without rigid constraints),
    ``joint_damping`` the plant's ``D`` (per actuated joint), ``stiffness`` and
    ``damping`` a controller's actuated joint-space gains (square matrices).
    """
    M = np.asarray(pin.crba(model, data, q), dtype=float)
    M = np.triu(M) + np.triu(M, 1).T
    Minv = np.linalg.inv(M)
    if J is not None:
        X = Minv @ J.T
        Sc = J @ X
        Minv_c = Minv - X @ np.linalg.pinv(Sc, rcond=1e-10, hermitian=True) @ X.T
    else:
        Minv_c = Minv
    raw: list[tuple[str, float, float]] = []
    if baumgarte is not None:
        raw.append(("baumgarte", baumgarte[0], baumgarte[1]))
    if contacts:
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        for e in contacts.contacts:
            p = data.oMf[e.frame].translation
            n = e.plane[0] if e.plane is not None else e.surface.normal(p)
            w = pin.getFrameJacobian(model, data, e.frame, LWA)[:3].T @ n
            G = float(w @ Minv_c @ w)
            raw.append((f"elastic {e.name}", G * float(e.surface.stiffness or 0.0), G * e.surface.damping))

    def gen_max(A: FloatArray) -> float:
        return float(eigh(S.T @ A @ S, M, eigvals_only=True)[-1])

    if joint_damping is not None:
        raw.append(("joint damping", 0.0, gen_max(np.diag(joint_damping))))
    if stiffness is not None or damping is not None:
        k = gen_max(stiffness) if stiffness is not None else 0.0
        c = gen_max(damping) if damping is not None else 0.0
        raw.append(("controller", k, c))
    modes = []
    for source, k, c in raw:
        omega = max(abs(s) for s in mode_roots(k, c))
        period = 2.0 * math.pi / omega if omega > 0 else math.inf
        modes.append(Mode(source, k, c, omega, period, stable_step(method, k, c)))
    return sorted(modes, key=lambda m: m.dt_max)


def warn_step_size(dt: float, mode: Mode, method: str, safety: float, *, stacklevel: int = 2) -> None:
    """Warn (:class:`StepSizeWarning`) with the numbers when ``dt > safety * mode.dt_max``."""
    if dt > safety * mode.dt_max:
        warnings.warn(
            f"dt={dt:g} s but the fastest mode ({mode.source}: stiffness {mode.stiffness:.4g} 1/s^2, damping "
            f"{mode.damping:.4g} 1/s) has omega={mode.omega:.4g} rad/s, period {mode.period:.4g} s; "
            f"{method} is unstable beyond dt={mode.dt_max:.4g} s and needs dt < {safety * mode.dt_max:.4g} s "
            f"(safety factor {safety:g})",
            StepSizeWarning,
            stacklevel=stacklevel + 1,
        )


__all__ = ["Mode", "estimate_modes", "mode_roots", "stable_step", "warn_step_size"]
