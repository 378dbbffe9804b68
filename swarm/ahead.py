"""Taking up a route that grew while the robot walks home, ahead of the robot (mixed into
`RobotActor`, whose fields these are).

The robot asks for its next path from a point ahead on the path it walks (`Trip.switch_point`)
so that the planner hears of the change before the robot leaves the path reserved for it. The
planner keeps the old path reserved until the robot takes the new one up (`plan_ack`); a
reply that comes after the switch time sends the robot on along the old path, asking again
from further on. It never stops where the planner has it driving on.
"""
from __future__ import annotations

import asyncio

from gcbha.agents.trip import EPS, OPEN_LEG, Move, Trip

from .executed import Executed
from .plans import PlanClient

# the switch point lies this many times the slowest planner reply ahead of now, and at
# least SWITCH_FLOOR time units: the planner must know before the robot turns there
SWITCH_LEAD = 2.0
SWITCH_FLOOR = 0.5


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
    _ahead: tuple | None  # (cell, time, hold, request) of a path asked ahead
    _taken: tuple | None  # (path, hold) taken up at the switch point
    _extended: bool  # the walk stopped at a switch point because the route grew

    def _grown(self) -> bool:
        """Whether the walk just cut short was cut because the route grew (and no longer)."""
        grown, self._extended = self._extended, False
        return grown

    def _plan_ahead(self) -> None:
        """The route grew while the robot walks home past its last point: its next path is
        asked for from a point ahead on the one it walks (`Trip.switch_point`), so that the
        planner hears of the change before the robot leaves the path reserved for it; a walk
        that ends before that point is left to end (the next path takes the route in)."""
        trip = self._trip
        if trip is None or self._goal or not self.leg:
            return
        lead = max(SWITCH_LEAD * self.plans.slowest_reply / self.time_unit, SWITCH_FLOOR)
        switch = trip.switch_point(self.leg, self.executed.tick, self.now() + lead)
        seg = trip.segment(switch[0]) if switch is not None else None
        if seg is None:
            return
        cell, at = switch
        leave = trip.departure(cell, seg)
        hold = leave if leave > at else 0.0
        deadline = seg.deadline if seg.deadline is not None else at + OPEN_LEG
        task = asyncio.create_task(self.plans.request(cell, seg.cells, hold, deadline, at))
        self._tasks.append(task)
        self._switch, self._ahead, self._extended = at, (cell, at, hold, task), True

    async def _switch_here(self) -> bool:
        """At the switch point: whether the path asked for ahead came before the switch time
        (then it is taken up here, `_take_ahead`). If not, the robot drives on along the path
        it walks and asks again from further on: the planner keeps that path reserved until
        the robot confirms another, and a robot stopping here would stand where nobody
        expects it if the request never came."""
        cell, at, hold, task = self._ahead
        self._ahead = self._switch = None
        planned = None
        if self.pos == cell:
            try:
                async with asyncio.timeout(max(0.0, (at - self.now()) * self.time_unit)):
                    planned = await asyncio.shield(task)
            except TimeoutError:
                pass
        if planned is None or self.now() > at + EPS:
            task.cancel()
            self._extended = False
            self.executed.late_switches += 1
            self._plan_ahead()
            return False
        await self.plans.ack(at, *planned)
        self._taken = (planned, hold)
        self.executed.switches += 1
        return True

    def _take_ahead(self) -> tuple[tuple[list[Move], float], float] | None:
        """The path taken up at the switch point, with its hold; None when the walk was cut
        short before it (a replan: the robot asks again from where it stands)."""
        if self._ahead is not None:
            self._ahead[3].cancel()
            self._ahead = self._switch = None
        taken, self._taken = self._taken, None
        return taken
