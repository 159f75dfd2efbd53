"""The one constraint kernel: stacked ``J_c``, ``J_c' qd``, ``Phi(q)`` and the grasp offsets of an assembly.

Every user of the closure constraints reads them here: the plant's KKT solve and
projection (:mod:`sim.kkt`, :mod:`sim.projection`), the controller's step context
(:mod:`qphybrid.context`), and the checked functions of :mod:`formulations.dynamics`
(which add input checks and the kinematics pass).  :class:`ConstraintKernel` works
on a ``pin.Data`` whose kinematics are current and never checks its inputs:

- a grasp (weld, or a selection of its rows) between frames ``a`` (the grasp
  point on the object) and ``b`` (the arm's tool): ``J_a - J_b`` in
  ``LOCAL_WORLD_ALIGNED``, the drift ``a_a - a_b`` of the classical frame
  accelerations at ``qdd = 0``, and the residual ``[p_a - p_b; R_b log3(R_b^T R_a)]``;
- a rigid surface ``phi(p) = 0`` at a contact frame: the row ``n^T J_p``, the
  normal drift (with the curvature term for a curved surface), and the
  normalized residual ``phi(p) / |grad phi(p)|`` (seed Part II eqs 15-16);
- the grasp offsets ``r_i = p_i - p_c`` from the object's CoM to each grasp point
  (seed Part III eq 9; ``docs/conventions.md``).

The frames' Jacobians, drifts and placements are read in one compiled pass
(:class:`FrameTable`) from the joint quantities Pinocchio keeps in ``data``
(:func:`joint_memory`: ``data.J``, ``oMi``, ``v``, ``a``), with the numbers of
``pin.getFrameJacobian`` / ``getFrameClassicalAcceleration`` / ``updateFramePlacement``
to round-off; a model with mimic joints, or a ``data`` laid out otherwise, keeps
those calls.

Sign of the multipliers: see :mod:`formulations.dynamics`.
"""

from __future__ import annotations

import ctypes
import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from formulations.assembly import Assembly
from formulations.jit import kernel
from formulations.surfaces import Plane, Surface

FloatArray = NDArray[np.float64]
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: ``prec / tol`` of the weld certificate in :meth:`ConstraintKernel.residual_within`: 1 / (2 sqrt(3)).
_CERTIFICATE = 0.5 / math.sqrt(3.0)


class ConstraintRows(NamedTuple):
    """The rigid constraints at one state: ``J qdd + drift = 0`` and the position residual ``Phi``."""

    J: FloatArray
    drift: FloatArray
    residual: FloatArray


class Grasp(NamedTuple):
    """A grasp's rows: ``rows`` of the stack, between frames ``frame_a`` (object) and ``frame_b`` (tool)."""

    name: str
    arm: str
    rows: slice
    frame_a: int
    frame_b: int
    selection: NDArray[np.intp] | None  # None: all 6 rows


class RigidSurface(NamedTuple):
    """A rigid surface contact's row ``row`` at frame ``frame``; ``plane`` is ``(unit normal, offset)`` for a Plane."""

    name: str
    row: int
    frame: int
    surface: Surface
    plane: tuple[FloatArray, float] | None


# ------------------------------------------------------------------ frame kinematics read from pin.Data's memory
class JointMemory(NamedTuple):
    """Views of a ``pin.Data``'s per-joint arrays, fixed for the life of the data (Pinocchio never reallocates them).

    ``oMi`` and ``oMf``: one row per joint / frame, ``[R (column-major, 9); p (3)]``; ``v`` and ``a``: the joint
    twists and spatial accelerations in the joint's frame, one row ``[linear; angular]`` per joint; ``J``: the
    world joint Jacobians ``data.J`` (``6 x nv``, column-major).  ``data`` is the owner of that memory, held
    here so that it outlives the views (keep the tuple, not a view alone).
    """

    oMi: FloatArray
    oMf: FloatArray
    v: FloatArray
    a: FloatArray
    J: FloatArray
    data: pin.Data


def _address(a: FloatArray) -> int:
    return int(a.__array_interface__["data"][0])


def _rows_view(first: FloatArray, n: int, width: int) -> FloatArray:
    """``n x width`` doubles starting at ``first``'s memory (owned by the ``pin.Data``)."""
    buf = (ctypes.c_double * (n * width)).from_address(_address(first))
    return np.frombuffer(memoryview(buf), dtype=np.float64).reshape(n, width)


def joint_memory(data: pin.Data) -> JointMemory | None:
    """:class:`JointMemory` of ``data``, or None when its memory is not laid out as expected (then the
    Pinocchio calls are used).  Every row's address is checked against Pinocchio's own element views."""
    if len(data.oMi) == 0 or len(data.oMf) == 0:
        return None
    oMi = _rows_view(data.oMi[0].rotation, len(data.oMi), 12)
    oMf = _rows_view(data.oMf[0].rotation, len(data.oMf), 12)
    v = _rows_view(data.v[0].linear, len(data.v), 6)
    a = _rows_view(data.a[0].linear, len(data.a), 6)
    for view, items in ((oMi, data.oMi), (oMf, data.oMf)):
        for k, M in enumerate(items):
            R = M.rotation
            if not (
                _address(R) == _address(view[k])
                and R.strides == (8, 24)
                and _address(M.translation) == _address(view[k, 9:])
            ):
                return None
    for view, items in ((v, data.v), (a, data.a)):
        for k, m in enumerate(items):
            if not (_address(m.linear) == _address(view[k]) and _address(m.angular) == _address(view[k, 3:])):
                return None
    J = data.J
    if J.shape[0] != 6 or _address(J) != _address(data.J):
        return None
    return JointMemory(oMi, oMf, v, a, J, data)


class FrameTable:
    """Frames whose kinematics one kernel call reads from :class:`JointMemory` (instead of one Pinocchio call each).

    Row ``k`` of :attr:`jacobians` is frame ``frames[k]``'s ``LOCAL_WORLD_ALIGNED`` Jacobian, row ``k``
    of :attr:`motions` its ``[classical acceleration at qdd = 0 (6); origin p (3); pdot (3)]``, the
    numbers of ``pin.getFrameJacobian``, ``pin.getFrameClassicalAcceleration``, ``updateFramePlacement``
    and ``getFrameVelocity`` (``LOCAL_WORLD_ALIGNED``) to round-off; :meth:`update` also writes
    ``data.oMf`` of these frames, as those calls do.
    """

    def __init__(self, model: pin.Model, data: pin.Data, memory: JointMemory, frames: list[int]) -> None:
        self.memory = memory
        self.frames = list(dict.fromkeys(frames))
        self.index = {f: k for k, f in enumerate(self.frames)}
        nf, nv = len(self.frames), int(model.nv)
        self.ids = np.zeros((nf, 2), dtype=np.intp)  # frame id, parent joint
        self.local = np.zeros((nf, 12))  # jMf as [R (column-major); p]
        self.support = np.zeros((nf, nv), dtype=np.bool_)  # the columns that move the frame's parent joint
        parents = list(data.parents_fromRow)
        for k, f in enumerate(self.frames):
            fr = model.frames[f]
            j = int(fr.parentJoint)
            self.ids[k] = (f, j)
            self.local[k, :9] = fr.placement.rotation.reshape(-1, order="F")
            self.local[k, 9:] = fr.placement.translation
            jm = model.joints[j]
            if j > 0:
                col = int(jm.idx_v) + int(jm.nv) - 1
                while col >= 0:
                    self.support[k, col] = True
                    col = int(parents[col])
        self.jacobians = np.zeros((nf, 6, nv))
        self.motions = np.zeros((nf, 12))

    def update(self, what: int) -> None:
        """The Jacobians (``what & 1``: ``data.J``, ``data.oMi`` current) and the motions (``what & 2``:
        also ``data.v``, ``data.a`` at ``qdd = 0``); the placements always."""
        m = self.memory
        _frame_kinematics(
            m.J, m.oMi, m.v, m.a, m.oMf, self.ids, self.local, self.support, what, self.jacobians, self.motions
        )


@kernel
def _place(R: FloatArray, L: FloatArray, out: FloatArray) -> None:
    """``oMf = oMi jMf`` for rows ``[R (column-major: R[r, c] = R[3 c + r]); p]``, compiled."""
    for c in range(3):
        for r in range(3):
            out[3 * c + r] = R[r] * L[3 * c] + R[3 + r] * L[3 * c + 1] + R[6 + r] * L[3 * c + 2]
    for r in range(3):
        out[9 + r] = R[9 + r] + R[r] * L[9] + R[3 + r] * L[10] + R[6 + r] * L[11]


@kernel
def _offsets(
    oMi: FloatArray, oMf: FloatArray, ids: NDArray[np.intp], local: FloatArray, which: NDArray[np.intp], out: FloatArray
) -> None:
    """``r_i = p_i - p_c`` (seed Part III eq 9) from ``oMf = oMi jMf`` of the frames ``ids`` (written too):
    ``p_c`` the origin of frame row ``which[0]``, ``p_i`` of row ``which[i + 1]`` (its first ``out.shape[1]``
    components), compiled."""
    for k in range(ids.shape[0]):
        _place(oMi[ids[k, 1]], local[k], oMf[ids[k, 0]])
    c = oMf[ids[which[0], 0]]
    for i in range(out.shape[0]):
        p = oMf[ids[which[i + 1], 0]]
        for r in range(out.shape[1]):
            out[i, r] = p[9 + r] - c[9 + r]


@kernel
def _frame_kinematics(
    Jw: FloatArray,
    oMi: FloatArray,
    v: FloatArray,
    a: FloatArray,
    oMf: FloatArray,
    ids: NDArray[np.intp],
    local: FloatArray,
    support: NDArray[np.bool_],
    what: int,
    jac: FloatArray,
    motion: FloatArray,
) -> None:
    """Frame kinematics from the joints': ``oMf = oMi jMf``; on the parent joint's support columns the
    ``LOCAL_WORLD_ALIGNED`` Jacobian ``[J_lin - [p]x J_ang; J_ang]`` of the world Jacobian (zero elsewhere);
    with ``r`` the frame's offset in its joint (``v = [v_l; w]``, ``a = [a_l; alpha]`` there),
    ``pdot = R (v_l + w x r)`` and the classical acceleration ``[R (a_l + alpha x r + w x (v_l + w x r)); R alpha]``
    (``pin.getFrameClassicalAcceleration``, ``docs/conventions.md``), compiled."""
    nv = Jw.shape[1]
    for k in range(ids.shape[0]):
        f, j = ids[k, 0], ids[k, 1]
        R, L = oMi[j], local[k]
        _place(R, L, oMf[f])
        px, py, pz = oMf[f, 9], oMf[f, 10], oMf[f, 11]
        out = motion[k]
        out[6], out[7], out[8] = px, py, pz
        if what & 1:
            Jk, sup = jac[k], support[k]
            for c in range(nv):
                if sup[c]:
                    wx, wy, wz = Jw[3, c], Jw[4, c], Jw[5, c]
                    Jk[0, c] = Jw[0, c] - (py * wz - pz * wy)
                    Jk[1, c] = Jw[1, c] - (pz * wx - px * wz)
                    Jk[2, c] = Jw[2, c] - (px * wy - py * wx)
                    Jk[3, c], Jk[4, c], Jk[5, c] = wx, wy, wz
                else:
                    for i in range(6):
                        Jk[i, c] = 0.0
        if what & 2:
            rx, ry, rz = L[9], L[10], L[11]
            vj, aj = v[j], a[j]
            wx, wy, wz = vj[3], vj[4], vj[5]
            # the frame origin's velocity and classical acceleration in the joint's axes
            ux = vj[0] + (wy * rz - wz * ry)
            uy = vj[1] + (wz * rx - wx * rz)
            uz = vj[2] + (wx * ry - wy * rx)
            bx, by, bz = aj[3], aj[4], aj[5]
            ax = aj[0] + (by * rz - bz * ry) + (wy * uz - wz * uy)
            ay = aj[1] + (bz * rx - bx * rz) + (wz * ux - wx * uz)
            az = aj[2] + (bx * ry - by * rx) + (wx * uy - wy * ux)
            for r in range(3):
                out[r] = R[r] * ax + R[3 + r] * ay + R[6 + r] * az
                out[3 + r] = R[r] * bx + R[3 + r] * by + R[6 + r] * bz
                out[9 + r] = R[r] * ux + R[3 + r] * uy + R[6 + r] * uz


@kernel
def _fill_rows(
    jac: FloatArray,
    motion: FloatArray,
    grasps: NDArray[np.intp],
    planes: NDArray[np.intp],
    normals: FloatArray,
    what: int,
    J: FloatArray,
    drift: FloatArray,
) -> None:
    """The grasp and plane rows of :meth:`ConstraintKernel.rows` / :meth:`~ConstraintKernel.drift` from a
    :class:`FrameTable`: a grasp's selected rows of ``J_a - J_b`` and ``a_a - a_b``
    (``grasps[g] = [first row, frame a, frame b, n rows, selection (6)]``), a plane's ``n^T J_p`` and
    ``n^T a`` (seed Part II eqs 15-16; ``planes[s] = [row, frame]``), compiled."""
    nv = J.shape[1]
    for g in range(grasps.shape[0]):
        row0, ka, kb, n = grasps[g, 0], grasps[g, 1], grasps[g, 2], grasps[g, 3]
        for i in range(n):
            s = grasps[g, 4 + i]
            if what & 1:
                for c in range(nv):
                    J[row0 + i, c] = jac[ka, s, c] - jac[kb, s, c]
            if what & 2:
                drift[row0 + i] = motion[ka, s] - motion[kb, s]
    for s in range(planes.shape[0]):
        row, k = planes[s, 0], planes[s, 1]
        nx, ny, nz = normals[s, 0], normals[s, 1], normals[s, 2]
        if what & 1:
            for c in range(nv):
                J[row, c] = nx * jac[k, 0, c] + ny * jac[k, 1, c] + nz * jac[k, 2, c]
        if what & 2:
            drift[row] = nx * motion[k, 0] + ny * motion[k, 1] + nz * motion[k, 2]


class ConstraintKernel:
    """The stacked rigid constraints (layout of :attr:`Assembly.constraint_blocks`) read from one ``pin.Data``.

    ``model`` defaults to ``assembly.model`` and ``data`` to a new one; the kernel keeps no
    state of its own between calls but scratch buffers (one kernel per ``data``).
    """

    def __init__(self, assembly: Assembly, model: pin.Model | None = None, data: pin.Data | None = None) -> None:
        model = assembly.model if model is None else model
        self.model = model
        self.data = model.createData() if data is None else data
        self.planar = assembly.planar
        self.nc, self.nv = int(assembly.n_constraints), int(model.nv)
        self.blocks = list(assembly.constraint_blocks)
        self.grasps: list[Grasp] = []
        self.rigid: list[RigidSurface] = []
        arm_of = {f"grasp_{g.arm}": g.arm for g in assembly.grasps}
        for b in assembly.constraint_blocks:
            if b.kind == "surface":
                s = assembly.contacts[b.entry].surface
                plane = (s.plane_normal, s.offset) if isinstance(s, Plane) else None
                self.rigid.append(RigidSurface(b.name, b.rows.start, b.frame_a, s, plane))
            else:
                sel = None if b.selection.size == 6 else np.asarray(b.selection, dtype=np.intp)
                self.grasps.append(Grasp(b.name, arm_of[b.name], b.rows, b.frame_a, b.frame_b, sel))
        self.welds = [g for g in self.grasps if g.selection is None]
        self.selected = [g for g in self.grasps if g.selection is not None]
        self.has_rest = bool(self.selected or self.rigid)
        self._certifiable = not self.selected and all(s.plane is not None for s in self.rigid)
        self._e6 = np.zeros(6)
        #: the buffer fill_compiled does not write, for rows only or the drift only
        self._unused = (np.zeros((0, self.nv)), np.zeros(0))
        self._zero_v = np.zeros(self.nv)
        # grasp offsets, in constraint order: the object's CoM frame and each grasp point's frame
        self.object_frame = int(assembly.object_frame) if assembly.obj is not None else -1
        self.grasp_points = [g.frame_a for g in self.grasps]
        self.curved = [s for s in self.rigid if s.plane is None]
        self.table: FrameTable | None = None
        self._bind_memory()

    def _bind_memory(self) -> None:
        """The compiled path: frame kinematics read from the data's memory (:attr:`table` None: one Pinocchio
        call per frame, for a model with mimic joints or a data laid out otherwise)."""
        model = self.model
        memory = joint_memory(self.data)
        self.table = None
        if memory is None or len(model.mimicking_joints):  # a mimic joint has no columns of its own
            return
        frames = [f for g in self.grasps for f in (g.frame_a, g.frame_b)] + [s.frame for s in self.rigid]
        self.table = FrameTable(model, self.data, memory, frames)
        idx = self.table.index
        self._grasp_table = np.zeros((len(self.grasps), 10), dtype=np.intp)
        for i, g in enumerate(self.grasps):
            sel = np.arange(6) if g.selection is None else g.selection
            self._grasp_table[i, :4] = (g.rows.start, idx[g.frame_a], idx[g.frame_b], sel.size)
            self._grasp_table[i, 4 : 4 + sel.size] = sel
        planes = [s for s in self.rigid if s.plane is not None]
        self._plane_table = np.array([(s.row, idx[s.frame]) for s in planes], dtype=np.intp).reshape(-1, 2)
        self._normals = np.array([s.plane[0] for s in planes if s.plane is not None], dtype=float).reshape(-1, 3)
        if self.grasp_points:  # the object's CoM frame first, then the grasp points
            self._places = FrameTable(model, self.data, memory, [self.object_frame, *self.grasp_points])
            self._place_rows = np.array(
                [self._places.index[f] for f in (self.object_frame, *self.grasp_points)], dtype=np.intp
            )

    def __getstate__(self) -> dict[str, object]:
        """A copy (or pickle) keeps no views of this data's memory: :meth:`__setstate__` binds the copy's."""
        state = self.__dict__.copy()
        for key in ("table", "_places"):
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        self._bind_memory()

    def block_index(self, row: int) -> int:
        """The index of the constraint block holding stacked row ``row``."""
        for k, b in enumerate(self.blocks):
            if b.rows.start <= row < b.rows.stop:
                return k
        return 0

    def rows(self, J: FloatArray, phi: FloatArray | None) -> None:
        """Fill ``J_c`` (and ``Phi``) from ``data``: the joint Jacobians ``data.J`` and placements ``data.oMi``
        must be current (``computeJointJacobians``, or ``crba`` with ``Convention.WORLD``)."""
        model, data = self.model, self.data
        if self.table is not None:
            self.fill_compiled(1, J, self._unused[1])
        else:
            for g in self.welds:
                Ja = pin.getFrameJacobian(model, data, g.frame_a, LWA)
                Jb = pin.getFrameJacobian(model, data, g.frame_b, LWA)
                np.subtract(Ja, Jb, out=J[g.rows])
            if self.has_rest:
                self.rows_rest(J)
        if phi is not None:
            self.residual(phi)

    def rows_rest(self, J: FloatArray) -> None:
        """The rows of :meth:`rows` other than the full welds': selected-rows grasps and rigid surfaces."""
        model, data = self.model, self.data
        for g in self.selected:
            Ja = pin.getFrameJacobian(model, data, g.frame_a, LWA)
            Jb = pin.getFrameJacobian(model, data, g.frame_b, LWA)
            J[g.rows] = (Ja - Jb)[g.selection]
        for s in self.rigid:
            if s.plane is not None:  # a constant normal: no placement needed
                _normal_row(s.plane[0], pin.getFrameJacobian(model, data, s.frame, LWA), J[s.row])
        self._rows_curved(J)

    def _rows_curved(self, J: FloatArray) -> None:
        """The rows ``n(p)^T J_p`` of the curved rigid surfaces."""
        model, data = self.model, self.data
        for s in self.curved:
            p = pin.updateFramePlacement(model, data, s.frame).translation
            n = s.surface.normal(p)
            _normal_row(n, pin.getFrameJacobian(model, data, s.frame, LWA), J[s.row])

    def fill_compiled(self, what: int, J: FloatArray, drift: FloatArray) -> None:
        """The compiled path of :meth:`rows` (``what & 1``, into ``J``) and :meth:`drift` (``what & 2``, into
        ``drift``): one :class:`FrameTable` update and one kernel for the grasps and planes, then the curved
        surfaces (needs :attr:`table`)."""
        table = self.table
        assert table is not None  # internal: callers test it
        table.update(what)
        _fill_rows(table.jacobians, table.motions, self._grasp_table, self._plane_table, self._normals, what, J, drift)
        if self.curved:
            if what & 1:
                self._rows_curved(J)
            if what & 2:
                self._drift_curved(drift)

    def bind(self, J: FloatArray, drift: FloatArray) -> BoundRows:
        """:meth:`rows` and :meth:`drift` into the fixed buffers ``J`` and ``drift``, views prebound."""
        return BoundRows(self, J, drift)

    def residual(self, phi: FloatArray) -> None:
        """``Phi(q)`` from the joint placements in ``data``: welds ``[p_a - p_b; R_b log3(R_b^T R_a)]``.

        A weld's residual comes from ``bMa = M_b^-1 M_a`` (one C++ call):
        ``p_a - p_b = R_b bMa.translation`` and ``R_b log3(bMa.rotation)``.
        """
        model, data = self.model, self.data
        place = pin.updateFramePlacement
        log3, matmul = pin.log3, np.matmul
        e = self._e6
        for g in self.grasps:
            Mb = place(model, data, g.frame_b)
            bMa = Mb.actInv(place(model, data, g.frame_a))
            Rb = Mb.rotation
            out = phi[g.rows] if g.selection is None else e
            matmul(Rb, bMa.translation, out=out[:3])
            matmul(Rb, log3(bMa.rotation), out=out[3:])
            if g.selection is not None:
                phi[g.rows] = e[g.selection]
        for s in self.rigid:
            p = place(model, data, s.frame).translation
            if s.plane is not None:
                phi[s.row] = s.plane[0] @ p - s.plane[1]
            else:
                phi[s.row] = s.surface.value(p) / float(np.linalg.norm(s.surface.gradient(p)))

    def residual_within(self, tol: float) -> bool:
        """A cheap certificate of ``|Phi(q)|_inf <= tol`` (True: certain; False: compute :meth:`residual`).

        For a full weld, ``c1Mc2 = M_a^-1 M_b`` within ``prec`` of the identity
        entrywise (``SE3.isIdentity``, one C++ call) bounds both parts of its
        residual by ``sqrt(3) prec``: the translation ``|p_a - p_b|_2 =
        |c1Mc2.translation|_2``, and the rotation ``|R_b log3(R_b^T R_a)|_2 =
        theta`` with ``sin(theta) <= sqrt(3) prec`` from the skew part of
        ``c1Mc2.rotation`` (and ``theta < pi/2`` from its trace).  With ``prec =
        tol / (2 sqrt(3))`` the bound is ``tol / 2``, far above the round-off of
        ``c1Mc2``.  A plane's residual is exact and cheap; a selected-rows grasp
        or a curved surface gives no certificate.
        """
        if not self._certifiable:
            return False
        model, data = self.model, self.data
        place = pin.updateFramePlacement
        prec = tol * _CERTIFICATE
        for g in self.grasps:
            if not place(model, data, g.frame_a).actInv(place(model, data, g.frame_b)).isIdentity(prec):
                return False
        for s in self.rigid:
            assert s.plane is not None  # certifiable
            if abs(float(s.plane[0] @ place(model, data, s.frame).translation) - s.plane[1]) > 0.5 * tol:
                return False
        return True

    def drift(self, drift: FloatArray) -> None:
        """``J_c' qd`` from the frame accelerations at ``qdd = 0`` (needs ``forwardKinematics(q, v, 0)``)."""
        model, data = self.model, self.data
        if self.table is not None:
            self.fill_compiled(2, self._unused[0], drift)
            return
        for g in self.welds:
            aa = pin.getFrameClassicalAcceleration(model, data, g.frame_a, LWA).vector
            ab = pin.getFrameClassicalAcceleration(model, data, g.frame_b, LWA).vector
            np.subtract(aa, ab, out=drift[g.rows])
        if self.has_rest:
            self.drift_rest(drift)

    def drift_rest(self, drift: FloatArray) -> None:
        """The drift of :meth:`drift` other than the full welds': selected-rows grasps and rigid surfaces."""
        model, data = self.model, self.data
        for g in self.selected:
            aa = pin.getFrameClassicalAcceleration(model, data, g.frame_a, LWA).vector
            ab = pin.getFrameClassicalAcceleration(model, data, g.frame_b, LWA).vector
            drift[g.rows] = (aa - ab)[g.selection]
        acc_of = pin.getFrameClassicalAcceleration
        for s in self.rigid:
            if s.plane is not None:
                drift[s.row] = _linear_dot(s.plane[0], acc_of(model, data, s.frame, LWA).vector)
        self._drift_curved(drift)

    def _drift_curved(self, drift: FloatArray) -> None:
        """The normal drifts of the curved rigid surfaces, with their curvature term."""
        model, data = self.model, self.data
        acc_of = pin.getFrameClassicalAcceleration
        for s in self.curved:
            acc = acc_of(model, data, s.frame, LWA).linear
            p = pin.updateFramePlacement(model, data, s.frame).translation
            pdot = pin.getFrameVelocity(model, data, s.frame, LWA).linear
            sp = s.surface.evaluate(p, pdot, tangent=False)
            n, gn = sp.normal, float(np.linalg.norm(sp.gradient))
            Hp = sp.hessian @ pdot
            drift[s.row] = n @ acc + ((Hp - n * (n @ Hp)) / gn) @ pdot

    def grasp_offsets(self) -> FloatArray:
        """``r_i = p_i - p_c`` (world), one row per grasp in constraint order (planar: ``(x, y)``).

        Reads the joint placements ``data.oMi`` (current after any kinematics pass).
        """
        d = 2 if self.planar else 3
        if not self.grasp_points:
            return np.zeros((0, d))
        if self.table is not None:
            places, m = self._places, self._places.memory
            r = np.empty((len(self.grasp_points), d))
            _offsets(m.oMi, m.oMf, places.ids, places.local, self._place_rows, r)
            return r
        model, data = self.model, self.data
        place = pin.updateFramePlacement
        p_c = place(model, data, self.object_frame).translation
        r = np.array([place(model, data, f).translation for f in self.grasp_points])
        r -= p_c
        return r[:, :d] if self.planar else r

    def at(self, q: FloatArray, v: FloatArray, *, with_drift: bool = True) -> ConstraintRows:
        """``J_c``, ``J_c' qd`` (zero unless ``with_drift``) and ``Phi`` at ``(q, v)``: runs the kinematics first."""
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, q, v, self._zero_v)
        pin.computeJointJacobians(model, data)
        pin.updateFramePlacements(model, data)
        J = np.zeros((self.nc, self.nv))
        drift = np.zeros(self.nc)
        phi = np.zeros(self.nc)
        self.rows(J, phi)
        if with_drift:
            self.drift(drift)
        return ConstraintRows(J, drift, phi)


@kernel
def _normal_row(n: FloatArray, J_frame: FloatArray, out: FloatArray) -> None:
    """``out = n^T J_p``: a rigid surface's constraint row, ``J_p`` the linear rows of ``J_frame`` (seed Part II
    eq 16), compiled."""
    for j in range(out.shape[0]):
        out[j] = n[0] * J_frame[0, j] + n[1] * J_frame[1, j] + n[2] * J_frame[2, j]


@kernel
def _linear_dot(n: FloatArray, a: FloatArray) -> float:
    """``n^T a[:3]``: a plane's normal drift from the classical acceleration ``[a; alpha]`` (seed Part II eq 16)."""
    return n[0] * a[0] + n[1] * a[1] + n[2] * a[2]


class BoundRows:
    """``J_c`` and ``J_c' qd`` written into fixed buffers, the per-weld views prebound (the fast path).

    :meth:`fill_J` is :meth:`ConstraintKernel.rows` (without ``Phi``),
    :meth:`fill_drift` is :meth:`ConstraintKernel.drift` (same numbers) and
    :meth:`fill` both: one :class:`FrameTable` update and one kernel for the
    grasp and plane rows (:meth:`ConstraintKernel.fill_compiled`), or without a
    table, per weld two ``getFrameJacobian`` and two
    ``getFrameClassicalAcceleration`` calls and two subtractions into views.
    """

    __slots__ = ("_J", "_cs", "_drift", "_welds")

    def __init__(self, cs: ConstraintKernel, J: FloatArray, drift: FloatArray) -> None:
        self._cs, self._J, self._drift = cs, J, drift
        self._welds = tuple((g.frame_a, g.frame_b, J[g.rows], drift[g.rows]) for g in cs.welds)

    def fill(self) -> None:
        """Both buffers at the current kinematics (world joint Jacobians, velocities, accelerations at 0)."""
        if self._cs.table is not None:
            self._cs.fill_compiled(3, self._J, self._drift)
            return
        self.fill_J()
        self.fill_drift()

    def fill_J(self) -> None:
        """``J_c`` at the current world joint Jacobians and placements."""
        cs = self._cs
        if cs.table is not None:
            cs.fill_compiled(1, self._J, self._drift)
            return
        model, data = cs.model, cs.data
        jac = pin.getFrameJacobian
        for fa, fb, Jg, _ in self._welds:
            np.subtract(jac(model, data, fa, LWA), jac(model, data, fb, LWA), out=Jg)
        if cs.has_rest:
            cs.rows_rest(self._J)

    def fill_drift(self) -> None:
        """``J_c' qd`` at the current velocities and accelerations at ``qdd = 0``."""
        cs = self._cs
        if cs.table is not None:
            cs.fill_compiled(2, self._J, self._drift)
            return
        model, data = cs.model, cs.data
        acc = pin.getFrameClassicalAcceleration
        for fa, fb, _, dg in self._welds:
            np.subtract(acc(model, data, fa, LWA).vector, acc(model, data, fb, LWA).vector, out=dg)
        if cs.has_rest:
            cs.drift_rest(self._drift)


__all__ = [
    "LWA",
    "BoundRows",
    "ConstraintKernel",
    "ConstraintRows",
    "FrameTable",
    "Grasp",
    "JointMemory",
    "RigidSurface",
    "joint_memory",
]
