"""Unilateral rigid contacts in the plant: lift-off when the force would pull, flight, touchdown with an impact.

References, each independent of :mod:`sim.unilateral`:

- the seed's two-link arm (Part II section 4) held still on the wall x = a by ``tau = G + J^T [f; 0]``:
  in static equilibrium the wall's force is ``f`` (closed forms in ``tests.closed_forms``), so with
  ``f(t) = 5 - 100 t`` N the contact must let go at ``t = 0.05`` s;
- in flight the system is the same one without the contact: a plant built without the surface, fed
  the same torques, gives the same states, and the time its contact point crosses the surface is
  the touchdown time;
- a bilateral (the seed's) table holds a pull: its force goes negative and the box does not move.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from formulations.arms import planar_two_link
from formulations.assembly import Arm, Assembly, Contact
from formulations.errors import ParameterError
from formulations.surfaces import wall_x
from qphybrid import Command, HybridQP, ObjectAccelerationTask, SoftConstraints, posture_task
from sim.errors import OffManifoldError
from sim.plant import Plant
from sim.scenes import two_arms_box, two_arms_box_on_table, two_arms_box_q, wall_q
from tests import closed_forms as cf

A = 1.2
DT = 1e-3


def arm_on_wall(unilateral: bool = True) -> Assembly:
    return Assembly([Arm(planar_two_link(), "arm")], surfaces=[Contact(wall_x(A), "arm/tool", unilateral=unilateral)])


def tip_x(q: np.ndarray) -> float:
    return float(cf.two_link_tip(q)[0])


def test_the_wall_lets_go_when_the_pushing_force_would_turn_into_a_pull():
    q0 = wall_q(A, 0.6)
    plant = Plant(arm_on_wall(), DT, q0=q0)
    free = Plant(Assembly([Arm(planar_two_link(), "arm")]), DT, q0=q0)
    forces, released_at = [], None
    for k in range(80):
        s = plant.state
        f = 5.0 - 100.0 * s.t  # the tip pushes on the wall with f N, then pulls
        tau = cf.two_link_G(q0) + cf.two_link_J(q0).T @ np.array([f, 0.0])
        plant.step(tau)
        forces.append(plant.last_surface_forces["contact0"])
        if plant.last_events:
            released_at = k
            (event,) = plant.last_events
            assert event.kind == "loss" and event.contact == "contact0"
            assert event.time == pytest.approx(0.05, abs=1e-9)  # f(t) = 0
        if released_at is None:
            np.testing.assert_allclose(plant.state.q, q0, atol=1e-9)  # static: held by the wall
            assert forces[-1] == pytest.approx(f, abs=1e-7)  # the wall's force is f (static balance)
            free.reset(plant.state.q, plant.state.v, plant.state.t)
        else:
            free.step(tau)  # in flight: the arm without the wall
            np.testing.assert_allclose(plant.state.q, free.state.q, atol=1e-12)
            np.testing.assert_allclose(plant.state.v, free.state.v, atol=1e-12)
            assert forces[-1] == 0.0
    assert released_at == 51  # the first step that starts with f < 0 (t = 0.051 s)
    assert tip_x(plant.state.q) < A - 1e-4  # it moved away
    assert len(plant.events) == 1


def test_touchdown_is_at_the_crossing_time_and_is_an_inelastic_impact():
    q0 = wall_q(A - 0.01, 0.6)  # 1 cm in front of the wall, at rest: the contact starts released
    plant = Plant(arm_on_wall(), DT, q0=q0)
    free = Plant(Assembly([Arm(planar_two_link(), "arm")]), DT, q0=q0)
    push = np.array([20.0, 0.0])
    touched = None
    for _ in range(200):
        tau = cf.two_link_G(plant.state.q) + cf.two_link_J(plant.state.q).T @ push  # accelerate towards the wall
        before = free.state
        plant.step(tau)
        free.step(tau)
        if plant.last_events:
            (touched,) = plant.last_events
            # the free arm's tip crosses x = a within this step; interpolate its gap a - x linearly
            g0, g1 = A - tip_x(before.q), A - tip_x(free.state.q)
            assert g0 > 0.0 >= g1
            assert touched.kind == "contact" and touched.time == pytest.approx(
                before.t + DT * g0 / (g0 - g1), abs=1e-12
            )
            break
        np.testing.assert_allclose(plant.state.q, free.state.q, atol=1e-12)
    assert touched is not None
    q, v = plant.state.q, plant.state.v
    assert abs(tip_x(q) - A) < 1e-11  # on the wall
    # a perfectly inelastic impact: the impulse n p that stops the normal velocity,
    # v+ = v- - M^-1 n (n^T v-) / (n^T M^-1 n)
    v_minus, n = free.state.v, cf.two_link_J(q)[0]
    Minv_n = np.linalg.solve(cf.two_link_M(q), n)
    np.testing.assert_allclose(v, v_minus - Minv_n * (n @ v_minus) / (n @ Minv_n), atol=1e-9)
    assert abs(n @ v) < 1e-11 and abs(n @ v_minus) > 1e-3
    plant.step(cf.two_link_G(q) + cf.two_link_J(q).T @ push)
    assert plant.last_surface_forces["contact0"] == pytest.approx(20.0, rel=0.05)  # pressing again, held


def _hold_and_pull(unilateral: bool, steps: int = 330):
    """Hold the box on the table (15 N), pull it up (-10 N) from 0.05 to 0.15 s, then press again."""
    asm = two_arms_box_on_table(7, unilateral=unilateral)
    q = two_arms_box_q(asm)
    plant = Plant(asm, DT, q0=q)
    qp = HybridQP(asm, load_sharing="inertia", solver="daqp", soft_constraints=SoftConstraints(unilateral=False))
    log = []
    for k in range(steps):
        s = plant.state
        cmd = Command(
            tasks=(ObjectAccelerationTask(np.zeros(6), rows=(0, 1, 3, 4, 5)), posture_task(asm, s.q, s.v, q)),
            lam=[15.0 if k < 50 or k >= 150 else -10.0],
        )
        tau = qp.solve(s.q, s.v, cmd).tau
        plant.step(tau)
        log.append((s, tau, plant.last_surface_forces["contact0"], list(plant.last_events), plant.state))
    return asm, log


@pytest.fixture(scope="module")
def pulled():
    return _hold_and_pull(True), _hold_and_pull(False, steps=60)


def test_a_bilateral_table_holds_a_pull_a_unilateral_one_lets_the_box_lift_off(pulled):
    (asm, log), (_, glued) = pulled
    z = asm.object_q.start + 2
    # the bilateral table: the force follows the command to -10 N and the box stays put
    assert glued[55][2] == pytest.approx(-10.0, abs=0.01) and glued[49][2] == pytest.approx(15.0, abs=0.01)
    assert abs(glued[-1][4].q[z] - glued[0][0].q[z]) < 1e-9
    # the unilateral one: lift-off at the zero crossing of the force the bilateral table carried
    events = [e for entry in log for e in entry[3]]
    assert [e.kind for e in events] == ["loss", "contact"]
    lam0, lam1 = glued[49][2], glued[50][2]
    t0 = glued[49][0].t
    assert events[0].time == pytest.approx(t0 + DT * lam0 / (lam0 - lam1), abs=1e-12)
    assert all(entry[2] == 0.0 for entry in log[50:150])  # released: no force
    assert max(entry[4].q[z] for entry in log) > log[0][0].q[z] + 1e-3  # it flew more than a millimetre
    assert events[1].time > 0.15  # down again after the press was commanded back
    assert log[-1][2] == pytest.approx(15.0, abs=0.01)


def test_the_box_in_flight_moves_as_without_a_table(pulled):
    (asm, log), _ = pulled
    free_asm = two_arms_box(7)  # the same arms and box, no table
    start = log[50][0]  # the state at the lift-off step's start
    free = Plant(free_asm, DT)
    free.reset(start.q, start.v, start.t)
    table = asm.contacts[0].surface
    data = asm.create_data()
    crossing = None
    for k in range(50, len(log)):
        before = free.state
        free.step(log[k][1])
        if log[k][3] and log[k][3][0].kind == "contact":
            crossing = (k, before)
            break
        np.testing.assert_allclose(free.state.q, log[k][4].q, atol=1e-9)
    assert crossing is not None
    k, before = crossing

    def gap(q):
        pin.framesForwardKinematics(asm.model, data, q)
        return table.value(data.oMf[asm.model.getFrameId("contact0")].translation)

    g0, g1 = gap(before.q), gap(free.state.q)
    assert g0 > 0.0 >= g1
    assert log[k][3][0].time == pytest.approx(before.t + DT * g0 / (g0 - g1), abs=1e-9)


def test_reset_puts_contacts_above_their_surface_in_flight_and_refuses_penetration():
    plant = Plant(arm_on_wall(), DT)
    plant.reset(wall_q(A - 0.05, 0.6))  # 5 cm in front: released, no error although Phi != 0
    assert plant.constraint_error() == (0.0, 0.0)
    with pytest.raises(OffManifoldError, match=r"unilateral contact\(s\) \['contact0'\] penetrate their surface"):
        plant.reset(wall_q(A + 0.01, 0.6))
    with pytest.raises(OffManifoldError, match="off the constraint manifold"):
        Plant(arm_on_wall(unilateral=False), DT).reset(wall_q(A - 0.05, 0.6))  # bilateral: must be on it


def test_unilateral_is_for_rigid_surfaces_and_a_bool():
    with pytest.raises(ParameterError, match=r"surface 'wall_x' is elastic .*unilateral=True is for rigid"):
        Contact(wall_x(A, stiffness=1e4), "arm/tool", unilateral=True)
    with pytest.raises(ParameterError, match="unilateral must be True or False, got 'yes'"):
        Contact(wall_x(A), "arm/tool", unilateral="yes")  # type: ignore[arg-type]


def test_the_cooperative_scenario_on_its_unilateral_table_equals_the_seeds_bilateral_one_while_it_presses():
    from sim.runlog import closed_loop
    from sim.scenario_cooperative import COOP, _build, _Recorder

    runs = {}
    for unilateral in (True, False):
        ctrl, true, q0, _, _ = _build("computed_torque", "daqp", "inertia")
        assert true.contacts[0].unilateral  # the scenario's table
        plant = Plant(true if unilateral else two_arms_box_on_table(7, mass=COOP["mass"]), DT, q0=q0)
        rec = _Recorder()
        closed_loop(plant, ctrl, 300, progress=False, desc="", observe=rec)  # the slide starts at 0.2 s
        runs[unilateral] = (plant, rec, ctrl.history.arrays())
    (pu, ru, hu), (pb, rb, hb) = runs[True], runs[False]
    assert min(ru.table) > 10.0 and ru.lift_offs == 0 and pu.events == []  # it presses all along
    assert hu["limit_bound"].any()  # through the part of the slide where the torque limits bind
    np.testing.assert_array_equal(pu.state.q, pb.state.q)
    np.testing.assert_array_equal(hu["tau"], hb["tau"])
    np.testing.assert_array_equal(ru.table, rb.table)
