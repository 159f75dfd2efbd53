"""The ``qphybrid`` command line."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import NoReturn

import numpy as np


def _demo(args: argparse.Namespace) -> int:
    """Build the cooperative scene, close its chains and print what the formulations layer computes."""
    import pinocchio as pin

    from formulations.cooperative import CooperativeConstraintSpace
    from formulations.dynamics import constraint_terms
    from formulations.grasp import distribute, grasp_matrix, internal_force, object_wrench, virtual_inertia
    from sim.scenes import two_arms_box_on_table, two_arms_box_q

    np.set_printoptions(precision=3, suppress=True)
    asm = two_arms_box_on_table(args.ndof)
    q = two_arms_box_q(asm)
    data = asm.create_data()
    print(asm.summary())
    J, _ = constraint_terms(asm, data, q, np.zeros(asm.nv))
    print(f"\nclosed configuration: |J_c| is {J.shape[0]} x {J.shape[1]}, rank {np.linalg.matrix_rank(J)}")
    r = asm.grasp_offsets(data, q)
    Q = grasp_matrix(r)
    pin.framesForwardKinematics(asm.model, data, q)
    R = data.oMf[asm.object_frame].rotation
    obj = asm.obj
    assert obj is not None
    F_o = object_wrench(obj.mass, R @ obj.inertia @ R.T, np.zeros(6), np.zeros(3), asm.model.gravity.linear)
    print(f"holding the {obj.mass:g} kg box still needs F_o = {F_o} (about the CoM, world frame)")
    M_v = virtual_inertia(r, [1.0, 1.0])
    for metric, kwargs in (("pinv", {}), ("inertia", {"M": M_v})):
        F_s = distribute(F_o, Q, metric, **kwargs)
        f_int = internal_force(F_s, Q, "inertia", M=M_v)
        print(
            f"  {metric:>7}: left {F_s[:6]}  right {F_s[6:]}  |internal (inertia metric)| = {np.linalg.norm(f_int):.2e}"
        )
    if args.ndof == 6:
        t = CooperativeConstraintSpace(asm).terms(data, q, np.zeros(asm.nv))
        print(
            f"\nseed Part III constraint space: J_c {t.J_c.shape}, l = {t.E_f.shape[1]} force rows, "
            f"cond(M_c) = {np.linalg.cond(t.M_c):.2e}"
        )
    else:
        print(
            "\n7-DoF arms are redundant: the seed's square J_c (Part III eq 37) does not exist; run with --ndof 6 "
            "for the closed forms, or use the QP (it handles redundancy)."
        )
    return 0


def _info(args: argparse.Namespace) -> int:
    from importlib.metadata import version

    import qpsolvers

    names = ("qphybrid", "pin", "casadi", "qpsolvers", "numpy")
    print("; ".join(f"{name} {version(name)}" for name in names))
    print("qpsolvers backends installed:", ", ".join(sorted(qpsolvers.available_solvers)))
    return 0


def _study_address(text: str) -> str:
    """``HOST:PORT`` or ``tcp://HOST:PORT`` (any ``scheme://``) as a Dask scheduler address."""
    import re

    if not re.fullmatch(r"([a-z][a-z0-9+.-]*://)?[^\s:/]+:\d{1,5}", text):
        raise argparse.ArgumentTypeError(f"--address must be HOST:PORT or tcp://HOST:PORT, got {text!r}")
    return text if "://" in text else f"tcp://{text}"


def _study_loads(args: argparse.Namespace) -> int:
    """Run a load-distribution study (``--grid`` or the standard sweeps), write the table and the figures."""
    from formulations.errors import QPHybridError
    from qphybrid.studies import STANDARD_STUDIES, Study, grid_study, load_study, run
    from qphybrid.studies.figures import first_limit_payloads, make_figures
    from qphybrid.studies.loads import failure_summary
    from sim.options import check_address
    from sim.runlog import check_out_dir

    parser: argparse.ArgumentParser = args.parser
    if args.samples is not None and not args.grid:
        parser.error("--samples needs --grid (the parameters to sample)")
    if args.grid and args.sweep is not None:
        parser.error("give --grid or --sweep, not both")
    if args.address is not None and args.executor != "dask":
        parser.error(f"--address is for --executor dask, got --executor {args.executor}")
    for option, value, low in (
        ("--samples", args.samples, 1),
        ("--workers", args.workers, 1),
        ("--seed", args.seed, 0),
    ):
        if value is not None and value < low:
            parser.error(f"{option} must be an integer >= {low}, got {value}")
    try:
        out = check_out_dir(args.out, "--out")
        if args.address is not None:
            check_address(args.address)
    except QPHybridError as exc:
        parser.error(str(exc))
    study: Study | dict[str, Study]
    try:
        if args.grid:
            study = grid_study(args.grid, samples=args.samples, seed=args.seed)
            what = f"--grid {' '.join(args.grid)}" + (
                f" (random, {args.samples} samples, seed {args.seed})" if args.samples else ""
            )
        else:
            names = STANDARD_STUDIES if args.sweep in (None, "all") else (args.sweep,)
            study = {name: load_study(name) for name in names}
            what = "standard sweeps " + ", ".join(names)
        n_points = len(study) if not isinstance(study, dict) else sum(len(s) for s in study.values())
        print(f"qphybrid study loads: {n_points} points ({what}) on executor {args.executor!r}")
        table = run(study, executor=args.executor, workers=args.workers, address=args.address, progress=args.progress)
    except QPHybridError as exc:
        parser.error(str(exc))
    path = out / f"loads.{args.format}"
    if args.format == "csv":
        table.to_csv(path, index=False)
    else:
        table.to_parquet(path, index=False)
    failed = int((table["error"] != "").sum())
    print(f"table: {path} ({len(table)} rows, {table.shape[1]} columns, {failed} failed points)")
    for line in failure_summary(table):
        print(f"  {line}")
    moving = int((table["qdd_max"] > 1e-6).sum())
    if moving:
        print(
            f"  note: {moving} rows are not static holds (the arms accelerate, up to "
            f"{table['qdd_max'].max():.3g} rad/s^2; see qdd_max): their object accelerates"
        )
    if args.figures:
        figures = make_figures(table, out)
        for name, fig in figures.written.items():
            print(f"figure {name}: {fig}")
        for name, why in figures.skipped.items():
            print(f"figure {name}: skipped ({why})")
        if "first_limit" in figures.written:
            limits = first_limit_payloads(table)
            lost = table.loc[table["error"] != "", "metric"].value_counts()
            for row in limits.itertuples():
                where = f"{row.first_limit:.1f} kg ({row.binding})" if row.first_limit == row.first_limit else "none"
                if lost.get(row.metric, 0):
                    where += f" ({lost[row.metric]} {row.metric!r} rows failed and are not in it)"
                print(f"  first torque limit, {row.metric:>7}{', ' + row.condition if row.condition else ''}: {where}")
    return 0


def _bench(args: argparse.Namespace) -> int:
    from sim import bench_steps as steps
    from sim.bench import PLANT_TARGET, QP_TARGET, plant_report, qp_report

    what = args.what
    worst: dict[str, float] = {}

    def show(lines: list[str]) -> None:
        print("\n".join(lines), end="\n\n", flush=True)

    if what in ("all", "plant"):
        lines, ratio = plant_report()
        show(lines)
        worst["plant"] = ratio / PLANT_TARGET
    if what in ("all", "controller"):
        lines, timings = steps.controller_report(None if what == "controller" or not args.quick else ["cooperative"])
        show(lines)
        worst["controller"] = timings["cooperative"].ratio / steps.CONTROLLER_TARGET
    if what in ("all", "loop"):
        lines, loop = steps.closed_loop_report()
        show(lines)
        worst["closed loop"] = loop.ratio / steps.CLOSED_LOOP_TARGET
    if what in ("all", "scaling"):
        lines, scale = steps.scaling_report()
        show(lines)
        worst["scaling"] = max(scale[6][0] / scale[2][0], scale[6][1] / scale[2][1]) / steps.SCALING_TARGET
    if what in ("all", "blas"):
        show(steps.blas_report()[0])
    if what == "qp":
        lines, ratio = qp_report(solvers=not args.daqp_only)
        show(lines)
        worst["qp"] = ratio / QP_TARGET
    wrong = 0
    if what == "solvers" or (what == "all" and not args.quick):
        from sim.bench_solvers import report as agreement

        lines, wrong = agreement(args.holds, args.seed)
        show(lines)
    if worst:
        summary = ", ".join(f"{k} {v:.2f}" for k, v in worst.items())
        verdict = "within" if max(worst.values()) <= 1.0 else "ABOVE"
        print(f"{verdict} the targets (worst ratio/target {max(worst.values()):.2f}; ratio / target: {summary})")
    if wrong:
        print(f"qphybrid bench: {wrong} wrong answers in the solver agreement", file=sys.stderr)
        return 1
    return 0


def _positive_int(text: str) -> int:
    """A positive integer option (``--holds``)."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return n


class _OneLineParser(argparse.ArgumentParser):
    """Usage errors as one line naming the problem (and the valid choices), exit code 2, no traceback."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _OneLineParser(prog="qphybrid", description="Optimization-based hybrid position/force control.")
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="build the two-arm box scene and print its mechanics")
    demo.add_argument("--ndof", type=int, choices=(6, 7), default=6, help="arm size (6: the seed's closed forms)")
    demo.set_defaults(func=_demo)
    info = sub.add_parser("info", help="versions and installed solvers")
    info.set_defaults(func=_info)
    bench = sub.add_parser(
        "bench",
        help="time the plant, the controller step, the closed loop and the scaling against floors (ratios); "
        "check every solver's load distributions",
        description="Speed as ratios against floors measured in the same run (sim.bench, sim.bench_steps); "
        "the solvers' agreement with an independent optimum (sim.bench_solvers).",
    )
    bench.add_argument(
        "what",
        nargs="?",
        choices=("all", "plant", "controller", "loop", "scaling", "blas", "qp", "solvers"),
        default="all",
        help="all (default), plant, controller (every scenario's step), loop (closed loop), scaling (1-6 arms), "
        "blas (threads), qp (the QP alone, per solver and elimination), solvers (every solver's load "
        "distributions against an independent optimum: right, failed loudly, wrong)",
    )
    bench.add_argument("--daqp-only", action="store_true", help="qp: skip the per-solver table")
    bench.add_argument(
        "--quick", action="store_true", help="all: only the cooperative controller scenario, no solver agreement"
    )
    bench.add_argument("--holds", type=_positive_int, default=100, help="solvers: random static holds (default 100)")
    bench.add_argument("--seed", type=int, default=0, help="solvers: seed of the random holds (default 0)")
    bench.set_defaults(func=_bench)
    _add_study_parser(sub)
    from sim.reproduce_part1 import register as register_reproduce
    from sim.scenarios import register as register_scenarios
    from sim.view.cli import register as register_view

    register_scenarios(sub)
    register_reproduce(sub)
    register_view(sub)
    return parser


def _add_study_parser(sub: argparse._SubParsersAction) -> None:
    """The ``study`` subcommand and its ``loads`` job."""
    from qphybrid.studies import EXECUTORS, STANDARD_STUDIES

    study = sub.add_parser("study", help="parameter studies (load distribution)")
    jobs = study.add_subparsers(dest="study", required=True)
    loads = jobs.add_parser(
        "loads",
        help="load-distribution study: table (Parquet/CSV) and figures",
        description=(
            "Sweep distribute_load over the two-arm box scene. Without --grid, run the standard sweeps "
            "(payload x metric, asymmetry x metric, a weakened arm, length units)."
        ),
        epilog=(
            "--grid: comma-separated name=values; values are numbers, words, or low:high:count "
            "(count evenly spaced values; low:high is a uniform range with --samples), e.g. "
            "--grid payload=1:40:40,metric=pinv,inertia,torque,right_effort=0.5. "
            "Dask: start 'dask scheduler' on HOST and 'dask worker tcp://HOST:8786' on each machine, then "
            "--executor dask --address tcp://HOST:8786."
        ),
    )
    loads.add_argument("--grid", action="append", metavar="SPEC", help="parameters and their values (repeatable)")
    loads.add_argument("--sweep", choices=(*STANDARD_STUDIES, "all"), help="a standard sweep (default: all)")
    loads.add_argument("--samples", type=int, help="random study: this many points drawn from the --grid values")
    loads.add_argument("--seed", type=int, default=0, help="random study seed (default 0)")
    loads.add_argument("--executor", choices=EXECUTORS, default="local", help="where points run (default local)")
    loads.add_argument("--workers", type=int, help="worker processes (local pool or embedded Dask cluster)")
    loads.add_argument("--address", type=_study_address, help="Dask scheduler HOST:PORT (with --executor dask)")
    loads.add_argument("--out", default="out/study-loads", help="output directory (default out/study-loads)")
    loads.add_argument("--format", choices=("parquet", "csv"), default="parquet", help="table format")
    loads.add_argument("--no-figures", dest="figures", action="store_false", help="write the table only")
    loads.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    loads.set_defaults(func=_study_loads, parser=loads)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
