"""Small validators of the per-step QP's inputs (:mod:`qphybrid.qp`, :mod:`qphybrid.tasks`, :mod:`qphybrid.command`).

Vectors, weights, row selections, torque limits and states, checked on the
per-step path: the common, valid input takes a cheap path (e.g. :func:`_vec`,
:func:`_states`), anything else the full checks, which raise with the message.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formulations._checks import as_vector
from formulations.errors import NonFiniteError, ParameterError, ShapeError
from formulations.jit import kernel

Array = NDArray[np.float64]
IntArray = NDArray[np.intp]
_T = TypeVar("_T")


def trusted(cls: type[_T], **fields: Any) -> _T:
    """Build a frozen dataclass without its checks (its ``__init__``/``__post_init__``).

    Only for values the library made and checked itself, on the per-step path (a law's
    targets, the QP's solution); every field must be given.
    """
    obj = object.__new__(cls)
    obj.__dict__.update(fields)
    return obj


#: A NamedTuple from its fields in order, ``new_tuple(Cls, (a, b, ...))``, without its keyword
#: ``__new__`` (a Python function): for the records the library builds on the per-step path,
#: every field given.
new_tuple = tuple.__new__


def _vec(value: ArrayLike, name: str) -> Array:
    """A finite float 1-D vector (the fast path of :func:`formulations._checks.as_vector`, same errors)."""
    arr = np.asarray(value, dtype=float) if type(value) is not np.ndarray or value.dtype != np.float64 else value
    if arr.ndim != 1 or not math.isfinite(arr @ arr):
        return as_vector(value, None, name)  # raises with the message (or accepts a huge but finite vector)
    return arr


def _weight(value: float | ArrayLike, name: str) -> float | Array:
    """A non-negative finite scalar, or a non-negative finite 1-D vector (one weight per row)."""
    if type(value) is float or type(value) is int:
        w = float(value)
        if not (math.isfinite(w) and w >= 0):
            raise ParameterError(f"{name} must be a finite number >= 0, got {value!r}")
        return w
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        w = float(arr)
        if not np.isfinite(w) or w < 0:
            raise ParameterError(f"{name} must be a finite number >= 0, got {value!r}")
        return w
    vec = as_vector(arr, None, name)
    if np.any(vec < 0):
        raise ParameterError(f"{name} must be >= 0, got {vec.tolist()}")
    return vec


def _rows_spec(rows: Sequence[int] | ArrayLike | None, dim: int, name: str) -> IntArray | Array | None:
    """``None``, a unique index vector into ``range(dim)``, or a ``(k, dim)`` selection matrix."""
    if rows is None:
        return None
    if type(rows) is tuple and rows and all(type(r) is int for r in rows):  # the common case, without numpy checks
        if len(set(rows)) == len(rows) and min(rows) >= 0 and max(rows) < dim:
            return np.array(rows, dtype=np.intp)
        raise ParameterError(f"{name}: rows must be distinct integers in 0..{dim - 1}, got {list(rows)}")
    arr = np.asarray(rows)
    if arr.ndim == 1:
        if arr.size == 0 or not np.issubdtype(arr.dtype, np.integer):
            raise ParameterError(f"{name}: rows must be a non-empty sequence of integers in 0..{dim - 1}, got {rows!r}")
        idx = arr.astype(np.intp)
        if np.any(idx < 0) or np.any(idx >= dim) or np.unique(idx).size != idx.size:
            raise ParameterError(f"{name}: rows must be distinct integers in 0..{dim - 1}, got {idx.tolist()}")
        return idx
    mat = np.asarray(rows, dtype=float)
    if mat.ndim != 2 or mat.shape[1] != dim or mat.shape[0] == 0 or not np.all(np.isfinite(mat)):
        raise ShapeError(f"{name}: a selection matrix must be finite with shape (k, {dim}), got shape {mat.shape}")
    return mat


def _check_weight_size(w: float | Array, k: int, name: str) -> None:
    if isinstance(w, np.ndarray) and w.shape != (k,):
        raise ShapeError(f"{name} has {w.shape[0]} entries but the task has {k} rows")


def _opt_vector(value: ArrayLike | None, name: str) -> Array | None:
    return None if value is None else _vec(value, name)


def _state(x: ArrayLike, n: int, name: str) -> Array:
    arr = np.asarray(x, dtype=float)
    if arr.shape != (n,):
        raise ShapeError(f"{name} must have shape ({n},), got shape {arr.shape}")
    if not math.isfinite(arr @ arr) and not np.isfinite(arr).all():  # the dot is inf/nan iff an entry is (or overflows)
        raise NonFiniteError(f"{name} contains NaN or inf at indices {np.flatnonzero(~np.isfinite(arr)).tolist()}")
    return arr


@kernel
def _finite_pair(a: Array, b: Array) -> bool:
    """Every entry of the vectors ``a`` and ``b`` is finite (compiled: one pass, no temporaries)."""
    ok = True
    for i in range(a.shape[0]):
        ok = ok and math.isfinite(a[i])
    for i in range(b.shape[0]):
        ok = ok and math.isfinite(b[i])
    return ok


def _states(q: ArrayLike, v: ArrayLike, nq: int, nv: int) -> tuple[Array, Array]:
    qa = np.asarray(q, dtype=float)
    va = np.asarray(v, dtype=float)
    if qa.shape != (nq,) or va.shape != (nv,) or not _finite_pair(qa, va):
        return _state(qa, nq, "q"), _state(va, nv, "v")  # the slow path names the offending value
    return qa, va


def _sized(vec: Array, n: int, name: str) -> Array:
    if vec.shape != (n,):
        raise ShapeError(f"{name} must have {n} entries here, got {vec.shape[0]}")
    return vec
