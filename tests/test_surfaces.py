"""Constraint surfaces (seed Part II eqs 7, 8, 11, 12a, 17-20), each against an independent reference.

References: central finite differences of ``value`` / ``tangent_coordinates`` along lines and
curves, closed forms (plane, sphere curvature |v|^2 / r), and the generic CasADi path
against the numpy fast path of :class:`Plane`.
"""

from __future__ import annotations

import pickle

import casadi
import numpy as np
import pytest

from formulations.errors import NonFiniteError, ParameterError, QPHybridError, ShapeError, SurfaceNormalError
from formulations.surfaces import NoTangentMapError, Plane, Sphere, Surface, SurfacePoint, wall_x

RNG_SEED = 20240611


def paraboloid() -> Surface:
    """z - 0.1 (x^2 + y^2), tangent coordinates (x, y): curved, NOT orthogonal away from the axis."""
    return Surface(
        lambda p: p[2] - 0.1 * (p[0] ** 2 + p[1] ** 2),
        lambda p: casadi.vertcat(p[0], p[1]),
        name="paraboloid",
    )


def wavy() -> Surface:
    """A genuinely nonlinear surface with a nonlinear tangent map (exercises every Hessian term)."""
    return Surface(
        lambda p: p[2] - 0.3 * casadi.sin(p[0]) * casadi.cos(2 * p[1]) + 0.05 * p[0] * p[2] ** 2,
        lambda p: [p[0] + 0.2 * p[1] ** 2, casadi.sin(p[1]) + 0.1 * p[0] * p[2]],
        name="wavy",
    )


def sphere() -> Sphere:
    return Sphere(center=[0.3, -0.2, 0.5], radius=0.7)


def curved_surfaces() -> list[Surface]:
    return [paraboloid(), wavy(), sphere(), Sphere(center=[0.1, 0.2, 0.0], radius=1.3, inside=True)]


def random_points(n: int, rng: np.random.Generator) -> np.ndarray:
    # away from the sphere centres and the polar axes of the spherical angles
    return rng.uniform(-1.5, 1.5, size=(n, 3)) + np.array([1.9, 1.7, 0.0])


# ----------------------------------------------------------------- finite-difference references
def fd_gradient(f, p: np.ndarray, h: float = 1e-6) -> np.ndarray:
    cols = [(np.asarray(f(p + h * e)) - np.asarray(f(p - h * e))) / (2 * h) for e in np.eye(3)]
    return np.stack(cols, axis=-1)


def fd_hessian(f, p: np.ndarray, h: float = 1e-4) -> np.ndarray:
    H = np.empty((3, 3))
    E = np.eye(3)
    for i in range(3):
        for j in range(3):
            ei, ej = h * E[i], h * E[j]
            H[i, j] = (f(p + ei + ej) - f(p + ei - ej) - f(p - ei + ej) + f(p - ei - ej)) / (4 * h * h)
    return H


def fd_second_time_derivative(f, curve, h: float = 1e-4) -> np.ndarray:
    return (np.asarray(f(curve(h))) - 2 * np.asarray(f(curve(0.0))) + np.asarray(f(curve(-h)))) / (h * h)


def project_to_surface(s: Surface, p: np.ndarray) -> np.ndarray:
    """Newton steps along the normal (independent of normal_drift)."""
    for _ in range(50):
        g = s.gradient(p)
        p = p - s.value(p) * g / (g @ g)
        if abs(s.value(p)) < 1e-14:
            break
    return p


# ----------------------------------------------------------------- derivatives
@pytest.mark.parametrize("surface", curved_surfaces(), ids=lambda s: s.name)
def test_gradient_hessian_tangent_jacobian_match_finite_differences(surface: Surface) -> None:
    rng = np.random.default_rng(RNG_SEED)
    for p in random_points(5, rng):
        np.testing.assert_allclose(surface.gradient(p), fd_gradient(surface.value, p), atol=1e-8)
        np.testing.assert_allclose(surface.hessian(p), fd_hessian(surface.value, p), atol=1e-6)
        np.testing.assert_allclose(surface.hessian(p), surface.hessian(p).T, atol=1e-14)
        np.testing.assert_allclose(surface.tangent_jacobian(p), fd_gradient(surface.tangent_coordinates, p), atol=1e-8)
        g = surface.gradient(p)
        np.testing.assert_allclose(surface.normal(p), g / np.linalg.norm(g), atol=1e-15)


@pytest.mark.parametrize("surface", curved_surfaces(), ids=lambda s: s.name)
def test_drifts_match_second_time_derivatives_along_a_curve(surface: Surface) -> None:
    """phi''/|grad| = n^T a + normal_drift and phi_t'' = J_t a + tangent_drift, at any (p, p')."""
    rng = np.random.default_rng(RNG_SEED + 1)
    for p0 in random_points(5, rng):
        v, a = rng.normal(size=3), rng.normal(size=3)

        def curve(t: float, p0=p0, v=v, a=a) -> np.ndarray:
            return p0 + v * t + 0.5 * a * t * t

        sp = surface.evaluate(p0, v)
        gn = np.linalg.norm(sp.gradient)
        phi_dd = fd_second_time_derivative(surface.value, curve)
        np.testing.assert_allclose(phi_dd / gn, sp.normal @ a + sp.normal_drift, atol=2e-5)
        np.testing.assert_allclose(surface.normal_drift(p0, v), sp.normal_drift, atol=1e-15)
        tan_dd = fd_second_time_derivative(surface.tangent_coordinates, curve)
        np.testing.assert_allclose(tan_dd, sp.tangent_jacobian @ a + sp.tangent_drift, atol=2e-5)
        np.testing.assert_allclose(surface.tangent_drift(p0, v), sp.tangent_drift, atol=1e-15)
        # d/dt (J_t(p(t)) p'(t)) = J_t a + tangent_drift
        h = 1e-5
        jtv = [surface.tangent_jacobian(curve(t)) @ (v + a * t) for t in (h, -h)]
        np.testing.assert_allclose((jtv[0] - jtv[1]) / (2 * h), sp.tangent_jacobian @ a + sp.tangent_drift, atol=1e-6)


@pytest.mark.parametrize("surface", curved_surfaces(), ids=lambda s: s.name)
def test_normal_drift_on_the_manifold_is_the_normalized_constraint_acceleration(surface: Surface) -> None:
    """On M_E (phi = 0, n^T p' = 0): d^2/dt^2 [phi/|grad phi|] = d/dt [n^T p'] = n^T a + normal_drift."""
    rng = np.random.default_rng(RNG_SEED + 2)
    for p in random_points(4, rng):
        p0 = project_to_surface(surface, p)
        assert abs(surface.value(p0)) < 1e-12
        n = surface.normal(p0)
        v = rng.normal(size=3)
        v -= (v @ n) * n  # tangent velocity
        a = rng.normal(size=3)

        def curve(t: float, p0=p0, v=v, a=a) -> np.ndarray:
            return p0 + v * t + 0.5 * a * t * t

        def normalized(q: np.ndarray) -> float:
            return surface.value(q) / np.linalg.norm(surface.gradient(q))

        expected = n @ a + surface.normal_drift(p0, v)
        np.testing.assert_allclose(fd_second_time_derivative(normalized, curve), expected, atol=2e-5)
        h = 1e-5
        n_dot_v = [surface.normal(curve(t)) @ (v + a * t) for t in (h, -h)]
        np.testing.assert_allclose((n_dot_v[0] - n_dot_v[1]) / (2 * h), expected, atol=1e-6)


def test_sphere_normal_drift_is_centripetal_curvature() -> None:
    """Closed form: on a sphere of radius r, p'^T H p' / |grad| = |v|^2 / r for tangent v (outside), - for inside."""
    rng = np.random.default_rng(RNG_SEED + 3)
    c, r = np.array([0.3, -0.2, 0.5]), 0.7
    for inside in (False, True):
        s = Sphere(c, r, inside=inside)
        for _ in range(5):
            u = rng.normal(size=3)
            u /= np.linalg.norm(u)
            p = c + r * u
            v = np.cross(u, rng.normal(size=3))
            sp = s.evaluate(p, v)
            sign = -1.0 if inside else 1.0
            assert sp.value == pytest.approx(0.0, abs=1e-14)
            np.testing.assert_allclose(sp.normal, sign * u, atol=1e-14)
            assert sp.normal_drift == pytest.approx(sign * (v @ v) / r, rel=1e-12)
            np.testing.assert_allclose(sp.hessian, sign * (np.eye(3) - np.outer(u, u)) / r, atol=1e-12)


def test_evaluate_matches_individual_methods() -> None:
    s = wavy()
    p, v = np.array([0.4, -0.3, 0.2]), np.array([0.5, 0.1, -0.7])
    sp = s.evaluate(p, v)
    assert isinstance(sp, SurfacePoint)
    assert sp.value == s.value(p)
    np.testing.assert_array_equal(sp.gradient, s.gradient(p))
    np.testing.assert_array_equal(sp.normal, s.normal(p))
    np.testing.assert_array_equal(sp.hessian, s.hessian(p))
    assert sp.normal_drift == s.normal_drift(p, v)
    np.testing.assert_array_equal(sp.tangent, s.tangent_coordinates(p))
    np.testing.assert_array_equal(sp.tangent_jacobian, s.tangent_jacobian(p))
    np.testing.assert_array_equal(sp.tangent_drift, s.tangent_drift(p, v))
    # pdot omitted means zero velocity: no drift
    sp0 = s.evaluate(p)
    assert sp0.normal_drift == 0.0
    np.testing.assert_array_equal(sp0.tangent_drift, np.zeros(2))
    # results are copies, not views of the internal buffer
    s.evaluate(p + 1.0, v)
    assert sp.value == s.value(p)


def test_accepts_casadi_functions_sx_and_mx() -> None:
    ref = wavy()
    for sym in (casadi.SX, casadi.MX):
        q = sym.sym("q", 3)
        phi = casadi.Function(
            "phi", [q], [q[2] - 0.3 * casadi.sin(q[0]) * casadi.cos(2 * q[1]) + 0.05 * q[0] * q[2] ** 2]
        )
        tan = casadi.Function(
            "tan", [q], [casadi.vertcat(q[0] + 0.2 * q[1] ** 2, casadi.sin(q[1]) + 0.1 * q[0] * q[2])]
        )
        s = Surface(phi, tan, name=f"wavy {sym.__name__}")
        p, v = np.array([0.4, -0.3, 0.2]), np.array([0.5, 0.1, -0.7])
        got, want = s.evaluate(p, v), ref.evaluate(p, v)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_allclose(g, w, atol=1e-14)
    # an MX-only map (can not be called on SX) also works
    q = casadi.MX.sym("q", 3)
    s = Surface(lambda p: casadi.Function("f", [q], [casadi.sumsqr(q) - 1.0])(p) * casadi.MX(1.0))
    assert s.function.is_a("MXFunction")
    assert s.value([1.0, 1.0, 1.0]) == pytest.approx(2.0)
    # an SX phi with an MX-only tangent map: both are compiled on one MX symbol
    mixed = Surface(lambda p: p[2], lambda p: casadi.vertcat(p[0], p[1]) * casadi.MX(1.0))
    assert mixed.function.is_a("MXFunction")
    np.testing.assert_allclose(mixed.tangent_jacobian([1.0, 2.0, 3.0]), [[1, 0, 0], [0, 1, 0]])


def test_pickle_round_trip() -> None:
    s = wavy()
    s2 = pickle.loads(pickle.dumps(s))
    p, v = np.array([0.4, -0.3, 0.2]), np.array([0.5, 0.1, -0.7])
    for g, w in zip(s2.evaluate(p, v), s.evaluate(p, v), strict=True):
        np.testing.assert_array_equal(g, w)


# ----------------------------------------------------------------- plane
PLANE_NORMALS = [(0, 0, 1), (0, 0, -3), (1, 0, 0), (0, 1, 0), (1, 2, 3), (-0.3, 0.9, 0.1), (1, 1, 1)]


@pytest.mark.parametrize("normal", PLANE_NORMALS)
def test_plane_fast_path_equals_generic_casadi_surface(normal) -> None:
    plane = Plane(normal, 0.37, stiffness=2.0e3, damping=30.0)
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    T = plane.tangent_basis
    generic = Surface(
        lambda p: casadi.dot(casadi.DM(n), p) - 0.37,
        lambda p: casadi.mtimes(casadi.DM(T).T, p),
        name="generic plane",
        stiffness=2.0e3,
        damping=30.0,
    )
    rng = np.random.default_rng(RNG_SEED + 4)
    for _ in range(5):
        p, v = rng.normal(size=3), rng.normal(size=3)
        fast = plane.evaluate(p, v)
        for ref in (generic.evaluate(p, v), Surface.evaluate(plane, p, v)):
            for f, g in zip(fast, ref, strict=True):
                np.testing.assert_allclose(f, g, atol=1e-12, rtol=0)
        assert plane.value(p) == pytest.approx(generic.value(p), abs=1e-12)
        np.testing.assert_allclose(plane.gradient(p), generic.gradient(p), atol=1e-12)
        np.testing.assert_allclose(plane.normal(p), generic.normal(p), atol=1e-12)
        np.testing.assert_allclose(plane.hessian(p), generic.hessian(p), atol=1e-12)
        assert plane.normal_drift(p, v) == pytest.approx(generic.normal_drift(p, v), abs=1e-12)
        np.testing.assert_allclose(plane.tangent_coordinates(p), generic.tangent_coordinates(p), atol=1e-12)
        np.testing.assert_allclose(plane.tangent_jacobian(p), generic.tangent_jacobian(p), atol=1e-12)
        np.testing.assert_allclose(plane.tangent_drift(p, v), generic.tangent_drift(p, v), atol=1e-12)
        assert plane.penetration(p) == pytest.approx(generic.penetration(p), abs=1e-12)
        assert plane.contact_force(p, v) == pytest.approx(generic.contact_force(p, v), abs=1e-9)
        assert plane.value(p) == pytest.approx(n @ p - 0.37, abs=1e-14)


@pytest.mark.parametrize("normal", PLANE_NORMALS)
def test_plane_default_tangent_basis_is_orthonormal_and_right_handed(normal) -> None:
    plane = Plane(normal, -0.2)
    T, n = plane.tangent_basis, plane.plane_normal
    np.testing.assert_allclose(np.linalg.norm(n), 1.0, atol=1e-15)
    np.testing.assert_allclose(T.T @ T, np.eye(2), atol=1e-14)
    np.testing.assert_allclose(T.T @ n, np.zeros(2), atol=1e-14)
    np.testing.assert_allclose(np.cross(T[:, 0], T[:, 1]), n, atol=1e-14)
    J_phi = np.vstack([n, T.T])  # a rotation matrix (seed Part II, after eq 11)
    np.testing.assert_allclose(J_phi @ J_phi.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(J_phi) == pytest.approx(1.0)
    assert plane.check_orthogonal([0.3, 0.1, -0.4]) <= 1e-14
    # deterministic
    np.testing.assert_array_equal(Plane(normal, 1.0).tangent_basis, T)


def test_floor_default_basis_is_x_y_and_offset_is_signed_distance() -> None:
    floor = Plane((0, 0, 2), 0.5)
    np.testing.assert_allclose(floor.tangent_basis, [[1, 0], [0, 1], [0, 0]], atol=0)
    assert floor.value([3.0, -1.0, 0.5]) == 0.0
    assert floor.value([3.0, -1.0, 0.75]) == pytest.approx(0.25)
    np.testing.assert_allclose(floor.tangent_coordinates([3.0, -1.0, 7.0]), [3.0, -1.0])


def test_wall_x_is_seed_part2_section4_example() -> None:
    a = 0.8
    wall = wall_x(a)  # free space x < a, where the arm's base is
    p = np.array([0.8, 0.35, -0.1])
    sp = wall.evaluate(p, [0.0, 1.0, 0.0])
    assert sp.value == 0.0
    np.testing.assert_array_equal(-sp.gradient, [1.0, 0.0, 0.0])  # seed J_f = d(x - a)/dp = [1, 0]
    np.testing.assert_array_equal(sp.tangent_jacobian[0], [0.0, 1.0, 0.0])  # J_t = [0, 1]
    assert sp.tangent is not None
    assert sp.tangent[0] == 0.35  # x_t = y
    assert wall.penetration([1.0, 0.0, 0.0]) == pytest.approx(1.0 - a)  # seed x_f = x - a
    assert wall.value([0.5, 0.0, 0.0]) == pytest.approx(a - 0.5)  # free space
    assert wall.check_orthogonal(p) == 0.0
    other = wall_x(a, free_side=1)
    np.testing.assert_array_equal(other.gradient(p), [1.0, 0.0, 0.0])
    assert other.check_orthogonal(p) == 0.0
    with pytest.raises(ParameterError, match="free_side must be -1"):
        wall_x(a, free_side=0)


def test_plane_user_basis_validation() -> None:
    Plane((0, 0, 1), 0.0, tangent_basis=[[0, 1], [-1, 0], [0, 0]])  # rotated in-plane basis is fine
    with pytest.raises(ParameterError, match="right-handed") as exc:
        Plane((0, 0, 1), 0.0, tangent_basis=[[0, 1], [1, 0], [0, 0]])
    assert "swap its columns" in str(exc.value)
    with pytest.raises(ParameterError, match="orthonormal"):
        Plane((0, 0, 1), 0.0, tangent_basis=[[2, 0], [0, 1], [0, 0]])
    with pytest.raises(ParameterError, match="orthogonal to the normal"):
        Plane((0, 0, 1), 0.0, tangent_basis=[[1, 0], [0, 0], [0, 1]])
    with pytest.raises(ShapeError, match=r"tangent_basis of plane 'plane' must have shape \(3, 2\)"):
        Plane((0, 0, 1), 0.0, tangent_basis=np.eye(3))


# ----------------------------------------------------------------- orthogonality (eq 12a)
def test_sphere_tangent_map_is_orthogonal_at_random_points() -> None:
    rng = np.random.default_rng(RNG_SEED + 5)
    for s in (sphere(), Sphere([0.0, 0.0, 0.0], 2.0, inside=True)):
        for p in rng.normal(size=(20, 3)) * 2.0:
            assert s.check_orthogonal(p) < 1e-12
            # and J_phi = [n; J_t] has full rank (eq 13)
            sp = s.evaluate(p)
            assert np.linalg.matrix_rank(np.vstack([sp.normal, sp.tangent_jacobian])) == 3


def test_non_orthogonal_tangent_map_fails_check() -> None:
    skewed = Surface(lambda p: p[2], lambda p: casadi.vertcat(p[0] + 0.5 * p[2], p[1]), name="skewed")
    p = [0.1, 0.2, 0.0]
    with pytest.raises(ParameterError, match="not orthogonal") as exc:
        skewed.check_orthogonal(p)
    msg = str(exc.value)
    assert "'skewed'" in msg and "p=[0.1, 0.2, 0.0]" in msg and "residual 4.472e-01" in msg and "12a" in msg
    # the paraboloid's (x, y) map is orthogonal only on its axis
    para = paraboloid()
    assert para.check_orthogonal([0.0, 0.0, 0.0]) == 0.0
    with pytest.raises(ParameterError, match="residual"):
        para.check_orthogonal([1.0, 0.5, 0.125])
    # a tangent map with a vanishing row
    flat = Surface(lambda p: p[2], lambda p: casadi.vertcat(p[0], 0.0 * p[1]), name="flat")
    with pytest.raises(ParameterError, match="vanishing row"):
        flat.check_orthogonal(p)
    # two parallel tangent rows (J_phi singular, eq 13)
    parallel = Surface(lambda p: p[2], lambda p: casadi.vertcat(p[0], 2.0 * p[0]), name="parallel")
    with pytest.raises(ParameterError, match="parallel"):
        parallel.check_orthogonal(p)


# ----------------------------------------------------------------- elastic contact (eq 18)
def test_elastic_force_is_stiffness_times_penetration() -> None:
    k = 5.0e3
    floor = Plane((0, 0, 1), 0.0, stiffness=k)
    ball = Sphere([0.0, 0.0, 0.0], 1.0, stiffness=k)
    assert floor.is_elastic and not floor.is_rigid
    for depth in (1e-4, 2e-3, 0.05):
        assert floor.contact_force([0.2, 0.3, -depth]) == pytest.approx(k * depth, rel=1e-12)
        assert floor.penetration([0.2, 0.3, -depth]) == pytest.approx(depth, rel=1e-12)
        q = np.array([0.6, 0.0, 0.8]) * (1.0 - depth)  # exact depth: phi is a signed distance
        assert ball.contact_force(q) == pytest.approx(k * depth, rel=1e-9)
        assert ball.contact_force(q, np.zeros(3)) == pytest.approx(k * depth, rel=1e-9)
    # out of contact or just touching: no force, even when moving in
    for z in (0.0, 1e-6, 0.3):
        assert floor.contact_force([0.0, 0.0, z], [0.0, 0.0, -5.0]) == 0.0
    assert ball.contact_force([0.0, 2.0, 0.0], [0.0, -1.0, 0.0]) == 0.0


def test_elastic_damping_adds_rate_and_never_pulls() -> None:
    k, c, depth = 2.0e3, 40.0, 0.01
    floor = Plane((0, 0, 1), 0.5, stiffness=k, damping=c)
    p = [0.0, 0.0, 0.5 - depth]
    assert floor.contact_force(p) == pytest.approx(k * depth)
    # pressing in at 0.1 m/s: delta_dot = -n^T p' = 0.1
    assert floor.contact_force(p, [0.3, 0.0, -0.1]) == pytest.approx(k * depth + c * 0.1)
    # leaving slowly: the damper reduces the force
    assert floor.contact_force(p, [0.0, 0.0, 0.2]) == pytest.approx(k * depth - c * 0.2)
    # leaving fast: the damper would pull, the force is clipped at 0
    assert floor.contact_force(p, [0.0, 0.0, 2.0]) == 0.0
    rng = np.random.default_rng(RNG_SEED + 6)
    generic = Sphere([0, 0, 0], 1.0, stiffness=k, damping=c)
    for _ in range(50):
        q, v = rng.normal(size=3), rng.normal(size=3) * 3
        assert floor.contact_force(q, v) >= 0.0
        assert generic.contact_force(q, v) >= 0.0


def test_rigid_surface_has_no_state_force() -> None:
    floor = Plane((0, 0, 1), 0.0)
    assert floor.is_rigid and not floor.is_elastic and floor.stiffness is None
    with pytest.raises(ParameterError, match=r"'plane' is rigid.*Lagrange multiplier.*stiffness="):
        floor.contact_force([0.0, 0.0, -0.1])


# ----------------------------------------------------------------- bad input
def test_zero_normal_plane_raises() -> None:
    with pytest.raises(SurfaceNormalError, match=r"plane 'table' has no defined normal: normal = \[0.0, 0.0, 0.0\]"):
        Plane((0, 0, 0), 1.0, name="table")
    with pytest.raises(ShapeError, match=r"normal of plane 'plane' must have shape \(3,\), got shape \(2,\)"):
        Plane((0, 1), 1.0)
    with pytest.raises(NonFiniteError, match="offset of plane"):
        Plane((0, 0, 1), float("nan"))


def test_vanishing_gradient_raises_naming_the_point() -> None:
    s = Surface(lambda p: casadi.sumsqr(p) - 0.25, name="ball2")
    assert s.value([0.0, 0.0, 0.0]) == -0.25  # the value is fine, the normal is not
    np.testing.assert_array_equal(s.gradient([0.0, 0.0, 0.0]), np.zeros(3))
    for call in (s.normal, s.evaluate, lambda p: s.normal_drift(p, [1.0, 0.0, 0.0])):
        with pytest.raises(SurfaceNormalError, match=r"'ball2' has no defined normal at point p=\[0.0, 0.0, 0.0\]"):
            call([0.0, 0.0, 0.0])
    # a sphere (norm-based phi) at its centre: the gradient is NaN, still a SurfaceNormalError
    with pytest.raises(SurfaceNormalError, match=r"point p=\[0.3, -0.2, 0.5\]"):
        sphere().normal([0.3, -0.2, 0.5])


def test_bad_points_raise_typed_errors() -> None:
    s = paraboloid()
    plane = Plane((0, 0, 1), 0.0)
    for surface in (s, plane):
        with pytest.raises(ShapeError, match=r"point p must have shape \(3,\), got shape \(2,\)"):
            surface.value([1.0, 2.0])
        with pytest.raises(ShapeError, match=r"point p must have shape \(3,\), got shape \(3, 1\)"):
            surface.evaluate(np.zeros((3, 1)))
        with pytest.raises(ShapeError, match="point p must be a real numeric vector, got strings"):
            surface.normal(["a", "b", "c"])
        with pytest.raises(NonFiniteError, match=r"point p contains NaN or inf at indices \[1\]"):
            surface.evaluate([0.0, float("nan"), 0.0])
        with pytest.raises(NonFiniteError, match=r"velocity pdot contains NaN or inf at indices \[2\]"):
            surface.evaluate([0.0, 0.0, 0.0], [0.0, 0.0, np.inf])
        with pytest.raises(ShapeError, match="velocity pdot must have shape"):
            surface.normal_drift([0.0, 0.0, 0.0], [1.0])
    # a phi that is not finite at a point
    root = Surface(lambda p: casadi.sqrt(p[0]) - 1.0, name="root")
    with pytest.raises(NonFiniteError, match=r"phi of surface 'root' is not finite at point p=\[-1.0, 0.0, 0.0\]"):
        root.value([-1.0, 0.0, 0.0])


def test_bad_parameters_raise_typed_errors() -> None:
    with pytest.raises(ParameterError, match=r"stiffness of surface 'plane' must be > 0, got -10.0"):
        Plane((0, 0, 1), 0.0, stiffness=-10.0)
    with pytest.raises(ParameterError, match=r"stiffness of surface 'surface' must be > 0, got 0\.0"):
        Surface(lambda p: p[2], stiffness=0.0)
    with pytest.raises(ParameterError, match=r"damping of surface 'plane' must be >= 0, got -1.0"):
        Plane((0, 0, 1), 0.0, stiffness=1.0, damping=-1.0)
    with pytest.raises(ParameterError, match="needs an elastic surface"):
        Plane((0, 0, 1), 0.0, damping=1.0)
    with pytest.raises(ParameterError, match="radius of sphere 'sphere' must be > 0"):
        Sphere([0, 0, 0], -1.0)
    with pytest.raises(ParameterError, match=r"must be a casadi\.Function or a callable"):
        Surface(3.0)
    with pytest.raises(ShapeError, match="phi of surface 'surface' must return a 1-vector, got shape"):
        Surface(lambda p: p[:2])
    with pytest.raises(ShapeError, match="tangent of surface 'surface' must return a 2-vector"):
        Surface(lambda p: p[2], lambda p: p)
    q = casadi.SX.sym("q", 2)
    with pytest.raises(ShapeError, match="one 3-vector input"):
        Surface(casadi.Function("f", [q], [q[0]]))
    free = casadi.SX.sym("free")
    with pytest.raises(ParameterError, match="not a function of p alone"):
        Surface(lambda p: p[0] - free)
    with pytest.raises(ParameterError, match="could not be evaluated on a casadi symbolic 3-vector"):
        Surface(lambda p: p.no_such_method())
    with pytest.raises(ParameterError, match=r"tol must be > 0"):
        wall_x(0.0).check_orthogonal([0.0, 0.0, 0.0], tol=-1.0)


def test_tangent_methods_without_tangent_map_raise() -> None:
    s = Surface(lambda p: p[2] - 0.1 * p[0] ** 2, name="bare")
    assert not s.has_tangent
    sp = s.evaluate([0.0, 0.0, 0.0], [1.0, 0.0, 0.0])
    assert sp.tangent is None and sp.tangent_jacobian is None and sp.tangent_drift is None
    assert sp.normal_drift == pytest.approx(-0.2)
    calls = [
        lambda: s.tangent_coordinates([0.0, 0.0, 0.0]),
        lambda: s.tangent_jacobian([0.0, 0.0, 0.0]),
        lambda: s.tangent_drift([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
        lambda: s.check_orthogonal([0.0, 0.0, 0.0]),
    ]
    for call in calls:
        with pytest.raises(NoTangentMapError, match=r"surface 'bare' has no artificial-constraint map.*pass tangent="):
            call()
    assert issubclass(NoTangentMapError, ParameterError) and issubclass(NoTangentMapError, QPHybridError)


def test_tangent_singularity_raises_but_normal_row_stays_usable() -> None:
    """On the sphere's polar axis the azimuth has no gradient: tangent terms raise, tangent=False still works."""
    s = Sphere([0.0, 0.0, 0.0], 1.0, name="globe")
    pole = [0.0, 0.0, 1.0]
    for call in (lambda: s.evaluate(pole), lambda: s.tangent_jacobian(pole), lambda: s.check_orthogonal(pole)):
        with pytest.raises(
            NonFiniteError, match=r"J_t of phi_t of surface 'globe' is not finite at point p=\[0.0, 0.0, 1.0\]"
        ):
            call()
    with pytest.raises(NonFiniteError, match="tangent drift"):
        s.tangent_drift(pole, [1.0, 0.0, 0.0])
    sp = s.evaluate(pole, [1.0, 0.0, 0.0], tangent=False)
    assert sp.tangent is None and sp.tangent_jacobian is None
    np.testing.assert_allclose(sp.normal, [0.0, 0.0, 1.0])
    assert sp.normal_drift == pytest.approx(1.0)  # |v|^2 / r
    plane_sp = wall_x(0.0).evaluate([0.0, 0.0, 0.0], tangent=False)
    assert plane_sp.tangent is None and plane_sp.tangent_drift is None


def test_tangent_jacobian_rate_is_the_time_derivative_of_J_t():
    """d/dt J_t(p + t u) by central differences, for a curved surface; zero for a plane."""
    from formulations.surfaces import Plane, Sphere

    sphere = Sphere([0.1, 0.0, -0.2], 0.8)
    p = np.array([0.1, 0.0, -0.2]) + 0.8 * np.array([0.48, 0.6, 0.64])
    u = np.array([0.3, -0.2, 0.1])
    h = 1e-6
    fd = (sphere.tangent_jacobian(p + h * u) - sphere.tangent_jacobian(p - h * u)) / (2 * h)
    np.testing.assert_allclose(sphere.tangent_jacobian_rate(p, u), fd, atol=1e-8)
    np.testing.assert_allclose(sphere.tangent_jacobian_rate(p, u) @ u, sphere.tangent_drift(p, u), atol=1e-12)
    np.testing.assert_array_equal(Plane([0, 0, 1], 0.0).tangent_jacobian_rate(p, u), np.zeros((2, 3)))
