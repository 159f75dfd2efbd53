r"""The one interface of every law: ``update(t, measurement, realization) -> Demand`` (``docs/architecture.md``).

Every law of the seed, in every part, takes the sample time and the step's measurement
record (:class:`~qphybrid.context.StepContext`: the measured state and forces, and the
kinematics and dynamics of the controller's model computed once for the step) and returns a
:class:`Demand`: any of a torque target, motion tasks, surface forces and internal forces,
plus its signals.  A law declares the realizations it supports:

``"torque"``
    the law's torque is the QP's target ``tau*`` (seed Part I; the robust adaptive and the
    impedance laws of Parts II and III; the computed-torque laws on request);
``"acceleration"``
    the law's accelerations and forces are the QP's hard targets (the computed-torque laws of
    Parts II and III, and their acceleration-level forms, which run on redundant arms).

The torque-level and acceleration-level forms of one seed law share one core (the targets
of :mod:`qphybrid.laws.targets`).  :class:`~qphybrid.controller.HybridController` turns the
demand into a :class:`~qphybrid.command.Command` with :meth:`Demand.command`, and knows
nothing else of the law.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple

import numpy as np
from numpy.typing import NDArray

from formulations.errors import ParameterError, ShapeError, UnknownNameError
from qphybrid._checks import trusted
from qphybrid.command import Command

if TYPE_CHECKING:
    from formulations.assembly import Assembly
    from qphybrid.context import StepContext
    from qphybrid.tasks import AccelerationTask

Vector = NDArray[np.float64]

#: The realizations a law may support.
REALIZATIONS: tuple[str, ...] = ("torque", "acceleration")

_WORDS = {"torque": "a torque target", "acceleration": "accelerations and forces"}

__all__ = ["REALIZATIONS", "Demand", "Law", "SoftWeights", "check_same_model"]


class SoftWeights(NamedTuple):
    """Weights of a demand's soft form: tasks [1/(m/s^2)^2], surface forces [1/N^2], internal wrench."""

    task: float
    force: float
    internal: float


class Demand(NamedTuple):
    """What a law asks at one step (the fields a realization does not use are ``None``/empty).

    Attributes:
        signals: the law's own record of the step (``LawSignals``, ``HybridSignals``, ...).
        tau: the law's torque: the target of the torque realization, and the closed form of a
            computed-torque law (for the record) when it has one.
        tasks: motion tasks of the acceleration realization, as hard tasks.
        lam: surface normal forces ``lam*`` [N] (acceleration realization).
        f_int: the internal wrench ``S f_cl*``, stacked in the assembly's grasp-row order.
        xdd_t: the commanded tangent acceleration (for the record).
        error, sliding, estimate, force_error: the law's tracking error, sliding variable,
            adaptive estimate and force error (``None`` where it has none).
    """

    signals: Any
    tau: Vector | None = None
    tasks: tuple[AccelerationTask, ...] = ()
    lam: Vector | None = None
    f_int: Vector | None = None
    xdd_t: Vector | None = None
    error: Vector | None = None
    sliding: Vector | None = None
    estimate: Vector | None = None
    force_error: Vector | None = None

    def command(
        self, realization: str, extra: tuple[AccelerationTask, ...] = (), *, internal_weight: float = 0.0
    ) -> Command:
        """The hard command of ``realization`` (``extra``: tasks the controller adds, e.g. a posture).

        ``internal_weight`` is the internal wrench's own weight.  0 leaves it to the load-sharing
        metric centred on it, which is exact here: the object's acceleration and the surface
        forces are equalities, so the resultant is fixed and the metric's minimizer is
        ``Q_W^+ F_o + S f_cl*`` (``docs/qp.md``, "Load sharing").  The ``"torque"`` metric has no
        wrench metric: the controller then gives the internal wrench a weight.
        """
        if realization == "torque":
            return Command(tau=self.tau)
        # the law checked its targets: build the command without the checks of Command.__init__
        return trusted(
            Command,
            tasks=(*self.tasks, *extra),
            lam=self.lam,
            lam_weight=1.0,
            lam_hard=self.lam is not None,
            f_int=self.f_int,
            f_int_weight=float(internal_weight),
            tau=None,
            tau_weight=1.0,
        )

    def soft_command(self, weights: SoftWeights, extra: tuple[AccelerationTask, ...] = ()) -> Command | None:
        """The same targets as weighted least squares (``None`` for a torque demand, which has no targets)."""
        if not self.tasks and self.lam is None:
            return None
        return Command(
            tasks=tuple(t.soft(weights.task) for t in self.tasks) + extra,
            lam=self.lam,
            lam_weight=weights.force,
            f_int=self.f_int,
            f_int_weight=weights.internal,
        )


def check_same_model(law_asm: Assembly, asm: Assembly, who: str) -> None:
    """The law's assembly and the controller's must describe the same system (sizes and layout)."""
    mine = (law_asm.nq, law_asm.nv, law_asm.n_actuated, law_asm.n_constraints, len(law_asm.contacts))
    theirs = (asm.nq, asm.nv, asm.n_actuated, asm.n_constraints, len(asm.contacts))
    if mine != theirs or [a.name for a in law_asm.arms] != [a.name for a in asm.arms]:
        raise ShapeError(
            f"law/assembly mismatch: {who} was built for an assembly with arms {[a.name for a in law_asm.arms]}, "
            f"nq={mine[0]}, nv={mine[1]}, n_actuated={mine[2]}, {mine[3]} constraint rows and {mine[4]} surface "
            f"contact(s), but the controller's nominal_assembly has arms {[a.name for a in asm.arms]}, nq={theirs[0]}, "
            f"nv={theirs[1]}, n_actuated={theirs[2]}, {theirs[3]} constraint rows and {theirs[4]} surface contact(s)"
        )


class Law(ABC):
    """A control law of the seed behind the one interface (see the module docstring).

    Subclasses set :attr:`realizations` and implement :meth:`update`, :meth:`reset` and,
    where the choice depends on the controller's model, :meth:`realization`.
    """

    #: the realizations this law supports, the preferred one first
    realizations: ClassVar[tuple[str, ...]] = ("torque",)

    def realization(self, assembly: Assembly, asked: str = "auto") -> tuple[str, str]:
        """``(realization, reason)`` on the controller's ``assembly`` (``asked``: ``"auto"`` or a name).

        Raises :class:`~formulations.errors.ParameterError` with the reason when the law cannot
        be realized as asked, :class:`~formulations.errors.ShapeError` when it does not fit
        ``assembly``.
        """
        self.check(assembly)
        if asked == "auto":
            return self.realizations[0], self.reason(self.realizations[0])
        if asked not in REALIZATIONS:
            raise UnknownNameError("realization", asked, ("auto", *REALIZATIONS))
        if asked not in self.realizations:
            raise ParameterError(f"{type(self).__name__} cannot be realized as {_WORDS[asked]}: {self.reason(asked)}")
        return asked, self.reason(asked)

    def check(self, assembly: Assembly) -> None:  # noqa: B027 (optional hook)
        """Raise if the law does not fit the controller's ``assembly`` (sizes, layout)."""

    def reason(self, realization: str) -> str:
        """Why ``realization`` is (or is not) the one for this law."""
        return f"{type(self).__name__} supports {', '.join(self.realizations)}"

    def constrained_rows(self) -> int:
        """How many directions the acceleration realization's tasks and constraints fix (redundancy check)."""
        return 0

    @abstractmethod
    def update(self, t: float, m: StepContext, realization: str) -> Demand:
        """The demand at sample time ``t`` for the measurement ``m`` (advances the law's integrators)."""

    @abstractmethod
    def reset(self) -> None:
        """Restart: integrators and estimates back to their initial values."""
