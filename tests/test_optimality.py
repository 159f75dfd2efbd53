"""The KKT check of every solve (``qphybrid.optimality``), and the fallback solver.

References: the hand-solved QP of ``tests/test_solvers.py`` (its exact primal and duals), and
backends that return chosen points and duals, so that each KKT condition can be broken alone.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from formulations.errors import ParameterError
from qphybrid.errors import QPSolveError, SolverNotFound
from qphybrid.optimality import KKT, estimate_duals, kkt_residuals
from qphybrid.solvers import FallbackSolver, Problem, QPSolver, _Raw, available_solvers, get_solver
from tests.test_solvers import random_problem, registered, tiny_problem  # noqa: F401  (a fixture)


class _Fixed(QPSolver):
    """A backend that answers with a given point and duals, claiming success."""

    def __init__(self, name: str, x, y=None, z=None, z_box=None, **options) -> None:
        super().__init__(name, **options)
        self.answer = (np.asarray(x, float), y, z, z_box)

    def _solve(self, problem, warm):
        x, y, z, zb = self.answer
        return _Raw(x.copy(), y, z, zb, True, "claimed optimal", 1)


def test_the_exact_optimum_has_zero_residuals():
    prob, x, y, z_box = tiny_problem()
    kkt, estimated = kkt_residuals(prob, x, y, np.zeros(1), z_box)
    assert not estimated
    assert max(kkt) < 1e-15
    res = _Fixed("exact", x, y, np.zeros(1), z_box).solve(prob)
    assert isinstance(res.kkt, KKT) and max(res.kkt) < 1e-15 and not res.duals_estimated


def test_a_feasible_point_that_is_not_the_optimum_fails_stationarity():
    prob, *_ = tiny_problem()
    other = np.array([0.6, 0.4])  # on the equality and within every bound, but not optimal
    assert prob.violation(other) == 0.0
    y_ls = np.array([-1.5])  # no inequality dual (none is active at this point): stationarity cannot hold
    kkt, _ = kkt_residuals(prob, other, y_ls, np.zeros(1), np.zeros(2))
    # P x + q + A^T y = (0.9, -1.8) against the largest term |P x| = 1.4 (|q| = 1, |A^T y| = 1.5)
    assert kkt.stationarity == pytest.approx(1.8 / 1.5) and kkt.complementarity == 0.0
    message = r"not optimal: stationarity residual [0-9.e+-]+ \(relative\) > optimality_tol"
    with pytest.raises(QPSolveError, match=message) as exc:
        _Fixed("near", other, y_ls, np.zeros(1), np.zeros(2)).solve(prob)
    assert exc.value.status.startswith("not optimal: stationarity")
    np.testing.assert_array_equal(exc.value.x, other)


def test_a_dual_of_the_wrong_sign_fails_dual_feasibility():
    # min 1/2 x^2 - x s.t. x <= 2 (inactive): optimum x = 1, z = 0.  A dual pushing on a side that does
    # not exist (h_lower = -inf) breaks dual feasibility even when stationarity is patched with q.
    prob = Problem(np.eye(1), np.array([-1.0]), G=np.eye(1), h=np.array([2.0]))
    kkt, _ = kkt_residuals(prob, np.array([1.5]), None, np.array([-0.5]), None)
    assert kkt.stationarity < 1e-15  # 1.5 - 1 - 0.5 = 0
    assert kkt.dual_feasibility == pytest.approx(1.0)  # the only dual, all of it of the wrong sign
    with pytest.raises(QPSolveError, match="not optimal: dual feasibility residual"):
        _Fixed("sign", [1.5], None, np.array([-0.5])).solve(prob)


def test_a_dual_on_an_inactive_row_fails_complementarity():
    # min 1/2 x^2 s.t. x <= 1: x = 0.5 with z = -0.5 would be stationary only with a lower side; give the
    # row a far lower side: the dual is of the right sign but the row is 1.5 from it
    prob = Problem(np.eye(1), np.zeros(1), G=np.eye(1), h=np.array([1.0]), h_lower=np.array([-1.0]))
    kkt, _ = kkt_residuals(prob, np.array([0.5]), None, np.array([-0.5]), None)
    assert kkt.stationarity < 1e-15 and kkt.dual_feasibility == 0.0
    # duality gap |z| * 1.5 against the objective's size x P x = 0.25
    assert kkt.complementarity == pytest.approx(0.5 * 1.5 / 0.25)
    with pytest.raises(QPSolveError, match="not optimal: complementarity residual"):
        _Fixed("compl", [0.5], None, np.array([-0.5])).solve(prob)


def test_missing_duals_are_estimated_and_still_catch_a_wrong_point():
    prob, x, *_ = tiny_problem()
    res = _Fixed("no duals", x).solve(prob)  # the optimum, without duals
    assert res.duals_estimated and max(res.kkt) < 1e-12
    d, d_box = estimate_duals(prob, x)
    np.testing.assert_allclose(d, [0.0, -2.325], atol=1e-12)  # [z; y] of the hand solution
    np.testing.assert_allclose(d_box, [0.0, 2.6], atol=1e-12)
    with pytest.raises(QPSolveError, match=r"not optimal: .* \(duals estimated: the backend returned none\)"):
        _Fixed("no duals", [0.6, 0.4]).solve(prob)


@pytest.mark.parametrize("name", available_solvers())
def test_every_backend_passes_the_check_on_random_qps(name):
    for seed in (1, 2, 3):
        res = get_solver(name).solve(random_problem(seed))
        assert res.kkt is not None and max(res.kkt) <= 1e-6


def test_an_optimum_at_zero_is_measured_against_a_change_that_matters():
    """min |x|^2 / 2 under rows of order one: the optimum is x = 0 with q = 0, where every term of
    stationarity is round-off.  An interior-point answer 1e-10 off is right; one 1e-4 off is not."""
    from qphybrid.optimality import gradient_floor, stacked_check

    rows = dict(G=np.eye(2), h=np.ones(2), h_lower=-np.ones(2))
    bare = Problem(np.eye(2), np.zeros(2), **rows)
    scaled = Problem(4.0 * np.eye(2), np.zeros(2), **rows, objective_scale=1e-2)
    assert gradient_floor(bare) == 0.0
    assert gradient_floor(scaled) == pytest.approx(np.sqrt(1e-2 * 4.0))  # sqrt(S |P|_max), hand-computed
    z = np.zeros(2)
    near, far = np.array([1e-10, -2e-10]), np.array([1e-4, 0.0])
    assert kkt_residuals(bare, near, None, z, None)[0].stationarity == pytest.approx(1.0)  # no scale: says nothing
    assert kkt_residuals(scaled, near, None, z, None)[0].stationarity < 1e-8
    assert kkt_residuals(scaled, far, None, z, None)[0].stationarity > 1e-3
    st = dataclasses.replace(_stacked(scaled), objective_scale=1e-2)
    assert stacked_check(st, near, np.zeros(2))[1].stationarity < 1e-8
    assert stacked_check(st, far, np.zeros(2))[1].stationarity > 1e-3


def test_optimality_tol_is_validated_and_used():
    prob, _, y, z_box = tiny_problem()
    with pytest.raises(ParameterError, match="optimality_tol must be a positive number, got -1"):
        get_solver("daqp", optimality_tol=-1)
    loose = _Fixed("loose", [0.6, 0.4], y, np.zeros(1), z_box, optimality_tol=1.0)
    assert loose.solve(prob).x[0] == 0.6  # a tolerance of 1 accepts it


def test_a_fallback_solver_answers_when_the_first_fails(registered):  # noqa: F811
    registered("test:wrong", lambda name, **kw: _Fixed(name, [0.6, 0.4], **kw))
    prob, x, *_ = tiny_problem()
    solver = get_solver("test:wrong", fallback="quadprog")
    assert isinstance(solver, FallbackSolver) and solver.name == "test:wrong"
    res = solver.solve(prob)
    np.testing.assert_allclose(res.x, x, atol=1e-9)
    assert res.solver == "quadprog" and "fallback after test:wrong" in res.status
    assert solver.fallbacks == 1 and "not optimal" in str(solver.last_failure)
    registered("test:wrong2", lambda name, **kw: _Fixed(name, [0.7, 0.3], **kw))
    with pytest.raises(QPSolveError, match="fallback 'test:wrong2' failed too") as exc:
        get_solver("test:wrong", fallback="test:wrong2").solve(prob)
    assert exc.value.solver == "test:wrong2"


def test_fallback_names_are_checked():
    with pytest.raises(SolverNotFound, match="nosuch"):
        get_solver("daqp", fallback="nosuch")
    with pytest.raises(ParameterError, match="fallback must differ from the solver"):
        get_solver("daqp", fallback="daqp")


def _stacked(prob: Problem) -> Problem:
    st = Problem.stacked(prob.n, prob.m_eq, prob.m_in)
    for name in ("P", "q", "A", "b", "G", "h", "h_lower"):
        if getattr(prob, name) is not None:  # a stacked problem's h_lower starts at -inf
            getattr(st, name)[:] = getattr(prob, name)
    return st


def test_the_fast_check_of_stacked_problems_measures_the_same():
    from qphybrid.optimality import stacked_check

    prob = _stacked(random_problem(3))
    res = get_solver("daqp").solve(prob)
    d = np.concatenate([res.z, res.y])
    viol, fast = stacked_check(prob, res.x, d)
    full, _ = kkt_residuals(prob, res.x, res.y, res.z, None)
    assert viol == pytest.approx(prob.violation(res.x), abs=1e-14)  # both round-off: sums in another order
    assert max(fast) < 1e-12 and max(full) < 1e-12
    # a moved point: both see the same stationarity and complementarity
    x = res.x + 1e-3
    viol, fast = stacked_check(prob, x, d)
    full, _ = kkt_residuals(prob, x, res.y, res.z, None)
    assert viol == pytest.approx(prob.violation(x), rel=1e-12)
    assert 0.1 * full.stationarity < fast.stationarity < 10 * full.stationarity  # 2-norms against inf-norms
    assert fast.complementarity == pytest.approx(full.complementarity, rel=1e-9)
    # a dual pushing against an absent side: the fast check flags it as a huge gap
    one = Problem(np.eye(1), np.array([-1.0]), G=np.eye(1), h=np.array([2.0]), A=np.zeros((1, 1)), b=np.zeros(1))
    lone = _stacked(one)
    _, fast = stacked_check(lone, np.array([1.5]), np.array([-0.5, 0.0]))
    assert fast.complementarity > 1e20


def _check_by_formula(prob: Problem, x: np.ndarray, d: np.ndarray) -> tuple[float, float, float]:
    """``stacked_check``'s three figures written out in NumPy from its docstring (the reference)."""
    C, U, L, nb = prob._stacked
    k = nb + prob.m_in
    lo = np.where(np.arange(U.size) >= k, U, L)
    r = np.concatenate((x, C @ x))[-U.size :] if nb else C @ x
    Px = prob.P @ x
    s = Px + prob.q + C.T @ d[nb:] + np.concatenate((d[:nb], np.zeros(x.size - nb)))
    stat = np.linalg.norm(s) / max(np.linalg.norm(Px), np.linalg.norm(prob.q))
    scale = 1.0 + np.abs(r).max()
    viol = max(0.0, (r - U).max(), (lo - r).max()) / scale
    up, down = np.maximum(d[:k], 0.0), np.maximum(-d[:k], 0.0)
    gap_hi = np.minimum(np.abs(U - r)[:k], 1e30)
    gap_lo = np.minimum(np.abs(r - lo)[:k], 1e30)
    gap = max(up @ gap_hi + down @ gap_lo - 1e-10 * scale * (up + down).sum(), 0.0)
    return viol, stat, gap / max(abs(x @ Px), abs(prob.q @ x))


@pytest.mark.parametrize("seed", range(6))
def test_the_compiled_check_equals_its_formulas_with_bounds_and_both_sides(seed):
    from qphybrid.optimality import stacked_check

    rng = np.random.default_rng(seed)
    base = random_problem(seed)
    n = base.n
    st = Problem.stacked(n, base.m_eq, base.m_in, bounds=seed % 2 == 0)
    for name in ("P", "q", "A", "b", "G", "h"):
        getattr(st, name)[:] = getattr(base, name)
    st.h_lower[:] = np.where(rng.random(base.m_in) < 0.5, -np.inf, st.h - 3.0)  # one- and two-sided rows
    if st.lb is not None:
        st.lb[:] = -1.0
        st.ub[:] = np.where(rng.random(n) < 0.3, np.inf, 1.0)
    x = rng.normal(size=n)  # not the optimum: every term is nonzero
    nb = n if st.lb is not None else 0
    d = rng.normal(size=nb + base.m_in + base.m_eq)
    k = nb + base.m_in
    U, L = st._stacked[1][:k], st._stacked[2][:k]
    d[:k] = np.where(np.isfinite(L) & (np.isinf(U) | (d[:k] < 0)), -np.abs(d[:k]), np.abs(d[:k]))  # no open side
    viol, kkt = stacked_check(st, x, d)
    ref_viol, ref_stat, ref_gap = _check_by_formula(st, x, d)
    assert viol == pytest.approx(ref_viol, rel=1e-12, abs=1e-15)
    assert kkt.stationarity == pytest.approx(ref_stat, rel=1e-12)
    assert kkt.complementarity == pytest.approx(ref_gap, rel=1e-12)
    assert viol > 0.0 and kkt.stationarity > 1e-3 and 1e-3 < kkt.complementarity < 1e6  # no open side: a real gap


def test_a_controller_uses_the_fallback_solver_it_is_given(registered):  # noqa: F811
    from qphybrid import HybridController, Measurement
    from qphybrid.laws import AdaptiveBoundLaw
    from tests.test_controller import DT, SEED1, THETA0, TRAJ1, free_arm

    registered("test:zero", lambda name, **kw: _Fixed(name, np.zeros(1), **kw))  # a wrong shape: fails every step

    def controller(**kw):
        nominal = free_arm(THETA0)
        law = AdaptiveBoundLaw(
            nominal.model, TRAJ1, Gamma_r=15.0, Gamma_u=5.0, omega_r=0.1, omega_u=0.1, alpha=0.1, **SEED1
        )
        return HybridController(nominal, law, torque_limits=50.0, **kw)

    plain = controller()
    backed = controller(solver="test:zero", solver_options={"fallback": "daqp"})
    for k in range(4):
        m = Measurement(k * DT, np.array([0.2, -0.1]), np.zeros(2))
        np.testing.assert_allclose(backed.torques(k * DT, m), plain.torques(k * DT, m), atol=1e-12)
    assert list(backed.history.arrays()["mode"]) == ["torque"] * 4  # no soft step: the fallback answered
    assert backed.qp.solver.fallbacks == 4
    assert all("fallback after test:zero" in r.status for r in backed.history)
