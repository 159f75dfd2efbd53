"""HybridController: every law of the seed realized through the per-step QP (``docs/qp.md``).

Analytic equalities: with no limit active the QP's torque equals the law's closed form (a twin
law fed the same inputs) to 1e-8, for every law of Parts I-III; for several arms the grasp
wrenches equal ``distribute(F_o, Q_s, metric) + S f_cl*`` (``formulations.grasp``) with ``F_o``
from ``formulations.grasp.object_wrench`` of the realized object acceleration.  Closed loops run on
:class:`sim.plant.Plant` at 1 kHz with the torque held (one controller call per plant step), the
forces measured one step late (``plant.last_*``), as in ``tests/test_laws_part{1,2,3}.py``.

Scenes are the law tests' builders (deterministic functions); random states use this module's RNG.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from formulations.arms import neutral_configuration, planar_two_link, spatial_arm
from formulations.assembly import Arm, Assembly, Contact
from formulations.cooperative import CooperativeConstraintSpace
from formulations.dynamics import constraint_terms
from formulations.errors import NonFiniteError, ParameterError, ShapeError, UnknownNameError
from formulations.grasp import distribute, grasp_matrix, object_wrench, virtual_inertia
from formulations.surfaces import Plane
from qphybrid import (
    CooperativeAccelerationLaw,
    Forces,
    HybridController,
    LoadSharing,
    Measurement,
    Posture,
    SolverNotFound,
    SurfaceAccelerationLaw,
)
from qphybrid.laws import (
    AdaptiveBoundLaw,
    AdaptiveHybridImpedance,
    ConstantOrientation,
    ContinuousVSLaw,
    CooperativeComputedTorque,
    CooperativeRobustAdaptive,
    Cosine,
    GraspGeometry,
    HybridComputedTorque,
    InternalForceError,
    NominalLaw,
    PDLaw,
    PolynomialLaw,
    PolynomialTrajectory,
    RobustAdaptiveHybrid,
    SaturationLaw,
)
from qphybrid.load_sharing import internal_projector
from sim.plant import Plant
from sim.scenes import planar_two_link_on_wall, two_arms_box_on_table, two_arms_box_q, wall_q
from tests.test_laws_part2 import spatial_on_table, wall
from tests.test_laws_part3 import box_on_table, pair, seed_kinematics

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
DT = 1e-3
A = 1.2  # the wall x = a
RNG = np.random.default_rng(2024)
TOL = 1e-8  # the analytic equality

# Part I: the seed's two-link (section 5), nominal Theta_0 = [1, 1, 1.5, 1.25]
THETA = (1.0, 1.0, 1.0, 1.0)
THETA0 = (1.0, 1.0, 1.5, 1.25)
SEED1 = dict(k_u=200.0, mu=2.0)
# Parts II and III: the gains of the law tests
CT2 = dict(k_p=100.0, k_v=25.0, k_f=10.0)
RA2 = dict(k=40.0, k_a=8.0, k_f=1.5, Gamma=0.1, sigma0=1.0)
IMP2 = dict(k=40.0, k_a=5.0, k_b=0.01, k_f=5.0, Gamma=0.1, sigma0=1.0)
CT3 = dict(k_p=100.0, k_v=25.0, k_f=10.0)
RA3 = dict(k=30.0, k_u=8.0, k_f=10.0, Gamma=0.1, sigma0=1.0)


def constant(value):
    """A held desired value (degree-0 polynomial)."""
    return PolynomialTrajectory(np.atleast_1d(np.asarray(value, dtype=float))[None, :])


def free_arm(theta):
    return Assembly([Arm(planar_two_link(*theta), "arm")])


def seed_disturbance(t, q, qd):
    """Seed Part I line 804, omega_f = 1: T_u = q + qd + q qd + cos(t)."""
    return q + qd + q * qd + np.cos(t)


def wall_state(elastic=False):
    """A random state with the tip on the wall (rigid: tangent velocity) or near it (elastic)."""
    y = RNG.uniform(0.3, 0.9)
    if elastic:
        return wall_q(A + RNG.uniform(-2e-3, 2e-3), y), RNG.normal(size=2)
    q = wall_q(A, y)
    J = constraint_terms(planar_two_link_on_wall(A), planar_two_link_on_wall(A).create_data(), q, np.zeros(2)).J
    v = RNG.normal(size=2)
    return q, v - J[0] * (J[0] @ v) / (J[0] @ J[0])


def pair_state(asm):
    guess = {a.name: [0.6 + RNG.uniform(-0.1, 0.1), -1.2 + RNG.uniform(-0.1, 0.1)] for a in asm.arms}
    pose = pin.SE3(pin.utils.rotate("z", RNG.uniform(-0.1, 0.1)), np.array([RNG.uniform(-0.05, 0.05), 0.0, 0.0]))
    q = asm.project(asm.configuration(guess, object_pose=pose))
    return q, asm.project_velocity(q, RNG.normal(scale=0.5, size=asm.nv))


def box_tangent_start(asm, q):
    """x_t of the box's table contact point and the box orientation at q."""
    cs = CooperativeConstraintSpace(asm)
    data = asm.create_data()
    cs.terms(data, q, np.zeros(asm.nv))
    x_t0 = np.asarray(cs.surface.tangent_coordinates(data.oMf[cs.contact_frame].translation))
    return x_t0, data.oMf[asm.object_frame].rotation.copy()


def box_tangent_start_free(asm, q):
    """x_t and the orientation for a redundant assembly (no CooperativeConstraintSpace)."""
    data = asm.create_data()
    pin.framesForwardKinematics(asm.model, data, q)
    x_t0 = asm.contacts[0].surface.tangent_coordinates(data.oMf[asm.model.getFrameId("contact0")].translation)
    return np.asarray(x_t0), data.oMf[asm.object_frame].rotation.copy()


def twins(make):
    """Two identical laws: one for the controller, one for the closed-form reference."""
    return make(), make()


# --------------------------------------------------------------------------------------------------
# Part I: torque target, exact when no limit binds
# --------------------------------------------------------------------------------------------------

TRAJ1 = Cosine([0.1, 0.1], 10.0)
PART1 = {
    "nominal": lambda m: NominalLaw(m, TRAJ1, k_d=200.0, mu=2.0),
    "law1": lambda m: PolynomialLaw(m, TRAJ1, k_c=150.0, **SEED1),
    "law2": lambda m: SaturationLaw(m, TRAJ1, k_c=150.0, xi=0.1, **SEED1),
    "law3": lambda m: ContinuousVSLaw(m, TRAJ1, a=[5.0] * 3, b=[5.0] * 3, alpha=0.7, **SEED1),
    "law4": lambda m: AdaptiveBoundLaw(
        m, TRAJ1, Gamma_r=[15.0, 5.0, 5.0], Gamma_u=[15.0, 5.0, 5.0], omega_r=0.1, omega_u=0.1, alpha=0.1, **SEED1
    ),
    "pd": lambda m: PDLaw(m, TRAJ1, k_p=400.0, k_v=200.0),
}


@pytest.mark.parametrize("name", list(PART1))
def test_part1_torque_equals_the_closed_form(name):
    """Eqs 2, 5-6, 19-20, 33, 42a-43 and the PD baseline: tau_QP = the law's T at random states, in sequence."""
    nominal = free_arm(THETA0)
    law, ref = twins(lambda: PART1[name](nominal.model))
    ctrl = HybridController(nominal, law)
    assert ctrl.mode == "torque" and "joint torques" in ctrl.reason
    worst = 0.0
    for k in range(6):
        t = 0.37 + k * DT
        q, v = TRAJ1(t).q + RNG.normal(scale=0.1, size=2), RNG.normal(scale=0.3, size=2)  # well inside 1000 N m
        rec = ctrl.step(t, Measurement(t, q, v))
        tau = ref.torque(t, q, v)
        np.testing.assert_allclose(rec.tau, tau, rtol=0, atol=TOL)
        worst = max(worst, float(np.abs(rec.tau - tau).max()))
        assert rec.mode == "torque" and rec.active_limits == ()
    np.testing.assert_allclose(rec.tau_target, tau, atol=0)
    if name == "law4":  # the record carries the adaptive estimates
        np.testing.assert_allclose(rec.estimate, np.r_[ref.state.a_hat, ref.state.b_hat], atol=1e-15)
    assert worst < TOL


def test_part1_closed_loop_through_the_controller():
    """Law 2 on the seed's setup through the QP: bounded as in the law tests, and tau = T at every sample."""
    nominal, true = free_arm(THETA0), free_arm(THETA)
    law = SaturationLaw(nominal.model, TRAJ1, k_c=150.0, xi=0.5, **SEED1)
    pd = PDLaw(nominal.model, TRAJ1, k_p=400.0, k_v=200.0)
    rms = {}
    for key, lw in (("law2", law), ("pd", pd)):
        ctrl = HybridController(nominal, lw)
        plant = Plant(true, DT, disturbance=seed_disturbance)
        plant.reset(np.zeros(2))
        for _ in range(2000):
            s = plant.state
            plant.step(ctrl.torques(s.t, s))
        H = ctrl.history.arrays()
        assert H["tau"].shape == (2000, 2) and H["error"].shape == (2000, 2)
        np.testing.assert_allclose(H["tau"], H["tau_target"], rtol=0, atol=TOL)
        late = H["t"] >= 1.0
        rms[key] = float(np.sqrt(np.mean(np.sum(H["error"][late] ** 2, axis=1))))
        if key == "law2":
            assert np.max(np.abs(H["error"])) <= 0.1 + 1e-3  # |e(0)| = 0.1 per joint, never exceeded
            assert np.max(np.abs(H["error"][late])) < 0.05
            assert np.all(np.isfinite(H["sliding"])) and np.max(np.abs(H["tau"])) < 120.0
    assert rms["law2"] < 0.5 * rms["pd"], rms


def test_part1_torque_limits_bind_and_the_loop_stays_bounded():
    """|tau| <= 20 N m on the two-link hanging down (feasible: gravity there is small).

    The seed's own q_d (horizontal) needs about 30 N m for gravity alone, so 20 N m makes it
    infeasible; around the hanging posture the task is feasible and only the transient from a
    0.3 rad initial error saturates.  Law 1 (eq 5) through the QP: the torque is the clipped
    law (the least-squares point of the box), the record names the joints at a limit, and the
    tracking recovers.
    """
    nominal, true = free_arm(THETA0), free_arm(THETA)
    traj = Cosine([0.1, 0.1], 3.0, offset=[-math.pi / 2, 0.0])
    runs = {}
    for limit in (None, 20.0):
        law = PolynomialLaw(nominal.model, traj, k_c=150.0, **SEED1)
        ctrl = HybridController(nominal, law, torque_limits=limit)
        plant = Plant(true, DT, disturbance=seed_disturbance)
        plant.reset(np.array([-math.pi / 2 + 0.4, 0.4]))
        for _ in range(2000):
            s = plant.state
            plant.step(ctrl.torques(s.t, s))
        runs[limit] = ctrl.history
    free, limited = runs[None].arrays(), runs[20.0].arrays()
    assert np.abs(free["tau"]).max() > 100.0  # the unlimited transient needs far more than 20 N m
    assert np.abs(limited["tau"]).max() <= 20.0 + 1e-9
    bound = limited["limit_bound"].any(axis=1)
    assert 20 < bound.sum() < 400 and limited["t"][bound].max() < 0.5  # the transient only
    np.testing.assert_allclose(limited["tau"], np.clip(limited["tau_target"], -20.0, 20.0), atol=1e-9)
    first = runs[20.0][int(np.argmax(bound))]
    assert first.active_limits and all(name.startswith("arm/joint") for name in first.active_limits)
    assert all(first.limit_active[i] == np.sign(first.tau_target[i]) for i in np.flatnonzero(first.limit_active))
    e = np.linalg.norm(limited["error"], axis=1)
    assert e.max() < 0.6 and e[limited["t"] >= 1.0].max() < 0.1  # bounded, then tracking
    assert abs(e[-1] - np.linalg.norm(free["error"][-1])) < 2e-3  # back to the unlimited behaviour


# --------------------------------------------------------------------------------------------------
# Part II
# --------------------------------------------------------------------------------------------------


def part2_law(name):
    traj = Cosine([0.1], 2.0, offset=0.55)
    if name == "computed torque":
        return wall(), lambda: HybridComputedTorque(wall(), traj, lambda_d=lambda t: 10.0 + t, e_Lambda0=0.3, **CT2)
    if name == "robust adaptive":
        nominal = wall(THETA0)
        return nominal, lambda: RobustAdaptiveHybrid(nominal, traj, lambda_d=10.0, theta_bar=50.0, **RA2)
    nominal = wall(THETA0, stiffness=1e4)
    return nominal, lambda: AdaptiveHybridImpedance(nominal, traj, f_d=10.0, theta_bar=50.0, ebar_f0=0.2, **IMP2)


@pytest.mark.parametrize("name", ["computed torque", "robust adaptive", "impedance"])
def test_part2_torque_equals_the_closed_form(name):
    """Eqs 31 (accelerations and forces), 41 and 57 (torque targets): tau_QP = J_w^T F, in sequence."""
    nominal, make = part2_law(name)
    law, ref = twins(make)
    ctrl = HybridController(nominal, law)
    assert ctrl.mode == ("acceleration" if name == "computed torque" else "torque")
    for k in range(5):
        t = 0.2 + k * DT
        q, v = wall_state(elastic=name == "impedance")
        f = RNG.uniform(2.0, 20.0)
        rec = ctrl.step(t, Measurement(t, q, v, surface_forces={"contact0": f}))
        np.testing.assert_allclose(rec.tau, ref.torque(t, q, v, f), rtol=0, atol=TOL)
        assert rec.active_limits == ()
        if name == "computed torque":  # what the QP realized: the hard targets of eqs 35-36
            assert rec.mode == "hard"
            sig = ref.signals()
            np.testing.assert_allclose(rec.surface_forces, [sig.force_d - 10.0 * sig.e_force_integral], atol=1e-9)
            np.testing.assert_allclose(rec.lam_star, rec.surface_forces, atol=1e-9)
        else:
            assert rec.mode == "torque" and rec.estimate is not None


def test_part2_computed_torque_closed_loop_theorem1():
    """Theorem 1 through the QP (eqs 35-36): e_t and the force error vanish, tau = J_w^T F at every sample."""
    asm = planar_two_link_on_wall(A)
    law = HybridComputedTorque(asm, constant(0.5), lambda_d=10.0, e_Lambda0=0.05, **CT2)
    ctrl = HybridController(asm, law)
    plant = Plant(asm, DT)
    plant.reset(wall_q(A, 0.55))
    for _ in range(3000):
        s = plant.state
        plant.step(ctrl.torques(s.t, s, forces=plant))
    H = ctrl.history.arrays()
    assert abs(H["error"][-1, 0]) < 1e-6 and abs(H["force_error"][-1, 0]) < 1e-6
    np.testing.assert_allclose(H["tau"], H["tau_target"], rtol=0, atol=TOL)
    assert set(H["mode"]) == {"hard"}
    np.testing.assert_allclose(H["signals.force"][-10:], 10.0, atol=1e-6)  # the plant's measured normal force


def test_part2_limits_bind_the_soft_fallback_keeps_the_loop():
    """|tau| <= 15 N m (the hold needs 12.3): the hard targets are infeasible in the transient, the QP
    solves them as least squares (mode "soft"), stays inside the box, reports the limits; then exact."""
    asm = planar_two_link_on_wall(A)
    law = HybridComputedTorque(asm, constant(0.5), lambda_d=5.0, **CT2)
    ctrl = HybridController(asm, law, torque_limits=15.0)
    plant = Plant(asm, DT)
    plant.reset(wall_q(A, 0.8))  # 0.3 m off: the unlimited transient needs 31 N m
    for _ in range(2500):
        s = plant.state
        plant.step(ctrl.torques(s.t, s, forces=plant))
    H = ctrl.history.arrays()
    soft = H["mode"] == "soft"
    assert 10 < soft.sum() < 200 and H["t"][soft].max() < 0.5
    assert np.abs(H["tau"]).max() <= 15.0 + 1e-9
    np.testing.assert_array_equal(soft, H["limit_bound"].any(axis=1))  # soft exactly when a limit binds
    assert all(ctrl.history[i].active_limits for i in np.flatnonzero(soft))
    assert np.abs(H["error"]).max() <= 0.3 + 1e-9  # never further than the start
    assert abs(H["error"][-1, 0]) < 1e-5 and abs(H["force_error"][-1, 0]) < 1e-6
    np.testing.assert_allclose(H["tau"][~soft][-100:], H["tau_target"][~soft][-100:], atol=TOL)


def test_part2_acceleration_law_equals_computed_torque_on_a_six_dof_arm():
    """spatial_arm(6) on a table (orientation rows): the acceleration-level law gives eq 31's torque."""
    asm, q, R0 = spatial_on_table()
    J = constraint_terms(asm, asm.create_data(), q, np.zeros(6)).J
    data = asm.create_data()
    pin.framesForwardKinematics(asm.model, data, q)
    x_t0 = asm.contacts[0].surface.tangent_coordinates(data.oMf[asm.model.getFrameId("contact0")].translation)
    traj = Cosine([0.02, 0.03], 3.0, offset=x_t0 + np.array([0.01, -0.01]))
    orient = ConstantOrientation(pin.exp3(np.array([0.05, -0.02, 0.03])) @ R0)
    kw = dict(lambda_d=15.0, orientation=orient, e_Lambda0=0.1, **CT2)
    closed = HybridController(asm, HybridComputedTorque(asm, traj, **kw))
    accel = HybridController(asm, SurfaceAccelerationLaw(asm, traj, **kw))
    ref = HybridComputedTorque(asm, traj, **kw)
    for k in range(3):
        v = RNG.normal(size=6)
        v -= J.T @ np.linalg.solve(J @ J.T, J @ v)
        t, f = 0.4 + k * DT, RNG.uniform(5.0, 20.0)
        m = Measurement(t, q, v, surface_forces={"contact0": f})
        a, b = closed.step(t, m), accel.step(t, m)
        tau = ref.torque(t, q, v, f)
        np.testing.assert_allclose(a.tau, tau, rtol=0, atol=TOL)
        np.testing.assert_allclose(b.tau, tau, rtol=0, atol=TOL)
        np.testing.assert_allclose(b.xdd_t_star, a.xdd_t_star, atol=1e-12)
    assert not accel.redundant and accel.posture is None


def test_part2_acceleration_law_on_a_redundant_arm_realizes_its_targets():
    """spatial_arm(7) on a table: no J_w^-1; the QP's qdd gives the tangent acceleration, lam = lambda*."""
    model = spatial_arm(7)
    data = model.createData()
    q = neutral_configuration(model) + 0.2
    pin.framesForwardKinematics(model, data, q)
    tool = data.oMf[model.getFrameId("tool")]
    table = Plane([0.0, 0.0, 1.0], float(tool.translation[2]), name="table")
    asm = Assembly([Arm(model, "arm")], surfaces=[Contact(table, "arm/tool")])
    J = constraint_terms(asm, asm.create_data(), q, np.zeros(7)).J
    v = RNG.normal(scale=0.3, size=7)
    v -= J.T @ np.linalg.solve(J @ J.T, J @ v)
    x_t0 = table.tangent_coordinates(tool.translation)
    law = SurfaceAccelerationLaw(
        asm,
        Cosine([0.02, 0.02], 2.0, offset=x_t0),
        lambda_d=12.0,
        orientation=ConstantOrientation(tool.rotation),
        **CT2,
    )
    ctrl = HybridController(asm, law)
    assert ctrl.redundant and ctrl.posture == Posture()
    rec = ctrl.step(0.3, Measurement(0.3, q, v, surface_forces={"contact0": 11.0}))
    assert rec.mode == "hard"
    fid = asm.model.getFrameId("contact0")
    dat = asm.create_data()
    pin.forwardKinematics(asm.model, dat, q, v, rec.qdd)
    pin.updateFramePlacements(asm.model, dat)
    acc = pin.getFrameClassicalAcceleration(asm.model, dat, fid, LWA)
    Tj = table.tangent_jacobian(dat.oMf[fid].translation)
    np.testing.assert_allclose(np.r_[Tj @ acc.linear, acc.angular], rec.xdd_t_star, atol=1e-9)  # flat: J_t' = 0
    np.testing.assert_allclose(rec.surface_forces, rec.lam_star, atol=1e-9)
    assert rec.lam_star[0] == pytest.approx(12.0)  # first call: e_Lambda = 0


# --------------------------------------------------------------------------------------------------
# Part III
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["computed torque", "robust adaptive"])
def test_part3_planar_pair_torque_equals_the_closed_form(name):
    """Eq 41 (accelerations, forces, S f_cl*; pinv as eq 28) and eq 47 (torque target): tau_QP = J_c^T T_cs."""
    if name == "computed torque":
        nominal, _ = pair()

        def make():
            return CooperativeComputedTorque(
                nominal, Cosine([0.02, 0.05], 3.0), lambda_d=8.0, f_cl_d=-5.0, e_F0=[0.05, -0.1], **CT3
            )
    else:
        nominal, _ = pair(m1=1.3, m2=0.8, m_o=2.0)

        def make():
            return CooperativeRobustAdaptive(
                nominal, Cosine([0.02, 0.05], 3.0), lambda_d=8.0, f_cl_d=-5.0, theta_bar=100.0, **RA3
            )

    law, ref = twins(make)
    ctrl = HybridController(nominal, law)
    for k in range(4):
        t = 0.5 + k * DT
        q, v = pair_state(nominal)
        F_s, lam = RNG.normal(size=4), RNG.uniform(2.0, 15.0)
        rec = ctrl.step(t, Measurement(t, q, v, {"contact0": lam}, F_s))
        tau = ref.torque(t, q, v, F_s, lam)
        np.testing.assert_allclose(rec.tau, tau, rtol=0, atol=TOL)
        assert rec.active_limits == ()
    if name == "computed torque":
        sig = ref.signals()
        F_star = sig.F_cl_d - 10.0 * sig.e_F
        np.testing.assert_allclose(rec.surface_forces, F_star[1:], atol=1e-9)
        S = seed_kinematics(q)["S"]
        np.testing.assert_allclose(rec.f_int_star, S[:, 0] * F_star[0], atol=1e-12)  # a squeeze along the line


def box_law(asm, q, law_cls=CooperativeComputedTorque, **over):
    x_t0, R0 = box_tangent_start(asm, q)
    kw = dict(
        orientation=ConstantOrientation(pin.exp3(np.array([0.0, 0.0, 0.05])) @ R0),
        lambda_d=10.0,
        f_cl_d=np.array([1.0, -2.0, 0.5, 0.1, 0.0, -0.2]),
        e_F0=np.linspace(-0.1, 0.1, 7),
        **CT3,
    )
    kw.update(over)
    return law_cls(asm, Cosine([0.01, 0.02], 3.0, offset=x_t0), **kw)


def test_part3_six_dof_box_computed_torque_and_acceleration_law_equal_the_closed_form():
    """Two spatial_arm(6) welded to a box on a table: eq 41 via the QP, from the law and from the
    acceleration-level law (no J_c^-1), both equal J_c^T T_cs."""
    asm, q = box_on_table()
    ref = box_law(asm, q)
    closed = HybridController(asm, box_law(asm, q))
    accel = HybridController(asm, box_law(asm, q, CooperativeAccelerationLaw))
    for k in range(3):
        t = 0.2 + k * DT
        v = asm.project_velocity(q, RNG.normal(scale=0.3, size=asm.nv))
        m = Measurement(t, q, v, {"contact0": RNG.uniform(5.0, 15.0)}, RNG.normal(size=12))
        a, b = closed.step(t, m), accel.step(t, m)
        tau = ref.torque(t, q, v, m.grasp_wrenches, m.surface_forces["contact0"])
        np.testing.assert_allclose(a.tau, tau, rtol=0, atol=TOL)
        np.testing.assert_allclose(b.tau, tau, rtol=0, atol=TOL)
        np.testing.assert_allclose(b.f_int_star, a.f_int_star, atol=1e-12)
    assert a.mode == b.mode == "hard"


@pytest.mark.parametrize("metric", ["pinv", "inertia", "weighted"])
def test_part3_grasp_wrenches_are_the_named_metrics_split(metric):
    """F_s = Q_W^+ F_o + S f_cl* (eq 28 in the metric), F_o the resultant of the realized object motion."""
    asm, q = box_on_table()
    W = None
    if metric == "weighted":
        B = np.random.default_rng(3).standard_normal((12, 12))
        W = B @ B.T + 12 * np.eye(12)
    law = box_law(asm, q)
    ctrl = HybridController(asm, law, load_sharing=LoadSharing(metric, W=W))
    t = 0.3
    v = asm.project_velocity(q, RNG.normal(scale=0.3, size=asm.nv))
    F_meas, lam_meas = RNG.normal(size=12), 9.0
    rec = ctrl.step(t, Measurement(t, q, v, {"contact0": lam_meas}, F_meas))
    # independent references: the law's constraint space, object_wrench, distribute
    data = asm.create_data()
    terms = CooperativeConstraintSpace(asm).terms(data, q, v)
    sig = law.signals()
    F_star = sig.F_cl_d - 10.0 * sig.e_F
    pin.forwardKinematics(asm.model, data, q, v, rec.qdd)
    pin.updateFramePlacements(asm.model, data)
    R, p_c = data.oMf[asm.object_frame].rotation, data.oMf[asm.object_frame].translation
    a = pin.getFrameClassicalAcceleration(asm.model, data, asm.object_frame, LWA).vector
    omega = pin.getFrameVelocity(asm.model, data, asm.object_frame, LWA).angular
    fid = asm.model.getFrameId("contact0")
    f_env = np.array([0.0, 0.0, 1.0]) * rec.surface_forces[0]
    env = np.r_[f_env, np.cross(data.oMf[fid].translation - p_c, f_env)]
    F_o = object_wrench(asm.obj.mass, R @ asm.obj.inertia @ R.T, a, omega, asm.model.gravity.linear, env)
    r = asm.grasp_offsets(asm.create_data(), q)
    Q = grasp_matrix(r)
    M = virtual_inertia(r, 1.0) if metric == "inertia" else None
    F_ref = distribute(F_o, Q, metric, M=M, W=W) + terms.S @ F_star[:6]
    np.testing.assert_allclose(rec.surface_forces, F_star[6:], atol=1e-9)
    np.testing.assert_allclose(np.r_[rec.grasp_wrenches["left"], rec.grasp_wrenches["right"]], F_ref, atol=TOL)
    # the law measured the internal force in the metric's sense: S^+ P_W F_meas
    P = internal_projector(Q, None if metric == "pinv" else ctrl.qp.W_int)
    S = terms.S
    np.testing.assert_allclose(sig.F_cl[:6], np.linalg.solve(S.T @ S, S.T @ P @ F_meas), atol=1e-10)


def test_part3_computed_torque_closed_loop_theorem1():
    """Theorem 1 on the planar pair through the QP: the object slides 2 cm, e_t and e_f vanish (eqs 43-44)."""
    asm, q = pair()
    target = seed_kinematics(q)["x_t"] + np.array([0.02, 0.0])
    law = CooperativeComputedTorque(asm, constant(target), lambda_d=8.0, f_cl_d=-5.0, e_F0=[0.05, -0.1], **CT3)
    ctrl = HybridController(asm, law)
    plant = Plant(asm, DT)
    plant.reset(q)
    for _ in range(2500):
        s = plant.state
        plant.step(ctrl.torques(s.t, s, forces=plant))
    H = ctrl.history.arrays()
    assert np.abs(H["error"][-1]).max() < 1e-6 and np.abs(H["force_error"][-1]).max() < 1e-6
    np.testing.assert_allclose(H["signals.F_cl"][-1], [-5.0, 8.0], atol=1e-6)  # squeeze 5 N, press 8 N
    np.testing.assert_allclose(H["tau"], H["tau_target"], rtol=0, atol=TOL)


def test_part3_two_seven_dof_arms_carry_the_box_on_the_table():
    """Redundant arms (``docs/architecture.md``): eq 41 as tasks + a null-space posture, no J_c^-1; 1 s closed loop.

    The box slides 5 cm x -3 cm on the table along a quintic while the arms press it on with
    10 N and hold no internal force.  Tracking error only from the sampling (ZOH at 1 kHz).
    """
    asm = two_arms_box_on_table(7)
    q0 = two_arms_box_q(asm)
    x_t0, R0 = box_tangent_start_free(asm, q0)
    traj = PolynomialTrajectory.rest_to_rest(x_t0, x_t0 + np.array([0.05, -0.03]), 0.6)
    law = CooperativeAccelerationLaw(asm, traj, orientation=ConstantOrientation(R0), lambda_d=10.0, **CT3)
    ctrl = HybridController(asm, law)
    assert ctrl.redundant and ctrl.posture is not None
    plant = Plant(asm, DT)
    plant.reset(q0)
    for _ in range(1000):
        s = plant.state
        plant.step(ctrl.torques(s.t, s, forces=plant))
    H = ctrl.history.arrays()
    assert set(H["mode"]) == {"hard"} and not H["limit_bound"].any()
    assert np.abs(H["error"]).max() < 1e-4 and np.abs(H["error"][-1]).max() < 1e-5
    assert np.abs(H["force_error"][100:]).max() < 1e-6  # squeeze 0, press 10 N (measured by the plant)
    np.testing.assert_allclose(H["signals.x_t"][-1][:2], x_t0 + np.array([0.05, -0.03]), atol=1e-5)
    assert np.abs(plant.state.v).max() < 0.05  # the self-motion is held by the posture task


def test_internal_force_basis_is_the_formulations_one():
    """GraspGeometry's S (any number of joints) equals CooperativeConstraintSpace's (eq 28, module notes)."""
    for asm, q in (pair(), box_on_table()):
        terms = CooperativeConstraintSpace(asm).terms(asm.create_data(), q, np.zeros(asm.nv))
        geo = GraspGeometry(asm)
        Q, S = geo.matrices(geo.offsets(asm.create_data(), q))
        np.testing.assert_allclose(S, terms.S, atol=1e-13)
        np.testing.assert_allclose(Q, terms.Q_s, atol=1e-13)


# --------------------------------------------------------------------------------------------------
# Bad input, options, the record
# --------------------------------------------------------------------------------------------------


def test_law_assembly_mismatch_names_both_sizes():
    law = PolynomialLaw(planar_two_link(*THETA0), TRAJ1, k_c=150.0, **SEED1)
    seven = Assembly([Arm(spatial_arm(7), "arm")])
    with pytest.raises(ShapeError, match=r"law/assembly mismatch: PolynomialLaw has nv=2 joints .* n_actuated=7"):
        HybridController(seven, law)
    wall_law = HybridComputedTorque(wall(), constant(0.5), lambda_d=10.0, **CT2)
    asm3, _ = pair()
    with pytest.raises(ShapeError, match=r"HybridComputedTorque was built for an assembly with arms \['arm'\], nq=2"):
        HybridController(asm3, wall_law)


def test_unknown_solver_is_the_registrys_solver_not_found():
    law = PDLaw(planar_two_link(), TRAJ1, k_p=400.0, k_v=200.0)
    with pytest.raises(SolverNotFound, match=r"solver 'nosuchsolver' is not available\. Installed solvers: .*'daqp'"):
        HybridController(free_arm(THETA), law, solver="nosuchsolver")


def test_internal_force_outside_the_null_space_is_the_laws_error():
    asm, q = pair()
    cs = CooperativeConstraintSpace(asm)
    S = cs.terms(asm.create_data(), q, np.zeros(asm.nv)).S
    bad = S[:, 0] * -5.0 + np.array([1.0, 0.0, 1.0, 0.0])  # adds a net 2 N along x
    traj = constant(seed_kinematics(q)["x_t"])
    for law in (
        CooperativeComputedTorque(asm, traj, lambda_d=8.0, F_int_d=bad, **CT3),
        CooperativeAccelerationLaw(asm, traj, lambda_d=8.0, F_int_d=bad, **CT3),
    ):
        ctrl = HybridController(asm, law)
        with pytest.raises(InternalForceError, match=r"not in the null space of Q_s: it exerts the resultant"):
            ctrl.torques(0.0, Measurement(0.0, q, np.zeros(asm.nv), {"contact0": 8.0}, np.zeros(4)))
    good = CooperativeAccelerationLaw(asm, traj, lambda_d=8.0, F_int_d=S[:, 0] * -5.0, **CT3)
    rec = HybridController(asm, good).step(0.0, Measurement(0.0, q, np.zeros(asm.nv), {"contact0": 8.0}, np.zeros(4)))
    np.testing.assert_allclose(rec.signals.force_d, [-5.0, 8.0], atol=1e-12)


def test_realization_and_input_errors():
    nominal, make = part2_law("robust adaptive")
    with pytest.raises(ParameterError, match=r"RobustAdaptiveHybrid cannot be realized as accelerations.*Theta_hat"):
        HybridController(nominal, make(), realization="acceleration")
    with pytest.raises(ParameterError, match=r"PDLaw cannot be realized as accelerations.*joint torques"):
        HybridController(free_arm(THETA), PDLaw(planar_two_link(), TRAJ1, k_p=1.0, k_v=1.0), realization="acceleration")
    with pytest.raises(UnknownNameError, match=r"unknown realization 'fast'"):
        HybridController(nominal, make(), realization="fast")  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match=r"law must be a Part I law"):
        HybridController(nominal, "law")  # type: ignore[arg-type]
    elastic, make_imp = part2_law("impedance")
    with pytest.raises(ParameterError, match=r"elastic environment"):
        HybridController(elastic, make_imp(), realization="acceleration")
    with pytest.raises(ParameterError, match=r"posture= is a task of the acceleration realization"):
        HybridController(nominal, make(), posture=Posture())
    ctrl = HybridController(wall(), HybridComputedTorque(wall(), constant(0.5), lambda_d=10.0, **CT2))
    q, v = wall_state()
    with pytest.raises(ParameterError, match=r"needs the measured normal force of 'contact0'"):
        ctrl.torques(0.0, Measurement(0.0, q, v))
    with pytest.raises(ParameterError, match=r"t = 0\.5 but state\.t = 0\.0"):
        ctrl.torques(0.5, Measurement(0.0, q, v, {"contact0": 1.0}))
    with pytest.raises(ParameterError, match=r"forces are given twice"):
        ctrl.torques(0.0, Measurement(0.0, q, v, {"contact0": 1.0}), forces=Forces({"contact0": 1.0}))
    with pytest.raises(
        ParameterError, match=r"forces must be a Forces or an object with last_surface_forces.*got dict"
    ):
        ctrl.torques(0.0, Measurement(0.0, q, v), forces={"contact0": 1.0})

    class Broken:  # a force source whose property fails: its own error, not "no such attribute"
        last_grasp_wrenches = None

        @property
        def last_surface_forces(self):
            return self.missing

    with pytest.raises(AttributeError, match="missing"):
        ctrl.torques(0.0, Measurement(0.0, q, v), forces=Broken())
    with pytest.raises(ShapeError, match=r"q must have shape \(2,\)"):
        ctrl.torques(0.0, Measurement(0.0, np.zeros(3), v, {"contact0": 1.0}))
    with pytest.raises(NonFiniteError, match=r"t must be finite, got nan"):
        ctrl.torques(math.nan, Measurement(math.nan, q, v, {"contact0": 1.0}))
    with pytest.raises(ParameterError, match=r"state must have q and v"):
        ctrl.torques(0.0, (q, v))


def test_history_arrays_and_reset():
    nominal = free_arm(THETA0)
    law = AdaptiveBoundLaw(
        nominal.model, TRAJ1, Gamma_r=15.0, Gamma_u=5.0, omega_r=0.1, omega_u=0.1, alpha=0.1, **SEED1
    )
    ctrl = HybridController(nominal, law, torque_limits=50.0)
    for k in range(4):
        ctrl.torques(k * DT, Measurement(k * DT, np.array([0.2, -0.1]), np.zeros(2)))
    H = ctrl.history.arrays()
    assert H["tau"].shape == (4, 2) and H["estimate"].shape == (4, 6) and H["signals.a_hat"].shape == (4, 3)
    assert H["limit_active"].shape == (4, 2) and H["limit_active"].dtype == np.int8
    assert H["max_slack"].shape == (4,) and list(H["mode"]) == ["torque"] * 4
    assert "xdd_t_star" not in H  # None throughout
    assert len(ctrl.history) == 4 and ctrl.last is ctrl.history[-1]
    ctrl.reset()
    assert len(ctrl.history) == 0 and ctrl.last is None and law.state.t is None
    assert "realization='torque'" in repr(ctrl)


def test_measured_forces_from_the_plant_or_a_measurement_are_the_same():
    asm, q = pair()
    traj = constant(seed_kinematics(q)["x_t"])
    plant = Plant(asm, DT)
    plant.reset(q)
    plant.step(np.zeros(4))
    s = plant.state
    a = HybridController(asm, CooperativeComputedTorque(asm, traj, lambda_d=8.0, **CT3))
    b = HybridController(asm, CooperativeComputedTorque(asm, traj, lambda_d=8.0, **CT3))
    ta = a.torques(s.t, s, forces=plant)
    tb = b.torques(s.t, Measurement(s.t, s.q, s.v, plant.last_surface_forces, plant.last_grasp_wrenches))
    np.testing.assert_array_equal(ta, tb)
