"""The in-process fleet: the memory bus, the planner service and one actor per robot on one
loop (virtual or wall clock). A crash cancels the robot's actor and cuts its endpoint at
once; a restart is a new actor with the next incarnation where the old one stopped."""
from __future__ import annotations

import asyncio
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from gcbha.agents.protocol import LAUNCHER, PLANNER
from gcbha.scenarios.model import Agent, Instance
from gcbha.transport.base import member_token
from gcbha.transport.clock import VirtualTimeLoop
from gcbha.transport.memory import MemoryBus, MemoryEndpoint

from .actor import RobotActor
from .assembly import FleetParts
from .lag import LoopLag, combined, sample
from .options import SwarmOptions, with_credentials
from .report import RobotRecord, RunFacts
from .run import Observer, ProgressFn, Watch, real_tasks, restarted, run
from .scenario import Crash, Scenario, link_faults
from .service import PlannerService, fleet_planner
from .protocol import make_decoder, make_sender


@dataclass
class RobotSlot:
    agent: Agent
    inc: int
    actor: RobotActor
    task: asyncio.Task
    endpoint: MemoryEndpoint
    alive: bool = True
    history: list = field(default_factory=list)  # actors of earlier incarnations


class MemoryFleet:
    """The `Fleet` of robots on this loop (see `run.Fleet`)."""

    def __init__(self, instance: Instance, options: SwarmOptions, scenario: Scenario) -> None:
        options = with_credentials(options, np.random.default_rng([options.seed, 17]))
        self.instance, self.options = instance, options
        self.observer = Observer({t.id: t for t in real_tasks(instance)},
                                 {a.id for a in instance.agents},
                                 options.freshness(self.now))
        self.faults: list[dict] = []
        self.notify: Callable[[str], None] | None = None  # told at once of a robot's death
        self.epoch = 0.0
        self.slots: dict[int, RobotSlot] = {}
        self.decoder = make_decoder(options.swarm, options.swarm_key, options.run)
        rng = np.random.default_rng(options.seed)
        self.parts = FleetParts.of(instance, options, self.decoder,
                                   link_faults(scenario.link, options.time_unit))
        self.bus = MemoryBus(options.swarm, np.random.default_rng(rng.integers(2**63)),
                             self.parts.link, sight=self.parts.sight, decoder=self.decoder)
        self.planner: PlannerService | None = None
        self._announcer = make_sender(options.swarm, LAUNCHER, 0, options.swarm_key,
                                      options.run)
        self._t0 = 0.0
        self._stopped = False
        self._lag: LoopLag | None = None
        self._sampler: asyncio.Task | None = None

    def now(self) -> float:
        return (asyncio.get_running_loop().time() - self._t0) / self.options.time_unit

    async def start(self) -> None:
        o = self.options
        self._t0 = asyncio.get_running_loop().time()
        self._obs = self.bus.endpoint(LAUNCHER)
        for topic in ("state", "delivery", "plan_ack"):
            self._obs.subscribe_messages(topic, self.observer.on_message)
        self.planner = PlannerService(
            fleet_planner(self.instance), self.bus.endpoint(PLANNER),
            make_sender(o.swarm, PLANNER, 0, o.swarm_key, o.run), self.decoder,
            clock=self.now,
            notice_every_s=o.time_unit, time_unit=o.time_unit)
        for a in self.instance.agents:
            self._start_robot(a, 0, 0.0)
        if not isinstance(asyncio.get_running_loop(), VirtualTimeLoop):  # (`--realtime`)
            self._lag = LoopLag.of_swarm(o.time_unit, self.instance.max_speed)
            self._sampler = asyncio.create_task(sample(self._lag))

    def _start_robot(self, agent: Agent, inc: int, now: float) -> None:
        ep = self.bus.endpoint(str(agent.id))
        ep.declare_member(member_token(agent.id, inc))  # the planner watches who leaves
        actor = self.parts.robot(agent, inc, now, ep, self.parts.sender(agent.id, inc))
        task = asyncio.create_task(actor.run(self._t0), name=f"robot-{agent.id}")
        task.add_done_callback(lambda t: self._ended(agent.id, inc, t))
        old = self.slots.get(agent.id)
        self.slots[agent.id] = RobotSlot(agent, inc, actor, task, ep,
                                         history=(old.history + [old.actor]) if old else [])

    def _ended(self, rid: int, inc: int, task: asyncio.Task) -> None:
        """A robot's actor ended: cancelled (a crash, the end of the run), or it died of an
        exception, which is said at once and reported: no robot dies in silence."""
        if task.cancelled() or task.exception() is None:
            return
        exc = task.exception()
        slot = self.slots.get(rid)
        if slot is not None and slot.inc == inc:
            slot.alive = False
            slot.endpoint.crash()
        line = f"robot {rid} died: {type(exc).__name__}: {exc}"
        self.faults.append({"t": self.now(), "event": "died", "robot": rid, "inc": inc,
                            "error": line})
        if self.notify is not None:
            self.notify(line)

    async def publish(self, type: str, body: dict) -> None:
        await self._obs.publish(type, self._announcer.encode(type, body, self.now()))

    def live(self, now: float) -> set[int]:
        return {i for i, s in self.slots.items() if s.alive}

    def crash(self, crash: Crash, now: float) -> tuple[int, ...]:
        down = []
        for rid in crash.ids:
            slot = self.slots[rid]
            if slot.alive:
                slot.task.cancel()
                slot.endpoint.crash()
                slot.alive = False
                down.append(rid)
                self.faults.append({"t": now, "event": "crash", "robot": rid, "inc": slot.inc})
        return tuple(down)

    def restart(self, robots: tuple[int, ...], now: float) -> None:
        for rid in robots:
            slot = self.slots[rid]
            if not slot.alive:
                self._start_robot(restarted(slot.agent, slot.actor.pos), slot.inc + 1, now)
                self.faults.append({"t": now, "event": "restart", "robot": rid,
                                    "inc": slot.inc + 1})

    def tick(self, now: float, progress: dict) -> None:
        progress.update(sent=self.bus.stats.sent, lost=self.bus.stats.lost)

    def consensus(self, wall_s: float) -> None:
        pass

    async def stop(self, hurry: asyncio.Event | None = None) -> None:
        if self._stopped:
            return
        self._stopped = True
        if self._sampler is not None:
            self._sampler.cancel()
        for s in self.slots.values():
            s.task.cancel()
        await asyncio.gather(*(s.task for s in self.slots.values()), return_exceptions=True)
        if self.planner is not None:
            await self.planner.close()

    def records(self, end: float, live: set[int]) -> list[RobotRecord]:
        return [RobotRecord(s.agent, s.alive, [a.executed for a in (*s.history, s.actor)],
                            s.actor.member.views(end) if s.alive else None)
                for _, s in sorted(self.slots.items())]

    def counters(self) -> tuple[dict[str, int], dict[str, int]]:
        dropped = Counter(self.decoder.dropped)
        for s in self.slots.values():
            for actor in (*s.history, s.actor):
                dropped.update(actor.fresh.dropped)
        dropped.update(self.observer.fresh.dropped)
        return self.bus.stats.as_dict(), dict(dropped)

    def loop_lag(self) -> dict | None:
        """On the wall clock only: on the virtual clock time waits for the loop (and a
        sampler's timers would reorder the robots' events)."""
        return combined([self._lag.as_list()]) if self._lag is not None else None

    def extra(self) -> dict:
        return {"slots": self.slots, "bus": self.bus, "planner": self.planner}


async def run_inprocess(instance: Instance, options: SwarmOptions, scenario: Scenario,
                        progress: ProgressFn | None = None,
                        notify: Callable[[str], None] | None = None,
                        watch: Watch | None = None) -> tuple[RunFacts, dict]:
    """One in-process swarm on the running loop (`run` with a `MemoryFleet`)."""
    fleet = MemoryFleet(instance, options, scenario)
    return await run(instance, fleet.options, scenario, fleet, progress, notify, watch)
