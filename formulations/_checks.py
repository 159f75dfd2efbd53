"""Small input validators used in constructors and public functions.

They turn bad input into typed errors that name the value, instead of
``assert`` (which ``python -O`` strips) or a numpy broadcasting traceback.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formulations.errors import NonFiniteError, NotSPDError, ParameterError, ShapeError

#: numpy dtype kinds accepted as real numbers: signed and unsigned integers, floats.
_REAL_KINDS = "iuf"


def real_array(value: ArrayLike, name: str, what: str = "array") -> NDArray[np.float64]:
    """``value`` as a float array, refusing what is not real numbers (:class:`ShapeError`).

    ``np.asarray(x, dtype=float)`` would read ``"1.5"`` as 1.5, drop the imaginary part of a
    complex number (with only a warning) and ``True`` as 1.0; here strings, complex numbers,
    booleans and objects are refused, naming the value.  Finiteness is the caller's check.
    """
    if type(value) is np.ndarray and value.dtype == np.float64:
        return value
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nesting
        raise ShapeError(f"{name} must be a real numeric {what}, got {value!r}") from exc
    if raw.dtype.kind not in _REAL_KINDS:
        kind = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "bytes", "O": "objects"}.get(
            raw.dtype.kind, f"dtype {raw.dtype}"
        )
        raise ShapeError(f"{name} must be a real numeric {what}, got {kind}: {value!r}")
    return np.asarray(raw, dtype=float)


def as_vector(value: ArrayLike, size: int | None, name: str) -> NDArray[np.float64]:
    """Return ``value`` as a finite float vector of length ``size`` (any length if None)."""
    if (
        type(value) is np.ndarray
        and value.dtype == np.float64
        and value.ndim == 1
        and (size is None or value.shape[0] == size)
        and math.isfinite(value @ value)  # inf or NaN iff an entry is (or on overflow: then the full check)
    ):
        return value
    arr = real_array(value, name, "vector")
    if arr.ndim != 1 or (size is not None and arr.shape[0] != size):
        want = f"({size},)" if size is not None else "a 1-D vector"
        raise ShapeError(f"{name} must have shape {want}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.isfinite(arr)).tolist()
        raise NonFiniteError(f"{name} contains NaN or inf at indices {bad}: {arr}")
    return arr


def as_matrix(value: ArrayLike, shape: tuple[int | None, int | None], name: str) -> NDArray[np.float64]:
    """Return ``value`` as a finite float matrix; ``None`` in ``shape`` means any size."""
    arr = real_array(value, name, "matrix")
    if arr.ndim != 2 or any(s is not None and s != a for s, a in zip(shape, arr.shape, strict=True)):
        want = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
        raise ShapeError(f"{name} must have shape {want}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise NonFiniteError(f"{name} contains NaN or inf")
    return arr


def as_spd(value: ArrayLike, size: int, name: str, *, allow_psd: bool = False) -> NDArray[np.float64]:
    """Return ``value`` as a symmetric positive-definite ``size x size`` matrix.

    ``allow_psd`` accepts positive semi-definite matrices (e.g. a point mass's
    rotational inertia, which is zero).
    """
    arr = as_matrix(value, (size, size), name)
    scale = max(1.0, float(np.max(np.abs(arr))))
    if not np.allclose(arr, arr.T, atol=1e-12 * scale, rtol=0.0):
        raise NotSPDError(f"{name} must be symmetric, got {arr.tolist()}")
    eig = np.linalg.eigvalsh(arr)
    lo = float(eig[0])
    if lo < -1e-12 * scale or (not allow_psd and lo <= 1e-14 * scale):
        kind = "positive semi-definite" if allow_psd else "positive definite"
        raise NotSPDError(f"{name} must be {kind}; its smallest eigenvalue is {lo:.3e} (matrix {arr.tolist()})")
    return arr


_FLOATS = (float, np.float64)


def finite(value: float, name: str) -> float:
    """Return ``value`` as a finite float (:class:`ShapeError` if not a number, :class:`NonFiniteError` if NaN/inf)."""
    if type(value) in _FLOATS and math.isfinite(value):  # the common case, on the per-step path
        return float(value)
    if isinstance(value, str | bytes | bool | np.bool_):
        raise ShapeError(f"{name} must be a number, got {value!r}")
    if np.iscomplexobj(value):
        raise ShapeError(f"{name} must be a real number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{name} must be a number, got {value!r}") from exc
    if not np.isfinite(x):
        raise NonFiniteError(f"{name} must be finite, got {x}")
    return x


def positive(value: float, name: str, *, strict: bool = True) -> float:
    """Return ``value`` as a float that is > 0 (or >= 0 when ``strict`` is False)."""
    x = finite(value, name)
    if x < 0.0 or (strict and x == 0.0):
        raise ParameterError(f"{name} must be {'> 0' if strict else '>= 0'}, got {x}")
    return x


def count(value: object, name: str) -> int:
    """Return ``value`` as a non-negative ``int`` (a Python or numpy integer; not a bool, float or string)."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise ParameterError(f"{name} must be a non-negative integer, got {value!r}")
    n = int(value)
    if n < 0:
        raise ParameterError(f"{name} must be a non-negative integer, got {n}")
    return n


def torque_limits(value: object, n: int, names: Sequence[str]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The torque box ``(lower, upper)`` [N m] of ``n`` joints named ``names``, from the one accepted form.

    - a scalar ``t >= 0``: ``-t <= tau_j <= t`` on every joint;
    - a sequence or 1-D array of ``n`` bounds ``t_j >= 0``: ``-t_j <= tau_j <= t_j`` (per joint,
      symmetric).  A tuple is a sequence like a list: ``(30., 40.)`` on a 2-joint arm is
      +-30 and +-40, never the box [30, 40];
    - an explicit box: a dict ``{"lower": ..., "upper": ...}`` (each a scalar or ``n`` values) or a
      ``2 x n`` array whose rows are ``lower`` and ``upper``, with ``lower <= upper``.

    A bound may be ``inf`` (no limit on that side); NaN, strings and complex numbers are refused.

    Raises:
        ShapeError: a value that is not real numbers, or of the wrong size.
        NonFiniteError: a NaN bound.
        ParameterError: a negative symmetric bound, ``lower > upper``, or a dict with other keys.
    """
    names = list(names)
    if len(names) != n:
        raise ShapeError(f"torque_limits: {len(names)} joint names given for {n} joints")

    def joints(mask: NDArray[np.bool_]) -> str:
        return ", ".join(repr(names[j]) for j in np.flatnonzero(mask))

    def bounds(raw: object, what: str) -> NDArray[np.float64]:
        arr = real_array(raw, what)  # type: ignore[arg-type]
        if arr.ndim == 0:
            arr = np.full(n, float(arr))
        if arr.shape != (n,):
            raise ShapeError(
                f"{what} must be a scalar or have shape ({n},) (one value per joint), got shape {arr.shape}"
            )
        if np.isnan(arr).any():
            raise NonFiniteError(f"{what} is NaN at joints {joints(np.isnan(arr))}: {arr.tolist()}")
        return arr

    if isinstance(value, dict):
        if set(value) != {"lower", "upper"}:
            raise ParameterError(
                f"torque_limits as a dict needs exactly the keys 'lower' and 'upper', got {sorted(value)}"
            )
        lower = bounds(value["lower"], "torque_limits['lower']")
        upper = bounds(value["upper"], "torque_limits['upper']")
    else:
        arr = real_array(value, "torque_limits")  # type: ignore[arg-type]
        if arr.ndim == 2:
            if arr.shape != (2, n):
                raise ShapeError(
                    f"torque_limits as a box must have shape (2, {n}) (rows lower, upper), got {arr.shape}"
                )
            lower = bounds(arr[0], "torque_limits lower row")
            upper = bounds(arr[1], "torque_limits upper row")
        else:
            upper = bounds(arr, "torque_limits")
            if (upper < 0).any():
                raise ParameterError(
                    f"symmetric torque_limits must be >= 0 (the bound t in -t <= tau <= t), got {upper.tolist()} "
                    f"(negative at joints {joints(upper < 0)}); give an explicit box as {{'lower': ..., 'upper': ...}}"
                )
            lower = -upper
    if (lower > upper).any():
        bad = lower > upper
        raise ParameterError(
            f"torque_limits need lower <= upper; violated at joints {joints(bad)} "
            f"(lower {lower[bad].tolist()}, upper {upper[bad].tolist()})"
        )
    return lower, upper
