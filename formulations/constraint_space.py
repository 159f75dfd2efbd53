"""Constraint space of one arm on one surface: seed Part II eqs 10-28.

The task coordinates of the contact point are split into a normal part
``x_f`` (force controlled) and tangent parts ``x_t`` (position controlled),
``x_w = [x_f; x_t]`` (eq 10), with ``xd_w = J_w qd`` and ``J_w = J_phi J``
(eqs 11, 22).  For a square, invertible ``J_w`` (a non-redundant arm) the
joint-space DAE (9a, b) becomes eq 25/26:

``M_w xdd_w + C_w xd_w + G_w + F_u = F - E_f lambda``,  ``x_f = 0``

with ``M_w = J_w^-T M J_w^-1``, ``C_w = J_w^-T (C - M J_w^-1 J_w') J_w^-1``,
``G_w = J_w^-T G``, ``F_u = J_w^-T T_u`` and ``F = J_w^-T T``.

Choices made here, where the seed leaves room:

- ``x_f`` is the penetration ``-phi(p)/|grad phi|`` and its row of ``J_phi``
  is ``-n^T`` (n the outward unit normal, Remark 2).  So ``x_f`` grows into
  the surface like the seed's ``x_fa - x_f`` of eq 18, ``J_w^-T J_Omega^T = E_f``
  holds with ``J_Omega = -n^T J``, and lambda is the normal force in newtons,
  positive when the arm presses: the same lambda as
  :func:`formulations.dynamics.constraint_terms`.
- ``x_t`` are the surface's tangent coordinates ``phi_t(p)`` (eq 8), rows not
  normalized so that they are true coordinates.  Planar arms use the first
  tangent coordinate (which must lie in the x-y plane, as :func:`wall_x`'s y
  does).  For a 6-D task the three angular rows are the angular velocity:
  orientation has no three-parameter coordinate without singularities (the
  seed's Euler angles, eqs 1-4, have one), so ``x_t`` holds positions only
  and ``xd_w`` the full velocity.
- The task is inferred from the arm's size: 2 joints -> planar point (x, y);
  3 -> planar pose (x, y, theta_z); 6 -> spatial pose.  Other sizes make
  ``J_w`` non-square (``docs/architecture.md``, "Redundancy"): use the QP instead.
"""

from __future__ import annotations

import math
from typing import NamedTuple, cast

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from formulations._checks import as_vector
from formulations.assembly import Assembly
from formulations.errors import ParameterError, SingularJacobianError
from formulations.jit import kernel

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_TASK_ROWS = {2: np.array([0, 1]), 3: np.array([0, 1, 5]), 6: np.arange(6)}
_COND_MAX = 1e12
_Vector = NDArray[np.float64]


def checked_inverse(J: NDArray[np.float64], name: str, q: NDArray[np.float64]) -> NDArray[np.float64]:
    """``J^-1``, or :class:`SingularJacobianError` when J is singular or its condition number (inf-norm) > 1e12.

    The inf-norm condition ``|J| |J^-1|`` costs nothing once ``J^-1`` exists (an SVD would cost more than the
    rest of the transformation).
    """
    try:
        J_inv: NDArray[np.float64] = np.asarray(np.linalg.inv(J), dtype=float)
    except np.linalg.LinAlgError:
        J_inv = np.full_like(J, np.inf)
    cond = float(np.abs(J).sum(axis=1).max() * np.abs(J_inv).sum(axis=1).max())
    if not np.isfinite(cond) or cond > _COND_MAX:
        raise SingularJacobianError(f"{name} is singular at q={q.tolist()} (condition number {cond:.3e})")
    return J_inv


@kernel
def _inverse(A: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
    """``(A^-1, |A|_inf |A^-1|_inf)`` by Gauss-Jordan elimination with partial pivoting (compiled).

    The inf-norm condition number of :func:`checked_inverse`; an exactly singular ``A`` gives
    ``inf``, a non-finite one ``nan`` or ``inf`` (and ``A^-1`` is then meaningless).
    """
    n = A.shape[0]
    W = A.copy()
    X = np.eye(n)
    norm_a = 0.0
    for i in range(n):
        row = 0.0
        for j in range(n):
            row += abs(A[i, j])
        if row > norm_a or row != row:  # a NaN row wins, as in NumPy's max
            norm_a = row
    for c in range(n):
        p = c  # partial pivoting: the largest entry of column c at or below the diagonal
        for i in range(c + 1, n):
            if abs(W[i, c]) > abs(W[p, c]):
                p = i
        if W[p, c] == 0.0:
            return X, np.inf
        for j in range(n):
            W[c, j], W[p, j] = W[p, j], W[c, j]
            X[c, j], X[p, j] = X[p, j], X[c, j]
        d = W[c, c]
        for j in range(n):
            W[c, j] /= d
            X[c, j] /= d
        for i in range(n):
            f = W[i, c]
            if i != c and f != 0.0:
                for j in range(n):
                    W[i, j] -= f * W[c, j]
                    X[i, j] -= f * X[c, j]
    norm_x = 0.0
    for i in range(n):
        row = 0.0
        for j in range(n):
            row += abs(X[i, j])
        if row > norm_x or row != row:
            norm_x = row
    return X, norm_a * norm_x


@kernel
def _product(A: NDArray[np.float64], B: NDArray[np.float64], transpose_a: bool) -> NDArray[np.float64]:
    """``A B``, or ``A^T B`` with ``transpose_a`` (square ``A``), as loops (compiled)."""
    n = A.shape[1] if transpose_a else A.shape[0]
    out = np.zeros((n, B.shape[1]))
    for i in range(n):
        for c in range(B.shape[0]):
            a = A[c, i] if transpose_a else A[i, c]
            for j in range(B.shape[1]):
                out[i, j] += a * B[c, j]
    return out


@kernel
def _transform(
    J6: NDArray[np.float64],
    J6_dot: NDArray[np.float64],
    rows: NDArray[np.intp],
    normal: NDArray[np.float64],
    gradient: NDArray[np.float64],
    hessian: NDArray[np.float64],
    value: float,
    Jt: NDArray[np.float64],
    Jt_dot: NDArray[np.float64],
    pdot: NDArray[np.float64],
    M: NDArray[np.float64],
    C: NDArray[np.float64],
    G: NDArray[np.float64],
    v: NDArray[np.float64],
) -> tuple[
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    float,
    float,
]:
    """Part II eqs 22-25 from the frame's Jacobians and the surface terms (compiled).

    ``J6, J6_dot`` the frame's world-aligned Jacobian and its rate (6 x n), ``rows`` the task
    rows, ``M`` Pinocchio's ``crba`` (upper triangle), ``C, G`` its Coriolis matrix and gravity.
    ``J_phi`` has the row ``-n^T`` (penetration), the tangent rows ``J_t`` (one for planar tasks,
    first two columns) and the identity on the angular rows; its rate has ``-n'^T`` with
    ``n' = (H p' - n (n^T H p')) / |grad phi|`` and ``J_t'``.  Returns ``J_w = J_phi J``,
    ``J_w' = J_phi' J + J_phi J'``, ``M_w = J_w^-T M J_w^-1`` (symmetrized),
    ``C_w = J_w^-T (C - M J_w^-1 J_w') J_w^-1``, ``G_w = J_w^-T G``, ``xd_w = J_w qd``,
    ``x_f = -phi / |grad phi|`` and the inf-norm condition number of ``J_w``.
    """
    n = rows.shape[0]
    k = 3 if n == 6 else 2  # position columns of the task
    ntan = k - 1  # tangent rows: 2 spatial, 1 planar
    g = 0.0
    for i in range(3):
        g += gradient[i] * gradient[i]
    g = np.sqrt(g)
    Hp = np.zeros(3)
    for i in range(3):
        for j in range(3):
            Hp[i] += hessian[i, j] * pdot[j]
    nHp = 0.0
    for i in range(3):
        nHp += normal[i] * Hp[i]
    J_phi = np.zeros((n, n))
    J_phi_dot = np.zeros((n, n))
    for j in range(k):
        J_phi[0, j] = -normal[j]
        J_phi_dot[0, j] = -(Hp[j] - normal[j] * nHp) / g
        for r in range(ntan):
            J_phi[1 + r, j] = Jt[r, j]
            J_phi_dot[1 + r, j] = Jt_dot[r, j]
    for r in range(k, n):
        J_phi[r, r] = 1.0  # angular rows
    J_w = np.zeros((n, n))
    J_w_dot = np.zeros((n, n))
    for i in range(n):
        for c in range(n):
            a = J_phi[i, c]
            b = J_phi_dot[i, c]
            for j in range(n):
                J_w[i, j] += a * J6[rows[c], j]
                J_w_dot[i, j] += b * J6[rows[c], j] + a * J6_dot[rows[c], j]
    J_inv, cond = _inverse(J_w)
    Ms = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            Ms[i, j] = M[i, j] if i <= j else M[j, i]
    MJi = _product(Ms, J_inv, False)  # M J_w^-1
    D = C - _product(MJi, J_w_dot, False)  # C - M J_w^-1 J_w'
    M_w = _product(J_inv, MJi, True)
    C_w = _product(J_inv, _product(D, J_inv, False), True)
    for i in range(n):
        for j in range(i + 1, n):
            s = 0.5 * (M_w[i, j] + M_w[j, i])
            M_w[i, j] = s
            M_w[j, i] = s
    G_w = np.zeros(n)
    xd_w = np.zeros(n)
    for i in range(n):
        for j in range(n):
            G_w[i] += J_inv[j, i] * G[j]
            xd_w[i] += J_w[i, j] * v[j]
    return J_w, J_w_dot, M_w, C_w, G_w, xd_w, -value / g, cond


class ConstraintSpaceTerms(NamedTuple):
    """Seed Part II eqs 22-27 at one state (n = number of joints, m = 1 normal direction)."""

    J_w: NDArray[np.float64]  # (n, n) eq 22a
    J_w_dot: NDArray[np.float64]  # (n, n) d/dt J_w
    M_w: NDArray[np.float64]  # (n, n) eq 25
    C_w: NDArray[np.float64]  # (n, n) eq 25, M_w' - 2 C_w skew (Property 2)
    G_w: NDArray[np.float64]  # (n,)
    E_f: NDArray[np.float64]  # (n, 1)
    E_t: NDArray[np.float64]  # (n, n - 1)
    x_f: float  # penetration into the surface [m]
    x_t: NDArray[np.float64]  # tangent position coordinates
    xd_w: NDArray[np.float64]  # (n,) = J_w qd

    def to_constraint_space(self, T: ArrayLike) -> NDArray[np.float64]:
        """``F = J_w^-T T`` (eq 25): a joint torque (or T_u) as a constraint-space force."""
        return np.linalg.solve(self.J_w.T, np.asarray(T, dtype=float))

    def to_joint_space(self, F: ArrayLike) -> NDArray[np.float64]:
        """``T = J_w^T F`` (Part II section 4): the joint torque of a constraint-space force."""
        return self.J_w.T @ np.asarray(F, dtype=float)


def coriolis_and_gravity(
    model: pin.Model, data: pin.Data, q: _Vector, v: _Vector, h: _Vector
) -> tuple[_Vector, _Vector]:
    """``C(q, qd)`` (``pin.computeCoriolisMatrix`` on ``data``) and ``G = h - C qd`` from a known ``h = C qd + G``.

    The one pass also leaves in ``data`` the joint Jacobians, their time variation, the joint
    placements and velocities: what ``getFrameJacobian``, ``getFrameJacobianTimeVariation`` and
    ``getFrameVelocity`` read (the frame placements still need ``updateFramePlacement(s)``).
    """
    C = pin.computeCoriolisMatrix(model, data, q, v)
    return C, h - C @ v


class SingleArmConstraintSpace:
    """Seed Part II constraint-space model of a one-arm assembly with one surface contact.

    ``assembly`` has one arm, no object, and ``contact`` indexes its
    ``surfaces`` (rigid or elastic; eq 18's elastic case uses the same
    transformation).  Call :meth:`terms` at each state.
    """

    def __init__(self, assembly: Assembly, contact: int = 0) -> None:
        if len(assembly.arms) != 1 or assembly.obj is not None:
            raise ParameterError(
                f"SingleArmConstraintSpace needs one arm and no object, got {len(assembly.arms)} arm(s) and "
                f"object={assembly.obj.name if assembly.obj else None!r}; use CooperativeConstraintSpace for Part III"
            )
        if not 0 <= contact < len(assembly.contacts):
            raise ParameterError(f"contact index {contact} out of range: the assembly has {len(assembly.contacts)}")
        surface = assembly.contacts[contact].surface
        if not surface.has_tangent:
            raise ParameterError(
                f"surface {surface.name!r} has no tangent map phi_t: pass tangent= (seed Part II eq 8)"
            )
        n = assembly.nv
        if n not in _TASK_ROWS:
            raise SingularJacobianError(
                f"the seed's constraint-space transformation needs a square J_w (Part II eq 22), but arm "
                f"{assembly.arms[0].name!r} has {n} joints and the task space has 2 (planar point), 3 (planar pose) "
                "or 6 (spatial pose) coordinates; use spatial_arm(ndof=6), the planar two-link, or the QP, which "
                "handles redundancy"
            )
        self.assembly = assembly
        self.surface = surface
        self.frame = assembly.model.getFrameId(f"contact{contact}")
        self.n = n
        self.rows = _TASK_ROWS[n]
        self.E_f = np.eye(n)[:, :1]
        self.E_t = np.eye(n)[:, 1:]

    def terms(self, data: pin.Data, q: ArrayLike, v: ArrayLike, *, checked: bool = False) -> ConstraintSpaceTerms:
        """All of Part II eqs 22-27 at ``(q, qd)``; raises :class:`SingularJacobianError` near singularities.

        ``checked=True`` says that ``q`` and ``v`` are already finite float vectors of the model's sizes
        (a law that validated its state), and skips their validation.
        """
        model = self.assembly.model
        if checked:
            q, v = cast(_Vector, q), cast(_Vector, v)
        else:
            q, v = as_vector(q, model.nq, "q"), as_vector(v, model.nv, "v")
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        pin.forwardKinematics(model, data, q, v)
        pin.updateFramePlacements(model, data)
        M = pin.crba(model, data, q)  # upper triangle
        C = pin.computeCoriolisMatrix(model, data, q, v)
        G = pin.computeGeneralizedGravity(model, data, q)
        return self._terms(data, q, v, M, C, G)

    def terms_given(self, data: pin.Data, q: _Vector, v: _Vector, M: _Vector, h: _Vector) -> ConstraintSpaceTerms:
        """:meth:`terms` with ``M(q)`` and ``h = C(q, qd) qd + G(q)`` already evaluated (a controller's step).

        ``q``, ``v``, ``M`` and ``h`` must be finite and of the model's sizes (not checked);
        ``C`` and ``G`` by :func:`coriolis_and_gravity`.  Equal to :meth:`terms` to round-off.
        """
        model = self.assembly.model
        C, G = coriolis_and_gravity(model, data, q, v, h)
        pin.updateFramePlacement(model, data, self.frame)
        return self._terms(data, q, v, M, C, G)

    def _terms(
        self, data: pin.Data, q: _Vector, v: _Vector, M: _Vector, C: _Vector, G: _Vector
    ) -> ConstraintSpaceTerms:
        """Part II eqs 22-27 from the dynamics and the frame's kinematics left in ``data`` (and ``data.oMf``)."""
        model = self.assembly.model
        J = pin.getFrameJacobian(model, data, self.frame, LWA)
        J_dot = pin.getFrameJacobianTimeVariation(model, data, self.frame, LWA)
        p = data.oMf[self.frame].translation.copy()
        pdot = pin.getFrameVelocity(model, data, self.frame, LWA).linear.copy()
        sp = self.surface.evaluate(p, pdot)
        assert sp.tangent is not None and sp.tangent_jacobian is not None  # has_tangent checked in __init__
        Jt_dot = self.surface.tangent_jacobian_rate(p, pdot)
        J_w, J_w_dot, M_w, C_w, G_w, xd_w, x_f, cond = _transform(
            J,
            J_dot,
            self.rows,
            sp.normal,
            sp.gradient,
            sp.hessian,
            sp.value,
            sp.tangent_jacobian,
            Jt_dot,
            pdot,
            M,
            C,
            G,
            v,
        )
        if not math.isfinite(cond) or cond > _COND_MAX:
            raise SingularJacobianError(f"J_w is singular at q={q.tolist()} (condition number {cond:.3e})")
        x_t = sp.tangent if self.n == 6 else sp.tangent[:1]
        return ConstraintSpaceTerms(
            J_w=J_w,
            J_w_dot=J_w_dot,
            M_w=M_w,
            C_w=C_w,
            G_w=G_w,
            E_f=self.E_f,
            E_t=self.E_t,
            x_f=x_f,
            x_t=np.asarray(x_t, dtype=float),
            xd_w=xd_w,
        )
