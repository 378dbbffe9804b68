"""Experiment 1's grid for the allocators: runtime, rounds, messages and total score.

    python bench/allocation.py [--points 20x10,50x10,...] [--reps 1] [--no-capacity]
                               [--algorithms gcbha,gcbha-100,cbga,cbba,ncar,central]
    python bench/allocation.py --optimal     # tiny instances against the exact optimum
    python bench/allocation.py --versus DIR [--seeds 0-9] [--target-points 200x50]
        # gcbha with this code against the code of checkout DIR (e.g. `git worktree add
        # /tmp/old HEAD~1`), each seed run by both in child processes one after the other:
        # runtime and its ratio, orders and pieces on time, evaluated score and its ratio
    python bench/allocation.py --targets [--seeds 0-9] [--old /tmp/old-alloc]
        # the allocation targets: on Table III instances at (100, 50) and (200, 50), gcbha's
        # orders on time against the best baseline's, its evaluated score against cbga's and
        # the best, and its runtime as a ratio to cbga's in the same run (with --old, the same
        # ratio measured on another checkout, e.g. `git worktree add /tmp/old-alloc main`)

Ratios are against cbga measured in the same run. Scores are evaluated (exact re-timing,
`gcbha.agents.evaluate`), never the allocator's own prediction.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from gcbha.agents.allocators import AllocConfig, allocate
from gcbha.agents.evaluate import evaluate
from gcbha.scenarios.generate import generate_instance
from oldcode import package_of  # (bench/ is the script's own directory)

POINTS = "20x10,50x10,50x20,100x20,100x50,200x50,200x100"
ALGS = "gcbha,gcbha-100,cbga,cbba,ncar,central"


def config(name: str, seed: int, **kw) -> AllocConfig:
    if name == "gcbha-100":
        return AllocConfig("gcbha", request_group=100, seed=seed, **kw)
    return AllocConfig(name, seed=seed, **kw)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--points", default=POINTS)
    ap.add_argument("--algorithms", default=ALGS)
    ap.add_argument("--reps", type=int, default=1)
    ap.add_argument("--no-capacity", action="store_true")
    ap.add_argument("--optimal", action="store_true")
    ap.add_argument("--targets", action="store_true")
    ap.add_argument("--seeds", default="0-9", help="--targets: seeds, e.g. 0-9 or 0,3")
    ap.add_argument("--target-points", default="100x50,200x50")
    ap.add_argument("--versus", metavar="DIR", help="gcbha against the code of checkout DIR")
    ap.add_argument("--old", help="--targets: a checkout whose gcbha/cbga runtime ratio to "
                                  "measure in the same run")
    args = ap.parse_args()
    console = Console(width=220)
    if args.optimal:
        return optimal_table(console, args.reps)
    if args.versus:
        return versus(console, parse_seeds(args.seeds), args.target_points, args.versus)
    if args.targets:
        return targets(console, parse_seeds(args.seeds), args.target_points, args.old)
    table = Table(title=f"allocation, capacity {'off' if args.no_capacity else 'on'}, "
                        f"{args.reps} rep(s)")
    for col in ("tasks×agents", "algorithm", "runtime s", "rounds", "messages",
                "score (evaluated)", "score / cbga", "messages / cbga", "orders on time"):
        table.add_column(col, justify="right")
    for point in args.points.split(","):
        m, n = (int(v) for v in point.split("x"))
        rows = {}
        for alg in args.algorithms.split(","):
            vals = []
            for rep in range(args.reps):
                inst = generate_instance(np.random.default_rng(rep), n, m,
                                         capacity=not args.no_capacity)
                t = time.perf_counter()
                a = allocate(inst, config(alg, rep))
                wall = time.perf_counter() - t
                ev = evaluate(inst, a)
                vals.append((wall, a.stats.get("rounds", 0), a.stats.get("messages", 0),
                             ev.score, ev.orders_on_time))
            rows[alg] = np.mean(np.array(vals, dtype=float), axis=0)
        base = rows.get("cbga")
        for alg, (rt, rounds, msgs, score, un) in rows.items():
            table.add_row(f"{m}×{n}", alg, f"{rt:.3f}", f"{rounds:.0f}", f"{msgs:.0f}",
                          f"{score:.0f}",
                          f"{score / base[3]:.3f}" if base is not None and base[3] else "-",
                          f"{msgs / base[2]:.3f}" if base is not None and base[2] else "-",
                          f"{un:.1f}")
        console.print(table) if point == args.points.split(",")[-1] else None
    return None


def optimal_table(console: Console, reps: int) -> None:
    table = Table(title="one trip per agent, against the exact optimum (MILP)")
    for col in ("tasks×agents", "seed", "optimal", "gcbha", "cbga", "cbba", "ncar", "central",
                "gcbha / optimal"):
        table.add_column(col, justify="right")
    for m, n in ((5, 3), (6, 3), (8, 4)):
        for seed in range(max(reps, 3)):
            inst = generate_instance(np.random.default_rng(seed), n, m)
            opt = allocate(inst, AllocConfig("optimal", seed=seed)).total_score
            vals = [allocate(inst, AllocConfig(a, seed=seed, max_trips=1, trips="one",
                                               estimator="eq8")).total_score
                    for a in ("gcbha", "cbga", "cbba", "ncar", "central")]
            table.add_row(f"{m}×{n}", str(seed), f"{opt:.0f}", *(f"{v:.0f}" for v in vals),
                          f"{vals[0] / opt:.3f}" if opt else "-")
    console.print(table)


BASELINES = ("cbga", "ncar", "central", "ta-priority")

# Runs under any checkout (the old one too): runtimes of gcbha-50 and cbga on one instance.
RATIO_SCRIPT = """
import json, sys, time
import numpy as np
from gcbha.agents.allocators import AllocConfig, allocate
from gcbha.scenarios.generate import generate_instance
m, n, seed = (int(v) for v in sys.argv[1:4])
inst = generate_instance(np.random.default_rng(seed), n, m)
out = {}
for name, group in (("gcbha", 50.0), ("cbga", None)):
    t = time.perf_counter()
    allocate(inst, AllocConfig(name, request_group=group, seed=seed))
    out[name] = time.perf_counter() - t
print(json.dumps(out))
"""


# Runs under any checkout: gcbha's runtime, orders and pieces on time, evaluated score.
VERSUS_SCRIPT = """
import json, sys, time
import numpy as np
from gcbha.agents.allocators import AllocConfig, allocate
from gcbha.agents.evaluate import evaluate
from gcbha.scenarios.generate import generate_instance
m, n, seed = (int(v) for v in sys.argv[1:4])
inst = generate_instance(np.random.default_rng(seed), n, m)
t = time.perf_counter()
a = allocate(inst, AllocConfig("gcbha", seed=seed))
wall = time.perf_counter() - t
ev = evaluate(inst, a)
print(json.dumps({"s": wall, "orders": ev.orders_on_time, "pieces": ev.pieces_on_time,
                  "score": ev.score}))
"""


def versus(console: Console, seeds: list[int], points: str, old: str) -> None:
    """gcbha under this code and under checkout `old`, seed by seed, in child processes."""
    load = os.getloadavg()
    console.print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} (start)")
    tmp = tempfile.TemporaryDirectory()
    pkgs = {"old": package_of(old, Path(tmp.name) / "old"),
            "new": package_of(str(Path(__file__).resolve().parent.parent),
                              Path(tmp.name) / "new")}
    table = Table(title=f"gcbha, this code against {old}")
    for col in ("point", "seed", "old s", "new s", "new/old", "old on time", "new on time",
                "old pieces", "new pieces", "old score", "new score", "new/old score"):
        table.add_column(col, justify="right")
    for point in points.split(","):
        m, n = (int(v) for v in point.split("x"))
        total = {"old": 0.0, "new": 0.0}
        for seed in seeds:
            got = {}
            for name, pkg in pkgs.items():
                env = {**os.environ, "PYTHONPATH": str(pkg)}
                out = subprocess.run([sys.executable, "-c", VERSUS_SCRIPT, str(m), str(n),
                                      str(seed)], capture_output=True, text=True, env=env,
                                     cwd=pkg, check=True)
                got[name] = json.loads(out.stdout)
                total[name] += got[name]["s"]
            o, w = got["old"], got["new"]
            table.add_row(point, str(seed), f"{o['s']:.2f}", f"{w['s']:.2f}",
                          f"{w['s'] / o['s']:.2f}", str(o["orders"]), str(w["orders"]),
                          str(o["pieces"]), str(w["pieces"]), f"{o['score']:.0f}",
                          f"{w['score']:.0f}", f"{w['score'] / o['score']:.4f}")
        table.add_row(point, "all", f"{total['old']:.2f}", f"{total['new']:.2f}",
                      f"{total['new'] / total['old']:.2f}", *[""] * 7)
    console.print(table)
    load = os.getloadavg()
    console.print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} (end)")


def parse_seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(v) for v in text.split(",")]


def old_runtimes(checkout: str, m: int, n: int, seed: int, pkg: Path) -> dict:
    """gcbha's and cbga's runtimes measured by the code of another checkout."""
    env = {**os.environ, "PYTHONPATH": str(pkg)}
    out = subprocess.run([sys.executable, "-c", RATIO_SCRIPT, str(m), str(n), str(seed)],
                         capture_output=True, text=True, env=env, cwd=pkg, check=True)
    return json.loads(out.stdout)


def targets(console: Console, seeds: list[int], points: str, old: str | None) -> None:
    console.print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} "
                  f"{os.getloadavg()[2]:.2f} (start)")
    tmp = tempfile.TemporaryDirectory()
    pkg = package_of(old, Path(tmp.name)) if old else None
    table = Table(title="allocation targets (scores evaluated: exact re-timing)")
    for col in ("point", "seed", "gcbha on time", "best baseline on time", "ratio",
                "gcbha score", "cbga score", "best score", "gcbha / best", "gcbha s",
                "cbga s", "gcbha/cbga", "old gcbha/cbga"):
        table.add_column(col, justify="right")
    misses = []
    for point in points.split(","):
        m, n = (int(v) for v in point.split("x"))
        ratios, old_ratios = [], []
        for seed in seeds:
            inst = generate_instance(np.random.default_rng(seed), n, m)
            res = {}
            for alg in ("gcbha", *BASELINES):
                t = time.perf_counter()
                a = allocate(inst, config("gcbha-50" if alg == "gcbha" else alg, seed)
                             if alg != "gcbha" else AllocConfig("gcbha", request_group=50,
                                                                seed=seed))
                wall = time.perf_counter() - t
                if a.stats.get("converged") is False:
                    misses.append(f"{point} seed {seed}: {alg} did not converge")
                res[alg] = (evaluate(inst, a), wall)
            g, c = res["gcbha"][0], res["cbga"][0]
            best_on = max(res[b][0].orders_on_time for b in BASELINES)
            best_score = max(r[0].score for r in res.values())
            ratio = res["gcbha"][1] / res["cbga"][1]
            ratios.append(ratio)
            old_ratio = None
            if pkg is not None:
                o = old_runtimes(old, m, n, seed, pkg)
                old_ratio = o["gcbha"] / o["cbga"]
                old_ratios.append(old_ratio)
            on_ratio = g.orders_on_time / best_on if best_on else 1.0
            if on_ratio < 0.95:
                misses.append(f"{point} seed {seed}: orders on time {on_ratio:.3f} of the best")
            if g.score < c.score:
                misses.append(f"{point} seed {seed}: score below cbga's")
            if g.score < 0.95 * best_score:
                misses.append(f"{point} seed {seed}: score {g.score / best_score:.3f} of best")
            console.print(f"{point} seed {seed}: gcbha on time {g.orders_on_time}, best "
                          f"baseline {best_on}; score gcbha {g.score:.0f}, cbga {c.score:.0f}, "
                          f"best {best_score:.0f}; runtime gcbha/cbga {ratio:.2f}"
                          + ("" if old_ratio is None else f", old {old_ratio:.2f}")
                          + f"; load {os.getloadavg()[0]:.1f}")
            table.add_row(point, str(seed), str(g.orders_on_time), str(best_on),
                          f"{on_ratio:.3f}", f"{g.score:.0f}", f"{c.score:.0f}",
                          f"{best_score:.0f}", f"{g.score / best_score:.3f}",
                          f"{res['gcbha'][1]:.2f}", f"{res['cbga'][1]:.2f}", f"{ratio:.2f}",
                          "-" if old_ratio is None else f"{old_ratio:.2f}")
        table.add_row(point, "mean", "", "", "", "", "", "", "", "", "",
                      f"{np.mean(ratios):.2f}",
                      f"{np.mean(old_ratios):.2f}" if old_ratios else "-")
    console.print(table)
    console.print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} "
                  f"{os.getloadavg()[2]:.2f} (end)")
    if misses:
        console.print("targets missed:\n  " + "\n  ".join(misses))
    else:
        console.print("every target met on every instance")
    tmp.cleanup()


if __name__ == "__main__":
    main()
