"""Envelope, typed bodies and HMAC: every drop reason with crafted bytes, round trips,
fuzzing."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcbha.swarm.protocol import PROTOCOL
from gcbha.agents.protocol import BID_ROW
from gcbha.transport.messages import (
    VERSION,
    Decoder,
    Invalid,
    Message,
    Sender,
    canonical,
    plain,
    sign,
    typed_body,
    swarm_key,
)
from gcbha.transport.messages import encode as encode_with


def encode(msg, key=None):
    return encode_with(msg, key, PROTOCOL)

KEY = b"swarm-secret"

BODIES = {
    "tasks": {"tasks": [{"id": 1, "pickup": [1, 2], "delivery": [3.5, 4], "t_start": 0,
                         "t_end": 50.0, "request": 20, "cargo": "general", "value": 200.0,
                         "parent": None},
                        {"id": 2, "pickup": [0, 0], "delivery": [1, 1], "t_start": 1.0,
                         "t_end": 9.0, "request": 5.0, "cargo": "special", "value": 1,
                         "parent": 1}]},
    "state": {"bids": np.array([(1, 3, 12.5), (2, 4, 0.0)], dtype=BID_ROW).tobytes(), "stamps": np.array([-np.inf, 1.0, 2.0]).tobytes(),
              "committed": [[1, 3]], "delivered": [7], "dead": [[9, 0]], "status": "bidding"},
    "delivery": {"task": 1, "agent": 3, "t": 12, "pickup_t": 5.5},
    "plan_request": {"agent": 3, "size": 1, "speed": 2, "start": [0, 0], "t0": 0.0, "hold_until": 0.0,
                     "targets": [[1, 2], [3, 4]]},
    "plan_reply": {"agent": 3, "ok": True, "moves": [[0, 0, 0, 1, 1, 0]], "tick": 0.5,
                   "solver": "cbs", "reason": ""},
    "start": {"epoch": 1765500000},
    "stop": {"reason": "done"},
    "replan": {"robots": [[4, 12.5], [7, 12]]},
    "plan_ack": {"agent": 3, "t0": 4.5},
    "summary": {"agent": 3, "final": False, "pos": [1, 2], "moves": [[0, 0, 0, 1, 1, 0]],
                "leg": [[0, 0, 0, 1, 1, 0], [1, 1, 0, 2, 2, 0]], "tick": 0.5,
                "events": [[1, "pickup", 4.0]],
                "committed": [[1, "pickup", 1, 2, 3.5]], "plan_failures": 0,
                "views": [[1, 3]], "counters": [["sent", 5]]},
}


def msg(type_: str = "state", **kw) -> Message:
    base = dict(type=type_, swarm="sw", src=3, inc=0, seq=1, sent_at=1.5,
                body=BODIES[type_])
    base.update(kw)
    return Message(**base)


def raw(env: dict) -> bytes:
    return msgpack.packb(env, use_bin_type=True)


def bid_rows(rows) -> bytes:
    return np.array(rows, dtype=BID_ROW).tobytes()


def envelope(**over) -> dict:
    env = msg().fields()
    env.update(over)
    return env


def test_every_type_round_trips_and_ints_widen_to_floats():
    assert set(BODIES) == set(PROTOCOL)
    dec = Decoder("sw", protocol=PROTOCOL)
    for t in BODIES:
        out = dec.decode(encode(msg(t)))
        assert out is not None and out.type == t and out.src == 3
    reply = dec.decode(encode(msg("plan_reply")))
    assert isinstance(reply.body, PROTOCOL["plan_reply"])  # the typed struct, to the handler
    assert list(reply.body.moves[0]) == [0.0] * 3 + [1.0, 1.0, 0.0]
    assert all(type(v) is float for v in reply.body.moves[0])
    assert type(dec.decode(encode(msg("delivery"))).body.t) is float
    assert not dec.dropped


def test_service_source_and_sender_sequence():
    s = Sender("sw", "planner", inc=2, key=KEY, protocol=PROTOCOL)
    a, b = (Decoder("sw", key=KEY, protocol=PROTOCOL).decode(s.encode("delivery", BODIES["delivery"], 1.0))
            for _ in range(2))
    assert a.src == "planner" and a.inc == 2 and a.signed and b.seq == a.seq + 1


def test_signed_round_trip_and_canonical_mac():
    data = encode(msg(), key=KEY)
    out = Decoder("sw", key=KEY, protocol=PROTOCOL).decode(data)
    assert out is not None and out.signed
    obj = msgpack.unpackb(data)
    mac = obj.pop("mac")
    assert mac == sign(obj, KEY)
    # key order of the map does not matter: the MAC is over the canonical form
    assert canonical(dict(reversed(list(obj.items())))) == canonical(obj)


def test_encode_rejects_bad_bodies():
    with pytest.raises(Invalid, match=r"bids"):
        encode(msg(body={**BODIES["state"], "bids": [[1, 2]]}))
    with pytest.raises(Invalid, match="unknown message type"):
        encode(Message("bogus", "sw", 1, 0, 1, 0.0, {}))
    with pytest.raises(Invalid, match="inc"):
        encode(msg(inc=-1))


def _reason(data, decoder=None) -> str:
    dec = decoder or Decoder("sw", protocol=PROTOCOL)
    assert dec.decode(data) is None
    assert sum(dec.dropped.values()) == 1, dec.dropped
    return next(iter(dec.dropped))


@pytest.mark.parametrize(
    "data, reason",
    [
        (b"\xc1", "malformed"),                                  # never-used msgpack byte
        (b"", "malformed"),
        (raw(envelope()) + b"\x00", "malformed"),                # trailing bytes
        ("not bytes", "malformed"),
        (raw([1, 2, 3]), "not_map"),
        (raw(7), "not_map"),
        (raw({k: v for k, v in envelope().items() if k != "seq"}), "bad_envelope"),
        (raw(envelope(extra=1)), "bad_envelope"),
        (raw(envelope(v="1")), "bad_envelope"),
        (raw(envelope(v=VERSION + 1)), "bad_version"),
        (raw(envelope(type="bogus")), "unknown_type"),
        (raw(envelope(type=5)), "bad_envelope"),
        (raw(envelope(swarm="other")), "foreign_swarm"),
        (raw(envelope(src=True)), "bad_envelope"),
        (raw(envelope(src=-1)), "bad_envelope"),
        (raw(envelope(src=1.5)), "bad_envelope"),
        (raw(envelope(inc=-1)), "bad_envelope"),
        (raw(envelope(seq=False)), "bad_envelope"),
        (raw(envelope(sent_at=math.nan)), "bad_envelope"),
        (raw(envelope(sent_at="now")), "bad_envelope"),
        (raw(envelope(body=[])), "bad_body"),
        (raw(envelope(body={**BODIES["state"], "status": 3})), "bad_body"),
        (raw(envelope(body={**BODIES["state"], "bids": [[1, 1, 1.0]]})), "bad_body"),
        (raw(envelope(body={**BODIES["state"], "bids": b"\x00" * 25})), "bad_body"),
        (raw(envelope(body={**BODIES["state"], "bids": bid_rows([(1, 1, math.inf)])})),
         "bad_body"),
        (raw(envelope(body={**BODIES["state"], "bids": bid_rows([(1, 1, -math.inf)])})),
         "bad_body"),
        (raw(envelope(body={**BODIES["state"], "bids": bid_rows([(1, 1, math.nan)])})),
         "bad_body"),
        (raw(envelope(body={**BODIES["state"], "delivered": [1.0]})), "bad_body"),
        (raw(envelope(body={**BODIES["state"], "more": 1})), "bad_body"),
        (raw(envelope(body={k: v for k, v in BODIES["state"].items() if k != "dead"})),
         "bad_body"),
        (raw(envelope(body={**BODIES["state"], "stamps": [[1, 1.0]]})), "bad_body"),
        (raw(envelope(body={**BODIES["state"], "stamps": b"\x00" * 9})), "bad_body"),
        (raw(envelope(body={**BODIES["state"], "stamps": np.array([np.nan]).tobytes()})),
         "bad_body"),
        (raw(envelope(body={**BODIES["state"], "stamps": np.array([np.inf]).tobytes()})),
         "bad_body"),
        (raw({**envelope(), 1: 2}), "malformed"),                 # non-string map key
        (raw(envelope(type="summary",                             # no such executed event
                      body={**BODIES["summary"], "events": [[1, "teleported", 4.0]]})),
         "bad_body"),
    ],
)
def test_crafted_bytes_are_dropped_with_their_reason(data, reason):
    assert _reason(data) == reason


def test_body_field_by_field():
    for field, bad in [("pickup", [1]), ("parent", 1.5), ("cargo", None), ("id", True),
                       ("value", "1"), ("delivery", [1, "2"])]:
        task = {**BODIES["tasks"]["tasks"][0], field: bad}
        assert _reason(raw(envelope(type="tasks", body={"tasks": [task]}))) == "bad_body", field
    reply = {**BODIES["plan_reply"], "ok": 1}
    assert _reason(raw(envelope(type="plan_reply", body=reply))) == "bad_body"
    reply = {**BODIES["plan_reply"], "moves": [[0, 0, 0, 1, 1]]}
    assert _reason(raw(envelope(type="plan_reply", body=reply))) == "bad_body"


def test_oversized():
    big = encode(msg())
    assert _reason(big, Decoder("sw", max_bytes=len(big) - 1, protocol=PROTOCOL)) == "oversized"
    assert Decoder("sw", max_bytes=len(big), protocol=PROTOCOL).decode(big) is not None


def test_signatures():
    keyed = lambda: Decoder("sw", key=KEY, protocol=PROTOCOL)  # noqa: E731
    assert _reason(encode(msg()), keyed()) == "unsigned"
    assert _reason(encode(msg(), key=b"other key"), keyed()) == "bad_signature"
    tampered = msgpack.unpackb(encode(msg(), key=KEY))
    tampered["body"]["status"] = "evil"
    assert _reason(raw(tampered), keyed()) == "bad_signature"
    not_bytes = msgpack.unpackb(encode(msg(), key=KEY))
    not_bytes["mac"] = "x" * 32
    assert _reason(raw(not_bytes), keyed()) == "bad_signature"
    # without a key a signed message is accepted (the mac is not checked)
    assert Decoder("sw", protocol=PROTOCOL).decode(encode(msg(), key=KEY)) is not None


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
xy = st.tuples(finite, finite).map(list)
ids = st.integers(0, 2**31)


@settings(max_examples=150, deadline=None)
@given(
    bids=st.lists(st.tuples(ids, ids, finite), max_size=20).map(bid_rows),
    stamps=st.lists(st.one_of(finite, st.just(-math.inf)), max_size=20).map(
        lambda xs: np.array(xs, dtype="<f8").tobytes()),
    delivered=st.lists(ids, max_size=10),
    status=st.text(max_size=20),
    src=st.one_of(ids, st.text(min_size=1, max_size=64)),
    inc=ids, seq=ids, sent_at=finite,
    key=st.one_of(st.none(), st.binary(min_size=1, max_size=32)),
    split=st.lists(ids, max_size=5),
    handed=st.lists(ids, max_size=5),
    relayed=st.lists(st.tuples(ids, ids), max_size=5),
    carrying=st.lists(ids, max_size=5),
)
def test_round_trip_property(bids, stamps, delivered, status, src, inc, seq, sent_at, key,
                             split, handed, relayed, carrying):
    body = {"bids": bids, "stamps": stamps, "committed": [], "delivered": delivered,
            "dead": [], "status": status, "split": split, "handed": handed,
            "relayed": relayed, "carrying": carrying}
    m = Message("state", "sw", src, inc, seq, sent_at, body)
    out = Decoder("sw", key=key, cache_size=0, protocol=PROTOCOL).decode(encode(m, key=key))
    assert out is not None
    assert (out.src, out.inc, out.seq, out.sent_at) == (src, inc, seq, float(sent_at))
    assert out.body == typed_body(PROTOCOL, "state", body) and plain(out.body) == body


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400))
def test_random_bytes_never_raise(data):
    dec = Decoder("sw", key=KEY, protocol=PROTOCOL)
    assert dec.decode(data) is None
    assert sum(dec.dropped.values()) == 1


json_like = st.recursive(
    st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats() | st.text(max_size=8)
    | st.binary(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                 max_size=4),
    max_leaves=20,
)


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(sorted(BODIES)), json_like, st.dictionaries(
    st.sampled_from(["v", "type", "swarm", "src", "inc", "seq", "sent_at", "mac"]), json_like))
def test_structured_garbage_never_raises(type_, body, overrides):
    env = {**msg(type_).fields(), "body": body, **overrides}
    Decoder("sw", protocol=PROTOCOL).decode(raw(env))
    Decoder("sw", key=KEY, protocol=PROTOCOL).decode(raw(env))


def test_swarm_key_from_flag_or_environment():
    assert swarm_key("flag", env={"GCBHA_SWARM_KEY": "env"}) == b"flag"
    assert swarm_key(None, env={"GCBHA_SWARM_KEY": "env"}) == b"env"
    assert swarm_key(None, env={}) is None and swarm_key("", env={"GCBHA_SWARM_KEY": ""}) is None
