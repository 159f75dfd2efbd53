"""Constraint surfaces phi_f(p) = 0 for a contact point p in R^3 (world frame).

Seed Part II, section 2: a "natural" constraint phi_f(p) = 0 (eq 7) that the contact
point must keep, and an optional "artificial" constraint map phi_t(p) (eq 8) that gives
the point's coordinates along the surface.  Together they form the constraint-space
position x_w = [x_f; x_t] = [phi_f(p); phi_t(p)] (eq 10) with Jacobian
J_phi = [J_f; J_t] (eq 11), whose blocks must be orthogonal, J_t J_f^T = 0 (eq 12a),
so that R^3 splits into the force-controlled normal space and the motion-controlled
tangent space (eqs 13-14).

Each :class:`Surface` is ONE scalar constraint (m = 1).  Several surfaces stack: the
caller stacks their normal rows and drift terms.  In seed Part III (eqs 16-21) the
surfaces constrain the grasped object; there the same surface is evaluated at the
object's contact point and the caller composes the normal row with that point's
Jacobian with respect to the object twist.

Conventions
-----------
* ``phi > 0`` is free space, ``phi < 0`` is inside the environment (penetration).
* The constraint row that the dynamics use is the UNIT normal
  n = grad phi / |grad phi| (seed Part II Remark 2).  With that row the contact force is
  F_p = n * lambda (eqs 17, 20), so lambda is the magnitude of the normal force in
  newtons.  The acceleration-level constraint is

      n^T p'' + normal_drift(p, p') = 0,   normal_drift = p'^T H p' / |grad phi|,

  which is exactly d^2/dt^2 phi(p(t)) / |grad phi|, at any (p, p').  On the constraint
  manifold (phi = 0, n^T p' = 0, seed Part II manifold M_E) it is also the second
  derivative of the normalized constraint phi / |grad phi| and of n^T p'.  A Baumgarte
  term for the plant is then ``2 a n^T p' + b^2 phi / |grad phi|``.
* The tangent rows J_t = d phi_t / dp are NOT normalized: x_t = phi_t(p) stays a true
  coordinate whose derivative is J_t p' and whose second derivative is
  J_t p'' + tangent_drift(p, p').
* Elastic contact (seed Part II eq 18, with an optional damper) gives a force that is a
  function of the state, see :meth:`Surface.contact_force`; a rigid surface's force is the
  Lagrange multiplier of the dynamics and is not computed here.

Derivatives of user-given surfaces come from CasADi.  At construction each surface
compiles ONE CasADi function that returns everything at a point (phi, grad, Hessian,
normal drift and, with a tangent map, phi_t, J_t and the tangent drift) and evaluates it
through a zero-copy CasADi buffer, so one call costs a few microseconds.  The buffer
belongs to the instance: do not call one instance from several threads at once.
:class:`Plane` does not call CasADi per point at all (its terms are constant).
"""

from __future__ import annotations

import math
import re
from typing import Any, NamedTuple, TypeGuard

import casadi
import numpy as np
from numpy.typing import ArrayLike, NDArray

from formulations._checks import as_matrix, as_vector, positive
from formulations.errors import NonFiniteError, ParameterError, ShapeError, SurfaceNormalError
from formulations.jit import kernel

#: |grad phi| below this has no defined normal (raises SurfaceNormalError).
GRADIENT_TOL = 1e-12

# Layout of the packed output vector of the compiled CasADi function.
_I_PHI = 0
_S_GRAD = slice(1, 4)
_S_HESS = slice(4, 13)
_I_QN = 13  # p'^T H p'
_S_TAN = slice(14, 16)
_S_JT = slice(16, 22)  # rows of J_t, row-major
_S_TDRIFT = slice(22, 24)

SurfaceMap = Any
"""A ``casadi.Function`` with one 3-vector input, or a callable from a CasADi 3-vector to an expression."""


class NoTangentMapError(ParameterError):
    """A tangent quantity was asked of a surface built without an artificial-constraint map."""


class SurfacePoint(NamedTuple):
    """Everything about one surface at one point p with velocity p' (world frame, SI units).

    ``tangent``, ``tangent_jacobian`` and ``tangent_drift`` are None when the surface has no
    artificial-constraint map phi_t.
    """

    value: float
    """phi_f(p) (seed Part II eq 7); > 0 in free space."""
    gradient: NDArray[np.float64]
    """grad phi_f(p), shape (3,): the (unnormalized) row J_f of seed eq 11."""
    normal: NDArray[np.float64]
    """Unit normal gradient / |gradient|, shape (3,): the constraint row (Remark 2)."""
    hessian: NDArray[np.float64]
    """d^2 phi_f / dp^2, shape (3, 3)."""
    normal_drift: float
    """p'^T H p' / |gradient|: d^2 phi/dt^2 / |gradient| = normal^T p'' + normal_drift."""
    tangent: NDArray[np.float64] | None
    """phi_t(p), shape (2,) (seed eq 8): tangent coordinates x_t."""
    tangent_jacobian: NDArray[np.float64] | None
    """J_t = d phi_t / dp, shape (2, 3) (seed eq 11)."""
    tangent_drift: NDArray[np.float64] | None
    """d/dt(J_t) p', shape (2,): d^2 phi_t/dt^2 = J_t p'' + tangent_drift."""


def _frozen(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a.flags.writeable = False
    return a


def _clean3(x: object) -> NDArray[np.float64] | None:
    """``x`` itself if it is already a finite float64 vector of shape (3,), else None (fast path).

    ``x @ x`` is NaN or inf iff an entry is (or on overflow, which then takes the slow, exact check).
    """
    if type(x) is np.ndarray and x.shape == (3,) and x.dtype == np.float64 and math.isfinite(x @ x):
        return x
    return None


def _is3(x: object) -> TypeGuard[NDArray[np.float64]]:
    """``x`` is a float64 array of shape (3,) (finiteness not checked)."""
    return type(x) is np.ndarray and x.shape == (3,) and x.dtype == np.float64


_NO_TANGENT = np.empty(0)  # the tangent output of _plane_point when none is asked for


@kernel
def _plane_point(
    n: NDArray[np.float64],
    Tt: NDArray[np.float64],
    p: NDArray[np.float64],
    pdot: NDArray[np.float64],
    t: NDArray[np.float64],
) -> tuple[float, float]:
    """``(n^T p, p^T p + p'^T p')`` and, if ``t`` has 2 entries, ``t = T^T p`` (compiled).

    A plane's value ``phi(p) = n^T p - offset`` and tangent coordinates ``phi_t(p) = T^T p`` (seed
    Part II eqs 12a, 8); the second number is finite iff ``p`` and ``p'`` are (barring overflow),
    as :func:`_clean3` checks.
    """
    value = n[0] * p[0] + n[1] * p[1] + n[2] * p[2]
    check = p[0] * p[0] + p[1] * p[1] + p[2] * p[2] + pdot[0] * pdot[0] + pdot[1] * pdot[1] + pdot[2] * pdot[2]
    if t.shape[0] == 2:
        for i in range(2):
            t[i] = Tt[i, 0] * p[0] + Tt[i, 1] * p[1] + Tt[i, 2] * p[2]
    return value, check


def _point(p: ArrayLike) -> NDArray[np.float64]:
    clean = _clean3(p)
    return clean if clean is not None else as_vector(p, 3, "point p")


def _velocity(pdot: ArrayLike | None) -> NDArray[np.float64]:
    if pdot is None:
        return np.zeros(3)
    clean = _clean3(pdot)
    return clean if clean is not None else as_vector(pdot, 3, "velocity pdot")


def _as_function(fun: SurfaceMap, what: str, rows: int, name: str) -> Any:
    """Return ``fun`` as a ``casadi.Function`` from a (3, 1) vector to a (rows, 1) vector (SX-based if possible)."""
    if isinstance(fun, casadi.Function):
        if fun.n_in() != 1 or fun.numel_in(0) != 3 or fun.size_in(0) not in ((3, 1), (1, 3)):
            raise ShapeError(
                f"{what} of surface {name!r} must be a casadi.Function with one 3-vector input; "
                f"got {fun.n_in()} input(s) of shape(s) {[fun.size_in(i) for i in range(fun.n_in())]}"
            )
        if fun.n_out() != 1 or fun.numel_out(0) != rows:
            raise ShapeError(
                f"{what} of surface {name!r} must be a casadi.Function with one output of {rows} entries; "
                f"got {fun.n_out()} output(s) of shape(s) {[fun.size_out(i) for i in range(fun.n_out())]}"
            )
    elif not callable(fun):
        raise ParameterError(
            f"{what} of surface {name!r} must be a casadi.Function or a callable of a casadi 3-vector, got {fun!r}"
        )
    errors: list[str] = []
    for sym_type in (casadi.SX, casadi.MX):
        p: Any = sym_type.sym("p", 3)
        try:
            arg = casadi.reshape(p, fun.size_in(0)) if isinstance(fun, casadi.Function) else p
            expr = fun(arg)
            if isinstance(expr, (list, tuple)):
                expr = casadi.vertcat(*expr)
            expr = sym_type(expr) if not isinstance(expr, (casadi.SX, casadi.MX)) else expr
        except Exception as exc:  # user code: any failure means "try the other symbol type"
            errors.append(f"{sym_type.__name__}: {type(exc).__name__}: {exc}")
            continue
        if expr.numel() != rows:
            raise ShapeError(f"{what} of surface {name!r} must return a {rows}-vector, got shape {expr.shape}")
        if isinstance(expr, casadi.MX) and sym_type is casadi.SX:  # an MX-only map called on SX
            errors.append("SX: the map returned an MX expression")
            continue
        column: Any = casadi.reshape(expr, rows, 1)
        try:
            return casadi.Function(f"{what}_map", [p], [column])
        except RuntimeError as exc:  # e.g. the expression has free symbols other than p
            raise ParameterError(f"{what} of surface {name!r} is not a function of p alone: {exc}") from exc
    raise ParameterError(
        f"{what} of surface {name!r} could not be evaluated on a casadi symbolic 3-vector: " + "; ".join(errors)
    )


class Surface:
    """A general scalar constraint surface phi_f(p) = 0 (seed Part II eq 7), rigid or elastic.

    Parameters
    ----------
    phi:
        The natural constraint: a ``casadi.Function`` with one 3-vector input and a scalar
        output, or a Python callable that maps a CasADi 3-vector (SX or MX) to a scalar
        expression.  ``phi > 0`` is free space, ``phi < 0`` is penetration.
    tangent:
        Optional artificial-constraint map phi_t(p) (seed Part II eq 8) with 2 outputs, the
        tangent coordinates x_t of the point; same accepted forms.  Its gradients should be
        orthogonal to grad phi (eq 12a, see :meth:`check_orthogonal`).  Without it the
        tangent methods raise :class:`NoTangentMapError`.
    name:
        Used in error messages.
    stiffness:
        k_e > 0 makes the surface elastic (seed Part II eq 18); None (default) is rigid.
    damping:
        Damper k_d >= 0 in parallel with the spring of an elastic surface [N s/m].
    """

    def __init__(
        self,
        phi: SurfaceMap,
        tangent: SurfaceMap | None = None,
        *,
        name: str = "surface",
        stiffness: float | None = None,
        damping: float = 0.0,
    ) -> None:
        if not isinstance(name, str) or not name:
            raise ParameterError(f"surface name must be a non-empty string, got {name!r}")
        self._name = name
        self._stiffness = None if stiffness is None else positive(stiffness, f"stiffness of surface {name!r}")
        self._damping = positive(damping, f"damping of surface {name!r}", strict=False)
        if self._stiffness is None and self._damping > 0.0:
            raise ParameterError(
                f"damping={self._damping} of surface {name!r} needs an elastic surface: pass stiffness= as well"
            )
        self._function = self._compile(phi, tangent, name)
        self._jt_rate = self._compile_tangent_rate(tangent, name) if tangent is not None else None
        self._has_tangent = tangent is not None
        self._make_buffer()

    # ------------------------------------------------------------------ construction
    @staticmethod
    def _compile(phi: SurfaceMap, tangent: SurfaceMap | None, name: str) -> Any:
        maps = [_as_function(phi, "phi", 1, name)]
        if tangent is not None:
            maps.append(_as_function(tangent, "tangent", 2, name))
        # One symbol for all maps: SX when every map is SX (fast, inlined), MX otherwise.
        sym_type: Any = casadi.SX if all(f.is_a("SXFunction") for f in maps) else casadi.MX
        p: Any = sym_type.sym("p", 3)
        pdot: Any = sym_type.sym("pdot", 3)
        exprs: list[Any] = [f(p) for f in maps]
        H, grad = casadi.hessian(exprs[0], p)
        parts = [exprs[0], grad, casadi.vec(H), casadi.bilin(H, pdot, pdot)]
        if tangent is not None:
            J_t = casadi.jacobian(exprs[1], p)
            drift = casadi.mtimes(casadi.jacobian(casadi.mtimes(J_t, pdot), p), pdot)
            parts += [exprs[1], casadi.vec(J_t.T), drift]
        out = casadi.densify(casadi.vertcat(*parts))
        fname = "surface_" + re.sub(r"\W", "_", name)
        return casadi.Function(fname, [p, pdot], [out], ["p", "pdot"], ["packed"])

    @staticmethod
    def _compile_tangent_rate(tangent: SurfaceMap, name: str) -> Any:
        f = _as_function(tangent, "tangent", 2, name)
        sym_type: Any = casadi.SX if f.is_a("SXFunction") else casadi.MX
        p: Any = sym_type.sym("p", 3)
        pdot: Any = sym_type.sym("pdot", 3)
        rate = casadi.jacobian(casadi.mtimes(casadi.jacobian(f(p), p), pdot), p)
        return casadi.Function("tangent_rate", [p, pdot], [casadi.densify(rate)], ["p", "pdot"], ["J_t_dot"])

    def _make_buffer(self) -> None:
        self._p_buf = np.zeros(3)
        self._v_buf = np.zeros(3)
        self._out_buf = np.zeros(self._function.numel_out(0))
        buf, trigger = self._function.buffer()
        buf.set_arg(0, self._p_buf.data)
        buf.set_arg(1, self._v_buf.data)
        buf.set_res(0, self._out_buf.data)
        self._buffer = buf
        self._trigger = trigger

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for key in ("_p_buf", "_v_buf", "_out_buf", "_buffer", "_trigger"):
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._make_buffer()

    # ------------------------------------------------------------------ properties
    @property
    def name(self) -> str:
        return self._name

    @property
    def stiffness(self) -> float | None:
        """k_e of seed Part II eq 18 [N/m], or None for a rigid surface."""
        return self._stiffness

    @property
    def damping(self) -> float:
        """Damper in parallel with the spring of an elastic surface [N s/m]."""
        return self._damping

    @property
    def is_elastic(self) -> bool:
        return self._stiffness is not None

    @property
    def is_rigid(self) -> bool:
        return self._stiffness is None

    @property
    def has_tangent(self) -> bool:
        """Whether an artificial-constraint map phi_t (seed Part II eq 8) was given."""
        return self._has_tangent

    @property
    def function(self) -> Any:
        """The compiled ``casadi.Function`` (p, pdot) -> packed vector (for inspection or code generation)."""
        return self._function

    def __repr__(self) -> str:
        kind = "rigid" if self.is_rigid else f"elastic k_e={self._stiffness}, k_d={self._damping}"
        return f"{type(self).__name__}(name={self._name!r}, {kind}, tangent={self._has_tangent})"

    # ------------------------------------------------------------------ generic evaluation
    def _raw(self, p: NDArray[np.float64], pdot: NDArray[np.float64]) -> NDArray[np.float64]:
        """One CasADi call; ``p`` and ``pdot`` are already validated."""
        self._p_buf[:] = p
        self._v_buf[:] = pdot
        self._trigger()
        out = self._out_buf.copy()
        if not math.isfinite(out[_I_PHI]):
            raise NonFiniteError(f"phi of surface {self._name!r} is not finite at point p={p.tolist()}: {out[_I_PHI]}")
        return out

    def _grad_norm(self, grad: NDArray[np.float64], p: NDArray[np.float64]) -> float:
        gn2 = float(grad @ grad)
        gn = math.sqrt(gn2) if math.isfinite(gn2) else float("nan")
        if not gn >= GRADIENT_TOL:  # also catches NaN and inf
            raise SurfaceNormalError(
                f"surface {self._name!r} has no defined normal at point p={p.tolist()}: "
                f"grad phi = {grad.tolist()} (|grad phi| = {gn:.3e}, needs >= {GRADIENT_TOL:g})"
            )
        return gn

    def _require_tangent(self) -> None:
        if not self._has_tangent:
            raise NoTangentMapError(
                f"surface {self._name!r} has no artificial-constraint map phi_t (seed Part II eq 8), so it has "
                f"no tangent coordinates; pass tangent= (a map from p to 2 tangent coordinates) when building it"
            )

    def _finite(self, block: NDArray[np.float64], what: str, p: NDArray[np.float64]) -> NDArray[np.float64]:
        if not math.isfinite(float(block.sum())) and not np.all(np.isfinite(block)):
            hint = (
                " (is phi_t differentiable there? e.g. a sphere's azimuth on its polar axis)" if "phi_t" in what else ""
            )
            raise NonFiniteError(
                f"{what} of surface {self._name!r} is not finite at point p={p.tolist()}: {block.tolist()}{hint}"
            )
        return block

    def value(self, p: ArrayLike) -> float:
        """phi_f(p) (seed Part II eq 7): > 0 in free space, 0 on the surface, < 0 inside."""
        p = _point(p)
        return float(self._raw(p, np.zeros(3))[_I_PHI])

    def gradient(self, p: ArrayLike) -> NDArray[np.float64]:
        """grad phi_f(p), shape (3,): the row J_f of seed Part II eq 11 (unnormalized)."""
        p = _point(p)
        return self._raw(p, np.zeros(3))[_S_GRAD]

    def normal(self, p: ArrayLike) -> NDArray[np.float64]:
        """Unit normal grad phi / |grad phi| at p: the constraint row of the dynamics (Remark 2).

        Raises :class:`SurfaceNormalError` naming the point when |grad phi| < 1e-12 (or is not finite).
        """
        p = _point(p)
        return self._value_normal_norm(p)[1]

    def hessian(self, p: ArrayLike) -> NDArray[np.float64]:
        """d^2 phi_f / dp^2 at p, shape (3, 3)."""
        p = _point(p)
        return self._finite(self._raw(p, np.zeros(3))[_S_HESS], "Hessian of phi", p).reshape(3, 3, order="F")

    def normal_drift(self, p: ArrayLike, pdot: ArrayLike) -> float:
        """p'^T H p' / |grad phi|: the drift term of the normal constraint row.

        d^2/dt^2 phi(p(t)) / |grad phi| = n^T p'' + normal_drift exactly; on the manifold
        (phi = 0, n^T p' = 0) this is also the second derivative of phi/|grad phi| and of
        n^T p'.  With the unit normal as the constraint row, lambda is the normal force in N.
        """
        p, pdot = _point(p), _velocity(pdot)
        out = self._raw(p, pdot)
        gn = self._grad_norm(out[_S_GRAD], p)
        return float(self._finite(out[_I_QN : _I_QN + 1], "normal drift", p)[0]) / gn

    def tangent_coordinates(self, p: ArrayLike) -> NDArray[np.float64]:
        """x_t = phi_t(p), shape (2,) (seed Part II eqs 8, 10)."""
        self._require_tangent()
        p = _point(p)
        return self._finite(self._raw(p, np.zeros(3))[_S_TAN], "tangent coordinates phi_t", p)

    def tangent_jacobian(self, p: ArrayLike) -> NDArray[np.float64]:
        """J_t = d phi_t / dp at p, shape (2, 3) (seed Part II eq 11); rows are not normalized."""
        self._require_tangent()
        p = _point(p)
        return self._finite(self._raw(p, np.zeros(3))[_S_JT], "tangent Jacobian J_t of phi_t", p).reshape(2, 3)

    def tangent_drift(self, p: ArrayLike, pdot: ArrayLike) -> NDArray[np.float64]:
        """d/dt(J_t) p', shape (2,): d^2/dt^2 phi_t(p(t)) = J_t p'' + tangent_drift."""
        self._require_tangent()
        p, pdot = _point(p), _velocity(pdot)
        return self._finite(self._raw(p, pdot)[_S_TDRIFT], "tangent drift of phi_t", p)

    def tangent_jacobian_rate(self, p: ArrayLike, pdot: ArrayLike) -> NDArray[np.float64]:
        """d/dt J_t(p(t)) as a (2, 3) matrix along p' = pdot: rows ``pdot^T H_tk`` (H_tk the Hessian of phi_t,k).

        The constraint-space Coriolis terms need the matrix, not only the product ``tangent_drift``.
        """
        self._require_tangent()
        p, pdot = _point(p), _velocity(pdot)
        assert self._jt_rate is not None  # implied by _require_tangent
        out = np.array(self._jt_rate(p, pdot), dtype=float).reshape(2, 3)
        return self._finite(out, "rate of the tangent Jacobian", p)

    def evaluate(self, p: ArrayLike, pdot: ArrayLike | None = None, *, tangent: bool = True) -> SurfacePoint:
        """All terms at (p, p') in ONE CasADi call (``pdot=None`` means p' = 0).

        Raises :class:`SurfaceNormalError` when the normal is undefined at p and
        :class:`NonFiniteError` when another term is not finite there.  ``tangent=False``
        leaves the tangent fields None and unchecked, for callers that need only the normal
        row (e.g. the plant), so a singularity of phi_t alone (a sphere's pole) does not stop them.
        """
        p, pdot = _point(p), _velocity(pdot)
        out = self._raw(p, pdot)
        with_tangent = tangent and self._has_tangent
        used = out if with_tangent else out[: _I_QN + 1]
        if not math.isfinite(float(used.sum())):  # rare: find the culprit
            self._grad_norm(out[_S_GRAD], p)
            self._finite(out[_S_HESS], "Hessian of phi", p)
            self._finite(out[_I_QN : _I_QN + 1], "normal drift", p)
            self._finite(out[_S_TAN], "tangent coordinates phi_t", p)
            self._finite(out[_S_JT], "tangent Jacobian J_t of phi_t", p)
            self._finite(out[_S_TDRIFT], "tangent drift of phi_t", p)
        grad = out[_S_GRAD]
        gn = self._grad_norm(grad, p)
        tan: NDArray[np.float64] | None = None
        J_t: NDArray[np.float64] | None = None
        tdrift: NDArray[np.float64] | None = None
        if with_tangent:
            tan, J_t, tdrift = out[_S_TAN], out[_S_JT].reshape(2, 3), out[_S_TDRIFT]
        return SurfacePoint(
            value=float(out[_I_PHI]),
            gradient=grad,
            normal=grad / gn,
            hessian=out[_S_HESS].reshape(3, 3, order="F"),
            normal_drift=float(out[_I_QN]) / gn,
            tangent=tan,
            tangent_jacobian=J_t,
            tangent_drift=tdrift,
        )

    # ------------------------------------------------------------------ checks
    def check_orthogonal(self, p: ArrayLike, tol: float = 1e-9) -> float:
        """Check seed Part II eq 12a, J_t J_f^T = 0, at p; return the residual.

        The residual is max_j |J_t,j . n| / |J_t,j| (the cosine between each tangent row and
        the normal, so it does not depend on the scaling of phi or phi_t).  Raises
        :class:`ParameterError` naming the point and the residual when it exceeds ``tol``
        or when a tangent row vanishes or the two rows are parallel (J_phi singular, eq 13).
        """
        tol = positive(tol, "tol")
        self._require_tangent()
        sp = self.evaluate(p)
        J_t = np.asarray(sp.tangent_jacobian)
        rn = np.linalg.norm(J_t, axis=1)
        p_list = np.asarray(p, dtype=float).tolist()
        if np.any(rn < GRADIENT_TOL):
            raise ParameterError(
                f"tangent map of surface {self._name!r} has a vanishing row at point p={p_list}: J_t = {J_t.tolist()}"
            )
        residual = float(np.max(np.abs(J_t @ sp.normal) / rn))
        if residual > tol:
            raise ParameterError(
                f"tangent map of surface {self._name!r} is not orthogonal to the normal at point p={p_list} "
                f"(seed Part II eq 12a, J_t J_f^T = 0): residual {residual:.3e} > tol {tol:g}; "
                f"J_t @ n = {(J_t @ sp.normal).tolist()}"
            )
        J_phi = np.vstack([sp.normal, J_t / rn[:, None]])
        if abs(np.linalg.det(J_phi)) < 1e-9:
            raise ParameterError(
                f"tangent rows of surface {self._name!r} are parallel at point p={p_list} "
                f"(J_phi singular, seed Part II eq 13): J_t = {J_t.tolist()}"
            )
        return residual

    # ------------------------------------------------------------------ elastic contact
    def penetration(self, p: ArrayLike) -> float:
        """delta = -phi(p) / |grad phi|: > 0 when the point is inside the environment.

        Exact depth for a plane and for :class:`Sphere` (signed-distance phi); to first order otherwise.
        """
        value, _, gn = self._value_normal_norm(_point(p))
        return -value / gn

    def contact_force(self, p: ArrayLike, pdot: ArrayLike | None = None) -> float:
        """Normal force magnitude [N] of an elastic surface (seed Part II eq 18, plus a damper).

        With the penetration delta = -phi/|grad phi| and its rate delta' = -n^T p':

            f = max(0, k_e delta + k_d delta')  if delta > 0,   f = 0  if delta <= 0.

        The clip at 0 is a choice: a surface pushes and never pulls, so while the point
        leaves the surface fast enough that the damper would pull, the force is 0 (no
        sticky contact).  The force acts along +n on the point: F_p = n f (eqs 19-20).
        A rigid surface raises :class:`ParameterError`: its force is the Lagrange
        multiplier lambda of the constrained dynamics (eq 17), not a function of the state.
        """
        if self._stiffness is None:
            raise ParameterError(
                f"surface {self._name!r} is rigid (stiffness=None): its contact force is the Lagrange multiplier "
                f"of the constrained dynamics (seed Part II eq 17); pass stiffness= for an elastic surface (eq 18)"
            )
        p, pdot = _point(p), _velocity(pdot)
        value, n, gn = self._value_normal_norm(p)
        delta = -value / gn
        if delta <= 0.0:
            return 0.0
        delta_dot = -float(n @ pdot)
        return max(0.0, self._stiffness * delta + self._damping * delta_dot)

    def _value_normal_norm(self, p: NDArray[np.float64]) -> tuple[float, NDArray[np.float64], float]:
        out = self._raw(p, np.zeros(3))
        grad = out[_S_GRAD]
        gn = self._grad_norm(grad, p)
        return float(out[_I_PHI]), grad / gn, gn


class Plane(Surface):
    """The plane n^T p = offset, phi(p) = n^T p - offset with n normalized (free space on the +n side).

    ``offset`` is therefore the signed distance of the plane from the origin along the unit
    normal.  Tangent coordinates are phi_t(p) = T^T p (seed Part II eq 8) with T (3x2) an
    orthonormal basis of the plane, right-handed with n (t1 x t2 = n), so J_phi = [n^T; T^T]
    is a rotation matrix (seed Part II, remark after eq 11) and eq 12a holds exactly.

    The default T is deterministic: t1 is the normalized projection onto the plane of the
    world axis least aligned with n (lowest index on ties), t2 = n x t1.  For the floor
    n = (0, 0, 1) this gives t1 = x, t2 = y.

    All per-point terms are constant (Hessian and drifts are zero), so the public methods
    are pure numpy and never call CasADi; they agree with the generic CasADi path of
    :class:`Surface` built from the same phi (tested to 1e-12).
    """

    def __init__(
        self,
        normal: ArrayLike,
        offset: float = 0.0,
        *,
        tangent_basis: ArrayLike | None = None,
        name: str = "plane",
        stiffness: float | None = None,
        damping: float = 0.0,
    ) -> None:
        n = as_vector(normal, 3, f"normal of plane {name!r}")
        norm = float(np.linalg.norm(n))
        if norm < GRADIENT_TOL:
            raise SurfaceNormalError(f"plane {name!r} has no defined normal: normal = {n.tolist()} has zero length")
        n = n / norm
        try:
            d = float(offset)
        except (TypeError, ValueError) as exc:
            raise ShapeError(f"offset of plane {name!r} must be a number, got {offset!r}") from exc
        if not np.isfinite(d):
            raise NonFiniteError(f"offset of plane {name!r} must be finite, got {d}")
        T = _default_basis(n) if tangent_basis is None else _check_basis(tangent_basis, n, name)
        self._n = n
        self._offset = d
        self._T = T
        self._Tt = np.ascontiguousarray(T.T)
        # read-only constants shared by every SurfacePoint of this plane (evaluate makes no copies)
        self._point_consts = tuple(_frozen(a) for a in (n.copy(), np.zeros((3, 3)), self._Tt.copy(), np.zeros(2)))
        n_c = casadi.DM(n)
        T_c = casadi.DM(T)
        super().__init__(
            lambda p: casadi.dot(n_c, p) - d,
            lambda p: casadi.mtimes(T_c.T, p),
            name=name,
            stiffness=stiffness,
            damping=damping,
        )

    @property
    def plane_normal(self) -> NDArray[np.float64]:
        """The unit normal n (copy)."""
        return self._n.copy()

    @property
    def offset(self) -> float:
        """Signed distance of the plane from the origin along n [m]."""
        return self._offset

    @property
    def tangent_basis(self) -> NDArray[np.float64]:
        """T = [t1 t2], shape (3, 2), orthonormal, t1 x t2 = n (copy)."""
        return self._T.copy()

    def __repr__(self) -> str:
        kind = "rigid" if self.is_rigid else f"elastic k_e={self.stiffness}, k_d={self.damping}"
        return f"Plane(name={self.name!r}, normal={self._n.tolist()}, offset={self._offset}, {kind})"

    # fast paths: pure numpy, same results as the generic CasADi path
    def value(self, p: ArrayLike) -> float:
        return float(self._n @ _point(p)) - self._offset

    def gradient(self, p: ArrayLike) -> NDArray[np.float64]:
        _point(p)
        return self._n.copy()

    def normal(self, p: ArrayLike) -> NDArray[np.float64]:
        _point(p)
        return self._n.copy()

    def hessian(self, p: ArrayLike) -> NDArray[np.float64]:
        _point(p)
        return np.zeros((3, 3))

    def normal_drift(self, p: ArrayLike, pdot: ArrayLike) -> float:
        _point(p)
        _velocity(pdot)
        return 0.0

    def tangent_coordinates(self, p: ArrayLike) -> NDArray[np.float64]:
        return self._Tt @ _point(p)

    def tangent_jacobian(self, p: ArrayLike) -> NDArray[np.float64]:
        _point(p)
        return self._Tt.copy()

    def tangent_drift(self, p: ArrayLike, pdot: ArrayLike) -> NDArray[np.float64]:
        _point(p)
        _velocity(pdot)
        return np.zeros(2)

    def tangent_jacobian_rate(self, p: ArrayLike, pdot: ArrayLike) -> NDArray[np.float64]:
        _point(p)
        _velocity(pdot)
        return np.zeros((2, 3))

    def evaluate(self, p: ArrayLike, pdot: ArrayLike | None = None, *, tangent: bool = True) -> SurfacePoint:
        """As :meth:`Surface.evaluate`; the constant arrays (normal, Hessian, ``J_t``) are shared and read-only."""
        n, H, Tt, zero2 = self._point_consts
        if _is3(p) and (pdot is None or _is3(pdot)):  # the common case: one compiled call
            t = np.empty(2) if tangent else _NO_TANGENT
            value, check = _plane_point(n, Tt, p, p if pdot is None else pdot, t)
            if math.isfinite(check):  # else NaN or inf somewhere (or an overflow): the checks below say
                return SurfacePoint(
                    value=value - self._offset,
                    gradient=n,
                    normal=n,
                    hessian=H,
                    normal_drift=0.0,
                    tangent=t if tangent else None,
                    tangent_jacobian=Tt if tangent else None,
                    tangent_drift=zero2 if tangent else None,
                )
        p = _point(p)
        if pdot is not None:
            _velocity(pdot)
        return SurfacePoint(
            value=float(n @ p) - self._offset,
            gradient=n,
            normal=n,
            hessian=H,
            normal_drift=0.0,
            tangent=Tt @ p if tangent else None,
            tangent_jacobian=Tt if tangent else None,
            tangent_drift=zero2 if tangent else None,
        )

    def _value_normal_norm(self, p: NDArray[np.float64]) -> tuple[float, NDArray[np.float64], float]:
        return float(self._n @ p) - self._offset, self._n, 1.0


def _default_basis(n: NDArray[np.float64]) -> NDArray[np.float64]:
    k = int(np.argmin(np.abs(n)))
    e = np.zeros(3)
    e[k] = 1.0
    t1 = e - (e @ n) * n
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    return np.column_stack([t1, t2])


def _check_basis(value: ArrayLike, n: NDArray[np.float64], name: str) -> NDArray[np.float64]:
    T = as_matrix(value, (3, 2), f"tangent_basis of plane {name!r}")
    if not np.allclose(T.T @ T, np.eye(2), atol=1e-9, rtol=0.0):
        raise ParameterError(f"tangent_basis of plane {name!r} must have orthonormal columns, got {T.tolist()}")
    if not np.allclose(T.T @ n, 0.0, atol=1e-9, rtol=0.0):
        raise ParameterError(
            f"tangent_basis of plane {name!r} must be orthogonal to the normal {n.tolist()} (seed Part II eq 12a), "
            f"got T^T n = {(T.T @ n).tolist()}"
        )
    if np.cross(T[:, 0], T[:, 1]) @ n < 0.0:
        raise ParameterError(
            f"tangent_basis of plane {name!r} must be right-handed with the normal (t1 x t2 = n); "
            f"got t1 x t2 = -n for T = {T.tolist()}: swap its columns"
        )
    return T


def wall_x(
    a: float,
    *,
    free_side: int = -1,
    name: str = "wall_x",
    stiffness: float | None = None,
    damping: float = 0.0,
) -> Plane:
    """The wall x = a of seed Part II section 4 (Fig. 6), tangent coordinate y.

    ``free_side=-1`` (default) puts free space at x < a, where the arm's base
    is: the outward normal is -x, so ``phi = a - x`` and the penetration
    ``-phi = x - a`` is the seed's ``x_f = phi_f(p) = x - a`` (its ``J_f = [1, 0]``,
    ``J_t = [0, 1]``).  ``free_side=+1`` puts free space at x > a.
    ``tangent_coordinates(p)[0]`` is y and ``[1]`` is -z or z (right-handed with
    the normal).
    """
    if free_side not in (-1, 1):
        raise ParameterError(f"free_side must be -1 (free space x < a) or +1 (x > a), got {free_side!r}")
    return Plane(
        normal=(float(free_side), 0.0, 0.0),
        offset=float(free_side) * a,
        tangent_basis=[[0.0, 0.0], [1.0, 0.0], [0.0, float(free_side)]],
        name=name,
        stiffness=stiffness,
        damping=damping,
    )


class Sphere(Surface):
    """The sphere |p - c| = r, a curved surface with an orthogonal artificial-constraint map.

    phi(p) = |p - c| - r (signed distance; free space outside), or r - |p - c| with
    ``inside=True`` (free space inside, e.g. a spherical bowl).  Tangent coordinates are the
    spherical angles of d = p - c [rad]:

        azimuth = atan2(d_y, d_x),   elevation = atan2(d_z, sqrt(d_x^2 + d_y^2)),

    both constant along rays from c, so their gradients are orthogonal to the radial normal
    (seed Part II eq 12a) everywhere except on the polar axis d_x = d_y = 0, where the
    azimuth is undefined.  The normal is undefined at the centre.
    """

    def __init__(
        self,
        center: ArrayLike,
        radius: float,
        *,
        inside: bool = False,
        name: str = "sphere",
        stiffness: float | None = None,
        damping: float = 0.0,
    ) -> None:
        c = as_vector(center, 3, f"center of sphere {name!r}")
        r = positive(radius, f"radius of sphere {name!r}")
        self._center = c
        self._radius = r
        self._inside = bool(inside)
        sign = -1.0 if self._inside else 1.0
        c_c = casadi.DM(c)

        def phi(p: Any) -> Any:
            return sign * (casadi.norm_2(p - c_c) - r)

        def angles(p: Any) -> Any:
            d = p - c_c
            return casadi.vertcat(casadi.atan2(d[1], d[0]), casadi.atan2(d[2], casadi.sqrt(d[0] ** 2 + d[1] ** 2)))

        super().__init__(phi, angles, name=name, stiffness=stiffness, damping=damping)

    @property
    def center(self) -> NDArray[np.float64]:
        return self._center.copy()

    @property
    def radius(self) -> float:
        return self._radius

    @property
    def inside(self) -> bool:
        return self._inside


__all__ = [
    "GRADIENT_TOL",
    "NoTangentMapError",
    "Plane",
    "Sphere",
    "Surface",
    "SurfacePoint",
    "wall_x",
]
