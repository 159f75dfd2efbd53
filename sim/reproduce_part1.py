"""``qphybrid reproduce part1``: the seed's Part I section 5 (Figs 3-40), run by run, with every stated number.

Setup (seed lines 759-832, interpretations as documented in :mod:`qphybrid.laws`):

- the TRUE two-link arm ``Theta = [l1, l2, m1, m2] = [1, 1, 1, 1]`` on
  :class:`sim.plant.Plant` (RK4, torque held over each step, ``T_u`` acting as
  in eq 1), the laws built on the nominal ``Theta_0 = [1, 1, 1.5, 1.25]``;
- ``q(0) = qd(0) = 0``, ``q_d = 0.1 cos(10 t)`` on both joints;
- ``T_u = q + qd + q qd + cos(w_f t)`` for laws 1-2 and PD-under-laws-1-2,
  ``T_u = q + qd + q qd + q^2 + qd^2 + cos(w_f t)`` for laws 3-4 and
  PD-under-laws-3-4 (the seed does not say which ``T_u`` its PD faced; both
  are run, as in ``tests/test_laws_part1.py``), ``w_f in {1, 100}`` rad/s;
- ``k_u = 200, k_c = 150, mu = 2``, ``a = b = [5, 5, 5]``,
  ``Gamma_r = Gamma_u = diag(15, 5, 5)``, ``omega_r = omega_u = 0.1``,
  ``a(0) = b(0) = 0``, PD ``k_p = 400, k_v = 200`` with the stabilizing sign;
- ``xi`` per figure caption (constant, ``beta = 0``): law 2 0.1 at ``w_f = 100``
  and 0.5 at ``w_f = 1``; law 3 is run with BOTH 0.7 and 0.1 at each ``w_f``
  (the captions pair 0.7 with 100 and 0.1 with 1; the text, line 826,
  compares the two values "other control gains being unchanged"); law 4 0.1.

The laws are called directly (one call per step, zero-order hold) rather than
through :class:`qphybrid.controller.HybridController`: with no torque limits
the two are equal to 1e-10, and the direct call keeps the whole reproduction
to seconds.

Step size.  The seed's RK4 step is 0.005 s.  :func:`reproduce_part1` runs
every run at that step first: the fast error mode has the rate
``k_u / lambda_min(M)`` (about 1150 1/s on this arm), so ``h * lambda`` is
about 5.8, beyond both the zero-order-hold limit 2 and RK4's real-axis limit
2.785; every run diverges and the time and cause are recorded.  The
reproduction proper runs at ``dt`` (default 1 ms, ``h * lambda`` about 1.2).

Metrics (over the window ``t in [1, duration]`` s, or ``[duration / 3, duration]``
for a short run with ``duration <= 1.5``, see :func:`window_start`):

- ``rms_error``: per joint, ``sqrt(mean(e_i^2))`` [rad];
- ``max_abs_error``: per joint, ``max |e_i|`` [rad] over the window;
- ``max_abs_torque``: per joint, ``max |tau_i|`` [N m] over the whole run (and
  ``max_abs_torque_window`` over the window);
- ``chattering``: the total variation of the torque per second over the
  window, ``sum_k |tau_{k+1} - tau_k|_1 / (t_end - t_start)`` [N m/s].  A
  smooth torque tracking ``q_d`` has about 650 N m/s; chattering (the torque
  flipping from sample to sample) multiplies it;
- ``final_bounds`` (law 4): ``a_hat`` and ``b_hat`` at the end of the run.

Besides the seed's runs, a few checks decide conclusions the seed's runs
cannot: law 3 at half the step (chattering is a sampling effect, (iv)), law 3
with ``xi = 0``, a decaying ``xi(t)`` and a constant ``xi`` ((v)), and law 4
with larger leakages ((viii)).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from formulations.arms import planar_two_link
from formulations.assembly import Arm, Assembly
from formulations.errors import NonFiniteError
from qphybrid.laws import (
    SEED_PART1,
    AdaptiveBoundLaw,
    ContinuousVSLaw,
    Cosine,
    JointSpaceController,
    PDLaw,
    PolynomialLaw,
    SaturationLaw,
)
from sim.disturbances import seed_polynomial, seed_quadratic
from sim.errors import SimulationDivergedError
from sim.options import StepLimit, check_duration, check_step, zoh_limit
from sim.plant import Plant
from sim.runlog import ScenarioError, check_out_dir

__all__ = [
    "Reproduction",
    "RunResult",
    "RunSpec",
    "build_law",
    "fast_mode_rate",
    "main",
    "register",
    "reproduce_part1",
    "seed_runs",
    "simulate",
    "step_limit",
    "window_start",
]

Array = NDArray[np.float64]
#: :data:`qphybrid.laws.SEED_PART1`, typed for mypy.
SEED: Mapping[str, Any] = SEED_PART1
SEED_DT = float(SEED["rk4_step"])
#: |v| above this [rad/s] counts as a blow-up even before the plant reports NaN.
BLOW_UP_SPEED = 1e4
THETA = tuple(float(x) for x in SEED["theta"])
THETA0 = tuple(float(x) for x in SEED["theta0"])


# --------------------------------------------------------------------------------------------------
# Runs
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunSpec:
    """One closed-loop run: ``law`` in ("pd", "1", "2", "3", "4"), ``omega_f`` [rad/s], ``xi``.

    ``tu`` is ``"12"`` (``T_u`` of laws 1-2) or ``"34"`` (laws 3-4); ``beta`` the
    decay rate of ``xi(t) = xi exp(-beta t)`` (laws 3-4); ``omega_leak`` law 4's
    leakage; ``figures`` the seed figure numbers this run reproduces.
    """

    law: str
    omega_f: float
    xi: float | None
    tu: str
    beta: float = 0.0
    omega_leak: float = float(SEED["omega_leak"])
    figures: tuple[int, ...] = ()

    @property
    def key(self) -> str:
        """A file-name-safe identifier, e.g. ``law3_wf100_xi0.7`` or ``pd_tu34_wf1``."""
        name = f"pd_tu{self.tu}" if self.law == "pd" else f"law{self.law}"
        key = f"{name}_wf{self.omega_f:g}"
        if self.xi is not None and self.law in ("2", "3", "4"):
            key += f"_xi{self.xi:g}"
        if self.beta:
            key += f"_beta{self.beta:g}"
        if self.law == "4" and self.omega_leak != float(SEED["omega_leak"]):
            key += f"_leak{self.omega_leak:g}"
        return key

    @property
    def label(self) -> str:
        """A human title, e.g. ``control law 3 (w_f = 100 rad/s, xi = 0.7)``."""
        if self.law == "pd":
            return f"PD (k_p = 400, k_v = 200), T_u of laws {self.tu[0]}-{self.tu[1]}, ω_f = {self.omega_f:g} rad/s"
        s = f"control law {self.law} (ω_f = {self.omega_f:g} rad/s"
        if self.xi is not None:
            s += f", ξ = {self.xi:g}"
        if self.beta:
            s += f", β = {self.beta:g}"
        return s + ")"


def seed_runs() -> list[RunSpec]:
    """Every run of the seed's section 5 (with PD under both T_u and law 3 at both xi), in figure order."""
    xi2, xi3, xi4 = SEED["xi_law2"], SEED["xi_law3"], SEED["xi_law4"]
    runs: list[RunSpec] = []
    figs: tuple[int, ...]
    for wf, figs in ((100.0, (3, 5, 7, 9)), (1.0, (4, 6, 8, 10))):
        runs.append(RunSpec("1", wf, None, "12", figures=figs))
    for wf, figs in ((100.0, (11, 13, 15, 17)), (1.0, (12, 14, 16, 18))):
        runs.append(RunSpec("2", wf, float(xi2[wf]), "12", figures=figs))
    for wf, figs in ((100.0, (19, 21, 23, 25)), (1.0, (20, 22, 24, 26))):
        seed_xi = float(xi3[wf])
        other = 0.1 if seed_xi == 0.7 else 0.7
        runs.append(RunSpec("3", wf, seed_xi, "34", figures=figs))
        runs.append(RunSpec("3", wf, other, "34"))
    for wf, figs in ((100.0, (27, 29, 31, 33, 35)), (1.0, (28, 30, 32, 34, 36))):
        runs.append(RunSpec("4", wf, float(xi4[wf]), "34", figures=figs))
    for tu in ("12", "34"):
        for wf, figs in ((100.0, (37, 39)), (1.0, (38, 40))):
            runs.append(RunSpec("pd", wf, None, tu, figures=figs))
    return runs


def check_runs(dt: float) -> list[tuple[str, RunSpec, float]]:
    """The extra runs that decide conclusions (iv), (v), (viii): ``(purpose, spec, step)``."""
    return [
        ("iv: law 3, xi = 0.1 at half the step", RunSpec("3", 1.0, 0.1, "34"), dt / 2),
        ("v: law 3, xi = 0 (discontinuous VS)", RunSpec("3", 1.0, 0.0, "34"), dt),
        ("v: law 3, xi(t) = 0.7 exp(-2 t)", RunSpec("3", 1.0, 0.7, "34", beta=2.0), dt),
        ("v: law 3, xi = 0.7 constant", RunSpec("3", 1.0, 0.7, "34"), dt),
        ("viii: law 4, leakage 1", RunSpec("4", 1.0, 0.1, "34", omega_leak=1.0), dt),
        ("viii: law 4, leakage 10", RunSpec("4", 1.0, 0.1, "34", omega_leak=10.0), dt),
    ]


def build_law(spec: RunSpec) -> JointSpaceController:
    """The law of ``spec`` on the nominal model ``Theta_0`` with the seed's gains."""
    nominal = planar_two_link(*THETA0)
    traj = Cosine([float(SEED["amplitude"])] * 2, float(SEED["omega"]))
    k_u, k_c, mu = float(SEED["k_u"]), float(SEED["k_c"]), float(SEED["mu"])
    if spec.law == "pd":
        return PDLaw(nominal, traj, k_p=float(SEED["k_p"]), k_v=float(SEED["k_v"]))
    if spec.law == "1":
        return PolynomialLaw(nominal, traj, k_u=k_u, k_c=k_c, mu=mu)
    assert spec.xi is not None
    if spec.law == "2":
        return SaturationLaw(nominal, traj, k_u=k_u, k_c=k_c, mu=mu, xi=spec.xi)
    if spec.law == "3":
        a, b = SEED["a"], SEED["b"]
        return ContinuousVSLaw(nominal, traj, k_u=k_u, mu=mu, a=a, b=b, alpha=spec.xi, beta=spec.beta)
    if spec.law == "4":
        gamma = SEED["Gamma"]
        return AdaptiveBoundLaw(
            nominal,
            traj,
            k_u=k_u,
            mu=mu,
            Gamma_r=gamma,
            Gamma_u=gamma,
            omega_r=spec.omega_leak,
            omega_u=spec.omega_leak,
            alpha=spec.xi,
            beta=spec.beta,
            a0=SEED["a0"],
            b0=SEED["b0"],
        )
    raise ValueError(f"unknown law {spec.law!r}; valid: pd, 1, 2, 3, 4")


@dataclass
class RunResult:
    """The record of one run: times and signals per step (rows), or where it diverged."""

    spec: RunSpec
    dt: float
    t: Array
    e: Array
    ed: Array
    e_s: Array
    tau: Array
    T_rob: Array
    a_hat: Array | None = None
    b_hat: Array | None = None
    diverged_at: float | None = None
    diverged_because: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def simulate(spec: RunSpec, dt: float, duration: float) -> RunResult:
    """Run ``spec`` on the true arm for ``duration`` s at step ``dt``; stops at a divergence.

    The law is sampled once per step at the plant's state and its torque held
    over the step (RK4 inside).  A :class:`SimulationDivergedError`, a
    non-finite law output, or ``|qd| > 1e4 rad/s`` ends the run; then
    ``diverged_at`` is the time of the last step started.
    """
    disturbance = seed_polynomial(spec.omega_f) if spec.tu == "12" else seed_quadratic(spec.omega_f)
    arm = planar_two_link(*THETA)
    plant = Plant(
        Assembly([Arm(arm, "arm", tool_frame="tool")]),
        dt,
        disturbance=disturbance,
        check_stability=False,
        q0=np.asarray(SEED["q0"], dtype=float),
        v0=np.asarray(SEED["qd0"], dtype=float),
    )
    law = build_law(spec)
    n = round(duration / dt)
    ts: list[float] = []
    rows: dict[str, list[Array]] = {"e": [], "ed": [], "e_s": [], "tau": [], "T_rob": [], "a": [], "b": []}
    diverged_at: float | None = None
    because: str | None = None
    for k in range(n + 1):
        s = plant.state
        try:
            rec = law.step(s.t, s.q, s.v)
        except NonFiniteError as exc:
            diverged_at, because = s.t, f"law input not finite: {exc}"
            break
        ts.append(s.t)
        rows["e"].append(rec.e)
        rows["ed"].append(rec.ed)
        rows["e_s"].append(rec.e_s)
        rows["tau"].append(rec.tau)
        rows["T_rob"].append(rec.T_rob)
        if rec.a_hat is not None and rec.b_hat is not None:
            rows["a"].append(rec.a_hat)
            rows["b"].append(rec.b_hat)
        if k == n:
            break
        try:
            plant.step(rec.tau)
        except SimulationDivergedError as exc:
            diverged_at, because = exc.time, f"SimulationDivergedError ({exc.quantity} not finite)"
            break
        speed = float(np.max(np.abs(plant.state.v)))
        if not speed <= BLOW_UP_SPEED:
            diverged_at, because = s.t, f"blow-up: |qd| = {speed:.3g} rad/s > {BLOW_UP_SPEED:g}"
            break

    def stack(name: str) -> Array:
        return np.array(rows[name], dtype=float).reshape(len(rows[name]), -1)

    return RunResult(
        spec,
        dt,
        np.array(ts),
        stack("e"),
        stack("ed"),
        stack("e_s"),
        stack("tau"),
        stack("T_rob"),
        stack("a") if rows["a"] else None,
        stack("b") if rows["b"] else None,
        diverged_at,
        because,
    )


# --------------------------------------------------------------------------------------------------
# Metrics
# --------------------------------------------------------------------------------------------------


def window_start(duration: float) -> float:
    """Start of the metrics window: 1 s (the seed's transient is over), or ``duration / 3`` if ``duration <= 1.5``."""
    return 1.0 if duration > 1.5 else duration / 3.0


def fast_mode_rate(k: float = float(SEED["k_u"])) -> dict[str, float]:
    """The rate ``k / lambda_min(M(q))`` [1/s] of the fast error mode on the TRUE arm.

    ``M`` depends on ``q2`` only; returned at ``q = 0`` (the start) and the
    maximum over ``q2`` (its worst case), with ``lambda_min``.
    """
    import pinocchio as pin

    arm = planar_two_link(*THETA)
    data = arm.createData()

    def lam(q2: float) -> float:
        M = pin.crba(arm, data, np.array([0.0, q2]))
        M = np.triu(M) + np.triu(M, 1).T
        return float(np.linalg.eigvalsh(M)[0])

    lam0 = lam(0.0)
    lam_min = min(lam(x) for x in np.linspace(-math.pi, math.pi, 721))
    return {"lambda_min_M_at_q0": lam0, "rate_at_q0": k / lam0, "lambda_min_M": lam_min, "rate_max": k / lam_min}


def step_limit() -> StepLimit:
    """The largest ``dt`` the reproduction accepts: the fast error mode ``k_u / lambda_min(M)`` (worst ``q2``,
    :func:`fast_mode_rate`) under the zero-order hold, ``dt <= 1.5 / rate`` (:func:`sim.options.zoh_limit`).

    At the seed's 0.005 s this rate gives ``rate * dt`` of about 5.8 and every run diverges.
    """
    rate = fast_mode_rate()
    return zoh_limit(
        rate["rate_max"],
        f"the Part I laws: their fast error mode k_u / lambda_min(M) = {SEED['k_u']:g} / {rate['lambda_min_M']:.4g}",
    )


#: The fewest steps of a reproduction: its metrics window ``[duration / 3, duration]`` must hold two samples.
MIN_STEPS = 2


def metrics(run: RunResult, t0: float) -> dict[str, Any]:
    """The metrics of one run over ``t >= t0`` (see the module docstring)."""
    m = run.t >= t0 - 1e-12
    e, tau, t = run.e[m], run.tau[m], run.t[m]
    span = float(t[-1] - t[0]) if len(t) > 1 else math.nan
    out: dict[str, Any] = {
        "law": run.spec.law,
        "omega_f": run.spec.omega_f,
        "xi": run.spec.xi,
        "beta": run.spec.beta,
        "T_u": f"laws {run.spec.tu[0]}-{run.spec.tu[1]}",
        "key": run.spec.key,
        "dt": run.dt,
        "window": [float(t[0]), float(t[-1])],
        "seed_figures": list(run.spec.figures),
        "rms_error": [float(x) for x in np.sqrt(np.mean(e**2, axis=0))],
        "rms_error_norm": float(np.sqrt(np.mean(np.sum(e**2, axis=1)))),
        "max_abs_error": [float(x) for x in np.max(np.abs(e), axis=0)],
        "max_abs_e_s": [float(x) for x in np.max(np.abs(run.e_s), axis=0)],
        "max_abs_torque": [float(x) for x in np.max(np.abs(run.tau), axis=0)],
        "max_abs_torque_window": [float(x) for x in np.max(np.abs(tau), axis=0)],
        "max_abs_T_rob": [float(x) for x in np.max(np.abs(run.T_rob), axis=0)],
        "chattering": float(np.sum(np.abs(np.diff(tau, axis=0))) / span),
        "settling_time_0.05": settling_time(run, 0.05),
        "final_bounds": None,
    }
    if run.spec.law == "4":
        out["omega_leak"] = run.spec.omega_leak
        assert run.a_hat is not None and run.b_hat is not None
        out["final_bounds"] = {"a_hat": run.a_hat[-1].tolist(), "b_hat": run.b_hat[-1].tolist()}
        out["max_bounds"] = {"a_hat": run.a_hat.max(axis=0).tolist(), "b_hat": run.b_hat.max(axis=0).tolist()}
    return out


def settling_time(run: RunResult, tol: float) -> float | None:
    """The first time after which ``|e|_inf`` stays below ``tol`` [rad] until the end (None if never)."""
    above = np.nonzero(np.max(np.abs(run.e), axis=1) >= tol)[0]
    if len(above) == 0:
        return 0.0
    i = int(above[-1]) + 1
    return float(run.t[i]) if i < len(run.t) else None


# --------------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------------

JOINT_STYLE = ({"color": "tab:blue", "lw": 1.2}, {"color": "tab:orange", "lw": 1.2, "ls": "--"})


def _figs(figures: Sequence[int]) -> str:
    return ", ".join(str(f) for f in figures)


def plot_run(run: RunResult, path: Path) -> None:
    """Seed Figs (e1, e2), (ed), (e_s), (torques) of one law run, as one 2x2 figure."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True, constrained_layout=True)
    panels = [
        (run.e, "position error e [rad]", "e"),
        (run.ed, "velocity error ė [rad/s]", "ė"),
        (run.e_s, "sliding variable e_s = ė + μe [rad/s]", "e_s"),
        (run.tau, "joint torque T [N m]", "T"),
    ]
    figs = run.spec.figures
    names = ["position tracking errors", "velocity tracking errors", "sliding variables", "joint torques"]
    for i, (ax, (data, ylabel, sym)) in enumerate(zip(axes.flat, panels, strict=True)):
        for j in range(data.shape[1]):
            ax.plot(run.t, data[:, j], label=f"{sym}{j + 1} (joint {j + 1})", **JOINT_STYLE[j])
        fig_no = f" (seed Fig. {figs[i]})" if len(figs) > i else ""
        ax.set_title(names[i] + fig_no)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    for ax in axes[1]:
        ax.set_xlabel("time t [s]")
    fig.suptitle(f"Seed Part I, {run.spec.label}, RK4 dt = {run.dt * 1e3:g} ms")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_pd(runs: Sequence[RunResult], path: Path) -> None:
    """Seed Figs 37-40: PD position and velocity errors, ``w_f = 100`` and 1, under both T_u."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True, constrained_layout=True)
    for col, wf in enumerate((100.0, 1.0)):
        for row, (attr, ylabel, sym) in enumerate((("e", "e [rad]", "e"), ("ed", "ė [rad/s]", "ė"))):
            ax = axes[row, col]
            for run in runs:
                if run.spec.omega_f != wf:
                    continue
                data = getattr(run, attr)
                ls = "-" if run.spec.tu == "12" else ":"
                for j in range(data.shape[1]):
                    ax.plot(
                        run.t,
                        data[:, j],
                        ls=ls,
                        color=JOINT_STYLE[j]["color"],
                        lw=1.1,
                        label=f"{sym}{j + 1}, T_u of laws {run.spec.tu[0]}-{run.spec.tu[1]}",
                    )
            fig_no = (37 if wf == 100.0 else 38) + 2 * row
            what = "position" if row == 0 else "velocity"
            ax.set_title(f"PD {what} errors, ω_f = {wf:g} rad/s (seed Fig. {fig_no})")
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
            ax.legend(loc="upper right", fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel("time t [s]")
    fig.suptitle(f"Seed Part I, PD baseline T = -400 e - 200 ė, RK4 dt = {runs[0].dt * 1e3:g} ms")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_bounds(runs: Sequence[RunResult], path: Path) -> None:
    """Seed Figs 35-36: law 4's bound estimates ``a_hat``, ``b_hat`` against time."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(runs), figsize=(11, 4.2), constrained_layout=True, squeeze=False)
    colors = ("tab:blue", "tab:orange", "tab:green")
    for ax, run in zip(axes[0], runs, strict=True):
        assert run.a_hat is not None and run.b_hat is not None
        for i in range(run.a_hat.shape[1]):
            ax.plot(run.t, run.a_hat[:, i], color=colors[i], lw=1.4, label=f"â{i}")
            ax.plot(run.t, run.b_hat[:, i], color=colors[i], lw=1.4, ls="--", label=f"b̂{i}")
        fig_no = 35 if run.spec.omega_f == 100.0 else 36
        ax.set_title(f"ω_f = {run.spec.omega_f:g} rad/s, ξ = {run.spec.xi:g} (seed Fig. {fig_no})")
        ax.set_xlabel("time t [s]")
        ax.set_ylabel("bound coefficient estimate [N m / unit of |x_e|^i]")
        ax.grid(alpha=0.3)
        ax.legend(ncol=3, fontsize=8)
    fig.suptitle(
        "Seed Part I, control law 4: uncertainty bound estimates (Γ = diag(15, 5, 5), ω = 0.1; "
        "â and b̂ coincide: same gains, same drive R|e_s|)"
    )
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_chattering(runs: Sequence[RunResult], path: Path, t0: float) -> None:
    """Law 3, xi = 0.7 against xi = 0.1 (seed line 826, Figs 21-26): torque and e_s, zoomed on the chattering.

    Top row: the whole window ``t >= t0``; bottom row: 0.15 s around the largest
    sample-to-sample torque jump of the xi = 0.1 run, on the joint that chatters most.
    """
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(11, 9.5), constrained_layout=True)
    styles = {0.7: {"color": "tab:green", "lw": 1.6, "zorder": 3}, 0.1: {"color": "tab:red", "lw": 0.7}}
    h_max = max(r.dt for r in runs)
    for col, wf in enumerate((100.0, 1.0)):
        rough = next(r for r in runs if r.spec.omega_f == wf and r.spec.xi == 0.1 and r.dt == h_max)
        jumps = np.abs(np.diff(rough.tau, axis=0)) * (rough.t[1:, None] >= t0)
        k, j = np.unravel_index(int(np.argmax(jumps)), jumps.shape)
        tc = float(rough.t[k])
        zoom = (max(t0, tc - 0.075), max(t0, tc - 0.075) + 0.15)
        for run in runs:
            if run.spec.omega_f != wf or run.spec.xi not in styles:
                continue
            lab = f"ξ = {run.spec.xi:g}, dt = {run.dt * 1e3:g} ms"
            st: dict[str, Any] = dict(styles[run.spec.xi])
            if run.dt < h_max:  # the half-step check
                st = {"color": "tab:purple", "lw": 1.0, "ls": "--", "zorder": 4}
            w = run.t >= t0
            z = (run.t >= zoom[0]) & (run.t <= zoom[1])
            axes[0, col].plot(run.t[w], run.tau[w, j], label=lab, **st)
            axes[1, col].plot(run.t[z], run.tau[z, j], label=lab, **st)
            axes[2, col].plot(run.t[z], run.e_s[z, j], label=lab, **st)
        axes[0, col].set_title(f"joint-{j + 1} torque, ω_f = {wf:g} rad/s")
        axes[1, col].set_title(f"joint-{j + 1} torque, zoom t in [{zoom[0]:.3f}, {zoom[1]:.3f}] s")
        axes[2, col].set_title(f"sliding variable e_s{j + 1}, same zoom")
        axes[0, col].set_ylabel(f"T{j + 1} [N m]")
        axes[1, col].set_ylabel(f"T{j + 1} [N m]")
        axes[2, col].set_ylabel(f"e_s{j + 1} [rad/s]")
        for ax in axes[:, col]:
            ax.set_xlabel("time t [s]")
            ax.grid(alpha=0.3)
            ax.legend(loc="upper right", fontsize=8)
    fig.suptitle("Seed Part I, control law 3: chattering with ξ = 0.1, none with ξ = 0.7 (seed line 826, Figs 21-26)")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_summary(entries: Sequence[dict[str, Any]], path: Path) -> None:
    """RMS |e| per run (bar chart, log scale), PD included: conclusions (ix) and (vii) at a glance."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(11, 4.5), constrained_layout=True)
    keys = [e["key"] for e in entries]
    x = np.arange(len(entries))
    for j, (off, c) in enumerate(((-0.2, "tab:blue"), (0.2, "tab:orange"))):
        ax.bar(x + off, [e["rms_error"][j] for e in entries], width=0.4, color=c, label=f"joint {j + 1}")
    ax.set_yscale("log")
    ax.set_xticks(x, keys, rotation=35, ha="right", fontsize=8)
    ax.set_ylabel("RMS position error over the window [rad]")
    w0, w1 = entries[0]["window"]
    ax.set_title(f"Seed Part I, RMS tracking error per run (t in [{w0:g}, {w1:g}] s; PD far right)")
    ax.grid(alpha=0.3, axis="y")
    ax.legend()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------------------------------
# The reproduction
# --------------------------------------------------------------------------------------------------


@dataclass
class Reproduction:
    """What :func:`reproduce_part1` produced: the runs, metrics, the seed-step attempt, files written."""

    out_dir: Path
    dt: float
    duration: float
    runs: list[RunResult]
    entries: list[dict[str, Any]]
    checks: list[dict[str, Any]]
    seed_step: dict[str, Any]
    figures: dict[str, str]
    conclusions: list[dict[str, str]]
    files: list[Path]


def _progress(items: list[Any], enabled: bool, desc: str) -> Any:
    if not enabled:
        return items
    from tqdm import tqdm

    return tqdm(items, desc=desc, unit="run", leave=False)


def seed_step_attempt(duration: float, progress: bool) -> dict[str, Any]:
    """Every seed run at the seed's RK4 step 0.005 s: where it diverges, and ``h * lambda``."""
    rate = fast_mode_rate()
    runs = []
    for spec in _progress(seed_runs(), progress, "dt = 0.005 s (as stated)"):
        r = simulate(spec, SEED_DT, duration)
        runs.append(
            {
                "key": spec.key,
                "diverged": r.diverged_at is not None,
                "t_diverged": r.diverged_at,
                "cause": r.diverged_because,
            }
        )
    all_div = all(r["diverged"] for r in runs)
    t_div = [r["t_diverged"] for r in runs if r["t_diverged"] is not None]
    return {
        "dt": SEED_DT,
        "all_diverged": all_div,
        "n_diverged": sum(r["diverged"] for r in runs),
        "n_runs": len(runs),
        "t_diverged_range": [min(t_div), max(t_div)] if t_div else None,
        "k_u": float(SEED["k_u"]),
        **rate,
        "h_lambda_at_q0": SEED_DT * rate["rate_at_q0"],
        "h_lambda_max": SEED_DT * rate["rate_max"],
        "zoh_limit": 2.0,
        "rk4_real_axis_limit": 2.785,
        "runs": runs,
    }


def _run_arrays(runs: list[RunResult]) -> dict[str, Array]:
    """The time series of every run, keyed ``<run key>__<signal>`` (t, e, ed, e_s, tau, T_rob, a_hat, b_hat)."""
    out: dict[str, Array] = {}
    for r in runs:
        for name in ("t", "e", "ed", "e_s", "tau", "T_rob", "a_hat", "b_hat"):
            value = getattr(r, name)
            if value is not None:
                out[f"{r.spec.key}__{name}"] = np.asarray(value)
    return out


def reproduce_part1(
    out_dir: str | os.PathLike[str], *, dt: float = 1e-3, duration: float = 5.0, progress: bool = True
) -> Reproduction:
    """Run the seed's Part I section 5 (first at dt = 0.005 s as stated, then at ``dt``) and write the outputs.

    Writes into ``out_dir`` (created): one PNG per law run (Figs 3-34),
    ``pd.png`` (37-40), ``law4_bounds.png`` (35-36), ``law3_chattering.png``,
    ``rms_errors.png``, ``part1_metrics.json`` and ``part1_summary.md``.
    Raises :class:`~sim.runlog.ScenarioError` (before any work) if ``dt`` is not in ``(0, step_limit()]``,
    ``duration`` is not finite or shorter than :data:`MIN_STEPS` steps, or ``out_dir`` cannot be written.
    """
    import matplotlib

    matplotlib.use("Agg")
    dt = check_step(dt, [step_limit()], option="dt")
    check_duration(duration, dt, min_steps=MIN_STEPS, option="duration")
    duration = float(duration)
    out = check_out_dir(out_dir)
    t0 = window_start(duration)

    seed_step = seed_step_attempt(duration, progress)
    seed_step["h_lambda_reproduction"] = dt * seed_step["rate_max"]
    seed_step["reproduction_dt"] = dt

    runs: list[RunResult] = []
    for spec in _progress(seed_runs(), progress, f"dt = {dt:g} s"):
        runs.append(simulate(spec, dt, duration))
    checks_runs: list[tuple[str, RunResult]] = []
    for purpose, spec, h in _progress(check_runs(dt), progress, "checks"):
        checks_runs.append((purpose, simulate(spec, h, duration)))
    for r in runs + [c[1] for c in checks_runs]:
        if r.diverged_at is not None:
            raise SimulationDivergedError(
                f"{r.spec.key} diverged at t = {r.diverged_at:.4g} s with dt = {r.dt:g} s ({r.diverged_because}); "
                "choose a smaller --dt",
                time=r.diverged_at,
                quantity="state",
            )
    entries = [metrics(r, t0) for r in runs]
    checks = [{"purpose": p, **metrics(r, t0)} for p, r in checks_runs]

    figures: dict[str, str] = {}
    files: list[Path] = []
    for r in runs:
        if r.spec.law == "pd":
            continue
        name = f"{r.spec.key}.png"
        plot_run(r, out / name)
        files.append(out / name)
        for f in r.spec.figures:
            if f <= 34:
                figures[str(f)] = name
    pd_runs = [r for r in runs if r.spec.law == "pd"]
    plot_pd(pd_runs, out / "pd.png")
    files.append(out / "pd.png")
    figures.update({str(f): "pd.png" for f in (37, 38, 39, 40)})
    plot_bounds([r for r in runs if r.spec.law == "4"], out / "law4_bounds.png")
    files.append(out / "law4_bounds.png")
    figures.update({"35": "law4_bounds.png", "36": "law4_bounds.png"})
    law3 = [r for r in runs if r.spec.law == "3"] + [checks_runs[0][1]]
    plot_chattering(law3, out / "law3_chattering.png", t0)
    files.append(out / "law3_chattering.png")
    plot_summary(entries, out / "rms_errors.png")
    files.append(out / "rms_errors.png")
    np.savez_compressed(out / "part1_runs.npz", **_run_arrays(runs))  # type: ignore[arg-type]
    files.append(out / "part1_runs.npz")

    conclusions = judge(entries, checks, seed_step)
    doc = {
        "description": "qphybrid reproduction of the seed's Part I section 5 (Figs 3-40); see sim/reproduce_part1.py",
        "dt": dt,
        "duration": duration,
        "window": [t0, duration],
        "integrator": "RK4 on sim.plant.Plant, torque held over each step (one law call per step)",
        "chattering_definition": "sum_k |tau_{k+1} - tau_k|_1 / (t_last - t_first) over the window [N m/s]",
        "seed_step_attempt": seed_step,
        "runs": entries,
        "checks": checks,
        "figures": figures,
        "conclusions": conclusions,
    }
    (out / "part1_metrics.json").write_text(json.dumps(doc, indent=2) + "\n")
    (out / "part1_summary.md").write_text(summary_markdown(doc))
    files += [out / "part1_metrics.json", out / "part1_summary.md"]
    return Reproduction(out, dt, duration, runs, entries, checks, seed_step, figures, conclusions, files)


# --------------------------------------------------------------------------------------------------
# The seed's conclusions, judged
# --------------------------------------------------------------------------------------------------


def _find(entries: Sequence[dict[str, Any]], law: str, wf: float, **kw: Any) -> dict[str, Any]:
    for e in entries:
        if e["law"] == law and e["omega_f"] == wf and all(e.get(k) == v for k, v in kw.items()):
            return e
    raise KeyError((law, wf, kw))


def judge(
    entries: Sequence[dict[str, Any]], checks: Sequence[dict[str, Any]], seed_step: dict[str, Any]
) -> list[dict[str, str]]:
    """Conclusions (i)-(ix) of seed section 5: a verdict and the deciding numbers for each."""
    out: list[dict[str, str]] = []

    def add(claim: str, text: str, verdict: str, evidence: str) -> None:
        out.append({"claim": claim, "text": text, "verdict": verdict, "evidence": evidence})

    laws = [e for e in entries if e["law"] != "pd"]
    max_e = max(max(e["max_abs_e_s"]) for e in entries)
    max_tau = max(max(e["max_abs_torque"]) for e in entries)
    win_err = max(max(e["max_abs_error"]) for e in laws)
    bounded = all(math.isfinite(max_e) for e in entries)
    l4 = [e for e in entries if e["law"] == "4"]
    l4_ok = all(
        max(e["final_bounds"]["a_hat"] + e["final_bounds"]["b_hat"])
        <= 1.0001 * max(e["max_bounds"]["a_hat"] + e["max_bounds"]["b_hat"])
        for e in l4
    )
    add(
        "(i)",
        "All signals of the closed loop are ultimately bounded.",
        "holds" if bounded and l4_ok else "does not hold",
        f"all {len(entries)} runs at the reproduction step stay finite; max |e_s| = {max_e:.3g} rad/s, "
        f"max |T| = {max_tau:.3g} N m, max |e| over the window (laws 1-4) = {win_err:.3g} rad; law 4's final "
        "estimates "
        + "; ".join(
            f"w_f={e['omega_f']:g}: a_hat={_r(e['final_bounds']['a_hat'])}, b_hat={_r(e['final_bounds']['b_hat'])}"
            for e in l4
        )
        + f". (At the seed's dt = {seed_step['dt']} s every run diverges: "
        "a property of the step, not of the laws.)",
    )
    add(
        "(ii)",
        "The designer has many alternatives in choosing design variables.",
        "not testable",
        "a statement about the design freedom, not about a simulated response; nothing to measure.",
    )

    s3 = {wf: (_find(entries, "3", wf, xi=0.7), _find(entries, "3", wf, xi=0.1)) for wf in (100.0, 1.0)}

    def settle(e: dict[str, Any]) -> float:
        t = e["settling_time_0.05"]
        return math.inf if t is None else float(t)

    same_transient = all(abs(settle(a) - settle(b)) <= 0.05 * max(settle(a), settle(b)) for a, b in s3.values())
    diffs = {wf: s3[wf][0]["rms_error_norm"] / s3[wf][1]["rms_error_norm"] for wf in s3}
    add(
        "(iii)",
        "The choice of xi affects the transient and overall responses.",
        ("holds for the overall response; the transient barely changes" if same_transient else "holds")
        if all(d > 1.2 for d in diffs.values())
        else "partly",
        "law 3, RMS |e| xi = 0.7 vs xi = 0.1: "
        + "; ".join(
            f"w_f={wf:g}: {s3[wf][0]['rms_error_norm']:.3g} vs {s3[wf][1]['rms_error_norm']:.3g} rad "
            f"(ratio {diffs[wf]:.2f}), settling to 0.05 rad at {_s(s3[wf][0]['settling_time_0.05'])} vs "
            f"{_s(s3[wf][1]['settling_time_0.05'])}"
            for wf in s3
        )
        + ". For law 2 the seed's xi makes no visible difference: its T_rob is at most that of law 1, "
        f"k_c |e|^2 |e_s| <= {max(max(_find(entries, '1', wf)['max_abs_T_rob']) for wf in (1.0, 100.0)):.3g} N m, "
        "and laws 1 and 2 give RMS |e| "
        + ", ".join(
            f"{_find(entries, '1', wf)['rms_error_norm']:.4g} vs {_find(entries, '2', wf)['rms_error_norm']:.4g} rad "
            f"(w_f={wf:g})"
            for wf in (100.0, 1.0)
        )
        + ": laws 1-2 track through k_u e_s, their robust terms are negligible on this example.",
    )

    half = checks[0]
    tv = {wf: (s3[wf][0]["chattering"], s3[wf][1]["chattering"]) for wf in s3}
    pd34 = _find(entries, "pd", 1.0, T_u="laws 3-4")["chattering"]
    chatters = all(b > 5 * a for a, b in tv.values())
    sampling = half["chattering"] < 1.2 * tv[1.0][0]
    add(
        "(iv)",
        "Small xi (or fast-decaying xi(t)) causes chattering.",
        ("holds, but it is a sampling effect" if sampling else "holds") if chatters else "does not hold",
        "torque total variation per second (chattering measure), law 3 xi = 0.7 vs 0.1: "
        + "; ".join(f"w_f={wf:g}: {a:.4g} vs {b:.4g} N m/s (x{b / a:.1f})" for wf, (a, b) in tv.items())
        + f"; PD (same T_u, w_f=1): {pd34:.4g} N m/s. At half the step (dt = {half['dt']:g} s) xi = 0.1 gives "
        f"{half['chattering']:.4g} N m/s: eq 33 is continuous, the boundary layer acts as the gain "
        "2 phi^2/xi = 500 added to k_u, and the held torque oscillates "
        "once h (k_u + 500)/lambda_min(M) > 2.",
    )

    v0, vb, vc = checks[1], checks[2], checks[3]
    order = [("xi = 0", v0), ("xi = 0.7 exp(-2t)", vb), ("xi = 0.7", vc)]
    rms_order = v0["rms_error_norm"] <= vb["rms_error_norm"] <= vc["rms_error_norm"]
    add(
        "(v)",
        "Convergence, fastest to slowest: xi = 0, decaying xi(t), constant xi.",
        "holds for the steady-state error" if rms_order else "does not hold",
        "law 3, w_f = 1, RMS |e| over the window / settling time to 0.05 rad / chattering: "
        + "; ".join(
            f"{n}: {c['rms_error_norm']:.3g} rad / {_s(c['settling_time_0.05'])} / {c['chattering']:.4g} N m/s"
            for n, c in order
        )
        + ". The steady-state error is ordered as the seed says (decaying xi(t) reaches the xi = 0 "
        "error once xi(t) is small), at the price of chattering for small xi; "
        + (
            "the transient is ordered too"
            if settle(v0) < settle(vb) < settle(vc)
            else f"the transient is not ordered: settling times within {abs(settle(v0) - settle(vc)) * 1e3:.0f} ms, "
            "xi = 0 is not faster"
        )
        + ".",
    )

    add(
        "(vi)",
        "As xi -> 0 the response approaches asymptotic stability with a fast transient; chattering may occur.",
        ("holds" if settle(v0) < settle(vc) else "partly: smaller error and chattering, but no faster transient")
        if all(s3[wf][1]["rms_error_norm"] < s3[wf][0]["rms_error_norm"] for wf in s3) and chatters
        else "does not hold",
        "law 3 RMS |e| falls from xi = 0.7 to 0.1 to 0 ("
        + ", ".join(f"w_f={wf:g}: {s3[wf][0]['rms_error_norm']:.3g} -> {s3[wf][1]['rms_error_norm']:.3g}" for wf in s3)
        + f" rad; w_f=1, xi = 0: {v0['rms_error_norm']:.3g} rad) "
        "while the chattering measure grows (see (iv)). Settling to 0.05 rad (w_f=1): "
        f"xi = 0.7 {_s(vc['settling_time_0.05'])}, xi = 0 {_s(v0['settling_time_0.05'])}; and even xi = 0 leaves "
        f"{v0['rms_error_norm']:.3g} rad RMS, not asymptotic tracking (a = [5, 5, 5] does not bound the modelling "
        "error of this example, see tests/test_laws_part1.py).",
    )

    cmp = []
    better = 0
    total = 0
    for wf in (100.0, 1.0):
        r4 = _find(entries, "4", wf)["rms_error_norm"]
        others = {
            f"law {e['law']}" + (f" xi={e['xi']:g}" if e["law"] == "3" else ""): e["rms_error_norm"]
            for e in laws
            if e["omega_f"] == wf and e["law"] != "4"
        }
        total += len(others)
        better += sum(r4 < v for v in others.values())
        cmp.append(f"w_f={wf:g}: law 4 {r4:.3g} rad vs " + ", ".join(f"{k} {v:.3g}" for k, v in others.items()))
    verdict7 = "holds" if better == total else ("partly" if better > 0 else "does not hold")
    add(
        "(vii)",
        "The adaptive-bound controller (law 4) gives generally better tracking.",
        verdict7,
        f"RMS |e| over the window; law 4 is better in {better} of {total} comparisons: "
        + "; ".join(cmp)
        + ". (Laws 1-2 face the milder T_u of laws 1-2.)",
    )

    leak = [_find(entries, "4", 1.0), checks[4], checks[5]]
    add(
        "(viii)",
        "A large leakage (omega) is needed as the uncertainties are significant.",
        "not borne out" if leak[0]["rms_error_norm"] <= min(x["rms_error_norm"] for x in leak) else "partly",
        "law 4, w_f = 1, T_u of laws 3-4: "
        + "; ".join(
            f"omega = {x['omega_leak']:g}: RMS |e| {x['rms_error_norm']:.3g} rad, final a_hat "
            f"{_r(x['final_bounds']['a_hat'])}"
            for x in leak
        )
        + ". The seed's small leakage 0.1 already keeps the estimates bounded under the seed's largest "
        "uncertainty; larger leakage only shrinks the estimates and the robust term, raising the error.",
    )

    rows, wins, n = [], 0, 0
    for e in laws:
        pd = _find(entries, "pd", e["omega_f"], T_u=e["T_u"])
        n += 1
        wins += e["rms_error_norm"] < pd["rms_error_norm"]
        rows.append(f"{e['key']} {e['rms_error_norm']:.3g} vs PD {pd['rms_error_norm']:.3g}")
    add(
        "(ix)",
        "The presented laws track better than PD.",
        "holds" if wins == n else ("partly" if wins else "does not hold"),
        f"RMS |e| over the window, each law vs PD under the same T_u and w_f, better in {wins} of {n}: "
        + "; ".join(rows)
        + " (rad).",
    )
    return out


def _r(v: Sequence[float]) -> str:
    return "[" + ", ".join(f"{x:.3g}" for x in v) + "]"


def _s(t: float | None) -> str:
    return "never" if t is None else f"{t:.3g} s"


def summary_markdown(doc: dict[str, Any]) -> str:
    """``part1_summary.md``: the step finding, the metrics table and the conclusions claim by claim."""
    s = doc["seed_step_attempt"]
    lines = [
        "# Seed Part I section 5, reproduced",
        "",
        f"Generated by `qphybrid reproduce part1` (sim/reproduce_part1.py): duration {doc['duration']:g} s, "
        f"metrics over t in [{doc['window'][0]:g}, {doc['window'][1]:g}] s.",
        "",
        "## The seed's step (RK4, dt = 0.005 s)",
        "",
        f"Run as stated, {s['n_diverged']} of {s['n_runs']} runs diverge"
        + (
            f", between t = {s['t_diverged_range'][0]:.3g} s and {s['t_diverged_range'][1]:.3g} s."
            if s["t_diverged_range"]
            else "."
        )
        + f" Cause: the fast error mode has the rate k_u / lambda_min(M) = {s['k_u']:g} / {s['lambda_min_M']:.3f} = "
        f"{s['rate_max']:.0f} 1/s (worst q2; {s['rate_at_q0']:.0f} 1/s at q = 0), so h * lambda = "
        f"{s['h_lambda_max']:.2f} ({s['h_lambda_at_q0']:.2f} at q = 0), beyond the zero-order-hold limit 2 and RK4's "
        f"real-axis limit 2.785. The reproduction below uses dt = {s['reproduction_dt']:g} s "
        f"(h * lambda = {s['h_lambda_reproduction']:.2f}).",
        "",
        "## Runs",
        "",
        "| run | T_u | RMS e1 [rad] | RMS e2 [rad] | max abs e [rad] | max abs T [N m] | chattering [N m/s] |",
        "|---|---|---|---|---|---|---|",
    ]
    for e in doc["runs"]:
        lines.append(
            f"| {e['key']} | {e['T_u']} | {e['rms_error'][0]:.3g} | {e['rms_error'][1]:.3g} | "
            f"{max(e['max_abs_error']):.3g} | {max(e['max_abs_torque']):.4g} | {e['chattering']:.4g} |"
        )
    lines += ["", "Chattering: " + doc["chattering_definition"] + ".", "", "## Checks beyond the seed's runs", ""]
    for c in doc["checks"]:
        lines.append(
            f"- {c['purpose']} (dt = {c['dt']:g} s): RMS |e| {c['rms_error_norm']:.3g} rad, "
            f"chattering {c['chattering']:.4g} N m/s"
        )
    lines += ["", "## The seed's conclusions (i)-(ix)", ""]
    for c in doc["conclusions"]:
        lines += [f"**{c['claim']}** {c['text']} **Verdict: {c['verdict']}.**", "", c["evidence"], ""]
    lines += ["## Figures", "", "| seed figure | file |", "|---|---|"]
    for k in sorted(doc["figures"], key=int):
        lines.append(f"| {k} | {doc['figures'][k]} |")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------------


def _table(rep: Reproduction) -> str:
    head = f"{'run':<24} {'RMS e1':>9} {'RMS e2':>9} {'max|T|':>8} {'chatter':>9}"
    rows = [head, "-" * len(head)]
    for e in rep.entries:
        rows.append(
            f"{e['key']:<24} {e['rms_error'][0]:>9.2e} {e['rms_error'][1]:>9.2e} "
            f"{max(e['max_abs_torque']):>8.1f} {e['chattering']:>9.0f}"
        )
    return "\n".join(rows)


def _fail(message: str, code: int = 2) -> int:
    print(f"qphybrid reproduce part1: error: {message}", file=sys.stderr)
    return code


def _run_cli(args: argparse.Namespace) -> int:
    out = Path(args.out)
    try:
        dt = check_step(args.dt, [step_limit()])
        check_duration(args.duration, dt, min_steps=MIN_STEPS)
        check_out_dir(out, "--out")
    except ScenarioError as exc:
        return _fail(str(exc))
    try:
        rep = reproduce_part1(out, dt=dt, duration=args.duration, progress=not args.no_progress)
    except SimulationDivergedError as exc:
        return _fail(str(exc), 1)
    except OSError as exc:
        return _fail(f"cannot write to --out {str(out)!r}: {exc.strerror or exc}")
    s = rep.seed_step
    print(
        f"seed step dt = {s['dt']} s: {s['n_diverged']}/{s['n_runs']} runs diverged "
        f"(h*lambda = {s['h_lambda_max']:.2f} > 2.785); reproduced at dt = {rep.dt:g} s"
    )
    print(_table(rep))
    for c in rep.conclusions:
        print(f"{c['claim']:>6} {c['verdict']}")
    print(f"wrote {len(rep.files)} files to {out}")
    return 0


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``reproduce`` (with the sub-command ``part1``) to an argparse ``subparsers`` object.

    The ``part1`` parser sets ``func`` to a callable ``(args) -> exit code``.
    Returns the ``reproduce`` parser.
    """
    reproduce = subparsers.add_parser("reproduce", help="reproduce the seed's simulations")
    which = reproduce.add_subparsers(dest="scenario", required=True)
    p = which.add_parser("part1", help="Part I section 5: laws 1-4 and PD on the two-link arm (Figs 3-40)")
    p.add_argument("--out", default="out/part1", help="output directory (default: out/part1)")
    p.add_argument("--dt", type=float, default=1e-3, help="RK4 step and control period [s] (default 0.001)")
    p.add_argument("--duration", type=float, default=5.0, help="simulated time [s] (default 5)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_run_cli)
    return reproduce


def main(argv: Sequence[str] | None = None) -> int:
    """A stand-alone entry point: ``python -m sim.reproduce_part1 reproduce part1 [options]``."""
    parser = argparse.ArgumentParser(prog="qphybrid")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    return int(func(args))


if __name__ == "__main__":
    sys.exit(main())
