"""Several arms, one grasped object, a surface: the constraint space of seed Part III eqs 24-40.

The object's coordinates are eliminated through the grasps: with the world
twist of the object's CoM ``v_o`` and the grasp matrix ``Q_s`` (eq 9, with
the sign of ``docs/conventions.md``), ``J_s qd_s = Q_s^T v_o`` gives
``v_o = J_sL qd_s`` with ``J_sL = (Q_s^T)^+ J_s`` (eq 25).  The combined model
(eq 35) is

``M_u qdd_s + C_u qd_s + G_u + T_us = T_s - J_#^T F_cl``,

``M_u = M_s + J_sL^T M_o J_sL``, ``C_u = C_s + J_sL^T M_o J_sL' + J_sL^T C_o J_sL``,
``G_u = G_s + J_sL^T G_o``, and with ``J_c = [J_#; J_t J_sL]`` square (eq 37)
its constraint-space form (eq 39)

``M_c xdd_c + C_c xd_c + G_c + T_uc = T_cs - E_f F_cl``,  ``x_f = 0``,

``M_c = J_c^-T M_u J_c^-1``, ``C_c = J_c^-T (C_u - M_u J_c^-1 J_c') J_c^-1``,
``G_c = J_c^-T G_u``.

Derivation notes (what the seed leaves open or gets wrong):

- ``G_o = -m g`` (the seed's eq 12a writes ``m r'' + m g = f_o`` with
  ``g = [0, 0, -9.8]``, which has gravity pushing up).
- The internal constraint (eq 31) ``S^T J_s qd_s = 0`` needs a basis ``S`` of
  the null space of ``Q_s`` that is *differentiable in time*, because ``J_c'``
  contains ``S'``.  An SVD basis is not (it can rotate or flip between
  calls).  For welds we use the explicit basis
  ``S = [[-Q(r_2 - r_1), ..., -Q(r_v - r_1)], [I, 0, ...], ..., [0, ..., I]]``
  (``Q_1^-1 Q_i = Q(r_i - r_1)``): ``f_cl`` are then the internal parts of
  the wrenches of arms 2..v, balanced by arm 1.  For two planar point grasps
  ``S = [-u; u]`` with ``u`` the unit grasp line, so ``f_cl`` is the squeeze
  force (positive pulls the grasps apart).  Otherwise ``S = (I - Q_s^+ Q_s) S_ref``
  with ``S_ref`` the SVD basis at a reference configuration given by the user.
- The seed's ``J_f`` and ``J_t`` (eqs 17, 20) act on the object twist.  With
  the surface touching the object at ``rho = p_contact - p_c``, the contact
  point moves with ``[I, -skew(rho)] v_o`` (eq 11), so
  ``J_f = -n^T [I, -skew(rho)]`` (penetration grows into the surface, as in
  :mod:`formulations.constraint_space`; lambda > 0 presses) and
  ``J_t = [[J_t,point [I, -skew(rho)]], [0, I]]``: the contact point's
  tangent coordinates and the object's angular velocity.  ``J_t J_f^T = 0``
  then holds for the twist referred to the contact point, not for ``v_o``;
  eq 39 needs only that ``J_c`` be invertible
  (``J_c^-T J_#^T = E_f`` follows from ``J_c J_c^-1 = I``).
- One surface contact (m = 1) or none (m = 0) is supported; J_c must be
  square, i.e. every arm non-redundant with as many joints as its grasp has
  constrained directions (6-DoF arms with welds, the planar two-link with
  point grasps).  Redundant arms go through the QP.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from formulations._checks import as_vector
from formulations.assembly import Assembly, Contact
from formulations.constraint_space import checked_inverse, coriolis_and_gravity
from formulations.errors import ParameterError, SingularJacobianError
from formulations.grasp import grasp_matrix, null_space, object_dynamics_terms
from formulations.spatial import skew

_Vector = NDArray[np.float64]

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _perp(r: NDArray[np.float64]) -> NDArray[np.float64]:
    """Planar ``omega x r`` per unit omega: ``[-r_y, r_x]``."""
    return np.array([-r[1], r[0]])


class CooperativeTerms(NamedTuple):
    """Seed Part III eqs 24-40 at one state. N = number of arm joints, l = m_c + m."""

    Q_s: NDArray[np.float64]  # (d_o, sum d_g) eq 9/15
    S: NDArray[np.float64]  # (sum d_g, m_c) eq 28, differentiable basis
    J_s: NDArray[np.float64]  # (sum d_g, N) eq 9
    J_sL: NDArray[np.float64]  # (d_o, N) eq 25
    J_f: NDArray[np.float64]  # (m, d_o) eq 17, on the object twist
    J_hash: NDArray[np.float64]  # (l, N) eq 32
    J_c: NDArray[np.float64]  # (N, N) eq 37
    J_c_dot: NDArray[np.float64]  # (N, N)
    M_u: NDArray[np.float64]  # eq 35
    C_u: NDArray[np.float64]
    G_u: NDArray[np.float64]
    M_c: NDArray[np.float64]  # eq 39
    C_c: NDArray[np.float64]
    G_c: NDArray[np.float64]
    E_f: NDArray[np.float64]  # (N, l)
    E_t: NDArray[np.float64]  # (N, d_o - m)
    v_o: NDArray[np.float64]  # (d_o,) object CoM twist, world frame
    xd_c: NDArray[np.float64]  # (N,) = J_c qd_s

    def to_constraint_space(self, T_s: ArrayLike) -> NDArray[np.float64]:
        """``T_cs = J_c^-T T_s`` (eq 39)."""
        return np.linalg.solve(self.J_c.T, np.asarray(T_s, dtype=float))

    def to_joint_space(self, T_cs: ArrayLike) -> NDArray[np.float64]:
        """``T_s = J_c^T T_cs``: the joint torques of a constraint-space command."""
        return self.J_c.T @ np.asarray(T_cs, dtype=float)

    def grasp_wrenches(self, F_os: ArrayLike, F_cl: ArrayLike) -> NDArray[np.float64]:
        """``F_s = Q_s^+ F_os + S f_cl`` (eq 28): the arms' wrenches from the resultant and internal forces."""
        m_c = self.S.shape[1]
        F_cl = np.asarray(F_cl, dtype=float)
        Q = self.Q_s
        return Q.T @ np.linalg.solve(Q @ Q.T, np.asarray(F_os, dtype=float)) + self.S @ F_cl[:m_c]


def check_part3_assembly(assembly: Assembly, who: str, single_arm: str) -> list[Contact]:
    """Check a Part III assembly and return its surface contacts (at most one, rigid, on the object).

    Every arm grasps the object (Assumption 2); the surfaces are rigid (eq 16), carry a tangent map
    (eq 18), touch the object, and m <= 1.  ``who`` names the caller in the messages and
    ``single_arm`` says what to use for Part II instead.
    """
    if assembly.obj is None:
        raise ParameterError(f"{who} needs an object; {single_arm} for Part II (one arm on a surface)")
    grasped = {g.arm for g in assembly.grasps}
    missing = [a.name for a in assembly.arms if a.name not in grasped]
    if missing:
        raise ParameterError(f"every arm must grasp the object (seed Part III, Assumption 2); {missing} do not")
    contacts = [c for c in assembly.contacts if c.surface.is_rigid]
    if len(contacts) != len(assembly.contacts):
        raise ParameterError(f"{who}: Part III surfaces are rigid (eq 16); elastic contacts are not supported here")
    if len(contacts) > 1:
        raise ParameterError(
            f"{who}: {len(contacts)} surface contacts, but m <= 1 (one point contact) is supported; the QP handles more"
        )
    for c in contacts:
        if c.frame != assembly.obj.name:
            raise ParameterError(f"Part III surface contacts are on the object, got frame {c.frame!r}")
        if not c.surface.has_tangent:
            raise ParameterError(f"surface {c.surface.name!r} has no tangent map phi_t (Part III eq 18)")
    return contacts


class CooperativeConstraintSpace:
    """Seed Part III constraint-space model of an assembly whose every arm grasps the object.

    Parameters
    ----------
    assembly:
        arms, an object, one grasp per arm, and zero or one rigid surface contact on the object.
    reference_q:
        a configuration at which to fix the null-space basis ``S_ref`` when
        the grasps are neither all welds nor two planar point grasps.
    """

    def __init__(self, assembly: Assembly, reference_q: ArrayLike | None = None) -> None:
        contacts = check_part3_assembly(assembly, "CooperativeConstraintSpace", "use SingleArmConstraintSpace")
        self.assembly = assembly
        self.planar = assembly.planar
        self.d_o = 3 if self.planar else 6
        order = {a.name: k for k, a in enumerate(assembly.arms)}
        self.blocks = sorted(
            (b for b in assembly.constraint_blocks if b.kind != "surface"),
            key=lambda b: order[assembly.grasps[b.entry].arm],
        )
        self.kinds = [b.kind for b in self.blocks]
        self.d_g = [b.selection.size for b in self.blocks]
        self.n_joints = assembly.n_actuated
        self.m = len(contacts)
        self.contact_frame = assembly.model.getFrameId("contact0") if contacts else -1
        self.surface = contacts[0].surface if contacts else None
        self.m_c = sum(self.d_g) - self.d_o
        self.l = self.m_c + self.m
        if self.n_joints != sum(self.d_g):
            raise SingularJacobianError(
                f"J_c (Part III eq 37) must be square: the arms have {self.n_joints} joints but the grasps constrain "
                f"{sum(self.d_g)} directions (l + (d_o - m) = {self.l} + {self.d_o - self.m}); use non-redundant arms "
                "(spatial_arm(ndof=6) with welds) or the QP"
            )
        self._basis = self._choose_basis(reference_q)

    def _choose_basis(self, reference_q: ArrayLike | None) -> str | NDArray[np.float64]:
        if all(k == "weld" for k in self.kinds):
            return "weld"
        if self.planar and self.kinds == ["point", "point"]:
            return "line"
        if reference_q is None:
            raise ParameterError(
                "with these grasps the internal-force basis needs a reference: pass reference_q= (a configuration "
                "at which S_ref = null_space(Q_s) is taken; S = (I - Q^+ Q) S_ref near it)"
            )
        data = self.assembly.create_data()
        r = self.assembly.grasp_offsets(data, reference_q)
        return null_space(grasp_matrix(r, self.kinds))

    # ------------------------------------------------------------------ pieces
    def _Q_blocks(self, r: NDArray[np.float64], r_dot: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        Q = grasp_matrix(r, self.kinds)
        Q_dot = np.zeros_like(Q)
        col = 0
        for k, rd in enumerate(r_dot):
            d = self.d_g[k]
            if self.planar:
                Q_dot[2, col : col + 2] = _perp(rd)
            else:
                Q_dot[3:, col : col + 3] = skew(rd)
            col += d
        return Q, Q_dot

    def _internal_basis(
        self, Q: NDArray, Q_dot: NDArray, r: NDArray, r_dot: NDArray
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        n, m_c, d = Q.shape[1], self.m_c, self.d_o
        S, S_dot = np.zeros((n, m_c)), np.zeros((n, m_c))
        if isinstance(self._basis, str) and self._basis == "weld":
            for i in range(1, len(self.d_g)):
                cols = slice((i - 1) * d, i * d)
                S[:d, cols] = -grasp_matrix(r[i] - r[0], ["weld"])
                S[i * d : (i + 1) * d, cols] = np.eye(d)
                S_dot[:d, cols] = -(grasp_matrix(r_dot[i] - r_dot[0], ["weld"]) - np.eye(d))
            return S, S_dot
        if isinstance(self._basis, str):  # two planar point grasps: the grasp line
            delta, delta_dot = r[1] - r[0], r_dot[1] - r_dot[0]
            length = float(np.linalg.norm(delta))
            u = delta / length
            u_dot = (delta_dot - u * (u @ delta_dot)) / length
            S[:, 0], S_dot[:, 0] = np.r_[-u, u], np.r_[-u_dot, u_dot]
            return S, S_dot
        P = np.linalg.inv(Q @ Q.T)
        P_dot = -P @ (Q_dot @ Q.T + Q @ Q_dot.T) @ P
        proj = np.eye(n) - Q.T @ P @ Q
        proj_dot = -(Q_dot.T @ P @ Q + Q.T @ P_dot @ Q + Q.T @ P @ Q_dot)
        return proj @ self._basis, proj_dot @ self._basis

    def _surface_rows(self, data: pin.Data, p_c: NDArray, omega: NDArray) -> tuple[NDArray, ...]:
        """J_f, J_f', J_t, J_t' on the object twist (see the module notes)."""
        d, m = self.d_o, self.m
        if m == 0 or self.surface is None:
            return np.zeros((0, d)), np.zeros((0, d)), np.eye(d), np.zeros((d, d))
        model = self.assembly.model
        p = data.oMf[self.contact_frame].translation.copy()
        pdot = pin.getFrameVelocity(model, data, self.contact_frame, LWA).linear.copy()
        rho = p - p_c
        rho_dot = np.cross(omega, rho) if not self.planar else np.r_[_perp(rho[:2]) * omega[0], 0.0]
        sp = self.surface.evaluate(p, pdot)
        assert sp.tangent_jacobian is not None  # has_tangent checked in __init__
        g = float(np.linalg.norm(sp.gradient))
        n, n_dot = sp.normal, (sp.hessian @ pdot - sp.normal * (sp.normal @ sp.hessian @ pdot)) / g
        Tj, Tj_dot = sp.tangent_jacobian, self.surface.tangent_jacobian_rate(p, pdot)
        if self.planar:
            A = np.c_[np.eye(2), _perp(rho[:2])]  # contact-point velocity = A v_o
            A_dot = np.c_[np.zeros((2, 2)), _perp(rho_dot[:2])]
            J_f = -(n[:2] @ A)[None, :]
            J_f_dot = -(n_dot[:2] @ A + n[:2] @ A_dot)[None, :]
            J_t = np.vstack([Tj[0, :2] @ A, [0.0, 0.0, 1.0]])
            J_t_dot = np.vstack([Tj_dot[0, :2] @ A + Tj[0, :2] @ A_dot, np.zeros(3)])
        else:
            A = np.c_[np.eye(3), -skew(rho)]
            A_dot = np.c_[np.zeros((3, 3)), -skew(rho_dot)]
            J_f = -(n @ A)[None, :]
            J_f_dot = -(n_dot @ A + n @ A_dot)[None, :]
            J_t = np.vstack([Tj @ A, np.c_[np.zeros((3, 3)), np.eye(3)]])
            J_t_dot = np.vstack([Tj_dot @ A + Tj @ A_dot, np.zeros((3, 6))])
        return J_f, J_f_dot, J_t, J_t_dot

    # ------------------------------------------------------------------ main entry
    def terms(self, data: pin.Data, q: ArrayLike, v: ArrayLike) -> CooperativeTerms:
        """All of seed Part III eqs 24-40 at the assembly state ``(q, v)`` (object coordinates included)."""
        asm = self.assembly
        model = asm.model
        q = as_vector(q, model.nq, "q")
        v = as_vector(v, model.nv, "v")
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        pin.forwardKinematics(model, data, q, v)
        pin.updateFramePlacements(model, data)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        C = pin.computeCoriolisMatrix(model, data, q, v)
        G = pin.computeGeneralizedGravity(model, data, q)
        return self._terms(data, q, v, M, C, G)

    def terms_given(self, data: pin.Data, q: _Vector, v: _Vector, M: _Vector, h: _Vector) -> CooperativeTerms:
        """:meth:`terms` with ``M(q)`` (full) and ``h = C(q, qd) qd + G(q)`` already evaluated (a controller's step).

        ``q``, ``v``, ``M`` and ``h`` must be finite and of the model's sizes (not checked);
        ``C`` and ``G`` by :func:`~formulations.constraint_space.coriolis_and_gravity`.  Equal to
        :meth:`terms` to round-off.
        """
        model = self.assembly.model
        C, G = coriolis_and_gravity(model, data, q, v, h)
        pin.updateFramePlacements(model, data)
        return self._terms(data, q, v, M, C, G)

    def _terms(
        self,
        data: pin.Data,
        q: _Vector,
        v: _Vector,
        M_full: _Vector,
        C_full: _Vector,
        G_full: _Vector,
    ) -> CooperativeTerms:
        """Part III eqs 24-40 from the joint-space dynamics and the frames' kinematics left in ``data``."""
        asm = self.assembly
        model = asm.model
        obj = asm.obj
        assert obj is not None  # checked in __init__
        rows = np.array([0, 1, 5]) if self.planar else np.arange(6)
        M_obj = data.oMf[asm.object_frame]
        p_c, R = M_obj.translation.copy(), M_obj.rotation.copy()
        twist = pin.getFrameVelocity(model, data, asm.object_frame, LWA).vector
        v_o = twist[rows].copy()
        omega = twist[3:] if not self.planar else twist[5:6]
        # grasp offsets (object-fixed, so r' = omega x r) and arm Jacobians
        act = asm.actuated_v
        r_list, rd_list = [], []
        J_s, J_s_dot = np.zeros((sum(self.d_g), self.n_joints)), np.zeros((sum(self.d_g), self.n_joints))
        row = 0
        for b, d in zip(self.blocks, self.d_g, strict=True):
            r = data.oMf[b.frame_a].translation - p_c
            if self.planar:
                r_list.append(r[:2])
                rd_list.append(_perp(r[:2]) * omega[0])
            else:
                r_list.append(r)
                rd_list.append(np.cross(omega, r))
            J_tool = pin.getFrameJacobian(model, data, b.frame_b, LWA)[b.selection]
            Jd_tool = pin.getFrameJacobianTimeVariation(model, data, b.frame_b, LWA)[b.selection]
            J_s[row : row + d] = J_tool[:, act]  # a tool moves with its own arm's joints only
            J_s_dot[row : row + d] = Jd_tool[:, act]
            row += d
        r_arr, rd_arr = np.array(r_list), np.array(rd_list)
        Q, Q_dot = self._Q_blocks(r_arr, rd_arr)
        P = np.linalg.inv(Q @ Q.T)
        QTp = P @ Q  # (Q_s^T)^+
        QTp_dot = -P @ (Q_dot @ Q.T + Q @ Q_dot.T) @ P @ Q + P @ Q_dot
        J_sL = QTp @ J_s
        J_sL_dot = QTp_dot @ J_s + QTp @ J_s_dot
        S, S_dot = self._internal_basis(Q, Q_dot, r_arr, rd_arr)
        # joint-space terms of the arms (block diagonal: arms couple only through the object)
        qd_s = v[act]
        M_s, C_s, G_s = M_full[np.ix_(act, act)], C_full[np.ix_(act, act)], G_full[act]
        gravity = model.gravity.linear
        if self.planar:
            theta = float(np.arctan2(R[1, 0], R[0, 0]))
            M_o, C_o, G_o = object_dynamics_terms(
                obj.mass, float(obj.inertia[2, 2]), theta, float(omega[0]), gravity[:2]
            )
        else:
            M_o, C_o, G_o = object_dynamics_terms(obj.mass, obj.inertia, R, omega, gravity)
        M_u = M_s + J_sL.T @ M_o @ J_sL
        C_u = C_s + J_sL.T @ M_o @ J_sL_dot + J_sL.T @ C_o @ J_sL
        G_u = G_s + J_sL.T @ G_o
        # constraint-space transformation
        J_f, J_f_dot, J_t, J_t_dot = self._surface_rows(data, p_c, omega)
        J_hash = np.vstack([S.T @ J_s, J_f @ J_sL])
        J_c = np.vstack([J_hash, J_t @ J_sL])
        J_c_dot = np.vstack(
            [S_dot.T @ J_s + S.T @ J_s_dot, J_f_dot @ J_sL + J_f @ J_sL_dot, J_t_dot @ J_sL + J_t @ J_sL_dot]
        )
        J_inv = checked_inverse(J_c, "J_c (Part III eq 37)", q)
        M_c = J_inv.T @ M_u @ J_inv
        C_c = J_inv.T @ (C_u - M_u @ J_inv @ J_c_dot) @ J_inv
        N = self.n_joints
        return CooperativeTerms(
            Q_s=Q,
            S=S,
            J_s=J_s,
            J_sL=J_sL,
            J_f=J_f,
            J_hash=J_hash,
            J_c=J_c,
            J_c_dot=J_c_dot,
            M_u=M_u,
            C_u=C_u,
            G_u=G_u,
            M_c=0.5 * (M_c + M_c.T),
            C_c=C_c,
            G_c=J_inv.T @ G_u,
            E_f=np.eye(N)[:, : self.l],
            E_t=np.eye(N)[:, self.l :],
            v_o=v_o,
            xd_c=J_c @ qd_s,
        )
