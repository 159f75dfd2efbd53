"""The simulated plant: a rigid-constraint DAE integrator for closed kinematic chains.

The plant is the TRUE system on which every controller is judged: the
:class:`formulations.assembly.Assembly` handed to :class:`Plant` (a controller
may use a different, nominal one).  It integrates the seed's constrained
dynamics (Part II eqs 9a-b; Part III eq 35 for several arms on one object)

    M(q) qdd + h(q, qd) + S^T T_u(t, q_a, qd_a) + S^T D qd_a
        = S^T tau + J_c(q)^T lam + sum_k J_k(q)^T n_k f_k            (9a, 17-21)
    Phi(q) = 0                                                        (9b)

- ``h = C(q, qd) qd + G(q)`` (Pinocchio's nonlinear effects);
- ``tau`` the actuated torques (``assembly.n_actuated``), held constant over a
  step (zero-order hold);
- ``T_u`` the unstructured uncertainty of the seed (Part I eq 1, Part II eq 9a),
  on the LEFT of the equation as the seed writes it (see :mod:`sim.disturbances`);
- ``D`` optional viscous joint damping of the actuated joints;
- ``J_c``, ``lam`` the rigid constraints (grasps, rigid surfaces) and their
  forces: for a grasp ``lam`` is the wrench the arm applies to the object about
  the grasp point in the world frame; for a rigid surface the normal force [N]
  the surface applies along its unit normal (Part II eq 17, Remark 2);
- ``f_k`` the force of an elastic surface k (Part II eq 18, with an optional
  damper), acting along its unit normal ``n_k`` on the contact point whose
  ``LOCAL_WORLD_ALIGNED`` linear Jacobian is ``J_k``.

The parts live in their own modules: :mod:`formulations.constraint_kernel`
(the stacked ``J_c``, ``J_c' qd`` and ``Phi``, the one kernel the controller
shares), :mod:`sim.contacts` (elastic contacts and
their events), :mod:`sim.unilateral` (one-sided rigid contacts: the active set, lift-off
when a force would pull, touchdown with an inelastic impact), :mod:`sim.kkt` (the KKT
solve), :mod:`sim.integrators` (RK4 on the manifold, semi-implicit Euler), :mod:`sim.projection` (the manifold
projection) and :mod:`sim.stability` (fastest modes, the step-size warning);
this module holds :class:`Plant`, which puts them together.

Index-1 form and Baumgarte stabilization
----------------------------------------
The position constraint (9b) is replaced by its acceleration form with
Baumgarte terms: with ``e = Phi(q)`` and ``e' = J_c qd``,

    J_c qdd + J_c' qd = -2 kd (J_c qd) - kp^2 Phi(q)

so the constraint error obeys ``e'' + 2 kd e' + kp^2 e = 0`` (critically damped
for ``kd = kp``; the gains are in 1/s).  With the per-step projection the
default gains are zero (the projection is the stabilization; Baumgarte terms
would only perturb the RK4 stages, which lie O(dt^2) off the manifold), and
``(10, 10)`` without it.  The KKT system

    [ M    -J_c^T ] [ qdd ]   [ S^T tau + F_e - h - S^T (T_u + D qd_a) ]
    [ J_c    0    ] [ lam ] = [ -J_c' qd - 2 kd J_c qd - kp^2 Phi      ]

is solved by a Cholesky factorization ``M = L L^T`` (LAPACK ``dpotrf``) and of the
Schur complement ``J_c M^-1 J_c^T + eps I = Y^T Y + eps I`` with ``Y = L^-1 J_c^T``
(BLAS ``dtrsm``/``dsyrk``), ``eps = 1e-10`` times the mean diagonal of the
Schur complement at :meth:`Plant.reset`, and one proximal refinement step, so redundant constraints
(duplicated rows, planar closures, rank-deficient grasps) give the minimum-norm
multipliers instead of a crash, while the non-redundant ones stay exact to
round-off (:mod:`sim.kkt`, which also says how one evaluation is kept to few
Python -> C++ calls).  While the rows are independent every RK4 stage takes Pinocchio's
unregularized ``forwardDynamics`` instead, equal to round-off there, and falls back to the
regularized solve when its answer misses the rows.

Integration
-----------
``method="rk4"``: classical fourth-order Runge-Kutta on the configuration
manifold, written in the chart ``xi = difference(q_n, q)`` around the step's
start (Runge-Kutta-Munthe-Kaas): the stage configurations are
``integrate(q_n, xi_k)``, and the chart velocity of stage ``k`` is
``dDifference(q_n, q_k) v_k`` (the inverse right Jacobian of the exponential
map).  This matters for the free-flying object (SE(3)) and a planar object
(SE(2)): without the correction RK4 on a Lie group is only second order.  For
models whose joints are all vector spaces (revolute, prismatic) the correction
is the identity and is skipped.  ``method="semi_implicit_euler"``: ``v+ = v +
dt qdd(q, v)``, ``q+ = integrate(q, dt v+)``, first order and cheaper
(:mod:`sim.integrators`).

After every step (``projection=True``) the state is projected back onto the
constraint manifold: ``q`` by Gauss-Newton on ``Phi(q) = 0`` with the
minimum-norm step in the kinetic-energy metric ``M(q)``,
``dq = -M^-1 J_c^T (J_c M^-1 J_c^T)^-1 Phi``, applied with ``pin.integrate``,
until ``|Phi|_inf <= projection_tol``; then ``v`` by the ``M``-weighted projection
``v+ = v - M^-1 J_c^T (J_c M^-1 J_c^T)^-1 J_c v`` when ``|J_c v|_2 > projection_tol``.
The terms evaluated for the projection at the end of a step (``M``, ``J_c``,
the drift, ``h``) are exactly those of the first RK4 stage of the
next step, which reuses them, so the projection costs little more than its
checks; and the position check is itself cheap: a certificate from the relative
placement of each weld's frames (one ``SE3.isIdentity`` per weld) confirms
``|Phi|_inf <= projection_tol`` without the exact residual, which is computed only
when the certificate cannot decide.  The ``M`` metric is chosen
because it is unit-invariant (it does not mix metres of the free-flyer with
radians of the joints as a Euclidean projection does) and physical: the
velocity correction is the one a constraint impulse ``J_c^T p`` would make, the
one that removes the least kinetic energy (:mod:`sim.projection`).

Stability
---------
At :meth:`Plant.reset` (and on demand, :meth:`Plant.check_step_size`) the
plant estimates its fastest linear modes cheaply: the Baumgarte error dynamics
``s^2 + 2 kd s + kp^2``, each elastic contact ``s^2 + G k_d s + G k_e`` with
``G = n^T J_k M_c^-1 J_k^T n`` the inverse effective mass along the normal
(``M_c^-1`` the constrained inverse inertia), the joint damping (largest
generalized eigenvalue of ``(D, M)``), and any stiffness/damping a controller
adds (given to :meth:`check_step_size`).  For each it computes the largest
stable step of the chosen method and warns with :class:`StepSizeWarning` when
``dt`` exceeds ``safety`` times that.  A NaN or inf anywhere stops the run with
:class:`SimulationDivergedError` naming the time, the quantity and the index
(:mod:`sim.stability`).
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from formulations._checks import as_matrix, as_vector, count, positive, real_array
from formulations.assembly import Assembly
from formulations.constraint_kernel import ConstraintKernel, ConstraintRows
from formulations.errors import NonFiniteError, ParameterError, ShapeError, UnknownNameError
from qphybrid.threads import limit_by_default
from sim.contacts import ContactEvent, ElasticContacts
from sim.disturbances import Disturbance, evaluate_checked
from sim.errors import OffManifoldError, PlantStateError, SimulationDivergedError, StepSizeWarning
from sim.integrators import METHODS, RK4, Method, has_lie_joints, semi_implicit_euler_step
from sim.kkt import KKT, SCHUR_REGULARIZATION, Evaluation
from sim.limits import JointLimitEvent, JointLimitMonitor, LimitReport
from sim.numerics import FloatArray, Guard, UnstableError, as_slice, finite_vec
from sim.projection import project_position, project_velocity
from sim.stability import Mode, estimate_modes, stable_step, warn_step_size
from sim.unilateral import UnilateralContacts

#: Default Baumgarte gains (kp, kd) [1/s] when the plant does not project (see :class:`Plant`).
BAUMGARTE_WITHOUT_PROJECTION = (10.0, 10.0)


class PlantState(NamedTuple):
    """The plant's state: time [s], configuration ``q`` (size nq) and velocity ``v`` (size nv), read-only arrays."""

    t: float
    q: FloatArray
    v: FloatArray


class Plant:
    """The true system: integrates an :class:`Assembly` under torques, constraints, contacts and disturbances.

    Parameters
    ----------
    assembly:
        The TRUE system (never mutated; the plant has its own ``pin.Data``).
    dt:
        The fixed step [s], > 0.
    method:
        ``"rk4"`` (default) or ``"semi_implicit_euler"``.
    baumgarte:
        ``(kp, kd)`` [1/s] of ``J_c qdd + J_c' qd = -2 kd J_c qd - kp^2 Phi``.
        Default: ``(0, 0)`` with ``projection`` (the projection removes the drift
        every step; Baumgarte terms would only perturb the RK4 stages, which sit
        O(dt^2) off the manifold: measured on two 7-DoF arms and a box at
        dt = 1 ms, gains of 0.1/dt raise the one-step constraint error from 7e-15
        to 3e-12 and push the global order of RK4 from 4 toward 2), and
        ``(10, 10)`` without projection (critically damped, time constant 0.1 s).
    projection:
        Project ``q`` and ``v`` back onto the constraint manifold after each step.
    projection_tol:
        Target ``|Phi(q)|_inf`` (and ``|J_c v|_inf``) of the projection.
    disturbance:
        ``T_u(t, q_a, qd_a) -> (n_actuated,)`` (see :mod:`sim.disturbances`), or None.
        Its output size is checked here, at the neutral configuration.
    damping:
        Viscous damping of the actuated joints [N m s/rad]: a scalar or one value
        per actuated joint, >= 0; the generalized force ``-D qd_a``.
    check_stability:
        Estimate the fastest modes at every :meth:`reset` and warn
        (:class:`StepSizeWarning`) if ``dt`` is too large.
    q0, v0:
        Optional initial state, passed to :meth:`reset` (with its default tolerance).
    """

    #: dt must be below ``safety`` times the stability limit of the fastest mode, else a warning.
    safety: float = 0.5
    #: Gauss-Newton iterations of the per-step projection before giving up.
    projection_max_iter: int = 20

    def __init__(
        self,
        assembly: Assembly,
        dt: float,
        *,
        method: Method = "rk4",
        baumgarte: tuple[float, float] | None = None,
        projection: bool = True,
        projection_tol: float = 1e-12,
        disturbance: Disturbance | None = None,
        damping: float | ArrayLike | None = None,
        check_stability: bool = True,
        q0: ArrayLike | None = None,
        v0: ArrayLike | None = None,
    ) -> None:
        if not isinstance(assembly, Assembly):
            raise ParameterError(f"assembly must be a formulations.assembly.Assembly, got {type(assembly).__name__}")
        limit_by_default()  # one BLAS thread for these small matrices (qphybrid.threads)
        self.assembly = assembly
        self.dt = positive(dt, "dt")
        if method not in METHODS:
            raise UnknownNameError("integration method", method, METHODS)
        self.method: Method = method
        if baumgarte is None:
            kp, kd = (0.0, 0.0) if projection else BAUMGARTE_WITHOUT_PROJECTION
        else:
            try:
                kp_raw, kd_raw = baumgarte
            except (TypeError, ValueError) as exc:
                raise ShapeError(f"baumgarte must be a pair (kp, kd) in 1/s, got {baumgarte!r}") from exc
            kp = positive(kp_raw, "baumgarte kp", strict=False)
            kd = positive(kd_raw, "baumgarte kd", strict=False)
        self.baumgarte = (kp, kd)
        self.projection = bool(projection)
        self.projection_tol = positive(projection_tol, "projection_tol")
        self.check_stability = bool(check_stability)

        model = assembly.model
        self._model = model
        self._data = model.createData()
        self.nq, self.nv = int(model.nq), int(model.nv)
        self.n_actuated = assembly.n_actuated
        self._nc = int(assembly.n_constraints)
        self._act = as_slice(np.asarray(assembly.actuated_v, dtype=np.intp))
        # T_u's q_a: one coordinate per actuated velocity (passive joints left out, as in qd_a)
        self._arm_q: Callable[[np.ndarray], np.ndarray]
        if assembly.actuated_q is not None:
            self._arm_q = operator.itemgetter(as_slice(np.asarray(assembly.actuated_q, dtype=np.intp)))
        else:
            self._arm_q = assembly.actuated_coordinates
        self._zero_v = np.zeros(self.nv)
        # chart correction of RK4 only where a joint is not a vector space (free-flyer, planar, spherical)
        self._lie = has_lie_joints(model)
        self._rk4 = RK4(model, lie=self._lie)
        self._constraints = ConstraintKernel(assembly, model, self._data)
        self._grasps = self._constraints.grasps
        self._rigid = self._constraints.rigid
        self._contacts = ElasticContacts(assembly, model, self._data)
        self._elastic = self._contacts.contacts
        self._unilateral = UnilateralContacts(assembly)
        self._gaps = np.zeros(self._nc)  # Phi at the current state (read on the released unilateral rows)
        self._phi_end = np.zeros(self._nc)
        self._qdd_scratch = np.zeros(self.nv)
        self._project_steps = self.projection and self._nc > 0
        self._wrench_size = 3 if assembly.planar else 6

        damping_arr = self._check_damping(damping)
        if disturbance is not None:
            q_n = pin.neutral(model)
            evaluate_checked(disturbance, 0.0, self._arm_q(q_n), np.zeros(self.n_actuated), self.n_actuated)
        self._guard = Guard()
        self._kkt = KKT(
            model,
            self._data,
            self._constraints,
            self._contacts,
            self._guard,
            act=self._act,
            arm_coordinates=self._arm_q,
            disturbance=disturbance,
            damping=damping_arr,
            kp2=kp * kp,
            kd2=2.0 * kd,
            unilateral=self._unilateral,
        )

        self._tau_full = np.zeros(self.nv)
        self._elastic_f = np.zeros(len(self._elastic))
        self._kkt.calibrate(pin.neutral(model))
        self._evaluations = (self._kkt.new_evaluation(), self._kkt.new_evaluation())  # current and next, in turn
        self._T0: Evaluation | None = None
        self._state: PlantState | None = None
        self._t0 = 0.0
        self._steps = 0
        self._lam = np.zeros(self._nc)
        self._forces_time = math.nan
        #: the last step's force records, built on first read (cleared when the forces change)
        self._force_records: tuple[dict[str, FloatArray], dict[str, float]] | None = None
        self.events: list[ContactEvent] = []
        self.last_events: list[ContactEvent] = []
        self._limit_watch = JointLimitMonitor(assembly.joint_limits(include_passive=True))
        self.limit_events: list[JointLimitEvent] = []
        self.last_limit_events: list[JointLimitEvent] = []
        if q0 is not None:
            self.reset(q0, v0)
        elif v0 is not None:
            raise ParameterError("v0 needs q0 as well")

    # ------------------------------------------------------------------ configuration checks
    def _check_damping(self, damping: float | ArrayLike | None) -> FloatArray | None:
        if damping is None:
            return None
        arr = real_array(damping, "damping")
        if arr.ndim == 0:
            arr = np.full(self.n_actuated, float(arr))
        d = as_vector(arr, self.n_actuated, "damping (one value per actuated joint)")
        if np.any(d < 0.0):
            raise ParameterError(f"damping must be >= 0 [N m s/rad], got {d.tolist()}")
        return d if np.any(d > 0.0) else None

    @property
    def damping(self) -> FloatArray | None:
        """The viscous damping of the actuated joints [N m s/rad] (None: no damping)."""
        return self._kkt.damping

    @property
    def disturbance(self) -> Disturbance | None:
        """The disturbance ``T_u(t, q_a, qd_a)`` (None: no disturbance)."""
        return self._kkt.disturbance

    def __repr__(self) -> str:
        return (
            f"Plant(dt={self.dt:g}, method={self.method!r}, baumgarte={self.baumgarte}, "
            f"projection={self.projection}, nq={self.nq}, nv={self.nv}, constraints={self._nc}, "
            f"elastic contacts={len(self._elastic)})"
        )

    # ------------------------------------------------------------------ state
    @property
    def state(self) -> PlantState:
        """The current ``(t, q, v)``."""
        if self._state is None:
            raise PlantStateError("the plant has no state yet: call plant.reset(q, v) first")
        return self._state

    @property
    def t(self) -> float:
        """The current time [s]."""
        return self.state.t

    @property
    def q(self) -> FloatArray:
        """The current configuration (read-only)."""
        return self.state.q

    @property
    def v(self) -> FloatArray:
        """The current velocity (read-only)."""
        return self.state.v

    def _set_state(self, t: float, q: FloatArray, v: FloatArray) -> None:
        q.setflags(write=False)
        v.setflags(write=False)
        self._state = PlantState(t, q, v)
        self._force_records = None  # a step or a reset: the forces are new

    def reset(
        self,
        q: ArrayLike,
        v: ArrayLike | None = None,
        t: float = 0.0,
        *,
        project: bool = False,
        tol: float = 1e-8,
    ) -> PlantState:
        """Start from ``(t, q, v)`` (``v`` defaults to zero); clears events and force records.

        A joint already beyond a limit is a joint-limit event at ``t`` (:attr:`limit_events`).

        The state must be on the constraint manifold: ``|Phi(q)|_inf <= tol`` and
        ``|J_c v|_inf <= tol`` (and unit quaternions), else
        :class:`OffManifoldError` says how far off it is.  ``project=True``
        projects instead: ``q`` with :meth:`Assembly.project` (Gauss-Newton with a
        line search), then ``v`` with the ``M``-weighted projection.  A state
        within ``tol`` is polished onto the manifold to ``projection_tol`` by
        the per-step projection (a move of at most about ``tol``).  A unilateral
        contact above its surface (gap > ``tol``) or leaving it starts released, one
        on it starts active, one below it by more than ``tol`` is refused
        (``project=True`` closes every contact, unilateral ones too).  With
        ``check_stability`` the step size is checked (see :meth:`check_step_size`).
        """
        q_arr = as_vector(q, self.nq, "q").copy()
        v_arr = np.zeros(self.nv) if v is None else as_vector(v, self.nv, "v").copy()
        try:
            t0 = float(t)
        except (TypeError, ValueError) as exc:
            raise ShapeError(f"t must be a number [s], got {t!r}") from exc
        if not math.isfinite(t0):
            raise NonFiniteError(f"t must be finite, got {t0}")
        tol = positive(tol, "tol")
        model = self._model
        if not pin.isNormalized(model, q_arr, 1e-10):
            if not project:
                raise OffManifoldError(
                    "q is not a valid configuration: a quaternion (or unit complex number) of the object is not "
                    f"normalized (q[{self.assembly.object_q.start}:{self.assembly.object_q.stop}] = "
                    f"{q_arr[self.assembly.object_q].tolist()}); pinocchio.normalize(model, q) or "
                    "reset(..., project=True) fixes it",
                    position_error=math.inf,
                    velocity_error=math.inf,
                )
            q_arr = np.asarray(pin.normalize(model, q_arr), dtype=float)
        if self._nc:
            if project:
                q_arr = self.assembly.project(q_arr, tol=self.projection_tol)
            rows = self._constraints.at(q_arr, v_arr, with_drift=False)
            if self._unilateral:
                self._gaps = rows.residual.copy()
                deep = self._unilateral.reset(rows.residual, rows.J @ v_arr, tol)
                if deep:
                    raise OffManifoldError(
                        f"the unilateral contact(s) {deep} penetrate their surface: gap "
                        f"{[round(float(g), 12) for g in rows.residual[self._unilateral.rows]]} m, tolerance {tol:g}; "
                        "start on or above the surface",
                        position_error=float(np.max(np.abs(rows.residual))),
                        velocity_error=math.inf,
                    )
                self._unilateral.mask(rows.J, None, rows.residual)
            pos_err = float(np.max(np.abs(rows.residual)))
            vel_err = float(np.max(np.abs(rows.J @ v_arr)))
            if not project and (pos_err > tol or vel_err > tol):
                worst = [b.name for b in self.assembly.constraint_blocks][
                    self._constraints.block_index(int(np.argmax(np.abs(rows.residual))))
                ]
                raise OffManifoldError(
                    f"the initial state is off the constraint manifold: |Phi(q)|_inf = {pos_err:.3e} (worst in "
                    f"{worst!r}) and |J_c v|_inf = {vel_err:.3e}, tolerance {tol:g}; assembly.project(q) and "
                    "assembly.project_velocity(q, v) fix it, or call reset(..., project=True)",
                    position_error=pos_err,
                    velocity_error=vel_err,
                )
        if self.disturbance is not None:
            evaluate_checked(self.disturbance, t0, self._arm_q(q_arr), v_arr[self._act], self.n_actuated)
        self._kkt.calibrate(q_arr)
        polish = bool(self._nc) and (self.projection or project)
        E = self._spare()
        try:
            v_arr, q_arr = self._run_checked(self._evaluate, (E, q_arr, v_arr, polish), t0, ("v", "q"))
        except SimulationDivergedError as exc:
            raise OffManifoldError(
                f"could not bring the initial state onto the manifold: {exc}; start from assembly.project(q)",
                position_error=math.inf,
                velocity_error=math.inf,
            ) from exc
        self._T0 = E
        self._t0, self._steps = t0, 0
        self._set_state(t0, np.array(q_arr, dtype=float), np.array(v_arr, dtype=float))
        state = self.state
        self.events = []
        self.last_events = []
        self.limit_events = self._limit_watch.reset(t0, state.q, state.v)
        self.last_limit_events = list(self.limit_events)
        self._lam = np.zeros(self._nc)
        self._elastic_f = np.zeros(len(self._elastic))
        self._forces_time = math.nan
        self._force_records = None
        if self.check_stability:
            self.check_step_size()
        return state

    # ------------------------------------------------------------------ constraint rows
    def constraint_terms(self, q: ArrayLike, v: ArrayLike) -> ConstraintRows:
        """``J_c``, ``J_c' qd`` and ``Phi(q)`` from the plant's fast path (equal to :mod:`formulations.dynamics`)."""
        q_arr = as_vector(q, self.nq, "q")
        v_arr = as_vector(v, self.nv, "v")
        return self._constraints.at(q_arr, v_arr)

    def constraint_error(self, q: ArrayLike | None = None, v: ArrayLike | None = None) -> tuple[float, float]:
        """``(|Phi(q)|_inf, |J_c(q) v|_inf)`` at the given state (default: the plant's current state)."""
        if q is None:
            q, v = self.state.q, (self.state.v if v is None else v)
        q_arr = as_vector(q, self.nq, "q")
        v_arr = np.zeros(self.nv) if v is None else as_vector(v, self.nv, "v")
        if not self._nc:
            return 0.0, 0.0
        rows = self._constraints.at(q_arr, v_arr, with_drift=False)
        self._unilateral.mask(rows.J, None, rows.residual)  # a released contact is no constraint
        return float(np.max(np.abs(rows.residual))), float(np.max(np.abs(rows.J @ v_arr)))

    # ------------------------------------------------------------------ dynamics
    def _evaluate(self, E: Evaluation, q: FloatArray, v: FloatArray, project: bool) -> tuple[FloatArray, FloatArray]:
        """Everything at ``(q, v)`` that does not depend on the torque, into ``E``: M, ``h``, the
        elastic forces, ``J_c`` and the constraint right-hand side; returns ``(v, q)``.

        With ``project`` it first projects ``(q, v)`` onto the constraint
        manifold (Gauss-Newton on ``Phi`` and the velocity projection, both in
        the metric ``M``) and returns the projected state.  This runs at the
        end of every step; the evaluation is then the first RK4 stage of the
        next step, so the projection costs little more than the residual check.
        """
        kkt = self._kkt
        if not project:
            kkt.evaluate(E, q, v)
            return v, q
        tol = self.projection_tol
        kkt.evaluate_position(E, q, with_phi=bool(kkt.kp2))
        q = project_position(kkt, E, q, tol=tol, max_iter=self.projection_max_iter, have_phi=bool(kkt.kp2))
        v = project_velocity(kkt, E, v, tol=tol)
        kkt.evaluate_velocity(E, q, v)
        return v, q

    def forward_dynamics(
        self, q: ArrayLike, v: ArrayLike, tau: ArrayLike, *, t: float | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """``(qdd, lam)`` of the KKT system at ``(q, v)`` under actuated torques ``tau`` (size n_actuated).

        ``lam`` follows :attr:`Assembly.constraint_blocks` (grasp wrenches of the
        arms on the object about the grasp points, world frame; rigid surface
        normal forces).  ``T_u`` is evaluated at ``t`` (default: the plant's
        time, or 0 before :meth:`reset`).  ``(q, v)`` need not be on the
        manifold; the Baumgarte terms then act.
        """
        q_arr = as_vector(q, self.nq, "q")
        v_arr = as_vector(v, self.nv, "v")
        tau_full = np.zeros(self.nv)
        tau_full[self._act] = self._check_tau(tau)
        t_eval = float(self._state.t if self._state is not None else 0.0) if t is None else float(t)
        kkt = self._kkt
        qdd, lam = self._run_checked(
            lambda: (kkt.accel(t_eval, q_arr, v_arr, tau_full), kkt.last_lambda), (), t_eval, ("qdd", "lam")
        )
        return np.array(qdd), np.array(lam)

    def _check_tau(self, tau: ArrayLike) -> FloatArray:
        n = self.n_actuated
        if type(tau) is np.ndarray and tau.shape == (n,) and tau.dtype == np.float64:
            arr = tau
        else:
            arr = real_array(tau, "tau", f"vector of shape ({n},)")
            if arr.shape != (n,):
                raise ShapeError(
                    f"tau must have shape ({n},) (one torque per actuated joint of {len(self.assembly.arms)} "
                    f"arm(s)), got shape {arr.shape}"
                )
        if not finite_vec(arr):
            bad = np.flatnonzero(~np.isfinite(arr)).tolist()
            raise NonFiniteError(f"tau contains NaN or inf at indices {bad}: {arr.tolist()}")
        return arr

    # ------------------------------------------------------------------ stepping
    def step(self, tau: ArrayLike) -> None:
        """Advance one step ``dt`` with ``tau`` held constant (zero-order hold), then project onto the manifold.

        Updates :attr:`state`, the constraint forces (:attr:`last_grasp_wrenches`,
        :attr:`last_surface_forces`), the contact events (:attr:`last_events`: elastic contacts
        made or lost, unilateral lift-offs and touchdowns, :mod:`sim.unilateral`) and the joint-limit
        crossings (:attr:`last_limit_events`, :attr:`joint_limit_report`).  Raises
        :class:`SimulationDivergedError` if anything becomes NaN or inf.
        """
        state = self.state
        tau_arr = self._check_tau(tau)
        tau_full = self._tau_full
        tau_full[self._act] = tau_arr
        t, T0 = state.t, self._T0
        assert T0 is not None  # set with the state
        events: list[ContactEvent] = []
        a1 = None
        if self._unilateral and self._unilateral.active.any():  # the unilateral contacts' active set, first stage
            a1, events = self._lift_off(T0, state, tau_full)
        q, v, lam, T1 = self._run_checked(self._advance, (t, state.q, state.v, T0, tau_full, a1), t, ("q", "v"))
        self._lam = lam
        self._forces_time = t
        self._steps += 1
        t_new = self._t0 + self._steps * self.dt
        if self._unilateral.released.size:
            q, v, touched = self._touchdown(T1, q, v, t, t_new)
            events += touched
        self._T0 = T1
        if self._elastic:
            self._elastic_f = T0.f
            events += self._contacts.events(t, t_new, T0.pen, T1.pen)
        self.last_events = events
        self.events.extend(events)
        self._set_state(t_new, q, v)
        self.last_limit_events = self._limit_watch.update(t, t_new, state.q, state.v, q, v)
        if self.last_limit_events:
            self.limit_events.extend(self.last_limit_events)

    @property
    def joint_limit_report(self) -> LimitReport:
        """Every joint that crossed a position or velocity limit since :meth:`reset` (see :mod:`sim.limits`)."""
        return self._limit_watch.report

    def _lift_off(
        self, T0: Evaluation, state: PlantState, tau_full: FloatArray
    ) -> tuple[FloatArray, list[ContactEvent]]:
        """Release the unilateral contacts whose force at the step's start would pull (:mod:`sim.unilateral`).

        Returns the first stage's acceleration, solved with the final active set, and the lift-off events.
        """
        t, q, v = state.t, state.q, state.v
        kkt = self._kkt
        scratch = self._rk4.first_stage if self.method == "rk4" else self._qdd_scratch

        def solve() -> FloatArray:
            self._run_checked(kkt.solve, (T0, t, q, v, tau_full, scratch), t, ("qdd",))
            return T0.lam

        def remask() -> None:
            self._unilateral.mask(T0.J, T0.drift, T0.phi)

        t_before = self._forces_time if math.isfinite(self._forces_time) else t
        return scratch, self._unilateral.lift_off(solve, remask, self._lam, t_before, t)

    def _touchdown(
        self, T1: Evaluation, q: FloatArray, v: FloatArray, t: float, t_new: float
    ) -> tuple[FloatArray, FloatArray, list[ContactEvent]]:
        """Restore the released contacts that reached their surface during the step, with an inelastic impact."""
        phi = self._phi_end
        self._constraints.residual(phi)  # the kinematics in data are at the end state (after _evaluate)
        events = self._unilateral.touchdown(self._gaps, phi, t, t_new)
        if events:  # project q onto the restored rows and v by the M-weighted (impulse) projection
            v, q = self._run_checked(self._evaluate, (T1, q, v, True), t, ("v", "q"))
            self._constraints.residual(phi)
        self._gaps[:] = phi
        return q, v, events

    def _run_checked(self, fun: Any, args: tuple[Any, ...], t: float, names: tuple[str, ...]) -> Any:
        """Run ``fun(*args)`` on the fast path; on a non-finite result re-run it with checks and raise a named error.

        ``names`` name the leading outputs checked for finiteness.
        """
        guard = self._guard
        with np.errstate(over="ignore", invalid="ignore"):  # a diverging state is reported below, typed
            try:
                out = fun(*args)
                ok = True
                for x in out[: len(names)]:
                    ok = ok and finite_vec(x)
            except (UnstableError, NonFiniteError, FloatingPointError):
                ok = False
        if ok:
            return out
        guard.checking = True
        guard.bad = ("state", None)
        try:
            with np.errstate(over="ignore", invalid="ignore"):
                out = fun(*args)
            for name, x in zip(names, out[: len(names)], strict=True):
                guard.check(name, x)
        except (UnstableError, NonFiniteError, FloatingPointError) as exc:
            what, index = guard.bad
            if not isinstance(exc, UnstableError) and what == "state":
                what = type(exc).__name__
            where = f"[{index}]" if index is not None else ""
            if what == "M":
                problem = "the mass matrix M lost positive definiteness (a non-finite q?)"
            elif what == "Phi":
                problem = f"Phi{where}: {exc}"
            else:
                problem = f"{what}{where} is not finite (NaN or inf)"
            raise SimulationDivergedError(
                f"the simulation diverged at t={t:.6g} s: {problem}; "
                f"the step dt={self.dt:g} s may be too large for the dynamics (see Plant.check_step_size), "
                "or the torque too large",
                time=t,
                quantity=what,
                index=index,
            ) from (None if isinstance(exc, UnstableError) else exc)
        finally:
            guard.checking = False
        return out  # the fast path failed but the checked one did not: keep its result

    def _advance(
        self,
        t: float,
        q0: FloatArray,
        v0: FloatArray,
        T0: Evaluation,
        tau_full: FloatArray,
        a1: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray, FloatArray, Evaluation]:
        """One step from ``(t, q0, v0)``; ``T0`` holds the torque-independent terms at the start (cached).

        ``a1``: the first stage's acceleration if already solved with ``T0`` (its multipliers in
        ``T0.lam``), as :meth:`_lift_off` leaves it.  The terms at the end (after the projection) go
        into the other evaluation buffers and are returned; ``T0`` is left intact, so that a checked
        re-run (see :meth:`_run_checked`) repeats the step exactly.
        """
        kkt, dt = self._kkt, self.dt
        if self.method == "rk4":
            rk4 = self._rk4
            if a1 is None:
                a1 = kkt.solve(T0, t, q0, v0, tau_full, rk4.first_stage)
            lam1 = T0.lam.copy()
            q, v = rk4.step(dt, t, q0, v0, a1, kkt.accel, tau_full)
        else:
            if a1 is None:
                a1 = kkt.solve(T0, t, q0, v0, tau_full, np.empty(self.nv))
            lam1 = T0.lam.copy()
            q, v = semi_implicit_euler_step(self._model, dt, q0, v0, a1)
        T1 = self._spare()
        v, q = self._evaluate(T1, q, v, self._project_steps)
        return q, v, lam1, T1

    def _spare(self) -> Evaluation:
        """The evaluation buffers not holding the current state's terms (written by the next step or reset)."""
        first, second = self._evaluations
        return second if self._T0 is first else first

    # ------------------------------------------------------------------ contacts and forces
    @property
    def last_lambda(self) -> FloatArray:
        """The rigid-constraint multipliers of the last step (layout of :attr:`Assembly.constraint_blocks`)."""
        return self._lam.copy()

    @property
    def last_force_time(self) -> float:
        """The time at which the last reported forces were evaluated: the start of the last step (NaN before)."""
        return self._forces_time

    @property
    def last_grasp_wrenches(self) -> dict[str, FloatArray]:
        """Each arm's wrench on the object about its grasp point, world frame, ``[force; torque]``.

        6-D in space, ``[f_x, f_y, tau_z]`` in planar scenes; a point grasp
        transmits no moment, so its torque part is zero.  The forces are those
        of the DAE at the start of the last step, i.e. at the state where the
        step's torque was applied (the forces a controller's QP predicts).
        A new dict on each read; its arrays are built once per step and read-only (copy to edit).
        """
        return dict(self._records()[0])

    @property
    def last_surface_forces(self) -> dict[str, float]:
        """Each surface contact's normal force [N] (``"contact<k>"``) at the start of the last step.

        Rigid surfaces: the Lagrange multiplier (Part II eq 17); elastic
        surfaces: the spring (and damper) force of eq 18, zero out of contact.
        Positive pushes the point out of the surface, along the unit normal.
        """
        return dict(self._records()[1])

    def _records(self) -> tuple[dict[str, FloatArray], dict[str, float]]:
        """``(grasp wrenches, surface forces)`` of the last step, built once per step (the controller, the
        scenario's recording and the user read them every step)."""
        rec = self._force_records
        if rec is None:
            lam = self._lam.copy()
            lam.setflags(write=False)  # its slices, the full wrenches, are read-only views
            size = self._wrench_size
            wrenches: dict[str, FloatArray] = {}
            for g in self._grasps:
                w = lam[g.rows]
                if w.size != size:  # a point grasp: its force, then zeros
                    w = np.concatenate((w, np.zeros(size - w.size)))
                    w.setflags(write=False)
                wrenches[g.arm] = w
            forces = {s.name: float(lam[s.row]) for s in self._rigid}
            if self._elastic:
                forces.update({e.name: float(self._elastic_f[k]) for k, e in enumerate(self._elastic)})
            rec = self._force_records = (wrenches, forces)
        return rec

    @property
    def penetrations(self) -> dict[str, float]:
        """Each elastic contact's penetration ``-phi/|grad phi|`` [m] at the current state (> 0: in contact)."""
        if self._T0 is None:
            raise PlantStateError("the plant has no state yet: call plant.reset(q, v) first")
        return {e.name: float(self._T0.pen[k]) for k, e in enumerate(self._elastic)}

    # ------------------------------------------------------------------ stability
    def fastest_modes(
        self,
        q: ArrayLike | None = None,
        *,
        stiffness: ArrayLike | None = None,
        damping: ArrayLike | None = None,
    ) -> list[Mode]:
        """Cheap linear estimates of the fast modes at ``q`` (default: the current state), fastest first.

        - ``"baumgarte"``: the constraint error dynamics ``s^2 + 2 kd s + kp^2`` (exact);
        - ``"elastic <contact>"``: ``s^2 + G k_d s + G k_e`` with ``G = n^T J M_c^-1 J^T n``;
        - ``"joint damping"``: ``s + lambda_max(D, M)``;
        - ``"controller"``: ``stiffness`` / ``damping`` a controller adds on the
          actuated joints (n_actuated square matrices or vectors of diagonals),
          ``s^2 + lambda_max(D, M) s + lambda_max(K, M)``, an upper bound.
        """
        q_arr = self.state.q if q is None else as_vector(q, self.nq, "q")
        J = self._constraints.at(q_arr, self._zero_v, with_drift=False).J if self._nc else None
        return estimate_modes(
            self._model,
            self._data,
            q_arr,
            J,
            self._contacts,
            self.assembly.S,
            method=self.method,
            baumgarte=(self._kkt.kp2, self._kkt.kd2) if self._nc else None,
            joint_damping=self.damping,
            stiffness=self._gain(stiffness, "stiffness") if stiffness is not None else None,
            damping=self._gain(damping, "damping") if damping is not None else None,
        )

    def _gain(self, value: ArrayLike, name: str) -> FloatArray:
        arr = real_array(value, name)
        n = self.n_actuated
        if arr.ndim == 1:
            arr = np.diag(as_vector(arr, n, name))
        return as_matrix(arr, (n, n), f"{name} (n_actuated x n_actuated)")

    def check_step_size(
        self, *, stiffness: ArrayLike | None = None, damping: ArrayLike | None = None, warn: bool = True
    ) -> Mode | None:
        """Warn (:class:`StepSizeWarning`) if ``dt > safety * dt_max`` of the fastest mode; return that mode.

        ``stiffness``/``damping`` are the joint-space gains a controller adds
        (see :meth:`fastest_modes`).  Returns None when there is no fast mode.
        """
        modes = self.fastest_modes(stiffness=stiffness, damping=damping)
        if not modes:
            return None
        m = modes[0]
        if warn:
            warn_step_size(self.dt, m, self.method, self.safety, stacklevel=3)
        return m

    # ------------------------------------------------------------------ conveniences
    def run(self, tau: ArrayLike, steps: int) -> PlantState:
        """Advance ``steps`` (a non-negative integer) steps with a constant torque ``tau``; returns the final state."""
        n = count(steps, "steps")
        tau_arr = self._check_tau(tau)
        for _ in range(n):
            self.step(tau_arr)
        return self.state


__all__: Sequence[str] = [
    "BAUMGARTE_WITHOUT_PROJECTION",
    "METHODS",
    "SCHUR_REGULARIZATION",
    "ConstraintRows",
    "ContactEvent",
    "JointLimitEvent",
    "LimitReport",
    "Mode",
    "OffManifoldError",
    "Plant",
    "PlantState",
    "PlantStateError",
    "SimulationDivergedError",
    "StepSizeWarning",
    "stable_step",
]
