"""``qphybrid run cooperative``: seed Part III, two arms carrying a box that slides on a table.

Two spatial arms (:func:`sim.scenes.two_arms_box_on_table`) hold a 2 kg box by its side faces.  The
box's bottom centre slides along a rest-to-rest quintic on the table while the arms press it on
with ``lambda_d`` and squeeze it with ``squeeze`` newtons (the internal wrench ``F_int_d``: equal and
opposite forces along the grasp line), under torque limits that bind while the box accelerates.

The plant's table is rigid and unilateral (:mod:`sim.unilateral`): it pushes and never pulls, so a
controller that pulled the box up would lift it off (a lift-off event, counted in the results).
While the arms press, the run equals one on the seed's bilateral table (Part III eq 16).  The
controllers model the table as the seed does, a bilateral constraint.

- ``computed_torque`` (default): 7-DoF arms, :class:`~qphybrid.laws.CooperativeAccelerationLaw`
  (eq 41 at the acceleration level, eqs 43-44) through :class:`~qphybrid.HybridController`: a hard
  object tangent task, the hard table force, the internal wrench ``S f_cl*``, the load-sharing metric
  for the rest, a null-space posture; when a limit makes the hard targets infeasible the QP solves
  them as weighted least squares (mode ``"soft"``) inside the torque box.
- ``robust_adaptive``: :class:`~qphybrid.laws.CooperativeRobustAdaptive` (eqs 45-49) needs the square
  ``J_c^-1`` of non-redundant arms, so it runs on ``two_arms_box_on_table(6)`` (6-DoF arms), with the
  box's nominal mass off by 25 %; it is realized as a torque target (the QP clips it to the limits).

The numbers are in :data:`COOP` and printed by each run.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from sim.options import StepLimit, check_duration, check_step, sliding_limit, tracking_limit
from sim.runlog import (
    Array,
    ScenarioError,
    check_out_dir,
    closed_loop,
    figure_setup,
    print_table,
    real_time_factor,
    rms,
    validate_name,
)
from sim.view.run import save_run, view_recorder

__all__ = ["COOP", "COOPERATIVE_LAWS", "LOAD_SHARING", "run_cooperative", "step_limits", "view_assembly"]

#: The Part III laws of the scenario.
COOPERATIVE_LAWS: tuple[str, ...] = ("computed_torque", "robust_adaptive")
#: The metrics usable from the command line (``"weighted"`` needs a weight matrix, see :mod:`qphybrid.load_sharing`).
LOAD_SHARING: tuple[str, ...] = ("pinv", "inertia", "torque")

#: The scenario's numbers (SI units).
COOP: dict[str, Any] = {
    "mass": 2.0,  # box mass [kg] (0.3 x 0.3 x 0.2 m)
    "nominal_mass": 1.5,  # the robust adaptive law's model of it [kg]
    # slide of the box's bottom centre on the table [m] (x, y): 11.7 cm, which keeps the 7-DoF arms' joints
    # 0.038 rad inside their limits (a 13.4 cm slide to (-0.12, 0.06) would need left/joint4 0.011 rad past its own)
    "stroke": (-0.10, 0.06),
    "t_start": 0.2,  # the slide starts [s] ...
    "t_move": 0.4,  # ... and lasts [s] (peak speed 0.55 m/s, peak acceleration 4.2 m/s^2)
    "lambda_d": 15.0,  # desired normal force on the table [N] (the box weighs 19.6 N)
    "squeeze": 20.0,  # desired squeeze along the grasp line [N]
    "tau_limit": 38.0,  # joint torque limits [N m]: the start hold needs 37.1 (31.4 at the end), the slide 40.8
    "computed_torque": {"k_p": 100.0, "k_v": 25.0, "k_f": 10.0},
    "robust_adaptive": {"k": 30.0, "k_u": 8.0, "k_f": 10.0, "Gamma": 0.1, "sigma0": 1.0, "theta_bar": 100.0},
}


def view_assembly(ndof: int, mass: float, robot: str | None = None) -> Any:
    """The true assembly of a run (``ndof``-DoF arms, or two ``robot`` arms; a ``mass`` kg box), to view its log."""
    from sim.scenes import two_arms_box_on_table

    if robot is None:
        return two_arms_box_on_table(ndof, mass=mass)
    from formulations.robots import load_robot

    return two_arms_box_on_table(ndof, mass=mass, arm=load_robot(robot))


def _box_start(asm: Any, q: Array) -> tuple[Array, Array]:
    """Tangent coordinates of the box's table contact point and the box orientation at ``q``."""
    import pinocchio as pin

    data = asm.create_data()
    pin.framesForwardKinematics(asm.model, data, q)
    p = data.oMf[asm.model.getFrameId("contact0")].translation
    x_t0 = np.asarray(asm.contacts[0].surface.tangent_coordinates(p), dtype=float)
    return x_t0, data.oMf[asm.object_frame].rotation.copy()


def _robot_arm(law: str, robot: str) -> Any:
    """The arm model of ``robot`` (:data:`formulations.robots.ROBOTS`); the robust adaptive law needs 6 joints."""
    from formulations.robots import load_robot

    arm = load_robot(robot)
    if law != "computed_torque" and arm.nv != 6:
        raise ScenarioError(f"--law {law} needs 6-DoF arms (the square J_c of eq 37); --robot {robot} has {arm.nv}")
    return arm


def _build(law: str, solver: str, load_sharing: str, robot: str | None = None) -> tuple[Any, Any, Array, int, Any]:
    """``(controller, true assembly, q0, ndof, torque limits)`` of one law, on the built-in arms or ``robot``."""
    from qphybrid import CooperativeAccelerationLaw, HybridController
    from qphybrid.laws import ConstantOrientation, CooperativeRobustAdaptive, GraspGeometry, PolynomialTrajectory
    from sim.scenes import two_arms_box_on_table, two_arms_box_q

    ndof = 7 if law == "computed_torque" else 6
    arm = None
    tau_limit: Any = COOP["tau_limit"]
    if robot is not None:
        arm = _robot_arm(law, robot)
        ndof = arm.nv
    true = two_arms_box_on_table(ndof, mass=COOP["mass"], arm=arm, unilateral=True)  # the table only pushes
    q0 = two_arms_box_q(true)
    if robot is not None:
        tau_limit = true.effort_limits()  # the URDF's
    x_t0, R0 = _box_start(true, q0)
    traj = PolynomialTrajectory.rest_to_rest(
        x_t0, x_t0 + np.asarray(COOP["stroke"]), COOP["t_move"], t_start=COOP["t_start"]
    )
    s = COOP["squeeze"]
    F_int_d = np.array([0.0, -s, 0.0, 0.0, 0.0, 0.0, 0.0, s, 0.0, 0.0, 0.0, 0.0])  # left pushes -y, right +y
    geo = GraspGeometry(true)  # the squeeze in the internal-force basis S at q0 (eq 28), held constant
    _, S = geo.matrices(geo.offsets(geo.assembly.create_data(), q0))
    f_cl_d = np.linalg.lstsq(S, F_int_d, rcond=None)[0]
    common = dict(orientation=ConstantOrientation(R0), lambda_d=COOP["lambda_d"], f_cl_d=f_cl_d)
    ctl: Any
    if law == "computed_torque":
        nominal = true
        ctl = CooperativeAccelerationLaw(nominal, traj, **common, **COOP["computed_torque"])
    else:
        nominal = two_arms_box_on_table(ndof, mass=COOP["nominal_mass"], arm=arm)
        ctl = CooperativeRobustAdaptive(nominal, traj, **common, **COOP["robust_adaptive"])
    ctrl = HybridController(nominal, ctl, solver=solver, load_sharing=load_sharing, torque_limits=tau_limit)
    return ctrl, true, q0, ndof, tau_limit


def step_limits(law: str, robot: str | None = None) -> dict[str, StepLimit]:
    """The largest step each law run for ``law`` (one of :data:`COOPERATIVE_LAWS` or ``"all"``) accepts.

    - ``computed_torque``: the object's tangent error mode ``s^2 + k_v s + k_p`` (eqs 41, 43), its fastest root;
    - ``robust_adaptive``: the sliding variable decays at ``k / lambda_min(E_t^T M_c E_t)`` (eqs 45-47,
      ``M_c`` of eq 40 for the true 6-DoF scene at the start, on the arms of ``robot`` if given).

    Each rate gives ``dt <= 1.5 / rate`` (:func:`sim.options.zoh_limit`).
    """
    from formulations.cooperative import CooperativeConstraintSpace
    from sim.scenes import two_arms_box_on_table, two_arms_box_q

    laws = COOPERATIVE_LAWS if law == "all" else (validate_name("law", law, (*COOPERATIVE_LAWS, "all")),)
    out: dict[str, StepLimit] = {}
    for name in laws:
        gains = COOP[name]
        if name == "computed_torque":
            out[name] = tracking_limit(name, gains["k_p"], gains["k_v"])
            continue
        arm = None if robot is None else _robot_arm(name, robot)
        true = two_arms_box_on_table(6, mass=COOP["mass"], arm=arm)
        q0 = two_arms_box_q(true)
        t = CooperativeConstraintSpace(true).terms(true.create_data(), q0, np.zeros(true.nv))
        out[name] = sliding_limit(name, gains["k"], t.E_t.T @ t.M_c @ t.E_t, "M_c, tangent")
    return out


class _Recorder:
    """What the plant measured after each step: the table force and the squeeze along the grasp line."""

    def __init__(self) -> None:
        self.table: list[float] = []
        self.squeeze: list[float] = []
        self.lift_offs = 0

    def __call__(self, plant: Any) -> None:
        self.lift_offs += sum(e.kind == "loss" for e in plant.last_events)
        w = plant.last_grasp_wrenches
        self.table.append(float(plant.last_surface_forces["contact0"]))
        self.squeeze.append(0.5 * float(w["right"][1] - w["left"][1]))


def _summary(
    name: str, H: dict[str, Array], rec: _Recorder, wall_time: float, ndof: int, tau_limit: Any
) -> dict[str, str]:
    e = np.linalg.norm(H["error"][:, :2], axis=1)
    table = np.asarray(rec.table)
    squeeze = np.asarray(rec.squeeze)
    bound = H["limit_bound"].any(axis=1)
    util = np.abs(H["tau"]) / tau_limit
    return {
        "law": f"{name} ({ndof}-DoF)",
        "e_t final [mm]": f"{1e3 * e[-1]:.3g}",
        "e_t RMS [mm]": f"{1e3 * rms(e):.3g}",
        "e_t max [mm]": f"{1e3 * e.max():.3g}",
        "table err final [N]": f"{abs(table[-1] - COOP['lambda_d']):.3g}",
        "squeeze err final [N]": f"{abs(squeeze[-1] - COOP['squeeze']):.3g}",
        "max util": f"{util.max():.2f}",
        "limit steps": f"{int(bound.sum())}",
        "soft steps": f"{int((H['mode'] == 'soft').sum())}",
        "lift-offs": f"{rec.lift_offs}",
        "solve/step [us]": f"{1e6 * np.mean(H['step_time']):.0f}",
        "wall [s]": f"{wall_time:.1f}",
        "real-time factor": f"{real_time_factor(H, wall_time):.2f}",
    }


def _figures(out: Path, runs: dict[str, tuple[dict[str, Array], _Recorder, int]], tau_limit: Any) -> list[Path]:
    plt = figure_setup()
    files = []
    lim = float(np.max(tau_limit))
    for name, (H, rec, ndof) in runs.items():
        t = H["t"]
        bound = H["limit_bound"].any(axis=1)
        fig, ax = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
        x, xd = H["signals.x_t"], H["signals.x_t"] - H["signals.e_t"]
        for k, (lab, c) in enumerate((("x", "C0"), ("y", "C1"))):
            ax[0, 0].plot(t, 1e2 * xd[:, k], color=c, ls="--", lw=1.2, label=f"desired {lab}")
            ax[0, 0].plot(t, 1e2 * x[:, k], color=c, lw=1.8, alpha=0.8, label=f"box {lab}")
        ax2 = ax[0, 0].twinx()
        ax2.plot(t, 1e3 * np.linalg.norm(H["error"][:, :2], axis=1), color="C3", lw=1, label="|e_t| (right axis)")
        ax2.set_ylabel("tracking error $|e_t|$ [mm]", color="C3")
        ax2.grid(False)
        ax[0, 0].set(title="Box sliding on the table", ylabel="contact point position [cm]")
        h1, l1 = ax[0, 0].get_legend_handles_labels()
        h2, l2 = ax2.get_legend_handles_labels()
        ax[0, 0].legend(h1 + h2, l1 + l2, loc="center right")
        ax[0, 1].plot(t, rec.table, color="C0", label="table normal force (measured)")
        ax[0, 1].axhline(COOP["lambda_d"], color="C0", ls="--", lw=1.2, label=r"desired $\lambda_d$")
        ax[0, 1].plot(t, rec.squeeze, color="C2", label="squeeze (measured)")
        ax[0, 1].axhline(COOP["squeeze"], color="C2", ls="--", lw=1.2, label="desired squeeze")
        ax[0, 1].set(title="Contact and internal forces", ylabel="force [N]")
        ax[0, 1].set_ylim(0, 1.6 * max(COOP["lambda_d"], COOP["squeeze"]))
        ax[0, 1].legend(loc="lower right", ncol=2)
        n = H["tau"].shape[1]
        half = n // 2
        for j in range(n):
            ax[1, 0].plot(
                t,
                H["tau"][:, j],
                lw=1.1,
                color=f"C{j % half}",
                ls="-" if j < half else ":",
                label=f"joint {j % half + 1}" if j < half else None,
            )
        ax[1, 0].axhline(
            lim, color="r", lw=1.2, label=f"{'largest ' if np.ndim(tau_limit) else ''}limit $\\pm${lim:g} N m"
        )
        ax[1, 0].axhline(-lim, color="r", lw=1.2)
        ax[1, 0].set(title="Joint torques (solid: left arm, dotted: right)", ylabel="torque [N m]", xlabel="time [s]")
        ax[1, 0].set_ylim(-1.45 * lim, 1.15 * lim)
        ax[1, 0].legend(loc="lower center", ncol=4, fontsize=7)
        util = np.abs(H["tau"]) / tau_limit
        ax[1, 1].plot(t, util[:, :half].max(axis=1), color="C0", label="left arm, max over joints")
        ax[1, 1].plot(t, util[:, half:].max(axis=1), color="C1", label="right arm, max over joints")
        ax[1, 1].axhline(1.0, color="r", lw=1.2, label="limit")
        for a_ in (ax[1, 0], ax[1, 1]):
            a_.fill_between(
                t,
                0,
                1,
                where=bound,
                transform=a_.get_xaxis_transform(),
                color="r",
                alpha=0.1,
                lw=0,
                label="a limit binds" if a_ is ax[1, 1] else None,
            )
        ax[1, 1].set(title="Torque utilization |tau| / limit", ylabel="utilization [-]", xlabel="time [s]")
        ax[1, 1].set_ylim(0, 1.15)
        ax[1, 1].legend(loc="lower right")
        fig.suptitle(
            f"Two {ndof}-DoF arms slide a {COOP['mass']:g} kg box on a table ({name.replace('_', ' ')}, "
            f"seed Part III); limits bind in {int(bound.sum())} of {len(t)} steps"
        )
        fig.tight_layout()
        path = out / ("cooperative.png" if name == "computed_torque" else f"cooperative_{name}.png")
        fig.savefig(path)
        plt.close(fig)
        files.append(path)
    return files


def run_cooperative(
    out_dir: str | os.PathLike[str],
    *,
    law: str = "computed_torque",
    load_sharing: str = "inertia",
    solver: str = "daqp",
    dt: float = 1e-3,
    duration: float = 2.0,
    progress: bool = True,
    robot: str | None = None,
    html: bool = False,
) -> dict[str, Any]:
    """Run the cooperative scenario for ``law`` (one of :data:`COOPERATIVE_LAWS` or ``"all"``).

    ``robot`` (a name of :data:`formulations.robots.ROBOTS`, e.g. ``"panda"``, ``"ur5"``; the
    first two need ``pip install 'qphybrid[robots]'``) replaces the built-in arms: their URDF
    effort limits replace ``tau_limit``, the closed start comes from the closed-chain inverse
    kinematics within their joint limits, and the plant reports any joint-limit crossing.

    Writes ``cooperative_<law>.npz`` (the controller history, keys with ``.`` as ``__``, plus the
    plant-measured ``table_force`` and ``squeeze``) and ``cooperative.png`` (computed torque) /
    ``cooperative_robust_adaptive.png`` under ``out_dir``; prints the numbers and a results table.
    With ``html`` each run also records its view (:class:`sim.view.ViewRecorder`, keys ``view__*`` in
    the npz) and writes its 3D animation ``cooperative_<law>.html``.
    Returns ``{"rows", "histories", "files", "wall_time"}``.
    """
    from qphybrid.solvers import available_solvers
    from sim.plant import Plant

    laws = COOPERATIVE_LAWS if law == "all" else (validate_name("law", law, (*COOPERATIVE_LAWS, "all")),)
    validate_name("load-sharing metric", load_sharing, LOAD_SHARING)
    validate_name("solver", solver, available_solvers())
    dt = check_step(dt, step_limits(law, robot).values(), option="dt")
    steps = check_duration(duration, dt, option="duration")
    out = check_out_dir(out_dir)
    print(
        f"cooperative scenario: {COOP['mass']:g} kg box slides {COOP['stroke']} m on the table from "
        f"t = {COOP['t_start']} s in {COOP['t_move']} s, lambda_d = {COOP['lambda_d']} N, squeeze "
        f"{COOP['squeeze']} N, |tau| <= {COOP['tau_limit']} N m, load sharing {load_sharing!r}, dt = {dt} s, "
        f"{duration} s, solver {solver}; the table is rigid and unilateral (it pushes, never pulls)"
    )
    for name in laws:
        print(
            f"  gains {name}: {COOP[name]}"
            + (
                ""
                if name == "computed_torque"
                else f" (6-DoF arms: J_c^-1 needed; nominal box mass {COOP['nominal_mass']} kg)"
            )
        )
    runs: dict[str, tuple[dict[str, Array], _Recorder, int]] = {}
    rows, files, total = [], [], 0.0
    tau_limit: Any = COOP["tau_limit"]
    for name in laws:
        ctrl, true, q0, ndof, tau_limit = _build(name, solver, load_sharing, robot)
        if robot is not None:
            print(f"  arms: two {robot} ({ndof} joints), effort limits {np.round(tau_limit[:ndof], 1).tolist()} N m")
        plant = Plant(true, dt)
        plant.reset(q0)
        rec = _Recorder()
        title = f"cooperative {name} ({ndof}-DoF arms, {COOP['mass']:g} kg box, {duration:g} s)"
        params = {"ndof": ndof, "mass": COOP["mass"], **({"robot": robot} if robot is not None else {})}
        view = view_recorder(true, dt, steps, html, "cooperative", params, title)
        wt = closed_loop(plant, ctrl, steps, progress=progress, desc=f"cooperative {name}", observe=(rec, view))
        total += wt
        H = ctrl.history.arrays()
        runs[name] = (H, rec, ndof)
        rows.append(_summary(name, H, rec, wt, ndof, tau_limit))
        print(f"  {name}: {plant.joint_limit_report.summary()}")
        log = dict(H, table_force=np.asarray(rec.table), squeeze=np.asarray(rec.squeeze))
        files += save_run(out / f"cooperative_{name}", log, true, view, H)
    print_table("results:", rows)
    files += _figures(out, runs, tau_limit)
    for f in files:
        print(f"wrote {f}")
    return {"rows": rows, "histories": {k: v[0] for k, v in runs.items()}, "files": files, "wall_time": total}
