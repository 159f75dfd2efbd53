"""Load-sharing metrics as QP objective pieces (``docs/conventions.md``: load distribution names its metric).

Seed Part III eq 28 splits the stacked grasp wrenches as
``F_s = Q_s^+ F_o + S f_cl``: a particular solution that moves the object plus
internal (null-space) wrenches.  Which particular solution is "best" is a
metric; the per-step QP (:mod:`qphybrid.qp`) realizes it as one objective term:

- ``"pinv"``: ``F^T F`` (sum of ``|f_i|^2 + |tau_i|^2``), the seed's
  Moore-Penrose choice.  Not unit- or reference-point-invariant.
- ``"inertia"``: ``F^T M_v^-1 F`` with the virtual grasp inertia ``M_v`` of
  :func:`formulations.grasp.virtual_inertia` (Erhart & Hirche, free of internal
  stress).
- ``"weighted"``: ``F^T W F`` with a user's SPD ``W``.
- ``"torque"``: ``tau^T diag(1/tau_max^2) tau`` on the joint torques, so that an
  arm with lower limits carries less.  It acts on the torques, not on ``F``.

For the first three, the minimizer of ``F^T W F`` subject to ``Q_s F = F_o`` is
``W^-1 Q^T (Q W^-1 Q^T)^-1 F_o``, i.e. exactly
``formulations.grasp.distribute(F_o, Q, metric, M=, W=)`` (``W = M_v^-1`` for
``"inertia"``); this is what makes the QP's no-limit answer equal the closed
form.  With a commanded internal wrench ``f*`` (in the null space of ``Q_s``) the
term becomes ``(F - f*)^T W (F - f*)``, whose constrained minimizer is
``Q_W^+ F_o + f*``: ``Q_s^+ F_o + S f_int*`` in the named metric (``docs/qp.md``).

Each piece is a small NamedTuple ``Objective(H, c)`` meaning ``1/2 x^T H x + c^T x``
on the block it names (pink/mink style), or the projector that defines the
internal force of a metric.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import cho_factor, cho_solve

from formulations._checks import as_spd, positive
from formulations.assembly import Assembly
from formulations.errors import ParameterError, UnknownNameError
from formulations.grasp import virtual_inertia

Array = NDArray[np.float64]

#: The metrics the QP understands (the three of ``formulations.grasp.METRICS`` plus ``"torque"``).
LOAD_SHARING_METRICS: Final[tuple[str, ...]] = ("pinv", "inertia", "weighted", "torque")


class Objective(NamedTuple):
    """``1/2 x^T H x + c^T x`` on one block of the QP's variables."""

    H: Array
    c: Array


@dataclass(frozen=True, eq=False)
class LoadSharing:
    """A named load-sharing metric and its data (validated here, not at solve time).

    Args:
        metric: ``"pinv"``, ``"inertia"``, ``"weighted"`` or ``"torque"``.
        weight: the term's weight in the QP objective (> 0).  It only trades off
            against terms that also move the grasp wrenches (soft object tasks,
            surface-force and torque targets); the split among the arms is the
            metric's whatever the weight.
        W: ``"weighted"`` only: the SPD ``(n_g, n_g)`` weight of ``F^T W F``.
        M: ``"inertia"`` only: the SPD virtual grasp inertia ``M_v`` (world
            frame, constant).  Default: ``virtual_inertia(r, masses)`` of the
            assembly's grasp offsets with the default isotropic rotational
            inertias, which is independent of the object's orientation, so it is
            computed once.
        masses: ``"inertia"`` only: the virtual masses (scalar or one per
            grasp), default equal.  Only their ratios matter.
    """

    metric: str = "pinv"
    weight: float = 1e-4
    W: Array | None = None
    M: Array | None = None
    masses: float | Array | None = None

    def __post_init__(self) -> None:
        if self.metric not in LOAD_SHARING_METRICS:
            raise UnknownNameError("load-sharing metric", self.metric, LOAD_SHARING_METRICS)
        object.__setattr__(self, "weight", positive(self.weight, "load_sharing weight"))
        if self.metric == "weighted" and self.W is None:
            raise ParameterError('load-sharing metric "weighted" needs W, an SPD (n_g x n_g) weight; got W=None')
        if self.W is not None and self.metric != "weighted":
            raise ParameterError(f"W is only used by the 'weighted' metric, not {self.metric!r}")
        if (self.M is not None or self.masses is not None) and self.metric != "inertia":
            raise ParameterError(f"M and masses are only used by the 'inertia' metric, not {self.metric!r}")
        if self.M is not None and self.masses is not None:
            raise ParameterError("give the virtual inertia M or the virtual masses, not both")
        for name in ("W", "M"):
            val = getattr(self, name)
            if val is not None:
                arr = np.asarray(val, dtype=float)
                if arr.ndim != 2 or arr.shape[0] != arr.shape[1]:
                    raise ParameterError(f"load_sharing {name} must be a square matrix, got shape {arr.shape}")
                object.__setattr__(self, name, as_spd(arr, arr.shape[0], f"load_sharing {name}"))

    @classmethod
    def named(cls, spec: str | LoadSharing) -> LoadSharing:
        """``spec`` itself, or ``LoadSharing(spec)`` for a metric name."""
        if isinstance(spec, LoadSharing):
            return spec
        if isinstance(spec, str):
            return cls(spec)
        raise ParameterError(f"load_sharing must be a metric name or a LoadSharing, got {type(spec).__name__}")


def grasp_layout(assembly: Assembly) -> tuple[list[int], list[str]]:
    """Rows of the grasp wrenches in ``lam`` (constraint-block order) and the grasp kinds."""
    rows: list[int] = []
    kinds: list[str] = []
    for b in assembly.constraint_blocks:
        if b.kind != "surface":
            rows.extend(range(b.rows.start, b.rows.stop))
            kinds.append(b.kind)
    return rows, kinds


def local_grasp_offsets(assembly: Assembly) -> Array:
    """Grasp offsets in the object frame (rows as :meth:`Assembly.grasp_offsets`, but orientation-free)."""
    rows = []
    for b in assembly.constraint_blocks:
        if b.kind != "surface":
            rows.append(np.asarray(assembly.model.frames[b.frame_a].placement.translation, dtype=float))
    out = np.array(rows).reshape(-1, 3)
    return out[:, :2] if assembly.planar else out


def wrench_weight(spec: LoadSharing, assembly: Assembly) -> Array:
    """The constant matrix ``W`` of the term ``F^T W F`` (``I``, ``M_v^-1`` or the user's ``W``).

    Raises:
        ParameterError: ``"torque"`` (it has no wrench weight), no grasps, or a
            user matrix of the wrong size.
    """
    rows, _ = grasp_layout(assembly)
    n_g = len(rows)
    if spec.metric == "torque":
        raise ParameterError("the 'torque' metric weights joint torques, not grasp wrenches")
    if n_g == 0:
        raise ParameterError(f"load sharing {spec.metric!r} needs grasps; the assembly has none")
    if spec.metric == "pinv":
        return np.eye(n_g)
    if spec.metric == "weighted":
        W = spec.W
        if W is None or W.shape != (n_g, n_g):
            raise ParameterError(
                f"load_sharing W must be ({n_g}, {n_g}) for this assembly, got {None if W is None else W.shape}"
            )
        return W.copy()
    if spec.M is not None:
        if spec.M.shape != (n_g, n_g):
            raise ParameterError(f"load_sharing M must be ({n_g}, {n_g}) for this assembly, got {spec.M.shape}")
        Mv = spec.M
    else:
        Mv = default_virtual_inertia(assembly, spec.masses)
    return np.asarray(cho_solve(cho_factor(Mv), np.eye(n_g)), dtype=float)


def default_virtual_inertia(assembly: Assembly, masses: float | ArrayLike | None = None) -> Array:
    """``virtual_inertia`` of the grasp offsets with isotropic default inertias (orientation-independent).

    With the default rotational inertias ``J_i = m_i rho^2 I`` (see
    :func:`formulations.grasp.virtual_inertia`) ``M_v`` depends only on the
    lengths ``|r_i|``, which a rigid grasp keeps, so the object-frame offsets
    give the same matrix as the world-frame ones at any configuration.
    """
    r = local_grasp_offsets(assembly)
    _, kinds = grasp_layout(assembly)
    m: float | ArrayLike = 1.0 if masses is None else masses
    return virtual_inertia(r, m, kinds=kinds)


def wrench_objective(W: Array, f_int: Array | None = None) -> Objective:
    """``(F - f*)^T W (F - f*)`` as ``Objective(2 W, -2 W f*)`` (``f* = 0`` without a target)."""
    c = np.zeros(W.shape[0]) if f_int is None else -2.0 * (W @ f_int)
    return Objective(2.0 * W, c)


def torque_scale(upper: Array, lower: Array) -> Array:
    """``1 / tau_max^2`` per joint for the ``"torque"`` metric, ``tau_max = max(|lower|, |upper|)``.

    Raises:
        ParameterError: a joint without a finite, nonzero limit.
    """
    tau_max = np.maximum(np.abs(upper), np.abs(lower))
    bad_mask = ~np.isfinite(tau_max) | (tau_max <= 0) | (tau_max >= 1e30)  # 1e30: the solvers' infinity
    if np.any(bad_mask):
        bad = np.flatnonzero(bad_mask).tolist()
        raise ParameterError(f"the 'torque' metric needs finite, nonzero torque limits; joints {bad} have none")
    return np.asarray(1.0 / tau_max**2, dtype=float)


def torque_objective(scale: Array, tau_target: Array | None = None) -> Objective:
    """``sum scale_i tau_i^2`` as an :class:`Objective` on the torques."""
    H = np.diag(2.0 * scale)
    c = np.zeros(scale.size) if tau_target is None else -2.0 * scale * tau_target
    return Objective(H, c)


def internal_projector(Q: Array, W: Array | None = None) -> Array:
    """``P = I - Q_W^+ Q``: the internal-force part of ``F`` in the metric ``F^T W F`` (``W=None``: Moore-Penrose).

    ``Q_W^+ = W^-1 Q^T (Q W^-1 Q^T)^-1`` as in
    :func:`formulations.grasp.generalized_inverse`; ``Q P = 0`` and ``P f = f``
    for any ``f`` in the null space of ``Q``.  ``P F`` equals
    ``formulations.grasp.internal_force(F, Q, metric)``.
    """
    n = Q.shape[1]
    X = Q.T if W is None else cho_solve(cho_factor(W), Q.T)
    Qp = X @ np.linalg.solve(Q @ X, np.eye(Q.shape[0]))
    return np.asarray(np.eye(n) - Qp @ Q, dtype=float)


__all__ = [
    "LOAD_SHARING_METRICS",
    "LoadSharing",
    "Objective",
    "default_virtual_inertia",
    "grasp_layout",
    "internal_projector",
    "local_grasp_offsets",
    "torque_objective",
    "torque_scale",
    "wrench_objective",
    "wrench_weight",
]
