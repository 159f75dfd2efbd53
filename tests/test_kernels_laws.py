"""The compiled kernels of the Part I and Part II laws against the NumPy formulas they replace.

Each formula is written out here with NumPy (``np.linalg``), independently of the kernel, and
compared on random inputs and on the edge cases the kernels handle: planar point (n = 2), planar
pose (n = 3) and spatial (n = 6) tasks, fixed-base and free-flying models, singular matrices,
a zero step, a zero boundary layer.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from formulations.arms import neutral_configuration, planar_two_link, spatial_arm
from formulations.assembly import Arm, Assembly, Contact
from formulations.constraint_space import SingleArmConstraintSpace, _inverse, _transform
from formulations.regressor import SlotineLiRegressor, _regressor_columns, parameters
from formulations.surfaces import Plane, Sphere
from qphybrid.laws.constraint_space import (
    _adaptive_command,
    _computed_torque,
    _from_joint_space,
    _joint_reference,
    _lu,
    _lu_solve,
    _lu_solve_transposed,
    _sliding,
    constraint_space_regressor,
)
from qphybrid.laws.joint_space import _nominal_torque
from qphybrid.laws.pd import _pd
from qphybrid.laws.robust import _bound_estimate, _bounded_vs
from tests.scenes import planar_two_link_on_wall, wall_q

RNG = np.random.default_rng(11)
TASK_ROWS = {2: [0, 1], 3: [0, 1, 5], 6: [0, 1, 2, 3, 4, 5]}


def _well_conditioned(n: int) -> np.ndarray:
    return RNG.standard_normal((n, n)) + 3.0 * np.eye(n)


def _spd(n: int) -> np.ndarray:
    A = RNG.standard_normal((n, n))
    return A @ A.T + n * np.eye(n)


# ---------------------------------------------------------------------------------------------- inverse
@pytest.mark.parametrize("n", [1, 2, 3, 6])
def test_inverse_and_condition_number(n):
    for _ in range(5):
        A = _well_conditioned(n)
        X, cond = _inverse(A)
        ref = np.linalg.inv(A)
        np.testing.assert_allclose(X, ref, rtol=1e-12, atol=1e-13)
        ref_cond = np.abs(A).sum(axis=1).max() * np.abs(ref).sum(axis=1).max()
        assert cond == pytest.approx(ref_cond, rel=1e-12)


def test_inverse_pivots_and_flags_singular_matrices():
    P = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 2.0], [3.0, 0.0, 0.0]])  # needs row exchanges
    X, cond = _inverse(P)
    np.testing.assert_allclose(X, np.linalg.inv(P), atol=1e-15)
    assert cond == pytest.approx(3.0 * 1.0)
    _, cond = _inverse(np.array([[1.0, 2.0], [2.0, 4.0]]))
    assert cond == np.inf
    _, cond = _inverse(np.zeros((3, 3)))
    assert cond == np.inf
    _, cond = _inverse(np.array([[1.0, np.nan], [0.0, 1.0]]))
    assert not np.isfinite(cond)
    _, cond = _inverse(np.diag([1.0, 1e-14]))
    assert cond == pytest.approx(1e14)


# ---------------------------------------------------------------------------------------------- eqs 22-25
def _transform_reference(J6, J6_dot, rows, normal, gradient, hessian, value, Jt, Jt_dot, pdot, M, C, G, v):
    """The NumPy formula of SingleArmConstraintSpace.terms (J_phi built row by row, np.linalg.inv)."""
    n = len(rows)
    J, J_dot = J6[rows], J6_dot[rows]
    g = np.linalg.norm(gradient)
    n_dot = (hessian @ pdot - normal * (normal @ hessian @ pdot)) / g
    J_phi, J_phi_dot = np.zeros((n, n)), np.zeros((n, n))
    if n == 6:
        J_phi[0, :3], J_phi_dot[0, :3] = -normal, -n_dot
        J_phi[1:3, :3], J_phi_dot[1:3, :3] = Jt, Jt_dot
        J_phi[3:, 3:] = np.eye(3)
    else:
        J_phi[0, :2], J_phi_dot[0, :2] = -normal[:2], -n_dot[:2]
        J_phi[1, :2], J_phi_dot[1, :2] = Jt[0, :2], Jt_dot[0, :2]
        if n == 3:
            J_phi[2, 2] = 1.0
    J_w = J_phi @ J
    J_w_dot = J_phi_dot @ J + J_phi @ J_dot
    Ji = np.linalg.inv(J_w)
    Ms = np.triu(M) + np.triu(M, 1).T
    M_w = Ji.T @ Ms @ Ji
    C_w = Ji.T @ (C - Ms @ Ji @ J_w_dot) @ Ji
    cond = np.abs(J_w).sum(axis=1).max() * np.abs(Ji).sum(axis=1).max()
    return J_w, J_w_dot, 0.5 * (M_w + M_w.T), C_w, Ji.T @ G, J_w @ v, -value / g, cond


@pytest.mark.parametrize("n", [2, 3, 6])
def test_transform_matches_numpy(n):
    rows = np.array(TASK_ROWS[n])
    for _ in range(5):
        J6 = RNG.standard_normal((6, n))
        J6[rows] += 3.0 * np.eye(n)  # a well-conditioned task Jacobian
        J6_dot = RNG.standard_normal((6, n))
        gradient = RNG.standard_normal(3) * 2.0
        normal = gradient / np.linalg.norm(gradient)
        H = RNG.standard_normal((3, 3))
        hessian = H + H.T
        Jt, Jt_dot = RNG.standard_normal((2, 3)), RNG.standard_normal((2, 3))
        pdot, v = RNG.standard_normal(3), RNG.standard_normal(n)
        M = np.triu(_spd(n)) + np.tril(RNG.standard_normal((n, n)), -1)  # crba fills the upper triangle only
        C, G = RNG.standard_normal((n, n)), RNG.standard_normal(n)
        value = float(RNG.standard_normal())
        args = (J6, J6_dot, rows, normal, gradient, hessian, value, Jt, Jt_dot, pdot, M, C, G, v)
        got, ref = _transform(*args), _transform_reference(*args)
        for a, b in zip(got[:6], ref[:6], strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-12)
        assert got[6] == pytest.approx(ref[6], rel=1e-14)
        assert got[7] == pytest.approx(ref[7], rel=1e-10)
        assert np.array_equal(got[2], got[2].T)  # M_w symmetric exactly


def test_transform_of_a_singular_task_jacobian_has_infinite_condition():
    n = 2
    rows = np.array(TASK_ROWS[n])
    J6 = np.zeros((6, n))
    J6[0] = J6[1] = [1.0, 2.0]  # equal rows: J_w singular whatever J_phi
    e = np.array([1.0, 0.0, 0.0])
    out = _transform(
        J6, J6, rows, e, e, np.zeros((3, 3)), 0.0, np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
        np.zeros((2, 3)), np.zeros(3), np.eye(n), np.zeros((n, n)), np.zeros(n), np.zeros(n),
    )  # fmt: skip
    assert out[7] == np.inf


def _two_link_on_ball():
    return Assembly(
        [Arm(planar_two_link(), "arm")], surfaces=[Contact(Sphere([0.2, -0.1, 0.0], 1.4), frame="arm/tool")]
    )


def _six_dof_on(surface):
    return Assembly([Arm(spatial_arm(6), "arm")], surfaces=[Contact(surface, frame="arm/tool")])


def _scenes():
    yield planar_two_link_on_wall(1.2), wall_q(1.2, 0.6)
    yield _two_link_on_ball(), np.array([0.2, 1.1])
    q6 = neutral_configuration(spatial_arm(6))
    yield _six_dof_on(Plane([0.2, -0.1, 1.0], 0.3)), q6
    yield _six_dof_on(Sphere([0.4, 0.1, 0.2], 0.5)), q6


@pytest.mark.parametrize("scene", list(_scenes()), ids=["wall", "ball", "tilted plane", "sphere"])
def test_terms_match_numpy_on_the_scenes(scene):
    asm, q0 = scene
    cs = SingleArmConstraintSpace(asm)
    model, data = asm.model, asm.create_data()
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    for _ in range(3):
        q = q0 + 0.05 * RNG.standard_normal(model.nq)
        v = RNG.standard_normal(model.nv)
        t = cs.terms(data, q, v)
        for a, b in zip(cs.terms(asm.create_data(), q, v, checked=True), t, strict=True):
            np.testing.assert_array_equal(a, b)  # the same without the checks
        pin.computeJointJacobiansTimeVariation(model, data, q, v)
        pin.forwardKinematics(model, data, q, v)
        pin.updateFramePlacements(model, data)
        p = data.oMf[cs.frame].translation.copy()
        pdot = pin.getFrameVelocity(model, data, cs.frame, lwa).linear.copy()
        sp = cs.surface.evaluate(p, pdot)
        ref = _transform_reference(
            pin.getFrameJacobian(model, data, cs.frame, lwa),
            pin.getFrameJacobianTimeVariation(model, data, cs.frame, lwa),
            TASK_ROWS[cs.n], sp.normal, sp.gradient, sp.hessian, sp.value, sp.tangent_jacobian,
            cs.surface.tangent_jacobian_rate(p, pdot), pdot, pin.crba(model, data, q),
            pin.computeCoriolisMatrix(model, data, q, v), pin.computeGeneralizedGravity(model, data, q), v,
        )  # fmt: skip
        for a, b in zip((t.J_w, t.J_w_dot, t.M_w, t.C_w, t.G_w, t.xd_w), ref[:6], strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)
        assert t.x_f == pytest.approx(ref[6], abs=1e-14)
        np.testing.assert_allclose(t.x_t, sp.tangent if cs.n == 6 else sp.tangent[:1])


# ---------------------------------------------------------------------------------------------- regressor
def _skew(x):
    return np.array([[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]])


def _force_cross(x):
    out = np.zeros((6, 6))
    out[:3, :3] = out[3:, 3:] = _skew(x[3:])
    out[3:, :3] = _skew(x[:3])
    return out


def _inertia_times(theta, x):
    """``I(theta) x``, ``theta = [m, mc, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]`` (Pinocchio), ``x = [lin; ang]``."""
    m, mc = theta[0], theta[1:4]
    xx, xy, yy, xz, yz, zz = theta[4:]
    I_O = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    lin, ang = x[:3], x[3:]
    return np.r_[m * lin - np.cross(mc, ang), np.cross(mc, lin) + I_O @ ang]


def _inertia_map(x):
    """L(x): the 6 x 10 matrix of theta -> I(theta) x, column by column."""
    return np.column_stack([_inertia_times(e, x) for e in np.eye(10)])


def _regressor_reference(model, data, q, qd, qd_r, qdd_r):
    """The module notes' formula, body by body in NumPy (the batched code the kernel replaced)."""
    pin.computeCoriolisMatrix(model, data, q, qd)
    nv = model.nv
    blocks = []
    for k in range(1, model.njoints):
        mask = np.zeros(nv)
        for j in model.supports[k]:
            if j:
                jm = model.joints[j]
                mask[jm.idx_v : jm.idx_v + jm.nv] = 1.0
        Jk, dJk = data.J * mask, data.dJ * mask
        X = data.oMi[k].actionInverse
        v, u = X @ (Jk @ qd), X @ (Jk @ qd_r)
        a = X @ (Jk @ qdd_r + dJk @ qd_r - model.gravity.vector)
        w = a + 0.5 * _force_cross(v).T @ u
        R = _inertia_map(w) + 0.5 * (_force_cross(v) @ _inertia_map(u) + _force_cross(u) @ _inertia_map(v))
        blocks.append((X @ Jk).T @ R)
    return np.hstack(blocks)


def _models():
    import sim.scenario_cooperative as sc

    ctrl, *_ = sc._build("computed_torque", "daqp", "inertia")
    yield planar_two_link()
    yield spatial_arm(7)
    yield ctrl.assembly.model  # two 7-DoF arms and a free-flying box


@pytest.mark.parametrize("model", list(_models()), ids=["planar", "spatial 7", "two arms and a box"])
def test_regressor_matches_numpy_and_the_dynamics(model):
    reg = SlotineLiRegressor(model)
    data = model.createData()
    theta = parameters(model)
    for _ in range(3):
        q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
        qd, qd_r, qdd_r = (RNG.standard_normal(model.nv) for _ in range(3))
        Y = reg(q, qd, qd_r, qdd_r)
        np.testing.assert_allclose(Y, _regressor_reference(model, data, q, qd, qd_r, qdd_r), atol=1e-12)
        np.testing.assert_array_equal(reg(q, qd, qd_r, qdd_r, checked=True), Y)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        C = pin.computeCoriolisMatrix(model, data, q, qd)
        rhs = M @ qdd_r + C @ qd_r + pin.computeGeneralizedGravity(model, data, q)
        np.testing.assert_allclose(Y @ theta, rhs, atol=1e-10 * (1 + np.abs(rhs).max()))


def test_regressor_kernel_of_no_support_is_zero():
    """A body no joint moves (support all zero) gets zero columns: only gravity's part, J^T of nothing."""
    nv = 3
    J, dJ = RNG.standard_normal((6, nv)), RNG.standard_normal((6, nv))
    X = np.stack([np.eye(6), np.eye(6)])
    support = np.array([[1.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    Y = _regressor_columns(J, dJ, support, X, np.array([0, 0, -9.81, 0, 0, 0.0]), *RNG.standard_normal((3, nv)))
    assert Y.shape == (nv, 20)
    np.testing.assert_array_equal(Y[:, 10:], 0.0)
    np.testing.assert_array_equal(Y[2, :10], 0.0)  # joint 2 moves no body


# ---------------------------------------------------------------------------------------------- solves
@pytest.mark.parametrize("n", [1, 2, 3, 6])
def test_lu_solves_match_numpy(n):
    for _ in range(5):
        A = _well_conditioned(n)
        b, B = RNG.standard_normal(n), RNG.standard_normal((n, 4))
        LU, perm, ok = _lu(A)
        assert ok
        np.testing.assert_allclose(_lu_solve(LU, perm, b), np.linalg.solve(A, b), rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(_lu_solve_transposed(LU, perm, B), np.linalg.solve(A.T, B), rtol=1e-12, atol=1e-13)
        J_dot, xd, xdd = RNG.standard_normal((n, n)), RNG.standard_normal(n), RNG.standard_normal(n)
        qd_r, qdd_r, ok = _joint_reference(A, J_dot, xd, xdd)
        ref = np.linalg.solve(A, xd)
        assert ok
        np.testing.assert_allclose(qd_r, ref, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(qdd_r, np.linalg.solve(A, xdd - J_dot @ ref), rtol=1e-11, atol=1e-12)
        R, ok = _from_joint_space(A, B)
        np.testing.assert_allclose(R, np.linalg.solve(A.T, B), rtol=1e-12, atol=1e-13)


def test_lu_of_a_singular_matrix_says_so():
    assert not _lu(np.array([[1.0, 2.0], [2.0, 4.0]]))[2]
    assert not _lu(np.zeros((1, 1)))[2]
    _, _, ok = _joint_reference(np.zeros((2, 2)), np.zeros((2, 2)), np.ones(2), np.ones(2))
    assert not ok
    with pytest.raises(np.linalg.LinAlgError):
        constraint_space_regressor(lambda a, b: np.zeros((2, 3)), np.zeros((2, 2)), np.eye(2), [1.0, 0.0], [0, 0])


def test_constraint_space_regressor_matches_numpy():
    n, P = 3, 7
    J, J_dot = _well_conditioned(n), RNG.standard_normal((n, n))
    Y0 = RNG.standard_normal((n, P))
    W = RNG.standard_normal((n, P, 2))

    def joint(qd_r, qdd_r):  # any regressor linear in its inputs
        return Y0 + W @ np.array([qd_r.sum(), qdd_r.sum()])

    xd, xdd = RNG.standard_normal(n), RNG.standard_normal(n)
    qd_r = np.linalg.solve(J, xd)
    qdd_r = np.linalg.solve(J, xdd - J_dot @ qd_r)
    ref = np.linalg.solve(J.T, joint(qd_r, qdd_r))
    np.testing.assert_allclose(constraint_space_regressor(joint, J, J_dot, xd, xdd), ref, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(constraint_space_regressor(joint, J, J_dot, list(xd), list(xdd)), ref, rtol=1e-11)


# ---------------------------------------------------------------------------------------------- Part II laws
@pytest.mark.parametrize("n", [2, 3, 6])
@pytest.mark.parametrize("normal_row", [(0.0, 0.0), (0.3, -1.2)], ids=["eq 37", "eq 54"])
def test_sliding_matches_numpy(n, normal_row):
    J_w, J_w_dot = _well_conditioned(n), RNG.standard_normal((n, n))
    xd_w = RNG.standard_normal(n)
    xd_td, xdd_td, e_t, ed_t = (RNG.standard_normal(n - 1) for _ in range(4))
    k_a = RNG.uniform(0.5, 5.0, n - 1)
    xd_wr = np.r_[normal_row[0], xd_td - k_a * e_t]
    xdd_wr = np.r_[normal_row[1], xdd_td - k_a * ed_t]
    qd_r = np.linalg.solve(J_w, xd_wr)
    qdd_r = np.linalg.solve(J_w, xdd_wr - J_w_dot @ qd_r)
    got = _sliding(J_w, J_w_dot, xd_w, xd_td, xdd_td, e_t, ed_t, k_a, *normal_row)
    for a, b in zip(got, (xd_wr, xd_w - xd_wr, qd_r, qdd_r), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-12)


@pytest.mark.parametrize("n", [2, 3, 6])
@pytest.mark.parametrize("dt", [0.0, 1e-3])
def test_adaptive_command_matches_numpy(n, dt):
    P = 10 * n
    J_w, Y, s = _well_conditioned(n), RNG.standard_normal((n, P)), RNG.standard_normal(n)
    theta = RNG.standard_normal(P)
    theta.flags.writeable = False  # as kept by SampledStates
    Gamma_inv, k = np.linalg.inv(_spd(P)), _spd(n)
    sigma, normal = 0.7, 4.2
    R = np.linalg.solve(J_w.T, Y)
    new = theta - dt * (Gamma_inv @ (R.T @ s + sigma * theta)) if dt else theta
    F = R @ new - k @ s + np.eye(n)[:, 0] * normal
    got_theta, got_F, got_tau, norm = _adaptive_command(J_w, Y, s, theta, Gamma_inv, dt, sigma, k, normal)
    np.testing.assert_allclose(got_theta, new, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(got_F, F, rtol=1e-10, atol=1e-11)
    np.testing.assert_allclose(got_tau, J_w.T @ F, rtol=1e-10, atol=1e-11)
    assert norm == pytest.approx(np.linalg.norm(new), rel=1e-14)
    if not dt:
        np.testing.assert_array_equal(got_theta, theta)


@pytest.mark.parametrize("n", [2, 3, 6])
def test_computed_torque_matches_numpy(n):
    M_w, C_w, J_w = _spd(n), RNG.standard_normal((n, n)), RNG.standard_normal((n, n))
    G_w, xd_w, xdd_t = RNG.standard_normal(n), RNG.standard_normal(n), RNG.standard_normal(n - 1)
    lam = 12.5
    E_t, E_f = np.eye(n)[:, 1:], np.eye(n)[:, :1]
    F = M_w @ (E_t @ xdd_t) + C_w @ xd_w + G_w + E_f @ np.array([lam])
    got_F, tau = _computed_torque(M_w, C_w, G_w, xd_w, J_w, xdd_t, lam)
    np.testing.assert_allclose(got_F, F, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(tau, J_w.T @ F, rtol=1e-12, atol=1e-13)


# ---------------------------------------------------------------------------------------------- Part I laws
@pytest.mark.parametrize("model", [planar_two_link(), spatial_arm(7)], ids=["planar", "spatial 7"])
def test_nominal_torque_matches_numpy(model):
    data = model.createData()
    n = model.nv
    q, qd, q_d, qd_d, qdd_d = (RNG.standard_normal(n) for _ in range(5))
    mu, k_d = 2.0, 200.0
    M = pin.crba(model, data, q_d)
    C = pin.computeCoriolisMatrix(model, data, q_d, qd_d).copy()
    G = pin.computeGeneralizedGravity(model, data, q_d).copy()
    e, ed = q - q_d, qd - qd_d
    e_s = ed + mu * e
    T = (np.triu(M) + np.triu(M, 1).T) @ (qdd_d - mu * ed) + C @ (qd_d - mu * e) + G - k_d * e_s
    got = _nominal_torque(q, qd, q_d, qd_d, qdd_d, M, C, G, mu, k_d)
    for a, b in zip(got, (e, ed, e_s, T), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def _vs_reference(e, ed, e_s, a, b, xi):
    x = np.sqrt(e @ e + ed @ ed)
    phi_r = float(x ** np.arange(len(a)) @ a)
    phi_u = float(x ** np.arange(len(b)) @ b)
    T = np.zeros_like(e_s)
    for phi in (phi_r, phi_u):
        den = np.linalg.norm(e_s) * phi + xi
        if den > 0:
            T -= phi**2 / den * e_s
    return T, phi_r, phi_u


@pytest.mark.parametrize("n", [1, 2, 7])
def test_bounded_vs_matches_numpy(n):
    for xi in (0.1, 0.0):
        for _ in range(3):
            e, ed, e_s = (RNG.standard_normal(n) for _ in range(3))
            a, b = RNG.uniform(0, 5, 3), RNG.uniform(0, 5, 1 + int(RNG.integers(4)))
            T, phi_r, phi_u = _bounded_vs(e, ed, e_s, a, b, xi)
            T_ref, r_ref, u_ref = _vs_reference(e, ed, e_s, a, b, xi)
            np.testing.assert_allclose(T, T_ref, rtol=1e-12, atol=1e-14)
            assert (phi_r, phi_u) == pytest.approx((r_ref, u_ref), rel=1e-13)


def test_bounded_vs_at_zero_error_with_zero_layer_is_zero():
    z = np.zeros(2)
    T, phi_r, phi_u = _bounded_vs(z, z, z, np.zeros(3), np.zeros(3), 0.0)  # every denominator is 0
    np.testing.assert_array_equal(T, 0.0)
    assert phi_r == phi_u == 0.0
    T, phi_r, _ = _bounded_vs(z, z, z, np.array([5.0, 5.0, 5.0]), np.zeros(1), 0.0)
    assert phi_r == 5.0  # |x_e|^0 = 1
    np.testing.assert_array_equal(T, 0.0)


@pytest.mark.parametrize("euler", [True, False], ids=["euler", "trapezoid"])
def test_bound_estimate_matches_numpy(euler):
    for m in (1, 3, 4):
        x, n_s, dt, omega = 0.7, 1.3, 1e-3, 0.1
        est, old, gamma = RNG.uniform(0, 5, m), RNG.uniform(0, 5, m), RNG.uniform(1, 15, m)
        drive = x ** np.arange(m) * n_s
        g = dt * gamma * omega
        if euler:
            ref = est + dt * gamma * (old - omega * est)
        else:
            ref = (est + 0.5 * dt * gamma * (old - omega * est + drive)) / (1.0 + 0.5 * g)
        new, got_drive, g_max = _bound_estimate(x, n_s, est, gamma, omega, old, dt, euler)
        np.testing.assert_allclose(new, ref, rtol=1e-14)
        np.testing.assert_allclose(got_drive, drive, rtol=1e-14)
        assert g_max == pytest.approx(g.max(), rel=1e-15)
        same, _, g0 = _bound_estimate(x, n_s, est, gamma, omega, old, 0.0, euler)
        np.testing.assert_array_equal(same, est)  # dt = 0: the first call keeps a0 exactly
        assert g0 == 0.0


def test_pd_matches_numpy():
    for n in (1, 2, 7):
        q, qd, q_d, qd_d = (RNG.standard_normal(n) for _ in range(4))
        k_p, k_v = 400.0, 200.0
        e, ed = q - q_d, qd - qd_d
        got = _pd(q, qd, q_d, qd_d, k_p, k_v)
        for a, b in zip(got, (e, ed, ed + (k_p / k_v) * e, -k_p * e - k_v * ed), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-14)
