"""The Slotine-Li regressor and nominal-parameter models (support for the seed's adaptive laws).

The seed's adaptive laws rest on one structural fact, the linearity of the
dynamics in the physical parameters: seed Part I Property 2,

    ``M(q; Theta) x' + C(q, qd; Theta) x + G(q; Theta) = R(q, qd, x, x') Theta``,

Part II Property 3 (the same in constraint space, ``R_w``) and Part II
eqs 37-41, where the control law (41) uses ``R_r(., ., qd_r, qdd_r) Theta_hat``
with a *reference* velocity ``qd_r`` and acceleration ``qdd_r`` instead of the
measured ones (Slotine & Li, "On the adaptive control of robot manipulators",
IJRR 6(3), 1987).  The Coriolis matrix must be the one with ``M' - 2 C``
skew-symmetric (Part I Property 3), because the Lyapunov argument of the
adaptive laws cancels ``s^T (M' - 2C) s``; the product ``C qd`` alone is not
enough when ``qd_r != qd``.

Parameters
----------
``Theta`` stacks, for every joint ``j = 1 .. njoints - 1`` of a Pinocchio
model, the 10 dynamic parameters of the body it carries, in Pinocchio's order
``model.inertias[j].toDynamicParameters()``::

    [m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]

(``c`` the centre of mass and ``I`` the rotational inertia about the *joint
frame origin*, both in the joint frame).  This is the column order of
``pin.computeJointTorqueRegressor``.  The seed's own two-link parameter vector
``Theta = [l1, l2, m1, m2]`` (Part I section 5) is not linear in the lengths;
the 10-per-body vector is the standard linear parameterization of which the
seed's Remark to Property 2 says it "may not be unique".

Construction of the regressor
-----------------------------
Pinocchio's ``computeCoriolisMatrix`` builds ``C`` as a sum over bodies ``k``
(world frame, ``J_k`` the body Jacobian, ``J_k'`` its time derivative,
``v_k = J_k qd``)::

    C = sum_k J_k^T (I_k J_k' + B_k(v_k) J_k),
    B_k(v) u = 1/2 [v x* (I_k u) - I_k (v x u) + u x* (I_k v)].

Every term is linear in ``I_k`` alone, so with ``u_k = J_k qd_r`` and
``w_k = J_k qdd_r + J_k' qd_r - g - 1/2 v_k x u_k``::

    M qdd_r + C qd_r + G = sum_k J_k^T [ I_k w_k + 1/2 (v_k x* I_k u_k + u_k x* I_k v_k) ].

Expressed in the joint frame (where the parameters live) the bracket is
``L(w) + 1/2 (v x* L(u) + u x* L(v))`` applied to ``theta_k``, with ``L(x)``
the 6 x 10 matrix of ``theta -> I(theta) x``.  :class:`SlotineLiRegressor`
evaluates this body by body in one compiled kernel (:func:`formulations.jit.kernel`):
one Pinocchio call (``computeCoriolisMatrix``, for ``J``, ``J'`` and the placements,
exactly the quantities Pinocchio's own ``C`` is made of), the placements' action
matrices, and loops; there is no per-parameter loop and no second model.  The result
equals Pinocchio's ``M qdd_r + C qd_r + G`` to round-off (about 1e-14) for any
joint type, free-flyers included (mimic joints excepted: ``computeCoriolisMatrix``
rejects them).  Caveat, inherited from Pinocchio: for a joint whose motion
subspace depends on ``q`` (``JointModelSphericalZYX``), ``computeCoriolisMatrix``
omits the joint's bias acceleration, so there ``C qd + G != nonLinearEffects``
and ``Y(q, qd, qd, qdd) theta != rnea``; use the quaternion ``JointModelSpherical``
or the free-flyer for exact Slotine-Li passivity.  The cost is ``O(nb * nv)`` per call
(``nb`` bodies); most of a call is reading the ``nb`` placements from Pinocchio
(about 2 us each) and validating the inputs (``checked=True`` skips it)
(``computeJointTorqueRegressor`` alone takes 3 us and 7 us for ``spatial_arm(7)``
and two 7-DoF arms plus a free-flying box;
the column-by-column construction by linearity, one model per parameter,
takes 2.8 ms and 11 ms).  :func:`slotine_li_regressor` adds the model copy
(about 3x the call): build one :class:`SlotineLiRegressor` per control loop.

Nominal models
--------------
The seed's ``Theta_0`` (Part I section 5) is a model with wrong masses:
:func:`nominal_model` scales the masses (and, consistently, ``m c`` and ``I``)
globally or per body; :func:`with_parameters` builds a model from any
physically consistent ``Theta`` (e.g. an adaptive estimate ``Theta_hat``).
All functions here work on copies: the caller's model is never modified.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import cast

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from formulations._checks import as_vector, positive
from formulations.errors import NotSPDError, ParameterError, UnknownNameError
from formulations.jit import kernel

N_BODY_PARAMETERS = 10
_Vectors = tuple[NDArray[np.float64], ...]
PARAMETER_NAMES = ("m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_yy", "I_xz", "I_yz", "I_zz")


# --------------------------------------------------------------------------------------------------
# Compiled spatial algebra (the per-call path)
# --------------------------------------------------------------------------------------------------


@kernel
def _force_cross(x: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    """``out = x x*``, the force cross product ``[[skew(w), 0], [skew(lin), skew(w)]]`` of ``x = [lin; w]``."""
    out[:, :] = 0.0
    for b in range(2):  # skew(w) on both diagonal blocks
        o = 3 * b
        out[o + 0, o + 1] = -x[5]
        out[o + 0, o + 2] = x[4]
        out[o + 1, o + 0] = x[5]
        out[o + 1, o + 2] = -x[3]
        out[o + 2, o + 0] = -x[4]
        out[o + 2, o + 1] = x[3]
    out[3, 1] = -x[2]
    out[3, 2] = x[1]
    out[4, 0] = x[2]
    out[4, 2] = -x[0]
    out[5, 0] = -x[1]
    out[5, 1] = x[0]


@kernel
def _inertia_map(x: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    """``out = L(x)``, the 6 x 10 matrix with ``L(x) theta = I(theta) x``.

    ``f_lin = m x_lin - (m c) x x_ang``, ``f_ang = (m c) x x_lin + I_O x_ang``, with ``theta =
    [m, mc_x, mc_y, mc_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]``.
    """
    out[:, :] = 0.0
    for i in range(3):
        out[i, 0] = x[i]
    # -(mc) x ang = skew(ang) mc (rows 0-2, columns 1-3)
    out[0, 2] = -x[5]
    out[0, 3] = x[4]
    out[1, 1] = x[5]
    out[1, 3] = -x[3]
    out[2, 1] = -x[4]
    out[2, 2] = x[3]
    # (mc) x lin = -skew(lin) mc (rows 3-5, columns 1-3)
    out[3, 2] = x[2]
    out[3, 3] = -x[1]
    out[4, 1] = -x[2]
    out[4, 3] = x[0]
    out[5, 1] = x[1]
    out[5, 2] = -x[0]
    # I_O ang, I_O stored as [xx, xy, yy, xz, yz, zz] in columns 4..9
    out[3, 4], out[3, 5], out[3, 7] = x[3], x[4], x[5]
    out[4, 5], out[4, 6], out[4, 8] = x[3], x[4], x[5]
    out[5, 7], out[5, 8], out[5, 9] = x[3], x[4], x[5]


@kernel
def _regressor_columns(
    J: NDArray[np.float64],
    dJ: NDArray[np.float64],
    support: NDArray[np.float64],
    X_inv: NDArray[np.float64],
    gravity: NDArray[np.float64],
    qd: NDArray[np.float64],
    qd_r: NDArray[np.float64],
    qdd_r: NDArray[np.float64],
) -> NDArray[np.float64]:
    """``Y`` of the module notes, body by body (compiled): ``Y_k = J_k^T [L(w) + 1/2 (v x* L(u) + u x* L(v))]``.

    ``J, dJ`` Pinocchio's world Jacobian and its rate (6 x nv), ``support[k]`` 1 on the joints that move
    body ``k``, ``X_inv[k]`` the action matrix from world to joint ``k``'s frame, ``gravity`` the spatial
    gravity.  In the joint frame: ``v = J_k qd``, ``u = J_k qd_r``, ``w = J_k qdd_r + J_k' qd_r - g - 1/2 v x u``.
    """
    nb = support.shape[0]
    nv = J.shape[1]
    Y = np.zeros((nv, N_BODY_PARAMETERS * nb))
    Jk = np.empty((6, nv))
    Jl = np.empty((6, nv))
    world = np.empty((3, 6))  # v, u, a in the world frame
    local = np.empty((3, 6))
    crf_v = np.empty((6, 6))
    crf_u = np.empty((6, 6))
    L_w = np.empty((6, N_BODY_PARAMETERS))
    L_u = np.empty((6, N_BODY_PARAMETERS))
    L_v = np.empty((6, N_BODY_PARAMETERS))
    R = np.empty((6, N_BODY_PARAMETERS))
    w = np.empty(6)
    for k in range(nb):
        for r in range(6):
            v_r = 0.0
            u_r = 0.0
            a_r = -gravity[r]
            for j in range(nv):
                s = support[k, j]
                Jk[r, j] = J[r, j] * s
                v_r += Jk[r, j] * qd[j]
                u_r += Jk[r, j] * qd_r[j]
                a_r += Jk[r, j] * qdd_r[j] + dJ[r, j] * s * qd_r[j]
            world[0, r] = v_r
            world[1, r] = u_r
            world[2, r] = a_r
        X = X_inv[k]
        for r in range(6):
            for j in range(nv):
                acc = 0.0
                for c in range(6):
                    acc += X[r, c] * Jk[c, j]
                Jl[r, j] = acc
            for i in range(3):
                acc = 0.0
                for c in range(6):
                    acc += X[r, c] * world[i, c]
                local[i, r] = acc
        _force_cross(local[0], crf_v)
        _force_cross(local[1], crf_u)
        for r in range(6):  # v x u = -(v x*)^T u
            acc = 0.0
            for c in range(6):
                acc += crf_v[c, r] * local[1, c]
            w[r] = local[2, r] + 0.5 * acc
        _inertia_map(w, L_w)
        _inertia_map(local[1], L_u)
        _inertia_map(local[0], L_v)
        for r in range(6):
            for p in range(N_BODY_PARAMETERS):
                acc = 0.0
                for c in range(6):
                    acc += crf_v[r, c] * L_u[c, p] + crf_u[r, c] * L_v[c, p]
                R[r, p] = L_w[r, p] + 0.5 * acc
        o = N_BODY_PARAMETERS * k
        for j in range(nv):
            for p in range(N_BODY_PARAMETERS):
                acc = 0.0
                for r in range(6):
                    acc += Jl[r, j] * R[r, p]
                Y[j, o + p] = acc
    return Y


# --------------------------------------------------------------------------------------------------
# The regressor
# --------------------------------------------------------------------------------------------------


class SlotineLiRegressor:
    """The Slotine-Li regressor ``Y(q, qd, qd_r, qdd_r)`` of a Pinocchio model (seed Part II eq 39a).

    ``Y @ theta == M(q) qdd_r + C(q, qd) qd_r + G(q)`` for every parameter
    vector ``theta`` (see :func:`parameters`), with ``C`` Pinocchio's
    ``computeCoriolisMatrix`` (``M' - 2C`` skew-symmetric, Part I Property 3).
    ``Y`` has shape ``(nv, 10 * (njoints - 1))`` and does not depend on the
    model's inertias, only on its kinematics.

    The constructor copies the model and allocates one private ``pin.Data``
    plus the support masks of the bodies; a call costs one
    ``computeCoriolisMatrix``, one read of each body's placement and one
    compiled kernel.  An instance is not thread-safe (it reuses its data and buffers).
    """

    def __init__(self, model: pin.Model) -> None:
        if not isinstance(model, pin.Model):
            raise ParameterError(f"model must be a pinocchio.Model, got {type(model).__name__}")
        self.model: pin.Model = model.copy()
        self.data: pin.Data = self.model.createData()
        self.nv: int = int(self.model.nv)
        self.nq: int = int(self.model.nq)
        self.nbodies: int = int(self.model.njoints) - 1
        self.nparameters: int = N_BODY_PARAMETERS * self.nbodies
        support = np.zeros((self.nbodies, self.nv))
        for k in range(1, self.model.njoints):
            for j in self.model.supports[k]:
                if j == 0:
                    continue
                joint = self.model.joints[j]
                support[k - 1, joint.idx_v : joint.idx_v + joint.nv] = 1.0
        self._support = support
        self._gravity = np.array(self.model.gravity.vector, dtype=float)
        self._X_inv = np.zeros((self.nbodies, 6, 6))

    def __call__(
        self, q: ArrayLike, qd: ArrayLike, qd_r: ArrayLike, qdd_r: ArrayLike, *, checked: bool = False
    ) -> NDArray[np.float64]:
        """Return ``Y`` with ``Y @ theta = M(q) qdd_r + C(q, qd) qd_r + G(q)``.

        ``checked=True`` says that the four vectors are already finite float arrays of the model's
        sizes (a law that validated them), and skips their validation.
        """
        if checked:
            q_, qd_, qd_r_, qdd_r_ = cast(_Vectors, (q, qd, qd_r, qdd_r))
        else:
            q_, qd_, qd_r_, qdd_r_ = self._inputs(q, qd, qd_r, qdd_r)
        model, data, nv, nb = self.model, self.data, self.nv, self.nbodies
        if nb == 0:
            return np.zeros((nv, 0))
        pin.computeCoriolisMatrix(model, data, q_, qd_)  # fills data.J, data.dJ (world) and data.oMi
        X_inv = self._X_inv
        for k in range(nb):
            X_inv[k] = data.oMi[k + 1].actionInverse
        return _regressor_columns(data.J, data.dJ, self._support, X_inv, self._gravity, qd_, qd_r_, qdd_r_)

    def _inputs(
        self, q: ArrayLike, qd: ArrayLike, qd_r: ArrayLike, qdd_r: ArrayLike
    ) -> tuple[NDArray[np.float64], ...]:
        """The four state vectors as float arrays; typed errors (via ``as_vector``) for bad ones."""
        try:
            vectors = tuple(np.asarray(x, dtype=float) for x in (q, qd, qd_r, qdd_r))
        except (TypeError, ValueError):
            vectors = ()
        sizes = (self.nq, self.nv, self.nv, self.nv)
        if (
            len(vectors) == 4
            and all(x.shape == (n,) for x, n in zip(vectors, sizes, strict=True))
            and np.isfinite(np.concatenate(vectors)).all()
        ):
            return vectors
        names = ("q", "qd", "qd_r", "qdd_r")
        return tuple(as_vector(x, n, name) for x, n, name in zip((q, qd, qd_r, qdd_r), sizes, names, strict=True))

    def torque(
        self, theta: ArrayLike, q: ArrayLike, qd: ArrayLike, qd_r: ArrayLike, qdd_r: ArrayLike
    ) -> NDArray[np.float64]:
        """``Y(q, qd, qd_r, qdd_r) @ theta`` (e.g. the seed's ``R_r Theta_hat`` of Part II eq 41)."""
        return self(q, qd, qd_r, qdd_r) @ as_vector(theta, self.nparameters, "theta")


def slotine_li_regressor(
    model: pin.Model,
    data: pin.Data | None,
    q: ArrayLike,
    qd: ArrayLike,
    qd_r: ArrayLike,
    qdd_r: ArrayLike,
) -> NDArray[np.float64]:
    """``Y`` with ``Y @ parameters(model) == M(q) qdd_r + C(q, qd) qd_r + G(q)``.

    Functional form of :class:`SlotineLiRegressor` (seed Part I Property 2,
    Part II Property 3 and eqs 37-41; Slotine & Li 1987).  ``data`` is accepted
    for symmetry with Pinocchio's API and is not touched (nor is ``model``): the
    work happens on a private copy.  Each call rebuilds the copy, so in a
    control loop build one :class:`SlotineLiRegressor` and call it instead.
    """
    del data  # never written: the regressor works on its own copy of the model
    return SlotineLiRegressor(model)(q, qd, qd_r, qdd_r)


# --------------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------------


def _joint_names(model: pin.Model) -> list[str]:
    return [str(name) for name in model.names][1:]


def parameters(model: pin.Model) -> NDArray[np.float64]:
    """The stacked dynamic parameters ``theta`` (10 per joint, Pinocchio's order; see module docstring)."""
    if model.njoints <= 1:
        return np.zeros(0)
    return np.concatenate(
        [np.asarray(model.inertias[j].toDynamicParameters(), dtype=float) for j in range(1, model.njoints)]
    )


def parameter_names(model: pin.Model) -> list[str]:
    """Labels of the entries of :func:`parameters`, e.g. ``"joint2.mc_x"``."""
    return [f"{joint}.{p}" for joint in _joint_names(model) for p in PARAMETER_NAMES]


def _inertia_from_parameters(pi: NDArray[np.float64], body: str) -> pin.Inertia:
    """A physically consistent ``pin.Inertia`` from 10 dynamic parameters, else ``NotSPDError`` naming ``body``."""
    mass, first = float(pi[0]), pi[1:4]
    xx, xy, yy, xz, yz, zz = pi[4:10]
    I_origin = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]], dtype=float)
    scale = max(1.0, float(np.max(np.abs(pi))))
    if mass < 0.0:
        raise NotSPDError(f"body {body!r}: mass must be >= 0, got m = {mass}")
    if mass == 0.0:
        if np.max(np.abs(first)) > 1e-12 * scale:
            raise NotSPDError(f"body {body!r}: a massless body must have m c = 0, got m c = {first.tolist()}")
        com = np.zeros(3)
        I_com = I_origin
    else:
        com = first / mass
        c_hat = pin.skew(com)
        I_com = I_origin + mass * (c_hat @ c_hat)  # parallel-axis theorem: I_O = I_C - m [c]x^2
        I_com = 0.5 * (I_com + I_com.T)
    lowest = float(np.linalg.eigvalsh(I_com)[0])
    if lowest < -1e-12 * scale:
        raise NotSPDError(
            f"body {body!r}: the rotational inertia about the centre of mass must be positive semi-definite; "
            f"its smallest eigenvalue is {lowest:.3e} (I_com = {I_com.tolist()})"
        )
    return pin.Inertia(mass, com, I_com)


def with_parameters(model: pin.Model, theta: ArrayLike) -> pin.Model:
    """A copy of ``model`` whose bodies carry the dynamic parameters ``theta``.

    ``theta`` has 10 entries per joint (see :func:`parameters`); a wrong length
    raises :class:`ShapeError`.  Each body must be physically consistent: mass
    ``>= 0`` (a massless body has ``m c = 0``) and rotational inertia about its
    centre of mass positive semi-definite, else :class:`NotSPDError` naming the
    body's joint.  (The triangle inequalities of the principal moments, which a
    real mass distribution also satisfies, are not enforced.)  Only
    ``model.inertias`` changes, which is what Pinocchio's dynamics read; frame
    metadata is copied as is.
    """
    nb = int(model.njoints) - 1
    theta_ = as_vector(theta, N_BODY_PARAMETERS * nb, "theta")
    names = _joint_names(model)
    inertias = [
        _inertia_from_parameters(theta_[N_BODY_PARAMETERS * k : N_BODY_PARAMETERS * (k + 1)], names[k])
        for k in range(nb)
    ]
    out = model.copy()
    for k, inertia in enumerate(inertias, start=1):
        out.inertias[k] = inertia
    return out


def _body_joint(model: pin.Model, name: str) -> int:
    """The joint id that carries the body or joint called ``name`` (``UnknownNameError`` otherwise)."""
    if model.existJointName(name) and model.getJointId(name) > 0:
        return int(model.getJointId(name))
    body_frames = [f for f in model.frames if f.type == pin.FrameType.BODY]
    for frame in body_frames:
        if frame.name == name:
            jid = int(frame.parentJoint)
            carried = [f.name for f in body_frames if f.parentJoint == jid]
            if len(carried) > 1:
                raise ParameterError(
                    f"body {name!r} shares joint {model.names[jid]!r} with bodies {carried}; their inertias are "
                    f"lumped in the model, so scale the joint {model.names[jid]!r} instead"
                )
            return jid
    raise UnknownNameError("body or joint", name, _joint_names(model) + [f.name for f in body_frames])


def nominal_model(
    model: pin.Model,
    *,
    mass_scale: float = 1.0,
    body_scales: Mapping[str, float] | None = None,
) -> pin.Model:
    """A nominal model (the seed's ``Theta_0``): a copy with the bodies' masses scaled.

    Scaling a body's mass by ``s`` scales all its 10 dynamic parameters
    (``m``, ``m c`` and ``I``) by ``s``: the centre of mass stays put and the
    mass distribution keeps its shape.  ``mass_scale`` applies to every body;
    ``body_scales`` maps joint names or body (frame) names to extra factors,
    e.g. ``{"joint2": 1.25}``.  Unknown names raise :class:`UnknownNameError`;
    naming the same joint twice (by joint and body name) or a body lumped with
    others into one joint raises :class:`ParameterError`.

    The seed's nominal two-link of Part I section 5, ``Theta_0 = [l1, l2, m1,
    m2] = [1, 1, 1.5, 1.25]`` (50 % and 25 % mass errors on the true
    ``[1, 1, 1, 1]``), is ``planar_two_link(1.0, 1.0, 1.5, 1.25)``, which equals
    ``nominal_model(planar_two_link(), body_scales={"joint1": 1.5, "joint2": 1.25})``
    (point masses: scaling the mass is the whole story).
    """
    scale = positive(mass_scale, "mass_scale")
    factors = np.full(int(model.njoints) - 1, scale)
    seen: dict[int, str] = {}
    for name, value in (body_scales or {}).items():
        jid = _body_joint(model, str(name))
        if jid in seen:
            raise ParameterError(f"body_scales names joint {model.names[jid]!r} twice ({seen[jid]!r} and {name!r})")
        seen[jid] = str(name)
        factors[jid - 1] *= positive(value, f"body_scales[{name!r}]")
    theta = parameters(model).reshape(-1, N_BODY_PARAMETERS) * factors[:, None]
    return with_parameters(model, theta.ravel())


__all__ = [
    "N_BODY_PARAMETERS",
    "PARAMETER_NAMES",
    "SlotineLiRegressor",
    "nominal_model",
    "parameter_names",
    "parameters",
    "slotine_li_regressor",
    "with_parameters",
]
