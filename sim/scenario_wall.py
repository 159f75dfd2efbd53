"""``qphybrid run wall``: seed Part II's example (Fig. 6), the two-link tip tracing the wall x = a.

The tip slides along the wall ``x = a`` following ``y_d(t) = y0 + A cos(w t)`` while pressing with a
desired normal force, under each Part II law, realized by :class:`~qphybrid.HybridController` on
:class:`~sim.plant.Plant` (1 kHz, torque held over a step, forces measured one step late):

- ``computed_torque``: :class:`~qphybrid.laws.HybridComputedTorque` (eqs 29-32), exact model, rigid wall,
  realized as a hard tangent acceleration and normal force (eqs 35-36);
- ``robust_adaptive``: :class:`~qphybrid.laws.RobustAdaptiveHybrid` (eqs 37-43), nominal masses
  ``Theta_0 = [1, 1, 1.5, 1.25]`` against the true ``[1, 1, 1, 1]`` (the seed's Part I mismatch), rigid wall;
- ``impedance``: :class:`~qphybrid.laws.AdaptiveHybridImpedance` (eqs 53-59) on an elastic wall
  ``f = k_e x_f`` (eq 18) with the same model mismatch.

The rigid wall is bilateral, the seed's model (eq 9b: ``phi(p) = 0`` whatever the sign of the force,
so the wall could pull the tip); the laws press with ``lambda_d > 0`` and never ask it to.  A
one-sided wall is ``Contact(..., unilateral=True)`` (:mod:`sim.unilateral`).

The seed gives no numbers; :data:`WALL` holds the ones chosen (printed by each run).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from formulations.arms import planar_two_link
from formulations.assembly import Arm, Assembly, Contact
from formulations.surfaces import wall_x
from sim.options import StepLimit, check_duration, check_step, sliding_limit, tracking_limit
from sim.runlog import (
    Array,
    check_out_dir,
    closed_loop,
    figure_setup,
    print_table,
    real_time_factor,
    rms,
    validate_name,
)
from sim.view.run import save_run, view_recorder

__all__ = ["WALL", "WALL_LAWS", "run_wall", "step_limits", "view_assembly"]

#: The Part II laws of the wall scenario.
WALL_LAWS: tuple[str, ...] = ("computed_torque", "robust_adaptive", "impedance")

#: The scenario's numbers (SI units): wall, motion, force, model mismatch, gains (those of the law tests).
WALL: dict[str, Any] = {
    "a": 1.2,  # wall x = a [m]: the 2 m reach arm works at 60 % of its reach, away from singularities
    "y0": 0.6,  # centre of the stroke [m]
    "amplitude": 0.15,  # stroke amplitude [m]: +-0.15 m ...
    "omega": 2.0,  # ... at 2 rad/s (period 3.1 s, peak tip speed 0.3 m/s)
    "y_start": 0.70,  # initial tip height [m]: 5 cm below the desired start 0.75 m (a visible transient)
    "lambda_d": 10.0,  # desired normal force [N]
    "k_e": 1.0e4,  # elastic wall stiffness [N/m] (1 mm per 10 N: a stiff rubber pad)
    "d_e": 20.0,  # elastic wall damping [N s/m]
    "theta_true": (1.0, 1.0, 1.0, 1.0),  # link lengths [m] and masses [kg] of the plant
    "theta_nominal": (1.0, 1.0, 1.5, 1.25),  # the controller's model for the adaptive laws (seed Part I)
    "theta_bar": 50.0,  # bound on |Theta| of the adaptive laws
    "tau_limit": 40.0,  # joint torque limits [N m] (a small geared motor; the press and the stroke need up to 14)
    "computed_torque": {"k_p": 100.0, "k_v": 25.0, "k_f": 10.0},
    "robust_adaptive": {"k": 40.0, "k_a": 8.0, "k_f": 1.5, "Gamma": 0.1, "sigma0": 1.0},
    "impedance": {"k": 40.0, "k_a": 5.0, "k_b": 0.01, "k_f": 5.0, "Gamma": 0.1, "sigma0": 1.0},
}


def _wall_assembly(
    theta: tuple[float, ...], stiffness: float | None = None, damping: float = 0.0, a: float | None = None
) -> Assembly:
    wall = wall_x(WALL["a"] if a is None else a, stiffness=stiffness, damping=damping)
    return Assembly([Arm(planar_two_link(*theta), "arm")], surfaces=[Contact(wall, frame="arm/tool")])


def view_assembly(theta: list[float], a: float, stiffness: float | None = None) -> Assembly:
    """The true assembly of a run: the two-link ``theta = [l1, l2, m1, m2]`` on the wall ``x = a`` (to view its log)."""
    return _wall_assembly(tuple(theta), stiffness, a=a)


def _view_params(law: str) -> dict[str, Any]:
    """What :func:`view_assembly` needs to rebuild the true assembly of ``law``."""
    stiffness = WALL["k_e"] if law == "impedance" else None
    return {"theta": list(WALL["theta_true"]), "a": WALL["a"], "stiffness": stiffness}


def _build(law: str, solver: str) -> tuple[Any, Any, Any, np.ndarray]:
    """``(controller, true assembly, law object, q0)`` of one law."""
    from qphybrid import HybridController
    from qphybrid.laws import AdaptiveHybridImpedance, Cosine, HybridComputedTorque, RobustAdaptiveHybrid
    from sim.scenes import wall_q

    a, lam = WALL["a"], WALL["lambda_d"]
    traj = Cosine([WALL["amplitude"]], WALL["omega"], offset=WALL["y0"])
    q0 = wall_q(a, WALL["y_start"])
    ctl: Any
    if law == "computed_torque":
        true = _wall_assembly(WALL["theta_true"])
        ctl = HybridComputedTorque(true, traj, lambda_d=lam, **WALL["computed_torque"])
        nominal = true
    elif law == "robust_adaptive":
        true = _wall_assembly(WALL["theta_true"])
        nominal = _wall_assembly(WALL["theta_nominal"])
        ctl = RobustAdaptiveHybrid(nominal, traj, lambda_d=lam, theta_bar=WALL["theta_bar"], **WALL["robust_adaptive"])
    else:
        k_e, d_e = WALL["k_e"], WALL["d_e"]
        true = _wall_assembly(WALL["theta_true"], stiffness=k_e, damping=d_e)
        nominal = _wall_assembly(WALL["theta_nominal"], stiffness=k_e)
        ctl = AdaptiveHybridImpedance(nominal, traj, f_d=lam, theta_bar=WALL["theta_bar"], **WALL["impedance"])
        q0 = wall_q(a + lam / k_e, WALL["y_start"])  # start pressed with the desired force
    return HybridController(nominal, ctl, solver=solver, torque_limits=WALL["tau_limit"]), true, ctl, q0


def step_limits(law: str) -> dict[str, StepLimit]:
    """The largest step each law run for ``law`` (one of :data:`WALL_LAWS` or ``"all"``) accepts.

    - ``computed_torque``: the tangent error mode ``s^2 + k_v s + k_p`` (eq 32), its fastest root;
    - ``robust_adaptive``, ``impedance``: the sliding variable ``x_ws`` decays at
      ``k / lambda_min(E_t^T M_w E_t)`` (eqs 38-41, 55-57; ``M_w`` of the true arm at the start);
    - ``impedance`` also on the plant's side: ``dt`` within ``Plant.safety`` (one half) of RK4's limit on
      the elastic wall's mode, where the plant would warn (:meth:`sim.plant.Plant.check_step_size`).

    Each closed-loop rate gives ``dt <= 1.5 / rate`` (:func:`sim.options.zoh_limit`).
    """
    from formulations.constraint_space import SingleArmConstraintSpace
    from sim.plant import Plant
    from sim.scenes import wall_q

    laws = WALL_LAWS if law == "all" else (validate_name("law", law, ("all", *WALL_LAWS)),)
    q0 = wall_q(WALL["a"], WALL["y_start"])
    out: dict[str, StepLimit] = {}
    for name in laws:
        gains = WALL[name]
        if name == "computed_torque":
            out[name] = tracking_limit(name, gains["k_p"], gains["k_v"])
            continue
        true = _wall_assembly(WALL["theta_true"])
        t = SingleArmConstraintSpace(true).terms(true.create_data(), q0, np.zeros(true.nv))
        limit = sliding_limit(name, gains["k"], t.E_t.T @ t.M_w @ t.E_t, "M_w, tangent")
        if name == "impedance":
            elastic = _wall_assembly(WALL["theta_true"], stiffness=WALL["k_e"], damping=WALL["d_e"])
            q_e = wall_q(WALL["a"] + WALL["lambda_d"] / WALL["k_e"], WALL["y_start"])
            plant = Plant(elastic, 1e-3, check_stability=False, q0=q_e)
            mode = plant.check_step_size(warn=False)
            if mode is not None and plant.safety * mode.dt_max < limit.dt_max:
                limit = StepLimit(
                    plant.safety * mode.dt_max,
                    f"law {name!r}: the plant's RK4 on the elastic wall ({mode.omega:.4g} rad/s) is stable for dt < "
                    f"{mode.dt_max:.3g} s and the plant asks for half that, {plant.safety * mode.dt_max:.3g} s",
                )
        out[name] = limit
    return out


def _summary(name: str, H: dict[str, Array], tau_max: Array, wall_time: float) -> dict[str, str]:
    e = H["error"][:, 0]
    force = H["signals.force"]
    ef = force - H["signals.force_d"]
    late = H["t"] >= H["t"][-1] / 2
    util = np.abs(H["tau"]) / tau_max
    return {
        "law": name,
        "e_t final [mm]": f"{1e3 * abs(e[-1]):.3g}",
        "e_t RMS 2nd half [mm]": f"{1e3 * rms(e[late]):.3g}",
        "force err final [N]": f"{abs(ef[-1]):.3g}",
        "force err RMS 2nd half [N]": f"{rms(ef[late]):.3g}",
        "max util": f"{util.max():.2f}",
        "limit steps": f"{int(H['limit_bound'].any(axis=1).sum())}",
        "solve/step [us]": f"{1e6 * np.mean(H['step_time']):.0f}",
        "wall [s]": f"{wall_time:.1f}",
        "real-time factor": f"{real_time_factor(H, wall_time):.2f}",
    }


def _figures(out: Path, runs: dict[str, dict[str, Array]], tau_max: Array) -> list[Path]:
    plt = figure_setup()
    colors = {"computed_torque": "C0", "robust_adaptive": "C1", "impedance": "C2"}
    labels = {
        "computed_torque": "computed torque (eqs 29-32)",
        "robust_adaptive": "robust adaptive (eqs 37-43)",
        "impedance": "adaptive impedance (eqs 53-59)",
    }
    fig, ax = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    first = next(iter(runs.values()))
    t = first["t"]
    y_d = WALL["y0"] + WALL["amplitude"] * np.cos(WALL["omega"] * t)
    ax[0, 0].plot(t, y_d, "k--", lw=1.2, label="desired $y_d$")
    for name, H in runs.items():
        c, lab = colors[name], labels[name]
        ax[0, 0].plot(H["t"], H["signals.x_t"][:, 0], color=c, label=lab)
        ax[0, 1].semilogy(H["t"], np.maximum(np.abs(H["error"][:, 0]), 1e-9) * 1e3, color=c, label=lab)
        ax[1, 0].plot(H["t"], H["signals.force"], color=c, label=lab)
        ax[1, 1].plot(H["t"], H["tau"][:, 0], color=c, label=name.replace("_", " "))
        ax[1, 1].plot(H["t"], H["tau"][:, 1], color=c, ls=":")
    ax[1, 0].axhline(WALL["lambda_d"], color="k", ls="--", lw=1.2, label=r"desired $\lambda_d$")
    for s in (1, -1):
        ax[1, 1].axhline(s * tau_max[0], color="r", lw=1, alpha=0.6, label="torque limit" if s == 1 else None)
    ax[0, 0].set(title="Tangent tracking along the wall", ylabel="tip height y [m]")
    ax[0, 1].set(title="Tangent tracking error", ylabel="$|e_t|$ [mm] (log)")
    ax[1, 0].set(title="Normal force on the wall", ylabel="force [N]", xlabel="time [s]")
    ax[1, 1].set(title="Joint torques (solid: joint 1, dotted: joint 2)", ylabel="torque [N m]", xlabel="time [s]")
    ax[1, 0].set_ylim(WALL["lambda_d"] - 6, WALL["lambda_d"] + 6)
    for a_ in ax.flat[:3]:
        a_.legend(loc="best")
    ax[1, 1].set_ylim(-1.25 * tau_max[0], 1.15 * tau_max[0])
    ax[1, 1].legend(loc="lower center", bbox_to_anchor=(0.5, 0.12), ncol=2)
    fig.suptitle(f"Two-link tip on the wall x = {WALL['a']} m (seed Part II, Fig. 6)")
    fig.tight_layout()
    path = out / "wall.png"
    fig.savefig(path)
    plt.close(fig)
    return [path]


def run_wall(
    out_dir: str | os.PathLike[str],
    *,
    law: str = "all",
    solver: str = "daqp",
    dt: float = 1e-3,
    duration: float = 3.0,
    progress: bool = True,
    html: bool = False,
) -> dict[str, Any]:
    """Run the wall scenario for ``law`` (``"all"`` or one of :data:`WALL_LAWS`); write logs and figures.

    Writes ``wall_<law>.npz`` (the controller history, keys with ``.`` as ``__``) and ``wall.png``
    under ``out_dir``; prints the numbers and a results table.  With ``html`` each run also records
    its view (keys ``view__*`` in the npz) and writes its 3D animation ``wall_<law>.html``.
    Returns ``{"rows": table rows, "histories": {law: arrays}, "files": [paths], "wall_time": s}``.
    """
    from qphybrid.solvers import available_solvers
    from sim.plant import Plant

    laws = WALL_LAWS if law == "all" else (validate_name("law", law, ("all", *WALL_LAWS)),)
    validate_name("solver", solver, available_solvers())
    dt = check_step(dt, step_limits(law).values(), option="dt")
    steps = check_duration(duration, dt, option="duration")
    out = check_out_dir(out_dir)
    print(
        f"wall scenario: rigid bilateral wall (seed eq 9b) x = {WALL['a']} m, "
        f"y_d(t) = {WALL['y0']} + {WALL['amplitude']} cos({WALL['omega']} t) m, "
        f"start y = {WALL['y_start']} m, lambda_d = {WALL['lambda_d']} N, elastic wall k_e = {WALL['k_e']:g} N/m "
        f"(d_e = {WALL['d_e']} N s/m, impedance law), |tau| <= {WALL['tau_limit']} N m; "
        f"true Theta = {WALL['theta_true']}, nominal {WALL['theta_nominal']} (adaptive laws); "
        f"dt = {dt} s, {duration} s, solver {solver}"
    )
    for name in laws:
        print(f"  gains {name}: {WALL[name]}")
    runs: dict[str, dict[str, Array]] = {}
    rows, files, total = [], [], 0.0
    tau_max = np.ones(2)
    for name in laws:
        ctrl, true, _, q0 = _build(name, solver)
        tau_max = np.asarray(ctrl.qp.tau_hi, dtype=float)
        plant = Plant(true, dt)
        plant.reset(q0)
        title = f"wall {name} (two-link tip on x = {WALL['a']} m, {duration:g} s)"
        view = view_recorder(true, dt, steps, html, "wall", _view_params(name), title)
        wt = closed_loop(plant, ctrl, steps, progress=progress, desc=f"wall {name}", observe=view)
        total += wt
        H = ctrl.history.arrays()
        runs[name] = H
        rows.append(_summary(name, H, tau_max, wt))
        files += save_run(out / f"wall_{name}", H, true, view, H)
    print_table(f"results (torque limits +-{tau_max.round(1).tolist()} N m):", rows)
    files += _figures(out, runs, tau_max)
    for f in files:
        print(f"wrote {f}")
    return {"rows": rows, "histories": runs, "files": files, "wall_time": total}
