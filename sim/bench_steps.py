"""Benchmarks of the step a scenario runs (``qphybrid bench``), as ratios against floors measured in the same run.

- **Controller step**: :meth:`~qphybrid.HybridController.torques` on the scenario's own states and
  forces (recorded from its closed loop), against the floor ``pin.computeAllTerms`` plus one raw
  ``daqp.solve`` of the same step's QP written in ``[qdd, tau, lam]`` (the controller's command on
  ``elimination="none"``, soft-task residuals substituted back: :func:`sim.bench.design_form`).
  The three are timed in hot loops at each sampled state, in interleaved rounds (best round of
  each: :func:`sim.bench.best_interleaved`); the figure is the median over the states.  Scenarios:
  ``cooperative`` (two 7-DoF arms slide the box on the table, seed Part III), ``wall`` (Part II,
  every law) and ``part1`` (Part I, every law).
- **Closed loop**: the wall time per step of :func:`sim.runlog.closed_loop` (controller, plant and
  recording) against the controller and the plant run in turn on the same trajectory without
  feedback (the target: what the loop adds), and against each timed alone in its own hot loop
  (what the two cost each other in the caches).
- **Scaling**: controller and plant steps for 1, 2, 3, 4 and 6 arms holding one body
  (:func:`sim.scenes.arms_around_object`).
"""

from __future__ import annotations

import functools
import statistics
import time
from collections.abc import Callable
from typing import Any, NamedTuple, cast

import numpy as np
import pinocchio as pin

from sim.bench import best, best_interleaved, design_form, raw_daqp

__all__ = [
    "SCENARIOS",
    "ClosedLoop",
    "StepTiming",
    "closed_loop_report",
    "controller_report",
    "scaling_report",
    "step_timing",
]

DT = 1e-3
CONTROLLER_TARGET = 3.0
CLOSED_LOOP_TARGET = 1.2  # the loop over its controller and plant steps as they run in it (in turn)
SCALING_TARGET = 4.0  # the step for 6 arms within 4x of the step for 2


class StepTiming(NamedTuple):
    """Median over the sampled states: controller step, floor (its two parts) and their ratio [us]."""

    name: str
    controller: float
    floor: float
    all_terms: float
    raw_qp: float
    ratio: float
    samples: int


# ---------------------------------------------------------------------------------------------- scenes
def _cooperative() -> tuple[Any, Any, int]:
    import sim.scenario_cooperative as sc
    from sim.plant import Plant

    ctrl, true, q0, _, _ = sc._build("computed_torque", "daqp", "inertia")
    plant = Plant(true, DT, check_stability=False)
    plant.reset(q0)
    return ctrl, plant, 700  # through the slide (0.2 s to 0.6 s)


def _wall(law: str) -> Callable[[], tuple[Any, Any, int]]:
    def make() -> tuple[Any, Any, int]:
        import sim.scenario_wall as sw
        from sim.plant import Plant

        ctrl, true, _, q0 = sw._build(law, "daqp")
        plant = Plant(true, DT, check_stability=False)
        plant.reset(q0)
        return ctrl, plant, 400

    return make


def _part1(law: str) -> Callable[[], tuple[Any, Any, int]]:
    def make() -> tuple[Any, Any, int]:
        from formulations.arms import planar_two_link
        from formulations.assembly import Arm, Assembly
        from qphybrid import HybridController
        from qphybrid.laws import SEED_PART1
        from sim.plant import Plant
        from sim.reproduce_part1 import build_law, seed_runs

        spec = next(s for s in seed_runs() if s.law == law)
        theta0 = cast(tuple[float, float, float, float], SEED_PART1["theta0"])
        theta = cast(tuple[float, float, float, float], SEED_PART1["theta"])
        nominal = Assembly([Arm(planar_two_link(*theta0), "arm")])
        true = Assembly([Arm(planar_two_link(*theta), "arm")])
        ctrl = HybridController(nominal, build_law(spec))
        plant = Plant(true, DT, check_stability=False)
        plant.reset(np.zeros(2))
        return ctrl, plant, 400

    return make


def _around(n: int) -> Callable[[], tuple[Any, Any, int]]:
    def make() -> tuple[Any, Any, int]:
        from qphybrid import CooperativeAccelerationLaw, HybridController
        from qphybrid.laws import ConstantOrientation, PolynomialTrajectory
        from sim.plant import Plant
        from sim.scenes import arms_around_object, arms_around_object_q

        asm = arms_around_object(n)
        q0 = arms_around_object_q(asm)
        data = asm.create_data()
        pin.framesForwardKinematics(asm.model, data, q0)
        M0 = data.oMf[asm.object_frame]
        p0 = M0.translation.copy()
        traj = PolynomialTrajectory.rest_to_rest(p0, p0 + np.array([0.03, -0.02, 0.02]), 0.3, t_start=0.05)
        law = CooperativeAccelerationLaw(
            asm, traj, orientation=ConstantOrientation(M0.rotation.copy()), k_p=100.0, k_v=25.0, k_f=10.0
        )
        ctrl = HybridController(asm, law, load_sharing="inertia")
        plant = Plant(asm, DT, check_stability=False)
        plant.reset(q0)
        return ctrl, plant, 300

    return make


#: The scenario benchmarks: name -> builder of ``(controller, plant, steps)``.
SCENARIOS: dict[str, Callable[[], tuple[Any, Any, int]]] = {
    "cooperative": _cooperative,
    **{f"wall {law}": _wall(law) for law in ("computed_torque", "robust_adaptive", "impedance")},
    **{f"part1 {'law ' + law if law != 'pd' else 'PD'}": _part1(law) for law in ("1", "2", "3", "4", "pd")},
}


# ---------------------------------------------------------------------------------------------- timing
class _Sample(NamedTuple):
    t: float
    measurement: Any
    tau: np.ndarray


def _record(ctrl: Any, plant: Any, steps: int, every: int) -> tuple[list[_Sample], float, list[_Sample]]:
    """Run the closed loop; return the sampled states, the loop's wall time per step, and every state."""
    from qphybrid import Measurement

    samples: list[_Sample] = []
    trajectory: list[_Sample] = []
    t0 = time.perf_counter()
    for k in range(steps):
        s = plant.state
        tau = ctrl.torques(s.t, s, forces=plant)
        trajectory.append(
            _Sample(
                s.t,
                Measurement(
                    s.t,
                    s.q.copy(),
                    s.v.copy(),
                    dict(plant.last_surface_forces),
                    {a: w.copy() for a, w in plant.last_grasp_wrenches.items()},
                ),
                tau,
            )
        )
        if k % every == every // 2:
            samples.append(trajectory[-1])
        plant.step(tau)
    return samples, (time.perf_counter() - t0) / steps * 1e6, trajectory


def _timed(ctrl: Any, sample: _Sample, full: Any) -> tuple[float, float, float]:
    """``(controller step, computeAllTerms, raw daqp)`` [us] at ``sample``, the floor's QP that of the
    controller's command there (same state); the three timed in interleaved rounds."""
    m = sample.measurement
    step = functools.partial(ctrl.torques, sample.t, m)  # idempotent at one t
    step()
    q, v = np.asarray(m.q), np.asarray(m.v)
    full.solve(q, v, ctrl.last_command)
    data = ctrl.assembly.create_data()
    model = ctrl.assembly.model
    c, cat, raw = best_interleaved(
        [(step, 100), (lambda: pin.computeAllTerms(model, data, q, v), 500), (raw_daqp(design_form(full)), 300)],
        repeat=5,
    )
    return c, cat, raw


def step_timing(name: str, make: Callable[[], tuple[Any, Any, int]], every: int = 100) -> StepTiming:
    """The controller step of scenario ``name`` against its floor (module docstring)."""
    ctrl, plant, steps = make()
    samples, _, _ = _record(ctrl, plant, steps, every)
    ctrl, _, _ = make()  # a fresh controller replays the states in time order
    full = ctrl.qp.variant(elimination="none", solver="daqp")
    rows = []
    for s in samples:
        c, cat, raw = _timed(ctrl, s, full)
        rows.append((c, cat + raw, cat, raw))
    med = [statistics.median(col) for col in zip(*rows, strict=True)]
    return StepTiming(name, med[0], med[1], med[2], med[3], med[0] / med[1], len(rows))


def _warm_up(make: Callable[[], tuple[Any, Any, int]]) -> None:
    """One untimed pass of a scene's timing (the first measurement of a process runs slow: caches, clocks)."""
    step_timing("warm-up", make, every=250)


def controller_report(names: list[str] | None = None) -> tuple[list[str], dict[str, StepTiming]]:
    """The controller step of each scenario against its floor: report lines and the timings."""
    _warm_up(_cooperative)
    out: dict[str, StepTiming] = {}
    lines = [
        "controller step (HybridController.torques on the scenario's own states) against the floor "
        "pin.computeAllTerms + raw daqp.solve of the same step's QP in [qdd, tau, lam]:",
        f"  {'scenario':26s} {'step [us]':>10s} {'floor [us]':>11s} {'(terms + QP)':>15s} {'ratio':>7s}",
    ]
    for name in names or list(SCENARIOS):
        r = step_timing(name, SCENARIOS[name])
        out[name] = r
        lines.append(
            f"  {name:26s} {r.controller:10.1f} {r.floor:11.1f} {r.all_terms:7.1f} + {r.raw_qp:5.1f} {r.ratio:7.2f}"
        )
    lines.append(f"  target: cooperative <= {CONTROLLER_TARGET:g} x its floor")
    return lines, out


class ClosedLoop(NamedTuple):
    """The closed-loop benchmark (:func:`closed_loop_timing`), times per step [us] and ratios.

    - ``loop``: the closed loop (controller, plant, the scenario's recording);
    - ``turns``: the controller and the plant run in turn on the loop's recorded states and torques,
      no feedback, no recording: the two parts as they run in the loop;
    - ``controller``, ``plant``: each alone over the same states, in its own hot loop;
    - ``ratio``: ``loop / turns``, what the loop adds to its two calls (the target);
    - ``interference``: ``turns / (controller + plant)``, what running the two in turn costs them
      (their code and data evict each other from the caches, docs/architecture.md, "Speed");
    - ``isolated``: ``loop / (controller + plant)``, the product of the two.

    The times are medians over the rounds, and each ratio is the median of the round's own ratios.
    """

    loop: float
    turns: float
    controller: float
    plant: float
    ratio: float
    interference: float
    isolated: float
    real_time_factor: float


def closed_loop_timing(make: Callable[[], tuple[Any, Any, int]] = _cooperative, runs: int = 5) -> ClosedLoop:
    """The closed loop (controller + plant + the scenario's recording) against its parts on the same states.

    ``runs`` rounds, each timing the loop, then the controller and the plant alone over the loop's
    trajectory, then the two in turn on that trajectory (step ``k``'s recorded state to the
    controller, its recorded torque to the plant); fresh objects each time.  A round takes about a
    second, so its four figures share the machine's phase: each ratio is taken within a round and
    the median over the rounds is reported (the machine's speed drifts by more than the target's
    margin between rounds).
    """
    from sim.runlog import closed_loop

    ctrl, plant, steps = make()
    _, _, trajectory = _record(ctrl, plant, steps, steps)  # also loads every kernel the step calls
    rounds = []
    for _ in range(runs):
        ctrl, plant, _ = make()
        table: list[float] = []

        def observe(p: Any, table: list[float] = table) -> None:  # the scenario's recording of the table force
            table.append(p.last_surface_forces.get("contact0", 0.0))

        loop = closed_loop(plant, ctrl, steps, progress=False, desc="", observe=observe)
        ctrl, plant, _ = make()
        t0 = time.perf_counter()
        for s in trajectory:
            ctrl.torques(s.t, s.measurement)
        alone_c = time.perf_counter() - t0
        t0 = time.perf_counter()
        for s in trajectory:
            plant.step(s.tau)
        alone_p = time.perf_counter() - t0
        ctrl, plant, _ = make()
        t0 = time.perf_counter()
        for s in trajectory:
            ctrl.torques(s.t, s.measurement)
            plant.step(s.tau)
        turns = time.perf_counter() - t0
        rounds.append((loop, turns, alone_c, alone_p))
    loop_s, turns_s, ctrl_s, plant_s = (statistics.median(col) for col in zip(*rounds, strict=True))
    per_step = 1e6 / steps
    return ClosedLoop(
        loop=loop_s * per_step,
        turns=turns_s * per_step,
        controller=ctrl_s * per_step,
        plant=plant_s * per_step,
        ratio=statistics.median(r[0] / r[1] for r in rounds),
        interference=statistics.median(r[1] / (r[2] + r[3]) for r in rounds),
        isolated=statistics.median(r[0] / (r[2] + r[3]) for r in rounds),
        real_time_factor=DT * 1e6 / (loop_s * per_step),
    )


def closed_loop_report() -> tuple[list[str], ClosedLoop]:
    """Report lines of :func:`closed_loop_timing` on the cooperative scenario."""
    r = closed_loop_timing()
    lines = [
        "closed loop, cooperative scenario (controller + plant + recording), per step (medians of 5 rounds):",
        f"  loop {r.loop:8.1f} us   its two parts run in turn (no feedback, no recording) {r.turns:8.1f} us",
        f"  ratio {r.ratio:.2f} (target <= {CLOSED_LOOP_TARGET:g}: what the loop adds to its parts);  "
        f"real-time factor {r.real_time_factor:.2f} at dt = 1 ms",
        f"  each part alone in its own hot loop: controller {r.controller:8.1f} us, plant {r.plant:8.1f} us; "
        f"in turn they cost {r.interference:.2f} x that (they evict each other from the caches), "
        f"so the loop is {r.isolated:.2f} x the parts alone",
    ]
    return lines, r


def scaling_report(counts: tuple[int, ...] = (1, 2, 3, 4, 6)) -> tuple[list[str], dict[int, tuple[float, float]]]:
    """Controller and plant step [us] for ``counts`` arms holding one body (each on its own recorded states)."""
    out: dict[int, tuple[float, float]] = {}
    lines = [
        "scaling in the number of arms (7-DoF arms around one body, CooperativeAccelerationLaw, inertia sharing):",
        f"  {'arms':>4s} {'nv':>4s} {'rows':>5s} {'controller [us]':>16s} {'plant [us]':>11s}",
    ]
    _warm_up(_around(counts[0]))
    for n in counts:
        make = _around(n)
        ctrl, plant, steps = make()
        samples, _, trajectory = _record(ctrl, plant, steps, 50)
        ctrl, plant, _ = make()
        c = statistics.median(
            best(functools.partial(ctrl.torques, s.t, s.measurement), number=50, repeat=3) for s in samples
        )
        mid = trajectory[len(trajectory) // 2]
        m = mid.measurement

        def plant_step(plant: Any = plant, m: Any = m, tau: np.ndarray = mid.tau) -> None:
            plant.reset(np.asarray(m.q), np.asarray(m.v), m.t)
            plant.step(tau)

        reset_only = best(functools.partial(plant.reset, np.asarray(m.q), np.asarray(m.v), m.t), number=50, repeat=3)
        p = best(plant_step, number=50, repeat=3) - reset_only
        out[n] = (c, p)
        asm = ctrl.assembly
        lines.append(f"  {n:4d} {asm.nv:4d} {asm.n_constraints:5d} {c:16.1f} {p:11.1f}")
    if 2 in out and 6 in out:
        lines.append(
            f"  6 arms / 2 arms: controller {out[6][0] / out[2][0]:.2f}, plant {out[6][1] / out[2][1]:.2f} "
            f"(target <= {SCALING_TARGET:g})"
        )
    return lines, out


def blas_report(arms: int = 6) -> tuple[list[str], tuple[float, float]]:
    """The plant and controller steps for ``arms`` arms with the BLAS's own thread count and with one
    thread (same run); returns the report lines and the plant's two times [us]."""
    from qphybrid.threads import blas_threads, limit_blas_threads

    ctrl, plant, _ = _around(arms)()
    m_q, m_v = plant.state.q.copy(), plant.state.v.copy()
    tau = np.zeros(plant.n_actuated)

    def step() -> None:
        plant.reset(m_q, m_v, 0.0)
        plant.step(tau)

    step()
    state = plant.state

    def control() -> None:  # idempotent at one t: the same state and forces every call
        ctrl.torques(state.t, state, forces=plant)

    limit_blas_threads(None)  # the library's default limit off: the BLAS's own threads
    default_threads = blas_threads()
    p_default, c_default = best(step, number=50, repeat=5), best(control, number=50, repeat=5)
    limit_blas_threads(1)
    p_one, c_one = best(step, number=50, repeat=5), best(control, number=50, repeat=5)
    lines = [
        f"BLAS threads, {arms} arms, with the BLAS's own {default_threads} threads and with 1 (the default; "
        "QPHYBRID_BLAS_THREADS=keep leaves the BLAS alone):",
        f"  plant step (with its reset) {p_default:8.1f} us and {p_one:8.1f} us; "
        f"controller step {c_default:8.1f} us and {c_one:8.1f} us",
    ]
    return lines, (p_default, p_one)
