"""What a robot auctions, sans-IO: announced orders as pieces and groups (ids derived from the
orders alone), groups nobody wins whole split member by member, pieces handed back by the
robot that would deliver them late, and items that expired unsettled. The methods that
change the auction return whether they did; the member restarts its quiet period then."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import groupby

from gcbha.planner.distance import Estimator
from gcbha.scenarios.model import Agent, Task

from .allocators.auction import SERVE_BONUS
from .core import AuctionCore
from .options import Algorithm, Trips
from .pieces import (HANDED_ID_BASE, group_id, handed_id, handed_item, handed_piece,
                     pieces)
from .score import Scorer, Stop
from .swarm_config import SwarmConfig
from .tasks import group

Reach = Callable[[Agent, Task], bool]  # can the agent's footprint reach every point of an item


def release(task: Task) -> float:
    """When an order (a piece: its order's) is released online."""
    return task.t_start


@dataclass
class Items:
    """The items of one robot's auction (`core`), as the fleet `roster` names them."""

    core: AuctionCore
    config: SwarmConfig
    roster: list[Agent]
    distance: Estimator
    groupings: dict | None = None  # Alg. 3 results, shared by the robots of one process
    reach: Reach | None = None  # items whose points this footprint cannot reach are not bid on
    tasks: dict[int, Task] = field(default_factory=dict)  # real tasks (pieces) known
    announced: set[int] = field(default_factory=set)  # ids of the announced orders
    split: set[int] = field(default_factory=set)  # unwon groups auctioned member by member
    split_groups: dict[int, Task] = field(default_factory=dict)  # the groups in `split`
    handed: set[int] = field(default_factory=set)  # items of pieces handed back
    dropped: dict[int, Task] = field(default_factory=dict)  # items that expired unsettled
    # items that expired while this robot held the winning bid: item -> its pieces' ids
    expired_held: dict[int, tuple[int, ...]] = field(default_factory=dict)

    def on_tasks(self, tasks: list[Task]) -> bool:
        """An announcement batch: decompose and group it as every robot does, with ids
        derived from the tasks alone, so robots that heard batches in another order agree."""
        fresh = [t for t in tasks if t.id not in self.announced]
        if not fresh:
            return False
        self.announced.update(t.id for t in fresh)
        real = pieces(fresh, self.roster, self.config.capacity)
        for t in real:
            self.tasks[t.id] = t
        if self.config.serve_all and self.config.trips == Trips.MULTI:
            self.core.bonus = SERVE_BONUS * max(t.value for t in self.tasks.values())
        if self.config.algorithm != Algorithm.GCBHA:
            items = real
        elif self.config.online:  # (one group per release: what every robot hears alike)
            items = [i for _, batch in groupby(sorted(real, key=release), key=release)
                     for i in self._group(list(batch))]
        else:
            items = self._group(real)
        self.core.add_items(items)
        return True

    def _group(self, real: list[Task]) -> list[Task]:
        """Alg. 3 on one batch: a pure function of the batch, so robots of one process that
        share `groupings` compute it once."""
        key = (tuple(real), self.config.request_group)
        if self.groupings is not None and key in self.groupings:
            return self.groupings[key]
        items = group(real, self.config.request_group, self.distance, None,
                      group_id=group_id).groups
        if self.config.trips == Trips.MULTI:
            items = [i for g in items for i in self._carriable(g)]
        if self.groupings is not None:
            self.groupings[key] = items
        return items

    def _carriable(self, item: Task) -> list[Task]:
        """A group is auctioned as one only if some robot of the fleet, leaving its start at
        time 0, could carry it on time as scored; else its members are auctioned one by one
        (nobody would ever win it whole). The roster alone decides, so every robot agrees."""
        if not item.members:
            return [item]
        for a in self.roster:
            if all(a.carries(m.cargo) for m in item.members) and (
                    self.reach is None or self.reach(a, item)) and Scorer(
                    a, self.distance, self.config.lam, self.config.bid_rule).visit(
                    item, Stop(a.pos, 0.0)) is not None:
                return [item]
        return list(item.members)

    def item(self, j: int) -> Task | None:
        """Any item this robot heard of, by id: auctioned, expired, split, or (named only by
        another robot's final) a piece or a piece handed back."""
        item = self.core.items.get(j) or self.dropped.get(j) or self.split_groups.get(j)
        if item is None:
            piece = self.tasks.get(handed_piece(j) if j >= HANDED_ID_BASE else j)
            if piece is not None:
                item = piece if j == piece.id else handed_item(piece, j)
        return item

    def known(self):
        """(id, item) of every item this robot heard of, those that expired unsettled too,
        and the final ones it knows only from another robot's final (a partition's other
        side committed a piece of a group this side committed whole)."""
        core = self.core
        for items in (core.items, self.dropped):
            yield from items.items()
        for j in core.final:
            if j not in core.items and j not in self.dropped:
                item = self.item(j)
                if item is not None:
                    yield j, item

    def unwon_groups(self) -> list[int]:
        items = self.core.items
        return [j for j in self.core.unheld() if items[j].members]

    def split_news(self, split: list[int]) -> list[int]:
        """The groups of a peer's `split` list this robot still auctions whole."""
        core = self.core
        return [j for j in split if j in core.items and j not in core.final]

    def split_groups_up(self, groups: list[int]) -> None:
        """Groups (Alg. 3) that the settled swarm left unwon are auctioned again member by
        member, before anyone commits, as the allocator's later auctions do: nobody would
        ever win them whole. Every robot splits them on the same settled view, and its
        states list what it split, so that a robot that settled on another view (cut off,
        or late) splits them too on hearing it."""
        for j in groups:
            self.split.add(j)
            self.split_groups[j] = self.core.items[j]
            members = list(self.core.items[j].members)
            self.core.drop_item(j)
            self.core.add_items(members)

    def handed_ids(self, late: list[Task], me: int) -> list[int]:
        """The items pieces of `me`'s committed route are auctioned again under when it hands
        them back (`handed_id` of the item it committed them as); it never bids on them."""
        core = self.core
        ids = []
        for piece in late:
            item = next((j for j, w in core.final.items() if w == me and j in core.items
                         and any(t.id == piece.id for t in core.items[j].real_tasks())),
                        piece.id)
            ids.append(handed_id(item, piece.id))
        core.declined.update(ids)
        return ids

    def auction_handed(self, ids, delivered: dict[int, int]) -> bool:
        """Pieces handed back (by this robot or, as a peer's state lists them, by another)
        enter the auction as new items; one whose piece was delivered already enters final
        with its deliverer, as it is at the robots that heard of it before the delivery
        (news of a hand-back can come late, over hops, and views must agree)."""
        news = [i for i in ids if i not in self.handed]
        for i in news:
            self.handed.add(i)
            piece = self.tasks.get(handed_piece(i))
            if piece is not None:
                self.core.add_items([handed_item(piece, i)])
                if piece.id in delivered:
                    self.core.credit(i, delivered[piece.id])
        return bool(news)

    def drop_expired(self, now: float, me: int) -> bool:
        """Tasks nobody can deliver in time any more leave the auction (reported missed),
        at every robot, the one holding the bid included: if the winner kept an item the
        others had dropped, their views would never agree again and nobody would commit."""
        core = self.core
        expired = [j for j, item in core.items.items()
                   if item.t_end < now and j not in core.final]
        for j in expired:
            if core.bids.get(j, (None,))[0] == me:
                self.expired_held[j] = tuple(t.id for t in core.items[j].real_tasks())
            self.dropped[j] = core.items[j]
            core.drop_item(j)
        return bool(expired)
