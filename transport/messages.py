"""The message envelope (ARCHITECTURE.md, "Messages") in msgpack, with validation and HMAC.

Every received payload goes through ``Decoder.decode``, which never raises: anything that is
not a well-formed message of this swarm (and, with a key, correctly signed) is dropped and
counted by reason in ``Decoder.dropped``. Senders use ``encode`` (or ``Sender``), which
validates the body too, so schema mistakes surface at the sender, not as silent drops.

Envelope fields: ``v`` (schema version), ``type``, ``swarm``, ``run`` (the id of one run:
a message of another run is foreign), ``src`` (agent id or service name), ``inc`` (sender
incarnation), ``seq`` (numbered per sender, incarnation and type), ``sent_at``, ``body``, and
with a swarm key ``mac`` = HMAC-SHA256 over the canonical encoding of all other fields.

Canonical encoding: the envelope normalised by its schema (numbers where floats are expected
become floats), then msgpack with map keys sorted at every level, str as str, floats as
float64 (msgpack-python's defaults). The receiver validates, normalises and re-encodes what
it decoded and checks the MAC against that, so a non-Python sender must sign the same form.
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
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import msgpack
import numpy as np

log = logging.getLogger(__name__)

VERSION = 4  # 4: the envelope's `run`; `seq` per type
MAX_BYTES = 1 << 20
MAC_FIELD = "mac"
ENVELOPE_FIELDS = ("v", "type", "swarm", "run", "src", "inc", "seq", "sent_at", "body")
MAX_NAME = 64


class Invalid(ValueError):
    """A value does not match its schema; the message names the path (``body.bids[3][1]``)."""


# --- schema language ----------------------------------------------------------------------
# A schema is one of: INT, FLOAT, STR, BOOL, Opt(s), ListOf(s), Tuple(s, ...), Record({...}),
# Packed(dtype) (a table of numbers as bytes).
# ``check(schema, value, path)`` returns the normalised value (ints widened to float where a
# float is expected) or raises Invalid.


@dataclass(frozen=True)
class _Scalar:
    kind: str


INT = _Scalar("int")
FLOAT = _Scalar("float")
STR = _Scalar("str")
BOOL = _Scalar("bool")


@dataclass(frozen=True)
class Packed:
    """Bytes holding numpy rows of `dtype` (little-endian): a long table crosses the wire
    and the validator in a few vector operations instead of a check per element. Float
    fields must be finite, or -inf where `neg_inf` allows it (a stamp never heard of)."""

    dtype: np.dtype
    neg_inf: bool = False
    floats: tuple = field(init=False, compare=False, repr=False)  # the float columns

    def __post_init__(self) -> None:
        names = self.dtype.names
        object.__setattr__(self, "floats", (None,) if names is None else tuple(
            n for n in names if self.dtype[n].kind == "f"))


F64S = Packed(np.dtype("<f8"), neg_inf=True)  # a row of floats (the stamps)
BID_ROW = np.dtype([("task", "<i8"), ("winner", "<i8"), ("bid", "<f8")])
BIDS = Packed(BID_ROW)  # (task, winner, bid) rows


def unpack(schema: Packed, value: Any) -> np.ndarray | None:
    """The rows packed in `value`, or None when it is not such a table (see `Packed`)."""
    if type(value) is not bytes or len(value) % schema.dtype.itemsize:
        return None
    rows = np.frombuffer(value, dtype=schema.dtype)
    if len(rows):
        for name in schema.floats:
            col = rows if name is None else rows[name]
            if not col.max() < math.inf:  # NaN or +inf
                return None
            if not schema.neg_inf and not col.min() > -math.inf:
                return None
    return rows


@dataclass(frozen=True)
class Opt:
    """The value may also be nil."""

    inner: Any


@dataclass(frozen=True)
class ListOf:
    """A list of any length whose elements all match ``inner``."""

    inner: Any


@dataclass(frozen=True)
class Tuple:
    """A list of exactly ``len(items)`` elements, element ``i`` matching ``items[i]``."""

    items: tuple

    def __init__(self, *items: Any) -> None:
        object.__setattr__(self, "items", items)


@dataclass(frozen=True)
class Record:
    """A map with exactly these string keys (none missing, none extra)."""

    fields: Mapping[str, Any]


XY = Tuple(FLOAT, FLOAT)

TASK = Record(
    {
        "id": INT,
        "pickup": XY,
        "delivery": XY,
        "t_start": FLOAT,
        "t_end": FLOAT,
        "request": FLOAT,
        "cargo": STR,
        "value": FLOAT,
        "parent": Opt(INT),
    }
)

# The one table of body schemas: edit here when the protocol changes (and bump VERSION when
# an old peer could misread the new form).
BODY_SCHEMAS: Mapping[str, Record] = MappingProxyType({
    "tasks": Record({"tasks": ListOf(TASK)}),
    "state": Record(
        {
            "bids": BIDS,
            "stamps": F64S,  # one per fleet member, in the fleet's order
            "committed": ListOf(Tuple(INT, INT)),
            "delivered": ListOf(INT),
            "dead": ListOf(Tuple(INT, INT)),
            "status": STR,
        }
    ),
    "delivery": Record({"task": INT, "agent": INT, "t": FLOAT, "pickup_t": FLOAT}),
    "plan_request": Record(
        {
            "agent": INT,
            "size": INT,
            "speed": INT,
            "start": XY,
            "t0": FLOAT,
            "targets": ListOf(XY),
            "hold_until": FLOAT,  # stay at `start` until then first (0: no hold)
        }
    ),
    "plan_ack": Record({"agent": INT, "t0": FLOAT}),  # got the path asked for at `t0`
    "plan_reply": Record(
        {
            "agent": INT,
            "ok": BOOL,
            "moves": ListOf(Tuple(FLOAT, FLOAT, FLOAT, FLOAT, FLOAT, FLOAT)),
            "tick": FLOAT,
            "solver": STR,
            "reason": STR,
        }
    ),
    # the planner to robots whose reserved paths cross a robot that went silent (a body it
    # holds now), each with the time it did: stop before it and ask again (swarm/actor.py)
    "replan": Record({"robots": ListOf(Tuple(INT, FLOAT))}),
    # multi-process swarms (swarm/zenoh_fleet.py): the launcher's time zero, its request to
    # stop, and what each robot process executed (the report is built from these)
    "start": Record({"epoch": FLOAT}),
    "stop": Record({"reason": STR}),
    "summary": Record(
        {
            "agent": INT,
            "final": BOOL,
            "pos": XY,
            "moves": ListOf(Tuple(FLOAT, FLOAT, FLOAT, FLOAT, FLOAT, FLOAT)),
            "leg": ListOf(Tuple(FLOAT, FLOAT, FLOAT, FLOAT, FLOAT, FLOAT)),  # being walked
            "tick": FLOAT,
            "events": ListOf(Tuple(INT, STR, FLOAT)),
            "committed": ListOf(Tuple(INT, STR, FLOAT, FLOAT, FLOAT)),
            "plan_failures": INT,
            "views": ListOf(Tuple(INT, INT)),
            "counters": ListOf(Tuple(STR, INT)),
        }
    ),
})


def check(schema: Any, value: Any, path: str) -> Any:
    """Validate ``value`` against ``schema``; return it normalised or raise ``Invalid``."""
    if isinstance(schema, _Scalar):
        kind = schema.kind
        if kind == "int":
            if type(value) is not int:
                raise Invalid(f"{path}: expected int, got {type(value).__name__}")
            return value
        if kind == "float":
            if type(value) is int:
                return float(value)
            if type(value) is not float:
                raise Invalid(f"{path}: expected number, got {type(value).__name__}")
            if not math.isfinite(value):
                raise Invalid(f"{path}: not finite")
            return value
        if kind == "str":
            if type(value) is not str:
                raise Invalid(f"{path}: expected str, got {type(value).__name__}")
            return value
        if type(value) is not bool:
            raise Invalid(f"{path}: expected bool, got {type(value).__name__}")
        return value
    if isinstance(schema, Packed):
        if unpack(schema, value) is None:
            raise Invalid(f"{path}: expected bytes of {schema.dtype.itemsize}-byte rows "
                          f"with finite numbers")
        return value
    if isinstance(schema, Opt):
        return None if value is None else check(schema.inner, value, path)
    if isinstance(schema, ListOf):
        if type(value) not in (list, tuple):
            raise Invalid(f"{path}: expected list, got {type(value).__name__}")
        return [check(schema.inner, v, f"{path}[{i}]") for i, v in enumerate(value)]
    if isinstance(schema, Tuple):
        if type(value) not in (list, tuple) or len(value) != len(schema.items):
            raise Invalid(f"{path}: expected a list of {len(schema.items)}")
        return [check(s, v, f"{path}[{i}]") for i, (s, v) in enumerate(zip(schema.items, value))]
    if isinstance(schema, Record):
        if not isinstance(value, dict):
            raise Invalid(f"{path}: expected map, got {type(value).__name__}")
        missing = schema.fields.keys() - value.keys()
        if missing:
            raise Invalid(f"{path}: missing {sorted(missing)[0]!r}")
        extra = value.keys() - schema.fields.keys()
        if extra:
            raise Invalid(f"{path}: unexpected {sorted(map(str, extra))[0]!r}")
        return {k: check(schema.fields[k], value[k], f"{path}.{k}") for k in sorted(schema.fields)}
    raise TypeError(f"bad schema at {path}: {schema!r}")


class _Mismatch(Exception):
    """Raised by compiled validators; cheap, carries no path (``check`` finds it)."""


def _fail(*_: Any) -> Any:
    raise _Mismatch


def compile_schema(schema: Any) -> Callable[[Any], Any]:
    """A fast validator for ``schema``: returns the normalised value (records with sorted
    keys) or raises ``_Mismatch``. ``check`` is the slow twin that reports the path."""
    if isinstance(schema, _Scalar):
        if schema.kind == "int":
            return lambda v: v if type(v) is int else _fail()
        if schema.kind == "str":
            return lambda v: v if type(v) is str else _fail()
        if schema.kind == "bool":
            return lambda v: v if type(v) is bool else _fail()
        isfinite = math.isfinite

        def number(v: Any) -> float:
            t = type(v)
            if t is float and isfinite(v):
                return v
            if t is int:
                return float(v)
            raise _Mismatch

        return number
    if isinstance(schema, Packed):
        return lambda v: v if unpack(schema, v) is not None else _fail()
    if isinstance(schema, Opt):
        inner = compile_schema(schema.inner)
        return lambda v: None if v is None else inner(v)
    generated = _generate(schema)
    if generated is not None:
        return generated
    if isinstance(schema, ListOf):
        inner = compile_schema(schema.inner)

        def list_of(v: Any) -> list:
            if type(v) is not list and type(v) is not tuple:
                raise _Mismatch
            return [inner(x) for x in v]

        return list_of
    if isinstance(schema, Tuple):
        items = tuple(compile_schema(s) for s in schema.items)
        n = len(items)

        def fixed(v: Any) -> list:
            if (type(v) is not list and type(v) is not tuple) or len(v) != n:
                raise _Mismatch
            return [f(x) for f, x in zip(items, v)]

        return fixed
    if isinstance(schema, Record):
        # straight-line code, one call per field: a comprehension over the fields cost a
        # frame and a zip on every message
        keys = sorted(schema.fields)
        scope: dict[str, Any] = {f"f{n}": compile_schema(schema.fields[k])
                                 for n, k in enumerate(keys)}
        scope.update(M=_Mismatch, keyset=frozenset(keys))
        fields = ", ".join(f"{k!r}: f{n}(v[{k!r}])" for n, k in enumerate(keys))
        exec("def record(v):\n"  # noqa: S102 - code generated from our own schema table
             "    if not isinstance(v, dict) or v.keys() != keyset: raise M\n"
             f"    return {{{fields}}}\n", scope)
        return scope["record"]
    raise TypeError(f"bad schema: {schema!r}")


def _scalar_lines(kind: str, var: str, indent: str, convert: str) -> list[str]:
    """Check one scalar; ``convert`` is what to do with an int where a float is expected."""
    if kind == "float":
        return [f"{indent}if type({var}) is float:",
                f"{indent}    if not isfinite({var}): raise M",
                f"{indent}elif type({var}) is int: {convert}",
                f"{indent}else: raise M"]
    return [f"{indent}if type({var}) is not {kind}: raise M"]


def _generate(schema: Any) -> Callable[[Any], Any] | None:
    """Generated straight-line code for the hot shapes (lists of scalar tuples, such as
    ``bids``, and lists of scalars); None for other shapes. Same semantics as ``check``.

    Two functions are generated: ``check`` returns the value itself when nothing needs
    converting (the usual case: our encoder already sent floats), and ``copy`` builds a
    normalised copy, which ``check`` falls back to when it meets an int for a float.
    """
    is_list = isinstance(schema, ListOf)
    item = schema.inner if is_list else schema
    if isinstance(item, _Scalar) and is_list:
        names, items = ["x"], [item]
    elif isinstance(item, Tuple) and all(isinstance(i, _Scalar) for i in item.items):
        names, items = [f"x{i}" for i in range(len(item.items))], list(item.items)
    else:
        return None
    seq = "(type({0}) is not list and type({0}) is not tuple)"
    src = "e" if is_list else "v"
    value = f"[{', '.join(names)}]" if isinstance(item, Tuple) else "x"

    def function(fname: str, copy: bool) -> list[str]:
        lines = [f"def {fname}(v):", f"    if {seq.format('v')}: raise M"]
        indent = "    "
        if is_list:
            if copy:
                lines += ["    out = []", "    append = out.append"]
            lines.append("    for e in v:")
            indent = "        "
        if isinstance(item, Tuple):
            lines.append(f"{indent}if {seq.format(src)} or len({src}) != {len(names)}: raise M")
            lines.append(f"{indent}{', '.join(names)}, = {src}")
        else:
            lines.append(f"{indent}x = {src}")
        for name, it in zip(names, items):
            convert = f"{name} = float({name})" if copy else "return copy(v)"
            lines += _scalar_lines(it.kind, name, indent, convert)
        if copy:
            lines += ([f"{indent}append({value})", "    return out"] if is_list
                      else [f"    return {value}"])
        else:
            lines.append("    return v")
        return lines

    code = "\n".join(function("copy", True) + function("check", False))
    scope: dict[str, Any] = {"M": _Mismatch, "isfinite": math.isfinite}
    exec(code, scope)  # noqa: S102 - code generated from our own schema table
    return scope["check"]


_VALIDATORS: Mapping[str, Callable[[Any], Any]] = MappingProxyType(
    {t: compile_schema(s) for t, s in BODY_SCHEMAS.items()}
)


def validate_body(type: str, body: Any) -> dict[str, Any]:
    """The normalised body of a message of ``type``, or ``Invalid`` naming the bad path."""
    try:
        return _VALIDATORS[type](body)
    except (_Mismatch, TypeError, ValueError):
        check(BODY_SCHEMAS[type], body, "body")  # raises with the path
        raise Invalid("body: does not match its schema") from None


# --- envelope -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Message:
    """A validated message. ``body`` holds plain msgpack data; treat it as read-only."""

    type: str
    swarm: str
    src: int | str
    inc: int
    seq: int
    sent_at: float
    body: dict[str, Any]
    run: str = ""
    v: int = VERSION
    signed: bool = False
    # what receivers derive from the body, kept with it: a decoder hands one broadcast to
    # every endpoint it reaches as the same object, so each derivation is done once
    memo: dict = field(default_factory=dict, compare=False, repr=False)

    def fields(self) -> dict[str, Any]:
        """The envelope as a plain map, without ``mac`` (what is signed)."""
        return {
            "v": self.v,
            "type": self.type,
            "swarm": self.swarm,
            "run": self.run,
            "src": self.src,
            "inc": self.inc,
            "seq": self.seq,
            "sent_at": self.sent_at,
            "body": self.body,
        }


def _sorted(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _sorted(obj[k]) for k in sorted(obj)}
    if isinstance(obj, (list, tuple)):
        return [_sorted(v) for v in obj]
    return obj


def _pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)

_SORTED_FIELDS = tuple(sorted(ENVELOPE_FIELDS))


def _canonical_env(env: Mapping[str, Any]) -> dict[str, Any]:
    """The envelope with sorted keys, for a body already normalised by ``validate_body``."""
    return {k: env[k] for k in _SORTED_FIELDS}


def canonical(envelope: Mapping[str, Any]) -> bytes:
    """The canonical msgpack encoding (keys sorted at every level) used for the MAC."""
    return msgpack.packb(_sorted(dict(envelope)), use_bin_type=True)


def sign(envelope: Mapping[str, Any], key: bytes) -> bytes:
    """HMAC-SHA256 of the canonical encoding of ``envelope`` (without ``mac``)."""
    return hmac.new(key, canonical(envelope), hashlib.sha256).digest()


def _key(key: bytes | str | None) -> bytes | None:
    if key is None or key == b"" or key == "":
        return None
    return key.encode() if isinstance(key, str) else bytes(key)


def _check_src(src: Any, path: str = "src") -> int | str:
    if type(src) is int:
        if src < 0:
            raise Invalid(f"{path}: negative agent id")
        return src
    if type(src) is str and 0 < len(src) <= MAX_NAME:
        return src
    raise Invalid(f"{path}: expected agent id (int) or service name (str)")


def _check_header(d: Mapping[str, Any]) -> None:
    """Envelope fields other than ``v``, ``type``, ``swarm`` and ``body``."""
    src, inc, seq, sent_at = d["src"], d["inc"], d["seq"], d["sent_at"]
    if type(d["run"]) is not str or len(d["run"]) > MAX_NAME:
        raise Invalid(f"run: expected str of at most {MAX_NAME} characters")
    if type(src) is not int or src < 0:
        _check_src(src)
    if type(inc) is not int or inc < 0:
        raise Invalid("inc: expected int >= 0")
    if type(seq) is not int or seq < 0:
        raise Invalid("seq: expected int >= 0")
    if type(sent_at) is not float or not math.isfinite(sent_at):
        check(FLOAT, sent_at, "sent_at")


def encode(msg: Message, key: bytes | str | None = None) -> bytes:
    """Validate ``msg`` and encode it; with ``key``, add the HMAC. Raises ``Invalid``."""
    if msg.type not in BODY_SCHEMAS:
        raise Invalid(f"type: unknown message type {msg.type!r}")
    env = msg.fields()
    _check_header(env)
    env["sent_at"] = float(env["sent_at"])
    env["body"] = validate_body(msg.type, msg.body)
    env = _canonical_env(env)
    k = _key(key)
    if k is not None:
        env[MAC_FIELD] = hmac.new(k, _pack(env), hashlib.sha256).digest()
    return _pack(env)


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

    def encode(self, type: str, body: Mapping[str, Any], sent_at: float) -> bytes:
        seq = self.seqs[type] = self.seqs.get(type, 0) + 1
        msg = Message(type, self.swarm, self.src, self.inc, seq, sent_at, dict(body), self.run)
        return encode(msg, self.key)


_ENVELOPE = frozenset(ENVELOPE_FIELDS)
_ALLOWED = _ENVELOPE | {MAC_FIELD}


@dataclass
class Decoder:
    """Turns bytes into ``Message`` or ``None``; counts every drop by reason.

    Reasons: ``oversized``, ``malformed`` (not msgpack, or trailing bytes), ``not_map``,
    ``bad_envelope`` (missing, extra or ill-typed envelope fields), ``bad_version``,
    ``unknown_type``, ``foreign_swarm``, ``foreign_run``, ``unsigned``, ``bad_signature``,
    ``bad_body``. Without a key, a ``mac`` field is ignored (not checked); with ``run`` None,
    messages of any run pass (a process that has not yet learnt its run's id). A small cache
    lets one decoder shared by many endpoints decode a broadcast once.
    """

    swarm: str
    key: bytes | str | None = None
    run: str | None = None
    max_bytes: int = MAX_BYTES
    cache_size: int = 64
    dropped: Counter = field(default_factory=Counter)
    accepted: int = 0
    _cache: OrderedDict = field(default_factory=OrderedDict, repr=False)

    def __post_init__(self) -> None:
        self.key = _key(self.key)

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
            obj = msgpack.unpackb(data, raw=False, strict_map_key=True, use_list=True)
        except Exception as exc:  # noqa: BLE001 - any unpack failure is "malformed"
            return self._drop("malformed", f"{type(exc).__name__}: {exc}")
        if not isinstance(obj, dict):
            return self._drop("not_map", type(obj).__name__)
        if not (_ENVELOPE <= obj.keys() <= _ALLOWED):
            missing = [f for f in ENVELOPE_FIELDS if f not in obj]
            extra = [k for k in obj if k not in _ALLOWED]
            return self._drop("bad_envelope", f"missing {missing} extra {extra}")
        if type(obj["v"]) is not int:
            return self._drop("bad_envelope", "v: expected int")
        if obj["v"] != VERSION:
            return self._drop("bad_version", f"v={obj['v']}")
        if type(obj["type"]) is not str or type(obj["swarm"]) is not str:
            return self._drop("bad_envelope", "type and swarm must be str")
        if obj["type"] not in BODY_SCHEMAS:
            return self._drop("unknown_type", obj["type"][:40])
        if obj["swarm"] != self.swarm:
            return self._drop("foreign_swarm", obj["swarm"][:40])
        mac = obj.pop(MAC_FIELD, None)
        if self.key is not None and mac is None:
            return self._drop("unsigned", "no mac")
        try:
            _check_header(obj)
        except Invalid as exc:
            return self._drop("bad_envelope", str(exc))
        try:
            body = validate_body(obj["type"], obj["body"])
        except Invalid as exc:
            return self._drop("bad_body", str(exc))
        if self.run is not None and obj["run"] != self.run:
            return self._drop("foreign_run", obj["run"][:40])
        if self.key is not None:
            obj["body"], obj["sent_at"] = body, float(obj["sent_at"])
            expected = hmac.new(self.key, _pack(_canonical_env(obj)), hashlib.sha256).digest()
            if type(mac) is not bytes or not hmac.compare_digest(mac, expected):
                return self._drop("bad_signature", "mac mismatch")
        self.accepted += 1
        return Message(
            type=obj["type"],
            swarm=obj["swarm"],
            run=obj["run"],
            src=obj["src"],
            inc=obj["inc"],
            seq=obj["seq"],
            sent_at=float(obj["sent_at"]),
            body=body,
            v=obj["v"],
            signed=self.key is not None,
        )

    def _drop(self, reason: str, detail: str) -> None:
        self.dropped[reason] += 1
        log.debug("dropped message (%s): %s", reason, detail)
        return None


def swarm_key(value: str | bytes | None = None, *, env: Mapping[str, str] | None = None,
              ) -> bytes | None:
    """The swarm key: ``value`` (``--swarm-key``) or else ``GCBHA_SWARM_KEY`` from ``env``
    (default ``os.environ``); None when neither is set, i.e. an unsigned swarm."""
    if value:
        return _key(value)
    return _key((os.environ if env is None else env).get("GCBHA_SWARM_KEY"))
