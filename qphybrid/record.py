"""The controller's record: one :class:`StepRecord` per step, kept in a :class:`History`."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any, NamedTuple, overload

import numpy as np
from numpy.typing import NDArray

Vector = NDArray[np.float64]

__all__ = ["History", "StepRecord"]


class StepRecord(NamedTuple):
    """One controller step: what the law asked, what the QP did.

    Attributes:
        t: the sample time.
        tau: the torques applied (the QP's).
        mode: ``"torque"`` (torque target), ``"hard"`` (accelerations and forces as equalities)
            or ``"soft"`` (the :class:`Fallback` least squares, because the hard one was infeasible).
        tau_target: the law's torque (``tau*`` of a torque-level law, the closed form of a
            computed-torque law when it has one; ``None`` for acceleration-level laws).
        xdd_t_star: the commanded tangent acceleration (acceleration realization).
        lam_star: the commanded surface normal force(s) (acceleration realization).
        f_int_star: the commanded internal wrench ``S f_cl*`` (stacked, constraint order).
        error: the tracking error (``e`` Part I, ``e_t`` Parts II/III).
        sliding: the sliding variable (``e_s``, ``x_ws``, ``x_cs``), if the law has one.
        estimate: the adaptive estimate (``[a_hat; b_hat]`` law 4, ``Theta_hat``), if any.
        force_error: the force error as the law defines it (Parts II/III), if any.
        qdd, lam, grasp_wrenches, surface_forces: the QP's solution (nominal model).
        limit_active: per actuated joint, +1 / -1 at the upper / lower torque limit, else 0.
        active_limits: the names of the joints at a torque limit.
        joint_limit_active: per joint with a position or velocity limit, +1 / -1 where the QP's
            acceleration is at its upper / lower joint-limit bound (:class:`~qphybrid.qp.Solution`).
        active_joint_limits: the names of those joints.
        slacks: the soft inequalities' slacks (:class:`~qphybrid.qp.Solution`); ``max_slack`` the largest.
        solve_time, step_time: the backend's time and the whole QP call [s].
        status: the backend's status.
        signals: the law's own record (``LawSignals``, ``HybridSignals``, ``CooperativeSignals``
            or :class:`~qphybrid.laws.AccelerationSignals`).
    """

    t: float
    tau: Vector
    mode: str
    tau_target: Vector | None
    xdd_t_star: Vector | None
    lam_star: Vector | None
    f_int_star: Vector | None
    error: Vector
    sliding: Vector | None
    estimate: Vector | None
    force_error: Vector | None
    qdd: Vector
    lam: Vector
    grasp_wrenches: dict[str, Vector]
    surface_forces: Vector
    limit_active: NDArray[np.int8]
    active_limits: tuple[str, ...]
    joint_limit_active: NDArray[np.int8]
    active_joint_limits: tuple[str, ...]
    slacks: dict[str, Vector]
    max_slack: float
    solve_time: float
    step_time: float
    status: str
    signals: Any


def _stackable(values: list[Any]) -> NDArray[Any] | None:
    """Stack per-step values into one array (``None`` entries become NaN); ``None`` if nothing to stack."""
    present = [x for x in values if x is not None]
    if not present:
        return None
    if isinstance(present[0], str):
        return np.array([x if x is not None else "" for x in values])
    first = np.asarray(present[0])
    if any(np.shape(x) != first.shape for x in present):
        return None
    if len(present) == len(values):  # keep the dtype (e.g. int8 limit flags)
        return np.array([np.asarray(x) for x in values])
    nan = np.full(first.shape, np.nan)
    return np.array([nan if x is None else np.asarray(x, dtype=float) for x in values])


class History(Sequence[StepRecord]):
    """The controller's per-step records, in order; :meth:`arrays` turns them into arrays.

    A read-only sequence of :class:`StepRecord` (``len``, indexing, iteration);
    :meth:`arrays` gives ``{name: array}`` with the steps along axis 0.
    """

    def __init__(self) -> None:
        self._records: list[StepRecord] = []

    def append(self, record: StepRecord) -> None:
        """Add one step's record."""
        self._records.append(record)

    def clear(self) -> None:
        """Forget every record."""
        self._records.clear()

    def __len__(self) -> int:
        return len(self._records)

    @overload
    def __getitem__(self, index: int) -> StepRecord: ...
    @overload
    def __getitem__(self, index: slice) -> list[StepRecord]: ...
    def __getitem__(self, index: int | slice) -> StepRecord | list[StepRecord]:
        return self._records[index]

    def __iter__(self) -> Iterator[StepRecord]:
        return iter(self._records)

    def arrays(self) -> dict[str, NDArray[Any]]:
        """``{name: array}`` over the steps (axis 0).

        Every array-like field of :class:`StepRecord` by its name (``"tau"``, ``"error"``,
        ``"limit_active"``, ``"max_slack"``, ``"mode"``, ...), dictionaries flattened as
        ``"grasp_wrenches.<arm>"`` and ``"slacks.<name>"``, ``active_limits`` as the boolean
        ``"limit_bound"`` (``limit_active != 0``), and the law's own signals as ``"signals.<field>"``.
        Entries that are ``None`` in some steps are NaN there; fields that are ``None``
        throughout, or change shape, are left out.
        """
        out: dict[str, NDArray[Any]] = {}
        recs = self._records
        if not recs:
            return out
        skip = {"grasp_wrenches", "slacks", "signals", "active_limits", "active_joint_limits"}
        for name in StepRecord._fields:
            if name in skip:
                continue
            arr = _stackable([getattr(r, name) for r in recs])
            if arr is not None:
                out[name] = arr
        out["limit_bound"] = np.array([r.limit_active != 0 for r in recs])
        for name in ("grasp_wrenches", "slacks"):
            for key in getattr(recs[0], name):
                arr = _stackable([getattr(r, name).get(key) for r in recs])
                if arr is not None:
                    out[f"{name}.{key}"] = arr
        for key in recs[0].signals._fields:
            arr = _stackable([getattr(r.signals, key, None) for r in recs])
            if arr is not None:
                out[f"signals.{key}"] = arr
        return out
