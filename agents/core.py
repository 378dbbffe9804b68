"""The sans-IO auction agent: bundle construction (Alg. 4) and consensus (Table I).

`AuctionCore` is a plain object: time and messages are arguments, `outbox()` returns what to
send. The synchronous round runner, the asyncio actor and the Zenoh process all drive it.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import IntFlag
from functools import cached_property

import numpy as np

from gcbha.scenarios.model import Agent, Task

from .consensus import Action, action, actors, beats
from .score import Scorer, Stop


TRIPS = ("multi", "one")
NO_BID = (None, 0.0)  # a task absent from a view: no winner
MIN_BID = 1e-6  # a bid below this is not made: near-zero gains are noise, not preferences


class Change(IntFlag):
    """What a message did to the receiver's view (truthy when anything changed)."""

    NONE = 0
    OWN = 1  # a change its neighbours cannot know of (a release of its own bids): it must speak
    # it took the sender's view of some tasks, or reset a task on the sender's word: news only
    # where the sender is not heard (a reset announced at once by every receiver that made it
    # was a fifth of a 100-robot auction's states, on a bus where all of them heard the sender)
    ADOPTED = 2


@dataclass(frozen=True)
class ConsensusState:
    """What an agent tells its neighbours: winners `z`, winning bids `y`, timestamps `s`,
    and the tasks that are final (committed by their winner, or delivered).

    `stamps` is one float per fleet member in fleet order (-inf: never heard of): merging
    is one `numpy.maximum`, where a map cost a lookup per member on every message."""

    sender: int
    winners: dict[int, tuple[int, float]]  # task -> (winner, bid); absent = no winner
    stamps: np.ndarray
    final: dict[int, int] = field(default_factory=dict)  # task -> agent
    _reads: list[int] = field(default_factory=lambda: [0], compare=False, repr=False)

    @cached_property
    def by_winner(self) -> dict[int, frozenset[tuple[int, float]]]:
        """`winners` as winner -> {(task, bid)}, built once for every receiver."""
        won: dict[int, set[tuple[int, float]]] = {}
        for j, (w, y) in self.winners.items():
            won.setdefault(w, set()).add((j, y))
        return {w: frozenset(v) for w, v in won.items()}

    def shared_by_winner(self) -> dict[int, frozenset[tuple[int, float]]] | None:
        """`by_winner` from the second receiver of this state on, else None: it costs a few
        passes over the rows, which pays only when receivers share it (one transport hands a
        broadcast to every robot it reaches as one object; a robot process alone on its
        session is the only reader of what it decodes)."""
        if "by_winner" not in self.__dict__:
            self._reads[0] += 1
            if self._reads[0] < 2:
                return None
        return self.by_winner

    @cached_property
    def stamp_list(self) -> list[float]:
        """`stamps` as a list (a row's gaps read a few of them), made once for every receiver."""
        return self.stamps.tolist()


@dataclass
class AuctionCore:
    """One agent of the auction.

    `trips="one"` is the paper's bundle: one trip, its summed request within the capacity
    (Eq. 2), unpacked and sorted afterwards (Alg. 5). `trips="multi"` lets the path run over
    several trips, one per item served in order (its members carried together), each within
    the capacity; the route is then the path's points as scored (`route_points`).

    Bids are warped (Johnson, Choi, Ponda, How, CDC 2012): a new bid never exceeds this
    agent's bids on the tasks won before it, so the scores behave as diminishing marginal
    gains and consensus converges also where the true gains are not (e.g. `group_bid=route`).
    `reach(agent, item)`, when given, says whether the agent's footprint can reach every
    point of an item; an item it cannot reach is never bid on."""

    agent: Agent
    scorer: Scorer
    start: Stop
    capacity: bool = True  # False: the capacity constraint (Eq. 2) is ignored
    fleet: Sequence[int] = ()  # every member's id, in the order of the stamp rows
    trips: str = "one"
    reach: Callable[[Agent, Task], bool] | None = None
    fixed: set[int] = field(default_factory=set)  # on the path from an earlier auction
    declined: set[int] = field(default_factory=set)  # never bid on (this agent handed them back)
    max_items: int | None = None  # multi-trip: at most this many trips on the path
    bonus: float = 0.0  # added to every gain: > 0 serves an order even at some loss of score
    items: dict[int, Task] = field(default_factory=dict)
    bundle: list[int] = field(default_factory=list)  # in the order the tasks were won
    path: list[int] = field(default_factory=list)  # in the order they will be served
    bids: dict[int, tuple[int, float]] = field(default_factory=dict)  # task -> (z, y)
    s: np.ndarray = field(init=False)  # newest time heard of each fleet member
    _ids: np.ndarray = field(init=False, repr=False)  # stamp position -> member id
    pos: dict[int, int] = field(init=False, repr=False)  # member id -> stamp position
    final: dict[int, int] = field(default_factory=dict)  # committed or delivered: never moves
    # ... except for an item two members committed (each had declared the other dead): the
    # lower id's final, unless delivered (`credit`). The other claims stay known as rivals.
    credited: set[int] = field(default_factory=set)
    rivals: dict[int, set[int]] = field(default_factory=dict)  # item -> losing final winners
    final_changes: int = 0  # counts the changes of `final` and `rivals`
    # per-item facts that never change: may this agent carry it, the best it could ever bid
    _static: dict[int, tuple[bool, float]] = field(default_factory=dict, repr=False)
    # the items this agent could ever serve, by id: (id, task, upper bound); None = rebuild
    _candidates: list[tuple[int, Task, float]] | None = field(default=None, repr=False)
    _candidates_at: Stop | None = field(default=None, repr=False)
    # lazy greedy: the gains found since the path last lost a task (a path only grows in
    # between, and a growing path seldom offers a task more): they bound the gains to come
    _lazy: dict[int, float] = field(default_factory=dict, repr=False)
    _z: dict[int, int] | None = field(default=None, repr=False)
    # `bids` as winner -> {(task, bid)}, kept with it: the rows a message may act on are
    # found by winner (`receive`), never by a pass over every task
    _won: dict[int, set[tuple[int, float]]] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.fleet = tuple(self.fleet) or (self.agent.id,)
        self.pos = {m: n for n, m in enumerate(self.fleet)}
        if self.agent.id not in self.pos:
            raise ValueError(f"fleet: agent {self.agent.id} is not in it")
        self.s = np.full(len(self.fleet), -math.inf)
        self._ids = np.array(self.fleet)
        if self.trips not in TRIPS:
            raise ValueError(f"trips: unknown {self.trips!r}; choose one of {', '.join(TRIPS)}")

    def seed(self, tasks: list[Task]) -> None:
        """Put tasks won in an earlier auction on the path, in this order: they stay there,
        outside the bundle and the consensus, and new tasks may be inserted among them."""
        for t in tasks:
            self.items[t.id] = t
            self.path.append(t.id)
            self.fixed.add(t.id)
        self._candidates = None

    @property
    def id(self) -> int:
        return self.agent.id

    def stamp(self, member: int, t: float) -> None:
        """Heard `member` at `t`."""
        self.s[self.pos[member]] = t

    @property
    def z(self) -> dict[int, int]:
        """Winners: task -> agent (absent: no winner). A cached view of `bids`."""
        if self._z is None:
            self._z = {j: w for j, (w, _) in self.bids.items()}
        return self._z

    @property
    def y(self) -> dict[int, float]:
        return {j: b for j, (_, b) in self.bids.items()}

    # --- what the agent may bid on ----------------------------------------------------------
    def add_items(self, tasks: list[Task]) -> None:
        for t in tasks:
            self.items.setdefault(t.id, t)
        self._candidates = None
        self._lazy.clear()

    def drop_item(self, j: int) -> None:
        """`j` leaves the auction (it expired): its bid goes, and if this agent held it, so
        does every task won after it (their bids assumed it would be served)."""
        del self.items[j]
        self._candidates = None
        if j in self.bundle:
            self._release_from(self.bundle.index(j))
        self._set(j, None, 0.0)

    def load(self) -> float:
        return sum(self.items[j].request for j in self.bundle)

    def eligible(self, task: Task) -> bool:
        if not self._facts(task)[0]:
            return False
        return not self.capacity or task.request <= self.room() + 1e-9

    def room(self) -> float:
        """What a new item may request: the capacity left in the one trip, or a trip's own."""
        if not self.capacity:
            return math.inf
        if self.trips == "multi":
            return self.agent.capacity
        return self.agent.capacity - self.load()

    def _facts(self, task: Task) -> tuple[bool, float]:
        facts = self._static.get(task.id)
        if facts is None:
            carries = all(self.agent.carries(t.cargo) for t in task.real_tasks())
            if carries and self.reach is not None:
                carries = self.reach(self.agent, task)
            facts = self._static[task.id] = (carries, self._upper_bound(task))
        return facts

    def _upper_bound(self, task: Task) -> float:
        """No insertion can gain more than the task scores when picked at `t_start`."""
        best = 0.0
        for t in (task.real_tasks() if self.scorer.group_bid != "virtual" else (task,)):
            slack = t.t_end - t.t_start - self.scorer.d(t.pickup, t.delivery) / self.agent.speed
            if slack < 0:
                return -math.inf
            best += t.value * math.log(self.scorer.lam * slack + 1.0)
        return best

    def _bound_from(self, task: Task, bound: float) -> float:
        """The bound tightened by the start: no pickup is earlier than going there straight
        from it (the estimate's triangle inequality), and Eq. 9 only falls with time."""
        if bound == -math.inf:
            return bound
        sc, v, lam, start = self.scorer, self.agent.speed, self.scorer.lam, self.start
        best = 0.0
        for t in (task.real_tasks() if sc.group_bid != "virtual" else (task,)):
            t_pick = max(t.t_start, start.time + sc.d(start.pos, t.pickup) / v)
            left = t.t_end - t_pick - sc.d(t.pickup, t.delivery) / v
            if not left >= 0:
                return -math.inf
            best += t.value * math.exp(-lam * (t_pick - t.t_start)) * math.log(lam * left + 1.0)
        return min(bound, best)

    def _servable(self) -> list[tuple[int, Task, float]]:
        """Items of a cargo this agent carries whose window it could meet at all (a negative
        bound: even served alone straight from its start it would be late), the highest bound
        first, so that the search stops at the first bound no better than a gain found."""
        if self._candidates is None or self._candidates_at != self.start:
            found = [(j, t, self._bound_from(t, bound)) for j, t in sorted(self.items.items())
                     for carries, bound in (self._facts(t),) if carries]
            found.sort(key=lambda c: (-c[2], c[0]))
            self._candidates = [c for c in found if c[2] > -math.inf]
            self._candidates_at = self.start
            self._lazy.clear()
        return self._candidates

    # --- Alg. 4: bundle construction --------------------------------------------------------
    def path_tasks(self) -> list[Task]:
        return [self.items[j] for j in self.path]

    def build_bundle(self, now: float) -> bool:
        """Add the task with the best marginal gain while one outbids the current winner.
        The bid made is the gain warped under the bids already in the bundle."""
        changed = False
        room = self.room() + 1e-9
        me, items, bids, final = self.id, self.items, self.bids, self.final
        ceiling = min((bids[j][1] for j in self.bundle if j in bids), default=math.inf)
        lazy = self._lazy
        while self.max_items is None or len(self.path) < self.max_items:
            path, key = self.path_tasks(), tuple(self.path)
            best: tuple[float, int, int] | None = None  # (gain, task, position)
            # (the best bound first, ties by id: as tuples, never compared past the id)
            order = sorted((-min(bound, lazy.get(j, bound)), j, task)
                           for j, task, bound in self._servable()
                           if j not in final and j not in self.fixed
                           and j not in self.declined)
            for neg, j, task in order:
                bound = self.bonus - neg
                if best is not None and bound <= best[0]:
                    break  # no later candidate can gain more than the best found
                bid = bids.get(j)
                if bid is not None and bid[0] == me:
                    continue
                if task.request > room:
                    continue
                cap = min(bound, ceiling)
                if cap < MIN_BID or (bid is not None and not beats(cap, me, bid[1], bid[0])):
                    continue
                found = self.scorer.insertion(key, path, self.start, task)
                if found is None:
                    lazy[j] = -math.inf
                    continue
                gain, pos = found
                lazy[j] = gain
                gain += self.bonus
                warped = min(gain, ceiling)
                if warped < MIN_BID:
                    continue
                if bid is not None and not beats(warped, me, bid[1], bid[0]):
                    continue
                if best is None or gain > best[0]:
                    best = (gain, j, pos)
            if best is None:
                return changed
            gain, j, pos = best
            self.bundle.append(j)
            self.path.insert(pos, j)
            if self.trips == "one":
                room -= items[j].request
            ceiling = min(gain, ceiling)
            self._set(j, me, ceiling)
            self.stamp(me, now)
            changed = True
        return changed

    def route_points(self) -> list[list[tuple[Task, str]]]:
        """The path as trips of real tasks' points, in the order scored (multi-trip routes:
        each item is one trip; a swarm robot executes them one after another)."""
        return [list(self.scorer.points(self.items[j])) for j in self.path]

    # --- Table I: consensus -----------------------------------------------------------------
    def outbox(self) -> ConsensusState:
        return ConsensusState(sender=self.id, winners=dict(self.bids), stamps=self.s.copy(),
                              final=dict(self.final))

    def receive(self, msg: ConsensusState, now: float) -> Change:
        """Apply the action table to every task, then merge timestamps, then release what
        was lost. Returns how `y` or `z` changed (`Change`; falsy: not at all).

        A row can act only if its two views differ (for identical views every row leaves
        or updates to the same value) and name the sender or the receiver as a winner, or a
        winner the sender heard of later than the receiver (`consensus.actors`). So the rows
        are found winner by winner, for those few winners alone: during an auction most
        differences are the sender's older news, and they are never read."""
        i, k = self.id, msg.sender
        changed = Change.ADOPTED if self._adopt_final(msg.final) else Change.NONE
        s = self.s
        named = actors(i, k, self._ids[msg.stamps > s].tolist())
        theirs, mine, empty = msg.shared_by_winner(), self._won, frozenset()
        rows: set[int] = set()
        if theirs is not None:
            for m in named:
                a, b = theirs.get(m, empty), mine.get(m, empty)
                if a or b:
                    rows.update(j for j, _ in a ^ b)
        elif named:  # (the same rows, by one pass over the sender's)
            winners, bids, names = msg.winners, self.bids, set(named)
            rows = {j for j, zy in winners.items() if zy[0] in names and bids.get(j) != zy}
            for m in named:
                rows.update(j for j, y in mine.get(m, empty) if winners.get(j) != (m, y))
        rows.difference_update(self.final)
        if rows:
            pos, sk, si = self.pos, msg.stamp_list, s.tolist()

            def gap(m: int) -> float:  # s_km - s_im before this message (NaN: neither)
                n = pos.get(m)
                return math.nan if n is None else sk[n] - si[n]

            winners, items = msg.winners, self.items
            for j in sorted(rows):
                if j not in items:
                    continue
                zk, yk = winners.get(j, NO_BID)
                zi, yi = self.bids.get(j, NO_BID)
                act = action(i, k, zk, yk, zi, yi, gap)
                if act is Action.UPDATE:
                    self._set(j, zk, yk)
                    changed |= Change.ADOPTED
                elif act is Action.RESET and zi is not None:
                    self._set(j, None, 0.0)
                    changed |= Change.ADOPTED
        me = self.pos[i]
        own = s[me]
        np.maximum(s, msg.stamps, out=s)
        s[me] = own
        if k in self.pos:
            s[self.pos[k]] = now
        return changed | Change.OWN if self._release_lost() else changed

    def _set(self, j: int, winner: int | None, bid: float) -> None:
        old = self.bids.pop(j, None)
        if old is not None:
            held = self._won[old[0]]
            held.discard((j, old[1]))
            if not held:
                del self._won[old[0]]
            self._z = None
        if winner is not None:
            self.bids[j] = (winner, bid)
            self._won.setdefault(winner, set()).add((j, bid))
            self._z = None

    def _release_lost(self) -> bool:
        """An outbid task and every task won after it leave the bundle (their bids were
        computed on a path that no longer exists)."""
        me = self.id
        for n, j in enumerate(self.bundle):
            if self.bids.get(j, (None,))[0] != me:
                break
        else:
            return False
        self._release_from(n)
        return True

    def release(self, n: int = 0) -> None:
        """Give up the bids of the bundle from position `n` on (all of it by default): the
        agent can no longer serve them as it bid, or commits only what comes before."""
        if n >= len(self.bundle):
            return
        for j in self.bundle[n:]:
            if self.bids.get(j, (None,))[0] == self.id:
                self._set(j, None, 0.0)
        self._release_from(n)

    def _release_from(self, n: int) -> None:
        """Bundle entries from position `n` on leave the bundle and the path; the later ones
        this agent still held lose their bids."""
        me = self.id
        for later in self.bundle[n + 1:]:
            if self.bids.get(later, (None,))[0] == me:
                self._set(later, None, 0.0)
        self._lazy.clear()
        released = set(self.bundle[n:])
        self.bundle = self.bundle[:n]
        self.path = [j for j in self.path if j not in released]

    # --- the swarm's extensions: final tasks and dead members -------------------------------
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
            if self.bids.get(j, (None,))[0] != w:
                self._set(j, w, 0.0)
                changed = True
        return changed

    def finalize(self, tasks: list[int]) -> None:
        """Mark tasks as final (committed by their winner or delivered)."""
        for j in tasks:
            if j in self.bids:
                self.final[j] = self.bids[j][0]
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
        for j, (w, _) in list(self.bids.items()):
            if w == member and j not in keep:
                self.final.pop(j, None)
                self._set(j, None, 0.0)
                changed = True
        for rivals in self.rivals.values():
            rivals.discard(member)
        self.final_changes += 1
        if member in self.pos:
            self.s[self.pos[member]] = -math.inf
        return changed

    def total_score(self) -> float:
        return self.scorer.path_score(self.path_tasks(), self.start) or 0.0
