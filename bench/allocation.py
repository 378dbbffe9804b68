"""Experiment 1's grid for the allocators: runtime, rounds, messages and total score.

    python bench/allocation.py [--points 20x10,50x10,...] [--reps 1] [--no-capacity]
                               [--algorithms gcbha,gcbha-100,cbga,cbba,ncar,central]
    python bench/allocation.py --optimal     # tiny instances against the exact optimum

Ratios are against cbga measured in the same run. Scores are evaluated (exact re-timing,
`gcbha.agents.evaluate`), never the allocator's own prediction.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from rich.console import Console
from rich.table import Table

from gcbha.agents.allocators import AllocConfig, allocate
from gcbha.agents.evaluate import evaluate
from gcbha.scenarios.generate import generate_instance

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
    args = ap.parse_args()
    console = Console()
    if args.optimal:
        return optimal_table(console, args.reps)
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
            vals = [allocate(inst, AllocConfig(a, seed=seed, max_trips=1,
                                               estimator="eq8")).total_score
                    for a in ("gcbha", "cbga", "cbba", "ncar", "central")]
            table.add_row(f"{m}×{n}", str(seed), f"{opt:.0f}", *(f"{v:.0f}" for v in vals),
                          f"{vals[0] / opt:.3f}" if opt else "-")
    console.print(table)


if __name__ == "__main__":
    main()
