"""Final items and dead members, the swarm's extensions of `AuctionCore`'s auction
(ARCHITECTURE.md, "The swarm protocol"): finals adopted from a peer's state (two finals of
one item become the lower winner's, a delivered one excepted, the other kept as a rival),
items committed or credited to their deliverer, and what a dead member had won released."""
from __future__ import annotations

import math


class Finals:
    """`AuctionCore`'s final items and dead members (mixed into it: the core's table,
    finals, rivals, stamps and bundle are what it reads and changes)."""

    def _adopt_final(self, final: dict[int, int]) -> bool:
        """Final tasks override any bid; one this agent held for someone else is released
        (with every task won after it) by `_release_lost`. Two finals of one item (committed
        on both sides of a partition) become the lower winner's everywhere, a delivered one
        excepted; the other is kept as a rival (agents/doubles.py settles the pieces)."""
        if final.items() <= self.final.items():
            return False  # (the common case: nothing new is final)
        changed = False
        for j, w in final.items() - self.final.items():
            mine = self.final.get(j)
            self.final_changes += 1
            if mine is not None:
                if j in self.credited or w > mine:
                    self.rivals.setdefault(j, set()).add(w)
                    continue
                self.rivals.setdefault(j, set()).add(mine)
            self.final[j] = w
            if self.table.winner_of(j) != w:
                self._set(j, w, 0.0)
                changed = True
        return changed

    def finalize(self, tasks: list[int]) -> None:
        """Mark tasks as final (committed by their winner or delivered)."""
        for j in tasks:
            w = self.table.winner_of(j)
            if w is not None:
                self.final[j] = w
                self.final_changes += 1

    def credit(self, j: int, agent: int) -> None:
        """`j` was delivered by `agent`: final with it, over any bid or commitment (a bundle
        that held it is released from there)."""
        self.final[j] = agent
        self.credited.add(j)
        self.final_changes += 1
        self._set(j, agent, 0.0)
        if j in self.bundle:
            self._release_from(self.bundle.index(j))

    def forget(self, member: int, keep: set[int] = frozenset()) -> bool:
        """A member is dead: release everything it had won, except the tasks in `keep`
        (delivered ones)."""
        changed = False
        tab = self.table
        for j in tab.ids[tab.winner == member].tolist():
            if j not in keep:
                self.final.pop(j, None)
                self._set(j, None, 0.0)
                changed = True
        for rivals in self.rivals.values():
            rivals.discard(member)
        self.final_changes += 1
        if member in self.pos:
            self.s[self.pos[member]] = -math.inf
        return changed
