"""Pieces committed by two robots, sans-IO: one keeps each, by a rule both compute alike.

A robot declared dead that was only cut off (a partition longer than dead-after, or a lossy
link stalled past its token's lease) comes back to find that what it had committed was
re-auctioned and committed again by another, as the same item or inside another (a group
split member by member on the other side). Neither commitment is wrong, so the auction
takes neither back (`AuctionCore._adopt_final` makes the lower winner's final the item's
everywhere, and keeps the other as a rival); each piece goes to one robot:

- the robot that carries it (picked up, not delivered: its states say so), or if none does
- the lowest id among the claims of the latest hand-back generation: an item a piece was
  handed back under (`pieces.handed_id`) supersedes the one it was committed as, also
  when the other side of a partition had committed that one again;

and a piece another robot delivered goes to it. The others give it up (the member's step hands the
pieces to the drive, which drops them from its trip) unless they carry it too."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from gcbha.scenarios.model import Task

from .core import AuctionCore
from .liveness import Peer
from .pieces import generation


@dataclass
class Doubles:
    """The pieces robot `me` committed, carries and gave up, and the final claims on them."""

    me: int
    core: AuctionCore
    item: Callable[[int], Task | None]  # any item the robot heard of, by id (`Items.item`)
    peers: dict[int, Peer]  # (`Liveness.peers`: what each peer last said it carries)
    mine: set[int] = field(default_factory=set)  # committed pieces still to deliver
    carrying: set[int] = field(default_factory=set)  # picked up, not delivered
    yielded: set[int] = field(default_factory=set)  # given up to another holder
    _holders: dict[int, set[tuple[int, int]]] = field(default_factory=dict)  # piece ->
    # (item, winner) of final claims
    _indexed: set[tuple[int, int]] = field(default_factory=set)  # the claims indexed
    _indexed_at: int = -1  # and `core.final_changes` then

    def give_ups(self, delivered: dict[int, int]) -> list[int]:
        """The pieces of this robot's that another robot keeps by the rule (or delivered):
        given up now."""
        if not self.mine:
            return []
        self._index_claims()
        me, out = self.me, []
        for p in sorted(self.mine):
            if p in self.carrying:
                continue
            by = delivered.get(p)
            keeper = self._keeper(p)
            if by is not None and by != me or keeper is not None and keeper != me:
                self.mine.discard(p)
                self.yielded.add(p)
                out.append(p)
        return out

    def _keeper(self, piece: int) -> int | None:
        """Who keeps `piece` among the robots claiming it: the lowest id carrying it, else the
        lowest id of the latest hand-back generation. None when this robot's own claim is not
        known (then it knows of no rival either)."""
        held = self._holders.get(piece)
        if not held or self.me not in {w for _, w in held}:
            return None
        carriers = [w for _, w in held if piece in self._carried_by(w)]
        if carriers:
            return min(carriers)
        top = max(generation(j) for j, _ in held)
        return min(w for j, w in held if generation(j) == top)

    def _index_claims(self) -> None:
        core = self.core
        if core.final_changes == self._indexed_at:
            return
        self._indexed_at = core.final_changes
        claims = set(core.final.items())
        claims.update((j, w) for j, ws in core.rivals.items() for w in ws)
        for j, w in self._indexed - claims:
            for p in self._pieces_of(j):
                self._holders.get(p, set()).discard((j, w))
        for j, w in claims - self._indexed:
            for p in self._pieces_of(j):
                self._holders.setdefault(p, set()).add((j, w))
        self._indexed = claims

    def _pieces_of(self, j: int) -> tuple[int, ...]:
        item = self.item(j)
        return tuple(t.id for t in item.real_tasks()) if item is not None else ()

    def _carried_by(self, robot: int) -> frozenset[int] | set[int]:
        if robot == self.me:
            return self.carrying
        peer = self.peers.get(robot)
        return peer.carrying if peer is not None else frozenset()
