"""The compiled kernels of the laws' shared core against the NumPy formulas they replace.

Polynomial trajectories (``qphybrid.laws.trajectory``), tangent errors (``qphybrid.laws.tasks``),
the computed-torque targets (``qphybrid.laws.targets``, seed Part II eqs 30-32, Part III eqs 43-44)
and the internal-force coordinates of the acceleration-level cooperative law (Part III eq 33).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from numpy.polynomial import polynomial as npoly

from qphybrid.laws.acceleration import _basis_coordinates
from qphybrid.laws.targets import _targets
from qphybrid.laws.tasks import ConstantOrientation, TangentTask, _wrap
from qphybrid.laws.trajectory import PolynomialTrajectory, _polynomial_point


@pytest.mark.parametrize(("deg", "dim"), [(0, 1), (1, 3), (5, 3), (7, 2)])
def test_polynomial_point_equals_numpys_derivatives(deg, dim):
    c = np.random.default_rng(deg).normal(size=(deg + 1, dim))
    for s in (0.0, 0.37, -1.2, 3.0):
        got = np.empty((3, dim))
        _polynomial_point(s, c, got)
        for k in range(3):
            ref = npoly.polyval(s, npoly.polyder(c, k, axis=0)) if deg >= k else np.zeros(dim)
            np.testing.assert_allclose(got[k], ref, rtol=1e-13, atol=1e-13)


def test_a_held_rest_to_rest_quintic_is_its_closed_form():
    traj = PolynomialTrajectory.rest_to_rest([0.0, 1.0], [2.0, -1.0], 0.5, t_start=0.1)
    d = np.array([2.0, -2.0])
    for t in (0.0, 0.1, 0.27, 0.6, 0.9):
        tau = min(max((t - 0.1) / 0.5, 0.0), 1.0)
        p = traj(t)
        np.testing.assert_allclose(p.q, [0.0, 1.0] + d * (10 * tau**3 - 15 * tau**4 + 6 * tau**5), atol=1e-14)
        np.testing.assert_allclose(p.qd, d * (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / 0.5, atol=1e-12)
        np.testing.assert_allclose(p.qdd, d * (60 * tau - 180 * tau**2 + 120 * tau**3) / 0.25, atol=1e-10)


def _line(dim: int) -> PolynomialTrajectory:
    rng = np.random.default_rng(dim)
    return PolynomialTrajectory(rng.normal(size=(4, dim)))


def test_tangent_errors_positions_only():
    task = TangentTask(_line(2), 2, 0, None, "test")
    pos, xd = np.array([0.3, -0.2]), np.array([0.5, 0.1])
    err = task.errors(0.4, pos, np.eye(3), xd)
    p = task.trajectory(0.4)
    np.testing.assert_array_equal(err.x_t, pos)
    np.testing.assert_allclose(err.e_t, pos - p.q, rtol=1e-15)
    np.testing.assert_allclose(err.ed_t, xd - p.qd, rtol=1e-15)
    np.testing.assert_array_equal(err.xd_td, p.qd)
    np.testing.assert_array_equal(err.xdd_td, p.qdd)


def test_tangent_errors_with_a_planar_angle_wrap_it():
    task = TangentTask(_line(2), 1, 1, None, "test")
    theta = 3.0
    R = pin.utils.rotate("z", theta)
    p = task.trajectory(0.4)
    err = task.errors(0.4, np.array([0.3]), R, np.array([0.5, -1.0]))
    np.testing.assert_allclose(err.x_t, [0.3, theta], rtol=1e-15)
    np.testing.assert_allclose(err.e_t, [0.3 - p.q[0], _wrap(theta - p.q[1])], rtol=1e-15)
    assert -np.pi <= err.e_t[1] < np.pi
    np.testing.assert_allclose(err.ed_t, np.array([0.5, -1.0]) - p.qd, rtol=1e-15)


def test_tangent_errors_of_a_spatial_task_use_the_rotation_vector():
    R_d = pin.utils.rpyToMatrix(0.1, -0.4, 0.7)
    task = TangentTask(_line(2), 2, 3, ConstantOrientation(R_d), "test")
    R = pin.utils.rpyToMatrix(0.3, 0.2, -0.5)
    pos, xd = np.array([0.3, -0.2]), np.array([0.5, 0.1, 1.0, 2.0, 3.0])
    err = task.errors(0.4, pos, R, xd)
    p = task.trajectory(0.4)
    np.testing.assert_allclose(err.x_t, np.r_[pos, pin.log3(R)], rtol=1e-14)
    np.testing.assert_allclose(err.e_t, np.r_[pos - p.q, pin.log3(R @ R_d.T)], rtol=1e-14)
    np.testing.assert_allclose(err.xd_td, np.r_[p.qd, 0.0, 0.0, 0.0], rtol=1e-15)
    np.testing.assert_allclose(err.xdd_td, np.r_[p.qdd, 0.0, 0.0, 0.0], rtol=1e-15)
    np.testing.assert_allclose(err.ed_t, xd - err.xd_td, rtol=1e-15)


@pytest.mark.parametrize(("n", "m"), [(1, 1), (5, 7), (2, 0)])
def test_targets_are_the_seed_formulas(n, m):
    rng = np.random.default_rng(n + m)
    xdd_td, ed, e, kv, kp = (rng.normal(size=n) for _ in range(5))
    F, Fd, e0, kf = (rng.normal(size=m) for _ in range(4))
    xdd, forces = np.empty(n), np.empty((3, m))
    _targets(xdd_td, ed, e, kv, kp, F, Fd, e0, 1e-3, kf, xdd, forces)
    e_force, e_int, F_star = forces
    np.testing.assert_allclose(xdd, xdd_td - kv * ed - kp * e, rtol=1e-15)  # Part II eq 32
    np.testing.assert_allclose(e_force, F - Fd, rtol=1e-15)
    np.testing.assert_allclose(e_int, e0 + 1e-3 * (F - Fd), rtol=1e-15)  # the integral, one sample on
    np.testing.assert_allclose(F_star, Fd - kf * e_int, rtol=1e-15)  # Part II eq 31


@pytest.mark.parametrize(("rows", "cols"), [(12, 6), (18, 12), (3, 1), (6, 0)])
def test_basis_coordinates_are_the_least_squares_solution(rows, cols):
    rng = np.random.default_rng(rows)
    S, F = rng.normal(size=(rows, cols)), rng.normal(size=rows)
    out = np.full(cols + 2, 7.0)  # room for what follows f_cl (lambda), left alone
    assert _basis_coordinates(S, F, out)
    np.testing.assert_allclose(out[:cols], np.linalg.lstsq(S, F, rcond=None)[0], rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(out[cols:], 7.0)


def test_basis_coordinates_refuse_a_rank_deficient_basis():
    S = np.zeros((6, 2))
    S[:, 0] = S[:, 1] = np.arange(6.0)  # two equal columns: S^T S is singular
    assert not _basis_coordinates(S, np.ones(6), np.zeros(2))


def test_log3_is_pinocchios_from_zero_to_pi():
    from qphybrid.laws.tasks import log3

    rng = np.random.default_rng(3)
    angles = [0.0, 1e-12, 1e-9, 1e-6, 1e-3, 0.5, 2.0, np.pi - 1e-2 - 1e-9, np.pi - 1e-2 + 1e-9, np.pi - 1e-7, np.pi]
    out = np.empty(3)
    for theta in angles + list(rng.uniform(0.0, np.pi, 50)):
        for _ in range(20):
            a = rng.normal(size=3)
            a /= np.linalg.norm(a)
            R = pin.exp3(a * theta)
            log3(R, out)
            ref = pin.log3(R)
            if theta < np.pi - 1e-6:
                np.testing.assert_allclose(out, ref, rtol=0, atol=1e-10)
            else:  # at pi, w and -w are the same rotation
                assert min(np.abs(out - ref).max(), np.abs(out + ref).max()) < 1e-10
            np.testing.assert_allclose(pin.exp3(out), R, rtol=0, atol=1e-13)  # and it is a logarithm of R
            assert np.linalg.norm(out) <= np.pi + 1e-12
