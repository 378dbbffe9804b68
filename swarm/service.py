"""The planner service: the asyncio shell that answers robots' `plan_request`s on `plan`.

The planning is `LegPlanner` (planner/legs.py), the same sans-IO core lifelong planning uses: every
robot's planned path stays reserved and its end cell held until it asks again; a request says
where the robot stands and since when, and that is what gets reserved before its next leg is
planned (a robot that stopped early, or never got an earlier reply, is not left reserved on a
path it does not follow). The shell adds what only a transport needs: decoding, replies, and
dropping a robot's stale requests (one older than a request of it already served, e.g. a
delayed duplicate or a request it gave up on and re-sent), which would otherwise release the
path the robot is following, and the robots' `plan_ack`: until a robot has its path it may
still stand where it asked from (a lost reply), and that cell stays held.

With a clock, it also watches the robots' membership (`<id>.<inc>`, transport/base.py): a
robot that leaves (its process died, or its link is cut) stops wherever it is, which its plan
tells within the time its departure may have taken to be seen (a time unit, or the transport's
`departure_lag` if longer: the whole stretch is held). `LegPlanner.halt` holds that body for good, and the robots whose
reserved paths cross it are sent `replan` until each has asked for a new path. Nothing is
released on a bare departure: a robot that is only cut off still drives its plan. The same
robot back (a healed link) lifts the hold; its next request, or its restart's, replaces it.
"""
from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable
from typing import Any

from gcbha.agents.protocol import PLANNER
from gcbha.planner.legs import Leg, LegPlanner, footprint_zone
from gcbha.planner.world import World
from gcbha.scenarios.formats import load_instance
from gcbha.scenarios.model import Instance
from gcbha.transport.base import TransportError, parse_token

from .process import (Control, ProcessConfig, StopSignals, close_session,
                      open_session)
from .protocol import make_decoder, make_sender

__all__ = ["Leg", "LegPlanner", "PlannerService", "fleet_planner", "run_planner"]

NOTICES = 20  # times a `replan` is sent to a robot that does not ask again (then given up)


def fleet_planner(instance: Instance) -> LegPlanner:
    """The service's leg planner for an instance: no leg ends where a robot of the fleet
    would stand over a pickup or delivery station (it goes on to a siding)."""
    world = World(instance.grid)
    stations = {world.flat(c) for t in instance.tasks for c in (t.pickup, t.delivery)}
    zone = footprint_zone(world, stations, [a.size for a in instance.agents])
    return LegPlanner(world, instance.agents, keep_clear=zone)


class PlannerService:
    """Answers `plan_request` messages on the `plan` topic of a transport. With `clock` (the
    swarm's time, in time units, or None before it starts) it holds departed robots' bodies
    and sends `replan` every `notice_every_s` loop seconds to the robots crossing them."""

    def __init__(self, planner: LegPlanner, transport, sender, decoder, *,
                 clock: Callable[[], float | None] | None = None,
                 notice_every_s: float = 1.0, time_unit: float = 1.0) -> None:
        self.planner = planner
        self.time_unit = time_unit  # loop seconds per time unit
        self.transport = transport
        self.sender = sender
        self.decoder = decoder
        self.clock = clock
        self.notice_every_s = notice_every_s
        self.stale = 0
        self.refused = 0  # requests not from the robot they name
        self.halts = 0
        self.notices = 0  # `replan` messages sent
        self._latest: dict[int, tuple[int, int]] = {}  # robot -> (incarnation, seq) served
        self._halted: dict[int, int] = {}  # robot -> the incarnation whose body is held
        # robot to re-plan -> (since, sends, first tick its path meets the robot in the way)
        self._told: dict[int, tuple[float, int, int]] = {}
        self._notifier: asyncio.Task | None = None
        self._poke = asyncio.Event()  # a robot newly told to re-plan: tell it now
        self._asked: dict[int, float] = {}  # robot -> t0 of its request last served
        self._subs = [transport.serve("plan", self._handle),
                      transport.subscribe_messages("plan_ack", self._on_ack)]
        if clock is not None:
            self._subs.append(transport.watch_members(self._on_member))

    def _reply(self, agent: int, leg: Leg, t: float) -> bytes:
        body = {"agent": agent, "ok": leg.ok, "moves": [list(m) for m in leg.moves],
                "tick": leg.tick, "solver": "lifelong-astar", "reason": leg.reason}
        return self.sender.encode("plan_reply", body, t)

    async def _handle(self, payload: bytes) -> bytes:
        msg = self.decoder.decode(payload)
        if msg is None or msg.type != "plan_request":
            return self._reply(-1, Leg(False, reason="not a valid plan_request"), 0.0)
        b = msg.body
        agent, t0 = int(b.agent), float(b.t0)
        if msg.src != agent or agent not in self.planner.robots:
            self.refused += 1  # a robot asks for itself, and only a robot of the fleet
            return self._reply(agent, Leg(False, reason="not a robot of this fleet"), t0)
        order = (msg.inc, msg.seq)
        if order <= self._latest.get(agent, (-1, -1)):
            self.stale += 1
            return self._reply(agent, Leg(False, reason="stale request"), t0)
        self._latest[agent] = order
        self._told.pop(agent, None)  # planned now, against every body held
        self._halted.pop(agent, None)  # (the request lifts its own hold)
        self._asked[agent] = t0
        leg = self.planner.request(agent, int(b.size), int(b.speed),
                                   (int(b.start[0]), int(b.start[1])), t0,
                                   [(int(x), int(y)) for x, y in b.targets],
                                   float(b.hold_until))
        now = self._now(t0)
        soon = math.ceil((now + self.notice_every_s / self.time_unit) * self.planner.tpu)
        self._tell(leg.due, now, at_once=any(t <= soon for t in leg.due.values()))
        return self._reply(agent, leg, t0)

    def _on_ack(self, _topic: str, msg) -> None:
        """A robot got the path it asked for at `t0`: it is not where it asked from."""
        if msg.type == "plan_ack" and msg.src == msg.body.agent \
                and self._asked.get(msg.body.agent) == msg.body.t0:
            self.planner.confirm(msg.body.agent)

    def _now(self, default: float = 0.0) -> float:
        t = self.clock() if self.clock is not None else None
        return default if t is None else t

    def _tell(self, due: dict[int, int], now: float, at_once: bool = True) -> None:
        """Have the robots of `due` re-plan: their paths, planned before `now`, cross a robot
        that stands somewhere its plan did not have it, first at tick `due[robot]` (so each
        can stop short of it). With `at_once` (one is due there within the notice period)
        they are told now, not with the next period's notice."""
        news = False
        for k, tick in due.items():
            told = self._told.get(k)
            if told is None or tick < told[2]:
                self._told[k] = (now if told is None else told[0], 0, tick)
                news = True
        if not news:
            return
        if at_once:
            self._poke.set()
        if self._notifier is None or self._notifier.done():
            self._notifier = asyncio.ensure_future(self._notify())

    # --- departed robots --------------------------------------------------------------------
    def _on_member(self, name: str, alive: bool) -> None:
        who = parse_token(name)
        now = self.clock() if self.clock is not None else None
        if who is None or now is None or who[0] not in self.planner.robots:
            return
        rid, inc = who
        if inc < self._latest.get(rid, (0, 0))[0]:
            return  # an older incarnation's token
        if alive:
            if self._halted.get(rid) == inc:  # back, and it never stopped driving its plan
                del self._halted[rid]
                self.planner.resume(rid)
            return
        if rid in self._halted:
            return  # held already, and it has not asked since: it has not moved (a restart
            # that has not asked yet stands where its predecessor died)
        tpu = self.planner.tpu  # (it stopped somewhere along its plan between when its
        # departure may have happened and now: a time unit, or the transport's lag if longer)
        slack = max(tpu, math.ceil(self.transport.departure_lag / self.time_unit * tpu))
        due = self.planner.halt(rid, math.ceil(now * tpu - 1e-9), slack=slack)
        self.halts += 1
        self._halted[rid] = inc
        self._told.pop(rid, None)
        self._tell(due, now)

    async def _notify(self) -> None:
        """Send `replan` to every robot told to and not heard from since, a few times."""
        while self._told:
            self._poke.clear()
            told = sorted(self._told.items())
            tpu = self.planner.tpu
            body = {"robots": [[k, t] for k, (t, _, _) in told],
                    "due": [[k, tick / tpu] for k, (_, _, tick) in told]}
            try:
                await self.transport.publish("replan", self.sender.encode("replan", body,
                                                                           self._now()))
                self.notices += 1
            except TransportError:
                pass  # closed: the swarm is ending
            self._told = {k: (t, n + 1, d) for k, (t, n, d) in self._told.items()
                          if n + 1 < NOTICES}
            try:  # (until the next period, or a robot newly told)
                async with asyncio.timeout(self.notice_every_s):
                    await self._poke.wait()
            except TimeoutError:
                pass

    async def close(self) -> None:
        for s in self._subs:
            s.cancel()
        if self._notifier is not None:
            self._notifier.cancel()
            await asyncio.gather(self._notifier, return_exceptions=True)


async def run_planner(cfg: ProcessConfig, ready: Callable[[], None] | None = None
                      ) -> dict[str, Any]:
    """The planner process of a Zenoh swarm: `PlannerService` over Zenoh until stopped."""
    from gcbha.transport.zenoh import ZenohTransport

    opts = cfg.options
    instance = load_instance(cfg.instance)
    stop = asyncio.Event()
    signals = StopSignals(stop, cfg.stop_on_eof)
    session = await open_session(cfg)
    transport = service = None
    try:
        decoder = make_decoder(opts.swarm, opts.swarm_key, opts.run)
        transport = ZenohTransport(session, PLANNER, opts.swarm, decoder=decoder,
                                   owns_session=False)
        planner = fleet_planner(instance)
        sender = make_sender(opts.swarm, PLANNER, 0, opts.swarm_key, opts.run)
        heard = Control(decoder, [sender], opts.time_unit, stop)

        def clock() -> float | None:  # the swarm's time, once it has started
            epoch = heard.epoch.result() if heard.epoch.done() else None
            return None if epoch is None else (time.time() - epoch) / opts.time_unit

        service = PlannerService(planner, transport, sender, decoder, clock=clock,
                                 notice_every_s=opts.time_unit, time_unit=opts.time_unit)
        transport.subscribe_messages("start", heard.on_message)
        transport.subscribe_messages("stop", heard.on_message)
        transport.declare_member(PLANNER)
        if ready is not None:
            ready()
        await stop.wait()
        return {"calls": planner.calls, "failures": planner.failures, "halts": service.halts,
                "notices": service.notices, **transport.stats.as_dict()}
    finally:
        signals.remove()
        if service is not None:
            await service.close()
        if transport is not None:
            await transport.close()
        await close_session(session)
