"""Our online swarm beside the LCBA warehouse system, on the peer's own maps and order streams.

    python bench/lcba_peer.py --peer DIR [--peer-python PY] [--maps warehouse_small,kiva]
        [--rates sweep-max,0.10] [--steps 1500] [--seed 42] [--mode full]
        [--comm-range max] [--window 500] [--save-instances DIR]

The peer is Shreyas0812/GCBBA-Warehouse-System (LCBA). It is NOT part of this repository,
and no code of it is copied here. It runs in a child process, with its own interpreter
(`--peer-python`, default DIR/.venv/bin/python; it needs numpy, pyyaml, networkx, tqdm,
scipy and matplotlib). That process imports the peer's experiment runner and calls
`run_single_steady_state_experiment` as its thesis sweep does (`get_experiment_configs`:
rerun interval, queue cap, initial tasks, planners), with allocation method `gcbha`, i.e.
LCBA. A subclass of its `MetricsOrchestrator` only keeps the instance, so that the stream
it generated can be read back: every task it injected (the initial ones at 0, then one per
induct station every round(1 / rate) steps, unless the station's queue was full), with
the induct and eject cells. What that child process runs is `DRIVER` below.

That recorded stream and the map become a `gcbha.instance/1` (`to_instance`). The grid
is the map's width × height with its obstacle regions blocked, its induct, eject and
charging cells free (the peer marks them over obstacles). Robots sit at its agent
positions, speed 1 (one cell per step, as the peer's), 1×1, capacity 1. Each task becomes
an order from its induct to its eject cell, released at its injection step, due `--window`
steps later, request 1, value 10. Our swarm runs it online (`gcbha swarm --online`, in
process, virtual clock, clean bus), stopped at the peer's horizon (`--steps`).

Throughput: the peer's own (tasks completed / steps). Ours is orders delivered by the
horizon / horizon. Cells per order: the peer's distance per completed task; ours,
executed moves per order delivered. Rates are per induct station per step. `sweep-max` is
the highest steady-state rate of the peer's sweep for the map (`--mode full`: 1.1 × its
capacity, robots / (mean service time × induct stations)).

What the two do not share: the peer's robots also drive to chargers when their energy runs
low (ours have no energy model); its BFS forbids a move between two adjacent induct (or
eject) cells, which our grid lets a robot make; it drops tasks arriving at a full induct
queue (they are not in the stream, so neither fleet sees them); and it has no deadlines
(ours drop an order `--window` steps after its release).

The full run (both maps, both rates, 1500 steps): `python bench/lcba_peer.py --peer DIR`.
On kiva (100 robots) each side takes long; `--steps` shortens both alike.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gcbha.flags import AT_LEAST_ONE, POSITIVE, SEED, Parser, output_dir
from gcbha.scenarios.formats import FormatError, instance_from_dict, instance_to_dict, save_instance
from gcbha.scenarios.grid import GridMap
from gcbha.scenarios.model import Agent, Instance, Params, Task
from gcbha.swarm.memory_fleet import run_inprocess
from gcbha.swarm.options import SwarmOptions
from gcbha.swarm.outcome import summarize
from gcbha.swarm.process import collect_less
from gcbha.swarm.report import build_report
from gcbha.swarm.scenario import Scenario
from gcbha.transport.clock import run_virtual

MAPS = {"warehouse_small": "gridworld_warehouse_small", "kiva": "gridworld_kiva"}
MODES = ("quick", "full", "stress")
VALUE = 10.0

# Run by the peer's interpreter: argv = peer dir, map config name, rate (or "sweep-max"),
# steps, seed, sweep mode, comm range (or "max"). Prints one line "RESULT {json}".
DRIVER = r'''
import contextlib, json, os, sys
peer, map_name, rate_arg, steps, seed, mode, comm = sys.argv[1:8]
steps, seed = int(steps), int(seed)
sys.path[:0] = [peer, os.path.join(peer, "experiments")]
os.chdir(peer)
import yaml
import run_experiments as rx
import run_single_experiment as rs
map_path = os.path.join(peer, "config", map_name + ".yaml")
with open(map_path) as f:
    params = yaml.safe_load(f)["create_gridworld_node"]["ros__parameters"]
w, h = params.get("grid_width", 30), params.get("grid_height", 30)
configs = rx.get_experiment_configs(
    mode, "ss_only", num_agents=len(params["agent_positions"]) // 4,
    num_induct=len(params["induct_stations"]) // 4, grid_w=w, grid_h=h, map_path=map_path,
    methods=["gcbba"])
rates = sorted({c["task_arrival_rate"] for c in configs})
ranges = sorted({c["comm_range"] for c in configs})
rate = max(rates) if rate_arg == "sweep-max" else float(rate_arg)
cr = max(ranges) if comm == "max" else float(comm)
cfg = next(c for c in configs if c["task_arrival_rate"] == max(rates)
           and c["comm_range"] == max(ranges))
held = {}
class Kept(rs.MetricsOrchestrator):
    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        held["orch"] = self
rs.MetricsOrchestrator = Kept
with contextlib.redirect_stdout(sys.stderr):
    m = rs.run_single_steady_state_experiment(
        config_path=map_path, config_name=cfg["config_name"], task_arrival_rate=rate,
        queue_max_depth=cfg["queue_max_depth"], warmup_timesteps=cfg["warmup_timesteps"],
        comm_range=cr, rerun_interval=cfg["rerun_interval"],
        stuck_threshold=cfg["stuck_threshold"], seed=seed, max_timesteps=steps,
        allocation_method="gcbba", initial_tasks=cfg["initial_tasks"],
        allocation_timeout_s=cfg["allocation_timeout_s"],
        wall_clock_limit_s=cfg["wall_clock_limit_s"], max_plan_time=max(200, w + h),
        path_planner=cfg["path_planner"], rhcr_replanning_period=cfg["rhcr_replanning_period"],
        charger_planner=cfg["charger_planner"], idle_planner=cfg["idle_planner"],
        task_planner=cfg["task_planner"])
o = held["orch"]
stream = [[int(j), float(o._task_injection_time[j])]
          + [int(v) for v in o.all_char_t[j][[0, 1, 3, 4]]] for j in sorted(o.all_char_t)]
print("RESULT " + json.dumps({
    "params": params, "rates": rates, "comm_ranges": ranges, "rate": rate, "comm_range": cr,
    "steps": int(o.current_timestep), "throughput": m.throughput,
    "completed": m.num_tasks_completed, "injected": m.total_tasks_injected,
    "dropped": m.tasks_dropped_by_queue_cap, "distance_per_task": m.distance_per_task,
    "wall_s": m.wall_time_seconds, "stream": stream}))
'''


class PeerError(RuntimeError):
    """The peer's run failed; `str()` is one line."""


@dataclass(frozen=True)
class PeerRun:
    """What the peer did and the stream it generated ([task, step, ix, iy, ex, ey] rows)."""

    params: dict
    rate: float
    sweep_rates: list[float]
    comm_range: float
    steps: int
    throughput: float
    completed: int
    injected: int
    dropped: int
    distance_per_task: float
    wall_s: float
    stream: list[list]


def run_peer(peer: Path, python: Path, map_name: str, rate: str, steps: int, seed: int,
             mode: str, comm: str) -> PeerRun:
    argv = [str(python), "-c", DRIVER, str(peer), MAPS[map_name], rate, str(steps), str(seed),
            mode, comm]
    done = subprocess.run(argv, capture_output=True, text=True)
    found = [ln for ln in done.stdout.splitlines() if ln.startswith("RESULT ")]
    if done.returncode or not found:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise PeerError(f"the peer's run on {map_name} failed (exit {done.returncode}): {last}")
    r = json.loads(found[-1][len("RESULT "):])
    return PeerRun(r["params"], r["rate"], r["rates"], r["comm_range"], r["steps"],
                   r["throughput"], r["completed"], r["injected"], r["dropped"],
                   r["distance_per_task"], r["wall_s"], r["stream"])


def peer_grid(params: dict) -> GridMap:
    """The map: obstacle regions (inclusive x, y ranges; one floor) blocked, then every
    station cell (induct, eject, charging) free, as the peer marks them."""
    w, h = int(params["grid_width"]), int(params["grid_height"])
    blocked = np.zeros((h, w), dtype=bool)
    obs = params.get("obstacle_regions", [])
    for k in range(0, len(obs) - 5, 6):
        x0, y0, x1, y1 = obs[k], obs[k + 1], obs[k + 3], obs[k + 4]
        blocked[max(0, min(y0, y1)):min(h, max(y0, y1) + 1),
                max(0, min(x0, x1)):min(w, max(x0, x1) + 1)] = True
    for key in ("induct_stations", "eject_stations", "charging_stations"):
        for x, y in _cells(params.get(key, [])):
            if 0 <= x < w and 0 <= y < h:
                blocked[y, x] = False
    return GridMap(blocked)


def _cells(flat: list) -> list[tuple[int, int]]:
    """[x, y, z, id, ...] as (x, y) cells."""
    return [(int(flat[k]), int(flat[k + 1])) for k in range(0, len(flat) - 3, 4)]


def to_instance(run: PeerRun, window: float, source: str) -> Instance:
    """The peer's map, robots and recorded stream as one of our instances (checked as
    `gcbha.instance/1` reads it back)."""
    grid = peer_grid(run.params)
    agents = [Agent(n, cell, capacity=1.0, speed=1, size=1)
              for n, cell in enumerate(_cells(run.params["agent_positions"]))]
    tasks = [Task(int(j), (ix, iy), (ex, ey), float(t), float(t) + window, 1.0, value=VALUE)
             for j, t, ix, iy, ex, ey in run.stream]
    inst = Instance(grid, agents, tasks, Params(lam=0.1, request_group=1.0, capacity=True),
                    generator={"peer": "Shreyas0812/GCBBA-Warehouse-System", "map": source,
                               "rate_per_station": run.rate, "steps": run.steps})
    return instance_from_dict(instance_to_dict(inst), source)


def run_ours(instance: Instance, seed: int, horizon: float) -> dict:
    """The online swarm on the stream, stopped at the peer's horizon."""
    wall = time.perf_counter()
    options = SwarmOptions(seed=seed, online=True, time_limit=horizon)
    facts, _ = run_virtual(run_inprocess(instance, options, Scenario()))
    report = build_report(instance, facts, options.algorithm, "clean")
    s = summarize(report)
    by = sum(1 for e in report["execution"]["delivered"] if e["t"] <= horizon + 1e-9)
    return {"delivered": by, "throughput": by / horizon, "on_time": s["pieces_on_time"],
            "cells_per_order": report["execution"]["actual_length"] / max(by, 1),
            "conflicts": s["conflicts"], "wall_s": time.perf_counter() - wall}


def main(argv: list[str] | None = None) -> int:
    ap = Parser(prog="bench/lcba_peer.py", description=__doc__.splitlines()[0])
    ap.add_argument("--peer", type=Path, required=True, metavar="DIR",
                    help="a clone of Shreyas0812/GCBBA-Warehouse-System")
    ap.add_argument("--peer-python", type=Path, metavar="PY",
                    help="the interpreter the peer runs under (default: DIR/.venv/bin/python)")
    ap.add_argument("--maps", type=_maps, default=list(MAPS))
    ap.add_argument("--rates", type=_rates, default=["sweep-max", "0.1"],
                    help="per induct station per step: numbers, or sweep-max")
    ap.add_argument("--steps", type=AT_LEAST_ONE, default=1500, help="the horizon (steps)")
    ap.add_argument("--seed", type=SEED, default=42)
    ap.add_argument("--mode", choices=MODES, default="full", help="the peer's sweep mode")
    ap.add_argument("--comm-range", type=_comm, default="max",
                    help="the peer's communication range (default: the largest of its sweep)")
    ap.add_argument("--window", type=POSITIVE, default=500.0,
                    help="steps from an order's release to its deadline (ours)")
    ap.add_argument("--save-instances", type=output_dir, metavar="DIR")
    args = ap.parse_args(argv)
    if not (args.peer / "experiments" / "run_single_experiment.py").is_file():
        ap.error(f"argument --peer: {args.peer} is not a clone of the LCBA warehouse system "
                 "(no experiments/run_single_experiment.py)")
    python = args.peer_python or args.peer / ".venv" / "bin" / "python"
    if not os.access(python, os.X_OK):
        ap.error(f"argument --peer-python: {python} is not an executable interpreter")
    collect_less()
    header = (f"{'map':<16} {'rate/st':>8} {'orders':>6} {'dropped':>7} {'steps':>5} "
              f"{'peer thr':>8} {'ours thr':>8} {'ratio':>6} {'peer c/o':>8} {'ours c/o':>8} "
              f"{'peer s':>7} {'ours s':>7}")
    print(header)
    print("-" * len(header), flush=True)
    for map_name in args.maps:
        for rate in args.rates:
            try:
                peer = run_peer(args.peer, python, map_name, rate, args.steps, args.seed,
                                args.mode, args.comm_range)
                inst = to_instance(peer, args.window, f"{map_name} at {rate}")
            except (PeerError, FormatError) as exc:
                print(f"bench/lcba_peer.py: {exc}", file=sys.stderr)
                return 1
            if args.save_instances:
                try:
                    folder = Path(args.save_instances)
                    folder.mkdir(parents=True, exist_ok=True)
                    save_instance(inst, folder / f"{map_name}-{peer.rate:g}-s{args.seed}.json")
                except OSError as exc:  # (an OutputError names the file and why)
                    print(f"bench/lcba_peer.py: {exc}", file=sys.stderr)
                    return 2
            ours = run_ours(inst, args.seed, float(peer.steps))
            ratio = ours["throughput"] / peer.throughput if peer.throughput else float("nan")
            print(f"{map_name:<16} {peer.rate:>8.4f} {len(inst.tasks):>6} {peer.dropped:>7} "
                  f"{peer.steps:>5} {peer.throughput:>8.4f} {ours['throughput']:>8.4f} "
                  f"{ratio:>6.2f} {peer.distance_per_task:>8.1f} "
                  f"{ours['cells_per_order']:>8.1f} {peer.wall_s:>7.1f} {ours['wall_s']:>7.1f}",
                  flush=True)
    return 0


def _maps(text: str) -> list[str]:
    names = [x for x in text.split(",") if x]
    bad = [x for x in names if x not in MAPS]
    if bad or not names:
        import argparse
        raise argparse.ArgumentTypeError(f"{text!r}: choose from {', '.join(MAPS)}")
    return names


def _comm(text: str) -> str:
    return text if text == "max" else repr(POSITIVE(text))


def _rates(text: str) -> list[str]:
    out = []
    for x in (x for x in text.split(",") if x):
        out.append(x if x == "sweep-max" else repr(POSITIVE(x)))
    if not out:
        import argparse
        raise argparse.ArgumentTypeError("no rate given")
    return out


if __name__ == "__main__":
    raise SystemExit(main())
