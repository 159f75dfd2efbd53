r"""Joint position and velocity limits as acceleration bounds over a horizon: :class:`JointLimitBounds`.

The QP decides accelerations, so a limit on ``q`` or ``qd`` becomes a bound on ``qdd`` computed
each step from the measured ``(q, v)`` (the idea of TSID's ``TaskJointPosVelAccBounds``; the form
here is our own).  One row per limited joint ``k``, ``lo_k <= qdd_k <= hi_k``, on the ``qdd`` block.

Two horizons: ``h`` (position, default 0.05 s) and ``h_v`` (velocity, default 0.01 s, ``h_v <= h``),
and margins ``m`` (default 1e-3 rad or m) and ``m_v`` (0.01 rad/s or m/s): the position rows aim at
``[q_min + m, q_max - m]``, written ``q_min``, ``q_max`` below, and the velocity rows at ``v_max -
m_v``, written ``v_max``.

Velocity: ``|v + h_v qdd| <= v_max``.  Where it binds, ``v' = (v_max - v) / h_v``: the speed
tends to ``v_max`` without crossing it (sampled with a zero-order hold of period ``dt``: for
``dt <= h_v``).

Position: near a limit the speed towards it is capped by the distance, ``v <= e / h`` with ``e =
q_max - q``, and that cap is tracked like the velocity limit, with time constant ``h_v`` and its
own rate of change ``d/dt (e / h) = -v / h``:

    qdd <= -v / h + (e / h - v) / h_v = (q_max - q - (h + h_v) v) / (h h_v),

and ``qdd >= (q_min - q - (h + h_v) v) / (h h_v)`` for the lower limit.  Derivation of what it
guarantees: with ``s = e / h - v``, the row gives ``s' = -v / h - qdd >= -s / h_v``, so ``s >= 0``
holds for ever once it holds (whatever the command); and then ``e' = -v >= -e / h`` gives ``e(t)
>= e_0 exp(-t / h) > 0``: the joint never reaches its limit.  Where the row binds, ``e'' + (1/h
+ 1/h_v) e' + e / (h h_v) = 0``, two real poles ``-1/h`` and ``-1/h_v``: ``e(t) = A exp(-t/h) + B
exp(-t/h_v)``, an approach without overshoot.  On the cap (``s = 0``) the row asks the
deceleration ``v / h <= v_max / h``: take ``h >= v_max / a_brake`` for a joint that brakes at
``a_brake``.  Far from the limit the row is loose: at rest ``e / (h h_v)``, 2000 rad/s^2 per radian
of distance with the defaults.  Sampled with a zero-order hold of period ``dt <= h_v / 2`` the
same argument gives ``s_{n+1} >= s_n / 4 >= 0`` and ``e_{n+1} >= e_n / 2 > 0``.  With ``h_v = h``
the row is ``(e - 2 h v) / h^2``, a critically damped approach; TSID's ``2 (e - h v) / h^2`` has
damping ``1/sqrt(2)`` and overshoots when it binds in continuous time (TSID takes ``h`` as one
control period and adds a viability bound).

The margins cover what the QP's model does not see: the plant integrates the nonlinear
dynamics within a step (the held torque, not the held acceleration), and an acceleration error
``da`` of the nominal model moves a binding row's rest point ``da h h_v`` past its aim (5e-4 rad
per rad/s^2 with the defaults), and a binding velocity row's by ``da h_v`` (0.01 rad/s per
rad/s^2).  The held torque of a fast arm does that: within a 1 ms step the acceleration drifts by
``dt qddd / 2``, about 0.1 rad/s^2 for a Panda's elbow at full speed.

The two are combined as ``hi = min(position, velocity)``, ``lo = max(...)``.  For ``h_v <= h``
they are consistent, ``lo <= hi``, at every state within both limits.  Beyond a limit they may
not be (past ``q_max`` and faster than ``v_max``): there the position rows win and the joint's
velocity rows are dropped for that step.

Hard or soft: every row is **soft**, all of them sharing one slack ``s`` (each row ``g^T z - s <=
h``), with the cost ``w_l s + w_q s^2 / 2`` of the QP's soft limits (``docs/qp.md``): one extra
variable instead of one per joint, since the QP only needs to know the largest violation.  A hard row could make the QP
infeasible: the deceleration it asks may exceed what the torque box allows (a joint fast
towards its limit, a heavy joint under gravity), the closure constraints couple the joints of
a closed chain, and a state already beyond a limit asks for a return the torques may not give.
The penalty is exact, so the rows hold whenever their multipliers sum to less than ``w_l``:
against soft tasks, torque targets and the posture they hold.  Against *hard* tasks it would give way, so
:class:`~qphybrid.HybridController` treats a hard-realization step that uses a joint-limit slack
as infeasible and solves its soft realization instead: the tasks yield to the limits.

Continuous joints and infinite limits give no position row; a joint with neither a position nor
a velocity limit has no row.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formulations._checks import finite, positive
from formulations.errors import ParameterError, ShapeError
from formulations.jit import kernel
from formulations.limits import JointLimits
from qphybrid.elimination import _bound_flags
from qphybrid.terms.base import Shape, Term

if TYPE_CHECKING:
    from qphybrid.assembler import Writer
    from qphybrid.command import Command
    from qphybrid.context import StepContext
    from qphybrid.qp import HybridQP

Array = NDArray[np.float64]

__all__ = [
    "DEFAULT_HORIZON",
    "DEFAULT_MARGIN",
    "DEFAULT_VELOCITY_HORIZON",
    "DEFAULT_VELOCITY_MARGIN",
    "JointLimitBounds",
]

#: A bound this large stands for no bound [rad/s^2 or m/s^2].
OPEN = 1e20
#: The default position horizon ``h`` [s]: near a limit the speed towards it is at most distance / ``h``.
DEFAULT_HORIZON = 0.05
#: The default velocity horizon ``h_v`` [s]: at least the control period, at most ``h``.
DEFAULT_VELOCITY_HORIZON = 0.01
#: The default margin [rad or m] inside the position limits that the rows aim at.
DEFAULT_MARGIN = 1e-3
#: The default margin [rad/s or m/s] below the velocity limits.
DEFAULT_VELOCITY_MARGIN = 1e-2


def _horizon(value: ArrayLike, n: int, name: str) -> Array:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, finite(float(arr), name))
    elif arr.shape != (n,):
        raise ShapeError(f"{name} must be a scalar or have {n} entries (one per joint), got shape {arr.shape}")
    if not np.all(np.isfinite(arr) & (arr > 0)):
        raise ParameterError(f"{name} must be finite and > 0 [s], got {arr.tolist()}")
    return arr


@kernel
def _bounds(
    C: Array, q: Array, v: Array, qx: NDArray[np.intp], vx: NDArray[np.intp], is_open: bool, out: Array, tol: float
) -> None:
    """The rows' bounds ``(lo, hi)`` at ``(q, v)`` and, for ``tol >= 0``, the thresholds of ``active()``.

    Compiled, one pass per joint ``k``.  ``C = [C0 (4 rows); Cv (4 rows); Cx]``: the bounds
    ``[position hi; position lo; velocity hi; velocity lo]`` are ``C0 + Cv v_k`` plus ``Cx q_k`` on
    the position rows (module docstring); ``hi = min`` of the two upper ones, ``lo = max`` of the
    lower ones, the position ones alone where ``lo > hi``; ``is_open``: clipped to ``+-OPEN``.
    ``out = [lo; hi; lo_t; hi_t]`` with the thresholds ``lo_t = lo + tol (1 + |lo|)`` and ``hi_t =
    hi - tol (1 + |hi|)`` (rows 2, 3 untouched when ``tol < 0``).
    """
    for k in range(out.shape[1]):
        vk = v[vx[k]]
        xq = C[8, k] * q[qx[k]]
        p_hi = C[4, k] * vk + C[0, k] + xq
        p_lo = C[5, k] * vk + C[1, k] + xq
        v_hi = C[6, k] * vk + C[2, k]
        v_lo = C[7, k] * vk + C[3, k]
        hi = min(p_hi, v_hi)
        lo = max(p_lo, v_lo)
        if lo > hi:  # beyond a limit: the position rows win
            hi, lo = p_hi, p_lo
        if is_open:
            hi = min(max(hi, -OPEN), OPEN)
            lo = min(max(lo, -OPEN), OPEN)
        out[0, k] = lo
        out[1, k] = hi
        if tol >= 0.0:
            out[2, k] = abs(lo) * tol + (lo + tol)
            out[3, k] = abs(hi) * (-tol) + (hi - tol)


@kernel
def _bounds_sides(
    C: Array,
    q: Array,
    v: Array,
    qx: NDArray[np.intp],
    vx: NDArray[np.intp],
    is_open: bool,
    out: Array,
    tol: float,
    h: Array,
) -> None:
    """:func:`_bounds`, then the sides of the soft two-sided rows: ``h = [hi; -lo]`` (compiled).

    The layout of :meth:`qphybrid.assembler.Writer.ineq_sides` for a soft limit (``h`` has twice
    as many entries as ``out`` has columns).
    """
    _bounds(C, q, v, qx, vx, is_open, out, tol)
    n = out.shape[1]
    for k in range(n):
        h[k] = out[1, k]
        h[n + k] = -out[0, k]


@kernel
def _active(a: Array, vx: NDArray[np.intp], lo_t: Array, hi_t: Array) -> NDArray[np.int8]:
    """``+1`` where ``a[vx_k] >= hi_t_k``, ``-1`` where ``a[vx_k] <= lo_t_k`` (both: 0), else 0 (compiled)."""
    out = np.empty(vx.shape[0], dtype=np.int8)
    _bound_flags(a, vx, lo_t, hi_t, out)
    return out


def _as_slice(index: NDArray[np.intp]) -> slice | NDArray[np.intp]:
    """``index`` as a slice when it is a run ``k0, k0 + 1, ...``, else itself."""
    if index.size and np.array_equal(index, np.arange(index[0], index[0] + index.size)):
        return slice(int(index[0]), int(index[0]) + index.size)
    return index


class JointLimitBounds(Term):
    """Position and velocity limits as soft acceleration bounds on the arm joints (module docstring).

    Args:
        limits: the joints and their limits, e.g. :meth:`formulations.assembly.Assembly.joint_limits`.
        horizon: the position horizon ``h`` [s], a scalar or one per joint.
        velocity_horizon: ``h_v`` [s], at most ``h`` (the rows are then consistent at every
            state within the limits) and at least twice the control period.
        margin: how far inside the position limits the rows aim (>= 0, less than half a range).
        velocity_margin: how far below the velocity limits the rows aim (>= 0, less than the limit).

    After each :meth:`fill`, :attr:`lo` and :attr:`hi` hold the step's bounds of the joints in
    :attr:`names`; a term belongs to one QP (give each :class:`~qphybrid.HybridQP` its own).
    """

    name = "joint_limits"

    def __init__(
        self,
        limits: JointLimits,
        *,
        horizon: ArrayLike = DEFAULT_HORIZON,
        velocity_horizon: ArrayLike = DEFAULT_VELOCITY_HORIZON,
        margin: float = DEFAULT_MARGIN,
        velocity_margin: float = DEFAULT_VELOCITY_MARGIN,
    ) -> None:
        if not isinstance(limits, JointLimits):
            raise ParameterError(
                f"JointLimitBounds needs a formulations.limits.JointLimits, got {type(limits).__name__}"
            )
        n_all = len(limits)
        h = _horizon(horizon, n_all, "joint limit horizon")
        hv = _horizon(velocity_horizon, n_all, "joint limit velocity_horizon")
        if np.any(hv > h):
            bad = [limits.names[k] for k in np.flatnonzero(hv > h)]
            raise ParameterError(
                f"joint limit velocity_horizon must be <= horizon (consistent rows inside the limits); at {bad}"
            )
        has_q = limits.q_index >= 0
        bounded = (has_q & (np.isfinite(limits.lower) | np.isfinite(limits.upper))) | np.isfinite(limits.velocity)
        keep = np.flatnonzero(bounded)
        #: the limited joints (those with a row), their indices in ``v`` and ``q`` (-1: no position)
        self.names = tuple(limits.names[k] for k in keep)
        self.v_index = limits.v_index[keep]
        self.q_index = np.where(has_q[keep], limits.q_index[keep], -1)
        m = positive(margin, "joint limit margin", strict=False)
        lower, upper = limits.lower[keep], limits.upper[keep]
        narrow = has_q[keep] & (upper - lower <= 2.0 * m)
        if narrow.any():
            bad = [limits.names[k] for k, n in zip(keep, narrow, strict=True) if n]
            raise ParameterError(f"joint limit margin {m} leaves no range at {bad}")
        #: the bounds the position rows aim at (the limits moved inwards by ``margin``)
        self.lower = np.where(has_q[keep], lower + m, -np.inf)
        self.upper = np.where(has_q[keep], upper - m, np.inf)
        self.margin = m
        m_v = positive(velocity_margin, "joint limit velocity_margin", strict=False)
        slow = limits.velocity[keep] <= m_v
        if slow.any():
            bad = [limits.names[k] for k, n in zip(keep, slow, strict=True) if n]
            raise ParameterError(f"joint limit velocity_margin {m_v} is not below the velocity limit at {bad}")
        #: the speeds the velocity rows aim at (the limits less ``velocity_margin``)
        self.velocity = limits.velocity[keep] - m_v
        self.horizon, self.velocity_horizon = h[keep], hv[keep]
        # the four bounds [position hi; position lo; velocity hi; velocity lo] are C0 + Cx x + Cv v
        hh, hs, hv_k = self.horizon * self.velocity_horizon, self.horizon + self.velocity_horizon, hv[keep]
        self._C0 = np.array([self.upper / hh, self.lower / hh, self.velocity / hv_k, -self.velocity / hv_k])
        self._Cx = np.where(has_q[keep], -1.0 / hh, 0.0)  # joints with no position: no position term
        self._Cv = np.array([-hs / hh, -hs / hh, -1.0 / hv_k, -1.0 / hv_k])
        self._qx = np.where(has_q[keep], limits.q_index[keep], 0)
        # the usual layout: the limited joints are v[k0:k0+n] (a slice, no gather)
        self._vs: slice | NDArray[np.intp] = _as_slice(self.v_index)
        C0 = self._C0
        #: some side of some row has no bound (a one-sided position limit and no velocity limit)
        self._open = bool(np.any(np.isinf(C0[0]) & np.isinf(C0[2])) or np.any(np.isinf(C0[1]) & np.isinf(C0[3])))
        # the kernel's coefficients [C0; Cv; Cx] and its output [lo; hi; lo_t; hi_t] (lo, hi: views)
        self._C = np.ascontiguousarray(np.vstack([C0, self._Cv, self._Cx]))
        self._vx = np.ascontiguousarray(self.v_index, dtype=np.intp)
        self._qxi = np.ascontiguousarray(self._qx, dtype=np.intp)
        # the sizes q and v need for the kernel's gathers (it does not check its bounds)
        self._nq_need = int(self._qxi.max()) + 1 if keep.size else 0
        self._nv_need = int(self._vx.max()) + 1 if keep.size else 0
        self._out = np.empty((4, keep.size))
        self._h_shape = (2 * keep.size,)  # the sides of the soft rows, [hi; -lo]
        self._out[0], self._out[1] = -np.inf, np.inf
        self._out[2], self._out[3] = -np.inf, np.inf
        self._tol = 0.0
        self.lo, self.hi = self._out[0], self._out[1]
        self._lo_t, self._hi_t = self._out[2], self._out[3]
        self.L: Array = np.zeros((0, 0))

    @property
    def size(self) -> int:
        """The number of limited joints (rows)."""
        return len(self.names)

    def shape(self, qp: HybridQP, command: Command) -> Shape:
        if self.L.shape != (self.size, qp.nv):
            if self.size and int(self.v_index.max()) >= qp.nv:
                raise ShapeError(f"joint limits index v up to {int(self.v_index.max())}, the QP has nv={qp.nv}")
            self.L = np.zeros((self.size, qp.nv))
            self.L[np.arange(self.size), self.v_index] = 1.0
        self._tol = qp.active_tol
        return Shape(ineq=2 * self.size, soft=1, shared=True) if self.size else Shape()

    def prepare(self, w: Writer) -> None:
        """The rows' coefficients, written once: ``qdd`` of arm joints maps onto ``z`` without a shift."""
        w.ineq_qdd(self.L, -np.inf, np.inf)

    def bounds(self, q: Array, v: Array) -> tuple[Array, Array]:
        """``(lo, hi)`` of the limited joints at the full state ``(q, v)`` (the rows of the module docstring).

        The tighter of the position and velocity bounds on each side; the position bounds alone
        where the two disagree (only beyond a limit).  Kept in :attr:`lo`, :attr:`hi` (overwritten
        by the next call).
        """
        # open sides get finite stand-ins (never active), for the thresholds of fill()
        q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
        if q.ndim != 1 or v.ndim != 1 or q.shape[0] < self._nq_need or v.shape[0] < self._nv_need:
            raise ShapeError(
                f"joint limits need q of at least {self._nq_need} and v of at least {self._nv_need} entries, "
                f"got shapes {q.shape}, {v.shape}"
            )
        _bounds(self._C, q, v, self._qxi, self._vx, self._open, self._out, -1.0)
        return self.lo, self.hi

    def fill(self, w: Writer, ctx: StepContext, command: Command) -> None:
        # the bounds and the thresholds of active(), at a bound to within tol (1 + |bound|), in one pass
        h = w.h
        if w.soft and h.shape == self._h_shape:  # the rows' sides too (Writer.ineq_sides)
            _bounds_sides(self._C, ctx.q, ctx.v, self._qxi, self._vx, self._open, self._out, self._tol, h)
            return
        _bounds(self._C, ctx.q, ctx.v, self._qxi, self._vx, self._open, self._out, self._tol)
        w.ineq_sides(self.lo, self.hi)

    def active(self, qdd: Array, tol: float | None = None) -> NDArray[np.int8]:
        """Per limited joint: ``+1`` where ``qdd`` is at (or past) its upper bound, ``-1`` at its lower, else 0.

        Within ``tol (1 + |bound|)`` of the bound (default: the QP's ``active_tol``).
        """
        if tol is None:
            if isinstance(qdd, np.ndarray) and qdd.ndim == 1 and qdd.shape[0] >= self._nv_need:
                return _active(qdd, self._vx, self._lo_t, self._hi_t)
            a = qdd[self._vs]  # anything else as NumPy takes it (or its indexing error)
            return np.subtract(a >= self._hi_t, a <= self._lo_t, dtype=np.int8)
        a = qdd[self._vs]
        up = a >= self.hi - tol * (1.0 + np.abs(self.hi))
        return np.subtract(up, a <= self.lo + tol * (1.0 + np.abs(self.lo)), dtype=np.int8)
