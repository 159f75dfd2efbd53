"""Solver agreement on random static holds (``qphybrid bench solvers``): right, failed loudly, or wrong.

Each hold is a study scene (:mod:`qphybrid.studies.scene`) with a random payload, CoM
asymmetry and right-arm strength, 6- or 7-DoF arms, with or without the table, held still.
For every solver of :func:`~qphybrid.solvers.available_solvers` and every metric of
:data:`~qphybrid.studies.loads.STUDY_METRICS`, :func:`~qphybrid.distribute_load` is

- **right** when its feasibility is the reference's and, for a feasible hold, its cost in the
  metric's own measure is within :data:`COST_RTOL` of the reference's;
- **failed** when it raises a typed error (:class:`~formulations.errors.QPHybridError`);
- **wrong** otherwise.

The reference (:func:`static_optimum`) shares nothing with the QP but the model: the static
equilibrium ``g(q) = S^T tau + J_c^T lam`` from ``pin.computeGeneralizedGravity`` and the
constraint Jacobian, written over ``lam`` alone (``tau = g_a - J_a^T lam``, the object's rows
``J_u^T lam = g_u`` as equalities, the torque limits and ``lam_table >= 0`` as inequalities).
Feasibility is a linear program (HiGHS through ``scipy.optimize.linprog``); the optimum a conic
solve (Clarabel's own API, tolerances 1e-10), its rows scaled by the torque limits.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from formulations.dynamics import constraint_jacobian
from formulations.errors import ParameterError, QPHybridError
from formulations.grasp import virtual_inertia
from qphybrid.distribution import LoadDistribution, distribute_load
from qphybrid.solvers import available_solvers
from qphybrid.studies.loads import STUDY_METRICS
from qphybrid.studies.scene import Scene, SceneSpec, build_scene

Array = NDArray[np.float64]

#: A cost counts as the optimum within this relative distance of the reference's.
COST_RTOL = 1e-6
#: The reference calls a hold feasible when the limits need no relaxation beyond this (relative).
FEASIBILITY_TOL = 1e-9
#: Random ranges of the holds: payload (kg), CoM asymmetry (m), right arm's strength (x the built-in arm's).
HOLD_RANGES: dict[str, tuple[float, float]] = {
    "payload": (1.0, 60.0),
    "asymmetry": (-0.1, 0.1),
    "right_effort": (0.3, 1.0),
}


def random_holds(n: int, seed: int = 0) -> list[SceneSpec]:
    """``n`` random static holds (:data:`HOLD_RANGES`, 6 or 7 joints, with or without the table), seeded."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ParameterError(f"the number of holds must be a positive integer, got {n!r}")
    rng = np.random.default_rng(seed)
    holds = []
    for _ in range(n):
        draw = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in HOLD_RANGES.items()}
        holds.append(SceneSpec(ndof=int(rng.choice([6, 7])), table=int(rng.integers(0, 2)), **draw))  # type: ignore[arg-type]
    return holds


class Reference(NamedTuple):
    """The reference answer of one hold and metric: feasibility, the optimal cost (nan when infeasible)."""

    feasible: bool
    cost: float
    excess: float


def _static_terms(scene: Scene) -> tuple[Array, Array, Array, Array, Array]:
    """``(g_a, g_u, J_a, J_u, limits)``: gravity and constraint Jacobian split into arm and object columns."""
    asm = scene.assembly
    data = asm.create_data()
    g = np.asarray(pin.computeGeneralizedGravity(asm.model, data, scene.q), dtype=float).copy()
    J = constraint_jacobian(asm, data, scene.q)
    na = asm.n_actuated
    return g[:na], g[na:], J[:, :na], J[:, na:], np.asarray(asm.effort_limits(), dtype=float)


def metric_hessian(scene: Scene, metric: str) -> tuple[Array, Array | None]:
    """``(H, tau_scale)``: the metric's quadratic form ``lam^T H lam`` (wrench metrics) or ``sum (tau / tau_max)^2``.

    For ``"torque"`` ``H`` is over the torques and ``tau_scale = 1 / tau_max``; for the wrench
    metrics ``H`` is over the constraint forces (the table's force is not weighted).
    """
    asm = scene.assembly
    n_g = 12
    nc = asm.n_constraints
    if metric == "torque":
        limits = np.asarray(asm.effort_limits(), dtype=float)
        return np.diag(1.0 / limits**2), 1.0 / limits
    H = np.zeros((nc, nc))
    if metric == "pinv":
        H[:n_g, :n_g] = np.eye(n_g)
    elif metric == "inertia":
        r = asm.grasp_offsets(asm.create_data(), scene.q)
        H[:n_g, :n_g] = np.linalg.inv(virtual_inertia(r, 1.0))
    else:
        raise ParameterError(f"no reference for metric {metric!r}; use one of {STUDY_METRICS}")
    return H, None


def metric_cost(scene: Scene, metric: str, wrenches: Array, tau: Array) -> float:
    """The metric's own measure of an answer: ``F^T W F`` on the stacked grasp wrenches, or ``sum (tau/tau_max)^2``."""
    H, tau_scale = metric_hessian(scene, metric)
    if tau_scale is not None:
        return float(np.sum((tau * tau_scale) ** 2))
    return float(wrenches @ H[:12, :12] @ wrenches)


def static_optimum(scene: Scene, metric: str) -> Reference:
    """The independent reference of one static hold in ``metric`` (module docstring)."""
    from scipy.optimize import linprog

    g_a, g_u, J_a, J_u, limits = _static_terms(scene)
    nc = J_a.shape[0]
    n_s = nc - 12  # the table's normal force, if any
    # feasibility: min t s.t. |g_a - J_a^T lam| <= limits (1 + t), J_u^T lam = g_u, lam_table >= 0
    D = 1.0 / limits
    A_ub = np.vstack([np.hstack([-D[:, None] * J_a.T, -np.ones((J_a.shape[1], 1))]),
                      np.hstack([D[:, None] * J_a.T, -np.ones((J_a.shape[1], 1))])])  # fmt: skip
    b_ub = np.concatenate([1.0 - D * g_a, 1.0 + D * g_a])
    A_eq = np.hstack([J_u.T, np.zeros((J_u.shape[1], 1))])
    bounds = [(None, None)] * 12 + [(0.0, None)] * n_s + [(0.0, None)]
    cost = np.zeros(nc + 1)
    cost[-1] = 1.0
    lp = linprog(cost, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=g_u, bounds=bounds, method="highs-ds")
    if lp.status != 0:
        raise RuntimeError(f"the reference's feasibility LP failed: {lp.message}")
    excess = float(lp.x[-1])
    if excess > FEASIBILITY_TOL:
        return Reference(False, float("nan"), excess)
    return Reference(True, _clarabel_optimum(metric, scene, g_a, g_u, J_a, J_u, limits), 0.0)


def _clarabel_optimum(
    metric: str, scene: Scene, g_a: Array, g_u: Array, J_a: Array, J_u: Array, limits: Array
) -> float:
    """The metric's minimum over ``lam`` (Clarabel, tolerances 1e-10), its rows ``tau / tau_max``."""
    import clarabel
    import scipy.sparse as sp

    nc = J_a.shape[0]
    n_s = nc - 12
    H, tau_scale = metric_hessian(scene, metric)
    D = 1.0 / limits
    if tau_scale is not None:  # sum (tau/tau_max)^2, tau = g_a - J_a^T lam
        B = D[:, None] * J_a.T
        P = 2.0 * B.T @ B
        q = -2.0 * B.T @ (D * g_a)
    else:
        P, q = 2.0 * H, np.zeros(nc)
    # scale the objective to unit size so that the solver's absolute tolerances are relative ones
    s = max(float(np.max(np.abs(P))), 1e-300)
    rows = [J_u.T, -D[:, None] * J_a.T, D[:, None] * J_a.T]
    rhs = [g_u, 1.0 - D * g_a, 1.0 + D * g_a]
    if n_s:
        rows.append(-np.eye(nc)[12:])
        rhs.append(np.zeros(n_s))
    A = sp.csc_matrix(np.vstack(rows))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    cones = [clarabel.ZeroConeT(J_u.shape[1]), clarabel.NonnegativeConeT(A.shape[0] - J_u.shape[1])]
    solver = clarabel.DefaultSolver(sp.csc_matrix(np.triu(P / s)), q / s, A, np.concatenate(rhs), cones, settings)
    out = solver.solve()
    if out.status != clarabel.SolverStatus.Solved:
        raise RuntimeError(f"the reference's Clarabel solve failed: {out.status}")
    lam = np.asarray(out.x, dtype=float)
    tau = g_a - J_a.T @ lam
    return metric_cost(scene, metric, lam[:12], tau)


# ---------------------------------------------------------------------------------------------- the table
@dataclass
class Agreement:
    """Counts per ``(solver, metric)``: ``right``, ``failed``, ``wrong``; why each failure happened; the holds."""

    holds: int
    counts: dict[tuple[str, str], Counter[str]] = field(default_factory=dict)
    reasons: dict[tuple[str, str], Counter[str]] = field(default_factory=dict)
    wrong: list[str] = field(default_factory=list)
    infeasible: int = 0
    seconds: float = 0.0
    conditions: list[float] = field(default_factory=list)

    @property
    def total_wrong(self) -> int:
        """How many answers were wrong (the table's last columns, summed)."""
        return sum(c["wrong"] for c in self.counts.values())


def classify(scene: Scene, metric: str, out: LoadDistribution, ref: Reference) -> str:
    """``"right"`` or ``"wrong"`` for an answer that did not raise (module docstring)."""
    if out.feasible != ref.feasible:
        return "wrong"
    if not ref.feasible:
        return "right"
    F = np.concatenate([out.wrenches["left"], out.wrenches["right"]])
    cost = metric_cost(scene, metric, F, out.tau)
    return "right" if abs(cost - ref.cost) <= COST_RTOL * max(abs(ref.cost), 1e-300) else "wrong"


def _reason(exc: QPHybridError) -> str:
    status = getattr(exc, "status", None)
    text = str(status) if status else str(exc)
    return f"{type(exc).__name__}: {text.split(';')[0][:70]}"


def solver_agreement(
    holds: int = 100, seed: int = 0, solvers: tuple[str, ...] | None = None, metrics: tuple[str, ...] = STUDY_METRICS
) -> Agreement:
    """Every solver and metric on ``holds`` random static holds (:func:`random_holds`), against the reference."""
    names = available_solvers() if solvers is None else tuple(solvers)
    result = Agreement(holds)
    t0 = time.perf_counter()
    for spec in random_holds(holds, seed):
        scene = build_scene(spec)
        for metric in metrics:
            ref = static_optimum(scene, metric)
            result.infeasible += not ref.feasible
            for name in names:
                key = (name, metric)
                counts = result.counts.setdefault(key, Counter())
                try:
                    out = distribute_load(scene.assembly, scene.q, metric=metric, solver=name)
                except QPHybridError as exc:
                    counts["failed"] += 1
                    result.reasons.setdefault(key, Counter())[_reason(exc)] += 1
                    continue
                verdict = classify(scene, metric, out, ref)
                counts[verdict] += 1
                result.conditions.append(out.condition)
                if verdict == "wrong":
                    result.wrong.append(f"{name} {metric} {spec}: feasible {out.feasible} (reference {ref.feasible})")
    result.seconds = time.perf_counter() - t0
    return result


def agreement_report(result: Agreement, metrics: tuple[str, ...] = STUDY_METRICS) -> list[str]:
    """The agreement table as Markdown lines, then the failures' reasons and any wrong answer."""
    n = result.holds
    solvers = sorted({s for s, _ in result.counts}, key=list(available_solvers()).index)
    lines = [
        f"solver agreement: {n} random static holds of the study scene x {len(metrics)} metrics "
        f"({result.infeasible} of {n * len(metrics)} hold-metric pairs infeasible by the reference), "
        f"{result.seconds:.0f} s",
        "each cell: right / failed loudly / wrong",
        "",
        "| solver | " + " | ".join(metrics) + " |",
        "| --- |" + " --- |" * len(metrics),
    ]
    for s in solvers:
        cells = []
        for m in metrics:
            c = result.counts.get((s, m), Counter())
            cells.append(f"{c['right']} / {c['failed']} / {c['wrong']}")
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    failures = [(k, r) for k, r in result.reasons.items() if r]
    if failures:
        lines += ["", "failures:"]
        for (s, m), reasons in sorted(failures):
            for why, count in reasons.most_common():
                lines.append(f"  {s} {m}: {count} x {why}")
    if result.conditions:
        conds = np.asarray(result.conditions)
        lines += [
            "",
            f"condition number of the Hessians the solvers saw (reduced, scaled): median {np.median(conds):.3g}, "
            f"max {conds.max():.3g}",
        ]
    lines += ["", f"wrong answers: {result.total_wrong}"] + [f"  {w}" for w in result.wrong[:20]]
    return lines


def report(holds: int = 100, seed: int = 0, **kwargs: Any) -> tuple[list[str], int]:
    """``(lines, wrong)``: :func:`agreement_report` of :func:`solver_agreement` (``qphybrid bench solvers``)."""
    result = solver_agreement(holds, seed, **kwargs)
    return agreement_report(result), result.total_wrong


__all__ = [
    "COST_RTOL",
    "HOLD_RANGES",
    "Agreement",
    "Reference",
    "agreement_report",
    "classify",
    "metric_cost",
    "metric_hessian",
    "random_holds",
    "report",
    "solver_agreement",
    "static_optimum",
]
