"""Who a robot believes alive, sans-IO: its peers' states counted and missed, second-hand
evidence of life, silence and the transport's token verdicts. `SwarmMember` (member.py)
holds the state these methods read; declaring a death is the member's (it re-auctions)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gcbha.scenarios.model import Agent

from .core import AuctionCore, ConsensusState
from .swarm_config import LOSS_TO_RELAY, SwarmConfig


@dataclass
class Peer:
    inc: int
    heard: float
    state: ConsensusState | None = None  # its last state as merged, to skip repeats
    final: dict = field(default_factory=dict)
    carrying: frozenset[int] = frozenset()  # the pieces it last said it carries
    processed: float = -math.inf

    @property
    def winners(self) -> dict[int, int]:
        """What it last said of the winners (made when settling asks, not per message)."""
        return {} if self.state is None else self.state.named


class Liveness:
    """The member's evidence of life (mixed into `SwarmMember`, whose fields these are)."""

    config: SwarmConfig
    roster: list[Agent]
    core: AuctionCore
    peers: dict[int, Peer]
    dead: dict[int, int]  # member -> incarnation declared dead
    seen: np.ndarray  # per fleet position: heard of, second-hand
    started: float
    state_seq: dict[tuple[int, int], int]
    states_heard: int
    states_missed: int

    def count_state(self, src: int, inc: int, seq: int) -> None:
        """A state numbered `seq` came from `src`: count the ones skipped as missing (one
        that arrives late, out of order, is taken off again; a duplicate counts nothing)."""
        last = self.state_seq.get((src, inc))
        if last is None or seq > last:
            if last is not None:
                self.states_missed += seq - last - 1
            self.state_seq[(src, inc)] = seq
            self.states_heard += 1
        elif seq < last and self.states_missed:
            self.states_missed -= 1
            self.states_heard += 1

    def loss(self) -> float:
        """The share of peers' states that went missing so far."""
        total = self.states_heard + self.states_missed
        return self.states_missed / total if total else 0.0

    def relaying(self) -> bool:
        """Whether a view changed by adoption alone is sent at once (see `SwarmConfig.relay`)."""
        relay = self.config.relay
        return relay == "on" or (relay == "auto" and self.loss() > LOSS_TO_RELAY)

    def _gossip(self, stamps: np.ndarray, now: float) -> None:
        """Second-hand evidence of life: a peer's stamp for `m` is when it, or someone it
        heard from, last heard `m`. Declaring a member dead needs silence on every path,
        not on one lossy link (30 % loss made direct-only detection declare live robots
        dead every few time units). Dead members come back only by being heard directly:
        `_detect_dead` reads this for live members alone."""
        np.maximum(self.seen, np.minimum(stamps, now), out=self.seen)

    def heard_of(self, member: int) -> float:
        """When some peer last said it had heard `member` (-inf: never)."""
        return float(self.seen[self.core.pos[member]])

    def _detect_dead(self, now: float) -> None:
        limit = self.config.dead_after
        # only members nobody has said they heard lately can be dead: numpy finds those
        # few, then the direct link decides (this runs at every step of every robot)
        for n in np.flatnonzero(now - self.seen > limit).tolist():
            m = self.roster[n].id
            if m == self.id or m in self.dead:
                continue
            peer = self.peers.get(m)
            heard = max(peer.heard if peer is not None else self.started,
                        self.heard_of(m))
            if now - heard > limit:
                self.declare_dead(m, peer.inc if peer is not None else 0, now)

    def token_verdict(self, rid: int, inc: int, lost_at: float) -> str:
        """What this robot can tell of robot `rid` (incarnation `inc`), whose liveliness token
        went at `lost_at`: "moot" (another incarnation by now, or already declared dead),
        "alive" (heard since, directly or second-hand), "dead" (at least half of the other
        live members heard since, and not it), or "unknown" (too few heard: this robot may be
        the one cut off, and only dead-after of silence counts: consistency first)."""
        peer = self.peers.get(rid)
        if peer is None or peer.inc != inc or rid in self.dead:
            return "moot"
        if peer.heard > lost_at or self.heard_of(rid) > lost_at:
            return "alive"
        others = [m for m in self.alive(lost_at) if m != rid]
        heard = sum(1 for m in others if m in self.peers and self.peers[m].heard > lost_at)
        if not others or 2 * heard < len(others):
            return "unknown"
        return "dead"
