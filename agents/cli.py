"""Subcommands of the allocation domain: `gcbha allocate` and `gcbha check`."""
from __future__ import annotations

import argparse
import sys

from rich.console import Console
from rich.table import Table

from gcbha import flags

from .options import EstimatorName, GroupBid, Trips, values


def register(subparsers: argparse._SubParsersAction) -> None:
    from .allocators import ALGORITHMS

    p = subparsers.add_parser("allocate", help="allocate an instance's tasks (gcbha.allocation/1)")
    p.add_argument("instance", metavar="INSTANCE", help="a gcbha.instance/1 file")
    p.add_argument("--algorithm", default="gcbha", choices=sorted(ALGORITHMS),
                   help="the allocator (docs/cli.md: allocate)")
    p.add_argument("--group", type=flags.REQUEST, default=None, metavar="R",
                   help="request_group of Alg. 3 (default: the instance's, 50)")
    p.add_argument("--group-bid", default=None, choices=values(GroupBid),
                   help="score a group as its virtual task (paper), its members' route, or its "
                        "members carried together (default: carry with multi-trip routes, "
                        "else virtual)")
    p.add_argument("--trips", default="multi", choices=values(Trips),
                   help="auction routes of several trips (default) or the paper's one-trip "
                        "bundle, auctioned again trip after trip")
    p.add_argument("--estimator", default=None, choices=values(EstimatorName),
                   help="distance estimator (default: the algorithm's own)")
    p.add_argument("--topology", default="full",
                   help="communication graph: full, ring, line, geometric:R, dynamic:P")
    p.add_argument("--seed", type=flags.SEED, default=0,
                   help="seed of random communication graphs (geometric, dynamic topologies)")
    p.add_argument("--max-trips", type=flags.AT_LEAST_ONE, default=None, metavar="K",
                   help="at most K trips per agent (default: until nothing more can be assigned)")
    p.add_argument("--max-rounds", type=flags.AT_LEAST_ONE, default=2000, metavar="N",
                   help="consensus rounds per auction before it is declared not converged")
    p.add_argument("-o", "--output", metavar="FILE", type=flags.output_file,
                   help="write the allocation (gcbha.allocation/1) here")
    p.add_argument("--quiet", action="store_true", help="print no table")
    p.set_defaults(func=cmd_allocate)

    c = subparsers.add_parser("check", help="validate an allocation against its instance")
    c.add_argument("instance", metavar="INSTANCE", help="a gcbha.instance/1 file")
    c.add_argument("allocation", metavar="ALLOCATION", help="a gcbha.allocation/1 file")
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
                             topology=args.topology, seed=args.seed, max_trips=args.max_trips,
                             trips=args.trips, max_rounds=args.max_rounds)
        allocation = allocate(instance, config)
    except (FormatError, ValueError) as exc:
        return _fail(str(exc))
    if args.output:
        from gcbha.scenarios.output import OutputError

        from .allocation import save_allocation

        try:
            save_allocation(allocation, args.output, instance)
        except OutputError as exc:
            return _fail(str(exc))
    if not args.quiet:
        from .evaluate import evaluate

        show_allocation(allocation, evaluate(instance, allocation), Console())
    hit = allocation.stats.get("max_rounds_hit", 0)
    if allocation.stats.get("converged") is False:
        print(f"{args.instance}: the auction did not converge: {hit or 'an'} auction(s) ran to "
              "max_rounds; the allocation is whatever the agents held then", file=sys.stderr)
        return 3
    return 0


def show_allocation(allocation, evaluation, console: Console) -> None:
    table = Table(title=f"{allocation.algorithm} allocation ({allocation.estimator} estimates)",
                  caption="pieces: an order, or one piece of an order too big for one robot "
                          "(its own id); route: pID@ETA = pickup of piece ID at time ETA, "
                          "dID@ETA = its delivery")
    for col in ("agent", "pieces", "route", "predicted length", "score"):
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
                  f"  messages {s.get('messages', 0)}"
                  + (f"  relocated {s['relocated']}" if s.get("relocated") else ""))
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
