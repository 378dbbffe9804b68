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

    python bench/swarm.py --scale [--agents 10,50,100,200] [--tasks 200] [--horizon 60]
        [--old DIR]

`--scale`: wall time per simulated time unit against robots and orders. Each run is a
child process (its own peak memory): the in-process swarm on the same seeded instance,
clean, for `--horizon` time units (or until done). With `--old DIR` (a checkout of older
code, e.g. `git worktree add /tmp/old-swarm 31449a6`) every point is also measured with
that code, importable as `gcbha` first, and the ratio new/old printed. The machine's load
average is printed with every row: the figures are wall times.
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

import numpy as np

if os.environ.get("GCBHA_BENCH_CODE"):  # --old: this process measures that checkout instead
    sys.meta_path = [f for f in sys.meta_path if "editable" not in repr(f)]
    sys.path.insert(0, os.environ["GCBHA_BENCH_CODE"])

try:
    from gcbha.swarm.memory_fleet import run_inprocess
    from gcbha.swarm.options import SwarmOptions
    from gcbha.swarm.scenario import Scenario, load_scenario
except ImportError:  # the code before gcbha.swarm existed (the baseline of issue 18)
    from gcbha.agents.launcher import SwarmOptions
    from gcbha.agents.scenario import Scenario, load_scenario
    from gcbha.agents.swarm import run_inprocess
try:
    from gcbha.swarm.process import collect_less  # what `gcbha-swarm` runs with
except ImportError:  # older code: the collector's defaults
    def collect_less() -> None:
        pass
try:
    from gcbha.agents.swarm_config import RELAY_MODES
except ImportError:  # older code
    from gcbha.agents.member import RELAY_MODES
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


def measure(n_agents: int, n_tasks: int, seed: int, horizon: float | None) -> dict:
    """One clean in-process run to `horizon` (None: until done): wall seconds per time unit
    of the virtual clock, and this process's peak memory."""
    instance = generate_instance(np.random.default_rng(seed), n_agents, n_tasks)
    wall0 = time.perf_counter()
    options = SwarmOptions(seed=seed, time_limit=horizon)
    facts, _ = run_virtual(run_inprocess(instance, options, Scenario()))
    wall = time.perf_counter() - wall0
    return {"wall_s": wall, "end": facts.end, "per_unit": wall / max(facts.end, 1e-9),
            "consensus_t": facts.consensus_at,
            "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "code": os.path.dirname(os.path.dirname(os.path.realpath(run_virtual.__code__
                                                                     .co_filename)))}


def measured(code: str | None, n: int, m: int, seed: int, horizon: float | None
             ) -> dict | None:
    """`measure` in a child process, with `code` (a checkout) importable as `gcbha` first
    (None: this code); None when the child failed (its stderr is printed)."""
    env = dict(os.environ)
    argv = [sys.executable, os.path.abspath(__file__), "--measure", f"{n},{m}",
            "--seed", str(seed), "--horizon", str(horizon or 0)]
    with tempfile.TemporaryDirectory() as tmp:
        if code is not None:
            os.symlink(os.path.abspath(code), os.path.join(tmp, "gcbha"))
            env["GCBHA_BENCH_CODE"] = tmp
        else:
            env.pop("GCBHA_BENCH_CODE", None)
        done = subprocess.run(argv, env=env, capture_output=True, text=True)
    found = [line for line in done.stdout.splitlines() if line.startswith("RESULT ")]
    if done.returncode or not found:
        print(f"  the run of {code or 'this code'} at ({n}, {m}) failed "
              f"(exit {done.returncode}): {done.stderr[-1500:]}", flush=True)
        return None
    return json.loads(found[-1][len("RESULT "):])


def scale(args: argparse.Namespace) -> int:
    """`--scale`: the table of wall time per simulated time unit, new against old."""
    if args.old and not os.path.isdir(os.path.join(args.old, "agents")):
        print(f"--old: {args.old} is not a gcbha checkout (no agents/)", file=sys.stderr)
        return 2
    horizon = args.horizon if args.horizon > 0 else None
    print(f"wall time per simulated time unit, clean, seed {args.seed}, horizon "
          f"{horizon or 'until done'}; old: {args.old or '-'}")
    header = (f"{'robots':>6} {'orders':>6} {'t':>6} {'new s/tu':>9} {'new MB':>7} "
              f"{'old s/tu':>9} {'old MB':>7} {'new/old':>8}  load (1, 5, 15 min)")
    print(header)
    print("-" * len(header), flush=True)
    failed = False
    for n in args.agents:
        for m in args.tasks:
            new = measured(None, n, m, args.seed, horizon)
            old = measured(args.old, n, m, args.seed, horizon) if args.old else None
            failed |= new is None or (args.old is not None and old is None)
            ratio = (new["per_unit"] / old["per_unit"]) if new and old else None
            load = " ".join(f"{x:.2f}" for x in os.getloadavg())
            print(f"{n:>6} {m:>6} {fmt(new and new['end'], '6.1f')} "
                  f"{fmt(new and new['per_unit'], '9.3f')} {fmt(new and new['peak_mb'], '7.0f')} "
                  f"{fmt(old and old['per_unit'], '9.3f')} {fmt(old and old['peak_mb'], '7.0f')} "
                  f"{fmt(ratio, '8.2f')}  {load}", flush=True)
            if old and old["code"] == new["code"]:
                print(f"  the old run imported {old['code']}, the same code as the new one")
                failed = True
    if failed:
        print("some runs failed (see above)")
    return 1 if failed else 0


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
    ap.add_argument("--scale", action="store_true",
                    help="wall time per simulated time unit against robots and orders "
                         "(--horizon 0: until done)")
    ap.add_argument("--old", metavar="DIR", help="with --scale: also measure this checkout")
    ap.add_argument("--measure", metavar="ROBOTS,ORDERS", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    collect_less()
    if args.measure:  # a child of --scale
        n, m = ints(args.measure)
        print("RESULT " + json.dumps(measure(n, m, args.seed, args.horizon or None)))
        return 0
    if args.scale:
        return scale(args)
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
