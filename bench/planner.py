"""Planner benchmark on the MovingAI warehouse maps (one-shot optimal, ablation of the CBS
switches, focal mode, held-out reference rows) and the lifelong Experiment-2 case on the
paper's 80x80 warehouse. Prints tables and the load average; asserts nothing.

    python bench/planner.py oneshot --scens 1-25 --agents 100 --time-limit 60
    python bench/planner.py ablation --scens 1-5 --agents 60 --time-limit 30
    python bench/planner.py focal --scens 1-25 --agents 200,300 --w 1.2 --time-limit 60
    python bench/planner.py heldout --max-agents 50 --time-limit 60
    python bench/planner.py lifelong --lifelong 20:50,50:200
    python bench/planner.py oneshot --scens 11-25 --old /tmp/old-planner
    python bench/planner.py legs --legs 200:400 --legs-horizon 60 --time-limit 120 --old DIR

`legs` is the planner service's load: robots of a generated instance on a MovingAI map ask
the service's `LegPlanner` (`swarm.service.fleet_planner`) for one leg per order of a
nearest-task route, each when its last leg ends, as the swarm's robots do; it prints the
requests served, the time per request, the peak memory and a digest of every reply (equal
digests: the same paths), and with `--old` the ratios against the older code.

With `--old DIR` (an older checkout, e.g. `git worktree add /tmp/old-planner 940dc2a`) the same
command also runs on that code, in a child process alongside this one (both see the same load);
its output follows this run's.

Every solved plan has passed the validator inside the solver (status "invalid" otherwise).
The data set: $GCBHA_MOVINGAI, else ../shared/data/movingai from the checkout's parent.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

if os.environ.get("GCBHA_BENCH_CODE"):  # --old: this process measures that checkout instead
    sys.meta_path = [f for f in sys.meta_path if "editable" not in repr(f)]
    sys.path.insert(0, os.environ["GCBHA_BENCH_CODE"])

import numpy as np
from rich.console import Console
from rich.table import Table

from gcbha.planner import cbs
from gcbha.planner.api import Budget, plan
from gcbha.planner.validate import validate
from gcbha.planner.world import AgentSpec, World
from gcbha.scenarios.generate import generate_instance
from gcbha.scenarios.grid import GridMap
from gcbha.scenarios.movingai import read_scen

from oldcode import argv_without_old, package_of  # (bench/ is the script's own directory)


def _data() -> Path:
    env = os.environ.get("GCBHA_MOVINGAI")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for up in here.parents:
        cand = up / "shared" / "data" / "movingai"
        if cand.is_dir():
            return cand
    return here.parents[2] / "shared" / "data" / "movingai"


DATA = _data()
MAP = "warehouse-10-20-10-2-1"
OPTIONS = {"cbs": cbs.PLAIN, "dsfc-hcbs": cbs.DSFC}


def load_avg() -> str:
    return "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


def load(scen: int, n: int, world: World, map_name: str = MAP, kind: str = "random"
         ) -> list[AgentSpec]:
    rows = read_scen(DATA / f"scen-{kind}" / f"{map_name}-{kind}-{scen}.scen", n)
    return [AgentSpec(i, world.flat(r.start), 1, 1, (world.flat(r.goal),))
            for i, r in enumerate(rows)]


def references() -> dict[tuple[str, str, int, int], dict]:
    out = {}
    for r in csv.DictReader(open(DATA / "reference_soc_cbsh2rtc.csv")):
        out[(r["map"], r["scen_type"], int(r["scen_id"]), int(r["agents"]))] = r
    return out


def plan_ok(world: World, specs: list[AgentSpec], paths) -> bool:
    """The validator's verdict on the paths, checked again here, outside the solver."""
    from gcbha.planner.check import plan_violation
    return plan_violation(world, specs, paths) is None


def run(world: World, specs: list[AgentSpec], opts: cbs.Options, limit: float):
    """(result, wall seconds); the CPU seconds go to CPU[0] (on a loaded machine the wall
    clock, which the time limit counts, runs several times faster than this process)."""
    t0, c0 = time.perf_counter(), time.process_time()
    r = cbs.solve(world, specs, None, replace(opts, deadline=t0 + limit))
    CPU[0] = time.process_time() - c0
    return r, time.perf_counter() - t0


CPU = [0.0]


def one_shot(console: Console, world: World, scens: list[int], agents: list[int],
             solvers: list[str], limit: float) -> None:
    ref = references()
    console.print(f"one-shot optimal, {MAP} random, start: {load_avg()}", highlight=False)
    table = Table(title=f"{MAP}, random scens {scens[0]}..{scens[-1]}, optimal, {limit:.0f} s each")
    for col in ("solver", "agents", "optimal", "= ref soc", "ref optimal", "root = ref",
                "mean s", "max s", "mean HL nodes", "timeouts: best lb / ref",
                "worst overrun s"):
        table.add_column(col, justify="right", overflow="fold")
    for n in agents:
        for solver in solvers:
            ok = match = root_ok = ref_opt = 0
            times, hl, gaps, over = [], [], [], [0.0]
            for s in scens:
                r, dt = run(world, load(s, n, world), OPTIONS[solver], limit)
                rr = ref.get((MAP, "random", s, n), {})
                ref_opt += int(rr.get("optimal") == "1")
                root_ok += int(str(r.root_cost) == rr.get("sum_individual_shortest"))
                if r.status == "optimal":
                    ok += 1
                    times.append(dt)
                    hl.append(r.expanded)
                    match += int(str(r.cost) == rr.get("soc"))
                else:
                    over.append(dt - limit)
                    if rr.get("lower_bound"):
                        gaps.append(f"{r.lower_bound}/{rr['lower_bound']}")
                console.print(f"  {solver} n={n} scen {s}: {r.status} soc={r.cost} "
                              f"lb={r.lower_bound} ref={rr.get('soc')} (optimal="
                              f"{rr.get('optimal')}) nodes={r.expanded} {dt:.2f}s "
                              f"(cpu {CPU[0]:.2f}s) {r.reason}", highlight=False)
            table.add_row(solver, str(n), f"{ok}/{len(scens)}", str(match), str(ref_opt),
                          str(root_ok), f"{statistics.mean(times):.2f}" if times else "-",
                          f"{max(times):.2f}" if times else "-",
                          f"{statistics.mean(hl):.1f}" if hl else "-", " ".join(gaps) or "-",
                          f"{max(over):.2f}")
    console.print(table)
    console.print(f"end: {load_avg()}", highlight=False)


def ablation_configs() -> dict[str, cbs.Options]:
    out = {"full": cbs.DSFC}
    for sw in cbs.SWITCHES:
        flipped = not getattr(cbs.DSFC, sw)
        out[f"{'+' if flipped else '-'}{sw}"] = replace(cbs.DSFC, **{sw: flipped})
    # the flag set of the solver before the WDG and target reasoning existed
    out["DS+PC+BP+R+C"] = replace(cbs.DSFC, disjoint=True, wdg=False, target=False)
    out["plain CBS"] = cbs.PLAIN
    return out


def ablation(console: Console, world: World, scens: list[int], n: int, limit: float,
             only: list[str] | None) -> None:
    ref = references()
    configs = ablation_configs()
    if only:
        configs = {k: v for k, v in configs.items() if k in only or k == "full"}
    console.print(f"ablation, {MAP} random, {n} agents, start: {load_avg()}", highlight=False)
    res: dict[str, dict[int, tuple]] = {}
    for name, opts in configs.items():
        res[name] = {}
        for s in scens:
            r, dt = run(world, load(s, n, world), opts, limit)
            res[name][s] = (r.status, r.cost, r.expanded, dt, r.ll.calls)
            console.print(f"  {name} scen {s}: {r.status} soc={r.cost} nodes={r.expanded} "
                          f"ll={r.ll.calls} {dt:.2f}s (cpu {CPU[0]:.2f}s)", highlight=False)
    table = Table(title=f"ablation: {MAP} random scens {','.join(map(str, scens))}, {n} agents, "
                        f"{limit:.0f} s each; nodes, calls and time summed over the scens both "
                        "this config and full solved")
    for col in ("config", "optimal", "= ref soc", "both solved", "HL nodes", "full's HL nodes",
                "low-level calls", "s", "full's s"):
        table.add_column(col, justify="right")
    full = res["full"]
    for name in res:
        mine = res[name]
        ok = sum(1 for s in scens if mine[s][0] == "optimal")
        eq = sum(1 for s in scens if mine[s][0] == "optimal" and str(mine[s][1]) ==
                 ref.get((MAP, "random", s, n), {}).get("soc"))
        both = [s for s in scens if mine[s][0] == "optimal" and full[s][0] == "optimal"]
        table.add_row(name, f"{ok}/{len(scens)}", str(eq), str(len(both)),
                      str(sum(mine[s][2] for s in both)), str(sum(full[s][2] for s in both)),
                      str(sum(mine[s][4] for s in both)), f"{sum(mine[s][3] for s in both):.1f}",
                      f"{sum(full[s][3] for s in both):.1f}")
    console.print(table)
    console.print(f"end: {load_avg()}", highlight=False)


def focal_configs(w: float, ablate: bool) -> dict[str, cbs.Options]:
    base = cbs.focal(w)
    out = {"focal": base}
    if ablate:
        for sw in ("repair", "target", "wdg", "bypass", "seed", "focal_lifo"):
            if not hasattr(base, sw):
                continue  # an older checkout (--old) without the switch
            flipped = not getattr(base, sw)
            out[f"{'+' if flipped else '-'}{sw}"] = replace(base, **{sw: flipped})
        if hasattr(base, "ll_w"):
            out["ll_w=1"] = replace(base, ll_w=1.0)
        if hasattr(base, "ll_focal_cap"):
            out["no ll_focal_cap"] = replace(base, ll_focal_cap=None)
        out["plain ECBS"] = replace(cbs.PLAIN, w=w)
    return out


def focal(console: Console, world: World, scens: list[int], agents: list[int], w: float,
          limit: float, ablate: bool = False, only: list[str] | None = None) -> None:
    ref = references()
    configs = focal_configs(w, ablate)
    if only:
        configs = {k: v for k, v in configs.items() if k in only or k == "focal"}
    console.print(f"focal w={w}, {MAP} random, start: {load_avg()}", highlight=False)
    summary = Table(title=f"focal (ecbs) w={w}: {MAP} random scens {scens[0]}..{scens[-1]}, "
                          f"{limit:.0f} s each; lb - dist: bound above the sum of distances")
    for col in ("config", "agents", "bounded", "valid", "max cost / lb", "mean cost / lb",
                "mean cost / ref", "mean lb - dist", "mean s", "max s"):
        summary.add_column(col, justify="right")
    for n, (name, opts) in ((n, c) for n in agents for c in configs.items()):
        ratios, vs_ref, rises, times = [], [], [], []
        ok = valid = 0
        for s in scens:
            specs = load(s, n, world)
            dist = sum(world.hfield(sp.goals[0], 1)[sp.start] for sp in specs)
            r, dt = run(world, specs, opts, limit)
            rr = ref.get((MAP, "random", s, n), {})
            if r.status == "bounded":
                ok += 1
                valid += int(plan_ok(world, specs, r.paths))
                ratios.append(r.cost / r.lower_bound)
                rises.append(r.lower_bound - dist)
                times.append(dt)
                if rr.get("optimal") == "1":
                    vs_ref.append(r.cost / int(rr["soc"]))
            console.print(f"  {name} n={n} scen {s}: {r.status} cost={r.cost} "
                          f"lb={r.lower_bound} dist={dist} ref={rr.get('soc')} "
                          f"nodes={r.expanded} {dt:.2f}s (cpu {CPU[0]:.2f}s) {r.reason}",
                          highlight=False)
        summary.add_row(name, str(n), f"{ok}/{len(scens)}", f"{valid}/{ok}",
                        f"{max(ratios):.4f}" if ratios else "-",
                        f"{statistics.mean(ratios):.4f}" if ratios else "-",
                        f"{statistics.mean(vs_ref):.4f}" if vs_ref else "-",
                        f"{statistics.mean(rises):.1f}" if rises else "-",
                        f"{statistics.mean(times):.2f}" if times else "-",
                        f"{max(times):.2f}" if times else "-")
    console.print(summary)
    console.print(f"end: {load_avg()}", highlight=False)


def heldout(console: Console, max_agents: int, limit: float, maps: list[str] | None) -> None:
    """Every proven-optimal reference row up to `max_agents`, solved by dsfc-hcbs."""
    rows = [r for r in csv.DictReader(open(DATA / "reference_soc_cbsh2rtc.csv"))
            if r["optimal"] == "1" and int(r["agents"]) <= max_agents
            and (not maps or r["map"] in maps)]
    console.print(f"held-out reference rows: {len(rows)}, start: {load_avg()}", highlight=False)
    worlds: dict[str, World] = {}
    table = Table(title=f"dsfc-hcbs on every optimal reference row up to {max_agents} agents "
                        f"({limit:.0f} s each)")
    for col in ("map", "scen type", "agents", "rows", "optimal", "= ref soc", "root = ref",
                "max s"):
        table.add_column(col, justify="right")
    groups: dict[tuple, list] = {}
    for r in rows:
        m = r["map"]
        if m not in worlds:
            worlds[m] = World(GridMap.read_movingai(DATA / "maps" / f"{m}.map"))
        specs = load(int(r["scen_id"]), int(r["agents"]), worlds[m], m, r["scen_type"])
        res, dt = run(worlds[m], specs, cbs.DSFC, limit)
        groups.setdefault((m, r["scen_type"], int(r["agents"])), []).append(
            (res.status == "optimal", str(res.cost) == r["soc"],
             str(res.root_cost) == r["sum_individual_shortest"], dt))
        if res.status != "optimal" or str(res.cost) != r["soc"]:
            console.print(f"  MISS {m} {r['scen_type']} {r['scen_id']} n={r['agents']}: "
                          f"{res.status} soc={res.cost} ref={r['soc']} {dt:.1f}s {res.reason}",
                          highlight=False)
    tot = [0, 0, 0, 0]
    for (m, kind, n), g in sorted(groups.items()):
        a, b, c = (sum(x[k] for x in g) for k in range(3))
        tot = [tot[0] + len(g), tot[1] + a, tot[2] + b, tot[3] + c]
        table.add_row(m, kind, str(n), str(len(g)), str(a), str(b), str(c),
                      f"{max(x[3] for x in g):.2f}")
    table.add_row("all", "", "", str(tot[0]), str(tot[1]), str(tot[2]), str(tot[3]), "")
    console.print(table)
    console.print(f"end: {load_avg()}", highlight=False)


def scen_list(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out += list(range(int(a), int(b) + 1))
        else:
            out.append(int(part))
    return out


def nearest_task_targets(instance) -> dict[int, list[tuple[int, int]]]:
    """The agent free earliest takes the nearest open task it can carry (pickup, delivery)."""
    def man(a, b):
        return abs(a[0] - b[0]) + abs(a[1] - b[1])
    targets = {a.id: [] for a in instance.agents}
    pos = {a.id: a.pos for a in instance.agents}
    free_at = {a.id: 0.0 for a in instance.agents}
    open_tasks = list(instance.tasks)
    while open_tasks:
        aid = min(free_at, key=lambda k: (free_at[k], k))
        agent = instance.agent(aid)
        fit = [t for t in open_tasks if agent.carries(t.cargo) and t.request <= agent.capacity]
        task = min(fit or open_tasks, key=lambda t: (man(t.pickup, pos[aid]), t.id))
        open_tasks.remove(task)
        targets[aid] += [task.pickup, task.delivery]
        free_at[aid] += (man(pos[aid], task.pickup) + man(task.pickup, task.delivery)) / agent.speed
        pos[aid] = task.delivery
    return targets


def lifelong_case(console: Console, cases: list[tuple[int, int]], solver: str, limit: float,
                  seeds: int) -> None:
    table = Table(title=f"lifelong, 80x80 warehouse, nearest-task routes, first legs by {solver}")
    for col in ("agents", "tasks", "seed", "solver used", "valid", "SoC (ticks)", "makespan",
                "replans", "s"):
        table.add_column(col, justify="right", overflow="fold")
    for n, m in cases:
        for seed in range(seeds):
            inst = generate_instance(np.random.default_rng(seed), n, m)
            targets = nearest_task_targets(inst)
            t0 = time.perf_counter()
            try:
                p = plan(inst.grid, inst.agents, targets,
                         budget=Budget(solver=solver, time_limit=limit))
            except Exception as exc:  # reported, the benchmark goes on
                table.add_row(str(n), str(m), str(seed), f"failed: {exc}"[:60], "-", "-", "-",
                              "-", f"{time.perf_counter() - t0:.1f}")
                continue
            dt = time.perf_counter() - t0
            v = validate(inst.grid, inst.agents, {a.id: a.moves for a in p.agents}, p.tick,
                         targets)
            table.add_row(str(n), str(m), str(seed), p.solver, "yes" if not v else str(v[0]),
                          str(p.soc), str(p.makespan), str(p.replans), f"{dt:.1f}")
    console.print(table)


def legs_case(console: Console, agents: int, tasks: int, map_name: str, horizon: float,
              limit: float, seed: int) -> dict:
    """The service's leg requests for nearest-task routes (see the module docstring), until
    `horizon` time units or `limit` wall seconds of planning."""
    import hashlib
    import heapq
    import resource

    from gcbha.swarm.service import fleet_planner

    grid = GridMap.read_movingai(DATA / "maps" / f"{map_name}.map")
    inst = generate_instance(np.random.default_rng(seed), agents, tasks, grid=grid)
    t0 = time.perf_counter()
    lp = fleet_planner(inst)
    built = time.perf_counter() - t0
    routes = nearest_task_targets(inst)
    fleet = {a.id: a for a in inst.agents}
    pos = {a.id: a.pos for a in inst.agents}
    nxt = dict.fromkeys(fleet, 0)
    events = [(0.0, a.id) for a in inst.agents]
    digest = hashlib.sha256()
    served = ok = 0
    spent = slowest = now = 0.0
    while events and spent < limit:
        now, aid = heapq.heappop(events)
        if now > horizon:
            break
        route, a = routes[aid], fleet[aid]
        if nxt[aid] >= len(route):
            continue
        q0 = time.perf_counter()
        leg = lp.request(aid, a.size, a.speed, pos[aid], now, route[nxt[aid]:nxt[aid] + 2])
        dt = time.perf_counter() - q0
        spent, slowest, served = spent + dt, max(slowest, dt), served + 1
        digest.update(repr((aid, now, leg.ok, leg.moves, sorted(leg.due.items()))).encode())
        if not leg.ok:
            heapq.heappush(events, (now + 1.0, aid))
            continue
        ok += 1
        lp.confirm(aid)
        nxt[aid] += 2
        if leg.moves:
            pos[aid] = (leg.moves[-1][4], leg.moves[-1][5])
        heapq.heappush(events, (max(now + 0.5, leg.moves[-1][3] * leg.tick if leg.moves
                                    else now + 0.5), aid))
    out = {"agents": agents, "tasks": tasks, "map": map_name, "built_s": round(built, 2),
           "requests": served, "ok": ok, "ms_per_request": round(1e3 * spent / max(served, 1), 1),
           "slowest_ms": round(1e3 * slowest), "swarm_time": round(now, 1),
           "peak_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
           "digest": digest.hexdigest()[:16]}
    console.print(f"legs: {out}", highlight=False)
    print("LEGS " + json.dumps(out), flush=True)
    return out


def legs_ratios(console: Console, mine: list[dict], baseline_out: str) -> None:
    """This code's `legs` figures against the baseline's (its LEGS lines), as ratios."""
    old = [json.loads(line[5:]) for line in baseline_out.splitlines() if line.startswith("LEGS ")]
    for new, was in zip(mine, old):
        same = "same paths" if new["digest"] == was["digest"] else \
            "DIFFERENT paths" if new["requests"] == was["requests"] else \
            "not comparable (different request counts within the limit)"
        console.print(f"legs {new['agents']}:{new['tasks']} on {new['map']}: time per request "
                      f"old/new {was['ms_per_request'] / max(new['ms_per_request'], 1e-9):.2f}x, "
                      f"peak memory old/new {was['peak_mb'] / max(new['peak_mb'], 1):.2f}x, "
                      f"requests {was['requests']} / {new['requests']}; {same}", highlight=False)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("what", nargs="*", default=["oneshot", "ablation", "focal", "heldout"],
                    choices=("oneshot", "ablation", "focal", "heldout", "lifelong", "legs"))
    ap.add_argument("--scens", default="1-25", help="scenario ids: 1-10 or 1,4,7")
    ap.add_argument("--agents", default="100", help="agent counts (oneshot, ablation: first)")
    ap.add_argument("--solvers", default="dsfc-hcbs", help="oneshot: dsfc-hcbs,cbs")
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--configs", default="",
                    help="ablation, --focal-ablation: only these configs (and full / focal)")
    ap.add_argument("--focal-agents", default="200,300")
    ap.add_argument("--w", type=float, default=1.2)
    ap.add_argument("--focal-ablation", action="store_true", help="focal: each switch flipped")
    ap.add_argument("--max-agents", type=int, default=50, help="heldout: rows up to this many")
    ap.add_argument("--maps", default="", help="heldout: only these maps")
    ap.add_argument("--lifelong", default="20:50,20:100,20:200,50:50,50:100,50:200",
                    help="AGENTS:TASKS cases")
    ap.add_argument("--seeds", type=int, default=1, help="lifelong instances per case")
    ap.add_argument("--legs", default="200:400", help="legs: AGENTS:TASKS cases")
    ap.add_argument("--legs-map", default="warehouse-20-40-10-2-1", help="legs: the map")
    ap.add_argument("--legs-horizon", type=float, default=60.0,
                    help="legs: time units of requests (--time-limit: wall seconds of them)")
    ap.add_argument("--old", metavar="DIR", help="also run this older checkout, alongside")
    args = ap.parse_args()
    if args.old and not os.path.isfile(os.path.join(args.old, "planner", "cbs.py")):
        print(f"--old: {args.old} is not a gcbha checkout (no planner/cbs.py)", file=sys.stderr)
        raise SystemExit(2)
    baseline = start_baseline(args.old, sys.argv[1:]) if args.old else None
    console = Console(width=200)
    console.print(f"code: {Path(cbs.__file__).resolve().parent}", highlight=False)
    world = World(GridMap.read_movingai(DATA / "maps" / f"{MAP}.map"))
    scens = scen_list(args.scens)
    agents = [int(x) for x in args.agents.split(",")]
    if "oneshot" in args.what:
        one_shot(console, world, scens, agents, args.solvers.split(","), args.time_limit)
    if "ablation" in args.what:
        ablation(console, world, scens, agents[0], args.time_limit,
                 [c for c in args.configs.split(",") if c])
    if "focal" in args.what:
        focal(console, world, scens, [int(x) for x in args.focal_agents.split(",")], args.w,
              args.time_limit, args.focal_ablation, [c for c in args.configs.split(",") if c])
    if "heldout" in args.what:
        heldout(console, args.max_agents, args.time_limit,
                [m for m in args.maps.split(",") if m])
    if "lifelong" in args.what:
        cases = [tuple(int(v) for v in c.split(":")) for c in args.lifelong.split(",")]
        lifelong_case(console, cases, "dsfc-hcbs", args.time_limit, args.seeds)
    mine = []
    if "legs" in args.what:
        for c in args.legs.split(","):
            n, m = (int(v) for v in c.split(":"))
            mine.append(legs_case(console, n, m, args.legs_map, args.legs_horizon,
                                  args.time_limit, 1))
    if baseline is not None:
        proc, tmp = baseline
        out, err = proc.communicate()
        tmp.cleanup()
        if mine:
            legs_ratios(console, mine, out)
        console.print(f"\n--- baseline: {args.old} (old code, run alongside) ---", highlight=False)
        print(out, end="")
        if proc.returncode != 0:
            print(err[-2000:], end="")
            print(f"baseline run FAILED (exit {proc.returncode})")
            raise SystemExit(1)


def start_baseline(checkout: str, argv: list[str]):
    """The same command on an older checkout importable as `gcbha` (a child process)."""
    rest = argv_without_old(argv)
    tmp = tempfile.TemporaryDirectory()
    package_of(checkout, Path(tmp.name))  # (bin/'s modules at the package's top, as installed)
    proc = subprocess.Popen([sys.executable, os.path.abspath(__file__), *rest],
                            env={**os.environ, "GCBHA_BENCH_CODE": tmp.name,
                                 "GCBHA_MOVINGAI": str(DATA)},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return proc, tmp


if __name__ == "__main__":
    main()
