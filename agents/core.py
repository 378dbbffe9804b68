"""The sans-IO auction agent: bundle construction (Alg. 4) and consensus (Table I).

`AuctionCore` is a plain object: time and messages are arguments, `outbox()` returns what to
send. The synchronous round runner, the asyncio actor and the Zenoh process all drive it.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from gcbha.scenarios.model import Agent, Task

from . import insertion, kernels
from .score import Scorer, Stop
from .states import CHANGES, Change, ConsensusState, Heard, Stack  # noqa: F401 - (the core's types, named here)
from .table import NONE, BidTable


TRIPS = ("multi", "one")
MIN_BID = 1e-6  # a bid below this is not made: near-zero gains are noise, not preferences


def outbids(y: np.ndarray | float, me: int, z: np.ndarray, yz: np.ndarray) -> np.ndarray:
    """`consensus.beats(y, me, yz, z)` for each item: a bid y by `me` beats the winner z's
    bid yz (no winner, -1, is beaten by any bid; ties go to the lower id)."""
    return (z < 0) | (y > yz) | ((y == yz) & (me < z))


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
    point of an item; an item it cannot reach is never bid on.

    Below: receiving states by Table I (one, or a run by one compiled call), then final
    items, rivals and dead members' items."""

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
    table: BidTable = field(default_factory=BidTable)  # Table I's z and y, as arrays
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
    _cands: tuple[list, insertion.Candidates] | None = field(default=None, repr=False)
    _cand_index: dict[int, int] = field(default_factory=dict, repr=False)  # id -> candidate
    _cand_request: np.ndarray = field(default=None, repr=False)
    _cand_bound: np.ndarray = field(default=None, repr=False)
    _route_memo: tuple | None = field(default=None, repr=False)
    _cols_memo: tuple | None = field(default=None, repr=False)
    _final_mask: tuple[tuple[int, int, int], np.ndarray] | None = field(default=None, repr=False)
    _open: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.fleet = tuple(self.fleet) or (self.agent.id,)
        self.pos = {m: n for n, m in enumerate(self.fleet)}
        if self.agent.id not in self.pos:
            raise ValueError(f"fleet: agent {self.agent.id} is not in it")
        self.s = np.full(len(self.fleet), -math.inf)
        self._ids = np.array(self.fleet, dtype=np.int64)
        self._by_id = np.argsort(self._ids, kind="stable")  # fleet positions, by member id
        self._fleet_sorted = self._ids[self._by_id]
        if self.trips not in TRIPS:
            raise ValueError(f"trips: unknown {self.trips!r}; choose one of {', '.join(TRIPS)}")

    def seed(self, tasks: list[Task]) -> None:
        """Put tasks won in an earlier auction on the path, in this order: they stay there,
        outside the bundle and the consensus, and new tasks may be inserted among them."""
        for t in tasks:
            self.items[t.id] = t
            self.path.append(t.id)
            self.fixed.add(t.id)
        self._live(tasks)
        self._candidates = None

    @property
    def id(self) -> int:
        return self.agent.id

    def stamp(self, member: int, t: float) -> None:
        """Heard `member` at `t`."""
        self.s[self.pos[member]] = t

    def hear_stamps(self, stamps: np.ndarray) -> None:
        """Take a peer's stamps (when it, or someone it heard from, last heard each member)
        where they are fresher, this agent's own kept: what a heartbeat relays."""
        me = self.pos[self.id]
        own = self.s[me]
        np.maximum(self.s, stamps, out=self.s)
        self.s[me] = own

    @property
    def bids(self) -> dict[int, tuple[int, float]]:
        """task -> (winner, bid) of the tasks with a winner: a read-only map of `table`."""
        return self.table.as_dict()

    @property
    def z(self) -> dict[int, int]:
        """Winners: task -> agent (absent: no winner)."""
        return self.table.winners()

    @property
    def y(self) -> dict[int, float]:
        return {j: b for j, (_, b) in self.bids.items()}

    def _live(self, tasks: list[Task]) -> None:
        self.table.add(t.id for t in tasks)
        self.table.live[self.table.cols(np.array([t.id for t in tasks], dtype=np.int64))] = True
        self._open = None

    # --- what the agent may bid on ----------------------------------------------------------
    def add_items(self, tasks: list[Task]) -> None:
        for t in tasks:
            self.items.setdefault(t.id, t)
        self._live([self.items[t.id] for t in tasks])
        self._candidates = None

    def drop_item(self, j: int) -> None:
        """`j` leaves the auction (it expired): its bid goes, and if this agent held it, so
        does every task won after it (their bids assumed it would be served)."""
        del self.items[j]
        self.table.live[self.table.col(j)] = False
        self._open = None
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
        bounds = self.scorer.typed.bounds
        got = bounds.get(task.id)
        if got is None or got[0] is not task:
            got = bounds[task.id] = (task, self._most(task))
        return got[1]

    def _most(self, task: Task) -> float:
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
        return self._candidates

    # --- Alg. 4: bundle construction --------------------------------------------------------
    def path_tasks(self) -> list[Task]:
        return [self.items[j] for j in self.path]

    def build_bundle(self, now: float) -> bool:
        """Add the item with the best marginal gain while one outbids the current winner.
        The bid made is the gain warped under the bids already in the bundle. Every
        candidate is scored at every insertion point at once (agents/insertion.py); of equal
        gains the first candidate in `_servable`'s order wins, and its first point."""
        changed = False
        room = self.room() + 1e-9
        me, tab = self.id, self.table
        cands = self._candidate_arrays()
        if not len(cands):
            return False
        ceiling = min((tab.bid[tab.col(j)] for j in self.bundle
                       if tab.winner_of(j) is not None), default=math.inf)
        cells = self.scorer.distance.table(self.agent.size)
        ids, cols = self._cand_cols(cands)
        out = self._final_cols()[cols]
        if self.fixed or self.declined:
            out |= np.isin(cands.ids, np.fromiter(self.fixed | self.declined, dtype=np.int64))
        bound = self._cand_bound + self.bonus
        while self.max_items is None or len(self.path) < self.max_items:
            z, y = tab.winner[cols], tab.bid[cols]
            out |= (z == me) | (self._cand_request > room)
            # what could outbid its winner at its bound: nothing else is scored
            cap = np.minimum(bound, ceiling)
            hope = np.flatnonzero(~out & (cap >= MIN_BID) & outbids(cap, me, z, y))
            if not len(hope):
                return changed
            path = self._route(cells)
            if path is None:
                return changed
            gain, pos = insertion.best_insertions(self.scorer, path, cands, cells, hope)
            gain = gain + self.bonus
            warped = np.minimum(gain, ceiling)
            valid = (warped >= MIN_BID) & outbids(warped, me, z[hope], y[hope])
            if not valid.any():
                return changed
            best = int(np.argmax(np.where(valid, gain, -math.inf)))
            n = int(hope[best])
            j, at, g = ids[n], int(pos[best]), float(gain[best])
            tried = self.path[:at] + [j] + self.path[at:]
            if self.scorer.path_score([self.items[t] for t in tried], self.start) is None:
                out[n] = True  # on time only by a few ulps of the array arithmetic
                continue
            self.bundle.append(j)
            self.path.insert(at, j)
            if self.trips == "one":
                room -= self.items[j].request
            ceiling = min(g, ceiling)
            self._set(j, me, ceiling)
            self.stamp(me, now)
            changed = True
        return changed

    def _cand_cols(self, cands: insertion.Candidates) -> tuple[list[int], np.ndarray]:
        """The candidates' ids and table columns (kept while both stay the same)."""
        memo, layout = self._cols_memo, self.table.layout
        if memo is None or memo[0] is not cands or memo[1] != layout:
            memo = self._cols_memo = (cands, layout, cands.ids.tolist(),
                                      self.table.cols(cands.ids))
        return memo[2], memo[3]

    def _route(self, cells) -> insertion.Route | None:
        """The path's arrays (kept while the path and the start stay the same)."""
        key = (tuple(self.path), self.start)
        if self._route_memo is None or self._route_memo[0] != key:
            cands, index = self._candidate_arrays(), self._cand_index
            at = [index.get(j, -1) for j in self.path]
            if -1 in at:  # (an item on the path that is no candidate: lay the path out alone)
                shapes = [insertion.shape_of(self.scorer, self.items[j]) for j in self.path]
                route = insertion.route(self.scorer, shapes, self.start, cells)
            else:
                route = insertion.route_of(self.scorer, cands, np.array(at, dtype=np.intp),
                                           self.start, cells)
            self._route_memo = (key, route)
        return self._route_memo[1]

    def _candidate_arrays(self) -> insertion.Candidates:
        """`_servable` as arrays (rebuilt with it)."""
        servable = self._servable()
        if self._cands is None or self._cands[0] is not servable:
            items = [t for _, t, _ in servable]
            shapes = [insertion.shape_of(self.scorer, t) for t in items]
            self._cands = (servable, insertion.Candidates.of(
                [j for j, _, _ in servable], shapes, self.scorer.distance.table(self.agent.size)))
            self._cand_index = {j: n for n, (j, _, _) in enumerate(servable)}
            self._cand_request = np.array([t.request for t in items])
            self._cand_bound = np.array([b for _, _, b in servable])
        return self._cands[1]

    def route_points(self) -> list[list[tuple[Task, str]]]:
        """The path as trips of real tasks' points, in the order scored (multi-trip routes:
        each item is one trip; a swarm robot executes them one after another)."""
        return [list(self.scorer.points(self.items[j])) for j in self.path]

    # --- Table I: consensus ---------------------------------------------------------------
    def outbox(self) -> ConsensusState:
        tab = self.table
        return ConsensusState(self.id, tab.ids, tab.winner.copy(), tab.bid.copy(), self.s.copy(),
                              dict(self.final))

    def _open_cols(self) -> np.ndarray:
        """Columns of items in the auction and not final: the rows a message may act on."""
        final = self._final_cols()
        if self._open is None or self._open[0] is not final:
            self._open = (final, self.table.live & ~final)
        return self._open[1]

    def unheld(self) -> list[int]:
        """Items in the auction with no winner, not final."""
        tab = self.table
        return tab.ids[(self._open_cols() & (tab.winner == NONE)).nonzero()[0]].tolist()

    def _final_cols(self) -> np.ndarray:
        """The table's columns that are final, as a mask (cached until `final` changes)."""
        key = (self.final_changes, len(self.final), len(self.table))
        if self._final_mask is None or self._final_mask[0] != key:
            mask = np.zeros(len(self.table), dtype=bool)
            if self.final:
                at = self.table.cols(np.fromiter(self.final, dtype=np.int64))
                mask[at[at >= 0]] = True
            self._final_mask = (key, mask)
        return self._final_mask[1]

    def _set(self, j: int, winner: int | None, bid: float) -> None:
        self.table.set(j, winner, bid)

    def _release_lost(self) -> bool:
        """An outbid task and every task won after it leave the bundle (their bids were
        computed on a path that no longer exists)."""
        me = self.id
        for n, j in enumerate(self.bundle):
            if self.table.winner_of(j) != me:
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
            if self.table.winner_of(j) == self.id:
                self._set(j, None, 0.0)
        self._release_from(n)

    def _release_from(self, n: int) -> None:
        """Bundle entries from position `n` on leave the bundle and the path; the later ones
        this agent still held lose their bids."""
        me = self.id
        for later in self.bundle[n + 1:]:
            if self.table.winner_of(later) == me:
                self._set(later, None, 0.0)
        released = set(self.bundle[n:])
        self.bundle = self.bundle[:n]
        self.path = [j for j in self.path if j not in released]

    def total_score(self) -> float:
        return self.scorer.path_score(self.path_tasks(), self.start) or 0.0

    # --- receiving states by Table I -------------------------------------------------------
    def receive(self, msg: ConsensusState, now: float) -> Change:
        """Apply the action table to every item, then merge timestamps, then release what
        was lost. Returns how `y` or `z` changed (`Change`; falsy: not at all).

        The sender's rows are laid over this table's columns (an item it names that this
        agent does not auction is passed over); rows whose two views differ, of items in
        the auction and not final, are decided by Table I (`kernels.merge`: identical views
        leave or update to the same value)."""
        i, k = self.id, msg.sender
        changed = Change.ADOPTED if self._adopt_final(msg.final) else Change.NONE
        tab, s = self.table, self.s
        if msg.ids is tab.ids or kernels.same(msg.ids, tab.ids):
            zk, yk = msg.winner, msg.bid  # (it names every item this agent auctions)
            if msg.ids.flags.c_contiguous:
                tab.ids = msg.ids  # (the same columns: next time, one identity test)
        else:
            zk = np.full(len(tab), NONE, dtype=np.int64)
            yk = np.zeros(len(tab))
            if len(msg.ids):
                at = tab.cols(msg.ids)
                known = at >= 0
                zk[at[known]] = msg.winner[known]
                yk[at[known]] = msg.bid[known]
        if kernels.merge(i, k, zk, yk, tab.winner, tab.bid, self._open_cols(), msg.stamps, s,
                         self._fleet_sorted, self._by_id):
            tab.touch()
            changed |= Change.ADOPTED
        me = self.pos[i]
        own = s[me]
        np.maximum(s, msg.stamps, out=s)
        s[me] = own
        if k in self.pos:
            s[self.pos[k]] = now
        return changed | Change.OWN if changed and self._release_lost() else changed

    def receive_all(self, msgs: Sequence[ConsensusState],
                    now: float | Sequence[float]) -> list[Change]:
        """`receive` of each state in turn (the same decisions), at `now` (one time for all,
        or each state's own); the states that bring no news of finals and name this table's
        columns are merged by one kernel call (a `Heard` of such states: with the rows its
        `Stack` stacked once for every receiver)."""
        tab = self.table
        nows = np.broadcast_to(np.asarray(now, dtype=float), (len(msgs),))
        if isinstance(msgs, Heard) and msgs.stack.plain and len(msgs) > 1 and \
                msgs.stack.stamps.shape[1] == len(self.s) and (
                msgs.stack.ids is tab.ids or kernels.same(msgs.stack.ids, tab.ids)):
            st = msgs.stack
            return self._merge_rows(msgs.rows, st.senders, st.winner, st.bid, st.stamps,
                                    st.ids, nows)
        out: list[Change] = []
        run: list[int] = []
        for n, msg in enumerate(msgs):
            if self._plain(msg):
                run.append(n)
                continue
            out += self._receive_run(msgs, run, nows)
            run = []
            out.append(self.receive(msg, float(nows[n])))
        return out + self._receive_run(msgs, run, nows)

    def _plain(self, msg: ConsensusState) -> bool:
        """Whether `msg` may join a run merged by one kernel call: it names the table's
        columns, its stamps fit the fleet, and it brings no news of finals."""
        tab = self.table
        return ((msg.ids is tab.ids or kernels.same(msg.ids, tab.ids))
                and msg.stamps.shape == self.s.shape
                and (not msg.final or msg.final.items() <= self.final.items()))

    def _receive_run(self, msgs: Sequence[ConsensusState], run: list[int],
                     nows: np.ndarray) -> list[Change]:
        """The states `run` of `msgs`, one by one if fewer than two, else by one kernel call."""
        if len(run) <= 1:
            return [self.receive(msgs[n], float(nows[n])) for n in run]
        states = [msgs[n] for n in run]
        return self._merge_rows(
            np.arange(len(run)), np.array([m.sender for m in states], dtype=np.int64),
            np.stack([m.winner for m in states]), np.stack([m.bid for m in states]),
            np.stack([m.stamps for m in states]), states[-1].ids,
            np.ascontiguousarray(nows[run]))

    def _merge_rows(self, rows: np.ndarray, senders: np.ndarray, winner: np.ndarray,
                    bid: np.ndarray, stamps: np.ndarray, ids: np.ndarray, nows: np.ndarray
                    ) -> list[Change]:
        """`kernels.merge_all` of the stacked states `rows`, in that order."""
        tab = self.table
        pos = np.array([self.pos.get(k, -1) for k in senders[rows].tolist()], dtype=np.int64)
        flags, kept = kernels.merge_all(
            self.id, self.pos[self.id], rows, senders, pos, winner, bid, stamps, tab.winner,
            tab.bid, self._open_cols(), self.s, self._fleet_sorted, self._by_id,
            np.ascontiguousarray(nows, dtype=float),
            tab.cols(np.array(self.bundle, dtype=np.int64)), len(self.bundle))
        if flags.any():
            tab.touch()
        if kept < len(self.bundle):
            released = set(self.bundle[kept:])
            self.bundle = self.bundle[:kept]
            self.path = [j for j in self.path if j not in released]
        if ids.flags.c_contiguous:
            tab.ids = ids  # (the same columns: next time, one identity test)
        return [CHANGES[f] for f in flags.tolist()]

    # --- final items and dead members -------------------------------------------------------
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
