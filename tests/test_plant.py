"""The plant (sim.plant) against independent references: Pinocchio's constraint dynamics, the seed's closed forms,
and physics (drift, energy, force balance, Hooke's law, the Baumgarte error equation).

Scenes are the smallest that prove each point; the 10 s runs at dt = 1 ms are real 10,000-step runs.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pinocchio as pin
import pytest

from formulations.arms import planar_two_link, spatial_arm
from formulations.assembly import Arm, Assembly, Contact, Grasp, RigidObject
from formulations.dynamics import (
    constraint_residual,
    constraint_terms,
    gravity,
    kinetic_energy,
    potential_energy,
)
from formulations.errors import ConstraintViolationError, NonFiniteError, ParameterError, ShapeError, UnknownNameError
from formulations.surfaces import Sphere, wall_x
from sim.disturbances import seed_polynomial, seed_quadratic
from sim.errors import (
    DisturbanceError,
    OffManifoldError,
    PlantStateError,
    QPHybridError,
    SimulationDivergedError,
    StepSizeWarning,
)
from sim.plant import METHODS, Plant, stable_step
from tests import closed_forms as cf
from tests.scenes import (
    planar_pair_assembly,
    planar_two_link_on_wall,
    three_arms_object,
    two_arms_box,
    two_arms_box_on_table,
    two_arms_box_q,
    wall_q,
)

RNG = np.random.default_rng(2024)
_rot = pin.utils.rotate
A_WALL = 1.2


# ---------------------------------------------------------------------------------------------- scenes and references
def box_scene(g: float = 9.81) -> Assembly:
    """:func:`sim.scenes.two_arms_box` rebuilt with a chosen gravity (the same bases, grasps and box)."""
    arms = [
        Arm(spatial_arm(7, gravity=g), "left", pin.SE3(np.eye(3), np.array([0.0, 0.55, 0.0]))),
        Arm(spatial_arm(7, gravity=g), "right", pin.SE3(_rot("z", np.pi), np.array([0.0, -0.55, 0.0]))),
    ]
    grasps = [
        Grasp("left", pin.SE3(_rot("x", -np.pi / 2), np.array([0.0, 0.15, 0.0]))),
        Grasp("right", pin.SE3(_rot("x", np.pi / 2), np.array([0.0, -0.15, 0.0]))),
    ]
    return Assembly(arms, RigidObject.box(2.0, [0.3, 0.3, 0.2]), grasps)


def planar_pair(kind: str = "point") -> tuple[Assembly, np.ndarray]:
    """Two planar two-link arms (bases at x = -1 and x = +1, the right one turned by pi) holding a planar box."""
    asm = planar_pair_assembly(kind)
    # elbow-down inverse kinematics of each tip to its grasp point (base frames), then close the chain
    q = asm.configuration(
        {"left": wall_q(0.8, 1.2), "right": wall_q(0.8, -1.2)}, object_pose=pin.SE3(np.eye(3), np.array([0, 1.2, 0]))
    )
    return asm, asm.project(q)


def box_q_three(asm: Assembly) -> np.ndarray:
    return asm.project(asm.configuration({a.name: [0.1, 0.5, 0.0, -1.3, 0.0, 0.8, 0.2] for a in asm.arms}))


def pinocchio_reference(asm, q, v, tau, prox=None):
    """``pin.constraintDynamics`` on ``asm.rigid_constraint_models()``, its lambda turned into our convention.

    Pinocchio reports the object's wrench on the tool in the tool's LOCAL frame; ours is the arm's wrench on the
    object in the world frame, so ours = -R_tool @ pin_lambda (force and torque), restricted to our rows.
    """
    model = asm.model
    data = model.createData()
    cms = asm.rigid_constraint_models()
    cds = [m.createData() for m in cms]
    pin.initConstraintDynamics(model, data, cms, cds)
    prox = prox or pin.ProximalSettings(1e-14, 0.0, 1)
    qdd = np.array(pin.constraintDynamics(model, data, q, v, asm.S.T @ tau, cms, cds, prox))
    lam_pin = np.array(data.lambda_c)
    pin.framesForwardKinematics(model, data, q)
    out, offset = [], 0
    for b in asm.constraint_blocks:
        size = 6 if b.kind == "weld" else 3
        f = lam_pin[offset : offset + size]
        offset += size
        R = data.oMf[b.frame_b].rotation
        w = np.zeros(6)
        w[:3] = -R @ f[:3]
        if size == 6:
            w[3:] = -R @ f[3:]
        out.append(w[b.selection])
    return qdd, np.concatenate(out)


def on_manifold_velocity(asm, q, scale=1.0, seed=None):
    rng = RNG if seed is None else np.random.default_rng(seed)
    return asm.project_velocity(q, rng.normal(scale=scale, size=asm.nv))


def gravity_holding(asm, q):
    """The minimum-norm ``[tau; lam]`` with ``S^T tau + J_c^T lam = G(q)`` (static equilibrium), from formulations."""
    data = asm.create_data()
    J = constraint_terms(asm, data, q, np.zeros(asm.nv)).J
    x = np.linalg.lstsq(np.hstack([asm.S.T, J.T]), gravity(asm.model, data, q), rcond=None)[0]
    return x[: asm.n_actuated], x[asm.n_actuated :]


def two_link_tau_hold(q, qd, q_star, f_push, kp=200.0, kd=30.0):
    """Gravity compensation + tip pushing ``f_push`` N along +x + joint PD, all from the seed's closed forms."""
    return cf.two_link_G(q) + cf.two_link_J(q).T @ np.array([f_push, 0.0]) + kp * (q_star - q) - kd * qd


# ---------------------------------------------------------------------------------------------- forward dynamics
@pytest.mark.parametrize("scene", ["two_arms_box", "three_arms_object"])
def test_forward_dynamics_equals_pinocchio_constraint_dynamics(scene):
    asm = two_arms_box() if scene == "two_arms_box" else three_arms_object()
    q = two_arms_box_q(asm) if scene == "two_arms_box" else box_q_three(asm)
    plant = Plant(asm, 1e-3)
    for _ in range(3):
        v = on_manifold_velocity(asm, q)
        tau = RNG.normal(scale=5.0, size=asm.n_actuated)
        qdd, lam = plant.forward_dynamics(q, v, tau)
        qdd_pin, lam_pin = pinocchio_reference(asm, q, v, tau)
        np.testing.assert_allclose(qdd, qdd_pin, rtol=0, atol=1e-9)
        np.testing.assert_allclose(lam, lam_pin, rtol=0, atol=1e-9)
    # the reported grasp wrenches of a step are these multipliers at the step's start state
    plant.reset(q, v)
    plant.step(tau)
    for b, g in zip(asm.constraint_blocks, asm.grasps, strict=True):
        np.testing.assert_allclose(plant.last_grasp_wrenches[g.arm], lam_pin[b.rows], atol=1e-9)
    np.testing.assert_allclose(plant.last_lambda, lam_pin, atol=1e-9)
    assert plant.last_force_time == 0.0


def test_forward_dynamics_planar_point_grasps_equals_pinocchio_with_proximal_settings():
    """Planar scene: Pinocchio's CONTACT_3D has an identically zero z row, so it needs a proximal mu > 0."""
    asm, q = planar_pair("point")
    assert asm.n_constraints == 4
    plant = Plant(asm, 1e-3)
    prox = pin.ProximalSettings(1e-13, 1e-6, 200)
    for _ in range(3):
        v = on_manifold_velocity(asm, q)
        tau = RNG.normal(scale=3.0, size=asm.n_actuated)
        qdd, lam = plant.forward_dynamics(q, v, tau)
        qdd_pin, lam_pin = pinocchio_reference(asm, q, v, tau, prox)
        np.testing.assert_allclose(qdd, qdd_pin, rtol=0, atol=1e-9)
        np.testing.assert_allclose(lam, lam_pin, rtol=0, atol=1e-9)
    plant.reset(q, v)
    plant.step(tau)
    w = plant.last_grasp_wrenches
    assert set(w) == {"left", "right"} and w["left"].shape == (3,)
    np.testing.assert_allclose(w["left"][:2], lam_pin[:2], atol=1e-9)
    assert w["left"][2] == 0.0  # a point grasp transmits no moment


def test_seed_two_link_on_the_wall_equals_the_closed_form_kkt():
    """The seed's planar 2-link with its tip on the wall x = a (Part II section 4), with the seed's T_u.

    Pinocchio has no 1-D surface constraint, so the independent reference is the KKT system written from the
    seed's closed forms (tests/closed_forms.py: M, C, G, J; J-dot by hand), with T_u on the left as in Part II
    eq 9a.  Our constraint row is the wall's outward unit normal -x, so J_c = -J[0] and lam is the wall's push [N].
    """
    t = 0.3
    asm = planar_two_link_on_wall(A_WALL)
    plant = Plant(asm, 1e-3, disturbance=seed_polynomial(omega_f=1.0))
    for y in (0.6, -0.2, 1.0):
        q = wall_q(A_WALL, y)
        Jw = cf.two_link_J(q)
        qd = 0.7 * np.array([Jw[0, 1], -Jw[0, 0]])  # tangent to the wall: J[0] qd = 0
        tau = RNG.normal(scale=4.0, size=2)
        s1, s12, c1, c12 = np.sin(q[0]), np.sin(q.sum()), np.cos(q[0]), np.cos(q.sum())
        J0_dot = np.array([-c1 * qd[0] - c12 * qd.sum(), -c12 * qd.sum()])  # d/dt [-l1 s1 - l2 s12, -l2 s12]
        assert abs(Jw[0] @ qd) < 1e-12 and np.allclose(Jw[0], [-s1 - s12, -s12])
        Jc, Jc_dot = -Jw[0], -J0_dot
        T_u = q + qd + q * qd + np.cos(t)
        M = cf.two_link_M(q)
        rhs = tau - cf.two_link_C_seed(q, qd) @ qd - cf.two_link_G(q) - T_u
        K = np.block([[M, -Jc[:, None]], [Jc[None, :], np.zeros((1, 1))]])
        sol = np.linalg.solve(K, np.r_[rhs, -Jc_dot @ qd])
        qdd, lam = plant.forward_dynamics(q, qd, tau, t=t)
        np.testing.assert_allclose(qdd, sol[:2], rtol=0, atol=1e-9)
        np.testing.assert_allclose(lam, sol[2:], rtol=0, atol=1e-9)


def test_redundant_constraints_give_the_minimum_norm_split_instead_of_a_crash():
    """The same wall contact listed twice makes J_c rank-deficient (two equal rows)."""
    wall = wall_x(A_WALL)
    single = Assembly([Arm(planar_two_link(), "arm")], surfaces=[Contact(wall, frame="arm/tool")])
    double = Assembly([Arm(planar_two_link(), "arm")], surfaces=[Contact(wall, frame="arm/tool")] * 2)
    q = wall_q(A_WALL, 0.6)
    Jw = cf.two_link_J(q)
    qd = np.array([Jw[0, 1], -Jw[0, 0]])
    tau = np.array([3.0, -1.0])
    qdd1, lam1 = Plant(single, 1e-3).forward_dynamics(q, qd, tau)
    plant = Plant(double, 1e-3)
    qdd2, lam2 = plant.forward_dynamics(q, qd, tau)
    np.testing.assert_allclose(qdd2, qdd1, atol=1e-9)
    np.testing.assert_allclose(lam2.sum(), lam1[0], rtol=1e-9)
    # minimum norm: an even split (to round-off amplified by 1/eps in the redundant direction)
    np.testing.assert_allclose(lam2[0], lam2[1], rtol=1e-5)
    plant.reset(q, qd)
    for _ in range(200):
        plant.step(tau)
    err = plant.constraint_error()
    assert err[0] < 1e-12 and err[1] < 1e-9
    forces = plant.last_surface_forces
    assert set(forces) == {"contact0", "contact1"}


def test_redundant_rows_keep_the_regularized_solve_in_every_stage():
    wall = wall_x(A_WALL)
    double = Assembly([Arm(planar_two_link(), "arm")], surfaces=[Contact(wall, frame="arm/tool")] * 2)
    single = Assembly([Arm(planar_two_link(), "arm")], surfaces=[Contact(wall, frame="arm/tool")])
    q = wall_q(A_WALL, 0.6)
    assert Plant(single, 1e-3, q0=q)._kkt.direct  # one row: independent
    assert not Plant(double, 1e-3, q0=q)._kkt.direct  # two equal rows: a singular Schur complement


def _box_run(direct: bool | None, steps: int = 40) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
    """A free run of the two arms with the box on the table; the stages' solver forced, and their count.

    Returns the final ``q``, ``v``, the number of direct solves and the multipliers of every step."""
    import sim.kkt as kkt_module

    asm = two_arms_box_on_table()
    q = two_arms_box_q(asm)
    plant = Plant(asm, 1e-3, q0=q, check_stability=False)
    kkt = plant._kkt
    assert kkt.direct  # independent rows: the stages take Pinocchio's solve by default
    calls = [0]
    original = kkt.solve_direct

    def counted(*args):
        calls[0] += 1
        return original(*args)

    kkt.solve_direct = counted
    if direct is False:
        kkt.direct = False
    tol = kkt_module.DIRECT_TOLERANCE
    if direct is None:  # every direct answer refused: the fall-back path in every stage
        kkt_module.DIRECT_TOLERANCE = -1.0
    try:
        tau = np.zeros(plant.n_actuated)
        lam = []
        for _ in range(steps):
            plant.step(tau)
            lam.append(plant.last_lambda.copy())
    finally:
        kkt_module.DIRECT_TOLERANCE = tol
    return plant.state.q.copy(), plant.state.v.copy(), calls[0], np.array(lam)


def test_the_first_stage_is_unchanged_by_queries_that_move_the_plants_data_between_steps():
    """The first stage restores its evaluation's M and h into data: a query in between changes nothing."""
    asm = two_arms_box_on_table()
    q0 = two_arms_box_q(asm)
    runs = []
    for query in (False, True):
        plant = Plant(asm, 1e-3, q0=q0, check_stability=False)
        assert plant._kkt.direct
        tau = np.full(plant.n_actuated, 0.5)
        for _ in range(15):
            plant.step(tau)
            if query:  # M, h and the kinematics of data at another state
                plant.forward_dynamics(q0, np.ones(plant.nv), -tau)
                plant.constraint_error(q0, np.ones(plant.nv))
        runs.append((plant.state.q.copy(), plant.state.v.copy(), plant.last_lambda.copy()))
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a, b)
    assert np.abs(runs[0][1]).max() > 1e-3


def test_the_stages_direct_solve_equals_the_regularized_one_and_its_fall_back():
    q_d, v_d, n_d, lam_d = _box_run(True)
    q_l, v_l, n_l, lam_l = _box_run(False)
    q_f, v_f, n_f, lam_f = _box_run(None)
    # all four RK4 stages, every step (the first from the evaluation kept since the step before)
    assert n_d == n_f == 4 * 40 and n_l == 0
    np.testing.assert_allclose(q_d, q_l, rtol=0, atol=1e-11)
    np.testing.assert_allclose(v_d, v_l, rtol=0, atol=1e-9)
    # the reported multipliers (the first stage's): the table and the grasps carry ~10-100 N
    assert np.abs(lam_l).max() > 1.0
    np.testing.assert_allclose(lam_d, lam_l, rtol=0, atol=1e-7 * np.abs(lam_l).max())
    np.testing.assert_array_equal(q_f, q_l)  # refused: exactly the regularized path
    np.testing.assert_array_equal(v_f, v_l)
    np.testing.assert_array_equal(lam_f, lam_l)
    assert np.abs(v_d).max() > 1e-3  # the arms moved (fell): the runs compared real dynamics


@pytest.mark.parametrize("scene", ["box_on_table", "planar_weld", "sphere"])
def test_fast_constraint_rows_equal_formulations_constraint_terms(scene):
    """The plant's unchecked rows (J_c, J_c' qd, Phi) equal formulations.dynamics, also off the manifold."""
    if scene == "box_on_table":
        asm = two_arms_box_on_table()
        q = two_arms_box_q(asm)
    elif scene == "planar_weld":
        asm, _ = planar_pair("point")
        asm = Assembly(asm.arms, asm.obj, [Grasp(g.arm, g.placement, "weld") for g in asm.grasps])
        q = asm.configuration({"left": wall_q(0.8, 1.2), "right": wall_q(0.8, -1.2)})
    else:
        asm = Assembly([Arm(planar_two_link(), "arm")], surfaces=[Contact(Sphere([0.0, 0.0, 0.0], 1.5), "arm/tool")])
        q = asm.project(np.array([0.3, 1.0]))
    plant = Plant(asm, 1e-3)
    data = asm.create_data()
    for _ in range(3):
        qq = pin.integrate(asm.model, q, 0.05 * RNG.normal(size=asm.nv))
        w = RNG.normal(size=asm.nv)
        rows = plant.constraint_terms(qq, w)
        ref = constraint_terms(asm, data, qq, w)
        np.testing.assert_allclose(rows.J, ref.J, rtol=0, atol=1e-13)
        np.testing.assert_allclose(rows.drift, ref.drift, rtol=0, atol=1e-12)
        np.testing.assert_allclose(rows.residual, constraint_residual(asm, data, qq), rtol=0, atol=1e-13)


def test_grasp_wrenches_balance_the_weight_of_a_held_box():
    """At rest under the minimum-norm holding torque the box does not move, the plant's multipliers are the
    static ones, and the arms' wrenches (world frame, about the grasp points) sum to the box's weight about its CoM."""
    asm = two_arms_box()
    q = two_arms_box_q(asm)
    tau, lam_static = gravity_holding(asm, q)
    plant = Plant(asm, 1e-3, q0=q)
    qdd, lam = plant.forward_dynamics(q, np.zeros(asm.nv), tau)
    assert np.abs(qdd).max() < 1e-9
    np.testing.assert_allclose(lam, lam_static, atol=1e-8)
    plant.step(tau)
    data = asm.create_data()
    pin.framesForwardKinematics(asm.model, data, q)
    p_c = data.oMf[asm.object_frame].translation
    force, moment = np.zeros(3), np.zeros(3)
    for b, g in zip(asm.constraint_blocks, asm.grasps, strict=True):
        w = plant.last_grasp_wrenches[g.arm]
        r = data.oMf[b.frame_a].translation - p_c
        force += w[:3]
        moment += np.cross(r, w[:3]) + w[3:]
    np.testing.assert_allclose(force, [0.0, 0.0, asm.obj.mass * 9.81], atol=1e-8)
    np.testing.assert_allclose(moment, 0.0, atol=1e-8)
    assert np.abs(plant.v).max() < 1e-9


def test_force_records_follow_every_step_and_cannot_be_edited_by_a_reader():
    """The wrenches and surface forces are built once per step: each read after a step gives that step's
    multipliers (never the previous step's), a reader's edit of the dict does not reach the next reader,
    and the shared arrays are read-only."""
    asm = two_arms_box()
    q = two_arms_box_q(asm)
    tau, _ = gravity_holding(asm, q)
    plant = Plant(asm, 1e-3, q0=q)
    assert all(np.all(w == 0.0) for w in plant.last_grasp_wrenches.values())  # before any step
    rows = {g.arm: b.rows for b, g in zip(asm.constraint_blocks, asm.grasps, strict=True)}
    for k in range(3):
        plant.step(tau * (1.0 + 0.1 * k))  # a different torque each step: different forces
        lam = plant.last_lambda
        first = plant.last_grasp_wrenches
        for arm, w in first.items():
            np.testing.assert_array_equal(w, lam[rows[arm]])
            with pytest.raises(ValueError, match="read-only"):
                w[0] = 1.0
        first.clear()
        assert set(plant.last_grasp_wrenches) == set(rows)
    plant.reset(q)
    assert all(np.all(w == 0.0) for w in plant.last_grasp_wrenches.values())  # a reset forgets the forces


# ---------------------------------------------------------------------------------------------- integration
def test_seed_two_link_in_free_space_matches_rk4_of_the_closed_form_model():
    """Part I section 5: RK4 with the seed's step 0.005 s, the quadratic T_u (omega_f = 100), and a torque (gravity
    compensation + PD + a sine, computed from the reference's state) held constant over each step."""
    asm = Assembly([Arm(planar_two_link(), "arm")])
    dt, steps = 0.005, 400  # 2 s
    T_u = seed_quadratic(omega_f=100.0)
    plant = Plant(asm, dt, disturbance=T_u, q0=[0.1, -0.2], v0=[0.5, 0.0])

    def f(t, x, tau):
        q, qd = x[:2], x[2:]
        Tu = q + qd + q * qd + q**2 + qd**2 + np.cos(100.0 * t)
        qdd = np.linalg.solve(cf.two_link_M(q), tau - cf.two_link_C_seed(q, qd) @ qd - cf.two_link_G(q) - Tu)
        return np.r_[qd, qdd]

    x = np.array([0.1, -0.2, 0.5, 0.0])
    for k in range(steps):
        t = k * dt
        tau = cf.two_link_G(x[:2]) - 100.0 * x[:2] - 20.0 * x[2:] + np.array([5.0 * np.sin(2.0 * t), 2.0])
        k1 = f(t, x, tau)
        k2 = f(t + dt / 2, x + dt / 2 * k1, tau)
        k3 = f(t + dt / 2, x + dt / 2 * k2, tau)
        k4 = f(t + dt, x + dt * k3, tau)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        plant.step(tau)
        np.testing.assert_allclose(np.r_[plant.q, plant.v], x, rtol=0, atol=1e-9)
    assert plant.t == pytest.approx(2.0, abs=1e-12)
    assert 0.01 < np.abs(x).max() < 10.0  # a bounded, non-trivial motion


def test_rk4_on_the_free_flyer_manifold_is_fourth_order():
    """The chart correction (dDifference) keeps RK4 fourth order for the free-flying box: halving dt divides the
    error by about 16 (naive RK4 on a Lie group would give 4)."""
    asm = two_arms_box()
    q0 = two_arms_box_q(asm)
    v0 = asm.project_velocity(q0, np.random.default_rng(0).normal(scale=0.2, size=asm.nv))

    def run(dt, T=0.064):
        plant = Plant(asm, dt, q0=q0, v0=v0, check_stability=False)
        plant.run(np.zeros(asm.n_actuated), round(T / dt))
        return plant.state

    ref = run(5e-4)
    errs = [np.abs(pin.difference(asm.model, ref.q, run(dt).q)).max() for dt in (8e-3, 4e-3)]
    assert errs[0] / errs[1] > 12.0, errs


def test_constraint_drift_stays_below_1e9_over_10_s():
    """Two 7-DoF arms and a box under gravity, holding torque plus a sinusoidal excitation, 10,000 steps of 1 ms.
    The residual and J_c v are measured at every step with formulations.dynamics (not the plant's own rows)."""
    asm = two_arms_box()
    q = two_arms_box_q(asm)
    tau_hold, _ = gravity_holding(asm, q)
    plant = Plant(asm, 1e-3, q0=q, v0=on_manifold_velocity(asm, q, 0.1, seed=5))
    data = asm.create_data()
    phase = RNG.uniform(0, 2 * np.pi, asm.n_actuated)
    worst_pos = worst_vel = 0.0
    for k in range(10_000):
        plant.step(tau_hold + 2.0 * np.sin(2 * np.pi * 0.5 * k * 1e-3 + phase))
        s = plant.state
        worst_pos = max(worst_pos, np.abs(constraint_residual(asm, data, s.q)).max())
        worst_vel = max(worst_vel, np.abs(constraint_terms(asm, data, s.q, s.v).J @ s.v).max())
    assert plant.t == pytest.approx(10.0)
    assert worst_pos < 1e-9 and worst_vel < 1e-9, (worst_pos, worst_vel)


def _energy_run(asm, q, v, steps=10_000, dt=1e-3):
    plant = Plant(asm, dt, q0=q, v0=v)
    data = asm.create_data()
    tau = np.zeros(asm.n_actuated)
    E0 = kinetic_energy(asm.model, data, q, v) + potential_energy(asm.model, data, q)
    dev, ke_max = 0.0, 0.0
    for _ in range(steps):
        plant.step(tau)
        s = plant.state
        ke = kinetic_energy(asm.model, data, s.q, s.v)
        dev = max(dev, abs(ke + potential_energy(asm.model, data, s.q) - E0))
        ke_max = max(ke_max, ke)
    return dev, ke_max, E0


def test_passive_closed_chain_without_gravity_conserves_kinetic_energy():
    """tau = 0, gravity 0, no damping, a non-zero consistent velocity: 10 s at 1 ms, KE constant to 1e-6 relative."""
    asm = box_scene(g=0.0)
    q = two_arms_box_q(asm)
    v = on_manifold_velocity(asm, q, 0.4, seed=3)
    dev, _, E0 = _energy_run(asm, q, v)
    assert potential_energy(asm.model, asm.create_data(), q) == 0.0
    assert E0 > 0.1
    assert dev / E0 < 1e-6, dev / E0


def test_passive_closed_chain_with_gravity_conserves_kinetic_plus_potential_energy():
    """With gravity: K + P constant to 1e-6 relative to the largest kinetic energy of the run (the energy actually
    exchanged; the zero of P is arbitrary).  Two closed chains: two arms and a box, started low (after a damped
    settling run) with a random consistent velocity, and the seed's 2-link sliding on the rigid wall."""
    asm = two_arms_box()
    settle = Plant(asm, 1e-3, q0=two_arms_box_q(asm), damping=np.tile([20.0, 20, 10, 10, 2, 1, 0.1], 2))
    settle.run(np.zeros(asm.n_actuated), 3000)
    q = settle.q
    dev, ke_max, _ = _energy_run(asm, q, on_manifold_velocity(asm, q, 0.3, seed=3))
    assert ke_max > 0.1 and dev / ke_max < 1e-6, dev / ke_max

    wall = planar_two_link_on_wall(A_WALL)
    q = wall_q(A_WALL, 0.6)
    J0 = cf.two_link_J(q)[0]
    dev, ke_max, _ = _energy_run(wall, q, np.array([J0[1], -J0[0]]))
    assert ke_max > 1.0 and dev / ke_max < 1e-6, dev / ke_max


def test_baumgarte_terms_give_the_critically_damped_error_dynamics():
    """Without projection a constraint error obeys e'' + 2 kd e' + kp^2 e = 0 exactly for a plane (Phi is linear
    in the tip position); with kp = kd = k: e(t) = (e0 + (e0' + k e0) t) exp(-k t)."""
    k = 20.0
    asm = planar_two_link_on_wall(A_WALL)
    plant = Plant(asm, 1e-3, projection=False, baumgarte=(k, k))
    q = wall_q(A_WALL + 1e-3, 0.6)  # 1 mm into the wall: Phi = a - x = -1e-3
    Jc = -cf.two_link_J(q)[0]
    e0, e0_dot = -1e-3, 5e-3
    v = np.array([Jc[1], -Jc[0]]) + e0_dot * Jc / (Jc @ Jc)
    plant.reset(q, v, tol=1e-2)
    for n in range(1, 501):
        plant.step(np.zeros(2))
        t = n * 1e-3
        e = A_WALL - cf.two_link_tip(plant.q)[0]
        assert e == pytest.approx((e0 + (e0_dot + k * e0) * t) * math.exp(-k * t), abs=1e-9)  # RK4: 1.3e-10


def test_semi_implicit_euler_is_first_order_and_keeps_the_constraints():
    asm = Assembly([Arm(planar_two_link(), "arm")])
    ref = Plant(asm, 1e-4, q0=[0.1, -0.2], v0=[0.5, 0.0])
    ref.run([1.0, 0.5], 5000)
    errs = []
    for dt in (2e-3, 1e-3):
        sie = Plant(asm, dt, method="semi_implicit_euler", q0=[0.1, -0.2], v0=[0.5, 0.0])
        sie.run([1.0, 0.5], round(0.5 / dt))
        errs.append(np.abs(sie.q - ref.q).max())
    assert 1.6 < errs[0] / errs[1] < 2.5, errs
    box = two_arms_box()
    q = two_arms_box_q(box)
    plant = Plant(box, 1e-3, method="semi_implicit_euler", q0=q, v0=on_manifold_velocity(box, q, 0.1))
    plant.run(gravity_holding(box, q)[0], 300)
    pos, vel = plant.constraint_error()
    assert pos < 1e-12 and vel < 1e-9


# ---------------------------------------------------------------------------------------------- elastic contact
def test_elastic_wall_static_equilibrium_and_release_with_a_loss_event():
    """Seed Part II eq 18: at rest against the wall f = k_e * penetration, and f balances the push of the torque;
    pulled away, the contact is lost (event) and the force is zero.  The holding torque (gravity compensation +
    push + PD) comes from the seed's closed forms, not from the plant."""
    k_e, k_d, f_push = 2.0e4, 50.0, 20.0
    asm = planar_two_link_on_wall(A_WALL, stiffness=k_e, damping=k_d)
    q_star = wall_q(A_WALL + f_push / k_e, 0.6)
    plant = Plant(asm, 1e-3, q0=wall_q(A_WALL - 1e-3, 0.6))
    assert plant.penetrations["contact0"] == pytest.approx(-1e-3, abs=1e-12)
    for _ in range(3000):
        s = plant.state
        plant.step(two_link_tau_hold(s.q, s.v, q_star, f_push))
    assert np.abs(plant.v).max() < 1e-6
    assert [e.kind for e in plant.events] == ["contact"]
    penetration = cf.two_link_tip(plant.q)[0] - A_WALL
    assert plant.penetrations["contact0"] == pytest.approx(penetration, abs=1e-12)
    f = plant.last_surface_forces["contact0"]
    assert f == pytest.approx(k_e * penetration, rel=1e-5)
    assert f == pytest.approx(f_push, rel=1e-5)

    q_away = wall_q(A_WALL - 0.1, 0.6)
    t_release = plant.t
    for _ in range(1000):
        s = plant.state
        plant.step(two_link_tau_hold(s.q, s.v, q_away, 0.0))
    losses = [e for e in plant.events if e.kind == "loss"]
    assert len(losses) == 1 and losses[0].contact == "contact0"
    assert t_release < losses[0].time < plant.t
    assert plant.last_surface_forces["contact0"] == 0.0
    assert cf.two_link_tip(plant.q)[0] < A_WALL - 0.05


# ---------------------------------------------------------------------------------------------- stability
def test_step_size_warning_for_a_stiff_wall_has_numbers_and_not_at_a_safe_step():
    asm = planar_two_link_on_wall(A_WALL, stiffness=1.0e7)
    q = wall_q(A_WALL, 0.6)
    with pytest.warns(StepSizeWarning) as record:
        Plant(asm, 5e-3, q0=q)
    msg = str(record[0].message)
    assert "dt=0.005 s" in msg and "elastic contact0" in msg and "period" in msg and "rk4" in msg
    mode = Plant(asm, 5e-3, check_stability=False, q0=q).check_step_size(warn=False)
    assert mode is not None
    assert f"{mode.period:.4g} s" in msg and f"needs dt < {0.5 * mode.dt_max:.4g} s" in msg
    # the elastic mode: omega^2 = k_e n^T J M^-1 J^T n, from the closed forms (no rigid constraint here)
    J = cf.two_link_J(q)
    G = (J.T @ np.array([1.0, 0.0])) @ np.linalg.solve(cf.two_link_M(q), J.T @ np.array([1.0, 0.0]))
    assert mode.omega == pytest.approx(math.sqrt(1.0e7 * G), rel=1e-9)
    assert mode.dt_max == pytest.approx(2.0 * math.sqrt(2.0) / mode.omega, rel=1e-6)  # RK4 on the imaginary axis
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Plant(asm, 1e-5, q0=q)
    # a controller's gains can be checked too
    plant = Plant(planar_two_link_on_wall(A_WALL), 1e-3, q0=q)
    with pytest.warns(StepSizeWarning, match="controller"):
        plant.check_step_size(stiffness=np.diag([1e7, 1e7]))


def test_stable_step_limits_of_the_two_methods():
    assert stable_step("rk4", 1.0, 0.0) == pytest.approx(2.0 * math.sqrt(2.0), rel=1e-6)
    assert stable_step("rk4", 0.0, 1.0) == pytest.approx(2.785293563405, rel=1e-6)
    assert stable_step("semi_implicit_euler", 1.0, 0.0) == pytest.approx(2.0, rel=1e-6)
    assert stable_step("semi_implicit_euler", 0.0, 1.0) == pytest.approx(2.0, rel=1e-6)
    assert math.isinf(stable_step("rk4", 0.0, 0.0))


def test_divergence_raises_a_typed_error_naming_time_and_quantity():
    asm = planar_two_link_on_wall(A_WALL, stiffness=1.0e8)
    plant = Plant(asm, 1e-2, check_stability=False, q0=wall_q(A_WALL + 1e-3, 0.6))
    with pytest.raises(SimulationDivergedError) as info:
        for _ in range(10_000):
            plant.step(np.zeros(2))
    err = info.value
    assert isinstance(err, FloatingPointError) and isinstance(err, QPHybridError)
    assert err.quantity in {"q", "v", "qdd", "lam", "contact force"}
    assert math.isfinite(err.time) and err.time > 0.0
    assert f"t={err.time:.6g} s" in str(err) and err.quantity in str(err)
    assert np.all(np.isfinite(plant.q))  # the state is the last good one


# ---------------------------------------------------------------------------------------------- state and bad input
def test_state_reset_and_immutability():
    asm = two_arms_box()
    q = two_arms_box_q(asm)
    q_in = q.copy()
    model_gravity = asm.model.gravity.linear.copy()
    plant = Plant(asm, 1e-3)
    with pytest.raises(PlantStateError, match=r"reset\(q, v\) first"):
        plant.step(np.zeros(asm.n_actuated))
    state = plant.reset(q, t=1.5)
    assert state.t == 1.5 and np.all(state.v == 0.0)
    plant.step(np.zeros(asm.n_actuated))
    assert plant.t == pytest.approx(1.501)
    with pytest.raises(ValueError):
        plant.state.q[0] = 1.0
    np.testing.assert_array_equal(q, q_in)
    np.testing.assert_array_equal(asm.model.gravity.linear, model_gravity)
    assert set(METHODS) == {"rk4", "semi_implicit_euler"}


def test_reset_off_the_manifold_says_how_far_and_offers_the_projection():
    asm = two_arms_box()
    q = two_arms_box_q(asm)
    q_bad = pin.integrate(asm.model, q, 1e-3 * np.r_[np.ones(7), np.zeros(asm.nv - 7)])
    plant = Plant(asm, 1e-3)
    with pytest.raises(OffManifoldError) as info:
        plant.reset(q_bad)
    msg = str(info.value)
    assert "|Phi(q)|_inf = " in msg and "assembly.project(q)" in msg and "project=True" in msg
    assert isinstance(info.value, ConstraintViolationError)
    assert info.value.position_error == pytest.approx(np.abs(constraint_residual(asm, asm.create_data(), q_bad)).max())
    v_bad = RNG.normal(size=asm.nv)
    with pytest.raises(OffManifoldError, match=r"\|J_c v\|_inf = "):
        plant.reset(q, v_bad)
    state = plant.reset(q_bad, v_bad, project=True)
    assert max(plant.constraint_error()) < 1e-12
    assert state.q is plant.q
    q_unnormalized = q.copy()
    q_unnormalized[asm.object_q.start + 3 : asm.object_q.stop] *= 1.1  # the quaternion
    with pytest.raises(OffManifoldError, match="not normalized"):
        plant.reset(q_unnormalized)


def test_bad_tau_dt_method_and_options_raise_typed_errors():
    asm = planar_two_link_on_wall(A_WALL)
    q = wall_q(A_WALL, 0.6)
    plant = Plant(asm, 1e-3, q0=q)
    with pytest.raises(ShapeError, match=r"tau must have shape \(2,\).*got shape \(3,\)"):
        plant.step(np.zeros(3))
    with pytest.raises(ShapeError, match=r"got shape \(\)"):
        plant.step(1.0)
    with pytest.raises(NonFiniteError, match=r"tau contains NaN or inf at indices \[1\]"):
        plant.step([0.0, np.nan])
    with pytest.raises(NonFiniteError, match=r"indices \[0\]"):
        plant.forward_dynamics(q, np.zeros(2), [np.inf, 0.0])
    assert plant.t == 0.0  # nothing was stepped
    for dt in (0.0, -1e-3):
        with pytest.raises(ParameterError, match=r"dt must be > 0, got"):
            Plant(asm, dt)
    with pytest.raises(NonFiniteError, match="dt must be finite"):
        Plant(asm, float("nan"))
    with pytest.raises(UnknownNameError) as info:
        Plant(asm, 1e-3, method="euler")  # type: ignore[arg-type]
    assert "'rk4'" in str(info.value) and "'semi_implicit_euler'" in str(info.value) and "'euler'" in str(info.value)
    with pytest.raises(ParameterError, match="damping must be >= 0"):
        Plant(asm, 1e-3, damping=[-1.0, 0.0])
    with pytest.raises(ShapeError, match=r"damping.*shape \(2,\)"):
        Plant(asm, 1e-3, damping=[1.0, 0.0, 0.0])
    with pytest.raises(ShapeError, match="baumgarte must be a pair"):
        Plant(asm, 1e-3, baumgarte=(1.0,))  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="baumgarte kd must be >= 0"):
        Plant(asm, 1e-3, baumgarte=(1.0, -1.0))
    with pytest.raises(ShapeError, match=r"q must have shape \(2,\)"):
        plant.reset(np.zeros(3))
    with pytest.raises(NonFiniteError, match="q contains NaN or inf"):
        plant.reset([np.nan, 0.0])


def test_disturbance_output_size_is_checked_at_construction():
    asm = planar_two_link_on_wall(A_WALL)
    with pytest.raises(DisturbanceError, match=r"must return shape \(2,\).*n_actuated=2.*got shape \(3,\)"):
        Plant(asm, 1e-3, disturbance=lambda t, q, qd: np.zeros(3))
    with pytest.raises(DisturbanceError, match="ZeroDivisionError"):
        Plant(asm, 1e-3, disturbance=lambda t, q, qd: 1 / 0)
    with pytest.raises(NonFiniteError, match=r"indices \[1\]"):
        Plant(asm, 1e-3, disturbance=lambda t, q, qd: np.array([0.0, np.inf]))
    assert isinstance(DisturbanceError("x"), ShapeError)
