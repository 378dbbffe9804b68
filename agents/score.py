"""Eq. 9 task scores, bundle scores and the marginal-gain bid with best insertion (CBBA).

A bundle is served one task after another: go to the pickup (waiting for `t_start`), carry the
load to the delivery, go on to the next pickup. Groups (Alg. 3) are scored either as the virtual
task they stand for (`group_bid="virtual"`, the paper's choice) or as their member tasks served
back to back (`group_bid="route"`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from gcbha.planner.distance import Estimator, Memo
from gcbha.scenarios.grid import Cell
from gcbha.scenarios.model import Agent, Task

@dataclass(frozen=True)
class Stop:
    """Where and when an agent is free to begin its next task."""

    pos: Cell
    time: float


def eq9(task: Task, t_pick: float, t_drop: float, lam: float) -> float:
    """S = value · exp(-λ (T_pick - t_start)) · ln(λ (t_end - T_drop) + 1); None if late."""
    return task.value * math.exp(-lam * (t_pick - task.t_start)) * math.log(
        lam * (task.t_end - t_drop) + 1.0)


@dataclass
class Scorer:
    """Scores tasks for one agent with one distance estimator. Distances are memoised; pass
    one `Memo` to every agent's scorer and the fleet shares it."""

    agent: Agent
    distance: Estimator
    lam: float = 0.1
    group_bid: str = "virtual"
    _insertions: dict = field(default_factory=dict, repr=False)
    _insertions_key: tuple | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.distance, Memo):
            self.distance = Memo(self.distance)

    def d(self, a: Cell, b: Cell) -> float:
        v = self.distance.cache.get((a, b, self.agent.size))
        return self.distance(a, b, self.agent.size) if v is None else v

    def serve(self, task: Task, stop: Stop) -> tuple[float, Stop] | None:
        """Score of serving `task` from `stop`, and where/when the agent is free afterwards."""
        if task.members and self.group_bid == "route":
            total = 0.0
            for member in task.members:
                served = self.serve(member, stop)
                if served is None:
                    return None
                gain, stop = served
                total += gain
            return total, stop
        v = self.agent.speed
        t_pick = max(task.t_start, stop.time + self.d(stop.pos, task.pickup) / v)
        t_drop = t_pick + self.d(task.pickup, task.delivery) / v
        if t_drop > task.t_end or math.isinf(t_drop):
            return None
        return eq9(task, t_pick, t_drop, self.lam), Stop(task.delivery, t_drop)

    def path_score(self, path: list[Task], start: Stop) -> float | None:
        """Σ Eq. 9 over the path in order; None when any task would be late."""
        total, stop = 0.0, start
        for task in path:
            served = self.serve(task, stop)
            if served is None:
                return None
            gain, stop = served
            total += gain
        return total

    def insertion(self, key: tuple, path: list[Task], start: Stop, task: Task,
                  base: float) -> tuple[float, int] | None:
        """`best_insertion`, memoised while the path (`key`: its ids) and the start stay the
        same: most rounds change only the others' bids, not this agent's path."""
        key = (key, start)
        if key != self._insertions_key:
            self._insertions, self._insertions_key = {}, key
        found = self._insertions.get(task.id, self)
        if found is self:
            found = self._insertions[task.id] = self.best_insertion(path, start, task, base)
        return found

    def best_insertion(self, path: list[Task], start: Stop, task: Task,
                       base: float) -> tuple[float, int] | None:
        """The marginal gain `max_n S(path ⊕n task) - S(path)` and its position, keeping every
        task already on the path feasible; None when no position is feasible.

        The prefix before the insertion point is served once and reused."""
        best: tuple[float, int] | None = None
        prefix_score, stop = 0.0, start
        for n in range(len(path) + 1):
            served = self.serve(task, stop)
            if served is not None:
                gain, after = served
                total = prefix_score + gain
                ok = True
                for later in path[n:]:
                    s = self.serve(later, after)
                    if s is None:
                        ok = False
                        break
                    total += s[0]
                    after = s[1]
                if ok and (best is None or total - base > best[0]):
                    best = (total - base, n)
            if n < len(path):
                s = self.serve(path[n], stop)
                if s is None:  # the existing path is infeasible past here
                    break
                prefix_score += s[0]
                stop = s[1]
        return best
