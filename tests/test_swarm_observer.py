"""The launcher's observer decides from the bus alone when a run is over: its rule, on
states built as robots send them."""
from __future__ import annotations

import math

import numpy as np

from gcbha.agents.core import ConsensusState
from gcbha.agents.protocol import state_body
from gcbha.scenarios.model import Task
from gcbha.swarm.run import Observer
from gcbha.swarm.protocol import PROTOCOL
from gcbha.transport.messages import Decoder, Sender


SENDERS = {src: Sender("sw", src, 0, protocol=PROTOCOL) for src in (0, 1)}


def _state(src: int, winners: dict, final: dict, sent_at: float):
    """A state of robot `src` as it arrives (each robot numbers its states)."""
    body = state_body(ConsensusState.of(src, winners, np.zeros(2), final), [], [], "bidding")
    msg = Decoder("sw", protocol=PROTOCOL).decode(SENDERS[src].encode("state", body, sent_at))
    assert msg is not None
    return msg


def test_the_run_is_not_over_while_a_robot_has_not_heard_that_an_item_was_committed():
    """Both robots name robot 0 the winner of item 7, but only robot 0's state has it final:
    robot 1 would drop the item at its deadline and end with another view. Over once robot
    1 says it final too."""
    piece = Task(7, (1, 1), (2, 2), 0.0, 5.0, 1.0)
    obs = Observer({7: piece}, {0, 1})
    obs.on_message("state", _state(0, {7: (0, 3.0)}, {7: 0}, 8.0))
    obs.on_message("state", _state(1, {7: (0, 3.0)}, {}, 8.0))
    assert not obs.finished(9.0, {0, 1})
    obs.on_message("state", _state(1, {7: (0, 0.0)}, {7: 0}, 8.5))
    assert obs.finished(9.0, {0, 1})


def test_a_robot_is_silent_from_its_latest_state_on():
    obs = Observer({}, {0, 1})
    assert obs.silent_for(0, 3.0) == math.inf
    obs.on_message("state", _state(0, {}, {}, 2.0))
    obs.on_message("state", _state(0, {}, {}, 1.0))  # (an older one, delivered late)
    assert obs.silent_for(0, 3.0) == 1.0


def test_a_robot_every_other_believes_dead_at_the_end_is_reported_cut_off():
    from gcbha.swarm.report import cut_off

    assert cut_off([0, 1, 2], {0: [2], 1: [2], 2: [0, 1]}) == [2]
    assert cut_off([0, 1, 2], {0: [2], 1: [], 2: [0, 1]}) == []  # (robot 1 hears it)
    assert cut_off([0, 1], {0: [], 1: []}) == []


def test_the_winners_key_tells_views_apart_exactly_as_their_winners_do():
    """Two states share the observer's key when, and only when, `row_winners` of them are
    equal (rows in any order, rows of no winner, an item listed twice: its last row); and
    the robot wins something when it is among those winners."""
    from gcbha.agents.protocol import BID_ROW, row_winners
    from gcbha.swarm.run import winners_key

    rng = np.random.default_rng(5)

    def rows() -> bytes:
        n = int(rng.integers(0, 6))
        r = np.zeros(n, dtype=BID_ROW)
        r["task"] = rng.integers(0, 4, n)
        r["winner"] = rng.integers(-1, 3, n)
        r["bid"] = rng.random(n)
        return r.tobytes()

    states = [rows() for _ in range(400)]
    keys = [winners_key(1, b) for b in states]
    views = [row_winners(b) for b in states]
    for (k, wins), v in zip(keys, views):
        assert wins == (1 in v.values())
    for n in range(0, 400, 7):
        for m in range(400):
            assert (keys[n][0] == keys[m][0]) == (views[n] == views[m])
