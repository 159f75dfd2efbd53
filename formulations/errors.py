"""Typed errors shared by every layer of qphybrid.

One root, :class:`QPHybridError`, with narrow subclasses.  Every message names
the offending value, so a user can fix the input without reading a traceback
from deep inside numpy or Pinocchio.  ``qphybrid`` and ``sim`` re-export these.
"""

from __future__ import annotations

from collections.abc import Iterable


class QPHybridError(Exception):
    """Root of every error raised on purpose by qphybrid."""


class ShapeError(QPHybridError, ValueError):
    """An array has the wrong shape (or is not a finite numeric array)."""


class ParameterError(QPHybridError, ValueError):
    """A scalar or option is out of its valid range (e.g. a negative mass)."""


class NonFiniteError(QPHybridError, ValueError):
    """An input contains NaN or inf."""


class NotSPDError(QPHybridError, ValueError):
    """A matrix that must be symmetric positive definite is not."""


class SingularGraspError(QPHybridError, ValueError):
    """A grasp matrix has lost full row rank (no load distribution exists)."""


class SingularJacobianError(QPHybridError, ValueError):
    """A Jacobian that the seed's closed forms invert is singular (or not square)."""


class SurfaceNormalError(QPHybridError, ValueError):
    """A surface has no defined normal (zero gradient) at the point asked for."""


class UnknownNameError(QPHybridError, KeyError):
    """A frame, joint, arm, metric or solver name does not exist.

    The message lists the valid choices.
    """

    def __init__(self, kind: str, name: object, choices: Iterable[str]) -> None:
        self.kind = kind
        self.name = name
        self.choices = tuple(choices)
        shown = ", ".join(repr(c) for c in self.choices[:40])
        if len(self.choices) > 40:
            shown += f", ... ({len(self.choices)} in all)"
        super().__init__(f"unknown {kind} {name!r}; valid choices: {shown}")

    def __str__(self) -> str:  # KeyError would otherwise repr() the message
        return str(self.args[0])


class ModelLoadError(QPHybridError, OSError):
    """A robot description (URDF) could not be read."""


class ConstraintViolationError(QPHybridError, ValueError):
    """A state is off the constraint manifold beyond tolerance, or cannot be projected onto it."""


class ClosureError(ConstraintViolationError):
    """The closed-chain inverse kinematics could not close every grasp and contact (within the joint limits).

    ``residual`` maps each constraint to its final ``|Phi|_inf``; ``at_limits`` names the joints held at a
    limit; ``violations`` lists what a closure without limits from the same start would break.
    """

    def __init__(
        self,
        message: str,
        *,
        residual: dict[str, float],
        at_limits: Iterable[str] = (),
        violations: Iterable[object] = (),
    ) -> None:
        super().__init__(message)
        self.residual = dict(residual)
        self.at_limits = list(at_limits)
        self.violations = list(violations)


class JointLimitError(QPHybridError, ValueError):
    """A configuration (or velocity) puts joints beyond their limits.

    ``violations`` lists them (:class:`formulations.limits.LimitViolation`: joint, kind, value, limit).
    """

    def __init__(self, message: str, violations: Iterable[object] = ()) -> None:
        super().__init__(message)
        self.violations = list(violations)


__all__ = [
    "ClosureError",
    "ConstraintViolationError",
    "JointLimitError",
    "ModelLoadError",
    "NonFiniteError",
    "NotSPDError",
    "ParameterError",
    "QPHybridError",
    "ShapeError",
    "SingularGraspError",
    "SingularJacobianError",
    "SurfaceNormalError",
    "UnknownNameError",
]
