"""The asyncio robot actor: a thin shell around `SwarmMember` and its `Drive` over a transport.

It turns messages into member inputs, sends the member's state on change and every
rebroadcast period (the heartbeat that heals losses), and carries out the drive's effects
(agents/drive.py): it asks the planner service for paths (`PlanClient`), sleeps on the
swarm's clock, reports deliveries, and feeds each outcome back, awaiting nothing the drive
did not ask for. Time inside the member and the drive is in time units; the loop clock runs
`time_unit` seconds per unit.
"""
from __future__ import annotations

import asyncio
import logging
import math

from gcbha.planner.distance import Estimator
from gcbha.transport.base import Transport, TransportError
from gcbha.transport.freshness import Freshness
from gcbha.transport.messages import Decoder, Message, Sender

from gcbha.agents.drive import Drive
from gcbha.agents.drive_effects import (Acknowledge, Arrive, AskAhead, AwaitAhead,
                                        CancelAhead, Done, Effect, Event, ExpectFree,
                                        HandBack, NoPath, PathArrived, Planned, Reached,
                                        RequestPath, Sleep, StartTrip, StopNow, TripDone)
from gcbha.agents.executed import Executed
from gcbha.agents.member import EXECUTING, SwarmMember
from gcbha.agents.member_effects import Commit, Received
from gcbha.agents.protocol import LAUNCHER, PLANNER, task_from_body
from gcbha.agents.tasks import RoutePoint
from gcbha.agents.trip import Cell, Move

from .plans import PlanClient

log = logging.getLogger(__name__)

# a delivery report is sent when the piece is delivered and again with this many of the
# robot's next states: nobody acknowledges it, and on a link losing 30 % of messages one
# report in three never reached the observer (a piece delivered on time, reported missed)
DELIVERY_REPEATS = 5
# on the wall clock a loop wakes up to this late after the time it slept until: a reply to
# a path asked ahead that late still counts (`Drive.loop_lag`)
LOOP_LAG_S = 0.05  # loop seconds


class RobotActor:
    """One robot of the swarm: its member and drive, their messages and effects."""

    def __init__(self, member: SwarmMember, transport: Transport, sender: Sender,
                 decoder: Decoder, time_unit: float = 1.0, plan_timeout: float = 5.0,
                 travel: Estimator | None = None, max_skew: float = math.inf) -> None:
        self.member = member
        # a lower bound on travel (the exact grid distance) times departures so that robots
        # arrive at pickups no earlier than the tasks start
        self.travel = travel or member.distance
        self.transport = transport
        self.sender = sender
        self.fresh = Freshness(self.now, max_skew)  # replays and stale stamps are refused
        self.time_unit = time_unit
        self.executed = Executed()
        self.drive = Drive(member.agent, member.home, self.travel, self.executed,
                           LOOP_LAG_S / time_unit)
        self.plans = PlanClient(member.agent, transport, sender, decoder, self.fresh, self.now,
                                self.executed, time_unit, plan_timeout,
                                member.config.rebroadcast, on_reply=self._replied)
        self._wake = asyncio.Event()
        self._napping = False  # in the send gap after a step: states wait to be merged together
        self._heard_in_nap = False  # a state to merge arrived in the nap
        self._t0 = 0.0
        self._tasks: list[asyncio.Task] = []  # drives and paths asked ahead (cancelled at the end)
        self._driving: asyncio.Task | None = None  # the drive under way, or the last one
        self._asks: dict[int, asyncio.Task] = {}  # paths asked ahead, by `AskAhead.ask`
        self._stop = asyncio.Event()  # cuts the move under way short (`StopNow`)
        self._subs: list = []
        self._reports: list[list] = []  # [delivery body, repeats left]

    @property
    def pos(self) -> Cell:
        return self.drive.pos

    @property
    def leg(self) -> list[Move]:
        """The moves of the path being walked."""
        return self.drive.leg

    # --- clock ------------------------------------------------------------------------------
    def now(self) -> float:
        return (asyncio.get_running_loop().time() - self._t0) / self.time_unit

    async def sleep_until(self, t: float) -> None:
        delay = (t - self.now()) * self.time_unit
        if delay > 0:
            await asyncio.sleep(delay)

    # --- inputs -----------------------------------------------------------------------------
    def _on_message(self, _topic: str, msg: Message) -> None:
        if not self.fresh.accept(msg):
            return
        now = self.now()
        m = self.member
        if msg.type == "tasks" and msg.src == LAUNCHER:  # re-announced: convert only news
            fresh = [t for t in msg.body.tasks if t.id not in m.items.announced]
            if fresh:
                m.on_tasks([task_from_body(t) for t in fresh], now)
        elif msg.type == "state" and isinstance(msg.src, int) and msg.src != m.id:
            received = m.on_state_message(msg, now)
            if received is Received.FOREIGN:
                self.transport.stats.dropped_malformed += 1  # not of this fleet
            if received is not Received.MERGED:
                return  # (a heartbeat: nothing to act on)
            if self._napping:  # (the loop asks when its nap is over)
                self._heard_in_nap = True
                return
        elif msg.type == "delivery" and msg.src == msg.body.agent:  # only its own
            m.on_delivered(msg.body.task, msg.body.agent, now)
        elif msg.type == "replan" and msg.src == PLANNER:
            # (a path asked for after the planner saw the robot stop already avoids it)
            noticed = [t for r, t in msg.body.robots if r == m.id]
            if noticed:
                for effect in self.drive.replan(max(noticed), dict(msg.body.due).get(m.id),
                                                now):
                    self._apply(effect)
        if m.wants_step():  # wake the loop only for what it must act on at once
            self._wake.set()

    # --- main loop --------------------------------------------------------------------------
    async def run(self, t0: float) -> None:
        """Run until cancelled; `t0` is the loop time of the swarm's time zero."""
        self._t0 = t0
        self.transport.locate(self.drive.pos)
        for topic in ("tasks", "state", "delivery", "replan"):
            self._subs.append(self.transport.subscribe_messages(topic, self._on_message))
        send_gap = self.member.config.send_gap
        if self.member.status == EXECUTING:  # it starts off its home: go there first
            self._drive_task([])
        try:
            while True:
                d = self._driving
                if d is not None and d.done() and not d.cancelled() and d.exception():
                    raise d.exception()  # (the drive failed: `_drive_task`)
                now = self.now()
                self.member.at(self.drive.pos, now)
                step = self.member.step(now)
                if step.commit is not None:
                    self._commit(step.commit, now)
                self._give_up(step.give_up, now)
                speak = self.member.speak(now)
                if speak.send:
                    await self._publish_state(now)
                    await self._repeat_reports(now)
                # what arrives within the next `send_gap` is merged into one step and at most
                # one send: answering every delayed arrival at once makes a message storm
                self._wake.clear()
                self._napping, self._heard_in_nap = True, False
                try:
                    await asyncio.sleep(send_gap * self.time_unit)
                finally:
                    self._napping = False
                if self._heard_in_nap and self.member.wants_step():
                    self._wake.set()  # (what arrived in the nap asks for a step)
                if not self._wake.is_set():
                    # (asyncio.timeout, not wait_for: Python 3.11's wait_for returns instead
                    # of raising when the task is cancelled just as the event is set, and a
                    # robot that missed its cancellation would run on and hang the swarm's end)
                    wait = speak.step_in - send_gap
                    try:
                        async with asyncio.timeout(max(0.0, wait) * self.time_unit):
                            await self._wake.wait()
                    except TimeoutError:
                        pass
        finally:
            for t in self._tasks:
                t.cancel()
            for s in self._subs:
                s.cancel()

    def _give_up(self, pieces: list[int], now: float) -> None:
        """Pieces another robot committed too and keeps (agents/doubles.py) leave the trip."""
        if not pieces:
            return
        self.drive.give_up(pieces, now)
        log.info("robot %s: gave up %s, committed by another robot too", self.member.id,
                 pieces)

    def _replied(self, took: float) -> None:
        self.drive.replied(took / self.time_unit)

    async def _repeat_reports(self, now: float) -> None:
        """Each delivery report again, with the next few states."""
        for entry in self._reports:
            entry[1] -= 1
            await self._report(entry[0], now)
        self._reports = [e for e in self._reports if e[1] > 0]

    async def _report(self, body: dict, now: float) -> None:
        try:
            await self.transport.publish("delivery", self.sender.encode("delivery", body, now))
        except TransportError as exc:
            log.debug("robot %s: delivery report not sent: %s", self.member.id, exc)

    async def _publish_state(self, now: float) -> None:
        try:
            await self.transport.publish("state", self.sender.encode(
                "state", self.member.message(), now))
        except TransportError as exc:
            log.debug("robot %s: state not sent: %s", self.member.id, exc)

    # --- execution (the rules: gcbha.agents.drive) -----------------------------------------
    def _commit(self, commit: Commit, now: float) -> None:
        for effect in self.drive.commit(commit.route, now, commit.order):
            self._apply(effect)

    def _apply(self, effect: Effect) -> None:
        """Carry out an effect that needs no waiting."""
        if isinstance(effect, StartTrip):
            self._drive_task(effect.route)
        elif isinstance(effect, AskAhead):
            task = asyncio.create_task(self.plans.request(
                effect.start, effect.cells, effect.hold, effect.deadline, effect.at,
                slack=effect.slack))
            self._tasks.append(task)
            self._asks[effect.ask] = task
        elif isinstance(effect, CancelAhead):
            self._asks.pop(effect.ask).cancel()
        elif isinstance(effect, StopNow):
            self._stop.set()
        elif isinstance(effect, HandBack):
            self.member.hand_back(effect.tasks, self.now())
            self._wake.set()
        elif isinstance(effect, ExpectFree):
            self.member.expect_route(list(effect.points), self.now())
        else:
            raise TypeError(f"not an effect to carry out at once: {effect!r}")

    def _drive_task(self, route: list[RoutePoint]) -> None:
        """Drive in a task of its own, watched: an exception there ends the actor (`run`
        raises it), or the robot would stand still while its states say it drives."""
        task = self._driving = asyncio.create_task(self._execute(route))
        task.add_done_callback(self._driven)
        self._tasks.append(task)

    def _driven(self, task: asyncio.Task) -> None:
        if not task.cancelled() and task.exception() is not None:
            self._wake.set()

    async def _execute(self, route: list[RoutePoint]) -> None:
        """Carry out a trip's steps (`Drive.start`), each effect's outcome fed back."""
        steps = self.drive.start(route, self.now())
        try:
            effect = steps.send(Done(), self.now())
            while not isinstance(effect, TripDone):
                event = await self._carry_out(effect)
                at = self.drive.pos
                effect = steps.send(event, self.now())
                if self.drive.pos != at:  # (a move arrived: the radio reaches from here)
                    self.transport.locate(self.drive.pos)
        finally:
            self.drive.trip_ended()
        self.member.trip_done(effect.pos, self.now())
        self._wake.set()

    async def _carry_out(self, effect: Effect) -> Event:
        if isinstance(effect, RequestPath):
            return _event(await self.plans.request(self.pos, effect.cells, effect.hold,
                                                   effect.deadline, on_send=self._asking))
        if isinstance(effect, Sleep):
            await self.sleep_until(effect.until)
        elif isinstance(effect, Arrive):
            await self._until(effect.until)
        elif isinstance(effect, Reached):
            await self._reached(effect)
        elif isinstance(effect, AwaitAhead):
            return _event(await self._await_ahead(effect))
        elif isinstance(effect, Acknowledge):
            await self.plans.ack(effect.at, effect.moves, effect.tick)
        else:
            self._apply(effect)
        return Done()

    async def _until(self, t: float) -> None:
        """Sleep until time `t`, unless the drive is told to stop at once first."""
        delay = (t - self.now()) * self.time_unit
        if delay > 0 and not self._stop.is_set():
            try:
                async with asyncio.timeout(delay):
                    await self._stop.wait()
            except TimeoutError:
                pass

    async def _await_ahead(self, effect: AwaitAhead) -> Planned | None:
        """The reply to a path asked ahead, if it comes by `effect.until` (the request goes
        on: the drive cancels it if it takes no path up)."""
        try:
            async with asyncio.timeout(max(0.0, (effect.until - self.now()) * self.time_unit)):
                return await asyncio.shield(self._asks[effect.ask])
        except TimeoutError:
            return None

    async def _reached(self, point: Reached) -> None:
        m = self.member
        m.reached(point.task, point.kind, point.t)
        if point.kind != "delivery":
            return
        body = {"task": point.task, "agent": m.id, "t": point.t, "pickup_t": point.pickup_t}
        await self._report(body, self.now())
        self._reports.append([body, DELIVERY_REPEATS])

    def _asking(self, now: float) -> None:
        """A plan request from where the robot stands went out (`PlanClient.request`):
        `replan`s sent before it are moot, the path it gets avoids what they were about."""
        self.drive.asked(now)
        self._stop.clear()


def _event(planned: Planned | None) -> Event:
    return NoPath() if planned is None else PathArrived(*planned)
