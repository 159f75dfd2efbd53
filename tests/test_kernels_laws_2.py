"""The fused step of CooperativeAccelerationLaw (``_cooperative_step``): its general path's numbers, the seed's.

Part III eqs 33, 41-44: the object's tangent errors, ``f_cl = (S^T S)^-1 S^T F_s`` (the wrenches re-split in
the load-sharing metric), the targets and ``S f_cl*``, on a spatial box on a table (a plane, m = 1), three
arms around a free body (m = 0, the stacked wrenches) and a planar welded pair on a floor.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from formulations.arms import planar_two_link
from formulations.assembly import Arm, Assembly, Contact, Grasp, RigidObject
from formulations.errors import NonFiniteError, ParameterError
from formulations.surfaces import Plane
from qphybrid import HybridQP
from qphybrid.laws import ConstantOrientation, CooperativeAccelerationLaw, PolynomialTrajectory
from qphybrid.laws.acceleration import _cooperative_step
from qphybrid.laws.grasp_geometry import internal_force_basis
from sim.scenes import arms_around_object, arms_around_object_q, two_arms_box_on_table, two_arms_box_q


def _table():
    asm = two_arms_box_on_table(7)
    return asm, two_arms_box_q(asm)


def _around():
    asm = arms_around_object(3)
    return asm, arms_around_object_q(asm)


def _planar_pair():
    floor = Plane([0.0, 1.0, 0.0], -0.4, tangent_basis=[[1.0, 0.0], [0.0, 0.0], [0.0, -1.0]], name="floor")
    arms, grasps = [], []
    for k, (angle, x) in enumerate(((0.0, -1.6), (np.pi, 1.6))):
        arms.append(Arm(planar_two_link(), f"arm{k}", pin.SE3(pin.utils.rotate("z", angle), np.array([x, 0, 0]))))
        grasps.append(Grasp(f"arm{k}", pin.SE3(pin.utils.rotate("z", angle), np.array([0.4 * k - 0.2, 0, 0]))))
    obj = RigidObject(1.5, np.diag([0.01, 0.01, 0.03]), planar=True)
    asm = Assembly(arms, obj, grasps, [Contact(floor, "object", np.array([0.0, -0.1, 0.0]))])
    return asm, asm.configuration({a.name: [0.6, -1.2] for a in arms}, object_pose=np.array([0.01, 0.0, 0.05]))


SCENES = {"box on table": _table, "three arms around a body": _around, "planar pair on a floor": _planar_pair}


def _law(asm, q0, hold=0.05):
    data = asm.create_data()
    pin.framesForwardKinematics(asm.model, data, q0)
    planar, m = asm.planar, len(asm.contacts)
    if m:
        p = data.oMf[asm.model.getFrameId("contact0")].translation
        x0 = np.asarray(asm.contacts[0].surface.tangent_coordinates(p))[: (2 if planar else 3) - m]
    else:
        x0 = data.oMf[asm.object_frame].translation[: 2 if planar else 3].copy()
    R0 = data.oMf[asm.object_frame].rotation
    if planar:
        x0 = np.r_[x0, np.arctan2(R0[1, 0], R0[0, 0])]
        orientation = None
    else:
        orientation = ConstantOrientation(pin.exp3(np.array([0.02, -0.01, 0.05])) @ R0)
    traj = PolynomialTrajectory.rest_to_rest(x0, x0 + 0.02 * np.arange(1, x0.size + 1), 0.3, t_start=hold)
    n_rows = sum(6 if not planar else 3 for _ in asm.grasps)
    d_o = 3 if planar else 6
    kw = dict(lambda_d=8.0) if m else {}
    f_cl_d = np.linspace(-1.0, 2.0, n_rows - d_o)
    e_F0 = np.linspace(-0.1, 0.1, n_rows - d_o + m)
    n_t = (2 if planar else 3) - m + (1 if planar else 3)
    k_p = np.linspace(60.0, 100.0, n_t)
    return CooperativeAccelerationLaw(
        asm, traj, orientation=orientation, f_cl_d=f_cl_d, e_F0=e_F0, k_p=k_p, k_v=25.0, k_f=[10.0] * e_F0.size, **kw
    )


def _context(qp, asm, q0, t, rng, scale=1.0):
    q = pin.integrate(asm.model, q0, rng.normal(scale=0.05, size=asm.nv))
    v = rng.normal(scale=0.3, size=asm.nv)
    w = {a.name: scale * rng.normal(scale=5.0, size=3 if asm.planar else 6) for a in asm.arms}
    sf = {"contact0": float(rng.uniform(5.0, 15.0))} if asm.contacts else None
    return qp.evaluate(q, v, t, surface_forces=sf, grasp_wrenches=w)


def _same(a, b, tol=1e-12):
    for x, y in zip(a, b, strict=True):
        if isinstance(x, np.ndarray):
            np.testing.assert_allclose(x, y, rtol=tol, atol=tol)
        else:
            assert x == y


@pytest.mark.parametrize("name", SCENES)
@pytest.mark.parametrize("metric", ["pinv", "inertia"])
def test_the_fused_step_is_the_general_path(name, metric):
    """Records, demands and the sampled integral equal the general path's, inside and outside the hold window,
    repeated at one t (idempotent); an earlier t raises on both."""
    asm, q0 = SCENES[name]()
    fused, general = _law(asm, q0), _law(asm, q0)
    general._fused = None
    assert fused._fused is not None
    qp = HybridQP(asm, load_sharing=metric)
    qp.context.internal_metric = qp.W_int
    rng = np.random.default_rng(7)
    for t in (0.0, 0.01, 0.1, 0.1, 0.2, 0.5):
        ctx = _context(qp, asm, q0, t, rng)
        a = fused.update(t, ctx, "acceleration")
        b = general.update(t, ctx, "acceleration")
        _same(a.signals, b.signals)
        for k in ("lam", "f_int", "xdd_t", "error", "force_error"):
            x, y = getattr(a, k), getattr(b, k)
            assert (x is None) == (y is None)
            if x is not None:
                np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)
        (ta,), (tb,) = a.tasks, b.tasks
        assert type(ta) is type(tb) and ta.__dict__.keys() == tb.__dict__.keys()
        np.testing.assert_allclose(ta.target, tb.target, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(fused.states.current()["e_F"], general.states.current()["e_F"], rtol=1e-12)
        assert fused.signals() is a.signals
    for law in (fused, general):
        with pytest.raises(ParameterError, match="only move forward"):
            law.update(0.3, ctx, "acceleration")


def test_each_step_has_its_own_arrays():
    """The history keeps every record: a step writes fresh arrays, and the kept integral is a read-only copy."""
    asm, q0 = _table()
    law = _law(asm, q0)
    qp = HybridQP(asm, load_sharing="inertia")
    rng = np.random.default_rng(3)
    a = law.update(0.1, _context(qp, asm, q0, 0.1, rng), "acceleration")
    kept = a.signals.e_t.copy()
    b = law.update(0.2, _context(qp, asm, q0, 0.2, rng), "acceleration")
    np.testing.assert_array_equal(a.signals.e_t, kept)
    assert not np.shares_memory(a.signals.e_t, b.signals.e_t)
    state = law.states.current()["e_F"]
    np.testing.assert_array_equal(state, b.signals.e_force_integral)
    b.signals.e_force_integral[:] = 0.0
    np.testing.assert_array_equal(law.states.current()["e_F"], state)


def test_the_fused_step_is_the_seeds_formulas():
    """x_t = [T^T p; log3 R], e_t, ed_t (Part III section 3.1), F_s re-split as Q^+ Q F + P_W F, f_cl its
    least-squares coordinates in S (eq 28), xdd_t*, F* (eqs 41, 43-44) and S f_cl*, from Pinocchio and NumPy."""
    asm, q0 = _table()
    law = _law(asm, q0)
    qp = HybridQP(asm, load_sharing="inertia")
    W = qp.W_int
    qp.context.internal_metric = W
    rng = np.random.default_rng(5)
    law.update(0.09, _context(qp, asm, q0, 0.09, rng), "acceleration")
    e_prev = law.states.current()["e_F"]
    t = 0.1
    ctx = _context(qp, asm, q0, t, rng)
    d = law.update(t, ctx, "acceleration")
    rec = d.signals
    model, data = asm.model, asm.create_data()
    pin.forwardKinematics(model, data, ctx.q, ctx.v)
    pin.updateFramePlacements(model, data)
    fc, fo = model.getFrameId("contact0"), asm.object_frame
    LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    T = asm.contacts[0].surface.tangent_basis
    p, pdot = data.oMf[fc].translation, pin.getFrameVelocity(model, data, fc, LWA).linear
    R, omega = data.oMf[fo].rotation, pin.getFrameVelocity(model, data, fo, LWA).angular
    R_d = law.task.orientation(t).R
    P = law.task.trajectory(t)
    x_t = np.r_[T.T @ p, pin.log3(R)]
    e_t = np.r_[T.T @ p - P.q, pin.log3(R @ R_d.T)]
    ed_t = np.r_[T.T @ pdot - P.qd, omega]
    np.testing.assert_allclose(rec.x_t, x_t, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(rec.e_t, e_t, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(rec.ed_t, ed_t, rtol=1e-12, atol=1e-13)
    xdd = np.r_[P.qdd, np.zeros(3)] - law.k_v * ed_t - law.k_p * e_t
    np.testing.assert_allclose(rec.xdd_t_star, xdd, rtol=1e-12, atol=1e-12)
    # the wrenches in arm order, re-split in the metric (constraint order for Q)
    geo = law.geometry
    F = np.concatenate([ctx.grasp_wrenches[a] for a in geo.arms])
    r_c = ctx.grasp_offsets
    Q = ctx.grasp_matrix
    Fq = F[geo.to_qp]
    Wi = np.linalg.inv(W)
    QW = Wi @ Q.T @ np.linalg.inv(Q @ Wi @ Q.T)
    Fq = np.linalg.pinv(Q) @ Q @ Fq + (np.eye(Fq.size) - QW @ Q) @ Fq
    F_arm = np.empty_like(F)
    F_arm[geo.to_qp] = Fq
    S = internal_force_basis(r_c[geo.from_constraint], geo.kinds, False)
    f_cl = np.linalg.lstsq(S, F_arm, rcond=None)[0]
    F_cl = np.r_[f_cl, ctx.surface_forces["contact0"]]
    np.testing.assert_allclose(rec.force, F_cl, rtol=1e-10, atol=1e-10)
    F_d = np.r_[law.f_cl_d(t), 8.0]
    e_F = F_cl - F_d
    e_int = e_prev + (t - 0.09) * e_F
    F_star = F_d - law.k_f * e_int
    np.testing.assert_allclose(rec.force_d, F_d, rtol=1e-15)
    np.testing.assert_allclose(rec.e_force, e_F, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(rec.e_force_integral, e_int, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(rec.force_star, F_star, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(rec.internal_wrench_star, S @ F_star[:-1], rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(d.f_int, (S @ F_star[:-1])[geo.to_qp], rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(d.lam, F_star[-1:], rtol=1e-12)


def test_what_the_kernel_refuses_takes_the_general_path():
    """A non-finite wrench raises as the general path does; lists and a rank-deficient basis still give its numbers."""
    asm, q0 = _table()
    law, general = _law(asm, q0), _law(asm, q0)
    general._fused = None
    qp = HybridQP(asm, load_sharing="inertia")
    rng = np.random.default_rng(9)
    ctx = _context(qp, asm, q0, 0.1, rng)
    w = dict(ctx.grasp_wrenches)
    ctx.grasp_wrenches = {**w, "left": np.r_[np.nan, w["left"][1:]]}
    for lw in (law, general):
        with pytest.raises(NonFiniteError):
            lw.update(0.1, ctx, "acceleration")
    assert law.states.time is None
    ctx.grasp_wrenches = {k: list(v) for k, v in w.items()}
    _same(law.update(0.1, ctx, "acceleration").signals, general.update(0.1, ctx, "acceleration").signals)
    # the kernel itself says False (the states untouched) when S^T S is not positive definite
    fu = law._fused
    bound = fu.bind(law, ctx)
    nan_r = np.full_like(ctx.grasp_offsets, np.nan)
    buf, kept = np.empty(fu.size), np.full(law.l, 7.0)
    tr = law.task.trajectory
    args = (fu.ints, fu.consts, law.targets.gains, *bound, nan_r, np.zeros((0, 0)))
    e0 = np.zeros(law.l)
    assert not _cooperative_step(
        0.1, 0.0, 1.0, tr.coefficients, *args, np.zeros((0, 0)), w["left"], w["right"], e0, buf, kept
    )
    np.testing.assert_array_equal(kept, 7.0)


def test_a_planes_tangent_task_rows_are_the_generic_surfaces():
    """SurfaceTangentTask on a Plane (rows kept in the context, no surface point) equals the same plane given as
    a generic CasADi Surface (J_t and its drift at the point, Part II eqs 10-11, 25)."""
    import casadi

    from formulations.surfaces import Surface
    from qphybrid.laws.tangent import SurfaceTangentTask

    asm, q0 = _table()
    plane = asm.contacts[0].surface
    n, T, d = casadi.DM(plane.plane_normal), casadi.DM(plane.tangent_basis), plane.offset
    generic = Surface(lambda p: casadi.dot(n, p) - d, lambda p: casadi.mtimes(T.T, p), name="generic")
    qp = HybridQP(asm)
    rng = np.random.default_rng(1)
    law = _law(asm, q0)
    for t in (0.1, 0.2):
        ctx = _context(qp, asm, q0, t, rng)
        target = rng.normal(size=law.layout.dim)
        rows = [
            SurfaceTangentTask("contact0", s, law.layout, target, hard=True).evaluate(ctx) for s in (plane, generic)
        ]
        np.testing.assert_allclose(rows[0].J, rows[1].J, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(rows[0].b, rows[1].b, rtol=1e-12, atol=1e-12)
        assert rows[0][2:] == rows[1][2:]


def test_sampled_states_keep_takes_the_arrays_as_they_are_and_follows_the_sampled_semantics():
    """``keep`` is ``accept`` without the copy: the next call at a later t advances from the kept arrays (now
    read-only), a repeated t from the same anchor, an earlier t raises."""
    from qphybrid.laws.tasks import SampledStates

    st = SampledStates("law", {"e": np.zeros(2)})
    dt, base = st.base(0.0)
    assert dt is None and np.array_equal(base["e"], [0.0, 0.0])
    first = np.array([1.0, 2.0])
    st.keep(0.0, {"e": first})
    assert not first.flags.writeable
    dt, base = st.base(0.1)
    assert dt == pytest.approx(0.1) and base["e"] is first
    st.keep(0.1, {"e": np.array([3.0, 4.0])})
    dt, base = st.base(0.1)  # the same t again: from the call before it
    assert dt == pytest.approx(0.1) and base["e"] is first
    with pytest.raises(ParameterError, match=r"called at t=0.05 after t=0.1"):
        st.base(0.05)
