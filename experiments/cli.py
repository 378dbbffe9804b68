"""`gcbha experiment exp1|exp2 ...` (the paper's Experiments 1 and 2) and `gcbha render FILE`."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rich.console import Console

from gcbha import flags
from gcbha.flags import Pointless

from .spec import Spec, exp1_spec, exp2_spec, parse_points, parse_variants

SOLVERS = ("dsfc-hcbs", "cbs", "ecbs", "prioritized")  # gcbha.planner.api.SOLVERS, import-free
RUN_TIME_LIMIT_S = 60.0  # `experiment run`'s planner budget, unless told


def register(subparsers: argparse._SubParsersAction) -> None:
    from .plots import FORMATS
    from .render import KINDS

    p = subparsers.add_parser("experiment", help="run Experiment 1 or 2 of the paper",
                              description="Run the paper's Experiment 1 (allocation runtime and "
                                          "score) or 2 (allocate, plan, execute) and write CSV "
                                          "tables, Markdown summaries and figures.")
    sub = p.add_subparsers(dest="experiment", required=True, metavar="EXPERIMENT")
    for name, helptext in (("exp1", "allocation: gcbha-50/100, cbga, ncar (Table III)"),
                           ("exp2", "allocation + planning + execution: central, cbga, "
                                    "gcbha-50, ta-priority")):
        e = sub.add_parser(name, help=helptext, description=helptext)
        e.add_argument("--reps", type=flags.REPETITIONS, default=None,
                       help="repetitions per point (default 10, --quick 1)")
        e.add_argument("--seed", type=flags.SEED, default=0,
                       help="base seed; repetition r uses seed + r")
        e.add_argument("--out", default=f"experiments/results/{name}", metavar="DIR",
                       type=flags.output_dir,
                       help="where the CSV, summaries and plots go")
        e.add_argument("--quick", action="store_true",
                       help="few small points, one repetition: a CI-sized run")
        e.add_argument("--points", default=None, metavar="TxA[,TxA...]",
                       help="override the (tasks x agents) points, e.g. 50x20,100x20")
        e.add_argument("--algorithms", default=None, metavar="LABEL[,LABEL...]",
                       help="override the variants, e.g. gcbha-50,cbga")
        e.add_argument("--jobs", type=flags.JOBS, default=1, metavar="N",
                       help="run the instances in N processes (default 1)")
        if name == "exp1":
            e.add_argument("--capacity", default="both", choices=("both", "on", "off"),
                           help="capacity modes to run (default both; one to shard a sweep)")
        if name == "exp2":
            e.add_argument("--time-limit", type=flags.SECONDS, default=None, metavar="S",
                           help="planner budget per run in seconds (default 60, --quick 10)")
            e.add_argument("--solver", choices=SOLVERS, default="dsfc-hcbs",
                           help="the lifelong planner's solver for the first legs (later "
                                "legs: one by one against the others' paths)")
        e.add_argument("--from-csv", default=None, metavar="RUNS.csv[,RUNS.csv...]",
                       help="run nothing: rebuild the summaries and plots from runs CSVs "
                            "(merged; e.g. sweeps over other points or seeds, or the "
                            ".partial.csv of a sweep cut short)")
        e.add_argument("--format", choices=FORMATS, default="png",
                       help="file format of the figures")
        e.set_defaults(func=cmd_experiment)

    one = sub.add_parser("run", help="one GMAPD run (allocate, plan, execute) as a report",
                         description="Allocate, plan and execute one instance and write the "
                                     "run as gcbha.report/1 (with its instance), the file "
                                     "`gcbha render` draws.")
    one.add_argument("instance", metavar="INSTANCE", help="a gcbha.instance/1 file")
    one.add_argument("--algorithm", default="gcbha-50", metavar="LABEL",
                     help="e.g. gcbha-50, cbga, central, ta-priority")
    one.add_argument("--seed", type=flags.SEED, default=0,
                     help="seed of the allocator's random communication graphs")
    one.add_argument("--time-limit", type=flags.SECONDS, default=None, metavar="S",
                     help=f"planner budget in wall seconds (default {RUN_TIME_LIMIT_S:g})")
    one.add_argument("--solver", choices=SOLVERS, default=None,
                     help=f"the lifelong planner's solver for the first legs (default "
                          f"{SOLVERS[0]})")
    one.add_argument("--allocate-only", action="store_true",
                     help="write the gcbha.allocation/1 file only (no planning)")
    one.add_argument("-o", "--output", required=True, metavar="FILE", type=flags.output_file,
                     help="write the report (or the allocation) here")
    flags.pointless(one, Pointless(("--time-limit", "--solver"),
                                   "not with --allocate-only (nothing is planned)",
                                   lambda a: a.allocate_only))
    one.set_defaults(func=cmd_run)

    r = subparsers.add_parser("render", help="draw a run: routes, schedule or animation",
                              description="Draw an allocation, plan or report file: the route "
                                          "map with ETAs, the Gantt schedule, or an animation "
                                          "(.gif or self-contained .html).")
    r.add_argument("file", metavar="FILE", help="gcbha.allocation/1, gcbha.plan/1 or "
                                                "gcbha.report/1")
    r.add_argument("--instance", default=None, metavar="INSTANCE",
                   help="the instance the file refers to (unless the file holds it)")
    r.add_argument("--kind", choices=KINDS, default=None,
                   help="default: animation for .gif/.html outputs, routes otherwise")
    r.add_argument("-o", "--output", required=True, metavar="FILE", type=flags.output_file,
                   help="the picture: FILE.png, .pdf or .svg; FILE.gif or .html for an "
                        "animation")
    r.set_defaults(func=cmd_render)


def _fail(message: str) -> int:
    print(message.splitlines()[0] if message else "error", file=sys.stderr)
    return 2


def _spec(args: argparse.Namespace) -> Spec:
    points = parse_points(args.points) if args.points else None
    variants = parse_variants(args.algorithms) if args.algorithms else None
    if args.experiment == "exp1":
        return exp1_spec(args.reps, args.seed, args.quick, points, variants, args.capacity)
    return exp2_spec(args.reps, args.seed, args.quick, points, variants, args.time_limit,
                     args.solver)


def cmd_experiment(args: argparse.Namespace) -> int:
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)

    from gcbha.scenarios.jsonio import InputFileError

    from .runner import rebuild, run  # the heavy imports only when an experiment runs

    try:
        spec = _spec(args)
    except ValueError as exc:
        return _fail(str(exc))
    console = Console(stderr=True)
    if args.from_csv:
        try:
            outcome = rebuild(spec, [Path(p) for p in args.from_csv.split(",")], Path(args.out),
                              args.format)
        except InputFileError as exc:  # (it names the file)
            return _fail(str(exc))
        except (OSError, KeyError, ValueError) as exc:
            return _fail(f"{args.from_csv}: {getattr(exc, 'strerror', None) or exc}")
        for f in outcome.files:
            console.print(f"  {f}")
        return 0
    columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
               TextColumn("{task.fields[last]}"))
    with Progress(*columns, console=console) as progress:
        bar = progress.add_task(spec.name, total=spec.runs, last="")

        def on_row(row: dict) -> None:
            cap = "" if spec.name == "exp2" else (" cap" if row["capacity"] else " nocap")
            status = "" if row["status"] == "ok" else " [red]failed"
            progress.update(bar, advance=1, last=f"{row['algorithm']} ({row['tasks']},"
                                                 f"{row['agents']}){cap} rep {row['rep']}{status}")

        try:
            outcome = run(spec, Path(args.out), on_row, args.format, args.jobs)
        except OSError as exc:
            return _fail(f"{args.out}: {exc.strerror or exc}")
    stuck = outcome.unconverged
    console.print(f"{len(outcome.rows)} runs, {len(outcome.failed)} failed, {len(stuck)} did "
                  f"not converge (max_rounds); wrote:")
    for f in outcome.files:
        console.print(f"  {f}")
    for r in stuck:
        console.print(f"[red]not converged:[/] {r['algorithm']} ({r['tasks']},{r['agents']}) "
                      f"capacity {'on' if r.get('capacity') else 'off'} seed {r['seed']}")
    return 1 if outcome.failed or stuck else 0


def cmd_render(args: argparse.Namespace) -> int:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    from .render import output_kind, render
    from .runview import RunFileError, load_run

    out = Path(args.output)
    try:
        kind = output_kind(args.kind, out)
        view = load_run(args.file, args.instance)
        if kind == "animation" and view.moves is None:
            return _fail(f"{args.file}: plan: an animation needs a plan or a report, "
                         "not an allocation")
        if kind != "animation" and not view.stops:
            return _fail(f"{args.file}: allocation: a plan file has no routes; "
                         f"render its report, or use --kind animation")
        console = Console(stderr=True)
        progress = Progress(f"drawing {out.name}", BarColumn(), MofNCompleteColumn(),
                            TimeRemainingColumn(), console=console, transient=True)
        bar = []

        def on_progress(done: int, total: int) -> None:  # shown once a render reports
            if not bar:
                progress.start()
                bar.append(progress.add_task("frames", total=total))
            progress.update(bar[0], completed=done)

        try:
            render(view, kind, out, on_progress)
        finally:
            if bar:
                progress.stop()
    except (RunFileError, ValueError) as exc:
        return _fail(str(exc))
    except OSError as exc:
        return _fail(f"{out}: {exc.strerror or exc}")
    console.print(f"wrote {out}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from gcbha.scenarios.output import write_json
    from gcbha.scenarios.formats import FormatError, load_instance

    from .pipeline import run_once

    try:
        variant = parse_variants(args.algorithm)[0]
        instance = load_instance(args.instance)
    except (ValueError, FormatError) as exc:
        return _fail(str(exc))
    try:
        if args.allocate_only:
            from gcbha.agents.allocation import save_allocation
            from gcbha.agents.allocators import allocate
            save_allocation(allocate(instance, variant.config(args.seed)), args.output, instance)
        else:
            result = run_once(instance, variant.config(args.seed),
                              args.time_limit or RUN_TIME_LIMIT_S, args.solver or SOLVERS[0])
            write_json(args.output, result.report())
    except ValueError as exc:
        return _fail(str(exc))
    except RuntimeError as exc:  # the planner found no plan
        return _fail(str(exc))
    except OSError as exc:
        return _fail(f"{args.output}: {exc.strerror or exc}")
    Console(stderr=True).print(f"wrote {args.output}")
    return 0
