"""The compiled kernels of the QP's assembly and decoding, each against the NumPy formula it replaces.

Every expected value is the formula written out here with NumPy (``docs/qp.md``, "Elimination",
the joint-limit rows of :mod:`qphybrid.terms.joint_limits`, seed Part III eq 28 for the internal
wrench), on random inputs and on the real arrays of assembled QPs: planar and spatial, one to
three grasps, weld and point grasps, no constraint at all, the ``"reduced"`` and ``"torques"``
eliminations.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from formulations.arms import planar_two_link
from formulations.assembly import Arm, Assembly, Grasp
from formulations.errors import ShapeError
from formulations.limits import JointLimits
from qphybrid.assembler import _shifted_sides
from qphybrid.command import Command, Solution
from qphybrid.elimination import _decode, _object_maps, _qdd_rows_reduced, _tau_rows
from qphybrid.qp import HybridQP, JointAccelerationTask, ObjectAccelerationTask, _torque_limit_active, posture_task
from qphybrid.terms.forces import _internal_cost
from qphybrid.terms.joint_limits import OPEN, JointLimitBounds, _active, _bounds
from qphybrid.terms.motion import _consistency_rhs
from qphybrid.terms.regularization import _augmented_cost, _null_space_cost
from tests.scenes import (
    planar_two_link_on_wall,
    three_arms_object,
    two_arms_box,
    two_arms_box_on_table,
    two_arms_box_q,
    wall_q,
)

RNG = np.random.default_rng(20261221)
TOL = 1e-12  # relative: the kernels sum in another order than BLAS


def close(a, b, scale=None):
    s = 1.0 + (np.abs(b).max() if np.size(b) else 0.0) if scale is None else scale
    np.testing.assert_allclose(a, b, rtol=0, atol=TOL * s)


def strided(rows, cols, extra=3):
    """A random ``rows x cols`` view with a row stride larger than its width (as the QP's row blocks)."""
    return RNG.standard_normal((rows, cols + extra))[:, extra:]


# --------------------------------------------------------------------------- the elimination, random inputs


@pytest.mark.parametrize(("nu", "nc"), [(6, 13), (6, 12), (3, 4), (6, 0), (1, 1)])
def test_object_maps_equal_minv_products(nu, nc):
    Minv = RNG.standard_normal((nu, nu))
    J = RNG.standard_normal((nc, 7 + nu))
    J_u, h_u = J[:, 7:], RNG.standard_normal(nu)
    K, k0 = np.full((nu, nc), np.nan), np.full(nu, np.nan)
    _object_maps(Minv, J_u, h_u, K, k0)
    close(K, Minv @ J_u.T)
    close(k0, -(Minv @ h_u))


@pytest.mark.parametrize("object_only", [False, True])
@pytest.mark.parametrize(("k", "na", "nu", "nc"), [(13, 14, 6, 13), (5, 14, 6, 13), (0, 14, 6, 13), (2, 4, 3, 3)])
def test_qdd_rows_reduced_equal_the_substitution(object_only, k, na, nu, nc):
    L = RNG.standard_normal((k, na + nu))
    K, k0 = RNG.standard_normal((nu, nc)), RNG.standard_normal(nu)
    A = strided(k, na + nc)
    A0, b = A.copy(), RNG.standard_normal(k)
    b0 = b.copy()
    _qdd_rows_reduced(L, K, k0, A, b, na, object_only)
    # qdd = [z_a; K lam + k0]: L qdd = L_a z_a + (L_u K) lam + L_u k0
    close(A[:, :na], A0[:, :na] if object_only else L[:, :na])
    close(A[:, na:], L[:, na:] @ K)
    close(b, b0 - L[:, na:] @ k0)


@pytest.mark.parametrize("identity", [True, False])
@pytest.mark.parametrize(("na", "nq", "nc"), [(14, 14, 13), (14, 20, 12), (2, 2, 1), (2, 2, 0), (4, 7, 3)])
def test_tau_rows_equal_the_torque_map(identity, na, nq, nc):
    M = RNG.standard_normal((nq + 2, nq + 2))
    M_a = M[:na, :nq]  # a strided view, as the elimination's
    J = RNG.standard_normal((nc, nq + 2))
    J_aT, h_a = J[:, :na].T, RNG.standard_normal(na)
    L = np.eye(na) if identity else RNG.standard_normal((3, na))
    k = L.shape[0]
    A = strided(k, nq + nc)
    b = RNG.standard_normal(k)
    b0 = b.copy()
    _tau_rows(np.zeros((0, 0)) if identity else L, identity, M_a, J_aT, h_a, A, b, nq)
    # tau = M_a qdd + h_a - J_a^T lam
    close(A[:, :nq], L @ M_a)
    close(A[:, nq:], -(L @ J_aT))
    close(b, b0 - L @ h_a)


@pytest.mark.parametrize("reduced", [True, False])
@pytest.mark.parametrize(("na", "nu", "nc"), [(14, 6, 13), (2, 0, 1), (2, 0, 0), (21, 6, 18)])
def test_decode_equals_the_maps(reduced, na, nu, nc):
    nq = na if reduced else na + nu
    M = RNG.standard_normal((na + nu, na + nu))
    M_a, h_a = M[:na, :nq], RNG.standard_normal(na)
    J = RNG.standard_normal((nc, na + nu))
    J_aT = J[:, :na].T
    K, k0 = RNG.standard_normal((nu, nc)), RNG.standard_normal(nu)
    z = RNG.standard_normal(nq + nc + 2)  # slacks after the core variables
    qdd, tau = _decode(z, M_a, h_a, J_aT, K, k0, nq, reduced)
    lam = z[nq : nq + nc]
    close(tau, M_a @ z[:nq] + h_a - J_aT @ lam)
    if reduced:
        close(qdd, np.concatenate([z[:na], K @ lam + k0]))
    else:
        assert qdd.shape == (0,)


# --------------------------------------------------------------------------- the elimination on assembled QPs


def point_grasp_box():
    base = two_arms_box(7)
    return Assembly(base.arms, base.obj, [Grasp(g.arm, g.placement, kind="point") for g in base.grasps])


def scene(name):
    if name == "wall":
        asm = planar_two_link_on_wall()
        return asm, wall_q()
    if name == "free arm":
        asm = Assembly([Arm(planar_two_link(), "a")])
        return asm, np.array([0.3, -0.4])
    asm = {
        "weld": lambda: two_arms_box(7),
        "table": lambda: two_arms_box_on_table(7),
        "point": point_grasp_box,
        "three": three_arms_object,
    }[name]()
    if name == "three":
        q = asm.project(asm.configuration({f"arm{k}": (0.0, 0.6, 0.0, -1.2, 0.0, 0.9, 0.0) for k in range(3)}))
    else:
        q = two_arms_box_q(asm)
    return asm, q


SCENES = ["weld", "table", "point", "three", "wall", "free arm"]


@pytest.mark.parametrize("elimination", ["reduced", "torques"])
@pytest.mark.parametrize("name", SCENES)
def test_elimination_rows_on_real_dynamics(name, elimination):
    asm, q = scene(name)
    v = asm.project_velocity(q, 0.3 * RNG.standard_normal(asm.nv))
    qp = HybridQP(asm, elimination=elimination)
    ctx = qp.evaluate(q, v)
    el = qp.elim
    na, nv, nc, nq = el.na, el.nv, el.nc, el.n_qdd
    M, h, J = ctx.M, ctx.h, ctx.J
    if el.reduced:
        Minv_u = np.linalg.inv(M[na:, na:])
        close(el.K, Minv_u @ J[:, na:].T)
        close(el.k0, -Minv_u @ h[na:])
        # qdd = Q_z z + q_0 with Q_z = [I 0; 0 K] on [z_a; lam]
        Qz = np.zeros((nv, el.nz))
        Qz[:na, :na] = np.eye(na)
        Qz[na:, el.lam] = Minv_u @ J[:, na:].T
        q0 = np.concatenate([np.zeros(na), -Minv_u @ h[na:]])
    else:
        Qz = np.zeros((nv, el.nz))
        Qz[:, :nv] = np.eye(nv)
        q0 = np.zeros(nv)
    for L in (J, RNG.standard_normal((4, nv))):
        A, b = np.zeros((L.shape[0], el.nz)), np.ones(L.shape[0])
        el.qdd_rows(L, A, b)
        close(A, L @ Qz)
        close(b, 1.0 - L @ q0)
    # tau = M_a qdd + h_a - J_a^T lam = T_z z + t_0
    Tz = M[:na] @ Qz
    Tz[:, el.lam] -= J[:, :na].T
    t0 = M[:na] @ q0 + h[:na]
    T, t = el.tau_map()
    close(T, Tz)
    close(t, t0)
    L = RNG.standard_normal((3, na))
    A, b = np.zeros((3, el.nz)), np.zeros(3)
    el.tau_rows(L, A, b)
    close(A, L @ Tz)
    close(b, -L @ t0)
    z = RNG.standard_normal(el.nz + 2)
    qdd, tau, lam = el.decode(z)
    close(qdd, Qz @ z[: el.nz] + q0)
    close(tau, Tz @ z[: el.nz] + t0)
    np.testing.assert_array_equal(lam, z[el.lam])
    assert nq + nc == el.nz


# --------------------------------------------------------------------------- the joint-limit rows


def bounds_reference(jl, q, v, tol):
    """The rows of the joint_limits module docstring, written out per joint."""
    h, hv, hh = jl.horizon, jl.velocity_horizon, jl.horizon * jl.velocity_horizon
    vk = v[jl.v_index]
    qk = np.where(jl.q_index >= 0, q[np.maximum(jl.q_index, 0)], 0.0)
    has_q = jl.q_index >= 0
    with np.errstate(invalid="ignore"):
        p_hi = np.where(has_q, (jl.upper - qk - (h + hv) * vk) / hh, np.inf)
        p_lo = np.where(has_q, (jl.lower - qk - (h + hv) * vk) / hh, -np.inf)
    v_hi = (jl.velocity - vk) / hv
    v_lo = (-jl.velocity - vk) / hv
    hi, lo = np.minimum(p_hi, v_hi), np.maximum(p_lo, v_lo)
    clash = lo > hi
    hi[clash], lo[clash] = p_hi[clash], p_lo[clash]
    hi, lo = np.clip(hi, -OPEN, OPEN), np.clip(lo, -OPEN, OPEN)
    return lo, hi, lo + tol * (1 + np.abs(lo)), hi - tol * (1 + np.abs(hi))


def limits(n, *, open_sides=False, no_position=False):
    lower, upper = -1.0 - RNG.random(n), 1.0 + RNG.random(n)
    if open_sides:
        upper[0], lower[1] = np.inf, -np.inf
    vel = 1.0 + RNG.random(n)
    if open_sides:
        vel[:2] = np.inf
    q_index = np.arange(n) + 1  # a free-flyer-like offset of q against v
    if no_position:
        q_index[-1] = -1
    names = tuple(f"j{k}" for k in range(n))
    return JointLimits(names, np.arange(n), q_index, lower, upper, vel, np.ones(n), np.ones(n, bool))


@pytest.mark.parametrize("case", ["plain", "open sides", "no position", "one joint"])
def test_joint_limit_bounds_and_thresholds(case):
    n = 1 if case == "one joint" else 7
    jl = JointLimitBounds(limits(n, open_sides=case == "open sides", no_position=case == "no position"))
    jl._tol = 1e-6
    for scale in (0.1, 1.0, 3.0):  # inside, near and beyond the limits (where position and velocity clash)
        q = np.concatenate([[0.0], scale * RNG.standard_normal(n)])
        v = 3.0 * scale * RNG.standard_normal(n)
        lo_r, hi_r, lo_t, hi_t = bounds_reference(jl, q, v, 1e-6)
        _bounds(jl._C, q, v, jl._qxi, jl._vx, jl._open, jl._out, 1e-6)
        close(jl.lo, lo_r, scale=1.0 + np.abs(lo_r).max())
        close(jl.hi, hi_r, scale=1.0 + np.abs(hi_r).max())
        close(jl._lo_t, lo_t, scale=1.0 + np.abs(lo_t).max())
        close(jl._hi_t, hi_t, scale=1.0 + np.abs(hi_t).max())
        lo, hi = jl.bounds(q, v)  # the public method: the bounds alone
        close(lo, lo_r, scale=1.0 + np.abs(lo_r).max())
        close(hi, hi_r, scale=1.0 + np.abs(hi_r).max())
        close(jl._hi_t, hi_t, scale=1.0 + np.abs(hi_t).max())  # thresholds untouched by bounds()


def test_joint_limit_bounds_on_an_assembly_through_the_qp():
    asm = two_arms_box(7)
    q = two_arms_box_q(asm)
    v = asm.project_velocity(q, 2.0 * RNG.standard_normal(asm.nv))
    qp = HybridQP(asm)
    jl = qp.joint_limits
    qp.solve(q, v, Command(tasks=(ObjectAccelerationTask(np.zeros(6), hard=True), posture_task(asm, q, v, q))))
    lo, hi, lo_t, hi_t = bounds_reference(jl, q, v, qp.active_tol)
    close(jl.lo, lo, scale=1.0 + np.abs(lo).max())
    close(jl.hi, hi, scale=1.0 + np.abs(hi).max())
    close(jl._lo_t, lo_t, scale=1.0 + np.abs(lo_t).max())
    close(jl._hi_t, hi_t, scale=1.0 + np.abs(hi_t).max())


def test_joint_limit_activity():
    n = 6
    vx = np.array([0, 2, 3, 5, 6, 7], dtype=np.intp)
    lo_t, hi_t = -np.ones(n), np.ones(n)
    hi_t[5] = -2.0  # hi_t < lo_t: a value between them is at both sides
    a = np.full(8, np.nan)
    a[vx] = [1.0, -1.0, 0.5, 2.0, -3.0, -1.5]
    expected = np.subtract(a[vx] >= hi_t, a[vx] <= lo_t, dtype=np.int8)
    out = _active(a, vx, lo_t, hi_t)
    assert out.dtype == np.int8
    np.testing.assert_array_equal(out, expected)
    np.testing.assert_array_equal(out, [1, -1, 0, 1, -1, 0])
    a[vx[2]] = np.nan  # nan is at no side
    assert _active(a, vx, lo_t, hi_t)[2] == 0
    assert _active(a, vx[:0], lo_t[:0], hi_t[:0]).shape == (0,)


# --------------------------------------------------------------------------- the terms' kernels


@pytest.mark.parametrize(("kd", "kp"), [(0.0, 0.0), (20.0, 0.0), (0.0, 100.0), (20.0, 100.0)])
@pytest.mark.parametrize("nc", [13, 1, 0])
def test_consistency_rhs(kd, kp, nc):
    J, v = RNG.standard_normal((nc, 20)), RNG.standard_normal(20)
    drift, phi = RNG.standard_normal(nc), RNG.standard_normal(nc)
    out = np.full(nc, np.nan)
    _consistency_rhs(drift, J, v, phi, kd, kp, out)
    close(out, -drift - kd * (J @ v) - kp * phi)
    phi[:] = np.nan  # a zero gain does not read its term
    if kp == 0.0:
        _consistency_rhs(drift, J, v, phi, kd, kp, out)
        assert np.isfinite(out).all()


@pytest.mark.parametrize("W", [True, False])
@pytest.mark.parametrize("wi", [0.0, 1.0, 1e-3])
@pytest.mark.parametrize(("n", "m"), [(12, 6), (6, 6), (18, 6), (6, 3), (3, 3)])  # weld/point, planar
def test_internal_cost(W, wi, n, m):
    nz = n + 9
    idx = np.sort(RNG.choice(np.arange(2, nz), size=n, replace=False)).astype(np.intp)
    P, q = RNG.standard_normal((nz, nz)), RNG.standard_normal(nz)
    P0, q0 = P.copy(), q.copy()
    f = RNG.standard_normal(n)
    Q, Qp = RNG.standard_normal((m, n)), RNG.standard_normal((n, m))
    Wm = RNG.standard_normal((n, n)) if W else np.zeros((0, 0))
    P_int = np.eye(n) - Qp @ Q if wi > 0 else np.zeros((0, 0))
    _internal_cost(P, q, idx, f, Qp, Q, Wm, 2.0 * 0.7, P_int, 2.0 * wi)
    f_star = f - Qp @ (Q @ f)
    P_ref, q_ref = P0.copy(), q0.copy()
    if W:
        q_ref[idx] -= 2.0 * 0.7 * (Wm @ f_star)
    if wi > 0:
        P_ref[np.ix_(idx, idx)] += 2.0 * wi * (P_int.T @ P_int)
        q_ref[idx] -= 2.0 * wi * (P_int.T @ f_star)
    close(P, P_ref)
    close(q, q_ref)


def test_torque_limit_activity():
    tau = np.array([2.0, -2.0, 0.0, 1.0, -1.0, np.nan])
    lo_t, hi_t = -np.ones(6), np.ones(6)
    lo_t[3], hi_t[3] = 1.5, 1.0  # at both sides: the lower one wins
    expected = (tau >= hi_t).astype(np.int8)
    expected[tau <= lo_t] = -1
    out = _torque_limit_active(tau, lo_t, hi_t)
    assert out.dtype == np.int8
    np.testing.assert_array_equal(out, expected)
    np.testing.assert_array_equal(out, [1, -1, 0, -1, -1, 0])
    assert _torque_limit_active(tau[:0], lo_t[:0], hi_t[:0]).shape == (0,)


# --------------------------------------------------------------------------- the solution's derived properties


@pytest.fixture(scope="module")
def solution():
    asm = planar_two_link_on_wall()
    q = wall_q()
    qp = HybridQP(asm)
    return qp.solve(q, np.zeros(asm.nv), Command(tasks=(JointAccelerationTask(np.zeros(2), hard=False),)))


@pytest.mark.parametrize(
    "slacks",
    [
        {},
        {"a": np.zeros(0)},
        {"a": np.array([0.0, 2.0]), "b": np.array([3.0])},
        {"a": np.array([-1.0])},
        {"a": np.zeros(0), "b": np.array([1e308, 1e308])},
        {"a": np.array([1.0, np.nan]), "b": np.array([0.5])},
        {"a": np.array([1.0]), "b": np.array([np.nan, 2.0])},
        {"a": np.array([np.inf, 1.0])},
    ],
)
def test_max_slack_equals_the_numpy_maximum(solution, slacks):
    sol = dataclasses.replace(solution, slacks=slacks)
    expected = max((float(s.max()) for s in slacks.values() if s.size), default=0.0)
    got = sol.max_slack
    assert type(got) is float
    assert got == expected or (np.isnan(got) and np.isnan(expected))


def test_active_names(solution: Solution):
    names = ("a", "b", "c")
    for flags in ([0, 0, 0], [1, 0, -1], [-1, -1, 1]):
        arr = np.array(flags, dtype=np.int8)
        sol = dataclasses.replace(
            solution, limit_active=arr, joint_names=names, joint_limit_active=arr, joint_limit_names=names
        )
        expected = tuple(n for n, a in zip(names, flags, strict=True) if a != 0)
        assert sol.active_limits == expected
        assert sol.active_joint_limits == expected
    sol = dataclasses.replace(solution, joint_limit_active=np.zeros(0, np.int8), joint_limit_names=())
    assert sol.active_joint_limits == ()


# --------------------------------------------------------------------------- the regularization's null space


def null_space_reference(P, D, cols, free, eps):
    T = D[:, cols][:, free]
    T = T[np.any(T != 0.0, axis=1)]
    n_free = int(free.sum())
    if n_free == 0:
        return P
    if T.shape[0] == 0:
        N = np.eye(n_free)
    else:
        _, s, Vt = np.linalg.svd(T, full_matrices=True)
        rank = int(np.count_nonzero(s > 1e-9 * s[0]))
        if rank >= n_free:
            return P
        N = Vt[rank:].T
    idx = np.arange(cols.start, cols.stop)[free]
    P = P.copy()
    P[np.ix_(idx, idx)] += 2.0 * eps * (N @ N.T)
    return P


@pytest.mark.parametrize(
    ("rows", "n_arm", "case"),
    [
        (13, 7, "plain"),  # full column rank: nothing
        (3, 7, "plain"),  # a redundant spatial arm: a null space
        (8, 7, "plain"),
        (1, 2, "plain"),  # the planar arm on the wall
        (4, 7, "zero rows"),
        (4, 7, "all zero"),  # no row: N = I
        (4, 7, "covered"),
        (4, 7, "all covered"),
        (6, 7, "rank deficient"),
        (0, 3, "plain"),
    ],
)
def test_null_space_cost(rows, n_arm, case):
    nv = 2 * n_arm + 6
    D = RNG.standard_normal((rows, nv))
    free = np.ones(n_arm, bool)
    if case == "zero rows":
        D[1] = 0.0
        D[3, :n_arm] = 0.0  # zero on this arm only
    elif case == "all zero":
        D[:] = 0.0
    elif case == "covered":
        free[[1, 4]] = False
    elif case == "all covered":
        free[:] = False
    elif case == "rank deficient":
        D[3] = 2.0 * D[0] - D[1]
        D[5] = D[2]
    for cols in (slice(0, n_arm), slice(n_arm, 2 * n_arm)):
        P = RNG.standard_normal((nv + 4, nv + 4))
        expected = null_space_reference(P, D, cols, free, 1e-4)
        _null_space_cost(P, D, cols.start, free, 1e-4)
        close(P, expected)


@pytest.mark.parametrize(("m", "n"), [(19, 29), (3, 5), (1, 1), (0, 4)])
def test_augmented_cost(m, n):
    A = strided(m, n)
    b = RNG.standard_normal(m)
    P, q = RNG.standard_normal((n, n)), RNG.standard_normal(n)
    P_ref, q_ref = P + 0.3 * (A.T @ A), q - 0.3 * (A.T @ b)
    _augmented_cost(P, q, A, b, 0.3)
    close(P, P_ref)
    close(q, q_ref)
    S = np.zeros((n, n))
    _augmented_cost(S, np.zeros(n), A, b, 0.3)
    np.testing.assert_array_equal(S, S.T)  # exactly symmetric


def test_active_names_with_a_name_missing(solution: Solution):
    """As before the change: no torque at a limit needs no names; the joint-limit names must match."""
    zeros = np.zeros(2, np.int8)
    sol = dataclasses.replace(solution, joint_names=("a",), limit_active=zeros)
    assert sol.active_limits == ()
    with pytest.raises(ValueError):
        dataclasses.replace(sol, limit_active=np.array([0, 1], np.int8)).active_limits
    with pytest.raises(ValueError):
        dataclasses.replace(solution, joint_limit_names=("a",), joint_limit_active=zeros).active_joint_limits


# --------------------------------------------------------------------------- the writer


def test_shifted_sides():
    lo, hi, shift = -RNG.random(5), RNG.random(5), RNG.standard_normal(5)
    hl, h = np.full(5, np.nan), np.full(5, np.nan)
    _shifted_sides(lo, hi, shift, hl, h)
    np.testing.assert_array_equal(hl, lo + shift)
    np.testing.assert_array_equal(h, hi + shift)


@pytest.mark.parametrize("elimination", ["reduced", "torques"])
@pytest.mark.parametrize("name", ["weld", "point", "wall", "free arm"])
def test_torque_box_rows_on_real_dynamics(name, elimination):
    """The hard torque box ``tau_lo <= M_a qdd + h_a - J_a^T lam <= tau_hi`` as the layout holds it."""
    asm, q = scene(name)
    v = asm.project_velocity(q, 0.3 * RNG.standard_normal(asm.nv))
    qp = HybridQP(asm, elimination=elimination)
    task = JointAccelerationTask(np.zeros(qp.na), weight=1.0)
    qp.solve(q, v, Command(tasks=(task,)))
    lay = qp._last
    k = next(i for i, t in enumerate(lay.terms) if t.name == "torque_limits")
    w = lay.writers[k]
    el, ctx = qp.elim, qp.context
    T = np.zeros((el.na, el.nz))
    if el.reduced:  # qdd = [z_a; K lam + k0]
        Minv_u = np.linalg.inv(ctx.M[el.na :, el.na :])
        T[:, : el.na] = ctx.M[: el.na, : el.na]
        T[:, el.lam] = -ctx.J[:, : el.na].T
        t0 = ctx.h[: el.na] - ctx.M[: el.na, el.na :] @ (Minv_u @ ctx.h[el.na :])
    else:
        T[:, : el.nv] = ctx.M[: el.na]
        T[:, el.lam] = -ctx.J[:, : el.na].T
        t0 = ctx.h[: el.na]
    close(w.Gz, T)
    close(w.hl, qp.tau_lo - t0, scale=1.0 + np.abs(qp.tau_lo).max())
    close(w.h, qp.tau_hi - t0, scale=1.0 + np.abs(qp.tau_hi).max())


# --------------------------------------------------------------------------- the checks in front of the kernels


def test_rows_that_do_not_fit_raise():
    asm, q = scene("weld")
    qp = HybridQP(asm)
    qp.evaluate(q, np.zeros(asm.nv))
    el = qp.elim
    with pytest.raises(ShapeError):
        el.qdd_rows(np.ones((2, el.nv - 1)), np.zeros((2, el.nz)), np.zeros(2))
    with pytest.raises(ShapeError):
        el.qdd_rows(np.ones((2, el.nv)), np.zeros((3, el.nz)), np.zeros(3))
    with pytest.raises(ShapeError):
        el.tau_rows(np.ones((2, el.na + 1)), np.zeros((2, el.nz)), np.zeros(2))
    with pytest.raises(ShapeError):
        el.tau_rows(None, np.zeros((el.na - 1, el.nz)), np.zeros(el.na - 1))


def test_joint_limit_states_that_do_not_fit_raise():
    jl = JointLimitBounds(limits(4))  # q has one more entry than v (q_index = v_index + 1)
    with pytest.raises(ShapeError):
        jl.bounds(np.zeros(4), np.zeros(4))
    lo, hi = jl.bounds(np.zeros(5), np.zeros(4))
    assert lo.shape == hi.shape == (4,)
    with pytest.raises(ValueError):  # NumPy's error, as before the kernel
        jl.active(np.zeros(2))
    np.testing.assert_array_equal(jl.active([0.0] * 4), jl.active(np.zeros(4)))
