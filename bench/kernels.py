"""What one merge and one bundle build cost, in this code and in other checkouts.

    python bench/kernels.py [--versus DIR[,DIR...]] [--point 200x50] [--seeds 0,1,2]

Each code (this checkout, then every DIR, e.g. `git worktree add /tmp/numpy HEAD~1` for the
numpy formulation of the same arrays, or an older checkout for the per-item Python loops)
runs gcbha's allocation of the Table III instance of each seed in a child process, with
`AuctionCore.receive` (and `receive_all`, per state it merges) and `AuctionCore.build_bundle`
timed call by call: the merges of received states and the bundle builds of a real auction,
not a synthetic loop. Printed: the calls, microseconds per merge and per build, the
allocation's CPU seconds, each as a ratio to this code, with the load average.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from rich.console import Console
from rich.table import Table

from oldcode import package_of  # (bench/ is the script's own directory)

# Runs under any checkout: the allocation, with the core's merges and builds timed (a
# merge is one received state, merged alone by `receive` or with others by `receive_all`).
SCRIPT = """
import json, sys, time
import numpy as np
from gcbha.agents import core as C
from gcbha.agents.allocators import AllocConfig, allocate
from gcbha.scenarios.generate import generate_instance
m, n = (int(v) for v in sys.argv[1].split("x"))
spent = {"receive": [0.0, 0], "build_bundle": [0.0, 0]}
inside = [False]
def timed(name, count):
    inner = getattr(C.AuctionCore, name)
    cell = spent["build_bundle" if name == "build_bundle" else "receive"]
    def run(self, *a):
        if inside[0]:
            return inner(self, *a)
        inside[0] = True
        t = time.perf_counter()
        try:
            return inner(self, *a)
        finally:
            inside[0] = False
            cell[0] += time.perf_counter() - t
            cell[1] += count(a)
    setattr(C.AuctionCore, name, run)
timed("build_bundle", lambda a: 1)
timed("receive", lambda a: 1)
if hasattr(C.AuctionCore, "receive_all"):
    timed("receive_all", lambda a: len(a[0]))
warm = generate_instance(np.random.default_rng(99), 5, 10)
allocate(warm, AllocConfig("gcbha", seed=0))  # (imports, and compiled code loaded)
for cell in spent.values():
    cell[:] = [0.0, 0]
cpu = 0.0
for seed in (int(v) for v in sys.argv[2].split(",")):
    inst = generate_instance(np.random.default_rng(seed), n, m)
    t = time.process_time()
    allocate(inst, AllocConfig("gcbha", seed=seed))
    cpu += time.process_time() - t
print(json.dumps({"cpu": cpu, **{k: v for k, v in spent.items()}}))
"""


def measure(checkout: Path, point: str, seeds: str, tmp: Path) -> dict:
    pkg = package_of(str(checkout), tmp / str(len(list(tmp.iterdir()))))
    env = {**os.environ, "PYTHONPATH": str(pkg)}
    out = subprocess.run([sys.executable, "-c", SCRIPT, point, seeds], capture_output=True,
                         text=True, env=env, cwd=pkg, check=True)
    return json.loads(out.stdout)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--versus", default="", help="other checkouts, comma-separated")
    ap.add_argument("--point", default="200x50", help="orders x agents")
    ap.add_argument("--seeds", default="0,1,2")
    args = ap.parse_args()
    console = Console(width=160)
    load = os.getloadavg()
    console.print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} (start)")
    codes = [Path(__file__).resolve().parent.parent] + [
        Path(d) for d in args.versus.split(",") if d]
    table = Table(title=f"gcbha at {args.point}, seeds {args.seeds}: per call")
    for col in ("code", "merges", "us / merge", "x", "builds", "us / build", "x",
                "CPU s", "x"):
        table.add_column(col, justify="right")
    with tempfile.TemporaryDirectory() as tmp:
        base = None
        for code in codes:
            got = measure(code, args.point, args.seeds, Path(tmp))
            per_merge = 1e6 * got["receive"][0] / max(got["receive"][1], 1)
            per_build = 1e6 * got["build_bundle"][0] / max(got["build_bundle"][1], 1)
            base = base or (per_merge, per_build, got["cpu"])
            table.add_row(str(code), str(got["receive"][1]), f"{per_merge:.1f}",
                          f"{per_merge / base[0]:.2f}", str(got["build_bundle"][1]),
                          f"{per_build:.0f}", f"{per_build / base[1]:.2f}",
                          f"{got['cpu']:.2f}", f"{got['cpu'] / base[2]:.2f}")
    console.print(table)
    load = os.getloadavg()
    console.print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} (end)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
