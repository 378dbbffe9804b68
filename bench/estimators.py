"""Distance estimators against the exact grid distance on the default 80×80 warehouse.

Prints, per estimator, the mean and 95th-percentile relative error against exact over random
pairs of free cells, and the time per distance; and the time to build one exact distance field.

    python bench/estimators.py [--pairs 10000] [--seed 0]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from rich.console import Console
from rich.table import Table

from gcbha.planner.distance import Exact, make_estimator
from gcbha.scenarios.warehouse import warehouse


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--pairs", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    grid, layout = warehouse()
    rng = np.random.default_rng(args.seed)
    cells = grid.free_cells()
    idx = rng.integers(len(cells), size=(args.pairs, 2))
    pairs = [(cells[i], cells[j]) for i, j in idx if i != j]

    exact = Exact(grid)
    grid.moves(1)  # (built once, outside the timing)
    t = time.perf_counter()
    targets = {b for _, b in pairs}
    for b in targets:
        exact.field(b)
    field_ms = (time.perf_counter() - t) / len(targets) * 1e3
    truth = np.array([exact(a, b) for a, b in pairs])

    table = Table(title=f"estimators vs exact, {len(pairs)} random pairs of free cells "
                        f"(80×80 warehouse)")
    for col in ("estimator", "mean rel. error", "p95 rel. error", "max rel. error",
                "µs / distance"):
        table.add_column(col, justify="right")
    for name in ("euclid", "manhattan", "eq8", "exact"):
        est = make_estimator(name, grid, layout).d  # the estimator itself, not its memo
        t = time.perf_counter()
        values = np.array([est(a, b) for a, b in pairs])
        us = (time.perf_counter() - t) / len(pairs) * 1e6
        err = np.abs(values - truth) / truth
        table.add_row(name, f"{err.mean():.4%}", f"{np.percentile(err, 95):.4%}",
                      f"{err.max():.2%}", f"{us:.2f}")
    console = Console()
    console.print(table)
    console.print(f"exact distance field of the 80×80 map: {field_ms:.3f} ms per target "
                  f"(mean over {len(targets)} targets, scipy Dijkstra on the move graph)")


if __name__ == "__main__":
    main()
