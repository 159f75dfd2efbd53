"""Benchmarks shared by ``qphybrid bench`` and ``tests/benchmarks/``: the plant step and the controller step.

Speed is reported as ratios against a floor measured in the same run (these machines are noisy):

- the plant: one RK4 + projection step against an RK4 step built directly on ``pin.constraintDynamics``
  (two 7-DoF arms welded to a box; target <= 2x);
- the controller: one :meth:`qphybrid.qp.HybridQP.solve` step for two 7-DoF arms carrying a box pressed on a
  table, against ``pin.computeAllTerms`` + one raw ``daqp.solve`` of the same QP in the canonical variables
  ``[qdd, tau, lam]`` (target <= 2.5x), with each installed solver's step time.
"""

from __future__ import annotations

import functools
import timeit
from collections.abc import Callable, Sequence
from typing import Any, Literal

import daqp
import numpy as np
import pinocchio as pin

from formulations.assembly import Assembly
from formulations.dynamics import constraint_terms, gravity
from qphybrid.errors import QPSolveError
from qphybrid.qp import Command, HybridQP, ObjectAccelerationTask, posture_task
from qphybrid.solvers import Problem, available_solvers, get_solver
from sim.plant import Plant
from sim.scenes import two_arms_box, two_arms_box_on_table, two_arms_box_q

PLANT_DT = 1e-3
PLANT_TARGET = 2.0
QP_TARGET = 2.5
TABLE_ROWS = (0, 1, 3, 4, 5)
RESTART = 100


def _last(h: HybridQP) -> Problem:
    """The last problem ``h`` solved (it has solved one by the time this is called)."""
    if h.last_problem is None:
        raise RuntimeError("solve once before asking for the last problem")
    return h.last_problem


def best(fn: Callable[[], object], number: int = 500, repeat: int = 7) -> float:
    """Best per-call wall time of ``fn`` in microseconds."""
    fn()
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def best_pair(
    a: Callable[[], object], b: Callable[[], object], number: int = 500, repeat: int = 9
) -> tuple[float, float]:
    """Best per-call wall times of ``a`` and ``b`` [us], repeats interleaved (noise then slows both alike)."""
    ta, tb = best_interleaved([(a, number), (b, number)], repeat)
    return ta, tb


def best_interleaved(calls: Sequence[tuple[Callable[[], object], int]], repeat: int = 5) -> list[float]:
    """Best per-call wall time [us] of each ``(fn, number)``: ``repeat`` rounds, each timing every ``fn``
    ``number`` times in turn (the machine's noise then slows them alike)."""
    for fn, _ in calls:
        fn()
    times: list[list[float]] = [[] for _ in calls]
    for _ in range(repeat):
        for (fn, number), out in zip(calls, times, strict=True):
            out.append(timeit.timeit(fn, number=number) / number * 1e6)
    return [min(t) for t in times]


# ---------------------------------------------------------------------------------------------- the plant
class PinocchioRK4:
    """The baseline: classical RK4 on ``pin.integrate`` over ``pin.constraintDynamics`` (grasps as 6-D welds)."""

    def __init__(self, assembly: Assembly, dt: float) -> None:
        self.model = assembly.model
        self.data = self.model.createData()
        self.models = assembly.rigid_constraint_models()
        self.datas = [m.createData() for m in self.models]
        pin.initConstraintDynamics(self.model, self.data, self.models, self.datas)
        self.prox = pin.ProximalSettings(1e-12, 0.0, 1)
        self.S = assembly.S
        self.dt = dt

    def acc(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return pin.constraintDynamics(self.model, self.data, q, v, tau, self.models, self.datas, self.prox)

    def step(self, q: np.ndarray, v: np.ndarray, tau_act: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        model, dt = self.model, self.dt
        tau = self.S.T @ tau_act
        a1 = self.acc(q, v, tau)
        v2 = v + 0.5 * dt * a1
        a2 = self.acc(pin.integrate(model, q, 0.5 * dt * v), v2, tau)
        v3 = v + 0.5 * dt * a2
        a3 = self.acc(pin.integrate(model, q, 0.5 * dt * v2), v3, tau)
        v4 = v + dt * a3
        a4 = self.acc(pin.integrate(model, q, dt * v3), v4, tau)
        q_new = pin.integrate(model, q, dt / 6.0 * (v + 2.0 * (v2 + v3) + v4))
        return q_new, v + dt / 6.0 * (a1 + 2.0 * (a2 + a3) + a4)


def plant_scene() -> tuple[Assembly, np.ndarray, np.ndarray, np.ndarray]:
    """The box held by the minimum-norm gravity-holding torque, with a small consistent initial velocity.

    Both steppers restart from this state every ``RESTART`` steps, so every
    measured step is a typical one (a passive chain left alone would fall and
    whirl through near-singular postures, where the projection needs extra
    Gauss-Newton iterations).
    """
    asm = two_arms_box()
    q = two_arms_box_q(asm)
    v = asm.project_velocity(q, np.random.default_rng(0).normal(scale=0.05, size=asm.nv))
    data = asm.create_data()
    J = constraint_terms(asm, data, q, np.zeros(asm.nv)).J
    x = np.linalg.lstsq(np.hstack([asm.S.T, J.T]), gravity(asm.model, data, q), rcond=None)[0]
    return asm, q, v, x[: asm.n_actuated]


def plant_stepper(
    scene: tuple, method: Literal["rk4", "semi_implicit_euler"] = "rk4", projection: bool = True
) -> Callable[[], None]:
    asm, q, v, tau = scene
    plant = Plant(asm, PLANT_DT, method=method, projection=projection, check_stability=False, q0=q, v0=v)
    count = [0]

    def step():
        count[0] += 1
        if count[0] % RESTART == 0:
            plant.reset(q, v)
        plant.step(tau)

    return step


def baseline_stepper(scene: tuple) -> Callable[[], None]:
    asm, q, v, tau = scene
    base = PinocchioRK4(asm, PLANT_DT)
    state: list[Any] = [q.copy(), v.copy(), 0]

    def step():
        state[2] += 1
        if state[2] % RESTART == 0:
            state[0], state[1] = q.copy(), v.copy()
        state[0], state[1] = base.step(state[0], state[1], tau)

    return step


def plant_report() -> tuple[list[str], float]:
    """The plant step against the baseline, in one process: the report lines and the ratio."""
    scene = plant_scene()
    t_plant, t_base = best_pair(plant_stepper(scene), baseline_stepper(scene))
    ratio = t_plant / t_base
    lines = [
        "plant: two 7-DoF arms welded to a box, dt = 1 ms",
        f"  RK4 + projection (sim.plant.Plant)        {t_plant:8.1f} us",
        f"  RK4 on pin.constraintDynamics (baseline)  {t_base:8.1f} us",
        f"  ratio {ratio:.2f} (target <= {PLANT_TARGET})",
    ]
    return lines, ratio


# ---------------------------------------------------------------------------------------------- the controller
def qp_scene() -> tuple[Assembly, np.ndarray, np.ndarray, Command]:
    asm = two_arms_box_on_table(7)
    q = two_arms_box_q(asm)
    v = asm.project_velocity(q, 0.2 * np.random.default_rng(1).standard_normal(asm.nv))
    cmd = Command(
        tasks=(
            ObjectAccelerationTask(np.array([0.3, -0.2, 0.0, 0.0, 0.0, 0.2]), rows=TABLE_ROWS),
            posture_task(asm, q, v, q, weight=1e-3),
        ),
        lam=np.array([15.0]),
    )
    return asm, q, v, cmd


def design_form(h: HybridQP) -> Problem:
    """The last problem of ``h`` (``elimination="none"``) in the canonical variables ``[qdd, tau, lam, slacks]``.

    ``HybridQP`` gives each soft motion task residual variables ``e`` with rows
    ``L z - e = b`` and cost ``e^T D e / 2`` (a constant Hessian for DAQP);
    substituting ``e = L z - b`` gives the textbook weighted least-squares QP
    (``P += L^T D L``, ``q -= L^T D b``) without those rows and columns: the
    same optimization problem, and the floor's QP.
    """
    prob = _last(h)
    n0 = h.nz
    A, b, G = _arr(prob.A), _arr(prob.b), _arr(prob.G)
    rows_e = np.flatnonzero(np.any(A[:, n0:] != 0.0, axis=1))
    keep = np.setdiff1d(np.arange(prob.m_eq), rows_e)
    # [z; e] = T z + t on the rows L z - e = b (whatever else P holds, e.g. an augmented term)
    T = np.vstack([np.eye(n0), A[rows_e, :n0]])
    t = np.concatenate([np.zeros(n0), -b[rows_e]])
    out = Problem.stacked(n0, keep.size, prob.m_in)
    out.P[:] = T.T @ prob.P @ T
    out.q[:] = T.T @ (prob.P @ t + prob.q)
    _arr(out.A)[:] = A[keep, :n0]
    _arr(out.b)[:] = b[keep]
    _arr(out.G)[:] = G[:, :n0]
    _arr(out.h)[:] = _arr(prob.h)
    _arr(out.h_lower)[:] = _arr(prob.h_lower)
    return out


def _arr(x: np.ndarray | None) -> np.ndarray:
    """A problem block that the stacked layout always has."""
    if x is None:
        raise RuntimeError("expected a stacked problem with every block present")
    return x


def raw_daqp(problem: Problem) -> Callable[[], object]:
    """One stateless ``daqp.solve`` of ``problem`` (its own copies of the arrays, DAQP's layout, no checks)."""
    C, U, L, nb = problem._stacked  # type: ignore[misc]
    C, U, L = C.copy(), U.copy(), L.copy()
    L[nb + problem.m_in :] = U[nb + problem.m_in :]
    sense = np.zeros(U.size, dtype=np.intc)
    sense[nb + problem.m_in :] = 5
    P, q = problem.P.copy(), problem.q.copy()
    _, _, flag, _ = daqp.solve(P, q, C, U, L, sense)
    if flag != 1:
        raise RuntimeError(f"daqp failed on the floor's QP (flag {flag})")
    return lambda: daqp.solve(P, q, C, U, L, sense)


def qp_report(solvers: bool = True) -> tuple[list[str], float]:
    """The controller step against the floor, per elimination and per solver: the report lines and the ratio."""
    asm, q, v, cmd = qp_scene()
    qp = HybridQP(asm, solver="daqp")
    qp.solve(q, v, cmd)
    full = HybridQP(asm, solver="daqp", elimination="none")
    ref = full.solve(q, v, cmd)
    design = design_form(full)
    x = get_solver("daqp").solve(design).x
    if not np.allclose(x[: asm.nv], ref.qdd, atol=1e-9):
        raise RuntimeError("the floor's QP is not the controller's QP")
    data = asm.create_data()
    model = asm.model
    cat = best(lambda: pin.computeAllTerms(model, data, q, v), number=2000)
    raw_full = best(raw_daqp(design), number=1000)
    raw_red = best(raw_daqp(_last(qp)), number=1000)
    floor_full, floor_red = cat + raw_full, cat + raw_red
    lines = [
        "",
        f"scene: two 7-DoF arms + box on a table, nv={asm.nv}, {asm.n_constraints} constraint rows, 14 torques",
        f"pin.computeAllTerms                     {cat:8.1f} us",
        f"raw daqp.solve, full QP [qdd,tau,lam]   {raw_full:8.1f} us   (n={design.n}, "
        f"m_eq={design.m_eq}, m_in={design.m_in})",
        f"raw daqp.solve, reduced QP              {raw_red:8.1f} us   (n={_last(qp).n}, "
        f"m_eq={_last(qp).m_eq}, m_in={_last(qp).m_in})",
        f"floor (full QP)                         {floor_full:8.1f} us",
        f"floor (reduced QP)                      {floor_red:8.1f} us",
        "",
        "controller step by elimination (daqp):",
    ]
    steps = {}
    for elim in ("none", "torques", "reduced"):
        h = HybridQP(asm, solver="daqp", elimination=elim)
        h.solve(q, v, cmd)
        steps[elim] = best(functools.partial(h.solve, q, v, cmd))
        lines.append(
            f"  {elim:8s} n={_last(h).n:3d}  {steps[elim]:8.1f} us   x{steps[elim] / floor_full:5.2f} full floor"
            f"   x{steps[elim] / floor_red:5.2f} reduced floor"
        )
    lines += ["", "controller step by solver (reduced):", f"  {'solver':16s} {'step [us]':>10s} {'x full floor':>13s}"]
    per_solver: dict[str, float] = {}
    for name in available_solvers() if solvers else ("daqp",):
        h = HybridQP(asm, solver=name)
        try:
            h.solve(q, v, cmd)
        except QPSolveError as exc:  # a backend that cannot do this QP is reported, not hidden
            lines.append(f"  {name:16s} {'failed':>10s}   ({exc.status})")
            continue
        per_solver[name] = best(functools.partial(h.solve, q, v, cmd), number=50, repeat=3)
        lines.append(f"  {name:16s} {per_solver[name]:10.1f} {per_solver[name] / floor_full:13.2f}")
    a_t = np.array([0.3, -0.2, 0.0, 0.0, 0.0, 0.2])
    build = best(
        lambda: Command(
            tasks=(ObjectAccelerationTask(a_t, rows=TABLE_ROWS), posture_task(asm, q, v, q, weight=1e-3)),
            lam=np.array([15.0]),
        ),
        number=2000,
    )
    lines += ["", f"building this Command (the law's side, not in the step): {build:.1f} us"]
    fastest = min(per_solver, key=per_solver.__getitem__)
    step = min(steps["reduced"], per_solver[fastest])
    ratio = step / floor_full
    lines += [
        "",
        f"fastest solver: {fastest}; step {step:.1f} us = {ratio:.2f} x the floor (full QP), "
        f"{step / floor_red:.2f} x the floor (reduced QP); target {QP_TARGET} x",
    ]
    return lines, ratio
