"""Joint limits of an assembly's arms: position, velocity and effort, by joint name, in one place.

:meth:`formulations.assembly.Assembly.joint_limits` gathers them from the
arms' models (a URDF's ``<limit lower upper velocity effort>``; the built-in
arms set realistic ones).  The per-step QP bounds the joints with them and the
plant reports a crossing (``docs/robots.md``).  Conventions:

- one entry per velocity coordinate of an arm joint, in the order of
  ``Assembly.actuated_v`` (the actuated joints; with ``include_passive`` the
  unactuated arm joints follow);
- a joint with no scalar position (a continuous joint, ``nq = 2``) or with a
  limit of magnitude ``>= 1e10`` has ``-inf``/``+inf`` position bounds; a
  velocity limit ``<= 0`` (a URDF that gives none) is ``inf``;
- velocity and effort limits are symmetric (Pinocchio stores ``upper``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formulations.errors import JointLimitError

#: A position bound this large (or none) counts as no bound.
UNBOUNDED = 1.0e10


class LimitViolation(NamedTuple):
    """A joint beyond a limit: ``value`` against ``limit`` (the bound it crossed, signed)."""

    joint: str
    kind: Literal["position", "velocity"]
    value: float
    limit: float

    def describe(self) -> str:
        """One phrase: ``"<joint> <kind> <value> above|below its limit <limit>"``."""
        unit = "" if self.kind == "position" else "/s"
        side = "above" if self.value > self.limit else "below"
        return f"{self.joint} {self.kind} {self.value:.4g}{unit} {side} its limit {self.limit:.4g}{unit}"


@dataclass(frozen=True, eq=False)
class JointLimits:
    """Position, velocity and effort limits of arm joints, one entry per velocity coordinate.

    Attributes:
        names: the joints' assembly names, ``"<arm>/<joint>"``.
        v_index: each joint's index in ``v`` (for the actuated ones, ``Assembly.actuated_v``).
        q_index: each joint's index in ``q``, or ``-1`` for a joint with no scalar position.
        lower, upper: position bounds (rad or m), ``-inf``/``+inf`` where there is none.
        velocity: ``|v| <= velocity`` (rad/s or m/s), ``inf`` where there is none.
        effort: ``|tau| <= effort`` (N m or N); 0 for an unactuated joint.
        actuated: whether each joint is actuated.
    """

    names: tuple[str, ...]
    v_index: NDArray[np.intp]
    q_index: NDArray[np.intp]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    velocity: NDArray[np.float64]
    effort: NDArray[np.float64]
    actuated: NDArray[np.bool_]

    def __len__(self) -> int:
        return len(self.names)

    def positions(self, q: ArrayLike) -> NDArray[np.float64]:
        """The joints' positions in ``q`` (NaN for a joint with no scalar position)."""
        q = np.asarray(q, dtype=float)
        out = np.full(len(self), np.nan)
        has = self.q_index >= 0
        out[has] = q[self.q_index[has]]
        return out

    def violations(
        self, q: ArrayLike | None = None, v: ArrayLike | None = None, *, tol: float = 0.0
    ) -> list[LimitViolation]:
        """Every joint of ``q`` (full configuration) or ``v`` (full velocity) beyond its limits by more than ``tol``."""
        out = []
        if q is not None:
            x = self.positions(q)
            for k in np.flatnonzero((x < self.lower - tol) | (x > self.upper + tol)):
                bound = self.lower[k] if x[k] < self.lower[k] else self.upper[k]
                out.append(LimitViolation(self.names[k], "position", float(x[k]), float(bound)))
        if v is not None:
            w = np.asarray(v, dtype=float)[self.v_index]
            for k in np.flatnonzero(np.abs(w) > self.velocity + tol):
                bound = float(np.copysign(self.velocity[k], w[k]))
                out.append(LimitViolation(self.names[k], "velocity", float(w[k]), bound))
        return out

    def check(self, q: ArrayLike, v: ArrayLike | None = None, *, what: str = "q", tol: float = 1e-9) -> None:
        """Raise :class:`JointLimitError` naming every joint of ``q`` (and ``v``) beyond its limits."""
        bad = self.violations(q, v, tol=tol)
        if bad:
            raise JointLimitError(f"{what} is outside the joint limits: " + "; ".join(b.describe() for b in bad), bad)

    def into_range(self, q: ArrayLike, margin: float = 0.0) -> NDArray[np.float64]:
        """``q`` with every bounded joint inside ``[lower + m, upper - m]`` (``m`` at most a quarter range).

        A joint outside its limits goes to the middle of its range (a start away
        from the bound it broke); one inside but nearer a bound than ``m`` goes to ``m``.
        """
        out = np.array(q, dtype=float)
        has = (self.q_index >= 0) & np.isfinite(self.lower) & np.isfinite(self.upper)
        idx = self.q_index[has]
        lo, hi = self.lower[has], self.upper[has]
        m = np.minimum(margin, 0.25 * (hi - lo))
        out[idx] = into_bounds(out[idx], lo, hi, m)
        return out


def into_bounds(x: ArrayLike, lower: ArrayLike, upper: ArrayLike, margin: ArrayLike = 0.0) -> NDArray[np.float64]:
    """``x`` inside ``[lower + margin, upper - margin]``: the middle of the range where ``x`` is outside it,
    else clipped to the margin (finite bounds only)."""
    x, lo, hi = np.asarray(x, dtype=float), np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    return np.where((x < lo) | (x > hi), 0.5 * (lo + hi), np.clip(x, lo + margin, hi - margin))


def finite_bounds(lower: ArrayLike, upper: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pinocchio's position limits with ``|x| >= UNBOUNDED`` (or non-finite) turned into ``-inf``/``+inf``."""
    lo = np.array(lower, dtype=float)
    hi = np.array(upper, dtype=float)
    lo[~np.isfinite(lo) | (lo <= -UNBOUNDED)] = -np.inf
    hi[~np.isfinite(hi) | (hi >= UNBOUNDED)] = np.inf
    return lo, hi


__all__ = ["UNBOUNDED", "JointLimits", "LimitViolation", "finite_bounds", "into_bounds"]
