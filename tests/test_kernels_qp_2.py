"""The QP step's fused kernels and shortcuts, each against the path it replaces or the NumPy formula.

The decoding of a step in one compiled pass (:func:`qphybrid.elimination._decode_step`), the
optimality measures with the finiteness of ``x`` (:func:`qphybrid.optimality._stacked_measures`),
the joint-limit sides written by their kernel, the posture target into a buffer, the
regularization decided once per layout, the solution's cached properties, and the shape checks
remembered by the elimination and the writer: the references are the NumPy formulas, the kernels
they fuse, or the general path run on the same problem.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from formulations.errors import ShapeError
from qphybrid.command import Command
from qphybrid.controller import _posture_into
from qphybrid.elimination import _decode, _decode_step
from qphybrid.optimality import _stacked_eval, gradient_floor, stacked_check
from qphybrid.problem import Problem
from qphybrid.qp import HybridQP, ObjectAccelerationTask, _torque_limit_active, posture_task
from qphybrid.terms.joint_limits import _active, _bounds, _bounds_sides
from qphybrid.terms.regularization import Regularization
from tests.scenes import two_arms_box, two_arms_box_on_table, two_arms_box_q

RNG = np.random.default_rng(20261222)


def close(a, b):
    s = 1.0 + (np.abs(b).max() if np.size(b) else 0.0)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * s)


# --------------------------------------------------------------------------- the decoding of a step


@pytest.mark.parametrize("reduced", [True, False])
@pytest.mark.parametrize(("na", "nu", "nc", "n_jl"), [(14, 6, 13, 14), (14, 6, 13, 0), (2, 0, 1, 2), (3, 6, 0, 1)])
def test_decode_step_equals_the_kernels_it_fuses(reduced, na, nu, nc, n_jl):
    nv = na + nu
    nq = na if reduced else nv
    M = RNG.standard_normal((nv, nv))
    M_a, h_a = M[:na, :nq], RNG.standard_normal(na)
    J = RNG.standard_normal((nc, nv))
    J_aT = J[:, :na].T
    K, k0 = RNG.standard_normal((nu, nc)), RNG.standard_normal(nu)
    z = RNG.standard_normal(nq + nc + 2)
    box = np.array([-0.5 * np.ones(na), 0.5 * np.ones(na)])
    box[:, 0] = [0.5, -0.5]  # at both sides: the lower one wins
    vx = np.sort(RNG.choice(nv, size=n_jl, replace=False)).astype(np.intp)
    jl = RNG.standard_normal((4, n_jl))
    jl[2] -= 0.5
    jl[3] += 0.5
    out, flags = np.full(nv + na, np.nan), np.full(na + n_jl, 7, np.int8)
    s0, s1 = nq + nc, z.size
    n_tau, n_jl_active, best = _decode_step(z, M_a, h_a, J_aT, K, k0, nq, reduced, box, vx, jl, out, flags, s0, s1)
    assert best == max(z[s0:s1].tolist()) and type(best) is float
    assert _decode_step(z, M_a, h_a, J_aT, K, k0, nq, reduced, box, vx, jl, out, flags, s1, s1)[2] == 0.0
    qdd_ref, tau_ref = _decode(z, M_a, h_a, J_aT, K, k0, nq, reduced)
    qdd_ref = qdd_ref if reduced else z[:nv]
    np.testing.assert_array_equal(out[:nv], qdd_ref)  # the same sums in the same order
    np.testing.assert_array_equal(out[nv:], tau_ref)
    lam = z[nq : nq + nc]
    close(out[nv:], M_a @ z[:nq] + h_a - J_aT @ lam)  # and the formula
    t_flags = _torque_limit_active(tau_ref, box[0], box[1])
    j_flags = _active(qdd_ref, vx, jl[2], jl[3])
    np.testing.assert_array_equal(flags[:na], t_flags)
    np.testing.assert_array_equal(flags[na:], j_flags)
    assert (n_tau, n_jl_active) == (np.count_nonzero(t_flags), np.count_nonzero(j_flags))


def cooperative_qp(table=False, **options):
    asm = two_arms_box_on_table(7) if table else two_arms_box(7)
    q = two_arms_box_q(asm)
    v = asm.project_velocity(q, 0.5 * RNG.standard_normal(asm.nv))
    return asm, q, v, HybridQP(asm, **options)


def command(asm, q, v, hard=True):
    xdd = 0.3 * RNG.standard_normal(6)
    return Command(tasks=(ObjectAccelerationTask(xdd, hard=hard), posture_task(asm, q, v, q)))


@pytest.mark.parametrize("elimination", ["reduced", "torques", "none"])
@pytest.mark.parametrize("tight", [False, True])
def test_solution_equals_the_decoding_it_replaces(elimination, tight):
    """The solution's fields and cached properties, against ``Elimination.decode`` and the properties' own code."""
    asm, q, v, qp = cooperative_qp(elimination=elimination, torque_limits=5.0 if tight else None)
    sol = qp.solve(q, v, command(asm, q, v, hard=not tight))
    x = sol.result.x
    qdd, tau, lam = qp.elim.decode(x)
    np.testing.assert_array_equal(sol.qdd, qdd)
    np.testing.assert_array_equal(sol.tau, tau)
    np.testing.assert_array_equal(sol.lam, lam)
    np.testing.assert_array_equal(sol.limit_active, _torque_limit_active(tau, qp._lo_active, qp._hi_active))
    np.testing.assert_array_equal(sol.joint_limit_active, qp.joint_limits.active(qdd))
    fresh = dataclasses.replace(sol)  # no cached values: the properties compute them
    assert "max_slack" in sol.__dict__
    assert sol.max_slack == fresh.max_slack and type(sol.max_slack) is float
    assert sol.active_limits == fresh.active_limits
    assert sol.active_joint_limits == fresh.active_joint_limits
    assert bool(sol.active_limits) == tight
    # a kept solution keeps its arrays: the next step writes fresh ones
    kept = sol.tau.copy(), sol.qdd.copy(), sol.limit_active.copy()
    qp.solve(q, v, command(asm, q, v, hard=not tight))
    np.testing.assert_array_equal(sol.tau, kept[0])
    np.testing.assert_array_equal(sol.qdd, kept[1])
    np.testing.assert_array_equal(sol.limit_active, kept[2])


# --------------------------------------------------------------------------- the optimality measures


def stacked_problem(n, m_eq, m_in, bounds, scale=None):
    prob = Problem.stacked(n, m_eq, m_in, bounds=bounds)
    B = RNG.standard_normal((n, n))
    prob.P[:] = B @ B.T
    prob.q[:] = RNG.standard_normal(n)
    C, U, L, nb = prob._stacked
    C[:] = RNG.standard_normal(C.shape)
    U[:] = RNG.standard_normal(U.shape) + 1.0
    L[: nb + m_in] = U[: nb + m_in] - 2.0
    L[nb + 1] = -np.inf  # a one-sided row
    if scale is not None:
        object.__setattr__(prob, "objective_scale", scale)
    return prob


@pytest.mark.parametrize(("n", "m_eq", "m_in", "bounds"), [(6, 2, 5, False), (6, 2, 5, True), (4, 0, 3, False)])
@pytest.mark.parametrize("scale", [None, 1e3])
def test_stacked_measures_equal_the_python_formulas(n, m_eq, m_in, bounds, scale):
    """:func:`stacked_check` as its docstring says it, in NumPy, with and without an objective scale."""
    prob = stacked_problem(n, m_eq, m_in, bounds, scale)
    C, U, L, nb = prob._stacked
    x = RNG.standard_normal(n)
    d = RNG.standard_normal(nb + m_in + m_eq)
    viol, kkt = stacked_check(prob, x, d)
    finite, viol2, kkt2 = _stacked_eval(prob, x, d)
    assert finite and viol2 == viol and tuple(kkt2) == tuple(kkt)
    k = nb + m_in
    L[k:] = U[k:]
    r = np.concatenate([x[:nb], C @ x])
    s = prob.P @ x + prob.q + C.T @ d[nb:]
    s[:nb] += d[:nb]
    big = max(np.sum((prob.P @ x) ** 2), np.sum(prob.q**2))
    if scale:
        big = max(big, gradient_floor(prob) ** 2)
    worst = max(np.max(r - U), np.max(L - r))
    scale_r = 1.0 + np.max(np.abs(r))
    di = d[:k]
    gap = np.sum(np.maximum(di, 0) * np.minimum(np.abs(U[:k] - r[:k]), 1e30))
    gap += np.sum(np.maximum(-di, 0) * np.minimum(np.abs(r[:k] - L[:k]), 1e30))
    gap = max(gap - 1e-10 * scale_r * np.sum(np.abs(di)), 0.0)
    size = max(abs(x @ prob.P @ x), abs(prob.q @ x), scale or 0.0)
    np.testing.assert_allclose(viol, max(worst, 0.0) / scale_r, rtol=1e-12)
    np.testing.assert_allclose(kkt.stationarity, np.sqrt(np.sum(s**2) / big), rtol=1e-10)
    np.testing.assert_allclose(kkt.complementarity, gap / size, rtol=1e-10)
    assert kkt.dual_feasibility == 0.0


def test_stacked_measures_flag_a_non_finite_point():
    prob = stacked_problem(5, 1, 3, False)
    d = np.zeros(4)
    for bad in (np.nan, np.inf, -np.inf):
        x = RNG.standard_normal(5)
        x[3] = bad
        assert not _stacked_eval(prob, x, d)[0]
    assert _stacked_eval(prob, np.full(5, 1e200), d)[0]  # finite, though x @ x overflows


def test_no_rows():
    prob = Problem.stacked(3, 0, 0)
    prob.P[:] = np.eye(3)
    x = RNG.standard_normal(3)
    viol, kkt = stacked_check(prob, x, np.zeros(0))
    assert viol == 0.0 and kkt.dual_feasibility == kkt.complementarity == 0.0
    np.testing.assert_allclose(kkt.stationarity, np.linalg.norm(x + prob.q) / np.linalg.norm(x), rtol=1e-12)


# --------------------------------------------------------------------------- joint-limit sides, posture


def test_bounds_sides_write_the_soft_rows_sides():
    _asm, q, v, qp = cooperative_qp()
    jl = qp.joint_limits
    n = jl.size
    h = np.full(2 * n, np.nan)
    out_ref = jl._out.copy()
    _bounds(jl._C, q, v, jl._qxi, jl._vx, jl._open, out_ref, 1e-6)
    _bounds_sides(jl._C, q, v, jl._qxi, jl._vx, jl._open, jl._out, 1e-6, h)
    np.testing.assert_array_equal(jl._out, out_ref)
    np.testing.assert_array_equal(h, np.concatenate([out_ref[1], -out_ref[0]]))  # Writer.ineq_sides' layout


def test_posture_into_equals_the_formula():
    q, v, q_ref = RNG.standard_normal(16), RNG.standard_normal(14), RNG.standard_normal(16)
    out = np.full(14, np.nan)
    _posture_into(q, v, q_ref, 25.0, 10.0, out)
    np.testing.assert_array_equal(out, 25.0 * (q_ref[:14] - q[:14]) - 10.0 * v)


# --------------------------------------------------------------------------- regularization once per layout


@pytest.mark.parametrize(
    "options", [{}, {"load_sharing": "torque"}, {"elimination": "torques"}, {"baumgarte": (1.0, 1.0)}]
)
@pytest.mark.parametrize("lam", [None, "hard", "soft"])
@pytest.mark.parametrize("table", [False, True])
def test_regularization_decided_per_layout_equals_the_general_path(options, lam, table):
    asm, q, v, qp = cooperative_qp(table, **options)
    kw = {}
    if lam is not None and qp.n_surf:
        kw = {"lam": np.ones(qp.n_surf), "lam_hard": lam == "hard"}
    cmd = Command(tasks=command(asm, q, v, hard=not table).tasks, **kw)  # (on the table: 6 hard rows overdetermine)
    qp.solve(q, v, cmd)
    lay = qp._last
    reg = next(t for t in lay.terms if isinstance(t, Regularization))
    P_fast, q_fast = lay.problem.P.copy(), lay.problem.q.copy()
    diag, reg._diag = reg._diag, None  # the general path, on the same rows
    fixed, reg._fixed = reg._fixed, None
    lay.step(qp.context, cmd)
    reg._diag, reg._fixed = diag, fixed
    np.testing.assert_array_equal(lay.problem.P, P_fast)
    np.testing.assert_array_equal(lay.problem.q, q_fast)


def test_regularization_general_path_when_the_posture_weight_is_zero():
    asm, q, v, qp = cooperative_qp()
    tasks = command(asm, q, v).tasks
    zero = dataclasses.replace(tasks[1], weight=0.0)
    cmd = Command(tasks=(tasks[0], zero))
    qp.solve(q, v, cmd)
    lay = qp._last
    reg = next(t for t in lay.terms if isinstance(t, Regularization))
    assert reg._diag is not None  # the layout is the same; the step's weight sends it to the general path
    P_fast = lay.problem.P.copy()
    diag, reg._diag = reg._diag, None
    lay.step(qp.context, cmd)
    reg._diag = diag
    np.testing.assert_array_equal(lay.problem.P, P_fast)


# --------------------------------------------------------------------------- remembered checks


def test_elimination_remembers_only_fitting_shapes():
    asm, q, v, qp = cooperative_qp()
    qp.solve(q, v, command(asm, q, v))
    el = qp.elim
    A, b = np.zeros((3, el.nz + 2)), np.zeros(3)
    el.qdd_rows(np.zeros((3, el.nv)), A, b)
    for L, bb in ((np.zeros((3, el.nv + 1)), b), (np.zeros((2, el.nv)), b), (np.zeros((3, el.nv)), np.zeros(2))):
        with pytest.raises(ShapeError):
            el.qdd_rows(L, A, bb)
    el.qdd_rows(np.zeros((3, el.nv)), A, b)  # still fits
    with pytest.raises(ShapeError):
        el.tau_box(np.zeros((qp.na, el.nz)), qp.tau_lo, qp.tau_hi, np.zeros(qp.na - 1), np.zeros(qp.na - 1))


def test_torque_box_writer_checks_new_bounds():
    asm, q, v, qp = cooperative_qp()
    sol = qp.solve(q, v, command(asm, q, v))
    lay = qp._last
    box = next(t for t in lay.terms if t.name == "torque_limits")
    w = lay.writers[lay.terms.index(box)]
    assert w._box == (box.lower, box.upper)
    h_before = w.h.copy()
    w.ineq_tau(None, box.lower.copy(), box.upper.copy())  # equal values, new arrays: the checked path
    np.testing.assert_array_equal(w.h, h_before)
    with pytest.raises((ShapeError, ValueError)):
        w.ineq_tau(None, box.lower[:-1].copy(), box.upper[:-1].copy())
    assert sol.tau.shape == (qp.na,)


def test_a_subclass_with_its_own_fill_is_filled():
    from qphybrid.terms import Unilateral, WrenchMetric

    class Counted(Unilateral):
        calls = 0

        def fill(self, w, ctx, command):
            Counted.calls += 1

    assert not Unilateral.fills and not WrenchMetric.fills and Counted.fills
    asm, q, v, qp = cooperative_qp()
    term = Counted(qp)
    term.name = "extra_unilateral"
    qp2 = HybridQP(asm, limits=[term])
    qp2.solve(q, v, command(asm, q, v))
    assert Counted.calls == 1


def test_restore_copies_the_base_objective():
    from qphybrid.assembler import _restore

    P, q = np.full((5, 5), np.nan), np.full(5, np.nan)
    P_base, q_base = RNG.standard_normal((5, 5)), RNG.standard_normal(5)
    _restore(P, P_base, q, q_base)
    np.testing.assert_array_equal(P, P_base)
    np.testing.assert_array_equal(q, q_base)


def test_layout_step_equals_begin_then_fill():
    asm, q, v, qp = cooperative_qp()
    cmd = command(asm, q, v)
    qp.solve(q, v, cmd)
    lay = qp._last
    prob = lay.problem
    lay.step(qp.context, cmd)
    stepped = prob.P.copy(), prob.q.copy(), prob._stacked[0].copy(), prob._stacked[1].copy()
    prob.P[:] = np.nan
    prob.q[:] = np.nan
    lay.begin()
    lay.fill(qp.context, cmd)
    for a, b in zip(stepped, (prob.P, prob.q, prob._stacked[0], prob._stacked[1]), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("negate", [False, True])
@pytest.mark.parametrize("elimination", ["reduced", "torques"])
def test_eq_qdd_with_its_right_hand_side_equals_the_copy_first_path(negate, elimination):
    from qphybrid.elimination import _qdd_rows_from, _qdd_rows_reduced

    asm, q, v, qp = cooperative_qp(elimination=elimination)
    qp.solve(q, v, command(asm, q, v))
    el = qp.elim
    L = RNG.standard_normal((4, el.nv))
    rhs = RNG.standard_normal(4)
    A1, b1 = np.zeros((4, el.nz)), np.zeros(4)
    A2, b2 = np.zeros((4, el.nz)), np.zeros(4)
    el.qdd_rows_from(L, A1, b1, rhs, -1.0 if negate else 1.0)
    b2[:] = -rhs if negate else rhs
    el.qdd_rows(L, A2, b2)
    np.testing.assert_array_equal(A1, A2)
    np.testing.assert_array_equal(b1, b2)
    if el.reduced:  # the kernel alone
        A3, b3 = np.zeros((4, el.nz)), np.full(4, np.nan)
        _qdd_rows_from(L, el.K, el.k0, A3, b3, el.lam.start, False, rhs, -1.0 if negate else 1.0)
        A4, b4 = np.zeros((4, el.nz)), -rhs if negate else rhs.copy()
        _qdd_rows_reduced(L, el.K, el.k0, A4, b4, el.lam.start, False)
        np.testing.assert_array_equal(A3, A4)
        np.testing.assert_array_equal(b3, b4)
    # a right-hand side NumPy broadcasts, or casts, takes the copy-first path
    A5, b5 = np.zeros((4, el.nz)), np.zeros(4)
    el.qdd_rows_from(L, A5, b5, np.array([2.0]), 1.0)
    A6, b6 = np.zeros((4, el.nz)), np.full(4, 2.0)
    el.qdd_rows(L, A6, b6)
    np.testing.assert_array_equal(b5, b6)
    el.qdd_rows_from(L, A5, b5, np.arange(4), 1.0)
    b7 = np.arange(4.0)
    el.qdd_rows(L, A6, b7)
    np.testing.assert_array_equal(b5, b7)
    with pytest.raises((ShapeError, ValueError)):  # as qdd_rows: ShapeError, or NumPy's for "torques"
        el.qdd_rows_from(np.zeros((4, el.nv + 1)), A1, b1, rhs, 1.0)


@pytest.mark.parametrize("options", [{}, {"load_sharing": "torque"}, {"weights": None}])
@pytest.mark.parametrize("lam", [None, "hard", "soft"])
@pytest.mark.parametrize("tau", [True, False])
@pytest.mark.parametrize("table", [False, True])
def test_regularization_fixed_without_tasks_equals_the_general_path(options, lam, tau, table):
    """A torque-level command (no motion task): the decisions fixed by the layout, as the general path makes them."""
    from qphybrid.command import Weights

    if "weights" in options:
        options = {"weights": Weights(load_sharing=1e-12)}
    _asm, q, v, qp = cooperative_qp(table, **options)
    kw = {}
    if lam is not None and qp.n_surf:
        kw = {"lam": np.ones(qp.n_surf), "lam_hard": lam == "hard"}
    if tau:
        kw["tau"] = RNG.standard_normal(qp.na)
    cmd = Command(**kw)
    qp.solve(q, v, cmd)
    lay = qp._last
    reg = next(t for t in lay.terms if isinstance(t, Regularization))
    if tau or options.get("load_sharing") == "torque":
        assert (reg._fixed is not None) == (lam != "soft" or not qp.n_surf)
    P_fast, q_fast = lay.problem.P.copy(), lay.problem.q.copy()
    fixed, reg._fixed = reg._fixed, None
    diag, reg._diag = reg._diag, None
    lay.step(qp.context, cmd)
    reg._fixed, reg._diag = fixed, diag
    np.testing.assert_array_equal(lay.problem.P, P_fast)
    np.testing.assert_array_equal(lay.problem.q, q_fast)
