"""Subcommands of the allocation domain: `gcbha allocate` and `gcbha check`."""
from __future__ import annotations

import argparse
import sys

from rich.console import Console
from rich.table import Table


def register(subparsers: argparse._SubParsersAction) -> None:
    from .allocators import ALGORITHMS

    p = subparsers.add_parser("allocate", help="allocate an instance's tasks (gcbha.allocation/1)")
    p.add_argument("instance", metavar="INSTANCE", help="a gcbha.instance/1 file")
    p.add_argument("--algorithm", default="gcbha", choices=sorted(ALGORITHMS),
                   help="the allocator (README: Commands, allocate)")
    p.add_argument("--group", type=float, default=None, metavar="R",
                   help="request_group of Alg. 3 (default: the instance's, 50)")
    p.add_argument("--group-bid", default="virtual", choices=("virtual", "route"),
                   help="score a group as its virtual task (paper) or as its members' route")
    p.add_argument("--estimator", default=None, choices=("euclid", "manhattan", "eq8", "exact"),
                   help="distance estimator (default: the algorithm's own)")
    p.add_argument("--topology", default="full",
                   help="communication graph: full, ring, line, geometric:R, dynamic:P")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of random communication graphs (geometric, dynamic topologies)")
    p.add_argument("--max-trips", type=int, default=None, metavar="K",
                   help="at most K trips per agent (default: until nothing more can be assigned)")
    p.add_argument("-o", "--output", metavar="FILE",
                   help="write the allocation (gcbha.allocation/1) here")
    p.add_argument("--quiet", action="store_true", help="print no table")
    p.set_defaults(func=cmd_allocate)

    c = subparsers.add_parser("check", help="validate an allocation against its instance")
    c.add_argument("instance", metavar="INSTANCE", help="a gcbha.instance/1 file")
    c.add_argument("allocation", metavar="ALLOCATION", help="a gcbha.allocation/1 file")
    c.set_defaults(func=cmd_check)
    register_swarm(subparsers)


def _fail(msg: str) -> int:
    print(msg, file=sys.stderr)
    return 2


def cmd_allocate(args: argparse.Namespace) -> int:
    from gcbha.scenarios.formats import FormatError, load_instance

    from .allocators import AllocConfig, allocate

    try:
        instance = load_instance(args.instance)
        config = AllocConfig(algorithm=args.algorithm, estimator=args.estimator,
                             request_group=args.group, group_bid=args.group_bid,
                             topology=args.topology, seed=args.seed, max_trips=args.max_trips)
        allocation = allocate(instance, config)
    except (FormatError, ValueError) as exc:
        return _fail(str(exc))
    if args.output:
        from .allocation import save_allocation

        save_allocation(allocation, args.output, instance)
    if not args.quiet:
        from .evaluate import evaluate

        show_allocation(allocation, evaluate(instance, allocation), Console())
    return 0


def show_allocation(allocation, evaluation, console: Console) -> None:
    table = Table(title=f"{allocation.algorithm} allocation ({allocation.estimator} estimates)")
    for col in ("agent", "tasks", "route", "predicted length", "score"):
        table.add_column(col, justify="right" if col != "route" else "left")
    for a in allocation.agents:
        if not a.route:
            continue
        route = " ".join(f"{p.kind[0]}{p.task.id}@{p.eta:.0f}" for p in a.route)
        table.add_row(str(a.id), str(len(a.tasks)), route[:60] + ("…" if len(route) > 60 else ""),
                      f"{a.predicted_length:.0f}", f"{a.score:.1f}")
    console.print(table)
    s = allocation.stats
    console.print(f"runtime {s['runtime_s']:.3f} s  rounds {s.get('rounds', 0)}"
                  f"  messages {s.get('messages', 0)}")
    show_evaluation(evaluation, console)


def show_evaluation(ev, console: Console) -> None:
    """The evaluated figures: orders (what a customer placed) and pieces (what a robot carries:
    an order larger than the smallest capacity is split, Alg. 2), and why the rest is missed."""
    console.print(f"score [bold]{ev.score:.1f}[/] (exact re-timing; the allocator predicted "
                  f"{ev.score_predicted:.1f})")
    console.print(f"orders on time {ev.orders_on_time} of {ev.orders}  pieces on time "
                  f"{ev.pieces_on_time} of {ev.pieces} ({ev.pieces_routed} routed, "
                  f"{len(ev.late)} late)")
    reasons = ev.reasons()
    if reasons:
        console.print("orders missed, by reason: " + "; ".join(
            f"{n} {reason}" for reason, n in reasons.most_common()))


def cmd_check(args: argparse.Namespace) -> int:
    from gcbha.scenarios.formats import FormatError, load_instance

    from .allocation import allocation_from_dict, load_allocation_dict
    from .evaluate import evaluate
    from .validate import check_allocation

    try:
        instance = load_instance(args.instance)
        doc = load_allocation_dict(args.allocation, instance, args.instance)
    except (FormatError, ValueError) as exc:
        return _fail(str(exc))
    problems = check_allocation(instance, doc)
    if problems:
        for p in problems:
            print(f"{args.allocation}: {p}", file=sys.stderr)
        return 1
    print(f"{args.allocation}: valid ({sum(len(a['tasks']) for a in doc['agents'])} tasks "
          f"assigned, {len(doc.get('unassigned', []))} unassigned)")
    show_evaluation(evaluate(instance, allocation_from_dict(instance, doc)), Console())
    return 0


# --- the swarm ------------------------------------------------------------------------------
def register_swarm(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("swarm", help="run the robot swarm (in-process, virtual clock)")
    p.add_argument("--agents", type=int, default=50, metavar="N",
                   help="robots of the generated instance")
    p.add_argument("--tasks", type=int, default=100, metavar="M",
                   help="orders of the generated instance")
    p.add_argument("--seed", type=int, default=1,
                   help="seed of the generated instance, the faults and the auction")
    p.add_argument("--instance", metavar="FILE",
                   help="load this gcbha.instance/1 file instead of generating")
    p.add_argument("--algorithm", default="gcbha", choices=("gcbha", "cbga", "cbba"),
                   help="the robots' auction")
    p.add_argument("--group", type=float, default=None, metavar="R",
                   help="request_group of Alg. 3 (default: the instance's)")
    p.add_argument("--loss", type=float, default=None, help="message loss probability")
    p.add_argument("--delay", type=float, default=None, metavar="MS",
                   help="message delay in ms of the swarm clock")
    p.add_argument("--scenario", help="fault scenario: a TOML file or a built-in name "
                   "(lossy-30, partition-heal, crash-3, crash-walking, duplicate-reorder, chaos)")
    p.add_argument("--dead-after", type=float, default=5.0, metavar="T",
                   help="time units of silence before a robot is declared dead")
    p.add_argument("--relay", default="auto", choices=("auto", "on", "off"),
                   help="re-send news adopted from another robot at once: on, off, or auto "
                        "(once states are seen missing; default)")
    p.add_argument("--realtime", action="store_true",
                   help="run on the wall clock instead of the virtual one")
    p.add_argument("--time-unit", type=float, default=0.05, metavar="S",
                   help="seconds of wall clock per time unit with --realtime")
    p.add_argument("--swarm-key", default=None, metavar="KEY",
                   help="sign messages (or GCBHA_SWARM_KEY)")
    p.add_argument("--report", metavar="FILE", help="write gcbha.report/1 here")
    p.add_argument("--quiet", action="store_true", help="no live view and no summary table")
    from .zenoh_cli import add_zenoh_arguments

    add_zenoh_arguments(p)  # --transport zenoh, --router, --agents-per-process, ...
    p.set_defaults(func=cmd_swarm)


def swarm_inputs(args: argparse.Namespace, time_unit: float):
    """The instance, fault scenario and options a `gcbha swarm` command line asks for (both
    transports). Raises FormatError, ScenarioError, FaultConfigError or ValueError."""
    import os

    import numpy as np

    from gcbha.scenarios.formats import load_instance
    from gcbha.scenarios.generate import generate_instance

    from .launcher import SwarmOptions
    from .scenario import Scenario, load_scenario

    if args.instance:
        instance = load_instance(args.instance)
    else:
        instance = generate_instance(np.random.default_rng(args.seed), args.agents, args.tasks)
    ids = [a.id for a in instance.agents]
    scenario = (load_scenario(args.scenario, ids, np.random.default_rng(args.seed))
                if args.scenario else Scenario())
    if args.loss is not None:
        scenario.link["loss"] = args.loss
    if args.delay is not None:
        scenario.link["delay_ms"] = args.delay
    options = SwarmOptions(algorithm=args.algorithm, request_group=args.group,
                           seed=args.seed, dead_after=args.dead_after, time_unit=time_unit,
                           time_limit=getattr(args, "time_limit", None), relay=args.relay,
                           swarm_key=args.swarm_key or os.environ.get("GCBHA_SWARM_KEY"))
    return instance, scenario, options


def cmd_swarm(args: argparse.Namespace) -> int:
    if getattr(args, "transport", "memory") == "zenoh":
        from .zenoh_cli import run_zenoh

        return run_zenoh(args)

    from rich.live import Live

    from gcbha.scenarios.formats import FormatError
    from gcbha.transport.clock import run_realtime, run_virtual
    from gcbha.transport.faults import FaultConfigError

    from .scenario import ScenarioError
    from .swarm import run_inprocess

    try:
        instance, scenario, options = swarm_inputs(
            args, args.time_unit if args.realtime else 1.0)
        run = run_realtime if args.realtime else run_virtual
        console = Console(stderr=True)
        if args.quiet:
            facts, _ = run(run_inprocess(instance, options, scenario))
        else:
            with Live(console=console, refresh_per_second=8) as live:
                facts, _ = run(run_inprocess(instance, options, scenario,
                                             lambda p: live.update(progress_line(p))))
    except (FormatError, ScenarioError, FaultConfigError, ValueError) as exc:
        return _fail(str(exc))
    finish_swarm(args, instance, facts, scenario.name)
    return 0


def progress_line(p: dict) -> str:
    """One line of a swarm's progress for the live view (both transports)."""
    if "joining" in p:
        return f"waiting for processes: {p['joining']}/{p['expected']} joined"
    return (f"t={p['t']:7.1f}  robots {p['robots']} ({p['executing']} executing)  tasks "
            f"committed {p['committed']}/{p['tasks']}  delivered {p['delivered']}  "
            f"messages {p['sent']} sent, {p['lost']} lost")


def finish_swarm(args: argparse.Namespace, instance, facts, scenario_name: str) -> dict:
    """The end of a swarm run on either transport: the report, written atomically when
    `--report` asks for it, and the summary table unless `--quiet`."""
    from gcbha.scenarios.files import write_json_atomic

    from .report import build_report

    report = build_report(instance, facts, args.algorithm, scenario_name)
    if args.report:
        write_json_atomic(args.report, report)
    if not args.quiet:
        show_report(report, Console())
    return report


def show_report(report: dict, console: Console) -> None:
    ex, st = report["execution"], report["stats"]
    views = report["final_views"]
    agree = all(v["winners"] == views[0]["winners"] for v in views) if views else True
    table = Table(title=f"swarm run: {report['algorithm']}, scenario {report['scenario']}")
    table.add_column("figure")
    table.add_column("value", justify="right")
    rows = [
        ("tasks delivered", len(ex["delivered"])),
        ("tasks missed", len(ex["missed"])),
        ("tasks open", len(ex["open"])),
        ("delivered twice", len(report["duplicates"])),
        ("total score (Eq. 9, actual times)", f"{st['total_score']:.1f}"),
        ("path length predicted / actual", f"{ex['predicted_length']:.0f} / "
                                           f"{ex['actual_length']}"),
        ("conflicts", st["conflicts"]),
        ("live robots agree", "yes" if agree else "NO"),
        ("first consensus at (time units)", st["consensus_at"]),
        ("messages sent / delivered / lost", f"{st['sent']} / {st['delivered']} / {st['lost']}"),
        ("dropped as malformed", sum(st["dropped"].values())),
        ("swarm time / wall time", f"{st['end_time']:.1f} / {st['wall_s']:.1f} s"),
    ]
    for k, v in rows:
        table.add_row(k, str(v))
    console.print(table)
