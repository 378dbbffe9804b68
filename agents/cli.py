"""Subcommands of the allocation domain: `gcbha allocate` and `gcbha check`."""
from __future__ import annotations

import argparse
import sys

from rich.console import Console
from rich.table import Table


def register(subparsers: argparse._SubParsersAction) -> None:
    from .allocators import ALGORITHMS

    p = subparsers.add_parser("allocate", help="allocate an instance's tasks (gcbha.allocation/1)")
    p.add_argument("instance")
    p.add_argument("--algorithm", default="gcbha", choices=sorted(ALGORITHMS))
    p.add_argument("--group", type=float, default=None, metavar="R",
                   help="request_group of Alg. 3 (default: the instance's, 50)")
    p.add_argument("--group-bid", default="virtual", choices=("virtual", "route"),
                   help="score a group as its virtual task (paper) or as its members' route")
    p.add_argument("--estimator", default=None, choices=("euclid", "manhattan", "eq8", "exact"),
                   help="distance estimator (default: the algorithm's own)")
    p.add_argument("--topology", default="full",
                   help="communication graph: full, ring, line, geometric:R, dynamic:P")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-trips", type=int, default=None)
    p.add_argument("-o", "--output", help="write the allocation here")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_allocate)

    c = subparsers.add_parser("check", help="validate an allocation against its instance")
    c.add_argument("instance")
    c.add_argument("allocation")
    c.set_defaults(func=cmd_check)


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
        allocation.save(args.output)
    if not args.quiet:
        show_allocation(allocation, Console())
    return 0


def show_allocation(allocation, console: Console) -> None:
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
    console.print(f"total score [bold]{allocation.total_score:.1f}[/]  runtime {s['runtime_s']:.3f} s"
                  f"  rounds {s.get('rounds', 0)}  messages {s.get('messages', 0)}"
                  f"  unassigned {len(allocation.unassigned)}")


def cmd_check(args: argparse.Namespace) -> int:
    from gcbha.scenarios.formats import FormatError, load_instance

    from .allocation import load_allocation_dict
    from .validate import check_allocation

    try:
        instance = load_instance(args.instance)
        doc = load_allocation_dict(args.allocation)
    except (FormatError, ValueError) as exc:
        return _fail(str(exc))
    problems = check_allocation(instance, doc)
    if problems:
        for p in problems:
            print(f"{args.allocation}: {p}", file=sys.stderr)
        return 1
    print(f"{args.allocation}: valid ({sum(len(a['tasks']) for a in doc['agents'])} tasks "
          f"assigned, {len(doc.get('unassigned', []))} unassigned)")
    return 0
