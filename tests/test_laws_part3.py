"""Seed Part III section 3: the cooperative hybrid laws, closed loop and closed form.

Closed loop on :class:`sim.plant.Plant` (RK4 with projection), the law sampled
every ``DT = 1 ms`` with its torque held; it receives the plant's
``last_grasp_wrenches`` and ``last_surface_forces["contact0"]`` (the forces at
the start of the previous step).

Scenes:

- two planar two-link arms holding a 1.5 kg planar object by point grasps on
  either side, the object's bottom point on the floor ``y = -0.4`` (the scene of
  ``tests/test_cooperative.py``): ``N = 4`` joints, ``l = m_c + m = 1 + 1``
  force directions (the squeeze along the grasp line and the floor's normal
  force), ``d_o - m = 2`` tangent directions (the contact point's x and the
  object's angle);
- two ``spatial_arm(6)`` welded to a box on a table (``sim.scenes``), for the
  spatial path (orientation errors, welds, 12 joints): short runs only.

Gains (the seed gives none): as in Part II, ``k_p = 100, k_v = 25`` (tangent
poles -5 and -20), ``k_f = 10`` (force rate 10 1/s); the adaptive law has
``k = 30`` and ``k_u = 8``.  The independent references write the planar
scene out by hand (closed-form two-link ``M, C, G, J``, the object's
``diag(m, m, I)``, ``Q_s``, ``S = [-u; u]``, ``J_f``, ``J_t``) and take the
time derivatives ``J_sL'``, ``J_c'`` by central differences along the motion.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from formulations.arms import planar_two_link, spatial_arm
from formulations.assembly import Arm, Assembly, Contact, Grasp, RigidObject
from formulations.cooperative import CooperativeConstraintSpace
from formulations.dynamics import constraint_terms, mass_matrix, nonlinear_effects
from formulations.errors import NotSPDError, ParameterError, ShapeError, SingularJacobianError
from formulations.regressor import parameters
from formulations.surfaces import Plane
from qphybrid.laws import (
    ConstantOrientation,
    CooperativeComputedTorque,
    CooperativeRegressor,
    CooperativeRobustAdaptive,
    Cosine,
    InternalForceError,
    NotTwiceDifferentiableError,
    PolynomialTrajectory,
    constraint_space_regressor,
    internal_force_coordinates,
    stack_grasp_wrenches,
)
from sim.plant import Plant
from sim.scenes import two_arms_box, two_arms_box_on_table, two_arms_box_q
from tests.closed_forms import two_link_C_christoffel, two_link_G, two_link_J, two_link_M

DT = 1e-3
G = 9.8
FLOOR = Plane([0.0, 1.0, 0.0], -0.4, tangent_basis=[[1.0, 0.0], [0.0, 0.0], [0.0, -1.0]], name="floor")
BASE_ANGLES = (0.0, math.pi)  # arm0 at (-1.6, 0) facing +x, arm1 at (1.6, 0) facing -x
GRASPS = (np.array([-0.2, 0.0]), np.array([0.2, 0.0]))  # in the object frame
RHO0 = np.array([0.0, -0.1])  # the object's floor contact point, object frame
TRUE = dict(m1=1.0, m2=1.0, m_o=1.5)
NOMINAL = dict(m1=1.3, m2=0.8, m_o=2.0)
I_O = 0.03
CT_GAINS = dict(k_p=100.0, k_v=25.0, k_f=10.0)
SLOWEST = 5.0
RA_GAINS = dict(k=30.0, k_u=8.0, k_f=10.0, Gamma=0.1, sigma0=1.0)
RNG = np.random.default_rng(11)


# --------------------------------------------------------------------------------------------------
# Scenes
# --------------------------------------------------------------------------------------------------


def pair(m1=1.0, m2=1.0, m_o=1.5):
    """The planar pair on the floor (see the module docstring), and a closed configuration."""
    arms, grasps = [], []
    for k, angle in enumerate(BASE_ANGLES):
        base = pin.SE3(pin.utils.rotate("z", angle), np.array([-1.6 if k == 0 else 1.6, 0.0, 0.0]))
        arms.append(Arm(planar_two_link(1.0, 1.0, m1, m2), f"arm{k}", base))
        grasps.append(Grasp(f"arm{k}", np.r_[GRASPS[k], 0.0], "point"))
    obj = RigidObject(m_o, np.diag([0.01, 0.01, I_O]), planar=True)
    asm = Assembly(arms, obj, grasps, [Contact(FLOOR, "object", np.r_[RHO0, 0.0])])
    q = asm.project(asm.configuration({a.name: [0.6, -1.2] for a in arms}, object_pose=np.zeros(3)))
    return asm, q


def box_on_table():
    """Two spatial_arm(6) welded to the box of ``sim.scenes.two_arms_box``, its bottom centre on the table z = 0.25.

    A well-conditioned closed configuration (smallest singular value of J_c about 0.14): the box
    upright at (0.4, 0, 0.35), the arms projected from a posture found by a small search.  (The
    projection of ``sim.scenes.two_arms_box_on_table(6)`` lands near a singularity of the left arm,
    smallest singular value of J_c 0.0085, where eq 41's J_c^-1 makes the loop diverge within 0.1 s.)
    The projection turns two joints a full turn past their limits; they are wrapped back by 2 pi.
    """
    table = Plane([0.0, 0.0, 1.0], 0.25, name="table")
    asm = two_arms_box(6, surfaces=[Contact(table, "object", np.array([0.0, 0.0, -0.1]))])
    weights = np.ones(asm.nv)
    weights[asm.object_v] = 1e4  # keep the box where it is, move the arms
    guess = {"left": [1.33, -0.75, -1.6, -0.27, -2.4, -1.83], "right": [1.83, -0.71, -1.69, -2.73, 2.21, -1.23]}
    q = asm.project(asm.configuration(guess, object_pose=np.array([0.4, 0.0, 0.35])), weights=weights)
    arms = asm.actuated_v  # revolute, one coordinate each, first in q
    q[arms] -= 2.0 * np.pi * np.round(q[arms] / (2.0 * np.pi))
    asm.joint_limits().check(q)
    return asm, q


def random_pair_state(asm):
    guess = {a.name: [0.6 + RNG.uniform(-0.1, 0.1), -1.2 + RNG.uniform(-0.1, 0.1)] for a in asm.arms}
    pose = pin.SE3(pin.utils.rotate("z", RNG.uniform(-0.1, 0.1)), np.array([RNG.uniform(-0.05, 0.05), 0.0, 0.0]))
    q = asm.project(asm.configuration(guess, object_pose=pose))
    return q, asm.project_velocity(q, RNG.normal(size=asm.nv))


def constant(value):
    return PolynomialTrajectory(np.atleast_1d(np.asarray(value, dtype=float))[None, :])


def run(law, plant, t_end):
    records = []
    wrenches = {a.name: np.zeros(3 if plant.assembly.planar else 6) for a in plant.assembly.arms}
    lam = 0.0
    for _ in range(round(t_end / plant.dt)):
        s = plant.state
        sig = law.step(s.t, s.q, s.v, wrenches, lam)
        plant.step(sig.tau)
        wrenches, lam = plant.last_grasp_wrenches, plant.last_surface_forces["contact0"]
        records.append((sig, s.q.copy()))
    return records


def decay_rate(t, x, lo, hi):
    sel = (t >= lo) & (t <= hi)
    return -np.polyfit(t[sel], np.log(np.abs(x[sel])), 1)[0]


def kkt(asm, q, v, tau):
    data = asm.create_data()
    M, h = mass_matrix(asm.model, data, q), nonlinear_effects(asm.model, data, q, v)
    J, drift = constraint_terms(asm, data, q, v)
    nc = J.shape[0]
    sol = np.linalg.solve(np.block([[M, -J.T], [J, np.zeros((nc, nc))]]), np.r_[asm.S.T @ tau - h, -drift])
    return sol[: asm.nv], sol[asm.nv :]


# --------------------------------------------------------------------------------------------------
# The planar pair written out by hand (independent of formulations.cooperative)
# --------------------------------------------------------------------------------------------------


def _rot(th):
    c, s = math.cos(th), math.sin(th)
    return np.array([[c, -s], [s, c]])


def seed_kinematics(q):
    """Part III eqs 9, 25, 28, 32, 37 for the planar pair at the full configuration ``q``."""
    th = math.atan2(q[7], q[6])
    J_s = np.zeros((4, 4))
    for k, phi in enumerate(BASE_ANGLES):
        J_s[2 * k : 2 * k + 2, 2 * k : 2 * k + 2] = two_link_J([phi + q[2 * k], q[2 * k + 1]])
    r = [_rot(th) @ g for g in GRASPS]
    Q = np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0], [-r[0][1], r[0][0], -r[1][1], r[1][0]]])
    J_sL = np.linalg.solve(Q @ Q.T, Q @ J_s)
    u = (r[1] - r[0]) / np.linalg.norm(r[1] - r[0])
    S = np.r_[-u, u][:, None]
    rho = _rot(th) @ RHO0
    A = np.array([[1.0, 0.0, -rho[1]], [0.0, 1.0, rho[0]]])  # contact-point velocity = A v_o
    J_f = -(np.array([0.0, 1.0]) @ A)[None, :]
    J_t = np.vstack([np.array([1.0, 0.0]) @ A, [0.0, 0.0, 1.0]])
    J_c = np.vstack([S.T @ J_s, J_f @ J_sL, J_t @ J_sL])
    return dict(J_s=J_s, J_sL=J_sL, S=S, Q=Q, J_c=J_c, x_t=np.array([q[4] + rho[0], th]))


def seed_terms(model, q, v, m1, m2, m_o):
    """Eqs 35 and 39 with the closed-form two-link terms; J_sL', J_c' by central differences along v."""
    h = 1e-6
    plus, minus = seed_kinematics(pin.integrate(model, q, h * v)), seed_kinematics(pin.integrate(model, q, -h * v))
    k = seed_kinematics(q)
    J_sL_dot = (plus["J_sL"] - minus["J_sL"]) / (2 * h)
    J_c_dot = (plus["J_c"] - minus["J_c"]) / (2 * h)
    M_s, C_s, G_s = np.zeros((4, 4)), np.zeros((4, 4)), np.zeros(4)
    for i, phi in enumerate(BASE_ANGLES):
        qa, qda, sl = q[2 * i : 2 * i + 2], v[2 * i : 2 * i + 2], slice(2 * i, 2 * i + 2)
        M_s[sl, sl] = two_link_M(qa, 1.0, 1.0, m1, m2)
        C_s[sl, sl] = two_link_C_christoffel(qa, qda, 1.0, 1.0, m1, m2)
        G_s[sl] = two_link_G([phi + qa[0], qa[1]], 1.0, 1.0, m1, m2, g=G)
    M_o, G_o = np.diag([m_o, m_o, I_O]), np.array([0.0, m_o * G, 0.0])
    J_sL = k["J_sL"]
    M_u = M_s + J_sL.T @ M_o @ J_sL
    C_u = C_s + J_sL.T @ M_o @ J_sL_dot  # planar C_o = 0
    G_u = G_s + J_sL.T @ G_o
    Ji = np.linalg.inv(k["J_c"])
    k.update(
        M_c=Ji.T @ M_u @ Ji,
        C_c=Ji.T @ (C_u - M_u @ Ji @ J_c_dot) @ Ji,
        G_c=Ji.T @ G_u,
        xd_c=k["J_c"] @ v[:4],
    )
    return k


# --------------------------------------------------------------------------------------------------
# Theorem 1
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("offset", [(0.02, 0.0), (0.0, 0.05)], ids=["slide", "turn"])
def test_theorem1_planar_pair_errors_vanish_at_the_designed_rates(offset):
    """Eqs 43-44 on the plant: e_t decays at the slowest pole (5 1/s), each force error at k_f = 10 1/s.

    The force rates are read off the sliding run only: while the object turns, the grasp line (the
    basis S) turns too, and ``f_cl = S^+ F_s`` of a wrench one sample old mixes in a part of the
    manipulating force of order ``dt |omega| |F_o|`` (1e-5 N here), which blurs a fit of 1e-7 N.
    """
    asm, q = pair()
    x_t0 = seed_kinematics(q)["x_t"]
    target = x_t0 + np.array(offset)
    law = CooperativeComputedTorque(asm, constant(target), lambda_d=8.0, f_cl_d=-5.0, e_F0=[0.05, -0.1], **CT_GAINS)
    plant = Plant(asm, DT)
    plant.reset(q)
    rec = run(law, plant, 3.5)
    t = np.array([s.t for s, _ in rec])
    e = np.array([s.e_t for s, _ in rec])
    e_f = np.array([s.e_f for s, _ in rec])
    assert np.abs(e[-1]).max() < 1e-6 and np.abs(e_f[-1]).max() < 1e-6
    moving = int(np.argmax(np.abs(offset)))
    assert abs(decay_rate(t, e[:, moving], 1.0, 2.5) / SLOWEST - 1.0) < 0.03
    if moving == 0:
        assert np.abs(e[:, 1]).max() < 1e-3 * offset[0]  # decoupled up to the sampling (ZOH) error
        for i in range(2):  # sampled: rate -log(1 - k_f dt)/dt = 10.05
            assert abs(decay_rate(t, e_f[:, i], 0.2, 1.5) / 10.0 - 1.0) < 0.01
    final = rec[-1][0]
    np.testing.assert_allclose(final.F_cl, [-5.0, 8.0], atol=1e-6)  # squeeze 5 N, press 8 N
    np.testing.assert_allclose(final.x_t, target, atol=1e-6)


def test_theorem1_spatial_box_on_table_converges():
    """Two spatial_arm(6) welded to a box on a table: orientation and welds; a short run (1.5 s)."""
    asm, q = box_on_table()
    cs = CooperativeConstraintSpace(asm)
    data = asm.create_data()
    cs.terms(data, q, np.zeros(asm.nv))
    p = data.oMf[cs.contact_frame].translation
    x_t0 = np.asarray(cs.surface.tangent_coordinates(p))
    R0 = data.oMf[asm.object_frame].rotation.copy()
    orient = ConstantOrientation(pin.exp3(np.array([0.0, 0.0, 0.05])) @ R0)
    law = CooperativeComputedTorque(
        asm, constant(x_t0 + np.array([0.01, -0.01])), orientation=orient, lambda_d=10.0, **CT_GAINS
    )
    plant = Plant(asm, DT)
    plant.reset(q)
    rec = run(law, plant, 1.5)
    e0, e1 = np.linalg.norm(rec[0][0].e_t), np.linalg.norm(rec[-1][0].e_t)
    assert e1 < 2.0 * math.exp(-SLOWEST * 1.5) * e0  # A e^(-5t) + B e^(-20t), overdamped
    assert np.abs(rec[-1][0].e_f).max() < 1e-3
    assert rec[-1][0].tau.shape == (12,)


@pytest.mark.parametrize("scene", ["pair", "box"])
def test_closed_loop_identity_of_eq_42(scene):
    """Eq 41's torque in the exact DAE gives xdd_t = xdd_td - k_v ed_t - k_p e_t and F_cl = F_cl,d - k_f e_F."""
    if scene == "pair":
        asm, _ = pair()
        q, v = random_pair_state(asm)
        traj, orient = Cosine([0.02, 0.05], 3.0, offset=seed_kinematics(q)["x_t"]), None
    else:
        asm, q = box_on_table()
        v = asm.project_velocity(q, RNG.normal(scale=0.3, size=asm.nv))
        traj, orient = Cosine([0.01, 0.02], 3.0), ConstantOrientation(np.eye(3))
    cs = CooperativeConstraintSpace(asm)
    e_F0 = RNG.normal(scale=0.1, size=cs.l)
    f_cl_d = RNG.normal(size=cs.m_c)
    law = CooperativeComputedTorque(asm, traj, orientation=orient, lambda_d=9.0, f_cl_d=f_cl_d, e_F0=e_F0, **CT_GAINS)
    sig = law.step(0.7, q, v, np.zeros(sum(cs.d_g)), 0.0)
    qdd, lam = kkt(asm, q, v, sig.tau)
    terms = cs.terms(asm.create_data(), q, v)
    act = asm.actuated_v
    xdd_c = terms.J_c @ qdd[act] + terms.J_c_dot @ v[act]
    ydd = traj(0.7).qdd
    expected = (np.r_[ydd, np.zeros(3)] if scene == "box" else ydd) - 25.0 * sig.ed_t - 100.0 * sig.e_t
    np.testing.assert_allclose(xdd_c[cs.l :], expected, atol=1e-7)  # eq 43
    np.testing.assert_allclose(xdd_c[: cs.l], 0.0, atol=1e-7)  # eq 39b
    n_grasp = sum(cs.d_g)
    S = terms.S
    F_cl = np.r_[np.linalg.solve(S.T @ S, S.T @ lam[:n_grasp]), lam[n_grasp:]]
    np.testing.assert_allclose(F_cl, np.r_[f_cl_d, 9.0] - 10.0 * e_F0, atol=1e-7)  # eq 44


# --------------------------------------------------------------------------------------------------
# Theorem 2
# --------------------------------------------------------------------------------------------------


def test_theorem2_planar_pair_ultimately_bounded_in_the_ball():
    """Wrong masses (arms and object), |T_us| <= d_u: |x_ts| <= d_m / rho_min(k), d_m = d_u sup |J_c^-T|."""
    d_u = 1.0
    asm, q = pair(**TRUE)
    nominal, _ = pair(**NOMINAL)
    theta0 = parameters(nominal.model)
    theta_bar = 2.0 * float(np.linalg.norm(theta0))
    x_t0 = seed_kinematics(q)["x_t"]
    traj = Cosine([0.05, 0.1], 2.0, offset=x_t0 - np.array([0.05, 0.1]))
    law = CooperativeRobustAdaptive(nominal, traj, lambda_d=8.0, f_cl_d=-5.0, theta_bar=theta_bar, **RA_GAINS)

    def disturbance(t, qa, qda):  # |T_us| = d_u
        return d_u * np.array([np.sin(3 * t), np.cos(3 * t), np.sin(2 * t), np.cos(2 * t)]) / math.sqrt(2.0)

    plant = Plant(asm, DT, disturbance=disturbance)
    plant.reset(q)
    rec = run(law, plant, 4.0)
    sup = max(np.linalg.norm(np.linalg.inv(seed_kinematics(qq)["J_c"].T), 2) for _, qq in rec[::10])
    ball_s, ball_e = law.ultimate_bound(d_u * sup)
    late = [s for s, _ in rec if s.t >= 2.0]
    x_ts = max(np.linalg.norm(s.sliding[2:]) for s in late)
    e_t = max(np.linalg.norm(s.e_t) for s in late)
    assert x_ts < ball_s and e_t < ball_e, (x_ts, ball_s, e_t, ball_e)
    assert np.all(np.abs(rec[-1][0].sliding[:2]) < 1e-8)  # x_fs = 0 on the constraint manifold
    theta = np.array([s.theta_hat for s, _ in rec])
    assert np.all(np.isfinite(theta)) and np.linalg.norm(theta, axis=1).max() < theta_bar
    assert max(np.abs(s.e_f).max() for s in late) < 1.0  # e_f + k_f e_F bounded (eq 57)


# --------------------------------------------------------------------------------------------------
# Closed forms at random consistent states
# --------------------------------------------------------------------------------------------------


def test_computed_torque_equals_the_written_out_eq_41():
    asm, _ = pair(**TRUE)
    for _ in range(4):
        q, v = random_pair_state(asm)
        x_t = seed_kinematics(q)["x_t"]
        traj = Cosine([0.02, 0.05], 3.0, offset=x_t + RNG.normal(scale=0.01, size=2))
        e_F0 = RNG.normal(scale=0.1, size=2)
        law = CooperativeComputedTorque(asm, traj, lambda_d=8.0, f_cl_d=-5.0, e_F0=e_F0, **CT_GAINS)
        F_s, lam, t = RNG.normal(size=4), RNG.uniform(0.0, 15.0), RNG.uniform(0.0, 2.0)
        tau = law.torque(t, q, v, F_s, lam)
        w = seed_terms(asm.model, q, v, **TRUE)
        p = traj(t)
        e, ed = w["x_t"] - p.q, w["xd_c"][2:] - p.qd
        acc = np.r_[0.0, 0.0, p.qdd - 25.0 * ed - 100.0 * e]
        T_cs = w["M_c"] @ acc + w["C_c"] @ w["xd_c"] + w["G_c"] + np.r_[np.array([-5.0, 8.0]) - 10.0 * e_F0, 0, 0]
        np.testing.assert_allclose(tau, w["J_c"].T @ T_cs, rtol=1e-7, atol=1e-7)
        f_cl = float(w["S"][:, 0] @ F_s) / 2.0  # (S^T S)^-1 S^T F_s with |S|^2 = 2
        np.testing.assert_allclose(law.signals().F_cl, [f_cl, lam], atol=1e-12)


def test_robust_adaptive_equals_the_written_out_eq_47_at_the_initial_estimate():
    nominal, _ = pair(**NOMINAL)
    for _ in range(4):
        q, v = random_pair_state(nominal)
        traj = Cosine([0.02, 0.05], 3.0, offset=seed_kinematics(q)["x_t"])
        law = CooperativeRobustAdaptive(nominal, traj, lambda_d=8.0, f_cl_d=-5.0, theta_bar=100.0, **RA_GAINS)
        t = RNG.uniform(0.0, 2.0)
        sig = law.step(t, q, v, RNG.normal(size=4), 7.0)
        w = seed_terms(nominal.model, q, v, **NOMINAL)
        p = traj(t)
        e, ed = w["x_t"] - p.q, w["xd_c"][2:] - p.qd
        xd_cr, xdd_cr = np.r_[0.0, 0.0, p.qd - 8.0 * e], np.r_[0.0, 0.0, p.qdd - 8.0 * ed]
        s = w["xd_c"] - xd_cr
        T_cs = w["M_c"] @ xdd_cr + w["C_c"] @ xd_cr + w["G_c"] - 30.0 * s + np.r_[-5.0, 8.0, 0.0, 0.0]
        np.testing.assert_allclose(sig.tau, w["J_c"].T @ T_cs, rtol=1e-7, atol=1e-7)
        np.testing.assert_allclose(sig.sliding, s, atol=1e-8)


@pytest.mark.parametrize("scene", ["pair", "box on table", "box free"])
def test_cooperative_regressor_is_property_3(scene):
    """R_r Theta = M_c z + C_c y + G_c (eq 45a) with Theta = parameters(model) (arms, then the object)."""
    if scene == "pair":
        asms = [pair(**TRUE), pair(**NOMINAL)]
    else:
        asm = two_arms_box_on_table(6) if scene == "box on table" else two_arms_box(6)
        asms = [(asm, two_arms_box_q(asm))]
    for asm, q in asms:
        cs = CooperativeConstraintSpace(asm)
        data = asm.create_data()
        v = asm.project_velocity(q, RNG.normal(size=asm.nv))
        terms = cs.terms(data, q, v)
        Y = CooperativeRegressor(cs)
        y, z = RNG.normal(size=cs.n_joints), RNG.normal(size=cs.n_joints)
        R = constraint_space_regressor(
            lambda a, b, Y=Y, data=data, terms=terms, q=q, v=v: Y(data, terms, q, v, a, b),
            terms.J_c,
            terms.J_c_dot,
            y,
            z,
        )
        ref = terms.M_c @ z + terms.C_c @ y + terms.G_c
        theta = parameters(asm.model)
        np.testing.assert_allclose(R @ theta, ref, rtol=1e-10, atol=1e-11 * np.abs(ref).max())
        Yu = Y(data, terms, q, v, y, z)
        np.testing.assert_allclose(Yu @ theta, terms.M_u @ z + terms.C_u @ y + terms.G_u, atol=1e-10)
        assert np.all(Yu[:, Y.object_columns][:, 1:4] == 0.0)  # the object frame is its CoM


# --------------------------------------------------------------------------------------------------
# Internal forces
# --------------------------------------------------------------------------------------------------


def test_internal_force_basis_means_a_squeeze_along_the_grasp_line():
    asm, q = pair()
    law = CooperativeComputedTorque(asm, constant(seed_kinematics(q)["x_t"]), lambda_d=8.0, f_cl_d=-5.0, **CT_GAINS)
    sig = law.step(0.0, q, np.zeros(asm.nv), np.zeros(4), 8.0)
    k = seed_kinematics(q)
    u = k["S"][2:, 0]  # from grasp 0 to grasp 1
    np.testing.assert_allclose(sig.internal_wrench_d, np.r_[5.0 * u, -5.0 * u], atol=1e-12)  # pushes inwards
    np.testing.assert_allclose(k["Q"] @ sig.internal_wrench_d, 0.0, atol=1e-12)


def test_internal_force_as_a_stacked_wrench_is_checked_against_the_null_space():
    asm, q = pair()
    cs = CooperativeConstraintSpace(asm)
    terms = cs.terms(asm.create_data(), q, np.zeros(asm.nv))
    F_int = terms.S[:, 0] * -5.0
    np.testing.assert_allclose(internal_force_coordinates(terms, F_int), [-5.0], atol=1e-12)
    traj = constant(seed_kinematics(q)["x_t"])
    by_wrench = CooperativeComputedTorque(asm, traj, lambda_d=8.0, F_int_d=F_int, **CT_GAINS)
    by_coord = CooperativeComputedTorque(asm, traj, lambda_d=8.0, f_cl_d=-5.0, **CT_GAINS)
    F_s = RNG.normal(size=4)
    np.testing.assert_allclose(
        by_wrench.torque(0.0, q, np.zeros(asm.nv), F_s, 8.0), by_coord.torque(0.0, q, np.zeros(asm.nv), F_s, 8.0)
    )
    bad = F_int + np.array([1.0, 0.0, 1.0, 0.0])  # adds a net force of 2 N along x
    with pytest.raises(InternalForceError, match=r"not in the null space of Q_s: it exerts the resultant"):
        internal_force_coordinates(terms, bad)
    law = CooperativeComputedTorque(asm, traj, lambda_d=8.0, F_int_d=bad, **CT_GAINS)
    with pytest.raises(InternalForceError, match=r"Q_s F_int = \[2\.0"):
        law.step(0.0, q, np.zeros(asm.nv), F_s, 8.0)
    # a constant world-frame squeeze stops being internal once the object has turned
    q_turned, _ = random_pair_state(asm)
    with pytest.raises(InternalForceError):
        by_wrench.step(0.1, q_turned, np.zeros(asm.nv), F_s, 8.0)


def test_grasp_wrenches_as_mapping_or_stack():
    asm, q = pair()
    cs = CooperativeConstraintSpace(asm)
    w = {"arm0": [1.0, 2.0, 0.0], "arm1": [3.0, 4.0, 0.0]}
    np.testing.assert_array_equal(stack_grasp_wrenches(cs, w), [1.0, 2.0, 3.0, 4.0])
    with pytest.raises(ShapeError, match=r"wrench of arm 'arm1' must have shape \(3,\) or \(2,\)"):
        stack_grasp_wrenches(cs, {"arm0": [1.0, 2.0], "arm1": [1.0, 2.0, 3.0, 4.0]})
    with pytest.raises(KeyError, match=r"arm1"):
        stack_grasp_wrenches(cs, {"arm0": [1.0, 2.0]})
    traj = constant(seed_kinematics(q)["x_t"])
    a = CooperativeComputedTorque(asm, traj, lambda_d=8.0, **CT_GAINS).torque(0.0, q, np.zeros(7), w, 1.0)
    b = CooperativeComputedTorque(asm, traj, lambda_d=8.0, **CT_GAINS).torque(0.0, q, np.zeros(7), [1, 2, 3, 4], 1.0)
    np.testing.assert_array_equal(a, b)


# --------------------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------------------


def _ct(**over):
    asm, _ = pair()
    args = dict(lambda_d=8.0, **CT_GAINS)
    args.update(over)
    return CooperativeComputedTorque(asm, args.pop("traj", constant([0.0, 0.0])), **args)


def _ra(**over):
    asm, _ = pair()
    args = dict(lambda_d=8.0, theta_bar=100.0, **RA_GAINS)
    args.update(over)
    return CooperativeRobustAdaptive(asm, constant([0.0, 0.0]), **args)


@pytest.mark.parametrize(
    ("build", "error", "pattern"),
    [
        (lambda: _ct(k_p=0.0), ParameterError, r"k_p must be positive definite .* got \[0\.0, 0\.0\]"),
        (lambda: _ct(k_v=[1.0, -2.0]), ParameterError, r"k_v must be positive definite .* got \[1\.0, -2\.0\]"),
        (lambda: _ct(k_f=[1.0, 2.0, 3.0]), ShapeError, r"k_f must have shape \(2,\)"),
        (lambda: _ra(k=np.diag([1.0, 1.0, 1.0, -1.0])), NotSPDError, r"k must be positive definite"),
        (lambda: _ra(k_u=0.0), ParameterError, r"k_u must be positive definite"),
        (lambda: _ra(sigma0=-1.0), ParameterError, r"sigma0 must be > 0"),
        (lambda: _ra(theta0=np.zeros(3)), ShapeError, r"theta0 must have shape \(50,\)"),
        (lambda: _ct(traj=lambda t: np.zeros(2)), NotTwiceDifferentiableError, r"bare callable"),
        (lambda: _ct(lambda_d=None), ParameterError, r"touches a surface; pass lambda_d"),
        (lambda: _ct(f_cl_d=-5.0, F_int_d=np.zeros(4)), ParameterError, r"as f_cl_d or as F_int_d, not both"),
        (lambda: _ct(f_cl_d=[1.0, 2.0]), ShapeError, r"f_cl_d must have shape \(1,\)"),
    ],
)
def test_bad_input_raises_typed_errors(build, error, pattern):
    with pytest.raises(error, match=pattern):
        build()


def test_redundant_arms_are_refused():
    asm = two_arms_box(7)
    with pytest.raises(SingularJacobianError, match=r"J_c \(Part III eq 37\) must be square.*or the QP"):
        CooperativeComputedTorque(asm, constant(np.zeros(3)), orientation=ConstantOrientation(np.eye(3)), **CT_GAINS)


def test_bad_measurements_and_time():
    _, q = pair()
    law = _ct()
    with pytest.raises(ParameterError, match=r"pass lam, the measured normal force"):
        law.step(0.0, q, np.zeros(7), np.zeros(4))
    with pytest.raises(ShapeError, match=r"F_s \(stacked grasp wrenches\) must have shape \(4,\)"):
        law.step(0.0, q, np.zeros(7), np.zeros(6), 1.0)
    law.step(0.5, q, np.zeros(7), np.zeros(4), 1.0)
    with pytest.raises(ParameterError, match=r"called at t=0\.1 after t=0\.5"):
        law.step(0.1, q, np.zeros(7), np.zeros(4), 1.0)
    law.reset()
    law.step(0.1, q, np.zeros(7), np.zeros(4), 1.0)
    spatial = Assembly([Arm(spatial_arm(6), "a")])
    with pytest.raises(ParameterError, match=r"needs an object"):
        CooperativeComputedTorque(spatial, constant([0.0]), **CT_GAINS)
