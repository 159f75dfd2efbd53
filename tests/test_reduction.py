"""``qphybrid.reduction``: the null-space reduction, its scaling, the phase-one test and the relaxation.

References: direct solves of the original problems (DAQP, checked by the KKT conditions), closed forms
of small problems (the relaxation that makes two rows meet), and the whitened Hessian's identity.
"""

from __future__ import annotations

import numpy as np
import pytest

from qphybrid.errors import QPSolveError
from qphybrid.reduction import ReducedSolver, phase_one, reduce, relax, relaxation_units
from qphybrid.solvers import Problem, get_solver
from tests.test_solvers import random_problem


@pytest.mark.parametrize("name", ["daqp", "quadprog", "clarabel"])
def test_the_reduced_problem_has_the_same_solution_and_duals(name):
    prob = random_problem(3)
    ref = get_solver("daqp").solve(prob)
    res = ReducedSolver(get_solver(name)).solve(prob)
    scale = 1.0 + np.abs(ref.x).max()
    np.testing.assert_allclose(res.x, ref.x, atol=1e-7 * scale)
    np.testing.assert_allclose(res.y, ref.y, atol=1e-5 * (1 + np.abs(ref.y).max()))
    np.testing.assert_allclose(res.z, ref.z, atol=1e-5 * (1 + np.abs(ref.z).max()))
    assert "reduced to 8 variables" in res.status  # 12 variables, 4 independent equalities
    assert res.solver == name


def test_the_solver_sees_an_identity_hessian_whatever_the_units():
    prob = random_problem(2)
    # the same problem in badly mixed units: x = S x', S spanning twelve orders of magnitude
    S = np.logspace(-6, 6, prob.n)
    bad = Problem(
        prob.P * np.outer(S, S), prob.q * S, G=prob.G * S, h=prob.h, A=prob.A * S, b=prob.b, h_lower=prob.h_lower
    )
    assert np.linalg.cond(bad.P) > 1e20
    red = reduce(bad)
    np.testing.assert_allclose(red.P_u, np.eye(red.P_u.shape[0]), atol=1e-8)
    solver = ReducedSolver(get_solver("daqp"))
    x = solver.solve(bad).x
    np.testing.assert_allclose(S * x, get_solver("daqp").solve(prob).x, rtol=1e-7, atol=1e-9)
    assert solver.condition == pytest.approx(1.0, abs=1e-6)


def test_dependent_equalities_are_harmless_and_inconsistent_ones_are_reported():
    prob = random_problem(3)
    A = np.vstack([prob.A, prob.A[0] + prob.A[1]])
    dependent = Problem(
        prob.P, prob.q, G=prob.G, h=prob.h, h_lower=prob.h_lower, A=A, b=np.r_[prob.b, prob.b[0] + prob.b[1]]
    )
    res = ReducedSolver(get_solver("daqp")).solve(dependent)
    np.testing.assert_allclose(res.x, get_solver("daqp").solve(prob).x, atol=1e-8)
    inconsistent = Problem(
        prob.P, prob.q, G=prob.G, h=prob.h, h_lower=prob.h_lower, A=A, b=np.r_[prob.b, prob.b[0] + prob.b[1] + 1.0]
    )
    with pytest.raises(
        QPSolveError, match=r"the equality rows have no solution: least-squares residual .* \(rank 4 of 5"
    ):
        ReducedSolver(get_solver("daqp")).solve(inconsistent)


def test_phase_one_is_the_relaxation_that_makes_two_rows_meet():
    # x <= 1 and x >= 3: relaxed by t (1 + 1) and t (1 + 3) they meet when 1 + 2 t = 3 - 4 t, t = 1/3
    prob = Problem(np.eye(1), np.zeros(1), G=np.array([[1.0], [-1.0]]), h=np.array([1.0, -3.0]))
    np.testing.assert_allclose(relaxation_units(prob), [2.0, 4.0])
    assert phase_one(prob) == pytest.approx(1.0 / 3.0, rel=1e-9)
    with pytest.raises(QPSolveError):
        get_solver("daqp").solve(prob)
    x = get_solver("daqp").solve(relax(prob, 1.0 / 3.0 + 1e-9)).x
    assert x[0] == pytest.approx(5.0 / 3.0, abs=1e-8)
    feasible = random_problem(3)
    assert phase_one(feasible) == 0.0
