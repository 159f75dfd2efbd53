"""Grasp matrix, object dynamics and load distribution of seed Part III (eqs 7-9, 12-15, 27, 28).

Conventions (``docs/conventions.md``):

- A wrench is ``[force; torque]``, a twist ``[linear; angular]``, both in the world frame.
- A grasp offset ``r_i = p_i - p_c`` runs from the object's centre of mass (CoM) to grasp ``i``.
- ``Q_i`` maps arm ``i``'s wrench on the object (about ``p_i``) to the wrench about the CoM;
  ``Q_s = [Q_1 ... Q_v]`` and ``F_o = Q_s F_s`` (seed eq 15).  ``Q_i^T`` maps the object twist to
  the grasp-point twist, ``v_i = Q_i^T v_o`` (seed eqs 7, 9).
- Planar problems use the wrench ``[f_x, f_y, tau_z]`` and the twist ``[v_x, v_y, omega_z]``.

Sign corrections to the seed (each also stated where it matters):

- Eq 8 writes ``Q_i = [[E, 0], [-D_i(R d), E]]`` and eq 13b ``n_o = sum(n_c - R d x f_c)``.  With
  ``d`` running from the CoM to the grasp this sign is wrong: the moment of a force ``f`` applied
  at ``r`` about the CoM is ``+r x f``.  We use ``+skew(r_i)``.  (The same sign error in eq 7 would
  give ``v_i = v_o + r x omega`` instead of the correct ``v_o + omega x r``.)
- Eq 12a writes ``m r'' + m g = f_o`` with ``g = [0, 0, -9.8]``, which has gravity pushing the
  object up.  The balance is ``m r'' = f_o + m g``, so ``G_o = -m g`` in eq 14.
- Eq 8's remark that ``Q_i`` is "positive-definite" is meaningless for a non-symmetric matrix;
  ``Q_i`` (weld) is unimodular (``det Q_i = 1``), hence nonsingular.

Load distribution always names its metric (``"pinv"``, ``"inertia"``, ``"weighted"``); see
:func:`distribute`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import LinAlgError, cho_factor, cho_solve

from formulations._checks import as_matrix, as_spd, as_vector, finite, positive, real_array
from formulations._linalg import cho_substitute, cholesky, product_upper
from formulations.errors import NonFiniteError, ParameterError, ShapeError, SingularGraspError, UnknownNameError
from formulations.jit import kernel

Array = NDArray[np.float64]
IntArray = NDArray[np.intp]

METRICS: Final[tuple[str, ...]] = ("pinv", "inertia", "weighted")
GRASP_KINDS: Final[tuple[str, ...]] = ("weld", "point")
GRAVITY_3D: Final[tuple[float, float, float]] = (0.0, 0.0, -9.81)
GRAVITY_2D: Final[tuple[float, float]] = (0.0, -9.81)


# --------------------------------------------------------------------------- grasp matrix


def _as_offsets(offsets: ArrayLike) -> Array:
    """Offsets as a finite ``(v, 3)`` or ``(v, 2)`` float array (a single 1-D offset is one grasp)."""
    if (
        type(offsets) is np.ndarray
        and offsets.dtype == np.float64
        and offsets.ndim == 2
        and offsets.shape[1] in (2, 3)
        and offsets.shape[0] >= 1
        and math.isfinite(float(np.sum(offsets)))
    ):
        return offsets  # the common, valid input (an infinite or NaN entry makes the sum non-finite)
    arr = real_array(offsets, "offsets", "(v, 3) or (v, 2) array")
    if arr.ndim == 1 and arr.shape[0] in (2, 3):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] not in (2, 3) or arr.shape[0] < 1:
        raise ShapeError(f"offsets must have shape (v, 3) or (v, 2) with v >= 1, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise NonFiniteError(f"offsets contain NaN or inf: {arr.tolist()}")
    return arr


def _as_kinds(kinds: Sequence[str] | None, v: int) -> tuple[str, ...]:
    if kinds is None:
        return ("weld",) * v
    if isinstance(kinds, str):
        kinds = [kinds] * v
    out = tuple(kinds)
    if len(out) != v:
        raise ShapeError(f"kinds must have one entry per grasp ({v}), got {len(out)}: {out!r}")
    for k in out:
        if k not in GRASP_KINDS:
            raise UnknownNameError("grasp kind", k, GRASP_KINDS)
    return out


def _block_sizes(kinds: tuple[str, ...], dim: int) -> list[int]:
    """Columns of each Q_i: spatial weld 6, point 3; planar weld 3, point 2."""
    weld, point = (6, 3) if dim == 3 else (3, 2)
    return [weld if k == "weld" else point for k in kinds]


def grasp_matrix(offsets: ArrayLike, kinds: Sequence[str] | None = None) -> Array:
    """Grasp matrix ``Q_s = [Q_1 ... Q_v]`` of seed Part III eqs 8, 9 and 15 (sign corrected).

    ``F_o = Q_s F_s`` (eq 15) maps the stacked arm wrenches on the object, each about its grasp
    point ``p_i`` and in the world frame, to the resultant wrench about the CoM.  By virtual work,
    ``Q_s^T`` maps the object twist to the grasp-point twists, ``v_i = Q_i^T v_o`` (eqs 7, 9).

    Blocks, with ``r_i = p_i - p_c`` (world frame, CoM to grasp ``i``):

    - spatial weld (6-D) grasp: ``Q_i = [[I3, 0], [skew(r_i), I3]]``, 6 x 6;
    - spatial point grasp (force only): ``Q_i = [[I3], [skew(r_i)]]``, 6 x 3;
    - planar weld grasp, wrench ``[f_x, f_y, tau_z]``: ``Q_i = [[1, 0, 0], [0, 1, 0], [-r_y, r_x, 1]]``;
    - planar point grasp: ``Q_i = [[1, 0], [0, 1], [-r_y, r_x]]``.

    Sign: the seed's eq 8 writes ``-D_i(R d)`` and eq 13b writes ``n_o = sum(n_c - R d x f_c)``.
    With ``d`` running from the CoM to the grasp that sign is wrong (the moment of ``f`` applied at
    ``r`` about the CoM is ``+r x f``), so we use ``+skew(r_i)``.

    Args:
        offsets: ``(v, 3)`` (spatial) or ``(v, 2)`` (planar) offsets ``r_i``; a single 1-D offset
            is read as one grasp.
        kinds: optional per-grasp ``"weld"`` (default) or ``"point"`` (a single string applies to
            every grasp).

    Returns:
        ``Q_s`` of shape ``(6, sum n_i)`` (spatial) or ``(3, sum n_i)`` (planar), with ``n_i`` the
        block widths above (e.g. ``(6, 6v)`` for ``v`` welds).

    Raises:
        ShapeError: offsets not ``(v, 3)``/``(v, 2)``, or ``kinds`` of the wrong length.
        NonFiniteError: offsets contain NaN or inf.
        UnknownNameError: a kind other than ``"weld"``/``"point"``.
    """
    r = _as_offsets(offsets)
    v = r.shape[0]
    return grasp_matrix_unchecked(r, _as_kinds(kinds, v))


def grasp_matrix_unchecked(r: Array, kinds: tuple[str, ...]) -> Array:
    """:func:`grasp_matrix` without its checks: ``r`` a finite float ``(v, 3)``/``(v, 2)`` array, ``kinds`` a tuple.

    For the per-step path, where the offsets come from the model's own kinematics (one compiled
    call, :func:`_fill_grasp_matrix`).
    """
    shape, weld = _grasp_layout(kinds, r.shape[1])
    Q = np.zeros(shape)
    _fill_grasp_matrix(r, weld, Q)
    return Q


@functools.lru_cache(maxsize=64)
def _grasp_layout(kinds: tuple[str, ...], dim: int) -> tuple[tuple[int, int], NDArray[np.bool_]]:
    """The shape of ``Q_s`` for these grasps and ``kinds[i] == "weld"`` per grasp (read-only)."""
    weld = np.array([k == "weld" for k in kinds], dtype=np.bool_)
    weld.flags.writeable = False
    return (6 if dim == 3 else 3, sum(_block_sizes(kinds, dim))), weld


@kernel
def _fill_grasp_matrix(r: Array, weld: NDArray[np.bool_], Q: Array) -> None:
    """The entries of ``Q_s = [Q_1 ... Q_v]`` (:func:`grasp_matrix`; seed Part III eqs 8, 9, 15, sign corrected).

    ``Q`` comes zeroed, of the shape of :func:`_grasp_layout`.  Spatial block at column ``c``:
    ``Q[0:3, c:c+3] = I3`` and ``Q[3:6, c:c+3] = skew(r_i)`` (``-z, y`` in row 3, ``z, -x`` in
    row 4, ``-y, x`` in row 5), plus ``Q[3:6, c+3:c+6] = I3`` for a weld; planar:
    ``Q[0:2, c:c+2] = I2``, ``-r_y, r_x`` in row 2, plus ``Q[2, c+2] = 1`` for a weld.
    """
    v, dim = r.shape
    c = 0
    for i in range(v):
        if dim == 3:
            x, y, z = r[i, 0], r[i, 1], r[i, 2]
            Q[0, c] = 1.0
            Q[1, c + 1] = 1.0
            Q[2, c + 2] = 1.0
            Q[3, c + 1] = -z
            Q[3, c + 2] = y
            Q[4, c] = z
            Q[4, c + 2] = -x
            Q[5, c] = -y
            Q[5, c + 1] = x
            if weld[i]:
                Q[3, c + 3] = 1.0
                Q[4, c + 4] = 1.0
                Q[5, c + 5] = 1.0
                c += 6
            else:
                c += 3
        else:
            Q[0, c] = 1.0
            Q[1, c + 1] = 1.0
            Q[2, c] = -r[i, 1]
            Q[2, c + 1] = r[i, 0]
            if weld[i]:
                Q[2, c + 2] = 1.0
                c += 3
            else:
                c += 2


@kernel
def _generalized_inverse_kernel(Q: Array, W_inv: Array, out: Array) -> bool:
    """``out = Q_W^+ = W^-1 Q^T (Q W^-1 Q^T)^-1`` (seed Part III eq 28), compiled.

    ``W_inv`` of shape ``(0, 0)`` stands for the identity (Moore-Penrose, ``Q^T (Q Q^T)^-1``).
    ``X = W^-1 Q^T``, then ``A = Q X`` (``k x k``) is factored ``A = L L^T`` and
    ``Q_W^+ = X A^-1`` solved row by row.  Returns False when a pivot of the Cholesky is not
    positive (``A`` not numerically positive definite; ``out`` is then garbage and the caller
    takes another way).
    """
    k, n = Q.shape
    X = out  # W^-1 Q^T, solved in place
    if W_inv.shape[0] == 0:
        for i in range(n):
            for j in range(k):
                X[i, j] = Q[j, i]
    else:
        for i in range(n):
            for j in range(k):
                acc = 0.0
                for m in range(n):
                    acc += W_inv[i, m] * Q[j, m]
                X[i, j] = acc
    L, ok = cholesky(product_upper(Q, X))  # A = Q X, symmetric
    if not ok:
        return False
    for row in range(n):  # out[row] = A^-1 X[row] (A symmetric)
        cho_substitute(L, out[row])
    return True


def generalized_inverse_unchecked(Q: Array, W_inv: Array | None = None) -> Array:
    """``Q_W^+ = W^-1 Q^T (Q W^-1 Q^T)^-1`` from ``W_inv = W^-1`` (None: Moore-Penrose), without checks.

    The per-step path (seed Part III eq 28): ``Q`` a finite grasp matrix, ``W_inv`` SPD of
    matching size.  One compiled call (:func:`_generalized_inverse_kernel`); when ``Q W^-1 Q^T``
    is not numerically positive definite, a dense solve (:func:`numpy.linalg.solve`, which
    raises ``LinAlgError`` for a singular one).
    """
    Qp = np.empty((Q.shape[1], Q.shape[0]))
    if _generalized_inverse_kernel(Q, _IDENTITY if W_inv is None else W_inv, Qp):
        return Qp
    X = Q.T if W_inv is None else W_inv @ Q.T
    return np.asarray(np.linalg.solve(Q @ X, X.T).T, dtype=float)


@kernel
def _fill_internal_projector(Qp: Array, Q: Array, P: Array) -> None:
    """``P = I - Q^+ Q_s``, the internal part of stacked wrenches for the generalized inverse ``Q^+`` (eq 28)."""
    n, k = Qp.shape
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for m in range(k):
                acc += Qp[i, m] * Q[m, j]
            P[i, j] = (1.0 if i == j else 0.0) - acc


def internal_projector_unchecked(Qp: Array, Q: Array) -> Array:
    """``P = I - Q^+ Q_s`` from ``Q^+`` (``n x k``) and ``Q_s`` (``k x n``), without checks (seed Part III eq 28).

    ``Q P = 0`` and ``P f = f`` for an internal ``f``; one compiled call.
    """
    P = np.empty((Qp.shape[0], Qp.shape[0]))
    _fill_internal_projector(Qp, Q, P)
    return P


_IDENTITY = np.zeros((0, 0))  # W_inv of _generalized_inverse_kernel: the identity


# --------------------------------------------------------------------------- rank and null space


def _as_grasp(Q: ArrayLike) -> Array:
    return as_matrix(Q, (None, None), "Q")


def _rank_or_raise(s: NDArray[np.floating], rows: int, rtol: float) -> int:
    """Numerical rank from the singular values ``s``; raise unless it equals ``rows``."""
    tol = rtol * (float(s[0]) if s.size else 0.0)
    rank = int(np.count_nonzero(s > tol))
    if rank < rows:
        raise SingularGraspError(
            f"grasp matrix Q is not full row rank: rank {rank} < {rows} rows "
            f"(singular values {np.array2string(s, precision=3)}, tolerance {tol:.3e}); "
            "no load distribution exists for every object wrench"
        )
    return rank


def null_space(Q: ArrayLike, rtol: float = 1e-10) -> Array:
    """Orthonormal basis ``S`` of the null space of ``Q`` (seed Part III eq 28), via the SVD.

    ``Q S = 0`` and ``S^T S = I``.  ``S f`` are the internal (squeezing) wrenches of seed eq 28:
    they produce no resultant about the CoM.  For ``v`` weld grasps ``S`` is ``6v x (6v - 6)``;
    in general ``n x (n - rank Q)`` with ``n`` the number of columns of ``Q``.

    Args:
        Q: grasp matrix, shape ``(k, n)`` with ``k <= n`` (``k = 6`` spatial, ``3`` planar).
        rtol: singular values below ``rtol * s_max`` count as zero.

    Returns:
        ``S`` of shape ``(n, n - k)``.

    Raises:
        ShapeError: ``Q`` is not a 2-D numeric array.
        NonFiniteError: ``Q`` contains NaN or inf.
        SingularGraspError: ``Q`` is not full row rank (the message gives the rank and the
            singular values).
    """
    A = _as_grasp(Q)
    _, s, Vt = np.linalg.svd(A, full_matrices=True)
    rank = _rank_or_raise(s, A.shape[0], rtol)
    return np.ascontiguousarray(Vt[rank:].T)


# --------------------------------------------------------------------------- load distribution


def _check_metric(metric: str) -> None:
    if metric not in METRICS:
        raise UnknownNameError("metric", metric, METRICS)


def _solve(Q: Array, rhs: Array, metric: str, M: ArrayLike | None, W: ArrayLike | None, rtol: float = 1e-10) -> Array:
    """``Q^+ rhs`` for the generalized inverse of ``metric``; ``rhs`` is ``(k,)`` or ``(k, p)``."""
    k, n = Q.shape
    if metric == "pinv":
        U, s, Vt = np.linalg.svd(Q, full_matrices=False)
        _rank_or_raise(s, k, rtol)
        coef = U.T @ rhs
        coef = coef / (s if coef.ndim == 1 else s[:, None])
        out: Array = Vt.T @ coef
        return out
    _rank_or_raise(np.linalg.svd(Q, compute_uv=False), k, rtol)
    if metric == "inertia":
        if M is None:
            raise ParameterError(
                'metric "inertia" requires M, the (n x n) virtual grasp inertia (see virtual_inertia()); got M=None'
            )
        Mm = as_spd(M, n, "M")
        X = Mm @ Q.T  # M Q^T
    else:  # weighted
        if W is None:
            raise ParameterError('metric "weighted" requires W, an SPD (n x n) weight; got W=None')
        Wm = as_spd(W, n, "W")
        X = cho_solve(cho_factor(Wm, check_finite=False), Q.T, check_finite=False)  # W^-1 Q^T
    try:
        A = cho_factor(Q @ X, check_finite=False)
    except LinAlgError as exc:  # only reachable through round-off near the rank tolerance
        raise SingularGraspError(f"Q X is not positive definite for metric {metric!r} (Q nearly singular)") from exc
    out = X @ cho_solve(A, rhs, check_finite=False)
    return out


def _prepare(Q: ArrayLike, vec: ArrayLike, name: str, axis: int, metric: str) -> tuple[Array, Array]:
    _check_metric(metric)
    A = _as_grasp(Q)
    x = as_vector(vec, A.shape[axis], name)
    return A, x


def distribute(
    wrench: ArrayLike,
    Q: ArrayLike,
    metric: str = "pinv",
    M: ArrayLike | None = None,
    W: ArrayLike | None = None,
) -> Array:
    """Particular solution ``F_s = Q^+ F_o`` of seed Part III eq 28 (``Q_s F_s = F_o``, eqs 15, 27).

    The general solution is ``F_s = Q^+ F_o + S f`` with ``S = null_space(Q)``.  The generalized
    inverse ``Q^+`` is named by ``metric``:

    - ``"pinv"``: Moore-Penrose, ``Q^T (Q Q^T)^-1 F_o`` (computed through the SVD).  It minimizes
      ``sum |f_i|^2 + |tau_i|^2``, which adds newtons to newton-metres: the result is NOT invariant
      to the length unit, nor to the choice of reference point (the CoM).  This is the seed's
      choice (eq 28); its "manipulation forces" can squeeze the object.
    - ``"inertia"``: Erhart & Hirche, ``Q_M^+ = M Q^T (Q M Q^T)^-1`` with ``M`` the block-diagonal
      virtual grasp inertia (SPD ``n x n``, see :func:`virtual_inertia`).  It is the wrench split a
      rigid assembly of virtual bodies ``M_i`` at the grasps would need for the same acceleration.
      The result is free of internal stress: its internal force in the sense of Erhart & Hirche,
      "Internal force analysis and load distribution for cooperative multi-robot manipulation",
      IEEE T-RO 2015, is zero.  It is invariant to the length unit when ``M`` is built from
      physical masses and inertias (``J_i`` scales as mass x length^2), and equivariant under a
      rotation of the scene when ``M`` is rotated with it.  It is the minimizer of
      ``F^T M^-1 F`` subject to ``Q F = F_o``.
    - ``"weighted"``: minimizes ``F^T W F`` subject to ``Q F = F_o``:
      ``Q_W^+ = W^-1 Q^T (Q W^-1 Q^T)^-1`` (``W`` SPD, ``n x n``).

    Args:
        wrench: ``F_o``, shape ``(k,)`` (``k = 6`` spatial ``[f; tau]``, ``3`` planar), about the CoM.
        Q: grasp matrix, shape ``(k, n)`` (see :func:`grasp_matrix`).
        metric: ``"pinv"``, ``"inertia"`` or ``"weighted"``.
        M: virtual grasp inertia, required for ``"inertia"``, else ignored.
        W: weight, required for ``"weighted"``, else ignored.

    Returns:
        ``F_s``, shape ``(n,)``, with ``Q F_s = wrench``.

    Raises:
        UnknownNameError: unknown ``metric`` (the message lists the choices).
        ShapeError: ``Q`` not 2-D, or ``wrench``/``M``/``W`` of the wrong shape.
        NonFiniteError: NaN or inf in an input.
        ParameterError: ``M`` (``"inertia"``) or ``W`` (``"weighted"``) missing.
        NotSPDError: ``M`` or ``W`` not symmetric positive definite.
        SingularGraspError: ``Q`` not full row rank.
    """
    A, w = _prepare(Q, wrench, "wrench", 0, metric)
    return _solve(A, w, metric, M, W)


def generalized_inverse(
    Q: ArrayLike, metric: str = "pinv", M: ArrayLike | None = None, W: ArrayLike | None = None
) -> Array:
    """The matrix ``Q^+`` of ``metric`` (seed Part III eq 28), so that ``distribute(w) == Q^+ @ w``.

    See :func:`distribute` for the metrics.  Prefer :func:`distribute` for a single wrench; this
    is for building a QP's load-sharing term or the projector ``I - Q^+ Q``.

    Args:
        Q: grasp matrix, shape ``(k, n)``.
        metric, M, W: as in :func:`distribute`.

    Returns:
        ``Q^+`` of shape ``(n, k)``, with ``Q Q^+ = I_k``.

    Raises:
        The same as :func:`distribute`.
    """
    _check_metric(metric)
    A = _as_grasp(Q)
    return _solve(A, np.eye(A.shape[0]), metric, M, W)


def internal_force(
    F_s: ArrayLike,
    Q: ArrayLike,
    metric: str = "pinv",
    M: ArrayLike | None = None,
    W: ArrayLike | None = None,
) -> Array:
    """Internal (null-space) part ``(I - Q^+ Q) F_s`` of stacked arm wrenches (seed Part III eq 28).

    ``Q^+`` is the generalized inverse of ``metric`` (see :func:`distribute`), so the split of
    ``F_s`` into manipulating and internal parts depends on the metric: a metric's own
    :func:`distribute` result has zero internal force, and any null-space wrench ``S f`` is its
    own internal force in every metric.  With ``"inertia"`` this is the internal force of Erhart &
    Hirche (IEEE T-RO 2015).  ``Q @ internal_force(...) == 0``.

    Args:
        F_s: stacked arm wrenches, shape ``(n,)``.
        Q: grasp matrix, shape ``(k, n)``.
        metric, M, W: as in :func:`distribute`.

    Returns:
        The internal wrenches, shape ``(n,)``.

    Raises:
        The same as :func:`distribute` (``ShapeError`` if ``F_s`` is not ``(n,)``).
    """
    A, F = _prepare(Q, F_s, "F_s", 1, metric)
    return F - _solve(A, A @ F, metric, M, W)


def virtual_inertia(
    offsets: ArrayLike,
    masses: ArrayLike,
    inertias: ArrayLike | Sequence[ArrayLike | None] | None = None,
    kinds: Sequence[str] | None = None,
) -> Array:
    """Block-diagonal virtual grasp inertia ``M`` for the ``"inertia"`` metric (Erhart & Hirche).

    ``M = blockdiag(M_1 ... M_v)`` with, for a spatial weld grasp, ``M_i = diag(m_i I3, J_i)``
    where ``J_i`` is a rotational inertia about the grasp point, in the world frame; a point grasp
    has ``M_i = m_i I3`` (planar: ``diag(m_i, m_i, J_i)`` and ``m_i I2``).  The blocks line up with
    the columns of ``grasp_matrix(offsets, kinds)`` (seed Part III eqs 8, 9), so
    ``distribute(w, Q, "inertia", M=M)`` is the wrench split a rigid assembly of virtual bodies
    ``M_i`` at the grasps needs to follow the object's acceleration: ``Q M Q^T`` is that
    assembly's spatial inertia about the CoM.

    Choices (document-level, since Erhart & Hirche leave ``m_i`` and ``J_i`` to the user):

    - ``masses``: one scalar (all grasps equal) or one per grasp, each > 0.  Only their ratios
      matter.  A pure force on the object is split as ``m_i / sum m`` with no grasp torques
      exactly when the virtual centre of mass is the CoM, ``sum m_i r_i = 0``; equal masses
      satisfy this when the CoM is the centroid of the grasp points.
    - default ``J_i = m_i rho^2 I`` with ``rho^2 = sum m_j |r_j|^2 / sum m_j``, the mass-weighted
      mean square grasp offset.  This scales as mass x length^2 (so the result is unit invariant),
      is isotropic (so the result rotates with the scene), and gives the wrist torques a share of
      an object torque comparable to that of the force couples.  If every offset is zero the
      length scale is undefined and ``rho = 1`` (one length unit) is used.
    - ``inertias``: override, one entry per grasp: a ``(3, 3)`` SPD matrix (or a scalar ``j``
      meaning ``j I3``) for spatial welds, a positive scalar for planar welds; entries for point
      grasps are ignored (may be None).

    Args:
        offsets: ``(v, 3)`` or ``(v, 2)`` grasp offsets ``r_i`` (CoM to grasp, world frame).
        masses: scalar or ``(v,)`` virtual masses.
        inertias: optional per-grasp rotational inertias (see above).
        kinds: optional per-grasp ``"weld"``/``"point"``, as in :func:`grasp_matrix`.

    Returns:
        ``M`` of shape ``(n, n)``, ``n`` the number of columns of the matching grasp matrix.

    Raises:
        ShapeError: wrong shapes or counts of offsets, masses, inertias or kinds.
        ParameterError: a mass or scalar inertia <= 0.
        NotSPDError: a ``(3, 3)`` inertia not SPD.
        UnknownNameError: unknown grasp kind.
    """
    r = _as_offsets(offsets)
    v, dim = r.shape
    ks = _as_kinds(kinds, v)
    m_arr = real_array(masses, "masses")
    if m_arr.ndim == 0:
        m_arr = np.full(v, float(m_arr))
    m = as_vector(m_arr, v, "masses")
    for i, mi in enumerate(m):
        positive(mi, f"masses[{i}]")
    if inertias is None:
        rho2 = float(m @ np.einsum("ij,ij->i", r, r) / m.sum())
        if rho2 <= 0.0:
            rho2 = 1.0
        J_list: list[object] = [m[i] * rho2 for i in range(v)]
    else:
        J_list = list(inertias)  # type: ignore[arg-type]
        if len(J_list) != v:
            raise ShapeError(f"inertias must have one entry per grasp ({v}), got {len(J_list)}")
    sizes = _block_sizes(ks, dim)
    n = sum(sizes)
    M = np.zeros((n, n))
    lin = 3 if dim == 3 else 2
    col = 0
    for i, (k, size) in enumerate(zip(ks, sizes, strict=True)):
        M[col : col + lin, col : col + lin] = m[i] * np.eye(lin)
        if k == "weld":
            Ji = J_list[i]
            if Ji is None:
                raise ShapeError(f"inertias[{i}] is None but grasp {i} is a weld")
            Jarr = np.asarray(Ji, dtype=float)
            if dim == 3:
                if Jarr.ndim == 0:
                    J3 = positive(float(Jarr), f"inertias[{i}]") * np.eye(3)
                else:
                    J3 = as_spd(Jarr, 3, f"inertias[{i}]")
                M[col + 3 : col + 6, col + 3 : col + 6] = J3
            else:
                if Jarr.ndim != 0:
                    raise ShapeError(f"planar inertias[{i}] must be a scalar, got shape {Jarr.shape}")
                M[col + 2, col + 2] = positive(float(Jarr), f"inertias[{i}]")
        col += size
    return M


# --------------------------------------------------------------------------- object dynamics


def _is_scalar(x: ArrayLike) -> bool:
    return bool(np.ndim(x) == 0)


def _as_scalar(x: ArrayLike, name: str) -> float:
    """A finite float from a scalar (ShapeError for arrays, NonFiniteError for NaN/inf)."""
    if not _is_scalar(x):
        raise ShapeError(f"planar {name} must be a scalar, got shape {np.shape(x)}")
    return finite(x, name)  # type: ignore[arg-type]


def _check_rotation(R: ArrayLike, dim: int) -> Array:
    Rm = as_matrix(R, (dim, dim), "R")
    if not np.allclose(Rm.T @ Rm, np.eye(dim), atol=1e-9) or np.linalg.det(Rm) <= 0.0:
        raise ParameterError(f"R must be a rotation matrix (orthonormal, det +1), got {Rm.tolist()}")
    return Rm


def object_dynamics_terms(
    mass: float,
    inertia_body: ArrayLike,
    R: ArrayLike,
    omega: ArrayLike,
    gravity: ArrayLike | None = None,
) -> tuple[Array, Array, Array]:
    """``(M_o, C_o, G_o)`` of the object model ``M_o v_o' + C_o v_o + G_o = F_o`` (seed Part III eq 14).

    Spatial (``inertia_body`` a ``(3, 3)`` matrix about the CoM in the object frame, ``R`` the
    object's orientation in the world, ``omega`` its angular velocity, world frame)::

        M_o = blockdiag(m I3, R I R^T)                      (6 x 6, SPD; eq 14, Property 1)
        C_o = [[0, 0], [0, skew(omega) R I R^T]]            (6 x 6; M_o' - 2 C_o is skew, Property 2)
        G_o = [-m g; 0]                                     (6,)

    Planar (``inertia_body`` a positive scalar ``I_zz``; ``R`` a scalar angle or a ``(2, 2)``
    rotation, validated but not needed; ``omega`` a scalar): ``M_o = diag(m, m, I_zz)``,
    ``C_o = 0`` (3 x 3) and ``G_o = [-m g; 0]`` (3,).

    Sign: seed eqs 12a and 14 write ``m r'' + m g = f_o`` and ``G_o = [m g; 0]`` with
    ``g = [0, 0, -9.8]``, which has gravity pushing the object up.  The balance is
    ``m r'' = f_o + m g``, so ``G_o = -m g`` (for ``g = (0, 0, -9.81)``, ``G_o = (0, 0, +9.81 m, 0, 0, 0)``).

    Args:
        mass: object mass ``m > 0``.
        inertia_body: ``(3, 3)`` SPD rotational inertia about the CoM, object frame (or planar scalar).
        R: ``(3, 3)`` rotation object -> world (planar: angle or ``(2, 2)``).
        omega: ``(3,)`` world-frame angular velocity (planar: scalar).
        gravity: gravitational acceleration, default ``(0, 0, -9.81)`` (planar ``(0, -9.81)``).

    Returns:
        ``(M_o, C_o, G_o)`` with shapes ``(6, 6), (6, 6), (6,)`` (planar ``(3, 3), (3, 3), (3,)``).

    Raises:
        ShapeError: wrong shapes.  ParameterError: mass/planar inertia <= 0, or ``R`` not a rotation.
        NotSPDError: ``inertia_body`` not SPD.  NonFiniteError: NaN or inf.
    """
    m = positive(mass, "mass")
    if _is_scalar(inertia_body):
        Izz = positive(float(np.asarray(inertia_body)), "inertia_body")
        if _is_scalar(R):
            _as_scalar(R, "R")
        else:
            _check_rotation(R, 2)
        _as_scalar(omega, "omega")
        g = as_vector(GRAVITY_2D if gravity is None else gravity, 2, "gravity")
        M_o = np.diag([m, m, Izz])
        return M_o, np.zeros((3, 3)), np.array([-m * g[0], -m * g[1], 0.0])
    Ib = as_spd(inertia_body, 3, "inertia_body")
    Rm = _check_rotation(R, 3)
    w = as_vector(omega, 3, "omega")
    g = as_vector(GRAVITY_3D if gravity is None else gravity, 3, "gravity")
    Iw = Rm @ Ib @ Rm.T
    M_o = np.zeros((6, 6))
    M_o[:3, :3] = m * np.eye(3)
    M_o[3:, 3:] = Iw
    C_o = np.zeros((6, 6))
    wx, wy, wz = w
    C_o[3:, 3:] = np.array([[0.0, -wz, wy], [wz, 0.0, -wx], [-wy, wx, 0.0]]) @ Iw
    G_o = np.concatenate([-m * g, np.zeros(3)])
    return M_o, C_o, G_o


def object_wrench(
    mass: float,
    inertia_world: ArrayLike,
    acceleration: ArrayLike,
    omega: ArrayLike,
    gravity: ArrayLike | None = None,
    environment_wrench: ArrayLike | None = None,
) -> Array:
    """Wrench ``F_o`` the arms must supply about the CoM for a desired acceleration (seed Part III eqs 12-14, 27).

    Spatial::

        F_o = M_o a + [0; omega x (I_w omega)] - [m g; 0] - environment_wrench

    with ``a = [a_lin; alpha]`` (world frame, CoM), ``M_o = blockdiag(m I3, I_w)``.
    ``environment_wrench`` is the wrench the environment applies on the object about the CoM (in
    seed eq 22 it is ``-J_f^T lambda``, so eq 27 is ``F_o = M_o v_o' + C_o v_o + G_o + J_f^T lambda``).

    Planar, chosen when ``inertia_world`` is a scalar ``I_zz``: ``acceleration = [a_x, a_y, alpha_z]``,
    ``omega`` a scalar (no gyroscopic term in the plane), gravity 2-D (default ``(0, -9.81)``),
    wrench ``[f_x, f_y, tau_z]``.

    Sign: seed eq 12a writes ``m r'' + m g = f_o`` with ``g = [0, 0, -9.8]``, which has gravity
    pushing upward; the correct balance is ``m r'' = f_o + m g``, i.e. ``G_o = -m g``.  A static
    hold therefore needs ``F_o = [-m g; 0]``, an upward force ``+9.81 m``.

    Args:
        mass: ``m > 0``.
        inertia_world: ``(3, 3)`` SPD inertia about the CoM in the world frame (``R I R^T``), or a
            positive scalar ``I_zz`` (planar).
        acceleration: ``(6,)`` ``[a_lin; alpha]`` (planar ``(3,)``).
        omega: ``(3,)`` world angular velocity (planar scalar).
        gravity: default ``(0, 0, -9.81)`` (planar ``(0, -9.81)``).
        environment_wrench: optional ``(6,)`` (planar ``(3,)``) wrench of the environment on the
            object about the CoM.

    Returns:
        ``F_o``, shape ``(6,)`` (planar ``(3,)``).

    Raises:
        ShapeError: wrong shapes.  ParameterError: mass or planar inertia <= 0.
        NotSPDError: ``inertia_world`` not SPD.  NonFiniteError: NaN or inf.
    """
    m = positive(mass, "mass")
    if _is_scalar(inertia_world):
        Izz = positive(float(np.asarray(inertia_world)), "inertia_world")
        a = as_vector(acceleration, 3, "acceleration")
        _as_scalar(omega, "omega")
        g = as_vector(GRAVITY_2D if gravity is None else gravity, 2, "gravity")
        F = np.array([m * (a[0] - g[0]), m * (a[1] - g[1]), Izz * a[2]])
        if environment_wrench is not None:
            F -= as_vector(environment_wrench, 3, "environment_wrench")
        return F
    Iw = as_spd(inertia_world, 3, "inertia_world")
    a = as_vector(acceleration, 6, "acceleration")
    w = as_vector(omega, 3, "omega")
    g = as_vector(GRAVITY_3D if gravity is None else gravity, 3, "gravity")
    F = np.empty(6)
    F[:3] = m * (a[:3] - g)
    F[3:] = Iw @ a[3:] + np.cross(w, Iw @ w)
    if environment_wrench is not None:
        F -= as_vector(environment_wrench, 6, "environment_wrench")
    return F


__all__ = [
    "GRASP_KINDS",
    "METRICS",
    "distribute",
    "generalized_inverse",
    "grasp_matrix",
    "internal_force",
    "null_space",
    "object_dynamics_terms",
    "object_wrench",
    "virtual_inertia",
]
