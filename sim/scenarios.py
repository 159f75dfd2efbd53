"""The ``qphybrid run`` command: :func:`register` adds ``run wall`` and ``run cooperative`` to a CLI.

The scenarios themselves are :func:`sim.scenario_wall.run_wall` (seed Part II, Fig. 6) and
:func:`sim.scenario_cooperative.run_cooperative` (seed Part III); shared helpers in :mod:`sim.runlog`.
"""

from __future__ import annotations

import argparse
from typing import Any

from sim.options import check_duration, check_step
from sim.runlog import fail
from sim.scenario_cooperative import COOPERATIVE_LAWS, LOAD_SHARING, run_cooperative
from sim.scenario_cooperative import step_limits as cooperative_step_limits
from sim.scenario_wall import WALL_LAWS, run_wall
from sim.scenario_wall import step_limits as wall_step_limits

__all__ = ["DURATIONS", "register", "run_cooperative", "run_wall"]

#: The default simulated time [s] of each scenario (that of :func:`run_wall` and :func:`run_cooperative`).
DURATIONS: dict[str, float] = {"wall": 3.0, "cooperative": 2.0}


def _run(args: argparse.Namespace) -> int:
    """Validate the names, the step (the law's limit), the duration and the output directory, then run the
    scenario; 2 with one line on bad input."""
    from formulations.errors import QPHybridError
    from qphybrid.solvers import available_solvers
    from sim.runlog import ScenarioError, check_out_dir, validate_name

    scenario: str = args.scenario
    try:
        if scenario == "wall":
            validate_name("law", args.law, ("all", *WALL_LAWS))
        else:
            validate_name("law", args.law, (*COOPERATIVE_LAWS, "all"))
        validate_name("solver", args.solver, available_solvers())
        validate_name("load-sharing metric", args.load_sharing, LOAD_SHARING)
        robot = getattr(args, "robot", None)
        if robot is not None:
            from formulations.robots import ROBOTS

            validate_name("robot", robot, tuple(ROBOTS))
        limits = wall_step_limits(args.law) if scenario == "wall" else cooperative_step_limits(args.law, robot)
        dt = check_step(args.dt, limits.values())
        duration = args.duration if args.duration is not None else DURATIONS[scenario]
        check_duration(duration, dt)
        out = args.out if args.out is not None else f"out/{scenario}"
        check_out_dir(out, "--out")
    except QPHybridError as exc:  # a bad option, or a --robot that cannot be loaded
        return fail(str(exc) if isinstance(exc, ScenarioError) else f"{type(exc).__name__}: {exc}")
    kw: dict[str, Any] = dict(
        law=args.law, solver=args.solver, dt=dt, duration=duration, progress=args.progress, html=args.html
    )
    try:
        if scenario == "wall":
            if args.load_sharing != "inertia":
                print("note: --load-sharing has no effect on the wall scenario (one arm)")
            run_wall(out, **kw)
        else:
            run_cooperative(out, load_sharing=args.load_sharing, robot=args.robot, **kw)
    except QPHybridError as exc:
        return fail(f"{type(exc).__name__}: {exc}")
    return 0


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``run`` with ``wall`` and ``cooperative`` (and their common options) to ``subparsers``.

    Options: ``--solver NAME`` (``available_solvers()``), ``--load-sharing METRIC``, ``--dt``,
    ``--duration``, ``--out`` (default ``out/<scenario>``), ``--law``, ``--no-progress``, ``--html``, and for
    ``cooperative`` ``--robot NAME`` (:data:`formulations.robots.ROBOTS`).  Returns the
    ``run`` parser.  The handler is ``args.func(args) -> exit code``.
    """
    run = subparsers.add_parser("run", help="closed-loop scenarios of the seed: wall (Part II), cooperative (Part III)")
    scenarios = run.add_subparsers(dest="scenario", required=True, metavar="{wall,cooperative}")
    specs = {
        "wall": (
            "Part II, Fig. 6: the two-link tip traces the wall x = a",
            "all",
            DURATIONS["wall"],
            ("all", *WALL_LAWS),
        ),
        "cooperative": (
            "Part III: two arms slide a box on a table under torque limits",
            "computed_torque",
            DURATIONS["cooperative"],
            (*COOPERATIVE_LAWS, "all"),
        ),
    }
    for name, (text, law, duration, laws) in specs.items():
        p = scenarios.add_parser(name, help=text, description=text)
        p.add_argument("--law", default=law, metavar="NAME", help=f"one of {', '.join(laws)} (default {law})")
        p.add_argument("--solver", default="daqp", metavar="NAME", help="QP solver (default daqp; see qphybrid info)")
        p.add_argument(
            "--load-sharing",
            default="inertia",
            metavar="METRIC",
            help=f"grasp-wrench metric: {', '.join(LOAD_SHARING)} (default inertia)",
        )
        p.add_argument(
            "--dt", type=float, default=1e-3, help="control and plant step [s] (default 0.001; each law has a limit)"
        )
        p.add_argument("--duration", type=float, default=None, help=f"simulated time [s] (default {duration})")
        p.add_argument("--out", default=None, help=f"output directory (default out/{name})")
        p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
        p.add_argument("--html", action="store_true", help="also record the run and write its 3D animation (HTML)")
        if name == "cooperative":
            p.add_argument(
                "--robot",
                default=None,
                metavar="NAME",
                help="arms from a robot description: panda, ur5 (pip install 'qphybrid[robots]') or the shipped "
                "panda7 (default: the built-in arms)",
            )
        p.set_defaults(func=_run, scenario=name)
    return run
