"""The asyncio robot actor: a thin shell that drives `SwarmMember` over a transport.

It turns messages into member inputs, sends the member's state on change and every
rebroadcast period (the heartbeat that heals losses), asks the planner service for a path when
the member commits, and moves along that path on the swarm's clock, reporting deliveries.
Time inside the member is in time units; the loop clock runs `time_unit` seconds per unit.
"""
from __future__ import annotations

import asyncio
import logging
import math

import numpy as np

from gcbha.planner.distance import Estimator
from gcbha.transport.base import Transport, TransportError
from gcbha.transport.freshness import Freshness
from gcbha.transport.messages import Decoder, Message, Sender

from gcbha.agents.member import EXECUTING, Commit, SwarmMember
from gcbha.agents.protocol import (LAUNCHER, PLANNER, STAMP, message_state, state_body,
                                   task_from_body)
from gcbha.agents.tasks import RoutePoint
from gcbha.agents.trip import EPS, OPEN_LEG, Cell, Move, Trip

from .ahead import Ahead, SwitchAhead
from gcbha.agents.executed import Executed
from .plans import PlanClient

log = logging.getLogger(__name__)

# a delivery report is sent when the piece is delivered and again with this many of the
# robot's next states: nobody acknowledges it, and on a link losing 30 % of messages one
# report in three never reached the observer (a piece delivered on time, reported missed)
DELIVERY_REPEATS = 5


class RobotActor(SwitchAhead):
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
        self.pos = member.agent.pos
        self.executed = Executed()
        self.plans = PlanClient(member.agent, transport, sender, decoder, self.fresh, self.now,
                                self.executed, time_unit, plan_timeout,
                                member.config.rebroadcast)
        self._wake = asyncio.Event()
        self._last: dict[int, tuple] = {}  # last state body per sender, to spot repeats
        self._t0 = 0.0
        self._tasks: list[asyncio.Task] = []  # drives and paths asked ahead (cancelled at the end)
        self._driving: asyncio.Task | None = None  # the drive under way, or the last one
        self._subs: list = []
        self.leg: list[Move] = []  # the moves of the path being walked
        self._replan = asyncio.Event()  # stop at once: the path meets a robot in the way
        self._asked_at = -float("inf")  # when the last plan request was sent
        self._trip: Trip | None = None  # the route being driven
        self._homing = False  # on the way home: nothing left on the trip
        self._extended = False  # the walk stopped at a switch point to take up a path asked ahead
        self._reports: list[list] = []  # [delivery body, repeats left]
        self._goal: list[RoutePoint] = []  # the points the walk under way has still to reach
        self._grow_after_goal = False  # the route grew: turn once the walk's points are reached
        self._switch: float | None = None  # the walk stops before a move departing then
        self._ahead: Ahead | None = None  # the path asked for ahead
        self._taken: tuple | None = None  # (path, hold) taken up at the switch point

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
            fresh = [t for t in msg.body["tasks"] if t["id"] not in m.announced]
            if fresh:
                m.on_tasks([task_from_body(t) for t in fresh], now)
        elif msg.type == "state" and isinstance(msg.src, int) and msg.src != m.id:
            b = msg.body
            if len(b["stamps"]) != STAMP.itemsize * len(m.roster) \
                    or msg.src not in m.core.pos:
                self.transport.stats.dropped_malformed += 1  # not of this fleet
                return
            m.count_state(msg.src, msg.inc, msg.seq)
            key = (msg.inc, b["bids"], b["committed"], b["delivered"], b["split"], b["handed"],
                   b["relayed"], b["carrying"])
            if self._last.get(msg.src) == key and m.on_repeat(
                    msg.src, msg.inc, now, np.frombuffer(b["stamps"], dtype=STAMP)):
                return  # a heartbeat: nothing to merge (and no need to build its state)
            self._last[msg.src] = key
            m.on_state(msg.src, msg.inc, message_state(msg), b["delivered"], now, b["split"],
                       b["handed"], b["relayed"], b["carrying"])
        elif msg.type == "delivery" and msg.src == msg.body["agent"]:  # only its own
            m.on_delivered(msg.body["task"], msg.body["agent"], now)
        elif msg.type == "replan" and msg.src == PLANNER:
            # (a path asked for after the planner saw the robot stop already avoids it)
            if any(r == m.id and t >= self._asked_at for r, t in msg.body["robots"]):
                self._replan_ahead(dict(msg.body["due"]).get(m.id))
        if m.rebuild or m.dirty:  # wake the loop only for what it must act on at once
            self._wake.set()

    # --- main loop --------------------------------------------------------------------------
    async def run(self, t0: float) -> None:
        """Run until cancelled; `t0` is the loop time of the swarm's time zero."""
        self._t0 = t0
        for topic in ("tasks", "state", "delivery", "replan"):
            self._subs.append(self.transport.subscribe_messages(topic, self._on_message))
        period = self.member.config.rebroadcast
        last_sent = -float("inf")
        if self.member.status == EXECUTING:  # it starts off its home: go there first
            self._drive_task(None)
        try:
            while True:
                d = self._driving
                if d is not None and d.done() and not d.cancelled() and d.exception():
                    raise d.exception()  # (the drive failed: `_drive_task`)
                now = self.now()
                commit = self.member.step(now)
                if commit is not None:
                    self._commit(commit, now)
                self._give_up(self.member.take_yields(), now)
                # a settled robot only needs to show it is alive: heartbeats slow down to a
                # third of dead-after once nothing has changed for a while
                cfg = self.member.config
                calm = now - self.member.last_change > 2 * cfg.quiet
                beat = max(period, cfg.dead_after / 3) if calm else period
                relay = self.member.to_relay and now - last_sent >= cfg.relay_gap
                if self.member.dirty or relay or now - last_sent >= beat:
                    self.member.dirty = self.member.to_relay = False
                    last_sent = now
                    await self._publish_state(now)
                    await self._repeat_reports(now)
                # what arrives within the next `send_gap` is merged into one step and at most
                # one send: answering every delayed arrival at once made a message storm
                self._wake.clear()
                await asyncio.sleep(cfg.send_gap * self.time_unit)
                if not self._wake.is_set():
                    # (asyncio.timeout, not wait_for: Python 3.11's wait_for returns instead
                    # of raising when the task is cancelled just as the event is set, and a
                    # robot that missed its cancellation ran on and hung the swarm's end)
                    wait = period - cfg.send_gap
                    if self.member.to_relay:  # (wake when the relay is due)
                        wait = min(wait, last_sent + cfg.relay_gap - now - cfg.send_gap)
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
        if self._trip is not None:
            self._trip.skip.update(pieces)
        self.executed.events.extend({"task": p, "kind": "yielded", "t": now} for p in pieces)
        log.info("robot %s: gave up %s, committed by another robot too", self.member.id,
                 pieces)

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
        m = self.member
        body = state_body(m.state(), m.deliveries(), m.believed_dead(), m.status,
                          sorted(m.split), sorted(m.handed), m.relayed(), m.carrying)
        try:
            await self.transport.publish("state", self.sender.encode("state", body, now))
        except TransportError as exc:
            log.debug("robot %s: state not sent: %s", m.id, exc)

    # --- execution (the rules: gcbha.agents.trip) ------------------------------------------
    def _commit(self, commit: Commit, now: float) -> None:
        """Drive a new commitment: a new trip, or (multi-trip routes, bid on while driving)
        the rest of the route the robot is on; a walk home turns for it ahead of the robot,
        after the walk's last point (`_plan_ahead`)."""
        self.executed.commits.append((now, [p.task.id for p in commit.route
                                            if p.kind == "pickup"]))
        if self._trip is None:
            self._drive_task(commit)
            return
        self._trip.targets.extend(commit.route)
        self.executed.committed.extend(commit.route)
        self.executed.extensions += 1
        if self._homing and self.leg:  # (otherwise the next path asked for takes it in)
            if self._goal:
                self._grow_after_goal = True  # (`_walk` turns once they are reached)
            else:
                self._plan_ahead()

    def _drive_task(self, commit: Commit | None) -> None:
        """Drive in a task of its own, watched: an exception there ends the actor (`run`
        raises it), or the robot would stand still while its states say it drives."""
        task = self._driving = asyncio.create_task(self._execute(commit))
        task.add_done_callback(self._driven)
        self._tasks.append(task)

    def _driven(self, task: asyncio.Task) -> None:
        if not task.cancelled() and task.exception() is not None:
            self._wake.set()

    async def _execute(self, commit: Commit | None) -> None:
        """Walk the committed route and then home (with no commit, only home), one segment
        per delivery, on paths from the planner service, as `Trip` decides."""
        m = self.member
        trip = self._trip = Trip(m.agent, m.home, self.travel,
                                 list(commit.route) if commit else [])
        try:
            await self._drive(trip)
        finally:
            self._trip, self._homing = None, False
        m.trip_done(self.pos, self.now())
        self._wake.set()

    async def _drive(self, trip: Trip) -> None:
        m = self.member
        self.executed.committed.extend(trip.targets)
        hold, cut = 0.0, False
        ahead: tuple[tuple[list[Move], float], float] | None = None  # (path, hold) from a switch
        while (seg := trip.segment(self.pos)) is not None:
            self._homing = seg.last
            if ahead is not None:
                planned, hold = ahead
                ahead = None
            else:
                if not hold and trip.wait_away(self.pos, self.now(), seg):
                    # (a wait on a station blocks every robot that needs it: wait at home)
                    planned = await self._request_plan([m.home], 0.0, self.now() + OPEN_LEG)
                    if planned is not None:
                        self.executed.waits_away += 1
                        self.leg = planned[0]
                        walked = await self._walk(trip, planned[0], planned[1], [])
                        self.leg = []
                        if walked is None:
                            cut = True
                            if self._grown():
                                ahead = self._take_ahead()
                        continue
                if not hold:
                    leave = trip.departure(self.pos, seg)
                    if cut and leave > self.now():
                        # (its last path was given up: a wait unplanned would stand where the
                        # planner still has it driving on, so the wait is planned too)
                        hold = leave
                    else:
                        await self.sleep_until(leave)
                cut = False
                deadline = seg.deadline if seg.deadline is not None else self.now() + OPEN_LEG
                planned = await self._request_plan(seg.cells, hold, deadline)
                early = 0.0 if planned is None or hold else trip.earliness(*planned, seg)
                if early > 0:  # (the bound failed) leave later rather than stop on the way
                    self.executed.late_departures += 1
                    hold = self.now() + early
                    planned = await self._request_plan(seg.cells, hold, deadline)
            if planned is None:  # no way in time: the rest of the trip is abandoned, said so
                for point in trip.abandon():
                    self.executed.events.append({"task": point.task.id, "kind": "abandoned",
                                                 "t": self.now()})
                log.warning("robot %s: no path to %s before its deadline (t=%.1f); trip "
                            "abandoned", m.id, seg.cells, deadline)
                break
            moves, tick = planned
            self.executed.tick = tick
            self.leg = moves
            late = trip.doomed(moves, tick, seg, self.now())
            if late:  # what it cannot make in time goes back while someone else can
                self.executed.events.extend({"task": t.id, "kind": "handed back",
                                             "t": self.now()} for t in late)
                m.hand_back(late, self.now())
                self._wake.set()
            free = trip.expected_end(moves, tick, seg, self.now())
            if free is not None:  # bids from where the planned path says it will be free
                m.expect(free, self.now())
            held = trip.held_on_pickup(self.pos, seg, hold)
            walked = await self._walk(trip, moves, tick, list(seg.points), held)
            self.leg = []
            if walked is None:  # a robot stopped across the path, or the route grew
                if self._grown():
                    ahead = self._take_ahead()
                else:
                    self.executed.replans += 1
                if not (held and self.now() < hold):
                    hold = 0.0
                cut = True
                continue
            hold = walked
            self.executed.early_stops += hold > 0
            if seg.last and not hold and not trip.targets:
                break

    async def _walk(self, trip: Trip, moves: list[Move], tick: float,
                    goal: list[RoutePoint], held: bool = False) -> float | None:
        """Follow the moves, reporting the `goal` points as they are reached. Returns the
        time to hold until when a pickup was reached before its `t_start` (the rest must be
        re-planned from there), else 0; None when the planner's `replan` cut it short: the
        robot stays where it is, and a move under way is given up (it was between the two
        cells and backs off to the first). With `held` the path starts by holding the robot
        on the pickup where it stands. A point is reached when the move onto it arrives, by
        the plan's clock, as the executed record has it: on the wall clock the loop wakes a
        little later, and a delivery claimed at that later time could lie past the robot's
        next move (a loop lagging by a move's time: the report rejected the claim)."""
        async def arrived(t: float) -> float:
            reached, hold = trip.reach(self.pos, t, goal)
            for point in reached:
                await self._reached(point, t)
            return hold

        self._goal, self._grow_after_goal = goal, False
        hold = 0.0 if held else await arrived(self.now())
        for t_dep, x0, y0, t_arr, x1, y1 in moves:
            if hold:
                return hold
            if self._switch is not None and t_dep * tick >= self._switch - EPS \
                    and await self._switch_here():
                return None  # a new path starts here (or none: it stops here), see ahead.py
            if not await self._until(t_arr * tick):
                return None
            self.pos = (int(x1), int(y1))
            self.executed.moves.append((t_dep, int(x0), int(y0), t_arr, int(x1), int(y1)))
            hold = await arrived(t_arr * tick)
            if self._grow_after_goal and not goal:
                self._grow_after_goal = False
                self._plan_ahead()
        if hold:
            return hold
        for point in trip.give_up(goal):  # the plan ended short of them (should not happen)
            log.warning("robot %s: plan ended before %s of task %s", self.member.id,
                        point.kind, point.task.id)
        return 0.0

    async def _until(self, t: float) -> bool:
        """Sleep until time `t`, unless the planner asks for a new path first (False)."""
        delay = (t - self.now()) * self.time_unit
        if delay > 0 and not self._replan.is_set():
            try:
                async with asyncio.timeout(delay):
                    await self._replan.wait()
            except TimeoutError:
                pass
        return not self._replan.is_set()

    async def _reached(self, point: RoutePoint, t: float) -> None:
        m = self.member
        self.executed.events.append({"task": point.task.id, "kind": point.kind, "t": t})
        m.reached(point.task.id, point.kind, t)
        if point.kind != "delivery":
            return
        pick = next((e["t"] for e in self.executed.events
                     if e["task"] == point.task.id and e["kind"] == "pickup"), t)
        body = {"task": point.task.id, "agent": m.id, "t": t, "pickup_t": pick}
        await self._report(body, self.now())
        self._reports.append([body, DELIVERY_REPEATS])

    async def _request_plan(self, cells: list[Cell], hold: float, deadline: float
                            ) -> tuple[list[Move], float] | None:
        """A path from where the robot stands (`PlanClient.request`); `replan`s sent before
        the request are moot: the path it gets avoids what they were about."""
        return await self.plans.request(self.pos, cells, hold, deadline,
                                        on_send=self._asking)

    def _asking(self, now: float) -> None:
        self._asked_at = now
        self._replan.clear()
