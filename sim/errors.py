"""Typed errors and warnings of the simulated plant (:mod:`sim.plant`).

Each error derives from :class:`formulations.errors.QPHybridError` (so one
``except QPHybridError`` catches everything qphybrid raises on purpose) and
from the builtin that matches its meaning.  Bad input that is not specific to
the plant (a wrong shape, a non-finite number, ``dt <= 0``, an unknown method
name) raises the shared errors of :mod:`formulations.errors`, re-exported here
for convenience.
"""

from __future__ import annotations

from formulations.errors import (
    ClosureError,
    ConstraintViolationError,
    JointLimitError,
    NonFiniteError,
    ParameterError,
    QPHybridError,
    ShapeError,
    UnknownNameError,
)


class SimulationDivergedError(QPHybridError, FloatingPointError):
    """The simulated state (or an acceleration or constraint force) became NaN or inf, or left the manifold.

    ``time`` is the simulated time [s] at the start of the step that failed,
    ``quantity`` names what went bad (``"q"``, ``"v"``, ``"qdd"``, ``"lam"``,
    ``"T_u"``, ``"contact force"`` or ``"Phi"`` for a projection that did not
    converge) and ``index`` is the first offending index (or None).
    """

    def __init__(self, message: str, *, time: float, quantity: str, index: int | None = None) -> None:
        super().__init__(message)
        self.time = time
        self.quantity = quantity
        self.index = index


class OffManifoldError(ConstraintViolationError):
    """An initial state handed to the plant is off the constraint manifold beyond the tolerance.

    ``position_error`` is ``|Phi(q)|_inf`` and ``velocity_error`` is
    ``|J_c(q) v|_inf``.
    """

    def __init__(self, message: str, *, position_error: float, velocity_error: float) -> None:
        super().__init__(message)
        self.position_error = position_error
        self.velocity_error = velocity_error


class PlantStateError(QPHybridError, RuntimeError):
    """The plant was asked to step or report a state before :meth:`sim.plant.Plant.reset` gave it one."""


class DisturbanceError(ShapeError):
    """A disturbance callable ``T_u(t, q, qd)`` returned the wrong size (or could not be evaluated)."""


class StepSizeWarning(UserWarning):
    """The step size is too large for the fastest mode of the dynamics being integrated (numbers in the text)."""


__all__ = [
    "ClosureError",
    "ConstraintViolationError",
    "DisturbanceError",
    "JointLimitError",
    "NonFiniteError",
    "OffManifoldError",
    "ParameterError",
    "PlantStateError",
    "QPHybridError",
    "ShapeError",
    "SimulationDivergedError",
    "StepSizeWarning",
    "UnknownNameError",
]
