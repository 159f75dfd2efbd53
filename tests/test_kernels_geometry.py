"""The compiled kernels of the step's kinematics and grasp geometry against the NumPy formulas they replace.

Each expected value is written out here from its equation (seed Part III eqs 8, 9, 28; Part II
eq 16), independently of the kernel it checks, on random inputs and on the edge cases the
kernels handle: planar and spatial, one and several grasps, point and weld grasps, matrices that
are not positive definite (the fallbacks).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from formulations._linalg import cho_substitute, cholesky, spd_solve
from formulations.arms import neutral_configuration, spatial_arm
from formulations.assembly import Arm, Assembly, Contact
from formulations.constraint_kernel import LWA, ConstraintKernel, _linear_dot, _normal_row
from formulations.errors import NonFiniteError
from formulations.grasp import (
    _fill_grasp_matrix,
    _grasp_layout,
    generalized_inverse_unchecked,
    grasp_matrix,
    internal_projector_unchecked,
)
from formulations.surfaces import Plane, Sphere
from qphybrid import HybridQP
from qphybrid.laws.grasp_geometry import _fill_weld_basis, _resplit, internal_force_basis, measured_wrenches
from sim.scenes import two_arms_box_on_table, two_arms_box_q

RNG = np.random.default_rng(10)

KIND_SETS = [
    ("weld",),
    ("point",),
    ("weld", "weld"),
    ("point", "point"),
    ("weld", "point"),
    ("point", "weld", "weld"),
    ("weld", "weld", "weld", "point"),
]


def _skew(r):
    x, y, z = r
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _block(r, kind):
    """``Q_i`` of seed Part III eq 8 (sign corrected: ``+skew(r_i)``), written out."""
    if r.size == 3:
        top = np.hstack([np.eye(3), np.zeros((3, 3))])
        bottom = np.hstack([_skew(r), np.eye(3)])
        Q = np.vstack([top, bottom])
        return Q if kind == "weld" else Q[:, :3]
    Q = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-r[1], r[0], 1.0]])
    return Q if kind == "weld" else Q[:, :2]


def _Q(r, kinds):
    return np.hstack([_block(ri, k) for ri, k in zip(r, kinds, strict=True)])


def _spd(n):
    A = RNG.normal(size=(n, n))
    return A @ A.T + n * np.eye(n)


# ----------------------------------------------------------------------------------------- linear algebra
@pytest.mark.parametrize("n", [1, 2, 6, 13])
def test_cholesky_and_substitution_match_numpy(n):
    A = _spd(n)
    L, ok = cholesky(A)
    assert ok
    np.testing.assert_allclose(L, np.linalg.cholesky(A), rtol=1e-12, atol=1e-12)
    b = RNG.normal(size=n)
    x = b.copy()
    cho_substitute(L, x)
    np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-10, atol=1e-12)


def test_cholesky_reads_the_upper_triangle_and_flags_an_indefinite_matrix():
    A = _spd(5)
    skewed = np.triu(A) + np.tril(RNG.normal(size=(5, 5)), -1)  # garbage below the diagonal
    L, ok = cholesky(skewed)
    assert ok
    np.testing.assert_allclose(L @ L.T, A, rtol=1e-12, atol=1e-12)
    assert not cholesky(np.diag([1.0, -1.0, 2.0]))[1]
    assert not cholesky(np.zeros((2, 2)))[1]
    assert not cholesky(np.diag([1.0, np.nan]))[1]


@pytest.mark.parametrize("n", [1, 3, 6, 20])
@pytest.mark.parametrize("columns", [None, 1, 4])
def test_spd_solve_matches_numpy(n, columns):
    A = _spd(n)
    B = RNG.normal(size=n if columns is None else (n, columns))
    x = spd_solve(A, B)
    assert x.shape == B.shape
    np.testing.assert_allclose(x, np.linalg.solve(A, B), rtol=1e-10, atol=1e-12)


def test_spd_solve_leaves_its_inputs_alone_and_takes_strided_right_hand_sides():
    A = _spd(6)
    B = RNG.normal(size=(4, 6)).T  # a transposed (Fortran-ordered) right-hand side
    A0, B0 = A.copy(), B.copy()
    np.testing.assert_allclose(spd_solve(A, B), np.linalg.solve(A0, B0), rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(A, A0)
    np.testing.assert_array_equal(B, B0)


def test_spd_solve_falls_back_to_lu_for_an_indefinite_matrix_and_raises_for_a_singular_one():
    A = np.array([[1.0, 2.0], [2.0, 1.0]])  # symmetric, indefinite, nonsingular
    b = np.array([1.0, -3.0])
    np.testing.assert_allclose(spd_solve(A, b), np.linalg.solve(A, b), rtol=1e-12)
    np.testing.assert_allclose(spd_solve(A, np.eye(2)), np.linalg.inv(A), rtol=1e-12)
    with pytest.raises(np.linalg.LinAlgError):
        spd_solve(np.zeros((2, 2)), b)


def test_spd_solve_of_an_empty_system_is_empty():
    assert spd_solve(np.zeros((0, 0)), np.zeros(0)).shape == (0,)
    assert spd_solve(np.zeros((0, 0)), np.zeros((0, 3))).shape == (0, 3)


# ----------------------------------------------------------------------------------------- grasp matrix
@pytest.mark.parametrize("kinds", KIND_SETS)
@pytest.mark.parametrize("dim", [2, 3])
def test_grasp_matrix_kernel_matches_the_blocks_of_eq_8(kinds, dim):
    r = RNG.normal(size=(len(kinds), dim))
    expected = _Q(r, kinds)
    shape, weld = _grasp_layout(kinds, dim)
    assert shape == expected.shape
    Q = np.zeros(shape)
    _fill_grasp_matrix(r, weld, Q)
    np.testing.assert_array_equal(Q, expected)
    np.testing.assert_array_equal(grasp_matrix(r, list(kinds)), expected)


def test_grasp_matrix_kernel_reads_strided_offsets():
    r3 = RNG.normal(size=(3, 3))
    planar = r3[:, :2]  # a view, as the planar grasp offsets are
    assert not planar.flags.c_contiguous
    kinds = ["weld", "point", "weld"]
    np.testing.assert_array_equal(grasp_matrix(planar, kinds), _Q(planar, kinds))


# ----------------------------------------------------------------------------------------- Q_W^+ (eq 28)
# full row rank only: not one point grasp, nor two spatial ones (no moment about the line through them)
FULL_RANK = [(k, d) for k in KIND_SETS for d in (2, 3) if k != ("point",) and (k, d) != (("point", "point"), 3)]


@pytest.mark.parametrize(("kinds", "dim"), FULL_RANK)
@pytest.mark.parametrize("weighted", [False, True])
def test_generalized_inverse_matches_eq_28(kinds, dim, weighted):
    r = RNG.normal(size=(len(kinds), dim))
    Q = _Q(r, kinds)
    assert np.linalg.matrix_rank(Q) == Q.shape[0]
    n = Q.shape[1]
    if weighted:
        W_inv = np.linalg.inv(_spd(n))
        expected = W_inv @ Q.T @ np.linalg.inv(Q @ W_inv @ Q.T)
    else:
        W_inv = None
        expected = np.linalg.pinv(Q)
    Qp = generalized_inverse_unchecked(Q, W_inv)
    np.testing.assert_allclose(Qp, expected, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(Q @ Qp, np.eye(Q.shape[0]), atol=1e-10)


def test_generalized_inverse_falls_back_when_q_is_rank_deficient():
    Q = np.zeros((3, 4))
    Q[0, 0] = Q[1, 1] = 1.0  # row 2 is zero: Q Q^T singular
    with pytest.raises(np.linalg.LinAlgError):
        generalized_inverse_unchecked(Q)
    with pytest.raises(np.linalg.LinAlgError):
        generalized_inverse_unchecked(Q, np.eye(4))


def test_generalized_inverse_falls_back_to_lu_for_an_indefinite_gram_matrix():
    # a "metric" whose Q W^-1 Q^T is symmetric, nonsingular but indefinite: the LU of the old path
    Q = np.eye(2)
    W_inv = np.diag([1.0, -2.0])
    expected = W_inv @ Q.T @ np.linalg.inv(Q @ W_inv @ Q.T)
    np.testing.assert_allclose(generalized_inverse_unchecked(Q, W_inv), expected, atol=1e-12)


@pytest.mark.parametrize(("kinds", "dim"), FULL_RANK)
def test_internal_projector_is_i_minus_q_plus_q(kinds, dim):
    r = RNG.normal(size=(len(kinds), dim))
    Q = _Q(r, kinds)
    n = Q.shape[1]
    W_inv = np.linalg.inv(_spd(n))
    Qp = W_inv @ Q.T @ np.linalg.inv(Q @ W_inv @ Q.T)
    P = internal_projector_unchecked(Qp, Q)
    np.testing.assert_allclose(P, np.eye(n) - Qp @ Q, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(Q @ P, 0.0, atol=1e-12)
    np.testing.assert_allclose(P @ P, P, atol=1e-11)  # a projector


def test_the_step_context_hands_out_fresh_matrices_each_step():
    asm = two_arms_box_on_table(7)
    q = two_arms_box_q(asm)
    v = np.zeros(asm.nv)
    qp = HybridQP(asm, load_sharing="inertia")
    ctx = qp.evaluate(q, v)
    W = _spd(12)
    first = (ctx.grasp_matrix, ctx.generalized_inverse(None), ctx.generalized_inverse(W), ctx.internal_projector(W))
    kept = [a.copy() for a in first]
    Q = grasp_matrix(asm.grasp_offsets(asm.create_data(), q))
    np.testing.assert_allclose(first[0], Q, atol=1e-12)
    np.testing.assert_allclose(first[1], np.linalg.pinv(Q), atol=1e-10)
    W_inv = np.linalg.inv(W)
    np.testing.assert_allclose(first[2], W_inv @ Q.T @ np.linalg.inv(Q @ W_inv @ Q.T), atol=1e-10)
    np.testing.assert_allclose(first[3], np.eye(12) - first[2] @ Q, atol=1e-10)
    qp.evaluate(q + 0.01, v)  # another step: new arrays, the old ones untouched
    second = (ctx.grasp_matrix, ctx.generalized_inverse(None), ctx.generalized_inverse(W), ctx.internal_projector(W))
    for a, b, c in zip(first, second, kept, strict=True):
        assert a is not b
        np.testing.assert_array_equal(a, c)


# ----------------------------------------------------------------------------------------- internal-force basis
@pytest.mark.parametrize("v", [1, 2, 3, 4])
@pytest.mark.parametrize("planar", [False, True])
def test_weld_basis_matches_its_definition(v, planar):
    dim, d_o = (2, 3) if planar else (3, 6)
    r = RNG.normal(size=(v, dim))
    kinds = ("weld",) * v
    n = d_o * v
    expected = np.zeros((n, n - d_o))
    for k in range(1, v):
        expected[:d_o, (k - 1) * d_o : k * d_o] = -_block(r[k] - r[0], "weld")
    expected[d_o:] = np.eye(n - d_o)
    S = internal_force_basis(r, kinds, planar)
    assert S.shape == expected.shape
    np.testing.assert_allclose(S, expected, rtol=0.0, atol=1e-15)
    np.testing.assert_allclose(_Q(r, kinds) @ S, 0.0, atol=1e-13)  # S spans the null space of Q_s
    raw = np.zeros((n, n - d_o))
    _fill_weld_basis(r, raw)
    np.testing.assert_array_equal(raw, S)


def test_weld_basis_of_one_grasp_is_empty():
    assert internal_force_basis(RNG.normal(size=(1, 3)), ("weld",), False).shape == (6, 0)
    assert internal_force_basis(RNG.normal(size=(1, 2)), ("weld",), True).shape == (3, 0)


# ----------------------------------------------------------------------------------------- the re-split
def _expected_resplit(Fs, to_qp, Q, QWp):
    """``out[to_qp] = F + (Q^+ - Q_W^+) Q F``, ``F = Fs[to_qp]``: ``Q^+ Q F + P_W F`` (Moore-Penrose ``Q^+``)."""
    F = Fs[to_qp]
    out = np.empty_like(Fs)
    out[to_qp] = np.linalg.pinv(Q) @ (Q @ F) + (np.eye(F.size) - QWp @ Q) @ F
    return out


@pytest.mark.parametrize("kinds", [("weld", "weld"), ("weld", "point"), ("point", "point", "weld"), ("weld",) * 3])
@pytest.mark.parametrize("dim", [2, 3])
def test_resplit_matches_the_projector_formula(kinds, dim):
    r = RNG.normal(size=(len(kinds), dim))
    Q = _Q(r, kinds)
    n = Q.shape[1]
    W_inv = np.linalg.inv(_spd(n))
    QWp = W_inv @ Q.T @ np.linalg.inv(Q @ W_inv @ Q.T)
    Fs = RNG.normal(size=n)
    to_qp = RNG.permutation(n).astype(np.intp)
    out = np.full(n, np.nan)
    assert _resplit(Fs, to_qp, Q, QWp, out)
    np.testing.assert_allclose(out, _expected_resplit(Fs, to_qp, Q, QWp), rtol=1e-9, atol=1e-10)
    # the object wrench is kept, and the internal part is the metric's
    F = out[to_qp]
    np.testing.assert_allclose(Q @ F, Q @ Fs[to_qp], atol=1e-10)
    np.testing.assert_allclose(F - np.linalg.pinv(Q) @ (Q @ F), (np.eye(n) - QWp @ Q) @ Fs[to_qp], atol=1e-10)


def test_resplit_with_the_moore_penrose_metric_is_the_identity():
    r = RNG.normal(size=(2, 3))
    Q = _Q(r, ("weld", "weld"))
    Fs = RNG.normal(size=12)
    out = np.empty(12)
    assert _resplit(Fs, np.arange(12, dtype=np.intp), Q, np.linalg.pinv(Q), out)
    np.testing.assert_allclose(out, Fs, atol=1e-12)


def test_resplit_reports_a_rank_deficient_q_and_leaves_out_alone():
    Q = np.zeros((3, 4))
    Q[0, 0] = Q[1, 1] = 1.0
    out = np.full(4, 7.0)
    assert not _resplit(RNG.normal(size=4), np.arange(4, dtype=np.intp), Q, np.zeros((4, 3)), out)
    np.testing.assert_array_equal(out, 7.0)


def _fake_step(Q, W, wrenches):
    """What :func:`measured_wrenches` reads of a step context, from the formulas."""
    W_inv = None if W is None else np.linalg.inv(W)

    def generalized_inverse(metric):
        if metric is None:
            return np.linalg.pinv(Q)
        return W_inv @ Q.T @ np.linalg.inv(Q @ W_inv @ Q.T)

    return SimpleNamespace(
        internal_metric=W,
        grasp_matrix=Q,
        generalized_inverse=generalized_inverse,
        measured_wrenches=lambda who: wrenches,
    )


@pytest.mark.parametrize("metric", [False, True])
def test_measured_wrenches_resplits_in_the_metric(metric):
    # two spatial welds whose constraint order is the reverse of the arm order
    r = RNG.normal(size=(2, 3))
    Q = _Q(r, ("weld", "weld"))  # constraint order
    geometry = SimpleNamespace(
        arms=("left", "right"), d_g=[6, 6], n_rows=12, planar=False, to_qp=np.r_[6:12, 0:6].astype(np.intp)
    )
    wrenches = {"left": RNG.normal(size=6), "right": RNG.normal(size=6)}
    Fs = np.concatenate([wrenches["left"], wrenches["right"]])
    W = _spd(12) if metric else None
    got = measured_wrenches(geometry, _fake_step(Q, W, wrenches), "test")
    if W is None:
        np.testing.assert_array_equal(got, Fs)
        return
    W_inv = np.linalg.inv(W)
    QWp = W_inv @ Q.T @ np.linalg.inv(Q @ W_inv @ Q.T)
    np.testing.assert_allclose(got, _expected_resplit(Fs, geometry.to_qp, Q, QWp), rtol=1e-9, atol=1e-10)


def test_measured_wrenches_takes_the_matrix_path_when_q_q_t_is_singular():
    Q = np.zeros((3, 4))
    Q[0, 0] = Q[1, 1] = Q[2, 0] = 1.0  # rank 2
    geometry = SimpleNamespace(arms=("a", "b"), d_g=[2, 2], n_rows=4, planar=True, to_qp=np.arange(4, dtype=np.intp))
    wrenches = {"a": np.array([1.0, 2.0]), "b": np.array([3.0, 4.0])}
    QWp = RNG.normal(size=(4, 3))
    Qp = RNG.normal(size=(4, 3))  # whatever the context answers: the fallback uses its matrices
    step = SimpleNamespace(
        internal_metric=np.eye(4),
        grasp_matrix=Q,
        generalized_inverse=lambda metric: Qp if metric is None else QWp,
        measured_wrenches=lambda who: wrenches,
    )
    F = np.array([1.0, 2.0, 3.0, 4.0])
    np.testing.assert_allclose(measured_wrenches(geometry, step, "test"), F + (Qp - QWp) @ (Q @ F), atol=1e-12)


# ----------------------------------------------------------------------------------------- constraint rows
def test_normal_row_and_linear_dot_match_numpy():
    n = RNG.normal(size=3)
    Jf = np.asfortranarray(RNG.normal(size=(6, 9)))  # as Pinocchio hands it out, or not
    for J in (Jf, np.ascontiguousarray(Jf)):
        out = np.empty(9)
        _normal_row(n, J, out)
        np.testing.assert_allclose(out, n @ J[:3], rtol=1e-14, atol=1e-15)
    a = RNG.normal(size=6)
    assert _linear_dot(n, a) == pytest.approx(float(n @ a[:3]), rel=1e-14, abs=1e-15)


TILTED = Plane([0.2, -0.1, 1.0], 0.3)
BALL = Sphere([0.4, 0.1, 0.2], 0.5)


@pytest.mark.parametrize("surface", [TILTED, BALL], ids=["plane", "sphere"])
def test_surface_rows_match_seed_part_ii_eq_16(surface):
    asm = Assembly([Arm(spatial_arm(6), "arm")], surfaces=[Contact(surface, frame="arm/tool")])
    model = asm.model
    kernel = ConstraintKernel(asm)
    data = kernel.data
    fid = model.getFrameId("arm/tool")
    q = neutral_configuration(spatial_arm(6)) + RNG.normal(scale=0.2, size=model.nq)
    v = RNG.normal(size=model.nv)
    pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
    pin.computeJointJacobians(model, data)
    pin.updateFramePlacements(model, data)
    J = np.full((1, model.nv), np.nan)
    drift = np.full(1, np.nan)
    rows = kernel.bind(J, drift)
    rows.fill()
    p = data.oMf[fid].translation.copy()
    pdot = pin.getFrameVelocity(model, data, fid, LWA).linear
    acc = pin.getFrameClassicalAcceleration(model, data, fid, LWA).linear
    J_p = pin.getFrameJacobian(model, data, fid, LWA)[:3]
    g = surface.gradient(p)
    n = g / np.linalg.norm(g)
    H = surface.hessian(p)
    # d/dt (n^T p') = n^T p'' + p'^T (I - n n^T) H p' / |grad phi|
    expected_drift = n @ acc + pdot @ ((np.eye(3) - np.outer(n, n)) @ H @ pdot) / np.linalg.norm(g)
    np.testing.assert_allclose(J[0], n @ J_p, rtol=1e-12, atol=1e-13)
    assert drift[0] == pytest.approx(expected_drift, rel=1e-10, abs=1e-12)
    # the unbound path gives the same numbers
    terms = kernel.at(q, v)
    np.testing.assert_allclose(terms.J, J, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(terms.drift, drift, rtol=1e-10, atol=1e-12)


def test_spd_solve_above_the_compiled_size_falls_back_as_below():
    n = 14
    A = _spd(n)
    b = RNG.normal(size=n)
    np.testing.assert_allclose(spd_solve(A, b), np.linalg.solve(A, b), rtol=1e-10)
    indefinite = A - 2.0 * np.abs(np.linalg.eigvalsh(A)).max() * np.outer(np.eye(n)[0], np.eye(n)[0])
    np.testing.assert_allclose(spd_solve(indefinite, b), np.linalg.solve(indefinite, b), rtol=1e-9)


# ----------------------------------------------------------------------------------------- Plane.evaluate
@pytest.mark.parametrize("tangent", [True, False])
@pytest.mark.parametrize("with_velocity", [True, False])
def test_plane_evaluate_matches_eqs_8_and_12a(tangent, with_velocity):
    normal = np.array([0.2, -0.1, 1.0])
    plane = Plane(normal, 0.3)
    n = normal / np.linalg.norm(normal)
    T = plane.tangent_jacobian(np.zeros(3))  # J_t = T^T, rows orthonormal and orthogonal to n
    np.testing.assert_allclose(T @ T.T, np.eye(2), atol=1e-12)
    np.testing.assert_allclose(T @ n, 0.0, atol=1e-12)
    p = RNG.normal(size=3)
    pdot = RNG.normal(size=3) if with_velocity else None
    sp = plane.evaluate(p, pdot, tangent=tangent)
    assert sp.value == pytest.approx(n @ p - 0.3, rel=1e-14, abs=1e-15)
    np.testing.assert_allclose(sp.normal, n, rtol=1e-15)
    np.testing.assert_array_equal(sp.hessian, 0.0)
    assert sp.normal_drift == 0.0
    if tangent:
        np.testing.assert_allclose(sp.tangent, T @ p, rtol=1e-14, atol=1e-15)
        np.testing.assert_array_equal(sp.tangent_drift, 0.0)
    else:
        assert sp.tangent is None and sp.tangent_jacobian is None and sp.tangent_drift is None
    # the checked path (a list, an int array) gives the same numbers
    slow = plane.evaluate(list(p), None if pdot is None else list(pdot), tangent=tangent)
    assert slow.value == pytest.approx(sp.value, rel=1e-14, abs=1e-15)
    if tangent:
        np.testing.assert_allclose(slow.tangent, sp.tangent, rtol=1e-14, atol=1e-15)


def test_plane_evaluate_still_rejects_non_finite_points_and_velocities():
    plane = Plane([0.0, 0.0, 1.0], 0.0)
    with pytest.raises(NonFiniteError):
        plane.evaluate(np.array([0.0, np.nan, 1.0]))
    with pytest.raises(NonFiniteError):
        plane.evaluate(np.zeros(3), np.array([np.inf, 0.0, 0.0]))
    big = np.array([1e200, 0.0, 0.0])  # p^T p overflows: the exact check passes it
    with np.errstate(over="ignore"):
        assert plane.evaluate(big, np.zeros(3)).value == pytest.approx(0.0)
        assert plane.evaluate(np.array([0.0, 0.0, 1e200])).value == pytest.approx(1e200)
