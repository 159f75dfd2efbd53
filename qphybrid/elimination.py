r"""Variable elimination: how the QP's rows over ``x = [qdd, tau, lam]`` become rows over its decision vector.

Every term of the per-step QP (:mod:`qphybrid.terms`) writes its rows on one block of the
canonical variables ``x = [qdd (nv), tau (n_act), lam (n_c)]``.  An :class:`Elimination`
says what the solver's variables ``z`` are and maps those rows onto them
(``docs/qp.md``, "Elimination"):

``"none"``
    ``z = [qdd, tau, lam]``; the dynamics ``M qdd + h = S^T tau + J_c^T lam`` (seed Part II
    eq 9a, Part III eqs 24, 27) are ``nv`` equality rows.
``"torques"``
    The actuated joints come first in ``v``, so the actuated rows of the dynamics *define*
    the torques: ``tau = M_a qdd + h_a - J_a^T lam``.  ``z = [qdd, lam]``; only the ``nv - n_act``
    unactuated (object) rows stay as equalities.
``"reduced"``
    The object is its own root body, so ``M`` is block-diagonal with a constant object
    block ``M_uu``, and the object rows give its accelerations, ``qdd_u = K lam + k0`` with
    ``K = M_uu^-1 J_u^T`` and ``k0 = -M_uu^-1 h_u``.  ``z = [qdd_arms, lam]`` and no dynamics
    row remains.  Used only where it applies (else ``"torques"``).

In every case ``qdd = Q_z z + q_0``, ``tau = T_z z + t_0`` and ``lam = z[lam]``; a row
``L y (op) b`` on block ``y`` becomes ``(L Y_z) z (op) b - L y_0``.  The three give the same
solution (tested).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from formulations.assembly import Assembly
from formulations.errors import UnknownNameError
from qphybrid.context import StepContext

Array = NDArray[np.float64]

#: The eliminations, fastest first.
ELIMINATIONS: tuple[str, ...] = ("reduced", "torques", "none")

__all__ = ["ELIMINATIONS", "Elimination", "object_inverse_inertia"]


def object_inverse_inertia(assembly: Assembly) -> Array | None:
    """``M_uu^-1`` if the unactuated coordinates are one root body (then ``M_au = 0`` and ``M_uu`` is constant).

    Checked on two random configurations: the object block of ``M`` must not change and the
    arm-object coupling must vanish.  ``None`` when that does not hold.
    """
    model = assembly.model
    na, nv = assembly.n_actuated, assembly.nv
    nu = nv - na
    oj = assembly.object_joint
    if nu == 0 or oj < 0:
        return None
    if model.parents[oj] != 0 or any(model.parents[j] == oj for j in range(1, model.njoints)):
        return None
    jm = model.joints[oj]
    if jm.idx_v != na or jm.nv != nu:
        return None
    data = model.createData()
    rng = np.random.default_rng(0)
    blocks = []
    for _ in range(2):
        q = pin.neutral(model)
        q[: model.nq] += 0.3 * rng.standard_normal(model.nq)
        q = pin.normalize(model, q)
        M = pin.crba(model, data, q)
        if np.max(np.abs(M[:na, na:])) > 0.0:
            return None
        blocks.append(M[na:, na:].copy())
    if not np.allclose(blocks[0], blocks[1], rtol=0, atol=1e-12 * max(1.0, np.abs(blocks[0]).max())):
        return None
    return np.asarray(np.linalg.inv(blocks[0]), dtype=float)


class Elimination:
    """One elimination for one assembly: the layout of ``z`` and the per-step maps of each block.

    Attributes:
        name: ``"none"``, ``"torques"`` or ``"reduced"`` (the one in use: ``"reduced"`` falls
            back to ``"torques"`` where the object is not a root body of constant inertia).
        nz: the number of core variables; ``n_qdd`` of them are accelerations (all of
            ``qdd``, or the arms' only with ``"reduced"``), then ``tau`` (``"none"``), then ``lam``.
        lam: the slice of ``lam`` in ``z``; ``tau``: the slice of ``tau`` (``"none"`` only).
        n_dyn: how many dynamics rows stay equalities.
    """

    def __init__(self, name: str, assembly: Assembly, ctx: StepContext) -> None:
        if name not in ELIMINATIONS:
            raise UnknownNameError("elimination", name, ELIMINATIONS)
        nv, na, nc = assembly.nv, assembly.n_actuated, assembly.n_constraints
        nu = nv - na
        self.Minv_u: Array | None = None
        if name == "reduced":
            self.Minv_u = object_inverse_inertia(assembly)
            if self.Minv_u is None and nu > 0:
                name = "torques"
        self.name = name
        self.nv, self.na, self.nc, self.nu = nv, na, nc, nu
        self.reduced = name == "reduced" and nu > 0
        self.full = name == "none"
        self.n_qdd = na if self.reduced else nv
        off_lam = self.n_qdd + (na if self.full else 0)
        self.tau = slice(self.n_qdd, self.n_qdd + na) if self.full else slice(0, 0)
        self.lam = slice(off_lam, off_lam + nc)
        self.nz = off_lam + nc
        self.n_dyn = nv if self.full else (0 if self.reduced else nu)
        self.ctx = ctx
        # per-step maps (views into the context's fixed memory where possible)
        M, h, J = ctx.M, ctx.h, ctx.J
        self.K = np.zeros((nu, nc))
        self.k0 = np.zeros(nu)
        self._Minv = np.zeros((nu, nu)) if self.Minv_u is None else self.Minv_u
        self._neg_Minv = -self._Minv
        self.M_a = M[:na, : self.n_qdd]
        self.h_a = h[:na]
        self.J_aT = J[:, :na].T
        self.M_u, self.h_u, self.J_u = M[na:], h[na:], J[:, na:]

    def update(self) -> None:
        """The maps at the context's current state (``K``, ``k0`` for ``"reduced"``)."""
        if self.reduced:
            np.dot(self._Minv, self.J_u.T, out=self.K)
            np.dot(self._neg_Minv, self.h_u, out=self.k0)

    # ------------------------------------------------------------------ rows on each block
    def qdd_rows(self, L: Array, A: Array, b: Array, *, object_only: bool = False) -> None:
        """Write rows ``L qdd`` (``L`` is ``k x nv``) into ``A`` (``k x nz``, zero elsewhere) and shift ``b``."""
        if not self.reduced:
            A[:, : self.nv] = L
            return
        na = self.na
        Lu = L[:, na:]
        if not object_only:
            A[:, :na] = L[:, :na]
        A[:, self.lam] = Lu @ self.K
        b -= Lu @ self.k0

    def qdd_columns(self, cols: NDArray[np.intp]) -> NDArray[np.intp] | None:
        """The columns of ``z`` that hold ``qdd[cols]`` one to one, or ``None`` when they are not all there."""
        if cols.size and int(cols.max()) < self.n_qdd:
            return cols
        return None

    def tau_rows(self, L: Array | None, A: Array, b: Array) -> None:
        """Write rows ``L tau`` (``L=None``: the identity) into ``A`` (zero elsewhere) and shift ``b``."""
        if self.full:
            if L is None:
                A[:, self.tau] = np.eye(self.na)
            else:
                A[:, self.tau] = L
            return
        nq = self.n_qdd
        if L is None:
            A[:, :nq] = self.M_a
            np.negative(self.J_aT, out=A[:, self.lam])
            b -= self.h_a
            return
        A[:, :nq] = L @ self.M_a
        A[:, self.lam] = L @ self.J_aT
        np.negative(A[:, self.lam], out=A[:, self.lam])
        b -= L @ self.h_a

    def tau_map(self) -> tuple[Array, Array]:
        """``(T_z, t_0)`` with ``tau = T_z z + t_0`` (a new array each call)."""
        T = np.zeros((self.na, self.nz))
        t0 = np.zeros(self.na)
        self.tau_rows(None, T, t0)
        return T, -t0

    def dynamics_rows(self, A: Array, b: Array) -> None:
        """The dynamics rows that stay equalities (``n_dyn`` rows, zero elsewhere in ``A``)."""
        if self.full:
            A[:, : self.nv] = self.ctx.M
            A[:, self.tau] = -np.eye(self.nv, self.na)
            np.negative(self.ctx.J.T, out=A[:, self.lam])
            np.negative(self.ctx.h, out=b)
        elif not self.reduced and self.nu:
            A[:, : self.nv] = self.M_u
            np.negative(self.J_u.T, out=A[:, self.lam])
            np.negative(self.h_u, out=b)

    # ------------------------------------------------------------------ decoding
    def decode(self, z: Array) -> tuple[Array, Array, Array]:
        """``(qdd, tau, lam)`` from the core variables ``z`` (new arrays)."""
        lam = z[self.lam]
        if self.reduced:
            qdd_u = self.K @ lam
            qdd_u += self.k0
            qdd = np.concatenate((z[: self.na], qdd_u))
        else:
            qdd = z[: self.nv]
        if self.full:
            tau = z[self.tau]
        else:
            tau = self.M_a @ z[: self.n_qdd]
            tau += self.h_a
            tau -= self.J_aT @ lam
        return qdd, tau, lam
