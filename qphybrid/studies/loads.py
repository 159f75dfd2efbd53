"""The load-distribution kernel: one study point -> one flat row (seed Part III eqs 27-28 under torque limits).

:func:`load_point` builds (or takes from the worker's cache) the scene of
:mod:`qphybrid.studies.scene`, calls :func:`qphybrid.distribute_load` for the
object acceleration of the point (static by default) in the point's metric, and
returns plain numbers, so a list of rows is a plain :class:`pandas.DataFrame`.
Everything in a row is SI (the scene's ``length_unit`` only changes how the
problem is written down and solved; the answer is converted back).

Columns (``<arm>`` is ``left`` or ``right``, ``k = 1..ndof``):

- the inputs: every name of :data:`PARAMETERS`, defaults filled in;
- ``<arm>_fx, <arm>_fy, <arm>_fz`` (N) and ``<arm>_mx, <arm>_my, <arm>_mz`` (N m):
  the wrench the arm applies to the object about its grasp point, world frame;
- ``<arm>_share``: the arm's part of the resultant force, ``f_i . f / |f|^2``
  with ``f = sum f_i`` (the two shares add up to 1; 0.5 each is an even split);
- ``<arm>_tau<k>`` (N m), ``<arm>_util<k>`` (``|tau| / tau_max``),
  ``<arm>_util_max``, ``<arm>_binding`` (a limit of this arm binds); ``util_max``;
- ``internal_pinv``, ``internal_inertia``: the norm of the internal part of the
  stacked grasp wrenches ``(I - Q^+ Q) F_s`` under each metric's definition
  (Moore-Penrose, and Erhart-Hirche with equal virtual masses), SI components;
  ``internal_<metric>_force`` and ``internal_<metric>_moment``: the norms of its
  force (N) and moment (N m) components;
- ``binding``: the joints whose limit binds, ``";"``-separated (``""`` if none);
  ``n_binding``; ``feasible``: the demand is met within the limits, without slack;
  ``torque_excess``: the largest slack on the torque limits (N m, 0 if feasible);
- ``qdd_max``: the largest arm joint acceleration of the solution (rad/s^2):
  0 (to round-off) for a static point, since :func:`~qphybrid.distribute_load`
  pins the redundant arms' self-motion; the check that a row is a static hold;
- ``solve_time``: seconds in the QP backend (the only column that differs
  between two runs of the same point); ``error``: ``""``, or why the point
  failed (an unreachable pose, a solver failure); its numbers are then NaN.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Final, NamedTuple

import numpy as np

from formulations._checks import count
from formulations.errors import ParameterError, QPHybridError, UnknownNameError
from formulations.grasp import internal_force
from qphybrid.distribution import distribute_load
from qphybrid.solvers import get_solver
from qphybrid.studies.scene import ARMS, LENGTH_UNITS, SceneSpec, build_scene
from qphybrid.studies.spec import Study, Uniform

#: The load-sharing metrics a study can sweep (``"weighted"`` needs a matrix, so it is not a study parameter).
STUDY_METRICS: Final[tuple[str, ...]] = ("pinv", "inertia", "torque")
#: Object acceleration parameters: CoM linear (m/s^2) and angular (rad/s^2), world frame.
ACCELERATIONS: Final[tuple[str, ...]] = ("ax", "ay", "az", "alpha_x", "alpha_y", "alpha_z")
WRENCH: Final[tuple[str, ...]] = ("fx", "fy", "fz", "mx", "my", "mz")
INTERNAL_COLUMNS: Final[tuple[str, ...]] = tuple(
    f"internal_{m}{part}" for m in ("pinv", "inertia") for part in ("", "_force", "_moment")
)


class Parameter(NamedTuple):
    """A study parameter: its type (``int``, ``float`` or ``str``), default, unit and meaning."""

    kind: type
    default: Any
    unit: str
    help: str


_SCENE_DEFAULTS = SceneSpec()
#: Every parameter a load study point may set (anything else is refused).
PARAMETERS: Final[dict[str, Parameter]] = {
    "ndof": Parameter(int, _SCENE_DEFAULTS.ndof, "", "joints per arm (7: redundant, 6: the seed's closed forms)"),
    "payload": Parameter(float, _SCENE_DEFAULTS.payload, "kg", "object mass"),
    "inertia_scale": Parameter(float, 1.0, "", "object rotational inertia relative to a solid box"),
    "half_width": Parameter(float, _SCENE_DEFAULTS.half_width, "m", "grasp centre to each grasp"),
    "asymmetry": Parameter(float, 0.0, "m", "CoM offset from the grasp centre towards the left arm"),
    "x": Parameter(float, _SCENE_DEFAULTS.x, "m", "grasp centre, world x"),
    "y": Parameter(float, _SCENE_DEFAULTS.y, "m", "grasp centre, world y"),
    "z": Parameter(float, _SCENE_DEFAULTS.z, "m", "grasp centre, world z"),
    "yaw": Parameter(float, 0.0, "rad", "object rotation about world z"),
    "tilt": Parameter(float, 0.0, "rad", "object rotation about the grasp line"),
    "left_effort": Parameter(float, 1.0, "", "left arm's effort limits relative to the built-in arm"),
    "right_effort": Parameter(float, 1.0, "", "right arm's effort limits relative to the built-in arm"),
    "length_unit": Parameter(str, "m", "", "unit the problem is written in: " + ", ".join(LENGTH_UNITS)),
    "table": Parameter(int, 0, "", "1: a rigid table under the box's bottom centre (it carries what it can)"),
    **{a: Parameter(float, 0.0, "m/s^2", f"object CoM acceleration, {a[-1]}") for a in ACCELERATIONS[:3]},
    **{a: Parameter(float, 0.0, "rad/s^2", f"object angular acceleration, {a[-1]}") for a in ACCELERATIONS[3:]},
    "metric": Parameter(str, "pinv", "", "load-sharing metric: " + ", ".join(STUDY_METRICS)),
    "solver": Parameter(str, "daqp", "", "QP solver name"),
}
_SCENE_FIELDS: Final[tuple[str, ...]] = tuple(n for n in PARAMETERS if n in SceneSpec.__dataclass_fields__)


class GridSyntaxError(ParameterError):
    """A ``--grid`` specification that cannot be read; ``token`` is the offending piece."""

    def __init__(self, token: str, why: str) -> None:
        self.token = token
        super().__init__(f"bad grid token {token!r}: {why}")


# --------------------------------------------------------------------------- points


def resolve(point: Mapping[str, Any]) -> dict[str, Any]:
    """``point`` with every parameter present, converted to its type, and checked (typed errors).

    Raises:
        UnknownNameError: a parameter, metric or length unit that does not exist.
        ParameterError: a value of the wrong type or out of range (e.g. ``payload <= 0``).
    """
    unknown = [k for k in point if k not in PARAMETERS]
    if unknown:
        raise UnknownNameError("load-study parameter", unknown[0], PARAMETERS)
    out: dict[str, Any] = {}
    for name, p in PARAMETERS.items():
        value = point.get(name, p.default)
        out[name] = _convert(name, value, p.kind)
    if out["metric"] not in STUDY_METRICS:
        raise UnknownNameError("study metric", out["metric"], STUDY_METRICS)
    _scene_spec(out)  # raises on a bad geometry
    return out


def _convert(name: str, value: Any, kind: type) -> Any:
    if kind is str:
        if not isinstance(value, str):
            raise ParameterError(f"parameter {name!r} must be a string, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ParameterError(f"parameter {name!r} must be a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ParameterError(f"parameter {name!r} must be finite, got {value!r}")
    if kind is int:
        if not x.is_integer():
            raise ParameterError(f"parameter {name!r} must be an integer, got {value!r}")
        return int(x)
    return x


def _scene_spec(p: Mapping[str, Any]) -> SceneSpec:
    return SceneSpec(**{n: p[n] for n in _SCENE_FIELDS})


def check_points(points: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Every point :func:`resolve` d, and every solver name looked up once (before any work is sent out).

    Raises:
        UnknownNameError, ParameterError: as :func:`resolve`.
        SolverNotFound: an unknown or uninstalled solver.
    """
    out = [resolve(p) for p in points]
    for name in sorted({p["solver"] for p in out}):
        get_solver(name)
    return out


# --------------------------------------------------------------------------- the kernel


def load_point(point: Mapping[str, Any]) -> dict[str, Any]:
    """Solve one load-distribution point and return its row (see the module docstring for the columns).

    Module level and free of state other than the worker's scene cache, so it
    pickles to process pools and Dask workers.  Bad parameters raise; a point
    that cannot be solved (an unreachable pose, a solver failure) returns a row
    with ``error`` set and NaN numbers.
    """
    p = resolve(point)
    row: dict[str, Any] = dict(p)
    try:
        row.update(_solve(p))
        row["error"] = ""
    except QPHybridError as exc:
        row.update(_nan_row(p["ndof"]))
        row["error"] = f"{type(exc).__name__}: {exc}"
    return row


def _solve(p: Mapping[str, Any]) -> dict[str, Any]:
    scene = build_scene(_scene_spec(p))
    s = scene.scale
    a = np.array([p[n] for n in ACCELERATIONS], dtype=float)
    a_o = None if not a.any() else np.concatenate([s * a[:3], a[3:]])
    out = distribute_load(scene.assembly, scene.q, None, a_o, metric=p["metric"], solver=p["solver"])
    asm = scene.assembly
    row: dict[str, Any] = {}
    F = np.concatenate([_to_si(out.wrenches[arm], s) for arm in ARMS])
    f_total = F[0:3] + F[6:9]
    denom = float(f_total @ f_total)
    util_all = 0.0
    for k, arm in enumerate(ARMS):
        w = F[6 * k : 6 * k + 6]
        row.update({f"{arm}_{c}": float(v) for c, v in zip(WRENCH, w, strict=True)})
        row[f"{arm}_share"] = float(w[:3] @ f_total / denom) if denom > 0 else math.nan
        tau = out.torques[arm] / (s * s)
        util = np.abs(tau) / scene.effort_limits[arm]
        row.update({f"{arm}_tau{j + 1}": float(t) for j, t in enumerate(tau)})
        row.update({f"{arm}_util{j + 1}": float(u) for j, u in enumerate(util)})
        row[f"{arm}_util_max"] = float(util.max())
        row[f"{arm}_binding"] = any(b.startswith(f"{arm}/") for b in out.binding)
        util_all = max(util_all, float(util.max()))
    row["util_max"] = util_all
    f_p = internal_force(F, scene.Q, "pinv")
    f_i = internal_force(F, scene.Q, "inertia", M=scene.M_v)
    row["internal_pinv"] = float(np.linalg.norm(f_p))
    row["internal_inertia"] = float(np.linalg.norm(f_i))
    row["internal_pinv_force"] = float(np.linalg.norm(np.r_[f_p[0:3], f_p[6:9]]))
    row["internal_pinv_moment"] = float(np.linalg.norm(np.r_[f_p[3:6], f_p[9:12]]))
    row["internal_inertia_force"] = float(np.linalg.norm(np.r_[f_i[0:3], f_i[6:9]]))
    row["internal_inertia_moment"] = float(np.linalg.norm(np.r_[f_i[3:6], f_i[9:12]]))
    row["binding"] = ";".join(out.binding)
    row["n_binding"] = len(out.binding)
    row["feasible"] = bool(out.feasible)
    excess = out.slacks.get("torque_limits")
    row["torque_excess"] = float(excess.max()) / (s * s) if excess is not None and excess.size else 0.0
    arm_v = np.concatenate([np.arange(asm.arm_v[arm].start, asm.arm_v[arm].stop) for arm in ARMS])
    row["qdd_max"] = float(np.abs(out.solution.qdd[arm_v]).max())
    row["solve_time"] = float(out.solve_time)
    return row


def _to_si(wrench: np.ndarray, s: float) -> np.ndarray:
    """A wrench in ``kg, <unit>, s`` back to N and N m."""
    return np.concatenate([wrench[:3] / s, wrench[3:] / (s * s)])


def _nan_row(ndof: int) -> dict[str, Any]:
    nan = math.nan
    row: dict[str, Any] = {}
    for arm in ARMS:
        row.update({f"{arm}_{c}": nan for c in WRENCH})
        row[f"{arm}_share"] = nan
        row.update({f"{arm}_tau{j + 1}": nan for j in range(ndof)})
        row.update({f"{arm}_util{j + 1}": nan for j in range(ndof)})
        row[f"{arm}_util_max"] = nan
        row[f"{arm}_binding"] = False
    for name in INTERNAL_COLUMNS:
        row[name] = nan
    row["util_max"] = nan
    row.update(binding="", n_binding=0, feasible=False, torque_excess=nan, qdd_max=nan, solve_time=nan)
    return row


# --------------------------------------------------------------------------- failed rows


def failure_reason(error: str) -> str:
    """The short form of a row's ``error``: its type and first clause (what the summary groups by)."""
    kind, _, text = error.partition(": ")
    clause = text.split(";")[0].split(" (on its null-space")[0]
    return f"{kind}: {clause[:120]}" if text else kind


def failure_summary(table: Any) -> list[str]:
    """Lines that count the failed rows of a study table, per metric and solver, with their reasons.

    ``table`` is what :func:`qphybrid.studies.run` returns.  Empty when no row failed.
    """
    failed = table[table["error"] != ""]
    if failed.empty:
        return []
    lines = [f"{len(failed)} of {len(table)} rows failed:"]
    reasons = failed["error"].map(failure_reason)
    groups = failed.assign(reason=reasons).groupby(["metric", "solver", "reason"], sort=True).size()
    for (metric, solver, reason), n_failed in groups.items():
        total = int(((table["metric"] == metric) & (table["solver"] == solver)).sum())
        lines.append(f"  {n_failed} of {total} {metric!r} rows with solver {solver!r}: {reason}")
    return lines


# --------------------------------------------------------------------------- standard sweeps

#: The standard sweeps of issue 7, by name (see :func:`load_study`).
STANDARD_STUDIES: Final[tuple[str, ...]] = ("payload", "asymmetry", "weakened", "units")
#: Fixed in every standard sweep: non-redundant arms, the seed's square Jacobians (see :func:`load_study`).
STANDARD_FIXED: Final[dict[str, Any]] = {"ndof": 6}


def load_study(name: str = "payload", *, n: int | None = None, **fixed: Any) -> Study:
    """A standard load study by name; ``fixed`` adds or overrides fixed parameters, ``n`` sets the resolution.

    - ``"payload"``: payload 1..60 kg (``n`` values, default 60) x every metric,
      with the CoM 5 cm off the grasp centre (``asymmetry=0.05``) and equal arms:
      utilization against payload, and where each metric first hits a limit.
    - ``"asymmetry"``: asymmetry -0.1..0.1 m (``n``, default 21) x every metric at 10 kg:
      the internal stress each metric causes as the grasp becomes asymmetric.
    - ``"weakened"``: payload 1..40 kg (``n``, default 40) x every metric with the
      right arm at half strength (``right_effort=0.5``), symmetric grasp.
    - ``"units"``: length unit m, cm, mm x every metric at 10 kg with ``asymmetry=0.05``:
      ``"inertia"`` gives the same wrenches in every unit, ``"pinv"`` does not.

    Every standard sweep fixes :data:`STANDARD_FIXED`: 6-DoF arms, the seed's
    square Jacobians (pass ``ndof=7`` for redundant arms, whose self-motion
    :func:`~qphybrid.distribute_load` pins), with the default solver.

    Raises:
        UnknownNameError: an unknown study name or parameter.
        ParameterError: ``n < 2``, or a fixed value that is also swept.
    """
    metrics = list(STUDY_METRICS)
    grids: dict[str, tuple[dict[str, Sequence[Any]], dict[str, Any]]] = {
        "payload": (
            {"payload": _linspace(1.0, 60.0, n or 60), "metric": metrics},
            {"asymmetry": 0.05},
        ),
        "asymmetry": (
            {"asymmetry": _linspace(-0.1, 0.1, n or 21), "metric": metrics},
            {"payload": 10.0},
        ),
        "weakened": (
            {"payload": _linspace(1.0, 40.0, n or 40), "metric": metrics},
            {"right_effort": 0.5},
        ),
        "units": ({"length_unit": list(LENGTH_UNITS), "metric": metrics}, {"payload": 10.0, "asymmetry": 0.05}),
    }
    if name not in grids:
        raise UnknownNameError("standard load study", name, STANDARD_STUDIES)
    for key in fixed:
        if key not in PARAMETERS:
            raise UnknownNameError("load-study parameter", key, PARAMETERS)
    swept, base = grids[name]
    return Study(swept, fixed={**STANDARD_FIXED, **base, **fixed})


def _linspace(low: float, high: float, n: int) -> list[float]:
    if count(n, "n") < 2:
        raise ParameterError(f"a sweep needs at least 2 values, got n={n}")
    return [round(float(v), 12) for v in np.linspace(low, high, n)]


# --------------------------------------------------------------------------- --grid parsing


def parse_grid(specs: str | Sequence[str]) -> dict[str, list[Any] | Uniform]:
    """Read ``--grid`` text such as ``"payload=1:10:10,metric=pinv,inertia,torque"`` into study parameters.

    Each ``name=...`` starts a parameter; the comma-separated tokens after it
    (until the next ``name=``) are more of its values.  A value is a number, a
    word (for ``metric``, ``solver``, ``length_unit``), ``low:high:count``
    (``count`` evenly spaced values, ends included), or ``low:high`` (a uniform
    range, for random studies only: ``--samples``).  Several specs (several
    ``--grid`` options) are merged.

    Raises:
        GridSyntaxError: a token that cannot be read (the message names it).
        UnknownNameError: an unknown parameter name.
    """
    items = [specs] if isinstance(specs, str) else list(specs)
    out: dict[str, list[Any] | Uniform] = {}
    current: str | None = None
    for spec in items:
        for raw in spec.split(","):
            token = raw.strip()
            if not token:
                raise GridSyntaxError(raw, "empty value (two commas in a row, or a trailing comma)")
            if "=" in token:
                name, _, value = token.partition("=")
                name = name.strip()
                if not name:
                    raise GridSyntaxError(token, "no parameter name before '='")
                if name not in PARAMETERS:
                    raise UnknownNameError("load-study parameter", name, PARAMETERS)
                if name in out:
                    raise GridSyntaxError(token, f"parameter {name!r} is given twice")
                current = name
                out[name] = []
                value = value.strip()
                if not value:
                    raise GridSyntaxError(token, f"no value for {name!r}")
            else:
                value = token
            if current is None:
                raise GridSyntaxError(token, "a value before any 'name='")
            _add_values(out, current, value, token)
    return out


def _add_values(out: dict[str, list[Any] | Uniform], name: str, text: str, token: str) -> None:
    """Append the values of ``text`` (one comma-separated piece of ``token``) to parameter ``name``."""
    kind = PARAMETERS[name].kind
    values = out[name]
    if isinstance(values, Uniform):
        raise GridSyntaxError(token, f"{name!r} is already a range {values.low}:{values.high}; add no more values")
    if kind is str:  # words are taken as they are: a solver name such as casadi:qpoases has a colon
        values.append(text)
        return
    if ":" in text:
        parts = text.split(":")
        if len(parts) not in (2, 3):
            raise GridSyntaxError(token, "a range is low:high:count (or low:high with --samples)")
        low, high = (_number(token, part) for part in parts[:2])
        if len(parts) == 2:
            if values:
                raise GridSyntaxError(token, "a low:high range cannot be mixed with other values")
            if high < low:
                raise GridSyntaxError(token, "low must be <= high")
            out[name] = Uniform(low, high)
            return
        count = _number(token, parts[2])
        if not float(count).is_integer() or count < 1:
            raise GridSyntaxError(token, f"the count must be a positive integer, got {parts[2]!r}")
        grid = [low] if count == 1 else _linspace(low, high, int(count))
        values.extend(int(v) if kind is int else v for v in grid)
        return
    x = _number(token, text)
    if kind is int:
        if not x.is_integer():
            raise GridSyntaxError(token, f"{name!r} takes integers")
        values.append(int(x))
    else:
        values.append(x)


def _number(token: str, text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise GridSyntaxError(token, f"{text.strip()!r} is not a number") from None
    if not math.isfinite(x):
        raise GridSyntaxError(token, f"{text.strip()!r} is not finite")
    return x


def grid_study(
    specs: str | Sequence[str], *, samples: int | None = None, seed: int = 0, fixed: Mapping[str, Any] | None = None
) -> Study:
    """A :class:`Study` from ``--grid`` text: a grid, or ``samples`` random points (ranges become :class:`Uniform`).

    Raises:
        GridSyntaxError: bad text, or a ``low:high`` range on a grid (it needs a count).
    """
    params = parse_grid(specs)
    if not params:
        raise GridSyntaxError(str(specs), "no parameters")
    if samples is None:
        for name, values in params.items():
            if isinstance(values, Uniform):
                raise GridSyntaxError(
                    f"{name}={values.low:g}:{values.high:g}",
                    "a low:high range is for random studies: add a count (low:high:count) or use --samples",
                )
        return Study(params, fixed=dict(fixed or {}))
    return Study(params, fixed=dict(fixed or {}), kind="random", samples=samples, seed=seed)


__all__ = [
    "ACCELERATIONS",
    "PARAMETERS",
    "STANDARD_FIXED",
    "STANDARD_STUDIES",
    "STUDY_METRICS",
    "GridSyntaxError",
    "Parameter",
    "check_points",
    "failure_reason",
    "failure_summary",
    "grid_study",
    "load_point",
    "load_study",
    "parse_grid",
    "resolve",
]
