"""Sans-IO: what a withdrawn liveliness token means (`Liveness.token_verdict`), beyond the
cases of tests/test_member.py: how many of the others must have been heard, second-hand
news of the lost robot, and a robot already declared dead."""
from __future__ import annotations

import numpy as np

from gcbha.agents.liveness import Peer
from gcbha.agents.member import SwarmMember
from gcbha.swarm.options import SwarmOptions

from swarms import small_instance


def test_token_verdict_needs_half_the_others_counts_second_hand_news_is_moot_once_dead():
    inst, opts = small_instance(1, agents=6, tasks=4), SwarmOptions()
    member = SwarmMember(inst.agents[0], inst.agents, opts.distance(inst),
                         opts.swarm_config(inst))
    member.liveness.peers.update({m: Peer(0, 1.0) for m in range(1, 6)})
    lost = 2.0  # robot 3's token went then
    member.liveness.peers[1].heard = 2.5
    assert member.token_verdict(3, 0, lost) == "unknown"  # 1 of the 4 others: not enough
    member.liveness.peers[2].heard = 2.5
    assert member.token_verdict(3, 0, lost) == "dead"  # half of them, and not robot 3
    member.liveness.gossip(np.where(np.arange(6) == 3, 2.2, -np.inf), 2.5)  # a peer's stamp:
    assert member.token_verdict(3, 0, lost) == "alive"  # someone heard it after the token went
    member.liveness.seen[:] = -np.inf
    member.declare_dead(3, 0, 3.0)
    assert member.liveness.dead == {3: 0} and member.token_verdict(3, 0, lost) == "moot"
    assert 3 not in member.alive()


def hops_member(agents: int = 6, dead_after: float = 5.0) -> SwarmMember:
    """Robot 0 of a fleet whose radio reaches only some robots (`SwarmConfig.hops`)."""
    inst, opts = small_instance(1, agents=agents, tasks=4), SwarmOptions(dead_after=dead_after)
    return SwarmMember(inst.agents[0], inst.agents, opts.distance(inst),
                       opts.swarm_config(inst, hops=True))


def stamps(n: int, **at: float) -> np.ndarray:
    """A stamp row: member m heard at `at["m<id>"]`, the others never."""
    row = np.full(n, -np.inf)
    for key, t in at.items():
        row[int(key[1:])] = t
    return row


def test_with_hops_a_far_member_is_alive_while_fresher_news_of_it_keeps_arriving():
    member = hops_member()
    live = member.liveness
    # news of robot 5 is always 4 time units old (it is four hops away), but fresher each beat
    for now in range(5, 30):
        live.gossip(stamps(6, m1=now, m2=now, m3=now, m4=now, m5=now - 4.0), float(now))
        assert 5 not in [m for m, _ in live.silent(float(now))]
    # then no fresher news of it: silent dead-after later, not before
    live.gossip(stamps(6, m1=33, m2=33, m3=33, m4=33, m5=25.0), 33.0)
    assert 5 not in [m for m, _ in live.silent(34.0)]
    live.gossip(stamps(6, m1=35, m2=35, m3=35, m4=35, m5=25.0), 35.0)
    assert 5 in [m for m, _ in live.silent(35.0)]


def test_the_same_stale_news_counts_against_a_member_without_hops():
    inst, opts = small_instance(1, agents=6, tasks=4), SwarmOptions()
    member = SwarmMember(inst.agents[0], inst.agents, opts.distance(inst),
                         opts.swarm_config(inst))
    for now in range(5, 30):
        member.liveness.gossip(stamps(6, m1=now, m2=now, m3=now, m4=now, m5=now - 6.0),
                               float(now))
    assert 5 in [m for m, _ in member.liveness.silent(29.0)]


def test_a_robot_that_hears_of_no_more_than_half_is_cut_off_and_declares_nobody():
    member = hops_member(agents=6)
    live = member.liveness
    live.gossip(stamps(6, m1=1, m2=1, m3=1, m4=1, m5=1), 1.0)
    live.gossip(stamps(6, m1=20, m2=20, m3=20, m4=1, m5=1), 20.0)  # itself, 1, 2, 3: 4 of 6
    assert not live.cut_off(20.0) and {m for m, _ in live.silent(20.0)} == {4, 5}
    live.gossip(stamps(6, m1=40, m2=40, m3=1, m4=1, m5=1), 40.0)  # itself, 1, 2: half
    assert live.cut_off(40.0) and live.silent(40.0) == []
    member = hops_member(agents=6)
    live = member.liveness
    live.gossip(stamps(6, m1=1, m2=1, m3=1, m4=1, m5=1), 1.0)
    live.gossip(stamps(6, m1=20, m2=1, m3=1, m4=1, m5=1), 20.0)  # itself and 1 of 6
    assert live.cut_off(20.0) and live.silent(20.0) == []


def test_with_hops_relaying_is_on_under_auto():
    assert hops_member().liveness.relaying()
    inst, opts = small_instance(1, agents=6, tasks=4), SwarmOptions()
    member = SwarmMember(inst.agents[0], inst.agents, opts.distance(inst),
                         opts.swarm_config(inst))
    assert not member.liveness.relaying()


def test_a_member_not_heard_directly_agrees_once_its_news_could_answer_the_change():
    member = hops_member()
    settle = member.settling
    core = member.core
    # robot 5 was never heard directly; its news arrives 3 time units old
    core.hear_stamps(stamps(6, m5=10.0))
    assert not settle._news_after(5, 8.0, 13.0)   # 2 * 10 < 8 + 13: it may not know yet
    core.hear_stamps(stamps(6, m5=11.0))
    assert settle._news_after(5, 8.0, 14.0)       # 2 * 11 >= 8 + 14
    assert not settle._news_after(5, 11.0, 11.0)  # news from the very instant: not after it
    # a peer heard directly since the change agrees by what its own state says
    member.liveness.peers[1] = Peer(0, 9.0)
    assert settle._direct(member.liveness.peers[1], 8.0)
    assert not settle._direct(member.liveness.peers[1], 9.5)
