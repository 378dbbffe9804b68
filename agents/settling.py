"""When a robot may commit, sans-IO: its view settled with every live member's, or the head of
its bundle settled on its own (`SwarmConfig.settle`)."""
from __future__ import annotations

from dataclasses import dataclass, field

from .core import AuctionCore
from .liveness import Liveness


@dataclass
class Settling:
    core: AuctionCore
    liveness: Liveness
    quiet: float  # how long a view or a bundle's head must stand still
    # the bundle as last seen by `head`: ((item, bid), since when) per position
    _since: list[tuple[tuple, float]] = field(default_factory=list)

    def view(self, now: float, last_change: float) -> bool:
        """Own view unchanged for the quiet period (since `last_change`), and every member
        believed alive has most recently said the same winners."""
        if now - last_change < self.quiet:
            return False
        mine, items = self.core.z, self.core.items
        peers = self.liveness.peers
        for m in self.liveness.alive():
            peer = peers.get(m)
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
        me, peers = self.liveness.me, self.liveness.peers
        for m in self.liveness.alive():
            if not head:
                break
            peer = peers.get(m)
            if peer is None:
                return 0
            named = peer.winners
            head = next((n for n in range(head) if named.get(core.bundle[n]) != me), head)
        return head
