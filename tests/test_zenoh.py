"""The Zenoh transport with a real router and real OS processes on loopback.

Every process is started with ``subprocess`` (never forked after ``zenoh.open``), every wait
is bounded, and teardown kills whatever a test left running (only processes it started).
"""

from __future__ import annotations

import asyncio
import json
import os
import selectors
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np
import pytest

from gcbha.transport import netns, probe
from gcbha.transport.base import NoResponder, RequestTimeout
from gcbha.agents.protocol import BID_ROW
from gcbha.swarm.protocol import PROTOCOL
from gcbha.transport.messages import Decoder
from gcbha.transport.messages import Sender
from gcbha.transport.zenoh import (
    SharedSubscriptions,
    TlsSettings,
    ZenohTransport,
    free_port,
    start_router,
    zenoh_config,
)

pytestmark = pytest.mark.zenoh

KEY = "test-swarm-key"
NO_NETNS = netns.unavailable()  # why the network-namespace tests are skipped ("" if not)
NO_LOSS = netns.loss_unavailable()


class Procs:
    """Processes started by one test; ``cleanup`` kills the survivors and reaps them."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, *args: str, prefix: Sequence[str] = ()) -> subprocess.Popen:
        p = subprocess.Popen(
            [*prefix, sys.executable, *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True, env={**os.environ, "RUST_LOG": "error"},
        )
        self.procs.append(p)
        return p

    def router(self, port: int, *extra: str) -> subprocess.Popen:
        p = self.start("-m", "gcbha.transport.router", "--port", str(port), *extra)
        assert read_line(p, 20).startswith("tcp/127.0.0.1:")
        return p

    def probe(self, name: str, router: str, *extra: str, swarm: str = "t",
              prefix: Sequence[str] = ()) -> subprocess.Popen:
        p = self.start("-m", "gcbha.transport.probe", "--name", name, "--swarm", swarm,
                       "--router", router, *extra, prefix=prefix)
        line = read_line(p, 20)
        assert line == f"READY {name}", line + p.stderr.read() if p.poll() is not None else line
        return p

    def cleanup(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()
        for p in self.procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:  # pragma: no cover - reported by the test run
                pass
            for f in (p.stdin, p.stdout, p.stderr):
                if f:
                    f.close()


def read_line(p: subprocess.Popen, timeout: float) -> str:
    """The next stdout line of ``p`` within ``timeout`` seconds ("" at EOF or timeout)."""
    deadline = time.monotonic() + timeout
    with selectors.DefaultSelector() as sel:
        sel.register(p.stdout, selectors.EVENT_READ)
        while time.monotonic() < deadline:
            if sel.select(max(0.0, deadline - time.monotonic())):
                return p.stdout.readline().strip()
    return ""


async def until(cond: Callable[[], bool], timeout: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        await asyncio.sleep(0.02)  # always yield: callbacks run in this loop
        if cond():
            return True
    return cond()


@pytest.fixture
def procs():
    p = Procs()
    yield p
    p.cleanup()


@pytest.fixture
def router_port(procs):
    port = free_port()
    procs.router(port)
    return port


def stop(p: subprocess.Popen, timeout: float = 15) -> dict:
    """SIGTERM ``p`` and return the stats it printed after its orderly close."""
    p.send_signal(signal.SIGTERM)
    out, _ = p.communicate(timeout=timeout)
    assert p.returncode == 0, out
    closed = [ln for ln in out.splitlines() if ln.startswith("CLOSED ")]
    assert closed, out
    return json.loads(closed[-1][len("CLOSED "):])


async def open_t(name: str, port: int, mode: str = "peer", **kw) -> ZenohTransport:
    return await ZenohTransport.open(name, "t", router=f"tcp/127.0.0.1:{port}", mode=mode, **kw)


async def ping(t: ZenohTransport, got: list, payload: bytes, timeout: float = 10) -> bool:
    """Publish ``payload`` on ``ping`` until it comes back in ``got`` (the pong inbox)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        await t.publish("ping", payload)
        if await until(lambda: payload in [p for _, p in got], 0.3):
            return True
    return False


async def test_pubsub_and_request_reply_across_processes(procs, router_port):
    ep = f"tcp/127.0.0.1:{router_port}"
    peer = procs.probe("b", ep, "--echo", "--serve")
    client = procs.probe("c", ep, "--echo", "--mode", "client")
    t = await open_t("a", router_port)
    try:
        got: list[tuple[str, bytes]] = []
        t.subscribe("pong", lambda topic, p: got.append((topic, p)))
        assert await ping(t, got, b"hello")
        # a responder may subscribe after the first ping: keep pinging until both answer
        both = lambda: {tp for tp, _ in got} == {"pong/b", "pong/c"}  # noqa: E731
        deadline = time.monotonic() + 20.0
        while not both() and time.monotonic() < deadline:
            await t.publish("ping", b"hello")
            await until(both, 0.3)
        assert both()
        for i in range(100):  # a burst with BLOCK congestion control: nothing lost
            await t.publish("ping", b"burst%03d" % i)
        assert await until(lambda: sum(p.startswith(b"burst") for tp, p in got
                                       if tp == "pong/b") == 100)
        assert await t.request("echo", b"question", timeout=5) == b"question"
        with pytest.raises(NoResponder):
            await t.request("nobody", b"", timeout=5)
    finally:
        await t.close()
    assert stop(peer)["sent"] >= 101
    assert stop(client)["sent"] >= 101


async def test_sigkill_is_noticed_via_liveliness(procs, router_port):
    ep = f"tcp/127.0.0.1:{router_port}"
    t = await open_t("watcher", router_port)
    events: list[tuple[str, bool]] = []
    try:
        t.watch_members(lambda n, alive: events.append((n, alive)))
        victim = procs.probe("victim", ep, "--member")
        late = procs.probe("late", ep, "--member", "--mode", "client")
        assert await until(lambda: {("victim", True), ("late", True)} <= set(events))
        history: list[tuple[str, bool]] = []  # a watcher that comes later sees who is there
        t.watch_members(lambda n, alive: history.append((n, alive)))
        assert await until(lambda: {("victim", True), ("late", True)} <= set(history))
        victim.send_signal(signal.SIGKILL)
        assert await until(lambda: ("victim", False) in events, 5)
        assert ("late", False) not in events
        stop(late)
        assert await until(lambda: ("late", False) in events, 5)
    finally:
        await t.close()


async def test_router_restart_peers_and_clients_recover(procs):
    port = free_port()
    router = procs.router(port)
    ep = f"tcp/127.0.0.1:{port}"
    peer = procs.probe("p", ep, "--echo")
    client = procs.probe("c", ep, "--echo", "--mode", "client")
    t = await open_t("a", port)
    try:
        got: list[tuple[str, bytes]] = []
        t.subscribe("pong", lambda topic, p: got.append((topic, p)))
        assert await ping(t, got, b"before")
        assert await until(lambda: ("pong/c", b"before") in got)
        router.kill()
        router.wait(10)
        # peers meshed directly: they keep talking while the router is down
        assert await ping(t, got, b"router down")
        assert ("pong/p", b"router down") in got
        procs.router(port)
        deadline = time.monotonic() + 20
        while ("pong/c", b"after") not in got and time.monotonic() < deadline:
            await t.publish("ping", b"after")
            await asyncio.sleep(0.2)
        assert ("pong/c", b"after") in got, "the client did not come back"
        assert ("pong/p", b"after") in got
    finally:
        await t.close()
    stop(peer)
    stop(client)


async def test_foreign_publisher_is_dropped_and_counted(procs, router_port):
    ep = f"tcp/127.0.0.1:{router_port}"
    dec = Decoder("t", key=KEY, protocol=probe.PROTOCOL)
    t = await open_t("robot", router_port, decoder=dec)
    try:
        accepted = []
        t.subscribe_messages("note", lambda topic, m: accepted.append(m.src))
        await asyncio.sleep(0.3)
        procs.probe("intruder", ep, "--send-note", "5")                    # unsigned
        procs.probe("forger", ep, "--send-note", "4", "--key", "guess")   # wrong key
        procs.probe("friend", ep, "--send-note", "3", "--key", KEY)
        assert await until(lambda: t.stats.dropped_malformed == 9 and len(accepted) == 3)
        assert dec.dropped == {"unsigned": 5, "bad_signature": 4}
        assert set(accepted) == {"friend"}
    finally:
        await t.close()


async def test_clean_shutdown_no_hang(procs, router_port):
    ep = f"tcp/127.0.0.1:{router_port}"
    busy = procs.probe("busy", ep, "--echo", "--serve", "--member")
    t = await open_t("a", router_port)
    try:
        got: list = []
        t.subscribe("pong", lambda topic, p: got.append((topic, p)))
        assert await ping(t, got, b"first")
        for i in range(200):
            await t.publish("ping", b"x%d" % i)
        # stop it while it is still echoing: close must not hang
        t0 = time.monotonic()
        stats = stop(busy, timeout=15)
        assert time.monotonic() - t0 < 15 and stats["sent"] > 0
        eof = procs.probe("eof", ep, "--echo")
        eof.stdin.close()  # end of stdin also closes in order
        assert eof.wait(15) == 0 and "CLOSED" in eof.stdout.read()
    finally:
        await t.close()
    assert t.closed
    await t.close()  # idempotent


async def test_faults_applied_on_receive():
    router, ep = start_router()
    a = b = None
    try:
        a = await ZenohTransport.open("0", "t", router=ep)
        b = await ZenohTransport.open(
            "1", "t", router=ep, rng=np.random.default_rng(1),
            faults={"loss": 0.5, "duplicate": 0.2, "delay": [0.0, 0.01],
                    "partitions": [{"start": 0, "end": 3600, "groups": [["9"], ["1"]]}]},
        )
        got: list[bytes] = []
        b.subscribe("state", lambda topic, p: got.append(p))
        await asyncio.sleep(0.5)
        for i in range(400):
            await a.publish("state", b"%d" % i)
        assert await until(lambda: b.stats.delivered + b.stats.lost - b.stats.duplicated == 400)
        assert 100 < b.stats.lost < 300 and b.stats.duplicated > 0
        await asyncio.sleep(0.1)
        assert len(got) == b.stats.delivered

        async def answer(p: bytes) -> bytes:
            return p

        lossy = await ZenohTransport.open("srv", "t", router=ep, rng=np.random.default_rng(2),
                                          faults={"loss": 1.0, "requests": True})
        try:
            lossy.serve("lossy", answer)
            await asyncio.sleep(0.3)
            with pytest.raises(RequestTimeout):  # the server "lost" the request
                await a.request("lossy", b"?", timeout=2)
        finally:
            await lossy.close()
    finally:
        for t in (a, b):
            if t is not None:
                await t.close()
        router.close()


async def test_request_timeout_and_config_builder():
    router, ep = start_router()
    a = b = None
    try:
        a = await ZenohTransport.open("srv", "t", router=ep)
        b = await ZenohTransport.open("cli", "t", router=ep, mode="client")

        async def slow(p: bytes) -> bytes:
            await asyncio.sleep(30)
            return p

        a.serve("slow", slow)
        await asyncio.sleep(0.3)
        with pytest.raises(RequestTimeout):
            await b.request("slow", b"", timeout=0.5)
    finally:
        for t in (a, b):
            if t is not None:
                await t.close()
        router.close()
    cfg = zenoh_config("client", connect=[ep])
    assert cfg.get_json("scouting/multicast/enabled") == "false"
    assert cfg.get_json("transport/link/tx/lease") == "1000"
    assert json.loads(zenoh_config("peer").get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]
    with pytest.raises(ValueError):
        zenoh_config("client")
    tls = zenoh_config("router", listen=["tls/0.0.0.0:7447"], tls=TlsSettings(
        root_ca_certificate="/ca.pem", listen_certificate="/c.pem", listen_private_key="/k.pem",
        enable_mtls=True))
    assert json.loads(tls.get_json("transport/link/tls/listen_certificate")) == "/c.pem"
    assert tls.get_json("transport/link/tls/enable_mtls") == "true"



class CountingDecoder(Decoder):
    """Counts the payloads it actually decodes (cache hits excluded)."""

    decoded: int = 0

    def _decode(self, data: bytes):
        self.decoded += 1
        return super()._decode(data)


async def test_endpoints_of_one_session_share_subscribers():
    """The robots of one process: three endpoints on one session share one Zenoh
    subscriber. Each gets every message but its own, once, decoded once for all three;
    each still applies its own link faults; cancelling one leaves the others served."""
    import zenoh

    router, ep = start_router()
    session = shared = other = None
    eps: list[ZenohTransport] = []
    try:
        session = await asyncio.to_thread(zenoh.open, zenoh_config("client", connect=[ep]))
        shared = SharedSubscriptions(session)
        dec = CountingDecoder("t", protocol=PROTOCOL)
        eps = [ZenohTransport(session, str(i), "t", decoder=dec, owns_session=False,
                              shared=shared, rng=np.random.default_rng(i),
                              faults={"loss": 1.0} if i == 3 else None) for i in range(4)]
        got: dict[int, list[tuple[int, int]]] = {i: [] for i in range(4)}
        subs = [t.subscribe_messages("state", lambda _t, m, i=i: got[i].append((m.src, m.seq)))
                for i, t in enumerate(eps)]
        other = await ZenohTransport.open("9", "t", router=ep, mode="client")
        body = {"bids": np.array([(1, 9, 5.0)], dtype=BID_ROW).tobytes(), "stamps": b"", "committed": [], "delivered": [],
                "dead": [], "status": "bidding"}
        far, near = Sender("t", 9, protocol=PROTOCOL), Sender("t", 0, protocol=PROTOCOL)
        assert await other.wait_for_subscribers("state", 10)
        for n in range(20):
            await other.publish("state", far.encode("state", body, float(n)))
            await eps[0].publish("state", near.encode("state", body, float(n)))
        expect = sorted([(9, n) for n in range(1, 21)] + [(0, n) for n in range(1, 21)])
        assert await until(lambda: sorted(got[1]) == expect and sorted(got[2]) == expect)
        assert sorted(got[0]) == [(9, n) for n in range(1, 21)]  # not its own
        assert got[3] == [] and eps[3].stats.lost == 40  # its own faults
        assert dec.decoded == 40  # once per message, for all endpoints
        subs[1].cancel()
        await other.publish("state", far.encode("state", body, 99.0))
        assert await until(lambda: (9, 21) in got[2])
        await asyncio.sleep(0.2)
        assert (9, 21) not in got[1] and (9, 21) in got[0]
    finally:
        for t in eps:
            await t.close()
        if shared is not None:
            shared.close()
        if other is not None:
            await other.close()
        if session is not None:
            await asyncio.to_thread(session.close)
        router.close()


async def _namespaced_robot(procs, link):
    port = free_port()
    procs.router(port, "--also-listen", f"tcp/{link.host_ip}:{port}")
    robot = procs.probe("ns", f"tcp/{link.host_ip}:{port}", "--echo", "--member",
                        "--mode", "client", prefix=link.command([]))
    return robot, await open_t("a", port)


@pytest.mark.skipif(bool(NO_NETNS), reason=NO_NETNS or "ok")
async def test_process_behind_a_cut_link_in_its_own_namespace_recovers(procs):
    """A robot in its own network namespace: cut its link beyond the lease and it is seen
    to leave; heal it and it is back, though what was sent meanwhile is gone."""
    with netns.Link(index=netns.free_index(start=os.getpid() % 200)) as link:
        robot, t = await _namespaced_robot(procs, link)
        events: list[tuple[str, bool]] = []
        try:
            t.watch_members(lambda n, alive: events.append((n, alive)))
            got: list[tuple[str, bytes]] = []
            t.subscribe("pong", lambda topic, p: got.append((topic, p)))
            assert await ping(t, got, b"before")
            link.cut()
            assert await until(lambda: ("ns", False) in events, 10)  # lease expired
            await t.publish("ping", b"during")
            await asyncio.sleep(0.5)
            link.heal()
            assert await until(lambda: events[-1] == ("ns", True), 20)
            assert await ping(t, got, b"after", 20)
            assert ("pong/ns", b"during") not in got  # Zenoh does not store and forward
        finally:
            await t.close()
            stop(robot)


@pytest.mark.skipif(bool(NO_LOSS), reason=NO_LOSS or "ok")
async def test_lossy_link_in_its_own_namespace_delays_but_loses_nothing(procs):
    """20% packet loss on the robot's link: TCP retransmits, every message arrives."""
    with netns.Link(index=netns.free_index(start=(os.getpid() + 1) % 200)) as link:
        robot, t = await _namespaced_robot(procs, link)
        try:
            got: list[tuple[str, bytes]] = []
            t.subscribe("pong", lambda topic, p: got.append((topic, p)))
            assert await ping(t, got, b"before")
            link.set_loss(0.2)
            for i in range(50):
                await t.publish("ping", b"lossy%02d" % i)
            assert await until(lambda: sum(p.startswith(b"lossy") for _, p in got) == 50, 60)
        finally:
            await t.close()
            stop(robot)
