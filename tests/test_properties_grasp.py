"""Property-based tests of the grasp matrix and ``distribute`` (seed Part III eqs 8, 9, 15, 28).

Every reference is computed here from first principles, not through ``formulations.grasp``:

- the resultant about the CoM of forces ``f_i`` at ``r_i`` and moments ``tau_i``, with ``np.cross``;
- the grasp-point twist of a rigid body, ``v_i = v_o + omega x r_i``;
- each metric as the KKT system of ``min F^T A F`` subject to ``Q F = F_o`` (``A = I`` for
  ``"pinv"``, ``M^-1`` for ``"inertia"``, ``W`` for ``"weighted"``), solved with ``np.linalg.solve``.
"""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from formulations.grasp import distribute, grasp_matrix, internal_force, null_space, virtual_inertia

SETTINGS = settings(max_examples=40, deadline=None)
coords = st.floats(-1.0, 1.0, allow_nan=False, width=64)


@st.composite
def grasps(draw: st.DrawFn, planar: bool | None = None) -> tuple[np.ndarray, list[str]]:
    """Offsets ``r_i`` (2 to 4 grasps, at least one weld) and kinds, well spread (no near-collinear pair)."""
    dim = draw(st.sampled_from([2, 3])) if planar is None else (2 if planar else 3)
    v = draw(st.integers(2, 4))
    r = draw(arrays(np.float64, (v, dim), elements=coords))
    kinds = draw(st.lists(st.sampled_from(["weld", "point"]), min_size=v, max_size=v))
    assume("weld" in kinds)
    gaps = [np.linalg.norm(r[i] - r[j]) for i in range(v) for j in range(i)]
    # grasps 5 cm apart at least, and not all at the CoM (the virtual inertia's length scale is |r|)
    assume(min(gaps) > 0.05 and float(np.mean(np.sum(r * r, axis=1))) > 1e-2)
    return r, kinds


def block_sizes(kinds: list[str], dim: int) -> list[int]:
    return [(6 if k == "weld" else 3) if dim == 3 else (3 if k == "weld" else 2) for k in kinds]


def resultant(r: np.ndarray, F: np.ndarray, kinds: list[str]) -> np.ndarray:
    """``[sum f_i; sum (r_i x f_i + tau_i)]`` (planar: ``[f_x, f_y, sum (r x f)_z + tau_z]``)."""
    dim = r.shape[1]
    out = np.zeros(6 if dim == 3 else 3)
    col = 0
    for ri, n in zip(r, block_sizes(kinds, dim), strict=True):
        if dim == 3:
            f = F[col : col + 3]
            out[:3] += f
            out[3:] += np.cross(ri, f) + (F[col + 3 : col + 6] if n == 6 else 0.0)
        else:
            f = F[col : col + 2]
            out[:2] += f
            out[2] += ri[0] * f[1] - ri[1] * f[0] + (F[col + 2] if n == 3 else 0.0)
        col += n
    return out


def grasp_twists(r: np.ndarray, twist: np.ndarray, kinds: list[str]) -> np.ndarray:
    """The stacked grasp-point twists of a rigid body moving with ``twist`` (only the linear part at a point grasp)."""
    dim = r.shape[1]
    out = []
    for ri, n in zip(r, block_sizes(kinds, dim), strict=True):
        if dim == 3:
            v, w = twist[:3], twist[3:]
            lin = v + np.cross(w, ri)
            out.append(np.concatenate([lin, w]) if n == 6 else lin)
        else:
            lin = twist[:2] + twist[2] * np.array([-ri[1], ri[0]])
            out.append(np.concatenate([lin, [twist[2]]]) if n == 3 else lin)
    return np.concatenate(out)


def kkt_minimizer(Q: np.ndarray, A: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``argmin F^T A F`` s.t. ``Q F = w`` from ``[[2A, Q^T], [Q, 0]] [F; mu] = [0; w]``."""
    n, k = Q.shape[1], Q.shape[0]
    K = np.block([[2.0 * A, Q.T], [Q, np.zeros((k, k))]])
    return np.linalg.solve(K, np.concatenate([np.zeros(n), w]))[:n]


def well_conditioned(Q: np.ndarray) -> bool:
    s = np.linalg.svd(Q, compute_uv=False)
    return bool(s[-1] > 1e-3 * s[0])


@SETTINGS
@given(g=grasps(), twist=arrays(np.float64, 6, elements=coords), F=arrays(np.float64, 24, elements=coords))
def test_grasp_matrix_maps_wrenches_to_the_resultant_and_its_transpose_twists_to_grasp_points(g, twist, F):
    r, kinds = g
    Q = grasp_matrix(r, kinds)
    n = Q.shape[1]
    k = Q.shape[0]
    np.testing.assert_allclose(Q @ F[:n], resultant(r, F[:n], kinds), atol=1e-12)
    np.testing.assert_allclose(Q.T @ twist[:k], grasp_twists(r, twist[:k], kinds), atol=1e-12)
    # virtual work: the resultant's power equals the sum of the grasp wrenches' powers
    assert abs((Q @ F[:n]) @ twist[:k] - F[:n] @ grasp_twists(r, twist[:k], kinds)) < 1e-10


@SETTINGS
@given(
    g=grasps(),
    w=arrays(np.float64, 6, elements=st.floats(-50.0, 50.0)),
    masses=arrays(np.float64, 4, elements=st.floats(0.2, 5.0)),
    metric=st.sampled_from(["pinv", "inertia", "weighted"]),
    seed=st.integers(0, 2**16),
)
def test_distribute_is_the_minimizer_of_its_metric(g, w, masses, metric, seed):
    r, kinds = g
    Q = grasp_matrix(r, kinds)
    assume(well_conditioned(Q))
    k, n = Q.shape
    wo = w[:k]
    kw: dict[str, np.ndarray] = {}
    if metric == "pinv":
        A = np.eye(n)
    elif metric == "inertia":
        M = virtual_inertia(r, masses[: len(kinds)], kinds=kinds)
        kw, A = {"M": M}, np.linalg.inv(M)
    else:
        B = np.random.default_rng(seed).normal(size=(n, n))
        W = B @ B.T + n * np.eye(n)
        kw, A = {"W": W}, W
    F = distribute(wo, Q, metric, **kw)
    scale = 1.0 + float(np.abs(wo).max())
    np.testing.assert_allclose(resultant(r, F, kinds), wo, atol=1e-9 * scale)
    np.testing.assert_allclose(F, kkt_minimizer(Q, A, wo), atol=1e-7 * scale)
    # its own split has no internal part; a null-space wrench is all internal
    np.testing.assert_allclose(internal_force(F, Q, metric, **kw), 0.0, atol=1e-8 * scale)
    S = null_space(Q)
    Sf = S @ np.random.default_rng(seed + 1).normal(size=S.shape[1])
    np.testing.assert_allclose(internal_force(F + Sf, Q, metric, **kw), Sf, atol=1e-8 * scale)


@SETTINGS
@given(
    g=grasps(planar=False),
    w=arrays(np.float64, 6, elements=st.floats(-20.0, 20.0)),
    unit=st.sampled_from([0.01, 0.001, 10.0]),
    angles=arrays(np.float64, 3, elements=st.floats(-np.pi, np.pi)),
)
def test_inertia_is_unit_invariant_and_rotates_with_the_scene(g, w, unit, angles):
    from scipy.spatial.transform import Rotation

    r, kinds = g
    Q = grasp_matrix(r, kinds)
    assume(well_conditioned(Q))
    F = distribute(w, Q, "inertia", M=virtual_inertia(r, 1.0, kinds=kinds))
    # the same problem written in another length unit: offsets / unit, forces / unit, moments / unit^2
    # (mass units kept, so a force kg m/s^2 is 1/unit kg unit/s^2)
    w_u = np.concatenate([w[:3] / unit, w[3:] / unit**2])
    F_u = distribute(w_u, grasp_matrix(r / unit, kinds), "inertia", M=virtual_inertia(r / unit, 1.0, kinds=kinds))
    col = 0
    for n in block_sizes(kinds, 3):
        np.testing.assert_allclose(F_u[col : col + 3] * unit, F[col : col + 3], atol=1e-8 * (1 + np.abs(w).max()))
        if n == 6:
            np.testing.assert_allclose(
                F_u[col + 3 : col + 6] * unit**2, F[col + 3 : col + 6], atol=1e-8 * (1 + np.abs(w).max())
            )
        col += n
    # rotating the scene rotates every force and moment
    R = Rotation.from_euler("xyz", angles).as_matrix()
    rr = r @ R.T
    F_r = distribute(
        np.concatenate([R @ w[:3], R @ w[3:]]),
        grasp_matrix(rr, kinds),
        "inertia",
        M=virtual_inertia(rr, 1.0, kinds=kinds),
    )
    col = 0
    for n in block_sizes(kinds, 3):
        for part in range(n // 3):
            s = slice(col + 3 * part, col + 3 * part + 3)
            np.testing.assert_allclose(F_r[s], R @ F[s], atol=1e-8 * (1 + np.abs(w).max()))
        col += n
