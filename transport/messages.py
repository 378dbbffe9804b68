"""The message envelope (ARCHITECTURE.md, "Messages") in msgpack, with typed bodies and HMAC.

Every received payload goes through ``Decoder.decode``, which never raises: anything that is
not a well-formed message of this swarm and run (and, with a key, correctly signed) is
dropped and counted by reason in ``Decoder.dropped``. Senders use ``encode`` (or
``Sender``), which validates the body too, so mistakes surface at the sender.

Envelope fields, in this order: ``v`` (schema version), ``type``, ``swarm``, ``run`` (the
id of one run: a message of another run is foreign), ``src`` (agent id or service name),
``inc`` (sender incarnation), ``seq`` (numbered per sender, incarnation and type),
``sent_at``, ``body``, and with a swarm key ``mac`` = HMAC-SHA256 over the canonical
encoding of the others: a msgpack map of those fields in this order, the body as the very
bytes sent, floats as float64 (what ``canonical`` builds).

Bodies are typed: each message type is a ``Body`` (a ``msgspec.Struct``) registered by the
module that owns it (the robots' in agents/protocol.py, the processes' in swarm/summary.py)
and handed to ``Decoder`` and ``Sender`` as a ``protocol`` (type -> Body). The transport
knows none of them. msgspec checks every field's type in C as it decodes (an int where a
float is expected becomes a float; floats must be finite); ``Body.problem`` adds what a type
cannot say (the packed tables of numbers). Handlers get the body as that struct, read by
attribute (lists, tuples of fixed-length fields, bytes inside), from the decoder to the
handler.

A MAC proves membership of the swarm, not freshness: a replay within a run is caught by the
receiver's ``Freshness`` (transport/freshness.py: ``seq`` seen before, ``sent_at`` too far
from its clock), one from another run by ``run``.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import math
import os
from collections import Counter, OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Annotated, Any

import msgpack
import msgspec
import numpy as np

log = logging.getLogger(__name__)

VERSION = 5  # the envelope's schema: typed bodies, the body signed as sent
MAX_BYTES = 1 << 20
MAC_FIELD = "mac"
ENVELOPE_FIELDS = ("v", "type", "swarm", "run", "src", "inc", "seq", "sent_at", "body")
MAX_NAME = 64
_BIG = 1.7976931348623157e308

Finite = Annotated[float, msgspec.Meta(ge=-_BIG, le=_BIG)]  # NaN and infinities fail
Count = Annotated[int, msgspec.Meta(ge=0)]
Name = Annotated[str, msgspec.Meta(min_length=1, max_length=MAX_NAME)]


class Invalid(ValueError):
    """A value does not match its type; the message names the path (``body.bids``)."""


class Body(msgspec.Struct, forbid_unknown_fields=True):
    """A message body; subclasses are the protocol's types, registered by their owners."""

    def problem(self) -> str | None:
        """What is wrong beyond the fields' types (None: nothing)."""
        return None


Protocol = Mapping[str, type[Body]]


def packed_problem(value: bytes, columns: int, floats: tuple[int, ...], path: str,
                   neg_inf: bool = False) -> str | None:
    """Bytes holding rows of `columns` little-endian 8-byte numbers (ints or floats) cross
    the wire and the check in a few vector operations instead of one per element. The
    columns `floats` must be finite, or -inf where `neg_inf` allows it (a stamp never heard
    of)."""
    if len(value) % (8 * columns):
        return f"{path}: expected bytes of {8 * columns}-byte rows with finite numbers"
    if value and floats:
        table = np.frombuffer(value, dtype="<f8").reshape(-1, columns)
        for k in floats:
            col = table[:, k]
            if not (col.max() < math.inf if neg_inf else np.isfinite(col).all()):  # NaN fails
                return f"{path}: expected bytes of {8 * columns}-byte rows with finite numbers"
    return None


class _Envelope(msgspec.Struct, forbid_unknown_fields=True, omit_defaults=True):
    v: int
    type: str
    swarm: str
    run: Annotated[str, msgspec.Meta(max_length=MAX_NAME)]
    src: Count | Name
    inc: Count
    seq: Count
    sent_at: Finite
    body: msgspec.Raw
    mac: Any = None  # bytes (anything else is a wrong signature, not a malformed message)


_MAP = msgspec.msgpack.Decoder(dict[str, msgspec.Raw])
_ENV = msgspec.msgpack.Decoder(_Envelope)
_ENC = msgspec.msgpack.Encoder()


@dataclass(frozen=True)
class Message:
    """A validated message. ``body`` is its type's ``Body`` struct; treat it as read-only."""

    type: str
    swarm: str
    src: int | str
    inc: int
    seq: int
    sent_at: float
    body: Body
    run: str = ""
    v: int = VERSION
    signed: bool = False
    # what receivers derive from the body, kept with it: a decoder hands one broadcast to
    # every endpoint it reaches as the same object, so each derivation is done once
    memo: dict = field(default_factory=dict, compare=False, repr=False)

    def fields(self) -> dict[str, Any]:
        """The envelope as a plain map, without ``mac`` (the body as plain data)."""
        return {"v": self.v, "type": self.type, "swarm": self.swarm, "run": self.run,
                "src": self.src, "inc": self.inc, "seq": self.seq, "sent_at": self.sent_at,
                "body": plain(self.body)}


def _key(key: bytes | str | None) -> bytes | None:
    if key is None or key == b"" or key == "":
        return None
    return key.encode() if isinstance(key, str) else bytes(key)


def _signed_form(env: _Envelope) -> bytes:
    return _ENC.encode(msgspec.structs.replace(env, mac=None))


def _mac(key: bytes, env: _Envelope) -> bytes:
    return hmac.digest(key, _signed_form(env), "sha256")


def canonical(envelope: Mapping[str, Any]) -> bytes:
    """The canonical encoding of an envelope given as a map (without ``mac``): what the MAC
    is computed over. The body is packed as given (msgpack keeps a map's order)."""
    env = _ENV.decode(msgpack.packb({**{k: envelope[k] for k in ENVELOPE_FIELDS},
                                     "body": None}, use_bin_type=True))
    body = msgpack.packb(envelope["body"], use_bin_type=True)
    return _signed_form(msgspec.structs.replace(env, body=msgspec.Raw(body)))


def sign(envelope: Mapping[str, Any], key: bytes) -> bytes:
    """HMAC-SHA256 of the canonical encoding of ``envelope`` (without ``mac``)."""
    return hmac.new(key, canonical(envelope), hashlib.sha256).digest()


def plain(body: Any) -> Any:
    """A body as plain data (maps, lists, tuples, bytes): a struct's fields in its order."""
    return msgspec.to_builtins(body, builtin_types=(bytes,)) if isinstance(body, Body) else body


def typed_body(protocol: Protocol, type: str, body: Body | Mapping[str, Any]) -> Body:
    """``body`` (a map, or a struct, checked as if it came as plain data) as its type, or
    ``Invalid`` naming the bad path: what a receiver would make of it."""
    cls = protocol.get(type)
    if cls is None:
        raise Invalid(f"type: unknown message type {type!r}")
    try:
        typed = msgspec.convert(plain(body), cls)
    except msgspec.ValidationError as exc:
        raise Invalid(f"body: {exc}") from None
    problem = typed.problem()
    if problem is not None:
        raise Invalid(problem)
    return typed


def encode(msg: Message, key: bytes | str | None = None, protocol: Protocol | None = None
           ) -> bytes:
    """Validate ``msg`` (its body a struct or a map) and encode it; with ``key``, add the
    HMAC. Raises ``Invalid``."""
    return _encode(msg, typed_body(protocol or {}, msg.type, msg.body), key)


def _encode(msg: Message, body: Body, key: bytes | str | None) -> bytes:
    """``msg`` with its validated ``body``, encoded (and signed with ``key``)."""
    try:  # (decoded, not converted: the body's place takes any value)
        env = _ENV.decode(_ENC.encode({**{k: getattr(msg, k) for k in ENVELOPE_FIELDS[:-1]},
                                       "body": None}))
    except (msgspec.ValidationError, msgspec.EncodeError, TypeError) as exc:
        raise Invalid(f"envelope: {exc}") from None
    env = msgspec.structs.replace(env, sent_at=float(env.sent_at),
                                  body=msgspec.Raw(_ENC.encode(body)))
    k = _key(key)
    if k is not None:
        env = msgspec.structs.replace(env, mac=_mac(k, env))
    return _ENC.encode(env)


@dataclass
class Sender:
    """Stamps outgoing messages of one endpoint: swarm, run, source, incarnation, and a
    sequence number per message type (so a receiver's gaps in one type are messages of that
    type it missed)."""

    swarm: str
    src: int | str
    inc: int = 0
    key: bytes | str | None = None
    run: str = ""
    seqs: dict[str, int] = field(default_factory=dict)
    protocol: Protocol | None = None

    def encode(self, type: str, body: Body | Mapping[str, Any], sent_at: float) -> bytes:
        """``body`` validated as its type (``Invalid`` if not), stamped and encoded."""
        seq = self.seqs[type] = self.seqs.get(type, 0) + 1
        typed = typed_body(self.protocol or {}, type, body)
        msg = Message(type, self.swarm, self.src, self.inc, seq, sent_at, typed, self.run)
        return _encode(msg, typed, self.key)


@dataclass
class Decoder:
    """Turns bytes into ``Message`` or ``None``; counts every drop by reason.

    Reasons: ``oversized``, ``malformed`` (not msgpack, trailing bytes, a key not a str),
    ``not_map``, ``bad_envelope`` (missing, extra or ill-typed envelope fields),
    ``bad_version``, ``unknown_type`` (not in the ``protocol``), ``foreign_swarm``,
    ``foreign_run``, ``unsigned``, ``bad_signature``, ``bad_body``. Without a key, a ``mac``
    field is ignored (not checked); with ``run`` None, messages of any run pass (a process
    that has not yet learnt its run's id). A small cache lets one decoder shared by many
    endpoints decode a broadcast once.
    """

    swarm: str
    key: bytes | str | None = None
    run: str | None = None
    protocol: Protocol = field(default_factory=dict)
    max_bytes: int = MAX_BYTES
    cache_size: int = 64
    dropped: Counter = field(default_factory=Counter)
    accepted: int = 0
    _cache: OrderedDict = field(default_factory=OrderedDict, repr=False)
    _bodies: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.key = _key(self.key)
        self._bodies = {t: msgspec.msgpack.Decoder(cls) for t, cls in self.protocol.items()}

    def adopt_run(self, run: str) -> None:
        """From now on only messages of run `run` pass."""
        self.run = run
        self._cache.clear()

    def decode(self, data: Any) -> Message | None:
        """Return the validated message, or ``None`` (and count why). Never raises."""
        try:
            if not isinstance(data, (bytes, bytearray, memoryview)):
                return self._drop("malformed", "payload is not bytes")
            data = bytes(data)
            if len(data) > self.max_bytes:
                return self._drop("oversized", f"{len(data)} > {self.max_bytes} bytes")
            if self.cache_size:
                hit = self._cache.get(data)
                if hit is not None:
                    self._cache.move_to_end(data)
                    self.accepted += 1
                    return hit
            msg = self._decode(data)
            if msg is not None and self.cache_size:
                self._cache[data] = msg
                if len(self._cache) > self.cache_size:
                    self._cache.popitem(last=False)
            return msg
        except Exception as exc:  # noqa: BLE001 - decode must never raise
            return self._drop("malformed", f"unexpected {type(exc).__name__}: {exc}")

    def _decode(self, data: bytes) -> Message | None:
        try:
            env = _ENV.decode(data)
        except msgspec.ValidationError as exc:  # (a DecodeError too: this one first)
            return self._envelope_error(data, exc)
        except msgspec.DecodeError as exc:
            return self._drop("malformed", str(exc))
        if env.v != VERSION:
            return self._drop("bad_version", f"v={env.v}")
        decoder = self._bodies.get(env.type)
        if decoder is None:
            return self._drop("unknown_type", env.type[:40])
        if env.swarm != self.swarm:
            return self._drop("foreign_swarm", env.swarm[:40])
        if self.key is not None and env.mac is None:
            return self._drop("unsigned", "no mac")
        try:
            typed = decoder.decode(env.body)
        except (msgspec.ValidationError, msgspec.DecodeError) as exc:
            return self._drop("bad_body", str(exc))
        problem = typed.problem()
        if problem is not None:
            return self._drop("bad_body", problem)
        if self.run is not None and env.run != self.run:
            return self._drop("foreign_run", env.run[:40])
        if self.key is not None:
            if type(env.mac) is not bytes or not hmac.compare_digest(env.mac,
                                                                     _mac(self.key, env)):
                return self._drop("bad_signature", "mac mismatch")
        self.accepted += 1
        return Message(type=env.type, swarm=env.swarm, src=env.src, inc=env.inc, seq=env.seq,
                       sent_at=env.sent_at, run=env.run, v=env.v, signed=self.key is not None,
                       body=typed)

    def _envelope_error(self, data: bytes, exc: msgspec.ValidationError) -> None:
        """An envelope that is msgpack but not of the envelope's shape: not a map at all,
        a map with a key that is not a str, or ill-typed fields."""
        try:
            msgspec.msgpack.decode(data)  # well-formed msgpack, nothing trailing?
        except msgspec.DecodeError as inner:
            return self._drop("malformed", str(inner))
        try:
            _MAP.decode(data)
        except msgspec.ValidationError as inner:
            if str(inner).startswith("Expected `object`"):
                return self._drop("not_map", str(inner))
            return self._drop("malformed", str(inner))
        return self._drop("bad_envelope", str(exc))

    def _drop(self, reason: str, detail: str) -> None:
        self.dropped[reason] += 1
        log.debug("dropped message (%s): %s", reason, detail)
        return None


def swarm_key(value: str | bytes | None = None, *, env: Mapping[str, str] | None = None,
              ) -> bytes | None:
    """The swarm key: ``value`` (``--swarm-key``) or else ``GCBHA_SWARM_KEY`` from ``env``
    (default ``os.environ``); None when neither is set."""
    if value:
        return _key(value)
    return _key((os.environ if env is None else env).get("GCBHA_SWARM_KEY"))
