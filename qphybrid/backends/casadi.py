"""CasADi ``conic`` plugins as QP backends, named ``"casadi:<plugin>"``."""

from __future__ import annotations

from typing import Any

import numpy as np

from qphybrid.backends.base import QPSolver, silenced
from qphybrid.problem import Problem, WarmStart, _Raw

CASADI_PREFIX = "casadi:"
#: CasADi conic plugins that are general QP solvers and are probed by :func:`available_solvers`.
CASADI_CANDIDATES: tuple[str, ...] = (
    "clarabel",
    "cplex",
    "daqp",
    "gurobi",
    "highs",
    "hpipm",
    "ooqp",
    "osqp",
    "proxqp",
    "qpoases",
    "qrqp",
    "sqic",
    "superscs",
)


# --------------------------------------------------------------------------- CasADi conic plugins


def _casadi_options(plugin: str) -> dict[str, Any]:
    """Options that silence a CasADi conic plugin and set sensible tolerances."""
    base: dict[str, Any] = {"print_time": False, "error_on_fail": False, "print_problem": False}
    per: dict[str, dict[str, Any]] = {
        "qpoases": {"printLevel": "none"},
        "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True, "max_iter": 200000}},
        # CasADi's ProxQP interface cannot ask for the duality-gap check (see ProxqpSolver): at eps_abs 1e-9 its
        # duals fail complementarity on one load distribution in ten, at 1e-12 on none of them
        "proxqp": {"proxqp": {"verbose": False, "eps_abs": 1e-12, "eps_rel": 0.0, "max_iter": 10000}},
        # HiGHS's QP solver adds a proximal term (1e-7) that moves the solution by as much: off
        "highs": {"highs": {"output_flag": False, "qp_regularization_value": 0.0}},
        "qrqp": {"print_iter": False, "print_header": False, "print_info": False, "print_lincomb": False},
        "superscs": {"superscs": {"verbose": 0}},
    }
    base.update(per.get(plugin, {}))
    return base


def _merge(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


class CasadiSolver(QPSolver):
    """A CasADi ``conic`` plugin (``"casadi:<plugin>"``), built once per problem shape with dense sparsity.

    ``options`` are merged into the plugin's CasADi options (e.g.
    ``{"osqp": {"eps_abs": 1e-6}}``); banners are silenced.  Warm started with
    ``x0``, ``lam_a0`` and ``lam_x0``.
    """

    def __init__(self, name: str, **options: Any) -> None:
        feas = options.pop("feasibility_tol", 1e-6)
        super().__init__(name, feasibility_tol=feas, **options)
        import casadi

        self._ca = casadi
        self.plugin = name[len(CASADI_PREFIX) :]
        self._opts = _merge(_casadi_options(self.plugin), self.options)
        self._fun: Any = None
        self._key: tuple[int, int, int, bool, bool] | None = None

    def _reset(self) -> None:
        self._fun = None
        self._key = None

    def _solve(self, problem: Problem, warm: WarmStart | None) -> _Raw:
        ca = self._ca
        n, m_eq, m_in = problem.n, problem.m_eq, problem.m_in
        m = m_eq + m_in
        key = problem.shape_key()
        if key != self._key or self._fun is None:
            sp = {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(m, n)}
            with silenced():
                self._fun = ca.conic("qphybrid_qp", self.plugin, sp, self._opts)
            self._key = key
        C = np.zeros((m, n))
        lba = np.empty(m)
        uba = np.empty(m)
        if m_eq:
            C[:m_eq] = problem.A
            lba[:m_eq] = problem.b
            uba[:m_eq] = problem.b
        if m_in:
            C[m_eq:] = problem.G
            lba[m_eq:] = -np.inf if problem.h_lower is None else problem.h_lower
            uba[m_eq:] = problem.h
        args: dict[str, Any] = {
            "h": problem.P,
            "g": problem.q,
            "a": C,
            "lba": lba,
            "uba": uba,
            "lbx": -np.inf if problem.lb is None else problem.lb,
            "ubx": np.inf if problem.ub is None else problem.ub,
        }
        if warm is not None:
            args["x0"] = warm.x
            if warm.y is not None or warm.z is not None:
                lam_a = np.zeros(m)
                if warm.y is not None and m_eq:
                    lam_a[:m_eq] = warm.y
                if warm.z is not None and m_in:
                    lam_a[m_eq:] = warm.z
                args["lam_a0"] = lam_a
            if warm.z_box is not None:
                args["lam_x0"] = warm.z_box
        with silenced():
            out = self._fun(**args)
        stats = self._fun.stats()
        ok = bool(stats.get("success", False))
        status = str(stats.get("return_status", "success" if ok else "failed"))
        it = stats.get("iter_count")
        x = np.asarray(out["x"], dtype=float).ravel()
        lam_a = np.asarray(out["lam_a"], dtype=float).ravel()
        lam_x = np.asarray(out["lam_x"], dtype=float).ravel()
        return _Raw(
            x,
            lam_a[:m_eq].copy() if m_eq else None,
            lam_a[m_eq:].copy() if m_in else None,
            lam_x.copy() if problem.has_bounds else None,
            ok,
            status,
            None if it is None else int(it),
        )
