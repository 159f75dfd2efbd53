"""The plant's joint-limit watch: crossings of position and velocity limits, as events and a summary.

The plant enforces no joint limit (a real arm's limits are the controller's
job, or a hard stop's); it reports every crossing, like its contact events.
The limits are the model's (:meth:`formulations.assembly.Assembly.joint_limits`,
every arm joint, actuated or not).  A :class:`JointLimitEvent` is a joint
going beyond a limit during a step (or being beyond it at ``reset``); the
:class:`LimitReport` keeps, per joint and kind, the first crossing, the worst
excess and the steps spent beyond (``docs/robots.md``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np

from formulations.limits import JointLimits
from sim.numerics import FloatArray, as_slice

Kind = Literal["position", "velocity"]


class JointLimitEvent(NamedTuple):
    """A joint crossing a limit: ``value`` at the end of the step against ``limit`` (the bound, signed).

    ``time`` is the crossing time, interpolated linearly between the two ends
    of the step (the reset time for a state that starts beyond a limit).
    """

    time: float
    joint: str
    kind: Kind
    value: float
    limit: float


@dataclass
class LimitRecord:
    """One joint's record for one kind of limit."""

    joint: str
    kind: Kind
    limit: float
    first_time: float
    worst_value: float
    worst_time: float
    steps: int = 0

    @property
    def excess(self) -> float:
        """How far past the limit the joint went at worst (rad, m, rad/s or m/s; > 0)."""
        return abs(self.worst_value - self.limit)


@dataclass
class LimitReport:
    """Every joint that crossed a limit during a run, keyed ``(joint, kind)``."""

    records: dict[tuple[str, Kind], LimitRecord] = field(default_factory=dict)
    steps: int = 0

    @property
    def ok(self) -> bool:
        """No joint crossed a limit."""
        return not self.records

    def summary(self) -> str:
        """One line per joint and kind that crossed a limit (or one line saying none did)."""
        if self.ok:
            return f"joint limits: no position or velocity limit crossed in {self.steps} steps"
        lines = [f"joint limits crossed ({len(self.records)} joint/kind pairs, {self.steps} steps):"]
        for r in sorted(self.records.values(), key=lambda r: r.first_time):
            unit = "" if r.kind == "position" else "/s"
            side = "upper" if r.worst_value > r.limit else "lower"
            lines.append(
                f"  {r.joint} {r.kind}: first at t={r.first_time:.4g} s, worst {r.worst_value:.4g}{unit} at "
                f"t={r.worst_time:.4g} s, {r.excess:.3g}{unit} past its {side} limit {r.limit:.4g}{unit}, "
                f"{r.steps} steps beyond"
            )
        return "\n".join(lines)


_MAX = np.maximum.reduce


class JointLimitMonitor:
    """Watches ``q`` and ``v`` against :class:`JointLimits` after every step (a few vector comparisons)."""

    def __init__(self, limits: JointLimits) -> None:
        pos = (limits.q_index >= 0) & (np.isfinite(limits.lower) | np.isfinite(limits.upper))
        self._pos_names = [n for n, p in zip(limits.names, pos, strict=True) if p]
        self._qi = limits.q_index[pos]
        self._lo, self._hi = limits.lower[pos], limits.upper[pos]
        vel = np.isfinite(limits.velocity)
        self._vel_names = [n for n, p in zip(limits.names, vel, strict=True) if p]
        self._vi = limits.v_index[vel]
        self._vmax = limits.velocity[vel]
        self._pos_out = np.zeros(self._qi.size, dtype=bool)
        self._vel_out = np.zeros(self._vi.size, dtype=bool)
        self._any_out = False
        self._q_at, self._v_at = as_slice(self._qi), as_slice(self._vi)  # views on the fast path
        # inside [lo, hi] iff |x - mid| <= half: one test per step where every limit is two-sided
        self._two_sided = bool(np.all(np.isfinite(self._lo) & np.isfinite(self._hi)))
        self._mid, self._half = 0.5 * (self._lo + self._hi), 0.5 * (self._hi - self._lo)
        self.report = LimitReport()

    def reset(self, t: float, q: FloatArray, v: FloatArray) -> list[JointLimitEvent]:
        """Start a new record at ``(t, q, v)``; a joint already beyond a limit is an event at ``t``."""
        self._pos_out[:] = False
        self._vel_out[:] = False
        self._any_out = False
        self.report = LimitReport()
        return self._update(t, t, q, v, q, v, count=False)

    def update(
        self, t0: float, t1: float, q0: FloatArray, v0: FloatArray, q1: FloatArray, v1: FloatArray
    ) -> list[JointLimitEvent]:
        """The crossings of the step from ``(t0, q0, v0)`` to ``(t1, q1, v1)``."""
        self.report.steps += 1
        if not self._any_out:  # the fast path: nothing beyond a limit, before or after (no Python wrappers)
            x = q1[self._q_at]
            if not self._qi.size:
                past = False
            elif self._two_sided:
                past = _MAX(np.abs(x - self._mid) - self._half) > 0.0  # the exact test follows if so
            else:
                past = _MAX(np.maximum(x - self._hi, self._lo - x)) > 0.0
            if not past and not (self._vi.size and _MAX(np.abs(v1[self._v_at]) - self._vmax) > 0.0):
                return []
        return self._update(t0, t1, q0, v0, q1, v1, count=True)

    def _update(
        self, t0: float, t1: float, q0: FloatArray, v0: FloatArray, q1: FloatArray, v1: FloatArray, *, count: bool
    ) -> list[JointLimitEvent]:
        events: list[JointLimitEvent] = []
        x0, x1 = q0[self._qi], q1[self._qi]
        out = (x1 > self._hi) | (x1 < self._lo)
        for k in np.flatnonzero(out):
            bound = float(self._hi[k] if x1[k] > self._hi[k] else self._lo[k])
            new = not self._pos_out[k]
            self._note(
                events, self._pos_names[k], "position", (t0, t1), (float(x0[k]), float(x1[k])), bound, new, count
            )
        self._pos_out = out
        w0, w1 = v0[self._vi], v1[self._vi]
        out_v = np.abs(w1) > self._vmax
        for k in np.flatnonzero(out_v):
            bound = float(np.copysign(self._vmax[k], w1[k]))
            new = not self._vel_out[k]
            self._note(
                events, self._vel_names[k], "velocity", (t0, t1), (float(w0[k]), float(w1[k])), bound, new, count
            )
        self._vel_out = out_v
        self._any_out = bool(out.any() or out_v.any())
        return events

    def _note(
        self,
        events: list[JointLimitEvent],
        joint: str,
        kind: Kind,
        times: tuple[float, float],
        values: tuple[float, float],
        bound: float,
        new: bool,
        count: bool,
    ) -> None:
        """Record ``joint`` beyond ``bound`` at the end of the step; an event if it was inside before."""
        (t0, t1), (before, after) = times, values
        rec = self.report.records.get((joint, kind))
        if new:
            gap0, gap1 = bound - before, bound - after
            frac = min(max(gap0 / (gap0 - gap1), 0.0), 1.0) if gap0 != gap1 else 1.0
            t_cross = t0 + frac * (t1 - t0)
            events.append(JointLimitEvent(t_cross, joint, kind, after, bound))
            if rec is None:
                rec = LimitRecord(joint, kind, bound, t_cross, after, t1)
                self.report.records[(joint, kind)] = rec
        if rec is None:
            return
        if abs(after - bound) > rec.excess:
            rec.worst_value, rec.worst_time, rec.limit = after, t1, bound
        if count:
            rec.steps += 1


__all__ = ["JointLimitEvent", "JointLimitMonitor", "LimitRecord", "LimitReport"]
