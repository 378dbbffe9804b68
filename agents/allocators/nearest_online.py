"""The centralised online baseline: the nearest free robot takes the oldest released order.

This is the greedy a lifelong warehouse benchmark's start kit runs (the League of Robot
Runners'), with this project's time windows. It runs in event time, with no knowledge of
the future:

- an order (each of its pieces, Alg. 2, when capacities count) is known from its release
  (`t_start`) on;
- at each event, a release or a robot becoming free, the open pieces are taken oldest
  first (release, then id). Each goes to the free robot nearest its pickup (exact grid
  distance for the robot's footprint; ties: the lower id) among those that carry its cargo,
  can take its request and can still deliver it on time leaving now. A piece no free robot
  can serve on time stays open for the next event; one that no robot could still serve on
  time, even leaving once it is free, is dropped;
- a robot carries one piece at a time: it leaves where it stands at the assignment, picks
  the piece up, delivers it, and is free again there.

`dispatch` returns each robot's assignments with the time each was made, so an executor
can hold the robot where it stands until then. Executing a route planned from time 0
without those holds would send a robot towards an order before the order exists.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from gcbha.planner.distance import Estimator
from gcbha.scenarios.grid import Cell
from gcbha.scenarios.model import Agent, Instance, Task

from ..tasks import RoutePoint
from .baseline_common import effective, eligible, real_tasks, serve_alone


@dataclass(frozen=True)
class Assignment:
    """One piece given to a robot at time `at`, served from where the robot stood then."""

    task: Task
    at: float
    t_pick: float
    t_drop: float


@dataclass
class Dispatched:
    """Every robot's assignments in order, and the pieces nobody could serve on time."""

    assignments: dict[int, list[Assignment]]
    dropped: list[Task] = field(default_factory=list)
    events: int = 0  # event times at which the dispatcher looked

    def route(self, agent_id: int) -> list[RoutePoint]:
        """The robot's route: each piece's pickup and delivery at the dispatched times."""
        return [RoutePoint(a.task, kind, a.task.pickup if kind == "pickup" else a.task.delivery,
                           a.t_pick if kind == "pickup" else a.t_drop)
                for a in self.assignments.get(agent_id, []) for kind in ("pickup", "delivery")]


@dataclass
class _Robot:
    agent: Agent  # as the constraints see it (`effective`)
    pos: Cell
    free_at: float = 0.0


def dispatch(instance: Instance, d: Estimator) -> Dispatched:
    """Run the dispatcher over the instance's orders (their `t_start` is their release)."""
    cap = instance.params.capacity
    robots = [_Robot(effective(a, cap), a.pos) for a in sorted(instance.agents,
                                                                key=lambda a: a.id)]
    pending = sorted(real_tasks(instance), key=lambda t: (t.t_start, t.id))
    out = Dispatched({a.id: [] for a in instance.agents})
    open_: list[Task] = []
    now = pending[0].t_start if pending else 0.0
    while pending or open_:
        out.events += 1
        while pending and pending[0].t_start <= now + 1e-9:
            open_.append(pending.pop(0))
        open_ = [t for t in open_ if _servable_by_anyone(robots, t, now, d, out)]
        free = [r for r in robots if r.free_at <= now + 1e-9]
        for task in list(open_):
            if not free:
                break
            best = _nearest(free, task, now, d)
            if best is None:
                continue
            robot, served = best
            out.assignments[robot.agent.id].append(
                Assignment(task, now, served.t_pick, served.t_drop))
            robot.pos, robot.free_at = task.delivery, served.t_drop
            free.remove(robot)
            open_.remove(task)
        later = [r.free_at for r in robots if r.free_at > now + 1e-9]
        if pending:
            later.append(pending[0].t_start)
        if not later:  # nobody will be free again and nothing is to come: the rest is lost
            out.dropped += open_
            break
        now = min(later)
    return out


def _nearest(free: list[_Robot], task: Task, now: float, d: Estimator):
    """The free robot nearest the pickup that can deliver `task` on time leaving now."""
    best, best_d = None, math.inf
    for r in free:
        if not eligible(r.agent, task):
            continue
        served = serve_alone(r.agent, r.pos, now, task, d)
        if served is None:
            continue
        dist = d(r.pos, task.pickup, r.agent.size)
        if dist < best_d:  # (robots in id order: a tie keeps the lower id)
            best, best_d = (r, served), dist
    return best


def _servable_by_anyone(robots: list[_Robot], task: Task, now: float, d: Estimator,
                        out: Dispatched) -> bool:
    """Some robot, leaving once it is free (or now), could still deliver `task` on time;
    if none could, the piece is recorded as dropped."""
    if any(eligible(r.agent, task) and
           serve_alone(r.agent, r.pos, max(now, r.free_at), task, d) is not None
           for r in robots):
        return True
    out.dropped.append(task)
    return False
