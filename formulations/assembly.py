"""The assembly: several arms and an optional rigid object combined into one Pinocchio model.

Seed Part III section 2.1 describes ``nu`` arms rigidly grasping one object
that slides on constraint surfaces; Part II is the special case of one arm and
no object, its tool on a surface.  :class:`Assembly` writes either down as a
single kinematic tree (the arms' joints, prefixed ``"<arm>/"``, then the
object's free-flyer or planar joint) plus a list of closure constraints:

- grasps (Part III eqs 6-9, Assumption 2): the arm's tool frame welded to a
  frame on the object (6-D, or 3-D planar), or a point grasp (3-D, or 2-D
  planar) that transmits force only;
- rigid surface contacts (Part II eqs 7, 9b, 17; Part III eqs 16, 21): a point
  of the object or of an arm held on a surface ``phi_f(p) = 0``.

Elastic surfaces (Part II eq 18) are not constraints: they produce a force
(see :meth:`formulations.surfaces.Surface.contact_force`), and the plant
applies it.  Model and data are separate, as in Pinocchio: the assembly is
immutable after construction and every computation takes a ``pin.Data``
created by :meth:`Assembly.create_data`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from formulations._checks import as_spd, as_vector, positive, real_array
from formulations.arms import TOOL_FRAME
from formulations.errors import NotSPDError, ParameterError, ShapeError, UnknownNameError
from formulations.limits import JointLimits, finite_bounds
from formulations.surfaces import Surface

SEP = "/"
_BIG = 1.0e10


def _as_se3(value: pin.SE3 | ArrayLike | None, name: str) -> pin.SE3:
    """Accept an SE3, a 4x4 homogeneous matrix, a translation 3-vector, or None (identity)."""
    if value is None:
        return pin.SE3.Identity()
    if isinstance(value, pin.SE3):
        return pin.SE3(value)
    arr = real_array(value, name, "4x4 matrix or 3-vector")
    if arr.shape == (3,):
        return pin.SE3(np.eye(3), arr)
    if arr.shape == (4, 4):
        R = arr[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
            raise ParameterError(f"{name}: the rotation block is not a proper rotation: {R.tolist()}")
        return pin.SE3(R, arr[:3, 3])
    raise ShapeError(f"{name} must be a pin.SE3, a 4x4 matrix or a 3-vector, got shape {arr.shape}")


@dataclass(frozen=True)
class Arm:
    """One arm of the assembly: a Pinocchio model, a unique name (the prefix) and its base placement.

    ``base`` is the placement of the arm's root in the world (``oMbase``).
    ``tool_frame`` names the end-effector frame of ``model`` used by grasps.
    ``actuated`` names the joints of ``model`` that have motors (default: every
    joint with a velocity coordinate; a mimic joint has none); the others are
    passive, and the assembly's ``S`` and ``actuated_v`` leave them out.
    """

    model: pin.Model
    name: str
    base: pin.SE3 = field(default_factory=pin.SE3.Identity)
    tool_frame: str = TOOL_FRAME
    actuated: Sequence[str] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.model, pin.Model):
            raise ParameterError(f"Arm {self.name!r}: model must be a pinocchio.Model, got {type(self.model).__name__}")
        if not self.name or SEP in self.name:
            raise ParameterError(f"Arm name must be non-empty and contain no {SEP!r}, got {self.name!r}")
        if not self.model.existFrame(self.tool_frame):
            raise UnknownNameError("frame", self.tool_frame, [f.name for f in self.model.frames])
        object.__setattr__(self, "base", _as_se3(self.base, f"Arm {self.name!r} base"))
        movable = [str(self.model.names[j]) for j in range(1, self.model.njoints) if self.model.joints[j].nv > 0]
        if self.actuated is None:
            object.__setattr__(self, "actuated", tuple(movable))
            return
        if isinstance(self.actuated, str):
            raise ParameterError(
                f"Arm {self.name!r}: actuated must be a sequence of joint names, got {self.actuated!r}"
            )
        names = tuple(self.actuated)
        for n in names:
            if n not in movable:
                raise UnknownNameError(f"movable joint of arm {self.name!r}", n, movable)
        if len(set(names)) != len(names):
            raise ParameterError(f"Arm {self.name!r}: actuated names a joint twice: {list(names)}")
        object.__setattr__(self, "actuated", tuple(n for n in movable if n in names))


@dataclass(frozen=True)
class RigidObject:
    """The grasped object (seed Part III eq 12): mass, rotational inertia about its CoM (object frame).

    The object frame's origin is the centre of mass.  ``planar=True`` makes it
    a planar body (x, y, rotation about z) for planar scenes; only ``I_zz``
    then matters.  The inertia must be symmetric and positive definite (a point
    mass, ``inertia = 0``, would make the object's mass matrix singular); for a
    planar body it must be positive semi-definite with ``I_zz > 0``.
    """

    mass: float
    inertia: NDArray[np.float64]
    planar: bool = False
    name: str = "object"

    def __post_init__(self) -> None:
        object.__setattr__(self, "mass", positive(self.mass, f"{self.name} mass"))
        what = f"{self.name} inertia"
        inertia = as_spd(self.inertia, 3, what, allow_psd=self.planar)
        if self.planar and not inertia[2, 2] > 1e-14 * max(1.0, float(np.max(np.abs(inertia)))):
            raise NotSPDError(
                f"{what} of a planar body needs I_zz > 0 (its only rotational inertia), got {inertia[2, 2]}"
            )
        object.__setattr__(self, "inertia", inertia)
        if not self.name or SEP in self.name:
            raise ParameterError(f"object name must be non-empty and contain no {SEP!r}, got {self.name!r}")

    @classmethod
    def box(cls, mass: float, size: ArrayLike, *, planar: bool = False, name: str = "object") -> RigidObject:
        """A solid box of the given mass and edge lengths ``(a, b, c)``."""
        a, b, c = as_vector(size, 3, "box size")
        m = positive(mass, "box mass")
        inertia = m / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
        return cls(m, inertia, planar=planar, name=name)

    def spatial_inertia(self) -> pin.Inertia:
        """The object's inertia as a Pinocchio ``Inertia`` about its frame (the CoM)."""
        return pin.Inertia(self.mass, np.zeros(3), self.inertia)


GraspKind = Literal["weld", "point"]


@dataclass(frozen=True)
class Grasp:
    """Arm ``arm`` holds the object at ``placement`` (the grasp frame, in the object frame).

    ``placement.translation`` is the seed's ``^i d`` (Part III eq 6a).  A
    ``"weld"`` grasp (rigid grasping, Assumption 2) fixes the tool frame to the
    grasp frame; a ``"point"`` grasp fixes only the tool point to the grasp
    point (force, no moment).
    """

    arm: str
    placement: pin.SE3 = field(default_factory=pin.SE3.Identity)
    kind: GraspKind = "weld"

    def __post_init__(self) -> None:
        if self.kind not in ("weld", "point"):
            raise UnknownNameError("grasp kind", self.kind, ("weld", "point"))
        object.__setattr__(self, "placement", _as_se3(self.placement, f"grasp of arm {self.arm!r}"))


@dataclass(frozen=True)
class Contact:
    """A point held on a surface: ``point`` (in frame ``frame``) with ``surface.value(p) = 0``.

    ``frame`` is an assembly frame name: ``"object"`` (the default) for the
    object of Part III, or ``"<arm>/tool"`` for the single arm of Part II.

    A rigid surface is bilateral by default: ``phi(p) = 0`` holds whatever the
    sign of its force, the seed's model (Part II eq 9b, Part III eq 16), so it
    can pull.  ``unilateral=True`` makes it a one-sided contact, ``phi(p) >= 0``
    with a normal force ``lambda >= 0`` that only pushes: the simulated plant
    releases it when its force would be negative and restores it at touchdown.
    An elastic surface (Part II eq 18) only pushes already, so it takes no
    ``unilateral`` flag.
    """

    surface: Surface
    frame: str = "object"
    point: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    unilateral: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.surface, Surface):
            raise ParameterError(
                f"Contact needs a formulations.surfaces.Surface (e.g. Plane), got {type(self.surface).__name__}"
            )
        object.__setattr__(self, "point", as_vector(self.point, 3, f"contact point on {self.frame!r}"))
        if not isinstance(self.unilateral, bool | np.bool_):
            raise ParameterError(f"Contact unilateral must be True or False, got {self.unilateral!r}")
        if self.unilateral and self.surface.is_elastic:
            raise ParameterError(
                f"surface {self.surface.name!r} is elastic (stiffness={self.surface.stiffness}): its force "
                "only pushes already (Part II eq 18); unilateral=True is for rigid surfaces"
            )
        object.__setattr__(self, "unilateral", bool(self.unilateral))


class ConstraintBlock(NamedTuple):
    """One closure constraint's rows in the stacked constraint vector."""

    name: str
    kind: Literal["weld", "point", "surface"]
    rows: slice
    frame_a: int  # frame on the object / moving side ("+" side of J_c)
    frame_b: int  # tool frame of the arm ("-" side), or -1 for a surface contact
    selection: NDArray[np.intp]  # rows of the 6-D LOCAL_WORLD_ALIGNED twist that are constrained
    entry: int  # position in Assembly.grasps (grasp) or Assembly.contacts (surface)


class Assembly:
    """Several arms and an optional rigid object as one Pinocchio model with closure constraints.

    Parameters
    ----------
    arms:
        The arms, each with a unique name and a base placement.
    obj:
        The grasped object, or None (Part II: one arm on a surface).
    grasps:
        Which arm holds the object where (one grasp per arm at most).
    surfaces:
        :class:`Contact` s.  Rigid surfaces become constraints; elastic ones
        are kept in :attr:`elastic_contacts` for the plant.

    Attributes
    ----------
    model:
        The combined ``pin.Model``.  Arm joints and frames are named
        ``"<arm>/<name>"``; the object's joint and frame are named after the
        object, its grasp frames ``"<object>/grasp_<arm>"``, and surface
        contact points ``"contact<k>"``.
    arm_q, arm_v:
        ``{arm name: slice}`` into q and v.
    object_q, object_v:
        slices of the object's coordinates (empty slices without an object).
    actuated_v:
        indices of the actuated velocity coordinates (each arm's ``actuated`` joints, default all).
    actuated_q:
        indices of the actuated joints' coordinates, one per entry of ``actuated_v``, when every
        actuated joint's configuration is a vector (revolute, prismatic); ``None`` when one is not
        (a continuous joint's ``(cos, sin)``): :meth:`actuated_coordinates` then gives its angle.
    S:
        the actuation selection matrix, ``tau_full = S.T @ tau``.
    planar:
        True for planar scenes (object on a planar joint): grasps then
        constrain ``(x, y, theta_z)`` / ``(x, y)`` only.
    constraint_blocks:
        the rigid constraints' layout in ``J_c`` (grasps first, then surfaces).
    """

    def __init__(
        self,
        arms: Sequence[Arm],
        obj: RigidObject | None = None,
        grasps: Sequence[Grasp] = (),
        surfaces: Sequence[Contact] = (),
    ) -> None:
        arms = tuple(arms)
        if not arms:
            raise ParameterError("an Assembly needs at least one arm")
        names = [a.name for a in arms]
        if len(set(names)) != len(names):
            raise ParameterError(f"arm names must be unique, got {names}")
        if obj is not None and obj.name in names:
            raise ParameterError(f"object name {obj.name!r} clashes with an arm name")
        grasps = tuple(grasps)
        if grasps and obj is None:
            raise ParameterError("grasps need an object: pass obj=RigidObject(...)")
        for g in grasps:
            if g.arm not in names:
                raise UnknownNameError("arm", g.arm, names)
        grasped = [g.arm for g in grasps]
        if len(set(grasped)) != len(grasped):
            raise ParameterError(f"each arm may hold the object once; grasps name arms {grasped}")
        self.arms: tuple[Arm, ...] = arms
        self.obj = obj
        self.grasps: tuple[Grasp, ...] = grasps
        self.contacts: tuple[Contact, ...] = tuple(surfaces)
        self.planar = bool(obj is not None and obj.planar)
        self.model = self._build_model()
        self._index_maps()
        self._constraint_layout()

    # ------------------------------------------------------------------ building
    def _build_model(self) -> pin.Model:
        model = pin.Model()
        gravity = pin.Motion(self.arms[0].model.gravity)
        for arm in self.arms:
            if not np.allclose(arm.model.gravity.vector, gravity.vector):
                raise ParameterError(
                    f"arm {arm.name!r} has gravity {arm.model.gravity.linear} but arm {self.arms[0].name!r} has "
                    f"{gravity.linear}; all arms must share one gravity"
                )
            model = self._append_arm(model, arm)
        model.name = "assembly"
        model.gravity = gravity
        if self.obj is not None:
            self._append_object(model, self.obj)
        for k, contact in enumerate(self.contacts):
            if not model.existFrame(contact.frame):
                raise UnknownNameError("frame", contact.frame, [f.name for f in model.frames])
            parent = model.frames[model.getFrameId(contact.frame)]
            placement = parent.placement * pin.SE3(np.eye(3), contact.point)
            model.addFrame(pin.Frame(f"contact{k}", parent.parentJoint, placement, pin.FrameType.OP_FRAME))
        return model

    @staticmethod
    def _append_arm(model: pin.Model, arm: Arm) -> pin.Model:
        """``model`` with ``arm`` appended at its base, every joint and frame prefixed ``"<arm>/"``.

        ``pin.appendModel`` keeps the limits, inertias and armature and remaps mimic joints.
        """
        src = pin.Model(arm.model)
        for j in range(1, src.njoints):
            src.names[j] = f"{arm.name}{SEP}{src.names[j]}"
        for f in src.frames:
            f.name = f"{arm.name}{SEP}{f.name}"
        return pin.appendModel(model, src, 0, arm.base)

    def _append_object(self, model: pin.Model, obj: RigidObject) -> None:
        if obj.planar:
            joint, nq, nv = pin.JointModelPlanar(), 4, 3
        else:
            joint, nq, nv = pin.JointModelFreeFlyer(), 7, 6
        zeros_v, big_q = np.zeros(nv), np.full(nq, _BIG)
        jid = model.addJoint(
            0,
            joint,
            pin.SE3.Identity(),
            obj.name,
            zeros_v,
            zeros_v,
            -_BIG + zeros_v,
            _BIG + zeros_v,
            -big_q,
            big_q,
            zeros_v,
            zeros_v,
            zeros_v,
        )
        model.appendBodyToJoint(jid, obj.spatial_inertia(), pin.SE3.Identity())
        model.addFrame(pin.Frame(obj.name, jid, pin.SE3.Identity(), pin.FrameType.BODY))
        for g in self.grasps:
            model.addFrame(pin.Frame(f"{obj.name}{SEP}grasp_{g.arm}", jid, g.placement, pin.FrameType.OP_FRAME))

    def _index_maps(self) -> None:
        model = self.model
        self.arm_q: dict[str, slice] = {}
        self.arm_v: dict[str, slice] = {}
        for arm in self.arms:
            first = model.joints[model.getJointId(f"{arm.name}{SEP}{arm.model.names[1]}")]
            self.arm_q[arm.name] = slice(first.idx_q, first.idx_q + arm.model.nq)
            self.arm_v[arm.name] = slice(first.idx_v, first.idx_v + arm.model.nv)
        act: list[int] = []
        act_q: list[int] = []
        vector = True
        for arm in self.arms:
            for name in arm.actuated or ():
                j = model.joints[model.getJointId(f"{arm.name}{SEP}{name}")]
                act.extend(range(j.idx_v, j.idx_v + j.nv))
                act_q.extend(range(j.idx_q, j.idx_q + j.nq))
                vector = vector and j.nq == j.nv
        self.actuated_v: NDArray[np.intp] = np.array(sorted(act), dtype=np.intp)
        # joints are numbered alike in q and v, so sorting keeps the two maps paired
        self.actuated_q: NDArray[np.intp] | None = np.array(sorted(act_q), dtype=np.intp) if vector else None
        if self.actuated_q is not None:
            self.actuated_q.flags.writeable = False
        self._q_neutral = np.asarray(pin.neutral(model), dtype=float)
        n_act = int(self.actuated_v.size)
        self.actuated_v.flags.writeable = False  # an index map: read it, do not edit it
        if self.obj is not None:
            oj = model.joints[model.getJointId(self.obj.name)]
            self.object_q = slice(oj.idx_q, oj.idx_q + oj.nq)
            self.object_v = slice(oj.idx_v, oj.idx_v + oj.nv)
            self.object_joint = model.getJointId(self.obj.name)
            self.object_frame = model.getFrameId(self.obj.name)
        else:
            self.object_q = self.object_v = slice(model.nq, model.nq)
            self.object_joint = self.object_frame = -1
        self.S = np.zeros((n_act, model.nv))
        self.S[np.arange(n_act), self.actuated_v] = 1.0
        self.tool_frames = {a.name: model.getFrameId(f"{a.name}{SEP}{a.tool_frame}") for a in self.arms}

    def _constraint_layout(self) -> None:
        blocks: list[ConstraintBlock] = []
        row = 0
        weld_rows = np.array([0, 1, 5]) if self.planar else np.arange(6)
        point_rows = np.array([0, 1]) if self.planar else np.arange(3)
        obj_name = self.obj.name if self.obj is not None else ""
        for k, g in enumerate(self.grasps):
            sel = weld_rows if g.kind == "weld" else point_rows
            frame_a = self.model.getFrameId(f"{obj_name}{SEP}grasp_{g.arm}")
            rows = slice(row, row + sel.size)
            blocks.append(ConstraintBlock(f"grasp_{g.arm}", g.kind, rows, frame_a, self.tool_frames[g.arm], sel, k))
            row += sel.size
        self.elastic_contacts: tuple[tuple[int, Contact], ...] = ()
        elastic = []
        for k, c in enumerate(self.contacts):
            fid = self.model.getFrameId(f"contact{k}")
            if c.surface.is_elastic:
                elastic.append((fid, c))
                continue
            blocks.append(ConstraintBlock(f"contact{k}", "surface", slice(row, row + 1), fid, -1, np.arange(3), k))
            row += 1
        self.elastic_contacts = tuple(elastic)
        self.constraint_blocks: tuple[ConstraintBlock, ...] = tuple(blocks)
        self.n_constraints = row

    # ------------------------------------------------------------------ public API
    @property
    def nq(self) -> int:
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        return int(self.model.nv)

    @property
    def n_actuated(self) -> int:
        return int(self.actuated_v.size)

    def create_data(self) -> pin.Data:
        """A fresh ``pin.Data`` for :attr:`model` (one per thread / per user)."""
        return self.model.createData()

    def actuated_coordinates(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """One coordinate per actuated velocity at ``q`` (a checked ``(nq,)`` array): ``q[actuated_q]``.

        A joint whose configuration is not a vector (a continuous joint's ``(cos, sin)``) gives its
        tangent coordinate from the neutral configuration, ``pin.difference(model, q0, q)`` (its angle),
        so that ``T_u(q_a, qd_a)`` (seed Part I eq 1) sees one ``q_i`` per ``qd_i``.
        """
        if self.actuated_q is not None:
            return q[self.actuated_q]
        return np.asarray(pin.difference(self.model, self._q_neutral, q), dtype=float)[self.actuated_v]

    def arm(self, name: str) -> Arm:
        """The arm called ``name``."""
        for a in self.arms:
            if a.name == name:
                return a
        raise UnknownNameError("arm", name, [a.name for a in self.arms])

    def effort_limits(self) -> NDArray[np.float64]:
        """Upper effort limits of the actuated joints (the arms' own, in arm order)."""
        return np.asarray(self.model.upperEffortLimit, dtype=float)[self.actuated_v].copy()

    def joint_limits(self, *, include_passive: bool = False) -> JointLimits:
        """Position, velocity and effort limits of the actuated joints, by name (:class:`JointLimits`).

        Entries follow :attr:`actuated_v`; with ``include_passive`` the arms'
        unactuated joints follow them (effort 0).  The object's joint has none.
        """
        model = self.model
        act = set(self.actuated_v.tolist())
        rows: list[tuple[str, int, int, bool]] = []
        for arm in self.arms:
            for j in range(1, arm.model.njoints):
                jid = model.getJointId(f"{arm.name}{SEP}{arm.model.names[j]}")
                jm = model.joints[jid]
                for k in range(jm.nv):
                    iq = jm.idx_q + k if jm.nq == jm.nv else -1
                    rows.append((str(model.names[jid]), jm.idx_v + k, iq, jm.idx_v + k in act))
        order = {v: i for i, v in enumerate(self.actuated_v.tolist())}
        rows.sort(key=lambda r: (not r[3], order.get(r[1], r[1])))
        if not include_passive:
            rows = [r for r in rows if r[3]]
        q_index = np.array([r[2] for r in rows], dtype=np.intp)
        v_index = np.array([r[1] for r in rows], dtype=np.intp)
        lo_all, hi_all = finite_bounds(model.lowerPositionLimit, model.upperPositionLimit)
        has_q = q_index >= 0
        lower = np.full(len(rows), -np.inf)
        upper = np.full(len(rows), np.inf)
        lower[has_q], upper[has_q] = lo_all[q_index[has_q]], hi_all[q_index[has_q]]
        velocity = np.asarray(model.upperVelocityLimit, dtype=float)[v_index].copy()
        velocity[~(velocity > 0.0)] = np.inf
        actuated = np.array([r[3] for r in rows], dtype=bool)
        effort = np.where(actuated, np.asarray(model.upperEffortLimit, dtype=float)[v_index], 0.0)
        return JointLimits(tuple(r[0] for r in rows), v_index, q_index, lower, upper, velocity, effort, actuated)

    def grasp_offsets(self, data: pin.Data, q: ArrayLike) -> NDArray[np.float64]:
        """The seed's ``r_i = p_i - p_c`` (world frame), CoM to grasp point, one row per grasp.

        Rows are 3-D, or 2-D ``(x, y)`` in planar scenes, ready for
        :func:`formulations.grasp.grasp_matrix`.
        """
        q = as_vector(q, self.nq, "q")
        pin.framesForwardKinematics(self.model, data, q)
        p_c = data.oMf[self.object_frame].translation
        rows = [data.oMf[b.frame_a].translation - p_c for b in self.constraint_blocks if b.kind != "surface"]
        out = np.array(rows).reshape(-1, 3)
        return out[:, :2] if self.planar else out

    def rigid_constraint_models(
        self, q: ArrayLike | None = None, *, surfaces: bool = False
    ) -> list[pin.RigidConstraintModel]:
        """The rigid constraints as Pinocchio ``RigidConstraintModel`` s, for ``pin.constraintDynamics`` as a reference.

        A weld is ``CONTACT_6D`` and a point grasp ``CONTACT_3D``, between the
        tool frame (joint 1) and the object's grasp frame (joint 2), expressed
        ``LOCAL``.  In planar scenes the out-of-plane rows are identically
        zero, so use ``pin.ProximalSettings`` with ``mu > 0``.

        ``surfaces=True`` adds the rigid surface contacts, anchored at ``q``:
        one ``CONTACT_3D`` per contact point (contacts at the same point of the
        same body share it), between the point (joint 1) and the world point
        where it is at ``q`` (joint 2 = 0), expressed ``LOCAL``.  Pinocchio has
        no 1-D constraint, so this holds the point in all three directions,
        while a surface contact of the assembly constrains only the normal
        (Part II eq 9b): the two agree where three orthogonal planes hold one
        point, or where nothing else moves the point along the surface.  Named
        after its contacts, ``"contact0+contact1"``.
        """
        out = []
        for b in self.constraint_blocks:
            if b.kind == "surface":
                continue
            ctype = pin.ContactType.CONTACT_6D if b.kind == "weld" else pin.ContactType.CONTACT_3D
            tool, grasp = self.model.frames[b.frame_b], self.model.frames[b.frame_a]
            cm = pin.RigidConstraintModel(
                ctype,
                self.model,
                tool.parentJoint,
                tool.placement,
                grasp.parentJoint,
                grasp.placement,
                pin.ReferenceFrame.LOCAL,
            )
            cm.name = b.name
            out.append(cm)
        if not surfaces:
            return out
        if q is None:
            raise ParameterError(
                "rigid_constraint_models(surfaces=True) needs q, where the contact points are anchored"
            )
        data = self.create_data()
        pin.framesForwardKinematics(self.model, data, as_vector(q, self.nq, "q"))
        points: list[tuple[int, pin.SE3, list[str]]] = []
        for b in self.constraint_blocks:
            if b.kind != "surface":
                continue
            f = self.model.frames[b.frame_a]
            for joint, placement, names in points:
                if joint == f.parentJoint and np.allclose(placement.translation, f.placement.translation, atol=1e-12):
                    names.append(b.name)
                    break
            else:
                points.append((f.parentJoint, f.placement, [b.name]))
        for joint, placement, names in points:
            world = data.oMi[joint] * placement
            cm = pin.RigidConstraintModel(
                pin.ContactType.CONTACT_3D, self.model, joint, placement, 0, world, pin.ReferenceFrame.LOCAL
            )
            cm.name = "+".join(names)
            out.append(cm)
        return out

    def configuration(
        self, arm_q: Mapping[str, ArrayLike] | None = None, object_pose: pin.SE3 | ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """A full configuration from per-arm joint vectors and an object pose (not yet consistent).

        Arms not named get their neutral configuration.  Without
        ``object_pose`` the object is placed where the first grasp puts it
        (``oMobj = oMtool * grasp^-1``).  Follow with :meth:`project` to close
        every grasp and put contact points on their surfaces.
        """
        from formulations.arms import neutral_configuration

        arm_q = dict(arm_q or {})
        for name in arm_q:
            self.arm(name)
        q = pin.neutral(self.model)
        for a in self.arms:
            q[self.arm_q[a.name]] = (
                as_vector(arm_q[a.name], a.model.nq, f"q of arm {a.name!r}")
                if a.name in arm_q
                else neutral_configuration(a.model)
            )
        if self.obj is None:
            return q
        if object_pose is None and self.grasps:
            data = self.create_data()
            pin.framesForwardKinematics(self.model, data, q)
            g = self.grasps[0]
            pose = data.oMf[self.tool_frames[g.arm]] * g.placement.inverse()
        else:
            pose = _as_se3(object_pose, "object_pose")
        q[self.object_q] = self._object_q_from_pose(pose)
        return q

    def _object_q_from_pose(self, pose: pin.SE3) -> NDArray[np.float64]:
        if not self.planar:
            return np.asarray(pin.SE3ToXYZQUAT(pose), dtype=float)
        theta = float(np.arctan2(pose.rotation[1, 0], pose.rotation[0, 0]))
        return np.array([pose.translation[0], pose.translation[1], np.cos(theta), np.sin(theta)])

    def project(
        self,
        q: ArrayLike,
        *,
        tol: float = 1e-12,
        max_iter: int = 200,
        weights: ArrayLike | None = None,
        max_step: float = 0.2,
    ) -> NDArray[np.float64]:
        """Project ``q`` onto the constraint manifold ``Phi(q) = 0`` (grasps closed, contacts on surfaces).

        Damped Gauss-Newton on the stacked residual of
        :func:`formulations.dynamics.constraint_residual`, with steps of
        minimum ``weights``-norm in the tangent space (a large weight keeps a
        coordinate nearly fixed, e.g. the object to solve for the arms), at most
        ``max_step`` per coordinate per iteration, applied with
        ``pin.integrate`` (the object is a free-flyer).  Raises
        :class:`ConstraintViolationError` with the final residual if it does
        not converge.  It knows no joint limits:
        :func:`formulations.closure.closed_configuration` is the same iteration
        within them.
        """
        from formulations.closure import project_onto_constraints

        return project_onto_constraints(self, q, tol=tol, max_iter=max_iter, weights=weights, max_step=max_step)

    def project_velocity(self, q: ArrayLike, v: ArrayLike, *, metric: ArrayLike | None = None) -> NDArray[np.float64]:
        """The velocity closest to ``v`` (in the ``metric`` norm, default identity) with ``J_c(q) v = 0``."""
        from formulations.dynamics import constraint_jacobian

        q = as_vector(q, self.nq, "q")
        v = as_vector(v, self.nv, "v")
        if self.n_constraints == 0:
            return v.copy()
        J = constraint_jacobian(self, self.create_data(), q)
        Winv = np.eye(self.nv) if metric is None else np.linalg.inv(as_spd(metric, self.nv, "metric"))
        A = J @ Winv @ J.T + 1e-14 * np.eye(J.shape[0])
        return np.asarray(v - Winv @ J.T @ np.linalg.solve(A, J @ v))

    def summary(self) -> str:
        """A few lines describing the assembly (for the CLI and for ``print``)."""
        lines = [f"Assembly: {len(self.arms)} arm(s), nq={self.nq}, nv={self.nv}, actuated={self.n_actuated}"]
        for a in self.arms:
            lines.append(f"  arm {a.name!r}: {a.model.name or 'model'} with {a.model.nv} joints, tool {a.tool_frame!r}")
        if self.obj is not None:
            kind = "planar body" if self.planar else "free-flyer"
            lines.append(f"  object {self.obj.name!r}: {kind}, mass {self.obj.mass:g} kg")
        for b in self.constraint_blocks:
            lines.append(f"  constraint {b.name}: {b.kind}, {b.rows.stop - b.rows.start} row(s)")
        for fid, c in self.elastic_contacts:
            lines.append(f"  elastic contact {self.model.frames[fid].name} on {c.surface.name!r}")
        lines.append(f"  {self.n_constraints} constraint rows in all")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return self.summary()
