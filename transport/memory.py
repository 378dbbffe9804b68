"""The in-memory bus: every endpoint of an in-process swarm, with seeded fault injection.

Faults are decided per link (sender, receiver) when a message is published, drawing from
the bus's ``numpy.random.Generator`` in endpoint-creation order, and deliveries are queued
on the running loop's clock (``loop.call_at``), so the bus works unchanged on the virtual
clock of ``clock.py``. Deliveries due at the same time run in the order they were queued.
Same seed and same (deterministic) endpoints give the same trace; ``trace_hash`` checks it.

With a radio that reaches only so far (`transport/radio.py`), a message reaches the endpoints
that stand within reach of its sender when it is sent (each endpoint says where it stands,
``locate``; all receivers are checked at once); the copies out of reach are counted in
``out_of_range`` (the bus's and each receiver's, as over Zenoh), not traced one by one: they
are links that are
not there, not faults on a link.

``crash()`` models a robot dying: at once it stops hearing and sending, its pending
requests fail, and membership watchers see it leave. Messages it had already sent stay in
flight, as on a real network. ``close()`` is the orderly version; a closed endpoint raises
``TransportClosed`` when used, a crashed one silently drops what it is asked to send.
"""

from __future__ import annotations

import asyncio
import hashlib
import heapq
import itertools
import logging
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from .base import (
    MemberHandler,
    MessageHandler,
    NoResponder,
    PayloadHandler,
    RequestFailed,
    RequestHandler,
    RequestTimeout,
    Transport,
    TransportClosed,
    TransportStats,
    check_name,
    check_topic,
    topic_matches,
)
from .faults import FaultModel, LinkFaults
from .radio import SightFn
from .messages import Decoder

log = logging.getLogger(__name__)

class TraceEntry(NamedTuple):
    """One link event: a delivery, or a copy dropped by a fault (``event`` names which)."""

    t: float
    src: str
    dst: str
    topic: str
    digest: str
    event: str = "deliver"

    def line(self) -> str:
        return f"{self.t!r} {self.src} {self.dst} {self.topic} {self.digest} {self.event}\n"


@dataclass
class _Handle:
    """A cancellable registration (subscription, server, member token, watcher)."""

    cancel_fn: Callable[[], None]
    cancelled: bool = False

    def cancel(self) -> None:
        if not self.cancelled:
            self.cancelled = True
            self.cancel_fn()


class MemoryBus:
    """The shared medium of one in-process swarm; create endpoints with ``endpoint(name)``.

    ``faults``: a ``FaultModel`` or a dict for ``FaultModel.from_dict``; ``sight``: the
    blocked cells between two positions, for a radio that shelves shadow. A
    ``decoder`` makes every endpoint validate what it receives (malformed payloads are
    dropped and counted as ``dropped_malformed``). ``keep_trace`` bounds the entries kept
    in ``trace``; ``trace_hash`` always covers all of them.
    """

    def __init__(
        self,
        swarm: str,
        rng: np.random.Generator,
        faults: FaultModel | Mapping[str, Any] | None = None,
        *,
        sight: SightFn | None = None,
        decoder: Decoder | None = None,
        keep_trace: int | None = 100_000,
    ) -> None:
        check_name(swarm)
        self.swarm = swarm
        self.links = LinkFaults.of(faults, rng, sight)
        self.decoder = decoder
        self.stats = TransportStats()
        self.trace: deque[TraceEntry] = deque(maxlen=keep_trace)
        self._hash = hashlib.sha256()
        self._endpoints: dict[str, MemoryEndpoint] = {}
        self._members: dict[str, int] = {}
        self._watchers: dict[int, tuple[MemoryEndpoint, MemberHandler]] = {}
        self._ids = itertools.count(1)
        self._queue: list[tuple[float, int, Callable[..., None], tuple]] = []
        self._timer: asyncio.TimerHandle | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._t0 = 0.0
        # topic -> the endpoints subscribed to it and their rows of `_xy` (cleared when an
        # endpoint or a subscription comes or goes); where every endpoint stands, a row per
        # endpoint ever made (NaN: nowhere)
        self._listeners: dict[str, tuple[list[MemoryEndpoint], np.ndarray]] = {}
        self._xy = np.full((16, 2), np.nan)
        self._unheard = np.zeros(16, dtype=np.int64)  # per row: copies out of its reach
        self._rows = itertools.count()

    # -- public --------------------------------------------------------------------------

    def endpoint(self, name: str, *, decoder: Decoder | None = None) -> MemoryEndpoint:
        """A new endpoint; a name may be reused once its previous endpoint closed or crashed."""
        check_name(name)
        if name in self._endpoints:
            raise ValueError(f"endpoint {name!r} already exists on bus {self.swarm!r}")
        ep = MemoryEndpoint(self, name, decoder if decoder is not None else self.decoder,
                            next(self._rows))
        if ep.row >= len(self._xy):
            self._xy = np.vstack([self._xy, np.full_like(self._xy, np.nan)])
            self._unheard = np.concatenate([self._unheard, np.zeros_like(self._unheard)])
        self._endpoints[name] = ep
        self._listeners.clear()
        return ep

    @property
    def endpoints(self) -> list[str]:
        """Names of the live endpoints, in creation order."""
        return list(self._endpoints)

    def now(self) -> float:
        """Seconds of the swarm clock (loop time since the bus first ran): partitions use it."""
        return self._get_loop().time() - self._t0

    def trace_hash(self) -> str:
        """SHA-256 over every trace entry so far (deliveries and fault drops)."""
        return self._hash.hexdigest()

    # -- internals -----------------------------------------------------------------------

    def _get_loop(self) -> asyncio.AbstractEventLoop:
        if self._loop is None:
            self._loop = asyncio.get_running_loop()
            self._t0 = self._loop.time()
        return self._loop

    def _record(self, entry: TraceEntry) -> None:
        self.trace.append(entry)
        self._hash.update(entry.line().encode())

    def _schedule(self, delay: float, fn: Callable[..., None], *args: Any) -> None:
        loop = self._get_loop()
        when = loop.time() + max(0.0, delay)
        heapq.heappush(self._queue, (when, next(self._ids), fn, args))
        if self._timer is None or self._timer.when() > when:
            if self._timer is not None:
                self._timer.cancel()
            self._timer = loop.call_at(when, self._fire)

    def _fire(self) -> None:
        self._timer = None
        loop = self._get_loop()
        now = loop.time()
        due = []
        while self._queue and self._queue[0][0] <= now:
            due.append(heapq.heappop(self._queue))
        for _, _, fn, args in due:
            try:
                fn(*args)
            except Exception:  # a broken handler must not stop the bus
                log.exception("memory bus: delivery callback failed")
        if self._queue and self._timer is None:
            self._timer = loop.call_at(self._queue[0][0], self._fire)

    def _subscribed(self, topic: str) -> tuple[list[MemoryEndpoint], np.ndarray]:
        found = self._listeners.get(topic)
        if found is None:
            eps = [d for d in self._endpoints.values() if d._wants(topic)]
            found = self._listeners[topic] = (eps, np.array([d.row for d in eps], dtype=int))
        return found

    def _in_reach(self, src: MemoryEndpoint, topic: str) -> list[MemoryEndpoint]:
        """The subscribers of `topic` other than `src` that its radio reaches now."""
        eps, rows = self._subscribed(topic)
        at = self._xy[src.row]
        if self.links.reach.radio.full or np.isnan(at[0]):
            return [d for d in eps if d is not src]
        mask = self.links.reach.audience((float(at[0]), float(at[1])), self._xy[rows])
        dsts = [d for d, heard in zip(eps, mask.tolist()) if heard and d is not src]
        unheard = rows[~mask & (rows != src.row)]
        self._unheard[unheard] += 1
        self.stats.out_of_range += len(unheard)
        return dsts

    def _publish(self, src: MemoryEndpoint, topic: str, payload: bytes) -> None:
        self.stats.sent += 1
        src._stats.sent += 1
        dsts = self._in_reach(src, topic)
        if not dsts:
            return
        digest = hashlib.sha256(payload).hexdigest()[:16]
        if self.links.clean or self.links.model.radio_only:  # one entry for the fan-out
            self._schedule(0.0, self._deliver_all, dsts, src.name, topic, payload, digest)
            return
        now = self.now()
        for dst in dsts:
            verdict = self.links.message(src.name, dst.name, now, self.stats, dst._stats)
            if verdict.dropped:
                self._record(TraceEntry(now, src.name, dst.name, topic, digest, verdict.reason))
                continue
            for delay in verdict.delays:
                self._schedule(delay, self._deliver_all, (dst,), src.name, topic, payload, digest)

    def _deliver_all(self, dsts: Sequence[MemoryEndpoint], src: str, topic: str,
                     payload: bytes, digest: str) -> None:
        """One fan-out: each receiver gets the payload, decoded once per decoder (a broadcast
        of the swarm reaches every robot, and one decode serves them all). The trace gets one entry per delivery, hashed in one update."""
        now = self.now()
        decoded: dict[int, Any] = {}  # id(decoder) -> the message it made of the payload
        delivered = []
        for dst in dsts:
            if self._endpoints.get(dst.name) is not dst:
                continue  # crashed or closed while the message was in flight
            self.trace.append(TraceEntry(now, src, dst.name, topic, digest))
            delivered.append(dst.name)
            dec = dst.decoder
            msg = None
            if dec is not None:
                msg = decoded.get(id(dec))
                if msg is None:  # (a drop is decoded, and counted, at every receiver)
                    msg = dec.decode(payload)
                    if msg is not None:
                        decoded[id(dec)] = msg
                else:
                    dec.accepted += 1
            if dst._dispatch(topic, payload, msg):
                self.stats.delivered += 1
            else:
                self.stats.dropped_malformed += 1
        if delivered:  # the same digest as one update per entry (`TraceEntry.line`)
            head, tail = f"{now!r} {src} ", f" {topic} {digest} deliver\n"
            self._hash.update("".join(head + name + tail for name in delivered).encode())

    def _server_for(self, topic: str) -> MemoryEndpoint | None:
        for ep in self._endpoints.values():
            if topic in ep._servers:
                return ep
        return None

    def _member_change(self, name: str, delta: int) -> None:
        before = self._members.get(name, 0)
        after = before + delta
        if after:
            self._members[name] = after
        else:
            self._members.pop(name, None)
        if (before == 0) != (after == 0):
            for ep, handler in list(self._watchers.values()):
                self._get_loop().call_soon(_safe_call, ep, handler, name, after > 0)

    def _remove(self, ep: MemoryEndpoint) -> None:
        if self._endpoints.get(ep.name) is ep:
            del self._endpoints[ep.name]
        self._listeners.clear()
        for wid, (owner, _) in list(self._watchers.items()):
            if owner is ep:
                del self._watchers[wid]


def _safe_call(ep: MemoryEndpoint, handler: Callable[..., None], *args: Any) -> None:
    if ep.closed:
        return
    try:
        handler(*args)
    except Exception:
        log.exception("memory bus: handler of %s failed", ep.name)


class MemoryEndpoint(Transport):
    """One endpoint of a ``MemoryBus`` (implements ``Transport``)."""

    def __init__(self, bus: MemoryBus, name: str, decoder: Decoder | None, row: int) -> None:
        self.bus = bus
        self.name = name
        self.row = row  # its row of the bus's positions and copies out of reach
        self.swarm = bus.swarm
        self.decoder = decoder
        self._stats = TransportStats()
        self._state = "open"
        self._subs: dict[int, tuple[str, Callable[..., None], bool]] = {}
        # topic -> the subscriptions it matches; every broadcast asks, subscriptions rarely
        # change (cleared when they do)
        self._routes: dict[str, list[tuple[str, Callable[..., None], bool]]] = {}
        self._servers: dict[str, RequestHandler] = {}
        self._tokens: dict[int, str] = {}
        self._pending: set[asyncio.Future] = set()
        self._tasks: set[asyncio.Task] = set()

    # -- Transport -----------------------------------------------------------------------

    @property
    def stats(self) -> TransportStats:
        """Its counters; `out_of_range`: copies sent while it was out of the sender's reach."""
        self._stats.out_of_range = int(self.bus._unheard[self.row])
        return self._stats

    @property
    def closed(self) -> bool:
        return self._state != "open"

    @property
    def crashed(self) -> bool:
        return self._state == "crashed"

    async def publish(self, topic: str, payload: bytes) -> None:
        check_topic(topic)
        if self._state == "crashed":
            return
        self._check_open()
        self.bus._publish(self, topic, bytes(payload))

    def locate(self, at: tuple[float, float] | None) -> None:
        self.bus._xy[self.row] = (np.nan, np.nan) if at is None else at

    async def wait_for_subscribers(self, topic: str, timeout: float = 5.0) -> bool:
        check_topic(topic)
        self._check_open()
        loop = self.bus._get_loop()
        deadline = loop.time() + timeout
        while not any(ep._wants(topic) for ep in self.bus._endpoints.values() if ep is not self):
            if loop.time() >= deadline:
                return False
            await asyncio.sleep(0.01)
        return True

    def subscribe(self, topic_prefix: str, handler: PayloadHandler) -> _Handle:
        return self._add_sub(topic_prefix, handler, False)

    def subscribe_messages(self, topic_prefix: str, handler: MessageHandler) -> _Handle:
        if self.decoder is None:
            raise ValueError("subscribe_messages needs a decoder on the endpoint or bus")
        return self._add_sub(topic_prefix, handler, True)

    def serve(self, topic: str, handler: RequestHandler) -> _Handle:
        check_topic(topic)
        self._check_open()
        if self.bus._server_for(topic) is not None:
            raise ValueError(f"topic {topic!r} is already served on this bus")
        self._servers[topic] = handler
        return _Handle(lambda: self._servers.pop(topic, None))

    async def request(self, topic: str, payload: bytes, timeout: float) -> bytes:
        check_topic(topic)
        self._check_open()
        self._stats.requests += 1
        server = self.bus._server_for(topic)
        if server is None:
            raise NoResponder(f"no server for {topic!r} on bus {self.swarm!r}")
        fut: asyncio.Future[bytes] = self.bus._get_loop().create_future()
        self._pending.add(fut)
        delay = self.bus.links.request(self.name, server.name, self.bus.now())
        if delay is not None:
            self.bus._schedule(delay, server._handle_request, topic, bytes(payload), self, fut)
        try:
            async with asyncio.timeout(timeout):  # (wait_for can swallow a cancellation)
                return await asyncio.shield(fut)
        except TimeoutError:
            self._stats.request_timeouts += 1
            raise RequestTimeout(f"no reply on {topic!r} within {timeout} s") from None
        finally:
            self._pending.discard(fut)
            if not fut.done():
                fut.cancel()  # a late reply then finds it settled and is dropped

    def declare_member(self, name: str) -> _Handle:
        check_name(name)
        self._check_open()
        tid = next(self.bus._ids)
        self._tokens[tid] = name
        self.bus._member_change(name, +1)

        def withdraw() -> None:
            if self._tokens.pop(tid, None) is not None:
                self.bus._member_change(name, -1)

        return _Handle(withdraw)

    def watch_members(self, handler: MemberHandler) -> _Handle:
        self._check_open()
        wid = next(self.bus._ids)
        self.bus._watchers[wid] = (self, handler)
        loop = self.bus._get_loop()
        for name in list(self.bus._members):
            loop.call_soon(_safe_call, self, handler, name, True)
        return _Handle(lambda: self.bus._watchers.pop(wid, None))

    async def close(self) -> None:
        self._stop("closed")

    def crash(self) -> None:
        """Die at once: stop hearing and sending; watchers see the members leave."""
        self._stop("crashed")

    # -- internals -----------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._state != "open":
            raise TransportClosed(f"endpoint {self.name!r} is {self._state}")

    def _add_sub(self, prefix: str, handler: Callable[..., None], decoded: bool) -> _Handle:
        check_topic(prefix, prefix=True)
        self._check_open()
        sid = next(self.bus._ids)
        self._subs[sid] = (prefix, handler, decoded)
        self._routes.clear()
        self.bus._listeners.clear()

        def cancel() -> None:
            self._subs.pop(sid, None)
            self._routes.clear()
            self.bus._listeners.clear()

        return _Handle(cancel)

    def _matching(self, topic: str) -> list[tuple[str, Callable[..., None], bool]]:
        found = self._routes.get(topic)
        if found is None:
            found = self._routes[topic] = [s for s in self._subs.values()
                                           if topic_matches(s[0], topic)]
        return found

    def _wants(self, topic: str) -> bool:
        return bool(self._matching(topic))

    def _dispatch(self, topic: str, payload: bytes, msg: Any = None) -> bool:
        """Hand one delivery to the matching handlers (`msg`: the payload as this endpoint's
        decoder made it, None if it dropped it); False if validation dropped it."""
        if self.decoder is not None and msg is None:
            self._stats.dropped_malformed += 1
            return False
        self._stats.delivered += 1
        for _, handler, decoded in self._matching(topic):
            try:
                handler(topic, msg if decoded else payload)
            except Exception:
                log.exception("memory bus: subscriber of %s failed on %s", self.name, topic)
        return True

    def _handle_request(self, topic: str, payload: bytes, requester: MemoryEndpoint,
                        fut: asyncio.Future) -> None:
        handler = self._servers.get(topic)
        if self.closed or handler is None:
            return
        task = self.bus._get_loop().create_task(self._answer(handler, payload, requester, fut))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _answer(self, handler: RequestHandler, payload: bytes,
                      requester: MemoryEndpoint, fut: asyncio.Future) -> None:
        try:
            result: bytes | BaseException = bytes(await handler(payload))
        except asyncio.CancelledError:
            raise
        except Exception as exc:
            log.warning("memory bus: server %s failed: %r", self.name, exc)
            result = RequestFailed(f"server {self.name!r} failed: {exc}")
        if self.closed:
            return
        delay = self.bus.links.request(self.name, requester.name, self.bus.now())
        if delay is not None:
            self.bus._schedule(delay, _resolve, fut, result)

    def _stop(self, state: str) -> None:
        if self._state != "open":
            return
        self._state = state
        self._subs.clear()
        self._routes.clear()
        self.bus._listeners.clear()
        self._servers.clear()
        for tid in list(self._tokens):
            self.bus._member_change(self._tokens.pop(tid), -1)
        self.bus._remove(self)
        for task in list(self._tasks):
            task.cancel()
        for fut in list(self._pending):
            if not fut.done():
                fut.set_exception(TransportClosed(f"endpoint {self.name!r} {state}"))


def _resolve(fut: asyncio.Future, result: bytes | BaseException) -> None:
    if fut.done():
        return
    if isinstance(result, BaseException):
        fut.set_exception(result)
    else:
        fut.set_result(result)
