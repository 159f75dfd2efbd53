"""Joint-space terms and the stacked closure constraints of an assembly.

Seed Part I eq 1 and Part II eq 9a, for any Pinocchio model:
``M(q) qdd + C(q, qd) qd + G(q) = T + J_c^T lambda``.  The constraint part
(Part II eqs 9b, 16; Part III eqs 9, 29-32) is written as one stacked
Jacobian ``J_c`` of the assembly's grasps and rigid surface contacts, with its
drift ``J_c' qd``, so that ``J_c qdd + J_c' qd = 0`` on the manifold.

Sign and units of lambda (``docs/conventions.md``): for a grasp, lambda is the
wrench the arm applies to the object, about the grasp point, world frame,
``[force; torque]`` (``[f_x, f_y, tau_z]`` planar); for a surface, lambda is
the normal force in newtons that the surface applies to the point, along the
unit normal (Part II Remark 2, eq 17).  Hence ``J_c = J_object - J_tool`` for
grasps and ``n^T J_point`` for surfaces, all from ``LOCAL_WORLD_ALIGNED``
frame Jacobians.  The rows themselves come from the one constraint kernel,
:class:`formulations.constraint_kernel.ConstraintKernel`; the functions here add the
input checks and the kinematics pass.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from formulations._checks import as_vector
from formulations.assembly import Assembly
from formulations.constraint_kernel import ConstraintKernel
from formulations.errors import UnknownNameError

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def mass_matrix(model: pin.Model, data: pin.Data, q: ArrayLike) -> NDArray[np.float64]:
    """The joint-space inertia matrix M(q), symmetric positive definite (Part I Property 1)."""
    q = as_vector(q, model.nq, "q")
    M = pin.crba(model, data, q)
    return np.triu(M) + np.triu(M, 1).T


def coriolis_matrix(model: pin.Model, data: pin.Data, q: ArrayLike, v: ArrayLike) -> NDArray[np.float64]:
    """The Coriolis/centrifugal matrix C(q, qd) with ``M' - 2C`` skew-symmetric (Part I Property 3).

    This is Pinocchio's ``computeCoriolisMatrix``, whose product ``C qd``
    equals the velocity part of ``nonLinearEffects``.
    """
    q = as_vector(q, model.nq, "q")
    v = as_vector(v, model.nv, "v")
    return np.array(pin.computeCoriolisMatrix(model, data, q, v))


def gravity(model: pin.Model, data: pin.Data, q: ArrayLike) -> NDArray[np.float64]:
    """The generalized gravity G(q) (Part I eq 1), so that ``M qdd + C qd + G = T``."""
    return np.array(pin.computeGeneralizedGravity(model, data, as_vector(q, model.nq, "q")))


def nonlinear_effects(model: pin.Model, data: pin.Data, q: ArrayLike, v: ArrayLike) -> NDArray[np.float64]:
    """``h(q, qd) = C(q, qd) qd + G(q)``."""
    q = as_vector(q, model.nq, "q")
    v = as_vector(v, model.nv, "v")
    return np.array(pin.nonLinearEffects(model, data, q, v))


def kinetic_energy(model: pin.Model, data: pin.Data, q: ArrayLike, v: ArrayLike) -> float:
    """``0.5 qd^T M qd``."""
    q = as_vector(q, model.nq, "q")
    v = as_vector(v, model.nv, "v")
    return float(pin.computeKineticEnergy(model, data, q, v))


def potential_energy(model: pin.Model, data: pin.Data, q: ArrayLike) -> float:
    """Gravitational potential energy (zero at the world origin's height)."""
    return float(pin.computePotentialEnergy(model, data, as_vector(q, model.nq, "q")))


def frame_id(model: pin.Model, name: str) -> int:
    """The id of frame ``name``; raises :class:`UnknownNameError` listing the frames otherwise."""
    if not model.existFrame(name):
        raise UnknownNameError("frame", name, [f.name for f in model.frames])
    return int(model.getFrameId(name))


def frame_jacobian(model: pin.Model, data: pin.Data, q: ArrayLike, frame: str) -> NDArray[np.float64]:
    """The 6 x nv Jacobian of frame ``frame``: world-frame twist ``[v_origin; omega]`` (Part II eq 6)."""
    fid = frame_id(model, frame)
    q = as_vector(q, model.nq, "q")
    return np.array(pin.computeFrameJacobian(model, data, q, fid, LWA))


def frame_jacobian_time_variation(
    model: pin.Model, data: pin.Data, q: ArrayLike, v: ArrayLike, frame: str
) -> NDArray[np.float64]:
    """``dJ/dt`` of :func:`frame_jacobian` along velocity ``v`` (the matrix, not just ``J' qd``)."""
    fid = frame_id(model, frame)
    q = as_vector(q, model.nq, "q")
    v = as_vector(v, model.nv, "v")
    pin.computeJointJacobiansTimeVariation(model, data, q, v)
    pin.updateFramePlacements(model, data)
    return np.array(pin.getFrameJacobianTimeVariation(model, data, fid, LWA))


class ConstraintTerms(NamedTuple):
    """The stacked closure constraints at one state: ``J qdd + drift = 0`` on the manifold."""

    J: NDArray[np.float64]  # (n_constraints, nv)
    drift: NDArray[np.float64]  # (n_constraints,) = J'(q, v) v


def _kinematics(assembly: Assembly, data: pin.Data, q: NDArray[np.float64], v: NDArray[np.float64]) -> None:
    model = assembly.model
    pin.computeJointJacobians(model, data, q)
    pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
    pin.updateFramePlacements(model, data)


def constraint_terms(
    assembly: Assembly, data: pin.Data, q: ArrayLike, v: ArrayLike, *, kinematics_done: bool = False
) -> ConstraintTerms:
    """The stacked constraint Jacobian ``J_c`` and drift ``J_c' qd`` (Part II eq 16; Part III eq 32).

    Rows follow :attr:`Assembly.constraint_blocks`: a weld gives 6 rows (3 in
    planar scenes: ``x, y, theta_z``), a point grasp 3 (2), a rigid surface
    contact 1.  ``drift`` is the exact ``d/dt(J_c(q)) v`` at fixed ``v``:
    classical frame accelerations at ``qdd = 0`` for grasps, plus the
    surface curvature term for contacts.  With ``kinematics_done`` the caller
    promises that ``computeJointJacobians`` and ``forwardKinematics(q, v, 0)``
    and ``updateFramePlacements`` were just run on ``data``.
    """
    q = as_vector(q, assembly.nq, "q")
    v = as_vector(v, assembly.nv, "v")
    if not kinematics_done:
        _kinematics(assembly, data, q, v)
    kernel = ConstraintKernel(assembly, data=data)
    J = np.zeros((assembly.n_constraints, assembly.nv))
    drift = np.zeros(assembly.n_constraints)
    kernel.rows(J, None)
    kernel.drift(drift)
    return ConstraintTerms(J, drift)


def constraint_jacobian(assembly: Assembly, data: pin.Data, q: ArrayLike) -> NDArray[np.float64]:
    """The stacked constraint Jacobian ``J_c(q)`` alone (see :func:`constraint_terms`)."""
    q = as_vector(q, assembly.nq, "q")
    pin.computeJointJacobians(assembly.model, data, q)
    J = np.zeros((assembly.n_constraints, assembly.nv))
    ConstraintKernel(assembly, data=data).rows(J, None)
    return J


def constraint_residual(assembly: Assembly, data: pin.Data, q: ArrayLike) -> NDArray[np.float64]:
    """The position-level residual ``Phi(q)``, zero on the manifold, with ``dPhi/dt = J_c qd`` there.

    Welds: ``[p_grasp - p_tool; R_tool log3(R_tool^T R_grasp)]`` (world
    frame); point grasps: ``p_grasp - p_tool``; surfaces: ``phi(p)/|grad phi|``
    (the signed distance to first order, Part II eq 15).
    """
    q = as_vector(q, assembly.nq, "q")
    pin.forwardKinematics(assembly.model, data, q)
    out = np.zeros(assembly.n_constraints)
    ConstraintKernel(assembly, data=data).residual(out)
    return out
