"""Starting a swarm: the planner service, one actor per robot, the task announcement, the
fault scenario; and the observer that writes the report. Nobody here allocates: the launcher
only announces tasks, injects faults and watches.
"""
from __future__ import annotations

import asyncio
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from gcbha.planner.distance import Exact, make_estimator
from gcbha.scenarios.model import Agent, Instance, Task
from gcbha.transport.base import member_token
from gcbha.transport.memory import MemoryBus
from gcbha.transport.messages import Decoder, Message, Sender

from .actor import RobotActor
from gcbha.agents.allocators import DEFAULT_ESTIMATOR
from gcbha.agents.member import PIECE_ID_BASE, EXECUTING, SwarmConfig, SwarmMember
from gcbha.agents.protocol import bid_winners, task_body
from .report import RobotRecord, RunFacts
from .scenario import Scenario
from gcbha.agents.tasks import decompose


@dataclass
class SwarmOptions:
    swarm: str = "gcbha"
    algorithm: str = "gcbha"
    request_group: float | None = None
    group_bid: str = "virtual"
    estimator: str | None = None
    seed: int = 0
    quiet: float = 1.5
    rebroadcast: float = 1.0
    dead_after: float = 5.0
    time_unit: float = 1.0  # loop seconds per time unit (1 on the virtual clock)
    announce_every: float = 2.0
    time_limit: float | None = None  # default: the last deadline + 10
    swarm_key: str | None = None
    relay: str = "auto"  # see SwarmConfig.relay

    def swarm_config(self, instance: Instance) -> SwarmConfig:
        return SwarmConfig(self.algorithm, self.request_group or instance.params.request_group,
                           self.group_bid, instance.params.lam, instance.params.capacity,
                           self.quiet, self.rebroadcast, self.dead_after, relay=self.relay)


def real_tasks(instance: Instance) -> list[Task]:
    """The pieces robots will auction, with the ids every robot derives alone."""
    if not instance.params.capacity:
        return list(instance.tasks)
    return decompose(instance.tasks, instance.agents,
                     piece_id=lambda t, k: PIECE_ID_BASE * (k + 1) + t.id)


def in_loop_seconds(link: dict, time_unit: float) -> dict:
    """Scenario partitions are given in time units; the bus counts loop seconds (delays are
    given in seconds, or ms, already)."""
    if not link.get("partitions"):
        return link
    parts = [{**p, "start": p["start"] * time_unit, "end": p["end"] * time_unit}
             for p in link["partitions"]]
    return {**link, "partitions": parts}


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
    """Watches deliveries and states on the bus (read-only) to know when the run is over."""

    pieces: dict[int, Task]
    deliveries: dict[int, list[tuple[int, float]]] = field(default_factory=lambda: defaultdict(list))
    status: dict[int, str] = field(default_factory=dict)
    winners: dict[int, dict[int, int]] = field(default_factory=dict)

    def on_message(self, _topic: str, msg: Message) -> None:
        if msg.type == "delivery":
            entry = (msg.body["agent"], float(msg.body["t"]))
            if entry not in self.deliveries[msg.body["task"]]:
                self.deliveries[msg.body["task"]].append(entry)
        elif msg.type == "state" and isinstance(msg.src, int):
            self.status[msg.src] = msg.body["status"]
            self.winners[msg.src] = bid_winners(msg.body)

    def finished(self, now: float, live: set[int]) -> bool:
        """Every task delivered or past its deadline, nobody executing, and the latest states
        of the live robots show the same winners."""
        if any(self.status.get(a) == EXECUTING for a in live):
            return False
        if not all(j in self.deliveries or t.t_end < now for j, t in self.pieces.items()):
            return False
        views = [self.winners.get(a) for a in live]
        return all(v == views[0] for v in views)


@dataclass
class RobotSlot:
    agent: Agent
    inc: int
    actor: RobotActor
    task: asyncio.Task
    endpoint: object
    alive: bool = True
    history: list = field(default_factory=list)  # actors of earlier incarnations


ProgressFn = Callable[[dict], None]


async def run_swarm(instance: Instance, options: SwarmOptions, scenario: Scenario,
                    planner_service, progress: ProgressFn | None = None
                    ) -> tuple[RunFacts, dict]:
    """Run one in-process swarm on the running loop. Returns the facts the report needs, and
    the live objects (`slots`, `bus`, `planner`) for tests and benchmarks that look inside.
    `planner_service(endpoint, clock)` starts the planner on its own bus endpoint (`clock()`:
    the swarm's time in time units)."""
    loop = asyncio.get_running_loop()
    rng = np.random.default_rng(options.seed)
    decoder = Decoder(options.swarm, key=options.swarm_key)
    slots: dict[int, RobotSlot] = {}

    def position(name: str):
        if name.isdigit() and int(name) in slots:
            return slots[int(name)].actor.pos
        return None

    bus = MemoryBus(options.swarm, np.random.default_rng(rng.integers(2**63)),
                    in_loop_seconds(scenario.link, options.time_unit), position=position,
                    decoder=decoder)
    est = make_estimator(options.estimator or DEFAULT_ESTIMATOR.get(options.algorithm, "eq8")
                         if instance.layout is not None else "exact",
                         instance.grid, instance.layout)
    config = options.swarm_config(instance)
    exact = Exact(instance.grid)
    t0 = loop.time()
    wall0 = time.perf_counter()
    pieces = {t.id: t for t in real_tasks(instance)}
    observer = Observer(pieces)
    obs_ep = bus.endpoint("observer")
    for topic in ("state", "delivery"):
        obs_ep.subscribe_messages(topic, observer.on_message)

    def now() -> float:
        return (loop.time() - t0) / options.time_unit

    planner_ep = bus.endpoint("planner")
    planner = planner_service(planner_ep, now)
    announcer = Sender(options.swarm, "observer", 0, options.swarm_key)
    faults: list[dict] = []

    homes = parking(instance)
    groupings: dict = {}  # Alg. 3 once per announcement batch, not once per robot

    def start_robot(agent: Agent, inc: int, now: float) -> None:
        ep = bus.endpoint(str(agent.id))
        ep.declare_member(member_token(agent.id, inc))  # the planner watches who leaves
        member = SwarmMember(agent, instance.agents, est, config, inc=inc, started=now,
                             home=homes[agent.id], groupings=groupings)
        actor = RobotActor(member, ep, Sender(options.swarm, agent.id, inc, options.swarm_key),
                           decoder, options.time_unit, travel=exact)
        task = asyncio.create_task(actor.run(t0), name=f"robot-{agent.id}")
        old = slots.get(agent.id)
        slots[agent.id] = RobotSlot(agent, inc, actor, task, ep,
                                    history=(old.history + [old.actor]) if old else [])

    for a in instance.agents:
        start_robot(a, 0, 0.0)

    async def announce() -> None:
        body = {"tasks": [task_body(t) for t in instance.tasks]}
        while True:
            await obs_ep.publish("tasks", announcer.encode("tasks", body, now()))
            await asyncio.sleep(options.announce_every * options.time_unit)

    events = sorted([(c.at, "crash", c) for c in scenario.crashes]
                    + [(c.at + c.restart_after, "restart", c) for c in scenario.crashes
                       if c.restart_after is not None], key=lambda e: (e[0], e[1]))

    async def inject() -> None:
        for at, kind, crash in events:
            await asyncio.sleep(max(0.0, (at - now()) * options.time_unit))
            for rid in crash.ids:
                slot = slots[rid]
                if kind == "crash" and slot.alive:
                    slot.task.cancel()
                    slot.endpoint.crash()
                    slot.alive = False
                    faults.append({"t": now(), "event": "crash", "robot": rid, "inc": slot.inc})
                elif kind == "restart" and not slot.alive:
                    agent = Agent(rid, slot.actor.pos, slot.agent.capacity, slot.agent.cargo,
                                  slot.agent.speed, slot.agent.size)
                    start_robot(agent, slot.inc + 1, now())
                    faults.append({"t": now(), "event": "restart", "robot": rid,
                                   "inc": slot.inc + 1})

    limit = options.time_limit or max((t.t_end for t in instance.tasks), default=0.0) + 10.0
    background = [asyncio.create_task(announce()), asyncio.create_task(inject())]
    consensus_at = None
    try:
        while now() < limit:
            await asyncio.sleep(options.rebroadcast * options.time_unit)
            live = {i for i, s in slots.items() if s.alive}
            if consensus_at is None and any(slots[i].actor.executed.committed for i in live) \
                    and all(slots[i].actor.member.status == EXECUTING
                            or not slots[i].actor.member.core.bundle for i in live):
                consensus_at = now()
            if progress is not None:
                progress(_progress(now(), slots, observer, bus, len(pieces)))
            if observer.finished(now(), live) and now() > options.quiet * 2:
                break
    finally:
        for b in background:
            b.cancel()
        for s in slots.values():
            s.task.cancel()
        await asyncio.gather(*background, *(s.task for s in slots.values()),
                             return_exceptions=True)
        await planner.close()
    end = now()
    records = [RobotRecord(s.agent, s.alive, [a.executed for a in (*s.history, s.actor)],
                           s.actor.member.views(end) if s.alive else None)
               for _, s in sorted(slots.items())]
    facts = RunFacts(records, dict(observer.deliveries), pieces, est, end,
                     time.perf_counter() - wall0, consensus_at, faults, bus.stats.as_dict(),
                     dict(decoder.dropped))
    return facts, {"slots": slots, "bus": bus, "planner": planner}


def _progress(now: float, slots: dict[int, RobotSlot], observer: Observer, bus: MemoryBus,
              n_pieces: int) -> dict:
    live = [s for s in slots.values() if s.alive]
    return {
        "t": now,
        "robots": len(live),
        "executing": sum(s.actor.member.status == EXECUTING for s in live),
        "committed": sum(len(s.actor.executed.committed) // 2 for s in slots.values()),
        "delivered": len(observer.deliveries),
        "tasks": n_pieces,
        "sent": bus.stats.sent,
        "lost": bus.stats.lost,
    }
