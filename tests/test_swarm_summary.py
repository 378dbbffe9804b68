"""The launcher's record of a robot process (swarm/summary.py): a robot SIGKILLed between
two summaries is placed where the paths it took up had it when it died."""
from __future__ import annotations

from gcbha.swarm.protocol import PROTOCOL
from gcbha.swarm.summary import Collector, Summary, Taken, executed_from_summary, stood, walked
from gcbha.transport.messages import Decoder, Sender, typed_body


def body(moves, leg, tick=0.5) -> Summary:
    """A summary as a receiver has it: after these moves, walking `leg`."""
    return typed_body(PROTOCOL, "summary", {
        "agent": 3, "final": False, "pos": [0, 0], "moves": moves, "leg": leg, "tick": tick,
        "events": [], "committed": [], "plan_failures": 0, "views": [], "counters": []})


RIGHT = [[t, t, 0, t + 1, t + 1, 0] for t in range(0, 10)]  # (t, 0) -> (t + 1, 0), a tick each


def test_a_robot_killed_on_its_summarized_path_stands_where_that_path_had_it():
    b = body(RIGHT[:2], RIGHT)  # summarized after two moves; killed at t = 2.5 (tick 5)
    assert stood(b, killed_at=2.5) == (5, 0)
    assert stood(b) == (2, 0)  # (alive: what it reported is what it did so far)


def test_a_path_taken_up_after_the_last_summary_replaces_the_leg_from_its_start():
    """Cut short on (3, 0) at t = 1.5 (tick 3) and re-planned down: it died on the new path."""
    down = [[4, 3, 0, 5, 3, 1], [5, 3, 1, 6, 3, 2], [6, 3, 2, 7, 3, 3]]
    b = body(RIGHT[:2], RIGHT)
    taken = [Taken(1.5, down, 0.5)]
    assert walked(b, 3.0, taken)[-3:] == [(2, 2, 0, 3, 3, 0), (4, 3, 0, 5, 3, 1),
                                          (5, 3, 1, 6, 3, 2)]
    assert stood(b, 3.0, taken) == (3, 2)
    # the path of the summary itself acknowledged again changes nothing
    assert stood(b, 3.0, [Taken(0.0, RIGHT, 0.5)]) == (6, 0)
    # a robot killed before its first summary with moves: only what it took up, at its tick
    early = body([], [], tick=1.0)
    assert stood(early, 3.0, taken) == (3, 2)
    ex = executed_from_summary(early, {}, 3.0, taken)
    assert ex.tick == 0.5 and ex.moves[-1][3] * ex.tick == 3.0


def test_the_collector_keeps_a_robots_own_acknowledgements_only():
    c, dec = Collector(), Decoder("s", protocol=PROTOCOL)
    ack = {"agent": 3, "t0": 1.5, "moves": RIGHT[:2], "tick": 0.5}
    c.on_ack("plan_ack", dec.decode(Sender("s", 3, protocol=PROTOCOL).encode("plan_ack", ack,
                                                                            1.5)))
    c.on_ack("plan_ack", dec.decode(Sender("s", 4, protocol=PROTOCOL).encode("plan_ack", ack,
                                                                            1.5)))
    assert list(c.taken) == [(3, 0)] and c.taken[(3, 0)][0].t0 == 1.5
