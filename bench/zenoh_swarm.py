"""Multi-process swarm figures: wall time to first consensus, messages, memory per process,
beside the in-process swarm on the same instance.

    python bench/zenoh_swarm.py [--robots 10,25,50] [--tasks 100]
        [--time-unit 0.1] [--agents-per-process 1|K|auto] [--mode auto|peer|client] [--horizon 30]
        [--seed 1] [--no-memory] [--no-fork-server]

For each fleet size: one Table III instance (80×80 warehouse), then
- zenoh: `run_zenoh_swarm` with an embedded router, a planner process and one process per
  robot (or K per process; auto: the launcher's default, `auto_agents_per_process`), on the
  wall clock at `--time-unit` s per time unit. "wall" runs
  from time zero (all processes joined) to the first consensus as the launcher sees it on
  the bus (at most one rebroadcast period late); "start" is the time the processes took to
  join; "messages" the robot states the launcher had seen by consensus (each publication
  once); memory is each process's peak RSS (VmHWM, pages shared with other processes
  counted whole) and the mean peak PSS (shared pages divided among their users: what a
  process costs the machine; robots forked by the fork server share its imports); CPU is what the robot processes had
  used by time zero (startup, summed), what they used from time zero to consensus, and
  what the launcher (embedded router and observer) used meanwhile;
- memory: the in-process swarm on the virtual clock (bench/swarm.py's `run_memory`), same
  instance and seed: its swarm time, wall time and messages to first consensus.
Runs stop at `--horizon` time units. Message latency through the router: bench/transport.py.
"""
from __future__ import annotations

import argparse
import asyncio
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from swarm import fmt, ints, run_memory  # noqa: E402 - bench/swarm.py beside this file

from gcbha.swarm.options import SwarmOptions  # noqa: E402
from gcbha.swarm.scenario import Scenario  # noqa: E402
from gcbha.swarm.options import ZenohOptions  # noqa: E402
from gcbha.swarm.procs import usable_cores  # noqa: E402
from gcbha.swarm.zenoh_fleet import SwarmStartError, run_zenoh_swarm  # noqa: E402
from gcbha.scenarios.generate import generate_instance  # noqa: E402


def run_zenoh(instance, seed: int, time_unit: float, horizon: float, k: int,
              mode: str, fork_server: bool = True) -> dict:
    options = SwarmOptions(seed=seed, time_unit=time_unit, time_limit=horizon)
    zopts = ZenohOptions(agents_per_process=k, mode=mode, startup_timeout=300.0,
                         fork_server=fork_server)
    t = time.perf_counter()
    joined: list[float] = []

    def progress(p: dict) -> None:
        if "joining" not in p and not joined:
            joined.append(time.perf_counter() - t)

    facts, extra = asyncio.run(run_zenoh_swarm(instance, options, Scenario(), zopts, progress))
    robots = [p.peak_rss_kb / 1024 for p in extra["processes"] if p.ids]
    pss = [p.peak_pss_kb / 1024 for p in extra["processes"] if p.ids]
    planner = [p.peak_rss_kb / 1024 for p in extra["processes"] if not p.ids]
    cpu = extra.get("cpu", {})
    start, done = cpu.get("start", {}), cpu.get("consensus")
    return {"consensus_t": facts.consensus_at, "wall_s": extra["consensus_wall_s"],
            "cpu_start": start.get("robots"),
            "cpu_auction": done["robots"] - start["robots"] if done else None,
            "cpu_launcher": done["launcher"] - start["launcher"] if done else None,
            "messages": extra["consensus_messages"], "start_s": joined[0] if joined else None,
            "rss_mean": statistics.mean(robots) if robots else None,
            "rss_max": max(robots, default=None), "planner_rss": planner[0] if planner else None,
            "pss_mean": statistics.mean(pss) if pss else None,
            "processes": len(extra["processes"]), "sent": facts.transport.get("sent")}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=ints, default=[10, 25, 50])
    ap.add_argument("--tasks", type=int, default=100)
    ap.add_argument("--time-unit", type=float, default=0.1)
    ap.add_argument("--agents-per-process", default="1", metavar="K|auto",
                    type=lambda v: None if v == "auto" else int(v))
    ap.add_argument("--mode", default="auto", choices=("auto", "peer", "client"))
    ap.add_argument("--horizon", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-memory", action="store_true", help="skip the in-process runs")
    ap.add_argument("--no-fork-server", action="store_true",
                    help="start each robot process from scratch (the code before the fork "
                         "server did)")
    args = ap.parse_args(argv)
    header = (f"{'robots':>6} {'tasks':>5} {'swarm':<7} {'procs':>5} {'start s':>7} "
              f"{'swarm t':>7} {'wall s':>7} {'messages':>8} {'MB RSS mean/max/PSS':>19} "
              f"{'planner MB':>10} {'CPU s start/auction/launcher':>28}")
    per = "auto" if args.agents_per_process is None else args.agents_per_process
    print(f"time unit {args.time_unit} s, {per} robot(s) per process, {args.mode} mode, "
          f"{usable_cores()} cores, fork server {'off' if args.no_fork_server else 'on'}; "
          f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(header)
    print("-" * len(header), flush=True)
    for n in args.robots:
        instance = generate_instance(np.random.default_rng(args.seed), n, args.tasks)
        try:
            z = run_zenoh(instance, args.seed, args.time_unit, args.horizon,
                          args.agents_per_process, args.mode, not args.no_fork_server)
        except SwarmStartError as exc:
            print(f"{n:>6} {args.tasks:>5} {'zenoh':<7} did not start: {exc}", flush=True)
            continue
        print(f"{n:>6} {args.tasks:>5} {'zenoh':<7} {z['processes']:>5} "
              f"{fmt(z['start_s'], '7.1f')} {fmt(z['consensus_t'], '7.1f')} "
              f"{fmt(z['wall_s'], '7.2f')} {fmt(z['messages'], '8d')} "
              f"{fmt(z['rss_mean'], '5.0f')} / {fmt(z['rss_max'], '4.0f')} / "
              f"{fmt(z['pss_mean'], '4.0f')} "
              f"{fmt(z['planner_rss'], '10.0f')} {fmt(z['cpu_start'], '8.1f')} / "
              f"{fmt(z['cpu_auction'], '7.1f')} / {fmt(z['cpu_launcher'], '7.1f')}  load "
              f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}", flush=True)
        if not args.no_memory:
            m = run_memory(instance, Scenario(), args.seed, args.horizon)
            print(f"{n:>6} {args.tasks:>5} {'memory':<7} {1:>5} {'-':>7} "
                  f"{fmt(m['consensus_t'], '7.1f')} {fmt(m['wall_s'], '7.2f')} "
                  f"{fmt(m['messages'], '8d')} {'-':>19} {'-':>10}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
