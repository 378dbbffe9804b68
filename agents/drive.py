"""The drive of one robot, sans-IO: when to leave, hold, wait away from a station, take up a
path asked ahead, stop for a replan, and hand back what it cannot make in time.

`Drive` is told the time and what happened and returns typed effects (`drive_effects.py`)
for its shell (swarm/actor.py) to carry out and answer. A trip's steps (`TripSteps`) answer
each effect with one event, in order; commitments and replans come at any time (`commit`,
`replan`) and return effects of their own. Which cells to ask for and when to leave is
`Trip`'s (agents/trip.py).

Two things change a walk under way: the route grew while the robot walks home, or the
planner's `replan` says the path meets a robot in the way. Either way the robot asks for its
next path from a point ahead on the path it walks (`Trip.switch_point`, `Trip.stop_point`)
so that the planner hears of it before the robot gets there: a robot that turned or stopped
at once would stand where the planner still has it driving on, and one close behind,
planned through that cell a tick later, would run into it before any notice reached it. The
planner keeps the old path reserved until the robot takes the new one up (`Acknowledge`). A
reply after the switch time sends a growing route on along the old path, asking again from
further on; a robot told to re-plan waits at the switch point instead (the request had the
planner hold it there), short of the robot in the way, and asks again from there.
"""
from __future__ import annotations

import logging
from collections.abc import Generator
from dataclasses import dataclass, field

from gcbha.planner.distance import Estimator
from gcbha.scenarios.model import Agent

from .drive_effects import (Acknowledge, Arrive, AskAhead, AwaitAhead, CancelAhead, Effect,
                            Event, ExpectFree, HandBack, PathArrived, Planned, Reached,
                            RequestPath, Sleep, StartTrip, StopNow, TripDone)
from .executed import EventKind, Executed, ExecutedEvent
from .tasks import RoutePoint
from .trip import EPS, OPEN_LEG, Cell, Move, Segment, Trip, leaves_before

log = logging.getLogger(__name__)

# the switch point lies this many times the slowest planner reply ahead of now, and at
# least SWITCH_FLOOR time units: the planner must know before the robot turns there
SWITCH_LEAD = 2.0
SWITCH_FLOOR = 0.5
# a reply is in time if it is there when the robot stands on the switch point, at most half
# a tick after the switch time (a robot that leaves a cell that late is within the tick its
# plan has it there), or as late as the shell's loop may wake after the time it slept until
# (`Drive.loop_lag`): a loop that wakes late walks every move late
SWITCH_SLACK = 0.5  # ticks

Steps = Generator[Effect, Event, object]


@dataclass
class Ahead:
    """A path asked for from `cell` at time `at` on the path the robot walks."""

    ask: int  # the request's number (`AskAhead.ask`)
    cell: Cell
    at: float
    hold: float  # it stays on `cell` until then first
    cells: list[Cell]  # what it was asked through (the segment from `cell`, as it was then)
    stop: bool  # a replan: at `cell` the robot stops, new path or not


def _path(event: Event) -> Planned | None:
    return (event.moves, event.tick) if isinstance(event, PathArrived) else None


@dataclass
class Drive:
    """One robot's driving, over all its trips: where it stands, the path it walks, and the
    path asked for ahead of it. What it did goes into `record`."""

    agent: Agent
    home: Cell
    travel: Estimator  # a lower bound on travel (the exact grid distance)
    record: Executed
    loop_lag: float = 0.0  # time units a shell's loop may wake late (a reply that late counts)
    pos: Cell = field(init=False)
    leg: list[Move] = field(default_factory=list)  # the moves of the path being walked
    trip: Trip | None = None  # the route being driven
    homing: bool = False  # on the way home: nothing left on the trip
    goal: list[RoutePoint] = field(default_factory=list)  # points the walk has still to reach
    grow_after_goal: bool = False  # the route grew: ask ahead once the walk's points are reached
    switch: float | None = None  # the walk stops before a move departing then
    ahead: Ahead | None = None  # the path asked for ahead
    taken: tuple[Planned, float] | None = None  # (path, hold) taken up at the switch point
    extended: bool = False  # the walk stopped at a switch point to take up a path asked ahead
    stopped: bool = False  # stop at once: the path meets a robot in the way (`StopNow`)
    asked_at: float = -float("inf")  # when the last path from where it stands was asked for
    slowest_reply: float = 0.0  # time units of the slowest planner reply so far
    now: float = 0.0  # the time of what is being handled
    seg: Segment | None = None  # the segment under way
    _asks: int = 0

    def __post_init__(self) -> None:
        self.pos = self.agent.pos

    # --- what happens from outside a trip's steps -----------------------------------------
    def start(self, route: list[RoutePoint], now: float) -> TripSteps:
        """Drive `route` and then home (an empty route: only home), one segment per delivery,
        as `Trip` decides; the steps begin with `TripSteps.send(Done(), now)`."""
        self.now = now
        trip = self.trip = Trip(self.agent, self.home, self.travel, list(route))
        return TripSteps(self, self._drive(trip))

    def trip_ended(self) -> None:
        """The trip's steps are over, or were given up (the shell's drive was cancelled)."""
        self.trip, self.homing, self.seg = None, False, None

    def commit(self, route: list[RoutePoint], now: float,
               order: list[RoutePoint] | None = None) -> list[Effect]:
        """A new commitment: a new trip, or (multi-trip routes, bid on while driving) more
        of the route the robot is on: `route` at its end, or, with `order`, the route ahead
        in that new order (`route` put among the trips not yet begun, `_reorder`). A walk
        home turns for it at a point ahead of the robot, once the walk's points are
        reached."""
        self.now = now
        self.record.commits.append((now, [p.task.id for p in route if p.kind == "pickup"]))
        if self.trip is None:
            return [StartTrip(list(route))]
        effects: list[Effect] = []
        if order is None:
            self.trip.targets.extend(route)
        else:
            effects = self._reorder(order, route)
        self.record.committed.extend(route)
        self.record.extensions += 1
        if effects:
            return effects
        if self.homing and self.leg:  # (otherwise the next path asked for takes it in)
            if self.goal:
                self.grow_after_goal = True
            elif (ask := self._plan_ahead()) is not None:
                return [ask]
        return []

    def _reorder(self, order: list[RoutePoint], new: list[RoutePoint]) -> list[Effect]:
        """The route ahead in a new order (`Trip.reorder`). A segment under way whose pickups
        are all still ahead is no trip begun: if the new order changes the robot's next
        segment, a robot walking to it takes the new one up at a point ahead (a replan,
        `Trip.stop_point`); one with no such point before the next pickup goes on to it
        (the trip it reaches is begun). A robot not walking yet asks for the new segment
        when it leaves (`_leave`)."""
        trip, seg = self.trip, self.seg
        picked = seg is not None and any(p.kind == "pickup" and p not in trip.targets
                                         for p in seg.points)
        begun = set() if seg is None or not picked and any(
            p.kind == "pickup" for p in seg.points) else {p.task.id for p in seg.points}
        trip.reorder(order, new, begun)
        if begun or seg is None or not self.leg:
            return []
        nxt = trip.segment(self.pos)
        if nxt is not None and nxt.cells == seg.cells:
            return []
        point = trip.stop_point(self.leg, self.record.tick, self.goal, self.now,
                                self.now + self._lead(), float("inf"))
        if point is None:
            return []
        effects: list[Effect] = []
        if self.ahead is not None:
            effects.append(CancelAhead(self.ahead.ask))
            self.ahead = self.switch = None
            self.extended = False
        ask = self._ask_ahead(point, stop=True)
        return effects + [ask] if ask is not None else effects

    def give_up(self, pieces: list[int], now: float) -> None:
        """Pieces another robot committed too and keeps (agents/doubles.py) leave the trip."""
        if self.trip is not None:
            self.trip.skip.update(pieces)
        self.record.events.extend(ExecutedEvent(p, EventKind.YIELDED, now) for p in pieces)

    def asked(self, now: float) -> None:
        """A path from where the robot stands was asked for: it avoids whatever the replans
        sent before were about."""
        self.asked_at, self.stopped = now, False

    def replied(self, took: float) -> None:
        """A planner reply took `took` time units."""
        self.slowest_reply = max(self.slowest_reply, took)

    def replan(self, noticed: float, due: float | None, now: float) -> list[Effect]:
        """The planner said at `noticed` that the path meets a robot in the way at `due`
        (None: not said): stop at a point ahead, short of it (`Trip.stop_point`), or at once
        if there is none. A notice older than the last request from where it stands is moot."""
        self.now = now
        if noticed < self.asked_at:
            return []
        pending, trip, tick = self.ahead, self.trip, self.record.tick
        if pending is not None and pending.stop and due is not None \
                and leaves_before(pending.at, due, tick):
            return []  # stopping ahead of it already
        point = None
        if due is not None and trip is not None and self.leg:
            point = trip.stop_point(self.leg, tick, self.goal, now, now + self._lead(), due)
        effects: list[Effect] = []
        if pending is not None:
            effects.append(CancelAhead(pending.ask))
            self.ahead = self.switch = None
            self.extended = False
        ask = self._ask_ahead(point, stop=True) if point is not None else None
        if ask is None:
            self.stopped = True
            effects.append(StopNow())
        else:
            effects.append(ask)
        return effects

    # --- a trip's steps -------------------------------------------------------------------
    def _drive(self, trip: Trip) -> Steps:
        """Segment after segment: wait away or until the departure, ask for the path, hand
        back what it cannot make, walk it; a walk cut short goes on from where it stopped
        (on the path taken up ahead, if one was)."""
        rec = self.record
        rec.committed.extend(trip.targets)
        hold, cut = 0.0, False
        ahead: tuple[Planned, float] | None = None  # (path, hold) taken up at a switch point
        while (seg := trip.segment(self.pos)) is not None:
            self.homing, self.seg = seg.last, seg
            if ahead is not None:
                planned, hold = ahead
                ahead = None
            else:
                if not hold and trip.wait_away(self.pos, self.now, seg):
                    # (a wait on a station blocks every robot that needs it: wait at home)
                    planned = _path((yield RequestPath([self.home], 0.0,
                                                       self.now + OPEN_LEG)))
                    if planned is not None:
                        rec.waits_away += 1
                        self.leg = planned[0]
                        walked = yield from self._walk(trip, planned[0], planned[1], [])
                        self.leg = []
                        if walked is None:
                            cut = True
                            if self._grown():
                                ahead = yield from self._take_ahead()
                        continue
                planned, hold = yield from self._leave(trip, seg, hold, cut)
                seg = self.seg  # (a new order of the route ahead may have changed it)
                cut = False
            if planned is None:  # no way in time: the rest of the trip is abandoned, said so
                for point in trip.abandon():
                    rec.events.append(ExecutedEvent(point.task.id, EventKind.ABANDONED,
                                                    self.now))
                log.warning("robot %s: no path to %s before its deadline; trip abandoned",
                            self.agent.id, seg.cells)
                break
            moves, tick = planned
            rec.tick = tick
            self.leg = moves
            late = trip.doomed(moves, tick, seg, self.now)
            if late:  # what it cannot make in time goes back while someone else can
                rec.events.extend(ExecutedEvent(t.id, EventKind.HANDED_BACK, self.now)
                                  for t in late)
                yield HandBack(late)
            expected = trip.expected(moves, tick, seg, self.now)
            if expected:  # bids from where the planned path says it will be free
                yield ExpectFree(tuple(expected))
            held = trip.held_on_pickup(self.pos, seg, hold)
            walked = yield from self._walk(trip, moves, tick, list(seg.points), held)
            self.leg = []
            if walked is None:  # a robot stopped across the path, or the route grew
                if self._grown():
                    ahead = yield from self._take_ahead()
                else:
                    rec.replans += 1
                if not (held and self.now < hold):
                    hold = 0.0
                cut = True
                continue
            hold = walked
            rec.early_stops += hold > 0
            if seg.last and not hold and not trip.targets:
                break
        return None

    def _leave(self, trip: Trip, seg: Segment, hold: float, cut: bool) -> Steps:
        """The path for `seg` from where the robot stands, and the hold it starts with: it
        waits for the departure first (unless it holds already), and asks again to leave
        later should the path reach a pickup early. None for the path: no way in time."""
        while not hold:
            leave = trip.departure(self.pos, seg)
            if cut and leave > self.now:
                # (its last path was given up: a wait unplanned would stand where the
                # planner still has it driving on, so the wait is planned too)
                hold = leave
            else:
                yield Sleep(leave)
                now_seg = trip.segment(self.pos)
                if now_seg is not None and now_seg.cells != seg.cells:
                    seg = self.seg = now_seg  # (the route ahead took a new order meanwhile)
                    self.homing = seg.last
                    continue
            break
        deadline = seg.deadline if seg.deadline is not None else self.now + OPEN_LEG
        planned = _path((yield RequestPath(seg.cells, hold, deadline)))
        early = 0.0 if planned is None or hold else trip.earliness(*planned, seg)
        if early > 0:  # (the bound failed) leave later rather than stop on the way
            self.record.late_departures += 1
            hold = self.now + early
            planned = _path((yield RequestPath(seg.cells, hold, deadline)))
        return planned, hold

    def _walk(self, trip: Trip, moves: list[Move], tick: float, goal: list[RoutePoint],
              held: bool = False) -> Steps:
        """Follow the moves, reaching the `goal` points as it goes. Returns the time to hold
        until when a pickup was reached before its `t_start` (the rest must be re-planned
        from there), else 0; None when a replan cut it short (the robot stays where it is: a
        move under way is given up, it backs off to the cell it left) or it stopped at a
        switch point. With `held` the path starts by holding the robot on the pickup where it
        stands. A point is reached when the move onto it arrives, by the plan's clock."""
        self.goal, self.grow_after_goal = goal, False
        hold = 0.0 if held else (yield from self._arrived(trip, goal, self.now))
        for t_dep, x0, y0, t_arr, x1, y1 in moves:
            if hold:
                return hold
            if self.switch is not None and t_dep * tick >= self.switch - EPS \
                    and (yield from self._switch_here()):
                return None  # a new path starts here (or none: it stops here)
            yield Arrive(t_arr * tick)
            if self.stopped:
                return None
            self.pos = (int(x1), int(y1))
            self.record.moves.append((t_dep, int(x0), int(y0), t_arr, int(x1), int(y1)))
            hold = yield from self._arrived(trip, goal, t_arr * tick)
            if self.grow_after_goal and not goal:
                self.grow_after_goal = False
                if (ask := self._plan_ahead()) is not None:
                    yield ask
        if hold:
            return hold
        for point in trip.give_up(goal):  # the plan ended short of them (should not happen)
            log.warning("robot %s: plan ended before %s of task %s", self.agent.id,
                        point.kind, point.task.id)
        return 0.0

    def _arrived(self, trip: Trip, goal: list[RoutePoint], t: float) -> Steps:
        """The goal points reached standing where it stands at `t`, each said; returns the
        `t_start` to hold until when the next is a pickup reached early, else 0."""
        reached, hold = trip.reach(self.pos, t, goal)
        events = self.record.events
        for point in reached:
            tid = point.task.id
            events.append(ExecutedEvent(tid, EventKind(point.kind), t))
            picked = None
            if point.kind == EventKind.DELIVERY:
                picked = next((e.t for e in events
                               if e.task == tid and e.kind == EventKind.PICKUP), t)
            yield Reached(tid, point.kind, t, picked)
        return hold

    def _switch_here(self) -> Steps:
        """At the switch point: whether the path asked for ahead came in time for the points
        still ahead (then it is taken up here, `_take_ahead`). If not, a growing route drives
        on along the path it walks and asks again from further on: the planner keeps that
        path reserved until the robot confirms another, and a robot stopping here would stand
        where nobody expects it if the request never came. A robot told to re-plan stops here
        all the same (True, with no path taken up)."""
        ahead, self.ahead, self.switch = self.ahead, None, None
        rec = self.record
        late = ahead.at + self._slack()
        planned = None
        if self.pos == ahead.cell:
            planned = _path((yield AwaitAhead(ahead.ask, late)))
        if ahead.stop:
            rec.replans += 1
            rec.replans_ahead += 1
        seg = self.trip.segment(ahead.cell) if self.trip is not None else None
        if planned is None or self.now > late + EPS or seg is None \
                or seg.cells != ahead.cells:
            yield CancelAhead(ahead.ask)
            if ahead.stop:
                return True
            self.extended = False
            rec.late_switches += 1
            if (ask := self._plan_ahead()) is not None:
                yield ask
            return False
        yield Acknowledge(ahead.at, *planned)
        self.taken = (planned, ahead.hold)
        rec.switches += not ahead.stop
        return True

    def _take_ahead(self) -> Steps:
        """The path taken up at the switch point, with its hold; None when the walk was cut
        short before it (a replan: the robot asks again from where it stands)."""
        if self.ahead is not None:
            yield CancelAhead(self.ahead.ask)
            self.ahead = self.switch = None
        taken, self.taken = self.taken, None
        return taken

    # --- paths asked ahead ----------------------------------------------------------------
    def _grown(self) -> bool:
        """Whether the walk just cut short was cut because the route grew (and no longer)."""
        grown, self.extended = self.extended, False
        return grown

    def _lead(self) -> float:
        return max(SWITCH_LEAD * self.slowest_reply, SWITCH_FLOOR)

    def _slack(self) -> float:
        return max(SWITCH_SLACK * self.record.tick, self.loop_lag)

    def _plan_ahead(self) -> AskAhead | None:
        """The route grew while the robot walks home past its last point: its next path is
        asked for from a point ahead on the one it walks; a walk that ends before that point
        is left to end (the next path takes the route in)."""
        trip = self.trip
        if trip is None or self.goal or not self.leg \
                or (self.ahead is not None and self.ahead.stop):
            return None
        return self._ask_ahead(trip.switch_point(self.leg, self.record.tick,
                                                 self.now + self._lead()))

    def _ask_ahead(self, switch: tuple[Cell, float] | None, stop: bool = False
                   ) -> AskAhead | None:
        """Ask for the path from `switch` (cell, time) on the path the robot walks."""
        trip = self.trip
        seg = trip.segment(switch[0]) if switch is not None and trip is not None else None
        if seg is None:
            return None
        cell, at = switch
        leave = trip.departure(cell, seg)
        hold = leave if leave > at else 0.0
        deadline = seg.deadline if seg.deadline is not None else at + OPEN_LEG
        self._asks += 1
        self.switch, self.extended = at, True
        self.ahead = Ahead(self._asks, cell, at, hold, seg.cells, stop)
        return AskAhead(self._asks, cell, seg.cells, hold, deadline, at, self._slack())


@dataclass
class TripSteps:
    """One trip's steps: each `send` answers the last effect and returns the next; the last
    is `TripDone`."""

    drive: Drive
    steps: Steps
    started: bool = False

    def send(self, event: Event, now: float) -> Effect:
        self.drive.now = now
        try:
            if not self.started:
                self.started = True
                return next(self.steps)
            return self.steps.send(event)
        except StopIteration:
            return TripDone(self.drive.pos)
