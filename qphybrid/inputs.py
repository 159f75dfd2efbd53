"""What a controller reads and how it is tuned: measurements (:class:`Measurement`, :class:`Forces`),
the null-space posture of redundant arms (:class:`Posture`) and the soft fallback (:class:`Fallback`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

from numpy.typing import ArrayLike

from formulations._checks import positive
from qphybrid.laws.base import SoftWeights

__all__ = ["Fallback", "Forces", "Measurement", "Posture"]


class Forces(NamedTuple):
    """Measured contact forces (force sensors), as the plant reports them.

    ``surface_forces``: ``{"contact<k>": normal force [N]}`` (positive pressing; elastic
    contacts: the spring force of eq 18), or a sequence indexed by contact ``k``.
    ``grasp_wrenches``: ``{arm: wrench of the arm on the object about its grasp point, world
    frame}``, or the stack in arm order.
    """

    surface_forces: Mapping[str, float] | ArrayLike | None = None
    grasp_wrenches: Mapping[str, ArrayLike] | ArrayLike | None = None

    @classmethod
    def from_plant(cls, plant: Any) -> Forces:
        """``Forces(plant.last_surface_forces, plant.last_grasp_wrenches)`` (the forces of the last step)."""
        return cls(plant.last_surface_forces, plant.last_grasp_wrenches)


class Measurement(NamedTuple):
    """A measured state with its forces: what a controller reads at one sample.

    ``t`` [s]; ``q`` (nq), ``v`` (nv) of the nominal assembly; forces as :class:`Forces`.
    """

    t: float
    q: ArrayLike
    v: ArrayLike
    surface_forces: Mapping[str, float] | ArrayLike | None = None
    grasp_wrenches: Mapping[str, ArrayLike] | ArrayLike | None = None


@dataclass(frozen=True)
class Posture:
    """The null-space posture task of redundant arms: ``qdd* = kp (q_ref - q) - kd qd`` with a small weight.

    ``q_ref=None`` takes the configuration of the first call after construction or
    :meth:`HybridController.reset`.  See :func:`qphybrid.qp.posture_task`.
    """

    q_ref: ArrayLike | None = None
    kp: float = 25.0
    kd: float = 10.0
    weight: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("kp", "kd"):
            object.__setattr__(self, name, positive(getattr(self, name), f"Posture.{name}", strict=False))
        object.__setattr__(self, "weight", positive(self.weight, "Posture.weight"))


@dataclass(frozen=True)
class Fallback:
    """Weights of the soft realization, used when the hard one is infeasible (a torque limit binds).

    ``task``: tangent accelerations [1/(m/s^2)^2 per row]; ``force``: normal forces [1/N^2];
    ``internal``: the internal-wrench target (:class:`~qphybrid.qp.Command` ``f_int_weight``).
    The defaults weigh a 10 N force error like a 1 m/s^2 acceleration error.
    """

    task: float = 1.0
    force: float = 1e-2
    internal: float = 1e-2

    def __post_init__(self) -> None:
        for name in ("task", "force", "internal"):
            object.__setattr__(self, name, positive(getattr(self, name), f"Fallback.{name}"))

    @property
    def weights(self) -> SoftWeights:
        """The weights as the law's :class:`~qphybrid.laws.base.Demand` takes them."""
        return SoftWeights(self.task, self.force, self.internal)
