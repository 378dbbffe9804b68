"""`gcbha plan`, `gcbha check-plan` and `gcbha distance`.

    gcbha plan INSTANCE ALLOCATION [--solver S] [--w W] [--time-limit S] -o PLAN
    gcbha plan INSTANCE --targets TARGETS.json [...] -o PLAN
    gcbha check-plan INSTANCE PLAN [--allocation FILE | --targets FILE]
    gcbha distance INSTANCE --estimator euclid|manhattan|eq8|exact --pairs PAIRS.json
    gcbha mapf MAP.map SCEN.scen --agents K [--solver S] [--w W] [--time-limit S]
               [-o PLAN.json] [--paths PATHS.txt] [--csv]

An allocation (`gcbha.allocation/1`) gives each agent a route; the agent is planned through
the `pos` of its route stops in order, in lifelong mode. A targets file gives the target lists
directly:

    {"format": "gcbha.targets/1", "targets": {"<agent id>": [[x, y], ...], ...}}

Agents of the instance missing from either file stay where they are (and are avoided).
A pairs file is a JSON list `[[[x0, y0], [x1, y1]], ...]`; distance prints a JSON list.
`mapf` is the one-shot MovingAI benchmark: the first K agents of a .scen on its .map, unit
agents that stay at their goals; an agent's cost is the tick from which it stays, the sum of
costs their sum. It never falls back to another solver: a timeout is reported as one, with the
best lower bound found and the nodes expanded.
Exit codes: 0 done / valid, 1 no plan found / plan invalid, 2 bad input (one line on stderr).
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.markup import escape

from gcbha import flags

TARGETS_FORMAT = "gcbha.targets/1"


class InputError(ValueError):
    """Bad command-line input; the message is one line naming the file and field."""


def register(subparsers: argparse._SubParsersAction) -> None:
    from .api import SOLVERS

    p = subparsers.add_parser("plan", help="plan collision-free paths (gcbha.plan/1)",
                              description="Plan every agent through its targets in order.")
    p.add_argument("instance", metavar="INSTANCE", help="a gcbha.instance/1 file")
    p.add_argument("allocation", metavar="ALLOCATION", nargs="?",
                   help="gcbha.allocation/1 (or give --targets)")
    p.add_argument("--targets", metavar="TARGETS.json", help="gcbha.targets/1 target lists")
    p.add_argument("--solver", choices=SOLVERS, default="dsfc-hcbs",
                   help="the search for the first legs (later legs are planned one by one "
                        "against the others' paths)")
    p.add_argument("--w", type=flags.BOUND, default=1.2, help="ecbs suboptimality bound (>= 1)")
    p.add_argument("--time-limit", type=flags.SECONDS, default=60.0, metavar="S",
                   help="planning budget in wall seconds")
    p.add_argument("--node-limit", type=flags.AT_LEAST_ONE, default=None, metavar="N",
                   help="stop the search after N high-level nodes (default: no limit)")
    p.add_argument("--no-fallback", action="store_true",
                   help="fail instead of falling back to prioritized planning")
    p.add_argument("-o", "--output", required=True, metavar="FILE", type=flags.output_file,
                   help="write the plan (gcbha.plan/1) here")
    p.set_defaults(func=cmd_plan)

    c = subparsers.add_parser("check-plan", help="validate a gcbha.plan/1 against an instance")
    c.add_argument("instance", metavar="INSTANCE", help="a gcbha.instance/1 file")
    c.add_argument("plan", metavar="PLAN", help="a gcbha.plan/1 file")
    g = c.add_mutually_exclusive_group()
    g.add_argument("--allocation", metavar="FILE", help="also check route targets in order")
    g.add_argument("--targets", metavar="FILE", help="also check these targets in order")
    c.set_defaults(func=cmd_check)

    d = subparsers.add_parser("distance", help="distances between cell pairs")
    d.add_argument("instance", metavar="INSTANCE", help="a gcbha.instance/1 file")
    d.add_argument("--estimator", required=True, choices=("euclid", "manhattan", "eq8", "exact"),
                   help="straight line, grid, the shelf-aware Eq. 8, or the exact grid search")
    d.add_argument("--pairs", required=True, metavar="PAIRS.json",
                   help="a JSON list [[[x0, y0], [x1, y1]], ...]")
    d.add_argument("--size", type=flags.SIZE, default=1, help="footprint size (exact)")
    d.set_defaults(func=cmd_distance)

    m = subparsers.add_parser("mapf", help="one-shot MovingAI MAPF: MAP.map SCEN.scen, K agents",
                              description="Solve the first K agents of a MovingAI scenario.")
    m.add_argument("map", metavar="MAP.map", help="a MovingAI map")
    m.add_argument("scen", metavar="SCEN.scen", help="a MovingAI scenario for that map")
    m.add_argument("--agents", type=flags.AT_LEAST_ONE, required=True, metavar="K",
                   help="plan the scenario's first K agents")
    m.add_argument("--solver", choices=[s for s in SOLVERS if s != "prioritized"],
                   default="dsfc-hcbs", help="optimal (dsfc-hcbs, cbs) or focal (ecbs)")
    m.add_argument("--w", type=flags.BOUND, default=1.2, help="ecbs suboptimality bound (>= 1)")
    m.add_argument("--time-limit", type=flags.SECONDS, default=60.0, metavar="S",
                   help="search budget in wall seconds")
    m.add_argument("-o", "--output", metavar="PLAN.json", type=flags.output_file,
                   help="write the plan (gcbha.plan/1)")
    m.add_argument("--paths", metavar="PATHS.txt", type=flags.output_file,
                   help="write the plan for mapf-visualizer")
    m.add_argument("--csv", action="store_true", help="print one CSV row (with a header)")
    m.set_defaults(func=cmd_mapf)


# --- input --------------------------------------------------------------------------------------
def _json(path: str) -> Any:
    from gcbha.scenarios.jsonio import InputFileError, read_json
    try:
        return read_json(path)
    except InputFileError as exc:
        raise InputError(str(exc)) from None


def _cell(v: Any, src: str, field: str) -> tuple[int, int]:
    if (not isinstance(v, list) or len(v) != 2
            or not all(isinstance(c, int) and not isinstance(c, bool) for c in v)):
        raise InputError(f"{src}: {field}: expected [x, y] integers, got {json.dumps(v)[:40]}")
    return (v[0], v[1])


def read_targets(path: str) -> dict[int, list[tuple[int, int]]]:
    data = _json(path)
    if not isinstance(data, dict) or data.get("format") != TARGETS_FORMAT:
        raise InputError(f"{path}: format: expected {TARGETS_FORMAT!r}")
    t = data.get("targets")
    if not isinstance(t, dict):
        raise InputError(f"{path}: targets: expected an object agent id -> [[x, y], ...]")
    out = {}
    for k, cells in t.items():
        try:
            aid = int(k)
        except ValueError:
            raise InputError(f"{path}: targets.{k}: agent id must be an integer") from None
        if not isinstance(cells, list):
            raise InputError(f"{path}: targets.{k}: expected a list of [x, y]")
        out[aid] = [_cell(c, path, f"targets.{k}[{i}]") for i, c in enumerate(cells)]
    return out


def read_allocation_targets(path: str, instance=None, instance_source: str = "the instance"
                            ) -> dict[int, list[tuple[int, int]]]:
    """Each agent's route stops; the file is checked by the allocation loader (with `instance`:
    made for it, and naming only its agents and tasks)."""
    from gcbha.scenarios.allocfile import load_allocation_dict
    from gcbha.scenarios.jsonio import InputFileError
    try:
        doc = load_allocation_dict(path, instance, instance_source)
    except InputFileError as exc:
        raise InputError(str(exc)) from None
    return {a["id"]: [(p["pos"][0], p["pos"][1]) for p in a["route"]] for a in doc["agents"]}


def _check_targets(instance, targets: dict, src: str) -> None:
    ids = {a.id for a in instance.agents}
    for aid, cells in targets.items():
        if aid not in ids:
            raise InputError(f"{src}: agent {aid}: not an agent of the instance")
        for i, c in enumerate(cells):
            if not instance.grid.is_free(c):
                raise InputError(f"{src}: agent {aid}: target {i} {c} is not a free cell")


def _load_instance(path: str):
    from gcbha.scenarios.formats import FormatError, load_instance
    try:
        return load_instance(path)
    except (FormatError, ValueError) as exc:
        raise InputError(str(exc).splitlines()[0] if str(exc) else f"{path}: bad instance") \
            from None


def _search_note(result) -> str:
    """What the search did, in words: a lifelong plan has no bound over the whole run, and
    first legs without a conflict never reach the solver's branching, so `--solver` then
    changes nothing."""
    if result.solver.startswith("lifelong/"):
        note = "no lower bound (legs planned one at a time); "
        if result.nodes == 0:
            return note + "the first legs had no conflict, so --solver made no difference here"
        return note + f"first legs resolved in {result.nodes} high-level nodes"
    lb = "no lower bound" if result.lower_bound is None else f"lower bound {result.lower_bound}"
    return f"{lb}, {result.nodes} high-level nodes"


def _fail(console: Console, msg: str) -> int:
    console.print(f"[red]error:[/red] {escape(msg)}", highlight=False, soft_wrap=True)
    return 2


# --- commands -----------------------------------------------------------------------------------
def cmd_plan(args: argparse.Namespace) -> int:
    from .api import Budget, PlanningError, plan
    from .planfile import write_plan
    err = Console(stderr=True)
    out = Console()
    try:
        if (args.allocation is None) == (args.targets is None):
            raise InputError("plan: give exactly one of ALLOCATION or --targets")
        instance = _load_instance(args.instance)
        if args.targets is not None:
            targets = read_targets(args.targets)
            src = args.targets
        else:
            targets = read_allocation_targets(args.allocation, instance, args.instance)
            src = args.allocation
        _check_targets(instance, targets, src)
        budget = Budget(solver=args.solver, time_limit=args.time_limit,
                        node_limit=args.node_limit, w=args.w, fallback=not args.no_fallback,
                        lifelong=True if args.allocation is not None else None)
    except (InputError, ValueError) as exc:
        return _fail(err, str(exc))
    try:
        result = plan(instance.grid, instance.agents, targets, budget=budget)
    except ValueError as exc:
        return _fail(err, f"{args.instance}: {exc}")
    except PlanningError as exc:
        err.print(f"[red]no plan:[/red] {escape(str(exc))}", highlight=False, soft_wrap=True)
        return 1
    try:
        write_plan(args.output, result, instance)
    except OSError as exc:  # (an OutputError says the path and why)
        return _fail(err, str(exc))
    out.print(f"{escape(args.output)}: {result.solver} ({result.status}), sum of costs "
              f"{result.soc} ticks, {_search_note(result)}, {result.replans} replans, "
              f"{result.runtime_s:.2f} s", highlight=False)
    if result.fallback:
        out.print(f"[yellow]fallback:[/yellow] {escape(result.fallback)}", highlight=False)
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    from .planfile import PlanFormatError, read_plan
    from .validate import validate
    err = Console(stderr=True)
    out = Console()
    try:
        instance = _load_instance(args.instance)
        plan = read_plan(args.plan, instance, args.instance)
        targets = None
        if args.targets:
            targets = read_targets(args.targets)
        elif args.allocation:
            targets = read_allocation_targets(args.allocation, instance, args.instance)
    except (InputError, PlanFormatError) as exc:
        return _fail(err, str(exc))
    moves = {a.id: a.moves for a in plan.agents}
    violations = validate(instance.grid, instance.agents, moves, plan.tick, targets)
    if violations:
        out.print(f"[red]invalid:[/red] {escape(args.plan)}: {escape(str(violations[0]))}",
                  highlight=False, soft_wrap=True)
        return 1
    out.print(f"[green]valid:[/green] {escape(args.plan)}: {len(plan.agents)} agents, "
              f"makespan {plan.makespan} ticks", highlight=False)
    return 0


def cmd_distance(args: argparse.Namespace) -> int:
    from .distance import make_estimator
    err = Console(stderr=True)
    try:
        instance = _load_instance(args.instance)
        data = _json(args.pairs)
        if not isinstance(data, list):
            raise InputError(f"{args.pairs}: expected a list of [[x0, y0], [x1, y1]] pairs")
        pairs = []
        for i, pr in enumerate(data):
            if not isinstance(pr, list) or len(pr) != 2:
                raise InputError(f"{args.pairs}: [{i}]: expected [[x0, y0], [x1, y1]]")
            a, b = _cell(pr[0], args.pairs, f"[{i}][0]"), _cell(pr[1], args.pairs, f"[{i}][1]")
            for c in (a, b):
                if not instance.grid.in_bounds(c):
                    raise InputError(f"{args.pairs}: [{i}]: {c} is outside the map")
            pairs.append((a, b))
        est = make_estimator(args.estimator, instance.grid, instance.layout)
    except (InputError, ValueError) as exc:
        return _fail(err, str(exc))
    values = []
    for a, b in pairs:
        d = est(a, b, args.size)
        values.append(None if math.isinf(d) else d)
    Console().print(json.dumps(values), highlight=False, soft_wrap=True)
    return 0


MAPF_CSV = ("map", "scen", "agents", "solver", "w", "status", "soc", "lower_bound", "nodes",
            "runtime_s")


def cmd_mapf(args: argparse.Namespace) -> int:
    import time

    from gcbha.scenarios.grid import GridMap, MapFormatError
    from gcbha.scenarios.model import Agent
    from gcbha.scenarios.movingai import ScenFormatError, read_scen, write_visualizer

    from .api import Budget, PlanningError, plan
    from .planfile import write_plan
    err = Console(stderr=True)
    out = Console()
    try:
        try:
            grid = GridMap.read_movingai(args.map)
        except (MapFormatError, ValueError) as exc:
            raise InputError(str(exc).splitlines()[0]) from None
        try:
            rows = read_scen(args.scen, args.agents)
        except ScenFormatError as exc:
            raise InputError(str(exc)) from None
        for i, r in enumerate(rows):
            if r.width and (r.width, r.height) != (grid.width, grid.height):
                raise InputError(f"{args.scen}: line {i + 2}: scenario is for a {r.width}x"
                                 f"{r.height} map, {args.map} is {grid.width}x{grid.height}")
        agents = [Agent(i, r.start) for i, r in enumerate(rows)]
        targets = {i: [r.goal] for i, r in enumerate(rows)}
        solver = "ecbs" if args.solver == "ecbs" else args.solver
        budget = Budget(solver=solver, time_limit=args.time_limit, w=args.w, fallback=False,
                        lifelong=False)
    except (InputError, ValueError) as exc:
        return _fail(err, str(exc))
    began = time.perf_counter()
    result = None
    try:
        result = plan(grid, agents, targets, budget=budget)
        status, soc, lb, nodes = result.status, result.soc, result.lower_bound, result.nodes
        runtime = result.runtime_s
    except ValueError as exc:
        return _fail(err, f"{args.scen}: {exc}")
    except PlanningError as exc:
        status, soc, lb, nodes = exc.status, None, exc.lower_bound, exc.nodes
        runtime = time.perf_counter() - began
    if result is not None:
        try:
            if args.output:
                write_plan(args.output, result)
            if args.paths:
                write_visualizer(args.paths, [tuple(a.pos) for a in agents],
                                 [result.agent(a.id).moves for a in agents])
        except OSError as exc:  # (an OutputError says the path and why)
            return _fail(err, str(exc))
    w = args.w if args.solver == "ecbs" else 1.0
    if args.csv:
        vals = (Path(args.map).stem, Path(args.scen).stem, args.agents, args.solver, w, status,
                "" if soc is None else soc, "" if lb is None else lb, nodes, f"{runtime:.3f}")
        out.print(",".join(MAPF_CSV), highlight=False)
        out.print(",".join(str(v) for v in vals), highlight=False, soft_wrap=True)
    else:
        ratio = f" (cost / bound {soc / lb:.4f})" if soc and lb else ""
        out.print(f"{escape(Path(args.scen).name)}, {args.agents} agents, {args.solver}: "
                  f"{status}, sum of costs {'-' if soc is None else soc}, lower bound "
                  f"{'-' if lb is None else lb}{ratio}, {nodes} nodes, {runtime:.2f} s",
                  highlight=False, soft_wrap=True)
    if result is None:
        err.print(f"[red]no plan:[/red] {status} after {nodes} nodes", highlight=False)
        return 1
    return 0
