"""One swarm run, whatever the fleet: `run(instance, options, scenario, fleet)` starts the
fleet, announces the orders, injects the scenario's robot faults, watches the bus with the
`Observer` until every piece is accounted for (or the time limit), and gathers the facts of
the report. Nobody here allocates. The fleet is a backend (`Fleet`): robots on one loop
(`memory_fleet.MemoryFleet`) or OS processes over Zenoh (`zenoh_fleet.ZenohFleet`).
"""
from __future__ import annotations

import asyncio
import math
import time
from collections import Counter, defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from gcbha.agents.member import EXECUTING
from gcbha.agents.pieces import PIECE_ID_BASE, pieces
from gcbha.agents.protocol import BID_ROW, row_winners, task_body
from gcbha.agents.table import NONE
from gcbha.scenarios.model import Agent, Instance, Task
from gcbha.transport.freshness import Freshness
from gcbha.transport.messages import Message

from .arrivals import next_release, released
from .interrupt import Interrupt
from .options import SwarmOptions
from .report import RobotRecord, RunFacts
from .scenario import Crash, Scenario

ProgressFn = Callable[[dict], None]
Tap = Callable[[Message], None]


class Watch(Protocol):
    """Someone who watches the run as it goes (the web view, `gcbha.web`): every message the
    observer accepts, and each watch period's progress line with the live robots, the time
    of first consensus and the fleet (to read its counters, on the run's loop). It must
    return at once: the run waits for nobody."""

    def on_message(self, msg: Message) -> None: ...

    def on_tick(self, now: float, line: dict, live: set[int],
                consensus_at: float | None, fleet: Fleet) -> None: ...


MAX_PIECES = 1000  # pieces of one order: beyond, its request is nonsense for this fleet
MAX_ROBOT_ID = 1 << 31


def check_instance(instance: Instance, source: str = "instance") -> None:
    """What the swarm needs of an instance besides its format, checked before any robot
    starts (one line naming the field): robot and task ids in the range piece and group ids
    leave them, positive finite capacities and speeds, and orders of a bounded number of
    pieces."""
    if not instance.agents:
        raise ValueError(f"{source}: agents: the swarm needs at least one robot")
    for n, a in enumerate(instance.agents):
        if type(a.id) is not int or not 0 <= a.id < MAX_ROBOT_ID:
            raise ValueError(f"{source}: agents[{n}].id: {a.id!r} is not in 0..{MAX_ROBOT_ID - 1}")
        if not (math.isfinite(a.capacity) and a.capacity > 0):
            raise ValueError(f"{source}: agents[{n}].capacity: {a.capacity!r} is not positive")
        if not (type(a.speed) is int and 1 <= a.speed <= 1000):
            raise ValueError(f"{source}: agents[{n}].speed: {a.speed!r} is not in 1..1000")
    smallest = min(a.capacity for a in instance.agents)
    for n, t in enumerate(instance.tasks):
        if type(t.id) is not int or not 0 <= t.id < PIECE_ID_BASE:
            raise ValueError(f"{source}: tasks[{n}].id: {t.id!r} is not in 0..{PIECE_ID_BASE - 1}")
        if not (math.isfinite(t.request) and t.request > 0) \
                or t.request / smallest > MAX_PIECES:
            raise ValueError(f"{source}: tasks[{n}].request: {t.request!r} is not positive or "
                             f"needs more than {MAX_PIECES} pieces of the smallest capacity")


def real_tasks(instance: Instance) -> list[Task]:
    """The pieces robots will auction, with the ids every robot derives alone."""
    return pieces(list(instance.tasks), instance.agents, instance.params.capacity)


def parking(instance: Instance) -> dict[int, tuple[int, int]]:
    """Each robot's home between trips: its start, unless that covers a pickup or station
    (a robot parked there would block the task forever); then a parking slot in the side
    strips. Derived from the roster alone, so every process assigns the same."""
    lay = instance.layout
    if lay is None:
        return {a.id: a.pos for a in instance.agents}
    targets = set(lay.pickup_cells()) | set(lay.endpoint_cells())
    fleet = sorted(instance.agents, key=lambda a: a.id)
    slots = iter(lay.parking_cells(max(a.size for a in fleet)))
    homes = {}
    for a in fleet:
        cover = {(a.pos[0] + dx, a.pos[1] + dy) for dx in range(a.size) for dy in range(a.size)}
        homes[a.id] = next(slots, a.pos) if cover & targets else a.pos
    return homes


@dataclass
class Observer:
    """Watches deliveries and states on the bus (read-only): when the run is over, and when
    the swarm first reached consensus. Per state it keeps what those two questions need of
    the robot's latest view, each recomputed only when the state's part of it changed (a
    settled robot's heartbeat repeats its bytes), so that a watch period costs one look per
    robot, not one per item of every robot's view."""

    pieces: dict[int, Task]
    robots: set[int] = field(default_factory=set)  # the fleet
    fresh: Freshness = field(default_factory=Freshness)
    deliveries: dict[int, list[tuple[int, float]]] = field(
        default_factory=lambda: defaultdict(list))
    rejected: Counter = field(default_factory=Counter)  # what it did not believe, by reason
    status: dict[int, str] = field(default_factory=dict)
    heard: dict[int, float] = field(default_factory=dict)  # robot -> its latest state's time
    # robot -> the members its latest state says it believes dead
    believes_dead: dict[int, set[int]] = field(default_factory=dict)
    committed: dict[int, bool] = field(default_factory=dict)  # robot -> has committed a task
    committed_items: set[int] = field(default_factory=set)
    states: int = 0  # robot states seen
    declared_dead: set[tuple[int, int, int]] = field(default_factory=set)  # (by, robot, inc)
    taps: list[Tap] = field(default_factory=list)  # told of every message accepted (`Watch`)
    # robot -> its latest state's packed bid rows, the winners they name (a canonical key:
    # equal keys, equal task -> winner maps) and whether it names itself the winner of any
    _bids: dict[int, bytes] = field(default_factory=dict)
    _winners: dict[int, bytes] = field(default_factory=dict)
    _wins: dict[int, bool] = field(default_factory=dict)
    # robot -> its latest state's final items as received, and as a set of (item, winner)
    _committed: dict[int, list] = field(default_factory=dict)
    _finals: dict[int, frozenset[tuple[int, int]]] = field(default_factory=dict)

    def on_message(self, _topic: str, msg: Message) -> None:
        if not self.fresh.accept(msg):
            return
        if msg.src not in self.robots:
            self.rejected[f"{msg.type} from outside the fleet"] += 1
            return
        for tap in self.taps:  # (a plan_ack is only for them)
            tap(msg)
        if msg.type == "delivery":
            if msg.body.agent != msg.src:
                self.rejected["delivery claimed for another robot"] += 1
                return
            if msg.body.task not in self.pieces:
                self.rejected["delivery of an unknown piece"] += 1
                return
            entry = (msg.body.agent, float(msg.body.t))
            if entry not in self.deliveries[msg.body.task]:
                self.deliveries[msg.body.task].append(entry)
        elif msg.type == "state":
            b, src = msg.body, msg.src
            self.states += 1
            self.status[src] = b.status
            self.heard[src] = max(self.heard.get(src, -math.inf), msg.sent_at)
            for m, inc in b.dead:
                self.declared_dead.add((src, m, inc))
            self.believes_dead[src] = {m for m, _ in b.dead}
            bids = b.bids
            if self._bids.get(src) != bids:
                self._bids[src] = bids
                self._winners[src], self._wins[src] = winners_key(src, bids)
            committed = b.committed
            if self._committed.get(src) != committed:
                self._committed[src] = committed
                self._finals[src] = frozenset(dict(committed).items())
                mine = [j for j, w in committed if w == src]
                self.committed_items.update(mine)
                if mine:
                    self.committed[src] = True

    def winners(self, robot: int) -> dict[int, int]:
        """Item -> winner in the robot's latest state seen (empty: none seen)."""
        bids = self._bids.get(robot)
        return {} if bids is None else row_winners(bids)

    def silent_for(self, robot: int, now: float) -> float:
        """How long no state of `robot` has been seen (time units; inf: never)."""
        return now - self.heard.get(robot, -math.inf)

    def first_consensus(self, live: set[int]) -> bool:
        """Some live robot committed, and every live robot has committed or wins nothing
        (seen from the bus: at most one rebroadcast period late)."""
        return any(self.committed.get(a) for a in live) and all(
            self.committed.get(a) or not self._wins.get(a, True) for a in live)

    def finished(self, now: float, live: set[int]) -> bool:
        """Every task delivered or past its deadline, nobody executing, and the latest states
        of the live robots show the same winners, and the same of them final: a robot that
        has not heard of a commitment yet drops the item when its deadline passes, and its
        view at the end would leave out what the others show."""
        if any(self.status.get(a) == EXECUTING for a in live):
            return False
        if not all(j in self.deliveries or t.t_end < now for j, t in self.pieces.items()):
            return False
        return len({(self._winners.get(a), self._finals.get(a)) for a in live}) <= 1


def winners_key(robot: int, bids: bytes) -> tuple[bytes, bool]:
    """Of a state's packed bid rows: a key that two states share exactly when they name the
    same winner of the same items (`row_winners` equal; of an item listed twice the last row
    counts, as there), and whether `robot` wins any of them."""
    rows = np.frombuffer(bids, dtype=BID_ROW)
    rows = rows[rows["winner"] != NONE]
    task, winner = rows["task"][::-1], rows["winner"][::-1]
    task, first = np.unique(task, return_index=True)  # (reversed: the last row of each)
    pairs = np.stack([task.astype(np.int64), winner[first].astype(np.int64)])
    return pairs.tobytes(), bool((pairs[1] == robot).any())


class Fleet(Protocol):
    """A fleet backend: it brings the planner and robots up, publishes what `run` announces,
    crashes and restarts robots, and reports what they executed."""

    observer: Observer
    faults: list[dict]  # crashes, restarts, deaths (`died`, `exited`), as they happen
    notify: Callable[[str], None] | None  # told at once of a death
    epoch: float  # the Unix time of time zero (processes that join late set their clocks by it)
    interrupt: Interrupt  # the run's signals (set by `run` before `start`)

    async def start(self) -> None:
        """Planner and robots up and subscribed, the observer watching; fixes time zero."""

    def now(self) -> float:
        """The swarm's time (time units since time zero)."""

    async def publish(self, type: str, body: dict) -> None:
        """Publish a control message of the launcher (`start`, `tasks`)."""

    def live(self, now: float) -> set[int]:
        """Robots alive now (a fleet reports a robot that died on its own in `faults`)."""

    def crash(self, crash: Crash, now: float) -> tuple[int, ...]:
        """Kill the crash's robots; return every robot that went down with them."""

    def restart(self, robots: tuple[int, ...], now: float) -> None:
        """Bring robots back under their next incarnation, where they died."""

    def tick(self, now: float, progress: dict) -> None:
        """Once per watch period: fill in the fleet's counters of `progress`."""

    def consensus(self, wall_s: float) -> None:
        """The swarm reached its first consensus now."""

    async def stop(self, hurry: asyncio.Event | None = None) -> None:
        """Stop every robot and the planner, in order, sooner once `hurry` is set
        (idempotent, also after a failed start)."""

    def records(self, end: float, live: set[int]) -> list[RobotRecord]: ...

    def counters(self) -> tuple[dict[str, int], dict[str, int]]:
        """Message counters, and messages dropped by reason."""

    def loop_lag(self) -> dict | None:
        """How late the robots' event loops woke (`lag.combined`); None on the virtual
        clock, where time waits for the loop."""

    def extra(self) -> dict[str, Any]:
        """What tests and benches look inside."""


async def run(instance: Instance, options: SwarmOptions, scenario: Scenario, fleet: Fleet,
              progress: ProgressFn | None = None,
              notify: Callable[[str], None] | None = None,
              watch: Watch | None = None) -> tuple[RunFacts, dict]:
    """Run one swarm on the running loop. Returns the facts the report needs, and the
    fleet's `extra()`. `notify(line)` hears at once of a robot or the planner that died, and
    of a signal that stops the run (`interrupt.Interrupt`: the facts then say which);
    `watch` sees what the observer sees, as it comes."""
    check_instance(instance)
    est = options.distance(instance)
    fleet.notify = notify
    fleet.interrupt = interrupt = Interrupt(notify)
    observer = fleet.observer
    ids = [a.id for a in instance.agents]
    live: set[int] = set(ids)
    consensus_at = None
    releases: dict[int, float] = {}  # order -> when it was first announced
    background: list[asyncio.Task] = []
    if watch is not None:
        observer.taps.append(watch.on_message)
    interrupt.install()
    try:
        await fleet.start()
        wall0 = time.perf_counter()
        background = [asyncio.create_task(_announce(instance, options, fleet, releases)),
                      asyncio.create_task(_inject(scenario, fleet, options.time_unit))]
        limit = options.limit(instance)
        while fleet.now() < limit and not interrupt.asked.is_set():
            await interrupt.pause(options.rebroadcast * options.time_unit)
            now = fleet.now()
            live = fleet.live(now)
            if consensus_at is None and observer.first_consensus(live):
                consensus_at = now
                fleet.consensus(time.perf_counter() - wall0)
            line = {"t": now, "robots": len(live), "tasks": len(observer.pieces),
                    "executing": sum(observer.status.get(a) == EXECUTING for a in live),
                    "delivered": len(observer.deliveries),
                    "committed": len(observer.committed_items)}
            fleet.tick(now, line)
            if progress is not None:
                progress(line)
            if watch is not None:
                watch.on_tick(now, line, live, consensus_at, fleet)
            if observer.finished(now, live) and now > options.quiet * 2:
                break
        if interrupt.signal is not None:
            fleet.faults.append({"t": fleet.now(), "event": "interrupted",
                                 "signal": interrupt.name})
        end, wall_s = fleet.now(), time.perf_counter() - wall0
    finally:
        try:
            for b in background:
                b.cancel()
            await asyncio.gather(*background, return_exceptions=True)
            await fleet.stop(interrupt.hurry)
        finally:
            interrupt.remove()
    transport, dropped = fleet.counters()
    facts = RunFacts(fleet.records(end, live), dict(observer.deliveries), observer.pieces, est,
                     end, wall_s, consensus_at, fleet.faults, transport, dropped,
                     dict(observer.rejected), releases, options.online, fleet.loop_lag(),
                     {r: sorted(d) for r, d in observer.believes_dead.items()},
                     interrupt.name, str(scenario.link.get("radio", "full")))
    return facts, fleet.extra()


async def _announce(instance: Instance, options: SwarmOptions, fleet: Fleet,
                    releases: dict[int, float]) -> None:
    """The orders released so far (online: from their release times; else all of them),
    and the swarm's time zero for processes that join late, re-sent every `announce_every`
    and at each release (announcements are idempotent: robots keep what they know). Online,
    an order past its deadline is no longer re-sent: a lifelong run's announcement would
    grow without bound, and nobody bids on it any more. `releases` records when each order
    was first announced."""
    bodies: dict[int, tuple[float, dict]] = {}  # order -> (deadline, body)
    while True:
        now = fleet.now()
        for t in released(instance.tasks, now, options.online):
            if t.id not in bodies:
                bodies[t.id] = (t.t_end, task_body(t))
                releases[t.id] = max(0.0, now)
        await fleet.publish("start", {"epoch": fleet.epoch})
        out = [b for end, b in bodies.values() if not options.online or end >= now]
        if out:
            await fleet.publish("tasks", {"tasks": out})
        wait = options.announce_every
        nxt = next_release(instance.tasks, now) if options.online else None
        if nxt is not None:
            wait = min(wait, nxt - fleet.now())
        await asyncio.sleep(max(0.0, wait) * options.time_unit)


async def _inject(scenario: Scenario, fleet: Fleet, time_unit: float) -> None:
    """The scenario's crashes and restarts, each at its time (time units)."""
    events = sorted([(c.at, 0, n, c) for n, c in enumerate(scenario.crashes)]
                    + [(c.at + c.restart_after, 1, n, c) for n, c in enumerate(scenario.crashes)
                       if c.restart_after is not None], key=lambda e: e[:3])
    down: dict[int, tuple[int, ...]] = {}  # crash -> the robots it took down
    for at, restart, n, crash in events:
        await asyncio.sleep(max(0.0, (at - fleet.now()) * time_unit))
        if restart:
            fleet.restart(down.get(n, ()), fleet.now())
        else:
            down[n] = fleet.crash(crash, fleet.now())


def restarted(agent: Agent, pos: tuple[int, int]) -> Agent:
    """A robot back under a new incarnation, standing where it died."""
    return Agent(agent.id, pos, agent.capacity, agent.cargo, agent.speed, agent.size)
