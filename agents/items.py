"""What a robot auctions, sans-IO: announced orders as pieces and groups (ids derived from the
orders alone), groups nobody wins whole split member by member, and pieces handed back by
the robot that would deliver them late (mixed into `SwarmMember`, whose fields these are)."""
from __future__ import annotations

from collections.abc import Callable
from itertools import groupby

from gcbha.planner.distance import Estimator
from gcbha.scenarios.model import Agent, Task

from .allocators.auction import SERVE_BONUS
from .core import AuctionCore
from .pieces import (HANDED_ID_BASE, group_id, handed_id, handed_item, handed_piece,
                     pieces)
from .score import Scorer, Stop
from .swarm_config import SwarmConfig
from .tasks import group

Reach = Callable[[Agent, Task], bool]  # can the agent's footprint reach every point of an item


def release(task: Task) -> float:
    """When an order (a piece: its order's) is released online."""
    return task.t_start


class Items:
    config: SwarmConfig
    roster: list[Agent]
    distance: Estimator
    groupings: dict | None
    reach: Reach | None
    core: AuctionCore
    delivered: dict[int, int]
    tasks: dict[int, Task]
    announced: set[int]
    split: set[int]
    split_groups: dict[int, Task]
    dropped: dict[int, Task]
    handed: set[int]
    mine: set[int]

    def on_tasks(self, tasks: list[Task], now: float) -> None:
        """An announcement batch: decompose and group it as every robot does, with ids
        derived from the tasks alone, so robots that heard batches in another order agree."""
        fresh = [t for t in tasks if t.id not in self.announced]
        if not fresh:
            return
        self.announced.update(t.id for t in fresh)
        real = pieces(fresh, self.roster, self.config.capacity)
        for t in real:
            self.tasks[t.id] = t
        if self.config.serve_all and self.config.trips == "multi":
            self.core.bonus = SERVE_BONUS * max(t.value for t in self.tasks.values())
        if self.config.algorithm != "gcbha":
            items = real
        elif self.config.online:  # (one group per release: what every robot hears alike)
            items = [i for _, batch in groupby(sorted(real, key=release), key=release)
                     for i in self._group(list(batch))]
        else:
            items = self._group(real)
        self.core.add_items(items)
        self._changed(now)

    def _group(self, real: list[Task]) -> list[Task]:
        """Alg. 3 on one batch: a pure function of the batch, so robots of one process that
        share `groupings` compute it once."""
        key = (tuple(real), self.config.request_group)
        if self.groupings is not None and key in self.groupings:
            return self.groupings[key]
        items = group(real, self.config.request_group, self.distance, None,
                      group_id=group_id).groups
        if self.config.trips == "multi":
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

    def _unwon_groups(self) -> list[int]:
        items = self.core.items
        return [j for j in self.core.unheld() if items[j].members]

    def _split(self, groups: list[int], now: float) -> None:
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
        self._changed(now)

    def hand_back(self, late: list[Task], now: float) -> None:
        """Pieces of its committed route this robot would deliver after their deadline (by
        its planner's real paths) go back to the auction while another robot can still make
        them, each as a new item (`handed_id`); it never bids on them itself. Its states
        list them, so that every robot auctions them too."""
        core, me = self.core, self.id
        ids = []
        for piece in late:
            self.mine.discard(piece.id)
            item = next((j for j, w in core.final.items() if w == me and j in core.items
                         and any(t.id == piece.id for t in core.items[j].real_tasks())),
                        piece.id)
            ids.append(handed_id(item, piece.id))
        core.declined.update(ids)
        self._auction_handed(ids, now)

    def _auction_handed(self, ids, now: float) -> None:
        news = [i for i in ids if i not in self.handed]
        for i in news:
            self.handed.add(i)
            piece = self.tasks.get(handed_piece(i))
            if piece is not None and piece.id not in self.delivered:
                self.core.add_items([handed_item(piece, i)])
        if news:
            self._changed(now)
