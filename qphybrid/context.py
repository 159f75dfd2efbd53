r"""One evaluation of the controller's model per control step: :class:`StepContext`.

Everything downstream of the measurement reads the state's kinematics and dynamics from
here, computed once per step (``docs/architecture.md``, "One control step"):

- ``M``, ``h`` (``pin.computeAllTerms``: also the world joint Jacobians, the placements and
  the classical accelerations at ``qdd = 0`` that frame Jacobians and drifts read);
- ``J_c``, its drift ``J_c' qd`` and, when asked for, ``Phi(q)``, from the one constraint
  kernel (:class:`formulations.constraint_kernel.ConstraintKernel`, which the plant uses too);
- the grasp offsets ``r_i``, the grasp matrix ``Q_s`` (seed Part III eq 9), and the
  internal-force projector of a metric (eq 28), each computed on first use and kept
  until the next :meth:`StepContext.update`;
- the measured forces of the step (:attr:`surface_forces`, :attr:`grasp_wrenches`).

The laws, the QP's terms and the decoding of its solution read one context; none of them
calls Pinocchio's kinematics again.  A context belongs to one controller (its own
``pin.Data``); do not share it between threads.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from formulations._checks import as_vector
from formulations.assembly import Assembly
from formulations.constraint_kernel import LWA, ConstraintKernel
from formulations.errors import ParameterError, ShapeError, UnknownNameError
from formulations.grasp import generalized_inverse_unchecked, grasp_matrix_unchecked, internal_projector_unchecked
from formulations.surfaces import Surface, SurfacePoint

Array = NDArray[np.float64]

__all__ = ["StepContext", "joint_columns"]


def joint_columns(assembly: Assembly, joints: tuple[str, ...] | None) -> NDArray[np.intp]:
    """Velocity indices of the named joints of ``assembly`` (``None``: the actuated joints, in order)."""
    if joints is None:
        return assembly.actuated_v
    model = assembly.model
    cols: list[int] = []
    for name in joints:
        if not model.existJointName(name):
            raise UnknownNameError("joint", name, [n for n in model.names[1:]])
        jm = model.joints[model.getJointId(name)]
        cols.extend(range(jm.idx_v, jm.idx_v + jm.nv))
    return np.asarray(cols, dtype=np.intp)


class StepContext:
    """The state of one control step and what was computed from it (see the module docstring).

    Attributes (valid after :meth:`update`, views into fixed memory: copy what you keep):
        t, q, v: the sample time and the measured state.
        M, h: the joint-space inertia and nonlinear effects ``C qd + G`` (seed Part II eq 9a).
        J, drift: the stacked constraint Jacobian and ``J_c' qd`` (constraint-block order).
        phi: ``Phi(q)`` (only when :meth:`update` was asked for the residual).
        surface_forces, grasp_wrenches: the measured forces handed in with the state.
        step: how many updates this context has seen.
    """

    def __init__(self, assembly: Assembly) -> None:
        self.assembly = assembly
        self.model = assembly.model
        self.data = assembly.create_data()
        self.kernel = ConstraintKernel(assembly, self.model, self.data)
        nc, nv = assembly.n_constraints, assembly.nv
        self.nc, self.nv, self.na = nc, nv, assembly.n_actuated
        self.J = np.zeros((nc, nv))
        self.drift = np.zeros(nc)
        self.phi = np.zeros(nc)
        self._rows = self.kernel.bind(self.J, self.drift)
        # Pinocchio keeps data.M and data.nle in place: these views stay valid across updates
        self.M: Array = self.data.M
        self.h: Array = self.data.nle
        self.t = 0.0
        self.q: Array = np.zeros(assembly.nq)
        self.v: Array = np.zeros(nv)
        self.surface_forces: Mapping[str, float] | Any = None
        self.grasp_wrenches: Mapping[str, Any] | Any = None
        self.step = 0
        #: the metric ``W`` in which laws measure internal forces (None: Moore-Penrose); set by the controller
        self.internal_metric: Array | None = None
        self.grasp_kinds = tuple(b.kind for b in assembly.constraint_blocks if b.kind != "surface")
        #: the object is a root body of the model (its frames' Jacobians have no arm columns)
        oj = assembly.object_joint
        self.object_root = bool(oj > 0 and self.model.parents[oj] == 0)
        self._cache: dict[Any, Any] = {}
        self._inverses: dict[int, tuple[Array, Array]] = {}
        #: what does not change with the state (e.g. a frame's parent joint), kept across steps
        self.constants: dict[Any, Any] = {}
        self._frame_ids: dict[str, int] = {}
        self._joint_cols: dict[tuple[str, ...] | None, NDArray[np.intp]] = {None: assembly.actuated_v}

    def update(
        self,
        q: Array,
        v: Array,
        t: float = 0.0,
        *,
        surface_forces: Any = None,
        grasp_wrenches: Any = None,
        residual: bool = False,
    ) -> StepContext:
        """Evaluate the model at ``(q, v)`` (already checked arrays of the right sizes); returns ``self``."""
        self.t, self.q, self.v = t, q, v
        self.surface_forces, self.grasp_wrenches = surface_forces, grasp_wrenches
        pin.computeAllTerms(self.model, self.data, q, v)
        if self.nc:
            self._rows.fill()
            if residual:
                self.kernel.residual(self.phi)
        self._cache.clear()
        self.step += 1
        return self

    # ------------------------------------------------------------------ grasp geometry (once per step)
    @property
    def grasp_offsets(self) -> Array:
        """``r_i = p_i - p_c`` (world), one row per grasp in constraint order (seed Part III eq 9)."""
        r = self._cache.get("r")
        if r is None:
            r = self._cache["r"] = self.kernel.grasp_offsets()
        return r

    @property
    def grasp_matrix(self) -> Array:
        """``Q_s`` at this step's offsets, columns in constraint order (seed Part III eqs 8-9, sign corrected)."""
        Q = self._cache.get("Q")
        if Q is None:
            Q = self._cache["Q"] = grasp_matrix_unchecked(self.grasp_offsets, self.grasp_kinds)
        return Q

    def generalized_inverse(self, W: Array | None = None) -> Array:
        """``Q_W^+ = W^-1 Q^T (Q W^-1 Q^T)^-1`` at this step (``W=None``: Moore-Penrose), cached per ``W``.

        The minimizer of ``F^T W F`` under ``Q_s F = F_o`` is ``Q_W^+ F_o`` (seed Part III eq 28).
        ``W`` is a constant metric: its inverse is computed once per context.
        """
        key = ("Q+", id(W))
        Qp = self._cache.get(key)
        if Qp is None:
            Qp = self._cache[key] = generalized_inverse_unchecked(self.grasp_matrix, self.metric_inverse(W))
        return Qp

    def metric_inverse(self, W: Array | None) -> Array | None:
        """``W^-1`` of a constant metric (None for None), computed once per context."""
        if W is None:
            return None
        held = self._inverses.get(id(W))
        if held is None or held[0] is not W:
            held = (W, np.asarray(np.linalg.inv(W), dtype=float))
            self._inverses[id(W)] = held
        return held[1]

    def internal_projector(self, W: Array | None = None) -> Array:
        """``P_W = I - Q_W^+ Q_s``: the internal part of the stacked wrenches in the metric ``F^T W F``.

        ``W=None`` is Moore-Penrose (seed Part III eq 28); cached per ``W`` for the step.
        """
        key = ("P", id(W))
        P = self._cache.get(key)
        if P is None:
            P = self._cache[key] = internal_projector_unchecked(self.generalized_inverse(W), self.grasp_matrix)
        return P

    def cached(self, key: Any, make: Any) -> Any:
        """``make()`` once per step under ``key`` (for quantities several readers need)."""
        value = self._cache.get(key)
        if value is None:
            value = self._cache[key] = make()
        return value

    # ------------------------------------------------------------------ the measured forces
    def surface_force(self, k: int, who: str) -> float:
        """The measured normal force of surface contact ``k`` [N] (``who`` names the law asking)."""
        name = f"contact{k}"
        sf = self.surface_forces
        if sf is None:
            raise ParameterError(
                f"{who} needs the measured normal force of {name!r}: pass "
                f"forces=Forces(surface_forces={{{name!r}: f}}) (or the plant), or a Measurement with surface_forces"
            )
        if isinstance(sf, Mapping):
            if name not in sf:
                raise UnknownNameError("surface contact in the measured forces", name, list(sf))
            return float(sf[name])
        arr = np.atleast_1d(np.asarray(sf, dtype=float))
        if arr.ndim != 1 or arr.size <= k:
            raise ShapeError(f"surface_forces must have an entry for contact {k}, got shape {arr.shape}")
        return float(as_vector(arr, None, "surface_forces")[k])

    def measured_wrenches(self, who: str) -> Mapping[str, Any] | Any:
        """The measured grasp wrenches (a mapping arm -> wrench, or the stack in arm order)."""
        if self.grasp_wrenches is None:
            raise ParameterError(
                f"{who} needs the measured grasp wrenches: pass forces=Forces(grasp_wrenches={{arm: wrench}}) "
                "(or the plant), or a Measurement with grasp_wrenches"
            )
        return self.grasp_wrenches

    # ------------------------------------------------------------------ name lookups (cached)
    def frame_id(self, name: str) -> int:
        """The id of frame ``name``; :class:`~formulations.errors.UnknownNameError` lists the frames otherwise."""
        fid = self._frame_ids.get(name)
        if fid is None:
            if not self.model.existFrame(name):
                raise UnknownNameError("frame", name, [f.name for f in self.model.frames])
            fid = self._frame_ids[name] = int(self.model.getFrameId(name))
        return fid

    def joint_columns(self, joints: tuple[str, ...] | None) -> NDArray[np.intp]:
        """Velocity indices of the named joints (``None``: the actuated joints, in order)."""
        cols = self._joint_cols.get(joints)
        if cols is None:
            cols = self._joint_cols[joints] = joint_columns(self.assembly, joints)
        return cols

    # ------------------------------------------------------------------ frames (kinematics already computed)
    def frame_jacobian(self, frame: int) -> Array:
        """The ``LOCAL_WORLD_ALIGNED`` Jacobian of ``frame`` (also updates ``data.oMf[frame]``)."""
        return pin.getFrameJacobian(self.model, self.data, frame, LWA)

    def frame_acceleration(self, frame: int) -> Array:
        """The classical acceleration ``[a; alpha]`` of ``frame`` at ``qdd = 0`` (world axes)."""
        return pin.getFrameClassicalAcceleration(self.model, self.data, frame, LWA).vector

    def frame_velocity(self, frame: int) -> pin.Motion:
        """The twist of ``frame`` (world axes, at its origin)."""
        return pin.getFrameVelocity(self.model, self.data, frame, LWA)

    def _table_row(self, frame: int) -> int:
        """The row of ``frame`` in the constraint kernel's frame table (computed in :meth:`update`), or -1."""
        table = self.kernel.table
        return -1 if table is None or not self.nc else table.index.get(frame, -1)

    def frame_motion(self, frame: int) -> tuple[Array, Array]:
        """``frame``'s ``LOCAL_WORLD_ALIGNED`` Jacobian and classical acceleration ``[a; alpha]`` at ``qdd = 0``.

        A constraint frame's are those the step's constraint rows were read from (views, valid for
        this step); any other frame's come from Pinocchio (which also updates ``data.oMf[frame]``).
        """
        k = self._table_row(frame)
        if k >= 0:
            table = self.kernel.table
            assert table is not None  # k >= 0
            return table.jacobians[k], table.motions[k, :6]
        return self.frame_jacobian(frame), self.frame_acceleration(frame)

    def surface_point(self, frame: int, surface: Surface) -> tuple[Array, Array, SurfacePoint]:
        """``(p, pdot, surface.evaluate(p, pdot))`` of ``frame``'s origin on ``surface``, once per step."""
        key = ("surface", frame, id(surface))
        hit: tuple[Array, Array, SurfacePoint] | None = self._cache.get(key)
        if hit is None:
            k = self._table_row(frame)
            if k >= 0:  # a constraint frame: its origin and velocity from the step's frame table
                table = self.kernel.table
                assert table is not None  # k >= 0
                m = table.motions[k, 6:].copy()
                p, pdot = m[:3], m[3:]
            else:
                p = pin.updateFramePlacement(self.model, self.data, frame).translation
                pdot = pin.getFrameVelocity(self.model, self.data, frame, LWA).linear
            hit = self._cache[key] = (p, pdot, surface.evaluate(p, pdot))
        return hit

    def frame_placement(self, frame: int) -> pin.SE3:
        """``oMf`` of ``frame`` at this step."""
        return pin.updateFramePlacement(self.model, self.data, frame)
