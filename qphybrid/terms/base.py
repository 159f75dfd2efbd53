r"""What every term of the per-step QP is: rows over ``x = [qdd, tau, lam]`` (``docs/qp.md``).

A term is a small object with two methods, in the manner of pink's tasks and limits:

- :meth:`Term.shape` says, once per command structure, how many rows it needs
  (equalities, inequalities, slacks, residual variables);
- :meth:`Term.fill` writes them each step through a :class:`~qphybrid.assembler.Writer`,
  on one block of ``x`` (``qdd``, ``tau`` or ``lam``).  The writer maps them onto the
  solver's variables through the elimination in use (:mod:`qphybrid.elimination`).

Three kinds: objectives (weighted least squares or a quadratic on a block), equalities,
and limits (``lo <= L y <= hi``, hard, or soft with one slack per row and the cost
``w_l s + w_q s^2 / 2``).  A new limit is a new :class:`Term` subclass handed to
:class:`~qphybrid.qp.HybridQP` (``limits=``); nothing else changes.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Any, NamedTuple

if TYPE_CHECKING:
    from qphybrid.assembler import Writer
    from qphybrid.command import Command
    from qphybrid.context import StepContext
    from qphybrid.qp import HybridQP

__all__ = ["Shape", "Term"]


class Shape(NamedTuple):
    """The rows a term needs for one command structure.

    ``eq`` equality rows; ``ineq`` inequality rows; ``soft`` slack variables (0: hard rows;
    otherwise row ``i`` uses slack ``i mod soft``, so a two-sided soft limit of ``k`` rows
    asks ``ineq=2k, soft=k``); ``shared``: every row uses the term's one slack (``soft=1``),
    so the cost acts on the largest violation, a smaller problem than a slack per row;
    ``residual`` residual variables ``e`` of a weighted least-squares objective written as
    equalities ``L z - e = b`` (its weight then sits on a constant diagonal of ``P``, which
    lets DAQP keep its factorization).
    """

    eq: int = 0
    ineq: int = 0
    soft: int = 0
    residual: int = 0
    shared: bool = False


class Term(ABC):
    """A piece of the per-step QP (see the module docstring).

    ``name`` labels the term's slacks in :attr:`~qphybrid.command.Solution.slacks` and its
    rows in :attr:`~qphybrid.command.Solution.active`.
    """

    name: str = "term"
    #: the term writes something each step (False: :meth:`prepare` writes all of it, :meth:`fill` is empty)
    fills: bool = True

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "fill" in cls.__dict__ and "fills" not in cls.__dict__:
            cls.fills = True  # a subclass's own fill writes rows, whatever its base said

    @abstractmethod
    def shape(self, qp: HybridQP, command: Command) -> Shape:
        """The rows this term needs for ``command``'s structure (called once per structure)."""

    @abstractmethod
    def fill(self, w: Writer, ctx: StepContext, command: Command) -> None:
        """Write this step's rows (the context holds the state's kinematics and dynamics)."""

    def prepare(self, w: Writer) -> None:  # noqa: B027 (an optional hook, empty by default)
        """Write what is constant for the layout (e.g. a constant Hessian: :meth:`Writer.base_cost_lam`)."""
