"""Where the swarm loses service: per missed or late piece, why; the on-time share per run.

    python bench/service.py [--agents 50] [--tasks 100] [--seeds 1]
        [--scenarios clean,lossy-30,chaos,crash-3] [--old DIR]

With `--old DIR` (a checkout of older code, e.g. `git worktree add /tmp/old main`) the same
runs are measured with that code too, in a child process, and the on-time shares compared.

Each run is the in-process swarm (memory bus, virtual clock, deterministic) on a generated
Table III instance; the quick start is `--agents 50 --tasks 100 --seeds 1`, issue 17's fleet
`--agents 20 --tasks 40 --seeds 100-119`. On time: pieces delivered by their `t_end` over all
pieces. Each piece not on time gets one cause, the first that applies:

- robot died: its robot was declared dead or crashed before delivering it;
- never won: no robot ever committed it, and none held it when it expired;
- consensus late: a robot held it when it expired, but the swarm had not settled;
- won late: committed with an estimated delivery already after `t_end`;
- trip abandoned: the planner found its robot no path before the segment's deadline;
- executed slower: committed on time by the estimate, delivered late or not at all (the
  fleet's waits, re-plans and back-offs are printed beside);
- other: none of these (said so, never folded into another).

Targets (issues 14 and 17) are printed with the figures they are checked against.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter

import numpy as np

if os.environ.get("GCBHA_BENCH_CODE"):  # --old: this process measures that checkout instead
    sys.meta_path = [f for f in sys.meta_path if "editable" not in repr(f)]
    sys.path.insert(0, os.environ["GCBHA_BENCH_CODE"])

from gcbha.agents.executed import EventKind
from gcbha.scenarios.generate import generate_instance
from gcbha.swarm.memory_fleet import run_inprocess
from gcbha.swarm.options import SwarmOptions
from gcbha.swarm.report import build_report
from gcbha.swarm.scenario import Scenario, load_scenario
from gcbha.transport.clock import run_virtual

from oldcode import argv_without_old  # (bench/ is the script's own directory)

CAUSES = ("robot died", "never won", "consensus late", "won late", "trip abandoned",
          "executed slower", "other")
COUNTERS = ("plan_failures", "plan_timeouts", "replans", "replans_ahead", "late_departures",
            "early_stops", "extensions", "switches", "waits_away")


def seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def run_one(n_agents: int, n_tasks: int, scenario_name: str, seed: int,
            algorithm: str = "gcbha") -> dict:
    instance = generate_instance(np.random.default_rng(seed), n_agents, n_tasks)
    ids = [a.id for a in instance.agents]
    scenario = (Scenario() if scenario_name == "clean"
                else load_scenario(scenario_name, ids, np.random.default_rng(seed)))
    options = SwarmOptions(algorithm=algorithm, seed=seed)
    wall0 = time.perf_counter()
    facts, extra = run_virtual(run_inprocess(instance, options, scenario))
    report = build_report(instance, facts, options.algorithm, scenario_name)
    return {"causes": causes(facts, extra, report), "report": report,
            "wall_s": time.perf_counter() - wall0, "counters": counters(facts)}


def counters(facts) -> Counter:
    total: Counter = Counter()
    for rec in facts.records:
        for ex in rec.executed:
            for name in COUNTERS:
                total[name] += getattr(ex, name, 0)
    return total


def causes(facts, extra, report) -> dict:
    """The cause of every piece not delivered on time (see the module docstring)."""
    pieces = facts.pieces
    on_time = {d["piece"] for d in report["execution"]["delivered"] if not d["late"]}
    committed: dict[int, tuple[int, float]] = {}  # piece -> (robot, estimated delivery)
    abandoned: set[int] = set()
    for rec in facts.records:
        for ex in rec.executed:
            for p in ex.committed:
                if p.kind == "delivery":
                    committed[p.task.id] = (rec.agent.id, p.eta)
            abandoned.update(e.task for e in ex.of_kind(EventKind.ABANDONED))
    died = {r.agent.id for r in facts.records if not r.alive or len(r.executed) > 1}
    held: set[int] = set()
    for slot in extra["slots"].values():
        for actor in (*slot.history, slot.actor):
            held.update(t for ids in actor.member.items.expired_held.values()
                        for t in ids)
    out: Counter = Counter()
    for j, t in pieces.items():
        if j in on_time:
            continue
        if j in committed:
            rid, eta = committed[j]
            cause = ("robot died" if rid in died and j not in facts.deliveries else
                     "won late" if eta > t.t_end + 1e-9 else
                     "trip abandoned" if j in abandoned else "executed slower")
        else:
            cause = "consensus late" if j in held else "never won"
        out[cause] += 1
    return dict(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, default=50)
    ap.add_argument("--tasks", type=int, default=100)
    ap.add_argument("--seeds", type=seeds, default=[1])
    ap.add_argument("--scenarios", default="clean,lossy-30,chaos,crash-3")
    ap.add_argument("--algorithm", default="gcbha", choices=("gcbha", "cbga", "cbba"))
    ap.add_argument("--old", metavar="DIR", help="also measure this checkout (the baseline)")
    args = ap.parse_args(argv)
    if args.old and not os.path.isfile(os.path.join(args.old, "swarm", "run.py")):
        print(f"--old: {args.old} is not a gcbha checkout (no swarm/run.py)", file=sys.stderr)
        return 2
    print(f"load average (1, 5, 15 min): {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"{args.algorithm}, {args.agents} robots x {args.tasks} orders, seeds {args.seeds[0]}-{args.seeds[-1]}"
          f" ({len(args.seeds)}), in-process, virtual clock")
    names = args.scenarios.split(",")
    on_time: dict[str, list[float]] = {n: [] for n in names}
    per_seed: dict[tuple[str, int], float] = {}
    bad: list[str] = []
    head = (f"{'scenario':<10} {'seed':>4} {'pieces':>6} {'on time':>7} {'late':>4} "
            + " ".join(f"{c:>{max(len(c), 5)}}" for c in CAUSES)
            + f" {'confl':>5} {'agree':>5} {'wall s':>6}")
    print(head)
    print("-" * len(head), flush=True)
    totals: dict[str, Counter] = {n: Counter() for n in names}
    fleet: dict[str, Counter] = {n: Counter() for n in names}
    for name in names:
        for seed in args.seeds:
            r = run_one(args.agents, args.tasks, name, seed, args.algorithm)
            rep, ex = r["report"], r["report"]["execution"]
            n = len(ex["delivered"]) + len(ex["missed"]) + len(ex["open"])
            good = sum(not d["late"] for d in ex["delivered"])
            late = sum(d["late"] for d in ex["delivered"])
            views = [v["winners"] for v in rep["final_views"]]
            agree = all(v == views[0] for v in views)
            conflicts = rep["stats"]["conflicts"]
            share = good / n if n else 1.0
            on_time[name].append(share)
            per_seed[(name, seed)] = share
            totals[name].update(r["causes"])
            fleet[name].update(r["counters"])
            if conflicts or not agree:
                bad.append(f"{name} seed {seed}: {conflicts} conflicts, agree={agree}")
            print(f"{name:<10} {seed:>4} {n:>6} {good:>7} {late:>4} "
                  + " ".join(f"{r['causes'].get(c, 0):>{max(len(c), 5)}}" for c in CAUSES)
                  + f" {conflicts:>5} {'yes' if agree else 'NO':>5} {r['wall_s']:6.1f}",
                  flush=True)
    print()
    print("on-time share (pieces delivered by t_end / all pieces), mean over seeds; "
          "causes summed over seeds; fleet counters summed:")
    for name in names:
        mean = float(np.mean(on_time[name]))
        print(f"  {name:<10} {mean:6.1%}   " + ", ".join(
            f"{c}: {totals[name].get(c, 0)}" for c in CAUSES if totals[name].get(c)))
        print(f"  {'':<10}          " + ", ".join(f"{k} {fleet[name][k]}" for k in COUNTERS))
    print()
    print("targets:")
    if "clean" in names:
        clean = float(np.mean(on_time["clean"]))
        print(f"  clean on time >= 90%: {clean:.1%} -> {'met' if clean >= 0.9 else 'MISSED'}")
        for name, need in (("lossy-30", 0.9), ("chaos", 0.8), ("crash-3", None)):
            if name not in names:
                continue
            ratio = sum(per_seed[(name, s)] for s in args.seeds) / max(
                sum(per_seed[("clean", s)] for s in args.seeds), 1e-9)
            verdict = "" if need is None else (" -> met" if ratio >= need else " -> MISSED")
            goal = "" if need is None else f" (target >= {need:.0%})"
            print(f"  {name} on time / clean on time, same instances: {ratio:.1%}{goal}"
                  f"{verdict}; {name} alone {float(np.mean(on_time[name])):.1%}")
    print("  0 conflicts, live robots agree: " + ("met" if not bad else "MISSED: "
                                                   + "; ".join(bad)))
    if args.old:
        old = baseline(args.old, argv if argv is not None else sys.argv[1:])
        if old is None:
            print("baseline: the old code's run failed (its output is above)")
            return 1
        print("\nagainst the old code, same instances and seeds (on-time share, mean):")
        for name in names:
            was = float(np.mean([old[f"{name} {s}"] for s in args.seeds]))
            now = float(np.mean(on_time[name]))
            print(f"  {name:<10} old {was:6.1%}   new {now:6.1%}   ({now - was:+.1%})")
    print(f"load average (1, 5, 15 min): {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if os.environ.get("GCBHA_BENCH_CODE"):
        print("RESULT " + json.dumps({f"{n} {s}": v for (n, s), v in per_seed.items()}))
    return 1 if bad else 0


def baseline(checkout: str, argv: list[str]) -> dict | None:
    """The same bench with the old checkout importable as `gcbha` first (a child process)."""
    rest = argv_without_old(argv)
    with tempfile.TemporaryDirectory() as tmp:
        os.symlink(os.path.abspath(checkout), os.path.join(tmp, "gcbha"))
        done = subprocess.run([sys.executable, os.path.abspath(__file__), *rest],
                              env={**os.environ, "GCBHA_BENCH_CODE": tmp},
                              capture_output=True, text=True)
    print("\n--- baseline (old code) ---")
    lines = done.stdout.splitlines()
    print("\n".join(line for line in lines if not line.startswith("RESULT ")))
    found = [line for line in lines if line.startswith("RESULT ")]
    if not found:
        print(done.stderr[-2000:])
        return None
    return json.loads(found[-1][len("RESULT "):])


if __name__ == "__main__":
    sys.exit(main())
