"""Seed Part II constraint space (eqs 22-28): closed forms, skew symmetry, and agreement with the joint-space DAE."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from formulations.arms import neutral_configuration, planar_two_link, spatial_arm
from formulations.assembly import Arm, Assembly, Contact
from formulations.constraint_space import SingleArmConstraintSpace
from formulations.dynamics import constraint_terms, mass_matrix, nonlinear_effects
from formulations.errors import ParameterError, SingularJacobianError
from formulations.surfaces import Plane, Sphere, Surface
from tests import closed_forms as cf
from tests.fd import rate
from tests.scenes import planar_two_link_on_wall, wall_q

RNG = np.random.default_rng(5)


def _two_link_on_ball():
    return Assembly(
        [Arm(planar_two_link(), "arm")], surfaces=[Contact(Sphere([0.2, -0.1, 0.0], 1.4), frame="arm/tool")]
    )


def _six_dof_on(surface):
    return Assembly([Arm(spatial_arm(6), "arm")], surfaces=[Contact(surface, frame="arm/tool")])


TILTED = Plane([0.2, -0.1, 1.0], 0.3)
BALL = Sphere([0.4, 0.1, 0.2], 0.5)


def _scenes():
    yield "wall", planar_two_link_on_wall(1.2), wall_q(1.2, 0.6)
    yield "ball", _two_link_on_ball(), np.array([0.2, 1.1])
    q6 = neutral_configuration(spatial_arm(6))
    yield "tilted plane", _six_dof_on(TILTED), q6
    yield "sphere", _six_dof_on(BALL), q6


SCENES = list(_scenes())


def test_wall_matches_the_seed_example():
    """Part II section 4: J_phi = E, J_w = J, J_w^-T J_Omega^T = E_f, M_w = J^-T M J^-1."""
    asm = planar_two_link_on_wall(1.2)
    cs = SingleArmConstraintSpace(asm)
    q = wall_q(1.2, 0.6)
    t = cs.terms(asm.create_data(), q, np.array([0.3, -0.2]))
    J = cf.two_link_J(q)
    np.testing.assert_allclose(t.J_w, J, atol=1e-12)
    J_Omega = J[:1]  # J_f J with J_f = [1, 0]
    np.testing.assert_allclose(np.linalg.solve(t.J_w.T, J_Omega.T), t.E_f, atol=1e-12)
    Jinv = np.linalg.inv(J)
    np.testing.assert_allclose(t.M_w, Jinv.T @ cf.two_link_M(q) @ Jinv, atol=1e-10)
    np.testing.assert_allclose(t.G_w, Jinv.T @ cf.two_link_G(q), atol=1e-10)
    assert abs(t.x_f) < 1e-12 and t.x_t == pytest.approx([0.6])
    np.testing.assert_allclose(t.E_t, [[0.0], [1.0]])


@pytest.mark.parametrize(("name", "asm", "q"), SCENES, ids=[s[0] for s in SCENES])
def test_Mw_dot_minus_2Cw_is_skew_symmetric(name, asm, q):
    """Part II Property 2, with M_w' from finite differences along qd."""
    cs = SingleArmConstraintSpace(asm)
    data = asm.create_data()
    for _ in range(3):
        v = RNG.normal(size=asm.nv)
        t = cs.terms(data, q, v)
        Mw_dot = rate(lambda qq, v=v: cs.terms(data, qq, v).M_w, asm.model, q, v)
        N = Mw_dot - 2.0 * t.C_w
        assert np.abs(N + N.T).max() < 1e-9 * max(1.0, np.abs(Mw_dot).max()), name
        Jw_dot = rate(lambda qq, v=v: cs.terms(data, qq, v).J_w, asm.model, q, v)
        np.testing.assert_allclose(t.J_w_dot, Jw_dot, atol=1e-8)


@pytest.mark.parametrize(("name", "asm", "q"), SCENES, ids=[s[0] for s in SCENES])
def test_eq_26a_holds_for_the_joint_space_solution(name, asm, q):
    """Solve the joint-space DAE (9a, b) by KKT, then check M_w xdd_w + C_w xd_w + G_w = F - E_f lambda (eq 26a)."""
    cs = SingleArmConstraintSpace(asm)
    data = asm.create_data()
    q = asm.project(q)
    v = asm.project_velocity(q, RNG.normal(size=asm.nv))
    T = RNG.normal(scale=3.0, size=asm.nv)
    M, h = mass_matrix(asm.model, data, q), nonlinear_effects(asm.model, data, q, v)
    J, drift = constraint_terms(asm, data, q, v)
    K = np.block([[M, -J.T], [J, np.zeros((1, 1))]])
    sol = np.linalg.solve(K, np.r_[T - h, -drift])
    qdd, lam = sol[: asm.nv], sol[asm.nv :]
    t = cs.terms(data, q, v)
    xdd_w = t.J_w @ qdd + t.J_w_dot @ v
    assert abs(xdd_w[0]) < 1e-9 and abs(t.xd_w[0]) < 1e-12  # x_f stays 0 (eq 26b)
    lhs = t.M_w @ xdd_w + t.C_w @ t.xd_w + t.G_w
    np.testing.assert_allclose(lhs, t.to_constraint_space(T) - t.E_f @ lam, atol=1e-8)
    np.testing.assert_allclose(t.to_joint_space(t.to_constraint_space(T)), T, atol=1e-10)


def test_bad_input():
    with pytest.raises(SingularJacobianError, match="7 joints"):
        SingleArmConstraintSpace(_six_dof_on_7())
    no_tangent = Surface(lambda p: p[2] - 0.1)
    with pytest.raises(ParameterError, match="no tangent map"):
        SingleArmConstraintSpace(_six_dof_on(no_tangent))
    asm = planar_two_link_on_wall(1.2)
    cs = SingleArmConstraintSpace(asm)
    with pytest.raises(SingularJacobianError, match="J_w is singular"):
        cs.terms(asm.create_data(), np.array([0.0, 0.0]), np.zeros(2))  # arm stretched: J singular


def _six_dof_on_7():
    return Assembly([Arm(spatial_arm(7), "arm")], surfaces=[Contact(TILTED, frame="arm/tool")])


def test_elastic_contact_keeps_the_penetration_coordinate():
    asm = planar_two_link_on_wall(1.2, stiffness=1e4)
    assert asm.n_constraints == 0  # an elastic wall is not a constraint
    cs = SingleArmConstraintSpace(asm)
    q = wall_q(1.201, 0.5)
    t = cs.terms(asm.create_data(), q, np.zeros(2))
    assert t.x_f == pytest.approx(0.001, abs=1e-12)  # seed eq 18: x_fa - x_f


@pytest.mark.parametrize("name, asm, q", SCENES, ids=[s[0] for s in SCENES])
def test_terms_given_the_context_dynamics_equal_the_terms_computed_alone(name, asm, q):
    """``terms_given`` with ``M`` and ``h`` from ``pin.computeAllTerms`` (as a controller's step context has
    them) against :meth:`terms` on its own data, at moving states."""
    cs = SingleArmConstraintSpace(asm)
    model = asm.model
    for k in range(3):
        q_k = q + 0.05 * k * RNG.standard_normal(model.nq)
        v = RNG.standard_normal(model.nv)
        ref = cs.terms(asm.create_data(), q_k, v)
        full = asm.create_data()
        pin.computeAllTerms(model, full, q_k, v)
        got = cs.terms_given(asm.create_data(), q_k, v, full.M.copy(), full.nle.copy())
        for field in ref._fields:
            a, b = np.asarray(getattr(ref, field)), np.asarray(getattr(got, field))
            np.testing.assert_allclose(b, a, rtol=1e-11, atol=1e-11 * (1.0 + np.abs(a).max()), err_msg=field)
        assert np.abs(ref.G_w).max() > 1.0 and np.abs(ref.J_w_dot).max() > 1e-3  # gravity and motion enter
