"""The Zenoh transport: the same ``Transport`` interface over zenoh-python 1.x, across OS
processes and machines, through a Zenoh router.

Key expressions are ``gcbha/<swarm>/<topic>``; membership is liveliness tokens at
``gcbha/<swarm>/members/<name>``. Every publication carries the sender's endpoint name as
its attachment, so receivers skip their own messages and the fault model knows the link;
with a radio that reaches only so far, the attachment also says where the sender stood
(``name@x,y``), and the receiver applies the radio to that and to where it stands itself.

Threads: zenoh-python has no asyncio API and calls back from its own threads. Callbacks here
only copy the sample's bytes and hand them to the owner's loop with
``loop.call_soon_threadsafe`` (one wake-up per burst: a queue drained by the loop); they
never call Zenoh. Endpoints that share a session (the robots of one process) share its
subscribers too (``SharedSubscriptions``): one callback, one hop and one decode per sample.
All Zenoh calls (put, get, reply, undeclare, close) are made from the loop's thread or a
worker thread, never from a callback.
Requests use ``get`` with a non-indirect callback that resolves a future; the queryable
replies from the loop, then ``query.drop()`` finalises the query.

Shutdown is explicit and ordered (cancel tasks, undeclare, close the session) and never left
to ``atexit`` or ``__del__``: a session still open at interpreter exit with a callback
subscriber hangs the process. Start robot processes with ``subprocess`` (or the ``spawn``
context), never by forking a process that has opened a session.

Running a router for a real deployment
--------------------------------------
There is no ``zenohd`` here; ``start_router`` (or ``python -m gcbha.transport.router``)
opens a Python session in router mode, which is a complete router. Across machines:

1. TLS. Listen on ``tls/0.0.0.0:7447`` (or a named interface) instead of tcp, with a
   certificate and key: ``TlsSettings(listen_certificate=..., listen_private_key=...,
   root_ca_certificate=...)``; every robot connects to ``tls/<router-host>:7447`` with
   ``TlsSettings(root_ca_certificate=<the CA that signed the router's certificate>)``.
   For mutual TLS set ``enable_mtls=True`` on both sides and give robots
   ``connect_certificate``/``connect_private_key``. These map to Zenoh's
   ``transport/link/tls/*`` configuration keys.
2. Access control. Zenoh's ``access_control`` block (router config, via ``extra``) lets the
   router allow ``put``/``declare_subscriber``/``query``/``reply``/``liveliness_token``
   messages on ``gcbha/<swarm>/**`` only for subjects it can identify, e.g. by
   ``cert_common_names`` under mTLS or by ``interfaces``, with ``default_permission:
   "deny"``. Robots in peer mode mesh directly with each other, bypassing the router's ACL;
   in an untrusted network run robots in ``client`` mode so every message crosses the
   router, or give every peer the same ACL.
3. Independently of both, every message of a swarm carries an HMAC under the swarm key
   (``messages.py``; always on: given by ``--swarm-key`` or ``GCBHA_SWARM_KEY``, else drawn
   per run); unsigned or wrongly signed messages are dropped and counted. This is what
   keeps a foreign publisher on an open network from changing the outcome
   (docs/threat-model.md).
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import socket
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import zenoh

from .base import (
    ROOT,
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
    key_expr,
)
from .faults import FaultModel, LinkFaults
from .radio import Position, SightFn
from .messages import Decoder

log = logging.getLogger(__name__)

LOOPBACK = "127.0.0.1"
DEFAULT_LEASE_S = 1.0


@dataclass(frozen=True)
class TlsSettings:
    """Zenoh TLS link settings (``transport/link/tls/*``); paths to PEM files."""

    root_ca_certificate: str | None = None
    listen_certificate: str | None = None
    listen_private_key: str | None = None
    connect_certificate: str | None = None
    connect_private_key: str | None = None
    enable_mtls: bool = False

    def items(self) -> dict[str, Any]:
        out: dict[str, Any] = {k: v for k, v in self.__dict__.items() if v not in (None, False)}
        return out


def zenoh_config(
    mode: str = "peer",
    *,
    connect: Sequence[str] = (),
    listen: Sequence[str] | None = None,
    lease_s: float = DEFAULT_LEASE_S,
    tls: TlsSettings | None = None,
    extra: Mapping[str, Any] | None = None,
) -> zenoh.Config:
    """A Zenoh config for a robot (``peer`` or ``client``) or a ``router``.

    Multicast scouting and shared memory are off; peers listen on ``tcp/127.0.0.1:0`` unless ``listen`` names
    endpoints; ``connect`` lists routers (e.g. ``["tcp/127.0.0.1:7447"]``). The link lease is
    ``lease_s`` so that a hung process is noticed within about that time (SIGKILL is noticed
    at once anyway). ``extra`` maps config paths to JSON values, inserted last.
    """
    if mode not in ("peer", "client", "router"):
        raise ValueError(f"mode: expected peer, client or router, got {mode!r}")
    if mode == "client" and not connect:
        raise ValueError("connect: a client needs at least one router endpoint")
    if listen is None:
        listen = [] if mode == "client" else [f"tcp/{LOOPBACK}:0"]
    cfg = zenoh.Config()
    settings: dict[str, Any] = {
        "mode": mode,
        "scouting/multicast/enabled": False,
        "listen/endpoints": list(listen),
        "connect/endpoints": list(connect),
        "transport/link/tx/lease": int(lease_s * 1000),
        # no shared memory: Zenoh copies every large put (a robot's state) into a pool of
        # the sender that each receiver maps; with a few dozen robot processes on one
        # machine every process would hold the pages of many pools
        "transport/shared_memory/enabled": False,
    }
    if mode != "router" and connect:
        # keep retrying the router for ever: it may restart, or come up after us
        settings["connect/timeout_ms"] = -1
        settings["connect/exit_on_failure"] = False
    for key, value in (tls.items() if tls else {}).items():
        settings[f"transport/link/tls/{key}"] = value
    settings.update(extra or {})
    for key, value in settings.items():
        try:
            cfg.insert_json5(key, json.dumps(value))
        except Exception as exc:
            raise ValueError(f"zenoh config {key}: {exc}") from None
    return cfg


def free_port(host: str = LOOPBACK) -> int:
    """A TCP port that was free a moment ago (there is a small race; callers retry)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def start_router(
    port: int = 0,
    *,
    host: str = LOOPBACK,
    lease_s: float = DEFAULT_LEASE_S,
    tls: TlsSettings | None = None,
    also_listen: Sequence[str] = (),
    extra: Mapping[str, Any] | None = None,
) -> tuple[zenoh.Session, str]:
    """Open a Python Zenoh session in router mode; return it and its endpoint.

    ``port=0`` picks a free loopback port; ``also_listen`` adds endpoints (e.g. the host
    side of a test network namespace). The caller owns the session and must ``close()`` it.
    """
    proto = "tls" if tls and tls.listen_certificate else "tcp"
    last: Exception | None = None
    for _ in range(5):
        p = port or free_port(host)
        endpoint = f"{proto}/{host}:{p}"
        cfg = zenoh_config("router", listen=[endpoint, *also_listen], lease_s=lease_s, tls=tls,
                           extra=extra)
        try:
            return zenoh.open(cfg), endpoint
        except Exception as exc:  # port taken between free_port and open: try another
            last = exc
            if port:
                break
    raise OSError(f"could not start a Zenoh router on {host}:{port or 'any'}: {last}")


def _drop(query: zenoh.Query) -> None:
    """Finalise a query (the requester's ``get`` completes); harmless if already gone."""
    try:
        query.drop()
    except Exception as exc:
        log.debug("zenoh query drop: %r", exc)


class _Bridge:
    """Hands calls from Zenoh's threads to an asyncio loop: one wake-up per burst."""

    def __init__(self, loop: asyncio.AbstractEventLoop, name: str) -> None:
        self.loop = loop
        self.name = name
        self._inbox: deque[tuple[Callable[..., None], tuple]] = deque()
        self._wake_pending = False

    def post(self, fn: Callable[..., None], *args: Any) -> None:
        """From a Zenoh thread: queue ``fn(*args)`` for the loop.

        The item is appended before the flag is read, so the loop's drain (which clears the
        flag before it empties the queue) can never strand an item.
        """
        self._inbox.append((fn, args))
        if not self._wake_pending:
            self._wake_pending = True
            try:
                self.loop.call_soon_threadsafe(self._drain)
            except RuntimeError:  # the loop is closed: we are shutting down
                pass

    def _drain(self) -> None:
        """Run the items queued so far, not those arriving meanwhile: under a sustained
        flood a drain that ran until the queue was empty would never return, starving the
        loop's timers (a robot's heartbeat among them). What is left is drained by the next
        call, after the loop has had its turn."""
        self._wake_pending = False
        inbox = self._inbox
        for _ in range(len(inbox)):
            fn, args = inbox.popleft()
            try:
                fn(*args)
            except Exception:
                log.exception("zenoh: callback of %s failed", self.name)
        if inbox and not self._wake_pending:
            self._wake_pending = True
            self.loop.call_soon(self._drain)


SampleFn = Callable[[str, bytes, bytes | None], None]  # (key expression, payload, attachment)


def origin(att: bytes | None) -> tuple[str | None, Position | None]:
    """The sender's name and position (None: not stated, or not two finite numbers) from a
    publication's attachment (``name`` or ``name@x,y``)."""
    if att is None:
        return None, None
    text = att.decode("utf-8", "replace")
    name, sep, where = text.partition("@")
    if not sep:
        return name, None
    x, _, y = where.partition(",")
    try:
        at = (float(x), float(y))
    except ValueError:
        return name, None
    return name, at if all(math.isfinite(v) for v in at) else None


class SharedSubscriptions:
    """One Zenoh subscriber per key prefix for all the endpoints of one session that
    subscribe to it (the robots of one process): a sample crosses from Zenoh's thread
    once and is handed to each endpoint in turn, so a shared ``Decoder`` decodes it once
    (its cache sees the copies back to back; with one Zenoh subscriber per endpoint,
    Zenoh delivers a burst to each subscriber in turn and a small cache misses), and there
    is one callback and one thread hop per sample instead of one per endpoint. Each
    endpoint still filters its own messages and applies its own link faults.

    Used from the loop's thread only (Zenoh's threads only post to it); ``close``
    undeclares what is left, before the session closes."""

    def __init__(self, session: zenoh.Session, loop: asyncio.AbstractEventLoop | None = None,
                 name: str = "shared") -> None:
        self.session = session
        self.bridge = _Bridge(loop or asyncio.get_running_loop(), name)
        self._routes: dict[str, list[SampleFn]] = {}
        self._subs: dict[str, Any] = {}

    def add(self, key: str, fn: SampleFn) -> Callable[[], None]:
        """Call ``fn(key_expr, payload, src)`` on the loop for every sample under ``key``;
        returns the function that removes it."""
        routes = self._routes.get(key)
        if routes is None:
            routes = self._routes[key] = []

            def on_sample(sample: zenoh.Sample) -> None:  # zenoh thread: copy and hand over
                try:
                    att = sample.attachment
                    self.bridge.post(self._fan_out, routes, str(sample.key_expr),
                                     sample.payload.to_bytes(),
                                     None if att is None else att.to_bytes())
                except Exception:
                    log.exception("zenoh shared subscriber callback failed")

            self._subs[key] = self.session.declare_subscriber(f"{key}/**", on_sample)
        routes.append(fn)

        def remove() -> None:
            if fn in routes:
                routes.remove(fn)
            if not routes and self._routes.get(key) is routes:
                del self._routes[key]
                self._undeclare(self._subs.pop(key))

        return remove

    @staticmethod
    def _fan_out(routes: list[SampleFn], key: str, payload: bytes, att: bytes | None) -> None:
        for fn in list(routes):
            try:
                fn(key, payload, att)
            except Exception:
                log.exception("zenoh: shared subscriber route failed on %s", key)

    @staticmethod
    def _undeclare(sub: Any) -> None:
        try:
            sub.undeclare()
        except Exception as exc:  # already undeclared, or the session closed
            log.debug("zenoh undeclare: %r", exc)

    def close(self) -> None:
        for sub in self._subs.values():
            self._undeclare(sub)
        self._subs.clear()
        self._routes.clear()


class _Handle:
    """A cancellable registration; ``cancel`` runs once, from the owner's loop."""

    def __init__(self, cancel_fn: Callable[[], None]) -> None:
        self._cancel_fn: Callable[[], None] | None = cancel_fn

    @property
    def cancelled(self) -> bool:
        return self._cancel_fn is None

    def cancel(self) -> None:
        fn, self._cancel_fn = self._cancel_fn, None
        if fn is not None:
            fn()


class ZenohTransport(Transport):
    """One endpoint over a Zenoh session (usually one per process; see ``open``).

    ``faults`` (a ``FaultModel`` or dict) is applied on receive, seeded by ``rng``; partition
    and fault times are wall seconds since ``epoch`` (a Unix time shared by the swarm,
    default: when this endpoint opened). ``sight`` counts the map's blocked cells between two
    positions, for a radio that shelves shadow (where this endpoint stands: ``locate``).
    ``shared`` (a ``SharedSubscriptions`` of the same session) makes its subscriptions
    share Zenoh subscribers with the other endpoints of the session.
    """

    # (a killed process's token goes when its router connection drops, which on a busy
    # machine takes tens of milliseconds: this leaves a margin of several times that)
    departure_lag = 0.25

    def __init__(
        self,
        session: zenoh.Session,
        name: str,
        swarm: str,
        *,
        loop: asyncio.AbstractEventLoop | None = None,
        faults: FaultModel | Mapping[str, Any] | None = None,
        rng: np.random.Generator | None = None,
        decoder: Decoder | None = None,
        sight: SightFn | None = None,
        epoch: float | None = None,
        owns_session: bool = True,
        shared: SharedSubscriptions | None = None,
    ) -> None:
        self.session = session
        self.name = check_name(name)
        self.swarm = check_name(swarm)
        self.loop = loop or asyncio.get_running_loop()
        self.links = LinkFaults.of(faults, rng, sight)
        self.at: Position | None = None  # where it stands (`locate`)
        self.decoder = decoder
        self.epoch = time.time() if epoch is None else epoch
        self.owns_session = owns_session
        self.stats = TransportStats()
        self._closed = False
        self._attachment = name.encode()
        self._publishers: dict[str, Any] = {}
        self._handles: set[_Handle] = set()
        self._tasks: set[asyncio.Task] = set()
        self._timers: set[asyncio.TimerHandle] = set()
        self._pending: set[asyncio.Future] = set()
        self._bridge = _Bridge(self.loop, self.name)
        if shared is not None and shared.session is not session:
            raise ValueError("shared: subscriptions of another session")
        self.shared = shared

    @classmethod
    async def open(
        cls,
        name: str,
        swarm: str,
        *,
        router: str | Sequence[str] | None = None,
        mode: str = "peer",
        listen: Sequence[str] | None = None,
        lease_s: float = DEFAULT_LEASE_S,
        tls: TlsSettings | None = None,
        config: zenoh.Config | None = None,
        **kwargs: Any,
    ) -> ZenohTransport:
        """Open a session (in a worker thread: it may take a while) and wrap it.

        ``router`` is one endpoint or a list; ``config`` overrides the built config.
        Other keyword arguments go to the constructor.
        """
        connect = [router] if isinstance(router, str) else list(router or ())
        cfg = config or zenoh_config(mode, connect=connect, listen=listen, lease_s=lease_s,
                                     tls=tls)
        opening = asyncio.ensure_future(asyncio.to_thread(zenoh.open, cfg))
        try:
            session = await asyncio.shield(opening)
        except asyncio.CancelledError:
            # the worker thread still opens the session: close it, never leave it open
            opening.add_done_callback(
                lambda f: f.cancelled() or f.exception() is not None or f.result().close()
            )
            raise
        try:
            return cls(session, name, swarm, **kwargs)
        except BaseException:
            session.close()
            raise

    # -- the bridge from Zenoh's threads -------------------------------------------------

    def _post(self, fn: Callable[..., None], *args: Any) -> None:
        """From a Zenoh thread: queue ``fn(*args)`` for the loop (see ``_Bridge``)."""
        self._bridge.post(fn, *args)

    # -- Transport -----------------------------------------------------------------------

    @property
    def closed(self) -> bool:
        return self._closed

    def _key(self, topic: str) -> str:
        return key_expr(self.swarm, topic)

    def _check_open(self) -> None:
        if self._closed:
            raise TransportClosed(f"zenoh endpoint {self.name!r} is closed")

    async def publish(self, topic: str, payload: bytes) -> None:
        check_topic(topic)
        self._check_open()
        self._publisher(topic).put(bytes(payload), attachment=self._origin())
        self.stats.sent += 1

    def locate(self, at: Position | None) -> None:
        self.at = at

    def _publisher(self, topic: str) -> Any:
        pub = self._publishers.get(topic)
        if pub is None:
            pub = self.session.declare_publisher(
                self._key(topic), congestion_control=zenoh.CongestionControl.BLOCK
            )
            self._publishers[topic] = pub
        return pub

    async def wait_for_subscribers(self, topic: str, timeout: float = 5.0) -> bool:
        check_topic(topic)
        self._check_open()
        pub = self._publisher(topic)
        deadline = time.monotonic() + timeout
        while True:
            status = pub.matching_status
            if status if isinstance(status, bool) else status.matching:
                return True
            if time.monotonic() >= deadline:
                return False
            await asyncio.sleep(0.02)

    def subscribe(self, topic_prefix: str, handler: PayloadHandler) -> _Handle:
        return self._subscribe(topic_prefix, handler, decoded=False)

    def subscribe_messages(self, topic_prefix: str, handler: MessageHandler) -> _Handle:
        if self.decoder is None:
            raise ValueError("subscribe_messages needs a decoder")
        return self._subscribe(topic_prefix, handler, decoded=True)

    def _subscribe(self, prefix: str, handler: Callable[..., None], *, decoded: bool) -> _Handle:
        check_topic(prefix, prefix=True)
        self._check_open()
        base = self._key(prefix)
        strip = len(self._key("")) + 1
        handle: _Handle

        def on_loop(key: str, payload: bytes, att: bytes | None) -> None:
            src, at = origin(att)
            if handle.cancelled or self._closed or src == self.name:
                return
            topic = key[strip:]
            self._receive(topic, payload, src, at, handler, decoded, lambda: handle.cancelled)

        def on_sample(sample: zenoh.Sample) -> None:  # zenoh thread: copy and hand over
            try:
                att = sample.attachment
                self._post(on_loop, str(sample.key_expr), sample.payload.to_bytes(),
                           None if att is None else att.to_bytes())
            except Exception:
                log.exception("zenoh subscriber callback failed")

        if self.shared is not None:
            handle = self._register(self.shared.add(base, on_loop))
            return handle
        sub = self.session.declare_subscriber(f"{base}/**", on_sample)
        handle = self._register(sub.undeclare)
        return handle

    def _origin(self) -> bytes:
        """The attachment of a publication: this endpoint's name, and where it stands when
        the radio reaches only so far."""
        at = None if self.links.reach.radio.full else self.at
        if at is None:
            return self._attachment
        return self._attachment + f"@{float(at[0])!r},{float(at[1])!r}".encode()

    def _receive(self, topic: str, payload: bytes, src: str | None, at: Position | None,
                 handler: Callable[..., None], decoded: bool,
                 is_cancelled: Callable[[], bool]) -> None:
        delays: tuple[float, ...] = (0.0,)
        if not self.links.clean:
            delays = self.links.message(src, self.name, time.time() - self.epoch, self.stats,
                                        in_range=self.links.reach.hears(at, self.at)).delays
        for delay in delays:
            args = (topic, payload, handler, decoded, is_cancelled)
            if delay <= 0:
                self._dispatch(*args)
            else:
                self._later(delay, self._dispatch, *args)

    def _later(self, delay: float, fn: Callable[..., None], *args: Any) -> None:
        timer: asyncio.TimerHandle

        def run() -> None:
            self._timers.discard(timer)
            fn(*args)

        timer = self.loop.call_later(delay, run)
        self._timers.add(timer)

    def _dispatch(self, topic: str, payload: bytes, handler: Callable[..., None], decoded: bool,
                  is_cancelled: Callable[[], bool]) -> None:
        if self._closed or is_cancelled():
            return
        msg = None
        if self.decoder is not None:
            msg = self.decoder.decode(payload)
            if msg is None:
                self.stats.dropped_malformed += 1
                return
        self.stats.delivered += 1
        try:
            handler(topic, msg if decoded else payload)
        except Exception:
            log.exception("zenoh: subscriber of %s failed on %s", self.name, topic)

    def serve(self, topic: str, handler: RequestHandler) -> _Handle:
        check_topic(topic)
        self._check_open()
        loop = self.loop
        handle: _Handle

        def on_loop(query: zenoh.Query, payload: bytes, src: str | None) -> None:
            if handle.cancelled or self._closed:
                _drop(query)
                return
            delay = self.links.request(src, self.name, time.time() - self.epoch)
            if delay is None:
                _drop(query)
            elif delay > 0:
                self._later(delay, start, query, payload)
            else:
                start(query, payload)

        def start(query: zenoh.Query, payload: bytes) -> None:
            task = loop.create_task(self._answer(query, payload, handler))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

        def on_query(query: zenoh.Query) -> None:  # zenoh thread: copy and hand over
            try:
                payload = query.payload.to_bytes() if query.payload is not None else b""
                att = query.attachment
                src = att.to_bytes().decode("utf-8", "replace") if att is not None else None
                self._post(on_loop, query, payload, src)
            except Exception:
                log.exception("zenoh queryable callback failed")

        qbl = self.session.declare_queryable(self._key(topic), on_query)
        handle = self._register(qbl.undeclare)
        return handle

    async def _answer(self, query: zenoh.Query, payload: bytes, handler: RequestHandler) -> None:
        try:
            try:
                reply = bytes(await handler(payload))
            except asyncio.CancelledError:
                raise
            except Exception as exc:
                log.warning("zenoh: server %s failed: %r", self.name, exc)
                if not self._closed:
                    query.reply_err(f"server {self.name!r} failed: {exc}".encode())
                return
            if not self._closed:
                query.reply(query.key_expr, reply, attachment=self._attachment)
        finally:
            _drop(query)

    async def request(self, topic: str, payload: bytes, timeout: float) -> bytes:
        check_topic(topic)
        self._check_open()
        self.stats.requests += 1
        loop = self.loop
        fut: asyncio.Future[bytes] = loop.create_future()
        started = time.monotonic()

        def settle(value: bytes | BaseException) -> None:
            if fut.done():
                return
            if isinstance(value, BaseException):
                fut.set_exception(value)
            else:
                fut.set_result(value)

        def on_reply(reply: zenoh.Reply) -> None:  # zenoh thread
            try:
                ok = reply.ok
                if ok is not None:
                    value: bytes | BaseException = ok.payload.to_bytes()
                else:
                    err = reply.err
                    text = err.payload.to_bytes().decode("utf-8", "replace") if err else "?"
                    # zenoh reports its own query timeout as an error reply "Timeout"
                    value = (RequestTimeout(f"no reply on {topic!r} within {timeout} s")
                             if text == "Timeout" else RequestFailed(text))
                self._post(settle, value)
            except Exception:
                log.exception("zenoh reply callback failed")

        def on_done() -> None:  # zenoh thread: the query is finalised
            elapsed = time.monotonic() - started
            exc = (RequestTimeout(f"no reply on {topic!r} within {timeout} s")
                   if elapsed >= 0.9 * timeout
                   else NoResponder(f"no reply on {topic!r}: no server, or the request was dropped"))
            self._post(settle, exc)

        self._pending.add(fut)
        try:
            self.session.get(
                self._key(topic),
                zenoh.handlers.Callback(on_reply, on_done, indirect=False),
                payload=bytes(payload),
                attachment=self._attachment,
                timeout=timeout,
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
            async with asyncio.timeout(timeout + 1.0):  # (wait_for can swallow a cancellation)
                return await asyncio.shield(fut)
        except RequestTimeout:
            self.stats.request_timeouts += 1
            raise
        except TimeoutError:
            self.stats.request_timeouts += 1
            raise RequestTimeout(f"no reply on {topic!r} within {timeout} s") from None
        finally:
            self._pending.discard(fut)
            if not fut.done():
                fut.cancel()  # a late reply then finds it settled and is dropped

    def declare_member(self, name: str) -> _Handle:
        check_name(name)
        self._check_open()
        token = self.session.liveliness().declare_token(self._member_key(name))
        return self._register(token.undeclare)

    def watch_members(self, handler: MemberHandler) -> _Handle:
        self._check_open()
        handle: _Handle

        def on_loop(name: str, alive: bool) -> None:
            if handle.cancelled or self._closed:
                return
            try:
                handler(name, alive)
            except Exception:
                log.exception("zenoh: member watcher of %s failed", self.name)

        def on_sample(sample: zenoh.Sample) -> None:  # zenoh thread
            try:
                name = str(sample.key_expr).rsplit("/", 1)[-1]
                self._post(on_loop, name, sample.kind == zenoh.SampleKind.PUT)
            except Exception:
                log.exception("zenoh liveliness callback failed")

        sub = self.session.liveliness().declare_subscriber(
            self._member_key("*"), on_sample, history=True
        )
        handle = self._register(sub.undeclare)
        return handle

    def _member_key(self, name: str) -> str:
        return f"{ROOT}/{self.swarm}/members/{name}"

    def _register(self, undeclare: Callable[[], None]) -> _Handle:
        handle: _Handle

        def cancel() -> None:
            self._handles.discard(handle)
            try:
                undeclare()
            except Exception as exc:  # already undeclared, or the session closed
                log.debug("zenoh undeclare: %r", exc)

        handle = _Handle(cancel)
        self._handles.add(handle)
        return handle

    async def close(self, *, timeout: float = 10.0) -> None:
        """Ordered shutdown: cancel tasks and timers, undeclare, then close the session."""
        if self._closed:
            return
        self._closed = True
        for timer in list(self._timers):
            timer.cancel()
        self._timers.clear()
        tasks = list(self._tasks)
        for task in tasks:
            task.cancel()
        if tasks:
            await asyncio.gather(*tasks, return_exceptions=True)
        for fut in list(self._pending):
            if not fut.done():
                fut.set_exception(TransportClosed(f"zenoh endpoint {self.name!r} closed"))
        for handle in list(self._handles):
            handle.cancel()
        for pub in self._publishers.values():
            try:
                pub.undeclare()
            except Exception as exc:
                log.debug("zenoh publisher undeclare: %r", exc)
        self._publishers.clear()
        if self.owns_session:
            async with asyncio.timeout(timeout):
                await asyncio.to_thread(self.session.close)
