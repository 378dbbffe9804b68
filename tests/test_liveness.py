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
