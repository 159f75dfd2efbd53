"""What a law asks of the per-step QP, the QP's options, and what it returns.

:class:`Command` (the step's demand: motion tasks, surface forces, internal
wrench, torque target), the options of :class:`~qphybrid.qp.HybridQP`
(:class:`Weights`, :class:`SoftConstraints` with :class:`FrictionPyramid` and
:class:`InternalForceBounds`) and its answer, :class:`Solution`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from itertools import compress

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formulations.errors import NonFiniteError, ParameterError, ShapeError
from formulations.grasp import grasp_matrix, internal_force
from qphybrid._checks import _vec, _weight
from qphybrid.problem import QPResult
from qphybrid.tasks import AccelerationTask

Array = NDArray[np.float64]
IntArray = NDArray[np.intp]

# --------------------------------------------------------------------------- the command


@dataclass(frozen=True, eq=False)
class Command:
    """What a law asks of the QP at one step (``docs/qp.md``); every field is optional.

    Args:
        tasks: motion tasks (:class:`ObjectAccelerationTask`,
            :class:`FrameAccelerationTask`, :class:`JointAccelerationTask`, or
            any :class:`AccelerationTask`), each with its weight or ``hard``.
        lam: desired surface normal forces ``lam*`` (one per rigid surface
            contact, in constraint order; newtons, positive pressing).
        lam_weight: scalar or per-contact weight of ``|lam - lam*|^2``.
        lam_hard: enforce ``lam = lam*`` as an equality.
        f_int: desired internal wrench ``f*``, the stacked grasp wrenches' part in
            the null space of ``Q_s`` (e.g. ``S f_cl`` of seed Part III eq 28);
            only its null-space part ``P_W f*`` is used (:func:`internal_projector`).
        f_int_weight: weight of ``|P_W F - f*|^2`` (the load-sharing term is then
            centred on ``f*`` as well, so both agree on ``Q^+ F_o + f*``).
        tau: torque target ``tau*`` (actuated joints), for laws given at torque level.
        tau_weight: scalar or per-joint weight of ``|tau - tau*|^2``.
    """

    tasks: tuple[AccelerationTask, ...] = ()
    lam: Array | None = None
    lam_weight: float | Array = 1.0
    lam_hard: bool = False
    f_int: Array | None = None
    f_int_weight: float = 1.0
    tau: Array | None = None
    tau_weight: float | Array = 1.0

    def __post_init__(self) -> None:
        tasks = (self.tasks,) if isinstance(self.tasks, AccelerationTask) else tuple(self.tasks)
        for t in tasks:
            if not isinstance(t, AccelerationTask):
                raise ParameterError(f"Command tasks must be AccelerationTask instances, got {type(t).__name__}")
        lam, f_int, tau = self.lam, self.f_int, self.tau
        lam = None if lam is None else _vec(lam, "Command lam")
        f_int = None if f_int is None else _vec(f_int, "Command f_int")
        tau = None if tau is None else _vec(tau, "Command tau")
        lam_weight = _weight(self.lam_weight, "Command lam_weight")
        tau_weight = _weight(self.tau_weight, "Command tau_weight")
        fw = _weight(self.f_int_weight, "Command f_int_weight")
        if isinstance(fw, np.ndarray):
            raise ParameterError("Command f_int_weight must be a scalar")
        lam_hard = bool(self.lam_hard)
        if lam_hard and lam is None:
            raise ParameterError("Command lam_hard=True needs lam")
        if isinstance(lam_weight, np.ndarray) and (lam is None or lam_weight.shape != lam.shape):
            raise ShapeError("Command lam_weight must be a scalar or match lam's shape")
        if isinstance(tau_weight, np.ndarray) and (tau is None or tau_weight.shape != tau.shape):
            raise ShapeError("Command tau_weight must be a scalar or match tau's shape")
        # the checked values, at once (a frozen dataclass: not through its __setattr__)
        self.__dict__.update(
            tasks=tasks,
            lam=lam,
            f_int=f_int,
            tau=tau,
            lam_weight=lam_weight,
            tau_weight=tau_weight,
            f_int_weight=fw,
            lam_hard=lam_hard,
        )


# --------------------------------------------------------------------------- options


@dataclass(frozen=True)
class Weights:
    """Scalar weights of the QP's fixed terms.

    Args:
        load_sharing: weight of the load-sharing term (overrides the
            :class:`~qphybrid.load_sharing.LoadSharing`'s own when given).
        regularization: ``eps`` of the null-space regularization of ``qdd`` (and
            of free surface multipliers); it only acts on directions nothing
            else fixes, so its size does not bias the solution.
        augmented: ``rho`` of the augmented-Lagrangian term over the hard
            equalities (no effect on the solution, only on conditioning).
        slack: quadratic weight ``w_q`` of the soft-inequality slacks.
        slack_linear: linear weight ``w_l`` of the slacks (an exact penalty: a
            soft row holds exactly whenever its multiplier would be below ``w_l``).
    """

    load_sharing: float | None = None
    regularization: float = 1e-4
    augmented: float = 1.0
    slack: float = 1e2
    slack_linear: float = 1e3

    def __post_init__(self) -> None:
        for name in ("regularization", "augmented", "slack", "slack_linear"):
            val = float(getattr(self, name))
            if not np.isfinite(val) or val < 0 or (name == "slack" and val == 0):
                raise ParameterError(f"Weights.{name} must be a finite number >= 0 (slack > 0), got {val!r}")
            object.__setattr__(self, name, val)
        if self.load_sharing is not None:
            val = float(self.load_sharing)
            if not np.isfinite(val) or val <= 0:
                raise ParameterError(f"Weights.load_sharing must be > 0, got {val!r}")
            object.__setattr__(self, "load_sharing", val)


@dataclass(frozen=True)
class FrictionPyramid:
    """A friction pyramid on every point grasp: ``|f . t_k| <= mu f . n`` and ``f . n >= 0``.

    ``f`` is the force the arm applies to the object and ``n`` the inward
    normal: minus the grasp frame's z axis (minus its x axis in planar scenes),
    i.e. the grasp frame's z axis is the object's outward surface normal at the
    grasp, as in :func:`sim.scenes.two_arms_box`.  ``t_1, t_2`` are the frame's x
    and y axes.  The pyramid's edges lie on the friction cone (an outer
    approximation of it).
    """

    mu: float = 0.5

    def __post_init__(self) -> None:
        mu = float(self.mu)
        if not np.isfinite(mu) or mu < 0:
            raise ParameterError(f"friction coefficient mu must be >= 0, got {self.mu!r}")
        object.__setattr__(self, "mu", mu)


@dataclass(frozen=True, eq=False)
class InternalForceBounds:
    """Bounds ``lower <= P_W F <= upper`` on the internal wrench (stacked grasp rows, world frame).

    Entries may be ``-inf``/``+inf``; only finite ones become (soft) rows.
    ``P_W`` is the load-sharing metric's internal projector (Moore-Penrose for ``"torque"``).
    """

    lower: Array
    upper: Array

    def __post_init__(self) -> None:
        lo = np.asarray(self.lower, dtype=float)
        hi = np.asarray(self.upper, dtype=float)
        if lo.ndim != 1 or lo.shape != hi.shape:
            raise ShapeError(f"InternalForceBounds lower/upper must be 1-D of equal shape, got {lo.shape}, {hi.shape}")
        if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo == np.inf) or np.any(hi == -np.inf):
            raise NonFiniteError("InternalForceBounds contain NaN, lower=+inf or upper=-inf")
        if np.any(lo > hi):
            raise ParameterError(f"InternalForceBounds lower > upper at {np.flatnonzero(lo > hi).tolist()}")
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)


@dataclass(frozen=True)
class SoftConstraints:
    """Which optional inequalities the QP adds, each with its own slack.

    Args:
        unilateral: surface normal forces ``lam_k >= 0`` (on by default).
        friction: a :class:`FrictionPyramid` on point grasps, or None.
        internal_force: :class:`InternalForceBounds`, or None.
        torque_limits: soften the torque box too (off: the box is hard by
            default; :func:`qphybrid.distribute_load` uses it to report how far an
            infeasible demand exceeds the limits).
    """

    unilateral: bool = True
    friction: FrictionPyramid | None = None
    internal_force: InternalForceBounds | None = None
    torque_limits: bool = False


# --------------------------------------------------------------------------- the solution


@dataclass(frozen=True, eq=False)
class Solution:
    """What :meth:`HybridQP.solve` returns.

    Attributes:
        tau: actuated torques (arm order), the controller's output.
        qdd: joint accelerations of the whole assembly (nominal model).
        lam: constraint forces (grasp wrenches, then surface normal forces).
        grasp_wrenches: ``{arm: wrench the arm applies to the object about its grasp point, world frame}``.
        surface_forces: normal force of each rigid surface contact.
        slacks: ``{"unilateral"|"friction"|"internal_force"|"torque_limits"|"joint_limits": slack values}`` (>= 0).
        limit_active: per actuated joint, ``+1`` at its upper torque limit, ``-1`` at its lower, else 0.
        joint_names: the actuated joints' names (for :attr:`active_limits`).
        joint_limit_active: per joint with a position or velocity limit (``joint_limit_names``),
            ``+1`` where ``qdd`` is at its upper joint-limit bound, ``-1`` at its lower, else 0
            (:class:`~qphybrid.terms.JointLimitBounds`).
        grasp_offsets: ``r_i = p_i - p_c`` (world), one row per grasp (planar: ``(x, y)``).
        grasp_kinds: ``"weld"``/``"point"`` per grasp.
        solve_time: the backend's time (seconds); ``step_time``: the whole ``solve`` call.
        solver, status, iterations, objective: from the backend.
        result: the raw :class:`~qphybrid.solvers.QPResult` (its ``x`` is in the QP's variables).

    :attr:`active_limits`, :attr:`active_joint_limits` and :attr:`max_slack` are computed once, on
    first use (:meth:`HybridQP.solve` knows them already in the usual case).
    """

    tau: Array
    qdd: Array
    lam: Array
    grasp_wrenches: dict[str, Array]
    surface_forces: Array
    slacks: dict[str, Array]
    limit_active: NDArray[np.int8]
    joint_names: tuple[str, ...]
    joint_limit_active: NDArray[np.int8]
    joint_limit_names: tuple[str, ...]
    grasp_offsets: Array
    grasp_kinds: tuple[str, ...]
    solve_time: float
    step_time: float
    solver: str
    status: str
    iterations: int | None
    objective: float
    result: QPResult = field(repr=False)

    @cached_property
    def active_limits(self) -> tuple[str, ...]:
        """Names of the joints whose torque is at a limit."""
        flags = self.limit_active.tolist()  # Python ints: cheaper to test than NumPy scalars
        if not any(flags):
            return ()
        return _named(self.joint_names, flags)

    @cached_property
    def active_joint_limits(self) -> tuple[str, ...]:
        """Names of the joints whose acceleration is at a joint-limit bound (position or velocity)."""
        names, flags = self.joint_limit_names, self.joint_limit_active.tolist()
        if len(flags) == len(names) and not any(flags):  # the usual case
            return ()
        return _named(names, flags)

    @cached_property
    def max_slack(self) -> float:
        """The largest slack (0 when every soft inequality holds)."""
        best = 0.0
        first = True
        for s in self.slacks.values():
            if not s.size:
                continue
            vals = s.tolist()  # Python floats: cheaper than a NumPy reduction on a few entries
            # a nan or an inf (or an overflowing sum): NumPy's max, which propagates nan
            m = max(vals) if math.isfinite(sum(vals)) else float(s.max())
            best = m if first else max(best, m)
            first = False
        return best

    @property
    def F_s(self) -> Array:
        """The stacked grasp wrenches (the grasp rows of ``lam``)."""
        return np.concatenate([w for w in self.grasp_wrenches.values()]) if self.grasp_wrenches else np.zeros(0)

    def grasp_matrix(self) -> Array:
        """``Q_s`` at the solved state (:func:`formulations.grasp.grasp_matrix`)."""
        return grasp_matrix(self.grasp_offsets, self.grasp_kinds)

    def internal_force(self, metric: str = "pinv", M: ArrayLike | None = None, W: ArrayLike | None = None) -> Array:
        """The internal part of the grasp wrenches in ``metric`` (:func:`formulations.grasp.internal_force`)."""
        return internal_force(self.F_s, self.grasp_matrix(), metric, M=M, W=W)


def _named(names: tuple[str, ...], flags: list[int]) -> tuple[str, ...]:
    """The names whose flag is non-zero (one flag per name, else ``ValueError``)."""
    if len(names) != len(flags):
        raise ValueError(f"{len(flags)} limit flags for {len(names)} joint names")
    return tuple(compress(names, flags))
