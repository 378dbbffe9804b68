"""The swarm protocol of one robot, sans-IO: settling without a coordinator, final tasks,
dead members and incarnations (ARCHITECTURE.md, "The robot").

`SwarmMember` wraps the auction core. The asyncio actor feeds it messages and the time and
carries out what `step(now)` returns; nothing here knows about asyncio or a transport.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gcbha.planner.distance import Estimator
from gcbha.scenarios.model import Agent, Task

from .core import AuctionCore, Change, ConsensusState
from .doubles import Doubles
from .items import Items, Reach
from .liveness import Liveness, Peer
from .score import Scorer, Stop
from .swarm_config import RELAY_MODES, SETTLE_MODES, SwarmConfig
from .table import NONE
from .tasks import RoutePoint, timed, unpack_and_sort

BIDDING, EXECUTING = "bidding", "executing"


@dataclass
class Commit:
    """Step output: this robot committed to these items; serve them along `route`."""

    items: list[int]
    route: list[RoutePoint]


@dataclass
class SwarmMember(Liveness, Items, Doubles):
    agent: Agent
    roster: list[Agent]  # the fleet, known to every robot (decomposition needs capacities)
    distance: Estimator
    config: SwarmConfig = field(default_factory=SwarmConfig)
    inc: int = 0
    started: float = 0.0
    home: tuple[int, int] | None = None  # where it parks between trips (default: its start)
    groupings: dict | None = None  # Alg. 3 results, shared by the robots of one process
    reach: Reach | None = None  # items whose points this footprint cannot reach are not bid on
    core: AuctionCore = field(init=False)
    peers: dict[int, Peer] = field(default_factory=dict)
    dead: dict[int, int] = field(default_factory=dict)  # member -> incarnation declared dead
    seen: np.ndarray = field(init=False)  # per fleet position: heard of, second-hand
    delivered: dict[int, int] = field(default_factory=dict)  # real task -> deliverer
    tasks: dict[int, Task] = field(default_factory=dict)  # real tasks known
    announced: set[int] = field(default_factory=set)  # ids of the announced orders
    split: set[int] = field(default_factory=set)  # unwon groups auctioned member by member
    handed: set[int] = field(default_factory=set)  # items of pieces handed back (`hand_back`)
    split_groups: dict[int, Task] = field(default_factory=dict)  # the groups in `split`
    mine: set[int] = field(default_factory=set)  # committed pieces still to deliver
    carrying: set[int] = field(default_factory=set)  # picked up, not delivered (`reached`)
    yielded: set[int] = field(default_factory=set)  # given up to another holder (doubles.py)
    _to_yield: list[int] = field(default_factory=list)
    _holders: dict[int, set[tuple[int, int]]] = field(default_factory=dict)
    _indexed: set[tuple[int, int]] = field(default_factory=set)
    _indexed_at: int = -1
    status: str = BIDDING
    last_change: float = 0.0
    dirty: bool = True  # the state has changed since it was last sent
    to_relay: bool = False  # adopted news to relay (`relaying`), sent at most every relay gap
    rebuild: bool = True  # the view has changed since the bundle was last built
    # peers number their states (the envelope's `seq`): the newest seen per (peer,
    # incarnation), and how many states arrived and how many never did
    state_seq: dict[tuple[int, int], int] = field(default_factory=dict)
    states_heard: int = 0
    states_missed: int = 0
    # items that expired while this robot held the winning bid (never settled in time):
    # item -> its real tasks' ids
    expired_held: dict[int, tuple[int, ...]] = field(default_factory=dict)
    dropped: dict[int, Task] = field(default_factory=dict)  # items that expired unsettled
    # the bundle as last seen by `_bundle_settled`: ((item, bid), since when) per position
    _bundle_since: list[tuple[tuple, float]] = field(default_factory=list)

    def __post_init__(self) -> None:
        c = self.config
        if c.relay not in RELAY_MODES:
            raise ValueError(f"relay: {c.relay!r} is not one of {', '.join(RELAY_MODES)}")
        if c.settle not in SETTLE_MODES:
            raise ValueError(f"settle: {c.settle!r} is not one of {', '.join(SETTLE_MODES)}")
        if self.home is None:
            self.home = self.agent.pos
        if self.home != self.agent.pos:
            self.status = EXECUTING  # the actor takes it home before it bids
        self.core = AuctionCore(self.agent, Scorer(self.agent, self.distance, c.lam, c.bid_rule),
                                Stop(self.agent.pos, self.started), capacity=c.capacity,
                                fleet=[a.id for a in self.roster], trips=c.trips,
                                reach=self.reach)
        self.seen = np.full(len(self.roster), -math.inf)
        self.last_change = self.started

    @property
    def id(self) -> int:
        return self.agent.id

    # --- inputs -----------------------------------------------------------------------------
    def on_state(self, src: int, inc: int, state: ConsensusState, delivered: list[int],
                 now: float, split: list[int] = (), handed: list[int] = (),
                 relayed: list[tuple[int, int]] = (), carrying: list[int] = ()) -> None:
        peer = self.peers.get(src)
        if peer is not None and inc < peer.inc:
            return  # an older incarnation: ignored
        if src in self.dead:  # heard again: restarted, or it was only unreachable (then
            del self.dead[src]  # what it held was re-auctioned: duplicates may follow)
        if peer is None or inc > peer.inc:
            if peer is not None:  # restarted: what the old incarnation held is released
                self._forget(src)
            peer = self.peers[src] = Peer(inc, now)
        peer.heard = now
        peer.carrying = frozenset(carrying)
        self._gossip(state.stamps, now)
        for t in delivered:
            self._credit(t, src, now)
        for t, a in relayed:
            self._credit(t, a, now)
        news = [j for j in split if j in self.core.items and j not in self.core.final]
        if news:  # (before merging: the state may bid on their members)
            self._split(news, now)
        self._auction_handed(handed, now)
        if state.same_bids(peer.state) and state.final == peer.final and self._merged(peer):
            self.core.stamp(src, now)  # a heartbeat repeating what was already merged
            return
        peer.state, peer.final, peer.processed = state, state.final, now
        if self.dead:
            state = self._without_dead(state)
        change = self.core.receive(state, now)
        if change:
            self._changed(now, announce=bool(change & Change.OWN))
            self.to_relay |= not change & Change.OWN and self.relaying()

    def _without_dead(self, state: ConsensusState) -> ConsensusState:
        """What a peer still credits to a member this robot declared dead is not taken back
        (the peer has not noticed yet); delivered tasks stay with their deliverer."""
        dead = self.dead
        kept = self._delivered_items()
        stamps = state.stamps.copy()
        stamps[[self.core.pos[m] for m in dead if m in self.core.pos]] = -math.inf
        winner = state.winner
        gone = np.isin(winner, np.fromiter(dead, dtype=np.int64))
        if kept:
            gone &= ~np.isin(state.ids, np.fromiter(kept, dtype=np.int64))
        return ConsensusState(
            state.sender, state.ids, np.where(gone, NONE, winner),
            np.where(gone, 0.0, state.bid), stamps,
            {j: w for j, w in state.final.items() if w not in dead or j in kept})

    def _known_items(self):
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

    def _delivered_items(self) -> set[int]:
        return {j for j, item in self._known_items()
                if all(t.id in self.delivered for t in item.real_tasks())}

    def _credit(self, task_id: int, agent: int, now: float) -> None:
        """`agent` delivered `task_id`: an item all of whose tasks are delivered is final with
        its deliverer, whatever this robot believed of it (released when the deliverer was
        declared dead before the report arrived, or expired since): robots that heard of
        the delivery and of the death in different orders would otherwise never agree."""
        if task_id in self.delivered:
            return
        self.delivered[task_id] = agent
        if agent == self.id:
            self.mine.discard(task_id)
        for j, item in self._known_items():
            real = item.real_tasks()
            if self.core.final.get(j) != agent and any(t.id == task_id for t in real) \
                    and all(self.delivered.get(t.id) == agent for t in real):
                self.core.credit(j, agent)
                self._changed(now)

    def _merged(self, peer: Peer) -> bool:
        """What `peer` last said was merged into the view as it still is (the view has not
        changed since, nor waits for a rebuild): the same state again changes nothing."""
        return not self.rebuild and self.last_change <= peer.processed

    def on_repeat(self, src: int, inc: int, now: float, stamps: np.ndarray) -> bool:
        """A state identical to the last one `src` sent: only the heartbeat (and what it says
        of who is alive) counts, unless this robot's own view changed since it merged that
        state (then False: merge it)."""
        peer = self.peers.get(src)
        if peer is None or peer.inc != inc or src in self.dead or not self._merged(peer):
            return False
        peer.heard = now
        self.core.stamp(src, now)
        self._gossip(stamps, now)
        return True

    def on_delivered(self, task_id: int, agent_id: int, now: float) -> None:
        self._credit(task_id, agent_id, now)

    def reached(self, task_id: int, kind: str, now: float) -> None:
        """This robot reached a point of its route: a pickup puts the piece in its hands
        (its states say so, `doubles.py`), a delivery takes it out and credits it."""
        if kind == "pickup":
            self.carrying.add(task_id)
        elif kind == "delivery":
            self.carrying.discard(task_id)
            self._credit(task_id, self.id, now)

    def trip_done(self, pos: tuple[int, int], now: float) -> None:
        """Back to bidding from where and when the last delivery happened."""
        if self.config.trips == "multi":  # it bid on while it drove: keep what still fits
            self.status = BIDDING
            self.expect(Stop(pos, now), now)
            self._changed(now)
            return
        self.core.bundle, self.core.path = [], []
        self.core.start = Stop(pos, now)
        self.status = BIDDING
        self._changed(now)

    def expect(self, free: Stop, now: float) -> None:
        """The committed route is now expected to end at `free` (by the planner's real
        paths where the robot has them): bidding goes on from there, and a bundle that no
        longer fits on time from there is given up at once, while others can still take it."""
        core = self.core
        if free == core.start:
            return
        core.start = free
        if core.bundle and core.scorer.path_score(core.path_tasks(), free) is None:
            core.release()
            self._changed(now)
        else:
            self.rebuild = True

    # --- decisions --------------------------------------------------------------------------
    def alive(self, now: float) -> list[int]:
        return [a.id for a in self.roster if a.id != self.id and a.id not in self.dead]

    def step(self, now: float) -> Commit | None:
        """Detect dead members, give up pieces another robot keeps, bid, and commit when
        the swarm has settled."""
        self._detect_dead(now)
        self._check_doubles()
        rebuild, self.rebuild = self.rebuild, False
        if self.status == BIDDING or self.config.trips == "multi":
            if self._drop_expired(now):
                self._changed(now)
                self.rebuild = rebuild = True
            if rebuild:  # only a changed view can change the bundle
                if self.core.build_bundle(now):
                    self._changed(now)
                    self.rebuild = False
            unwon = self._unwon_groups()
            if unwon and self.view_settled(now):  # (what the swarm as a whole left unwon)
                self._split(unwon, now)
                return None
            settled = self.settled(now) if self.core.bundle else 0
            if settled:
                return self._commit(now, settled)
        return None

    def settled(self, now: float) -> int:
        """How many items at the head of its bundle this robot may commit now
        (`SwarmConfig.settle`): the whole bundle once the view has settled, or the head that
        has settled on its own."""
        if self.config.settle == "bundle":
            return self._bundle_settled(now)
        return len(self.core.bundle) if self.view_settled(now) else 0

    def view_settled(self, now: float) -> bool:
        """Own view unchanged for the quiet period, and every member believed alive has
        most recently said the same winners."""
        if now - self.last_change < self.config.quiet:
            return False
        mine, items = self.core.z, self.core.items
        for m in self.alive(now):
            peer = self.peers.get(m)
            if peer is None:
                return False
            if peer.winners != mine and {j: w for j, w in peer.winners.items()
                                         if j in items} != mine:
                return False  # (a peer that has not dropped an expired item yet agrees)
        return True

    def _bundle_settled(self, now: float) -> int:
        """The longest head of the bundle whose items and bids have been unchanged for the
        quiet period, and which every member believed alive has most recently named this
        robot the winner of. A head, not the whole bundle: while orders keep arriving the
        tail keeps moving (on a lossy link it never stood still for the quiet period, and
        nothing was committed), and an item's bid depends only on the items won before it."""
        core, since = self.core, self._bundle_since
        same = 0
        for n, j in enumerate(core.bundle):
            if n >= len(since) or since[n][0] != (j, core.bids.get(j)):
                break
            same = n + 1
        since[same:] = [((j, core.bids.get(j)), now) for j in core.bundle[same:]]
        head = 0
        while head < len(since) and now - since[head][1] >= self.config.quiet:
            head += 1
        me = self.id
        for m in self.alive(now):
            if not head:
                break
            peer = self.peers.get(m)
            if peer is None:
                return 0
            named = peer.winners
            head = next((n for n in range(head) if named.get(core.bundle[n]) != me), head)
        return head

    def _commit(self, now: float, head: int) -> Commit:
        """Commit the bundle's first `head` items; the rest go back to the auction (their
        bids assumed a path that is not committed)."""
        self.core.release(head)
        if self.config.trips == "multi":
            return self._commit_route(now)
        items = list(self.core.path)
        self.core.finalize(items)
        real = [t for j in items for t in self.core.items[j].real_tasks()
                if t.id not in self.delivered]
        route, dropped = unpack_and_sort(real, self.agent, self.core.start.pos,
                                         self.core.start.time, self.distance, self.config.lam,
                                         self.config.capacity)
        self.status = EXECUTING
        self._changed(now)
        self.mine.update(p.task.id for p in route)
        return Commit(items, route)

    def _commit_route(self, now: float) -> Commit:
        """Multi-trip: the path's items in order, each one trip whose points are served as
        scored; they are appended to what the robot already drives, and bidding goes on from
        where and when they are expected to end."""
        core = self.core
        items = list(core.path)
        core.finalize(items)
        points = [p for j in items for p in core.scorer.points(core.items[j])
                  if p[0].id not in self.delivered]
        route = timed(points, self.agent, core.start, self.distance)
        core.bundle, core.path = [], []
        if route:
            core.start = Stop(route[-1].pos, route[-1].eta)
        self.status = EXECUTING
        self._changed(now)
        self.mine.update(p.task.id for p in route)
        return Commit(items, route)

    def declare_dead(self, member: int, inc: int, now: float) -> None:
        """`member` (incarnation `inc`) is dead: what it held is released and re-auctioned.
        Silence (`step`) or a transport's membership watch (a withdrawn liveliness token)
        decides it."""
        self.dead[member] = inc
        self._forget(member)
        self._changed(now)

    def _forget(self, member: int) -> None:
        self.core.forget(member, self._delivered_items())

    def _drop_expired(self, now: float) -> bool:
        """Tasks nobody can deliver in time any more leave the auction (reported missed),
        at every robot, the one holding the bid included: if the winner kept an item the
        others had dropped, their views would never agree again and nobody would commit."""
        expired = [j for j, item in self.core.items.items()
                   if item.t_end < now and j not in self.core.final]
        for j in expired:
            if self.core.bids.get(j, (None,))[0] == self.id:
                self.expired_held[j] = tuple(t.id for t in self.core.items[j].real_tasks())
            self.dropped[j] = self.core.items[j]
            self.core.drop_item(j)
        return bool(expired)

    def _changed(self, now: float, announce: bool = True) -> None:
        """The view changed: rebuild the bundle, restart the quiet period, and (`announce`)
        send the state at once rather than with the next heartbeat."""
        self.last_change = now
        self.dirty |= announce
        self.rebuild = True

    # --- outputs ----------------------------------------------------------------------------
    def state(self) -> ConsensusState:
        return self.core.outbox()

    def views(self, now: float | None = None) -> dict[int, int]:
        """Winners as this robot sees them; with `now`, of the items still in the auction
        then (an expired item leaves every view at the robot's next step: reading the views
        at the same time keeps one robot's late step from looking like a disagreement)."""
        items, final = self.core.items, self.core.final
        if now is None:
            return dict(self.core.z)
        return {j: w for j, w in self.core.z.items()
                if j in final or j not in items or items[j].t_end >= now}

    def deliveries(self) -> list[int]:
        """Tasks this robot delivered (its states repeat them)."""
        return [t for t, a in self.delivered.items() if a == self.id]

    def relayed(self) -> list[tuple[int, int]]:
        """Deliveries of members this robot believes dead, which nobody else repeats."""
        return [(t, a) for t, a in self.delivered.items() if a in self.dead]

    def believed_dead(self) -> list[tuple[int, int]]:
        return sorted(self.dead.items())
