"""Every fault scenario over many seeds, in-process: how often the live robots agree, pieces
delivered twice, pieces unaccounted for, conflicts, and the on-time share (of all pieces, and
against the clean run of the same instance and seed).

    python bench/faults.py [--seeds 100] [--agents 20] [--tasks 40] [--first-seed 100]
        [--scenario NAME ...] [--jobs 2]

Prints one row per scenario: "vs clean" is the mean over seeds of the on-time pieces against
the clean run's of the same seed, "of total" the same of the sums. And the load average (the machine is shared). Runs are on the
virtual clock, so the figures do not depend on the load; `--jobs` runs that many at once in
worker processes. The test suite keeps 8 seeds of 6 robots; this is the wider sweep.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

from gcbha.scenarios.generate import generate_instance
from gcbha.swarm.memory_fleet import run_inprocess
from gcbha.swarm.options import SwarmOptions
from gcbha.swarm.report import build_report
from gcbha.swarm.run import real_tasks
from gcbha.swarm.scenario import Scenario, builtin_names, load_scenario
from gcbha.transport.clock import run_virtual


def one(name: str | None, seed: int, agents: int, tasks: int) -> dict:
    inst = generate_instance(np.random.default_rng(seed), agents, tasks)
    ids = [a.id for a in inst.agents]
    sc = load_scenario(name, ids, np.random.default_rng(seed)) if name else Scenario()
    facts, _ = run_virtual(run_inprocess(inst, SwarmOptions(seed=seed), sc))
    report = build_report(inst, facts, "gcbha", sc.name)
    ex = report["execution"]
    views = report["final_views"]
    accounted = {e["piece"] for e in ex["delivered"] + ex["missed"] + ex["open"]}
    pieces = {t.id for t in real_tasks(inst)}
    return {"agree": bool(views) and all(v["winners"] == views[0]["winners"] for v in views),
            "duplicates": len(report["duplicates"]), "unaccounted": len(pieces - accounted),
            "conflicts": report["stats"]["conflicts"],
            "on_time": sum(1 for e in ex["delivered"] if not e["late"]), "pieces": len(pieces),
            "deaths": len(report["deaths"])}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--agents", type=int, default=20)
    ap.add_argument("--tasks", type=int, default=40)
    ap.add_argument("--scenario", action="append", default=None,
                    help="only these scenarios (repeatable; default: every built-in)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                    help="runs at once, in worker processes")
    args = ap.parse_args()
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    names = args.scenario or builtin_names()
    print(f"fault bench: {args.agents} robots x {args.tasks} orders, seeds {seeds.start}.."
          f"{seeds.stop - 1}, load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    t0 = time.perf_counter()
    jobs = [(name, s) for name in [None, *names] for s in seeds]
    runs: dict[str, dict[int, dict]] = {"clean": {}, **{n: {} for n in names}}
    from rich.progress import Progress
    with ProcessPoolExecutor(max_workers=args.jobs) as pool, \
            Progress(transient=True) as progress:
        bar = progress.add_task("fault runs", total=len(jobs))
        futures = {pool.submit(one, name, s, args.agents, args.tasks): (name, s)
                   for name, s in jobs}
        for f in as_completed(futures):
            name, s = futures[f]
            runs[name or "clean"][s] = f.result()
            progress.advance(bar)
    clean = runs["clean"]
    print(f"{'scenario':<18} {'agree':>7} {'dupl':>5} {'lost':>5} {'confl':>6} {'died':>5} "
          f"{'on time':>8} {'vs clean':>9} {'of total':>9}")
    for name, by_seed in runs.items():
        share = [r["on_time"] / r["pieces"] for r in by_seed.values() if r["pieces"]]
        rel = [by_seed[s]["on_time"] / clean[s]["on_time"] for s in seeds if clean[s]["on_time"]]
        print(f"{name:<18} {sum(r['agree'] for r in by_seed.values()):>3}/{len(by_seed):<3} "
              f"{sum(r['duplicates'] for r in by_seed.values()):>5} "
              f"{sum(r['unaccounted'] for r in by_seed.values()):>5} "
              f"{sum(r['conflicts'] for r in by_seed.values()):>6} "
              f"{sum(r['deaths'] for r in by_seed.values()):>5} "
              f"{statistics.mean(share):>8.0%} {statistics.mean(rel):>9.0%} "
              f"{sum(r['on_time'] for r in by_seed.values()) / max(1, sum(r['on_time'] for r in clean.values())):>9.0%}",
              flush=True)
    for name, by_seed in runs.items():  # which runs to look at again
        bad = {s: r for s, r in sorted(by_seed.items()) if not r["agree"] or r["duplicates"]
               or r["unaccounted"] or r["conflicts"] or r["deaths"]}
        for s, r in bad.items():
            print(f"  {name} seed {s}: agree {r['agree']}, duplicates {r['duplicates']}, "
                  f"unaccounted {r['unaccounted']}, conflicts {r['conflicts']}, "
                  f"deaths {r['deaths']}")
    print(f"{time.perf_counter() - t0:.0f} s, load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
