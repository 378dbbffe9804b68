"""The in-memory bus: delivery rules, faults on the virtual clock, traces, crash, requests."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from gcbha.swarm.protocol import PROTOCOL
from gcbha.transport.base import NoResponder, RequestFailed, RequestTimeout, TransportClosed
from gcbha.transport.clock import run_virtual
from gcbha.transport.memory import MemoryBus
from gcbha.transport.messages import Decoder, Message, encode


def bus(seed: int = 0, faults=None, **kw) -> MemoryBus:
    return MemoryBus("sw", np.random.default_rng(seed), faults, **kw)


def inbox(ep, prefix=""):
    got: list[tuple[str, bytes]] = []
    ep.subscribe(prefix, lambda t, p: got.append((t, p)))
    return got


def test_prefixes_and_no_self_delivery():
    async def main():
        b = bus()
        a, c = b.endpoint("a"), b.endpoint("c")
        state, everything, mine = inbox(c, "state"), inbox(c), inbox(a)
        for topic in ("state", "state/3", "stateful", "tasks"):
            await a.publish(topic, topic.encode())
        await asyncio.sleep(0)
        await asyncio.sleep(0)
        return state, everything, mine, b.stats

    state, everything, mine, stats = run_virtual(main())
    assert [t for t, _ in state] == ["state", "state/3"]
    assert [t for t, _ in everything] == ["state", "state/3", "stateful", "tasks"]
    assert mine == [] and stats.sent == 4 and stats.delivered == 4  # copies per endpoint


def test_delay_runs_on_the_virtual_clock_and_keeps_fifo():
    async def main():
        b = bus(faults={"delay": 2.5})
        a, c = b.endpoint("a"), b.endpoint("c")
        loop = asyncio.get_running_loop()
        times = []
        c.subscribe("x", lambda t, p: times.append((p, loop.time())))
        for i in range(5):
            await a.publish("x", bytes([i]))
        await asyncio.sleep(10)
        return times

    times = run_virtual(main())
    assert [p for p, _ in times] == [bytes([i]) for i in range(5)]
    assert {t for _, t in times} == {2.5}


def test_loss_duplication_reorder_counters():
    async def main():
        b = bus(3, {"loss": 0.3, "duplicate": 0.2, "reorder": 0.3, "delay": [0.01, 0.05]})
        a = b.endpoint("a")
        receivers = [b.endpoint(f"r{i}") for i in range(3)]
        got = [inbox(r) for r in receivers]
        for i in range(300):
            await a.publish("x", i.to_bytes(2, "big"))
        await asyncio.sleep(5)
        return b.stats, got

    stats, got = run_virtual(main())
    copies = 900
    assert stats.sent == 300
    assert stats.delivered == copies - stats.lost + stats.duplicated
    assert 0.2 * copies < stats.lost < 0.4 * copies and stats.duplicated > 0
    order = [int.from_bytes(p, "big") for _, p in got[0]]
    assert order != sorted(order)  # reordered
    assert sum(len(g) for g in got) == stats.delivered


def test_same_seed_same_trace_different_seed_different():
    async def main(seed):
        b = bus(seed, {"loss": 0.2, "delay": [0.0, 0.3], "duplicate": 0.1, "reorder": 0.2})
        eps = [b.endpoint(str(i)) for i in range(4)]
        for ep in eps:
            inbox(ep)
        for k in range(50):
            await eps[k % 4].publish("state", f"m{k}".encode())
            await asyncio.sleep(0.05)
        await asyncio.sleep(2)
        return b.trace_hash(), len(b.trace)

    h1, n1 = run_virtual(main(11))
    h2, n2 = run_virtual(main(11))
    h3, _ = run_virtual(main(12))
    assert (h1, n1) == (h2, n2) and n1 > 100 and h3 != h1


def test_partition_heals():
    async def main():
        b = bus(faults={"partitions": [{"start": 1, "end": 3, "groups": [[0, 1], [2]]}]})
        e0, e1, e2 = (b.endpoint(str(i)) for i in range(3))
        got1, got2 = inbox(e1), inbox(e2)
        for when in (0.5, 1.5, 2.5, 3.5):
            await asyncio.sleep(when - asyncio.get_running_loop().time())
            await e0.publish("state", str(when).encode())
        await asyncio.sleep(0.1)
        return got1, got2, b.stats.partitioned

    got1, got2, partitioned = run_virtual(main())
    assert len(got1) == 4
    assert [p for _, p in got2] == [b"0.5", b"3.5"] and partitioned == 2


def test_range_changes_as_robots_move():
    async def main():
        b = bus(faults={"radio": "range:10"})
        a, c, planner = b.endpoint("a"), b.endpoint("b"), b.endpoint("planner")
        got, heard = inbox(c), inbox(planner)
        a.locate((0.0, 0.0))
        c.locate((50.0, 0.0))
        await a.publish("state", b"far")
        c.locate((6.0, 8.0))  # exactly 10 away
        await a.publish("state", b"near")
        await asyncio.sleep(0.1)
        return got, heard, b.stats.out_of_range, a.stats.out_of_range, c.stats.out_of_range

    got, heard, out, out_a, out_c = run_virtual(main())
    assert [p for _, p in got] == [b"near"] and out == out_c == 1 and out_a == 0
    assert len(heard) == 2  # (an endpoint that stands nowhere hears everyone)


def test_shelves_shadow_the_radio_and_loss_composes_with_it():
    from gcbha.scenarios.grid import GridMap
    from gcbha.scenarios.sight import Sight

    grid = GridMap.from_rows(["......", "..@...", "......"])

    async def main(radio, loss):
        b = bus(faults={"radio": radio, "loss": loss}, sight=Sight(grid))
        a, c, d = b.endpoint("a"), b.endpoint("c"), b.endpoint("d")
        got_c, got_d = inbox(c), inbox(d)
        a.locate((0, 1))
        c.locate((4, 1))  # behind the shelf at (2, 1)
        d.locate((0, 2))
        for _ in range(20):
            await a.publish("state", b"x")
        await asyncio.sleep(0.1)
        return len(got_c), len(got_d), b.stats.lost

    assert main_result(main("range:5,shelves", 0.0)) == (0, 20, 0)
    assert main_result(main("range:5,shelves:1", 0.0)) == (20, 20, 0)
    assert main_result(main("range:5", 0.0)) == (20, 20, 0)
    c, d, lost = main_result(main("range:5,shelves", 0.5))
    assert c == 0 and 0 < d < 20 and lost == 20 - d  # (no draw is spent on a link not there)


def main_result(coro):
    return run_virtual(coro)


def test_decoder_drops_malformed_and_delivers_messages():
    dec = Decoder("sw", key=b"k", protocol=PROTOCOL)
    good = encode(Message("delivery", "sw", 1, 0, 1, 0.0,
                          {"task": 1, "agent": 1, "t": 2.0, "pickup_t": 1.0}), key=b"k",
                  protocol=PROTOCOL)

    async def main():
        b = bus(decoder=dec)
        a, c = b.endpoint("a"), b.endpoint("c")
        msgs, raw = [], inbox(c)
        c.subscribe_messages("delivery", lambda t, m: msgs.append(m))
        for payload in (b"junk", good, encode(Message("delivery", "sw", 1, 0, 2, 0.0,
                        {"task": 1, "agent": 1, "t": 2.0, "pickup_t": 1.0}),
                                                 protocol=PROTOCOL)):
            await a.publish("delivery", payload)
        await asyncio.sleep(0)
        return msgs, raw, b.stats, c.stats

    msgs, raw, stats, cstats = run_virtual(main())
    assert [m.seq for m in msgs] == [1] and raw == [("delivery", good)]
    assert stats.dropped_malformed == 2 and cstats.dropped_malformed == 2
    assert dec.dropped == {"malformed": 1, "unsigned": 1}


def test_crash_vs_close_and_membership():
    async def main():
        b = bus(faults={"delay": 1.0})
        a, c, w = b.endpoint("a"), b.endpoint("c"), b.endpoint("w")
        events = []
        a.declare_member("a")
        c.declare_member("c")
        w.watch_members(lambda n, alive: events.append((n, alive)))
        got_c, got_w = inbox(c), inbox(w)
        await a.publish("state", b"in flight")
        await asyncio.sleep(0.5)
        a.crash()
        await a.publish("state", b"after crash")
        await w.publish("state", b"to c")
        c.crash()
        await asyncio.sleep(2)
        a2 = b.endpoint("a")
        a2.declare_member("a")
        await asyncio.sleep(0)
        await w.close()
        with pytest.raises(TransportClosed):
            await w.publish("x", b"")
        return events, got_c, got_w, b.endpoints

    events, got_c, got_w, names = run_virtual(main())
    assert events == [("a", True), ("c", True), ("a", False), ("c", False), ("a", True)]
    assert got_c == [] and got_w == [("state", b"in flight")]
    assert names == ["a"]


def test_request_reply_errors_and_timeouts():
    async def main():
        b = bus(faults={"delay": 0.2})
        srv, cli = b.endpoint("planner"), b.endpoint("robot")

        async def handler(p: bytes) -> bytes:
            if p == b"boom":
                raise ValueError("bad request")
            if p == b"slow":
                await asyncio.sleep(60)
            return p.upper()

        srv.serve("plan", handler)
        with pytest.raises(ValueError):
            b.endpoint("other").serve("plan", handler)
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        ok = await cli.request("plan", b"path", timeout=5)
        elapsed = loop.time() - t0  # requests are not delayed unless faults.requests
        with pytest.raises(RequestFailed, match="bad request"):
            await cli.request("plan", b"boom", timeout=5)
        with pytest.raises(RequestTimeout):
            await cli.request("plan", b"slow", timeout=5)
        with pytest.raises(NoResponder):
            await cli.request("nothing", b"", timeout=5)
        pending = asyncio.ensure_future(cli.request("plan", b"slow", timeout=100))
        await asyncio.sleep(1)
        srv.crash()
        with pytest.raises(RequestTimeout):
            await pending
        b.endpoint("planner").serve("plan", handler)  # a restarted planner
        late = asyncio.ensure_future(cli.request("plan", b"slow", timeout=100))
        await asyncio.sleep(0)
        cli.crash()
        with pytest.raises(TransportClosed):
            await late
        return ok, elapsed, cli.stats.request_timeouts

    ok, elapsed, timeouts = run_virtual(main())
    assert ok == b"PATH" and elapsed == 0 and timeouts == 2


def test_requests_can_be_faulty_too():
    async def main():
        b = bus(5, {"loss": 0.5, "delay": 0.1, "requests": True})
        srv, cli = b.endpoint("planner"), b.endpoint("robot")

        async def echo(p):
            return p

        srv.serve("plan", echo)
        outcomes = []
        for _ in range(40):
            try:
                outcomes.append(await cli.request("plan", b"x", timeout=1))
            except RequestTimeout:
                outcomes.append(None)
        return outcomes

    outcomes = run_virtual(main())
    assert 0 < outcomes.count(None) < 40


async def test_bus_works_in_real_time_too():
    b = bus(faults={"delay": 0.01})
    a, c = b.endpoint("a"), b.endpoint("c")
    got = inbox(c)
    await a.publish("state", b"hi")
    await asyncio.sleep(0.1)
    assert got == [("state", b"hi")]


def test_names_and_topics_are_checked():
    b = bus()
    with pytest.raises(ValueError):
        b.endpoint("a/b")
    a = b.endpoint("a")
    with pytest.raises(ValueError):
        b.endpoint("a")
    for bad in ("", "a//b", "st*te", "members", "/state"):
        with pytest.raises(ValueError):
            run_virtual(a.publish(bad, b""))


def test_wait_for_subscribers():
    async def main():
        b = bus()
        a, c = b.endpoint("a"), b.endpoint("c")
        assert not await a.wait_for_subscribers("tasks", timeout=1)
        asyncio.get_running_loop().call_later(5, lambda: c.subscribe("tasks", lambda t, p: None))
        return await a.wait_for_subscribers("tasks", timeout=60), asyncio.get_running_loop().time()

    ok, t = run_virtual(main())
    assert ok and 5.9 < t < 6.1
