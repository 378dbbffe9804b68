"""The transport interface shared by the in-memory bus and the Zenoh transport.

A transport moves opaque payloads between *topics* (relative names such as ``state`` or
``plan``; the transport adds ``gcbha/<swarm>/``), answers request/reply, and reports
membership. It knows nothing of auctions. Handlers always run in the owner's asyncio loop,
so actor code never sees a foreign thread.

Delivery rules common to both transports:

- a subscription to prefix ``p`` receives topic ``p`` and every ``p/...`` below it (segment
  boundary, so ``state`` does not match ``stateful``); the empty prefix receives everything;
- an endpoint never hears its own publications;
- with a ``Decoder`` attached, payloads that fail validation are dropped and counted before
  any handler sees them, and ``subscribe_messages`` hands over the decoded ``Message``.
"""

from __future__ import annotations

import abc
import re
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from .messages import Message

PayloadHandler = Callable[[str, bytes], None]
"""``handler(topic, payload)``: called in the owner's loop for every delivered payload."""
MessageHandler = Callable[[str, "Message"], None]
"""``handler(topic, message)``: like ``PayloadHandler`` but after validation."""
RequestHandler = Callable[[bytes], Awaitable[bytes]]
"""``await handler(request_payload) -> reply_payload`` for ``serve``."""
MemberHandler = Callable[[str, bool], None]
"""``handler(name, alive)`` for ``watch_members``."""

ROOT = "gcbha"
RESERVED_TOPICS = frozenset({"members"})
_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")


def member_token(robot: int, inc: int) -> str:
    """The membership name a robot declares (`declare_member`): its id and incarnation."""
    return f"{robot}.{inc}"


def parse_token(name: str) -> tuple[int, int] | None:
    """(robot, incarnation) of a robot's membership name, None for other members."""
    rid, _, inc = name.partition(".")
    return (int(rid), int(inc)) if rid.isdigit() and inc.isdigit() else None


class TransportError(Exception):
    """Base class for transport failures the caller may want to handle."""


class TransportClosed(TransportError):
    """The endpoint was closed (or crashed) and cannot be used any more."""


class RequestFailed(TransportError):
    """The server answered a request with an error."""


class RequestTimeout(TransportError, TimeoutError):
    """No reply arrived in time (no server, lost request or reply, or a slow server)."""


class NoResponder(RequestTimeout):
    """No server for the topic is known: the request was not (or could not be) answered."""


class Subscription(Protocol):
    """What ``subscribe``, ``serve``, ``declare_member`` and ``watch_members`` return."""

    def cancel(self) -> None:
        """Stop receiving (idempotent). Safe to call from the owner's loop at any time."""


@dataclass
class TransportStats:
    """Counters of one endpoint (or of a whole bus). Plain ints so they can be reported."""

    sent: int = 0
    delivered: int = 0
    lost: int = 0
    duplicated: int = 0
    partitioned: int = 0
    out_of_range: int = 0
    dropped_malformed: int = 0
    requests: int = 0
    request_timeouts: int = 0

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def check_topic(topic: str, *, prefix: bool = False) -> str:
    """Validate a relative topic (``state``, ``plan/3``); raise ``ValueError`` with why.

    Topics are key-expression chunks without wildcards so that the same string is valid on
    the memory bus and in Zenoh. ``prefix=True`` also allows the empty string (everything).
    """
    if not isinstance(topic, str):
        raise ValueError(f"topic must be a str, got {type(topic).__name__}")
    if topic == "" and prefix:
        return topic
    chunks = topic.split("/")
    if not all(_CHUNK.match(c) for c in chunks):
        raise ValueError(f"topic {topic!r}: chunks must be non-empty [A-Za-z0-9_.-]")
    if chunks[0] in RESERVED_TOPICS:
        raise ValueError(f"topic {topic!r}: {chunks[0]!r} is reserved")
    return topic


def check_name(name: str) -> str:
    """Validate an endpoint or member name (one key-expression chunk)."""
    if not isinstance(name, str) or not _CHUNK.match(name):
        raise ValueError(f"name {name!r}: must be a non-empty [A-Za-z0-9_.-] string")
    return name


def topic_matches(prefix: str, topic: str) -> bool:
    """True when ``topic`` is ``prefix`` or lies below it (segment boundary)."""
    return prefix == "" or topic == prefix or topic.startswith(prefix + "/")


def key_expr(swarm: str, topic: str) -> str:
    """The absolute key expression of a relative topic: ``gcbha/<swarm>/<topic>``."""
    return f"{ROOT}/{swarm}/{topic}" if topic else f"{ROOT}/{swarm}"


class Transport(abc.ABC):
    """One endpoint of a swarm: a robot, the planner service, the launcher's observer.

    Every method except the coroutines is non-blocking and must be called from the owner's
    loop. ``close`` is explicit and ordered; never rely on garbage collection.
    """

    name: str
    swarm: str
    stats: TransportStats
    departure_lag: float = 0.0
    """Wall seconds, at most, between a member's death and ``watch_members`` telling of it
    (what a watcher must allow for when it guesses where a silent robot stopped)."""

    @abc.abstractmethod
    async def publish(self, topic: str, payload: bytes) -> None:
        """Send ``payload`` to every other endpoint subscribed to ``topic`` (best effort)."""

    @abc.abstractmethod
    def locate(self, at: tuple[float, float] | None) -> None:
        """This endpoint stands at ``at`` on the map from now on (None: nowhere, in reach of
        everyone), for a radio that reaches only so far (transport/radio.py)."""

    @abc.abstractmethod
    async def wait_for_subscribers(self, topic: str, timeout: float = 5.0) -> bool:
        """Wait until some endpoint subscribes to ``topic``; False after ``timeout`` s.

        Over Zenoh a publication made before the subscriber is known is simply not routed,
        so publish one-off announcements (``tasks``) only after this returns True. Over Zenoh
        the endpoint's own subscribers count too.
        """

    @abc.abstractmethod
    def subscribe(self, topic_prefix: str, handler: PayloadHandler) -> Subscription:
        """Call ``handler(topic, payload)`` in the owner's loop for each delivery."""

    @abc.abstractmethod
    def subscribe_messages(self, topic_prefix: str, handler: MessageHandler) -> Subscription:
        """Like ``subscribe`` but deliver validated ``Message`` objects (needs a decoder).

        Decoded messages may be shared between endpoints of one bus: treat them as
        read-only.
        """

    @abc.abstractmethod
    def serve(self, topic: str, handler: RequestHandler) -> Subscription:
        """Answer requests on ``topic``; an exception in ``handler`` becomes ``RequestFailed``."""

    @abc.abstractmethod
    async def request(self, topic: str, payload: bytes, timeout: float) -> bytes:
        """Send a request and return the first reply.

        Raises ``RequestTimeout`` (``NoResponder`` when no server is known) or
        ``RequestFailed``.
        """

    @abc.abstractmethod
    def declare_member(self, name: str) -> Subscription:
        """Announce ``name`` as alive until cancelled, closed, or the process dies."""

    @abc.abstractmethod
    def watch_members(self, handler: MemberHandler) -> Subscription:
        """Call ``handler(name, alive)`` for current members, then for every change."""

    @abc.abstractmethod
    async def close(self) -> None:
        """Cancel subscriptions, withdraw members, release resources (idempotent)."""

    @property
    @abc.abstractmethod
    def closed(self) -> bool:
        """True once ``close`` (or a crash) has happened."""
