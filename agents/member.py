"""The swarm protocol of one robot, sans-IO: settling without a coordinator, final tasks,
dead members and incarnations (ARCHITECTURE.md, "The robot").

`SwarmMember` wraps the auction core. The asyncio actor feeds it messages and the time and
carries out what `step(now)` returns; nothing here knows about asyncio or a transport.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from gcbha.planner.distance import Estimator
from gcbha.scenarios.model import Agent, Task

from .allocators.auction import SERVE_BONUS
from .core import AuctionCore, Change, ConsensusState
from .score import Scorer, Stop
from .tasks import RoutePoint, decompose, group, unpack_and_sort

Reach = Callable[[Agent, Task], bool]  # can the agent's footprint reach every point of an item

BIDDING, EXECUTING = "bidding", "executing"
PIECE_ID_BASE = 1_000_000  # piece k of task t: (k + 1) · base + t
GROUP_ID_BASE = 100_000_000  # a group: base + the smallest id among its members


def pieces(tasks: list[Task], roster: list[Agent], capacity: bool = True) -> list[Task]:
    """The pieces robots auction: piece k of task t is (k + 1) · PIECE_ID_BASE + t, whatever
    else was announced with it or before it, so robots and the observer that heard orders in
    other batches derive the same ids."""
    if not capacity:
        return list(tasks)
    return decompose(tasks, roster, piece_id=lambda task, k: PIECE_ID_BASE * (k + 1) + task.id)


def timed(points: list[tuple[Task, str]], agent: Agent, start: Stop, d: Estimator
          ) -> list[RoutePoint]:
    """Estimated arrival times along a fixed order of points from `start`, waiting for each
    pickup's `t_start` (late deliveries keep their late times: the robot still serves them)."""
    t, pos, route = start.time, start.pos, []
    for task, kind in points:
        target = task.pickup if kind == "pickup" else task.delivery
        t += d(pos, target, agent.size) / agent.speed
        if kind == "pickup":
            t = max(t, task.t_start)
        route.append(RoutePoint(task, kind, target, t))
        pos = target
    return route


@dataclass(frozen=True)
class SwarmConfig:
    algorithm: str = "gcbha"  # gcbha groups the tasks; cbga and cbba auction them as they are
    request_group: float = 50.0
    group_bid: str | None = None  # None: "carry" with multi-trip routes, else "virtual"
    lam: float = 0.1
    capacity: bool = True
    quiet: float = 1.5  # own y, z unchanged this long before committing
    rebroadcast: float = 1.0  # state re-sent this often (the heartbeat)
    dead_after: float = 5.0  # silent this long: declared dead
    send_gap: float = 0.1  # at most one step and one state sent per this long
    # send a view that changed only by adopting a sender's at once ("on"), or only with the
    # next heartbeat ("off": the broadcast reached everyone the sender reaches), or "auto":
    # relay once this robot has seen states go missing (README: relays repair heavy loss
    # sooner; on a clean bus they are only more messages)
    relay: str = "auto"
    # "multi": a robot's route runs over several trips, and it keeps bidding while it drives
    # (from where and when its committed route is expected to end), so it wins orders it
    # picks up after its first delivery; "one": the paper's one-trip bundle, bid on again
    # only once the trip is over
    trips: str = "multi"
    # multi-trip: every gain is raised by SERVE_BONUS × the largest order value, so that an
    # order a robot can serve on time is won even where it costs the route some score (the
    # allocator's last auction does the same for its leftovers; a swarm has no "last")
    serve_all: bool = True

    @property
    def bid_rule(self) -> str:
        """How a group is scored: carried together as the robot serves it on multi-trip
        routes (the bid is what the route earns), the paper's virtual task otherwise."""
        return self.group_bid or ("carry" if self.trips == "multi" else "virtual")


RELAY_MODES = ("auto", "on", "off")
LOSS_TO_RELAY = 0.02  # the share of peers' states seen missing that turns relaying on


@dataclass
class Peer:
    inc: int
    heard: float
    bids: dict = field(default_factory=dict)  # its last state as merged, to skip repeats
    final: dict = field(default_factory=dict)
    processed: float = -math.inf
    _winners: dict[int, int] | None = None

    @property
    def winners(self) -> dict[int, int]:
        """What it last said of the winners (computed when settling asks, not per message)."""
        if self._winners is None:
            self._winners = {j: w for j, (w, _) in self.bids.items()}
        return self._winners


@dataclass
class Commit:
    """Step output: this robot committed to these items; serve them along `route`."""

    items: list[int]
    route: list[RoutePoint]


@dataclass
class SwarmMember:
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
    status: str = BIDDING
    last_change: float = 0.0
    dirty: bool = True  # the state has changed since it was last sent
    rebuild: bool = True  # the view has changed since the bundle was last built
    # peers number their states (the envelope's `seq`): the newest seen per (peer,
    # incarnation), and how many states arrived and how many never did
    state_seq: dict[tuple[int, int], int] = field(default_factory=dict)
    states_heard: int = 0
    states_missed: int = 0
    # items that expired while this robot held the winning bid (never settled in time):
    # item -> its real tasks' ids
    expired_held: dict[int, tuple[int, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        c = self.config
        if c.relay not in RELAY_MODES:
            raise ValueError(f"relay: {c.relay!r} is not one of {', '.join(RELAY_MODES)}")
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
        items = self._group(real) if self.config.algorithm == "gcbha" else real
        self.core.add_items(items)
        self._changed(now)

    def _group(self, real: list[Task]) -> list[Task]:
        """Alg. 3 on one batch: a pure function of the batch, so robots of one process that
        share `groupings` compute it once."""
        key = (tuple(real), self.config.request_group)
        if self.groupings is not None and key in self.groupings:
            return self.groupings[key]
        items = group(real, self.config.request_group, self.distance, None,
                      group_id=lambda ms: GROUP_ID_BASE + min(m.id for m in ms)).groups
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

    def on_state(self, src: int, inc: int, state: ConsensusState, delivered: list[int],
                 now: float, split: list[int] = ()) -> None:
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
        self._gossip(state.stamps, now)
        for t in delivered:
            self.delivered.setdefault(t, src)
        news = [j for j in split if j in self.core.items and j not in self.core.final]
        if news:  # (before merging: the state may bid on their members)
            self._split(news, now)
        if state.winners == peer.bids and state.final == peer.final and self._merged(peer):
            self.core.stamp(src, now)  # a heartbeat repeating what was already merged
            return
        peer.bids, peer.final, peer.processed = state.winners, state.final, now
        peer._winners = None
        if self.dead:
            state = self._without_dead(state)
        change = self.core.receive(state, now)
        if change:
            self._changed(now, announce=bool(change & Change.OWN) or self.relaying())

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
        return relay == "on" or (relay == "auto" and self.loss() > LOSS_TO_RELAY)

    def _without_dead(self, state: ConsensusState) -> ConsensusState:
        """What a peer still credits to a member this robot declared dead is not taken back
        (the peer has not noticed yet); delivered tasks stay with their deliverer."""
        dead = self.dead
        kept = self._delivered_items()
        stamps = state.stamps.copy()
        stamps[[self.core.pos[m] for m in dead if m in self.core.pos]] = -math.inf
        return ConsensusState(
            state.sender,
            {j: v for j, v in state.winners.items() if v[0] not in dead or j in kept},
            stamps,
            {j: w for j, w in state.final.items() if w not in dead or j in kept})

    def _delivered_items(self) -> set[int]:
        return {j for j, item in self.core.items.items()
                if all(t.id in self.delivered for t in item.real_tasks())}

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

    def _gossip(self, stamps: np.ndarray, now: float) -> None:
        """Second-hand evidence of life: a peer's stamp for `m` is when it, or someone it
        heard from, last heard `m`. Declaring a member dead needs silence on every path,
        not on one lossy link (30 % loss made direct-only detection declare live robots
        dead every few time units). Dead members come back only by being heard directly:
        `_detect_dead` reads this for live members alone."""
        np.maximum(self.seen, np.minimum(stamps, now), out=self.seen)

    def heard_of(self, member: int) -> float:
        """When some peer last said it had heard `member` (-inf: never)."""
        return float(self.seen[self.core.pos[member]])

    def on_delivered(self, task_id: int, agent_id: int, now: float) -> None:
        self.delivered.setdefault(task_id, agent_id)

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
        """Detect dead members, bid, and commit when the swarm has settled."""
        self._detect_dead(now)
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
            if (self.core.bundle or unwon) and self.settled(now):
                if unwon:
                    self._split(unwon, now)
                    return None
                return self._commit(now)
        return None

    def _unwon_groups(self) -> list[int]:
        core = self.core
        return [j for j, item in core.items.items()
                if item.members and j not in core.bids and j not in core.final]

    def _split(self, groups: list[int], now: float) -> None:
        """Groups (Alg. 3) that the settled swarm left unwon are auctioned again member by
        member, before anyone commits, as the allocator's later auctions do: nobody would
        ever win them whole. Every robot splits them on the same settled view, and its
        states list what it split, so that a robot that settled on another view (cut off,
        or late) splits them too on hearing it."""
        for j in groups:
            self.split.add(j)
            members = list(self.core.items[j].members)
            self.core.drop_item(j)
            self.core.add_items(members)
        self._changed(now)

    def settled(self, now: float) -> bool:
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

    def _commit(self, now: float) -> Commit:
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
        return Commit(items, route)

    def _detect_dead(self, now: float) -> None:
        limit = self.config.dead_after
        # only members nobody has said they heard lately can be dead: numpy finds those
        # few, then the direct link decides (this runs at every step of every robot)
        for n in np.flatnonzero(now - self.seen > limit).tolist():
            m = self.roster[n].id
            if m == self.id or m in self.dead:
                continue
            peer = self.peers.get(m)
            heard = max(peer.heard if peer is not None else self.started,
                        self.heard_of(m))
            if now - heard > limit:
                self.declare_dead(m, peer.inc if peer is not None else 0, now)

    def token_verdict(self, rid: int, inc: int, lost_at: float) -> str:
        """What this robot can tell of robot `rid` (incarnation `inc`), whose liveliness token
        went at `lost_at`: "moot" (another incarnation by now, or already declared dead),
        "alive" (heard since, directly or second-hand), "dead" (at least half of the other
        live members heard since, and not it), or "unknown" (too few heard: this robot may be
        the one cut off, and only dead-after of silence counts: consistency first)."""
        peer = self.peers.get(rid)
        if peer is None or peer.inc != inc or rid in self.dead:
            return "moot"
        if peer.heard > lost_at or self.heard_of(rid) > lost_at:
            return "alive"
        others = [m for m in self.alive(lost_at) if m != rid]
        heard = sum(1 for m in others if m in self.peers and self.peers[m].heard > lost_at)
        if not others or 2 * heard < len(others):
            return "unknown"
        return "dead"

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

    def believed_dead(self) -> list[tuple[int, int]]:
        return sorted(self.dead.items())
