"""The trip executor, sans-IO: how a robot walks the route it committed to.

A trip is served in segments: the pickups before a delivery and the deliveries that follow;
the last segment ends at home. A path whose last target is a station goes on to a siding the
planner picks (the robot waits between segments where its path ended, and waiting on a
station holds it from every robot bound there). Before a segment the robot waits where it
stands until it can leave without reaching any of the segment's pickups ahead of its task's
`t_start` (a lower bound on travel decides, so it need not stop somewhere its plan did not
leave it); should a path still reach a pickup early, it leaves later (`earliness`), and a
pickup reached early all the same is where it stops and holds until `t_start`.
The asyncio actor (gcbha.swarm.actor) asks the planner for the paths
and sleeps; every rule of what to ask and when is here.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from gcbha.planner.distance import Estimator
from gcbha.scenarios.model import Agent, Task

from .score import Stop
from .tasks import RoutePoint

Cell = tuple[int, int]
Move = tuple[float, int, int, float, int, int]  # t_dep, x0, y0, t_arr, x1, y1 (ticks)
EPS = 1e-9
OPEN_LEG = 30.0  # time units a leg with no deadline (the way home) is asked for at most


def leaves_before(at: float, due: float, tick: float) -> bool:
    """Whether a robot leaving a cell at `at` is gone a tick before `due` (when its path
    meets a robot in the way): a switch point there is short of it."""
    return at <= due - tick + EPS


@dataclass(frozen=True)
class Segment:
    """The next stretch of a trip: its route points, the cells a path must visit in order
    (home too on the last one), and the latest deadline among its tasks."""

    points: list[RoutePoint]
    cells: list[Cell]
    last: bool
    deadline: float | None


@dataclass
class Trip:
    agent: Agent
    home: Cell
    travel: Estimator  # a lower bound on travel (the exact grid distance)
    targets: list[RoutePoint] = field(default_factory=list)  # what is left to reach
    served: set[Cell] = field(default_factory=set)  # cells of the points it has reached
    # pieces given up to another robot (agents/doubles.py): a walk under way passes their
    # points by, and the next segment leaves them out
    skip: set[int] = field(default_factory=set)

    def segment(self, pos: Cell) -> Segment | None:
        """The next segment from `pos`; None once the robot is home with nothing left."""
        if self.skip:
            self.targets = [p for p in self.targets if p.task.id not in self.skip]
        targets = self.targets
        end = next((n for n, p in enumerate(targets) if p.kind == "delivery"), None)
        after = None if end is None else next(
            (n for n in range(end + 1, len(targets)) if targets[n].kind == "pickup"), None)
        points = targets if after is None else targets[:after]
        last = len(points) == len(targets)
        cells = [p.pos for p in points] + ([self.home] if last else [])
        if not cells or cells == [pos]:
            return None
        deadline = max((p.task.t_end for p in points), default=None)
        return Segment(list(points), cells, last, deadline)

    def departure(self, pos: Cell, seg: Segment) -> float:
        """The earliest time to leave `pos` and reach no pickup of `seg` before its
        `t_start` (travel times by the lower bound)."""
        here, travel, leave = pos, 0.0, 0.0
        for p in seg.points:
            if p.kind == "delivery":
                break
            travel += self.travel(here, p.pos, self.agent.size) / self.agent.speed
            here = p.pos
            if p.kind == "pickup":
                leave = max(leave, p.task.t_start - travel)
        return leave

    def wait_away(self, pos: Cell, now: float, seg: Segment) -> bool:
        """Whether to drive home before waiting for the segment's departure: the robot
        stands on a cell of its route (a pickup or a delivery station, which others need:
        their plans fail while it holds it) and the wait is longer than going home and back."""
        if pos == self.home or not seg.points:
            return False
        cells = [p.pos for p in self.targets] + list(self.served)
        if not any(self.agent.covers(pos, c) for c in cells):
            return False
        there = self.travel(pos, self.home, self.agent.size) / self.agent.speed
        return self.departure(pos, seg) - now > 2 * there

    def earliness(self, moves: list[Move], tick: float, seg: Segment) -> float:
        """How much earlier than its `t_start` the path reaches the segment's first pickup
        that it reaches early (0 if none)."""
        pending = list(seg.points)
        for _, _, _, t_arr, x1, y1 in moves:
            while pending and self.agent.covers((int(x1), int(y1)), pending[0].pos):
                point = pending.pop(0)
                if point.kind == "delivery":
                    return 0.0  # leaving later would delay the delivery
                if t_arr * tick < point.task.t_start - EPS:
                    return point.task.t_start - t_arr * tick
        return 0.0

    def expected(self, moves: list[Move], tick: float, seg: Segment, now: float
                 ) -> list[RoutePoint]:
        """The trip's points with when each will be reached: along the planned path to the
        segment's points, then by the lower bound on travel over the rest of the trip ([]
        when the path does not reach them all, or the segment has no points)."""
        times = self._projected(moves, tick, seg, now)
        return [RoutePoint(p.task, p.kind, p.pos, t) for p, t in zip(self.targets, times)]

    def reorder(self, order: list[RoutePoint], new: list[RoutePoint], begun: set[int]
                ) -> None:
        """The route ahead in a new order (a commitment put new points among the trips not
        yet begun): the points of the tasks `begun` (the segment under way) stay first, in
        their order; then any point `order` does not name, in its order; then `order`'s
        points that are still to reach or `new`, in `order`'s order (a point still to reach
        stays the same object: a walk under way finds it by equality)."""
        def key(p: RoutePoint) -> tuple[int, str]:
            return p.task.id, p.kind
        named = {key(p) for p in order}
        ahead = {key(p): p for p in new} | {key(p): p for p in self.targets}
        front = [p for p in self.targets if p.task.id in begun]
        loose = [p for p in self.targets if p.task.id not in begun and key(p) not in named]
        rest = [ahead[key(p)] for p in order if p.task.id not in begun and key(p) in ahead]
        self.targets = front + loose + rest

    def doomed(self, moves: list[Move], tick: float, seg: Segment, now: float
               ) -> list[Task]:
        """The pieces picked up in later segments that would be delivered after their deadline,
        the segment's planned path and the lower bound on travel after it say: even driven
        without a wait or a detour, the robot cannot make them. They leave the trip (so
        what follows them is reached sooner), to be handed back while someone else can."""
        out: list[Task] = []
        while True:
            times = self._projected(moves, tick, seg, now)
            rest = self.targets[len(seg.points):]
            ahead = {p.task.id for p in rest if p.kind == "pickup"}  # (none carried yet)
            late = next((p.task for p, t in zip(rest, times[len(seg.points):])
                         if p.kind == "delivery" and p.task.id in ahead
                         and t > p.task.t_end + EPS), None) if times else None
            if late is None:
                return out
            out.append(late)
            self.targets = [p for p in self.targets if p.task.id != late.id]

    def _projected(self, moves: list[Move], tick: float, seg: Segment, now: float
                   ) -> list[float]:
        """When each point of the trip (the segment's first) will be reached, as
        `expected` says ([] when the path misses one of the segment's points)."""
        if not seg.points:
            return []
        pending, t, times = list(seg.points), now, []
        for _, _, _, t_arr, x1, y1 in moves:
            while pending and self.agent.covers((int(x1), int(y1)), pending[0].pos):
                point = pending.pop(0)
                t = t_arr * tick
                if point.kind == "pickup":
                    t = max(t, point.task.t_start)
                times.append(t)
        if pending:
            return []
        here = seg.points[-1].pos
        for p in self.targets[len(seg.points):]:
            t += self.travel(here, p.pos, self.agent.size) / self.agent.speed
            if p.kind == "pickup":
                t = max(t, p.task.t_start)
            times.append(t)
            here = p.pos
        return times

    def held_on_pickup(self, pos: Cell, seg: Segment, hold: float) -> bool:
        """Whether a path with `hold` starts by holding the robot on the pickup it covers."""
        return bool(hold) and bool(seg.points) and seg.points[0].kind == "pickup" \
            and self.agent.covers(pos, seg.points[0].pos)

    def reach(self, pos: Cell, now: float, goal: list[RoutePoint]
              ) -> tuple[list[RoutePoint], float]:
        """The points of `goal` (a segment's, in order) reached standing at `pos` at `now`:
        they leave `goal` and the trip. The second value is the `t_start` to hold until when
        the next one is a pickup reached early (the robot stops there), else 0."""
        reached = []
        while goal:
            point = goal[0]
            if point.task.id in self.skip or point not in self.targets:
                goal.pop(0)  # (passed by: given up, or no longer the trip's since the walk
                if point in self.targets:  # began, as a hand-back or a new order leaves it)
                    self.targets.remove(point)
                continue
            if not self.agent.covers(pos, point.pos):
                break
            if point.kind == "pickup" and now < point.task.t_start - EPS:
                return reached, point.task.t_start
            goal.pop(0)
            self.targets.remove(point)
            self.served.add(point.pos)
            reached.append(point)
        return reached, 0.0

    def switch_point(self, moves: list[Move], tick: float, after: float
                     ) -> tuple[Cell, float] | None:
        """Where a robot walking `moves` can take up a new path no earlier than `after`:
        the start of the first move that departs then or later (its plan has it standing
        there until that departure, so a new path from there at that time is one the planner
        can reserve before the robot leaves the old one). None when no move departs that
        late: the path ends sooner, and its end is held anyway."""
        for t_dep, x0, y0, _, _, _ in moves:
            if t_dep * tick >= after - EPS:
                return (int(x0), int(y0)), t_dep * tick
        return None

    def stop_point(self, moves: list[Move], tick: float, goal: list[RoutePoint], now: float,
                   after: float, due: float) -> tuple[Cell, float] | None:
        """Where a robot walking `moves`, told at `now` that its path meets a robot in the
        way at `due`, takes up a new path instead of stopping at once: the switch point no
        earlier than `after` (the planner hears of it first), left before `due` (should no
        new path come, it waits there, clear of the robot in the way) and before it reaches
        the walk's next point `goal[0]` (the new path is asked for the points still ahead).
        None: no such point, it stops where it stands."""
        point = self.switch_point(moves, tick, after)
        if point is None or not leaves_before(point[1], due, tick):
            return None
        if goal:
            for _, _, _, t_arr, x1, y1 in moves:
                if t_arr * tick > now + EPS and self.agent.covers((int(x1), int(y1)),
                                                                   goal[0].pos):
                    return point if point[1] < t_arr * tick - EPS else None
        return point

    def give_up(self, goal: list[RoutePoint]) -> list[RoutePoint]:
        """The points of a segment its path ended short of: dropped from the trip."""
        missed = list(goal)
        for point in missed:
            self.targets.remove(point)
        goal.clear()
        return [p for p in missed if p.task.id not in self.skip]

    def abandon(self) -> list[RoutePoint]:
        """No path: the rest of the trip is given up (each point said so)."""
        rest, self.targets = self.targets, []
        return rest
