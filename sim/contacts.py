"""Elastic surface contacts (seed Part II eq 18, eqs 19-21): spring-damper normal forces and contact events.

An elastic surface ``k`` pushes its contact point along the unit normal ``n_k``
with ``f_k = max(0, k_e delta + k_d delta')`` while the penetration ``delta``
is positive and with zero force out of contact; the generalized force is
``sum_k J_k^T n_k f_k`` (``J_k`` the point's ``LOCAL_WORLD_ALIGNED`` linear
Jacobian).  A contact made or lost during a step is a :class:`ContactEvent`.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np
import pinocchio as pin

from formulations.assembly import Assembly
from formulations.constraint_kernel import LWA
from formulations.surfaces import Plane, Surface
from sim.numerics import FloatArray, Guard


class ContactEvent(NamedTuple):
    """An elastic contact made or lost during a step.

    ``kind`` is ``"loss"`` when the penetration became <= 0 (contact lost) and
    ``"contact"`` when it became > 0 (contact made or regained).  ``time`` is
    the crossing time, interpolated linearly in the penetration between the
    two ends of the step.
    """

    time: float
    contact: str
    kind: Literal["contact", "loss"]


class ElasticContact(NamedTuple):
    """One elastic contact; ``plane`` is ``(unit normal, offset, k_e, k_d)`` for a Plane (the fast case)."""

    name: str
    frame: int
    surface: Surface
    plane: tuple[FloatArray, float, float, float] | None


class ElasticContacts:
    """The elastic contacts of an assembly, read from one ``pin.Data``.

    Its joint placements, velocities and world joint Jacobians must be current.
    """

    def __init__(self, assembly: Assembly, model: pin.Model, data: pin.Data) -> None:
        self.model, self.data = model, data
        self.nv = int(model.nv)
        self.contacts: list[ElasticContact] = []
        for fid, c in assembly.elastic_contacts:
            s = c.surface
            assert s.stiffness is not None  # elastic by construction
            ep = (s.plane_normal, s.offset, float(s.stiffness), float(s.damping)) if isinstance(s, Plane) else None
            self.contacts.append(ElasticContact(str(model.frames[fid].name), int(fid), s, ep))

    def __len__(self) -> int:
        return len(self.contacts)

    def __bool__(self) -> bool:
        return bool(self.contacts)

    def forces(self, guard: Guard) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(sum J_k^T n_k f_k, f, penetrations)``: the generalized force, the magnitudes [N] and the depths [m]."""
        model, data = self.model, self.data
        fe = np.zeros(self.nv)
        f = np.zeros(len(self.contacts))
        pen = np.zeros(len(self.contacts))
        for k, e in enumerate(self.contacts):
            p = pin.updateFramePlacement(model, data, e.frame).translation
            pdot = pin.getFrameVelocity(model, data, e.frame, LWA).linear
            if e.plane is not None:
                n, offset, ke, kd = e.plane
                delta = offset - n @ p
                fk = max(0.0, ke * delta - kd * (n @ pdot)) if delta > 0.0 else 0.0
            else:
                if guard.checking:
                    guard.check(f"contact point of {e.name}", p)
                fk = e.surface.contact_force(p, pdot)
                delta = e.surface.penetration(p)
                if fk > 0.0:
                    n = e.surface.normal(p)
            f[k], pen[k] = fk, delta
            if fk > 0.0:
                fe += pin.getFrameJacobian(model, data, e.frame, LWA)[:3].T @ (n * fk)
        if guard.checking:
            guard.check("contact force", f)
        return fe, f, pen

    def events(self, t0: float, t1: float, before: FloatArray, after: FloatArray) -> list[ContactEvent]:
        """The contacts made or lost between penetrations ``before`` (at ``t0``) and ``after`` (at ``t1``)."""
        out = []
        for k, e in enumerate(self.contacts):
            b, a = float(before[k]), float(after[k])
            if (b > 0.0) == (a > 0.0):
                continue
            frac = min(max(b / (b - a), 0.0), 1.0)
            out.append(ContactEvent(t0 + frac * (t1 - t0), e.name, "loss" if a <= 0.0 else "contact"))
        return out


__all__ = ["ContactEvent", "ElasticContact", "ElasticContacts"]
