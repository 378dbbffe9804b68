"""The web view's cost: frames per wall second delivered to one WebSocket client at 100
robots, and the in-process swarm's wall time with and without the view.

    python bench/web.py [--agents 100] [--tasks 200] [--seed 1] [--reps 1] [--time-limit T]

Each rep runs the same swarm twice on the virtual clock at full speed (no pace: the run is
CPU-bound, so any cost of the view shows in its wall time), once without the view and once
with it serving a client, in alternating order, each run in a fresh process (so that neither
inherits the other's heap). The client runs in a process of its own (as a browser would)
and counts the frames it receives while the run lasts. A frame goes out on every beat of the
server's clock (ten a wall second) with what changed; the bench also counts the frames that
changed the map (robots, pieces or paths): on the virtual clock at full speed the swarm's
time stands still while its robots compute, and nothing on the map moves then.
"""
from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing as mp
import statistics
import time

from rich.console import Console
from rich.table import Table

from gcbha.scenarios.generate import seeded_instance
from gcbha.swarm.memory_fleet import run_inprocess
from gcbha.swarm.options import SwarmOptions
from gcbha.swarm.run import real_tasks
from gcbha.swarm.scenario import Scenario
from gcbha.transport.clock import run_virtual
from gcbha.web.groups import group_members
from gcbha.web.live import LiveModel
from gcbha.web.server import WebServer
from gcbha.web.sources import LiveSource


def client(url: str, ready, out) -> None:
    """A WebSocket client that reads every frame; sends (frames, frames that changed the
    map, bytes, first, last) of the frames after the hello."""
    from aiohttp import ClientSession

    async def main():
        frames, mapped, size, first, last = 0, 0, 0, None, None
        async with ClientSession() as http:
            async with http.ws_connect(url) as ws:
                ready.set()
                async for msg in ws:
                    data = json.loads(msg.data)
                    if data.get("kind") not in ("delta", "snapshot"):
                        continue
                    now = time.monotonic()
                    first = now if first is None else first
                    frames, size, last = frames + 1, size + len(msg.data), now
                    mapped += any(k in data for k in ("robots", "pieces", "paths"))
        out.put((frames, mapped, size, first, last))

    asyncio.run(main())


def isolated(args: tuple, out) -> None:
    """`one_run` in a process of its own (the compiled code loaded first, untimed)."""
    n, tasks, seed, web, limit = args
    one_run(seeded_instance(seed, 2, 2), seed, False)
    out.put(one_run(seeded_instance(seed, n, tasks), seed, web, limit))


def one_run(instance, seed: int, web: bool, limit: float | None = None) -> dict:
    options = SwarmOptions(seed=seed, time_limit=limit)
    if not web:
        t0, c0 = time.perf_counter(), time.process_time()
        facts, _ = run_virtual(run_inprocess(instance, options, Scenario()))
        return {"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0,
                "end": facts.end}
    pieces = {t.id: t for t in real_tasks(instance)}
    groups = group_members(instance, options)
    source = LiveSource(LiveModel(instance, pieces, options.online, groups))
    server = WebServer(source)
    server.start()
    ctx = mp.get_context("spawn")
    ready, out = ctx.Event(), ctx.Queue()
    proc = ctx.Process(target=client, args=(f"ws://127.0.0.1:{server.port}/ws", ready, out))
    proc.start()
    ready.wait(60)
    t0, c0 = time.perf_counter(), time.process_time()
    facts, _ = run_virtual(run_inprocess(instance, options, Scenario(), watch=source))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    server.stop()
    frames, mapped, size, first, last = out.get(timeout=60)
    proc.join(10)
    span = (last - first) if frames > 1 else float("nan")
    return {"wall": wall, "cpu": cpu, "end": facts.end,
            "fps": (frames - 1) / span if frames > 1 else 0.0,
            "map_fps": mapped / span if frames > 1 else 0.0,
            "kb_per_frame": size / max(frames, 1) / 1000, "dropped": server.stats.dropped}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--agents", type=int, default=100)
    ap.add_argument("--tasks", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--reps", type=int, default=1)
    ap.add_argument("--time-limit", type=float, default=None,
                    help="stop each run after T time units (default: the run's own end)")
    args = ap.parse_args()
    ctx = mp.get_context("spawn")
    plain, viewed = [], []
    for rep in range(args.reps):
        for web in ((False, True) if rep % 2 == 0 else (True, False)):
            out = ctx.Queue()
            proc = ctx.Process(target=isolated, args=((args.agents, args.tasks, args.seed,
                                                       web, args.time_limit), out))
            proc.start()
            (viewed if web else plain).append(out.get())
            proc.join()
    wall0 = statistics.median(r["wall"] for r in plain)
    wall1 = statistics.median(r["wall"] for r in viewed)
    table = Table(title=f"web view, {args.agents} robots, {args.tasks} orders, seed "
                        f"{args.seed}, {args.reps} rep(s), virtual clock at full speed")
    table.add_column("figure")
    table.add_column("value", justify="right")
    table.add_row("swarm wall s without the view (median)", f"{wall0:.2f}")
    table.add_row("swarm wall s with the view and a client (median)", f"{wall1:.2f}")
    table.add_row("slowdown", f"{wall1 / wall0 - 1:+.1%}")
    cpu0 = statistics.median(r["cpu"] for r in plain)
    cpu1 = statistics.median(r["cpu"] for r in viewed)
    table.add_row("swarm process CPU s without / with the view (median)",
                  f"{cpu0:.2f} / {cpu1:.2f} ({cpu1 / cpu0 - 1:+.1%})")
    table.add_row("frames per wall second at the client (median)",
                  f"{statistics.median(r['fps'] for r in viewed):.1f}")
    table.add_row("of them changing the map (median)",
                  f"{statistics.median(r['map_fps'] for r in viewed):.1f}")
    table.add_row("kB per frame (median)",
                  f"{statistics.median(r['kb_per_frame'] for r in viewed):.1f}")
    table.add_row("frames dropped (total)", str(sum(r["dropped"] for r in viewed)))
    table.add_row("run's end (time units)", f"{plain[0]['end']:.1f}")
    Console().print(table)


if __name__ == "__main__":
    main()
