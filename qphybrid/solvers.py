"""QP solvers by name (``docs/qp.md``).

The registry follows qpsolvers' shape (a :class:`Problem` dataclass in, a
solution dataclass out, typed exceptions) but hands out *persistent* solver
objects, because a controller solves a QP of the same shape at every step:

- :func:`available_solvers` lists every installed qpsolvers backend by its
  qpsolvers name (``"daqp"``, ``"proxqp"``, ``"osqp"``, ...) and every CasADi
  ``conic`` plugin that actually loads and solves a tiny QP here, as
  ``"casadi:<plugin>"``.  The CasADi probe runs once (cached), with the
  plugins' banners silenced.
- :func:`get_solver` returns a :class:`QPSolver` whose
  :meth:`~QPSolver.solve` takes a :class:`Problem` and an optional warm start
  and returns a :class:`QPResult` (primal ``x``; duals ``y``, ``z``,
  ``z_box`` in qpsolvers' sign convention; status; solve time; iterations).
- An unknown or uninstalled name raises
  :class:`~qphybrid.errors.SolverNotFound`, whose message lists the installed
  names and how to install the rest.
- Every failure of a backend (an exception, no solution, a failure status, or a
  point that violates the constraints beyond ``feasibility_tol``, which is
  checked here for every backend) raises :class:`~qphybrid.errors.QPSolveError`
  carrying a copy of the problem.

Problem form (qpsolvers' plus optional two-sided inequality rows)::

    minimize    1/2 x^T P x + q^T x
    subject to  A x = b,   h_lower <= G x <= h,   lb <= x <= ub

Dual convention (qpsolvers'): ``P x + q + A^T y + G^T z + z_box = 0``, with
``z_i > 0`` when the upper side ``h_i`` of row ``i`` is active and ``z_i < 0``
when its lower side is, likewise ``z_box`` for the bounds.

Persistent backends and warm starts:

- ``"daqp"``: a raw ``daqp.Model`` set up once and updated in place; it starts
  from the previous active set (DAQP's own warm start), keeps its Hessian
  factorization while ``P`` does not change, and accepts a primal warm start.
  This is the fastest path (no qpsolvers conversion layer, no copies for a
  :meth:`Problem.stacked` problem).
- ``"proxqp"``: ``proxsuite.proxqp.dense.QP`` with ``init`` once, then
  ``update``; warm starts from the previous result, or from a given
  ``(x, y, z)``.
- ``"osqp"``: one ``osqp.OSQP`` set up with a dense sparsity pattern, then
  ``update(Px=, Ax=, q=, l=, u=)``; warm started from the previous solution
  (OSQP's default) or from a given ``(x, y)``.
- ``"piqp"``: ``piqp.DenseSolver`` with ``setup`` once, then ``update``.
- ``"casadi:<plugin>"``: a CasADi ``conic`` built once per problem shape
  (dense sparsity) and called with ``x0``/``lam_a0``/``lam_x0``.
- any other qpsolvers backend (``"quadprog"``, ``"clarabel"``, ...):
  ``qpsolvers.solve_problem`` with ``initvals`` (no persistent workspace in
  those backends' Python APIs).

Each persistent object re-initializes itself when the problem's shape changes,
and after a failure.  One solver object serves one caller: do not share it
between threads.
"""

from __future__ import annotations

import functools
import importlib.metadata
from collections.abc import Callable
from typing import Any

import numpy as np

from formulations.errors import ParameterError
from qphybrid.backends.base import QPSolver, silenced
from qphybrid.backends.base import _check_settings as _check_settings
from qphybrid.backends.base import _clip as _clip
from qphybrid.backends.base import _lower_rows as _lower_rows
from qphybrid.backends.casadi import CASADI_CANDIDATES, CasadiSolver
from qphybrid.backends.casadi import CASADI_PREFIX as CASADI_PREFIX
from qphybrid.backends.casadi import _casadi_options as _casadi_options
from qphybrid.backends.casadi import _merge as _merge
from qphybrid.backends.daqp import _DAQP_STATUS as _DAQP_STATUS
from qphybrid.backends.daqp import DaqpSolver
from qphybrid.backends.osqp import OsqpSolver
from qphybrid.backends.piqp import PiqpSolver
from qphybrid.backends.proxqp import ProxqpSolver
from qphybrid.backends.proxqp import _stack_z as _stack_z
from qphybrid.backends.qpsolvers_generic import QpsolversSolver
from qphybrid.errors import SolverNotFound
from qphybrid.problem import _MAX as _MAX
from qphybrid.problem import INF as INF
from qphybrid.problem import Array, Problem, QPResult, WarmStart
from qphybrid.problem import _array as _array
from qphybrid.problem import _as_warm as _as_warm
from qphybrid.problem import _Raw as _Raw

# --------------------------------------------------------------------------- probing and the registry


def _probe_problem() -> tuple[Problem, Array, Array, Array]:
    """A tiny QP with an equality, an inequality and an active bound, and its exact solution and duals."""
    P = np.array([[2.0, 0.5], [0.5, 1.0]])
    problem = Problem(
        P,
        np.array([1.0, -1.0]),
        G=np.array([[1.0, -1.0]]),
        h=np.array([0.2]),
        A=np.array([[1.0, 1.0]]),
        b=np.array([1.0]),
        lb=np.array([-10.0, -10.0]),
        ub=np.array([10.0, 0.45]),
    )
    return problem, np.array([0.55, 0.45]), np.array([-2.325]), np.array([0.0, 2.6])


@functools.cache
def _casadi_plugin_works(plugin: str) -> bool:
    """True if CasADi loads ``plugin`` and it solves the probe QP correctly (primal and duals), silently."""
    try:
        import casadi
    except ImportError:
        return False
    problem, x_ref, y_ref, zb_ref = _probe_problem()
    try:
        with silenced():
            if not casadi.has_conic(plugin):
                return False
            solver = CasadiSolver(CASADI_PREFIX + plugin)
            res = solver.solve(problem)
    except Exception:
        return False
    ok_x = np.allclose(res.x, x_ref, atol=1e-5)
    ok_y = res.y is not None and np.allclose(res.y, y_ref, atol=1e-4)
    ok_z = res.z_box is not None and np.allclose(res.z_box, zb_ref, atol=1e-4)
    return bool(ok_x and ok_y and ok_z)


@functools.cache
def _casadi_available() -> tuple[str, ...]:
    return tuple(CASADI_PREFIX + p for p in CASADI_CANDIDATES if _casadi_plugin_works(p))


def _qpsolvers_available() -> tuple[str, ...]:
    try:
        import qpsolvers
    except ImportError:  # pragma: no cover - a dependency
        return ()
    return tuple(sorted(qpsolvers.available_solvers))


def _qpsolvers_known() -> tuple[str, ...]:
    try:
        import qpsolvers.solvers as s
    except ImportError:  # pragma: no cover
        return ()
    return tuple(sorted(n[: -len("_solve_qp")] for n in dir(s) if n.endswith("_solve_qp")))


#: User-registered solver factories (see :func:`register_solver`).
_REGISTRY: dict[str, Callable[..., QPSolver]] = {}
_PERSISTENT: dict[str, type[QPSolver]] = {
    "daqp": DaqpSolver,
    "proxqp": ProxqpSolver,
    "osqp": OsqpSolver,
    "piqp": PiqpSolver,
}


def available_solvers() -> tuple[str, ...]:
    """Every solver usable here: qpsolvers backends (sorted), working CasADi plugins, then registered ones.

    The CasADi plugins are probed once per process (cached) by loading each
    candidate of :data:`CASADI_CANDIDATES` and solving a tiny QP, silently; a
    plugin that loads but answers wrongly is left out.
    """
    names = list(_qpsolvers_available()) + list(_casadi_available())
    names += [n for n in sorted(_REGISTRY) if n not in names]
    return tuple(names)


def _install_hint(name: str) -> str:
    if name.startswith(CASADI_PREFIX):
        plugin = name[len(CASADI_PREFIX) :]
        try:
            import casadi

            version = getattr(casadi, "__version__", "(unknown version)")
        except ImportError:  # pragma: no cover
            return "CasADi is not installed: pip install casadi."
        if plugin in CASADI_CANDIDATES:
            return (
                f"The CasADi {version} here cannot load (or solve with) the conic plugin {plugin!r}: "
                "it needs a CasADi build with that plugin and its shared library on the library path."
            )
        return f"{plugin!r} is not a CasADi conic plugin; known plugins: {', '.join(CASADI_CANDIDATES)}."
    try:
        extras = set(importlib.metadata.metadata("qpsolvers").get_all("Provides-Extra") or ())
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover
        extras = set()
    if name in _qpsolvers_known():
        if name in extras:
            return f'To install it: pip install "qpsolvers[{name}]".'
        return "It is a qpsolvers backend; install its Python package (see the qpsolvers documentation)."
    missing = [n for n in _qpsolvers_known() if n not in _qpsolvers_available()]
    shown = ", ".join(f'pip install "qpsolvers[{n}]"' for n in missing if n in extras)
    return (
        f"Other qpsolvers backends: {', '.join(missing)} (install e.g. with {shown or 'pip'}); "
        'CasADi conic plugins are named "casadi:<plugin>".'
    )


def register_solver(name: str, factory: Callable[..., QPSolver]) -> None:
    """Register a custom solver: ``factory(name, **options)`` must return a :class:`QPSolver`."""
    if not isinstance(name, str) or not name:
        raise ParameterError(f"solver name must be a non-empty string, got {name!r}")
    if not callable(factory):
        raise ParameterError(f"factory for solver {name!r} must be callable, got {factory!r}")
    _REGISTRY[name] = factory


def unregister_solver(name: str) -> None:
    """Remove a solver added with :func:`register_solver` (unknown names raise :class:`SolverNotFound`)."""
    if name not in _REGISTRY:
        raise SolverNotFound(name, sorted(_REGISTRY), "Only solvers added with register_solver() can be removed.")
    del _REGISTRY[name]


def get_solver(name: str, **options: Any) -> QPSolver:
    """A persistent solver object for ``name`` (see :func:`available_solvers`).

    Args:
        name: e.g. ``"daqp"``, ``"proxqp"``, ``"quadprog"``, ``"casadi:qpoases"``.
        **options: ``feasibility_tol`` (default 1e-6) and backend settings.

    Raises:
        SolverNotFound: ``name`` is unknown or not installed; the message lists
            the installed solvers and how to install the rest.
    """
    if not isinstance(name, str):
        raise SolverNotFound(name, available_solvers(), "Solver names are strings such as 'daqp'.")
    if name in _REGISTRY:
        return _REGISTRY[name](name, **options)
    if name.startswith(CASADI_PREFIX):
        plugin = name[len(CASADI_PREFIX) :]
        if plugin in CASADI_CANDIDATES and _casadi_plugin_works(plugin):
            return CasadiSolver(name, **options)
        raise SolverNotFound(name, available_solvers(), _install_hint(name))
    if name in _qpsolvers_available():
        cls = _PERSISTENT.get(name)
        return cls(name, **options) if cls is not None else QpsolversSolver(name, **options)
    raise SolverNotFound(name, available_solvers(), _install_hint(name))


def solve(problem: Problem, solver: str = "daqp", **options: Any) -> QPResult:
    """One-shot convenience: ``get_solver(solver, **options).solve(problem)``."""
    return get_solver(solver, **options).solve(problem)


__all__ = [
    "CASADI_CANDIDATES",
    "CasadiSolver",
    "DaqpSolver",
    "OsqpSolver",
    "PiqpSolver",
    "Problem",
    "ProxqpSolver",
    "QPResult",
    "QPSolver",
    "QpsolversSolver",
    "WarmStart",
    "available_solvers",
    "get_solver",
    "register_solver",
    "silenced",
    "solve",
    "unregister_solver",
]
