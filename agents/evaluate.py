"""One evaluator for every allocation: its routes re-timed with exact grid distances.

Allocators predict their own scores with their own distance estimates (Euclid, Eq. 8, ...), so
their figures do not compare. This module re-times each agent's route from its start at time 0
with the exact per-footprint BFS distances (`planner.distance.Exact`) at the agent's speed,
waiting at a pickup until `t_start`, and scores Eq. 9 at those times. A piece delivered after
its `t_end` earns nothing; a target the agent's footprint cannot reach is skipped (the agent
stays where it was) and so is the rest of that piece.
"""
from __future__ import annotations

import math
from collections import Counter, defaultdict
from dataclasses import dataclass, field

from gcbha.planner.distance import Estimator, make_estimator
from gcbha.scenarios.model import Instance, Task

from .allocation import Allocation
from .score import eq9
from .tasks import decompose

TOL = 1e-9


@dataclass(frozen=True)
class Miss:
    """A piece that earns nothing: `reason` is `late` (by `by` time units), `unreachable`,
    or the allocator's reason for leaving its order unassigned."""

    task: int
    parent: int
    agent: int | None
    reason: str
    by: float = 0.0


@dataclass
class Evaluation:
    score: float  # Eq. 9 at the exact re-timed pickup and delivery times
    score_predicted: float  # the allocator's own figure
    orders: int  # orders of the instance
    orders_on_time: int  # orders whose whole request is delivered on time
    pieces: int  # pieces the orders split into (Alg. 2 with capacities, else one per order)
    pieces_routed: int
    pieces_on_time: int
    misses: list[Miss] = field(default_factory=list)
    per_agent: dict[int, float] = field(default_factory=dict)  # agent -> evaluated score

    @property
    def late(self) -> list[Miss]:
        return [m for m in self.misses if m.reason == "late"]

    def reasons(self) -> Counter:
        """Orders not served on time, counted by the reason of their first missed piece."""
        first: dict[int, str] = {}
        for m in self.misses:
            first.setdefault(m.parent, m.reason)
        return Counter(first.values())

    def to_dict(self) -> dict:
        return {"score": self.score, "score_predicted": self.score_predicted,
                "orders": self.orders, "orders_on_time": self.orders_on_time,
                "pieces": self.pieces, "pieces_routed": self.pieces_routed,
                "pieces_on_time": self.pieces_on_time,
                "late": len(self.late), "misses_by_reason": dict(self.reasons())}


def exact_distance(instance: Instance) -> Estimator:
    """The memoised exact estimator; share one across the allocations of an instance."""
    return make_estimator("exact", instance.grid, instance.layout)


def evaluate(instance: Instance, allocation: Allocation,
             d: Estimator | None = None) -> Evaluation:
    d = d or exact_distance(instance)
    lam = instance.params.lam
    agents = {a.id: a for a in instance.agents}
    on_time_request: dict[int, float] = defaultdict(float)
    misses: list[Miss] = []
    per_agent: dict[int, float] = {}
    routed = on_time = 0
    for share in allocation.agents:
        agent = agents[share.id]
        t, pos, total = 0.0, agent.pos, 0.0
        picked: dict[int, float] = {}
        lost: set[int] = set()
        for p in share.route:
            task = p.task
            if task.id in lost:
                continue
            step = d(pos, p.pos, agent.size)
            if math.isinf(step):
                lost.add(task.id)
                misses.append(Miss(task.id, task.root, agent.id, "unreachable"))
                continue
            t += step / agent.speed
            pos = p.pos
            if p.kind == "pickup":
                routed += 1
                t = max(t, task.t_start)
                picked[task.id] = t
                continue
            if task.id not in picked:
                continue  # a delivery before its pickup: the validator's to report
            if t > task.t_end + TOL:
                misses.append(Miss(task.id, task.root, agent.id, "late", t - task.t_end))
                continue
            on_time += 1
            on_time_request[task.root] += task.request
            total += eq9(task, picked[task.id], t, lam)
        per_agent[agent.id] = total
    reasons = dict(allocation.unassigned)
    pieces = _pieces(instance)
    for parent, reason in reasons.items():
        misses.append(Miss(parent, parent, None, reason))
    served = sum(1 for t in instance.tasks if on_time_request[t.id] >= t.request - 1e-6)
    return Evaluation(score=sum(per_agent.values()), score_predicted=allocation.total_score,
                      orders=len(instance.tasks), orders_on_time=served,
                      pieces=len(pieces), pieces_routed=routed, pieces_on_time=on_time,
                      misses=misses, per_agent=per_agent)


def _pieces(instance: Instance) -> list[Task]:
    if instance.params.capacity:
        return decompose(instance.tasks, instance.agents)
    return list(instance.tasks)
