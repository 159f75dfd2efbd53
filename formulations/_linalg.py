"""Small dense solves on the per-step path, compiled (numpy's and scipy's wrappers cost more than the work).

Above :data:`COMPILED_UP_TO` unknowns LAPACK's ``dposv`` (through scipy) is as fast or faster.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dposv

from formulations.jit import kernel

Array = NDArray[np.float64]

__all__ = ["COMPILED_UP_TO", "cho_substitute", "cholesky", "product_upper", "spd_solve"]

#: The largest ``A`` :func:`spd_solve` factors in its compiled loops (measured crossover with ``dposv``).
COMPILED_UP_TO = 12


def spd_solve(A: Array, B: Array) -> Array:
    """``A^-1 B`` for a symmetric positive definite ``A`` (Cholesky ``A = L L^T`` of its upper triangle).

    ``B`` is a vector or a matrix.  Falls back to :func:`numpy.linalg.solve` (an LU) when ``A``
    is not numerically positive definite, which raises ``LinAlgError`` for a singular ``A``.
    """
    n = A.shape[0]
    if n == 0:  # nothing to solve for (e.g. no internal forces with one grasp)
        return np.zeros(B.shape)
    if n > COMPILED_UP_TO:
        _, y, info = dposv(A, B)
        return np.asarray(y) if info == 0 else np.asarray(np.linalg.solve(A, B), dtype=float)
    x = np.array(B, dtype=np.float64)  # solved in place
    if not (_solve_vector(A, x) if x.ndim == 1 else _solve_matrix(A, x)):
        return np.asarray(np.linalg.solve(A, B), dtype=float)
    return x


@kernel
def product_upper(A: Array, B: Array) -> Array:
    """The upper triangle of ``A B`` (``k x k``, zero below), for a product known to be symmetric, e.g. the
    Gram matrix ``Q Q^T`` that :func:`cholesky` factors (it reads only that triangle)."""
    k, n = A.shape
    out = np.zeros((k, k))
    for i in range(k):
        for j in range(i, k):
            acc = 0.0
            for m in range(n):
                acc += A[i, m] * B[m, j]
            out[i, j] = acc
    return out


@kernel
def cholesky(A: Array) -> tuple[Array, bool]:
    """``(L, ok)``: ``L L^T = A`` from ``A``'s upper triangle (as LAPACK ``dpotrf`` with ``uplo="U"``).

    ``ok`` is False when a pivot is not positive (``A`` not numerically positive definite).
    """
    n = A.shape[0]
    L = np.zeros((n, n))
    for i in range(n):
        for j in range(i, n):
            L[j, i] = A[i, j]
    for j in range(n):
        d = L[j, j]
        for m in range(j):
            d -= L[j, m] * L[j, m]
        if not d > 0.0:
            return L, False
        d = np.sqrt(d)
        L[j, j] = d
        for i in range(j + 1, n):
            acc = L[i, j]
            for m in range(j):
                acc -= L[i, m] * L[j, m]
            L[i, j] = acc / d
    return L, True


@kernel
def cho_substitute(L: Array, x: Array) -> None:
    """``x <- (L L^T)^-1 x`` in place: ``L y = x``, then ``L^T x = y``."""
    n = L.shape[0]
    for i in range(n):
        acc = x[i]
        for m in range(i):
            acc -= L[i, m] * x[m]
        x[i] = acc / L[i, i]
    for i in range(n - 1, -1, -1):
        acc = x[i]
        for m in range(i + 1, n):
            acc -= L[m, i] * x[m]
        x[i] = acc / L[i, i]


@kernel
def _solve_vector(A: Array, x: Array) -> bool:
    """``x <- A^-1 x`` for a vector ``x`` (:func:`spd_solve`); False if ``A`` is not positive definite."""
    L, ok = cholesky(A)
    if ok:
        cho_substitute(L, x)
    return ok


@kernel
def _solve_matrix(A: Array, X: Array) -> bool:
    """``X <- A^-1 X`` for a matrix ``X``, column by column (:func:`spd_solve`); False as :func:`_solve_vector`."""
    L, ok = cholesky(A)
    if not ok:
        return False
    n, p = X.shape
    col = np.empty(n)
    for c in range(p):
        for i in range(n):
            col[i] = X[i, c]
        cho_substitute(L, col)
        for i in range(n):
            X[i, c] = col[i]
    return True
