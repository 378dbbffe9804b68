"""Lifelong throughput: the swarm against a centralised online baseline, on one order stream.

    python bench/lifelong.py [--maps warehouse,movingai] [--loads 0.5,1.5] [--agents 10]
        [--orders 30] [--seeds 0] [--movingai FILE.map] [--time-limit 60]
        [--csv FILE] [--figure FILE]
    python bench/lifelong.py --full [--csv FILE] [--figure FILE]

`--full` is the sweep: loads 0.5, 0.75, 1, 1.25, 1.5; 20 robots; 100 orders; seeds 0-2. The
default is a short run of a few minutes.

For each map, load and seed:

- the instance is Table III's generator (`generate_instance`, 10 % large robots and
  orders): on the paper's 80×80 warehouse (`warehouse`), or on a MovingAI warehouse map
  (`movingai`, `--movingai`, by default warehouse-10-20-10-2-1.map of the shared MovingAI
  maps). Its orders are then moved to the arrival times of a Poisson process
  (`swarm.arrivals.poisson_arrivals`, each window's length kept) at `load` × the fleet's
  capacity.
- Capacity (orders per time unit) is estimated from the instance. A robot serves one piece
  (Alg. 2) per trip. A trip costs it the mean exact grid distance, for its footprint, from a
  piece's delivery to another piece's pickup (the empty drive) plus the mean from a pickup
  to its delivery, divided by its speed. The fleet's rate is the sum over robots of 1 / trip
  time, in pieces per time unit, divided by the pieces per order. Waits, detours and the
  time to agree are left out, so a fleet that carries one piece per trip cannot keep up
  with a load of 1. Both fleets here do: the baseline always, and the swarm because online
  it groups (Alg. 3) only the orders released together, which no two Poisson arrivals are.
- The swarm: `gcbha swarm --online` in process (virtual clock, clean bus), its report's
  order flow (`swarm.outcome.order_flow`).
- The baseline: `agents/allocators/nearest_online.py` (the nearest free robot takes the
  oldest released order it can still serve on time). It is executed on the same grid by
  the project's lifelong planner (`experiments.planning.plan_routes`, DSFC-HCBS first legs)
  and simulator (`scenarios.simulate`). Each robot is held where it stands until the time
  of its next assignment: it never drives towards an order before the order exists. Its
  order flow is computed by the same `order_flow`, from the simulated pickups and
  deliveries. The run ends, as the swarm's does, when every piece is delivered or past its
  deadline.

Figures: throughput is orders delivered whole per time unit of the run (`order_flow`'s: the
run ends when every piece is delivered or past its deadline, so a fleet with a long tail of
late deliveries is charged for it); `thr span` is orders delivered whole by the last
release, per time unit up to it: the rate sustained while orders still arrive, the same
horizon for both fleets. On time is the share
of orders delivered whole and on time; latency is from an order's release to each of its
pieces' pickup (mean, p95). `--figure` draws throughput and on-time share against load.
"""
from __future__ import annotations

import csv
import io
import math
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gcbha.agents.allocators.baseline_common import real_tasks
from gcbha.agents.allocators.nearest_online import Dispatched, dispatch
from gcbha.experiments.planning import plan_routes
from gcbha.flags import AGENTS, POSITIVE, SEED, TASKS, Parser, output_file
from gcbha.planner.distance import Estimator, make_estimator
from gcbha.scenarios.generate import generate_instance
from gcbha.scenarios.grid import GridMap, MapFormatError
from gcbha.scenarios.model import Instance, Task
from gcbha.scenarios.output import OutputError, write_bytes, write_text
from gcbha.scenarios.simulate import simulate
from gcbha.swarm.arrivals import poisson_arrivals
from gcbha.swarm.memory_fleet import run_inprocess
from gcbha.swarm.options import SwarmOptions
from gcbha.swarm.outcome import order_flow, summarize
from gcbha.swarm.process import collect_less
from gcbha.swarm.report import build_report
from gcbha.swarm.scenario import Scenario
from gcbha.transport.clock import run_virtual

MOVINGAI = (Path(__file__).resolve().parents[1] / "tests" / "data" / "movingai" / "maps"
            / "warehouse-10-20-10-2-1.map")
MAPS = ("warehouse", "movingai")
FULL = {"loads": [0.5, 0.75, 1.0, 1.25, 1.5], "agents": 20, "orders": 100, "seeds": [0, 1, 2]}
PAIRS = 400  # (delivery, pickup) pairs sampled per robot type for the empty drive
FIELDS = ("map", "load", "seed", "robots", "orders", "rate", "fleet", "throughput",
          "throughput_span",
          "on_time_share", "pickup_latency_mean", "pickup_latency_p95", "orders_delivered",
          "end", "wall_s")


@dataclass(frozen=True)
class Capacity:
    """The fleet's estimated rate of service, and what it is made of."""

    pieces_per_unit: float
    pieces_per_order: float

    @property
    def orders_per_unit(self) -> float:
        return self.pieces_per_unit / self.pieces_per_order


def capacity(instance: Instance, d: Estimator, rng: np.random.Generator) -> Capacity:
    """Σ over robots of 1 / (mean empty drive + mean loaded drive) / speed, in pieces per
    time unit (exact distances for each robot's footprint; pairs a footprint cannot drive
    between are left out of its means)."""
    pieces = real_tasks(instance)
    per_type: dict[tuple[int, int], float] = {}
    rate = 0.0
    for a in instance.agents:
        key = (a.speed, a.size)
        if key not in per_type:
            loaded = [d(t.pickup, t.delivery, a.size) for t in pieces]
            i = rng.integers(len(pieces), size=PAIRS)
            j = rng.integers(len(pieces), size=PAIRS)
            empty = [d(pieces[x].delivery, pieces[y].pickup, a.size) for x, y in zip(i, j)]
            loaded = [x for x in loaded if math.isfinite(x)]
            empty = [x for x in empty if math.isfinite(x)]
            per_type[key] = (np.mean(empty) + np.mean(loaded)) / a.speed \
                if loaded and empty else math.inf
        rate += 1.0 / per_type[key]
    return Capacity(rate, len(pieces) / max(len(instance.tasks), 1))


def make_instance(map_name: str, movingai: Path, agents: int, orders: int, seed: int
                  ) -> Instance:
    grid = None if map_name == "warehouse" else GridMap.read_movingai(movingai)
    return generate_instance(np.random.default_rng([seed, 32]), agents, orders, grid=grid)


def stream(instance: Instance, load: float, seed: int) -> tuple[Instance, float, Capacity]:
    """The instance with its orders arriving as a Poisson process at `load` × capacity."""
    d = make_estimator("exact", instance.grid, instance.layout)
    cap = capacity(instance, d, np.random.default_rng([seed, 33]))
    rate = load * cap.orders_per_unit
    return poisson_arrivals(instance, rate, np.random.default_rng([seed, 29])), rate, cap


def run_swarm(instance: Instance, seed: int) -> dict:
    """The in-process online swarm on the stream: its summary's order flow."""
    wall = time.perf_counter()
    options = SwarmOptions(seed=seed, online=True)
    facts, _ = run_virtual(run_inprocess(instance, options, Scenario()))
    report = build_report(instance, facts, options.algorithm, "clean")
    s = summarize(report)
    return {"throughput": s["throughput"],
            "throughput_span": span_throughput(instance, report["execution"]["delivered"]),
            "on_time_share": s["on_time_share"],
            "pickup_latency_mean": s["pickup_latency_mean"],
            "pickup_latency_p95": s["pickup_latency_p95"],
            "orders_delivered": s["orders_delivered"], "end": round(facts.end, 1),
            "conflicts": s["conflicts"], "wall_s": round(time.perf_counter() - wall, 1)}


def baseline_plan(instance: Instance, out: Dispatched):
    """Targets and release times for the planner: each robot's pickups and deliveries in
    order, held at the stop before each assignment (its start, as an extra first target,
    when the first assignment comes after time 0) until the assignment's time."""
    targets, release = {}, {}
    for a in instance.agents:
        asg = out.assignments.get(a.id, [])
        cells, rel = [], []
        if asg and asg[0].at > 0:
            cells.append(a.pos)
            rel.append(asg[0].at)
        for n, x in enumerate(asg):
            nxt = asg[n + 1].at if n + 1 < len(asg) else 0.0
            cells += [x.task.pickup, x.task.delivery]
            rel += [x.task.t_start, nxt]
        targets[a.id], release[a.id] = cells, rel
    return targets, release


def run_baseline(instance: Instance, time_limit: float) -> dict:
    """The centralised online baseline on the stream, planned and executed."""
    wall = time.perf_counter()
    d = make_estimator("exact", instance.grid, instance.layout)
    out = dispatch(instance, d)
    targets, release = baseline_plan(instance, out)
    planned = plan_routes(instance, targets, time_limit, release=release)
    stops = {rid: [(x.task.id, kind, x.task.pickup if kind == "pickup" else x.task.delivery)
                   for x in asg for kind in ("pickup", "delivery")]
             for rid, asg in out.assignments.items()}
    pieces = real_tasks(instance)
    ex = simulate(instance, planned.route_moves, stops, tick=planned.tick, tasks=pieces)
    flow = flow_of(instance, pieces, ex.per_task)
    return {**flow, "conflicts": planned.conflicts, "planner": planned.status,
            "wall_s": round(time.perf_counter() - wall, 1)}


def flow_of(instance: Instance, pieces: list[Task], records: dict) -> dict:
    """`order_flow` of simulated pickups and deliveries, the run ending when every piece is
    delivered or past its deadline (the swarm's end)."""
    delivered = [{"task": r.parent, "piece": j, "t": r.delivered, "pickup": r.picked_up,
                  "late": r.delivered > r.t_end + 1e-9}
                 for j, r in records.items() if r.delivered is not None]
    done = {e["piece"] for e in delivered}
    end = max([e["t"] for e in delivered] + [t.t_end for t in pieces if t.id not in done]
              + [0.0])
    report = {"execution": {"delivered": delivered}, "stats": {"end_time": end},
              "orders": {"mode": "online",
                         "released": {str(t.id): t.t_start for t in instance.tasks}}}
    pieces_of = Counter(t.root for t in pieces)
    flow = order_flow(report, pieces_of)
    whole = Counter(e["task"] for e in delivered)
    return {"throughput": flow["throughput"],
            "throughput_span": span_throughput(instance, delivered),
            "on_time_share": flow["on_time_share"],
            "pickup_latency_mean": flow["pickup_latency_mean"],
            "pickup_latency_p95": flow["pickup_latency_p95"],
            "orders_delivered": sum(1 for t, n in pieces_of.items() if whole[t] == n),
            "end": round(end, 1)}


def span_throughput(instance: Instance, delivered: list[dict]) -> float | None:
    """Orders all of whose pieces were delivered by the last release, per time unit up to
    it (`delivered`: the report's entries, each with its order `task` and time `t`)."""
    span = max((t.t_start for t in instance.tasks), default=0.0)
    if span <= 0:
        return None
    pieces_of = Counter(t.root for t in real_tasks(instance))
    by = Counter(e["task"] for e in delivered if e["t"] <= span + 1e-9)
    return round(sum(1 for t, n in pieces_of.items() if by[t] == n) / span, 4)


def sweep(args) -> list[dict]:
    rows = []
    for map_name in args.maps:
        for load in args.loads:
            for seed in args.seeds:
                base = make_instance(map_name, args.movingai, args.agents, args.orders, seed)
                inst, rate, cap = stream(base, load, seed)
                common = {"map": map_name, "load": load, "seed": seed,
                          "robots": len(inst.agents), "orders": len(inst.tasks),
                          "rate": round(rate, 4)}
                for fleet, result in (("swarm", run_swarm(inst, seed)),
                                      ("nearest-online", run_baseline(inst, args.time_limit))):
                    row = {**common, "fleet": fleet, **result}
                    rows.append(row)
                    print(line(row), flush=True)
    return rows


def line(r: dict) -> str:
    def f(v, spec):
        return "-" if v is None else format(v, spec)
    return (f"{r['map']:<10} {r['load']:>5.2f} {r['seed']:>4} {r['rate']:>7.4f} "
            f"{r['fleet']:<15} {f(r['throughput'], '8.4f')} {f(r['throughput_span'], '8.4f')} "
            f"{f(r['on_time_share'], '7.1%')} "
            f"{f(r['pickup_latency_mean'], '7.1f')} {f(r['pickup_latency_p95'], '7.1f')} "
            f"{r['orders_delivered']:>4}/{r['orders']:<4} {r['end']:>7.1f} "
            f"{r.get('conflicts') or 0:>4} {r['wall_s']:>6.1f}")


HEADER = (f"{'map':<10} {'load':>5} {'seed':>4} {'rate':>7} {'fleet':<15} {'thruput':>8} "
          f"{'thr span':>8} "
          f"{'on time':>7} {'lat':>7} {'lat p95':>7} {'delivered':>9} {'end':>7} "
          f"{'conf':>4} {'wall s':>6}")


def summary_table(rows: list[dict]) -> str:
    """Per map and load, the means over seeds, and the swarm's throughput over the
    baseline's."""
    out = [f"{'map':<10} {'load':>5} {'swarm thr':>9} {'base thr':>9} {'ratio':>6} "
           f"{'swarm span':>10} {'base span':>9} {'ratio':>6} "
           f"{'swarm on':>8} {'base on':>8} {'swarm lat':>9} {'base lat':>9}"]
    keys = sorted({(r["map"], r["load"]) for r in rows}, key=lambda k: (MAPS.index(k[0]), k[1]))
    for m, load in keys:
        def mean(fleet, field):
            vals = [r[field] for r in rows if (r["map"], r["load"], r["fleet"]) == (m, load, fleet)
                    and r[field] is not None]
            return sum(vals) / len(vals) if vals else None
        s, b = mean("swarm", "throughput"), mean("nearest-online", "throughput")
        ratio = s / b if s is not None and b else None
        ss, bs = mean("swarm", "throughput_span"), mean("nearest-online", "throughput_span")
        span_ratio = ss / bs if ss is not None and bs else None
        vals = [s, b, ratio, ss, bs, span_ratio,
                mean("swarm", "on_time_share"), mean("nearest-online", "on_time_share"),
                mean("swarm", "pickup_latency_mean"), mean("nearest-online", "pickup_latency_mean")]
        specs = ["9.4f", "9.4f", "6.2f", "10.4f", "9.4f", "6.2f", "8.1%", "8.1%", "9.1f",
                 "9.1f"]
        out.append(f"{m:<10} {load:>5.2f} " + " ".join(
            "-".rjust(int(sp.split('.')[0])) if v is None else format(v, sp)
            for v, sp in zip(vals, specs)))
    return "\n".join(out)


def to_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=FIELDS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def figure(rows: list[dict]) -> bytes:
    """Throughput and on-time share against load, per map, both fleets (seed means)."""
    from gcbha.experiments.plots import pyplot

    plt = pyplot()
    maps = [m for m in MAPS if any(r["map"] == m for r in rows)]
    fig, axes = plt.subplots(2, len(maps), figsize=(5 * len(maps), 7), squeeze=False)
    for c, m in enumerate(maps):
        for fleet, style in (("swarm", "o-"), ("nearest-online", "s--")):
            loads = sorted({r["load"] for r in rows if r["map"] == m})
            for k, field in enumerate(("throughput", "on_time_share")):
                ys = []
                for load in loads:
                    vals = [r[field] for r in rows if (r["map"], r["load"], r["fleet"])
                            == (m, load, fleet) and r[field] is not None]
                    ys.append(sum(vals) / len(vals) if vals else float("nan"))
                axes[k][c].plot(loads, ys, style, label=fleet)
        axes[0][c].set_title(m)
        axes[0][c].set_ylabel("orders delivered / time unit")
        axes[1][c].set_ylabel("orders on time (share)")
        axes[1][c].set_xlabel("load (× estimated capacity)")
        axes[0][c].legend()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def floats(text: str) -> list[float]:
    out = [POSITIVE(x) for x in text.split(",") if x]
    if not out:
        raise ValueError("empty")
    return out


def seeds(text: str) -> list[int]:
    return [SEED(x) for x in text.split(",") if x]


def maps(text: str) -> list[str]:
    names = [x for x in text.split(",") if x]
    bad = [x for x in names if x not in MAPS]
    if bad or not names:
        import argparse
        raise argparse.ArgumentTypeError(f"{text!r}: choose from {', '.join(MAPS)}")
    return names


def main(argv: list[str] | None = None) -> int:
    ap = Parser(prog="bench/lifelong.py", description=__doc__.splitlines()[0])
    ap.add_argument("--maps", type=maps, default=list(MAPS))
    ap.add_argument("--loads", type=floats, default=[0.5, 1.5],
                    help="arrival rates as multiples of the estimated capacity")
    ap.add_argument("--agents", type=AGENTS, default=10)
    ap.add_argument("--orders", type=TASKS, default=30)
    ap.add_argument("--seeds", type=seeds, default=[0])
    ap.add_argument("--movingai", type=Path, default=MOVINGAI, metavar="FILE.map")
    ap.add_argument("--time-limit", type=POSITIVE, default=60.0,
                    help="the baseline planner's budget per run (seconds)")
    ap.add_argument("--full", action="store_true", help="the full sweep (see above)")
    ap.add_argument("--csv", type=output_file, metavar="FILE")
    ap.add_argument("--figure", type=output_file, metavar="FILE.png")
    args = ap.parse_args(argv)
    if args.full:
        args.loads, args.agents, args.orders, args.seeds = (
            FULL["loads"], FULL["agents"], FULL["orders"], FULL["seeds"])
    if "movingai" in args.maps:
        try:
            GridMap.read_movingai(args.movingai)
        except MapFormatError as exc:
            ap.error(f"argument --movingai: {exc}")
    collect_less()
    print(HEADER)
    print("-" * len(HEADER), flush=True)
    rows = sweep(args)
    print()
    print(summary_table(rows))
    try:
        if args.csv:
            write_text(args.csv, to_csv(rows))
        if args.figure:
            write_bytes(args.figure, figure(rows))
    except OutputError as exc:
        print(f"bench/lifelong.py: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
