"""Closing the kinematic chains: Gauss-Newton on ``Phi(q) = 0``, optionally within the joint limits.

:func:`closed_configuration` is the closed-chain inverse kinematics of an
:class:`~formulations.assembly.Assembly`: from a posture (given, or each
arm's :func:`~formulations.arms.neutral_configuration`) and an object pose, it
finds a configuration that closes every grasp and puts every rigid contact on
its surface (seed Part III eqs 6-9 and 16: ``Phi(q) = 0``) with every arm joint
inside its position limits, or raises :class:`~formulations.errors.ClosureError`
with the residual and the joints that stop it.  :meth:`Assembly.project` is the
same iteration without limits (``docs/robots.md``).

One iteration linearizes ``Phi(q + dq) ~ Phi + J_c dq`` and takes the step of
minimum ``W``-norm that zeroes it, ``dq = -W^-1 J_c^T (J_c W^-1 J_c^T)^-1 Phi``
(a zero inverse weight pins a coordinate: the object at its given pose).  If
that step would cross a limit, it solves instead the bounded least-squares
problem ``min |J_c dq + Phi|^2 + mu |W^1/2 dq|^2`` over ``lower - q <= dq <=
upper - q`` (``scipy.optimize.lsq_linear``, bounded-variable least squares).
Every step is capped at ``max_step`` per coordinate (a trust region, so far
starts do not wander through turns of a joint), backtracked until
``|Phi|`` decreases, and applied with ``pin.integrate``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import lsq_linear

from formulations._checks import as_vector, positive
from formulations.assembly import Assembly, _as_se3
from formulations.errors import ClosureError, ConstraintViolationError, ParameterError
from formulations.limits import JointLimits, LimitViolation

Array = NDArray[np.float64]

#: Default distance [rad or m] that a closed start keeps from each position limit.
LIMIT_MARGIN = 0.02
#: Damping of the bounded least-squares step, relative to the mean diagonal of ``J W^-1 J^T``.
_DAMPING = 1e-10


def gauss_newton(
    assembly: Assembly,
    q: Array,
    winv: Array,
    *,
    tol: float,
    max_iter: int,
    max_step: float,
    bounds: tuple[Array, Array, NDArray[np.intp], NDArray[np.intp]] | None = None,
) -> tuple[Array, Array]:
    """``(q, Phi(q))`` after Gauss-Newton from ``q`` (stops at ``|Phi|_inf <= tol`` or after ``max_iter``).

    ``winv`` is the inverse weight of each velocity coordinate (0 pins it).
    ``bounds = (lower, upper, q_index, v_index)`` keeps ``q[q_index]`` in
    ``[lower, upper]`` through the coordinates ``v_index`` (revolute and
    prismatic joints, where ``dq`` adds to ``q``).
    """
    from formulations.dynamics import constraint_jacobian, constraint_residual

    data = assembly.create_data()
    x = q.copy()
    res = constraint_residual(assembly, data, x)
    free = winv > 0.0
    for _ in range(max_iter):
        if np.linalg.norm(res, np.inf) <= tol:
            break
        J = constraint_jacobian(assembly, data, x)
        JW = J * winv
        A = JW @ J.T + 1e-12 * np.eye(J.shape[0])
        dq = -winv * (J.T @ np.linalg.solve(A, res))
        scale = min(1.0, max_step / max(float(np.abs(dq).max()), 1e-300))
        if bounds is not None:
            lo, hi, iq, iv = bounds
            if np.any(x[iq] + scale * dq[iv] < lo) or np.any(x[iq] + scale * dq[iv] > hi):
                dq = _bounded_step(J, res, winv, free, x, bounds, max_step, float(np.trace(A)) / A.shape[0])
                scale = 1.0
        step, base = scale, np.linalg.norm(res)
        while True:
            x_new = np.asarray(pin.integrate(assembly.model, x, step * dq), dtype=float)
            res_new = constraint_residual(assembly, data, x_new)
            if np.linalg.norm(res_new) < base or step < 1e-4:
                break
            step *= 0.5
        x, res = x_new, res_new
    return x, res


def _bounded_step(
    J: Array,
    res: Array,
    winv: Array,
    free: NDArray[np.bool_],
    x: Array,
    bounds: tuple[Array, Array, NDArray[np.intp], NDArray[np.intp]],
    max_step: float,
    diag: float,
) -> Array:
    """``argmin |J dq + res|^2 + mu |W^1/2 dq|^2`` with ``dq`` inside the limits and the trust region."""
    lo, hi, iq, iv = bounds
    nv = J.shape[1]
    low, high = np.full(nv, -max_step), np.full(nv, max_step)
    low[iv] = np.maximum(low[iv], np.minimum(lo - x[iq], 0.0))
    high[iv] = np.minimum(high[iv], np.maximum(hi - x[iq], 0.0))
    cols = np.flatnonzero(free)
    s = np.sqrt(winv[cols])  # dq = s * y: the W-norm of dq is |y|
    mu = _DAMPING * max(diag, 1e-300)
    A = np.vstack([J[:, cols] * s, np.sqrt(mu) * np.eye(cols.size)])
    b = np.concatenate([-res, np.zeros(cols.size)])
    sol = lsq_linear(A, b, bounds=(low[cols] / s, high[cols] / s), method="bvls", lsmr_tol=None)
    dq = np.zeros(nv)
    dq[cols] = s * np.clip(sol.x, low[cols] / s, high[cols] / s)
    return dq


def closed_configuration(
    assembly: Assembly,
    posture: Mapping[str, ArrayLike] | ArrayLike | None = None,
    object_pose: pin.SE3 | ArrayLike | None = None,
    *,
    within_limits: bool = True,
    margin: float = LIMIT_MARGIN,
    tol: float = 1e-12,
    max_iter: int = 300,
    max_step: float = 0.2,
) -> Array:
    """A configuration with every grasp closed and every rigid contact on its surface, within the joint limits.

    Parameters
    ----------
    posture:
        Where the arms start: ``{arm name: joint vector}`` (arms not named start
        from :func:`~formulations.arms.neutral_configuration`), a full
        configuration (size ``nq``), or None (every arm from its neutral one).
        A joint outside its limits starts at the middle of its range.  With
        redundant arms the solution is the closure nearest the posture along
        the Gauss-Newton path, so the posture picks the branch.
    object_pose:
        The object's pose (``pin.SE3``, a 4x4 matrix or a position 3-vector);
        the object is then held there exactly and only the arms move.  None:
        the object starts where the posture puts it (the first grasp, or the
        full configuration's own pose) and moves as needed too.
    within_limits:
        Keep every arm joint at least ``margin`` (rad or m, at most a quarter
        of its range) inside its position limits.  False: no limits, as
        :meth:`Assembly.project`.
    tol, max_iter, max_step:
        Stop at ``|Phi|_inf <= tol``; at most ``max_iter`` iterations; at most
        ``max_step`` per coordinate per iteration.

    Raises
    ------
    ClosureError
        The chains did not close: the message gives the residual of each
        constraint, the joints held at their limits, and, when a closure
        without limits exists from the same start, the joints it would put
        outside them.
    """
    tol = positive(tol, "tol")
    margin = positive(margin, "margin", strict=False)
    max_step = positive(max_step, "max_step")
    if int(max_iter) < 1:
        raise ParameterError(f"max_iter must be >= 1, got {max_iter!r}")
    limits = assembly.joint_limits(include_passive=True)
    q0 = _start(assembly, posture, object_pose)
    if within_limits:
        q0 = limits.into_range(q0, margin)
    if assembly.n_constraints == 0:  # nothing to close
        if within_limits:
            limits.check(q0, what="the configuration")
        return q0
    winv = np.ones(assembly.nv)
    if object_pose is not None:
        winv[assembly.object_v] = 0.0
    kw: dict[str, Any] = dict(tol=tol, max_iter=int(max_iter), max_step=max_step)
    # the plain closure first: where it keeps the margin from every limit, the limits change nothing
    q_plain, res = gauss_newton(assembly, q0, winv, **kw)
    plain_closed = bool(np.linalg.norm(res, np.inf) <= tol)
    if not within_limits:
        if plain_closed:
            return q_plain
        raise _failure(assembly, limits, q_plain, res)
    broken = limits.violations(q_plain, tol=-margin) if plain_closed else []
    if plain_closed and not broken:
        return q_plain
    bounds = _bounds(limits, margin)
    q, res = gauss_newton(assembly, q0, winv, bounds=bounds, **kw)
    if np.linalg.norm(res, np.inf) <= tol:
        limits.check(q, what="the closed configuration")
        return q
    raise _failure(assembly, limits, q, res, bounds, limits.violations(q_plain) if plain_closed else [])


def _start(
    assembly: Assembly, posture: Mapping[str, ArrayLike] | ArrayLike | None, object_pose: pin.SE3 | ArrayLike | None
) -> Array:
    if posture is None or isinstance(posture, Mapping):
        return assembly.configuration(posture, object_pose=object_pose)
    q = as_vector(posture, assembly.nq, "posture (a full configuration)").copy()
    if object_pose is not None and assembly.obj is not None:
        q[assembly.object_q] = assembly.configuration(object_pose=_as_se3(object_pose, "object_pose"))[
            assembly.object_q
        ]
    return np.asarray(pin.normalize(assembly.model, q), dtype=float)


def _bounds(limits: JointLimits, margin: float) -> tuple[Array, Array, NDArray[np.intp], NDArray[np.intp]]:
    has = (limits.q_index >= 0) & (np.isfinite(limits.lower) | np.isfinite(limits.upper))
    lo, hi = limits.lower[has], limits.upper[has]
    m = np.where(np.isfinite(hi - lo), np.minimum(margin, 0.25 * (hi - lo)), margin)
    return lo + m, hi - m, limits.q_index[has], limits.v_index[has]


def _failure(
    assembly: Assembly,
    limits: JointLimits,
    q: Array,
    res: Array,
    bounds: tuple[Array, Array, NDArray[np.intp], NDArray[np.intp]] | None = None,
    unbounded_violations: list[LimitViolation] | None = None,
) -> ClosureError:
    """The error of a failed closure: residual per constraint, joints at their limits, what limits would be broken."""
    per_block = {b.name: float(np.abs(res[b.rows]).max()) for b in assembly.constraint_blocks}
    text = ", ".join(f"{k} {v:.2e}" for k, v in per_block.items())
    msg = f"could not close the kinematic chains: |Phi|_inf = {np.linalg.norm(res, np.inf):.3e} ({text})"
    at_limits: list[str] = []
    if bounds is not None:
        lo, hi, iq, _ = bounds
        where = {int(i): k for k, i in enumerate(iq)}
        x = limits.positions(q)
        for k, name in enumerate(limits.names):
            j = where.get(int(limits.q_index[k]), -1)
            if j >= 0 and (x[k] <= lo[j] + 1e-9 or x[k] >= hi[j] - 1e-9):
                side = "lower" if x[k] <= lo[j] + 1e-9 else "upper"
                at_limits.append(f"{name} = {x[k]:.4g} ({side} limit)")
        if at_limits:
            msg += "; joints held at their limits: " + ", ".join(at_limits)
    if unbounded_violations:
        msg += "; without the limits the chains close with " + "; ".join(v.describe() for v in unbounded_violations)
    msg += "; try another posture, base or object pose, or check that the grasps are within reach"
    return ClosureError(msg, residual=per_block, at_limits=at_limits, violations=unbounded_violations or ())


def project_onto_constraints(
    assembly: Assembly, q: ArrayLike, *, tol: float, max_iter: int, weights: ArrayLike | None, max_step: float
) -> Array:
    """:meth:`Assembly.project`: Gauss-Newton without limits, ``weights`` per velocity coordinate."""
    x = as_vector(q, assembly.nq, "q").copy()
    if assembly.n_constraints == 0:
        return x
    w = np.ones(assembly.nv) if weights is None else as_vector(weights, assembly.nv, "weights")
    if np.any(w <= 0):
        raise ParameterError(f"weights must be > 0, got {w}")
    x, res = gauss_newton(assembly, x, 1.0 / w, tol=tol, max_iter=max_iter, max_step=max_step)
    if np.linalg.norm(res, np.inf) <= tol:
        return x
    raise ConstraintViolationError(
        f"could not close the constraints: |residual|_inf = {np.linalg.norm(res, np.inf):.3e} after "
        f"{max_iter} iterations (blocks: {[b.name for b in assembly.constraint_blocks]}); start closer to a "
        "feasible configuration"
    )


__all__ = ["LIMIT_MARGIN", "closed_configuration", "gauss_newton", "project_onto_constraints"]
