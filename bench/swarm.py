"""In-process swarm figures: wall time to first consensus and messages, clean and lossy-30.

    python bench/swarm.py [--agents 10,50,100] [--tasks 100,200]
        [--scenarios clean,lossy-30] [--seed 1] [--horizon 40] [--relay auto|on|off]

Each run is the in-process swarm (`run_inprocess`, memory bus, virtual clock) on a
generated Table III instance (80×80 warehouse). "First consensus" is `run_swarm`'s: some
robot has committed and every live robot has committed or wins nothing. The run stops at
`--horizon` time units (the lifelong execution after the first consensus is not what this
measures); "wall" is the CPU-bound wall time from the start of the run to the tick at
which consensus was seen, "swarm t" the same on the virtual clock, "messages" what the bus
had sent by then (every publication counts once, whatever the number of receivers).
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from gcbha.swarm.options import SwarmOptions
from gcbha.agents.member import RELAY_MODES
from gcbha.swarm.scenario import Scenario, load_scenario
from gcbha.swarm.memory_fleet import run_inprocess
from gcbha.scenarios.generate import generate_instance
from gcbha.transport.clock import run_virtual


def ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x]


def run_one(n_agents: int, n_tasks: int, scenario_name: str, seed: int,
            horizon: float, relay: str = "auto") -> dict:
    instance = generate_instance(np.random.default_rng(seed), n_agents, n_tasks)
    ids = [a.id for a in instance.agents]
    scenario = (Scenario() if scenario_name == "clean"
                else load_scenario(scenario_name, ids, np.random.default_rng(seed)))
    return {"agents": n_agents, "tasks": n_tasks, "scenario": scenario_name,
            **run_memory(instance, scenario, seed, horizon, relay)}


def run_memory(instance, scenario: Scenario, seed: int, horizon: float,
               relay: str = "auto") -> dict:
    """One in-process run to `horizon`: first consensus (swarm time, wall, messages)."""
    ticks: dict[float, tuple[float, int]] = {}
    wall0 = time.perf_counter()

    def progress(p: dict) -> None:
        ticks[p["t"]] = (time.perf_counter() - wall0, p["sent"])

    options = SwarmOptions(seed=seed, time_limit=horizon, relay=relay)
    facts, _ = run_virtual(run_inprocess(instance, options, scenario, progress))
    at = facts.consensus_at
    wall, sent = ticks.get(at, (None, None)) if at is not None else (None, None)
    return {"consensus_t": at, "wall_s": wall, "messages": sent,
            "run_wall_s": time.perf_counter() - wall0}


def fmt(v, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=ints, default=[10, 50, 100])
    ap.add_argument("--tasks", type=ints, default=[100, 200])
    ap.add_argument("--scenarios", default="clean,lossy-30")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--relay", default="auto", choices=RELAY_MODES,
                    help="when robots re-send adopted news at once (SwarmConfig.relay)")
    ap.add_argument("--horizon", type=float, default=40.0,
                    help="time units each run lasts (consensus comes well before)")
    args = ap.parse_args(argv)
    header = (f"{'agents':>6} {'tasks':>5} {'scenario':<10} {'swarm t':>8} {'wall s':>8} "
              f"{'messages':>9} {'run s':>7}")
    print(header)
    print("-" * len(header), flush=True)
    for n in args.agents:
        for m in args.tasks:
            for sc in args.scenarios.split(","):
                r = run_one(n, m, sc, args.seed, args.horizon, args.relay)
                print(f"{n:>6} {m:>5} {sc:<10} {fmt(r['consensus_t'], '8.1f')} "
                      f"{fmt(r['wall_s'], '8.2f')} {fmt(r['messages'], '9d')} "
                      f"{r['run_wall_s']:7.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
