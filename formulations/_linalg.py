"""Small dense solves on the per-step path, through LAPACK directly (numpy's wrappers cost more than the work)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dposv

Array = NDArray[np.float64]

__all__ = ["spd_solve"]


def spd_solve(A: Array, B: Array) -> Array:
    """``A^-1 B`` for a symmetric positive definite ``A`` (Cholesky, LAPACK ``dposv``).

    Falls back to :func:`numpy.linalg.solve` (an LU) when ``A`` is not numerically positive
    definite, which raises ``LinAlgError`` for a singular ``A``.
    """
    if A.shape[0] == 0:  # nothing to solve for (e.g. no internal forces with one grasp)
        return np.zeros(B.shape)
    _, x, info = dposv(A, B)
    if info != 0:
        return np.asarray(np.linalg.solve(A, B), dtype=float)
    return np.asarray(x)
