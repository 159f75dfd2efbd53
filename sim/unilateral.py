"""Unilateral rigid contacts: an active set of surface rows, lift-off when the force would pull, touchdown events.

A rigid surface contact made with ``Contact(..., unilateral=True)`` holds ``phi(p) >= 0``
with a normal force ``lambda >= 0`` (positive when the point presses on the surface,
:mod:`formulations.dynamics`), instead of the seed's bilateral ``phi(p) = 0`` (Part II
eq 9b, Part III eq 16).  The plant keeps each such contact either *active* (its row is a
constraint of the KKT system, as a bilateral one) or *released* (its row is not):

- lift-off: at the start of each step the plant solves the KKT system with the active rows;
  while an active row's ``lambda`` is negative, the most negative one is released and the
  system solved again (an active set at the acceleration level, at most one pass per
  contact).  The event's time interpolates ``lambda`` linearly between the previous step's
  start (where it was >= 0) and this one, to its zero crossing;
- flight: a released row is masked out of the KKT system (its row of ``J_c``, its drift and
  its residual are zero, so its multiplier is exactly zero);
- touchdown: when the contact point's gap ``phi / |grad phi|`` (``>= 0`` in free space)
  becomes <= 0 at the end of a step, the row is active again, and the end state is projected
  onto the constraints with it: ``q`` onto ``phi = 0`` and ``v`` by the ``M``-weighted projection,
  which is a perfectly inelastic impact (the impulse ``J_c^T p`` that removes the least kinetic
  energy).  The event's time interpolates the gap linearly to its zero crossing.

Both events are :class:`sim.contacts.ContactEvent` s, ``"loss"`` at lift-off and
``"contact"`` at touchdown, as for the elastic contacts (``docs/architecture.md``, "Contacts in
the plant").
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from formulations.assembly import Assembly
from sim.contacts import ContactEvent
from sim.numerics import FloatArray

__all__ = ["UnilateralContacts"]


class UnilateralContacts:
    """The unilateral surface rows of an assembly's constraint stack, and which of them are active.

    ``names`` and ``rows`` list the unilateral contacts (``"contact<k>"``) and their rows in
    ``J_c``; :attr:`released` holds the rows currently masked out (a sorted index array).
    """

    def __init__(self, assembly: Assembly | None) -> None:
        blocks = (
            []
            if assembly is None
            else [
                b for b in assembly.constraint_blocks if b.kind == "surface" and assembly.contacts[b.entry].unilateral
            ]
        )
        self.names = [b.name for b in blocks]
        self.rows = np.array([b.rows.start for b in blocks], dtype=np.intp)
        self.active = np.ones(len(blocks), dtype=bool)
        self.released = np.zeros(0, dtype=np.intp)

    @classmethod
    def none(cls) -> UnilateralContacts:
        """No unilateral contact (every surface bilateral)."""
        return cls(None)

    def __bool__(self) -> bool:
        return bool(self.names)

    def __len__(self) -> int:
        return len(self.names)

    def _update(self) -> None:
        self.released = np.sort(self.rows[~self.active])

    def reset(self, residual: FloatArray, normal_velocity: FloatArray, tol: float) -> list[str]:
        """Activate the contacts on their surface (gap within ``tol``, not moving away faster than ``tol``)
        and release the others.

        ``residual`` is the stacked ``Phi(q)`` (a surface row holds its gap) and ``normal_velocity``
        the stacked ``J_c v`` (a surface row holds ``n^T p'``, > 0 moving away).  Returns the names of
        the contacts that penetrate by more than ``tol`` (the caller refuses such a state).
        """
        gaps = residual[self.rows]
        self.active = (gaps <= tol) & (normal_velocity[self.rows] <= tol)
        self._update()
        return [n for n, g in zip(self.names, gaps, strict=True) if g < -tol]

    def mask(self, J: FloatArray | None, drift: FloatArray | None, phi: FloatArray | None) -> None:
        """Zero the released rows of ``J_c``, of the constraint right-hand side and of ``Phi`` (those given)."""
        rows = self.released
        if not rows.size:
            return
        if J is not None:
            J[rows] = 0.0
        if drift is not None:
            drift[rows] = 0.0
        if phi is not None:
            phi[rows] = 0.0

    def lift_off(
        self,
        solve: Callable[[], FloatArray],
        remask: Callable[[], None],
        lam_before: FloatArray,
        t_before: float,
        t: float,
    ) -> list[ContactEvent]:
        """Release the active contacts whose force would pull, one at a time, most negative first.

        ``solve()`` returns the multipliers at ``t`` with the current mask; ``remask()`` applies a
        changed mask to the evaluation ``solve`` uses.  ``lam_before`` are the multipliers at
        ``t_before`` (the previous step's start), for the event times.  The last call of ``solve``
        is always with the final active set (at most one more than the number of contacts).
        """
        events: list[ContactEvent] = []
        while True:
            lam = solve()[self.rows]
            pulling = np.flatnonzero(self.active & (lam < 0.0))
            if not pulling.size:
                return events
            k = int(pulling[np.argmin(lam[pulling])])
            self.active[k] = False
            self._update()
            remask()
            before = float(lam_before[self.rows[k]])
            frac = before / (before - float(lam[k])) if before > 0.0 and t > t_before else 1.0
            events.append(ContactEvent(t_before + frac * (t - t_before), self.names[k], "loss"))

    def touchdown(self, gaps_before: FloatArray, gaps_after: FloatArray, t0: float, t1: float) -> list[ContactEvent]:
        """Activate the released contacts whose gap went from ``> 0`` (at ``t0``) to ``<= 0`` (at ``t1``).

        ``gaps_*`` are the stacked ``Phi`` (only the released rows are read).
        """
        events: list[ContactEvent] = []
        for k in np.flatnonzero(~self.active):
            row = self.rows[k]
            b, a = float(gaps_before[row]), float(gaps_after[row])
            if a > 0.0:
                continue
            frac = min(max(b / (b - a), 0.0), 1.0) if b > 0.0 else 0.0
            self.active[k] = True
            events.append(ContactEvent(t0 + frac * (t1 - t0), self.names[k], "contact"))
        if events:
            self._update()
        return events
