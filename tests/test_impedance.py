"""The acceleration-level impedance law (seed Part II eqs 53-57) on a 7-DoF arm pressing an elastic plane.

Closed loop on :class:`sim.plant.Plant` (the plant computes the elastic force of eq 18 itself) at
1 kHz through :class:`~qphybrid.HybridController` (the QP realizes the law's contact-point
accelerations; the redundant arm gets the null-space posture), the force measured one step late.
As the Theorem 1-3 checks of ``tests/test_laws_part2.py``: errors vanish, at rates derived from the
gains (module notes of :mod:`qphybrid.laws.impedance`), and the gain condition is sharp.

Independent references: the closed loop written out here as a linear ODE in ``(x_f, xd_f,
ebar_f)`` and integrated by scipy, the roots of its characteristic polynomial, Theorem 3's limits
(``f -> f_d``, ``x_t -> x_td``, ``x_f -> f_d / k_e``).
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

from formulations.arms import neutral_configuration, panda7, spatial_arm
from formulations.assembly import Arm, Assembly, Contact
from formulations.errors import ParameterError
from formulations.surfaces import Plane
from qphybrid import Forces, HybridController
from qphybrid.laws import (
    ConstantOrientation,
    ElasticContactTask,
    GainConditionWarning,
    PolynomialTrajectory,
    SurfaceAccelerationLaw,
    SurfaceImpedanceLaw,
)
from sim.plant import Plant

K_E, F_D, DT = 1.0e4, 10.0, 1e-3
# normal poles 10, 50, 60 1/s at d_e = 0: k_s,f = 120, k_e (k_b + k_g) = 4100, k_e (k_s,f k_b + k_g k_f) = 3e4
NORMAL = dict(k_b=0.01, k_g=0.40, k_f=4.5)
K_SF, K_ST, K_A = 120.0, 20.0, 5.0  # tangent poles: -k_a = -5 (the slower), -k_s,t = -20
GAINS = dict(NORMAL, k_s=np.r_[K_SF, np.full(5, K_ST)], k_a=K_A)


def pressing(offset=(0.0, 0.0), penetration=0.0, damping=0.0, k_e=K_E, robot="spatial_arm", mass_scale=1.0, **over):
    """A 7-DoF arm at its neutral posture, its tool ``penetration`` deep in a horizontal elastic plane."""
    arm = spatial_arm(7, mass_scale=mass_scale) if robot == "spatial_arm" else panda7()
    q0 = neutral_configuration(arm)
    data = arm.createData()
    pin.framesForwardKinematics(arm, data, q0)
    z = data.oMf[arm.getFrameId("tool")].translation[2] + penetration
    plane = Plane([0.0, 0.0, 1.0], z, stiffness=k_e, damping=damping, name="table")
    asm = Assembly([Arm(arm, "arm")], surfaces=[Contact(plane, "arm/tool")])
    pin.framesForwardKinematics(asm.model, data := asm.create_data(), q0)
    frame = data.oMf[asm.model.getFrameId("contact0")]
    x_t0 = plane.tangent_coordinates(frame.translation)
    target = PolynomialTrajectory((x_t0 + np.asarray(offset))[None, :])
    law = SurfaceImpedanceLaw(
        asm, target, f_d=F_D, orientation=ConstantOrientation(frame.rotation.copy()), **(GAINS | over)
    )
    return asm, law, q0


def run(asm, law, q0, duration, true=None):
    """The closed loop; ``true``: the plant's assembly when it is not the controller's."""
    ctrl = HybridController(asm, law)
    plant = Plant(asm if true is None else true, DT, q0=q0)
    sig = []
    # a force sensor: the plant's force at the start of the last step, at t = 0 the spring's (at rest)
    k_e = plant.assembly.contacts[0].surface.stiffness
    sensor: object = Forces({"contact0": k_e * plant.penetrations["contact0"]})
    for _ in range(round(duration / DT)):
        s = plant.state
        rec = ctrl.step(s.t, s, forces=sensor)
        sensor = plant
        assert rec.mode == "hard"
        plant.step(rec.tau)
        sig.append(law.signals())
    return ctrl, plant, sig


def decay_rate(t, x, lo, hi):
    sel = (t >= lo) & (t <= hi)
    return -np.polyfit(t[sel], np.log(np.abs(x[sel])), 1)[0]


def normal_loop(t, k_sf, k_b, k_g, k_f, d_e=0.0):
    """e_f(t) of the normal loop from rest on the surface, xdd_f = k_b e_f - k_s (xd_f - k_b E) + k_g (e_f + k_f E)."""

    def rhs(_, y):
        x, xd, E = y
        e = F_D - K_E * x - d_e * xd
        return [xd, k_b * e - k_sf * (xd - k_b * E) + k_g * (e + k_f * E), e]

    sol = solve_ivp(rhs, (0.0, t[-1]), [0.0, 0.0, 0.0], t_eval=t, rtol=1e-10, atol=1e-13)
    return F_D - K_E * sol.y[0] - d_e * sol.y[1]


@pytest.mark.parametrize("robot", ["spatial_arm", "panda7"])
def test_the_force_converges_to_f_d_at_the_slowest_normal_pole(robot):
    """Touching with no force, f_d = 10 N: f -> f_d and x_f -> f_d / k_e; rate 10 1/s (poles 10, 50, 60)."""
    asm, law, q0 = pressing(robot=robot)
    ctrl, plant, sig = run(asm, law, q0, 1.2)
    assert ctrl.redundant and ctrl.posture is not None  # 7 joints, 6 task rows
    t = np.array([s.t for s in sig])
    e_f = np.array([s.e_force for s in sig])
    poles = np.roots([1.0, K_SF, K_E * (NORMAL["k_b"] + NORMAL["k_g"]), K_E * (K_SF * 0.01 + 0.40 * 4.5)])
    np.testing.assert_allclose(np.sort(-poles.real), [10.0, 50.0, 60.0], rtol=1e-9)
    assert abs(decay_rate(t, e_f, 0.3, 0.9) / 10.0 - 1.0) < 0.05
    ref = normal_loop(t, K_SF, **NORMAL)
    assert np.max(np.abs(e_f - ref)) < 0.03 * F_D  # the sampled loop (force one step old) against the ODE
    assert abs(sig[-1].e_force) < 1e-4 and abs(sig[-1].x_f - F_D / K_E) < 1e-8
    assert abs(plant.last_surface_forces["contact0"] - F_D) < 1e-4
    # the transient pulls on the tangent rows (the force is measured one step late), which recover at k_a
    e_t = np.array([np.abs(s.e_t).max() for s in sig])
    assert e_t.max() < 5e-3 and e_t[-1] < 5e-3 * e_t.max()


def test_the_tangent_error_vanishes_at_k_a_while_the_force_holds():
    """Pressing with f_d from the start, the tangent target 3 cm and 2 cm away: e_t decays at k_a = 5 1/s."""
    asm, law, q0 = pressing(offset=(0.03, -0.02), penetration=F_D / K_E)
    _, _, sig = run(asm, law, q0, 2.5)
    t = np.array([s.t for s in sig])
    e_t = np.array([np.linalg.norm(s.e_t[:2]) for s in sig])
    assert abs(decay_rate(t, e_t, 1.0, 2.4) / K_A - 1.0) < 0.02
    assert e_t[-1] < 2e-5 * e_t[0] and np.abs(sig[-1].e_t[2:]).max() < 1e-6
    e_f = np.array([s.e_force for s in sig])
    assert np.abs(e_f).max() < 0.01 * F_D and abs(e_f[-1]) < 1e-5  # the force held at f_d throughout
    # the sliding variable x_ts = ed_t + k_a e_t decays at k_s,t = 20 1/s, faster than e_t
    x_ts = np.array([np.linalg.norm(s.sliding[1:3]) for s in sig])
    assert x_ts[200] < 0.05 * x_ts[0]


def test_with_wrong_masses_the_force_still_converges():
    """A nominal model 25 % heavy: no adaptation, yet the force integral brings f to f_d (module notes)."""
    asm, law, q0 = pressing(offset=(0.02, 0.0), mass_scale=1.25)
    true, _, _ = pressing()
    _, plant, sig = run(asm, law, q0, 2.0, true=true)
    assert abs(sig[-1].e_force) < 1e-3 and abs(plant.last_surface_forces["contact0"] - F_D) < 1e-3
    assert abs(sig[-1].e_force_integral) > 1e-4  # it settles off zero, at -d_f / c_0
    # the tangent rows have no integral: their error settles at -d_t / (k_a k_s,t), here 1.6 mm
    e_t = np.array([np.linalg.norm(s.e_t[:2]) for s in sig])
    assert 1e-4 < e_t[-1] < 5e-3 and abs(e_t[-1] - e_t[-200]) < 1e-2 * e_t[-1]  # settled


@pytest.mark.parametrize("ratio", [0.8, 1.25])
def test_the_gain_condition_k_s_greater_than_k_f_is_sharp(ratio):
    """k_s,f > k_f (Routh-Hurwitz of the normal loop): decaying below, growing above, warned above.

    A softer plane (k_e = 1e3 N/m) and slow normal modes (11 rad/s): the force measured one step late
    adds a little damping (about k_e 1.5 dt / m_n on xd_f), which moves the real parts by ~0.05 1/s.
    """
    k_e, k_sf, k_b, k_g = 1.0e3, 20.0, 0.01, 0.1
    k_f = ratio * k_sf
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        # pressing with f_d, the force integral off its equilibrium value 0
        asm, law, q0 = pressing(
            penetration=F_D / k_e, k_e=k_e, k_s=np.r_[k_sf, np.full(5, K_ST)], k_b=k_b, k_g=k_g, k_f=k_f, ebar_f0=0.05
        )
    warned = [w for w in caught if issubclass(w.category, GainConditionWarning)]
    _, _, sig = run(asm, law, q0, 2.0)
    t = np.array([s.t for s in sig])
    e_f = np.array([s.e_force for s in sig])
    # the slowest roots are a complex pair: compare the envelope, peak |e_f| over 0.5-1 s and 1.5-2 s
    growth = np.roots([1.0, k_sf, k_e * (k_b + k_g), k_e * (k_sf * k_b + k_g * k_f)]).real.max()
    peak = [np.abs(e_f[(t >= lo) & (t < lo + 0.5)]).max() for lo in (0.5, 1.5)]
    assert abs(np.log(peak[1] / peak[0]) / growth - 1.0) < 0.2
    if ratio < 1.0:
        assert not warned and growth < -0.4
    else:
        assert len(warned) == 1 and "k_s (normal) = 20 <= k_f = 25" in str(warned[0].message)
        assert growth > 0.4


def test_inputs_are_checked():
    asm, law, _ = pressing()
    with pytest.raises(ParameterError, match="computes no torque"):
        HybridController(asm, law, realization="torque")
    rigid = Assembly([Arm(spatial_arm(7), "arm")], surfaces=[Contact(Plane([0.0, 0.0, 1.0], 0.5), "arm/tool")])
    with pytest.raises(ParameterError, match=r"surface 'plane' is rigid; .* use SurfaceAccelerationLaw"):
        SurfaceImpedanceLaw(rigid, law.task.trajectory, f_d=F_D, orientation=law.task.orientation, **GAINS)
    with pytest.raises(ParameterError, match=r"k_b must be > 0, got -1\.0"):
        pressing(k_b=-1.0)
    with pytest.raises(ParameterError, match="k_s must be positive definite"):
        pressing(k_s=np.r_[0.0, np.full(5, K_ST)])
    with pytest.raises(ParameterError, match="ElasticContactTask target must have 6 entries, got shape"):
        ElasticContactTask("contact0", law.surface, law.layout, np.zeros(5))
    with pytest.raises(ParameterError, match="elastic; the QP realizes rigid surfaces only"):
        SurfaceAccelerationLaw(asm, law.task.trajectory, lambda_d=F_D, k_p=1.0, k_v=1.0, k_f=1.0)
