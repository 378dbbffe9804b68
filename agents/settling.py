"""When a robot may commit, sans-IO: its view settled with every live member's, or the head of
its bundle settled on its own (`SwarmConfig.settle`).

Every member believed alive must agree. With a radio that reaches everyone, a member agrees
when its most recent state says the same (the same winners; this robot the winner of the
head). With a radio that reaches only some robots (`SwarmConfig.hops`), a member this robot
has not heard directly since the view (or the head's item) last changed agrees by Table I's
stamps: it agrees once this robot holds news of it, relayed over any path, that left it
after news of the change could have reached it (`_news_after`). The rule's reason: the
change went out at `since`; if news of a member takes `now - s` to arrive (its stamp `s`),
news from this robot takes as long to reach it, at `since + (now - s)`; a member that
answered the change (it bid more, or holds another winner) did so in a state sent after
that, which Table I carries to this robot as a higher bid or a fresher stamp, changing the
view (and starting the quiet period again) before any state with a later stamp arrives. So
while the fleet's graph stays connected and its links are about as fast both ways, no two
robots commit one piece: each commits only after the other's answer to its bid could have
come back, and of two bids on one piece Table I keeps the same one everywhere. A piece
committed on both sides of a split that lasted (no news either way) is one of the doubles
(agents/doubles.py), settled when the sides meet."""
from __future__ import annotations

from dataclasses import dataclass, field

from .core import AuctionCore
from .liveness import Liveness, Peer


@dataclass
class Settling:
    core: AuctionCore
    liveness: Liveness
    quiet: float  # how long a view or a bundle's head must stand still
    # the bundle as last seen by `head`: ((item, bid), since when) per position
    _since: list[tuple[tuple, float]] = field(default_factory=list)

    @property
    def hops(self) -> bool:
        return self.liveness.config.hops

    def _waits(self, now: float) -> bool:
        """With hops: this robot is on the smaller side of a split (`Liveness.cut_off`),
        where what it would commit the larger side may commit too: it bids on, and commits
        once its side is more than half the fleet."""
        return self.hops and self.liveness.cut_off(now)

    def _members(self, now: float) -> list[int]:
        """Whose word counts: every member believed alive; with hops, those of them in
        reach over some path (a component settles on its own: `Liveness.in_reach`)."""
        return self.liveness.in_reach(now) if self.hops else self.liveness.alive()

    def _direct(self, peer: Peer | None, since: float) -> bool:
        """Whether `peer`'s own most recent state is the word it agrees by: always with a
        radio that reaches everyone, else when it was heard directly since `since`."""
        if not self.hops:
            return True
        return peer is not None and peer.heard >= since

    def _news_after(self, member: int, since: float, now: float) -> bool:
        """With hops: news of `member` (its stamp) left it after news of a change this robot
        made at `since` could have reached it (the module's rule)."""
        s = float(self.core.s[self.core.pos[member]])
        return 2 * s >= since + now and s > since

    def view(self, now: float, last_change: float) -> bool:
        """Own view unchanged for the quiet period (since `last_change`), and every member
        believed alive has most recently said the same winners (with hops: or, not heard
        directly since, has sent news after the change could have reached it)."""
        if now - last_change < self.quiet or self._waits(now):
            return False
        mine, items = self.core.z, self.core.items
        peers = self.liveness.peers
        for m in self._members(now):
            peer = peers.get(m)
            if not self._direct(peer, last_change):
                if not self._news_after(m, last_change, now):
                    return False
                continue
            if peer is None:
                return False
            if peer.winners != mine and {j: w for j, w in peer.winners.items()
                                         if j in items} != mine:
                return False  # (a peer that has not dropped an expired item yet agrees)
        return True

    def head(self, now: float) -> int:
        """The longest head of the bundle whose items and bids have been unchanged for the
        quiet period, and which every member believed alive has most recently named this
        robot the winner of. A head, not the whole bundle: while orders keep arriving the
        tail keeps moving (on a lossy link it may never stand still for the quiet period),
        and an item's bid depends only on the items won before it."""
        core, since = self.core, self._since
        same = 0
        for n, j in enumerate(core.bundle):
            if n >= len(since) or since[n][0] != (j, core.bids.get(j)):
                break
            same = n + 1
        since[same:] = [((j, core.bids.get(j)), now) for j in core.bundle[same:]]
        head = 0
        while head < len(since) and now - since[head][1] >= self.quiet:
            head += 1
        if head and self._waits(now):
            return 0
        peers = self.liveness.peers
        for m in self._members(now):
            if not head:
                break
            peer = peers.get(m)
            head = next((n for n in range(head) if not self._agrees(
                m, peer, core.bundle[n], since[n][1], now)), head)
        return head

    def _agrees(self, m: int, peer: Peer | None, item: int, since: float, now: float) -> bool:
        """Member `m` agrees this robot wins `item`, which it has held at its bid since
        `since`: its most recent state names it (with hops: or, not heard directly since,
        its news left it after the bid could have reached it)."""
        if self._direct(peer, since):
            return peer is not None and peer.winners.get(item) == self.liveness.me
        return self._news_after(m, since, now)
