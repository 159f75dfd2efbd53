"""Seed Part III (eqs 24-40) against the joint-space DAE of the whole assembly, finite differences and identities."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from formulations.arms import planar_two_link, spatial_arm
from formulations.assembly import Arm, Assembly, Contact, Grasp, RigidObject
from formulations.cooperative import CooperativeConstraintSpace
from formulations.dynamics import constraint_terms, mass_matrix, nonlinear_effects
from formulations.errors import ParameterError, SingularJacobianError
from formulations.surfaces import Plane
from tests.fd import rate
from tests.scenes import two_arms_box

RNG = np.random.default_rng(21)
SIX = [0.0, 0.5, 1.2, 0.0, 0.4, 0.0]
TABLE = Plane([0.0, 0.0, 1.0], 0.0, name="table")
FLOOR = Plane([0.0, 1.0, 0.0], -0.4, tangent_basis=[[1.0, 0.0], [0.0, 0.0], [0.0, -1.0]], name="floor")


def box_free():
    asm = two_arms_box(6)
    return asm, asm.project(asm.configuration({"left": SIX, "right": SIX}))


def box_on_table():
    asm = two_arms_box(6, surfaces=[Contact(TABLE, "object", np.array([0.05, 0.0, -0.1]))])
    return asm, asm.project(asm.configuration({"left": SIX, "right": SIX}))


def _planar(n_arms: int, surfaces=()):
    arms, grasps = [], []
    for k in range(n_arms):
        angle = np.pi + 2 * np.pi * k / n_arms
        direction = np.array([np.cos(angle), np.sin(angle), 0.0])
        base = pin.SE3(pin.utils.rotate("z", angle + np.pi), 1.6 * direction)
        arms.append(Arm(planar_two_link(), f"arm{k}", base))
        grasps.append(Grasp(f"arm{k}", 0.2 * direction, "point"))
    obj = RigidObject(1.5, np.diag([0.01, 0.01, 0.03]), planar=True)
    asm = Assembly(arms, obj, grasps, surfaces)
    guess = {a.name: [0.6, -1.2] for a in arms}
    return asm, asm.project(asm.configuration(guess, object_pose=np.zeros(3)))


def planar_pair_on_floor():
    return _planar(2, [Contact(FLOOR, "object", np.array([0.0, -0.1, 0.0]))])


def planar_triple():
    return _planar(3)


SCENES = {
    "box free": box_free,
    "box on table": box_on_table,
    "planar pair on floor": planar_pair_on_floor,
    "planar triple": planar_triple,
}


def _space(asm, q):
    needs_reference = asm.planar and len(asm.grasps) == 3
    return CooperativeConstraintSpace(asm, reference_q=q if needs_reference else None)


@pytest.mark.parametrize("name", SCENES)
def test_eq_39_holds_for_the_joint_space_solution(name):
    """Solve the whole assembly's DAE by KKT; then the seed's eqs 28, 39 and 40 must hold with its multipliers."""
    asm, q = SCENES[name]()
    cs = _space(asm, q)
    data = asm.create_data()
    v = asm.project_velocity(q, RNG.normal(size=asm.nv))
    T_s = RNG.normal(scale=4.0, size=asm.n_actuated)
    M, h = mass_matrix(asm.model, data, q), nonlinear_effects(asm.model, data, q, v)
    J, drift = constraint_terms(asm, data, q, v)
    nc = J.shape[0]
    sol = np.linalg.solve(np.block([[M, -J.T], [J, np.zeros((nc, nc))]]), np.r_[asm.S.T @ T_s - h, -drift])
    qdd, lam = sol[: asm.nv], sol[asm.nv :]
    t = cs.terms(data, q, v)
    act = asm.actuated_v
    xdd_c = t.J_c @ qdd[act] + t.J_c_dot @ v[act]
    np.testing.assert_allclose(t.xd_c[: cs.l], 0.0, atol=1e-11)  # on the manifold: x_f' = 0
    np.testing.assert_allclose(xdd_c[: cs.l], 0.0, atol=1e-9)  # and x_f'' = 0 (eq 39b)
    F_cl = t.to_constraint_space(T_s) - (t.M_c @ xdd_c + t.C_c @ t.xd_c + t.G_c)
    np.testing.assert_allclose(F_cl[cs.l :], 0.0, atol=1e-9)  # eq 40a: no contact force in the tangent rows
    n_grasp = sum(cs.d_g)
    F_s = lam[:n_grasp]
    np.testing.assert_allclose(F_cl[cs.m_c : cs.l], lam[n_grasp:], atol=1e-9)  # surface normal force lambda
    F_os = t.Q_s @ F_s
    np.testing.assert_allclose(t.grasp_wrenches(F_os, F_cl), F_s, atol=1e-8)  # eq 28 with the seed's f_cl


@pytest.mark.parametrize("name", SCENES)
def test_skew_symmetry_and_rates(name):
    """Part III Property 3 (M_u' - 2C_u) and Property 2 of eq 39 (M_c' - 2C_c), and J_c' by finite differences."""
    asm, q = SCENES[name]()
    cs = _space(asm, q)
    data = asm.create_data()
    v = asm.project_velocity(q, RNG.normal(size=asm.nv))
    v /= np.linalg.norm(v)
    t = cs.terms(data, q, v)
    for key, C in (("M_u", t.C_u), ("M_c", t.C_c)):
        Mdot = rate(lambda qq, key=key: getattr(cs.terms(data, qq, v), key), asm.model, q, v, h=5e-5)
        N = Mdot - 2.0 * C
        # relative 1e-10; the scale covers the rate and the FD round-off eps |M| / h of large M_c
        scale = max(1.0, np.abs(Mdot).max(), np.abs(getattr(t, key)).max())
        assert np.abs(N + N.T).max() < 2e-10 * scale, key
    np.testing.assert_allclose(t.J_c_dot, rate(lambda qq: cs.terms(data, qq, v).J_c, asm.model, q, v), atol=1e-8)


@pytest.mark.parametrize("name", SCENES)
def test_identities(name):
    asm, q = SCENES[name]()
    cs = _space(asm, q)
    v = asm.project_velocity(q, RNG.normal(size=asm.nv))
    t = cs.terms(asm.create_data(), q, v)
    np.testing.assert_allclose(t.Q_s @ t.S, 0.0, atol=1e-12)
    assert np.linalg.matrix_rank(t.S) == cs.m_c
    np.testing.assert_allclose(np.linalg.solve(t.J_c.T, t.J_hash.T), t.E_f, atol=1e-10)  # J_c^-T J_#^T = E_f
    np.testing.assert_allclose(t.J_sL @ np.linalg.pinv(t.J_sL), np.eye(cs.d_o), atol=1e-10)
    qd_s = v[asm.actuated_v]
    np.testing.assert_allclose(t.J_sL @ qd_s, t.v_o, atol=1e-10)  # eq 25 recovers the object's own twist
    np.testing.assert_allclose(t.Q_s.T @ t.v_o, t.J_s @ qd_s, atol=1e-10)  # eq 9
    assert np.linalg.eigvalsh(t.M_c)[0] > 0


def test_squeeze_basis_is_the_grasp_line():
    asm, q = planar_pair_on_floor()
    t = _space(asm, q).terms(asm.create_data(), q, np.zeros(asm.nv))
    r = asm.grasp_offsets(asm.create_data(), q)
    u = (r[1] - r[0]) / np.linalg.norm(r[1] - r[0])
    np.testing.assert_allclose(t.S[:, 0], np.r_[-u, u], atol=1e-12)


def test_bad_input():
    with pytest.raises(SingularJacobianError, match=r"J_c .* must be square: the arms have 14 joints"):
        CooperativeConstraintSpace(two_arms_box(7))
    lonely = Assembly([Arm(spatial_arm(6), "a")], surfaces=[Contact(TABLE, "a/tool")])
    with pytest.raises(ParameterError, match="needs an object"):
        CooperativeConstraintSpace(lonely)
    arms = [Arm(spatial_arm(6), "a"), Arm(spatial_arm(6), "b")]
    with pytest.raises(ParameterError, match=r"every arm must grasp the object.*\['b'\]"):
        CooperativeConstraintSpace(Assembly(arms, RigidObject(1.0, np.eye(3)), [Grasp("a")]))
    soft = Plane([0, 0, 1], 0.0, stiffness=1e4)
    with pytest.raises(ParameterError, match="elastic"):
        CooperativeConstraintSpace(two_arms_box(6, surfaces=[Contact(soft, "object")]))
    asm, _ = planar_triple()
    with pytest.raises(ParameterError, match="pass reference_q"):
        CooperativeConstraintSpace(asm)


@pytest.mark.parametrize("name", SCENES)
def test_terms_given_the_context_dynamics_equal_the_terms_computed_alone(name):
    """``terms_given`` with ``M`` and ``h`` from ``pin.computeAllTerms`` (as a controller's step context has
    them) against :meth:`terms` on its own data, at a moving state on the manifold."""
    asm, q = SCENES[name]()
    cs = _space(asm, q)
    v = asm.project_velocity(q, RNG.normal(size=asm.nv))
    ref = cs.terms(asm.create_data(), q, v)
    full = asm.create_data()
    pin.computeAllTerms(asm.model, full, q, v)
    got = cs.terms_given(asm.create_data(), q, v, full.M.copy(), full.nle.copy())
    for field in ref._fields:
        a, b = getattr(ref, field), getattr(got, field)
        if isinstance(a, np.ndarray):
            scale = 1.0 + (np.abs(a).max() if a.size else 0.0)
            np.testing.assert_allclose(b, a, rtol=1e-10, atol=1e-10 * scale, err_msg=field)
        else:
            assert b == pytest.approx(a, rel=1e-10, abs=1e-12), field
    assert np.abs(ref.G_c).max() > 1.0  # gravity enters
