"""`gcbha instance` (generate a Table III instance) and `gcbha show` (look at one)."""
from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from gcbha import flags

from .formats import (FormatError, describe_generator, fingerprint, instance_from_dict,
                      instance_to_dict, load_instance, save_instance)
from .generate import (GENERAL_REQUEST, LARGE, LARGE_REQUEST, SMALL, VALUE_PER_REQUEST,
                       AgentType, generate_instance)
from .grid import GridMap, MapFormatError
from .model import Instance


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("instance", help="generate a Table III instance (gcbha.instance/1)",
                              description="Generate a random instance with the paper's Table III "
                                          "parameters and write it as gcbha.instance/1.")
    p.add_argument("--seed", type=flags.SEED, required=True,
                   help="random seed (same seed, same file)")
    p.add_argument("--agents", type=flags.AGENTS, required=True, metavar="N", help="fleet size")
    p.add_argument("--tasks", type=flags.TASKS, required=True, metavar="M",
                   help="orders (a large one is later split into pieces)")
    p.add_argument("--map", default="warehouse", metavar="warehouse|FILE.map",
                   help="the default 80x80 warehouse, or a MovingAI .map file")
    p.add_argument("--no-capacity", action="store_true",
                   help="ignore capacities: every task is worth 100")
    p.add_argument("--large-agents", type=flags.SHARE, default=0.1, metavar="SHARE",
                   help="share of large agents (2x2, faster, bigger capacity)")
    p.add_argument("--large-tasks", type=flags.SHARE, default=0.1, metavar="SHARE",
                   help="share of orders larger than any capacity")
    p.add_argument("--special", type=flags.SHARE, default=0.1, metavar="SHARE",
                   help="share of special-cargo orders (large agents only)")
    p.add_argument("--lambda", dest="lam", type=flags.LAMBDA, default=0.1, metavar="L",
                   help="time discount of Eq. 9's value, in (0, 1]")
    p.add_argument("--request-group", type=flags.REQUEST, default=50.0, metavar="R",
                   help="request of a group of small orders (Alg. 3)")
    t = p.add_argument_group("Table III figures (defaults are the paper's)")
    t.add_argument("--small-speed", type=flags.SPEED, default=SMALL.speed, metavar="CELLS",
                   help="cells per time unit of a small agent")
    t.add_argument("--small-capacity", type=flags.CAPACITY, default=SMALL.capacity, metavar="C",
                   help="request a small agent carries at once")
    t.add_argument("--large-speed", type=flags.SPEED, default=LARGE.speed, metavar="CELLS",
                   help="cells per time unit of a large agent")
    t.add_argument("--large-capacity", type=flags.CAPACITY, default=LARGE.capacity, metavar="C",
                   help="request a large agent carries at once")
    t.add_argument("--large-size", type=flags.SIZE, default=LARGE.size, metavar="K",
                   help="footprint side of a large agent (KxK cells)")
    t.add_argument("--general-request", type=flags.REQUEST_UNITS, nargs=2, default=GENERAL_REQUEST,
                   metavar=("LO", "HI"), help="requests of ordinary orders: an inclusive range")
    t.add_argument("--large-request", type=flags.REQUEST_UNITS, nargs=2, default=LARGE_REQUEST,
                   metavar=("LO", "HI"), help="requests of large orders: an inclusive range")
    t.add_argument("--value-per-request", type=flags.VALUE, default=VALUE_PER_REQUEST, metavar="V",
                   help="an order's value per unit of request")
    t.add_argument("--release", type=flags.SHARE, default=0.5,
                   help="t_start is drawn from the first RELEASE share of the horizon")
    t.add_argument("--slack", type=flags.SHARE, default=0.5,
                   help="extra window time, up to SLACK × horizon")
    p.add_argument("-o", "--output", required=True, metavar="FILE", type=flags.output_file,
                   help="write the instance (gcbha.instance/1 JSON) here")
    p.set_defaults(func=cmd_instance)

    s = subparsers.add_parser("show", help="print an instance: map, agents and tasks",
                              description="Print an instance's map (A small agent, B large "
                                          "agent, p pickup, d delivery) and its agents and tasks.")
    s.add_argument("instance", metavar="INSTANCE", help="a gcbha.instance/1 file")
    s.add_argument("--no-map", action="store_true", help="only the tables")
    s.set_defaults(func=cmd_show)


def _fail(message: str) -> int:
    print(message.splitlines()[0] if message else "error", file=sys.stderr)
    return 2


def cmd_instance(args: argparse.Namespace) -> int:
    grid = None
    if args.map != "warehouse":
        try:
            grid = GridMap.read_movingai(args.map)
        except MapFormatError as exc:
            return _fail(str(exc))
    try:
        instance = generate_instance(
            np.random.default_rng(args.seed), args.agents, args.tasks, grid=grid,
            capacity=not args.no_capacity, large_agent_share=args.large_agents,
            large_task_share=args.large_tasks, special_share=args.special, lam=args.lam,
            request_group=args.request_group, release=args.release, slack=args.slack,
            small=AgentType(args.small_speed, args.small_capacity, 1, SMALL.cargo),
            large=AgentType(args.large_speed, args.large_capacity, args.large_size, LARGE.cargo),
            general_request=tuple(args.general_request), large_request=tuple(args.large_request),
            value_per_request=args.value_per_request)
    except ValueError as exc:
        return _fail(f"instance: {exc}")
    instance.generator = {**(instance.generator or {}), "seed": args.seed, "map": args.map}
    try:  # what is written must read back: the bounds of every input file hold for it too
        instance_from_dict(instance_to_dict(instance), "instance")
    except FormatError as exc:
        return _fail(str(exc))
    try:
        save_instance(instance, args.output)
    except OSError as exc:  # (an OutputError says the path and why)
        return _fail(str(exc))
    console = Console()
    console.print(f"wrote [bold]{escape(args.output)}[/] (gcbha.instance/1, seed {args.seed}, "
                  f"fingerprint {fingerprint(instance)[:12]})")
    _summary(console, instance)
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    try:
        instance = load_instance(args.instance)
    except FormatError as exc:
        return _fail(str(exc))
    console = Console()
    console.print(f"[bold]{escape(Path(args.instance).name)}[/]  fingerprint "
                  f"{fingerprint(instance)[:12]}{escape(describe_generator(instance.generator))}",
                  highlight=False)
    _summary(console, instance)
    if not args.no_map:
        console.print(render_map(instance), markup=False, highlight=False, soft_wrap=True)
    agents = Table(title="agents")
    for col in ("id", "pos", "size", "speed", "capacity", "cargo"):
        agents.add_column(col, justify="right" if col != "cargo" else "left")
    for a in instance.agents:
        agents.add_row(str(a.id), f"{a.pos[0]},{a.pos[1]}", f"{a.size}x{a.size}", str(a.speed),
                       f"{a.capacity:g}", ", ".join(a.cargo))
    console.print(agents)
    tasks = Table(title="tasks")
    for col in ("id", "pickup", "delivery", "t_start", "t_end", "request", "cargo", "value",
                "parent"):
        tasks.add_column(col, justify="left" if col == "cargo" else "right")
    for t in instance.tasks:
        tasks.add_row(str(t.id), f"{t.pickup[0]},{t.pickup[1]}",
                      f"{t.delivery[0]},{t.delivery[1]}", f"{t.t_start:g}", f"{t.t_end:g}",
                      f"{t.request:g}", t.cargo, f"{t.value:g}",
                      "" if t.parent is None else str(t.parent))
    console.print(tasks)
    return 0


def render_map(instance: Instance) -> str:
    """ASCII map: `A` small agent, `B` large agent's footprint, `p` pickup, `d` delivery,
    `*` a cell that is both (agents drawn last, so they stay visible)."""
    marks: dict[tuple[int, int], str] = {}
    for t in instance.tasks:
        for cell, ch in ((t.pickup, "p"), (t.delivery, "d")):
            marks[cell] = "*" if marks.get(cell, ch) != ch else ch
    for a in instance.agents:
        for dy in range(a.size):
            for dx in range(a.size):
                marks[(a.pos[0] + dx, a.pos[1] + dy)] = "A" if a.size == 1 else "B"
    return instance.grid.ascii(marks)


def _summary(console: Console, instance: Instance) -> None:
    grid = instance.grid
    sizes = Counter(a.size for a in instance.agents)
    cargo = Counter(t.cargo for t in instance.tasks)
    capacities = [a.capacity for a in instance.agents]
    large = sum(1 for t in instance.tasks if capacities and t.request > max(capacities))
    where = "warehouse layout" if instance.layout is not None else "no shelf layout"
    ends = [t.t_end for t in instance.tasks]
    console.print(
        f"map {grid.width}x{grid.height} ({where}), "
        f"{len(instance.agents)} agents ("
        + ", ".join(f"{n} of {k}x{k}" for k, n in sorted(sizes.items())) + "), "
        f"{len(instance.tasks)} tasks ("
        + ", ".join(f"{n} {c}" for c, n in sorted(cargo.items()))
        + f", {large} larger than any capacity), "
        f"last deadline {max(ends, default=0):g}, lambda {instance.params.lam:g}, "
        f"request group {instance.params.request_group:g}, "
        f"capacity {'on' if instance.params.capacity else 'off'}",
        highlight=False)
