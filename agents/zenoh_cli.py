"""Subcommands of the multi-process swarm: `gcbha agent`, `gcbha planner`, and `run_zenoh`,
which `gcbha swarm --transport zenoh` calls.

One machine (the launcher starts everything, an embedded router included)::

    gcbha-swarm --agents 10 --tasks 20 --transport zenoh --time-unit 0.05 --report r.json

By default robots get one process each while there are at most 4 processes per core, and
are grouped beyond (`--agents-per-process auto`; 50 robots on 2 cores: 8 processes of 7,
bench/zenoh_swarm.py); `--agents-per-process 1` forces one each. Robots mesh as Zenoh peers
up to 16 processes per core and go through the router as clients beyond (`--zenoh-mode
auto`): a mesh has N² links, and 51 peers on 2 cores did not reach consensus.

Several machines. Every process needs the same instance file, the same swarm name, time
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
import sys


def register(subparsers: argparse._SubParsersAction) -> None:
    """`gcbha agent` and `gcbha planner` (the swarm flags are added by `add_zenoh_arguments`)."""
    from .process import add_process_arguments, agent_main, planner_main

    a = subparsers.add_parser("agent", help="run robots of a Zenoh swarm in this process")
    a.add_argument("--id", type=int, action="append", help="a robot id (repeatable)")
    a.add_argument("--ids", action="append", metavar="I,J,...", help="robot ids")
    a.add_argument("--inc", type=int, default=0, help="incarnation (a restart: one more)")
    a.add_argument("--pos", action="append", metavar="ID:X,Y",
                   help="where a restarted robot stands (default: its start)")
    add_process_arguments(a)
    a.set_defaults(func=agent_main)
    p = subparsers.add_parser("planner", help="serve path requests of a Zenoh swarm")
    add_process_arguments(p)
    p.set_defaults(func=planner_main)


def _ids(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(i) for i in text.split(",") if i.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected ids like 3,4,5") from None


def _per_process(text: str) -> int | None:
    if text == "auto":
        return None
    try:
        k = int(text)
    except ValueError:
        k = 0
    if k < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number >= 1 or auto")
    return k


def add_zenoh_arguments(p: argparse.ArgumentParser) -> None:
    """The `gcbha swarm` flags of the multi-process swarm (skips flags already defined)."""
    have = set(p._option_string_actions)  # noqa: SLF001 - argparse has no public query

    def add(flag: str, **kw) -> None:
        if flag not in have:
            p.add_argument(flag, **kw)

    add("--transport", default="memory", choices=("memory", "zenoh"),
        help="memory: one process, virtual clock; zenoh: OS processes through a router")
    add("--router", default=None, metavar="tcp/HOST:PORT",
        help="an existing Zenoh router (default: start one in the launcher)")
    add("--agents-per-process", type=_per_process, default=None, metavar="K|auto",
        help="robots per process (default auto: one each up to 4 processes per core, "
             "else grouped to about that many processes)")
    add("--time-unit", type=float, default=0.05, metavar="S",
        help="wall seconds per time unit over Zenoh")
    add("--zenoh-mode", default="auto", choices=("auto", "peer", "client"),
        help="robots mesh as peers (survives a router restart) or go through the router "
             "as clients (cheaper with many processes); default auto: peers up to 16 "
             "processes per core, clients beyond")
    add("--time-limit", type=float, default=None, metavar="T",
        help="stop after this many time units (default: the last deadline + 10)")
    add("--external-agents", type=_ids, default=(), metavar="I,J",
        help="robots started by hand (gcbha agent), not by the launcher")
    add("--external-planner", action="store_true", help="the planner is started by hand")
    add("--run-dir", default=None, metavar="DIR",
        help="instance, faults and process logs (default: a temp dir)")
    add("--startup-timeout", type=float, default=120.0, metavar="S",
        help="give up when the processes have not all joined after S wall seconds")


def run_zenoh(args: argparse.Namespace) -> int:
    """`gcbha swarm --transport zenoh`: the multi-process swarm, then the same report and
    summary as the in-process swarm. Reads the `gcbha swarm` flags and `add_zenoh_arguments`'."""
    from rich.console import Console
    from rich.live import Live

    from gcbha.scenarios.formats import FormatError
    from gcbha.transport.clock import run_realtime
    from gcbha.transport.faults import FaultConfigError

    from .cli import finish_swarm, progress_line, swarm_inputs
    from .scenario import ScenarioError
    from .zenoh_swarm import SwarmStartError, ZenohOptions, run_zenoh_swarm

    def fail(msg: str) -> int:
        print(msg, file=sys.stderr)
        return 2

    try:
        instance, scenario, options = swarm_inputs(args, args.time_unit)
        zopts = ZenohOptions(router=args.router, agents_per_process=args.agents_per_process,
                             mode=args.zenoh_mode, external=tuple(args.external_agents),
                             external_planner=args.external_planner, run_dir=args.run_dir,
                             startup_timeout=args.startup_timeout)
        console = Console(stderr=True)
        if args.quiet:
            facts, extra = run_realtime(run_zenoh_swarm(instance, options, scenario, zopts))
        else:
            with Live(console=console, refresh_per_second=4) as live:
                facts, extra = run_realtime(run_zenoh_swarm(
                    instance, options, scenario, zopts, lambda p: live.update(progress_line(p))))
    except (FormatError, ScenarioError, FaultConfigError, ValueError, SwarmStartError) as exc:
        return fail(str(exc))
    finish_swarm(args, instance, facts, scenario.name)
    if not args.quiet:
        Console(stderr=True).print(f"process logs: {extra['run_dir']}")
    return 130 if extra.get("interrupted") else 0


def build_parser() -> argparse.ArgumentParser:
    """`python -m gcbha.agents.zenoh_cli {agent,planner,swarm}` (what the launcher spawns,
    and a `swarm` with --transport zenoh until `gcbha swarm` has it)."""
    from .cli import register_swarm

    parser = argparse.ArgumentParser(prog="gcbha-zenoh")
    sub = parser.add_subparsers(dest="command", required=True)
    register(sub)
    register_swarm(sub)
    swarm = sub.choices["swarm"]
    add_zenoh_arguments(swarm)
    default = swarm.get_default("func")
    swarm.set_defaults(func=lambda a: run_zenoh(a) if a.transport == "zenoh" else default(a))
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
