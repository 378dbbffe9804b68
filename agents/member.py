"""The swarm protocol of one robot, sans-IO: settling without a coordinator, final tasks,
dead members and incarnations (ARCHITECTURE.md, "Sans-IO cores, thin shells").

`SwarmMember` wraps the auction core and composes the robot's liveness, items, doubles,
settling and committed trips (`TripQueue`); it takes peers' states in by `StateIntake`
(agents/member_states.py). The asyncio actor feeds it messages and the time and carries out
what `step(now)` and `speak(now)` return; nothing here knows about asyncio or a transport.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from gcbha.planner.distance import Estimator
from gcbha.scenarios.model import Agent, Task
from gcbha.transport.messages import Message

from .core import AuctionCore, ConsensusState
from .doubles import Doubles
from .items import Items, Reach
from .liveness import Liveness, Peer, Verdict
from .member_effects import Commit, Speak, Step
from .member_states import StateIntake
from .protocol import state_body
from .score import Scorer, Stop
from .settling import Settling
from .options import Settle, Trips
from .swarm_config import SwarmConfig
from .tasks import RoutePoint, unpack_and_sort
from .trip_queue import Layout, TripQueue

BIDDING, EXECUTING = "bidding", "executing"


@dataclass
class SwarmMember(StateIntake):
    """One robot's side of the swarm protocol around its auction core: its evidence of life
    (`liveness`), what it auctions (`items`), the pieces it committed and the doubles among
    them (`doubles`), and when to commit, speak and step. Inputs are the `on_*` methods and
    the drive's reports (`reached`, `trip_done`, `expect`, `hand_back`); outputs are what
    `step`, `speak` and `message` return."""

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
    liveness: Liveness = field(init=False)
    items: Items = field(init=False)
    doubles: Doubles = field(init=False)
    settling: Settling = field(init=False)
    delivered: dict[int, int] = field(default_factory=dict)  # real task -> deliverer
    status: str = BIDDING
    _last_change: float = 0.0  # when the view last changed (the quiet period's start)
    _dirty: bool = True  # the state has changed since it was last sent
    _to_relay: bool = False  # adopted news to relay (`relaying`), sent at most every relay gap
    _rebuild: bool = True  # the view has changed since the bundle was last built
    _last_sent: float = -math.inf
    _last_body: dict[int, tuple] = field(default_factory=dict)  # per sender, to spot repeats
    # multi-trip routes: the committed trips, under way and not begun, laid out for the drive
    trips: TripQueue = field(init=False)
    _inbox: list[tuple[Message, float]] = field(default_factory=list)  # states to merge, and
    # when each arrived (`_flush`)

    def __post_init__(self) -> None:
        c = self.config
        if self.home is None:
            self.home = self.agent.pos
        if self.home != self.agent.pos:
            self.status = EXECUTING  # the actor takes it home before it bids
        fleet = [a.id for a in self.roster]
        self.core = AuctionCore(self.agent, Scorer(self.agent, self.distance, c.lam, c.bid_rule),
                                Stop(self.agent.pos, self.started), capacity=c.capacity,
                                fleet=fleet, trips=c.trips, reach=self.reach)
        self.liveness = Liveness(self.agent.id, fleet, c, self.started)
        self.items = Items(self.core, c, self.roster, self.distance, self.groupings, self.reach)
        self.doubles = Doubles(self.agent.id, self.core, self.items.item, self.liveness.peers)
        self.settling = Settling(self.core, self.liveness, c.quiet)
        self._last_change = self.started
        self.trips = TripQueue(self.agent, self.core, self.doubles, self.distance, self.core.start)

    @property
    def id(self) -> int:
        return self.agent.id

    # --- inputs -----------------------------------------------------------------------------
    def on_tasks(self, tasks: list[Task], now: float) -> None:
        """An announcement batch (orders re-announced are ignored)."""
        self._flush()
        if self.items.on_tasks(tasks):
            self._changed(now)

    def _delivered_items(self) -> set[int]:
        return {j for j, item in self.items.known()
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
            self.doubles.mine.discard(task_id)
        for j, item in self.items.known():
            real = item.real_tasks()
            if self.core.final.get(j) != agent and any(t.id == task_id for t in real) \
                    and all(self.delivered.get(t.id) == agent for t in real):
                self.core.credit(j, agent)
                self._changed(now)

    def _merged(self, peer: Peer) -> bool:
        """What `peer` last said was merged into the view as it still is (the view has not
        changed since, nor waits for a rebuild): the same state again changes nothing."""
        return not self._rebuild and self._last_change <= peer.processed

    def on_delivered(self, task_id: int, agent_id: int, now: float) -> None:
        """A delivery report (its deliverer's own)."""
        self._flush()
        self._credit(task_id, agent_id, now)

    def wants_step(self) -> bool:
        """Whether the view changed since the last step or the state waits to be sent: the
        shell steps at once rather than at the next heartbeat."""
        self._flush()
        return self._rebuild or self._dirty

    def speak_soon(self) -> None:
        """Send the state at the next step (a peer rejoined: it catches up at once)."""
        self._dirty = True

    def reached(self, task_id: int, kind: str, now: float) -> None:
        """This robot reached a point of its route: a pickup puts the piece in its hands
        (its states say so, `doubles.py`), a delivery takes it out and credits it."""
        self._flush()
        if kind == "pickup":
            self.doubles.carrying.add(task_id)
            self._laid_out(self.trips.picked_up(task_id, now), now)  # (a trip under way)
        elif kind == "delivery":
            self.doubles.carrying.discard(task_id)
            self._credit(task_id, self.id, now)
            free = self.trips.delivered(task_id, now)
            if free is not None:  # the trip under way is over
                self.expect(free, now)

    def trip_done(self, pos: tuple[int, int], now: float) -> None:
        """Back to bidding from where and when the last delivery happened."""
        self._flush()
        if self.config.trips == Trips.MULTI:  # it bid on while it drove: keep what still fits
            self.status = BIDDING
            self.trips.clear()
            self.expect(Stop(pos, now), now)
            self._changed(now)
            return
        self.core.bundle, self.core.path = [], []
        self.core.start = Stop(pos, now)
        self.status = BIDDING
        self._changed(now)

    def expect(self, free: Stop, now: float) -> None:
        """The trip under way is now expected to end at `free` (by the planner's real paths
        where the robot has them; with none under way, the robot is free there): bidding
        goes on from there, among the committed trips not yet begun (`TripQueue.lay_out`),
        and a bundle that no longer fits on time is given up at once, while others can still
        take it."""
        self._flush()
        self._laid_out(self.trips.expect(free), now)

    def expect_route(self, points: list[RoutePoint], now: float) -> None:
        """When the drive now expects to reach each point it has still to reach: the trip
        under way ends at the last of them that is no committed trip not yet begun."""
        free = self.trips.route_end(points)
        if free is not None:
            self.expect(free, now)

    def _laid_out(self, layout: Layout | None, now: float) -> None:
        """The committed trips were laid out again: a moved start rebuilds the bundle, a
        released bundle changes the view."""
        if layout is None:
            return
        if layout.moved:
            self._rebuild = True
        if layout.released:
            self._changed(now)

    def _pieces_gone(self, now: float) -> None:
        """Committed pieces left this robot (handed back, or kept by another robot): a trip
        under way with none left is over, and the trips not begun are laid out again."""
        self._laid_out(self.trips.pieces_gone(), now)

    def at(self, pos: tuple[int, int], now: float) -> None:
        """Where the robot stands now. With no trip under way and a committed one ahead (it
        drives to a pickup), bidding goes on from here, so that a new order can still go in
        before that pickup; it is told again once the robot moved, or a time unit passed."""
        free = self.trips.driving_from(pos, now)
        if free is not None:
            self.expect(free, now)

    def hand_back(self, late: list[Task], now: float) -> None:
        """Pieces of its committed route this robot would deliver after their deadline (by
        its planner's real paths) go back to the auction while another robot can still make
        them, each as a new item; it never bids on them itself. Its states list them, so
        that every robot auctions them too."""
        self._flush()
        for piece in late:
            self.doubles.mine.discard(piece.id)
        self._pieces_gone(now)
        if self.items.auction_handed(self.items.handed_ids(late, self.id), self.delivered):
            self._changed(now)

    def declare_dead(self, member: int, inc: int, now: float) -> None:
        """`member` (incarnation `inc`) is dead: what it held is released and re-auctioned.
        Silence (`step`) or a transport's membership watch (a withdrawn liveliness token)
        decides it."""
        self._flush()
        self.liveness.dead[member] = inc
        self._forget(member)
        self._changed(now)

    def token_verdict(self, rid: int, inc: int, lost_at: float) -> Verdict:
        self._flush()
        return self.liveness.token_verdict(rid, inc, lost_at)

    def peer(self, member: int) -> Peer | None:
        """What this robot knows of `member` (None: never heard)."""
        self._flush()
        return self.liveness.peers.get(member)

    def _forget(self, member: int) -> None:
        self.core.forget(member, self._delivered_items())

    # --- decisions --------------------------------------------------------------------------
    def alive(self) -> list[int]:
        return self.liveness.alive()

    def step(self, now: float) -> Step:
        """Detect dead members, give up pieces another robot keeps, bid, and commit when
        the swarm has settled."""
        self._flush()
        for member, inc in self.liveness.silent(now):
            self.declare_dead(member, inc, now)
        give_up = self.doubles.give_ups(self.delivered)
        if give_up:
            self._pieces_gone(now)
        rebuild, self._rebuild = self._rebuild, False
        if self.status == BIDDING or self.config.trips == Trips.MULTI:
            if self.items.drop_expired(now, self.id):
                self._changed(now)
                self._rebuild = rebuild = True
            if rebuild:  # only a changed view can change the bundle
                if self.core.build_bundle(now):
                    self._changed(now)
                    self._rebuild = False
            unwon = self.items.unwon_groups()
            if unwon and self.view_settled(now):  # (what the swarm as a whole left unwon)
                self._split(unwon, now)
                return Step(None, give_up)
            settled = self.settled(now) if self.core.bundle else 0
            if settled:
                return Step(self._commit(now, settled), give_up)
        return Step(None, give_up)

    def speak(self, now: float) -> Speak:
        """Whether the state goes out now: on change, when adopted news is due to be relayed
        (at most every relay gap), or as the heartbeat, which slows to a third of dead-after
        once nothing has changed for twice the quiet period (a settled robot only needs to
        show it is alive); and when to step again absent news."""
        self._flush()
        cfg = self.config
        period = cfg.rebroadcast
        calm = now - self._last_change > 2 * cfg.quiet
        beat = max(period, cfg.dead_after / 3) if calm else period
        relay = self._to_relay and now - self._last_sent >= cfg.relay_gap
        send = self._dirty or relay or now - self._last_sent >= beat
        if send:
            self._dirty = self._to_relay = False
            self._last_sent = now
        step_in = period
        if self._to_relay:  # (wake when the relay is due)
            step_in = min(step_in, self._last_sent + cfg.relay_gap - now)
        return Speak(send, step_in)

    def settled(self, now: float) -> int:
        """How many items at the head of its bundle this robot may commit now
        (`SwarmConfig.settle`): the whole bundle once the view has settled, or the head that
        has settled on its own."""
        if self.config.settle == Settle.BUNDLE:
            return self.settling.head(now)
        return len(self.core.bundle) if self.view_settled(now) else 0

    def view_settled(self, now: float) -> bool:
        return self.settling.view(now, self._last_change)

    def _split(self, groups: list[int], now: float) -> None:
        self.items.split_groups_up(groups)
        self._changed(now)

    def _commit(self, now: float, head: int) -> Commit:
        """Commit the bundle's first `head` items; the rest go back to the auction (their
        bids assumed a path that is not committed)."""
        self.core.release(head)
        if self.config.trips == Trips.MULTI:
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
        self.doubles.mine.update(p.task.id for p in route)
        return Commit(items, route)

    def _commit_route(self, now: float) -> Commit:
        """Multi-trip: the bundle's items, each one trip, join the committed trips not yet
        begun (`TripQueue.commit`)."""
        commit, layout = self.trips.commit(self.delivered)
        self._laid_out(layout, now)
        self.status = EXECUTING
        self._changed(now)
        return commit

    def _changed(self, now: float, announce: bool = True) -> None:
        """The view changed: rebuild the bundle, restart the quiet period, and (`announce`)
        send the state at once rather than with the next heartbeat."""
        self._last_change = now
        self._dirty |= announce
        self._rebuild = True

    # --- outputs ----------------------------------------------------------------------------
    def state(self) -> ConsensusState:
        self._flush()
        return self.core.outbox()

    def views(self, now: float | None = None) -> dict[int, int]:
        """Winners as this robot sees them; with `now`, of the items still in the auction
        then (an expired item leaves every view at the robot's next step: reading the views
        at the same time keeps one robot's late step from looking like a disagreement)."""
        self._flush()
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
        dead = self.liveness.dead
        return [(t, a) for t, a in self.delivered.items() if a in dead]

    def believed_dead(self) -> list[tuple[int, int]]:
        return sorted(self.liveness.dead.items())

    def message(self) -> dict:
        """The body of this robot's state message (`protocol.State`)."""
        items = self.items
        return state_body(self.state(), self.deliveries(), self.believed_dead(), self.status,
                          sorted(items.split), sorted(items.handed), self.relayed(),
                          self.doubles.carrying)
