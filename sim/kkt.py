"""The index-1 KKT solve of the constrained dynamics at one state (seed Part II eqs 9a-b with 17-21).

    [ M    -J_c^T ] [ qdd ]   [ S^T tau + F_e - h - S^T (T_u + D qd_a) ]
    [ J_c    0    ] [ lam ] = [ -J_c' qd - 2 kd J_c qd - kp^2 Phi      ]

is solved by a Cholesky factorization ``M = L L^T`` (LAPACK ``dpotrf``) and of the
Schur complement ``J_c M^-1 J_c^T + eps I = Y^T Y + eps I`` with ``Y = L^-1 J_c^T``
(BLAS ``dtrsm``/``dsyrk``), ``eps`` = :data:`SCHUR_REGULARIZATION` times the mean
diagonal of the Schur complement (:meth:`KKT.calibrate`), and one proximal
refinement step, so redundant constraints (duplicated rows, planar closures,
rank-deficient grasps) give the minimum-norm multipliers instead of a crash,
while the non-redundant ones stay exact to round-off.

A solve has two halves.  :meth:`KKT.evaluate` computes everything at ``(q, v)``
that does not depend on the torque (``M``, ``h``, the elastic forces, ``J_c`` and
the constraint right-hand side) into an :class:`Evaluation`,
a set of preallocated buffers; :meth:`KKT.solve` finishes it for one torque.
The plant evaluates at the end of every step, where the projection needs the
same terms, and solves with them at the next step's first RK4 stage.
:meth:`KKT.accel` is both (the other stages).

Both are written for few Python -> C++ calls, since at this size (nv = 20, 12
rows) each call costs more than its arithmetic:

- one kinematics pass set: ``crba`` with ``Convention.WORLD`` (``M``, and the
  world joint Jacobians ``data.J`` and placements ``data.oMi`` that
  ``getFrameJacobian`` reads, so no ``computeJointJacobians``), ``nonLinearEffects``
  and one ``forwardKinematics(q, v, 0)`` for all the classical accelerations
  (the drift);
- ``J_c^T`` and ``b`` are written straight into the columns of one Fortran
  array ``A = [J_c^T | b]``, so one ``dtrsm`` gives ``[Y | z] = L^-1 A`` and one
  ``dsyrk`` gives both the Schur complement ``Y^T Y + eps I`` and ``Y^T z``
  (the drift is preloaded in the matching column of its ``C`` argument);
- ``qdd = L^-T (z + Y lam) = L^-T [Y | z] [lam; 1]``: one product, one ``dtrsv``,
  into the caller's buffer;
- the BLAS and LAPACK wrappers get their options positionally (keywords cost
  f2py about 0.3 us a call).

While the constraint rows are independent (:meth:`KKT.calibrate` checks the Schur
complement's spread; ``direct``), the other stages skip all of that and call
``pin.forwardDynamics`` on ``J_c`` and the drift without regularization
(:meth:`KKT.solve_direct`): one C++ call, equal to the regularized solve to
round-off there.  The first stage takes it too, from the evaluation kept since the
previous step's end (its ``M`` and ``h`` put back into ``data``, the only state the
call reads).  An answer that misses the constraint rows falls back to the
regularized solve.  The factor of ``M`` is made on first use (:meth:`KKT.factor`), so
a step of independent rows whose projection only checks calls no LAPACK routine.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pinocchio as pin
from scipy.linalg.blas import daxpy, dsyrk, dtrsm, dtrsv
from scipy.linalg.lapack import dpotrf, dpotrs

from formulations.constraint_kernel import ConstraintKernel
from formulations.jit import kernel
from sim.contacts import ElasticContacts
from sim.disturbances import Disturbance
from sim.numerics import NONE, NONE2, FloatArray, Guard
from sim.unilateral import UnilateralContacts

#: Relative regularization of the Schur complement J M^-1 J^T (times its mean diagonal).
SCHUR_REGULARIZATION = 1e-10
#: The stages use Pinocchio's unregularized solve while the Schur complement's eigenvalues span less than
#: this ratio at calibration, and while its answer meets the constraint rows to DIRECT_TOLERANCE (relative).
DIRECT_CONDITION = 1e-8
DIRECT_TOLERANCE = 1e-9
WORLD = pin.Convention.WORLD


class Evaluation:
    """The torque-independent terms of the KKT system at one state, in buffers kept between evaluations.

    - ``M``: the joint-space inertia (upper triangle, as ``pin.crba`` leaves it); ``c``: its
      Cholesky factor ``L`` (lower), None until :meth:`KKT.factor` makes it;
    - ``A = [J_c^T | b]`` (column-major): ``J`` (= ``A.T[:nc]``) holds ``J_c``, and
      ``b`` (= ``A.T[nc]``) the right-hand side of a solve;
    - ``C = [[eps I, d], [0, 0]]`` (column-major) with ``d`` (= ``drift``)
      ``J_c' qd + 2 kd J_c qd + kp^2 Phi``, so that ``J_c qdd = -d``;
    - ``h`` the nonlinear effects; ``fe`` (or None), ``f``, ``pen`` the elastic
      contacts' generalized force, magnitudes and penetrations; ``phi`` ``Phi(q)``
      when it was computed;
    - ``ext = [lam; 1]``, with ``lam`` (= ``ext[:nc]``) the multipliers of the last solve.
    """

    __slots__ = ("A", "C", "J", "M", "b", "c", "drift", "ext", "f", "fe", "h", "lam", "pen", "phi", "rows")

    def __init__(self, constraints: ConstraintKernel, nv: int) -> None:
        nc = constraints.nc
        self.A = np.zeros((nv, nc + 1), order="F")
        self.J = self.A.T[:nc]
        self.b = self.A.T[nc]
        self.C = np.zeros((nc + 1, nc + 1), order="F")
        self.drift = self.C[:nc, nc]
        self.ext = np.ones(nc + 1)
        self.lam = self.ext[:nc]
        self.rows = constraints.bind(self.J, self.drift)
        self.M = NONE2
        self.c: FloatArray | None = None
        self.h = NONE
        self.fe: FloatArray | None = None
        self.f = NONE
        self.pen = NONE
        self.phi = np.zeros(nc)


class KKT:
    """The KKT system of one assembly: factorizations, the constrained accelerations and multipliers.

    ``act`` indexes the actuated velocities and ``arm_coordinates(q)`` gives the
    actuated joints' coordinates (one per actuated velocity); ``disturbance``
    (``T_u``) and ``damping`` (``D``, per actuated joint) enter the right-hand
    side; ``kp2 = kp^2`` and ``kd2 = 2 kd`` are the Baumgarte terms.
    """

    def __init__(
        self,
        model: pin.Model,
        data: pin.Data,
        constraints: ConstraintKernel,
        contacts: ElasticContacts,
        guard: Guard,
        *,
        act: slice | np.ndarray,
        arm_coordinates: Callable[[FloatArray], FloatArray],
        disturbance: Disturbance | None,
        damping: FloatArray | None,
        kp2: float,
        kd2: float,
        unilateral: UnilateralContacts | None = None,
    ) -> None:
        self.model, self.data = model, data
        self.constraints, self.contacts, self.guard = constraints, contacts, guard
        self.elastic = bool(contacts)  # fixed with the assembly (a plain attribute on the fast path)
        self.nv = int(model.nv)
        self.nc = constraints.nc
        self.act, self.arm_coordinates = act, arm_coordinates
        self.disturbance, self.damping = disturbance, damping
        self.kp2, self.kd2 = kp2, kd2
        #: the unilateral surface rows; the released ones are masked out of every evaluation (sim.unilateral)
        self.unilateral = unilateral if unilateral is not None else UnilateralContacts.none()
        self.kin = bool(self.nc or contacts)
        self.eps = 0.0
        self.epsI = np.zeros((self.nc, self.nc))
        self.direct = False  # set by calibrate
        self._zero_v = np.zeros(self.nv)
        # what pin.forwardDynamics reads of the state (views: Pinocchio keeps both in place)
        self._data_M, self._data_nle = data.M, data.nle
        self._evaluations: list[Evaluation] = []
        self._stage = self.new_evaluation()  # scratch of accel (a stage keeps none of it)

    def new_evaluation(self) -> Evaluation:
        """A new buffer set for :meth:`evaluate` (its ``eps`` follows :meth:`calibrate`)."""
        E = Evaluation(self.constraints, self.nv)
        E.C[: self.nc, : self.nc] = self.epsI
        self._evaluations.append(E)
        return E

    # ------------------------------------------------------------------ linear algebra
    def mass(self, q: FloatArray) -> FloatArray:
        """``M(q)`` (``pin.crba``, a copy; upper triangle).

        With constraints or contacts ``crba`` runs in ``Convention.WORLD``, which
        also leaves the world joint Jacobians and placements in ``data`` (what
        ``getFrameJacobian`` reads).
        """
        return pin.crba(self.model, self.data, q, WORLD) if self.kin else pin.crba(self.model, self.data, q)

    def factor(self, E: Evaluation) -> FloatArray:
        """The Cholesky factor ``L`` of ``E.M`` (lower), LAPACK ``dpotrf``, made once per evaluation.

        In place on ``E.M`` unless the direct solve may still read it (``direct``).
        """
        c = E.c
        if c is None:
            c, info = dpotrf(E.M.T, 1, 0, 0 if self.direct else 1)  # lower, clean=0, overwrite_a
            if info != 0:
                raise self.guard.fail("M", None, "M is not positive definite")
            E.c = c = np.asarray(c)
        return c

    def schur(self, c: FloatArray, J: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``Y = L^-1 J^T`` (``M = L L^T``) and the Cholesky factor of the Schur complement ``Y^T Y + eps I``."""
        Y = dtrsm(1.0, c, J.T, 0, 1)  # L^-1 J^T with M = L L^T (left, lower)
        Sc = dsyrk(1.0, Y, 1.0, self.epsI, 1)  # upper triangle of Y^T Y + eps I = J M^-1 J^T + eps I (trans)
        cs, info = dpotrf(Sc, 0, 0, 1)  # upper, clean=0, overwrite_a
        if info != 0:
            raise self.guard.fail("lam", None, "the Schur complement is not positive definite")
        return Y, cs

    def schur_solve(self, cs: FloatArray, r: FloatArray) -> FloatArray:
        """``(J M^-1 J^T)^+ r``: the regularized solve plus one proximal refinement step.

        The refinement removes the bias of ``eps`` in every direction where the
        constraints are independent (it leaves ``(eps / sigma)^2``); in the
        redundant directions the result is the minimum-norm one.
        """
        lam = dpotrs(cs, r)[0]
        return np.asarray(daxpy(dpotrs(cs, lam)[0], lam, lam.size, self.eps))  # lam + eps (S + eps I)^-1 lam

    def calibrate(self, q: FloatArray) -> None:
        """Set the Schur regularization ``eps`` from the mean diagonal of ``J M^-1 J^T`` at ``q``."""
        if not self.nc:
            self.eps = 0.0
            self.epsI = np.zeros((0, 0))
            self.direct = False
            return
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, q)
        pin.computeJointJacobians(model, data)
        pin.updateFramePlacements(model, data)
        J = np.zeros((self.nc, self.nv))
        self.constraints.rows(J, None)
        M = np.asarray(pin.crba(model, data, q), dtype=float)
        S = J @ np.linalg.solve(M, J.T)
        scale = float(np.mean(np.diag(S)))
        self.eps = SCHUR_REGULARIZATION * (scale if scale > 0.0 and math.isfinite(scale) else 1.0)
        eig = np.linalg.eigvalsh(0.5 * (S + S.T)) if np.isfinite(S).all() else np.zeros(1)
        # independent rows with margin: the stages may take Pinocchio's unregularized solve (see accel)
        self.direct = bool(eig[0] > DIRECT_CONDITION * eig[-1] > 0.0)
        self.epsI = self.eps * np.eye(self.nc)
        for E in self._evaluations:
            E.C[: self.nc, : self.nc] = self.epsI

    # ------------------------------------------------------------------ the two halves of a solve
    def evaluate(self, E: Evaluation, q: FloatArray, v: FloatArray) -> None:
        """The torque-independent terms at ``(q, v)`` into ``E`` (see :class:`Evaluation`): :meth:`evaluate_position`
        then :meth:`evaluate_velocity`, fused (one loop over the constraints).

        ``Phi(q)`` goes into ``E.phi`` with Baumgarte ``kp > 0``; the kinematics
        in ``data`` are left at ``(q, v)`` (frame Jacobians, placements,
        velocities and accelerations at ``qdd = 0`` readable).  ``M`` is not factored yet
        (:meth:`factor`).
        """
        model, data, guard = self.model, self.data, self.guard
        if guard.checking:
            guard.check("q", q)
            guard.check("v", v)
        # M, and (with constraints) the world joint Jacobians and placements that getFrameJacobian reads
        E.M = pin.crba(model, data, q, WORLD) if self.kin else pin.crba(model, data, q)
        E.c = None
        E.h = pin.nonLinearEffects(model, data, q, v)
        if not self.kin:
            return
        pin.forwardKinematics(model, data, q, v, self._zero_v)  # velocities, accelerations at qdd = 0
        if self.elastic:
            E.fe, E.f, E.pen = self.contacts.forces(guard)
        if not self.nc:
            return
        E.rows.fill()  # J_c into A, the drift into C
        if self.kp2:
            self.constraints.residual(E.phi)
            E.drift += self.kp2 * E.phi
        if self.kd2:
            E.drift += self.kd2 * (E.J @ v)
        if self.unilateral.released.size:
            self.unilateral.mask(E.J, E.drift, E.phi)

    def residual(self, phi: FloatArray) -> None:
        """``Phi(q)`` into ``phi`` (kinematics current), zero on the released unilateral rows."""
        self.constraints.residual(phi)
        if self.unilateral.released.size:
            self.unilateral.mask(None, None, phi)

    def residual_within(self, tol: float) -> bool:
        """The kernel's cheap certificate of ``|Phi|_inf <= tol`` (False, i.e. undecided, while a row is released)."""
        return not self.unilateral.released.size and self.constraints.residual_within(tol)

    def evaluate_position(self, E: Evaluation, q: FloatArray, *, with_phi: bool = False) -> None:
        """The position-dependent terms at ``q`` into ``E``: ``M`` and ``J_c`` (and ``Phi`` with
        ``with_phi``).  :meth:`evaluate_velocity` completes them (what the projection needs in between)."""
        guard = self.guard
        if guard.checking:
            guard.check("q", q)
        E.M = self.mass(q)  # with constraints: also the world joint Jacobians and placements
        E.c = None
        if self.nc:
            E.rows.fill_J()
            if with_phi:
                self.constraints.residual(E.phi)
            if self.unilateral.released.size:
                self.unilateral.mask(E.J, None, E.phi)

    def evaluate_velocity(self, E: Evaluation, q: FloatArray, v: FloatArray) -> None:
        """Complete :meth:`evaluate_position` (at the same ``q``, ``Phi`` in ``E.phi`` if Baumgarte ``kp > 0``):
        ``h``, the elastic forces and the constraint right-hand side at ``(q, v)``."""
        model, data, guard = self.model, self.data, self.guard
        if guard.checking:
            guard.check("v", v)
        E.h = pin.nonLinearEffects(model, data, q, v)
        if not self.kin:
            return
        pin.forwardKinematics(model, data, q, v, self._zero_v)
        if self.elastic:
            E.fe, E.f, E.pen = self.contacts.forces(guard)
        if not self.nc:
            return
        E.rows.fill_drift()
        if self.kp2:
            E.drift += self.kp2 * E.phi
        if self.kd2:
            E.drift += self.kd2 * (E.J @ v)
        if self.unilateral.released.size:
            self.unilateral.mask(None, E.drift, None)

    def solve(
        self, E: Evaluation, t: float, q: FloatArray, v: FloatArray, tau_full: FloatArray, out: FloatArray
    ) -> FloatArray:
        """The torque-dependent half: ``qdd`` into ``out`` (contiguous, size nv) and ``lam`` into ``E.lam``.

        ``E`` must hold :meth:`evaluate` at ``(q, v)`` (``t``, ``q``, ``v`` only
        feed ``T_u`` and the damping); it is not consumed (a solve can be repeated).
        While the rows are independent this is :meth:`solve_direct` with ``E``'s ``M`` and ``h``
        put back into ``data``; the regularized solve when that answer misses the rows.
        """
        if self.direct and not self.guard.checking and not self.unilateral.released.size:
            np.copyto(self._data_M, E.M)
            np.copyto(self._data_nle, E.h)
            if self.solve_direct(E, t, q, v, tau_full, out):
                return out
        return self._solve_regularized(E, t, q, v, tau_full, out)

    def _solve_regularized(
        self, E: Evaluation, t: float, q: FloatArray, v: FloatArray, tau_full: FloatArray, out: FloatArray
    ) -> FloatArray:
        """:meth:`solve` by the regularized Schur-complement solve (the module docstring), always."""
        guard, nc = self.guard, self.nc
        b = E.b
        np.subtract(tau_full, E.h, out=b)
        if E.fe is not None:
            b += E.fe
        if self.disturbance is not None or self.damping is not None:
            self._applied(b, t, q, v)
        if not nc:
            out[:] = b
            qdd = dpotrs(self.factor(E), out, 1, 1)[0]  # lower, overwrite_b
        else:
            c = self.factor(E)
            X = dtrsm(1.0, c, E.A, 0, 1)  # [Y | z] = L^-1 [J^T | b] (left, lower; a copy: E stays reusable)
            G = dsyrk(1.0, X, 1.0, E.C, 1)  # upper: [[Y^T Y + eps I, Y^T z + d], [., z^T z]] (trans)
            cs, info = dpotrf(G[:nc, :nc], 0, 0, 1)  # upper, clean=0, overwrite (of f2py's copy of the block)
            if info != 0:
                raise guard.fail("lam", None, "the Schur complement is not positive definite")
            # lam = S^+ (-d - Y^T z) with the refinement of schur_solve, into ext = [lam; 1]
            p = dpotrs(cs, G[:nc, nc])[0]
            lam = np.negative(daxpy(dpotrs(cs, p)[0], p, nc, self.eps), out=E.lam)
            np.matmul(X, E.ext, out=out)  # z + Y lam
            qdd = dtrsv(c, out, 1, 0, 1, 1, 0, 1)  # L^-T (z + Y lam): incx, offx, lower, trans, diag, overwrite_x
            if guard.checking:
                guard.check("lam", lam)
        if qdd is not out:  # f2py works in place on a contiguous float64 vector; stay correct if it did not
            out[:] = qdd
        if guard.checking:
            guard.check("qdd", out)
        return out

    def accel(
        self, t: float, q: FloatArray, v: FloatArray, tau_full: FloatArray, out: FloatArray | None = None
    ) -> FloatArray:
        """Index-1 KKT solve (Part II eqs 9a-b with 17-21): ``qdd`` at one state, no input checks.

        :meth:`evaluate` then :meth:`solve` in scratch buffers (one RK4 stage):
        ``qdd`` goes into ``out`` when given, the multipliers into
        :attr:`last_lambda` (overwritten by the next call).
        """
        E = self._stage
        out = np.empty(self.nv) if out is None else out
        self.evaluate(E, q, v)  # data.M and data.nle are E's: no restore
        direct = self.direct and not self.guard.checking and not self.unilateral.released.size
        if direct and self.solve_direct(E, t, q, v, tau_full, out):
            return out
        return self._solve_regularized(E, t, q, v, tau_full, out)

    def solve_direct(
        self, E: Evaluation, t: float, q: FloatArray, v: FloatArray, tau_full: FloatArray, out: FloatArray
    ) -> bool:
        """As :meth:`solve`, by Pinocchio's constrained forward dynamics without regularization.

        Right after :meth:`evaluate` at ``(q, v)`` (``data.M`` and ``data.nle`` current).  One C++
        call (the Cholesky factor of ``M``, the Schur complement and its ``LLT``) instead of the
        eight LAPACK calls of the regularized solve; the two agree to round-off while the rows are
        independent, which :meth:`calibrate` checks (``direct``).  Returns False, writing
        nothing, when the answer misses the constraint rows (a factorization broken by nearly
        dependent rows): the caller then takes the regularized solve.
        """
        b = E.b
        np.copyto(b, tau_full)
        if E.fe is not None:
            b += E.fe
        if self.disturbance is not None or self.damping is not None:
            self._applied(b, t, q, v)
        qdd = pin.forwardDynamics(self.model, self.data, b, E.J, E.drift, 0.0)
        if not _meets_rows(E.J, qdd, E.drift, DIRECT_TOLERANCE):
            return False
        out[:] = qdd
        E.lam[:] = self.data.lambda_c
        return True

    @property
    def last_lambda(self) -> FloatArray:
        """The multipliers of the last :meth:`accel` (a view of scratch memory: copy to keep)."""
        return self._stage.lam

    def _applied(self, b: FloatArray, t: float, q: FloatArray, v: FloatArray) -> None:
        """Subtract ``S^T (T_u(t, q_a, qd_a) + D qd_a)`` from ``b`` in place."""
        if self.disturbance is not None:
            tu = np.asarray(self.disturbance(t, self.arm_coordinates(q), v[self.act]), dtype=float)
            if self.guard.checking:
                self.guard.check("T_u", tu)
            b[self.act] -= tu
        if self.damping is not None:
            b[self.act] -= self.damping * v[self.act]


@kernel
def _meets_rows(J: FloatArray, qdd: FloatArray, drift: FloatArray, tol: float) -> bool:
    """``|J qdd + drift|_inf <= tol (1 + |drift|_inf + |qdd|_inf)``; False if any value is NaN (compiled)."""
    q_max = 0.0
    for j in range(qdd.shape[0]):
        q_max = max(q_max, abs(qdd[j]))
    worst = 0.0
    d_max = 0.0
    for i in range(J.shape[0]):
        r = drift[i]
        for j in range(J.shape[1]):
            r += J[i, j] * qdd[j]
        if not abs(r) <= worst:  # NaN included: it stays and fails the test below
            worst = abs(r)
        d_max = max(d_max, abs(drift[i]))
    return worst <= tol * (1.0 + d_max + q_max)


__all__ = ["KKT", "SCHUR_REGULARIZATION", "WORLD", "Evaluation"]
