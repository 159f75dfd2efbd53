"""Projection of a state back onto the constraint manifold ``Phi(q) = 0``, ``J_c(q) v = 0``, in the metric ``M(q)``.

``q`` by Gauss-Newton on ``Phi(q) = 0`` with the minimum-norm step in the
kinetic-energy metric ``M(q)``, ``dq = -M^-1 J_c^T (J_c M^-1 J_c^T)^-1 Phi``,
applied with ``pin.integrate``, until ``|Phi|_inf <= tol``; then ``v`` by the
``M``-weighted projection ``v+ = v - M^-1 J_c^T (J_c M^-1 J_c^T)^-1 J_c v`` when
``|J_c v|_2 > tol``.  The ``M`` metric is unit-invariant (it does not mix metres
of the free-flyer with radians of the joints as a Euclidean projection does) and
physical: the velocity correction is the one a constraint impulse ``J_c^T p``
would make, the one that removes the least kinetic energy.

Both start from the :class:`sim.kkt.Evaluation` at the configuration (``M``, whose
factor they make when they move, and ``J_c``, :meth:`sim.kkt.KKT.evaluate_position`), which the position
projection keeps current as it moves ``q``; the velocity-dependent terms are
evaluated after both (:meth:`sim.kkt.KKT.evaluate_velocity`).  The usual case costs only the checks: after an
RK4 step ``|Phi|_inf`` is about 1e-14, which the cheap certificate
:meth:`formulations.constraint_kernel.ConstraintKernel.residual_within` confirms without the exact
residual, and ``|J_c v|`` is as small.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from scipy.linalg.blas import ddot, dtrsv

from sim.kkt import KKT, Evaluation
from sim.numerics import FloatArray, first_bad


def project_position(
    kkt: KKT, E: Evaluation, q: FloatArray, *, tol: float, max_iter: int, have_phi: bool = False
) -> FloatArray:
    """Gauss-Newton on ``Phi(q) = 0`` from ``q``, ``E`` holding :meth:`sim.kkt.KKT.evaluate_position` at ``q``
    (and on return at the new ``q``); returns the new ``q``.

    ``E.phi`` is ``Phi(q)`` when ``have_phi``; otherwise the certificate is
    tried first and ``Phi`` is computed only when it cannot tell ``|Phi|_inf <=
    tol``.  Raises :class:`sim.numerics.UnstableError` (quantity ``"Phi"``) when
    it does not converge in ``max_iter`` iterations or meets a non-finite residual.
    """
    phi = E.phi
    if not have_phi:
        if kkt.residual_within(tol):
            return q
        kkt.residual(phi)
    tol2 = tol * tol
    iters = 0
    while float(phi @ phi) > tol2:  # |Phi|_2 <= tol implies |Phi|_inf <= tol; else check exactly
        err = float(np.max(np.abs(phi)))
        if err <= tol:
            break
        if iters >= max_iter or not math.isfinite(err):
            index = int(np.argmax(np.abs(phi))) if math.isfinite(err) else first_bad(phi)
            raise kkt.guard.fail(
                "Phi",
                index,
                f"the projection onto the constraints did not reach |Phi|_inf <= {tol:.1e} in {iters} Gauss-Newton "
                f"iterations (it stopped at {err:.3e})",
            )
        c = kkt.factor(E)
        Y, cs = kkt.schur(c, E.J)
        q = pin.integrate(kkt.model, q, -dtrsv(c, Y @ kkt.schur_solve(cs, phi), 1, 0, 1, 1))  # L^-T: lower, trans
        kkt.evaluate_position(E, q, with_phi=True)
        iters += 1
    return q


def project_velocity(kkt: KKT, E: Evaluation, v: FloatArray, *, tol: float) -> FloatArray:
    """The ``M``-weighted projection of ``v`` onto ``J_c v = 0`` when ``|J_c v|_2 > tol``; returns ``v``.

    ``E`` holds (at least) :meth:`sim.kkt.KKT.evaluate_position` at the configuration.
    """
    Jv = E.J @ v
    if ddot(Jv, Jv) > tol * tol:
        c = kkt.factor(E)
        Y, cs = kkt.schur(c, E.J)
        v = v - dtrsv(c, Y @ kkt.schur_solve(cs, Jv), 1, 0, 1, 1)  # L^-T: lower, trans
    return v


__all__ = ["project_position", "project_velocity"]
