"""The robust terms ``T_rob`` of seed Part I, laws 1-4 (eqs 5-6, 19-20, 33, 42a-43).

Each law is ``T = T_nom + T_rob`` (eq 2) with the nominal law of
:mod:`qphybrid.laws.joint_space` using ``k_d = k_u`` (the seed's eq 6 writes
``k_u`` where eq 2 writes ``k_d``; line 820 gives ``k_u = 200``) and
``U = mu E_n``.  ``x_e = [e; ed]`` (section 3.3).

- Law 1, polynomial (eqs 5-6): ``T_rob = -k_c |e|^2 e_s``.
- Law 2, saturation (eqs 19-20): ``T_rob = -k_c |e|^2 |e_s| e_s / (|e_s| + xi)``.
- Law 3, continuous VS (eq 33):
  ``T_rob = -phi_r2^2 e_s / (|e_s| phi_r2 + xi(t)) - phi_u2^2 e_s / (|e_s| phi_u2 + xi(t))``
  with ``phi_r2 = a_0 + a_1 |x_e| + a_2 |x_e|^2`` (Lemma 5),
  ``phi_u2 = sum_i b_i |x_e|^i`` (Assumption 8) and ``xi(t) = alpha exp(-beta t)``.
- Law 4, adaptive bounds (eqs 42a, 42b, 43): eq 33 with the estimates
  ``phi_r2_hat = R_r a_hat``, ``phi_u2_hat = R_u b_hat``,
  ``R = [1, |x_e|, |x_e|^2, ...]``, updated by
  ``a_hat' = Gamma_r (R_r^T |e_s| - omega_r a_hat)`` and
  ``b_hat' = Gamma_u (R_u^T |e_s| - omega_u b_hat)`` (leakage omega > 0).

Decisions where the seed leaves room:

- ``xi`` in the simulations (section 5, "per figure caption"): the captions give
  one constant value per run, so ``beta = 0``, ``alpha = xi``.  Law 2:
  ``xi = 0.1`` with ``omega_f = 100`` (Figs 11, 13, 15, 17) and ``xi = 0.5``
  with ``omega_f = 1`` (Figs 12, 14, 16, 18).  Law 3: ``xi = 0.7`` with
  ``omega_f = 100`` (Figs 19, 21, 23, 25) and ``xi = 0.1`` with ``omega_f = 1``
  (Figs 20, 22, 24, 26); the text (line 826) calls 0.7 "no chattering" and
  0.1 "chattering".  Law 4: ``xi = 0.1`` for both (Figs 27-36).
- Law 2 at ``xi = 0`` is *not* a sign law as the seed says (line 428): since
  ``kappa`` contains ``|e_s|``, eq 19 at ``xi = 0`` is exactly eq 5.  The seed's
  ``xi > 0`` is required here; use :class:`PolynomialLaw` for ``xi = 0``.
- Laws 3-4 allow ``alpha = 0`` (the pure VS law of Theorem 3's remark (i));
  the term is then discontinuous at ``e_s = 0``, where it is taken as 0.
- Law 4's ODE (42a, 42b) is integrated with the controller's own sampling
  interval (the difference between successive call times), by the trapezoid
  rule by default (second order; the leakage part is treated implicitly, a
  scalar division since Gamma is diagonal) or by explicit Euler.  The seed
  states no discretization.  Gamma must be diagonal (the seed's choice,
  line 641) and the initial estimates non-negative: then the drive
  ``R^T |e_s|`` is non-negative and the estimates stay non-negative for any
  step with ``dt * gamma_i * omega <= 2`` (trapezoid) or ``<= 1`` (Euler),
  which is checked; so ``phi_hat >= 0`` and eq 43's denominators stay positive.
- The seed's complete law 4 (line 651) writes ``M_0(q_d; Theta)``; that is a
  typo for ``Theta_0`` (the true Theta is unknown): the nominal model is used.
- Gamma conditions: Theorems 3 and 4 need only ``k_u > 0`` (their gamma_0 is
  ``2 k_u / sigma_max``), and ``omega > 0`` for Theorem 4.  Theorems 1 and 2 need
  ``gamma_1 > 0`` and ``gamma_2 > 0``, which can only be checked when the
  bounds ``c`` (Lemma 4) and ``d`` (Assumption 7) are known: pass
  ``known_bounds=KnownBounds(c, d)`` and the constructor raises
  :class:`~formulations.errors.ParameterError` with the smallest admissible
  ``k_u`` (:func:`required_k_u`).  The seed gives no numbers for ``c, d``.

Two facts about the seed's example that the tests establish
(``tests/test_laws_part1.py``):

- "Chattering" (line 826, conclusion (iv)) is a property of the *sampled*
  loop: eq 33 is continuous for ``xi > 0``, but inside the boundary layer it
  acts as the gain ``phi_r2^2/xi + phi_u2^2/xi`` (500 for ``a = b = [5, 5, 5]``,
  ``xi = 0.1``) added to ``k_u``.  With the torque held over a period ``h`` the
  loop oscillates from sample to sample once
  ``h (k_u + that gain) / lambda_min(M) > 2``.  At 1 kHz on the seed's arm,
  ``xi = 0.1`` chatters and ``xi = 0.7`` does not; at 2 kHz neither does.
  Choose ``xi`` (or ``alpha``, ``beta``) with the control period in mind.
- The seed's ``a = [5, 5, 5]`` does not bound ``dR_r`` on its own example: the
  gravity error alone is about 10 N m, so Lemma 5 fails there and Theorem 3's
  ball is not guaranteed.  The loop stays bounded through ``k_u e_s``.
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from formulations._checks import as_vector, positive
from formulations.errors import ParameterError, ShapeError
from formulations.jit import kernel
from qphybrid.laws.joint_space import JointSpaceLaw, RobustPart, TimeGrid
from qphybrid.laws.trajectory import Trajectory

__all__ = [
    "AdaptiveBoundLaw",
    "AdaptiveState",
    "ContinuousVSLaw",
    "KnownBounds",
    "PolynomialLaw",
    "SaturationLaw",
    "boundary_layer",
    "continuous_vs_term",
    "polynomial_bound",
    "polynomial_term",
    "regressor_row",
    "required_k_u",
    "saturation_term",
]

Vector = NDArray[np.float64]


# --------------------------------------------------------------------------------------------------
# Closed forms
# --------------------------------------------------------------------------------------------------


def polynomial_term(e: Vector, e_s: Vector, k_c: float) -> Vector:
    """Eq 5: ``T_rob = -k_c |e|^2 e_s``."""
    return -k_c * float(e @ e) * e_s


def saturation_term(e: Vector, e_s: Vector, k_c: float, xi: float) -> Vector:
    """Eq 19: ``T_rob = -kappa e_s / (|e_s| + xi)`` with ``kappa = k_c |e|^2 |e_s|`` (``xi > 0``)."""
    n_s = float(np.linalg.norm(e_s))
    return -(k_c * float(e @ e) * n_s / (n_s + xi)) * e_s


def regressor_row(x_norm: float, length: int) -> Vector:
    """``R = [1, |x_e|, |x_e|^2, ..., |x_e|^(length-1)]`` (section 4, the regressor-like rows R_r, R_u)."""
    return np.asarray(x_norm, dtype=float) ** np.arange(length)


def polynomial_bound(coefficients: Vector, x_norm: float) -> float:
    """``phi = sum_i coefficients[i] |x_e|^i`` (Lemma 5's phi_r2 = R_r a, Assumption 8's phi_u2 = R_u b)."""
    return float(regressor_row(x_norm, len(coefficients)) @ coefficients)


def boundary_layer(alpha: float, beta: float, t: float) -> float:
    """``xi(t) = alpha exp(-beta t)`` (eqs 33, 43)."""
    return alpha * math.exp(-beta * t)


def continuous_vs_term(phi: float, e_s: Vector, xi: float) -> Vector:
    """One term of eq 33/43: ``-phi^2 e_s / (|e_s| phi + xi)``; zero where the denominator is zero."""
    den = float(np.linalg.norm(e_s)) * phi + xi
    if den <= 0.0:
        return np.zeros_like(e_s)
    return -(phi * phi / den) * e_s


# --------------------------------------------------------------------------------------------------
# Gain conditions of Theorems 1 and 2
# --------------------------------------------------------------------------------------------------


@kernel
def _bounded_vs(e: Vector, ed: Vector, e_s: Vector, a: Vector, b: Vector, xi: float) -> tuple[Vector, float, float]:
    """Eq 33 (and eq 43 with estimates), compiled: ``(T_rob, phi_r2, phi_u2)``.

    ``phi_r2 = sum_i a_i |x_e|^i``, ``phi_u2 = sum_i b_i |x_e|^i`` with ``|x_e|^2 = |e|^2 + |ed|^2``
    (:func:`polynomial_bound`), ``T_rob`` the sum of the two :func:`continuous_vs_term` s.
    """
    n = e.shape[0]
    x2 = 0.0
    ns2 = 0.0
    for i in range(n):
        x2 += e[i] * e[i] + ed[i] * ed[i]
        ns2 += e_s[i] * e_s[i]
    x = np.sqrt(x2)
    n_s = np.sqrt(ns2)
    phi_r = 0.0
    for i in range(a.shape[0]):
        phi_r += a[i] * x**i
    phi_u = 0.0
    for i in range(b.shape[0]):
        phi_u += b[i] * x**i
    c = 0.0
    for phi in (phi_r, phi_u):
        den = n_s * phi + xi
        if den > 0.0:
            c += phi * phi / den
    T = np.empty(n)
    for i in range(n):
        T[i] = -c * e_s[i]
    return T, phi_r, phi_u


@kernel
def _bound_estimate(
    x: float, n_s: float, est: Vector, gamma: Vector, omega: float, old: Vector, dt: float, euler: bool
) -> tuple[Vector, Vector, float]:
    """One step of eq 42a/42b (compiled): ``(estimate, drive, max dt gamma omega)``.

    ``drive = R^T |e_s|`` with ``R = [1, |x_e|, |x_e|^2, ...]`` (:func:`regressor_row`); from ``est``
    and the previous drive ``old``, explicit Euler ``est + dt gamma (old - omega est)`` or the
    trapezoid ``(est + dt/2 gamma (old - omega est + drive)) / (1 + dt/2 gamma omega)``.  ``dt = 0``
    returns ``est``.
    """
    m = est.shape[0]
    drive = np.empty(m)
    new = np.empty(m)
    g_max = -np.inf
    for i in range(m):
        drive[i] = x**i * n_s
        g = dt * gamma[i] * omega
        g_max = max(g_max, g)
        if euler:
            new[i] = est[i] + dt * gamma[i] * (old[i] - omega * est[i])
        else:
            new[i] = (est[i] + 0.5 * dt * gamma[i] * (old[i] - omega * est[i] + drive[i])) / (1.0 + 0.5 * g)
    return new, drive, g_max


class KnownBounds(NamedTuple):
    """The known coefficients of ``phi_r1`` (Lemma 4, ``c``) and ``phi_u1`` (Assumption 7, ``d``), 4 each."""

    c: ArrayLike
    d: ArrayLike


def _bounds(bounds: KnownBounds) -> tuple[Vector, Vector]:
    c = as_vector(bounds.c, 4, "known_bounds.c")
    d = as_vector(bounds.d, 4, "known_bounds.d")
    for name, v in (("c", c), ("d", d)):
        if np.any(v < 0):
            raise ParameterError(f"known_bounds.{name} must be >= 0 (norm-bound coefficients), got {v.tolist()}")
    return c, d


def required_k_u(bounds: KnownBounds, *, k_c: float, mu: float, xi: float | None = None) -> float:
    """The infimum of ``k_u`` for which Theorem 1 (``xi=None``) or Theorem 2 (law 2's ``xi``) applies.

    The theorems need ``gamma_1 > 0`` and ``gamma_2 > 0`` for some ``eps > 0``
    (the weight of ``e^T F e`` in V, eq 7).  With ``s_i = c_i + d_i``:

    - ``gamma_2 = eps mu - X - 1/4``, ``X = s_3^2 mu^2 / (2 k_c)`` (Thm 1) or
      ``[s_3 mu + k_c xi]^2 / (2 k_c)`` (Thm 2), so ``eps > eps_min = (X + 1/4)/mu``;
    - ``gamma_1 = k_u/2 - s_2 - s_3^2/(2 k_c) - [s_1 + s_2 mu + eps]^2`` falls with ``eps``,

    hence the condition is ``k_u > 2 (s_2 + s_3^2/(2 k_c) + [s_1 + s_2 mu + eps_min]^2)``,
    the value returned.  The gammas are those printed after eqs 13 and 26.
    """
    c, d = _bounds(bounds)
    k_c = positive(k_c, "k_c")
    mu = positive(mu, "mu")
    s = c + d
    X = (s[3] * mu) ** 2 / (2 * k_c) if xi is None else (s[3] * mu + k_c * positive(xi, "xi")) ** 2 / (2 * k_c)
    eps_min = (X + 0.25) / mu
    return 2.0 * (s[2] + s[3] ** 2 / (2 * k_c) + (s[1] + s[2] * mu + eps_min) ** 2)


def _check_gain_condition(
    bounds: KnownBounds | None, k_u: float, k_c: float, mu: float, xi: float | None, theorem: str
) -> None:
    if bounds is None:
        return
    k_min = required_k_u(bounds, k_c=k_c, mu=mu, xi=xi)
    if not k_u > k_min:
        c, d = _bounds(bounds)
        raise ParameterError(
            f"k_u = {k_u} is too small for the known bounds c={c.tolist()}, d={d.tolist()} "
            f"(k_c={k_c}, mu={mu}{'' if xi is None else f', xi={xi}'}): {theorem} needs gamma_1 > 0 and "
            f"gamma_2 > 0, which requires k_u > {k_min:.6g}"
        )


def _nonnegative_vector(value: ArrayLike, name: str, size: int | None = None) -> Vector:
    v = as_vector(np.atleast_1d(np.asarray(value, dtype=float)), size, name)
    if v.shape[0] == 0:
        raise ShapeError(f"{name} must have at least one coefficient")
    if np.any(v < 0):
        raise ParameterError(f"{name} must be >= 0 (bounding-function coefficients), got {v.tolist()}")
    return v


def _nonnegative(value: float, name: str) -> float:
    return positive(value, name, strict=False)


# --------------------------------------------------------------------------------------------------
# Laws 1-3 (known bounds)
# --------------------------------------------------------------------------------------------------


class PolynomialLaw(JointSpaceLaw):
    """Law 1 (seed Part I section 3.1, eqs 5-6): ``T = T_nom - k_c |e|^2 e_s`` with ``k_d = k_u``.

    ``k_u, k_c, mu > 0``.  With ``known_bounds`` (``c`` of Lemma 4, ``d`` of
    Assumption 7) the constructor checks Theorem 1's ``gamma_1, gamma_2 > 0``
    (:func:`required_k_u`).  Seed values: ``k_u = 200, k_c = 150, mu = 2``.
    """

    def __init__(
        self,
        model: pin.Model,
        trajectory: Trajectory,
        *,
        k_u: float,
        k_c: float,
        mu: float,
        known_bounds: KnownBounds | None = None,
        precompute: TimeGrid | None = None,
    ) -> None:
        super().__init__(model, trajectory, k_d=k_u, mu=mu, precompute=precompute)
        self.k_u = self.k_d
        self.k_c = positive(k_c, "k_c")
        _check_gain_condition(known_bounds, self.k_u, self.k_c, self.mu, None, "Theorem 1")

    def _robust(self, t: float, e: Vector, ed: Vector, e_s: Vector) -> RobustPart:
        return RobustPart(polynomial_term(e, e_s, self.k_c))


class SaturationLaw(JointSpaceLaw):
    """Law 2 (section 3.2, eqs 19-20): ``T = T_nom - k_c |e|^2 |e_s| e_s / (|e_s| + xi)``.

    ``k_u, k_c, mu, xi > 0``; ``known_bounds`` as in :class:`PolynomialLaw`
    (Theorem 2's gammas, whose ``gamma_2`` contains ``xi``).  Seed: ``xi = 0.1``
    for ``omega_f = 100`` and ``0.5`` for ``omega_f = 1`` (figure captions 11-18).
    """

    def __init__(
        self,
        model: pin.Model,
        trajectory: Trajectory,
        *,
        k_u: float,
        k_c: float,
        mu: float,
        xi: float,
        known_bounds: KnownBounds | None = None,
        precompute: TimeGrid | None = None,
    ) -> None:
        super().__init__(model, trajectory, k_d=k_u, mu=mu, precompute=precompute)
        self.k_u = self.k_d
        self.k_c = positive(k_c, "k_c")
        try:
            self.xi = positive(xi, "xi")
        except ParameterError as exc:
            raise ParameterError(
                f"{exc} (eq 19 needs xi > 0; at xi = 0 it is eq 5 exactly: use PolynomialLaw)"
            ) from exc
        _check_gain_condition(known_bounds, self.k_u, self.k_c, self.mu, self.xi, "Theorem 2")

    def _robust(self, t: float, e: Vector, ed: Vector, e_s: Vector) -> RobustPart:
        return RobustPart(saturation_term(e, e_s, self.k_c, self.xi), xi=self.xi)


class ContinuousVSLaw(JointSpaceLaw):
    """Law 3 (section 3.3, eq 33): the continuous VS law with known bounding functions.

    ``a`` are the coefficients of ``phi_r2`` (Lemma 5; 3 in the seed), ``b``
    those of ``phi_u2`` (Assumption 8; ``p + 1``), both ``>= 0``;
    ``xi(t) = alpha exp(-beta t)`` with ``alpha, beta >= 0`` (``alpha = 0`` is
    the discontinuous VS law).  Seed: ``a = b = [5, 5, 5]``, ``k_u = 200``,
    ``mu = 2``, constant ``xi`` (``beta = 0``) of 0.7 or 0.1.
    """

    def __init__(
        self,
        model: pin.Model,
        trajectory: Trajectory,
        *,
        k_u: float,
        mu: float,
        a: ArrayLike,
        b: ArrayLike,
        alpha: float,
        beta: float = 0.0,
        precompute: TimeGrid | None = None,
    ) -> None:
        super().__init__(model, trajectory, k_d=k_u, mu=mu, precompute=precompute)
        self.k_u = self.k_d
        self.a = _nonnegative_vector(a, "a")
        self.b = _nonnegative_vector(b, "b")
        self.alpha = _nonnegative(alpha, "alpha")
        self.beta = _nonnegative(beta, "beta")

    def _robust(self, t: float, e: Vector, ed: Vector, e_s: Vector) -> RobustPart:
        xi = boundary_layer(self.alpha, self.beta, t)
        T, phi_r, phi_u = _bounded_vs(e, ed, e_s, self.a, self.b, xi)
        return RobustPart(T, xi=xi, phi_r=phi_r, phi_u=phi_u)


# --------------------------------------------------------------------------------------------------
# Law 4 (adaptive bounds)
# --------------------------------------------------------------------------------------------------


class AdaptiveState(NamedTuple):
    """Law 4's internal state after the call at time ``t``.

    ``a_hat``, ``b_hat`` are the bound estimates at ``t``; ``drive_a`` and
    ``drive_b`` the drives ``R_r^T |e_s|``, ``R_u^T |e_s|`` measured at ``t``
    (needed for the next step).  ``t`` is ``None`` before the first call.
    """

    t: float | None
    a_hat: Vector
    b_hat: Vector
    drive_a: Vector
    drive_b: Vector


def _diagonal_gain(value: ArrayLike, size: int, name: str) -> Vector:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    elif arr.ndim == 2:
        if arr.shape != (size, size) or np.any(arr != np.diag(np.diag(arr))):
            raise ParameterError(
                f"{name} must be a positive scalar, a vector of {size} diagonal entries or a diagonal "
                f"{size}x{size} matrix (seed line 641), got {arr.tolist()}"
            )
        arr = np.diag(arr)
    v = as_vector(arr, size, name)
    if np.any(v <= 0):
        raise ParameterError(f"{name} must be positive definite (diagonal entries > 0), got {v.tolist()}")
    return v


class AdaptiveBoundLaw(JointSpaceLaw):
    """Law 4 (section 4, eqs 42a, 42b, 43): eq 33 with adaptively estimated bounds.

    ``a0``, ``b0`` are the initial estimates (their lengths are those of
    ``R_r`` and ``R_u``: 3 and ``p + 1``; the seed starts from zero);
    ``Gamma_r``, ``Gamma_u`` diagonal positive (scalar, diagonal vector or
    diagonal matrix); leakages ``omega_r, omega_u > 0`` (required by
    Theorem 4, whose gamma_0 contains them).  Seed: ``Gamma = diag(15, 5, 5)``,
    ``omega = 0.1``, ``xi = 0.1`` (``alpha = 0.1, beta = 0``).

    State: the estimates live in this object only (:attr:`state`, an
    :class:`AdaptiveState`), never on the caller's arrays.  Each call to
    :meth:`step`/:meth:`torque` at a time ``t`` later than the previous call
    advances them from the previous call's time to ``t`` (``update``:
    ``"trapezoid"`` or ``"euler"``, see the module notes); the first call
    after construction or :meth:`reset` uses ``a0, b0``.  A repeated call at
    the same ``t`` recomputes that step from the previous accepted one (so it
    is idempotent); an earlier ``t`` raises
    :class:`~formulations.errors.ParameterError`.
    """

    def __init__(
        self,
        model: pin.Model,
        trajectory: Trajectory,
        *,
        k_u: float,
        mu: float,
        Gamma_r: ArrayLike,
        Gamma_u: ArrayLike,
        omega_r: float,
        omega_u: float,
        alpha: float,
        beta: float = 0.0,
        a0: ArrayLike = (0.0, 0.0, 0.0),
        b0: ArrayLike = (0.0, 0.0, 0.0),
        update: Literal["trapezoid", "euler"] = "trapezoid",
        precompute: TimeGrid | None = None,
    ) -> None:
        super().__init__(model, trajectory, k_d=k_u, mu=mu, precompute=precompute)
        self.k_u = self.k_d
        self.a0 = _nonnegative_vector(a0, "a0")
        self.b0 = _nonnegative_vector(b0, "b0")
        self.Gamma_r = _diagonal_gain(Gamma_r, len(self.a0), "Gamma_r")
        self.Gamma_u = _diagonal_gain(Gamma_u, len(self.b0), "Gamma_u")
        for name, w in (("omega_r", omega_r), ("omega_u", omega_u)):
            try:
                positive(w, name)
            except ParameterError as exc:
                raise ParameterError(
                    f"{exc} (the leakage of eq 42a/42b must be > 0: Theorem 4's gamma_0 = "
                    "min{2 k_u, omega_r, omega_u}/sigma_max would be 0)"
                ) from exc
        self.omega_r, self.omega_u = float(omega_r), float(omega_u)
        self.alpha = _nonnegative(alpha, "alpha")
        self.beta = _nonnegative(beta, "beta")
        if update not in ("trapezoid", "euler"):
            raise ParameterError(f"update must be 'trapezoid' or 'euler', got {update!r}")
        self.scheme = update
        self._anchor: AdaptiveState | None = None
        self._current: AdaptiveState | None = None

    @property
    def state(self) -> AdaptiveState:
        """The estimates after the last call (``t=None`` and ``a0, b0`` before the first call); a copy."""
        if self._current is None:
            z_a, z_b = np.zeros_like(self.a0), np.zeros_like(self.b0)
            return AdaptiveState(None, self.a0.copy(), self.b0.copy(), z_a, z_b)
        s = self._current
        return AdaptiveState(s.t, s.a_hat.copy(), s.b_hat.copy(), s.drive_a.copy(), s.drive_b.copy())

    def reset(self) -> None:
        """Restore the initial estimates ``a0, b0`` and forget the time of the last call."""
        super().reset()
        self._anchor = None
        self._current = None

    def _advance(
        self, est: Vector, gamma: Vector, omega: float, old: Vector, x: float, n_s: float, dt: float
    ) -> tuple[Vector, Vector]:
        """``(estimate, drive)`` after a step ``dt`` from ``est`` (``dt = 0``: ``est`` itself)."""
        new, drive, g_max = _bound_estimate(x, n_s, est, gamma, omega, old, dt, self.scheme == "euler")
        limit = 2.0 if self.scheme == "trapezoid" else 1.0
        if g_max > limit:
            raise ParameterError(
                f"law 4's {self.scheme} step dt={dt} is too long for Gamma*omega={(gamma * omega).tolist()}: "
                f"dt*gamma*omega = {g_max:.4g} > {limit} would make the bound estimates negative; "
                "call the law more often"
            )
        return new, drive

    def _robust(self, t: float, e: Vector, ed: Vector, e_s: Vector) -> RobustPart:
        x = math.sqrt(float(e @ e + ed @ ed))
        n_s = math.sqrt(float(e_s @ e_s))
        cur = self._current
        if cur is not None and cur.t is not None and t < cur.t:
            raise ParameterError(
                f"AdaptiveBoundLaw was called at t={t} after t={cur.t}; its state only moves forward "
                "(call reset() to start again)"
            )
        if cur is not None and cur.t is not None and t > cur.t:
            self._anchor = cur
        base = self._anchor
        if base is None or base.t is None:  # the first call: a0, b0 (a step of length 0)
            a_hat, drive_a = self._advance(self.a0, self.Gamma_r, self.omega_r, self.a0, x, n_s, 0.0)
            b_hat, drive_b = self._advance(self.b0, self.Gamma_u, self.omega_u, self.b0, x, n_s, 0.0)
        else:
            dt = t - base.t
            a_hat, drive_a = self._advance(base.a_hat, self.Gamma_r, self.omega_r, base.drive_a, x, n_s, dt)
            b_hat, drive_b = self._advance(base.b_hat, self.Gamma_u, self.omega_u, base.drive_b, x, n_s, dt)
        self._current = AdaptiveState(t, a_hat, b_hat, drive_a, drive_b)
        xi = boundary_layer(self.alpha, self.beta, t)
        T, phi_r, phi_u = _bounded_vs(e, ed, e_s, a_hat, b_hat, xi)
        return RobustPart(T, xi=xi, phi_r=phi_r, phi_u=phi_u, a_hat=a_hat.copy(), b_hat=b_hat.copy())
