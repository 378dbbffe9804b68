"""Freshness (transport/freshness.py): each sequence number once, within a window, and
stamps within a skew of the receiver's clock."""
from __future__ import annotations

from gcbha.swarm.protocol import PROTOCOL
from gcbha.transport.freshness import Freshness
from gcbha.transport.messages import Decoder, Message, Sender


def msg(seq, src=1, inc=0, type_="delivery", sent_at=0.0):
    return Message(type_, "sw", src, inc, seq, sent_at, {})


def test_each_number_is_accepted_once_even_out_of_order():
    f = Freshness(window=8)
    assert [f.accept(msg(s)) for s in (1, 3, 2, 3, 1, 4)] == [True, True, True, False, False,
                                                                True]
    assert f.dropped["replayed"] == 2


def test_numbers_older_than_the_window_are_refused():
    f = Freshness(window=8)
    assert f.accept(msg(20))
    assert not f.accept(msg(12)) and f.accept(msg(13))


def test_senders_incarnations_and_types_are_numbered_apart():
    f = Freshness()
    assert f.accept(msg(1)) and f.accept(msg(1, src=2)) and f.accept(msg(1, inc=1))
    assert f.accept(msg(1, type_="state")) and not f.accept(msg(1))


def test_stamps_far_from_the_receivers_clock_are_refused():
    now = [100.0]
    f = Freshness(lambda: now[0], max_skew=10.0)
    assert f.accept(msg(1, sent_at=95.0))
    assert not f.accept(msg(2, sent_at=80.0)) and not f.accept(msg(3, sent_at=111.0))
    assert f.dropped["skewed"] == 2
    late = Freshness(lambda: None, max_skew=1.0)  # no clock yet: stamps are not compared
    assert late.accept(msg(1, sent_at=1e6))


def test_a_message_of_another_run_is_foreign():
    ours = Sender("sw", 1, 0, "k", "run-a", protocol=PROTOCOL)
    theirs = Sender("sw", 1, 0, "k", "run-b", protocol=PROTOCOL)
    d = Decoder("sw", key="k", run="run-a", protocol=PROTOCOL)
    assert d.decode(ours.encode("delivery", {"task": 1, "agent": 1, "t": 1.0,
                                             "pickup_t": 0.0}, 1.0)) is not None
    assert d.decode(theirs.encode("delivery", {"task": 1, "agent": 1, "t": 1.0,
                                               "pickup_t": 0.0}, 1.0)) is None
    assert d.dropped["foreign_run"] == 1
    anyone = Decoder("sw", key="k", protocol=PROTOCOL)  # not yet told its run
    assert anyone.decode(theirs.encode("stop", {"reason": "x"}, 0.0)).run == "run-b"
    anyone.adopt_run("run-a")
    assert anyone.decode(theirs.encode("stop", {"reason": "x"}, 0.0)) is None
