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

from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from formulations.assembly import Assembly
from formulations.errors import ShapeError, UnknownNameError
from formulations.jit import kernel
from qphybrid.context import StepContext

Array = NDArray[np.float64]

#: The eliminations, fastest first.
ELIMINATIONS: tuple[str, ...] = ("reduced", "torques", "none")

__all__ = ["ELIMINATIONS", "Elimination", "object_inverse_inertia"]

_NO_L = np.zeros((0, 0))  # the L of _tau_rows when identity=True


@kernel
def _object_maps(Minv: Array, J_u: Array, h_u: Array, K: Array, k0: Array) -> None:
    """``K = M_uu^-1 J_u^T`` and ``k0 = -M_uu^-1 h_u`` into ``K``, ``k0`` (compiled): ``qdd_u = K lam + k0``.

    The object rows of the dynamics (seed Part III eq 24) solved for the object's accelerations
    (``docs/qp.md``, "Elimination").
    """
    nu, nc = K.shape
    for i in range(nu):
        for c in range(nc):
            acc = 0.0
            for j in range(nu):
                acc += Minv[i, j] * J_u[c, j]
            K[i, c] = acc
        acc = 0.0
        for j in range(nu):
            acc += Minv[i, j] * h_u[j]
        k0[i] = -acc


@kernel
def _qdd_rows_reduced(L: Array, K: Array, k0: Array, A: Array, b: Array, lam0: int, object_only: bool) -> None:
    """Rows ``L qdd`` with ``qdd = [z_arms; K lam + k0]`` (compiled): ``A = [L_a, L_u K]``, ``b -= L_u k0``.

    ``docs/qp.md``, "Elimination".  ``L`` is ``k x nv``, its first ``n_a = nv - nu`` columns the
    arms'; ``object_only``: ``L_a = 0`` (those columns of ``A`` are left as they are).  The
    products go through BLAS, as NumPy's: the reduced problems of :mod:`qphybrid.reduction` are
    sensitive to their round-off (a millimetre scene's Hessian must come out the identity to 1e-9).
    """
    k = L.shape[0]
    nu, nc = K.shape
    na = L.shape[1] - nu
    if k == 0:
        return
    Lu = np.ascontiguousarray(L[:, na:])
    s = np.dot(Lu, k0)
    LK = np.dot(Lu, K) if nc else np.zeros((k, 0))
    for i in range(k):
        if not object_only:
            for j in range(na):
                A[i, j] = L[i, j]
        for c in range(nc):
            A[i, lam0 + c] = LK[i, c]
        b[i] -= s[i]


@kernel
def _qdd_rows_from(
    L: Array, K: Array, k0: Array, A: Array, b: Array, lam0: int, object_only: bool, rhs: Array, sign: float
) -> None:
    """``b = sign * rhs``, then :func:`_qdd_rows_reduced` (compiled, one call; ``sign`` is 1 or -1)."""
    for i in range(b.shape[0]):
        b[i] = sign * rhs[i]
    _qdd_rows_reduced(L, K, k0, A, b, lam0, object_only)


@kernel
def _tau_rows(L: Array, identity: bool, M_a: Array, J_aT: Array, h_a: Array, A: Array, b: Array, lam0: int) -> None:
    """Rows ``L tau`` with ``tau = M_a qdd + h_a - J_a^T lam`` (compiled): ``A = [L M_a, -L J_a^T]``, ``b -= L h_a``.

    The actuated rows of the dynamics (seed Part II eq 9a, Part III eq 24; ``docs/qp.md``,
    "Elimination").  ``identity``: ``L = I`` (``L`` is not read).  ``qdd`` is the first
    ``M_a.shape[1]`` columns of ``z``.
    """
    na, nq = M_a.shape
    nc = J_aT.shape[1]
    if identity:
        for i in range(na):
            for j in range(nq):
                A[i, j] = M_a[i, j]
            for c in range(nc):
                A[i, lam0 + c] = -J_aT[i, c]
            b[i] -= h_a[i]
        return
    for i in range(L.shape[0]):
        for j in range(nq):
            acc = 0.0
            for r in range(na):
                acc += L[i, r] * M_a[r, j]
            A[i, j] = acc
        for c in range(nc):
            acc = 0.0
            for r in range(na):
                acc += L[i, r] * J_aT[r, c]
            A[i, lam0 + c] = -acc
        acc = 0.0
        for r in range(na):
            acc += L[i, r] * h_a[r]
        b[i] -= acc


@kernel
def _tau_box_rows(
    M_a: Array, J_aT: Array, h_a: Array, A: Array, lam0: int, lo: Array, hi: Array, hl: Array, h: Array
) -> None:
    """The hard rows ``lo <= tau <= hi`` through ``tau = M_a qdd + h_a - J_a^T lam`` (compiled).

    :func:`_tau_rows` with ``L = I`` and its shift ``-h_a``, then the sides ``hl = lo - h_a``,
    ``h = hi - h_a`` (:meth:`qphybrid.assembler.Writer.ineq_tau`, the torque box; ``docs/qp.md``,
    "Elimination"), each as the two-step formula computes it.
    """
    na, nq = M_a.shape
    nc = J_aT.shape[1]
    for i in range(na):
        for j in range(nq):
            A[i, j] = M_a[i, j]
        for c in range(nc):
            A[i, lam0 + c] = -J_aT[i, c]
        shift = 0.0
        shift -= h_a[i]
        hl[i] = lo[i] + shift
        h[i] = hi[i] + shift


@kernel
def _decode(
    z: Array, M_a: Array, h_a: Array, J_aT: Array, K: Array, k0: Array, lam0: int, reduced: bool
) -> tuple[Array, Array]:
    """``(qdd, tau)`` from ``z`` (compiled): ``tau = M_a z_qdd + h_a - J_a^T lam``; ``reduced``:
    ``qdd = [z_arms; K lam + k0]``, else ``qdd`` is empty (it is ``z[:nv]``).

    ``qdd = Q_z z + q_0``, ``tau = T_z z + t_0`` of ``docs/qp.md``, "Elimination" (new arrays).
    """
    na = M_a.shape[0]
    qdd = np.empty(na + K.shape[0] if reduced else 0)
    if reduced:
        _reduced_qdd_into(z, K, k0, lam0, qdd)
    tau = np.empty(na)
    _tau_into(z, M_a, h_a, J_aT, lam0, tau)
    return qdd, tau


@kernel
def _reduced_qdd_into(z: Array, K: Array, k0: Array, lam0: int, qdd: Array) -> None:
    """``qdd = [z_arms; K lam + k0]`` into ``qdd`` (compiled; :func:`_decode` and :func:`_decode_step`)."""
    nu, nc = K.shape
    na = qdd.shape[0] - nu
    for i in range(na):
        qdd[i] = z[i]
    for i in range(nu):
        acc = 0.0
        for c in range(nc):
            acc += K[i, c] * z[lam0 + c]
        qdd[na + i] = acc + k0[i]


@kernel
def _box_flags(x: Array, lo_t: Array, hi_t: Array, out: NDArray[np.int8]) -> int:
    """``-1`` where ``x_i <= lo_t_i`` (it wins), ``+1`` where ``x_i >= hi_t_i``, else 0, into ``out``; the number
    of non-zero flags (compiled: :attr:`qphybrid.command.Solution.limit_active`)."""
    n = 0
    for i in range(x.shape[0]):
        f = 0
        if x[i] <= lo_t[i]:
            f = -1
        elif x[i] >= hi_t[i]:
            f = 1
        out[i] = f
        n += f != 0
    return n


@kernel
def _bound_flags(a: Array, vx: NDArray[np.intp], lo_t: Array, hi_t: Array, out: NDArray[np.int8]) -> int:
    """``+1`` where ``a[vx_k] >= hi_t_k``, ``-1`` where ``a[vx_k] <= lo_t_k`` (both: 0), else 0, into ``out``; the
    number of non-zero flags (compiled: :meth:`qphybrid.terms.JointLimitBounds.active`)."""
    n = 0
    for k in range(vx.shape[0]):
        x = a[vx[k]]
        f = (1 if x >= hi_t[k] else 0) - (1 if x <= lo_t[k] else 0)
        out[k] = f
        n += f != 0
    return n


@kernel
def _tau_into(z: Array, M_a: Array, h_a: Array, J_aT: Array, lam0: int, tau: Array) -> None:
    """``tau = M_a z_qdd + h_a - J_a^T lam`` into ``tau`` (compiled; :func:`_decode` and :func:`_decode_step`)."""
    na, nq = M_a.shape
    nc = J_aT.shape[1]
    for i in range(na):
        acc = 0.0
        for j in range(nq):
            acc += M_a[i, j] * z[j]
        lam_part = 0.0
        for c in range(nc):
            lam_part += J_aT[i, c] * z[lam0 + c]
        tau[i] = (acc + h_a[i]) - lam_part


@kernel
def _decode_step(
    z: Array,
    M_a: Array,
    h_a: Array,
    J_aT: Array,
    K: Array,
    k0: Array,
    lam0: int,
    reduced: bool,
    box: Array,
    vx: NDArray[np.intp],
    jl: Array,
    out: Array,
    flags: NDArray[np.int8],
    s0: int,
    s1: int,
) -> tuple[int, int, float]:
    """:func:`_decode` into ``out = [qdd (nv); tau]``, and the flags of the bounds the solution is at (compiled).

    ``qdd`` is ``z[:nv]`` unless ``reduced``.  ``flags = [torque (n_act); joint limits]``: ``-1``
    where ``tau_i <= box[0, i]`` (it wins), ``+1`` where ``tau_i >= box[1, i]``; ``+1`` where
    ``qdd[vx_k] >= jl[3, k]``, ``-1`` where ``qdd[vx_k] <= jl[2, k]`` (both: 0); else 0 (the
    thresholds of :attr:`qphybrid.command.Solution.limit_active` and
    :meth:`qphybrid.terms.JointLimitBounds.active`).  Returns the number of non-zero flags of each,
    and the largest of ``z[s0:s1]`` (the slacks; 0 when there are none), the first of equal ones as
    Python's ``max``.
    """
    na = M_a.shape[0]
    nv = out.shape[0] - na
    if reduced:
        _reduced_qdd_into(z, K, k0, lam0, out[:nv])
    else:
        for i in range(nv):
            out[i] = z[i]
    _tau_into(z, M_a, h_a, J_aT, lam0, out[nv:])
    n_tau = _box_flags(out[nv:], box[0], box[1], flags[:na])
    n_jl = _bound_flags(out[:nv], vx, jl[2], jl[3], flags[na:])
    best = 0.0
    if s1 > s0:
        best = float(z[s0])
        for i in range(s0 + 1, s1):
            if z[i] > best:
                best = float(z[i])
    return n_tau, n_jl, best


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
        self.M_a = M[:na, : self.n_qdd]
        self.h_a = h[:na]
        self.J_aT = J[:, :na].T
        self.M_u, self.h_u, self.J_u = M[na:], h[na:], J[:, na:]
        #: the shapes of rows already checked to fit (:meth:`_check_rows`): the same shapes every step
        self._fits: set[tuple[Any, ...]] = set()

    def update(self) -> None:
        """The maps at the context's current state (``K``, ``k0`` for ``"reduced"``)."""
        if self.reduced:
            _object_maps(self._Minv, self.J_u, self.h_u, self.K, self.k0)

    # ------------------------------------------------------------------ rows on each block
    def qdd_rows(self, L: Array, A: Array, b: Array, *, object_only: bool = False) -> None:
        """Write rows ``L qdd`` (``L`` is ``k x nv``) into ``A`` (``k x nz``, zero elsewhere) and shift ``b``."""
        if not self.reduced:
            A[:, : self.nv] = L
            return
        key = (L.shape, A.shape, b.shape)
        if key not in self._fits:
            self._check_rows(L, self.nv, A, b)
            self._fit(key)
        _qdd_rows_reduced(L, self.K, self.k0, A, b, self.lam.start, object_only)

    def qdd_rows_from(
        self, L: Array, A: Array, b: Array, rhs: Array, sign: float, *, object_only: bool = False
    ) -> None:
        """:meth:`qdd_rows` with ``b = sign * rhs`` written first (``sign``: 1 or -1; ``rhs`` has ``b``'s shape)."""
        if self.reduced:  # one compiled call once the shapes passed the checks
            key = (L.shape, A.shape, b.shape, rhs.shape, rhs.dtype)
            if key not in self._fits and rhs.shape == b.shape and rhs.dtype == np.float64:
                self._check_rows(L, self.nv, A, b)
                self._fit(key)
            if key in self._fits:
                _qdd_rows_from(L, self.K, self.k0, A, b, self.lam.start, object_only, rhs, sign)
                return
        if sign < 0:  # as NumPy assigns it (broadcast, cast)
            np.negative(rhs, out=b)
        else:
            b[:] = rhs
        self.qdd_rows(L, A, b, object_only=object_only)

    def _check_rows(self, L: Array | None, width: int, A: Array, b: Array) -> None:
        """The kernels do not check their bounds: a term's rows must fit (as NumPy's products would insist)."""
        k = A.shape[0] if L is None else L.shape[0]
        if (L is not None and L.shape[1] != width) or A.shape[0] != k or A.shape[1] < self.nz or b.shape != (k,):
            shape = None if L is None else L.shape
            raise ShapeError(f"rows L {shape} do not fit A {A.shape}, b {b.shape} (L needs {width} columns)")

    def _fit(self, key: tuple[Any, ...]) -> None:
        """Remember shapes that passed the checks (a step's rows have the same shapes as the last step's)."""
        if len(self._fits) > 256:
            self._fits.clear()
        self._fits.add(key)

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
        self._check_rows(L, self.na, A, b)
        if L is None and A.shape[0] != self.na:
            raise ShapeError(f"the identity rows on tau need {self.na} rows, A has {A.shape[0]}")
        _tau_rows(_NO_L if L is None else L, L is None, self.M_a, self.J_aT, self.h_a, A, b, self.lam.start)

    def tau_box(self, A: Array, lo: Array, hi: Array, hl: Array, h: Array) -> None:
        """Hard rows ``lo <= tau <= hi`` on every actuated joint: ``A`` as :meth:`tau_rows` (``L = I``), sides shifted.

        ``A`` must be zero outside the columns written (as the rows of a layout are); ``lo``, ``hi``,
        ``hl``, ``h`` are ``n_act`` float vectors.  The sides are ``lo + shift``, ``hi + shift`` with
        the shift of :meth:`tau_rows` (``-h_a``; none when ``tau`` is a variable).
        """
        if self.full:
            A[:, self.tau] = np.eye(self.na)
            np.add(lo, 0.0, out=hl)
            np.add(hi, 0.0, out=h)
            return
        key = (A.shape, lo.shape, hi.shape, hl.shape, h.shape)
        if key not in self._fits:
            self._check_rows(None, self.na, A, h)
            if A.shape[0] != self.na or lo.shape != hl.shape or hi.shape != hl.shape or h.shape != hl.shape:
                raise ShapeError(f"the identity rows on tau need {self.na} rows and sides, A has {A.shape[0]}")
            self._fit(key)
        _tau_box_rows(self.M_a, self.J_aT, self.h_a, A, self.lam.start, lo, hi, hl, h)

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
        if self.full:
            return z[: self.nv], z[self.tau], lam
        qdd, tau = _decode(z, self.M_a, self.h_a, self.J_aT, self.K, self.k0, self.lam.start, self.reduced)
        return (qdd if self.reduced else z[: self.nv]), tau, lam
