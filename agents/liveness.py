"""Who a robot believes alive, sans-IO: its peers and their incarnations, their states counted
and missed, second-hand evidence of life, silence and the transport's token verdicts.
Declaring a death is the member's (it re-auctions what the dead held); this object only says
who is silent and what a token verdict is."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from .core import ConsensusState
from .options import Relay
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


class Verdict(StrEnum):
    """What a robot can tell of a member whose liveliness token went (`token_verdict`)."""

    MOOT = "moot"  # another incarnation by now, or already declared dead
    ALIVE = "alive"  # heard since, directly or second-hand
    DEAD = "dead"  # at least half of the other live members heard since, and not it
    UNKNOWN = "unknown"  # too few heard: this robot may be the one cut off


class Hearing(StrEnum):
    """What a state from a member's incarnation means to its receiver (`Liveness.hear`)."""

    OLD = "old"  # an older incarnation than one already heard: ignored
    SAME = "same"  # the incarnation already known
    NEW = "new"  # first heard of
    RESTARTED = "restarted"  # a newer incarnation: what the old one held is released


@dataclass
class Liveness:
    """The evidence of life of robot `me` about the fleet `members` (ids, in fleet order)."""

    me: int
    members: list[int]
    config: SwarmConfig
    started: float = 0.0
    peers: dict[int, Peer] = field(default_factory=dict)
    dead: dict[int, int] = field(default_factory=dict)  # member -> incarnation declared dead
    declared: dict[int, float] = field(default_factory=dict)  # member -> when (`declare`)
    seen: np.ndarray = field(init=False)  # per fleet position: heard of, second-hand
    # per fleet position: when news of the member last arrived that was fresher than any
    # before (with hops, silence counts from then: `silent`)
    refreshed: np.ndarray = field(init=False)
    # peers number their states (the envelope's `seq`): the newest seen per (peer,
    # incarnation), and how many states arrived and how many never did
    state_seq: dict[tuple[int, int], int] = field(default_factory=dict)
    states_heard: int = 0
    states_missed: int = 0

    def __post_init__(self) -> None:
        self.seen = np.full(len(self.members), -math.inf)
        self.refreshed = np.full(len(self.members), self.started)
        self.pos = {m: n for n, m in enumerate(self.members)}

    def hear(self, src: int, inc: int, now: float) -> tuple[Hearing, Peer | None]:
        """A state of `src`'s incarnation `inc` arrived at `now`: its peer record, heard now
        (None for an older incarnation). A member declared dead and heard again is alive: it
        restarted, or it was only unreachable (then what it held was re-auctioned, and
        duplicates may follow: agents/doubles.py)."""
        peer = self.peers.get(src)
        if peer is not None and inc < peer.inc:
            return Hearing.OLD, None
        self.dead.pop(src, None)
        hearing = Hearing.SAME
        if peer is None or inc > peer.inc:
            hearing = Hearing.NEW if peer is None else Hearing.RESTARTED
            peer = self.peers[src] = Peer(inc, now)
        peer.heard = now
        return hearing, peer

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
        return relay == Relay.ON or (relay == Relay.AUTO and (
            self.config.hops or self.loss() > LOSS_TO_RELAY))

    def gossip(self, stamps: np.ndarray, now: float) -> None:
        """Second-hand evidence of life: a peer's stamp for `m` is when it, or someone it
        heard from, last heard `m`. Declaring a member dead needs silence on every path,
        not on one lossy link (direct-only detection on a lossy link declares live robots
        dead). Dead members come back by being heard directly (with hops also second-hand,
        `declare`): `silent` reads this for
        live members alone."""
        fresh = np.minimum(stamps, now)
        if self.config.hops:
            self.refreshed[fresh > self.seen] = now
            for m in [m for m in self.dead if fresh[self.pos[m]] > self.declared[m]]:
                del self.dead[m]  # (heard of since it was declared dead: only out of reach)
        np.maximum(self.seen, fresh, out=self.seen)

    def declare(self, member: int, inc: int, now: float) -> None:
        """`member`'s incarnation `inc` is dead as of `now`. With hops it comes back when
        news of it heard after `now` arrives over any path (`gossip`), else only when it is
        heard directly (`hear`)."""
        self.dead[member] = inc
        self.declared[member] = now

    def heard_of(self, member: int) -> float:
        """When some peer last said it had heard `member` (-inf: never)."""
        return float(self.seen[self.pos[member]])

    def alive(self) -> list[int]:
        """The other members not declared dead."""
        return [m for m in self.members if m != self.me and m not in self.dead]

    def silent(self, now: float) -> list[tuple[int, int]]:
        """(member, incarnation) of the live members silent for dead-after on every path.
        With hops, news of a far member is as old as its path is long however alive it is:
        silence counts from when fresher news of it last arrived (`refreshed`), which a
        live member's heartbeats, relayed hop by hop, renew every beat."""
        limit = self.config.dead_after
        since = self.refreshed if self.config.hops else self.seen
        if self.config.hops and self.cut_off(now):
            return []
        out = []
        # only members nobody has said they heard lately can be silent: numpy finds those
        # few, then the direct link decides (this runs at every step of every robot)
        for n in np.flatnonzero(now - since > limit).tolist():
            m = self.members[n]
            if m == self.me or m in self.dead:
                continue
            peer = self.peers.get(m)
            heard = max(peer.heard if peer is not None else self.started, float(since[n]))
            if now - heard > limit:
                out.append((m, peer.inc if peer is not None else 0))
        return out

    def fresh(self, now: float) -> np.ndarray:
        """Per fleet position: whether fresher news of the member arrived within dead-after."""
        return now - self.refreshed <= self.config.dead_after

    def in_reach(self, now: float) -> list[int]:
        """The members not declared dead whose news is fresh: with hops, the robots this one
        can reach over some path now, its component."""
        fresh = self.fresh(now)
        return [m for m in self.alive() if fresh[self.pos[m]]]

    def cut_off(self, now: float) -> bool:
        """With hops: fresh news (within dead-after) of no more than half of the fleet, itself
        included, has arrived. Then this robot is on the smaller side of a split: it
        declares nobody dead and leaves what the others won or committed to them (taking it
        would deliver it twice when they are only out of reach), and it commits nothing
        until its side is more than half the fleet (`Settling`), so that two sides never
        both commit; the larger side declares the smaller dead and carries on."""
        fresh = self.fresh(now)
        fresh[self.pos[self.me]] = True
        return 2 * int(np.count_nonzero(fresh)) <= len(self.members)

    def token_verdict(self, rid: int, inc: int, lost_at: float) -> Verdict:
        """What this robot can tell of robot `rid` (incarnation `inc`), whose liveliness token
        went at `lost_at` (`Verdict`); on `UNKNOWN`, only dead-after of silence counts
        (consistency first)."""
        peer = self.peers.get(rid)
        if peer is None or peer.inc != inc or rid in self.dead:
            return Verdict.MOOT
        if peer.heard > lost_at or self.heard_of(rid) > lost_at:
            return Verdict.ALIVE
        others = [m for m in self.alive() if m != rid]
        if self.config.hops:  # (few are heard directly: news over any path counts)
            heard = sum(1 for m in others if self.heard_of(m) > lost_at or (
                m in self.peers and self.peers[m].heard > lost_at))
        else:
            heard = sum(1 for m in others if m in self.peers and self.peers[m].heard > lost_at)
        if not others or 2 * heard < len(others):
            return Verdict.UNKNOWN
        return Verdict.DEAD
