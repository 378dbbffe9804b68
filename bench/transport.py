"""Transport figures: Zenoh latency and throughput on loopback, in-memory bus throughput.

    python bench/transport.py [--pings 2000] [--flood 20000] [--quick]
        [--old-messages OLD/transport/messages.py] [--decode-only]

With `--old-messages` (the module of an older checkout, e.g. `git worktree add /tmp/old
main`), it also times decoding one signed state (3.6 KB of bids) with the old module and
this one, in the same run.

Zenoh runs use a real router process and a real probe process (``gcbha.transport.probe``);
"via router" means both ends are clients, so every message crosses the router; "peer mesh"
means both are peers, which talk directly once the router has introduced them.
Latencies are round trips (ping -> pong) measured in this process; one way is about half.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import statistics
import subprocess
import sys
import time

import numpy as np

from gcbha.transport.clock import run_virtual
from gcbha.transport.memory import MemoryBus
from gcbha.agents.protocol import BID_ROW
from gcbha.swarm.protocol import PROTOCOL
from gcbha.transport.messages import Decoder, Sender
from gcbha.transport.zenoh import ZenohTransport, free_port

ROWS: list[tuple[str, str]] = []


def row(name: str, value: str) -> None:
    ROWS.append((name, value))
    print(f"  {name:<58} {value}", flush=True)


def pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q))


class Proc:
    """A child process started with subprocess (never forked after zenoh.open)."""

    def __init__(self, *args: str) -> None:
        self.p = subprocess.Popen([sys.executable, *args], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                                  env={**os.environ, "RUST_LOG": "error"})

    def line(self) -> str:
        return self.p.stdout.readline().strip()

    def stop(self) -> None:
        if self.p.poll() is None:
            self.p.terminate()
        try:
            self.p.wait(15)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.wait(5)


def router() -> tuple[Proc, str]:
    port = free_port()
    r = Proc("-m", "gcbha.transport.router", "--port", str(port))
    return r, r.line()


def probe(ep: str, mode: str, *extra: str) -> Proc:
    p = Proc("-m", "gcbha.transport.probe", "--swarm", "bench", "--router", ep, "--mode", mode,
             *extra)
    line = p.line()
    if not line.startswith("READY"):
        raise RuntimeError(f"probe did not start: {line!r}")
    return p


async def pingpong(ep: str, mode: str, n: int, size: int) -> list[float]:
    echo = probe(ep, mode, "--name", "echo", "--echo")
    t = await ZenohTransport.open("bench", "bench", router=ep, mode=mode)
    try:
        loop = asyncio.get_running_loop()
        waiting: dict[bytes, asyncio.Future] = {}

        def on_pong(topic: str, payload: bytes) -> None:
            fut = waiting.pop(payload[:8], None)
            if fut is not None and not fut.done():
                fut.set_result(time.perf_counter())

        t.subscribe("pong", on_pong)
        await t.wait_for_subscribers("ping", 10)
        filler = bytes(max(0, size - 8))
        rtts = []
        for i in range(-50, n):  # 50 warm-up round trips
            tag = i.to_bytes(8, "big", signed=True)
            fut = waiting[tag] = loop.create_future()
            t0 = time.perf_counter()
            await t.publish("ping", tag + filler)
            try:
                t1 = await asyncio.wait_for(fut, 5)
            except TimeoutError:
                continue
            if i >= 0:
                rtts.append((t1 - t0) * 1e3)
        return rtts
    finally:
        await t.close()
        echo.stop()


async def request_reply(ep: str, n: int) -> list[float]:
    srv = probe(ep, "client", "--name", "srv", "--serve")
    t = await ZenohTransport.open("bench", "bench", router=ep, mode="client")
    try:
        for _ in range(20):
            try:
                await t.request("echo", b"warm", 2)
                break
            except Exception:
                await asyncio.sleep(0.1)
        out = []
        for _ in range(n):
            t0 = time.perf_counter()
            await t.request("echo", b"x" * 64, 5)
            out.append((time.perf_counter() - t0) * 1e3)
        return out
    finally:
        await t.close()
        srv.stop()


async def flood(ep: str, mode: str, n: int, size: int) -> tuple[int, float]:
    t = await ZenohTransport.open("sink", "bench", router=ep, mode=mode)
    got = 0
    first = last = 0.0
    try:
        def on_flood(topic: str, payload: bytes) -> None:
            nonlocal got, first, last
            now = time.perf_counter()
            if not got:
                first = now
            got += 1
            last = now

        t.subscribe("flood", on_flood)
        src = probe(ep, mode, "--name", "src", "--flood", str(n), "--size", str(size))
        deadline = time.monotonic() + 60
        while got < n and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
            if got and time.perf_counter() - last > 3:
                break
        src.stop()
        return got, (last - first) if got > 1 else float("nan")
    finally:
        await t.close()


def state_payload(sender: Sender, tasks: int) -> bytes:
    body = {"bids": np.array([(j, j % 50, 10.0 + j) for j in range(tasks)],
                             dtype=BID_ROW).tobytes(),
            "stamps": np.ones(50).tobytes(), "committed": [], "delivered": [],
            "dead": [], "status": "bidding"}
    return sender.encode("state", body, 0.0)


def memory_bus(endpoints: int, messages: int, faults: dict | None, decode: bool,
               tasks: int) -> tuple[int, float]:
    async def main() -> int:
        dec = Decoder("bench", protocol=PROTOCOL) if decode else None
        bus = MemoryBus("bench", np.random.default_rng(0), faults, decoder=dec)
        eps = [bus.endpoint(str(i)) for i in range(endpoints)]
        count = 0

        def on(topic: str, m: object) -> None:
            nonlocal count
            count += 1

        for ep in eps:
            (ep.subscribe_messages if decode else ep.subscribe)("state", on)
        senders = [Sender("bench", i, protocol=PROTOCOL) for i in range(endpoints)]
        payloads = [state_payload(s, tasks) for s in senders]
        for k in range(messages):
            i = k % endpoints
            await eps[i].publish("state", payloads[i] if not decode else
                                 state_payload(senders[i], tasks))
            if k % endpoints == endpoints - 1:
                await asyncio.sleep(0.01)
        await asyncio.sleep(5)
        return count

    t0 = time.perf_counter()
    count = run_virtual(main())
    return count, time.perf_counter() - t0


def state_body(rows: int = 150, fleet: int = 50) -> dict:
    """A robot's state as the swarm sends it: `rows` bids packed (24 bytes each), stamps."""
    return {"bids": np.array([(j, j % fleet, 10.0 + j) for j in range(rows)],
                             dtype=BID_ROW).tobytes(),
            "stamps": np.ones(fleet).tobytes(), "committed": [[j, j % fleet] for j in range(20)],
            "delivered": list(range(10)), "dead": [[3, 0]], "status": "bidding"}


def decode_times(old_path: str | None, n: int) -> None:
    """Microseconds per decode (validated, signed) of one state, old module vs this one."""
    import importlib.util

    body = state_body()
    timings = {}
    new_dec = Decoder("bench", key="k", run="r", protocol=PROTOCOL, cache_size=0)
    new_payload = Sender("bench", 3, 0, "k", "r", protocol=PROTOCOL).encode("state", body, 1.0)
    cases = [("this checkout (msgspec)", new_dec, new_payload)]
    if old_path:
        spec = importlib.util.spec_from_file_location("old_messages", old_path)
        old = sys.modules["old_messages"] = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(old)
        old_dec = old.Decoder("bench", key="k", cache_size=0)
        old_sender = old.Sender("bench", 3, 0, "k")
        cases.insert(0, ("old schema language", old_dec, old_sender.encode("state", body, 1.0)))
    for label, dec, payload in cases:
        assert dec.decode(payload) is not None, label
        best = float("inf")
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(n):
                dec.decode(payload)
            best = min(best, (time.perf_counter() - t0) / n * 1e6)
        timings[label] = best
        row(f"decode a signed state of {len(payload)} B, {label}", f"{best:.1f} us")
    if len(timings) == 2:
        old_us, new_us = timings.values()
        row("decode time, old / this", f"{old_us / new_us:.2f}x")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pings", type=int, default=2000)
    ap.add_argument("--flood", type=int, default=20000)
    ap.add_argument("--size", type=int, default=256, help="payload bytes")
    ap.add_argument("--quick", action="store_true", help="a tenth of the work")
    ap.add_argument("--old-messages", default=None, metavar="FILE",
                    help="transport/messages.py of an older checkout, to time decoding against")
    ap.add_argument("--decode-only", action="store_true", help="only the decode timings")
    args = ap.parse_args()
    if args.quick:
        args.pings, args.flood = args.pings // 10, args.flood // 10
    print(f"gcbha transport bench: {os.cpu_count()} cores, payload {args.size} B, "
          f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    decode_times(args.old_messages, 2000 if args.quick else 20000)
    if args.decode_only:
        return 0

    r, ep = router()
    try:
        for mode, label in (("client", "via router (client-router-client)"),
                            ("peer", "peer mesh (peer-peer)")):
            rtts = asyncio.run(pingpong(ep, mode, args.pings, args.size))
            row(f"zenoh round trip {label}, median / p99",
                f"{statistics.median(rtts):.3f} / {pct(rtts, 99):.3f} ms  (n={len(rtts)})")
        rr = asyncio.run(request_reply(ep, max(100, args.pings // 4)))
        row("zenoh request/reply via router, median / p99",
            f"{statistics.median(rr):.3f} / {pct(rr, 99):.3f} ms  (n={len(rr)})")
        for mode in ("client", "peer"):
            got, secs = asyncio.run(flood(ep, mode, args.flood, args.size))
            row(f"zenoh throughput one way, {mode} mode, {args.size} B",
                f"{got / secs:,.0f} msg/s  ({got}/{args.flood} received)")
    finally:
        r.stop()

    for label, faults, decode in (("clean, raw bytes", None, False),
                                  ("clean, encoded + decoded + validated", None, True),
                                  ("lossy-30 (30% loss, 20-200 ms), raw", {"loss": 0.3,
                                   "delay_ms": [20, 200]}, False)):
        n_msgs = 20000 if not args.quick else 2000
        count, secs = memory_bus(10, n_msgs, faults, decode, tasks=100)
        row(f"memory bus, 10 endpoints, {label}",
            f"{count / secs:,.0f} deliveries/s  ({count} in {secs:.2f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
