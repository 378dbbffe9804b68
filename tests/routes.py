"""What the trip and drive tests build routes from: Manhattan travel, tasks, and routes that
pick each task up and deliver it in order."""
from __future__ import annotations

from gcbha.agents.tasks import RoutePoint
from gcbha.scenarios.model import Task


def manhattan(a, b, _size=1):
    return abs(a[0] - b[0]) + abs(a[1] - b[1])


def task(tid, pickup, delivery, t_start=0.0, t_end=100.0):
    return Task(tid, pickup, delivery, t_start, t_end, 10.0)


def route(*tasks_):
    """Each task picked up then delivered, in order."""
    out = []
    for t in tasks_:
        out += [RoutePoint(t, "pickup", t.pickup, 0.0), RoutePoint(t, "delivery", t.delivery, 0.0)]
    return out
