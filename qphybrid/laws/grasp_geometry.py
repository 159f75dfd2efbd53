r"""The grasp geometry of the Part III laws: ``Q_s`` and the differentiable basis ``S`` of its null space (eq 28).

:class:`GraspGeometry` stacks an assembly's grasps in arm order (the laws' order),
:func:`internal_force_basis` gives the basis ``S`` that :mod:`formulations.cooperative` uses,
for any number of joints, and :func:`stack_wrenches` reads measured wrenches into that order.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import cast

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from formulations._checks import as_vector
from formulations._linalg import cho_substitute, cholesky, product_upper
from formulations.assembly import Assembly, ConstraintBlock
from formulations.errors import ParameterError, ShapeError, UnknownNameError
from formulations.grasp import grasp_matrix, null_space
from formulations.jit import kernel
from qphybrid.context import StepContext

__all__ = ["GraspGeometry", "internal_force_basis", "measured_wrenches", "stack_wrenches"]

Vector = NDArray[np.float64]
Matrix = NDArray[np.float64]


def internal_force_basis(r: Matrix, kinds: Sequence[str], planar: bool, S_ref: Matrix | None = None) -> Matrix:
    """The basis ``S`` of the null space of ``Q_s`` (seed Part III eq 28) of :mod:`formulations.cooperative`.

    - all welds: ``S = [[-Q(r_2 - r_1) ... -Q(r_v - r_1)], [I, 0, ...], ..., [0, ..., I]]``,
      so ``f_cl`` are the internal parts of the wrenches of arms 2..v (arm 1 balances them);
    - two planar point grasps: ``S = [-u; u]``, ``u`` the unit vector from grasp 1 to grasp 2
      (``f_cl > 0`` pulls the grasps apart);
    - otherwise ``S = (I - Q^+ Q) S_ref`` with ``S_ref`` taken at a reference configuration.

    ``r`` holds the offsets ``r_i = p_i - p_c`` in arm order.  The basis is the one whose
    coordinates the laws' ``f_cl_d`` use; it is differentiable in time (the seed leaves the
    choice open, line 2160) and defined for any number of arm joints.
    """
    kinds = tuple(kinds)
    if all(k == "weld" for k in kinds):
        d_o = 3 if planar else 6
        n = d_o * len(kinds)
        S = np.zeros((n, n - d_o))
        _fill_weld_basis(r, S)
        return S
    if planar and kinds == ("point", "point"):
        delta = r[1] - r[0]
        u = delta / float(np.linalg.norm(delta))
        return np.r_[-u, u][:, None]
    Q = grasp_matrix(r, list(kinds))
    n = Q.shape[1]
    if S_ref is None:
        raise ParameterError(
            f"grasps {kinds}: the internal-force basis needs a reference (S_ref = null_space(Q_s) at a reference "
            "configuration; pass reference_q=)"
        )
    return np.asarray((np.eye(n) - Q.T @ np.linalg.solve(Q @ Q.T, Q)) @ S_ref, dtype=np.float64)


@kernel
def _fill_weld_basis(r: Matrix, S: Matrix) -> None:
    """:func:`internal_force_basis` for all-weld grasps into the zeroed ``S`` (seed Part III eq 28), compiled.

    ``S = [[-Q(r_2 - r_1) ... -Q(r_v - r_1)], [I, 0, ...], ..., [0, ..., I]]`` with ``Q(d)`` the
    weld block of :func:`~formulations.grasp.grasp_matrix` at offset ``d``: spatial
    ``[[I3, 0], [skew(d), I3]]``, planar ``[[1, 0, 0], [0, 1, 0], [-d_y, d_x, 1]]``.
    """
    v, dim = r.shape
    d_o = 6 if dim == 3 else 3
    n = d_o * v
    for k in range(1, v):
        c = (k - 1) * d_o
        for i in range(d_o):
            S[i, c + i] = -1.0
        dx = r[k, 0] - r[0, 0]
        dy = r[k, 1] - r[0, 1]
        if dim == 3:
            dz = r[k, 2] - r[0, 2]
            S[3, c + 1] = dz  # -skew(d)
            S[3, c + 2] = -dy
            S[4, c] = -dz
            S[4, c + 2] = dx
            S[5, c] = dy
            S[5, c + 1] = -dx
        else:
            S[2, c] = dy
            S[2, c + 1] = -dx
    for i in range(n - d_o):
        S[d_o + i, i] = 1.0


def _arm_order_blocks(assembly: Assembly) -> list[ConstraintBlock]:
    order = {a.name: k for k, a in enumerate(assembly.arms)}
    return sorted(
        (b for b in assembly.constraint_blocks if b.kind != "surface"),
        key=lambda b: order[assembly.grasps[b.entry].arm],
    )


class GraspGeometry:
    """``Q_s``, ``S`` and the wrench stacking of an assembly's grasps, in arm order (as the Part III laws).

    ``reference_q`` fixes ``S_ref`` for grasp sets without an explicit basis
    (:func:`internal_force_basis`).  :attr:`arms` is the arm order of the stacked wrenches;
    :attr:`to_qp` permutes a stacked vector from arm order to the assembly's constraint
    order (the order of :class:`~qphybrid.qp.HybridQP`'s grasp rows).
    """

    def __init__(self, assembly: Assembly, reference_q: ArrayLike | None = None) -> None:
        if assembly.obj is None or not assembly.grasps:
            raise ParameterError("GraspGeometry needs an assembly with an object and grasps")
        self.assembly = assembly
        self.planar = assembly.planar
        self.blocks = _arm_order_blocks(assembly)
        self.arms = tuple(assembly.grasps[b.entry].arm for b in self.blocks)
        self.kinds = [b.kind for b in self.blocks]
        self.d_g = [int(b.selection.size) for b in self.blocks]
        self.n_rows = sum(self.d_g)
        # arm-order position of each constraint-order grasp row
        start, k = {}, 0
        for b, d in zip(self.blocks, self.d_g, strict=True):
            start[b.name] = k
            k += d
        qp_order = [b for b in assembly.constraint_blocks if b.kind != "surface"]
        #: per arm-order grasp, its position among the constraint-order grasps (``r_arm = r[from_constraint]``)
        self.from_constraint = np.array([qp_order.index(b) for b in self.blocks], dtype=np.intp)
        self.to_qp = np.concatenate(
            [np.arange(start[b.name], start[b.name] + b.selection.size) for b in qp_order]
        ).astype(np.intp)
        self.S_ref: Matrix | None = None
        if not (all(k == "weld" for k in self.kinds) or (self.planar and self.kinds == ["point", "point"])):
            if reference_q is None:
                raise ParameterError(
                    f"grasps {self.kinds}: the internal-force basis needs reference_q= (S_ref = null_space(Q_s) there)"
                )
            r_ref = self.offsets(assembly.create_data(), as_vector(reference_q, assembly.nq, "reference_q"))
            self.S_ref = null_space(grasp_matrix(r_ref, self.kinds))

    def offsets(self, data: pin.Data, q: Vector | None = None) -> Matrix:
        """``r_i = p_i - p_c`` in arm order; computes the frame placements first if ``q`` is given."""
        asm = self.assembly
        if q is not None:
            pin.framesForwardKinematics(asm.model, data, q)
        p_c = data.oMf[asm.object_frame].translation
        r = np.array([data.oMf[b.frame_a].translation - p_c for b in self.blocks])
        return r[:, :2] if self.planar else r

    def matrices(self, r: Matrix) -> tuple[Matrix, Matrix]:
        """``(Q_s, S)`` at the offsets ``r`` (arm order)."""
        return grasp_matrix(r, self.kinds), internal_force_basis(r, self.kinds, self.planar, self.S_ref)


def stack_wrenches(geometry: GraspGeometry, wrenches: Mapping[str, ArrayLike] | ArrayLike) -> Vector:
    """``F_s`` in arm order from a mapping arm -> wrench (e.g. the plant's ``last_grasp_wrenches``) or a stack.

    Each grasp keeps its constrained components (``[force; torque]`` 6-D, planar
    ``[f_x, f_y, tau_z]``; a point grasp its force), as :func:`qphybrid.laws.stack_grasp_wrenches`.
    """
    if isinstance(wrenches, Mapping):
        try:  # the common case: float64 vectors of the full size (the plant's), all finite
            parts = [cast(Vector, wrenches[arm])[:d] for arm, d in zip(geometry.arms, geometry.d_g, strict=True)]
            F = np.concatenate(parts)
            if F.dtype == np.float64 and F.shape == (geometry.n_rows,) and math.isfinite(F @ F):
                return F
        except (KeyError, TypeError, ValueError, IndexError):
            pass  # the checks below name what is wrong
        out = []
        full = 3 if geometry.planar else 6
        for arm, d in zip(geometry.arms, geometry.d_g, strict=True):
            if arm not in wrenches:
                raise UnknownNameError("arm in the grasp wrenches", arm, list(wrenches))
            w = np.atleast_1d(np.asarray(wrenches[arm], dtype=float))
            if w.shape not in ((full,), (d,)):
                raise ShapeError(f"the wrench of arm {arm!r} must have shape ({full},) or ({d},), got {w.shape}")
            out.append(as_vector(w[:d], d, f"wrench of arm {arm!r}"))
        return np.concatenate(out)
    return as_vector(wrenches, geometry.n_rows, "grasp wrenches (stacked in arm order)")


def measured_wrenches(geometry: GraspGeometry, m: StepContext, who: str) -> Vector:
    """The step's measured ``F_s`` in arm order, its internal part in the controller's metric.

    With a load-sharing metric other than Moore-Penrose (``m.internal_metric``), the wrenches are
    re-split as ``Q^+ Q F_s + P_W F_s`` (``P_W`` the metric's internal projector): the law then
    measures the internal force in the metric's sense, and its force loop does not undo the
    metric's split (``docs/qp.md``, "Load sharing").  Identity for ``"pinv"``.
    """
    Fs = stack_wrenches(geometry, m.measured_wrenches(who))
    if m.internal_metric is None:
        return Fs
    to_qp = geometry.to_qp
    out = np.empty_like(Fs)
    if _resplit(Fs, to_qp, m.grasp_matrix, m.generalized_inverse(m.internal_metric), out):
        return out
    Fq = Fs[to_qp]  # Q Q^T not numerically positive definite: through the context's matrices
    F_o = m.grasp_matrix @ Fq  # Q^+ Q F + P_W F = F + (Q^+ - Q_W^+) Q F
    Fq += m.generalized_inverse(None) @ F_o
    Fq -= m.generalized_inverse(m.internal_metric) @ F_o
    out[to_qp] = Fq
    return out


@kernel
def _resplit(Fs: Vector, to_qp: NDArray[np.intp], Q: Matrix, QWp: Matrix, out: Vector) -> bool:
    """``out[to_qp] = F + (Q^+ - Q_W^+) Q F`` with ``F = Fs[to_qp]``, i.e. ``Q^+ Q F + P_W F`` (compiled).

    The re-split of :func:`measured_wrenches` (``docs/qp.md``, "Load sharing"; seed Part III
    eq 28): ``Q^+ F_o = Q^T (Q Q^T)^-1 F_o`` (Moore-Penrose) through a Cholesky of the ``k x k``
    ``Q Q^T``, never formed as a matrix; ``Q_W^+`` is the metric's (the context's).  Returns
    False, ``out`` unwritten, when ``Q Q^T`` is not numerically positive definite.
    """
    k, n = Q.shape
    F = np.empty(n)
    for i in range(n):
        F[i] = Fs[to_qp[i]]
    F_o = np.zeros(k)
    for i in range(k):
        acc = 0.0
        for j in range(n):
            acc += Q[i, j] * F[j]
        F_o[i] = acc
    L, ok = cholesky(product_upper(Q, Q.T))  # Q Q^T
    if not ok:
        return False
    y = F_o.copy()
    cho_substitute(L, y)  # (Q Q^T)^-1 F_o
    for i in range(n):
        a = 0.0  # (Q^T y)_i = (Q^+ F_o)_i
        b = 0.0  # (Q_W^+ F_o)_i
        for j in range(k):
            a += Q[j, i] * y[j]
            b += QWp[i, j] * F_o[j]
        out[to_qp[i]] = (F[i] + a) - b
    return True
