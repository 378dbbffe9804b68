"""The swarm's subcommands: `gcbha swarm` (in one process, or `--transport zenoh` as OS
processes), `gcbha agent` and `gcbha planner` (processes of a Zenoh swarm).

One machine (the launcher starts everything, an embedded router included)::

    gcbha-swarm --agents 10 --tasks 20 --transport zenoh --time-unit 0.05 --report r.json

By default robots get one process each while there are at most 4 processes per core, and
are grouped beyond (`--agents-per-process auto`; 50 robots on 2 cores: 8 processes of 7);
`--agents-per-process 1` forces one each. Robots mesh as Zenoh peers up to 16 processes per
core and go through the router as clients beyond (`--zenoh-mode auto`): a mesh's links grow
with the square of its processes.

Several machines (docs/deployment.md has the whole recipe). Every process needs the same instance file, the same swarm name, time
unit, seed and algorithm flags, the same swarm key (`GCBHA_SWARM_KEY`), and clocks in step
(NTP: time zero is a Unix time)::

    # machine A: a router reachable from the others (see transport/zenoh.py for TLS/ACL)
    gcbha router --host 0.0.0.0 --port 7447
    # machine B: robots 3, 4 and 5 in one process; machine C: the planner
    gcbha agent --ids 3,4,5 --router tcp/A:7447 --instance inst.json --time-unit 0.2 \\
        --listen tcp/0.0.0.0:0 ...     (peer mode listens on loopback unless told)
    gcbha planner --router tcp/A:7447 --instance inst.json
    # machine A: the launcher starts the other robots, waits for 3, 4, 5 and the planner
    gcbha-swarm --instance inst.json --transport zenoh --router tcp/A:7447 \\
        --external-agents 3,4,5 --external-planner --time-unit 0.2

Each hand-started process prints `READY ...` once it has joined and exits when the launcher
publishes `stop` (or on SIGTERM/Ctrl-C). Across machines use `--mode client` for robots
behind NAT (every message then crosses the router), or give peers reachable `--listen`
endpoints.
"""
from __future__ import annotations

import argparse
import functools
import signal
import sys

from gcbha import flags
from gcbha.agents.options import values
from gcbha.flags import Pointless

from gcbha.transport.radio import Radio, RadioError

from .options import Fleet, SwarmOptions, ZenohMode
from .schema import Role, add_flags, from_args

AGENTS, TASKS = 50, 100  # a generated instance's fleet and orders, unless told
ZENOH_ONLY = ("--router", "--agents-per-process", "--zenoh-mode", "--external-agents",
              "--external-planner", "--run-dir", "--startup-timeout")


def register(subparsers: argparse._SubParsersAction) -> None:
    """`gcbha swarm`, `gcbha agent` and `gcbha planner` (`gcbha router`: transport/router.py)."""
    from .process import add_process_arguments

    register_swarm(subparsers)
    a = subparsers.add_parser("agent", help="run robots of a Zenoh swarm in this process")
    a.add_argument("--id", type=flags.ROBOT_ID, action="append",
                   help="a robot id (repeatable)")
    a.add_argument("--ids", type=flags.ids, action="append", metavar="I,J,...",
                   help="robot ids")
    a.add_argument("--inc", type=flags.COUNT, default=0,
                   help="incarnation (a restart: one more)")
    a.add_argument("--pos", type=flags.position, action="append", metavar="ID:X,Y",
                   help="where a restarted robot stands (default: its start)")
    add_process_arguments(a)
    a.set_defaults(func=agent_main)
    p = subparsers.add_parser("planner", help="serve path requests of a Zenoh swarm")
    add_process_arguments(p)
    p.set_defaults(func=planner_main)


def add_zenoh_arguments(p: argparse.ArgumentParser) -> None:
    """The `gcbha swarm` flags of the multi-process swarm."""
    p.add_argument("--transport", default=Fleet.MEMORY.value, choices=values(Fleet),
                   help="memory: one process, virtual clock; zenoh: OS processes through a "
                        "router, on the wall clock")
    p.add_argument("--router", default=None, metavar="tcp/HOST:PORT", type=flags.endpoint,
                   help="an existing Zenoh router (default: start one in the launcher)")
    p.add_argument("--agents-per-process", type=flags.per_process, default=None,
                   metavar="K|auto",
                   help="robots per process (default auto: one each up to 4 processes per "
                        "core, else grouped to about that many processes)")
    p.add_argument("--zenoh-mode", default=None, choices=values(ZenohMode),
                   help="robots mesh as peers (survives a router restart) or go through the "
                        "router as clients (cheaper with many processes); auto (default): "
                        "peers up to 16 processes per core, clients beyond")
    p.add_argument("--external-agents", type=flags.ids, default=None, metavar="I,J",
                   help="robots started by hand (gcbha agent), not by the launcher")
    p.add_argument("--external-planner", action="store_true",
                   help="the planner is started by hand (gcbha planner)")
    p.add_argument("--run-dir", default=None, type=flags.output_dir,
                   help="instance, faults and process logs, kept (default: a temporary "
                        "folder, removed after the run)")
    p.add_argument("--startup-timeout", type=flags.SECONDS, default=None, metavar="S",
                   help="wall seconds for every process to join (default 120)")


def add_web_arguments(p: argparse.ArgumentParser) -> None:
    """`--web`: watch the run in a browser (gcbha.web), with its rules."""
    p.add_argument("--web", type=flags.host_port, default=None, metavar="[HOST:]PORT",
                   help="serve a live view of the run on this port (host 127.0.0.1 unless "
                        "given; with --swarm-key its URL carries a token)")
    p.add_argument("--web-speed", type=flags.web_speed, default=None, metavar="S|max",
                   help="with --web on the virtual clock: time units per wall second it "
                        "starts at (default 10; the page's speed and pause change it)")
    flags.pointless(p, Pointless(("--web-speed",), "only with --web", lambda a: a.web is None),
                    Pointless(("--web-speed",), "only on the virtual clock (not with "
                                                "--realtime or --transport zenoh)",
                              lambda a: a.realtime or a.transport == "zenoh"))


def register_swarm(subparsers: argparse._SubParsersAction) -> None:
    """`gcbha swarm`."""
    p = subparsers.add_parser("swarm", help="run the robot swarm (in-process or over Zenoh)")
    p.add_argument("--agents", type=flags.AGENTS, default=None,
                   help=f"robots of a generated instance (default {AGENTS})")
    p.add_argument("--tasks", type=flags.TASKS, default=None,
                   help=f"orders of a generated instance (default {TASKS})")
    p.add_argument("--instance", help="load this gcbha.instance/1 file instead of generating")
    add_flags(p, SwarmOptions, Role.LAUNCHER)
    p.add_argument("--loss", type=flags.SHARE, default=None, help="message loss probability")
    p.add_argument("--delay", type=flags.DELAY_MS, default=None, metavar="MS",
                   help="message delay in thousandths of a time unit")
    p.add_argument("--radio", type=flags.parsed_by(lambda t: str(Radio.parse(t)), RadioError),
                   default=None,
                   metavar="full|range:R[,shelves[:K]]",
                   help="who hears whom: everyone (full, the default), robots within R "
                        "cells, and with shelves only in line of sight (at most K shelf "
                        "cells between them); over a scenario's own radio")
    p.add_argument("--scenario", help="fault scenario: a TOML file or a built-in name "
                   "(lossy-30, partition-heal, partition-long, crash-3, crash-walking, "
                   "duplicate-reorder, chaos)")
    p.add_argument("--realtime", action="store_true",
                   help="in one process, run on the wall clock instead of the virtual one")
    p.add_argument("--arrivals", type=flags.arrivals, default=None, metavar="poisson:RATE",
                   help="orders arrive at Poisson times, RATE per time unit (seeded by "
                        "--seed; implies --online): each generated window moves to its "
                        "arrival")
    p.add_argument("--horizon", type=flags.TIME, default=None, metavar="T",
                   help="with --arrivals: orders arriving after T time units are left out "
                        "(--tasks orders are drawn)")
    p.add_argument("--report", type=flags.output_file,
                   help="write gcbha.report/1 here (it holds its instance)")
    p.add_argument("--save-instance", metavar="FILE", default=None, type=flags.output_file,
                   help="write the instance the run uses (gcbha.instance/1) here")
    p.add_argument("--quiet", action="store_true",
                   help="no live view; the outcome in one line instead of the table")
    p.add_argument("--json", action="store_true",
                   help="no live view; the outcome as JSON on stdout instead of the table")
    add_zenoh_arguments(p)
    add_web_arguments(p)
    flags.pointless(p, Pointless(ZENOH_ONLY, "only with --transport zenoh",
                          lambda a: a.transport != Fleet.ZENOH),
                Pointless(("--realtime",), "not with --transport zenoh (always on the wall "
                                           "clock)", lambda a: a.transport == Fleet.ZENOH),
                Pointless(("--agents", "--tasks"), "not with --instance (the instance has its "
                                                   "own fleet and orders)",
                          lambda a: a.instance is not None),
                Pointless(("--horizon",), "only with --arrivals (the orders' own times apply)",
                          lambda a: a.arrivals is None))
    p.set_defaults(func=cmd_swarm)


def swarm_inputs(args: argparse.Namespace):
    """The instance, fault scenario and options a `gcbha swarm` command line asks for (both
    transports). Raises FormatError, ScenarioError, FaultConfigError or ValueError."""
    import os

    import numpy as np

    from gcbha.scenarios.formats import load_instance
    from gcbha.scenarios.generate import seeded_instance

    from .arrivals import poisson_arrivals
    from .run import check_instance
    from .scenario import Scenario, load_scenario

    if args.instance:
        instance = load_instance(args.instance)
    else:
        instance = seeded_instance(args.seed, AGENTS if args.agents is None else args.agents,
                                   TASKS if args.tasks is None else args.tasks)
    if args.arrivals:
        instance = poisson_arrivals(instance, args.arrivals,
                                    np.random.default_rng([args.seed, 29]), args.horizon)
    ids = [a.id for a in instance.agents]
    scenario = (load_scenario(args.scenario, ids, np.random.default_rng(args.seed))
                if args.scenario else Scenario())
    if args.loss is not None:
        scenario.link["loss"] = args.loss
    if args.delay is not None:
        scenario.link["delay_ms"] = args.delay
    if args.radio is not None:
        scenario.link["radio"] = args.radio
    wall = args.realtime or args.transport == Fleet.ZENOH
    given = from_args(SwarmOptions, args, Role.LAUNCHER)
    options = SwarmOptions(**{**given, "time_unit": args.time_unit if wall else 1.0,
                              "online": args.online or bool(args.arrivals),
                              "swarm_key": args.swarm_key or os.environ.get("GCBHA_SWARM_KEY")})
    check_instance(instance, args.instance or "the generated instance")
    options.distance(instance)  # an estimator that cannot apply: refused before the run
    return instance, scenario, options


def cmd_swarm(args: argparse.Namespace) -> int:
    """`gcbha swarm`: one run of either fleet, then the report and the summary."""
    from rich.console import Console  # here: a robot process (`agent`) needs no rich
    from rich.live import Live

    from gcbha.scenarios.formats import FormatError
    from gcbha.transport.clock import run_realtime, run_virtual
    from gcbha.transport.faults import FaultConfigError

    from .options import ZenohOptions
    from .outcome import live_robots_agree
    from .process import collect_less
    from .scenario import ScenarioError
    from .zenoh_fleet import SwarmStartError

    err = Console(stderr=True)
    web = None

    def say(line: str) -> None:  # a death, the moment it is known
        err.print(line, style="bold red", markup=False, highlight=False)

    try:
        instance, scenario, options = swarm_inputs(args)
        if args.save_instance:
            from gcbha.scenarios.formats import save_instance

            save_instance(instance, args.save_instance)
        virtual = args.transport != Fleet.ZENOH and not args.realtime
        if args.web is not None:
            from gcbha.web.attach import live_view

            web = live_view(instance, options, args.web, virtual, args.web_speed)
            err.print(f"web view: {web.server.url}", markup=False, highlight=False)
        watch = web.source if web is not None else None
        if args.transport == Fleet.ZENOH:
            from .zenoh_fleet import run_zenoh_swarm

            given = {k: v for k, v in (("mode", args.zenoh_mode),
                                       ("startup_timeout", args.startup_timeout)) if v}
            zopts = ZenohOptions(router=args.router, agents_per_process=args.agents_per_process,
                                 external=tuple(args.external_agents or ()),
                                 external_planner=args.external_planner, run_dir=args.run_dir,
                                 **given)
            loop_run = run_realtime

            def start(progress):
                return run_zenoh_swarm(instance, options, scenario, zopts, progress, say,
                                       watch)
        else:
            from .memory_fleet import run_inprocess

            loop_run = run_realtime if args.realtime else run_virtual
            if web is not None and web.pace is not None:
                loop_run = functools.partial(run_virtual, pace=web.pace)

            def start(progress):
                return run_inprocess(instance, options, scenario, progress, say, watch)
        collect_less()
        if args.quiet or args.json:
            facts, extra = loop_run(start(None))
        else:
            with Live(console=err, refresh_per_second=4) as live:
                facts, extra = loop_run(start(lambda p: live.update(progress_line(p))))
    except (FormatError, ScenarioError, FaultConfigError, ValueError, SwarmStartError,
            OSError) as exc:  # (a web view that cannot listen is an OSError)
        return _fail(str(exc))
    finally:
        if web is not None:
            note = web.close()
            if note:
                err.print(note, markup=False, highlight=False)
    report = finish_swarm(args, instance, facts, scenario.name)
    if report["interrupted"]:  # (said when the signal came)
        return 128 + int(getattr(signal, report["interrupted"]))
    lag = report["stats"].get("loop_lag")
    if lag and not lag["kept_up"]:
        err.print(f"the machine did not keep up: the event loops the robots run on woke more "
                  f"than half a tick ({lag['late_s']:.3f} s) late in {lag['late_share']:.1%} "
                  f"of {lag['samples']} samples, up to {lag['worst_s']:.2f} s; robots moved "
                  "later than their plans, and the figures that depend on timing (on time, "
                  "conflicts, first consensus) are not the protocol's own (try a larger "
                  "--time-unit)", style="bold yellow", markup=False)
    if args.transport == Fleet.ZENOH and extra.get("kept_logs"):
        err.print(f"process logs: {extra['run_dir']}")
    if report["deaths"]:
        err.print(f"the run went wrong: {len(report['deaths'])} of the swarm's actors died "
                  "(see above and the report's deaths)", style="bold red", markup=False)
        return 3
    if report["stats"]["conflicts"]:
        err.print(f"the run went wrong: {report['stats']['conflicts']} pairs of robots "
                  "collided in the moves they executed (the report's plan)", style="bold red",
                  markup=False)
        return 3
    if not live_robots_agree(report):
        cut = report["cut_off"]
        why = (f"robot {', '.join(map(str, cut))} still cut off from the rest, which believed "
               "it dead: a partition or a stalled link outlasted dead-after" if cut else
               "the auction had not converged: a time limit cut it short, or a partition "
               "never healed")
        err.print("the run went wrong: the live robots still disagree on the winners at its "
                  f"end, t={report['stats']['end_time']:.1f} ({why})",
                  style="bold red", markup=False)
        return 3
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
    `--report` asks for it, and the outcome: a table, one line (`--quiet`) or JSON on
    stdout (`--json`)."""
    import json

    from gcbha.scenarios.output import write_json

    from .outcome import one_line, rows, summarize
    from .report import build_report

    report = build_report(instance, facts, args.algorithm, scenario_name)
    if args.report:
        write_json(args.report, report)
    summary = summarize(report)
    if args.json:
        print(json.dumps(summary, indent=2))
    elif args.quiet:
        print(one_line(summary))
    else:
        from rich.console import Console
        from rich.table import Table

        table = Table(title=f"swarm run: {summary['algorithm']}, scenario "
                            f"{summary['scenario']}, orders {summary['mode']}")
        table.add_column("figure")
        table.add_column("value", justify="right")
        for k, v in rows(summary):
            table.add_row(k, v)
        Console().print(table)
    return report


def agent_main(args: argparse.Namespace) -> int:
    """`gcbha agent`: run robots `--id`/`--ids` of the swarm until stopped."""
    import logging

    from gcbha.scenarios.formats import load_instance

    from .process import (RobotSpec, SessionError, config_from_args, diagnostics, ready_line,
                          run_main)
    from .robots import run_robots

    ids = [i for part in (args.ids or []) for i in part] + list(args.id or [])
    if not ids:
        return _fail("gcbha agent: give --id I or --ids I,J,...")
    positions = dict(args.pos or [])
    try:
        cfg = config_from_args(args)
        if not cfg.options.swarm_key:
            return _fail("gcbha agent: no swarm key: give the launcher's, --swarm-key or "
                         "GCBHA_SWARM_KEY")
        known = {a.id for a in load_instance(cfg.instance).agents}
    except ValueError as exc:  # the instance, the scenario or the faults file
        return _fail(f"gcbha agent: {exc}")
    bad = [i for i in ids if i not in known]
    if bad:
        return _fail(f"gcbha agent: {cfg.instance}: no robot {bad[0]}")
    specs = [RobotSpec(i, args.inc, positions.get(i)) for i in dict.fromkeys(ids)]
    logging.basicConfig(level=logging.WARNING, format=f"robots {ids}: %(message)s")
    diagnostics()
    say = ready_line("robots " + ",".join(map(str, ids)))
    try:
        out = run_main(lambda: run_robots(cfg, specs, say), "robots-" + "-".join(map(str, ids)))
    except SessionError as exc:
        print(f"gcbha agent: {exc}", file=sys.stderr)
        return 1
    return 1 if out and out.get("died") else 0


def planner_main(args: argparse.Namespace) -> int:
    """`gcbha planner`: serve the swarm's `plan` requests until stopped."""
    import logging

    from gcbha.scenarios.formats import load_instance

    from .process import SessionError, config_from_args, diagnostics, ready_line, run_main
    from .service import run_planner

    try:
        cfg = config_from_args(args)
        if not cfg.options.swarm_key:
            return _fail("gcbha planner: no swarm key: give the launcher's, --swarm-key or "
                         "GCBHA_SWARM_KEY")
        load_instance(cfg.instance)  # refused here, before the session opens
    except ValueError as exc:  # the instance, the scenario or the faults file
        return _fail(f"gcbha planner: {exc}")
    logging.basicConfig(level=logging.WARNING, format="planner: %(message)s")
    diagnostics()
    try:
        run_main(lambda: run_planner(cfg, ready_line("planner")), "planner")
    except SessionError as exc:
        print(f"gcbha planner: {exc}", file=sys.stderr)
        return 1
    return 0


def _fail(msg: str) -> int:
    print(msg, file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    """`python -m gcbha.swarm.cli {swarm,agent,planner} ...` (what the launcher spawns)."""
    parser = flags.Parser(prog="gcbha")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
