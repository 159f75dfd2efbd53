"""The nominal law of seed Part I (eq 2) and the common frame of the joint-space laws.

Seed Part I section 2.2 (dissertation lines 197-247).  With the position error
``e = q - q_d``, the reference velocity ``ed_r = qd_d - U e``, its derivative
``edd_r = qdd_d - U ed`` and the sliding variable ``e_s = ed + U e = qd - ed_r``,
every Part I law has the structure ``T = T_nom + T_rob`` (eq 2) with

    T_nom = M_0(q_d) edd_r + C_0(q_d, qd_d) ed_r + G_0(q_d) - k_d e_s,

``M_0, C_0, G_0`` the nominal model (parameters ``Theta_0``).  Substituting
into the plant (1), ``M qdd + C qd + G + T_u = T``, gives the error dynamics (3)

    M(q) ed_s = -C(q, qd) e_s - (T_u + dR_r) - k_d e_s + T_rob,
    dR_r = [M(q) - M_0(q_d)] edd_r + [C(q, qd) - C_0(q_d, qd_d)] ed_r + [G(q) - G_0(q_d)]   (4)

on which the robust laws of :mod:`qphybrid.laws.robust` act.

Decisions where the seed leaves room (each with its reason):

- **U = mu E_n, a positive scalar.**  The seed writes ``U = diag(mu), mu > 0``
  (line 199) with a single ``mu``; its proofs use the scalar (Lemma 3's
  ``exp(-mu t)``, ``|ed| <= |e_s| + mu |e|``, the ``-eps mu |e|^2`` terms of
  eqs 9-13) and section 5 gives one number, ``mu = 2``.
- **k_d is the seed's k_u.**  Eq 2 and eq 20 call the gain ``k_d``; eq 6, the
  proofs (eqs 8-13, 23-27, 35-38, 45-47) and section 5 (``k_u = 200``, line 820)
  call the same gain ``k_u``.  The robust laws therefore take ``k_u`` and use it
  as ``k_d``; :class:`NominalLaw` alone takes ``k_d``.
- **C_0 is the Christoffel C** (Pinocchio's ``computeCoriolisMatrix``), not the
  matrix printed in section 5.  In ``T_nom`` the matrix multiplies ``ed_r``,
  not ``qd_d``, so the factorization matters.  The error dynamics (3) are only
  of the proofs' form when the plant's C has ``M' - 2C`` skew (Property 3, used
  in eqs 8, 22, 35, 45); C_0 is the same construction with ``Theta_0``, so that
  with ``Theta_0 = Theta`` the C part of ``dR_r`` vanishes at ``e = 0``.  The
  printed matrix has the same product ``C qd`` but not the skew property (see
  :func:`formulations.arms.planar_two_link`).
- **The model is evaluated on the desired trajectory**, ``M_0(q_d)`` etc., as
  the seed writes it (eq 2).  This is what makes the model part computable off
  line (point (iii) of the conclusions, line 1047); see
  :class:`PrecomputedNominal` for exactly which part that is.  The price is
  that ``dR_r`` is not zero off the trajectory even with an exact model.
- **Joint coordinates are Euclidean** (``nq == nv``, revolute or prismatic
  joints), as Part I assumes (line 109: "all revolute joints"), so that
  ``e = q - q_d`` is meaningful; other models are refused with a
  :class:`~formulations.errors.ParameterError` naming the joints.
"""

from __future__ import annotations

import math
from abc import abstractmethod
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from formulations._checks import as_vector, finite, positive
from formulations.assembly import Assembly
from formulations.dynamics import coriolis_matrix, mass_matrix
from formulations.errors import NonFiniteError, ParameterError, ShapeError
from formulations.jit import kernel
from qphybrid.context import StepContext
from qphybrid.laws.base import Demand, Law
from qphybrid.laws.trajectory import Trajectory, TrajectoryPoint, require_trajectory

__all__ = [
    "JointSpaceController",
    "JointSpaceLaw",
    "LawSignals",
    "NominalLaw",
    "NominalTerms",
    "OnlineNominal",
    "PrecomputedNominal",
    "RobustPart",
    "TimeGrid",
    "arm_dimension",
]

Vector = NDArray[np.float64]


class LawSignals(NamedTuple):
    """The internal signals of one evaluation of a Part I law at time ``t``.

    ``tau = T_nom + T_rob`` (eq 2).  ``xi`` is the boundary-layer width used
    (eqs 19, 33, 43), ``phi_r``/``phi_u`` the bounding functions ``phi_r2``,
    ``phi_u2`` (laws 3-4; estimates for law 4) and ``a_hat``/``b_hat`` the
    adaptive bound estimates of law 4 (eqs 42a, 42b); ``None`` where a law has
    no such signal.
    """

    t: float
    e: Vector
    ed: Vector
    e_s: Vector
    T_nom: Vector
    T_rob: Vector
    tau: Vector
    xi: float | None = None
    phi_r: float | None = None
    phi_u: float | None = None
    a_hat: Vector | None = None
    b_hat: Vector | None = None


class NominalTerms(NamedTuple):
    """``e, ed, e_s`` and ``T_nom`` of eq 2 at one state."""

    e: Vector
    ed: Vector
    e_s: Vector
    T_nom: Vector


class RobustPart(NamedTuple):
    """What a robust law adds to the nominal law: ``T_rob`` and its signals (see :class:`LawSignals`)."""

    T_rob: Vector
    xi: float | None = None
    phi_r: float | None = None
    phi_u: float | None = None
    a_hat: Vector | None = None
    b_hat: Vector | None = None


class TimeGrid(NamedTuple):
    """A uniform time grid ``t_start, t_start + dt, ..., >= t_end`` for :class:`PrecomputedNominal`."""

    t_end: float
    dt: float
    t_start: float = 0.0


def arm_dimension(model: object, who: str) -> int:
    """``model.nv`` after checking that ``model`` is a Pinocchio model with Euclidean joints (``nq == nv``)."""
    if not isinstance(model, pin.Model):
        raise ParameterError(f"{who} needs a pinocchio.Model (the nominal model, Theta_0), got {model!r}")
    if model.nv == 0:
        raise ParameterError(f"{who}: model {model.name!r} has no degrees of freedom")
    if model.nq != model.nv:
        bad = [
            f"{model.names[j]} ({model.joints[j].shortname()}, nq={model.joints[j].nq}, nv={model.joints[j].nv})"
            for j in range(1, model.njoints)
            if model.joints[j].nq != model.joints[j].nv
        ]
        raise ParameterError(
            f"{who} needs Euclidean joint coordinates (nq == nv, seed Part I: revolute joints) so that "
            f"e = q - q_d; model {model.name!r} has nq={model.nq}, nv={model.nv}: joints {bad}"
        )
    return int(model.nv)


def _acceleration(p: TrajectoryPoint, who: str) -> tuple[Vector, Vector, Vector]:
    if p.qd is None or p.qdd is None:  # excluded by require_trajectory(order=2); a misbehaving trajectory
        raise ParameterError(f"{who}: the trajectory returned no qd_d/qdd_d although its order is 2")
    return p.q, p.qd, p.qdd


@kernel
def _nominal_torque(
    q: Vector,
    qd: Vector,
    q_d: Vector,
    qd_d: Vector,
    qdd_d: Vector,
    M0: NDArray[np.float64],
    C0: NDArray[np.float64],
    G0: Vector,
    mu: float,
    k_d: float,
) -> tuple[Vector, Vector, Vector, Vector]:
    """Eq 2's ``T_nom = M_0(q_d) edd_r + C_0(q_d, qd_d) ed_r + G_0(q_d) - k_d e_s`` (compiled).

    ``e = q - q_d``, ``ed = qd - qd_d``, ``ed_r = qd_d - mu e``, ``edd_r = qdd_d - mu ed``,
    ``e_s = ed + mu e``; ``M0`` is Pinocchio's ``crba`` (upper triangle).  Returns ``(e, ed, e_s, T_nom)``.
    """
    n = q.shape[0]
    e = q - q_d
    ed = qd - qd_d
    e_s = np.empty(n)
    ed_r = np.empty(n)
    edd_r = np.empty(n)
    for i in range(n):
        ed_r[i] = qd_d[i] - mu * e[i]
        edd_r[i] = qdd_d[i] - mu * ed[i]
        e_s[i] = ed[i] + mu * e[i]
    T = np.empty(n)
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += (M0[i, j] if i <= j else M0[j, i]) * edd_r[j]
        for j in range(n):
            acc += C0[i, j] * ed_r[j]
        T[i] = acc + G0[i] - k_d * e_s[i]
    return e, ed, e_s, T


class OnlineNominal:
    """``T_nom`` of eq 2 evaluated on line: three Pinocchio calls (``crba``, Coriolis matrix, gravity).

    Written exactly as the seed writes it:
    ``M_0(q_d) edd_r + C_0(q_d, qd_d) ed_r + G_0(q_d) - k_d e_s``.
    """

    def __init__(self, model: pin.Model, trajectory: Trajectory, *, k_d: float, mu: float) -> None:
        self.nv = arm_dimension(model, "OnlineNominal")
        self.model = pin.Model(model)
        self.data = self.model.createData()
        self.trajectory = require_trajectory(trajectory, self.nv, 2, "OnlineNominal")
        self.k_d = positive(k_d, "k_d")
        self.mu = positive(mu, "mu")

    def terms(self, t: float, q: Vector, qd: Vector) -> NominalTerms:
        """``e, ed, e_s, T_nom`` at time ``t`` and state ``(q, qd)`` (already validated)."""
        q_d, qd_d, qdd_d = _acceleration(self.trajectory(t), "OnlineNominal")
        if not q_d.shape == qd_d.shape == qdd_d.shape == q.shape:  # the kernel does not check its bounds
            raise ShapeError(f"OnlineNominal: the trajectory returned shapes {q_d.shape}, {qd_d.shape}, {qdd_d.shape}")
        model, data = self.model, self.data
        M0 = pin.crba(model, data, q_d)  # upper triangle
        C0 = pin.computeCoriolisMatrix(model, data, q_d, qd_d)
        G0 = pin.computeGeneralizedGravity(model, data, q_d)
        return NominalTerms(*_nominal_torque(q, qd, q_d, qd_d, qdd_d, M0, C0, G0, self.mu, self.k_d))


class PrecomputedNominal:
    """The model part of eq 2 tabulated along the desired trajectory (seed conclusion (iii), line 1047).

    Expanding ``ed_r = qd_d - mu e`` and ``edd_r = qdd_d - mu ed`` in eq 2,

        T_nom = tau_ff(t) - mu M_0(t) ed - mu C_0(t) e - k_d e_s,
        tau_ff(t) = M_0(q_d) qdd_d + C_0(q_d, qd_d) qd_d + G_0(q_d)   (= RNEA of the nominal model),

    with ``M_0(t) = M_0(q_d(t))`` and ``C_0(t) = C_0(q_d(t), qd_d(t))``.  The
    seed's "torque computations in the model-based portion" cannot all be done
    off line because ``edd_r`` and ``ed_r`` contain the measured errors; what
    depends on ``t`` alone is the vector ``tau_ff`` and the two matrices
    ``M_0, C_0``.  They are tabulated on a :class:`TimeGrid`; on line the law
    then needs two matrix-vector products and no dynamics call.

    At a grid time the result equals :class:`OnlineNominal` to round-off.
    Between grid times the three tables are interpolated linearly, which
    errs by at most ``dt^2/8`` times the second time derivative of the
    tabulated quantity (for the seed's ``q_d = 0.1 cos 10t`` the feedforward
    is about ``100 sin 10t`` N m, so with ``dt = 0.001`` up to ``1.3e-3`` N m).  Use the control period as ``dt``.  A
    time outside the grid raises :class:`~formulations.errors.ParameterError`.
    """

    def __init__(self, model: pin.Model, trajectory: Trajectory, *, k_d: float, mu: float, grid: TimeGrid) -> None:
        self.nv = arm_dimension(model, "PrecomputedNominal")
        self.trajectory = require_trajectory(trajectory, self.nv, 2, "PrecomputedNominal")
        self.k_d = positive(k_d, "k_d")
        self.mu = positive(mu, "mu")
        try:
            t_end, dt, t_start = (float(x) for x in TimeGrid(*grid))
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"grid must be a TimeGrid(t_end, dt, t_start=0.0), got {grid!r}") from exc
        dt = positive(dt, "grid.dt")
        if not (math.isfinite(t_start) and math.isfinite(t_end)) or t_end <= t_start:
            raise ParameterError(f"grid must have finite t_end > t_start, got {grid!r}")
        count = math.ceil((t_end - t_start) / dt - 1e-9) + 1
        if count > 10_000_000:
            raise ParameterError(f"grid {grid!r} has {count} nodes; use a coarser dt or a shorter span")
        self.t_start, self.dt = t_start, dt
        self.times = t_start + dt * np.arange(count)
        work = pin.Model(model)
        data = work.createData()
        n = self.nv
        self.feedforward = np.empty((count, n))
        self.M0 = np.empty((count, n, n))
        self.C0 = np.empty((count, n, n))
        for k, tk in enumerate(self.times):
            q_d, qd_d, qdd_d = _acceleration(self.trajectory(float(tk)), "PrecomputedNominal")
            self.feedforward[k] = pin.rnea(work, data, q_d, qd_d, qdd_d)
            self.M0[k] = mass_matrix(work, data, q_d)
            self.C0[k] = coriolis_matrix(work, data, q_d, qd_d)

    def tables_at(self, t: float) -> tuple[Vector, NDArray[np.float64], NDArray[np.float64]]:
        """``(tau_ff, M_0, C_0)`` at ``t``: exact at grid times, linearly interpolated between them."""
        s = (t - self.t_start) / self.dt
        last = len(self.times) - 1
        if s < -1e-9 or s > last + 1e-9:
            raise ParameterError(
                f"t={t} is outside the precomputed grid [{self.times[0]}, {self.times[-1]}]; "
                "build the law with a longer TimeGrid"
            )
        k = round(s)
        if abs(s - k) <= 1e-9:
            k = min(max(k, 0), last)
            return self.feedforward[k], self.M0[k], self.C0[k]
        k = min(math.floor(s), last - 1)
        w = s - k
        return (
            (1 - w) * self.feedforward[k] + w * self.feedforward[k + 1],
            (1 - w) * self.M0[k] + w * self.M0[k + 1],
            (1 - w) * self.C0[k] + w * self.C0[k + 1],
        )

    def terms(self, t: float, q: Vector, qd: Vector) -> NominalTerms:
        """``e, ed, e_s, T_nom`` at time ``t`` and state ``(q, qd)`` from the tables."""
        tau_ff, M0, C0 = self.tables_at(t)
        p = self.trajectory(t)
        q_d, qd_d, _ = _acceleration(p, "PrecomputedNominal")
        e, ed = q - q_d, qd - qd_d
        e_s = ed + self.mu * e
        return NominalTerms(e, ed, e_s, tau_ff - self.mu * (M0 @ ed + C0 @ e) - self.k_d * e_s)


class JointSpaceController(Law):
    """A joint-space torque law ``tau = law(t, q, qd)`` that keeps a record of its last evaluation.

    :meth:`step` validates the state (shapes ``(nv,)``, finite) and returns a
    :class:`LawSignals`; :meth:`torque` returns its ``tau``; :meth:`signals`
    returns the record of the last call (``None`` before the first call and
    after :meth:`reset`).  Call it once per control period with
    non-decreasing ``t``: the law is meant to be sampled and its torque held
    (zero-order hold) until the next call.
    """

    nv: int

    def __init__(self) -> None:
        self._last: LawSignals | None = None

    @abstractmethod
    def _evaluate(self, t: float, q: Vector, qd: Vector) -> LawSignals: ...

    def step(self, t: float, q: ArrayLike, qd: ArrayLike) -> LawSignals:
        """Evaluate the law at time ``t`` and state ``(q, qd)``; return (and keep) its signals."""
        t = finite(t, "t")
        return self._step(t, as_vector(q, self.nv, "q"), as_vector(qd, self.nv, "qd"))

    def _step(self, t: float, q: Vector, qd: Vector) -> LawSignals:
        """:meth:`step` on a checked time and state."""
        rec = self._evaluate(t, q, qd)
        if not np.isfinite(rec.tau).all():
            raise NonFiniteError(f"{type(self).__name__} produced a non-finite torque {rec.tau} at t={t}")
        self._last = rec
        return rec

    def torque(self, t: float, q: ArrayLike, qd: ArrayLike) -> Vector:
        """The joint torque ``T`` at time ``t`` and state ``(q, qd)`` (closed form, shape ``(nv,)``)."""
        return self.step(t, q, qd).tau.copy()

    def signals(self) -> LawSignals | None:
        """The record of the last :meth:`step`/:meth:`torque` call, or ``None``."""
        return self._last

    def reset(self) -> None:
        """Forget the last record (and, for adaptive laws, restore the initial estimates)."""
        self._last = None

    # ------------------------------------------------------------------ the one law interface
    def check(self, assembly: Assembly) -> None:
        """A Part I law needs an assembly of arms only, with as many joints as its model."""
        who = type(self).__name__
        if self.nv != assembly.n_actuated or assembly.nq != assembly.nv or assembly.nv != self.nv:
            raise ShapeError(
                f"law/assembly mismatch: {who} has nv={self.nv} joints but the controller's nominal_assembly has "
                f"n_actuated={assembly.n_actuated} actuated joints (nq={assembly.nq}, nv={assembly.nv}); a Part I law "
                "needs an assembly of arms only, with as many joints as its model"
            )

    def reason(self, realization: str) -> str:
        return (
            "seed Part I laws are joint torques (eq 2: T = T_nom + T_rob, the robust term bounds the torque "
            "error of the uncertain model, eq 3): no task acceleration or force to state; the torque is the "
            "QP's target tau*"
        )

    def update(self, t: float, m: StepContext, realization: str) -> Demand:
        """The law's torque at the measured state: the QP's target ``tau*``."""
        rec = self._step(finite(t, "t"), m.q, m.v)  # the context's state is checked
        estimate = None if rec.a_hat is None or rec.b_hat is None else np.concatenate((rec.a_hat, rec.b_hat))
        return Demand(rec, tau=rec.tau, error=rec.e, sliding=rec.e_s, estimate=estimate)


class JointSpaceLaw(JointSpaceController):
    """``T = T_nom + T_rob`` (eq 2): the nominal law plus a robust term supplied by a subclass.

    ``model`` is the nominal model (``Theta_0``; the law keeps its own copy),
    ``trajectory`` a :class:`~qphybrid.laws.trajectory.Trajectory` with two
    derivatives.  With ``precompute=TimeGrid(...)`` the model part is
    tabulated (:class:`PrecomputedNominal`), else evaluated on line
    (:class:`OnlineNominal`).
    """

    def __init__(
        self,
        model: pin.Model,
        trajectory: Trajectory,
        *,
        k_d: float,
        mu: float,
        precompute: TimeGrid | None = None,
    ) -> None:
        super().__init__()
        who = type(self).__name__
        self.nv = arm_dimension(model, who)
        self.trajectory = require_trajectory(trajectory, self.nv, 2, who)
        self.k_d = positive(k_d, "k_d" if who == "NominalLaw" else "k_u")
        self.mu = positive(mu, "mu")
        self.nominal: OnlineNominal | PrecomputedNominal
        if precompute is None:
            self.nominal = OnlineNominal(model, self.trajectory, k_d=self.k_d, mu=self.mu)
        else:
            self.nominal = PrecomputedNominal(model, self.trajectory, k_d=self.k_d, mu=self.mu, grid=precompute)

    @abstractmethod
    def _robust(self, t: float, e: Vector, ed: Vector, e_s: Vector) -> RobustPart: ...

    def _evaluate(self, t: float, q: Vector, qd: Vector) -> LawSignals:
        e, ed, e_s, T_nom = self.nominal.terms(t, q, qd)
        rob = self._robust(t, e, ed, e_s)
        return LawSignals(
            t,
            e,
            ed,
            e_s,
            T_nom,
            rob.T_rob,
            T_nom + rob.T_rob,
            xi=rob.xi,
            phi_r=rob.phi_r,
            phi_u=rob.phi_u,
            a_hat=rob.a_hat,
            b_hat=rob.b_hat,
        )


class NominalLaw(JointSpaceLaw):
    """The nominal law alone, ``T = T_nom`` (eq 2 with ``T_rob = 0``, line 233: "If T_rob = 0 ...").

    With an exact model (``Theta_0 = Theta``) and ``T_u = 0``, ``dR_r`` (4)
    vanishes at ``e = ed = 0`` and is Lipschitz in ``(e, ed)`` near it, so the
    origin of (3) is locally exponentially stable: ``e_s`` decays at about
    ``k_d / sigma_max(M)`` and then ``e`` at the rate ``mu`` (Lemma 3 with
    ``gamma -> 0``).
    """

    def __init__(
        self,
        model: pin.Model,
        trajectory: Trajectory,
        *,
        k_d: float,
        mu: float,
        precompute: TimeGrid | None = None,
    ) -> None:
        super().__init__(model, trajectory, k_d=k_d, mu=mu, precompute=precompute)

    def _robust(self, t: float, e: Vector, ed: Vector, e_s: Vector) -> RobustPart:
        return RobustPart(np.zeros(self.nv))
