"""The solver registry (``docs/qp.md``).

References are independent of the registry: hand-solved KKT systems, a direct
``np.linalg.solve`` of the equality-constrained KKT matrix, and the problem's
own data (duals are checked through stationarity, not against another solver).
"""

from __future__ import annotations

import numpy as np
import pytest

from formulations.errors import QPHybridError, ShapeError, UnknownNameError
from qphybrid.errors import QPSolveError, SolverNotFound
from qphybrid.solvers import (
    CASADI_PREFIX,
    Problem,
    QPResult,
    QPSolver,
    WarmStart,
    _Raw,
    available_solvers,
    get_solver,
    register_solver,
    silenced,
    unregister_solver,
)

SOLVERS = available_solvers()
#: How closely each backend matches an exact answer with the registry's default settings.
TOL = {"casadi:highs": 1e-6, "casadi:proxqp": 1e-6, "proxqp": 1e-7, "piqp": 1e-7, "clarabel": 1e-7}


def tol(name: str) -> float:
    return TOL.get(name, 1e-8)


def tiny_problem() -> tuple[Problem, np.ndarray, np.ndarray, np.ndarray]:
    """min x1^2 + x1 x2/2 + x2^2/2 + x1 - x2 s.t. x1 + x2 = 1, x1 - x2 <= 0.2, x2 <= 0.45.

    By hand: the bound x2 <= 0.45 is active, so x = (0.55, 0.45); stationarity
    P x + q + A^T y + z_box = 0 gives y = -2.325 and z_box = (0, 2.6), and the
    row x1 - x2 = 0.1 < 0.2 is inactive (z = 0).
    """
    P = np.array([[2.0, 0.5], [0.5, 1.0]])
    prob = Problem(
        P,
        np.array([1.0, -1.0]),
        G=np.array([[1.0, -1.0]]),
        h=np.array([0.2]),
        A=np.array([[1.0, 1.0]]),
        b=np.array([1.0]),
        lb=np.array([-10.0, -10.0]),
        ub=np.array([10.0, 0.45]),
    )
    return prob, np.array([0.55, 0.45]), np.array([-2.325]), np.array([0.0, 2.6])


def random_problem(seed: int, n: int = 12, m_eq: int = 4, m_in: int = 10) -> Problem:
    """A random strictly convex QP with two-sided rows, some of which bind."""
    rng = np.random.default_rng(seed)
    B = rng.normal(size=(n, n))
    P = B @ B.T + n * np.eye(n)
    G = rng.normal(size=(m_in, n))
    return Problem(
        P,
        10.0 * rng.normal(size=n),
        G=G,
        h=np.full(m_in, 0.5),
        A=rng.normal(size=(m_eq, n)),
        b=rng.normal(size=m_eq),
        h_lower=np.full(m_in, -0.5),
    )


def kkt_residual(prob: Problem, res: QPResult) -> float:
    """|P x + q + A^T y + G^T z + z_box|_inf: stationarity with the duals the backend returned."""
    r = prob.P @ res.x + prob.q
    if prob.A is not None and res.y is not None:
        r = r + prob.A.T @ res.y
    if prob.G is not None and res.z is not None:
        r = r + prob.G.T @ res.z
    if res.z_box is not None:
        r = r + res.z_box
    return float(np.max(np.abs(r)))


# --------------------------------------------------------------------------- the registry


def test_available_solvers_lists_qpsolvers_and_casadi_plugins():
    names = available_solvers()
    import qpsolvers

    for name in qpsolvers.available_solvers:
        assert name in names
    assert "daqp" in names
    casadi_names = [n for n in names if n.startswith(CASADI_PREFIX)]
    assert casadi_names, "at least one CasADi conic plugin loads here"
    assert len(set(names)) == len(names)
    assert available_solvers() == names  # cached, stable


def test_available_solvers_is_silent(capfd):
    available_solvers()
    out, err = capfd.readouterr()
    assert out == "" and err == ""


@pytest.mark.parametrize("name", SOLVERS)
def test_every_solver_solves_the_hand_checked_qp(name):
    prob, x, y, z_box = tiny_problem()
    solver = get_solver(name)
    assert isinstance(solver, QPSolver)
    res = solver.solve(prob)
    t = 10 * tol(name)
    assert res.solver == name
    np.testing.assert_allclose(res.x, x, atol=t)
    if res.y is not None:
        np.testing.assert_allclose(res.y, y, atol=1e3 * t)
    if res.z_box is not None:
        np.testing.assert_allclose(res.z_box, z_box, atol=1e3 * t)
    assert res.violation <= 1e-6
    assert res.solve_time > 0
    assert res.obj == pytest.approx(prob.objective(x), abs=1e3 * t)


@pytest.mark.parametrize("name", SOLVERS)
def test_every_solver_agrees_with_the_kkt_solution_of_a_random_qp(name):
    prob = random_problem(3)
    # reference: the active set is found once by brute force of the dual signs via a tight daqp solve,
    # then the KKT system of that active set is solved exactly with numpy
    ref = get_solver("daqp").solve(prob)
    g = prob.G @ ref.x
    act = np.flatnonzero(np.isclose(g, prob.h, atol=1e-9) | np.isclose(g, prob.h_lower, atol=1e-9))
    rows = np.vstack([prob.A, prob.G[act]])
    rhs = np.concatenate([prob.b, np.where(np.isclose(g[act], prob.h[act], atol=1e-9), prob.h[act], prob.h_lower[act])])
    n, m = prob.n, rows.shape[0]
    K = np.block([[prob.P, rows.T], [rows, np.zeros((m, m))]])
    x_ref = np.linalg.solve(K, np.concatenate([-prob.q, rhs]))[:n]
    assert act.size >= 2, "the random problem should have binding rows"
    res = get_solver(name).solve(prob)
    scale = 1.0 + np.max(np.abs(x_ref))
    assert np.max(np.abs(res.x - x_ref)) <= 10 * tol(name) * scale
    if res.y is not None and res.z is not None:
        assert kkt_residual(prob, res) <= 1e4 * tol(name) * (1.0 + np.max(np.abs(prob.q)))


@pytest.mark.parametrize("name", ["daqp", "proxqp", "osqp", "piqp"] + [n for n in SOLVERS if n.startswith("casadi:")])
def test_persistent_solvers_follow_changing_data(name):
    if name not in SOLVERS:
        pytest.skip(f"{name} not installed")
    solver = get_solver(name)
    for seed in (1, 2, 3):  # same shape, new numbers: the persistent workspace must be updated, not reused stale
        prob = random_problem(seed)
        fresh = get_solver(name).solve(prob)
        again = solver.solve(prob)
        np.testing.assert_allclose(again.x, fresh.x, atol=10 * tol(name) * (1 + np.abs(fresh.x).max()))
    other = random_problem(7, n=5, m_eq=1, m_in=3)  # a new shape: re-initialized
    res = solver.solve(other)
    assert res.x.shape == (5,)


@pytest.mark.parametrize("name", ["daqp", "proxqp", "osqp", "quadprog"])
def test_warm_start_from_a_result_or_a_vector(name):
    prob = random_problem(1)
    solver = get_solver(name)
    cold = solver.solve(prob)
    for ws in (cold, WarmStart(cold.x, cold.y, cold.z), cold.x):
        warm = get_solver(name).solve(prob, warm_start=ws)
        np.testing.assert_allclose(warm.x, cold.x, atol=10 * tol(name) * (1 + np.abs(cold.x).max()))
    with pytest.raises(ShapeError, match=r"warm_start\.x"):
        solver.solve(prob, warm_start=np.zeros(3))


def test_stacked_problem_is_the_same_problem():
    prob = random_problem(2)
    st = Problem.stacked(prob.n, prob.m_eq, prob.m_in)
    st.P[:] = prob.P
    st.q[:] = prob.q
    st.A[:] = prob.A
    st.b[:] = prob.b
    st.G[:] = prob.G
    st.h[:] = prob.h
    st.h_lower[:] = prob.h_lower
    for name in ("daqp", "quadprog"):
        np.testing.assert_allclose(get_solver(name).solve(st).x, get_solver(name).solve(prob).x, atol=1e-9)
    x = np.linspace(-1, 1, prob.n)
    assert st.violation(x) == pytest.approx(prob.violation(x), rel=1e-12)


# --------------------------------------------------------------------------- SolverNotFound


def test_unknown_solver_name_lists_the_installed_ones():
    with pytest.raises(SolverNotFound) as exc:
        get_solver("nosuchsolver")
    err = exc.value
    msg = str(err)
    assert isinstance(err, UnknownNameError) and isinstance(err, KeyError) and isinstance(err, LookupError)
    assert isinstance(err, QPHybridError)
    assert "'nosuchsolver'" in msg
    for name in available_solvers():
        assert repr(name) in msg
    assert 'pip install "qpsolvers[' in msg
    assert "casadi:<plugin>" in msg
    assert err.installed == available_solvers()


def test_known_but_missing_qpsolvers_backend_says_how_to_install_it():
    import qpsolvers

    if "cvxopt" in qpsolvers.available_solvers:
        pytest.skip("cvxopt is installed here")
    with pytest.raises(SolverNotFound) as exc:
        get_solver("cvxopt")
    assert 'pip install "qpsolvers[cvxopt]"' in str(exc.value)
    assert "'daqp'" in str(exc.value)


def test_missing_casadi_plugin_is_explained():
    missing = "casadi:clarabel"
    if missing in available_solvers():
        pytest.skip("this CasADi loads clarabel")
    with pytest.raises(SolverNotFound, match=r"cannot load .*'clarabel'") as exc:
        get_solver(missing)
    assert "'casadi:qrqp'" in str(exc.value) or "'daqp'" in str(exc.value)
    with pytest.raises(SolverNotFound, match="not a CasADi conic plugin"):
        get_solver("casadi:nope")


def test_registered_solvers_come_and_go(registered):
    registered("test:tmp", _Liar)
    assert "test:tmp" in available_solvers()
    unregister_solver("test:tmp")
    assert "test:tmp" not in available_solvers()
    register_solver("test:tmp", _Liar)  # the fixture removes it again
    with pytest.raises(SolverNotFound, match="register_solver"):
        unregister_solver("daqp")


def test_solver_name_must_be_a_string():
    with pytest.raises(SolverNotFound, match="strings"):
        get_solver(3)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- QPSolveError


def infeasible_problem() -> Problem:
    """x1 + x2 = 1 and x1 + x2 <= 0: no feasible point."""
    return Problem(
        np.eye(2), np.zeros(2), G=np.array([[1.0, 1.0]]), h=np.array([0.0]), A=np.array([[1.0, 1.0]]), b=np.array([1.0])
    )


@pytest.mark.parametrize("name", SOLVERS)
def test_an_infeasible_problem_raises_qpsolveerror_with_the_problem(name):
    prob = infeasible_problem()
    with pytest.raises(QPSolveError) as exc:
        get_solver(name).solve(prob)
    err = exc.value
    assert isinstance(err, QPHybridError)
    assert err.solver == name
    assert isinstance(err.status, str) and err.status
    assert isinstance(err.problem, Problem)
    np.testing.assert_array_equal(err.problem.A, prob.A)
    assert err.problem is not prob  # a copy, safe to keep
    assert repr(name) in str(err)


def test_daqp_reports_its_infeasibility_flag():
    with pytest.raises(QPSolveError, match="infeasible") as exc:
        get_solver("daqp").solve(infeasible_problem())
    assert "exitflag -1" in exc.value.status


class _Liar(QPSolver):
    """A backend that claims success with a point that breaks the equality."""

    def _solve(self, problem, warm):
        return _Raw(np.zeros(problem.n), None, None, None, True, "claimed optimal", 3)


class _Crasher(QPSolver):
    def _solve(self, problem, warm):
        raise RuntimeError("segfault averted")


class _Nothing(QPSolver):
    def _solve(self, problem, warm):
        return _Raw(None, None, None, None, True, "returned None", None)


@pytest.fixture
def registered():
    """Register test backends for one test only (the registry is process-wide)."""
    names = []

    def add(name, factory):
        register_solver(name, factory)
        names.append(name)

    yield add
    for name in names:
        unregister_solver(name)


def test_a_point_that_violates_the_constraints_is_caught(registered):
    registered("test:liar", _Liar)
    prob, *_ = tiny_problem()
    with pytest.raises(QPSolveError, match="violates the constraints by") as exc:
        get_solver("test:liar").solve(prob)
    assert exc.value.violation is not None and exc.value.violation > 1e-6
    assert "constraint violation" in exc.value.status
    np.testing.assert_array_equal(exc.value.x, np.zeros(2))
    assert "test:liar" in available_solvers()


def test_backend_exceptions_and_missing_points_become_qpsolveerror(registered):
    registered("test:crash", _Crasher)
    registered("test:none", _Nothing)
    prob, *_ = tiny_problem()
    with pytest.raises(QPSolveError, match="raised RuntimeError: segfault averted") as exc:
        get_solver("test:crash").solve(prob)
    assert isinstance(exc.value.__cause__, RuntimeError)
    with pytest.raises(QPSolveError, match="no solution returned"):
        get_solver("test:none").solve(prob)


def test_a_non_finite_point_is_caught():
    class _NaN(QPSolver):
        def _solve(self, problem, warm):
            return _Raw(np.full(problem.n, np.nan), None, None, None, True, "nan", 1)

    prob, *_ = tiny_problem()
    with pytest.raises(QPSolveError, match="non-finite"):
        _NaN("nan").solve(prob)


# --------------------------------------------------------------------------- Problem validation


def test_problem_validates_shapes_and_values():
    with pytest.raises(ShapeError, match=r"P must have shape \(2, 2\)"):
        Problem(np.eye(3), np.zeros(2))
    with pytest.raises(ShapeError, match="given together"):
        Problem(np.eye(2), np.zeros(2), A=np.ones((1, 2)))
    with pytest.raises(ShapeError, match="must have shape"):
        Problem(np.eye(2), np.zeros(2), G=np.ones((1, 3)), h=np.ones(1))
    with pytest.raises(QPHybridError, match="symmetric"):
        Problem(np.array([[1.0, 2.0], [0.0, 1.0]]), np.zeros(2))
    with pytest.raises(QPHybridError, match="NaN"):
        Problem(np.eye(2), np.array([np.nan, 0.0]))
    with pytest.raises(QPHybridError, match="h_lower > h"):
        Problem(np.eye(2), np.zeros(2), G=np.ones((1, 2)), h=np.zeros(1), h_lower=np.ones(1))
    with pytest.raises(QPHybridError, match="lb > ub"):
        Problem(np.eye(2), np.zeros(2), lb=np.ones(2), ub=np.zeros(2))
    ok = Problem(np.eye(2), np.zeros(2), G=np.ones((1, 2)), h=np.array([np.inf]), lb=np.array([-np.inf, 0.0]))
    assert ok.shape_key() == (2, 0, 1, True, False)
    assert ok.violation(np.array([5.0, 1.0])) == 0.0
    assert ok.violation(np.array([5.0, -1.0])) == pytest.approx(1.0 / 6.0)


def test_feasibility_tol_and_settings_are_validated():
    with pytest.raises(QPHybridError, match="feasibility_tol"):
        get_solver("daqp", feasibility_tol=-1.0)
    for name in ("daqp", "proxqp", "piqp"):
        with pytest.raises(QPHybridError, match=rf"unknown {name} setting\(s\) \['nosuch'\]"):
            get_solver(name, nosuch=1)
    assert get_solver("daqp", iter_limit=50).options == {"iter_limit": 50}


def test_silenced_hides_c_level_output(capfd):
    import os

    with silenced():
        os.write(1, b"banner\n")
        os.write(2, b"warning\n")
    os.write(1, b"visible\n")
    out, err = capfd.readouterr()
    assert out == "visible\n" and err == ""
