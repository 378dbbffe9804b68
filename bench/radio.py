"""The swarm over a radio that reaches only so far: messages, first consensus and service
against fleet size and range.

    python bench/radio.py [--agents 50,100,200] [--tasks-per-robot 2]
        [--radios range:20 range:40,shelves full]
        [--map warehouse|FILE.map] [--seed 1] [--time-limit T] [--figure radio.png]

Each point is one `gcbha-swarm` run in a child process (the in-process swarm on the virtual
clock, as a user runs it) on a generated instance with the paper's Table III parameters: the
default 80x80 warehouse, or a MovingAI map (`--map`). Printed per point: the fleet's radio
graph where the robots start (components and, for a connected one, its diameter in hops),
messages received per robot per time unit (every copy a robot's endpoint got, over the time
units the run lasted), the time unit of first consensus, pieces on time, whether the live
robots agree (in each group in reach at the end), conflicts, the run's wall time and peak
memory. The machine's load average is printed with every row: wall times depend on it.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from gcbha.scenarios.formats import load_instance
from gcbha.scenarios.sight import Sight
from gcbha.transport.radio import Radio, Reach


def make_instance(folder: Path, agents: int, tasks: int, seed: int, map_: str) -> Path:
    path = folder / f"i{agents}x{tasks}.json"
    if not path.exists():
        cmd = [sys.executable, "-m", "gcbha", "instance", "--seed", str(seed), "--agents",
               str(agents), "--tasks", str(tasks), "-o", str(path)]
        if map_ != "warehouse":
            cmd += ["--map", map_]
        subprocess.run(cmd, check=True, capture_output=True)
    return path


def run_point(instance: Path, radio: str, seed: int, limit: float | None) -> dict:
    cmd = [sys.executable, "-m", "gcbha", "swarm", "--instance", str(instance), "--json",
           "--seed", str(seed), "--radio", radio]
    if limit is not None:
        cmd += ["--time-limit", str(limit)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    try:
        summary = json.loads(done.stdout)
    except json.JSONDecodeError:
        raise SystemExit(f"bench/radio.py: the run of {instance} with --radio {radio} "
                         f"failed: {done.stderr.strip().splitlines()[-1:]}") from None
    summary["exit"] = done.returncode
    summary["bench_wall_s"] = wall
    summary["peak_mb"] = max(peak, before) / 1024
    return summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", default="50,100,200")
    ap.add_argument("--tasks-per-robot", type=float, default=2.0)
    ap.add_argument("--radios", nargs="+", default=["range:20", "range:40", "full"],
                    help="radios as --radio spells them")
    ap.add_argument("--map", default="warehouse")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--time-limit", type=float, default=None)
    ap.add_argument("--figure", default=None, help="write the figure (PNG) here")
    args = ap.parse_args()
    sizes = [int(a) for a in args.agents.split(",")]
    radios = [str(Radio.parse(r)) for r in args.radios]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        print(f"{'robots':>6} {'orders':>6} {'radio':>18} {'groups':>6} {'diam':>4} "
              f"{'recv/robot/tu':>13} {'consensus':>9} {'on time':>9} {'agree':>5} "
              f"{'confl':>5} {'wall s':>7} {'MB':>6} {'load':>5}")
        for n in sizes:
            tasks = max(1, round(n * args.tasks_per_robot))
            path = make_instance(folder, n, tasks, args.seed, args.map)
            inst = load_instance(path)
            xy = np.array([a.pos for a in inst.agents], dtype=float)
            for radio in radios:
                r = Radio.parse(radio)
                reach = Reach(r, None if r.shelves is None else Sight(inst.grid))
                groups = 1 if r.full else len(reach.components(xy))
                diameter = None if r.full or groups > 1 else reach.diameter(xy)
                s = run_point(path, radio, args.seed, args.time_limit)
                per = s["messages_received"] / n / max(s["swarm_time"], 1e-9)
                row = {"robots": n, "orders": tasks, "radio": radio, "groups": groups,
                       "diameter": diameter, "received_per_robot_tu": per,
                       "first_consensus_at": s["first_consensus_at"],
                       "pieces_on_time": s["pieces_on_time"], "pieces": s["pieces"],
                       "agree": s["live_robots_agree"], "conflicts": s["conflicts"],
                       "wall_s": s["bench_wall_s"], "peak_mb": s["peak_mb"],
                       "load": os.getloadavg()[0]}
                rows.append(row)
                print(f"{n:>6} {tasks:>6} {radio:>18} {groups:>6} "
                      f"{'-' if diameter is None else diameter:>4} {per:>13.1f} "
                      f"{'never' if s['first_consensus_at'] is None else s['first_consensus_at']:>9} "
                      f"{s['pieces_on_time']:>4}/{s['pieces']:<4} "
                      f"{'yes' if s['live_robots_agree'] else 'NO':>5} {s['conflicts']:>5} "
                      f"{s['bench_wall_s']:>7.1f} {s['peak_mb']:>6.0f} {row['load']:>5.2f}",
                      flush=True)
    if args.figure:
        figure(rows, sizes, radios, args.figure)


def figure(rows: list[dict], sizes: list[int], radios: list[str], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for radio in radios:
        pts = [r for r in rows if r["radio"] == radio]
        xs = [r["robots"] for r in pts]
        axes[0].plot(xs, [r["received_per_robot_tu"] for r in pts], "o-", label=radio)
        axes[1].plot(xs, [np.nan if r["first_consensus_at"] is None else r["first_consensus_at"]
                          for r in pts], "o-", label=radio)
        axes[2].plot(xs, [r["pieces_on_time"] / r["pieces"] for r in pts], "o-", label=radio)
    from matplotlib.ticker import NullFormatter

    for ax, title in zip(axes, ("messages received per robot per time unit",
                                "first consensus (time unit)",
                                "pieces on time by the run's end (share)")):
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("robots")
        ax.set_xscale("log")
        ax.set_xticks(sizes, [str(s) for s in sizes])
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.grid(alpha=0.3)
    axes[0].set_yscale("log")
    axes[2].set_ylim(0, 1.02)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"figure: {path}")


if __name__ == "__main__":
    main()
