"""The committed trips of a multi-trip robot laid out for its drive, sans-IO (ARCHITECTURE.md,
"Orders over time"): the trip under way, the trips committed and not begun (in route order,
fixed items on the auction core's path), and where and when the trip under way ends, the
point bidding goes on from. `SwarmMember` owns one and applies what it reports (`Layout`)."""
from __future__ import annotations

from dataclasses import dataclass, field

from gcbha.planner.distance import Estimator
from gcbha.scenarios.model import Agent, Task

from .core import AuctionCore
from .doubles import Doubles
from .member_effects import Commit
from .score import Stop
from .tasks import RoutePoint, timed


@dataclass(frozen=True)
class Layout:
    """What laying the queue out did to the member's view: the auction's start moved (the
    bundle is built again), or the bundle was released (the view changed)."""

    moved: bool = False
    released: bool = False


@dataclass
class TripQueue:
    """The committed items picked up (`trip`: its trip is under way) and not picked up yet
    (`queue`, in route order), where and when the trip under way ends (`base`; with none,
    where the robot stands), and how many of the queue are closed (`closed`, `lay_out`)."""

    agent: Agent
    core: AuctionCore
    doubles: Doubles
    distance: Estimator
    base: Stop
    trip: int | None = None
    queue: list[int] = field(default_factory=list)
    closed: int = 0

    def left(self, items: list[int]) -> list[Task]:
        """The pieces of these items this robot has still to deliver."""
        mine = self.doubles.mine
        return [t for j in items for t in self.core.items[j].real_tasks() if t.id in mine]

    def points(self, items: list[int]) -> list[tuple[Task, str]]:
        """The points of these items, as scored, of the pieces still to deliver."""
        mine, core = self.doubles.mine, self.core
        return [p for j in items for p in core.scorer.points(core.items[j]) if p[0].id in mine]

    def picked_up(self, task_id: int, now: float) -> Layout | None:
        """A pickup of a queued trip begins it: it ends where its points end (None: the
        piece is of no queued trip)."""
        began = next((j for j in self.queue if any(
            t.id == task_id for t in self.core.items[j].real_tasks())), None)
        if began is None:
            return None
        self.queue.remove(began)
        self.trip = began
        here = next(t for t in self.core.items[began].real_tasks() if t.id == task_id)
        route = timed(self.points([began]), self.agent, Stop(here.pickup, now), self.distance)
        self.base = Stop(route[-1].pos, route[-1].eta) if route else self.base
        return self.lay_out()

    def delivered(self, task_id: int, now: float) -> Stop | None:
        """A delivery that ends the trip under way: where the robot is free now (None: the
        trip goes on, or none was under way)."""
        trip = self.trip
        if trip is None or self.left([trip]):
            return None
        done = next((t for t in self.core.items[trip].real_tasks() if t.id == task_id), None)
        self.trip = None
        return self.base if done is None else Stop(done.delivery, now)

    def clear(self) -> None:
        """The route is done: no trip under way, none queued."""
        self.trip, self.queue = None, []

    def expect(self, free: Stop) -> Layout | None:
        """The trip under way now ends at `free` (None: it did already)."""
        if free == self.base:
            return None
        self.base = free
        return self.lay_out()

    def route_end(self, points: list[RoutePoint]) -> Stop | None:
        """Where the trip under way ends by the drive's expected points: the last of them
        that is of no queued trip (None: none is)."""
        queued = {t.id for j in self.queue for t in self.core.items[j].real_tasks()}
        under_way = [p for p in points if p.task.id not in queued]
        return Stop(under_way[-1].pos, under_way[-1].eta) if under_way else None

    def driving_from(self, pos: tuple[int, int], now: float) -> Stop | None:
        """With no trip under way and a queued one ahead (the robot drives to a pickup),
        where bidding goes on from: here, once the robot moved or a time unit passed (None:
        not now)."""
        base = self.base
        if self.trip is None and self.queue and now > base.time and (
                pos != base.pos or now - base.time >= 1.0):
            return Stop(pos, now)
        return None

    def pieces_gone(self) -> Layout | None:
        """Committed pieces left this robot: a trip under way with none left is over, and
        the queue is laid out again (None: nothing queued)."""
        if self.trip is not None and not self.left([self.trip]):
            self.trip = None
        return self.lay_out() if self.queue else None

    def lay_out(self) -> Layout:
        """The committed trips not yet begun go on the path as fixed items, in route order,
        after the trip under way (`AuctionCore.seed`'s rule): a new item goes in before one
        only where every later point stays on time (the insertion arrays refuse the rest).
        Trips the exact distance already makes late from there, and trips that lost a piece
        (handed back, or kept by another robot), are closed: bidding goes on after them."""
        core, mine = self.core, self.doubles.mine
        self.queue = [j for j in self.queue if self.left([j])]
        queue = self.queue
        route = timed(self.points(queue), self.agent, self.base, self.distance)
        closed = 0
        late = {p.task.id for p in route if p.kind == "delivery" and p.eta > p.task.t_end + 1e-9}
        for n, j in enumerate(queue):
            if any(t.id not in mine or t.id in late for t in core.items[j].real_tasks()):
                closed = n + 1
        start = self.base
        if closed:
            ends = {t.id for t in self.left(queue[:closed])}
            last = [p for p in route if p.task.id in ends]
            start = Stop(last[-1].pos, last[-1].eta)
        fixed = queue[closed:]
        if fixed and core.scorer.path_score([core.items[j] for j in fixed], start) is None:
            closed, fixed = len(queue), []  # (on time by `timed`, not by the scorer's ulps)
            start = Stop(route[-1].pos, route[-1].eta)
        self.closed = closed
        path = [j for j in core.path if j in core.bundle or j in fixed]
        released = False
        if [j for j in path if j not in core.bundle] != fixed:
            released = bool(core.bundle)
            core.release()
            path = list(fixed)
        core.fixed, core.path = set(fixed), path
        if core.bundle and core.scorer.path_score(core.path_tasks(), start) is None:
            core.release()
            released = True
        moved = start != core.start
        if moved:
            core.start = start
        return Layout(moved, released)

    def commit(self, delivered: dict[int, int]) -> tuple[Commit, Layout]:
        """The bundle's items committed, each one trip whose points are served as scored,
        where the path has them: after the committed trips not yet begun, or among them
        (then the commitment carries the new order of the route ahead). They join the
        queue, laid out again."""
        core = self.core
        items = [j for j in core.path if j not in core.fixed]
        core.finalize(items)
        first = next(n for n, j in enumerate(core.path) if j not in core.fixed)
        among = any(j in core.fixed for j in core.path[first:])
        self.doubles.mine.update(t.id for j in items for t in core.items[j].real_tasks()
                                 if t.id not in delivered)
        ahead = self.queue[:self.closed] + list(core.path)
        order = timed(self.points(ahead), self.agent, self.base, self.distance)
        new = {t.id for t in self.left(items)}
        route = [p for p in order if p.task.id in new]
        core.bundle, core.path, core.fixed = [], [], set()
        self.queue = ahead
        return Commit(items, route, order if among else None), self.lay_out()
