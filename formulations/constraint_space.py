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

from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from formulations._checks import as_vector
from formulations.assembly import Assembly
from formulations.errors import ParameterError, SingularJacobianError

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_TASK_ROWS = {2: np.array([0, 1]), 3: np.array([0, 1, 5]), 6: np.arange(6)}
_COND_MAX = 1e12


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

    def _phi_rows(self, p: NDArray[np.float64], pdot: NDArray[np.float64]) -> tuple[NDArray, NDArray, float, NDArray]:
        """J_phi (n x n) and its rate, the penetration x_f and tangent coordinates x_t."""
        sp = self.surface.evaluate(p, pdot)
        assert sp.tangent is not None and sp.tangent_jacobian is not None  # has_tangent checked in __init__
        g = float(np.linalg.norm(sp.gradient))
        n_dot = (sp.hessian @ pdot - sp.normal * (sp.normal @ sp.hessian @ pdot)) / g
        Jt, Jt_dot = sp.tangent_jacobian, self.surface.tangent_jacobian_rate(p, pdot)
        n = self.n
        J_phi, J_phi_dot = np.zeros((n, n)), np.zeros((n, n))
        if n == 6:
            J_phi[0, :3], J_phi_dot[0, :3] = -sp.normal, -n_dot
            J_phi[1:3, :3], J_phi_dot[1:3, :3] = Jt, Jt_dot
            J_phi[3:, 3:] = np.eye(3)
            x_t = sp.tangent
        else:
            J_phi[0, :2], J_phi_dot[0, :2] = -sp.normal[:2], -n_dot[:2]
            J_phi[1, :2], J_phi_dot[1, :2] = Jt[0, :2], Jt_dot[0, :2]
            if n == 3:
                J_phi[2, 2] = 1.0
            x_t = sp.tangent[:1]
        return J_phi, J_phi_dot, -sp.value / g, x_t

    def terms(self, data: pin.Data, q: ArrayLike, v: ArrayLike) -> ConstraintSpaceTerms:
        """All of Part II eqs 22-27 at ``(q, qd)``; raises :class:`SingularJacobianError` near singularities."""
        model = self.assembly.model
        q = as_vector(q, model.nq, "q")
        v = as_vector(v, model.nv, "v")
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        pin.forwardKinematics(model, data, q, v)
        pin.updateFramePlacements(model, data)
        J = pin.getFrameJacobian(model, data, self.frame, LWA)[self.rows]
        J_dot = pin.getFrameJacobianTimeVariation(model, data, self.frame, LWA)[self.rows]
        p = data.oMf[self.frame].translation.copy()
        pdot = pin.getFrameVelocity(model, data, self.frame, LWA).linear.copy()
        J_phi, J_phi_dot, x_f, x_t = self._phi_rows(p, pdot)
        J_w = J_phi @ J
        J_w_dot = J_phi_dot @ J + J_phi @ J_dot
        J_inv = checked_inverse(J_w, "J_w", q)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        C = pin.computeCoriolisMatrix(model, data, q, v)
        G = pin.computeGeneralizedGravity(model, data, q)
        M_w = J_inv.T @ M @ J_inv
        C_w = J_inv.T @ (C - M @ J_inv @ J_w_dot) @ J_inv
        return ConstraintSpaceTerms(
            J_w=J_w,
            J_w_dot=J_w_dot,
            M_w=0.5 * (M_w + M_w.T),
            C_w=C_w,
            G_w=J_inv.T @ G,
            E_f=self.E_f,
            E_t=self.E_t,
            x_f=float(x_f),
            x_t=np.asarray(x_t, dtype=float),
            xd_w=J_w @ v,
        )
