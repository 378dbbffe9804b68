"""Where executed time goes beyond the exact estimate, and how many promises execution keeps.

For each algorithm this runs `gcbha experiment run`'s pipeline (allocate, lifelong plan,
simulate) on a Table III instance and prints:

- the headline: of the pieces the allocation had on time by exact distances (each route
  re-timed from the agent's start with exact per-footprint distances at its speed, waiting at a
  pickup until `t_start`), how many the execution delivered on time;
- per category, the time (time units, summed over every leg of every route) by which legs took
  longer than their exact length, and the pieces made late with that category as the main
  cause (the largest share of the delay accumulated since the piece's route was last on time).

Categories, per leg (from the agent's earliest departure for a target to its arrival there):
`parking` / `held` (waiting to plan because a robot parked for good holds the target: one that
has finished its route, or one still working), `no path` (waiting to plan because no path was
found), `free target` (planned, but leaving late so as to find the target free), `en route`
(waits after leaving: conflicts resolved by waiting), `step-aside` and `detour` (moves beyond
the exact distance, with and without a step-aside to break a deadlock). `unfinished`: a piece
the plan never delivered. Waits that still reach a pickup by its `t_start` are no excess (the
estimate waits there too); the `t_start` waits of both are reported apart.

    python bench/execution.py                        # seed 1, 100 tasks, 50 agents
    python bench/execution.py --seeds 0-4 --quiet    # the headline over five instances
    git worktree add /tmp/old main && python bench/execution.py --baseline /tmp/old
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from gcbha.agents.evaluate import evaluate
from gcbha.experiments.pipeline import RunResult, run_once
from gcbha.experiments.spec import parse_variants
from gcbha.planner.distance import Exact
from gcbha.planner.world import World
from gcbha.scenarios.generate import generate_instance
from gcbha.scenarios.model import Instance

CATEGORIES = ("parking", "held", "no path", "free target", "en route", "step-aside", "detour",
              "unfinished")


@dataclass
class Account:
    pieces: int = 0
    promised: int = 0  # on time by exact distances
    kept: int = 0  # of those, delivered on time
    delivered_on_time: int = 0  # all pieces delivered on time
    excess: dict[str, float] = field(default_factory=lambda: defaultdict(float))
    late_by: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    tstart_wait_exact: float = 0.0
    tstart_wait_executed: float = 0.0
    replans: int = 0
    sidings: int = 0
    plan_s: float = 0.0


def exact_times(instance: Instance, result: RunResult, d: Exact) -> dict[int, list[float]]:
    """Per agent, the time each route stop is reached by exact distances, stop by stop (what
    `agents.evaluate` decides on time from, which gives the headline's set; here the times
    tell how far behind execution was at each stop)."""
    out = {}
    for ar in result.allocation.agents:
        agent = instance.agent(ar.id)
        t, pos, times = 0.0, agent.pos, []
        for p in ar.route:
            t += d(pos, p.pos, agent.size) / agent.speed
            if p.kind == "pickup":
                t = max(t, p.task.t_start)
            times.append(t)
            pos = p.pos
        out[ar.id] = times
    return out


def _states(moves: list[list[int]], start: tuple[int, int]) -> list[tuple[int, tuple[int, int]]]:
    """(tick, anchor) at every tick boundary the agent passes, waits tick by tick."""
    st = [(0, start)]
    for t0, x0, y0, t1, x1, y1 in moves:
        if (x0, y0) == (x1, y1):
            st.extend((t, (x0, y0)) for t in range(t0 + 1, t1 + 1))
        else:
            st.append((t1, (x1, y1)))
    return st


def leg_excess(instance: Instance, world: World, result: RunResult) -> dict[tuple[int, int], dict]:
    """(agent id, target index) -> category -> ticks the leg took beyond its exact length."""
    doc = result.plan.doc
    logs = {(g["agent"], g["target"]): g for g in doc["stats"].get("legs", [])}
    routes = {a.id: a.route for a in result.allocation.agents}
    targets = {a.id: [p.pos for p in a.route] for a in result.allocation.agents}
    out: dict[tuple[int, int], dict] = {}
    for ap in doc["agents"]:
        agent = instance.agent(ap["id"])
        period = round(1 / (agent.speed * doc["tick"]))
        states = _states(ap["moves"], agent.pos)
        for i, cell in enumerate(targets.get(agent.id, [])):
            log = logs.get((agent.id, i))
            if log is None or i >= len(ap["arrivals"]):
                continue
            ready, planned, arrive = log["ready"], max(log["planned"], log["ready"]), \
                ap["arrivals"][i]
            at = [s for s in states if s[0] <= ready]
            anchor = at[-1][1] if at else agent.pos
            dist = world.hfield(world.flat(cell), agent.size)[world.flat(anchor)]
            span = [s for s in states if ready <= s[0] <= arrive]
            acc: dict[str, float] = defaultdict(float)
            moves = 0
            departed = False
            for (t0, a0), (t1, a1) in zip(span, span[1:]):
                if a0 != a1:
                    moves += 1
                    if t0 >= planned:
                        departed = True
                    continue
                if t1 <= planned:
                    wait = ("parking" if log["parked_holder"] else "held") if log["held"] else \
                        "no path"
                    acc[wait] += t1 - t0
                else:
                    acc["en route" if departed else "free target"] += t1 - t0
            acc["step-aside" if log["asides"] else "detour"] += moves * period - dist * period
            # at a pickup, idling that still arrives by t_start costs nothing (the estimate
            # waits there too): only waits beyond that are excess
            stop = routes[agent.id][i]
            if stop.kind == "pickup":
                spare = max(0, round(stop.task.t_start / doc["tick"]) - ready - dist * period)
                for cat in ("free target", "en route", "held", "parking", "no path"):
                    cut = min(spare, acc.get(cat, 0))
                    acc[cat] -= cut
                    spare -= cut
            out[agent.id, i] = acc
    return out


def account(instance: Instance, result: RunResult) -> Account:
    acc = Account(replans=result.plan.replans or 0,
                  sidings=result.plan.doc["stats"].get("sidings", 0),
                  plan_s=result.plan.runtime_s)
    tick = result.plan.tick
    world = World(instance.grid)
    excess = leg_excess(instance, world, result)
    for per in excess.values():
        for cat, ticks in per.items():
            acc.excess[cat] += ticks * tick
    d = Exact(instance.grid)
    exact = exact_times(instance, result, d)
    missed = {m.task for m in evaluate(instance, result.allocation).misses
              if m.agent is not None}  # late or unreachable by exact distances
    ex = result.execution.per_task
    for ar in result.allocation.agents:
        xs = exact[ar.id]
        es = []
        for p in ar.route:
            r = ex.get(p.task.id)
            es.append(None if r is None else r.picked_up if p.kind == "pickup" else r.delivered)
        arrivals = next((a["arrivals"] for a in result.plan.doc["agents"] if a["id"] == ar.id),
                        [])
        agent = instance.agent(ar.id)
        for i, p in enumerate(ar.route):
            if p.kind == "pickup":  # held at the pickup until t_start: by exact distances, run
                before = xs[i - 1] if i else 0.0
                acc.tstart_wait_exact += max(0.0, p.task.t_start - before -
                                             d(ar.route[i - 1].pos if i else agent.pos, p.pos,
                                               agent.size) / agent.speed)
                if i < len(arrivals):
                    acc.tstart_wait_executed += max(0.0, p.task.t_start - arrivals[i] * tick)
            if p.kind != "delivery":
                continue
            acc.pieces += 1
            on_time = ex[p.task.id].on_time if p.task.id in ex else False
            acc.delivered_on_time += on_time
            if p.task.id in missed:
                continue
            acc.promised += 1
            if on_time:
                acc.kept += 1
                continue
            if es[i] is None:
                acc.late_by["unfinished"] += 1
                continue
            chain: dict[str, float] = defaultdict(float)
            j = i
            while j >= 0:
                for cat, ticks in excess.get((ar.id, j), {}).items():
                    chain[cat] += ticks
                j -= 1
                if j < 0 or es[j] is None or es[j] <= xs[j] + 1e-9:
                    break
            main = max(chain, key=chain.get) if chain else "unfinished"
            acc.late_by[main] += 1
    return acc


def _seeds(text: str) -> list[int]:
    if "-" in text:
        lo, hi = text.split("-", 1)
        return list(range(int(lo), int(hi) + 1))
    return [int(s) for s in text.split(",")]


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f}"


def _baseline(tree: str, args: argparse.Namespace) -> dict[tuple[int, str], dict]:
    """The headline of the code in `tree` (a checkout of the package, e.g. main's), run in a
    process that imports gcbha from there."""
    tree = os.path.abspath(tree)
    if not os.path.isfile(os.path.join(tree, "planner", "lifelong.py")):
        raise ValueError(f"--baseline: {tree} is not a checkout of the package")
    with tempfile.TemporaryDirectory() as tmp:
        os.symlink(tree, os.path.join(tmp, "gcbha"))
        env = {**os.environ, "PYTHONPATH": tmp}
        cmd = [sys.executable, os.path.abspath(__file__), "--json", "--seeds", args.seeds,
               "--tasks", str(args.tasks), "--agents", str(args.agents),
               "--algorithms", args.algorithms, "--time-limit", str(args.time_limit)]
        out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"--baseline: the run in {tree} failed: "
                           f"{(out.stderr.strip().splitlines() or ['no output'])[-1]}")
    rows = [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
    return {(r["seed"], r["algorithm"]): r for r in rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1", help="instance seeds, e.g. 1 or 0-4 (default 1)")
    ap.add_argument("--tasks", type=int, default=100)
    ap.add_argument("--agents", type=int, default=50)
    ap.add_argument("--algorithms", default="ta-priority,gcbha-50,central")
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--quiet", action="store_true", help="headline only")
    ap.add_argument("--baseline", default=None, metavar="TREE",
                    help="also run the code of this checkout (e.g. `git worktree add "
                         "/tmp/old main`) in the same run, and print before/after")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)  # (baseline runs)
    args = ap.parse_args(argv)
    try:
        seeds = _seeds(args.seeds)
        variants = parse_variants(args.algorithms)
        if args.tasks < 1 or args.agents < 1 or not args.time_limit > 0:
            raise ValueError("--tasks, --agents and --time-limit must be positive")
    except ValueError as exc:
        print(f"execution: {exc}", file=sys.stderr)
        return 2
    if not args.json:
        print(f"{_load()} (start)")
    base: dict[tuple[int, str], dict] = {}
    if args.baseline:
        try:
            base = _baseline(args.baseline, args)
        except (ValueError, RuntimeError) as exc:
            print(f"execution: {exc}", file=sys.stderr)
            return 2
        print(f"{_load()} (baseline done)")
    totals: dict[str, list[int]] = defaultdict(lambda: [0, 0, 0, 0])
    failed = 0
    for seed in seeds:
        inst = generate_instance(np.random.default_rng(seed), args.agents, args.tasks)
        for v in variants:
            t0 = time.perf_counter()
            result = run_once(inst, v.config(0), args.time_limit)
            acc = account(inst, result)
            ok = result.plan.status == "feasible" and not result.plan.conflicts
            failed += not ok
            if args.json:
                print(json.dumps({"seed": seed, "algorithm": v.label, "kept": acc.kept,
                                  "promised": acc.promised, "plan_s": acc.plan_s,
                                  "status": result.plan.status,
                                  "conflicts": result.plan.conflicts}))
                continue
            t = totals[v.label]
            t[0], t[1] = t[0] + acc.kept, t[1] + acc.promised
            share = acc.kept / acc.promised if acc.promised else float("nan")
            print(f"seed {seed} {v.label:12s} kept {acc.kept}/{acc.promised} ({share:.0%}) of "
                  f"the pieces on time by exact distances; {acc.delivered_on_time}/{acc.pieces} "
                  f"pieces on time in all; plan {result.plan.status}, {acc.replans} legs, "
                  f"{acc.sidings} step-asides, {result.plan.conflicts} conflicts, planner "
                  f"{acc.plan_s:.1f} s, run {time.perf_counter() - t0:.1f} s")
            b = base.get((seed, v.label))
            if b:
                t[2], t[3] = t[2] + b["kept"], t[3] + b["promised"]
                print(f"  before: kept {b['kept']}/{b['promised']} "
                      f"({b['kept'] / b['promised'] if b['promised'] else float('nan'):.0%}), "
                      f"plan {b['status']}, {b['conflicts']} conflicts, planner "
                      f"{b['plan_s']:.1f} s (now {acc.plan_s / b['plan_s']:.2f}x)")
            if args.quiet:
                continue
            print(f"  {'category':12s} {'excess (time units)':>20s} {'pieces made late':>17s}")
            for cat in CATEGORIES:
                print(f"  {cat:12s} {acc.excess.get(cat, 0.0):20.1f} "
                      f"{acc.late_by.get(cat, 0):17d}")
            print(f"  waits for t_start at pickups (not excess): {acc.tstart_wait_exact:.1f} by "
                  f"exact distances, {acc.tstart_wait_executed:.1f} as planned")
    if not args.json:
        for label, (kept, promised, b_kept, b_promised) in totals.items():
            line = (f"all seeds {label:12s} kept {kept}/{promised} "
                    f"({kept / promised if promised else float('nan'):.0%})")
            if b_promised:
                line += f"; before {b_kept}/{b_promised} ({b_kept / b_promised:.0%})"
            print(line)
        print(f"{_load()} (end)")
    if failed:
        print(f"execution: {failed} run(s) planned partially or with conflicts", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
