"""New paths taken up ahead of the robot (mixed into `RobotActor`, whose fields these are).

Two things change a walk under way: the route grew while the robot walks home, or the
planner's `replan` says the path meets a robot in the way. Either way the robot asks for its
next path from a point ahead on the path it walks (`Trip.switch_point`, `Trip.stop_point`) so
that the planner hears of it before the robot gets there: a robot that turned or stopped at
once would stand where the planner still has it driving on, and one that follows it close
behind, planned through that cell a tick later, would run into it before any notice reached
it. The planner keeps the old path reserved until the robot takes the new one up
(`plan_ack`). A reply that comes after the switch time sends a growing route on along the old
path, asking again from further on; a robot told to re-plan waits at the switch point instead
(the planner holds it there from then on: the request named it), short of the robot in the
way, and asks again from there.
"""
from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass

from gcbha.agents.trip import EPS, OPEN_LEG, Cell, Move, Trip, leaves_before

from gcbha.agents.executed import Executed
from .plans import PlanClient

# the switch point lies this many times the slowest planner reply ahead of now, and at
# least SWITCH_FLOOR time units: the planner must know before the robot turns there
SWITCH_LEAD = 2.0
SWITCH_FLOOR = 0.5
# a reply is in time if it is there when the robot stands on the switch point, at most half
# a tick after the switch time (a robot that leaves a cell that late is within the tick its
# plan has it there), or on the wall clock as late as its loop may wake after the time it
# slept until: a strict test took up no path asked ahead over Zenoh (583 came "late" and none
# in time, so robots walked home and back), and a loop that wakes late walks every move late
SWITCH_SLACK = 0.5  # ticks
LOOP_LAG_S = 0.05  # loop seconds


@dataclass
class Ahead:
    """A path asked for from `cell` at time `at` on the path the robot walks."""

    cell: Cell
    at: float
    hold: float  # it stays on `cell` until then first
    cells: list[Cell]  # what it was asked through (the segment from `cell`, as it was then)
    request: asyncio.Task
    stop: bool  # a replan: at `cell` the robot stops, new path or not


class SwitchAhead:
    plans: PlanClient
    executed: Executed
    time_unit: float
    leg: list[Move]
    pos: tuple[int, int]
    _trip: Trip | None
    _goal: list
    _tasks: list[asyncio.Task]
    _switch: float | None  # the walk stops before a move departing then
    _ahead: Ahead | None  # the path asked for ahead
    _replan: asyncio.Event  # stop at once: the path meets a robot in the way
    _taken: tuple | None  # (path, hold) taken up at the switch point
    _extended: bool  # the walk stopped at a switch point to take up a path asked ahead
    now: Callable[[], float]

    def _grown(self) -> bool:
        """Whether the walk just cut short was cut because the route grew (and no longer)."""
        grown, self._extended = self._extended, False
        return grown

    def _lead(self) -> float:
        return max(SWITCH_LEAD * self.plans.slowest_reply / self.time_unit, SWITCH_FLOOR)

    def _plan_ahead(self) -> None:
        """The route grew while the robot walks home past its last point: its next path is
        asked for from a point ahead on the one it walks; a walk that ends before that point
        is left to end (the next path takes the route in)."""
        trip = self._trip
        if trip is None or self._goal or not self.leg or self._stopping():
            return
        self._ask_ahead(trip.switch_point(self.leg, self.executed.tick, self.now() + self._lead()))

    def _replan_ahead(self, due: float | None) -> None:
        """The planner says the path meets a robot in the way at `due` (None: not said):
        stop at a point ahead, short of it (`Trip.stop_point`), or at once if there is none."""
        pending, trip, now = self._ahead, self._trip, self.now()
        if pending is not None and pending.stop and due is not None \
                and leaves_before(pending.at, due, self.executed.tick):
            return  # stopping ahead of it already
        point = None
        if due is not None and trip is not None and self.leg:
            point = trip.stop_point(self.leg, self.executed.tick, self._goal, now,
                                    now + self._lead(), due)
        if pending is not None:
            pending.request.cancel()
            self._ahead = self._switch = None
            self._extended = False
        if point is None or not self._ask_ahead(point, stop=True):
            self._replan.set()

    def _ask_ahead(self, switch: tuple | None, stop: bool = False) -> bool:
        """Ask for the path from `switch` (cell, time) on the path the robot walks."""
        trip = self._trip
        seg = trip.segment(switch[0]) if switch is not None and trip is not None else None
        if seg is None:
            return False
        cell, at = switch
        leave = trip.departure(cell, seg)
        hold = leave if leave > at else 0.0
        deadline = seg.deadline if seg.deadline is not None else at + OPEN_LEG
        task = asyncio.create_task(self.plans.request(cell, seg.cells, hold, deadline, at,
                                                      slack=self._slack()))
        self._tasks.append(task)
        self._switch, self._extended = at, True
        self._ahead = Ahead(cell, at, hold, seg.cells, task, stop)
        return True

    def _slack(self) -> float:
        return max(SWITCH_SLACK * self.executed.tick, LOOP_LAG_S / self.time_unit)

    def _stopping(self) -> bool:
        return self._ahead is not None and self._ahead.stop

    async def _switch_here(self) -> bool:
        """At the switch point: whether the path asked for ahead came before the switch time
        for the points still ahead (then it is taken up here, `_take_ahead`). If not, a
        growing route drives on along the path it walks and asks again from further on: the
        planner keeps that path reserved until the robot confirms another, and a robot
        stopping here would stand where nobody expects it if the request never came. A robot
        told to re-plan stops here all the same (True, with no path taken up)."""
        ahead, self._ahead, self._switch = self._ahead, None, None
        cell, at, task, stop = ahead.cell, ahead.at, ahead.request, ahead.stop
        planned = None
        late = at + self._slack()
        if self.pos == cell:
            try:
                async with asyncio.timeout(max(0.0, (late - self.now()) * self.time_unit)):
                    planned = await asyncio.shield(task)
            except TimeoutError:
                pass
        if stop:
            self.executed.replans += 1
            self.executed.replans_ahead += 1
        seg = self._trip.segment(cell) if self._trip is not None else None
        if planned is None or self.now() > late + EPS or seg is None \
                or seg.cells != ahead.cells:
            task.cancel()
            if stop:
                return True
            self._extended = False
            self.executed.late_switches += 1
            self._plan_ahead()
            return False
        await self.plans.ack(at, *planned)
        self._taken = (planned, ahead.hold)
        self.executed.switches += not stop
        return True

    def _take_ahead(self) -> tuple[tuple[list[Move], float], float] | None:
        """The path taken up at the switch point, with its hold; None when the walk was cut
        short before it (a replan: the robot asks again from where it stands)."""
        if self._ahead is not None:
            self._ahead.request.cancel()
            self._ahead = self._switch = None
        taken, self._taken = self._taken, None
        return taken
